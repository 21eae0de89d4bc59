"""SymmetryNet (and the geometric baseline) run over the GT objects of YCB-Video frames, scored
by :mod:`ycb_eval.symmetry_eval` (``ycb-eval symmetry``).

- Every GT object of every frame is one object; its GT symmetries are the dataset's own
  annotation (``symmetries.json`` of its root) or the registry's, carried to the camera by the
  GT pose (:func:`ycb_eval.symmetry_eval.gt_symmetries`).
- The dense error is taken over ``num_points`` points sampled from the GT mask's valid
  depth with the predictor's seed, ``num_points``, ``crop_size`` and ``min_points``
  (:func:`ycb_tools.observation.observe_object`): the very points an ungated predictor sees.
  A predictor's ``depth_gate`` changes what it sees, not the points it is scored on, so that
  gated and ungated predictors meet the same normaliser.
- Objects with fewer valid depth pixels in the mask than the predictor's ``min_points`` are
  skipped (logged, counted under ``"skipped"``).
- The geometric baseline runs :func:`symmetrynet.detect.detect_symmetries` on the same points,
  confidence ``max(0, 1 - relative_residual / max_relative_residual)`` (0.05 by default).

Conventions: camera frame, metres; class ids 1-based. Reading the frames is the caller's
(through ycb_tools).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from symmetrynet.detect import DetectorConfig, detect_symmetries
from symmetrynet.geometry import Symmetry
from ycb_eval.symmetry_eval import (
    ClassRecords,
    conventions_summary,
    empty_types,
    gt_symmetries,
    score_object,
    symmetry_summary,
)
from ycb_eval.symmetry_metrics import CONVENTIONS, PAPER_THRESHOLD, MatchRecords, resolve_threshold
from ycb_tools import registry
from ycb_tools.frame import Frame
from ycb_tools.observation import observe_object

logger = logging.getLogger(__name__)


def baseline_confidence(relative_residual: float, max_relative_residual: float = 0.05) -> float:
    """Confidence of a detected symmetry: ``max(0, 1 - relative_residual /
    max_relative_residual)``, 1 for a perfect fit and 0 at the detector's acceptance limit."""
    return max(0.0, 1.0 - float(relative_residual) / float(max_relative_residual))


def geometric_baseline(points: Any, config: DetectorConfig | None = None) -> list[Symmetry]:
    """The geometric detector's symmetries of (N, 3) points (metres), each with
    :func:`baseline_confidence` of its relative residual."""
    cfg = config or DetectorConfig()
    return [
        replace(
            d.symmetry,
            confidence=baseline_confidence(d.relative_residual, cfg.max_relative_residual),
        )
        for d in detect_symmetries(points, cfg)
    ]


