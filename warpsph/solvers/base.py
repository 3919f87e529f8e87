"""What every pressure solver shares: neighbour lists, the SPH context, forces, time step, checks."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from ..errors import SimulationError
from ..neighbors import NeighborList, SharedScratch
from ..parallel import launch_particles, once, run_if
from ..forces.base import StepView
from ..sph import SPHContext, as_dt_array, curl_field_kernel
from . import common as report_slots
from .common import (REPORT_OVERFLOW, REPORT_SIZE, SOLVES_SIZE, add_scaled_kernel, begin_step_kernel, advect_kernel, density_kernel, fill_gravity_kernel,
                     gated_density_kernel, step_report_kernel, step_size_kernel, step_stats_kernel)
from .graph import GRAPH_MODES, StepGraph, array_fingerprint, resolve_graph_mode


@dataclass
class StepInfo:
    """What one step did: dt [s], solver iterations, mean density error after the solve (fraction)."""

    dt: float
    pressure_iterations: int = 0
    divergence_iterations: int = 0
    density_error: float = 0.0
    position_iterations: int = 0  # DFSPH's position-level density correction (density_correction = "position")


__all__ = ["GRAPH_MODES", "REPORT_OVERFLOW", "SolverBase", "StepInfo", "check_blow_up"]


class SolverBase:
    """Shared machinery; subclasses implement `advance`, the part of a step after the neighbour search.

    The step reads one fluid->fluid and one fluid->boundary CSR list, built by `update_neighbors`.
    Non-pressure forces are plug-ins (forces/base.py: `apply(view, state, accel, dt)`, view a `StepView`
    of the step, dt a one-element float64 device array [s]) that add into one shared acceleration
    array that starts with gravity; particle shifting reads the same view.

    A step keeps its decisions on the device: dt (`dt_array`, float64), the solves' stopping tests and
    the shifting passes are written by kernels and steer the loops through `wp.capture_while`, so a
    captured `advance` needs no host read (run eagerly, it reads the stats back for an early blow-up
    check, and each `capture_while` reads its condition). With `graph="on"` the step is captured once
    into a graph (a CUDA graph on `cuda:N`, Warp's recorded CPU graph on `cpu`) and replayed every
    step: the neighbour search at the lists' current sizes on hash grids built just before the replay,
    then `advance` unless a list overflowed (`wp.capture_if`). After the step one small report (dt,
    max|v|, blow-up counts, iterations, errors, overflow) is read; an overflowed step is redone
    eagerly, where the search grows the lists. A step after a frame's refresh (`Simulation.refresh_fields`,
    at the same positions) skips the search and the compaction (`search_needed`, a device condition in
    the graph). What the graph bakes in besides array addresses (the
    scene's cfl, dt limits, gravity, the plug-ins' coefficients) is fixed for a simulation's life.
    """

    name = "base"
    PARAMETERS = ()

    @classmethod
    def finish_options(cls, options: dict, given: set, fail) -> dict:
        """The solver's own checks across its options and the defaults that depend on other options, after
        each option was read and range-checked from PARAMETERS. given: the keys the scene set;
        fail(key, reason) reports a scene error (one line). Returns the options."""
        return options

    def __init__(self, model, state, *, options: dict, forces, config, timers, shifting=None, graph: str = "off"):
        self.model = model
        self.shifting = shifting  # a `shifting.ParticleShifting` or None
        self.options = dict(options)
        self.forces = list(forces)
        self.config = config
        self.timers = timers
        dev = model.device
        common = dict(h=model.support_radius, lo=model.domain_lo, hi=model.domain_hi, period=model.period,
                      device=dev, dimension=model.dimension, kernel=model.kernel)
        scratch = SharedScratch(dev)  # the two lists are built one after the other
        self.fluid_neighbors = NeighborList(exclude_self=True, scratch=scratch, **common)
        self.boundary_neighbors = NeighborList(exclude_self=False, scratch=scratch, **common)
        self._boundary_grid_built = False
        n = model.fluid_count
        self.accel = wp.zeros(n, dtype=wp.vec3, device=dev)
        self.list_position = wp.zeros(n, dtype=wp.vec3, device=dev)  # the fluid positions of the neighbour lists (SPHContext.fluid_position)
        self.stats = wp.zeros(3, dtype=float, device=dev)  # max|v| [m/s], non-finite, far-out counts (step_stats_kernel)
        self.ctx = None
        # particles may leave the domain by this much before the run is stopped as a blow-up
        ext = np.asarray(model.domain_hi) - np.asarray(model.domain_lo)
        margin = 10.0 * ext + 2.0 * model.support_radius  # spray may fly; a blow-up goes far or NaN
        if model.dimension == 2:
            margin[2] = 1e-3
        self.check_lo = wp.vec3(*(np.asarray(model.domain_lo) - margin))
        self.check_hi = wp.vec3(*(np.asarray(model.domain_hi) + margin))
        self.dt = config.dt_max * 0.1  # the last step's dt [s] (host copy of dt_array after each step)
        self.dt_array = wp.array([self.dt], dtype=wp.float64, device=dev)
        self.dt_limit_array = wp.array([math.inf], dtype=wp.float64, device=dev)
        self.solves = wp.zeros(SOLVES_SIZE, dtype=wp.float64, device=dev)  # iterations and error of the density (or velocity) solve, the divergence solve, the position solve
        self.report = wp.zeros(REPORT_SIZE, dtype=wp.float64, device=dev)
        self.search_ok = wp.ones(1, dtype=int, device=dev)
        self.search_needed = wp.ones(1, dtype=int, device=dev)  # 0: this step reuses lists built at its start positions
        self.reuse_lists = False  # host copy of search_needed == 0, during a step
        self.gate_open = wp.ones(1, dtype=int, device=dev)
        self.step_graph = StepGraph(self, resolve_graph_mode(graph, dev, n))  # capture/replay (solvers/graph.py)
        self.field_refresh = FieldRefresh(self)  # an output frame's neighbours, density and curl (captured like the step)
        self.view = StepView(self)  # what force plug-ins and shifting may read (forces/base.py)

    # --- the step graph's state, read by callers and tests ---------------------------------------
    @property
    def graph_mode(self) -> str:
        """"on" when steps are captured and replayed, else "off" (after `resolve_graph_mode`)."""
        return self.step_graph.mode

    @property
    def graph_captures(self) -> int:
        """How many times the step was captured (a new capture when arrays move)."""
        return self.step_graph.captures

    @property
    def graph_overflows(self) -> int:
        """Captured steps skipped and redone eagerly because a neighbour list overflowed."""
        return self.step_graph.overflows

    @property
    def graph_replays(self) -> int:
        """Steps done by replaying the graph (an overflowed replay, redone eagerly, not counted)."""
        return self.step_graph.replays


    @property
    def _capturing(self) -> bool:
        """True while the step is being captured: no host read, no allocation."""
        return self.step_graph.capturing

    # --- shared passes -------------------------------------------------------------------------
    def update_neighbors(self, state) -> None:
        """Build this step's CSR lists eagerly (`NeighborList.build`: sized on the host) and the SPH context
        every pass reads (`capture_search` is the captured form)."""
        m = self.model
        self.fluid_neighbors.build(state.position, state.position)
        if not self._boundary_grid_built and not m.moving:
            self.boundary_neighbors.mark_reachable_cells(m.boundary_position)  # static walls only
        self.boundary_neighbors.build(state.position, m.boundary_position, rebuild_grid=m.moving or not self._boundary_grid_built)
        self._boundary_grid_built = True
        fields = {"kp": m.kernel, "mass": m.particle_mass, "rest_density": m.rest_density, "dimension": m.dimension,
                  "fluid_position": self.list_position, "boundary_position": m.boundary_position, "boundary_velocity": m.boundary_velocity,
                  "boundary_motion_velocity": m.boundary_motion_velocity, "boundary_psi": m.boundary_psi,
                  "boundary_noslip": m.boundary_noslip, "boundary_angular_velocity": m.boundary_angular_velocity}
        for prefix, nl in (("fluid", self.fluid_neighbors), ("boundary", self.boundary_neighbors)):
            fields.update({f"{prefix}_offsets": nl.offsets, f"{prefix}_indices": nl.indices, f"{prefix}_grad": nl.pair_grad, f"{prefix}_w": nl.pair_w})
        if self.ctx is None:
            self.ctx = SPHContext()
        for name, value in fields.items():  # persistent: arrays re-set when reallocated (kp every step: Warp copies structs)
            if getattr(self.ctx, name) is not value:
                setattr(self.ctx, name, value)
        self.copy_list_positions(state)

    def copy_list_positions(self, state) -> None:
        """The lists' positions (SPHContext.fluid_position) <- the fluid's, at a build (capturable)."""
        once(wp.copy, self.list_position, state.position)

    def refresh_pairs(self, state, gate: wp.array | None = None) -> None:
        """After a small move of the fluid (a particle-shifting pass): W_ij of this step's pairs, the density
        and the lists' positions (from which the passes take x_ij and gradW_ij) at the current positions,
        keeping the pairs: valid for moves small against h (a pair that comes within h is missed until
        the next neighbour search; its W is ~0). With a gate (int array), only while gate[0] != 0."""
        launch_particles(gated_density_kernel, self.model.fluid_count,
                         [self.ctx, state.position, self.gate_open if gate is None else gate], [state.density], device=self.model.device)

    def compute_density(self, state) -> None:
        """state.density <- the density sum over this step's pairs (`common.density_kernel`)."""
        launch_particles(density_kernel, self.model.fluid_count, [self.ctx], [state.density], device=self.model.device)

    def non_pressure_accelerations(self, state, dt: float | None = None) -> wp.array:
        """accel <- gravity + every force plug-in's contribution [m/s^2] for this step's dt (`dt_array`)
        or dt [s] when given; returns the shared array."""
        once(wp.launch, fill_gravity_kernel, dim=self.model.fluid_count, inputs=[self.accel, wp.vec3(*self.model.gravity)], device=self.model.device)
        dt_array = self.dt_array if dt is None else as_dt_array(dt, self.model.device)
        for force in self.forces:
            force.apply(self.view, state, self.accel, dt_array)
        return self.accel

    def add_scaled(self, v: wp.array, a: wp.array) -> None:
        """v += dt a with this step's dt."""
        once(wp.launch, add_scaled_kernel, dim=v.shape[0], inputs=[v, a, self.dt_array], device=self.model.device)

    def advect(self, state) -> None:
        """x += dt v (wrapped on periodic axes), after particle shifting when it is on."""
        if self.shifting is not None:
            self.shifting.apply(self.view, state)
        once(wp.launch, advect_kernel, dim=self.model.fluid_count, inputs=[state.position, state.velocity, self.dt_array,
                                                                     wp.vec3(*self.model.domain_lo), wp.vec3(*self.model.period)],
                  device=self.model.device)

    def advect_by(self, state, w: wp.array) -> None:
        """x += dt w (wrapped on periodic axes): a displacement at rate w [m/s] that the velocity does not keep."""
        once(wp.launch, advect_kernel, dim=self.model.fluid_count, inputs=[state.position, w, self.dt_array,
                                                                     wp.vec3(*self.model.domain_lo), wp.vec3(*self.model.period)],
                  device=self.model.device)

    def velocity_stats(self, state) -> None:
        """stats <- (max |v| [m/s], non-finite particles, particles far outside the domain), on the device."""
        once(self.stats.zero_)
        once(wp.launch, step_stats_kernel, dim=self.model.fluid_count, inputs=[state.position, state.velocity, self.check_lo, self.check_hi],
                  outputs=[self.stats], device=self.model.device)

    def time_step(self, *, signal_speed: float = 0.0) -> None:
        """dt_array <- the CFL step cfl 2r / (max|v| + c) clamped to [dt_min, dt_max], the viscous limit and
        dt_limit_array (`step_size_kernel`)."""
        cfg, m = self.config, self.model
        nu = self.viscous_nu()
        viscous = 0.06 * m.spacing**2 / nu if nu > 0.0 else cfg.dt_max  # explicit viscosity next to no-slip walls: measured stable
        once(wp.launch, step_size_kernel, dim=1, inputs=[self.stats, self.dt_limit_array, cfg.cfl * m.spacing, float(signal_speed), viscous,
                                                   cfg.dt_min, cfg.dt_max], outputs=[self.dt_array], device=m.device)

    def viscous_nu(self) -> float:
        """Largest kinematic viscosity-like coefficient of the force plug-ins [m^2/s] (explicit limit)."""
        return max([getattr(f, "explicit_nu", 0.0) for f in self.forces] + [0.0])

    def check(self, bad: int, outside: int) -> None:
        check_blow_up(bad, outside)

    def forces_phase(self, state, *, signal_speed: float = 0.0) -> wp.array:
        """Blow-up checks, this step's dt (CFL on max|v| + signal_speed) and the non-pressure accelerations.
        Run eagerly, the checks read the stats back at once; in a captured step they come with the report."""
        with self.timers.phase("forces"):
            self.velocity_stats(state)
            if not self._capturing:
                s = self.stats.numpy()
                self.check(int(s[1]), int(s[2]))
            self.time_step(signal_speed=signal_speed)
            return self.non_pressure_accelerations(state)

    # --- the step ------------------------------------------------------------------------------
    def advance(self, state) -> None:
        """Everything after the neighbour search, with no host read (see the class docstring); ends with
        `step_report_kernel` into `report`."""
        raise NotImplementedError

    def step(self, state, *, dt_limit: float = math.inf, reuse_neighbors: bool = False) -> StepInfo:
        """Advance `state` by one adaptive step no longer than dt_limit [s]. reuse_neighbors: the lists were
        built (`update_neighbors`) at exactly these positions and order, so the step's search is skipped."""
        self.dt_limit_array.fill_(float(dt_limit))
        self.reuse_lists = bool(reuse_neighbors)
        self.search_needed.fill_(0 if reuse_neighbors else 1)
        try:
            return self._read_report(self.step_graph.step(state))
        finally:
            self.reuse_lists = False

    # --- what the step graph calls (solvers/graph.py) ------------------------------------------
    def eager_step(self, state) -> None:
        """One step without a graph: the neighbour search (unless reused), then `advance`."""
        if not self.reuse_lists:
            with self.timers.phase("neighbors"):
                self.update_neighbors(state)
        self.advance(state)

    def build_grids(self, state) -> None:
        """The hash grids (and CUDA cell lists) a captured step's search reads, built just before its replay
        (asynchronous on CUDA: no host wait; see `NeighborList.search_on_device` for why not inside the
        graph); a CPU cell list is built inside the step."""
        if not self.fluid_neighbors.builds_in_graph:
            self.fluid_neighbors.build_grid(state.position)
        if self.model.moving and not self.boundary_neighbors.builds_in_graph:
            self.boundary_neighbors.build_grid(self.model.boundary_position)

    def fingerprint(self, state) -> tuple:
        """What a captured step depends on besides array contents: the arrays' addresses and launch constants."""
        m = self.model
        return array_fingerprint([*state.fields.values(), *self.fluid_neighbors.arrays(), *self.boundary_neighbors.arrays(),
                                  m.boundary_position, m.boundary_velocity, m.boundary_psi, self.ctx is None])

    _fingerprint = fingerprint  # (the solvers' launch caches key on it)

    def capture_body(self, state) -> None:
        """The launches a graph records: the neighbour search at the current list sizes, then, unless a list
        overflowed (`search_ok`), `advance`."""
        self.capture_search(state, self.search_needed)
        run_if(self.search_ok, lambda: self.advance(state))

    def capture_search(self, state, query_needed: wp.array) -> None:
        """The captured neighbour build at the lists' current sizes (`NeighborList.search_on_device`, querying
        while query_needed[0] != 0): search_ok <- 0 and the report's overflow slot <- 1 when a list does not
        fit; the lists' positions copied (also when they are reused: they were built at these positions)."""
        m = self.model
        once(wp.launch, begin_step_kernel, dim=1, outputs=[self.search_ok, self.report], device=m.device)
        self.copy_list_positions(state)
        self.fluid_neighbors.search_on_device(state.position, state.position, ok=self.search_ok, overflow=self.report,
                                              slot=REPORT_OVERFLOW, query_needed=query_needed)
        self.boundary_neighbors.search_on_device(state.position, m.boundary_position, ok=self.search_ok, overflow=self.report,
                                                 slot=REPORT_OVERFLOW, query_needed=query_needed, rebuild=m.moving)

    def _read_report(self, report=None) -> StepInfo:
        """StepInfo from `report` (read back now unless given; slots `common.REPORT_*`); in graph mode also
        the blow-up checks."""
        r = self.report.numpy() if report is None else report
        k = report_slots
        self.dt = float(r[k.REPORT_DT])
        if self.graph_mode == "on":  # eager steps checked before their forces (forces_phase)
            self.check(int(r[k.REPORT_NONFINITE]), int(r[k.REPORT_OUTSIDE]))
        position = r[k.REPORT_POSITION_ITERATIONS]
        error = r[k.REPORT_POSITION_ERROR] if position > 0 else r[k.REPORT_DENSITY_ERROR]
        return StepInfo(dt=self.dt, pressure_iterations=int(r[k.REPORT_DENSITY_ITERATIONS]), density_error=float(error),
                        divergence_iterations=int(r[k.REPORT_DIVERGENCE_ITERATIONS]), position_iterations=int(position))

    def solve_history(self) -> dict:
        """What the next step takes from earlier ones besides the state (the solves' last dt), for checkpoints."""
        return {}

    def restore_history(self, dt: float, history: dict) -> None:
        """Set the last step's dt [s] and `solve_history` (a resumed checkpoint)."""
        self.dt = float(dt)
        self.dt_array.assign(np.array([self.dt], dtype=np.float64))
        self.step_graph.invalidate()  # the captured step took the old history's branches

    def state_dict(self) -> dict:
        """What a checkpoint keeps of the solver: {"name", "dt" (the last step's [s]), "last_dt" (`solve_history`)}."""
        return {"name": self.name, "dt": self.dt, "last_dt": self.solve_history()}

    def load_state_dict(self, d: dict) -> None:
        """Restore what `state_dict` returned (the fields are the Simulation's)."""
        self.restore_history(float(d["dt"]), d.get("last_dt") or {})

    def write_report(self) -> None:
        """report <- dt, the step's stats and the solves' iterations and errors (the last launch of `advance`)."""
        once(wp.launch, step_report_kernel, dim=1, inputs=[self.dt_array, self.stats, self.solves], outputs=[self.report], device=self.model.device)


