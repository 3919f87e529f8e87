"""Shared fixtures: the test device, a tmp output folder, the small scenes tests build repeatedly, and
loaders for helpers that live in scripts/ or are shared between test files.

Scene factories are session fixtures that return callables (a test asks for `periodic_box` and calls
it with the sizes it needs), so no test imports another test file or edits sys.path.
"""
import importlib.util
import os
import sys
from pathlib import Path

import numpy as np
import pytest

import warpsph
import warpsph.scene  # (apply_overrides below; imported here, not through another test module)
from warpsph.analytic import taylor_green_velocity

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def device() -> str:
    """The Warp device the tests run on: $WARPSPH_TEST_DEVICE, "cpu" by default."""
    return os.environ.get("WARPSPH_TEST_DEVICE", "cpu")


@pytest.fixture
def out_dir(tmp_path) -> Path:
    """An empty output folder for a test's files (removed with pytest's tmp_path)."""
    path = tmp_path / "out"
    path.mkdir()
    return path


@pytest.fixture(scope="session")
def load_script():
    """load_script("name") -> the module scripts/name.py, loaded from its file path (sys.path untouched
    by the test; a script that imports its siblings sets that up itself)."""
    cache = {}

    def load(name: str):
        if name not in cache:
            spec = importlib.util.spec_from_file_location(f"warpsph_script_{name}", ROOT / "scripts" / f"{name}.py")
            module = importlib.util.module_from_spec(spec)
            saved = list(sys.path)
            try:
                spec.loader.exec_module(module)
            finally:
                sys.path[:] = saved
            cache[name] = module
        return cache[name]

    return load


# --- scenes


@pytest.fixture(scope="session")
def periodic_box():
    """periodic_box(r=, size=1.0, dimension=2, ...) -> a Scene: a box [0, size]^d filled with fluid, no
    gravity, no walls; periodic on every axis (domain = the box) or free (no domain table) with
    periodic=False; domain: an explicit [domain] table instead. solver: a [solver] table or None (the
    default solver); fluid: the [fluid] table; simulation: extra [simulation] keys; walls: the [[walls]]
    list; overrides: `--set` strings applied before parsing; path: the scene's file name in messages."""

    def build(*, r, size=1.0, dimension=2, periodic=True, end_time=1.0, solver=None, fluid=None,
              simulation=None, domain=None, walls=None, overrides=(), path=None):
        d = dimension
        data = {
            "simulation": {"dimension": d, "particle_radius": r, "gravity": [0] * d, "end_time": end_time,
                           **(simulation or {})},
            "fluid": dict(fluid) if fluid is not None else {"viscosity": 0.0},
            "fluid_blocks": [{"min": [0] * d, "max": [size] * d}],
        }
        if domain is not None:
            data["domain"] = dict(domain)
        elif periodic:
            data["domain"] = {"min": [0] * d, "max": [size] * d, "periodic": list("xyz"[:d])}
        if solver is not None:
            data["solver"] = dict(solver)
        if walls is not None:
            data["walls"] = list(walls)
        if overrides:
            data = warpsph.scene.apply_overrides(data, list(overrides), None)
        return warpsph.parse_scene(data, path) if path is not None else warpsph.parse_scene(data)

    return build


@pytest.fixture(scope="session")
def taylor_green_run(periodic_box, device):
    """taylor_green_run(n, nu=, speed=, end_time=, extra=(), fps=20, solver=None) -> a Simulation run to
    end_time: the periodic unit box with n x n particles and the Taylor-Green field."""

    def run(n: int, *, nu: float, speed: float, end_time: float, extra=(), fps: float = 20.0, solver=None):
        scene = periodic_box(r=0.5 / n, end_time=end_time, simulation={"fps": fps},
                             solver=solver or {"name": "dfsph", "tension": True}, fluid={"viscosity": nu},
                             overrides=extra)
        sim = warpsph.Simulation(scene, device=device)
        sim.set_fluid_numpy(velocity=taylor_green_velocity(sim.fluid_numpy()["position"], speed))
        sim.run()
        return sim

    return run


@pytest.fixture(scope="session")
def tank_2d():
    """tank_2d(r=, block=(min, max), tank=(min, max) or None, ...) -> a Scene: one 2D fluid block
    (with an initial velocity if given) in a closed box wall "Tank" (none with tank=None, other walls
    with walls=[...]); domain: a [domain] table."""

    def build(*, r, block, tank=((0, 0), (1, 1)), velocity=None, fluid=None, solver=None, simulation=None,
              domain=None, walls=None, path=None):
        data = {"simulation": {"dimension": 2, "particle_radius": r, **(simulation or {})}}
        if domain is not None:
            data["domain"] = dict(domain)
        if solver is not None:
            data["solver"] = dict(solver)
        data["fluid"] = dict(fluid or {})
        fluid_block = {"min": list(block[0]), "max": list(block[1])}
        if velocity is not None:
            fluid_block["velocity"] = list(velocity)
        data["fluid_blocks"] = [fluid_block]
        if walls is not None:
            data["walls"] = list(walls)
        elif tank is not None:
            data["walls"] = [{"name": "Tank", "min": list(tank[0]), "max": list(tank[1])}]
        return warpsph.parse_scene(data, path) if path is not None else warpsph.parse_scene(data)

    return build


