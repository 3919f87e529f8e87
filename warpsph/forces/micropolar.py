"""The micropolar model (Bender et al. 2018): every particle carries an angular velocity omega.

Operators and the plug-in contract: forces/vorticity.py and forces/base.py."""
from __future__ import annotations

import math

import numpy as np
import warp as wp

from ..params import Param
from ..parallel import launch_particles, once
from ..sph import SPHContext, as_dt_array, cubic_grad, fluid_offset, step_dt, wall_offset
from .base import ForcePlugin, StateField

wp.set_module_options({"enable_backward": False})  # forward simulation only: half the compile time


# ---------------------------------------------------------------------------------------------
# Micropolar model


@wp.func
def spin_terms(ctx: SPHContext, i: int, v: wp.array(dtype=wp.vec3), omega: wp.array(dtype=wp.vec3), density: wp.array(dtype=float)):
    """One pass over i's neighbours (gradW_ij computed once a pair) for both spin sums and the velocity's
    curl, Vbar_ij = (V_i + V_j) / 2, V_b = psi_b / rho0:
    <curl omega>_i in the pairwise-antisymmetric form [1/(s m)],
        sum_j Vbar_ij gradW_ij x (omega_i + omega_j) + sum_b V_b gradW_ib x (omega_i + omega_b)
        (omega_b the wall's angular velocity, 0 for static and translating walls; no-slip walls only: a
        free-slip wall mirrors the spin, omega_b = -omega_i, and adds no torque), and
    the XSPH sum sum_j Vbar_ij (omega_j - omega_i) W_ij [rad/s] (fluid neighbours; antisymmetric in
    i <-> j, so it leaves sum_i omega_i unchanged), and <curl v>_i (`sph.curl_velocity`, the same sums
    in the same order) [1/s]."""
    wi = omega[i]
    ui = v[i]
    vi = ctx.mass / density[i]
    xi = ctx.fluid_position[i]
    c = wp.vec3(0.0)
    s = wp.vec3(0.0)
    cv = wp.vec3(0.0)
    n = ctx.fluid_offsets[i]
    n_end = ctx.fluid_offsets[i + 1]
    while n < n_end:
        j = ctx.fluid_indices[n]
        vol = 0.5 * (vi + ctx.mass / density[j])
        wj = omega[j]
        g = cubic_grad(fluid_offset(ctx, xi, j), ctx.kp)
        c += vol * wp.cross(g, wi + wj)
        s += (vol * ctx.fluid_w[n]) * (wj - wi)
        cv += (ctx.mass / density[j]) * wp.cross(ui - v[j], g)
        n += 1
    n = ctx.boundary_offsets[i]
    n_end = ctx.boundary_offsets[i + 1]
    while n < n_end:
        b = ctx.boundary_indices[n]
        g = cubic_grad(wall_offset(ctx, xi, b), ctx.kp)
        wall = ctx.boundary_noslip[b] * ctx.boundary_psi[b] / ctx.rest_density
        c += wall * wp.cross(g, wi + ctx.boundary_angular_velocity[b])
        cv += wall * wp.cross(ui - ctx.boundary_velocity[b], g)
        n += 1
    return c, s, cv


@wp.kernel
def micropolar_kernel(first: int, ctx: SPHContext, x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), density: wp.array(dtype=float),
                      omega: wp.array(dtype=wp.vec3), nu_t: float, spin_rate: float, angular_xsph: float, dt_array: wp.array(dtype=wp.float64),
                      update_spin: int, accel: wp.array(dtype=wp.vec3), curl_v: wp.array(dtype=wp.vec3),
                      omega_next: wp.array(dtype=wp.vec3)):
    """One micropolar pass, reading the OLD omega only (Jacobi style):
    a_i += nu_t <curl omega>_i (antisymmetric form, `spin_terms`);
    curl_v_i = <curl v>_i (difference form, walls at their velocity);
    omega_next_i = (omega_i + c S_i + dt beta <curl v>_i) / (1 + 2 dt beta), beta = nu_t / Theta = spin_rate,
    S_i = the XSPH sum of `spin_terms` (update_spin = 0: omega_next_i = omega_i, infinite microinertia)."""
    i = first + wp.tid()
    curl_w, smooth, cv = spin_terms(ctx, i, v, omega, density)
    accel[i] = accel[i] + nu_t * curl_w
    curl_v[i] = cv
    wi = omega[i]
    if update_spin != 0:
        b = step_dt(dt_array) * spin_rate
        wi = (wi + angular_xsph * smooth + b * cv) / (1.0 + 2.0 * b)
    omega_next[i] = wi


