"""Evaluation time per 1000 estimates: ADD and ADD-S of each estimate (``ycb_eval.pose_metrics``
``add`` / ``add_s`` on the class's real ``points.xyz`` model points, as ``dfsym evaluate`` does)
and the per-class summary (VOCap AUCs, <2cm, ``summarize`` and ``format_table``); and the
symmetry evaluation per 1000 objects (``ycb_eval.symmetry_eval.symmetry_records`` and
``symmetry_summary``: dense-error matching over 1000 points per object, PR curves).

Usage: python benchmarks/bench_eval.py [ROOT] [--estimates N] [--symmetry-objects N] [--json OUT]
The estimates are synthetic: random GT poses 0.6-1.2 m in front of the camera, the estimate
the GT perturbed by ~5 degrees and ~1 cm, 5 % missed; classes drawn uniformly from the 21.
The predicted symmetries are the GT ones (registry annotation) moved by a small rigid motion,
plus one random false-positive plane per object.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from common import default_root, emit
from scipy.spatial.transform import Rotation as SciRotation

from symmetrynet.geometry import Reflection, Rotation, Symmetry
from ycb_eval.pose_metrics import PoseRecord, add, add_s, format_table, summarize
from ycb_eval.symmetry_eval import gt_symmetries, symmetry_records, symmetry_summary
from ycb_tools import registry
from ycb_tools.reader import YCBVideo

MISSED_FRACTION = 0.05


def _random_pose(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    R = SciRotation.random(random_state=rng).as_matrix()
    t = rng.uniform([-0.2, -0.15, 0.6], [0.2, 0.15, 1.2])
    return R, t


def _small_motion(rng: np.random.Generator, degrees: float, metres: float):
    """A rotation of about ``degrees`` (normal per axis) and a translation of about
    ``metres``."""
    R = SciRotation.from_rotvec(np.deg2rad(degrees) * rng.standard_normal(3)).as_matrix()
    return R, metres * rng.standard_normal(3)


def _with_confidence(s: Symmetry, confidence: float) -> Symmetry:
    if isinstance(s, Reflection):
        return Reflection(s.point, s.normal, confidence)
    return Rotation(s.point, s.axis, s.order, confidence)


def _load_points(root: Path) -> dict[int, np.ndarray]:
    dataset = YCBVideo(root)
    return {cid: dataset.model_points(cid) for cid in range(1, len(registry.CLASS_NAMES) + 1)}


def run(root: Path, estimates: int = 1000, symmetry_objects: int = 1000, seed: int = 0) -> dict:
    """Time the pose evaluation of ``estimates`` synthetic estimates and the symmetry
    evaluation of ``symmetry_objects`` synthetic objects (0 = skip it); the model points are
    read before timing. Returns ``pose_eval_ms_per_1000_estimates`` (distances + summary),
    ``distances_ms_per_1000_estimates``, ``summary_ms`` (the summary of all estimates once),
    ``symmetry_eval_ms_per_1000_objects`` and the scores (a sanity check of the inputs)."""
    points = _load_points(root)
    rng = np.random.default_rng(seed)
    cases = []
    for _ in range(estimates):
        cid = int(rng.integers(1, len(points) + 1))
        R_gt, t_gt = _random_pose(rng)
        dR, dt = _small_motion(rng, 5.0, 0.01)
        missed = rng.random() < MISSED_FRACTION
        cases.append((cid, dR @ R_gt, t_gt + dt, R_gt, t_gt, missed))
    symmetric = registry.symmetric_class_list(registry.DEFAULT_SYMMETRIC_LIST).class_ids

    t0 = time.perf_counter()
    records = []
    for cid, R_e, t_e, R_g, t_g, missed in cases:
        if missed:
            records.append(PoseRecord(cid, np.inf, np.inf))
            continue
        args = (R_e, t_e, R_g, t_g, points[cid])
        records.append(PoseRecord(cid, add(*args), add_s(*args)))
    t1 = time.perf_counter()
    summary = summarize(records, symmetric)
    format_table(summary)
    t2 = time.perf_counter()
    per_1000 = 1000.0 / estimates
    result: dict = {
        "benchmark": "evaluation_ms_per_1000",
        "estimates": estimates,
        "pose_eval_ms_per_1000_estimates": 1000 * (t2 - t0) * per_1000,
        "distances_ms_per_1000_estimates": 1000 * (t1 - t0) * per_1000,
        "summary_ms": 1000 * (t2 - t1),
        "add_s_auc_all": summary["ALL"]["add_s_auc"],
        "add_or_s_auc_all": summary["ALL"]["add_or_s_auc"],
        "model_points": f"{root}/models/*/points.xyz (real YCB-Video model points)",
        "model_points_per_class": int(np.median([len(p) for p in points.values()])),
    }
    if symmetry_objects:
        result.update(_symmetry(points, symmetry_objects, rng))
    return result


def _symmetry(points: dict[int, np.ndarray], objects: int, rng: np.random.Generator) -> dict:
    predicted, gts, clouds = [], [], []
    for _ in range(objects):
        cid = int(rng.integers(1, len(points) + 1))
        R, t = _random_pose(rng)
        model = points[cid][rng.choice(len(points[cid]), 1000, replace=len(points[cid]) < 1000)]
        cloud = model @ R.T + t
        gt = gt_symmetries(registry.class_name(cid), R, t)
        dR, dt = _small_motion(rng, 3.0, 0.003)
        moved = [s.transformed(dR, t - dR @ t + dt) for s in gt]  # small motion about t
        spurious = Reflection(t, rng.standard_normal(3), 0.0)
        conf = rng.uniform(0.5, 1.0, len(moved))
        predicted.append(
            [_with_confidence(s, c) for s, c in zip(moved, conf, strict=True)]
            + [_with_confidence(spurious, float(rng.uniform(0.0, 0.5)))]
        )
        gts.append(gt)
        clouds.append(cloud)
    t0 = time.perf_counter()
    summary = symmetry_summary(symmetry_records(predicted, gts, clouds))
    elapsed = time.perf_counter() - t0
    return {
        "symmetry_objects": objects,
        "symmetry_eval_ms_per_1000_objects": 1000 * elapsed * 1000.0 / objects,
        "symmetry_points_per_object": 1000,
        "reflection_ap": summary["reflection"]["ap"],
        "rotation_ap": summary["rotation"]["ap"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("root", nargs="?", type=Path, default=default_root())
    parser.add_argument("--estimates", type=int, default=1000)
    parser.add_argument("--symmetry-objects", type=int, default=1000, help="0 = skip")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    emit(run(args.root, args.estimates, args.symmetry_objects), args.json)


if __name__ == "__main__":
    main()
