#!/usr/bin/env python3
"""Benchmark warpsph on the 3D dam break (scenes/dam_break.toml) for a fixed simulated time.

Prints, per radius: fluid and boundary particle counts, steps, wall seconds, wall seconds per
simulated second, mean solver iterations and the time per phase (neighbours, pressure, other forces,
integrate, output). Compare with ../shared/peers/splishsplash_dambreak.py on the same machine:

  python scripts/benchmark.py --radius 0.025 0.0125 --end-time 1.0 --vorticity none
  python ../shared/peers/splishsplash_dambreak.py --radius 0.025 --vorticity none

Kernel compilation is excluded (one step of a coarse copy of the scene runs first; Warp caches kernels).

--peer times the two whole commands as a user runs them, in alternating pairs, on the issue's three
cases (the 3D dam break at r = 0.025 for 1 s, the same with the micropolar model, r = 0.0125 for
0.3 s): `warpsph run dam_break ... -q` (writing its USD at 30 fps) against
../shared/peers/splishsplash_dambreak.py (SPlisHSPlasH, writing nothing). It prints, per case, the
medians and min..max of both wall times and of the pair-by-pair ratio, both peak memories (the
largest resident set of each child) and warpsph's after-import baseline (a process that imports
warpsph, Warp and USD and initialises Warp), and appends its rows to results/benchmark.csv:

  python scripts/benchmark.py --peer --pairs 5

Before the pairs it writes warpsph's Python bytecode cache (`compileall`), as a pip install or any first
run does: where PYTHONDONTWRITEBYTECODE is set, every start would otherwise compile warpsph's modules anew.
On the CPU, scenes of 1,000 fluid particles or more split their per-particle kernels over the cores,
the captured step as one graph per thread (warpsph/parallel.py); WARPSPH_CPU_THREADS=1 times the serial code.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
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


PEER_SCRIPT = ROOT.parent / "shared" / "peers" / "splishsplash_dambreak.py"
# (case, warpsph --set values, peer --vorticity, radius, end time): the performance issue's three cases
PEER_CASES = [
    ("dam_break_3d_r0.025_1s", [], "none", 0.025, 1.0),
    ("dam_break_3d_r0.025_1s_micropolar", ['fluid.vorticity="micropolar"', "fluid.micropolar.transfer_coefficient=0.1",
                                           "fluid.micropolar.inverse_microinertia=0.5", "fluid.micropolar.angular_xsph=0.025"], "micropolar", 0.025, 1.0),
    ("dam_break_3d_r0.0125_0.3s", [], "none", 0.0125, 0.3),
]
BASELINE = ("import warp as wp; wp.config.quiet = True; wp.init(); import warpsph, warpsph.cli, warpsph.simulation, "
            "warpsph.io.usd; import pxr.Usd")


def timed_child(cmd, cwd) -> tuple[float, float]:
    """Run cmd (a list) to its end; (wall seconds, peak resident MiB of the child) from wait4's rusage.
    Its standard output goes to <cwd>/stdout.txt."""
    t0 = time.perf_counter()
    with open(Path(cwd) / "stdout.txt", "wb") as out, open(Path(cwd) / "stderr.txt", "wb+") as errors:
        proc = subprocess.Popen(cmd, cwd=cwd, stdout=out, stderr=errors)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        errors.seek(0)
        err = errors.read().decode(errors="replace")
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"benchmark: {' '.join(cmd)} failed (exit {proc.returncode}): {err.strip()[-400:]}")
    return wall, usage.ru_maxrss / 1024.0  # Linux: kilobytes


def write_bytecode_cache() -> None:
    """warpsph's __pycache__ written (as after a pip install or a first run), whatever PYTHONDONTWRITEBYTECODE says."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    subprocess.run([sys.executable, "-m", "compileall", "-q", str(ROOT / "warpsph")], env=env, check=True, stdout=subprocess.DEVNULL)


