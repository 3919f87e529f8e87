#!/usr/bin/env python3
"""The decaying Taylor-Green vortex (scenes/taylor_green_2d.toml) against its exact decay.

u = U sin(kx) cos(ky), v = -U cos(kx) sin(ky), k = 2 pi on the periodic unit box decays as
u ~ exp(-2 nu k^2 t), so E(t) / E(0) = exp(-16 pi^2 nu t). Prints, for each run:
- the decay rate fitted to ln E(t) over every frame of [0, T] against 16 pi^2 nu (the rate error),
- E(T) / E(0) against exact,
- how ordered the flow stays: the correlation of the particle velocities with the Taylor-Green mode at
  the end, C = sum_i v_i . m_i / sqrt(sum |v_i|^2 sum |m_i|^2), m the mode at x_i (1: a pure vortex;
  disorder and spurious modes lower it),
- steps and wall time.

  python scripts/validate_taylor_green.py                               # 50 x 50, Re = 100, 2 s
  python scripts/validate_taylor_green.py --n 50 100                    # both resolutions
  python scripts/validate_taylor_green.py --n 100 --re 1000             # nu = 0.001
  python scripts/validate_taylor_green.py --set 'solver.density_correction="velocity"' --set solver.gradient_correction=false
  python scripts/validate_taylor_green.py --csv results/taylor_green.csv   # append one row per run
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

import warpsph  # noqa: E402
from warpsph.analytic import taylor_green_energy  # noqa: E402
from warpsph.errors import WarpsphError  # noqa: E402

SCENE = ROOT / "scenes" / "taylor_green_2d.toml"


def mode_correlation(position: np.ndarray, velocity: np.ndarray) -> float:
    """C = <v, m> / (|v| |m|) with m = (sin kx cos ky, -cos kx sin ky), k = 2 pi (the unit box)."""
    k = 2.0 * math.pi
    m = np.zeros_like(velocity)
    m[:, 0] = np.sin(k * position[:, 0]) * np.cos(k * position[:, 1])
    m[:, 1] = -np.cos(k * position[:, 0]) * np.sin(k * position[:, 1])
    return float((velocity * m).sum() / math.sqrt((velocity**2).sum() * (m**2).sum()))


def run(n: int, reynolds: float, end_time: float, overrides: list[str]) -> dict:
    nu = 1.0 / reynolds  # U = 1 m/s, L = 1 m
    scene = warpsph.load_scene(SCENE, overrides=[f"simulation.particle_radius={0.5 / n!r}", f"fluid.viscosity={nu!r}",
                                                 f"simulation.end_time={end_time!r}", *overrides])
    sim = warpsph.Simulation(scene)
    t0 = time.perf_counter()
    summary = sim.run()
    wall = time.perf_counter() - t0
    d = sim.frame_diagnostics
    t = np.array([row["time"] for row in d])
    e = np.array([row["kinetic_energy"] for row in d]) / d[0]["kinetic_energy"]
    rate = float(np.polyfit(t, np.log(e), 1)[0])
    exact = -16.0 * math.pi**2 * nu
    f = sim.fluid_numpy()
    return {"n": n, "reynolds": reynolds, "end_time": float(t[-1]), "rate": rate, "exact_rate": exact,
            "rate_error": rate / exact - 1.0, "energy": float(e[-1]), "exact_energy": taylor_green_energy(float(t[-1]), nu),
            "energy_ratio": float(e[-1]) / taylor_green_energy(float(t[-1]), nu),
            "correlation": mode_correlation(f["position"], f["velocity"]), "steps": summary.steps, "wall": wall}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, nargs="+", default=[50], help="particles per side (default 50)")
    ap.add_argument("--re", type=float, default=100.0, help="Reynolds number U L / nu (default 100)")
    ap.add_argument("--end-time", type=float, default=2.0)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="scene override (repeatable)")
    ap.add_argument("--csv", help="append one row per run (date, commit, machine, command, figures)")
    a = ap.parse_args()
    if any(n < 8 for n in a.n) or a.re <= 0 or a.end_time <= 0:
        print("validate_taylor_green.py: error: --n >= 8, --re > 0 and --end-time > 0", file=sys.stderr)
        return 2
    rows = []
    for n in a.n:
        try:
            r = run(n, a.re, a.end_time, a.set)
        except WarpsphError as e:
            print(f"validate_taylor_green.py: error: {e}", file=sys.stderr)
            return 2
        rows.append(r)
        print(f"Taylor-Green Re = {r['reynolds']:g}, {n} x {n}: decay rate {r['rate']:.4f} 1/s (exact {r['exact_rate']:.4f}, "
              f"error {100 * r['rate_error']:+.2f} %); E({r['end_time']:g} s)/E0 = {r['energy']:.4f} (exact {r['exact_energy']:.4f}, "
              f"{100 * (r['energy'] / r['exact_energy'] - 1):+.2f} %); mode correlation at the end {r['correlation']:.4f}; "
              f"{r['steps']} steps in {r['wall']:.1f} s wall", flush=True)
    if a.csv:
        from resultlog import append_rows

        command = "python scripts/validate_taylor_green.py " + " ".join(sys.argv[1:])
        append_rows(a.csv, [{"case": f"taylor_green_re{r['reynolds']:g}_{r['n']}x{r['n']}", "figure": name, "value": r[key]}
                            for r in rows for name, key in (("decay_rate_error", "rate_error"), ("energy_ratio_to_exact", "energy_ratio"),
                                                            ("mode_correlation", "correlation"), ("wall_seconds", "wall"))],
                    command=command)
    return 0


if __name__ == "__main__":
    sys.exit(main())
