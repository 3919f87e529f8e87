"""Obstacles from meshes and primitives: scene validation, boundary samples and volumes, fluid shaped
by obstacles, no leaks in a dam break onto an obstacle, and USD export of the obstacle's triangles."""
from pathlib import Path

import numpy as np
import pytest

import warpsph
from warpsph.boundary import mesh as meshes
from warpsph.errors import SceneError
from warpsph.io.usd import read_frames

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("obstacle,key,reason", [
    ({"primitive": "sphere"}, "obstacles[0].radius", "missing"),
    ({"primitive": "sphere", "radius": -1.0}, "obstacles[0].radius", "must be > 0"),
    ({"primitive": "sphere", "radius": 0.2, "height": 1.0}, "obstacles[0].height", "not an option"),
    ({"primitive": "sphere", "radius": 0.2, "scale": 0.0}, "obstacles[0].scale", "must be > 0"),
    ({"mesh": "nowhere.obj"}, "obstacles[0].mesh", "nowhere.obj"),
    ({"primitive": "cube", "radius": 0.2}, "obstacles[0].primitive", "cube"),
    ({"radius": 0.2}, "obstacles[0]", "exactly one of"),
    ({"primitive": "box", "size": [1, 1, 1], "rotate_euler": [0, 0, 90], "rotate_angle": 10.0}, "obstacles[0].rotate_euler", "not both"),
    ({"primitive": "sphere", "radius": 0.2, "spacing": 1e-5}, "obstacles[0].spacing", "at least r/4"),
])
def test_bad_obstacles_are_one_line_scene_errors(tank_3d, obstacle, key, reason, tmp_path):
    with pytest.raises(SceneError) as e:
        warpsph.parse_scene(tank_3d(obstacle), path=tmp_path / "scene.toml")
    msg = str(e.value)
    assert "\n" not in msg and key in msg and reason in msg and "scene.toml" in msg


def test_obstacle_in_2d_is_refused(tank_3d):
    data = tank_3d({"primitive": "sphere", "radius": 0.1})
    data["simulation"]["dimension"] = 2
    data["fluid_blocks"] = [{"min": [-0.9, 0.0], "max": [-0.3, 0.6]}]
    data["walls"] = [{"name": "Box", "min": [-1, 0], "max": [1, 1.2]}]
    with pytest.raises(SceneError, match="obstacles need a 3D scene"):
        warpsph.parse_scene(data)


def test_obstacle_swallowing_the_fluid_is_refused(tank_3d):
    scene = warpsph.parse_scene(tank_3d({"primitive": "box", "size": [0.8, 0.8, 0.9], "translate": [-0.6, 0.3, 0.0]}))
    with pytest.raises(SceneError, match="swallows the whole fluid"):
        warpsph.Simulation(scene)


def test_fluid_is_shaped_by_the_obstacle(tank_3d):
    """Fluid lattice points inside a solid sphere, or closer than r to its samples, are left out: every
    remaining particle centre is at least r outside the sphere surface (|x - c| >= R + r - r/2 with the
    sampling tolerance), and the count drops by about the sphere's volume / (2r)^3."""
    r, R = 0.04, 0.15
    c = np.array([-0.6, 0.3, 0.0])
    full = warpsph.Simulation(warpsph.parse_scene(tank_3d({"primitive": "sphere", "radius": 0.01, "translate": [0.8, 1.0, 0.4]}, r=r)))
    cut = warpsph.Simulation(warpsph.parse_scene(tank_3d({"primitive": "sphere", "radius": R, "translate": list(c)}, r=r)))
    x = cut.fluid_numpy(refresh=False)["position"]
    assert np.linalg.norm(x - c, axis=1).min() >= R + 0.5 * r
    removed = full.model.fluid_count - cut.model.fluid_count
    assert removed >= 4 / 3 * np.pi * R**3 / (2 * r) ** 3


