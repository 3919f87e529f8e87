"""The base solver on vortical flow: the decaying Taylor-Green vortex against its exact decay, linear
momentum in a periodic box with every force on, the curl at free-slip walls.

Taylor-Green vortex (unit periodic box, k = 2 pi): u = U sin(kx) cos(ky), v = -U cos(kx) sin(ky) decays
as u ~ exp(-2 nu k^2 t), so the kinetic energy E(t) / E(0) = exp(-16 pi^2 nu t) (warpsph.analytic).
"""
import math

import numpy as np
import pytest

import warpsph
import warpsph.cli
from warpsph.analytic import taylor_green_energy, taylor_green_velocity

TG_EXTRA = ("fluid.shifting=6.0", 'fluid.viscosity_operator="consistent"')


def decay_rate(sim) -> float:
    """Least-squares slope of ln E(t) over the frames [1/s]."""
    d = sim.frame_diagnostics
    t = np.array([row["time"] for row in d])
    e = np.array([row["kinetic_energy"] for row in d])
    return float(np.polyfit(t, np.log(e / e[0]), 1)[0])


def test_taylor_green_re100_decays_at_the_viscous_rate(taylor_green_run):
    """Re = U L / nu = 100 at 24 x 24 particles (spacing L / 24), 0.5 s: the fitted energy decay rate is
    within 5 % of 16 pi^2 nu and E(0.5 s) within 5 % of exact (the error is first order in the particle
    spacing and dt; scripts/validate_taylor_green.py reports 50 x 50 and 100 x 100). Before the base solver
    (plain DFSPH) E(0.5) / E0 was 0.05 against the exact 0.45."""
    nu = 0.01
    sim = taylor_green_run(24, nu=nu, speed=1.0, end_time=0.5, extra=TG_EXTRA)
    exact_rate = -16.0 * math.pi**2 * nu
    assert decay_rate(sim) == pytest.approx(exact_rate, rel=0.05)
    d = sim.frame_diagnostics
    assert d[-1]["kinetic_energy"] / d[0]["kinetic_energy"] == pytest.approx(taylor_green_energy(0.5, nu), rel=0.05)


def test_inviscid_taylor_green_keeps_its_energy(taylor_green_run):
    """nu = 0: E is conserved by the flow; the base solver keeps E(0.3 s) / E0 above 0.95 at 24 x 24
    (plain DFSPH lost 70 % by 0.1 s)."""
    sim = taylor_green_run(24, nu=0.0, speed=1.0, end_time=0.3, extra=TG_EXTRA + ("simulation.dt_max=0.0025",))
    d = sim.frame_diagnostics
    energy = np.array([row["kinetic_energy"] for row in d]) / d[0]["kinetic_energy"]
    assert energy[-1] > 0.95
    assert energy.max() < 1.0 + 1e-3  # no energy is made


@pytest.mark.parametrize("method", ["none", "micropolar", "confinement"])
def test_linear_momentum_is_conserved_in_a_periodic_box(taylor_green_run, method):
    """sum_i m v_i is conserved when the forces are internal: the pressure solves (pair-symmetric corrected
    gradients), the standard viscosity and XSPH (pair volume 2 m / (rho_i + rho_j)), the micropolar
    coupling (antisymmetric curl), every pair's forces equal and opposite; vorticity confinement with its
    fluid mean taken back (conserve_momentum, the default). |dP| / (M U) <= 1e-7 over 2 s with viscosity,
    XSPH and the vorticity method on (float32 round-off; measured 9e-9 .. 1.9e-8)."""
    extra = ["fluid.xsph=0.02"]
    if method == "micropolar":
        extra += ['fluid.vorticity="micropolar"', "fluid.micropolar.transfer_coefficient=0.002",
                  "fluid.micropolar.inverse_microinertia=0.5", "fluid.micropolar.angular_xsph=0.05"]
    if method == "confinement":
        extra += ['fluid.vorticity="confinement"', "fluid.confinement.epsilon=0.1"]
    sim = taylor_green_run(20, nu=0.01, speed=1.0, end_time=2.0, extra=extra, fps=10.0)
    d = sim.frame_diagnostics
    total_mass = sim.model.particle_mass * sim.model.fluid_count
    p0 = d[0]["linear_momentum"]
    drift = max(np.linalg.norm(row["linear_momentum"] - p0) for row in d) / (total_mass * 1.0)
    assert drift <= 1e-7, drift


