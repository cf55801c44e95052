"""SecOC-style authentication of cooperation frames (AUTOSAR SecOC profile style, AES-128-CMAC).

It works on the encoded frame bytes, between the codec and the bus, in one pass:
`Authenticator.protect` writes the trailer into a frame the codec produced; `Verifier.check` reads
it back before the codec decodes anything. The trailer's place and size come from the DBC (the
`freshness` and `mac` signals at the end of each cooperation frame), not from constants here.

MAC input, per frame:

    data id (the 29-bit frame ID as 4 bytes big-endian: message key | destination | source)
    || the payload bytes before the trailer || the full 64-bit freshness value (8 bytes big-endian)

The frame carries the low 16 bits of the freshness value and the first (most significant) 32 bits
of the 128-bit CMAC (NIST SP 800-38B truncation). `docs_secoc.md` justifies the lengths.

Freshness, per sender and message type (the stream key is (source address, message key)): a
time-anchored counter. At every send FV = max(previous FV + 1, floor((t - epoch) * 1024)), with t
the sender's clock, passed as data. It rises by one per frame and never falls behind time, so a
sender that restarts with no saved state starts above everything it sent before (it jumps forward,
never back), provided it did not send more than 1024 frames per second per stream before the
restart (it sends at most 240).

A receiver rebuilds the full value from the 16 bits on the wire in one of two ways:

* from the last accepted value L of the stream (AUTOSAR): same upper part if the truncated value is
  above L's low bits, else the upper part + 1; accepted if L < FV <= L + 2^15 (32 s of sender time);
* resynchronisation, from its own clock T (first frame of a stream, a receiver restart, or a gap
  beyond the window: the sender was silent or restarted more than 32 s ago): the value nearest T
  with those low bits, accepted if |FV - T| <= 2 s of ticks and FV > L. This needs the nodes' clocks
  to agree within 2 s (GNSS time on a vehicle; the one simulated clock in the SIL).

A candidate outside both windows is `stale_freshness` (replays land here: FV <= L); a candidate
whose MAC does not match is `auth_failed`. `check` changes nothing but its counts; `commit` (after
the codec has accepted the frame too) advances L. So a rejected frame changes no stream state. The
one count that acts: after `max_invalids` MAC failures under one key (NIST SP 800-38B's
MaxInvalids, 2^16 by default), that key's frames are refused until it is rotated, which bounds the
chance that a forgery ever passes at 2^16 / 2^32 = 2^-16 per key, whatever the attack rate.
"""

from __future__ import annotations

import collections
import hmac
import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import can
from cantools.database.can import Database
from cryptography.hazmat.primitives import cmac
from cryptography.hazmat.primitives.ciphers import algorithms

from .codec import FD_LENGTHS, V2X_DBC, load_dbc
from .ids import ADDRESS_MASK, MESSAGE_KEY_MASK, is_node_address
from .keys import Key, KeyRing
from .rejection import Rejection, RejectReason

log = logging.getLogger(__name__)

FRESHNESS_SIGNAL, MAC_SIGNAL = "freshness", "mac"
FRESHNESS_FULL_BITS = 64
TICKS_PER_S = 1024  # freshness ticks per second of sender time
ACCEPT_WINDOW = 1 << 15  # ticks ahead of the last accepted value (32 s)
RESYNC_TOLERANCE_S = 2.0  # clock skew plus delivery delay allowed when resynchronising from time
MIN_MAC_BITS = 32  # policy: at least 32 bits of MAC on CAN FD (docs_secoc.md)
MAX_INVALIDS = 1 << 16  # NIST SP 800-38B MaxInvalids per key: forgery risk <= 2^16 / 2^32 = 2^-16 per key


class SecOCError(ValueError):
    """A frame the sender cannot protect (not a cooperation frame, wrong length), or a DBC whose
    trailer cannot carry SecOC."""


class TimeSource(Protocol):
    def now(self) -> float: ...


@dataclass(frozen=True, slots=True)
class TrailerLayout:
    """Where one message's SecOC trailer lies, in bytes, from the DBC."""

    name: str
    length: int  # frame bytes
    payload_end: int  # bytes before the trailer: what the MAC covers
    freshness_offset: int
    freshness_bytes: int
    mac_offset: int
    mac_bytes: int

    @property
    def trailer_bytes(self) -> int:
        return self.freshness_bytes + self.mac_bytes


