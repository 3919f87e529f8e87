"""SPH building blocks as `@wp.func`s: the cubic spline kernel, its gradient, periodic displacements.

One implementation serves 2D and 3D: 2D runs in the z = 0 plane with vec3 data and only the kernel
normalisation (computed once on the host by `kernel_params`) depends on the dimension.

Loops over a particle's CSR pairs are `while n < n_end` loops throughout the package: Warp's CPU code
for `for n in range(a, b)` with run-time bounds keeps a general range iterator, which costs about a
third of a pair pass (docs/performance.md).
"""
from __future__ import annotations

import math

import numpy as np
import warp as wp

wp.set_module_options({"enable_backward": False})  # forward simulation only: half the compile time


@wp.struct
class KernelParams:
    """Kernel constants shared by every SPH pass.

    h: support radius [m] (= 4 r); k: cubic spline normalisation (8/(pi h^3) in 3D, 40/(7 pi h^2) in 2D);
    period: periodic lengths per axis [m], 0 on non-periodic axes.
    """

    h: float
    k: float
    period: wp.vec3


def kernel_normalisation(h: float, dimension: int) -> float:
    """Cubic spline normalisation constant k for support radius h [m]."""
    if dimension == 3:
        return 8.0 / (math.pi * h**3)
    if dimension == 2:
        return 40.0 / (7.0 * math.pi * h**2)
    raise ValueError(f"dimension must be 2 or 3, got {dimension}")


def kernel_params(h: float, dimension: int, period=(0.0, 0.0, 0.0)) -> KernelParams:
    """Build the `KernelParams` struct on the host."""
    kp = KernelParams()
    kp.h = float(h)
    kp.k = float(kernel_normalisation(h, dimension))
    kp.period = wp.vec3(*[float(p) for p in period])
    return kp


@wp.func
def cubic_w(r: float, kp: KernelParams) -> float:
    """Cubic spline W(r) [1/m^d] for distance r [m]."""
    q = r / kp.h
    if q <= 0.5:
        return kp.k * (6.0 * q * q * q - 6.0 * q * q + 1.0)
    if q <= 1.0:
        s = 1.0 - q
        return 2.0 * kp.k * s * s * s
    return 0.0


@wp.func
def cubic_grad(x: wp.vec3, kp: KernelParams) -> wp.vec3:
    """grad_i W(x_ij) [1/m^(d+1)] for x = x_i - x_j."""
    r = wp.length(x)
    if r < 1.0e-9 * kp.h:
        return wp.vec3(0.0)
    q = r / kp.h
    dwdq = float(0.0)
    if q <= 0.5:
        dwdq = kp.k * (18.0 * q * q - 12.0 * q)
    elif q <= 1.0:
        s = 1.0 - q
        dwdq = -6.0 * kp.k * s * s
    return x * (dwdq / (kp.h * r))


@wp.func
def wrap_component(d: float, period: float) -> float:
    """Minimum-image wrap of one displacement component (period 0: no wrap)."""
    if period > 0.0:
        return d - period * wp.round(d / period)
    return d


@wp.func
def displacement(xi: wp.vec3, xj: wp.vec3, period: wp.vec3) -> wp.vec3:
    """x_ij = x_i - x_j with minimum-image convention on periodic axes [m]."""
    d = xi - xj
    return wp.vec3(wrap_component(d[0], period[0]), wrap_component(d[1], period[1]), wrap_component(d[2], period[2]))


