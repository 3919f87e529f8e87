"""Moving walls and no-slip: plane Couette flow and the lid-driven cavity against Ghia et al. (1982)."""
import numpy as np
import pytest
import warp as wp

import warpsph
import warpsph.cli
from warpsph.probes import cavity_centerline_profiles

U = 1.0


def test_couette_profile_is_linear_with_no_slip_at_both_walls(couette_scene):
    """Steady plane Couette flow: u(y) = U y / H, v = 0. After 2.5 diffusion times H^2 / nu the
    transient has decayed to exp(-pi^2 2.5) ~ 2e-11; the least-squares line through the row means must
    have slope U / H within 2 % and cross u = 0 within r / 4 of the wall surface y = 0 (no-slip where the
    wall is, not at the boundary particles 1.1 r behind it)."""
    r, H = 0.01, 0.2
    sim = warpsph.Simulation(couette_scene(r=r, height=H, end_time=2.0))
    sim.run()
    f = sim.fluid_numpy(refresh=False)
    x, v = f["position"], f["velocity"]
    rows = np.unique(np.round(x[:, 1] / r) * r)
    u = np.array([v[np.abs(x[:, 1] - y) < r, 0].mean() for y in rows])
    slope, intercept = np.polyfit(rows, u, 1)
    assert slope * H / U == pytest.approx(1.0, abs=0.02)
    assert abs(-intercept / slope) < 0.25 * r
    assert np.abs(v[:, 1]).max() < 0.02 * U


def couette_no_slip_planes(shifting: float, r=0.01, height=0.2, width=0.2):
    """Plane Couette flow (floor at rest, lid at U = 1 m/s, periodic in x) with the shipped Re = 100 cavity's
    fluid, solver and dt (nu = 0.01, its spacing 2r = 0.02, DFSPH with tension, the consistent viscosity) and
    shifting strength A = shifting, after 3 diffusion times H^2 / nu (the transient exp(-3 pi^2) ~ 1e-13 of
    U): the line through the particles' u(y), averaged over 10 samples in the next 0.4 s, gives
    (slope H / U, where it reaches u = 0 below y = 0 [r], where it reaches U above y = H [r])."""
    cavity = warpsph.load_scene(warpsph.cli.shipped_scenes()["lid_driven_cavity_2d"])
    nu, dt_max = cavity.fluid.viscosity, cavity.simulation.dt_max
    end = 3.0 * height**2 / nu
    sim = warpsph.Simulation(warpsph.parse_scene({
        "simulation": {"dimension": 2, "particle_radius": r, "gravity": [0, 0], "end_time": end + 0.4, "fps": 5, "dt_max": dt_max},
        "domain": {"min": [0, -0.1], "max": [width, height + 0.1], "periodic": ["x"]},
        "solver": {"name": cavity.solver.name, "tension": cavity.solver.options["tension"]},
        "fluid": {"viscosity": nu, "shifting": shifting, "viscosity_operator": cavity.fluid.viscosity_operator},
        "fluid_blocks": [{"min": [0, 0], "max": [width, height]}],
        "walls": [{"name": "Bottom", "min": [0, 0], "max": [width, height], "faces": ["-y"], "layers": 2},
                  {"name": "Top", "min": [0, 0], "max": [width, height], "faces": ["+y"], "velocity": [U, 0], "layers": 2}],
    }))
    sim.run(end_time=end)
    y, u = [], []
    for t in end + 0.04 * np.arange(1, 11):
        sim.run(end_time=float(t))
        f = sim.fluid_numpy()
        y.append(f["position"][:, 1])
        u.append(f["velocity"][:, 0])
    slope, intercept = np.polyfit(np.concatenate(y), np.concatenate(u), 1)
    return slope * height / U, (intercept / slope) / r, ((U - intercept) / slope - height) / r


def test_the_cavity_shifting_keeps_couette_no_slip_at_the_walls():
    """Shifting moves the no-slip plane of a sheared wall layer off the wall: plane Couette flow u = U y / H
    with the shipped Re = 100 cavity's settings must reach u = 0 and u = U within 0.2 r of the wall surfaces
    and have its slope U / H within 3 %. Measured (planes beyond each wall): 0.14 r, slope -1.4 % at the
    scene's A = 1; A = 0.5 / 0.7 / 1.5 / 2 / 3: 0.09 / 0.11 / 0.18 / 0.22 / 0.28 r; A = 0: 0.52 r (the
    unshifted arrangement disorders, row scatter 0.023 U). The wall slip is the lid-layer error of the
    cavity's u profile (docs/validation.md)."""
    cavity = warpsph.load_scene(warpsph.cli.shipped_scenes()["lid_driven_cavity_2d"])
    slope, below, above = couette_no_slip_planes(cavity.fluid.shifting)
    print(f"Couette, A = {cavity.fluid.shifting:g}: slope {slope:.4f} U / H, u = 0 at {below:+.3f} r, u = U at H {above:+.3f} r")
    assert abs(below) < 0.2 and abs(above) < 0.2, (below, above)
    assert slope == pytest.approx(1.0, abs=0.03)


