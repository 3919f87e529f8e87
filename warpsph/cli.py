"""The `warpsph` command: run a scene, run a wedge of its variants (`wedge`, wedge/), or print its resolved parameters (`info`).

Errors a user can cause print one line (`warpsph: error: <file>: <key>: <reason>`) and exit with status
2, leaving no file behind. A run stopped by SIGINT (Ctrl-C), SIGTERM or SIGHUP keeps every frame written
so far and exits with status 128 + the signal number (130, 143, 129); the handlers are installed
before the heavy imports, so a signal in the first second is not lost either (interrupts.py).
"""
from __future__ import annotations

import argparse
import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path

from . import interrupts

DEFAULT_SCENE = "splash_3d"
"""Scene `warpsph run` uses without arguments (shipped inside the package)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own errors: one line, status 2
        self.exit(2, f"warpsph: error: {message}\n")


def _positive_float(flag):
    def parse(text):
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{flag}: expected a number, got '{text}'") from None
        if not math.isfinite(value) or value <= 0:
            raise argparse.ArgumentTypeError(f"{flag}: must be a finite number > 0, got '{text}'")
        return value

    return parse


def _positive_int(flag):
    def parse(text):
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{flag}: expected a whole number, got '{text}'") from None
        if value < 1:
            raise argparse.ArgumentTypeError(f"{flag}: must be >= 1, got '{text}'")
        return value

    return parse


def _format_list(text):
    """--format: a comma list of usd, vtp, ply (no repeats) -> a list."""
    names = [t.strip() for t in text.split(",")]
    for name in names:
        if name not in ("usd", "vtp", "ply"):
            raise argparse.ArgumentTypeError(f"--format: unknown format '{name}' in '{text}'; use a comma list of usd, vtp, ply")
    if len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(f"--format: a format is repeated in '{text}'")
    if "usd" not in names:
        raise argparse.ArgumentTypeError(f"--format: '{text}' must include usd (the USD animation is always written; "
                                         f"vtp and ply go beside it)")
    return names


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="warpsph", description="SPH fluid simulator on NVIDIA Warp (CPU or CUDA), writing USD animations.")
    from . import __version__

    p.add_argument("--version", action="version", version=f"warpsph {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    run = sub.add_parser("run", help="simulate a scene and write a USD animation")
    run.add_argument("scene", nargs="?", help=f"scene file (.toml); default: the shipped '{DEFAULT_SCENE}' scene")
    run.add_argument("--device", default="auto", help="Warp device: auto (default: the first CUDA device, else cpu), cpu or cuda:N")
    run.add_argument("--format", type=_format_list, metavar="usd,vtp,ply", help="files to write (comma list; default: "
                     "output.formats, usd): the USD animation and per-frame <stem>.frames/<stem>.NNNN.vtp (ParaView) / .ply (Houdini)")
    run.add_argument("--graph", choices=("auto", "on", "off"), default="auto",
                     help="capture the step into a graph and replay it (a CUDA graph on a GPU); auto: on a GPU and on the CPU (one graph per thread)")
    run.add_argument("--output", "-o", help="output .usdc or .usda (default: <scene name>.usdc in the current directory)")
    run.add_argument("--end-time", type=_positive_float("--end-time"), help="simulated seconds (overrides simulation.end_time)")
    run.add_argument("--fps", type=_positive_float("--fps"), help="output frames per second (overrides simulation.fps)")
    run.add_argument("--set", action="append", default=[], metavar="KEY.PATH=VALUE", help="override a scene value (repeatable)")
    run.add_argument("--overwrite", action="store_true", help="replace an existing output file instead of choosing a new name")
    run.add_argument("--quiet", "-q", action="store_true", help="no progress bar or summary")
    run.add_argument("--surface", action="store_true", help="also reconstruct the surface mesh of every frame during the run into "
                     "<output stem>.surface.usdc (as `warpsph surface`; 3D, the 'surface' extra; output.surface.during_run)")
    run.add_argument("--checkpoint-every", type=_positive_int("--checkpoint-every"), metavar="K",
                     help="save <output>.checkpoint.npz after every K frames and at the end (replaced each time)")
    run.add_argument("--resume", metavar="FILE", help="continue the run saved in checkpoint FILE (same scene): "
                     "frames go to a new output, numbered on from the checkpoint's frame")
    info = sub.add_parser("info", help="print a scene's resolved parameters and particle counts")
    info.add_argument("scene", nargs="?", help="scene file (.toml)")
    info.add_argument("--set", action="append", default=[], metavar="KEY.PATH=VALUE", help="override a scene value (repeatable)")
    sub.add_parser("scenes", help="list the scenes shipped with warpsph")
    _add_surface_parser(sub)
    _add_preview_parser(sub)
    wedge = sub.add_parser("wedge", help="run a scene over the product of parameter values (docs/wedges.md)")
    wedge.add_argument("scene", help="scene file (.toml) or the name of a shipped scene")
    wedge.add_argument("--vary", action="append", default=[], metavar="KEY.PATH=V1,V2,...",
                       help="values of one scene key (TOML, as --set); repeat for more keys: every combination runs")
    wedge.add_argument("--set", action="append", default=[], metavar="KEY.PATH=VALUE", help="override a scene value in every variant (repeatable)")
    wedge.add_argument("--output-dir", default=".", metavar="DIR",
                       help="folder of <scene>.<index>.usdc, their diagnostics and wedge.csv (default: the current one); "
                            "with --scheduler it must be visible to the workers at the same path")
    wedge.add_argument("--end-time", type=_positive_float("--end-time"), help="simulated seconds (overrides simulation.end_time)")
    wedge.add_argument("--workers", type=_positive_int("--workers"), metavar="N",
                       help="local worker processes (default: what the cores and memory allow; one per GPU with --device cuda)")
    wedge.add_argument("--scheduler", metavar="ADDRESS", help="run on this dask.distributed scheduler (tcp://host:port) "
                       "instead of local processes; needs pip install \"warpsph[cluster]\"")
    wedge.add_argument("--device", choices=("cpu", "cuda", "auto"), default="auto",
                       help="auto (default: cuda where there is a GPU, else cpu), cpu (one thread per variant) or cuda (one variant per GPU)")
    wedge.add_argument("--contact-sheet", metavar="SHEET.png",
                       help="render every variant's last frame (as `warpsph preview`) into one grid PNG, in variant order")
    wedge.add_argument("--quiet", "-q", action="store_true", help="no progress bar or summary table")
    return p


def _add_preview_parser(sub) -> None:
    pre = sub.add_parser("preview", help="render one frame of a run to a PNG, or frames to a GIF/MP4 (Warp kernels, CPU or CUDA)")
    pre.add_argument("input", metavar="RUN.usdc", help="particle file, or with --surface the surface layer of `warpsph surface`")
    pre.add_argument("--output", "-o", required=True, help="image file (.png), or animation (.gif, .mp4; the 'preview' extra)")
    pre.add_argument("--frame", type=float, metavar="N", help="frame number of a .png (default: the last frame)")
    pre.add_argument("--frames", metavar="A:B", help="frame numbers A to B of a .gif/.mp4, both included (either may be left out; default: all)")
    pre.add_argument("--fps", type=_positive_float("--fps"), help="frames per second of a .gif/.mp4 (default: the run's)")
    pre.add_argument("--surface", action="store_true", help="render the surface mesh instead of the particles")
    pre.add_argument("--width", type=_positive_int("--width"), default=640, help="image width in pixels (default 640)")
    pre.add_argument("--height", type=_positive_int("--height"), default=480, help="image height in pixels (default 480)")
    pre.add_argument("--device", default="auto", help="Warp device: auto (default: the first CUDA device, else cpu), cpu or cuda:N")
    pre.add_argument("--overwrite", action="store_true", help="replace an existing image instead of choosing a new name")
    pre.add_argument("--quiet", "-q", action="store_true", help="no summary line")


def cmd_preview(args) -> int:
    from .io.animation import ANIMATION_SUFFIXES
    from .io.preview import render_file

    out = Path(args.output)
    if out.suffix.lower() in ANIMATION_SUFFIXES:
        return _preview_animation(args, out)
    if out.suffix.lower() != ".png":
        raise _output_error(out, "the output must end in .png, .gif or .mp4")
    for flag, value in (("--frames", args.frames), ("--fps", args.fps)):
        if value is not None:
            raise _output_error(out, f"{flag} needs an animation (.gif or .mp4); a .png is one frame (--frame N)")
    from .warp_runtime import usable_device

    device = usable_device(args.device)
    outputs = reserve_file(out, overwrite=args.overwrite)
    try:
        summary = render_file(args.input, outputs.usd, frame=args.frame, surface=args.surface,
                              width=args.width, height=args.height, device=device)
    finally:
        outputs.release_unused()
    if not args.quiet:
        what = f"{summary.triangles} triangles" if args.surface else f"{summary.particles} particles"
        print(f"warpsph: preview: frame {summary.frame:g}, {what}, {args.width} x {args.height} in "
              f"{summary.seconds:.2f} s on {device}; wrote {outputs.usd}")
    return 0


def _preview_animation(args, out: Path) -> int:
    """`warpsph preview RUN.usdc --frames A:B -o X.gif|X.mp4`: one image per frame, one camera, a progress bar."""
    from .io.animation import check_writer
    from .io.preview import render_animation
    from .io.surface import SurfaceError, open_particles, parse_frames
    from .warp_runtime import usable_device

    device = usable_device(args.device)
    if args.frame is not None:
        raise SurfaceError(args.input, "--frame", "is for a .png; an animation takes --frames A:B")
    check_writer(out)
    frames = parse_frames(args.frames, open_particles(args.input).times, args.input)
    outputs = reserve_file(out, overwrite=args.overwrite)
    bar = None
    if not args.quiet:
        from tqdm import tqdm

        bar = tqdm(total=len(frames), unit="frame", file=sys.stderr, dynamic_ncols=True)
    try:
        summary = render_animation(args.input, outputs.usd, frames=frames, surface=args.surface, width=args.width,
                                   height=args.height, fps=args.fps, device=device,
                                   progress=bar.update if bar is not None else None)
    finally:
        if bar is not None:
            bar.close()
        outputs.release_unused()
    if not args.quiet:
        n = len(summary.frames)
        what = f"up to {summary.triangles} triangles" if args.surface else f"up to {summary.particles} particles"
        print(f"warpsph: preview: frames {summary.frames[0]:g} to {summary.frames[-1]:g} ({n} image{'s' * (n != 1)}, "
              f"{what}), {args.width} x {args.height} at {summary.fps:g} fps in {summary.seconds:.2f} s; wrote {outputs.usd}")
    return 0


def _add_surface_parser(sub) -> None:
    surf = sub.add_parser("surface", help="reconstruct a surface mesh per frame of a run (pysplashsurf; the 'surface' extra)")
    surf.add_argument("input", metavar="RUN.usdc", help="particle file written by `warpsph run`")
    surf.add_argument("--output", "-o", help="surface layer (.usdc/.usda; default: RUN.surface.usdc); it sublayers the particle file")
    surf.add_argument("--frames", metavar="A:B", help="frame numbers A to B, both included (either may be left out), or one frame N")
    surf.add_argument("--resolution", type=_positive_float("--resolution"), metavar="CUBE",
                      help="marching-cubes cell size in particle radii (output.surface.cube_size; default: as recorded in the run, else 0.5)")
    surf.add_argument("--smoothing-length", type=_positive_float("--smoothing-length"), metavar="H",
                      help="kernel smoothing length in particle radii (output.surface.smoothing_length)")
    surf.add_argument("--iso-threshold", type=_positive_float("--iso-threshold"), metavar="C",
                      help="colour-field level of the surface (output.surface.iso_threshold)")
    surf.add_argument("--overwrite", action="store_true", help="replace an existing output file instead of choosing a new name")
    surf.add_argument("--quiet", "-q", action="store_true", help="no progress bar or summary")


def shipped_scenes() -> dict[str, Path]:
    """Name -> path of the scenes shipped inside the package."""
    folder = Path(__file__).parent / "scenes"
    return {p.stem: p for p in sorted(folder.glob("*.toml"))}


def resolve_scene_path(arg: str | None) -> Path:
    """A scene argument: a file path, or the name of a shipped scene."""
    if arg is None:
        return shipped_scenes()[DEFAULT_SCENE]
    path = Path(arg)
    if not path.exists() and arg in shipped_scenes():
        return shipped_scenes()[arg]
    return path


@dataclass
class Outputs:
    """The USD and diagnostics CSV paths of a run; `created`: the empty files reserved for it, as
    (path, (st_dev, st_ino))."""

    usd: Path
    csv: Path | None
    created: tuple = ()
    notice: str = ""  # "warpsph: x exists; writing x.1 instead ...", said once the run has started
    frames: Path | None = None  # the folder of the per-frame files (io/frames.py), made for this run if reserved
    surface: Path | None = None  # the surface layer of `warpsph run --surface`, reserved with the others

    def release_unused(self) -> None:
        """Remove the reserved files that are still the empty placeholders created for this run (and an
        empty frames folder)."""
        if self.frames is not None:
            try:
                self.frames.rmdir()  # only when empty
            except OSError:
                pass
        for path, ident in self.created:
            try:
                st = os.stat(path)
                if (st.st_dev, st.st_ino) == ident and st.st_size == 0:
                    os.unlink(path)
            except OSError:
                pass


def _output_error(path, reason: str):
    from .errors import OutputError

    return OutputError(path, "--output", reason)


def _create_exclusive(path: Path):
    """Create `path` empty, atomically, only if no file of that name exists: its (st_dev, st_ino), or None."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    except FileExistsError:
        return None
    except OSError as e:
        raise _output_error(path, f"cannot create the file: {e.strerror}") from None
    st = os.fstat(fd)
    os.close(fd)
    return st.st_dev, st.st_ino


