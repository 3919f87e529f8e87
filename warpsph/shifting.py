"""Particle shifting: nudge the particles towards a uniform arrangement every step.

SPH operators with the h = 4r cubic spline (about 12 neighbours in 2D) are accurate on a regular
arrangement and degrade on a disordered one, and a shear flow disorders the particles continuously.
Shifting (Xu, Stansby & Laurence 2009; Lind et al. 2012; the transport velocity of Adami, Hu & Adams
2013 does the same through a background pressure) moves every particle down the gradient of its
density sum, with the velocity-scaled coefficient of Skillen et al. (2013):

    dx_i = -A h |v|_max dt grad C_i,   grad C_i = (sum_j m_j gradW_ij + sum_b psi_b gradW_ib) / rho0   [1/m],

C_i = rho_i / rho0 (grad C_i is zero on a uniform lattice and points to where particles crowd), A the
scene's `fluid.shifting` (0..6), |v|_max the step's largest fluid speed, dt the step [s]. Scaling with
|v|_max dt makes the shift per unit time independent of the step size, and a fluid at rest is not
shifted. Each pass is clamped to |dx_i| <= 0.1 (2r) / passes.

Stability: the shift is an explicit diffusion of C. Linearised about the h = 4r lattice, a pass of
strength s = A h |v|_max dt [m^2] multiplies a position mode by 1 - s lambda with lambda_max h^2 = 16.0
(2D) / 17.0 (3D), so s / h^2 <= MAX_STEP_FACTOR = 0.06 relaxes every mode without overshoot. A step that
asks for more shifts in several passes (at most MAX_PASSES), each at the pair data and density of the
positions the previous pass left (pairs kept: a step moves a particle by at most 0.05 h, so a pair
brought within h ends beyond 0.9 h, where W <= 0.002 W(0)).

Velocity carried to the new place to first order: v_i <- v_i + G_i dx_i with G_i the
kernel-gradient-corrected velocity gradient, so a linear flow is unchanged away from walls. Walls
enter G_i at the viscosity's wall velocities (2 v_wall - v~_b on no-slip walls, Adami et al. 2012;
v~_b on free-slip ones). The carry is not bounded by the neighbours' velocity range: such a bound
clipped 3..13 % of the particles every step in the Re = 100 cavity and doubled its profile error. At
low viscosity a strong shift can pump the first row under a sliding lid past the lid speed (the
Re = 1000 cavity needs A <= 0.7 at dt = 5 ms; tests/test_shifting.py). Mass, and with it the density
sum, moves with the particle.

Free surfaces: particles with rho_i < `surface_threshold` rho0 (0.95: about the first two rows under a
free surface) are not shifted, so nothing is pushed out of the fluid; near a free surface the
arrangement stays as the pressure solve leaves it.

Compressions: a particle with rho_i > `compression_threshold` rho0 (1.05 in a simulation) is left to the
pressure solve of the same step, which already removes that compression; shifting it as well removes it
twice (a start-up lattice that does not fit its container overshot to +38 % without the threshold,
+10 % with it; tests/test_shipped_scenes.py).
"""
from __future__ import annotations

import warp as wp

from .boundary.wall_velocity import WallVelocities
from .parallel import launch_particles, loop_while, once
from .sph import SPHContext, as_dt_array, corrected_velocity_gradient, cubic_grad, fluid_offset, wall_offset

wp.set_module_options({"enable_backward": False})

MAX_STEP_FACTOR = 0.06  # cap on A |v|_max dt / h per pass: the explicit relaxation of C is stable below it (module docstring)
MAX_PASSES = 8  # passes per step at most; beyond MAX_PASSES x MAX_STEP_FACTOR the shift per step is capped


@wp.kernel
def shift_kernel(first: int, ctx: SPHContext, v: wp.array(dtype=wp.vec3), density: wp.array(dtype=float), wall_velocity: wp.array(dtype=wp.vec3),
                 plan: wp.array(dtype=wp.float64), surface_threshold: float, compression_threshold: float, shift: wp.array(dtype=wp.vec3),
                 shifted_velocity: wp.array(dtype=wp.vec3)):
    """shift[i] = dx_i = -strength grad C_i [m], |dx_i| <= max_shift (strength = plan[1] = A h |v|_max dt / passes [m^2],
    max_shift = plan[2] [m], `shift_plan_kernel`) and shifted_velocity[i] = v_i + G_i dx_i [m/s]."""
    i = first + wp.tid()
    strength = float(plan[1])
    max_shift = float(plan[2])
    xi = ctx.fluid_position[i]
    grad_rho = wp.vec3(0.0)
    n = ctx.fluid_offsets[i]
    n_end = ctx.fluid_offsets[i + 1]
    while n < n_end:
        grad_rho += ctx.mass * cubic_grad(fluid_offset(ctx, xi, ctx.fluid_indices[n]), ctx.kp)
        n += 1
    n = ctx.boundary_offsets[i]
    n_end = ctx.boundary_offsets[i + 1]
    while n < n_end:
        b = ctx.boundary_indices[n]
        grad_rho += ctx.boundary_psi[b] * cubic_grad(wall_offset(ctx, xi, b), ctx.kp)
        n += 1
    dx = wp.vec3(0.0)
    if density[i] >= surface_threshold * ctx.rest_density and density[i] <= compression_threshold * ctx.rest_density:
        dx = -(strength / ctx.rest_density) * grad_rho
        length = wp.length(dx)
        if length > max_shift:
            dx = dx * (max_shift / length)
    shift[i] = dx
    shifted_velocity[i] = v[i] + corrected_velocity_gradient(ctx, i, v, density, wall_velocity) * dx


