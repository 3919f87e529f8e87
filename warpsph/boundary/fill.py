"""Fluid fills shaped by boundary meshes: which lattice points of a fluid block lie inside a closed mesh,
and which ones the obstacles leave free (host-side numpy; trimesh through `boundary.mesh`, loaded on
first use)."""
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


def outside_obstacles(points: np.ndarray, obstacles, samples: list, radius: float, scene_path=None) -> np.ndarray:
    """Mask of fluid lattice points [m] (n, 3) that the obstacles leave free: outside a closed solid
    obstacle (inside a closed container), and at least 2r from every obstacle's boundary samples
    (`samples`: one (k, 3) array per obstacle). Raises SceneError when an obstacle leaves no point."""
    from ..errors import SceneError
    from . import mesh as meshes

    # a fluid particle rests about 2.2 r from Akinci-weighted boundary samples (the lattice walls' rest
    # distance, `wall_offset`); one spacing r from them it would start 50 % compressed, so lattice
    # points closer than 2r to the samples are left out
    margin = 2.0 * radius
    keep = np.ones(len(points), dtype=bool)
    for i, (ob, obstacle_samples) in enumerate(zip(obstacles, samples)):
        if ob.mesh.is_watertight:
            inside = meshes.points_inside(ob.mesh, points)
            keep &= inside if ob.inside else ~inside
        keep &= ~any_within(points, obstacle_samples, margin)
        if not keep.any():
            raise SceneError(scene_path, f"obstacles[{i}]", f"obstacle {ob.name!r} swallows the whole fluid: "
                             f"no fluid particle is left outside it")
    return keep
