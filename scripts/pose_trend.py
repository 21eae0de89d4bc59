"""The per-epoch table of pose runs scored by ``scripts/score_epochs.sh``: for every
``TREND/<mode>_e<epoch>_<split>/metrics.json`` (``ycb-eval pose`` output), the pooled ADD-S AUC,
ADD(-S) AUC, <2cm, ADD AUC of the classes without rotation symmetry, median rotation error and
share within 45 degrees, and the random-rotation control's ADD-S / ADD(-S) AUC. With
``--compare A B``, also per class over each mode's last ``--last`` scored checkpoints of
``--split``: the mean and standard deviation of ADD-S AUC and ADD(-S) AUC, and of their
difference A - B checkpoint by checkpoint (the k-th last of A against the k-th last of B), so
that a class's gap can be read against how much one run's figures move from epoch to epoch.

Usage: python scripts/pose_trend.py TREND [--out TREND/trend.md]
       [--compare joint none --last 6 --split real]   (also TREND/classes_real.md)
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import numpy as np

NAME = re.compile(r"(?P<mode>.+)_e(?P<epoch>\d+)_(?P<split>[a-z0-9]+)$")
COLUMNS = {
    "add_s_auc": "ADD-S AUC",
    "add_or_s_auc": "ADD(-S) AUC",
    "add_s_lt_2cm": "<2cm",
    "add_auc_asymmetric": "ADD AUC (asym.)",
    "rotation_median_deg": "rot. median (deg)",
    "rotation_lt_45deg": "rot. < 45 deg (%)",
    "control_add_s_auc": "control ADD-S AUC",
    "control_add_or_s_auc": "control ADD(-S) AUC",
}


def scored(trend: Path) -> list[tuple[str, str, int, dict]]:
    """(split, mode, epoch index, per-class figures) of every scored checkpoint (a
    ``<mode>_e<epoch>_<split>/metrics.json`` of ``ycb-eval pose``: class -> figures), sorted."""
    found = []
    for metrics in trend.glob("*/metrics.json"):
        match = NAME.match(metrics.parent.name)
        if match:
            figures = json.loads(metrics.read_text())
            found.append((match["split"], match["mode"], int(match["epoch"]), figures))
    return sorted(found, key=lambda r: r[:3])


def rows(trend: Path) -> list[tuple[str, str, int, dict]]:
    """(split, mode, epochs trained, pooled summary) of every scored checkpoint, sorted."""
    return [(split, mode, e + 1, f["ALL"]) for split, mode, e, f in scored(trend)]


def table(found: list[tuple[str, str, int, dict]]) -> str:
    head = ["split", "mode", "epochs", "n", *COLUMNS.values()]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for split, mode, epochs, s in found:
        cells = [split, mode, str(epochs), str(s["n"])]
        cells += ["-" if s.get(k) is None else f"{s[k]:.1f}" for k in COLUMNS]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def class_figures(trend: Path, split: str, mode: str, last: int) -> list[dict]:
    """The per-class figures (``ycb-eval pose``'s metrics.json) of ``mode``'s last ``last``
    scored checkpoints of ``split``, oldest first."""
    found = [f for s, m, _, f in scored(trend) if (s, m) == (split, mode)]
    return found[-last:]


def compare_classes(a: list[dict], b: list[dict], names: tuple[str, str]) -> str:
    """Markdown: per class (and ALL) of two modes' equally many checkpoints, the instances,
    mean ± sd of ADD-S AUC and ADD(-S) AUC of each, and of the difference a - b."""
    if not a or len(a) != len(b):
        raise ValueError(f"{names[0]} has {len(a)} scored checkpoints, {names[1]} {len(b)}")
    shared = [c for c in a[-1] if c not in ("ALL", "MEAN") and all(c in f for f in (*a, *b))]
    classes = sorted(shared) + ["ALL"]
    head = ["class", "n"]
    for key in ("ADD-S AUC", "ADD(-S) AUC"):
        head += [f"{names[0]} {key}", f"{names[1]} {key}", f"difference {key}"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for c in classes:
        cells = [c, str(a[-1][c]["n"])]
        for key in ("add_s_auc", "add_or_s_auc"):
            x = np.array([f[c][key] for f in a])
            y = np.array([f[c][key] for f in b])
            cells += [f"{v.mean():.1f} ± {v.std():.1f}" for v in (x, y, x - y)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _write(out: Path, text: str) -> None:
    tmp = out.with_suffix(".tmp")
    tmp.write_text(text)
    tmp.replace(out)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("trend", type=Path)
    parser.add_argument("--out", type=Path)
    parser.add_argument("--compare", nargs=2, metavar=("A", "B"), help="two modes, per class")
    parser.add_argument("--last", type=int, default=6, help="checkpoints of each (default 6)")
    parser.add_argument("--split", default="real", help="split compared (default real)")
    args = parser.parse_args()
    found = rows(args.trend)
    if not found:
        missing = f"no <mode>_e<epoch>_<split>/metrics.json in {args.trend}"
        sys.stderr.write(f"pose_trend.py: {missing}\n")
        return 1
    text = trend_table = table(found)
    if args.compare:
        a, b = (class_figures(args.trend, args.split, m, args.last) for m in args.compare)
        try:
            classes = compare_classes(a, b, tuple(args.compare))
        except ValueError as e:
            sys.stderr.write(f"pose_trend.py: {args.trend} ({args.split}): {e}\n")
            return 1
        _write(args.trend / f"classes_{args.split}.md", classes)
        text += "\n" + classes
    _write(args.out or args.trend / "trend.md", trend_table)
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
