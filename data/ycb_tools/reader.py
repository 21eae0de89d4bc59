"""Read YCB-Video in its own layout.

Layout (relative to the root): ``data/NNNN/FFFFFF-{color,depth,label}.png``, ``-meta.mat``,
``-box.txt`` (real frames), ``data_syn/FFFFFF-*`` (synthetic: RGBA colour, float 1xK
``cls_indexes``, no ``-box.txt`` nor ``rotation_translation_matrix``), ``models/NAME/points.xyz``,
``image_sets/*.txt``; DenseFusion's list files name frames as ``data/0000/000001``.

Conventions: metres (depth = PNG value / ``factor_depth`` of the frame's meta); class ids
1-based; intrinsics from each frame's meta. Every problem raises :class:`YCBFormatError` naming
the file; nothing is skipped silently.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from functools import cached_property
from pathlib import Path
from typing import overload

import cv2
import numpy as np
import scipy.io

from ycb_tools import registry
from ycb_tools.camera import check_intrinsics, implausible_depth
from ycb_tools.errors import YCBFormatError
from ycb_tools.frame import Frame

logger = logging.getLogger(__name__)

SUFFIXES = ("-color.png", "-depth.png", "-label.png", "-meta.mat")
BOX_SUFFIX = "-box.txt"
META_KEYS = (
    "poses",
    "cls_indexes",
    "intrinsic_matrix",
    "factor_depth",
    "center",
    "rotation_translation_matrix",
)
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_GRAY_ALPHA = 4
"""IHDR colour type of a grayscale + alpha PNG (OpenCV decodes it as 4 channels)."""
ROTATION_TOLERANCE = 1e-3
"""Largest |R^T R - I| entry accepted for a pose rotation (float32 files reach ~1e-6)."""


def normalize_frame_name(name: str) -> str:
    """``"0048/000001"`` -> ``"data/0048/000001"``; names under ``data/`` or ``data_syn/`` and
    any other relative prefix are kept. Leading ``./``, trailing suffixes and spaces are removed."""
    name = name.strip().replace("\\", "/")
    while name.startswith("./"):
        name = name[2:]
    for suffix in (*SUFFIXES, BOX_SUFFIX):
        if name.endswith(suffix):
            name = name[: -len(suffix)]
    parts = name.split("/")
    if len(parts) == 2 and parts[0].isdigit():
        return "data/" + name
    return name


def read_list(path: str | Path) -> list[str]:
    """Frame names of a list file (image_sets or DenseFusion style), normalised; blank lines and
    ``#`` comments are ignored."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise YCBFormatError(path, f"cannot read list file ({e.strerror or e})") from None
    names = [line.split("#", 1)[0].strip() for line in text.splitlines()]
    names = [normalize_frame_name(n) for n in names if n]
    if not names:
        raise YCBFormatError(path, "list file names no frames")
    return names


@overload
def read_png(path: Path, problems: None = None) -> np.ndarray: ...
@overload
def read_png(path: Path, problems: list[str]) -> np.ndarray | None: ...
def read_png(path: Path, problems: list[str] | None = None) -> np.ndarray | None:
    """Decode a PNG exactly as stored (no colour conversion): (H, W) or (H, W, C), its own
    dtype. Raises, or with ``problems`` given appends the problem and returns None."""
    problem = None
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        problem = "file is missing"
    except OSError as e:
        problem = f"cannot read file ({e.strerror or e})"
    else:
        if not data.startswith(_PNG_SIGNATURE):
            problem = "not a PNG file"
        elif b"IEND" not in data[-16:]:
            problem = "truncated PNG (no IEND chunk)"
        else:
            image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
            if image is None:
                problem = "unreadable PNG (decoder failed)"
            else:
                return image
    if problems is None:
        raise YCBFormatError(path, problem)
    problems.append(f"{path}: {problem}")
    return None


def _png_color_type(path: Path) -> int | None:
    """The IHDR colour type of a PNG file (0 gray, 2 RGB, 3 palette, 4 gray + alpha, 6 RGBA),
    or None for another or unreadable file."""
    try:
        with open(path, "rb") as f:
            head = f.read(26)
    except OSError:
        return None
    if len(head) < 26 or not head.startswith(_PNG_SIGNATURE) or head[12:16] != b"IHDR":
        return None
    return head[25]


