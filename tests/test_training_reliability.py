"""The trainers at scale and under failure: two gloo processes under torchrun (identical
weights, reduced losses, the CLIs unchanged), a SIGKILLed run resumed to the same weights,
the non-finite-loss stop, mixed precision, and the run options' checks."""

from __future__ import annotations

import importlib.util
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from densefusion_sym.config import TrainConfig as PoseTrainConfig
from densefusion_sym.train import train as train_pose
from symmetrynet import train as symnet_train
from symmetrynet.cli import main as symnet_main
from symmetrynet.config import TrainConfig as SymTrainConfig
from symmetrynet.engine.checkpoint import load_checkpoint
from symmetrynet.engine.distributed import Context, wrap
from symmetrynet.engine.loaders import epoch_loader
from symmetrynet.engine.state import Position, resume_position, rng_state, set_rng_state
from symmetrynet.model import ModelConfig, SymmetryNet
from symmetrynet.predictor import CHECKPOINT_KIND as SYMNET_KIND

PROJECT = Path(__file__).resolve().parents[1]
WORKER = PROJECT / "tests" / "workers" / "ddp_train.py"
NAMES = ("003_cracker_box", "024_bowl", "025_mug", "061_foam_brick")
SMALL = ModelConfig(color_channels=16, global_dim=32, embed_dim=4)


@pytest.fixture(scope="module")
def data(tmp_path_factory, render_dataset) -> Path:
    """8 rendered frames (3 train, 5 test; about 10 training objects)."""
    return render_dataset(tmp_path_factory.mktemp("reliability") / "data", NAMES, 8, 3)


def _env() -> dict:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(PROJECT)}
    for name in ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT"):
        env.pop(name, None)
    return env


def _torchrun(args: list[str], timeout: float = 240) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2"]
    return subprocess.run(
        cmd + args, env=_env(), capture_output=True, text=True, timeout=timeout, cwd=PROJECT
    )


def _train_args(data: Path, out: Path, *extra: str) -> list[str]:
    lists = data / "image_sets"
    return [
        "train", "--data", str(data), "--train-list", str(lists / "train.txt"),
        "--val-list", str(lists / "test.txt"), "--out", str(out), "--points", "64",
        "--crop-size", "64", "--batch-size", "2", "--max-val", "5", "--device", "cpu", *extra,
    ]  # fmt: skip


def _log(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]


def _worker_module():
    spec = importlib.util.spec_from_file_location("ddp_train", WORKER)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("which", ["symnet", "dfsym"])
def test_two_gloo_ranks_hold_identical_weights_and_reduce_the_first_loss(data, tmp_path, which):
    proc = _torchrun([str(WORKER), which, str(data), str(tmp_path), "3", "2"])
    assert proc.returncode == 0, proc.stderr[-3000:]
    r0, r1 = (torch.load(tmp_path / f"rank{r}.pt", weights_only=True) for r in (0, 1))
    # the ranks trained on different samples and still hold the same weights and buffers
    assert set(r0["first_indices"]).isdisjoint(r1["first_indices"])
    assert r0["model"].keys() == r1["model"].keys()
    assert all(torch.equal(r0["model"][k], r1["model"][k]) for k in r0["model"])
    worker = _worker_module()
    fresh, loss, _ = worker.build(which, 4, Context())
    assert any(not torch.equal(v, r0["model"][k]) for k, v in fresh.state_dict().items())
    # the logged first-step loss is the mean over the ranks
    mean = (r0["losses"][0]["total"] + r1["losses"][0]["total"]) / 2
    assert r0["first_reduced"]["total"] == pytest.approx(mean, rel=1e-12)
    assert r1["first_reduced"] == r0["first_reduced"]
    # One process, same seed and global batch of 4: the first step sees the same samples.
    train_set = worker.training_set(data)
    single, _ = epoch_loader(train_set, 4, 0, 0, 0, Context())
    batch4 = next(iter(single))
    assert sorted(batch4.index.tolist()) == sorted(r0["first_indices"] + r1["first_indices"])
    # Its loss on each rank's half (batch norm normalises over each process's own batch
    # without SyncBatchNorm, which torch runs on GPUs only) averages to the reduced loss.
    fresh.train()
    halves = []
    for rank, indices in ((0, r0["first_indices"]), (1, r1["first_indices"])):
        loader, _ = epoch_loader(train_set, 2, 0, 0, 0, Context(rank=rank, world_size=2))
        batch = next(iter(loader))
        assert batch.index.tolist() == indices
        with torch.no_grad():
            halves.append(float(loss(batch.to("cpu"))["total"]))
    assert sum(halves) / 2 == pytest.approx(r0["first_reduced"]["total"], rel=1e-5)


