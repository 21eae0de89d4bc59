"""What the networks see of one object in one RGB-D image: the checks of the raw inputs, the
points sampled from valid depth inside the mask and the DenseFusion-style RGB crop. Training
samples (:mod:`ycb_tools.dataset`) and both predictors go through it, so training and
inference see the same thing. Also the points the pose estimator's depth refinement aligns
the model to, with the mask's depth holes filled.

Conventions: metres; camera frame x right, y down, z forward; rgb (H, W, 3) uint8; depth
(H, W) float metres, 0 = missing; mask (H, W) bool.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ycb_tools.camera import backproject, check_intrinsics, implausible_depth, mask_box

CROP_BORDER_STEP = 40
"""DenseFusion rounds crop sides up to multiples of 40 px (its border list 40, 80, ..., 680)."""
IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)


def check_inputs(
    rgb, depth, mask, K
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray]:
    """Validate one image's inputs; ValueError naming the argument and the problem.

    Args:
        rgb: (H, W, 3) uint8 (RGBA and grayscale arrays are refused; ``read_color`` drops
            alpha); depth: (H, W) float metres, 0 = missing; mask: (H, W) bool, or None to
            check the depth of the whole image; K: (3, 3).

    Returns:
        (rgb, depth as float32, mask as bool or None, K as float64).
    """
    rgb, depth = np.asarray(rgb), np.asarray(depth)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"rgb must be (H, W, 3) uint8 RGB, got {rgb.shape} {rgb.dtype}")
    if depth.ndim != 2 or depth.shape != rgb.shape[:2]:
        raise ValueError(f"depth must be (H, W) = {rgb.shape[:2]}, got {depth.shape}")
    if depth.dtype.kind != "f":
        raise ValueError(
            f"depth must be float metres, got {depth.dtype}: divide raw sensor values by the "
            "depth scale (units per metre)"
        )
    depth = depth.astype(np.float32)
    if not np.all(np.isfinite(depth)):
        raise ValueError("depth contains NaN or inf; use 0 for missing values")
    if depth.min() < 0:
        raise ValueError(f"depth has negative values (min {depth.min():.3g}); use 0 for missing")
    if mask is not None:
        mask = np.asarray(mask)
        if mask.shape != depth.shape:
            raise ValueError(f"mask must be (H, W) = {depth.shape}, got {mask.shape}")
        mask = mask.astype(bool)
        if not mask.any():
            raise ValueError("mask is empty")
    problem = implausible_depth(depth, mask)
    if problem:
        raise ValueError(f"{problem}; pass metres (raw values / depth scale)")
    return rgb, depth, mask, check_intrinsics(K, "K")


def crop_box(mask_box: tuple[int, int, int, int], height: int, width: int) -> tuple[int, ...]:
    """DenseFusion-style crop (rmin, rmax, cmin, cmax), end-exclusive, around a tight mask box:
    each side rounded up to a multiple of 40 px, centred on the box, shifted inside the image
    (and clipped to it when larger)."""
    rmin, rmax, cmin, cmax = mask_box
    out = []
    for lo, hi, size in ((rmin, rmax, height), (cmin, cmax, width)):
        side = int(np.ceil((hi - lo) / CROP_BORDER_STEP)) * CROP_BORDER_STEP
        side = min(max(side, CROP_BORDER_STEP), size)
        start = (lo + hi) // 2 - side // 2
        start = min(max(start, 0), size - side)
        out += [start, start + side]
    return tuple(out)


def jitter_colors(rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Random brightness, contrast, saturation (factors in [0.8, 1.2]) and hue (+-0.05 turn)
    of an (H, W, 3) uint8 RGB image; returns (H, W, 3) uint8."""
    img = rgb.astype(np.float32)
    img *= rng.uniform(0.8, 1.2)
    gray = img @ np.array([0.299, 0.587, 0.114], dtype=np.float32)
    img = (img - gray.mean()) * rng.uniform(0.8, 1.2) + gray.mean()
    gray = img @ np.array([0.299, 0.587, 0.114], dtype=np.float32)
    img = gray[..., None] + (img - gray[..., None]) * rng.uniform(0.8, 1.2)
    hsv = cv2.cvtColor(np.clip(img, 0, 255).astype(np.uint8), cv2.COLOR_RGB2HSV)
    shift = int(round(rng.uniform(-0.05, 0.05) * 180))
    hsv[..., 0] = ((hsv[..., 0].astype(np.int16) + shift) % 180).astype(np.uint8)
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)


