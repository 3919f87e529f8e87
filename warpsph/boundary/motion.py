"""Rigid-motion helpers shared by the scene validator and the model (host-side numpy, no trimesh)."""
from __future__ import annotations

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
