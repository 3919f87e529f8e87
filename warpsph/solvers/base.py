"""What every pressure solver shares: neighbour lists, the SPH context, forces, time step, checks."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from ..errors import SimulationError
from ..neighbors import NeighborList
from ..parallel import launch_particles
from ..sph import SPHContext
from .common import add_scaled_kernel, advect_kernel, density_kernel, fill_gravity_kernel, refresh_pairs_density_kernel, step_stats_kernel


@dataclass
class StepInfo:
    """What one step did: dt [s], solver iterations, mean density error after the solve (fraction)."""

    dt: float
    pressure_iterations: int = 0
    divergence_iterations: int = 0
    density_error: float = 0.0


class SolverBase:
    """Shared machinery; subclasses implement `step`.

    The step reads one fluid->fluid and one fluid->boundary CSR list, built by `update_neighbors`.
    Non-pressure forces are plug-ins (objects with `apply(solver, state, accel, dt)`) that add into one
    shared acceleration array that starts with gravity.
    """

    name = "base"
    PARAMETERS = ()

    def __init__(self, model, state, *, options: dict, forces, config, timers, shifting=None):
        self.model = model
        self.shifting = shifting  # a `shifting.ParticleShifting` or None
        self.max_speed = 0.0  # largest fluid speed of the current step [m/s] (forces_phase)
        self.options = dict(options)
        self.forces = list(forces)
        self.config = config
        self.timers = timers
        dev = model.device
        common = dict(h=model.support_radius, lo=model.domain_lo, hi=model.domain_hi, period=model.period,
                      device=dev, dimension=model.dimension, kernel=model.kernel)
        self.fluid_neighbors = NeighborList(exclude_self=True, **common)
        self.boundary_neighbors = NeighborList(exclude_self=False, **common)
        self._boundary_grid_built = False
        n = model.fluid_count
        self.accel = wp.zeros(n, dtype=wp.vec3, device=dev)
        self.stats = wp.zeros(3, dtype=float, device=dev)
        self.ctx = None
        # particles may leave the domain by this much before the run is stopped as a blow-up
        ext = np.asarray(model.domain_hi) - np.asarray(model.domain_lo)
        margin = 10.0 * ext + 2.0 * model.support_radius  # spray may fly; a blow-up goes far or NaN
        if model.dimension == 2:
            margin[2] = 1e-3
        self.check_lo = wp.vec3(*(np.asarray(model.domain_lo) - margin))
        self.check_hi = wp.vec3(*(np.asarray(model.domain_hi) + margin))
        self.dt = config.dt_max * 0.1

    # --- shared passes -------------------------------------------------------------------------
    def update_neighbors(self, state) -> None:
        """Build this step's CSR lists and the SPH context every pass reads."""
        m = self.model
        self.fluid_neighbors.build(state.position, state.position)
        if not self._boundary_grid_built and not m.moving:
            self.boundary_neighbors.mark_reachable_cells(m.boundary_position)  # static walls only
        self.boundary_neighbors.build(state.position, m.boundary_position, rebuild_grid=m.moving or not self._boundary_grid_built)
        self._boundary_grid_built = True
        fields = {"kp": m.kernel, "mass": m.particle_mass, "rest_density": m.rest_density, "dimension": m.dimension,
                  "boundary_position": m.boundary_position, "boundary_velocity": m.boundary_velocity,
                  "boundary_motion_velocity": m.boundary_motion_velocity, "boundary_psi": m.boundary_psi,
                  "boundary_noslip": m.boundary_noslip, "boundary_angular_velocity": m.boundary_angular_velocity}
        for prefix, nl in (("fluid", self.fluid_neighbors), ("boundary", self.boundary_neighbors)):
            fields.update({f"{prefix}_offsets": nl.offsets, f"{prefix}_indices": nl.indices, f"{prefix}_x": nl.pair_x,
                           f"{prefix}_grad": nl.pair_grad, f"{prefix}_w": nl.pair_w})
        if self.ctx is None:
            self.ctx = SPHContext()
        for name, value in fields.items():  # persistent: arrays re-set when reallocated (kp every step: Warp copies structs)
            if getattr(self.ctx, name) is not value:
                setattr(self.ctx, name, value)

    def refresh_pairs(self, state) -> None:
        """After a small move of the fluid (a particle-shifting pass): this step's pairs' x_ij, gradW_ij,
        W_ij and the density at the current positions, keeping the pairs: valid for moves small against h
        (a pair that comes within h is missed until the next neighbour search; its W is ~0)."""
        launch_particles(refresh_pairs_density_kernel, self.model.fluid_count, [self.ctx, state.position], [state.density],
                         device=self.model.device)

    def compute_density(self, state) -> None:
        launch_particles(density_kernel, self.model.fluid_count, [self.ctx, state.position], [state.density], device=self.model.device)

    def non_pressure_accelerations(self, state, dt: float) -> wp.array:
        """accel <- gravity + every force plug-in's contribution [m/s^2]; returns the shared array."""
        wp.launch(fill_gravity_kernel, dim=self.model.fluid_count, inputs=[self.accel, wp.vec3(*self.model.gravity)], device=self.model.device)
        for force in self.forces:
            force.apply(self, state, self.accel, dt)
        return self.accel

    def add_scaled(self, v: wp.array, a: wp.array, dt: float) -> None:
        wp.launch(add_scaled_kernel, dim=v.shape[0], inputs=[v, a, float(dt)], device=self.model.device)

    def advect(self, state, dt: float) -> None:
        """x += dt v (wrapped on periodic axes), after particle shifting when it is on."""
        if self.shifting is not None:
            self.shifting.apply(self, state, dt, self.max_speed)
        wp.launch(advect_kernel, dim=self.model.fluid_count, inputs=[state.position, state.velocity, float(dt), wp.vec3(*self.model.domain_lo), wp.vec3(*self.model.period)], device=self.model.device)

    def velocity_stats(self, state) -> tuple[float, int, int]:
        """(max |v| [m/s], non-finite particles, particles far outside the domain): one small read-back."""
        self.stats.zero_()
        wp.launch(step_stats_kernel, dim=self.model.fluid_count, inputs=[state.position, state.velocity, self.check_lo, self.check_hi], outputs=[self.stats], device=self.model.device)
        s = self.stats.numpy()
        return float(s[0]), int(s[1]), int(s[2])

    def time_step(self, max_speed: float, *, dt_limit: float = math.inf, signal_speed: float = 0.0) -> float:
        """CFL step dt = cfl 2r / (max|v| + c) clamped to [dt_min, dt_max], the viscous limit and dt_limit."""
        cfg, m = self.config, self.model
        speed = max_speed + signal_speed
        dt = cfg.dt_max if speed <= 0.0 else cfg.cfl * m.spacing / speed
        nu = self.viscous_nu()
        if nu > 0.0:
            dt = min(dt, 0.06 * m.spacing**2 / nu)  # explicit viscosity next to no-slip walls: measured stable
        dt = min(max(dt, cfg.dt_min), cfg.dt_max)
        if dt_limit <= dt:
            return dt_limit
        if math.isfinite(dt_limit):
            # land on the frame time in equal steps instead of a last sliver of a step: a very short
            # step makes the pressure solves (and the pressure written for the frame) scale like 1/dt
            dt = dt_limit / math.ceil(dt_limit / dt - 1e-9)
        return dt

    def viscous_nu(self) -> float:
        """Largest kinematic viscosity-like coefficient of the force plug-ins [m^2/s] (explicit limit)."""
        return max([getattr(f, "explicit_nu", 0.0) for f in self.forces] + [0.0])

    def check(self, bad: int, outside: int) -> None:
        check_blow_up(bad, outside)

    def forces_phase(self, state, dt_limit: float, *, signal_speed: float = 0.0) -> tuple[float, wp.array]:
        """Blow-up checks, this step's dt (CFL on max|v| + signal_speed) and the non-pressure accelerations."""
        with self.timers.phase("forces"):
            vmax, bad, outside = self.velocity_stats(state)
            self.check(bad, outside)
            self.max_speed = vmax
            self.dt = dt = self.time_step(vmax, dt_limit=dt_limit, signal_speed=signal_speed)
            return dt, self.non_pressure_accelerations(state, dt)

    def step(self, state, *, dt_limit: float = math.inf) -> StepInfo:
        """Advance `state` by one adaptive step no longer than dt_limit [s]."""
        raise NotImplementedError


def check_blow_up(bad: int, outside: int) -> None:
    """Raise SimulationError when particles went non-finite or far outside the domain."""
    if bad:
        raise SimulationError(f"{bad} particle(s) have non-finite position or velocity (NaN/inf); try a smaller dt_max or cfl")
    if outside:
        raise SimulationError(f"{outside} particle(s) left the domain by more than ten times its size; the run blew up (try a smaller dt_max or cfl)")
