"""Malformed and hostile input, table-driven: scene text, command-line flags, paths and meshes.

Every case runs `warpsph.cli.main` in-process and must end with exit status 2, exactly one line on
stderr (`warpsph: error: <file>: <key>: <reason>`) naming the file (or flag) and the key, no traceback,
and no file left behind in the run's folder.
"""
import os
import subprocess
import textwrap
from pathlib import Path

import pytest

from warpsph.cli import main

GOOD = (Path(__file__).parent / "data" / "tiny_2d.toml").read_text().replace("end_time = 0.1", "end_time = 0.05")

GOOD_3D = textwrap.dedent("""
    [simulation]
    dimension = 3
    particle_radius = 0.02
    end_time = 0.05

    [fluid]

    [[fluid_blocks]]
    min = [0.0, 0.0, 0.0]
    max = [0.2, 0.2, 0.2]

    [[walls]]
    name = "Tank"
    min = [0.0, 0.0, 0.0]
    max = [0.6, 0.4, 0.4]

    [[obstacles]]
    name = "Rock"
    mesh = "rock.obj"
    translate = [0.4, 0.1, 0.2]
""")

TETRA = "v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nv 0 0 0.1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"


def edit(text, old, new):
    assert old in text, old
    return text.replace(old, new, 1)


def scene(old, new, base=GOOD):
    return {"s.toml": edit(base, old, new)}


def mesh(obj, name="rock.obj"):
    return {"s.toml": GOOD_3D if name == "rock.obj" else edit(GOOD_3D, "rock.obj", name), name: obj}


def obstacle(old, new):
    return {"s.toml": edit(GOOD_3D, old, new), "rock.obj": TETRA}


