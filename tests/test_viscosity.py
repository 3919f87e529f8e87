"""The two discrete viscosity operators (warpsph/forces/viscosity.py) against nu laplacian(v).

"standard" (docs/methods.md): 2 (d + 2) nu sum_j V_j (v_ij . x_ij) / (|x_ij|^2 + 0.01 h^2) gradW_ij.
"consistent": nu (2 d / sum_j w_ij |x_ij|^2) sum_j w_ij (v_j - v_i - G_i x_ji), w_ij = -2 V_j (x_ij . gradW_ij)
/ (|x_ij|^2 + 0.01 h^2), G_i the kernel-gradient-corrected velocity gradient: exact for quadratic fields
where the neighbourhood's second moment is isotropic (lattice, jittered lattice interiors).
"""
import numpy as np
import pytest

import warpsph
from warpsph.analytic import taylor_green_energy, taylor_green_velocity
from warpsph.simulation import Simulation


@pytest.fixture
def free_block(periodic_box, device):
    """free_block(d, n, operator, r=0.01) -> a Simulation: a fluid block of n^d particles without walls or
    gravity (nu = 1), for one force evaluation."""

    def build(d: int, n: int, operator: str, r: float = 0.01):
        hi = [2 * r * n] * d
        scene = periodic_box(r=r, size=2 * r * n, dimension=d, domain={"min": [-0.1] * d, "max": [x + 0.1 for x in hi]},
                             fluid={"viscosity": 1.0, "viscosity_operator": operator})
        return Simulation(scene, device=device)

    return build


def viscous_acceleration(sim, position, velocity):
    """(position, acceleration) of the viscosity alone [m/s^2] for the given fields (id order)."""
    sim.set_fluid_numpy(position=position, velocity=velocity)
    s, st = sim.solver, sim.state
    s.update_neighbors(st)
    s.compute_density(st)
    accel = s.non_pressure_accelerations(st, 1e-3).numpy()  # gravity is zero: viscosity only
    return st.position.numpy(), accel


FIELDS = {  # divergence-free quadratic fields v(x) and their laplacian (in units of nu)
    "shear u = y^2": (lambda p: np.c_[p[:, 1] ** 2, 0 * p[:, 0], 0 * p[:, 0]], (2.0, 0.0, 0.0)),
    "strain u = x^2, v = -2 x y": (lambda p: np.c_[p[:, 0] ** 2, -2 * p[:, 0] * p[:, 1], 0 * p[:, 0]], (2.0, 0.0, 0.0)),
    "diagonal shear u = v = (x - y)^2 / 2": (lambda p: np.c_[0.5 * (p[:, 0] - p[:, 1]) ** 2, 0.5 * (p[:, 0] - p[:, 1]) ** 2, 0 * p[:, 0]], (2.0, 2.0, 0.0)),
}


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("field", list(FIELDS))
@pytest.mark.parametrize("jitter", [0.0, 0.3])
def test_consistent_operator_on_quadratic_fields(free_block, d, field, jitter):
    """Interior particles (farther than h = 4r from the block faces) of a 2r lattice, exact or jittered by
    up to `jitter` r per axis; error |a_i - nu laplacian(v)| / |laplacian| per particle, RMS over them.
    On the lattice the consistent operator is exact (float32: < 1e-3) and the standard one is not
    (0.65 x in shear, 1.97 x in strain, 1.31 x in the diagonal shear in 2D). Jittered by 0.3 r, the
    consistent operator is no longer exact where a neighbourhood's second moment is anisotropic
    (measured RMS 3..14 %), but stays over 20 x closer than the standard one (measured RMS 90..900 %)."""
    n = 24 if d == 2 else 10
    r = 0.01
    f, lap = FIELDS[field]
    lap = np.asarray(lap)
    rms = {}
    for operator in ("consistent", "standard"):
        sim = free_block(d, n, operator, r)
        p0 = sim.fluid_numpy()["position"]
        p = p0.copy()
        p[:, :d] += np.random.default_rng(7).uniform(-jitter * r, jitter * r, size=(len(p), d))
        x, a = viscous_acceleration(sim, p, f(p - p0.mean(axis=0)))
        inside = np.all((x[:, :d] > (4 + jitter) * r) & (x[:, :d] < 2 * r * n - (4 + jitter) * r), axis=1)
        assert inside.sum() >= 8
        err = np.linalg.norm(a[inside] - lap, axis=1) / np.linalg.norm(lap)
        rms[operator] = float(np.sqrt(np.mean(err**2)))
    if jitter == 0.0:
        assert rms["consistent"] < 1e-3 and rms["standard"] > 0.25, rms
    else:
        assert rms["consistent"] < 0.15 and rms["consistent"] < rms["standard"] / 20, rms


