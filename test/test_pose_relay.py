"""The pose relay's maths without ROS: extrinsic, slerp/lerp interpolation, stamp matching within a tolerance."""

from __future__ import annotations

import numpy as np
import pytest

from uda_ros.errors import InputError
from uda_ros.graph.pose_relay import BODY_TO_OPTICAL_XYZW, PoseRelay, extrinsic, interpolate, slerp
from uda_ros.io.image_codec import matrix_to_quaternion, quaternion_to_matrix

MS = 1_000_000


def _yaw(angle: float, t=(0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    c, s = np.cos(angle), np.sin(angle)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = t
    return T


def test_body_to_optical_rotation_is_rep_103():
    R = extrinsic([0, 0, 0], BODY_TO_OPTICAL_XYZW)[:3, :3]
    # The optical axes in body coordinates: x right = -y body, y down = -z body, z forward = +x body.
    np.testing.assert_allclose(R[:, 0], [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(R[:, 1], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(R[:, 2], [1, 0, 0], atol=1e-12)
    T = extrinsic([0.1, -0.02, 0.3], [0, 0, 0, 2.0])  # normalised
    np.testing.assert_allclose(T, [[1, 0, 0, 0.1], [0, 1, 0, -0.02], [0, 0, 1, 0.3], [0, 0, 0, 1]])
    with pytest.raises(InputError, match="translation needs 3"):
        extrinsic([0, 0], [0, 0, 0, 1])
    with pytest.raises(InputError, match="zero norm"):
        extrinsic([0, 0, 0], [0, 0, 0, 0])


def test_slerp_and_interpolate_follow_the_short_arc_at_constant_rate():
    q0, q1 = matrix_to_quaternion(_yaw(0.0)[:3, :3]), matrix_to_quaternion(_yaw(np.pi / 2)[:3, :3])
    for a in (0.0, 0.25, 0.5, 1.0):
        np.testing.assert_allclose(quaternion_to_matrix(slerp(q0, q1, a)), _yaw(a * np.pi / 2)[:3, :3], atol=1e-12)
    np.testing.assert_allclose(quaternion_to_matrix(slerp(q0, -q1, 0.5)), _yaw(np.pi / 4)[:3, :3], atol=1e-12)
    T = interpolate(0, _yaw(0.2, (0, 0, 0)), 100, _yaw(0.6, (1.0, 2.0, -1.0)), 25)
    np.testing.assert_allclose(T, _yaw(0.3, (0.25, 0.5, -0.25)), atol=1e-12)


def test_relay_interpolates_between_brackets_takes_the_nearest_at_the_ends_and_skips_beyond_the_tolerance():
    X = extrinsic([0.1, 0.0, 0.2], BODY_TO_OPTICAL_XYZW)
    relay = PoseRelay(X, tolerance_ns=20 * MS, wait_ns=100 * MS)
    body = {t * MS: _yaw(0.01 * t, (0.01 * t, 0.0, 0.0)) for t in (100, 130, 160, 300)}
    assert relay.add_stamp(95 * MS) == []  # waits for a body pose at or after it
    (m,) = relay.add_body(100 * MS, body[100 * MS])
    assert (m.stamp_ns, m.how) == (95 * MS, "nearest")  # 5 ms before the first body pose
    np.testing.assert_allclose(m.T_world_camera, body[100 * MS] @ X)
    assert relay.add_body(130 * MS, body[130 * MS]) == []
    (m,) = relay.add_stamp(110 * MS)  # both neighbours are in: settled at once, 10 and 20 ms from them
    assert m.how == "interpolated"
    np.testing.assert_allclose(m.T_world_camera, _yaw(1.1, (1.1, 0.0, 0.0)) @ X, atol=1e-12)
    assert relay.add_body(160 * MS, body[160 * MS]) == []
    (m,) = relay.add_stamp(130 * MS)
    assert m.how == "exact"
    np.testing.assert_allclose(m.T_world_camera, body[130 * MS] @ X)
    # 175 ms: 15 ms after 160, 125 ms before 300: the nearer one.
    assert relay.add_stamp(175 * MS) == []
    (m,) = relay.add_body(300 * MS, body[300 * MS])
    assert m.how == "nearest"
    np.testing.assert_allclose(m.T_world_camera, body[160 * MS] @ X)
    (m,) = relay.add_stamp(230 * MS)  # 70 ms from both
    assert m.T_world_camera is None and "70 ms away, tolerance 20 ms" in m.how
    # After the body stream stops: a stamp waits until images 100 ms newer come, then takes the end within 20 ms.
    assert relay.add_stamp(310 * MS) == []
    (m,) = relay.add_stamp(420 * MS)
    assert (m.stamp_ns, m.how) == (310 * MS, "nearest")
    (m,) = relay.flush()
    assert m.stamp_ns == 420 * MS and m.T_world_camera is None
    assert relay.add_body(250 * MS, body[300 * MS]) == []  # out of order: ignored


def test_no_body_pose_yet():
    relay = PoseRelay(np.eye(4), tolerance_ns=MS, wait_ns=0)
    relay.add_stamp(1)
    (m,) = relay.add_stamp(5)
    assert m.stamp_ns == 1 and m.T_world_camera is None and m.how == "no body pose received yet"
