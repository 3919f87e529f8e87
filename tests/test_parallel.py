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
    monkeypatch.setenv("WARPSPH_CPU_THREADS", "16")  # many cores: no range smaller than half the threshold
    half = parallel.MIN_PARALLEL_PARTICLES // 2
    for n, count in ((parallel.MIN_PARALLEL_PARTICLES, 2), (5 * half + 1, 5), (100 * half, 16)):
        ranges = particle_ranges(n, "cpu")
        assert len(ranges) == count and min(c for _, c in ranges) >= half and sum(c for _, c in ranges) == n, n
    monkeypatch.setenv("WARPSPH_CPU_THREADS", "1")
    assert particle_ranges(100_000, "cpu") == [(0, 100_000)]
    for bad in ("two", "0"):
        monkeypatch.setenv("WARPSPH_CPU_THREADS", bad)
        with pytest.raises(warpsph.errors.WarpsphError, match="WARPSPH_CPU_THREADS"):
            particle_ranges(100_000, "cpu")


CASES = {
    # 3D dam break (1,000 fluid particles), DFSPH, the micropolar model
    "micropolar": ("dam_break", ["simulation.particle_radius=0.05", 'fluid.vorticity="micropolar"']),
    # the same with vorticity confinement and WCSPH
    "confinement-wcsph": ("dam_break", ["simulation.particle_radius=0.05", 'fluid.vorticity="confinement"', 'solver.name="wcsph"']),
    # the 2D cavity at 25 x 25: DFSPH with tension, the consistent viscosity, shifting (2..5 passes
    # per step from the 5th step on: measured)
    "cavity": ("lid_driven_cavity_2d", ["simulation.particle_radius=0.02", "simulation.dt_max=0.005", "fluid.shifting=6"]),
}


def run(case, threads, monkeypatch, steps=12):
    monkeypatch.setenv("WARPSPH_CPU_THREADS", str(threads))
    monkeypatch.setattr(parallel, "MIN_PARALLEL_PARTICLES", 1)  # split even these small scenes
    name, overrides = CASES[case]
    sim = warpsph.Simulation(warpsph.load_scene(warpsph.cli.shipped_scenes()[name], overrides=overrides))
    assert sim.solver.name == ("wcsph" if "wcsph" in case else "dfsph")
    infos = [sim.step() for _ in range(steps)]
    return sim, infos


@pytest.mark.parametrize("case", sorted(CASES))
def test_two_threads_give_the_one_thread_run(case, monkeypatch):
    """12 steps with every split kernel (neighbour lists, densities, solves, viscosity, vorticity,
    shifting passes) run as two ranges: the state must equal the one-range run's bit for bit, and each
    solve's error (a per-range sum) the one-range error to 1e-5."""
    one, infos_one = run(case, 1, monkeypatch)
    two, infos_two = run(case, 2, monkeypatch)
    assert len(particle_ranges(one.model.fluid_count, "cpu")) == 2
    for a, b in zip(infos_one, infos_two):
        assert (a.pressure_iterations, a.divergence_iterations) == (b.pressure_iterations, b.divergence_iterations)
        assert a.density_error == pytest.approx(b.density_error, rel=1e-5, abs=1e-9)
    f1, f2 = one.fluid_numpy(), two.fluid_numpy()
    for key in ("position", "velocity", "density", "pressure", "angular_velocity"):
        if key in f1:
            np.testing.assert_array_equal(f2[key], f1[key], err_msg=key)


def test_a_range_kernel_must_take_first():
    import warp as wp

    @wp.kernel
    def no_first(x: wp.array(dtype=float)):
        x[wp.tid()] = 1.0

    with pytest.raises(TypeError, match="first"):
        ParticleLaunch(no_first, 4, [wp.zeros(4, dtype=float)], device="cpu")


def test_slot_sum_adds_as_numpy_does():
    """`slot_sum` (the solves' stopping test sums its per-range slots on the device) must give
    `numpy.sum` of the float32 slots bit for bit, as the host read it before the step was captured."""
    import warp as wp

    from warpsph.parallel import slot_sum

    @wp.kernel
    def total(a: wp.array(dtype=float), stride: int, out: wp.array(dtype=float), k: int):
        out[k] = slot_sum(a, stride)

    rng = np.random.default_rng(7)
    for n in (3, 8, 16, 21):
        values = (rng.random((50, n)) * rng.random((50, n)) ** 4 * 1e3).astype(np.float32)
        for stride in (1, 16):  # compact, and padded as the reduction arrays are (one slot per cache line)
            padded = np.zeros((50, n * stride), dtype=np.float32)
            padded[:, ::stride] = values
            if stride > 1:
                padded[:, 1::stride] = 1e6  # between the slots: must not be read
            out = wp.zeros(50, dtype=float, device="cpu")
            for k in range(50):
                wp.launch(total, 1, [wp.array(padded[k], dtype=float, device="cpu"), stride], [out, k], device="cpu")
            np.testing.assert_array_equal(out.numpy(), values.sum(axis=1))


def test_a_split_step_whose_thread_stops_raises_instead_of_hanging(monkeypatch):
    """If one thread of a split step stops (here: its graph holds one barrier fewer than the other's), the
    waiting thread gives the step up after BARRIER_TIMEOUT_S [s] (by the C library's clock), every later
    barrier passes at once, and `replay_split` raises SplitStepError: a replay never hangs."""
    import time

    import warp as wp

    from warpsph.errors import WarpsphError

    monkeypatch.setattr(parallel, "BARRIER_TIMEOUT_S", 1.0)
    x = wp.zeros(8, dtype=float, device="cpu")
    graphs = []
    for k in range(2):
        with parallel.split_capture(k, 2), wp.ScopedCapture(device="cpu", force_module_load=False) as capture:
            parallel.once(x.fill_, 1.0)  # thread 0 fills, then both wait at the barrier
            if k == 0:
                parallel.barrier()  # a second barrier that thread 1 never reaches
                parallel.once(x.fill_, 2.0)
        graphs.append(capture.graph)
    t0 = time.perf_counter()
    with pytest.raises(parallel.SplitStepError, match="waited more than 1 s") as info:
        parallel.replay_split(graphs)
    assert time.perf_counter() - t0 < 10.0
    assert isinstance(info.value, WarpsphError)
    # a well-formed split step replays normally afterwards
    good = []
    for k in range(2):
        with parallel.split_capture(k, 2), wp.ScopedCapture(device="cpu", force_module_load=False) as capture:
            parallel.once(x.fill_, 3.0)
        good.append(capture.graph)
    parallel.replay_split(good)
    np.testing.assert_array_equal(x.numpy(), 3.0)
