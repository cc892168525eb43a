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

# Ascension Flock of Birds streams (protocols.md, Flock of Birds): 16-bit words sent lo, hi, 7 data
# bits per byte, the phasing bit (MSB) on the first byte of a record only. A word w is sent as
# lo = (w >> 2) & 0x7F, hi = (w >> 9) & 0x7F (w = int16(((lo & 0x7F) << 1 | hi << 8) << 1)).
def fob_record(words, address=None):
    out = bytearray()
    for k, w in enumerate(words):
        assert -32768 <= w <= 32764 and w % 4 == 0
        u = w & 0xFFFF
        out += bytes([((u >> 2) & 0x7F) | (0x80 if k == 0 else 0), (u >> 9) & 0x7F])
    if address is not None:
        out.append(address)
    return bytes(out)
assert fob_record([16384])[:2] == b'\x80\x20'      # the spec vector: 90 degrees as an angle
def fob_lost(r): return bytes([r[0] & 0x7F]) + r[1:]                  # the phasing bit lost
def fob_stray(r, at): return r[:at] + bytes([r[at] | 0x80]) + r[at + 1:]  # a stray high bit

# position-angles: x, y, z (36 in full scale), azimuth, elevation, roll (180 deg full scale).
A0 = fob_record([16384, -16384, 0, 16384, -8192, 0])          # 18, -18, 0 in; 90, -45, 0 deg
A1 = fob_record([-32768, 32764, -4, -32768, 32764, 4])        # the ends of the word
A2 = fob_record([8196, 4, 1000, 12344, -4, 2048])             # odd values
A3 = fob_record([0, 0, 0, 0, 0, 0])
angles = [b'\x00\x11\x7f', A0, A1,                            # leading garbage, two back to back
          A2[:7], A3,                                          # a record cut short by the next
          fob_stray(A2, 5), A0,                                # a stray high bit in a record
          fob_lost(A1), A2,                                    # a record that lost its phasing bit
          b'\x55\x2a', A3,
          A0[:4]]                                              # cut off at the end of the input
open(D + 'flock_angles.bin', 'wb').write(b''.join(angles))

# position-quaternion: x, y, z, qw, qx, qy, qz (w / 32768).
c45 = 23172                                                    # cos 45 deg, to a multiple of 4
Q0 = fob_record([0, 0, 0, 32764, 0, 0, 0])                     # identity (+1 saturates to 32764)
Q1 = fob_record([16384, 0, -16384, 16384, 16384, 16384, 16384])  # (0.5, 0.5, 0.5, 0.5)
Q2 = fob_record([-4, 4, 8192, c45, 0, 0, c45])                 # 90 deg about Z (azimuth 90)
Q3 = fob_record([0, 0, 0, -16384, 16384, -16384, 16384])       # negative components
Qbad = fob_record([0, 0, 0, 16384, 16384, 16384, 0])           # |q| = 0.866: bad quaternion
quaternion = [Q0, Q1, b'\x01\x02\x03', Q2, Qbad, Q3[:9], Q1, fob_lost(Q2), Q3, Q0[:13]]
open(D + 'flock_quaternion.bin', 'wb').write(b''.join(quaternion))

# Group mode (position-angles-group): each record followed by its bird's address byte.
G = [fob_record([4096 * a, -4096 * a, 400 * a, 1024 * a, -1024 * a, 512 * a], a) for a in (1, 2, 3)]
group = [G[0], G[1], G[2],
         fob_record([0] * 6, 0),                               # address 0: not a bus address
         fob_record([0] * 6, 31),                              # 31: beyond the bus
         fob_record([4, 4, 4, 4, 4, 4]) + b'\x82',             # an address byte with the phasing bit
         G[1], b'\x00', G[2][:12], G[0]]                       # the address byte missing
open(D + 'flock_group.bin', 'wb').write(b''.join(group))

# position-quaternion-group-extended: the extended-range transmitter (144 in full scale).
X = [fob_record([16384, -16384, 8192, 32764, 0, 0, 0], 2),      # 72, -72, 36 in
     fob_record([-32768, 32764, 4, 0, 0, 0, -32768], 3)]        # -144 in; (0, 0, 0, -1)
open(D + 'flock_quaternion_group_extended.bin', 'wb').write(b''.join(X + [X[0][:5]]))

