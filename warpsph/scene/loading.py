"""Scene loading: read a TOML scene file, apply `--set` overrides, and parse each section into the
schema's dataclasses (validating as it goes, validation.py); meshes and primitives are loaded and placed."""
from __future__ import annotations

import copy
try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib
from pathlib import Path

from ..boundary.motion import PRIMITIVES
from ..errors import SceneError
from ..forces import VORTICITY_METHODS
from ..solvers import SOLVERS
from .overrides import apply_overrides
from .schema import (AXES, DOMAIN, FACES, FLUID_BLOCK, KEYFRAME, MATERIAL, OBSTACLE, OUTPUT, PLACED_MESH,
                     PLACED_OPTIONAL, RESERVED_PRIMS, SECTIONS, SIMULATION, SOLVER, SURFACE, WALL, DomainConfig,
                     FluidBlock, MaterialConfig, ObstacleConfig, OutputConfig, Scene, SimulationConfig,
                     SolverConfig, WallConfig, primvar_names)
from .validation import (_Ctx, _array_of_tables, _check_box, _check_extent, _check_geometry, _check_keys,
                         _check_resolution, _check_value, _default, _describe, _fmt, _fmt_vec, _identifier,
                         _is_number, _keyframe_turn, _one_line, _read_table, _section, _table)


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
    output = _parse_output(ctx, _section(ctx, data, "output"), fluid.vorticity)
    domain = _resolve_domain(ctx, domain, sim, blocks, walls, obstacles)
    _check_resolution(ctx, sim.particle_radius, domain)
    _check_geometry(ctx, domain, blocks, walls)
    return Scene(Path(path) if path is not None else None, sim, domain, solver, fluid, blocks, walls,
                 output, copy.deepcopy(data), obstacles)


def _parse_output(ctx, raw: dict, vorticity: str) -> OutputConfig:
    v = _read_table(ctx, raw, OUTPUT, "output", extra=("surface",))
    v["surface"] = _read_table(ctx, _section(ctx, raw, "surface"), SURFACE, "output.surface")
    v["primvars"] = _resolve_primvars(ctx, v["primvars"], primvar_names(vorticity))
    if "usd" not in v["formats"]:
        ctx.fail("output.formats", f"must include 'usd' (the USD animation is always written; vtp and ply go beside it), got {list(v['formats'])}")
    needs = {"speed": "velocity", "vorticityMagnitude": "vorticityMagnitude"}.get(v["color_by"])
    if needs is not None and needs not in v["primvars"]:
        ctx.fail("output.primvars", f"color_by = {v['color_by']!r} needs {needs!r} in output.primvars")
    return OutputConfig(**v)


def _resolve_primvars(ctx, names: tuple, valid: tuple) -> tuple:
    """output.primvars: ("all",) -> every valid name; else the names, each checked against `valid`."""
    if names == ("all",):
        return valid
    if "all" in names:
        ctx.fail("output.primvars", f"'all' stands alone (every primvar), got {list(names)}")
    for name in names:
        if name not in valid:
            ctx.fail("output.primvars", f"unknown primvar {name!r}; valid: 'all' or {', '.join(valid)}")
    return names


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
    # the solver's own cross-option checks and dependent defaults (solvers/*.py finish_options)
    options = SOLVERS[name].finish_options(options, set(raw), lambda key, reason: ctx.fail(f"solver.{key}", reason))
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
    from ..boundary import mesh as meshes  # trimesh is imported only by scenes that use meshes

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
