"""Best F1 and time per object of SymmetryNet predictors that differ in their inference
settings, on the same frames: the protocol of the predictor-speed figures of the SymmetryNet
model card (the post-processing against the bare network).

Each VARIANT is NAME=FIELD=VALUE[,FIELD=VALUE...] over :class:`symmetrynet.predictor.PredictConfig`
(e.g. ``bare=refine=False,plane_axes=False`` or ``nm=refine_method=nelder-mead``; ``NAME=``
keeps the checkpoint's settings). Accuracy: ``evaluate_symmetries`` on every object of the
listed frames (paper convention, GT masks, verification as configured). Time: each object of
the first ``--time-objects`` objects predicted by every variant in turn, ``--repeats`` times,
so that the machine's slow spells fall on all of them alike; the median per variant and its
ratio to the first variant.

Usage:
    python scripts/symnet_variants.py --root ROOT --list LIST [--checkpoint CKPT]
        [--max-frames N] [--time-objects 30] [--repeats 3] [--out results.json] VARIANT ...

Threads: set OMP_NUM_THREADS (the model card's figures use 2).
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

from symmetrynet.evaluate import evaluate_symmetries
from symmetrynet.predictor import PredictConfig, SymmetryPredictor
from ycb_tools.reader import YCBVideo, listed_frames


def _value(field: dataclasses.Field, text: str):
    kind = str(field.type)
    if "bool" in kind:
        if text not in ("True", "False"):
            raise ValueError(f"{field.name} takes True or False, got {text!r}")
        return text == "True"
    for name, cast in (("int", int), ("float", float)):
        if name in kind:
            return cast(text)
    return text


def parse_variant(text: str) -> tuple[str, dict]:
    """'NAME=F=V,F=V' -> (NAME, {F: V}) with values cast to the PredictConfig field types."""
    name, sep, rest = text.partition("=")
    if not sep or not name:
        raise ValueError(f"variant {text!r}: expected NAME=FIELD=VALUE[,...] or NAME=")
    fields = {f.name: f for f in dataclasses.fields(PredictConfig)}
    out = {}
    for item in filter(None, rest.split(",")):
        key, sep, value = item.partition("=")
        if not sep or key not in fields:
            raise ValueError(f"variant {name!r}: {item!r} is not FIELD=VALUE of PredictConfig")
        out[key] = _value(fields[key], value)
    return name, out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--root", type=Path, required=True)
    parser.add_argument("--list", type=Path, required=True)
    parser.add_argument("--checkpoint", default=None, help="default: the shipped weights")
    parser.add_argument("--max-frames", type=int, default=0, help="first N frames (0: all)")
    parser.add_argument("--time-objects", type=int, default=30, help="0: accuracy only")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=None, help="JSON of the figures")
    parser.add_argument("variants", nargs="+", metavar="VARIANT")
    args = parser.parse_args(argv)
    try:
        variants = [parse_variant(v) for v in args.variants]
    except ValueError as e:
        sys.stderr.write(f"symnet_variants: {e}\n")
        return 2
    base = SymmetryPredictor.load(args.checkpoint)
    predictors = {}
    for name, changes in variants:
        p = copy.copy(base)
        p.config = dataclasses.replace(copy.deepcopy(base.config), **changes)
        predictors[name] = p
    dataset = YCBVideo(args.root)
    names = listed_frames(dataset, args.list)
    if args.max_frames:
        names = names[: args.max_frames]

    objects = []  # (rgb, depth, mask, K) of the timed objects
    for n in names if args.time_objects > 0 else []:
        frame = dataset.frame(n)
        depth = np.asarray(frame.depth, dtype=np.float32)
        for c in frame.class_ids:
            mask = frame.mask(c)
            if int((mask & (depth > 0)).sum()) >= base.config.min_points:
                objects.append((frame.rgb, depth, mask, frame.K))
        if len(objects) >= args.time_objects:
            break
    objects = objects[: args.time_objects]
    times: dict[str, list[float]] = {name: [] for name in predictors}
    for _ in range(args.repeats):
        for obj in objects:
            for name, p in predictors.items():
                t = time.perf_counter()
                p.predict(*obj, seed=0)
                times[name].append(time.perf_counter() - t)

    results = {}
    first = None
    for name, p in predictors.items():
        ev = evaluate_symmetries(p, (dataset.frame(n) for n in names),
                                 class_names=dataset.class_names,
                                 annotations=dataset.symmetry_table)  # fmt: skip
        s = ev.summary()
        ms = 1000 * float(np.median(times[name])) if objects else None
        first = first or ms
        ratio = ms / first if ms is not None and first else None
        results[name] = {
            "objects": ev.objects,
            "reflection_best_f1": s["reflection"]["best_f1"],
            "rotation_best_f1": s["rotation"]["best_f1"],
            "ms_per_object": ms,
            "ratio": ratio,
            "config": dict(variants)[name],
        }
        timed = f"{ms:.0f} ms/object ({ratio:.2f}x the first)" if ms is not None else "not timed"
        sys.stdout.write(
            f"{name:<12} {ev.objects} objects  reflection F1 {s['reflection']['best_f1']:.3f}  "
            f"rotation F1 {s['rotation']['best_f1']:.3f}  {timed}\n"
        )
        sys.stdout.flush()
    if args.out:
        tmp = args.out.with_suffix(args.out.suffix + ".tmp")
        tmp.write_text(json.dumps(results, indent=1))
        tmp.replace(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
