"""Obstacle meshes: primitives, placement, mesh files and their errors, the uniformity bounds of the
surface sampler (covering and separation) on a sphere and on meshes with thin features and sharp
edges, determinism, inner layers, and the inside test on a lattice."""
import numpy as np
import pytest
import trimesh

from warpsph.boundary import mesh as meshes
from warpsph.boundary.mesh import MeshError

COVER = 0.65      # every surface point within COVER * spacing of a sample (guaranteed: 0.55 + 0.2 / sqrt 3)
SEPARATION = 0.5  # no two samples closer than SEPARATION * spacing (the sampler keeps 0.55)


def nearest(queries, points, chunk=4000):
    """Distance from each query to its nearest point (scipy's KD-tree where installed, else chunked
    brute force; scipy is not a dependency of warpsph)."""
    try:
        from scipy.spatial import cKDTree
    except ImportError:
        cKDTree = None
    if cKDTree is not None:
        return cKDTree(points).query(queries)[0]
    out = np.empty(len(queries))
    p2 = np.einsum("ij,ij->i", points, points)
    for a in range(0, len(queries), chunk):
        q = queries[a:a + chunk]
        d2 = np.einsum("ij,ij->i", q, q)[:, None] + p2[None] - 2 * q @ points.T
        out[a:a + chunk] = np.sqrt(np.maximum(d2.min(axis=1), 0))
    return out


def separation(points, chunk=4000):
    try:
        from scipy.spatial import cKDTree
    except ImportError:
        cKDTree = None
    if cKDTree is not None:
        return float(cKDTree(points).query(points, 2)[0][:, 1].min())
    best = np.inf
    p2 = np.einsum("ij,ij->i", points, points)
    for a in range(0, len(points), chunk):
        q = points[a:a + chunk]
        d2 = np.einsum("ij,ij->i", q, q)[:, None] + p2[None] - 2 * q @ points.T
        d2[np.arange(len(q)), np.arange(a, a + len(q))] = np.inf
        best = min(best, float(np.sqrt(max(d2.min(), 0))))
    return best


def thin_and_sharp():
    """A plate 1 x 0.02 x 0.5 (thinner than the spacing) standing on a cube with 90-degree edges and
    corners, and a thin torus (minor radius 0.03 < spacing)."""
    plate = meshes.primitive_mesh("box", size=(1.0, 0.02, 0.5))
    cube = meshes.transformed(meshes.primitive_mesh("box", size=(0.4, 0.4, 0.4)), meshes.transform_matrix(translate=(0, 0.5, 0)))
    torus = meshes.transformed(meshes.primitive_mesh("torus", major_radius=0.3, minor_radius=0.03),
                               meshes.transform_matrix(translate=(0, -0.5, 0), rotate_euler_deg=(90, 0, 0)))
    return trimesh.util.concatenate([plate, cube, torus])


# ---------------------------------------------------------------------------------------------------


def test_primitives_are_watertight_with_the_right_size():
    box = meshes.primitive_mesh("box", size=(1.0, 2.0, 0.5))
    assert box.is_watertight and box.volume == pytest.approx(1.0) and box.area == pytest.approx(2 * (2 + 0.5 + 1))
    sphere = meshes.primitive_mesh("sphere", radius=0.5)
    assert sphere.is_watertight
    assert sphere.area == pytest.approx(4 * np.pi * 0.25, rel=0.01)
    assert sphere.volume == pytest.approx(4 / 3 * np.pi * 0.125, rel=0.01)
    cyl = meshes.primitive_mesh("cylinder", radius=0.2, height=1.0)
    assert cyl.is_watertight and cyl.volume == pytest.approx(np.pi * 0.04, rel=0.01)
    assert np.allclose(cyl.extents, [0.4, 0.4, 1.0], rtol=1e-3)  # axis along z
    cap = meshes.primitive_mesh("capsule", radius=0.2, height=1.0)  # total length along z
    assert cap.is_watertight and np.allclose(cap.extents, [0.4, 0.4, 1.0], rtol=1e-3)
    assert cap.volume == pytest.approx(np.pi * 0.04 * 0.6 + 4 / 3 * np.pi * 0.008, rel=0.01)
    torus = meshes.primitive_mesh("torus", major_radius=0.5, minor_radius=0.1)
    assert torus.is_watertight and torus.volume == pytest.approx(2 * np.pi**2 * 0.5 * 0.01, rel=0.01)


@pytest.mark.parametrize("kind,dims,key", [
    ("sphere", {"radius": 0.0}, "radius"),
    ("box", {"size": (1, -1, 1)}, "size"),
    ("cylinder", {"radius": 1.0, "height": -2.0}, "height"),
    ("torus", {"major_radius": 1.0, "minor_radius": 0.0}, "minor_radius"),
    ("cube", {"size": (1, 1, 1)}, "primitive"),
])
def test_bad_primitive_dimensions(kind, dims, key):
    with pytest.raises(MeshError) as e:
        meshes.primitive_mesh(kind, **dims)
    assert e.value.key == key and "\n" not in str(e.value)


