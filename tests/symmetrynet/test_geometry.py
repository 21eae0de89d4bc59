"""Tests of symmetrynet.geometry: known answers (sign-ambiguity allowed), round trips, the
paper's dense error and benefit, float64 gradient checks and batched-vs-loop agreement."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from symmetrynet.geometry import (
    BENEFIT_EPSILON,
    COMPARISON_ANGLES,
    Reflection,
    Rotation,
    canonicalize_direction,
    dense_symmetry_error,
    reflect_points,
    reflection_benefit,
    reflection_error,
    rotate_points,
    rotation_benefit,
    rotation_error,
    symmetries_from_annotation,
    symmetry_from_dict,
)

F64 = torch.float64


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(0)


@pytest.fixture
def gen() -> torch.Generator:
    return torch.Generator().manual_seed(0)


def _randn(gen: torch.Generator, *shape: int, device: str = "cpu") -> torch.Tensor:
    return torch.randn(*shape, generator=gen, dtype=F64).to(device)


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def _same_plane(a: Reflection, b: Reflection) -> bool:
    """Planes are equal up to the sign of the normal."""
    parallel = np.isclose(abs(a.normal @ b.normal), 1.0)
    return bool(parallel and np.isclose((b.point - a.point) @ a.normal, 0.0))


# ---------------------------------------------------------------------------- known answers


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_reflection_about_z0_known_answer(sign: float, device: str) -> None:
    points = torch.tensor([[1.0, 2.0, 3.0], [0.5, -1.0, -0.2]], dtype=F64, device=device)
    normal = torch.tensor([0.0, 0.0, 2.0 * sign], dtype=F64, device=device)  # not unit
    out = reflect_points(points, torch.zeros(3, dtype=F64, device=device), normal)
    expected = points * torch.tensor([1.0, 1.0, -1.0], dtype=F64, device=device)
    torch.testing.assert_close(out, expected)
    np.testing.assert_allclose(
        Reflection([0, 0, 0], [0, 0, sign]).apply(points.cpu().numpy()), expected.cpu().numpy()
    )


def test_plane_with_opposite_normals_is_the_same_plane(rng: np.random.Generator) -> None:
    points = rng.normal(size=(40, 3))
    p, n = rng.normal(size=3), rng.normal(size=3)
    a, b = Reflection(p, n), Reflection(p, -n)
    np.testing.assert_allclose(a.apply(points), b.apply(points))
    assert dense_symmetry_error(a, b, points) == pytest.approx(0.0, abs=1e-12)
    assert _same_plane(a, b)


def test_rotation_about_z_by_90_degrees(device: str) -> None:
    x = torch.tensor([[1.0, 0.0, 0.0]], dtype=F64, device=device)
    zero = torch.zeros(3, dtype=F64, device=device)
    z = torch.tensor([0.0, 0.0, 1.0], dtype=F64, device=device)
    out = rotate_points(x, zero, z, math.pi / 2)
    torch.testing.assert_close(out, torch.tensor([[0.0, 1.0, 0.0]], dtype=F64, device=device))
    np.testing.assert_allclose(
        Rotation(zero.cpu(), [0, 0, 1], 4).apply([[1, 0, 0]]), [[0, 1, 0]], atol=1e-12
    )


def test_rotation_about_offset_axis_keeps_the_axis_point() -> None:
    rot = Rotation([1.0, 1.0, 0.0], [0, 0, 1], order=2)
    np.testing.assert_allclose(
        rot.apply([[1.0, 1.0, 5.0], [2.0, 1.0, 0.0]]), [[1, 1, 5], [0, 1, 0]], atol=1e-12
    )


# ---------------------------------------------------------------------------- round trips


def test_reflect_twice_is_identity(gen: torch.Generator, device: str) -> None:
    points = _randn(gen, 4, 30, 3, device=device)
    p, n = _randn(gen, 4, 3, device=device), _randn(gen, 4, 3, device=device)
    torch.testing.assert_close(reflect_points(reflect_points(points, p, n), p, n), points)


@pytest.mark.parametrize("order", [2, 3, 4, 5, 6])
def test_discrete_rotation_applied_order_times_is_identity(
    order: int, rng: np.random.Generator, device: str
) -> None:
    points = rng.normal(size=(25, 3))
    rot = Rotation(rng.normal(size=3), rng.normal(size=3), order)
    out = points
    for _ in range(order):
        out = rot.apply(out)
    np.testing.assert_allclose(out, points, atol=1e-12)
    assert not np.allclose(rot.apply(points), points)
    # the same in torch on the device, one step of 2 pi / order at a time
    x = torch.tensor(points, device=device)
    p, a = torch.tensor(rot.point, device=device), torch.tensor(rot.axis, device=device)
    y = x
    for _ in range(order):
        y = rotate_points(y, p, a, 2 * math.pi / order)
    torch.testing.assert_close(y, x)


@pytest.mark.parametrize(
    "sym",
    [Reflection([0.1, -0.2, 0.3], [1, 2, 3]), Rotation([0.1, -0.2, 0.3], [0, 1, 1], order=3)],
)
def test_transformed_commutes_with_the_pose(sym, rng: np.random.Generator) -> None:
    """Apply in the model frame then pose == pose then apply the carried symmetry."""
    R, t = _random_rotation(rng), rng.normal(size=3)
    points = rng.normal(size=(20, 3))
    in_camera = sym.transformed(R, t)
    np.testing.assert_allclose(sym.apply(points) @ R.T + t, in_camera.apply(points @ R.T + t))
    assert type(in_camera) is type(sym)


def test_transformed_matches_registry_to_camera(rng: np.random.Generator) -> None:
    registry = pytest.importorskip("ycb_tools.registry")
    ann = registry.SymmetryAnnotation(
        reflection_points=rng.normal(size=(2, 3)),
        reflection_normals=np.eye(3)[:2],
        rotation_points=rng.normal(size=(1, 3)),
        rotation_axes=np.eye(3)[2:],
        rotation_orders=np.array([0]),
    )
    R, t = _random_rotation(rng), rng.normal(size=3)
    carried = [s.transformed(R, t) for s in symmetries_from_annotation(ann)]
    direct = symmetries_from_annotation(ann.to_camera(R, t))
    assert [type(s) for s in direct] == [Reflection, Reflection, Rotation]
    assert direct[2].order == 0
    for a, b in zip(carried, direct, strict=True):
        np.testing.assert_allclose(a.point, b.point)
        np.testing.assert_allclose(
            a.normal if isinstance(a, Reflection) else a.axis,
            b.normal if isinstance(b, Reflection) else b.axis,
        )


def test_dict_round_trip_matches_the_json_layout() -> None:
    ref = Reflection([0.0, 0.1, 0.2], [0, 0, 3], confidence=0.9)
    rot = Rotation([0.0, 0.1, 0.2], [0, 2, 0], order=0, confidence=0.5)
    d_ref, d_rot = json.loads(json.dumps(ref.to_dict())), json.loads(json.dumps(rot.to_dict()))
    assert d_ref == {
        "type": "reflection",
        "point": [0.0, 0.1, 0.2],
        "normal": [0.0, 0.0, 1.0],
        "confidence": 0.9,
    }
    assert d_rot == {
        "type": "rotation",
        "point": [0.0, 0.1, 0.2],
        "axis": [0.0, 1.0, 0.0],
        "order": 0,
        "confidence": 0.5,
    }
    for sym, d in ((ref, d_ref), (rot, d_rot)):
        back = symmetry_from_dict(d)
        assert type(back) is type(sym) and back.to_dict() == sym.to_dict()
    with pytest.raises(ValueError, match="type"):
        Rotation.from_dict(d_ref)


# ---------------------------------------------------------------------------- canonical form


def test_canonicalize_direction(device: str) -> None:
    v = torch.tensor(
        [[0.2, -0.9, 0.1], [0.5, 0.1, 0.0], [-0.1, 0.1, -0.3]], dtype=F64, device=device
    )
    out = canonicalize_direction(v)
    torch.testing.assert_close(
        out, v * torch.tensor([[-1.0], [1.0], [-1.0]], dtype=F64, device=device)
    )
    torch.testing.assert_close(canonicalize_direction(-v), out)
    ref = torch.tensor([1.0, 0.0, 0.0], dtype=F64, device=device)
    aligned = canonicalize_direction(v, reference=ref)
    assert bool((aligned @ ref >= 0).all())
    assert aligned.dtype == F64 and aligned.device == v.device


def test_canonical_forms_agree_for_either_sign(rng: np.random.Generator) -> None:
    p, n = rng.normal(size=3), rng.normal(size=3)
    a, b = Reflection(p, n).canonical(), Reflection(p + np.cross(n, [1, 0, 0]), -n).canonical()
    np.testing.assert_allclose(a.point, b.point, atol=1e-12)
    np.testing.assert_allclose(a.normal, b.normal)
    assert _same_plane(a, Reflection(p, n))
    np.testing.assert_allclose(np.cross(a.point, a.normal), 0.0, atol=1e-12)  # foot of origin

    r1 = Rotation(p, n, 3).canonical()
    r2 = Rotation(p + 2.5 * n, -n, 3).canonical()
    np.testing.assert_allclose(r1.point, r2.point, atol=1e-12)
    np.testing.assert_allclose(r1.axis, r2.axis)
    assert r1.point @ r1.axis == pytest.approx(0.0, abs=1e-12)
    assert np.abs(r1.axis).argmax() == np.argmax(r1.axis)
    # a flipped axis turns the other way: the same symmetry group, the inverse generator
    x, sign = rng.normal(size=(5, 3)), np.sign(r1.axis @ n)
    np.testing.assert_allclose(r1.apply(x), Rotation(p, n, 3).apply(x, sign * 2 * np.pi / 3))


# ---------------------------------------------------------------------------- dense error


def test_dense_error_zero_for_identical_and_known_for_shifted_plane(
    rng: np.random.Generator,
) -> None:
    points = rng.uniform(-0.1, 0.1, size=(200, 3))
    gt = Reflection([0, 0, 0], [0, 0, 1])
    assert dense_symmetry_error(gt, gt, points) == pytest.approx(0.0, abs=1e-12)
    d = 0.01
    rho = np.abs(points[:, 2]).max()
    shifted = Reflection([0, 0, d], [0, 0, -1])
    assert dense_symmetry_error(shifted, gt, points) == pytest.approx(2 * d / rho)


def test_dense_error_known_for_shifted_axis(rng: np.random.Generator) -> None:
    """An axis moved by d across itself moves each point by 2 d |sin(gamma / 2)|."""
    points = rng.uniform(-0.1, 0.1, size=(200, 3))
    gt = Rotation([0, 0, 0], [0, 0, 1], order=0)
    d = 0.02
    rho = np.linalg.norm(points[:, :2], axis=1).max()
    expected = 2 * d * np.mean([abs(math.sin(g / 2)) for g in COMPARISON_ANGLES]) / rho
    assert dense_symmetry_error(Rotation([d, 0, 0], [0, 0, -1]), gt, points) == pytest.approx(
        expected
    )
    assert dense_symmetry_error(gt, gt, points) == pytest.approx(0.0, abs=1e-12)


def test_rotation_error_invariant_to_axis_signs(gen: torch.Generator, device: str) -> None:
    points = _randn(gen, 50, 3, device=device)
    p1, a1, p2, a2 = (_randn(gen, 3, device=device) for _ in range(4))
    e = rotation_error(points, p1, a1, p2, a2)
    assert float(e) > 0
    for s1, s2 in ((-1, 1), (1, -1), (-1, -1)):
        torch.testing.assert_close(rotation_error(points, p1, s1 * a1, p2, s2 * a2), e)


def test_dense_error_rejects_mixed_types(rng: np.random.Generator) -> None:
    with pytest.raises(TypeError, match="two Reflections or two Rotations"):
        dense_symmetry_error(
            Reflection([0, 0, 0], [0, 0, 1]),
            Rotation([0, 0, 0], [0, 0, 1]),
            rng.normal(size=(5, 3)),
        )


# ---------------------------------------------------------------------------- benefit


def _matching_sets(gen, device, M=3, noise=0.02):
    points = _randn(gen, 40, 3, device=device) * 0.1
    p_k, d_k = _randn(gen, M, 3, device=device) * 0.05, _randn(gen, M, 3, device=device)
    p_m = p_k + noise * _randn(gen, M, 3, device=device)
    d_m = -(d_k + noise * _randn(gen, M, 3, device=device))  # opposite signs on purpose
    return points, p_m, d_m, p_k, d_k


@pytest.mark.parametrize("benefit", [reflection_benefit, rotation_benefit])
def test_benefit_maximal_on_diagonal_and_n_over_eps_for_identical(
    benefit, gen: torch.Generator, device: str
) -> None:
    points, p_m, d_m, p_k, d_k = _matching_sets(gen, device)
    B = benefit(points, p_m, d_m, p_k, d_k)
    assert B.shape == (3, 3)
    assert torch.equal(B.argmax(dim=0).cpu(), torch.arange(3))
    assert torch.equal(B.argmax(dim=1).cpu(), torch.arange(3))
    same = benefit(points, p_k, -d_k, p_k, d_k).diagonal()
    torch.testing.assert_close(same, torch.full_like(same, 40 / BENEFIT_EPSILON))
    with pytest.raises(ValueError, match="eps"):
        benefit(points, p_m, d_m, p_k, d_k, eps=0.0)


# ---------------------------------------------------------------------------- batching, dtype


def test_batched_equals_per_sample_loop(gen: torch.Generator, device: str) -> None:
    B, N, M, K = 3, 12, 4, 2
    points = _randn(gen, B, N, 3, device=device)
    p, d, q, e = (_randn(gen, B, 3, device=device) for _ in range(4))
    pm, dm = _randn(gen, B, M, 3, device=device), _randn(gen, B, M, 3, device=device)
    pk, dk = _randn(gen, B, K, 3, device=device), _randn(gen, B, K, 3, device=device)
    angles = _randn(gen, B, device=device)
    batched = {
        "reflect": reflect_points(points, p, d),
        "rotate": rotate_points(points, p, d, angles),
        "ref_err": reflection_error(points, p, d, q, e),
        "rot_err": rotation_error(points, p, d, q, e),
        "ref_ben": reflection_benefit(points, pm, dm, pk, dk),
        "rot_ben": rotation_benefit(points, pm, dm, pk, dk),
    }
    for b in range(B):
        single = {
            "reflect": reflect_points(points[b], p[b], d[b]),
            "rotate": rotate_points(points[b], p[b], d[b], float(angles[b])),
            "ref_err": reflection_error(points[b], p[b], d[b], q[b], e[b]),
            "rot_err": rotation_error(points[b], p[b], d[b], q[b], e[b]),
            "ref_ben": reflection_benefit(points[b], pm[b], dm[b], pk[b], dk[b]),
            "rot_ben": rotation_benefit(points[b], pm[b], dm[b], pk[b], dk[b]),
        }
        for name, value in single.items():
            torch.testing.assert_close(batched[name][b], value, msg=name)


def test_float32_and_device_are_preserved(device: str) -> None:
    points = torch.rand(2, 10, 3, device=device)
    p, a = torch.rand(2, 3, device=device), torch.rand(2, 3, device=device)
    for out in (
        reflect_points(points, p, a),
        rotate_points(points, p, a, 0.3),
        rotation_error(points, p, a, p, a),
        rotation_benefit(points, p[:, None], a[:, None], p[:, None], a[:, None]),
    ):
        assert out.dtype == torch.float32 and out.device == points.device


def test_dataclass_apply_matches_torch(gen: torch.Generator) -> None:
    points, p, d = _randn(gen, 8, 3), _randn(gen, 3), _randn(gen, 3)
    np.testing.assert_allclose(
        Reflection(p, d).apply(points.numpy()), reflect_points(points, p, d).numpy()
    )
    np.testing.assert_allclose(
        Rotation(p, d).apply(points.numpy(), angle=0.7), rotate_points(points, p, d, 0.7).numpy()
    )


# ---------------------------------------------------------------------------- gradients


def test_gradcheck_float64(gen: torch.Generator, device: str) -> None:
    def leaf(*shape):
        return (_randn(gen, *shape, device=device)).requires_grad_(True)

    pts, p, d, q, e = leaf(6, 3), leaf(3), leaf(3), leaf(3), leaf(3)
    pm, dm, pk, dk = leaf(2, 3), leaf(2, 3), leaf(3, 3), leaf(3, 3)
    angle = leaf(())
    checks = {
        "reflect_points": (reflect_points, (pts, p, d)),
        "rotate_points": (rotate_points, (pts, p, d, angle)),
        "reflection_error": (reflection_error, (pts, p, d, q, e)),
        "rotation_error": (rotation_error, (pts, p, d, q, e)),
        "reflection_benefit": (reflection_benefit, (pts, pm, dm, pk, dk)),
        "rotation_benefit": (rotation_benefit, (pts, pm, dm, pk, dk)),
    }
    for name, (fn, args) in checks.items():
        assert torch.autograd.gradcheck(fn, args), name


# ---------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("make", "argument"),
    [
        (lambda: Reflection([0, 0, 0], [0, 0, 0]), "normal"),
        (lambda: Reflection([0, 0, 0], [0, np.inf, 1]), "normal"),
        (lambda: Reflection([0, np.nan, 0], [0, 0, 1]), "point"),
        (lambda: Reflection([0, 0], [0, 0, 1]), "point"),
        (lambda: Rotation([0, 0, 0], [0, 0, 0]), "axis"),
        (lambda: Rotation([0, 0, 0], [0, 0, 1], order=1), "order"),
        (lambda: Rotation([0, 0, 0], [0, 0, 1], order=-2), "order"),
        (lambda: Rotation([0, 0, 0], [0, 0, 1], order=2.5), "order"),
        (lambda: Rotation([0, 0, 0], [0, 0, 1]).apply([[1, 0, 0]]), "angle"),
        (lambda: Reflection([0, 0, 0], [0, 0, 1]).apply(np.zeros((4, 2))), "points"),
        (lambda: Reflection([0, 0, 0], [0, 0, 1]).transformed(np.eye(2), np.zeros(3)), "R"),
        (lambda: Reflection([0, 0, 0], [0, 0, 1]).transformed(np.eye(3), np.zeros(2)), "t"),
        (lambda: reflect_points(torch.zeros(3), torch.zeros(3), torch.ones(3)), "points"),
        (lambda: reflect_points(torch.zeros(5, 3), torch.zeros(2), torch.ones(3)), "plane_point"),
        (lambda: rotate_points(torch.zeros(5, 3), torch.zeros(3), torch.ones(4), 1.0), "axis"),
        (lambda: rotation_error(torch.ones(5, 3), *[torch.ones(3)] * 3, torch.ones(2)), "a_gt"),
        (lambda: reflection_error(torch.ones(5, 3), torch.ones(2), *[torch.ones(3)] * 3), "p_pred"),
        (
            lambda: reflection_benefit(
                torch.zeros(5, 3),
                torch.zeros(3),
                torch.ones(3),
                torch.zeros(1, 3),
                torch.ones(1, 3),
            ),
            "p_m",
        ),
    ],
)
def test_bad_input_raises_value_error_naming_the_argument(make, argument: str) -> None:
    with pytest.raises(ValueError, match=rf"\b{argument}\b"):
        make()


def test_symmetries_from_duck_typed_annotation() -> None:
    class Ann:
        reflection_points = np.zeros((1, 3))
        reflection_normals = np.array([[0.0, 0.0, 2.0]])
        rotation_points = np.zeros((2, 3))
        rotation_axes = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
        rotation_orders = np.array([0, 2])

    syms = symmetries_from_annotation(Ann())
    assert [type(s).__name__ for s in syms] == ["Reflection", "Rotation", "Rotation"]
    assert [getattr(s, "order", None) for s in syms] == [None, 0, 2]
    np.testing.assert_allclose(syms[0].normal, [0, 0, 1])
    assert all(s.confidence is None for s in syms)
