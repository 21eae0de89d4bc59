"""How close renders come to real frames: the objects of real RGB-D frames drawn at their GT
poses (with their textures, or with random colours), compared with the real images inside the
GT masks: colour differences per object, and the depth sensor's statistics (holes in the
object interiors and along their edges, the noise against depth) for the real depth and for
each depth model applied to the rendered depth (``ycb-tools realism``).

The rendered depth keeps the real depth as its background (where no object is drawn), so
that object edges meet the same surroundings in both. Noise is the residual against the
rendered depth: ``mad`` is its robust spread (median absolute deviation x 1.4826, which also
holds the GT pose and model errors), ``fine`` the spread after the residual's 7 x 7 local mean
is taken away (the pixel-to-pixel noise).

Conventions: metres; RGB uint8; class ids 1-based; poses object-to-camera (3, 4) [R | t].
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

logger = logging.getLogger(__name__)

__all__ = [
    "DEPTH_BINS",
    "DepthStats",
    "band_masks",
    "colour_difference",
    "depth_stats",
    "merge_depth_stats",
]

DEPTH_BINS = (0.0, 0.7, 1.0, 10.0)
"""Camera-z bins (metres) of the noise figures."""

EDGE_BAND = 3
"""Width (pixels) of the bands inside and outside an object's silhouette edge."""

OUTLIER = 0.03
"""Residuals larger than this (metres) are left out of the noise figures (misaligned parts)."""


def band_masks(mask: np.ndarray, width: int = EDGE_BAND) -> tuple[np.ndarray, ...]:
    """(interior, inner band, outer band) of a boolean (H, W) mask: the pixels more than
    ``width`` pixels inside its edge, those within ``width`` inside, and those within ``width``
    outside."""
    import cv2

    kernel = np.ones((2 * width + 1, 2 * width + 1), np.uint8)
    m = mask.astype(np.uint8)
    interior = cv2.erode(m, kernel) > 0
    outer = (cv2.dilate(m, kernel) > 0) & ~mask
    return interior, mask & ~interior, outer


@dataclass
class DepthStats:
    """Depth statistics summed over objects: pixel counts, so that frames can be pooled.

    Attributes:
        interior, inner: [holes, pixels] in the object interiors and in the bands inside
            their edges (:func:`band_masks`; outside the edges the background is the real
            depth in every source, so it is not compared).
        objects: class id -> [holes, pixels] in that object's interiors.
        behind: [pixels more than :data:`OUTLIER` behind the object, valid pixels] of the
            masks: background depth inside them (misregistration, mixed pixels).
        residuals: per bin of :data:`DEPTH_BINS`, the residuals (metres) of valid pixels, for
            ``mad``; fine: the same after the local median is removed.
    """

    interior: list[int] = field(default_factory=lambda: [0, 0])
    inner: list[int] = field(default_factory=lambda: [0, 0])
    objects: dict[int, list[int]] = field(default_factory=dict)
    behind: list[int] = field(default_factory=lambda: [0, 0])
    residuals: list[list[np.ndarray]] = field(default_factory=lambda: [[] for _ in DEPTH_BINS[:-1]])
    fine: list[list[np.ndarray]] = field(default_factory=lambda: [[] for _ in DEPTH_BINS[:-1]])

    def summary(self, class_names: Sequence[str] | None = None) -> dict:
        """Hole fractions (pooled and per object: by name given ``class_names``, else by
        class id) and noise spreads (mm) per depth bin, with pixel counts."""

        def frac(pair: list[int]) -> float | None:
            return pair[0] / pair[1] if pair[1] else None

        def spread(values: list[np.ndarray]) -> tuple[float | None, int]:
            v = np.concatenate(values) if values else np.zeros(0)
            if len(v) < 50:
                return None, int(len(v))
            return float(1.4826 * np.median(np.abs(v - np.median(v))) * 1e3), int(len(v))

        bins = []
        for i, (lo, hi) in enumerate(zip(DEPTH_BINS[:-1], DEPTH_BINS[1:], strict=True)):
            mad, n = spread(self.residuals[i])
            fine, _ = spread(self.fine[i])
            bins.append({"z_m": [lo, hi], "mad_mm": mad, "fine_mm": fine, "pixels": n})
        return {
            "holes_interior": frac(self.interior),
            "holes_inner_band": frac(self.inner),
            "holes_interior_by_object": {
                (class_names[c - 1] if class_names else str(c)): frac(self.objects[c])
                for c in sorted(self.objects)
            },
            "behind": frac(self.behind),
            "pixels": self.interior[1] + self.inner[1],
            "noise": bins,
        }


