"""Scene files: schema (dataclasses), TOML loading, `--set` overrides and validation.

Every section is declared once as a tuple of `Param` (params.py); validation, defaults and
`scene_reference()` all read these tables and the solver / vorticity registries. Every problem is a
one-line `SceneError(path, key_path, reason)`, raised at the first error found.
"""
from __future__ import annotations

import copy
import datetime
import difflib
import json
import math
import re
try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .boundary.motion import PRIMITIVES, axis_angle_matrix, rotation_vector
from .errors import SceneError
from .forces import VORTICITY_METHODS
from .forces.viscosity import VISCOSITY_OPERATORS
from .params import Param, defaults
from .solvers import SOLVERS
from .solvers.dfsph import TENSION_RELAXATION

AXES = ("x", "y", "z")
FACES = ("-x", "+x", "-y", "+y", "-z", "+z")
TOL = 1e-9  # [m] tolerance of the geometric containment checks
RESERVED_PRIMS = ("Walls", "Boundary", "Obstacles")
"""Children of /World that the USD writer uses itself: a fluid cannot take these names."""
MIN_RADIUS = 1e-9  # [m] smallest particle radius (kernel constants stay finite in float32)
POSITION_RESOLUTION = 1e-5
"""Smallest particle spacing 2r relative to the largest coordinate of the domain: float32 positions
resolve about 6e-8 of it, so a lattice finer than this cannot be told apart from its neighbours."""

# ---------------------------------------------------------------------------------------------
# Parameter tables (the single source of truth). Kinds beyond params.py: "strlist" = array of
# strings drawn from `choices`, without duplicates.

SIMULATION = (
    Param("dimension", "int", None, 2, 3, "", "spatial dimension: 2 (x, y plane, z = 0) or 3"),
    Param("particle_radius", "float", None, 0.0, None, "m", "particle radius r; particle spacing is 2r", low_open=True),
    Param("gravity", "vec3", (0.0, -9.81, 0.0), unit="m/s^2", doc="gravitational acceleration"),
    Param("end_time", "float", None, 0.0, None, "s", "simulated time span", low_open=True),
    Param("fps", "float", 30.0, 0.0, 10000.0, "1/s", "output frames per second", low_open=True),
    Param("cfl", "float", 0.4, 0.0, 1.0, "1", "CFL factor of the adaptive time step", low_open=True),
    Param("dt_min", "float", 1e-6, 0.0, None, "s", "smallest time step", low_open=True),
    Param("dt_max", "float", 0.005, 0.0, None, "s", "largest time step; must be >= dt_min", low_open=True),
    Param("reorder_interval", "int", 10, 0, None, "steps", "reorder particles by grid cell every N steps (0 = never)"),
    Param("max_density_error_abort", "float", 0.2, 0.0, 10.0, "1",
          "abort the run when the max density error exceeds this fraction of the rest density", low_open=True),
)

DOMAIN = (
    Param("min", "vec3", None, unit="m", doc="lower corner; absent: bounding box of walls and fluid blocks, padded"),
    Param("max", "vec3", None, unit="m", doc="upper corner; give both min and max or neither"),
    Param("periodic", "strlist", (), doc="periodic axes (2D: no 'z'); needs explicit min and max", choices=AXES),
    Param("outside", "str", "remove", doc="particles that leave the domain box by more than removal_margin: 'remove' "
          "them at the next frame (counted in the diagnostics), or 'keep' them flying (stopped as a blow-up ten box "
          "sizes out)", choices=("remove", "keep")),
    Param("removal_margin", "float", 0.25, 0.0, 5.0, doc="how far outside the domain box a particle is removed, as a "
          "fraction of the box's largest side"),
)

SOLVER = (
    Param("name", "str", "dfsph", doc="pressure solver; its options follow in the same table", choices=tuple(SOLVERS)),
)

MATERIAL = (
    Param("name", "str", "Fluid", doc="USD prim name, [A-Za-z_][A-Za-z0-9_]*"),
    Param("rest_density", "float", 1000.0, 0.0, None, "kg/m^3", "rest density rho0", low_open=True),
    Param("viscosity", "float", 0.0, 0.0, None, "m^2/s", "kinematic viscosity nu"),
    Param("xsph", "float", 0.0, 0.0, 1.0, "1", "XSPH velocity smoothing coefficient"),
    Param("viscosity_operator", "str", "standard", doc="discrete Laplacian of the viscosity: \"standard\" (docs/methods.md, conserves momentum "
          "pair by pair) or \"consistent\" (kernel-gradient corrected: exact for quadratic fields on a lattice, 20 x closer in disorder; not momentum-conserving)",
          choices=VISCOSITY_OPERATORS),
    Param("shifting", "float", 0.0, 0.0, 6.0, "1", "particle shifting strength A: each step moves particles by -A h |v|_max dt grad(rho) / rho0 "
          "towards a uniform arrangement (Skillen et al. 2013, with the largest speed), velocities carried along to first order (warpsph/shifting.py); particles with "
          "rho < 0.95 rho0 (about two rows under a free surface) or rho > 1.05 rho0 (left to the pressure solve) stay; a step shifts in passes of "
          "at most A |v|_max dt / h = 0.06 each (at most 8; beyond that the step's shift is capped); 0 = off"),
    Param("vorticity", "str", "none", doc="vorticity method; its options go in [fluid.<method>]",
          choices=tuple(VORTICITY_METHODS)),
)

FLUID_BLOCK = (
    Param("min", "vec3", None, unit="m", doc="lower corner of the box filled with fluid (or give a closed `mesh`/`primitive`, 3D)"),
    Param("max", "vec3", None, unit="m", doc="upper corner; every extent >= 2r"),
    Param("velocity", "vec3", (0.0, 0.0, 0.0), unit="m/s", doc="initial velocity"),
    Param("taylor_green", "float", 0.0, unit="m/s", doc="amplitude U of a Taylor-Green vortex added to `velocity`: one period over the "
          "block, u = U sin(kx x') cos(ky y'), v = -U (kx / ky) cos(kx x') sin(ky y'), x' = x - min, k = 2 pi / extent (divergence-free)"),
)

WALL = (
    Param("name", "str", "Wall{i}", doc="USD prim name, unique among walls"),
    Param("shape", "str", "box", doc="wall geometry", choices=("box",)),
    Param("min", "vec3", None, unit="m", doc="lower corner of the box"),
    Param("max", "vec3", None, unit="m", doc="upper corner of the box"),
    Param("inside", "bool", True, doc="true: a container holding fluid inside; false: a solid obstacle"),
    Param("faces", "strlist", FACES, doc="faces sampled with boundary particles (2D default: -x, +x, -y, +y)",
          choices=FACES),
    Param("velocity", "vec3", (0.0, 0.0, 0.0), unit="m/s", doc="prescribed wall velocity (sliding lid); the wall does not move"),
    Param("slip", "str", "no-slip", doc="tangential boundary condition", choices=("no-slip", "free-slip")),
    Param("layers", "int", 1, 1, 8, "", "number of boundary particle layers"),
)