def test_both_train_commands_run_unchanged_under_torchrun(data, tmp_path):
    sym = _torchrun(
        ["-m", "symmetrynet.cli", *_train_args(data, tmp_path / "sym"), "--epochs", "2"]
    )
    assert sym.returncode == 0, sym.stderr[-3000:]
    assert sym.stdout.count("done:") == 1  # rank 0 prints
    log = _log(tmp_path / "sym")
    assert [r["epoch"] for r in log] == [0, 1]  # rank 0 logs, once per epoch
    assert all(r["val"]["objects"] == 5 for r in log)  # both ranks' shares gathered
    state = load_checkpoint(tmp_path / "sym" / "last.pt", SYMNET_KIND)
    assert state["position"]["world_size"] == 2 and state["position"]["epoch"] == 2
    # a run saved by 2 processes at an epoch's end goes on in one
    assert symnet_main(["train", "--resume", str(tmp_path / "sym"), "--epochs", "3"]) == 0
    assert [r["epoch"] for r in _log(tmp_path / "sym")] == [0, 1, 2]

    pose_args = _train_args(data, tmp_path / "pose", "--epochs", "2", "--sym", "joint")
    pose_args += ["--model-points", "100", "--refine-start-epoch", "1"]
    pose = _torchrun(["-m", "densefusion_sym.cli", *pose_args])
    assert pose.returncode == 0, pose.stderr[-3000:]
    log = _log(tmp_path / "pose")
    # the estimator stage, then the refiner stage: DDP with a different set of trained
    # parameters in each
    assert [r["stage"] for r in log] == ["estimator", "refiner"]
    assert all(r["val"]["objects"] == 5 and math.isfinite(r["val"]["distance"]) for r in log)


def _checkpoint_position(path: Path) -> dict | None:
    try:
        return load_checkpoint(path, SYMNET_KIND)["position"]
    except (ValueError, OSError):
        return None


