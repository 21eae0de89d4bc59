"""Where DenseFusion-sym's time goes: the torch profiler's operator table (self time, top
operators) of training steps (mode none, every sample of one symmetric or asymmetric class,
batch 1 and 8) and of the plain and joint networks' estimate with two refinements (batch 1),
at N points per object, on the real sample frames.

Usage: python benchmarks/profile_pose.py [--points 1000 500] [--steps 3] [--top 12]
       [--out PROFILE.md]
Prints (or writes) one Markdown section per case: total wall ms per call and the operators
that take most self CPU time, in ms per call and percent.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import torch
from bench_pose import ASYMMETRIC_CLASS, SYMMETRIC_CLASS, _config, _frames_dataset
from common import default_root, fixed_batches
from torch.profiler import ProfilerActivity, profile

from densefusion_sym.build import build_model
from densefusion_sym.train import Schedule, train_step


def _table(prof, calls: int, top: int) -> list[str]:
    events = sorted(prof.key_averages(), key=lambda e: e.self_cpu_time_total, reverse=True)
    total = sum(e.self_cpu_time_total for e in events) or 1.0
    lines = ["| operator | self ms per call | % | calls per call |", "|---|---:|---:|---:|"]
    for e in events[:top]:
        lines.append(
            f"| `{e.key}` | {e.self_cpu_time_total / 1000 / calls:.1f} | "
            f"{100 * e.self_cpu_time_total / total:.1f} | {e.count / calls:.0f} |"
        )
    return lines


def _profiled(fn, calls: int, top: int) -> tuple[float, list[str]]:
    fn()  # warm-up
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        wall = (time.perf_counter() - t0) * 1000 / calls
    return wall, _table(prof, calls, top)


def run(root: Path, points: int, steps: int, top: int) -> list[str]:
    out: list[str] = []
    with tempfile.TemporaryDirectory() as tmp:
        listing, dataset = _frames_dataset(root, Path(tmp), points, 160)
        batches = fixed_batches(dataset, (1, 8))
        cfg = _config(root, listing, "none", "cpu", points, 160)
        torch.manual_seed(0)
        model = build_model(cfg, torch.device("cpu"))
        opt = {
            "estimator": torch.optim.Adam(model.estimator_parameters(), lr=cfg.lr),
            "refiner": torch.optim.Adam(model.refiner.parameters(), lr=cfg.lr),
        }
        schedule = Schedule(cfg)
        for kind, class_id in (("asymmetric", ASYMMETRIC_CLASS), ("symmetric", SYMMETRIC_CLASS)):
            for b, batch in batches.items():
                forced = dataclasses.replace(
                    batch, class_id=torch.full_like(batch.class_id, class_id)
                )

                def step(forced=forced):
                    train_step(model, opt, forced, cfg, schedule)

                wall, lines = _profiled(step, steps, top)
                out += [f"## training step, mode none, {kind}, batch {b}, N = {points}: "
                        f"{wall:.0f} ms", "", *lines, ""]  # fmt: skip
        one = batches[1]
        for sym in ("none", "joint"):
            net = build_model(_config(root, listing, sym, "cpu", points, 160), torch.device("cpu"))
            net.eval()
            cls = one.class_id - 1

            def estimate(net=net, cls=cls):
                with torch.no_grad():
                    f = net(one.img, one.points, one.choose, cls)
                    pose = f.pose
                    for _ in range(2):
                        pose = net.refine_step(one.points, f, cls, pose)

            wall, lines = _profiled(estimate, max(steps, 5), top)
            out += [f"## estimate + 2 refinements, {sym}, batch 1, N = {points}: {wall:.1f} ms",
                    "", *lines, ""]  # fmt: skip
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=default_root())
    parser.add_argument("--points", type=int, nargs="+", default=[1000])
    parser.add_argument("--steps", type=int, default=3)
    parser.add_argument("--top", type=int, default=12)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    lines = [f"# DenseFusion-sym profile ({torch.get_num_threads()} threads)", ""]
    for n in args.points:
        lines += run(args.root, n, args.steps, args.top)
    text = "\n".join(lines) + "\n"
    if args.out:
        args.out.write_text(text)
    else:
        print(text, end="")


if __name__ == "__main__":
    main()
