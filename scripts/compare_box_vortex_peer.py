#!/usr/bin/env python3
"""The box vortex side by side with SPlisHSPlasH: a 2D Lamb-Oseen vortex in a closed box.

Both codes start from the same lattice: --n x --n fluid particles of radius r = 0.5 / n filling the unit
square [0, 1]^2 (warpsph's fluid block; SPlisHSPlasH's 2D fluid block, its positions checked against
warpsph's), no gravity, the velocity of a Lamb-Oseen vortex at the centre (0.5, 0.5),

    u_theta(rho) = Gamma / (2 pi rho) (1 - exp(-rho^2 / rc^2)),   rc = 0.1 m,
    Gamma = 2 pi rc u_max / 0.6382 (peak speed u_max = 1 m/s at rho = 1.121 rc),

DFSPH, the "standard" viscosity nu = 0.01 (SPlisHSPlasH's "Standard viscosity", whose wall term is off
by default, so warpsph's walls are free-slip), CFL 0.4 (SPlisHSPlasH's cflFactor 1: its step is
cflFactor 0.4 (2r) / v_max, compare_dam_break_peer.py), dt <= 5 ms (SPlisHSPlasH: at most warpsph's
mean step, which warpsph's explicit viscous limit 0.06 (2r)^2 / nu holds to 2.4 ms at 50 x 50, so both
take about as many steps), and prints the kinetic energy left at --end-time (KE(t) / KE(0)) for
classical SPH and the micropolar model (SPlisHSPlasH's "Bender et al. 2017" with its dam-break
settings: vorticity nu_t 0.1, viscosityOmega 0.05, inertiaInverse 0.5; warpsph's published form with
transfer_coefficient 0.1, inverse_microinertia 0.5, angular_xsph = 0.05 x 0.5).

The box: warpsph's wall particles (2 layers) outside [0, 1]^2; SPlisHSPlasH's volume map (its 2D
examples' boundary) of the box [-2r, 1 + 2r]^2, 3r from the outer particle rows as in its 2D dam
break. A mesh on [0, 1]^2 or [-r, 1 + r]^2 overlaps the outer rows in its volume map (density up to
1400 kg/m^3 there at 20 x 20, and the resting box blows up); [-2r, 1 + 2r]^2 leaves the resting box at
rest (|v| < 0.03 m/s after 0.1 s). Its boundary particles (Akinci 2012, compare_dam_break_peer.py's
choice) do not hold a completely filled 2D box at rest (2.8 m/s after 0.05 s).

  python scripts/compare_box_vortex_peer.py --n 50 --end-time 2 --csv results/validation.csv

The peer runs in the virtual environment $PEER_VENV (default ~/.cache/warpsph-peers/splishsplash, with
pysplishsplash installed, as /work/shared/peers/splishsplash_dambreak.py creates it).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

import warpsph  # noqa: E402
from warpsph.errors import WarpsphError  # noqa: E402
from warpsph.scene.loading import parse_scene  # noqa: E402

VENV = os.environ.get("PEER_VENV", os.path.expanduser("~/.cache/warpsph-peers/splishsplash"))
CORE = 0.1          # Lamb-Oseen core radius rc [m]
U_MAX = 1.0         # peak speed [m/s]
PEAK_A = 1.2564312086261697  # a = (rho / rc)^2 at the peak of (1 - exp(-a)) / sqrt(a)
GAMMA = 2.0 * math.pi * CORE * U_MAX * math.sqrt(PEAK_A) / (1.0 - math.exp(-PEAK_A))  # circulation [m^2/s]
NU = 0.01           # kinematic viscosity [m^2/s]
CFL, DT_MAX = 0.4, 0.005
PEER_CFL_SCALE = 0.4  # SPlisHSPlasH's CFL step is cflFactor 0.4 (2r) / v_max (compare_dam_break_peer.py)
MICROPOLAR = {"nu_t": 0.1, "viscosity_omega": 0.05, "inertia_inverse": 0.5}


def lamb_oseen(position: np.ndarray) -> np.ndarray:
    """Velocity [m/s] (n,3) of the Lamb-Oseen vortex at (0.5, 0.5) at positions (n,3) [m]."""
    dx, dy = position[:, 0] - 0.5, position[:, 1] - 0.5
    r2 = np.maximum(dx * dx + dy * dy, 1e-30)
    speed_over_r = GAMMA / (2.0 * math.pi * r2) * (1.0 - np.exp(-r2 / CORE**2))
    return np.c_[-dy * speed_over_r, dx * speed_over_r, np.zeros_like(dx)]


# --- warpsph --------------------------------------------------------------------------------------

def warpsph_scene(n: int, end_time: float, micropolar: bool) -> dict:
    """The box vortex as a warpsph scene dict (no initial velocity: set from lamb_oseen afterwards)."""
    fluid = {"viscosity": NU, "viscosity_operator": "standard", "vorticity": "none"}
    if micropolar:
        fluid.update(vorticity="micropolar", micropolar={
            "transfer_coefficient": MICROPOLAR["nu_t"], "inverse_microinertia": MICROPOLAR["inertia_inverse"],
            "angular_xsph": MICROPOLAR["viscosity_omega"] * MICROPOLAR["inertia_inverse"]})
    return {"simulation": {"dimension": 2, "particle_radius": 0.5 / n, "gravity": [0.0, 0.0], "end_time": end_time,
                           "fps": 10, "cfl": CFL, "dt_max": DT_MAX},
            "solver": {"name": "dfsph"}, "fluid": fluid,
            "fluid_blocks": [{"min": [0.0, 0.0], "max": [1.0, 1.0]}],
            "walls": [{"name": "Box", "min": [0.0, 0.0], "max": [1.0, 1.0], "slip": "free-slip", "layers": 2}]}


def run_warpsph(n: int, end_time: float, micropolar: bool) -> dict:
    """KE(0), KE(end) [J per m], the lattice (n,2) and the particle count of one warpsph run."""
    sim = warpsph.Simulation(parse_scene(warpsph_scene(n, end_time, micropolar), "box_vortex_2d.toml"))
    f = sim.fluid_numpy()
    sim.set_fluid_numpy(velocity=lamb_oseen(f["position"]))
    ke0 = kinetic_energy(sim.fluid_numpy())
    sim.run()
    return {"ke0": ke0, "ke_end": kinetic_energy(sim.fluid_numpy()), "lattice": f["position"][:, :2],
            "particles": sim.model.fluid_count, "steps": sim.step_count}


def kinetic_energy(f: dict) -> float:
    """0.5 sum m |v|^2 of warpsph's fluid arrays."""
    return float(0.5 * np.sum(f["mass"] * np.sum(f["velocity"] ** 2, axis=1)))


