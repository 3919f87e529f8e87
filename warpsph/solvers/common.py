"""Kernels every solver shares: the per-step SPH context, density, integration and run checks."""
from __future__ import annotations

import warp as wp

from ..sph import SPHContext, cubic_w, displacement, step_dt

wp.set_module_options({"enable_backward": False})  # forward simulation only: half the compile time


@wp.func
def density_sum(ctx: SPHContext, i: int) -> float:
    """rho_i = sum_j m_j W_ij (self included) + sum_b rho0 V_b W_ib over this step's pairs [kg/m^3]."""
    rho = ctx.mass * cubic_w(0.0, ctx.kp)
    n = ctx.fluid_offsets[i]
    n_end = ctx.fluid_offsets[i + 1]
    while n < n_end:
        rho += ctx.mass * ctx.fluid_w[n]
        n += 1
    n = ctx.boundary_offsets[i]
    n_end = ctx.boundary_offsets[i + 1]
    while n < n_end:
        rho += ctx.boundary_psi[ctx.boundary_indices[n]] * ctx.boundary_w[n]
        n += 1
    return rho


@wp.kernel
def density_kernel(first: int, ctx: SPHContext, density: wp.array(dtype=float)):
    """density[i] = `density_sum`."""
    i = first + wp.tid()
    density[i] = density_sum(ctx, i)


@wp.kernel
def gated_density_kernel(first: int, ctx: SPHContext, x: wp.array(dtype=wp.vec3), gate: wp.array(dtype=int), density: wp.array(dtype=float)):
    """After a small move of the fluid to x, keeping this step's pairs: W_ij of every listed fluid and
    boundary pair at x, rho_i (`density_sum`) from them and the lists' positions ctx.fluid_position <- x;
    nothing while gate[0] = 0 (a device-side condition, so a captured step decides without the host)."""
    if gate[0] == 0:
        return
    i = first + wp.tid()
    xi = x[i]
    n = ctx.fluid_offsets[i]
    n_end = ctx.fluid_offsets[i + 1]
    while n < n_end:
        ctx.fluid_w[n] = cubic_w(wp.length(displacement(xi, x[ctx.fluid_indices[n]], ctx.kp.period)), ctx.kp)
        n += 1
    n = ctx.boundary_offsets[i]
    n_end = ctx.boundary_offsets[i + 1]
    while n < n_end:
        ctx.boundary_w[n] = cubic_w(wp.length(displacement(xi, ctx.boundary_position[ctx.boundary_indices[n]], ctx.kp.period)), ctx.kp)
        n += 1
    density[i] = density_sum(ctx, i)
    ctx.fluid_position[i] = xi


@wp.kernel
def add_scaled_kernel(v: wp.array(dtype=wp.vec3), a: wp.array(dtype=wp.vec3), dt: wp.array(dtype=wp.float64)):
    """v <- v + dt a."""
    i = wp.tid()
    v[i] = v[i] + step_dt(dt) * a[i]


@wp.kernel
def advect_kernel(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), dt: wp.array(dtype=wp.float64), lo: wp.vec3, period: wp.vec3):
    """x <- x + dt v, wrapped into [lo, lo + period) on periodic axes."""
    i = wp.tid()
    p = x[i] + step_dt(dt) * v[i]
    for a in range(3):
        if period[a] > 0.0:
            p[a] = lo[a] + wp.mod(wp.mod(p[a] - lo[a], period[a]) + period[a], period[a])
    x[i] = p


@wp.kernel
def fill_gravity_kernel(a: wp.array(dtype=wp.vec3), g: wp.vec3):
    """a <- g: the shared acceleration array starts each step with gravity [m/s^2]."""
    a[wp.tid()] = g


@wp.kernel
def step_stats_kernel(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), lo: wp.vec3, hi: wp.vec3,
                      stats: wp.array(dtype=float)):
    """stats[0] = max |v| [m/s], stats[1] += non-finite particles, stats[2] += particles outside [lo, hi]."""
    i = wp.tid()
    s = wp.length(v[i])
    p = x[i]
    if not (wp.isfinite(s) and wp.isfinite(p[0]) and wp.isfinite(p[1]) and wp.isfinite(p[2])):
        wp.atomic_add(stats, 1, 1.0)
    else:
        wp.atomic_max(stats, 0, s)
        if p[0] < lo[0] or p[1] < lo[1] or p[2] < lo[2] or p[0] > hi[0] or p[1] > hi[1] or p[2] > hi[2]:
            wp.atomic_add(stats, 2, 1.0)


@wp.kernel
def density_error_kernel(density: wp.array(dtype=float), rest_density: float, stats: wp.array(dtype=float)):
    """stats[0] = max (rho - rho0)/rho0, stats[1] += (rho - rho0)/rho0 (compression only, as the solvers)."""
    i = wp.tid()
    e = wp.max(density[i] - rest_density, 0.0) / rest_density
    wp.atomic_max(stats, 0, e)
    wp.atomic_add(stats, 1, e)


