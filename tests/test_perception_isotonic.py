"""The isotonic top-1 calibrator (the alternative to the paper's u_p): monotone, in [0, 1], close to
the true error rate on data where that rate is known, and its file round-trips or is refused by name."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_py.perception.conformal import CalibrationError
from firmware_py.perception.isotonic import IsotonicCalibrator, fit, load_fit


def synthetic(n: int, seed: int = 0):
    """Top score t uniform in [0.25, 1]; the top class is wrong with probability 0.5 (1 - t)."""
    rng = np.random.default_rng(seed)
    pairs = []
    for t in rng.uniform(0.25, 1.0, n):
        wrong = rng.random() < 0.5 * (1.0 - t)
        pairs.append(((float(t), 0.1, 0.05, 0.0), 1 if wrong else 0))
    return pairs


def test_recovers_a_known_error_rate():
    cal = IsotonicCalibrator(fit(synthetic(20000), model="m.onnx", created="2026-01-01"))
    for t in (0.3, 0.5, 0.7, 0.9):
        assert cal.uncertainty((t, 0.1, 0.05, 0.0)) == pytest.approx(0.5 * (1.0 - t), abs=0.04)


SMALL = IsotonicCalibrator(fit(synthetic(500, seed=3), model="m.onnx", created="2026-01-01"))


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(0.0, 1.0, allow_nan=False), min_size=4, max_size=4),
       st.lists(st.floats(0.0, 1.0, allow_nan=False), min_size=4, max_size=4))
def test_in_unit_interval_and_never_rising_with_the_top_score(a, b):
    cal = SMALL
    ua, ub = cal.uncertainty(a), cal.uncertainty(b)
    assert 0.0 <= ua <= 1.0 and 0.0 <= ub <= 1.0
    if max(a) <= max(b):
        assert ua >= ub


def test_file_round_trip_and_model_check(tmp_path):
    f = fit(synthetic(300), model="m.onnx", created="2026-01-01", model_sha256="ab" * 32)
    f.save(tmp_path / "iso.json")
    cal = IsotonicCalibrator.from_file(tmp_path / "iso.json")
    assert cal.fit.n == 300 and cal.fit.model == "m.onnx"
    assert cal.uncertainty((0.6, 0.1, 0.0, 0.0)) == pytest.approx(IsotonicCalibrator(f).uncertainty((0.6, 0.1, 0.0, 0.0)), abs=1e-6)
    with pytest.raises(CalibrationError, match="refit"):
        cal.check_model("cd" * 32, "other.onnx")


@pytest.mark.parametrize("doc, pattern", [
    ({"format": "nope"}, "format"),
    ({"format": "uncap-top1-isotonic/1", "model": "m", "created": "x", "n": 2}, "step_scores"),
    ({"format": "uncap-top1-isotonic/1", "model": "m", "created": "x", "n": 2, "step_scores": [0.5, 0.2],
      "step_rates": [0.2, 0.1]}, "increase"),
])
def test_bad_file_is_named(tmp_path, doc, pattern):
    p = tmp_path / "iso.json"
    p.write_text(json.dumps(doc))
    with pytest.raises(CalibrationError, match=pattern):
        load_fit(p)
    with pytest.raises(CalibrationError, match="not found"):
        load_fit(tmp_path / "missing.json")


def test_fit_rejects_wrong_vectors_and_empty_sets():
    with pytest.raises(ValueError, match="4 entries"):
        fit([((0.5, 0.5), 0)], model="m", created="x")
    with pytest.raises(ValueError, match="at least one"):
        fit([], model="m", created="x")