@wp.struct
class SPHContext:
    """What every SPH pass reads: kernel constants, fluid constants, this step's CSR lists, walls.

    fluid_offsets/fluid_indices: CSR fluid->fluid neighbours (self excluded); fluid_position: the fluid
    positions [m] of the lists (a copy taken at their build and at each `SolverBase.refresh_pairs`: the
    state's positions move during the step). A pass computes x_ij (`fluid_offset`, `wall_offset`) at
    those positions and gradW_ij from it; per pair the lists
    store W_ij (fluid_w, at the positions of the build or of the last `SolverBase.refresh_pairs`) and the
    pressure solve's gradient, fluid_grad (gradW_ij at the build, which the DFSPH solver may replace in
    place by its corrected gradient for the rest of the step: read it only in the pressure solve's passes);
    boundary_offsets/boundary_indices/boundary_grad/boundary_w: the same fluid->boundary;
    boundary_position [m], boundary_velocity [m/s], boundary_psi = rho0 V_b [kg],
    boundary_noslip (1 no-slip, 0 free-slip); boundary_motion_velocity: dx_b/dt of the boundary particles
    themselves [m/s] (zero on walls, sliding lids included; the rigid velocity on moving obstacles);
    boundary_angular_velocity: the wall's own angular velocity
    [rad/s] (non-zero only on rotating obstacles; the micropolar spin of a wall); mass [kg];
    rest_density [kg/m^3]; dimension 2 or 3.
    """

    kp: KernelParams
    mass: float
    rest_density: float
    dimension: int
    fluid_offsets: wp.array(dtype=int)
    fluid_indices: wp.array(dtype=int)
    fluid_position: wp.array(dtype=wp.vec3)
    fluid_grad: wp.array(dtype=wp.vec3)
    fluid_w: wp.array(dtype=float)
    boundary_offsets: wp.array(dtype=int)
    boundary_indices: wp.array(dtype=int)
    boundary_grad: wp.array(dtype=wp.vec3)
    boundary_w: wp.array(dtype=float)
    boundary_position: wp.array(dtype=wp.vec3)
    boundary_velocity: wp.array(dtype=wp.vec3)
    boundary_psi: wp.array(dtype=float)
    boundary_noslip: wp.array(dtype=float)
    boundary_angular_velocity: wp.array(dtype=wp.vec3)
    boundary_motion_velocity: wp.array(dtype=wp.vec3)


@wp.func
def fluid_offset(ctx: SPHContext, xi: wp.vec3, j: int) -> wp.vec3:
    """x_ij = x_i - x_j [m] to fluid particle j at the current positions (minimum image)."""
    return displacement(xi, ctx.fluid_position[j], ctx.kp.period)


@wp.func
def wall_offset(ctx: SPHContext, xi: wp.vec3, b: int) -> wp.vec3:
    """x_ib = x_i - x_b [m] to boundary particle b (minimum image)."""
    return displacement(xi, ctx.boundary_position[b], ctx.kp.period)


@wp.func
def corrected_velocity_gradient(ctx: SPHContext, i: int, v: wp.array(dtype=wp.vec3), density: wp.array(dtype=float),
                                wall_velocity: wp.array(dtype=wp.vec3)) -> wp.mat33:
    """Kernel-gradient-corrected velocity gradient [1/s]: G_i = (sum_j V_j (v_j - v_i) (x) gradW_ij) M_i^-1,
    M_i = sum_j V_j x_ji (x) gradW_ij over fluid and boundary particles (walls at wall_velocity);
    G_i[c, k] = dv_c/dx_k, exact for linear fields on any particle set. In 2D M_i[2, 2] is set to 1;
    where M_i is near-singular (det <= 0.05: a few isolated neighbours) the uncorrected sum is returned."""
    vi = v[i]
    xi = ctx.fluid_position[i]
    m = wp.mat33(0.0)
    g = wp.mat33(0.0)
    n = ctx.fluid_offsets[i]
    n_end = ctx.fluid_offsets[i + 1]
    while n < n_end:
        j = ctx.fluid_indices[n]
        vol = ctx.mass / density[j]
        xij = fluid_offset(ctx, xi, j)
        gw = cubic_grad(xij, ctx.kp)
        m -= vol * wp.outer(xij, gw)
        g += vol * wp.outer(v[j] - vi, gw)
        n += 1
    n = ctx.boundary_offsets[i]
    n_end = ctx.boundary_offsets[i + 1]
    while n < n_end:
        b = ctx.boundary_indices[n]
        vol = ctx.boundary_psi[b] / ctx.rest_density
        xib = wall_offset(ctx, xi, b)
        gw = cubic_grad(xib, ctx.kp)
        m -= vol * wp.outer(xib, gw)
        g += vol * wp.outer(wall_velocity[b] - vi, gw)
        n += 1
    if ctx.dimension == 2:
        m[2, 2] = 1.0
    if wp.determinant(m) > 0.05:
        g = g * wp.inverse(m)
    return g


