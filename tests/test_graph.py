"""A captured step (solvers/base.py, `graph="on"`) replays the same kernels on the same data as the
eager step, with every decision (dt, the solves' stopping tests, the shifting passes) taken by kernels
on the device: its state must equal the eager run's bit for bit, and its step reports (dt, iterations,
errors) exactly. On the CPU the graph is Warp's recorded CPU graph, so this runs without a GPU; on
`cuda:N` the same capture makes a CUDA graph: `WARPSPH_TEST_DEVICE=cuda:0 python -m pytest
tests/test_graph.py` runs these cases there (the default and CI: cpu; the CPU-only policy test is
skipped on other devices)."""
import math
import os

import numpy as np
import pytest

import warpsph
import warpsph.cli
from warpsph.errors import SimulationError, WarpsphError

CASES = {
    # the 2D cavity at 25 x 25: DFSPH with tension and warm starts, the consistent viscosity, a moving
    # lid, shifting in several passes per step (A = 6 at dt 5 ms: 2..5 passes, measured)
    "cavity-shifting": ("lid_driven_cavity_2d", ["simulation.particle_radius=0.02", "simulation.dt_max=0.005", "fluid.shifting=6"]),
    # 3D dam break, DFSPH with the micropolar model (spin update, copies inside the step)
    "micropolar": ("dam_break", ["simulation.particle_radius=0.1", 'fluid.vorticity="micropolar"', "fluid.xsph=0.1"]),
    # WCSPH with vorticity confinement (the speed of sound in the CFL step)
    "confinement-wcsph": ("dam_break", ["simulation.particle_radius=0.1", 'fluid.vorticity="confinement"', 'solver.name="wcsph"']),
    # a kinematic obstacle: boundary particles moved (poses from the host) and their grid rebuilt before every replay
    "moving-obstacle": ("rotating_paddle", ["simulation.particle_radius=0.05"]),
    # the periodic Taylor-Green box: the position-level density correction (a third solve and its
    # displacement), corrected pair gradients, shifting
    "taylor-green-position": ("taylor_green_2d", ["simulation.particle_radius=0.025"]),
}


DEVICE = os.environ.get("WARPSPH_TEST_DEVICE", "cpu")


def make(case, graph):
    name, overrides = CASES[case]
    return warpsph.Simulation(warpsph.load_scene(warpsph.cli.shipped_scenes()[name], overrides=overrides), device=DEVICE, graph=graph)


def steps(sim, count, fps=60.0):
    """`count` steps that land on frame times as `Simulation.run` does (dt_limit = time to the next frame)."""
    infos = []
    for _ in range(count):
        target = (math.floor(sim.time * fps + 1e-9) + 1) / fps
        infos.append(sim.step(dt_limit=target - sim.time))
    return infos


EXACT = DEVICE == "cpu"  # on a GPU float atomics (error sums, wall-velocity scatters) add in a varying order


def assert_same_state(a, b):
    """Bit for bit on the CPU; on a GPU to float32 round-off grown over the steps."""
    fa, fb = a.fluid_numpy(refresh=False), b.fluid_numpy(refresh=False)
    for key in ("position", "velocity", "density", "pressure", "angular_velocity"):
        if key in fa:
            if EXACT:
                np.testing.assert_array_equal(fb[key], fa[key], err_msg=key)
            else:
                scale = max(float(np.abs(fa[key]).max()), 1e-6)
                np.testing.assert_allclose(fb[key], fa[key], rtol=0, atol=1e-3 * scale, err_msg=key)
    assert a.step_count == b.step_count
    assert a.time == b.time if EXACT else a.time == pytest.approx(b.time, rel=1e-6)


def assert_same_infos(a, b):
    """The step reports: identical on the CPU; on a GPU dt to 1e-6 and iterations within one."""
    if EXACT:
        assert a == b
        return
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert x.dt == pytest.approx(y.dt, rel=1e-6)
        assert abs(x.pressure_iterations - y.pressure_iterations) <= 1 and abs(x.divergence_iterations - y.divergence_iterations) <= 1


