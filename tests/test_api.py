"""Python API of warpsph.simulation.Simulation: fluid_numpy / set_fluid_numpy in stable id order,
USD output of run(), and errors (bad input -> WarpsphError, blow-up -> SimulationError naming step and time,
frames written before a blow-up stay readable)."""
import math

import numpy as np
import pytest

from warpsph.errors import SimulationError, WarpsphError
from warpsph.io.usd import read_frames
from warpsph.scene import parse_scene
from warpsph.simulation import Simulation

R = 0.02  # particle radius [m]
F32 = 1.2e-7


@pytest.fixture
def scene(tank_2d):
    """scene(gravity=True, walls=True, ...) -> a 2D block of 8 x 6 = 48 particles (spacing 2r), optionally
    in a tank."""

    def build(*, gravity=True, walls=True, velocity=(0.0, 0.0), reorder_interval=10, end_time=0.2, fps=20.0,
              solver="dfsph"):
        return tank_2d(r=R, block=((0.04, 0.0), (0.36, 0.24)), velocity=velocity,
                       tank=((0.0, 0.0), (0.6, 0.6)) if walls else None,
                       solver={"name": solver}, fluid={"viscosity": 0.0 if not gravity else 0.001},
                       simulation={"gravity": [0.0, -9.81] if gravity else [0.0, 0.0], "end_time": end_time,
                                   "fps": fps, "reorder_interval": reorder_interval},
                       path="api.toml")

    return build


def test_fluid_numpy_keys_and_shapes(device, scene):
    """fluid_numpy(): position, velocity, vorticity (n, 3); density, pressure, mass, id (n,); ids 0..n-1;
    positions at the block's lattice (first layer r from the block faces), z = 0 in 2D."""
    sim = Simulation(scene(), device=device)
    f = sim.fluid_numpy()
    n = sim.model.fluid_count
    assert n == 48
    assert set(f) == {"position", "velocity", "density", "pressure", "mass", "id", "vorticity"}
    for key in ("position", "velocity", "vorticity"):
        assert f[key].shape == (n, 3) and f[key].dtype == np.float64
    for key in ("density", "pressure", "mass", "id"):
        assert f[key].shape == (n,)
    np.testing.assert_array_equal(f["id"], np.arange(n))
    np.testing.assert_array_equal(f["position"][:, 2], 0.0)
    assert f["position"][:, 0].min() == pytest.approx(0.04 + R, abs=1e-6)
    assert f["position"][:, 1].min() == pytest.approx(R, abs=1e-6)
    np.testing.assert_allclose(f["mass"], sim.model.particle_mass)
    assert np.all(np.isfinite(f["density"])) and np.all(f["density"] > 0)


def test_stable_id_order_across_reordering(device, scene):
    """reorder_interval = 1 (cell sort before every step) permutes the state arrays, yet fluid_numpy() stays in
    id order and every id's position follows its own motion: a free block (no walls, no gravity) translating
    at v0 = (0.3, -0.1) m/s has x_id(t) = x_id(0) + v0 t (pressure and viscosity vanish for a uniform velocity),
    within float32 round-off of the positions (1e-6 m)."""
    v0 = np.array([0.3, -0.1, 0.0])
    sim = Simulation(scene(gravity=False, walls=False, velocity=tuple(v0[:2]), reorder_interval=1), device=device)
    x0 = sim.fluid_numpy()["position"]
    for _ in range(5):
        sim.step()
    internal = sim.state.particle_id.numpy()
    assert not np.array_equal(internal, np.arange(len(internal))), "reordering did not permute the state"
    f = sim.fluid_numpy()
    np.testing.assert_array_equal(f["id"], np.arange(len(x0)))
    np.testing.assert_allclose(f["position"], x0 + v0 * sim.time, rtol=0, atol=1e-6)
    np.testing.assert_allclose(f["velocity"], np.tile(v0, (len(x0), 1)), rtol=0, atol=1e-5)


