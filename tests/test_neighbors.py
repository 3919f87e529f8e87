"""CSR neighbour lists (warpsph.neighbors.NeighborList) against an O(n^2) brute-force search.

The list of query i holds every point j with |x_ij| < h, x_ij = x_i - x_j taken as the minimum image on
periodic axes (x_ij <- x_ij - P round(x_ij / P)), self excluded when asked; per pair it stores x_ij,
W(|x_ij|) and gradW_ij. Positions are float32 (Warp) and the reference is float64, so pairs whose distance
lies within 1e-5 h of h are ambiguous and left out of the comparison (at most a few with these seeds; the
count is asserted small).
"""
import numpy as np
import pytest
import warp as wp

from warpsph.neighbors import NeighborList
from warpsph.sph import cubic_w_numpy, kernel_normalisation, kernel_params

H = 0.15  # support radius [m]; the periodic lengths (1 m) exceed 2h, so no pair has two images within h
LO = (0.0, 0.0, 0.0)
HI = (1.0, 1.0, 1.0)
AMBIGUOUS = 1e-5  # relative band around h left out of the comparison

wp.init()  # wp.HashGrid (inside NeighborList) needs an initialised runtime; Simulation does this itself


def random_points(n, d, periodic, seed):
    """n points in [0, 1)^d (z = 0 in 2D), float32, plus points exactly on / just inside the faces and corners,
    and (non-periodic only) a few outside the domain box (spray)."""
    rng = np.random.default_rng(seed)
    x = rng.random((n, 3)).astype(np.float32)
    faces = []
    eps = np.float32(1e-6)
    for a in range(d):
        for value in (0.0, eps, 1.0 - eps, 0.5 * H, 1.0 - 0.5 * H):
            p = rng.random(3).astype(np.float32)
            p[a] = value
            faces.append(p)
    corner = np.full(3, 1.0 - eps, dtype=np.float32)
    faces += [np.zeros(3, dtype=np.float32), corner, np.where(np.arange(3) % 2 == 0, 0.0, 1.0 - eps).astype(np.float32)]
    x = np.concatenate([x, np.array(faces, dtype=np.float32)])
    if not any(periodic):
        x = np.concatenate([x, np.array([[-0.3, 0.5, 0.5], [1.2, 1.05, 0.4], [1.1, 1.1, 1.1]], dtype=np.float32)])
    if d == 2:
        x[:, 2] = 0.0
    return x


def min_image(d, period):
    d = d.copy()
    for a in range(3):
        if period[a] > 0:
            d[..., a] -= period[a] * np.round(d[..., a] / period[a])
    return d


