"""ycb_tools.shapes: procedural meshes whose symmetries are known by construction, checked
against the symmetry annotator (``symnet annotate``'s detector) and by moving the meshes."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation as ScipyRotation

from symmetrynet.detect import detect_symmetries
from symmetrynet.geometry import Reflection, Rotation
from ycb_tools import registry
from ycb_tools.cli import main
from ycb_tools.reader import YCBVideo
from ycb_tools.shapes import (
    FAMILIES,
    TRAINING_FAMILIES,
    VALIDATION_FAMILIES,
    make_shape,
    make_shapes,
    write_shapes,
)

SEED = 7


def _shape(family: str, index: int = 0):
    return make_shape(family, np.random.default_rng([SEED, index]))


def _points(mesh: trimesh.Trimesh, count: int = 4000, seed: int = 0) -> np.ndarray:
    return np.asarray(trimesh.sample.sample_surface(mesh, count, seed=seed)[0])


@pytest.mark.parametrize("family", FAMILIES)
def test_every_family_makes_a_closed_object_sized_mesh(family):
    for index in range(3):
        shape = _shape(family, index)
        mesh = shape.mesh
        assert shape.family == family and mesh.is_watertight, (family, index)
        assert 0.02 < mesh.extents.min() and mesh.extents.max() < 0.35, mesh.extents
        assert np.abs(mesh.bounds.mean(axis=0)).max() < 0.25 * mesh.extents.max()


def _moved_fit(points: np.ndarray, other: np.ndarray, moved: np.ndarray) -> float:
    """Mean distance from the moved points to a second sample of the surface, in units of
    that sample's own nearest-neighbour spacing (a true symmetry: about 1)."""
    tree = cKDTree(other)
    spacing = np.mean(cKDTree(points).query(points, k=2)[0][:, 1])
    return float(np.mean(tree.query(moved)[0]) / spacing)


@pytest.mark.parametrize("family", FAMILIES)
def test_the_constructed_symmetries_map_each_mesh_onto_itself(family):
    """Every listed plane and axis (at every angle of its order; continuous: 30, 90 and 150
    degrees) moves a surface sample onto a second sample within 1.6 spacings (measured: up to
    1.02), and turning the shape by 45 degrees about a tilted axis does not (measured: at least
    3.7 spacings)."""
    for index in range(2):
        shape = _shape(family, index)
        points, other = _points(shape.mesh, seed=0), _points(shape.mesh, seed=1)
        s = shape.symmetries
        for p, n in zip(s.reflection_points, s.reflection_normals, strict=True):
            mirrored = points - 2 * ((points - p) @ n)[:, None] * n
            assert _moved_fit(points, other, mirrored) < 1.6, (family, index, n)
        for p, a, k in zip(s.rotation_points, s.rotation_axes, s.rotation_orders, strict=True):
            angles = [30, 90, 150] if k == 0 else [360 * j / k for j in range(1, k)]
            for angle in angles:
                R = ScipyRotation.from_rotvec(math.radians(angle) * a).as_matrix()
                turned = (points - p) @ R.T + p
                assert _moved_fit(points, other, turned) < 1.6, (family, index, angle)
        tilted = ScipyRotation.from_rotvec(math.radians(45) * np.array([0.6, 0.3, 0.74]))
        centre = shape.mesh.bounds.mean(axis=0)
        turned = (points - centre) @ tilted.as_matrix().T + centre
        assert _moved_fit(points, other, turned) > 3.0, (family, index)


def _agrees(shape) -> tuple[bool, str]:
    """Whether the annotator finds exactly the constructed symmetries on 4000 surface points:
    planes within 3 degrees and 3 mm, axes within 3 degrees and 3 mm and of the same order."""
    found = detect_symmetries(_points(shape.mesh))
    planes = [d.symmetry for d in found if isinstance(d.symmetry, Reflection)]
    axes = [d.symmetry for d in found if isinstance(d.symmetry, Rotation)]
    s = shape.symmetries

    def angle(u, v):
        return math.degrees(math.acos(min(1.0, abs(float(u @ v)))))

    planes_ok = all(
        any(angle(n, d.normal) < 3 and abs((d.point - p) @ n) < 0.003 for d in planes)
        for p, n in zip(s.reflection_points, s.reflection_normals, strict=True)
    )
    axes_ok = all(
        any(
            angle(a, d.axis) < 3 and np.linalg.norm(np.cross(d.point - p, a)) < 0.003
            and d.order == k
            for d in axes
        )
        for p, a, k in zip(s.rotation_points, s.rotation_axes, s.rotation_orders, strict=True)
    )  # fmt: skip
    counts = (len(planes), len(axes)) == (s.num_reflections, s.num_rotations)
    summary = f"{shape.name}: found {len(planes)} planes, orders {[d.order for d in axes]}"
    return planes_ok and axes_ok and counts, summary