@dataclass(frozen=True)
class Observation:
    """What the networks see of one object: sampled points and the normalised RGB crop.

    Attributes:
        points: (N, 3) float64 camera-frame points, metres.
        rows, cols: (N,) pixel of each point in the image.
        choose: (N,) int64 index of each point's pixel in the flattened resized crop.
        img: (3, S, S) float32 ImageNet-normalised RGB crop.
        box: (rmin, rmax, cmin, cmax) of the crop in the image, end-exclusive.
    """

    points: np.ndarray
    rows: np.ndarray
    cols: np.ndarray
    choose: np.ndarray
    img: np.ndarray
    box: tuple[int, int, int, int]


def adjust_mask(mask: np.ndarray, pixels: int) -> np.ndarray:
    """(H, W) bool: ``mask`` (H, W) bool eroded (``pixels`` < 0) or dilated (> 0) by
    ``|pixels|`` steps of a 3 x 3 square (:func:`cv2.erode` / :func:`cv2.dilate`; 0: a copy).
    YCB-Video's GT labels are the models drawn at the annotated poses, so their edges are as
    uncertain as the poses and the depth's registration (a few pixels): a score that changes
    under a pixel or two of this is no property of the estimator."""
    mask = np.asarray(mask)
    if mask.ndim != 2:
        raise ValueError(f"mask must be (H, W), got shape {mask.shape}")
    if not pixels:
        return mask.astype(bool)
    step = cv2.erode if pixels < 0 else cv2.dilate
    out = step(mask.astype(np.uint8), np.ones((3, 3), np.uint8), iterations=abs(int(pixels)))
    return np.asarray(out).astype(bool)


def gate_depth(depth: np.ndarray, mask: np.ndarray, gate: float) -> np.ndarray:
    """(H, W) bool: the pixels of ``mask`` (H, W) with valid ``depth`` (H, W) metres within
    ``gate`` metres of the median depth of those pixels (``gate`` 0: all of them). A real
    mask holds the background's depth along its edges (misregistered depth, mixed pixels):
    on YCB-Video's real frames the depth inside a GT mask can span half a metre, and those
    far points pull a pose estimate tens of centimetres back."""
    valid = mask & (depth > 0)
    if gate <= 0 or not valid.any():
        return valid
    median = float(np.median(depth[valid]))
    return valid & (np.abs(depth - median) < gate)


def sample_indices(count: int, num_points: int, rng: np.random.Generator) -> np.ndarray:
    """(num_points,) indices into ``count`` items: a random permutation's first ones,
    wrap-padded when there are fewer."""
    pick = rng.permutation(count)[:num_points]
    if len(pick) < num_points:
        pick = np.pad(pick, (0, num_points - len(pick)), mode="wrap")
    return pick


