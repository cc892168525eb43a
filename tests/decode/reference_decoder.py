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
fmt, path = sys.argv[1], sys.argv[2]  # [profile]
data = open(path, 'rb').read()
out = []
if fmt == 'hid':  # the layout of captures/hid_layout.toml, written out here by hand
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
