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

The box: warpsph's wall particles (2 layers) outside [0, 1]^2, free-slip; SPlisHSPlasH gets the same
particles as its Akinci et al. 2012 boundary particles (`--peer-boundary particles`, the default: written
to a bgeo file it reads, `write_bgeo`), so both codes see the same walls and compute the same volumes
1 / sum_k W_bk. Its own 2D sampling of a box mesh is a single row 1.75 r apart, which does not hold a
filled box at rest (2.8 m/s after 0.05 s). `--peer-boundary volume-map` is the earlier setup: its volume
map of the box [-2r, 1 + 2r]^2 (a mesh on [0, 1]^2 or [-r, 1 + r]^2 overlaps the outer rows, density up to
1,500 kg/m^3). There the outer rows have 0.85 rho0 at rest: the fluid has room to spread, and in the
vortex it does, so the core cavitates (116 particles below 0.95 rho0, down to 455 kg/m^3, at 0.14 s)
and collapses at 0.15 s (KE -11 % in four steps). That run is not a closed box vortex.

--published runs warpsph as PUBLISHED_METHOD (plain kernel gradients, SPlisHSPlasH's particle mass and
Jacobi weight 0.5);
--set KEY=VALUE adds warpsph scene overrides; --core sets rc. The script prints KE(t) / KE(0) every
0.1 s for both codes and the largest difference of the two curves.

  python scripts/compare_box_vortex_peer.py --n 50 --end-time 2 --published --csv results/validation.csv
  python scripts/compare_box_vortex_peer.py --n 50 --end-time 2 --published --core 0.05

The peer runs in the virtual environment $PEER_VENV (default ~/.cache/warpsph-peers/splishsplash, with
pysplishsplash installed, as /work/shared/peers/splishsplash_dambreak.py creates it).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import struct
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
from warpsph.scene.overrides import apply_overrides  # noqa: E402

VENV = os.environ.get("PEER_VENV", os.path.expanduser("~/.cache/warpsph-peers/splishsplash"))
CORE = 0.1          # Lamb-Oseen core radius rc [m]
U_MAX = 1.0         # peak speed [m/s]
PEAK_A = 1.2564312086261697  # a = (rho / rc)^2 at the peak of (1 - exp(-a)) / sqrt(a)


def circulation(core: float = CORE) -> float:
    """Gamma [m^2/s] of the Lamb-Oseen vortex of core radius `core` [m] whose peak speed is U_MAX."""
    return 2.0 * math.pi * core * U_MAX * math.sqrt(PEAK_A) / (1.0 - math.exp(-PEAK_A))


GAMMA = circulation()  # circulation [m^2/s] of the default core
NU = 0.01           # kinematic viscosity [m^2/s]
CFL, DT_MAX = 0.4, 0.005
PEER_CFL_SCALE = 0.4  # SPlisHSPlasH's CFL step is cflFactor 0.4 (2r) / v_max (compare_dam_break_peer.py)
MICROPOLAR = {"nu_t": 0.1, "viscosity_omega": 0.05, "inertia_inverse": 0.5}
SAMPLE_INTERVAL = 0.1  # [s] KE(t) is sampled at the first step past each multiple of this
PUBLISHED_METHOD = ("solver.gradient_correction=false", "fluid.particle_mass=spacing_volume", "solver.relaxation=0.5")
"""warpsph's overrides for the published method as SPlisHSPlasH implements it: the DFSPH solves with plain
kernel gradients (Bender & Koschier 2017; warpsph's base corrects them, `solver.gradient_correction`),
SPlisHSPlasH's particle mass rho0 (2r)^2 (`fluid.particle_mass`; warpsph's default makes the start lattice's
interior exactly rho0, SPlisHSPlasH's is 0.086 % denser and so holds a background pressure) and its Jacobi
weight 0.5 (`solver.relaxation`; its iteration is p_i <- max(p_i + 0.5 residual_i factor_i / dt^k, 0)).
The rest already agrees or does not matter here (docs/methods.md, "warpsph and SPlisHSPlasH"): the
kernel, the solves' tolerances, iteration counts and warm start, the standard viscosity, the micropolar
coefficients, the CFL step."""


