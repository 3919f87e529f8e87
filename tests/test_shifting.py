"""Particle shifting (warpsph/shifting.py): dx_i = -A h |v|_max dt grad C_i, v_i <- v_i + G_i dx_i.

Checked against what the formula implies: a uniform lattice is a fixed point (grad C = 0 by symmetry),
a disordered arrangement relaxes towards uniform kernel sums, a linear velocity field is carried
exactly (G_i is exact for linear fields), and particles under a free surface (C_i < 0.95) stay put.
"""
import numpy as np
import pytest

import warpsph
import warpsph.cli
from warpsph.shifting import ParticleShifting

R = 0.025
DX = 2 * R


@pytest.fixture
def box(periodic_box, device):
    """box(periodic, dimension=2) -> a Simulation: a unit 2D square (20 x 20 particles) or a 0.5 m 3D cube
    (10^3), periodic or free on every side, no walls, no gravity."""

    def build(periodic: bool, dimension: int = 2):
        size = 1.0 if dimension == 2 else 0.5
        return warpsph.Simulation(periodic_box(r=R, size=size, dimension=dimension, periodic=periodic), device=device)

    return build


def shift(sim, strength: float, times: int = 1, **options):
    """Apply the shifting step `times` times with fresh neighbour lists and densities each time, each
    step with A h |v|_max dt = strength h^2 (|v|_max dt = h: the largest shift factor a CFL-limited
    step could reach is cfl 2r = 0.2 h, so one step here is 5 such steps), split into passes of at
    most MAX_STEP_FACTOR h^2."""
    shifting = ParticleShifting(strength, **options)
    h = sim.model.support_radius
    for _ in range(times):
        sim.solver.update_neighbors(sim.state)
        sim.solver.compute_density(sim.state)
        shifting.apply(sim.solver, sim.state, dt=1.0, max_speed=h)


def kernel_sum_spread(sim) -> float:
    """Standard deviation of rho_i / rho0 (the kernel sums) over the particles."""
    sim.solver.update_neighbors(sim.state)
    sim.solver.compute_density(sim.state)
    return float(np.std(sim.state.density.numpy() / sim.model.rest_density))


@pytest.mark.parametrize("dimension", [2, 3])
def test_a_uniform_lattice_is_left_where_it_is(box, dimension):
    """Periodic lattice: grad C_i = 0 by symmetry, so no particle moves (float32 round-off: 1e-6 of 2r)."""
    sim = box(periodic=True, dimension=dimension)
    x0 = sim.fluid_numpy()["position"]
    shift(sim, 0.04)
    assert np.abs(sim.fluid_numpy()["position"] - x0).max() < 1e-6 * DX


def test_shifting_relaxes_a_disordered_arrangement(box):
    """Periodic lattice jittered by up to 0.3 (2r) per axis, at rest: 100 passes at s = 0.04 make the
    density sums at least 4 x more uniform and raise the smallest particle distance by 0.2 (2r)
    (measured: spread of rho / rho0 0.120 -> 0.010, nearest pair 0.46 -> 0.87 of 2r); the particles stay at rest."""
    sim = box(periodic=True)
    rng = np.random.default_rng(3)
    x = sim.fluid_numpy()["position"]
    x[:, :2] += rng.uniform(-0.3, 0.3, size=(len(x), 2)) * DX
    sim.set_fluid_numpy(position=x)
    spread0 = kernel_sum_spread(sim)

    def nearest(p):
        d = p[:, None, :2] - p[None, :, :2]
        d -= np.round(d)  # unit periodic box: minimum image
        r = np.sqrt((d**2).sum(-1))
        np.fill_diagonal(r, np.inf)
        return r.min() / DX

    near0 = nearest(x)
    shift(sim, 0.04, times=100)
    f = sim.fluid_numpy()
    spread = kernel_sum_spread(sim)
    print(f"density-sum spread {spread0:.4f} -> {spread:.4f}, nearest pair {near0:.3f} -> {nearest(f['position']):.3f} (2r)")
    assert spread < spread0 / 4, (spread0, spread)
    assert nearest(f["position"]) > near0 + 0.2
    assert np.abs(f["velocity"]).max() == 0.0


