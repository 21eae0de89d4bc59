"""Training samples: a torch Dataset over (frame, object) pairs of YCB-Video roots.

Each sample is one object of one frame: N points back-projected from valid depth inside the
object's mask, the RGB crop of the mask's box (DenseFusion's border rounding) resized to a fixed
size, the points' pixel indices in that resized crop, the model points, the GT pose and the GT
symmetries in the camera frame.

Conventions: metres; camera frame; pose x_cam = R x_model + t; class ids 1-based; the
symmetries are padded to fixed slot counts with a validity mask so that batches collate.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from ycb_tools import registry
from ycb_tools.files import write_bytes_atomic
from ycb_tools.frame import Frame
from ycb_tools.observation import observe_object
from ycb_tools.reader import YCBVideo, read_list
from ycb_tools.registry import SymmetryAnnotation

logger = logging.getLogger(__name__)


@dataclass
class SampleConfig:
    """How samples are drawn.

    Attributes:
        num_points: points per sample (N); fewer valid pixels are wrap-padded.
        min_points: pairs with fewer valid depth pixels in the mask are left out of the index.
        num_model_points: model points per sample (M), drawn from ``points.xyz``.
        crop_size: side of the resized square RGB crop, pixels.
        color_jitter: brightness/contrast/saturation 0.2, hue 0.05 (DenseFusion's values).
        translation_noise: uniform +-metres added to the cloud and the GT translation; 0 = off.
        roll_deg: uniform +-degrees of rotation of the cloud, the GT pose and the symmetries
            about the camera's optical axis (what a camera rolled by that angle would see;
            the crop and each point's pixel stay, so every point keeps its colour); 0 = off.
        max_reflections: reflection slots in the padded GT symmetry arrays.
        max_rotations: rotation slots in the padded GT symmetry arrays.
        skip_over_slots: objects whose classes have more symmetries than these slots are left
            out of the index (counted in ``over_slots``, logged); False: such a sample is
            refused, named, when drawn.
        depth_gate: > 0: only the mask's points within this many metres of its median depth
            (:func:`ycb_tools.observation.gate_depth`); 0 = all of them.
    """

    num_points: int = 1000
    min_points: int = 50
    num_model_points: int = 500
    crop_size: int = 160
    color_jitter: bool = True
    translation_noise: float = 0.03
    roll_deg: float = 0.0
    max_reflections: int = registry.MAX_REFLECTIONS
    max_rotations: int = registry.MAX_ROTATIONS
    skip_over_slots: bool = False
    depth_gate: float = 0.0

    def __post_init__(self) -> None:
        if self.depth_gate < 0:
            raise ValueError(f"depth_gate must be >= 0 metres, got {self.depth_gate}")
        if self.num_points < 1:
            raise ValueError(f"num_points must be >= 1, got {self.num_points}")
        if self.min_points < 1:
            raise ValueError(f"min_points must be >= 1, got {self.min_points}")
        if self.num_model_points < 1:
            raise ValueError(f"num_model_points must be >= 1, got {self.num_model_points}")
        if self.crop_size < 8:
            raise ValueError(f"crop_size must be >= 8 pixels, got {self.crop_size}")
        if not 0 <= self.roll_deg <= 180:
            raise ValueError(f"roll_deg must be in [0, 180] degrees, got {self.roll_deg}")
        if not 0 <= self.translation_noise <= 0.5:
            raise ValueError(
                f"translation_noise must be in [0, 0.5] m, got {self.translation_noise}"
            )

    def without_augmentation(self) -> SampleConfig:
        plain = {"color_jitter": False, "translation_noise": 0.0, "roll_deg": 0.0}
        return SampleConfig(**{**asdict(self), **plain})


def optical_axis_rotation(angle: float) -> np.ndarray:
    """(3, 3) rotation by ``angle`` radians about the camera's z axis (the optical axis)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def padded_symmetries(
    annotation: SymmetryAnnotation, max_reflections: int, max_rotations: int
) -> dict[str, np.ndarray]:
    """Fixed-size arrays of a (camera-frame) annotation: ``ref_point``, ``ref_normal``
    (Kr, 3) and ``ref_valid`` (Kr,), ``rot_point``, ``rot_axis`` (Ka, 3), ``rot_order`` and
    ``rot_valid`` (Ka,), Kr / Ka = ``max_reflections`` / ``max_rotations``; unused slots are
    zero and ``*_valid`` False."""
    if annotation.num_reflections > max_reflections or annotation.num_rotations > max_rotations:
        raise ValueError(
            f"annotation has {annotation.num_reflections} reflections and "
            f"{annotation.num_rotations} rotations; slots are {max_reflections}/{max_rotations}"
        )
    nr, na = annotation.num_reflections, annotation.num_rotations
    out = {
        "ref_point": np.zeros((max_reflections, 3), np.float32),
        "ref_normal": np.zeros((max_reflections, 3), np.float32),
        "ref_valid": np.arange(max_reflections) < nr,
        "rot_point": np.zeros((max_rotations, 3), np.float32),
        "rot_axis": np.zeros((max_rotations, 3), np.float32),
        "rot_order": np.zeros(max_rotations, np.int64),
        "rot_valid": np.arange(max_rotations) < na,
    }
    out["ref_point"][:nr] = annotation.reflection_points
    out["ref_normal"][:nr] = annotation.reflection_normals
    out["rot_point"][:na] = annotation.rotation_points
    out["rot_axis"][:na] = annotation.rotation_axes
    out["rot_order"][:na] = annotation.rotation_orders
    return out


