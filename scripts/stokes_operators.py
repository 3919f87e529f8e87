#!/usr/bin/env python3
"""How much of the cavity error is the particle arrangement? Steady Stokes flow on frozen particles.

Assembles warpsph's discrete operators for the lid-driven cavity as one sparse linear system and
solves it directly (no time stepping, no solver tolerance):

    nu L(v) - G(kappa) = 0,   D(v) = 0

- L: the viscosity of scenes/lid_driven_cavity_2d.toml, "standard" (docs/methods.md) or "consistent"
  (warpsph/forces/viscosity.py), walls at their Adami velocity 2 v_wall - v~_b;
- G: the DFSPH pressure acceleration sum_j m (kappa_i + kappa_j) gradW_ij + sum_b psi_b kappa_i gradW_ib;
- D: the DFSPH density rate sum_j m (v_i - v_j) . gradW_ij + sum_b psi_b (v_i - dx_b/dt) . gradW_ib,
  walls at rest (the lid's particles stay in place; `sph.density_rate`);

on the start lattice at several resolutions, on the lattice jittered by a fraction of the spacing,
and on that jittered set after repeated shifting passes at rest, dx = -s h^2 grad C (the step of
warpsph/shifting.py with A h |v|_max dt = s h^2, which at rest would not move). It prints
the primary vortex's stream-function minimum psi_min / (U L) (first-order MLS, as
scripts/validate_cavity.py) against Stokes flow's -0.1000 (a finite-difference biharmonic
solution gives -0.0996 at 32 x 32 and -0.1000 at 64 x 64). Stokes flow does not depend on nu, so
every deviation is the discretisation's.

  python scripts/stokes_operators.py            (needs scipy: pip install -e ".[analysis]"; about 1 min)

The operators are re-assembled here with numpy from the formulas in the module docstrings; the
kernel and the boundary particles (positions, Akinci volumes) come from warpsph itself.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

try:
    import scipy.sparse as sp
    import scipy.sparse.linalg as spl
    from scipy.spatial import cKDTree
except ImportError:  # pragma: no cover - optional extra
    sys.exit("stokes_operators.py needs scipy: python -m pip install -e \".[analysis]\"")

import warpsph  # noqa: E402
from warpsph.probes import stream_function  # noqa: E402
from warpsph.sph import cubic_w_numpy, kernel_normalisation  # noqa: E402

STOKES_PSI_MIN = -0.1000


def grad_w(x: np.ndarray, h: float) -> np.ndarray:
    """Cubic spline gradient gradW(x) [1/m^3] for 2D displacements x (k, 2), as `sph.cubic_grad`."""
    k = kernel_normalisation(h, 2)
    r = np.linalg.norm(x, axis=1)
    q = r / h
    dw = np.where(q <= 0.5, k * (18 * q * q - 12 * q), np.where(q <= 1.0, -6 * k * (1 - q) ** 2, 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        return x * np.where(r > 1e-12 * h, dw / (h * r), 0.0)[:, None]


def cavity(radius: float) -> dict:
    """The cavity scene's start lattice, boundary particles and constants at particle radius r [m]."""
    scene = warpsph.load_scene(ROOT / "scenes" / "lid_driven_cavity_2d.toml", overrides=[f"simulation.particle_radius={radius}"])
    sim = warpsph.Simulation(scene)
    m = sim.model
    return dict(x=sim.fluid_numpy()["position"][:, :2].astype(np.float64), xb=m.boundary_position.numpy()[:, :2].astype(np.float64),
                vb=m.boundary_velocity.numpy()[:, :2].astype(np.float64), psi=m.boundary_psi.numpy().astype(np.float64),
                h=m.support_radius, mass=m.particle_mass, rho0=m.rest_density, spacing=m.spacing,
                lid=float(np.abs(m.boundary_velocity.numpy()[:, 0]).max()))


