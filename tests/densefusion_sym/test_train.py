"""densefusion_sym.train: training steps per mode, the schedule, a run resumed for the refiner."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from densefusion_sym.build import CHECKPOINT_KIND, build_model
from densefusion_sym.config import TrainConfig
from densefusion_sym.train import PoseTask, Schedule, symmetric_mask, train_step
from symmetrynet.engine.checkpoint import load_checkpoint
from ycb_tools import registry

STEPS = 8
"""Optimisation steps of each stage on the fixed batch."""


MODES = ["none", "frozen", "joint", "joint:points", "frozen:both", "none::coordinates",
         "joint:points:coordinates", "none:::rotation"]  # fmt: skip
"""mode[:symmetry features[:network output[:rotation term]]] of the step tests."""


@pytest.fixture(scope="module", params=MODES)
def steps(request, tiny, tmp_path_factory, train_cfg):
    """STEPS estimator steps, then STEPS refiner steps, of one mode (and symmetry-feature
    design, default the summary; the network's output, default the DenseFusion pose; with the
    rotation-only loss term or without) on the tiny batch: the loss parts of every step and
    whether the refiner stage left PoseNet's weights alone."""
    sym, features, output, rotation = (request.param.split(":") + ["", "", ""])[:4]
    root, ckpt, batch = tiny
    out = tmp_path_factory.mktemp(f"steps_{sym}_{features}_{output}_{rotation}")
    cfg = train_cfg(
        root, out, sym, ckpt if sym == "frozen" else None, sym_features=features or "summary"
    )
    cfg.network.output = output or "pose"
    cfg.schedule.rotation_weight = 1.0 if rotation else 0.0
    torch.manual_seed(0)
    model = build_model(cfg, "cpu")
    opt = {
        "estimator": torch.optim.Adam(model.estimator_parameters(), lr=1e-3),
        "refiner": torch.optim.Adam(model.refiner.parameters(), lr=1e-3),
    }
    schedule = Schedule(cfg)
    estimator = [train_step(model, opt, batch, cfg, schedule) for _ in range(STEPS)]
    # the refiner stage trains the refiner alone
    schedule.refining = True
    before = [p.detach().clone() for p in model.posenet.parameters()]
    refiner = [train_step(model, opt, batch, cfg, schedule) for _ in range(STEPS)]
    unchanged = all(
        torch.equal(a, b) for a, b in zip(before, model.posenet.parameters(), strict=True)
    )
    return SimpleNamespace(
        sym=sym, cfg=cfg, estimator=estimator, refiner=refiner, posenet_unchanged=unchanged
    )


def test_a_few_steps_of_each_mode_lower_the_loss(steps):
    first, last = steps.estimator[0], steps.estimator[-1]
    assert last["pose"] < 0.8 * first["pose"]


@pytest.mark.parametrize(
    "steps, part, factor",
    [
        ("joint", "sym", 1.0),
        ("none::coordinates", "coordinates", 0.8),
        ("none:::rotation", "rotation", 1.0),
    ],  # fmt: skip
    indirect=["steps"],
)
def test_steps_lower_each_loss_part(steps, part: str, factor: float):
    """The SymmetryNet loss (mode "joint"), the coordinate error (the coordinates output) and
    the rotation-only term fall over the steps."""
    first, last = steps.estimator[0], steps.estimator[-1]
    assert part in first and last[part] < factor * first[part]


def test_estimator_step_parts_and_total(steps):
    """The estimator stage reports pose, dis and total (and sym in mode "joint", coordinates
    with the coordinates output, rotation with the rotation term), with total = pose +
    sym_weight x sym + rotation_weight x rotation."""
    s = steps.cfg.schedule
    for parts in steps.estimator:
        want = {"pose", "dis", "total"} | ({"sym"} if steps.sym == "joint" else set())
        want |= {"coordinates"} if steps.cfg.network.output == "coordinates" else set()
        want |= {"rotation"} if s.rotation_weight else set()
        assert set(parts) == want
        extra = (
            parts.get("sym", 0.0) * s.sym_weight + parts.get("rotation", 0.0) * s.rotation_weight
        )
        assert parts["total"] == pytest.approx(parts["pose"] + extra, rel=1e-5)
        assert parts["dis"] > 0


