"""How well renders of each appearance and realism setting stand in for real frames: the
shipped pose models (joint and plain) on rendered frames of every setting and on the real dev
frames, with GT masks.

    .venv/bin/python scripts/measure_render_gap.py [--out DIR] [--frames N] [--seeds 101 102]

Each setting renders ``--frames`` frames of the 21 objects per seed (``ycb-tools synth``; the
scenes are the same across settings but for the clutter, which can change a frame's attempts),
then both models are scored on every frame (``ycb-eval pose``'s scores). Besides ADD-S AUC,
ADD(-S) AUC and <2cm, each row has the median rotation error of the 16 classes outside
PoseCNN's symmetric list and the random-rotation control: the same estimates with a uniformly
random rotation (seeded by frame and class) at the estimated translation, scored alike.
Writes DIR/gap.md and DIR/gap.json; renders and evaluations are kept in DIR and reused when
present.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

from densefusion_sym.estimator import PoseEstimator
from densefusion_sym.evaluate import evaluate_poses
from ycb_tools.reader import YCBVideo

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
TEXTURES = ["--textures", str(SHARED / "ycbv_textures" / "models"),
            "--points", str(SHARED / "ycbv_mini" / "models")]  # fmt: skip
SETTINGS = {
    "random (old appearance)": ["--appearance", "random"],
    "random + simple depth noise (old)": ["--appearance", "random", "--sensor-noise", "simple"],
    "real textures": [],
    "real + xtion depth": ["--sensor-noise", "xtion"],
    "real + camera effects + highlights": ["--camera-effects", "--specular", "0.4"],
    "real + distractors + walls": ["--distractors", "6", "--walls"],
    "real + shadows": ["--shadows"],
    "real + imperfect masks": ["--mask-noise"],
    "real + all but masks": ["--sensor-noise", "xtion", "--camera-effects", "--specular", "0.4",
                             "--distractors", "6", "--walls", "--shadows"],
    "real + all": ["--sensor-noise", "xtion", "--camera-effects", "--specular", "0.4",
                   "--distractors", "6", "--walls", "--shadows", "--mask-noise"],
}  # fmt: skip


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in name).strip("_")


def render(setting: str, flags: list[str], seed: int, frames: int, out: Path) -> tuple[Path, Path]:
    root = out / "data" / f"{_slug(setting)}_s{seed}"
    if not (root / "synth.json").exists():
        cmd = [str(ROOT / ".venv/bin/ycb-tools"), "synth", "--out", str(root), "--frames",
               str(frames), "--seed", str(seed), "--workers", "2", *TEXTURES, *flags]  # fmt: skip
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    listing = root / "image_sets" / "all.txt"
    names = YCBVideo(root).frame_names()
    listing.write_text("".join(n + "\n" for n in names))
    return root, listing


def score(estimator: PoseEstimator, root: Path, listing: Path) -> dict:
    """The pooled figures of one model on one root, from ``ycb-eval pose``'s summary: AUCs,
    <2cm, the rotation errors and the random-rotation control."""
    total = evaluate_poses(estimator, root, listing).summary["ALL"]
    return {
        "n": total["n"],
        "add_s_auc": total["add_s_auc"],
        "add_or_s_auc": total["add_or_s_auc"],
        "lt_2cm": total["add_s_lt_2cm"],
        "rot_median_deg": total["rotation_median_deg"],
        "rot_within_45": total["rotation_lt_45deg"],
        "control_add_s_auc": total["control_add_s_auc"],
        "control_add_or_s_auc": total["control_add_or_s_auc"],
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path.home() / ".cache/densefusion-sym/gap")
    parser.add_argument("--frames", type=int, default=40, help="frames per setting and seed")
    parser.add_argument("--seeds", type=int, nargs="+", default=[101, 102])
    parser.add_argument("--real", type=Path, help="the real dev root (scripts/real_dev_root.sh)")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    real = args.real
    if real is None:
        done = subprocess.run(["bash", str(ROOT / "scripts/real_dev_root.sh")],
                              check=True, capture_output=True, text=True)  # fmt: skip
        real = Path(done.stdout.strip().splitlines()[-1])
    models = {v: PoseEstimator.pretrained(v) for v in ("joint", "plain")}
    results_path = args.out / "gap.json"
    results = json.loads(results_path.read_text()) if results_path.exists() else {}
    jobs = [("real dev frames", None, None)] + [
        (setting, flags, seed) for setting, flags in SETTINGS.items() for seed in args.seeds
    ]
    for setting, flags, seed in jobs:
        key = setting if seed is None else f"{setting} | {seed}"
        if key in results:
            continue
        if flags is None:
            root, listing = real, real / "image_sets" / "real.txt"
        else:
            root, listing = render(setting, flags, seed, args.frames, args.out)
        results[key] = {v: score(m, root, listing) for v, m in models.items()}
        results_path.write_text(json.dumps(results, indent=1) + "\n")
        figures = {v: round(r["add_s_auc"], 1) for v, r in results[key].items()}
        sys.stdout.write(f"{key}: ADD-S AUC {figures}\n")
        sys.stdout.flush()
    lines = [
        "| setting | seed | model | n | ADD-S AUC | ADD(-S) AUC | <2cm | rot. median (deg) | "
        "rot. < 45 deg (%) | control ADD-S AUC | control ADD(-S) AUC |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    order = [k if s is None else f"{k} | {s}" for k, _, s in jobs]
    for key in sorted(results, key=lambda k: order.index(k) if k in order else len(order)):
        by_model = results[key]
        setting, _, seed = key.partition(" | ")
        for v, r in by_model.items():
            lines.append(
                f"| {setting} | {seed or '-'} | {v} | {r['n']} | {r['add_s_auc']:.1f} | "
                f"{r['add_or_s_auc']:.1f} | {r['lt_2cm']:.1f} | {r['rot_median_deg']:.0f} | "
                f"{r['rot_within_45']:.0f} | {r['control_add_s_auc']:.1f} | "
                f"{r['control_add_or_s_auc']:.1f} |"
            )
    (args.out / "gap.md").write_text("\n".join(lines) + "\n")
    sys.stdout.write("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
