"""Rigid boundary motion on the host (numpy, no Warp, no trimesh): rotation helpers shared by the scene
validator and the model, `BoundaryGroup` (one wall's particles, its pose and transform at time t) and
obstacle keyframes. The kernel that moves the particles: `boundary/motion_kernel.py`."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# primitive obstacle shapes and the dimensions each takes (scene keys); the mesh builder uses the same table
PRIMITIVES = {"box": ("size",), "sphere": ("radius",), "cylinder": ("radius", "height"),
              "capsule": ("radius", "height"), "torus": ("major_radius", "minor_radius")}


def rotation_matrix(rotvec) -> np.ndarray:
    """3x3 rotation matrix of a rotation vector (axis * angle [rad]), Rodrigues."""
    rotvec = np.asarray(rotvec, dtype=np.float64)
    angle = float(np.linalg.norm(rotvec))
    if angle == 0.0:
        return np.eye(3)
    k = rotvec / angle
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def rotation_vector(R: np.ndarray) -> np.ndarray:
    """Rotation vector (axis * angle [rad], angle in [0, pi]) of a 3x3 rotation matrix."""
    angle = float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))
    if angle < 1e-12:
        return np.zeros(3)
    if np.pi - angle < 1e-6:  # half turn: R = 2 k k^T - I, axis from the column with the largest diagonal
        kk = 0.5 * (R + np.eye(3))
        j = int(np.argmax(np.diag(kk)))
        axis = kk[:, j] / np.sqrt(kk[j, j])
        return axis * angle
    axis = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / (2.0 * np.sin(angle))
    return axis * angle


def axis_angle_matrix(axis, angle_deg: float) -> np.ndarray:
    """3x3 right-handed rotation by angle_deg [deg] about axis (any non-zero length)."""
    axis = np.asarray(axis, dtype=np.float64)
    if angle_deg == 0:
        return np.eye(3)
    return rotation_matrix(axis / np.linalg.norm(axis) * np.radians(angle_deg))


def obstacle_keyframes(ob) -> tuple:
    """An obstacle's keyframes as (time, offset, rotation matrix) relative to its t = 0 pose."""
    out = []
    for key in getattr(ob, "keyframes", ()) or ():
        rot = axis_angle_matrix(key["rotate_axis"], key["rotate_angle"])
        out.append((float(key["time"]), np.asarray(key["translate"], dtype=np.float64), rot))
    return tuple(out)


@dataclass
class BoundaryGroup:
    """The boundary particles of one wall: a slice [start, stop) of the model's boundary arrays."""

    name: str
    start: int
    stop: int
    lo: tuple
    hi: tuple
    inside: bool
    faces: tuple
    velocity: tuple
    slip: str
    mesh: object = None  # obstacles: the trimesh in world coordinates at t = 0 (written to USD as a Mesh)
    linear_velocity: tuple = (0.0, 0.0, 0.0)
    angular_velocity: tuple = (0.0, 0.0, 0.0)
    pivot: tuple = (0.0, 0.0, 0.0)

    keyframes: tuple = ()  # ((time [s], offset (3,) [m], rotation (3, 3)), ...) relative to the t = 0 pose
    layers: int = 1  # box walls: boundary particle layers (where the wall is exported: lattice.exported_wall_shift)

    @property
    def moving(self) -> bool:
        return bool(self.keyframes) or any(self.linear_velocity) or any(self.angular_velocity)

    def pose(self, t: float):
        """Rigid motion at t [s] from the t = 0 pose: (R (3, 3), pivot position c(t) (3,), pivot velocity
        v (3,), angular velocity omega (3,)), so x(t) = c(t) + R (x0 - c0) and xdot = v + omega x (x - c(t)).
        Keyframes: offsets interpolated linearly and rotations by slerp between keys (constant v and
        omega per segment), held before the first and after the last key."""
        c0 = np.asarray(self.pivot, dtype=np.float64)
        if not self.keyframes:
            w = np.asarray(self.angular_velocity, dtype=np.float64)
            v = np.asarray(self.linear_velocity, dtype=np.float64)
            return rotation_matrix(w * t), c0 + v * t, v, w
        keys = self.keyframes
        if t <= keys[0][0]:
            return keys[0][2], c0 + keys[0][1], np.zeros(3), np.zeros(3)
        if t >= keys[-1][0]:
            return keys[-1][2], c0 + keys[-1][1], np.zeros(3), np.zeros(3)
        k = max(i for i in range(len(keys) - 1) if keys[i][0] <= t)
        (t0, d0, R0), (t1, d1, R1) = keys[k], keys[k + 1]
        span = t1 - t0
        rel = rotation_vector(R1 @ R0.T)  # world-frame rotation from key k to key k + 1
        s_ = (t - t0) / span
        return rotation_matrix(rel * s_) @ R0, c0 + d0 + (d1 - d0) * s_, (d1 - d0) / span, rel / span

    def transform(self, t: float) -> np.ndarray:
        """4x4 rigid motion (column vectors) from the t = 0 pose to the pose at t [s]."""
        R, c, _, _ = self.pose(t)
        M = np.eye(4)
        M[:3, :3] = R
        M[:3, 3] = c - R @ np.asarray(self.pivot, dtype=np.float64)
        return M