PLACED_MESH = (
    Param("mesh", "str", None, doc="mesh file (.obj, .stl, .ply, .glb, .off), relative to the scene file; or give `primitive`"),
    Param("primitive", "str", None, doc="primitive shape instead of a mesh file", choices=tuple(PRIMITIVES)),
    Param("size", "vec3", None, unit="m", doc="box: edge lengths"),
    Param("radius", "float", None, 0.0, None, "m", "sphere, cylinder, capsule: radius", low_open=True),
    Param("height", "float", None, 0.0, None, "m", "cylinder, capsule: length along the local z axis", low_open=True),
    Param("major_radius", "float", None, 0.0, None, "m", "torus: radius of the centre circle (local z axis)", low_open=True),
    Param("minor_radius", "float", None, 0.0, None, "m", "torus: tube radius", low_open=True),
    Param("translate", "vec3", (0.0, 0.0, 0.0), unit="m", doc="translation, applied last"),
    Param("rotate_axis", "vec3", (0.0, 0.0, 1.0), doc="rotation axis (with rotate_angle)"),
    Param("rotate_angle", "float", 0.0, unit="deg", doc="rotation angle about rotate_axis"),
    Param("rotate_euler", "vec3", None, unit="deg", doc="rotation as Euler angles about x, then y, then z (instead of axis and angle)"),
    Param("scale", "vec3", (1.0, 1.0, 1.0), doc="scale factors (a single number scales uniformly), applied first; each > 0"),
)
"""A mesh file or primitive, scaled, rotated, then translated (obstacles and mesh-shaped fluid blocks)."""

PLACED_OPTIONAL = ("mesh", "primitive", "size", "radius", "height", "major_radius", "minor_radius", "rotate_euler")

OBSTACLE = (
    Param("name", "str", "Obstacle{i}", doc="USD prim name, unique among walls and obstacles"),
    *PLACED_MESH,
    Param("inside", "bool", False, doc="false: a solid obstacle; true: a container mesh holding fluid inside (e.g. a tank)"),
    Param("slip", "str", "no-slip", doc="tangential boundary condition", choices=("no-slip", "free-slip")),
    Param("layers", "int", 1, 1, 8, "", "number of boundary particle layers (inward for solids, outward for containers)"),
    Param("spacing", "float", 0.0, 0.0, None, "m", "surface sample spacing; 0 = the particle radius r"),
    Param("linear_velocity", "vec3", (0.0, 0.0, 0.0), unit="m/s", doc="kinematic motion: constant velocity of the pivot"),
    Param("angular_velocity", "vec3", (0.0, 0.0, 0.0), unit="rad/s", doc="kinematic motion: constant angular velocity about the pivot"),
    Param("pivot", "vec3", None, unit="m", doc="centre of rotation at t = 0 (world); default: the centre of the placed mesh's bounding box"),
)

KEYFRAME = (
    Param("time", "float", None, 0.0, None, "s", "time of this pose"),
    Param("translate", "vec3", (0.0, 0.0, 0.0), unit="m", doc="offset of the pivot from its t = 0 position"),
    Param("rotate_axis", "vec3", (0.0, 0.0, 1.0), doc="rotation axis (world) of this pose relative to the t = 0 pose"),
    Param("rotate_angle", "float", 0.0, unit="deg", doc="rotation angle about rotate_axis (less than a half turn between keys)"),
)
"""[[obstacles.keyframes]]: poses relative to the placed shape, interpolated linearly (offsets) and by
slerp (rotations); the obstacle holds the first pose before it and the last after it."""

OUTPUT = (
    Param("path", "str", "", doc="output file; \"\" = scene file stem + .usdc in the current directory"),
    Param("format", "str", "usdc", doc="USD encoding", choices=("usdc", "usda")),
    Param("boundary_particles", "bool", False, doc="also write boundary particles as Points (debugging)"),
    Param("diagnostics", "bool", True, doc="write <output stem>.diagnostics.csv"),
    Param("color_by", "str", "none", doc="particle displayColor: 'none' (one blue), or a per-particle colour map of "
          "'speed' or 'vorticityMagnitude' (blue -> red, 0 to color_max)", choices=("none", "speed", "vorticityMagnitude")),
    Param("color_max", "float", 0.0, 0.0, None, "m/s or 1/s", "top of the colour map; 0 = the largest value of the frames so far"),
)

SURFACE = (
    Param("smoothing_length", "float", 2.0, 0.5, 10.0, "r", "SPH smoothing length of the colour field, in particle radii"),
    Param("cube_size", "float", 0.5, 0.05, 4.0, "r", "marching-cubes cell size, in particle radii (`warpsph surface --resolution`)"),
    Param("iso_threshold", "float", 0.6, 0.01, 2.0, "1", "colour-field level of the surface (1 = the rest density)"),
    Param("smoothing_iterations", "int", 0, 0, 500, "", "weighted Laplacian mesh smoothing passes (0 = none)"),
    Param("decimate", "bool", False, doc="remove marching-cubes 'barnacles' (barnacle decimation) before smoothing"),
)
"""[output.surface]: the surface reconstruction of `warpsph surface` (pysplashsurf). The defaults give a
watertight mesh within 10 % of the particles' volume N (2r)^3 (tests/test_surface.py)."""

SECTIONS = {"simulation": SIMULATION, "domain": DOMAIN, "solver": SOLVER, "fluid": MATERIAL,
            "fluid_blocks": FLUID_BLOCK, "walls": WALL, "obstacles": OBSTACLE, "output": OUTPUT}
"""Top-level keys of a scene file -> their parameter table."""


# ---------------------------------------------------------------------------------------------
# Dataclasses


@dataclass
class SimulationConfig:
    """[simulation]: dimension, particle radius [m], gravity [m/s^2], times [s], output rate [1/s]."""

    dimension: int
    particle_radius: float
    gravity: tuple
    end_time: float
    fps: float
    cfl: float
    dt_min: float
    dt_max: float
    reorder_interval: int
    max_density_error_abort: float


@dataclass
class DomainConfig:
    """Simulation box [m]; periodic flags per axis; explicit=False when computed from the geometry."""

    min: tuple
    max: tuple
    periodic: tuple
    explicit: bool
    removal_margin: float = 0.25
    outside: str = "remove"


@dataclass
class SolverConfig:
    """Pressure solver name and its full option dict (defaults filled in)."""

    name: str
    options: dict


@dataclass
class MaterialConfig:
    """[fluid]: material constants and the selected vorticity method with its options."""

    name: str
    rest_density: float
    viscosity: float
    xsph: float
    vorticity: str
    vorticity_options: dict
    viscosity_operator: str = "standard"
    shifting: float = 0.0
    method_tables: dict = field(default_factory=dict)  # validated tables of the non-selected methods