def peer_pairs(pairs: int, cases, csv_path) -> int:
    """The whole-command comparison against SPlisHSPlasH (module docstring: --peer)."""
    if not PEER_SCRIPT.exists():
        raise SystemExit(f"benchmark: {PEER_SCRIPT}: the peer script is not there (it lives in the workspace's shared/peers)")
    write_bytecode_cache()
    warpsph_cmd = [sys.executable, "-m", "warpsph", "run", "dam_break", "-q", "--overwrite"]
    rows = []
    with tempfile.TemporaryDirectory(prefix="warpsph-bench-") as work:
        _, baseline = timed_child([sys.executable, "-c", BASELINE], work)
        for case, settings, peer_vorticity, radius, end_time in cases:
            ours = warpsph_cmd + ["--output", "bench.usdc", "--end-time", str(end_time), "--set", f"simulation.particle_radius={radius}"]
            for value in settings:
                ours += ["--set", value]
            peer = [sys.executable, str(PEER_SCRIPT), "--radius", str(radius), "--end-time", str(end_time), "--vorticity", peer_vorticity]
            timed_child(ours, work), timed_child(peer, work)  # warm-up pair: kernel cache, boundary cache, the peer's venv
            a, b = [], []
            for k in range(pairs):
                a.append(timed_child(ours, work))
                b.append(timed_child(peer, work))
                print(f"{case} pair {k + 1}/{pairs}: warpsph {a[-1][0]:.2f} s, SPlisHSPlasH {b[-1][0]:.2f} s, ratio {a[-1][0] / b[-1][0]:.3f}", flush=True)
            peer_said = dict(w.split("=", 1) for w in (Path(work) / "stdout.txt").read_text().split() if "=" in w)
            last = (Path(work) / "bench.diagnostics.csv").read_text().splitlines()
            ours_said = dict(zip(last[0].split(","), last[-1].split(",")))
            ratio = [x[0] / y[0] for x, y in zip(a, b)]
            med = statistics.median
            figures = {"warpsph_wall_s_median": med(x[0] for x in a), "splishsplash_wall_s_median": med(y[0] for y in b),
                       "ratio_wall_median": med(ratio), "ratio_wall_min": min(ratio), "ratio_wall_max": max(ratio),
                       "warpsph_peak_mib": max(x[1] for x in a), "splishsplash_peak_mib": max(y[1] for y in b),
                       "warpsph_after_import_mib": baseline, "warpsph_above_baseline_mib": max(x[1] for x in a) - baseline,
                       "pairs": pairs, "warpsph_fluid_particles": int(float(ours_said["fluid_particles"])),
                       "warpsph_steps": int(float(ours_said["steps"])), "splishsplash_fluid_particles": int(peer_said.get("fluid_particles", 0)),
                       "splishsplash_steps": int(peer_said.get("steps", 0)), "cores": os.cpu_count()}
            print(f"{case}: warpsph {figures['warpsph_wall_s_median']:.2f} s, SPlisHSPlasH {figures['splishsplash_wall_s_median']:.2f} s, "
                  f"ratio {figures['ratio_wall_median']:.3f} ({min(ratio):.3f} .. {max(ratio):.3f}), peak {figures['warpsph_peak_mib']:.0f} "
                  f"(after imports {baseline:.0f}, above {figures['warpsph_above_baseline_mib']:.0f}) against {figures['splishsplash_peak_mib']:.0f} MiB",
                  flush=True)
            rows += [{"case": f"{case}_whole_process", "figure": k, "value": round(v, 4) if isinstance(v, float) else v}
                     for k, v in figures.items()]
    if csv_path:
        sys.path.insert(0, str(ROOT / "scripts"))
        from resultlog import append_rows

        append_rows(csv_path, rows, command=f"python scripts/benchmark.py --peer --pairs {pairs}")
        print(f"wrote {len(rows)} rows to {csv_path}")
    return 0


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
                    help="step graph capture (auto: on a GPU and on the CPU); several values time each")
    ap.add_argument("--vorticity", choices=["none", "confinement", "micropolar"], nargs="+", default=["none"])
    ap.add_argument("--scene", default="dam_break", help="shipped scene to time (dam_break, dam_break_obstacle, ...)")
    ap.add_argument("--sampling", action="store_true", help="also time the obstacle surface sampling of the shipped scenes (uncached)")
    ap.add_argument("--output", help="write the USD of the last run here (default: no output, timing the solver only)")
    ap.add_argument("--json", action="store_true", help="print one JSON object per run")
    ap.add_argument("--peer", action="store_true", help="whole commands against SPlisHSPlasH in alternating pairs (see above)")
    ap.add_argument("--pairs", type=int, default=5, help="--peer: timed pairs per case (after one warm-up pair)")
    ap.add_argument("--cases", nargs="+", choices=[c[0] for c in PEER_CASES], help="--peer: only these cases")
    ap.add_argument("--csv", default=str(ROOT / "results" / "benchmark.csv"), help="--peer: append the rows here ('' for none)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="scene override for every run, as warpsph run --set (e.g. fluid.viscosity_operator=\\\"consistent\\\")")
    a = ap.parse_args()
    if a.peer:
        return peer_pairs(a.pairs, [c for c in PEER_CASES if not a.cases or c[0] in a.cases], a.csv)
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
