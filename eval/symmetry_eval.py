"""Symmetry evaluation of YCB-Video objects: predictions matched to the GT symmetries by the
dense symmetry error, and the precision-recall summary (AP, best F1) per symmetry type.

Protocol (SymmetryNet's, on YCB-Video):
- Every GT object of every frame is one object. Its GT symmetries are the registry's
  annotation (model frame) carried to the camera by the GT pose; objects the registry lists
  without symmetry (banana, power drill, scissors) have none, so every prediction on them is a
  false positive.
- The dense error is taken over the object's observed points: the ``num_points`` points the
  predictor sampled from the GT mask (the same seed, ``num_points``, ``crop_size`` and
  ``min_points`` as ``predictor.config``, so :func:`ycb_tools.dataset.observe_object` returns
  the very same points). A prediction is a true positive when its error to a still unmatched GT
  symmetry of its type is below ``threshold`` (paper 0.25, released scripts tan 15 deg);
  unmatched predictions are false positives, unmatched GT symmetries false negatives.
- Objects with fewer valid depth pixels in the mask than the predictor's ``min_points`` are
  skipped (logged, counted under ``"skipped"``).
- The geometric baseline runs :func:`symmetrynet.detect.detect_symmetries` on the same points,
  confidence ``max(0, 1 - relative_residual / max_relative_residual)`` (0.05 by default).

Conventions: camera frame, metres; class ids 1-based. :func:`symmetry_records`,
:func:`symmetry_summary` and :func:`geometric_baseline` are pure; :func:`evaluate_symmetries`
runs a predictor over frames it is given (reading them is the caller's, through ycb_tools).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from symmetrynet.detect import DetectorConfig, detect_symmetries
from symmetrynet.geometry import Reflection, Rotation, Symmetry, symmetries_from_annotation
from symmetrynet.metrics import PAPER_THRESHOLD, MatchRecords, match, pr_curve
from ycb_tools import registry
from ycb_tools.dataset import observe_object
from ycb_tools.frame import Frame

logger = logging.getLogger(__name__)

SYMMETRY_TYPES: tuple[str, ...] = ("reflection", "rotation")
"""The keys of :func:`symmetry_records` and :func:`symmetry_summary`."""


# --------------------------------------------------------------------------------------------
# Pure functions


def symmetry_records(
    predicted_per_object: Sequence[Sequence[Symmetry]],
    gt_per_object: Sequence[Sequence[Symmetry]],
    points_per_object: Sequence[Any],
    threshold: float = PAPER_THRESHOLD,
) -> dict[str, MatchRecords]:
    """Match the predictions of many objects to their GT symmetries.

    Args:
        predicted_per_object: per object, the predicted Reflections / Rotations, each with
            ``confidence`` (None counts as 0).
        gt_per_object: per object, the GT symmetries in the same frame.
        points_per_object: per object, (N, 3) points in metres over which the dense error is
            taken.
        threshold: dense-error threshold of a true positive (unitless).

    Returns:
        ``{"reflection": MatchRecords, "rotation": MatchRecords}`` (both keys always).
    """
    n = len(predicted_per_object)
    if len(gt_per_object) != n or len(points_per_object) != n:
        raise ValueError(
            "predicted_per_object, gt_per_object and points_per_object must have one entry "
            f"per object, got {n}, {len(gt_per_object)}, {len(points_per_object)}"
        )
    if not threshold > 0:
        raise ValueError(f"threshold must be > 0, got {threshold}")
    records = {kind: MatchRecords.empty() for kind in SYMMETRY_TYPES}
    for pred, gt, points in zip(
        predicted_per_object, gt_per_object, points_per_object, strict=True
    ):
        match(pred, gt, np.asarray(points, dtype=np.float64), records, threshold)
    return records


def symmetry_summary(records: Mapping[str, MatchRecords]) -> dict[str, dict]:
    """Precision-recall summary per type, the layout of ``symmetry.json``.

    Returns:
        ``{"reflection": entry, "rotation": entry}``, each
        :meth:`symmetrynet.metrics.PRCurve.to_dict` (``"ap"``, ``"best_f1"`` and the
        ``"precision"``, ``"recall"`` and confidence ``"threshold"`` of the best F1, and
        ``"curve"``) plus ``"num_gt"`` and ``"num_predictions"``. A type with no GT or no
        prediction has AP = best F1 = 0 and an empty curve.
    """
    out = {}
    for kind in SYMMETRY_TYPES:
        rec = records.get(kind, MatchRecords.empty())
        out[kind] = {
            **pr_curve(rec).to_dict(),
            "num_gt": int(rec.num_gt),
            "num_predictions": len(rec.confidences),
        }
    return out


def baseline_confidence(relative_residual: float, max_relative_residual: float = 0.05) -> float:
    """Confidence of a detected symmetry: ``max(0, 1 - relative_residual /
    max_relative_residual)``, 1 for a perfect fit and 0 at the detector's acceptance limit."""
    return max(0.0, 1.0 - float(relative_residual) / float(max_relative_residual))


def _with_confidence(sym: Symmetry, confidence: float) -> Symmetry:
    if isinstance(sym, Reflection):
        return Reflection(sym.point, sym.normal, confidence)
    return Rotation(sym.point, sym.axis, sym.order, confidence)


