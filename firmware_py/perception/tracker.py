"""Multi-object tracker on the map: a constant-velocity Kalman filter per track, SciPy assignment.

State (x, y, vx, vy) in the map frame (ENU, m and m/s); the time step comes from the timestamps
passed to `update` (time is data). Process noise: white acceleration of `accel_std_mps2`.
Measurement noise: each LocatedObject's own covariance (it grows with range).

Each cycle: predict every track to `t_s`; cost = squared Mahalanobis distance of each measurement
to each track's predicted position, gated by `gate_chi2` (25, about 5 sigma: generous on purpose,
since the measurement covariance is a model, and the assignment takes the cheapest pairs anyway)
and by `max_gate_m`; the assignment is `scipy.optimize.linear_sum_assignment`; unassigned
measurements start tentative tracks. A tentative track is confirmed after `confirm_hits` hits, and
only then gets an id (ids count from 1 and are never reused); it is dropped at its first miss. A
confirmed track is kept, coasting, until it has gone `max_coast_s` without a hit. Classes do not
gate the assignment (a car's top class may flip to truck between frames).

A confirmed track is reported (returned by `update`) once it has *settled*: its speed standard
deviation at a hit has come down to `report_max_speed_std_mps` (4 m/s), or it has had
`report_after_hits` hits if that is set (off by default); it stays settled after.
Why: a track starts at zero velocity, `init_speed_std_mps` either way, so its first velocities
are pulled towards zero, the more so the noisier its positions are. With the former prior of
10 m/s, 1 m of position noise had a 25 m/s car reported at about 10 m/s on its second hit, 2 m of
noise (a car some 40 m off) at about 5 m/s; with 20 m/s and reported once settled, at about 25 and
24 m/s (tests/test_perception_tracker.py). A planner that times a merge by the other car's speed
is misled by the early, low figure. The price is latency where positions are noisy: on rendered
sequences (models/detector/localization_error.py) the first report of a road user comes a median
of 4 frames (p90 9) after its first detection instead of 1 (p90 3), and more of the briefly seen,
far ones are never reported. `snapshots()` shows every confirmed track, settled or not.

Reported per confirmed track: the filter's state at its last hit (so that position and
`t_observed_s` agree; the receiver can extrapolate with speed and yaw); heading from the velocity
when it is known to be moving (speed above `moving_speed_mps` and above twice its own standard
deviation), otherwise the last such heading, or the first measurement's yaw hint; speed along that
heading (`to_perceived`). The class vector is an exponential moving average of the measurements'
vectors (`class_ema_alpha` is the new measurement's weight; 1.0 keeps the latest detection's
vector as it is).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from .localize import LocatedObject
from .objects import PerceivedObject
from .size_prior import SizePrior, priors_by_index

_H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
_BIG = 1e12


@dataclass(frozen=True, slots=True)
class TrackerConfig:
    accel_std_mps2: float = 2.0
    init_speed_std_mps: float = 20.0  # road speeds: a prior of 0 +- 10 m/s pulled 28 m/s cars down
    gate_chi2: float = 25.0  # about 5 sigma: the measurement covariance is a model, not a fact
    max_gate_m: float = 8.0
    confirm_hits: int = 2
    max_coast_s: float = 0.5
    class_ema_alpha: float = 0.5
    moving_speed_mps: float = 0.5
    # A confirmed track is reported only once its speed standard deviation (from the filter's
    # covariance at its last hit) has come down to this; None reports every confirmed track.
    report_max_speed_std_mps: float | None = 4.0
    # ... or once it has had this many hits, settled or not (far objects settle slowly); None: never.
    report_after_hits: int | None = None


@dataclass(frozen=True, slots=True)
class TrackSnapshot:
    track_id: int  # 0 while tentative
    x_m: float
    y_m: float
    vx_mps: float
    vy_mps: float
    speed_mps: float
    heading_rad: float
    class_conf: tuple[float, ...]
    top_class: int
    t_last_hit_s: float
    hits: int
    confirmed: bool
    pos_std_m: float  # sqrt of the mean of the position variances at the last hit
    speed_std_mps: float  # sqrt of the mean of the velocity variances at the last hit
    settled: bool  # its speed std has come down to `report_max_speed_std_mps` (once settled, stays so)


class _Track:
    __slots__ = ("P", "P_hit", "class_conf", "confirmed", "heading", "hits", "settled", "t_last_hit", "track_id", "x",
                 "x_hit")

    def __init__(self, m: LocatedObject, t_s: float, init_speed_std: float) -> None:
        self.track_id = 0
        self.x = np.array([m.x_m, m.y_m, 0.0, 0.0])
        self.P = np.zeros((4, 4))
        self.P[:2, :2] = m.cov_matrix()
        self.P[2, 2] = self.P[3, 3] = init_speed_std ** 2
        self.x_hit, self.P_hit = self.x.copy(), self.P.copy()
        self.class_conf = np.asarray(m.class_conf, dtype=np.float64)
        self.hits = 1
        self.t_last_hit = t_s
        self.heading = m.yaw_hint_rad
        self.confirmed = False
        self.settled = False

    def speed_std(self) -> float:
        return math.sqrt(0.5 * (self.P_hit[2, 2] + self.P_hit[3, 3]))


class Tracker:
    def __init__(self, config: TrackerConfig | None = None) -> None:
        self.config = config or TrackerConfig()
        self._tracks: list[_Track] = []
        self._t_s: float | None = None
        self._next_id = 1

    def update(self, measurements: Sequence[LocatedObject], t_s: float) -> list[TrackSnapshot]:
        """Take this frame's measurements at `t_s`; return the confirmed tracks that are reported."""
        cfg = self.config
        if self._t_s is not None and t_s < self._t_s:
            raise ValueError(f"tracker time went backwards: {t_s} s after {self._t_s} s")
        dt = 0.0 if self._t_s is None else t_s - self._t_s
        self._t_s = t_s
        for tr in self._tracks:
            self._predict(tr, dt)
        assigned_t, assigned_m = self._assign(measurements)
        for ti, mi in zip(assigned_t, assigned_m):
            self._correct(self._tracks[ti], measurements[mi], t_s)
        hit = set(assigned_t)
        kept = []
        for i, tr in enumerate(self._tracks):
            if i in hit or tr.confirmed and t_s - tr.t_last_hit <= cfg.max_coast_s:
                kept.append(tr)
        matched_m = set(assigned_m)
        for mi, m in enumerate(measurements):
            if mi not in matched_m:
                kept.append(_Track(m, t_s, cfg.init_speed_std_mps))
        limit = cfg.report_max_speed_std_mps
        for tr in kept:
            if not tr.confirmed and tr.hits >= cfg.confirm_hits:
                tr.confirmed, tr.track_id = True, self._next_id
                self._next_id += 1
            if tr.confirmed and not tr.settled and (limit is None or tr.speed_std() <= limit
                                                    or cfg.report_after_hits is not None
                                                    and tr.hits >= cfg.report_after_hits):
                tr.settled = True
        self._tracks = kept
        return [self._snapshot(tr) for tr in kept if tr.confirmed and tr.settled]

    def snapshots(self, include_tentative: bool = False) -> list[TrackSnapshot]:
        """Every confirmed track, settled or not (and the tentative ones if asked)."""
        return [self._snapshot(tr) for tr in self._tracks if tr.confirmed or include_tentative]

    def _predict(self, tr: _Track, dt: float) -> None:
        if dt == 0.0:
            return
        F = np.eye(4)
        F[0, 2] = F[1, 3] = dt
        g = np.array([0.5 * dt * dt, dt])
        q = self.config.accel_std_mps2 ** 2 * np.outer(g, g)
        Q = np.zeros((4, 4))
        Q[np.ix_([0, 2], [0, 2])] = q
        Q[np.ix_([1, 3], [1, 3])] = q
        tr.x = F @ tr.x
        tr.P = F @ tr.P @ F.T + Q

    def _assign(self, ms: Sequence[LocatedObject]) -> tuple[list[int], list[int]]:
        cfg = self.config
        if not self._tracks or not ms:
            return [], []
        cost = np.full((len(self._tracks), len(ms)), _BIG)
        for i, tr in enumerate(self._tracks):
            S_base = _H @ tr.P @ _H.T
            for j, m in enumerate(ms):
                y = np.array([m.x_m - tr.x[0], m.y_m - tr.x[1]])
                if math.hypot(y[0], y[1]) > cfg.max_gate_m:
                    continue
                d2 = float(y @ np.linalg.solve(S_base + m.cov_matrix(), y))
                if d2 <= cfg.gate_chi2:
                    cost[i, j] = d2
        rows, cols = linear_sum_assignment(cost)
        ok = cost[rows, cols] < _BIG
        return rows[ok].tolist(), cols[ok].tolist()

    def _correct(self, tr: _Track, m: LocatedObject, t_s: float) -> None:
        cfg = self.config
        R = m.cov_matrix()
        S = _H @ tr.P @ _H.T + R
        K = tr.P @ _H.T @ np.linalg.inv(S)
        tr.x = tr.x + K @ (np.array([m.x_m, m.y_m]) - _H @ tr.x)
        I_KH = np.eye(4) - K @ _H
        tr.P = I_KH @ tr.P @ I_KH.T + K @ R @ K.T  # Joseph form: stays symmetric positive definite
        tr.x_hit, tr.P_hit = tr.x.copy(), tr.P.copy()
        a = cfg.class_ema_alpha
        tr.class_conf = (1.0 - a) * tr.class_conf + a * np.asarray(m.class_conf, dtype=np.float64)
        tr.hits += 1
        tr.t_last_hit = t_s
        speed = math.hypot(tr.x[2], tr.x[3])
        speed_std = math.sqrt(0.5 * (tr.P[2, 2] + tr.P[3, 3]))
        if speed > max(cfg.moving_speed_mps, 2.0 * speed_std):
            tr.heading = math.atan2(tr.x[3], tr.x[2])

    @staticmethod
    def _snapshot(tr: _Track) -> TrackSnapshot:
        x = tr.x_hit
        conf = tuple(float(c) for c in np.clip(tr.class_conf, 0.0, 1.0))
        top = max(range(len(conf)), key=lambda k: (conf[k], -k))
        return TrackSnapshot(track_id=tr.track_id, x_m=float(x[0]), y_m=float(x[1]), vx_mps=float(x[2]),
                             vy_mps=float(x[3]), speed_mps=float(math.hypot(x[2], x[3])), heading_rad=tr.heading,
                             class_conf=conf, top_class=top, t_last_hit_s=tr.t_last_hit, hits=tr.hits,
                             confirmed=tr.confirmed, pos_std_m=float(math.sqrt(0.5 * (tr.P_hit[0, 0] + tr.P_hit[1, 1]))),
                             speed_std_mps=tr.speed_std(), settled=tr.settled)


def to_perceived(snap: TrackSnapshot, u_p: float, source: int,
                 priors: dict[str, SizePrior] | None = None) -> PerceivedObject:
    """A confirmed track as the rest of the system consumes it; length and width from the class prior.

    Speed is reported along the heading: the component of the velocity on it (so that a track whose
    heading is held while nearly stopped does not report its noise as speed the wrong way).
    """
    prior = priors_by_index(priors)[snap.top_class]
    speed = snap.vx_mps * math.cos(snap.heading_rad) + snap.vy_mps * math.sin(snap.heading_rad)
    return PerceivedObject(object_id=snap.track_id, class_conf=snap.class_conf,  # type: ignore[arg-type]
                           u_p=min(max(u_p, 0.0), 1.0), x_m=snap.x_m, y_m=snap.y_m, length_m=prior.length_m,
                           width_m=prior.width_m, yaw_rad=snap.heading_rad, speed_mps=speed,
                           t_observed_s=snap.t_last_hit_s, source=source)
