"""Obstacle meshes: primitives, mesh files, placement, uniform surface samples and inside tests.

Boundary particles of an obstacle are samples of its triangle surface. `sample_mesh_surface` makes
them uniform in the sense of the obstacle issue: no gap on the surface wider than the spacing s and
no two samples closer than about s / 2. It is a deterministic (seeded) maximal Poisson-disk sampler:

1. candidates: every triangle is cut into the regular barycentric lattice whose sub-edges are at
   most s / 5 (lattice vertices, so mesh vertices, sharp edges and corners are candidates too);
2. a maximal Poisson-disk subset of the candidates with radius 0.75 s, drawn in parallel rounds on a
   uniform grid (cells of edge 0.75 s in 8 parity classes, each round accepting at most one
   candidate per cell of one class, in a seeded random order);
3. hole filling: a second maximal Poisson-disk pass with radius 0.55 s over the candidates that are
   still farther than 0.55 s from every sample.

Hence every pair of samples is at least 0.55 s apart, and every candidate is within 0.55 s of a
sample, so every surface point is within 0.55 s + (candidate gap, at most s / (5 sqrt 3)) = 0.67 s
of one; measured on spheres, thin plates and boxes with sharp edges and a thin torus the largest
distance is 0.62 s and the smallest pair distance 0.55 s (tests/test_mesh_sampling.py asserts 0.65
and 0.55). For comparison a hexagonal lattice of spacing s has covering radius s / sqrt 3 = 0.577 s:
no empty disc on the surface is much wider than the spacing. The price of a maximal Poisson-disk set
is density: about 1.8 to 2.2 samples per s^2 (the hexagonal lattice: 1.15).

Neighbour searches use a numpy grid hash, and vertex normals and text decoding are done here too, so
that only trimesh's numpy paths are used (no scipy, no charset-normalizer: warpsph runs on a fresh
install of its declared dependencies). Everything here is float64 and CPU only.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import trimesh

from ..errors import WarpsphError
from .motion import PRIMITIVES

MESH_SUFFIXES = (".obj", ".stl", ".ply", ".glb", ".gltf", ".off")
TEXT_MESH_SUFFIXES = (".obj", ".off")
"""Formats that are text through and through: warpsph decodes them itself (UTF-8, else Latin-1)."""

# sampler constants, in units of the spacing (see the module docstring)
CANDIDATE_EDGE = 0.2    # candidate lattice sub-edge
FIRST_RADIUS = 0.75     # Poisson-disk radius of the first pass
FILL_RADIUS = 0.55      # hole-filling radius: minimal sample separation and covering radius of the candidates
MAX_MITER = 3.0         # layer offsets at sharp corners are lengthened by at most this factor


class MeshError(WarpsphError, ValueError):
    """A mesh cannot be used: .key names the offending option ('mesh', 'scale', ...), .reason says why."""

    def __init__(self, key: str, reason: str):
        self.key = key
        self.reason = " ".join(str(reason).split())  # one line
        super().__init__(f"{key}: {self.reason}")


# ----------------------------------------------------------------------------------------------------
# primitives, files, placement


def primitive_mesh(kind: str, **dims) -> trimesh.Trimesh:
    """A watertight primitive centred at the origin.

    box: size = (lx, ly, lz) edge lengths; sphere: radius (an icosphere with 20480 faces, area and
    volume within 0.1 % of the sphere's); cylinder: radius and height (total length), axis along z,
    128 sections; capsule: radius and height = total length along z, caps included (height >= 2 radius;
    equal gives a sphere); torus: major_radius (centre circle in the xy plane, axis z) and minor_radius
    (tube radius, < major_radius).
    """
    if kind not in PRIMITIVES:
        raise MeshError("primitive", f"unknown primitive {kind!r} (one of {', '.join(PRIMITIVES)})")
    wanted = PRIMITIVES[kind]
    for d in dims:
        if d not in wanted:
            raise MeshError(d, f"not an option of primitive {kind!r} (it takes {', '.join(wanted)})")
    values = {}
    for d in wanted:
        if d not in dims or dims[d] is None:
            raise MeshError(d, f"missing: primitive {kind!r} needs {', '.join(wanted)}")
        v = np.asarray(dims[d], dtype=np.float64)
        if d == "size":
            if v.shape != (3,):
                raise MeshError(d, f"box size must be 3 numbers, got {dims[d]!r}")
        elif v.shape != ():
            raise MeshError(d, f"must be a number, got {dims[d]!r}")
        if not np.all(np.isfinite(v)) or np.any(v <= 0):
            raise MeshError(d, f"must be > 0, got {dims[d]!r}")
        values[d] = v
    if kind == "box":
        mesh = trimesh.creation.box(extents=values["size"])
    elif kind == "sphere":
        mesh = trimesh.creation.icosphere(subdivisions=5, radius=float(values["radius"]))
    elif kind == "cylinder":
        mesh = trimesh.creation.cylinder(radius=float(values["radius"]), height=float(values["height"]), sections=128)
    elif kind == "capsule":
        r, h = float(values["radius"]), float(values["height"])
        if h < 2 * r * (1 - 1e-9):
            raise MeshError("height", f"a capsule's height (total length) must be >= 2 radius = {2 * r:g}, got {h:g}")
        if h - 2 * r <= 1e-9 * r:
            mesh = trimesh.creation.icosphere(subdivisions=5, radius=r)
        else:
            mesh = trimesh.creation.capsule(height=h - 2 * r, radius=r, count=[64, 64])
    else:
        R, a = float(values["major_radius"]), float(values["minor_radius"])
        if a >= R:
            raise MeshError("minor_radius", f"must be < major_radius = {R:g}, got {a:g}")
        mesh = trimesh.creation.torus(major_radius=R, minor_radius=a, major_sections=128, minor_sections=48)
    return mesh


def _utf8_text(path: Path):
    """The file as a UTF-8 byte stream: UTF-8 files as they are, any other bytes read as Latin-1 (every
    byte is a character there; OBJ and OFF keep non-ASCII only in comments and names)."""
    import io

    data = path.read_bytes()
    try:
        data.decode("utf-8")
    except UnicodeDecodeError:
        data = data.decode("latin-1").encode("utf-8")
    return io.BytesIO(data)


def vertex_normals(mesh: trimesh.Trimesh) -> np.ndarray:
    """Unit vertex normals (n_vertices, 3): face normals summed with the corner angle as weight
    (Thuerrner & Wuethrich 1998, what trimesh computes with scipy.sparse); zero for a vertex no
    non-degenerate face uses."""
    faces = np.asarray(mesh.faces)
    weighted = np.asarray(mesh.face_angles)[:, :, None] * np.asarray(mesh.face_normals)[:, None, :]
    summed = np.zeros((len(mesh.vertices), 3))
    np.add.at(summed, faces.ravel(), weighted.reshape(-1, 3))
    norm = np.linalg.norm(summed, axis=1, keepdims=True)
    return np.divide(summed, norm, out=np.zeros_like(summed), where=norm > 1e-300)


def load_mesh_file(path) -> trimesh.Trimesh:
    """Load a triangle mesh (.obj, .stl, .ply, .glb/.gltf, .off). A scene with several geometries is
    concatenated (with its node transforms). Raises MeshError('mesh', ...) with a one-line reason naming
    the file when it is missing, unreadable, of another format, empty or degenerate (zero area)."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise MeshError("mesh", f"{p}: unsupported mesh format {p.suffix or '(no suffix)'!r} "
                                f"(use {', '.join(MESH_SUFFIXES)})")
    if not p.is_file():
        raise MeshError("mesh", f"{p}: no such file")
    try:
        if suffix in TEXT_MESH_SUFFIXES:
            loaded = trimesh.load(_utf8_text(p), file_type=suffix[1:], force="mesh", process=True)
        else:
            loaded = trimesh.load(str(p), force="mesh", process=True)
    except OSError as e:
        raise MeshError("mesh", f"{p}: cannot read the file ({e.strerror or type(e).__name__})") from None
    except Exception as e:  # noqa: BLE001 - any loader failure is a bad file
        first = (str(e).strip().splitlines() or [type(e).__name__])[0]
        raise MeshError("mesh", f"{p}: cannot read the mesh ({first})") from None
    if isinstance(loaded, trimesh.Scene):  # force="mesh" normally concatenates already
        geoms = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh)] if loaded.geometry else []
        loaded = trimesh.util.concatenate(geoms) if geoms else None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise MeshError("mesh", f"{p}: the file holds no triangles")
    mesh = trimesh.Trimesh(vertices=np.asarray(loaded.vertices, np.float64), faces=np.asarray(loaded.faces), process=True)
    if not np.all(np.isfinite(mesh.vertices)):
        raise MeshError("mesh", f"{p}: vertex coordinates are not finite")
    areas = mesh.area_faces
    scale = float(np.max(mesh.extents)) if len(mesh.vertices) else 0.0
    good = areas > 1e-12 * max(scale, 1e-300) ** 2
    if len(mesh.faces) == 0 or not good.any():
        raise MeshError("mesh", f"{p}: the mesh is degenerate (all {len(loaded.faces)} faces have zero area)")
    if not good.all():
        mesh.update_faces(good)
        mesh.remove_unreferenced_vertices()
    return mesh


