"""Tracker: ids kept across frames, speed and heading of a constant-velocity target, birth/deletion."""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_py.perception.localize import LocatedObject
from firmware_py.perception.objects import PerceivedObject
from firmware_py.perception.tracker import Tracker, TrackerConfig, to_perceived

CAR = (0.9, 0.05, 0.03, 0.02)
PED = (0.05, 0.02, 0.8, 0.1)
DT = 0.1


def meas(x, y, conf=CAR, std=0.2, yaw_hint=0.0):
    return LocatedObject.at(x, y, std, conf, yaw_hint)


@pytest.mark.parametrize("noise_m", [0.0, 0.2])
def test_constant_velocity_speed_within_5_percent_after_10_frames(noise_m):
    rng = np.random.default_rng(7)
    speed, heading = 12.0, math.radians(30.0)
    tracker = Tracker()
    for k in range(11):
        t = 5.0 + k * DT
        x = 3.0 + speed * math.cos(heading) * k * DT + rng.normal(0, noise_m)
        y = -4.0 + speed * math.sin(heading) * k * DT + rng.normal(0, noise_m)
        tracks = tracker.update([meas(x, y, std=max(noise_m, 0.2))], t)
    (tr,) = tracks
    assert abs(tr.speed_mps - speed) < 0.05 * speed
    assert abs(tr.heading_rad - heading) < math.radians(3.0)
    assert tr.track_id == 1 and tr.hits == 11


def test_two_crossing_targets_keep_their_ids():
    # A drives north, B drives east; their paths cross at the origin 1.25 s in, 0.57 m apart at the
    # nearest frames. Noise 0.15 m.
    rng = np.random.default_rng(3)
    tracker = Tracker()
    ids_a, ids_b = set(), set()
    for k in range(30):
        t = k * DT
        a = (0.0 + rng.normal(0, 0.15), -10.0 + 8.0 * t + rng.normal(0, 0.15))
        b = (-10.0 + 8.0 * t + rng.normal(0, 0.15), 0.0 + rng.normal(0, 0.15))
        order = [a, b] if k % 2 else [b, a]  # measurement order must not matter
        tracks = tracker.update([meas(*p, std=0.15) for p in order], t)
        if k >= 1:
            assert len(tracks) == 2
            for tr in tracks:
                (ids_a if math.dist((tr.x_m, tr.y_m), a) < math.dist((tr.x_m, tr.y_m), b) else ids_b).add(tr.track_id)
    assert len(ids_a) == 1 and len(ids_b) == 1 and ids_a != ids_b


def test_targets_at_the_same_point_in_the_same_frame_keep_their_ids():
    tracker = Tracker()
    for k in range(25):
        t = k * DT
        a, b = (0.0, -10.0 + 10.0 * t), (-10.0 + 10.0 * t, 0.0)  # both at the origin at t = 1.0 s
        tracks = tracker.update([meas(*a, std=0.1), meas(*b, std=0.1)], t)
    by_id = {tr.track_id: tr for tr in tracks}
    assert set(by_id) == {1, 2}
    headings = sorted(round(math.degrees(tr.heading_rad)) for tr in tracks)
    assert headings == [0, 90]


def test_birth_confirmation_coasting_and_deletion():
    tracker = Tracker(TrackerConfig(confirm_hits=2, max_coast_s=0.5))
    assert tracker.update([meas(10.0, 0.0)], 0.0) == []  # tentative
    assert len(tracker.snapshots(include_tentative=True)) == 1
    (tr,) = tracker.update([meas(10.0, 0.0)], 0.1)
    assert tr.track_id == 1 and tr.confirmed
    for t in (0.2, 0.3, 0.4, 0.5, 0.6):  # coasting: still reported, state and time of the last hit
        (tr,) = tracker.update([], t)
        assert tr.t_last_hit_s == 0.1
    assert tracker.update([], 0.61) == []  # more than 0.5 s without a hit
    tracker.update([meas(10.0, 0.0)], 0.7)
    (tr,) = tracker.update([meas(10.0, 0.0)], 0.8)
    assert tr.track_id == 2  # ids are never reused


def test_clutter_seen_once_never_gets_an_id():
    tracker = Tracker()
    tracker.update([meas(10.0, 0.0), meas(30.0, 30.0)], 0.0)
    tracks = tracker.update([meas(10.0, 0.0)], 0.1)
    tracker.update([meas(10.0, 0.0)], 0.2)
    assert [t.track_id for t in tracks] == [1] and len(tracker.snapshots(include_tentative=True)) == 1


