"""A pedestrian or cyclist crossing the ego's path: where and when it is inside the ego's
corridor, against when the ego's body would be there.

The closest approach of the two centres (longitudinal.object_demand) sees a crossing walker only while
the ego drives at her; a standing ego has no closest approach to speak of, so a stopped ego moved
off again while she was still in front of it. This check asks the question a driver asks: is she
in, or about to enter, my lane ahead, at a time my car would be where she is?

Straight lines at constant velocity, in the ego frame (geometry.to_ego_frame): the road user is in
the corridor while |l| <= `half_width_m`; the ego's front reaches her crossing point and its rear
clears it at its own speed, or at `pullaway_mps` when it stands or creeps (it would move off).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from firmware_py.can.messages import EgoState
from firmware_py.perception.objects import PerceivedObject
from firmware_py.planning.geometry import to_ego_frame


@dataclass(frozen=True, slots=True)
class PathCrossing:
    s_m: float  # where, along the ego heading from its centre, the road user is in the corridor
    front_gap_m: float  # from the ego's front to the near side of the road user there
    t_in_s: float  # when it enters the corridor (0: already inside)
    t_out_s: float  # when it has left it (inf: it stays)
    t_front_s: float  # when the ego's front reaches the crossing point
    t_clear_s: float  # when the ego's rear has passed it

    def conflicts(self, margin_s: float) -> bool:
        """The two occupy the crossing within `margin_s` of each other."""
        return self.t_front_s < self.t_out_s + margin_s and self.t_clear_s > self.t_in_s - margin_s


def path_crossing(ego: EgoState, obj: PerceivedObject, half_width_m: float, ego_length_m: float,
                  pullaway_mps: float, horizon_s: float) -> PathCrossing | None:
    """The road user's crossing of the ego's corridor ahead within `horizon_s`, or None."""
    f = to_ego_frame(ego, obj)
    vl = f.vl_mps
    if abs(f.l_m) <= half_width_m:
        t_in = 0.0
        t_out = math.inf if abs(vl) < 1e-3 else (half_width_m - math.copysign(1.0, vl) * f.l_m) / abs(vl)
    elif f.l_m * vl < 0.0:  # outside and moving towards the ego's path
        t_in = (abs(f.l_m) - half_width_m) / abs(vl)
        t_out = (abs(f.l_m) + half_width_m) / abs(vl)
    else:
        return None
    if t_in > horizon_s:
        return None
    s = f.s_m + f.vs_mps * t_in
    half_obj = max(obj.length_m, obj.width_m) / 2
    front_gap = s - half_obj - ego_length_m / 2
    if front_gap <= 0.0:
        return None  # beside or behind the ego's front: not a crossing ahead
    v = max(ego.speed_mps, pullaway_mps)
    return PathCrossing(s, front_gap, t_in, t_out, front_gap / v, (s + half_obj + ego_length_m / 2) / v)