def _color_problem(image: np.ndarray, path: Path) -> str | None:
    """Why a decoded image (as OpenCV returns it) is not a colour image, or None: it must be
    8-bit with 3 (BGR) or 4 (BGRA) channels; grayscale, with or without alpha, is refused."""
    channels = 1 if image.ndim == 2 else image.shape[2]
    if channels == 4 and _png_color_type(path) == _PNG_GRAY_ALPHA:
        channels = 2
    if channels in (3, 4) and image.dtype == np.uint8:
        return None
    kinds = {1: " channel (grayscale)", 2: " channels (grayscale + alpha)"}
    kind = kinds.get(channels, " channels")
    return f"colour image must be 8-bit RGB or RGBA, got {channels}{kind} of {image.dtype}"


def _to_rgb(image: np.ndarray) -> np.ndarray:
    """(H, W, 3) RGB of an OpenCV BGR or BGRA image (alpha dropped)."""
    code = cv2.COLOR_BGRA2RGB if image.shape[2] == 4 else cv2.COLOR_BGR2RGB
    return cv2.cvtColor(image, code)


def read_color(path: str | Path) -> np.ndarray:
    """A colour image (PNG, or anything OpenCV reads) as (H, W, 3) uint8 RGB.

    RGBA images are converted by dropping the alpha channel. Grayscale images (one channel, or
    grayscale + alpha) are refused rather than replicated: the networks were trained on colour.

    Raises:
        YCBFormatError: missing, unreadable, grayscale, or not 8-bit with 3 or 4 channels.
    """
    path = Path(path)
    image: np.ndarray | None
    if path.suffix.lower() == ".png":
        image = read_png(path)
    else:
        if not path.is_file():
            raise YCBFormatError(path, "file is missing")
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if image is None:
            raise YCBFormatError(path, "cannot decode the image")
    problem = _color_problem(image, path)
    if problem:
        raise YCBFormatError(path, problem)
    return _to_rgb(image)


def read_depth(path: str | Path, depth_scale: float) -> np.ndarray:
    """A 16-bit single-channel depth PNG as (H, W) float32 metres (value / ``depth_scale``).

    Raises:
        YCBFormatError: unreadable, not single-channel, not 16-bit, 0 everywhere, or a median
            valid depth outside ``camera.PLAUSIBLE_DEPTH`` (a wrong ``depth_scale``).
        ValueError: ``depth_scale`` not a positive number.
    """
    if not 0 < depth_scale < np.inf:
        raise ValueError(f"depth scale must be > 0 (units per metre), got {depth_scale}")
    path = Path(path)
    raw = read_png(path)
    if raw.ndim != 2:
        raise YCBFormatError(path, f"depth must be a single-channel image, got {raw.shape}")
    if raw.dtype != np.uint16:
        raise YCBFormatError(path, f"depth must be 16-bit, got {raw.dtype}")
    if not raw.any():
        raise YCBFormatError(path, "depth is 0 everywhere (no valid pixel)")
    depth = raw.astype(np.float32) / float(depth_scale)
    problem = implausible_depth(depth)
    if problem:
        raise YCBFormatError(
            path,
            f"{problem} at depth scale {depth_scale:g} (units per metre): is the depth scale "
            "right? (1000 for millimetres, 10000 for YCB-Video)",
        )
    return depth


def read_mask(path: str | Path) -> np.ndarray:
    """A mask or label PNG as stored: (H, W) (the first channel of a colour PNG)."""
    path = Path(path)
    image = read_png(path)
    return image if image.ndim == 2 else image[..., 0]