def pairs(c: dict, x: np.ndarray):
    """Fluid->fluid and fluid->boundary pairs within h: (i, j over fluid + boundary, x_ij, gradW_ij, W_ij)."""
    n, h = len(x), c["h"]
    ff = cKDTree(x).query_pairs(h, output_type="ndarray")
    ff = np.r_[ff, ff[:, ::-1]]
    near = cKDTree(c["xb"]).query_ball_point(x, h)
    fi = np.repeat(np.arange(n), [len(a) for a in near])
    fb = np.concatenate([np.asarray(a, dtype=int) for a in near])
    i, j = np.r_[ff[:, 0], fi], np.r_[ff[:, 1], n + fb]
    xij = x[i] - np.r_[x, c["xb"]][j]
    return i, j, xij, grad_w(xij, h), cubic_w_numpy(np.linalg.norm(xij, axis=1), h, 2)


def solve_stokes(c: dict, x: np.ndarray, operator: str, nu: float = 0.01):
    """Velocities (n, 2) [m/s] and densities (n,) of the discrete steady Stokes cavity on particles x."""
    n, nb, h, mass, rho0 = len(x), len(c["xb"]), c["h"], c["mass"], c["rho0"]
    i, j, xij, g, w = pairs(c, x)
    wall = j >= n
    b = np.where(wall, j - n, 0)
    weight = np.where(wall, c["psi"][b], mass)  # m_j or psi_b [kg]
    rho = np.full(n, mass * cubic_w_numpy(0.0, h, 2))
    np.add.at(rho, i, weight * w)
    vol = np.where(wall, c["psi"][b] / rho0, mass / rho[np.where(wall, 0, j)])
    # wall velocities for the viscosity: 2 v_wall - Shepard(v fluid) where fluid is near (Adami 2012)
    wsum = np.bincount(b[wall], weights=w[wall], minlength=nb)
    near = wsum > 0
    shepard = sp.csr_matrix((w[wall] / np.maximum(wsum[b[wall]], 1e-30), (b[wall], i[wall])), shape=(nb, n))
    ghost_const = np.where(near[:, None], 2.0 * c["vb"], c["vb"])
    to_all = sp.vstack([sp.identity(n), -sp.diags(near.astype(float)) @ shepard]).tocsr()  # fluid v -> v of fluid + walls
    fluid_only = sp.vstack([sp.identity(n), sp.csr_matrix((nb, n))]).tocsr()

    def difference(coef):
        """(n, n + nb) matrix of sum_j coef_ij (f_j - f_i)."""
        return sp.csr_matrix((coef, (i, j)), shape=(n, n + nb)) - sp.diags(np.bincount(i, weights=coef, minlength=n), shape=(n, n + nb))

    r2 = (xij**2).sum(1)
    eps = 0.01 * h * h
    blocks = [[None, None], [None, None]]
    const = np.zeros((2, n))
    if operator == "standard":  # 2 (d + 2) nu sum_j V_j (v_ij . x_ij) / (r^2 + eps) gradW_ij
        c0 = 2.0 * 4.0 * nu * vol / (r2 + eps)
        for a in range(2):
            for k in range(2):
                d = difference(-c0 * g[:, a] * xij[:, k])
                blocks[a][k] = d @ to_all
                const[a] += d[:, n:] @ ghost_const[:, k]
    else:  # nu (2 d / sum w |x|^2) sum_j w_ij (v_j - v_i - G_i x_ji), G_i corrected: one scalar weight per pair
        lw = -2.0 * vol * (xij * g).sum(1) / (r2 + eps)
        moment = np.zeros((n, 2, 2))
        np.add.at(moment, i, -vol[:, None, None] * xij[:, :, None] * g[:, None, :])
        q = np.einsum("nlk,nl->nk", np.linalg.inv(moment)[i], g)
        lever = np.zeros((n, 2))
        np.add.at(lever, i, lw[:, None] * xij)
        second = np.bincount(i, weights=lw * r2, minlength=n)
        d = difference((lw + vol * (q * lever[i]).sum(1)) * (4.0 * nu / second[i]))
        for a in range(2):
            blocks[a][a] = d @ to_all
            blocks[a][1 - a] = sp.csr_matrix((n, n))
            const[a] += d[:, n:] @ ghost_const[:, a]
    fluid = ~wall
    pressure = [sp.csr_matrix((-mass * g[fluid, a], (i[fluid], j[fluid])), shape=(n, n))
                - sp.diags(np.bincount(i, weights=weight * g[:, a], minlength=n)) for a in range(2)]
    div = []  # walls enter the density rate at rest (dx_b/dt = 0), so D has no wall constant
    for k in range(2):
        d = difference(-weight * g[:, k])
        div.append(d @ fluid_only)
    system = sp.bmat([[blocks[0][0], blocks[0][1], pressure[0]], [blocks[1][0], blocks[1][1], pressure[1]],
                      [div[0], div[1], sp.diags(np.full(n, -1e-9))]]).tocsc()  # -1e-9: fixes the pressure level
    sol = spl.spsolve(system, -np.r_[const[0], const[1], np.zeros(n)])
    return np.c_[sol[:n], sol[n:2 * n]], rho


