"""Fixtures of the symmetrynet tests: two rendered datasets, run configs, shared runs."""

from __future__ import annotations

import copy
import importlib.util
import json
import os
from dataclasses import dataclass
from pathlib import Path

import pytest
import torch
from torch.utils.data import DataLoader

from densefusion_sym.config import TrainConfig as PoseTrainConfig
from symmetrynet.config import TrainConfig
from symmetrynet.model import ModelConfig
from symmetrynet.train import train
from ycb_tools.batch import Batch, collate
from ycb_tools.dataset import PoseDataset, SampleConfig

PROJECT = Path(__file__).resolve().parents[2]
WORKER = PROJECT / "tests" / "workers" / "ddp_train.py"
"""The torchrun worker of the data-parallel tests."""

SMALL = ModelConfig(color_channels=16, global_dim=64, embed_dim=8)
"""The SymmetryNet of the network tests (``symnet_data``)."""
TINY = ModelConfig(color_channels=16, global_dim=32, embed_dim=4)
"""The SymmetryNet of the engine tests (``engine_data``)."""


# ------------------------------------------------------------------ the network tests' data


@pytest.fixture(scope="session")
def symnet_data(tmp_path_factory, render_dataset) -> Path:
    """6 rendered frames of 5 objects (seed 5)."""
    names = ("003_cracker_box", "005_tomato_soup_can", "024_bowl", "025_mug", "061_foam_brick")
    return render_dataset(tmp_path_factory.mktemp("symnet") / "data", names, 6, 5)


@pytest.fixture(scope="session")
def symnet_batch(symnet_data: Path) -> Batch:
    """One shuffled batch of 4 training samples of ``symnet_data`` (96 points each)."""
    lists = [(symnet_data, symnet_data / "image_sets" / "train.txt")]
    ds = PoseDataset(lists, SampleConfig(num_points=96))
    torch.manual_seed(0)
    return next(iter(DataLoader(ds, batch_size=4, shuffle=True, collate_fn=collate)))


@pytest.fixture(scope="session")
def symnet_config(symnet_data: Path):
    """``(out, **fields) -> TrainConfig``: one epoch of batches of 4 on ``symnet_data`` with
    the small network, 96 points, at most 8 validation objects, on the CPU."""
    root = symnet_data

    def make(out: Path, **kw) -> TrainConfig:
        cfg = TrainConfig(
            data=str(root), train_list=str(root / "image_sets/train.txt"),
            val_list=str(root / "image_sets/test.txt"), out=str(out), epochs=1, batch_size=4,
            lr=1e-3, max_val_samples=8, device="cpu", model=SMALL, **kw,
        )  # fmt: skip
        cfg.predict.num_points = 96
        return cfg

    return make


@dataclass
class TrainedRun:
    """A finished ``symmetrynet.train.train`` run: its config, returned summary and folder."""

    cfg: TrainConfig
    summary: dict
    folder: Path


def _trained(symnet_config, tmp_path_factory, name: str, **model) -> TrainedRun:
    folder = tmp_path_factory.mktemp(name) / "run"
    cfg = symnet_config(folder)
    cfg.model = ModelConfig(**{**SMALL.__dict__, **model})
    summary = train(copy.deepcopy(cfg))
    return TrainedRun(cfg, summary, folder)


@pytest.fixture(scope="session")
def symnet_run(symnet_config, tmp_path_factory) -> TrainedRun:
    """One epoch of the small network on ``symnet_data`` (``last.pt``, ``best.pt``, log)."""
    return _trained(symnet_config, tmp_path_factory, "symnet_run")


@pytest.fixture(scope="session")
def symnet_ablation_run(symnet_config, tmp_path_factory) -> TrainedRun:
    """As ``symnet_run``, without RGB and without the counterpart heat maps."""
    return _trained(
        symnet_config, tmp_path_factory, "symnet_ablation", use_rgb=False, counterparts=False
    )


@pytest.fixture(params=["symnet_run", "symnet_ablation_run"], ids=["full", "ablation"])
def each_symnet_run(request) -> TrainedRun:
    """``symnet_run`` and ``symnet_ablation_run`` in turn."""
    return request.getfixturevalue(request.param)


# ------------------------------------------------------------------- the engine tests' data


@pytest.fixture(scope="session")
def engine_data(tmp_path_factory, render_dataset) -> Path:
    """8 rendered frames of 4 objects (3 train, 5 test; about 10 training objects)."""
    names = ("003_cracker_box", "024_bowl", "025_mug", "061_foam_brick")
    return render_dataset(tmp_path_factory.mktemp("reliability") / "data", names, 8, 3)


@pytest.fixture(scope="session")
def subprocess_env() -> dict:
    """The environment of a training subprocess: one thread, the project importable, no
    torchrun variables inherited."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(PROJECT)}
    for name in ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT"):
        env.pop(name, None)
    return env


@pytest.fixture(scope="session")
def train_args(engine_data: Path):
    """``(out, *extra) -> argv`` of a ``train`` command (either CLI) on ``engine_data``:
    64 points, 64-pixel crops, batches of 2, 5 validation objects, on the CPU."""
    lists = engine_data / "image_sets"

    def make(out: Path, *extra: str) -> list[str]:
        return [
            "train", "--data", str(engine_data), "--train-list", str(lists / "train.txt"),
            "--val-list", str(lists / "test.txt"), "--out", str(out), "--points", "64",
            "--crop-size", "64", "--batch-size", "2", "--max-val", "5", "--device", "cpu",
            *extra,
        ]  # fmt: skip

    return make


@pytest.fixture(scope="session")
def read_log():
    """``run folder -> [record per line of log.jsonl]``."""

    def read(run: Path) -> list[dict]:
        return [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]

    return read


@pytest.fixture(scope="session")
def ddp_worker():
    """``tests/workers/ddp_train.py`` as a module (its ``build`` and ``training_set``)."""
    spec = importlib.util.spec_from_file_location("ddp_train", WORKER)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def pose_config(engine_data: Path):
    """``(out, **fields) -> densefusion_sym TrainConfig``: 2 epochs (the refiner from epoch 1)
    of the joint mode on ``engine_data``, batches of 2, ``last.pt`` every 2 steps."""
    lists = engine_data / "image_sets"

    def make(out: Path, **kw) -> PoseTrainConfig:
        values = dict(
            data=str(engine_data), train_list=str(lists / "train.txt"),
            val_list=str(lists / "test.txt"), out=str(out), sym="joint", epochs=2,
            batch_size=2, lr=1e-3, num_points=64, num_model_points=100, crop_size=64,
            max_val_samples=4, device="cpu", checkpoint_every=2,
        )  # fmt: skip
        cfg = PoseTrainConfig(**{**values, **kw})
        cfg.symnet_model = TINY
        cfg.schedule.refine_start_epoch = 1
        return cfg

    return make


@pytest.fixture(scope="session")
def bf16_symnet_run(engine_data: Path, tmp_path_factory) -> Path:
    """The folder of 2 epochs of SymmetryNet under bf16 autocast on the CPU, lr 1e-3 halved
    after every epoch (no validation set)."""
    out = tmp_path_factory.mktemp("bf16") / "s"
    cfg = TrainConfig(
        data=str(engine_data), train_list=str(engine_data / "image_sets/train.txt"),
        out=str(out), epochs=2, batch_size=2, device="cpu", model=TINY, amp="bf16", lr=1e-3,
        lr_step_epochs=1, lr_gamma=0.5,
    )  # fmt: skip
    cfg.predict.num_points, cfg.predict.crop_size = 64, 64
    train(cfg)
    return out