def depth_stats(
    depth: np.ndarray,
    reference: np.ndarray,
    label: np.ndarray,
    class_ids: Sequence[int],
    stats: DepthStats | None = None,
) -> DepthStats:
    """Add one frame's figures to ``stats`` (a new one by default).

    Args:
        depth: (H, W) metres, the sensor's (or a model's) depth, 0 = hole.
        reference: (H, W) metres, the objects rendered at their GT poses (0 elsewhere).
        label: (H, W) the GT class ids.
        class_ids: the objects to count.
    """
    import cv2

    stats = DepthStats() if stats is None else stats
    valid = (depth > 0) & (reference > 0)
    residual = np.where(valid, depth - reference, np.nan)
    far = np.nan_to_num(residual) > OUTLIER
    residual[np.abs(np.nan_to_num(residual)) >= OUTLIER] = np.nan
    smooth = _local_mean(residual, 7, cv2)  # holes and outliers do not count
    for c in class_ids:
        mask = label == c
        if not mask.any():
            continue
        interior, inner, _ = band_masks(mask)
        stats.behind[0] += int(np.count_nonzero(mask & far))
        stats.behind[1] += int(np.count_nonzero(mask & valid))
        own = stats.objects.setdefault(int(c), [0, 0])
        for pair, region in ((stats.interior, interior), (stats.inner, inner), (own, interior)):
            pair[0] += int(np.count_nonzero(region & (depth == 0)))
            pair[1] += int(np.count_nonzero(region))
        ok = interior & np.isfinite(residual)
        z = reference[ok]
        r, f = residual[ok], (residual - smooth)[ok]
        for i, (lo, hi) in enumerate(zip(DEPTH_BINS[:-1], DEPTH_BINS[1:], strict=True)):
            sel = (z >= lo) & (z < hi) & np.isfinite(f)
            stats.residuals[i].append(r[sel])
            stats.fine[i].append(f[sel])
    return stats


def _local_mean(values: np.ndarray, size: int, cv2) -> np.ndarray:
    """Mean over a ``size`` x ``size`` window of the finite values (NaN where none)."""
    finite = np.isfinite(values)
    total = cv2.boxFilter(np.where(finite, values, 0.0), -1, (size, size), normalize=False)
    count = cv2.boxFilter(finite.astype(np.float64), -1, (size, size), normalize=False)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / count, np.nan)


def merge_depth_stats(parts: Sequence[DepthStats]) -> DepthStats:
    """The pooled statistics of several :class:`DepthStats`."""
    total = DepthStats()
    for s in parts:
        pairs = [(total.interior, s.interior), (total.inner, s.inner), (total.behind, s.behind)]
        pairs += [(total.objects.setdefault(c, [0, 0]), v) for c, v in s.objects.items()]
        for mine, theirs in pairs:
            mine[0] += theirs[0]
            mine[1] += theirs[1]
        for i in range(len(DEPTH_BINS) - 1):
            total.residuals[i] += s.residuals[i]
            total.fine[i] += s.fine[i]
    return total