# name: (files, extra argv after `run s.toml -q -o out.usdc`, words the one line must contain)
CASES = {
    # --- scene text: TOML and types
    "toml_syntax": ({"s.toml": "[simulation\n"}, [], ["s.toml", "invalid TOML"]),
    "toml_duplicate_key": (scene("dimension = 2", "dimension = 2\ndimension = 3"), [], ["s.toml", "invalid TOML"]),
    "not_utf8": ({"s.toml": GOOD.encode() + b"# \xff\xfe\n"}, [], ["s.toml", "UTF-8"]),
    "empty_file": ({"s.toml": ""}, [], ["s.toml", "simulation", "missing"]),
    "unknown_section": ({"s.toml": GOOD + "\n[physics]\nx = 1\n"}, [], ["s.toml", "physics", "unknown key"]),
    "simulation_not_table": ({"s.toml": "simulation = 3\n"}, [], ["s.toml", "simulation", "table"]),
    "dimension_4": (scene("dimension = 2", "dimension = 4"), [], ["s.toml", "simulation.dimension"]),
    "dimension_string": (scene("dimension = 2", 'dimension = "2"'), [], ["s.toml", "simulation.dimension"]),
    "dimension_float": (scene("dimension = 2", "dimension = 2.5"), [], ["s.toml", "simulation.dimension"]),
    # --- particle radius: sign, non-finite, denormal, oversized
    "radius_negative": (scene("particle_radius = 0.02", "particle_radius = -0.02"), [], ["s.toml", "simulation.particle_radius"]),
    "radius_zero": (scene("particle_radius = 0.02", "particle_radius = 0.0"), [], ["s.toml", "simulation.particle_radius"]),
    "radius_nan": (scene("particle_radius = 0.02", "particle_radius = nan"), [], ["s.toml", "simulation.particle_radius", "finite"]),
    "radius_inf": (scene("particle_radius = 0.02", "particle_radius = inf"), [], ["s.toml", "simulation.particle_radius", "finite"]),
    "radius_denormal": (scene("particle_radius = 0.02", "particle_radius = 5e-324"), [], ["s.toml", "simulation.particle_radius"]),
    "radius_1e-300": (scene("particle_radius = 0.02", "particle_radius = 1e-300"), [], ["s.toml", "simulation.particle_radius"]),
    "radius_oversized": (scene("particle_radius = 0.02", "particle_radius = 2.1e-6"), [], ["s.toml", "simulation.particle_radius", "particles", "memory"]),
    "radius_string": (scene("particle_radius = 0.02", 'particle_radius = "small"'), [], ["s.toml", "simulation.particle_radius"]),
    "radius_bool": (scene("particle_radius = 0.02", "particle_radius = true"), [], ["s.toml", "simulation.particle_radius"]),
    # --- other simulation values
    "end_time_zero": (scene("end_time = 0.05", "end_time = 0"), [], ["s.toml", "simulation.end_time"]),
    "end_time_nan": (scene("end_time = 0.05", "end_time = nan"), [], ["s.toml", "simulation.end_time"]),
    "fps_huge": (scene("fps = 20", "fps = 1e9"), [], ["s.toml", "simulation.fps"]),
    "cfl_above_one": (scene("fps = 20", "fps = 20\ncfl = 2.0"), [], ["s.toml", "simulation.cfl"]),
    "dt_max_below_dt_min": (scene("fps = 20", "fps = 20\ndt_min = 0.01\ndt_max = 0.001"), [], ["s.toml", "simulation.dt_max"]),
    "reorder_negative": (scene("fps = 20", "fps = 20\nreorder_interval = -1"), [], ["s.toml", "simulation.reorder_interval"]),
    "gravity_four": (scene("fps = 20", "fps = 20\ngravity = [0, -9.81, 0, 1]"), [], ["s.toml", "simulation.gravity"]),
    "gravity_text": (scene("fps = 20", 'fps = 20\ngravity = ["down", 0]'), [], ["s.toml", "simulation.gravity"]),
    # --- fluid
    "fluid_missing": ({"s.toml": GOOD.replace("[fluid]\nviscosity = 0.001\n", "")}, [], ["s.toml", "fluid", "missing"]),
    "fluid_named_walls": (scene("viscosity = 0.001", 'viscosity = 0.001\nname = "Walls"'), [], ["s.toml", "fluid.name", "reserved"]),
    "fluid_named_boundary": (scene("viscosity = 0.001", 'viscosity = 0.001\nname = "Boundary"'), [], ["s.toml", "fluid.name", "reserved"]),
    "fluid_named_obstacles": (scene("viscosity = 0.001", 'viscosity = 0.001\nname = "Obstacles"'), [], ["s.toml", "fluid.name", "reserved"]),
    "fluid_name_not_identifier": (scene("viscosity = 0.001", 'viscosity = 0.001\nname = "my fluid"'), [], ["s.toml", "fluid.name"]),
    "rest_density_zero": (scene("viscosity = 0.001", "viscosity = 0.001\nrest_density = 0"), [], ["s.toml", "fluid.rest_density"]),
    "viscosity_negative": (scene("viscosity = 0.001", "viscosity = -1.0"), [], ["s.toml", "fluid.viscosity"]),
    "vorticity_unknown": (scene("viscosity = 0.001", 'viscosity = 0.001\nvorticity = "magic"'), [], ["s.toml", "fluid.vorticity"]),
    # --- fluid blocks
    "blocks_missing": ({"s.toml": GOOD.split("[[fluid_blocks]]")[0] + GOOD.split("max = [0.2, 0.2]")[1]}, [], ["s.toml", "fluid_blocks"]),
    "blocks_empty_array": ({"s.toml": "fluid_blocks = []\n" + GOOD.replace("[[fluid_blocks]]\nmin = [0.0, 0.0]\nmax = [0.2, 0.2]\n", "")},
                           [], ["s.toml", "fluid_blocks"]),
    "block_min_missing": (scene("min = [0.0, 0.0]\nmax = [0.2, 0.2]", "max = [0.2, 0.2]"), [], ["s.toml", "fluid_blocks[0].min", "missing"]),
    "block_max_below_min": (scene("max = [0.2, 0.2]", "max = [-0.2, 0.2]"), [], ["s.toml", "fluid_blocks[0].max"]),
    "block_empty": (scene("max = [0.2, 0.2]", "max = [0.01, 0.2]"), [], ["s.toml", "fluid_blocks[0]", "empty"]),
    "block_velocity_nan": (scene("max = [0.2, 0.2]", "max = [0.2, 0.2]\nvelocity = [nan, 0]"), [], ["s.toml", "fluid_blocks[0].velocity"]),
    "blocks_overlap": (scene("max = [0.2, 0.2]", "max = [0.2, 0.2]\n\n[[fluid_blocks]]\nmin = [0.1, 0.1]\nmax = [0.3, 0.3]"), [],
                       ["s.toml", "fluid_blocks[1]", "fluid_blocks[0]", "overlaps"]),
    "block_through_container": (scene("max = [0.2, 0.2]", "max = [0.6, 0.2]"), [], ["s.toml", "fluid_blocks[0]", "Tank"]),
    # --- walls
    "wall_face_unknown": (scene('name = "Tank"', 'name = "Tank"\nfaces = ["+w"]'), [], ["s.toml", "walls[0].faces"]),
    "wall_face_duplicate": (scene('name = "Tank"', 'name = "Tank"\nfaces = ["-y", "-y"]'), [], ["s.toml", "walls[0].faces", "duplicate"]),
    "wall_faces_empty": (scene('name = "Tank"', 'name = "Tank"\nfaces = []'), [], ["s.toml", "walls[0].faces"]),
    "wall_layers_zero": (scene('name = "Tank"', 'name = "Tank"\nlayers = 0'), [], ["s.toml", "walls[0].layers"]),
    "wall_layers_99": (scene('name = "Tank"', 'name = "Tank"\nlayers = 99'), [], ["s.toml", "walls[0].layers"]),
    "wall_shape_sphere": (scene('name = "Tank"', 'name = "Tank"\nshape = "sphere"'), [], ["s.toml", "walls[0].shape"]),
    "wall_slip_unknown": (scene('name = "Tank"', 'name = "Tank"\nslip = "sticky"'), [], ["s.toml", "walls[0].slip"]),
    "wall_name_duplicate": ({"s.toml": GOOD + '\n[[walls]]\nname = "Tank"\nmin = [0.0, 0.0]\nmax = [0.4, 0.4]\n'}, [],
                            ["s.toml", "walls[1].name", "duplicate"]),
    # --- domain, solver, output
    "domain_min_only": ({"s.toml": GOOD + "\n[domain]\nmin = [0, 0]\n"}, [], ["s.toml", "domain.max"]),
    "periodic_without_domain": ({"s.toml": GOOD + '\n[domain]\nperiodic = ["x"]\n'}, [], ["s.toml", "domain.periodic"]),
    "solver_unknown": ({"s.toml": GOOD + '\n[solver]\nname = "sph9000"\n'}, [], ["s.toml", "solver.name"]),
    "solver_unknown_option": ({"s.toml": GOOD + "\n[solver]\nwarp_speed = 9\n"}, [], ["s.toml", "solver.warp_speed"]),
    "output_format_usdz": ({"s.toml": GOOD + '\n[output]\nformat = "usdz"\n'}, [], ["s.toml", "output.format"]),
    "output_diagnostics_text": ({"s.toml": GOOD + '\n[output]\ndiagnostics = "yes"\n'}, [], ["s.toml", "output.diagnostics"]),
    "output_formats_unknown": ({"s.toml": GOOD + '\n[output]\nformats = ["usd", "obj"]\n'}, [], ["s.toml", "output.formats", "'obj'"]),
    "output_formats_without_usd": ({"s.toml": GOOD + '\n[output]\nformats = ["vtp"]\n'}, [], ["s.toml", "output.formats", "usd"]),
    "output_primvar_unknown": ({"s.toml": GOOD + '\n[output]\nprimvars = ["density", "temperature"]\n'}, [],
                               ["s.toml", "output.primvars", "'temperature'", "velocity", "vorticityMagnitude"]),
    "output_primvar_of_another_method": ({"s.toml": GOOD + '\n[output]\nprimvars = ["angularVelocity"]\n'}, [],
                                         ["s.toml", "output.primvars", "'angularVelocity'"]),
    "output_primvars_all_and_more": ({"s.toml": GOOD + '\n[output]\nprimvars = ["all", "density"]\n'}, [], ["s.toml", "output.primvars", "all"]),
    "output_color_by_unexported": ({"s.toml": GOOD + '\n[output]\ncolor_by = "speed"\nprimvars = ["density"]\n'}, [],
                                   ["s.toml", "output.primvars", "velocity"]),
    "output_precision_double": ({"s.toml": GOOD + '\n[output]\nprecision = "double"\n'}, [], ["s.toml", "output.precision", "half"]),
    "format_unknown": ({}, ["--format", "usd,obj"], ["--format", "obj"]),
    "format_without_usd": ({}, ["--format", "vtp"], ["--format", "usd"]),
    "format_repeated": ({}, ["--format", "usd,vtp,vtp"], ["--format", "repeated"]),
    "resume_missing_with_frames": ({}, ["--format", "usd,vtp", "--resume", "{dir}/nope.npz"], ["nope.npz", "checkpoint"]),
    "frames_folder_is_a_file_overwrite": ({"out.frames": "x"}, ["--format", "usd,vtp", "--overwrite"], ["out.frames", "file"]),
    # --- meshes and obstacles (3D)
    "obstacle_in_2d": ({"s.toml": GOOD + '\n[[obstacles]]\nprimitive = "box"\nsize = [0.1, 0.1, 0.1]\n'}, [], ["s.toml", "obstacles"]),
    "mesh_missing_file": ({"s.toml": GOOD_3D}, [], ["s.toml", "obstacles[0].mesh", "no such file"]),
    "mesh_unsupported_suffix": (mesh(TETRA, "rock.txt"), [], ["s.toml", "obstacles[0].mesh", "unsupported"]),
    "mesh_garbage": (mesh("this is not a mesh\n\x00\x01"), [], ["s.toml", "obstacles[0].mesh"]),
    "mesh_empty_file": (mesh(""), [], ["s.toml", "obstacles[0].mesh"]),
    "mesh_no_faces": (mesh("v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\n"), [], ["s.toml", "obstacles[0].mesh", "no triangles"]),
    "mesh_degenerate": (mesh("v 0 0 0\nv 0.1 0 0\nv 0.2 0 0\nf 1 2 3\n"), [], ["s.toml", "obstacles[0].mesh"]),
    "mesh_binary_junk_stl": (mesh(os.urandom(64).hex(), "rock.stl"), [], ["s.toml", "obstacles[0].mesh"]),
    "mesh_scaled_1e4": (obstacle('mesh = "rock.obj"', 'mesh = "rock.obj"\nscale = 1e4'), [], ["s.toml", "obstacles[0]", "particle_radius", "memory"]),
    "mesh_scale_zero": (obstacle('mesh = "rock.obj"', 'mesh = "rock.obj"\nscale = 0'), [], ["s.toml", "obstacles[0].scale"]),
    "mesh_scale_negative": (obstacle('mesh = "rock.obj"', 'mesh = "rock.obj"\nscale = [1, -1, 1]'), [], ["s.toml", "obstacles[0].scale"]),
    "mesh_and_primitive": (obstacle('mesh = "rock.obj"', 'mesh = "rock.obj"\nprimitive = "box"'), [], ["s.toml", "obstacles[0]", "exactly one"]),
    "primitive_unknown": (obstacle('mesh = "rock.obj"', 'primitive = "blob"'), [], ["s.toml", "obstacles[0].primitive"]),
    "sphere_without_radius": (obstacle('mesh = "rock.obj"', 'primitive = "sphere"'), [], ["s.toml", "obstacles[0].radius", "missing"]),
    "rotate_axis_zero": (obstacle('mesh = "rock.obj"', 'mesh = "rock.obj"\nrotate_axis = [0, 0, 0]\nrotate_angle = 30'), [],
                         ["s.toml", "obstacles[0].rotate_axis"]),
    "obstacle_spacing_tiny": (obstacle('mesh = "rock.obj"', 'mesh = "rock.obj"\nspacing = 1e-6'), [], ["s.toml", "obstacles[0].spacing"]),
    "obstacle_name_walls_clash": (obstacle('name = "Rock"', 'name = "Tank"'), [], ["s.toml", "obstacles[0].name", "duplicate"]),
    "one_keyframe": (obstacle('mesh = "rock.obj"', 'mesh = "rock.obj"\n[[obstacles.keyframes]]\ntime = 0.0'), [],
                     ["s.toml", "obstacles[0].keyframes"]),
    # --- command-line flags
    "set_without_equals": ({}, ["--set", "nokeyvalue"], ["--set", "nokeyvalue"]),
    "set_bad_key_path": ({}, ["--set", "simulation..fps=3"], ["--set", "simulation..fps"]),
    "set_index_out_of_range": ({}, ["--set", "walls.5.layers=2"], ["s.toml", "walls", "out of range"]),
    "set_unknown_key": ({}, ["--set", "simulation.radius=0.01"], ["s.toml", "simulation.radius"]),
    "set_reserved_fluid_name": ({}, ["--set", "fluid.name=Walls"], ["s.toml", "fluid.name", "reserved"]),
    "set_radius_oversized": ({}, ["--set", "simulation.particle_radius=3e-6"], ["s.toml", "simulation.particle_radius", "memory"]),
    "fps_zero": ({}, ["--fps", "0"], ["--fps"]),
    "fps_nan": ({}, ["--fps", "nan"], ["--fps", "nan"]),
    "end_time_inf": ({}, ["--end-time", "inf"], ["--end-time", "inf"]),
    "end_time_text": ({}, ["--end-time", "soon"], ["--end-time", "soon"]),
    "device_gpu": ({}, ["--device", "gpu"], ["--device", "gpu"]),
    "device_cuda99": ({}, ["--device", "cuda:99"], ["--device", "cuda:99"]),
    "graph_maybe": ({}, ["--graph", "maybe"], ["--graph", "maybe"]),
    "unknown_flag": ({}, ["--bogus"], ["--bogus"]),
    # --- paths
    "output_suffix": ({}, ["--output", "{dir}/out.txt"], ["--output", "out.txt"]),
    "output_empty": ({}, ["--output", ""], ["--output", "empty"]),
    "output_is_directory": ({"adir/keep": ""}, ["--output", "{dir}/adir"], ["--output", "adir"]),
    "output_under_a_file": ({"afile": "x"}, ["--output", "{dir}/afile/x.usdc"], ["--output", "afile/x.usdc", "afile is a file"]),
    "output_deep_under_a_file": ({"afile": "x"}, ["--output", "{dir}/afile/b/c/x.usda"], ["--output", "afile is a file"]),
    "csv_is_directory_overwrite": ({"out.diagnostics.csv/keep": ""}, ["--overwrite"], ["out.diagnostics.csv", "--output", "directory"]),
    "scene_is_directory": ({"s.toml/keep": ""}, [], ["s.toml"]),
    "scene_missing": ({"s.toml": None}, [], ["s.toml", "not found"]),
}


