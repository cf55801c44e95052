"""Exact on-the-wire length of Classical CAN and CAN FD data frames.

ISO 11898-1:2015. The frame's real bit sequence is built (SOF, arbitration
and control fields, data, CRC) and its dynamic stuff bits counted from the
actual bits, so the result is the frame's true length, not a bound.

Bit values: dominant = 0, recessive = 1. Transmitted as an error-active
node (ESI dominant), data frames only (RTR/RRS dominant).

Counted fields, in order (FD):
  SOF, ID[28:18], (SRR, IDE, ID[17:0] if extended), RRS, (IDE if base),
  FDF, res, BRS, ESI, DLC, data, fixed stuff bit, stuff count (3-bit Gray
  code + parity), CRC17/21 with a fixed stuff bit after every 4 bits of
  stuff count + CRC, CRC delimiter, ACK slot, ACK delimiter, EOF (7),
  intermission (3).
Classical: SOF, ID, (SRR, IDE, ID ext), RTR, IDE/r1, r0, DLC, data, CRC15,
  CRC delimiter, ACK slot, ACK delimiter, EOF (7), intermission (3).

The 3 intermission bits are counted, as Linux's can_frame_bits(...,
intermission=true) and CAN_FRAME_LEN_MAX do: they are the minimum gap from
one frame's SOF to the next, so back-to-back frames sum to bus time.
Bus idle beyond the intermission and overload/error frames are not counted.

Dynamic stuffing: after 5 equal consecutive bits (stuff bits included) a
complementary bit is inserted.
  * FD: from SOF to the end of the data field. A dynamic stuff bit that
    would fall right after the last data-field bit is not sent: the first
    fixed stuff bit takes its place (fixed stuffing has priority; the same
    rule is in the CTU CAN FD core and P. Molinaro's ISO frame generator).
  * Classical: from SOF to the end of the CRC sequence, including a stuff
    bit after the last CRC bit when the CRC ends with 5 equal bits.

CRC:
  * Classical: CRC15 (0x4599, init 0) over the unstuffed SOF..data bits.
  * FD: CRC17 (0x1685B, init 1<<16) for <= 16 data bytes, CRC21
    (0x102899, init 1<<20) above; over SOF..data *with* dynamic stuff
    bits, then the 4 stuff-count bits; fixed stuff bits are excluded.

Bit-rate split (FD with BRS): the rate switches at the sample point of BRS
and back at the sample point of the CRC delimiter. Both straddling bits are
counted at the nominal rate; ESI..last CRC bit (with their stuff bits, and
a stuff bit that follows BRS) at the data rate.
"""

from __future__ import annotations

import collections
import functools
from dataclasses import dataclass

# Legal payload length -> DLC code (ISO 11898-1 table 5).
_FD_DLC: dict[int, int] = {
    **{n: n for n in range(9)}, 12: 9, 16: 10, 20: 11, 24: 12, 32: 13, 48: 14, 64: 15,
}
FD_LENGTHS: tuple[int, ...] = tuple(_FD_DLC)

_SFF_MAX = 0x7FF
_EFF_MAX = 0x1FFFFFFF

# CRC delimiter, ACK slot, ACK delimiter, EOF (7), intermission (3).
_TRAILER_BITS = 1 + 1 + 1 + 7 + 3

# Kernel include/linux/can/length.h header sizes (SOF..DLC, no stuffing).
_HEADER_BITS = {(False, False): 19, (False, True): 39, (True, False): 22, (True, True): 41}

# Stuff count mod 8 -> 3-bit Gray code followed by its even-parity bit.
_STUFF_COUNT_CODE = tuple(
    (((n ^ (n >> 1)) << 1) | (bin(n ^ (n >> 1)).count("1") & 1)) for n in range(8)
)


