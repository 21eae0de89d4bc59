"""The typed batch of :class:`ycb_tools.dataset.PoseDataset` samples that both trainers read.

Conventions: camera frame (x right, y down, z forward), metres; class ids 1-based; shapes
with B samples, N points, M model points, S the crop side, Kr / Ka the reflection / rotation
slots of :class:`ycb_tools.dataset.SampleConfig`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import torch
from torch.utils.data import default_collate


@dataclass
class Batch:
    """B samples of (frame, object), collated.

    Attributes:
        points: (B, N, 3) float32 observed points, metres.
        choose: (B, N) int64 index of each point's pixel in the flattened resized crop.
        pixel_rc: (B, N, 2) int64 (row, col) of each point in its frame.
        img: (B, 3, S, S) float32 ImageNet-normalised RGB crop.
        box: (B, 4) int64 crop (rmin, rmax, cmin, cmax) in the frame, end-exclusive.
        model_points: (B, M, 3) float32 model-frame points, metres.
        target: (B, M, 3) float32 the model points under the GT pose, metres.
        R: (B, 3, 3) float32 and t: (B, 3) float32 metres, the GT pose (object to camera).
        class_id: (B,) int64, 1-based.
        ref_point, ref_normal: (B, Kr, 3) float32 GT planes (point, unit normal); unused slots 0.
        ref_valid: (B, Kr) bool, the slots that hold a plane.
        rot_point, rot_axis: (B, Ka, 3) float32 GT axes (point, unit direction).
        rot_order: (B, Ka) int64, 0 = continuous, k >= 2 = discrete.
        rot_valid: (B, Ka) bool, the slots that hold an axis.
        frame: the B frame names.
        index: (B,) int64 index of each sample in its dataset.
    """

    points: torch.Tensor
    choose: torch.Tensor
    pixel_rc: torch.Tensor
    img: torch.Tensor
    box: torch.Tensor
    model_points: torch.Tensor
    target: torch.Tensor
    R: torch.Tensor
    t: torch.Tensor
    class_id: torch.Tensor
    ref_point: torch.Tensor
    ref_normal: torch.Tensor
    ref_valid: torch.Tensor
    rot_point: torch.Tensor
    rot_axis: torch.Tensor
    rot_order: torch.Tensor
    rot_valid: torch.Tensor
    frame: list[str]
    index: torch.Tensor

    def __len__(self) -> int:
        return len(self.points)

    def to(self, device: torch.device | str) -> Batch:
        """The batch with every tensor on ``device`` (the names stay)."""
        moved = {
            f.name: getattr(self, f.name).to(device)
            for f in dataclasses.fields(self)
            if isinstance(getattr(self, f.name), torch.Tensor)
        }
        return dataclasses.replace(self, **moved)


def collate(samples: Sequence[Mapping]) -> Batch:
    """The DataLoader ``collate_fn`` of :class:`ycb_tools.dataset.PoseDataset`: its item
    dicts stacked into a :class:`Batch`."""
    return Batch(**default_collate(list(samples)))
