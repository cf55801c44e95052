"""Conformal calibration of per-object perception uncertainty u_p (paper section 3.4).

Calibration: on a calibration set of detections matched to ground truth, the nonconformity score of
each is s = 1 - c[true class], with c the detection's class-wise confidence vector over CLASSES.
F is the empirical distribution function of these scores, F(x) = #{s_i <= x} / n.

Per detection with vector c: c* = 1 - sort(c)[-2] (one minus the second-highest confidence). The
prediction band {l : c_l > 1 - c*} = {l : c_l > sort(c)[-2]} is then exactly the top-1 class when
the top-1 is unique (the paper's singleton property), and by split conformal prediction it holds
the true class with probability F(c*) = 1 - epsilon. The uncertainty is that band's miscoverage:

    u_p = epsilon = 1 - F(c*) = #{s_i > c*} / n,        calibrated confidence p = 1 - u_p.

A slip in the paper: its last equation prints u_p = integral_0^{c*} f_nc(x) dx, which is F(c*), the
coverage 1 - epsilon, by the paper's own preceding equation epsilon = 1 - integral_0^{c*} f_nc. Read
literally, a detection with a clear winner would get the highest uncertainty; we implement the
paper's stated intent (u_p is "the lower bound on the probability of incorrectly identifying an
object"), i.e. epsilon. `conservative=True` uses the finite-sample conformal form
(#{s_i > c*} + 1) / (n + 1) instead, never below 1 / (n + 1).

u_p depends on c only through its runner-up: it falls (weakly) as the second-highest confidence
falls, whatever the top-1 confidence is. That is the paper's construction, kept as it is.

The scores ship as JSON (`models/calibration/scores.json`) with their provenance: the model they
were computed for (file name and SHA-256), the number of scores, the class names and the date; the
date is given by the caller (core code reads no clock). `refit` recomputes them from any iterable of
(class_conf vector, true class index) pairs; `firmware_py.perception.refit` is its command.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from firmware_py.can.messages import CLASSES

SCORES_FORMAT = "uncap-conformal-scores/1"


class CalibrationError(Exception):
    """Calibration scores that cannot be used; the message names the file and the problem."""


@dataclass(frozen=True)
class CalibrationScores:
    scores: np.ndarray  # sorted nonconformity scores, in [0, 1]
    model: str  # the model file they were computed for
    model_sha256: str | None
    created: str  # ISO 8601 date, given by the caller
    classes: tuple[str, ...] = CLASSES
    notes: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return int(self.scores.shape[0])

    def to_json(self) -> dict[str, Any]:
        return {"format": SCORES_FORMAT, "model": self.model, "model_sha256": self.model_sha256,
                "n_scores": self.n, "created": self.created, "classes": list(self.classes), "notes": self.notes,
                **self.extra, "scores": [round(float(s), 6) for s in self.scores]}

    def save(self, path: str | Path) -> None:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(self.to_json(), indent=1) + "\n", encoding="utf-8")


def nonconformity(class_conf: Sequence[float], true_class: int) -> float:
    """s = 1 - p(true class), the confidence clipped to [0, 1]."""
    if not 0 <= true_class < len(class_conf):
        raise ValueError(f"true class index {true_class} outside a {len(class_conf)}-class vector")
    return 1.0 - min(max(float(class_conf[true_class]), 0.0), 1.0)


def refit(pairs: Iterable[tuple[Sequence[float], int]], model: str, created: str,
          model_sha256: str | None = None, notes: str = "", **extra: Any) -> CalibrationScores:
    """Calibration scores from matched detections: (class_conf over CLASSES, true class index) pairs."""
    scores = []
    for conf, true_class in pairs:
        if len(conf) != len(CLASSES):
            raise ValueError(f"class_conf must have {len(CLASSES)} entries (over {CLASSES}), got {len(conf)}")
        scores.append(nonconformity(conf, int(true_class)))
    if not scores:
        raise ValueError("refit needs at least one matched detection")
    return CalibrationScores(scores=np.sort(np.asarray(scores, dtype=np.float64)), model=model,
                             model_sha256=model_sha256, created=created, notes=notes, extra=dict(extra))


def read_calibration_json(p: Path, what: str, make_with: str, fmt: str, required: tuple[str, ...]) -> dict[str, Any]:
    """A calibration file's JSON object with its format and required keys checked; errors name the file and key."""
    try:
        raw = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise CalibrationError(f"{p}: {what} not found (make it with `{make_with}`)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CalibrationError(f"{p}: cannot read {what} ({exc})") from None
    if not isinstance(raw, dict) or raw.get("format") != fmt:
        raise CalibrationError(f"{p}: key 'format' must be {fmt!r}")
    for key in required:
        if key not in raw:
            raise CalibrationError(f"{p}: key {key!r} missing")
    return raw


def load_scores(path: str | Path) -> CalibrationScores:
    p = Path(path)
    raw = read_calibration_json(p, "calibration scores", "python -m firmware_py.perception.refit", SCORES_FORMAT,
                                ("model", "created", "scores", "n_scores"))
    try:
        scores = np.sort(np.asarray(raw["scores"], dtype=np.float64))
    except (TypeError, ValueError):
        raise CalibrationError(f"{p}: key 'scores' must be a list of numbers") from None
    if scores.ndim != 1 or scores.size == 0 or not np.all((scores >= 0.0) & (scores <= 1.0)):
        raise CalibrationError(f"{p}: key 'scores' must be a non-empty list of numbers in [0, 1]")
    if raw["n_scores"] != scores.size:
        raise CalibrationError(f"{p}: key 'n_scores' says {raw['n_scores']}, the file holds {scores.size}")
    classes = tuple(raw.get("classes", CLASSES))
    if classes != CLASSES:
        raise CalibrationError(f"{p}: key 'classes' is {list(classes)}, the wire's are {list(CLASSES)}")
    known = {"format", "model", "model_sha256", "n_scores", "created", "classes", "notes", "scores"}
    return CalibrationScores(scores=scores, model=str(raw["model"]), model_sha256=raw.get("model_sha256"),
                             created=str(raw["created"]), classes=classes, notes=str(raw.get("notes", "")),
                             extra={k: v for k, v in raw.items() if k not in known})


def c_star(class_conf: Sequence[float]) -> float:
    """c* = 1 - second-highest confidence (entries clipped to [0, 1])."""
    if len(class_conf) < 2:
        raise ValueError("c* needs a confidence vector of at least two classes")
    c = np.clip(np.asarray(class_conf, dtype=np.float64), 0.0, 1.0)
    return 1.0 - float(np.partition(c, -2)[-2])


# 1 - (1 - x) need not round back to x: without a margin the runner-up could land in its own band.
# Confidences are float32 at best (the wire quantises them further), so 1e-12 changes no real answer.
_BAND_MARGIN = 1e-12


def prediction_set(class_conf: Sequence[float], threshold_c_star: float) -> frozenset[int]:
    """The paper's prediction band {l : c_l > 1 - c*} (two confidences closer than 1e-12 count as tied)."""
    cut = 1.0 - threshold_c_star + _BAND_MARGIN
    return frozenset(int(k) for k, v in enumerate(class_conf) if v > cut)


class ConformalCalibrator:
    """u_p = 1 - F(c*) from shipped calibration scores; see the module docstring."""

    def __init__(self, scores: CalibrationScores, conservative: bool = False) -> None:
        self.scores = scores
        self.conservative = conservative
        self._sorted = np.sort(scores.scores)

    @classmethod
    def from_file(cls, path: str | Path, conservative: bool = False) -> ConformalCalibrator:
        return cls(load_scores(path), conservative)

    def cdf(self, x: float) -> float:
        """Empirical F(x) = #{s_i <= x} / n."""
        return float(np.searchsorted(self._sorted, x, side="right")) / self._sorted.size

    def uncertainty(self, class_conf: Sequence[float]) -> float:
        """u_p = epsilon = 1 - F(c*), in [0, 1]."""
        cs = c_star(class_conf)
        n = self._sorted.size
        above = n - int(np.searchsorted(self._sorted, cs, side="right"))
        u = (above + 1) / (n + 1) if self.conservative else above / n
        return min(max(u, 0.0), 1.0)

    def confidence(self, class_conf: Sequence[float]) -> float:
        """Calibrated confidence p = 1 - u_p."""
        return 1.0 - self.uncertainty(class_conf)

    def quantile(self, epsilon: float) -> float:
        """The smallest score threshold q with F(q) >= 1 - epsilon (the band {l : c_l > 1 - q})."""
        if not 0.0 <= epsilon <= 1.0:
            raise ValueError(f"epsilon must lie in [0, 1], got {epsilon}")
        k = max(1, math.ceil((1.0 - epsilon) * self._sorted.size))
        return float(self._sorted[k - 1])

    def check_model(self, model_sha256: str | None, model_name: str) -> None:
        """Refuse scores computed for another model: a retrained model needs a refit."""
        want = self.scores.model_sha256
        if want is not None and model_sha256 is not None and want != model_sha256:
            raise CalibrationError(f"calibration scores are for {self.scores.model} (sha256 {want[:12]}...), the "
                                   f"detector runs {model_name} (sha256 {model_sha256[:12]}...): refit them")