@dataclass
class _RunNames:
    """The names one run writes beside its USD: the diagnostics CSV and the surface layer (files reserved
    with O_EXCL), the frames folder (made exclusively), and the names that must not exist for the USD's
    name to be free (its clips folders, its checkpoint, written later by rename)."""

    usd: Path
    csv: Path | None
    surface: Path | None
    frames: Path | None
    checkpoint: Path | None

    @classmethod
    def of(cls, usd: Path, *, csv: bool, surface: bool, frames: bool, checkpoint: bool) -> "_RunNames":
        from .diagnostics import diagnostics_path
        from .io.frames import frames_dir
        from .io.surface import surface_output_path

        return cls(usd, diagnostics_path(usd) if csv else None, surface_output_path(usd) if surface else None,
                   frames_dir(usd) if frames else None, usd.with_suffix(".checkpoint.npz") if checkpoint else None)

    def files(self) -> list:
        return [p for p in (self.usd, self.csv, self.surface) if p is not None]

    def taken_if_present(self) -> list:
        clips = [p.with_name(p.name + ".clips") for p in (self.usd, self.surface) if p is not None]
        return clips + [p for p in (self.frames, self.checkpoint) if p is not None]


def reserve_outputs(requested: str | None, scene, *, overwrite: bool, surface: bool = False, checkpoint: bool = False) -> Outputs:
    """The output USD and its diagnostics CSV, reserved together before anything is built: both names
    are created empty with O_EXCL, so an existing file is never replaced and two runs started together
    never share a name. If either exists, the next free pair `name.N` is taken and a line says so.
    With `overwrite`, the requested names are used as they are (not directories). Stale private files of
    killed runs of these names are removed first. `surface`: the surface layer <name>.surface.usdc is
    reserved with them (a third name of the same `name.N`). `checkpoint`: a name whose checkpoint
    <name>.checkpoint.npz exists is passed over too (the run writes that file later, whole, by rename;
    an existing one, say a killed run's, is kept)."""
    from .io.frames import FRAME_FORMATS, clear_frame_files
    from .io.surface import surface_output_path
    from .io.usd import remove_stale_private_files

    if requested is not None and not requested.strip():
        raise _output_error("''", "the output path is empty")
    text = requested or scene.output.path or f"{Path(scene.path).stem}.{scene.output.format}"
    path = Path(text)
    if path.suffix not in (".usdc", ".usda", ".usd"):
        raise _output_error(text, "the output must end in .usdc, .usda or .usd")
    if path.is_dir():
        raise _output_error(text, "is a directory")
    blocker = next((p for p in path.parents if p.exists() and not p.is_dir()), None)
    if blocker is not None:
        raise _output_error(text, f"{blocker} is a file, not a folder")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise _output_error(text, f"cannot create the folder {path.parent}: {e.strerror}") from None
    remove_stale_private_files(path)
    if surface:
        remove_stale_private_files(surface_output_path(path))
    want_csv = scene.output.diagnostics
    want_frames = any(f in FRAME_FORMATS for f in scene.output.formats)

    def names_of(usd: Path) -> _RunNames:
        return _RunNames.of(usd, csv=want_csv, surface=surface, frames=want_frames, checkpoint=checkpoint)

    if overwrite:
        names = names_of(path)
        for file, what in ((names.csv, "the diagnostics file"), (names.surface, "the surface file")):
            if file is not None and file.is_dir():
                raise _output_error(file, f"{what} is a directory")
        if names.frames is not None:
            if names.frames.exists() and not names.frames.is_dir():
                raise _output_error(names.frames, "the frames folder is a file")
            if names.frames.is_dir():
                clear_frame_files(names.frames, path.stem)  # the frames of the run it replaces
        return Outputs(path, names.csv, frames=names.frames, surface=names.surface)
    for k in range(10000):
        names = names_of(path if k == 0 else path.with_name(f"{path.stem}.{k}{path.suffix}"))
        if any(p.exists() for p in names.taken_if_present()):
            continue  # a killed run's clips, another run's frame files or checkpoint
        created = []
        for file in names.files():
            ident = _create_exclusive(file)
            if ident is None:
                break
            created.append((file, ident))
        else:
            if names.frames is None or _mkdir_exclusive(names.frames):
                notice = ""
                if k:
                    first = names_of(path)
                    existing = [str(p) for p in (*first.files(), *first.taken_if_present()) if p.exists()] or [str(path)]
                    notice = (f"warpsph: {' and '.join(existing)} {'exist' if len(existing) > 1 else 'exists'}; writing "
                              f"{' and '.join(str(f) for f in names.files())} instead (--overwrite replaces it)")
                return Outputs(names.usd, names.csv, tuple(created), notice, names.frames, surface=names.surface)
        Outputs(names.usd, None, tuple(created)).release_unused()
    raise _output_error(text, "no free name: name.1 to name.9999 exist")


