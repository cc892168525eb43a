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
def hfov(z):
    c = z < 0 or z > 65536
    zz = min(max(z, 0), 65536)
    return 60.0 + (5.0 - 60.0) * zz / 65536.0, c
def line_msg(n, off, b):
    h, c = hfov(u24(b[20:23]))
    return ('{"n":%d,"offset":%d,"camera":%d,"pan_deg":%s,"tilt_deg":%s,"roll_deg":%s,"x_mm":%s,"y_mm":%s,"z_mm":%s,'
            '"zoom":%d,"focus":%d,"spare":%d,"hfov_deg":%s,"hfov_clamped":%s}') % (
        n, off, b[1], fx(s24(b[2:5]) / 32768), fx(s24(b[5:8]) / 32768), fx(s24(b[8:11]) / 32768),
        fx(s24(b[11:14]) / 64), fx(s24(b[14:17]) / 64), fx(s24(b[17:20]) / 64), u24(b[20:23]), u24(b[23:26]),
        b[26] << 8 | b[27], fx(h), 'true' if c else 'false')
def valid(b): return len(b) == 29 and sum(b) % 256 == 0x40
fmt, path = sys.argv[1], sys.argv[2]
data = open(path, 'rb').read()
out = []
if fmt == 'datagrams':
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
