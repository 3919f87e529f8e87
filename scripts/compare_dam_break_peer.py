#!/usr/bin/env python3
"""The 2D Martin & Moyce dam break in warpsph and in SPlisHSPlasH, side by side against the data.

Builds SPlisHSPlasH's scene from scenes/dam_break_2d.toml (the same column, tank, particle lattice,
rest density, kinematic viscosity on the fluid and on the walls (no-slip), DFSPH tolerances, CFL
factor and dt_max), runs both codes to T = --t-max and prints, at every reference point, the front
Z = (max x + r) / a of each against Martin & Moyce (1952), with T = t sqrt(2 g / a).

  python scripts/compare_dam_break_peer.py                    # warpsph r = 0.005, peer r = 0.005, 0.0025, 0.00125
  python scripts/compare_dam_break_peer.py --radius 0.0025 --peer-radius 0.00125

SPlisHSPlasH (pysplishsplash 2.19.0) runs in the virtual environment that
../shared/peers/splishsplash_dambreak.py creates on its first call (a one-time install).
"""
from __future__ import annotations

import argparse
import importlib.util
import inspect
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PEER_SCRIPT = ROOT.parent / "shared" / "peers" / "splishsplash_dambreak.py"
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

import warpsph  # noqa: E402
from validate_dam_break import A, G, T_PER_SECOND, compare, front_history  # noqa: E402
from warpsph.data import read_reference  # noqa: E402
from warpsph.probes import fit_time_shift, surge_front  # noqa: E402
from warpsph.errors import WarpsphError  # noqa: E402

SCENE = ROOT / "scenes" / "dam_break_2d.toml"

PEER_CFL_SCALE = 0.4
"""SPlisHSPlasH's CFL step is cflFactor 0.4 (2r) / v_max, warpsph's cfl (2r) / v_max: cflFactor = cfl / 0.4
(warpsph's default cfl 0.4 is the peer's cflFactor 1)."""

RUNNER = r'''
import json, sys, time
import numpy as np
import pysplishsplash as sph
# SURGE_FRONT
scene_file, end_time, out_dir, radius = sys.argv[1], float(sys.argv[2]), sys.argv[3], float(sys.argv[4])
base = sph.Exec.SimulatorBase()
base.init(sceneFile=scene_file, useGui=False, useCache=False, stopAt=end_time, outputDir=out_dir, initialPause=False)
base.initSimulation()
base.setValueFloat(base.STOP_AT, end_time)
t, front = [], []
def sample():
    fluid = sph.Simulation.getCurrent().getFluidModel(0)
    x = np.array(fluid.getFieldBuffer("position"), copy=False)[: fluid.numActiveParticles()]
    t.append(float(sph.TimeManager.getCurrent().getTime()))
    front.append(surge_front(x, radius))
sample()
base.setTimeStepCB(sample)
t0 = time.perf_counter(); base.runSimulation(); wall = time.perf_counter() - t0
fluid = sph.Simulation.getCurrent().getFluidModel(0)
print("PEER-RESULT " + json.dumps({"t": t, "front": front, "fluid_particles": fluid.numActiveParticles(),
                                   "steps": len(t) - 1, "wall_s": wall}))
base.cleanup()
'''