def _mkdir_exclusive(path: Path) -> bool:
    """Create the folder `path` (atomically, like O_EXCL): False if something of that name exists."""
    try:
        os.mkdir(path)
    except FileExistsError:
        return False
    except OSError as e:
        raise _output_error(path, f"cannot create the folder: {e.strerror}") from None
    return True


def reserve_file(requested: Path, *, overwrite: bool) -> Outputs:
    """One output file reserved like reserve_outputs (created empty with O_EXCL; `name.N` when taken;
    with `overwrite` the name as it is)."""
    from .io.usd import remove_stale_private_files

    path = Path(requested)
    if path.is_dir():
        raise _output_error(path, "is a directory")
    if not path.parent.is_dir():
        raise _output_error(path, f"no folder {path.parent}")
    remove_stale_private_files(path)
    if overwrite:
        return Outputs(path, None)
    for k in range(10000):
        candidate = path if k == 0 else path.with_name(f"{path.stem}.{k}{path.suffix}")
        ident = _create_exclusive(candidate)
        if ident is not None:
            if k:
                print(f"warpsph: {path} exists; writing {candidate} instead (--overwrite replaces it)", file=sys.stderr)
            return Outputs(candidate, None, ((candidate, ident),))
    raise _output_error(path, "no free name: name.1 to name.9999 exist")


