"""Divergence-free SPH (Bender & Koschier 2015/2017): divergence and constant-density Jacobi solves.

Stiffness kappa_i plays the role of p_i / rho_i^2 [m^5/(kg s^2)]: a solve iteration sets
kappa_i = residual_i * factor_i / dt^k and corrects v_i -= dt (sum_j m_j (kappa_i + kappa_j) g_ij
+ sum_b psi_b kappa_i g_ib), where factor_i = 1 / (|sum_j m_j g_ij + sum_b psi_b g_ib|^2
+ sum_j |m_j g_ij|^2) is the DFSPH factor (boundary particles included).

The base solver (docs/methods.md, "Base solver") changes two things against the published method:
- g_ij = (L_i + L_j) / 2 gradW_ij, g_ib = L_i gradW_ib with the kernel-gradient correction L_i
  (`sph.gradient_correction`), so the divergence the solves remove is exact for linear velocity fields
  on any particle set. Plain gradW_ij misreads the divergence-free strain of a vortex on the strained
  particle arrangement it makes as compression, and the solves then destroy the flow (a Taylor-Green
  vortex lost 83 % of its energy in 0.1 s). The same matrix for i -> j and j -> i keeps g_ji = -g_ij:
  pair forces stay equal and opposite, and the divergence and the pressure force stay adjoint.
- density_correction = "position": the step's velocity solve removes the density rate of the predicted
  velocities only (full warm start: the pressure carries over), and the density error of the arrangement
  is removed by a displacement x += dt w that the velocity does not keep (the third solve, slot 2).
  Classic DFSPH turns that error into a velocity of order error * h / dt, which injects kinetic energy
  (+5 % in 0.5 s in an inviscid periodic vortex) and grows like 1/dt. With walls and gravity the velocity
  solve alone (Jacobi, collocated) leaves modes it cannot see (alternate rows moving against each other),
  which only the density feedback of classic DFSPH holds, so "auto" uses it in fully periodic boxes only.

A resting tank (issue 14; docs/methods.md "Resting fluid"): with the defaults a settled tank keeps moving at
~0.05 m/s. Options that keep it at rest: density_gradient_correction = false (the velocity-mode density solve
on plain gradW_ij, the gradient of the density sum it constrains, so its stiffness is a Lagrange multiplier),
clamp = "stiffness" (a projected Jacobi: a warm start's excess can be taken back) or density_warm_start = 0,
and density_relaxation = "spring" with density_spring_time T_s above the step (the arrangement's density
error as a stiffness (rho_i - rho0) factor_i / T_s^2, the same at every dt), or "band" (that spring only within
the tolerance band |rho_i - rho0| <= eta rho0, the rate form for the compression beyond it). The defaults are
unchanged (the floor pressure with plain gradients, the band's iterations in moving fluid: docs/validation.md).
"""
from __future__ import annotations

import warp as wp

from ..parallel import SLOT_STRIDE_CONST, ParticleLaunch, launch_particles, loop_while, once, particle_ranges, reduction_array, slot_sum
from ..params import Param
from ..sph import SPHContext, cubic_w, density_rate, displacement_density_rate, gradient_correction_kernel, step_dt
from .base import SolverBase

wp.set_module_options({"enable_backward": False})  # forward simulation only: half the compile time

SURFACE_DENSITY = 0.95  # position mode without tension: particles below this fraction of rho0 (a cut support) are clamped
TENSION_RELAXATION = 0.5  # default Jacobi relaxation with tension = true
RELAXATION_MODES = {"rate": 1, "spring": 2, "band": 3}  # density_relaxation -> the residual kernel's relaxation_mode

