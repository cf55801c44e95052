"""Exact CAN / CAN FD frame lengths vs. the Linux kernel's figures and a
bit-by-bit reference encoder.

Kernel figures, include/linux/can/length.h (2023 rework by V. Mailhol):
  can_frame_bits(is_fd, is_eff, bitstuffing, intermission=true, len) =
    Classical: stuffed(hdr + 8*len + 16) + 9 + 3, hdr = 19 (SFF) / 39 (EFF)
    FD:        stuffed(hdr + 8*len) + (28 if len <= 16 else 33) + 9 + 3,
               hdr = 22 (SFF) / 41 (EFF)
  with stuffed(n) = n (no stuffing) or n + (n - 1) / 4 (worst case). Hence
    FD 64 B:  SFF 579 / 712, EFF 598 / 736
    CC 8 B:   SFF 111 / 135, EFF 131 / 160
  CANFD_FRAME_LEN_MAX = DIV_ROUND_UP(598, 8) = 75 bytes,
  CAN_FRAME_LEN_MAX   = DIV_ROUND_UP(131, 8) = 17 bytes.
"""

from __future__ import annotations

import math
import random
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_py.can.frame_bits import (
    FD_LENGTHS,
    FrameBits,
    cache_sizes,
    crc_bits,
    fd_phase_bits,
    frame_bits,
    phase_bits,
    frame_time_s,
    no_stuffing_bits,
    worst_case_bits,
)

# --------------------------------------------------------------- reference
# Deliberately naive: lists of bits, eager stuffing, bitwise CRC.

_POLY = {15: 0x4599, 17: 0x1685B, 21: 0x102899}
_INIT = {15: 0, 17: 1 << 16, 21: 1 << 20}
_DLC = {n: i for i, n in enumerate((0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64))}


def _bits(value: int, width: int) -> list[int]:
    return [(value >> i) & 1 for i in range(width - 1, -1, -1)]


def _ref_crc(bits: list[int], width: int) -> int:
    reg = _INIT[width]
    for b in bits:
        fb = ((reg >> (width - 1)) & 1) ^ b
        reg = (reg << 1) & ((1 << width) - 1)
        if fb:
            reg ^= _POLY[width]
    return reg


def _ref_stuff(fields: list[tuple[int, bool]], stuff_last: bool) -> tuple[list, int, bool]:
    """(bit, fast) list -> stuffed (bit, fast) list, stuff-bit count, and
    whether a stuff bit after the last bit was dropped (stuff_last False).

    A stuff bit takes the phase of the bit after the one that triggered it,
    except after BRS (the last nominal bit), where the data rate has begun.
    """
    out: list[tuple[int, bool]] = []
    last, run, count, dropped = 1, 0, 0, False  # the idle bus is recessive
    for i, (b, fast) in enumerate(fields):
        out.append((b, fast))
        run = run + 1 if b == last else 1
        last = b
        if run == 5:
            if not stuff_last and i + 1 == len(fields):
                dropped = True
                break
            nxt_fast = fields[i + 1][1] if i + 1 < len(fields) else fast
            out.append((1 - b, nxt_fast))
            last, run, count = 1 - b, 1, count + 1
    return out, count, dropped


