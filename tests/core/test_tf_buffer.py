"""glamr_core.tf_buffer: chains, interpolation in time, static links, clear errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from glamr_core.tf_buffer import (
    TfBuffer,
    TfLookupError,
    invert,
    make_T,
    matrix_to_quat,
    quat_to_matrix,
    slerp,
)

S = 1_000_000_000


def rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def T_of(R: np.ndarray, t: list[float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def test_quaternion_round_trip_and_slerp_midpoint() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        R = quat_to_matrix(q)
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.allclose(quat_to_matrix(matrix_to_quat(R)), R, atol=1e-12)
    q0, q1 = matrix_to_quat(rz(0.0)), matrix_to_quat(rz(1.0))
    assert np.allclose(quat_to_matrix(slerp(q0, q1, 0.25)), rz(0.25), atol=1e-12)
    # the shorter arc even when the quaternions have opposite signs
    assert np.allclose(quat_to_matrix(slerp(q0, -q1, 0.5)), rz(0.5), atol=1e-12)


def test_chain_through_several_frames_with_static_links() -> None:
    buf = TfBuffer()
    T_ob = [T_of(rz(0.1 * k), [k, 0.5 * k, 0]) for k in range(3)]
    for k, T in enumerate(T_ob):
        buf.set_matrix("odom", "base_link", k * S, T)
    T_bh = T_of(rz(0.3), [0.1, 0, 1.2])
    T_hc = T_of(np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0.0]]), [0.05, 0, 0])
    buf.set_matrix("base_link", "head", 0, T_bh, static=True)
    buf.set_matrix("head", "camera_optical", 0, T_hc, static=True)
    got = buf.lookup("odom", "camera_optical", 2 * S)
    assert np.allclose(got, T_ob[2] @ T_bh @ T_hc, atol=1e-12)
    # the inverse direction, and a lookup between two siblings' branches
    assert np.allclose(buf.lookup("camera_optical", "odom", 2 * S), invert(got), atol=1e-12)
    buf.set_matrix("base_link", "lidar", 0, T_of(np.eye(3), [0.2, 0, 0.3]), static=True)
    assert np.allclose(
        buf.lookup("lidar", "camera_optical", 1 * S),
        invert(T_of(np.eye(3), [0.2, 0, 0.3])) @ T_bh @ T_hc, atol=1e-12,
    )  # fmt: skip
    # static-only chains are valid at any time, even before every dynamic sample
    assert np.allclose(buf.lookup("base_link", "camera_optical", -5 * S), T_bh @ T_hc)
    assert buf.latest_common_stamp("odom", "camera_optical") == 2 * S


def test_interpolation_in_time_slerps_rotation_and_lerps_translation() -> None:
    buf = TfBuffer()
    buf.set_matrix("odom", "base_link", 0, T_of(rz(0.0), [0, 0, 0]))
    buf.set_matrix("odom", "base_link", S, T_of(rz(1.0), [2, 4, 0]))
    mid = buf.lookup("odom", "base_link", S // 4)
    assert np.allclose(mid[:3, :3], rz(0.25), atol=1e-9)
    assert np.allclose(mid[:3, 3], [0.5, 1.0, 0.0], atol=1e-9)
    # out-of-order insertion is sorted; latest = None
    buf.set_matrix("odom", "base_link", S // 2, T_of(rz(2.0), [9, 9, 9]))
    assert np.allclose(buf.lookup("odom", "base_link", S // 2)[:3, 3], [9, 9, 9])
    assert np.allclose(buf.lookup("odom", "base_link", None)[:3, 3], [2, 4, 0])


def test_lookup_errors_say_why() -> None:
    buf = TfBuffer()
    buf.set_matrix("odom", "base_link", S, np.eye(4))
    buf.set_matrix("odom", "base_link", 2 * S, np.eye(4))
    buf.set_matrix("map", "other", 0, np.eye(4), static=True)
    with pytest.raises(TfLookupError, match="does not exist"):
        buf.lookup("odom", "camera", S)
    with pytest.raises(TfLookupError, match="not connected"):
        buf.lookup("odom", "other", S)
    with pytest.raises(TfLookupError, match="outside the buffered range"):
        buf.lookup("odom", "base_link", 3 * S)
    with pytest.raises(TfLookupError, match="outside the buffered range"):
        buf.lookup("base_link", "odom", 0)
    assert not buf.can_lookup("odom", "base_link", 0)
    assert buf.can_lookup("odom", "base_link", S + 1)


def test_history_is_pruned_and_a_new_parent_replaces_the_link() -> None:
    buf = TfBuffer(cache_s=1.0)
    for k in range(30):
        buf.set_matrix("odom", "base_link", k * S // 10, make_T([k, 0, 0], [0, 0, 0, 1]))
    assert not buf.can_lookup("odom", "base_link", 0)  # older than 1 s behind the newest
    assert buf.can_lookup("odom", "base_link", 2 * S)
    buf.set_matrix("map", "base_link", 0, np.eye(4), static=True)
    assert buf.can_lookup("map", "base_link", 123)
    assert not buf.can_lookup("odom", "base_link", 2 * S)