def poiseuille_profile(operator, r=0.01, height=0.2, nu=0.05, force=0.4, free_slip_top=False):
    """Steady plane Poiseuille flow driven by a body force f in +x between a no-slip wall y = 0 and a
    no-slip (or free-slip) wall y = H, periodic in x, after 2.5 diffusion times H^2 / nu:
    (row heights y, row mean u, analytic u(y) = f y (H - y) / (2 nu), or f y (2H - y) / (2 nu) under a
    free-slip top: the lower half of a channel 2H wide) [m, m/s]."""
    walls = [{"name": "Plates", "min": [0, 0], "max": [height, height], "faces": ["-y", "+y"], "layers": 2}]
    if free_slip_top:
        walls = [{"name": "Floor", "min": [0, 0], "max": [height, height], "faces": ["-y"], "layers": 2},
                 {"name": "Lid", "min": [0, 0], "max": [height, height], "faces": ["+y"], "layers": 2, "slip": "free-slip"}]
    sim = warpsph.Simulation(warpsph.parse_scene({
        "simulation": {"dimension": 2, "particle_radius": r, "gravity": [force, 0],
                       "end_time": 2.5 * height**2 / nu, "fps": 5},
        "domain": {"min": [0, -0.1], "max": [height, height + 0.1], "periodic": ["x"]},
        "fluid": {"viscosity": nu, "viscosity_operator": operator},
        "fluid_blocks": [{"min": [0, 0], "max": [height, height]}],
        "walls": walls,
    }))
    sim.run()
    f = sim.fluid_numpy(refresh=False)
    x, v = f["position"], f["velocity"]
    rows = np.round((x[:, 1] - r) / (2 * r))
    y = np.array([x[rows == k, 1].mean() for k in np.unique(rows)])
    u = np.array([v[rows == k, 0].mean() for k in np.unique(rows)])
    width = 2 * height if free_slip_top else height
    return y, u, force * y * (width - y) / (2 * nu)


@pytest.mark.parametrize("operator", ["consistent", "standard"])
def test_poiseuille_profile(operator):
    """Plane Poiseuille flow, u(y) = f y (H - y) / (2 nu), u_max = f H^2 / (8 nu) = 0.04 m/s (H = 0.2 m,
    nu = 0.05 m^2/s, f = 0.4 m/s^2, 2r = H / 10); the transient has decayed to exp(-pi^2 2.5) ~ 2e-11.
    The consistent operator is within 3 % of u_max and 5 % RMS of the profile (measured +1.1 % and 2.2 %;
    0.6 % and 0.8 % at 2r = H / 20). The standard operator (docs/methods.md) overshoots by a resolution-
    independent third (measured u_max 1.38 x, and 1.37 x at 2r = H / 20): the flow keeps its rows, and
    on rows the standard form gives 0.65 x the Laplacian of a shear profile."""
    y, u, exact = poiseuille_profile(operator)
    peak = u.max() / exact.max()
    rms = np.sqrt(np.mean((u - exact) ** 2)) / exact.max()
    if operator == "consistent":
        assert abs(peak - 1.0) < 0.03 and rms < 0.05, (peak, rms)
    else:
        assert peak > 1.2, (peak, rms)  # the documented bias, so the bound above is not met by chance


def test_free_slip_wall_carries_no_shear_with_the_consistent_operator():
    """Half a Poiseuille channel: no-slip floor y = 0, free-slip wall y = H (the channel's centre plane),
    u(y) = f y (2H - y) / (2 nu), u_max = f H^2 / (2 nu) = 0.16 m/s at the free-slip wall. With the
    consistent operator the free-slip wall particles enter at the fluid's own interpolated velocity (no
    shear across the wall): u_max within 3 % and the profile within 5 % RMS (measured +0.6 % and 0.7 %;
    +1.1 % and 1.3 % after 10 H^2 / nu). After the 2.5 H^2 / nu run here the slowest mode, rate
    nu (pi / 2H)^2, has decayed to exp(-pi^2 2.5 / 4) ~ 2e-3 of its start."""
    y, u, exact = poiseuille_profile("consistent", free_slip_top=True)
    peak = u.max() / exact.max()
    rms = np.sqrt(np.mean((u - exact) ** 2)) / exact.max()
    assert abs(peak - 1.0) < 0.03 and rms < 0.05, (peak, rms)