# OpenTrackIO datagrams (protocols.md, OpenTrackIO): a 16-byte big-endian header "OTrk", reserved,
# encoding, sequence u16, segment offset u32, last-segment bit + 15-bit length, Fletcher-16 over
# bytes 0..13 and the payload (mod 256, (sum2 << 8) | sum1; the draft variants swapped / mod 255).
# Payloads: JSON by Python's json module, CBOR by the tiny encoder below (floats as float64).
import json as otio_json
def otio_fletcher(data, variant='fletcher16'):
    m = 255 if variant == 'fletcher16-mod255' else 256
    s1 = s2 = 0
    for b in data:
        s1 = (s1 + b) % m; s2 = (s2 + s1) % m
    return (s1 << 8 | s2) if variant == 'fletcher16-swapped' else (s2 << 8 | s1)
def otio_dgram(payload, seq, offset=0, last=True, enc=1, variant='fletcher16', ident=b'OTrk', length=None):
    n = len(payload) if length is None else length
    h = ident + bytes([0, enc]) + struct.pack('>HIH', seq, offset, (0x8000 if last else 0) | n)
    return h + struct.pack('>H', otio_fletcher(h + payload, variant)) + payload
assert otio_dgram(b'{}', 0)[:16] == bytes.fromhex('4f 54 72 6b 00 01 00 00 00 00 00 00 80 02 0b fb')
def otio_cbor(v):
    def head(major, n):
        if n < 24: return bytes([major << 5 | n])
        for ai, size in ((24, 1), (25, 2), (26, 4), (27, 8)):
            if n < 1 << (8 * size): return bytes([major << 5 | ai]) + n.to_bytes(size, 'big')
    if v is True: return b'\xf5'
    if v is False: return b'\xf4'
    if v is None: return b'\xf6'
    if isinstance(v, int): return head(0, v) if v >= 0 else head(1, -1 - v)
    if isinstance(v, float): return b'\xfb' + struct.pack('>d', v)
    if isinstance(v, str): b = v.encode(); return head(3, len(b)) + b
    if isinstance(v, list): return head(4, len(v)) + b''.join(otio_cbor(x) for x in v)
    if isinstance(v, dict): return head(5, len(v)) + b''.join(otio_cbor(k) + otio_cbor(x) for k, x in v.items())
    raise TypeError(v)
def otio_j(doc): return otio_json.dumps(doc, separators=(',', ':')).encode()
def otio_tf(x, y, z, pan, tilt, roll, id=None):
    t = {'translation': {'x': x, 'y': y, 'z': z}, 'rotation': {'pan': pan, 'tilt': tilt, 'roll': roll}}
    if id is not None: t = {'id': id, **t}
    return t
OTIO_PROTOCOL = {'name': 'OpenTrackIO', 'version': [1, 0, 0]}
otio_static = {'static': {'camera': {'activeSensorPhysicalDimensions': {'width': 36.0, 'height': 24.0},
                                     'activeSensorResolution': {'width': 3840, 'height': 2160}, 'make': 'vset'}}}
otio_full = {'protocol': OTIO_PROTOCOL, 'sourceNumber': 1,
             'timing': {'mode': 'internal', 'sampleRate': {'num': 60000, 'denom': 1001},
                        'sampleTimestamp': {'seconds': 1718806554, 'nanoseconds': 500000000}, 'sequenceNumber': 2,
                        'synchronization': {'locked': True, 'present': True, 'source': 'ptp'},
                        'timecode': {'hours': 1, 'minutes': 2, 'seconds': 3, 'frames': 4,
                                     'frameRate': {'num': 30000, 'denom': 1001}}},
             'transforms': [otio_tf(1.5, -2.0, 1.2, 30.0, -5.0, 0.0, 'Camera')],
             'lens': {'pinholeFocalLength': 18.0, 'focusDistance': 3.5, 'fStop': 2.8, 'encoders': {'zoom': 0.5}}}
otio_two = {'sourceNumber': 1, 'timing': {'sequenceNumber': 3, 'sampleTimestamp': {'seconds': 0, 'nanoseconds': 7}},
            'transforms': [otio_tf(1.0, 2.0, 0.0, 90.0, 0.0, 0.0, 'Stage'), otio_tf(0.0, 1.5, 0.25, 0.0, -10.5, 0.0)],
            'lens': {'pinholeFocalLength': 50.0, 'fStop': 4.0}}
otio_neg = {'transforms': [otio_tf(-0.001, 123.456789, -7.25, -179.5, 45.0, -12.25, 'Cam \u00e9 "q"')],
            'lens': {'pinholeFocalLength': 12.5, 'focusDistance': 0.35},
            'unknownMember': {'x': [1, None]}}
