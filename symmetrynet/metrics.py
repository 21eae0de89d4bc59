"""Symmetry precision-recall (the paper's evaluation): predictions matched one-to-one to GT
symmetries of the same type by the dense symmetry error, then precision and recall swept over
the confidence threshold. Pure math, no files.

Conventions: symmetries and points in one frame (camera), metres; a prediction is a true
positive when its dense error to an unmatched GT symmetry is below ``threshold`` (the paper:
0.25; the released scripts: tan(15 deg) = 0.268).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from symmetrynet.geometry import Reflection, Rotation, Symmetry, dense_symmetry_error

PAPER_THRESHOLD = 0.25
RELEASED_THRESHOLD = float(np.tan(np.deg2rad(15.0)))


@dataclass
class MatchRecords:
    """Accumulated matches of one symmetry type over many objects.

    Attributes:
        confidences: one per prediction.
        true_positive: one bool per prediction.
        num_gt: GT symmetries seen.
    """

    confidences: list[float]
    true_positive: list[bool]
    num_gt: int = 0

    @classmethod
    def empty(cls) -> MatchRecords:
        return cls([], [], 0)


def match(
    predicted: Sequence[Symmetry],
    ground_truth: Sequence[Symmetry],
    points: np.ndarray,
    records: dict[str, MatchRecords],
    threshold: float = PAPER_THRESHOLD,
) -> None:
    """Match one object's predictions to its GT (greedy by confidence, each GT once) and add
    them to ``records["reflection"]`` / ``records["rotation"]``."""
    for kind, cls in (("reflection", Reflection), ("rotation", Rotation)):
        preds = sorted(
            (p for p in predicted if isinstance(p, cls)), key=lambda p: -(p.confidence or 0.0)
        )
        gts = [g for g in ground_truth if isinstance(g, cls)]
        rec = records.setdefault(kind, MatchRecords.empty())
        rec.num_gt += len(gts)
        free = list(range(len(gts)))
        for p in preds:
            errors = [dense_symmetry_error(p, gts[k], points) for k in free]
            best = int(np.argmin(errors)) if errors else -1
            hit = best >= 0 and errors[best] < threshold
            if hit:
                free.pop(best)
            rec.confidences.append(float(p.confidence or 0.0))
            rec.true_positive.append(bool(hit))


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

    def to_dict(self) -> dict:
        return {
            "ap": self.ap,
            "best_f1": self.best_f1,
            "precision": self.best_precision,
            "recall": self.best_recall,
            "threshold": self.best_threshold,
            "curve": {
                "thresholds": self.thresholds.tolist(),
                "precision": self.precision.tolist(),
                "recall": self.recall.tolist(),
            },
        }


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