def test_refiner_steps_lower_the_refine_distance(steps):
    first, last = steps.refiner[0], steps.refiner[-1]
    assert set(first) == {"refine", "dis", "total"}
    assert last["refine"] < first["refine"]


def test_refiner_steps_leave_posenet_unchanged(steps):
    assert steps.posenet_unchanged


# --------------------------------------------------------------------------------------------
# The schedule and the symmetric list


def _schedule_cfg(**schedule) -> TrainConfig:
    cfg = TrainConfig(sym="none", lr=1e-3, device="cpu")
    for k, v in schedule.items():
        setattr(cfg.schedule, k, v)
    return cfg


def test_schedule_decays_lr_and_w_once_under_the_decay_margin():
    cfg = _schedule_cfg()
    opt = torch.optim.Adam([torch.nn.Parameter(torch.zeros(1))], lr=cfg.lr)
    schedule = Schedule(cfg)
    schedule.update(cfg, 0.020, 1, [opt])  # over the decay margin 0.016
    assert schedule.state() == {"lr": 1e-3, "w": 0.015, "decayed": False, "refining": False}
    schedule.update(cfg, 0.015, 2, [opt])  # under it, over the refine margin 0.013
    assert schedule.lr == pytest.approx(3e-4) and schedule.w == pytest.approx(0.0045)
    assert schedule.decayed and not schedule.refining
    assert opt.param_groups[0]["lr"] == pytest.approx(3e-4)
    schedule.update(cfg, 0.010, 3, [opt])  # no second decay; the refiner starts
    assert schedule.lr == pytest.approx(3e-4) and schedule.refining


def test_schedule_refines_from_refine_start_epoch():
    cfg = _schedule_cfg(refine_start_epoch=2)
    schedule = Schedule(cfg)
    schedule.update(cfg, 1.0, 1, [])
    assert not schedule.refining
    schedule.update(cfg, 1.0, 2, [])
    assert schedule.refining and not schedule.decayed


def test_schedule_decays_from_decay_start_epoch_whatever_the_distance():
    cfg = _schedule_cfg(decay_start_epoch=3)
    opt = torch.optim.Adam([torch.nn.Parameter(torch.zeros(1))], lr=cfg.lr)
    schedule = Schedule(cfg)
    schedule.update(cfg, 1.0, 2, [opt])
    assert not schedule.decayed and opt.param_groups[0]["lr"] == pytest.approx(1e-3)
    schedule.update(cfg, 1.0, 3, [opt])
    assert schedule.decayed and schedule.w == pytest.approx(0.0045)
    assert opt.param_groups[0]["lr"] == pytest.approx(3e-4)
    schedule.update(cfg, 0.001, 4, [opt])  # once only, even under the margin
    assert schedule.lr == pytest.approx(3e-4) and opt.param_groups[0]["lr"] == pytest.approx(3e-4)


def test_schedule_decay_at_a_resumed_epoch_start_sets_the_optimisers_lr():
    """A run resumed at the start of epoch 5 with ``decay_start_epoch`` 4 (changed on resume)
    decays at once; one resumed at epoch 3 does not."""
    cfg = _schedule_cfg(decay_start_epoch=4)
    opt = torch.optim.Adam([torch.nn.Parameter(torch.zeros(1))], lr=cfg.lr)
    schedule = Schedule(cfg)
    schedule.start_decay(cfg, 3, [opt])
    assert not schedule.decayed
    schedule.start_decay(cfg, 5, [opt])
    assert schedule.decayed and opt.param_groups[0]["lr"] == pytest.approx(3e-4)


