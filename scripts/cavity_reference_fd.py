#!/usr/bin/env python3
"""A converged reference for the Re = 100 lid-driven cavity, to tell Ghia's own error from warpsph's.

Steady 2D Navier-Stokes in stream function-vorticity form on the unit square (lid y = 1 at U = 1 in +x,
u = psi_y, v = -psi_x, omega = -lap psi):

    lap psi = -omega,   nu lap omega = u omega_x + v omega_y,   psi = 0 on the walls,

second-order central differences on an N x N grid, Thom's wall vorticity (omega_wall = -2 psi_1 / d^2 on
the walls at rest, -2 (psi_1 + U d) / d^2 under the lid), Picard iterations (the convecting velocity of
the previous iterate, both equations in one sparse direct solve). Prints psi_min and the RMS difference
from Ghia, Ghia & Shin (1982) over their interior stations (u on x = 0.5, v on y = 0.5, bicubic
interpolation of the grid field) per N, and the difference between successive N (the discretisation
error falls 4x per halving of d). Needs scipy (`pip install -e .[analysis]`).

  python scripts/cavity_reference_fd.py --n 64 128
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from warpsph.data import read_reference  # noqa: E402


def solve_cavity(n: int, reynolds: float, lid: float = 1.0, tol: float = 1e-8, max_iterations: int = 200):
    """(psi, u, v) on the (n + 1) x (n + 1) grid nodes, indexed [x, y] [m^2/s, m/s], and the Picard iterations taken
    (until psi changes by less than tol max |psi|, or stops converging below 1e-6 max |psi|: round-off)."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    m, d, nu = n + 1, 1.0 / n, lid / reynolds
    index = np.arange(m * m).reshape(m, m)
    ix, iy = np.meshgrid(np.arange(m), np.arange(m), indexing="ij")
    inner = (ix > 0) & (ix < n) & (iy > 0) & (iy < n)
    i, j = ix[inner], iy[inner]

    def psi_at(a, b):
        return index[a, b]

    def omega_at(a, b):
        return m * m + index[a, b]

    psi, last_change = np.zeros((m, m)), np.inf
    for iteration in range(1, max_iterations + 1):
        u, v = np.zeros((m, m)), np.zeros((m, m))
        u[1:-1, 1:-1] = (psi[1:-1, 2:] - psi[1:-1, :-2]) / (2 * d)
        v[1:-1, 1:-1] = -(psi[2:, 1:-1] - psi[:-2, 1:-1]) / (2 * d)
        rows, cols, vals, rhs = [], [], [], np.zeros(2 * m * m)

        def add(r, c, x):
            rows.append(np.atleast_1d(r))
            cols.append(np.atleast_1d(c))
            vals.append(np.broadcast_to(x, np.atleast_1d(r).shape).astype(float))

        r = psi_at(i, j)  # lap psi + omega = 0
        for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            add(r, psi_at(i + di, j + dj), 1 / d**2)
        add(r, r, -4 / d**2)
        add(r, omega_at(i, j), 1.0)
        add(psi_at(ix[~inner], iy[~inner]), psi_at(ix[~inner], iy[~inner]), 1.0)  # psi = 0 on the walls
        r, ui, vi = omega_at(i, j), u[i, j], v[i, j]  # nu lap omega - u omega_x - v omega_y = 0
        add(r, omega_at(i + 1, j), nu / d**2 - ui / (2 * d))
        add(r, omega_at(i - 1, j), nu / d**2 + ui / (2 * d))
        add(r, omega_at(i, j + 1), nu / d**2 - vi / (2 * d))
        add(r, omega_at(i, j - 1), nu / d**2 + vi / (2 * d))
        add(r, r, -4 * nu / d**2)
        sides = (((iy == 0), (0, 1)), ((iy == n), (0, -1)), ((ix == 0), (1, 0)), ((ix == n), (-1, 0)))
        corner = ((ix == 0) | (ix == n)) & ((iy == 0) | (iy == n))
        for wall, (di, dj) in sides:  # Thom: omega_w + 2 psi_1 / d^2 = -2 U_w / d
            a, b = ix[wall & ~corner], iy[wall & ~corner]
            r = omega_at(a, b)
            add(r, r, 1.0)
            add(r, psi_at(a + di, b + dj), 2 / d**2)
            if dj == -1:
                rhs[r] = -2 * lid / d
        add(omega_at(ix[corner], iy[corner]), omega_at(ix[corner], iy[corner]), 0.0 * ix[corner] + 1.0)  # unused by the stencils
        matrix = sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(2 * m * m, 2 * m * m))
        new = spla.spsolve(matrix, rhs)[: m * m].reshape(m, m)
        change, psi = float(np.abs(new - psi).max()), new
        scale = max(float(np.abs(psi).max()), 1e-300)
        if change < tol * scale or (change < 1e-6 * scale and change >= last_change):  # converged, or at round-off
            break
        last_change = change
    u = np.gradient(psi, d, axis=1, edge_order=2)
    v = -np.gradient(psi, d, axis=0, edge_order=2)
    return psi, u, v, iteration


def ghia_stations(reynolds: int):
    """((y, u_Ghia), (x, v_Ghia)) at Ghia's interior stations."""
    ref_u, ref_v = read_reference(f"ghia_re{reynolds}_u"), read_reference(f"ghia_re{reynolds}_v")
    iu = (ref_u["y"] > 0) & (ref_u["y"] < 1)
    iv = (ref_v["x"] > 0) & (ref_v["x"] < 1)
    return (ref_u["y"][iu], ref_u["u"][iu]), (ref_v["x"][iv], ref_v["v"][iv])


def main() -> int:
    from scipy.interpolate import RectBivariateSpline

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, nargs="+", default=[64, 128], help="grid cells per side")
    ap.add_argument("--reynolds", type=int, default=100, choices=(100,), help="Re = U L / nu (Ghia's table at 100)")
    a = ap.parse_args()
    (y, ug), (x, vg) = ghia_stations(a.reynolds)
    rms = lambda e: float(np.sqrt(np.mean(np.square(e))))  # noqa: E731
    previous = None
    for n in a.n:
        psi, u, v, iterations = solve_cavity(n, a.reynolds)
        g = np.linspace(0.0, 1.0, n + 1)
        us = RectBivariateSpline(g, g, u).ev(np.full_like(y, 0.5), y)
        vs = RectBivariateSpline(g, g, v).ev(x, np.full_like(x, 0.5))
        k = np.unravel_index(np.argmin(psi), psi.shape)
        line = (f"N = {n}: {iterations} Picard iterations; psi_min {psi[k]:.5f} at ({g[k[0]]:.3f}, {g[k[1]]:.3f}); "
                f"minus Ghia: u RMS {rms(us - ug):.4f} U, v RMS {rms(vs - vg):.4f} U")
        if previous is not None:
            line += f"; minus N = {previous[0]}: u RMS {rms(us - previous[1]):.4f} U, v RMS {rms(vs - previous[2]):.4f} U"
        print(line, flush=True)
        print("  u - u_Ghia at y = " + " ".join(f"{a_:.3f}:{e:+.4f}" for a_, e in zip(y, us - ug)))
        print("  v - v_Ghia at x = " + " ".join(f"{a_:.3f}:{e:+.4f}" for a_, e in zip(x, vs - vg)))
        previous = (n, us, vs)
    return 0


if __name__ == "__main__":
    sys.exit(main())