@pytest.mark.parametrize("case", sorted(CASES))
def test_the_captured_step_gives_the_eager_step(case):
    """20 steps eager and 20 steps with the step captured once (after one eager warm-up step) and
    replayed: the same state bit for bit and the same dt, iterations and errors every step."""
    eager, graph = make(case, "off"), make(case, "on")
    assert graph.solver.name == ("wcsph" if "wcsph" in case else "dfsph")
    infos_eager, infos_graph = steps(eager, 20), steps(graph, 20)
    assert_same_infos(infos_graph, infos_eager)
    assert_same_state(eager, graph)
    assert eager.solver.graph_captures == 0 and graph.solver.graph_captures >= 1
    if case == "cavity-shifting":
        assert graph.solver.shifting.last_plan()[0] >= 2  # the device-side pass loop ran several passes


@pytest.mark.skipif(DEVICE != "cpu", reason="the CPU's threads")
@pytest.mark.parametrize("case", sorted(CASES))
def test_the_step_split_over_two_threads_gives_the_eager_step(case, monkeypatch):
    """On the CPU a scene split over two threads captures one graph per thread (parallel.py: range k of
    every particle launch, the other operations on thread 0, a spin barrier after each) and replays them
    at once: 20 steps must give the eager two-range run bit for bit, with the same reports. Every scene
    is split here, however small, so a device operation left out of `once` (run twice, or raced) or a
    loop whose threads disagree (a hang) shows up."""
    import warpsph.parallel as parallel

    monkeypatch.setenv("WARPSPH_CPU_THREADS", "2")
    monkeypatch.setattr(parallel, "MIN_PARALLEL_PARTICLES", 1)
    eager, graph = make(case, "off"), make(case, "on")
    assert parallel.split_threads(graph.model.fluid_count, "cpu") == 2
    infos_eager, infos_graph = steps(eager, 20), steps(graph, 20)
    assert_same_infos(infos_graph, infos_eager)
    assert_same_state(eager, graph)
    assert graph.solver.graph_captures >= 1 and graph.solver.graph_replays >= 10
    assert all(len(g) == 2 for g in [graph.solver.step_graph.graph])


def test_a_reallocated_neighbour_list_is_captured_again():
    """Neighbour lists that outgrow their stride are reallocated (new addresses): the captured step
    must notice (its fingerprint changes), run one eager step and capture again, and still give the
    eager run's state bit for bit."""
    eager, graph = make("micropolar", "off"), make("micropolar", "on")
    for sim in (eager, graph):
        sim.solver.fluid_neighbors.stride = 4  # far too small: the first search grows it
    steps(eager, 3), steps(graph, 3)
    captures = graph.solver.graph_captures
    for sim in (eager, graph):  # shrink it again mid-run: the next search grows it anew
        sim.solver.fluid_neighbors.stride = 4
        sim.solver.fluid_neighbors._scratch.array = None  # (the scratch both lists share)
    steps(eager, 5), steps(graph, 5)
    assert graph.solver.graph_captures > captures
    assert_same_state(eager, graph)



def test_recorded_solver_launches_follow_reallocated_lists():
    """DFSPH keeps its recorded residual and correction launches from step to step while the arrays they
    read stay in place (`SolverDFSPH._launches`; the SPH context struct is passed live, so new list
    arrays reach the records). A run must equal, bit for bit, one whose records are made afresh for
    every solve: through warm starts (the record's warm flag is reset before each warm pass) and after
    the lists are reallocated (their pair arrays shrunk mid-run, so the next search grows them at new
    addresses)."""
    cached, fresh = make("micropolar", "off"), make("micropolar", "off")
    fresh_launches = fresh.solver._launches

    def uncached(*args, **kwargs):
        fresh.solver._launch_cache.clear()
        return fresh_launches(*args, **kwargs)

    fresh.solver._launches = uncached
    steps(cached, 3), steps(fresh, 3)
    assert len(cached.solver._launch_cache) >= 2  # the warm and cold records of both solves
    before = cached.solver.fluid_neighbors.pair_grad.ptr
    for sim in (cached, fresh):
        sim.solver.fluid_neighbors._allocate_pairs(1)
        sim.solver.boundary_neighbors._allocate_pairs(1)
    steps(cached, 5), steps(fresh, 5)
    assert cached.solver.fluid_neighbors.pair_grad.ptr != before
    assert_same_state(cached, fresh)