def test_a_linear_velocity_field_is_carried_exactly_and_free_surface_particles_stay(box):
    """Free 20 x 20 block (free surface all round) jittered by 0.2 (2r), velocity v = A x: after one pass
    every shifted particle holds v = A x at its new place (G_i is exact for linear fields; float32
    round-off: below 2e-6 m/s for |v| ~ 1 m/s); particles whose support is cut by the free surface (rho_i < 0.95 rho0) do not move
    (measured: 84 % of the outermost row), and interior particles do."""
    sim = box(periodic=False)
    rng = np.random.default_rng(5)
    x = sim.fluid_numpy()["position"]
    edge = np.minimum.reduce([x[:, 0], 1 - x[:, 0], x[:, 1], 1 - x[:, 1]]) < DX  # the outermost row
    x[:, :2] += rng.uniform(-0.2, 0.2, size=(len(x), 2)) * DX
    a = np.array([[0.3, 1.0, 0.0], [-0.5, -0.3, 0.0], [0.0, 0.0, 0.0]])  # [1/s]
    sim.set_fluid_numpy(position=x, velocity=x @ a.T)
    before = sim.fluid_numpy()  # positions and velocities as stored (float32), densities at those positions
    x, v = before["position"], before["velocity"]
    surface = before["density"] < 0.95 * sim.model.rest_density
    shift(sim, 0.04)
    f = sim.fluid_numpy()
    moved = np.any(f["position"] != x, axis=1)
    print(f"moved {moved.mean():.2f} of all, {moved[edge].mean():.2f} of the outermost row")
    assert moved[~edge].mean() > 0.6
    assert not moved[surface].any() and surface[edge].mean() > 0.75
    assert np.array_equal(f["velocity"][~moved], v[~moved])
    err = np.abs(f["velocity"] - f["position"] @ a.T)[moved].max()
    assert err < 2e-6, err  # float32 round-off of |A x| ~ 1 m/s


@pytest.mark.parametrize("value, reason", [("-0.01", "must be in [0, 6]"), ("7", "must be in [0, 6]"), ('"strong"', "expected a number")])
def test_shifting_key_is_validated(tmp_path, value, reason):
    scene = tmp_path / "bad.toml"
    text = (warpsph.cli.shipped_scenes()["hydrostatic_2d"]).read_text()
    scene.write_text(text.replace("[fluid]", f"[fluid]\nshifting = {value}", 1))
    with pytest.raises(warpsph.WarpsphError) as e:
        warpsph.load_scene(scene)
    assert "bad.toml" in str(e.value) and f"fluid.shifting: {reason}" in str(e.value), str(e.value)


def test_a_linear_velocity_field_is_carried_exactly_in_3d(box):
    """The same in a free 10^3 cube jittered by 0.2 (2r): v = A x holds at the shifted places."""
    sim = box(periodic=False, dimension=3)
    rng = np.random.default_rng(7)
    x = sim.fluid_numpy()["position"]
    x += rng.uniform(-0.2, 0.2, size=x.shape) * DX
    a = np.array([[0.2, 1.0, -0.4], [-0.5, 0.1, 0.3], [0.6, -0.2, -0.3]])  # [1/s], trace 0
    sim.set_fluid_numpy(position=x, velocity=x @ a.T)
    x = sim.fluid_numpy()["position"]
    shift(sim, 0.04)
    f = sim.fluid_numpy()
    moved = np.any(f["position"] != x, axis=1)
    assert moved.sum() > 0.1 * len(x)
    err = np.abs(f["velocity"] - f["position"] @ a.T)[moved].max()
    assert err < 2e-6, err


