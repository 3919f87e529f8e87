"""SPH interpolation of particle fields at arbitrary points (for validation profiles and plots)."""
from __future__ import annotations

import numpy as np

from .sph import cubic_w_numpy


def interpolate(points, positions, values, *, mass, density, h: float, dimension: int, order: int = 0) -> np.ndarray:
    """SPH interpolation of a particle field at points.

    order 0: Shepard-normalised f(p) = sum_j V_j f_j W(p - x_j) / sum_j V_j W(p - x_j).
    order 1: moving least squares with the same weights (Dilts 1999): f(p) = a where (a, b) minimise
      sum_j V_j W(p - x_j) (f_j - a - b . (x_j - p))^2. Exact for linear fields, also where the kernel
      support is cut by a wall, where the Shepard average is biased towards the interior values.
      Falls back to order 0 where the particles near p do not span the d dimensions.
    points (k, 3) [m]; positions (n, 3); values (n,) or (n, c); mass scalar or (n,); density (n,).
    Points with no particle within h get NaN.
    """
    if order not in (0, 1):
        raise ValueError(f"order must be 0 or 1, not {order!r}")
    points = np.atleast_2d(np.asarray(points, dtype=np.float64))
    x = np.asarray(positions, dtype=np.float64)
    f = np.asarray(values, dtype=np.float64)
    vol = np.broadcast_to(np.asarray(mass, dtype=np.float64), (len(x),)) / np.asarray(density, dtype=np.float64)
    k, j, r = pairs_within(points, x, h, dimension)
    return _fit(points, x, f, vol, k, j, r, h, dimension, order)