def lamb_oseen(position: np.ndarray, core: float = CORE) -> np.ndarray:
    """Velocity [m/s] (n,3) of the Lamb-Oseen vortex of core radius `core` [m] (peak speed U_MAX) at
    (0.5, 0.5) at positions (n,3) [m]."""
    dx, dy = position[:, 0] - 0.5, position[:, 1] - 0.5
    r2 = np.maximum(dx * dx + dy * dy, 1e-30)
    speed_over_r = circulation(core) / (2.0 * math.pi * r2) * (1.0 - np.exp(-r2 / core**2))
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


def run_warpsph(n: int, end_time: float, micropolar: bool, core: float = CORE, overrides=()) -> dict:
    """KE(0), KE(end) [J per m], the lattice (n,2) and the particle count of one warpsph run; overrides:
    "key.path=value" strings applied to the scene (as `warpsph run --set`)."""
    data = apply_overrides(warpsph_scene(n, end_time, micropolar), list(overrides), "box_vortex_2d.toml")
    sim = warpsph.Simulation(parse_scene(data, "box_vortex_2d.toml"))
    f = sim.fluid_numpy()
    sim.set_fluid_numpy(velocity=lamb_oseen(f["position"], core))
    ke0 = kinetic_energy(sim.fluid_numpy())
    curve = [(0.0, ke0)]

    def sample(s) -> None:  # KE at the first step past each multiple of SAMPLE_INTERVAL
        if s.time >= len(curve) * SAMPLE_INTERVAL - 1e-9:
            curve.append((s.time, kinetic_energy(s.fluid_numpy())))

    sim.run(progress=sample)
    return {"ke0": ke0, "ke_end": kinetic_energy(sim.fluid_numpy()), "lattice": f["position"][:, :2],
            "particles": sim.model.fluid_count, "steps": sim.step_count, "curve": np.array(curve)}


def kinetic_energy(f: dict) -> float:
    """0.5 sum m |v|^2 of warpsph's fluid arrays."""
    return float(0.5 * np.sum(f["mass"] * np.sum(f["velocity"] ** 2, axis=1)))


# --- SPlisHSPlasH --------------------------------------------------------------------------------

PEER_BOUNDARIES = ("particles", "volume-map")
WALLS_FILE = "walls.bgeo"  # the boundary particles' file, beside the peer's scene file


