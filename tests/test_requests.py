"""SPARE requests, groupcast answers, the frame budget, the receiver's checks, wire conversions."""

from __future__ import annotations

import math
from collections import Counter

import pytest

from firmware_py.can.ids import BROADCAST
from firmware_py.can.messages import ObjectReport, SpareRequest
from firmware_py.perception.objects import PerceivedObject, from_reported, to_reported
from firmware_py.protocol.requests import (ReportCollector, RequestConfig, build_request, objects_for_request,
                                           plan_answers)

HELPER = 7
NOW = 100.0


def obj(oid: int, x: float, y: float = 0.0, u_p: float = 0.3, top: int = 0, t: float = NOW,
        speed: float = 10.0) -> PerceivedObject:
    conf = tuple(1.0 - u_p if k == top else u_p / 3 for k in range(4))
    return PerceivedObject(oid, conf, u_p, x, y, 4.5, 1.9, 0.3, speed, t, HELPER)  # type: ignore[arg-type]


def request(requester: int, start=(0.0, 0.0), end=(100.0, 0.0), **kw) -> SpareRequest:
    fields = dict(class_mask=0x0F, max_objects=16, region_half_width_m=5.0, max_age_s=1.0) | kw
    return SpareRequest(source=requester, destination=HELPER, region_start_m=start, region_end_m=end, **fields)


def test_build_request_spans_the_ego_path() -> None:
    req = build_request(1, HELPER, (0.0, 0.0), (10.0, 0.0), 300,
                        RequestConfig(half_width_m=8.0, extend_back_m=5.0, extend_ahead_m=2.0))
    assert req.source == 1 and req.destination == HELPER and req.request_seq == 300 % 256
    assert req.region_start_m == (-5.0, 0.0) and req.region_end_m == (12.0, 0.0)
    assert req.region_half_width_m == 8.0


def test_corridor_class_and_age_filters() -> None:
    objects = [obj(1, 50.0, 4.9), obj(2, 50.0, 5.1), obj(3, 105.5, 0.0), obj(4, 104.0, 0.0),
               obj(5, 20.0, top=2), obj(6, 30.0, t=NOW - 1.5), obj(7, -3.0, 3.0)]
    got = objects_for_request(objects, request(1, class_mask=0b0011), NOW)
    # 2: 5.1 m off the path; 3: 5.5 m past the end; 5: a pedestrian; 6: too old; 7: 4.2 m behind the start.
    assert sorted(o.object_id for o in got) == [1, 4, 7]


def test_most_useful_first_and_max_objects() -> None:
    objects = [obj(1, 10.0, 4.0, u_p=0.2), obj(2, 10.0, 1.0, u_p=0.2), obj(3, 10.0, u_p=0.05), obj(4, 10.0, u_p=0.6)]
    got = objects_for_request(objects, request(1, max_objects=3), NOW)
    assert [o.object_id for o in got] == [3, 2, 1]


def test_groupcast_sends_each_object_once_for_three_requesters(codec) -> None:
    shared = [obj(1, 10.0, u_p=0.1), obj(2, 20.0, u_p=0.2), obj(3, 30.0, u_p=0.3)]
    only_a = [obj(10, 60.0, 30.0, u_p=0.15)]  # inside requester 1's wider corridor only
    requests = [request(1, region_half_width_m=40.0), request(2), request(3)]
    plan = plan_answers(requests, shared + only_a, NOW, 1234, HELPER, frame_budget=10)
    sent = Counter(o.object_id for r in plan.reports for o in r.objects)
    assert sent == Counter({1: 1, 2: 1, 3: 1, 10: 1})
    assert plan.destinations == {1: BROADCAST, 2: BROADCAST, 3: BROADCAST, 10: 1}
    assert [r.more_follow for r in plan.reports] == [True] * (len(plan.reports) - 1) + [False]
    assert all(r.tick == 1234 % 256 and r.source == HELPER for r in plan.reports)
    for r in plan.reports:  # real DBC frames
        back = codec.decode_frame(codec.encode(r))
        assert isinstance(back, ObjectReport) and back.destination == r.destination


def test_requests_to_someone_else_are_ignored() -> None:
    other = SpareRequest(source=1, destination=HELPER + 1, region_end_m=(100.0, 0.0), region_half_width_m=5.0)
    assert plan_answers([other], [obj(1, 10.0)], NOW, 0, HELPER, frame_budget=4).reports == ()


def test_frame_budget_cuts_the_least_useful() -> None:
    objects = [obj(i, 10.0 + i, u_p=u) for i, u in enumerate([0.5, 0.1, 0.7, 0.3, 0.2, 0.6, 0.4])]
    plan = plan_answers([request(1)], objects, NOW, 0, HELPER, frame_budget=2)
    assert len(plan.reports) == 2
    assert [o.object_id for r in plan.reports for o in r.objects] == [1, 4, 3, 6]  # u_p 0.1, 0.2, 0.3, 0.4
    assert sorted(o.object_id for o in plan.cut) == [0, 2, 5]
    assert [r.more_follow for r in plan.reports] == [True, False]


