"""Vorticity confinement (the seed's vorticity chapter): a += epsilon (N x omega), N = grad|omega| / |grad|omega||.

Operators and the plug-in contract: forces/vorticity.py and forces/base.py."""
from __future__ import annotations

import warp as wp

from ..params import Param
from ..parallel import ORDERED_SUM_BLOCKS, launch_particles, ordered_sum
from ..sph import SPHContext, cubic_grad, curl_velocity, fluid_offset
from .base import ForcePlugin

wp.set_module_options({"enable_backward": False})  # forward simulation only: half the compile time


# ---------------------------------------------------------------------------------------------
# Vorticity confinement


@wp.kernel
def confinement_curl_kernel(first: int, ctx: SPHContext, x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), density: wp.array(dtype=float),
                            omega: wp.array(dtype=wp.vec3), omega_norm: wp.array(dtype=float)):
    """omega_i = <curl v>_i [1/s] (walls at their velocity) and |omega_i|."""
    i = first + wp.tid()
    w = curl_velocity(ctx, i, x, v, density)
    omega[i] = w
    omega_norm[i] = wp.length(w)


@wp.func
def vorticity_location(ctx: SPHContext, i: int, omega_norm: wp.array(dtype=float), density: wp.array(dtype=float)) -> wp.vec3:
    """eta_i = <grad |omega|>_i = sum_j V_j (|omega_j| - |omega_i|) gradW_ij [1/(s m)] (fluid neighbours)."""
    ni = omega_norm[i]
    xi = ctx.fluid_position[i]
    eta = wp.vec3(0.0)
    n = ctx.fluid_offsets[i]
    n_end = ctx.fluid_offsets[i + 1]
    while n < n_end:
        j = ctx.fluid_indices[n]
        eta += ((ctx.mass / density[j]) * (omega_norm[j] - ni)) * cubic_grad(fluid_offset(ctx, xi, j), ctx.kp)
        n += 1
    return eta


@wp.func
def confinement_acceleration(ctx: SPHContext, i: int, density: wp.array(dtype=float), omega: wp.array(dtype=wp.vec3),
                             omega_norm: wp.array(dtype=float), epsilon: float, threshold: float, relative_threshold: float) -> wp.vec3:
    """epsilon (N_i x omega_i) [m/s^2], N_i = eta_i / |eta_i| (0 where |eta_i| <= threshold + relative_threshold |omega_i| / h)."""
    eta = vorticity_location(ctx, i, omega_norm, density)
    length = wp.length(eta)
    limit = threshold + relative_threshold * omega_norm[i] / ctx.kp.h
    a = wp.vec3(0.0)
    if length > limit and length > 0.0:
        a = epsilon * wp.cross(eta / length, omega[i])
    return a


@wp.kernel
def confinement_force_kernel(first: int, ctx: SPHContext, density: wp.array(dtype=float), omega: wp.array(dtype=wp.vec3),
                             omega_norm: wp.array(dtype=float), epsilon: float, threshold: float, relative_threshold: float,
                             accel: wp.array(dtype=wp.vec3), force: wp.array(dtype=wp.vec3)):
    """force[i] = epsilon (N_i x omega_i) (`confinement_acceleration`) [m/s^2], added to a_i."""
    i = first + wp.tid()
    a = confinement_acceleration(ctx, i, density, omega, omega_norm, epsilon, threshold, relative_threshold)
    accel[i] = accel[i] + a
    force[i] = a


@wp.kernel
def remove_mean_kernel(first: int, total: wp.array(dtype=wp.vec3), count: int, accel: wp.array(dtype=wp.vec3)):
    """a_i -= total[0] / count [m/s^2]: the mean of an acceleration applied to every fluid particle (one
    mass) taken back, so that it exerts no net force."""
    i = first + wp.tid()
    accel[i] = accel[i] - total[0] / float(count)