@wp.func
def gradient_correction(ctx: SPHContext, i: int, density: wp.array(dtype=float)) -> wp.mat33:
    """L_i = M_i^-T, M_i = -sum_j V_j x_ij (x) gradW_ij (fluid and boundary neighbours, V = m / rho or
    psi_b / rho0): L_i gradW_ij makes sum_j V_j (f_j - f_i) L_i gradW_ij the exact gradient of every
    linear f on any particle set (M_i = I on a full lattice). In 2D M_i[2, 2] = 1. Where M_i is
    near-singular or far from I (det M_i outside [0.5, 2]: a cut support at a free surface, a few
    isolated neighbours) L_i = I, the uncorrected operator. (Reads the stored gradients: a pass of the
    pressure solve, before the solver corrects them.)"""
    xi = ctx.fluid_position[i]
    m = wp.mat33(0.0)
    n = ctx.fluid_offsets[i]
    n_end = ctx.fluid_offsets[i + 1]
    while n < n_end:
        j = ctx.fluid_indices[n]
        m -= (ctx.mass / density[j]) * wp.outer(fluid_offset(ctx, xi, j), ctx.fluid_grad[n])
        n += 1
    n = ctx.boundary_offsets[i]
    n_end = ctx.boundary_offsets[i + 1]
    while n < n_end:
        b = ctx.boundary_indices[n]
        m -= (ctx.boundary_psi[b] / ctx.rest_density) * wp.outer(wall_offset(ctx, xi, b), ctx.boundary_grad[n])
        n += 1
    if ctx.dimension == 2:
        m[0, 2] = 0.0
        m[1, 2] = 0.0
        m[2, 0] = 0.0
        m[2, 1] = 0.0
        m[2, 2] = 1.0
    det = wp.determinant(m)
    if det < 0.5 or det > 2.0:
        return wp.identity(n=3, dtype=float)
    return wp.transpose(wp.inverse(m))


@wp.kernel
def gradient_correction_kernel(first: int, ctx: SPHContext, density: wp.array(dtype=float), correction: wp.array(dtype=wp.mat33)):
    """correction[i] = L_i (`gradient_correction`)."""
    i = first + wp.tid()
    correction[i] = gradient_correction(ctx, i, density)


@wp.func
def density_rate_at(ctx: SPHContext, i: int, v: wp.array(dtype=wp.vec3), wall_motion: float) -> float:
    """sum_j m_j v_ij . gradW_ij + sum_b psi_b (v_i - wall_motion dx_b/dt) . gradW_ib [kg/m^3/s]
    (`density_rate` with wall_motion = 1, `displacement_density_rate` with 0), over the pressure solve's
    stored gradients (ctx.fluid_grad, ctx.boundary_grad)."""
    vi = v[i]
    rate = float(0.0)
    n = ctx.fluid_offsets[i]
    n_end = ctx.fluid_offsets[i + 1]
    while n < n_end:
        j = ctx.fluid_indices[n]
        rate += ctx.mass * wp.dot(vi - v[j], ctx.fluid_grad[n])
        n += 1
    n = ctx.boundary_offsets[i]
    n_end = ctx.boundary_offsets[i + 1]
    while n < n_end:
        b = ctx.boundary_indices[n]
        rate += ctx.boundary_psi[b] * wp.dot(vi - wall_motion * ctx.boundary_motion_velocity[b], ctx.boundary_grad[n])
        n += 1
    return rate