otio_big = dict(otio_full, timing=dict(otio_full['timing'], sequenceNumber=4), **otio_static)
otio_big_bytes = otio_j(otio_big)
assert len(otio_big_bytes) > 600
big_segs = [otio_dgram(otio_big_bytes[o:o + 300], 4, o, o + 300 >= len(otio_big_bytes))
            for o in range(0, len(otio_big_bytes), 300)]
assert len(big_segs) == 3
s5 = otio_j(dict(otio_full, timing={'sequenceNumber': 5}))
s6 = otio_cbor(dict(otio_two, timing={'sequenceNumber': 6}))
bad_ck = bytearray(otio_dgram(otio_j(otio_full), 7)); bad_ck[30] ^= 0x01
s9 = otio_j(dict(otio_full, timing={'sequenceNumber': 9}))
otio_datagrams = [
    otio_dgram(b'{}', 0),                                             # 0 the spec vector: no transform
    otio_dgram(otio_j(otio_static), 1),                               # 1 static only
    otio_dgram(otio_j(otio_full), 2),                                 # 2 a full JSON sample
    otio_dgram(otio_cbor(otio_two), 3, enc=2),                        # 3 CBOR, two transforms
    otio_dgram(otio_cbor(otio_two), 3, enc=2),                        # 4 the same again: duplicate
    big_segs[2], big_segs[0], big_segs[1],                            # 5-7 segments out of order
    otio_dgram(s5[:100], 5, 0, False),                                # 8 half of 5 ...
    otio_dgram(s6, 6, enc=2),                                         # 9 ... abandoned by 6
    otio_dgram(s5[100:], 5, 100, True),                               # 10 the rest of 5: stale
    bytes(bad_ck),                                                    # 11 bad checksum
    otio_dgram(b'{}', 8, ident=b'OTRK'),                              # 12 bad identifier
    otio_dgram(b'{}', 8)[:10],                                        # 13 short header
    b'',                                                              # 14 empty: short header
    otio_dgram(b'{}', 8, length=3),                                   # 15 length mismatch
    otio_dgram(b'{}', 8, enc=3),                                      # 16 unsupported encoding
    otio_dgram(b'{}', 8, enc=0x81),                                   # 17 vendor-specific
    otio_dgram(b'{"transforms": [', 10),                              # 18 malformed: not JSON
    otio_dgram(otio_j({'transforms': [{'translation': {'x': 0, 'y': 0, 'z': 0},
                                       'rotation': {'pan': '90', 'tilt': 0, 'roll': 0}}]}), 11),  # 19 pan a string
    otio_dgram(otio_j({'transforms': [{'rotation': {'pan': 0, 'tilt': 0, 'roll': 0}}]}), 12),  # 20 no translation
    otio_dgram(b'\xff', 13, enc=2),                                   # 21 not CBOR
    otio_dgram(otio_j([1, 2]), 14),                                   # 22 not an object
    otio_dgram(s9[:50], 9, 0, False),                                 # 23 9 begins
    otio_dgram(s9[40:60], 9, 40, False),                              # 24 overlapping
    otio_dgram(b'', 9, 50, False),                                    # 25 bad segment (empty, not last)
    otio_dgram(s9[50:], 9, 50, True),                                 # 26 9 complete
    otio_dgram(s9[:50], 15, 0, False),                                # 27 15 begins
    otio_dgram(s9[60:], 15, 60, True),                                # 28 last segment
    otio_dgram(b'x', 15, 1000, False),                                # 29 beyond the last: out of range
    otio_dgram(b'x', 15, 0x7FFFFFFF, True),                           # 30 payload too large (15 given up)
    otio_dgram(otio_j(otio_neg), 16),                                 # 31 negatives, unicode, unknown members
    otio_dgram(otio_j({'timing': {'sequenceNumber': 17}}), 17),       # 32 no transform
    otio_dgram(otio_j(dict(otio_neg, timing={'sequenceNumber': 99})), 16),  # 33 sequence 16 again: whole, taken
    otio_dgram(s9[:50], 18, 0, False),                                # 34 left incomplete at the end
]
open(D + 'opentrackio_datagrams.bin', 'wb').write(b''.join(rec(d) for d in otio_datagrams))
# The early draft's byte order, decoded with --profile fletcher16-swapped (and without: bad checksums).
otio_swapped = [otio_dgram(otio_j(otio_full), 1, variant='fletcher16-swapped'),
                otio_dgram(otio_cbor(otio_two), 2, enc=2, variant='fletcher16-swapped'),
                otio_dgram(b'{}', 0)]  # the standard checksum: bad under the swapped profile
