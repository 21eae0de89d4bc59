"""DenseFusion-sym speed at N = 1000 points on the real sample frames: per-object inference
(PoseNet forward with and without symmetry features, one refiner iteration, the symmetry
features = SymmetryNet forward + summary) in milliseconds, and training samples per second at
batch 1 and batch 8 for modes none, frozen and joint.

Usage: python benchmarks/bench_pose.py [--repeats N] [--train-steps N] [--json OUT]
Untrained networks are timed (the work per object does not depend on the weights); the
training batches are drawn once, so data loading is not counted (bench_dataset.py times it).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from common import emit
from torch.utils.data import DataLoader

from densefusion_sym.config import TrainConfig
from densefusion_sym.train import Schedule, build_model, train_step
from symmetrynet.checkpoint import save_checkpoint
from symmetrynet.config import TrainConfig as SymTrainConfig
from symmetrynet.model import SymmetryNet
from symmetrynet.predictor import CHECKPOINT_KIND as SYMNET_KIND
from ycb_tools.dataset import PoseDataset, SampleConfig

DEFAULT_ROOT = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "ycbv_mini"
FRAMES = ("0000/000001", "0000/000002")


def _median_ms(fn, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1000 * float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--root", type=Path, default=Path(os.environ.get("YCB_SAMPLE_ROOT", DEFAULT_ROOT))
    )
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--train-steps", type=int, default=3)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    torch.manual_seed(0)

    tmp = Path(tempfile.mkdtemp(prefix="bench_pose_"))
    listing = tmp / "frames.txt"
    listing.write_text("\n".join(FRAMES) + "\n")
    symnet_ckpt = save_checkpoint(
        tmp / "symnet.pt", SYMNET_KIND,
        {"config": SymTrainConfig().to_dict(), "model": SymmetryNet().state_dict()},
    )  # fmt: skip
    sample = SampleConfig(num_points=1000, num_model_points=500)
    dataset = PoseDataset([(args.root, listing)], sample)
    batches = {b: next(iter(DataLoader(dataset, batch_size=b, shuffle=True))) for b in (1, 8)}

    def config(sym: str) -> TrainConfig:
        ckpt = str(symnet_ckpt) if sym == "frozen" else ""
        return TrainConfig(
            data=str(args.root), train_list=str(listing), sym=sym, device="cpu",
            symnet_checkpoint=ckpt,
        )  # fmt: skip

    result: dict = {"benchmark": "densefusion_sym", "points": 1000, "model_points": 500}
    one = batches[1]
    img, points, choose = one["img"], one["points"], one["choose"]
    cls = one["class_id"] - 1
    plain, joint = build_model(config("none")).eval(), build_model(config("joint")).eval()
    with torch.no_grad():
        fwd = joint(img, points, choose, cls)
        result["posenet_forward_ms"] = _median_ms(
            lambda: plain.posenet(img, points, choose, cls), args.repeats
        )
        vector = fwd.summary.vector()
        result["posenet_forward_with_symmetry_ms"] = _median_ms(
            lambda: joint.posenet(img, points, choose, cls, vector), args.repeats
        )
        result["refiner_iteration_ms"] = _median_ms(
            lambda: joint.refine_step(points, fwd, cls, fwd.pose), args.repeats
        )
        result["symmetry_features_ms"] = _median_ms(
            lambda: joint.symnet(img, points, choose, matches=False), args.repeats
        )

        def full(model, iterations):
            f = model(img, points, choose, cls)
            pose = f.pose
            for _ in range(iterations):
                pose = model.refine_step(points, f, cls, pose)

        result["estimate_plain_ms"] = _median_ms(lambda: full(plain, 0), args.repeats)
        result["estimate_plain_refined_ms"] = _median_ms(lambda: full(plain, 2), args.repeats)
        result["estimate_sym_refined_ms"] = _median_ms(lambda: full(joint, 2), args.repeats)

    for sym in ("none", "frozen", "joint"):
        cfg = config(sym)
        model = build_model(cfg)
        optimizers = {
            "estimator": torch.optim.Adam(model.estimator_parameters(), lr=1e-4),
            "refiner": torch.optim.Adam(model.refiner.parameters(), lr=1e-4),
        }
        for b, batch in batches.items():
            step_ms = _median_ms(
                lambda batch=batch, cfg=cfg, model=model, opt=optimizers: train_step(
                    model, opt, batch, cfg, Schedule(cfg)
                ),
                args.train_steps,
            )
            result[f"train_{sym}_batch{b}_step_ms"] = step_ms
            result[f"train_{sym}_batch{b}_samples_per_s"] = 1000 * b / step_ms
    result["torch_threads"] = torch.get_num_threads()
    emit(result, args.json)


if __name__ == "__main__":
    main()