def cmd_surface(args) -> int:
    import time

    import numpy as np

    from .io.surface import SurfaceError, open_particles, parse_frames, write_surface_layer

    particles = open_particles(args.input)
    frames = parse_frames(args.frames, particles.times, particles.path)
    params = dict(particles.surface)  # the run's [output.surface], then the flags
    for key, value in (("cube_size", args.resolution), ("smoothing_length", args.smoothing_length),
                       ("iso_threshold", args.iso_threshold)):
        if value is not None:
            params[key] = value
    inp = Path(args.input)
    requested = Path(args.output) if args.output else inp.with_name(f"{inp.stem}.surface.usdc")
    if requested.suffix not in (".usdc", ".usda", ".usd"):
        raise _output_error(requested, "the output must end in .usdc, .usda or .usd")
    if requested.resolve() == inp.resolve():
        raise SurfaceError(requested, "--output", "is the particle file itself")
    outputs = reserve_file(requested, overwrite=args.overwrite)
    bar = None
    if not args.quiet:
        from tqdm import tqdm

        bar = tqdm(total=len(frames), unit="frame", file=sys.stderr, dynamic_ncols=True)
    t0 = time.perf_counter()
    try:
        summary = write_surface_layer(particles, outputs.usd, frames=frames, params=params,
                                      progress=(lambda done, total: bar.update(1)) if bar is not None else None)
    finally:
        if bar is not None:
            bar.close()
        outputs.release_unused()
    if not args.quiet:
        ratio = summary.volume_ratio
        print(f"warpsph: surface: {summary.frames} frames in {time.perf_counter() - t0:.1f} s "
              f"({summary.seconds_per_frame:.3f} s per frame), {int(np.mean(summary.triangles)) if summary.triangles else 0} "
              f"triangles per frame, volume / N (2r)^3 {min(ratio):.3f} to {max(ratio):.3f}\n"
              f"warpsph: wrote {summary.output} (sublayers {particles.path})")
    return 0


