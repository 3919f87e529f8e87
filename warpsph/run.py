"""The run loop and its output: `run_simulation(sim, ...)` (behind `Simulation.run`) integrates a
`Simulation` to the end time and owns what a run writes: the USD frames (io/usd.py), the diagnostics
CSV rows (diagnostics.py), the checkpoints (io/checkpoint.py), the signal deferral that keeps a frame
whole (interrupts.py) and the `RunSummary`. The simulation state (stepping, fields, diagnostics of
the current state) stays in simulation.py."""
from __future__ import annotations

import os
import signal
import time as _time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import interrupts
from .diagnostics import DiagnosticsWriter, diagnostics_path
from .errors import OutputError, SimulationError, WarpsphError


_interrupt_deferred = interrupts.deferred  # a frame is written whole (interrupts.py)


@dataclass
class RunSummary:
    """What `Simulation.run` did: steps, wall seconds, frames, solver effort, worst density error."""

    steps: int = 0
    simulated_time: float = 0.0
    wall_seconds: float = 0.0
    frames: int = 0
    mean_pressure_iterations: float = 0.0
    mean_divergence_iterations: float = 0.0
    max_density_error: float = 0.0
    output: str | None = None
    diagnostics_path: str | None = None
    interrupted: bool = False
    signal: int = 0  # the signal that interrupted the run (signal.SIGINT for Ctrl-C), 0 if none
    checkpoint_path: str | None = None
    removed: int = 0  # particles removed for leaving the domain
    checkpoints: int = 0
    phase_seconds: dict = field(default_factory=dict)
    frames_dir: str | None = None  # the folder of the per-frame .vtp/.ply files (io/frames.py), None if none
    frame_files: int = 0
    surface: str | None = None  # the surface layer written during the run (`surface=`), if any
    surface_frames: int = 0
    surface_seconds: float = 0.0  # reconstruction + save, all frames [s]

    @property
    def surface_seconds_per_frame(self) -> float:
        return self.surface_seconds / max(self.surface_frames, 1)


def run_simulation(sim, end_time: float | None = None, output=None, *, fps: float | None = None, ascii: bool | None = None,
                   progress=None, diagnostics: bool | None = None, checkpoint_every: int | None = None,
                   checkpoint=None, surface=None) -> RunSummary:
    """`Simulation.run` (its docstring says what the arguments do): a `Runner` for `sim`, run once."""
    return Runner(sim).run(end_time, output, fps=fps, ascii=ascii, progress=progress, diagnostics=diagnostics,
                           checkpoint_every=checkpoint_every, checkpoint=checkpoint, surface=surface)


