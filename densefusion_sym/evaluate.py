"""Pose evaluation on listed frames of a YCB-Video root, scored with the YCB-Video protocol of
:mod:`ycb_eval.pose_metrics` (ADD, ADD-S, AUC, <2cm): either a :class:`PoseEstimator` run on
the frames (:func:`evaluate_poses`) or estimates already computed (:func:`evaluate_results`,
e.g. a folder of ``dfsym predict`` JSON files).

Protocol:
- Every GT object of every listed frame is one instance. The estimate of the same class is
  scored against it; a class with no estimate (or one that was not estimated) counts as missed,
  distance inf, and stays in the denominator. YCB-Video has one instance per class per frame:
  when several estimates of a class are given, the most confident one is scored. Estimates of
  classes that are not in the frame are kept (``PoseEvaluation.estimates``, BOP export) but
  not scored (the YCB-Video protocol has no false-positive term).
- Masks for the estimator: ``"gt"`` uses the frame's GT label (DenseFusion's "GT segmentation"
  experiments); a folder ``DIR`` holds one label PNG per frame at ``DIR/<frame name>-label.png``
  with the normalised frame name, e.g. ``DIR/data/0048/000001-label.png`` or
  ``DIR/data_syn/000123-label.png`` (uint8 class id per pixel, 0 = background, the frame's
  size), as a segmentation network such as PoseCNN would write them.
- Results folder: ``DIR/<frame name>.json``, e.g. ``DIR/data/0048/000001.json``, in the layout
  ``dfsym predict`` writes (``{"objects": [{"class_id", "R", "t", "confidence", ...}]}``, an
  entry with ``"estimated": false`` counts as missed). A listed frame without a file is an
  error: write ``{"objects": []}`` for a frame where nothing was detected.

Every listed frame (and mask / result file) is checked to exist before any work starts.
Conventions: metres, 1-based class ids, pose x_cam = R x_model + t; times in seconds.
"""

from __future__ import annotations

import json
import logging
import time
import zlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from densefusion_sym.estimator import ObjectPose, PoseEstimator
from symmetrynet.geometry import symmetry_from_dict
from ycb_eval.pose_metrics import (
    PoseRecord,
    add,
    add_s,
    random_rotation_control,
    rotation_error_deg,
    summarize,
)
from ycb_tools import registry
from ycb_tools.errors import YCBFormatError
from ycb_tools.frame import Frame
from ycb_tools.observation import adjust_mask
from ycb_tools.reader import YCBVideo, listed_frames, normalize_frame_name, read_mask

logger = logging.getLogger(__name__)

GT_MASKS = "gt"
"""``masks`` value: segment with the frame's GT label image."""
LABEL_SUFFIX = "-label.png"
RESULT_SUFFIX = ".json"
ROTATION_TOLERANCE = 1e-3
"""Largest |R^T R - I| entry accepted for a rotation read from a results file."""


@dataclass
class PoseEvaluation:
    """The outcome of a pose evaluation.

    Attributes:
        records: one :class:`PoseRecord` per GT instance, frame by frame in list order.
        estimates: normalised frame name -> the estimates of that frame (all of them, also
            classes not in the frame), in list order.
        summary: :func:`ycb_eval.pose_metrics.summarize` of the records (``metrics.json``).
        times: frame name -> seconds the estimator took on it (empty for given results).
        class_names: names of class ids 1..len (the dataset's).
    """

    records: list[PoseRecord]
    estimates: dict[str, list[ObjectPose]]
    summary: dict[str, dict]
    times: dict[str, float] = field(default_factory=dict)
    class_names: Sequence[str] = registry.CLASS_NAMES


# --------------------------------------------------------------------------------------------
# Scoring one frame


def best_estimates(found: Sequence[ObjectPose]) -> dict[int, ObjectPose]:
    """The most confident estimated pose of each class id (objects not estimated left out)."""
    best: dict[int, ObjectPose] = {}
    for o in found:
        if o.estimated and (o.class_id not in best or o.confidence > best[o.class_id].confidence):
            best[o.class_id] = o
    return best


def frame_records(
    frame: Frame, found: Sequence[ObjectPose], model_points: Callable[[int], np.ndarray]
) -> list[PoseRecord]:
    """One :class:`PoseRecord` per GT object of ``frame`` (its meta's order): ADD and ADD-S in
    metres of the class's best estimate, its rotation error, and the random-rotation control
    (a uniformly random rotation at the estimate's translation, :func:`control_rng`); ``inf``
    when the class was missed.

    Args:
        frame: the frame with its GT poses.
        found: the estimates of the frame.
        model_points: class id -> (P, 3) model points in metres.
    """
    best = best_estimates(found)
    records = []
    inf = np.inf
    for class_id in frame.class_ids:
        est = best.get(class_id)
        if est is None:
            records.append(PoseRecord(class_id, inf, inf, frame.name, inf, inf, inf))
            continue
        R_gt, t_gt, points = frame.R(class_id), frame.t(class_id), model_points(class_id)
        args = (est.R, est.t, R_gt, t_gt, points)
        rng = control_rng(frame.name, class_id)
        control = random_rotation_control(est.t, R_gt, t_gt, points, rng)
        records.append(
            PoseRecord(
                class_id, add(*args), add_s(*args), frame.name, rotation_error_deg(est.R, R_gt),
                *control,
            )
        )  # fmt: skip
    return records


