"""Boundary particles for box walls: lattice shells aligned with the fluid lattice.

A container (inside = True) gets `layers` lattice layers just outside its inner box; a solid box
(inside = False) gets `layers` layers just inside its surface. The first layer sits `offset` from the
surface: `wall_offset` picks it so that a fluid lattice whose first layer is half a spacing from the
surface is at rest density with Akinci volumes (Akinci volumes over-weigh a lattice wall a little,
so the fluid's rest distance from it is about 2.2 r rather than the lattice's 2 r).
"""
from __future__ import annotations

import math

import numpy as np

FACE_ORDER = ("-x", "+x", "-y", "+y", "-z", "+z")


def wall_offset(spacing: float, layers: int, dimension: int) -> float:
    """Distance [m] of the first boundary layer from the wall surface such that a fluid particle half
    a spacing inside the surface, in a resting fluid lattice, has rest density (bisection on the
    lattice sums of the cubic spline, h = 2 spacing, Akinci volumes of the wall lattice)."""
    from ..sph import cubic_w_numpy, lattice_kernel_sum

    h = 2.0 * spacing
    mass_per_rho = 1.0 / lattice_kernel_sum(spacing, h, dimension)
    k = np.arange(-4, 5) * spacing
    plane = np.stack([g.ravel() for g in np.meshgrid(*([k] * (dimension - 1)), indexing="ij")], axis=1)
    wall = np.concatenate([np.insert(plane, 0, -l * spacing, axis=1) for l in range(layers)])
    vb = 1.0 / cubic_w_numpy(np.linalg.norm(wall, axis=1), h, dimension).sum()
    fluid_rows = np.concatenate([np.insert(plane, 0, l * spacing, axis=1) for l in range(4)])

    def excess(distance):
        wall_part = vb * cubic_w_numpy(np.linalg.norm(wall + [[-distance] + [0] * (dimension - 1)], axis=1), h, dimension).sum()
        fluid_part = mass_per_rho * cubic_w_numpy(np.linalg.norm(fluid_rows, axis=1), h, dimension).sum()
        return wall_part + fluid_part - 1.0

    lo, hi = 0.75 * spacing, 1.9 * spacing  # excess(lo) > 0 > excess(hi)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if excess(mid) > 0 else (lo, mid)
    return 0.5 * (lo + hi) - 0.5 * spacing


REST_LAYER_DISTANCE = 1.6
"""Settled distance, in particle radii r, of resting fluid particle centres from the first boundary
layer of a box wall: the lower envelope of the measurements in docs/surfaces.md (1.65 to 1.89 r in 3D
tanks with 1 or 2 layers, 1.88 to 1.93 r in the 2D hydrostatic tank)."""


def exported_wall_shift(spacing: float, layers: int, dimension: int) -> float:
    """How far [m] beyond a box wall's surface (away from the fluid) the wall is exported: the plane that
    resting fluid spheres of radius r = spacing / 2 touch, (REST_LAYER_DISTANCE - 1) r from the first
    boundary layer towards the fluid (that layer sits `wall_offset` beyond the surface)."""
    return wall_offset(spacing, layers, dimension) - (REST_LAYER_DISTANCE - 1.0) * 0.5 * spacing


def exported_box(lo, hi, faces, *, inside: bool, shift: float, dimension: int):
    """The box [lo, hi] with each listed face moved `shift` [m] away from the fluid: out of a container
    (inside), into a solid box (never past its centre); (lo, hi) as lists of 3 floats."""
    lo, hi = [float(v) for v in lo], [float(v) for v in hi]
    sign = 1.0 if inside else -1.0
    for a in range(dimension):
        half = 0.5 * (hi[a] - lo[a])
        step = sign * (shift if inside else min(shift, half))
        if f"-{'xyz'[a]}" in faces:
            lo[a] -= step
        if f"+{'xyz'[a]}" in faces:
            hi[a] += step
    return lo, hi


def _axis_points(lo: float, hi: float, spacing: float, layers: int) -> np.ndarray:
    """Cell-centred lattice coordinates covering [lo, hi] extended by `layers` cells on both sides."""
    n = max(1, int(round((hi - lo) / spacing)))
    s = (hi - lo) / n
    k = np.arange(-layers, n + layers)
    return lo + s * (k + 0.5)


def _axis_beyond(coords: np.ndarray, lo: float, hi: float, depth: float, inside: bool):
    """Per axis: masks of the lattice coordinates beyond the low and the high face (outside the box
    for a container, within `depth` of a face for a solid box)."""
    if inside:
        return coords < lo, coords > hi
    return coords < lo + depth, coords > hi - depth


