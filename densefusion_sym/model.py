"""DenseFusion-sym: PoseNet and PoseRefineNet with SymmetryNet as the symmetry-feature
provider, in one module so that the three training modes share one forward pass.

Modes (``sym``):
- ``"none"``: plain DenseFusion, no SymmetryNet.
- ``"frozen"``: a trained SymmetryNet, kept in eval mode and out of the graph.
- ``"joint"``: SymmetryNet trained with the pose networks; the pose loss reaches it through the
  differentiable features (:mod:`densefusion_sym.symfeatures`).

Which symmetry features the pose networks get follows their :class:`PoseNetConfig`: the
summary vector (``sym_input``, the paper's design), every point's own slot features
(``sym_point_input``), or both.

Conventions: camera frame, metres; points (B, N, 3); class indices 0-based (class id - 1).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from densefusion_sym.pose import Pose, select
from densefusion_sym.posenet import PoseNet, PoseNetConfig, PoseOutput, PoseRefineNet
from densefusion_sym.symfeatures import (
    SymmetryPointFeatures,
    SymmetrySummary,
    point_features,
    summarize,
)
from symmetrynet.model import PointPredictions, SymmetryNet

SYM_MODES = ("none", "frozen", "joint")
SYM_FEATURES = ("points", "summary", "both", "embedding")
"""How SymmetryNet's predictions enter the pose networks: every point's own slot features
through a per-point MLP (the default), the summary vector through an MLP (the paper's
design), both, or (a control) every point's hidden SymmetryNet feature instead of the
symmetry outputs (:attr:`~symmetrynet.model.PointPredictions.feature`)."""


@dataclass
class PointEmbedding:
    """SymmetryNet's per-point hidden features as the pose networks' per-point input (the
    ``"embedding"`` design): the same in every frame, since they are not geometric.

    Attributes:
        feature: (B, N, F).
    """

    feature: torch.Tensor

    def in_frame(self, R: torch.Tensor) -> PointEmbedding:
        """The same features whatever the frame R (B, 3, 3)."""
        return self

    def detach(self) -> PointEmbedding:
        return PointEmbedding(self.feature.detach())

    def vector(self) -> torch.Tensor:
        """(B, N, F)."""
        return self.feature


@dataclass
class EstimatorOutput:
    """One forward pass of the estimator.

    Attributes:
        dense: PoseNet's per-point predictions.
        pose: (B) the most confident point's pose.
        best: (B,) that point's index.
        symmetry: SymmetryNet's point-wise predictions, or None (mode "none").
        summary: their summary, or None (also when the networks take no summary).
        point_features: every point's symmetry features (or SymmetryNet's hidden features,
            design "embedding"), or None (also when the networks take none per point).
    """

    dense: PoseOutput
    pose: Pose
    best: torch.Tensor
    symmetry: PointPredictions | None
    summary: SymmetrySummary | None
    point_features: SymmetryPointFeatures | PointEmbedding | None = None


class DenseFusionSym(nn.Module):
    """The pose estimator, its refiner and (unless mode "none") SymmetryNet."""

    def __init__(
        self,
        config: PoseNetConfig,
        sym: str,
        symnet: SymmetryNet | None = None,
        embedding: bool = False,
    ):
        """``embedding``: the per-point input is SymmetryNet's hidden feature of each point
        (``config.sym_point_input`` = :data:`~symmetrynet.model.FEATURE_DIM`), not its
        symmetry outputs."""
        super().__init__()
        if sym not in SYM_MODES:
            raise ValueError(f"sym must be one of {SYM_MODES}, got {sym!r}")
        if (sym == "none") != (symnet is None):
            need = "takes no" if sym == "none" else "needs a"
            raise ValueError(f"mode {sym!r} {need} SymmetryNet")
        if sym != "none" and not (config.sym_input or config.sym_point_input):
            raise ValueError(
                "PoseNetConfig.sym_input or sym_point_input must be set when symmetry features "
                "are on"
            )
        self.sym, self.embedding = sym, embedding
        self.posenet = PoseNet(config)
        self.refiner = PoseRefineNet(config)
        self.symnet = symnet
        if sym == "frozen" and symnet is not None:
            symnet.requires_grad_(False)

    def train(self, mode: bool = True) -> DenseFusionSym:
        super().train(mode)
        if self.sym == "frozen" and self.symnet is not None:
            self.symnet.eval()
        return self

    def forward(
        self,
        img: torch.Tensor,
        points: torch.Tensor,
        choose: torch.Tensor,
        class_index: torch.Tensor,
        matches: bool = False,
    ) -> EstimatorOutput:
        """img (B, 3, S, S), points (B, N, 3), choose (B, N), class_index (B,) 0-based.
        ``matches``: also compute SymmetryNet's counterpart heat maps (its training loss)."""
        pred = summary = None
        features: SymmetryPointFeatures | PointEmbedding | None = None
        vector = per_point = None
        cfg = self.posenet.config
        if self.symnet is not None:
            with torch.set_grad_enabled(self.sym == "joint" and torch.is_grad_enabled()):
                pred = self.symnet(img, points, choose, matches=matches and self.sym == "joint")
                all_points = point_features(pred)
                if cfg.sym_input:
                    summary = summarize(points, pred, all_points)
                    vector = summary.vector()
                if cfg.sym_point_input:
                    if self.embedding:
                        assert pred.feature is not None
                        features = PointEmbedding(pred.feature)
                    else:
                        features = all_points
                    per_point = features.vector()
        dense = self.posenet(img, points, choose, class_index, vector, per_point)
        best = dense.confidence.argmax(dim=1)
        pose = Pose(select(dense.R, best), select(dense.translation, best))
        return EstimatorOutput(dense, pose, best, pred, summary, features)

    def refine_step(
        self,
        points: torch.Tensor,
        output: EstimatorOutput,
        class_index: torch.Tensor,
        pose: Pose,
    ) -> Pose:
        """One refinement of ``pose`` (R (B, 3, 3), t (B, 3)) of points (B, N, 3): the cloud
        and the symmetry features are carried into the estimate's frame, the refiner predicts
        the residual, and the poses compose as T_est @ T_r. The estimate, the PoseNet
        embedding and the symmetry features enter detached (DenseFusion)."""
        pose = pose.detach()
        local = pose.inverse_apply(points)
        vector = per_point = None
        if output.summary is not None:
            vector = output.summary.detach().in_frame(pose.R).vector()
        if output.point_features is not None:
            per_point = output.point_features.detach().in_frame(pose.R).vector()
        embedding = output.dense.embedding.detach()
        residual = self.refiner(local, embedding, class_index, vector, per_point)
        return pose.compose(residual)

    @torch.no_grad()
    def estimate(
        self,
        img: torch.Tensor,
        points: torch.Tensor,
        choose: torch.Tensor,
        class_index: torch.Tensor,
        iterations: int,
    ) -> tuple[EstimatorOutput, Pose]:
        """Inference: the forward pass and its pose after ``iterations`` refinements, under
        no_grad (the caller sets eval mode). Shapes as in :meth:`forward`: img (B, 3, S, S),
        points (B, N, 3), choose (B, N), class_index (B,); the pose R (B, 3, 3), t (B, 3)."""
        output = self(img, points, choose, class_index)
        pose = output.pose
        for _ in range(iterations):
            pose = self.refine_step(points, output, class_index, pose)
        return output, pose

    def estimator_parameters(self) -> list[nn.Parameter]:
        """What the estimator stage trains: PoseNet, and SymmetryNet in mode "joint"."""
        params = list(self.posenet.parameters())
        if self.sym == "joint" and self.symnet is not None:
            params += list(self.symnet.parameters())
        return params
