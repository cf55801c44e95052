"""An alternative u_p, not the paper's: the top-1 error rate as a function of the top-1 score.

The paper's u_p (conformal.py) reads only the runner-up confidence. With a sigmoid head the runner-up
stays low even when the top class is wrong, so that u_p is overconfident (models/calibration/
RELIABILITY.md). This calibrator estimates what u_p claims to be, P(top-1 class wrong), directly:
on the same calibration set of matched detections, the top-1 error indicator is regressed on the
top-1 score by isotonic regression (`scipy.optimize.isotonic_regression`, non-increasing: a higher
top score never means a higher error rate). The fit is a step function, stored as the top score at
which each step starts and its rate; below the first step the first rate holds.

Same interface as ConformalCalibrator (`uncertainty`, `confidence`, `check_model`), so that
`CameraPerception` takes either. JSON format "uncap-top1-isotonic/1", with the same provenance keys
as the conformal scores; `fit` makes one from (class_conf, true class index) pairs.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import isotonic_regression

from firmware_py.can.messages import CLASSES

from .conformal import CalibrationError, read_calibration_json

ISOTONIC_FORMAT = "uncap-top1-isotonic/1"


@dataclass(frozen=True)
class IsotonicFit:
    step_scores: np.ndarray  # increasing top-1 scores where each step starts
    step_rates: np.ndarray  # non-increasing top-1 error rates, in [0, 1]
    n: int  # matched detections fitted on
    model: str
    model_sha256: str | None
    created: str
    notes: str = ""

    def to_json(self) -> dict[str, Any]:
        return {"format": ISOTONIC_FORMAT, "model": self.model, "model_sha256": self.model_sha256, "n": self.n,
                "created": self.created, "classes": list(CLASSES), "notes": self.notes,
                "step_scores": [round(float(s), 6) for s in self.step_scores],
                "step_rates": [round(float(r), 6) for r in self.step_rates]}

    def save(self, path: str | Path) -> None:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(self.to_json(), indent=1) + "\n", encoding="utf-8")


def fit(pairs: Iterable[tuple[Sequence[float], int]], model: str, created: str, model_sha256: str | None = None,
        notes: str = "") -> IsotonicFit:
    """Isotonic fit of the top-1 error on the top-1 score, from (class_conf, true class index) pairs."""
    tops, errs = [], []
    for conf, true_class in pairs:
        if len(conf) != len(CLASSES):
            raise ValueError(f"class_conf must have {len(CLASSES)} entries (over {CLASSES}), got {len(conf)}")
        c = np.clip(np.asarray(conf, dtype=np.float64), 0.0, 1.0)
        tops.append(float(c.max()))
        errs.append(float(int(np.argmax(c)) != int(true_class)))
    if not tops:
        raise ValueError("the isotonic fit needs at least one matched detection")
    order = np.argsort(tops, kind="stable")
    x = np.asarray(tops)[order]
    y = isotonic_regression(np.asarray(errs)[order], increasing=False).x
    starts = np.flatnonzero(np.r_[True, np.diff(y) != 0.0])  # where the fitted value changes
    return IsotonicFit(step_scores=x[starts], step_rates=np.clip(y[starts], 0.0, 1.0), n=len(tops), model=model,
                       model_sha256=model_sha256, created=created, notes=notes)


def load_fit(path: str | Path) -> IsotonicFit:
    p = Path(path)
    raw = read_calibration_json(p, "the isotonic calibration", "python -m models.calibration.calibrate",
                                ISOTONIC_FORMAT, ("model", "created", "n", "step_scores", "step_rates"))
    try:
        xs = np.asarray(raw["step_scores"], dtype=np.float64)
        ys = np.asarray(raw["step_rates"], dtype=np.float64)
    except (TypeError, ValueError):
        raise CalibrationError(f"{p}: keys 'step_scores' and 'step_rates' must be lists of numbers") from None
    if xs.ndim != 1 or xs.size == 0 or xs.shape != ys.shape:
        raise CalibrationError(f"{p}: 'step_scores' and 'step_rates' must be non-empty lists of the same length")
    if np.any(np.diff(xs) <= 0) or np.any(np.diff(ys) > 0) or np.any((ys < 0) | (ys > 1)):
        raise CalibrationError(f"{p}: 'step_scores' must increase and 'step_rates' must not, within [0, 1]")
    return IsotonicFit(xs, ys, int(raw["n"]), str(raw["model"]), raw.get("model_sha256"), str(raw["created"]),
                       str(raw.get("notes", "")))


class IsotonicCalibrator:
    """u_p = the fitted top-1 error rate at the detection's top-1 score."""

    def __init__(self, fitted: IsotonicFit) -> None:
        self.fit = fitted

    @classmethod
    def from_file(cls, path: str | Path) -> IsotonicCalibrator:
        return cls(load_fit(path))

    def uncertainty(self, class_conf: Sequence[float]) -> float:
        if len(class_conf) < 2:
            raise ValueError("u_p needs a confidence vector of at least two classes")
        top = min(max(float(max(class_conf)), 0.0), 1.0)
        i = max(int(np.searchsorted(self.fit.step_scores, top, side="right")) - 1, 0)
        return float(self.fit.step_rates[i])

    def confidence(self, class_conf: Sequence[float]) -> float:
        return 1.0 - self.uncertainty(class_conf)

    def check_model(self, model_sha256: str | None, model_name: str) -> None:
        want = self.fit.model_sha256
        if want is not None and model_sha256 is not None and want != model_sha256:
            raise CalibrationError(f"the isotonic calibration is for {self.fit.model} (sha256 {want[:12]}...), the "
                                   f"detector runs {model_name} (sha256 {model_sha256[:12]}...): refit it")
