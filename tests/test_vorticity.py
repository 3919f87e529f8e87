"""Vorticity confinement and the micropolar model (docs/methods.md): curl sign, forces, conservation.

Small CPU scenes built in code (2D: 30 x 30 particles, r = 0.01 m, h = 4r, lattice spacing 2r).
Conventions: x_ij = x_i - x_j, gradW_ij = grad_i W(x_ij), V_j = m / rho_j.
"""
import math

import numpy as np
import pytest
import warp as wp

import warpsph
from warpsph.analytic import taylor_green_velocity
from warpsph.errors import SceneError

wp.config.quiet = True

AXES = ("x", "y", "z")


@pytest.fixture
def make_sim(periodic_box, device):
    """make_sim(dim=2, n=30, r=0.01, periodic=True, ...) -> a Simulation: a box of n^dim particles filling
    [0, 2 r n]^dim, no gravity, optionally periodic on every axis."""

    def build(*, dim=2, n=30, r=0.01, periodic=True, vorticity="none", options=None, viscosity=0.0, xsph=0.0,
              dt_max=0.005, cfl=0.4, walls=(), solver="dfsph", reorder_interval=10):
        size = n * 2.0 * r
        lo, hi = [0.0] * dim, [size] * dim
        domain = {"min": lo, "max": hi, "periodic": list(AXES[:dim]) if periodic else []}
        if not periodic and walls:
            pad = 2.0 * 2.0 * r
            domain = {"min": [-pad] * dim, "max": [size + pad] * dim}
        fluid = {"vorticity": vorticity, "viscosity": viscosity, "xsph": xsph}
        if options is not None:
            fluid[vorticity] = dict(options)
        scene = periodic_box(r=r, size=size, dimension=dim, end_time=1.0, domain=domain, walls=walls, fluid=fluid,
                             solver=dict(solver) if isinstance(solver, dict) else {"name": solver},
                             simulation={"dt_max": dt_max, "cfl": cfl, "reorder_interval": reorder_interval})
        return warpsph.Simulation(scene, device=device)

    return build


def interior(x, lo, hi, margin):
    """Particles at least `margin` inside the box [lo, hi] on the simulated axes."""
    dim = x.shape[1] if x.shape[1] < 3 else 3
    return np.all((x[:, :dim] > lo + margin) & (x[:, :dim] < hi - margin), axis=1)


def taylor_green(x, size, speed, dim=2):
    """Periodic Taylor-Green vortex u = U sin(kx) cos(ky), v = -U cos(kx) sin(ky), k = 2 pi / L."""
    return taylor_green_velocity(x, speed, size)


def plugin_acceleration(sim, dt=1e-3):
    """The vorticity plug-in's acceleration alone [m/s^2] (id order), at the current fields, without stepping.

    The micropolar plug-in also updates omega; it is restored afterwards."""
    sim.refresh_fields()
    keep = sim.fluid_numpy(refresh=False).get("angular_velocity")
    accel = wp.zeros(sim.model.fluid_count, dtype=wp.vec3, device=sim.device)
    sim.vorticity.apply(sim.solver, sim.state, accel, dt)
    order = np.argsort(sim.state.particle_id.numpy(), kind="stable")
    out = accel.numpy()[order].astype(np.float64)
    work = sim.vorticity.vorticity.numpy()[order].astype(np.float64)
    if keep is not None:
        sim.set_fluid_numpy(angular_velocity=keep)
    return out, work


def kinetic_energy(f):
    return 0.5 * float((f["mass"][:, None] * f["velocity"] ** 2).sum())


# ---------------------------------------------------------------------------------------------
# curl sign and confinement