open(D + 'opentrackio_swapped.bin', 'wb').write(b''.join(rec(d) for d in otio_swapped))
# A pending segment, then a record cut short: the incomplete payload is reported, exit status 1.
otio_cut = rec(otio_dgram(otio_j(otio_full), 1)) + rec(otio_dgram(s9[:50], 2, 0, False))
otio_cut += rec(otio_dgram(otio_j(otio_full), 3))[:20]
open(D + 'opentrackio_truncated.bin', 'wb').write(otio_cut)

# Modbus (protocols.md, Modbus encoders; the Modbus application protocol and its serial line
# guide): RTU frames are slave, function, data, CRC-16 (poly 0xA001 reflected, init 0xFFFF, low
# byte first); TCP ADUs are transaction, protocol 0, length (unit + PDU), unit, PDU. The register
# map of these captures is captures/modbus_map.toml; the values below are computed by hand there.
def mb_crc(b):
    c = 0xFFFF
    for x in b:
        c ^= x
        for _ in range(8):
            c = (c >> 1) ^ 0xA001 if c & 1 else c >> 1
    return bytes([c & 0xFF, c >> 8])
def mb_rtu(*b): b = bytes(b); return b + mb_crc(b)
assert mb_rtu(0x11, 0x03, 0x00, 0x6B, 0x00, 0x03).hex() == '1103006b00037687'   # the published example
assert mb_rtu(0x01, 0x83, 0x02).hex() == '018302c0f1'
def mb_regs(*w): return b''.join(struct.pack('>H', x) for x in w)
def mb_read(slave, fn, addr, n): return mb_rtu(slave, fn, addr >> 8, addr & 255, n >> 8, n & 255)
def mb_resp(slave, fn, data): return mb_rtu(slave, fn, len(data), *data)
# Holding 0..4: pan 0x0004 0000 (2^18 of 2^20 counts: 90 deg), tilt 0xF448 (-3000: -30.00 deg),
# zoom 0x8000 (32768: 32.5 deg on 0..65536 -> 60..5), roll 0x0032 (50: 0.50 deg).
MB_H = mb_regs(0x0004, 0x0000, 0xF448, 0x8000, 0x0032)
# Input 0..3: height 0x0002 49F0 low word first (150000: 1.5 m), y 0xFFFF 9E58 (-25000: -2.5 m).
MB_I = mb_regs(0x49F0, 0x0002, 0xFFFF, 0x9E58)
# Holding 0..4, wrapped and negative: pan 0xFFF4 0000 (-786432: -0.75 turn = 90 deg), tilt 0x8AD0
# (-30000: -300 deg = 60 deg), zoom 0xFFFF (hfov 5.000839), roll 0x4650 (18000: +180, not -180).
MB_H2 = mb_regs(0xFFF4, 0x0000, 0x8AD0, 0xFFFF, 0x4650)
mb_bad = bytearray(mb_resp(1, 3, MB_H)); mb_bad[-1] ^= 0x40
modbus_rtu = [
    mb_read(1, 3, 0, 5), mb_resp(1, 3, MB_H),            # 0, 1 holding 0..4 and its answer
    mb_read(1, 4, 0, 4), mb_resp(1, 4, MB_I),            # 2, 3 input 0..3
    b'\x00\xff\x7e',                                     # garbage
    mb_read(1, 3, 0, 5), bytes(mb_bad),                  # 4, then a response with a bad CRC
    mb_read(1, 3, 0, 5), mb_rtu(0x01, 0x83, 0x02),       # 5, 6 illegal data address
    mb_read(1, 3, 0, 5), mb_resp(1, 3, MB_H2),           # 7, 8 wrapped values
    mb_read(1, 3, 0, 5), mb_resp(1, 3, mb_regs(0x4000, 0xF448)),  # 9, 10 a count that does not match
    mb_read(2, 3, 0, 1), mb_resp(2, 3, mb_regs(0x1234)), # 11, 12 another slave
    mb_rtu(0x01, 0x06, 0x00, 0x10, 0x00, 0x03), mb_rtu(0x01, 0x06, 0x00, 0x10, 0x00, 0x03),  # 13, 14 write + echo
    mb_rtu(0x01, 0x10, 0x00, 0x01, 0x00, 0x02, 0x04, 0x00, 0x0A, 0x01, 0x02),  # 15 write two registers
    mb_rtu(0x01, 0x10, 0x00, 0x01, 0x00, 0x02),          # 16 its answer
    mb_read(1, 4, 0, 4), mb_resp(1, 4, MB_I)[:6],        # 17, then an answer cut short
    mb_read(1, 4, 0, 4), mb_resp(1, 4, MB_I),            # 18, 19
    mb_read(1, 3, 0, 5)[:5],                             # a request cut off at the end
]
assert mb_rtu(0x01, 0x10, 0x00, 0x01, 0x00, 0x02, 0x04, 0x00, 0x0A, 0x01, 0x02)[-2:] == b'\x92\x30'
open(D + 'modbus_rtu.bin', 'wb').write(b''.join(modbus_rtu))
def mb_adu(tid, unit, pdu, proto=0, length=None):
    n = len(pdu) + 1 if length is None else length
    return struct.pack('>HHHB', tid, proto, n, unit) + pdu
