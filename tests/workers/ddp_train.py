"""A few training steps under torchrun, for tests/symmetrynet/engine/test_distributed.py: each
rank writes its weights and the losses of its steps (the first one also reduced over the
ranks) to ``OUT/rank{R}.pt``.

Usage: torchrun --nproc_per_node K tests/workers/ddp_train.py {symnet,dfsym} DATA OUT STEPS BATCH
"""

from __future__ import annotations

import sys
from pathlib import Path

import torch

from densefusion_sym.build import build_model
from densefusion_sym.config import TrainConfig as PoseTrainConfig
from densefusion_sym.train import DenseFusionSymWithLoss, Schedule, _optimizers
from densefusion_sym.train import train_step as pose_step
from symmetrynet.config import TrainConfig as SymTrainConfig
from symmetrynet.engine.distributed import mean_over_ranks, setup, sync_buffers, teardown, wrap
from symmetrynet.engine.loaders import epoch_loader
from symmetrynet.model import ModelConfig, SymmetryNet
from symmetrynet.train import SymmetryNetWithLoss
from symmetrynet.train import train_step as sym_step
from ycb_tools.dataset import SampleConfig, make_datasets

SMALL = ModelConfig(color_channels=16, global_dim=32, embed_dim=4)
POINTS, CROP = 64, 64


def build(which: str, batch_size: int, ctx):
    """(model, loss module, step function) of a network, seeded as every rank seeds it."""
    torch.manual_seed(0)
    if which == "symnet":
        cfg = SymTrainConfig(model=SMALL, batch_size=batch_size, lr=1e-3, device="cpu")
        model = SymmetryNet(SMALL)
        optimizer = torch.optim.Adam(model.parameters(), lr=cfg.lr)
        loss = wrap(SymmetryNetWithLoss(model, cfg), ctx)

        def step(batch):
            return sym_step(model, optimizer, batch, cfg, loss, ctx)

        return model, loss, step
    cfg = PoseTrainConfig(sym="none", batch_size=batch_size, lr=1e-3, device="cpu")
    model = build_model(cfg, "cpu")
    optimizers, schedule = _optimizers(model, cfg.lr), Schedule(cfg)
    loss = wrap(DenseFusionSymWithLoss(model, cfg, schedule), ctx, find_unused=True)

    def step(batch):
        return pose_step(model, optimizers, batch, cfg, schedule, loss, ctx)

    return model, loss, step


def training_set(data: Path):
    sample = SampleConfig(num_points=POINTS, num_model_points=100, crop_size=CROP)
    return make_datasets([(data, data / "image_sets" / "train.txt", "")], sample)[0]


def run(which: str, data: Path, out: Path, steps: int, batch_size: int) -> None:
    ctx = setup("cpu")
    train_set = training_set(data)
    model, _, step = build(which, batch_size, ctx)
    loader, _ = epoch_loader(train_set, batch_size, 0, 0, 0, ctx)
    losses = []
    for i, batch in zip(range(steps), loader, strict=False):
        losses.append(step(batch.to(ctx.device)))
        if i == 0:
            first_reduced = mean_over_ranks(losses[0], ctx)
            first_indices = [int(k) for k in batch.index]
    sync_buffers(model, ctx)  # as the trainers do at the end of an epoch
    torch.save(
        {
            "model": model.state_dict(),
            "losses": losses,
            "first_reduced": first_reduced,
            "first_indices": first_indices,
        },
        out / f"rank{ctx.rank}.pt",
    )
    teardown(ctx)


if __name__ == "__main__":
    which, data, out, steps, batch_size = sys.argv[1:]
    run(which, Path(data), Path(out), int(steps), int(batch_size))
