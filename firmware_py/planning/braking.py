"""How far the ego travels while it brakes to a standstill, and the braking that stops it in a
given room: a command that acts after `latency_s`, a brake that builds up at `jerk_mps3` (the
vehicle limits the change of acceleration) to a constant deceleration, then holds it.

A fixed stop deceleration (ActionTargets.stop_decel_mps2, 4 m/s^2) is a comfortable stop, not an
emergency one: a road user that appears 11 m ahead of an ego at 10 m/s (a pedestrian stepping out
from behind a parked truck, reported by a helper) needs about 6 m/s^2 once the brake's build-up
is counted, and at 4 m/s^2 the ego stands in her path instead of short of it. The rules ask for
the deceleration this module gives (up to the vehicle's maximum) when a stop is demanded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class BrakingModel:
    max_decel_mps2: float = 8.0  # the vehicle's braking limit
    jerk_mps3: float = 10.0  # how fast the brake builds up (a full brake in 0.8 s)
    latency_s: float = 0.1  # from the decision to the brake starting to build (one period)

    def stopping_distance_m(self, speed_mps: float, decel_mps2: float) -> float:
        """Distance to a standstill from `speed_mps`, braking at `decel_mps2` after the build-up."""
        v, a, j = max(speed_mps, 0.0), max(decel_mps2, 1e-6), self.jerk_mps3
        d = v * self.latency_s
        t_ramp = a / j
        if v <= 0.5 * j * t_ramp * t_ramp:  # stands before the brake is fully built: v = j t^2 / 2
            t = math.sqrt(2.0 * v / j)
            return d + v * t - j * t ** 3 / 6.0
        d += v * t_ramp - j * t_ramp ** 3 / 6.0
        v_after = v - 0.5 * j * t_ramp * t_ramp
        return d + v_after * v_after / (2.0 * a)

    def decel_to_stop_within(self, speed_mps: float, room_m: float, floor_mps2: float = 0.0) -> float | None:
        """The least deceleration (at least `floor_mps2`) that stops the ego within `room_m`; None
        if even the vehicle's maximum does not."""
        lo = min(max(floor_mps2, 1e-3), self.max_decel_mps2)
        if self.stopping_distance_m(speed_mps, lo) <= room_m:
            return lo
        hi = self.max_decel_mps2
        if self.stopping_distance_m(speed_mps, hi) > room_m:
            return None
        for _ in range(30):  # distance falls monotonically with deceleration: bisect
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if self.stopping_distance_m(speed_mps, mid) <= room_m else (mid, hi)
        return hi