PARAMETERS = (
    Param("max_density_error", "float", 0.0005, 1e-6, 0.1, "1", "mean density error tolerance, fraction of rest density (0.0005 = 0.05 %)", low_open=True),
    Param("max_divergence_error", "float", 0.001, 1e-6, 1.0, "1", "mean divergence error tolerance per step, fraction of rest density (0.001 = 0.1 %)", low_open=True),
    Param("min_iterations", "int", 2, 0, 1000, "", "minimum Jacobi iterations of the density solve"),
    Param("min_divergence_iterations", "int", 2, 0, 1000, "", "minimum Jacobi iterations of the divergence solve (measured: 2 halves the cavity error of 1)"),
    Param("max_iterations", "int", 100, 1, 10000, "", "maximum Jacobi iterations per solve"),
    Param("divergence_solve", "bool", True, doc="run the divergence-free solve before the non-pressure forces"),
    Param("tension", "bool", False, doc="confined flows without a free surface (cavities, periodic boxes): signed residuals, so negative pressure is allowed (in a fully periodic box without walls about the mean density); false: only compression above rho0 is corrected"),
    Param("relaxation", "float", 1.0, 0.05, 1.0, "1", f"Jacobi relaxation of the stiffness update; when not given, {TENSION_RELAXATION} with tension "
          "(measured: 1.0 with tension blows up the lid-driven cavity within 5 steps)", low_open=False),
    Param("density_correction", "str", "auto", choices=("auto", "velocity", "position"),
          doc="how the density solve removes the particle arrangement's density error: \"velocity\" (DFSPH: its correction "
              "stays in the velocity), \"position\" (a displacement that the velocity does not keep, after a velocity solve "
              "on the density rate alone: no velocity of order error / dt, no energy made); \"auto\": position in a fully "
              "periodic box without walls (tension), velocity elsewhere (walls and gravity need the density feedback in the velocity)"),
    Param("density_relaxation_time", "float", 0.001, 0.0, 1.0, "s",
          "T_r: steps shorter than this remove the density error of the particle arrangement over this time, not within the step "
          "(the velocity that removes it is bounded by error * h / time instead of growing like 1 / dt); 0: always within the step. "
          "The rate of density_relaxation \"rate\", of the excess beyond the band of \"band\", and of the position solve"),
    Param("density_spring_time", "float", 0.02, 0.0, 1.0, "s",
          "T_s: the spring's time (density_relaxation \"spring\", and \"band\" within its band): the arrangement's density error "
          "rho - rho0 enters the density solve as (dt / T_s)^2 (rho - rho0), a restoring stiffness (rho - rho0) factor / T_s^2 that does "
          "not depend on dt; it must exceed the largest step (measured: 4 dt_max settles a tank cleanly, 2 dt_max does not)"),
    Param("density_relaxation", "str", "rate", choices=("rate", "spring", "band"),
          doc="how the density solve weighs the arrangement's density error e = rho - rho0: \"rate\": min(1, dt / T_r) e, removed "
              "at the rate e / T_r; \"spring\": (dt / T_s)^2 e, a restoring pressure e / T_s^2 that does not depend on dt, and the "
              "solve's error measured as (T_s / dt)^2 |residual|, so its stiffness and iterations are those of any other dt; \"band\": "
              "the spring for the part of e within the tolerance band |e| <= max_density_error rho0 and the rate form for the "
              "excess beyond it (without tension only compression is an excess), the stopping test the spring's within the band and "
              "the rate form's beyond it (measured: a settled tank rests at every dt from 1e-5 s to the CFL step with either, and the "
              "band keeps the lid-driven cavity's density error at that of the rate form)"),
    Param("gradient_correction", "bool", True,
          doc="the solves use kernel-gradient-corrected pair gradients (L_i + L_j) / 2 gradW_ij (exact divergence of linear "
              "fields on strained particle sets, pair forces still equal and opposite); false: plain gradW_ij"),
    Param("warm_start", "bool", True, doc="start each solve from half the previous step's stiffness, on compressed particles (measured: half is calm, all of it agitates a resting tank)"),
    Param("clamp", "str", "residual", choices=("residual", "stiffness"),
          doc="without tension, how the solves keep the pressure from pulling: \"residual\" (DFSPH: residuals clamped at 0, so an "
              "iteration only adds stiffness and a warm start's excess stays), \"stiffness\" (signed residuals, the step's stiffness "
              "kappa_i clamped at >= 0: a projected Jacobi that can take back a warm start's excess; relaxation 0.5 unless given)"),
    Param("density_gradient_correction", "bool", True,
          doc="with gradient_correction, the density solve (density_correction = \"velocity\") uses the corrected pair gradients too; "
              "false: plain gradW_ij there, the gradient of the density sum it constrains (measured: a settled tank then comes to rest)"),
    Param("density_warm_start", "float", 0.5, 0.0, 1.0, "1",
          "with warm_start, the fraction of the previous step's stiffness the density solve (density_correction = \"velocity\") "
          "starts from on compressed particles (every particle with clamp = \"stiffness\"); 0: a cold start (measured with density_gradient_correction = false: 0.5 keeps a settled "
          "tank moving at 0.02 m/s, 0 lets it come to rest)"),
)


@wp.func
def dfsph_factor(sum_grad: wp.vec3, sum_sq: float) -> float:
    """factor_i = 1 / (|sum_j m_j gradW_ij|^2 + sum_j |m_j gradW_ij|^2) (module docstring), 0 without neighbours."""
    denom = wp.dot(sum_grad, sum_grad) + sum_sq
    f = float(0.0)
    if denom > 1.0e-9:
        f = 1.0 / denom
    return f


