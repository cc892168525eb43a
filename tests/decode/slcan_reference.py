# Independent reference decoder for `vset-decode --protocol slcan` (stream) and `--protocol
# candump` (log), written from shared/reference/protocols.md (slcan, CiA 406), CiA 301 (the
# predefined connection set, NMT, SDO, EMCY, heartbeat) and can-utils' candump -L format, and from
# the output format in `vset-decode --help` -- not from the C++ code.
#   python3 reference_decoder.py slcan|candump CAPTURE
# Also: python3 slcan_reference.py log2asc CAPTURE  -- can-utils' log2asc reads the candump
# capture's valid lines, and the frames it writes must be the frames decoded here (exit 77 when
# log2asc is missing).
import re
import subprocess
import sys

HEX = '0123456789abcdefABCDEF'
RATES = [10000, 20000, 50000, 100000, 125000, 250000, 500000, 800000, 1000000]
NMT = {0x01: 'start', 0x02: 'stop', 0x80: 'enter pre-operational', 0x81: 'reset node',
       0x82: 'reset communication'}
STATES = {0x00: 'boot-up', 0x04: 'stopped', 0x05: 'operational', 0x7F: 'pre-operational'}


def hexbytes(b):
    return ' '.join('%02x' % x for x in b[:64]) + (' ...' if len(b) > 64 else '')


def ishex(s):
    return all(c in HEX for c in s)


def le(b):
    return sum(x << (8 * i) for i, x in enumerate(b))


def cob(cid):
    """(function, node, pdo) by the predefined connection set."""
    if cid == 0x000: return 'nmt', 0, 0
    if cid == 0x080: return 'sync', 0, 0
    if cid == 0x100: return 'time', 0, 0
    node, fn = cid & 0x7F, cid >> 7
    if node == 0: return 'other', 0, 0
    table = {1: ('emcy', 0), 3: ('tpdo', 1), 5: ('tpdo', 2), 7: ('tpdo', 3), 9: ('tpdo', 4),
             4: ('rpdo', 1), 6: ('rpdo', 2), 8: ('rpdo', 3), 10: ('rpdo', 4),
             11: ('sdo_response', 0), 12: ('sdo_request', 0), 14: ('heartbeat', 0)}
    if fn not in table: return 'other', 0, 0
    name, pdo = table[fn]
    return name, node, pdo


def sdo(data, server):
    if len(data) != 8:
        return ',"sdo":"invalid"'
    cs = data[0] >> 5
    index, sub = data[1] | data[2] << 8, data[3]
    tail = ',"index":"0x%04X","subindex":%d' % (index, sub)
    if cs == 4:
        return ',"sdo":"abort"' + tail + ',"abort_code":"0x%08X"' % le(data[4:8])
    # initiate download (client ccs 1) / initiate upload response (server scs 2) carry data
    carries = (not server and cs == 1) or (server and cs == 2)
    if carries:
        e, s, n = data[0] >> 1 & 1, data[0] & 1, data[0] >> 2 & 3
        if not e:
            return ',"sdo":"segmented"' + tail
        size = 4 - n if s else 4
        return ',"sdo":"%s"' % ('download' if not server else 'upload') + tail + \
            ',"size":%d,"value":%d' % (size, le(data[4:4 + size]))
    if not server and cs == 2: return ',"sdo":"upload"' + tail
    if server and cs == 3: return ',"sdo":"download_ack"' + tail
    if cs in ((0, 3, 5, 6) if not server else (0, 1, 5, 6)): return ',"sdo":"segmented"' + tail
    return ',"sdo":"unknown"'


def frame(cid, ext, rtr, dlc, data):
    s = ',"id":"%s","ext":%s,"rtr":%s,"dlc":%d,"data":"%s"' % (
        ('0x%08X' if ext else '0x%03X') % cid, 'true' if ext else 'false', 'true' if rtr else 'false', dlc,
        hexbytes(b'' if rtr else data))
    if ext:
        return s
    fn, node, pdo = cob(cid)
    s += ',"canopen":"%s"' % fn
    if pdo: s += ',"pdo":%d' % pdo
    if node: s += ',"node":%d' % node
    if rtr: return s
    if fn == 'nmt':
        if len(data) == 2:
            s += ',"command":"%s","target":%d' % (NMT.get(data[0], '0x%02X' % data[0]), data[1])
        else:
            s += ',"error":"wrong length"'
    elif fn == 'emcy':
        if len(data) >= 3:
            s += ',"error_code":"0x%04X","error_register":"0x%02X"' % (data[0] | data[1] << 8, data[2])
        else:
            s += ',"error":"wrong length"'
    elif fn == 'tpdo':
        if pdo == 1 and len(data) >= 4:
            s += ',"position":%d' % le(data[0:4])
    elif fn in ('sdo_request', 'sdo_response'):
        s += sdo(data, fn == 'sdo_response')
    elif fn == 'heartbeat':
        if len(data) == 1:
            s += ',"state":"%s"' % STATES.get(data[0] & 0x7F, '0x%02X' % data[0])
        else:
            s += ',"error":"wrong length"'
    return s


