"""Planning a wedge: the variants of one scene (the Cartesian product of the ``--vary`` values, TOML
values like ``--set``), each loaded and size-checked before anything starts, so a bad key or value in any
variant is one SceneError; the worker count; the reservation of every variant's output files and of
wedge.csv (nothing existing is replaced) and their release."""
from __future__ import annotations

import itertools
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import SceneError, WarpsphError

PROCESS_BYTES = 600e6
"""Memory [bytes] a worker process takes besides its scene (Python, Warp, USD, the kernels loaded): what
`default_workers` allows per process on top of the scene's estimate (measured RSS about 0.4 GB)."""

RESULT_COLUMNS = ("status", "reason", "steps", "simulated_time", "wall_seconds", "frames", "kinetic_energy",
                  "enstrophy", "max_density_error", "output", "diagnostics")
"""wedge.csv columns after `index` and the varied keys: status done / failed / interrupted, reason (one
line, failed and interrupted only), steps, simulated_time [s], wall_seconds [s] (in the worker, from the
scene load to the last file closed), frames written, kinetic_energy [J] and enstrophy [m^3/s^2] of the last
frame written, max_density_error: the worst frame's (fraction of rho0, as in `warpsph run`'s summary), the
variant's USD and diagnostics CSV (relative to wedge.csv's folder; empty where it wrote no frame)."""


@dataclass
class Variant:
    """One point of the wedge: `params` key -> value (parsed), `texts` key -> value as given, `overrides`
    what `warpsph run --set ... --end-time ...` would get; `memory` [bytes] its estimate; `outputs` its
    reserved files (cli.Outputs)."""

    index: int
    params: dict
    texts: dict
    overrides: list
    scene: object = None
    memory: float = 0.0
    outputs: object = None

    def task(self, scene_path: str, device: str) -> dict:
        """What a worker needs: plain values only (pickled to worker processes or a Dask cluster)."""
        return {"index": self.index, "scene": scene_path, "overrides": list(self.overrides), "device": device,
                "usd": str(self.outputs.usd), "csv": str(self.outputs.csv) if self.outputs.csv else ""}


@dataclass
class Wedge:
    """Validated variants of one scene; `csv` the reserved wedge.csv once `reserve_wedge` ran."""

    scene_path: Path
    keys: list
    variants: list
    output_dir: Path
    csv: Path | None = None
    results: dict = field(default_factory=dict)


# --- planning -------------------------------------------------------------------------------------------

def split_values(text: str) -> list[str]:
    """'V1,V2,...' split at the commas outside brackets, braces and quotes (so '[0,1],[1,0]' is two values)."""
    pieces, depth, quote, start, i = [], 0, None, 0, 0
    while i < len(text):
        c = text[i]
        if quote:
            if c == "\\" and quote == '"':
                i += 1
            elif c == quote:
                quote = None
        elif c in "\"'":
            quote = c
        elif c in "[{":
            depth += 1
        elif c in "]}":
            depth -= 1
        elif c == "," and depth == 0:
            pieces.append(text[start:i].strip())
            start = i + 1
        i += 1
    pieces.append(text[start:].strip())
    return pieces


def parse_vary(items, sets, path, *, end_time=None) -> list[tuple[str, list]]:
    """`--vary` items 'KEY=V1,V2,...' -> [(key, [(text, value), ...]), ...]; a SceneError names the key and
    the reason for an item without '=', an empty list or value, a key varied twice, or one also given by
    --set or --end-time."""
    from ..scene import _parse_value, _split_key

    fixed = {}
    for text in sets:
        if isinstance(text, str) and "=" in text:
            fixed[".".join(_split_key(text.partition("=")[0].strip(), path))] = "--set"
    if end_time is not None:
        fixed["simulation.end_time"] = "--end-time"
    out, seen = [], set()
    for item in items:
        key, eq, values = item.partition("=")
        key = key.strip()
        if not eq or not key:
            raise SceneError(path, "--vary", f"expected KEY=V1,V2,..., got {item!r}")
        norm = ".".join(_split_key(key, path))
        if norm in seen:
            raise SceneError(path, key, "given to --vary twice (list all its values in one --vary)")
        if norm in fixed:
            raise SceneError(path, key, f"is both varied (--vary) and fixed ({fixed[norm]})")
        seen.add(norm)
        texts = split_values(values)
        if not values.strip():
            raise SceneError(path, key, "--vary: the list of values is empty")
        if any(not t for t in texts):
            raise SceneError(path, key, f"--vary: empty value in {values.strip()!r}")
        out.append((key, [(t, _parse_value(t)) for t in texts]))
    if not out:
        raise SceneError(path, "--vary", "give at least one --vary KEY=V1,V2,...")
    return out