def _rotation_axis_angle(axis, angle_deg) -> np.ndarray:
    axis = np.asarray(axis, dtype=np.float64)
    n = np.linalg.norm(axis)
    if not np.isfinite(n) or n == 0:
        raise MeshError("rotate_axis", "must not be the zero vector")
    return trimesh.transformations.rotation_matrix(math.radians(float(angle_deg)), axis / n)


def transform_matrix(*, translate=(0.0, 0.0, 0.0), rotate_axis_angle=None, rotate_euler_deg=None, scale=1.0) -> np.ndarray:
    """4 x 4 placement matrix M = T R S: scale first, then rotate, then translate.

    rotate_axis_angle = (ax, ay, az, angle_deg): right-handed rotation by angle_deg about the axis.
    rotate_euler_deg = (rx, ry, rz): rotations about the fixed world axes x, then y, then z
    (R = Rz(rz) Ry(ry) Rx(rx); trimesh's 'sxyz'). scale: one number or (sx, sy, sz), each > 0.
    """
    if rotate_axis_angle is not None and rotate_euler_deg is not None:
        raise MeshError("rotate_euler", "give either rotate_euler or rotate_axis/rotate_angle, not both")
    s = np.broadcast_to(np.asarray(scale, dtype=np.float64), (3,)) if np.ndim(scale) == 0 else np.asarray(scale, np.float64)
    if s.shape != (3,):
        raise MeshError("scale", f"must be one number or 3 numbers, got {scale!r}")
    if not np.all(np.isfinite(s)) or np.any(s <= 0):
        raise MeshError("scale", f"must be > 0, got {scale!r}")
    t = np.asarray(translate, dtype=np.float64)
    if t.shape != (3,) or not np.all(np.isfinite(t)):
        raise MeshError("translate", f"must be 3 finite numbers, got {translate!r}")
    R = np.eye(4)
    if rotate_axis_angle is not None:
        aa = tuple(rotate_axis_angle)
        if len(aa) != 4:
            raise MeshError("rotate_axis", f"expected (ax, ay, az, angle_deg), got {rotate_axis_angle!r}")
        R = _rotation_axis_angle(aa[:3], aa[3])
    elif rotate_euler_deg is not None:
        e = np.asarray(rotate_euler_deg, dtype=np.float64)
        if e.shape != (3,) or not np.all(np.isfinite(e)):
            raise MeshError("rotate_euler", f"must be 3 angles in degrees, got {rotate_euler_deg!r}")
        R = trimesh.transformations.euler_matrix(*np.radians(e), axes="sxyz")
    M = np.diag([s[0], s[1], s[2], 1.0])
    M = R @ M
    M[:3, 3] += t
    return M


