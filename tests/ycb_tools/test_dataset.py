"""ycb_tools.dataset: PoseDataset samples (points, crop, pose, symmetries) and SampleConfig."""

from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial import cKDTree
from torch.utils.data import DataLoader

from ycb_tools import YCBFormatError, registry
from ycb_tools.batch import collate
from ycb_tools.dataset import (
    PoseDataset,
    SampleConfig,
    optical_axis_rotation,
    padded_symmetries,
)
from ycb_tools.frame import Frame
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


# ------------------------------------------------------------------ the index


def test_index_counts_the_objects_with_enough_points(plain: PoseDataset):
    # 3 + 3 real objects, 6 synthetic of which the soup can shows 35 valid pixels (< 50)
    assert len(plain) == 11 and plain.left_out == 1


def test_index_leaves_out_the_small_object(plain: PoseDataset):
    assert ("data_syn/000000", 4) not in [(e[1], e[2]) for e in plain.index]


def test_left_out_objects_are_logged(ycb_sample_root: Path, list_file: Path, caplog):
    with caplog.at_level(logging.INFO, logger="ycb_tools.dataset"):
        PoseDataset([(ycb_sample_root, list_file)], augment=False)
    assert "left out 1 with fewer than 50 valid points" in caplog.text


def test_index_cache_is_written(
    ycb_sample_root: Path, list_file: Path, plain: PoseDataset, tmp_path: Path
):
    cache = tmp_path / "index.json"
    PoseDataset([(ycb_sample_root, list_file)], augment=False, index_cache=cache)
    stored = json.loads(cache.read_text())
    assert stored["left_out"] == 1 and stored["key"]["min_points"] == 50
    assert [tuple(e) for e in stored["entries"]] == plain.index


def test_index_cache_is_read_instead_of_scanning(
    ycb_sample_root: Path, list_file: Path, tmp_path: Path
):
    cache = tmp_path / "index.json"
    PoseDataset([(ycb_sample_root, list_file)], augment=False, index_cache=cache)
    stored = json.loads(cache.read_text())
    stored["entries"] = stored["entries"][:2]  # only the cache can say so
    cache.write_text(json.dumps(stored))
    again = PoseDataset([(ycb_sample_root, list_file)], augment=False, index_cache=cache)
    assert len(again) == 2


def test_index_cache_of_other_settings_is_rescanned(
    ycb_sample_root: Path, list_file: Path, tmp_path: Path, caplog
):
    cache = tmp_path / "index.json"
    PoseDataset([(ycb_sample_root, list_file)], augment=False, index_cache=cache)
    cfg = SampleConfig(min_points=40)  # the soup can's 35 valid pixels are still too few
    with caplog.at_level(logging.INFO, logger="ycb_tools.dataset"):
        other = PoseDataset([(ycb_sample_root, list_file)], cfg, augment=False, index_cache=cache)
    assert "is for other sources; rescanning" in caplog.text
    assert len(other) == 11 and json.loads(cache.read_text())["key"]["min_points"] == 40


# ------------------------------------------------------------------ one sample


@pytest.fixture(scope="module")
def mug(plain: PoseDataset, ycb_sample_root: Path) -> tuple[dict, Frame]:
    """The mug (class 14) of real frame 000001 under torch seed 0, and that frame."""
    frame = YCBVideo(ycb_sample_root).frame("0000/000001")
    return _item(plain, "data/0000/000001", 14), frame


def test_sample_shapes_and_dtypes(mug: tuple[dict, Frame]):
    s, _ = mug
    assert s["points"].shape == (1000, 3) and s["points"].dtype == torch.float32
    assert s["img"].shape == (3, 160, 160) and s["model_points"].shape == (500, 3)
    assert int(s["class_id"]) == 14


def test_sample_pixels_are_the_objects(mug: tuple[dict, Frame]):
    s, frame = mug
    rc = s["pixel_rc"].numpy()
    assert frame.label[rc[:, 0], rc[:, 1]].tolist() == [14] * 1000