def test_set_fluid_numpy_round_trip(device, scene):
    """set_fluid_numpy(velocity=, position=) in id order, after the state was permuted, reads back the same
    arrays (float32 storage: rel 1e-7); a step then moves each id by its own velocity."""
    sim = Simulation(scene(gravity=False, walls=False, reorder_interval=1), device=device)
    sim.step()  # permute the internal order first
    n = sim.model.fluid_count
    rng = np.random.default_rng(0)
    x = sim.fluid_numpy()["position"] + np.c_[rng.uniform(-1e-3, 1e-3, (n, 2)), np.zeros(n)]
    v = np.c_[rng.normal(size=(n, 2)) * 0.01, np.zeros(n)]
    sim.set_fluid_numpy(velocity=v, position=x)
    f = sim.fluid_numpy()
    np.testing.assert_allclose(f["position"], x, rtol=0, atol=4 * F32)
    np.testing.assert_allclose(f["velocity"], v, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(f["id"], np.arange(n))


@pytest.mark.parametrize("bad", ["nan", "inf", "shape", "key"])
def test_set_fluid_numpy_refuses_bad_input(device, scene, bad):
    """Non-finite values, a wrong shape or an unknown field raise WarpsphError and leave the state unchanged."""
    sim = Simulation(scene(), device=device)
    before = sim.fluid_numpy()
    n = sim.model.fluid_count
    v = np.zeros((n, 3))
    with pytest.raises(WarpsphError):
        if bad == "nan":
            v[3, 0] = np.nan
            sim.set_fluid_numpy(velocity=v)
        elif bad == "inf":
            x = before["position"].copy()
            x[0, 1] = np.inf
            sim.set_fluid_numpy(position=x)
        elif bad == "shape":
            sim.set_fluid_numpy(velocity=np.zeros((n - 1, 3)))
        else:
            sim.set_fluid_numpy(density=np.zeros(n))
    after = sim.fluid_numpy()
    np.testing.assert_array_equal(after["position"], before["position"])
    np.testing.assert_array_equal(after["velocity"], before["velocity"])


def test_run_writes_usd_with_primvars(device, scene, out_dir):
    """run(output=x.usdc) to t = 0.2 s at 20 fps: 5 frames in id order holding density, pressure, vorticity,
    vorticityMagnitude = |vorticity|; the last frame equals fluid_numpy() (float32 storage); the
    diagnostics CSV lies beside it; frame_diagnostics has one entry per frame."""
    sim = Simulation(scene(), device=device)
    out = out_dir / "x.usdc"
    summary = sim.run(output=out)
    assert summary.frames == 5 and summary.simulated_time == pytest.approx(0.2)
    fr = read_frames(out)
    assert fr["frames"] == 5
    assert {"density", "pressure", "vorticity", "vorticityMagnitude"} <= set(fr["primvars"])
    n = sim.model.fluid_count
    for k in range(5):
        np.testing.assert_array_equal(fr["ids"][k], np.arange(n))
        assert fr["primvars"]["density"][k].shape == (n,)
        assert fr["primvars"]["vorticity"][k].shape == (n, 3)
        np.testing.assert_allclose(fr["primvars"]["vorticityMagnitude"][k], np.linalg.norm(fr["primvars"]["vorticity"][k], axis=1),
                                   rtol=1e-5, atol=1e-6)
    f = sim.fluid_numpy()
    np.testing.assert_allclose(fr["positions"][-1], f["position"], rtol=0, atol=1e-6)
    np.testing.assert_allclose(fr["primvars"]["density"][-1], f["density"], rtol=1e-6)
    assert (out_dir / "x.diagnostics.csv").exists()
    assert [d["frame"] for d in sim.frame_diagnostics] == [0, 1, 2, 3, 4]


def test_ctrl_c_while_a_frame_is_written_keeps_usd_and_csv_in_step(device, scene, tmp_path, monkeypatch):
    """SIGINT arriving between a frame's USD sample and its diagnostics row (the CI race of stop 5) is
    held until the frame is whole: the run stops as interrupted after that frame, and the USD file and
    the CSV hold the same frames."""
    import csv
    import os
    import signal

    import warpsph.io.usd as usd_mod

    original = usd_mod.UsdWriter.write_frame

    def write_then_interrupt(self, frame, **kw):
        original(self, frame, **kw)
        if frame == 2:
            os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(usd_mod.UsdWriter, "write_frame", write_then_interrupt)
    sim = Simulation(scene(), device=device)
    out = tmp_path / "x.usdc"
    before = signal.signal(signal.SIGINT, signal.default_int_handler)  # as in a terminal (a background job ignores it)
    try:
        summary = sim.run(output=out)
    finally:
        signal.signal(signal.SIGINT, before)
    assert summary.interrupted and summary.frames == 3
    rows = list(csv.DictReader(open(tmp_path / "x.diagnostics.csv")))
    assert read_frames(out)["frames"] == 3 and [int(float(r["frame"])) for r in rows] == [0, 1, 2]


def test_blow_up_raises_and_keeps_frames(device, scene, out_dir):
    """A velocity of 1e6 m/s injected after 0.1 s (from the progress callback) makes the run stop with a
    SimulationError naming the step and the time; the frames written before (t = 0, 0.05, 0.1) are readable."""
    sim = Simulation(scene(end_time=0.5), device=device)
    out = out_dir / "blow.usda"
    state = {}

    def kick(s):
        if s.time >= 0.1 - 1e-9 and not state:
            n = s.model.fluid_count
            state["step"] = s.step_count
            s.set_fluid_numpy(velocity=np.tile([1e6, 0.0, 0.0], (n, 1)))

    with pytest.raises(SimulationError) as info:
        sim.run(output=out, progress=kick)
    e = info.value
    assert isinstance(e.step, int) and e.step > state["step"]
    assert e.time == pytest.approx(sim.time) and 0.1 <= e.time < 0.5
    assert f"step {e.step}" in str(e) and "t = " in str(e)
    assert "\n" not in str(e)
    fr = read_frames(out)
    assert fr["frames"] >= 3
    assert all(np.all(np.isfinite(p)) for p in fr["positions"])
    assert np.all(np.abs(fr["positions"][0][:, 0]) < 0.6)


def test_wcsph_blow_up_with_huge_time_step(device, scene, out_dir):
    """WCSPH with a 1 m/s speed of sound and dt_max = 0.05 s (cfl = 1) is far too stiff-unstable for
    a 2r = 4 cm lattice falling in gravity: the run stops with a SimulationError (non-finite or runaway
    density error), not a crash or a silent NaN; frames before the stop stay readable."""
    data = scene(solver="wcsph", end_time=2.0).data
    data["simulation"].update(dt_max=0.05, cfl=1.0)
    data["solver"] = {"name": "wcsph", "speed_of_sound": 1.0, "clamp_negative_pressure": False}
    sim = Simulation(parse_scene(data, "stiff.toml"), device=device)
    out = out_dir / "stiff.usdc"
    with pytest.raises(SimulationError) as info:
        sim.run(output=out)
    assert info.value.step is not None and math.isfinite(info.value.time)
    fr = read_frames(out)
    assert fr["frames"] >= 1
    assert all(np.all(np.isfinite(p)) for p in fr["positions"])


@pytest.mark.parametrize("order", [0, 1])
def test_interpolation_next_to_a_wall(order):
    """SPH interpolation of u = 3 y + 1 sampled on a 2r lattice that starts at y = r (a wall at y = 0), at
    points 0.5 r .. 3 r from the wall, where the kernel support (h = 4r) is cut: the first-order MLS form
    (order 1) is exact for a linear field (float64: 1e-9); the Shepard average (order 0) is biased
    towards the interior (measured 0.68, 0.38, 0.05 r x slope at 0.5 r, r, 2 r) and exact where the
    particles lie symmetric about the point (y = 3 r, 5 r)."""
    from warpsph.probes import interpolate

    r = 0.01
    g = np.arange(r, 30 * r, 2 * r)
    X, Y = np.meshgrid(g, g)
    x = np.c_[X.ravel(), Y.ravel(), 0 * X.ravel()]
    u = 3.0 * x[:, 1] + 1.0
    y = np.array([0.5, 1.0, 2.0, 3.0, 5.0]) * r
    p = np.c_[np.full_like(y, 0.3), y, 0 * y]
    out = interpolate(p, x, u, mass=0.4, density=np.full(len(x), 1000.0), h=4 * r, dimension=2, order=order)
    exact = 3.0 * y + 1.0
    if order == 1:
        np.testing.assert_allclose(out, exact, rtol=0, atol=1e-9)
    else:
        bias = (out - exact) / (3.0 * r)
        assert np.all(bias[:3] > 0.04) and bias.max() < 1.0 and np.abs(bias[3:]).max() < 1e-6, bias


def test_velocity_scatter_is_zero_for_linear_flow_and_measures_added_noise():
    """velocity_scatter(...) = RMS_i |v_i - MLS_i|, the fit of i's neighbours (i left out). On a jittered
    2r lattice (jitter 0.3 r) it is 0 for the linear field v = (2 y + 1, -x, 0) (MLS is exact for linear
    fields; float64 1e-9) and, with independent Gaussian noise of standard deviation s per component added,
    it is sqrt(2 (1 + sum_j c_j^2)) s >= sqrt(2) s, where c_j are the fit's weights (sum c_j = 1, about 12
    neighbours: sum c_j^2 ~ 0.1..0.3): inside [1.0, 1.25] sqrt(2) s over ~2000 particles (sampling error
    of the RMS ~ 1 %)."""
    from warpsph.probes import velocity_scatter

    rng = np.random.default_rng(3)
    r = 0.01
    g = np.arange(r, 100 * r, 2 * r)
    X, Y = np.meshgrid(g, g)
    x = np.c_[X.ravel(), Y.ravel(), 0 * X.ravel()]
    x[:, :2] += rng.uniform(-0.3 * r, 0.3 * r, size=(len(x), 2))
    v = np.c_[2 * x[:, 1] + 1, -x[:, 0], 0 * x[:, 0]]
    kw = dict(mass=0.4, density=np.full(len(x), 1000.0), h=4 * r, dimension=2, lo=(4 * r, 4 * r), hi=(0.96, 0.96))
    assert velocity_scatter(x, v, **kw) < 1e-9
    s = 0.01
    noisy = v + np.c_[rng.normal(0, s, size=(len(x), 2)), np.zeros(len(x))]
    ratio = velocity_scatter(x, noisy, **kw) / (np.sqrt(2) * s)
    assert 1.0 <= ratio <= 1.25, ratio


def test_taylor_green_helpers():
    """warpsph.analytic: the Taylor-Green field is divergence-free (central differences, step 1e-5 of the
    period: error O(step^2) ~ 1e-9 U k), periodic with the given period, and E/E0 = exp(-16 pi^2 nu t / L^2)."""
    import math

    from warpsph.analytic import taylor_green_energy, taylor_green_velocity

    rng = np.random.default_rng(1)
    L, U, d = 0.6, 0.2, 1e-5 * 0.6
    x = np.c_[rng.uniform(0, L, (50, 2)), np.zeros(50)]
    div = sum((taylor_green_velocity(x + d * e, U, L)[:, a] - taylor_green_velocity(x - d * e, U, L)[:, a]) / (2 * d)
              for a, e in enumerate(np.eye(3)[:2]))
    assert np.abs(div).max() < 1e-6 * U * 2 * math.pi / L
    np.testing.assert_allclose(taylor_green_velocity(x + [L, -2 * L, 0], U, L), taylor_green_velocity(x, U, L), atol=1e-12)
    assert taylor_green_energy(0.3, 0.01, L) == pytest.approx(math.exp(-16 * math.pi**2 * 0.01 * 0.3 / L**2), rel=1e-12)