def mb_pdu_read(fn, addr, n): return struct.pack('>BHH', fn, addr, n)
def mb_pdu_resp(fn, data): return bytes([fn, len(data)]) + data
modbus_tcp = [
    mb_adu(1, 1, mb_pdu_read(3, 0, 5)), mb_adu(1, 1, mb_pdu_resp(3, MB_H)),   # 0, 1
    mb_adu(2, 1, mb_pdu_read(4, 0, 4)),                                        # 2
    mb_adu(3, 1, bytes([0x84, 0x02])),                                         # 3 an exception, no request seen
    mb_adu(2, 1, mb_pdu_resp(4, MB_I)),                                        # 4 answers 2, after 3
    mb_adu(4, 1, mb_pdu_read(3, 0, 5), length=7),                              # 5 wrong length
    mb_adu(5, 1, mb_pdu_read(3, 0, 5), proto=1),                               # 6 bad protocol id
    bytes([0x00, 0x06, 0x00, 0x00, 0x00]),                                     # 7 too short
    mb_adu(6, 1, bytes([0x03, 0x05, 0x00, 0x01, 0x02, 0x03, 0x04])),          # 8 odd register byte count
    mb_adu(99, 1, mb_pdu_resp(3, MB_H2)),                                      # 9 a response to nothing
    mb_adu(7, 1, mb_pdu_read(3, 0, 5)), mb_adu(7, 1, mb_pdu_resp(3, MB_H2)),   # 10, 11
]
open(D + 'modbus_tcp.bin', 'wb').write(b''.join(rec(d) for d in modbus_tcp))

# ---- slcan (Lawicel ASCII) and candump -L captures of a CANopen CiA 406 encoder bus ----
# Lines written from shared/reference/protocols.md and CiA 301 by hand, not by drivers/slcan.cpp.
def sl(cid, data=(), ts=None, ext=False, rtr=False, dlc=None):
    kind = ('R' if ext else 'r') if rtr else ('T' if ext else 't')
    s = kind + ('%08X' % cid if ext else '%03X' % cid) + '%X' % (len(data) if dlc is None else dlc)
    if not rtr:
        s += ''.join('%02X' % b for b in data)
    if ts is not None:
        s += '%04X' % ts
    return (s + '\r').encode()