def plan_wedge(scene_path, vary, sets=(), *, end_time=None, output_dir=".", check_memory_on="cpu") -> Wedge:
    """Expand and validate the wedge: every variant's scene loaded (SceneError for a bad key or value,
    naming the variant) and, with `check_memory_on` a device, size-checked against its memory."""
    from ..model import ModelBuilder
    from ..scene import load_scene

    path = Path(scene_path)
    axes = parse_vary(vary, sets, path, end_time=end_time)
    keys = [k for k, _ in axes]
    variants = []
    for index, combo in enumerate(itertools.product(*(vals for _, vals in axes))):
        texts = {k: t for k, (t, _) in zip(keys, combo)}
        params = {k: v for k, (_, v) in zip(keys, combo)}
        overrides = list(sets) + [f"{k}={t}" for k, t in texts.items()]
        if end_time is not None:
            overrides.append(f"simulation.end_time={end_time!r}")  # as cli._load
        try:
            scene = load_scene(path, overrides=overrides)
            builder = ModelBuilder(scene, check_memory_on or "cpu")
            estimate = builder.check_size() if check_memory_on else builder.estimate()
        except WarpsphError as e:
            raise WarpsphError(f"{e} (variant {index}: {_params_text(texts)})") from None
        variants.append(Variant(index, params, texts, overrides, scene, estimate.memory))
    return Wedge(path, keys, variants, Path(output_dir))


def _params_text(texts: dict) -> str:
    return ", ".join(f"{k}={t}" for k, t in texts.items())


def default_workers(variants, device: str = "cpu") -> int:
    """Local worker processes: one per GPU on CUDA; on the CPU as many as the usable cores and the available
    memory allow (each the largest variant's estimate plus PROCESS_BYTES), never more than the variants."""
    from ..model import available_memory

    if device.startswith("cuda"):
        import warp as wp

        return max(1, min(len(variants), wp.get_cuda_device_count()))
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    per = max(v.memory for v in variants) + PROCESS_BYTES
    memory = available_memory("cpu")
    by_memory = int(0.8 * memory // per) if math.isfinite(memory) else cores
    return max(1, min(len(variants), cores, by_memory))


def reserve_wedge(wedge: Wedge) -> None:
    """Reserve every variant's USD and diagnostics CSV as `warpsph run --output DIR/<scene>.<i>.<format>`
    does (a taken name moves on to the next free one, with a line), then DIR/wedge.csv (or wedge.N.csv).
    On failure the files reserved so far are released again."""
    from ..cli import reserve_outputs

    stem = wedge.scene_path.stem
    try:
        for v in wedge.variants:
            name = wedge.output_dir / f"{stem}.{v.index}.{v.scene.output.format}"
            v.outputs = reserve_outputs(str(name), v.scene, overwrite=False,
                                        surface=bool(v.scene.output.surface.get("during_run")))  # run.py writes it
            if v.outputs.notice:  # every variant was built and checked before: say it now
                print(v.outputs.notice, file=sys.stderr)
        wedge.csv = _reserve_csv(wedge.output_dir)
    except BaseException:
        release(wedge)
        raise


def release(wedge: Wedge) -> None:
    """Remove the reserved files still empty (variants that wrote no frame, or never ran)."""
    for v in wedge.variants:
        if v.outputs is not None:
            v.outputs.release_unused()


def _reserve_csv(folder: Path) -> Path:
    from ..cli import _create_exclusive

    for k in range(10000):
        path = folder / ("wedge.csv" if k == 0 else f"wedge.{k}.csv")
        if _create_exclusive(path) is not None:
            if k:
                print(f"warpsph: {folder / 'wedge.csv'} exists; writing {path} instead", file=sys.stderr)
            return path
    raise WarpsphError(f"{folder / 'wedge.csv'}: --output-dir: no free name: wedge.1.csv to wedge.9999.csv exist")
