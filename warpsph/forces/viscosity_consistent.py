"""The "consistent" viscosity operator (forces/viscosity.py, `VISCOSITY_METHODS`): a kernel-gradient-
corrected Laplacian with XSPH, two passes (the corrected velocity gradient, then the Laplacian)."""
from __future__ import annotations

import warp as wp

from ..parallel import launch_particles
from ..sph import SPHContext, corrected_velocity_gradient, cubic_grad, fluid_offset, wall_offset
from .viscosity_standard import pair_volume

wp.set_module_options({"enable_backward": False})  # forward simulation only: half the compile time


@wp.kernel
def velocity_gradient_kernel(first: int, ctx: SPHContext, v: wp.array(dtype=wp.vec3), density: wp.array(dtype=float),
                             wall_velocity: wp.array(dtype=wp.vec3), grad_v: wp.array(dtype=wp.mat33)):
    """grad_v[i] = the corrected velocity gradient G_i [1/s] (`sph.corrected_velocity_gradient`)."""
    i = first + wp.tid()
    grad_v[i] = corrected_velocity_gradient(ctx, i, v, density, wall_velocity)


@wp.func
def laplacian_weight(xij: wp.vec3, grad: wp.vec3, volume: float, eps: float) -> float:
    """w_ij = -2 V_j (x_ij . gradW_ij) / (|x_ij|^2 + eps) >= 0 [1/m^2]: the pair weight of the
    consistent Laplacian (and of Morris' form)."""
    return -2.0 * volume * wp.dot(xij, grad) / (wp.dot(xij, xij) + eps)


@wp.kernel
def consistent_viscosity_xsph_kernel(first: int, ctx: SPHContext, v: wp.array(dtype=wp.vec3), density: wp.array(dtype=float),
                                     wall_velocity: wp.array(dtype=wp.vec3), grad_v: wp.array(dtype=wp.mat33), nu: float,
                                     xsph: wp.float64, dt: wp.array(dtype=wp.float64), accel: wp.array(dtype=wp.vec3)):
    """a_i += nu (2 d / sum_j w_ij |x_ij|^2) sum_j w_ij (v_j - v_i - G_i x_ji)   (`laplacian_weight`;
    walls at their viscous velocity)
    a_i += (c / dt) sum_j V_ij (v_j - v_i) W_ij                                 (XSPH as a rate, fluid only;
    V_ij = 2 m / (rho_i + rho_j) as in the standard operator, so XSPH conserves momentum here too)."""
    i = first + wp.tid()
    xsph_rate = float(xsph / dt[0])
    vi = v[i]
    xi = ctx.fluid_position[i]
    gi = grad_v[i]
    eps = 0.01 * ctx.kp.h * ctx.kp.h
    lap = wp.vec3(0.0)
    moment = float(0.0)
    a = wp.vec3(0.0)
    n = ctx.fluid_offsets[i]
    n_end = ctx.fluid_offsets[i + 1]
    while n < n_end:
        j = ctx.fluid_indices[n]
        xij = fluid_offset(ctx, xi, j)
        vol = ctx.mass / density[j]
        w = laplacian_weight(xij, cubic_grad(xij, ctx.kp), vol, eps)
        lap += w * (v[j] - vi + gi * xij)
        moment += w * wp.dot(xij, xij)
        a += (xsph_rate * pair_volume(ctx.mass, density[i], density[j]) * ctx.fluid_w[n]) * (v[j] - vi)
        n += 1
    if nu > 0.0:
        n = ctx.boundary_offsets[i]
        n_end = ctx.boundary_offsets[i + 1]
        while n < n_end:
            b = ctx.boundary_indices[n]
            xib = wall_offset(ctx, xi, b)
            w = laplacian_weight(xib, cubic_grad(xib, ctx.kp), ctx.boundary_psi[b] / ctx.rest_density, eps)
            lap += w * (wall_velocity[b] - vi + gi * xib)
            moment += w * wp.dot(xib, xib)
            n += 1
        if moment > 0.0:
            a += (nu * 2.0 * float(ctx.dimension) / moment) * lap
    accel[i] = accel[i] + a



class ViscosityConsistent:
    """One viscosity method: `apply(view, state, accel, dt, nu=, xsph=, walls=)` adds viscosity and XSPH;
    owns the velocity-gradient buffer (allocated at the first, eager, step)."""

    name = "consistent"
    free_slip_mirror = True  # free-slip wall particles enter with the interpolated fluid velocity

    def __init__(self):
        self._grad_v = None

    def apply(self, view, state, accel, dt, *, nu: float, xsph: float, walls) -> None:
        m = view.model
        if self._grad_v is None or self._grad_v.shape[0] != m.fluid_count:
            self._grad_v = wp.zeros(m.fluid_count, dtype=wp.mat33, device=m.device)
        launch_particles(velocity_gradient_kernel, m.fluid_count, [view.ctx, state.velocity, state.density, walls],
                         [self._grad_v], device=m.device)
        launch_particles(consistent_viscosity_xsph_kernel, m.fluid_count,
                         [view.ctx, state.velocity, state.density, walls, self._grad_v, nu, xsph, dt],
                         [accel], device=m.device)