def test_the_shift_scales_with_speed_times_dt_and_a_fluid_at_rest_stays(box):
    """dx_i = -A h |v|_max dt grad C_i: a step of half the dt shifts half as far (the same shift per
    unit time, whatever limits the step), and with |v|_max = 0 nothing moves."""
    moves = []
    for dt, speed in ((1.0, 0.1), (0.5, 0.1), (1.0, 0.0)):
        sim = box(periodic=True)
        rng = np.random.default_rng(3)
        x = sim.fluid_numpy()["position"]
        x[:, :2] += rng.uniform(-0.3, 0.3, size=(len(x), 2)) * DX
        sim.set_fluid_numpy(position=x)
        x = sim.fluid_numpy()["position"]
        sim.solver.update_neighbors(sim.state)
        sim.solver.compute_density(sim.state)
        ParticleShifting(0.02).apply(sim.solver, sim.state, dt=dt, max_speed=speed)
        moves.append(sim.fluid_numpy()["position"] - x)
    full, half, rest = moves
    length = np.linalg.norm(full, axis=1)
    assert length.max() > 1e-3 * DX and length.max() < 0.09 * DX  # below the 0.1 (2r) clamp: linear
    np.testing.assert_allclose(half, 0.5 * full, atol=1e-7)
    assert np.abs(rest).max() == 0.0


def test_next_to_walls_a_couette_flow_is_carried_to_the_extrapolation_error(couette_scene):
    """Plane Couette flow u = U y / H between a floor at rest and a lid at U (periodic in x, 2r = 0.02,
    H = 0.2), jittered by 0.15 (2r): after one pass the particles farther than h from the walls carry
    u exactly (float32), and next to the walls, where G_i takes the walls at the viscosity's Adami
    velocities 2 v_wall - v~_b, the error is a few per cent of |G| |dx| (measured: mean 1.7 %, max
    11 %; with the prescribed wall velocities instead 10 % and 34 %)."""
    height, speed = 0.2, 1.0
    sim = warpsph.Simulation(couette_scene(r=0.01, height=height, width=0.2))
    rng = np.random.default_rng(2)
    x = sim.fluid_numpy()["position"]
    x[:, :2] += rng.uniform(-0.15, 0.15, size=(len(x), 2)) * 0.02
    v = np.zeros_like(x)
    v[:, 0] = speed * x[:, 1] / height
    sim.set_fluid_numpy(position=x, velocity=v)
    x = sim.fluid_numpy()["position"]
    h = sim.model.support_radius
    shift(sim, 0.04)
    f = sim.fluid_numpy()
    dx = np.linalg.norm(f["position"] - x, axis=1)
    moved = dx > 0
    err = np.abs(f["velocity"][:, 0] - speed * f["position"][:, 1] / height)
    near = np.minimum(x[:, 1], height - x[:, 1]) < h
    relative = err[moved & near] / (speed / height * dx[moved & near])
    assert moved.sum() > 50 and (moved & near).sum() > 20
    assert err[moved & ~near].max() < 1e-6
    assert relative.mean() < 0.05 and relative.max() < 0.25, (relative.mean(), relative.max())


