"""Export of pose estimates in the BOP19 results format (``bop_toolkit``'s CSV), for the BOP
``ycbv`` dataset.

Conventions:
- In memory: metres, YCB-Video model frame, pose x_cam = R x_model + t (column vectors).
- BOP ycbv: millimetres and re-centred models, ``x_bop_mm = 1000 x_ycbv_m + T`` with a
  per-object translation T (no rotation), T = minus the bounding-box centre of the YCB-Video
  model points in mm. A pose becomes ``R_bop = R``, ``t_bop_mm = 1000 t - R @ T``, so that
  ``R x_bop_mm + t_bop_mm = 1000 (R x + t)``.
- BOP object ids are the YCB-Video class ids (1..21).
- Scene and image ids come from the frame name: ``data/NNNN/FFFFFF`` -> scene NNNN, image
  FFFFFF (BOP's ycbv test scenes are videos 48..59, image ids the frame numbers);
  ``data_syn/FFFFFF`` -> scene 0, image FFFFFF (a choice of ours: synthetic frames are in no
  BOP test split; scene 0 collides with real video 0000, so :func:`image_ids` refuses a set of
  frames that maps two frames to one id); any other ``.../NNNN/FFFFFF`` with two numeric parts
  -> (NNNN, FFFFFF).
- CSV: header ``scene_id,im_id,obj_id,score,R,t,time``; R as 9 row-major values and t (mm) as
  3 values, space-separated; time in seconds for the whole image, -1 when unknown.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ycb_tools.reader import normalize_frame_name

BOP_CSV_HEADER = "scene_id,im_id,obj_id,score,R,t,time"
SYNTHETIC_SCENE_ID = 0
"""Scene id given to ``data_syn/`` frames (module docstring)."""


def _vector3(x: Any, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be a finite (3,) vector, got shape {np.shape(x)}")
    return a


def _rotation(R: Any) -> np.ndarray:
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise ValueError(f"R must be a finite (3, 3) matrix, got shape {R.shape}")
    return R


def bop_translation_mm(model_points: Any) -> np.ndarray:
    """T of one object: minus the bounding-box centre of its YCB-Video model points.

    Args:
        model_points: (P, 3) metres, YCB-Video model frame (``models/NAME/points.xyz``).

    Returns:
        (3,) float64 millimetres, so that ``x_bop_mm = 1000 x + T``.
    """
    p = np.asarray(model_points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0:
        raise ValueError(f"model_points must have shape (P, 3), P >= 1, got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError("model_points contains non-finite values")
    centre = 0.5 * (p.min(axis=0) + p.max(axis=0))
    return -1000.0 * centre


def to_bop_pose(R: Any, t: Any, T_mm: Any) -> tuple[np.ndarray, np.ndarray]:
    """A YCB-Video pose in the BOP ycbv model frame.

    Args:
        R: (3, 3) rotation; t: (3,) metres; T_mm: (3,) the object's :func:`bop_translation_mm`.

    Returns:
        (R (3, 3), t_bop (3,) millimetres) with ``t_bop = 1000 t - R @ T_mm``.
    """
    R = _rotation(R)
    t = _vector3(t, "t")
    T = _vector3(T_mm, "T_mm")
    return R.copy(), 1000.0 * t - R @ T


def image_id(frame_name: str) -> tuple[int, int]:
    """(scene_id, im_id) of a frame name (module docstring), e.g. ``"data/0048/000001"`` or
    ``"0048/000001"`` -> (48, 1), ``"data_syn/000123"`` -> (0, 123).

    Raises:
        ValueError: a name without a numeric frame part.
    """
    name = normalize_frame_name(frame_name)
    parts = name.split("/")
    if len(parts) == 2 and parts[0] == "data_syn" and parts[1].isdigit():
        return SYNTHETIC_SCENE_ID, int(parts[1])
    if len(parts) >= 2 and parts[-2].isdigit() and parts[-1].isdigit():
        return int(parts[-2]), int(parts[-1])
    raise ValueError(
        f"frame {frame_name!r} has no BOP scene/image id (expected data/NNNN/FFFFFF or "
        "data_syn/FFFFFF)"
    )


def image_ids(frame_names: Iterable[str]) -> dict[str, tuple[int, int]]:
    """:func:`image_id` of each frame; ValueError when two frames share an id."""
    ids: dict[str, tuple[int, int]] = {}
    seen: dict[tuple[int, int], str] = {}
    for name in frame_names:
        key = image_id(name)
        if key in seen and seen[key] != normalize_frame_name(name):
            raise ValueError(
                f"frames {seen[key]} and {name} both map to BOP scene {key[0]}, image {key[1]}"
            )
        seen[key] = normalize_frame_name(name)
        ids[name] = key
    return ids


@dataclass(frozen=True)
class BOPRow:
    """One estimate in BOP units.

    Attributes:
        scene_id, im_id, obj_id: BOP ids (obj_id = the 1-based YCB-Video class id).
        score: the estimate's confidence.
        R: (3, 3) rotation; t: (3,) millimetres, BOP model frame.
        time: seconds for the image, -1 when unknown.
    """

    scene_id: int
    im_id: int
    obj_id: int
    score: float
    R: np.ndarray
    t: np.ndarray
    time: float = -1.0


def bop_row(
    frame_name: str,
    obj_id: int,
    score: float,
    R: Any,
    t: Any,
    T_mm: Any,
    time: float = -1.0,
) -> BOPRow:
    """A :class:`BOPRow` from a YCB-Video estimate (R (3, 3), t (3,) metres) of frame
    ``frame_name``, converted with the object's T (mm, :func:`bop_translation_mm`)."""
    scene_id, im_id = image_id(frame_name)
    R_bop, t_bop = to_bop_pose(R, t, T_mm)
    return BOPRow(scene_id, im_id, int(obj_id), float(score), R_bop, t_bop, float(time))


