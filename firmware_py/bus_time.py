"""Rolling bus-time accounting for a running node: load seen and the node's own share, per second.

Every frame the node sees counts, a refused one (a babbler's) too: a flood is bus load. The length
is exact (stuff bits from the frame's own bits); for CAN FD it comes from `fd_phase_bits`, which
counts stuff bits without building the frame's bit string, and repeats are served from a cache (in
a lock-step process every node times the same frame).
"""

from __future__ import annotations

import collections
import functools
from dataclasses import dataclass, field

import can

from firmware_py.can.frame_bits import fd_phase_bits, frame_bits


@functools.lru_cache(maxsize=8192)
def _fd_split(arbitration_id: int, data: bytes, is_extended: bool, brs: bool) -> tuple[int, int]:
    return fd_phase_bits(arbitration_id, data, is_extended=is_extended, brs=brs)


def phase_bits(frame: can.Message) -> tuple[int, int]:
    """(nominal-rate bits, data-rate bits) of a received frame; ValueError for an illegal one."""
    if frame.is_fd:
        return _fd_split(frame.arbitration_id, bytes(frame.data), bool(frame.is_extended_id),
                         bool(frame.bitrate_switch))
    fb = frame_bits(frame.arbitration_id, bytes(frame.data), is_extended=frame.is_extended_id, is_fd=False)
    return fb.arbitration_bits, fb.data_phase_bits


@dataclass
class RollingBusTime:
    nominal_bps: int
    data_bps: int
    window_cycles: int  # cycles in the rolling window (1 s at the node's rate)
    period_s: float
    _all: collections.deque[float] = field(default_factory=collections.deque)
    _own: collections.deque[float] = field(default_factory=collections.deque)
    _cycle_all: float = 0.0
    _cycle_own: float = 0.0
    peak_pct: float = 0.0
    total_all_s: float = 0.0
    total_own_s: float = 0.0
    cycles: int = 0

    def __post_init__(self) -> None:
        if self.nominal_bps <= 0 or self.data_bps <= 0:
            raise ValueError(f"bit rates must be > 0, got {self.nominal_bps}, {self.data_bps}")

    def add(self, frame: can.Message, own: bool) -> None:
        try:
            slow, fast = phase_bits(frame)
        except ValueError:  # illegal length: it was rejected anyway; it still took bus time, unknown
            return
        t = slow / self.nominal_bps + fast / self.data_bps
        self._cycle_all += t
        if own:
            self._cycle_own += t

    def end_cycle(self) -> None:
        self._all.append(self._cycle_all)
        self._own.append(self._cycle_own)
        self.total_all_s += self._cycle_all
        self.total_own_s += self._cycle_own
        self._cycle_all = self._cycle_own = 0.0
        self.cycles += 1
        if len(self._all) > self.window_cycles:
            self._all.popleft()
            self._own.popleft()
        self.peak_pct = max(self.peak_pct, self.load_pct())

    def _window_s(self) -> float:
        return max(len(self._all), 1) * self.period_s

    def load_pct(self) -> float:
        return 100.0 * sum(self._all) / self._window_s()

    def own_share_pct(self) -> float:
        return 100.0 * sum(self._own) / self._window_s()

    def stats(self) -> dict[str, float]:
        span = max(self.cycles, 1) * self.period_s
        return {"load_mean_pct": 100.0 * self.total_all_s / span, "load_peak_1s_pct": self.peak_pct,
                "own_share_mean_pct": 100.0 * self.total_own_s / span,
                "nominal_bitrate": self.nominal_bps, "data_bitrate": self.data_bps}