def _no_symmetries() -> SymmetryAnnotation:
    empty = np.zeros((0, 3))
    return SymmetryAnnotation(empty, empty, empty, empty, np.zeros(0, np.int64))


@dataclass(frozen=True)
class Source:
    """One dataset root and the list of its frames to use."""

    root: Path
    list_file: Path


class PoseDataset(Dataset):
    """(frame, object) samples from one or more YCB-Video roots (real and synthetic mixed).

    Args:
        sources: (root, list file) pairs; list entries name frames of that root.
        config: sampling and augmentation settings.
        augment: apply the config's augmentation (switch off for validation).
        index_cache: optional JSON file keeping the (frame, class, valid points) index, so that
            a large list is scanned once.

    Each item is a dict: ``points`` (N, 3) float32, ``choose`` (N,) int64 indices into the
    flattened resized crop, ``pixel_rc`` (N, 2) int64 (row, col) in the frame, ``img``
    (3, S, S) float32 ImageNet-normalised RGB crop, ``box`` (4,) int64 crop (rmin, rmax, cmin,
    cmax), ``model_points`` (M, 3) and ``target`` (M, 3) (model points under the GT pose),
    ``R`` (3, 3), ``t`` (3,), ``class_id`` int64 (1-based), the padded camera-frame
    symmetries of :func:`padded_symmetries`, ``frame`` (str) and ``index`` int64.
    """

    def __init__(
        self,
        sources: Sequence[tuple[str | Path, str | Path]],
        config: SampleConfig | None = None,
        augment: bool = True,
        index_cache: str | Path | None = None,
    ):
        if not sources:
            raise ValueError("sources is empty: give at least one (root, list file) pair")
        self.config = config or SampleConfig()
        self.augment = augment
        self.sources = [Source(Path(r), Path(f)) for r, f in sources]
        self.datasets = [YCBVideo(s.root) for s in self.sources]
        self.index = self._build_index(Path(index_cache) if index_cache else None)
        self.seed: int | None = None
        self.epoch = 0
        if not self.index:
            raise ValueError(
                f"no (frame, object) pair has {self.config.min_points} valid depth points "
                f"in {[str(s.list_file) for s in self.sources]}"
            )

    def _scan(self) -> list[tuple[int, str, int, int]]:
        cfg = self.config
        entries, left_out, over = [], 0, 0
        for k, (source, dataset) in enumerate(zip(self.sources, self.datasets, strict=True)):
            for name in read_list(source.list_file):
                frame = dataset.frame(name)
                for class_id in frame.class_ids:
                    if cfg.skip_over_slots and self._over_slots(dataset, class_id):
                        over += 1
                        continue
                    count = int(frame.valid_mask(class_id).sum())
                    if count >= cfg.min_points:
                        entries.append((k, frame.name, class_id, count))
                    else:
                        left_out += 1
        logger.info(
            "indexed %d (frame, object) pairs; left out %d with fewer than %d valid points",
            len(entries),
            left_out,
            cfg.min_points,
        )
        if over:
            logger.warning(
                "left out %d (frame, object) pairs whose objects have more symmetries than "
                "the %d reflection / %d rotation slots",
                over,
                cfg.max_reflections,
                cfg.max_rotations,
            )
        self.left_out = left_out
        self.over_slots = over
        return entries

    def _over_slots(self, dataset: YCBVideo, class_id: int) -> bool:
        """Whether the class has more symmetries than the padded arrays' slots."""
        sym = self.symmetries(dataset, class_id)
        cfg = self.config
        return sym.num_reflections > cfg.max_reflections or sym.num_rotations > cfg.max_rotations

    def _build_index(self, cache: Path | None) -> list[tuple[int, str, int, int]]:
        key = {
            "sources": [[str(s.root.resolve()), str(s.list_file.resolve())] for s in self.sources],
            "min_points": self.config.min_points,
            "slots": [self.config.max_reflections, self.config.max_rotations],
            "skip_over_slots": self.config.skip_over_slots,
        }
        if cache is not None and cache.exists():
            stored = json.loads(cache.read_text())
            if stored.get("key") == key:
                self.left_out = stored["left_out"]
                self.over_slots = stored.get("over_slots", 0)
                return [tuple(e) for e in stored["entries"]]
            logger.info("index cache %s is for other sources; rescanning", cache)
        entries = self._scan()
        if cache is not None:
            data = {
                "key": key,
                "left_out": self.left_out,
                "over_slots": self.over_slots,
                "entries": entries,
            }
            write_bytes_atomic(cache, json.dumps(data).encode())
        return entries

    def __len__(self) -> int:
        return len(self.index)

    def symmetries(self, dataset: YCBVideo, class_id: int) -> SymmetryAnnotation:
        """Model-frame annotation of a class (:meth:`YCBVideo.symmetries`: the root's own
        table, else the registry); none if neither has it."""
        found = dataset.symmetries(class_id)
        return _no_symmetries() if found is None else found

    def __getitem__(self, i: int) -> dict:
        k, name, class_id, _ = self.index[i]
        dataset = self.datasets[k]
        frame = dataset.frame(name)
        if self.seed is None:
            # A generator per item, seeded from torch: reproducible under torch.manual_seed
            # and different in every DataLoader worker and epoch.
            rng = np.random.default_rng(int(torch.randint(0, 2**62, ()).item()))
        else:
            # Keyed by (seed, epoch, item): the same sample in any process, worker or rank,
            # and after a resume.
            rng = np.random.default_rng([self.seed, self.epoch, i])
        return self.sample(frame, dataset, class_id, rng, index=i)

    def set_epoch(self, epoch: int, seed: int | None = None) -> None:
        """Key each item's randomness (points, augmentation) to ``(seed, epoch, index)``
        instead of the torch generator of the process; ``seed`` None keeps the current one."""
        if seed is not None:
            self.seed = int(seed)
        if self.seed is None:
            raise ValueError("set_epoch needs a seed the first time")
        self.epoch = int(epoch)

    def sample(
        self,
        frame: Frame,
        dataset: YCBVideo,
        class_id: int,
        rng: np.random.Generator,
        index: int = -1,
    ) -> dict:
        """Build the sample of one object of a frame (see the class docstring)."""
        cfg = self.config
        try:
            obs = observe_object(
                frame.rgb,
                frame.depth,
                frame.K,
                frame.label == class_id,
                cfg.num_points,
                cfg.crop_size,
                rng,
                min_points=cfg.min_points,
                jitter=self.augment and cfg.color_jitter,
                depth_gate=cfg.depth_gate,
            )
        except ValueError as e:
            raise ValueError(f"{frame.name}: class {class_id}: {e}") from None
        points, rows, cols = obs.points, obs.rows, obs.cols
        rmin, rmax, cmin, cmax = obs.box

        R, t = frame.R(class_id), frame.t(class_id).copy()
        if self.augment and cfg.translation_noise > 0:
            noise = rng.uniform(-cfg.translation_noise, cfg.translation_noise, 3)
            points = points + noise
            t = t + noise
        model = dataset.model_points(class_id)
        replace = len(model) < cfg.num_model_points
        model = model[rng.choice(len(model), cfg.num_model_points, replace=replace)]
        if self.augment and cfg.roll_deg > 0:
            roll = optical_axis_rotation(np.deg2rad(rng.uniform(-cfg.roll_deg, cfg.roll_deg)))
            points, R, t = points @ roll.T, roll @ R, roll @ t
        target = model @ R.T + t
        sym = self.symmetries(dataset, class_id).to_camera(R, t)

        sample = {
            "points": torch.from_numpy(points.astype(np.float32)),
            "choose": torch.from_numpy(obs.choose),
            "pixel_rc": torch.from_numpy(np.stack([rows, cols], axis=1).astype(np.int64)),
            "img": torch.from_numpy(obs.img),
            "box": torch.tensor([rmin, rmax, cmin, cmax], dtype=torch.int64),
            "model_points": torch.from_numpy(model.astype(np.float32)),
            "target": torch.from_numpy(target.astype(np.float32)),
            "R": torch.from_numpy(R.astype(np.float32)),
            "t": torch.from_numpy(t.astype(np.float32)),
            "class_id": torch.tensor(class_id, dtype=torch.int64),
            "frame": frame.name,
            "index": torch.tensor(index, dtype=torch.int64),
        }
        padded = padded_symmetries(sym, cfg.max_reflections, cfg.max_rotations)
        sample.update({key: torch.from_numpy(v) for key, v in padded.items()})
        return sample


def make_datasets(
    sources: Sequence[tuple[str | Path, str | Path, str | Path]], sample: SampleConfig
) -> tuple[PoseDataset, PoseDataset | None]:
    """The augmented training set and (when a source has a val list) the plain validation set
    of ``sources``, (root, train list, val list) triples whose frames are mixed (a val list ""
    = no validation frames from that root); each root keeps its own classes, models and
    symmetry table."""
    if not sources:
        raise ValueError("sources is empty: give at least one (root, train list, val list)")
    train = PoseDataset([(root, train_list) for root, train_list, _ in sources], sample)
    vals = [(root, val_list) for root, _, val_list in sources if val_list]
    val = None
    if vals:
        val = PoseDataset(vals, sample.without_augmentation(), augment=False)
    return train, val