def psi_min(c: dict, x: np.ndarray, v: np.ndarray, rho: np.ndarray, grid: int = 101) -> float:
    """Stream-function minimum / (U L) from first-order MLS u (`probes.stream_function`), over the grid
    points farther than h from the walls (as scripts/validate_cavity.py)."""
    g, _, psi = stream_function(np.c_[x, np.zeros(len(x))], v[:, 0], mass=c["mass"], density=rho, h=c["h"], n=grid,
                                order=1, lid_speed=c["lid"])
    inner = (g[:, 0] > c["h"]) & (g[:, 0] < 1.0 - c["h"])
    return float(psi[np.ix_(inner, inner)].min() / c["lid"])


def shifted(c: dict, x: np.ndarray, passes: int, strength: float = 0.04) -> np.ndarray:
    """x after `passes` shifting passes at rest: dx_i = -s h^2 grad(rho_i) / rho0, clamped to 0.1 (2r)."""
    n, h = len(x), c["h"]
    for _ in range(passes):
        i, j, _, g, _ = pairs(c, x)
        wall = j >= n
        grad = np.zeros_like(x)
        np.add.at(grad, i, np.where(wall, c["psi"][np.where(wall, j - n, 0)], c["mass"])[:, None] * g / c["rho0"])
        dx = -strength * h * h * grad
        length = np.linalg.norm(dx, axis=1)
        x = x + dx * np.minimum(1.0, 0.1 * c["spacing"] / np.maximum(length, 1e-30))[:, None]
    return x


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--radii", type=float, nargs="+", default=[0.02, 0.01, 0.005], help="particle radii of the lattice runs [m]")
    ap.add_argument("--jitter", type=float, nargs="+", default=[0.1, 0.2, 0.3], help="jitter amplitudes, fractions of 2r (at r = 0.01)")
    ap.add_argument("--passes", type=int, default=100, help="shifting passes applied to the jittered sets")
    a = ap.parse_args()
    print(f"steady Stokes cavity on frozen particles: psi_min / (U L) (Stokes flow: {STOKES_PSI_MIN:.4f})")
    print("arrangement                          standard  consistent")
    for r in a.radii:
        c = cavity(r)
        row = [psi_min(c, c["x"], *solve_stokes(c, c["x"], op)) for op in ("standard", "consistent")]
        print(f"lattice, {round(0.5 / r):3d} x {round(0.5 / r):<3d}                  {row[0]:8.4f}  {row[1]:10.4f}")
    c = cavity(0.01)
    rng = np.random.default_rng(1)
    for amp in a.jitter:
        x = np.clip(c["x"] + rng.uniform(-amp, amp, c["x"].shape) * c["spacing"], 0.3 * c["spacing"], 1 - 0.3 * c["spacing"])
        for label, pts in ((f"jittered by {amp:.1f} (2r)", x), (f"  then {a.passes} shifting passes", shifted(c, x, a.passes))):
            row = [psi_min(c, pts, *solve_stokes(c, pts, op)) for op in ("standard", "consistent")]
            print(f"{label:<36s} {row[0]:8.4f}  {row[1]:10.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
