"""The built wheel works without the checkout: ``pip wheel`` of a copy of the repository, the
wheel installed into a fresh virtual environment (its dependencies seen from the test's own
environment, nothing downloaded), then, from a folder outside the repository, ``symnet
predict`` and ``dfsym predict`` on a real frame's own image files and
``PoseEstimator.pretrained()`` / ``SymmetryPredictor.pretrained()`` from Python."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from ycb_tools.reader import YCBVideo

REPO = Path(__file__).resolve().parents[1]
FRAME = "0000/000001"  # classes 8, 14, 21 of the real YCB-Video sample
SKIP = (".git", ".venv", "runs", "build", "dist", "*.egg-info", "__pycache__", ".*_cache", "out")

pytestmark = pytest.mark.slow


def _run(argv: list, cwd: Path) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    done = subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, (argv, done.stdout[-2000:], done.stderr[-4000:])
    return done


@pytest.fixture(scope="module")
def venv(tmp_path_factory) -> Path:
    """A fresh virtual environment holding only the built wheel (its ``bin/``'s parent)."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    shutil.copytree(REPO, src, ignore=shutil.ignore_patterns(*SKIP))
    dist = tmp / "dist"
    pip = [sys.executable, "-m", "pip"]
    _run([*pip, "wheel", "--no-deps", "--no-build-isolation", "--no-index", "-w", dist, src], tmp)
    wheels = list(dist.glob("densefusion_sym-*.whl"))
    assert len(wheels) == 1, wheels
    env = tmp / "venv"
    _run([sys.executable, "-m", "venv", env], tmp)
    _run([env / "bin" / "python", "-m", "pip", "install", "-q", "--no-deps", "--no-index",
          wheels[0]], tmp)  # fmt: skip
    # the dependencies (torch, OpenCV, ...) of this environment, without its own copy of the
    # package: a path line adds the folder but runs none of the .pth files in it
    site = _run([env / "bin" / "python", "-c", "import sysconfig; print(sysconfig.get_paths()"
                 "['purelib'])"], tmp).stdout.strip()  # fmt: skip
    sites = [p for p in sys.path if p.rstrip("/").endswith(("site-packages", "dist-packages"))]
    Path(site, "deps_of_the_test.pth").write_text("".join(f"{p}\n" for p in sites))
    return env


@pytest.fixture(scope="module")
def work(tmp_path_factory, ycb_sample_root: Path) -> dict:
    """A folder outside the repository with one real frame as a user's own files: colour and
    depth PNG (0.1 mm units), the label image, one object's mask, intrinsics JSON."""
    out = tmp_path_factory.mktemp("user")
    frame = YCBVideo(ycb_sample_root).frame(FRAME)
    stem = ycb_sample_root / "data" / FRAME
    files = {
        "rgb": Path(f"{stem}-color.png"),
        "depth": Path(f"{stem}-depth.png"),
        "label": Path(f"{stem}-label.png"),
        "mask": out / "mask.png",
        "intrinsics": out / "K.json",
    }
    cv2.imwrite(str(files["mask"]), frame.mask(8).astype(np.uint8) * 255)
    files["intrinsics"].write_text(json.dumps({"K": frame.K.tolist()}))
    return {"dir": out, **files}


def test_the_package_imports_from_the_wheel_not_the_checkout(venv, work):
    code = "import densefusion_sym, symmetrynet, ycb_eval, ycb_tools; print(symmetrynet.__file__)"
    where = Path(_run([venv / "bin" / "python", "-c", code], work["dir"]).stdout.strip())
    assert venv in where.parents and REPO not in where.parents, where


def test_symnet_predict_on_own_files(venv, work):
    out = work["dir"] / "symmetries.json"
    _run([venv / "bin" / "symnet", "predict", "--rgb", work["rgb"], "--depth", work["depth"],
          "--mask", work["mask"], "--intrinsics", work["intrinsics"], "--depth-scale", "10000",
          "--out", out], work["dir"])  # fmt: skip
    found = json.loads(out.read_text())["symmetries"]
    assert found and {s["type"] for s in found} <= {"reflection", "rotation"}


def test_dfsym_predict_on_own_files(venv, work):
    out = work["dir"] / "poses.json"
    _run([venv / "bin" / "dfsym", "predict", "--rgb", work["rgb"], "--depth", work["depth"],
          "--label", work["label"], "--intrinsics", work["intrinsics"], "--depth-scale", "10000",
          "--out", out], work["dir"])  # fmt: skip
    objects = json.loads(out.read_text())["objects"]
    assert sorted(o["class_id"] for o in objects) == [8, 14, 21]
    for o in objects:
        assert "reason" not in o and np.isfinite(o["t"]).all() and 0.3 < o["t"][2] < 2, o


def test_the_shipped_models_load_from_python(venv, work):
    code = (
        "from densefusion_sym.estimator import PoseEstimator\n"
        "from symmetrynet.predictor import SymmetryPredictor\n"
        "PoseEstimator.pretrained(); PoseEstimator.pretrained('plain')\n"
        "SymmetryPredictor.pretrained(); print('loaded')\n"
    )
    assert _run([venv / "bin" / "python", "-c", code], work["dir"]).stdout.strip() == "loaded"
