"""A fluid at rest stays at rest (issue 14): in hydrostatic balance grad p = rho g and v = 0, whatever dt.

The DFSPH step must reproduce that state: after gravity's kick g dt, the density solve's pressure has to
cancel it exactly enough that no particle moves. The tolerance tied to the step and the spacing: a density
solve stopped at its mean tolerance eta (solver.max_density_error) leaves a density error eta rho0, which the
next steps remove by moving particles about eta 2r within max(dt, T), T the time over which the solve removes
the arrangement's error (solver.density_relaxation_time T_r with density_relaxation = "rate",
solver.density_spring_time T_s with "spring" and "band"), so

    max |v| <= min(1e-3 m/s, eta 2r / max(dt, T))

(1e-3 m/s: the issue's target; at r = 0.025 m and the default eta = 0.0005 the second bound is 0.025 m/s for
dt <= T_r = 1 ms and 1.25e-3 m/s for T_s = 20 ms, so the target decides). scripts/validate_rest.py prints the
full figures (dt 1e-5 s to CFL).
"""
from pathlib import Path

import numpy as np
import pytest

import warpsph.cli
from warpsph.scene import load_scene
from warpsph.simulation import Simulation

BOX = Path(__file__).resolve().parent / "data" / "rest_box_2d.toml"
TARGET = 1e-3  # m/s, issue 14


def rest_tolerance(sim, dt: float, r: float) -> float:
    """The largest speed a resting fluid may show at step dt [s] and particle radius r [m] (module docstring),
    with eta and T from sim's solver options."""
    options = sim.solver.options
    time = options["density_relaxation_time"] if options["density_relaxation"] == "rate" else options["density_spring_time"]
    return min(TARGET, options["max_density_error"] * 2.0 * r / max(dt, time))


def max_speed(sim) -> float:
    return float(np.linalg.norm(sim.fluid_numpy(refresh=False)["velocity"], axis=1).max())


def test_lattice_without_gravity_is_a_rest_state(device):
    """Without gravity the initial lattice between a floor and a lid (periodic in x, no free surface) is a
    rest state of the discrete step: 40 steps keep every particle below a tenth of the target (measured:
    4e-6 m/s, float32 round-off). (This is what the
    gravity test below builds on: any speed there comes from the balance of pressure and gravity.)"""
    sim = Simulation(load_scene(BOX, overrides=["simulation.gravity=[0, 0]"]), device=device)
    for _ in range(40):
        sim.step()
    assert max_speed(sim) < 0.1 * TARGET


def test_particle_mass_rules(device):
    """fluid.particle_mass: "rest_lattice" (default) m = rho0 / sum_k W(x_k) over the lattice, so an interior
    particle of the start lattice has rho = rho0 (to float32 round-off); "spacing_volume" m = rho0 (2r)^d
    (SPlisHSPlasH 2.19's 2D rule), so the interior has rho0 (2r)^2 sum_k W(x_k), 1.00086 rho0 in 2D at h = 4r.
    Both stay at rest without gravity between the floor and the lid, 20 steps: the rest lattice below a
    tenth of the target (as above), the denser one below the target (measured 4.5e-4 m/s: its uniform
    background pressure exerts no net force inside, but the walls' offset, `boundary.lattice.wall_offset`,
    is set for the rest-lattice mass, so the rows at the floor and the lid move a little)."""
    from warpsph.sph import lattice_kernel_sum

    r, h = 0.025, 0.1
    for rule, rho_interior in (("rest_lattice", 1000.0), ("spacing_volume", 1000.0 * (2 * r) ** 2 * lattice_kernel_sum(2 * r, h, 2))):
        sim = Simulation(load_scene(BOX, overrides=["simulation.gravity=[0, 0]", f"fluid.particle_mass={rule}"]), device=device)
        expected = 1000.0 / lattice_kernel_sum(2 * r, h, 2) if rule == "rest_lattice" else 1000.0 * (2 * r) ** 2
        assert sim.model.particle_mass == pytest.approx(expected, rel=1e-12)
        f = sim.fluid_numpy()
        y = f["position"][:, 1]
        interior = (y > h) & (y < 0.5 - h)  # a full support away from the floor and the lid (periodic in x)
        np.testing.assert_allclose(f["density"][interior], rho_interior, rtol=2e-6)
        for _ in range(20):
            sim.step()
        assert max_speed(sim) < (0.1 * TARGET if rule == "rest_lattice" else TARGET), rule
    assert 1000.0 * (2 * r) ** 2 * lattice_kernel_sum(2 * r, h, 2) == pytest.approx(1000.86, abs=0.01)
    with pytest.raises(Exception, match="particle_mass"):
        load_scene(BOX, overrides=["fluid.particle_mass=volume"])