def test_the_per_step_cap_keeps_a_strong_shift_stable():
    """The factor A |v|_max dt / h is capped at 0.06 per pass (MAX_STEP_FACTOR), at most 8 passes per
    step (MAX_PASSES), beyond which the step's shift is capped. The Re = 1000 cavity at 25 x 25 with
    A = 6 at dt = 8 ms asks for 10 |v|_max / U passes' worth per step: once the flow is going it runs
    8 passes of 0.06, capped, and it runs 1 s with the density error below 10 % (measured: in one
    uncapped pass of 0.75 per step at dt = 5 ms the same run blew up at 0.6 s; at 50 x 50 one pass of
    0.19 per step, A = 1.5, blew up within 0.4 s and a cap of 0.1 within 1.3 s)."""
    from warpsph.shifting import MAX_PASSES, MAX_STEP_FACTOR

    assert MAX_STEP_FACTOR == 0.06 and MAX_PASSES == 8
    scene = warpsph.load_scene(warpsph.cli.shipped_scenes()["lid_driven_cavity_2d"],
                               overrides=["simulation.particle_radius=0.02", "simulation.end_time=1.0", "fluid.viscosity=0.001",
                                          "fluid.shifting=6", "simulation.dt_max=0.008"])
    sim = warpsph.Simulation(scene)
    passes = []  # (passes, factor per pass) of every step, as the device planned them
    summary = sim.run(progress=lambda s: passes.append(s.solver.shifting.last_plan()))
    assert summary.max_density_error < 0.10
    assert max(p for p, _ in passes) == MAX_PASSES
    capped = [f for p, f in passes if p == MAX_PASSES]
    h = sim.model.support_radius
    assert capped and all(f <= MAX_STEP_FACTOR * h * h * (1 + 1e-9) for f in capped)


def test_the_cap_is_the_step_that_relaxes_the_stiffest_lattice_mode_without_overshoot(box):
    """Linearised about the periodic h = 4r lattice, one shift step s [m^2] multiplies a position mode by
    1 - s lambda. The stiffest mode has alternate columns moving against each other along x
    (displacement eps (-1)^ix e_x), with lambda h^2 = 15.96 from the kernel's Hessian
    (sum_j (m / rho0) H_W(x_j) (1 - cos k.x_j), k = pi / 2r). With s = 0.03 h^2 the mode keeps
    1 - 0.03 x 15.96 = 0.52 of its amplitude; with s = 0.06 h^2 (the cap) 0.04, the same sign. A step
    asked for more is split into passes of at most the cap, each at fresh pair data: s = 0.1 h^2 runs
    as two passes of 0.05 h^2, (1 - 0.05 x 15.96)^2 = 0.040; s = 0.5 h^2 in one pass
    (1 - 0.5 x 15.96 = -7) would be an explosive overshoot, as 8 passes of 0.06 h^2 (MAX_PASSES, then
    capped) it keeps 0.04^8 ~ 0."""
    from warpsph.shifting import MAX_PASSES

    assert MAX_PASSES == 8
    sim = box(periodic=True)
    x0 = sim.fluid_numpy()["position"]
    sign = (-1.0) ** np.round((x0[:, 0] - R) / DX)
    eps = 1e-3 * DX
    for strength, expected in ((0.03, 1 - 0.03 * 15.96), (0.06, 1 - 0.06 * 15.96), (0.1, (1 - 0.05 * 15.96) ** 2),
                               (0.5, (1 - 0.06 * 15.96) ** 8)):
        sim.set_fluid_numpy(position=x0 + np.c_[eps * sign, np.zeros((len(sign), 2))])
        shift(sim, strength)
        ratio = float(np.mean((sim.fluid_numpy()["position"][:, 0] - x0[:, 0]) * sign) / eps)
        assert ratio == pytest.approx(expected, abs=0.01), (strength, ratio)


