"""Fault injection on a python-can bus: drop (independent or Gilbert-Elliott bursts), delay, duplicate,
reorder and corrupt frames, deterministically from a seed, in simulated time.

`FaultyBus` wraps an inner bus (as `firmware_py.can.bus.OwnFrameFilter` does). Faults apply to what
the wrapper receives (`rx`, default: each receiver loses frames on its own, as on a radio channel)
and/or to what it sends (`tx`: every receiver misses the same frame, as on a wire). Time is data:
the wrapper reads a `now()` callable or the last `tick(t)`, never the wall clock; a delayed frame is
held until that time passes its due time. A received frame's delay counts from when the wrapper
first sees it (`recv`, `poll` or `tick`): a runner that calls `poll()` on the faulty buses after each
node's step counts it from the time the frame was sent; the fleet SIL does not (hil_sim/sil/
fault_wiring.py), so there the delay counts from when the receiver would have read the frame
without it, and adds to the lock-step's own latency in every direction. A node in lock-step reads its
buses with `recv(0.0)` every cycle, which is when due frames come out.

Configuration from a dict (a scenario's YAML) or a CLI string:

    drop=0.3,burst=5,delay=0.1,jitter=0.02,dup=0.05,reorder=0.05,corrupt=0.01,seed=7

* `drop`: long-run fraction of frames lost. `burst` (mean burst length in frames, default 1): with
  burst > 1, a two-state Gilbert-Elliott chain, lossless in Good and losing every frame in Bad, with
  P(Bad -> Good) = r = 1/burst and P(Good -> Bad) = p = drop * r / (1 - drop), so the stationary loss
  p / (p + r) equals `drop` and bursts are geometric with mean `burst`. With burst = 1, independent.
* `delay` (s) added to every frame, plus `jitter` (s, uniform in [0, jitter)).
* `dup`: probability a frame arrives twice. `reorder`: probability a frame is held back and comes
  after the next one (or after `reorder_hold` s if none follows). `corrupt`: probability a frame is
  damaged: bit flips in its payload, or (share `corrupt_length`) a changed length.
Values accept a `%` (`drop=30%`) or an `ms` suffix (`delay=100ms`).
"""

from __future__ import annotations

import collections
import dataclasses
import random
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import can

from firmware_py.can.codec import FD_LENGTHS

_FD_SORTED = sorted(FD_LENGTHS)
_DUE_EPS_S = 1e-9  # 0.2 + 0.1 > 0.3 in floats: a frame due "at" a cycle's time comes out in that cycle
_ILLEGAL_LENGTHS = [n for n in range(9, 64) if n not in FD_LENGTHS]


class FaultConfigError(ValueError):
    """A fault specification that cannot be used; the message names the key."""


