"""The `warpsph` command: run a scene, or print its resolved parameters (`info`).

Errors a user can cause print one line (`warpsph: error: ...`) and exit with status 2; an interrupted
run (Ctrl-C) keeps every frame written so far and exits with status 130.
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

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


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="warpsph", description="SPH fluid simulator on NVIDIA Warp (CPU or CUDA), writing USD animations.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    run = sub.add_parser("run", help="simulate a scene and write a USD animation")
    run.add_argument("scene", nargs="?", help=f"scene file (.toml); default: the shipped '{DEFAULT_SCENE}' scene")
    run.add_argument("--device", default="cpu", help="Warp device: cpu (default) or cuda:N")
    run.add_argument("--graph", choices=("auto", "on", "off"), default="auto",
                     help="capture the step into a graph and replay it (a CUDA graph on a GPU); auto: on a GPU and for CPU scenes that run on one thread")
    run.add_argument("--output", "-o", help="output .usdc or .usda (default: <scene name>.usdc in the current directory)")
    run.add_argument("--end-time", type=_positive_float("--end-time"), help="simulated seconds (overrides simulation.end_time)")
    run.add_argument("--fps", type=_positive_float("--fps"), help="output frames per second (overrides simulation.fps)")
    run.add_argument("--set", action="append", default=[], metavar="KEY.PATH=VALUE", help="override a scene value (repeatable)")
    run.add_argument("--overwrite", action="store_true", help="replace an existing output file instead of choosing a new name")
    run.add_argument("--quiet", "-q", action="store_true", help="no progress bar or summary")
    run.add_argument("--checkpoint-every", type=_positive_int("--checkpoint-every"), metavar="K",
                     help="save <output>.checkpoint.npz after every K frames and at the end (replaced each time)")
    run.add_argument("--resume", metavar="FILE", help="continue the run saved in checkpoint FILE (same scene): "
                     "frames go to a new output, numbered on from the checkpoint's frame")
    info = sub.add_parser("info", help="print a scene's resolved parameters and particle counts")
    info.add_argument("scene", nargs="?", help="scene file (.toml)")
    info.add_argument("--set", action="append", default=[], metavar="KEY.PATH=VALUE", help="override a scene value (repeatable)")
    sub.add_parser("scenes", help="list the scenes shipped with warpsph")
    return p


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


def choose_output(requested: str | None, scene, *, overwrite: bool) -> Path:
    """The output path: never silently replaces an existing file (a free numbered name is chosen)."""
    from .errors import WarpsphError

    text = requested or scene.output.path or f"{Path(scene.path).stem}.{scene.output.format}"
    path = Path(text)
    if path.suffix not in (".usdc", ".usda", ".usd"):
        raise WarpsphError(f"--output: {text}: the output must end in .usdc, .usda or .usd")
    if path.is_dir():
        raise WarpsphError(f"--output: {text}: is a directory")
    if path.exists() and not overwrite:
        for k in range(1, 10000):
            candidate = path.with_name(f"{path.stem}.{k}{path.suffix}")
            if not candidate.exists():
                print(f"warpsph: {path} exists; writing {candidate} instead (--overwrite replaces it)", file=sys.stderr)
                return candidate
    return path


def _load(args):
    from .scene import load_scene

    overrides = list(args.set)
    if getattr(args, "end_time", None) is not None:
        overrides.append(f"simulation.end_time={args.end_time!r}")
    if getattr(args, "fps", None) is not None:
        overrides.append(f"simulation.fps={args.fps!r}")
    return load_scene(resolve_scene_path(args.scene), overrides=overrides)


def cmd_info(args) -> int:
    from .model import ModelBuilder

    scene = _load(args)
    builder = ModelBuilder(scene)
    fluid, _ = builder.fluid_positions()
    boundary, _, _, groups = builder.boundary_particles()
    print(f"scene: {scene.path}")
    print(_format_dict(scene.to_dict()))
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
    scene = _load(args)
    output = choose_output(args.output, scene, overwrite=args.overwrite)
    from .simulation import Simulation

    sim = Simulation(scene, device=args.device, graph=args.graph)
    if args.resume:
        sim.load_checkpoint(args.resume)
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
        summary = sim.run(output=output, progress=progress, checkpoint_every=args.checkpoint_every)
    finally:
        if bar is not None:
            bar.close()
    if not args.quiet:
        status = "interrupted" if summary.interrupted else "done"
        print(f"warpsph: {status}: {summary.steps} steps, {summary.simulated_time:.4g} s simulated in {summary.wall_seconds:.1f} s wall "
              f"({summary.wall_seconds / max(summary.simulated_time, 1e-12):.2f} s per simulated s), "
              f"mean solver iterations {summary.mean_pressure_iterations:.1f} (divergence {summary.mean_divergence_iterations:.1f}), "
              f"max density error {100 * summary.max_density_error:.2f} % on {sim.device}, {_graph_summary(sim.solver, summary.steps)}"
              + (f", {summary.removed} particles removed for leaving the domain" if summary.removed else "") + "\n"
              f"warpsph: wrote {summary.frames} frames to {summary.output}"
              + (f" and diagnostics to {summary.diagnostics_path}" if summary.diagnostics_path else "")
              + (f"; checkpoint {summary.checkpoint_path}" if summary.checkpoints else ""))
    return 130 if summary.interrupted else 0


def _graph_summary(solver, steps: int) -> str:
    """How the steps ran: 'step graph: N of M steps replayed (K captures)' or 'no step graph'."""
    if solver.graph_replays == 0:
        return "no step graph"
    captures = f"{solver.graph_captures} capture" + ("s" if solver.graph_captures != 1 else "")
    return f"step graph: {solver.graph_replays} of {steps} steps replayed ({captures})"


def cmd_scenes(args) -> int:
    for name, path in shipped_scenes().items():
        print(f"{name}: {path}")
    return 0


def main(argv=None) -> int:
    from .errors import WarpsphError

    try:
        args = build_parser().parse_args(argv)
    except SystemExit as e:  # argparse: usage errors (2), --help (0)
        return int(e.code or 0)
    try:
        import warp as wp

        wp.config.log_level = wp.LOG_WARNING  # no banner or module-load lines on stdout
        return {"run": cmd_run, "info": cmd_info, "scenes": cmd_scenes}[args.command](args)
    except WarpsphError as e:
        print(f"warpsph: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("warpsph: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
