"""symmetrynet.engine.distributed: one process, torchrun's environment, two gloo ranks."""

from __future__ import annotations

import math
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from symmetrynet.cli import main as symnet_main
from symmetrynet.engine.checkpoint import load_checkpoint
from symmetrynet.engine.distributed import (
    Context,
    all_finite,
    gather,
    in_group,
    mean_over_ranks,
    setup,
    wrap,
)
from symmetrynet.engine.loaders import epoch_loader
from symmetrynet.model import ModelConfig, SymmetryNet
from symmetrynet.predictor import CHECKPOINT_KIND as SYMNET_KIND

PROJECT = Path(__file__).resolve().parents[3]
SMALL = ModelConfig(color_channels=16, global_dim=32, embed_dim=4)
TORCHRUN_VARIABLES = ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT")


# ------------------------------------------------------------------------- one process


@pytest.fixture
def no_torchrun(monkeypatch) -> pytest.MonkeyPatch:
    """This process without torchrun's environment variables."""
    for name in TORCHRUN_VARIABLES:
        monkeypatch.delenv(name, raising=False)
    return monkeypatch


def test_a_plain_context_is_rank_0_of_1():
    ctx = Context()
    assert (ctx.rank, ctx.world_size, ctx.device) == (0, 1, torch.device("cpu"))
    assert ctx.is_main and not ctx.distributed and not ctx.owns_group


def test_rank_1_of_2_is_distributed_and_not_the_main_process():
    ctx = Context(rank=1, world_size=2)
    assert ctx.distributed and not ctx.is_main


def test_setup_without_torchrun_is_the_single_process(no_torchrun):
    assert setup("cpu") == Context(0, 1, 0, torch.device("cpu"), False)


@pytest.mark.parametrize(
    ("env", "message"),
    [
        ({"WORLD_SIZE": "2", "RANK": "2"}, "RANK=2 does not fit WORLD_SIZE=2"),
        ({"WORLD_SIZE": "0"}, "RANK=0 does not fit WORLD_SIZE=0"),
        ({"WORLD_SIZE": "two"}, "environment variable WORLD_SIZE='two' is not an integer"),
    ],
)
def test_setup_refuses_an_impossible_environment(no_torchrun, env: dict, message: str):
    for name, value in env.items():
        no_torchrun.setenv(name, value)
    with pytest.raises(ValueError, match=message):
        setup("cpu")


def test_the_collectives_of_one_process_are_identities():
    module = torch.nn.Linear(2, 2)
    assert wrap(module, Context()) is module
    values = {"total": 1.5, "ref": 0.25}
    mean = mean_over_ranks(values, Context())
    assert mean == values and mean is not values
    assert gather({"a": 1}, Context()) == [{"a": 1}]


@pytest.mark.parametrize(
    ("value", "finite"),
    [(torch.tensor(1.0), True), (torch.tensor([0.0, math.inf]), False),
     (torch.tensor(math.nan), False)],
)  # fmt: skip
def test_all_finite_of_one_process(value: torch.Tensor, finite: bool):
    assert all_finite(value, Context()) is finite


def test_in_group_returns_the_bodys_result_in_the_processs_context(no_torchrun):
    assert in_group("cpu", lambda ctx: (ctx.rank, ctx.world_size)) == (0, 1)


def test_sync_bn_needs_cuda():
    with pytest.raises(ValueError, match="sync_bn needs CUDA"):
        wrap(SymmetryNet(SMALL), Context(rank=0, world_size=2), sync_bn=True)


# ------------------------------------------------------------- two processes under torchrun


def _torchrun(args: list[str], env: dict, timeout: float = 240) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2"]
    return subprocess.run(
        cmd + args, env=env, capture_output=True, text=True, timeout=timeout, cwd=PROJECT
    )