@pytest.mark.parametrize("dim", [2, 3])
def test_curl_of_rigid_rotation_is_twice_omega(make_sim, dim):
    """<curl v>_i = sum_j V_j (v_i - v_j) x gradW_ij = 2 Omega for v = Omega x (x - c) (lattice: ~2.025 Omega),
    checked in the interior (>= 2h from the free surface, full neighbourhoods of full density) to 3 %."""
    n = 30 if dim == 2 else 14
    r = 0.01
    sim = make_sim(dim=dim, n=n, r=r, periodic=False)
    x = sim.fluid_numpy()["position"]
    c = x.mean(axis=0)
    omega = np.array([0.0, 0.0, 1.5]) if dim == 2 else np.array([0.3, -0.5, 0.8])
    sim.set_fluid_numpy(velocity=np.cross(omega, x - c))
    curl = sim.fluid_numpy()["vorticity"]
    h = 4 * r
    inner = interior(x[:, :dim], 0.0, n * 2 * r, 2 * h + 0.5 * r)
    assert inner.sum() >= 8
    err = np.linalg.norm(curl[inner] - 2.0 * omega, axis=1) / (2.0 * np.linalg.norm(omega))
    print(f"{dim}D interior curl / 2 Omega: {(curl[inner] @ omega).mean() / (2.0 * omega @ omega):.4f}, max relative error {err.max():.4f}")
    assert err.max() < 0.03
    assert np.all(curl[inner] @ omega > 0.0)  # +2 Omega, not -2 Omega


def test_confinement_omega_is_curl_and_rigid_rotation_interior_is_force_free(make_sim):
    """Confinement: omega_i = <curl v>_i (same values as the exported curl); eta = <grad |omega|> ~ 0 where
    |omega| is uniform, so N = 0 (RELATIVE_THRESHOLD floor) and a = epsilon N x omega = 0 in the interior
    (< 1e-6 epsilon |omega|); at the free surface |omega| drops outward, N points inward and
    N x omega runs along the flow (a . v > 0 there), i.e. it spins the vortex up."""
    eps = 0.5
    sim = make_sim(periodic=False, vorticity="confinement", options={"epsilon": eps})
    x = sim.fluid_numpy()["position"]
    c = x.mean(axis=0)
    v = np.cross([0.0, 0.0, 1.0], x - c)
    sim.set_fluid_numpy(velocity=v)
    f = sim.fluid_numpy()
    a, omega = plugin_acceleration(sim)
    np.testing.assert_array_equal(omega, f["vorticity"])
    h = 4 * 0.01
    inner = interior(x[:, :2], 0.0, 0.6, 2 * h + 0.005)
    scale = eps * np.linalg.norm(f["vorticity"][inner], axis=1).mean()
    interior_max = np.linalg.norm(a[inner], axis=1).max() / scale
    edge = ~interior(x[:, :2], 0.0, 0.6, 0.5 * h)
    print(f"confinement rigid rotation: interior |a| / (eps |omega|) = {interior_max:.2e}, "
          f"surface mean a.v/|v| = {np.mean(np.sum(a[edge] * v[edge], axis=1) / np.linalg.norm(v[edge], axis=1)):.3f} m/s^2")
    assert interior_max < 1e-6
    assert np.mean(np.sum(a[edge] * v[edge], axis=1)) > 0.0


def test_confinement_uniform_translation_stays_uniform(make_sim):
    """Uniform v in a periodic box: <curl v> = 0, so a = epsilon N x omega = 0 and v stays uniform to round-off:
    after 20 steps max |v - u| / |u| < 1e-4 (float32; the classical run's own round-off, from the pressure solve
    on a lattice whose positions are rounded as they move, is printed beside it)."""
    devs = {}
    for method, options in (("none", None), ("confinement", {"epsilon": 1.0})):
        sim = make_sim(vorticity=method, options=options, xsph=0.05)
        u = np.array([0.3, -0.1, 0.0])
        sim.set_fluid_numpy(velocity=np.tile(u, (sim.model.fluid_count, 1)))
        for _ in range(20):
            sim.step()
        devs[method] = np.abs(sim.fluid_numpy()["velocity"] - u).max() / np.linalg.norm(u)
    print(f"uniform translation, 20 steps: max |v - u| / |u| = {devs['confinement']:.2e} with confinement "
          f"(epsilon 1), {devs['none']:.2e} classical")
    assert devs["confinement"] < 1e-4


