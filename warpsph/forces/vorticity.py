"""Vorticity methods: scene name -> plug-in class (each declares PARAMETERS), one file per method
(confinement.py, micropolar.py); a new method is its file plus one line in VORTICITY_METHODS below.

Each method is a force plug-in under the contract of `forces/base.py`: `apply(view, state, accel, dt)` is
called after the neighbour lists and densities of the step exist (`view`: the model and the step's SPH
context); it adds into the shared acceleration array `accel` [m/s^2] (integrated by the solver as
v += dt accel). A method's extra state (micropolar's angular velocity) is declared in its FIELDS. One code path serves
2D and 3D: 2D runs in the z = 0 plane with vec3 data, where every curl lies along z.

Operators (docs/methods.md, V_j = m / rho_j, gradW_ij = grad_i W(x_i - x_j)):
    <curl v>_i   = sum_j V_j (v_i - v_j) x gradW_ij + sum_b V_b (v_i - v_b) x gradW_ib   (sph.curl_velocity)
    <grad f>_i   = sum_j V_j (f_j - f_i) gradW_ij
A rigid rotation v = Omega x x gives <curl v> = +2 Omega (about 2.03 Omega on the 2r lattice, h = 4r).
"""
from __future__ import annotations

from .base import ForcePlugin
from .confinement import ForceVorticityConfinement, confinement_curl_kernel, confinement_force_kernel, vorticity_location
from .micropolar import ForceMicropolar, micropolar_kernel, spin_terms

class VorticityNone(ForcePlugin):
    """Classical SPH: no vorticity model."""

    name = "none"
    PARAMETERS = ()


VORTICITY_METHODS = {"none": VorticityNone, "confinement": ForceVorticityConfinement, "micropolar": ForceMicropolar}
"""Registry: the scene's fluid.vorticity name -> plug-in class (forces/base.py); a new method is one entry."""

__all__ = ["VORTICITY_METHODS", "VorticityNone", "ForceVorticityConfinement", "ForceMicropolar", "confinement_curl_kernel",
           "confinement_force_kernel", "vorticity_location", "micropolar_kernel", "spin_terms"]