@pytest.fixture(scope="module", params=["symnet", "dfsym"])
def ranks(request, engine_data, ddp_worker, subprocess_env, tmp_path_factory):
    """(network, rank 0's, rank 1's results) of 3 steps at batch size 2 of the worker in two
    gloo processes: weights, step losses, first loss reduced, first batch's samples."""
    which = request.param
    out = tmp_path_factory.mktemp(f"ddp_{which}")
    worker = ddp_worker.__file__
    proc = _torchrun([worker, which, str(engine_data), str(out), "3", "2"], subprocess_env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    r0, r1 = (torch.load(out / f"rank{r}.pt", weights_only=True) for r in (0, 1))
    return which, r0, r1


def test_the_ranks_train_on_different_samples(ranks):
    _, r0, r1 = ranks
    assert set(r0["first_indices"]).isdisjoint(r1["first_indices"])
    assert len(r0["first_indices"]) == len(r1["first_indices"]) == 2


def test_the_ranks_hold_identical_weights_and_buffers(ranks):
    _, r0, r1 = ranks
    assert r0["model"].keys() == r1["model"].keys()
    assert all(torch.equal(r0["model"][k], r1["model"][k]) for k in r0["model"])


@pytest.fixture(scope="module")
def fresh(ranks, ddp_worker) -> tuple[torch.nn.Module, torch.nn.Module, dict]:
    """(model, loss module, its initial state) of the ranks' network, built in one process as
    every rank builds it."""
    model, loss, _ = ddp_worker.build(ranks[0], 4, Context())
    return model, loss, {k: v.clone() for k, v in model.state_dict().items()}


def test_the_ranks_weights_moved_from_the_start(ranks, fresh):
    _, r0, _ = ranks
    start = fresh[2]
    assert any(not torch.equal(v, r0["model"][k]) for k, v in start.items())


def test_the_logged_first_loss_is_the_mean_over_the_ranks(ranks):
    _, r0, r1 = ranks
    mean = (r0["losses"][0]["total"] + r1["losses"][0]["total"]) / 2
    assert r0["first_reduced"]["total"] == pytest.approx(mean, rel=1e-12)
    assert r1["first_reduced"] == r0["first_reduced"]


def test_one_process_at_the_global_batch_sees_the_same_first_samples(
    ranks, engine_data, ddp_worker
):
    _, r0, r1 = ranks
    single, _ = epoch_loader(ddp_worker.training_set(engine_data), 4, 0, 0, 0, Context())
    batch4 = next(iter(single))
    assert sorted(batch4.index.tolist()) == sorted(r0["first_indices"] + r1["first_indices"])


def test_the_loss_on_each_ranks_half_averages_to_the_reduced_loss(
    ranks, fresh, engine_data, ddp_worker
):
    """Batch norm normalises over each process's own batch without SyncBatchNorm (which torch
    runs on GPUs only): the single-process loss of each rank's half averages to it."""
    _, r0, r1 = ranks
    model, loss, start = fresh
    model.load_state_dict(start)  # the weights every rank started from
    train_set = ddp_worker.training_set(engine_data)
    model.train()
    halves = []
    for rank, indices in ((0, r0["first_indices"]), (1, r1["first_indices"])):
        loader, _ = epoch_loader(train_set, 2, 0, 0, 0, Context(rank=rank, world_size=2))
        batch = next(iter(loader))
        assert batch.index.tolist() == indices
        with torch.no_grad():
            halves.append(float(loss(batch.to("cpu"))["total"]))
    assert sum(halves) / 2 == pytest.approx(r0["first_reduced"]["total"], rel=1e-5)


@pytest.fixture(scope="module")
def symnet_torchrun(train_args, subprocess_env, tmp_path_factory):
    """(process, run folder) of ``symnet train --epochs 2`` in two processes."""
    out = tmp_path_factory.mktemp("torchrun") / "sym"
    proc = _torchrun(["-m", "symmetrynet.cli", *train_args(out), "--epochs", "2"], subprocess_env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc, out


def test_only_rank_0_prints_the_summary(symnet_torchrun):
    proc, _ = symnet_torchrun
    assert proc.stdout.count("done:") == 1


def test_rank_0_logs_once_per_epoch(symnet_torchrun, read_log):
    _, out = symnet_torchrun
    assert [r["epoch"] for r in read_log(out)] == [0, 1]


def test_validation_gathers_both_ranks_shares(symnet_torchrun, read_log):
    _, out = symnet_torchrun
    assert [r["val"]["objects"] for r in read_log(out)] == [5, 5]


def test_the_checkpoint_records_2_processes_at_the_end_of_epoch_2(symnet_torchrun):
    _, out = symnet_torchrun
    state = load_checkpoint(out / "last.pt", SYMNET_KIND)
    assert state["position"]["world_size"] == 2 and state["position"]["epoch"] == 2
    assert state["position"]["step"] == 0


def test_a_run_saved_by_2_processes_at_an_epochs_end_goes_on_in_one(
    symnet_torchrun, tmp_path: Path, read_log
):
    _, out = symnet_torchrun
    moved = tmp_path / "sym"  # a copy: the module's run stays as it was
    shutil.copytree(out, moved)
    assert symnet_main(["train", "--resume", str(moved), "--epochs", "3"]) == 0
    assert [r["epoch"] for r in read_log(moved)] == [0, 1, 2]


@pytest.fixture(scope="module")
def pose_torchrun(train_args, subprocess_env, tmp_path_factory) -> Path:
    """The folder of ``dfsym train`` in two processes: 2 epochs, the refiner from epoch 1."""
    out = tmp_path_factory.mktemp("torchrun") / "pose"
    args = train_args(out, "--epochs", "2", "--sym", "joint", "--model-points", "100")
    proc = _torchrun(
        ["-m", "densefusion_sym.cli", *args, "--refine-start-epoch", "1"], subprocess_env
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out


def test_the_pose_run_trains_the_estimator_then_the_refiner(pose_torchrun, read_log):
    """DDP with a different set of trained parameters in each stage."""
    assert [r["stage"] for r in read_log(pose_torchrun)] == ["estimator", "refiner"]


def test_the_pose_runs_validation_gathers_both_ranks_shares(pose_torchrun, read_log):
    log = read_log(pose_torchrun)
    assert all(r["val"]["objects"] == 5 and math.isfinite(r["val"]["distance"]) for r in log)
