"""Can the pose network learn orientation? Train the estimator without symmetry features on a
fixed small set of rendered frames of objects whose shape fixes their rotation, then measure
the median rotation error on those same frames (GT masks, no refinement). A network that
learns rotation gets it under 10 degrees within a few CPU minutes; one whose rotations collapse
stays near 90-150.

    .venv/bin/python scripts/can_it_learn.py [--out DIR] [--frames 12] [--epochs 80]
        [--output coordinates|pose] [--no-centre] [--rotation quaternion|6d]
        [--rotation-weight W] [--lr 3e-4] [--seed 0]

The network options default to PoseNetConfig's (model coordinates, a centred cloud);
``--output pose --no-centre`` is DenseFusion's design.

Prints the median rotation error, the ADD-S AUC and its random-rotation control, the mean
training distance at the first and last epoch, and the wall time; writes DIR/result.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

CLASSES = ("003_cracker_box", "006_mustard_bottle", "035_power_drill", "037_scissors")
"""Objects whose shape fixes their rotation (no symmetry of any kind)."""


def can_it_learn(
    out: Path,
    frames: int = 12,
    epochs: int = 80,
    seed: int = 0,
    points: int = 500,
    lr: float = 3e-4,
    output: str = "coordinates",
    centre: bool = True,
    rotation: str = "quaternion",
    rotation_weight: float = 0.0,
) -> dict:
    """Render ``frames`` frames of :data:`CLASSES` (2-3 a frame), train the estimator (no
    symmetry features) on all of them for ``epochs`` epochs (batch 8, Adam at ``lr``), and score
    it on the same frames. ``output``, ``centre``, ``rotation`` and ``rotation_weight`` are the
    network's and the loss's options (:class:`~densefusion_sym.posenet.PoseNetConfig`,
    :class:`~densefusion_sym.config.ScheduleConfig`).

    Returns:
        ``rotation_median_deg`` (the frames' median rotation error), ``add_s_auc``,
        ``control_add_s_auc``, ``first_distance`` / ``last_distance`` (mean training distance
        of the first and last epoch, metres), ``samples``, ``seconds``.
    """
    from densefusion_sym.config import ScheduleConfig, TrainConfig
    from densefusion_sym.estimator import PoseEstimator
    from densefusion_sym.evaluate import evaluate_poses
    from densefusion_sym.posenet import PoseNetConfig
    from densefusion_sym.train import train
    from ycb_tools.synth import SynthConfig, synthesize, ycb_sources

    start = time.perf_counter()
    data = out / "data"
    cfg = SynthConfig(frames=frames, seed=seed, objects_per_frame=(2, 3), test_fraction=0.0)
    synthesize(data, cfg, ycb_sources(CLASSES), workers=1)
    listing = data / "image_sets" / "train.txt"
    run = out / "run"
    train_cfg = TrainConfig(
        data=str(data), train_list=str(listing), out=str(run), sym="none", epochs=epochs,
        batch_size=8, lr=lr, seed=seed, num_points=points, num_model_points=points,
        device="cpu", max_val_samples=0,
        network=PoseNetConfig(rotation=rotation, centre=centre, output=output),
        schedule=ScheduleConfig(rotation_weight=rotation_weight),
    )  # fmt: skip
    train(train_cfg)
    estimator = PoseEstimator.from_checkpoint(run / "last.pt")
    ev = evaluate_poses(estimator, data, listing, refine=False)
    total = ev.summary["ALL"]
    log = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    distances = [e["train"]["dis"] for e in log if "dis" in e.get("train", {})]
    return {
        "rotation_median_deg": total["rotation_median_deg"],
        "rotation_lt_45deg": total["rotation_lt_45deg"],
        "add_s_auc": total["add_s_auc"],
        "control_add_s_auc": total["control_add_s_auc"],
        "first_distance": distances[0] if distances else None,
        "last_distance": distances[-1] if distances else None,
        "samples": total["n"],
        "frames": frames,
        "epochs": epochs,
        "lr": lr,
        "rotation": rotation,
        "centre": centre,
        "rotation_weight": rotation_weight,
        "output": output,
        "seconds": time.perf_counter() - start,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, help="folder (default: a temporary one)")
    parser.add_argument("--frames", type=int, default=12)
    parser.add_argument("--epochs", type=int, default=80)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--lr", type=float, default=3e-4)
    parser.add_argument("--output", choices=("coordinates", "pose"), default="coordinates")
    parser.add_argument("--no-centre", action="store_true", help="absolute camera coordinates")
    parser.add_argument("--rotation", choices=("quaternion", "6d"), default="quaternion")
    parser.add_argument("--rotation-weight", type=float, default=0.0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp)
        out.mkdir(parents=True, exist_ok=True)
        result = can_it_learn(
            out, args.frames, args.epochs, args.seed, lr=args.lr, output=args.output,
            centre=not args.no_centre, rotation=args.rotation,
            rotation_weight=args.rotation_weight,
        )  # fmt: skip
        (out / "result.json").write_text(json.dumps(result, indent=1) + "\n")
    sys.stdout.write(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