def slcan_frame(line):
    """A t/T/r/R line: ('frame', fields) or ('reject', reason)."""
    k = line[0]
    ext, rtr = k in 'TR', k in 'rR'
    nid = 8 if ext else 3
    if len(line) < 2 + nid: return 'reject', 'malformed slcan line'
    if not ishex(line[1:1 + nid]) or not ishex(line[1 + nid]): return 'reject', 'bad hex'
    dlc = int(line[1 + nid], 16)
    if dlc > 8: return 'reject', 'wrong length'
    rest = line[2 + nid:]
    ndig = 0 if rtr else 2 * dlc
    if len(rest) not in (ndig, ndig + 4): return 'reject', 'wrong length'
    if not ishex(rest): return 'reject', 'bad hex'
    cid = int(line[1:1 + nid], 16)
    data = bytes(int(rest[i:i + 2], 16) for i in range(0, ndig, 2))
    ts = None
    if len(rest) == ndig + 4:
        ts = int(rest[ndig:], 16)
        if ts > 0xEA5F: return 'reject', 'bad timestamp'
    if cid > (0x1FFFFFFF if ext else 0x7FF): return 'reject', 'bad id'
    s = ',"frame":"%s"' % k + frame(cid, ext, rtr, dlc, data)
    if ts is not None: s += ',"timestamp_ms":%d' % ts
    return 'frame', s


def slcan_whole(line):
    if line == '': return 'ok', ',"reply":"ok"'
    if line[0] in 'tTrR': return slcan_frame(line)
    fixed = {'z': ',"reply":"transmit ok"', 'Z': ',"reply":"transmit ok"', 'O': ',"command":"open"',
             'L': ',"command":"listen only"', 'C': ',"command":"close"', 'F': ',"command":"status"',
             'V': ',"command":"version"', 'N': ',"command":"serial number"',
             'Z0': ',"command":"timestamps","on":false', 'Z1': ',"command":"timestamps","on":true'}
    if line in fixed: return 'ok', fixed[line]
    if len(line) == 2 and line[0] == 'S' and line[1] in '012345678':
        return 'ok', ',"command":"bitrate","bitrate":%d' % RATES[int(line[1])]
    if line[0] == 'F' and len(line) == 3:
        if not ishex(line[1:]): return 'reject', 'bad hex'
        return 'ok', ',"reply":"status","flags":"0x%02X"' % int(line[1:], 16)
    if line[0] in 'Vv' and len(line) == 5 and all(' ' <= c <= '~' for c in line[1:]):
        return 'ok', ',"reply":"version","text":"%s"' % line[1:]
    if line[0] == 'N' and len(line) == 5 and all(' ' <= c <= '~' for c in line[1:]):
        return 'ok', ',"reply":"serial number","text":"%s"' % line[1:]
    return 'reject', 'malformed slcan line'


def slcan_lines(data):
    out, n = [], [0]
    def head(off):
        h = '{"n":%d,"offset":%d' % (n[0], off); n[0] += 1; return h
    def line(raw, off):
        text = raw.decode('latin-1')
        kind, s = slcan_whole(text)
        if kind == 'reject':
            # garbage in front of a frame: the first later t/T/r/R from which the rest is a frame
            for i in range(1, len(text)):
                if text[i] in 'tTrR':
                    k2, s2 = slcan_frame(text[i:])
                    if k2 == 'frame':
                        out.append('{"skipped":%d,"offset":%d}' % (i, off))
                        out.append(head(off + i) + s2 + '}')
                        return
            out.append(head(off) + ',"reject":"%s","length":%d,"bytes":"%s"}' % (s, len(raw), hexbytes(raw)))
        else:
            out.append(head(off) + s + '}')
    pending, start, after_cr, dropping = bytearray(), 0, False, False
    for i, b in enumerate(data):
        if b == 0x0A and after_cr:
            after_cr = False; continue
        after_cr = False
        if b in (0x0D, 0x07):
            if dropping:
                dropping = False; pending = bytearray()
            elif b == 0x0D:
                line(bytes(pending), start if pending else i); pending = bytearray()
            elif pending:
                line(bytes(pending), start); pending = bytearray()
            if b == 0x0D: after_cr = True
            else: out.append(head(i) + ',"reply":"error"}')
            continue
        if dropping: continue
        if not pending: start = i
        pending.append(b)
        if len(pending) > 60:  # twice the longest valid line: no CR in sight
            out.append(head(start) + ',"reject":"malformed slcan line","length":%d,"bytes":"%s"}' % (
                len(pending), hexbytes(bytes(pending))))
            dropping = True
    if pending:
        out.append('{"skipped":%d,"offset":%d}' % (len(pending), start))
    return out