def colour_difference(real: np.ndarray, rendered: np.ndarray, mask: np.ndarray) -> dict:
    """How far a rendered object's colours are from the real image inside ``mask``: ``real``
    and ``rendered`` (H, W, 3) uint8 RGB, ``mask`` (H, W) bool.

    Returns:
        ``mean``: distance between the two mean RGB colours (0-255 scale); ``pixel``: the mean
        per-pixel RGB distance; ``pixels``: the count. Both after scaling the rendering's
        brightness to the real one's (a single gain fitted on the mask), so that exposure
        alone does not count.
    """
    a = real[mask].astype(np.float64)
    b = rendered[mask].astype(np.float64)
    if len(a) == 0:
        return {"mean": None, "pixel": None, "pixels": 0}
    gain = float(a.mean() / max(b.mean(), 1e-6))
    b = np.clip(b * gain, 0, 255)
    return {
        "mean": float(np.linalg.norm(a.mean(0) - b.mean(0))),
        "pixel": float(np.linalg.norm(a - b, axis=1).mean()),
        "pixels": int(len(a)),
        "gain": gain,
    }


DepthModel = Callable[
    [np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.random.Generator], np.ndarray
]
"""A depth model: (exact depth (H, W) metres, rgb (H, W, 3), albedo (H, W, 3) (the unlit
surface colours), K, generator) -> depth."""


def sharpness(rgb: np.ndarray, mask: np.ndarray) -> float | None:
    """Mean absolute Laplacian of the grey image of ``rgb`` (H, W, 3) uint8 inside ``mask``
    (H, W) bool (0-255 scale): fine detail and noise together, the more the sharper and
    noisier."""
    import cv2

    if not mask.any():
        return None
    grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float64)
    return float(np.abs(cv2.Laplacian(grey, cv2.CV_64F))[mask].mean())


def overlay(real: np.ndarray, rendered: np.ndarray, label: np.ndarray) -> np.ndarray:
    """(H, 3 * W, 3) uint8: the real image and the rendering (each (H, W, 3) uint8), and the
    two blended inside the rendered objects of ``label`` (H, W) with their outlines in
    yellow."""
    import cv2

    blend = real.copy()
    inside = label > 0
    blend[inside] = (0.5 * real[inside] + 0.5 * rendered[inside]).astype(np.uint8)
    outline = cv2.morphologyEx(label, cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8)) > 0
    blend[outline] = (255, 255, 0)
    return np.hstack([real, rendered, blend])


@dataclass
class RealismReport:
    """What :func:`compare_to_real` measured.

    Attributes:
        colours: class id -> {"real": [...], "random": [...]}: :func:`colour_difference` of
            each instance with the texture and with random colours.
        depth: source ("sensor" for the real depth, else a depth model's name) -> pooled
            :class:`DepthStats`.
        sharpness: source ("sensor", "texture", "texture+camera") -> per-instance
            :func:`sharpness` values.
        overlays: a few :func:`overlay` images.
        frames: how many frames were compared.
    """

    colours: dict[int, dict[str, list[dict]]] = field(default_factory=dict)
    depth: dict[str, DepthStats] = field(default_factory=dict)
    sharpness: dict[str, list[float]] = field(default_factory=dict)
    overlays: list[np.ndarray] = field(default_factory=list)
    frames: int = 0

    def summary(self, class_names: Sequence[str]) -> dict:
        """JSON-ready figures: per object the mean colour differences (texture vs random), the
        pooled depth statistics of every source, and the median sharpness of each source."""

        def mean(items: list[dict], key: str) -> float | None:
            values = [i[key] for i in items if i[key] is not None]
            return float(np.mean(values)) if values else None

        objects = {}
        for c in sorted(self.colours):
            d = self.colours[c]
            objects[class_names[c - 1]] = {
                "instances": len(d["real"]),
                "texture_mean": mean(d["real"], "mean"),
                "random_mean": mean(d["random"], "mean"),
                "texture_pixel": mean(d["real"], "pixel"),
                "random_pixel": mean(d["random"], "pixel"),
            }
        pooled = {
            key: float(np.mean(np.array([o[key] for o in objects.values() if o[key] is not None])))
            for key in ("texture_mean", "random_mean", "texture_pixel", "random_pixel")
        } if objects else {}  # fmt: skip
        return {
            "frames": self.frames,
            "colour": {"objects": objects, "mean_of_objects": pooled},
            "depth": {k: v.summary(class_names) for k, v in self.depth.items()},
            "sharpness": {
                k: float(np.median(np.asarray(v, dtype=np.float64)))
                for k, v in self.sharpness.items()
                if v
            },
        }


