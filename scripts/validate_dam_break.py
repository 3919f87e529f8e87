#!/usr/bin/env python3
"""2D dam break against Martin & Moyce (1952): surge front position Z = z/a over T = t sqrt(2 g / a).

Runs scenes/dam_break_2d.toml (column a = 0.25 m wide, H = 2a) at the chosen resolution and samples the
front after every frame: the farthest x where the fluid is at least two particles high, plus r
(warpsph.probes.surge_front; a leading particle or a thin sheet does not count). The experiment's
clock starts before the gate is fully out of the way, so the data lag by a release delay: the script fits
the time shift dT of the data against the simulated front (least squares of the relative error), then
prints the relative error at each reference point with T <= --t-max, before and after the shift, and
writes a plot (matplotlib, optional extra `plot`). Criterion (issue 14): dT in [0, 0.25] and every
shifted point within 5 % for T <= 3.

  python scripts/validate_dam_break.py --radius 0.0025 --plot dam_break_front.png
  python scripts/validate_dam_break.py --radius 0.005 --set fluid.viscosity=1e-6   # water's viscosity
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

import warpsph  # noqa: E402
from warpsph.data import read_reference  # noqa: E402
from warpsph.probes import fit_time_shift, surge_front  # noqa: E402


A, G = 0.25, 9.81  # column width a [m] of scenes/dam_break_2d.toml and gravity [m/s^2]
T_PER_SECOND = math.sqrt(2 * G / A)  # T = t sqrt(2 g / a)


def front_history(radius: float, t_max: float, solver: str, fps: float = 60.0, settings=()):
    """(T, Z) of the simulated surge front, one sample per frame; settings: scene overrides (--set)."""
    end = t_max / T_PER_SECOND
    scene = warpsph.load_scene(ROOT / "scenes" / "dam_break_2d.toml",
                               overrides=[f"simulation.particle_radius={radius}", f"simulation.end_time={end}",
                                          f"simulation.fps={fps}", f'solver.name="{solver}"', *settings])
    sim = warpsph.Simulation(scene)
    radius = sim.model.particle_radius  # (a --set may have changed it)
    T, Z = [], []
    t0 = time.perf_counter()
    while True:
        x = sim.fluid_numpy(refresh=False)["position"]
        T.append(sim.time * T_PER_SECOND)
        Z.append(surge_front(x, radius) / A)
        if sim.time >= end - 1e-9:
            break
        target = min(sim.time + 1.0 / fps, end)
        while sim.time < target - 1e-12:
            sim.step(dt_limit=target - sim.time)
    return np.array(T), np.array(Z), sim, time.perf_counter() - t0


def compare(T, Z, t_max: float):
    """Relative front error at every reference point with T <= t_max: (T_ref, Z_ref, Z_sim, rel)."""
    ref = read_reference("martin_moyce_1952_front")
    sel = ref["T"] <= t_max
    t_ref, z_ref = ref["T"][sel], ref["Z"][sel]
    z_sim = np.interp(t_ref, T, Z)
    return t_ref, z_ref, z_sim, (z_sim - z_ref) / z_ref


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--radius", type=float, default=0.0025)
    ap.add_argument("--t-max", type=float, default=3.0, help="largest non-dimensional time T compared")
    ap.add_argument("--solver", default="dfsph", choices=["dfsph", "wcsph"])
    ap.add_argument("--plot", help="write a PNG of Z(T) against the reference")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="scene override, as warpsph run --set")
    a = ap.parse_args()
    T, Z, sim, wall = front_history(a.radius, a.t_max, a.solver, settings=a.set)
    t_ref, z_ref, z_sim, rel = compare(T, Z, a.t_max)
    extra = "".join(f", {kv}" for kv in a.set)
    print(f"dam break 2D: r = {sim.model.particle_radius:g} m{extra}, {sim.model.fluid_count} fluid particles, {sim.step_count} steps, {wall:.1f} s wall")
    shift, shifted = fit_time_shift(T, Z, t_ref, z_ref)
    for t, zr, zs, e, es in zip(t_ref, z_ref, z_sim, rel, shifted):
        print(f"  T = {t:5.3f}  Z_ref = {zr:5.3f}  Z_sim = {zs:5.3f}  error = {100 * e:+5.1f} %  after the shift {100 * es:+5.1f} %")
    print(f"max |error| = {100 * np.abs(rel).max():.1f} % over {len(rel)} reference points with T <= {a.t_max}; "
          f"fitted release delay dT = {shift:.3f} (criterion: 0 .. 0.25), max |error| after it {100 * np.abs(shifted).max():.1f} % (criterion: 5 %)")
    if a.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        ref = read_reference("martin_moyce_1952_front")
        fig, ax = plt.subplots(figsize=(5, 4))
        ax.plot(T, Z, "-", label=f"warpsph {a.solver}, r = {a.radius} m")
        for s in np.unique(ref["series"]):
            m = ref["series"] == s
            ax.plot(ref["T"][m], ref["Z"][m], "o", ms=4, label=s.replace("MartinMoyce1952_n2eq2_", "Martin & Moyce, "))
        ax.set_xlabel("T = t sqrt(2g/a)")
        ax.set_ylabel("Z = z / a")
        ax.set_xlim(0, max(a.t_max, 3.0))
        ax.set_ylim(0.8, 4.5)
        ax.legend()
        fig.tight_layout()
        fig.savefig(a.plot, dpi=120)
        print(f"wrote {a.plot}")
    return 0


if __name__ == "__main__":
    from warpsph.errors import WarpsphError

    try:
        sys.exit(main())
    except WarpsphError as e:  # a bad --set, scene or device: one line, exit status 2, as `warpsph run`
        print(f"{Path(__file__).name}: error: {e}", file=sys.stderr)
        sys.exit(2)
