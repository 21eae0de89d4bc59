"""``symnet``: train, predict and annotate symmetries."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def train_flags() -> tuple:
    """``symnet train``'s own flags, each bound to its field of
    :class:`symmetrynet.config.TrainConfig`."""
    from symmetrynet.aggregate import METHODS
    from symmetrynet.engine.clikit import Flag
    from symmetrynet.losses import LOSS_SHAPES

    return (
        Flag("--init", "init_checkpoint", "start from the network of a symnet train "
             "checkpoint or exported weights (fresh optimiser and schedule), to fine-tune"),
        Flag("--points", "predict.num_points", "points per object"),
        Flag("--crop-size", "predict.crop_size", "side of the RGB crop"),
        Flag("--no-rgb", "model.use_rgb", "ablation: geometry only", negate=True),
        Flag("--no-counterparts", "model.counterparts", "ablation: no counterparts", negate=True),
        Flag("--paper-normals", "model.explicit_normals",
             "plane normals from the counterpart offsets (the paper) instead of their own head",
             negate=True),
        Flag("--no-verify", "predict.verify", "ablation: no verification", negate=True),
        Flag("--distance-unit", "loss.distance_unit", "metres; unit of the regression losses"),
        Flag("--lr-step", "lr_step_epochs", "multiply the lr by --lr-gamma every N epochs"),
        Flag("--lr-gamma", "lr_gamma", "the lr factor of --lr-step"),
        Flag("--loss-shape", "loss.shape",
             "robust: smooth L1 distances and angles; squared: the paper's squared distances",
             choices=LOSS_SHAPES),
        Flag("--match-points", "model.match_points", "heat-map columns per point (0 = all N)"),
        Flag("--train-points", "train_points", "points per training sample (0 = --points)"),
        Flag("--roll-deg", "roll_deg", "+-degrees of roll augmentation (0 = off)"),
        Flag("--reflection-slots", "model.num_reflections",
             "reflection outputs (M_ref; at least the most planes of a training object)"),
        Flag("--rotation-slots", "model.num_rotations", "rotation outputs (M_rot)"),
        Flag("--skip-over-slots", "skip_over_slots",
             "leave out the objects with more symmetries than the slots (counted in the log) "
             "instead of stopping at the first"),
        Flag("--aggregation", "predict.aggregation.method",
             "slot: one candidate per output slot; dbscan: the paper's clustering",
             choices=METHODS),
    )  # fmt: skip


def _train(args: argparse.Namespace) -> int:
    from symmetrynet.config import TrainConfig, train_config_from_dict
    from symmetrynet.engine.clikit import train_command
    from symmetrynet.predictor import CHECKPOINT_KIND
    from symmetrynet.train import train

    return train_command(
        args, TrainConfig(), train_config_from_dict, train_flags(), CHECKPOINT_KIND, train,
        lambda cfg: "symnet train",
        lambda summary: {k: v.get("best_f1") if isinstance(v, dict) else v
                         for k, v in summary.items()},
    )  # fmt: skip


def _inputs(args: argparse.Namespace):
    """(rgb, depth in metres, mask, K) from a YCB-Video frame or raw image files."""
    from ycb_tools.clikit import read_rgbd
    from ycb_tools.errors import YCBFormatError
    from ycb_tools.reader import YCBVideo, read_mask

    if args.root:
        if not args.frame or args.class_id is None:
            raise ValueError("--root needs --frame and --class-id")
        frame = YCBVideo(args.root).frame(args.frame)
        if args.class_id not in frame.class_ids:
            raise ValueError(f"class {args.class_id} is not in frame {frame.name}")
        mask = frame.mask(args.class_id)
        if not mask.any():
            raise ValueError(f"class {args.class_id} has no labelled pixel in frame {frame.name}")
        return frame.rgb, frame.depth, mask, frame.K
    if not (args.rgb and args.depth and args.mask and args.intrinsics):
        raise ValueError("give --root/--frame/--class-id, or --rgb --depth --mask --intrinsics")
    rgb, depth, K = read_rgbd(args)
    mask = read_mask(args.mask) > 0
    if not mask.any():
        raise YCBFormatError(args.mask, "mask is empty (no non-zero pixel)")
    return rgb, depth, mask, K


def _predict(args: argparse.Namespace) -> int:
    import numpy as np

    from symmetrynet.predictor import SymmetryPredictor
    from symmetrynet.viz import draw_segmentation, draw_symmetries
    from ycb_tools.clikit import check_output_file
    from ycb_tools.files import write_bytes_atomic
    from ycb_tools.writer import encode_png

    check_output_file(args.out, "--out")
    check_output_file(args.viz, "--viz")
    check_output_file(args.segment, "--segment")
    rgb, depth, mask, K = _inputs(args)
    predictor = SymmetryPredictor.load(
        args.checkpoint, args.device, verify=not args.no_verify, depth_gate=args.depth_gate
    )
    result: dict = {}
    pictures = []  # encoded before anything is written: no JSON without its images
    if args.segment:
        seg = predictor.segment(rgb, depth, mask, K)
        found = seg.symmetries
        result["segments"] = [
            {"label": k, "symmetries": list(syms), "pixels": n}
            for k, (syms, n) in enumerate(zip(seg.segments, seg.counts(), strict=True), start=1)
        ]
        result["outlier_pixels"] = int((seg.labels == 0).sum())
        image = draw_segmentation(rgb, seg.labels)
        pictures.append(
            (args.segment, encode_png(np.ascontiguousarray(image[..., ::-1]), args.segment))
        )
    else:
        found = predictor.predict(rgb, depth, mask, K)
    result = {"symmetries": [s.to_dict() for s in found], **result}
    text = json.dumps(result, indent=1) + "\n"
    if args.viz:
        image = draw_symmetries(rgb, depth, mask, K, found)
        pictures.append((args.viz, encode_png(np.ascontiguousarray(image[..., ::-1]), args.viz)))
    if args.out:
        write_bytes_atomic(args.out, text.encode())
    else:
        print(text, end="")
    for path, png in pictures:
        write_bytes_atomic(path, png)
    return 0


def _export(args: argparse.Namespace) -> int:
    from dataclasses import asdict

    from symmetrynet.engine.checkpoint import checkpoint_contents, export_weights, load_checkpoint
    from symmetrynet.predictor import CHECKPOINT_KIND, PredictConfig
    from ycb_tools.clikit import check_output_file

    check_output_file(args.out, "--out")
    config = None
    if args.inference_defaults:
        with checkpoint_contents(args.checkpoint):
            config = dict(load_checkpoint(args.checkpoint, CHECKPOINT_KIND)["config"])
            kept = ("num_points", "crop_size", "min_points")
            config["predict"] = {
                **asdict(PredictConfig()),
                **{k: v for k, v in config["predict"].items() if k in kept},
            }
    export_weights(args.checkpoint, args.out, CHECKPOINT_KIND, not args.fp32, config)
    print(f"wrote {args.out} ({args.out.stat().st_size / 1e6:.1f} MB)")
    return 0


def _annotate(args: argparse.Namespace) -> int:
    import trimesh

    from symmetrynet.detect import detect_symmetries, to_registry_entry
    from ycb_tools.clikit import check_output_file
    from ycb_tools.files import write_bytes_atomic
    from ycb_tools.reader import read_points_xyz

    check_output_file(args.out, "--out")
    if args.samples < 1:
        raise ValueError(f"--samples must be >= 1, got {args.samples}")
    objects = {}
    for path in args.inputs:
        if path.suffix == ".xyz":
            name = path.parent.name if path.stem == "points" else path.stem
            points = read_points_xyz(path)
        else:
            try:
                mesh = trimesh.load(path, force="mesh")
            except Exception as e:
                raise ValueError(f"{path}: cannot load mesh ({type(e).__name__}: {e})") from None
            if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
                raise ValueError(f"{path}: not a triangle mesh")
            name = path.stem
            points, _ = trimesh.sample.sample_surface(mesh, args.samples, seed=0)
        found = detect_symmetries(points)
        objects[name] = to_registry_entry(found)
        kinds = ", ".join(
            f"{type(d.symmetry).__name__.lower()} ({1000 * d.residual:.1f} mm)" for d in found
        )
        print(f"{name}: {kinds or 'no symmetry'}")
    text = json.dumps({"_source": "symnet annotate", "objects": objects}, indent=1) + "\n"
    write_bytes_atomic(args.out, text.encode())
    print(f"wrote {args.out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from symmetrynet.config import TrainConfig
    from symmetrynet.engine.clikit import (
        add_depth_gate_argument,
        add_predict_arguments,
        add_train_command,
    )
    from ycb_tools.clikit import new_parser

    parser, sub = new_parser("symnet", __doc__)

    help = "train SymmetryNet on a YCB-Video-format dataset"
    add_train_command(sub, help, TrainConfig(), train_flags(), _train)

    p = sub.add_parser("predict", help="predict the symmetries of one object")
    p.add_argument(
        "--checkpoint", type=Path, help="best.pt or last.pt (default: the shipped weights)"
    )
    add_predict_arguments(p, "frame, e.g. 0048/000001", "PNG with planes (red) and axes (green)")
    p.add_argument("--class-id", type=int, help="object of the frame (1-based)")
    p.add_argument("--mask", type=Path, help="mask PNG (non-zero = object)")
    p.add_argument("--no-verify", action="store_true", help="skip the visibility check")
    add_depth_gate_argument(p, "the checkpoint's")
    p.add_argument(
        "--segment",
        type=Path,
        help="PNG of the symmetry-induced segmentation: the mask's parts whose points support "
        "the same symmetries, each in a colour, outliers grey (the JSON lists the segments)",
    )
    p.set_defaults(run=_predict)

    e = sub.add_parser("export", help="write the weights and config of a run for inference")
    e.add_argument("--checkpoint", type=Path, required=True, help="best.pt or last.pt")
    e.add_argument("--out", type=Path, required=True, help="weights file to write")
    e.add_argument("--fp32", action="store_true", help="keep float32 weights (default float16)")
    e.add_argument(
        "--inference-defaults",
        action="store_true",
        help="replace the run's aggregation, refinement and verification settings by this "
        "version's defaults (the sample sizes stay)",
    )
    e.set_defaults(run=_export)

    a = sub.add_parser("annotate", help="detect symmetries of complete meshes or points.xyz")
    a.add_argument("inputs", type=Path, nargs="+", help="mesh files or points.xyz files")
    a.add_argument("--out", type=Path, required=True, help="JSON in the registry's format")
    a.add_argument("--samples", type=int, default=4000, help="surface points per mesh")
    a.set_defaults(run=_annotate)
    return parser


def main(argv: list[str] | None = None) -> int:
    from ycb_tools.clikit import run

    return run(build_parser(), argv, (ValueError, OSError, FloatingPointError))


if __name__ == "__main__":
    sys.exit(main())
