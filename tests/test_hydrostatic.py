"""2D tank at rest (scenes/hydrostatic_2d.toml): density, containment and hydrostatic pressure
p(y) = rho0 g (H - y), H = N (2r)^2 / W the fluid height from the particle count N and the tank width W.

The pressure of a DFSPH step is the stiffness of its Jacobi solves times rho^2 (p = (kappa + kappa_div)
rho^2); a single step's field scatters by a few percent (the resting tank keeps a residual motion of a few
cm/s), so the fit is averaged over the full adaptive steps of the last 0.5 s. The tank is advanced with
Simulation.step() (full adaptive steps): Simulation.run() shortens the last step of every frame to land
on the frame time, and such a shortened step disturbs DFSPH (see the tests at the end).
"""
from pathlib import Path

import numpy as np
import pytest

from warpsph.scene import load_scene
from warpsph.simulation import Simulation

SCENE = Path(__file__).resolve().parents[1] / "scenes" / "hydrostatic_2d.toml"
G = 9.81
RHO0 = 1000.0
WIDTH = 1.0  # tank inner box x in [0, 1], floor y = 0, open top


@pytest.fixture(scope="module")
def tank(device):
    """tank(r, solver="dfsph", end_time=2.0, extra=()) -> a Simulation of scenes/hydrostatic_2d.toml at r."""

    def build(r, *, solver="dfsph", end_time=2.0, extra=()):
        scene = load_scene(SCENE, overrides=[f"simulation.particle_radius={r}", f"simulation.end_time={end_time}",
                                             f"solver.name={solver}", *extra])
        return Simulation(scene, device=device)

    return build


def fluid_height(sim):
    return sim.model.fluid_count * sim.model.spacing**2 / WIDTH


def assert_inside_tank(x, r):
    """Every particle centre inside the tank's inner box x in [0, W], y >= 0, up to r (its own radius; the
    first boundary layer sits about 1.2 r beyond the wall surface), and z = 0."""
    assert np.all(np.isfinite(x))
    assert x[:, 0].min() >= -r and x[:, 0].max() <= WIDTH + r, (x[:, 0].min(), x[:, 0].max())
    assert x[:, 1].min() >= -r, x[:, 1].min()
    np.testing.assert_array_equal(x[:, 2], 0.0)


def bulk(x, r, H):
    """Particles deeper than h below the free surface, farther than h from the side walls and from the floor
    (the first layer at each wall carries the wall force through the one-sided mirrored pressure term
    psi_b kappa_i gradW_ib and sits 1.1x..1.5x above hydrostatic; measured, not part of the law tested)."""
    h = 4 * r
    return (x[:, 1] < H - h) & (x[:, 1] > h) & (x[:, 0] > h) & (x[:, 0] < WIDTH - h)


def pressure_fit(x, p, sel):
    """Least squares p = p0 + s y over the selected particles: (p0 [Pa], s [Pa/m])."""
    A = np.stack([np.ones(sel.sum()), x[sel, 1]], axis=1)
    (p0, s), *_ = np.linalg.lstsq(A, p[sel], rcond=None)
    return p0, s


@pytest.fixture(scope="module")
def settled_dfsph(tank):
    """DFSPH tank, r = 0.0125 m (800 particles, H/h = 10, 18 layers in the fit), 1.5 s of settling, then the
    pressure fit of every step up to 2.0 s."""
    r = 0.0125
    sim = tank(r)
    H = fluid_height(sim)
    while sim.time < 1.5:
        sim.step()
    fits = []
    while sim.time < 2.0:
        sim.step()
        f = sim.fluid_numpy(refresh=False)
        fits.append(pressure_fit(f["position"], f["pressure"], bulk(f["position"], r, H)))
    return dict(sim=sim, r=r, H=H, fits=np.array(fits), final=sim.fluid_numpy())


def test_density_and_containment(settled_dfsph):
    """|rho_i - rho0| / rho0 averaged over particles deeper than h below the free surface < 0.1 % (issue 14's
    bound for free-surface scenes).

    The solver holds the mean compression at its predicted positions <= 0.05 %; the frame density is
    recomputed at the advected positions (one step later) and includes rarefied particles, so 10x the solver
    tolerance would be allowed; particles within h of the surface have a truncated kernel support (density
    deficit up to ~30 %, not a solver error) and are excluded. Measured: 0.06 % mean, 0.17 % max."""
    f, r, H = settled_dfsph["final"], settled_dfsph["r"], settled_dfsph["H"]
    x, rho = f["position"], f["density"]
    assert_inside_tank(x, r)
    inner = x[:, 1] < H - 4 * r
    err = np.abs(rho[inner] - RHO0) / RHO0
    assert err.mean() < 0.001, f"mean density error {100 * err.mean():.3f} %"
    assert np.all(np.isfinite(f["velocity"])) and np.abs(f["velocity"]).max() < 0.5  # at rest: no splashing