def test_a_neighbour_list_that_overflows_inside_the_graph_redoes_the_step():
    """The captured search runs at the lists' sizes of the capture. Squeezing the fluid to 0.7 x its
    extent mid-run (about 3 x the neighbours per particle, beyond the scratch stride) makes it overflow:
    the captured step must skip its advance, redo the step eagerly (growing the lists) and capture
    again, giving the eager run's state bit for bit."""
    eager, graph = make("micropolar", "off"), make("micropolar", "on")
    steps(eager, 4), steps(graph, 4)
    assert graph.solver.graph_captures == 1 and graph.solver.graph_overflows == 0
    stride = graph.solver.fluid_neighbors.stride
    for sim in (eager, graph):
        x = sim.fluid_numpy()["position"]
        c = x.mean(axis=0)
        sim.set_fluid_numpy(position=c + 0.7 * (x - c))
    steps(eager, 6), steps(graph, 6)
    assert graph.solver.graph_overflows == 1 and graph.solver.fluid_neighbors.stride > stride
    assert graph.solver.graph_captures == 2
    assert_same_state(eager, graph)


def test_run_checkpoint_and_reorder_with_the_graph(tmp_path):
    """Simulation.run with frames (cell reordering every 10 steps permutes the state in place, so the
    capture stays valid), a checkpoint saved mid-run and resumed into a fresh captured simulation: all
    equal the eager run bit for bit, and the step is captured once per simulation."""
    eager, graph = make("cavity-shifting", "off"), make("cavity-shifting", "on")
    assert graph.config.reorder_interval > 0
    for sim in (eager, graph):
        sim.run(end_time=0.2)
    assert graph.solver.graph_captures == 1
    assert_same_state(eager, graph)
    graph.save_checkpoint(tmp_path / "c.npz")
    resumed = make("cavity-shifting", "on")
    resumed.load_checkpoint(tmp_path / "c.npz")
    for sim in (eager, resumed):
        sim.run(end_time=0.3)
    assert_same_state(eager, resumed)


def test_a_blow_up_inside_a_captured_step_stops_the_run():
    """The blow-up checks of a captured step come back with its report. A NaN velocity put into one
    particle between two replays must stop the next (replayed) step with the non-finite error naming
    the step and time, and a WCSPH run far too stiff for its step (c = 1 m/s, dt_max = 0.05 s; the
    frame's density abort lifted; particles that leave kept flying, not removed) must stop once particles
    leave the domain by ten box sizes."""
    sim = make("micropolar", "on")
    steps(sim, 4)
    assert sim.solver.graph_captures == 1
    v = sim.state.velocity.numpy()
    v[7] = np.nan
    sim.state.velocity.assign(v)
    with pytest.raises(SimulationError, match="non-finite") as info:
        sim.step()
    assert info.value.step == 4 and math.isfinite(info.value.time)

    scene = warpsph.load_scene(warpsph.cli.shipped_scenes()["dam_break"],
                               overrides=["simulation.particle_radius=0.1", "simulation.dt_max=0.05", "simulation.cfl=1.0", 'solver.name="wcsph"',
                                          "solver.speed_of_sound=1.0", "solver.clamp_negative_pressure=false",
                                          "simulation.max_density_error_abort=10", 'domain.outside="keep"'])
    sim = warpsph.Simulation(scene, device=DEVICE, graph="on")
    with pytest.raises(SimulationError, match="left the domain") as info:
        sim.run(end_time=50.0)
    assert sim.solver.graph_captures >= 1 and sim.solver.graph_replays > 100  # (lists grow as it compresses: captured anew)
    assert info.value.step is not None and math.isfinite(info.value.time)