@wp.func
def displacement_density_rate(ctx: SPHContext, i: int, w: wp.array(dtype=wp.vec3)) -> float:
    """sum_j m_j w_ij . gradW_ij + sum_b psi_b w_i . gradW_ib [kg/m^3/s]: the rate at which the density sum
    changes when the fluid particles move at w and every boundary particle stays where it is (the
    position-level density correction, `solvers/dfsph.py`)."""
    return density_rate_at(ctx, i, w, 0.0)


@wp.func
def density_rate(ctx: SPHContext, i: int, x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3)) -> float:
    """D rho_i / Dt = sum_j m_j v_ij . gradW_ij + sum_b psi_b (v_i - dx_b/dt) . gradW_ib [kg/m^3/s]: the
    rate of change of the density sum, so a boundary particle enters with the velocity at which it moves
    (zero for a sliding lid, whose particles stay in place while the fluid meets the lid velocity). With
    the lid velocity instead, a particle sliding along the lid's particle row is pumped normal to it:
    sum_b psi_b gradW_ib has a tangential part of 0.5 % (at r from the wall) to 2 % (at 0.6 r) of its
    normal part that alternates with the row's spacing 2r."""
    return density_rate_at(ctx, i, v, 1.0)


@wp.func
def curl_velocity(ctx: SPHContext, i: int, x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3),
                  density: wp.array(dtype=float)) -> wp.vec3:
    """<curl v>_i = sum_j V_j (v_i - v_j) x gradW_ij + sum_b n_b V_b (v_i - v_b) x gradW_ib [1/s].

    Rigid rotation v = Omega x x gives +2 Omega. No-slip walls (n_b = 1) enter at their prescribed
    velocity; free-slip walls (n_b = 0) impose no shear, so they enter at the particle's own velocity
    (no term): uniform flow along a free-slip wall has no curl.
    """
    vi = v[i]
    xi = ctx.fluid_position[i]
    c = wp.vec3(0.0)
    n = ctx.fluid_offsets[i]
    n_end = ctx.fluid_offsets[i + 1]
    while n < n_end:
        j = ctx.fluid_indices[n]
        g = cubic_grad(fluid_offset(ctx, xi, j), ctx.kp)
        c += (ctx.mass / density[j]) * wp.cross(vi - v[j], g)
        n += 1
    n = ctx.boundary_offsets[i]
    n_end = ctx.boundary_offsets[i + 1]
    while n < n_end:
        b = ctx.boundary_indices[n]
        g = cubic_grad(wall_offset(ctx, xi, b), ctx.kp)
        c += (ctx.boundary_noslip[b] * ctx.boundary_psi[b] / ctx.rest_density) * wp.cross(vi - ctx.boundary_velocity[b], g)
        n += 1
    return c


@wp.kernel
def curl_velocity_kernel(ctx: SPHContext, x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), density: wp.array(dtype=float),
                         curl: wp.array(dtype=wp.vec3)):
    """curl[i] = <curl v>_i [1/s]."""
    i = wp.tid()
    curl[i] = curl_velocity(ctx, i, x, v, density)


@wp.kernel
def curl_field_kernel(first: int, ctx: SPHContext, v: wp.array(dtype=wp.vec3), density: wp.array(dtype=float), curl: wp.array(dtype=wp.vec3)):
    """curl[i] = <curl v>_i [1/s] at the lists' positions (a particle range from `first`; `parallel.launch_particles`)."""
    i = first + wp.tid()
    curl[i] = curl_velocity(ctx, i, ctx.fluid_position, v, density)


