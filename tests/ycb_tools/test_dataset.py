"""PoseDataset: (frame, object) samples with points, crops, poses and camera-frame symmetries."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial import cKDTree
from torch.utils.data import DataLoader

from ycb_tools.batch import collate
from ycb_tools.dataset import PoseDataset, SampleConfig
from ycb_tools.observation import crop_box
from ycb_tools.reader import YCBVideo

NAMES = ["0000/000001", "0000/000002", "data_syn/000000"]


@pytest.fixture(scope="module")
def list_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("lists") / "train.txt"
    path.write_text("\n".join(NAMES) + "\n")
    return path


@pytest.fixture(scope="module")
def plain(ycb_sample_root: Path, list_file: Path) -> PoseDataset:
    return PoseDataset([(ycb_sample_root, list_file)], SampleConfig(), augment=False)


def _item(dataset: PoseDataset, frame: str, class_id: int, seed: int = 0) -> dict:
    i = next(k for k, e in enumerate(dataset.index) if e[1] == frame and e[2] == class_id)
    torch.manual_seed(seed)
    return dataset[i]


def test_index_leaves_out_small_objects(ycb_sample_root: Path, list_file: Path, caplog):
    with caplog.at_level(logging.INFO, logger="ycb_tools.dataset"):
        dataset = PoseDataset([(ycb_sample_root, list_file)], augment=False)
    # 3 + 3 real objects, 6 synthetic of which the soup can shows 35 valid pixels (< 50)
    assert len(dataset) == 11 and dataset.left_out == 1
    assert ("data_syn/000000", 4) not in [(e[1], e[2]) for e in dataset.index]
    assert "left out 1 with fewer than 50 valid points" in caplog.text


def test_sample_contents(plain: PoseDataset, ycb_sample_root: Path):
    frame = YCBVideo(ycb_sample_root).frame("0000/000001")
    s = _item(plain, "data/0000/000001", 14)
    assert s["points"].shape == (1000, 3) and s["points"].dtype == torch.float32
    assert s["img"].shape == (3, 160, 160) and s["model_points"].shape == (500, 3)
    assert int(s["class_id"]) == 14
    rc = s["pixel_rc"].numpy()
    assert frame.label[rc[:, 0], rc[:, 1]].tolist() == [14] * 1000
    assert len(np.unique(rc, axis=0)) == 1000  # enough pixels: no repeats
    # back-projection: z is the depth, x = (u - cx) z / fx
    z = frame.depth[rc[:, 0], rc[:, 1]]
    np.testing.assert_allclose(s["points"][:, 2].numpy(), z, rtol=1e-6)
    x = (rc[:, 1] - frame.K[0, 2]) * z / frame.K[0, 0]
    np.testing.assert_allclose(s["points"][:, 0].numpy(), x, rtol=1e-5, atol=1e-7)
    # choose indexes the resized crop
    rmin, rmax, cmin, cmax = s["box"].tolist()
    assert (rmax - rmin) % 40 == 0 and (cmax - cmin) % 40 == 0
    choose = s["choose"].numpy()
    np.testing.assert_array_equal(choose // 160, (rc[:, 0] - rmin) * 160 // (rmax - rmin))
    np.testing.assert_array_equal(choose % 160, (rc[:, 1] - cmin) * 160 // (cmax - cmin))
    # GT pose and target
    np.testing.assert_allclose(s["t"].numpy(), frame.t(14), rtol=1e-6)
    target = s["model_points"].numpy() @ s["R"].numpy().T + s["t"].numpy()
    np.testing.assert_allclose(s["target"].numpy(), target, atol=1e-6)
    # the observed points lie on the posed model
    full = YCBVideo(ycb_sample_root).model_points(14) @ frame.R(14).T + frame.t(14)
    dist, _ = cKDTree(full).query(s["points"].numpy())
    assert np.median(dist) < 0.005


def test_camera_frame_symmetries_hold(plain: PoseDataset, ycb_sample_root: Path):
    """Reflecting the posed model about each camera-frame plane maps it onto itself."""
    s = _item(plain, "data/0000/000001", 8)  # gelatin box: three planes
    assert s["ref_valid"].tolist() == [True, True, True] and s["rot_valid"].tolist() == [False]
    posed = YCBVideo(ycb_sample_root).model_points(8) @ s["R"].double().numpy().T
    posed += s["t"].double().numpy()
    tree = cKDTree(posed)
    for p, n in zip(s["ref_point"].double().numpy(), s["ref_normal"].double().numpy(), strict=True):
        reflected = posed - 2 * ((posed - p) @ n)[:, None] * n
        assert tree.query(reflected)[0].mean() < 0.005
    s = _item(plain, "data_syn/000000", 6)  # tuna can: one plane and a continuous axis
    assert s["rot_valid"].tolist() == [True] and int(s["rot_order"][0]) == 0
    axis = s["rot_axis"][0].double().numpy()
    np.testing.assert_allclose(np.linalg.norm(axis), 1.0, atol=1e-6)


def test_wrap_padding(ycb_sample_root: Path, list_file: Path):
    dataset = PoseDataset(
        [(ycb_sample_root, list_file)], SampleConfig(num_points=60000), augment=False
    )
    s = _item(dataset, "data/0000/000001", 8)
    rc = s["pixel_rc"].numpy()
    n = len(np.unique(rc, axis=0))
    assert n < 60000
    np.testing.assert_array_equal(rc[n:], rc[: 60000 - n])


def test_augmentation_switches(ycb_sample_root: Path, list_file: Path, plain: PoseDataset):
    noisy = PoseDataset([(ycb_sample_root, list_file)], SampleConfig(), augment=True)
    a, b = _item(plain, "data/0000/000001", 21, seed=3), _item(noisy, "data/0000/000001", 21, 3)
    shift = (b["t"] - a["t"]).numpy()
    assert 0 < np.abs(shift).max() <= 0.03
    # the same noise moves the cloud, so the points still lie on the (shifted) target
    np.testing.assert_allclose(
        (b["points"] - a["points"]).numpy(), np.tile(shift, (1000, 1)), atol=1e-6
    )
    assert not torch.equal(a["img"], b["img"])  # colour jitter
    cfg = SampleConfig(color_jitter=False, translation_noise=0.0)
    off = PoseDataset([(ycb_sample_root, list_file)], cfg, augment=True)
    c = _item(off, "data/0000/000001", 21, seed=3)
    assert torch.equal(a["img"], c["img"]) and torch.equal(a["t"], c["t"])


def test_batches_and_determinism(plain: PoseDataset):
    torch.manual_seed(0)
    batch = next(iter(DataLoader(plain, batch_size=4, shuffle=True, collate_fn=collate)))
    assert batch.points.shape == (4, 1000, 3) and batch.img.shape == (4, 3, 160, 160)
    assert batch.ref_normal.shape == (4, 3, 3) and len(batch.frame) == 4
    torch.manual_seed(0)
    again = next(iter(DataLoader(plain, batch_size=4, shuffle=True, collate_fn=collate)))
    assert torch.equal(batch.points, again.points)


def test_crop_box_rounding():
    assert crop_box((100, 150, 200, 281), 480, 640) == (85, 165, 180, 300)
    assert crop_box((0, 30, 620, 640), 480, 640) == (0, 40, 600, 640)  # shifted inside
    assert crop_box((0, 480, 0, 640), 480, 640) == (0, 480, 0, 640)  # clipped to the image


def test_bad_config_and_sources(ycb_sample_root: Path, tmp_path: Path):
    with pytest.raises(ValueError, match="num_points"):
        SampleConfig(num_points=0)
    with pytest.raises(ValueError, match="translation_noise"):
        SampleConfig(translation_noise=-1)
    with pytest.raises(ValueError, match="sources is empty"):
        PoseDataset([])
    listing = tmp_path / "list.txt"
    listing.write_text("0000/000099\n")
    with pytest.raises(Exception, match="000099"):
        PoseDataset([(ycb_sample_root, listing)])
