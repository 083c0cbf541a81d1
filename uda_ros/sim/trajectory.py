"""Handheld scanning trajectories: a loop through the room with look-arounds, ScanNet-like.

The operator walks a closed, wobbly loop around the room centre (1.1-1.4 m from the walls, pushed
away from tall furniture), at ~0.3 m/s with smooth speed changes, holding the camera at 1.2-1.7 m.
The view mostly faces outward (and a little ahead) to walls and furniture with slow yaw sweeps, tilted down (pitch
-5..-50 deg); a few look-arounds per half minute turn it across the room. A scan longer than one
loop revisits the room. Sequence k walks another loop (other offset, radius, direction, phase,
height) in the same room. Poses are T_world_camera in the optical convention (x right, y down,
z forward), world z up.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from uda_ros.sim.config import SimConfig
from uda_ros.sim.rooms import Room

_WORLD_UP = np.array([0.0, 0.0, 1.0])


def look_rotation(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """(N, 3, 3) camera-to-world rotations; yaw about world z from +x, pitch up positive."""
    f = np.stack([np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), np.sin(pitch)], axis=1)
    right = np.cross(f, _WORLD_UP)
    right /= np.linalg.norm(right, axis=1, keepdims=True)
    down = np.cross(f, right)
    c, s = np.cos(roll)[:, None], np.sin(roll)[:, None]
    right, down = c * right + s * down, -s * right + c * down
    return np.stack([right, down, f], axis=2)


def _smooth_circular(x: np.ndarray, k: int) -> np.ndarray:
    kernel = np.ones(k) / k
    pad = np.concatenate([x[-k:], x, x[:k]])
    return np.convolve(pad, kernel, mode="same")[k:-k]


def camera_path(room: Room, cfg: SimConfig, rng: np.random.Generator,
                clearance: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    """True camera poses (frames, 4, 4). clearance(points (N, 3)) -> distance to the nearest surface."""
    W, D = room.width, room.depth
    n = cfg.frames
    t = np.arange(n) * cfg.frame_period_s
    direction = 1.0 if cfg.sequence % 2 == 0 else -1.0
    height = float(np.clip(rng.uniform(1.3, 1.55), 1.2, 1.7))

    # Loop, densely sampled; pushed toward the centre where it comes close to furniture.
    centre = np.array([W / 2 + rng.uniform(-0.12, 0.12) * W, D / 2 + rng.uniform(-0.12, 0.12) * D])
    ax = max(0.3, min(centre[0], W - centre[0]) - rng.uniform(1.1, 1.4))
    ay = max(0.3, min(centre[1], D - centre[1]) - rng.uniform(1.1, 1.4))
    theta = np.linspace(0.0, 2 * np.pi, 720, endpoint=False)
    wobble = 1.0 + 0.12 * np.sin(2 * theta + rng.uniform(0, 2 * np.pi)) + 0.07 * np.sin(3 * theta + rng.uniform(0, 6))
    loop = centre + np.stack([ax * np.cos(theta), ay * np.sin(theta)], axis=1) * wobble[:, None]
    for _ in range(12):
        pts = np.concatenate([loop, np.full((len(loop), 1), height)], axis=1)
        low = np.concatenate([loop, np.full((len(loop), 1), max(0.9, height - 0.45))], axis=1)
        free = np.minimum(clearance(pts), clearance(low))
        tight = free < 0.5
        if not tight.any():
            break
        to_centre = centre - loop
        dist = np.linalg.norm(to_centre, axis=1, keepdims=True)
        loop = np.where(tight[:, None] & (dist > 0.15), loop + to_centre / np.maximum(dist, 1e-6) * 0.08, loop)
    loop = np.stack([_smooth_circular(loop[:, 0], 31), _smooth_circular(loop[:, 1], 31)], axis=1)
    seg = np.linalg.norm(np.diff(np.concatenate([loop, loop[:1]]), axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    perimeter = arc[-1]

    # Speed varies smoothly around the mean; arc position integrates it.
    speed = cfg.walk_speed_mps * (1.0 + 0.3 * np.sin(2 * np.pi * t / rng.uniform(6, 10) + rng.uniform(0, 6)))
    s = (rng.uniform(0, perimeter) + direction * np.concatenate([[0.0], np.cumsum(speed[:-1])]) * cfg.frame_period_s)
    s = np.mod(s, perimeter)
    closed = np.concatenate([loop, loop[:1]])
    xy = np.stack([np.interp(s, arc, closed[:, 0]), np.interp(s, arc, closed[:, 1])], axis=1)

    # Hand shake: a few mm, smooth.
    def wiggle(amp: float, periods=(1.3, 2.9, 5.1)) -> np.ndarray:
        out = np.zeros(n)
        for p in periods:
            out += np.sin(2 * np.pi * t / (p * rng.uniform(0.8, 1.2)) + rng.uniform(0, 2 * np.pi))
        return out * amp / len(periods)

    z = np.clip(height + 0.12 * np.sin(2 * np.pi * t / rng.uniform(12, 20) + rng.uniform(0, 6)) + wiggle(0.01),
                1.2, 1.7)
    xy = xy + np.stack([wiggle(0.008), wiggle(0.008)], axis=1)

    outward = np.unwrap(np.arctan2(xy[:, 1] - centre[1], xy[:, 0] - centre[0]))
    # Facing outward and a little ahead (diagonally along the walls), sweeping slowly; in small
    # rooms, where the walls are close, more along the walk (across the room's corners).
    margin = min(centre[0] - ax, W - centre[0] - ax, centre[1] - ay, D - centre[1] - ay)
    small = float(np.clip((1.3 - margin) / 0.5, 0.0, 1.0))
    ahead = np.deg2rad(30 + 50 * small)
    yaw = outward + direction * ahead + np.deg2rad(45) * np.sin(2 * np.pi * t / rng.uniform(9, 13) + rng.uniform(0, 6))
    yaw += np.deg2rad(12) * np.sin(2 * np.pi * t / rng.uniform(3.5, 5) + rng.uniform(0, 6))
    # Look-arounds: a turn of 90-160 deg (either way) lasting a few seconds, every ~12 s.
    duration = n * cfg.frame_period_s
    for tc in np.arange(rng.uniform(3, 9), duration, rng.uniform(10, 14)):
        amp = np.deg2rad(rng.uniform(90, 160)) * (1 if rng.random() < 0.5 else -1)
        yaw += amp * np.exp(-0.5 * ((t - tc) / rng.uniform(1.2, 1.8)) ** 2)
    pitch = np.deg2rad(-25 - 8 * small + 12 * np.sin(2 * np.pi * t / rng.uniform(7, 11) + rng.uniform(0, 6))
                       + 5 * np.sin(2 * np.pi * t / rng.uniform(2.5, 4) + rng.uniform(0, 6)))
    pitch = np.clip(pitch, np.deg2rad(-50), np.deg2rad(-5))
    roll = np.deg2rad(2.5) * np.sin(2 * np.pi * t / rng.uniform(5, 9) + rng.uniform(0, 6)) + np.deg2rad(wiggle(0.4))

    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, :3, :3] = look_rotation(yaw, pitch, roll)
    poses[:, :3, 3] = np.concatenate([xy, z[:, None]], axis=1)
    return poses


def _axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rodrigues: (N, 3) unit axes, (N,) angles -> (N, 3, 3)."""
    k = axis
    kx = np.zeros((len(k), 3, 3))
    kx[:, 0, 1], kx[:, 0, 2], kx[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    kx -= kx.transpose(0, 2, 1)
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * kx + (1 - c) * kx @ kx


def published_poses(poses: np.ndarray, cfg: SimConfig, rng: np.random.Generator) -> list[np.ndarray | None]:
    """The poses a tracker would publish: true poses with Gaussian noise, some frames without one."""
    n = len(poses)
    out = poses.copy()
    if cfg.pose_noise_m > 0:
        out[:, :3, 3] += rng.normal(0.0, cfg.pose_noise_m, (n, 3))
    if cfg.pose_noise_deg > 0:
        axis = rng.normal(size=(n, 3))
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        angle = np.deg2rad(rng.normal(0.0, cfg.pose_noise_deg, n))
        out[:, :3, :3] = _axis_angle(axis, angle) @ out[:, :3, :3]
    dropped = np.zeros(n, dtype=bool)
    dropped[rng.permutation(n)[: round(cfg.pose_dropout * n)]] = True
    return [None if d else T for d, T in zip(dropped, out, strict=True)]