@wp.kernel
def gradient_kernel(ctx: SPHContext, x: wp.array(dtype=wp.vec3), f: wp.array(dtype=float), density: wp.array(dtype=float),
                    grad: wp.array(dtype=wp.vec3)):
    """<grad f>_i = sum_j V_j (f_j - f_i) gradW_ij (fluid neighbours only)."""
    i = wp.tid()
    g = wp.vec3(0.0)
    n = ctx.fluid_offsets[i]
    n_end = ctx.fluid_offsets[i + 1]
    while n < n_end:
        j = ctx.fluid_indices[n]
        g += ((ctx.mass / density[j]) * (f[j] - f[i])) * cubic_grad(fluid_offset(ctx, ctx.fluid_position[i], j), ctx.kp)
        n += 1
    grad[i] = g


@wp.kernel
def density_rate_kernel(ctx: SPHContext, x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), rate: wp.array(dtype=float)):
    """rate[i] = D rho_i / Dt [kg/m^3/s] (`density_rate`, walls and obstacles included)."""
    i = wp.tid()
    rate[i] = density_rate(ctx, i, x, v)


@wp.kernel
def divergence_kernel(ctx: SPHContext, x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), density: wp.array(dtype=float),
                      div: wp.array(dtype=float)):
    """<div v>_i = sum_j V_j (v_j - v_i) . gradW_ij (fluid neighbours only)."""
    i = wp.tid()
    d = float(0.0)
    n = ctx.fluid_offsets[i]
    n_end = ctx.fluid_offsets[i + 1]
    while n < n_end:
        j = ctx.fluid_indices[n]
        d += (ctx.mass / density[j]) * wp.dot(v[j] - v[i], cubic_grad(fluid_offset(ctx, ctx.fluid_position[i], j), ctx.kp))
        n += 1
    div[i] = d


def cubic_w_numpy(r: np.ndarray, h: float, dimension: int) -> np.ndarray:
    """Host copy of the kernel for set-up computations (lattice sums), same formula as `cubic_w`."""
    k = kernel_normalisation(h, dimension)
    q = np.asarray(r, dtype=np.float64) / h
    return np.where(q <= 0.5, k * (6 * q**3 - 6 * q**2 + 1), np.where(q <= 1.0, 2 * k * (1 - q) ** 3, 0.0))


def lattice_kernel_sum(spacing: float, h: float, dimension: int) -> float:
    """sum_k W(x_k) over an infinite cubic lattice of the given spacing [1/m^d] (self included)."""
    n = int(math.ceil(h / spacing)) + 1
    axis = np.arange(-n, n + 1) * spacing
    grids = np.meshgrid(*([axis] * dimension), indexing="ij")
    r = np.sqrt(sum(g**2 for g in grids))
    return float(cubic_w_numpy(r, h, dimension).sum())


def particle_mass(rule: str, rest_density: float, spacing: float, h: float, dimension: int) -> float:
    """The fluid particle mass [kg] (per unit depth in 2D) for rest density rho0 [kg/m^3], spacing 2r [m] and
    support radius h [m]: rule "rest_lattice" rho0 / sum_k W(x_k) over the start lattice (its interior has rho0
    exactly), "spacing_volume" rho0 (2r)^d (scene.schema.PARTICLE_MASS_RULES)."""
    if rule == "rest_lattice":
        return rest_density / lattice_kernel_sum(spacing, h, dimension)
    if rule == "spacing_volume":
        return rest_density * spacing**dimension
    raise ValueError(f"particle mass rule must be 'rest_lattice' or 'spacing_volume', not {rule!r}")


@wp.func
def step_dt(dt: wp.array(dtype=wp.float64)) -> float:
    """This step's dt [s], kept on the device in float64 (`SolverBase.dt_array`), as the float32 the kernels use."""
    return float(dt[0])


def as_dt_array(dt, device) -> wp.array:
    """A plug-in's dt argument as the one-element float64 device array kernels read (a float is copied in)."""
    if isinstance(dt, wp.array):
        return dt
    return wp.array([float(dt)], dtype=wp.float64, device=device)
