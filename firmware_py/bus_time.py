"""Rolling bus-time accounting for a running node: load seen and the node's own share, per second.

Every frame the node sees counts, a refused one (a babbler's) too: a flood is bus load. The length
is exact (stuff bits from the frame's own bits): `phase_bits`, which for CAN FD counts stuff bits
without building the frame's bit string, and serves a frame timed already from a table (in a
lock-step process every node, and the bus arbiter, times the same frame).
"""

from __future__ import annotations

import collections
from dataclasses import dataclass, field

import can

from firmware_py.can.frame_bits import phase_bits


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
            slow, fast = phase_bits(frame.arbitration_id, frame.data, is_extended=frame.is_extended_id,
                                    is_fd=frame.is_fd, brs=frame.bitrate_switch)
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
