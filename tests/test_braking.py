"""The braking model the rules use to stop short of a conflict: latency, jerk-limited build-up."""

from __future__ import annotations

import pytest

from firmware_py.planning.braking import BrakingModel


def test_without_latency_or_build_up_it_is_the_textbook_distance() -> None:
    ideal = BrakingModel(latency_s=0.0, jerk_mps3=1e9)
    assert ideal.stopping_distance_m(10.0, 5.0) == pytest.approx(10.0, rel=1e-6)


def test_latency_and_build_up_lengthen_the_stop() -> None:
    real = BrakingModel()
    ideal = 12.0 ** 2 / (2 * 6.0)
    d = real.stopping_distance_m(12.0, 6.0)
    # 1.2 m of latency, and the 0.6 s build-up costs about v * t / 2 = 3.6 m less 1.8^2/12
    assert ideal + 1.2 + 2.5 < d < ideal + 1.2 + 4.0
    assert real.stopping_distance_m(0.0, 6.0) == 0.0
    assert real.stopping_distance_m(1.0, 8.0) < 1.0  # stands before the brake is fully built


@pytest.mark.parametrize(("speed", "room"), [(10.0, 13.0), (10.4, 12.8), (5.0, 4.0), (20.0, 60.0)])
def test_the_deceleration_found_stops_in_the_room_and_no_less_would(speed: float, room: float) -> None:
    model = BrakingModel()
    a = model.decel_to_stop_within(speed, room)
    assert a is not None and a <= model.max_decel_mps2
    assert model.stopping_distance_m(speed, a) <= room + 1e-6
    assert model.stopping_distance_m(speed, a * 0.97) > room


def test_none_when_even_the_maximum_does_not_stop_in_time() -> None:
    model = BrakingModel()
    assert model.decel_to_stop_within(10.0, 8.0) is None
    assert model.decel_to_stop_within(10.0, 30.0, floor_mps2=4.0) == 4.0  # a comfortable stop fits