def fill_depth_holes(depth: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(H, W) float32 copy of ``depth`` (H, W) metres in which each pixel of ``mask`` (H, W)
    bool without depth takes the depth of the nearest pixel of the mask that has one (image
    distance; :func:`cv2.distanceTransformWithLabels`); pixels outside the mask are kept.

    A real sensor leaves holes on dark, shiny or steep surfaces (the black cap of YCB-Video's
    marker: a third of its mask), so the valid points cover only part of the object and a
    model aligned to them can slide along it; the filled pixels put the missing part back at
    about the depth of its neighbours. A mask without valid depth is returned unfilled."""
    out = np.array(depth, dtype=np.float32)
    box = mask_box(mask)
    if box is None:
        return out
    rmin, rmax, cmin, cmax = box
    sub = out[rmin:rmax, cmin:cmax]
    inside = mask[rmin:rmax, cmin:cmax]
    valid = inside & (sub > 0)
    holes = inside & ~valid
    if not holes.any() or not valid.any():
        return out
    # distance to, and label of, the nearest zero pixel: zeros are the mask's valid pixels
    _, labels = cv2.distanceTransformWithLabels(
        (~valid).astype(np.uint8), cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL
    )
    depth_of_label = np.zeros(int(labels.max()) + 1, np.float32)
    depth_of_label[labels[valid]] = sub[valid]
    sub[holes] = depth_of_label[labels[holes]]
    return out


def refinement_points(
    depth: np.ndarray,
    K: np.ndarray,
    mask: np.ndarray,
    num_points: int,
    rng: np.random.Generator,
    depth_gate: float = 0.0,
    fill_holes: bool = True,
) -> np.ndarray:
    """(num_points, 3) float64 camera-frame points (metres) of ``mask`` that depth refinement
    aligns an object's model to: ``num_points`` pixels of the mask with depth (holes filled
    first by :func:`fill_depth_holes` when ``fill_holes``), within ``depth_gate`` metres of the
    median depth (:func:`gate_depth`, 0 = all), wrap-padded when fewer.

    Raises:
        ValueError: no pixel of the mask has depth.
    """
    if fill_holes:
        depth = fill_depth_holes(depth, mask)
    keep = gate_depth(depth, mask, depth_gate)
    rows, cols = np.nonzero(keep)
    if len(rows) == 0:
        raise ValueError("no valid depth in the mask")
    pick = sample_indices(len(rows), num_points, rng)
    return backproject(depth, K, rows[pick], cols[pick])


def observe_object(
    rgb: np.ndarray,
    depth: np.ndarray,
    K: np.ndarray,
    mask: np.ndarray,
    num_points: int,
    crop_size: int,
    rng: np.random.Generator,
    min_points: int = 50,
    jitter: bool = False,
    depth_gate: float = 0.0,
) -> Observation:
    """Sample ``num_points`` points from valid depth inside ``mask`` (wrap-padded when fewer)
    and cut the DenseFusion-rounded crop of the mask's box, resized to ``crop_size``.

    Args:
        rgb: (H, W, 3) uint8; depth: (H, W) metres, 0 = missing; mask: (H, W) bool.
        depth_gate: > 0: only points within this many metres of the mask's median depth
            (:func:`gate_depth`), unless fewer than ``min_points`` are left (then all).

    Raises:
        ValueError: fewer than ``min_points`` valid depth pixels in the mask.
    """
    rows, cols = np.nonzero(mask & (depth > 0))
    if len(rows) < min_points:
        raise ValueError(f"{len(rows)} valid depth points in the mask, fewer than {min_points}")
    if depth_gate > 0:
        gated = np.nonzero(gate_depth(depth, mask, depth_gate))
        if len(gated[0]) >= min_points:
            rows, cols = gated
    pick = sample_indices(len(rows), num_points, rng)
    rows, cols = rows[pick], cols[pick]
    points = backproject(depth, K, rows, cols)

    h, w = depth.shape[:2]
    box = mask_box(mask)
    assert box is not None  # the mask holds the len(rows) >= min_points >= 1 valid pixels
    rmin, rmax, cmin, cmax = crop_box(box, h, w)
    crop = rgb[rmin:rmax, cmin:cmax]
    if jitter:
        crop = jitter_colors(crop, rng)
    crop = cv2.resize(crop, (crop_size, crop_size), interpolation=cv2.INTER_LINEAR)
    img = (crop.astype(np.float32) / 255.0 - IMAGENET_MEAN) / IMAGENET_STD
    crop_r = ((rows - rmin) * crop_size) // (rmax - rmin)
    crop_c = ((cols - cmin) * crop_size) // (cmax - cmin)
    choose = (crop_r * crop_size + crop_c).astype(np.int64)
    img = np.ascontiguousarray(img.transpose(2, 0, 1))
    return Observation(points, rows, cols, choose, img, (rmin, rmax, cmin, cmax))
