"""``symnet``: train, predict and annotate symmetries."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

import numpy as np


def _train(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from symmetrynet.checkpoint import load_checkpoint
    from symmetrynet.config import TrainConfig, train_config_from_dict
    from symmetrynet.model import ModelConfig
    from symmetrynet.predictor import CHECKPOINT_KIND
    from symmetrynet.train import train

    if args.resume:
        state = load_checkpoint(Path(args.resume) / "last.pt", CHECKPOINT_KIND)
        cfg = train_config_from_dict(state["config"])
        if args.epochs:
            cfg.epochs = args.epochs
    else:
        missing = [f"--{n}" for n in ("data", "train_list", "out") if not getattr(args, n)]
        if missing:
            raise ValueError(f"{', '.join(missing)} required (or --resume RUN)")
        model = ModelConfig(use_rgb=not args.no_rgb, counterparts=not args.no_counterparts)
        cfg = TrainConfig(
            data=str(args.data), train_list=str(args.train_list),
            val_list=str(args.val_list or ""), out=str(args.out), epochs=args.epochs or 10,
            batch_size=args.batch_size, lr=args.lr, workers=args.workers, seed=args.seed,
            max_val_samples=args.max_val, device=args.device, model=model,
        )  # fmt: skip
        cfg.predict.num_points = args.points
        cfg.predict.verify = not args.no_verify
    bar = None

    def progress(step: int, total: int, losses: dict) -> None:
        nonlocal bar
        if bar is None or step == 1:
            if bar is not None:
                bar.close()
            bar = tqdm(total=total, desc="symnet train", unit="batch", file=sys.stderr)
        bar.update(1)
        bar.set_postfix({k: f"{v:.3f}" for k, v in losses.items() if k != "total"}, refresh=False)
        bar.set_description(f"symnet train loss {losses['total']:.3f}")

    summary = train(cfg, resume=bool(args.resume), progress=progress)
    if bar is not None:
        bar.close()
    brief = {k: v.get("best_f1") if isinstance(v, dict) else v for k, v in summary.items()}
    print(f"done: {cfg.out} (last.pt, best.pt); validation {json.dumps(brief)}")
    return 0


def _read_intrinsics(path: Path) -> np.ndarray:
    data = json.loads(path.read_text())
    if "K" in data:
        return np.asarray(data["K"], dtype=np.float64)
    try:
        fx, fy, cx, cy = (float(data[k]) for k in ("fx", "fy", "cx", "cy"))
    except KeyError as e:
        raise ValueError(f"{path}: intrinsics need 'K' or fx, fy, cx, cy (missing {e})") from None
    return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])


def _inputs(args: argparse.Namespace):
    """(rgb, depth in metres, mask, K) from a YCB-Video frame or raw image files."""
    from ycb_tools.reader import YCBVideo, read_png

    if args.root:
        if not args.frame or args.class_id is None:
            raise ValueError("--root needs --frame and --class-id")
        frame = YCBVideo(args.root).frame(args.frame)
        if args.class_id not in frame.class_ids:
            raise ValueError(f"class {args.class_id} is not in frame {frame.name}")
        return frame.rgb, frame.depth, frame.mask(args.class_id), frame.K
    if not (args.rgb and args.depth and args.mask and args.intrinsics):
        raise ValueError("give --root/--frame/--class-id, or --rgb --depth --mask --intrinsics")
    import cv2

    bgr = read_png(args.rgb) if args.rgb.suffix.lower() == ".png" else cv2.imread(str(args.rgb))
    if bgr is None:
        raise ValueError(f"{args.rgb}: cannot read image")
    if bgr.ndim != 3 or bgr.shape[2] not in (3, 4):
        raise ValueError(f"{args.rgb}: colour image must have 3 or 4 channels")
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGRA2RGB if bgr.shape[2] == 4 else cv2.COLOR_BGR2RGB)
    raw = read_png(args.depth)
    if raw.ndim != 2:
        raise ValueError(f"{args.depth}: depth must be a single-channel image")
    depth = raw.astype(np.float32) / float(args.depth_scale)
    mask = read_png(args.mask)
    mask = (mask if mask.ndim == 2 else mask[..., 0]) > 0
    return rgb, depth, mask, _read_intrinsics(args.intrinsics)


def _predict(args: argparse.Namespace) -> int:
    from symmetrynet.predictor import SymmetryPredictor
    from symmetrynet.viz import draw_symmetries
    from ycb_tools.writer import write_bytes_atomic

    rgb, depth, mask, K = _inputs(args)
    predictor = SymmetryPredictor.from_checkpoint(args.checkpoint, device=args.device)
    if args.no_verify:
        predictor.config.verify = False
    found = predictor.predict(rgb, depth, mask, K)
    text = json.dumps({"symmetries": [s.to_dict() for s in found]}, indent=1) + "\n"
    if args.out:
        write_bytes_atomic(args.out, text.encode())
    else:
        print(text, end="")
    if args.viz:
        import cv2

        image = draw_symmetries(rgb, depth, mask, K, found)
        ok, buf = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
        if not ok:
            raise ValueError(f"{args.viz}: cannot encode the picture")
        write_bytes_atomic(args.viz, buf.tobytes())
    return 0


def _annotate(args: argparse.Namespace) -> int:
    import trimesh

    from symmetrynet.detect import detect_symmetries, to_registry_entry
    from ycb_tools.reader import read_points_xyz
    from ycb_tools.writer import write_bytes_atomic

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
    parser = argparse.ArgumentParser(prog="symnet", description=__doc__)
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress")
    sub = parser.add_subparsers(dest="command", required=True)

    t = sub.add_parser("train", help="train SymmetryNet on a YCB-Video-format dataset")
    t.add_argument("--data", type=Path, help="dataset root")
    t.add_argument("--train-list", type=Path, help="list file of training frames")
    t.add_argument("--val-list", type=Path, help="list file of validation frames")
    t.add_argument("--out", type=Path, help="run folder")
    t.add_argument("--resume", type=Path, help="continue the run in this folder")
    t.add_argument("--epochs", type=int, default=0, help="epochs (default 10)")
    t.add_argument("--batch-size", type=int, default=8)
    t.add_argument("--lr", type=float, default=1e-4)
    t.add_argument("--workers", type=int, default=0, help="DataLoader workers")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--points", type=int, default=1000, help="points per object")
    t.add_argument("--max-val", type=int, default=200, help="validation objects per epoch")
    t.add_argument("--device", default="auto", choices=("auto", "cpu", "cuda"))
    t.add_argument("--no-rgb", action="store_true", help="ablation: geometry only")
    t.add_argument("--no-counterparts", action="store_true", help="ablation: no counterparts")
    t.add_argument("--no-verify", action="store_true", help="ablation: no verification")
    t.set_defaults(run=_train)

    p = sub.add_parser("predict", help="predict the symmetries of one object")
    p.add_argument("--checkpoint", type=Path, required=True, help="best.pt or last.pt")
    p.add_argument("--root", type=Path, help="YCB-Video root")
    p.add_argument("--frame", help="frame, e.g. 0048/000001")
    p.add_argument("--class-id", type=int, help="object of the frame (1-based)")
    p.add_argument("--rgb", type=Path, help="colour image")
    p.add_argument("--depth", type=Path, help="16-bit depth PNG")
    p.add_argument("--mask", type=Path, help="mask PNG (non-zero = object)")
    p.add_argument("--intrinsics", type=Path, help='JSON {"fx","fy","cx","cy"} or {"K"}')
    p.add_argument("--depth-scale", type=float, default=1000.0, help="depth units per metre")
    p.add_argument("--out", type=Path, help="JSON to write (default: print)")
    p.add_argument("--viz", type=Path, help="PNG with planes (red) and axes (green)")
    p.add_argument("--no-verify", action="store_true", help="skip the visibility check")
    p.add_argument("--device", default="cpu")
    p.set_defaults(run=_predict)

    a = sub.add_parser("annotate", help="detect symmetries of complete meshes or points.xyz")
    a.add_argument("inputs", type=Path, nargs="+", help="mesh files or points.xyz files")
    a.add_argument("--out", type=Path, required=True, help="JSON in the registry's format")
    a.add_argument("--samples", type=int, default=4000, help="surface points per mesh")
    a.set_defaults(run=_annotate)
    return parser


def main(argv: list[str] | None = None) -> int:
    from symmetrynet.checkpoint import CheckpointError
    from ycb_tools.errors import YCBFormatError

    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING)
    try:
        return args.run(args)
    except (CheckpointError, YCBFormatError, ValueError, OSError, FloatingPointError) as e:
        print(f"symnet {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