def add_objects(renderer, objects) -> None:
    """Upload prepared objects (:class:`ycb_tools.scene.SceneObject` with
    :class:`ycb_tools.scene.MeshArrays` meshes) into ``renderer``, each under its class id, in
    white and with its texture where it has one."""
    from ycb_tools.scene import MeshArrays

    for obj in objects:
        m = obj.mesh
        if not isinstance(m, MeshArrays):
            raise ValueError(f"{obj.name}: not a prepared mesh (ycb_tools.scene_cache)")
        white = np.ones((len(m.vertices), 3))
        renderer.add_mesh(
            obj.class_id, m.vertices, m.faces, white, m.closed, m.normals, m.uvs, m.texture
        )


def compare_to_real(
    frames: Sequence,
    renderer,
    objects: dict,
    depth_models: dict[str, DepthModel],
    seed: int = 0,
    overlays: int = 3,
) -> RealismReport:
    """Draw each frame's objects at their GT poses and compare with the real frame.

    Args:
        frames: :class:`ycb_tools.frame.Frame` objects (real, with GT labels and poses).
        renderer: a :class:`ycb_tools.render.Renderer` of the frames' size holding each object
            under its class id, with its texture.
        objects: class id -> the :class:`ycb_tools.scene.SceneObject` drawn (its mesh's
            vertices give the random colours).
        depth_models: name -> depth model, each applied to the rendered depth (objects drawn,
            the real depth around them).
        seed: of the random colours, the camera effects and the depth models.
        overlays: how many frames get an :func:`overlay` picture.
    """
    from ycb_tools.sensor import camera_effects
    from ycb_tools.synth import random_vertex_colors

    report = RealismReport()
    for i, frame in enumerate(frames):
        ids = [c for c in frame.poses if c in objects]
        if not ids:
            continue
        items = [(c, np.vstack([frame.poses[c], [0, 0, 0, 1]]), c) for c in ids]
        for c in ids:
            n = len(objects[c].mesh.vertices)
            renderer.set_colors(c, np.ones((n, 3)), use_texture=renderer.has_texture(c))
        # the unlit colours grey where no object is drawn (the real scene's are unknown)
        textured = renderer.render(
            frame.K, items, ambient=0.5, background=(0.5, 0.5, 0.5), albedo=True
        )
        albedo = textured.albedo
        rng = np.random.default_rng([seed, i])
        for c in ids:
            renderer.set_colors(c, random_vertex_colors(objects[c].mesh.vertices, rng))
        random = renderer.render(frame.K, items, ambient=0.5)
        effects = camera_effects(textured.rgb, rng)
        for c in ids:
            mask = (frame.label == c) & (textured.label == c)
            entry = report.colours.setdefault(c, {"real": [], "random": []})
            entry["real"].append(colour_difference(frame.rgb, textured.rgb, mask))
            entry["random"].append(colour_difference(frame.rgb, random.rgb, mask))
            interior = band_masks(mask)[0]
            for source, image in (
                ("sensor", frame.rgb), ("texture", textured.rgb), ("texture+camera", effects)
            ):  # fmt: skip
                value = sharpness(image, interior)
                if value is not None:
                    report.sharpness.setdefault(source, []).append(value)
        reference = textured.depth
        drawn = textured.label > 0
        around = np.where(drawn, reference, frame.depth)
        report.depth["sensor"] = depth_stats(
            frame.depth, reference, frame.label, ids, report.depth.get("sensor")
        )
        for name, model in depth_models.items():
            modelled = model(around, frame.rgb, albedo, frame.K, rng)
            report.depth[name] = depth_stats(
                modelled, reference, frame.label, ids, report.depth.get(name)
            )
        if len(report.overlays) < overlays:
            report.overlays.append(overlay(frame.rgb, textured.rgb, textured.label))
        report.frames += 1
    return report
