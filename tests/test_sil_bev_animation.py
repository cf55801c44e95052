"""Issue 7: a run's plots include a bird's-eye animation (plots/bev.gif) drawn from the ground truth
that trace.json records per cycle."""

import json

from PIL import Image

from hil_sim.sil.eval_plots import write_run_plots
from hil_sim.sil.runner import SimOptions, run_sim

RULES = SimOptions(planner="rules")


def test_a_short_run_records_road_users_and_writes_an_animated_bev(tmp_path):
    run_sim("hw_merge", "uncap", 0, tmp_path, RULES, max_cycles=12)
    trace = json.loads((tmp_path / "trace.json").read_text())
    assert len(trace["users"]) == len(trace["t_s"]) == 12
    assert trace["ego_ids"] and set(trace["ego_ids"]) <= set(trace["cavs"]) and trace["lanes"]
    first = {row[0]: row for row in trace["users"][0]}
    assert set(trace["cavs"]) <= set(first)  # every CAV is a road user at the start
    ego = trace["ego_ids"][0]
    assert first[ego][1] == "car" and first[ego][5] > first[ego][6] > 0  # length > width
    moved = {row[0]: row for row in trace["users"][-1]}[ego]
    assert (moved[2], moved[3]) != (first[ego][2], first[ego][3])
    written = write_run_plots(tmp_path, tmp_path / "plots")
    gif = tmp_path / "plots" / "bev.gif"
    assert gif in written
    with Image.open(gif) as im:
        assert im.n_frames == 6  # every 2nd cycle


def test_an_old_trace_without_road_users_gets_no_animation(tmp_path):
    run_sim("hw_merge", "uncap", 0, tmp_path, RULES, max_cycles=4)
    trace = json.loads((tmp_path / "trace.json").read_text())
    del trace["users"]
    (tmp_path / "trace.json").write_text(json.dumps(trace))
    written = write_run_plots(tmp_path, tmp_path / "plots")
    assert (tmp_path / "plots" / "run.png") in written and not (tmp_path / "plots" / "bev.gif").exists()