def peer_scene(scene, data_dir: str) -> dict:
    """SPlisHSPlasH's JSON scene for a warpsph 2D column-in-a-tank scene (one fluid block, one closed
    no-slip box wall, DFSPH). The box surface sits one radius outside the wall (where warpsph puts its
    first boundary layer) and the block is widened by r so the peer fills the same lattice."""
    sim, fluid, solver = scene.simulation, scene.fluid, scene.solver
    if sim.dimension != 2 or len(scene.fluid_blocks) != 1 or len(scene.walls) != 1 or solver.name != "dfsph":
        raise WarpsphError(f"{scene.path}: the peer comparison needs a 2D scene with one fluid block, one wall and DFSPH")
    block, wall = scene.fluid_blocks[0], scene.walls[0]
    if not wall.inside or wall.shape != "box" or wall.slip != "no-slip":
        raise WarpsphError(f"{scene.path}: walls[0]: the peer comparison needs a closed no-slip container box")
    if abs(block.max[0] - block.min[0] - A) > 1e-9 or abs(sim.gravity[1] + G) > 1e-9:
        raise WarpsphError(f"{scene.path}: the comparison assumes a column of width {A} m and gravity -{G} m/s^2")
    r, opts = sim.particle_radius, solver.options
    lo, hi = np.array(wall.min[:2]) - r, np.array(wall.max[:2]) + r
    return {
        "Configuration": {
            "sim2D": True, "particleRadius": r, "simulationMethod": 4, "gravitation": list(sim.gravity),
            "timeStepSize": min(1e-4, sim.dt_max), "cflMethod": 1, "cflFactor": sim.cfl / PEER_CFL_SCALE, "cflMaxTimeStepSize": sim.dt_max,
            "boundaryHandlingMethod": 0, "enableVTKExport": False, "enablePartioExport": False,
            "DFSPH": {"minIterations": opts["min_iterations"], "maxIterations": opts["max_iterations"],
                      "maxError": 100 * opts["max_density_error"],  # percent in SPlisHSPlasH
                      "maxIterationsV": opts["max_iterations"], "maxErrorV": 100 * opts["max_divergence_error"],
                      "enableDivergenceSolver": bool(opts["divergence_solve"])},
        },
        "Materials": [{"id": "Fluid", "density0": fluid.rest_density, "viscosityMethod": 1 if fluid.viscosity > 0 else 0,
                       "Standard viscosity": {"viscosity": fluid.viscosity, "viscosityBoundary": fluid.viscosity}}],
        "RigidBodies": [{
            "geometryFile": os.path.join(data_dir, "models", "UnitBox.obj"),
            "translation": [*((lo + hi) / 2).tolist(), 0.0], "rotationAxis": [1, 0, 0], "rotationAngle": 0,
            "scale": [*(hi - lo).tolist(), 1.0], "isDynamic": False, "isWall": True, "samplingMode": 1,
            "mapInvert": True, "mapThickness": 0.0, "mapResolution": [20, 20, 4]}],
        "FluidBlocks": [{"denseMode": 0, "start": [block.min[0] - r, block.min[1] - r, -0.5],
                         "end": [block.max[0] + r, block.max[1] + r, 0.5], "translation": [0, 0, 0], "scale": [1, 1, 1]}],
    }


