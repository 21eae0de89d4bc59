"""SymmetryNet per-object inference time at N = 1000 points, batch 1: network forward,
aggregation (the configured method, and DBSCAN over every point's slot outputs for
comparison), refinement of the aggregated symmetries against the points and the depth image
(those confident enough), the continuous axes the refined planes point at
(``axes_from_planes``), and visibility verification (of
all of them, and of one reflection and one continuous rotation alone), in milliseconds; and the
time of one training step (``symmetrynet.train.train_step``) at batch 1 and 8.

Usage: python benchmarks/bench_symnet.py [--checkpoint RUN/best.pt] [--repeats N]
       [--train-steps N] [--device cpu|cuda] [--json OUT]
Without a checkpoint an untrained network is timed (the work per object is the same; the
aggregation time depends somewhat on how the candidates cluster). The training batches are
drawn once from the real sample frames, so data loading is not counted.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from common import default_root, emit, fixed_batches, step_times, synchronize

from symmetrynet.aggregate import AggregationConfig
from symmetrynet.config import TrainConfig
from symmetrynet.geometry import Reflection, Rotation
from symmetrynet.model import SymmetryNet
from symmetrynet.predictor import (
    PredictConfig,
    SymmetryPredictor,
    aggregate,
    candidates,
    refine_aggregated,
    refined_plane_axes,
)
from symmetrynet.train import train_step
from symmetrynet.verify import FreeSpace, verify
from ycb_tools.dataset import PoseDataset, SampleConfig
from ycb_tools.observation import observe_object
from ycb_tools.reader import YCBVideo

FRAMES = ("0000/000001", "0000/000002")
"""The real sample frames the training batches are drawn from (3 objects each)."""


def run(
    root: Path,
    checkpoint: Path | None = None,
    repeats: int = 10,
    device: str = "cpu",
    points: int = 1000,
    warmup: int = 1,
) -> dict:
    """Median milliseconds per object of ``forward_ms``, ``aggregation_ms`` and
    ``verification_ms`` over ``repeats`` samplings of ``points`` points of class 8 of frame
    0000/000001, after ``warmup`` samplings."""
    if checkpoint:
        predictor = SymmetryPredictor.from_checkpoint(checkpoint, device)
    else:
        predictor = SymmetryPredictor(SymmetryNet(), device=device)
    cfg = predictor.config
    frame = YCBVideo(root).frame("0000/000001")
    names = ("forward", "aggregation", "aggregation_dbscan", "refinement", "plane_axes",
             "verification", "verification_reflection", "verification_rotation")  # fmt: skip
    times: dict[str, list[float]] = {k: [] for k in names}
    dbscan = AggregationConfig(method="dbscan", anchor=cfg.aggregation.anchor)
    for i in range(warmup + repeats):
        obs = observe_object(frame.rgb, frame.depth, frame.K, frame.mask(8), points,
                             cfg.crop_size, np.random.default_rng(i))  # fmt: skip
        pts = torch.from_numpy(obs.points).float()[None].to(device)
        img = torch.from_numpy(obs.img)[None].to(device)
        choose = torch.from_numpy(obs.choose)[None].to(device)
        synchronize(device)
        t = [time.perf_counter()]
        with torch.no_grad():
            pred = predictor.model(img, pts, choose, matches=False)
        synchronize(device)
        t.append(time.perf_counter())
        cand = candidates(pts, pred, cfg.aggregation.anchor)[0]
        found = aggregate(obs.points, cand, cfg.aggregation)
        t.append(time.perf_counter())
        aggregate(obs.points, cand, dbscan)
        t.append(time.perf_counter())
        ver = cfg.verification
        free = FreeSpace(frame.depth, frame.K, ver.margin, ver.window)
        found = refine_aggregated(obs.points, found, cfg, free)
        t.append(time.perf_counter())
        found += refined_plane_axes(obs.points, found, cand.centre, cfg, free)
        t.append(time.perf_counter())
        verify(found, obs.points, frame.depth, frame.K, cfg.verification)
        t.append(time.perf_counter())
        centre, up = obs.points.mean(0), np.array([0.0, -1.0, 0.0])
        verify([Reflection(centre, [1.0, 0.0, 0.0])], obs.points, frame.depth, frame.K,
               cfg.verification)  # fmt: skip
        t.append(time.perf_counter())
        verify([Rotation(centre, up, 0)], obs.points, frame.depth, frame.K, cfg.verification)
        t.append(time.perf_counter())
        if i >= warmup:
            for name, a, b in zip(names, t[:-1], t[1:], strict=True):
                times[name].append(b - a)
    return {
        "benchmark": "symmetrynet_ms_per_object",
        **{f"{k}_ms": 1000 * float(np.median(v)) for k, v in times.items()},
        "symmetries": len(found),
        "points": points,
        "repeats": repeats,
        "device": device,
        "torch_threads": torch.get_num_threads(),
        "checkpoint": str(checkpoint) if checkpoint else None,
    }


def run_train(
    root: Path,
    steps: int = 5,
    device: str = "cpu",
    batch_sizes: tuple[int, ...] = (1, 8),
    points: int = 1000,
    crop: int = 160,
    warmup: int = 1,
) -> dict:
    """Median milliseconds of one ``train_step`` (forward, loss, backward, Adam step) of the
    default SymmetryNet at each batch size over ``steps`` steps after ``warmup`` steps, and
    samples per second; samples of ``points`` points and ``crop`` x ``crop`` pixel crops."""
    predict = PredictConfig(num_points=points, crop_size=crop)
    cfg = TrainConfig(data=str(root), device=device, predict=predict)
    sample = SampleConfig(num_points=points, crop_size=crop)
    with tempfile.TemporaryDirectory() as tmp:
        listing = Path(tmp) / "frames.txt"
        listing.write_text("\n".join(FRAMES) + "\n")
        dataset = PoseDataset([(root, listing)], sample)
        batches = fixed_batches(dataset, batch_sizes)
    torch.manual_seed(0)
    model = SymmetryNet(cfg.model).to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    result: dict = {"benchmark": "symmetrynet_train_step", "points": points, "crop": crop}
    on_device = {b: batch.to(torch.device(device)) for b, batch in batches.items()}
    step = lambda batch: train_step(model, optimizer, batch, cfg)  # noqa: E731
    result.update(step_times(step, on_device, steps, device, warmup))
    result.update(steps=steps, device=device, torch_threads=torch.get_num_threads())
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", type=Path)
    parser.add_argument("--root", type=Path, default=default_root())
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--train-steps", type=int, default=5, help="0 = no training steps")
    parser.add_argument("--device", default="cpu", choices=("cpu", "cuda"))
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    result = run(args.root, args.checkpoint, args.repeats, args.device)
    if args.train_steps:
        train = run_train(args.root, args.train_steps, args.device)
        result.update({k: v for k, v in train.items() if k.startswith("train_")})
    emit(result, args.json)


if __name__ == "__main__":
    main()