@dataclass(frozen=True)
class FaultConfig:
    drop: float = 0.0
    burst: float = 1.0
    delay: float = 0.0
    jitter: float = 0.0
    dup: float = 0.0
    reorder: float = 0.0
    reorder_hold: float = 0.1
    corrupt: float = 0.0
    corrupt_length: float = 0.25
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("drop", "dup", "reorder", "corrupt", "corrupt_length"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise FaultConfigError(f"{name}={value}: a probability must be in [0, 1]")
        if self.drop >= 1.0:
            raise FaultConfigError("drop=1 loses everything; use a value below 1")
        for name in ("delay", "jitter", "reorder_hold"):
            if getattr(self, name) < 0.0:
                raise FaultConfigError(f"{name}={getattr(self, name)}: seconds must be >= 0")
        if self.burst < 1.0:
            raise FaultConfigError(f"burst={self.burst}: the mean burst length is at least 1 frame")
        if self.burst > 1.0 and self.gilbert_elliott()[0] > 1.0:
            raise FaultConfigError(f"drop={self.drop} with burst={self.burst} is impossible: need "
                                   f"drop <= burst / (burst + 1) = {self.burst / (self.burst + 1):.3f}")

    def gilbert_elliott(self) -> tuple[float, float]:
        """(p, r): P(Good -> Bad) and P(Bad -> Good) per frame."""
        r = 1.0 / self.burst
        return self.drop * r / (1.0 - self.drop), r

    @property
    def is_null(self) -> bool:
        return self == FaultConfig(seed=self.seed, reorder_hold=self.reorder_hold, corrupt_length=self.corrupt_length)

    @classmethod
    def from_dict(cls, values: Mapping[str, Any], where: str = "faults") -> FaultConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise FaultConfigError(f"{where}: unknown key(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
        kwargs: dict[str, Any] = {}
        for name, value in values.items():
            try:
                kwargs[name] = int(value) if name == "seed" else _number(value)
            except (TypeError, ValueError):
                raise FaultConfigError(f"{where}: {name}={value!r} is not a number") from None
        try:
            return cls(**kwargs)
        except FaultConfigError as exc:
            raise FaultConfigError(f"{where}: {exc}") from None

    @classmethod
    def parse(cls, text: str, where: str = "--faults") -> FaultConfig:
        """From a CLI string such as `drop=0.3,burst=5,delay=100ms`; empty or `none` means no faults."""
        values: dict[str, str] = {}
        for item in text.split(","):
            item = item.strip()
            if not item or item == "none":
                continue
            name, sep, value = item.partition("=")
            if not sep:
                raise FaultConfigError(f"{where}: {item!r} is not NAME=VALUE (e.g. drop=0.3,burst=5,delay=0.1)")
            values[name.strip()] = value.strip()
        return cls.from_dict(values, where)

    def to_string(self) -> str:
        default = FaultConfig()
        return ",".join(f"{f.name}={getattr(self, f.name)}" for f in dataclasses.fields(self)
                        if getattr(self, f.name) != getattr(default, f.name)) or "none"


def _number(value: Any) -> float:
    if isinstance(value, str):
        text = value.strip().lower()
        if text.endswith("%"):
            return float(text[:-1]) / 100.0
        if text.endswith("ms"):
            return float(text[:-2]) / 1000.0
        if text.endswith("s"):
            return float(text[:-1])
        return float(text)
    if isinstance(value, bool):
        raise TypeError("a flag is not a number")
    return float(value)


def copy_frame(frame: can.Message, data: bytes | bytearray | None = None) -> can.Message:
    return can.Message(timestamp=frame.timestamp, arbitration_id=frame.arbitration_id,
                       is_extended_id=frame.is_extended_id, is_fd=frame.is_fd, bitrate_switch=frame.bitrate_switch,
                       error_state_indicator=frame.error_state_indicator, channel=frame.channel, is_rx=frame.is_rx,
                       data=bytearray(frame.data if data is None else data))


@dataclass
class FaultStats:
    seen: int = 0
    dropped: int = 0
    delayed: int = 0
    duplicated: int = 0
    reordered: int = 0
    corrupted_bits: int = 0
    corrupted_length: int = 0
    released: int = 0
    burst_lengths: collections.Counter[int] = field(default_factory=collections.Counter)  # length -> bursts

    @property
    def corrupted(self) -> int:
        return self.corrupted_bits + self.corrupted_length

    def as_dict(self) -> dict[str, Any]:
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "burst_lengths"}
        bursts = sum(self.burst_lengths.values())
        out.update(corrupted=self.corrupted, bursts=bursts,
                   mean_burst_frames=(sum(n * c for n, c in self.burst_lengths.items()) / bursts) if bursts else 0.0,
                   burst_lengths={str(k): v for k, v in sorted(self.burst_lengths.items())})
        return out


@dataclass(order=True)
class _Held:
    due_s: float
    seq: float
    frame: can.Message = field(compare=False)


class FaultChannel:
    """The fault model alone: frames in with their arrival time, frames out when due, in order."""

    def __init__(self, config: FaultConfig, rng: random.Random | None = None) -> None:
        self.config = config
        self.rng = rng or random.Random(config.seed)
        self.stats = FaultStats()
        self._pending: list[_Held] = []
        self._held: _Held | None = None  # a reordered frame waiting for its successor
        self._seq = 0
        p, r = config.gilbert_elliott() if config.burst > 1.0 else (0.0, 1.0)
        self._p, self._r = p, r
        self._bad = config.burst > 1.0 and self.rng.random() < config.drop  # start in the stationary law
        self._run = 0  # current run of consecutive drops

    # --- in ---------------------------------------------------------------------------------------
    def push(self, frame: can.Message, t_s: float) -> None:
        cfg, rng = self.config, self.rng
        self.stats.seen += 1
        if self._lost():
            self.stats.dropped += 1
            self._run += 1
            return
        self._end_burst()
        if cfg.corrupt and rng.random() < cfg.corrupt:
            frame = self._corrupt(frame)
        due = t_s + cfg.delay + (rng.random() * cfg.jitter if cfg.jitter else 0.0)
        copies = 2 if cfg.dup and rng.random() < cfg.dup else 1
        self.stats.duplicated += copies - 1
        if due > t_s:
            self.stats.delayed += copies
        reorder = bool(cfg.reorder) and rng.random() < cfg.reorder
        for i in range(copies):
            item = _Held(due, self._next_seq(), frame if i == 0 else copy_frame(frame))
            if reorder and i == 0 and self._held is None:
                self.stats.reordered += 1
                self._held = item
                continue
            self._pending.append(item)
            if self._held is not None and self._held is not item:
                # the held frame comes out right after this one: the pair is swapped
                self._pending.append(_Held(max(item.due_s, self._held.due_s), item.seq + 0.5, self._held.frame))
                self._held = None

    def _lost(self) -> bool:
        cfg = self.config
        if cfg.burst > 1.0:
            lost = self._bad
            self._bad = (self.rng.random() >= self._r) if self._bad else (self.rng.random() < self._p)
            return lost
        return bool(cfg.drop) and self.rng.random() < cfg.drop

    def _end_burst(self) -> None:
        if self._run:
            self.stats.burst_lengths[self._run] += 1
            self._run = 0

    def _next_seq(self) -> int:
        self._seq += 1
        return self._seq

    def _corrupt(self, frame: can.Message) -> can.Message:
        rng, data = self.rng, bytearray(frame.data)
        if not data or rng.random() < self.config.corrupt_length:
            self.stats.corrupted_length += 1
            legal = rng.random() < 0.5
            choices = [n for n in (_FD_SORTED if legal else _ILLEGAL_LENGTHS) if n != len(data)]
            n = rng.choice(choices)
            data = data[:n] + bytearray(rng.getrandbits(8) for _ in range(n - len(data)))
        else:
            self.stats.corrupted_bits += 1
            n_bits = min(8 * len(data), 1 + (rng.random() < 0.3) + (rng.random() < 0.1))  # 1-3 distinct bits
            for bit in rng.sample(range(8 * len(data)), n_bits):
                data[bit // 8] ^= 1 << (bit % 8)
        return copy_frame(frame, data)

    # --- out --------------------------------------------------------------------------------------
    def pop_due(self, t_s: float) -> list[can.Message]:
        if self._held is not None and t_s >= self._held.due_s + self.config.reorder_hold:
            self._pending.append(self._held)  # nobody came after it: it comes out late, alone
            self._held = None
        if not self._pending:
            return []
        self._pending.sort()
        n = 0
        while n < len(self._pending) and self._pending[n].due_s <= t_s + _DUE_EPS_S:
            n += 1
        out = [h.frame for h in self._pending[:n]]
        del self._pending[:n]
        self.stats.released += len(out)
        return out

    def flush_stats(self) -> FaultStats:
        """Stats with the current drop run closed (a burst still going at the end of a run)."""
        self._end_burst()
        return self.stats

    @property
    def pending(self) -> int:
        return len(self._pending) + (self._held is not None)


class FaultyBus(can.BusABC):
    """A python-can bus that passes frames through a `FaultChannel` on receive and/or on send."""

    def __init__(self, inner: can.BusABC, faults: FaultConfig | Mapping[str, Any] | str,
                 now: Callable[[], float] | None = None, *, rx: bool = True, tx: bool = False,
                 tx_faults: FaultConfig | Mapping[str, Any] | str | None = None, shutdown_inner: bool = True) -> None:
        self.inner = inner
        config = _as_config(faults)
        self._now = now
        self._t = 0.0
        self.rx = FaultChannel(config) if rx else None
        tx_config = _as_config(tx_faults) if tx_faults is not None else dataclasses.replace(config, seed=config.seed + 1)
        self.tx = FaultChannel(tx_config) if tx else None
        self._out: collections.deque[can.Message] = collections.deque()
        self._shutdown_inner = shutdown_inner
        super().__init__(channel=getattr(inner, "channel_info", "faulty"))

    def now(self) -> float:
        return self._now() if self._now is not None else self._t

    def tick(self, t_s: float) -> None:
        """Set the time (when there is no `now` callable), send due transmit frames, stamp arrivals."""
        self._t = t_s
        self.poll()

    def poll(self) -> None:
        """Take what the inner bus holds now, so its delay counts from now, not from the next `recv`.

        A lock-step runner calls it on every faulty bus after each node's step: a frame's arrival is
        then stamped with the time it was sent, not with the time the receiver next reads its bus.
        """
        self._flush_tx()
        if self.rx is not None:
            self._pull(0.0)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.tx is None:
            self.inner.send(msg, timeout)
            return
        self.tx.push(msg, self.now())
        self._flush_tx(timeout)

    def _flush_tx(self, timeout: float | None = None) -> None:
        if self.tx is not None:
            for frame in self.tx.pop_due(self.now()):
                self.inner.send(frame, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        self._flush_tx()
        if self.rx is None:
            return self.inner.recv(timeout), False
        self._pull(0.0)
        if not self._out and timeout != 0.0:
            self._pull(timeout)  # real time: wait once on the inner bus
        return (self._out.popleft() if self._out else None), False

    def _pull(self, timeout: float | None) -> None:
        assert self.rx is not None
        first = True
        while (msg := self.inner.recv(timeout if first else 0.0)) is not None:
            self.rx.push(msg, self.now())  # stamped when it came, not when a blocking wait began
            first = False
        self._out.extend(self.rx.pop_due(self.now()))

    def stats(self) -> dict[str, Any]:
        return {"rx": self.rx.flush_stats().as_dict() if self.rx else None,
                "tx": self.tx.flush_stats().as_dict() if self.tx else None,
                # held by the layer (not released yet), and released but not read by the node yet
                "pending": (self.rx.pending if self.rx else 0) + (self.tx.pending if self.tx else 0),
                "unread": len(self._out)}

    def shutdown(self) -> None:
        super().shutdown()
        if self._shutdown_inner:
            self.inner.shutdown()


def _as_config(faults: FaultConfig | Mapping[str, Any] | str) -> FaultConfig:
    if isinstance(faults, FaultConfig):
        return faults
    if isinstance(faults, str):
        return FaultConfig.parse(faults)
    return FaultConfig.from_dict(faults)