@pytest.mark.parametrize("operator, bound", [("consistent", 0.02), ("standard", None)])
def test_taylor_green_decay_rate(operator, bound):
    """Decaying Taylor-Green vortex u = U (sin kx cos ky, -cos kx sin ky), k = 2 pi, unit-period box
    (periodic), nu = 0.01, U = 0.1, 40 x 40, WCSPH (c = 1 m/s = 10 U, linear equation of state, negative
    pressure kept): kinetic energy E/E0 = exp(-16 pi^2 nu t) analytically. At t = 0.25 s and 0.5 s, while
    the lattice is still nearly intact, the consistent operator is within 2 % of it (measured -0.4 %,
    -0.2 %). The standard operator decays 1.3 x too fast there (measured -12 %, -23 %): on the lattice it
    gives 1.31 x the laplacian for the diagonal wave vectors (k, k) of this field."""
    r = 1.0 / 80
    sim = Simulation(warpsph.parse_scene({
        "simulation": {"dimension": 2, "particle_radius": r, "gravity": [0, 0], "end_time": 0.5, "fps": 20, "dt_max": 0.01},
        "domain": {"min": [0, 0], "max": [1, 1], "periodic": ["x", "y"]},
        "solver": {"name": "wcsph", "speed_of_sound": 1.0, "exponent": 1.0, "clamp_negative_pressure": False},
        "fluid": {"viscosity": 0.01, "viscosity_operator": operator},
        "fluid_blocks": [{"min": [0, 0], "max": [1, 1]}],
    }))
    v = taylor_green_velocity(sim.fluid_numpy()["position"], 0.1)
    sim.set_fluid_numpy(velocity=v)
    e0 = np.sum(v**2)
    errors = []
    for t in (0.25, 0.5):
        sim.run(end_time=t)
        e = np.sum(sim.fluid_numpy()["velocity"] ** 2) / e0
        errors.append(e / taylor_green_energy(t, 0.01) - 1.0)
    if bound is not None:
        assert max(abs(e) for e in errors) < bound, errors
    else:
        assert all(e < -0.08 for e in errors), errors  # the documented lattice anisotropy, so the test above can fail


@pytest.mark.parametrize("operator", ["consistent", "standard"])
def test_walls_uniform_flow_over_free_slip_and_no_slip_floors(operator):
    """Uniform flow v = (U, 0) over a floor at rest: a free-slip floor exerts no viscous force (the
    consistent operator sees it at the fluid's own velocity, the standard one leaves it out): |a| <
    1e-3 U nu / r^2 everywhere; a no-slip floor drags the first fluid row backwards (a_x < 0 there, and
    below 1e-3 U nu / r^2 in magnitude from the third row up, out of the walls' reach)."""
    r, n, U = 0.01, 12, 1.0
    for slip in ("free-slip", "no-slip"):
        sim = Simulation(warpsph.parse_scene({
            "simulation": {"dimension": 2, "particle_radius": r, "gravity": [0, 0], "end_time": 1.0},
            "domain": {"min": [0, -0.1], "max": [2 * r * n, 2 * r * n + 0.1], "periodic": ["x"]},
            "fluid": {"viscosity": 1.0, "viscosity_operator": operator},
            "fluid_blocks": [{"min": [0, 0], "max": [2 * r * n, 2 * r * n]}],
            "walls": [{"name": "Floor", "min": [0, 0], "max": [2 * r * n, 2 * r * n], "faces": ["-y"], "layers": 2, "slip": slip}],
        }))
        p = sim.fluid_numpy()["position"]
        v = np.zeros_like(p)
        v[:, 0] = U
        x, a = viscous_acceleration(sim, p, v)
        scale = 1e-3 * U / r**2
        if slip == "free-slip":
            assert np.abs(a).max() < scale, np.abs(a).max()
        else:
            first = x[:, 1] < 2 * r
            assert np.all(a[first, 0] < -100 * scale), a[first, 0].max()
            assert np.abs(a[x[:, 1] > 4 * r]).max() < scale
