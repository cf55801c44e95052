"""`uncap decode` and `uncap busload` as a user runs them."""

from __future__ import annotations

import json

from conftest import run_cli
from test_candump_log import write_sample_log


def test_decode_prints_one_line_per_frame_and_the_counts(codec, tmp_path):
    path = tmp_path / "bus.log"
    write_sample_log(codec, path)
    with open(path, "a") as f:
        f.write("(12.0) vcan0 0810FF03##5" + "00" * 23 + "\n")  # 23 bytes: illegal FD length
        f.write("(12.1) vcan0 1ABC0003##5" + "00" * 8 + "\n")  # unknown ID
        f.write("DROPCOUNT: dropped 1 CAN frames\n")
    out = run_cli("decode", str(path))
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[-1] == "frames: 7 decoded: 5 rejected: 2"
    assert "BARE src=0x03 dst=0xFF" in lines[0] and "x_m=-222.67" in lines[0]
    assert "SPARE_REQUEST src=0x03 dst=0x07" in lines[1]
    assert "OBJECT_REPORT src=0x07 dst=0x03" in lines[2] and "object_id=2042" in lines[2]
    assert "EGO_STATE" in lines[4]
    assert "REJECTED illegal_length" in lines[5] and "REJECTED unknown_id" in lines[6]
    assert "DROPCOUNT: 1" in lines[-2]


def test_decode_of_a_missing_file_fails_with_one_line(tmp_path):
    out = run_cli("decode", str(tmp_path / "missing.log"))
    assert out.returncode != 0
    assert out.stderr.strip().count("\n") == 0 and "missing.log" in out.stderr


def test_decode_with_a_bad_dbc_names_it(codec, tmp_path):
    write_sample_log(codec, tmp_path / "bus.log")
    out = run_cli("decode", str(tmp_path / "bus.log"), "--dbc", str(tmp_path / "none.dbc"))
    assert out.returncode == 2 and "none.dbc" in out.stderr


def test_busload_reports_mean_peak_and_bits_per_message(codec, tmp_path):
    path = tmp_path / "bus.log"
    write_sample_log(codec, path)
    out = run_cli("busload", str(path), "--bitrate", "500000", "--data-bitrate", "2000000",
                  "--json", str(tmp_path / "load.json"))
    assert out.returncode == 0, out.stderr
    report = json.loads((tmp_path / "load.json").read_text())
    assert report["frames"] == 5
    assert set(report["by_label"]) == {"BARE", "SPARE_REQUEST", "OBJECT_REPORT", "EGO_STATE"}
    assert report["by_label"]["BARE"]["frames"] == 2
    assert 0 < report["load_mean_pct"] <= report["load_peak_pct"] <= 100
    assert "load mean" in out.stdout and "OBJECT_REPORT" in out.stdout
    slower = run_cli("busload", str(path), "--bitrate", "250000", "--data-bitrate", "1000000")
    assert slower.returncode == 0


def test_busload_of_a_missing_file_fails(tmp_path):
    out = run_cli("busload", str(tmp_path / "missing.log"))
    assert out.returncode != 0 and "missing.log" in out.stderr


def test_decode_of_a_two_vehicle_sil_log_rejects_nothing(tmp_path):
    # each vehicle bus (veh1, veh2) carries its own EGO_STATE stream under the same ID: one rolling
    # counter tracker for the whole log took every other vehicle's frame for a repeat (750 of 2,796)
    from hil_sim.sil.runner import SimOptions, run_sim

    run_sim("occluded_urban", "uncap", 0, tmp_path / "run", SimOptions(planner="rules"), max_cycles=30)
    out = run_cli("decode", str(tmp_path / "run" / "bus.log"))
    assert out.returncode == 0, out.stderr
    last = out.stdout.splitlines()[-1]
    frames = int(last.split()[1])
    assert frames > 200 and last.endswith("rejected: 0"), last
    assert " veh2 EGO_STATE" in out.stdout and " veh1 EGO_STATE" in out.stdout
