"""DFSPH options for confined flows: the signed (tension) solve with relaxation."""
import numpy as np
import pytest

import warpsph
from warpsph.analytic import taylor_green_velocity


def test_tension_solve_keeps_a_confined_box_incompressible(periodic_box):
    """A fully periodic box (no free surface) stirred by a random divergent velocity field of 0.05 m/s:
    with tension = true (signed residuals, relaxation 0.5) the density error |rho - rho0| / rho0 stays
    below 1 % for 100 steps and the kinetic energy does not grow (viscosity only removes energy and
    the pressure solve only removes compression)."""
    sim = warpsph.Simulation(periodic_box(r=0.025, solver={"name": "dfsph", "tension": True, "relaxation": 0.5},
                                           fluid={"viscosity": 0.01}, simulation={"dt_max": 0.005}))
    rng = np.random.default_rng(0)
    n = sim.model.fluid_count
    v = np.zeros((n, 3))
    v[:, :2] = rng.normal(scale=0.05, size=(n, 2))
    sim.set_fluid_numpy(velocity=v)
    e0 = 0.5 * sim.model.particle_mass * (v**2).sum()
    worst = 0.0
    for _ in range(100):
        sim.step()
        f = sim.fluid_numpy(refresh=False)
        worst = max(worst, float(np.abs(f["density"] / 1000.0 - 1.0).max()))
    e = 0.5 * sim.model.particle_mass * (sim.fluid_numpy(refresh=False)["velocity"] ** 2).sum()
    assert worst < 0.01
    assert e <= e0


def test_tension_solve_in_a_periodic_box_aims_at_the_mean_density(periodic_box):
    """Inviscid Taylor-Green vortex u = U (sin kx cos ky, -cos kx sin ky), k = 2 pi, U = 0.1 m/s, in the
    unit periodic box (40 x 40, no walls): the exact kinetic energy is constant. The strain of the flow
    raises the kernel-sum density of the whole lattice above rho0 (measured +0.05 % by t = 0.2 s, +0.6 %
    by 0.5 s) at a fixed volume, which no motion can undo; a density solve aimed at rho0 then runs to
    max_iterations every step from t = 0.21 s and drains 88 % of the energy by t = 0.35 s (measured).
    With tension the box's solve aims at the mean density: every step converges (< max_iterations)
    and E/E0 >= 0.95 at t = 0.5 s (measured 0.974)."""
    sim = warpsph.Simulation(periodic_box(r=1.0 / 80, end_time=0.5, simulation={"dt_max": 0.01},
                                          solver={"name": "dfsph", "tension": True, "relaxation": 0.5}))
    v = taylor_green_velocity(sim.fluid_numpy()["position"], 0.1)
    sim.set_fluid_numpy(velocity=v)
    iterations = []
    while sim.time < 0.5 - 1e-9:
        iterations.append(sim.step(dt_limit=0.5 - sim.time).pressure_iterations)
    e = np.sum(sim.fluid_numpy()["velocity"] ** 2) / np.sum(v**2)
    assert max(iterations) < 100, iterations
    assert e >= 0.95, e


def test_stiffness_clamp_without_relaxation_uses_the_stable_default():
    """solver.clamp = "stiffness" (signed residuals, the stiffness clamped) alone selects relaxation 0.5 as tension
    does (measured: 1.0 blew the resting tank up at step 19); an explicit value is kept."""
    from warpsph.cli import shipped_scenes

    path = shipped_scenes()["hydrostatic_2d"]
    assert warpsph.load_scene(path, overrides=['solver.clamp="stiffness"']).solver.options["relaxation"] == 0.5
    assert warpsph.load_scene(path, overrides=['solver.clamp="stiffness"', "solver.relaxation=0.8"]).solver.options["relaxation"] == 0.8
    assert warpsph.load_scene(path).solver.options["relaxation"] == 1.0


def test_tension_without_relaxation_uses_the_stable_default():
    """solver.tension = true alone selects relaxation 0.5 (an explicit value is kept). With 1.0 the
    lid-driven cavity (walls, no free surface) blew up within 5 steps (measured, 50 x 50 and 25 x 25);
    with the default 0.1 s runs with the density error below 1 %."""
    from warpsph.cli import shipped_scenes

    path = shipped_scenes()["lid_driven_cavity_2d"]
    base = ["simulation.particle_radius=0.02", "simulation.end_time=0.1", "solver.tension=true"]
    assert warpsph.load_scene(path, overrides=base + ["solver.relaxation=0.8"]).solver.options["relaxation"] == 0.8
    scene = warpsph.load_scene(path, overrides=base)
    assert scene.solver.options["relaxation"] == 0.5
    summary = warpsph.Simulation(scene).run()
    assert summary.max_density_error < 0.01
    with pytest.raises(warpsph.SimulationError, match="blew up"):
        warpsph.Simulation(warpsph.load_scene(path, overrides=base + ["solver.relaxation=1.0"])).run()


def test_band_relaxation_keeps_the_cavity_density_error():
    """density_relaxation = "band" (the spring, T_s = 20 ms, only within the tolerance band |rho_i - rho0| <= eta rho0;
    the rate form for the excess beyond it) with the other options of tests/test_rest.py BAND_OPTIONS: the lid-driven
    cavity of the test above (r = 0.02, 0.1 s, tension) keeps its max density error below 1 % (measured 0.41 %; the
    defaults 0.58 %, the spring everywhere 3.5 %)."""
    from warpsph.cli import shipped_scenes

    path = shipped_scenes()["lid_driven_cavity_2d"]
    scene = warpsph.load_scene(path, overrides=["simulation.particle_radius=0.02", "simulation.end_time=0.1", "solver.tension=true",
                                                "solver.density_gradient_correction=false", 'solver.density_relaxation="band"',
                                                'solver.clamp="stiffness"', "solver.density_warm_start=1.0"])
    assert warpsph.Simulation(scene).run().max_density_error < 0.01