CANDUMP = re.compile(r'^\((\d{1,12})\.(\d{1,9})\) +(\S+) +([^ ]+)( +[RT])?$')


def candump_parse(text):
    """(seconds, microseconds, interface, id, ext, rtr, dlc, data) or a reject reason."""
    t = text.rstrip('\r \t')
    m = CANDUMP.match(t)
    if not m: return 'malformed candump line'
    sec, frac, iface, fr = m.group(1), m.group(2), m.group(3), m.group(4)
    us = int((frac + '000000')[:6])
    if '#' not in fr: return 'malformed candump line'
    ident, body = fr.split('#', 1)
    if len(ident) not in (3, 8): return 'malformed candump line'
    if not ishex(ident): return 'bad hex'
    ext, cid = len(ident) == 8, int(ident, 16)
    if cid > (0x1FFFFFFF if ext else 0x7FF): return 'bad id'
    if body.startswith('#'): return 'CAN FD frame'
    if body[:1] in ('R', 'r'):
        d = body[1:]
        if d == '': return (int(sec), us, iface, cid, ext, True, 0, b'')
        if len(d) == 1 and d in '012345678': return (int(sec), us, iface, cid, ext, True, int(d), b'')
        return 'wrong length' if len(d) == 1 and d in HEX else 'malformed candump line'
    digits = body.replace('.', '')
    if not ishex(digits): return 'bad hex'
    if len(digits) % 2 or len(digits) > 16: return 'wrong length'
    data = bytes.fromhex(digits)
    return (int(sec), us, iface, cid, ext, False, len(data), data)


def candump_lines(data):
    out, n = [], 0
    lines = data.decode('latin-1').split('\n')
    if lines and lines[-1] == '': lines.pop()
    for no, text in enumerate(lines, 1):
        if text in ('', '\r'): continue
        r = candump_parse(text)
        head = '{"n":%d,"line":%d' % (n, no); n += 1
        if isinstance(r, str):
            out.append(head + ',"reject":"%s","text":"%s"}' % (r, text.replace('\\', '\\\\').replace('"', '\\"')))
        else:
            sec, us, iface, cid, ext, rtr, dlc, d = r
            out.append(head + ',"time_s":%d.%06d,"interface":"%s"' % (sec, us, iface) + frame(cid, ext, rtr, dlc, d) + '}')
    return out


def lines(fmt, data):
    return slcan_lines(data) if fmt == 'slcan' else candump_lines(data)


def log2asc_check(path):
    """can-utils' log2asc must read the same frames from the capture's valid lines."""
    try:
        subprocess.run(['log2asc'], capture_output=True)
    except FileNotFoundError:
        print('SKIP: log2asc (can-utils) not installed'); return 77
    frames, log = [], []
    for text in open(path, 'rb').read().decode('latin-1').split('\n'):
        r = candump_parse(text) if text else 'empty'
        if isinstance(r, str) or r[2] != 'can0':
            continue  # log2asc is told about can0 only
        frames.append(r); log.append('(%d.%06d) can0 %s' % (r[0], r[1], text.split(' ')[2]))
    p = subprocess.run(['log2asc', 'can0'], input='\n'.join(log) + '\n', capture_output=True, text=True)
    row = re.compile(r'^\s*[0-9.]+\s+1\s+([0-9A-F]+)(x?)\s+Rx\s+([dr])\s+(\d)((?:\s+[0-9A-F]{2})*)\s*$')
    got = [m for m in (row.match(l) for l in p.stdout.split('\n')) if m]
    if p.returncode != 0 or len(got) != len(frames):
        print('log2asc wrote %d frames for %d lines (exit %d):\n%s' % (len(got), len(frames), p.returncode, p.stdout))
        return 1
    bad = 0
    for m, f in zip(got, frames):
        mine = (f[3], f[4], f[5], f[6], list(f[7]))
        theirs = (int(m.group(1), 16), m.group(2) == 'x', m.group(3) == 'r', int(m.group(4)),
                  [int(x, 16) for x in m.group(5).split()])
        if mine != theirs:
            print('differs: ours %s, log2asc %s' % (mine, theirs)); bad += 1
    print('%d frames agree with log2asc' % (len(frames) - bad))
    return 1 if bad else 0


if __name__ == '__main__':
    if sys.argv[1] == 'log2asc':
        sys.exit(log2asc_check(sys.argv[2]))
    print('\n'.join(lines(sys.argv[1], open(sys.argv[2], 'rb').read())))
