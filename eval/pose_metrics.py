"""6D pose metrics of the YCB-Video protocol: ADD, ADD-S, the VOCap AUC and "<2cm", and the
per-class / pooled summary that papers report. Pure math, no file I/O, numpy float64.

Conventions:
- Units: metres (poses, model points and distances). BOP files are in mm: convert at the edges.
- Pose: object-to-camera, x_cam = R x_model + t, R a 3x3 matrix acting on column vectors.
- ADD: mean over model points of |(R_e x + t_e) - (R_g x + t_g)|; ADD-S: for each GT-posed point
  the distance to the nearest estimate-posed point, averaged (direction GT -> estimate, as
  bop_toolkit's ``add`` / ``adi`` and the YCB_Video_toolbox).
- A missed object (no estimate of its class) has distance ``inf``; ``NaN`` counts as missed too.
  Both stay in the denominator of every percentage.
- Class ids are 1-based (1..21) as in YCB-Video; ``class_names[i - 1]`` names class id ``i``.
- Percentages are 0..100.
- Empty inputs: :func:`auc`, :func:`lt_2cm`, :func:`accuracy_curve` and :func:`summarize`
  raise ``ValueError`` (a score of no instances is undefined; returning 0 would hide the bug).
"""

from __future__ import annotations

from collections.abc import Collection, Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ycb_tools.registry import class_name

AUC_MAX_THRESHOLD = 0.1
"""Metres: the YCB-Video AUC integrates accuracy over thresholds 0..0.1 m."""
LT_2CM_THRESHOLD = 0.02
"""Metres: the "<2cm" score counts distances strictly below this."""

ALL_KEY = "ALL"
MEAN_KEY = "MEAN"
_METRIC_KEYS = ("add_auc", "add_s_auc", "add_or_s_auc", "add_s_lt_2cm")
_EXTRA_KEYS = (
    "add_auc_asymmetric",
    "rotation_median_deg",
    "rotation_lt_45deg",
    "control_add_s_auc",
    "control_add_or_s_auc",
)
"""Scores that a summary entry may lack (None): see :func:`summarize`."""


# --------------------------------------------------------------------------------------------
# Input checks


def _array(x, name: str, shape: tuple[int | None, ...]) -> np.ndarray:
    """``x`` as a finite float64 array of ``shape`` (``None`` = any size >= 1)."""
    a = np.asarray(x, dtype=np.float64)
    ok = a.ndim == len(shape) and all(
        (s is None and d >= 1) or s == d for s, d in zip(shape, a.shape, strict=True)
    )
    if not ok:
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name} must have shape {want}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains non-finite values")
    return a


def _translation(t, name: str) -> np.ndarray:
    """A (3,) translation; bop_toolkit's (3, 1) column is accepted too."""
    a = np.asarray(t, dtype=np.float64)
    if a.shape == (3, 1):
        a = a[:, 0]
    return _array(a, name, (3,))


def _distances(distances, name: str = "distances") -> np.ndarray:
    """A non-empty 1-D float64 array with missed (NaN) entries set to ``inf``."""
    d = np.array(distances, dtype=np.float64)
    if d.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {d.shape}")
    if d.size == 0:
        raise ValueError(f"{name} is empty: a score of no instances is undefined")
    d[np.isnan(d)] = np.inf
    if np.any(d < 0):
        raise ValueError(f"{name} contains negative values")
    return d


# --------------------------------------------------------------------------------------------
# Distances of one pose and of K poses


