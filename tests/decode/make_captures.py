# Writes the captures in captures/ from messages encoded per shared/reference/protocols.md.
import struct, sys
D = '/work/main/tests/decode/captures/'

def u24(v): return bytes([(v >> 16) & 255, (v >> 8) & 255, v & 255])
def s24(v):
    assert -0x800000 <= v <= 0x7FFFFF
    return u24(v & 0xFFFFFF)
def ck(b): return (0x40 - sum(b)) % 256
def msg(cam, pan, tilt, roll, x, y, z, zoom, focus, spare, typ=0xD1):
    """angles/positions given as raw wire units (ints)."""
    b = bytes([typ, cam]) + s24(pan) + s24(tilt) + s24(roll) + s24(x) + s24(y) + s24(z) + u24(zoom) + u24(focus) + struct.pack('>H', spare)
    return b + bytes([ck(b)])

SPEC = bytes.fromhex('D1 01 2D 00 00 F1 00 00 00 40 00 00 FA 00 FD 8E E0 01 77 00 08 00 00 00 10 00 12 34 D5')
assert msg(1, 90*32768, -30*32768, 16384, 1000*64, -160032, 1500*64, 0x80000, 0x1000, 0x1234) == SPEC
assert (0x40 - sum(SPEC)) % 256 == 0

neg = msg(2, int(-179.5*32768), -90*32768, -1, -1, -0x800000, -32, 0, 0, 0)
ext = msg(0xFF, 0x7FFFFF, -0x800000, 180*32768, 0x7FFFFF, 0, -0x800000, 0xFFFFFF, 0xFFFFFF, 0xFFFF)
mid = msg(1, -45*32768 + 1, 12345, 256, 64 * 123456 + 1, -7, 3, 0x8000, 0x80000, 0x0001)   # roll 256 units: a 6-decimal tie
top = msg(3, 0, 0, 0, 0, 0, 0, 0x10000, 0, 42)
q = msg(4, 1, -1, 0, 1, -1, 0, 0x4000, 0x0FFF, 0x8000)
bad_ck = SPEC[:-1] + bytes([0xD6])
flipped = SPEC[:5] + bytes([SPEC[5] ^ 0x01]) + SPEC[6:]
wrong_type = msg(1, 0, 0, 0, 0, 0, 0, 0, 0, 0, typ=0xD2)
poll = bytes([0xD0, 0x01, 0xD1]); poll += bytes([ck(poll)])

def rec(b): return struct.pack('>H', len(b)) + b
datagrams = [SPEC, neg, ext, mid, top, bad_ck, flipped, SPEC[:28], SPEC + b'\x00', b'', wrong_type, poll,
             bytes(range(100)), q]
open(D + 'freed_datagrams.bin', 'wb').write(b''.join(rec(d) for d in datagrams))
open(D + 'freed_datagrams_truncated.bin', 'wb').write(rec(SPEC) + rec(neg) + rec(q)[:12])

# Stream: valid frames separated by garbage, including stray 0xD1 bytes.
stream = [b'\x00\xff\x7e', SPEC, neg,                  # leading garbage, two back to back
          b'\xd1\x00\x12', ext,                       # stray 0xD1 three bytes before a frame
          poll, mid,                                  # a D0 poll command (its command byte is 0xD1)
          bad_ck, top,                                # a corrupted frame is garbage in a stream
          b'\xd1', q,                                 # a stray 0xD1 right before a frame
          b'\xd1\xd1\x55\xd1', SPEC,                  # several
          SPEC[:15]]                                  # cut off at the end
open(D + 'freed_stream.bin', 'wb').write(b''.join(stream))

# USB HID reports for the layout in captures/hid_layout.toml (report id 1; pan int32 x 0.0001 deg
# at 0, tilt int16 x 0.01 deg at 4, x float32 m at 6, zoom uint16 at 10; offsets after the id).
def hid(rid, pan, tilt, x, zoom):
    return bytes([rid]) + struct.pack('<ihfH', pan, tilt, x, zoom)
hid_reports = [
    hid(1, 900000, -3000, 1.5, 0x1234),          # 0: pan 90, tilt -30, x 1.5 m, zoom 4660
    hid(1, -1800000, 9000, -0.25, 0),            # 1: the extremes of pan and tilt
    hid(2, 0, 0, 0.0, 0),                         # 2: another report id
    hid(1, 1, 1, 0.0, 65535)[:8],                 # 3: short
    hid(1, 0, 0, float('nan'), 0),                # 4: not a number
    hid(1, 2147483647, -32768, 3.0e-7, 7) + b'\0' * 19,  # 5: padded to 32 bytes, int32 maximum
]
open(D + 'hid_reports.bin', 'wb').write(b''.join(rec(r) for r in hid_reports))
