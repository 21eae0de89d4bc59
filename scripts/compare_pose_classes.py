"""Per class, how far one pose estimator is ahead of or behind another on the same frames,
and how much of that is noise: the difference of their ADD(-S) AUCs (and ADD-S AUCs) with a
paired bootstrap interval over instances, first on the exact masks with one point sample,
then averaged over runs whose masks are eroded / dilated by a pixel or two and whose point
samples are drawn with other seeds. YCB-Video's GT labels are the models drawn at the
annotated poses, so their edges are good to a few pixels, and the estimators sample their
points at random: a difference that changes sign within those is one the frames cannot tell.

Usage:
    python scripts/compare_pose_classes.py A=shipped:joint B=shipped:plain \\
        --root REAL_DEV --list REAL_DEV/image_sets/real.txt --out DIR \\
        [--adjust -2 -1 0 1 2] [--seeds 0 1 2] [--resamples 1000] [--depth-gate M]

A CHECKPOINT of ``shipped:joint`` or ``shipped:plain`` runs the package's weights. Each run's
report (``ycb-eval pose``'s files) is kept in DIR/NAME/adjust{K}_seed{S} and reused when
present; DIR/gap.md and DIR/gap.json hold the comparison (A - B, percentage points).
Threads: set OMP_NUM_THREADS.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from densefusion_sym.estimator import PoseEstimator
from densefusion_sym.evaluate import evaluate_poses
from ycb_eval.pose_compare import AucGap, paired_auc_gap
from ycb_eval.report import METRICS_JSON, RECORDS_JSON, write_pose_report
from ycb_tools import registry

Instances = dict[tuple[str, int], tuple[float, float]]
"""(frame, class id) -> (ADD, ADD-S) in metres, inf = missed."""


def load(spec: str, depth_gate: float | None) -> PoseEstimator:
    if spec.startswith("shipped:"):
        return PoseEstimator.pretrained(spec.split(":", 1)[1], depth_gate=depth_gate)
    return PoseEstimator.from_checkpoint(spec, depth_gate=depth_gate)


def run_folder(out: Path, name: str, adjust: int, seed: int) -> Path:
    return out / name / f"adjust{adjust:+d}_seed{seed}"


def read_instances(folder: Path) -> Instances:
    """The instances of a run's records.json."""
    rows = json.loads((folder / RECORDS_JSON).read_text())["instances"]

    def metres(x: float | None) -> float:
        return np.inf if x is None else float(x)

    return {(r["frame"], int(r["class_id"])): (metres(r["add"]), metres(r["add_s"])) for r in rows}


def compare(
    runs: dict[str, dict[tuple[int, int], Instances]],
    names: tuple[str, str],
    exact: tuple[int, int],
    symmetric: set[int],
    resamples: int,
) -> dict[str, dict[str, dict]]:
    """Per class name (and "ALL"), per metric, the gap of run ``exact`` (mask adjustment,
    seed) and the gap averaged over every run, over the instances every run holds."""
    a_name, b_name = names
    keys = list(runs[a_name])
    common = set.intersection(*(set(runs[n][k]) for n in names for k in keys))
    instances = sorted(common)
    classes = sorted({c for _, c in instances})

    def distances(name: str, key: tuple[int, int], metric: str, sel: list) -> np.ndarray:
        table = runs[name][key]
        out = []
        for inst in sel:
            add, add_s = table[inst]
            s = metric == "add_s" or (metric == "add_or_s" and inst[1] in symmetric)
            out.append(add_s if s else add)
        return np.array(out)

    def entry(gap: AucGap) -> dict:
        return {"gap": gap.mean, "low": gap.low, "high": gap.high, "runs": list(gap.runs)}

    result: dict[str, dict[str, dict]] = {}
    for cid in [*classes, 0]:
        sel = [i for i in instances if cid in (0, i[1])]
        name = registry.CLASS_NAMES[cid - 1] if cid else "ALL"
        result[name] = {"instances": {"n": len(sel)}}
        for metric in ("add_or_s", "add_s"):
            a = np.stack([distances(a_name, k, metric, sel) for k in keys])
            b = np.stack([distances(b_name, k, metric, sel) for k in keys])
            i = keys.index(exact)
            result[name][metric] = {
                "exact": entry(paired_auc_gap(a[i], b[i], resamples)),
                "averaged": entry(paired_auc_gap(a, b, resamples)),
            }
    return result


