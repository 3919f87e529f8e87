#!/usr/bin/env python3
"""Lid-driven cavity at Re = 100 against Ghia, Ghia & Shin (1982).

Runs scenes/lid_driven_cavity_2d.toml (unit square, lid 1 m/s, nu = 0.01) to --end-time, samples u on
x = 0.5 and v on y = 0.5 by SPH interpolation (first-order MLS, warpsph.probes.cavity_centerline_profiles;
the Shepard average is printed too), prints RMS and max error over Ghia's interior points
(in units of the lid speed U = 1), the kinetic-energy change over the last second (steadiness) and
the particles' velocity scatter about the local mean flow (warpsph.probes.velocity_scatter:
particle noise), and writes a plot (optional extra `plot`).

  python scripts/validate_cavity.py --end-time 20 --average 5 --plot cavity_re100.png   (the defaults: the README's bar)
  python scripts/validate_cavity.py --set fluid.vorticity=\\"micropolar\\"
  python scripts/validate_cavity.py --end-time 40 --set "walls[1].velocity=[0.1,0]"   (Re = 10, near Stokes flow)
  python scripts/validate_cavity.py --fd-reference 128   (also against a converged finite-difference solution)

It also prints the primary vortex's stream-function minimum psi_min / (U L) (first-order MLS
interpolation on a 101 x 101 grid, averaged like the profiles; the minimum over the grid points
farther than h from the walls) against Ghia (Re = 100) and Stokes
flow (-0.1000 at (0.500, 0.764): a finite-difference biharmonic solution gives -0.0996 at 32 x 32
and -0.1000 at 64 x 64).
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
from warpsph.probes import GHIA_REYNOLDS, cavity_centerline_profiles, cavity_stream_function, velocity_scatter  # noqa: E402


SAMPLE_EVERY = 0.1  # s between profile samples: the particle noise at a station decorrelates within 0.2 s (measured)
PSI_EVERY = 5  # profile samples per stream-function sample (0.5 s: each costs about 0.3 s)


def mean_profiles(samples):
    """The time-averaged simulated profiles (u at Ghia's y stations, v at Ghia's x stations) [U]."""
    return np.mean([s[0][1] for s in samples], axis=0), np.mean([s[1][1] for s in samples], axis=0)


def errors(samples):
    """(u RMS, u max, v RMS, v max) errors of the time-averaged profiles against Ghia, in units of U = 1 m/s."""
    u, v = mean_profiles(samples)
    eu, ev = u - samples[0][0][2], v - samples[0][1][2]
    return float(np.sqrt(np.mean(eu**2))), float(np.abs(eu).max()), float(np.sqrt(np.mean(ev**2))), float(np.abs(ev).max())


def in_lid_units(profiles, lid: float):
    """The ((y, u, u_Ghia), (x, v, v_Ghia)) profiles with the simulated velocities divided by the lid speed."""
    (y, u, ur), (x, v, vr) = profiles
    return (y, u / lid, ur), (x, v / lid, vr)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--end-time", type=float, default=20.0)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--scene", default="lid_driven_cavity_2d", help="a shipped cavity scene (lid_driven_cavity_2d, lid_driven_cavity_re1000_2d) or a .toml path")
    ap.add_argument("--csv", help="append the figures to this results CSV (scripts/resultlog.py)")
    ap.add_argument("--average", type=float, default=5.0,
                    help="average the profiles over the last AVERAGE seconds (every 0.1 s; the stream function every 0.5 s)")
    ap.add_argument("--plot", help="write a PNG of both profiles against Ghia")
    ap.add_argument("--fd-reference", type=int, metavar="N",
                    help="also print the RMS errors against the N x N finite-difference solution of scripts/cavity_reference_fd.py "
                         "(a converged reference without Ghia's own error; needs scipy)")
    a = ap.parse_args()
    path = Path(a.scene) if a.scene.endswith(".toml") else ROOT / "scenes" / f"{a.scene}.toml"
    scene = warpsph.load_scene(path, overrides=[f"simulation.end_time={a.end_time}"] + a.set)
    lid = max(float(np.linalg.norm(w.velocity)) for w in scene.walls)  # the lid's speed U [m/s]
    reynolds = lid / scene.fluid.viscosity if scene.fluid.viscosity > 0 else float("inf")
    if a.fd_reference and reynolds > 100.0 * (1 + 1e-6):
        ap.error(f"--fd-reference: the central-difference reference (scripts/cavity_reference_fd.py) is for Re <= 100, not {reynolds:g}")
    sim = warpsph.Simulation(scene)
    t0 = time.perf_counter()
    start = max(a.end_time - a.average, 0.0)
    steps = sim.run(end_time=start).steps
    samples, shepard, psis = [], [], []
    table = min(GHIA_REYNOLDS, key=lambda re: abs(re - reynolds))  # the Ghia table compared against
    ghia_psi = {100: (-0.1034, 0.617, 0.734), 1000: (-0.1179, 0.531, 0.563)}[table]
    analysis = 0.0
    count = max(1, int(round((a.end_time - start) / SAMPLE_EVERY)))
    times = np.linspace(start, a.end_time, count + 1)[1:] if a.end_time > start else [a.end_time]  # ends at end_time
    for k, t in enumerate(times):
        steps += sim.run(end_time=float(t)).steps
        t1 = time.perf_counter()
        samples.append(in_lid_units(cavity_centerline_profiles(sim, reynolds=table), lid))
        shepard.append(in_lid_units(cavity_centerline_profiles(sim, order=0, reynolds=table), lid))
        if (k + 1) % PSI_EVERY == 0 or k == len(times) - 1:
            psis.append(cavity_stream_function(sim, n=101, order=1, lid_speed=lid)[2])
        analysis += time.perf_counter() - t1
    wall = time.perf_counter() - t0
    ke = [d["kinetic_energy"] for d in sim.frame_diagnostics]
    per_s = int(round(scene.simulation.fps))
    drift = abs(ke[-1] - ke[-1 - per_s]) / max(ke[-1], 1e-12) if len(ke) > per_s else float("nan")
    urms, umax, vrms, vmax = errors(samples)
    print(f"cavity Re = {reynolds:g}: {sim.model.fluid_count} fluid particles, vorticity={scene.fluid.vorticity}, {steps} steps, "
          f"{a.end_time:g} s simulated in {wall:.0f} s wall ({wall - analysis:.0f} s simulating, {analysis:.0f} s sampling); "
          f"kinetic energy change over the last second {100 * drift:.2f} %")
    print(f"profiles averaged over {len(samples)} samples in the last {a.average:g} s; the stream function over {len(psis)}")
    if abs(reynolds - table) > 1e-6 * table:
        print(f"  (the Ghia comparison below is for Re = {table}, the nearest table)")
    print(f"u on x=0.5: RMS {urms:.4f} U, max {umax:.4f} U;  v on y=0.5: RMS {vrms:.4f} U, max {vmax:.4f} U")
    print("  (Shepard-averaged profiles instead of MLS: u RMS {:.4f} U, max {:.4f} U; v RMS {:.4f} U, max {:.4f} U)".format(*errors(shepard)))
    (y, _, ur), (x, _, vr) = samples[0]
    u_mean, v_mean = mean_profiles(samples)
    if a.fd_reference:
        from scipy.interpolate import RectBivariateSpline

        sys.path.insert(0, str(ROOT / "scripts"))
        from cavity_reference_fd import solve_cavity

        _, u_fd, v_fd, _ = solve_cavity(a.fd_reference, reynolds)
        g = np.linspace(0.0, 1.0, a.fd_reference + 1)
        eu = u_mean - RectBivariateSpline(g, g, u_fd).ev(np.full_like(y, 0.5), y)
        ev = v_mean - RectBivariateSpline(g, g, v_fd).ev(x, np.full_like(x, 0.5))
        print(f"  against the {a.fd_reference} x {a.fd_reference} finite-difference solution at Re = {reynolds:g}: "
              f"u RMS {np.sqrt(np.mean(eu**2)):.4f} U, v RMS {np.sqrt(np.mean(ev**2)):.4f} U")
    print("  u - u_Ghia at y = " + " ".join(f"{yy:.3f}:{e:+.3f}" for yy, e in zip(y, u_mean - ur)))
    print("  v - v_Ghia at x = " + " ".join(f"{xx:.3f}:{e:+.3f}" for xx, e in zip(x, v_mean - vr)))
    psi = np.mean(psis, axis=0) / lid
    g = np.linspace(0.0, 1.0, psi.shape[0])
    inner = (g > sim.model.support_radius) & (g < 1.0 - sim.model.support_radius)  # the primary vortex lies inside;
    k = np.unravel_index(np.argmin(np.where(inner[:, None] & inner[None, :], psi, np.inf)), psi.shape)  # not a corner artefact
    print(f"primary vortex: psi_min / (U L) = {psi[k]:.4f} at ({g[k[0]]:.2f}, {g[k[1]]:.2f}) (Ghia Re = {table}: {ghia_psi[0]:.4f} at "
          f"({ghia_psi[1]:.3f}, {ghia_psi[2]:.3f}), psi_min {100 * (psi[k] / ghia_psi[0] - 1):+.1f} %; Stokes flow, Re -> 0: -0.1000 at (0.500, 0.764))")
    if a.csv:
        sys.path.insert(0, str(ROOT / "scripts"))
        from resultlog import append_rows

        case = f"cavity_re{reynolds:g}_{int(round(1 / sim.model.spacing))}x{int(round(1 / sim.model.spacing))}"
        figures = [("psi_min", float(psi[k])), ("wall_seconds", wall)]
        if abs(reynolds - table) <= 1e-6 * table:  # Ghia's tables are for this Re
            figures += [("u_rms_over_U", urms), ("v_rms_over_U", vrms), ("psi_min_error", float(psi[k] / ghia_psi[0] - 1))]
        append_rows(a.csv, [{"case": case, "figure": name, "value": value} for name, value in figures],
                    command="python scripts/validate_cavity.py " + " ".join(sys.argv[1:]))
    f, h = sim.fluid_numpy(), sim.model.support_radius
    noise = velocity_scatter(f["position"], f["velocity"], mass=f["mass"], density=f["density"], h=h, dimension=2, lo=(h, h), hi=(1 - h, 1 - h))
    print(f"particle velocity scatter about the local linear fit (farther than h from the walls, at the end): {noise:.4f} U")
    if a.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        u, v = u_mean, v_mean
        fig, ax = plt.subplots(1, 2, figsize=(9, 4))
        ax[0].plot(ur, y, "ko", label="Ghia et al. 1982")
        ax[0].plot(u, y, "r-", label="warpsph")
        ax[0].set_xlabel("u / U on x = 0.5")
        ax[0].set_ylabel("y")
        ax[1].plot(x, vr, "ko", label="Ghia et al. 1982")
        ax[1].plot(x, v, "r-", label="warpsph")
        ax[1].set_xlabel("x")
        ax[1].set_ylabel("v / U on y = 0.5")
        for axis in ax:
            axis.legend()
        fig.suptitle(f"Lid-driven cavity, Re = 100, {sim.model.fluid_count} particles ({scene.fluid.vorticity})")
        fig.tight_layout()
        fig.savefig(a.plot, dpi=120)
        print(f"wrote {a.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