@pytest.mark.skipif(DEVICE != "cpu", reason="the CPU's auto policy")
def test_graph_modes(monkeypatch):
    """auto on the CPU: on, whether the launches run as one range or are split over several cores (one
    graph per thread); an unknown mode is a one-line error."""
    import warpsph.parallel as parallel

    assert make("micropolar", "auto").solver.graph_mode == "on"
    monkeypatch.setenv("WARPSPH_CPU_THREADS", "2")
    monkeypatch.setattr(parallel, "MIN_PARALLEL_PARTICLES", 1)
    assert make("micropolar", "auto").solver.graph_mode == "on"
    monkeypatch.setenv("WARPSPH_CPU_THREADS", "1")
    assert make("micropolar", "auto").solver.graph_mode == "on"
    with pytest.raises(WarpsphError, match="--graph"):
        make("micropolar", "sometimes")


def test_a_capture_that_fails_falls_back_to_eager_steps(monkeypatch):
    """Where Warp or the driver cannot capture the step (say, no conditional graph nodes), the run
    warns and goes on without a graph, with the eager run's results (a capture runs nothing)."""
    import warp as wp

    class NoCapture(wp.ScopedCapture):
        def __enter__(self):
            raise RuntimeError("conditional graph nodes are not supported here")

    eager, graph = make("micropolar", "off"), make("micropolar", "on")
    monkeypatch.setattr(wp, "ScopedCapture", NoCapture)
    with pytest.warns(RuntimeWarning, match="graph capture of the step failed"):
        infos = steps(graph, 6)
    assert_same_infos(infos, steps(eager, 6))
    assert graph.solver.graph_mode == "off" and graph.solver.graph_captures == 0
    assert_same_state(eager, graph)


@pytest.mark.parametrize("case", ["cavity-shifting", "micropolar", "moving-obstacle", "taylor-green-position"])
def test_nothing_is_allocated_or_read_back_while_the_step_is_captured(case, monkeypatch):
    """A CUDA graph's loop bodies may not allocate, so every buffer must exist before the capture: the
    cavity starts at rest, so its first (eager) step shifts in no pass and the shifting's wall buffers
    must be reserved outside the pass loop. Nor may a captured step wait for the device or read an array
    back (a capture runs nothing, so the read would see stale data). Every Python-side Warp allocation,
    synchronisation and `.numpy()` is recorded here while the step is being captured (CPU captures would
    allow them, so this test is what stands for CUDA)."""
    import warp as wp

    sim = make(case, "on")
    during = []

    def record(owner, name):
        original = getattr(owner, name)

        def recording(*args, **kwargs):
            if sim.solver._capturing:
                during.append(name)
            return original(*args, **kwargs)

        monkeypatch.setattr(owner, name, recording)

    for name in ("zeros", "empty", "zeros_like", "empty_like", "clone", "ones", "full"):  # allocations (wp.array is a class: kept)
        record(wp, name)
    for name in ("synchronize", "synchronize_device", "synchronize_stream"):  # a host wait inside a CUDA capture is an error
        record(wp, name)
    record(wp.array, "numpy")  # a read during a capture would see data the capture has not produced
    # inside a conditional body (capture_if / capture_while) CUDA allows no allocation node, and Warp's
    # device scan allocates its scratch: no scan may run there
    depth = [0]

    def conditional(name):
        original = getattr(wp, name)

        def wrapped(condition, *bodies, **kwargs):
            def inside(body):
                if not callable(body):
                    return body

                def run(*a, **k):
                    depth[0] += 1
                    try:
                        return body(*a, **k)
                    finally:
                        depth[0] -= 1
                return run
            return original(condition, *[inside(b) for b in bodies], **{k: inside(v) for k, v in kwargs.items()})

        monkeypatch.setattr(wp, name, wrapped)

    for name in ("capture_if", "capture_while"):
        conditional(name)
    scan = wp.utils.array_scan

    def scan_outside_conditionals(*args, **kwargs):
        if sim.solver._capturing and depth[0]:
            during.append("array_scan in a conditional body")
        return scan(*args, **kwargs)

    monkeypatch.setattr(wp.utils, "array_scan", scan_outside_conditionals)
    steps(sim, 5)
    assert sim.solver.graph_captures == 1
    assert during == []



