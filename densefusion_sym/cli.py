"""``dfsym``: train the symmetry-aware pose estimator and estimate poses."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def train_flags() -> tuple:
    """``dfsym train``'s own flags, each bound to its field of
    :class:`densefusion_sym.config.TrainConfig`."""
    from densefusion_sym.model import SYM_FEATURES, SYM_MODES
    from densefusion_sym.posenet import OUTPUTS, ROTATIONS
    from symmetrynet.engine.clikit import Flag
    from ycb_tools import registry

    return (
        Flag("--sym", "sym", "symmetry features: none (plain DenseFusion), a frozen "
             "SymmetryNet, or SymmetryNet trained jointly", choices=SYM_MODES),
        Flag("--sym-features", "sym_features", "symmetry features: each point's own, the "
             "summary vector (the paper's), both, or (a control) SymmetryNet's hidden "
             "per-point features", choices=SYM_FEATURES),
        Flag("--symnet", "symnet_checkpoint", "symnet train checkpoint (frozen; joint: init)"),
        Flag("--init", "init_checkpoint", "start from the networks of a dfsym train "
             "checkpoint or exported weights (fresh optimisers and schedule), to fine-tune"),
        Flag("--points", "num_points", "points per object"),
        Flag("--crop-size", "crop_size", "side of the RGB crop"),
        Flag("--sym-weight", "schedule.sym_weight", "lambda of the SymmetryNet loss"),
        Flag("--output", "network.output", "what the estimator's points predict: their model "
             "coordinates, fitted by least squares, or their own poses (DenseFusion)",
             choices=OUTPUTS),
        Flag("--rotation", "network.rotation", "rotation parametrisation of the pose output",
             choices=ROTATIONS),
        Flag("--no-centre", "network.centre", "the estimator sees absolute camera coordinates "
             "(DenseFusion), not the cloud minus its mean", negate=True),
        Flag("--rotation-weight", "schedule.rotation_weight", "weight of a rotation-only loss "
             "term (the pose output; 0: none)"),
        Flag("--model-points", "num_model_points", "model points in the loss"),
        Flag("--refine-iterations", "refine_iterations", "refiner iterations"),
        Flag("--depth-gate", "depth_gate", "use only the mask's points within this many "
             "metres of its median depth (0: all)"),
        Flag("--refine-start-epoch", "schedule.refine_start_epoch",
             "train the refiner from this epoch (-1: when under the refine margin)",
             resumable=True),
        Flag("--decay-start-epoch", "schedule.decay_start_epoch",
             "decay lr and w from this epoch (-1: when under the decay margin)",
             resumable=True),
        Flag("--symmetric-list", "symmetric_list", "classes trained with ADD-S",
             choices=tuple(sorted(registry.SYMMETRIC_CLASSES))),
    )  # fmt: skip


def _train(args: argparse.Namespace) -> int:
    from densefusion_sym.build import CHECKPOINT_KIND
    from densefusion_sym.config import TrainConfig, train_config_from_dict
    from densefusion_sym.train import train
    from symmetrynet.engine.clikit import train_command

    return train_command(
        args, TrainConfig(), train_config_from_dict, train_flags(), CHECKPOINT_KIND, train,
        lambda cfg: f"dfsym train ({cfg.sym})",
        lambda summary: {k: v for k, v in summary.items() if k != "per_class"},
    )  # fmt: skip


def _inputs(args: argparse.Namespace):
    """(rgb, depth in metres, label, K, model points or None) from a frame or raw files."""
    from ycb_tools.clikit import read_rgbd
    from ycb_tools.reader import YCBVideo, read_mask

    if args.root:
        if not args.frame:
            raise ValueError("--root needs --frame")
        dataset = YCBVideo(args.root)
        frame = dataset.frame(args.frame)
        models = {}
        for cid in frame.class_ids:
            try:
                models[cid] = dataset.model_points(cid)
            except (OSError, ValueError):
                pass
        return frame.rgb, frame.depth, frame.label, frame.K, models
    if not (args.rgb and args.depth and args.label and args.intrinsics):
        raise ValueError("give --root/--frame, or --rgb --depth --label --intrinsics")
    rgb, depth, K = read_rgbd(args)
    return rgb, depth, read_mask(args.label), K, None


def _check_label(label, path: Path, num_objects: int) -> None:
    """A --label image must hold some object and only class ids 1..``num_objects`` (the
    checkpoint's); YCBFormatError naming the file otherwise."""
    import numpy as np

    from ycb_tools.errors import YCBFormatError

    ids = np.flatnonzero(np.bincount(label.ravel()))
    ids = ids[ids > 0]
    if ids.size == 0:
        raise YCBFormatError(path, "label image has no object (every pixel is 0, background)")
    outside = [int(i) for i in ids if i > num_objects]
    if outside:
        raise YCBFormatError(
            path, f"class ids {outside} are outside 1..{num_objects} of the checkpoint"
        )


def _predict(args: argparse.Namespace) -> int:
    import numpy as np

    from densefusion_sym.estimator import PoseEstimator, icp_config
    from densefusion_sym.viz import draw_poses
    from ycb_tools.clikit import check_output_file
    from ycb_tools.files import write_bytes_atomic
    from ycb_tools.writer import encode_png

    check_output_file(args.out, "--out")
    check_output_file(args.viz, "--viz")
    rgb, depth, label, K, models = _inputs(args)
    estimator = PoseEstimator.load(
        args.checkpoint, args.device, args.pretrained, args.amp, args.depth_gate,
        icp_config(args.icp_iterations),
    )  # fmt: skip
    if not args.root:
        _check_label(label, args.label, estimator.model.posenet.config.num_objects)
    found = estimator.estimate(rgb, depth, label, K, refine=not args.no_refine)
    text = json.dumps({"objects": [o.to_dict() for o in found]}, indent=1) + "\n"
    png = None
    if args.viz:  # encoded before anything is written: no JSON without its image
        image = draw_poses(rgb, K, found, models)
        png = encode_png(np.ascontiguousarray(image[..., ::-1]), args.viz)
    if args.out:
        write_bytes_atomic(args.out, text.encode())
    else:
        print(text, end="")
    if png is not None:
        write_bytes_atomic(args.viz, png)
    return 0


def _export(args: argparse.Namespace) -> int:
    from densefusion_sym.build import CHECKPOINT_KIND
    from symmetrynet.engine.checkpoint import checkpoint_contents, export_weights, load_checkpoint
    from ycb_tools.clikit import check_output_file

    check_output_file(args.out, "--out")
    with checkpoint_contents(args.checkpoint):
        config = dict(load_checkpoint(args.checkpoint, CHECKPOINT_KIND)["config"])
    # the run's own paths mean nothing to another installation: kept as names only
    for key in ("data", "train_list", "val_list", "out", "symnet_checkpoint", "init_checkpoint"):
        config[key] = Path(config[key]).name if config.get(key) else ""
    config["extra_data"] = [
        {k: Path(v).name if v else "" for k, v in extra.items()}
        for extra in config.get("extra_data", [])
    ]
    export_weights(args.checkpoint, args.out, CHECKPOINT_KIND, not args.fp32, config)
    print(f"wrote {args.out} ({args.out.stat().st_size / 1e6:.1f} MB)")
    return 0


def _demo(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from densefusion_sym.demo import DemoConfig, run_demo
    from ycb_tools.clikit import check_output_folder

    values = {
        k: getattr(args, k)
        for k in (
            "out",
            "root",
            "train_list",
            "test_list",
            "real_root",
            "real_list",
            "frames",
            "symnet_epochs",
            "pose_epochs",
            "points",
            "model_points",
            "batch_size",
            "max_test_frames",
            "max_real_frames",
            "max_symmetry_objects",
            "budget_min",
            "workers",
            "seed",
            "device",
        )  # fmt: skip
        if getattr(args, k) is not None
    }
    values = {k: str(v) if isinstance(v, Path) else v for k, v in values.items()}
    values["baseline"] = not args.no_baseline
    values["shipped"] = not args.no_shipped
    cfg = DemoConfig.quick(**values) if args.quick else DemoConfig(**values)
    check_output_folder(cfg.out, "--out")
    bars: dict[str, tqdm] = {}

    def progress(stage: str, done: int, total: int, info: dict) -> None:
        bar = bars.get(stage)
        if bar is None or done < bar.n:
            if bar is not None:
                bar.close()
            bar = bars[stage] = tqdm(total=total or None, desc=f"demo: {stage}", file=sys.stderr)
        bar.update(done - bar.n)
        shown = {k: f"{v:.3f}" for k, v in info.items() if k in ("total", "dis", "pose")}
        if shown:
            bar.set_postfix(shown, refresh=False)

    try:
        result = run_demo(cfg, progress)
    finally:
        for bar in bars.values():
            bar.close()
    print(result["report"])
    minutes = result["timings_s"]["total_s"] / 60
    print(f"report: {Path(cfg.out) / 'report'} ({minutes:.1f} min of {cfg.budget_min:g})")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from densefusion_sym.config import TrainConfig
    from densefusion_sym.demo import DemoConfig
    from symmetrynet.engine.clikit import (
        add_amp_argument,
        add_depth_gate_argument,
        add_icp_argument,
        add_predict_arguments,
        add_train_command,
    )
    from symmetrynet.engine.device import DEVICE_NAMES
    from ycb_tools.clikit import new_parser

    parser, sub = new_parser("dfsym", __doc__)

    help = "train DenseFusion-sym on a YCB-Video-format dataset"
    add_train_command(sub, help, TrainConfig(), train_flags(), _train)

    p = sub.add_parser("predict", help="estimate the poses of the objects of one image")
    p.add_argument(
        "--checkpoint", type=Path, help="best.pt or last.pt (default: the shipped weights)"
    )
    p.add_argument(
        "--pretrained", choices=("joint", "plain"), default="joint",
        help="without --checkpoint: the shipped model with symmetry features (joint) or "
        "plain DenseFusion (default joint)",
    )  # fmt: skip
    add_predict_arguments(
        p,
        "frame, e.g. 0048/000001 (its label image gives the masks)",
        "PNG with the projected model points",
    )
    p.add_argument(
        "--label", type=Path, help="label PNG: class id per pixel, 0 = background (>= 1 object)"
    )
    p.add_argument("--no-refine", action="store_true", help="skip the refiner")
    add_amp_argument(p)
    add_depth_gate_argument(p)
    add_icp_argument(p)
    p.set_defaults(run=_predict)

    e = sub.add_parser("export", help="write the weights and config of a run for inference")
    e.add_argument("--checkpoint", type=Path, required=True, help="best.pt or last.pt")
    e.add_argument("--out", type=Path, required=True, help="weights file to write")
    e.add_argument("--fp32", action="store_true", help="keep float32 weights (default float16)")
    e.set_defaults(run=_export)

    d = sub.add_parser(
        "demo",
        help="score the shipped models on fresh renders (and real frames with --real-root), "
        "then check that training works, within a time budget; write a report",
    )
    dc, dq = DemoConfig(), DemoConfig.quick()  # the defaults shown; the values come from them
    d.add_argument("--out", type=Path, help=f"run folder (default {dc.out})")
    d.add_argument(
        "--quick", action="store_true",
        help=f"a first look (a budget of {dq.budget_min:g} min, smaller sizes)",
    )  # fmt: skip
    d.add_argument(
        "--budget-min", type=float,
        help=f"minutes for the whole run; the training stages share what the evaluations of "
        f"the shipped models leave (default {dc.budget_min:g}, --quick {dq.budget_min:g})",
    )  # fmt: skip
    d.add_argument("--root", type=Path, help="a YCB-Video root instead of synthetic data")
    d.add_argument("--train-list", type=Path, help="with --root (default image_sets/train.txt)")
    d.add_argument("--test-list", type=Path, help="with --root (default image_sets/test.txt)")
    d.add_argument(
        "--real-root", type=Path,
        help="a YCB-Video root of real frames the shipped models are also scored on (read "
        "where it is; e.g. the root scripts/real_dev_root.sh prints)",
    )  # fmt: skip
    d.add_argument(
        "--real-list", type=Path,
        help="with --real-root: its frames (default image_sets/real.txt where it exists, "
        "else image_sets/test.txt)",
    )  # fmt: skip
    d.add_argument(
        "--max-real-frames", type=int,
        help=f"real frames scored (0 = all; default all, --quick {dq.max_real_frames})",
    )  # fmt: skip
    d.add_argument(
        "--max-symmetry-objects", type=int,
        help=f"objects of each symmetry evaluation (0 = all; default "
        f"{dc.max_symmetry_objects}, --quick {dq.max_symmetry_objects})",
    )  # fmt: skip
    d.add_argument("--frames", type=int, help=f"synthetic frames (default {dc.frames})")
    d.add_argument(
        "--symnet-epochs", type=int,
        help=f"most SymmetryNet epochs, within its budget (default {dc.symnet_epochs})",
    )  # fmt: skip
    d.add_argument(
        "--pose-epochs", type=int,
        help=f"most pose network epochs, within its budget (default {dc.pose_epochs})",
    )  # fmt: skip
    d.add_argument("--points", type=int, help=f"points per object (default {dc.points})")
    d.add_argument(
        "--model-points", type=int, help=f"model points in the loss (default {dc.model_points})"
    )
    d.add_argument("--batch-size", type=int, help=f"(default {dc.batch_size})")
    d.add_argument("--max-test-frames", type=int, help="test frames evaluated (default all)")
    d.add_argument("--no-baseline", action="store_true", help="skip plain DenseFusion")
    d.add_argument("--no-shipped", action="store_true", help="do not evaluate the shipped models")
    d.add_argument("--workers", type=int, help=f"rendering processes (default {dc.workers})")
    d.add_argument("--seed", type=int, help=f"(default {dc.seed})")
    d.add_argument("--device", choices=DEVICE_NAMES, help=f"(default {dc.device})")
    d.set_defaults(run=_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    from ycb_tools.clikit import run

    return run(build_parser(), argv, (ValueError, OSError, FloatingPointError))


if __name__ == "__main__":
    sys.exit(main())