def _load(args):
    from .scene import load_scene

    overrides = list(args.set)
    if getattr(args, "end_time", None) is not None:
        overrides.append(f"simulation.end_time={args.end_time!r}")
    if getattr(args, "fps", None) is not None:
        overrides.append(f"simulation.fps={args.fps!r}")
    if getattr(args, "format", None) is not None:
        overrides.append("output.formats=[" + ", ".join(f'"{f}"' for f in args.format) + "]")
    return load_scene(resolve_scene_path(args.scene), overrides=overrides)


def cmd_info(args) -> int:
    from .model import ModelBuilder

    scene = _load(args)
    builder = ModelBuilder(scene)
    estimate = builder.check_size()
    fluid, _ = builder.fluid_positions()
    boundary, _, _, groups = builder.boundary_particles()
    print(f"scene: {scene.path}")
    print(_format_dict(scene.to_dict()))
    print(f"estimate: {estimate.text()}")
    print(f"fluid particles: {len(fluid)}")
    print(f"boundary particles: {len(boundary)}" + "".join(f"\n  {g.name}: {g.stop - g.start}" for g in groups))
    return 0


def _format_dict(d: dict, prefix: str = "") -> str:
    lines = []
    for key, value in d.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            lines.append(_format_dict(value, name + "."))
        elif isinstance(value, list) and value and isinstance(value[0], dict):
            for i, item in enumerate(value):
                lines.append(_format_dict(item, f"{name}[{i}]."))
        else:
            lines.append(f"{name} = {value!r}")
    return "\n".join(line for line in lines if line)