cli = main  # main(argv) returns the exit status, argparse's usage errors (2) and --help (0) included


def listing(folder):
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def test_the_table_has_at_least_60_cases():
    assert len(CASES) >= 60


@pytest.mark.parametrize("name", sorted(CASES))
def test_hostile_input(name, tmp_path, monkeypatch, capsys):
    files, extra, words = CASES[name]
    files = {**({} if any(k.startswith("s.toml/") for k in files) else {"s.toml": GOOD}), **files}
    monkeypatch.chdir(tmp_path)
    for rel, content in files.items():
        p = tmp_path / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        if content is None:
            continue
        (p.write_bytes if isinstance(content, bytes) else p.write_text)(content)
    argv = ["run", str(tmp_path / "s.toml"), "-q"]
    extra = [a.replace("{dir}", str(tmp_path)) for a in extra]
    if "--output" not in extra:
        argv += ["--output", str(tmp_path / "out.usdc")]
    before = listing(tmp_path)
    status = cli(argv + extra)
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert status == 2, err
    assert len(lines) == 1, lines
    assert lines[0].startswith("warpsph: error: ") and "Traceback" not in err
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert listing(tmp_path) == before, "a file was left behind"


@pytest.fixture
def read_only_dir(tmp_path):
    """A folder nobody may create files in: chmod 0555, or, as root (who writes anyway), a read-only
    tmpfs mounted there; skipped where neither works."""
    folder = tmp_path / "ro"
    folder.mkdir()
    if os.geteuid() != 0:
        folder.chmod(0o555)
        yield folder
        folder.chmod(0o755)
        return
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(folder)], capture_output=True).returncode != 0:
        pytest.skip("running as root (chmod does not stop root) and cannot mount a read-only tmpfs")
    try:
        yield folder
    finally:
        subprocess.run(["umount", str(folder)], check=True)


