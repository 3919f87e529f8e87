"""Surface meshes (`warpsph surface`, warpsph/io/surface.py) and the materials of the USD output."""
import numpy as np
import pytest
import trimesh
from pxr import Sdf, Usd, UsdGeom, UsdShade

from warpsph.cli import main
from warpsph.io.surface import mesh_volume, particle_volume, read_surface, reconstruct

R = 0.01  # particle radius [m]


@pytest.mark.parametrize("n", [6, 10])
def test_default_parameters_give_a_watertight_mesh_within_10_percent(lattice_block, n):
    """A resting block (n^3 particles on the 2r lattice): the defaults give a closed mesh whose volume is
    within 10 % of N (2r)^3; normals point outwards."""
    pos = lattice_block(n)
    m = reconstruct(pos, np.zeros_like(pos), R)
    tm = trimesh.Trimesh(m.vertices, m.triangles, process=False)
    assert tm.is_watertight
    ratio = tm.volume / particle_volume(len(pos), R)
    assert 0.9 < ratio < 1.1, ratio
    assert mesh_volume(m) == pytest.approx(tm.volume, rel=1e-4)  # positive: outward orientation
    centre = pos.mean(axis=0)
    outward = np.einsum("ij,ij->i", m.normals, m.vertices - centre)
    assert (outward > 0).mean() > 0.99
    assert len(m.normals) == len(m.vertices) and np.allclose(np.linalg.norm(m.normals, axis=1), 1, atol=1e-3)


def test_particles_that_are_not_finite_are_left_out(lattice_block):
    """A blown-up frame's NaN or inf particles (pysplashsurf panics on them) are left out of the mesh."""
    pos = lattice_block(6)
    clean = reconstruct(pos, None, R)
    bad = np.concatenate([pos, [[np.nan, 0, 0], [0, np.inf, 0]]])
    vel = np.zeros_like(bad)
    vel[-3] = np.nan
    m = reconstruct(bad, vel, R)
    kept = reconstruct(pos[:-1], None, R)
    assert len(m.triangles) == len(kept.triangles) and len(clean.triangles) > 0
    np.testing.assert_allclose(np.sort(m.vertices, axis=0), np.sort(kept.vertices, axis=0), atol=1e-6)


def test_velocities_are_interpolated_from_the_particles(lattice_block):
    pos = lattice_block(6)
    vel = np.tile([0.5, -0.25, 0.0], (len(pos), 1))
    m = reconstruct(pos, vel, R)
    np.testing.assert_allclose(m.velocities.mean(axis=0), [0.5, -0.25, 0.0], atol=0.02)
    assert np.all(np.abs(m.velocities[:, 0] - 0.5) < 0.1)


