"""Symmetry precision-recall: predictions scored against the GT symmetries of the same type by
the dense symmetry error, then precision and recall swept over the confidence threshold. Pure
math, no files.

Two conventions (``convention=``):

- ``"paper"`` (the default; the paper's text): error normalised by rho, the largest distance of
  the points to the GT plane / axis, rotations compared at k pi / 8, k = 1..16
  (:func:`symmetrynet.geometry.dense_symmetry_error`). Predictions are matched one-to-one,
  greedily by decreasing confidence: a prediction is a true positive when its smallest error
  to a still unmatched GT symmetry is below ``threshold`` (0.25); every other prediction is a
  false positive. One record entry per prediction.
- ``"released"`` (SymmetryNet's released evaluation scripts): error normalised by the largest
  displacement max_i ||T_gt(P_i) - P_i|| (2 rho for reflections), rotations compared at pi only
  (:func:`symmetrynet.geometry.released_symmetry_error`); threshold tan(15 deg) = 0.268,
  inclusive (error <= threshold). No one-to-one matching: a GT symmetry is recalled when any
  prediction is within the threshold of it, and a prediction is a false positive only when it
  is within the threshold of no GT symmetry. One true-positive entry per recalled GT symmetry,
  with the largest confidence of the predictions within the threshold of it (the released
  scripts take the first such prediction in slot order), and one false-positive entry per
  prediction near no GT. A prediction near a GT that a more confident one recalls is neither;
  one prediction may recall several GT symmetries.

Either way the recall's denominator is the number of GT symmetries, and the PR curve
(:func:`pr_curve`) counts, at each confidence threshold c, the true- and false-positive
entries with confidence >= c. Symmetries and points in one frame (camera), metres.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, cast

import numpy as np

from symmetrynet.geometry import (
    Reflection,
    Rotation,
    Symmetry,
    dense_symmetry_error,
    released_symmetry_error,
)

PAPER_THRESHOLD = 0.25
RELEASED_THRESHOLD = float(np.tan(np.deg2rad(15.0)))

Convention = Literal["paper", "released"]
CONVENTIONS: tuple[str, ...] = ("paper", "released")
DEFAULT_THRESHOLDS: dict[str, float] = {"paper": PAPER_THRESHOLD, "released": RELEASED_THRESHOLD}
"""Each convention's dense-error threshold of a true positive."""
CONVENTION_NOTES: dict[str, dict[str, str]] = {
    "paper": {
        "normaliser": "rho = max distance of the points to the GT plane / axis",
        "rotation_angles": "k pi / 8, k = 1..16",
        "matching": "one-to-one, greedy by confidence; error < threshold",
    },
    "released": {
        "normaliser": "max ||T_gt(P) - P|| over the points (and angles)",
        "rotation_angles": "pi",
        "matching": "not one-to-one: a GT is recalled by any prediction with error <= "
        "threshold; a prediction is a false positive only when near no GT",
    },
}
"""Short descriptions of each convention, for reports."""

_KINDS = (("reflection", Reflection), ("rotation", Rotation))


def _check_convention(convention: str) -> Convention:
    """``convention`` as a :data:`Convention`; ValueError if it is not one of them."""
    if convention not in CONVENTIONS:
        raise ValueError(f"convention must be one of {CONVENTIONS}, got {convention!r}")
    return cast(Convention, convention)


def resolve_threshold(convention: str, threshold: float | None = None) -> float:
    """``threshold``, or the convention's default (:data:`DEFAULT_THRESHOLDS`) when None."""
    _check_convention(convention)
    value = DEFAULT_THRESHOLDS[convention] if threshold is None else float(threshold)
    if not value > 0:
        raise ValueError(f"threshold must be > 0, got {threshold}")
    return value


@dataclass
class MatchRecords:
    """Accumulated matches of one symmetry type over many objects.

    Attributes:
        confidences: one per entry: per prediction (paper convention), or per recalled GT
            symmetry and per prediction near no GT (released convention).
        true_positive: one bool per entry.
        num_gt: GT symmetries seen.
        num_predictions: predictions seen; None: one per entry.
    """

    confidences: list[float]
    true_positive: list[bool]
    num_gt: int = 0
    num_predictions: int | None = None

    @classmethod
    def empty(cls) -> MatchRecords:
        return cls([], [], 0)

    def prediction_count(self) -> int:
        """Predictions seen (``num_predictions``, else the number of entries)."""
        return len(self.confidences) if self.num_predictions is None else self.num_predictions

    def extend(self, other: MatchRecords) -> None:
        """Append the entries and counts of ``other`` (same type and convention)."""
        count = self.prediction_count() + other.prediction_count()
        self.confidences += other.confidences
        self.true_positive += other.true_positive
        self.num_gt += other.num_gt
        self.num_predictions = count


def symmetry_errors(
    predicted: Sequence[Symmetry],
    ground_truth: Sequence[Symmetry],
    points: np.ndarray,
    convention: Convention = "paper",
) -> np.ndarray:
    """Dense errors (P, G) between P predicted and G GT symmetries of one type over the
    points (N, 3), in the convention's normalisation (see the module docstring)."""
    _check_convention(convention)
    error = dense_symmetry_error if convention == "paper" else released_symmetry_error
    out = np.empty((len(predicted), len(ground_truth)))
    for i, p in enumerate(predicted):
        for j, g in enumerate(ground_truth):
            out[i, j] = error(p, g, points)
    return out


