"""Weakly compressible SPH (Becker & Teschner 2007): Tait equation of state, symmetric pressure force."""
from __future__ import annotations

import math

import numpy as np
import warp as wp

from ..parallel import launch_particles, once
from ..params import Param
from ..sph import SPHContext
from .base import SolverBase

wp.set_module_options({"enable_backward": False})  # forward simulation only: half the compile time

PARAMETERS = (
    Param("speed_of_sound", "float", 0.0, 0.0, 1e4, "m/s", "numerical speed of sound; 0 = 10 x the largest free-fall speed sqrt(2 |g| H) over the domain height H (at least 10 x the largest initial or wall speed)"),
    Param("exponent", "float", 7.0, 1.0, 15.0, "1", "Tait exponent gamma"),
    Param("clamp_negative_pressure", "bool", True, doc="clamp negative pressure to 0 (free surfaces)"),
)


@wp.kernel
def tait_pressure_kernel(density: wp.array(dtype=float), rest_density: float, stiffness: float, exponent: float,
                         clamp: int, pressure: wp.array(dtype=float)):
    """p = B ((rho/rho0)^gamma - 1), B = rho0 c^2 / gamma [Pa]."""
    i = wp.tid()
    p = stiffness * (wp.pow(density[i] / rest_density, exponent) - 1.0)
    if clamp != 0:
        p = wp.max(p, 0.0)
    pressure[i] = p


@wp.kernel
def pressure_accel_kernel(first: int, ctx: SPHContext, x: wp.array(dtype=wp.vec3), density: wp.array(dtype=float), pressure: wp.array(dtype=float),
                          accel: wp.array(dtype=wp.vec3)):
    """a_i -= sum_j m_j (p_i/rho_i^2 + p_j/rho_j^2) gradW_ij + sum_b psi_b (p_i/rho_i^2) gradW_ib (mirrored pressure)."""
    i = first + wp.tid()
    pi = pressure[i] / (density[i] * density[i])
    a = wp.vec3(0.0)
    n = ctx.fluid_offsets[i]
    n_end = ctx.fluid_offsets[i + 1]
    while n < n_end:
        j = ctx.fluid_indices[n]
        pj = pressure[j] / (density[j] * density[j])
        a -= (ctx.mass * (pi + pj)) * ctx.fluid_grad[n]
        n += 1
    n = ctx.boundary_offsets[i]
    n_end = ctx.boundary_offsets[i + 1]
    while n < n_end:
        b = ctx.boundary_indices[n]
        a -= (ctx.boundary_psi[b] * pi) * ctx.boundary_grad[n]
        n += 1
    accel[i] = accel[i] + a


class SolverWCSPH(SolverBase):
    """WCSPH: density, Tait pressure, all accelerations, symplectic Euler (v then x)."""

    name = "wcsph"
    PARAMETERS = PARAMETERS

    def __init__(self, model, state, **kwargs):
        super().__init__(model, state, **kwargs)
        opt = self.options
        c = float(opt["speed_of_sound"])
        if c <= 0.0:
            height = float(model.domain_hi[1] - model.domain_lo[1]) if model.dimension >= 2 else 1.0
            g = float(np.linalg.norm(model.gravity))
            initial = float(np.max(np.linalg.norm(state.velocity.numpy(), axis=1))) if model.fluid_count else 0.0
            walls = float(np.max(np.linalg.norm(model.boundary_velocity.numpy(), axis=1))) if model.boundary_count else 0.0
            c = 10.0 * max(math.sqrt(2.0 * g * height), initial, walls, 0.1)
        self.speed_of_sound = c
        self.stiffness = model.rest_density * c * c / float(opt["exponent"])

    def advance(self, state) -> None:
        m, opt, t = self.model, self.options, self.timers
        n, dev = m.fluid_count, m.device
        with t.phase("pressure"):
            self.compute_density(state)
            once(wp.launch, tait_pressure_kernel, dim=n, inputs=[state.density, m.rest_density, self.stiffness, float(opt["exponent"]),
                                                           int(opt["clamp_negative_pressure"])], outputs=[state.pressure], device=dev)
        accel = self.forces_phase(state, signal_speed=self.speed_of_sound)
        with t.phase("pressure"):
            launch_particles(pressure_accel_kernel, n, [self.ctx, state.position, state.density, state.pressure], [accel], device=dev)
        with t.phase("integrate"):
            self.add_scaled(state.velocity, accel)
            self.advect(state)
        self.write_report()