@wp.kernel
def dfsph_density_factor_kernel(first: int, ctx: SPHContext, accumulate_excess: int, with_factor: int, density: wp.array(dtype=float),
                                factor: wp.array(dtype=float), neighbor_count: wp.array(dtype=int), excess_sum: wp.array(dtype=float)):
    """Density rho_i (as `density_kernel`), with_factor != 0: the DFSPH factor_i of the plain gradients (module
    docstring) [kg^-2 m^8], and the number of fluid + boundary neighbours, in one pass over the pairs; with
    accumulate_excess, excess_sum += rho_i - rho0 [kg/m^3] (the small excess, not rho_i, keeps float32 sums accurate).
    (Without the factor the pass reads W_ij only: a step whose solves all take the corrected gradients' factor.)"""
    i = first + wp.tid()
    rho = ctx.mass * cubic_w(0.0, ctx.kp)
    sum_grad = wp.vec3(0.0)
    sum_sq = float(0.0)
    n = ctx.fluid_offsets[i]
    n_end = ctx.fluid_offsets[i + 1]
    if with_factor != 0:
        while n < n_end:
            rho += ctx.mass * ctx.fluid_w[n]
            g = ctx.mass * ctx.fluid_grad[n]
            sum_grad += g
            sum_sq += wp.dot(g, g)
            n += 1
    else:
        while n < n_end:
            rho += ctx.mass * ctx.fluid_w[n]
            n += 1
    n = ctx.boundary_offsets[i]
    n_end = ctx.boundary_offsets[i + 1]
    while n < n_end:
        b = ctx.boundary_indices[n]
        rho += ctx.boundary_psi[b] * ctx.boundary_w[n]
        if with_factor != 0:
            sum_grad += ctx.boundary_psi[b] * ctx.boundary_grad[n]
        n += 1
    density[i] = rho
    if accumulate_excess != 0:
        wp.atomic_add(excess_sum, 0, rho - ctx.rest_density)
    if with_factor != 0:
        factor[i] = dfsph_factor(sum_grad, sum_sq)
    neighbor_count[i] = (ctx.fluid_offsets[i + 1] - ctx.fluid_offsets[i]) + (ctx.boundary_offsets[i + 1] - ctx.boundary_offsets[i])


@wp.kernel
def dfsph_corrected_gradient_factor_kernel(first: int, ctx: SPHContext, correction: wp.array(dtype=wp.mat33),
                                           fluid_grad: wp.array(dtype=wp.vec3), boundary_grad: wp.array(dtype=wp.vec3),
                                           factor: wp.array(dtype=float)):
    """The corrected pair gradients g_ij = (L_i + L_j) / 2 gradW_ij (the same matrix for i -> j and j -> i, so
    a pair's pressure forces stay equal and opposite), g_ib = L_i gradW_ib [1/m^(d+1)], and in the same pass
    the DFSPH factor of those gradients (as `dfsph_density_factor_kernel`). fluid_grad / boundary_grad may
    be ctx's own arrays (each entry is read before it is overwritten, by the same thread)."""
    i = first + wp.tid()
    li = correction[i]
    sum_grad = wp.vec3(0.0)
    sum_sq = float(0.0)
    n = ctx.fluid_offsets[i]
    n_end = ctx.fluid_offsets[i + 1]
    while n < n_end:
        g = 0.5 * ((li + correction[ctx.fluid_indices[n]]) * ctx.fluid_grad[n])
        fluid_grad[n] = g
        mg = ctx.mass * g
        sum_grad += mg
        sum_sq += wp.dot(mg, mg)
        n += 1
    n = ctx.boundary_offsets[i]
    n_end = ctx.boundary_offsets[i + 1]
    while n < n_end:
        g = li * ctx.boundary_grad[n]
        boundary_grad[n] = g
        sum_grad += ctx.boundary_psi[ctx.boundary_indices[n]] * g
        n += 1
    factor[i] = dfsph_factor(sum_grad, sum_sq)