def test_transform_conventions():
    rz = meshes.transform_matrix(rotate_axis_angle=(0, 0, 1, 90))
    assert np.allclose(rz[:3, :3] @ [1, 0, 0], [0, 1, 0])
    ez = meshes.transform_matrix(rotate_euler_deg=(0, 0, 90))
    assert np.allclose(ez, rz)
    # about x, then y, then z (fixed axes): x -> (x by 90 about y) -> -z; then 90 about z keeps -z
    e = meshes.transform_matrix(rotate_euler_deg=(90, 90, 0))
    assert np.allclose(e[:3, :3] @ [0, 1, 0], [1, 0, 0], atol=1e-12)  # y -x-> z -y-> x
    m = meshes.transform_matrix(translate=(1, 2, 3), rotate_axis_angle=(0, 0, 1, 90), scale=(2, 1, 1))
    assert np.allclose(m @ [1, 0, 0, 1], [1, 4, 3, 1])  # scale, then rotate, then translate
    box = meshes.transformed(meshes.primitive_mesh("box", size=(1, 1, 1)), m)
    assert np.allclose(box.bounds, [[0.5, 1, 2.5], [1.5, 3, 3.5]])
    with pytest.raises(MeshError) as err:
        meshes.transform_matrix(scale=0.0)
    assert err.value.key == "scale"
    with pytest.raises(MeshError):
        meshes.transform_matrix(scale=(1, -1, 1))
    with pytest.raises(MeshError):
        meshes.transform_matrix(rotate_axis_angle=(0, 0, 1, 10), rotate_euler_deg=(0, 0, 10))


@pytest.mark.parametrize("suffix", [".obj", ".stl", ".ply", ".off"])
def test_mesh_files_round_trip(tmp_path, suffix):
    source = meshes.primitive_mesh("box", size=(1, 2, 3))
    path = tmp_path / f"box{suffix}"
    source.export(path)
    loaded = meshes.load_mesh_file(path)
    assert loaded.is_watertight and loaded.volume == pytest.approx(6.0)


def test_bad_mesh_files_are_one_line_errors(tmp_path):
    garbage = tmp_path / "garbage.stl"
    garbage.write_bytes(b"\x00\x01 this is not a mesh \xff" * 3)
    empty = tmp_path / "empty.obj"
    empty.write_text("# nothing\nv 0 0 0\nv 1 0 0\n")
    flat = tmp_path / "flat.obj"
    flat.write_text("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n")
    for path in (tmp_path / "missing.obj", garbage, empty, flat, tmp_path / "mesh.xyz"):
        if path.suffix == ".xyz":
            path.write_text("1 2 3\n")
        with pytest.raises(MeshError) as e:
            meshes.load_mesh_file(path)
        assert e.value.key == "mesh" and "\n" not in str(e.value) and path.name in str(e.value), str(e.value)


@pytest.mark.parametrize("which", ["sphere", "thin and sharp"])
def test_samples_cover_the_surface_and_keep_apart(which):
    """No surface point farther than COVER spacing from a sample (200k random surface points) and no
    pair of samples closer than SEPARATION spacing."""
    s = 0.05
    mesh = meshes.primitive_mesh("sphere", radius=0.5) if which == "sphere" else thin_and_sharp()
    samples = meshes.sample_mesh_surface(mesh, s, seed=3)
    assert samples.dtype == np.float64 and samples.shape[1] == 3
    surface, _ = trimesh.sample.sample_surface(mesh, 200_000, seed=7)
    cover = nearest(surface, samples).max() / s
    sep = separation(samples) / s
    assert cover <= COVER, cover
    assert sep >= SEPARATION, sep
    # the samples lie on the surface
    if which == "sphere":
        assert np.allclose(np.linalg.norm(samples, axis=1), 0.5, atol=2e-3)
    # corners and edges of the cube and of the plate are covered too (random points rarely hit them)
    if which != "sphere":
        ends = np.array([[0.2, 0.7, 0.2], [-0.2, 0.3, -0.2], [0.5, 0.01, 0.25], [-0.5, -0.01, -0.25], [0.0, 0.7, 0.2]])
        assert nearest(ends, samples).max() <= COVER * s


