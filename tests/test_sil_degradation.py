"""uncap under frame loss on the run that used to put it below no_comm: occluded_urban seed 2, a
pedestrian stepping out from behind a parked truck. A lost OBJECT_REPORT used to drop her from the
ego's scene for that cycle (the rules' demand flickered between stop and keep), and the stop that
the helper's warning started ended in her path. With the helper's objects held for 0.5 s and the
stop braked as hard as the room needs, uncap stops short of her at 0 and 50 % loss."""

from __future__ import annotations

import dataclasses

import pytest

from hil_sim.faults_plan import FaultPlan
from hil_sim.sil.runner import SimOptions, run_sim

pytestmark = pytest.mark.slow  # four whole runs, about 10 s

RULES = SimOptions(planner="rules")


def whole_run(tmp_path, method: str, drop: float) -> dict:
    plan = FaultPlan.from_dict({"rx": {"drop": drop}}) if drop else None
    opts = dataclasses.replace(RULES, faults=plan, faults_name=f"drop={drop}" if plan is not None else None)
    return run_sim("occluded_urban", method, 2, tmp_path / f"{method}-{drop}", opts)


@pytest.mark.parametrize("drop", [0.0, 0.5])
def test_uncap_stops_short_of_the_hidden_pedestrian_and_is_not_below_no_comm(tmp_path, drop):
    uncap, no_comm = whole_run(tmp_path, "uncap", drop), whole_run(tmp_path, "no_comm", drop)
    assert uncap["collisions"] == 0, uncap["details"]
    assert uncap["min_distance_m"] > 1.0
    assert uncap["driving_score"] >= no_comm["driving_score"]
    if drop:
        assert uncap["fault_frames_dropped"] > 0