def ref_frame(can_id: int, data: bytes, ext: bool, fd: bool, brs: bool) -> dict:
    brs = brs and fd
    ident = _bits(can_id >> 18, 11) + [1, 1] + _bits(can_id & 0x3FFFF, 18) if ext else _bits(can_id, 11)
    payload = [b for byte in data for b in _bits(byte, 8)]
    if not fd:
        body = [0] + ident + [0, 0, 0] + _bits(len(data), 4) + payload  # RTR, IDE/r1, r0
        crc = _ref_crc(body, 15)
        wire, dyn, _ = _ref_stuff([(b, False) for b in body + _bits(crc, 15)], stuff_last=True)
        total = len(wire) + 13
        return dict(total=total, dyn=dyn, fixed=0, crc=crc, width=15, nominal=total, fast=0, wire=wire, dropped=False)
    slow = [0] + ident + ([0] if ext else [0, 0]) + [1, 0, int(brs)]
    fast = [0] + _bits(_DLC[len(data)], 4) + payload
    fields = [(b, False) for b in slow] + [(b, brs) for b in fast]
    # Dynamic stuffing ends with the data field; no stuff bit after its last bit.
    wire, dyn, dropped = _ref_stuff(fields, stuff_last=False)
    gray = (dyn % 8) ^ ((dyn % 8) >> 1)
    sc = _bits(gray, 3) + [bin(gray).count("1") % 2]
    width = 17 if len(data) <= 16 else 21
    crc = _ref_crc([b for b, _ in wire] + sc, width)
    crc_field = [1 - wire[-1][0]] + sc  # fixed stuff bit, then stuff count
    crc_field.append(1 - crc_field[-1])
    fixed = 2
    for i, b in enumerate(_bits(crc, width)):
        crc_field.append(b)
        if (i + 1) % 4 == 0:
            crc_field.append(1 - b)
            fixed += 1
    wire += [(b, brs) for b in crc_field]
    total = len(wire) + 13
    nfast = sum(f for _, f in wire)
    return dict(
        total=total, dyn=dyn, fixed=fixed, crc=crc, width=width,
        nominal=total - nfast, fast=nfast, wire=wire, dropped=dropped,
    )


# --------------------------------------------------------------- strategies

_STUFFY = [0x00, 0xFF, 0x0F, 0xF0, 0x87, 0x78, 0x83, 0x7C, 0xC1, 0x3E, 0xE0, 0x1F]


@st.composite
def frames(draw: st.DrawFn) -> tuple[int, bytes, bool, bool, bool]:
    ext = draw(st.booleans())
    fd = draw(st.booleans())
    brs = draw(st.booleans())
    can_id = draw(st.integers(0, 0x1FFFFFFF if ext else 0x7FF))
    n = draw(st.sampled_from(FD_LENGTHS if fd else range(9)))
    # Half the time only run-heavy bytes, to hit stuffing at field boundaries.
    byte = st.sampled_from(_STUFFY) if draw(st.booleans()) else st.integers(0, 255)
    data = bytes(draw(st.lists(byte, min_size=n, max_size=n)))
    return can_id, data, ext, fd, brs


# --------------------------------------------------------------- the length-only path


@settings(max_examples=600, deadline=None)
@given(frames())
def test_fd_phase_bits_is_the_reference_split(frame: tuple[int, bytes, bool, bool, bool]) -> None:
    can_id, data, ext, _, brs = frame
    n = len(data)
    if n not in FD_LENGTHS:
        return
    ref = ref_frame(can_id, data, ext, True, brs)
    assert fd_phase_bits(can_id, data, is_extended=ext, brs=brs) == (ref["nominal"], ref["fast"])


@settings(max_examples=300, deadline=None)
@given(frames())
def test_phase_bits_is_frame_bits_split_timed_first_or_not(frame: tuple[int, bytes, bool, bool, bool]) -> None:
    can_id, data, ext, fd, brs = frame
    first = phase_bits(can_id, data, is_extended=ext, is_fd=fd, brs=brs)  # counted (or found)
    fb = frame_bits(can_id, data, is_extended=ext, is_fd=fd, brs=brs)
    assert first == phase_bits(can_id, data, is_extended=ext, is_fd=fd, brs=brs) == (fb.arbitration_bits,
                                                                                     fb.data_phase_bits)


def test_the_frame_caches_stay_bounded() -> None:
    rng = random.Random(5)
    for i in range(3000):  # more distinct frames and IDs than any cache holds
        phase_bits(rng.getrandbits(29), rng.randbytes(24), is_extended=True, is_fd=True)
        frame_bits(rng.getrandbits(11), rng.randbytes(8), is_extended=False, is_fd=i % 2 == 0)
    sizes = cache_sizes()
    assert sizes["splits"] <= 2048 and sizes["fd_head"] <= 1024 and sizes["frame_bits"] <= 8192
    assert sizes["splits"] == 2048  # full: the oldest went out first