# --- SPlisHSPlasH --------------------------------------------------------------------------------

def peer_scene(n: int, micropolar: bool, data_dir: str, dt_max: float = DT_MAX) -> dict:
    """The box vortex as a SPlisHSPlasH 2D scene (the fluid block's lattice is checked against warpsph's)."""
    r = 0.5 / n
    material = {"id": "Fluid", "density0": 1000, "viscosityMethod": 1, "Standard viscosity": {"viscosity": NU}}
    if micropolar:
        material.update({"vorticityMethod": 1, "Bender et al. 2017": {
            "vorticity": MICROPOLAR["nu_t"], "viscosityOmega": MICROPOLAR["viscosity_omega"],
            "inertiaInverse": MICROPOLAR["inertia_inverse"]}})
    return {
        "Configuration": {
            "sim2D": True, "particleRadius": r, "simulationMethod": 4, "gravitation": [0, 0, 0],
            "timeStepSize": 1e-4, "cflMethod": 1, "cflFactor": CFL / PEER_CFL_SCALE, "cflMaxTimeStepSize": dt_max,
            "boundaryHandlingMethod": 2, "enableVTKExport": False, "enablePartioExport": False,
            "DFSPH": {"minIterations": 2, "maxIterations": 100, "maxError": 0.05,
                      "maxIterationsV": 100, "maxErrorV": 0.1, "enableDivergenceSolver": True},
        },
        "Materials": [material],
        "RigidBodies": [{
            "geometryFile": os.path.join(data_dir, "models", "UnitBox.obj"), "translation": [0.5, 0.5, 0],
            "rotationAxis": [1, 0, 0], "rotationAngle": 0, "scale": [1 + 4 * r, 1 + 4 * r, 1], "isDynamic": False,
            "isWall": True, "mapInvert": True, "mapThickness": 0.0, "mapResolution": [2 * n, 2 * n, 4]}],
        # SPlisHSPlasH's dense-mode-0 block puts particles at start + 2r (i + 1): this start, end and
        # translation give warpsph's lattice r, 3r, ..., 1 - r
        "FluidBlocks": [{"denseMode": 0, "start": [0.0, 0.0, -1.0], "end": [1.0 + 2 * r, 1.0 + 2 * r, 1.0],
                         "translation": [-r, -r, 0.0], "scale": [1, 1, 1]}],
    }


RUNNER = r'''
import sys, json, math
import numpy as np
import pysplishsplash as sph
scene_file, end_time, out_dir, gamma, core = sys.argv[1], float(sys.argv[2]), sys.argv[3], float(sys.argv[4]), float(sys.argv[5])
base = sph.Exec.SimulatorBase()
base.init(sceneFile=scene_file, useGui=False, useCache=False, stopAt=end_time, outputDir=out_dir, initialPause=False)
base.initSimulation()
sim = sph.Simulation.getCurrent()
fluid = sim.getFluidModel(0)
n = fluid.numActiveParticles()
pos = np.array([np.array(fluid.getPosition(i)) for i in range(n)])
def lamb_oseen(p):
    dx, dy = p[0] - 0.5, p[1] - 0.5
    r2 = max(dx * dx + dy * dy, 1e-30)
    s = gamma / (2 * math.pi * r2) * (1 - math.exp(-r2 / core**2))
    return np.array([-dy * s, dx * s, 0.0])
for i in range(n):
    v = lamb_oseen(pos[i])
    fluid.setVelocity(i, v)
    fluid.setVelocity0(i, v)
def ke():
    return float(sum(0.5 * fluid.getMass(i) * float(np.dot(np.array(fluid.getVelocity(i)), np.array(fluid.getVelocity(i)))) for i in range(n)))
ke0 = ke()
tm = sph.TimeManager.getCurrent()
steps = [0]
def count():
    steps[0] += 1
base.setValueFloat(base.STOP_AT, end_time)
base.setTimeStepCB(count)
base.runSimulation()
print("PEER-RESULT " + json.dumps({"ke0": ke0, "ke_end": ke(), "time": tm.getTime(), "steps": steps[0],
                                    "particles": n, "lattice": pos[:, :2].tolist()}))
base.cleanup()
'''