def report(source: int = HELPER, destination: int = 1, age_s: float = 0.0) -> ObjectReport:
    return ObjectReport(source=source, destination=destination, objects=(to_reported(obj(1, 10.0), NOW + age_s),))


def test_collector_accepts_only_answers_it_asked_for() -> None:
    c = ReportCollector(own_address=1, max_request_age_cycles=1)
    assert c.offer(report(), cycle=0, now_s=NOW) == 0 and c.stats.unrequested_reports == 1
    c.note_request(build_request(1, HELPER, (0.0, 0.0), (50.0, 0.0), 0), cycle=3)
    assert c.offer(report(destination=2), cycle=3, now_s=NOW) == 0 and c.stats.not_for_us == 1
    assert c.offer(report(), cycle=3, now_s=NOW) == 1
    assert c.offer(report(destination=BROADCAST), cycle=4, now_s=NOW) == 1
    got = c.take()
    assert list(got) == [HELPER] and [o.object_id for o in got[HELPER]] == [1] and c.take() == {}


def test_collector_discards_late_answers_and_stale_objects() -> None:
    c = ReportCollector(own_address=1, max_request_age_cycles=1)
    c.note_request(build_request(1, HELPER, (0.0, 0.0), (50.0, 0.0), 0, RequestConfig(max_age_s=0.5)), cycle=3)
    assert c.offer(report(), cycle=5, now_s=NOW) == 0 and c.stats.late_reports == 1
    assert c.offer(report(age_s=0.8), cycle=4, now_s=NOW) == 0 and c.stats.stale_objects == 1
    assert c.take() == {}


def test_wire_conversion_clips_and_keeps_velocity() -> None:
    o = obj(70000, 1.0, 2.0, u_p=1.0, t=NOW - 9.0, speed=-3.0)
    rep = to_reported(o, NOW)
    assert rep.age_s == pytest.approx(5.1) and rep.u_p < 1.0 and rep.object_id == 70000 % 65536
    assert rep.speed_mps == 3.0 and rep.yaw_rad == pytest.approx(0.3 - math.pi)
    back = from_reported(rep, source=HELPER, now_s=NOW)
    assert back.t_observed_s == pytest.approx(NOW - 5.1) and back.source == HELPER


def test_round_trip_through_the_codec(codec) -> None:
    o = obj(42, -209.55, -240.12, u_p=0.19)
    frame = codec.encode(ObjectReport(source=HELPER, destination=1, objects=(to_reported(o, NOW + 0.2),)))
    (rep,) = codec.decode_frame(frame).objects
    back = from_reported(rep, HELPER, NOW + 0.2)
    assert back.object_id == 42 and back.x_m == pytest.approx(o.x_m, abs=0.01)
    assert back.u_p == pytest.approx(0.19, abs=1 / 255) and back.t_observed_s == pytest.approx(NOW, abs=0.02)
    assert back.top_class == 0


def test_held_objects_ride_out_a_lost_answer_moved_to_the_present() -> None:
    c = ReportCollector(own_address=1, max_request_age_cycles=3, hold_s=0.5)
    c.note_request(build_request(1, HELPER, (0.0, 0.0), (50.0, 0.0), 0), cycle=3)
    assert c.offer(report(), cycle=3, now_s=NOW) == 1
    first = c.take(NOW)[HELPER][0]
    lost = c.take(NOW + 0.3)  # nothing arrived this cycle: the object is still there, 0.3 s on
    (moved,) = lost[HELPER]
    speed, yaw = first.speed_mps, first.yaw_rad
    assert moved.x_m == pytest.approx(first.x_m + speed * math.cos(yaw) * 0.3, abs=1e-6)
    assert moved.y_m == pytest.approx(first.y_m + speed * math.sin(yaw) * 0.3, abs=1e-6)
    assert moved.t_observed_s == first.t_observed_s  # its age stays visible
    assert c.take(NOW + 0.51) == {}  # older than hold_s: gone for good
    assert c.take(NOW + 0.3) == {}


def test_a_newer_report_replaces_the_held_one() -> None:
    c = ReportCollector(own_address=1, max_request_age_cycles=3, hold_s=0.5)
    c.note_request(build_request(1, HELPER, (0.0, 0.0), (50.0, 0.0), 0), cycle=3)
    c.offer(report(), cycle=3, now_s=NOW)
    c.take(NOW)
    newer = ObjectReport(source=HELPER, destination=1, objects=(to_reported(obj(1, 12.0, t=NOW + 0.1), NOW + 0.1),))
    c.offer(newer, cycle=4, now_s=NOW + 0.1)
    (got,) = c.take(NOW + 0.1)[HELPER]
    assert got.x_m == pytest.approx(12.0, abs=0.05) and got.t_observed_s == pytest.approx(NOW + 0.1)


def test_holding_needs_the_time() -> None:
    with pytest.raises(ValueError, match="now_s"):
        ReportCollector(own_address=1, hold_s=0.5).take()
    with pytest.raises(ValueError, match="hold_s"):
        ReportCollector(own_address=1, hold_s=-1.0)
