# Independent reference decoder for the Modbus captures, written from the Modbus application
# protocol and serial line specifications (shared/reference/protocols.md, Modbus encoders) and the
# framing rules documented in `vset-decode --help` (not from the C++ code), with vset-decode's
# output format. Called by reference_decoder.py:
#   reference_decoder.py modbus-rtu|modbus-tcp CAPTURE [REGISTER MAP TOML]
import math
import struct
import tomllib

KNOWN = {1, 2, 3, 4, 5, 6, 15, 16}
EXCEPTIONS = {1: 'illegal function', 2: 'illegal data address', 3: 'illegal data value',
              4: 'server device failure', 5: 'acknowledge', 6: 'server device busy',
              7: 'negative acknowledge', 8: 'memory parity error', 10: 'gateway path unavailable',
              11: 'gateway target device failed to respond'}
AXES = ['pan', 'tilt', 'roll', 'height', 'x', 'y', 'zoom', 'focus']
UNIT = {'pan': '_deg', 'tilt': '_deg', 'roll': '_deg', 'height': '_m', 'x': '_m', 'y': '_m', 'zoom': '', 'focus': ''}


def fx(v):
    s = ('%.6f' % v).rstrip('0')
    if s.endswith('.'):
        s += '0'
    return '0.0' if s == '-0.0' else s


def hx(b):
    return ' '.join('%02x' % x for x in b[:64]) + (' ...' if len(b) > 64 else '')


def crc(b):
    c = 0xFFFF
    for x in b:
        c ^= x
        for _ in range(8):
            c = (c >> 1) ^ 0xA001 if c & 1 else c >> 1
    return c


def crc_good(frame):
    return len(frame) >= 4 and crc(frame[:-2]) == frame[-2] | frame[-1] << 8


def bc_ok(fn, bc):
    return 1 <= bc <= 250 and (fn not in (3, 4) or bc % 2 == 0)


def candidates(b, pending):
    """The framings of b (slave address first) as (kind, total length or None), in trial order."""
    if len(b) < 2 or b[0] > 247:
        return []
    slave, fn = b[0], b[1]
    responses_ok = slave != 0  # the broadcast address sends requests only
    if fn & 0x80:
        return [('exception', 5)] if responses_ok and fn & 0x7F else []
    if fn not in KNOWN:
        return []
    req = rsp = None
    if fn <= 4:
        req = ('request', 8)
        if len(b) < 3:
            rsp = ('response', None)
        elif bc_ok(fn, b[2]):
            rsp = ('response', 5 + b[2])
    elif fn in (5, 6):
        req = ('request', 8)  # the answer is an echo: told apart by the exchange, not by framing
    else:
        req = ('request', 9 + b[6] if len(b) >= 7 else None)
        rsp = ('response', 8)
    if not responses_ok:
        rsp = None
    out = []
    if rsp and pending and pending[0] == slave and pending[1] == fn:
        out.append(rsp)
        rsp = None
    out.append(req)
    if rsp:
        out.append(rsp)
    return out


def scan(b, pending, at_end):
    """('frame', kind, length) | ('more', length or 0) | ('none', longest failed length)."""
    failed = 0
    if len(b) < 2:
        return ('none', 0) if at_end or (b and b[0] > 247) else ('more', 0)
    for kind, n in candidates(b, pending):
        if n is None or n > len(b):
            if not at_end:
                return ('more', n or 0)
            continue
        if crc_good(b[:n]):
            return ('frame', kind, n)
        failed = max(failed, n)
    return ('none', failed)


def plausible(b):
    if len(b) < 2 or (b[1] & 0x7F) not in KNOWN:
        return False
    if b[0] == 0:
        return not b[1] & 0x80 and b[1] >= 5
    return b[0] <= 247


def u16(b, i):
    return b[i] << 8 | b[i + 1]