@pytest.mark.xfail(strict=True, reason="open (issue 14) with the default DFSPH options: a settled tank keeps a residual motion "
                   "at every dt (here 0.35 m/s at dt = 1e-4 s and 0.17 m/s at 1e-3 s; scripts/validate_rest.py, docs/validation.md "
                   "'Resting tank'); REST_OPTIONS and BAND_OPTIONS below keep it at rest, but they are not the defaults (with plain "
                   "density gradients the floor pressure is +2.7 % of rho g H; the band's stopping test costs the dam break 10 "
                   "density iterations a step against 3.4)")
@pytest.mark.parametrize("dt", [1e-4, 1e-3])
def test_settled_tank_stays_at_rest(tank_at_rest, dt):
    """scenes/hydrostatic_2d.toml at r = 0.025 (200 particles), settled 1 s at the adaptive step, then
    40 steps of fixed dt: max |v| <= rest_tolerance(sim, dt, r)."""
    sim, r = tank_at_rest
    peak = 0.0
    for _ in range(40):
        sim.step(dt_limit=dt)
        peak = max(peak, max_speed(sim))
    tolerance = rest_tolerance(sim, dt, r)
    assert peak <= tolerance, f"max |v| {peak:.2e} m/s > {tolerance:.2e} m/s"


REST_OPTIONS = ("solver.density_gradient_correction=false", 'solver.density_relaxation="spring"', "solver.density_spring_time=0.02",
                'solver.clamp="stiffness"', "solver.density_warm_start=1.0", "solver.min_iterations=10")
"""The DFSPH options that keep a resting tank at rest (docs/validation.md "Resting tank", docs/methods.md "Resting fluid"):
the density solve on the plain gradients of the density sum it constrains, its arrangement error as a restoring
stiffness (rho_i - rho0) factor_i / T_s^2 that does not depend on dt (T_s = 20 ms, 4x this scene's dt_max), and its
pressure carried whole from step to step with the stiffness, not the residual, clamped at 0, and at least 10
Jacobi iterations (with 2 a tank at r = 0.0125 keeps 3e-3 m/s)."""

BAND_OPTIONS = ("solver.density_gradient_correction=false", 'solver.density_relaxation="band"', 'solver.clamp="stiffness"',
                "solver.density_warm_start=1.0")
"""As REST_OPTIONS with density_relaxation = "band" (the spring, T_s = 20 ms, within the tolerance band |rho_i - rho0| <=
eta rho0, the rate form beyond it: the lid-driven cavity keeps the rate form's density error) and min_iterations 2 (enough
at r = 0.025; r = 0.0125 needs 10)."""


@pytest.mark.parametrize("options", [REST_OPTIONS, BAND_OPTIONS], ids=["spring", "band"])
def test_rest_options_keep_a_settled_tank_at_rest_at_every_dt(device, options):
    """scenes/hydrostatic_2d.toml at r = 0.025 m with REST_OPTIONS or BAND_OPTIONS, settled 12 s at the CFL step (5 ms),
    then 40 steps at each of dt = 1e-5, 1e-4, 1e-3 s and the CFL step, one after the other (each change of dt is a
    disturbance): max |v| <= rest_tolerance(sim, dt, r) = min(1e-3 m/s, eta 2r / max(dt, T)) at every dt
    (measured: spring 1.3e-5 .. 2.4e-5 m/s, band 9.8e-6 .. 1.2e-5 m/s; with the defaults 0.06 .. 0.33 m/s)."""
    r = 0.025
    scene = load_scene(warpsph.cli.shipped_scenes()["hydrostatic_2d"],
                       overrides=[f"simulation.particle_radius={r}", "simulation.end_time=20", *options])
    sim = Simulation(scene, device=device)
    while sim.time < 12.0:
        sim.step()
    for dt in (1e-5, 1e-4, 1e-3, np.inf):
        peak = 0.0
        for _ in range(40):
            sim.step(dt_limit=dt)
            peak = max(peak, max_speed(sim))
        tolerance = rest_tolerance(sim, sim.solver.dt, r)
        assert peak <= tolerance, f"max |v| {peak:.2e} m/s > {tolerance:.2e} m/s at dt {sim.solver.dt:.2e} s"


@pytest.fixture
def tank_at_rest(device):
    """(a settled Simulation of scenes/hydrostatic_2d.toml at r = 0.025 m, r)."""
    r = 0.025
    scene = load_scene(warpsph.cli.shipped_scenes()["hydrostatic_2d"], overrides=[f"simulation.particle_radius={r}"])
    sim = Simulation(scene, device=device)
    while sim.time < 1.0:
        sim.step()
    return sim, r