@dataclass
class FluidBlock:
    """A box [m] filled with fluid particles moving at `velocity` [m/s]; with `mesh` (a closed trimesh in
    world coordinates, 3D) only the lattice points inside it, farther than r from its surface, and
    min/max are its bounds."""

    min: tuple
    max: tuple
    velocity: tuple
    mesh: object = None
    source: dict = None  # the scene's mesh/primitive and placement keys (for to_dict)
    taylor_green: float = 0.0  # amplitude [m/s] of the block's Taylor-Green vortex (FLUID_BLOCK)


@dataclass
class WallConfig:
    """A box wall sampled with boundary particles."""

    name: str
    shape: str
    min: tuple
    max: tuple
    inside: bool
    faces: tuple
    velocity: tuple
    slip: str
    layers: int


@dataclass
class OutputConfig:
    """[output]: USD path ("" = resolved by the CLI), format and extra outputs."""

    path: str
    format: str
    boundary_particles: bool
    diagnostics: bool
    color_by: str = "none"
    color_max: float = 0.0
    surface: dict = field(default_factory=lambda: defaults(SURFACE))


@dataclass
class ObstacleConfig:
    """A mesh or primitive obstacle sampled with boundary particles (3D scenes).

    `mesh` is the loaded trimesh in world coordinates (transform applied); the other fields are the
    scene's values (mesh_file resolved against the scene file's folder)."""

    name: str
    mesh_file: str | None
    primitive: str | None
    dimensions: dict
    translate: tuple
    rotate_axis: tuple
    rotate_angle: float
    rotate_euler: tuple | None
    scale: tuple
    inside: bool
    slip: str
    layers: int
    spacing: float
    mesh: object = None
    linear_velocity: tuple = (0.0, 0.0, 0.0)
    angular_velocity: tuple = (0.0, 0.0, 0.0)
    pivot: tuple = (0.0, 0.0, 0.0)
    keyframes: list = field(default_factory=list)

    def to_dict(self) -> dict:
        d = {"name": self.name, "translate": self.translate, "rotate_axis": self.rotate_axis, "rotate_angle": self.rotate_angle,
             "scale": self.scale, "inside": self.inside, "slip": self.slip, "layers": self.layers, "spacing": self.spacing}
        d.update({"mesh": self.mesh_file} if self.mesh_file else {"primitive": self.primitive, **self.dimensions})
        if self.rotate_euler is not None:
            d["rotate_euler"] = self.rotate_euler
        d.update(linear_velocity=self.linear_velocity, angular_velocity=self.angular_velocity, pivot=self.pivot)
        if self.keyframes:
            d["keyframes"] = [dict(k) for k in self.keyframes]
        return d


@dataclass
class Scene:
    """A validated scene; `data` is the raw dict (after overrides) it was parsed from."""

    path: Path | None
    simulation: SimulationConfig
    domain: DomainConfig
    solver: SolverConfig
    fluid: MaterialConfig
    fluid_blocks: list
    walls: list
    output: OutputConfig
    data: dict
    obstacles: list = field(default_factory=list)

    def to_dict(self) -> dict:
        """Resolved parameters as plain types; itself a valid scene dict (domain made explicit)."""
        fluid = {k: v for k, v in asdict(self.fluid).items() if k not in ("vorticity_options", "method_tables")}
        if self.fluid.vorticity_options:
            fluid[self.fluid.vorticity] = dict(self.fluid.vorticity_options)
        fluid.update(self.fluid.method_tables)
        domain = {"min": self.domain.min, "max": self.domain.max,
                  "periodic": [a for a, p in zip(AXES, self.domain.periodic) if p],
                  "outside": self.domain.outside, "removal_margin": self.domain.removal_margin}
        return _plain({
            "simulation": asdict(self.simulation),
            "domain": domain,
            "solver": {"name": self.solver.name, **self.solver.options},
            "fluid": fluid,
            "fluid_blocks": [_block_dict(b) for b in self.fluid_blocks],
            "walls": [asdict(w) for w in self.walls],
            "obstacles": [o.to_dict() for o in self.obstacles],
            "output": asdict(self.output),
        })


def _block_dict(block) -> dict:
    extra = {"taylor_green": block.taylor_green} if block.taylor_green else {}
    if block.mesh is None:
        return {"min": block.min, "max": block.max, "velocity": block.velocity, **extra}
    return {**block.source, "velocity": block.velocity, **extra}


