"""Camera poses from a robot's body poses, with no ROS: the fixed extrinsic and the stamp matching of the pose relay.

Robots publish odometry or SLAM poses of a body frame (base_link, the camera's body frame) at their
own rate; the graph wants T_world_camera of the colour camera's optical frame with exactly each
image's stamp. For an image stamp t the relay takes the body poses just before and after t:

- both within `tolerance_ns` of t: the pose interpolated between them (translation linearly,
  rotation by slerp);
- otherwise the nearer one, when within `tolerance_ns` (the ends of the body stream, or a gap);
- otherwise none, and the frame goes unposed (the graph segments it, never maps it).

and multiplies by the fixed T_body_camera_optical. REP-103: the body frame is x forward, y left,
z up; the optical frame x right, y down, z forward.
"""

from __future__ import annotations

import bisect
from collections import deque
from dataclasses import dataclass

import numpy as np

from uda_ros.errors import InputError
from uda_ros.io.image_codec import matrix_to_quaternion, quaternion_to_matrix

#: Rotation body (x forward, y left, z up) -> optical (x right, y down, z forward), as quaternion xyzw:
#: what a camera driver's camera_link -> camera_color_optical_frame transform holds.
BODY_TO_OPTICAL_XYZW = (-0.5, 0.5, -0.5, 0.5)


def extrinsic(translation: list[float], rotation_xyzw: list[float]) -> np.ndarray:
    """T_body_camera_optical from a translation (m) and a unit quaternion xyzw (normalised here)."""
    t, q = np.asarray(translation, dtype=np.float64), np.asarray(rotation_xyzw, dtype=np.float64)
    if t.shape != (3,) or q.shape != (4,) or not (np.all(np.isfinite(t)) and np.all(np.isfinite(q))):
        raise InputError(f"extrinsic: translation needs 3 finite values and rotation 4 (x, y, z, w), got "
                         f"{list(translation)} and {list(rotation_xyzw)}")
    if np.linalg.norm(q) < 1e-9:
        raise InputError(f"extrinsic: rotation {list(rotation_xyzw)} is not a quaternion (zero norm)")
    T = np.eye(4)
    T[:3, :3] = quaternion_to_matrix(q)
    T[:3, 3] = t
    return T


def slerp(q0: np.ndarray, q1: np.ndarray, a: float) -> np.ndarray:
    """Spherical interpolation of unit quaternions (xyzw) along the shorter arc; a in [0, 1]."""
    q0, q1 = q0 / np.linalg.norm(q0), q1 / np.linalg.norm(q1)
    dot = float(np.dot(q0, q1))
    if dot < 0.0:  # q and -q are one rotation: take the short way round
        q1, dot = -q1, -dot
    if dot > 0.9995:  # nearly equal: the lerp is exact to float precision and avoids dividing by sin(~0)
        q = q0 + a * (q1 - q0)
        return q / np.linalg.norm(q)
    theta = np.arccos(dot)
    return (np.sin((1.0 - a) * theta) * q0 + np.sin(a * theta) * q1) / np.sin(theta)


def interpolate(t0: int, T0: np.ndarray, t1: int, T1: np.ndarray, t: int) -> np.ndarray:  # noqa: N803
    """The rigid transform at stamp t between (t0, T0) and (t1, T1): lerp of the translation, slerp of the rotation."""
    if t1 == t0:
        return T0.copy()
    a = (t - t0) / (t1 - t0)
    T = np.eye(4)
    T[:3, :3] = quaternion_to_matrix(slerp(matrix_to_quaternion(T0[:3, :3]), matrix_to_quaternion(T1[:3, :3]), a))
    T[:3, 3] = (1.0 - a) * T0[:3, 3] + a * T1[:3, 3]
    return T


@dataclass
class Match:
    stamp_ns: int
    T_world_camera: np.ndarray | None  # None: no body pose within the tolerance
    how: str  # "interpolated", "nearest" or the reason there is none


class PoseRelay:
    """Body poses in, camera poses at the image stamps out.

    A stamp waits until a body pose at or after it has arrived (then both neighbours are known) or
    until an image stamp more than `wait_ns` newer has come (the body stream stopped or lags). The
    newest `history` body poses are kept.
    """

    def __init__(self, T_body_camera: np.ndarray, tolerance_ns: int, *, wait_ns: int = 1_000_000_000,  # noqa: N803
                 history: int = 2000) -> None:
        if tolerance_ns < 0 or wait_ns < 0:
            raise InputError(f"tolerance and wait must be >= 0, got {tolerance_ns} ns and {wait_ns} ns")
        self.T_body_camera = T_body_camera
        self.tolerance, self.wait = int(tolerance_ns), int(wait_ns)
        self._times: deque[int] = deque(maxlen=history)
        self._poses: deque[np.ndarray] = deque(maxlen=history)
        self._pending: list[int] = []  # image stamps, sorted

    def add_body(self, stamp_ns: int, T_world_body: np.ndarray) -> list[Match]:  # noqa: N803
        """A body pose (in stamp order; an older or repeated one is ignored); the stamps it settles."""
        if self._times and stamp_ns <= self._times[-1]:
            return []
        self._times.append(int(stamp_ns))
        self._poses.append(np.asarray(T_world_body, dtype=np.float64))
        return self._settle()

    def add_stamp(self, stamp_ns: int) -> list[Match]:
        """An image stamp to pose; the stamps now settled (this one or earlier ones)."""
        bisect.insort(self._pending, int(stamp_ns))
        return self._settle()

    def flush(self) -> list[Match]:
        """Every waiting stamp, with what is known now (at shutdown)."""
        out = [self._match(s) for s in self._pending]
        self._pending.clear()
        return out

    def _settle(self) -> list[Match]:
        latest_body = self._times[-1] if self._times else None
        latest_stamp = self._pending[-1] if self._pending else None
        out = []
        while self._pending:
            s = self._pending[0]
            if not ((latest_body is not None and latest_body >= s) or latest_stamp - s > self.wait):
                break
            out.append(self._match(self._pending.pop(0)))
        return out

    def _match(self, t: int) -> Match:
        times = list(self._times)
        i = bisect.bisect_left(times, t)
        before = i - 1 if i > 0 else None
        after = i if i < len(times) else None
        if after is not None and times[after] == t:
            return Match(t, self._poses[after] @ self.T_body_camera, "exact")
        near = [j for j in (before, after) if j is not None and abs(times[j] - t) <= self.tolerance]
        if len(near) == 2:
            T = interpolate(times[before], self._poses[before], times[after], self._poses[after], t)
            return Match(t, T @ self.T_body_camera, "interpolated")
        if near:
            return Match(t, self._poses[near[0]] @ self.T_body_camera, "nearest")
        if not times:
            return Match(t, None, "no body pose received yet")
        gap = min(abs(times[j] - t) for j in (before, after) if j is not None)
        return Match(t, None, f"nearest body pose {gap / 1e6:.0f} ms away, tolerance {self.tolerance / 1e6:.0f} ms")