def test_sampling_is_deterministic():
    mesh = thin_and_sharp()
    a = meshes.sample_mesh_surface(mesh, 0.05, seed=1)
    b = meshes.sample_mesh_surface(mesh, 0.05, seed=1)
    c = meshes.sample_mesh_surface(mesh, 0.05, seed=2)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_inner_layer_is_a_spacing_inside():
    s, R = 0.05, 0.5
    sphere = meshes.primitive_mesh("sphere", radius=R)
    one = meshes.sample_mesh_surface(sphere, s, layers=1, seed=0)
    two = meshes.sample_mesh_surface(sphere, s, layers=2, inward=True, seed=0)
    n = len(one)
    assert len(two) == 2 * n and np.array_equal(two[:n], one)
    assert np.allclose(np.linalg.norm(two[n:], axis=1), R - s, atol=2e-3)
    assert meshes.points_inside(sphere, two[n:]).all()
    out = meshes.sample_mesh_surface(sphere, s, layers=2, inward=False, seed=0)
    assert np.allclose(np.linalg.norm(out[n:], axis=1), R + s, atol=2e-3)
    box = meshes.primitive_mesh("box", size=(1.0, 0.6, 0.4))
    layered = meshes.sample_mesh_surface(box, s, layers=2, seed=0)
    inner = layered[len(layered) // 2:]
    assert meshes.points_inside(box, inner).all()
    # no inner point is deeper than a spacing under the faces
    depth = np.min(np.stack([0.5 - np.abs(inner[:, 0]), 0.3 - np.abs(inner[:, 1]), 0.2 - np.abs(inner[:, 2])]), axis=0)
    assert depth.max() == pytest.approx(s)
    # samples on an edge go in along the bisector, a spacing deep under both faces (a mitre)
    half = np.array([0.5, 0.3, 0.2])
    outer = layered[: len(layered) // 2]
    at = np.abs(np.abs(outer) - half) < 1e-12
    edge = at.sum(axis=1) == 2
    assert edge.sum() > 10
    expect = np.where(at[edge], -s * np.sign(outer[edge]), 0.0)
    assert np.allclose(inner[edge] - outer[edge], expect)


@pytest.mark.parametrize("which", ["sphere", "box"])
def test_points_inside_on_a_lattice(which):
    g = np.arange(-0.6, 0.6 + 1e-9, 0.025)
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    if which == "sphere":
        mesh = meshes.primitive_mesh("sphere", radius=0.5)
        r = np.linalg.norm(x, axis=1)
        ref, skip = r < 0.5, np.abs(r - 0.5) < 2e-3  # the icosphere is within 1.2e-3 of the sphere
    else:
        half = np.array([0.5, 0.3, 0.2])
        mesh = meshes.primitive_mesh("box", size=2 * half)
        ref = np.all(np.abs(x) < half, axis=1)
        skip = np.any(np.abs(np.abs(x) - half) < 1e-6, axis=1)
    inside = meshes.points_inside(mesh, x)
    assert skip.sum() < len(x) and ref.sum() > 1000
    assert np.array_equal(inside[~skip], ref[~skip])


def test_points_inside_refuses_open_meshes():
    box = meshes.primitive_mesh("box", size=(1, 1, 1))
    box.update_faces(np.arange(len(box.faces) - 1))
    with pytest.raises(MeshError, match="not watertight"):
        meshes.points_inside(box, np.zeros((1, 3)))


def test_damaged_cache_file_is_resampled(tmp_path, monkeypatch):
    """An empty (truncated) cache file is a miss, not a traceback: the surface is sampled again and the
    file rewritten with the same samples."""
    from warpsph.boundary import mesh as meshes

    monkeypatch.setenv("WARPSPH_CACHE", str(tmp_path))
    shape = meshes.primitive_mesh("box", size=(0.3, 0.3, 0.3))
    first, hit = meshes.cached_surface_samples(shape, 0.05)
    assert not hit
    (cached,) = list(tmp_path.rglob("*.npy"))
    cached.write_bytes(b"")
    again, hit = meshes.cached_surface_samples(shape, 0.05)
    assert not hit and np.array_equal(again, first)
    assert meshes.cached_surface_samples(shape, 0.05)[1]


@pytest.mark.parametrize("bad", ["wrong_shape", "wrong_dtype", "not_finite", "empty", "pickled_object"])
def test_cache_file_of_the_wrong_shape_is_resampled(bad, tmp_path, monkeypatch):
    """A cache file that loads but is not a finite (n, 3) float64 array (another shape, type, NaNs, no
    rows, a pickled object) is a miss: sampled again, the file replaced, the next call a hit."""
    from warpsph.boundary import mesh as meshes

    monkeypatch.setenv("WARPSPH_CACHE", str(tmp_path))
    shape = meshes.primitive_mesh("box", size=(0.3, 0.3, 0.3))
    first, _ = meshes.cached_surface_samples(shape, 0.05)
    (cached,) = list(tmp_path.rglob("*.npy"))
    wrong = {"wrong_shape": first.reshape(-1)[: 2 * (first.size // 2)].reshape(-1, 2), "wrong_dtype": first.astype(np.float32),
             "not_finite": np.where(np.arange(len(first))[:, None] == 3, np.nan, first), "empty": np.zeros((0, 3)),
             "pickled_object": np.array([{"x": 1}], dtype=object)}[bad]
    np.save(cached, wrong, allow_pickle=True)
    again, hit = meshes.cached_surface_samples(shape, 0.05)
    assert not hit and np.array_equal(again, first)
    assert np.array_equal(np.load(cached), first)
    assert meshes.cached_surface_samples(shape, 0.05)[1]