def transformed(mesh: trimesh.Trimesh, matrix) -> trimesh.Trimesh:
    """A transformed copy of `mesh` (a mirroring matrix keeps the normals outward: trimesh flips the
    winding when the determinant is negative)."""
    out = mesh.copy()
    out.apply_transform(np.asarray(matrix, dtype=np.float64))
    return out


# ----------------------------------------------------------------------------------------------------
# grid hash (numpy)


class _Grid:
    """Points binned in cubic cells of edge `cell`, sorted by (cell, priority)."""

    OFFSETS = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)], dtype=np.int64)

    def __init__(self, points: np.ndarray, cell: float, priority=None):
        self.cell = float(cell)
        self.origin = points.min(axis=0) - self.cell
        ijk = np.floor((points - self.origin) / self.cell).astype(np.int64)
        self.dims = ijk.max(axis=0) + 3
        keys = self._keys(ijk)
        order = np.argsort(keys, kind="stable") if priority is None else np.lexsort((priority, keys))
        self.order = order  # sorted position -> original index
        self.points = points[order]
        keys = keys[order]
        self.ukeys, self.starts, self.counts = np.unique(keys, return_index=True, return_counts=True)
        self.cell_of = np.repeat(np.arange(len(self.ukeys)), self.counts)  # sorted position -> cell
        self.cell_ijk = ijk[order][self.starts]

    def _keys(self, ijk):
        return (ijk[:, 0] * self.dims[1] + ijk[:, 1]) * self.dims[2] + ijk[:, 2]

    def lookup(self, ijk: np.ndarray) -> np.ndarray:
        """Cell index of each integer cell coordinate, -1 where the cell holds no point."""
        inside = np.all((ijk >= 0) & (ijk < self.dims), axis=1)
        keys = self._keys(np.where(inside[:, None], ijk, 0))
        pos = np.searchsorted(self.ukeys, keys)
        pos = np.minimum(pos, len(self.ukeys) - 1)
        return np.where(inside & (self.ukeys[pos] == keys), pos, -1)

    def neighbour_cells(self, points: np.ndarray) -> np.ndarray:
        """(m, 27) cell indices around each point (-1: empty)."""
        ijk = np.floor((points - self.origin) / self.cell).astype(np.int64)
        nb = (ijk[:, None, :] + self.OFFSETS[None]).reshape(-1, 3)
        return self.lookup(nb).reshape(len(points), 27)

    def pairs(self, points: np.ndarray, radius: float, chunk: int = 20000):
        """Yield (query index, sorted position) pairs closer than `radius` (<= cell)."""
        r2 = radius * radius
        for a in range(0, len(points), chunk):
            q = points[a:a + chunk]
            nb = self.neighbour_cells(q).ravel()
            counts = np.where(nb >= 0, self.counts[np.maximum(nb, 0)], 0)
            starts = self.starts[np.maximum(nb, 0)]
            total = int(counts.sum())
            if total == 0:
                continue
            qi = np.repeat(np.arange(len(nb)) // 27, counts)
            first = np.cumsum(counts) - counts
            pos = np.repeat(starts - first, counts) + np.arange(total)
            d = self.points[pos] - q[qi]
            close = np.einsum("ij,ij->i", d, d) < r2
            yield qi[close] + a, pos[close]


def _poisson_pass(grid: _Grid, alive: np.ndarray, radius: float) -> list:
    """Maximal Poisson-disk subset (radius <= grid.cell) of the alive candidates of `grid` (sorted
    positions); `alive` is updated in place. Cells in one of the 8 parity classes are at least one cell
    apart, so one candidate per cell of a class can be accepted at once; within a cell the order is the
    grid's priority order."""
    n = len(alive)
    parity = (grid.cell_ijk % 2) @ np.array([1, 2, 4])
    by_class = [np.flatnonzero(parity == c) for c in range(8)]
    index = np.arange(n)
    accepted = []
    while alive.any():
        for cells in by_class:
            if len(cells) == 0:
                continue
            first = np.minimum.reduceat(np.where(alive, index, n), grid.starts)[cells]
            first = first[first < n]
            if len(first) == 0:
                continue
            alive[first] = False
            accepted.append(first)
            for _, pos in grid.pairs(grid.points[first], radius):
                alive[pos] = False
    return accepted


def _candidates(mesh: trimesh.Trimesh, edge: float):
    """Barycentric lattice points of every triangle with sub-edges <= `edge`: positions (n, 3), face
    index (n,), and barycentric coordinates (n, 3) (a zero coordinate: the point is on an edge)."""
    # long, slender triangles (cylinder sides, cap fans) are first bisected along their longest edge
    # until no edge exceeds SPLIT_EDGES sub-edges: a lattice of n^2 points on a needle n sub-edges
    # long would waste almost all of them. Sub-triangles keep their vertices' barycentric
    # coordinates in the parent face, so edge and vertex detection below still refers to the mesh.
    tri, parent, corner_bary = _bisect_long_triangles(mesh.triangles, SPLIT_EDGES * edge)
    longest = np.max(np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2), axis=1)
    divisions = np.maximum(1, np.ceil(longest / edge - 1e-9)).astype(np.int64)
    pos, face, bary = [], [], []
    for n in np.unique(divisions):
        faces = np.flatnonzero(divisions == n)
        i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
        keep = (i + j) <= n
        i, j = i[keep], j[keep]
        b = np.stack([n - i - j, i, j], axis=1).astype(np.float64) / n  # (p, 3)
        pts = np.einsum("pk,fkd->fpd", b, tri[faces]).reshape(-1, 3)
        pos.append(pts)
        face.append(np.repeat(parent[faces], len(b)))
        bary.append(np.einsum("pk,fkm->fpm", b, corner_bary[faces]).reshape(-1, 3))
    bary = np.concatenate(bary)
    bary[np.abs(bary) < 1e-12] = 0.0
    return np.concatenate(pos), np.concatenate(face), bary


