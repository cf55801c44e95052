"""`uncap bench --only perception` where the simulator is installed: the runtime's figures plus the
render time and the load average (hil_sim.camera.bench.perception, entry point in pyproject.toml)."""

from __future__ import annotations

from firmware_py.commands.bench import RUNTIME_BENCHES, available


def test_the_simulator_extends_the_perception_bench():
    assert RUNTIME_BENCHES["perception"] == "firmware_py.perception.bench:run"  # what a vehicle runs
    assert available()["perception"] == "hil_sim.camera.bench:perception"


def test_perception_bench_reports_render_detector_and_tracking():
    from hil_sim.camera.bench import perception

    out = perception(quick=True)
    assert out["detector"]["threads"] == 1 and out["detector"]["total"]["p50_ms"] > 0.0
    assert out["localize_track"]["p50_ms"] > 0.0
    sil = out["render_400x300"]["sil_like"]
    assert 0.0 < sil["ms_p50"] <= sil["ms_p99"]
    assert out["load_average_1min"]["cpus"] >= 1 and out["load_average_1min"]["before"] >= 0.0
