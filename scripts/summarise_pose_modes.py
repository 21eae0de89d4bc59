"""The table of scripts/compare_pose_modes.sh: mean and spread over seeds of each mode's pose
scores on each test split, with the rotation errors and the random-rotation control.

Reads ``RUNS/<mode>_s<seed>/eval_<split>/metrics.json`` (``ycb-eval pose`` summaries) and
writes a Markdown report (and the same figures as JSON beside it): per split, ALL (every
instance pooled, the toolbox's curve) and SYM (the mean over the five symmetric classes of
the posecnn list) for ADD-S AUC, ADD(-S) AUC and ADD-S < 2 cm, as mean +- sample standard
deviation over the seeds found; then ADD-S AUC per class, with classes of fewer than 10
instances marked (their AUC is a few points on a coarse curve).

Usage: python scripts/summarise_pose_modes.py RUNS [--out RUNS/summary.md]
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import sys
from pathlib import Path

from ycb_tools import registry

MODES = tuple(
    f"{mode}{design}"
    for mode in ("none", "frozen", "joint")
    for design in ("", "-points", "-both", "-embedding")
)
"""Run-folder prefixes in table order: the mode, then the symmetry-feature design if not the
summary vector (``scripts/compare_pose_modes.sh``)."""
SPLITS = {
    "views": "held-out views",
    "occluded": "held-out views under heavy occlusion",
    "real": "real YCB-Video frames (GT masks)",
}
METRICS = (("add_s_auc", "ADD-S AUC"), ("add_or_s_auc", "ADD(-S) AUC"), ("add_s_lt_2cm", "<2cm"))
ROTATION = (
    ("add_auc_asymmetric", "ADD AUC"),
    ("rotation_median_deg", "rotation error, median (deg)"),
    ("rotation_lt_45deg", "within 45 deg"),
    ("control_add_s_auc", "control ADD-S AUC"),
    ("control_add_or_s_auc", "control ADD(-S) AUC"),
)
"""ALL figures of the second table: the classes outside the symmetric list (ADD AUC and the
rotation errors) and the random-rotation control (``ycb-eval pose``'s ``metrics.json``; "-"
for summaries written before it had them)."""
FEW = 10


def _runs(root: Path) -> dict[str, dict[int, Path]]:
    found: dict[str, dict[int, Path]] = {}
    for d in sorted(root.iterdir()):
        m = re.fullmatch(r"([a-z]+(?:-[a-z]+)?)_s(\d+)", d.name)
        if m and m[1] in MODES and d.is_dir():
            found.setdefault(m[1], {})[int(m[2])] = d
    return found


def _spread(values: list[float]) -> tuple[float, float]:
    return statistics.fmean(values), statistics.stdev(values) if len(values) > 1 else 0.0


def _cell(values: list[float]) -> str:
    if not values:
        return "-"
    mean, sd = _spread(values)
    return f"{mean:.1f} ± {sd:.1f}" if len(values) > 1 else f"{mean:.1f}"  # one seed: no spread


def summarise(root: Path) -> tuple[str, dict]:
    runs = _runs(root)
    sym_ids = registry.symmetric_class_list("posecnn").class_ids
    sym_names = [registry.CLASS_NAMES[i - 1] for i in sym_ids]
    lines = [f"# DenseFusion-sym: symmetry-feature modes ({root})", ""]
    data: dict = {}
    for split, title in SPLITS.items():
        table: dict[str, dict] = {}
        for mode in MODES:
            summaries = {
                seed: json.loads((d / f"eval_{split}" / "metrics.json").read_text())
                for seed, d in runs.get(mode, {}).items()
                if (d / f"eval_{split}" / "metrics.json").is_file()
            }
            if summaries:
                table[mode] = summaries
        if not table:
            continue
        lines += [f"## {title}", ""]
        header = "| mode | seeds | instances |"
        for _, label in METRICS:
            header += f" ALL {label} | SYM {label} |"
        lines += [header, "|" + "---|" * (3 + 2 * len(METRICS))]
        data[split] = {}
        for mode, summaries in table.items():
            seeds = sorted(summaries)
            n = summaries[seeds[0]]["ALL"]["n"]
            row = f"| {mode} | {' '.join(map(str, seeds))} | {n} |"
            entry: dict = {"seeds": seeds, "instances": n}
            for key, _ in METRICS:
                all_v = [summaries[s]["ALL"][key] for s in seeds]
                sym_v = [
                    statistics.fmean(summaries[s][c][key] for c in sym_names if c in summaries[s])
                    for s in seeds
                ]
                row += f" {_cell(all_v)} | {_cell(sym_v)} |"
                entry[key] = {"ALL": all_v, "SYM": sym_v}
            lines.append(row)
            data[split][mode] = entry
        lines += ["", "Rotation (ALL, the classes outside the symmetric list) and the "
                  "random-rotation control (ALL):", ""]  # fmt: skip
        lines += ["| mode | " + " | ".join(label for _, label in ROTATION) + " |",
                  "|" + "---|" * (1 + len(ROTATION))]  # fmt: skip
        for mode, summaries in table.items():
            cells = []
            for key, _ in ROTATION:
                values = [v[key] for v in (s["ALL"] for s in summaries.values())
                          if v.get(key) is not None]  # fmt: skip
                cells.append(_cell(values))
                data[split][mode][key] = values
            lines.append(f"| {mode} | " + " | ".join(cells) + " |")
        lines += ["", f"ADD-S AUC per class (* fewer than {FEW} instances):", ""]
        modes = list(table)
        lines += ["| object | n | " + " | ".join(modes) + " |", "|" + "---|" * (2 + len(modes))]
        first = table[modes[0]][min(table[modes[0]])]
        for name in registry.CLASS_NAMES:
            if name not in first:
                continue
            n = first[name]["n"]
            mark = "*" if n < FEW else ""
            sym = " (sym)" if name in sym_names else ""
            cells = [
                _cell([s[name]["add_s_auc"] for s in table[m].values() if name in s]) for m in modes
            ]
            lines.append(f"| {name}{sym} | {n}{mark} | " + " | ".join(cells) + " |")
            data[split].setdefault("per_class_add_s_auc", {})[name] = {
                m: [s[name]["add_s_auc"] for s in table[m].values() if name in s] for m in modes
            }
        lines.append("")
    lines += [
        "ALL pools every instance (the toolbox's curve); SYM is the mean of the five symmetric "
        "classes' scores; mean ± sample standard deviation over the seeds.",
        "",
    ]
    return "\n".join(lines), data


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    text, data = summarise(args.runs)
    out = args.out or args.runs / "summary.md"
    for path, body in ((out, text), (out.with_suffix(".json"), json.dumps(data, indent=1))):
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(body + "\n")
        tmp.replace(path)
    sys.stdout.write(text + "\n")


if __name__ == "__main__":
    main()
