#!/usr/bin/env python3
"""A tank at rest must stay at rest (issue 14): max particle speed of a settled 2D tank at fixed dt.

The law: a fluid at rest in hydrostatic balance has grad p = rho g and v = 0 everywhere, whatever the
time step. The issue's target: max |v| < 1e-3 m/s for dt from 1e-5 s to the CFL limit.

Runs scenes/hydrostatic_2d.toml (1 m wide, 0.5 m of water) at --radius, settles it for --settle seconds
at the adaptive (CFL) step, then for each dt in {1e-5, 1e-4, 1e-3 s, CFL} continues from that settled
state (a fresh copy of it each time) for --window seconds (at most --max-steps steps) and prints the
largest max |v| over the window, the max |v| and RMS |v| at its end, and the mean solver iterations.
The control line "gravity 0" repeats the CFL case without gravity: the initial lattice is then an exact
rest state of the discrete equations, so any speed there is the solver's own.

  python scripts/validate_rest.py                       (r = 0.0125 m, 800 particles; about a minute)
  python scripts/validate_rest.py --radius 0.02 --window 0.2
  python scripts/validate_rest.py --set solver.warm_start=false
  python scripts/validate_rest.py --radius 0.025 --settle 12 --max-steps 2000 --rest-options   (the options that keep it at rest)
  python scripts/validate_rest.py --radius 0.025 --settle 12 --max-steps 2000 --band-options   (the same with the band relaxation)
  python scripts/validate_rest.py --history 20 --radius 0.025    (max |v| and RMS |v| per 0.5 s at the CFL step, then stop)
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
import warpsph.cli  # noqa: E402
from warpsph.solvers.common import SOLVE_DENSITY_ITERATIONS  # noqa: E402

TARGET = 1e-3  # m/s, issue 14
STEPS = (1e-5, 1e-4, 1e-3, math.inf)  # s; inf: the adaptive CFL step
REST_OPTIONS = ("solver.density_gradient_correction=false", 'solver.density_relaxation="spring"', "solver.density_spring_time=0.02",
                'solver.clamp="stiffness"', "solver.density_warm_start=1.0", "solver.min_iterations=10")  # as tests/test_rest.py (docs/validation.md "Resting tank")
BAND_OPTIONS = ("solver.density_gradient_correction=false", 'solver.density_relaxation="band"', 'solver.clamp="stiffness"',
                "solver.density_warm_start=1.0")  # as tests/test_rest.py: the spring within the tolerance band only


def build(radius: float, overrides: list[str], device: str | None) -> "warpsph.Simulation":
    """The tank of scenes/hydrostatic_2d.toml at particle radius [m] with the --set overrides."""
    scene = warpsph.load_scene(warpsph.cli.shipped_scenes()["hydrostatic_2d"],
                               overrides=[f"simulation.particle_radius={radius}", "simulation.end_time=1000", *overrides])
    return warpsph.Simulation(scene, device=device)


def speeds(sim) -> np.ndarray:
    """|v_i| [m/s], shape (n,), of the current state (no density refresh)."""
    return np.linalg.norm(sim.fluid_numpy(refresh=False)["velocity"], axis=1)


def settled_state(sim, settle: float) -> dict:
    """Advance sim at the adaptive step to t = settle [s]; a copy of the state arrays and the solver history."""
    while sim.time < settle:
        sim.step()
    arrays = {name: array.numpy().copy() for name, array in sim.state.fields.items()}
    return dict(arrays=arrays, dt=float(sim.solver.dt), history=sim.solver.solve_history())


def restore(sim, saved: dict) -> None:
    """Put the saved state arrays and the solves' warm-start history back into sim."""
    for name, values in saved["arrays"].items():
        sim.state.fields[name].assign(values)
    sim.solver.restore_history(saved["dt"], saved["history"])