def test_published_confinement_pushes_the_fluid_as_a_whole(taylor_green_run):
    """The control of the test above: the published confinement force epsilon (N_i x omega_i) acts on each
    particle alone (conserve_momentum = false), so the same box drifts, |dP| / (M U) > 1e-5 over 2 s
    (measured 4.1e-4); the momentum-conserving form only takes back the mean, so the flow's energy differs from
    the published form's by less than 1 % (measured 0.5 %)."""
    runs = {}
    for conserve in ("true", "false"):
        extra = ["fluid.xsph=0.02", 'fluid.vorticity="confinement"', "fluid.confinement.epsilon=0.1",
                 f"fluid.confinement.conserve_momentum={conserve}"]
        runs[conserve] = taylor_green_run(20, nu=0.01, speed=1.0, end_time=2.0, extra=extra, fps=10.0)
    sim = runs["false"]
    d = sim.frame_diagnostics
    drift = max(np.linalg.norm(row["linear_momentum"] - d[0]["linear_momentum"]) for row in d) / (sim.model.particle_mass * sim.model.fluid_count)
    assert drift > 1e-5, drift
    e = {k: np.array([row["kinetic_energy"] for row in s.frame_diagnostics]) for k, s in runs.items()}
    assert np.abs(e["true"] / e["false"] - 1.0).max() < 0.01


def test_uniform_flow_along_a_free_slip_wall_has_no_curl(channel_with_floor):
    """curl v = 0 for a uniform flow; a free-slip wall imposes no shear, so the first row's curl is 0 to
    round-off (it was -29 1/s when the wall entered at its prescribed velocity, as if no-slip); a no-slip
    wall at rest sees the shear U / r across the first row."""
    free = channel_with_floor("free-slip").fluid_numpy()
    first = free["position"][:, 1] < 0.02
    assert np.abs(free["vorticity"][first, 2]).max() < 1e-3
    noslip = channel_with_floor("no-slip").fluid_numpy()
    assert noslip["vorticity"][first, 2].mean() < -10.0


def test_free_slip_wall_does_not_spin_up_the_micropolar_field(channel_with_floor):
    """With the micropolar model, uniform flow along a free-slip wall keeps omega = 0 (no wall torque, no
    curl): after the run every |omega_i| < 1e-3 rad/s."""
    sim = channel_with_floor("free-slip", vorticity="micropolar")
    sim.run()
    omega = sim.fluid_numpy()["angular_velocity"]
    assert np.abs(omega).max() < 1e-3


def test_standard_viscosity_pair_weight_is_symmetric(taylor_green_run):
    """Regression for the momentum drift of the old weight V_j = m / rho_j: with densities that differ
    (a compressed lattice) the viscous and XSPH accelerations of every pair must be equal and opposite,
    so sum_i a_i = 0 to round-off."""
    import warp as wp

    sim = taylor_green_run(16, nu=0.05, speed=1.0, end_time=0.05, extra=["fluid.xsph=0.1", "fluid.shifting=0"], fps=20)
    x = sim.fluid_numpy()["position"]
    jitter = np.random.default_rng(0).normal(0.0, 0.1 * sim.model.spacing, x.shape)
    jitter[:, 2] = 0.0
    sim.set_fluid_numpy(position=x + jitter)
    sim.refresh_fields()
    solver = sim.solver
    accel = wp.zeros_like(solver.accel)
    viscosity = next(f for f in solver.forces if type(f).__name__ == "ForceViscosity")
    viscosity.apply(solver, sim.state, accel, solver.dt_array)
    a = accel.numpy().astype(np.float64)
    rho = sim.state.density.numpy()
    assert rho.std() / rho.mean() > 1e-3  # the densities do differ
    assert np.abs(a.sum(axis=0)).max() <= 1e-5 * np.abs(a).sum(axis=0).max()