def cmd_run(args) -> int:
    from .io.frames import require_meshio
    from .warp_runtime import usable_device

    scene = _load(args)
    require_meshio(scene.output.formats)
    args.device = usable_device(args.device)
    surface = args.surface or bool(scene.output.surface.get("during_run"))
    if surface:  # before any file or the simulation: 3D and pysplashsurf
        from .io.surface import require_surface

        require_surface(scene.path, scene.simulation.dimension, "--surface" if args.surface else "output.surface.during_run")
    outputs = reserve_outputs(args.output, scene, overwrite=args.overwrite, surface=surface, checkpoint=args.checkpoint_every is not None)
    try:
        return _run(args, scene, outputs.usd, outputs.notice, surface=outputs.surface or False)
    finally:
        outputs.release_unused()  # a run that failed before its first frame leaves no file


def _run(args, scene, output: Path, notice: str = "", surface=False) -> int:
    from .simulation import Simulation

    sim = Simulation(scene, device=args.device, graph=args.graph)
    if args.resume:
        sim.load_checkpoint(args.resume)
    if notice:  # after the set-up, so that a scene that cannot be built is one line, the error
        print(notice, file=sys.stderr)
    end = scene.simulation.end_time
    bar = None
    progress = None
    if not args.quiet:
        from tqdm import tqdm

        bar = tqdm(total=end, unit="sim s", bar_format="{l_bar}{bar}| {n:.3f}/{total:.3f} s [{elapsed}<{remaining}{postfix}]",
                   file=sys.stderr, dynamic_ncols=True)
        last = [sim.time]
        bar.update(sim.time)

        def progress(s):
            if s.step_count % 5 == 0 or s.time >= end:
                bar.update(s.time - last[0])
                last[0] = s.time
                rate = s.step_count / max(bar.format_dict["elapsed"], 1e-9)
                removed = f" ({s.removed_count} removed)" if s.removed_count else ""
                bar.set_postfix_str(f"{s.model.fluid_count} particles{removed}, {rate:.1f} steps/s", refresh=False)

    try:
        summary = sim.run(output=output, progress=progress, checkpoint_every=args.checkpoint_every, surface=surface)
    finally:
        if bar is not None:
            bar.close()
    if summary.interrupted and args.quiet:
        print(f"warpsph: interrupted by {interrupts.signal_name(summary.signal)}: wrote {summary.frames} frames to "
              f"{summary.output}" + (f" and diagnostics to {summary.diagnostics_path}" if summary.diagnostics_path else "")
              + (f", {summary.surface_frames} surface frames to {summary.surface}" if summary.surface else ""),
              file=sys.stderr)
    if not args.quiet:
        status = f"interrupted by {interrupts.signal_name(summary.signal)}" if summary.interrupted else "done"
        print(f"warpsph: {status}: {summary.steps} steps, {summary.simulated_time:.4g} s simulated in {summary.wall_seconds:.1f} s wall "
              f"({summary.wall_seconds / max(summary.simulated_time, 1e-12):.2f} s per simulated s), "
              f"mean solver iterations {summary.mean_pressure_iterations:.1f} (divergence {summary.mean_divergence_iterations:.1f}), "
              f"max density error {100 * summary.max_density_error:.2f} % on {sim.device}, {_graph_summary(sim.solver, summary.steps)}"
              + (f", {summary.removed} particles removed for leaving the domain" if summary.removed else "") + "\n"
              f"warpsph: wrote {summary.frames} frames to {summary.output}"
              + (f" and diagnostics to {summary.diagnostics_path}" if summary.diagnostics_path else "")
              + (f"; {summary.frame_files} frame files in {summary.frames_dir}" if summary.frames_dir else "")
              + (f"; checkpoint {summary.checkpoint_path}" if summary.checkpoints else "")
              + (f"\nwarpsph: surface: {summary.surface_frames} frames to {summary.surface} "
                 f"({summary.surface_seconds_per_frame:.3f} s per frame, sublayers {summary.output})" if summary.surface else ""))
    return 128 + summary.signal if summary.interrupted else 0