def window(sim, dt: float, duration: float, max_steps: int) -> dict:
    """Steps of fixed dt (dt_limit; inf: the adaptive step) for duration [s] or max_steps: the figures."""
    peak, iterations, steps, start = 0.0, [], 0, sim.time
    while sim.time - start < duration and steps < max_steps:
        sim.step(dt_limit=dt)
        steps += 1
        peak = max(peak, float(speeds(sim).max()))
        iterations.append(float(sim.solver.solves.numpy()[SOLVE_DENSITY_ITERATIONS]))
    v = speeds(sim)
    return dict(peak=peak, end=float(v.max()), rms=float(np.sqrt(np.mean(v**2))), steps=steps,
                time=sim.time - start, dt=float(sim.solver.dt), iterations=float(np.mean(iterations)))


def report(label: str, f: dict) -> str:
    verdict = "meets" if f["peak"] < TARGET else "misses"
    return (f"{label:<10}  dt {f['dt']:.2e} s  {f['steps']:5d} steps / {f['time']:.3f} s: max |v| {f['peak']:.2e} m/s "
            f"(end {f['end']:.2e}, RMS {f['rms']:.2e}), density iterations {f['iterations']:.1f}  [{verdict} {TARGET:g} m/s]")


def history(sim, end: float) -> int:
    """Print max |v| / RMS |v| [m/s] over each 0.5 s at the adaptive step up to end [s]."""
    mark, peak, cells = 0.5, 0.0, []
    while sim.time < end:
        sim.step()
        v = speeds(sim)
        peak = max(peak, float(v.max()))
        if sim.time >= mark:
            cells.append(f"{mark:g} s: {peak:.1e}/{np.sqrt(np.mean(v**2)):.1e}")
            mark, peak = mark + 0.5, 0.0
    print(f"tank: {sim.model.fluid_count} particles, CFL step "
          f"{sim.solver.dt:.2e} s; max |v| / RMS |v| [m/s] per 0.5 s:")
    for k in range(0, len(cells), 6):
        print("  " + "  ".join(cells[k:k + 6]))
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--radius", type=float, default=0.0125, help="particle radius [m] (default 0.0125: 800 particles)")
    ap.add_argument("--settle", type=float, default=1.5, help="settling time at the adaptive step [s]")
    ap.add_argument("--window", type=float, default=0.5, help="time at each fixed dt after settling [s]")
    ap.add_argument("--max-steps", type=int, default=5000, help="at most this many steps per window")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="scene override (repeatable)")
    ap.add_argument("--rest-options", action="store_true", help="add REST_OPTIONS (the DFSPH options that keep the tank at rest)")
    ap.add_argument("--band-options", action="store_true", help="add BAND_OPTIONS (as REST_OPTIONS with the spring only within the tolerance band, 2 iterations)")
    ap.add_argument("--history", type=float, metavar="T", help="only print max |v| and RMS |v| per 0.5 s at the CFL step up to T [s]")
    ap.add_argument("--device", default=None)
    args = ap.parse_args()
    if args.rest_options:
        args.set = [*REST_OPTIONS, *args.set]
    if args.band_options:
        args.set = [*BAND_OPTIONS, *args.set]
    if args.history:
        return history(build(args.radius, args.set, args.device), args.history)

    t0 = time.perf_counter()
    sim = build(args.radius, args.set, args.device)
    saved = settled_state(sim, args.settle)
    settled_time = sim.time
    print(f"tank r = {args.radius} m, {sim.model.fluid_count} particles, settled {settled_time:.2f} s; "
          f"max |v| after settling {speeds(sim).max():.2e} m/s")
    worst = 0.0
    for dt in STEPS:
        restore(sim, saved)
        f = window(sim, dt, args.window, args.max_steps)
        worst = max(worst, f["peak"])
        print(report("CFL" if math.isinf(dt) else f"{dt:g} s", f), flush=True)
    control = build(args.radius, [*args.set, "simulation.gravity=[0, 0]"], args.device)
    print(report("gravity 0", window(control, math.inf, args.window, args.max_steps)))
    print(f"worst max |v| with gravity {worst:.2e} m/s (target < {TARGET:g}); {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