def run_taylor_green(make_sim, vorticity, options=None, *, end=0.2, speed=0.1, viscosity=1e-4, xsph=0.02):
    """E(end)/E(0) of a periodic Taylor-Green run (WCSPH: the DFSPH compression-only solve stalls at its
    iteration cap on this flow after ~0.13 s, which makes the energy jump)."""
    sim = make_sim(vorticity=vorticity, options=options, viscosity=viscosity, xsph=xsph,
                   solver={"name": "wcsph", "speed_of_sound": 1.5, "clamp_negative_pressure": False})
    x = sim.fluid_numpy()["position"]
    sim.set_fluid_numpy(velocity=taylor_green(x, 0.6, speed))
    e0 = kinetic_energy(sim.fluid_numpy())
    while sim.time < end - 1e-9:
        sim.step(dt_limit=end - sim.time)
    return kinetic_energy(sim.fluid_numpy()) / e0, sim


def test_confinement_amplifies_taylor_green_vortices(make_sim):
    """Taylor-Green vortices (U = 0.1 m/s, L = 0.6 m, nu = 1e-4 m^2/s, XSPH 0.02; WCSPH, c = 1.5 m/s, negative
    pressures kept) decay; a += epsilon N x omega (epsilon = 0.1, the table default) pushes along the flow around
    each |omega| maximum, so E(0.2 s)/E(0) is larger with confinement."""
    ratio_none, _ = run_taylor_green(make_sim, "none")
    ratio_conf, _ = run_taylor_green(make_sim, "confinement", {"epsilon": 0.1})
    print(f"Taylor-Green E(0.2 s)/E(0): classical {ratio_none:.4f}, confinement (eps 0.1) {ratio_conf:.4f}, "
          f"gain {ratio_conf / ratio_none:.3f}")
    assert ratio_none < 1.0
    assert ratio_conf > 1.2 * ratio_none


# ---------------------------------------------------------------------------------------------
# micropolar


def test_micropolar_rigid_rotation_relaxes_to_omega(make_sim):
    """Theta d omega/dt = nu_t (<curl v> - 2 omega): with v = Omega x (x - c) and omega(0) = 0, omega -> <curl v>/2
    ~ Omega with relaxation time tau = 1/(2 nu_t / Theta) (here 0.025 s, 5 steps of dt_max); after 6 tau the
    interior omega is within 2 % of <curl v>/2 (e^-6 = 0.25 %; <curl v> itself drifts by a few % as the free block
    spreads without surface tension) and the coupling force nu_t <curl omega> is ~0 there (< 2 % of
    nu_t Omega / h, the size of a jump of omega by Omega over one support radius)."""
    nu_t, inv_theta, om = 0.002, 1e4, 1.0
    r, h = 0.01, 0.04
    sim = make_sim(periodic=False, vorticity="micropolar",
                   options={"transfer_coefficient": nu_t, "inverse_microinertia": inv_theta, "angular_xsph": 0.05})
    x = sim.fluid_numpy()["position"]
    c = x.mean(axis=0)
    sim.set_fluid_numpy(velocity=np.cross([0.0, 0.0, om], x - c))
    tau = 1.0 / (2.0 * nu_t * inv_theta)
    history = []
    while sim.time < 6 * tau - 1e-9:
        sim.step(dt_limit=6 * tau - sim.time)
        f = sim.fluid_numpy()
        inner = interior(f["position"][:, :2], 0.0, 0.6, 2 * h + r)
        history.append((sim.time, f["angular_velocity"][inner][:, 2].mean()))
    f = sim.fluid_numpy()
    inner = interior(f["position"][:, :2], 0.0, 0.6, 2 * h + r)
    w = f["angular_velocity"][inner][:, 2]
    half_curl = 0.5 * f["vorticity"][inner][:, 2]
    a, _ = plugin_acceleration(sim)
    a_inner = np.linalg.norm(a[inner], axis=1).max() / (nu_t * om / h)
    t1 = min(history, key=lambda p: abs(p[0] - tau))
    print(f"micropolar rigid rotation: interior omega/Omega {w.mean():.4f} (<curl v>/2 = {half_curl.mean():.4f}), "
          f"at t = {t1[0]:.3f} s ~ tau: {t1[1]:.3f} (1 - 1/e = 0.632), interior |a| / (nu_t Omega / h) = {a_inner:.2e}")
    assert np.abs(w - half_curl).max() < 0.02 * om
    assert abs(w.mean() - om) < 0.05 * om
    assert 0.5 < t1[1] / half_curl.mean() < 0.75
    assert a_inner < 0.02