def test_fd_phase_bits_refuses_what_frame_bits_refuses() -> None:
    with pytest.raises(ValueError, match="illegal CAN FD payload length"):
        fd_phase_bits(1, bytes(9), is_extended=True)
    with pytest.raises(ValueError, match="29 bits"):
        fd_phase_bits(0x20000000, b"", is_extended=True)
    with pytest.raises(ValueError, match="illegal CAN FD payload length"):
        phase_bits(1, bytes(9), is_extended=True, is_fd=True)


# --------------------------------------------------------------- kernel figures


@pytest.mark.parametrize(
    ("ext", "fd", "n", "plain", "worst"),
    [
        (False, True, 64, 579, 712),
        (True, True, 64, 598, 736),
        (False, False, 8, 111, 135),
        (True, False, 8, 131, 160),
        (False, True, 0, 22 + 28 + 12, 22 + 21 // 4 + 28 + 12),
        (False, False, 0, 19 + 16 + 12, 19 + 16 + 34 // 4 + 12),
    ],
)
def test_kernel_figures(ext: bool, fd: bool, n: int, plain: int, worst: int) -> None:
    assert no_stuffing_bits(n, is_extended=ext, is_fd=fd) == plain
    assert worst_case_bits(n, is_extended=ext, is_fd=fd) == worst


def test_kernel_len_max() -> None:
    assert math.ceil(no_stuffing_bits(64, is_extended=True, is_fd=True) / 8) == 75
    assert math.ceil(no_stuffing_bits(8, is_extended=True, is_fd=False) / 8) == 17


def test_fixed_bits_match_kernel_crc_field() -> None:
    # Kernel: CRC17 field has 6 fixed stuff bits, CRC21 field 7.
    for n, fixed in ((16, 6), (20, 7), (0, 6), (64, 7)):
        assert frame_bits(1, bytes(n), is_extended=False, is_fd=True).stuff_bits_fixed == fixed


def test_total_is_no_stuffing_plus_dynamic() -> None:
    for ext in (False, True):
        for fd in (False, True):
            for n in FD_LENGTHS if fd else range(9):
                fb = frame_bits(0x55, bytes(range(n)), is_extended=ext, is_fd=fd)
                plain = no_stuffing_bits(n, is_extended=ext, is_fd=fd)
                assert fb.total_bits == plain + fb.stuff_bits_dynamic


@settings(max_examples=400, deadline=None)
@given(frames())
def test_total_between_bounds(frame: tuple[int, bytes, bool, bool, bool]) -> None:
    can_id, data, ext, fd, brs = frame
    fb = frame_bits(can_id, data, is_extended=ext, is_fd=fd, brs=brs)
    lo = no_stuffing_bits(len(data), is_extended=ext, is_fd=fd)
    hi = worst_case_bits(len(data), is_extended=ext, is_fd=fd)
    assert lo <= fb.total_bits <= hi
    assert fb.total_bits == fb.arbitration_bits + fb.data_phase_bits


# --------------------------------------------------------------- vs reference


@settings(max_examples=600, deadline=None)
@given(frames())
def test_matches_reference_encoder(frame: tuple[int, bytes, bool, bool, bool]) -> None:
    can_id, data, ext, fd, brs = frame
    fb = frame_bits(can_id, data, is_extended=ext, is_fd=fd, brs=brs)
    ref = ref_frame(can_id, data, ext, fd, brs)
    assert fb == FrameBits(ref["nominal"], ref["fast"], ref["dyn"], ref["fixed"], ref["total"], ref["crc"], ref["width"])


@settings(max_examples=200, deadline=None)
@given(frames())
def test_reference_wire_has_no_six_equal_bits(frame: tuple[int, bytes, bool, bool, bool]) -> None:
    # Sanity of the reference itself: the stuffed part never holds 6 equal bits.
    can_id, data, ext, fd, brs = frame
    wire = "".join(str(b) for b, _ in ref_frame(can_id, data, ext, fd, brs)["wire"])
    assert "000000" not in wire and "111111" not in wire


def test_fd_no_dynamic_stuff_bit_after_last_data_bit() -> None:
    # Frames whose data field ends on a run of 5: the stuff bit is not sent
    # (the fixed stuff bit before the stuff count replaces it).
    found = 0
    for byte in range(256):
        for n in (0, 1, 2):
            data = bytes([byte]) * n
            for ext in (False, True):
                ref = ref_frame(0x7C0 if n == 0 else 0x2A, data, ext, True, True)
                if ref["dropped"]:
                    found += 1
                    fb = frame_bits(0x7C0 if n == 0 else 0x2A, data, is_extended=ext, is_fd=True)
                    assert fb.stuff_bits_dynamic == ref["dyn"]
                    assert fb.total_bits == ref["total"]
    assert found > 0


# --------------------------------------------------------------- CRC


def test_crc_check_values() -> None:
    # Standard check input "123456789", zero init (reveng CRC catalogue):
    # CRC-15/CAN 0x059E, CRC-17/CAN-FD 0x04F03, CRC-21/CAN-FD 0x0ED841.
    msg = int.from_bytes(b"123456789", "big")
    assert crc_bits(msg, 72, 15) == 0x059E
    assert crc_bits(msg, 72, 17, init=0) == 0x04F03
    assert crc_bits(msg, 72, 21, init=0) == 0x0ED841


def test_crc15_of_captured_frame() -> None:
    # OBD-II frame captured on a car's bus, with its CRC, published in
    # github.com/dominic-meads/CAN_2.0 README.md: ID 0x0C1, DLC 8,
    # data 40 01 08 75 00 00 00 00, CRC = 101101101000000b.
    fb = frame_bits(0x0C1, bytes.fromhex("4001087500000000"), is_extended=False, is_fd=False)
    assert fb.crc == 0b101101101000000


def test_crc_non_byte_aligned_matches_bitwise() -> None:
    rng = random.Random(7)
    for width in (15, 17, 21):
        for nbits in (1, 7, 9, 23, 100, 537):
            value = rng.getrandbits(nbits)
            assert crc_bits(value, nbits, width) == _ref_crc(_bits(value, nbits), width)


def test_crc_changes_on_data_bit_flip() -> None:
    rng = random.Random(3)
    for n, width in ((8, 15), (16, 17), (20, 21), (64, 21)):
        fd = n > 8 or width != 15
        data = bytearray(rng.randbytes(n))
        base = frame_bits(0x123, bytes(data), is_extended=False, is_fd=fd)
        assert base.crc_width == width
        for bit in range(8 * n):
            flipped = bytearray(data)
            flipped[bit // 8] ^= 0x80 >> (bit % 8)
            assert frame_bits(0x123, bytes(flipped), is_extended=False, is_fd=fd).crc != base.crc


@pytest.mark.parametrize(("n", "width"), [(0, 17), (8, 17), (12, 17), (16, 17), (20, 21), (24, 21), (48, 21), (64, 21)])
def test_crc17_crc21_switch(n: int, width: int) -> None:
    fb = frame_bits(0x10, bytes(n), is_extended=False, is_fd=True)
    assert fb.crc_width == width
    assert fb.stuff_bits_fixed == (6 if width == 17 else 7)


# --------------------------------------------------------------- classic vs FD


def test_classic_vs_fd() -> None:
    data = bytes(range(8))
    cc = frame_bits(0x100, data, is_extended=False, is_fd=False, brs=True)
    fd = frame_bits(0x100, data, is_extended=False, is_fd=True, brs=True)
    assert (cc.crc_width, cc.stuff_bits_fixed, cc.data_phase_bits) == (15, 0, 0)
    assert cc.arbitration_bits == cc.total_bits  # brs ignored for Classical CAN
    assert fd.data_phase_bits > 0 and fd.crc_width == 17
    # At 500k/2M the FD frame is shorter on the bus despite more bits.
    assert fd.total_bits > cc.total_bits
    assert frame_time_s(fd, 500e3, 2e6) < frame_time_s(cc, 500e3, 2e6)


def test_fd_without_brs_is_all_nominal() -> None:
    with_brs = frame_bits(0x100, bytes(64), is_extended=True, is_fd=True, brs=True)
    no_brs = frame_bits(0x100, bytes(64), is_extended=True, is_fd=True, brs=False)
    assert no_brs.data_phase_bits == 0
    assert no_brs.arbitration_bits == no_brs.total_bits
    assert frame_time_s(no_brs, 500e3, 2e6) == no_brs.total_bits / 500e3
    assert with_brs.arbitration_bits < no_brs.arbitration_bits


def test_brs_split_without_stuffing_fields() -> None:
    # 0x0F payload bytes -> no stuff bits in data; count fields by hand.
    fb = frame_bits(0x0F0, bytes([0x0F]) * 64, is_extended=False, is_fd=True)
    nominal_fixed = 1 + 11 + 1 + 1 + 1 + 1 + 1 + 13  # SOF..BRS + CRC del..IFS
    fast_fixed = 1 + 4 + 512 + 4 + 21 + 7  # ESI, DLC, data, SC, CRC21, fixed stuff
    assert fb.arbitration_bits + fb.data_phase_bits == nominal_fixed + fast_fixed + fb.stuff_bits_dynamic
    assert fb.arbitration_bits >= nominal_fixed and fb.data_phase_bits >= fast_fixed


def test_frame_time() -> None:
    fb = frame_bits(0x7FF, bytes(64), is_extended=False, is_fd=True)
    assert frame_time_s(fb, 500_000, 2_000_000) == fb.arbitration_bits / 500_000 + fb.data_phase_bits / 2_000_000
    with pytest.raises(ValueError, match="bit rates"):
        frame_time_s(fb, 0, 2_000_000)


# --------------------------------------------------------------- payload patterns


def test_all_zero_payload_stuffs_more_than_random() -> None:
    rng = random.Random(2024)
    for ext in (False, True):
        for n, fd in ((8, False), (8, True), (32, True), (64, True)):
            zero = frame_bits(0x321, bytes(n), is_extended=ext, is_fd=fd).stuff_bits_dynamic
            for _ in range(200):
                rand = frame_bits(0x321, rng.randbytes(n), is_extended=ext, is_fd=fd)
                assert zero > rand.stuff_bits_dynamic


def test_all_zero_is_not_the_absolute_worst() -> None:
    # All-zero data stuffs once per 5 bits; 4-bit alternation (e.g. 0x87 after
    # the right run phase) stuffs once per 4 bits, as the kernel bound assumes.
    zero = frame_bits(0x123, bytes(64), is_extended=False, is_fd=True).stuff_bits_dynamic
    worst = max(
        frame_bits(0x123, bytes([b]) * 64, is_extended=False, is_fd=True).stuff_bits_dynamic for b in _STUFFY
    )
    assert worst > zero


# --------------------------------------------------------------- validation


@pytest.mark.parametrize("n", [9, 10, 11, 13, 15, 17, 25, 33, 63, 65])
def test_illegal_fd_lengths(n: int) -> None:
    with pytest.raises(ValueError, match="illegal CAN FD payload length"):
        frame_bits(1, bytes(n), is_extended=False, is_fd=True)
    with pytest.raises(ValueError):
        no_stuffing_bits(n, is_extended=False, is_fd=True)


def test_illegal_classic_length_and_ids() -> None:
    with pytest.raises(ValueError, match="Classical CAN payload length"):
        frame_bits(1, bytes(12), is_extended=False, is_fd=False)
    with pytest.raises(ValueError, match="11 bits"):
        frame_bits(0x800, b"", is_extended=False, is_fd=True)
    with pytest.raises(ValueError, match="29 bits"):
        frame_bits(0x20000000, b"", is_extended=True, is_fd=True)
    with pytest.raises(ValueError):
        frame_bits(-1, b"", is_extended=False, is_fd=False)
    with pytest.raises(ValueError, match="CRC width"):
        crc_bits(0, 8, 16)


def test_frame_bits_is_frozen() -> None:
    fb = frame_bits(1, b"", is_extended=False, is_fd=True)
    with pytest.raises(AttributeError):
        fb.total_bits = 0  # type: ignore[misc]


def test_cost_per_64_byte_frame() -> None:
    # Budget: tens of microseconds; assert a loose 200 us so slow CI passes.
    data = random.Random(1).randbytes(64)
    n = 2000
    t0 = time.perf_counter()
    for _ in range(n):
        frame_bits(0x123, data, is_extended=False, is_fd=True)
    assert (time.perf_counter() - t0) / n < 200e-6