def _transform(R: np.ndarray, t: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(M, 3) points posed by x_cam = R x + t."""
    return points @ R.T + t


def add(R_est, t_est, R_gt, t_gt, points) -> float:
    """ADD: mean distance between corresponding model points under the two poses.

    Args:
        R_est, R_gt: (3, 3) rotations.
        t_est, t_gt: (3,) translations in metres ((3, 1) accepted).
        points: (M, 3) model points in metres.

    Returns:
        The mean distance in metres.
    """
    R_est, R_gt = _array(R_est, "R_est", (3, 3)), _array(R_gt, "R_gt", (3, 3))
    t_est, t_gt = _translation(t_est, "t_est"), _translation(t_gt, "t_gt")
    points = _array(points, "points", (None, 3))
    diff = _transform(R_est, t_est, points) - _transform(R_gt, t_gt, points)
    return float(np.linalg.norm(diff, axis=1).mean())


def add_s(R_est, t_est, R_gt, t_gt, points) -> float:
    """ADD-S: for each GT-posed model point the distance to the nearest estimate-posed point,
    averaged (a KD-tree over the estimated points queried with the GT points, as bop_toolkit's
    ``adi``). Arguments as :func:`add`; metres.
    """
    R_est, R_gt = _array(R_est, "R_est", (3, 3)), _array(R_gt, "R_gt", (3, 3))
    t_est, t_gt = _translation(t_est, "t_est"), _translation(t_gt, "t_gt")
    points = _array(points, "points", (None, 3))
    return _add_s(_transform(R_est, t_est, points), _transform(R_gt, t_gt, points))


def _add_s(posed_est: np.ndarray, posed_gt: np.ndarray) -> float:
    nearest, _ = cKDTree(posed_est).query(posed_gt, k=1)
    return float(np.mean(nearest))


def _batch_args(R_est, t_est, R_gt, t_gt, points) -> tuple[np.ndarray, ...]:
    R_est = _array(R_est, "R_est", (None, 3, 3))
    k = R_est.shape[0]
    R_gt = _array(R_gt, "R_gt", (k, 3, 3))
    t_est = _array(t_est, "t_est", (k, 3))
    t_gt = _array(t_gt, "t_gt", (k, 3))
    points = _array(points, "points", (None, 3))
    return R_est, t_est, R_gt, t_gt, points


def _transform_batch(R: np.ndarray, t: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(K, M, 3): the (M, 3) points under each of K poses."""
    return np.einsum("kij,mj->kmi", R, points) + t[:, None, :]


def add_batch(R_est, t_est, R_gt, t_gt, points) -> np.ndarray:
    """ADD of K pose pairs on one model, vectorised.

    Args:
        R_est, R_gt: (K, 3, 3) rotations.
        t_est, t_gt: (K, 3) translations in metres.
        points: (M, 3) model points in metres.

    Returns:
        (K,) float64 mean distances in metres.
    """
    R_est, t_est, R_gt, t_gt, points = _batch_args(R_est, t_est, R_gt, t_gt, points)
    diff = _transform_batch(R_est, t_est, points) - _transform_batch(R_gt, t_gt, points)
    return np.linalg.norm(diff, axis=2).mean(axis=1)


def add_s_batch(R_est, t_est, R_gt, t_gt, points) -> np.ndarray:
    """ADD-S of K pose pairs on one model (one KD-tree per pair). Arguments as
    :func:`add_batch`; returns (K,) float64 distances in metres."""
    R_est, t_est, R_gt, t_gt, points = _batch_args(R_est, t_est, R_gt, t_gt, points)
    posed_est = _transform_batch(R_est, t_est, points)
    posed_gt = _transform_batch(R_gt, t_gt, points)
    return np.array([_add_s(e, g) for e, g in zip(posed_est, posed_gt, strict=True)])


# --------------------------------------------------------------------------------------------
# Scores over many instances


def auc(distances, max_threshold: float = AUC_MAX_THRESHOLD) -> float:
    """Area under the accuracy-threshold curve, the YCB_Video_toolbox's ``VOCap``, in percent.

    Distances above ``max_threshold`` become ``inf``; the distances are sorted; the accuracy at
    the k-th is k / n (n counts every instance, missed ones included);
    ``mrec = [0, d_1..d_m, max_threshold]`` over the m finite distances,
    ``mpre = [0, acc_1..acc_m, acc_m]``, precision made monotone, and the step curve's area
    ``sum (mrec[i] - mrec[i-1]) * mpre[i]`` over the steps where ``mrec`` changes, divided by
    ``max_threshold``. It equals ``100 * mean(max(0, 1 - d / max_threshold))`` plus
    ``100 * max(finite d) / (n * max_threshold)``, the toolbox's right-endpoint step.

    Args:
        distances: (n,) metres; ``inf`` / ``NaN`` = missed. Must be non-empty.
        max_threshold: metres, > 0.

    Returns:
        The AUC in percent, 0..100; 0 when no distance is within ``max_threshold``.
    """
    if not max_threshold > 0:
        raise ValueError(f"max_threshold must be > 0, got {max_threshold}")
    d = _distances(distances)
    n = d.size
    d[d > max_threshold] = np.inf
    d = np.sort(d)
    accuracy = np.arange(1, n + 1, dtype=np.float64) / n
    finite = np.isfinite(d)
    if not np.any(finite):
        return 0.0
    rec, prec = d[finite], accuracy[finite]
    mrec = np.concatenate([[0.0], rec, [max_threshold]])
    mpre = np.concatenate([[0.0], prec, [prec[-1]]])
    mpre = np.maximum.accumulate(mpre)
    steps = np.flatnonzero(mrec[1:] != mrec[:-1]) + 1
    area = np.sum((mrec[steps] - mrec[steps - 1]) * mpre[steps])
    return float(100.0 * area / max_threshold)


def lt_2cm(distances) -> float:
    """Percentage of distances strictly below 0.02 m; ``inf`` / ``NaN`` (missed) fail.

    Args:
        distances: (n,) metres, non-empty.
    """
    d = _distances(distances)
    return float(100.0 * np.mean(d < LT_2CM_THRESHOLD))


def accuracy_curve(
    distances, max_threshold: float = AUC_MAX_THRESHOLD, num: int = 101
) -> tuple[np.ndarray, np.ndarray]:
    """Accuracy against threshold, for plots.

    Args:
        distances: (n,) metres; ``inf`` / ``NaN`` = missed. Must be non-empty.
        max_threshold: metres, > 0: the curve spans thresholds 0..max_threshold.
        num: number of thresholds, >= 2.

    Returns:
        thresholds: (num,) metres, evenly spaced from 0 to ``max_threshold``.
        accuracy: (num,) percent of distances <= each threshold (over all n).
    """
    if not max_threshold > 0:
        raise ValueError(f"max_threshold must be > 0, got {max_threshold}")
    if num < 2:
        raise ValueError(f"num must be >= 2, got {num}")
    d = np.sort(_distances(distances))
    thresholds = np.linspace(0.0, max_threshold, num)
    accuracy = 100.0 * np.searchsorted(d, thresholds, side="right") / d.size
    return thresholds, accuracy


# --------------------------------------------------------------------------------------------
# Rotation


def random_rotation_control(
    t_est, R_gt, t_gt, points, rng: np.random.Generator
) -> tuple[float, float]:
    """(ADD, ADD-S) in metres of a uniformly random rotation at the estimated translation
    ``t_est`` (3,), against the GT pose R_gt (3, 3), t_gt (3,) with model points (N, 3): what
    an estimator that gets only the translation right would score. Draws one rotation from
    ``rng`` (scipy's uniform rotations)."""
    from scipy.spatial.transform import Rotation

    R = Rotation.random(random_state=rng).as_matrix()
    return add(R, t_est, R_gt, t_gt, points), add_s(R, t_est, R_gt, t_gt, points)


def rotation_error_deg(R_est, R_gt) -> float:
    """Geodesic angle in degrees between two rotations (3, 3): the angle of R_est^T R_gt,
    0..180, with no symmetry taken into account."""
    R_est = _array(R_est, "R_est", (3, 3))
    R_gt = _array(R_gt, "R_gt", (3, 3))
    cos = (np.trace(R_est.T @ R_gt) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


# --------------------------------------------------------------------------------------------
# Per-class summary


@dataclass(frozen=True)
class PoseRecord:
    """The distances of one GT object instance.

    Attributes:
        class_id: 1-based class id.
        add: ADD in metres, ``inf`` when the object was missed.
        add_s: ADD-S in metres, ``inf`` when the object was missed.
        frame: the frame's name ("" when not known).
        rotation_deg: :func:`rotation_error_deg` of the estimate, ``inf`` when missed,
            ``nan`` when not measured.
        control_add, control_add_s: ADD and ADD-S in metres of the random-rotation control
            (:func:`random_rotation_control`), ``inf`` when missed, ``nan`` when not measured.
    """

    class_id: int
    add: float
    add_s: float
    frame: str = ""
    rotation_deg: float = float("nan")
    control_add: float = float("nan")
    control_add_s: float = float("nan")


def _scores(records: Sequence[PoseRecord], symmetric_ids: Collection[int]) -> dict:
    def column(name: str) -> np.ndarray:
        return np.array([getattr(r, name) for r in records], dtype=np.float64)

    adds, adis = column("add"), column("add_s")
    symmetric = np.array([r.class_id in symmetric_ids for r in records], dtype=bool)
    add_or_s = np.where(symmetric, adis, adds)
    rotation = column("rotation_deg")[~symmetric]
    rotation = np.minimum(rotation[~np.isnan(rotation)], 180.0)  # a missed object: the worst
    c_add, c_adis = column("control_add"), column("control_add_s")
    measured = not np.isnan(c_adis).any()
    return {
        "n": len(records),
        "add_auc": auc(adds),
        "add_s_auc": auc(adis),
        "add_or_s_auc": auc(add_or_s),
        "add_s_lt_2cm": lt_2cm(adis),
        # the classes outside symmetric_ids (None where there are none, or not measured)
        "n_asymmetric": int((~symmetric).sum()),
        "add_auc_asymmetric": auc(adds[~symmetric]) if (~symmetric).any() else None,
        "rotation_median_deg": float(np.median(rotation)) if len(rotation) else None,
        "rotation_lt_45deg": float(np.mean(rotation < 45.0) * 100) if len(rotation) else None,
        "control_add_s_auc": auc(c_adis) if measured else None,
        "control_add_or_s_auc": auc(np.where(symmetric, c_adis, c_add)) if measured else None,
    }


def summarize(
    records: Iterable[PoseRecord],
    symmetric_ids: Collection[int],
    class_names: Sequence[str] | None = None,
) -> dict[str, dict]:
    """Per-class and overall pose scores, the layout of ``metrics.json``.

    Args:
        records: one :class:`PoseRecord` per GT object instance (non-empty).
        symmetric_ids: 1-based ids scored with ADD-S in ``add_or_s_auc`` (e.g.
            ``symmetric_class_list("posecnn").class_ids``); ADD is used for the others.
        class_names: names of class ids 1..len(class_names); ``None``: the YCB-Video registry.

    Returns:
        ``{name: entry}`` for every class present, in class-id order, then ``"ALL"`` (every
        instance pooled into one curve) and ``"MEAN"`` (the mean over the classes of each
        score). Each entry is ``{"n": int, "add_auc": %, "add_s_auc": %, "add_or_s_auc": %,
        "add_s_lt_2cm": %}``; ``n`` is the number of instances (for ``"MEAN"`` too: the
        number of classes is ``len(summary) - 2``). Each entry also has, over its instances
        of the classes outside ``symmetric_ids`` (``n_asymmetric`` of them), their pooled
        ``add_auc_asymmetric``, the median rotation error ``rotation_median_deg`` and the
        share within 45 degrees ``rotation_lt_45deg`` (%), and over all its instances the
        random-rotation control's ``control_add_s_auc`` and ``control_add_or_s_auc``; each
        of these is None where it has no instance or the records did not measure it (for
        ``"MEAN"``: the mean over the classes that have it).
    """
    records = list(records)
    if not records:
        raise ValueError("records is empty: a score of no instances is undefined")
    by_class: dict[int, list[PoseRecord]] = {}
    for r in records:
        by_class.setdefault(int(r.class_id), []).append(r)

    def name_of(cid: int) -> str:
        if class_names is None:
            return class_name(cid)
        if not 1 <= cid <= len(class_names):
            raise ValueError(f"class id {cid} is outside 1..{len(class_names)} of class_names")
        return class_names[cid - 1]

    summary: dict[str, dict] = {}
    for cid in sorted(by_class):
        name = name_of(cid)
        if name in (ALL_KEY, MEAN_KEY) or name in summary:
            raise ValueError(f"class name {name!r} is reserved or repeated")
        summary[name] = _scores(by_class[cid], symmetric_ids)
    per_class = list(summary.values())
    summary[ALL_KEY] = _scores(records, symmetric_ids)
    mean: dict = {"n": len(records)}
    for key in _METRIC_KEYS:
        mean[key] = float(np.mean([entry[key] for entry in per_class]))
    mean["n_asymmetric"] = summary[ALL_KEY]["n_asymmetric"]
    for key in _EXTRA_KEYS:
        values = [entry[key] for entry in per_class if entry[key] is not None]
        mean[key] = float(np.mean(values)) if values else None
    summary[MEAN_KEY] = mean
    return summary


FEW_INSTANCES = 10
"""Classes with fewer instances get their per-class scores printed in parentheses: with n
instances an AUC moves in steps of up to 100/n points, so it is a sign, not a figure."""

FEW_NOTE = (
    f"(x): fewer than {FEW_INSTANCES} instances; the scores move in steps of up to 100/n "
    "points and are shown, not reported."
)


def score_cell(value: float, n: int) -> str:
    """A per-class score (percent) for a table: one decimal, in parentheses when the class
    has fewer than :data:`FEW_INSTANCES` instances."""
    text = f"{value:.1f}"
    return text if n >= FEW_INSTANCES else f"({text})"


def _optional_cell(value, n: int) -> str:
    return "-" if value is None else score_cell(float(value), n)


def format_rotation_table(summary: Mapping[str, Mapping]) -> str:
    """A Markdown table of what ADD-S forgives: per class and pooled, ADD AUC, the median
    rotation error (degrees) and the share within 45 degrees (%) over the classes outside the
    symmetric list ("-" for a symmetric class), and the random-rotation control's ADD-S and
    ADD(-S) AUC (a random rotation at the estimated translation: an estimate that is no
    better than it has learnt only the translation). Rows as :func:`format_table`; a summary
    without rotation figures (older ``metrics.json``) gives "-" cells."""
    names = [k for k in summary if k not in (ALL_KEY, MEAN_KEY)]
    totals = [k for k in (ALL_KEY, MEAN_KEY) if k in summary]
    lines = [
        "| object | ADD AUC | rotation error, median (deg) | within 45 deg | "
        "control ADD-S AUC | control ADD(-S) AUC | n |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for name in names + totals:
        e = summary[name]
        n = int(e["n"])
        rot = e.get("rotation_median_deg")
        cells = [
            _optional_cell(e.get("add_auc_asymmetric"), n),
            "-" if rot is None else (f"{rot:.0f}" if n >= FEW_INSTANCES else f"({rot:.0f})"),
            _optional_cell(e.get("rotation_lt_45deg"), n),
            _optional_cell(e.get("control_add_s_auc"), n),
            _optional_cell(e.get("control_add_or_s_auc"), n),
        ]
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {n} |")
    return "\n".join(lines) + "\n"


def format_table(summary: Mapping[str, Mapping]) -> str:
    """A Markdown table in the layout of DenseFusion's YCB-Video table.

    Rows: the classes in the summary's order (class-id order from :func:`summarize`), then
    ``ALL`` and ``MEAN`` when present. Columns: ADD-S AUC, ADD(-S) AUC, <2cm (percent, one
    decimal) and n. A row of fewer than :data:`FEW_INSTANCES` instances (a class, or ALL and
    MEAN of a small evaluation) has its scores in parentheses, and :data:`FEW_NOTE` follows
    the table.
    """
    names = [k for k in summary if k not in (ALL_KEY, MEAN_KEY)]
    totals = [k for k in (ALL_KEY, MEAN_KEY) if k in summary]
    lines = [
        "| object | ADD-S AUC | ADD(-S) AUC | <2cm | n |",
        "|---|---:|---:|---:|---:|",
    ]
    for name in names + totals:
        e = summary[name]
        cells = (
            score_cell(e[k], int(e["n"])) for k in ("add_s_auc", "add_or_s_auc", "add_s_lt_2cm")
        )
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {int(e['n'])} |")
    if any(summary[k]["n"] < FEW_INSTANCES for k in names + totals):
        lines += ["", FEW_NOTE]
    return "\n".join(lines) + "\n"