@dataclass(frozen=True, slots=True)
class FrameBits:
    """Bit counts of one frame on the wire (intermission included)."""

    arbitration_bits: int  # sent at the nominal rate
    data_phase_bits: int  # sent at the data rate (0 unless FD with BRS)
    stuff_bits_dynamic: int
    stuff_bits_fixed: int
    total_bits: int
    crc: int  # the CRC sequence actually sent
    crc_width: int  # 15, 17 or 21


def frame_time_s(fb: FrameBits, nominal_bps: float, data_bps: float) -> float:
    """Seconds the frame occupies the bus, SOF to the end of intermission."""
    if nominal_bps <= 0 or data_bps <= 0:
        raise ValueError(f"bit rates must be > 0, got {nominal_bps}, {data_bps}")
    return fb.arbitration_bits / nominal_bps + fb.data_phase_bits / data_bps


# --------------------------------------------------------------------------- CRC


@dataclass(frozen=True, slots=True)
class _Crc:
    poly: int  # without the x^width term
    width: int
    init: int  # ISO 11898-1:2015 initial register
    table: tuple[int, ...]  # MSB-first byte table


def _make_crc(poly: int, width: int, init: int) -> _Crc:
    top, mask = 1 << (width - 1), (1 << width) - 1
    table = []
    for byte in range(256):
        reg = byte << (width - 8)
        for _ in range(8):
            reg = ((reg << 1) ^ poly) if reg & top else reg << 1
        table.append(reg & mask)
    return _Crc(poly, width, init, tuple(table))


_CRCS = {
    15: _make_crc(0x4599, 15, 0),
    17: _make_crc(0x1685B, 17, 1 << 16),
    21: _make_crc(0x102899, 21, 1 << 20),
}


def crc_bits(value: int, nbits: int, width: int, init: int | None = None) -> int:
    """CAN CRC (width 15, 17 or 21) of the nbits-long MSB-first bit string `value`.

    `init` defaults to the ISO 11898-1:2015 register start value.
    """
    c = _CRCS.get(width)
    if c is None:
        raise ValueError(f"CRC width must be 15, 17 or 21, got {width}")
    if nbits < 0 or value < 0 or value >> nbits:
        raise ValueError(f"value does not fit in {nbits} bits")
    mask, shift, poly, table = (1 << width) - 1, width - 8, c.poly, c.table
    reg = c.init if init is None else init
    lead = nbits & 7
    rest = nbits - lead
    head = value >> rest
    # Bits that do not fill a byte go first, one at a time.
    for i in range(lead - 1, -1, -1):
        fb = ((reg >> (width - 1)) ^ (head >> i)) & 1
        reg = (reg << 1) & mask
        if fb:
            reg ^= poly
    for byte in (value & ((1 << rest) - 1)).to_bytes(rest >> 3, "big"):
        reg = ((reg << 8) & mask) ^ table[((reg >> shift) ^ byte) & 0xFF]
    return reg


# ---------------------------------------------------------------------- stuffing
# Stuffer state = 5 * last_bit + (run_length - 1), run_length 1..5. A run of 5
# leaves the stuff bit *pending*: it is emitted before the next bit, so a chunk
# boundary (BRS | ESI, end of FD data) sees where the stuff bit really falls.


def _stuff_bit(state: int, bit: int) -> tuple[int, int, int, int]:
    """Feed one bit: (emitted bits, their count, stuff bits among them, state)."""
    last, run = divmod(state, 5)
    out, n, stuffed = 0, 0, 0
    if run == 4:  # run of 5: send the pending complement first
        last ^= 1
        out, n, stuffed, run = last, 1, 1, 0
    out, n = (out << 1) | bit, n + 1
    run = run + 1 if bit == last else 0
    return out, n, stuffed, 5 * bit + run


def _make_stuff_table() -> tuple[tuple[tuple[int, int, int, int], ...], ...]:
    rows = []
    for state in range(10):
        row = []
        for byte in range(256):
            s, out, n, stuffed = state, 0, 0, 0
            for i in range(7, -1, -1):
                o, k, c, s = _stuff_bit(s, (byte >> i) & 1)
                out, n, stuffed = (out << k) | o, n + k, stuffed + c
            row.append((out, n, stuffed, s))
        rows.append(tuple(row))
    return tuple(rows)