SPLIT_EDGES = 8
"""Triangles with an edge longer than this many candidate sub-edges are bisected first."""


def _bisect_long_triangles(tri: np.ndarray, max_edge: float):
    """Longest-edge bisection until every edge is <= max_edge: sub-triangles (m, 3, 3), their parent
    face (m,), and the barycentric coordinates of their corners in the parent (m, 3, 3)."""
    parent = np.arange(len(tri))
    bary = np.broadcast_to(np.eye(3), (len(tri), 3, 3)).copy()
    while True:
        edges = np.linalg.norm(tri - np.roll(tri, -1, axis=1), axis=2)  # edge k: corner k -> k + 1
        k = np.argmax(edges, axis=1)
        split = edges[np.arange(len(tri)), k] > max_edge
        if not split.any():
            return tri, parent, bary
        keep, cut = ~split, np.flatnonzero(split)
        kk = k[cut]
        a, b, c = kk, (kk + 1) % 3, (kk + 2) % 3
        t, w = tri[cut], bary[cut]
        rows = np.arange(len(cut))
        mid, mid_w = 0.5 * (t[rows, a] + t[rows, b]), 0.5 * (w[rows, a] + w[rows, b])
        first = np.stack([t[rows, a], mid, t[rows, c]], axis=1)
        second = np.stack([mid, t[rows, b], t[rows, c]], axis=1)
        first_w = np.stack([w[rows, a], mid_w, w[rows, c]], axis=1)
        second_w = np.stack([mid_w, w[rows, b], w[rows, c]], axis=1)
        tri = np.concatenate([tri[keep], first, second])
        bary = np.concatenate([bary[keep], first_w, second_w])
        parent = np.concatenate([parent[keep], parent[cut], parent[cut]])


