"""Pose evaluation of a PoseEstimator on listed frames of a YCB-Video root, scored with the
YCB-Video protocol of :mod:`ycb_eval.pose_metrics` (ADD, ADD-S, AUC, <2cm).

Every GT object of every listed frame is one instance. Its mask is the GT label's (the protocol
of DenseFusion's "GT segmentation" experiments); an object the estimator could not estimate
counts as missed (distance inf). Conventions: metres, 1-based class ids.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from densefusion_sym.estimator import ObjectPose, PoseEstimator
from ycb_eval.pose_metrics import PoseRecord, add, add_s, summarize
from ycb_tools import registry
from ycb_tools.reader import YCBVideo, read_list

logger = logging.getLogger(__name__)


@dataclass
class PoseEvaluation:
    """Records (one per GT instance), the estimates per frame and the summary table."""

    records: list[PoseRecord]
    estimates: dict[str, list[ObjectPose]]
    summary: dict[str, dict]


def evaluate_poses(
    estimator: PoseEstimator,
    root: str | Path,
    list_file: str | Path,
    symmetric_list: str = registry.DEFAULT_SYMMETRIC_LIST,
    max_frames: int = 0,
    refine: bool = True,
    progress: Callable[[int, int], None] | None = None,
) -> PoseEvaluation:
    """Estimate and score every object of the listed frames (``max_frames`` > 0: the first
    ones only)."""
    dataset = YCBVideo(root)
    names = read_list(list_file)
    if max_frames:
        names = names[:max_frames]
    if not names:
        raise ValueError(f"{list_file}: no frames listed")
    records: list[PoseRecord] = []
    estimates: dict[str, list[ObjectPose]] = {}
    for i, name in enumerate(names):
        frame = dataset.frame(name)
        found = {o.class_id: o for o in estimator.estimate(frame.rgb, frame.depth, frame.label,
                                                           frame.K, refine=refine)}  # fmt: skip
        estimates[frame.name] = list(found.values())
        for class_id in frame.class_ids:
            est = found.get(class_id)
            if est is None or not est.estimated:
                records.append(PoseRecord(class_id, np.inf, np.inf))
                continue
            points = dataset.model_points(class_id)
            args = (est.R, est.t, frame.R(class_id), frame.t(class_id), points)
            records.append(PoseRecord(class_id, add(*args), add_s(*args)))
        if progress:
            progress(i + 1, len(names))
    symmetric = registry.symmetric_class_list(symmetric_list).class_ids
    summary = summarize(records, symmetric, class_names=dataset.class_names)
    return PoseEvaluation(records, estimates, summary)