def read_intrinsics(path: str | Path) -> np.ndarray:
    """(3, 3) intrinsics from a JSON file with ``"K"`` (3x3) or ``fx, fy, cx, cy``.

    Raises:
        YCBFormatError: missing or unparsable file, missing or non-numeric values, or a K that
            is not an invertible intrinsic matrix (fx, fy > 0, last row [0, 0, 1], finite).
    """
    import json

    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise YCBFormatError(path, "file is missing") from None
    except (OSError, ValueError) as e:
        raise YCBFormatError(path, f"not a JSON file ({type(e).__name__})") from None
    if not isinstance(data, dict):
        raise YCBFormatError(path, "intrinsics JSON must be an object")
    if "K" in data:
        try:
            K = np.asarray(data["K"], dtype=np.float64)
        except (TypeError, ValueError):
            raise YCBFormatError(path, "'K' must be a 3x3 array of numbers") from None
    else:
        missing = [k for k in ("fx", "fy", "cx", "cy") if k not in data]
        if missing:
            raise YCBFormatError(
                path, f"intrinsics need 'K' or fx, fy, cx, cy (missing {', '.join(missing)})"
            )
        try:
            fx, fy, cx, cy = (float(data[k]) for k in ("fx", "fy", "cx", "cy"))
        except (TypeError, ValueError):
            raise YCBFormatError(path, "fx, fy, cx and cy must be numbers") from None
        K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
    try:
        return check_intrinsics(K, "K")
    except ValueError as e:
        raise YCBFormatError(path, str(e)) from None