class Map:
    def __init__(self, path):
        doc = tomllib.load(open(path, 'rb'))
        self.axes = []
        for name in AXES:
            if name in doc:
                t = doc[name]
                scale = t.get('counts_per_rev', t.get('counts_per_metre', 1.0))
                off = t.get('offset_deg', t.get('offset_m', t.get('offset_counts', 0.0)))
                self.axes.append(dict(name=name, fn=4 if t.get('function', 'holding') == 'input' else 3,
                                      addr=t['address'], bits=t.get('bits', 16),
                                      low_first=t.get('word_order', 'high-first') == 'low-first',
                                      signed=t.get('signed', False), scale=float(scale),
                                      wrap=t.get('wrap', True), off=float(off), dir=t.get('direction', 1)))
        lens = doc.get('lens', {'zoom': [0, 65536], 'hfov_deg': [60.0, 5.0]})
        self.zoom, self.hfov = lens['zoom'], lens['hfov_deg']

    def value(self, a, words):
        if a['bits'] == 16:
            c = words[0]
            bits = 16
        else:
            hi, lo = (words[1], words[0]) if a['low_first'] else (words[0], words[1])
            c = hi << 16 | lo
            bits = 32
        if a['signed'] and c >= 1 << (bits - 1):
            c -= 1 << bits
        c = float(a['dir'] * c)
        if a['name'] in ('pan', 'tilt', 'roll'):
            if not a['wrap']:
                return c * 360.0 / a['scale'] + a['off']
            d = math.fmod(math.fmod(c, a['scale']) * 360.0 / a['scale'] + a['off'], 360.0)
            return d - 360.0 if d > 180.0 else d + 360.0 if d <= -180.0 else d
        if a['name'] in ('height', 'x', 'y'):
            return c / a['scale'] + a['off']
        return c + a['off']

    def lens_hfov(self, z):
        zs, hs = self.zoom, self.hfov
        clamped = z < zs[0] or z > zs[-1]
        z = min(max(z, zs[0]), zs[-1])
        for i in range(len(zs) - 1):
            if z <= zs[i + 1]:
                u = (z - zs[i]) / (zs[i + 1] - zs[i])
                return hs[i] + (hs[i + 1] - hs[i]) * u, clamped
        return hs[-1], clamped

    def axes_json(self, fn, start, regs):
        parts = []
        for a in self.axes:
            n = a['bits'] // 16
            if a['fn'] != fn or a['addr'] < start or a['addr'] - start + n > len(regs):
                continue
            v = self.value(a, regs[a['addr'] - start:a['addr'] - start + n])
            parts.append('"%s%s":%s' % (a['name'], UNIT[a['name']], fx(v)))
            if a['name'] == 'zoom':
                h, c = self.lens_hfov(v)
                parts.append('"hfov_deg":%s,"hfov_clamped":%s' % (fx(h), 'true' if c else 'false'))
        return ',"axes":{%s}' % ','.join(parts) if parts else ''