def test_micropolar_without_coupling_equals_classical_run(make_sim):
    """nu_t = 0: a += 0 <curl omega> and omega decouples, so positions and velocities after 30 steps equal the
    classical run (vorticity = none) to round-off (1e-6 relative). omega then only feels its XSPH smoothing
    omega_i += c sum_j Vbar_ij (omega_j - omega_i) W_ij (c = 0.05), antisymmetric in i <-> j: sum omega is kept
    (1e-5 of sum |omega|) while the random field is smoothed (its spread drops)."""
    common = dict(viscosity=1e-3, xsph=0.05)
    sims = [make_sim(**common), make_sim(vorticity="micropolar", options={"transfer_coefficient": 0.0}, **common)]
    rng = np.random.default_rng(1)
    x = sims[0].fluid_numpy()["position"]
    v0 = taylor_green(x, 0.6, 0.2)
    sims[0].set_fluid_numpy(velocity=v0)
    w0 = np.c_[np.zeros((len(x), 2)), rng.uniform(-5, 5, len(x))]
    sims[1].set_fluid_numpy(velocity=v0, angular_velocity=w0)
    for _ in range(30):
        for s in sims:
            s.step()
    a, b = (s.fluid_numpy() for s in sims)
    w = b["angular_velocity"][:, 2]
    spin_drift = abs(w.sum() - w0[:, 2].sum()) / np.abs(w0[:, 2]).sum()
    print(f"nu_t = 0: sum omega drift {spin_drift:.1e} of sum |omega|, std(omega) {w0[:, 2].std():.3f} -> {w.std():.3f}")
    assert spin_drift < 1e-5
    assert w.std() < 0.8 * w0[:, 2].std()
    dx = np.abs(a["position"] - b["position"]).max() / 0.6
    dv = np.abs(a["velocity"] - b["velocity"]).max() / np.abs(a["velocity"]).max()
    print(f"nu_t = 0 vs classical after 30 steps: max |dx|/L = {dx:.2e}, max |dv|/max|v| = {dv:.2e}")
    assert dx <= 1e-6 and dv <= 1e-6


def momentum_run(make_sim, dim, steps, nu_t, inv_theta, seed=0):
    """Periodic box, no gravity, no viscosity/XSPH (their V_j weights are not pairwise symmetric), Taylor-Green
    velocity plus random omega; returns the per-step linear and angular momenta."""
    n = 30 if dim == 2 else 10
    size = n * 0.02
    opts = {"transfer_coefficient": nu_t, "inverse_microinertia": inv_theta, "angular_xsph": 0.1}
    sim = make_sim(dim=dim, n=n, vorticity="micropolar", options=opts)
    theta = sim.vorticity.microinertia
    f = sim.fluid_numpy()
    x = f["position"]
    rng = np.random.default_rng(seed)
    v = taylor_green(x, size, 0.2)
    if dim == 3:
        v[:, 2] = 0.05 * np.sin(2 * math.pi * x[:, 0] / size)
        w = rng.uniform(-3, 3, (len(x), 3))
    else:
        w = np.c_[np.zeros((len(x), 2)), rng.uniform(-3, 3, len(x))]
    sim.set_fluid_numpy(velocity=v, angular_velocity=w)
    centre = np.full(3, 0.5 * size)
    if dim == 2:
        centre[2] = 0.0
    period = np.array([size if a < dim else 0.0 for a in range(3)])
    unwrapped = x.copy()
    prev = x.copy()
    rows = []
    for step in range(steps + 1):
        f = sim.fluid_numpy()
        pos = f["position"]
        d = pos - prev
        d -= np.where(period > 0, period * np.round(d / np.where(period > 0, period, 1.0)), 0.0)
        unwrapped += d
        prev = pos
        m, vel, om = f["mass"][:, None], f["velocity"], f["angular_velocity"]
        p = (m * vel).sum(axis=0)
        l_orb = (m * np.cross(unwrapped - centre, vel)).sum(axis=0)
        l_spin = (m * theta * om).sum(axis=0)
        scale_p = (m[:, 0] * np.linalg.norm(vel, axis=1)).sum()
        scale_l = (m[:, 0] * np.linalg.norm(unwrapped - centre, axis=1) * np.linalg.norm(vel, axis=1)).sum() \
            + (m[:, 0] * theta * np.linalg.norm(om, axis=1)).sum()
        rows.append((p, l_orb + l_spin, scale_p, scale_l))
        if step < steps:
            sim.step()
    return rows, sim