def test_surface_command_writes_a_time_sampled_mesh_layer(lattice_block, write_particles, tmp_path, capsys):
    pos = lattice_block(6, origin=(0.02, 0.0, 0.02))
    frames = [(pos + [0.01 * k, 0, 0], np.tile([0.24, 0, 0], (len(pos), 1))) for k in range(3)]
    frames.append((np.zeros((0, 3)), np.zeros((0, 3))))  # every particle gone: an empty mesh
    run = write_particles(tmp_path / "run.usdc", frames)
    assert main(["surface", str(run), "--quiet"]) == 0
    out = tmp_path / "run.surface.usdc"
    layer = Sdf.Layer.FindOrOpen(str(out))
    assert list(layer.subLayerPaths) == ["run.usdc"]  # relative: the pair can be moved together

    stage = Usd.Stage.Open(str(out))
    assert stage.GetPrimAtPath("/World/Fluid") and stage.GetPrimAtPath("/World/Walls/Tank")
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/FluidSurface"))
    assert list(mesh.GetPointsAttr().GetTimeSamples()) == [0, 1, 2, 3]
    assert stage.GetTimeCodesPerSecond() == 24 and stage.GetEndTimeCode() == 3
    for t in range(3):
        pts = np.array(mesh.GetPointsAttr().Get(t))
        counts = np.array(mesh.GetFaceVertexCountsAttr().Get(t))
        idx = np.array(mesh.GetFaceVertexIndicesAttr().Get(t)).reshape(-1, 3)
        assert len(pts) > 100 and np.all(counts == 3) and len(idx) == len(counts)
        assert len(mesh.GetNormalsAttr().Get(t)) == len(pts) and mesh.GetNormalsInterpolation() == UsdGeom.Tokens.vertex
        vel = np.array(mesh.GetVelocitiesAttr().Get(t))
        assert vel.shape == pts.shape and abs(vel[:, 0].mean() - 0.24) < 0.02
        tm = trimesh.Trimesh(pts, idx, process=False)
        assert tm.is_watertight and abs(tm.volume / particle_volume(len(pos), R) - 1) < 0.1
        np.testing.assert_allclose(pts.mean(axis=0)[0], pos[:, 0].mean() + 0.01 * t, atol=1e-3)  # follows the frame
        ext = np.array(mesh.GetExtentAttr().Get(t))
        np.testing.assert_allclose(ext, [pts.min(0), pts.max(0)], atol=1e-6)
    assert len(mesh.GetPointsAttr().Get(3)) == 0 and len(mesh.GetFaceVertexCountsAttr().Get(3)) == 0
    bound = UsdShade.MaterialBindingAPI(mesh.GetPrim()).ComputeBoundMaterial()[0]
    assert bound.GetPath() == Sdf.Path("/World/Looks/Water")

    # the particle file still opens alone, without the surface
    alone = Usd.Stage.Open(str(run))
    assert alone.GetPrimAtPath("/World/Fluid") and not alone.GetPrimAtPath("/World/FluidSurface")

    # a second run keeps the first file and takes the next free name; --frames picks frame numbers
    before = out.read_bytes()
    assert main(["surface", str(run), "--quiet", "--frames", "1:2", "--resolution", "0.75"]) == 0
    assert out.read_bytes() == before
    v, t = read_surface(tmp_path / "run.surface.1.usdc", 1)
    stage2 = Usd.Stage.Open(str(tmp_path / "run.surface.1.usdc"))
    second = UsdGeom.Mesh(stage2.GetPrimAtPath("/World/FluidSurface"))
    assert list(second.GetPointsAttr().GetTimeSamples()) == [1, 2]
    assert 0 < len(t) < len(mesh.GetFaceVertexCountsAttr().Get(1))  # a coarser grid: fewer triangles
    assert Sdf.Layer.FindOrOpen(str(tmp_path / "run.surface.1.usdc")).customLayerData["warpsph:surface"]["cube_size"] == 0.75
    assert not [p for p in tmp_path.iterdir() if ".tmp-" in p.name]  # no private file left


def test_surface_command_summary(lattice_block, write_particles, tmp_path, capsys):
    run = write_particles(tmp_path / "run.usdc", [(lattice_block(6), np.zeros((216, 3)))] * 2, walls=False)
    assert main(["surface", str(run), "-o", str(tmp_path / "s.usda")]) == 0
    out = capsys.readouterr()
    assert "warpsph: surface: 2 frames in" in out.out and "s per frame" in out.out and "volume / N (2r)^3 0.9" in out.out
    assert "2/2" in out.err  # the progress bar
    assert (tmp_path / "s.usda").read_text().startswith("#usda")