def test_sample_pixels_do_not_repeat_when_enough(mug: tuple[dict, Frame]):
    rc = mug[0]["pixel_rc"].numpy()
    assert len(np.unique(rc, axis=0)) == 1000


def test_sample_points_are_back_projected(mug: tuple[dict, Frame]):
    """z is the depth, x = (u - cx) z / fx."""
    s, frame = mug
    rc = s["pixel_rc"].numpy()
    z = frame.depth[rc[:, 0], rc[:, 1]]
    np.testing.assert_allclose(s["points"][:, 2].numpy(), z, rtol=1e-6)
    x = (rc[:, 1] - frame.K[0, 2]) * z / frame.K[0, 0]
    np.testing.assert_allclose(s["points"][:, 0].numpy(), x, rtol=1e-5, atol=1e-7)


def test_sample_box_sides_are_multiples_of_40(mug: tuple[dict, Frame]):
    rmin, rmax, cmin, cmax = mug[0]["box"].tolist()
    assert (rmax - rmin) % 40 == 0 and (cmax - cmin) % 40 == 0


def test_sample_choose_indexes_the_resized_crop(mug: tuple[dict, Frame]):
    s, _ = mug
    rc = s["pixel_rc"].numpy()
    rmin, rmax, cmin, cmax = s["box"].tolist()
    choose = s["choose"].numpy()
    np.testing.assert_array_equal(choose // 160, (rc[:, 0] - rmin) * 160 // (rmax - rmin))
    np.testing.assert_array_equal(choose % 160, (rc[:, 1] - cmin) * 160 // (cmax - cmin))


def test_sample_holds_the_gt_translation(mug: tuple[dict, Frame]):
    s, frame = mug
    np.testing.assert_allclose(s["t"].numpy(), frame.t(14), rtol=1e-6)


def test_sample_target_is_the_posed_model_points(mug: tuple[dict, Frame]):
    s, _ = mug
    target = s["model_points"].numpy() @ s["R"].numpy().T + s["t"].numpy()
    np.testing.assert_allclose(s["target"].numpy(), target, atol=1e-6)


def test_observed_points_lie_on_the_posed_model(mug: tuple[dict, Frame], ycb_sample_root: Path):
    s, frame = mug
    full = YCBVideo(ycb_sample_root).model_points(14) @ frame.R(14).T + frame.t(14)
    dist, _ = cKDTree(full).query(s["points"].numpy())
    assert np.median(dist) < 0.005


# ------------------------------------------------------------------ symmetries


def test_gelatin_box_has_three_valid_planes(plain: PoseDataset):
    s = _item(plain, "data/0000/000001", 8)
    assert s["ref_valid"].tolist() == [True, True, True] and s["rot_valid"].tolist() == [False]


def test_camera_frame_planes_map_the_posed_model_onto_itself(
    plain: PoseDataset, ycb_sample_root: Path
):
    """Reflecting the posed model about each camera-frame plane maps it onto itself."""
    s = _item(plain, "data/0000/000001", 8)  # gelatin box: three planes
    posed = YCBVideo(ycb_sample_root).model_points(8) @ s["R"].double().numpy().T
    posed += s["t"].double().numpy()
    tree = cKDTree(posed)
    for p, n in zip(s["ref_point"].double().numpy(), s["ref_normal"].double().numpy(), strict=True):
        reflected = posed - 2 * ((posed - p) @ n)[:, None] * n
        assert tree.query(reflected)[0].mean() < 0.005


def test_tuna_can_has_a_continuous_unit_axis(plain: PoseDataset):
    s = _item(plain, "data_syn/000000", 6)  # tuna can: one plane and a continuous axis
    assert s["rot_valid"].tolist() == [True] and int(s["rot_order"][0]) == 0
    axis = s["rot_axis"][0].double().numpy()
    np.testing.assert_allclose(np.linalg.norm(axis), 1.0, atol=1e-6)


def test_padded_symmetries_known_answer():
    padded = padded_symmetries(registry.symmetries("007_tuna_fish_can"), 3, 2)
    assert padded["ref_valid"].tolist() == [True, False, False]
    assert padded["rot_valid"].tolist() == [True, False]
    assert padded["ref_point"].shape == (3, 3) and padded["ref_point"].dtype == np.float32
    assert padded["rot_order"].tolist() == [0, 0] and padded["rot_order"].dtype == np.int64
    np.testing.assert_array_equal(padded["ref_normal"][1:], 0.0)
    np.testing.assert_array_equal(padded["rot_axis"][1:], 0.0)


def test_objects_over_the_slots_are_left_out_when_asked(ycb_sample_root: Path, list_file: Path):
    # the gelatin box (class 8) has 3 planes: with 2 reflection slots it does not fit
    tight = SampleConfig(max_reflections=2)
    refused = PoseDataset([(ycb_sample_root, list_file)], tight, augment=False)
    boxes = [i for i, e in enumerate(refused.index) if e[2] == 8]
    assert boxes and refused.over_slots == 0
    with pytest.raises(ValueError, match="slots are 2/1"):
        refused[boxes[0]]
    skip = dataclasses.replace(tight, skip_over_slots=True)
    kept = PoseDataset([(ycb_sample_root, list_file)], skip, augment=False)
    over = [e for e in refused.index if registry.symmetries(
        registry.CLASS_NAMES[e[2] - 1]).num_reflections > 2]  # fmt: skip
    assert kept.over_slots == len(over) >= len(boxes)
    assert len(kept) == len(refused) - len(over)
    assert all(e[2] != 8 for e in kept.index)
    kept[0]  # what is left samples


def test_padded_symmetries_refuse_too_few_slots():
    with pytest.raises(ValueError, match="3 reflections and 0 rotations; slots are 2/1"):
        padded_symmetries(registry.symmetries("009_gelatin_box"), 2, 1)


def test_optical_axis_rotation_known_answer():
    np.testing.assert_allclose(
        optical_axis_rotation(np.pi / 2), [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15
    )


# ------------------------------------------------------------------ sizes and augmentation


def test_wrap_padding(ycb_sample_root: Path, list_file: Path):
    dataset = PoseDataset(
        [(ycb_sample_root, list_file)], SampleConfig(num_points=60000), augment=False
    )
    s = _item(dataset, "data/0000/000001", 8)
    rc = s["pixel_rc"].numpy()
    n = len(np.unique(rc, axis=0))
    assert n < 60000
    np.testing.assert_array_equal(rc[n:], rc[: 60000 - n])


@pytest.fixture(scope="module")
def augmented(ycb_sample_root: Path, list_file: Path, plain: PoseDataset) -> dict[str, dict]:
    """The bowl (class 21) of frame 000001 under torch seed 3: plain, augmented, and augmented
    with jitter and noise switched off."""
    noisy = PoseDataset([(ycb_sample_root, list_file)], SampleConfig(), augment=True)
    cfg = SampleConfig(color_jitter=False, translation_noise=0.0)
    off = PoseDataset([(ycb_sample_root, list_file)], cfg, augment=True)
    return {
        "plain": _item(plain, "data/0000/000001", 21, seed=3),
        "noisy": _item(noisy, "data/0000/000001", 21, seed=3),
        "off": _item(off, "data/0000/000001", 21, seed=3),
    }


def test_translation_noise_is_bounded(augmented: dict[str, dict]):
    shift = (augmented["noisy"]["t"] - augmented["plain"]["t"]).numpy()
    assert 0 < np.abs(shift).max() <= 0.03


def test_translation_noise_moves_the_cloud_too(augmented: dict[str, dict]):
    """The same noise moves the cloud, so the points still lie on the (shifted) target."""
    a, b = augmented["plain"], augmented["noisy"]
    shift = (b["t"] - a["t"]).numpy()
    np.testing.assert_allclose(
        (b["points"] - a["points"]).numpy(), np.tile(shift, (1000, 1)), atol=1e-6
    )


def test_colour_jitter_changes_the_crop(augmented: dict[str, dict]):
    assert not torch.equal(augmented["plain"]["img"], augmented["noisy"]["img"])


def test_augmentation_switched_off_is_plain(augmented: dict[str, dict]):
    a, c = augmented["plain"], augmented["off"]
    assert torch.equal(a["img"], c["img"]) and torch.equal(a["t"], c["t"])


def test_without_augmentation_switches_everything_off():
    cfg = SampleConfig(num_points=7, roll_deg=30.0).without_augmentation()
    assert (cfg.color_jitter, cfg.translation_noise, cfg.roll_deg) == (False, 0.0, 0.0)
    assert cfg.num_points == 7


# ------------------------------------------------------------------ batches


def test_loader_batches_have_the_batch_shapes(plain: PoseDataset):
    torch.manual_seed(0)
    batch = next(iter(DataLoader(plain, batch_size=4, shuffle=True, collate_fn=collate)))
    assert batch.points.shape == (4, 1000, 3) and batch.img.shape == (4, 3, 160, 160)
    assert batch.ref_normal.shape == (4, 3, 3) and len(batch.frame) == 4


def test_same_torch_seed_same_batch(plain: PoseDataset):
    torch.manual_seed(0)
    batch = next(iter(DataLoader(plain, batch_size=4, shuffle=True, collate_fn=collate)))
    torch.manual_seed(0)
    again = next(iter(DataLoader(plain, batch_size=4, shuffle=True, collate_fn=collate)))
    assert torch.equal(batch.points, again.points)


def test_set_epoch_keys_the_sample_to_seed_epoch_and_index(ycb_sample_root: Path, list_file: Path):
    dataset = PoseDataset([(ycb_sample_root, list_file)], SampleConfig(), augment=False)
    dataset.set_epoch(0, seed=5)
    first = dataset[0]["points"]
    torch.manual_seed(123)  # the torch generator plays no part any more
    assert torch.equal(dataset[0]["points"], first)
    dataset.set_epoch(1)
    assert not torch.equal(dataset[0]["points"], first)


def test_set_epoch_needs_a_seed_first(plain: PoseDataset):
    assert plain.seed is None  # keyed to the torch generator
    with pytest.raises(ValueError, match="set_epoch needs a seed the first time"):
        plain.set_epoch(0)


# ------------------------------------------------------------------ bad configs and sources


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"num_points": 0}, "num_points must be >= 1, got 0"),
        ({"min_points": 0}, "min_points must be >= 1, got 0"),
        ({"num_model_points": 0}, "num_model_points must be >= 1, got 0"),
        ({"crop_size": 4}, "crop_size must be >= 8 pixels, got 4"),
        ({"roll_deg": 181}, r"roll_deg must be in \[0, 180\] degrees, got 181"),
        ({"translation_noise": -1}, r"translation_noise must be in \[0, 0.5\] m, got -1"),
    ],
)
def test_bad_config(values: dict, message: str):
    with pytest.raises(ValueError, match=message) as info:
        SampleConfig(**values)
    assert "\n" not in str(info.value)


def test_no_sources():
    with pytest.raises(ValueError, match="sources is empty"):
        PoseDataset([])


def test_listed_frame_that_does_not_exist(ycb_sample_root: Path, tmp_path: Path):
    listing = tmp_path / "list.txt"
    listing.write_text("0000/000099\n")
    with pytest.raises(Exception, match="000099"):
        PoseDataset([(ycb_sample_root, listing)])


SMALL_SAMPLES = SampleConfig(num_points=64, num_model_points=16, crop_size=64)


def test_a_damaged_frame_is_refused_by_name(damaged_frame, bad_files, refused):
    root, expected = damaged_frame
    sources = [(root, bad_files.lists["one"])]
    refused(YCBFormatError, lambda: PoseDataset(sources, SMALL_SAMPLES), expected)


def test_a_bad_list_file_is_refused_by_name(bad_list_file, ycb_sample_root: Path, refused):
    sources = [(ycb_sample_root, bad_list_file.path)]
    refused(YCBFormatError, lambda: PoseDataset(sources, SMALL_SAMPLES), bad_list_file.expected)