def peer_scene(n: int, micropolar: bool, data_dir: str, dt_max: float = DT_MAX, boundary: str = "particles") -> dict:
    """The box vortex as a SPlisHSPlasH 2D scene (the fluid block's lattice is checked against warpsph's).

    boundary "particles": SPlisHSPlasH's Akinci et al. 2012 boundary particles (boundaryHandlingMethod 0)
    read from WALLS_FILE, which `run_peer` writes from warpsph's own wall particles (`wall_particles`), so
    both codes see the same walls (and compute the same Akinci volumes 1 / sum_k W_bk from them).
    "volume-map": its volume map (Bender et al. 2019) of the box [-2r, 1 + 2r]^2 (the earlier setup: its
    outer rows have 0.85 rho0 at rest, so the fluid has room to spread and the vortex core cavitates)."""
    if boundary not in PEER_BOUNDARIES:
        raise ValueError(f"boundary must be one of {PEER_BOUNDARIES}, not {boundary!r}")
    r = 0.5 / n
    material = {"id": "Fluid", "density0": 1000, "viscosityMethod": 1, "Standard viscosity": {"viscosity": NU}}
    if micropolar:
        material.update({"vorticityMethod": 1, "Bender et al. 2017": {
            "vorticity": MICROPOLAR["nu_t"], "viscosityOmega": MICROPOLAR["viscosity_omega"],
            "inertiaInverse": MICROPOLAR["inertia_inverse"]}})
    box = {"geometryFile": os.path.join(data_dir, "models", "UnitBox.obj"), "rotationAxis": [1, 0, 0], "rotationAngle": 0,
           "isDynamic": False, "isWall": True}
    if boundary == "particles":  # the particles are placed as read (translation 0, scale 1); the mesh only names the body
        box.update(particleFile=WALLS_FILE, translation=[0, 0, 0], scale=[1, 1, 1])
    else:
        box.update(translation=[0.5, 0.5, 0], scale=[1 + 4 * r, 1 + 4 * r, 1], mapInvert=True, mapThickness=0.0,
                   mapResolution=[2 * n, 2 * n, 4])
    return {
        "Configuration": {
            "sim2D": True, "particleRadius": r, "simulationMethod": 4, "gravitation": [0, 0, 0],
            "timeStepSize": 1e-4, "cflMethod": 1, "cflFactor": CFL / PEER_CFL_SCALE, "cflMaxTimeStepSize": dt_max,
            "boundaryHandlingMethod": 0 if boundary == "particles" else 2, "enableVTKExport": False, "enablePartioExport": False,
            "DFSPH": {"minIterations": 2, "maxIterations": 100, "maxError": 0.05,
                      "maxIterationsV": 100, "maxErrorV": 0.1, "enableDivergenceSolver": True},
        },
        "Materials": [material],
        "RigidBodies": [box],
        # SPlisHSPlasH's dense-mode-0 block puts particles at start + 2r (i + 1): this start, end and
        # translation give warpsph's lattice r, 3r, ..., 1 - r
        "FluidBlocks": [{"denseMode": 0, "start": [0.0, 0.0, -1.0], "end": [1.0 + 2 * r, 1.0 + 2 * r, 1.0],
                         "translation": [-r, -r, 0.0], "scale": [1, 1, 1]}],
    }


def wall_particles(n: int) -> np.ndarray:
    """Positions [m] (k,3) of warpsph's wall particles of the box vortex at n x n."""
    sim = warpsph.Simulation(parse_scene(warpsph_scene(n, 0.01, False), "box_vortex_2d.toml"))
    return sim.model.boundary_position.numpy().astype(np.float64)


def write_bgeo(path: str, points: np.ndarray) -> None:
    """Points (k,3) [m] as an uncompressed Houdini bgeo V5 file, the layout Partio's reader (SPlisHSPlasH's
    particle files) expects: big-endian magic "Bgeo", 'V', version 5, point / primitive / group / attribute
    counts (only positions), then x, y, z, w = 1 per point (float32), then an empty trailer."""
    with open(path, "wb") as f:
        f.write(struct.pack(">4sc", b"Bgeo", b"V"))
        f.write(struct.pack(">4i", 5, len(points), 0, 0))   # version, points, primitives, point groups
        f.write(struct.pack(">5i", 0, 0, 0, 0, 0))          # primitive groups, point / vertex / primitive / detail attributes
        for x, y, z in np.asarray(points, dtype=np.float64):
            f.write(struct.pack(">4f", x, y, z, 1.0))
        f.write(struct.pack(">2B", 0x00, 0xFF))


RUNNER = r'''
import sys, json, math
import numpy as np
import pysplishsplash as sph
scene_file, end_time, out_dir, gamma, core, sample = sys.argv[1], float(sys.argv[2]), sys.argv[3], float(sys.argv[4]), float(sys.argv[5]), float(sys.argv[6])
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
curve = [(0.0, ke0)]
def count():
    steps[0] += 1
    if tm.getTime() >= len(curve) * sample - 1e-9:
        curve.append((tm.getTime(), ke()))
base.setValueFloat(base.STOP_AT, end_time)
base.setTimeStepCB(count)
base.runSimulation()
boundary_count = sum(getattr(sim.getBoundaryModel(b), "numberOfParticles", lambda: 0)() for b in range(sim.numberOfBoundaryModels()))
print("PEER-RESULT " + json.dumps({"boundary_particles": boundary_count, "ke0": ke0, "ke_end": ke(), "time": tm.getTime(), "steps": steps[0],
                                    "particles": n, "lattice": pos[:, :2].tolist(), "curve": curve}))
base.cleanup()
'''