def _shell_grid(coords: list, beyond: list) -> np.ndarray:
    """Points (k, d) of the lattice coords[0] x coords[1] x ... that are beyond a face on some axis, in
    the lattice's C (meshgrid "ij") order: the shell only, never the box's volume."""
    sizes = tuple(len(c) for c in coords)
    parts = []
    for a, (below, above) in enumerate(beyond):
        idx = np.flatnonzero(below | above)
        if len(idx):
            ranges = [np.arange(n) for n in sizes]
            ranges[a] = idx
            parts.append(np.ravel_multi_index([g.ravel() for g in np.meshgrid(*ranges, indexing="ij")], sizes))
    flat = np.sort(np.concatenate(parts)) if parts else np.zeros(0, dtype=np.int64)
    flat = flat[np.r_[True, flat[1:] != flat[:-1]]] if len(flat) else flat  # unique (np.unique's first call imports numpy.ma: 45 ms)
    index = np.unravel_index(flat, sizes)
    return np.stack([c[i] for c, i in zip(coords, index)], axis=1) if len(flat) else np.zeros((0, len(coords)))


def box_wall_count(lo, hi, *, spacing: float, layers: int, inside: bool, dimension: int) -> float:
    """Upper bound of `box_wall_particles`' count (every face sampled), as a float (inf when the
    lattice cannot be counted), computed without building it."""
    counts, inner = [], []
    for a in range(dimension):
        n = (hi[a] - lo[a]) / spacing
        if not math.isfinite(n) or n > 1e15:
            return math.inf
        n = max(1, int(round(n)))
        counts.append(n + 2 * layers if inside else n)
        inner.append(n if inside else max(0, n - 2 * layers))
    return float(math.prod(counts) - math.prod(inner))


def box_wall_particles(lo, hi, *, spacing: float, layers: int, inside: bool, faces, dimension: int,
                       offset: float | None = None) -> np.ndarray:
    """Boundary particle positions [m], shape (n, 3), for the listed faces of the box [lo, hi].

    Edge and corner particles belong to the first face in FACE_ORDER they lie beyond, so two walls on
    the same box with complementary face lists (a container and its sliding lid) never overlap. Only the
    lattice points of the shell are built (memory in proportion to the result, not the box volume).
    """
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    axes = range(dimension)
    ext = layers if inside else 0
    depth = layers * spacing
    coords = [_axis_points(lo[a], hi[a], spacing, ext) for a in axes]
    grid = _shell_grid(coords, [_axis_beyond(coords[a], lo[a], hi[a], depth, inside) for a in axes])
    if dimension == 2:
        grid = np.concatenate([grid, np.zeros((grid.shape[0], 1))], axis=1)
    if inside:
        below = grid[:, :dimension] < lo[:dimension]
        above = grid[:, :dimension] > hi[:dimension]
    else:
        below = grid[:, :dimension] < lo[:dimension] + depth
        above = grid[:, :dimension] > hi[:dimension] - depth
    beyond = np.zeros((grid.shape[0], 6), dtype=bool)
    beyond[:, 0 : 2 * dimension : 2] = below
    beyond[:, 1 : 2 * dimension : 2] = above
    if not inside:
        # inside a solid box, a particle belongs to the face it is nearest to
        dist = np.concatenate([grid[:, :dimension] - lo[:dimension], hi[:dimension] - grid[:, :dimension]], axis=1)
        order = np.empty_like(dist)
        order[:, 0::2] = dist[:, :dimension]
        order[:, 1::2] = dist[:, dimension:]
        nearest = np.argmin(order, axis=1)
        beyond = np.zeros_like(beyond)
        beyond[np.arange(grid.shape[0]), nearest] = np.any(below | above, axis=1)
    any_beyond = beyond.any(axis=1)
    first_face = np.argmax(beyond, axis=1)
    wanted = np.array([f in faces for f in FACE_ORDER])
    keep = any_beyond & wanted[first_face]
    # move the lattice layers (first one at half a spacing) out to the wall offset, along each face normal
    if offset is None:
        offset = wall_offset(spacing, layers, dimension)
    shift = offset - 0.5 * spacing
    sign = 1.0 if inside else -1.0
    moved = grid.copy()
    moved[:, :dimension] -= sign * shift * beyond[:, 0 : 2 * dimension : 2]
    moved[:, :dimension] += sign * shift * beyond[:, 1 : 2 * dimension : 2]
    return moved[keep]


def fluid_block_count(lo, hi, *, spacing: float, dimension: int) -> float:
    """`fluid_block_particles`' count as a float (inf when it cannot be counted), without building it."""
    total = 1.0
    for a in range(dimension):
        n = (hi[a] - lo[a]) / spacing + 1e-6
        if not math.isfinite(n) or n > 1e15:
            return math.inf
        total *= math.floor(n)
    return total


def fluid_block_particles(lo, hi, *, spacing: float, dimension: int) -> np.ndarray:
    """Fluid particle positions [m], shape (n, 3): the spacing lattice inside [lo, hi], first layer
    half a spacing from the block faces (a block of extent L holds floor(L / spacing) particles per axis)."""
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    coords = []
    for a in range(dimension):
        n = int(np.floor((hi[a] - lo[a]) / spacing + 1e-6))
        coords.append(lo[a] + spacing * (np.arange(n) + 0.5))
    grid = np.stack([g.ravel() for g in np.meshgrid(*coords, indexing="ij")], axis=1)
    if dimension == 2:
        grid = np.concatenate([grid, np.zeros((grid.shape[0], 1))], axis=1)
    return grid
