"""Frame diagnostics: the orbital angular momentum about the centre of mass (translation invariant, and
continuous across periodic boundaries), the expansion error beside the compression-only density error,
the spin energy."""
import numpy as np
import pytest

import warpsph
from warpsph.diagnostics import frame_diagnostics


def rigid_rotation(n=200, omega=2.0, centre=(0.3, -0.2, 0.0), seed=0):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-0.5, 0.5, (n, 3)) + np.asarray(centre)
    x[:, 2] = 0.0
    v = np.zeros_like(x)
    c = x.mean(axis=0)
    v[:, 0] = -omega * (x[:, 1] - c[1])
    v[:, 1] = omega * (x[:, 0] - c[0])
    return x, v


def test_orbital_angular_momentum_is_taken_about_the_centre_of_mass():
    """L = m sum (x_i - x_c) x v_i: for a rigid rotation about the centre of mass L_z = m omega sum |x_i - x_c|^2,
    the same wherever the body sits (about the origin it would pick up M x_c x V, here 0, and for a body moving
    along x_c it would depend on where the origin is)."""
    x, v = rigid_rotation()
    v += np.array([1.0, 0.5, 0.0])  # plus a translation: about the origin L would change with x_c
    kw = dict(mass=0.1, rest_density=1000.0, density=np.full(len(x), 1000.0), curl=np.zeros_like(x))
    here = frame_diagnostics(position=x, velocity=v, **kw)["angular_momentum_orbital"]
    moved = frame_diagnostics(position=x + np.array([5.0, -3.0, 0.0]), velocity=v, **kw)["angular_momentum_orbital"]
    c = x.mean(axis=0)
    expected = 0.1 * 2.0 * np.sum((x[:, 0] - c[0]) ** 2 + (x[:, 1] - c[1]) ** 2)
    assert here[2] == pytest.approx(expected, rel=1e-12)
    assert moved[2] == pytest.approx(expected, rel=1e-9)


def test_density_errors_report_compression_and_expansion():
    rho = np.array([990.0, 1000.0, 1020.0])
    d = frame_diagnostics(mass=1.0, rest_density=1000.0, position=np.zeros((3, 3)), velocity=np.zeros((3, 3)), density=rho,
                          curl=np.zeros((3, 3)), angular_velocity=np.ones((3, 3)), microinertia=2.0)
    assert d["max_density_error"] == pytest.approx(0.02)
    assert d["max_expansion_error"] == pytest.approx(0.01)
    assert d["spin_energy"] == pytest.approx(0.5 * 1.0 * 2.0 * 9.0)  # 1/2 m Theta sum |omega|^2


def test_angular_momentum_does_not_jump_when_particles_cross_a_periodic_boundary(periodic_box):
    """A periodic channel in uniform flow along x (no forces act: no gravity, no viscosity): particles leave at
    x = 1 and come back at x = 0. With wrapped positions the orbital angular momentum about the centre of mass
    jumps by m L v_y at every crossing (about 1e-2 M U L per frame here); unwrapped it stays within 1e-3 M U L."""
    sim = warpsph.Simulation(periodic_box(r=0.025, end_time=0.5, simulation={"fps": 20},
                                          solver={"name": "dfsph", "tension": True}))
    x = sim.fluid_numpy()["position"]
    v = np.zeros_like(x)
    v[:, 0] = 1.0
    v[:, 1] = 0.5 * np.sin(2 * np.pi * x[:, 0])  # a shear wave, so L about the centre is not zero
    sim.set_fluid_numpy(velocity=v)
    sim.run()
    lz = np.array([row["angular_momentum_orbital"][2] for row in sim.frame_diagnostics])
    scale = sim.model.particle_mass * sim.model.fluid_count * 1.0 * 1.0  # M U L
    assert np.abs(np.diff(lz)).max() < 1e-3 * scale
