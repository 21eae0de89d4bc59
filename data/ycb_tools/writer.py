"""Write frames in the YCB-Video layout, so that :class:`ycb_tools.reader.YCBVideo` reads them back
with identical arrays.

Each file is written to a temporary name in the same folder and renamed into place; the
``-meta.mat`` is renamed last, so a frame whose meta exists is complete.

Conventions: metres in memory; depth stored as uint16 = round(depth * factor_depth); class ids
1-based; poses (3, 4) [R | t] object-to-camera.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
import scipy.io

from ycb_tools import registry
from ycb_tools.camera import project
from ycb_tools.errors import YCBFormatError
from ycb_tools.files import write_bytes_atomic
from ycb_tools.frame import Frame
from ycb_tools.reader import normalize_frame_name


def encode_png(image: np.ndarray, path: Path) -> bytes:
    """The PNG bytes of an (H, W) or (H, W, 3) image (uint8 or uint16, as OpenCV stores it);
    ``path`` names the file in the error."""
    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise YCBFormatError(path, f"OpenCV could not encode a {image.dtype} {image.shape} PNG")
    return buf.tobytes()


def encode_depth(depth: np.ndarray, factor: float, path: Path) -> np.ndarray:
    """(H, W) metres -> uint16 PNG values; raises if a value does not fit."""
    depth = np.asarray(depth)
    if not np.all(np.isfinite(depth)) or depth.min() < 0:
        raise YCBFormatError(path, "depth has NaN, inf or negative values")
    scaled = np.rint(depth.astype(np.float64) * factor)
    if scaled.max() > np.iinfo(np.uint16).max:
        raise YCBFormatError(
            path, f"depth up to {depth.max():.3f} m does not fit 16 bits at factor {factor:g}"
        )
    return scaled.astype(np.uint16)


_MAT_HEADER = b"MATLAB 5.0 MAT-file, written by ycb_tools".ljust(116, b" ")


def encode_meta(meta: dict) -> bytes:
    """MATLAB 5 bytes of a meta dict. scipy stamps the header with the time of writing; it is
    replaced by a fixed text so that the same frame always gives the same bytes."""
    buf = io.BytesIO()
    scipy.io.savemat(buf, meta, do_compression=True)
    return _MAT_HEADER + buf.getvalue()[len(_MAT_HEADER) :]


def frame_meta(frame: Frame) -> dict:
    """The ``-meta.mat`` content of a frame."""
    ids = list(frame.poses)
    poses = np.stack([frame.poses[c] for c in ids], axis=2).astype(np.float64)
    if frame.centers:
        center = np.stack([frame.centers[c] for c in ids]).astype(np.float64)
    else:
        center = project(poses[:, 3, :].T, frame.K)
    meta = {
        "poses": poses,
        "cls_indexes": np.asarray(ids, dtype=np.float64).reshape(-1, 1),
        "intrinsic_matrix": np.asarray(frame.K, dtype=np.float64),
        "factor_depth": np.array([[frame.depth_factor]], dtype=np.float64),
        "center": center,
    }
    if frame.camera_pose is not None:
        meta["rotation_translation_matrix"] = np.asarray(frame.camera_pose, dtype=np.float64)
    return meta


def write_frame(
    root: str | Path, frame: Frame, class_names: Sequence[str] = registry.CLASS_NAMES
) -> Path:
    """Write ``frame`` under ``root`` at ``frame.name`` (e.g. ``data/0000/000001``).

    Writes ``-color.png`` (RGB), ``-depth.png`` (uint16), ``-label.png`` (uint8),
    ``-box.txt`` (when ``frame.boxes`` is not None) and ``-meta.mat`` (last).

    Returns:
        The frame's path prefix.
    """
    prefix = Path(root) / normalize_frame_name(frame.name)
    h, w = frame.depth.shape[:2]
    if frame.rgb.shape != (h, w, 3) or frame.rgb.dtype != np.uint8:
        raise YCBFormatError(prefix, f"rgb must be ({h}, {w}, 3) uint8, got {frame.rgb.shape}")
    if frame.label.shape != (h, w):
        raise YCBFormatError(prefix, f"label must be ({h}, {w}), got {frame.label.shape}")
    if not frame.poses:
        raise YCBFormatError(prefix, "frame has no object poses")
    bad_ids = [c for c in frame.poses if not 1 <= c <= len(class_names)]
    if bad_ids:
        raise YCBFormatError(prefix, f"class ids {bad_ids} are outside 1..{len(class_names)}")
    try:
        prefix.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise YCBFormatError(prefix.parent, f"cannot create folder ({e.strerror or e})") from None

    files: list[tuple[Path, bytes]] = []
    color_path = Path(f"{prefix}-color.png")
    files.append((color_path, encode_png(cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR), color_path)))
    depth_path = Path(f"{prefix}-depth.png")
    depth = encode_depth(frame.depth, frame.depth_factor, depth_path)
    files.append((depth_path, encode_png(depth, depth_path)))
    label_path = Path(f"{prefix}-label.png")
    files.append((label_path, encode_png(frame.label.astype(np.uint8), label_path)))
    if frame.boxes is not None:
        lines = [
            f"{class_names[c - 1]} {' '.join(f'{v:.2f}' for v in box)}\n"
            for c, box in frame.boxes.items()
        ]
        files.append((Path(f"{prefix}-box.txt"), "".join(lines).encode()))
    files.append((Path(f"{prefix}-meta.mat"), encode_meta(frame_meta(frame))))
    try:
        for path, data in files:
            write_bytes_atomic(path, data)
    except OSError as e:
        raise YCBFormatError(prefix, f"cannot write frame ({e.strerror or e})") from None
    return prefix