@dataclass
class SymmetryEvaluation:
    """The outcome of :func:`evaluate_symmetries`.

    Attributes:
        records: the predictor's matches per type (paper convention at ``threshold``).
        baseline_records: the geometric baseline's matches, or None when not run.
        threshold: the dense-error threshold of ``records``.
        objects: objects evaluated.
        skipped: ``{"frame", "class_id", "reason"}`` of each skipped object.
        by_class: the predictor's matches per convention, class name and type, each
            convention at its own threshold.
        baseline_by_class: the same for the baseline, or None when not run.
        objects_per_class: class name -> objects evaluated.
    """

    records: dict[str, MatchRecords]
    baseline_records: dict[str, MatchRecords] | None
    threshold: float
    objects: int = 0
    skipped: list[dict] = field(default_factory=list)
    by_class: dict[str, ClassRecords] = field(default_factory=lambda: {c: {} for c in CONVENTIONS})
    baseline_by_class: dict[str, ClassRecords] | None = None
    objects_per_class: dict[str, int] = field(default_factory=dict)

    def summary(self) -> dict:
        """:func:`symmetry_summary` of the predictor plus ``"error_threshold"``,
        ``"objects"``, ``"skipped"`` (count), ``"skipped_objects"`` and ``"conventions"``
        (:func:`conventions_summary`)."""
        return {
            **symmetry_summary(self.records),
            "error_threshold": self.threshold,
            "objects": self.objects,
            "skipped": len(self.skipped),
            "skipped_objects": list(self.skipped),
            "conventions": conventions_summary(self.by_class, self.objects_per_class),
        }

    def baseline_summary(self) -> dict | None:
        """:func:`symmetry_summary` of the baseline (with ``"name"`` and ``"conventions"``),
        None when not run."""
        if self.baseline_records is None:
            return None
        return {
            "name": "geometric",
            **symmetry_summary(self.baseline_records),
            "conventions": conventions_summary(
                self.baseline_by_class or {}, self.objects_per_class
            ),
        }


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
    annotations: Mapping[str, registry.SymmetryAnnotation] | None = None,
) -> SymmetryEvaluation:
    """Predict the symmetries of every GT object of ``frames`` and match them to the GT.

    Args:
        predictor: a :class:`symmetrynet.predictor.SymmetryPredictor` (anything with
            ``predict(rgb, depth, mask, K, seed)`` and ``config.num_points / crop_size /
            min_points``).
        frames: the frames, read lazily (iteration stops once ``max_objects`` are done).
        threshold: dense-error threshold of a true positive of the headline (paper
            convention) records; each convention of ``by_class`` uses its own.
        baseline: also run the geometric baseline on the same points.
        max_objects: > 0: stop after this many evaluated objects.
        class_names: names of class ids 1..len (the dataset's); a name neither
            ``annotations`` nor the registry annotates is skipped.
        seed: of the point sampling (the predictor's and the evaluation's).
        detector: the baseline's settings.
        progress: called with the number of objects evaluated so far.
        annotations: model-frame symmetries by class name that come before the registry's
            (a dataset's own table, :attr:`ycb_tools.reader.YCBVideo.symmetry_table`).
    """
    if max_objects < 0:
        raise ValueError(f"max_objects must be >= 0, got {max_objects}")
    cfg = predictor.config
    threshold = resolve_threshold("paper", threshold)
    base = empty_types() if baseline else None
    result = SymmetryEvaluation(empty_types(), base, threshold)
    if baseline:
        result.baseline_by_class = {c: {} for c in CONVENTIONS}

    def per_class(by_class: dict[str, ClassRecords], name: str) -> dict:
        return {c: by_class[c].setdefault(name, empty_types()) for c in by_class}

    def skip(frame: Frame, class_id: int, reason: str) -> None:
        logger.warning("skipping class %d of %s: %s", class_id, frame.name, reason)
        result.skipped.append({"frame": frame.name, "class_id": class_id, "reason": reason})

    for frame in frames:
        depth = np.asarray(frame.depth, dtype=np.float32)
        for class_id in frame.class_ids:
            if max_objects and result.objects >= max_objects:
                return result
            name = class_names[class_id - 1] if 1 <= class_id <= len(class_names) else ""
            annotation = (annotations or {}).get(name)
            if annotation is None and name not in registry.CLASS_NAMES:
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
            gt = gt_symmetries(name, frame.R(class_id), frame.t(class_id), annotation)
            score_object(predicted, gt, obs.points, per_class(result.by_class, name),
                         result.records, threshold)  # fmt: skip
            if base is not None and result.baseline_by_class is not None:
                found = geometric_baseline(obs.points, detector)
                score_object(found, gt, obs.points, per_class(result.baseline_by_class, name),
                             base, threshold)  # fmt: skip
            result.objects += 1
            result.objects_per_class[name] = result.objects_per_class.get(name, 0) + 1
            logger.info(
                "%s %s: %d predicted, %d GT symmetries", frame.name, name, len(predicted), len(gt)
            )
            if progress:
                progress(result.objects)
    return result
