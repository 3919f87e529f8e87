"""SPH difference operators of warpsph.sph (docs/methods.md "Operators") on a fluid block at rest.

A Simulation of a single fluid block (no walls, no gravity) is built but never stepped; its solver
builds the CSR lists and the density (solver.update_neighbors, solver.compute_density), and the
operator kernels run on solver.ctx with V_j = m_j / rho_j:

  <grad f>_i = sum_j V_j (f_j - f_i) gradW_ij
  <div v>_i  = sum_j V_j (v_j - v_i) . gradW_ij
  <curl v>_i = sum_j V_j (v_i - v_j) x gradW_ij

For f = a.x, v = A x and v = Omega x x these give M a, tr(A M) and tr(M) Omega - M Omega with the
moment matrix M = sum_j V_j (x_j - x_i) (x) gradW_ij. In the interior of the 2r lattice (h = 4r) M = c I
with the lattice constant c = sum_j V_j r_j (-dW/dr) / d = 1.0122 (2D) / 1.0201 (3D) (computed below by
finite differences of the host kernel: the quadrature error of the under-resolved kernel, see
test_kernel.py), so the operators are checked against c a, c tr(A), 2 c Omega to 1e-3 (float32 positions:
~1e-5), and against the exact a, tr(A), 2 Omega within the lattice error (2.5 %; curl within 3 %).

Interior: particles farther than h from the block surface. On the lattice only the first layer (r from the
surface) has a truncated support (rho down to 0.70 rho0 in 2D, 0.61 rho0 in 3D, so V_j up to 1.6x larger);
it lies at least h from every interior particle, where gradW vanishes, so interior sums see V_j = m / rho0 only.
"""

import numpy as np
import pytest
import warp as wp

from warpsph.simulation import Simulation
from warpsph.sph import cubic_w_numpy, curl_velocity_kernel, divergence_kernel, gradient_kernel, lattice_kernel_sum

R = 0.01  # particle radius [m]
H = 4 * R
RHO0 = 1000.0


@pytest.fixture(scope="module", params=[2, 3], ids=["2d", "3d"])
def block(request, periodic_box, device):
    d = request.param
    n = 16 if d == 2 else 12  # particles per axis; interior (> h = 2 spacings from the surface): 12^2 / 8^3
    L = n * 2 * R
    scene = periodic_box(r=R, size=L, dimension=d, periodic=False, fluid={"rest_density": RHO0}, path="operators.toml")
    sim = Simulation(scene, device=device)
    solver, state = sim.solver, sim.state
    solver.update_neighbors(state)
    solver.compute_density(state)
    x = state.position.numpy().astype(np.float64)
    depth = np.min(np.concatenate([x[:, :d], L - x[:, :d]], axis=1), axis=1)  # distance to the block surface
    return dict(d=d, sim=sim, x=x, depth=depth, density=state.density.numpy().astype(np.float64))


def lattice_c(d):
    """c = (1/d) sum_j V r_j (-dW/dr) over the 2r lattice, V = m / rho0 = 1 / sum_j W_ij (mass correction)."""
    s = 2 * R
    n = 3
    axis = np.arange(-n, n + 1) * s
    pts = np.stack([g.ravel() for g in np.meshgrid(*([axis] * d), indexing="ij")], axis=1)
    r = np.linalg.norm(pts, axis=1)
    r = r[r > 0]
    e = 1e-6 * H
    dwdr = (cubic_w_numpy(r + e, H, d) - cubic_w_numpy(r - e, H, d)) / (2 * e)
    return float(np.sum(r * -dwdr) / lattice_kernel_sum(s, H, d) / d)


def run_kernel(kernel, block, field, out_dtype):
    sim = block["sim"]
    n = sim.model.fluid_count
    dtype = float if field.ndim == 1 else wp.vec3
    f = wp.array(field.astype(np.float32), dtype=dtype, device=sim.device)
    out = wp.zeros(n, dtype=out_dtype, device=sim.device)
    wp.launch(kernel, dim=n, inputs=[sim.solver.ctx, sim.state.position, f, sim.state.density], outputs=[out], device=sim.device)
    return out.numpy().astype(np.float64)