_STUFF_TABLE = _make_stuff_table()
_AFTER_SOF = 0  # last bit dominant, run of 1


def _stuff(value: int, nbits: int, state: int, out: int, nout: int) -> tuple[int, int, int, int]:
    """Append `nbits` of `value` to the stuffed stream (out, nout).

    Returns (out, nout, stuff bits inserted, state).
    """
    stuffed = 0
    lead = nbits & 7
    rest = nbits - lead
    head = value >> rest
    for i in range(lead - 1, -1, -1):
        o, k, c, state = _stuff_bit(state, (head >> i) & 1)
        out, nout, stuffed = (out << k) | o, nout + k, stuffed + c
    table = _STUFF_TABLE
    for byte in (value & ((1 << rest) - 1)).to_bytes(rest >> 3, "big"):
        o, k, c, state = table[state][byte]
        out, nout, stuffed = (out << k) | o, nout + k, stuffed + c
    return out, nout, stuffed, state


def _stuff_pending(state: int) -> bool:
    return state % 5 == 4


# ------------------------------------------------------------------------ frames


def _check(arbitration_id: int, data_len: int, is_extended: bool, is_fd: bool) -> None:
    id_max = _EFF_MAX if is_extended else _SFF_MAX
    if not 0 <= arbitration_id <= id_max:
        kind = "29" if is_extended else "11"
        raise ValueError(f"arbitration_id {arbitration_id:#x} does not fit {kind} bits")
    if is_fd:
        if data_len not in _FD_DLC:
            raise ValueError(f"illegal CAN FD payload length {data_len}; legal: {FD_LENGTHS}")
    elif not 0 <= data_len <= 8:
        raise ValueError(f"illegal Classical CAN payload length {data_len}; legal: 0..8")


def frame_bits(
    arbitration_id: int, data: bytes | bytearray | memoryview, *, is_extended: bool, is_fd: bool, brs: bool = True
) -> FrameBits:
    """Exact wire length of a data frame. `brs` is ignored for Classical CAN."""
    return _frame_bits(arbitration_id, bytes(data), bool(is_extended), bool(is_fd), bool(brs))


@functools.lru_cache(maxsize=8192)
def _frame_bits(arbitration_id: int, data: bytes, is_extended: bool, is_fd: bool, brs: bool) -> FrameBits:
    # Cached: on a shared bus every receiver times the same frame (N nodes in one lock-step process,
    # a babbler's identical frames) and the stuff-bit walk costs about 30 us in Python. The result is
    # a frozen value of the arguments alone; an illegal length raises and is not cached.
    n = len(data)
    _check(arbitration_id, n, is_extended, is_fd)
    payload = int.from_bytes(data, "big")
    fb = (_fd_bits(arbitration_id, n, payload, is_extended, bool(brs)) if is_fd
          else _cc_bits(arbitration_id, n, payload, is_extended))
    _remember((arbitration_id, data, is_extended, is_fd, brs), (fb.arbitration_bits, fb.data_phase_bits))
    return fb


# Rate split of recently timed frames, whichever way they were timed (frame_bits or phase_bits): in a
# lock-step process the arbiter times a frame in full and the nodes then find its split here.
# 2048: a lock-step cycle's frames (64 CAVs and a babbler: under 1,000) for two cycles; oldest out first.
_SPLITS: collections.OrderedDict[tuple[int, bytes, bool, bool, bool], tuple[int, int]] = collections.OrderedDict()
_SPLITS_MAX = 2048


def _remember(key: tuple[int, bytes, bool, bool, bool], split: tuple[int, int]) -> None:
    if len(_SPLITS) >= _SPLITS_MAX:
        try:
            _SPLITS.popitem(last=False)  # the oldest (a plain dict's first key is O(n) to find after deletes)
        except KeyError:  # another thread emptied it first
            pass
    _SPLITS[key] = split


