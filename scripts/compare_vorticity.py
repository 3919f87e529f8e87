#!/usr/bin/env python3
"""The seed's side-by-side: classical SPH, vorticity confinement and the micropolar model.

Two flows, each run with the three methods:
- the lid-driven cavity at Re = 1000 (scenes/lid_driven_cavity_2d.toml with nu = 0.001 and its
  Re = 1000 shifting, A = 0.7 at dt_max = 5 ms): kinetic
  energy and enstrophy over time, the primary vortex centre (minimum of the stream function) and
  the strength of the bottom corner vortices (stream function extrema there);
- the decaying 2D Taylor-Green vortex (scenes/taylor_green_2d.toml: U = 1, the base solver's settings;
  --tg-re, --tg-n): kinetic energy at half the run and at its end against the analytic decay
  E/E0 = exp(-16 pi^2 nu t), and enstrophy.
Every column has the same XSPH (0.02), so the columns differ by the vorticity method alone.
Prints a Markdown table and writes a figure with the three cavity vorticity fields side by side.

  python scripts/compare_vorticity.py --cavity-time 20 --tg-time 2 --figure scripts/results/vorticity_methods.png
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import warpsph  # noqa: E402
from warpsph.analytic import taylor_green_energy  # noqa: E402
from warpsph.probes import cavity_stream_function  # noqa: E402

METHODS = ("none", "confinement", "micropolar")
# Method settings used for the comparison (SPlisHSPlasH-like magnitudes, docs/methods.md reference values).
SETTINGS = {
    "none": ["fluid.xsph=0.02"],  # the same XSPH in every column, so the columns differ by the method only
    "confinement": ['fluid.vorticity="confinement"', "fluid.confinement.epsilon=0.01", "fluid.xsph=0.02"],
    "micropolar": ['fluid.vorticity="micropolar"', "fluid.micropolar.transfer_coefficient=0.002",
                   "fluid.micropolar.inverse_microinertia=0.5", "fluid.micropolar.angular_xsph=0.05", "fluid.xsph=0.02"],
}


def cavity_metrics(sim):
    """Primary vortex centre (argmin psi) and bottom corner vortex strengths (max psi per corner), over
    the grid points farther than h from the walls: on the wall columns the one-sided interpolation
    made spurious extrema (a "corner vortex" of 1.4e-2 on x = 1 at Re = 1000, 8 x Ghia's)."""
    X, Y, psi = cavity_stream_function(sim)
    h = sim.model.support_radius
    inner = (X > h) & (X < 1 - h) & (Y > h) & (Y < 1 - h)
    k = np.unravel_index(np.argmin(np.where(inner, psi, np.inf)), psi.shape)
    out = {"primary_centre": (float(X[k]), float(Y[k])), "primary_psi": float(psi[k])}
    for name, sel in (("bottom_left", (X < 0.35) & (Y < 0.35)), ("bottom_right", (X > 0.65) & (Y < 0.35))):
        out[name] = float(max(psi[sel & inner].max(), 0.0))
    return out


RE1000 = ("fluid.shifting=0.7", "simulation.dt_max=0.005")


def run_cavity(method: str, end_time: float, radius: float):
    # the scene's Re = 1000 variant: shifting A = 0.7 at dt_max = 5 ms, two passes per step (the scene's
    # A = 2 is for Re = 100 and blows up at Re = 1000)
    overrides = [f"simulation.end_time={end_time}", "fluid.viscosity=0.001", f"simulation.particle_radius={radius}",
                 *RE1000] + SETTINGS[method]
    scene = warpsph.load_scene(ROOT / "scenes" / "lid_driven_cavity_2d.toml", overrides=overrides)
    sim = warpsph.Simulation(scene)
    t0 = time.perf_counter()
    sim.run()
    wall = time.perf_counter() - t0
    return sim, wall


def run_taylor_green(method: str, end_time: float, n: int = 50, reynolds: float = 100.0, extra=()):
    """scenes/taylor_green_2d.toml (U = 1 m/s, unit periodic box, the base solver's settings) at n x n and
    Re = 1 / nu, with the method's settings."""
    overrides = [f"simulation.end_time={end_time}", f"simulation.particle_radius={0.5 / n!r}", f"fluid.viscosity={1.0 / reynolds!r}",
                 *SETTINGS[method], *extra]
    sim = warpsph.Simulation(warpsph.load_scene(ROOT / "scenes" / "taylor_green_2d.toml", overrides=overrides))
    if "angular_velocity" in sim.fluid_numpy():
        curl = sim.fluid_numpy()["vorticity"]
        sim.set_fluid_numpy(angular_velocity=0.5 * curl)  # spin starts at half the vorticity (rigid-rotation equilibrium)
    sim.run()
    return sim


def simulated_energy(sim, t: float) -> float:
    """E/E0 of a Taylor-Green run at the output frame nearest to time t [s]."""
    d = sim.frame_diagnostics
    frame = min(d, key=lambda row: abs(row["time"] - t))
    return frame["kinetic_energy"] / d[0]["kinetic_energy"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cavity-time", type=float, default=20.0)
    ap.add_argument("--cavity-radius", type=float, default=0.01)
    ap.add_argument("--tg-time", type=float, default=2.0)
    ap.add_argument("--tg-n", type=int, default=50)
    ap.add_argument("--tg-re", type=float, default=100.0)
    ap.add_argument("--figure", help="PNG with the three cavity vorticity fields side by side")
    a = ap.parse_args()
    rows, cavities = [], {}
    for m in METHODS:
        sim, wall = run_cavity(m, a.cavity_time, a.cavity_radius)
        cavities[m] = sim
        d = sim.frame_diagnostics
        met = cavity_metrics(sim)
        tg = run_taylor_green(m, a.tg_time, a.tg_n, a.tg_re)
        rows.append((m, d[-1]["kinetic_energy"], d[-1]["enstrophy"], met, wall, simulated_energy(tg, 0.5 * a.tg_time),
                     simulated_energy(tg, a.tg_time), tg.frame_diagnostics[-1]["enstrophy"] / tg.frame_diagnostics[0]["enstrophy"]))
        print(f"{m}: cavity done in {wall:.0f} s", flush=True)
    print(f"\nLid-driven cavity Re = 1000 at t = {a.cavity_time:g} s ({cavities['none'].model.fluid_count} particles); "
          f"Taylor-Green (Re = {a.tg_re:g}, U = 1, {a.tg_n} x {a.tg_n}) at t = {a.tg_time:g} s; XSPH 0.02 in every column\n")
    half, full = 0.5 * a.tg_time, a.tg_time
    nu = 1.0 / a.tg_re
    print(f"| method | cavity KE [J] | cavity enstrophy | primary vortex centre | psi min | corner vortices psi (BL / BR) | wall s | "
          f"TG E/E0 at {half:g} s (exact {taylor_green_energy(half, nu):.4f}) | at {full:g} s (exact {taylor_green_energy(full, nu):.4f}) | TG enstrophy / initial |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for m, ke, ens, met, wall, tg_half, tg_full, tg_ens in rows:
        cx, cy = met["primary_centre"]
        print(f"| {m} | {ke:.2f} | {ens:.1f} | ({cx:.3f}, {cy:.3f}) | {met['primary_psi']:.4f} | "
              f"{met['bottom_left']:.2e} / {met['bottom_right']:.2e} | {wall:.0f} | {tg_half:.4f} | {tg_full:.4f} | {tg_ens:.3f} |")
    if a.figure:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(1, 3, figsize=(13, 4.3), constrained_layout=True)
        for ax, m in zip(axes, METHODS):
            f = cavities[m].fluid_numpy()
            w = f["vorticity"][:, 2]
            sc = ax.scatter(f["position"][:, 0], f["position"][:, 1], c=w, s=3, cmap="RdBu_r", vmin=-10, vmax=10)
            ax.set_title({"none": "classical SPH", "confinement": "vorticity confinement", "micropolar": "micropolar"}[m])
            ax.set_aspect("equal")
            ax.set_xlim(0, 1)
            ax.set_ylim(0, 1)
        fig.colorbar(sc, ax=axes, label="vorticity (curl v)_z [1/s]", shrink=0.8)
        fig.savefig(a.figure, dpi=110)
        print(f"\nwrote {a.figure}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
