# Independent reference decoder written from shared/reference/protocols.md (not from the C++ codec),
# with the output format of vset-decode: the expected files were checked against it.
import sys, struct
def fx(v):
    s = '%.6f' % v
    s = s.rstrip('0')
    if s.endswith('.'): s += '0'
    return '0.0' if s == '-0.0' else s
def s24(b):
    v = b[0] << 16 | b[1] << 8 | b[2]
    return v - 0x1000000 if v & 0x800000 else v
def u24(b): return b[0] << 16 | b[1] << 8 | b[2]
import math
# The vendor profiles of protocols.md: (zoom range for the default 60..5 degree lens, extra fields).
PROFILE = sys.argv[3] if len(sys.argv) > 3 else 'generic'
def hfov(z):
    if PROFILE == 'z-cam':  # focal length in mm x100 on a 23.76 mm wide sensor
        f = z / 100.0
        return (math.degrees(2 * math.atan(23.76 / (2 * f))) if f >= 1.0 else 0.0), False
    lo, hi = {'generic': (0, 65536), 'sony': (0, 0x7AC0)}[PROFILE]
    c = z < lo or z > hi
    zz = min(max(z, lo), hi)
    return 60.0 + (5.0 - 60.0) * (zz - lo) / (hi - lo), c
def extra(b):
    zoom, focus, spare = u24(b[20:23]), u24(b[23:26]), b[26] << 8 | b[27]
    if PROFILE == 'sony':
        return ',"iris_f":%s,"counter":%d' % (fx((spare & 0xFFF) / 100), spare >> 12)
    if PROFILE == 'z-cam':
        return ',"focal_length_mm":%s,"focus_m":%s,"iris_f":%s,"counter":%d' % (
            fx(zoom / 100), fx(focus / 10 / 1000), fx((spare & 0xFFF) / 100), spare >> 12)
    return ''
def line_msg(n, off, b):
    h, c = hfov(u24(b[20:23]))
    return ('{"n":%d,"offset":%d,"camera":%d,"pan_deg":%s,"tilt_deg":%s,"roll_deg":%s,"x_mm":%s,"y_mm":%s,"z_mm":%s,'
            '"zoom":%d,"focus":%d,"spare":%d,"hfov_deg":%s,"hfov_clamped":%s') % (
        n, off, b[1], fx(s24(b[2:5]) / 32768), fx(s24(b[5:8]) / 32768), fx(s24(b[8:11]) / 32768),
        fx(s24(b[11:14]) / 64), fx(s24(b[14:17]) / 64), fx(s24(b[17:20]) / 64), u24(b[20:23]), u24(b[23:26]),
        b[26] << 8 | b[27], fx(h), 'true' if c else 'false') + extra(b) + '}'
