"""Simulation: builds Model, State and Solver from a Scene, steps it and reads its fields and diagnostics;
`run()` hands the run loop and its output (frames, CSV, checkpoints, RunSummary) to run.py."""
from __future__ import annotations

import math
import warnings

import numpy as np
import warp as wp

from .diagnostics import frame_diagnostics
from .errors import SimulationError, WarpsphError
from .forces import VORTICITY_METHODS
from .forces.base import plugin_fields
from .forces.viscosity import ForceViscosity
from .shifting import ParticleShifting
from .model import ModelBuilder
from .neighbors import cell_order
from .parallel import cpu_threads
from .run import RunSummary, run_simulation  # noqa: F401  (RunSummary re-exported: warpsph.simulation.RunSummary)
from .solvers import SOLVERS
from .solvers.base import GRAPH_MODES
from .timers import PhaseTimers
from . import warp_runtime


class Simulation:
    """A running simulation of one scene on one Warp device ("cpu" or "cuda:N").

    `step()` advances one adaptive time step; `run()` integrates to the end time writing frames;
    `fluid_numpy()` / `set_fluid_numpy()` read and script the particles in stable id order.
    graph: "on" captures the step into a graph once and replays it (a CUDA graph on a GPU; on the CPU
    Warp's recorded CPU graphs, one per thread, replayed together (parallel.py); the results of the
    eager steps bit for bit, with fewer launches and host waits), "off" launches every kernel from
    Python. "auto" (default) is "on" on a GPU with CUDA 12.4+ and on the CPU.
    """

    def __init__(self, scene, device: str = "cpu", *, profile: bool = False, graph: str = "auto"):
        warp_runtime.init()
        try:
            self.device = str(wp.get_device(warp_runtime.resolve_device(device)))
        except Exception as e:  # warp raises plain RuntimeError/ValueError for unknown devices
            raise WarpsphError(f"--device: cannot use device '{device}': {e}") from None
        cpu_threads()  # a malformed WARPSPH_CPU_THREADS fails here, before any work
        if graph not in GRAPH_MODES:
            raise WarpsphError(f"--graph: expected one of {', '.join(GRAPH_MODES)}, got {graph!r}")
        if graph == "on" and wp.get_device(self.device).is_cuda and not wp.is_conditional_graph_supported():
            raise WarpsphError(f"--graph on: the captured step loops on the device (conditional graph nodes), which needs "
                               f"a CUDA 12.4+ driver and Warp built with CUDA 12.4+; use --graph off on {self.device}")
        self.scene = scene
        self.config = scene.simulation
        self.timers = PhaseTimers(self.device, synchronize=profile)
        self.model, self.state = ModelBuilder(scene, self.device).finalize()
        if self.model.fluid_count == 0:
            raise WarpsphError(f"{scene.path}: fluid_blocks: the scene holds no fluid particles")
        self._graph = graph
        self._build_solver()
        self.time = 0.0
        self.step_count = 0
        self.frame_diagnostics: list[dict] = []
        self.removed_count = 0  # particles removed for leaving the domain (`remove_outside`)
        self._iterations = [0, 0, 0]  # steps, pressure iterations, divergence iterations since the last frame
        self._edits = 0  # position or order changes besides steps (set_fluid_numpy, reorder, checkpoint load)
        self._lists_built_at = None  # (step_count, _edits) when refresh_fields built the solver's lists
        dom, ext = scene.domain, np.asarray(scene.domain.max) - np.asarray(scene.domain.min)
        margin = dom.removal_margin * float(ext[:self.model.dimension].max())
        keep = [not dom.periodic[a] and a < self.model.dimension for a in range(3)]
        self._removal_lo = np.where(keep, np.asarray(dom.min) - margin, -np.inf)
        self._removal_hi = np.where(keep, np.asarray(dom.max) + margin, np.inf)
        # speeds a particle can reach by falling through the domain and its margin, plus the fastest start and
        # wall; a leaving particle three times faster than that was thrown out by a blow-up
        fall = math.sqrt(2.0 * float(np.linalg.norm(self.config.gravity)) * (float(ext.max()) + 2.0 * margin))
        start = float(np.linalg.norm(self.state.velocity.numpy(), axis=1).max())
        walls = max([float(np.linalg.norm(w.velocity)) for w in scene.walls] +
                    [float(np.linalg.norm(o.linear_velocity)) + float(np.linalg.norm(o.angular_velocity)) * float(ext.max())
                     for o in scene.obstacles] + [0.0])
        self._removal_speed = 3.0 * (fall + start + walls)

    def _build_solver(self) -> None:
        """Force plug-ins and the solver for the current model and state (again after `remove_outside`)."""
        scene, graph = self.scene, self._graph
        fluid = scene.fluid
        forces = []
        self.vorticity = None
        method = VORTICITY_METHODS[fluid.vorticity]
        if method.name != "none":
            self.vorticity = method(self.model, self.state, fluid.vorticity_options)
        methods = [self.vorticity] if self.vorticity is not None else []
        added = sum(p.added_viscosity for p in methods)  # (forces/base.py: added_viscosity)
        viscosity = ForceViscosity(viscosity=fluid.viscosity + added, xsph=fluid.xsph, operator=fluid.viscosity_operator)
        if viscosity.active():
            forces.append(viscosity)
        for plugin in methods:
            forces.append(plugin)
            for message in plugin.scene_warnings(fluid, scene.path):
                warnings.warn(message, stacklevel=2)
        self.force_plugins = list(forces)  # forces/base.py: their FIELDS are read, set and exported here
        self._plugin_fields = plugin_fields(forces)
        self.solver = SOLVERS[scene.solver.name](self.model, self.state, options=scene.solver.options, forces=forces,
                                                 config=self.config, timers=self.timers, graph=graph,
                                                 shifting=ParticleShifting(fluid.shifting, compression_threshold=1.05) if fluid.shifting > 0.0 else None)
        self._curl = wp.zeros(self.model.fluid_count, dtype=wp.vec3, device=self.device)

    def remove_outside(self) -> int:
        """Remove the particles farther outside the domain box than domain.removal_margin (non-periodic axes;
        domain.outside = "remove"; a leaving particle far faster than gravity and the walls allow is a blow-up):
        every state array is compacted to the particles kept (their order kept) and the solver rebuilt on them,
        so removed particles cost nothing. Returns how many were removed (also added to `removed_count`)."""
        if self.scene.domain.outside != "remove":
            return 0
        x = self.state.position.numpy()
        out = np.any((x < self._removal_lo) | (x > self._removal_hi), axis=1)
        removed = int(out.sum())
        if removed:
            speed = float(np.linalg.norm(self.state.velocity.numpy()[out], axis=1).max())
            if not speed <= self._removal_speed:  # (NaN too) a blow-up, not spray
                raise SimulationError(f"{removed} particle(s) left the domain at up to {speed:.3g} m/s, far above the "
                                      f"{self._removal_speed / 3:.3g} m/s that gravity and the walls can give; the run "
                                      f"blew up (try a smaller dt_max or cfl)", step=self.step_count, time=self.time)
            self._resize(np.flatnonzero(~out))
            self.removed_count += removed
        return removed

    def _resize(self, keep: np.ndarray) -> None:
        """Keep the particles at indices `keep` (live order) of every state field; rebuild the solver."""
        from .model import State

        if len(keep) == 0:
            raise SimulationError("every fluid particle left the domain", step=self.step_count, time=self.time)
        values = {name: arr.numpy()[keep] for name, arr in self.state.fields.items()}
        dtypes = {name: arr.dtype for name, arr in self.state.fields.items()}
        dt, history = self.solver.dt, self.solver.solve_history()
        old_graph = self.solver.step_graph
        self.model.fluid_count = len(keep)
        self.state = State(self.device)
        for name in ("position", "velocity", "density", "pressure", "particle_id"):
            self.state.add_field(name, wp.array(values[name], dtype=dtypes[name], device=self.device))
        self._build_solver()  # plug-ins and solver register their own fields again, sized to the new count
        for name, arr in self.state.fields.items():
            if name in values:
                arr.assign(wp.array(values[name], dtype=dtypes[name], device=self.device))
        self.solver.restore_history(dt, history)
        self.solver.step_graph.carry_counters(old_graph)  # the run's totals, across rebuilds
        self._edits += 1

    # --- stepping -----------------------------------------------------------------------------
    def step(self, *, dt_limit: float = math.inf):
        """Advance one adaptive step (at most dt_limit seconds); returns the solver's StepInfo."""
        interval = self.config.reorder_interval
        if interval and self.step_count % interval == 0:
            self._reorder()
        self.model.move_boundaries(self.time)  # kinematic obstacles at the start of the step
        # a frame's refresh_fields built the lists at exactly these positions: the step need not search again
        reuse = self._lists_built_at == (self.step_count, self._edits)
        self._lists_built_at = None
        try:
            info = self.solver.step(self.state, dt_limit=dt_limit, reuse_neighbors=reuse)
        except SimulationError as e:
            if e.step is None:
                raise SimulationError(e.reason, step=self.step_count, time=self.time) from None
            raise
        self.time += info.dt
        self.step_count += 1
        self._iterations[0] += 1
        self._iterations[1] += info.pressure_iterations
        self._iterations[2] += info.divergence_iterations
        return info

    def _reorder(self) -> None:
        with self.timers.phase("neighbors"):
            m = self.model
            perm = cell_order(self.state.position, lo=m.domain_lo, hi=m.domain_hi, cell=m.support_radius, device=self.device)
            self.state.reorder(perm)
            self._edits += 1

    # --- analysis -----------------------------------------------------------------------------
    def refresh_fields(self) -> None:
        """Recompute neighbours, density and <curl v> at the current positions (for output). The next step
        starts from these positions, so it reuses the lists instead of searching again, unless positions or
        order change first through set_fluid_numpy, a reorder or load_checkpoint (write `state` arrays
        directly only through those)."""
        self.model.move_boundaries(self.time)
        self.solver.field_refresh.refresh(self.state, self._curl)  # (captured and replayed like the step)
        self._lists_built_at = (self.step_count, self._edits)

    def _order(self) -> np.ndarray:
        return np.argsort(self.state.particle_id.numpy(), kind="stable")

    def fluid_numpy(self, *, refresh: bool = True) -> dict[str, np.ndarray]:
        """Fluid arrays in particle-id order: position [m] (n,3), velocity [m/s] (n,3), density [kg/m^3] (n,),
        pressure [Pa] (n,), mass [kg] (n,), id (n,), vorticity = <curl v> [1/s] (n,3) and the force plug-ins'
        FIELDS (forces/base.py, e.g. a spin field). `refresh` recomputes density and curl first."""
        if refresh:
            self.refresh_fields()
        order = self._order()
        st = self.state
        out = {
            "position": st.position.numpy()[order].astype(np.float64),
            "velocity": st.velocity.numpy()[order].astype(np.float64),
            "density": st.density.numpy()[order].astype(np.float64),
            "pressure": st.pressure.numpy()[order].astype(np.float64),
            "mass": np.full(self.model.fluid_count, self.model.particle_mass),
            "id": st.particle_id.numpy()[order].astype(np.int64),
            "vorticity": self._curl.numpy()[order].astype(np.float64),
        }
        for pf in self._plugin_fields:
            out[pf.name] = st.fields[pf.name].numpy()[order].astype(np.float64)
        return out

    def set_fluid_numpy(self, **arrays) -> None:
        """Overwrite fluid fields from arrays in particle-id order: velocity=(n,3) [m/s], position=(n,3) [m],
        and the force plug-ins' settable (n,3) FIELDS (forces/base.py)."""
        names = {"velocity": "velocity", "position": "position"}
        names.update({f.name: f.name for f in self._plugin_fields if f.settable})
        self._edits += 1
        if "position" in arrays:
            self._unwrap_last = None  # positions set anew: unwrapping starts again from them
        order = self._order()
        n = self.model.fluid_count
        for key, value in arrays.items():
            if key not in names or names[key] not in self.state.fields:
                raise WarpsphError(f"set_fluid_numpy: cannot set '{key}' (settable: {', '.join(k for k in names if names[k] in self.state.fields)})")
            a = np.asarray(value, dtype=np.float64)
            if a.shape != (n, 3) or not np.all(np.isfinite(a)):
                raise WarpsphError(f"set_fluid_numpy: '{key}' must be a finite array of shape ({n}, 3), got {a.shape}")
            field_ = self.state.fields[names[key]]
            cur = field_.numpy().copy()
            cur[order] = a
            field_.assign(wp.array(cur.astype(np.float32), dtype=wp.vec3, device=self.device))

    def save_checkpoint(self, path, *, frame: int | None = None, fps: float | None = None):
        """Save every state field (in the live order), the clock and the solver history to a .npz;
        `load_checkpoint` resumes it bit for bit (io/checkpoint.py)."""
        from .io.checkpoint import save_checkpoint

        return save_checkpoint(self, path, frame=frame, fps=fps)

    def load_checkpoint(self, path) -> dict:
        """Resume from a checkpoint of the same scene written by `save_checkpoint`; returns its metadata."""
        from .io.checkpoint import load_checkpoint

        return load_checkpoint(self, path)

    def state_dict(self) -> dict:
        """Everything a resumed run needs, bit for bit: {"fields": {name: array} of every state field in the
        live (cell-reordered) order, "time" [s], "step_count" (sets the reorder phase), "fluid_count",
        "removed_count", "solver": `solver.state_dict()`} (io/checkpoint.py writes it)."""
        return {"fields": {name: arr.numpy() for name, arr in self.state.fields.items()}, "time": self.time,
                "step_count": self.step_count, "fluid_count": self.model.fluid_count, "removed_count": self.removed_count,
                "solver": self.solver.state_dict()}

    def load_state_dict(self, d: dict, *, where: str = "state") -> None:
        """Restore a `state_dict` of the same scene (the particle count may have shrunk by removals; the
        fields are assigned in place, so a captured step stays valid); WarpsphError, prefixed by `where`,
        when it does not match."""
        self._edits += 1
        removed = int(d.get("removed_count", 0))
        count, solver = int(d["fluid_count"]), d["solver"]["name"]
        if count + removed == self.model.fluid_count + self.removed_count and solver == self.solver.name \
                and count != self.model.fluid_count:
            self._resize(np.arange(count))  # particles had left the domain: the fields are overwritten below
        if count != self.model.fluid_count or solver != self.solver.name:
            raise WarpsphError(f"{where}: checkpoint of {count} particles ({solver}) does not match "
                               f"this simulation ({self.model.fluid_count} particles, {self.solver.name})")
        fields = d["fields"]
        missing = [name for name in self.state.fields if name not in fields]
        if missing:
            raise WarpsphError(f"{where}: checkpoint lacks fields {', '.join(missing)} (saved with another vorticity method?)")
        for name, arr in list(self.state.fields.items()):
            arr.assign(wp.array(fields[name], dtype=arr.dtype, device=self.device))
        self.time, self.step_count = float(d["time"]), int(d["step_count"])
        self.removed_count = removed
        self.solver.load_state_dict(d["solver"])
        self._edits += 1
        self._unwrap_last = None

    def _unwrap(self, position: np.ndarray) -> np.ndarray:
        """Positions (id order) continued across periodic boundaries since the first call: each call adds
        the minimum-image displacement since the previous one (a particle moves less than half a period
        between frames)."""
        period = np.asarray(self.model.period, dtype=np.float64)
        x = np.asarray(position, dtype=np.float64)
        if not np.any(period > 0.0):
            return x
        previous = getattr(self, "_unwrap_last", None)
        if previous is None or previous[0].shape != x.shape:
            self._unwrap_last = (x.copy(), x.copy())
            return x
        last, unwrapped = previous
        d = x - last
        safe = np.where(period > 0.0, period, 1.0)
        d = np.where(period > 0.0, d - safe * np.round(d / safe), d)
        unwrapped = unwrapped + d
        self._unwrap_last = (x.copy(), unwrapped)
        return unwrapped

    def diagnostics(self) -> dict:
        """Diagnostics of the current state (docs/methods.md), refreshed at the current positions."""
        f = self.fluid_numpy()
        extra = {}
        for plugin in self.force_plugins:  # forces/base.py: diagnostics_inputs
            extra.update(plugin.diagnostics_inputs(f))
        d = frame_diagnostics(mass=self.model.particle_mass, rest_density=self.model.rest_density,
                              position=self._unwrap(f["position"]), velocity=f["velocity"], density=f["density"], curl=f["vorticity"],
                              **extra)
        steps = max(self._iterations[0], 1)
        d.update(time=self.time, steps=self.step_count, dt=self.solver.dt, fluid_particles=self.model.fluid_count,
                 removed_particles=self.removed_count, removed_mass=self.removed_count * self.model.particle_mass,
                 mean_pressure_iterations=self._iterations[1] / steps, mean_divergence_iterations=self._iterations[2] / steps)
        return d, f

    def record_frame(self, frame: int) -> tuple[dict, dict]:
        """The diagnostics of frame `frame` at the current state (appended to `frame_diagnostics`, the solver
        iteration counts since the previous frame then start again) and the fluid arrays it was taken from."""
        d, f = self.diagnostics()
        self._iterations = [0, 0, 0]
        d["frame"] = frame
        self.frame_diagnostics.append(d)
        return d, f

    # --- running ------------------------------------------------------------------------------
    def run(self, end_time: float | None = None, output=None, *, fps: float | None = None, ascii: bool | None = None,
            progress=None, diagnostics: bool | None = None, checkpoint_every: int | None = None,
            checkpoint=None, surface=None) -> RunSummary:
        """Integrate to end_time [s] (scene default), writing a frame every 1/fps s to `output` (.usdc/.usda;
        None: no file; an existing file there is replaced) and the diagnostics CSV beside it. `progress(sim)`
        is called after every step. Ctrl-C (KeyboardInterrupt) ends the run with `interrupted` set and
        every frame so far kept. An output that cannot be written raises OutputError after closing the
        files: every frame before the failure stays readable, with as many CSV rows; a run that wrote
        no frame leaves no file.
        checkpoint_every K: after every K-th frame and the last one save a checkpoint to `checkpoint`
        (default <output>.checkpoint.npz), replaced each time; frames are numbered round(time * fps),
        so a run resumed from a checkpoint continues the numbers. The loop and the writers live in run.py.
        surface: also reconstruct every frame's surface mesh into a surface layer (io/surface.py) that
        sublayers `output`: True (<output stem>.surface.usdc), a path (replaced), False, or None (the
        scene's output.surface.during_run); needs a 3D scene and pysplashsurf (SurfaceError otherwise)."""
        return run_simulation(self, end_time, output, fps=fps, ascii=ascii, progress=progress, diagnostics=diagnostics,
                              checkpoint_every=checkpoint_every, checkpoint=checkpoint, surface=surface)


__all__ = ["Simulation", "RunSummary"]
