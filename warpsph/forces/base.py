"""The force plug-in contract: what a non-pressure force receives, adds to the state, exports and reports.

A force plug-in is a class with

- `name` (the scene's name for it) and `PARAMETERS` (a tuple of `params.Param`: its scene options);
- `__init__(model, state, options)`: options is the scene's table for it (defaults filled from
  PARAMETERS); it may register per-particle fields on the state (`state.add_field`), and must declare
  each in `FIELDS`;
- `apply(view, state, accel, dt)`: called once per step after the neighbour lists and densities exist;
  it adds its acceleration [m/s^2] into `accel` (integrated by the solver as v += dt accel) and may
  update its own state fields. `view` is a `StepView`, the narrow part of the step a plug-in may read
  (the model, the SPH context with this step's neighbour lists and pair data); `state` holds the fields
  it reads (position, velocity, density and its own); dt is a one-element float64 device array [s]
  (or a float). `apply` runs inside a captured step graph: it must not allocate, read back to the host
  or branch on device data on the host.

and the class attributes (defaults in `ForcePlugin`):

- `FIELDS`: the `StateField`s it adds to the state: each is returned by `Simulation.fluid_numpy`, written
  to USD as a primvar (`primvar`), settable with `Simulation.set_fluid_numpy` (`settable`), and saved in
  checkpoints (every state field is);
- `explicit_nu` [m^2/s]: a viscosity-like coefficient integrated explicitly (the solver's dt limit);
- `added_viscosity` [m^2/s]: kinematic viscosity it adds to the fluid's laminar viscosity;
- `diagnostics_inputs(fields)`: keyword arguments it adds to `diagnostics.frame_diagnostics` from the
  frame's fields (say the spin for the spin energy and angular momentum);
- `scene_warnings(fluid, path)`: one-line warnings about the fluid's settings with this plug-in.

Vorticity methods follow it (forces/vorticity.py, registry `VORTICITY_METHODS`), and so does the
viscosity (forces/viscosity.py, `VISCOSITY_METHODS`). docs/extending.md shows how to add one.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class StateField:
    """A per-particle field a plug-in adds to the state: its state name, the USD primvar it is written as
    (None: not written), whether `Simulation.set_fluid_numpy` may set it, its unit (documentation)."""

    name: str
    primvar: str | None = None
    settable: bool = False
    unit: str = ""


class StepView:
    """The part of a step a force plug-in (and particle shifting) may read: the model, this step's SPH
    context (`ctx`: neighbour lists, pair data, kernel, wall arrays), the step's dt array [s] and stats
    (max|v| [m/s], non-finite, far-out counts), and `refresh_pairs` (pair data and density at moved
    positions, for shifting). Made once by the solver; `ctx` is read at each call (the solver builds it
    at its first neighbour search)."""

    __slots__ = ("_solver",)

    def __init__(self, solver):
        self._solver = solver

    @property
    def model(self):
        return self._solver.model

    @property
    def ctx(self):
        return self._solver.ctx

    @property
    def dt_array(self):
        return self._solver.dt_array

    @property
    def stats(self):
        return self._solver.stats

    def refresh_pairs(self, state, gate=None) -> None:
        self._solver.refresh_pairs(state, gate=gate)


class ForcePlugin:
    """Defaults of the contract (module docstring); plug-ins may subclass it or declare the same names."""

    name = ""
    PARAMETERS = ()
    FIELDS: tuple = ()
    explicit_nu = 0.0
    added_viscosity = 0.0

    def apply(self, view: StepView, state, accel, dt) -> None:
        raise NotImplementedError

    def diagnostics_inputs(self, fields: dict) -> dict:
        return {}

    def scene_warnings(self, fluid, path) -> list[str]:
        return []


def plugin_fields(plugins) -> list[StateField]:
    """Every StateField the plug-ins declare, in plug-in order."""
    return [f for p in plugins for f in getattr(p, "FIELDS", ())]