def test_schedule_without_refine_iterations_never_refines():
    cfg = _schedule_cfg(refine_start_epoch=0)
    cfg.refine_iterations = 0
    schedule = Schedule(cfg)
    schedule.update(cfg, 0.001, 1, [])
    assert schedule.decayed and not schedule.refining


@pytest.mark.parametrize("stage", ["refine_start_epoch", "decay_start_epoch"])
def test_a_stage_set_to_epoch_0_starts_with_a_new_run(stage: str):
    """``--refine-start-epoch 0`` trains only the refiner (a new refiner on an ``--init``
    estimator); ``--decay-start-epoch 0`` starts at the decayed lr."""
    cfg = _schedule_cfg(**{stage: 0})
    task = PoseTask(cfg, SimpleNamespace(device=torch.device("cpu")))
    refining = stage == "refine_start_epoch"
    assert task.schedule.refining is refining and task.schedule.decayed is not refining
    lr = cfg.lr if refining else cfg.lr * cfg.schedule.lr_rate
    assert task.optimizer().param_groups[0]["lr"] == pytest.approx(lr)
    assert task.optimizer() is task.optimizers["refiner" if refining else "estimator"]
    later = PoseTask(_schedule_cfg(**{stage: 1}), SimpleNamespace(device=torch.device("cpu")))
    assert not later.schedule.refining and not later.schedule.decayed


def test_schedule_state_round_trip():
    cfg = _schedule_cfg()
    a, b = Schedule(cfg), Schedule(cfg)
    a.lr, a.w, a.decayed, a.refining = 2e-4, 0.005, True, True
    b.load(a.state())
    assert b.state() == {"lr": 2e-4, "w": 0.005, "decayed": True, "refining": True}


def test_symmetric_mask_per_list():
    ids = torch.tensor([1, 13, 14, 21, 5])
    assert symmetric_mask(ids, "posecnn").tolist() == [False, True, False, True, False]
    assert symmetric_mask(ids, "bop").tolist() == [True, True, True, True, False]


# --------------------------------------------------------------------------------------------
# A run, resumed (the trained_run fixture: one epoch, then a second in the refiner stage)


def test_first_epoch_validates_objects_with_a_finite_distance(trained_run):
    summary = trained_run.first
    assert summary["objects"] > 0 and np.isfinite(summary["distance"])
    names = ("003_cracker_box", "024_bowl", "025_mug", "061_foam_brick")  # the tiny set's
    assert set(summary["per_class"]) <= {str(registry.class_id(n)) for n in names}
    assert all(np.isfinite(v) and v > 0 for v in summary["per_class"].values())


def test_resume_logs_the_second_epoch_in_the_refiner_stage(trained_run):
    log = [json.loads(line) for line in (trained_run.out / "log.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in log] == [0, 1] and [r["stage"] for r in log] == [
        "estimator", "refiner",
    ]  # fmt: skip
    assert "pose" in log[0]["train"] and "refine" in log[1]["train"]


def test_resumed_epoch_validates_the_same_objects(trained_run):
    assert trained_run.resumed["objects"] == trained_run.first["objects"]
    assert np.isfinite(trained_run.resumed["distance"])


def test_last_checkpoint_holds_the_schedule_and_best_distance(trained_run):
    state = load_checkpoint(trained_run.out / "last.pt", CHECKPOINT_KIND)
    assert state["epoch"] == 1 and state["config"]["epochs"] == 2
    assert state["schedule"]["refining"] is True
    best = min(trained_run.first["distance"], trained_run.resumed["distance"])
    assert math.isclose(state["best_distance"], best, rel_tol=1e-9)
    best_state = load_checkpoint(trained_run.out / "best.pt", CHECKPOINT_KIND)
    assert math.isclose(best_state["val"]["distance"], best, rel_tol=1e-9)
