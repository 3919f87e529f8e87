"""Scene schema, TOML loading, overrides and validation (fast: no simulation)."""
import textwrap
try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

import pytest

from warpsph.errors import SceneError
from warpsph.scene import (Scene, apply_overrides, load_scene, parse_scene, scene_reference,
                           wall_inner_box)

DAMBREAK = """
[simulation]
dimension = 3
particle_radius = 0.025
end_time = 2.0

[fluid]
viscosity = 0.01

[[fluid_blocks]]
min = [-1.95, 0.05, -0.5]
max = [-0.95, 1.05, 0.5]

[[walls]]
name = "Box"
min = [-2, 0, -0.75]
max = [2, 3, 0.75]
"""

CAVITY_2D = """
[simulation]
dimension = 2
particle_radius = 0.01
gravity = [0, 0]
end_time = 1.0

[domain]
min = [0, 0]
max = [1, 1]

[fluid]
name = "Water"
viscosity = 0.01
vorticity = "micropolar"

[fluid.micropolar]
transfer_coefficient = 0.05
initial_angular_velocity = [0, 0, 1]

[[fluid_blocks]]
min = [0, 0]
max = [1, 1]

[[walls]]
min = [0, 0]
max = [1, 1]
faces = ["-x", "+x", "-y"]

[[walls]]
name = "Lid"
min = [0, 1]
max = [1, 1.02]
faces = ["+y"]
velocity = [1, 0]
"""