@pytest.fixture(scope="session")
def tank_3d():
    """tank_3d(obstacle, r=0.05, end_time=0.5, block=, box=, fluid=, simulation=) -> a scene table (dict,
    for parse_scene): a 3D fluid block in the closed box wall "Box" around one obstacle."""

    def build(obstacle, *, r=0.05, end_time=0.5, block=((-0.9, 0.0, -0.4), (-0.3, 0.6, 0.4)),
              box=("Box", (-1, 0, -0.5), (1, 1.2, 0.5)), fluid=None, simulation=None):
        return {
            "simulation": {"dimension": 3, "particle_radius": r, "end_time": end_time, "fps": 10, **(simulation or {})},
            "fluid": dict(fluid) if fluid is not None else {"viscosity": 0.01},
            "fluid_blocks": [{"min": list(block[0]), "max": list(block[1])}],
            "walls": [{"name": box[0], "min": list(box[1]), "max": list(box[2])}],
            "obstacles": [obstacle],
        }

    return build


@pytest.fixture(scope="session")
def couette_scene():
    """couette_scene(r=0.01, height=0.2, width=0.2, nu=0.05, end_time=2.0) -> a Scene: fluid between a
    static wall y = 0 and a wall y = H sliding at U = 1 m/s in +x, periodic in x."""

    def build(r=0.01, height=0.2, width=0.2, nu=0.05, end_time=2.0, speed=1.0):
        return warpsph.parse_scene({
            "simulation": {"dimension": 2, "particle_radius": r, "gravity": [0, 0], "end_time": end_time, "fps": 5},
            "domain": {"min": [0, -0.1], "max": [width, height + 0.1], "periodic": ["x"]},
            "fluid": {"viscosity": nu},
            "fluid_blocks": [{"min": [0, 0], "max": [width, height]}],
            "walls": [{"name": "Bottom", "min": [0, 0], "max": [width, height], "faces": ["-y"], "layers": 2},
                      {"name": "Top", "min": [0, 0], "max": [width, height], "faces": ["+y"], "velocity": [speed, 0],
                       "layers": 2}],
        })

    return build


@pytest.fixture(scope="session")
def channel_with_floor(device):
    """channel_with_floor(slip, vorticity="none") -> a Simulation: a 2D channel periodic in x over a wall
    at y = 0 (slip = "no-slip" or "free-slip"), fluid at rest in y, moving uniformly at u = (1, 0), no
    gravity, no viscosity."""

    def build(slip: str, vorticity: str = "none"):
        data = {
            "simulation": {"dimension": 2, "particle_radius": 0.01, "gravity": [0, 0], "end_time": 0.02, "fps": 100},
            "domain": {"min": [0, -0.1], "max": [0.4, 0.5], "periodic": ["x"]},
            "solver": {"name": "dfsph"},
            "fluid": {"viscosity": 0.0, "vorticity": vorticity},
            "fluid_blocks": [{"min": [0, 0], "max": [0.4, 0.2]}],
            "walls": [{"name": "Floor", "min": [0, 0], "max": [0.4, 0.5], "faces": ["-y"], "slip": slip, "layers": 2}],
        }
        sim = warpsph.Simulation(warpsph.parse_scene(data), device=device)
        v = np.zeros((sim.model.fluid_count, 3))
        v[:, 0] = 1.0
        sim.set_fluid_numpy(velocity=v)
        return sim

    return build


@pytest.fixture(scope="session")
def shipped_scene():
    """shipped_scene(name, solver=None, overrides=()) -> scenes/<name>.toml as a Scene, with the chosen
    solver and its default options when solver differs from the file's (the file's [solver] table holds
    that solver's options, which `--set solver.name=...` alone cannot drop), then the overrides."""
    import tomllib

    def build(name, solver=None, overrides=()):
        path = ROOT / "scenes" / f"{name}.toml"
        data = tomllib.loads(path.read_text())
        if solver is not None and solver != data["solver"]["name"]:
            data["solver"] = {"name": solver}
        data = warpsph.scene.apply_overrides(data, list(overrides), path)
        return warpsph.parse_scene(data, path)

    return build


# --- particle files (surface and preview tests)

PARTICLE_R = 0.01  # particle radius of the lattice blocks and particle files [m]


@pytest.fixture(scope="session")
def lattice_block():
    """lattice_block(n, r=0.01, origin=(0, 0, 0)) -> n^3 particles on the 2r lattice filling
    [origin, origin + 2 r n]^3: positions (n^3, 3) [m]."""

    def build(n, r=PARTICLE_R, origin=(0.0, 0.0, 0.0)):
        g = (np.arange(n) + 0.5) * 2 * r
        return np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3) + np.asarray(origin)

    return build


@pytest.fixture(scope="session")
def write_particles():
    """write_particles(path, frames, dimension=3, color_by="none", walls=True) -> path: a particle file
    as `warpsph run` writes it, frames = [(positions, velocities), ...], particle radius 0.01 m."""
    from warpsph.io.usd import UsdWriter

    def write(path, frames, *, dimension=3, color_by="none", walls=True):
        with UsdWriter(path, fps=24, dimension=dimension, particle_radius=PARTICLE_R, color_by=color_by) as w:
            if walls:
                w.add_box_wall("Tank", (0, 0, 0), (0.3, 0.3, 0.3), inside=True, faces=["-x", "+x", "-y", "-z", "+z"])
                w.add_box_wall("Post", (0.25, 0, 0.25), (0.28, 0.1, 0.28), inside=False)
            for k, (pos, vel) in enumerate(frames):
                n = len(pos)
                w.write_frame(k, positions=pos, velocities=vel, ids=np.arange(n),
                              primvars={"vorticityMagnitude": np.linspace(0, 2, n, dtype=np.float32)})
        return path

    return write