def add_matches(
    record: MatchRecords,
    confidences: Sequence[float | None],
    errors: np.ndarray,
    threshold: float,
    convention: Convention = "paper",
) -> None:
    """Add one object's entries for one type to ``record``, from the predictions'
    ``confidences`` (P,) (None counts as 0) and their :func:`symmetry_errors` (P, G)."""
    _check_convention(convention)
    conf = np.array([0.0 if c is None else float(c) for c in confidences], dtype=np.float64)
    errors = np.asarray(errors, dtype=np.float64)
    if errors.ndim != 2 or errors.shape[0] != len(conf):
        raise ValueError(f"errors must have shape ({len(conf)}, G), got {errors.shape}")
    num_gt = errors.shape[1]
    before = record.prediction_count()
    if convention == "paper":
        free = list(range(num_gt))
        for i in np.argsort(-conf, kind="stable"):
            row = errors[i, free]
            best = int(np.argmin(row)) if row.size else -1
            hit = best >= 0 and bool(row[best] < threshold)
            if hit:
                free.pop(best)
            record.confidences.append(float(conf[i]))
            record.true_positive.append(hit)
    else:
        near = errors <= threshold  # NaN (a degenerate normaliser) is near nothing
        for j in range(num_gt):
            if near[:, j].any():
                record.confidences.append(float(conf[near[:, j]].max()))
                record.true_positive.append(True)
        for i in np.flatnonzero(~near.any(axis=1)):
            record.confidences.append(float(conf[i]))
            record.true_positive.append(False)
    record.num_gt += num_gt
    record.num_predictions = before + len(conf)


def match(
    predicted: Sequence[Symmetry],
    ground_truth: Sequence[Symmetry],
    points: np.ndarray,
    records: dict[str, MatchRecords],
    threshold: float | None = None,
    *,
    convention: Convention = "paper",
) -> None:
    """Score one object's predictions against its GT, per type, and add them to
    ``records["reflection"]`` / ``records["rotation"]``.

    Args:
        predicted: Reflections / Rotations with ``confidence`` (None counts as 0).
        ground_truth: the GT symmetries in the same frame.
        points: (N, 3) points, metres, over which the dense error is taken.
        records: updated in place (missing types are added).
        threshold: dense-error threshold of a true positive; None: the convention's.
        convention: ``"paper"`` or ``"released"`` (see the module docstring).
    """
    threshold = resolve_threshold(convention, threshold)
    for kind, cls in _KINDS:
        preds = [p for p in predicted if isinstance(p, cls)]
        gts = [g for g in ground_truth if isinstance(g, cls)]
        rec = records.setdefault(kind, MatchRecords.empty())
        errors = symmetry_errors(preds, gts, points, convention)
        add_matches(rec, [p.confidence for p in preds], errors, threshold, convention)


@dataclass
class PRCurve:
    """Precision and recall over the confidence threshold.

    Attributes:
        thresholds, precision, recall: (T,) arrays, thresholds descending.
        ap: area under the interpolated precision-recall curve.
        best_f1: the best F1 over thresholds, with its precision, recall and threshold.
    """

    thresholds: np.ndarray
    precision: np.ndarray
    recall: np.ndarray
    ap: float
    best_f1: float
    best_precision: float
    best_recall: float
    best_threshold: float

    def to_dict(self, curve: bool = True) -> dict:
        """The scalars, and the ``"curve"`` arrays unless ``curve`` is False."""
        out: dict[str, float | dict[str, list[float]]] = {
            "ap": self.ap,
            "best_f1": self.best_f1,
            "precision": self.best_precision,
            "recall": self.best_recall,
            "threshold": self.best_threshold,
        }
        if curve:
            out["curve"] = {
                "thresholds": self.thresholds.tolist(),
                "precision": self.precision.tolist(),
                "recall": self.recall.tolist(),
            }
        return out


def pr_curve(records: MatchRecords) -> PRCurve:
    """Precision/recall at every distinct confidence, AP (all-point interpolation) and F1."""
    conf = np.asarray(records.confidences, dtype=np.float64)
    tp = np.asarray(records.true_positive, dtype=bool)
    if conf.size == 0 or records.num_gt == 0:
        zeros = np.zeros(0)
        return PRCurve(zeros, zeros, zeros, 0.0, 0.0, 0.0, 0.0, 1.0)
    order = np.argsort(-conf, kind="stable")
    conf, tp = conf[order], tp[order]
    ctp = np.cumsum(tp)
    precision = ctp / np.arange(1, len(tp) + 1)
    recall = ctp / records.num_gt
    last = np.r_[conf[1:] != conf[:-1], True]  # one point per distinct threshold
    conf, precision, recall = conf[last], precision[last], recall[last]
    mpre = np.maximum.accumulate(np.r_[precision, 0.0][::-1])[::-1]
    ap = float(np.sum(np.diff(np.r_[0.0, recall]) * mpre[:-1]))
    denom = precision + recall
    f1 = np.divide(2 * precision * recall, denom, out=np.zeros_like(denom), where=denom > 0)
    k = int(np.argmax(f1))
    return PRCurve(
        conf, precision, recall, ap, float(f1[k]), float(precision[k]), float(recall[k]),
        float(conf[k]),
    )  # fmt: skip