@pytest.mark.parametrize("graph", ["off", "on"])
def test_a_step_after_a_frame_refresh_reuses_its_lists(graph, monkeypatch, tmp_path):
    """A frame's `fluid_numpy()` (refresh) builds the solver's lists at the current positions; the next step
    starts from exactly those positions, so it skips its own search and compaction (`reuse_neighbors`).
    The state and the refreshed fields must equal, bit for bit (to round-off on a GPU), a run whose steps
    all search. A step after a reorder (every simulation.reorder_interval = 10 steps), set_fluid_numpy
    or load_checkpoint must search again. And the reusing step must read the refresh's lists: zeroing their
    gradients changes its result."""
    case = "cavity-shifting"
    plain, reusing = make(case, graph), make(case, graph)
    flags = []
    solver_step = reusing.solver.step

    def spy(state, *, dt_limit=math.inf, reuse_neighbors=False):
        flags.append(reuse_neighbors)
        return solver_step(state, dt_limit=dt_limit, reuse_neighbors=reuse_neighbors)

    monkeypatch.setattr(reusing.solver, "step", spy)
    for _ in range(12):
        steps(plain, 1)
        plain_fields = plain.fluid_numpy()
        plain._lists_built_at = None  # its next step searches
        steps(reusing, 1)
        reusing_fields = reusing.fluid_numpy()
        if EXACT:
            for key in ("density", "vorticity"):
                np.testing.assert_array_equal(reusing_fields[key], plain_fields[key], err_msg=key)
    assert flags == [False] + [True] * 9 + [False, True], flags  # the step from step_count 10 reorders first
    assert_same_state(plain, reusing)
    if graph == "on":
        assert reusing.solver.graph_replays >= 10
    reusing.solver.fluid_neighbors.pair_grad.zero_()  # both refreshed at the loop's end, same state
    steps(plain, 1)
    steps(reusing, 1)
    assert flags[-1] is True
    dv = np.abs(plain.fluid_numpy(refresh=False)["velocity"] - reusing.fluid_numpy(refresh=False)["velocity"]).max()
    assert dv > 1e-3, "the reusing step did not read the refreshed lists"
    x = reusing.fluid_numpy()["position"]
    reusing.set_fluid_numpy(position=x + np.array([1e-4, 0.0, 0.0]))
    steps(reusing, 1)
    assert flags[-1] is False, "a step after set_fluid_numpy(position=...) must search"
    reusing.save_checkpoint(tmp_path / "c.npz")
    reusing.fluid_numpy()
    steps(reusing, 1)  # saving moved nothing: reuses
    reusing.fluid_numpy()
    reusing.load_checkpoint(tmp_path / "c.npz")
    steps(reusing, 1)
    assert flags[-2:] == [True, False], "a step after load_checkpoint must search"


@pytest.mark.parametrize("case", ["micropolar", "moving-obstacle", "taylor-green-position"])
def test_a_captured_field_refresh_equals_the_eager_one(case):
    """`Simulation.refresh_fields` (an output frame's neighbours, density and curl) is captured and
    replayed like the step (`solvers.base.FieldRefresh`): after each of several steps, the replayed
    refresh gives the eager refresh's density and vorticity bit for bit, and the runs stay equal."""
    eager, graph = make(case, "off"), make(case, "on")
    for _ in range(6):
        steps(eager, 2), steps(graph, 2)
        fe, fg = eager.fluid_numpy(), graph.fluid_numpy()
        for key in ("density", "vorticity"):
            if EXACT:
                np.testing.assert_array_equal(fg[key], fe[key], err_msg=key)
            else:
                np.testing.assert_allclose(fg[key], fe[key], rtol=1e-4, atol=1e-3, err_msg=key)
    assert graph.solver.field_refresh.graph.replays >= 3
    assert eager.solver.field_refresh.graph.replays == 0
    assert_same_state(eager, graph)