def system_libgldispatch() -> str:
    """The wheel's bundled libGLdispatch crashes beside the system's libGLX: preload the system's own."""
    out = subprocess.run(["ldconfig", "-p"], capture_output=True, text=True).stdout
    for line in out.splitlines():
        if "libGLdispatch.so.0" in line and "=>" in line:
            return line.split("=>")[1].strip()
    return ""


def run_peer(n: int, end_time: float, micropolar: bool, dt_max: float = DT_MAX, core: float = CORE,
             boundary: str = "particles") -> dict:
    """KE(0), KE(end), the KE curve, the lattice and the particle count of one SPlisHSPlasH run (in
    $PEER_VENV), its step at most dt_max [s], its walls `boundary` (`peer_scene`)."""
    py = os.path.join(VENV, "bin", "python")
    if not os.path.exists(py):
        raise WarpsphError(f"{VENV}: no peer virtual environment (create it with /work/shared/peers/splishsplash_dambreak.py)")
    with tempfile.TemporaryDirectory() as tmp:
        scene_path, runner = os.path.join(tmp, "box_vortex.json"), os.path.join(tmp, "runner.py")
        with open(scene_path, "w") as f:
            json.dump(peer_scene(n, micropolar, os.path.join(VENV, "bin", "data"), dt_max, boundary), f)
        if boundary == "particles":
            write_bgeo(os.path.join(tmp, WALLS_FILE), wall_particles(n))
        with open(runner, "w") as f:
            f.write(RUNNER)
        out = subprocess.run([py, runner, scene_path, repr(end_time), os.path.join(tmp, "out"), repr(circulation(core)), repr(core),
                              repr(SAMPLE_INTERVAL)],
                             env=dict(os.environ, LD_PRELOAD=system_libgldispatch()), capture_output=True, text=True)
    lines = [line for line in out.stdout.splitlines() if line.startswith("PEER-RESULT ")]
    if out.returncode != 0 or not lines:
        raise WarpsphError(f"SPlisHSPlasH run failed (exit {out.returncode}): {out.stderr.strip()[-500:]}")
    r = json.loads(lines[-1][len("PEER-RESULT "):])
    r["lattice"] = np.array(r["lattice"])
    r["curve"] = np.array(r["curve"])
    if boundary == "particles" and r.get("boundary_particles") != len(wall_particles(n)):
        raise WarpsphError(f"SPlisHSPlasH read {r.get('boundary_particles')} boundary particles from {WALLS_FILE}, "
                           f"warpsph has {len(wall_particles(n))}")
    return r


def lattice_offset(a: np.ndarray, b: np.ndarray) -> float:
    """Largest distance [m] between the two codes' sorted lattices (inf if the counts differ)."""
    if a.shape != b.shape:
        return math.inf
    key = lambda p: p[np.lexsort((np.round(p[:, 1], 9), np.round(p[:, 0], 9)))]  # noqa: E731
    return float(np.max(np.linalg.norm(key(a) - key(b), axis=1)))


def ke_on_grid(curve: np.ndarray, ke0: float, end_time: float) -> np.ndarray:
    """KE(t) / KE(0) at t = 0, SAMPLE_INTERVAL, ... <= end_time, interpolated linearly from (t, KE) samples."""
    grid = np.arange(0.0, end_time + 1e-9, SAMPLE_INTERVAL)
    return np.interp(grid, curve[:, 0], curve[:, 1] / ke0)