def check_blow_up(bad: int, outside: int) -> None:
    """Raise SimulationError when particles went non-finite or far outside the domain."""
    if bad:
        raise SimulationError(f"{bad} particle(s) have non-finite position or velocity (NaN/inf); try a smaller dt_max or cfl")
    if outside:
        raise SimulationError(f"{outside} particle(s) left the domain by more than ten times its size; the run blew up (try a smaller dt_max or cfl)")


class FieldRefresh:
    """Neighbours, density and <curl v> at the current positions, for an output frame
    (`Simulation.refresh_fields`), captured and replayed like the step (`StepGraph`, with this object as
    its "solver"): launched eagerly, the search waits on the host twice per list and each split launch
    on a thread's wake-up (measured at 8,000 particles on two threads: 13.7 ms eagerly, 5.9 ms replayed).
    A replay whose lists overflow is redone eagerly, where they grow."""

    def __init__(self, solver):
        self.solver = solver
        self.model = solver.model
        self.timers = solver.timers
        self.report = solver.report
        self.reuse_lists = False
        self.curl = None
        self.always = wp.ones(1, dtype=int, device=solver.model.device)
        self.graph = StepGraph(self, solver.step_graph.mode)

    def refresh(self, state, curl: wp.array) -> None:
        """density and curl (vec3 array, one per fluid particle) <- their values at the current positions."""
        self.curl = curl
        self.graph.step(state)

    # --- the StepGraph interface (solvers/graph.py) -------------------------------------------
    def eager_step(self, state) -> None:
        s = self.solver
        s.update_neighbors(state)
        s.compute_density(state)
        self._curl(state)

    def capture_body(self, state) -> None:
        s = self.solver
        s.capture_search(state, self.always)
        run_if(s.search_ok, lambda: (s.compute_density(state), self._curl(state)))

    def build_grids(self, state) -> None:
        self.solver.build_grids(state)

    def fingerprint(self, state) -> tuple:
        return self.solver.fingerprint(state) + (self.curl.ptr,)

    def _curl(self, state) -> None:
        launch_particles(curl_field_kernel, self.model.fluid_count, [self.solver.ctx, state.velocity, state.density], [self.curl],
                         device=self.model.device)
