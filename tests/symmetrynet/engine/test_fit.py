"""symmetrynet.engine.fit: steps, epochs, the non-finite-loss stop, the time limit, killed
runs resumed."""

from __future__ import annotations

import contextlib
import io
import math
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch

from densefusion_sym.train import train as train_pose
from symmetrynet import train as symnet_train
from symmetrynet.cli import main as symnet_main
from symmetrynet.engine import fit
from symmetrynet.engine.checkpoint import load_checkpoint
from symmetrynet.engine.distributed import Context
from symmetrynet.engine.fit import non_finite_message, run_epoch, time_limit, train_step
from symmetrynet.engine.state import Position
from symmetrynet.predictor import CHECKPOINT_KIND as SYMNET_KIND

PROJECT = Path(__file__).resolve().parents[3]


# -------------------------------------------------------------------------- steps, epochs


@pytest.mark.parametrize(
    ("value", "message"),
    [(math.nan, "loss is nan"), (math.inf, "loss is inf"), (-math.inf, "loss is -inf"),
     (1.5, "loss is not finite on another rank")],
)  # fmt: skip
def test_the_non_finite_message_names_the_value(value: float, message: str):
    assert non_finite_message(torch.tensor(value)) == message


class _Square(torch.nn.Module):
    """loss(batch) = {"total": (w - batch)^2 * scale, "w": w}, for a weight w of shape ()."""

    def __init__(self, scale: float = 1.0):
        super().__init__()
        self.w = torch.nn.Parameter(torch.tensor(1.0))
        self.scale = scale

    def forward(self, batch: torch.Tensor) -> dict:
        return {"total": (self.w - batch) ** 2 * self.scale, "w": self.w.detach().clone()}


def test_a_step_optimises_the_total_and_returns_the_parts_as_floats():
    model = _Square()
    optimizer = torch.optim.SGD(model.parameters(), lr=0.25)
    parts = train_step(model, model, optimizer, torch.tensor(3.0))
    assert parts == {"total": 4.0, "w": 1.0}
    assert model.training
    assert model.w.item() == pytest.approx(1.0 - 0.25 * 2 * (1.0 - 3.0))  # 2.0


def test_a_non_finite_step_raises_and_steps_nothing():
    model = _Square(scale=math.nan)
    optimizer = torch.optim.SGD(model.parameters(), lr=0.25)
    with pytest.raises(FloatingPointError, match="^loss is nan$"):
        train_step(model, model, optimizer, torch.tensor(3.0))
    assert model.w.item() == 1.0 and model.w.grad is None


def test_an_epoch_returns_the_mean_losses_and_checkpoints_every_n_steps(tmp_path: Path):
    seen, saved = [], []
    position = Position()

    def step(batch: int) -> dict:
        seen.append(batch)
        return {"total": float(batch)}

    def checkpoint() -> None:
        saved.append((position.step, dict(position.totals)))

    means = run_epoch([1, 2, 3, 4, 5], 5, step, position, Context(), tmp_path,
                      checkpoint=checkpoint, every=2)  # fmt: skip
    assert seen == [1, 2, 3, 4, 5] and means == {"total": 3.0}
    assert saved == [(2, {"total": 3.0}), (4, {"total": 10.0})]  # none at the epoch's end
    assert (position.step, position.global_step, position.totals) == (5, 5, {"total": 15.0})


def test_a_resumed_epoch_goes_on_from_the_saved_totals(tmp_path: Path):
    position = Position(epoch=1, step=3, global_step=8, totals={"total": 6.0})
    means = run_epoch([4.0, 5.0], 5, lambda b: {"total": b}, position, Context(), tmp_path)
    assert means == {"total": 3.0}  # (6 + 4 + 5) / 5
    assert (position.step, position.global_step) == (5, 10)


def test_an_epoch_stops_at_a_non_finite_loss_naming_the_step(tmp_path: Path):
    def step(batch: int) -> dict:
        if batch == 2:
            raise FloatingPointError("loss is nan")
        return {"total": 1.0}

    position = Position(epoch=2, global_step=10)
    message = (
        f"epoch 2 step 1 (global step 11): loss is nan; stopped, the last good checkpoint is "
        f"{tmp_path / 'last.pt'}"
    )
    with pytest.raises(FloatingPointError) as raised:
        run_epoch([1, 2, 3], 3, step, position, Context(), tmp_path)
    assert str(raised.value) == message