def _min_cosine_to_faces(mesh: trimesh.Trimesh, vertex: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """For each query (vertex index, unit direction), the smallest cosine between the direction and the
    normals of the faces that share the vertex (numpy only: trimesh's vertex_faces needs scipy)."""
    faces = np.asarray(mesh.faces)
    fn = np.asarray(mesh.face_normals)
    order = np.argsort(vertex, kind="stable")
    rows = np.repeat(np.arange(len(faces)), 3)
    corner_vertex = faces.ravel()
    by_vertex = np.argsort(corner_vertex, kind="stable")
    corner_vertex, rows = corner_vertex[by_vertex], rows[by_vertex]
    start = np.searchsorted(corner_vertex, vertex[order], side="left")
    stop = np.searchsorted(corner_vertex, vertex[order], side="right")
    counts = stop - start
    query = np.repeat(np.arange(len(order)), counts)
    first = np.cumsum(counts) - counts  # where each query's run starts in `query`
    entry = np.arange(len(query)) - np.repeat(first, counts) + np.repeat(start, counts)
    cos = np.einsum("ij,ij->i", direction[order][query], fn[rows[entry]])
    best = np.full(len(order), np.inf)
    np.minimum.at(best, query, cos)
    out = np.empty(len(order))
    out[order] = best
    return out


def _sample_normals(mesh: trimesh.Trimesh, face: np.ndarray, bary: np.ndarray) -> np.ndarray:
    """Outward normals at samples, scaled so that an offset by d along them keeps a distance of about d
    from every adjacent face (a mitre, at most MAX_MITER long): face normal inside a face, the mean of
    the faces sharing the edge on an edge, the angle-weighted vertex normal at a vertex."""
    fn = mesh.face_normals
    out = fn[face].copy()
    zero = bary < 1e-9
    nzero = zero.sum(axis=1)
    # vertices
    at_vertex = np.flatnonzero(nzero >= 2)
    if len(at_vertex):
        corner = np.argmax(~zero[at_vertex], axis=1)
        v = mesh.faces[face[at_vertex], corner]
        out[at_vertex] = vertex_normals(mesh)[v]
    # edges: the edge opposite the zero barycentric coordinate
    on_edge = np.flatnonzero(nzero == 1)
    if len(on_edge):
        opposite = np.argmax(zero[on_edge], axis=1)
        f = mesh.faces[face[on_edge]]
        a = f[np.arange(len(on_edge)), (opposite + 1) % 3]
        b = f[np.arange(len(on_edge)), (opposite + 2) % 3]
        es = mesh.edges_sorted
        nv = len(mesh.vertices)
        ekeys = es[:, 0] * nv + es[:, 1]
        ukeys, inverse = np.unique(ekeys, return_inverse=True)
        summed = np.zeros((len(ukeys), 3))
        np.add.at(summed, inverse, fn[mesh.edges_face])
        qkeys = np.minimum(a, b) * nv + np.maximum(a, b)
        where = np.searchsorted(ukeys, qkeys)
        out[on_edge] = summed[where]
    norm = np.linalg.norm(out, axis=1, keepdims=True)
    bad = norm[:, 0] < 1e-12
    out = np.where(bad[:, None], fn[face], out / np.where(norm > 0, norm, 1.0))
    # mitre: the smallest cosine to the faces around the sample (its own face is one of them; for
    # edges and vertices use the faces seen through the vertex / edge normals computed above)
    cos = np.einsum("ij,ij->i", out, fn[face])
    if len(at_vertex):
        v = mesh.faces[face[at_vertex], np.argmax(~zero[at_vertex], axis=1)]
        cos[at_vertex] = np.minimum(cos[at_vertex], _min_cosine_to_faces(mesh, v, out[at_vertex]))
    return out / np.clip(cos, 1.0 / MAX_MITER, 1.0)[:, None]


def sample_mesh_surface(mesh: trimesh.Trimesh, spacing: float, *, layers: int = 1, inward: bool = True,
                        seed: int = 0) -> np.ndarray:
    """Uniform samples [m] (n, 3) float64 of the surface of `mesh` with spacing `spacing`.

    Layer 0 lies on the surface: every pair of samples is at least 0.55 spacing apart and every
    surface point is within about 0.6 spacing of a sample (module docstring). Layer k = 1 .. layers-1
    repeats layer 0 offset by k spacing along the outward normal at each sample, reversed when
    `inward` (into the solid, for an obstacle; outward for a container whose fluid is inside). The
    normal is the face normal inside a face, the mean of the adjacent faces on an edge and the vertex
    normal at a vertex, lengthened at sharp edges and corners (a mitre, at most 3x) so that offset
    points keep about k spacing from every adjacent face. Normals follow the face winding, so open
    (not watertight) meshes work too, with 'inward' meaning against the winding normal; offsets
    deeper than half a thin feature's thickness come out on its other side. Deterministic: the same
    mesh, spacing and seed give identical arrays.
    """
    spacing = float(spacing)
    if not np.isfinite(spacing) or spacing <= 0:
        raise MeshError("spacing", f"must be > 0, got {spacing!r}")
    layers = int(layers)
    if layers < 1:
        raise MeshError("layers", f"must be >= 1, got {layers}")
    if len(mesh.faces) == 0 or mesh.area <= 0:
        raise MeshError("mesh", "the mesh has no area to sample")
    pos, face, bary = _candidates(mesh, CANDIDATE_EDGE * spacing)
    rng = np.random.default_rng(seed)
    grid = _Grid(pos, FIRST_RADIUS * spacing, priority=rng.permutation(len(pos)))
    alive = np.ones(len(pos), dtype=bool)
    chosen = _poisson_pass(grid, alive, FIRST_RADIUS * spacing)
    # hole filling: candidates still farther than FILL_RADIUS from every sample
    alive[:] = True
    first = np.concatenate(chosen)
    alive[first] = False
    for _, p in grid.pairs(grid.points[first], FILL_RADIUS * spacing):
        alive[p] = False
    chosen += _poisson_pass(grid, alive, FILL_RADIUS * spacing)
    sel = np.sort(grid.order[np.concatenate(chosen)])  # original candidate order: deterministic
    points = pos[sel]
    if layers == 1:
        return points
    normals = _sample_normals(mesh, face[sel], bary[sel])
    sign = -1.0 if inward else 1.0
    return np.concatenate([points + sign * k * spacing * normals for k in range(layers)])


# ----------------------------------------------------------------------------------------------------
# inside test


def _ray_parity(tri: np.ndarray, points: np.ndarray, axis: int, shift: np.ndarray) -> np.ndarray:
    """Odd number of crossings of the ray from each point along +axis with the triangles (the
    points' two other coordinates shifted by `shift` to stay off edges and vertices)."""
    u, v = [a for a in range(3) if a != axis]
    t2 = tri[:, :, [u, v]]
    q = points[:, [u, v]] + shift
    lo, hi = t2.min(axis=1), t2.max(axis=1)
    span = np.maximum(q.max(axis=0), hi.max(axis=0)) - np.minimum(q.min(axis=0), lo.min(axis=0))
    origin = np.minimum(q.min(axis=0), lo.min(axis=0))
    g = int(np.clip(np.sqrt(len(tri)), 1, 512))
    cell = np.maximum(span / g, 1e-300)
    c0 = np.clip(np.floor((lo - origin) / cell).astype(np.int64), 0, g - 1)
    c1 = np.clip(np.floor((hi - origin) / cell).astype(np.int64), 0, g - 1)
    # triangle -> covered cells
    nx, ny = c1[:, 0] - c0[:, 0] + 1, c1[:, 1] - c0[:, 1] + 1
    cnt = nx * ny
    ti = np.repeat(np.arange(len(tri)), cnt)
    local = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    cx = c0[ti, 0] + local % nx[ti]
    cy = c0[ti, 1] + local // nx[ti]
    ckey = cx * g + cy
    order = np.argsort(ckey, kind="stable")
    ti, ckey = ti[order], ckey[order]
    cstart = np.searchsorted(ckey, np.arange(g * g))
    cend = np.searchsorted(ckey, np.arange(g * g), side="right")
    qc = np.clip(np.floor((q - origin) / cell).astype(np.int64), 0, g - 1)
    qkey = qc[:, 0] * g + qc[:, 1]
    counts = cend[qkey] - cstart[qkey]
    parity = np.zeros(len(points), dtype=np.int64)
    limit = 4_000_000
    a = 0
    csum = np.cumsum(counts)
    while a < len(points):
        base = csum[a - 1] if a else 0
        b = int(np.searchsorted(csum, base + limit, side="right"))
        b = max(b, a + 1)
        c = counts[a:b]
        total = int(c.sum())
        if total:
            pi = np.repeat(np.arange(a, b), c)
            first = np.cumsum(c) - c
            tj = ti[np.repeat(cstart[qkey[a:b]] - first, c) + np.arange(total)]
            T = t2[tj]
            p = q[pi]
            e0 = (T[:, 1, 0] - T[:, 0, 0]) * (p[:, 1] - T[:, 0, 1]) - (T[:, 1, 1] - T[:, 0, 1]) * (p[:, 0] - T[:, 0, 0])
            e1 = (T[:, 2, 0] - T[:, 1, 0]) * (p[:, 1] - T[:, 1, 1]) - (T[:, 2, 1] - T[:, 1, 1]) * (p[:, 0] - T[:, 1, 0])
            e2 = (T[:, 0, 0] - T[:, 2, 0]) * (p[:, 1] - T[:, 2, 1]) - (T[:, 0, 1] - T[:, 2, 1]) * (p[:, 0] - T[:, 2, 0])
            hit = ((e0 > 0) & (e1 > 0) & (e2 > 0)) | ((e0 < 0) & (e1 < 0) & (e2 < 0))
            if hit.any():
                pi, tj, e0, e1, e2 = pi[hit], tj[hit], e0[hit], e1[hit], e2[hit]
                s = e0 + e1 + e2
                w = tri[tj, :, axis]
                # e1 is the weight of vertex 0, e2 of vertex 1, e0 of vertex 2
                z = (e1 * w[:, 0] + e2 * w[:, 1] + e0 * w[:, 2]) / s
                above = z > points[pi, axis]
                np.add.at(parity, pi[above], 1)
        a = b
    return (parity % 2) == 1


def points_inside(mesh: trimesh.Trimesh, points) -> np.ndarray:
    """Boolean mask of the points strictly inside a watertight mesh.

    Ray parity along +x, +y and +z, each ray's origin shifted sideways by about 1e-7 of the mesh size
    in an irrational direction so that rays from a lattice do not run through edges or vertices of the
    triangulation (a lattice point in the plane of a face, or on a diagonal of its triangulation, is
    otherwise ambiguous); the majority of the three votes decides. Points within ~1e-7 of the mesh size
    from the surface may go either way. Non-watertight meshes raise MeshError('mesh', ...).
    """
    if not mesh.is_watertight:
        raise MeshError("mesh", "not watertight: inside is undefined for an open mesh")
    points = np.atleast_2d(np.asarray(points, dtype=np.float64))
    if len(points) == 0:
        return np.zeros(0, dtype=bool)
    tri = np.asarray(mesh.triangles, dtype=np.float64)
    size = float(np.max(mesh.extents))
    lo, hi = mesh.bounds
    box = np.all((points >= lo - 1e-9 * size) & (points <= hi + 1e-9 * size), axis=1)
    out = np.zeros(len(points), dtype=bool)
    idx = np.flatnonzero(box)
    if len(idx) == 0:
        return out
    p = points[idx]
    shift = size * 1e-7 * np.array([0.7548776662466927, 0.5698402909980532])
    votes = sum(_ray_parity(tri, p, axis, shift).astype(np.int64) for axis in range(3))
    out[idx] = votes >= 2
    return out


REST_SURFACE_DISTANCE = 1.25
"""Settled distance, in particle radii r, of resting fluid particle centres from an obstacle's surface
sampled at the default spacing r with one layer: the lower envelope of the measurement in
docs/surfaces.md (a box obstacle under 5 cm of water: min 1.24 r, 10th percentile 1.47 r, median 1.59 r)."""


def exported_obstacle_vertices(mesh: trimesh.Trimesh, particle_radius: float, *, inside: bool) -> np.ndarray:
    """Vertices (n, 3) [m] of an obstacle's mesh where it is exported: moved towards the fluid (outward for
    a solid, inward for a container) by (REST_SURFACE_DISTANCE - 1) r, where resting fluid spheres touch it."""
    shift = (REST_SURFACE_DISTANCE - 1.0) * float(particle_radius)
    return offset_vertices(mesh, -shift if inside else shift)


def offset_vertices(mesh: trimesh.Trimesh, distance: float) -> np.ndarray:
    """Vertices (n, 3) [m] moved `distance` [m] along their mitred outward normals (negative: inward), so
    that every face moves about `distance` (exactly for a box; the sample offsets' mitre, _sample_normals)."""
    faces = np.asarray(mesh.faces)
    face_of = np.zeros(len(mesh.vertices), dtype=np.int64)
    bary = np.zeros((len(mesh.vertices), 3))
    for k in range(3):  # any face holding the vertex, with the vertex's barycentric coordinate 1
        face_of[faces[:, k]] = np.arange(len(faces))
    corner = np.argmax(faces[face_of] == np.arange(len(mesh.vertices))[:, None], axis=1)
    bary[np.arange(len(mesh.vertices)), corner] = 1.0
    return np.asarray(mesh.vertices, dtype=np.float64) + distance * _sample_normals(mesh, face_of, bary)


SAMPLER_VERSION = 2
"""Bump when `sample_mesh_surface` changes its output: cached samples of older versions are not reused."""


def cache_dir():
    """Folder of cached boundary samples: $WARPSPH_CACHE, else ~/.cache/warpsph (boundary/ inside)."""
    import os

    return Path(os.environ.get("WARPSPH_CACHE") or Path.home() / ".cache" / "warpsph") / "boundary"


def _load_samples(path):
    """Samples (n, 3) float64, finite, n > 0, from a cache file; None when it is missing, damaged or of
    another shape or type (then the caller samples again and replaces it)."""
    try:
        a = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError):
        return None
    ok = isinstance(a, np.ndarray) and a.dtype == np.float64 and a.ndim == 2 and a.shape[0] > 0 and a.shape[1] == 3
    return a if ok and np.all(np.isfinite(a)) else None


def cached_surface_samples(mesh, spacing: float, *, layers: int = 1, inward: bool = True, seed: int = 0):
    """`sample_mesh_surface` through a cache keyed by the mesh content (world-space vertices and faces),
    spacing, layers, side, seed and sampler version; returns (samples, hit). A rerun starts at once;
    an unwritable cache folder only costs the sampling time, and a cache file that is not a finite
    (n, 3) float64 array is sampled again and replaced."""
    import hashlib
    import os

    key = hashlib.sha256()
    key.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    key.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    key.update(repr((float(spacing), int(layers), bool(inward), int(seed), SAMPLER_VERSION)).encode())
    path = cache_dir() / f"{key.hexdigest()[:32]}.npy"
    cached = _load_samples(path)
    if cached is not None:
        return cached, True
    samples = sample_mesh_surface(mesh, spacing, layers=layers, inward=inward, seed=seed)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        with open(tmp, "wb") as f:
            np.save(f, samples)
        os.replace(tmp, path)
    except OSError:
        pass
    return samples, False