def test_akinci_volumes_on_a_flat_mesh_wall_weigh_like_a_wall():
    """Akinci volumes V_b = 1 / sum_k W_bk over all boundary samples normalise the sampling density: a
    mesh plate sampled at spacing r (about 2 samples per r^2) must weigh like the lattice box wall
    (one layer at spacing 2r). Both are measured by the distance d* from the wall samples at which a
    resting fluid lattice half-space has rest density, rho(d*) = sum_j m W_ij + sum_b rho0 V_b W_ib = rho0:
    the two d* agree within 0.05 r (measured 2.194 r and 2.196 r)."""
    from warpsph.boundary.lattice import wall_offset
    from warpsph.sph import cubic_w_numpy, lattice_kernel_sum

    r = 0.02
    h, spacing = 4 * r, 2 * r
    plate = meshes.primitive_mesh("box", size=(1.0, 0.1, 1.0))
    samples = meshes.sample_mesh_surface(plate, r, layers=1, inward=True, seed=0)
    top = samples[(samples[:, 1] > 0.05 - 1e-6) & (np.linalg.norm(samples[:, [0, 2]], axis=1) < 0.2)]
    volumes = np.array([1.0 / cubic_w_numpy(np.linalg.norm(samples - p, axis=1), h, 3).sum() for p in top])
    mass = 1.0 / lattice_kernel_sum(spacing, h, 3)  # rho0 = 1
    lattice = np.array([(i, j, k) for i in range(-4, 5) for j in range(0, 5) for k in range(-4, 5)], float) * spacing

    def density(d):
        p = np.array([0.0, 0.05 + d, 0.0])
        fluid = mass * cubic_w_numpy(np.linalg.norm(lattice, axis=1), h, 3).sum()
        return fluid + (volumes * cubic_w_numpy(np.linalg.norm(top - p, axis=1), h, 3)).sum()

    lo, hi = 0.5 * r, 3.9 * r  # density(lo) > 1 > density(hi)
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if density(mid) > 1.0 else (lo, mid)
    lattice_rest = wall_offset(spacing, 1, 3) + r  # box walls: first layer that far outside, fluid r inside
    assert lo == pytest.approx(lattice_rest, abs=0.05 * r)


# moving wedges are lifted 0.15 m off the floor: a solid dragged along the floor with no gap would
# squeeze the fluid film under it through the floor's particle layers
LIFT = "obstacles.0.translate=[0.4, 0.15, 0.0]"


@pytest.mark.parametrize("motion", [[], [LIFT, "obstacles.0.linear_velocity=[-0.4, 0.0, 0.0]"],
                                    [LIFT, "obstacles.0.angular_velocity=[0.0, 1.5, 0.0]"]], ids=["static", "moving", "rotating"])
def test_dam_break_onto_an_obstacle_leaks_nothing(tmp_path, motion):
    """A coarse 3D dam break onto the shipped wedge mesh, static, sliding towards the wave at 0.4 m/s or
    turning at 1.5 rad/s: after the surge, no fluid particle is inside the wedge (at its current pose)
    and none has escaped the container (counts must be 0; escaped = centre beyond the wall's
    first boundary layer, r past the surface: impacts push a few centres up to 0.33 r into the wall
    layer, measured), and the USD file carries the wedge's own triangles as a Mesh."""
    scene = warpsph.load_scene(ROOT / "scenes" / "dam_break_obstacle.toml",
                               overrides=["simulation.particle_radius=0.05", "simulation.end_time=1.0", "simulation.fps=5"] + motion)
    sim = warpsph.Simulation(scene)
    out = tmp_path / "obstacle.usda"
    sim.run(output=out)
    x = sim.fluid_numpy(refresh=False)["position"]
    wedge = scene.obstacles[0].mesh.copy()
    wedge.apply_transform(sim.model.boundary_groups[-1].transform(sim.time))  # its pose now
    assert int(meshes.points_inside(wedge, x).sum()) == 0
    r = scene.simulation.particle_radius
    lo, hi = np.array([-2.0, 0.0, -0.75]) - r, np.array([2.0, 3.0, 0.75]) + r  # past the wall's first particle layer (1.1 r out)
    assert int(np.sum(np.any((x < lo) | (x > hi), axis=1))) == 0
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(out))
    prim = stage.GetPrimAtPath("/World/Obstacles/Wedge")
    assert prim and prim.IsA(UsdGeom.Mesh)
    assert len(UsdGeom.Mesh(prim).GetFaceVertexCountsAttr().Get()) == len(wedge.faces)
    assert bool(UsdGeom.Xformable(prim).GetOrderedXformOps()) == bool(motion)  # transform time-sampled when moving
    assert read_frames(out)["frames"] == 6


def test_sampled_boundary_is_cached(tank_3d, tmp_path, monkeypatch):
    """The sampled boundary is cached by mesh content, transform, spacing and layers: a rebuild of the
    same scene is a cache hit with identical samples; another spacing or placement is a miss."""
    monkeypatch.setenv("WARPSPH_CACHE", str(tmp_path / "cache"))
    from warpsph.model import ModelBuilder

    def build(**extra):
        ob = {"primitive": "sphere", "radius": 0.15, "translate": [0.4, 0.3, 0.0], **extra}
        builder = ModelBuilder(warpsph.parse_scene(tank_3d(ob)))
        return builder._obstacle_samples()[0], builder.cache_hits[0]

    first, hit1 = build()
    second, hit2 = build()
    assert not hit1 and hit2
    np.testing.assert_array_equal(first, second)
    assert not build(spacing=0.03)[1]
    assert not build(translate=[0.41, 0.3, 0.0])[1]


