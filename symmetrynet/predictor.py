"""SymmetryPredictor: symmetries of an object from one RGB-D image and its mask.

Pipeline: sample points from the mask (as in training), run :class:`SymmetryNet`, turn every
point's slot outputs into candidate symmetries with confidences, aggregate them per output slot
(or by DBSCAN; :mod:`symmetrynet.aggregate`), refine each on the observed points and the depth
image (:func:`symmetrynet.detect.refine_symmetries`), drop the planes a continuous axis implies,
and drop those that move observed points into seen-empty space (:mod:`symmetrynet.verify`).
Conventions: camera frame, metres; depth in metres (0 = missing); K the 3x3
intrinsics; class-agnostic (no class id is needed).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from symmetrynet.aggregate import (
    ANCHORS,
    AggregationConfig,
    aggregate_reflections,
    aggregate_rotations,
    aggregate_slot_reflections,
    aggregate_slot_rotations,
    drop_implied_planes,
)
from symmetrynet.detect import REFINE_METHODS, axes_from_planes, refine_symmetries
from symmetrynet.engine.checkpoint import (
    checkpoint_contents,
    dataclass_from_dict,
    load_checkpoint,
    shipped_weights,
)
from symmetrynet.geometry import Reflection, Rotation, Symmetry
from symmetrynet.model import (
    TYPE_BOTH,
    TYPE_REFLECTION,
    TYPE_ROTATION,
    ModelConfig,
    PointPredictions,
    SymmetryNet,
)
from symmetrynet.segment import (
    SUPPORT,
    Segmentation,
    follow_supports,
    label_pixels,
    point_supports,
    segments_of,
)
from symmetrynet.verify import FreeSpace, VerificationConfig, verify
from ycb_tools.observation import check_inputs, observe_object

logger = logging.getLogger(__name__)

CHECKPOINT_KIND = "symmetrynet"
PRETRAINED = Path(__file__).parent / "weights" / "symmetrynet_ycb.pt"
"""The shipped weights: trained on rendered frames of the 21 YCB-Video objects, then fine-tuned
on realistic renders of them and procedural shapes (README, "SymmetryNet model card";
``scripts/train_symnet_release.sh`` reproduces them)."""


@dataclass
class PredictConfig:
    """Inference settings (saved in checkpoints with the training config).

    Attributes:
        num_points: points sampled from the mask.
        crop_size: side of the resized RGB crop.
        min_points: fewest valid depth pixels in the mask.
        depth_gate: metres; > 0: only the mask's points within this distance of its median
            depth (:func:`ycb_tools.observation.gate_depth`: a real mask's edges hold the
            background's depth; the real mustard bottle's points span half a metre), unless
            fewer than ``min_points`` are left; 0: all of them. The shipped network with 0.1
            against 0 (best F1 reflection / rotation, scored on all of the mask's points):
            31 real development frames 0.790 / 0.895 against 0.758 / 0.718, random-look
            renders 0.687 / 0.886 against 0.704 / 0.897 (the network shipped before, 1 cm
            caps: real 0.740 / 0.865 against 0.677 / 0.686, held-out realistic renders
            0.522 / 0.784 against 0.531 / 0.784; the 21-object network both were fine-tuned
            from: real 0.741 / 0.600 against 0.487 / 0.065).
        verify: run the visibility-based verification.
        refine: move each aggregated symmetry to the nearest local minimum of the observed
            points' truncated nearest-neighbour residual before verification
            (:func:`symmetrynet.detect.refine_symmetries`). Measured on 150 held-out rendered
            objects (an early model): best F1 0.21 -> 0.50 (reflections), 0.23 -> 0.41
            (rotations, Nelder-Mead); point-to-plane about 6 ms per symmetry on one core.
        refine_cap: metres; in the refinement of a plane, the cost of a moved point that
            lands in seen-empty space (the verification's margin and window), and the
            largest truncation. 5 mm rather than 1 cm (the network shipped before, best F1
            reflection, rotations the same): 31 real development frames 0.755 against 0.740,
            held-out realistic renders 0.566 against 0.521, random-look renders 0.673
            against 0.625 (tuning sets: 0.641 against 0.633, 0.654 against 0.611).
        refine_axis_cap: metres; the same for a rotation axis, and an axis from a plane. At
            5 mm the realistic renders' rotation best F1 fell from 0.784 to 0.767 (a tuning
            set: 0.814 to 0.780); 1 cm keeps it.
        refine_occluded: the distance of any other moved point to the nearest observed one
            is truncated at this fraction of the cap: on a partial view a true
            symmetry carries most points out of sight, where they say nothing. Measured on
            432 held-out rendered objects of ``data_val`` (the shipped network, verification
            on), reflection best F1: 0.62 with 1 (no look at the depth image), 0.65 at 0.5,
            0.68 at 0.2 to 0.3, 0.65 at 0.1; 0.3 rather than 0.25 for real sensor noise
            (on the 12 planes of the real frames, 0.64 at 0.3, 0.55 at 0.25).
        refine_confidence: multiply each refined symmetry's confidence by how well the
            observed points support it (1 - cost / cap).
        plane_axes: with ``refine``, also take each refined plane's normal through the
            predicted centre for a continuous axis, kept when the observed surface turns onto
            itself (:func:`symmetrynet.detect.axes_from_planes`); such an axis drops no plane.
        plane_axis_support: the share of turned points that must land within 2.5 mm of the
            surface.
        refine_min_confidence: aggregated symmetries less confident than this are kept as
            aggregated, not refined (on the real development frames and 186 held-out
            rendered objects, 0.05 leaves every best F1 as it was; 0.15 lost rotations).
        refine_method: ``"point-to-plane"`` (least squares along the observed surface's
            normals, then kept only if it lowers the cost above) or ``"nelder-mead"`` (on
            that cost); :func:`symmetrynet.detect.refine_symmetries`.
        refine_sample, refine_iterations, refine_evaluations: the points the refinement runs
            on, its point-to-plane rounds and its Nelder-Mead evaluations a symmetry;
            plane_axis_sample, plane_axis_iterations: the points an axis from a plane is
            refined (and its support counted) on, and its point-to-plane rounds (the plane
            is refined already: one round polishes the axis).
    """

    num_points: int = 1000
    crop_size: int = 160
    min_points: int = 50
    depth_gate: float = 0.1
    verify: bool = True
    refine: bool = True
    refine_cap: float = 0.005
    refine_axis_cap: float = 0.01
    refine_occluded: float = 0.3
    refine_confidence: bool = False
    refine_method: str = "point-to-plane"
    refine_min_confidence: float = 0.05
    refine_sample: int = 600
    refine_iterations: int = 4
    refine_evaluations: int = 80
    plane_axes: bool = True
    plane_axis_support: float = 0.45
    plane_axis_sample: int = 150
    plane_axis_iterations: int = 1
    aggregation: AggregationConfig = field(default_factory=AggregationConfig)
    verification: VerificationConfig = field(default_factory=VerificationConfig)

    def __post_init__(self) -> None:
        if self.refine_method not in REFINE_METHODS:
            raise ValueError(
                f"refine_method must be one of {REFINE_METHODS}, got {self.refine_method!r}"
            )
        if not 0.0 <= self.refine_min_confidence <= 1.0:
            raise ValueError(
                f"refine_min_confidence must be in [0, 1], got {self.refine_min_confidence}"
            )
        if not 0.0 <= self.depth_gate < math.inf:
            raise ValueError(f"depth_gate must be >= 0 metres, got {self.depth_gate}")
        for name in ("refine_iterations", "plane_axis_iterations"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")


@dataclass
class Candidates:
    """Per-point candidate symmetries of one object (numpy), per output slot.

    Attributes:
        centre: (3,) the predicted symmetry centre (median over points of P_i + (C - P_i)^).
        ref_points: (N, Mr, 3) a point of each candidate plane (the centre, or each point's
            foot with ``anchor="foot"``); ref_normals: (N, Mr, 3); ref_conf: (N, Mr).
        rot_points, rot_axes: (N, Ma, 3); rot_conf: (N, Ma); rot_order_probs: (N, Ma, R).
    """

    centre: np.ndarray
    ref_points: np.ndarray
    ref_normals: np.ndarray
    ref_conf: np.ndarray
    rot_points: np.ndarray
    rot_axes: np.ndarray
    rot_conf: np.ndarray
    rot_order_probs: np.ndarray


def predict_config_from_dict(d: dict) -> PredictConfig:
    """A :class:`PredictConfig` from its ``asdict`` form (a checkpoint's ``config["predict"]``);
    fields it lacks take their defaults, unknown ones raise ValueError."""
    d = dict(d)
    agg = dataclass_from_dict(AggregationConfig, d.pop("aggregation", {}))
    ver = dataclass_from_dict(VerificationConfig, d.pop("verification", {}))
    return dataclass_from_dict(PredictConfig, {**d, "aggregation": agg, "verification": ver})


def _np(x: torch.Tensor) -> np.ndarray:
    return x.double().cpu().numpy()


def candidates(
    points: torch.Tensor, pred: PointPredictions, anchor: str = "centre"
) -> list[Candidates]:
    """Candidates of each of the B samples of points (B, N, 3) and their predictions (one
    :class:`Candidates` per sample, arrays (N, M, ...)): per point and slot a plane with the
    predicted normal and an axis with the predicted direction, through the predicted centre
    (``anchor="centre"``) or through P_i + foot (``"foot"``); confidence = slot presence x
    probability of the type."""
    if anchor not in ANCHORS:
        raise ValueError(f"anchor must be one of {ANCHORS}, got {anchor!r}")
    with torch.no_grad():
        type_p = torch.softmax(pred.type_logits, dim=-1)
        p_ref = (type_p[..., TYPE_REFLECTION] + type_p[..., TYPE_BOTH])[..., None]
        p_rot = (type_p[..., TYPE_ROTATION] + type_p[..., TYPE_BOTH])[..., None]
        ref_conf = torch.sigmoid(pred.ref_presence) * p_ref  # (B, N, Mr)
        rot_conf = torch.sigmoid(pred.rot_presence) * p_rot
        centre = (points + pred.centre).median(dim=1).values  # (B, 3)
        if anchor == "centre":
            ref_pts = centre[:, None, None].expand_as(pred.ref_normal)
            rot_pts = centre[:, None, None].expand_as(pred.rot_axis)
        else:
            ref_pts = points[:, :, None] + pred.ref_foot
            rot_pts = points[:, :, None] + pred.rot_foot
        order = torch.softmax(pred.rot_order, dim=-1)
    return [
        Candidates(
            centre=_np(centre[b]),
            ref_points=_np(ref_pts[b]),
            ref_normals=_np(pred.ref_normal[b]),
            ref_conf=_np(ref_conf[b]),
            rot_points=_np(rot_pts[b]),
            rot_axes=_np(pred.rot_axis[b]),
            rot_conf=_np(rot_conf[b]),
            rot_order_probs=_np(order[b]),
        )
        for b in range(points.shape[0])
    ]


def _slot_anchor(anchors: np.ndarray, conf: np.ndarray) -> np.ndarray:
    """(M, 3): per slot, the confidence-weighted mean of the points' anchors (N, M, 3)."""
    w = conf + 1e-12
    return (anchors * w[..., None]).sum(0) / w.sum(0)[:, None]


def aggregate(points: np.ndarray, cand: Candidates, config: AggregationConfig) -> list[Symmetry]:
    """Symmetries of one object of points (N, 3) metres (reflections then rotations), with
    confidences, from its candidates, by the configured method (:mod:`symmetrynet.aggregate`)."""
    n = len(points)
    out: list[Symmetry] = []
    if config.method == "slot":
        if cand.ref_conf.size:
            anchor = _slot_anchor(cand.ref_points, cand.ref_conf)
            out += aggregate_slot_reflections(
                points, anchor, cand.ref_normals, cand.ref_conf, config
            )
        if cand.rot_conf.size:
            anchor = _slot_anchor(cand.rot_points, cand.rot_conf)
            out += aggregate_slot_rotations(
                points, anchor, cand.rot_axes, cand.rot_conf, cand.rot_order_probs, config
            )
        return out
    if cand.ref_conf.size:
        out += aggregate_reflections(
            points, cand.ref_points.reshape(-1, 3), cand.ref_normals.reshape(-1, 3),
            cand.ref_conf.reshape(-1), num_points=n, config=config,
        )  # fmt: skip
    if cand.rot_conf.size:
        r = cand.rot_order_probs.shape[-1]
        out += aggregate_rotations(
            points, cand.rot_points.reshape(-1, 3), cand.rot_axes.reshape(-1, 3),
            cand.rot_conf.reshape(-1), cand.rot_order_probs.reshape(-1, r),
            num_points=n, config=config,
        )  # fmt: skip
    return out


def frame_free_space(
    depth: np.ndarray | None, K: np.ndarray | None, config: PredictConfig
) -> FreeSpace | None:
    """The seen-empty space of a depth image (H, W) metres with intrinsics K (3, 3), as
    ``config``'s refinement and verification use it (its margin and window); None when
    neither runs or there is no image. One serves every object of the frame."""
    if not (config.refine or config.verify) or depth is None or K is None:
        return None
    return FreeSpace(depth, K, config.verification.margin, config.verification.window)


def _refine_settings(config: PredictConfig, free: FreeSpace | None, cap: float) -> dict[str, Any]:
    """The keyword arguments of :func:`symmetrynet.detect.refine_symmetries` that ``config``
    sets (the sample and the plane axes' rounds aside), at ``cap`` metres (``refine_cap`` for
    planes, ``refine_axis_cap`` for axes)."""
    return {
        "cap": cap,
        "weigh_confidence": config.refine_confidence,
        "free_space": free,
        "occluded": config.refine_occluded,
        "evaluations": config.refine_evaluations,
        "method": config.refine_method,
        "iterations": config.refine_iterations,
    }


def refine_aggregated(
    points: np.ndarray, found: list[Symmetry], config: PredictConfig, free: FreeSpace | None
) -> list[Symmetry]:
    """The aggregated symmetries of an object of points (N, 3), each of confidence >=
    ``config.refine_min_confidence`` refined against the points and the free space ``free``
    (planes at ``config.refine_cap``, axes at ``config.refine_axis_cap``), the others kept as
    they are, in their places."""
    worth = [i for i, s in enumerate(found)
             if (s.confidence or 0.0) >= config.refine_min_confidence]  # fmt: skip
    out = list(found)
    for kind, cap in ((Reflection, config.refine_cap), (Rotation, config.refine_axis_cap)):
        some = [i for i in worth if isinstance(found[i], kind)]
        if not some:
            continue
        refined = refine_symmetries(points, [found[i] for i in some], sample=config.refine_sample,
                                    **_refine_settings(config, free, cap))  # fmt: skip
        for i, s in zip(some, refined, strict=True):
            out[i] = s
    return out


def refined_plane_axes(
    points: np.ndarray,
    found: list[Symmetry],
    centre: np.ndarray,
    config: PredictConfig,
    free: FreeSpace | None,
) -> list[Rotation]:
    """The continuous axes the refined planes among ``found`` point at, through the predicted
    ``centre`` (3,) (:func:`symmetrynet.detect.axes_from_planes` with ``config``'s settings;
    the axes refined at ``config.refine_axis_cap``)."""
    refine = {**_refine_settings(config, free, config.refine_axis_cap),
              "iterations": config.plane_axis_iterations}  # fmt: skip
    return axes_from_planes(points, found, centre, config.plane_axis_support,
                            sample=config.plane_axis_sample, **refine)  # fmt: skip


def postprocess(
    points: np.ndarray,
    cand: Candidates,
    depth: np.ndarray | None,
    K: np.ndarray | None,
    config: PredictConfig,
    free_space: FreeSpace | None = None,
) -> list[Symmetry]:
    """One object's symmetries from its candidates: aggregated, refined on the observed
    points (N, 3) when ``config.refine``, the planes implied by a continuous rotation dropped
    (``config.aggregation.drop_implied``), then verified against the depth image (H, W, metres)
    with intrinsics K (3, 3) when ``config.verify`` (and a depth image is given). The
    refinement counts points carried into the image's seen-empty space as misfits (see
    ``PredictConfig.refine_occluded``); with ``config.plane_axes`` the axes the refined planes
    point at are added after the implied planes are dropped. ``free_space``: the image's
    :func:`frame_free_space`, built once for all the objects of a frame (else here)."""
    found = aggregate(points, cand, config.aggregation)
    free = free_space if free_space is not None else frame_free_space(depth, K, config)
    extra: list[Rotation] = []
    if config.refine and found:
        found = refine_aggregated(points, found, config, free)
        if config.plane_axes:
            extra = refined_plane_axes(points, found, cand.centre, config, free)
    if config.aggregation.drop_implied:
        found = drop_implied_planes(found)
    found += extra
    if config.verify and free is not None:
        found = verify(found, points, depth, K, config.verification, free_space=free)
    return found


class SymmetryPredictor:
    """A trained SymmetryNet with its inference settings."""

    def __init__(
        self, model: SymmetryNet, config: PredictConfig | None = None, device: str = "cpu"
    ):
        self.model = model.to(device).eval()
        self.config = config or PredictConfig()
        self.device = torch.device(device)

    @classmethod
    def from_checkpoint(cls, path: str | Path, device: str = "cpu") -> SymmetryPredictor:
        """Load a ``symnet train`` checkpoint (``weights_only=True``)."""
        data = load_checkpoint(path, CHECKPOINT_KIND, map_location=device)
        with checkpoint_contents(path):
            model = SymmetryNet(ModelConfig(**data["config"]["model"]))
            model.load_state_dict(data["model"])
            config = predict_config_from_dict(data["config"].get("predict", {}))
        return cls(model, config, device)

    @classmethod
    def pretrained(cls, device: str = "cpu") -> SymmetryPredictor:
        """The shipped SymmetryNet (:data:`PRETRAINED`), with its inference settings."""
        path = shipped_weights(PRETRAINED, "SymmetryNet weights", "a symnet train checkpoint")
        return cls.from_checkpoint(path, device)

    @classmethod
    def load(
        cls,
        checkpoint: str | Path | None,
        device: str = "cpu",
        verify: bool = True,
        depth_gate: float | None = None,
    ) -> SymmetryPredictor:
        """The checkpoint's predictor, or the shipped one when ``checkpoint`` is None; with
        ``verify`` False the visibility verification is switched off; ``depth_gate``
        (metres, 0 = off) replaces the checkpoint's :attr:`PredictConfig.depth_gate`."""
        if checkpoint is None:
            predictor = cls.pretrained(device)
        else:
            predictor = cls.from_checkpoint(checkpoint, device)
        predictor.config.verify = predictor.config.verify and verify
        if depth_gate is not None:
            predictor.config = replace(predictor.config, depth_gate=depth_gate)
        return predictor

    def predict(
        self,
        rgb: np.ndarray,
        depth: np.ndarray,
        mask: np.ndarray,
        K: np.ndarray,
        seed: int = 0,
    ) -> list[Symmetry]:
        """Symmetries (camera frame) of the object under ``mask``, each with ``confidence``.

        Args:
            rgb: (H, W, 3) uint8; depth: (H, W) metres (0 = missing); mask: (H, W) bool;
            K: (3, 3) intrinsics; seed: of the point sampling.

        Raises:
            ValueError: bad inputs (named), or fewer valid depth points than ``min_points``.
        """
        obs, cand, depth, K = self._run(rgb, depth, mask, K, seed)
        return postprocess(obs.points, cand, depth, K, self.config)

    def segment(
        self,
        rgb: np.ndarray,
        depth: np.ndarray,
        mask: np.ndarray,
        K: np.ndarray,
        seed: int = 0,
        support: float = SUPPORT,
    ) -> Segmentation:
        """:meth:`predict`'s symmetries and the segments of ``mask`` whose points support the
        same of them (symmetry-induced segmentation, :mod:`symmetrynet.segment`; ``support``:
        the largest RMS dense distance, over the RMS radius of the points, of a supporting
        prediction). Inputs as :meth:`predict`: rgb (H, W, 3) uint8, depth (H, W) metres,
        mask (H, W) bool, K (3, 3); the segmentation's labels are (H, W).

        Raises:
            ValueError: as :meth:`predict`.
        """
        obs, cand, depth, K = self._run(rgb, depth, mask, K, seed)
        found = postprocess(obs.points, cand, depth, K, self.config)
        voted = aggregate(obs.points, cand, self.config.aggregation)
        supports = point_supports(obs.points, cand, voted, support)
        supports = follow_supports(obs.points, voted, supports, found)
        point_labels, segments = segments_of(supports)
        labels = label_pixels(np.asarray(mask, bool), obs.rows, obs.cols, point_labels)
        return Segmentation(found, segments, point_labels, labels)

    def _run(self, rgb, depth, mask, K, seed: int):
        """(observation, candidates, checked depth, checked K) of one object."""
        if mask is None:
            raise ValueError("mask is required: (H, W) bool, the object's pixels")
        rgb, depth, checked, K = check_inputs(rgb, depth, mask, K)
        mask = np.asarray(checked)
        cfg = self.config
        obs = observe_object(
            rgb, depth, K, mask, cfg.num_points, cfg.crop_size, np.random.default_rng(seed),
            min_points=cfg.min_points, depth_gate=cfg.depth_gate,
        )  # fmt: skip
        points = torch.from_numpy(obs.points).float()[None].to(self.device)
        with torch.no_grad():
            pred = self.model(
                torch.from_numpy(obs.img)[None].to(self.device),
                points,
                torch.from_numpy(obs.choose)[None].to(self.device),
                matches=False,
            )
        cand = candidates(points, pred, cfg.aggregation.anchor)[0]
        return obs, cand, depth, K