def compare(n: int, end_time: float, core: float = CORE, overrides=(), boundary: str = "particles") -> list[dict]:
    """Both methods in both codes: per method the KE left at end_time, the largest difference of the
    KE curves, the lattice offset, particle and step counts."""
    rows = []
    for name, micropolar in (("classical", False), ("micropolar", True)):
        w = run_warpsph(n, end_time, micropolar, core, overrides)
        p = run_peer(n, end_time, micropolar, min(DT_MAX, end_time / w["steps"]), core, boundary)
        cw, cp = ke_on_grid(w["curve"], w["ke0"], end_time), ke_on_grid(p["curve"], p["ke0"], end_time)
        rows.append({"name": name, "warpsph": w["ke_end"] / w["ke0"], "splishsplash": p["ke_end"] / p["ke0"],
                     "curve_gap": float(np.max(np.abs(cw - cp))), "curves": (cw, cp),
                     "offset": lattice_offset(w["lattice"], p["lattice"]), "particles": (w["particles"], p["particles"]),
                     "steps": (w["steps"], p["steps"])})
        print(f"{name}: warpsph {w['steps']} steps, SPlisHSPlasH {p['steps']} steps (t = {p['time']:.3f} s)", flush=True)
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=50, help="particles per side (default 50)")
    ap.add_argument("--end-time", type=float, default=2.0, help="simulated time [s] (default 2)")
    ap.add_argument("--core", type=float, default=CORE, help=f"vortex core radius rc [m] (default {CORE:g})")
    ap.add_argument("--published", action="store_true", help="run warpsph as the published method (PUBLISHED_METHOD: "
                    "plain kernel gradients in the solves)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="warpsph scene override (as warpsph run --set), repeatable")
    ap.add_argument("--peer-boundary", choices=PEER_BOUNDARIES, default="particles",
                    help="SPlisHSPlasH's walls: warpsph's wall particles as its Akinci boundary particles (default) or its volume map")
    ap.add_argument("--csv", help="append the figures to this results CSV")
    args = ap.parse_args()
    overrides = (list(PUBLISHED_METHOD) if args.published else []) + args.set
    try:
        rows = compare(args.n, args.end_time, args.core, overrides, args.peer_boundary)
    except WarpsphError as e:
        print(f"compare_box_vortex_peer.py: error: {e}", file=sys.stderr)
        return 2
    print(f"\nLamb-Oseen vortex (rc = {args.core:g} m) in the unit box, {args.n} x {args.n}, KE left at {args.end_time:g} s "
          f"(KE(t) / KE(0)); warpsph {' '.join(overrides) or 'defaults'}; SPlisHSPlasH walls: {args.peer_boundary}\n")
    print("| method | warpsph | SPlisHSPlasH | difference | largest curve difference | particles (warpsph / SPlisHSPlasH) | lattice offset [m] |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['name']} | {r['warpsph']:.3f} | {r['splishsplash']:.3f} | {r['warpsph'] - r['splishsplash']:+.3f} | "
              f"{r['curve_gap']:.3f} | {r['particles'][0]} / {r['particles'][1]} | {r['offset']:.2g} |")
    gain = [r["warpsph"] for r in rows], [r["splishsplash"] for r in rows]
    print(f"| micropolar gain | {gain[0][1] - gain[0][0]:+.3f} | {gain[1][1] - gain[1][0]:+.3f} | | | | |")
    print("\nKE(t) / KE(0) every", SAMPLE_INTERVAL, "s:")
    for r in rows:
        for code, c in zip(("warpsph", "SPlisHSPlasH"), r["curves"]):
            print(f"  {r['name']:10s} {code:12s} " + " ".join(f"{x:.3f}" for x in c))
    if args.csv:
        from resultlog import append_rows

        tag = f"box_vortex_{args.n}x{args.n}" + (f"_rc{args.core:g}" if args.core != CORE else "")
        append_rows(args.csv, [{"case": f"{tag}_{r['name']}_{code}", "figure": f"ke_left_{args.end_time:g}s", "value": r[code]}
                               for r in rows for code in ("warpsph", "splishsplash")],
                    command="python scripts/compare_box_vortex_peer.py " + " ".join(sys.argv[1:]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