def clear_caches() -> None:
    """Forget every frame timed so far (the caches are bounded; this is for measuring memory without them)."""
    _SPLITS.clear()
    _frame_bits.cache_clear()
    _fd_head.cache_clear()


def cache_sizes() -> dict[str, int]:
    return {"splits": len(_SPLITS), "frame_bits": _frame_bits.cache_info().currsize,
            "fd_head": _fd_head.cache_info().currsize}


def phase_bits(arbitration_id: int, data: bytes | bytearray | memoryview, *, is_extended: bool, is_fd: bool,
               brs: bool = True) -> tuple[int, int]:
    """(nominal-rate bits, data-rate bits) of a data frame, exact: what its bus time needs. Served from
    the frames timed recently; otherwise CAN FD frames are counted by `fd_phase_bits` (no bit string,
    no CRC) and Classical ones by `frame_bits`. ValueError for an illegal frame."""
    key = (arbitration_id, bytes(data), bool(is_extended), bool(is_fd), bool(brs))
    split = _SPLITS.get(key)
    if split is None:
        if is_fd:
            split = fd_phase_bits(arbitration_id, key[1], is_extended=key[2], brs=key[4])
            _remember(key, split)
        else:
            fb = _frame_bits(*key)
            split = (fb.arbitration_bits, fb.data_phase_bits)
    return split


def _fd_bits(can_id: int, n: int, payload: int, ext: bool, brs: bool) -> FrameBits:
    # Nominal-rate part after SOF: identifier ... BRS.
    tail = 0b0100 | int(brs)  # (RRS, IDE)=00 or RRS=0, then FDF=1, res=0, BRS
    if ext:
        arb = ((((can_id >> 18) << 2 | 0b11) << 18 | (can_id & 0x3FFFF)) << 4) | tail
        arb_len = 11 + 2 + 18 + 4
    else:
        arb, arb_len = (can_id << 5) | tail, 11 + 5
    out, nout, dyn_arb, state = _stuff(arb, arb_len, _AFTER_SOF, 0, 1)
    # Data-rate part: ESI=0, DLC, data. Dynamic stuffing ends with the data field.
    ctrl_len = 5 + 8 * n
    out, nout, dyn_data, state = _stuff((_FD_DLC[n] << (8 * n)) | payload, ctrl_len, state, out, nout)
    # A pending stuff bit here is replaced by the first fixed stuff bit: not sent.
    dyn = dyn_arb + dyn_data
    width = 17 if n <= 16 else 21
    crc = crc_bits((out << 4) | _STUFF_COUNT_CODE[dyn & 7], nout + 4, width)
    fixed = 1 + (4 + width) // 4  # one before the stuff count, one per 4 bits after
    fast = ctrl_len + dyn_data + 4 + width + fixed  # ESI .. last CRC bit
    slow = 1 + arb_len + dyn_arb + _TRAILER_BITS  # SOF .. BRS, CRC delimiter .. IFS
    total = slow + fast
    if not brs:
        slow, fast = total, 0
    return FrameBits(slow, fast, dyn, fixed, total, crc, width)


# Stuff bits only, per (stuffer state, byte): what a length needs. In CAN FD the CRC is not
# dynamically stuffed, so a frame's length depends on its stuff-bit count alone, not on the CRC.
_STUFF_COUNT: tuple[tuple[int, int], ...] = tuple((c, s) for row in _STUFF_TABLE for (_, _, c, s) in row)


def fd_phase_bits(arbitration_id: int, data: bytes | bytearray | memoryview, *, is_extended: bool,
                  brs: bool = True) -> tuple[int, int]:
    """(nominal-rate bits, data-rate bits) of a CAN FD data frame: `frame_bits`'s split, exact,
    without building the stuffed bit string or its CRC (about 3x cheaper: a receiver counts every
    frame it sees, a babbler's too)."""
    n = len(data)
    slow, fast, state = _fd_head(arbitration_id, n, bool(is_extended), bool(brs))
    table = _STUFF_COUNT
    for byte in data:
        c, state = table[state * 256 + byte]
        fast += c
    return (slow, fast) if brs else (slow + fast, 0)