def write(tmp_path, text, name="scene.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def load(tmp_path, text, overrides=None):
    return load_scene(write(tmp_path, text), overrides)


def edit(text, old, new):
    assert old in text, old
    return text.replace(old, new, 1)


def expect_error(tmp_path, text, key, reason, overrides=None):
    """load_scene fails with a one-line message naming the file, the key path and the reason."""
    with pytest.raises(SceneError) as info:
        load(tmp_path, text, overrides)
    msg = str(info.value)
    assert "\n" not in msg
    assert "scene.toml" in msg
    if key:
        assert f": {key}: " in msg, msg
    assert reason in msg, msg
    return msg


# --- malformed scenes -------------------------------------------------------------------------


def test_bad_toml_syntax(tmp_path):
    msg = expect_error(tmp_path, edit(DAMBREAK, "end_time = 2.0", "end_time = = 2.0"), None, "invalid TOML")
    assert "line 5, column" in msg


def test_missing_file(tmp_path):
    with pytest.raises(SceneError) as info:
        load_scene(tmp_path / "nope.toml")
    assert "nope.toml" in str(info.value) and "file not found" in str(info.value)


def test_unreadable_file(tmp_path):
    with pytest.raises(SceneError, match="cannot read file"):
        load_scene(tmp_path)  # a directory
    path = tmp_path / "bin.toml"
    path.write_bytes(b"a = '\xff'\n")
    with pytest.raises(SceneError, match="bin.toml: not valid UTF-8"):
        load_scene(path)


def test_unknown_top_level_key(tmp_path):
    expect_error(tmp_path, DAMBREAK + "\n[simulaton]\nfps = 3\n", "simulaton", "did you mean 'simulation'?")


def test_unknown_nested_key_did_you_mean(tmp_path):
    text = edit(DAMBREAK, "viscosity = 0.01", "viscosty = 0.01")
    expect_error(tmp_path, text, "fluid.viscosty", "unknown key (did you mean 'viscosity'?)")


def test_string_for_radius(tmp_path):
    text = edit(DAMBREAK, "particle_radius = 0.025", 'particle_radius = "0.025"')
    expect_error(tmp_path, text, "simulation.particle_radius", "expected a number, got string '0.025'")


def test_bool_for_float(tmp_path):
    text = edit(DAMBREAK, "end_time = 2.0", "end_time = true")
    expect_error(tmp_path, text, "simulation.end_time", "expected a number, got boolean true")


def test_bool_for_int(tmp_path):
    text = DAMBREAK.replace('name = "Box"', 'name = "Box"\nlayers = true')
    expect_error(tmp_path, text, "walls[0].layers", "expected an integer, got boolean true")


def test_negative_radius(tmp_path):
    text = edit(DAMBREAK, "particle_radius = 0.025", "particle_radius = -0.01")
    expect_error(tmp_path, text, "simulation.particle_radius", "must be > 0, got -0.01")


def test_zero_end_time(tmp_path):
    text = edit(DAMBREAK, "end_time = 2.0", "end_time = 0")
    expect_error(tmp_path, text, "simulation.end_time", "must be > 0, got 0")


def test_missing_required_key(tmp_path):
    text = edit(DAMBREAK, "end_time = 2.0", "")
    expect_error(tmp_path, text, "simulation.end_time", "missing required key")


def test_vector_length(tmp_path):
    text = edit(DAMBREAK, "min = [-1.95, 0.05, -0.5]", "min = [-1.95, 0.05]")
    expect_error(tmp_path, text, "fluid_blocks[0].min", "expected 3 numbers, got 2")


def test_empty_fluid_block(tmp_path):
    text = edit(DAMBREAK, "max = [-0.95, 1.05, 0.5]", "max = [-1.92, 1.05, 0.5]")
    expect_error(tmp_path, text, "fluid_blocks[0]", "empty fluid block: extent 0.03 along x is smaller than "
                                                    "the particle spacing 2r = 0.05")


def test_fluid_block_max_below_min(tmp_path):
    text = edit(DAMBREAK, "max = [-0.95, 1.05, 0.5]", "max = [-0.95, 0.0, 0.5]")
    expect_error(tmp_path, text, "fluid_blocks[0].max", "must be > min on every axis")


def test_fluid_block_outside_domain(tmp_path):
    text = DAMBREAK + "\n[domain]\nmin = [-1.5, 0, -0.75]\nmax = [2, 3, 0.75]\n"
    expect_error(tmp_path, text, "fluid_blocks[0]", "outside the domain")


def test_fluid_overlapping_container_wall(tmp_path):
    text = edit(DAMBREAK, "min = [-1.95, 0.05, -0.5]", "min = [-2.05, 0.05, -0.5]")
    expect_error(tmp_path, text, "fluid_blocks[0]", "overlaps wall 'Box' (outside its inner box")


def test_fluid_inside_solid_box(tmp_path):
    text = DAMBREAK + '\n[[walls]]\nname = "Rock"\ninside = false\nmin = [-1.5, 0, -0.2]\nmax = [-1.2, 0.3, 0.2]\n'
    expect_error(tmp_path, text, "fluid_blocks[0]", "intersects solid wall 'Rock'")


def test_fluid_touching_solid_box_is_fine(tmp_path):
    text = DAMBREAK + '\n[[walls]]\nname = "Rock"\ninside = false\nmin = [-0.95, 0, -0.2]\nmax = [-0.5, 0.3, 0.2]\n'
    assert len(load(tmp_path, text).walls) == 2


def test_unknown_solver_name(tmp_path):
    text = DAMBREAK + '\n[solver]\nname = "dfsp"\n'
    expect_error(tmp_path, text, "solver.name", "must be one of 'dfsph', 'wcsph', got 'dfsp' (did you mean 'dfsph'?)")


def test_solver_option_of_other_solver(tmp_path):
    """A scene switched to another solver (--set solver.name=wcsph) keeps its DFSPH options: they are
    validated against DFSPH's table and set aside, not passed to WCSPH."""
    text = DAMBREAK + '\n[solver]\nname = "wcsph"\nmax_iterations = 10\n'
    path = tmp_path / "scene.toml"
    path.write_text(text)
    scene = load_scene(path)
    assert scene.solver.name == "wcsph" and "max_iterations" not in scene.solver.options
    expect_error(tmp_path, DAMBREAK + '\n[solver]\nname = "wcsph"\nmax_iterations = 0\n', "solver.max_iterations", "got 0")


def test_solver_unknown_option_with_other_solver(tmp_path):
    text = DAMBREAK + '\n[solver]\nname = "wcsph"\nmax_iteration = 10\n'
    expect_error(tmp_path, text, "solver.max_iteration", "unknown key")


def test_solver_min_above_max_iterations(tmp_path):
    text = DAMBREAK + "\n[solver]\nmin_iterations = 20\nmax_iterations = 10\n"
    expect_error(tmp_path, text, "solver.min_iterations", "must be <= max_iterations (10), got 20")


def test_unknown_vorticity_method(tmp_path):
    text = edit(DAMBREAK, "viscosity = 0.01", 'vorticity = "micropolr"')
    expect_error(tmp_path, text, "fluid.vorticity", "got 'micropolr' (did you mean 'micropolar'?)")


def test_unknown_method_subtable(tmp_path):
    text = DAMBREAK + "\n[fluid.micropolr]\ntransfer_coefficient = 0.1\n"
    expect_error(tmp_path, text, "fluid.micropolr", "unknown key (did you mean 'micropolar'?)")


def test_negative_micropolar_transfer_coefficient(tmp_path):
    text = DAMBREAK + "\n[fluid.micropolar]\ntransfer_coefficient = -0.1\n"
    expect_error(tmp_path, text, "fluid.micropolar.transfer_coefficient", "must be in [0, 10], got -0.1")


def test_bad_faces_entry(tmp_path):
    text = DAMBREAK.replace('name = "Box"', 'name = "Box"\nfaces = ["-x", "top"]')
    expect_error(tmp_path, text, "walls[0].faces", "entry 1: must be one of")


def test_duplicate_faces_entry(tmp_path):
    text = DAMBREAK.replace('name = "Box"', 'name = "Box"\nfaces = ["-x", "-x"]')
    expect_error(tmp_path, text, "walls[0].faces", "duplicate entry '-x'")


def test_periodic_axis_without_domain(tmp_path):
    text = DAMBREAK + '\n[domain]\nperiodic = ["x"]\n'
    expect_error(tmp_path, text, "domain.periodic", "periodic axis 'x' requires explicit domain.min and domain.max")


def test_domain_min_without_max(tmp_path):
    text = DAMBREAK + "\n[domain]\nmin = [-2, 0, -1]\n"
    expect_error(tmp_path, text, "domain.max", "must be given together")


def test_2d_with_z_faces(tmp_path):
    text = edit(CAVITY_2D, 'faces = ["-x", "+x", "-y"]', 'faces = ["-x", "+x", "-y", "-z"]')
    expect_error(tmp_path, text, "walls[0].faces", "'-z' is not allowed in 2D")


def test_2d_nonzero_z(tmp_path):
    text = edit(CAVITY_2D, "velocity = [1, 0]", "velocity = [1, 0, 0.5]")
    expect_error(tmp_path, text, "walls[1].velocity", "z component must be 0 in 2D, got 0.5")


def test_bad_identifier_and_duplicate_wall_name(tmp_path):
    expect_error(tmp_path, edit(DAMBREAK, "viscosity = 0.01", 'name = "my fluid"'), "fluid.name",
                 "valid USD identifier")
    text = DAMBREAK + '\n[[walls]]\nname = "Box"\ninside = false\nmin = [1, 0, 0]\nmax = [1.5, 0.5, 0.5]\n'
    expect_error(tmp_path, text, "walls[1].name", "duplicate wall name 'Box' (also walls[0])")


def test_bad_override_syntax(tmp_path):
    expect_error(tmp_path, DAMBREAK, "--set", "expected key.path=value, got 'fluid.viscosity'",
                 overrides=["fluid.viscosity"])


def test_override_to_unknown_key(tmp_path):
    expect_error(tmp_path, DAMBREAK, "fluid.micropolar.transfer_coefficent",
                 "did you mean 'transfer_coefficient'?", overrides=["fluid.micropolar.transfer_coefficent=0.05"])


def test_override_index_out_of_range(tmp_path):
    expect_error(tmp_path, DAMBREAK, "fluid_blocks", "index 3 out of range (1 entries)",
                 overrides=["fluid_blocks.3.velocity=[1,0,0]"])


def test_dt_max_below_dt_min(tmp_path):
    text = edit(DAMBREAK, "end_time = 2.0", "end_time = 2.0\ndt_min = 0.01\ndt_max = 0.001")
    expect_error(tmp_path, text, "simulation.dt_max", "must be >= dt_min")


# --- fuzz: wrong types at every level never leak a raw Python exception ----------------------

FUZZ = [
    "simulation = 3\n", "fluid = []\n", 'fluid_blocks = "x"\n', "walls = [1]\n", "fluid_blocks = []\n",
    "[solver]\nname = 3\n", "[solver]\nmax_iterations = 1.5\n", "[domain]\nperiodic = 'x'\n",
    "[domain]\nperiodic = [1]\n", "[domain]\nmin = 'a'\nmax = 'b'\n", "[output]\nformat = 'vtk'\n",
    "[output]\ndiagnostics = 1\n", "[fluid.micropolar]\ninitial_angular_velocity = [true, 0, 0]\n",
    "[fluid.micropolar]\ninitial_angular_velocity = 2\n", "[fluid]\nconfinement = 5\n",
    "[simulation]\ngravity = [0, 'a', 0]\n", "[simulation]\ndimension = 2.0\n", "[simulation]\ndimension = 4\n",
    "[simulation]\nend_time = nan\n", "[simulation]\nfps = inf\n", "[simulation]\nfps = 1979-05-27\n",
    "[simulation]\ncfl = {a = 1}\n", '[simulation]\n"we\\nird" = 1\n', "[fluid]\nname = ''\n",
    "[[walls]]\nmin = [0, 0, 0]\n", "[[walls]]\nmin = [0, 0, 0]\nmax = [0, 1, 1]\n",
    "[[walls]]\nshape = 'sphere'\nmin = [0, 0, 0]\nmax = [1, 1, 1]\n", "[[walls]]\nfaces = []\nmin = [0,0,0]\nmax = [1,1,1]\n",
    "[[fluid_blocks]]\nmin = [[0], 0, 0]\nmax = [1, 1, 1]\n", "[[fluid_blocks]]\nvelocity = [0, 0, 0]\n",
]


def _patched(extra):
    """DAMBREAK with `extra` merged in: tables are updated, anything else replaces the section."""
    base, patch = tomllib.loads(DAMBREAK), tomllib.loads(extra)
    for k, v in patch.items():
        both_tables = isinstance(v, dict) and isinstance(base.get(k), dict)
        base[k] = {**base[k], **v} if both_tables else v
    return base


@pytest.mark.parametrize("extra", FUZZ)
def test_fuzz_wrong_types(extra):
    data = _patched(extra)
    with pytest.raises(SceneError) as info:
        parse_scene(data, "fuzz.toml")
    assert "\n" not in str(info.value) and str(info.value).startswith("fuzz.toml: ")


def test_fuzz_non_table_inputs():
    for data in (3, [], "x", None, {1: 2}, {"simulation": None}, {"simulation": {"dimension": True}}):
        with pytest.raises(SceneError):
            parse_scene(data, "fuzz.toml")


def test_fuzz_overrides_on_every_key(tmp_path):
    """Setting every scalar key to odd values raises SceneError or parses, nothing else."""
    path = write(tmp_path, DAMBREAK)
    scene = load_scene(path)
    keys = []
    for section, value in scene.to_dict().items():
        items = value if isinstance(value, list) else [value]
        for i, table in enumerate(items):
            prefix = f"{section}.{i}" if isinstance(value, list) else section
            keys += [f"{prefix}.{k}" for k in table]
    for key in keys + ["simulation.gravity.1", "nothing.here", "simulation.dimension.x"]:
        for val in ("true", "-1", "0", '"s"', "[1]", "[1,2,3,4]", "{a=1}", "1e400", "x y", ""):
            try:
                load_scene(path, [f"{key}={val}"])
            except SceneError as e:
                assert "\n" not in str(e)


# --- valid scenes -----------------------------------------------------------------------------


def test_minimal_3d_defaults(tmp_path):
    s = load(tmp_path, DAMBREAK)
    assert isinstance(s, Scene) and s.path.name == "scene.toml"
    sim = s.simulation
    assert (sim.dimension, sim.particle_radius, sim.end_time) == (3, 0.025, 2.0)
    assert sim.gravity == (0.0, -9.81, 0.0) and sim.fps == 30.0 and sim.cfl == 0.4
    assert (sim.dt_min, sim.dt_max, sim.reorder_interval, sim.max_density_error_abort) == (1e-6, 0.005, 10, 0.2)
    assert s.solver.name == "dfsph" and s.solver.options["max_iterations"] == 100
    assert s.solver.options["warm_start"] is True
    f = s.fluid
    assert (f.name, f.rest_density, f.viscosity, f.xsph, f.vorticity) == ("Fluid", 1000.0, 0.01, 0.0, "none")
    assert f.vorticity_options == {} and f.method_tables == {}
    b = s.fluid_blocks[0]
    assert b.min == (-1.95, 0.05, -0.5) and b.velocity == (0.0, 0.0, 0.0)
    assert all(isinstance(c, float) for c in b.max)
    w = s.walls[0]
    assert (w.name, w.shape, w.inside, w.slip, w.layers) == ("Box", "box", True, "no-slip", 1)
    assert w.faces == ("-x", "+x", "-y", "+y", "-z", "+z") and w.min == (-2.0, 0.0, -0.75)
    assert (s.output.path, s.output.format, s.output.boundary_particles, s.output.diagnostics) == ("", "usdc", False, True)
    assert s.domain.periodic == (False, False, False)
    assert s.data["fluid"] == {"viscosity": 0.01}


def test_computed_domain(tmp_path):
    s = load(tmp_path, DAMBREAK)
    pad = 2 * 2 * 0.025  # (layers + 1) * 2r
    assert not s.domain.explicit
    assert s.domain.min == pytest.approx((-2 - pad, -pad, -0.75 - pad))
    assert s.domain.max == pytest.approx((2 + pad, 3 + pad, 0.75 + pad))
    s = load(tmp_path, DAMBREAK.replace('name = "Box"', 'name = "Box"\nlayers = 3'))
    assert s.domain.min[0] == pytest.approx(-2 - 4 * 0.05)


def test_computed_domain_2d_without_walls(tmp_path):
    text = CAVITY_2D.split("[[walls]]")[0].replace("[domain]\nmin = [0, 0]\nmax = [1, 1]\n", "")
    s = load(tmp_path, text)
    assert s.walls == [] and not s.domain.explicit
    assert s.domain.min == pytest.approx((-0.04, -0.04, 0.0)) and s.domain.max == pytest.approx((1.04, 1.04, 0.0))


def test_minimal_2d(tmp_path):
    s = load(tmp_path, CAVITY_2D)
    assert s.simulation.dimension == 2 and s.simulation.gravity == (0.0, 0.0, 0.0)
    assert s.domain.explicit and s.domain.min == (0.0, 0.0, 0.0) and s.domain.max == (1.0, 1.0, 0.0)
    assert s.fluid_blocks[0].max == (1.0, 1.0, 0.0)
    assert s.fluid.name == "Water" and s.fluid.vorticity == "micropolar"
    assert s.fluid.vorticity_options == {"transfer_coefficient": 0.05, "inverse_microinertia": 0.5,
                                         "angular_xsph": 0.05, "initial_angular_velocity": (0.0, 0.0, 1.0), "form": "published"}
    wall, lid = s.walls
    assert wall.name == "Wall0" and wall.faces == ("-x", "+x", "-y")
    assert lid.velocity == (1.0, 0.0, 0.0) and lid.faces == ("+y",)
    s = load(tmp_path, CAVITY_2D.replace('faces = ["-x", "+x", "-y"]\n', ""))
    assert s.walls[0].faces == ("-x", "+x", "-y", "+y")


def test_other_method_table_is_validated_and_kept(tmp_path):
    s = load(tmp_path, DAMBREAK + "\n[fluid.confinement]\nepsilon = 0.5\n")
    assert s.fluid.vorticity == "none"
    assert s.fluid.method_tables == {"confinement": {"epsilon": 0.5, "threshold": 1e-6, "conserve_momentum": True}}
    expect_error(tmp_path, DAMBREAK + "\n[fluid.confinement]\nepsilom = 0.5\n", "fluid.confinement.epsilom",
                 "did you mean 'epsilon'?")


def test_open_container_face(tmp_path):
    """A container without a +y face does not bound the fluid above it."""
    text = edit(DAMBREAK, "max = [2, 3, 0.75]", 'max = [2, 1, 0.75]\nfaces = ["-x", "+x", "-y", "-z", "+z"]')
    s = load(tmp_path, text)
    lo, hi = wall_inner_box(s.walls[0], 3)
    assert hi[1] == float("inf") and lo[1] == 0.0
    expect_error(tmp_path, edit(DAMBREAK, "max = [2, 3, 0.75]", "max = [2, 1, 0.75]"), "fluid_blocks[0]",
                 "overlaps wall 'Box'")


def test_overrides(tmp_path):
    overrides = ["fluid.viscosity=0.02", "simulation.gravity=[0,0,0]", "solver.name=wcsph",
                 "fluid_blocks.0.velocity=[1,0,0]", "walls[0].velocity=[0.5, 0, 0]",
                 "fluid.micropolar.transfer_coefficient=0.05", "output.format=\"usda\"", "simulation.fps = 60"]
    s = load(tmp_path, DAMBREAK, overrides)
    assert s.fluid.viscosity == 0.02 and s.simulation.gravity == (0.0, 0.0, 0.0)
    assert s.solver.name == "wcsph" and s.solver.options["exponent"] == 7.0
    assert s.fluid_blocks[0].velocity == (1.0, 0.0, 0.0) and s.walls[0].velocity == (0.5, 0.0, 0.0)
    assert s.fluid.method_tables["micropolar"]["transfer_coefficient"] == 0.05
    assert s.output.format == "usda" and s.simulation.fps == 60.0
    assert s.data["fluid_blocks"][0]["velocity"] == [1, 0, 0]


def test_override_dict_and_no_mutation(tmp_path):
    data = tomllib.loads(DAMBREAK)
    overrides = {"simulation.gravity": [0, -9.81, 0], "simulation.gravity.1": -1.0, "walls.0.name": "Tank"}
    out = apply_overrides(data, overrides, "x.toml")
    assert "gravity" not in data["simulation"] and data["walls"][0]["name"] == "Box"
    s = parse_scene(out, "x.toml")
    assert s.simulation.gravity == (0.0, -1.0, 0.0) and s.walls[0].name == "Tank"


def test_to_dict_round_trip(tmp_path):
    s = load(tmp_path, CAVITY_2D)
    d = s.to_dict()
    assert d["solver"]["name"] == "dfsph" and d["fluid"]["micropolar"]["initial_angular_velocity"] == [0.0, 0.0, 1.0]
    assert d["domain"]["periodic"] == []
    again = parse_scene(d, "round.toml")
    assert again.to_dict() == d


def test_scene_reference_covers_every_table():
    ref = scene_reference()
    for word in ("## `[simulation]`", "`particle_radius`", "`[[walls]]`", "`[solver]` name = \"wcsph\"",
                 "`speed_of_sound`", "`[fluid.micropolar]`", "`transfer_coefficient`", "`max_density_error_abort`"):
        assert word in ref, word


def test_unknown_viscosity_operator(tmp_path):
    text = edit(DAMBREAK, "viscosity = 0.01", 'viscosity = 0.01\nviscosity_operator = "consistant"')
    expect_error(tmp_path, text, "fluid.viscosity_operator", "got 'consistant' (did you mean 'consistent'?)")
