"""What a real RGB-D camera does to a perfect image: depth models (holes, noise,
quantisation) and colour effects (exposure, white balance, blur, noise), and imperfect
segmentation masks. Pure image arithmetic on arrays: no files, no rendering.

Each function draws from the generator it is given, so that a frame's effects are fixed by
its seed. Depth models are compared with real YCB-Video frames by ``ycb-tools realism``
(:mod:`ycb_tools.realism`).

Conventions: depth (H, W) metres, 0 = missing; RGB (H, W, 3) uint8; pixel (u, v) = (column,
row); ``K`` (3, 3) intrinsics; labels (H, W) uint8 class ids, 0 = background.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "DEPTH_MODELS",
    "XtionDepth",
    "add_sensor_noise",
    "camera_effects",
    "depth_edges",
    "grazing_mask",
    "steep_mask",
    "imperfect_labels",
    "xtion_depth",
]

DEPTH_MODELS = ("simple", "xtion")
"""The depth models of ``ycb-tools synth --sensor-noise``."""


def steep_mask(depth: np.ndarray, K: np.ndarray, max_angle_deg: float) -> np.ndarray:
    """(H, W) bool: where the surface is seen more than ``max_angle_deg`` away from its
    normal, as :func:`grazing_mask` finds it, in float32 without square roots (about 5 times
    faster; a pixel at the threshold may fall either way)."""
    z = depth.astype(np.float32)
    h, w = z.shape
    x = (np.arange(w, dtype=np.float32) - np.float32(K[0, 2])) / np.float32(K[0, 0]) * z
    y = (np.arange(h, dtype=np.float32)[:, None] - np.float32(K[1, 2])) / np.float32(K[1, 1]) * z
    xu, yu, zu = (np.gradient(a, axis=1) for a in (x, y, z))
    xv, yv, zv = (np.gradient(a, axis=0) for a in (x, y, z))
    nx, ny, nz = yu * zv - zu * yv, zu * xv - xu * zv, xu * yv - yu * xv
    dot = nx * x + ny * y + nz * z
    cos2 = np.float32(np.cos(np.deg2rad(max_angle_deg)) ** 2)
    return dot * dot < cos2 * (nx * nx + ny * ny + nz * nz) * (x * x + y * y + z * z)


def grazing_mask(depth: np.ndarray, K: np.ndarray, max_angle_deg: float) -> np.ndarray:
    """(H, W) bool: where the surface is seen more than ``max_angle_deg`` away from its
    normal (the normal from the depth's finite differences)."""
    out = depth.astype(np.float64)
    rows, cols = np.mgrid[: out.shape[0], : out.shape[1]]
    x = (cols - K[0, 2]) / K[0, 0] * out
    y = (rows - K[1, 2]) / K[1, 1] * out
    pts = np.stack([x, y, out], axis=-1)
    du = np.gradient(pts, axis=1)
    dv = np.gradient(pts, axis=0)
    normal = np.cross(du, dv)
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True) + 1e-12
    view = pts / (np.linalg.norm(pts, axis=-1, keepdims=True) + 1e-12)
    cos = np.abs((normal * view).sum(-1))
    return cos < np.cos(np.deg2rad(max_angle_deg))