def test_fluid_block_from_a_closed_mesh(tank_3d):
    """A fluid block given as a sphere primitive is the 2r lattice inside the sphere, no particle centre
    closer than r to the surface (within the surface sampling tolerance 0.35 r): |x - c| <= R - 0.65 r,
    and the count approaches the volume (4/3 pi (R - r)^3) / (2r)^3 within 20 % at R = 8 r."""
    r, R = 0.025, 0.2
    c = [-0.5, 0.4, 0.0]
    data = tank_3d({"primitive": "box", "size": [0.1, 0.1, 0.1], "translate": [0.7, 0.1, 0.3]}, r=r)
    data["fluid_blocks"] = [{"primitive": "sphere", "radius": R, "translate": c, "velocity": [1, 0, 0]}]
    scene = warpsph.parse_scene(data)
    sim = warpsph.Simulation(scene)
    f = sim.fluid_numpy(refresh=False)
    d = np.linalg.norm(f["position"] - np.array(c), axis=1)
    assert d.max() <= R - 0.65 * r
    expected = 4 / 3 * np.pi * (R - r) ** 3 / (2 * r) ** 3
    assert abs(sim.model.fluid_count - expected) / expected < 0.2
    np.testing.assert_allclose(f["velocity"][:, 0], 1.0)
    assert scene.to_dict()["fluid_blocks"][0]["primitive"] == "sphere"


def test_fluid_block_from_an_open_mesh_is_refused(tank_3d, tmp_path):
    import trimesh

    plane = trimesh.Trimesh([[0, 0, 0], [0.3, 0, 0], [0, 0.3, 0]], [[0, 1, 2]])
    plane.export(tmp_path / "plane.obj")
    data = tank_3d({"primitive": "sphere", "radius": 0.05, "translate": [0.7, 0.1, 0.3]})
    data["fluid_blocks"] = [{"mesh": "plane.obj"}]
    with pytest.raises(SceneError, match="not watertight"):
        warpsph.parse_scene(data, path=tmp_path / "scene.toml")


def test_rotating_paddle_spins_the_fluid_in_its_own_sense(tmp_path):
    """A paddle rotating at omega = +2 rad/s about y transfers angular momentum to the fluid in the same
    sense: L_y = sum_i m (x_i x v_i)_y about the paddle axis grows positive (to at least half of a rigid
    rotation of the paddle's swept cylinder), no fluid particle is inside the paddle at its current pose,
    and the USD file time-samples the paddle's transform (a quarter turn at t = pi / 4 s)."""
    scene = warpsph.load_scene(ROOT / "scenes" / "rotating_paddle.toml",
                               overrides=["simulation.particle_radius=0.04", "simulation.end_time=0.8", "simulation.fps=5",
                                          'fluid.vorticity="none"'])
    sim = warpsph.Simulation(scene)
    out = tmp_path / "paddle.usda"
    sim.run(output=out)
    f = sim.fluid_numpy()
    L = sim.model.particle_mass * np.cross(f["position"], f["velocity"]).sum(axis=0)
    swept = [p for p in f["position"] if np.hypot(p[0], p[2]) < 0.3 and 0.08 < p[1] < 0.32]
    rigid = sim.model.particle_mass * 2.0 * sum(p[0] ** 2 + p[2] ** 2 for p in swept)
    assert L[1] > 0.5 * rigid, (L, rigid)  # measured: 1.8 x (the whole tank spins up)
    group = sim.model.boundary_groups[-1]
    pose = group.mesh.copy()
    pose.apply_transform(group.transform(sim.time))
    assert int(meshes.points_inside(pose, f["position"]).sum()) == 0
    r = scene.simulation.particle_radius  # escaped = beyond the tank's first boundary layer (open top)
    x = f["position"]
    assert int(np.sum((x[:, 1] < -r) | (np.abs(x[:, 0]) > 0.5 + r) | (np.abs(x[:, 2]) > 0.5 + r))) == 0
    w = sim.model.boundary_angular_velocity.numpy()
    np.testing.assert_allclose(w[group.start:group.stop], [[0, 2.0, 0]] * (group.stop - group.start), atol=1e-6)
    assert not np.any(w[:group.start])
    from pxr import Gf, Usd, UsdGeom

    stage = Usd.Stage.Open(str(out))
    xf = UsdGeom.Xformable(stage.GetPrimAtPath("/World/Obstacles/Paddle"))
    m = xf.ComputeLocalToWorldTransform(Usd.TimeCode(4))  # t = 0.8 s: 1.6 rad about y
    x = m.Transform(Gf.Vec3d(1, 0.2, 0))
    assert x[0] == pytest.approx(np.cos(1.6), abs=1e-4) and x[2] == pytest.approx(-np.sin(1.6), abs=1e-4)


