"""Training samples per second per DataLoader worker (PoseDataset, default SampleConfig).

Usage: python benchmarks/bench_dataset.py [ROOT] [--samples N] [--json OUT]
ROOT defaults to $YCB_SAMPLE_ROOT or ../shared/data/ycbv_mini beside the project.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import torch
from common import default_root, emit

from ycb_tools.dataset import PoseDataset, SampleConfig
from ycb_tools.reader import YCBVideo


def run(root: Path, samples: int = 200) -> dict:
    """Draw ``samples`` augmented samples of the frames of ``root`` (at most 200 frames) in
    this process with one torch thread, as one DataLoader worker does.

    Returns:
        ``samples_per_second`` (per worker), ``ms_per_sample`` and
        ``index_seconds_per_frame`` (building the (frame, object) index, seconds per frame).
    """
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        names = YCBVideo(root).frame_names()[:200]
        with tempfile.TemporaryDirectory() as tmp:
            listing = Path(tmp) / "list.txt"
            listing.write_text("\n".join(names) + "\n")
            t0 = time.perf_counter()
            dataset = PoseDataset([(root, listing)], SampleConfig(), augment=True)
            index_s = time.perf_counter() - t0
        dataset[0]  # warm up
        torch.manual_seed(0)
        t0 = time.perf_counter()
        for i in range(samples):
            dataset[i % len(dataset)]
        elapsed = time.perf_counter() - t0
    finally:
        torch.set_num_threads(threads)
    return {
        "benchmark": "pose_dataset_samples_per_second_per_worker",
        "samples_per_second": samples / elapsed,
        "ms_per_sample": 1000 * elapsed / samples,
        "index_seconds_per_frame": index_s / len(names),
        "samples": samples,
        "frames": len(names),
        "torch_threads": 1,
        "config": "N=1000 points, 160 px crop, 500 model points, colour jitter + noise",
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("root", nargs="?", type=Path, default=default_root())
    parser.add_argument("--samples", type=int, default=200)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    emit(run(args.root, args.samples), args.json)


if __name__ == "__main__":
    main()