def test_interior_density_is_rest_density(block):
    """rho_i = sum_j m W_ij = rho0 in the interior (> h from the surface): the set-up mass correction
    m = rho0 / sum_j W_ij makes this exact up to float32 round-off (1e-5)."""
    inner = block["depth"] > H
    assert inner.sum() > 50
    np.testing.assert_allclose(block["density"][inner], RHO0, rtol=1e-5)


def test_gradient_of_linear_field(block):
    """<grad f>_i = c a for f = a.x + b (rel 1e-3); = a within the lattice error 2.5 %."""
    d, x, depth = block["d"], block["x"], block["depth"]
    a = np.array([0.7, -1.3, 0.4]) if d == 3 else np.array([0.7, -1.3, 0.0])
    f = x @ a + 2.5
    g = run_kernel(gradient_kernel, block, f, wp.vec3)
    c = lattice_c(d)
    deep = depth > H
    assert deep.sum() >= (100 if d == 2 else 400)
    np.testing.assert_allclose(g[deep], np.tile(c * a, (deep.sum(), 1)), rtol=0, atol=1e-3 * np.linalg.norm(a))
    np.testing.assert_allclose(g[deep], np.tile(a, (deep.sum(), 1)), rtol=0, atol=0.025 * np.linalg.norm(a))
    if d == 2:
        np.testing.assert_array_equal(g[:, 2], 0.0)


def test_divergence_of_linear_velocity(block):
    """<div v>_i = tr(A M) = c tr(A) for v = A x (+ a constant), A non-symmetric (rel 1e-3 of |A|);
    = tr(A) within 2.5 % of |A|."""
    d, x, depth = block["d"], block["x"], block["depth"]
    A = np.array([[0.9, 0.4, -0.3], [-0.2, 0.5, 0.7], [0.6, -0.8, -0.6]])
    if d == 2:
        A[2, :] = A[:, 2] = 0.0
    v = x @ A.T + np.array([0.3, -0.1, 0.2 if d == 3 else 0.0])
    div = run_kernel(divergence_kernel, block, v, float)
    c = lattice_c(d)
    deep = depth > H
    scale = np.abs(A).max()
    np.testing.assert_allclose(div[deep], c * np.trace(A), rtol=0, atol=1e-3 * scale)
    np.testing.assert_allclose(div[deep], np.trace(A), rtol=0, atol=0.025 * scale)


def test_curl_of_rigid_rotation(block):
    """<curl v>_i = tr(M) Omega - M Omega = 2 c Omega for v = Omega x (x - x0) (docs/methods.md sign check:
    +2 Omega, about 2.03 Omega on the lattice): 2 c Omega to 1e-3 and 2 Omega within 3 %."""
    d, x, depth = block["d"], block["x"], block["depth"]
    omega = np.array([0.3, -0.5, 0.8]) if d == 3 else np.array([0.0, 0.0, 1.7])
    x0 = x.mean(axis=0)
    v = np.cross(omega, x - x0)
    curl = run_kernel(curl_velocity_kernel, block, v, wp.vec3)
    c = lattice_c(d)
    deep = depth > H
    w = np.linalg.norm(omega)
    np.testing.assert_allclose(curl[deep], np.tile(2 * c * omega, (deep.sum(), 1)), rtol=0, atol=1e-3 * w)
    ratio = curl[deep] @ omega / w**2
    assert np.all(np.abs(ratio / 2 - 1) < 0.03), f"curl / Omega = {ratio.min():.4f}..{ratio.max():.4f}"
    assert ratio.mean() == pytest.approx(2 * c, rel=1e-4)
    assert ratio.mean() == pytest.approx({2: 2.0244, 3: 2.0402}[d], abs=1e-3)