def test_an_epoch_told_to_stop_checkpoints_where_it_stopped(tmp_path: Path):
    seen, saved, asked = [], [], []
    position = Position()

    def step(batch: int) -> dict:
        seen.append(batch)
        return {"total": float(batch)}

    def stop() -> bool:
        asked.append(position.step)
        return position.step == 2

    def checkpoint() -> None:
        saved.append((position.step, dict(position.totals)))

    run_epoch([1, 2, 3, 4, 5], 5, step, position, Context(), tmp_path,
              checkpoint=checkpoint, every=2, stop=stop)  # fmt: skip
    assert seen == [1, 2] and asked == [1, 2]
    assert saved == [(2, {"total": 3.0})]  # once, though step 2 is also at the interval
    assert (position.step, position.global_step, position.totals) == (2, 2, {"total": 3.0})


def test_the_last_step_of_an_epoch_is_not_asked_to_stop(tmp_path: Path):
    asked, saved = [], []
    position = Position()
    run_epoch([1.0, 2.0], 2, lambda b: {"total": b}, position, Context(), tmp_path,
              checkpoint=lambda: saved.append(1), stop=lambda: not asked.append(1))  # fmt: skip
    assert asked == [1] and position.step == 1 and saved == [1]  # stopped after step 1 of 2
    position = Position()
    means = run_epoch([1.0], 1, lambda b: {"total": b}, position, Context(), tmp_path,
                      stop=lambda: pytest.fail("asked at the epoch's end"))  # fmt: skip
    assert means == {"total": 1.0} and position.step == 1


def test_a_time_limit_says_whether_its_seconds_have_passed():
    assert time_limit(0.0, Context()) is None
    assert time_limit(1e-9, Context())() is True
    assert time_limit(3600.0, Context())() is False


# ------------------------------------------------------------------ the non-finite-loss stop


@pytest.fixture(scope="module")
def nan_run(train_args, tmp_path_factory) -> SimpleNamespace:
    """``symnet train --epochs 2 --checkpoint-every 1`` whose 4th loss is NaN: the exit
    code, stderr and the run folder."""
    calls = {"n": 0}
    real = symnet_train.symmetry_loss

    def failing(*args, **kwargs):
        parts = real(*args, **kwargs)
        calls["n"] += 1
        if calls["n"] == 4:
            parts["total"] = parts["total"] * float("nan")
        return parts

    run = tmp_path_factory.mktemp("nan") / "run"
    err = io.StringIO()
    with pytest.MonkeyPatch.context() as monkeypatch, contextlib.redirect_stderr(err):
        monkeypatch.setattr(symnet_train, "symmetry_loss", failing)
        code = symnet_main(train_args(run, "--epochs", "2", "--checkpoint-every", "1"))
    return SimpleNamespace(code=code, err=err.getvalue(), run=run)


def test_a_non_finite_loss_exits_2(nan_run):
    assert nan_run.code == 2


def test_a_non_finite_loss_says_which_step_and_the_last_good_checkpoint(nan_run):
    errors = [line for line in nan_run.err.splitlines() if "error:" in line]  # not the bar
    assert len(errors) == 1 and "Traceback" not in nan_run.err
    assert errors[0].startswith("symnet train: error: epoch 0 step 3 (global step 3): loss is nan")
    assert errors[0].endswith(f"the last good checkpoint is {nan_run.run / 'last.pt'}")


def test_a_non_finite_loss_keeps_the_last_good_checkpoint(nan_run):
    state = load_checkpoint(nan_run.run / "last.pt", SYMNET_KIND)
    assert state["position"]["global_step"] == 3
    assert all(torch.isfinite(v).all() for v in state["model"].values() if v.is_floating_point())


def test_nothing_is_saved_after_a_non_finite_loss(nan_run):
    assert sorted(p.name for p in nan_run.run.iterdir()) == ["last.pt"]


