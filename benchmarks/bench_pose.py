"""DenseFusion-sym speed at N = 1000 points (160 px crops) on the real sample frames:
per-object inference in milliseconds (PoseNet forward with and without symmetry features, one
refiner iteration, the symmetry features = SymmetryNet forward + summary, and the public
``PoseEstimator`` end to end on a real frame, plain / with symmetry features x without / with
refinement), and the time of one training step (``densefusion_sym.train.train_step``) at
batch 1 and batch 8 for modes none, frozen and joint.

Usage: python benchmarks/bench_pose.py [--repeats N] [--train-steps N] [--device cpu|cuda]
       [--amp none|bf16] [--json OUT]
Untrained pose networks are timed (the work per object does not depend on their weights); the
joint model's SymmetryNet has the shipped weights when present, since the aggregation of its
candidates inside the PoseEstimator depends on them; the training
batches are drawn once, so data loading is not counted (bench_dataset.py times it).
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
from pathlib import Path

import numpy as np
import torch
from common import default_root, emit, fixed_batches, median_ms, step_times

from densefusion_sym.build import build_model
from densefusion_sym.config import TrainConfig
from densefusion_sym.estimator import PoseEstimator
from densefusion_sym.train import Schedule, train_step
from symmetrynet.config import TrainConfig as SymTrainConfig
from symmetrynet.engine.checkpoint import save_checkpoint
from symmetrynet.engine.precision import autocast
from symmetrynet.model import SymmetryNet
from symmetrynet.predictor import CHECKPOINT_KIND as SYMNET_KIND
from symmetrynet.predictor import PRETRAINED as SYMNET_PRETRAINED
from symmetrynet.predictor import SymmetryPredictor
from ycb_tools.dataset import PoseDataset, SampleConfig
from ycb_tools.reader import YCBVideo

FRAMES = ("0000/000001", "0000/000002")
ASYMMETRIC_CLASS, SYMMETRIC_CLASS = 2, 13
"""003_cracker_box and 024_bowl (on the posecnn symmetric list): the classes the
``train_none_asym_*`` / ``train_none_sym_*`` steps force on every sample."""
"""The real sample frames (3 objects each: classes 8, 14 and 21)."""
ESTIMATOR_FRAME = "0000/000001"
MODEL_POINTS = 500


def _config(
    root: Path, listing: Path, sym: str, device: str, points: int, crop: int, ckpt=None
) -> TrainConfig:
    return TrainConfig(
        data=str(root), train_list=str(listing), sym=sym, device=device,
        symnet_checkpoint=str(ckpt) if ckpt else "", num_points=points,
        num_model_points=MODEL_POINTS, crop_size=crop,
    )  # fmt: skip


def _frames_dataset(root: Path, tmp: Path, points: int, crop: int) -> tuple[Path, PoseDataset]:
    listing = tmp / "frames.txt"
    listing.write_text("\n".join(FRAMES) + "\n")
    sample = SampleConfig(num_points=points, num_model_points=MODEL_POINTS, crop_size=crop)
    return listing, PoseDataset([(root, listing)], sample)


def run_inference(
    root: Path,
    repeats: int = 10,
    device: str = "cpu",
    points: int = 1000,
    crop: int = 160,
    warmup: int = 1,
    amp: str = "none",
) -> dict:
    """Median milliseconds over ``repeats`` calls (after ``warmup`` calls) of the network
    parts on one object (``posenet_forward_ms``, ``posenet_forward_with_symmetry_ms``,
    ``refiner_iteration_ms``, ``symmetry_features_ms``, ``estimate_*_ms``: networks only), and
    of ``PoseEstimator.estimate`` on every object of frame 0000/000001 (sampling, networks,
    symmetry aggregation and verification): ``estimator_{plain,sym}[_refined]_ms_per_frame``
    and ``..._ms_per_object`` (per frame / objects estimated; the objects run as one batch).
    Samples of ``points`` points and ``crop`` x ``crop`` pixel crops."""
    dev = torch.device(device)
    with tempfile.TemporaryDirectory() as tmp:
        listing, dataset = _frames_dataset(root, Path(tmp), points, crop)
        one = fixed_batches(dataset, (1,))[1].to(dev)
    img, cloud, choose = one.img, one.points, one.choose
    cls = one.class_id - 1
    torch.manual_seed(0)
    plain_cfg, joint_cfg = (
        _config(root, listing, s, device, points, crop) for s in ("none", "joint")
    )
    plain, joint = build_model(plain_cfg, dev).eval(), build_model(joint_cfg, dev).eval()
    result: dict = {"benchmark": "densefusion_sym", "points": points, "crop": crop}
    if SYMNET_PRETRAINED.is_file():
        # the shipped SymmetryNet: its candidates are what the aggregation really clusters
        joint.symnet.load_state_dict(SymmetryPredictor.pretrained(device).model.state_dict())
    result["symnet_weights"] = "shipped" if SYMNET_PRETRAINED.is_file() else "untrained"

    def ms(fn) -> float:
        return median_ms(fn, repeats, device, warmup)

    with torch.no_grad(), autocast(amp, dev):
        output = joint(img, cloud, choose, cls)
        # the symmetry inputs of the configured design (TrainConfig.sym_features)
        vector = None if output.summary is None else output.summary.vector()
        per_point = None if output.point_features is None else output.point_features.vector()
        result["posenet_forward_ms"] = ms(lambda: plain.posenet(img, cloud, choose, cls))
        result["posenet_forward_with_symmetry_ms"] = ms(
            lambda: joint.posenet(img, cloud, choose, cls, vector, per_point)
        )
        result["refiner_iteration_ms"] = ms(
            lambda: joint.refine_step(cloud, output, cls, output.pose)
        )
        result["symmetry_features_ms"] = ms(lambda: joint.symnet(img, cloud, choose, matches=False))

        def full(model, iterations):
            f = model(img, cloud, choose, cls)
            pose = f.pose
            for _ in range(iterations):
                pose = model.refine_step(cloud, f, cls, pose)

        result["estimate_plain_ms"] = ms(lambda: full(plain, 0))
        result["estimate_plain_refined_ms"] = ms(lambda: full(plain, 2))
        result["estimate_sym_refined_ms"] = ms(lambda: full(joint, 2))

    frame = YCBVideo(root).frame(ESTIMATOR_FRAME)
    for name, model, cfg in (("plain", plain, plain_cfg), ("sym", joint, joint_cfg)):
        estimator = PoseEstimator(model, cfg, device, amp)
        for refine in (False, True):

            def estimate(estimator=estimator, refine=refine):
                return estimator.estimate(frame.rgb, frame.depth, frame.label, frame.K,
                                          refine=refine)  # fmt: skip

            objects = sum(p.estimated for p in estimate())
            key = f"estimator_{name}{'_refined' if refine else ''}"
            frame_ms = ms(estimate)
            result[f"{key}_ms_per_frame"] = frame_ms
            result[f"{key}_ms_per_object"] = frame_ms / max(1, objects)
            # batch 1: one object per call (a label image holding that object alone)
            single = []
            for cid in frame.class_ids:
                alone = np.where(frame.label == cid, frame.label, 0).astype(frame.label.dtype)

                def one_object(estimator=estimator, refine=refine, alone=alone):
                    return estimator.estimate(frame.rgb, frame.depth, alone, frame.K,
                                              refine=refine)  # fmt: skip

                single.append(ms(one_object))
            result[f"{key}_single_object_ms"] = float(np.median(single))
    result.update(
        amp=amp,
        sym_features=joint_cfg.sym_features,
        estimator_frame=ESTIMATOR_FRAME,
        estimator_objects=objects,
        refine_iterations=plain_cfg.refine_iterations,
        repeats=repeats,
        device=device,
        torch_threads=torch.get_num_threads(),
    )
    return result


def run_train(
    root: Path,
    steps: int = 3,
    device: str = "cpu",
    modes: tuple[str, ...] = ("none", "frozen", "joint"),
    batch_sizes: tuple[int, ...] = (1, 8),
    points: int = 1000,
    crop: int = 160,
    warmup: int = 1,
    amp: str = "none",
) -> dict:
    """Median milliseconds of one estimator-stage ``train_step`` (forward, pose loss, plus the
    SymmetryNet loss in mode joint, backward, Adam step) over ``steps`` steps after ``warmup``
    steps, per mode and batch size: ``train_{mode}_batch{b}_step_ms`` and
    ``..._samples_per_s``; in mode none also with every sample asymmetric or symmetric
    (``train_none_asym_batch{b}_step_ms``, ``train_none_sym_...``).
    Mode frozen uses an untrained SymmetryNet checkpoint; samples of
    ``points`` points, ``crop`` x ``crop`` pixel crops and 500 model points."""
    dev = torch.device(device)
    result: dict = {"benchmark": "densefusion_sym_train_step", "points": points, "crop": crop}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        symnet_ckpt = save_checkpoint(
            tmp / "symnet.pt", SYMNET_KIND,
            {"config": SymTrainConfig().to_dict(), "model": SymmetryNet().state_dict()},
        )  # fmt: skip
        listing, dataset = _frames_dataset(root, tmp, points, crop)
        batches = {b: x.to(dev) for b, x in fixed_batches(dataset, batch_sizes).items()}
        for sym in modes:
            ckpt = symnet_ckpt if sym == "frozen" else None
            cfg = _config(root, listing, sym, device, points, crop, ckpt)
            cfg.amp = amp
            torch.manual_seed(0)
            model = build_model(cfg, dev)
            optimizers = {
                "estimator": torch.optim.Adam(model.estimator_parameters(), lr=cfg.lr),
                "refiner": torch.optim.Adam(model.refiner.parameters(), lr=cfg.lr),
            }
            schedule = Schedule(cfg)

            def step(batch, cfg=cfg, model=model, opt=optimizers, s=schedule):
                return train_step(model, opt, batch, cfg, s)

            result.update(step_times(step, batches, steps, device, warmup, f"train_{sym}_"))
            if sym != "none":
                continue
            # the same batches with every sample of one symmetric / asymmetric class: the
            # symmetric ADD-S target costs a nearest-neighbour search per candidate pose
            for kind, class_id in (("asym", ASYMMETRIC_CLASS), ("sym", SYMMETRIC_CLASS)):
                forced = {
                    b: dataclasses.replace(x, class_id=torch.full_like(x.class_id, class_id))
                    for b, x in batches.items()
                }
                prefix = f"train_none_{kind}_"
                result.update(step_times(step, forced, steps, device, warmup, prefix))
    result.update(steps=steps, device=device, torch_threads=torch.get_num_threads())
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=default_root())
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--train-steps", type=int, default=3, help="0 = no training steps")
    parser.add_argument("--device", default="cpu", choices=("cpu", "cuda"))
    parser.add_argument(
        "--amp",
        default="none",
        choices=("none", "bf16"),
        help="the networks under bfloat16 autocast (training and estimates)",
    )
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    result = run_inference(args.root, args.repeats, args.device, amp=args.amp)
    if args.train_steps:
        train = run_train(args.root, args.train_steps, args.device, amp=args.amp)
        result.update({k: v for k, v in train.items() if k.startswith("train_")})
    emit(result, args.json)


if __name__ == "__main__":
    main()
