"""Training samples per second per DataLoader worker (PoseDataset, default SampleConfig).

Usage: python benchmarks/bench_dataset.py [ROOT] [--samples N] [--json OUT]
ROOT defaults to $YCB_SAMPLE_ROOT or ../shared/data/ycbv_mini beside the project.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import torch
from common import emit

from ycb_tools.dataset import PoseDataset, SampleConfig
from ycb_tools.reader import YCBVideo

DEFAULT_ROOT = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "ycbv_mini"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "root", nargs="?", type=Path, default=Path(os.environ.get("YCB_SAMPLE_ROOT", DEFAULT_ROOT))
    )
    parser.add_argument("--samples", type=int, default=200)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()

    torch.set_num_threads(1)
    names = YCBVideo(args.root).frame_names()[:200]
    with tempfile.TemporaryDirectory() as tmp:
        listing = Path(tmp) / "list.txt"
        listing.write_text("\n".join(names) + "\n")
        t0 = time.perf_counter()
        dataset = PoseDataset([(args.root, listing)], SampleConfig(), augment=True)
        index_s = time.perf_counter() - t0
    dataset[0]  # warm up
    torch.manual_seed(0)
    t0 = time.perf_counter()
    for i in range(args.samples):
        dataset[i % len(dataset)]
    elapsed = time.perf_counter() - t0
    result = {
        "benchmark": "pose_dataset_samples_per_second_per_worker",
        "samples_per_second": args.samples / elapsed,
        "ms_per_sample": 1000 * elapsed / args.samples,
        "index_seconds_per_frame": index_s / len(names),
        "samples": args.samples,
        "config": "N=1000 points, 160 px crop, 500 model points, colour jitter + noise",
    }
    emit(result, args.json)


if __name__ == "__main__":
    main()