@pytest.mark.parametrize("dim", [2, 3])
def test_micropolar_conserves_linear_momentum(make_sim, dim):
    """a_i += nu_t sum_j Vbar_ij gradW_ij x (omega_i + omega_j) is antisymmetric in i <-> j (gradW_ji = -gradW_ij),
    DFSPH pressure is too: in a periodic box without gravity sum m v stays at its initial value to float32
    round-off (1e-5 of sum m |v|) over 50 steps. The total angular momentum L = sum m (x - c) x v + sum m Theta
    omega (unwrapped positions, c = box centre) is printed and bounded (3 % of sum m (|x - c||v| + Theta |omega|)):
    in a periodic box it is no invariant, since a pair across the boundary has x_i - x_j != x_ij; here the
    spin sink -2 nu_t sum m omega (random omega, nonzero sum) is balanced by the orbital torque of the coupling
    in the interior but not by the pairs across the boundary, so L oscillates by about 1 %. The exact balance is
    checked in test_micropolar_coupling_torques_balance."""
    steps = 50 if dim == 2 else 30
    rows, sim = momentum_run(make_sim, dim, steps, nu_t=0.05, inv_theta=10.0)
    p0 = rows[0][0]
    drift_p = max(np.linalg.norm(r[0] - p0) / r[2] for r in rows)
    l0, sl = rows[0][1], rows[0][3]
    drift_l = max(np.linalg.norm(r[1] - l0) for r in rows) / sl
    base, _ = momentum_run(make_sim, dim, steps, nu_t=0.0, inv_theta=10.0)
    drift_l0 = max(np.linalg.norm(r[1] - base[0][1]) for r in base) / base[0][3]
    print(f"{dim}D micropolar, {steps} steps (t = {sim.time:.3f} s): linear momentum drift {drift_p:.2e} of sum m|v|; "
          f"angular momentum drift {drift_l:.2e} of sum m(|x-c||v| + Theta|omega|) (classical nu_t = 0: {drift_l0:.2e})")
    assert drift_p < 1e-5
    assert drift_l < 0.03