def test_compressed_particles_are_left_to_the_pressure_solve(box):
    """Periodic 20 x 20 lattice with its centre squeezed (positions within 0.2 m of the middle pulled in
    by up to 8 %), with the compression threshold 1.05 that warpsph.Simulation uses: particles whose
    kernel sum is above 1.05 rho0 do not move (the pressure solve is removing that compression;
    shifting them too over-corrects: a start-up at a lattice that does not fit the cavity reached +38 %
    at A = 2, tests/test_shipped_scenes.py), particles below it do."""
    sim = box(periodic=True)
    x = sim.fluid_numpy()["position"]
    d = x[:, :2] - 0.5
    dist = np.linalg.norm(d, axis=1)
    x[:, :2] = 0.5 + d * (1.0 - 0.08 * np.clip(1.0 - dist / 0.2, 0.0, 1.0))[:, None]
    sim.set_fluid_numpy(position=x)
    before = sim.fluid_numpy()
    compressed = before["density"] > 1.05 * sim.model.rest_density
    shift(sim, 0.04, compression_threshold=1.05)  # as warpsph.Simulation sets it
    moved = np.any(sim.fluid_numpy()["position"] != before["position"], axis=1)
    assert compressed.sum() >= 4, compressed.sum()
    assert not moved[compressed].any()
    shipped = warpsph.Simulation(warpsph.load_scene(warpsph.cli.shipped_scenes()["lid_driven_cavity_2d"],
                                                    overrides=["simulation.particle_radius=0.05"]))
    assert shipped.solver.shifting.compression_threshold == 1.05
    assert moved[~compressed & (dist < 0.2)].mean() > 0.9


def test_a_later_pass_sees_the_density_at_the_moved_positions():
    """Between passes the solver keeps the step's pairs and recomputes rho_i at the moved positions
    (`refresh_pairs`; every pass computes x_ij, W_ij and gradW_ij from the current positions itself)
    instead of searching again. After random moves of up to 0.05 h (a step's largest, 0.1 (2r), over
    all its passes) in the cavity, rho_i must equal the fresh density sum minus the W of the pairs that
    the moves brought within h (rho_fresh - rho_refreshed = sum over new pairs of m W_ij or psi_b W_ib;
    two particles closing by at most 0.1 h end beyond 0.9 h, where W / W(0) <= 2 (0.1)^3 = 0.002), and
    the pairs the moves took beyond h add nothing."""
    scene = warpsph.load_scene(warpsph.cli.shipped_scenes()["lid_driven_cavity_2d"], overrides=["simulation.particle_radius=0.02"])
    sim = warpsph.Simulation(scene)
    sim.step()
    solver, state, m = sim.solver, sim.state, sim.model
    h = m.support_radius
    solver.update_neighbors(state)
    rng = np.random.default_rng(5)
    x = state.position.numpy()
    step = rng.normal(size=x.shape) * np.array([1.0, 1.0, 0.0])
    step *= (0.05 * h * rng.random(len(x)) / np.linalg.norm(step, axis=1))[:, None]
    moved = (x + step).astype(np.float32)
    state.position.assign(moved)

    def pairs(nl):
        off, idx = nl.offsets.numpy(), nl.indices.numpy()
        rows = np.repeat(np.arange(len(off) - 1), np.diff(off))
        return set(zip(rows.tolist(), idx[: off[-1]].tolist()))

    solver.refresh_pairs(state)
    kept = [pairs(solver.fluid_neighbors), pairs(solver.boundary_neighbors)]
    rho_refreshed = state.density.numpy().copy()
    solver.update_neighbors(state)
    solver.compute_density(state)
    fresh = [pairs(solver.fluid_neighbors), pairs(solver.boundary_neighbors)]
    psi = m.boundary_psi.numpy()
    wall = m.boundary_position.numpy()
    w0 = float(warpsph.sph.cubic_w_numpy(0.0, h, 2))
    missing = np.zeros(m.fluid_count)
    assert sum(len(old & new) for old, new in zip(kept, fresh)) > 5 * m.fluid_count  # the test has substance
    for old, new, points, weight in zip(kept, fresh, (moved, wall), (lambda j: m.particle_mass, lambda b: psi[b])):
        assert len(new - old) > 0
        for i, j in new - old:
            w = float(warpsph.sph.cubic_w_numpy(np.linalg.norm(moved[i].astype(np.float64) - points[j]), h, 2))
            assert w < 2e-3 * w0
            missing[i] += weight(j) * w
    np.testing.assert_allclose(state.density.numpy() - rho_refreshed, missing, atol=1e-3)  # kg/m^3, float32 sums of ~1000