def trailer_layouts(db: Database) -> dict[int, TrailerLayout]:
    """Trailer layout by message key, read from the cooperation DBC's `freshness` and `mac` signals."""
    out: dict[int, TrailerLayout] = {}
    for m in db.messages:
        sig = {s.name: s for s in m.signals}
        if FRESHNESS_SIGNAL not in sig or MAC_SIGNAL not in sig:
            raise SecOCError(f"{m.name} has no {FRESHNESS_SIGNAL}/{MAC_SIGNAL} signals: every cooperation frame "
                             "must carry the SecOC trailer")
        fresh, mac = sig[FRESHNESS_SIGNAL], sig[MAC_SIGNAL]
        for s in (fresh, mac):
            if s.byte_order != "little_endian" or s.start % 8 or s.length % 8 or s.is_signed:
                raise SecOCError(f"{m.name}.{s.name} must be an unsigned little-endian signal on byte boundaries")
        fo, fn, mo, mn = fresh.start // 8, fresh.length // 8, mac.start // 8, mac.length // 8
        if fo + fn != mo or mo + mn != m.length:
            raise SecOCError(f"{m.name}: freshness then mac must be the last {fn + mn} bytes of the frame")
        if mac.length < MIN_MAC_BITS or fresh.length > FRESHNESS_FULL_BITS:
            raise SecOCError(f"{m.name}: MAC of {mac.length} bits (need >= {MIN_MAC_BITS}) or freshness of "
                             f"{fresh.length} bits (at most {FRESHNESS_FULL_BITS})")
        overlap = [s.name for s in m.signals if s.name not in (FRESHNESS_SIGNAL, MAC_SIGNAL) and s.start + s.length > fo * 8]
        if overlap:
            raise SecOCError(f"{m.name}: signals {overlap} overlap the SecOC trailer")
        out[m.frame_id & MESSAGE_KEY_MASK] = TrailerLayout(m.name, m.length, fo, fo, fn, mo, mn)
    return out


def freshness_floor(t_s: float, epoch_s: float = 0.0) -> int:
    """The time part of the freshness value: ticks since the epoch (never negative)."""
    return max(0, math.floor((t_s - epoch_s) * TICKS_PER_S))


def from_last(last: int, truncated: int, bits: int) -> int:
    """AUTOSAR's rebuild: same upper part if the truncated value is above last's low bits, else upper + 1."""
    modulo = 1 << bits
    candidate = (last & ~(modulo - 1)) | truncated
    return candidate if truncated > (last & (modulo - 1)) else candidate + modulo


def nearest(reference: int, truncated: int, bits: int) -> int:
    """The value with these low bits nearest `reference` (in (reference - 2^(bits-1), reference + 2^(bits-1)])."""
    modulo = 1 << bits
    candidate = reference - ((reference - truncated) % modulo)
    if reference - candidate >= modulo // 2:
        candidate += modulo
    return candidate if candidate >= 0 else candidate + modulo


class _Macs:
    """One keyed CMAC per key, copied per frame (about 4x cheaper than a new CMAC object)."""

    def __init__(self, keys: KeyRing) -> None:
        self.keys = keys
        self._base: dict[str, cmac.CMAC] = {}

    def tag(self, key: Key, arbitration_id: int, payload: bytes, freshness: int) -> bytes:
        base = self._base.get(key.key_id)
        if base is None:
            base = self._base[key.key_id] = cmac.CMAC(algorithms.AES(key.material))
        c = base.copy()
        c.update(arbitration_id.to_bytes(4, "big"))
        c.update(payload)
        c.update(freshness.to_bytes(8, "big"))
        return c.finalize()


def _mac_field(tag: bytes, n: int) -> bytes:
    """The MSB-first truncated tag as the DBC's little-endian unsigned signal (value = int(tag[:n], big))."""
    return tag[n - 1::-1]


StreamKey = tuple[int, int]  # (source address, message key)