@pytest.mark.parametrize("dim", [2, 3])
def test_micropolar_coupling_torques_balance(make_sim, dim):
    """Angular momentum of the coupling alone: the force's orbital torque T_orb = sum m (x - c) x nu_t <curl omega>
    and the spin torque T_spin = sum m Theta d omega/dt = sum m nu_t (<curl v> - 2 omega) cancel, up to the
    lattice error of sum_j V_j |x_ij|^2 gradW_ij / |x_ij| ~ -2 (about 1-2 %), for v and omega confined to the
    interior of a free block (Gaussian vortex in v, Gaussian blob in omega; no surface terms; angular_xsph 0,
    dt = 1e-4 s so that the implicit lag 2 dt nu_t / Theta is 1e-3). A sign error in either term gives
    |T_orb + T_spin| ~ 2 |T_orb|."""
    n = 30 if dim == 2 else 16
    nu_t, inv_theta, dt = 0.05, 5.0, 1e-4
    sim = make_sim(dim=dim, n=n, periodic=False, vorticity="micropolar",
                   options={"transfer_coefficient": nu_t, "inverse_microinertia": inv_theta, "angular_xsph": 0.0})
    theta = sim.vorticity.microinertia
    f = sim.fluid_numpy()
    x = f["position"]
    c = x.mean(axis=0)
    d = x - c
    sigma = 0.06 if dim == 2 else 0.035
    g_v = np.exp(-(d ** 2).sum(axis=1) / (2 * (0.8 * sigma) ** 2))[:, None]
    g_w = np.exp(-((d - 0.3 * sigma) ** 2).sum(axis=1) / (2 * sigma ** 2))[:, None]
    axis_v = np.array([0.0, 0.0, 2.0]) if dim == 2 else np.array([0.5, 1.0, -1.5])
    axis_w = np.array([0.0, 0.0, -3.0]) if dim == 2 else np.array([2.0, -1.0, 1.0])
    v = np.cross(axis_v, d) * g_v
    w0 = axis_w * g_w
    sim.set_fluid_numpy(velocity=v, angular_velocity=w0)
    sim.refresh_fields()
    accel = wp.zeros(sim.model.fluid_count, dtype=wp.vec3, device=sim.device)
    sim.vorticity.apply(sim.solver, sim.state, accel, dt)
    order = np.argsort(sim.state.particle_id.numpy(), kind="stable")
    a = accel.numpy()[order].astype(np.float64)
    w1 = sim.fluid_numpy(refresh=False)["angular_velocity"]
    m = f["mass"][:, None]
    force = (m * a).sum(axis=0)
    t_orb = (m * np.cross(d, a)).sum(axis=0)
    t_spin = (m * theta * (w1 - w0) / dt).sum(axis=0)
    scale = 2.0 * nu_t * (m * np.linalg.norm(w0, axis=1)[:, None]).sum()
    mismatch = np.linalg.norm(t_orb + t_spin) / np.linalg.norm(t_orb)
    print(f"{dim}D coupling torques: T_orb {np.round(t_orb, 6)}, T_spin {np.round(t_spin, 6)}, "
          f"|T_orb + T_spin| / |T_orb| = {mismatch:.4f}, |sum m a| / (2 nu_t sum m |omega|) = {np.linalg.norm(force) / scale:.1e}")
    assert np.linalg.norm(t_orb) > 0.3 * scale
    assert mismatch < 0.03
    assert np.linalg.norm(force) < 1e-5 * scale


def test_micropolar_implicit_spin_update_is_stable_for_large_dt(make_sim):
    """omega <- (omega + c S + dt beta <curl v>) / (1 + 2 dt beta), beta = nu_t / Theta: with dt beta = 10 an explicit
    update would multiply omega by (1 - 2 dt beta) = -19 per step; the implicit one stays finite and bounded by
    max(|omega(0)|, max |<curl v>| / 2) (a convex combination). Laminar nu > nu_t / 2 damps the coupling's
    anti-diffusion; r = 0.05 m so that the step is dt_max = 0.02 s under the viscous limit. Infinite
    microinertia (inverse 0) leaves omega unchanged."""
    nu_t, inv_theta, dt = 0.05, 1e4, 0.02
    opts = {"transfer_coefficient": nu_t, "inverse_microinertia": inv_theta, "angular_xsph": 0.05}
    sim = make_sim(r=0.05, vorticity="micropolar", options=opts, viscosity=0.03, xsph=0.05, dt_max=dt, cfl=0.4)
    x = sim.fluid_numpy()["position"]
    rng = np.random.default_rng(3)
    w0 = np.c_[np.zeros((len(x), 2)), rng.uniform(-20, 20, len(x))]
    sim.set_fluid_numpy(velocity=taylor_green(x, 3.0, 0.5), angular_velocity=w0)
    bound = np.abs(w0).max()
    dts = []
    for _ in range(40):
        f = sim.fluid_numpy()
        bound = max(bound, 0.5 * np.linalg.norm(f["vorticity"], axis=1).max())
        dts.append(sim.step().dt)
    f = sim.fluid_numpy()
    w = np.linalg.norm(f["angular_velocity"], axis=1)
    print(f"implicit spin: dt beta = {max(dts) * nu_t * inv_theta:.1f}, max|omega| = {w.max():.3f} rad/s "
          f"(bound {bound:.3f}), max|v| = {np.abs(f['velocity']).max():.3f} m/s")
    assert max(dts) * nu_t * inv_theta >= 5.0
    assert np.all(np.isfinite(f["velocity"])) and np.all(np.isfinite(w))
    assert w.max() <= bound * (1 + 1e-4)
    assert np.abs(f["velocity"]).max() < 1.0

    frozen = make_sim(vorticity="micropolar", options={"transfer_coefficient": 0.1, "inverse_microinertia": 0.0})
    assert math.isinf(frozen.vorticity.microinertia)
    xf = frozen.fluid_numpy()["position"]
    wf = np.c_[np.zeros((len(xf), 2)), rng.uniform(-1, 1, len(xf))]
    frozen.set_fluid_numpy(velocity=taylor_green(xf, 0.6, 0.1), angular_velocity=wf)
    for _ in range(5):
        frozen.step()
    np.testing.assert_allclose(frozen.fluid_numpy()["angular_velocity"], wf, atol=1e-6)


