"""densefusion_sym: the symmetry-aware DenseFusion-style 6D pose estimator."""

from densefusion_sym.estimator import ObjectPose, PoseEstimator

__all__ = ["ObjectPose", "PoseEstimator"]