def test_hydrostatic_pressure(settled_dfsph):
    """p(y) = p0 + s y fitted in the bulk, averaged over the steps of the last 0.5 s:
    p0 = rho0 g H within 2 % (extrapolated to the floor y = 0; issue 14's bound) and s = -rho0 g within 5 %.
    Measured (r = 0.0125): p0 +0.7 %, s +1.8 %, over 133 steps."""
    fits, H = settled_dfsph["fits"], settled_dfsph["H"]
    p0, s = fits.mean(axis=0)
    assert len(fits) > 100
    assert p0 == pytest.approx(RHO0 * G * H, rel=0.02), f"p0 {p0:.0f} Pa vs rho g H {RHO0 * G * H:.0f} Pa"
    assert s == pytest.approx(-RHO0 * G, rel=0.05), f"slope {s:.0f} Pa/m vs -rho g {-RHO0 * G:.0f} Pa/m"


def test_wcsph_tank_stays_finite_and_inside(tank):
    """WCSPH (Tait, c = 10 sqrt(2 g H_domain) ~ 46 m/s) via Simulation.run for 0.5 s at r = 0.02 m: finite,
    inside the tank, and the bulk compression ~ g H / c^2 ~ 0.2 %, below 1 %."""
    r = 0.02
    sim = tank(r, solver="wcsph", end_time=0.5)
    summary = sim.run()
    assert summary.simulated_time == pytest.approx(0.5)
    f = sim.fluid_numpy()
    assert_inside_tank(f["position"], r)
    assert np.all(np.isfinite(f["velocity"])) and np.all(np.isfinite(f["pressure"]))
    H = fluid_height(sim)
    inner = f["position"][:, 1] < H - 4 * r
    assert np.abs(f["density"][inner] / RHO0 - 1).mean() < 0.01


# --- a step shortened by dt_limit (what Simulation.run does at every frame boundary) ----------------------


def _settled_small_tank(tank, extra=()):
    sim = tank(0.02, end_time=2.0, extra=extra)  # dt = dt_max = 5 ms throughout (CFL and viscous limits are looser)
    while sim.time < 1.0:
        sim.step()
    return sim


def _vmax(sim):
    return float(np.linalg.norm(sim.state.velocity.numpy(), axis=1).max())


def test_dfsph_short_step_keeps_tank_at_rest(tank):
    """A resting tank must stay at rest however the time steps are split: after one step shortened to
    0.05 dt (dt_limit) and four full steps, max |v| stays below its settled value + g dt_max (the most one
    step's gravity can add)."""
    sim = _settled_small_tank(tank)
    before = 0.0
    for _ in range(3):
        sim.step()
        before = max(before, _vmax(sim))
    dt = sim.solver.dt
    sim.step(dt_limit=0.05 * dt)
    after = []
    for _ in range(4):
        sim.step()
        after.append(_vmax(sim))
    assert max(after) <= before + G * dt, f"max |v| {before:.3f} -> {max(after):.3f} m/s"


@pytest.mark.xfail(strict=True, reason="open: the DFSPH density solve removes the standing residual compression "
                   "within one step, so the pressure of a step the caller shortens with dt_limit scales ~ 1/dt^2 "
                   "(0.05 dt: 20x hydrostatic). Simulation.run no longer makes such steps (frames are reached in equal "
                   "steps), but step(dt_limit=...) from the API still can")
def test_dfsph_pressure_of_a_short_step(tank):
    """The pressure a frame reports must not depend on how long the frame's last step was: the bulk fit
    p0 after a step shortened to 0.05 dt is within 10 % (about 4 sigma of the per-step scatter) of the mean
    p0 of the full steps before it."""
    _check_pressure_of_a_short_step(tank, ())


SPRING = ("solver.density_gradient_correction=false", 'solver.density_relaxation="spring"', "solver.density_spring_time=0.02",
          'solver.clamp="stiffness"', "solver.density_warm_start=1.0", "solver.min_iterations=10")  # tests/test_rest.py REST_OPTIONS


def test_dfsph_spring_relaxation_pressure_of_a_short_step(tank):
    """With density_relaxation = "spring" (T = 20 ms > dt) the density solve's stiffness is
    (rho_i - rho0) factor_i / T^2 + the velocity part, neither of which depends on dt, and the pressure is carried
    whole (density_warm_start = 1, clamp = "stiffness"): the test above holds (p0 after a 0.05 dt step within 10 %
    of the full steps' mean; measured: 4906 Pa, scatter 1 Pa, then 5005 Pa; defaults 4890 Pa -> 25837 Pa)."""
    _check_pressure_of_a_short_step(tank, SPRING)


def _check_pressure_of_a_short_step(tank, extra):
    sim = _settled_small_tank(tank, extra)
    r, H = 0.02, fluid_height(sim)
    p0s = []
    for _ in range(20):
        sim.step()
        f = sim.fluid_numpy(refresh=False)
        p0s.append(pressure_fit(f["position"], f["pressure"], bulk(f["position"], r, H))[0])
    sim.step(dt_limit=0.05 * sim.solver.dt)
    f = sim.fluid_numpy(refresh=False)
    p0_short = pressure_fit(f["position"], f["pressure"], bulk(f["position"], r, H))[0]
    assert p0_short == pytest.approx(np.mean(p0s), rel=0.10), f"p0 {np.mean(p0s):.0f} Pa -> {p0_short:.0f} Pa"