def frame_json(n, off, extra, slave, fn, kind, pdu, request, amap):
    s = '{"n":%d,"offset":%d%s,"slave":%d,"function":%d,"kind":"%s"' % (n, off, extra, slave, fn & 0x7F, kind)
    fn &= 0x7F
    single = fn in (5, 6)
    if kind == 'exception':
        s += ',"code":%d,"exception":"%s"' % (pdu[1], EXCEPTIONS.get(pdu[1], ''))
    elif kind == 'request':
        s += ',"address":%d,"%s":%d' % (u16(pdu, 1), 'value' if single else 'count', u16(pdu, 3))
        if fn in (15, 16):
            s += ',"data":"%s"' % hx(pdu[6:])
    elif fn <= 4:
        data = pdu[2:]
        ok = request is not None and (fn <= 2 or len(data) == 2 * request[3])
        s += ',"address":%s' % (request[2] if ok else 'null')
        if fn in (3, 4):
            regs = [u16(data, 2 * i) for i in range(len(data) // 2)]
            s += ',"registers":[%s]' % ','.join(str(r) for r in regs)
            if ok and amap:
                s += amap.axes_json(fn, request[2], regs)
        else:
            s += ',"data":"%s"' % hx(data)
    else:
        s += ',"address":%d,"%s":%d' % (u16(pdu, 1), 'value' if single else 'count', u16(pdu, 3))
    return s + '}'


def rtu_lines(data, amap):
    out = []
    i = n = 0
    pending = None
    run = None  # (start, pending at its start)

    def end_run(upto):
        start, p = run
        b = data[start:upto]
        L = len(b)
        if L <= 300 and plausible(b):
            whole, part = scan(b, p, True), scan(b, p, False)
            if whole[0] == 'none' and whole[1] == L:
                return '{"offset":%d,"reject":"bad crc","length":%d,"bytes":"%s"}' % (start, L, hx(b))
            if part[0] == 'more' and (part[1] == 0 or part[1] > L):
                return '{"offset":%d,"reject":"truncated","length":%d,"bytes":"%s"}' % (start, L, hx(b))
        return '{"skipped":%d,"offset":%d}' % (L, start)

    while i < len(data):
        r = scan(data[i:], pending, True)
        if r[0] != 'frame':
            if run is None:
                run = (i, pending)
            i += 1
            continue
        if run is not None:
            out.append(end_run(i))
            run = None
        _, kind, length = r
        f = data[i:i + length]
        slave, fn, pdu = f[0], f[1], f[1:-2]
        if kind == 'request' and fn in (5, 6) and pending == (slave, fn, u16(pdu, 1), u16(pdu, 3)):
            kind = 'response'
        if kind == 'request':
            out.append(frame_json(n, i, '', slave, fn, kind, pdu, None, amap))
            pending = (slave, fn, u16(pdu, 1), u16(pdu, 3))
        else:
            answers = pending is not None and pending[0] == slave and pending[1] == fn & 0x7F
            out.append(frame_json(n, i, '', slave, fn, kind, pdu, pending if answers else None, amap))
            pending = None
        n += 1
        i += length
    if run is not None:
        out.append(end_run(len(data)))
    return out


def tcp_lines(data, amap):
    out = []
    pending = {}
    i = n = 0
    while i + 2 <= len(data):
        L = data[i] << 8 | data[i + 1]
        b = data[i + 2:i + 2 + L]
        off = i + 2
        i += 2 + L
        why = None
        if len(b) < 8:
            why = 'too short'
        elif u16(b, 2) != 0:
            why = 'bad protocol id'
        elif u16(b, 4) != len(b) - 6:
            why = 'wrong length'
        else:
            tid, unit, pdu = u16(b, 0), b[6], b[7:]
            fn = pdu[0]
            kind = None
            if fn & 0x80:
                kind = 'exception' if fn & 0x7F and len(pdu) == 2 else None
            elif fn in KNOWN:
                if fn <= 4:
                    kind = 'request' if len(pdu) == 5 else \
                        'response' if len(pdu) >= 2 and bc_ok(fn, pdu[1]) and len(pdu) == 2 + pdu[1] else None
                elif fn in (5, 6):
                    kind = 'request' if len(pdu) == 5 else None
                else:
                    kind = 'request' if len(pdu) >= 6 and len(pdu) == 6 + pdu[5] else \
                        'response' if len(pdu) == 5 else None
            if kind is None:
                why = 'bad pdu'
        if why:
            out.append('{"n":%d,"offset":%d,"reject":"%s","length":%d,"bytes":"%s"}' % (n, off, why, len(b), hx(b)))
            n += 1
            continue
        extra = ',"transaction":%d' % tid
        if kind == 'request':
            out.append(frame_json(n, off, extra, unit, fn, kind, pdu, None, amap))
            pending[tid] = (unit, fn, u16(pdu, 1), u16(pdu, 3))
        else:
            p = pending.pop(tid, None)
            answers = p is not None and p[0] == unit and p[1] == fn & 0x7F
            out.append(frame_json(n, off, extra, unit, fn, kind, pdu, p if answers else None, amap))
        n += 1
    return out


def lines(fmt, data, map_path=None):
    amap = Map(map_path) if map_path else None
    return rtu_lines(data, amap) if fmt == 'modbus-rtu' else tcp_lines(data, amap)