def _plain(value):
    """Tuples -> lists, recursively (TOML/JSON-friendly)."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


# ---------------------------------------------------------------------------------------------
# Loading and overrides


def load_scene(path, overrides=None) -> Scene:
    """Read a TOML scene file, apply `--set` overrides, validate; raises SceneError."""
    data = _read_toml(path)
    return parse_scene(apply_overrides(data, overrides, path), path)


def _read_toml(path) -> dict:
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise SceneError(path, None, "file not found") from None
    except OSError as e:
        raise SceneError(path, None, f"cannot read file: {e.strerror or e}") from None
    except UnicodeDecodeError as e:
        raise SceneError(path, None, f"not valid UTF-8 (byte {e.start})") from None
    except tomllib.TOMLDecodeError as e:
        raise SceneError(path, None, _one_line(f"invalid TOML: {e}")) from None


def apply_overrides(data: dict, overrides, path) -> dict:
    """Return a copy of `data` with overrides set: ["a.b=value", ...] (values parsed as TOML,
    bare words as strings) or {"a.b": value}. Paths index arrays: "fluid_blocks.0.velocity"."""
    data = copy.deepcopy(data)
    for key, value in _override_items(overrides, path):
        _set_path(data, _split_key(key, path), value, path)
    return data


def _override_items(overrides, path) -> list:
    if not overrides:
        return []
    if isinstance(overrides, dict):
        return [(str(k), v) for k, v in overrides.items()]
    if isinstance(overrides, str):
        overrides = [overrides]
    items = []
    for text in overrides:
        if not isinstance(text, str) or "=" not in text:
            raise SceneError(path, "--set", _one_line(f"expected key.path=value, got {text!r}"))
        key, _, value = text.partition("=")
        items.append((key.strip(), _parse_value(value.strip())))
    return items


def _parse_value(text: str):
    """A TOML value, or the text itself when it is not one (so `solver.name=wcsph` works)."""
    try:
        parsed = tomllib.loads(f"v = {text}")
    except tomllib.TOMLDecodeError:
        return text
    return parsed["v"] if len(parsed) == 1 else text


def _split_key(key: str, path) -> list:
    segs = re.sub(r"\[(\d+)\]", r".\1", key).split(".")
    if not key or any(not s.strip() for s in segs):
        raise SceneError(path, "--set", _one_line(f"expected key.path=value, got bad key path {key!r}"))
    return [s.strip() for s in segs]


def _set_path(data: dict, segs: list, value, path) -> None:
    node, shown = data, ""
    for i, seg in enumerate(segs):
        last = i == len(segs) - 1
        if isinstance(node, dict):
            if last:
                node[seg] = value
                return
            if seg not in node:
                if segs[i + 1].isdigit():
                    raise SceneError(path, _join(shown, seg), "cannot index a missing array")
                node[seg] = {}
            node, shown = node[seg], _join(shown, seg)
        elif isinstance(node, list):
            if not seg.isdigit():
                raise SceneError(path, shown, f"is an array: expected an index, got {seg!r}")
            idx = int(seg)
            if idx >= len(node):
                raise SceneError(path, shown, f"index {idx} out of range ({len(node)} entries)")
            if last:
                node[idx] = value
                return
            node, shown = node[idx], f"{shown}[{idx}]"
        else:
            raise SceneError(path, shown, f"cannot set {seg!r} inside {_describe(node)}")


# ---------------------------------------------------------------------------------------------
# Validation helpers


class _Ctx:
    """What checks need besides the value: the file (for messages) and the dimension."""

    def __init__(self, path):
        self.path = path
        self.dim = None

    def fail(self, key, reason):
        raise SceneError(self.path, key, _one_line(reason))


def _one_line(text: str) -> str:
    return text.replace("\r", "\\r").replace("\n", "\\n")


def _join(prefix: str, name) -> str:
    name = str(name)
    seg = name if re.fullmatch(r"[A-Za-z0-9_-]+", name) else json.dumps(name)
    return f"{prefix}.{seg}" if prefix else seg


def _type_name(v) -> str:
    names = ((bool, "boolean"), (int, "integer"), (float, "float"), (str, "string"), (dict, "table"),
             ((list, tuple), "array"), ((datetime.date, datetime.time), "datetime"))
    return next((n for t, n in names if isinstance(v, t)), type(v).__name__)


def _describe(v) -> str:
    """E.g. "string 'abc'", "boolean true", "table" (for messages)."""
    if isinstance(v, dict):
        return "table"
    if isinstance(v, bool):
        text = "true" if v else "false"
    elif isinstance(v, (datetime.date, datetime.time)):
        text = v.isoformat()
    else:
        text = repr(v)
    if len(text) > 40:
        text = text[:37] + "..."
    return f"{_type_name(v)} {text}"


def _fmt(x) -> str:
    return f"{x:.10g}" if isinstance(x, float) else str(x)


def _fmt_vec(v) -> str:
    return "[" + ", ".join(_fmt(c) for c in v) + "]"


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _table(ctx, v, key) -> dict:
    if not isinstance(v, dict):
        ctx.fail(key, f"expected a table, got {_describe(v)}")
    return v


def _check_keys(ctx, raw: dict, allowed, key) -> None:
    """Unknown key -> error with a did-you-mean suggestion."""
    allowed = list(allowed)
    for k in raw:
        if k not in allowed:
            close = difflib.get_close_matches(str(k), allowed, n=1)
            hint = f"did you mean {close[0]!r}?" if close else "expected one of " + ", ".join(allowed)
            ctx.fail(_join(key, k), f"unknown key ({hint})")


def _read_table(ctx, raw: dict, params, key, *, extra=(), optional=(), planar=True) -> dict:
    """Validate `raw` against `params` (plus `extra` allowed keys); fill defaults.
    `optional`: keys without default that may be absent (-> None)."""
    _check_keys(ctx, raw, [p.name for p in params] + list(extra), key)
    out = {}
    for p in params:
        k = _join(key, p.name)
        if p.name in raw:
            out[p.name] = _check_value(ctx, p, raw[p.name], k, planar)
        elif p.default is None and p.name not in optional:
            ctx.fail(k, "missing required key")
        else:
            out[p.name] = _default(p)
    return out


def _default(p: Param):
    if p.default is None:
        return None
    if p.kind in ("vec3", "strlist"):
        return tuple(float(c) if p.kind == "vec3" else c for c in p.default)
    return float(p.default) if p.kind == "float" else p.default


def _check_value(ctx, p: Param, v, key, planar=True):
    """One value by its Param kind, with bounds and choices; returns it normalised."""
    if p.kind == "float":
        return _check_bounds(ctx, p, _number(ctx, v, key), key)
    if p.kind == "int":
        if not isinstance(v, int) or isinstance(v, bool):
            ctx.fail(key, f"expected an integer, got {_describe(v)}")
        return _check_bounds(ctx, p, v, key)
    if p.kind == "bool":
        if not isinstance(v, bool):
            ctx.fail(key, f"expected true or false, got {_describe(v)}")
        return v
    if p.kind == "str":
        if not isinstance(v, str):
            ctx.fail(key, f"expected a string, got {_describe(v)}")
        return _check_choice(ctx, p, v, key)
    if p.kind == "vec3":
        return _vector(ctx, v, key, planar)
    if p.kind == "strlist":
        return _strlist(ctx, p, v, key)
    raise AssertionError(f"unknown Param kind {p.kind!r}")


def _number(ctx, v, key, what="") -> float:
    if not _is_number(v):
        ctx.fail(key, f"{what}expected a number, got {_describe(v)}")
    try:
        x = float(v)
    except OverflowError:
        x = math.inf
    if not math.isfinite(x):
        ctx.fail(key, f"{what}must be a finite number, got {_describe(v)}")
    return x


def _range_text(p: Param) -> str:
    lo = None if p.low is None else _fmt(p.low)
    hi = None if p.high is None else _fmt(p.high)
    if lo is not None and hi is not None:
        return f"in {'(' if p.low_open else '['}{lo}, {hi}]"
    if lo is not None:
        return f"{'>' if p.low_open else '>='} {lo}"
    return f"<= {hi}" if hi is not None else ""


def _check_bounds(ctx, p: Param, x, key):
    low_ok = p.low is None or (x > p.low if p.low_open else x >= p.low)
    if not low_ok or (p.high is not None and x > p.high):
        ctx.fail(key, f"must be {_range_text(p)}, got {_fmt(x)}")
    return x


def _check_choice(ctx, p: Param, v: str, key, what=""):
    if p.choices is not None and v not in p.choices:
        close = difflib.get_close_matches(v, p.choices, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        ctx.fail(key, f"{what}must be one of {', '.join(map(repr, p.choices))}, got {v!r}{hint}")
    return v


def _vector(ctx, v, key, planar=True) -> tuple:
    """3 numbers (2D: 2 or 3, padded with z = 0; `planar`: a given z must be 0) -> 3-tuple."""
    sizes = (3,) if ctx.dim == 3 else (2, 3)
    want = "3 numbers" if ctx.dim == 3 else "2 or 3 numbers"
    if not isinstance(v, (list, tuple)):
        ctx.fail(key, f"expected an array of {want}, got {_describe(v)}")
    if len(v) not in sizes:
        ctx.fail(key, f"expected {want}, got {len(v)}")
    out = [_number(ctx, c, key, f"component {i}: ") for i, c in enumerate(v)]
    if len(out) == 2:
        out.append(0.0)
    if ctx.dim == 2 and planar and out[2] != 0.0:
        ctx.fail(key, f"z component must be 0 in 2D, got {_fmt(out[2])}")
    return tuple(out)


def _strlist(ctx, p: Param, v, key) -> tuple:
    if not isinstance(v, (list, tuple)):
        ctx.fail(key, f"expected an array of strings, got {_describe(v)}")
    seen = []
    for i, item in enumerate(v):
        if not isinstance(item, str):
            ctx.fail(key, f"entry {i}: expected a string, got {_describe(item)}")
        _check_choice(ctx, p, item, key, f"entry {i}: ")
        if ctx.dim == 2 and "z" in item:
            ctx.fail(key, f"entry {i}: {item!r} is not allowed in 2D")
        if item in seen:
            ctx.fail(key, f"duplicate entry {item!r}")
        seen.append(item)
    return tuple(seen)


def _identifier(ctx, name: str, key) -> None:
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name):
        ctx.fail(key, f"must be a valid USD identifier ([A-Za-z_][A-Za-z0-9_]*), got {name!r}")


def _section(ctx, data: dict, name: str, required=False) -> dict:
    if name not in data:
        if required:
            ctx.fail(name, f"missing required table [{name}]")
        return {}
    return _table(ctx, data[name], name)


def _array_of_tables(ctx, data: dict, name: str) -> list:
    v = data.get(name, [])
    if not isinstance(v, (list, tuple)):
        ctx.fail(name, f"expected an array of tables ([[{name}]]), got {_describe(v)}")
    return [_table(ctx, item, f"{name}[{i}]") for i, item in enumerate(v)]


def _check_box(ctx, lo, hi, key, what="min") -> None:
    """max > min on the axes of the dimension."""
    for a in range(ctx.dim):
        if hi[a] <= lo[a]:
            ctx.fail(f"{key}.max", f"must be > {what} on every axis, got {AXES[a]}: "
                                   f"max {_fmt(hi[a])} <= min {_fmt(lo[a])}")


# ---------------------------------------------------------------------------------------------
# Sections


def parse_scene(data: dict, path=None) -> Scene:
    """Validate an already-parsed scene dict (`path` names the file in messages)."""
    ctx = _Ctx(path)
    ctx.base = Path(path).parent if path is not None else Path.cwd()
    if not isinstance(data, dict):
        ctx.fail(None, f"expected a table at the top level, got {_describe(data)}")
    _check_keys(ctx, data, SECTIONS, "")
    sim = _parse_simulation(ctx, _section(ctx, data, "simulation", required=True))
    domain = _read_domain(ctx, _section(ctx, data, "domain"))
    solver = _parse_solver(ctx, _section(ctx, data, "solver"))
    fluid = _parse_fluid(ctx, _section(ctx, data, "fluid", required=True))
    blocks = _parse_blocks(ctx, data, sim.particle_radius)
    walls = _parse_walls(ctx, data)
    obstacles = _parse_obstacles(ctx, data, {w.name for w in walls}, sim.particle_radius)
    output = _parse_output(ctx, _section(ctx, data, "output"))
    domain = _resolve_domain(ctx, domain, sim, blocks, walls, obstacles)
    _check_resolution(ctx, sim.particle_radius, domain)
    _check_geometry(ctx, domain, blocks, walls)
    return Scene(Path(path) if path is not None else None, sim, domain, solver, fluid, blocks, walls,
                 output, copy.deepcopy(data), obstacles)


def _parse_output(ctx, raw: dict) -> OutputConfig:
    v = _read_table(ctx, raw, OUTPUT, "output", extra=("surface",))
    v["surface"] = _read_table(ctx, _section(ctx, raw, "surface"), SURFACE, "output.surface")
    return OutputConfig(**v)


def _parse_simulation(ctx, raw: dict) -> SimulationConfig:
    _check_keys(ctx, raw, [p.name for p in SIMULATION], "simulation")
    if "dimension" in raw:  # vectors need the dimension
        ctx.dim = _check_value(ctx, SIMULATION[0], raw["dimension"], "simulation.dimension")
    v = _read_table(ctx, raw, SIMULATION, "simulation")
    if v["dt_max"] < v["dt_min"]:
        ctx.fail("simulation.dt_max", f"must be >= dt_min ({_fmt(v['dt_min'])}), got {_fmt(v['dt_max'])}")
    return SimulationConfig(**v)


def _read_domain(ctx, raw: dict) -> dict:
    v = _read_table(ctx, raw, DOMAIN, "domain", optional=("min", "max"))
    if (v["min"] is None) != (v["max"] is None):
        missing = "min" if v["min"] is None else "max"
        ctx.fail(f"domain.{missing}", "domain.min and domain.max must be given together")
    if v["min"] is not None:
        _check_box(ctx, v["min"], v["max"], "domain", "domain.min")
    elif v["periodic"]:
        ctx.fail("domain.periodic", f"periodic axis {v['periodic'][0]!r} requires explicit domain.min and domain.max")
    return v


def _parse_solver(ctx, raw: dict) -> SolverConfig:
    name = SOLVER[0].default
    if "name" in raw:
        name = _check_value(ctx, SOLVER[0], raw["name"], "solver.name")
    own = {p.name for p in SOLVERS[name].PARAMETERS}
    others = {other: [p for p in cls.PARAMETERS if p.name not in own] for other, cls in SOLVERS.items() if other != name}
    foreign = [p.name for params in others.values() for p in params]
    options = _read_table(ctx, {k: v for k, v in raw.items() if k not in foreign or k in own}, SOLVERS[name].PARAMETERS,
                          "solver", extra=("name",))
    # options of another solver (a scene switched with --set solver.name=...) are validated and set aside
    for params in others.values():
        for p in params:
            if p.name in raw:
                _check_value(ctx, p, raw[p.name], f"solver.{p.name}")
    if "min_iterations" in raw and "max_iterations" in raw and options["min_iterations"] > options["max_iterations"]:
        ctx.fail("solver.min_iterations", f"must be <= max_iterations ({options['max_iterations']}), "
                                          f"got {options['min_iterations']}")
    if options.get("tension") and "relaxation" not in raw:
        options["relaxation"] = TENSION_RELAXATION  # the documented default with tension (dfsph.py)
    return SolverConfig(name, options)


def _parse_fluid(ctx, raw: dict) -> MaterialConfig:
    methods = tuple(VORTICITY_METHODS)
    v = _read_table(ctx, raw, MATERIAL, "fluid", extra=methods)
    _identifier(ctx, v["name"], "fluid.name")
    if v["name"] in RESERVED_PRIMS:
        ctx.fail("fluid.name", f"{v['name']!r} is reserved for /World/{v['name']} in the USD output "
                               f"(reserved: {', '.join(RESERVED_PRIMS)})")
    tables = {}
    for m in raw:
        if m in methods:
            key = f"fluid.{m}"
            params = VORTICITY_METHODS[m].PARAMETERS
            tables[m] = _read_table(ctx, _table(ctx, raw[m], key), params, key, planar=False)
            if getattr(ctx, "dim", 3) == 2:  # 2D spins about z only; an in-plane spin would push out of the plane
                for p in params:
                    value = tables[m][p.name]
                    if p.kind == "vec3" and value is not None and (value[0] != 0 or value[1] != 0):
                        ctx.fail(f"{key}.{p.name}", f"in 2D only the z component may be non-zero, got {_fmt_vec(value)}")
    selected = v.pop("vorticity")
    options = tables.pop(selected, None)
    if options is None:
        options = {p.name: _default(p) for p in VORTICITY_METHODS[selected].PARAMETERS}
    return MaterialConfig(vorticity=selected, vorticity_options=options, method_tables=tables, **v)


def _parse_blocks(ctx, data: dict, radius: float) -> list:
    if "fluid_blocks" not in data:
        ctx.fail("fluid_blocks", "missing: at least one [[fluid_blocks]] is required")
    raw = _array_of_tables(ctx, data, "fluid_blocks")
    if not raw:
        ctx.fail("fluid_blocks", "at least one [[fluid_blocks]] is required")
    blocks = []
    placed_keys = {p.name for p in PLACED_MESH}
    for i, item in enumerate(raw):
        key = f"fluid_blocks[{i}]"
        if "mesh" in item or "primitive" in item:
            for k in ("min", "max"):
                if k in item:
                    ctx.fail(f"{key}.{k}", "a fluid block is either a box (min, max) or a mesh/primitive, not both")
            if ctx.dim != 3:
                ctx.fail(key, "a fluid block from a mesh needs a 3D scene (simulation.dimension = 3)")
            box_part = {k: v for k, v in item.items() if k not in placed_keys}
            _check_keys(ctx, item, [p.name for p in FLUID_BLOCK + PLACED_MESH], key)
            v = _read_table(ctx, box_part, FLUID_BLOCK, key, optional=("min", "max"))
            shape, source = _placed_mesh(ctx, {k: item[k] for k in item if k in placed_keys}, key)
            if not shape.is_watertight:
                ctx.fail(f"{key}.mesh" if "mesh" in item else key, "the mesh is not watertight (closed): a fluid fill needs an inside")
            lo, hi = shape.bounds
            block = FluidBlock(tuple(map(float, lo)), tuple(map(float, hi)), v["velocity"], shape, source, v["taylor_green"])
        else:
            block = FluidBlock(**_read_table(ctx, item, FLUID_BLOCK, key))
        _check_box(ctx, block.min, block.max, key)
        _check_extent(ctx, block, 2.0 * radius, key)
        blocks.append(block)
    return blocks


def _check_extent(ctx, block: FluidBlock, spacing: float, key) -> None:
    for a in range(ctx.dim):
        extent = block.max[a] - block.min[a]
        if extent < spacing * (1.0 - 1e-9):
            ctx.fail(key, f"empty fluid block: extent {_fmt(extent)} along {AXES[a]} is smaller than "
                          f"the particle spacing 2r = {_fmt(spacing)}")


def _parse_walls(ctx, data: dict) -> list:
    walls, names = [], {}
    for i, item in enumerate(_array_of_tables(ctx, data, "walls")):
        key = f"walls[{i}]"
        v = _read_table(ctx, item, WALL, key)
        if "name" not in item:
            v["name"] = f"Wall{i}"
        if "faces" not in item:
            v["faces"] = FACES[: 2 * ctx.dim]
        _identifier(ctx, v["name"], f"{key}.name")
        if v["name"] in names:
            ctx.fail(f"{key}.name", f"duplicate wall name {v['name']!r} (also walls[{names[v['name']]}])")
        names[v["name"]] = i
        if not v["faces"]:
            ctx.fail(f"{key}.faces", "must name at least one face")
        _check_box(ctx, v["min"], v["max"], key)
        walls.append(WallConfig(**v))
    return walls


def _placed_mesh(ctx, item: dict, key: str):
    """Load a mesh file or build a primitive from the PLACED_MESH keys of `item` and place it:
    returns (trimesh in world coordinates, the keys as given with the mesh path resolved)."""
    from .boundary import mesh as meshes  # trimesh is imported only by scenes that use meshes

    item = dict(item)
    if _is_number(item.get("scale")):
        item["scale"] = [item["scale"]] * 3
    v = _read_table(ctx, item, PLACED_MESH, key, optional=PLACED_OPTIONAL)
    if (v["mesh"] is None) == (v["primitive"] is None):
        ctx.fail(key, "give exactly one of `mesh` (a file) and `primitive`")
    wanted = PRIMITIVES.get(v["primitive"], ())
    for d in sorted({d for ds in PRIMITIVES.values() for d in ds}):
        if v[d] is not None and d not in wanted:
            what = f"primitive {v['primitive']!r}" if v["primitive"] else "a mesh file"
            ctx.fail(f"{key}.{d}", f"not an option of {what} (it takes {', '.join(wanted) or 'no dimensions'})")
    dims = {}
    for d in wanted:
        if v[d] is None:
            ctx.fail(f"{key}.{d}", f"missing: primitive {v['primitive']!r} needs {', '.join(wanted)}")
        if d == "size" and min(v[d]) <= 0:
            ctx.fail(f"{key}.size", f"every edge must be > 0, got {_fmt_vec(v[d])}")
        dims[d] = v[d]
    if min(v["scale"]) <= 0:
        ctx.fail(f"{key}.scale", f"must be > 0, got {_fmt_vec(v['scale'])}")
    if v["rotate_euler"] is not None and "rotate_angle" in item:
        ctx.fail(f"{key}.rotate_euler", "give either rotate_euler or rotate_axis/rotate_angle, not both")
    if v["rotate_angle"] != 0 and sum(c * c for c in v["rotate_axis"]) == 0:
        ctx.fail(f"{key}.rotate_axis", "must not be the zero vector")
    mesh_file = str((ctx.base / v["mesh"]).resolve()) if v["mesh"] is not None else None
    try:
        shape = meshes.load_mesh_file(mesh_file) if mesh_file else meshes.primitive_mesh(v["primitive"], **dims)
        if v["rotate_euler"] is not None:
            rotation = {"rotate_euler_deg": tuple(v["rotate_euler"])}
        else:
            rotation = {"rotate_axis_angle": tuple(v["rotate_axis"]) + (v["rotate_angle"],)} if v["rotate_angle"] else {}
        shape = meshes.transformed(shape, meshes.transform_matrix(translate=v["translate"], scale=tuple(v["scale"]), **rotation))
    except meshes.MeshError as e:
        ctx.fail(f"{key}.{e.key}", e.reason)
    source = {k: item[k] for k in item}
    if mesh_file:
        source["mesh"] = mesh_file
    return shape, source


def _keyframe_turn(a: dict, b: dict) -> float:
    """Rotation [deg] from keyframe a's pose to b's: the angle difference where both turn about one axis
    (or one does not turn), so 270 after 0 counts as 270; else the angle of the relative rotation."""
    ua, ub = (np.asarray(k["rotate_axis"], dtype=np.float64) for k in (a, b))
    if a["rotate_angle"] == 0 or b["rotate_angle"] == 0 or np.allclose(ua / np.linalg.norm(ua), ub / np.linalg.norm(ub)):
        return abs(b["rotate_angle"] - a["rotate_angle"])
    relative = axis_angle_matrix(ub, b["rotate_angle"]) @ axis_angle_matrix(ua, a["rotate_angle"]).T
    return float(np.degrees(np.linalg.norm(rotation_vector(relative))))


def _parse_keyframes(ctx, raw, key: str) -> list:
    """[[obstacles.keyframes]]: at least two poses with increasing times, non-zero rotation axes."""
    if raw is None:
        return []
    if not isinstance(raw, (list, tuple)):
        ctx.fail(f"{key}.keyframes", f"expected an array of tables, got {_describe(raw)}")
    keys = []
    for j, item in enumerate(raw):
        k = f"{key}.keyframes[{j}]"
        v = _read_table(ctx, _table(ctx, item, k), KEYFRAME, k)
        if v["rotate_angle"] != 0 and sum(c * c for c in v["rotate_axis"]) == 0:
            ctx.fail(f"{k}.rotate_axis", "must not be the zero vector")
        if keys and v["time"] <= keys[-1]["time"]:
            ctx.fail(f"{k}.time", f"keyframe times must increase, got {_fmt(v['time'])} after {_fmt(keys[-1]['time'])}")
        if keys:  # poses are interpolated along the shortest turn, so a key may turn less than half a turn
            turn = _keyframe_turn(keys[-1], v)
            if turn > 179.9:
                ctx.fail(f"{k}.rotate_angle", f"turns {turn:.1f} degrees from the previous keyframe; keep it under 180 "
                         "(add a keyframe in between)")
        keys.append(v)
    if len(keys) < 2:
        ctx.fail(f"{key}.keyframes", f"need at least two keyframes, got {len(keys)}")
    return keys


def _parse_obstacles(ctx, data: dict, wall_names: set, radius: float) -> list:
    """[[obstacles]]: validated options, and the mesh loaded and placed (errors name the key)."""
    out, names = [], set(wall_names)
    raw = _array_of_tables(ctx, data, "obstacles")
    if not raw:
        return out
    if ctx.dim != 3:
        ctx.fail("obstacles", "obstacles need a 3D scene (simulation.dimension = 3)")

    for i, item in enumerate(raw):
        key = f"obstacles[{i}]"
        item = dict(item)
        if _is_number(item.get("scale")):
            item["scale"] = [item["scale"]] * 3
        keyframes = _parse_keyframes(ctx, item.pop("keyframes", None), key)
        v = _read_table(ctx, item, OBSTACLE, key, optional=PLACED_OPTIONAL + ("pivot",))
        if keyframes and (any(v["linear_velocity"]) or any(v["angular_velocity"])):
            ctx.fail(f"{key}.keyframes", "give either keyframes or linear_velocity/angular_velocity, not both")
        if "name" not in item:
            v["name"] = f"Obstacle{i}"
        _identifier(ctx, v["name"], f"{key}.name")
        if v["name"] in names:
            ctx.fail(f"{key}.name", f"duplicate name {v['name']!r} (names are shared by walls and obstacles)")
        names.add(v["name"])
        if 0.0 < v["spacing"] < 0.25 * radius:
            ctx.fail(f"{key}.spacing", f"must be 0 (= r) or at least r/4 = {_fmt(0.25 * radius)} m, got {_fmt(v['spacing'])} "
                     "(finer samples only add boundary particles)")
        placed = {k: item[k] for k in item if k in {p.name for p in PLACED_MESH}}
        shape, source = _placed_mesh(ctx, placed, key)
        dims = {d: v[d] for d in PRIMITIVES.get(v["primitive"], ())}
        mesh_file = source.get("mesh")
        pivot = v["pivot"] if v["pivot"] is not None else tuple(float(c) for c in 0.5 * (shape.bounds[0] + shape.bounds[1]))
        out.append(ObstacleConfig(v["name"], mesh_file, v["primitive"], dims, v["translate"], v["rotate_axis"],
                                  v["rotate_angle"], v["rotate_euler"], tuple(v["scale"]), v["inside"], v["slip"],
                                  v["layers"], v["spacing"], shape, v["linear_velocity"], v["angular_velocity"], pivot,
                                  keyframes))
    return out


def _resolve_domain(ctx, v: dict, sim: SimulationConfig, blocks: list, walls: list, obstacles=()) -> DomainConfig:
    """Explicit domain, or the bounding box of walls, obstacles and blocks padded by (layers + 1) 2r."""
    periodic = tuple(a in v["periodic"] for a in AXES)
    if v["min"] is not None:
        return DomainConfig(v["min"], v["max"], periodic, True, v["removal_margin"], v["outside"])
    boxes = [(b.min, b.max) for b in blocks] + [(w.min, w.max) for w in walls]
    boxes += [(tuple(o.mesh.bounds[0]), tuple(o.mesh.bounds[1])) for o in obstacles]
    pad = (max([w.layers for w in walls] + [o.layers for o in obstacles], default=1) + 1) * 2.0 * sim.particle_radius
    pads = [pad if a < ctx.dim else 0.0 for a in range(3)]
    lo = tuple(min(b[0][a] for b in boxes) - pads[a] for a in range(3))
    hi = tuple(max(b[1][a] for b in boxes) + pads[a] for a in range(3))
    return DomainConfig(lo, hi, periodic, False, v["removal_margin"], v["outside"])


def wall_inner_box(wall: WallConfig, dimension: int) -> tuple:
    """The region a container (inside = true) holds fluid in: its box, unbounded across missing faces
    (the boundary shell lies outside the box, `layers` x 2r thick)."""
    lo, hi = list(wall.min), list(wall.max)
    for a in range(dimension):
        if f"-{AXES[a]}" not in wall.faces:
            lo[a] = -math.inf
        if f"+{AXES[a]}" not in wall.faces:
            hi[a] = math.inf
    return tuple(lo), tuple(hi)


def _inside(box, outer, dim) -> bool:
    return all(box[0][a] >= outer[0][a] - TOL and box[1][a] <= outer[1][a] + TOL for a in range(dim))


def _overlaps(box, other, dim) -> bool:
    return all(min(box[1][a], other[1][a]) - max(box[0][a], other[0][a]) > TOL for a in range(dim))


def _check_resolution(ctx, radius: float, domain: DomainConfig) -> None:
    """The particle radius is representable: at least MIN_RADIUS and, with float32 positions, a spacing
    2r of at least POSITION_RESOLUTION times the largest domain coordinate [m]."""
    if radius < MIN_RADIUS:
        ctx.fail("simulation.particle_radius", f"must be >= {MIN_RADIUS:g} m, got {radius:g}")
    size = max(abs(c) for c in domain.min + domain.max)
    if 2.0 * radius < POSITION_RESOLUTION * size:
        ctx.fail("simulation.particle_radius", f"{radius:g} m is too small for a domain reaching {size:g} m: float32 "
                 f"positions need a spacing 2r >= {POSITION_RESOLUTION:g} x {size:g} m (r >= {0.5 * POSITION_RESOLUTION * size:g} m)")


def _check_geometry(ctx, domain: DomainConfig, blocks: list, walls: list) -> None:
    """Fluid inside the explicit domain, inside every container, outside every solid box; box-shaped
    fluid blocks do not overlap each other (mesh-shaped ones are checked particle by particle, model.py)."""
    dim = ctx.dim
    for i, b in enumerate(blocks):
        key, box = f"fluid_blocks[{i}]", (b.min, b.max)
        for j, other in enumerate(blocks[:i]):
            if b.mesh is None and other.mesh is None and _overlaps(box, (other.min, other.max), dim):
                ctx.fail(key, f"overlaps fluid_blocks[{j}]: block {_fmt_vec(b.min)}..{_fmt_vec(b.max)} and "
                              f"{_fmt_vec(other.min)}..{_fmt_vec(other.max)} would put particles on top of each other")
        if domain.explicit and not _inside(box, (domain.min, domain.max), dim):
            ctx.fail(key, f"outside the domain: block {_fmt_vec(b.min)}..{_fmt_vec(b.max)} is not inside "
                          f"domain {_fmt_vec(domain.min)}..{_fmt_vec(domain.max)}")
        for w in walls:
            if w.inside and not _inside(box, wall_inner_box(w, dim), dim):
                ctx.fail(key, f"overlaps wall {w.name!r} (outside its inner box "
                              f"{_fmt_vec(w.min)}..{_fmt_vec(w.max)})")
            if not w.inside and _overlaps(box, (w.min, w.max), dim):
                ctx.fail(key, f"intersects solid wall {w.name!r} (inside = false, box "
                              f"{_fmt_vec(w.min)}..{_fmt_vec(w.max)})")


# ---------------------------------------------------------------------------------------------
# Reference documentation

_DEFAULT_TEXT = {("domain", "min"): "computed", ("domain", "max"): "computed",
                 ("walls", "faces"): "all faces of the dimension", ("obstacles", "mesh"): "one of mesh, primitive",
                 ("obstacles", "primitive"): "one of mesh, primitive", ("obstacles", "rotate_euler"): "none",
                 **{("obstacles", d): "per primitive" for d in ("size", "radius", "height", "major_radius", "minor_radius")}}


def _toml(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml(c) for c in v) + "]"
    return _fmt(v)


def _md_table(section: str, params) -> list:
    rows = ["| key | type | default | range | unit | meaning |", "|---|---|---|---|---|---|"]
    for p in params:
        default = _DEFAULT_TEXT.get((section, p.name)) or ("required" if p.default is None else f"`{_toml(p.default)}`")
        rng = ", ".join(f"`{_toml(c)}`" for c in p.choices) if p.choices else _range_text(p)
        cells = [f"`{p.name}`", p.kind, default, rng, p.unit, p.doc]
        rows.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    return rows + [""]


_SECTION_NOTES = {
    "simulation": "Required. Vectors: 3 numbers in 3D; 2 or 3 in 2D (z = 0).",
    "domain": "Optional. Absent min/max: bounding box of walls and fluid blocks, padded by "
              "(layers + 1) x 2r per side (no z padding in 2D).",
    "solver": "Optional. The remaining keys are the chosen solver's options (below).",
    "fluid": "Required. Options of a vorticity method go in `[fluid.<method>]` (below).",
    "fluid_blocks": "Array of tables, at least one. Each must lie inside the domain and every "
                    "container, and outside every solid box.",
    "walls": "Array of tables, optional.",
    "obstacles": "Array of tables, optional, 3D scenes. A mesh file or a primitive, scaled, rotated, then translated; "
                 "sampled on its surface (spacing about r, no holes wider than the spacing). Fluid lattice points inside a "
                 "solid obstacle or closer than 2r to its samples (where the fluid would start compressed) are left out (outside a closed container mesh too).",
    "output": "Optional.",
}


def scene_reference() -> str:
    """Markdown reference of every scene section and key, generated from the validation tables."""
    out = ["# Scene file reference", ""]
    for name, params in SECTIONS.items():
        header = f"[[{name}]]" if name in ("fluid_blocks", "walls", "obstacles") else f"[{name}]"
        out += [f"## `{header}`", "", _SECTION_NOTES[name], ""] + _md_table(name, params)
        if name == "obstacles":
            out += ["### `[[obstacles.keyframes]]`", "", "Keyframed motion instead of constant velocities: poses "
                    "relative to the placed shape, interpolated linearly (offsets) and by slerp (rotations); the "
                    "obstacle holds the first pose before it and the last after it. At least two keys.", ""]
            out += _md_table("obstacles.keyframes", KEYFRAME)
        if name == "output":
            out += ["### `[output.surface]`", "", "Surface reconstruction by `warpsph surface` (pysplashsurf, the "
                    "`surface` extra; docs/surfaces.md). The particle file records this table, so `warpsph surface "
                    "RUN.usdc` uses it; the command's flags override it.", ""]
            out += _md_table("output.surface", SURFACE)
    for name, cls in SOLVERS.items():
        out += [f"### `[solver]` name = \"{name}\"", "", (cls.__doc__ or "").strip(), ""]
        out += _md_table("solver", cls.PARAMETERS) if cls.PARAMETERS else ["No options.", ""]
    for name, cls in VORTICITY_METHODS.items():
        out += [f"### `[fluid.{name}]`", "", (cls.__doc__ or "").strip(), ""]
        out += _md_table(f"fluid.{name}", cls.PARAMETERS) if cls.PARAMETERS else ["No options.", ""]
    return "\n".join(out)


__all__ = ["Scene", "SimulationConfig", "DomainConfig", "SolverConfig", "MaterialConfig", "FluidBlock",
           "WallConfig", "OutputConfig", "SURFACE", "load_scene", "parse_scene", "apply_overrides", "scene_reference",
           "wall_inner_box", "SECTIONS"]