# ------------------------------------------------------------------- a SIGKILLed run resumed


def _checkpoint_position(path: Path) -> dict | None:
    try:
        return load_checkpoint(path, SYMNET_KIND)["position"]
    except (ValueError, OSError):
        return None


@pytest.fixture(scope="module")
def killed(train_args, subprocess_env, tmp_path_factory) -> SimpleNamespace:
    """4 epochs of ``symnet train --checkpoint-every 1`` run through (``full``), and run again
    (``killed``), SIGKILLed after its 3rd step's checkpoint (``at_kill``: its position then)
    and resumed; ``total_steps``: the full run's."""
    base = tmp_path_factory.mktemp("killed")
    args = ["--epochs", "4", "--checkpoint-every", "1"]
    symnet = [sys.executable, "-m", "symmetrynet.cli"]
    run = dict(env=subprocess_env, cwd=PROJECT, capture_output=True, text=True, timeout=240)
    full = subprocess.run(symnet + train_args(base / "full", *args), **run)
    assert full.returncode == 0, full.stderr[-2000:]
    total_steps = _checkpoint_position(base / "full" / "last.pt")["global_step"]

    folder = base / "killed"
    proc = subprocess.Popen(
        symnet + train_args(folder, *args),
        env=subprocess_env, cwd=PROJECT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    deadline = time.monotonic() + 240
    while proc.poll() is None and time.monotonic() < deadline:
        position = _checkpoint_position(folder / "last.pt")
        if position and position["global_step"] >= 3:
            proc.send_signal(signal.SIGKILL)
            break
        time.sleep(0.05)
    assert proc.wait(timeout=60) == -signal.SIGKILL, "the run ended before it was killed"
    # last.pt is whole even when the kill came during a write (its temporary file is then
    # left beside it, and the resumed run removes it)
    at_kill = _checkpoint_position(folder / "last.pt")
    resumed = subprocess.run(symnet + ["train", "--resume", str(folder)], **run)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    return SimpleNamespace(
        full=base / "full", killed=folder, at_kill=at_kill, total_steps=total_steps
    )


def test_the_run_was_killed_between_its_first_and_last_step(killed):
    assert 3 <= killed.at_kill["global_step"] < killed.total_steps


def test_the_resumed_run_leaves_only_its_files(killed):
    assert sorted(p.name for p in killed.killed.iterdir()) == ["best.pt", "last.pt", "log.jsonl"]


def test_the_resumed_weights_are_bit_identical_to_the_uninterrupted_ones(killed):
    a = load_checkpoint(killed.full / "last.pt", SYMNET_KIND)
    b = load_checkpoint(killed.killed / "last.pt", SYMNET_KIND)
    assert a["model"].keys() == b["model"].keys()
    assert all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"])


def test_the_resumed_optimiser_state_is_the_uninterrupted_ones(killed):
    a = load_checkpoint(killed.full / "last.pt", SYMNET_KIND)
    b = load_checkpoint(killed.killed / "last.pt", SYMNET_KIND)
    states = (a["optimizer"]["state"].values(), b["optimizer"]["state"].values())
    for sa, sb in zip(*states, strict=True):
        assert all(torch.equal(sa[k], sb[k]) for k in sa)


def test_the_resumed_position_is_the_uninterrupted_ones(killed):
    a = load_checkpoint(killed.full / "last.pt", SYMNET_KIND)
    b = load_checkpoint(killed.killed / "last.pt", SYMNET_KIND)
    assert a["position"] == b["position"]
    assert b["position"]["global_step"] == killed.total_steps


def test_the_resumed_log_is_the_uninterrupted_ones(killed, read_log):
    la, lb = read_log(killed.full), read_log(killed.killed)
    assert [r["epoch"] for r in lb] == [0, 1, 2, 3]
    for ra, rb in zip(la, lb, strict=True):
        assert rb["train"] == pytest.approx(ra["train"], rel=1e-9)
        assert rb["val"] == ra["val"]


# ------------------------------------------- an interrupted pose run resumed mid-epoch


class _Interrupt(Exception):
    pass


def _stop_in_epoch_1(step: int, total: int, losses: dict) -> None:
    if step == 3 and "refine" in losses:  # epoch 1, the refiner's first epoch
        raise _Interrupt


@pytest.fixture(scope="module")
def interrupted_pose(pose_config, tmp_path_factory) -> SimpleNamespace:
    """The pose network's 2 epochs (the refiner from epoch 1) run through (``full``), and run
    again (``cut``), interrupted at step 3 of epoch 1 (``at_cut``: its checkpoint's position
    and schedule then) and resumed."""
    base = tmp_path_factory.mktemp("pose_resume")
    train_pose(pose_config(base / "full"))
    with pytest.raises(_Interrupt):
        train_pose(pose_config(base / "cut"), progress=_stop_in_epoch_1)
    state = load_checkpoint(base / "cut" / "last.pt", "densefusion_sym")
    at_cut = {"position": state["position"], "schedule": state["schedule"]}
    train_pose(pose_config(base / "cut"), resume=True)
    return SimpleNamespace(full=base / "full", cut=base / "cut", at_cut=at_cut)


def test_the_interruption_left_a_mid_epoch_checkpoint_of_the_refiner_stage(interrupted_pose):
    at_cut = interrupted_pose.at_cut
    assert at_cut["position"]["epoch"] == 1 and 0 < at_cut["position"]["step"] < 3
    assert at_cut["schedule"]["refining"]


def test_the_resumed_pose_weights_are_the_uninterrupted_ones(interrupted_pose):
    a = load_checkpoint(interrupted_pose.full / "last.pt", "densefusion_sym")
    b = load_checkpoint(interrupted_pose.cut / "last.pt", "densefusion_sym")
    assert all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"])


def test_the_resumed_pose_schedule_and_position_are_the_uninterrupted_ones(interrupted_pose):
    a = load_checkpoint(interrupted_pose.full / "last.pt", "densefusion_sym")
    b = load_checkpoint(interrupted_pose.cut / "last.pt", "densefusion_sym")
    assert a["schedule"] == b["schedule"] and a["position"] == b["position"]


def test_the_resumed_pose_log_has_both_stages_once(interrupted_pose, read_log):
    assert [r["stage"] for r in read_log(interrupted_pose.cut)] == ["estimator", "refiner"]


def test_a_pose_run_resumed_with_resumable_flags_changes_only_those(
    pose_config, tmp_path: Path, read_log
):
    """One estimator epoch in float32, then ``dfsym train --resume`` to 2 epochs in bf16 with
    the refiner and the lr decay from epoch 1: the second epoch is the refiner's, at the
    decayed lr, the config says bf16, and nothing else of the run's config moved."""
    from densefusion_sym.cli import main as dfsym_main

    cfg = pose_config(tmp_path / "run", epochs=1, checkpoint_every=0)
    cfg.schedule.refine_start_epoch = -1
    train_pose(cfg)
    before = load_checkpoint(tmp_path / "run" / "last.pt", "densefusion_sym")["config"]
    args = ["--epochs", "2", "--amp", "bf16", "--refine-start-epoch", "1"]
    args += ["--decay-start-epoch", "1"]
    assert dfsym_main(["train", "--resume", str(tmp_path / "run"), *args]) == 0
    state = load_checkpoint(tmp_path / "run" / "last.pt", "densefusion_sym")
    after = state["config"]
    assert state["schedule"]["lr"] == pytest.approx(cfg.lr * cfg.schedule.lr_rate)
    refiner_lr = state["optimizers"]["refiner"]["param_groups"][0]["lr"]
    assert refiner_lr == pytest.approx(cfg.lr * cfg.schedule.lr_rate)
    assert [r["stage"] for r in read_log(tmp_path / "run")] == ["estimator", "refiner"]
    assert (after["epochs"], after["amp"]) == (2, "bf16")
    assert after["schedule"]["refine_start_epoch"] == after["schedule"]["decay_start_epoch"] == 1
    changed = {k for k in before if before[k] != after[k]}
    assert changed == {"epochs", "amp", "schedule"}
    assert {k for k in before["schedule"] if before["schedule"][k] != after["schedule"][k]} == {
        "refine_start_epoch",
        "decay_start_epoch",
    }


def test_a_resumed_run_refuses_flags_that_are_not_resumable(pose_config, tmp_path: Path, capsys):
    """``--lr`` and ``--sym`` belong to the run: given with ``--resume``, the command exits 2
    naming them and the allowed flags, and the run is left as it was."""
    from densefusion_sym.cli import main as dfsym_main

    cfg = pose_config(tmp_path / "run", epochs=1, checkpoint_every=0)
    train_pose(cfg)
    before = (tmp_path / "run" / "last.pt").read_bytes()
    argv = ["train", "--resume", str(tmp_path / "run"), "--lr", "0.5", "--sym", "none"]
    assert dfsym_main(argv) == 2
    err = capsys.readouterr().err
    assert "--lr, --sym: a resumed run keeps its own settings" in err
    assert "--epochs, --amp, --refine-start-epoch" in err
    assert (tmp_path / "run" / "last.pt").read_bytes() == before


# ------------------------------------------------------------------------ the time limit


@pytest.fixture(scope="module")
def timed_pose(pose_config, interrupted_pose, tmp_path_factory) -> SimpleNamespace:
    """The 2 epochs of ``interrupted_pose`` with a time limit spent at the first step
    (``files``, ``at_stop``: the run folder and its checkpoint's position then), then resumed
    without the limit."""
    run = tmp_path_factory.mktemp("pose_timed") / "run"
    train_pose(pose_config(run, max_seconds=1e-9))
    files = sorted(p.name for p in run.iterdir())
    state = load_checkpoint(run / "last.pt", "densefusion_sym")
    at_stop = {"position": state["position"], "max_seconds": state["config"]["max_seconds"]}
    train_pose(pose_config(run), resume=True)
    return SimpleNamespace(run=run, files=files, at_stop=at_stop, full=interrupted_pose.full)


def test_a_spent_time_limit_stops_after_the_first_step_with_last_pt_there(timed_pose):
    position = timed_pose.at_stop["position"]
    assert (position["epoch"], position["step"], position["global_step"]) == (0, 1, 1)
    assert timed_pose.at_stop["max_seconds"] == 1e-9
    assert timed_pose.files == ["last.pt"]  # no epoch ended: no validation, log or best.pt


def test_a_run_stopped_by_its_time_limit_resumes_to_the_uninterrupted_run(timed_pose, read_log):
    a = load_checkpoint(timed_pose.full / "last.pt", "densefusion_sym")
    b = load_checkpoint(timed_pose.run / "last.pt", "densefusion_sym")
    assert all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"])
    assert a["position"] == b["position"] and a["schedule"] == b["schedule"]
    assert b["config"]["max_seconds"] == 0.0  # the resumed run's own limit, none
    assert [r["stage"] for r in read_log(timed_pose.run)] == ["estimator", "refiner"]


def test_a_time_limit_reached_at_an_epoch_end_starts_no_further_epoch(
    pose_config, interrupted_pose, tmp_path: Path, monkeypatch, read_log
):
    """The limit is asked after every step but an epoch's last, then after the epoch's end:
    here it is first reached there, after epoch 0's validation and checkpoints."""
    full = load_checkpoint(interrupted_pose.full / "last.pt", "densefusion_sym")["position"]
    steps = full["global_step"] // 2  # per epoch
    asked = []

    def limit(seconds: float, ctx: Context):
        return lambda: asked.append(seconds) or len(asked) >= steps

    monkeypatch.setattr(fit, "time_limit", limit)
    train_pose(pose_config(tmp_path / "run", max_seconds=60.0))
    position = load_checkpoint(tmp_path / "run" / "last.pt", "densefusion_sym")["position"]
    assert (position["epoch"], position["step"], position["global_step"]) == (1, 0, steps)
    assert [r["epoch"] for r in read_log(tmp_path / "run")] == [0] and len(asked) == steps
    assert (tmp_path / "run" / "best.pt").is_file()