def geometric_baseline(points: Any, config: DetectorConfig | None = None) -> list[Symmetry]:
    """The geometric detector's symmetries of (N, 3) points (metres), each with
    :func:`baseline_confidence` of its relative residual."""
    cfg = config or DetectorConfig()
    return [
        _with_confidence(
            d.symmetry, baseline_confidence(d.relative_residual, cfg.max_relative_residual)
        )
        for d in detect_symmetries(points, cfg)
    ]


# --------------------------------------------------------------------------------------------
# Running a predictor over frames


@dataclass
class SymmetryEvaluation:
    """The outcome of :func:`evaluate_symmetries`.

    Attributes:
        records: the predictor's matches per type.
        baseline_records: the geometric baseline's matches, or None when not run.
        threshold: the dense-error threshold used.
        objects: objects evaluated.
        skipped: ``{"frame", "class_id", "reason"}`` of each skipped object.
    """

    records: dict[str, MatchRecords]
    baseline_records: dict[str, MatchRecords] | None
    threshold: float
    objects: int = 0
    skipped: list[dict] = field(default_factory=list)

    def summary(self) -> dict:
        """:func:`symmetry_summary` of the predictor plus ``"error_threshold"``,
        ``"objects"``, ``"skipped"`` (count) and ``"skipped_objects"``."""
        return {
            **symmetry_summary(self.records),
            "error_threshold": self.threshold,
            "objects": self.objects,
            "skipped": len(self.skipped),
            "skipped_objects": list(self.skipped),
        }

    def baseline_summary(self) -> dict | None:
        """:func:`symmetry_summary` of the baseline (with ``"name"``), None when not run."""
        if self.baseline_records is None:
            return None
        return {"name": "geometric", **symmetry_summary(self.baseline_records)}


def gt_symmetries(class_name: str, R: np.ndarray, t: np.ndarray) -> list[Symmetry]:
    """The registry's symmetries of a class carried to the camera by the pose (R (3, 3),
    t (3,) metres), typed."""
    return symmetries_from_annotation(registry.symmetries(class_name).to_camera(R, t))


def evaluate_symmetries(
    predictor: Any,
    frames: Iterable[Frame],
    threshold: float = PAPER_THRESHOLD,
    baseline: bool = False,
    max_objects: int = 0,
    class_names: Sequence[str] = registry.CLASS_NAMES,
    seed: int = 0,
    detector: DetectorConfig | None = None,
    progress: Callable[[int], None] | None = None,
) -> SymmetryEvaluation:
    """Predict the symmetries of every GT object of ``frames`` and match them to the GT.

    Args:
        predictor: a :class:`symmetrynet.predictor.SymmetryPredictor` (anything with
            ``predict(rgb, depth, mask, K, seed)`` and ``config.num_points / crop_size /
            min_points``).
        frames: the frames, read lazily (iteration stops once ``max_objects`` are done).
        threshold: dense-error threshold of a true positive.
        baseline: also run the geometric baseline on the same points.
        max_objects: > 0: stop after this many evaluated objects.
        class_names: names of class ids 1..len (the dataset's); a name the registry has no
            annotation for is skipped.
        seed: of the point sampling (the predictor's and the evaluation's).
        detector: the baseline's settings.
        progress: called with the number of objects evaluated so far.
    """
    if max_objects < 0:
        raise ValueError(f"max_objects must be >= 0, got {max_objects}")
    cfg = predictor.config
    records = {kind: MatchRecords.empty() for kind in SYMMETRY_TYPES}
    base = {kind: MatchRecords.empty() for kind in SYMMETRY_TYPES} if baseline else None
    result = SymmetryEvaluation(records, base, float(threshold))

    def skip(frame: Frame, class_id: int, reason: str) -> None:
        logger.warning("skipping class %d of %s: %s", class_id, frame.name, reason)
        result.skipped.append({"frame": frame.name, "class_id": class_id, "reason": reason})

    for frame in frames:
        depth = np.asarray(frame.depth, dtype=np.float32)
        for class_id in frame.class_ids:
            if max_objects and result.objects >= max_objects:
                return result
            name = class_names[class_id - 1] if 1 <= class_id <= len(class_names) else ""
            if name not in registry.CLASS_NAMES:
                skip(frame, class_id, f"no symmetry annotation for class {name or class_id!r}")
                continue
            mask = frame.mask(class_id)
            valid = int((mask & (depth > 0)).sum())
            if valid < cfg.min_points:
                skip(frame, class_id, f"{valid} valid depth points, fewer than {cfg.min_points}")
                continue
            predicted = predictor.predict(frame.rgb, depth, mask, frame.K, seed=seed)
            obs = observe_object(
                frame.rgb,
                depth,
                frame.K,
                mask,
                cfg.num_points,
                cfg.crop_size,
                np.random.default_rng(seed),
                min_points=cfg.min_points,
            )
            gt = gt_symmetries(name, frame.R(class_id), frame.t(class_id))
            match(predicted, gt, obs.points, records, threshold)
            if base is not None:
                match(geometric_baseline(obs.points, detector), gt, obs.points, base, threshold)
            result.objects += 1
            logger.info(
                "%s %s: %d predicted, %d GT symmetries", frame.name, name, len(predicted), len(gt)
            )
            if progress:
                progress(result.objects)
    return result
