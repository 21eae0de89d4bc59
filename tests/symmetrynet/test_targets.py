"""symmetrynet.targets: the training targets and the symmetry centre of the GT symmetries."""

from __future__ import annotations

import pytest
import torch

from symmetrynet.targets import build_targets, order_class, symmetry_centre


def test_targets_are_consistent(symnet_batch):
    batch = symnet_batch
    t = build_targets(batch.points, batch, 10)
    valid = t.ref_valid
    # the foot is halfway to the counterpart, and both lie on / mirror about the GT plane
    torch.testing.assert_close(2 * t.ref_foot[valid], t.ref_counterpart[valid], atol=1e-6, rtol=0)
    axis_ok = t.rot_valid
    along = (t.rot_foot[axis_ok] * t.rot_axis[axis_ok][:, None]).sum(-1)
    assert along.abs().max() < 1e-6  # foot offsets are perpendicular to the axis
    assert set(t.type.tolist()) <= {0, 1, 2, 3}


def test_order_classes_are_continuous_then_order_minus_one_clamped():
    orders = torch.tensor([[0, 2, 3], [10, 12, -1]])
    assert order_class(orders, 10).tolist() == [[0, 1, 2], [9, 9, 0]]


def _batch_of(ref: list, rot: list, t=(0.0, 0.0, 0.8)) -> dict:
    """A one-sample batch's GT symmetries: ref = [(point, normal)], rot = [(point, axis)]."""

    def padded(items, k):
        p, d = torch.zeros(1, k, 3), torch.zeros(1, k, 3)
        for i, (a, b) in enumerate(items):
            p[0, i], d[0, i] = torch.tensor(a), torch.tensor(b)
        return p, d, torch.arange(k)[None] < len(items)

    rp, rn, rv = padded(ref, 3)
    ap, aa, av = padded(rot, 1)
    return {"ref_point": rp, "ref_normal": rn, "ref_valid": rv, "rot_point": ap,
            "rot_axis": aa, "rot_valid": av, "t": torch.tensor([t])}  # fmt: skip


def _centre(b: dict) -> torch.Tensor:
    keys = ("ref_point", "ref_normal", "ref_valid", "rot_point", "rot_axis", "rot_valid", "t")
    return symmetry_centre(*(b[k] for k in keys))[0]


C = [0.01, -0.02, 0.7]


@pytest.mark.parametrize(
    ("ref", "rot", "t", "expected", "atol"),
    [
        ([(C, [1, 0, 0]), (C, [0, 1, 0]), (C, [0, 0, 1])], [], (0.0, 0.0, 0.8), C, 5e-5),
        ([(C, [0, 0, 1])], [(C, [0, 0, 1])], (0.0, 0.0, 0.8), C, 5e-5),  # plane across axis
        ([(C, [1, 0, 0])], [], (0.05, 0.0, 0.8), [0.01, 0.0, 0.8], 1e-4),  # origin's foot
        ([], [], (0.05, 0.0, 0.8), [0.05, 0.0, 0.8], 1e-6),  # no symmetry: the origin
    ],
    ids=["three_planes", "plane_and_axis", "one_plane", "none"],
)
def test_symmetry_centre_is_where_the_symmetries_meet(ref, rot, t, expected, atol):
    got = _centre(_batch_of(ref, rot, t=t))
    torch.testing.assert_close(got, torch.tensor(expected), atol=atol, rtol=0)
