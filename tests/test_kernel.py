"""Cubic spline kernel (docs/methods.md "Kernel"): the Warp funcs `cubic_w` / `cubic_grad`, evaluated through
small kernels defined here, against the host copy `cubic_w_numpy`, finite differences and the
integral and lattice identities an SPH kernel must satisfy.

Lattice: spacing s = 2r, support h = 4r = 2s, V0 = s^d (the simulator's set-up). Tolerances are
float32 round-off (Warp evaluates in float32) unless a discretisation error of the s = h/2 lattice is
named, in which case its size is computed here and stated.
"""
import math

import numpy as np
import pytest
import warp as wp

from warpsph.sph import (KernelParams, cubic_grad, cubic_w, cubic_w_numpy, kernel_normalisation, kernel_params,
                         lattice_kernel_sum)

R = 0.01  # particle radius [m]
H = 4.0 * R  # support radius [m]
F32 = 1.2e-7  # float32 unit round-off


@wp.kernel
def _eval_w(r: wp.array(dtype=float), kp: KernelParams, out: wp.array(dtype=float)):
    i = wp.tid()
    out[i] = cubic_w(r[i], kp)


@wp.kernel
def _eval_grad(x: wp.array(dtype=wp.vec3), kp: KernelParams, out: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    out[i] = cubic_grad(x[i], kp)


def warp_w(r, h, d):
    """W(r) [1/m^d] from the Warp func, as float64."""
    r = np.asarray(r, dtype=np.float32)
    out = wp.zeros(len(r), dtype=float, device="cpu")
    wp.launch(_eval_w, dim=len(r), inputs=[wp.array(r, dtype=float, device="cpu"), kernel_params(h, d)], outputs=[out], device="cpu")
    return out.numpy().astype(np.float64)


def warp_grad(x, h, d):
    """grad_i W(x) [1/m^(d+1)] for displacements x = x_i - x_j, shape (n, 3), from the Warp func."""
    x = np.asarray(x, dtype=np.float32).reshape(-1, 3)
    out = wp.zeros(len(x), dtype=wp.vec3, device="cpu")
    wp.launch(_eval_grad, dim=len(x), inputs=[wp.array(x, dtype=wp.vec3, device="cpu"), kernel_params(h, d)], outputs=[out], device="cpu")
    return out.numpy().astype(np.float64)


def lattice(spacing, h, d):
    """Offsets x_j - x_i [m], shape (n, 3), of a cubic lattice around x_i = 0 covering the support (self included)."""
    n = int(math.ceil(h / spacing)) + 1
    axis = np.arange(-n, n + 1) * spacing
    pts = np.stack([g.ravel() for g in np.meshgrid(*([axis] * d), indexing="ij")], axis=1)
    if d == 2:
        pts = np.concatenate([pts, np.zeros((len(pts), 1))], axis=1)
    return pts


def dw_dr_fd(r, h, d, eps=1e-6):
    """dW/dr [1/m^(d+1)] by central differences of the float64 host kernel (independent of cubic_grad)."""
    e = eps * h
    return (cubic_w_numpy(r + e, h, d) - cubic_w_numpy(np.maximum(r - e, 0.0), h, d)) / (r + e - np.maximum(r - e, 0.0))


@pytest.mark.parametrize("d", [2, 3])
def test_warp_kernel_matches_numpy_copy_and_formula(d):
    """cubic_w (Warp, float32) = cubic_w_numpy (float64) = k (6q^3 - 6q^2 + 1) / 2k (1-q)^3 / 0 on r in [0, 1.5h],
    within float32 round-off of k (|W| <= k); k = 8/(pi h^3) (3D) or 40/(7 pi h^2) (2D)."""
    k = kernel_normalisation(H, d)
    assert k == pytest.approx(8 / (math.pi * H**3) if d == 3 else 40 / (7 * math.pi * H**2), rel=1e-15)
    r = np.linspace(0.0, 1.5 * H, 3001)
    q = r / H
    formula = np.where(q <= 0.5, k * (6 * q**3 - 6 * q**2 + 1), np.where(q <= 1, 2 * k * (1 - q) ** 3, 0.0))
    np.testing.assert_allclose(cubic_w_numpy(r, H, d), formula, rtol=0, atol=1e-12 * k)
    np.testing.assert_allclose(warp_w(r, H, d), formula, rtol=0, atol=8 * F32 * k)
    assert warp_w([0.0], H, d)[0] == pytest.approx(k, rel=4 * F32)


@pytest.mark.parametrize("d", [2, 3])
def test_gradient_matches_finite_differences(d):
    """cubic_grad(x) = dW/dr x/|x| for x = x_i - x_j (gradient w.r.t. x_i), dW/dr from central differences
    of the float64 host kernel; tolerance 1e-4 k/h (FD truncation ~1e-11, float32 ~1e-6 of k/h)."""
    rng = np.random.default_rng(3)
    dirs = rng.normal(size=(400, 3))
    if d == 2:
        dirs[:, 2] = 0.0
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    r = rng.uniform(0.02 * H, 0.999 * H, size=len(dirs))
    x = dirs * r[:, None]
    expected = dw_dr_fd(r, H, d)[:, None] * dirs
    k = kernel_normalisation(H, d)
    np.testing.assert_allclose(warp_grad(x, H, d), expected, rtol=0, atol=1e-4 * k / H)
    # points away from the origin: grad_i W points from x_j to x_i with a negative slope, i.e. towards x_j
    assert np.all(np.einsum("ij,ij->i", warp_grad(x, H, d), x) < 0)
    np.testing.assert_array_equal(warp_grad(np.zeros((1, 3)), H, d), 0.0)


@pytest.mark.parametrize("d", [2, 3])
def test_compact_support(d):
    """W(r) = 0 and gradW(x) = 0 exactly for r = |x| >= h; W continuous at h: W(h (1 - e)) = 2k e^3."""
    r = H * np.array([1.0, 1.0 + 1e-6, 1.01, 1.5, 2.0, 10.0])
    np.testing.assert_array_equal(warp_w(r, H, d), 0.0)
    np.testing.assert_array_equal(cubic_w_numpy(r, H, d), 0.0)
    x = np.zeros((len(r), 3))
    x[:, 0] = r
    x[:, 1] = 0.0
    np.testing.assert_array_equal(warp_grad(x, H, d), 0.0)
    diag = np.array([[1.0, 1.0, 1.0 if d == 3 else 0.0]]) / math.sqrt(3.0 if d == 3 else 2.0) * H * 1.0001
    np.testing.assert_array_equal(warp_grad(diag, H, d), 0.0)
    k = kernel_normalisation(H, d)
    e = 1e-2
    assert warp_w([H * (1 - e)], H, d)[0] == pytest.approx(2 * k * e**3, rel=1e-3)


def _simpson(y, dx):
    assert len(y) % 2 == 1
    return dx / 3.0 * (y[0] + y[-1] + 4.0 * y[1:-1:2].sum() + 2.0 * y[2:-1:2].sum())


@pytest.mark.parametrize("d", [2, 3])
def test_normalisation_radial_integral(d):
    """int W dV = 1: 2D int_0^h W(r) 2 pi r dr, 3D int_0^h W(r) 4 pi r^2 dr, Simpson on 20001 points of the
    Warp-evaluated kernel (W is C2 at q = 1/2, so Simpson is accurate to ~1e-12; float32 values ~1e-7)."""
    r = np.linspace(0.0, H, 20001)
    w = warp_w(r, H, d)
    shell = 2 * math.pi * r if d == 2 else 4 * math.pi * r**2
    assert _simpson(w * shell, r[1] - r[0]) == pytest.approx(1.0, abs=1e-4)
    assert _simpson(cubic_w_numpy(r, H, d) * shell, r[1] - r[0]) == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("d", [2, 3])
def test_partition_of_unity_on_the_2r_lattice(d):
    """sum_j V0 W(x_i - x_j) = 1 on the 2r lattice with h = 4r, V0 = (2r)^d: the raw sum is within 1 % of 1
    (measured: 1.00086 in 2D, 0.99997 in 3D), and with the set-up mass correction m = rho0 / sum_j W_ij
    (model.py) the interior density sum_j m W_ij equals rho0 to float32 round-off; the Warp-evaluated
    sum equals `lattice_kernel_sum` (host, float64) to float32 round-off."""
    s = 2 * R
    v0 = s**d
    off = lattice(s, H, d)
    w = warp_w(np.linalg.norm(off, axis=1), H, d)
    raw = v0 * w.sum()
    assert raw == pytest.approx(1.0, rel=0.01)
    host = lattice_kernel_sum(s, H, d)
    assert w.sum() == pytest.approx(host, rel=20 * F32)
    rho0 = 1000.0
    mass = rho0 / host
    assert mass * w.sum() == pytest.approx(rho0, rel=20 * F32)


def _moments(spacing, h, d):
    """(M, G, c_fd): M = sum_j V0 (x_j - x_i) (x) gradW_ij and G = sum_j V0 gradW_ij with the Warp gradient,
    V0 = spacing^d, and c_fd = (1/d) sum_j V0 r_j (-dW/dr) (finite differences of the host kernel), the
    value M must take on a cubic lattice (M is isotropic there: M = c I)."""
    off = lattice(spacing, h, d)  # x_j - x_i
    v0 = spacing**d
    g = warp_grad(-off, h, d)  # gradW_ij evaluated at x_ij = x_i - x_j = -off
    m = v0 * np.einsum("ni,nj->ij", off, g)[:d, :d]
    r = np.linalg.norm(off, axis=1)
    nz = r > 0
    c_fd = v0 * np.sum(r[nz] * -dw_dr_fd(r[nz], h, d)) / d
    return m, v0 * g.sum(axis=0), c_fd


@pytest.mark.parametrize("d", [2, 3])
def test_gradient_moment_identity(d):
    """sum_j V0 (x_j - x_i) (x) gradW_ij = I (d x d block) and sum_j V0 gradW_ij = 0.

    On the simulator's lattice (s = h/2) the moment is isotropic, M = c I, but the lattice quadrature of the
    under-resolved kernel makes c = 1.0131 (2D) and 1.0200 (3D), not 1 within 1e-3 (the continuous
    identity, integration by parts of int x (x) grad W dV). So: M = c I with c from an independent
    finite-difference sum (1e-5), |c - 1| <= 2.5 %, and on a lattice resolving the kernel (s = h/4) M = I within
    1e-3. This c is the factor by which every SPH difference operator on the rest lattice exceeds the exact
    value (curl of a rigid rotation: 2c Omega = 2.03 Omega in 2D, docs/methods.md).
    """
    k = kernel_normalisation(H, d)
    m, g, c_fd = _moments(2 * R, H, d)
    np.testing.assert_allclose(m, c_fd * np.eye(d), rtol=0, atol=1e-5)
    assert abs(c_fd - 1.0) <= 0.025
    assert c_fd == pytest.approx({2: 1.0131, 3: 1.0200}[d], abs=2e-4)
    # sum_j V0 gradW_ij = 0 by the lattice's point symmetry; float32 round-off relative to sum_j V0 |gradW_ij|
    scale = (2 * R) ** d * k / H * len(lattice(2 * R, H, d))
    np.testing.assert_allclose(g, 0.0, atol=1e-6 * scale)
    m4, g4, _ = _moments(H / 4, H, d)
    np.testing.assert_allclose(m4, np.eye(d), rtol=0, atol=1e-3)
    np.testing.assert_allclose(g4, 0.0, atol=1e-6 * scale * 2**d)
