"""The in-memory YCB-Video frame.

Conventions: metres; depth 0 = missing; class ids 1-based; pose object-to-camera
x_cam = R x_model + t stored as a (3, 4) [R | t] matrix.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Frame:
    """One RGB-D frame with its annotations.

    Attributes:
        name: frame name relative to the root, e.g. ``"data/0048/000001"`` or
            ``"data_syn/000000"``.
        rgb: (H, W, 3) uint8, RGB order (an alpha channel on disk is dropped).
        depth: (H, W) float32, metres, 0 where the sensor has no value.
        label: (H, W) uint8 class id per pixel, 0 = background.
        K: (3, 3) float64 intrinsics of this frame (from its meta file).
        poses: class id -> (3, 4) float64 [R | t], in the meta file's order.
        depth_factor: depth PNG units per metre (``factor_depth``, 10000 for YCB-Video).
        centers: class id -> (2,) projected object centre (u, v) in pixels, when the meta has it.
        camera_pose: (3, 4) ``rotation_translation_matrix`` of real frames, else None.
        boxes: class id -> (x1, y1, x2, y2) pixels from ``-box.txt``, or None when absent.
    """

    name: str
    rgb: np.ndarray
    depth: np.ndarray
    label: np.ndarray
    K: np.ndarray
    poses: dict[int, np.ndarray]
    depth_factor: float = 10000.0
    centers: dict[int, np.ndarray] = field(default_factory=dict)
    camera_pose: np.ndarray | None = None
    boxes: dict[int, tuple[float, float, float, float]] | None = None

    @property
    def class_ids(self) -> tuple[int, ...]:
        """1-based class ids with a pose, in the meta file's order."""
        return tuple(self.poses)

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W)."""
        return self.depth.shape[:2]

    def R(self, class_id: int) -> np.ndarray:
        """(3, 3) rotation of an object."""
        return self.poses[class_id][:, :3]

    def t(self, class_id: int) -> np.ndarray:
        """(3,) translation of an object, metres."""
        return self.poses[class_id][:, 3]

    def mask(self, class_id: int) -> np.ndarray:
        """(H, W) bool: pixels labelled with this class."""
        return self.label == class_id

    def valid_mask(self, class_id: int) -> np.ndarray:
        """(H, W) bool: pixels of this class with a depth value."""
        return (self.label == class_id) & (self.depth > 0)