@pytest.mark.parametrize("suffix", [".usdc", ".usda"])
def test_output_in_a_read_only_folder(suffix, read_only_dir, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "s.toml").write_text(GOOD)
    before = listing(tmp_path)
    out = read_only_dir / f"x{suffix}"
    assert cli(["run", "s.toml", "-q", "--output", str(out)]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"warpsph: error: {out}: --output: cannot create the file"), lines
    assert listing(tmp_path) == before


def test_info_prints_the_estimate_and_refuses_an_oversized_scene(tmp_path, capsys):
    """`info` prints the size estimate before the counts; an oversized radius is the same one-line error as `run`."""
    (tmp_path / "s.toml").write_text(GOOD)
    assert cli(["info", str(tmp_path / "s.toml")]) == 0
    assert "estimate: about 25 fluid and " in capsys.readouterr().out
    assert cli(["info", str(tmp_path / "s.toml"), "--set", "simulation.particle_radius=3e-6"]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and "s.toml: simulation.particle_radius: particle_radius = 3e-06 m gives about" in lines[0], lines


def test_estimate_bounds_the_built_counts():
    """The estimate (no particle built) is an upper bound of the counts the builder makes, and not far above."""
    from pathlib import Path

    from warpsph import load_scene
    from warpsph.model import ModelBuilder

    root = Path(__file__).resolve().parents[1] / "scenes"
    for name in ("hydrostatic_2d", "dam_break", "obstacle"):
        builder = ModelBuilder(load_scene(root / f"{name}.toml", overrides=["simulation.particle_radius=0.04"]))
        est = builder.estimate()
        fluid, boundary = len(builder.fluid_positions()[0]), len(builder.boundary_particles()[0])
        assert fluid <= est.fluid <= 1.5 * fluid + 10, name
        assert boundary <= est.boundary <= 2.5 * boundary + 100, name


def test_box_wall_sampler_does_not_fill_the_volume():
    """A 1 m container at spacing 4 mm (15.6 M lattice points inside, 0.38 M on the shell): the sampler's
    peak memory is a few times its result, not the volume (it took 6.7 GB for such a box before)."""
    import tracemalloc

    from warpsph.boundary.lattice import box_wall_particles

    tracemalloc.start()
    p = box_wall_particles((0, 0, 0), (1, 1, 1), spacing=0.004, layers=1, inside=True, faces=("-x", "+x", "-y", "+y", "-z", "+z"),
                           dimension=3)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert len(p) == 6 * 250 * 250 + 12 * 250 + 8
    assert peak < 12 * p.nbytes, peak


def test_no_native_warning_before_the_error(tmp_path):
    """Through a real process (where Warp's native CUDA-driver notice would land on stderr first): the
    error is the only line."""
    import sys

    (tmp_path / "s.toml").write_text(edit(GOOD, "fluid]\n", 'fluid]\nname = "Walls"\n'))
    proc = subprocess.run([sys.executable, "-m", "warpsph", "run", "s.toml", "-q", "--device", "cpu"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.splitlines() == ["warpsph: error: s.toml: fluid.name: 'Walls' is reserved for /World/Walls in the USD "
                                        "output (reserved: Walls, Boundary, Obstacles)"]
