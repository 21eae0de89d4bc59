"""SymmetryPredictor: symmetries of an object from one RGB-D image and its mask.

Pipeline: sample points from the mask (as in training), run :class:`SymmetryNet`, turn every
point's slot outputs into candidate symmetries with confidences, cluster them (DBSCAN,
:mod:`symmetrynet.aggregate`) and drop those that move observed points into seen-empty space
(:mod:`symmetrynet.verify`). Conventions: camera frame, metres; depth in metres (0 = missing);
K the 3x3 intrinsics; class-agnostic (no class id is needed).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from symmetrynet.aggregate import AggregationConfig, aggregate_reflections, aggregate_rotations
from symmetrynet.checkpoint import checkpoint_contents, load_checkpoint
from symmetrynet.geometry import Symmetry
from symmetrynet.model import (
    TYPE_BOTH,
    TYPE_REFLECTION,
    TYPE_ROTATION,
    ModelConfig,
    PointPredictions,
    SymmetryNet,
)
from symmetrynet.verify import VerificationConfig, verify
from ycb_tools.camera import PLAUSIBLE_DEPTH, check_intrinsics
from ycb_tools.dataset import observe_object

logger = logging.getLogger(__name__)

CHECKPOINT_KIND = "symmetrynet"
MIN_PLAUSIBLE_DEPTH, MAX_PLAUSIBLE_DEPTH = PLAUSIBLE_DEPTH
"""Metres; a median depth in the mask outside this range is taken for wrong units."""


@dataclass
class PredictConfig:
    """Inference settings (saved in checkpoints with the training config).

    Attributes:
        num_points: points sampled from the mask.
        crop_size: side of the resized RGB crop.
        min_points: fewest valid depth pixels in the mask.
        verify: run the visibility-based verification.
    """

    num_points: int = 1000
    crop_size: int = 160
    min_points: int = 50
    verify: bool = True
    aggregation: AggregationConfig = field(default_factory=AggregationConfig)
    verification: VerificationConfig = field(default_factory=VerificationConfig)


@dataclass
class Candidates:
    """Per-point candidate symmetries of one object, every slot flattened (numpy).

    Attributes:
        ref_points, ref_normals: (N * Mr, 3); ref_conf: (N * Mr,).
        rot_points, rot_axes: (N * Ma, 3); rot_conf: (N * Ma,); rot_order: (N * Ma, R).
    """

    ref_points: np.ndarray
    ref_normals: np.ndarray
    ref_conf: np.ndarray
    rot_points: np.ndarray
    rot_axes: np.ndarray
    rot_conf: np.ndarray
    rot_order: np.ndarray


def candidates(points: torch.Tensor, pred: PointPredictions) -> list[Candidates]:
    """Candidates of each sample: a plane through P_i + foot with the predicted normal, an
    axis through P_i + foot; confidence = slot presence x probability of the symmetry type."""
    with torch.no_grad():
        type_p = torch.softmax(pred.type_logits, dim=-1)
        p_ref = (type_p[..., TYPE_REFLECTION] + type_p[..., TYPE_BOTH])[..., None]
        p_rot = (type_p[..., TYPE_ROTATION] + type_p[..., TYPE_BOTH])[..., None]
        ref_conf = torch.sigmoid(pred.ref_presence) * p_ref  # (B, N, Mr)
        rot_conf = torch.sigmoid(pred.rot_presence) * p_rot
        ref_pts = points[:, :, None] + pred.ref_foot
        rot_pts = points[:, :, None] + pred.rot_foot
        order = torch.softmax(pred.rot_order, dim=-1)
    out = []
    for b in range(points.shape[0]):
        out.append(
            Candidates(
                ref_points=ref_pts[b].reshape(-1, 3).double().cpu().numpy(),
                ref_normals=pred.ref_normal[b].reshape(-1, 3).double().cpu().numpy(),
                ref_conf=ref_conf[b].reshape(-1).double().cpu().numpy(),
                rot_points=rot_pts[b].reshape(-1, 3).double().cpu().numpy(),
                rot_axes=pred.rot_axis[b].reshape(-1, 3).double().cpu().numpy(),
                rot_conf=rot_conf[b].reshape(-1).double().cpu().numpy(),
                rot_order=order[b].reshape(-1, order.shape[-1]).double().cpu().numpy(),
            )
        )
    return out


def aggregate(points: np.ndarray, cand: Candidates, config: AggregationConfig) -> list[Symmetry]:
    """Clustered symmetries of one object (reflections then rotations), with confidences."""
    n = len(points)
    out: list[Symmetry] = []
    if len(cand.ref_conf):
        out += aggregate_reflections(
            points, cand.ref_points, cand.ref_normals, cand.ref_conf, num_points=n, config=config
        )
    if len(cand.rot_conf):
        out += aggregate_rotations(
            points, cand.rot_points, cand.rot_axes, cand.rot_conf, cand.rot_order,
            num_points=n, config=config,
        )  # fmt: skip
    return out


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
    where = "in the image"
    if mask is not None:
        mask = np.asarray(mask)
        if mask.shape != depth.shape:
            raise ValueError(f"mask must be (H, W) = {depth.shape}, got {mask.shape}")
        mask = mask.astype(bool)
        if not mask.any():
            raise ValueError("mask is empty")
        where = "inside the mask"
    valid = depth[depth > 0] if mask is None else depth[mask & (depth > 0)]
    if valid.size == 0:
        raise ValueError(f"depth is zero everywhere {where}")
    median = float(np.median(valid))
    if not MIN_PLAUSIBLE_DEPTH <= median <= MAX_PLAUSIBLE_DEPTH:
        units = "millimetres or raw sensor units" if median > MAX_PLAUSIBLE_DEPTH else "too small"
        raise ValueError(
            f"depth {where} has median {median:.4g} m, outside {MIN_PLAUSIBLE_DEPTH:g} to "
            f"{MAX_PLAUSIBLE_DEPTH:g} m ({units}?); pass metres (raw values / depth scale)"
        )
    return rgb, depth, mask, check_intrinsics(K, "K")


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
        from symmetrynet.config import predict_config_from_dict

        data = load_checkpoint(path, CHECKPOINT_KIND, map_location=device)
        with checkpoint_contents(path):
            model = SymmetryNet(ModelConfig(**data["config"]["model"]))
            model.load_state_dict(data["model"])
            config = predict_config_from_dict(data["config"].get("predict", {}))
        return cls(model, config, device)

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
        rgb, depth, mask, K = check_inputs(rgb, depth, mask, K)
        cfg = self.config
        obs = observe_object(
            rgb, depth, K, mask, cfg.num_points, cfg.crop_size, np.random.default_rng(seed),
            min_points=cfg.min_points,
        )  # fmt: skip
        points = torch.from_numpy(obs.points).float()[None].to(self.device)
        with torch.no_grad():
            pred = self.model(
                torch.from_numpy(obs.img)[None].to(self.device),
                points,
                torch.from_numpy(obs.choose)[None].to(self.device),
                matches=False,
            )
        found = aggregate(obs.points, candidates(points, pred)[0], cfg.aggregation)
        if cfg.verify:
            found = verify(found, obs.points, depth, K, cfg.verification)
        return found
