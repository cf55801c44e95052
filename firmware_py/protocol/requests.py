"""SPARE requests and object-report answers, both sides.

Asking side: `build_request` names a corridor around the ego's path (ego position to ego goal,
optionally extended behind and beyond). Answering side: `objects_for_request` picks what lies in
that corridor, `plan_answers` packs the answers of one cycle into OBJECT_REPORT frames. Receiving
side: `ReportCollector` keeps only answers we asked for, and fresh enough, and (with `hold_s`)
holds each helper's objects for a short while, predicted to the present, so one lost answer
does not make a road user vanish from the ego's scene for a cycle.

"Most useful first" means: lower u_p first (the requester fuses by minimum uncertainty, so a
confident view can only help it), then nearer the requester's path, then lower id for a stable
order.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

from firmware_py.can.ids import BROADCAST
from firmware_py.can.messages import OBJECTS_PER_REPORT, ObjectReport, SpareRequest
from firmware_py.perception.objects import PerceivedObject, from_reported, to_reported

XY = tuple[float, float]


@dataclass(frozen=True, slots=True)
class RequestConfig:
    half_width_m: float = 10.0
    extend_back_m: float = 0.0  # corridor starts this far behind the ego (traffic closing from behind)
    extend_ahead_m: float = 0.0  # and ends this far beyond the goal
    class_mask: int = 0x0F  # bit k: CLASSES[k]
    max_objects: int = 16
    max_age_s: float = 1.0


def build_request(own_address: int, peer: int, ego_xy: XY, ego_goal_xy: XY, request_seq: int,
                  config: RequestConfig = RequestConfig()) -> SpareRequest:
    """The request the ego sends to one selected peer."""
    dx, dy = ego_goal_xy[0] - ego_xy[0], ego_goal_xy[1] - ego_xy[1]
    norm = math.hypot(dx, dy)
    ux, uy = (dx / norm, dy / norm) if norm > 0.0 else (0.0, 0.0)
    start = (ego_xy[0] - ux * config.extend_back_m, ego_xy[1] - uy * config.extend_back_m)
    end = (ego_goal_xy[0] + ux * config.extend_ahead_m, ego_goal_xy[1] + uy * config.extend_ahead_m)
    return SpareRequest(source=own_address, destination=peer, request_seq=request_seq % 256,
                        want_objects=True, class_mask=config.class_mask, max_objects=config.max_objects,
                        region_start_m=start, region_end_m=end, region_half_width_m=config.half_width_m,
                        max_age_s=config.max_age_s)


def distance_to_segment(p: XY, a: XY, b: XY) -> float:
    """Euclidean distance from p to the segment ab (a point when a == b)."""
    abx, aby = b[0] - a[0], b[1] - a[1]
    length2 = abx * abx + aby * aby
    t = 0.0 if length2 == 0.0 else min(max(((p[0] - a[0]) * abx + (p[1] - a[1]) * aby) / length2, 0.0), 1.0)
    return math.hypot(p[0] - (a[0] + t * abx), p[1] - (a[1] + t * aby))


def _path_distance(obj: PerceivedObject, request: SpareRequest) -> float:
    return distance_to_segment(obj.xy_m, request.region_start_m, request.region_end_m)


def objects_for_request(objects: Iterable[PerceivedObject], request: SpareRequest,
                        now_s: float) -> list[PerceivedObject]:
    """What the request asks for, most useful first, at most `max_objects`."""
    chosen = [o for o in objects
              if _path_distance(o, request) <= request.region_half_width_m
              and request.class_mask >> o.top_class & 1
              and now_s - o.t_observed_s <= request.max_age_s]
    chosen.sort(key=lambda o: (o.u_p, _path_distance(o, request), o.object_id))
    return chosen[:request.max_objects]


@dataclass(frozen=True, slots=True)
class AnswerPlan:
    reports: tuple[ObjectReport, ...]  # in send order; more_follow on all but the last
    cut: tuple[PerceivedObject, ...]  # wanted, but beyond the frame budget
    destinations: dict[int, int] = field(default_factory=dict)  # object_id -> destination address


def plan_answers(requests: Sequence[SpareRequest], objects: Sequence[PerceivedObject], now_s: float,
                 tick: int, own_address: int, frame_budget: int) -> AnswerPlan:
    """This cycle's answers to every request addressed to `own_address`, groupcast.

    Each object goes on the bus once: to its one requester, or to BROADCAST when several asked for
    it. Objects with the same destination share frames, two per frame, in usefulness order; frames
    are sent most useful first and those beyond `frame_budget` are cut.
    """
    latest: dict[int, SpareRequest] = {}
    for req in requests:  # a requester's later request replaces its earlier one
        if req.destination == own_address and req.want_objects:
            latest[req.source] = req
    wanted: dict[int, list[int]] = {}
    key: dict[int, tuple[float, float, int]] = {}
    by_id = {o.object_id: o for o in objects}
    for requester in sorted(latest):
        req = latest[requester]
        for obj in objects_for_request(objects, req, now_s):
            wanted.setdefault(obj.object_id, []).append(requester)
            k = (obj.u_p, _path_distance(obj, req), obj.object_id)
            key[obj.object_id] = min(key.get(obj.object_id, k), k)
    destinations = {oid: (asked[0] if len(asked) == 1 else BROADCAST) for oid, asked in wanted.items()}
    groups: dict[int, list[int]] = {}
    for oid in sorted(wanted, key=key.__getitem__):
        groups.setdefault(destinations[oid], []).append(oid)
    frames = [(dest, ids[i:i + OBJECTS_PER_REPORT]) for dest, ids in groups.items()
              for i in range(0, len(ids), OBJECTS_PER_REPORT)]
    frames.sort(key=lambda f: key[f[1][0]])
    kept, dropped = frames[:max(frame_budget, 0)], frames[max(frame_budget, 0):]
    reports = tuple(
        ObjectReport(source=own_address, destination=dest, tick=tick % 256,
                     objects=tuple(to_reported(by_id[oid], now_s) for oid in ids), more_follow=i < len(kept) - 1)
        for i, (dest, ids) in enumerate(kept))
    cut = tuple(by_id[oid] for _, ids in dropped for oid in ids)
    return AnswerPlan(reports, cut, destinations)


@dataclass(slots=True)
class CollectorStats:
    accepted_objects: int = 0
    stale_objects: int = 0  # older than the request's max_age
    late_reports: int = 0  # the request they answer is older than max_request_age_cycles
    unrequested_reports: int = 0  # from a peer we never asked
    not_for_us: int = 0  # addressed to another node


class ReportCollector:
    """Receiver side: collects the objects of answers to our own requests.

    `hold_s` > 0: `take(now_s)` returns, per helper, the latest version of every object it
    reported whose observation is at most `hold_s` old, moved to `now_s` at its reported speed and
    heading (constant velocity; `t_observed_s` keeps the observation time, so the age stays
    visible). Answers travel on a lossy bus: without holding, a single lost OBJECT_REPORT drops
    the hidden pedestrian from the scene for that cycle and the rules' demand flickers between
    stop and keep. With `hold_s` = 0, only what arrived since the last take (as reported)."""

    def __init__(self, own_address: int, max_request_age_cycles: int = 1, hold_s: float = 0.0) -> None:
        if hold_s < 0.0:
            raise ValueError(f"hold_s must be >= 0, got {hold_s}")
        self.own_address = own_address
        self.max_request_age_cycles = max_request_age_cycles
        self.hold_s = hold_s
        self.stats = CollectorStats()
        self._asked: dict[int, tuple[int, SpareRequest]] = {}  # peer -> (cycle asked, request)
        self._received: dict[int, dict[int, PerceivedObject]] = {}
        self._held: dict[int, dict[int, PerceivedObject]] = {}  # helper -> object id -> latest report

    def note_request(self, request: SpareRequest, cycle: int) -> None:
        self._asked[request.destination] = (cycle, request)

    def offer(self, report: ObjectReport, cycle: int, now_s: float) -> int:
        """Take what is usable from one decoded report; returns how many objects were kept."""
        if report.destination not in (self.own_address, BROADCAST):
            self.stats.not_for_us += 1
            return 0
        asked = self._asked.get(report.source)
        if asked is None:
            self.stats.unrequested_reports += 1
            return 0
        asked_cycle, request = asked
        if cycle - asked_cycle > self.max_request_age_cycles:
            self.stats.late_reports += 1
            return 0
        kept = 0
        for rep in report.objects:
            if rep.age_s > request.max_age_s:
                self.stats.stale_objects += 1
                continue
            self._received.setdefault(report.source, {})[rep.object_id] = from_reported(rep, report.source, now_s)
            kept += 1
        self.stats.accepted_objects += kept
        return kept

    def take(self, now_s: float | None = None) -> dict[int, list[PerceivedObject]]:
        """The objects per helper address, ordered by id: those collected since the last take, or
        with `hold_s` > 0 (then `now_s` is needed) the held ones, predicted to `now_s`."""
        received, self._received = self._received, {}
        if self.hold_s <= 0.0:
            return {src: [objs[k] for k in sorted(objs)] for src, objs in sorted(received.items())}
        if now_s is None:
            raise ValueError("ReportCollector.take: now_s is needed when hold_s > 0")
        for src, objs in received.items():
            self._held.setdefault(src, {}).update(objs)
        out: dict[int, list[PerceivedObject]] = {}
        for src in sorted(self._held):
            objs = {k: o for k, o in self._held[src].items() if now_s - o.t_observed_s <= self.hold_s}
            self._held[src] = objs
            if objs:
                out[src] = [predicted(objs[k], now_s) for k in sorted(objs)]
        self._held = {src: objs for src, objs in self._held.items() if objs}
        return out


def predicted(obj: PerceivedObject, now_s: float) -> PerceivedObject:
    """The object moved to `now_s` at constant velocity (its observation time unchanged)."""
    dt = max(now_s - obj.t_observed_s, 0.0)
    if dt == 0.0 or obj.speed_mps == 0.0:
        return obj
    return dataclasses.replace(obj, x_m=obj.x_m + obj.speed_mps * math.cos(obj.yaw_rad) * dt,
                               y_m=obj.y_m + obj.speed_mps * math.sin(obj.yaw_rad) * dt)
