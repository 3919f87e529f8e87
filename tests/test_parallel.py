"""Particle-range launches (warpsph/parallel.py): a kernel over particles i = first + tid split into
contiguous ranges on CPU threads must give what one range gives: every per-particle result bit for bit
(each particle's arithmetic is the same), reductions per range summing to the one-range sum up to
float32 round-off of the summation order."""
import numpy as np
import pytest

import warpsph
import warpsph.cli
import warpsph.parallel as parallel
from warpsph.parallel import ParticleLaunch, particle_ranges


def test_ranges_cover_the_particles_once(monkeypatch):
    monkeypatch.setenv("WARPSPH_CPU_THREADS", "3")
    ranges = particle_ranges(100_000, "cpu")
    assert len(ranges) == 3 and ranges[0][0] == 0
    assert all(a + n == b for (a, n), (b, _) in zip(ranges, ranges[1:])) and sum(n for _, n in ranges) == 100_000
    assert particle_ranges(parallel.MIN_PARALLEL_PARTICLES - 1, "cpu") == [(0, parallel.MIN_PARALLEL_PARTICLES - 1)]
    monkeypatch.setenv("WARPSPH_CPU_THREADS", "1")
    assert particle_ranges(100_000, "cpu") == [(0, 100_000)]
    for bad in ("two", "0"):
        monkeypatch.setenv("WARPSPH_CPU_THREADS", bad)
        with pytest.raises(warpsph.errors.WarpsphError, match="WARPSPH_CPU_THREADS"):
            particle_ranges(100_000, "cpu")


def run(threads, monkeypatch, steps=4):
    monkeypatch.setenv("WARPSPH_CPU_THREADS", str(threads))
    monkeypatch.setattr(parallel, "MIN_PARALLEL_PARTICLES", 1)  # split even this small scene
    scene = warpsph.load_scene(warpsph.cli.shipped_scenes()["dam_break"], overrides=["simulation.particle_radius=0.05",
                                                                                     'fluid.vorticity="micropolar"'])
    sim = warpsph.Simulation(scene)
    infos = [sim.step() for _ in range(steps)]
    return sim, infos


def test_two_threads_give_the_one_thread_run(monkeypatch):
    """3D dam break (1,000 fluid particles split in halves), DFSPH and the micropolar model, 4 steps:
    neighbour lists, densities, solves and forces run as two ranges; the state must equal the
    one-range run's, and each solve's error (a per-range sum) the one-range error to 1e-5."""
    one, infos_one = run(1, monkeypatch)
    two, infos_two = run(2, monkeypatch)
    assert len(particle_ranges(one.model.fluid_count, "cpu")) == 2
    for a, b in zip(infos_one, infos_two):
        assert (a.pressure_iterations, a.divergence_iterations) == (b.pressure_iterations, b.divergence_iterations)
        assert a.density_error == pytest.approx(b.density_error, rel=1e-5, abs=1e-9)
    f1, f2 = one.fluid_numpy(), two.fluid_numpy()
    for key in ("position", "velocity", "density", "angular_velocity"):
        np.testing.assert_allclose(f2[key], f1[key], rtol=0, atol=1e-6 * max(1.0, np.abs(f1[key]).max()), err_msg=key)


def test_a_range_kernel_must_take_first():
    import warp as wp

    @wp.kernel
    def no_first(x: wp.array(dtype=float)):
        x[wp.tid()] = 1.0

    with pytest.raises(TypeError, match="first"):
        ParticleLaunch(no_first, 4, [wp.zeros(4, dtype=float)], device="cpu")