@wp.kernel
def dfsph_residual_kernel(first: int, ctx: SPHContext, x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), density: wp.array(dtype=float),
                          factor: wp.array(dtype=float), neighbor_count: wp.array(dtype=int), dt_array: wp.array(dtype=wp.float64), divergence: int,
                          min_neighbors: int, warm: int, slot: int, warm_scales: wp.array(dtype=wp.float64), tension: int, relaxation: float,
                          mean_reference: int, count: int, excess_sum: wp.array(dtype=float), signed_above: float, relaxation_time: float,
                          relaxation_mode: int, spring_time: float, band: float, projected: int,
                          kappa_step: wp.array(dtype=float), kappa: wp.array(dtype=float),
                          error_sum: wp.array(dtype=float)):
    """Residual of one solve (compression only) and the stiffness increment that removes it.

    divergence = 1: residual dt D rho/Dt (0 for particles with fewer than min_neighbors neighbours);
    divergence = 0: residual s(e) + dt D rho/Dt, s a Baumgarte-style constraint stabilisation of the arrangement's
    error e = rho_i - rho0, by relaxation_mode: 1 (rate) s = min(1, dt / T_r) e, T_r = relaxation_time (e itself for
    dt >= T_r: the published rule), the error removed at the rate e / T_r; 2 (spring) s = a e with a = min(1, dt / T_s)^2,
    T_s = spring_time, a restoring stiffness e factor_i / T_s^2 independent of dt, and the error the stopping test sums is
    |residual| / a, so the solve is the same at every dt < T_s; 3 (band) s = a e_in + min(1, dt / T_r) (e - e_in) with
    e_in = e clamped to the band [-band, band] (without tension to (-inf, band]: only compression is an excess), the
    stopping test's weight 1 / a within |e| <= band and the rate form's (compression only without tension) beyond it;
    divergence = 2 (the position solve): residual min(1, dt / T_r) e + dt D_w rho with v = w, the displacement
    rate (the rate form whatever relaxation_mode), and the boundary particles at rest (`sph.displacement_density_rate`).
    Without tension only compression counts (residual clamped at 0: free surfaces), except for particles
    with rho_i >= signed_above (a full support; the position mode's velocity and position solves); with
    projected != 0 (clamp = "stiffness") the residual stays signed and the step's stiffness kappa_i + k is
    clamped at >= 0 instead (a projected Jacobi; the warm start then re-applies every particle's stiffness).
    With tension (confined flows) the signed residual is relaxed by `relaxation`. With mean_reference (tension in a fully periodic box without boundary
    particles) the density solve's reference is the step's mean density rho0 + excess_sum / count
    instead of rho0: there the fluid's volume is fixed exactly, so only density differences can be removed;
    the mean's offset from rho0 is the kernel sum's bias on the strained particle arrangement
    (measured 0.05 % after 0.2 s of a Taylor-Green vortex, 1 % after 0.6 s), which no motion removes,
    and a solve aimed at it runs to max_iterations every step and drains the flow's energy. (With
    walls the mean may drift as particles crowd a wall, so there rho0 stays the reference.)
    error_sum += |residual| as a fraction of rho0.
    warm != 0 (warm start): compressed particles restart from warm_scale x the previous stiffness
    instead (as SPlisHSPlasH does), others from 0; warm_scale = warm_scales[slot] (`warm_scale_kernel`).
    dt = dt_array[0] [s].
    """
    i = first + wp.tid()
    dt = step_dt(dt_array)
    warm_scale = float(0.0)
    if warm != 0:
        warm_scale = float(warm_scales[slot])
    if warm_scale > 0.0 and tension != 0:  # the warm start re-applies the stiffness whatever the residual's sign
        kappa_step[i] = warm_scale * kappa[i]
        kappa[i] = 0.0
        return
    rate = float(0.0)
    if divergence == 2:
        rate = displacement_density_rate(ctx, i, v)
    else:
        rate = density_rate(ctx, i, x, v)
    k = float(0.0)
    err = float(0.0)
    error_scale = float(1.0)  # the stopping test's weight of |err| (the spring's (T_s / dt)^2)
    beyond = int(0)  # band: the arrangement's error lies beyond the band
    if divergence == 1:
        if neighbor_count[i] >= min_neighbors:
            err = rate
        err = err * dt
    else:
        reference = ctx.rest_density
        if mean_reference != 0:
            excess = float(0.0)
            for s in range(0, excess_sum.shape[0], SLOT_STRIDE_CONST):  # one slot per particle range
                excess += excess_sum[s]
            reference = ctx.rest_density + excess / float(count)
        e = density[i] - reference
        rate_ratio = wp.min(1.0, dt / wp.max(relaxation_time, 1.0e-30))  # rate form: the error removed at the rate e / T_r
        if divergence == 2 or relaxation_mode == 1:  # (the position solve's displacement keeps the rate)
            if dt >= relaxation_time:
                err = density[i] + dt * rate - reference
            else:
                err = rate_ratio * e + dt * rate
        else:
            spring_ratio = wp.min(1.0, dt / wp.max(spring_time, 1.0e-30))
            spring_ratio = spring_ratio * spring_ratio
            if relaxation_mode == 2:  # spring: the restoring stiffness e factor_i / T_s^2, whatever dt
                err = spring_ratio * e + dt * rate
                error_scale = 1.0 / spring_ratio
            else:  # band: the spring inside the tolerance band, the rate form for the excess beyond it
                inside = wp.clamp(e, -band, band)
                if tension == 0:  # only compression is an error beyond the band (a free surface's cut support is none)
                    inside = wp.min(e, band)
                err = spring_ratio * inside + rate_ratio * (e - inside) + dt * rate
                if wp.abs(e) <= band:  # the stopping test: the spring's, within the band
                    error_scale = 1.0 / spring_ratio
                else:
                    beyond = 1
    clamp = tension == 0 and density[i] < signed_above
    if clamp and projected == 0:
        err = wp.max(err, 0.0)
    k = relaxation * err * factor[i] / (dt * dt)
    if warm_scale > 0.0:
        k = float(0.0)
        if err > 0.0 or tension != 0 or projected != 0:
            k = warm_scale * kappa[i]
        kappa[i] = 0.0
    else:
        if clamp and projected != 0 and k < -kappa[i]:  # the step's stiffness stays >= 0; the rest of the residual is an expansion
            k = -kappa[i]
            err = 0.0
        if clamp and beyond != 0:  # beyond the band the published test: compression only
            err = wp.max(err, 0.0)
        wp.atomic_add(error_sum, 0, error_scale * wp.abs(err) / ctx.rest_density)
    kappa_step[i] = k