@wp.kernel
def apply_shift_kernel(shift: wp.array(dtype=wp.vec3), shifted_velocity: wp.array(dtype=wp.vec3),
                       x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3)):
    """x_i += dx_i; v_i <- the velocity carried to the shifted position."""
    i = wp.tid()
    x[i] = x[i] + shift[i]
    v[i] = shifted_velocity[i]


@wp.kernel
def shift_plan_kernel(speed: wp.array(dtype=float), speed_given: wp.float64, dt: wp.array(dtype=wp.float64), strength: wp.float64, h: wp.float64,
                      cap: wp.float64, max_passes: int, max_step_shift: wp.float64, plan: wp.array(dtype=wp.float64),
                      passes_done: wp.array(dtype=int), more: wp.array(dtype=int)):
    """The step's shift A h |v|_max dt [m^2] (|v|_max = speed[0], or speed_given when >= 0; dt = dt[0]) split into the fewest passes of
    at most cap = MAX_STEP_FACTOR h^2 (at most max_passes; beyond, the shift per step is capped):
    plan = (passes, factor per pass [m^2], |dx| clamp per pass = max_step_shift / passes [m]);
    passes_done = 0 and more = (passes > 0), the loop condition of `ParticleShifting.apply`."""
    vmax = speed_given
    if vmax < wp.float64(0.0):
        vmax = wp.float64(speed[0])
    total = strength * h * vmax * dt[0]
    passes = int(0)
    factor = wp.float64(0.0)
    if total > wp.float64(0.0):  # (min before the int: a huge speed must not overflow it)
        passes = wp.max(1, int(wp.ceil(wp.min(total / cap - wp.float64(1e-9), wp.float64(max_passes)))))
        factor = wp.min(total / wp.float64(passes), cap)
    plan[0] = wp.float64(passes)
    plan[1] = factor
    plan[2] = max_step_shift / wp.float64(wp.max(passes, 1))
    passes_done[0] = 0
    more[0] = 0
    if passes > 0:
        more[0] = 1


@wp.kernel
def next_pass_kernel(plan: wp.array(dtype=wp.float64), passes_done: wp.array(dtype=int), more: wp.array(dtype=int)):
    """passes_done += 1; more = passes_done < plan[0]."""
    done = passes_done[0] + 1
    passes_done[0] = done
    more[0] = 0
    if wp.float64(done) < plan[0]:
        more[0] = 1


class ParticleShifting:
    """Per-step particle shifting with strength A (module docstring); `apply` reads this step's pair
    data, so the solver calls it after its pressure solve and before advection."""

    def __init__(self, strength: float, *, surface_threshold: float = 0.95, compression_threshold: float = float("inf")):
        self.strength = float(strength)
        self.surface_threshold = float(surface_threshold)
        self.compression_threshold = float(compression_threshold)
        self._shift = self._velocity = self.plan = None
        self._walls = WallVelocities()

    def apply(self, view, state, dt: float | None = None, max_speed: float | None = None) -> None:
        """Shift for this step: dt [s] and the largest fluid speed max_speed [m/s] are the view's device
        values (`dt_array`, `stats[0]`) unless given. The pass count is decided on the device and the
        passes loop through `wp.capture_while`, so a captured step needs no host read. view: the step's
        `forces.base.StepView` (model, ctx, dt_array, stats, refresh_pairs), not the solver."""
        m = view.model
        dev = m.device
        if self._shift is None or self._shift.shape[0] != m.fluid_count:
            self._shift = wp.zeros(m.fluid_count, dtype=wp.vec3, device=dev)
            self._velocity = wp.zeros(m.fluid_count, dtype=wp.vec3, device=dev)
            self.plan = wp.zeros(3, dtype=wp.float64, device=dev)
            self._passes_done = wp.zeros(1, dtype=int, device=dev)
            self._more = wp.zeros(1, dtype=int, device=dev)
        self._walls.reserve(m)  # outside the pass loop: a loop body captured on CUDA may not allocate
        dt_array = view.dt_array if dt is None else as_dt_array(dt, dev)
        h = m.support_radius
        once(wp.launch, shift_plan_kernel, dim=1, inputs=[view.stats, -1.0 if max_speed is None else float(max_speed), dt_array, self.strength, h, MAX_STEP_FACTOR * h * h, MAX_PASSES, 0.1 * m.spacing],
                  outputs=[self.plan, self._passes_done, self._more], device=dev)

        def one_pass():
            # 2 v_wall - v~_b on no-slip walls, v~_b on free-slip ones, from this step's corrected velocity
            walls = self._walls.compute(view, state, free_slip_mirror=True)
            launch_particles(shift_kernel, m.fluid_count,
                             [view.ctx, state.velocity, state.density, walls, self.plan, self.surface_threshold, self.compression_threshold],
                             [self._shift, self._velocity], device=dev)
            once(wp.launch, apply_shift_kernel, dim=m.fluid_count, inputs=[self._shift, self._velocity],
                      outputs=[state.position, state.velocity], device=dev)
            once(wp.launch, next_pass_kernel, dim=1, inputs=[self.plan], outputs=[self._passes_done, self._more], device=dev)
            view.refresh_pairs(state, gate=self._more)  # pair data and density at the shifted positions, for the next pass

        loop_while(self._more, one_pass)

    def last_plan(self) -> tuple[int, float]:
        """(passes, factor per pass [m^2]) of the last `apply` ((0, 0.0) before the first; a host read, for
        tests and diagnostics)."""
        if self.plan is None:
            return 0, 0.0
        plan = self.plan.numpy()
        return int(plan[0]), float(plan[1])
