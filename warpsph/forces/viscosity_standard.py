"""The "standard" viscosity operator (forces/viscosity.py, `VISCOSITY_METHODS`): the symmetric-pair
Laplacian 2 (d + 2) nu sum_j V_ij (v_ij . x_ij) / (|x_ij|^2 + 0.01 h^2) gradW_ij with XSPH, one pass;
pairwise momentum conserving (docs/methods.md)."""
from __future__ import annotations

import warp as wp

from ..parallel import launch_particles
from ..sph import SPHContext, cubic_grad, fluid_offset, wall_offset

wp.set_module_options({"enable_backward": False})  # forward simulation only: half the compile time


@wp.func
def pair_volume(mass: float, rho_i: float, rho_j: float) -> float:
    """V_ij = 2 m / (rho_i + rho_j) [m^d]: a volume symmetric in i and j (V_j on a uniform density)."""
    return 2.0 * mass / (rho_i + rho_j)



@wp.kernel
def viscosity_xsph_kernel(first: int, ctx: SPHContext, x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), density: wp.array(dtype=float),
                          wall_velocity: wp.array(dtype=wp.vec3), nu: float, xsph: wp.float64, dt: wp.array(dtype=wp.float64),
                          accel: wp.array(dtype=wp.vec3)):
    """a_i += 2 (d + 2) nu sum_j V_ij (v_ij . x_ij) / (|x_ij|^2 + 0.01 h^2) gradW_ij   (walls at their velocity)
    a_i += (c / dt) sum_j V_ij (v_j - v_i) W_ij                                           (XSPH as a rate)
    with the pair volume V_ij = 2 m / (rho_i + rho_j), the same for i -> j and j -> i: every pair's two
    accelerations are equal and opposite, so linear momentum is conserved to round-off."""
    i = first + wp.tid()
    rho_i = density[i]
    xsph_rate = float(xsph / dt[0])
    vi = v[i]
    xi = ctx.fluid_position[i]
    eps = 0.01 * ctx.kp.h * ctx.kp.h
    visc = 2.0 * float(ctx.dimension + 2) * nu
    a = wp.vec3(0.0)
    n = ctx.fluid_offsets[i]
    n_end = ctx.fluid_offsets[i + 1]
    while n < n_end:
        j = ctx.fluid_indices[n]
        xij = fluid_offset(ctx, xi, j)
        vij = vi - v[j]
        vol = pair_volume(ctx.mass, rho_i, density[j])
        r2 = wp.dot(xij, xij)
        a += (visc * vol * wp.dot(vij, xij) / (r2 + eps)) * cubic_grad(xij, ctx.kp)
        a -= (xsph_rate * vol * ctx.fluid_w[n]) * vij
        n += 1
    if visc > 0.0:
        n = ctx.boundary_offsets[i]
        n_end = ctx.boundary_offsets[i + 1]
        while n < n_end:
            b = ctx.boundary_indices[n]
            xib = wall_offset(ctx, xi, b)
            vib = vi - wall_velocity[b]
            vol = ctx.boundary_psi[b] / ctx.rest_density
            a += (visc * ctx.boundary_noslip[b] * vol * wp.dot(vib, xib) / (wp.dot(xib, xib) + eps)) * cubic_grad(xib, ctx.kp)
            n += 1
    accel[i] = accel[i] + a



class ViscosityStandard:
    """One viscosity method: `apply(view, state, accel, dt, nu=, xsph=, walls=)` adds viscosity and XSPH."""

    name = "standard"
    free_slip_mirror = False  # free-slip wall particles are left out

    def apply(self, view, state, accel, dt, *, nu: float, xsph: float, walls) -> None:
        m = view.model
        launch_particles(viscosity_xsph_kernel, m.fluid_count,
                         [view.ctx, state.position, state.velocity, state.density, walls, nu, xsph, dt],
                         [accel], device=m.device)
