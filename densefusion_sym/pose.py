"""Pose geometry of the pose network: quaternions to matrices, composing a refinement with an
estimate, carrying a cloud into an estimate's frame, picking the most confident point.

Conventions:
- Units: metres. Rotations are 3x3 matrices acting on column vectors.
- Quaternions are (w, x, y, z) as in ``pytorch_kinematics.transforms``; network outputs are
  normalised here and standardised to w >= 0 where reported.
- Pose: object-to-camera, x_cam = R x_model + t. A point cloud is (..., N, 3) with one point a
  row, so a pose applies as ``points @ R.transpose(-1, -2) + t``.
- Refinement (DenseFusion): the refiner sees the cloud in the current estimate's frame,
  x_est = R_est^T (x_cam - t_est), predicts (R_r, t_r) in that frame, and the new estimate is
  T_est @ T_r: R = R_est R_r, t = R_est t_r + t_est.

All functions are batched over leading dimensions, differentiable and device-agnostic. The
pose arithmetic of :class:`Pose` runs in float32 also inside a mixed-precision (autocast)
region: a bfloat16 product would move a point 0.8 m away by up to 3 mm.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from pytorch_kinematics.transforms import quaternion_to_matrix, standardize_quaternion


@dataclass
class Pose:
    """A batch of poses.

    Attributes:
        R: (..., 3, 3) rotations; t: (..., 3) translations, metres.
    """

    R: torch.Tensor
    t: torch.Tensor

    def apply(self, points: torch.Tensor) -> torch.Tensor:
        """points (..., M, 3) in the object frame -> (..., M, 3) in the camera frame."""
        with _full_precision(points):
            return points @ self.R.transpose(-1, -2) + self.t[..., None, :]

    def inverse_apply(self, points: torch.Tensor) -> torch.Tensor:
        """points (..., M, 3) in the camera frame -> (..., M, 3) in this pose's object frame."""
        with _full_precision(points):
            return (points - self.t[..., None, :]) @ self.R

    def compose(self, refinement: Pose) -> Pose:
        """T_self @ T_refinement: apply the refinement first, then this pose."""
        with _full_precision(self.R):
            R = self.R @ refinement.R.to(self.R.dtype)
            t = (self.R @ refinement.t.to(self.R.dtype)[..., None])[..., 0] + self.t
        return Pose(R, t)

    def detach(self) -> Pose:
        return Pose(self.R.detach(), self.t.detach())

    def quaternion(self) -> torch.Tensor:
        """(..., 4) wxyz with w >= 0."""
        from pytorch_kinematics.transforms import matrix_to_quaternion

        return standardize_quaternion(matrix_to_quaternion(self.R))


def _full_precision(x: torch.Tensor):
    """A region where autocast is off (the tensors' own dtypes are used)."""
    return torch.autocast(x.device.type, enabled=False)


def quaternion_rotation(q: torch.Tensor) -> torch.Tensor:
    """Unnormalised network quaternions (..., 4) wxyz -> rotation matrices (..., 3, 3), at
    least float32 (a bfloat16 network output is widened first)."""
    if q.shape[-1] != 4:
        raise ValueError(f"quaternions must be (..., 4), got {tuple(q.shape)}")
    q = q.float() if q.dtype in (torch.float16, torch.bfloat16) else q
    return quaternion_to_matrix(F.normalize(q, dim=-1, eps=1e-8))


def select(x: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """x (B, N, ...) at one point per sample, index (B,) -> (B, ...)."""
    return x[torch.arange(x.shape[0], device=x.device), index]