def bop_rows(
    estimates: Mapping[str, Iterable[Any]],
    model_points: Callable[[int], np.ndarray],
    times: Mapping[str, float] | None = None,
) -> list[BOPRow]:
    """The BOP rows of many frames' estimates.

    Args:
        estimates: frame name -> its estimates, objects with ``class_id`` (1-based), ``R``
            (3, 3), ``t`` (3,) metres, ``confidence`` and ``estimated`` (such as
            ``densefusion_sym.estimator.ObjectPose``); those not estimated are left out.
        model_points: class id -> (P, 3) YCB-Video model points in metres (for T).
        times: frame name -> seconds for the image; absent frames get -1.

    Raises:
        ValueError: a frame name without BOP ids, or two frames with the same ids.
    """
    image_ids(estimates)
    times = times or {}
    translations: dict[int, np.ndarray] = {}
    rows = []
    for frame_name, found in estimates.items():
        for o in found:
            if not o.estimated:
                continue
            if o.class_id not in translations:
                translations[o.class_id] = bop_translation_mm(model_points(o.class_id))
            time = times.get(frame_name, -1.0)
            rows.append(
                bop_row(
                    frame_name, o.class_id, o.confidence, o.R, o.t, translations[o.class_id], time
                )
            )
    return rows


def _numbers(values: np.ndarray) -> str:
    return " ".join(repr(float(v)) for v in np.asarray(values, dtype=np.float64).reshape(-1))


def format_bop_csv(rows: Sequence[BOPRow]) -> str:
    """The BOP19 CSV text of ``rows`` (header first, one line per row, sorted by scene, image,
    object and descending score)."""
    lines = [BOP_CSV_HEADER]
    for r in sorted(rows, key=lambda r: (r.scene_id, r.im_id, r.obj_id, -r.score)):
        if not (np.isfinite(r.score) and np.isfinite(r.time)):
            raise ValueError(f"score and time must be finite, got {r.score}, {r.time}")
        R = _rotation(r.R)
        t = _vector3(r.t, "t")
        time = -1 if r.time < 0 else r.time
        lines.append(
            f"{r.scene_id},{r.im_id},{r.obj_id},{r.score!r},{_numbers(R)},{_numbers(t)},{time!r}"
        )
    return "\n".join(lines) + "\n"
