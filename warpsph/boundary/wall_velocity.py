"""Adami no-slip wall velocities (Adami, Hu & Adams 2012): a wall particle b enters the viscous sum
with 2 v_wall - v~_b, where v~_b = sum_i v_i W_ib / sum_i W_ib is the fluid velocity Shepard-interpolated
at b, so the velocity equals v_wall on the wall surface itself; free-slip wall particles (where the
operator asks for it) with v~_b. Shared by the viscosity operators (`forces/viscosity.py`) and particle
shifting (`shifting.py`)."""
from __future__ import annotations

import warp as wp

from ..parallel import once
from ..sph import SPHContext

wp.set_module_options({"enable_backward": False})  # forward simulation only: half the compile time


@wp.kernel
def scatter_fluid_velocity_kernel(ctx: SPHContext, v: wp.array(dtype=wp.vec3), weighted: wp.array(dtype=wp.vec3),
                                  weight: wp.array(dtype=float)):
    """weighted_b += v_i W_ib, weight_b += W_ib over every fluid-boundary pair (from the fluid side)."""
    i = wp.tid()
    vi = v[i]
    n = ctx.boundary_offsets[i]
    n_end = ctx.boundary_offsets[i + 1]
    while n < n_end:
        b = ctx.boundary_indices[n]
        w = ctx.boundary_w[n]
        wp.atomic_add(weighted, b, w * vi)
        wp.atomic_add(weight, b, w)
        n += 1


@wp.kernel
def wall_velocity_kernel(ctx: SPHContext, weighted: wp.array(dtype=wp.vec3), weight: wp.array(dtype=float),
                         free_slip_mirror: int, wall_velocity: wp.array(dtype=wp.vec3)):
    """Viscous velocity of wall particle b with fluid nearby: 2 v_wall - v~_b on no-slip walls, v~_b on
    free-slip walls when free_slip_mirror != 0; v_wall otherwise."""
    b = wp.tid()
    vw = ctx.boundary_velocity[b]
    out = vw
    if weight[b] > 0.0:
        if ctx.boundary_noslip[b] > 0.0:
            out = 2.0 * vw - weighted[b] / weight[b]
        elif free_slip_mirror != 0:
            out = weighted[b] / weight[b]
    wall_velocity[b] = out


class WallVelocities:
    """Viscous wall velocities [m/s], one per boundary particle (`wall_velocity_kernel`), from the fluid
    velocity Shepard-interpolated at the wall particles over this step's fluid->boundary pairs; owns
    its buffers (shared by the viscosity and particle shifting)."""

    def __init__(self):
        self._weighted = self._weight = self._velocity = None

    def reserve(self, model) -> None:
        """Allocate the buffers (before a captured step: a CUDA graph's loop body may not allocate)."""
        size = max(model.boundary_count, 1)
        if self._weighted is None or self._weighted.shape[0] != size:
            self._weighted = wp.zeros(size, dtype=wp.vec3, device=model.device)
            self._weight = wp.zeros(size, dtype=float, device=model.device)
            self._velocity = wp.zeros(size, dtype=wp.vec3, device=model.device)

    def compute(self, view, state, *, free_slip_mirror: bool) -> wp.array:
        m = view.model
        self.reserve(m)
        if m.boundary_count:
            once(self._weighted.zero_)
            once(self._weight.zero_)
            once(wp.launch, scatter_fluid_velocity_kernel, dim=m.fluid_count, inputs=[view.ctx, state.velocity],
                      outputs=[self._weighted, self._weight], device=m.device)
            once(wp.launch, wall_velocity_kernel, dim=m.boundary_count, inputs=[view.ctx, self._weighted, self._weight, int(free_slip_mirror)],
                      outputs=[self._velocity], device=m.device)
        return self._velocity