def test_coarse_lid_driven_cavity_against_ghia():
    """Lid-driven cavity, Re = U L / nu = 100, 25 x 25 particles (2r = 0.04), classical SPH (the shipped
    scene: DFSPH with tension, particle shifting and the consistent viscosity, no vorticity method): the
    profiles u on x = 0.5 and v on y = 0.5, averaged over t = 12..16 s every 0.1 s (the SPH flow keeps
    fluctuating by a few per cent around its steady state), are within RMS 0.07 U of Ghia et al. (1982)
    (measured: 0.033 / 0.016 U with the scene's A = 1; 0.058 / 0.028 U with A = 3; with A = 2, sampled every 0.5 s, 0.051 / 0.021 U; with shifting A = 0.7 and the
    lid velocity in the density rate 0.040 / 0.022 U; plain DFSPH 0.042 / 0.026 U). This is the coarse
    version of scripts/validate_cavity.py (bar 0.01 U at 50 x 50): at 2r = 0.04 the near-lid stations
    y >= 0.96 lie within one particle spacing of the wall."""
    scene = warpsph.load_scene(warpsph.cli.shipped_scenes()["lid_driven_cavity_2d"],
                               overrides=["simulation.particle_radius=0.02", "simulation.end_time=16.0"])
    sim = warpsph.Simulation(scene)
    sim.run(end_time=12.0)
    samples = []
    for t in 12.0 + 0.1 * np.arange(1, 41):
        sim.run(end_time=float(t))
        (_, u, u_ref), (_, v, v_ref) = cavity_centerline_profiles(sim)  # first-order (MLS) interpolation
        samples.append((u, u_ref, v, v_ref))
    u, u_ref, v, v_ref = (np.mean([s[k] for s in samples], axis=0) for k in range(4))
    urms, vrms = float(np.sqrt(np.mean((u - u_ref) ** 2))), float(np.sqrt(np.mean((v - v_ref) ** 2)))
    print(f"cavity 25 x 25: u RMS {urms:.4f} U, v RMS {vrms:.4f} U")
    assert urms < 0.07 and vrms < 0.07, f"u RMS {urms:.4f}, v RMS {vrms:.4f}"



def density_rate_and_difference(sim, delta, move):
    """(D rho / Dt from `sph.density_rate` at time 0, the central difference (rho(delta) - rho(-delta)) /
    (2 delta) of the density sum) per particle [kg/m^3/s]; `move(t)` places the particles and walls at
    time t [s]."""
    from warpsph.sph import density_rate_kernel

    solver, state = sim.solver, sim.state
    rho = {}
    for t in (delta, -delta, 0.0):
        move(t)
        solver.update_neighbors(state)
        solver.compute_density(state)
        rho[t] = state.density.numpy().astype(np.float64)
    rate = wp.zeros(sim.model.fluid_count, dtype=float, device=sim.device)
    wp.launch(density_rate_kernel, dim=sim.model.fluid_count, inputs=[solver.ctx, state.position, state.velocity], outputs=[rate], device=sim.device)
    return rate.numpy().astype(np.float64), (rho[delta] - rho[-delta]) / (2.0 * delta)


def test_density_rate_is_the_rate_of_the_density_sum_under_a_sliding_lid(couette_scene):
    """D rho_i / Dt = d/dt (sum_j m W_ij + sum_b psi_b W_ib). A sliding lid keeps its particles in place,
    so it enters the rate with dx_b/dt = 0, not with its velocity U (which only the no-slip viscosity and
    the curls see). Couette set-up (lid at U = 1 m/s), the fluid lattice shifted by r / 2 along the
    walls (so no row is centred between wall particles) and moving at u = 0.3 m/s; central difference over
    +-2 ms. The rows next to the walls slide over the walls' particle rows, so their kernel sums change
    (the rate is not zero there); with the lid velocity in the rate the top row would be off by
    psi U |sum_b gradW_ib,x|, about 130 kg/m^3/s."""
    r = 0.01
    sim = warpsph.Simulation(couette_scene(r=r))
    x = sim.fluid_numpy()["position"] + [0.5 * r, 0.0, 0.0]
    u = np.tile([0.3, 0.0, 0.0], (len(x), 1))
    sim.set_fluid_numpy(velocity=u)
    rate, difference = density_rate_and_difference(sim, 2e-3, lambda t: sim.set_fluid_numpy(position=x + u * t))
    assert np.abs(rate).max() > 20.0, np.abs(rate).max()
    assert np.abs(rate - difference).max() < 1.0, np.abs(rate - difference).max()