@pytest.mark.parametrize("argv, message", [
    (["--frames", "7:9"], "--frames: no frame in '7:9' (the file has frames 0 to 1)"),
    (["--frames", "a:b"], "--frames: expected A:B or N (frame numbers), got 'a:b'"),
    (["-o", "{run}"], "--output: is the particle file itself"),
    (["-o", "{tmp}/out.obj"], "--output: the output must end in .usdc, .usda or .usd"),
])
def test_surface_command_errors(lattice_block, write_particles, tmp_path, capsys, argv, message):
    run = write_particles(tmp_path / "run.usdc", [(lattice_block(3), np.zeros((27, 3)))] * 2, walls=False)
    argv = [a.format(run=run, tmp=tmp_path) for a in argv]
    assert main(["surface", str(run), "-q", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("warpsph: error: ") and err.count("\n") == 1 and message in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.usdc"]


def test_surface_command_refuses_2d_runs_and_other_files(lattice_block, write_particles, tmp_path, capsys):
    pos = lattice_block(3) * [1, 1, 0]
    run2d = write_particles(tmp_path / "flat.usdc", [(pos, np.zeros_like(pos))], dimension=2, walls=False)
    assert main(["surface", str(run2d), "-q"]) == 2
    assert "warpsph:dimension: surface meshes need a 3D run" in capsys.readouterr().err
    assert not (tmp_path / "flat.surface.usdc").exists()
    assert main(["surface", str(tmp_path / "missing.usdc"), "-q"]) == 2
    assert "missing.usdc: input: no such file" in capsys.readouterr().err
    (tmp_path / "notes.usda").write_text("#usda 1.0\n")
    assert main(["surface", str(tmp_path / "notes.usda"), "-q"]) == 2
    assert "/World: no particle Points prim" in capsys.readouterr().err


def _shader_inputs(material):
    shader = UsdShade.Shader(material.GetSurfaceOutput().GetConnectedSources()[0][0].source.GetPrim())
    assert shader.GetIdAttr().Get() == "UsdPreviewSurface"
    return {i.GetBaseName(): i.Get() for i in shader.GetInputs()}


def test_particle_file_binds_preview_surface_materials(lattice_block, write_particles, tmp_path):
    pos = lattice_block(3)
    run = write_particles(tmp_path / "run.usdc", [(pos, np.tile([0, 1.0, 0], (27, 1)))] * 2)
    stage = Usd.Stage.Open(str(run))

    def bound(path):
        return UsdShade.MaterialBindingAPI(stage.GetPrimAtPath(path)).ComputeBoundMaterial()[0]

    water = _shader_inputs(bound("/World/Fluid"))
    assert water["ior"] == pytest.approx(1.33) and water["opacity"] < 0.5
    assert water["diffuseColor"][2] > water["diffuseColor"][0]  # tinted blue
    assert bound("/World/Walls/Tank").GetPath() == Sdf.Path("/World/Looks/Glass")  # a container
    assert bound("/World/Walls/Post").GetPath() == Sdf.Path("/World/Looks/Matte")  # a solid
    assert _shader_inputs(bound("/World/Walls/Post"))["opacity"] == 1.0
    fluid = UsdGeom.Points(stage.GetPrimAtPath("/World/Fluid"))
    assert fluid.GetDisplayColorAttr().GetNumTimeSamples() == 0  # color_by = "none": one colour


@pytest.mark.parametrize("color_by", ["speed", "vorticityMagnitude"])
def test_display_color_by_a_primvar(lattice_block, write_particles, tmp_path, color_by):
    pos = lattice_block(3)
    speeds = np.linspace(0, 1, 27)
    vel = np.zeros((27, 3))
    vel[:, 1] = speeds
    run = write_particles(tmp_path / "run.usdc", [(pos, vel)] * 2, color_by=color_by)
    stage = Usd.Stage.Open(str(run))
    fluid = UsdGeom.Points(stage.GetPrimAtPath("/World/Fluid"))
    pv = UsdGeom.PrimvarsAPI(fluid).GetPrimvar("displayColor")
    assert pv.GetInterpolation() == UsdGeom.Tokens.vertex and list(pv.GetAttr().GetTimeSamples()) == [0, 1]
    c = np.array(pv.GetAttr().Get(1))
    assert c.shape == (27, 3)
    # blue at 0, red at the top of the range (both maps run 0 -> max over the particles here)
    np.testing.assert_allclose(c[0], [0.1, 0.25, 0.9], atol=1e-6)
    np.testing.assert_allclose(c[-1], [0.9, 0.15, 0.1], atol=1e-6)


BLOCK_SCENE = """# a resting block
[simulation]
dimension = 3
particle_radius = 0.01
end_time = 0.025
fps = 40

[fluid]
rest_density = 1000.0

[[fluid_blocks]]
min = [0.0, 0.0, 0.0]
max = [0.12, 0.12, 0.12]

[[walls]]
name = "Tank"
min = [0.0, 0.0, 0.0]
max = [0.12, 0.3, 0.12]
faces = ["-x", "+x", "-y", "+z", "-z"]

[output.surface]
cube_size = 0.8
"""


def test_run_records_the_scene_surface_table_and_surface_uses_it(tmp_path, capsys):
    scene = tmp_path / "block.toml"
    scene.write_text(BLOCK_SCENE)
    assert main(["run", str(scene), "-q", "-o", str(tmp_path / "block.usdc")]) == 0
    meta = Sdf.Layer.FindOrOpen(str(tmp_path / "block.usdc")).customLayerData["warpsph:surface"]
    assert meta["cube_size"] == 0.8 and meta["smoothing_length"] == 2.0 and meta["iso_threshold"] == 0.6
    assert main(["surface", str(tmp_path / "block.usdc"), "-q"]) == 0
    out = Sdf.Layer.FindOrOpen(str(tmp_path / "block.surface.usdc")).customLayerData["warpsph:surface"]
    assert out["cube_size"] == 0.8
    v, t = read_surface(tmp_path / "block.surface.usdc", 1)  # after the first steps, resting
    tm = trimesh.Trimesh(v, t, process=False)
    assert tm.is_watertight and abs(tm.volume / particle_volume(216, R) - 1) < 0.1


def test_surface_table_is_validated(tmp_path, capsys):
    scene = tmp_path / "bad.toml"
    scene.write_text(BLOCK_SCENE.replace("cube_size = 0.8", "cube_size = 0.0"))
    assert main(["info", str(scene)]) == 2
    assert "output.surface.cube_size: " in capsys.readouterr().err
    scene.write_text(BLOCK_SCENE.replace("cube_size = 0.8", "cube = 0.5"))
    assert main(["info", str(scene)]) == 2
    assert "output.surface" in capsys.readouterr().err


SETTLED_TANK = """
[simulation]
dimension = 3
particle_radius = 0.01
end_time = 0.6
fps = 5
[fluid]
viscosity = 0.01
[[fluid_blocks]]
min = [0.0, 0.0, 0.0]
max = [0.12, 0.08, 0.12]
[[walls]]
name = "Tank"
min = [0.0, 0.0, 0.0]
max = [0.12, 0.2, 0.12]
faces = ["-x", "+x", "-y", "-z", "+z"]
"""


def test_exported_walls_are_where_the_resting_fluid_stops(tmp_path):
    """Convention (docs/surfaces.md): a box wall is exported at the plane that resting fluid spheres of
    radius r touch, 1.6 r from its first boundary layer towards the fluid (0.6 r beyond the scene's plane
    for one layer in 3D), not at the scene's plane. In a settled small 3D tank (144 particles, 0.6 s): no
    fluid sphere (centre +- r) crosses an exported plane by more than 0.1 r, the wall row comes within
    0.35 r of each one (the planes are not just pushed away), and the default surface mesh, reconstructed
    during the run, crosses none of them by more than 0.05 r."""
    from warpsph.boundary.lattice import exported_wall_shift
    from warpsph.scene import load_scene
    from warpsph.simulation import Simulation

    (tmp_path / "tank.toml").write_text(SETTLED_TANK)
    sim = Simulation(load_scene(tmp_path / "tank.toml"), device="cpu")
    summary = sim.run(output=tmp_path / "tank.usdc", surface=True)
    assert summary.surface_frames == 4
    shift = exported_wall_shift(2 * R, 1, 3)
    assert shift == pytest.approx(0.596 * R, abs=0.005 * R)
    stage = Usd.Stage.Open(str(tmp_path / "tank.surface.usdc"))
    lo, hi = (np.array(v) for v in UsdGeom.Mesh(stage.GetPrimAtPath("/World/Walls/Tank")).GetExtentAttr().Get())
    np.testing.assert_allclose(lo, [-shift, -shift, -shift], atol=1e-7)
    np.testing.assert_allclose(hi[[0, 2]], [0.12 + shift, 0.12 + shift], atol=1e-7)
    pos = np.array(UsdGeom.Points(stage.GetPrimAtPath("/World/Fluid")).GetPointsAttr().Get(3), dtype=np.float64)
    speed = np.linalg.norm(np.array(UsdGeom.Points(stage.GetPrimAtPath("/World/Fluid")).GetVelocitiesAttr().Get(3)), axis=1)
    assert speed.max() < 0.05  # at rest
    mesh = np.array(UsdGeom.Mesh(stage.GetPrimAtPath("/World/FluidSurface")).GetPointsAttr().Get(3), dtype=np.float64)
    for axis, side, plane in [(0, -1, lo[0]), (0, 1, hi[0]), (1, -1, lo[1]), (2, -1, lo[2]), (2, 1, hi[2])]:
        beyond_spheres = side * (pos[:, axis] - plane) + R  # how far each sphere reaches past the plane
        assert beyond_spheres.max() <= 0.1 * R, (axis, side, beyond_spheres.max() / R)
        assert beyond_spheres.max() >= -0.35 * R, (axis, side, beyond_spheres.max() / R)
        assert (side * (mesh[:, axis] - plane)).max() <= 0.05 * R, (axis, side)


def test_obstacle_meshes_are_exported_where_the_resting_fluid_stops(tmp_path):
    """Convention (docs/surfaces.md): resting fluid centres settle at least 1.25 r from an obstacle's
    sampled surface (measured: 1.24 r min, 1.59 r median around a box), so an obstacle's mesh is exported
    moved 0.25 r towards the fluid along its mitred vertex normals: a solid box grows by 0.25 r on every
    side (its faces move exactly that far), its triangles stay the same."""
    import trimesh

    from warpsph.boundary.mesh import offset_vertices
    from warpsph.scene import parse_scene
    from warpsph.simulation import Simulation

    box = trimesh.creation.box(extents=[0.1, 0.2, 0.3])
    v = offset_vertices(box, 0.01)
    np.testing.assert_allclose(v.min(axis=0), [-0.06, -0.11, -0.16], atol=1e-12)
    np.testing.assert_allclose(v.max(axis=0), [0.06, 0.11, 0.16], atol=1e-12)
    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.1)
    assert np.allclose(np.linalg.norm(offset_vertices(ball, -0.01), axis=1), 0.09, atol=1e-4)

    r = 0.02
    data = {"simulation": {"dimension": 3, "particle_radius": r, "end_time": 0.05, "fps": 20},
            "fluid": {"viscosity": 0.01}, "fluid_blocks": [{"min": [0, 0, 0], "max": [0.4, 0.12, 0.4]}],
            "walls": [{"name": "Tank", "min": [0, 0, 0], "max": [0.4, 0.4, 0.4], "faces": ["-x", "+x", "-y", "-z", "+z"]}],
            "obstacles": [{"name": "Block", "primitive": "box", "size": [0.16, 0.08, 0.16], "translate": [0.2, 0.04, 0.2]}]}
    sim = Simulation(parse_scene(data), device="cpu")
    sim.run(output=tmp_path / "block.usdc")
    stage = Usd.Stage.Open(str(tmp_path / "block.usdc"))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Obstacles/Block"))
    pts = np.array(mesh.GetPointsAttr().Get())
    np.testing.assert_allclose(pts.min(axis=0), np.array([0.12, 0.0, 0.12]) - 0.25 * r, atol=1e-6)
    np.testing.assert_allclose(pts.max(axis=0), np.array([0.28, 0.08, 0.28]) + 0.25 * r, atol=1e-6)
    assert len(mesh.GetFaceVertexCountsAttr().Get()) == 12
