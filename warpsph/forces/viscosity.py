"""Laminar viscosity with no-slip walls and XSPH velocity smoothing, fused in one pass.

Two operators, chosen per fluid by `viscosity_operator`:
- "standard" (docs/methods.md): 2 (d + 2) nu sum_j V_ij (v_ij . x_ij) / (|x_ij|^2 + 0.01 h^2) gradW_ij with the
  symmetric pair volume V_ij = 2 m / (rho_i + rho_j). It conserves linear and angular momentum pair by pair, but with h = 4r it is not consistent: on the
  start lattice it gives 0.65 x the Laplacian of a shear flow and 1.97 x that of a strain, and on a
  disordered particle set its per-particle error is several times the Laplacian itself.
- "consistent": a kernel-gradient-corrected Laplacian (Fatehi & Manzari 2011 style):
  nu (2 d / sum_j w_ij |x_ij|^2) sum_j w_ij (v_j - v_i - G_i x_ji), w_ij = -2 V_j (x_ij . gradW_ij) /
  (|x_ij|^2 + 0.01 h^2) >= 0, with G_i the corrected velocity gradient (exact for linear fields). It
  is exact for quadratic velocity fields on point-symmetric neighbourhoods with an isotropic second
  moment sum_j w_ij x_ij x_ij (lattices); on a lattice jittered by 0.3 r its RMS error is 3..14 % of the Laplacian,
  against 90..900 % for the standard form (tests/test_viscosity.py). It gives up pairwise momentum
  conservation, and costs one extra pass over the pairs (the gradient). Measured: plane Poiseuille
  u_max within 1.1 % (standard: 1.38 x, at any resolution), the Taylor-Green decay within 0.5 % of
  the analytic rate while the lattice holds with WCSPH (with DFSPH and tension 3.7 % low at 0.5 s;
  standard: 1.3 x too fast), but no better Re = 100 cavity (README, "Validation"). It ran stably at
  the standard operator's viscous time-step limit in the 2D dam break (r = 0.005, 1 s, free
  surface) and the 3D cavity (1 s); that limit was measured for the standard operator.

No-slip walls follow Adami, Hu & Adams 2012: a wall particle b enters the viscous sum with the
velocity 2 v_wall - v~_b, where v~_b = sum_i v_i W_ib / sum_i W_ib is the fluid velocity
Shepard-interpolated at b. The velocity then equals v_wall on the wall surface itself (halfway
between the fluid and the boundary layers), instead of at the boundary particles. With the consistent
operator free-slip wall particles enter with v~_b itself (no shear across the wall); with the standard
one they are left out.

Each operator is one file (`viscosity_standard.py`, `viscosity_consistent.py`) registered in
`VISCOSITY_METHODS`; this module keeps the `ForceViscosity` plug-in that dispatches to the scene's
operator. The wall velocities both operators (and particle shifting) share: `boundary/wall_velocity.py`.
"""
from __future__ import annotations

import warp as wp

from ..boundary.wall_velocity import WallVelocities
from ..sph import as_dt_array
from .base import ForcePlugin
from .viscosity_consistent import ViscosityConsistent, consistent_viscosity_xsph_kernel, velocity_gradient_kernel  # noqa: F401
from .viscosity_standard import ViscosityStandard, pair_volume, viscosity_xsph_kernel  # noqa: F401

VISCOSITY_METHODS = {"standard": ViscosityStandard, "consistent": ViscosityConsistent}
"""Registry: the scene's fluid.viscosity_operator name -> method class (one file per method)."""
VISCOSITY_OPERATORS = tuple(VISCOSITY_METHODS)  # the scene's fluid.viscosity_operator choices


class ForceViscosity(ForcePlugin):
    """Laminar viscosity nu [m^2/s] with no-slip walls, plus XSPH smoothing with coefficient c (0..1);
    operator "standard" or "consistent" (module docstring). A force plug-in (forces/base.py) built by
    Simulation from fluid.viscosity (plus the plug-ins' added_viscosity), fluid.xsph and
    fluid.viscosity_operator; it adds no state field."""

    name = "viscosity"
    OPERATORS = VISCOSITY_OPERATORS

    def __init__(self, *, viscosity: float, xsph: float, operator: str = "standard"):
        if operator not in self.OPERATORS:
            raise ValueError(f"viscosity operator must be one of {', '.join(self.OPERATORS)}, not {operator!r}")
        self.nu = float(viscosity)
        self.xsph = float(xsph)
        self.operator = operator
        self.explicit_nu = self.nu
        self._walls = WallVelocities()
        self._method = VISCOSITY_METHODS[operator]()
        self._xsph_only = self._method if operator == "standard" else ViscosityStandard()  # nu = 0: XSPH alone, one pass

    def active(self) -> bool:
        return self.nu > 0.0 or self.xsph > 0.0

    def wall_velocities(self, view, state) -> wp.array:
        """Per wall particle velocity [m/s] seen by the viscosity: the Adami 2012 extrapolation on no-slip
        walls; with the consistent operator the interpolated fluid velocity on free-slip walls."""
        return self._walls.compute(view, state, free_slip_mirror=self._method.free_slip_mirror)

    def apply(self, view, state, accel, dt) -> None:
        """accel += viscosity + XSPH for a step of dt [s] (a float or the solver's float64 device array)."""
        m = view.model
        dt = as_dt_array(dt, m.device)
        walls = self.wall_velocities(view, state) if self.nu > 0.0 else m.boundary_velocity
        method = self._method if self.nu > 0.0 else self._xsph_only
        method.apply(view, state, accel, dt, nu=self.nu, xsph=self.xsph, walls=walls)