class Authenticator:
    """The sending side: per-sender, per-message freshness and the trailer, written in place."""

    def __init__(self, keys: KeyRing, clock: TimeSource | None = None, *, epoch_s: float = 0.0,
                 start_freshness: Mapping[StreamKey, int] | None = None,
                 layouts: Mapping[int, TrailerLayout] | None = None, v2x_dbc: Path = V2X_DBC) -> None:
        self.clock = clock
        self.epoch_s = epoch_s
        self.layouts = dict(layouts) if layouts is not None else trailer_layouts(load_dbc(v2x_dbc))
        self._macs = _Macs(keys)
        self._next: dict[StreamKey, int] = dict(start_freshness or {})  # e.g. a persisted state()
        self.protected: collections.Counter[str] = collections.Counter()

    def protect(self, frame: can.Message, t_s: float | None = None) -> can.Message:
        """Write freshness and MAC into `frame` (in place) and return it; `t_s` defaults to the clock."""
        aid = frame.arbitration_id
        layout = self.layouts.get(aid & MESSAGE_KEY_MASK) if frame.is_extended_id else None
        if layout is None:
            raise SecOCError(f"frame 0x{aid:X} is not a cooperation frame; only those carry a SecOC trailer")
        data = frame.data
        if len(data) != layout.length:
            raise SecOCError(f"{layout.name}: {len(data)} bytes, DBC declares {layout.length}")
        if not isinstance(data, bytearray):
            data = frame.data = bytearray(data)
        stream = (aid & 0xFF, aid & MESSAGE_KEY_MASK)
        fv = max(self._next.get(stream, 0), freshness_floor(self._time(t_s), self.epoch_s))
        if fv >> FRESHNESS_FULL_BITS:
            raise SecOCError("freshness value exhausted: rotate the key")
        self._next[stream] = fv + 1
        fo, fn = layout.freshness_offset, layout.freshness_bytes
        data[fo:fo + fn] = (fv & ((1 << (8 * fn)) - 1)).to_bytes(fn, "little")
        key = self._macs.keys.key_for(aid & 0xFF, (aid >> 8) & 0xFF)
        tag = self._macs.tag(key, aid, bytes(data[:layout.payload_end]), fv)
        data[layout.mac_offset:layout.mac_offset + layout.mac_bytes] = _mac_field(tag, layout.mac_bytes)
        self.protected[layout.name] += 1
        return frame

    def state(self) -> dict[StreamKey, int]:
        """The next freshness value per stream: persist it to restart from it (optional: time covers it)."""
        return dict(self._next)

    def _time(self, t_s: float | None) -> float:
        if t_s is not None:
            return t_s
        if self.clock is None:
            raise SecOCError("no time for the freshness value: give the Authenticator a clock or pass t_s")
        return self.clock.now()


@dataclass(frozen=True, slots=True)
class Verified:
    """A frame whose trailer checked out; `Verifier.commit` it once the rest of the receive path accepts it."""

    stream: StreamKey
    freshness: int
    resync: bool  # accepted through the time-based path (first contact, restart, long gap)