class ForceVorticityConfinement(ForcePlugin):
    """Vorticity confinement (seed: 'Vorticity confinement'): omega = <curl v>, eta = <grad |omega|>,
    N = eta / |eta|, a += epsilon (N x omega), less its mean over the fluid (conserve_momentum, the
    default: the published force acts on each particle alone, so it pushes the fluid as a whole).
    Amplifies existing vortices, creates none. The XSPH step of the method is the fluid's own `xsph`
    coefficient (done with the viscosity); scenes using confinement should set `fluid.xsph` (e.g. 0.05..0.1)."""

    name = "confinement"
    PARAMETERS = (
        Param("epsilon", "float", 0.1, 0.0, 100.0, "m/s^2 / (1/s)", "confinement strength: a = epsilon (N x omega)"),
        Param("threshold", "float", 1e-6, 0.0, None, "1/s / m",
              "|eta| below this gives N = 0 (uniform vorticity adds no force); N = 0 also where "
              "|eta| h <= 1e-3 |omega| (relative floor: float32 round-off of a uniform |omega| is ~1e-6 there)"),
        Param("conserve_momentum", "bool", True,
              doc="take the fluid's mean confinement acceleration back from every particle, so the force is internal and "
                  "linear momentum is conserved (measured in the periodic Taylor-Green box over 2 s: |dP| / (M U) 4e-4 "
                  "with the published force, round-off with this); false: the published per-particle force"),
    )

    RELATIVE_THRESHOLD = 1e-3
    """N = 0 where |eta| h <= RELATIVE_THRESHOLD |omega_i|: a relative change of |omega| over one support radius
    below 0.1 % counts as uniform (measured float32 round-off on a rigid rotation: 6e-7 median, 2e-6 at 90 %)."""

    def __init__(self, model, state, options: dict):
        opt = {p.name: p.default for p in self.PARAMETERS}
        opt.update(options or {})
        self.epsilon = float(opt["epsilon"])
        self.threshold = float(opt["threshold"])
        self.relative_threshold = float(opt.get("relative_threshold", self.RELATIVE_THRESHOLD))
        self.conserve_momentum = bool(opt["conserve_momentum"])
        self.explicit_nu = 0.0
        n, dev = model.fluid_count, model.device
        self.vorticity = wp.zeros(n, dtype=wp.vec3, device=dev)
        """omega_i = <curl v>_i [1/s] of the last `apply` (in the particle order of that step)."""
        self._norm = wp.zeros(n, dtype=float, device=dev)
        self._force = wp.zeros(n, dtype=wp.vec3, device=dev)  # epsilon (N_i x omega_i) of the last apply [m/s^2]
        self._force_partial = wp.zeros(ORDERED_SUM_BLOCKS, dtype=wp.vec3, device=dev)
        self._force_total = wp.zeros(1, dtype=wp.vec3, device=dev)  # its sum over the fluid

    def apply(self, view, state, accel, dt) -> None:
        """(a) omega = <curl v>; (b) eta = <grad |omega|>, N = eta/|eta|; (c) accel += epsilon (N x omega);
        (d) with conserve_momentum, accel -= the mean of (c) over the fluid particles (one mass: the force
        (c) exerts on the fluid as a whole is taken back, as an internal force's would be zero)."""
        m = view.model
        n, dev, ctx = m.fluid_count, m.device, view.ctx
        launch_particles(confinement_curl_kernel, n, [ctx, state.position, state.velocity, state.density],
                         [self.vorticity, self._norm], device=dev)
        if self.epsilon != 0.0:
            launch_particles(confinement_force_kernel, n,
                             [ctx, state.density, self.vorticity, self._norm, self.epsilon, self.threshold, self.relative_threshold],
                             [accel, self._force], device=dev)
            if self.conserve_momentum:
                ordered_sum(self._force, n, self._force_partial, self._force_total)  # the same bits on any number of threads
                launch_particles(remove_mean_kernel, n, [self._force_total, n], [accel], device=dev)
