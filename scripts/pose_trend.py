"""The per-epoch table of pose runs scored by ``scripts/score_epochs.sh``: for every
``TREND/<mode>_e<epoch>_<split>/metrics.json`` (``ycb-eval pose`` output), the pooled ADD-S AUC,
ADD(-S) AUC, <2cm, ADD AUC of the classes without rotation symmetry, median rotation error and
share within 45 degrees, and the random-rotation control's ADD-S / ADD(-S) AUC.

Usage: python scripts/pose_trend.py TREND [--out TREND/trend.md]
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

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


def rows(trend: Path) -> list[tuple[str, str, int, dict]]:
    """(split, mode, epochs trained, pooled summary) of every scored checkpoint, sorted."""
    found = []
    for metrics in trend.glob("*/metrics.json"):
        match = NAME.match(metrics.parent.name)
        if not match:
            continue
        summary = json.loads(metrics.read_text())["ALL"]  # ycb-eval pose: class -> figures
        epochs = int(match["epoch"]) + 1
        found.append((match["split"], match["mode"], epochs, summary))
    return sorted(found, key=lambda r: (r[0], r[1], r[2]))


def table(found: list[tuple[str, str, int, dict]]) -> str:
    head = ["split", "mode", "epochs", "n", *COLUMNS.values()]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for split, mode, epochs, s in found:
        cells = [split, mode, str(epochs), str(s["n"])]
        cells += ["-" if s.get(k) is None else f"{s[k]:.1f}" for k in COLUMNS]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("trend", type=Path)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    found = rows(args.trend)
    if not found:
        missing = f"no <mode>_e<epoch>_<split>/metrics.json in {args.trend}"
        sys.stderr.write(f"pose_trend.py: {missing}\n")
        return 1
    text = table(found)
    out = args.out or args.trend / "trend.md"
    tmp = out.with_suffix(".tmp")
    tmp.write_text(text)
    tmp.replace(out)
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
