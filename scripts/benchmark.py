#!/usr/bin/env python3
"""Benchmark warpsph on the 3D dam break (scenes/dam_break.toml) for a fixed simulated time.

Prints, per radius: fluid and boundary particle counts, steps, wall seconds, wall seconds per
simulated second, mean solver iterations and the time per phase (neighbours, pressure, other forces,
integrate, output). Compare with ../shared/peers/splishsplash_dambreak.py on the same machine:

  python scripts/benchmark.py --radius 0.025 0.0125 --end-time 1.0 --vorticity none
  python ../shared/peers/splishsplash_dambreak.py --radius 0.025 --vorticity none

Kernel compilation is excluded (one step of a coarse copy of the scene runs first; Warp caches kernels).
On the CPU, scenes of 8,000 fluid particles or more split their per-particle kernels over the cores
(warpsph/parallel.py); WARPSPH_CPU_THREADS=1 times the serial code.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import warpsph  # noqa: E402


def run_one(radius: float, end_time: float, device: str, vorticity: str, output: str | None, scene_name: str = "dam_break",
            settings=(), graph: str = "auto") -> dict:
    overrides = [f"simulation.particle_radius={radius}", f"simulation.end_time={end_time}", f'fluid.vorticity="{vorticity}"', *settings]
    path = ROOT / "scenes" / f"{scene_name}.toml"
    # compile every kernel of this configuration outside the timed run: one step of a coarse copy
    coarse = warpsph.load_scene(path, overrides=overrides + ["simulation.particle_radius=0.1"])
    warm = warpsph.Simulation(coarse, device=device, graph=graph)
    for _ in range(3):  # with a graph: the eager first step, the capture, a replay
        warm.step()
    t0 = time.perf_counter()
    scene = warpsph.load_scene(path, overrides=overrides)  # obstacles: meshes load here
    sim = warpsph.Simulation(scene, device=device, profile=True, graph=graph)
    setup = time.perf_counter() - t0
    summary = sim.run(end_time=end_time, output=output)
    phases = summary.phase_seconds
    return {
        "scene": scene_name, "radius": radius, "device": sim.device, "vorticity": vorticity, "graph": sim.solver.graph_mode,
        "graph_replays": sim.solver.graph_replays, "graph_captures": sim.solver.graph_captures,
        "fluid_particles": sim.model.fluid_count, "boundary_particles": sim.model.boundary_count,
        "steps": summary.steps, "sim_time": summary.simulated_time, "setup_s": setup,
        "wall_s": summary.wall_seconds, "wall_per_sim_s": summary.wall_seconds / summary.simulated_time,
        "ms_per_step": 1000 * summary.wall_seconds / max(summary.steps, 1),
        "mean_pressure_iterations": summary.mean_pressure_iterations,
        "mean_divergence_iterations": summary.mean_divergence_iterations,
        "phase_s": {k: round(v, 3) for k, v in sorted(phases.items())},
    }


def time_sampling(radii) -> None:
    """Surface sampling time (cache bypassed) and boundary counts of every shipped scene's obstacles."""
    from warpsph.boundary.mesh import sample_mesh_surface
    from warpsph.cli import shipped_scenes

    for name, path in shipped_scenes().items():
        for radius in radii:
            scene = warpsph.load_scene(path, overrides=[f"simulation.particle_radius={radius}"])
            for ob in scene.obstacles:
                t0 = time.perf_counter()
                samples = sample_mesh_surface(ob.mesh, ob.spacing or radius, layers=ob.layers, inward=not ob.inside)
                print(f"sampling scene={name} obstacle={ob.name} radius={radius} spacing={ob.spacing or radius} "
                      f"samples={len(samples)} seconds={time.perf_counter() - t0:.2f}", flush=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--radius", type=float, nargs="+", default=[0.025, 0.0125])
    ap.add_argument("--end-time", type=float, default=1.0, help="simulated seconds per run")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--graph", choices=["auto", "on", "off"], nargs="+", default=["auto"],
                    help="step graph capture (auto: on a GPU and for CPU scenes that run on one thread); several values time each")
    ap.add_argument("--vorticity", choices=["none", "confinement", "micropolar"], nargs="+", default=["none"])
    ap.add_argument("--scene", default="dam_break", help="shipped scene to time (dam_break, dam_break_obstacle, ...)")
    ap.add_argument("--sampling", action="store_true", help="also time the obstacle surface sampling of the shipped scenes (uncached)")
    ap.add_argument("--output", help="write the USD of the last run here (default: no output, timing the solver only)")
    ap.add_argument("--json", action="store_true", help="print one JSON object per run")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="scene override for every run, as warpsph run --set (e.g. fluid.viscosity_operator=\\\"consistent\\\")")
    a = ap.parse_args()
    if a.sampling:
        time_sampling(a.radius)
    for radius in a.radius:
        for vort, graph in [(v, g) for v in a.vorticity for g in a.graph]:
            r = run_one(radius, a.end_time, a.device, vort, a.output, a.scene, a.set, graph)
            if a.json:
                print(json.dumps(r))
                continue
            phases = " ".join(f"{k}={v:.2f}s" for k, v in r["phase_s"].items())
            extra = "".join(f" set:{kv}" for kv in a.set)
            print(f"warpsph scene={a.scene}{extra} radius={radius} vorticity={vort} device={r['device']} graph={r['graph']} replays={r['graph_replays']} fluid_particles={r['fluid_particles']} "
                  f"boundary_particles={r['boundary_particles']} steps={r['steps']} sim_time={r['sim_time']:.3f} "
                  f"wall_s={r['wall_s']:.2f} wall_per_sim_s={r['wall_per_sim_s']:.2f} ms_per_step={r['ms_per_step']:.1f} "
                  f"iterations={r['mean_pressure_iterations']:.2f}/{r['mean_divergence_iterations']:.2f} {phases}", flush=True)
    return 0


if __name__ == "__main__":
    from warpsph.errors import WarpsphError

    try:
        sys.exit(main())
    except WarpsphError as e:  # a bad --set, scene or device: one line, exit status 2, as `warpsph run`
        print(f"{Path(__file__).name}: error: {e}", file=sys.stderr)
        sys.exit(2)