@wp.kernel
def dfsph_correct_kernel(first: int, ctx: SPHContext, x: wp.array(dtype=wp.vec3), kappa_step: wp.array(dtype=float),
                         dt_array: wp.array(dtype=wp.float64), v: wp.array(dtype=wp.vec3), kappa: wp.array(dtype=float)):
    """v_i -= dt (sum_j m_j (kappa_i + kappa_j) gradW_ij + sum_b psi_b kappa_i gradW_ib); kappa_i += the
    applied increment (so the warm start of the next step re-applies exactly what was applied)."""
    i = first + wp.tid()
    dt = step_dt(dt_array)
    ki = kappa_step[i]
    dv = wp.vec3(0.0)
    n = ctx.fluid_offsets[i]
    n_end = ctx.fluid_offsets[i + 1]
    while n < n_end:
        j = ctx.fluid_indices[n]
        dv += (ctx.mass * (ki + kappa_step[j])) * ctx.fluid_grad[n]
        n += 1
    n = ctx.boundary_offsets[i]
    n_end = ctx.boundary_offsets[i + 1]
    while n < n_end:
        b = ctx.boundary_indices[n]
        dv += (ctx.boundary_psi[b] * ki) * ctx.boundary_grad[n]
        n += 1
    v[i] = v[i] - dt * dv
    kappa[i] = kappa[i] + ki


@wp.kernel
def warm_scale_kernel(dt: wp.array(dtype=wp.float64), warm: wp.float64, slot: int, power: int, last_dt: wp.array(dtype=wp.float64),
                      warm_scales: wp.array(dtype=wp.float64)):
    """warm_scales[slot] = warm min(1, (dt_last / dt)^power), power 1 for the divergence solve, 2 for the
    density solve, 0 for the position mode's velocity solve: kappa of the previous step = standing pressure
    + a correction of that step's error sized for its dt (~ 1/dt^2 density, ~ 1/dt divergence; a pure
    velocity solve's kappa is the pressure itself). A longer step gets the correction rescaled
    (SPlisHSPlasH's rule); a shorter one keeps the pressure (rescaling up would over-correct).
    Then last_dt[slot] = dt."""
    ratio = wp.float64(1.0)
    for _ in range(power):
        ratio = ratio * last_dt[slot] / dt[0]
    warm_scales[slot] = warm * wp.min(wp.float64(1.0), ratio)
    last_dt[slot] = dt[0]


@wp.kernel
def remember_dt_kernel(dt: wp.array(dtype=wp.float64), slot: int, last_dt: wp.array(dtype=wp.float64)):
    """last_dt[slot] = dt (a cold-started solve)."""
    last_dt[slot] = dt[0]


@wp.kernel
def solve_check_kernel(error_sum: wp.array(dtype=float), count: int, tolerance: wp.float64, min_iterations: int, max_iterations: int,
                       iterations: wp.array(dtype=int), slot: int, solves: wp.array(dtype=wp.float64), more: wp.array(dtype=int)):
    """The Jacobi loop's stopping test on the device: mean residual err = sum(error_sum) / count; more[0] = 0
    once err <= tolerance after at least min_iterations corrections, or after max_iterations; the
    iterations done and err go to solves[2 slot], solves[2 slot + 1] (slot 0 density, 1 divergence, as
    `last_dt` and `warm_scales`)."""
    err = wp.float64(slot_sum(error_sum, SLOT_STRIDE_CONST)) / wp.float64(wp.max(count, 1))  # one slot per particle range
    it = iterations[0]
    more[0] = 1
    if (err <= tolerance and it >= min_iterations) or it >= max_iterations:
        more[0] = 0
    solves[2 * slot] = wp.float64(it)
    solves[2 * slot + 1] = err


