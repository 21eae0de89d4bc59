"""Fixtures of the densefusion_sym tests: inputs, checkpoints, a tiny dataset, one trained run."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest
import torch
from torch.utils.data import DataLoader

from densefusion_sym.config import TrainConfig
from symmetrynet.config import TrainConfig as SymTrainConfig
from symmetrynet.engine.checkpoint import save_checkpoint
from symmetrynet.model import ModelConfig, SymmetryNet
from symmetrynet.predictor import CHECKPOINT_KIND as SYMNET_KIND
from ycb_tools.batch import collate
from ycb_tools.dataset import PoseDataset, SampleConfig
from ycb_tools.reader import YCBVideo

TINY_NAMES = ("003_cracker_box", "024_bowl", "025_mug", "061_foam_brick")
"""The objects of the tiny rendered dataset."""


def small_sym_config() -> ModelConfig:
    """A small SymmetryNet (fast on a CPU): the default slots, narrow features."""
    return ModelConfig(color_channels=16, global_dim=32, embed_dim=4)


@pytest.fixture
def small_sym() -> ModelConfig:
    """A fresh :func:`small_sym_config`."""
    return small_sym_config()


@pytest.fixture(scope="session")
def net_inputs():
    """A function ``(b, n, size=32, seed=0) -> (img, points, choose)``: a random batch of b
    images (b, 3, size, size), clouds (b, n, 3) about 0.8 m in front of the camera and pixel
    indices (b, n)."""

    def make(b: int, n: int, size: int = 32, seed: int = 0):
        g = torch.Generator().manual_seed(seed)
        img = torch.randn(b, 3, size, size, generator=g)
        points = torch.randn(b, n, 3, generator=g) * 0.05 + torch.tensor([0.0, 0.0, 0.8])
        choose = torch.randint(0, size * size, (b, n), generator=g)
        return img, points, choose

    return make


@pytest.fixture(scope="session")
def symnet_checkpoint(tmp_path_factory) -> Path:
    """An untrained small SymmetryNet saved as a ``symnet train`` checkpoint."""
    base = tmp_path_factory.mktemp("symnet_ckpt")
    config = small_sym_config()
    symnet = SymmetryNet(config)
    sym_cfg = SymTrainConfig(model=config)
    return save_checkpoint(
        base / "symnet.pt", SYMNET_KIND, {"config": sym_cfg.to_dict(), "model": symnet.state_dict()}
    )


@pytest.fixture(scope="session")
def tiny(tmp_path_factory, render_dataset, symnet_checkpoint):
    """``(root, symnet checkpoint, batch)``: a small rendered dataset of :data:`TINY_NAMES`
    (5 frames), the checkpoint and one shuffled training batch of 4 samples (64 points)."""
    root = render_dataset(tmp_path_factory.mktemp("dfsym") / "data", TINY_NAMES, 5, 3)
    sample = SampleConfig(num_points=64, num_model_points=100, crop_size=64)
    ds = PoseDataset([(root, root / "image_sets" / "train.txt")], sample)
    torch.manual_seed(0)
    batch = next(iter(DataLoader(ds, batch_size=4, shuffle=True, collate_fn=collate)))
    return root, symnet_checkpoint, batch


def tiny_train_config(
    root: Path, out: Path, sym: str, ckpt: Path | None = None, **kw
) -> TrainConfig:
    """The configuration of a one-epoch CPU run on the tiny dataset (small SymmetryNet)."""
    values = dict(
        data=str(root), train_list=str(root / "image_sets/train.txt"),
        val_list=str(root / "image_sets/test.txt"), out=str(out), sym=sym,
        symnet_checkpoint=str(ckpt or ""), epochs=1, batch_size=4, lr=1e-3, num_points=64,
        num_model_points=100, crop_size=64, max_val_samples=6, device="cpu",
    )  # fmt: skip
    cfg = TrainConfig(**{**values, **kw})
    cfg.symnet_model = small_sym_config()
    return cfg


@pytest.fixture(scope="session")
def train_cfg():
    """:func:`tiny_train_config`: ``(root, out, sym, ckpt=None, **overrides) -> TrainConfig``."""
    return tiny_train_config


@dataclass
class TrainedRun:
    """A joint-mode run on the tiny dataset: one epoch, then resumed for a second (the
    refiner's, ``refine_start_epoch`` 1).

    Attributes:
        root: the dataset; out: the run folder (last.pt, best.pt, log.jsonl).
        first, resumed: what ``train`` returned for the first and the resumed epoch.
    """

    root: Path
    out: Path
    first: dict
    resumed: dict


@pytest.fixture(scope="session")
def trained_run(tmp_path_factory, tiny) -> TrainedRun:
    """The one training run that the train, estimator, evaluate and CLI tests share."""
    from densefusion_sym.train import train

    root, ckpt, _ = tiny
    out = tmp_path_factory.mktemp("dfsym_run") / "run"
    cfg = tiny_train_config(root, out, "joint", ckpt)
    cfg.schedule.refine_start_epoch = 1
    first = train(cfg)
    cfg.epochs = 2
    resumed = train(cfg, resume=True)
    return TrainedRun(root, out, first, resumed)


@pytest.fixture(scope="session")
def trained_estimator(trained_run):
    """The :class:`PoseEstimator` of the trained run's ``last.pt``."""
    from densefusion_sym.estimator import PoseEstimator

    return PoseEstimator.from_checkpoint(trained_run.out / "last.pt")


@pytest.fixture
def sample_frame(ycb_sample_root):
    """The real frame ``0000/000001`` of the YCB-Video sample (fresh arrays each test)."""
    return YCBVideo(ycb_sample_root).frame("0000/000001")