def test_energy_consistent_micropolar_never_makes_energy(taylor_green_run):
    """The full micropolar stress adds the vortex viscosity nu_t / 2, so kinetic + spin energy
    (1/2 m |v|^2 + 1/2 m Theta |omega|^2) only decays in a closed (periodic) box without forcing: no frame
    above the one before. The published form (Bender et al. 2018) makes energy here (+1.3 % between two
    frames at 24 x 24), which is what the variant removes."""
    extra = ['fluid.vorticity="micropolar"', "fluid.micropolar.transfer_coefficient=0.01", "fluid.micropolar.inverse_microinertia=0.5",
             "fluid.micropolar.angular_xsph=0.0", "fluid.shifting=6.0"]

    def total_energy(form):
        sim = taylor_green_run(24, nu=0.001, speed=1.0, end_time=0.5, extra=extra + [f'fluid.micropolar.form="{form}"'], fps=20)
        return np.array([r["kinetic_energy"] + r["spin_energy"] for r in sim.frame_diagnostics])

    consistent = total_energy("energy_consistent")
    assert np.all(np.diff(consistent) < 0.0)
    published = total_energy("published")
    assert np.diff(published).max() > 0.0


def test_taylor_green_block_is_the_divergence_free_mode():
    """fluid_blocks.taylor_green = U sets u = U sin(kx x) cos(ky y), v = -U (kx/ky) cos(kx x) sin(ky y)
    (x from the block's min corner, one period over the block): equal to warpsph.analytic on the unit box."""
    scene = warpsph.load_scene(warpsph.cli.shipped_scenes()["taylor_green_2d"], overrides=["simulation.particle_radius=0.05"])
    sim = warpsph.Simulation(scene)
    f = sim.fluid_numpy()
    assert np.allclose(f["velocity"], taylor_green_velocity(f["position"], 1.0), atol=1e-6)


def test_fixed_short_steps_do_not_make_velocity_of_order_error_over_dt():
    """A settled 2D tank (r = 0.025, 1 s at the adaptive step), then 50 fixed steps of 1e-5 s: the density
    error the arrangement keeps is removed over density_relaxation_time = 1 ms, so the largest speed stays
    within 10 x its settled value (in one step it would be error x h / dt: 1.5 m/s at rho error 0.2 %, r =
    0.025); with the relaxation time 0 (the published DFSPH rule) it is far larger."""
    from warpsph.scene import load_scene
    from warpsph.simulation import Simulation

    scene_path = warpsph.cli.shipped_scenes()["hydrostatic_2d"]

    def settled(extra):
        sim = Simulation(load_scene(scene_path, overrides=["simulation.particle_radius=0.025", *extra]))
        while sim.time < 1.0:
            sim.step()
        return sim

    def short_steps(extra):
        sim = settled(extra)
        before = float(np.linalg.norm(sim.fluid_numpy(refresh=False)["velocity"], axis=1).max())
        peak = 0.0
        for _ in range(50):
            sim.step(dt_limit=1e-5)
            peak = max(peak, float(np.linalg.norm(sim.fluid_numpy(refresh=False)["velocity"], axis=1).max()))
        return before, peak

    before, peak = short_steps([])
    assert peak < 10.0 * max(before, 1e-2)
    _, published_peak = short_steps(["solver.density_relaxation_time=0"])
    assert published_peak > 3.0 * peak


def test_position_mode_ignores_the_density_solve_options(taylor_green_run):
    """The Taylor-Green vortex runs the position mode (a periodic box with tension): its position solve removes the
    arrangement's error at the rate form's density_relaxation_time whatever density_relaxation and density_spring_time
    say, and the velocity-mode options (plain density gradients, warm start fraction, clamp) do not reach it: 0.05 s at
    24 x 24 with tests/test_rest.py's BAND_OPTIONS and REST_OPTIONS' spring give the defaults' velocities bit for bit."""
    base = taylor_green_run(24, nu=0.01, speed=1.0, end_time=0.05, extra=TG_EXTRA).fluid_numpy()["velocity"]
    for options in (('solver.density_relaxation="band"', "solver.density_gradient_correction=false", 'solver.clamp="stiffness"',
                     "solver.density_warm_start=1.0"),
                    ('solver.density_relaxation="spring"', "solver.density_spring_time=0.02")):
        other = taylor_green_run(24, nu=0.01, speed=1.0, end_time=0.05, extra=TG_EXTRA + options).fluid_numpy()["velocity"]
        np.testing.assert_array_equal(other, base)
