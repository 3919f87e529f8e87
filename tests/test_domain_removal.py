"""Particles that leave the domain are removed (not a blow-up), counted and accounted for in mass."""
import numpy as np
import pytest

import warpsph
from warpsph.diagnostics import read_diagnostics
from warpsph.io.usd import read_frames


@pytest.fixture
def spill_scene(tank_2d):
    """2D: a 0.3 m column poured sideways onto a floor slab with no side walls: part of the fluid runs
    off the edge and falls until it is more than removal_margin x the domain's size below it."""

    def build():
        return tank_2d(r=0.02, block=((0.0, 0.05), (0.2, 0.3)), velocity=(2.0, 0.0), fluid={"viscosity": 0.01},
                       simulation={"end_time": 1.2, "fps": 10}, domain={"removal_margin": 0.1},
                       walls=[{"name": "Floor", "min": [-0.1, -0.05], "max": [0.5, 0.0], "inside": False}])

    return build


def test_particles_that_leave_the_domain_are_removed_and_counted(spill_scene, out_dir):
    sim = warpsph.Simulation(spill_scene())
    n0, mass = sim.model.fluid_count, sim.model.particle_mass
    summary = sim.run(output=out_dir / "spill.usdc")
    assert not summary.interrupted and sim.time == pytest.approx(1.2)
    assert 0 < summary.removed < n0 and summary.removed == sim.removed_count
    assert sim.model.fluid_count == n0 - summary.removed  # arrays compacted: removed ones cost nothing
    x = sim.fluid_numpy(refresh=False)["position"]
    assert len(x) == sim.model.fluid_count and x[:, 1].min() > sim._removal_lo[1]
    ids = sim.fluid_numpy(refresh=False)["id"]
    assert len(np.unique(ids)) == len(ids) and ids.max() < n0
    diag = read_diagnostics(out_dir / "spill.diagnostics.csv")
    assert diag["fluid_particles"][0] == n0 and diag["removed_particles"][0] == 0
    assert diag["removed_particles"][-1] == summary.removed
    np.testing.assert_array_equal(diag["fluid_particles"] + diag["removed_particles"], n0)
    np.testing.assert_allclose(diag["removed_mass"], diag["removed_particles"] * mass)
    assert np.all(np.diff(diag["removed_particles"]) >= 0)
    frames = read_frames(out_dir / "spill.usdc")
    assert [len(p) for p in frames["positions"]] == list(diag["fluid_particles"].astype(int))


def test_checkpoint_after_removal_resumes(spill_scene, tmp_path, monkeypatch):
    """A checkpoint taken after particles were removed loads into a fresh Simulation of the scene
    (compacted to the same particles) and steps on bit for bit (one thread)."""
    monkeypatch.setenv("WARPSPH_CPU_THREADS", "1")
    a = warpsph.Simulation(spill_scene())
    a.run(end_time=0.9)
    assert a.removed_count > 0
    path = a.save_checkpoint(tmp_path / "c.npz")
    a.run(end_time=1.0)
    b = warpsph.Simulation(spill_scene())
    b.load_checkpoint(path)
    assert b.model.fluid_count == len(np.load(path)["field_position"])
    b.run(end_time=1.0)
    assert b.removed_count == a.removed_count and b.step_count == a.step_count
    np.testing.assert_array_equal(a.fluid_numpy(refresh=False)["position"], b.fluid_numpy(refresh=False)["position"])


def test_a_particle_thrown_out_far_faster_than_gravity_allows_is_a_blow_up(spill_scene):
    """A particle leaving at 30 m/s (set after start-up; falling through the box gives about 4 m/s)
    stops the run with the blow-up error instead of being removed quietly."""
    from warpsph.errors import SimulationError

    sim = warpsph.Simulation(spill_scene())
    f = sim.fluid_numpy(refresh=False)
    v = f["velocity"]
    v[np.argmax(f["position"][:, 1])] = (0.0, 30.0, 0.0)  # the top particle, straight up
    sim.set_fluid_numpy(velocity=v)
    with pytest.raises(SimulationError, match="left the domain at up to .* far above"):
        sim.run(end_time=0.3)
    assert sim.removed_count == 0