CONTROL_SEED = 20190615
"""First word of the random-rotation control's seeds (:func:`control_rng`)."""


def control_rng(frame_name: str, class_id: int) -> np.random.Generator:
    """The generator of the random-rotation control of one instance: fixed by the frame's
    normalised name and the class id, so that a frame scores the same in any list."""
    name = normalize_frame_name(frame_name).encode()
    return np.random.default_rng([CONTROL_SEED, zlib.crc32(name), class_id])


# --------------------------------------------------------------------------------------------
# Reading results


def _quaternion_wxyz(R: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation as ScipyRotation

    x, y, z, w = ScipyRotation.from_matrix(R).as_quat()
    q = np.array([w, x, y, z])
    return -q if q[0] < 0 else q


def object_pose_from_dict(d: Mapping, source: str = "object") -> ObjectPose:
    """An :class:`ObjectPose` from its ``to_dict()`` / ``dfsym predict`` JSON form.

    Required: ``class_id`` (1-based) and, unless ``"estimated": false``, ``R`` (3x3 rotation)
    and ``t`` (3, metres). Optional: ``name``, ``confidence`` (default 0), ``quaternion_wxyz``
    (computed from R when absent), ``symmetries``.

    Raises:
        ValueError: a missing or malformed field, named with ``source``.
    """
    if not isinstance(d, Mapping):
        raise ValueError(f"{source}: must be a JSON object, got {type(d).__name__}")
    try:
        class_id = int(d["class_id"])
    except (KeyError, TypeError, ValueError):
        raise ValueError(f"{source}: needs an integer class_id") from None
    name = str(d.get("name", f"class_{class_id}"))
    if d.get("estimated", True) is False:
        return ObjectPose(class_id, name, reason=str(d.get("reason", "not estimated")))
    try:
        R = np.array(d["R"], dtype=np.float64)
        t = np.array(d["t"], dtype=np.float64).reshape(-1)
        confidence = float(d.get("confidence", 0.0))
    except (KeyError, TypeError, ValueError):
        raise ValueError(f"{source}: needs numeric R (3x3), t (3) and confidence") from None
    if R.shape != (3, 3) or t.shape != (3,):
        raise ValueError(f"{source}: R must be 3x3 and t of length 3, got {R.shape}, {t.shape}")
    if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t)) and np.isfinite(confidence)):
        raise ValueError(f"{source}: R, t and confidence must be finite")
    if np.abs(R.T @ R - np.eye(3)).max() > ROTATION_TOLERANCE or np.linalg.det(R) < 0:
        raise ValueError(f"{source}: R is not a rotation matrix")
    q = d.get("quaternion_wxyz")
    quaternion = np.array(q, dtype=np.float64) if q is not None else _quaternion_wxyz(R)
    try:
        symmetries = [symmetry_from_dict(s) for s in d.get("symmetries", [])]
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(f"{source}: bad symmetry entry ({e})") from None
    return ObjectPose(class_id, name, R, t, quaternion, confidence, symmetries)