def grad_numpy(x, h, dim):
    """Analytic grad_i W for x = x_i - x_j, float64 (the formula of docs/methods.md; test_kernel checks it by FD)."""
    k = kernel_normalisation(h, dim)
    r = np.linalg.norm(x, axis=-1)
    q = r / h
    dwdq = np.where(q <= 0.5, k * (18 * q * q - 12 * q), np.where(q <= 1.0, -6 * k * (1 - q) ** 2, 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(r[..., None] > 1e-9 * h, x * (dwdq / (h * r))[..., None], 0.0)


def brute_force(query, points, period, h, exclude_self):
    """{(i, j)} with |x_ij| < h (minimum image) and the set of ambiguous pairs (| |x_ij| - h | < 1e-5 h)."""
    d = min_image(query.astype(np.float64)[:, None, :] - points.astype(np.float64)[None, :, :], period)
    r = np.linalg.norm(d, axis=-1)
    inside = r < h
    band = np.abs(r - h) < AMBIGUOUS * h
    if exclude_self:
        np.fill_diagonal(inside, False)
        np.fill_diagonal(band, False)
    return set(zip(*np.nonzero(inside))), set(zip(*np.nonzero(band)))


def build(query, points, *, d, period, exclude_self, stride=None, nl=None):
    kp = kernel_params(H, d, period)
    if nl is None:
        nl = NeighborList(h=H, lo=LO, hi=HI, period=period, device="cpu", exclude_self=exclude_self, dimension=d, kernel=kp)
    if stride is not None:
        nl.stride = stride
    nl.build(wp.array(query, dtype=wp.vec3, device="cpu"), wp.array(points, dtype=wp.vec3, device="cpu"))
    return nl


def csr(nl, n):
    off = nl.offsets.numpy()
    assert off.shape == (n + 1,) and off[0] == 0 and np.all(np.diff(off) >= 0)
    total = int(off[-1])
    assert nl.total == total
    i = np.repeat(np.arange(n), np.diff(off))
    return i, nl.indices.numpy()[:total], nl.pair_grad.numpy()[:total].astype(np.float64)


def check_against_brute_force(nl, query, points, *, d, period, exclude_self):
    n = len(query)
    i, j, pg = csr(nl, n)
    pairs = list(zip(i.tolist(), j.tolist()))
    assert len(pairs) == len(set(pairs)), "a pair is listed twice"
    expected, ambiguous = brute_force(query, points, period, H, exclude_self)
    assert len(ambiguous) <= 10
    got = set(pairs)
    assert got - ambiguous == expected - ambiguous, (
        f"missing {sorted(expected - got - ambiguous)[:5]}, extra {sorted(got - expected - ambiguous)[:5]}")
    # per-pair data: gradW of the minimum-image x_ij (float32 positions of O(1 m))
    ref = min_image(query.astype(np.float64)[i] - points.astype(np.float64)[j], period)
    assert np.all(np.linalg.norm(ref, axis=1) < H * (1 + AMBIGUOUS))
    k = kernel_normalisation(H, d)
    np.testing.assert_allclose(pg, grad_numpy(ref, H, d), rtol=0, atol=1e-4 * k / H)
    if d == 2:
        np.testing.assert_array_equal(pg[:, 2], 0.0)
    return len(pairs)


CASES = [
    (2, (0.0, 0.0, 0.0)),
    (2, (1.0, 0.0, 0.0)),
    (2, (1.0, 1.0, 0.0)),
    (3, (0.0, 0.0, 0.0)),
    (3, (0.0, 1.0, 0.0)),
    (3, (1.0, 1.0, 1.0)),
]


@pytest.mark.parametrize("d,period", CASES)
def test_self_list_equals_brute_force(d, period):
    """Fluid->fluid list (exclude_self): CSR pairs = brute-force pairs, minimum image on periodic axes,
    including points on and 1e-6 m inside the faces; pair_grad equals gradW of the minimum-image x_ij."""
    x = random_points(400 if d == 2 else 1500, d, [p > 0 for p in period], seed=d * 10 + int(sum(period)))
    nl = build(x, x, d=d, period=period, exclude_self=True)
    pairs = check_against_brute_force(nl, x, x, d=d, period=period, exclude_self=True)
    assert pairs > 10 * len(x)  # the test has substance: ~ n pi h^2 (2D) or 4/3 pi h^3 n (3D) neighbours each
    if any(p > 0 for p in period):
        # the wrap is exercised: some listed pair is farther than h directly (so only its minimum image
        # is a neighbour) and has the gradient of the minimum image (checked above), not zero
        i, j, pg = csr(nl, len(x))
        direct = np.linalg.norm(x[i].astype(np.float64) - x[j].astype(np.float64), axis=1)
        wrapped = direct > 0.5
        assert np.any(wrapped) and np.all(np.linalg.norm(pg[wrapped], axis=1) > 0.0)


@pytest.mark.parametrize("d,period", [(2, (1.0, 0.0, 0.0)), (3, (1.0, 1.0, 1.0)), (3, (0.0, 0.0, 0.0))])
def test_cross_list_equals_brute_force(d, period):
    """Fluid->boundary list (query != points, self not excluded: index i of the query is unrelated to point i)."""
    q = random_points(300, d, [p > 0 for p in period], seed=7)
    b = random_points(500, d, [p > 0 for p in period], seed=8)
    nl = build(q, b, d=d, period=period, exclude_self=False)
    check_against_brute_force(nl, q, b, d=d, period=period, exclude_self=False)


@pytest.mark.parametrize("d,period", [(2, (1.0, 1.0, 0.0)), (3, (0.0, 1.0, 0.0))])
def test_tiny_stride_grows(d, period):
    """A list whose per-particle stride is far too small (2) grows it (stride >= largest count) and still
    equals brute force; rebuilding the same list for a larger point set (new offsets, more pairs) also does."""
    x = random_points(300 if d == 2 else 800, d, [p > 0 for p in period], seed=11)
    nl = build(x, x, d=d, period=period, exclude_self=True, stride=2)
    counts = np.diff(nl.offsets.numpy())
    assert counts.max() > 2
    assert nl.stride >= counts.max()
    check_against_brute_force(nl, x, x, d=d, period=period, exclude_self=True)
    y = random_points(2 * len(x), d, [p > 0 for p in period], seed=12)
    nl = build(y, y, d=d, period=period, exclude_self=True, nl=nl)
    check_against_brute_force(nl, y, y, d=d, period=period, exclude_self=True)


def test_empty_point_set():
    """No points (a scene without walls has an empty boundary set): every query has an empty list."""
    q = random_points(50, 3, [False] * 3, seed=1)
    nl = build(q, np.zeros((0, 3), dtype=np.float32), d=3, period=(0.0, 0.0, 0.0), exclude_self=False)
    np.testing.assert_array_equal(nl.offsets.numpy(), 0)


@pytest.mark.parametrize("d", [2, 3])
def test_masked_wall_list_equals_brute_force(d):
    """Walls are static, so the fluid->wall list skips queries from cells that no wall point can reach
    (mark_reachable_cells); the list must still equal brute force, including points outside the domain."""
    period = (0.0, 0.0, 0.0)
    q = random_points(400, d, [False] * 3, seed=21)
    walls = random_points(600, d, [False] * 3, seed=22)
    walls = walls[walls[:, 0] < 0.3]  # a wall region on one side: most queries are far from it
    kp = kernel_params(H, d, period)
    nl = NeighborList(h=H, lo=LO, hi=HI, period=period, device="cpu", exclude_self=False, dimension=d, kernel=kp)
    wa = wp.array(walls, dtype=wp.vec3, device="cpu")
    nl.mark_reachable_cells(wa)
    assert nl.near_dims[0] > 0 and 0 < nl.near.numpy().mean() < 1
    nl.build(wp.array(q, dtype=wp.vec3, device="cpu"), wa)
    check_against_brute_force(nl, q, walls, d=d, period=period, exclude_self=False)


@pytest.mark.parametrize("d", [2, 3])
def test_cell_list_keeps_pairs_outside_the_box(d):
    """A box without periodic axes is searched with the cell list (cells of width h, points outside the
    box binned into its edge cells): a cluster of points beyond the box (up to 3 h out,
    past a corner) and the points near that face must still give the brute-force pairs, inside, across the
    face and among themselves. A periodic box is searched with the hash grid."""
    rng = np.random.default_rng(31 + d)
    inside = random_points(300, d, [False] * 3, seed=30 + d)
    cluster = (np.array([1.0, 1.0, 1.0]) + rng.random((120, 3)) * 3 * H).astype(np.float32)  # beyond the +x, +y, +z corner
    x = np.concatenate([inside, cluster])
    if d == 2:
        x[:, 2] = 0.0
    nl = build(x, x, d=d, period=(0.0, 0.0, 0.0), exclude_self=True)
    assert nl.cells is not None and nl.grid is None
    pairs = check_against_brute_force(nl, x, x, d=d, period=(0.0, 0.0, 0.0), exclude_self=True)
    assert pairs > 2 * len(cluster)  # the outside points do have neighbours among themselves
    periodic = build(inside, inside, d=d, period=(1.0, 0.0, 0.0), exclude_self=True)
    assert periodic.cells is None and periodic.grid is not None


def test_cell_list_gives_the_hash_grid_lists():
    """The cell list visits cells, and the points of a cell, in the hash grid's order, so the CSR lists (and
    every sum over them) equal the hash grid's entry for entry, not just as sets."""
    import warpsph.neighbors as neighbors

    x = random_points(1500, 3, [False] * 3, seed=41)
    cells = build(x, x, d=3, period=(0.0, 0.0, 0.0), exclude_self=True)
    saved = neighbors.MAX_LIST_CELLS
    try:
        neighbors.MAX_LIST_CELLS = 0  # every box too large for a cell list: the hash grid
        grid = build(x, x, d=3, period=(0.0, 0.0, 0.0), exclude_self=True)
    finally:
        neighbors.MAX_LIST_CELLS = saved
    assert cells.cells is not None and grid.cells is None
    np.testing.assert_array_equal(cells.offsets.numpy(), grid.offsets.numpy())
    total = int(cells.offsets.numpy()[-1])
    np.testing.assert_array_equal(cells.indices.numpy()[:total], grid.indices.numpy()[:total])