@pytest.mark.parametrize("family", FAMILIES)
def test_the_annotator_finds_the_constructed_symmetries(family):
    """``symnet annotate``'s detector on the first two shapes of each family (seed 7): the
    same planes and axes, none missing and none more (on the first 16 shapes of each family
    it agreed on 111 of 112, measured: a hexagonal stack lost one of its six planes)."""
    for index in range(2):
        ok, summary = _agrees(_shape(family, index))
        assert ok, summary


def test_the_families_follow_the_registry_convention():
    """Planes through a continuous axis and order-2 axes are not listed; a can-like
    revolution lists its axis (order 0), a box three planes and no axis, a shape with a
    handle one plane, a bumped one nothing."""
    revolution = _shape("revolution").symmetries
    assert revolution.num_rotations == 1 and revolution.rotation_orders[0] == 0
    assert revolution.num_reflections in (0, 1)
    box = _shape("box").symmetries
    assert box.num_reflections == 3 and box.num_rotations == 0
    prism = _shape("prism").symmetries
    n = int(prism.rotation_orders[0])
    assert 3 <= n <= 6 and prism.num_reflections == n + 1
    handle = _shape("handle").symmetries
    assert handle.num_reflections == 1 and handle.num_rotations == 0
    bump = _shape("bump").symmetries
    assert bump.num_reflections == 0 and bump.num_rotations == 0
    stack = _shape("stack").symmetries
    assert stack.num_reflections == stack.rotation_orders[0]  # the plane across is lost


def test_make_shapes_is_seeded_and_cycles_the_families():
    a, b = make_shapes(6, seed=3), make_shapes(6, seed=3)
    assert [s.name for s in a] == [
        f"proc_{f}_{i:05d}" for i, f in enumerate(TRAINING_FAMILIES[:5] + TRAINING_FAMILIES[:1])
    ]
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.mesh.vertices, y.mesh.vertices)
    assert not np.array_equal(make_shapes(1, seed=4)[0].mesh.vertices, a[0].mesh.vertices)
    assert not set(VALIDATION_FAMILIES) & {s.family for s in make_shapes(10)}
    assert {s.family for s in make_shapes(2, families=VALIDATION_FAMILIES)} == set(
        VALIDATION_FAMILIES
    )


def test_bad_requests_are_refused_by_name():
    with pytest.raises(ValueError, match="unknown shape family 'sphere'"):
        make_shape("sphere", np.random.default_rng(0))
    with pytest.raises(ValueError, match="count must be >= 0"):
        make_shapes(-1)
    with pytest.raises(ValueError, match="at least one shape family"):
        make_shapes(2, families=())


def test_written_shapes_load_with_their_symmetries(tmp_path):
    shapes = make_shapes(3, seed=1)
    table_path = write_shapes(tmp_path, shapes, "test")
    table = json.loads(table_path.read_text())
    assert set(table["objects"]) == {s.name for s in shapes}
    for shape in shapes:
        entry = table["objects"][shape.name]
        assert entry["family"] == shape.family
        loaded = registry.annotation_from_entry(entry)
        for field in ("reflection_points", "reflection_normals", "rotation_points",
                      "rotation_axes", "rotation_orders"):  # fmt: skip
            np.testing.assert_allclose(getattr(loaded, field), getattr(shape.symmetries, field),
                                       atol=1e-9)  # fmt: skip
        mesh = trimesh.load(tmp_path / "meshes" / f"{shape.name}.ply")
        np.testing.assert_allclose(mesh.bounds, shape.mesh.bounds, atol=1e-6)
    assert not [p for p in tmp_path.rglob("*.tmp")]


def test_the_cli_writes_a_shape_set_and_refuses_bad_flags(tmp_path, capsys):
    assert main(["shapes", "--out", str(tmp_path / "set"), "--count", "2", "--seed", "5"]) == 0
    assert len(list((tmp_path / "set" / "meshes").glob("*.ply"))) == 2
    assert "symmetries.json" in capsys.readouterr().out
    assert main(["shapes", "--out", str(tmp_path / "x"), "--count", "0"]) == 2
    assert "--count must be >= 1" in capsys.readouterr().err
    assert main(["shapes", "--out", str(tmp_path / "y"), "--count", "2", "--families", "ball"]) == 2
    assert "--families: unknown ball" in capsys.readouterr().err
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


# ------------------------------------------------------------------ a dataset of shapes