def markdown(result: dict, names: tuple[str, str], keys: list[tuple[int, int]]) -> str:
    runs = ", ".join(f"{k:+d} px / seed {s}" for k, s in keys)
    lines = [
        f"# {names[0]} - {names[1]}, per class (AUC percentage points)",
        "",
        f"Runs (mask adjustment / sampling seed): {runs}. 'Exact': the unchanged masks, one "
        "point sample; 'averaged': the mean over the runs; [interval]: paired bootstrap over "
        "instances; 'runs': the smallest and largest difference of one run.",
        "",
        "| class | n | ADD(-S) exact | ADD(-S) averaged | runs | ADD-S averaged |",
        "|---|---|---|---|---|---|",
    ]

    def cell(e: dict) -> str:
        return f"{e['gap']:+.1f} [{e['low']:+.1f}, {e['high']:+.1f}]"

    for name, r in result.items():
        m = r["add_or_s"]
        spread = f"{min(m['averaged']['runs']):+.1f} .. {max(m['averaged']['runs']):+.1f}"
        lines.append(
            f"| {name} | {r['instances']['n']} | {cell(m['exact'])} | {cell(m['averaged'])} | "
            f"{spread} | {cell(r['add_s']['averaged'])} |"
        )
    return "\n".join(lines) + "\n"


def write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)


def argument_problem(args: argparse.Namespace) -> str | None:
    """What is wrong with the command line, or None."""
    if not all("=" in m for m in args.models):
        return f"models must be NAME=CHECKPOINT, got {args.models}"
    if len({m.split("=", 1)[0] for m in args.models}) != 2:
        return f"give two models of different names, got {args.models}"
    if args.resamples < 1 or min(args.seeds) < 0:
        return "--resamples must be >= 1 and --seeds >= 0"
    if 0 not in args.adjust:
        return "--adjust must include 0 (the exact masks)"
    if args.out.exists() and not args.out.is_dir():
        return f"--out {args.out}: not a folder"
    return None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("models", nargs=2, help="NAME=CHECKPOINT (or NAME=shipped:joint), twice")
    parser.add_argument("--root", type=Path, required=True, help="YCB-Video root")
    parser.add_argument("--list", type=Path, required=True, help="list file of its frames")
    parser.add_argument("--out", type=Path, required=True, help="report folder")
    parser.add_argument("--adjust", type=int, nargs="+", default=[-2, -1, 0, 1, 2])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--resamples", type=int, default=1000)
    parser.add_argument("--depth-gate", type=float, default=None)
    parser.add_argument("--symmetric-list", default=registry.DEFAULT_SYMMETRIC_LIST,
                        choices=sorted(registry.SYMMETRIC_CLASSES))  # fmt: skip
    args = parser.parse_args(argv)
    problem = argument_problem(args)
    if problem:
        sys.stderr.write(f"error: {problem}\n")
        return 2
    specs = dict(m.split("=", 1) for m in args.models)
    a_name, b_name = specs
    names = (a_name, b_name)
    keys = [(k, s) for k in args.adjust for s in args.seeds]
    symmetric = set(registry.symmetric_class_list(args.symmetric_list).class_ids)
    runs: dict[str, dict[tuple[int, int], Instances]] = {}
    try:
        for name, spec in specs.items():
            estimator = None
            runs[name] = {}
            for k, s in keys:
                folder = run_folder(args.out, name, k, s)
                if not (folder / METRICS_JSON).is_file():
                    estimator = estimator or load(spec, args.depth_gate)
                    ev = evaluate_poses(
                        estimator, args.root, args.list, args.symmetric_list,
                        mask_adjust=k, seed=s,
                    )  # fmt: skip
                    write_pose_report(folder, ev.summary, ev.records, symmetric, ev.class_names)
                runs[name][(k, s)] = read_instances(folder)
                sys.stderr.write(f"{name} adjust {k:+d} seed {s}: done\n")
    except (OSError, ValueError) as e:
        sys.stderr.write(f"error: {e}\n")
        return 1
    result = compare(runs, names, (0, args.seeds[0]), symmetric, args.resamples)
    text = markdown(result, names, keys)
    write_atomic(args.out / "gap.json", json.dumps(result, indent=1) + "\n")
    write_atomic(args.out / "gap.md", text)
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