@wp.kernel
def next_iteration_kernel(iterations: wp.array(dtype=int), error_sum: wp.array(dtype=float)):
    """iterations += 1; error_sum <- 0 (every slot), before the next residual pass."""
    iterations[0] = iterations[0] + 1
    for s in range(error_sum.shape[0]):
        error_sum[s] = 0.0


@wp.kernel
def pressure_from_kappa_kernel(kappa: wp.array(dtype=float), kappa_divergence: wp.array(dtype=float), density: wp.array(dtype=float),
                               pressure: wp.array(dtype=float)):
    """p_i = (kappa_i + kappa_div_i) rho_i^2 [Pa]: both solves act as pressure."""
    i = wp.tid()
    pressure[i] = (kappa[i] + kappa_divergence[i]) * density[i] * density[i]


class SolverDFSPH(SolverBase):
    """DFSPH pressure solver (the default): divergence solve, forces, dt, predict, density solve, advect."""

    name = "dfsph"
    PARAMETERS = PARAMETERS

    @classmethod
    def finish_options(cls, options: dict, given: set, fail) -> dict:
        """min_iterations <= max_iterations; relaxation defaults to TENSION_RELAXATION with tension or clamp = "stiffness"
        (signed residuals both)."""
        if {"min_iterations", "max_iterations"} <= given and options["min_iterations"] > options["max_iterations"]:
            fail("min_iterations", f"must be <= max_iterations ({options['max_iterations']}), got {options['min_iterations']}")
        if (options.get("tension") or options.get("clamp") == "stiffness") and "relaxation" not in given:
            options["relaxation"] = TENSION_RELAXATION  # the documented default with signed residuals
        return options

    def __init__(self, model, state, **kwargs):
        super().__init__(model, state, **kwargs)
        n, dev = model.fluid_count, model.device
        state.add_field("kappa", wp.zeros(n, dtype=float, device=dev))
        state.add_field("kappa_divergence", wp.zeros(n, dtype=float, device=dev))
        self.factor = wp.zeros(n, dtype=float, device=dev)
        self.neighbor_count = wp.zeros(n, dtype=int, device=dev)
        self.kappa_step = wp.zeros(n, dtype=float, device=dev)
        self.error_sum = reduction_array(float, dev)  # one slot per particle range (parallel.py)
        self.excess_sum = reduction_array(float, dev)
        self.mean_reference = bool(self.options["tension"]) and model.boundary_count == 0 and all(p > 0.0 for p in model.period[: model.dimension])
        self.min_neighbors = 20 if model.dimension == 3 else 7
        mode = self.options["density_correction"]
        self.position_correction = mode == "position" or (mode == "auto" and self.mean_reference)
        self.displacement_rate = wp.zeros(n, dtype=wp.vec3, device=dev)  # w: the position correction's dx / dt [m/s]
        self.kappa_position = wp.zeros(n, dtype=float, device=dev)
        self.correction = wp.zeros(n, dtype=wp.mat33, device=dev)  # L_i (sph.gradient_correction)
        self.factor_corrected = wp.zeros(n, dtype=float, device=dev)
        self.corrected_fluid_grad = None
        self.corrected_boundary_grad = None
        self.ctx_corrected = None
        self.last_dt = wp.zeros(3, dtype=wp.float64, device=dev)  # the previous solves' dt [s] (slot 0 density or velocity, 1 divergence, 2 position)
        self.warm_scales = wp.zeros(3, dtype=wp.float64, device=dev)
        self.iterations = wp.zeros(1, dtype=int, device=dev)
        self.more = wp.zeros(1, dtype=int, device=dev)
        self._solved = [False, False, False]  # whether each solve (slots as last_dt) ran before: a warm start from its kappa
        self._launch_cache = {}  # (divergence, warm, ranges, the arrays' addresses) -> recorded residual and correction launches

    def solve_history(self) -> dict:
        """{"density": dt, "divergence": dt} of the solves that ran (their warm starts rescale by it)."""
        last = self.last_dt.numpy()
        return {which: (float(last[slot]) if self._solved[slot] else None) for which, slot in (("density", 0), ("divergence", 1))}

    def restore_history(self, dt: float, history: dict) -> None:
        super().restore_history(dt, history)
        last = self.last_dt.numpy()
        for which, slot in (("density", 0), ("divergence", 1)):
            value = history.get(which)
            self._solved[slot] = value is not None
            if value is not None:
                last[slot] = float(value)
        self.last_dt.assign(last)

    def _launches(self, state, kappa, divergence: int, warm: bool, slot: int, velocity=None, corrected: bool = False):
        """The solve's residual and correction launches, recorded once and replayed every iteration (and in
        later steps while the arrays they read stay where they are: packing their arguments costs more
        than a small kernel; measured 45 against 8 us for a one-thread launch)."""
        m, opt = self.model, self.options
        velocity = state.velocity if velocity is None else velocity
        ctx, factor = (self.ctx_corrected, self.factor_corrected) if corrected else (self.ctx, self.factor)
        # position mode: particles with a full support (rho >= SURFACE_DENSITY rho0) have signed residuals; the free surface's are clamped
        signed_above = SURFACE_DENSITY * m.rest_density if self.position_correction else 1e30
        key = (divergence, warm, slot, velocity.ptr, corrected, tuple(particle_ranges(m.fluid_count, m.device)), self._fingerprint(state))
        cached = self._launch_cache.get(key)
        if cached is not None:
            return cached
        if len(self._launch_cache) >= 8:  # arrays moved (lists grew): forget the old records
            self._launch_cache.clear()
        residual = ParticleLaunch(dfsph_residual_kernel, m.fluid_count,
                                  [ctx, state.position, velocity, state.density, factor, self.neighbor_count,
                                   self.dt_array, int(divergence), self.min_neighbors, int(warm), int(slot), self.warm_scales,
                                   int(self.options["tension"]), float(self.options["relaxation"]), int(self.mean_reference),
                                   m.fluid_count, self.excess_sum, signed_above, float(opt["density_relaxation_time"]),
                                   RELAXATION_MODES[opt["density_relaxation"]], float(opt["density_spring_time"]),
                                   float(opt["max_density_error"]) * m.rest_density,
                                   int(opt["clamp"] == "stiffness")],
                                  [self.kappa_step, kappa, self.error_sum], device=m.device, per_range=("error_sum",))
        correct = ParticleLaunch(dfsph_correct_kernel, m.fluid_count, [ctx, state.position, self.kappa_step, self.dt_array],
                                 [velocity, kappa], device=m.device)
        self._launch_cache[key] = (residual, correct)
        return residual, correct

    def _solve(self, state, kappa: wp.array, *, divergence: int, tolerance: float, warm: float, min_iterations: int,
               warm_power: int, slot: int | None = None, velocity=None, corrected: bool = False) -> None:
        """Jacobi iterations at this step's dt until the mean residual is below tolerance (`solve_check_kernel`
        decides on the device; `wp.capture_while` loops); iterations and error land in `solves`. The warm start
        scales the previous stiffness by warm min(1, (dt_last / dt)^warm_power) (`warm_scale_kernel`)."""
        opt, dev = self.options, self.model.device
        slot = int(divergence) if slot is None else slot
        if opt["warm_start"] and warm > 0.0 and self._solved[slot]:
            once(wp.launch, warm_scale_kernel, dim=1, inputs=[self.dt_array, float(warm), slot, int(warm_power)], outputs=[self.last_dt, self.warm_scales], device=dev)
            residual, correct = self._launches(state, kappa, divergence, warm=True, slot=slot, velocity=velocity, corrected=corrected)
            residual.set_param("warm", 1)  # (a cached record was left at 0 below)
            residual.launch()
            correct.launch()
            residual.set_param("warm", 0)
        else:
            once(kappa.zero_)
            once(wp.launch, remember_dt_kernel, dim=1, inputs=[self.dt_array, slot], outputs=[self.last_dt], device=dev)
            residual, correct = self._launches(state, kappa, divergence, warm=False, slot=slot, velocity=velocity, corrected=corrected)
        self._solved[slot] = True

        check_launch = wp.launch(solve_check_kernel, dim=1, inputs=[self.error_sum, self.model.fluid_count, float(tolerance), int(min_iterations),
                                                                    int(opt["max_iterations"]), self.iterations, slot, self.solves, self.more],
                                 device=dev, record_cmd=True)
        next_launch = wp.launch(next_iteration_kernel, dim=1, inputs=[self.iterations, self.error_sum], device=dev, record_cmd=True)

        def check():
            once(check_launch.launch)

        def iteration():
            correct.launch()
            once(next_launch.launch)
            residual.launch()
            check()

        once(self.iterations.zero_)
        once(self.error_sum.zero_)
        residual.launch()
        check()
        loop_while(self.more, iteration)

    def _corrected_context(self) -> SPHContext:
        """The SPH context whose pair gradients are the corrected ones (`dfsph_corrected_gradient_factor_kernel`).
        The corrected gradients replace the lists' own in place, unless a later solve of the step reads the
        plain ones (the position mode's position solve, or density_gradient_correction = false): there they
        go into arrays of their own, as large as the lists' (reallocated only in an eager step)."""
        ctx = self.ctx
        if not self.position_correction and self.options["density_gradient_correction"]:
            self.corrected_fluid_grad = self.corrected_boundary_grad = None
            self.ctx_corrected = ctx
            return ctx
        for name in ("fluid", "boundary"):
            grad = getattr(ctx, f"{name}_grad")
            mine = getattr(self, f"corrected_{name}_grad")
            if mine is None or mine.shape[0] < grad.shape[0]:
                if self._capturing:
                    raise RuntimeError("corrected pair arrays must be sized before a capture")
                setattr(self, f"corrected_{name}_grad", wp.zeros(grad.shape[0], dtype=wp.vec3, device=self.model.device))
        if self.ctx_corrected is None or self.ctx_corrected is ctx:
            self.ctx_corrected = SPHContext()
        for field in SPHContext.vars:
            value = getattr(ctx, field)
            if field == "fluid_grad":
                value = self.corrected_fluid_grad
            elif field == "boundary_grad":
                value = self.corrected_boundary_grad
            if getattr(self.ctx_corrected, field) is not value:
                setattr(self.ctx_corrected, field, value)
        return self.ctx_corrected

    def _reads_plain_factor(self) -> bool:
        """Whether a solve of the step takes the plain gradients' factor (`self.factor`): every solve without
        gradient_correction, the position mode's position solve, and the density solve with
        density_gradient_correction = false; the others read `factor_corrected`."""
        opt = self.options
        return not opt["gradient_correction"] or self.position_correction or not opt["density_gradient_correction"]

    def advance(self, state) -> None:
        m, opt, t = self.model, self.options, self.timers
        n, dev = m.fluid_count, m.device
        with t.phase("pressure"):
            once(self.excess_sum.zero_)
            corrected = bool(opt["gradient_correction"])
            launch_particles(dfsph_density_factor_kernel, n, [self.ctx, int(self.mean_reference), int(self._reads_plain_factor())],
                             [state.density, self.factor, self.neighbor_count, self.excess_sum], device=dev, per_range=("excess_sum",))
            if corrected:
                out = self._corrected_context()
                launch_particles(gradient_correction_kernel, n, [self.ctx, state.density], [self.correction], device=dev)
                launch_particles(dfsph_corrected_gradient_factor_kernel, n, [self.ctx, self.correction],
                                 [out.fluid_grad, out.boundary_grad, self.factor_corrected], device=dev)
            if opt["divergence_solve"]:  # at the previous step's dt
                self._solve(state, state.kappa_divergence, divergence=1, tolerance=opt["max_divergence_error"], warm=0.5, warm_power=1,
                            min_iterations=opt["min_divergence_iterations"], corrected=corrected)
        accel = self.forces_phase(state)
        with t.phase("forces"):
            self.add_scaled(state.velocity, accel)
        with t.phase("pressure"):
            if self.position_correction:
                # the velocity: projected so that the predicted velocities keep the density sum (the pressure);
                # the arrangement's density error: removed by a displacement w dt that is not kept as velocity
                self._solve(state, state.kappa, divergence=1, tolerance=opt["max_divergence_error"], warm=1.0, warm_power=0,
                            min_iterations=opt["min_iterations"], slot=0, corrected=corrected)  # the pressure is kept whatever dt
                once(self.displacement_rate.zero_)
                self._solve(state, self.kappa_position, divergence=2, tolerance=opt["max_density_error"], warm=0.0, warm_power=0,
                            min_iterations=opt["min_iterations"], slot=2, velocity=self.displacement_rate)
            else:
                self._solve(state, state.kappa, divergence=0, tolerance=opt["max_density_error"], warm=opt["density_warm_start"],
                            warm_power=0 if opt["density_relaxation"] != "rate" else 2,
                            min_iterations=opt["min_iterations"], corrected=corrected and bool(opt["density_gradient_correction"]))
            once(wp.launch, pressure_from_kappa_kernel, dim=n, inputs=[state.kappa, state.kappa_divergence, state.density], outputs=[state.pressure], device=dev)
        with t.phase("integrate"):
            if self.position_correction:
                self.advect_by(state, self.displacement_rate)
            self.advect(state)
        self.write_report()