def system_libgldispatch() -> str:
    """The wheel's bundled libGLdispatch crashes beside the system's libGLX: preload the system's own."""
    out = subprocess.run(["ldconfig", "-p"], capture_output=True, text=True).stdout
    for line in out.splitlines():
        if "libGLdispatch.so.0" in line and "=>" in line:
            return line.split("=>")[1].strip()
    return ""


def run_peer(n: int, end_time: float, micropolar: bool, dt_max: float = DT_MAX) -> dict:
    """KE(0), KE(end), the lattice and the particle count of one SPlisHSPlasH run (in $PEER_VENV), its
    step at most dt_max [s]."""
    py = os.path.join(VENV, "bin", "python")
    if not os.path.exists(py):
        raise WarpsphError(f"{VENV}: no peer virtual environment (create it with /work/shared/peers/splishsplash_dambreak.py)")
    with tempfile.TemporaryDirectory() as tmp:
        scene_path, runner = os.path.join(tmp, "box_vortex.json"), os.path.join(tmp, "runner.py")
        with open(scene_path, "w") as f:
            json.dump(peer_scene(n, micropolar, os.path.join(VENV, "bin", "data"), dt_max), f)
        with open(runner, "w") as f:
            f.write(RUNNER)
        out = subprocess.run([py, runner, scene_path, repr(end_time), os.path.join(tmp, "out"), repr(GAMMA), repr(CORE)],
                             env=dict(os.environ, LD_PRELOAD=system_libgldispatch()), capture_output=True, text=True)
    lines = [line for line in out.stdout.splitlines() if line.startswith("PEER-RESULT ")]
    if out.returncode != 0 or not lines:
        raise WarpsphError(f"SPlisHSPlasH run failed (exit {out.returncode}): {out.stderr.strip()[-500:]}")
    r = json.loads(lines[-1][len("PEER-RESULT "):])
    r["lattice"] = np.array(r["lattice"])
    return r


def lattice_offset(a: np.ndarray, b: np.ndarray) -> float:
    """Largest distance [m] between the two codes' sorted lattices (inf if the counts differ)."""
    if a.shape != b.shape:
        return math.inf
    key = lambda p: p[np.lexsort((np.round(p[:, 1], 9), np.round(p[:, 0], 9)))]  # noqa: E731
    return float(np.max(np.linalg.norm(key(a) - key(b), axis=1)))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=50, help="particles per side (default 50)")
    ap.add_argument("--end-time", type=float, default=2.0, help="simulated time [s] (default 2)")
    ap.add_argument("--csv", help="append the figures to this results CSV")
    args = ap.parse_args()
    rows = []
    try:
        for name, micropolar in (("classical", False), ("micropolar", True)):
            w = run_warpsph(args.n, args.end_time, micropolar)
            p = run_peer(args.n, args.end_time, micropolar, min(DT_MAX, args.end_time / w["steps"]))
            rows.append({"name": name, "warpsph": w["ke_end"] / w["ke0"], "splishsplash": p["ke_end"] / p["ke0"],
                         "offset": lattice_offset(w["lattice"], p["lattice"]), "particles": (w["particles"], p["particles"]),
                         "steps": (w["steps"], p["steps"])})
            print(f"{name}: warpsph {w['steps']} steps, SPlisHSPlasH {p['steps']} steps (t = {p['time']:.3f} s)", flush=True)
    except WarpsphError as e:
        print(f"compare_box_vortex_peer.py: error: {e}", file=sys.stderr)
        return 2
    print(f"\nLamb-Oseen vortex in the unit box, {args.n} x {args.n}, KE left at {args.end_time:g} s (KE(t) / KE(0))\n")
    print("| method | warpsph | SPlisHSPlasH | difference | particles (warpsph / SPlisHSPlasH) | lattice offset [m] |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['name']} | {r['warpsph']:.3f} | {r['splishsplash']:.3f} | {r['warpsph'] - r['splishsplash']:+.3f} | "
              f"{r['particles'][0]} / {r['particles'][1]} | {r['offset']:.2g} |")
    if args.csv:
        from resultlog import append_rows

        append_rows(args.csv, [{"case": f"box_vortex_{args.n}x{args.n}_{r['name']}_{code}", "figure": f"ke_left_{args.end_time:g}s", "value": r[code]}
                               for r in rows for code in ("warpsph", "splishsplash")],
                    command="python scripts/compare_box_vortex_peer.py " + " ".join(sys.argv[1:]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