def test_micropolar_moving_lid_drives_negative_spin(make_sim):
    """<curl v> includes walls at their velocity: a lid sliding at +U over fluid at rest shears du/dy > 0 near it,
    so <curl v>_z < 0 there and omega, driven by nu_t/Theta <curl v>, turns negative next to the lid."""
    r, n = 0.01, 20
    size = 2 * r * n
    walls = [{"name": "Box", "min": [0.0, 0.0], "max": [size, size], "faces": ["-x", "+x", "-y"]},
             {"name": "Lid", "min": [0.0, 0.0], "max": [size, size], "faces": ["+y"], "velocity": [1.0, 0.0]}]
    sim = make_sim(n=n, r=r, periodic=False, walls=walls, vorticity="micropolar",
                   options={"transfer_coefficient": 0.01, "inverse_microinertia": 100.0}, viscosity=1e-3)
    for _ in range(5):
        sim.step()
    f = sim.fluid_numpy()
    top = f["position"][:, 1] > size - 2 * r
    mid = np.abs(f["position"][:, 0] - 0.5 * size) < 0.25 * size
    w = f["angular_velocity"][top & mid][:, 2]
    print(f"lid: mean omega_z next to the lid {w.mean():.3f} rad/s, curl {f['vorticity'][top & mid][:, 2].mean():.2f} 1/s")
    assert np.all(w < 0.0)


# ---------------------------------------------------------------------------------------------
# scene validation


def base_scene_dict():
    return {"simulation": {"dimension": 2, "particle_radius": 0.01, "end_time": 1.0},
            "fluid": {}, "fluid_blocks": [{"min": [0, 0], "max": [0.2, 0.2]}]}


def test_unknown_vorticity_method_is_rejected():
    """fluid.vorticity must name a registered method."""
    d = base_scene_dict()
    d["fluid"]["vorticity"] = "micropolarr"
    with pytest.raises(SceneError, match="micropolar"):
        warpsph.parse_scene(d)


def test_negative_transfer_coefficient_is_rejected():
    """fluid.micropolar.transfer_coefficient = nu_t must be >= 0."""
    d = base_scene_dict()
    d["fluid"].update(vorticity="micropolar", micropolar={"transfer_coefficient": -0.1})
    with pytest.raises(SceneError, match="transfer_coefficient"):
        warpsph.parse_scene(d)


def test_confinement_parameters_are_validated_and_defaulted():
    """Defaults come from ForceVorticityConfinement.PARAMETERS; a negative epsilon is rejected."""
    d = base_scene_dict()
    d["fluid"]["vorticity"] = "confinement"
    sc = warpsph.parse_scene(d)
    assert sc.fluid.vorticity_options == {"epsilon": 0.1, "threshold": 1e-6, "conserve_momentum": True}
    d["fluid"]["confinement"] = {"epsilon": -1.0}
    with pytest.raises(SceneError, match="epsilon"):
        warpsph.parse_scene(d)