class Runner:
    """Runs one `Simulation` to an end time, writing its frames, CSV rows and checkpoints."""

    def __init__(self, sim):
        self.sim = sim
        self.frame_files = None  # io/frames.FrameFilesWriter of the run's vtp/ply files, if any
        self.surface_writer = None  # io.surface.SurfaceWriter of `run(surface=...)`

    def run(self, end_time: float | None = None, output=None, *, fps: float | None = None, ascii: bool | None = None,
            progress=None, diagnostics: bool | None = None, checkpoint_every: int | None = None,
            checkpoint=None, surface=None) -> RunSummary:
        """See `Simulation.run`."""
        sim = self.sim
        end = float(end_time if end_time is not None else sim.config.end_time)
        fps = float(fps if fps is not None else sim.config.fps)
        summary = RunSummary(output=str(output) if output else None)
        if checkpoint_every is not None:  # checked before any file is created
            if int(checkpoint_every) != checkpoint_every or checkpoint_every < 1:
                raise WarpsphError(f"--checkpoint-every: expected a whole number of frames >= 1, got {checkpoint_every!r}")
            if checkpoint is None and output is None:
                raise WarpsphError("--checkpoint-every: needs an output (the checkpoint is written beside it)")
            checkpoint = Path(checkpoint) if checkpoint is not None else Path(output).with_suffix(".checkpoint.npz")
            summary.checkpoint_path = str(checkpoint)
        surface = self._surface_path(surface, output)  # checked before any file is created
        writer, diag_writer = self._open_outputs(output, fps, ascii, diagnostics, summary)
        if surface is not None:
            self._open_surface(surface, output, fps, writer, diag_writer, summary)
        wall0 = _time.perf_counter()
        frame = int(round(sim.time * fps))
        first_frame = frame
        total_p = total_d = 0
        steps_start = sim.step_count
        failure = None
        try:
            self._emit_frame(frame, writer, diag_writer, summary)
            while sim.time < end - 1e-9 * max(end, 1.0):
                target = min((frame + 1) / fps, end)
                while sim.time < target - 1e-9 * max(target, 1.0):
                    info = sim.step(dt_limit=target - sim.time)
                    total_p += info.pressure_iterations
                    total_d += info.divergence_iterations
                    if progress is not None:
                        progress(sim)
                frame += 1
                sim.remove_outside()
                self._emit_frame(frame, writer, diag_writer, summary)
                last = not sim.time < end - 1e-9 * max(end, 1.0)
                if checkpoint_every is not None and ((frame - first_frame) % checkpoint_every == 0 or last):
                    with sim.timers.phase("output"), _interrupt_deferred():
                        sim.save_checkpoint(checkpoint, frame=frame, fps=fps)
                        summary.checkpoints += 1
        except KeyboardInterrupt as e:
            summary.interrupted = True
            summary.signal = getattr(e, "signum", signal.SIGINT)
        except OSError as e:
            failure = e
        finally:
            closing = self._close_outputs(writer, diag_writer, summary)
            failure = failure or closing
            summary.removed = sim.removed_count
            summary.steps = sim.step_count - steps_start
            summary.simulated_time = sim.time
            summary.wall_seconds = _time.perf_counter() - wall0
            summary.mean_pressure_iterations = total_p / max(summary.steps, 1)
            summary.mean_divergence_iterations = total_d / max(summary.steps, 1)
            summary.phase_seconds = dict(sim.timers.seconds)
        if failure is not None:
            if summary.surface and failure.filename is not None and Path(failure.filename) == Path(summary.surface):
                raise _output_error(failure, summary.surface, summary.surface_frames) from None
            raise _output_error(failure, output, summary.frames) from None
        return summary

    def _open_outputs(self, output, fps: float, ascii, diagnostics, summary: RunSummary):
        """(UsdWriter, DiagnosticsWriter) for `output`, either None; the CSV is created first (it fails
        fast on a directory in the way); a failure removes whatever was created and raises OutputError."""
        if output is None:
            return None, None
        from .io.usd import UsdWriter

        sim = self.sim
        want_diag = sim.scene.output.diagnostics if diagnostics is None else diagnostics
        diag_path = diagnostics_path(output)
        writer = diag_writer = None
        self.frame_files = None
        try:
            self.frame_files = self._open_frame_files(output, summary)
            if want_diag:
                diag_writer = DiagnosticsWriter(diag_path)
                summary.diagnostics_path = str(diag_path)
            writer = UsdWriter(output, fps=fps, dimension=sim.model.dimension, fluid_name=sim.scene.fluid.name,
                               particle_radius=sim.model.particle_radius, ascii=ascii,
                               metadata={"warpsph:surface": dict(sim.scene.output.surface)},
                               color_by=sim.scene.output.color_by, color_max=sim.scene.output.color_max,
                               precision=sim.scene.output.precision)
            self._write_walls(writer)
        except BaseException as e:
            self._discard_outputs(writer, diag_writer, output, self.frame_files)
            if isinstance(e, OSError):
                raise _output_error(e, output, 0) from None
            raise
        return writer, diag_writer

    def _surface_path(self, surface, output):
        """The surface layer to write during the run, or None: `surface` True (<output stem>.surface.usdc,
        never replacing a file there), a path (replaced), False, or None (the scene's
        output.surface.during_run, as True). SurfaceError for a 2D scene, no output or no pysplashsurf."""
        from .io.surface import SurfaceError, require_surface, surface_output_path

        sim = self.sim
        key = "--surface"
        if surface is None:
            surface, key = bool(sim.scene.output.surface.get("during_run", False)), "output.surface.during_run"
        if surface is False:
            return None
        if output is None:
            raise SurfaceError(sim.scene.path, key, "needs an output (the surface layer sublayers the particle file)")
        require_surface(sim.scene.path, sim.model.dimension, key)
        path = surface_output_path(output) if surface is True else Path(surface)
        if surface is True and path.is_file() and path.stat().st_size > 0:  # an empty file: a CLI reservation
            raise SurfaceError(path, key, "exists (warpsph run reserves a free name; pass the path to replace it)")
        if path.resolve() == Path(output).resolve():
            raise SurfaceError(path, key, "is the particle file itself")
        return path

    def _open_surface(self, path, output, fps: float, writer, diag_writer, summary: RunSummary) -> None:
        """Open the SurfaceWriter beside the particle file; a failure removes every output and raises."""
        from .io.surface import SurfaceWriter

        sim = self.sim
        params = {k: v for k, v in sim.scene.output.surface.items() if k != "during_run"}
        try:
            self.surface_writer = SurfaceWriter(path, output, fps=fps, fluid_name=writer.fluid_name,
                                                particle_radius=sim.model.particle_radius, params=params)
        except BaseException as e:
            self._discard_outputs(writer, diag_writer, output, self.frame_files)
            if isinstance(e, OSError):
                raise _output_error(e, path, 0) from None
            raise
        summary.surface = str(path)

    def _close_outputs(self, writer, diag_writer, summary: RunSummary) -> OSError | None:
        """Close both files (a signal during the close is held, then ends the run as interrupted); a
        run that wrote no frame removes them. Returns the OSError of a close that failed, else None."""
        try:
            with _interrupt_deferred():
                if summary.frames == 0 and summary.output:
                    self._discard_outputs(writer, diag_writer, summary.output, self.frame_files)
                    self._discard_surface(summary)
                    return
                try:
                    if writer is not None:
                        writer.close()  # .usdc: the merge of the chunks; on failure the file reads them
                finally:
                    try:
                        if diag_writer is not None:
                            diag_writer.close()
                    finally:
                        self._close_surface(summary)
        except KeyboardInterrupt as e:
            summary.interrupted = True
            summary.signal = summary.signal or getattr(e, "signum", signal.SIGINT)
        except OSError as e:  # e.g. no room for the merge: every frame stays readable through the clips
            return e
        return None

    def _open_frame_files(self, output, summary: RunSummary):
        """The FrameFilesWriter of output.formats' vtp/ply into <stem>.frames/ (created if absent), or None."""
        from .io.frames import FRAME_FORMATS, FrameFilesWriter, frames_dir, require_meshio

        formats = [f for f in self.sim.scene.output.formats if f in FRAME_FORMATS]
        if not formats:
            return None
        require_meshio(formats)
        folder = frames_dir(output)
        folder.mkdir(exist_ok=True)
        summary.frames_dir = str(folder)
        frame_files = FrameFilesWriter(folder, Path(output).stem, formats)
        frame_files.remove_private_files()
        return frame_files

    def _close_surface(self, summary: RunSummary) -> None:
        """Close the surface layer (its merge), or remove it when it holds no frame."""
        sw = self.surface_writer
        if sw is None:
            return
        if sw.frames_written == 0:
            self._discard_surface(summary)
            return
        self.surface_writer = None
        sw.close()

    def _discard_surface(self, summary: RunSummary) -> None:
        sw, self.surface_writer = self.surface_writer, None
        if sw is not None:
            sw.discard()
            summary.surface = None

    @staticmethod
    def _discard_outputs(writer, diag_writer, output, frame_files=None) -> None:
        """Close and remove the files a run created (it wrote no frame); an empty frames folder goes too."""
        if frame_files is not None:
            frame_files.remove_private_files()
            try:
                frame_files.folder.rmdir()
            except OSError:
                pass
        if diag_writer is not None:
            diag_writer.close()
            _remove(diag_writer.path)
        if writer is not None:
            writer.discard()  # nothing to save: the file, its clips folder and the private files go
            _remove(output)

    def _write_walls(self, writer) -> None:
        """Walls and obstacles as meshes where the resting fluid's spheres touch them, not at the scene's
        planes and meshes (boundary.lattice.exported_box, boundary.mesh.exported_obstacle_vertices;
        docs/surfaces.md)."""
        from .boundary.lattice import exported_box, exported_wall_shift

        sim = self.sim
        d, spacing = sim.model.dimension, 2.0 * sim.model.particle_radius
        for g in sim.model.boundary_groups:
            if g.mesh is not None:
                from .boundary.mesh import exported_obstacle_vertices  # (trimesh: only for scenes with meshes)

                vertices = exported_obstacle_vertices(g.mesh, sim.model.particle_radius, inside=g.inside)
                writer.add_mesh_obstacle(g.name, vertices, g.mesh.faces, inside=g.inside)
            else:
                lo, hi = exported_box(g.lo, g.hi, g.faces, inside=g.inside, dimension=d,
                                      shift=exported_wall_shift(spacing, g.layers, d))
                writer.add_box_wall(g.name, lo, hi, inside=g.inside, faces=g.faces, velocity=g.velocity)
        if sim.scene.output.boundary_particles and sim.model.boundary_count:
            writer.add_boundary_points("particles", sim.model.boundary_position.numpy(), 2.0 * sim.model.particle_radius)

    def _exported(self, f: dict) -> dict:
        """The per-particle arrays of output.primvars by primvar name, from the frame's fields `f`."""
        sim = self.sim
        arrays = {"velocity": f["velocity"], "density": f["density"], "pressure": f["pressure"], "vorticity": f["vorticity"],
                  "vorticityMagnitude": np.linalg.norm(f["vorticity"], axis=1)}
        for pf in sim._plugin_fields:
            if pf.primvar is not None:
                arrays[pf.primvar] = f[pf.name]
        wanted = sim.scene.output.primvars
        return arrays if "all" in wanted else {name: arrays[name] for name in arrays if name in wanted}

    def _write_usd_frame(self, writer, frame: int, f: dict, arrays: dict) -> None:
        sim = self.sim
        for g in sim.model.boundary_groups:
            if g.moving:
                writer.set_obstacle_transform(g.name, frame, g.transform(sim.time))
        primvars = {k: v for k, v in arrays.items() if k != "velocity"}  # velocity: the Points' velocities attribute
        writer.write_frame(frame, positions=f["position"], velocities=arrays.get("velocity"), ids=f["id"], primvars=primvars)

    def _write_frame_files(self, frame: int, f: dict, arrays: dict) -> None:
        """The frame's .vtp/.ply files: positions, the exported arrays (float16 values with precision "half") and id."""
        half = self.sim.scene.output.precision == "half"
        with np.errstate(over="ignore"):  # beyond half's range: inf, as in the USD (which warns once)
            values = {k: np.asarray(v, dtype=np.float16 if half else np.float32) for k, v in arrays.items()}
        self.frame_files.write(frame, np.asarray(f["position"], dtype=np.float32), {**values, "id": f["id"]})

    def _emit_frame(self, frame: int, writer, diag_writer, summary: RunSummary) -> None:
        sim = self.sim
        with _interrupt_deferred():
            with sim.timers.phase("output"):
                d, f = sim.record_frame(frame)
                summary.max_density_error = max(summary.max_density_error, d["max_density_error"])
                if diag_writer is not None:
                    diag_writer.write(d)
                if writer is not None:
                    try:
                        arrays = self._exported(f)
                        if self.frame_files is not None:
                            self._write_frame_files(frame, f, arrays)
                        self._write_usd_frame(writer, frame, f, arrays)
                    except OSError:
                        if diag_writer is not None:
                            diag_writer.drop_last()  # the CSV keeps one row per frame in the USD
                        raise
                    summary.frames += 1
                    summary.frame_files = self.frame_files.files_written if self.frame_files is not None else 0
            if writer is not None:
                self._write_surface_frame(frame, f, summary)
        if d["max_density_error"] > sim.config.max_density_error_abort and sim.step_count > 0:
            raise SimulationError(f"max density error {100 * d['max_density_error']:.1f} % exceeds "
                                  f"simulation.max_density_error_abort = {100 * sim.config.max_density_error_abort:.1f} %; "
                                  f"the run blew up (try a smaller dt_max or cfl)", step=sim.step_count, time=sim.time)


    def _write_surface_frame(self, frame: int, f: dict, summary: RunSummary) -> None:
        """Reconstruct and save the surface of the frame just written (after the particle frame, so the
        surface layer never holds a frame the particle file lacks)."""
        sw = self.surface_writer
        if sw is None:
            return
        with self.sim.timers.phase("surface"):
            sw.write_surface(frame, f["position"], f["velocity"])
        summary.surface_frames += 1
        summary.surface_seconds += sw.seconds[-1]


def _remove(path) -> None:
    try:
        os.unlink(path)
    except OSError:
        pass


def _output_error(e: OSError, output, frames: int) -> OutputError:
    """A one-line OutputError for an OSError of the writers: the file, 'output', the reason and what was kept."""
    reason = e.strerror or str(e)
    kept = f"; the {frames} frames written before it are kept" if frames else "; nothing was written"
    csv_file = e.filename is not None and str(e.filename).endswith(".diagnostics.csv")
    if e.filename is not None and str(e.filename).endswith(".checkpoint.npz"):
        return OutputError(e.filename, "--checkpoint-every", f"cannot write: {reason}{kept}")
    return OutputError(e.filename if csv_file else output, "output", f"cannot write: {reason}{kept}")