class ForceMicropolar(ForcePlugin):
    """Micropolar model (Bender et al. 2018): each particle carries an angular velocity omega,
    a += nu_t <curl omega>, Theta d omega/dt = nu_t (<curl v> - 2 omega) (the -2 omega term implicit,
    stable for any dt), plus XSPH smoothing of omega. The energy-consistent form adds the vortex
    viscosity nu_r = nu_t / 2 of the full micropolar stress to the fluid's viscosity (Simulation does):
    then a = nu_r lap v + 2 nu_r curl omega = -nu_r curl (curl v - 2 omega) for div v = 0, and
    d/dt (E_kin + E_spin) = -rho nu_r int |curl v - 2 omega|^2 <= 0 in a closed box. The force uses the pairwise-antisymmetric curl
    (linear momentum conserved exactly), the spin equation the difference-form <curl v> (walls at their
    velocity). nu_t = 0 reproduces the classical run; inverse_microinertia = 0 freezes omega."""

    name = "micropolar"
    FIELDS = (StateField("angular_velocity", primvar="angularVelocity", settable=True, unit="rad/s"),)
    PARAMETERS = (
        Param("transfer_coefficient", "float", 0.1, 0.0, 10.0, "m^2/s", "nu_t = mu_t / rho, couples v and omega"),
        Param("inverse_microinertia", "float", 0.5, 0.0, 1e4, "1/m^2", "1 / Theta"),
        Param("angular_xsph", "float", 0.05, 0.0, 1.0, "1", "XSPH smoothing coefficient c of omega per step, omega_i += c sum_j V_j (omega_j - omega_i) W_ij; SPlisHSPlasH's "
              "viscosityOmega times its inertiaInverse (its defaults 0.1 x 0.5 = 0.05: copy viscosityOmega * inertiaInverse, not viscosityOmega)"),
        Param("initial_angular_velocity", "vec3", (0.0, 0.0, 0.0), unit="rad/s", doc="omega at t = 0 for every fluid particle"),
        Param("form", "str", "published", choices=("published", "energy_consistent"),
              doc="\"published\": Bender et al. 2018 (a = nu_t curl omega; it can make kinetic energy without forcing); "
                  "\"energy_consistent\": the full micropolar stress, which adds the vortex viscosity nu_t / 2 to the fluid's "
                  "viscosity, so kinetic + spin energy can only decay (docs/methods.md)"),
    )

    def __init__(self, model, state, options: dict):
        opt = {p.name: p.default for p in self.PARAMETERS}
        opt.update(options or {})
        self.nu_t = float(opt["transfer_coefficient"])
        self.form = str(opt["form"])
        self.vortex_viscosity = 0.5 * self.nu_t if self.form == "energy_consistent" else 0.0
        """nu_r [m^2/s] added to the fluid's viscosity by the energy-consistent form (0 for the published one)."""
        self.added_viscosity = self.vortex_viscosity
        self.inverse_microinertia = float(opt["inverse_microinertia"])
        self.angular_xsph = float(opt["angular_xsph"])
        # Theta [m^2]; inverse 0 = infinite microinertia: omega never changes
        self.microinertia = 1.0 / self.inverse_microinertia if self.inverse_microinertia > 0.0 else math.inf
        self.explicit_nu = 0.0  # the stiff -2 omega coupling is implicit
        n, dev = model.fluid_count, model.device
        w0 = np.tile(np.asarray(opt["initial_angular_velocity"], dtype=np.float32).reshape(1, 3), (n, 1))
        state.add_field("angular_velocity", wp.array(w0, dtype=wp.vec3, device=dev))
        self.vorticity = wp.zeros(n, dtype=wp.vec3, device=dev)
        """<curl v>_i [1/s] of the last `apply` (in the particle order of that step)."""
        self._omega_next = wp.zeros(n, dtype=wp.vec3, device=dev)

    def apply(self, view, state, accel, dt) -> None:
        """dt [s]: a float or the solver's float64 device array. accel += nu_t <curl omega(old)>; omega <- implicit update from <curl v> at this step's velocity.

        Discrete forms. Linear force: the difference form sum_j V_j (omega_i - omega_j) x gradW_ij is NOT
        pairwise antisymmetric (with gradW_ji = -gradW_ij its i<->j swap gives the same force, so the pair
        pushes both particles the same way and total momentum drifts); the force therefore uses the
        antisymmetric form <curl omega>_i = sum_j Vbar_ij gradW_ij x (omega_i + omega_j), Vbar_ij = (V_i + V_j)/2,
        which is curl-consistent (it equals the difference form plus 2 omega_i x sum_j Vbar gradW_ij, zero
        in a full neighbourhood) and conserves linear momentum exactly. Walls enter as
        sum_b V_b gradW_ib x (omega_i + omega_b), omega_b the wall's angular velocity (0 unless it rotates).
        Spin equation: <curl v> in the difference form (sph.curl_velocity; exact 2 Omega for rigid rotation,
        walls at their velocity, so a moving lid drives omega). With these signs the orbital torque of the
        force, about +2 nu_t sum m omega, balances the spin sink -2 nu_t sum m omega: the total angular momentum
        sum m (x x v) + sum m Theta omega is conserved up to the discretisation error of that identity
        (1-2 % on the lattice) inside the fluid. At a free surface the two forms disagree: the antisymmetric
        force counts the jump of omega to 0 outside (a tangential push 2 nu_t (sum_j Vbar gradW_ij) x omega on
        surface particles), the difference-form <curl v> ignores the jump of v, so L there grows by about
        nu_t sum m <curl v> per second.
        Note: without the (mu + mu_t) lap v term of the full micropolar equations, the coupling acts as an
        anti-viscosity nu_t / 2 once omega follows <curl v> / 2; the laminar viscosity or XSPH must damp it.
        """
        m = view.model
        n, dev = m.fluid_count, m.device
        update = self.inverse_microinertia > 0.0
        launch_particles(micropolar_kernel, n,
                         [view.ctx, state.position, state.velocity, state.density, state.angular_velocity, self.nu_t,
                          self.nu_t * self.inverse_microinertia, self.angular_xsph, as_dt_array(dt, dev), int(update)],
                         [accel, self.vorticity, self._omega_next], device=dev)
        if update:
            once(wp.copy, state.angular_velocity, self._omega_next)

    def diagnostics_inputs(self, fields: dict) -> dict:
        """The spin for the spin energy and angular momentum: angular_velocity [rad/s] and Theta [m^2]
        (0 for an infinite microinertia: frozen spins, whose momentum is not counted)."""
        theta = self.microinertia
        if not math.isfinite(theta):
            theta = 0.0
        return {"angular_velocity": fields.get("angular_velocity"), "microinertia": theta}

    def scene_warnings(self, fluid, path) -> list[str]:
        """Once omega follows curl v / 2 the coupling acts like a viscosity of -nu_t / 2."""
        nu_t = self.nu_t
        if fluid.viscosity + self.added_viscosity < 0.5 * nu_t and fluid.xsph == 0.0:
            return [f"{path}: fluid.micropolar.transfer_coefficient = {nu_t:g} exceeds twice fluid.viscosity "
                    f"= {fluid.viscosity:g} and fluid.xsph = 0: the micropolar coupling may amplify noise "
                    f"(set viscosity >= transfer_coefficient / 2 or xsph > 0)"]
        return []