def _graph_summary(solver, steps: int) -> str:
    """How the steps ran: 'step graph: N of M steps replayed (K captures)' or 'no step graph'."""
    if solver.graph_replays == 0:
        return "no step graph"
    captures = f"{solver.graph_captures} capture" + ("s" if solver.graph_captures != 1 else "")
    return f"step graph: {solver.graph_replays} of {steps} steps replayed ({captures})"


def scene_description(path: Path) -> str:
    """The first comment line of a scene file, without the '#' (empty when it has none)."""
    try:
        with open(path, encoding="utf-8") as f:
            for line in f:
                if line.strip():
                    return line.strip()[1:].strip().rstrip(",;") if line.lstrip().startswith("#") else ""
    except OSError:
        pass
    return ""


def cmd_wedge(args) -> int:
    """`warpsph wedge`: validate every variant, reserve their files, run them (locally or on Dask), print
    the table. Exit 0, 1 if a variant failed, 128 + the signal if stopped (finished variants kept)."""
    from . import wedge as wedges
    from .errors import WarpsphError

    local = args.scheduler is None
    device = args.device
    if local and device != "cpu":
        import warp as wp

        if wp.get_cuda_device_count() == 0:
            if device == "cuda":
                raise WarpsphError("--device: cuda: no CUDA device on this machine (use cpu or auto)")
            device = "cpu"
        else:
            device = "cuda"
    memory_device = ("cuda:0" if device == "cuda" else "cpu") if local else None  # a cluster's memory is not ours to check
    plan = wedges.plan_wedge(resolve_scene_path(args.scene), args.vary, args.set, end_time=args.end_time,
                             output_dir=args.output_dir, check_memory_on=memory_device)
    workers = (args.workers or wedges.default_workers(plan.variants, device)) if local else None
    if args.contact_sheet is not None:  # checked before anything runs
        sheet_path = Path(args.contact_sheet)
        from .errors import OutputError

        if sheet_path.suffix.lower() != ".png":
            raise OutputError(sheet_path, "--contact-sheet", "the sheet must end in .png")
        if sheet_path.is_dir() or not sheet_path.parent.is_dir():
            raise OutputError(sheet_path, "--contact-sheet", "is a directory" if sheet_path.is_dir() else f"no folder {sheet_path.parent}")
    client = None if local else wedges.connect(args.scheduler)
    try:
        wedges.reserve_wedge(plan)
        try:
            if client is not None:
                wedges.check_shared(client, plan)
            if not args.quiet:
                where = f"{workers} local worker process" + ("es" if workers != 1 else "") if local else f"the Dask cluster at {args.scheduler}"
                print(f"warpsph: {len(plan.variants)} variants of {plan.scene_path.name} on {where} ({device}); "
                      f"table: {plan.csv}", file=sys.stderr)
            board = wedges.Board(plan, quiet=args.quiet)
            try:
                signum = (wedges.run_local(plan, board, workers=workers, device=device) if local
                          else wedges.run_dask(plan, board, client, device=device))
            finally:
                board.close()
        finally:
            wedges.release(plan)  # variants that wrote no frame leave no file
    finally:
        if client is not None:
            client.close()
    statuses = [board.rows.get(v.index, {}).get("status") for v in plan.variants]
    if not args.quiet:
        print(board.summary())
    if args.contact_sheet is not None and not signum:
        from .wedge.contact import contact_sheet

        sheet = reserve_file(Path(args.contact_sheet), overwrite=False)
        try:
            drawn = contact_sheet(plan, board.rows, sheet.usd, device=device if local else "cpu")
        finally:
            sheet.release_unused()
        print(f"warpsph: contact sheet of {drawn} of {len(plan.variants)} variants: {sheet.usd}", file=sys.stderr)
    print(f"warpsph: {statuses.count('done')} done, {statuses.count('failed')} failed, {statuses.count('interrupted')} interrupted "
          f"of {len(statuses)} variants; wrote {plan.csv}", file=sys.stderr)
    if signum:
        return 128 + signum
    return 1 if "failed" in statuses else 0