@pytest.fixture(scope="module")
def shape_root(tmp_path_factory, renderer_available):
    """``ycb-tools shapes`` (3 shapes) then ``ycb-tools synth --meshes --symmetries`` (3
    frames): (the shapes, the dataset root)."""
    tmp = tmp_path_factory.mktemp("shape_root")
    assert main(["shapes", "--out", str(tmp / "set"), "--count", "3", "--seed", "2"]) == 0
    argv = ["synth", "--out", str(tmp / "ds"), "--frames", "3", "--objects", "2", "3",
            "--meshes", str(tmp / "set" / "meshes"),
            "--symmetries", str(tmp / "set" / "symmetries.json")]  # fmt: skip
    assert main(argv) == 0
    return {s.name: s for s in make_shapes(3, seed=2)}, tmp / "ds"


def test_a_rendered_shape_set_carries_its_symmetries(shape_root):
    """The root's table gives each class its shape's symmetries, and the training samples
    carry them (camera frame; a prism has up to 7 planes, more than the 3 slots of the
    default sample config, which the YCB-Video objects need)."""
    from ycb_tools.dataset import PoseDataset, SampleConfig

    shapes, root = shape_root
    dataset = YCBVideo(root)
    assert set(dataset.class_names) == set(shapes)
    for class_id, name in enumerate(dataset.class_names, start=1):
        found, made = dataset.symmetries(class_id), shapes[name].symmetries
        np.testing.assert_allclose(found.reflection_normals, made.reflection_normals, atol=1e-9)
        np.testing.assert_array_equal(found.rotation_orders, made.rotation_orders)
    config = SampleConfig(max_reflections=8)
    samples = PoseDataset([(root, root / "image_sets" / "train.txt")], config, augment=False)
    for i in range(len(samples)):
        item = samples[i]
        made = shapes[dataset.class_names[int(item["class_id"]) - 1]].symmetries
        R = np.asarray(item["R"], np.float64)
        valid = np.asarray(item["ref_valid"], bool)
        assert valid.sum() == made.num_reflections
        assert np.asarray(item["rot_valid"]).sum() == made.num_rotations
        pairs = [("ref_normal", "ref_valid", made.reflection_normals),
                 ("rot_axis", "rot_valid", made.rotation_axes)]  # fmt: skip
        for key, flag, model_frame in pairs:
            if len(model_frame):
                camera = np.asarray(item[key], np.float64)[np.asarray(item[flag], bool)]
                cosines = np.abs(camera @ (R @ model_frame.T)).max(axis=0)
                np.testing.assert_allclose(cosines, 1.0, atol=1e-5)


def test_symmetry_evaluation_reads_a_root_s_own_table(shape_root):
    """An oracle predicting the dataset's own GT scores AP 1; without the table the objects
    of unknown classes are skipped."""
    from dataclasses import replace

    from symmetrynet.config import PredictConfig
    from symmetrynet.evaluate import evaluate_symmetries
    from ycb_eval.symmetry_eval import gt_symmetries

    _, root = shape_root
    dataset = YCBVideo(root)
    frames = [dataset.frame(n) for n in dataset.frame_names()]

    class Oracle:
        config = PredictConfig(num_points=120)

        def predict(self, rgb, depth, mask, K, seed=0):
            frame = next(f for f in frames if f.rgb is rgb)
            c = int(np.bincount(frame.label[mask]).argmax())
            sym = dataset.symmetries(c)
            gt = gt_symmetries(dataset.class_names[c - 1], frame.R(c), frame.t(c), sym)
            return [replace(s, confidence=1.0) for s in gt]

    names = dataset.class_names
    ev = evaluate_symmetries(Oracle(), frames, class_names=names,
                             annotations=dataset.symmetry_table)  # fmt: skip
    assert ev.objects >= 6 and not ev.skipped
    summary = ev.summary()
    assert summary["reflection"]["ap"] == pytest.approx(1.0)
    assert summary["rotation"]["ap"] == pytest.approx(1.0)
    bare = evaluate_symmetries(Oracle(), frames, class_names=names)
    assert bare.objects == 0 and len(bare.skipped) == ev.objects


def test_synth_refuses_a_table_without_the_run_s_objects(tmp_path, capsys):
    shapes = make_shapes(2, seed=0)
    write_shapes(tmp_path / "set", shapes, "test")
    write_shapes(tmp_path / "other", make_shapes(1, seed=0, families=("box",)), "test")
    argv = ["synth", "--out", str(tmp_path / "ds"), "--frames", "1",
            "--meshes", str(tmp_path / "set" / "meshes")]  # fmt: skip
    table = tmp_path / "other" / "symmetries.json"
    assert main([*argv, "--symmetries", str(table)]) == 2
    err = capsys.readouterr().err
    assert f"--symmetries {table}: no entry for proc_prism_00001 (and 1 more)" in err
    (tmp_path / "bad.json").write_text("{}")
    assert main([*argv, "--symmetries", str(tmp_path / "bad.json")]) == 2
    assert "bad.json" in capsys.readouterr().err
    assert not (tmp_path / "ds").exists()