def read_points_xyz(path: str | Path) -> np.ndarray:
    """(P, 3) float64 model points (metres, model frame) of a ``points.xyz`` file.

    Raises:
        YCBFormatError: the file is missing, unreadable, empty, not three numbers per row,
            holds non-finite values, or looks like millimetres.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise YCBFormatError(path, "cannot read points file (file is missing)") from None
    except OSError as e:
        raise YCBFormatError(path, f"cannot read points file ({e.strerror or e})") from None
    except UnicodeDecodeError:
        raise YCBFormatError(path, "not a text file of 'x y z' rows") from None
    rows = [line.split() for line in text.splitlines() if line.strip()]
    if not rows:
        raise YCBFormatError(path, "no points (empty file)")
    for i, row in enumerate(rows):
        if len(row) != 3:
            raise YCBFormatError(path, f"line {i + 1}: expected 3 numbers 'x y z', got {row!r}")
    try:
        points = np.asarray(rows, dtype=np.float64)
    except ValueError as e:
        raise YCBFormatError(path, f"not numbers: {e}") from None
    if not np.isfinite(points).all():
        raise YCBFormatError(path, "non-finite coordinates")
    if np.abs(points).max() > 2.0:
        raise YCBFormatError(path, "model points exceed 2 m: are they in millimetres?")
    return points


def _meta_problems(meta: dict, path: Path, num_classes: int) -> tuple[dict, list[str]]:
    """Validate and normalise a loaded meta dict; return (clean values, problems)."""
    problems: list[str] = []
    clean: dict = {}

    def bad(msg: str) -> None:
        problems.append(f"{path}: {msg}")

    for key in ("poses", "cls_indexes", "intrinsic_matrix", "factor_depth"):
        if key not in meta:
            bad(f"meta has no '{key}'")
    if "cls_indexes" in meta:
        ids = np.asarray(meta["cls_indexes"]).reshape(-1)
        if ids.size and (not np.all(np.isfinite(ids)) or np.any(ids != np.round(ids))):
            bad(f"cls_indexes are not whole numbers: {ids.tolist()}")
        else:
            ids = ids.astype(np.int64)
            outside = sorted({int(i) for i in ids if not 1 <= i <= num_classes})
            if outside:
                bad(f"class ids {outside} are outside 1..{num_classes}")
            elif len(set(ids.tolist())) != len(ids):
                bad(f"cls_indexes repeat a class: {ids.tolist()}")
            else:
                clean["cls_indexes"] = ids
    if "poses" in meta:
        poses = np.asarray(meta["poses"], dtype=np.float64)
        if poses.shape == (3, 4):
            poses = poses[:, :, None]
        if poses.ndim != 3 or poses.shape[:2] != (3, 4):
            bad(f"poses must be 3x4xK, got shape {poses.shape}")
        elif not np.all(np.isfinite(poses)):
            bad("poses contain NaN or inf")
        else:
            clean["poses"] = poses
    if "poses" in clean and "cls_indexes" in clean:
        poses, ids = clean["poses"], clean["cls_indexes"]
        if poses.shape[2] != len(ids):
            bad(f"{poses.shape[2]} poses but {len(ids)} cls_indexes")
            del clean["poses"]
        else:
            for k, cid in enumerate(ids):
                R = poses[:, :3, k]
                err = np.abs(R.T @ R - np.eye(3)).max()
                if err > ROTATION_TOLERANCE or np.linalg.det(R) <= 0:
                    bad(
                        f"pose of class {cid} is not a rotation "
                        f"(max |R^T R - I| = {err:.3g}, det = {np.linalg.det(R):.3g})"
                    )
    if "intrinsic_matrix" in meta:
        try:
            clean["K"] = check_intrinsics(meta["intrinsic_matrix"], "intrinsic_matrix")
        except ValueError as e:
            bad(str(e))
    if "factor_depth" in meta:
        factor = np.asarray(meta["factor_depth"], dtype=np.float64).reshape(-1)
        if factor.size != 1 or not np.isfinite(factor[0]) or factor[0] <= 0:
            bad(f"factor_depth must be one positive number, got {factor.tolist()}")
        else:
            clean["factor_depth"] = float(factor[0])
    if "center" in meta and "cls_indexes" in clean:
        center = np.asarray(meta["center"], dtype=np.float64)
        if center.shape != (len(clean["cls_indexes"]), 2):
            bad(f"center must be Kx2 with K={len(clean['cls_indexes'])}, got {center.shape}")
        else:
            clean["center"] = center
    if "rotation_translation_matrix" in meta:
        rt = np.asarray(meta["rotation_translation_matrix"], dtype=np.float64)
        if rt.shape != (3, 4):
            bad(f"rotation_translation_matrix must be 3x4, got {rt.shape}")
        else:
            clean["camera_pose"] = rt
    return clean, problems


def _read_meta(path: Path, num_classes: int, problems: list[str]) -> dict | None:
    try:
        meta = scipy.io.loadmat(str(path), variable_names=list(META_KEYS))
    except FileNotFoundError:
        problems.append(f"{path}: file is missing")
        return None
    except Exception as e:  # scipy raises several types for corrupt files
        problems.append(f"{path}: unreadable MATLAB file ({type(e).__name__}: {e})")
        return None
    clean, meta_problems = _meta_problems(meta, path, num_classes)
    problems.extend(meta_problems)
    return clean


def _read_boxes(path: Path, names: Sequence[str], problems: list[str]) -> dict | None:
    if not path.exists():
        return None
    boxes = {}
    try:
        lines = path.read_text().splitlines()
    except OSError as e:
        problems.append(f"{path}: cannot read file ({e.strerror or e})")
        return None
    for n, line in enumerate(lines, 1):
        fields = line.split()
        if not fields:
            continue
        try:
            if len(fields) != 5:
                raise ValueError
            coords = tuple(float(v) for v in fields[1:])
        except ValueError:
            problems.append(f"{path}: line {n} is not 'name x1 y1 x2 y2': {line!r}")
            continue
        if fields[0] not in names:
            problems.append(f"{path}: line {n} names unknown class {fields[0]!r}")
            continue
        boxes[names.index(fields[0]) + 1] = coords
    return boxes


def _depth_problem(raw: np.ndarray, factor: float) -> str | None:
    """Why a frame's (H, W) uint16 depth cannot be right at its meta's ``factor_depth``: no
    valid pixel, or implausible metres (the median is taken on every 4th row and column)."""
    if not raw.any():
        return "depth is 0 everywhere (no valid pixel)"
    sample = raw[::4, ::4]
    if not sample.any():
        sample = raw
    problem = implausible_depth(sample.astype(np.float32) / np.float32(factor))
    return f"{problem} at factor_depth {factor:g} of the meta" if problem else None


def load_frame(
    root: Path, name: str, class_names: Sequence[str] = registry.CLASS_NAMES
) -> tuple[Frame | None, list[str]]:
    """Read one frame and collect every problem found (each as ``"FILE: problem"``).

    Returns (frame, []) on success, (None, problems) otherwise. :meth:`YCBVideo.frame` raises
    on the first problem; ``ycb-tools check`` reports them all.
    """
    name = normalize_frame_name(name)
    prefix = Path(root) / name
    problems: list[str] = []
    num_classes = len(class_names)
    paths = {s: Path(f"{prefix}{s}") for s in SUFFIXES}

    color = read_png(paths["-color.png"], problems)
    if color is not None:
        problem = _color_problem(color, paths["-color.png"])
        if problem:
            problems.append(f"{paths['-color.png']}: {problem}")
            color = None
        else:
            color = _to_rgb(color)
    depth_raw = read_png(paths["-depth.png"], problems)
    if depth_raw is not None and (depth_raw.ndim != 2 or depth_raw.dtype != np.uint16):
        problems.append(
            f"{paths['-depth.png']}: depth must be a single-channel 16-bit PNG, got "
            f"shape {depth_raw.shape} of {depth_raw.dtype}"
        )
        depth_raw = None
    label = read_png(paths["-label.png"], problems)
    if label is not None and (label.ndim != 2 or label.dtype not in (np.uint8, np.uint16)):
        problems.append(
            f"{paths['-label.png']}: label must be a single-channel integer PNG, got "
            f"shape {label.shape} of {label.dtype}"
        )
        label = None
    meta = _read_meta(paths["-meta.mat"], num_classes, problems)
    boxes = _read_boxes(Path(f"{prefix}{BOX_SUFFIX}"), class_names, problems)
    if depth_raw is not None and meta is not None and "factor_depth" in meta:
        problem = _depth_problem(depth_raw, meta["factor_depth"])
        if problem:
            problems.append(f"{paths['-depth.png']}: {problem}")

    images = {"colour": color, "depth": depth_raw, "label": label}
    sizes = {k: v.shape[:2] for k, v in images.items() if v is not None}
    if len(set(sizes.values())) > 1:
        problems.append(f"{prefix}: images of different sizes: {sizes}")
    if label is not None:
        ids = np.flatnonzero(np.bincount(label.ravel()))  # much faster than np.unique
        outside = [int(i) for i in ids if not 0 <= i <= num_classes]
        if outside:
            problems.append(f"{paths['-label.png']}: class ids {outside} outside 1..{num_classes}")
        elif meta is not None and "cls_indexes" in meta:
            unposed = sorted(set(ids.tolist()) - {0} - set(meta["cls_indexes"].tolist()))
            if unposed:
                problems.append(
                    f"{paths['-label.png']}: classes {unposed} are labelled but have no pose "
                    "in the meta"
                )
    if problems:
        return None, problems
    # each read above that gave None added a problem
    assert color is not None and depth_raw is not None and label is not None and meta is not None

    ids = meta["cls_indexes"]
    poses = {int(c): meta["poses"][:, :, k].copy() for k, c in enumerate(ids)}
    centers = {}
    if "center" in meta:
        centers = {int(c): meta["center"][k].copy() for k, c in enumerate(ids)}
    frame = Frame(
        name=name,
        rgb=color,
        depth=(depth_raw.astype(np.float32) / np.float32(meta["factor_depth"])),
        label=label.astype(np.uint8),
        K=meta["K"],
        poses=poses,
        depth_factor=meta["factor_depth"],
        centers=centers,
        camera_pose=meta.get("camera_pose"),
        boxes=boxes,
    )
    return frame, []


def frame_exists(root: Path, name: str) -> bool:
    """Whether any file of the frame exists."""
    prefix = Path(root) / normalize_frame_name(name)
    return any(Path(f"{prefix}{s}").exists() for s in SUFFIXES)


class YCBVideo:
    """A YCB-Video root (real, synthetic, or written by this package).

    Args:
        root: folder holding ``data/``, ``data_syn/``, ``models/``, ``image_sets/``.

    The class names come from ``image_sets/classes.txt`` when the root has it (so a dataset of
    one's own objects works), else from the registry's 21 YCB-Video classes.
    """

    def __init__(self, root: str | Path):
        self.root = Path(root)
        if not self.root.is_dir():
            raise YCBFormatError(self.root, "dataset root is not a folder")
        self._points: dict[int, np.ndarray] = {}

    @cached_property
    def class_names(self) -> tuple[str, ...]:
        path = self.root / "image_sets" / "classes.txt"
        if not path.exists():
            return registry.CLASS_NAMES
        names = tuple(line.strip() for line in path.read_text().splitlines() if line.strip())
        if not names:
            raise YCBFormatError(path, "no class names")
        return names

    @property
    def num_classes(self) -> int:
        return len(self.class_names)

    def frame(self, name: str) -> Frame:
        """Read one frame, e.g. ``"0048/000001"``, ``"data/0048/000001"``, ``"data_syn/000000"``.

        Raises:
            YCBFormatError: on the first problem, naming the file.
        """
        if not frame_exists(self.root, name):
            raise YCBFormatError(
                self.root / normalize_frame_name(name),
                "no such frame (none of its -color.png, -depth.png, -label.png, -meta.mat "
                "files exists)",
            )
        frame, problems = load_frame(self.root, name, self.class_names)
        if frame is None:
            path, _, problem = problems[0].partition(": ")
            more = f" (and {len(problems) - 1} more problems)" if len(problems) > 1 else ""
            raise YCBFormatError(path, problem + more)
        return frame

    def image_set(self, name: str) -> list[str]:
        """Frame names of ``image_sets/NAME.txt`` (e.g. ``"keyframe"``)."""
        return read_list(self.root / "image_sets" / f"{name}.txt")

    def frame_names(self) -> list[str]:
        """Every frame found under ``data/*/`` and ``data_syn/`` (a frame with any of its files
        counts, so that a frame missing a file is still listed), sorted."""
        names = set()
        for pattern in ("data/*/*", "data_syn/*"):
            for suffix in SUFFIXES:
                for path in self.root.glob(pattern + suffix):
                    names.add(path.relative_to(self.root).as_posix()[: -len(suffix)])
        return sorted(names)

    def model_points(self, class_id: int) -> np.ndarray:
        """(P, 3) float64 model points of a class (``models/NAME/points.xyz``), metres, cached."""
        if class_id not in self._points:
            if not 1 <= class_id <= self.num_classes:
                raise ValueError(f"class id {class_id} is outside 1..{self.num_classes}")
            name = self.class_names[class_id - 1]
            self._points[class_id] = read_points_xyz(self.root / "models" / name / "points.xyz")
        return self._points[class_id]

    @cached_property
    def symmetry_table(self) -> dict[str, registry.SymmetryAnnotation]:
        """The root's own annotations (``symmetries.json``, :func:`read_symmetry_table`) by
        class name; empty without the file."""
        path = self.root / SYMMETRY_TABLE
        return read_symmetry_table(path) if path.exists() else {}

    def symmetries(self, class_id: int) -> registry.SymmetryAnnotation | None:
        """Model-frame symmetries of a class: the root's table's, else the registry's (a
        YCB-Video name); None when neither annotates it."""
        if not 1 <= class_id <= self.num_classes:
            raise ValueError(f"class id {class_id} is outside 1..{self.num_classes}")
        name = self.class_names[class_id - 1]
        if name in self.symmetry_table:
            return self.symmetry_table[name]
        if name in registry.CLASS_NAMES:
            return registry.symmetries(name)
        return None

    def __repr__(self) -> str:
        return f"YCBVideo({str(self.root)!r})"


SYMMETRY_TABLE = "symmetries.json"
"""A root's own symmetry annotations (``ycb-tools synth --symmetries``), beside
``image_sets/``."""


def read_symmetry_table(path: str | Path) -> dict[str, registry.SymmetryAnnotation]:
    """The annotations of a symmetry table in the registry's format (``{"objects": {name:
    {"reflections": [...], "rotations": [...]}}}``, metres, model frame), by name.

    Raises:
        YCBFormatError: an unreadable file or one not in that format (named).
    """
    path = Path(path)
    try:
        objects = json.loads(path.read_text())["objects"]
        return {name: registry.annotation_from_entry(e) for name, e in objects.items()}
    except OSError as e:
        raise YCBFormatError(path, f"cannot read symmetry table ({e.strerror})") from None
    except (ValueError, KeyError, TypeError, AttributeError) as e:
        raise YCBFormatError(path, f"not a symmetry table ({type(e).__name__}: {e})") from None


def listed_frames(dataset: YCBVideo, list_file: str | Path, max_frames: int = 0) -> list[str]:
    """The normalised frame names of ``list_file`` (``max_frames`` > 0: the first ones), each
    checked to exist in ``dataset``.

    Raises:
        YCBFormatError: unreadable or empty list, or a listed frame not in the root.
    """
    if max_frames < 0:
        raise ValueError(f"max_frames must be >= 0, got {max_frames}")
    names = read_list(list_file)
    if max_frames:
        names = names[:max_frames]
    missing = [n for n in names if not frame_exists(dataset.root, n)]
    if missing:
        more = f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""
        raise YCBFormatError(list_file, f"frame {missing[0]} is not in {dataset.root}{more}")
    return names