def valid(b): return len(b) == 29 and sum(b) % 256 == 0x40
# Ascension Flock of Birds (protocols.md): `reference_decoder.py flock CAPTURE PROFILE`, PROFILE
# RECORD[-group][-extended]. Words are (lo, hi) byte pairs, w = int16(((lo & 0x7F) << 1 | hi << 8) << 1);
# a record starts at a byte with the MSB set and has no other byte with it.
def flock_lines(data, profile):
    p = 'position-angles' if profile == 'generic' else profile
    ext = p.endswith('-extended')
    if ext: p = p[:-len('-extended')]
    grp = p.endswith('-group')
    if grp: p = p[:-len('-group')]
    assert p in ('position-angles', 'position-quaternion'), profile
    quat = p == 'position-quaternion'
    size = 2 * (7 if quat else 6) + (1 if grp else 0)
    full = 144.0 if ext else 36.0
    def word(lo, hi):
        v = (((lo & 0x7F) << 1 | hi << 8) << 1) & 0xFFFF
        return v - 0x10000 if v & 0x8000 else v
    def hx(b): return ' '.join('%02x' % x for x in b[:64]) + (' ...' if len(b) > 64 else '')
    out = []; n = 0; i = 0; run = None
    while i < len(data):
        if not data[i] & 0x80:
            if run is None: run = i
            i += 1
            continue
        if run is not None:
            out.append('{"skipped":%d,"offset":%d}' % (i - run, run)); run = None
        j = i + 1
        while j < len(data) and j - i < size and not data[j] & 0x80: j += 1
        b = data[i:j]
        if j - i < size:
            why = 'truncated' if j == len(data) else 'phasing error'
            out.append('{"offset":%d,"reject":"%s","length":%d,"bytes":"%s"}' % (i, why, len(b), hx(b)))
            i = j
            continue
        w = [word(b[2 * k], b[2 * k + 1]) for k in range((size - (1 if grp else 0)) // 2)]
        head = '{"n":%d,"offset":%d' % (n, i)
        n += 1; i = j
        if grp:
            head += ',"address":%d' % b[-1]
            if not 1 <= b[-1] <= 30:
                out.append(head + ',"reject":"bad address","bytes":"%s"}' % hx(b)); continue
        x, y, z = (v * full / 32768 for v in w[:3])
        if quat:
            q = [v / 32768 for v in w[3:]]
            norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
            if abs(norm - 1.0) > 0.01:
                out.append(head + ',"reject":"bad quaternion","norm":%s,"bytes":"%s"}' % (fx(norm), hx(b))); continue
            body = ',"qw":%s,"qx":%s,"qy":%s,"qz":%s' % tuple(fx(v) for v in q)
        else:
            body = ',"azimuth_deg":%s,"elevation_deg":%s,"roll_deg":%s' % tuple(fx(v * 180 / 32768) for v in w[3:])
        # vset's axes: x right (the Flock's y), y forward (its x), z up (minus its z), metres.
        out.append(head + ',"x_in":%s,"y_in":%s,"z_in":%s' % (fx(x), fx(y), fx(z)) + body +
                   ',"x_m":%s,"y_m":%s,"z_m":%s}' % (fx(y * 0.0254), fx(x * 0.0254), fx(-z * 0.0254)))
    if run is not None: out.append('{"skipped":%d,"offset":%d}' % (len(data) - run, run))
    return out
# OpenTrackIO (protocols.md, OpenTrackIO), written from the protocol reference: the header and its
# Fletcher-16 (mod 256, (sum2 << 8) | sum1; draft variants swapped / mod 255), duplicate datagrams
# among the last 64, reassembly by sequence and segment offset (late segments of the last 8 finished
# sequences are stale), JSON (Python's json module) or CBOR (a tiny decoder), the sample's fields, the transforms
# composed as quaternions, and vset-decode's line format.
import json as _otio_json, math as _otio_math
def _otio_cbor(b):
    pos = [0]
    def take(n):
        if pos[0] + n > len(b): raise ValueError('short')
        v = b[pos[0]:pos[0] + n]; pos[0] += n; return v
    def arg(ai):
        if ai < 24: return ai
        if ai in (24, 25, 26, 27): return int.from_bytes(take(1 << (ai - 24)), 'big')
        raise ValueError('ai')
    def item():
        ib = take(1)[0]; major, ai = ib >> 5, ib & 31
        if major == 0: return arg(ai)
        if major == 1: return -1 - arg(ai)
        if major == 2: return bytes(take(arg(ai)))
        if major == 3: return take(arg(ai)).decode('utf-8')
        if major == 4: return [item() for _ in range(arg(ai))]
        if major == 5:
            d = {}
            for _ in range(arg(ai)):
                k = item()
                if not isinstance(k, str): raise ValueError('key')
                d[k] = item()
            return d
        if major == 6: arg(ai); return item()
        if ai == 20: return False
        if ai == 21: return True
        if ai == 22: return None
        if ai == 25:
            h = int.from_bytes(take(2), 'big'); s, e, m = h >> 15, (h >> 10) & 31, h & 1023
            v = (m / 1024.0) * 2.0 ** -14 if e == 0 else (float('nan') if m else float('inf')) if e == 31 \
                else (1 + m / 1024.0) * 2.0 ** (e - 15)
            return -v if s else v
        if ai == 26: return struct.unpack('>f', take(4))[0]
        if ai == 27: return struct.unpack('>d', take(8))[0]
        raise ValueError('simple')
    v = item()
    if pos[0] != len(b): raise ValueError('trailing')
    return v
class _OtioBad(Exception): pass
def _otio_num(v): return isinstance(v, (int, float)) and not isinstance(v, bool)
def _otio_member(o, k):
    v = o.get(k); return v
def _otio_object(o, k, path):
    v = o.get(k)
    if v is not None and not isinstance(v, dict): raise _OtioBad(path + k + ' is not an object')
    return v
def _otio_number(o, k, path, required=False):
    v = o.get(k)
    if v is None:
        if required: raise _OtioBad(path + k + ' is missing')
        return None
    if not _otio_num(v): raise _OtioBad(path + k + ' is not a number')
    if _otio_math.isinf(v) or _otio_math.isnan(v): raise _OtioBad(path + k + ' is not finite')
    return float(v)
def _otio_int(o, k, path, lo, hi, required=False):
    v = o.get(k)
    if v is None:
        if required: raise _OtioBad(path + k + ' is missing')
        return None
    if isinstance(v, bool) or not _otio_num(v) or (isinstance(v, float) and v != _otio_math.floor(v)):
        raise _OtioBad(path + k + ' is not an integer')
    v = int(v)
    if v < lo or v > hi: raise _OtioBad('%s%s is out of range (%d..%d)' % (path, k, lo, hi))
    return v
def _otio_str(o, k, path):
    v = o.get(k)
    if v is not None and not isinstance(v, str): raise _OtioBad(path + k + ' is not a string')
    return v
def _otio_bool(o, k, path):
    v = o.get(k)
    if v is not None and not isinstance(v, bool): raise _OtioBad(path + k + ' is not a boolean')
    return v
def _otio_rational(o, k, path):
    r = _otio_object(o, k, path)
    if r is None: return None
    p = path + k + '.'
    return (_otio_int(r, 'num', p, 1, 2**63 - 1, True), _otio_int(r, 'denom', p, 1, 2**63 - 1, True))
def _otio_sample(doc):
    if not isinstance(doc, dict): raise _OtioBad('the payload is not an object')
    s = {'source_number': _otio_int(doc, 'sourceNumber', '', 0, 0xFFFFFFFF)}
    timing = _otio_object(doc, 'timing', ''); lens = _otio_object(doc, 'lens', ''); st = _otio_object(doc, 'static', '')
    t = timing or {}; p = 'timing.'
    s['mode'] = _otio_str(t, 'mode', p); s['rate'] = _otio_rational(t, 'sampleRate', p)
    ts = _otio_object(t, 'sampleTimestamp', p)
    s['ts'] = None if ts is None else (_otio_int(ts, 'seconds', p + 'sampleTimestamp.', 0, 1 << 48, True),
                                       _otio_int(ts, 'nanoseconds', p + 'sampleTimestamp.', 0, 999999999, True))
    s['seq'] = _otio_int(t, 'sequenceNumber', p, 0, 0xFFFFFFFF)
    sync = _otio_object(t, 'synchronization', p)
    if sync is not None:
        for k in ('locked', 'present'): _otio_bool(sync, k, p + 'synchronization.')
        _otio_str(sync, 'source', p + 'synchronization.')
    tc = _otio_object(t, 'timecode', p); s['tc'] = None
    if tc is not None:
        cp = p + 'timecode.'
        s['tc'] = tuple(_otio_int(tc, k, cp, 0, hi, True) for k, hi in
                        (('hours', 23), ('minutes', 59), ('seconds', 59), ('frames', 1000)))
        _otio_rational(tc, 'frameRate', cp)
    s['transforms'] = []
    tr = doc.get('transforms')
    if tr is not None:
        if not isinstance(tr, list): raise _OtioBad('transforms is not an array')
        for i, e in enumerate(tr):
            p = 'transforms[%d].' % i
            if not isinstance(e, dict): raise _OtioBad(p[:-1] + ' is not an object')
            _otio_str(e, 'id', p)
            a = _otio_object(e, 'translation', p); r = _otio_object(e, 'rotation', p)
            if a is None: raise _OtioBad(p + 'translation is missing')
            if r is None: raise _OtioBad(p + 'rotation is missing')
            s['transforms'].append(tuple(_otio_number(a, k, p + 'translation.', True) for k in 'xyz') +
                                   tuple(_otio_number(r, k, p + 'rotation.', True) for k in ('pan', 'tilt', 'roll')))
    s['lens'] = None
    if lens is not None:
        p = 'lens.'
        L = {k: _otio_number(lens, k, p) for k in ('pinholeFocalLength', 'focusDistance', 'entrancePupilOffset', 'fStop')}
        enc = _otio_object(lens, 'encoders', p) or {}
        L['zoom'] = None
        for k in ('focus', 'iris', 'zoom'):
            v = _otio_number(enc, k, p + 'encoders.')
            if k == 'zoom': L['zoom'] = v
        dist = lens.get('distortion')
        if dist is not None:
            if not isinstance(dist, list): raise _OtioBad('lens.distortion is not an array')
            for i, e in enumerate(dist):
                dp = p + 'distortion[%d].' % i
                if not isinstance(e, dict): raise _OtioBad(dp[:-1] + ' is not an object')
                _otio_str(e, 'model', dp)
                for k in ('radial', 'tangential'):
                    arr = e.get(k)
                    if arr is None: continue
                    if not isinstance(arr, list): raise _OtioBad(dp + k + ' is not an array')
                    for j, x in enumerate(arr):
                        if not _otio_num(x): raise _OtioBad('%s%s[%d] is not a number' % (dp, k, j))
                _otio_number(e, 'overscan', dp)
        s['lens'] = L
    s['static'] = None
    if st is not None:
        cam = _otio_object(st, 'camera', 'static.'); sl = _otio_object(st, 'lens', 'static.'); w = None
        if cam is not None:
            p = 'static.camera.'
            dims = _otio_object(cam, 'activeSensorPhysicalDimensions', p); res = _otio_object(cam, 'activeSensorResolution', p)
            _otio_str(cam, 'make', p); _otio_str(cam, 'model', p)
            if dims is not None:
                w = _otio_number(dims, 'width', p + 'activeSensorPhysicalDimensions.')
                _otio_number(dims, 'height', p + 'activeSensorPhysicalDimensions.')
            if res is not None:
                for k in ('width', 'height'): _otio_int(res, k, p + 'activeSensorResolution.', 0, 1 << 20)
        if sl is not None: _otio_number(sl, 'nominalFocalLength', 'static.lens.')
        s['static'] = {'width': w}
    return s
def _otio_qmul(a, b):
    aw, ax, ay, az = a; bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)
def _otio_qnorm(q):
    n = _otio_math.sqrt(sum(c * c for c in q)); return tuple(c / n for c in q)
def _otio_axis(angle, axis):
    s = _otio_math.sin(angle / 2); return (_otio_math.cos(angle / 2),) + tuple(c * s for c in axis)
def _otio_rot(q, v):  # q v q*
    w, x, y, z = _otio_qmul(_otio_qmul(q, (0.0,) + tuple(v)), (q[0], -q[1], -q[2], -q[3])); return (x, y, z)
def _otio_pose(transforms):
    pos, q = (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)
    for i, (x, y, z, pan, tilt, roll) in enumerate(transforms):
        r = _otio_math.radians
        tq = _otio_qnorm(_otio_qmul(_otio_qmul(_otio_axis(-r(pan), (0, 0, 1)), _otio_axis(r(tilt), (1, 0, 0))),
                                    _otio_axis(r(roll), (0, 1, 0))))
        if i == 0: pos, q = (x, y, z), tq
        else:
            d = _otio_rot(q, (x, y, z)); pos = tuple(a + b for a, b in zip(pos, d)); q = _otio_qnorm(_otio_qmul(q, tq))
    # R = Rz(-pan) Rx(tilt) Ry(roll): forward (camera +Y) = (sin p cos t, cos p cos t, sin t); the
    # height of camera +X is -cos t sin r, of camera +Z cos t cos r.
    fx_, fy_, fz_ = _otio_rot(q, (0, 1, 0)); rx_, ry_, rz_ = _otio_rot(q, (1, 0, 0)); uz = _otio_rot(q, (0, 0, 1))[2]
    h = _otio_math.hypot(fx_, fy_); tilt = _otio_math.atan2(fz_, h)
    if h < 1e-12: pan, roll = _otio_math.atan2(-ry_, rx_), 0.0
    else: pan, roll = _otio_math.atan2(fx_, fy_), _otio_math.atan2(-rz_, uz)
    return pos, tuple(_otio_math.degrees(a) for a in (pan, tilt, roll))
def opentrackio_lines(data, variant):
    def ck(d):
        m = 255 if variant == 'fletcher16-mod255' else 256
        s1 = s2 = 0
        for x in d: s1 = (s1 + x) % m; s2 = (s2 + s1) % m
        return (s1 << 8 | s2) if variant == 'fletcher16-swapped' else (s2 << 8 | s1)
    def hx(b): return ' '.join('%02x' % x for x in b[:64]) + (' ...' if len(b) > 64 else '')
    def tail(b): return ',"length":%d,"bytes":"%s"}' % (len(b), hx(b))
    def nul(v): return 'null' if v is None else fx(v)
    out, recent_dgrams, finished = [], [], []
    cur = None  # in progress: dict(seq, enc, data{offset: bytes}, total, high, count)
    width = [None]
    def finish(seq):
        finished.append(seq); del finished[:-8]
    i = n = 0
    while i + 2 <= len(data):
        L = data[i] << 8 | data[i + 1]
        b = data[i + 2:i + 2 + L]
        if len(b) < L: break
        head = '{"n":%d,"offset":%d' % (n, i + 2)
        n += 1; i += 2 + L
        if len(b) < 16: out.append(head + ',"reject":"short header"' + tail(b)); continue
        if b[:4] != b'OTrk': out.append(head + ',"reject":"bad identifier"' + tail(b)); continue
        enc, seq, off, lf, csum = b[5], *struct.unpack('>HIHH', b[6:16])
        last, plen, payload = bool(lf & 0x8000), lf & 0x7FFF, b[16:]
        if len(payload) != plen: out.append(head + ',"reject":"length mismatch"' + tail(b)); continue
        if ck(b[:14] + payload) != csum: out.append(head + ',"reject":"bad checksum"' + tail(b)); continue
        if enc >= 0x80: out.append(head + ',"reject":"vendor-specific encoding"' + tail(b)); continue
        if enc not in (1, 2): out.append(head + ',"reject":"unsupported encoding"' + tail(b)); continue
        sq = ',"sequence":%d' % seq
        if b in recent_dgrams: out.append(head + ',"reject":"duplicate"' + sq + tail(b)); continue
        recent_dgrams.append(b); del recent_dgrams[:-64]
        continues = cur is not None and cur['seq'] == seq
        # A single-segment payload is whole: never stale (senders that do not advance the sequence).
        if not continues and seq in finished and not (off == 0 and last):
            out.append(head + ',"reject":"stale segment"' + sq + tail(b)); continue
        if cur is not None and not continues:
            out.append(head + ',"reject":"incomplete payload","sequence":%d}' % cur['seq']); finish(cur['seq']); cur = None
        end = off + len(payload)
        if end > 256 * 1024:
            if cur is not None: out.append(head + ',"reject":"incomplete payload","sequence":%d}' % cur['seq'])
            finish(seq); cur = None
            out.append(head + ',"reject":"payload too large"' + sq + tail(b)); continue
        if not payload and not last: out.append(head + ',"reject":"bad segment"' + sq + tail(b)); continue
        if cur is None and off == 0 and last:
            whole, segs = payload, 1; finish(seq)
        else:
            if cur is None: cur = {'seq': seq, 'enc': enc, 'bytes': {}, 'total': None, 'high': 0}
            if enc != cur['enc']: out.append(head + ',"reject":"bad segment"' + sq + tail(b)); continue
            if cur['total'] is not None and (end > cur['total'] or (last and end != cur['total'])) or \
               (last and cur['high'] > end):
                out.append(head + ',"reject":"segment out of range"' + sq + tail(b)); continue
            have = cur['bytes']
            stored = [k for k in range(off, end) if k in have]
            if stored:
                same = len(stored) == len(payload) and all(have[off + k] == payload[k] for k in range(len(payload)))
                out.append(head + ',"reject":"%s"' % ('duplicate' if same else 'overlapping segment') + sq + tail(b)); continue
            for k in range(len(payload)): have[off + k] = payload[k]
            cur['high'] = max(cur['high'], end); cur['count'] = cur.get('count', 0) + 1
            if last: cur['total'] = end
            if cur['total'] is None or len(have) != cur['total']:
                out.append(head + ',"segment":%d,"segment_offset":%d,"length":%d,"last":%s}' %
                           (seq, off, len(payload), 'true' if last else 'false')); continue
            whole, segs, enc = bytes(have[k] for k in range(cur['total'])), cur['count'], cur['enc']
            finish(seq); cur = None
        try:
            if enc == 1:
                def bad_constant(c): raise ValueError(c)
                doc = _otio_json.loads(whole.decode('utf-8'), parse_constant=bad_constant)
            else:
                doc = _otio_cbor(whole)
        except (ValueError, UnicodeDecodeError):
            out.append(head + ',"reject":"malformed payload"' + sq + ',"detail":"not valid %s"' %
                       ('JSON' if enc == 1 else 'CBOR') + tail(whole)); continue
        try: s = _otio_sample(doc)
        except _OtioBad as e:
            out.append(head + ',"reject":"malformed payload"' + sq + ',"detail":%s' % _otio_json.dumps(str(e)) + tail(whole)); continue
        if s['static'] is not None and s['static']['width'] is not None and s['static']['width'] > 0:
            width[0] = s['static']['width']
        if not s['transforms'] and s['static'] is None:
            out.append(head + ',"reject":"no transform"' + sq + tail(whole)); continue
        line = head + ',"sequence":%d,"encoding":"%s","segments":%d' % (seq, 'json' if enc == 1 else 'cbor', segs)
        line += ',"source_number":%s' % ('null' if s['source_number'] is None else s['source_number'])
        line += ',"mode":%s' % ('null' if s['mode'] is None else _otio_json.dumps(s['mode']))
        line += ',"sample_rate":%s' % ('null' if s['rate'] is None else '"%d/%d"' % s['rate'])
        line += ',"timestamp":%s' % ('null' if s['ts'] is None else '"%d.%09d"' % s['ts'])
        line += ',"sequence_number":%s' % ('null' if s['seq'] is None else s['seq'])
        line += ',"timecode":%s' % ('null' if s['tc'] is None else '"%02d:%02d:%02d:%02d"' % s['tc'])
        line += ',"transforms":%d' % len(s['transforms'])
        if s['transforms']:
            (x, y, z), (pan, tilt, roll) = _otio_pose(s['transforms'])
            line += ',"x_m":%s,"y_m":%s,"z_m":%s,"pan_deg":%s,"tilt_deg":%s,"roll_deg":%s' % tuple(
                fx(v) for v in (x, y, z, pan, tilt, roll))
        else:
            line += ',"x_m":null,"y_m":null,"z_m":null,"pan_deg":null,"tilt_deg":null,"roll_deg":null'
        Ls = s['lens'] or {}
        focal = Ls.get('pinholeFocalLength')
        line += ',"focal_mm":%s,"focus_m":%s,"fstop":%s,"zoom":%s' % (
            nul(focal), nul(Ls.get('focusDistance')), nul(Ls.get('fStop')), nul(Ls.get('zoom')))
        line += ',"static":%s' % ('true' if s['static'] is not None else 'false')
        line += ',"sensor_width_mm":%s' % nul(width[0])
        hfov = _otio_math.degrees(2 * _otio_math.atan(width[0] / (2 * focal))) \
            if focal is not None and focal > 0 and width[0] else None
        line += ',"hfov_deg":%s}' % nul(hfov)
        out.append(line)
    if cur is not None:
        out.append('{"reject":"incomplete payload","sequence":%d,"at_end":true}' % cur['seq'])
    return out
fmt, path = sys.argv[1], sys.argv[2]  # [profile]
data = open(path, 'rb').read()
out = []
if fmt in ('modbus-rtu', 'modbus-tcp'):  # [register map TOML]: tests/decode/modbus_reference.py
    sys.dont_write_bytecode = True  # no __pycache__ in the source tree
    import modbus_reference
    out = modbus_reference.lines(fmt, data, sys.argv[3] if len(sys.argv) > 3 else None)
elif fmt in ('slcan', 'candump'):  # slcan stream / candump -L log: tests/decode/slcan_reference.py
    sys.dont_write_bytecode = True
    import slcan_reference
    out = slcan_reference.lines(fmt, data)
elif fmt == 'flock':
    out = flock_lines(data, PROFILE)
elif fmt == 'opentrackio':  # [checksum variant, default fletcher16]
    out = opentrackio_lines(data, sys.argv[3] if len(sys.argv) > 3 else 'fletcher16')
elif fmt == 'hid':  # the layout of captures/hid_layout.toml, written out here by hand
    i = n = 0
    while i + 2 <= len(data):
        L = data[i] << 8 | data[i + 1]
        b = data[i + 2:i + 2 + L]
        hx = ' '.join('%02x' % x for x in b[:64]) + (' ...' if len(b) > 64 else '')
        head = '{"n":%d,"offset":%d' % (n, i + 2)
        if len(b) >= 1 and b[0] != 1: out.append(head + ',"reject":"wrong report id","length":%d,"bytes":"%s"}' % (len(b), hx))
        elif len(b) < 13: out.append(head + ',"reject":"short report","length":%d,"bytes":"%s"}' % (len(b), hx))
        else:
            pan, tilt, x, zoom = struct.unpack('<ihfH', b[1:13])
            if x != x or x in (float('inf'), float('-inf')):
                out.append(head + ',"reject":"not a finite number","length":%d,"bytes":"%s"}' % (len(b), hx))
            else:
                out.append(head + ',"x_m":%s,"pan_deg":%s,"tilt_deg":%s,"zoom":%s}' % (fx(x), fx(pan * 0.0001), fx(tilt * 0.01), fx(zoom)))
        n += 1; i += 2 + L
elif fmt == 'datagrams':
    i = n = 0
    while i + 2 <= len(data):
        L = data[i] << 8 | data[i + 1]
        b = data[i + 2:i + 2 + L]
        if len(b) < L: break
        if len(b) != 29: why = 'wrong length'
        elif not valid(b): why = 'bad checksum'
        elif b[0] != 0xD1: why = 'wrong message type'
        else: why = None
        if why is None: out.append(line_msg(n, i + 2, b))
        else:
            hx = ' '.join('%02x' % x for x in b[:64]) + (' ...' if len(b) > 64 else '')
            out.append('{"n":%d,"offset":%d,"reject":"%s","length":%d,"bytes":"%s"}' % (n, i + 2, why, len(b), hx))
        n += 1; i += 2 + L
else:
    i = n = 0; run = None
    while i < len(data):
        b = data[i:i + 29]
        if b[0] == 0xD1 and valid(b):
            if run is not None: out.append('{"skipped":%d,"offset":%d}' % (i - run, run)); run = None
            out.append(line_msg(n, i, b)); n += 1; i += 29
        else:
            if run is None: run = i
            i += 1
    if run is not None: out.append('{"skipped":%d,"offset":%d}' % (len(data) - run, run))
print('\n'.join(out))