class Verifier:
    """The receiving side: rebuild the freshness, check window and MAC; state moves only on commit."""

    def __init__(self, keys: KeyRing, clock: TimeSource | None = None, *, epoch_s: float = 0.0,
                 window: int = ACCEPT_WINDOW, resync_tolerance_s: float = RESYNC_TOLERANCE_S,
                 max_invalids: int | None = MAX_INVALIDS,
                 layouts: Mapping[int, TrailerLayout] | None = None, v2x_dbc: Path = V2X_DBC) -> None:
        self.clock = clock
        self.max_invalids = max_invalids
        self.epoch_s = epoch_s
        self.layouts = dict(layouts) if layouts is not None else trailer_layouts(load_dbc(v2x_dbc))
        min_bits = min(lay.freshness_bytes for lay in self.layouts.values()) * 8
        if not 0 < window < (1 << min_bits):
            raise ValueError(f"window {window} must be in (0, 2^{min_bits}) ticks: the truncated value must say "
                             "which candidate is meant")
        self.window = window
        self.resync_ticks = math.floor(resync_tolerance_s * TICKS_PER_S)
        self._macs = _Macs(keys)
        self._last: dict[StreamKey, int] = {}
        self._invalid: collections.Counter[str] = collections.Counter()  # MAC failures per key id
        self.checks = 0  # frames checked (each costs at least a table lookup; most a CMAC)
        self.accepted = 0
        self.resyncs = 0
        self.rejected: collections.Counter[str] = collections.Counter()

    def verify(self, frame: can.Message, t_s: float | None = None) -> Rejection | None:
        """Check and, if it passes, commit at once (for a receive path with no later check)."""
        result = self.check(frame, t_s)
        if isinstance(result, Rejection):
            return result
        self.commit(result)
        return None

    def check(self, frame: can.Message, t_s: float | None = None) -> Rejection | Verified:
        self.checks += 1
        aid = frame.arbitration_id
        layout = self.layouts.get(aid & MESSAGE_KEY_MASK) if frame.is_extended_id else None
        data = frame.data
        if layout is None:
            return self._reject(RejectReason.UNKNOWN_ID, aid, "not a cooperation frame: SecOC covers 29-bit IDs "
                                "of dbc/v2x.dbc only")
        if len(data) != layout.length:
            reason = RejectReason.LENGTH_MISMATCH if len(data) in FD_LENGTHS else RejectReason.ILLEGAL_LENGTH
            return self._reject(reason, aid, f"{len(data)} bytes, DBC declares {layout.length}", layout.name)
        if not frame.is_fd:
            return self._reject(RejectReason.WRONG_FORMAT, aid, "classic CAN frame for an FD message", layout.name)
        source = aid & 0xFF
        if not is_node_address(source) or aid & ~(MESSAGE_KEY_MASK | ADDRESS_MASK):
            return self._reject(RejectReason.BAD_ADDRESS, aid, f"source 0x{source:02X} is reserved", layout.name)
        stream = (source, aid & MESSAGE_KEY_MASK)
        fo, fn = layout.freshness_offset, layout.freshness_bytes
        truncated = int.from_bytes(data[fo:fo + fn], "little")
        bits = 8 * fn
        last = self._last.get(stream)
        candidates: list[tuple[int, bool]] = []
        if last is not None:
            fv = from_last(last, truncated, bits)
            if fv - last <= self.window:
                candidates.append((fv, False))
        now_ticks = freshness_floor(self._time(t_s), self.epoch_s)
        fv = nearest(now_ticks, truncated, bits)
        if abs(fv - now_ticks) <= self.resync_ticks and (last is None or fv > last) \
                and all(fv != c for c, _ in candidates):
            candidates.append((fv, True))
        if not candidates:
            where = f"last accepted {last}" if last is not None else "no history"
            return self._reject(RejectReason.STALE_FRESHNESS, aid, f"truncated freshness {truncated} is outside the "
                                f"window ({where}, time {now_ticks})", layout.name)
        key = self._macs.keys.key_for(source, (aid >> 8) & 0xFF)
        if self.max_invalids is not None and self._invalid[key.key_id] >= self.max_invalids:
            return self._reject(RejectReason.AUTH_FAILED, aid, f"key {key.key_id} has failed {self.max_invalids} MAC "
                                "checks: its forgery budget is spent; rotate the key (uncap keys new)", layout.name)
        payload = bytes(data[:layout.payload_end])
        received = bytes(data[layout.mac_offset:layout.mac_offset + layout.mac_bytes])
        for fv, resync in candidates:
            expected = _mac_field(self._macs.tag(key, aid, payload, fv), layout.mac_bytes)
            if hmac.compare_digest(expected, received):
                return Verified(stream, fv, resync and last is not None)
        self._invalid[key.key_id] += 1
        if self._invalid[key.key_id] == self.max_invalids:
            log.error("SecOC key %s failed %d MAC checks: refusing its frames until the key is rotated",
                      key.key_id, self.max_invalids)
        return self._reject(RejectReason.AUTH_FAILED, aid, f"MAC does not verify (key {key.key_id})", layout.name)

    def commit(self, verified: Verified) -> None:
        if verified.freshness > self._last.get(verified.stream, -1):
            self._last[verified.stream] = verified.freshness
        self.accepted += 1
        self.resyncs += verified.resync

    def state(self) -> dict[StreamKey, int]:
        """Last accepted freshness per stream (a copy): what a rejected frame must leave unchanged."""
        return dict(self._last)

    def stats(self) -> dict[str, Any]:
        return {"checks": self.checks, "accepted": self.accepted, "resyncs": self.resyncs, "streams": len(self._last),
                "rejected_by_reason": dict(sorted(self.rejected.items())),
                "invalid_macs_by_key": dict(self._invalid),
                "keys_refused": sorted(k for k, n in self._invalid.items()
                                       if self.max_invalids is not None and n >= self.max_invalids)}

    def _reject(self, reason: RejectReason, aid: int, detail: str, name: str | None = None) -> Rejection:
        self.rejected[reason.value] += 1
        return Rejection(reason, aid, detail, name)

    def _time(self, t_s: float | None) -> float:
        if t_s is not None:
            return t_s
        if self.clock is None:
            raise SecOCError("no receive time: give the Verifier a clock or pass t_s")
        return self.clock.now()
