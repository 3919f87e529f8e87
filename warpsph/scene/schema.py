"""Scene schema: the parameter tables (one `Param` tuple per section, the single source of truth)
and the validated dataclasses a scene file becomes (`Scene`, `SimulationConfig`, `FluidBlock`, ...).

The pressure solvers' and vorticity methods' own options are not restated here: they are the
`PARAMETERS` tables of the plug-ins in `solvers.SOLVERS` and `forces.VORTICITY_METHODS`.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

from ..boundary.motion import PRIMITIVES
from ..forces import VORTICITY_METHODS
from ..forces.viscosity import VISCOSITY_OPERATORS
from ..params import Param, defaults
from ..solvers import SOLVERS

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

PARTICLE_MASS_RULES = ("rest_lattice", "spacing_volume")
"""fluid.particle_mass: how the particle mass follows from rho0 and the spacing 2r (`sph.particle_mass`)."""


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
    Param("particle_mass", "str", "rest_lattice", doc="particle mass m: \"rest_lattice\": rho0 / sum_k W(x_k) over the start lattice, "
          "so its interior has rho0 exactly; \"spacing_volume\": rho0 (2r)^d, SPlisHSPlasH 2.19's 2D rule, whose lattice "
          "starts 0.086 % denser (2D, h = 4r) and so carries a background pressure (docs/methods.md)",
          choices=PARTICLE_MASS_RULES),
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
    Param("formats", "strlist", ("usd",), doc="files a run writes: the USD animation and per-frame <stem>.frames/<stem>.NNNN.vtp "
          "(ParaView) / .ply (Houdini; the 'formats' extra) beside it; `warpsph run --format` overrides (docs/formats.md)",
          choices=("usd", "vtp", "ply")),
    Param("primvars", "strlist", ("all",), doc="per-particle arrays the USD and the frame files get: 'all', or any of "
          "velocity, density, pressure, vorticity, vorticityMagnitude and the vorticity method's fields (micropolar: "
          "angularVelocity); [] = positions and ids only"),
    Param("precision", "str", "float", doc="primvar precision: 'half' writes them as half/half3 in USD (not the points "
          "or the velocities attribute; see docs/formats.md)", choices=("float", "half")),
)

FLUID_PRIMVARS = ("velocity", "density", "pressure", "vorticity", "vorticityMagnitude")
"""The per-particle arrays every run can export (`output.primvars`); the vorticity method adds its FIELDS' primvars."""


def primvar_names(vorticity: str) -> tuple:
    """Every name `output.primvars` accepts for a fluid with vorticity method `vorticity`."""
    fields = getattr(VORTICITY_METHODS[vorticity], "FIELDS", ())
    return FLUID_PRIMVARS + tuple(f.primvar for f in fields if f.primvar is not None)

SURFACE = (
    Param("smoothing_length", "float", 2.0, 0.5, 10.0, "r", "SPH smoothing length of the colour field, in particle radii"),
    Param("cube_size", "float", 0.5, 0.05, 4.0, "r", "marching-cubes cell size, in particle radii (`warpsph surface --resolution`)"),
    Param("iso_threshold", "float", 0.6, 0.01, 2.0, "1", "colour-field level of the surface (1 = the rest density)"),
    Param("smoothing_iterations", "int", 0, 0, 500, "", "weighted Laplacian mesh smoothing passes (0 = none)"),
    Param("decimate", "bool", False, doc="remove marching-cubes 'barnacles' (barnacle decimation) before smoothing"),
    Param("during_run", "bool", False, doc="`warpsph run` also writes `<output stem>.surface.usdc`, frame by frame (as `--surface`; 3D)"),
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
    particle_mass: str = "rest_lattice"  # PARTICLE_MASS_RULES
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
    formats: tuple = ("usd",)
    primvars: tuple = ("all",)  # load_scene resolves "all" to every name of primvar_names
    precision: str = "float"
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
