"""Connected vehicles' low-level control: commands in, a kinematic bicycle on the road.

The controller has no perception and no safety of its own: it follows its route and its latest
command, nothing else; whether it hits something is decided by the commands it gets.

Command interpretation (one command stands until the next replaces it; before the first, the
scenario's `initial_action` at the spawn speed, by default keep):

    keep, none, go, slow_down  follow the route at target_speed (slow_down: the node sends the
                               reduced speed, firmware_py ActionTargets halves it; the world
                               takes target_speed as given)
    merge                      follow the route through the merge into the target lane
                               (the ramp route itself joins the lane; lane_change is ignored)
    no_merge, yield            as keep, but stop with the front bumper at the hold line of the
                               zone ahead (its entry) and wait there; braking as hard as needed
                               up to max_decel; once the front is past the line, as keep
    stop                       brake to a standstill in lane and stay
    lane_change_left / _right  as keep, and drive in the lane left / right of the route's lane
    lane_change field          level, not an event: LEFT / RIGHT = drive in the parallel lane on
                               that side of the route's lane while requested (if there is one
                               there; otherwise ignored), NONE = the route's own lane; ignored
                               under merge and no_merge

Longitudinal: a_des = clip(k (v_ref - v), -a_down, a_up), k = 1/s, with a_up, a_down = |target_accel|
when it is non-zero (the sign is ignored), else the comfort values (up 2.0, down 3.0, down 4.0
for stop); capped by the vehicle's limits (max accel 3.0, max brake 8.0 m/s^2); the change of
acceleration is limited to 10 m/s^3 (a full brake builds up in 0.8 s); no reversing.
Hold lines: a_des = min(a_des, a_line) with a_line = -v^2 / (2 gap) when that exceeds 0.6 of the
comfort decel, else a P law on the speed profile sqrt(2 comfort_decel gap). Below 0.5 m/s with a
target of 0 it brakes at a_down, so a stop ends at a standstill; a stop with a given target
accel brakes at that deceleration all the way to a standstill (no P-law tail).

Lateral: pure pursuit on the route path (shifted by the commanded lane offset, which moves at
1 m/s toward its target: a lane change takes about 3.5 s) from the rear axle, look-ahead
clip(2 + 0.4 v, 4, 25) m; steering limited to +-0.6 rad at 0.7 rad/s. Kinematic bicycle on the
rear axle: x' = v cos(psi), y' = v sin(psi), psi' = v tan(delta) / wheelbase, integrated in
substeps of at most 0.05 s along chords of the constant-curvature arc (exact circles). Reported x, y are the box centre, wheelbase / 2 ahead of the rear
axle.

A CAV with `hold_until_s` ignores commands before that time and keeps its `initial_action` (a
helper waiting at a crossing: initial_action stop at speed 0). After a collision a CAV stops where it is and ignores commands. Reaching its route's end (centre
within 1 m of it) it is finished: it stays where it is and leaves the set of road users.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from firmware_py.can.messages import Action, LaneChange, Zone
from hil_sim.world.pathbank import PathBank
from hil_sim.world.road import Layout
from hil_sim.world.types import CommandLike


@dataclass(frozen=True)
class ControlLimits:
    comfort_accel_mps2: float = 2.0
    comfort_decel_mps2: float = 3.0
    stop_decel_mps2: float = 4.0
    max_accel_mps2: float = 3.0
    max_decel_mps2: float = 8.0
    jerk_mps3: float = 10.0
    speed_gain_per_s: float = 1.0
    max_steer_rad: float = 0.6
    steer_rate_radps: float = 0.7
    lookahead_base_m: float = 2.0
    lookahead_gain_s: float = 0.4
    lookahead_min_m: float = 4.0
    lookahead_max_m: float = 25.0
    lane_offset_rate_mps: float = 1.0
    substep_s: float = 0.05
    finish_margin_m: float = 1.0


@dataclass(frozen=True)
class CavSpec:
    id: int
    name: str
    route: str
    start_s_m: float
    speed_mps: float
    length_m: float = 4.6
    width_m: float = 1.9
    height_m: float = 1.5
    wheelbase_m: float = 2.8
    zone: Zone = Zone.NONE
    initial_action: Action = Action.KEEP
    hold_until_s: float = 0.0  # until then the vehicle ignores its node's commands (waits, e.g. at a crossing)


_HOLD_ACTIONS = (int(Action.NO_MERGE), int(Action.YIELD))
_NO_LANE_CHANGE = (int(Action.MERGE), int(Action.NO_MERGE))


class Cavs:
    def __init__(self, specs: list[CavSpec], bank: PathBank, layout: Layout, limits: ControlLimits = ControlLimits()) -> None:
        self.specs = specs
        self.bank = bank
        self.layout = layout
        self.lim = limits
        n = self.n = len(specs)
        self.ids = np.array([c.id for c in specs], dtype=np.int64)
        self.ridx = np.array([bank.index[c.route] for c in specs], dtype=np.int64)
        self.length = np.array([c.length_m for c in specs], dtype=np.float64)
        self.width = np.array([c.width_m for c in specs], dtype=np.float64)
        self.height = np.array([c.height_m for c in specs], dtype=np.float64)
        self.wb = np.array([c.wheelbase_m for c in specs], dtype=np.float64)
        s0 = np.array([c.start_s_m for c in specs], dtype=np.float64)
        xy, hd = bank.pose(self.ridx, s0)
        self.yaw = hd.copy()
        self.xr = xy[:, 0] - 0.5 * self.wb * np.cos(hd)
        self.yr = xy[:, 1] - 0.5 * self.wb * np.sin(hd)
        self.v = np.array([c.speed_mps for c in specs], dtype=np.float64)
        self.a = np.zeros(n)
        self.steer = np.zeros(n)
        self.s_c = s0.copy()  # centre's route arc length
        self.s_r = s0 - 0.5 * self.wb
        self.progress = s0.copy()
        self.start_s = s0.copy()
        self.d_cmd = np.zeros(n)
        self.tgt_v = self.v.copy()
        self.tgt_a = np.zeros(n)
        self.lane_req = np.zeros(n, dtype=np.int64)
        self.action = np.array([int(c.initial_action) for c in specs], dtype=np.int64)
        self.crashed = np.zeros(n, dtype=bool)
        self.finished = np.zeros(n, dtype=bool)
        self.commands_applied = np.zeros(n, dtype=np.int64)
        self._search_ahead_m = 8.5

    def apply(self, i: int, cmd: CommandLike) -> None:
        self.tgt_v[i] = max(float(cmd.target_speed_mps), 0.0)
        self.tgt_a[i] = abs(float(cmd.target_accel_mps2))
        self.lane_req[i] = int(cmd.lane_change)
        self.action[i] = int(cmd.action)
        self.commands_applied[i] += 1

    def centre(self) -> tuple[np.ndarray, np.ndarray]:
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        return np.stack([self.xr + 0.5 * self.wb * c, self.yr + 0.5 * self.wb * s], axis=1), self.yaw

    @property
    def yaw_rate(self) -> np.ndarray:
        return self.v * np.tan(self.steer) / self.wb

    @property
    def live(self) -> np.ndarray:
        return ~self.crashed & ~self.finished

    def crash(self, i: int) -> None:
        self.crashed[i] = True
        self.v[i] = 0.0
        self.a[i] = 0.0

    # --- one step ------------------------------------------------------------------------------
    def step(self, dt_s: float) -> None:
        self._search_ahead_m = 4.0 + 45.0 * dt_s  # the projection window covers 45 m/s
        live = np.nonzero(self.live)[0]
        if len(live) == 0:
            return
        lim = self.lim
        self._lane_offsets(live, dt_s)
        a_des = self._longitudinal(live)
        da = np.clip(a_des - self.a[live], -lim.jerk_mps3 * dt_s, lim.jerk_mps3 * dt_s)
        a = self.a[live] + da
        a = np.where((self.v[live] <= 0.0) & (a < 0.0), 0.0, a)
        delta_des = self._pure_pursuit(live)
        max_d = lim.steer_rate_radps * dt_s
        delta = np.clip(self.steer[live] + np.clip(delta_des - self.steer[live], -max_d, max_d),
                        -lim.max_steer_rad, lim.max_steer_rad)
        xr, yr, yaw, v = bicycle(self.xr[live], self.yr[live], self.yaw[live], self.v[live], a, delta, self.wb[live],
                                 dt_s, lim.substep_s)
        self.xr[live], self.yr[live], self.v[live], self.steer[live], self.yaw[live] = xr, yr, v, delta, yaw
        self.a[live] = np.where(v > 0.0, a, np.maximum(a, 0.0))
        self._locate(live)
        ends = self.bank.length[self.ridx[live]]
        self.finished[live] |= self.s_c[live] >= ends - lim.finish_margin_m

    def _locate(self, idx: np.ndarray) -> None:
        """Update the rear axle's and the centre's route arc lengths (and the progress made)."""
        xy, _ = self.centre()
        ahead = self._search_ahead_m
        self.s_r[idx], _ = self.bank.project_near(self.ridx[idx], np.stack([self.xr[idx], self.yr[idx]], axis=1),
                                                  self.s_r[idx], 2.0, ahead)
        self.s_c[idx], _ = self.bank.project_near(self.ridx[idx], xy[idx], self.s_c[idx], 2.0, ahead)
        self.progress[idx] = np.maximum(self.progress[idx], self.s_c[idx])

    def lateral_offset(self) -> np.ndarray:
        xy, _ = self.centre()
        _, d = self.bank.project_near(self.ridx, xy, self.s_c)
        return d

    # --- control laws ----------------------------------------------------------------------------
    def _lane_offsets(self, live: np.ndarray, dt_s: float) -> None:
        target = np.zeros(len(live))
        for k, i in enumerate(live):
            act = int(self.action[i])
            req = int(self.lane_req[i])
            if act == int(Action.LANE_CHANGE_LEFT):
                req = int(LaneChange.LEFT)
            elif act == int(Action.LANE_CHANGE_RIGHT):
                req = int(LaneChange.RIGHT)
            if req == int(LaneChange.NONE) or act in _NO_LANE_CHANGE:
                continue
            lane_id, _ = self.bank.routes[self.ridx[i]].lane_at(float(self.s_c[i]))
            lane = self.layout.lanes[lane_id]
            other = lane.left if req == int(LaneChange.LEFT) else lane.right
            if other is not None:
                w = 0.5 * (lane.width_m + self.layout.lanes[other].width_m)
                target[k] = w if req == int(LaneChange.LEFT) else -w
        step = self.lim.lane_offset_rate_mps * dt_s
        self.d_cmd[live] += np.clip(target - self.d_cmd[live], -step, step)

    def _longitudinal(self, live: np.ndarray) -> np.ndarray:
        lim = self.lim
        act = self.action[live]
        v = self.v[live]
        stop = act == int(Action.STOP)
        v_ref = np.where(stop, 0.0, self.tgt_v[live])
        given = self.tgt_a[live] > 0.0
        a_up = np.minimum(np.where(given, self.tgt_a[live], lim.comfort_accel_mps2), lim.max_accel_mps2)
        a_dn = np.minimum(np.where(given, self.tgt_a[live],
                                   np.where(stop, lim.stop_decel_mps2, lim.comfort_decel_mps2)), lim.max_decel_mps2)
        a_des = np.clip(lim.speed_gain_per_s * (v_ref - v), -a_dn, a_up)
        a_des = np.where((v_ref < 0.1) & (v < 0.5), -a_dn, a_des)  # finish a stop instead of creeping to it
        # a stop at a commanded deceleration holds it to a standstill: the P law would soften the
        # last metres (below a_dn m/s it asks for only v m/s^2), and a stop that was planned to
        # end short of a pedestrian would end in her path
        a_des = np.where(stop & given, -a_dn, a_des)
        for k in np.nonzero(np.isin(act, _HOLD_ACTIONS))[0]:
            i = live[k]
            zone = self.bank.routes[self.ridx[i]].zone_at(float(self.s_c[i]))
            if zone is None:
                continue
            gap = zone.entry_s_m - (self.s_c[i] + 0.5 * self.length[i])
            if gap < -0.5:
                continue  # already past the line: proceed
            a_des[k] = min(a_des[k], self._line_accel(float(v[k]), float(gap), float(a_dn[k])))
        return a_des

    def _line_accel(self, v: float, gap: float, decel: float) -> float:
        """Acceleration that stops the front bumper at a line `gap` ahead."""
        lim = self.lim
        if gap <= 0.3:
            return -lim.max_decel_mps2 if v > 0.0 else -decel
        need = v * v / (2.0 * gap)
        if need > 0.6 * decel:
            return -min(need, lim.max_decel_mps2)
        return lim.speed_gain_per_s * (math.sqrt(2.0 * decel * gap) - v)

    def _pure_pursuit(self, live: np.ndarray) -> np.ndarray:
        lim = self.lim
        v = self.v[live]
        ld = np.clip(lim.lookahead_base_m + lim.lookahead_gain_s * v, lim.lookahead_min_m, lim.lookahead_max_m)
        ridx = self.ridx[live]
        p, hd = self.bank.pose(ridx, self.s_r[live] + ld)
        p = p + self.d_cmd[live][:, None] * np.stack([-np.sin(hd), np.cos(hd)], axis=1)
        dx, dy = p[:, 0] - self.xr[live], p[:, 1] - self.yr[live]
        dist = np.maximum(np.hypot(dx, dy), 1.0)
        alpha = np.arctan2(dy, dx) - self.yaw[live]
        return np.arctan2(2.0 * self.wb[live] * np.sin(alpha), dist)


def bicycle(xr: np.ndarray, yr: np.ndarray, yaw: np.ndarray, v: np.ndarray, a: np.ndarray, delta: np.ndarray,
            wheelbase: np.ndarray, dt_s: float, substep_s: float = 0.05) -> tuple[np.ndarray, ...]:
    """Kinematic bicycle on the rear axle over `dt_s` (constant acceleration and steering, substeps
    of at most `substep_s`, speed held at >= 0): new rear-axle x, y, heading (wrapped), speed."""
    n_sub = max(1, math.ceil(dt_s / substep_s - 1e-9))
    h = dt_s / n_sub
    k = np.tan(delta) / wheelbase
    for _ in range(n_sub):
        v_new = np.maximum(v + a * h, 0.0)
        ds = 0.5 * (v + v_new) * h
        mid = yaw + 0.5 * k * ds  # the chord of a constant-curvature arc points along its mid heading
        xr = xr + ds * np.cos(mid)
        yr = yr + ds * np.sin(mid)
        yaw = yaw + k * ds
        v = v_new
    return xr, yr, (yaw + math.pi) % (2 * math.pi) - math.pi, v