def load_peer_helpers():
    """ensure_venv and system_libgldispatch from ../shared/peers/splishsplash_dambreak.py."""
    if not PEER_SCRIPT.is_file():
        raise WarpsphError(f"{PEER_SCRIPT}: not found (the peer comparison needs ../shared beside the repository)")
    spec = importlib.util.spec_from_file_location("splishsplash_dambreak", PEER_SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def peer_front(radius: float, t_max: float):
    """(T, Z) of SPlisHSPlasH's front, one sample per time step, with its particle count, steps and wall s."""
    helpers = load_peer_helpers()
    python = helpers.ensure_venv()
    data_dir = os.path.join(os.path.dirname(python), "data")
    scene = warpsph.load_scene(SCENE, overrides=[f"simulation.particle_radius={radius}"])
    end = t_max / T_PER_SECOND
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "dam_break_2d.json")
        Path(path).write_text(json.dumps(peer_scene(scene, data_dir)))
        runner = os.path.join(tmp, "runner.py")
        Path(runner).write_text(RUNNER.replace("# SURGE_FRONT", inspect.getsource(surge_front)))
        env = dict(os.environ, LD_PRELOAD=helpers.system_libgldispatch())
        out = subprocess.run([python, runner, path, repr(end), os.path.join(tmp, "out"), repr(radius)],
                             env=env, capture_output=True, text=True)
    lines = [line for line in out.stdout.splitlines() if line.startswith("PEER-RESULT ")]
    if out.returncode != 0 or not lines:
        sys.exit(f"peer run failed (exit {out.returncode}):\n{out.stdout[-2000:]}\n{out.stderr[-2000:]}")
    res = json.loads(lines[-1][len("PEER-RESULT "):])
    T = np.array(res["t"]) * T_PER_SECOND
    return T, np.array(res["front"]) / A, res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--radius", type=float, default=0.005, help="warpsph particle radius [m]")
    ap.add_argument("--peer-radius", type=float, nargs="+", default=[0.005, 0.0025, 0.00125],
                    help="SPlisHSPlasH radii [m]; it needs r <= 0.0025 to converge on this column")
    ap.add_argument("--t-max", type=float, default=3.0, help="largest non-dimensional time T compared")
    ap.add_argument("--plot", help="write a PNG of every Z(T) against the reference (matplotlib, extra `plot`)")
    a = ap.parse_args()
    if a.radius <= 0 or a.t_max <= 0 or any(r <= 0 for r in a.peer_radius):
        raise WarpsphError("--radius, --peer-radius and --t-max must be > 0")
    first = read_reference("martin_moyce_1952_front")["T"].min()
    if a.t_max < first:
        raise WarpsphError(f"--t-max {a.t_max}: the first reference point is at T = {first}")
    columns, curves = [], []
    t0 = time.perf_counter()
    T, Z, sim, _ = front_history(a.radius, a.t_max, "dfsph")
    columns.append((f"warpsph r={a.radius:g}", compare(T, Z, a.t_max)))
    curves.append((f"warpsph, r = {a.radius:g} m", T, Z))
    print(f"warpsph: r = {a.radius:g} m, {sim.model.fluid_count} fluid particles, {sim.step_count} steps, "
          f"{time.perf_counter() - t0:.1f} s wall")
    for r in a.peer_radius:
        T, Z, res = peer_front(r, a.t_max)
        columns.append((f"peer r={r:g}", compare(T, Z, a.t_max)))
        curves.append((f"SPlisHSPlasH, r = {r:g} m", T, Z))
        print(f"peer=splishsplash: r = {r:g} m, {res['fluid_particles']} fluid particles, {res['steps']} steps, "
              f"{res['wall_s']:.1f} s wall")
    t_ref, z_ref = columns[0][1][0], columns[0][1][1]
    print("     T   Z_ref  " + "  ".join(f"{name:>22s}" for name, _ in columns))
    for i, (t, z) in enumerate(zip(t_ref, z_ref)):
        cells = "  ".join(f"{c[2][i]:8.3f} ({100 * c[3][i]:+5.1f} %)".rjust(22) for _, c in columns)
        print(f"  {t:5.3f}  {z:5.3f}  {cells}")
    for (name, c), (_, T, Z) in zip(columns, curves):
        shift, shifted = fit_time_shift(T, Z, t_ref, z_ref)
        print(f"{name}: error {100 * c[3].min():+.1f} .. {100 * c[3].max():+.1f} % over {len(t_ref)} points with T <= {a.t_max}; "
              f"fitted release delay dT = {shift:.3f}, after it {100 * shifted.min():+.1f} .. {100 * shifted.max():+.1f} %")
    if a.plot:
        plot(curves, a.t_max, a.plot)
        print(f"wrote {a.plot}")
    return 0


def plot(curves, t_max: float, path: str) -> None:
    """Z(T) of each run (lines) and Martin & Moyce's points, with the +-10 % band around the data."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ref = read_reference("martin_moyce_1952_front")
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for name, T, Z in curves:
        ax.plot(T, Z, "-" if name.startswith("warpsph") else "--", lw=2 if name.startswith("warpsph") else 1.2, label=name)
    for s in np.unique(ref["series"]):
        m = ref["series"] == s
        ax.errorbar(ref["T"][m], ref["Z"][m], yerr=0.1 * ref["Z"][m], fmt="o", ms=4, capsize=2,
                    label=s.replace("MartinMoyce1952_n2eq2_", "Martin & Moyce, ") + " (+-10 %)")
    ax.set_xlabel("T = t sqrt(2g/a)")
    ax.set_ylabel("Z = z / a")
    ax.set_xlim(0, t_max)
    ax.set_ylim(0.9, 1.1 * max(float(np.interp(t_max, T, Z)) for _, T, Z in curves))
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    try:
        sys.exit(main())
    except WarpsphError as e:
        print(f"{Path(__file__).name}: error: {e}", file=sys.stderr)
        sys.exit(2)