def test_class_vector_is_smoothed():
    tracker = Tracker(TrackerConfig(class_ema_alpha=0.5))
    tracker.update([meas(10.0, 0.0, CAR)], 0.0)
    (tr,) = tracker.update([meas(10.0, 0.0, PED)], 0.1)
    np.testing.assert_allclose(tr.class_conf, 0.5 * np.array(CAR) + 0.5 * np.array(PED))


def test_stationary_target_keeps_its_hinted_heading():
    tracker = Tracker()
    for k in range(10):
        tracks = tracker.update([meas(10.0, 5.0, yaw_hint=1.0)], k * DT)
    (tr,) = tracks
    assert tr.heading_rad == 1.0 and tr.speed_mps < 0.1


def test_time_must_not_go_backwards():
    tracker = Tracker()
    tracker.update([], 1.0)
    with pytest.raises(ValueError, match="backwards"):
        tracker.update([], 0.9)


def test_far_measurement_starts_a_new_track_instead_of_jumping():
    tracker = Tracker()
    tracker.update([meas(10.0, 0.0)], 0.0)
    tracker.update([meas(10.0, 0.0)], 0.1)
    (tr,) = tracker.update([meas(40.0, 0.0)], 0.2)
    assert tr.x_m == pytest.approx(10.0, abs=0.2)  # the confirmed track coasts; the far one is tentative


def test_to_perceived():
    tracker = Tracker()
    for k in range(5):
        tracks = tracker.update([meas(10.0 + k, 0.0)], k * DT)
    obj = to_perceived(tracks[0], u_p=0.12, source=0x21)
    assert isinstance(obj, PerceivedObject)
    assert obj.object_id == 1 and obj.source == 0x21 and obj.u_p == 0.12 and obj.top_class == 0
    assert (obj.length_m, obj.width_m) == (4.5, 1.8) and obj.t_observed_s == pytest.approx(0.4)
    assert obj.speed_mps == pytest.approx(10.0, rel=0.2)


def _first_report(config, std_m, seed, speed=25.0):
    """The first reported snapshot of a car driving east at `speed` with noisy positions."""
    rng = np.random.default_rng(seed)
    tracker = Tracker(config)
    for k in range(40):
        t = k * DT
        out = tracker.update([meas(20.0 + speed * t + rng.normal(0, std_m), 5.0 + rng.normal(0, std_m), std=std_m)], t)
        if out:
            return out[0]
    raise AssertionError("never reported")


@pytest.mark.parametrize("std_m", [1.0, 2.0])
def test_first_reported_speed_is_not_pulled_towards_zero(std_m):
    # The fault: a track starts at zero velocity (0 +- 10 m/s before), so with noisy positions its
    # second hit reported a 25 m/s car at 10 m/s (1 m noise) or 5 m/s (2 m). Now: a wider prior, and
    # reported only once its speed has settled; it is near 25.
    legacy = TrackerConfig(init_speed_std_mps=10.0, report_max_speed_std_mps=None)
    early = [_first_report(legacy, std_m, s).speed_mps for s in range(40)]
    assert np.mean(early) < 15.0  # what the legacy setting does: shows the test can fail
    firsts = [_first_report(TrackerConfig(), std_m, s) for s in range(40)]
    assert all(f.settled and f.speed_std_mps <= 4.0 for f in firsts)
    assert np.mean([f.speed_mps for f in firsts]) == pytest.approx(25.0, rel=0.2)
    assert np.median([f.hits for f in firsts]) > 2  # the price: it waits for more hits


def test_precise_positions_are_reported_on_the_second_hit():
    tracker = Tracker()
    assert tracker.update([meas(10.0, 0.0, std=0.2)], 0.0) == []
    (tr,) = tracker.update([meas(11.0, 0.0, std=0.2)], 0.1)
    assert tr.settled and tr.hits == 2 and tr.speed_std_mps <= 4.0


def test_unsettled_track_is_confirmed_but_not_reported():
    tracker = Tracker()
    tracker.update([meas(40.0, 0.0, std=3.0)], 0.0)
    assert tracker.update([meas(42.0, 0.0, std=3.0)], 0.1) == []
    (tr,) = tracker.snapshots()
    assert tr.confirmed and tr.track_id == 1 and not tr.settled and tr.speed_std_mps > 4.0


def test_report_after_hits_reports_an_unsettled_track():
    tracker = Tracker(TrackerConfig(report_after_hits=4))
    out = [tracker.update([meas(40.0 + 0.1 * k, 0.0, std=3.0)], k * DT) for k in range(4)]
    assert [len(o) for o in out] == [0, 0, 0, 1]
    assert out[-1][0].settled and out[-1][0].speed_std_mps > 4.0 and out[-1][0].hits == 4