def test_a_killed_run_resumes_to_the_same_weights_as_an_uninterrupted_one(data, tmp_path):
    args = ["--epochs", "4", "--checkpoint-every", "1"]
    symnet = [sys.executable, "-m", "symmetrynet.cli"]
    run = dict(env=_env(), cwd=PROJECT, capture_output=True, text=True, timeout=240)
    full = subprocess.run(symnet + _train_args(data, tmp_path / "full", *args), **run)
    assert full.returncode == 0, full.stderr[-2000:]
    total_steps = _checkpoint_position(tmp_path / "full" / "last.pt")["global_step"]

    killed = tmp_path / "killed"
    proc = subprocess.Popen(
        symnet + _train_args(data, killed, *args),
        env=_env(), cwd=PROJECT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    deadline = time.monotonic() + 240
    while proc.poll() is None and time.monotonic() < deadline:
        position = _checkpoint_position(killed / "last.pt")
        if position and position["global_step"] >= 3:
            proc.send_signal(signal.SIGKILL)
            break
        time.sleep(0.05)
    assert proc.wait(timeout=60) == -signal.SIGKILL, "the run ended before it was killed"
    at_kill = _checkpoint_position(killed / "last.pt")
    assert 3 <= at_kill["global_step"] < total_steps
    # last.pt is whole even when the kill came during a write (its temporary file is then
    # left beside it, and the resumed run removes it)

    resumed = subprocess.run(symnet + ["train", "--resume", str(killed)], **run)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert sorted(p.name for p in killed.iterdir()) == ["best.pt", "last.pt", "log.jsonl"]
    a = load_checkpoint(tmp_path / "full" / "last.pt", SYMNET_KIND)
    b = load_checkpoint(killed / "last.pt", SYMNET_KIND)
    assert a["model"].keys() == b["model"].keys()
    assert all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"])  # bit-identical
    states = (a["optimizer"]["state"].values(), b["optimizer"]["state"].values())
    for sa, sb in zip(*states, strict=True):
        assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert a["position"] == b["position"]
    la, lb = _log(tmp_path / "full"), _log(killed)
    assert [r["epoch"] for r in lb] == [0, 1, 2, 3]
    for ra, rb in zip(la, lb, strict=True):
        assert rb["train"] == pytest.approx(ra["train"], rel=1e-9)
        assert rb["val"] == ra["val"]


def _pose_cfg(data: Path, out: Path, **kw) -> PoseTrainConfig:
    lists = data / "image_sets"
    values = dict(
        data=str(data), train_list=str(lists / "train.txt"), val_list=str(lists / "test.txt"),
        out=str(out), sym="joint", epochs=2, batch_size=2, lr=1e-3, num_points=64,
        num_model_points=100, crop_size=64, max_val_samples=4, device="cpu",
        checkpoint_every=2,
    )  # fmt: skip
    cfg = PoseTrainConfig(**{**values, **kw})
    cfg.symnet_model = SMALL
    cfg.schedule.refine_start_epoch = 1
    return cfg


def test_an_interrupted_pose_run_resumes_mid_epoch_across_the_stage_switch(data, tmp_path):
    train_pose(_pose_cfg(data, tmp_path / "full"))

    class Interrupt(Exception):
        pass

    def stop_in_epoch_1(step: int, total: int, losses: dict) -> None:
        if step == 3 and "refine" in losses:  # epoch 1, the refiner's first epoch
            raise Interrupt

    cfg = _pose_cfg(data, tmp_path / "cut")
    with pytest.raises(Interrupt):
        train_pose(cfg, progress=stop_in_epoch_1)
    state = load_checkpoint(tmp_path / "cut" / "last.pt", "densefusion_sym")
    assert state["position"]["epoch"] == 1 and 0 < state["position"]["step"] < 3
    assert state["schedule"]["refining"]
    train_pose(_pose_cfg(data, tmp_path / "cut"), resume=True)
    a = load_checkpoint(tmp_path / "full" / "last.pt", "densefusion_sym")
    b = load_checkpoint(tmp_path / "cut" / "last.pt", "densefusion_sym")
    assert all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"])
    assert a["schedule"] == b["schedule"] and a["position"] == b["position"]
    assert [r["stage"] for r in _log(tmp_path / "cut")] == ["estimator", "refiner"]


def test_a_non_finite_loss_stops_naming_the_step_and_keeps_the_last_good_checkpoint(
    data, tmp_path, monkeypatch, capsys
):
    calls = {"n": 0}
    real = symnet_train.symmetry_loss

    def failing(*args, **kwargs):
        parts = real(*args, **kwargs)
        calls["n"] += 1
        if calls["n"] == 4:
            parts["total"] = parts["total"] * float("nan")
        return parts

    monkeypatch.setattr(symnet_train, "symmetry_loss", failing)
    run = tmp_path / "run"
    argv = _train_args(data, run, "--epochs", "2", "--checkpoint-every", "1")
    assert symnet_main(argv) == 2
    err = capsys.readouterr().err
    errors = [line for line in err.splitlines() if "error:" in line]  # besides the progress bar
    assert len(errors) == 1 and "Traceback" not in err
    assert errors[0].startswith("symnet train: error: epoch 0 step 3 (global step 3): loss is nan")
    assert errors[0].endswith(f"the last good checkpoint is {run / 'last.pt'}")
    state = load_checkpoint(run / "last.pt", SYMNET_KIND)
    assert state["position"]["global_step"] == 3
    assert all(torch.isfinite(v).all() for v in state["model"].values() if v.is_floating_point())
    assert sorted(p.name for p in run.iterdir()) == ["last.pt"]


def test_bf16_autocast_trains_both_networks_on_cpu_and_the_lr_steps(data, tmp_path):
    cfg = SymTrainConfig(
        data=str(data), train_list=str(data / "image_sets/train.txt"), out=str(tmp_path / "s"),
        epochs=2, batch_size=2, device="cpu", model=SMALL, amp="bf16", lr=1e-3,
        lr_step_epochs=1, lr_gamma=0.5,
    )  # fmt: skip
    cfg.predict.num_points, cfg.predict.crop_size = 64, 64
    symnet_train.train(cfg)
    assert all(math.isfinite(r["train"]["total"]) for r in _log(tmp_path / "s"))
    state = load_checkpoint(tmp_path / "s" / "last.pt", SYMNET_KIND)
    assert state["optimizer"]["param_groups"][0]["lr"] == pytest.approx(0.25e-3)
    pose = _pose_cfg(data, tmp_path / "p", epochs=2, amp="bf16")
    summary = train_pose(pose)
    assert math.isfinite(summary["distance"])
    assert [r["stage"] for r in _log(tmp_path / "p")] == ["estimator", "refiner"]


def test_run_options_are_checked():
    with pytest.raises(ValueError, match="amp must be one of"):
        SymTrainConfig(amp="fp8")
    with pytest.raises(ValueError, match="checkpoint_every must be >= 0"):
        PoseTrainConfig(checkpoint_every=-1)
    with pytest.raises(ValueError, match="workers must be >= 0"):
        SymTrainConfig(workers=-2)
    with pytest.raises(ValueError, match="fp16' needs CUDA"):
        symnet_train.train(SymTrainConfig(amp="fp16", device="cpu"))
    with pytest.raises(ValueError, match="sync_bn needs CUDA"):
        wrap(SymmetryNet(SMALL), Context(rank=0, world_size=2), sync_bn=True)
    # a checkpoint saved mid-epoch by 2 processes resumes only with 2
    state = {"position": Position(epoch=1, step=3, world_size=2, batch_size=4).to_dict()}
    with pytest.raises(ValueError, match="saved mid-epoch by 2 process"):
        resume_position(state, Context(), 4)
    assert resume_position(state, Context(rank=1, world_size=2), 4).step == 3
    at_end = {"position": Position(epoch=2, world_size=2, batch_size=4).to_dict()}
    assert resume_position(at_end, Context(), 8).epoch == 2


def test_epochs_reshuffle_and_ranks_split_the_samples(data):
    train_set = _worker_module().training_set(data)

    def order(epoch: int, rank: int = 0, world: int = 1) -> list[int]:
        loader, _ = epoch_loader(train_set, 1, 0, 0, epoch, Context(rank=rank, world_size=world))
        return [int(i) for b in loader for i in b.index]

    e0, e1 = order(0), order(1)
    assert e0 != e1 and sorted(e0) == sorted(e1) == list(range(len(train_set)))
    assert order(1) == e1  # the same epoch, the same order
    r0, r1 = order(0, 0, 2), order(0, 1, 2)
    assert len(r0) == len(r1) and set(r0) | set(r1) == set(e0)


def test_rng_states_round_trip():
    import random

    import numpy as np

    state = rng_state()
    draws = (torch.rand(3), np.random.rand(3), random.random())  # noqa: NPY002
    set_rng_state(state)
    again = (torch.rand(3), np.random.rand(3), random.random())  # noqa: NPY002
    assert torch.equal(draws[0], again[0]) and np.array_equal(draws[1], again[1])
    assert draws[2] == again[2]