def _fit(points, x, f, vol, k, j, r, h: float, dimension: int, order: int) -> np.ndarray:
    """Value at every point k of the fit (order 0: Shepard average, 1: MLS linear) of values f (n, ...)
    at x (n, 3), weighted V_j W(r), over the pairs (k, j, r); NaN without weight; order 1 falls back to
    0 where the point's particles do not span d."""
    w = vol[j] * cubic_w_numpy(r, h, dimension)
    flat = f.reshape(len(x), int(np.prod(f.shape[1:])))  # (n, components)
    weight = np.bincount(k, weights=w, minlength=len(points))
    total = np.stack([np.bincount(k, weights=w * flat[j, c], minlength=len(points)) for c in range(flat.shape[1])], axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(weight[:, None] > 0, total / weight[:, None], np.nan)
    if order == 1:
        basis = np.c_[np.ones(len(k)), (x[j] - points[k])[:, :dimension] / h]  # scaled for conditioning
        nb = dimension + 1
        moment = np.stack([np.bincount(k, weights=w * basis[:, a] * basis[:, b], minlength=len(points))
                           for a in range(nb) for b in range(nb)], axis=1).reshape(-1, nb, nb)
        rhs = np.stack([np.stack([np.bincount(k, weights=w * basis[:, a] * flat[j, c], minlength=len(points))
                                  for c in range(flat.shape[1])], axis=1) for a in range(nb)], axis=1)  # (k, nb, c)
        ok = weight > 0
        ok[ok] = np.linalg.cond(moment[ok]) < 1e8
        if ok.any():
            out[ok] = np.linalg.solve(moment[ok], rhs[ok])[:, 0, :]
    return out.reshape((len(points),) + f.shape[1:])


def pairs_within(points, positions, h: float, dimension: int):
    """All (point k, particle j, distance r) with |points_k - positions_j| < h, found through cells of
    size h (the 3^d cells around each point); points (k, 3), positions (n, 3) [m]."""
    d = dimension
    if len(points) == 0 or len(positions) == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty, np.zeros(0)
    lo = np.minimum(points[:, :d].min(axis=0), positions[:, :d].min(axis=0)) - h
    cell_j = np.floor((positions[:, :d] - lo) / h).astype(np.int64)
    cell_k = np.floor((points[:, :d] - lo) / h).astype(np.int64)
    dims = np.maximum(cell_j.max(axis=0), cell_k.max(axis=0)) + 3
    strides = np.cumprod(np.r_[1, dims[:-1]])
    key_j = cell_j @ strides
    order = np.argsort(key_j, kind="stable")
    sorted_keys = key_j[order]
    ks, js = [], []
    for offset in np.stack(np.meshgrid(*[[-1, 0, 1]] * d, indexing="ij"), -1).reshape(-1, d):
        key = (cell_k + offset) @ strides
        first = np.searchsorted(sorted_keys, key, side="left")
        count = np.searchsorted(sorted_keys, key, side="right") - first
        kk = np.repeat(np.arange(len(points)), count)
        start = np.repeat(first - np.cumsum(count) + count, count)  # each run's first index, repeated
        ks.append(kk)
        js.append(order[start + np.arange(len(kk))])
    k, j = np.concatenate(ks), np.concatenate(js)
    r = np.linalg.norm(positions[j] - points[k], axis=1)
    near = r < h
    return k[near], j[near], r[near]


def velocity_scatter(positions, velocities, *, mass, density, h: float, dimension: int, lo=None, hi=None) -> float:
    """Particle velocity noise [m/s]: RMS over particles of |v_i - a_i|, where a_i is the first-order
    MLS fit (as `interpolate(..., order=1)`) at x_i of the velocities of i's neighbours within h, i left
    out. Zero for any linear velocity field; for a smooth flow it measures the scatter of the particles
    about the local mean flow. Only particles inside the box [lo, hi] count (e.g. farther than h from
    the walls); positions (n, 3) [m], velocities (n, 3) [m/s], mass scalar or (n,), density (n,).
    Neighbours are found without periodic images: in a periodic box keep [lo, hi] h away from its faces."""
    x = np.asarray(positions, dtype=np.float64)
    v = np.asarray(velocities, dtype=np.float64)
    vol = np.broadcast_to(np.asarray(mass, dtype=np.float64), (len(x),)) / np.asarray(density, dtype=np.float64)
    inside = np.ones(len(x), dtype=bool)
    if lo is not None:
        inside &= np.all(x[:, :dimension] >= np.asarray(lo, dtype=np.float64)[:dimension], axis=1)
    if hi is not None:
        inside &= np.all(x[:, :dimension] <= np.asarray(hi, dtype=np.float64)[:dimension], axis=1)
    centres = np.flatnonzero(inside)
    k, j, r = pairs_within(x[centres], x, h, dimension)
    others = j != centres[k]  # i left out of its own fit
    fit = _fit(x[centres], x, v, vol, k[others], j[others], r[others], h, dimension, 1)
    squares = np.sum((v[centres] - fit) ** 2, axis=1)
    squares = squares[np.isfinite(squares)]
    return float(np.sqrt(np.mean(squares))) if len(squares) else float("nan")


GHIA_REYNOLDS = (100, 1000)
"""Reynolds numbers of the shipped Ghia, Ghia & Shin (1982) tables (warpsph/data/ghia_re*_{u,v}.csv)."""


def cavity_centerline_profiles(sim, order: int = 1, reynolds: int = 100):
    """Lid-driven cavity (unit square) profiles at the interior stations of Ghia, Ghia & Shin (1982) at
    Re = reynolds (one of GHIA_REYNOLDS): ((y, u(0.5, y), u_Ghia), (x, v(x, 0.5), v_Ghia)), velocities
    [m/s], interpolated from the fluid particles of `sim` with `interpolate(..., order=order)`."""
    from .data import read_reference

    if reynolds not in GHIA_REYNOLDS:
        raise ValueError(f"Ghia's tables are for Re = {GHIA_REYNOLDS}, not {reynolds}")
    f = sim.fluid_numpy()
    ref_u, ref_v = read_reference(f"ghia_re{reynolds}_u"), read_reference(f"ghia_re{reynolds}_v")
    iu = (ref_u["y"] > 0) & (ref_u["y"] < 1)
    iv = (ref_v["x"] > 0) & (ref_v["x"] < 1)
    y, x = ref_u["y"][iu], ref_v["x"][iv]
    kw = dict(mass=f["mass"], density=f["density"], h=sim.model.support_radius, dimension=2, order=order)
    u = interpolate(np.c_[np.full_like(y, 0.5), y, np.zeros_like(y)], f["position"], f["velocity"][:, 0], **kw)
    v = interpolate(np.c_[x, np.full_like(x, 0.5), np.zeros_like(x)], f["position"], f["velocity"][:, 1], **kw)
    return (y, u, ref_u["u"][iu]), (x, v, ref_v["v"][iv])


def stream_function(positions, u, *, mass, density, h: float, n: int = 41, order: int = 0, lid_speed: float | None = None):
    """Stream function psi(x, y) = int_0^y u dy' [m^2/s] of a unit-square cavity on an n x n grid
    (X, Y, psi, each (n, n), indexed [x, y]) from particle velocities u (k,) [m/s] at positions (k, 3),
    interpolated with `interpolate(..., order=order)`; with lid_speed [m/s] the wall rows get their
    exact u (0 at y = 0, lid_speed at y = 1)."""
    g = np.linspace(0.0, 1.0, n)
    X, Y = np.meshgrid(g, g, indexing="ij")
    pts = np.c_[X.ravel(), Y.ravel(), np.zeros(X.size)]
    ug = interpolate(pts, positions, u, mass=mass, density=density, h=h, dimension=2, order=order).reshape(n, n)
    ug = np.nan_to_num(ug)
    if lid_speed is not None:
        ug[:, 0], ug[:, -1] = 0.0, lid_speed
    psi = np.concatenate([np.zeros((n, 1)), np.cumsum(0.5 * (ug[:, 1:] + ug[:, :-1]) * np.diff(g), axis=1)], axis=1)
    return X, Y, psi


def cavity_stream_function(sim, n: int = 41, order: int = 0, lid_speed: float | None = None):
    """`stream_function` of the fluid particles of `sim` (X, Y, psi on an n x n grid) [m^2/s]."""
    f = sim.fluid_numpy()
    return stream_function(f["position"], f["velocity"][:, 0], mass=f["mass"], density=f["density"],
                           h=sim.model.support_radius, n=n, order=order, lid_speed=lid_speed)


def surge_front(position, radius: float, *, min_layers: int = 2, floor: float = 0.0, axis: int = 0, up: int = 1) -> float:
    """The surge front of a collapsing column [m]: the farthest x (along `axis`) where the fluid is at least
    `min_layers` particles high, the top of the fluid in a column of width 2r being above floor + min_layers 2r,
    plus r (the particle's extent); a single leading particle or a thin sheet does not count. position (n, 3)."""
    x = np.asarray(position, dtype=np.float64)
    spacing = 2.0 * radius
    bins = np.floor(x[:, axis] / spacing).astype(np.int64)
    top = x[:, up] + radius - floor
    order = np.argsort(bins)
    b, t = bins[order], top[order]
    starts = np.r_[0, np.flatnonzero(np.diff(b)) + 1]
    heights = np.maximum.reduceat(t, starts)
    thick = b[starts][heights >= min_layers * spacing - 1e-9 * spacing]
    if len(thick) == 0:
        return float("nan")
    far = thick.max()
    return float(x[bins == far, axis].max() + radius)


def fit_time_shift(t_sim, z_sim, t_ref, z_ref, *, shifts=None) -> tuple[float, np.ndarray]:
    """The time shift dT that best aligns a simulated front z_sim(t_sim) with reference data z_ref(t_ref):
    least squares of the relative error (z_sim(t_ref - dT) - z_ref) / z_ref over the reference points, on a
    grid of dT (default -0.5 .. 1.0 in steps of 0.001, in the units of t). Returns (dT, relative errors)."""
    t_sim, z_sim = np.asarray(t_sim, float), np.asarray(z_sim, float)
    t_ref, z_ref = np.asarray(t_ref, float), np.asarray(z_ref, float)
    shifts = np.arange(-0.5, 1.0 + 5e-4, 1e-3) if shifts is None else np.asarray(shifts, float)
    best, best_cost = 0.0, np.inf
    for d in shifts:
        rel = (np.interp(t_ref - d, t_sim, z_sim) - z_ref) / z_ref
        cost = float(np.sum(rel * rel))
        if cost < best_cost:
            best, best_cost = float(d), cost
    return best, (np.interp(t_ref - best, t_sim, z_sim) - z_ref) / z_ref
