import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from motion import quaternion as quat

rng = np.random.default_rng(0)


def random_quats(n):
    return Rotation.random(n, random_state=1).as_quat(scalar_first=True)


def test_multiply_and_rotate_match_scipy():
    a, b = random_quats(50), random_quats(50)[::-1]
    v = rng.normal(size=(50, 3))
    ab = Rotation.from_quat(a, scalar_first=True) * Rotation.from_quat(b, scalar_first=True)
    np.testing.assert_allclose(quat.canonical(quat.multiply(a, b)), quat.canonical(ab.as_quat(scalar_first=True)), atol=1e-12)
    np.testing.assert_allclose(quat.rotate(a, v), Rotation.from_quat(a, scalar_first=True).apply(v), atol=1e-12)
    comp = quat.multiply_components(tuple(a.T), tuple(b.T))
    np.testing.assert_allclose(np.stack(comp, -1), quat.multiply(a, b), atol=1e-15)
    np.testing.assert_allclose(np.stack(quat.rotate_components(tuple(a.T), tuple(v.T)), -1), quat.rotate(a, v), atol=1e-12)


@pytest.mark.parametrize("order", ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX", "ZYZ"])
def test_from_euler_is_intrinsic_in_listed_order(order):
    angles = rng.uniform(-180, 180, size=(40, 3))
    expected = Rotation.from_euler(order, angles, degrees=True).as_quat(scalar_first=True)
    got = quat.from_euler(angles, order)
    np.testing.assert_allclose(quat.canonical(got), quat.canonical(expected), atol=1e-12)
    back = quat.from_euler(quat.to_euler(got, order), order)
    np.testing.assert_allclose(quat.canonical(back), quat.canonical(got), atol=1e-12)


def test_from_euler_partial_orders():
    a = rng.uniform(-90, 90, size=(10, 2))
    expected = (Rotation.from_euler("Z", a[:, :1], degrees=True) * Rotation.from_euler("X", a[:, 1:], degrees=True))
    np.testing.assert_allclose(quat.canonical(quat.from_euler(a, "ZX")),
                               quat.canonical(expected.as_quat(scalar_first=True)), atol=1e-12)
    assert np.array_equal(quat.from_euler(np.zeros((3, 0)), ""), np.tile(quat.IDENTITY, (3, 1)))


def test_slerp_matches_scipy_and_is_exact_at_ends():
    q = random_quats(2)
    t = np.linspace(0, 1, 11)
    expected = Slerp([0, 1], Rotation.from_quat(q, scalar_first=True))(t).as_quat(scalar_first=True)
    got = quat.slerp(np.broadcast_to(q[0], (11, 4)), np.broadcast_to(q[1], (11, 4)), t)
    np.testing.assert_allclose(quat.canonical(got), quat.canonical(expected), atol=1e-12)
    assert np.array_equal(got[0], q[0]) and np.array_equal(got[-1], q[1])


def test_reflect_is_conjugation_by_a_mirror():
    q = random_quats(20)
    for axis in range(3):
        m = np.eye(3)
        m[axis, axis] = -1
        expected = m @ Rotation.from_quat(q, scalar_first=True).as_matrix() @ m
        got = Rotation.from_quat(quat.reflect(q, axis), scalar_first=True).as_matrix()
        np.testing.assert_allclose(got, expected, atol=1e-12)