@functools.lru_cache(maxsize=1024)
def _fd_head(can_id: int, n: int, ext: bool, brs: bool) -> tuple[int, int, int]:
    """Everything of an FD frame's length but the data bytes' stuff bits: (nominal bits, data-rate bits
    before those, stuffer state after the DLC). One value per ID and length: a bus has few of them."""
    _check(can_id, n, ext, True)
    tail = 0b0100 | int(brs)
    if ext:
        arb = ((((can_id >> 18) << 2 | 0b11) << 18 | (can_id & 0x3FFFF)) << 4) | tail
        arb_len = 11 + 2 + 18 + 4
    else:
        arb, arb_len = (can_id << 5) | tail, 11 + 5
    _, _, dyn_arb, state = _stuff(arb, arb_len, _AFTER_SOF, 0, 1)
    _, _, dyn_ctrl, state = _stuff(_FD_DLC[n], 5, state, 0, 0)  # ESI (0) and the DLC
    width = 17 if n <= 16 else 21
    fast = 5 + 8 * n + dyn_ctrl + 4 + width + 1 + (4 + width) // 4  # ESI .. last CRC bit, data stuffing apart
    return 1 + arb_len + dyn_arb + _TRAILER_BITS, fast, state


def _cc_bits(can_id: int, n: int, payload: int, ext: bool) -> FrameBits:
    dlc = n
    if ext:  # SRR=1, IDE=1, RTR=0, r1=0, r0=0
        hdr = ((((can_id >> 18) << 2 | 0b11) << 18 | (can_id & 0x3FFFF)) << 7) | dlc
        hdr_len = 11 + 2 + 18 + 3 + 4
    else:  # RTR=0, IDE=0, r0=0
        hdr, hdr_len = (can_id << 7) | dlc, 11 + 3 + 4
    body_len = hdr_len + 8 * n
    body = (hdr << (8 * n)) | payload
    crc = crc_bits(body, 1 + body_len, 15)  # SOF is a leading 0 bit
    _, _, dyn, state = _stuff((body << 15) | crc, body_len + 15, _AFTER_SOF, 0, 1)
    if _stuff_pending(state):  # CRC ended on 5 equal bits: stuffed before the delimiter
        dyn += 1
    total = 1 + body_len + 15 + dyn + _TRAILER_BITS
    return FrameBits(total, 0, dyn, 0, total, crc, 15)


# ------------------------------------------------------------------------ bounds


def no_stuffing_bits(data_len: int, *, is_extended: bool, is_fd: bool) -> int:
    """Frame bits with no dynamic stuff bits (FD fixed stuff bits included).

    Linux can_frame_bits(is_fd, is_eff, false, true, len).
    """
    _check(0, data_len, is_extended, is_fd)
    header = _HEADER_BITS[(is_fd, is_extended)] + 8 * data_len
    if is_fd:
        crc_field = 28 if data_len <= 16 else 33  # stuff count+CRC+delimiter+fixed stuff
    else:
        crc_field = 16  # CRC15 + delimiter
    return header + crc_field + _TRAILER_BITS - 1  # delimiter already in crc_field


def worst_case_bits(data_len: int, *, is_extended: bool, is_fd: bool) -> int:
    """Upper bound with dynamic stuffing: Linux can_frame_bits(..., true, true, len).

    The kernel's can_bitstuffing_len(n) = n + (n - 1) / 4 is applied to the
    stuffed region (FD: SOF..data; Classical: SOF..CRC delimiter).
    """
    base = no_stuffing_bits(data_len, is_extended=is_extended, is_fd=is_fd)
    stuffed = _HEADER_BITS[(is_fd, is_extended)] + 8 * data_len + (0 if is_fd else 16)
    return base + (stuffed - 1) // 4