@wp.kernel
def step_size_kernel(stats: wp.array(dtype=float), dt_limit: wp.array(dtype=wp.float64), cfl_spacing: wp.float64,
                     signal_speed: wp.float64, viscous_dt: wp.float64, dt_min: wp.float64, dt_max: wp.float64,
                     dt: wp.array(dtype=wp.float64)):
    """dt[0] = the CFL step cfl 2r / (max|v| + signal_speed) [s] (max|v| = stats[0]), at most the viscous
    limit, clamped to [dt_min, dt_max], then at most dt_limit[0]; a finite dt_limit longer than the step is
    split into equal steps (so a frame is reached without a last sliver of a step: a very short step makes
    the pressure solves, and the pressure written for the frame, scale like 1/dt). float64 throughout."""
    speed = wp.float64(stats[0]) + signal_speed
    step = dt_max
    if speed > wp.float64(0.0):
        step = cfl_spacing / speed
    step = wp.min(step, viscous_dt)
    step = wp.min(wp.max(step, dt_min), dt_max)
    limit = dt_limit[0]
    if limit <= step:
        step = limit
    elif wp.isfinite(limit):
        step = limit / wp.ceil(limit / step - wp.float64(1e-9))
    dt[0] = step


# The step report: what the host reads after a step, in one float64 array (`step_report_kernel`), by slot.
# `solves` (written by the solvers) holds the iterations and error of each solve, SOLVES_* slots: the
# density (or velocity) solve, the divergence solve, the position solve; the report copies it whole.
SOLVE_DENSITY_ITERATIONS, SOLVE_DENSITY_ERROR = 0, 1
SOLVE_DIVERGENCE_ITERATIONS, SOLVE_DIVERGENCE_ERROR = 2, 3
SOLVE_POSITION_ITERATIONS, SOLVE_POSITION_ERROR = 4, 5
SOLVES_SIZE = 6
REPORT_DT = 0  # this step's dt [s]
REPORT_MAX_SPEED = 1  # max |v| [m/s] (the stats `forces_phase` measured: after DFSPH's divergence solve)
REPORT_NONFINITE = 2  # particles with a non-finite position or velocity
REPORT_OUTSIDE = 3  # particles far outside the domain
REPORT_SOLVES = 4  # first of the SOLVES_SIZE copied `solves` slots: REPORT_SOLVES + SOLVE_*
REPORT_DENSITY_ITERATIONS = REPORT_SOLVES + SOLVE_DENSITY_ITERATIONS
REPORT_DENSITY_ERROR = REPORT_SOLVES + SOLVE_DENSITY_ERROR
REPORT_DIVERGENCE_ITERATIONS = REPORT_SOLVES + SOLVE_DIVERGENCE_ITERATIONS
REPORT_DIVERGENCE_ERROR = REPORT_SOLVES + SOLVE_DIVERGENCE_ERROR
REPORT_POSITION_ITERATIONS = REPORT_SOLVES + SOLVE_POSITION_ITERATIONS
REPORT_POSITION_ERROR = REPORT_SOLVES + SOLVE_POSITION_ERROR
REPORT_OVERFLOW = REPORT_SOLVES + SOLVES_SIZE  # 1 when a captured neighbour search overflowed its lists (the step was skipped)
REPORT_SIZE = REPORT_OVERFLOW + 1

_REPORT_DT = wp.constant(REPORT_DT)
_REPORT_OVERFLOW = wp.constant(REPORT_OVERFLOW)
_REPORT_MAX_SPEED = wp.constant(REPORT_MAX_SPEED)
_REPORT_SOLVES = wp.constant(REPORT_SOLVES)
_SOLVES_SIZE = wp.constant(SOLVES_SIZE)


@wp.kernel
def begin_step_kernel(ok: wp.array(dtype=int), report: wp.array(dtype=wp.float64)):
    """A captured step's first launch: ok = 1 and report[REPORT_OVERFLOW] = 0 until a neighbour
    search finds its lists too small."""
    ok[0] = 1
    report[_REPORT_OVERFLOW] = wp.float64(0.0)


@wp.kernel
def step_report_kernel(dt: wp.array(dtype=wp.float64), stats: wp.array(dtype=float), solves: wp.array(dtype=wp.float64),
                       report: wp.array(dtype=wp.float64)):
    """report <- dt (REPORT_DT), the stats max|v|, non-finite and far-out counts (REPORT_MAX_SPEED..
    REPORT_OUTSIDE, as `step_stats_kernel` orders them), then `solves` (REPORT_SOLVES + SOLVE_*)."""
    report[_REPORT_DT] = dt[0]
    for k in range(3):
        report[_REPORT_MAX_SPEED + k] = wp.float64(stats[k])
    for k in range(_SOLVES_SIZE):
        report[_REPORT_SOLVES + k] = solves[k]