def le32(v): return list(struct.pack('<I', v))
assert sl(0x185, [0x45, 0x23, 0x01, 0x00]) == b't185445230100\r'  # the reference's own example
slcan_stream = [
    b'C\r', b'\x07',                                     # close; the adapter was closed: BEL
    b'S6\r', b'\r', b'Z1\r', b'\r', b'O\r', b'\r',       # 500 kbit/s, timestamps on, open
    sl(0x705, [0x00], ts=100),                           # node 5 boots
    sl(0x605, [0x2B, 0x00, 0x62, 0x00, 0x0A, 0, 0, 0]), b'z\r',   # SDO write 0x6200 = 10 ms
    sl(0x585, [0x60, 0x00, 0x62, 0x00, 0, 0, 0, 0], ts=101),      # its confirmation
    sl(0x605, [0x40, 0x01, 0x60, 0x00, 0, 0, 0, 0]), b'z\r',      # SDO read 0x6001
    sl(0x585, [0x43, 0x01, 0x60, 0x00] + le32(16384), ts=102),    # 16384 steps per revolution
    sl(0x605, [0x40, 0x34, 0x12, 0x00, 0, 0, 0, 0]), b'z\r',      # SDO read of a missing object
    sl(0x585, [0x80, 0x34, 0x12, 0x00] + le32(0x06020000), ts=103),  # abort: object does not exist
    sl(0x000, [0x01, 0x05]), b'z\r',                     # NMT start node 5
    sl(0x705, [0x05], ts=104),                           # heartbeat: operational
    sl(0x185, [0x45, 0x23, 0x01, 0x00]),                 # TPDO1 position 0x00012345
    sl(0x185, le32(0xFFFFFFFF), ts=0xEA5F),              # the largest position, the last stamp
    sl(0x185, le32(7), ts=0),                            # after the wrap to 0
    sl(0x080, [], ts=1),                                 # SYNC
    sl(0x085, [0x10, 0x42, 0x09, 1, 2, 3, 4, 5], ts=2),  # EMCY 0x4210, register 0x09
    sl(0x285, [1, 2, 3, 4, 5, 6]),                       # TPDO2
    sl(0x186, [0x10, 0x00]),                             # a 2-byte TPDO1: no position
    sl(0x1ABCDEF0, [0xDE, 0xAD], ext=True),              # a 29-bit frame: not CANopen
    sl(0x705, rtr=True, dlc=1),                          # a remote frame (node guarding)
    sl(0x1FFFFFFF, rtr=True, ext=True, dlc=0, ts=5),
    b'F\r', b'FA0\r', b'V\r', b'V1013\r', b'N\r', b'NA123\r', b'L\r', b'Z0\r', b'Z\r',
    b'\x55\xaa\x13' + sl(0x185, le32(1024)),            # garbage in front of a frame
    b't18G445230100\r',                                  # bad hex (id)
    b't1859\r',                                          # wrong length: DLC 9
    b't1854452301\r',                                    # wrong length: 3 of 4 bytes
    b't8000\r',                                          # bad id: 0x800 in 11 bits
    b't0800EA60\r',                                      # bad timestamp: 60000
    b'x1234\r',                                          # malformed
    b't18\x07',                                          # a line cut short by a BEL
    b'\r\n',                                             # an OK reply written as CR LF
    b'#' * 70 + b'\r',                                   # 70 bytes without a CR: overlong
    sl(0x181, le32(0x00012345)),                         # found again straight after
    sl(0x705, [0x7F]), sl(0x705, [0x04]), sl(0x705, [0x06]), sl(0x705, [0x05, 0x00]),
    sl(0x000, [0x81, 0x00]), sl(0x000, [0x01]),          # reset all nodes; NMT cut short
    sl(0x601, [0x2F, 0x00, 0x20, 0x00, 0xAB, 0, 0, 0]),  # 1-byte SDO write
    sl(0x581, [0x41, 0x08, 0x10, 0x00, 0x2C, 0x01, 0, 0]),  # a segmented upload of 300 bytes
    sl(0x581, [0x60, 0x00, 0x62]),                       # an SDO frame that is not 8 bytes
    sl(0x081, [0x00]),                                   # EMCY cut short
    sl(0x100, [1, 2, 3, 4, 5, 6]), sl(0x7E5, [0x04]),   # TIME; LSS (other)
    b't1854452',                                         # cut off at the end
]
open(D + 'slcan_stream.bin', 'wb').write(b''.join(slcan_stream))
candump_log = [
    '(1436509052.249713) can0 185#45230100',
    '(1436509052.259713) can0 000#0105',
    '(1436509052.269713) can0 605#2B0062000A000000',
    '(1436509052.279713) can0 585#6000620000000000',
    '(1436509052.289713) can0 705#00',
    '(1436509052.299713) can0 080#',
    '(1436509052.309713) can0 085#1042090102030405',
    '(1436509052.319713) can0 1ABCDEF0#DEAD',
    '(1436509052.329713) can0 705#R',
    '(1436509052.339713) can0 705#R1',
    '(0.000001) vcan0 181#FFFFFFFF',
    '(1436509052.349713) slcan0 185#45.23.01.00 R',
    '',
    '(1436509052.359713) can0 123##1AA',
    '(1436509052.369713) can0 12#00',
    '(1436509052.379713) can0 800#00',
    '(1436509052.389713) can0 185#4G',
    '(1436509052.399713) can0 185#010203040506070809',
    'not a log line',
    '(1436509052.409713) can0 585#4301600000400000',
]
open(D + 'canopen_candump.bin', 'w').write('\n'.join(candump_log))  # the last line has no newline
