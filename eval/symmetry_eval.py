"""Symmetry evaluation of YCB-Video objects: predictions matched to the GT symmetries by the
dense symmetry error, and the precision-recall summary (AP, best F1) per symmetry type, pooled
and per class, under both conventions of :mod:`ycb_eval.symmetry_metrics` (``"paper"`` and
``"released"``).

Protocol (SymmetryNet's, on YCB-Video):
- Every GT object of every frame is one object. Its GT symmetries are the registry's
  annotation (model frame) carried to the camera by the GT pose; objects the registry lists
  without symmetry (banana, power drill, scissors) have none, so every prediction on them is a
  false positive.
- The dense error is taken over the object's observed points: the ``num_points`` points the
  predictor sampled from the GT mask (the same seed, ``num_points``, ``crop_size`` and
  ``min_points`` as ``predictor.config``, so :func:`ycb_tools.dataset.observe_object` returns
  the very same points). The headline figures (the summary's top-level keys) use the paper
  convention at ``threshold``: a prediction is a true positive when its error to a still
  unmatched GT symmetry of its type is below ``threshold`` (0.25; tan 15 deg as an option);
  unmatched predictions are false positives, unmatched GT symmetries false negatives. The
  summary's ``"conventions"`` holds each convention at its own threshold (paper: rho, 0.25,
  one-to-one; released: max ||T_gt(P) - P||, tan 15 deg, no one-to-one matching), pooled and
  per class (the registry's class names).
- Objects with fewer valid depth pixels in the mask than the predictor's ``min_points`` are
  skipped (logged, counted under ``"skipped"``).
- The geometric baseline runs :func:`symmetrynet.detect.detect_symmetries` on the same points,
  confidence ``max(0, 1 - relative_residual / max_relative_residual)`` (0.05 by default).

Conventions: camera frame, metres; class ids 1-based. :func:`symmetry_records`,
:func:`symmetry_summary` and the rest are pure; running a predictor (or the geometric
baseline) over frames is :mod:`symmetrynet.evaluate`'s.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from symmetrynet.geometry import Reflection, Rotation, Symmetry, symmetries_from_annotation
from ycb_eval.symmetry_metrics import (
    CONVENTION_NOTES,
    CONVENTIONS,
    DEFAULT_THRESHOLDS,
    PAPER_THRESHOLD,
    Convention,
    MatchRecords,
    _check_convention,
    add_matches,
    match,
    pr_curve,
    resolve_threshold,
    symmetry_errors,
)
from ycb_tools import registry

logger = logging.getLogger(__name__)

SYMMETRY_TYPES: tuple[str, ...] = ("reflection", "rotation")
"""The keys of :func:`symmetry_records` and :func:`symmetry_summary`."""

_TYPE_CLASSES = {"reflection": Reflection, "rotation": Rotation}

ClassRecords = dict[str, dict[str, MatchRecords]]
"""Class name -> symmetry type -> records (one convention)."""


# --------------------------------------------------------------------------------------------
# Pure functions


def symmetry_records(
    predicted_per_object: Sequence[Sequence[Symmetry]],
    gt_per_object: Sequence[Sequence[Symmetry]],
    points_per_object: Sequence[Any],
    threshold: float | None = PAPER_THRESHOLD,
    convention: Convention = "paper",
) -> dict[str, MatchRecords]:
    """Match the predictions of many objects to their GT symmetries.

    Args:
        predicted_per_object: per object, the predicted Reflections / Rotations, each with
            ``confidence`` (None counts as 0).
        gt_per_object: per object, the GT symmetries in the same frame.
        points_per_object: per object, (N, 3) points in metres over which the dense error is
            taken.
        threshold: dense-error threshold of a true positive (unitless); None: the
            convention's (paper 0.25, released tan 15 deg).
        convention: ``"paper"`` or ``"released"`` (:mod:`ycb_eval.symmetry_metrics`).

    Returns:
        ``{"reflection": MatchRecords, "rotation": MatchRecords}`` (both keys always).
    """
    _check_lengths(predicted_per_object, gt_per_object, points_per_object)
    threshold = resolve_threshold(convention, threshold)
    records = {kind: MatchRecords.empty() for kind in SYMMETRY_TYPES}
    for pred, gt, points in zip(
        predicted_per_object, gt_per_object, points_per_object, strict=True
    ):
        match(pred, gt, np.asarray(points, dtype=np.float64), records, threshold,
              convention=convention)  # fmt: skip
    return records


def _check_lengths(*per_object: Sequence) -> None:
    n = [len(x) for x in per_object]
    if len(set(n)) > 1:
        names = "predicted_per_object, gt_per_object, points_per_object"
        names += ", class_per_object" if len(n) > 3 else ""
        raise ValueError(f"{names} must have one entry per object, got {', '.join(map(str, n))}")


def empty_types() -> dict[str, MatchRecords]:
    """Empty records for each of :data:`SYMMETRY_TYPES`."""
    return {kind: MatchRecords.empty() for kind in SYMMETRY_TYPES}


def score_object(
    predicted: Sequence[Symmetry],
    ground_truth: Sequence[Symmetry],
    points: Any,
    per_convention: Mapping[str, dict[str, MatchRecords]],
    headline: dict[str, MatchRecords] | None = None,
    threshold: float = PAPER_THRESHOLD,
) -> None:
    """Score one object under every convention in ``per_convention`` (convention -> type ->
    records, each at the convention's own threshold) and, when given, into ``headline``
    (paper convention at ``threshold``); each dense error is computed once per convention."""
    points = np.asarray(points, dtype=np.float64)
    for kind, cls in _TYPE_CLASSES.items():
        preds = [p for p in predicted if isinstance(p, cls)]
        gts = [g for g in ground_truth if isinstance(g, cls)]
        conf = [p.confidence for p in preds]
        for name, records in per_convention.items():
            convention = _check_convention(name)
            errors = symmetry_errors(preds, gts, points, convention)
            rec = records.setdefault(kind, MatchRecords.empty())
            add_matches(rec, conf, errors, DEFAULT_THRESHOLDS[convention], convention)
            if convention == "paper" and headline is not None:
                rec = headline.setdefault(kind, MatchRecords.empty())
                add_matches(rec, conf, errors, threshold, "paper")
        if headline is not None and "paper" not in per_convention:
            errors = symmetry_errors(preds, gts, points, "paper")
            add_matches(headline.setdefault(kind, MatchRecords.empty()), conf, errors, threshold)


def class_records(
    predicted_per_object: Sequence[Sequence[Symmetry]],
    gt_per_object: Sequence[Sequence[Symmetry]],
    points_per_object: Sequence[Any],
    class_per_object: Sequence[str],
) -> dict[str, ClassRecords]:
    """Per convention (:data:`ycb_eval.symmetry_metrics.CONVENTIONS`, each at its own threshold),
    per class name and per type, the records of many objects (arguments as in
    :func:`symmetry_records`, plus each object's class name)."""
    _check_lengths(predicted_per_object, gt_per_object, points_per_object, class_per_object)
    out: dict[str, ClassRecords] = {c: {} for c in CONVENTIONS}
    for pred, gt, points, name in zip(
        predicted_per_object, gt_per_object, points_per_object, class_per_object, strict=True
    ):
        score_object(pred, gt, points, {c: out[c].setdefault(name, empty_types()) for c in out})
    return out


def merge_records(by_class: Mapping[str, Mapping[str, MatchRecords]]) -> dict[str, MatchRecords]:
    """The records of every class pooled, per type (both keys always)."""
    out = empty_types()
    for types in by_class.values():
        for kind, rec in types.items():
            out.setdefault(kind, MatchRecords.empty()).extend(rec)
    return out


def _entry(rec: MatchRecords, curve: bool = True) -> dict:
    return {
        **pr_curve(rec).to_dict(curve=curve),
        "num_gt": int(rec.num_gt),
        "num_predictions": rec.prediction_count(),
    }


def convention_summary(
    by_class: Mapping[str, Mapping[str, MatchRecords]],
    objects_per_class: Mapping[str, int],
    convention: Convention,
) -> dict:
    """One convention's summary, the layout of ``metrics.json["conventions"][convention]``.

    Args:
        by_class: class name -> type -> records, scored under ``convention``.
        objects_per_class: class name -> objects evaluated.
        convention: the convention the records were scored under.

    Returns:
        ``"error_threshold"`` (the dense-error threshold), the
        :data:`ycb_eval.symmetry_metrics.CONVENTION_NOTES`, ``"reflection"`` /
        ``"rotation"`` pooled over the classes (as :func:`symmetry_summary`, with the curve)
        and ``"per_class"``: class name (sorted) -> ``{"objects", "reflection", "rotation"}``,
        each type ``{"ap", "best_f1", "precision", "recall", "threshold" (the confidence of
        the best F1), "num_gt", "num_predictions", "objects"}`` (no curve).
    """
    threshold = resolve_threshold(convention)
    per_class: dict[str, dict[str, Any]] = {}
    for name in sorted(set(by_class) | set(objects_per_class)):
        n = int(objects_per_class.get(name, 0))
        types = by_class.get(name, {})
        per_class[name] = {"objects": n}
        for kind in SYMMETRY_TYPES:
            rec = types.get(kind, MatchRecords.empty())
            per_class[name][kind] = {**_entry(rec, curve=False), "objects": n}
    pooled = merge_records(by_class)
    return {
        "error_threshold": threshold,
        **CONVENTION_NOTES[convention],
        **{kind: _entry(pooled[kind]) for kind in SYMMETRY_TYPES},
        "per_class": per_class,
    }


def conventions_summary(
    records: Mapping[str, Mapping[str, Mapping[str, MatchRecords]]],
    objects_per_class: Mapping[str, int],
) -> dict[str, dict]:
    """:func:`convention_summary` of each convention of ``records`` (convention -> class name
    -> type -> records)."""
    return {
        c: convention_summary(records[c], objects_per_class, _check_convention(c)) for c in records
    }


def symmetry_summary(records: Mapping[str, MatchRecords]) -> dict[str, dict]:
    """Precision-recall summary per type, the layout of ``symmetry.json``.

    Returns:
        ``{"reflection": entry, "rotation": entry}``, each
        :meth:`ycb_eval.symmetry_metrics.PRCurve.to_dict` (``"ap"``, ``"best_f1"`` and the
        ``"precision"``, ``"recall"`` and confidence ``"threshold"`` of the best F1, and
        ``"curve"``) plus ``"num_gt"`` and ``"num_predictions"``. A type with no GT or no
        prediction has AP = best F1 = 0 and an empty curve.
    """
    return {kind: _entry(records.get(kind, MatchRecords.empty())) for kind in SYMMETRY_TYPES}


def gt_symmetries(
    class_name: str,
    R: np.ndarray,
    t: np.ndarray,
    annotation: registry.SymmetryAnnotation | None = None,
) -> list[Symmetry]:
    """The symmetries of a class carried to the camera by the pose (R (3, 3), t (3,) metres),
    typed: ``annotation``'s (model frame), else the registry's."""
    if annotation is None:
        annotation = registry.symmetries(class_name)
    return symmetries_from_annotation(annotation.to_camera(R, t))
