"""Checkpoints resume a run exactly: every State field (micropolar spin and warm-start pressures
included) and the clock round-trip, so stepping on from a checkpoint equals stepping straight on."""
import numpy as np
import pytest

import warpsph
from warpsph.errors import WarpsphError


@pytest.fixture
def small_scene(tank_2d):
    """small_scene(vorticity="micropolar") -> a 2D block moving at 0.5 m/s in a 1 m tank, r = 0.02."""

    def build(vorticity="micropolar"):
        return tank_2d(r=0.02, block=((0, 0), (0.4, 0.3)), velocity=(0.5, 0), tank=((0, 0), (1, 1)),
                       fluid={"viscosity": 0.01, "xsph": 0.02, "vorticity": vorticity},
                       simulation={"end_time": 1.0, "reorder_interval": 3})

    return build


def test_checkpoint_resume_equals_uninterrupted_run(small_scene, tmp_path):
    """x, v, omega after 5 + 7 steps through a checkpoint equal 12 steps in one go (bitwise; same
    kernels, same order of operations)."""
    a = warpsph.Simulation(small_scene())
    for _ in range(5):
        a.step()
    path = a.save_checkpoint(tmp_path / "c.npz")
    for _ in range(7):
        a.step()
    b = warpsph.Simulation(small_scene())
    b.load_checkpoint(path)
    for _ in range(7):
        b.step()
    fa, fb = a.fluid_numpy(refresh=False), b.fluid_numpy(refresh=False)
    assert b.time == pytest.approx(a.time, rel=1e-12) and b.step_count == a.step_count
    for key in ("position", "velocity", "angular_velocity"):
        np.testing.assert_array_equal(fa[key], fb[key])


def test_checkpoint_of_another_method_is_refused(small_scene, tmp_path):
    a = warpsph.Simulation(small_scene("none"))
    path = a.save_checkpoint(tmp_path / "c.npz")
    b = warpsph.Simulation(small_scene("micropolar"))
    with pytest.raises(WarpsphError, match="lacks fields angular_velocity"):
        b.load_checkpoint(path)
    (tmp_path / "bad.npz").write_text("not a checkpoint")
    with pytest.raises(WarpsphError, match="not a readable warpsph checkpoint"):
        b.load_checkpoint(tmp_path / "bad.npz")


@pytest.fixture
def obstacle_scene_3d(tank_3d):
    """obstacle_scene_3d() -> a coarse 3D dam break (about 200 particles) onto a sphere obstacle, micropolar
    spin, reordering."""

    def build():
        return warpsph.parse_scene(tank_3d(
            {"name": "Ball", "primitive": "sphere", "radius": 0.12, "translate": [0.25, 0.12, 0.0]},
            r=0.05, end_time=0.3, block=((-0.5, 0.0, -0.25), (-0.1, 0.5, 0.25)), box=("Box", (-0.6, 0.0, -0.3), (0.6, 0.8, 0.3)),
            fluid={"viscosity": 0.01, "xsph": 0.02, "vorticity": "micropolar"}, simulation={"fps": 20, "reorder_interval": 4}))

    return build


def test_resume_after_run_in_3d_is_bitwise(obstacle_scene_3d, tmp_path, monkeypatch):
    """3D, mesh obstacle, micropolar spin, one thread: run() to 0.15 s, checkpoint, run() on to 0.3 s;
    a fresh Simulation that loads the checkpoint and runs to 0.3 s ends bit for bit equal (the
    checkpoint keeps the live cell order, the reorder phase and the solvers' warm starts)."""
    monkeypatch.setenv("WARPSPH_CPU_THREADS", "1")
    a = warpsph.Simulation(obstacle_scene_3d())
    a.run(end_time=0.15)
    assert a.step_count % 4 != 0  # the checkpoint falls between two reorders
    path = a.save_checkpoint(tmp_path / "c.npz")
    a.run(end_time=0.3)
    b = warpsph.Simulation(obstacle_scene_3d())
    b.load_checkpoint(path)
    b.run(end_time=0.3)
    assert b.step_count == a.step_count and b.time == a.time
    fa, fb = a.fluid_numpy(refresh=False), b.fluid_numpy(refresh=False)
    for key in ("position", "velocity", "angular_velocity", "density", "pressure"):
        np.testing.assert_array_equal(fa[key], fb[key], err_msg=key)