def read_results(path: str | Path) -> list[ObjectPose]:
    """The estimates of one frame from a ``dfsym predict`` JSON file.

    Raises:
        ValueError: unreadable file or bad content, naming the file.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except OSError as e:
        raise YCBFormatError(path, f"cannot read results ({e.strerror or e})") from None
    except json.JSONDecodeError as e:
        raise YCBFormatError(path, f"not valid JSON ({e.msg}, line {e.lineno})") from None
    if not isinstance(data, dict) or not isinstance(data.get("objects"), list):
        raise YCBFormatError(path, 'expected {"objects": [...]}')
    return [
        object_pose_from_dict(o, f"{path}: objects[{i}]") for i, o in enumerate(data["objects"])
    ]


def result_path(results_dir: str | Path, frame_name: str) -> Path:
    """``results_dir/<normalised frame name>.json``."""
    return Path(results_dir) / f"{normalize_frame_name(frame_name)}{RESULT_SUFFIX}"


def mask_path(masks_dir: str | Path, frame_name: str) -> Path:
    """``masks_dir/<normalised frame name>-label.png``."""
    return Path(masks_dir) / f"{normalize_frame_name(frame_name)}{LABEL_SUFFIX}"


# --------------------------------------------------------------------------------------------
# The loops


def _require_files(paths: Sequence[Path], what: str) -> None:
    missing = [p for p in paths if not p.is_file()]
    if missing:
        more = f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""
        raise YCBFormatError(missing[0], f"{what} not found{more}")


def _score(
    dataset: YCBVideo,
    names: Sequence[str],
    estimate: Callable[[Frame], list[ObjectPose]],
    symmetric_list: str,
    progress: Callable[[int, int], None] | None,
    timed: bool,
) -> PoseEvaluation:
    symmetric = registry.symmetric_class_list(symmetric_list).class_ids
    records: list[PoseRecord] = []
    estimates: dict[str, list[ObjectPose]] = {}
    times: dict[str, float] = {}
    for i, name in enumerate(names):
        frame = dataset.frame(name)
        start = time.perf_counter()
        found = estimate(frame)
        if timed:
            times[frame.name] = time.perf_counter() - start
        estimates[frame.name] = found
        records += frame_records(frame, found, dataset.model_points)
        logger.info("%s: %d GT objects, %d estimates", frame.name, len(frame.class_ids), len(found))
        if progress:
            progress(i + 1, len(names))
    if not records:
        raise ValueError("the listed frames hold no GT objects")
    summary = summarize(records, symmetric, class_names=dataset.class_names)
    return PoseEvaluation(records, estimates, summary, times, dataset.class_names)


def evaluate_poses(
    estimator: PoseEstimator,
    root: str | Path,
    list_file: str | Path,
    symmetric_list: str = registry.DEFAULT_SYMMETRIC_LIST,
    max_frames: int = 0,
    refine: bool = True,
    progress: Callable[[int, int], None] | None = None,
    masks: str | Path = GT_MASKS,
    mask_adjust: int = 0,
    seed: int = 0,
) -> PoseEvaluation:
    """Estimate and score every object of the listed frames.

    Args:
        estimator: the pose estimator.
        root: YCB-Video root; list_file: its frames (image_sets or DenseFusion style).
        symmetric_list: registry list scored with ADD-S in ADD(-S) ("posecnn" or "bop").
        max_frames: > 0: the first frames of the list only.
        refine: run the refiner's iterations.
        progress: called with (frames done, frames) after each frame.
        masks: ``"gt"`` (the frame's label) or a folder of label PNGs (module docstring).
        mask_adjust: each object's mask eroded (< 0) or dilated (> 0) by this many pixels
            (:func:`ycb_tools.observation.adjust_mask`) before the estimate: how much a score
            leans on the labels' edges.
        seed: of the estimator's point sampling.

    Raises:
        ValueError: a missing list / frame / mask file or bad inputs (named).
    """
    dataset = YCBVideo(root)
    names = listed_frames(dataset, list_file, max_frames)
    masks_dir = None if str(masks) == GT_MASKS else Path(masks)
    if masks_dir is not None:
        if not masks_dir.is_dir():
            raise YCBFormatError(masks_dir, "mask folder not found (or give 'gt')")
        _require_files([mask_path(masks_dir, n) for n in names], "label image")

    def estimate(frame: Frame) -> list[ObjectPose]:
        label = frame.label
        if masks_dir is not None:
            path = mask_path(masks_dir, frame.name)
            label = read_mask(path)
            if label.shape != frame.shape:
                raise YCBFormatError(path, f"label is {label.shape}, the frame {frame.shape}")
        objects = None
        if mask_adjust:
            ids = [int(c) for c in np.unique(label) if c != 0]
            objects = [(c, adjust_mask(label == c, mask_adjust)) for c in ids]
        try:
            return estimator.estimate(
                frame.rgb, frame.depth, label, frame.K, masks=objects, seed=seed, refine=refine
            )
        except ValueError as e:
            raise ValueError(f"{frame.name}: {e}") from e

    return _score(dataset, names, estimate, symmetric_list, progress, timed=True)


def evaluate_results(
    results: str | Path | Mapping[str, Sequence[ObjectPose]],
    root: str | Path,
    list_file: str | Path,
    symmetric_list: str = registry.DEFAULT_SYMMETRIC_LIST,
    max_frames: int = 0,
    progress: Callable[[int, int], None] | None = None,
) -> PoseEvaluation:
    """Score estimates computed beforehand.

    Args:
        results: a folder of ``dfsym predict`` JSON files (module docstring), or a mapping
            frame name (any form :func:`ycb_tools.reader.normalize_frame_name` accepts) ->
            the frame's estimates.
        root, list_file, symmetric_list, max_frames, progress: as :func:`evaluate_poses`.

    Raises:
        ValueError: a missing list / frame / results file or entry, or a malformed one.
    """
    dataset = YCBVideo(root)
    names = listed_frames(dataset, list_file, max_frames)
    if isinstance(results, Mapping):
        given = {normalize_frame_name(k): list(v) for k, v in results.items()}
        missing = [n for n in names if n not in given]
        if missing:
            raise ValueError(f"no results for frame {missing[0]} ({len(missing)} frames missing)")

        def estimate(frame: Frame) -> list[ObjectPose]:
            return given[frame.name]

    else:
        results_dir = Path(results)
        if not results_dir.is_dir():
            raise YCBFormatError(results_dir, "results folder not found")
        _require_files([result_path(results_dir, n) for n in names], "results file")

        def estimate(frame: Frame) -> list[ObjectPose]:
            return read_results(result_path(results_dir, frame.name))

    return _score(dataset, names, estimate, symmetric_list, progress, timed=False)
