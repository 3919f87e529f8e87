"""Capture one solver step into a graph and replay it (`Simulation(graph=...)`).

A `StepGraph` belongs to one solver and knows nothing of its physics. It calls back into the solver
only through this interface (`SolverBase` implements it):

- `solver.eager_step(state)`: one step without a graph (neighbour search, then `advance`);
- `solver.capture_body(state)`: the launches the graph records (the device-side search at the lists'
  current sizes, then `advance` unless a list overflowed);
- `solver.build_grids(state)`: the hash grids the captured search reads, built before each replay;
- `solver.fingerprint(state)`: what a capture depends on besides array contents (`array_fingerprint`);
- `solver.report`: the step report (`common.REPORT_*` slots), read back once after a replay;
- `solver.timers`, `solver.model.device`, `solver.reuse_lists` (the step skips its search).

`step` returns the report as a numpy array when it read it back itself (a replay), or None when the
step ran eagerly and the report is still to be read.
"""
from __future__ import annotations

import warnings

import warp as wp

from ..parallel import replay_split, serial_launches, split_capture, split_threads
from .common import REPORT_OVERFLOW

GRAPH_MODES = ("auto", "on", "off")  # Simulation(graph=...): capture the step into a graph and replay it


def resolve_graph_mode(graph: str, device, fluid_count: int) -> str:
    """"on" or "off" for `graph` (one of GRAPH_MODES; ValueError otherwise). auto: on CUDA where conditional
    graph nodes are supported (CUDA 12.4+ for the solve loops); always on the CPU (a scene split over
    several threads captures one graph per thread; parallel.py)."""
    if graph not in GRAPH_MODES:
        raise ValueError(f"graph must be one of {', '.join(GRAPH_MODES)}, not {graph!r}")
    if graph != "auto":
        return graph
    if wp.get_device(device).is_cuda:
        return "on" if wp.is_conditional_graph_supported() else "off"
    return "on"


def array_fingerprint(values) -> tuple:
    """A capture's key: each Warp array by its address, anything else as itself."""
    return tuple(v.ptr if isinstance(v, wp.array) else v for v in values)


class StepGraph:
    """The capture/replay state of one solver: mode ("on"/"off"), the captured graph and its key, and the
    counters `captures`, `overflows` (replays skipped and redone eagerly because a neighbour list
    overflowed) and `replays` (steps done by a replay; an overflowed replay is not counted)."""

    def __init__(self, solver, mode: str):
        self.solver = solver
        self.mode = mode
        self.graph = None  # the captured step: a list of graphs, one per thread (one on CUDA and for small scenes)
        self.key = None
        self.capturing = False  # True while the step's launches are being recorded (no host reads then)
        self.captures = 0
        self.overflows = 0
        self.replays = 0

    def carry_counters(self, other: "StepGraph") -> None:
        """Continue the counters of `other` (the step graph of a solver this one replaces)."""
        self.captures, self.overflows, self.replays = other.captures, other.overflows, other.replays

    def invalidate(self) -> None:
        """Forget the captured step (its launches took branches that no longer hold)."""
        self.graph = self.key = None

    def step(self, state):
        """One step: eagerly, or by replaying the captured graph (capturing it first when the arrays are
        new: the first step with new arrays is eager, the next one is captured). See the module docstring."""
        s = self.solver
        if self.mode != "on":
            s.eager_step(state)
            return None
        key = s.fingerprint(state)
        if self.graph is None or key != self.key:
            if self.key != ("warm",) + key:  # first step, or arrays just moved: one eager step
                s.eager_step(state)
                self.graph, self.key = None, ("warm",) + s.fingerprint(state)
                return None
            if not self.capture(state):  # this Warp / driver cannot capture it: eager from now on
                s.eager_step(state)
                return None
        with s.timers.phase("step graph"):
            if not s.reuse_lists:  # (a reusing step queries no grid)
                s.build_grids(state)
            replay_split(self.graph)
            report = s.report.numpy()
        if report[REPORT_OVERFLOW] != 0.0:  # a neighbour list outgrew its arrays: nothing was stepped
            self.overflows += 1
            s.reuse_lists = False  # (a skipped search cannot overflow; search anyway)
            s.eager_step(state)  # grows the lists (new addresses: captured again two steps on)
            return None
        self.replays += 1
        return report

    def capture(self, state) -> bool:
        """Capture the whole step (after an eager step that compiled the kernels and sized every buffer);
        False (with a warning, and eager steps from now on) where the capture fails."""
        s = self.solver
        device = s.model.device
        threads = split_threads(s.model.fluid_count, device)
        graphs = []
        self.capturing = True
        try:
            with s.timers.paused():
                if threads == 1:
                    with serial_launches(), wp.ScopedCapture(device=device, force_module_load=False) as capture:
                        s.capture_body(state)
                    graphs.append(capture.graph)
                else:
                    for k in range(threads):
                        with split_capture(k, threads), wp.ScopedCapture(device=device, force_module_load=False) as capture:
                            s.capture_body(state)
                        graphs.append(capture.graph)
        except Exception as e:  # e.g. nested conditional nodes on an older driver; a capture runs nothing, so nothing changed
            warnings.warn(f"graph capture of the step failed on {device} ({type(e).__name__}: {e}); stepping without a graph",
                          RuntimeWarning, stacklevel=4)
            self.mode = "off"
            self.invalidate()
            return False
        finally:
            self.capturing = False
        self.graph, self.key = graphs, s.fingerprint(state)
        self.captures += 1
        return True