def cmd_scenes(args) -> int:
    scenes = shipped_scenes()
    width = max((len(n) for n in scenes), default=0)
    for name, path in scenes.items():
        print(f"{name:<{width}}  {scene_description(path)}".rstrip())
    return 0


def _import_runtime(progress: bool) -> None:
    """Load Warp, USD and the simulation modules up front (inside `interrupts.held()`: pxr's module
    set-up would catch a Ctrl-C raised in it), and tqdm when a progress bar will show, and start Warp quietly."""
    if progress:
        import tqdm  # noqa: F401

    import warp as wp

    from . import simulation, warp_runtime  # noqa: F401
    from .io import usd  # noqa: F401

    wp.config.log_level = wp.LOG_WARNING  # no banner or module-load lines on stdout
    warp_runtime.init()


def main(argv=None) -> int:
    previous = interrupts.install()  # before anything heavy is imported
    try:
        return _main(argv)
    except KeyboardInterrupt as e:  # also SIGTERM, SIGHUP (interrupts.Interrupted)
        print(f"warpsph: interrupted by {interrupts.signal_name(getattr(e, 'signum', 2))}", file=sys.stderr)
        return interrupts.exit_status(e)
    finally:
        interrupts.restore(previous)


def _main(argv) -> int:
    from .errors import WarpsphError

    with interrupts.held():
        try:
            args = build_parser().parse_args(argv)
        except SystemExit as e:  # argparse: usage errors (2), --help (0)
            return int(e.code or 0)
        if args.command in ("run", "info", "surface", "preview", "wedge"):
            _import_runtime(progress=not getattr(args, "quiet", False))
    try:
        return {"run": cmd_run, "info": cmd_info, "scenes": cmd_scenes, "surface": cmd_surface,
                "preview": cmd_preview, "wedge": cmd_wedge}[args.command](args)
    except WarpsphError as e:
        print(f"warpsph: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