def add_sensor_noise(depth: np.ndarray, K: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Kinect-like depth: axial noise sigma(z) = 1.2 mm + 1.9 mm (z - 0.4)^2 (Nguyen et al.
    2012), holes where the surface is seen at a grazing angle (> 70 degrees) or at depth edges
    (> 2 cm jumps), and 0.5 % random dropouts. Input and output (H, W) metres, 0 = missing."""
    out = depth.astype(np.float64)
    valid = out > 0
    grazing = grazing_mask(out, K, 70.0)
    jump = np.maximum(np.abs(np.gradient(out, axis=0)), np.abs(np.gradient(out, axis=1)))
    import cv2

    edge = cv2.dilate((jump > 0.02).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    drop = (grazing & (rng.uniform(size=out.shape) < 0.8)) | (
        edge & (rng.uniform(size=out.shape) < 0.5)
    )
    drop |= rng.uniform(size=out.shape) < 0.005
    sigma = 0.0012 + 0.0019 * (out - 0.4) ** 2
    out = out + rng.normal(size=out.shape) * sigma
    out[~valid | drop] = 0.0
    return np.clip(out, 0, None).astype(np.float32)


def depth_edges(depth: np.ndarray, jump: float) -> np.ndarray:
    """(H, W) bool: pixels next to a depth step larger than ``jump`` metres to a 4-neighbour,
    or next to missing depth (both sides of the step are marked)."""
    z = depth.astype(np.float64)
    edge = np.zeros(z.shape, dtype=bool)
    for axis in (0, 1):
        a = np.take(z, np.arange(z.shape[axis] - 1), axis=axis)
        b = np.take(z, np.arange(1, z.shape[axis]), axis=axis)
        step = (np.abs(a - b) > jump) | ((a > 0) != (b > 0))
        pad = [(0, 0), (0, 0)]
        pad[axis] = (0, 1)
        first = np.pad(step, pad)
        pad[axis] = (1, 0)
        edge |= first | np.pad(step, pad)
    return edge


@dataclass(frozen=True)
class XtionDepth:
    """The depth of a structured-light sensor (Asus Xtion / Kinect v1, YCB-Video's camera),
    with its settings fitted to the real frames of YCB-Video videos 0000-0002 (see
    ``ycb-tools realism``).

    Attributes:
        edge_jump: a neighbour's depth differing by more than this (metres) makes an edge.
        edge_width: holes reach up to this many pixels from an edge, on both sides (the
            sensor's matching window straddles the step): the reach varies smoothly along the
            edge (a random field over ``field_size`` pixels, squared), so that the holes form
            bands of changing width, as in real frames, not speckle.
        grazing_deg, grazing_drop: holes with this probability where the surface is seen
            more steeply than this angle.
        blob_fraction: share of pixels in random hole blobs (surfaces the sensor cannot
            match), blobs about ``blob_size`` pixels across.
        dark_drop: hole probability on the darkest surfaces (luminance 0), falling to 0 at
            luminance ``dark_level`` (0-1): structured light is absorbed by black surfaces.
            Used when only the shaded colour image is known; given the surfaces' albedo, the
            ``black_*`` rule replaces it.
        black_drop, black_level, black_window: holes on black materials, from the surfaces'
            unlit colour (albedo): the sensor projects its own infrared pattern, so what
            matters is the material, not the scene's light. The brightest channel of the
            albedo, averaged over ``black_window`` pixels (large black parts, not print), gives
            the hole probability: ``black_drop`` at or below ``black_level / 2``, falling to 0
            at ``black_level``. Fitted to YCB-Video's real frames (``ycb-tools realism``): the
            large marker's black cap has no depth (0.30 of its interior holes, the model
            0.28; the other objects 0.00-0.19, the model 0.01-0.08), while the dark print and
            coloured labels of the cans and the mug keep theirs.
        noise_a, noise_b: axial noise sigma(z) = a + b z^2 metres (disparity noise grows
            with z^2) ...
        white_share: ... of which this share of the variance is independent per pixel, the
            rest correlated over ``noise_corr`` pixels (block matching smooths the noise).
        step: depth quantisation, metres (YCB-Video stores millimetres).
        misregistration: the depth image is shifted against the colour image (and so the
            labels) by up to this many pixels in a random direction, as a depth camera
            registered to a colour camera is: along object edges the mask then holds
            background depth (YCB-Video's real masks: 1.6 % of their valid pixels lie more
            than 3 cm behind the object, most of them along the edges).
    """

    misregistration: float = 4.0
    edge_jump: float = 0.01
    edge_width: float = 2.0
    field_size: float = 24.0
    grazing_deg: float = 75.0
    grazing_drop: float = 0.6
    blob_fraction: float = 0.015
    blob_size: float = 16.0
    dark_drop: float = 0.6
    dark_level: float = 0.06
    black_drop: float = 0.9
    black_level: float = 0.2
    black_window: float = 7.0
    noise_a: float = 0.0008
    noise_b: float = 0.0018
    white_share: float = 0.1
    noise_corr: float = 6.0
    step: float = 0.001


def _smooth_field(rng: np.random.Generator, shape: tuple[int, int], size: float) -> np.ndarray:
    """(H, W) random values in [0, 1], smooth over about ``size`` pixels (uniform-ish)."""
    import cv2

    h, w = shape
    coarse = rng.uniform(size=(max(2, round(h / size) + 1), max(2, round(w / size) + 1)))
    return np.clip(cv2.resize(coarse, (w, h), interpolation=cv2.INTER_LINEAR), 0, 1)


def xtion_depth(
    depth: np.ndarray,
    K: np.ndarray,
    rng: np.random.Generator,
    model: XtionDepth | None = None,
    rgb: np.ndarray | None = None,
    albedo: np.ndarray | None = None,
) -> np.ndarray:
    """Structured-light depth of an exact depth image (:class:`XtionDepth`): misregistered
    against the colour image by up to a few pixels, hole bands along depth edges, holes at
    grazing angles, in random blobs and on black surfaces (from ``albedo``, (H, W, 3) uint8
    unlit surface colours, when given; else from the shaded colour image ``rgb``, when given),
    correlated noise growing with z^2, and quantisation. (H, W) metres in and out, 0 =
    missing."""
    import cv2

    m = XtionDepth() if model is None else model
    z = depth.astype(np.float64)
    shape = z.shape
    brightest = None
    if albedo is not None and m.black_drop > 0:
        if albedo.shape != (*shape, 3):
            raise ValueError(f"albedo must be (H, W, 3) like the depth {shape}, got {albedo.shape}")
        brightest = albedo.max(axis=2).astype(np.float32) / 255.0
    if m.misregistration > 0:
        r, angle = m.misregistration * np.sqrt(rng.uniform()), rng.uniform(0, 2 * np.pi)
        shift = np.array([[1, 0, r * np.cos(angle)], [0, 1, r * np.sin(angle)]], np.float32)
        moved = cv2.warpAffine(z, shift, (shape[1], shape[0]), flags=cv2.INTER_NEAREST,
                               borderMode=cv2.BORDER_REPLICATE)  # fmt: skip
        z = np.asarray(moved, dtype=np.float64)
        if brightest is not None:  # the black surfaces move with the depth
            brightest = cv2.warpAffine(brightest, shift, (shape[1], shape[0]),
                                       flags=cv2.INTER_NEAREST,
                                       borderMode=cv2.BORDER_REPLICATE)  # fmt: skip
    valid = z > 0
    edges = depth_edges(z, m.edge_jump)
    distance = cv2.distanceTransform((~edges).astype(np.uint8), cv2.DIST_L2, 3)
    reach = m.edge_width * _smooth_field(rng, shape, m.field_size) ** 2
    drop = distance < reach
    grazing = steep_mask(z, K, m.grazing_deg)
    drop |= grazing & (_smooth_field(rng, shape, 4.0) < m.grazing_drop)  # patches, not speckle
    if m.blob_fraction > 0:
        field = _smooth_field(rng, shape, m.blob_size)
        drop |= field > np.quantile(field, 1 - m.blob_fraction)
    if brightest is not None:
        k = max(1, round(m.black_window))
        brightest = cv2.blur(brightest, (k, k))
        half = m.black_level / 2
        p_black = m.black_drop * np.clip((m.black_level - brightest) / half, 0, 1)
        drop |= _smooth_field(rng, shape, 4.0) < p_black
    elif rgb is not None and m.dark_drop > 0:
        lum = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float64) / 255.0
        p_dark = m.dark_drop * np.clip(1 - lum / m.dark_level, 0, 1)
        drop |= _smooth_field(rng, shape, 4.0) < p_dark
    white = rng.normal(size=shape)
    blurred = np.asarray(cv2.GaussianBlur(white, (0, 0), m.noise_corr), dtype=np.float64)
    smooth = blurred / max(float(blurred.std()), 1e-12)
    noise = np.sqrt(m.white_share) * white + np.sqrt(1 - m.white_share) * smooth
    out = z + noise * (m.noise_a + m.noise_b * z**2)
    out = np.round(out / m.step) * m.step
    out[~valid | drop] = 0.0
    return np.clip(out, 0, None).astype(np.float32)


def camera_effects(rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A colour camera's image (H, W, 3) uint8 of a perfect one ``rgb`` (H, W, 3) uint8:
    exposure (a gain of 0.7-1.5), white balance (up to +-8 % per channel), defocus or motion
    blur (a Gaussian of sigma 0-1.2 px) and sensor noise (sigma 1-8 / 255, partly growing with
    brightness), then 8-bit rounding."""
    import cv2

    img = rgb.astype(np.float32) / 255.0
    gain = float(np.exp(rng.uniform(np.log(0.7), np.log(1.5))))
    balance = rng.uniform(0.92, 1.08, 3)
    img = img * (gain * balance / balance.mean()).astype(np.float32)
    sigma = float(rng.uniform(0.0, 1.2))
    if sigma > 0.2:
        img = cv2.GaussianBlur(img, (0, 0), sigma)
    read, shot = rng.uniform(1.0, 8.0) / 255.0, rng.uniform(0.0, 0.02)
    noise = rng.standard_normal(size=img.shape, dtype=np.float32)
    img = img + noise * np.sqrt(read**2 + shot * np.clip(img, 0, 1)).astype(np.float32) * 0.5
    img = img + noise[..., :1] * (read * 0.5)  # a share common to the channels (luminance)
    return np.clip(np.round(img * 255.0), 0, 255).astype(np.uint8)


def imperfect_labels(label: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Labels (H, W) uint8 like a segmentation network's, of ``label`` (H, W) uint8: each
    object's mask grown or shrunk by 0-3 pixels
    and its outline made ragged (a random-blob mask flips the pixels within 2 px of it)."""
    import cv2

    out = np.zeros_like(label)
    h, w = label.shape
    ids = [int(c) for c in np.unique(label) if c != 0]
    for c in ids:
        mask = (label == c).astype(np.uint8)
        r = int(rng.integers(-3, 4))
        if r:
            kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * abs(r) + 1,) * 2)
            mask = cv2.dilate(mask, kernel) if r > 0 else cv2.erode(mask, kernel)
        ring = cv2.dilate(mask, np.ones((5, 5), np.uint8)) - cv2.erode(
            mask, np.ones((5, 5), np.uint8)
        )
        coarse = rng.normal(size=(max(2, h // 4), max(2, w // 4)))
        flip = (cv2.resize(coarse, (w, h), interpolation=cv2.INTER_LINEAR) > 0.5) & (ring > 0)
        mask = np.where(flip, 1 - mask, mask).astype(bool)
        out[mask & (out == 0)] = c
    return out
