"""``ycb-eval``: evaluate pose estimates and symmetry predictions on YCB-Video frames.

``ycb-eval pose`` scores a DenseFusion-sym checkpoint run on the listed frames (or a folder of
``dfsym predict`` JSON files, ``DIR/<frame name>.json``) with the YCB-Video protocol and writes
metrics.json, report.md and accuracy plots; ``ycb-eval symmetry`` scores a SymmetryNet
checkpoint's symmetries of every GT object (GT masks) under both dense-error conventions (the
paper's and the released scripts'), pooled and per class, and writes metrics.json (also as
symmetry.json), report.md and PR plots.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

THRESHOLDS = ("paper", "released")


def _bar(desc: str, total: int | None, unit: str):
    """A tqdm bar on stderr, shown only on a terminal; returns (update, close)."""
    from tqdm import tqdm

    bar = tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, disable=None)

    def update(done: int, total: int | None = None) -> None:
        if total is not None and bar.total != total:
            bar.total = total
        bar.update(done - bar.n)

    return update, bar.close


def _pose(args: argparse.Namespace) -> int:
    from densefusion_sym.evaluate import evaluate_poses, evaluate_results
    from ycb_eval.bop import bop_rows, format_bop_csv
    from ycb_eval.pose_metrics import format_rotation_table, format_table
    from ycb_eval.report import write_pose_report
    from ycb_tools import registry
    from ycb_tools.clikit import check_output_folder
    from ycb_tools.files import write_bytes_atomic
    from ycb_tools.reader import YCBVideo

    if args.results and args.masks != "gt":
        raise ValueError(
            "--masks applies to --checkpoint or --pretrained only (results carry their own)"
        )
    if args.results and args.depth_gate is not None:
        raise ValueError("--depth-gate applies to --checkpoint or --pretrained only")
    if args.results and args.icp_iterations is not None:
        raise ValueError("--icp-iterations applies to --checkpoint or --pretrained only")
    if args.results and (args.mask_adjust or args.seed):
        raise ValueError("--mask-adjust and --seed apply to --checkpoint or --pretrained only")
    check_output_folder(args.out, "--out")  # folders are made when the results are written
    if args.export_bop:
        if args.export_bop.is_dir():
            raise ValueError(f"--export-bop {args.export_bop}: is a folder, give a CSV file")
        check_output_folder(args.export_bop.parent, "--export-bop")
    common = dict(
        root=args.root,
        list_file=args.list,
        symmetric_list=args.symmetric_list,
        max_frames=args.max_frames,
    )
    update, close = _bar("ycb-eval pose", None, "frame")
    try:
        if args.checkpoint or args.pretrained:
            from densefusion_sym.estimator import PoseEstimator, icp_config

            estimator = PoseEstimator.load(
                args.checkpoint, args.device, args.pretrained, args.amp, args.depth_gate,
                icp_config(args.icp_iterations),
            )  # fmt: skip
            ev = evaluate_poses(
                estimator, **common, refine=not args.no_refine, progress=update,
                masks=args.masks, mask_adjust=args.mask_adjust, seed=args.seed,
            )  # fmt: skip
        else:
            ev = evaluate_results(args.results, **common, progress=update)
    finally:
        close()
    if args.export_bop:
        rows = bop_rows(ev.estimates, YCBVideo(args.root).model_points, ev.times)
        args.export_bop.parent.mkdir(parents=True, exist_ok=True)
        write_bytes_atomic(args.export_bop, format_bop_csv(rows).encode())
        print(f"BOP19 CSV: {args.export_bop} ({len(rows)} estimates)")
    symmetric = registry.symmetric_class_list(args.symmetric_list).class_ids
    write_pose_report(args.out, ev.summary, ev.records, symmetric, class_names=ev.class_names)
    print(format_table(ev.summary), end="")
    print(format_rotation_table(ev.summary), end="")
    print(f"report: {args.out} (metrics.json, report.md, accuracy_*.png)")
    return 0


def _symmetry(args: argparse.Namespace) -> int:
    from symmetrynet.evaluate import evaluate_symmetries
    from symmetrynet.predictor import SymmetryPredictor
    from ycb_eval.report import write_symmetry_report
    from ycb_eval.symmetry_eval import SYMMETRY_TYPES
    from ycb_eval.symmetry_metrics import PAPER_THRESHOLD, RELEASED_THRESHOLD
    from ycb_tools.clikit import check_output_folder
    from ycb_tools.reader import YCBVideo, listed_frames

    threshold = {"paper": PAPER_THRESHOLD, "released": RELEASED_THRESHOLD}[args.threshold]
    check_output_folder(args.out, "--out")  # made when the report is written
    predictor = SymmetryPredictor.load(
        args.checkpoint, args.device, verify=not args.no_verify, depth_gate=args.depth_gate
    )
    dataset = YCBVideo(args.root)
    names = listed_frames(dataset, args.list)
    frames = (dataset.frame(n) for n in names)
    update, close = _bar("ycb-eval symmetry", args.max_objects or None, "object")
    try:
        ev = evaluate_symmetries(
            predictor,
            frames,
            threshold=threshold,
            baseline=args.baseline == "geometric",
            max_objects=args.max_objects,
            class_names=dataset.class_names,
            seed=args.seed,
            progress=update,
            annotations=dataset.symmetry_table,
        )
    finally:
        close()
    if ev.objects == 0:
        raise ValueError(f"no object could be evaluated ({len(ev.skipped)} skipped)")
    summary, baseline = ev.summary(), ev.baseline_summary()
    write_symmetry_report(args.out, summary, baseline)
    print(f"{ev.objects} objects, {len(ev.skipped)} skipped; dense-error threshold {threshold:.3f}")

    def lines(get) -> None:
        for kind in SYMMETRY_TYPES:
            for who, s in (("predictor", summary), ("geometric", baseline)):
                if s is None:
                    continue
                e = get(s)[kind]
                print(
                    f"{kind:<10} {who:<9} AP {e['ap']:.3f}  best F1 {e['best_f1']:.3f} "
                    f"(P {e['precision']:.3f}, R {e['recall']:.3f}; {e['num_predictions']} "
                    f"predictions, {e['num_gt']} GT)"
                )

    lines(lambda s: s)
    released = summary["conventions"]["released"]
    print(
        f"released convention (normaliser max ||T(P) - P||, threshold "
        f"{released['error_threshold']:.3f}, no one-to-one matching):"
    )
    lines(lambda s: s["conventions"]["released"])
    print(
        f"report: {args.out} (metrics.json, symmetry.json, report.md, pr_reflection.png, "
        "pr_rotation.png)"
    )
    return 0


def build_parser() -> argparse.ArgumentParser:
    from symmetrynet.engine.clikit import (
        add_amp_argument,
        add_depth_gate_argument,
        add_icp_argument,
        device_type,
        non_negative_int,
    )
    from ycb_tools import registry
    from ycb_tools.clikit import new_parser

    parser, sub = new_parser("ycb-eval", __doc__)

    p = sub.add_parser("pose", help="ADD, ADD-S, ADD(-S) AUC and <2cm of pose estimates")
    p.add_argument("--root", type=Path, required=True, help="YCB-Video root")
    p.add_argument("--list", type=Path, required=True, help="list file of frames, e.g. keyframe")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--checkpoint", type=Path, help="dfsym train checkpoint to run")
    src.add_argument(
        "--pretrained", choices=("joint", "plain"),
        help="run the shipped model (PoseEstimator.pretrained: with its depth gate)",
    )  # fmt: skip
    src.add_argument(
        "--results",
        metavar="DIR",
        type=Path,
        help="folder of dfsym predict JSONs, DIR/<frame name>.json "
        "(e.g. DIR/data/0048/000001.json)",
    )
    p.add_argument(
        "--masks",
        metavar="gt|DIR",
        default="gt",
        help="'gt' (the frame's label) or a folder of label PNGs "
        "DIR/<frame name>-label.png (e.g. DIR/data/0048/000001-label.png)",
    )
    p.add_argument(
        "--mask-adjust",
        metavar="PX",
        type=int,
        default=0,
        help="erode (< 0) or dilate (> 0) each object's mask by PX pixels first: how much the "
        "scores lean on the labels' edges (default 0)",
    )
    p.add_argument(
        "--seed",
        type=non_negative_int,
        default=0,
        help="seed of the estimator's point sampling (default 0)",
    )
    p.add_argument("--out", type=Path, required=True, help="report folder")
    p.add_argument(
        "--symmetric-list",
        default=registry.DEFAULT_SYMMETRIC_LIST,
        choices=sorted(registry.SYMMETRIC_CLASSES),
        help="classes scored with ADD-S in ADD(-S)",
    )
    p.add_argument(
        "--max-frames",
        metavar="N",
        type=non_negative_int,
        default=0,
        help="first N frames (0: all)",
    )
    p.add_argument("--no-refine", action="store_true", help="skip the refiner")
    add_amp_argument(p)
    add_depth_gate_argument(p)
    add_icp_argument(p)
    p.add_argument(
        "--export-bop", metavar="CSV", type=Path, help="also write a BOP19 results CSV here"
    )
    p.add_argument("--device", default="cpu", type=device_type, help="cpu, cuda or cuda:N")
    p.set_defaults(run=_pose)

    s = sub.add_parser("symmetry", help="symmetry precision-recall of a SymmetryNet checkpoint")
    s.add_argument("--root", type=Path, required=True, help="YCB-Video root")
    s.add_argument("--list", type=Path, required=True, help="list file of frames")
    s.add_argument(
        "--checkpoint", type=Path, help="symnet train checkpoint (default: the shipped weights)"
    )
    s.add_argument("--no-verify", action="store_true", help="skip the visibility verification")
    add_depth_gate_argument(s, "the checkpoint's; the scores stay on all of the mask's points")
    s.add_argument("--out", type=Path, required=True, help="report folder")
    s.add_argument(
        "--baseline",
        choices=("geometric",),
        help="also score the geometric detector on the same points",
    )
    s.add_argument(
        "--threshold",
        default="paper",
        choices=THRESHOLDS,
        help="dense-error threshold of the headline figures (paper normaliser and "
        "one-to-one matching): paper 0.25, released tan(15 deg); metrics.json always holds "
        "both full conventions as well",
    )
    s.add_argument(
        "--max-objects",
        metavar="N",
        type=non_negative_int,
        default=0,
        help="first N evaluated objects (0: all)",
    )
    s.add_argument("--seed", type=int, default=0, help="point sampling seed")
    s.add_argument("--device", default="cpu", type=device_type, help="cpu, cuda or cuda:N")
    s.set_defaults(run=_symmetry)
    return parser


def main(argv: list[str] | None = None) -> int:
    from ycb_tools.clikit import run

    return run(build_parser(), argv, (ValueError, OSError))


if __name__ == "__main__":
    sys.exit(main())
