"""Fluid fills shaped by boundary meshes: which lattice points of a fluid block lie inside a closed mesh
(host-side numpy; trimesh through `boundary.mesh`, loaded on first use)."""
from __future__ import annotations

import numpy as np

from ..neighbors import any_within


def inside_mesh_by(mesh, points: np.ndarray, margin: float) -> np.ndarray:
    """Mask of points inside a closed mesh and farther than `margin` from its surface (the distance is
    taken to surface samples at spacing margin / 2, whose covering radius is below 0.35 margin)."""
    from . import mesh as meshes

    inside = meshes.points_inside(mesh, points)
    surface, _ = meshes.cached_surface_samples(mesh, 0.5 * margin, layers=1, inward=True, seed=0)
    return inside & ~any_within(points, surface, margin)