def test_keyframed_obstacle_follows_its_keys(tank_3d, tmp_path):
    """Keyframes: a box moved 0.2 m along +x and turned 90 degrees about y between t = 0.2 s and 0.6 s.
    Between keys the pivot moves at (0.2 / 0.4) m/s and the box turns at (pi / 2) / 0.4 rad/s, so a
    boundary particle's velocity is v + omega x (x - c); before the first key it rests. The USD file
    time-samples the transform: at t = 0.6 s the point pivot + (0.1, 0, 0) maps to pivot + (0.2, 0, -0.1)."""
    ob = {"name": "Gate", "primitive": "box", "size": [0.2, 0.3, 0.04], "translate": [0.3, 0.3, 0.0],
          "keyframes": [{"time": 0.2}, {"time": 0.6, "translate": [0.2, 0, 0], "rotate_axis": [0, 1, 0], "rotate_angle": 90.0}]}
    data = tank_3d(ob, r=0.05, end_time=0.6)
    data["simulation"]["fps"] = 10
    sim = warpsph.Simulation(warpsph.parse_scene(data))
    g = sim.model.boundary_groups[-1]
    R, c, v, w = g.pose(0.1)
    np.testing.assert_allclose(v, 0) and np.testing.assert_allclose(w, 0)
    R, c, v, w = g.pose(0.4)
    np.testing.assert_allclose(v, [0.5, 0, 0], atol=1e-12)
    np.testing.assert_allclose(w, [0, np.pi / 2 / 0.4, 0], atol=1e-9)
    np.testing.assert_allclose(c, np.array(g.pivot) + [0.1, 0, 0], atol=1e-12)
    sim.model.move_boundaries(0.4)
    x = sim.model.boundary_position.numpy()[g.start:g.stop]
    u = sim.model.boundary_velocity.numpy()[g.start:g.stop]
    np.testing.assert_allclose(u, v + np.cross(w, x - c), atol=1e-5)
    out = tmp_path / "gate.usda"
    sim.run(output=out)
    from pxr import Gf, Usd, UsdGeom

    stage = Usd.Stage.Open(str(out))
    m = UsdGeom.Xformable(stage.GetPrimAtPath("/World/Obstacles/Gate")).ComputeLocalToWorldTransform(Usd.TimeCode(6))
    p0 = np.array(g.pivot)
    q = np.array(m.Transform(Gf.Vec3d(*(p0 + [0.1, 0, 0]))))
    np.testing.assert_allclose(q, p0 + [0.2, 0, -0.1], atol=1e-5)


def test_bad_keyframes_are_scene_errors(tank_3d):
    """Keyframe errors, including a turn of half a turn or more between keys (poses are interpolated the
    short way round, so 270 degrees would play as -90): one SceneError each."""
    base = {"primitive": "box", "size": [0.2, 0.3, 0.04], "translate": [0.3, 0.3, 0.0]}
    y = [0, 1, 0]
    for keys, match in (([{"time": 0.0}], "at least two"), ([{"time": 0.5}, {"time": 0.2}], "must increase"),
                        ([{"time": 0.0}, {"time": 1.0, "rotate_axis": y, "rotate_angle": 270.0}], "turns 270.0 degrees"),
                        ([{"time": 0.0, "rotate_axis": y, "rotate_angle": 100.0},
                          {"time": 1.0, "rotate_axis": y, "rotate_angle": -100.0}], "turns 200.0 degrees")):
        with pytest.raises(SceneError, match=match):
            warpsph.parse_scene(tank_3d({**base, "keyframes": keys}))
    with pytest.raises(SceneError, match="not both"):
        warpsph.parse_scene(tank_3d({**base, "angular_velocity": [0, 1, 0], "keyframes": [{"time": 0}, {"time": 1}]}))


def test_obstacle_errors_through_the_cli(tmp_path, capsys):
    """A scene whose obstacle mesh is missing: exit status 2, one line naming the file and the key,
    no output file."""
    from warpsph.cli import main

    scene = tmp_path / "bad.toml"
    scene.write_text((ROOT / "scenes" / "dam_break_obstacle.toml").read_text().replace("meshes/wedge.obj", "meshes/missing.obj"))
    out = tmp_path / "out.usdc"
    assert main(["run", str(scene), "--output", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.toml" in err[0] and "obstacles[0].mesh" in err[0] and "missing.obj" in err[0]
    assert not out.exists()
