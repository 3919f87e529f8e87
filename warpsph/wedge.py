"""Wedges (`warpsph wedge`): one scene run over the Cartesian product of parameter values.

`plan_wedge` expands `--vary KEY=V1,V2,...` (TOML values, like `--set`) into variants and loads and
size-checks every one before anything starts, so a bad key or value in any variant is one SceneError.
`reserve_wedge` reserves each variant's `DIR/<scene>.<index>.usdc` and diagnostics CSV (cli.reserve_outputs:
nothing existing is replaced) and `DIR/wedge.csv`. `run_local` runs the variants in worker processes
('spawn', one CPU thread each, or one GPU each), `run_dask` on a running dask.distributed cluster. Both
run `run_variant`: the Simulation(...).run(output=...) of `warpsph run` with the same overrides, with
WARPSPH_CPU_THREADS=1, so a variant's files equal that run's bit for bit. A variant that fails is a row
with its one-line reason; the others go on. A stop (Ctrl-C) sets a flag that the running variants check
after every step: they end as `warpsph run` does when interrupted (frames kept); variants not started
are not run.
"""
from __future__ import annotations

import csv
import io
import itertools
import math
import os
import signal
import sys
import time
import uuid
import warnings
from dataclasses import dataclass, field
from pathlib import Path

from . import interrupts
from .errors import SceneError, WarpsphError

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
    from .scene import _parse_value, _split_key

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
    from .model import ModelBuilder
    from .scene import load_scene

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
    from .model import available_memory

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
    from .cli import reserve_outputs

    stem = wedge.scene_path.stem
    try:
        for v in wedge.variants:
            name = wedge.output_dir / f"{stem}.{v.index}.{v.scene.output.format}"
            v.outputs = reserve_outputs(str(name), v.scene, overwrite=False)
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
    from .cli import _create_exclusive

    for k in range(10000):
        path = folder / ("wedge.csv" if k == 0 else f"wedge.{k}.csv")
        if _create_exclusive(path) is not None:
            if k:
                print(f"warpsph: {folder / 'wedge.csv'} exists; writing {path} instead", file=sys.stderr)
            return path
    raise WarpsphError(f"{folder / 'wedge.csv'}: --output-dir: no free name: wedge.1.csv to wedge.9999.csv exist")


# --- one variant (in a worker) --------------------------------------------------------------------------

def _one_line(text) -> str:
    return " ".join(str(text).split())


def run_variant(task: dict, stop=None, report=None) -> dict:
    """Run one variant as `warpsph run` would (WARPSPH_CPU_THREADS=1: one thread, bit for bit); never
    raises for the variant's own failure. `stop()` true ends it as an interrupted run after the current
    step (its frames kept); `report(index, time [s])` is called after every step. Returns the row values
    (RESULT_COLUMNS) plus `index` and `warnings` (one line each)."""
    os.environ["WARPSPH_CPU_THREADS"] = "1"
    out = {"index": task["index"], "status": "failed", "reason": "", "steps": 0, "simulated_time": 0.0,
           "wall_seconds": 0.0, "frames": 0, "kinetic_energy": math.nan, "enstrophy": math.nan,
           "max_density_error": math.nan, "output": task["usd"], "diagnostics": task["csv"], "warnings": []}
    start = time.perf_counter()
    sim = None
    summary = None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            if stop is not None and stop():
                out.update(status="interrupted", reason="not started (the wedge was stopped)")
                return out
            import warp as wp

            from . import warp_runtime
            from .scene import load_scene
            from .simulation import Simulation

            wp.config.log_level = wp.LOG_WARNING
            warp_runtime.init()
            device = task["device"]
            if device == "auto":
                device = "cuda" if wp.get_cuda_device_count() else "cpu"
            scene = load_scene(task["scene"], overrides=task["overrides"])
            sim = Simulation(scene, device=device)

            def progress(s):
                if stop is not None and stop():
                    raise interrupts.Interrupted(signal.SIGINT)
                if report is not None:
                    report(task["index"], s.time)

            summary = sim.run(output=task["usd"], progress=progress)
            out["status"] = "interrupted" if summary.interrupted else "done"
            if summary.interrupted:
                out["reason"] = f"interrupted by {interrupts.signal_name(summary.signal)}"
        except KeyboardInterrupt as e:
            out.update(status="interrupted", reason=f"interrupted by {interrupts.signal_name(getattr(e, 'signum', 2))}")
        except WarpsphError as e:
            out["reason"] = _one_line(e)
        except Exception as e:  # a bug, not the variant's input: still one line, the others go on
            out["reason"] = _one_line(f"{type(e).__name__}: {e}")
        finally:
            out["wall_seconds"] = time.perf_counter() - start
            if sim is not None:
                rows = sim.frame_diagnostics
                out.update(steps=sim.step_count, simulated_time=sim.time,
                           frames=summary.frames if summary is not None else len(rows))
                if rows:
                    out.update(kinetic_energy=rows[-1]["kinetic_energy"], enstrophy=rows[-1]["enstrophy"],
                               max_density_error=max(r["max_density_error"] for r in rows))
    out["warnings"] = [_one_line(w.message) for w in caught]
    return out


# --- local worker processes -------------------------------------------------------------------------

_worker = {}


def _worker_init(stop, queue, devices, counter) -> None:
    """A local worker: Ctrl-C is the parent's (it sets `stop`); one CPU thread; the next GPU of `devices`."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ["WARPSPH_CPU_THREADS"] = "1"
    with counter.get_lock():
        slot = counter.value
        counter.value += 1
    _worker.update(stop=stop, queue=queue, device=devices[slot % len(devices)] if devices else None)
    import warp as wp  # the imports and Warp's start-up once per process, not in each variant's wall time

    from . import simulation, warp_runtime  # noqa: F401
    from .io import usd  # noqa: F401

    wp.config.log_level = wp.LOG_WARNING
    warp_runtime.init()


def _local_task(task: dict) -> dict:
    queue = _worker["queue"]
    if _worker["device"]:
        task = dict(task, device=_worker["device"])
    queue.put(("start", task["index"], os.getpid()))
    last = [0.0]

    def report(index, t):
        now = time.monotonic()
        if now - last[0] > 0.25:
            last[0] = now
            queue.put(("time", index, t))

    return run_variant(task, stop=_worker["stop"].is_set, report=report)


def _failed(index: int, reason: str, status: str = "failed") -> dict:
    return {"index": index, "status": status, "reason": reason, "warnings": []}


def run_local(wedge: Wedge, board, *, workers: int, device: str = "cpu") -> int:
    """Run the reserved variants in `workers` spawned processes; `board` gets every event. Returns 0, or
    the signal number that stopped the wedge."""
    import multiprocessing as mp
    import queue as queues
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    ctx = mp.get_context("spawn")
    stop, events, counter = ctx.Event(), ctx.Queue(), ctx.Value("i", 0)
    devices = []
    if device.startswith("cuda"):
        import warp as wp

        devices = [f"cuda:{k}" for k in range(wp.get_cuda_device_count())]
    pids = {}

    def drain():
        while True:
            try:
                kind, index, value = events.get_nowait()
            except (queues.Empty, OSError, ValueError):
                return
            if kind == "start":
                pids[index] = value
                board.started(index)
            else:
                board.progress(index, value)

    def collect(f, index):
        if f.cancelled():
            return _failed(index, "not started (the wedge was stopped)", "interrupted")
        e = f.exception()
        if e is not None:
            return _failed(index, _one_line(f"worker process failed: {type(e).__name__}: {e}"))
        return f.result()

    executor = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init,
                                   initargs=(stop, events, devices, counter))
    futures = {executor.submit(_local_task, v.task(str(wedge.scene_path.resolve()), device)): v.index for v in wedge.variants}
    pending = set(futures)
    signum = 0
    killed = False
    try:
        try:
            while pending:
                done, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                drain()
                for f in done:
                    board.finished(collect(f, futures[f]))
        except KeyboardInterrupt as e:
            signum = getattr(e, "signum", signal.SIGINT)
            stop.set()  # the running variants stop after their current step
            board.stopping(signum)
            for f in list(pending):
                if f.cancel():
                    pending.discard(f)
                    board.finished(collect(f, futures[f]))
            try:
                while pending:
                    done, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                    drain()
                    for f in done:
                        board.finished(collect(f, futures[f]))
            except KeyboardInterrupt:  # a second signal: end the workers now
                killed = True
                for index, pid in pids.items():
                    if index not in board.rows:
                        try:
                            os.kill(pid, signal.SIGTERM)
                        except OSError:
                            pass
                for f in pending:
                    board.finished(_failed(futures[f], "killed by a second signal (its last frame may be cut)", "interrupted"))
    finally:
        executor.shutdown(wait=not killed, cancel_futures=True)
        events.close()
    return signum


# --- a Dask cluster ----------------------------------------------------------------------------------

CONNECT_TIMEOUT_S = 20.0
"""How long [s] `connect` tries to reach the scheduler."""


def connect(address: str, timeout: float | None = None):
    """A dask.distributed Client of the running scheduler at `address`; WarpsphError if dask is missing or
    the scheduler cannot be reached."""
    try:
        from distributed import Client
    except ImportError:
        raise WarpsphError("--scheduler: needs dask.distributed: pip install \"warpsph[cluster]\"") from None
    try:
        return Client(address, timeout=CONNECT_TIMEOUT_S if timeout is None else timeout)
    except Exception as e:  # OSError, TimeoutError, ValueError for a malformed address
        raise WarpsphError(_one_line(f"--scheduler: cannot connect to {address}: {type(e).__name__}: {e}")) from None


def _sees(paths) -> bool:
    """On a worker: does it see these files (the reserved outputs, the scene)?"""
    return all(os.path.exists(p) for p in paths)


def check_shared(client, wedge: Wedge) -> None:
    """WarpsphError unless every worker of the cluster sees the scene and the reserved output files."""
    v = wedge.variants[0]
    paths = [str(wedge.scene_path.resolve()), str(Path(v.outputs.usd).resolve())]
    seen = client.run(_sees, paths)
    blind = [w for w, ok in seen.items() if not ok]
    if blind:
        raise WarpsphError(f"{wedge.output_dir}: --output-dir: the Dask worker(s) {', '.join(blind)} cannot see "
                           f"{paths[1]} or the scene {paths[0]}: DIR and the scene must be on a folder the workers share")
    if not seen:
        print("warpsph: the cluster has no workers yet; the variants wait for one", file=sys.stderr)


def _dask_task(task: dict, stop_name: str) -> dict:
    """On a Dask worker: `run_variant`, stopped when the wedge's distributed.Event is set (checked at most
    once per second of wall time)."""
    from distributed import Event

    event = Event(stop_name)
    last = [time.monotonic(), False]

    def stop():
        now = time.monotonic()
        if not last[1] and now - last[0] > 1.0:
            last[0] = now
            last[1] = event.is_set()
        return last[1]

    last[1] = event.is_set()
    return run_variant(task, stop=stop)


def run_dask(wedge: Wedge, board, client, *, device: str = "auto") -> int:
    """Submit every reserved variant to the cluster of `client`; `board` gets the results as they come.
    Returns 0, or the signal number that stopped the wedge."""
    from distributed import Event, as_completed, wait

    stop_name = f"warpsph-wedge-stop-{uuid.uuid4().hex}"
    event = Event(stop_name, client=client)
    scene = str(wedge.scene_path.resolve())
    futures = [client.submit(_dask_task, v.task(scene, device), stop_name, pure=False,
                             key=f"warpsph-wedge-{uuid.uuid4().hex[:8]}-{v.index}") for v in wedge.variants]
    index_of = {f.key: v.index for f, v in zip(futures, wedge.variants)}

    def collect(f):
        index = index_of[f.key]
        if f.status == "cancelled":
            return _failed(index, "cancelled", "interrupted")
        if f.status == "error":
            return _failed(index, _one_line(f"Dask task failed: {f.exception()!r}"))
        return f.result()

    signum = 0
    try:
        for f in as_completed(futures):
            board.finished(collect(f))
    except KeyboardInterrupt as e:
        signum = getattr(e, "signum", signal.SIGINT)
        event.set()  # running variants stop within a second; the others return at once
        board.stopping(signum)
        left = [f for f in futures if index_of[f.key] not in board.rows]
        try:
            wait(left)
            for f in left:
                board.finished(collect(f))
        except KeyboardInterrupt:
            client.cancel(left)
            for f in left:
                if index_of[f.key] not in board.rows:
                    board.finished(_failed(index_of[f.key], "cancelled by a second signal", "interrupted"))
    finally:
        try:
            event.clear()
        except Exception:
            pass
    return signum


# --- wedge.csv, progress, summary ------------------------------------------------------------------------

def _cell(value) -> str:
    from .scene import _toml

    if isinstance(value, str):
        return value
    if isinstance(value, float) and not math.isfinite(value):
        return ""
    if isinstance(value, float):
        return repr(value)
    return _toml(value)


class Board:
    """The wedge's state seen by the user: the progress bar over variants (with the running ones'
    simulated time), wedge.csv rewritten whole at every change (pending variants marked so), the table."""

    def __init__(self, wedge: Wedge, *, quiet: bool = False):
        self.wedge = wedge
        self.rows = {}
        self.running = {}
        self.quiet = quiet
        self.bar = None
        self.end = {v.index: v.scene.simulation.end_time for v in wedge.variants}
        if not quiet:
            from tqdm import tqdm

            self.bar = tqdm(total=len(wedge.variants), unit="variant", file=sys.stderr, dynamic_ncols=True)
        self.write_csv()

    def _write(self, text: str) -> None:
        if self.bar is not None:
            self.bar.write(text, file=sys.stderr)
        else:
            print(text, file=sys.stderr)

    def started(self, index: int) -> None:
        self.running[index] = 0.0
        self._postfix()

    def progress(self, index: int, t: float) -> None:
        if index not in self.rows:
            self.running[index] = t
            self._postfix()

    def _postfix(self) -> None:
        if self.bar is not None:
            shown = [f"#{i} {t:.3g}/{self.end[i]:.3g} s" for i, t in sorted(self.running.items())[:4]]
            self.bar.set_postfix_str(", ".join(shown) + (" ..." if len(self.running) > 4 else ""))

    def stopping(self, signum: int) -> None:
        self._write(f"warpsph: {interrupts.signal_name(signum)}: stopping the running variants after their current "
                    f"step, not starting the others")

    def finished(self, result: dict) -> None:
        index = result["index"]
        if index in self.rows:
            return
        self.rows[index] = result
        self.running.pop(index, None)
        for w in result.get("warnings", []):
            self._write(f"warpsph: variant {index}: warning: {w}")
        if result["status"] == "failed":
            self._write(f"warpsph: variant {index} failed: {result['reason']}")
        if self.bar is not None:
            self.bar.update(1)
            self._postfix()
        self.write_csv()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()

    def table_rows(self) -> list[list[str]]:
        rows = []
        for v in self.wedge.variants:
            r = self.rows.get(v.index, {"status": "pending"})
            rows.append([str(v.index)] + [v.texts[k] for k in self.wedge.keys] +
                        [r["status"], str(r.get("steps", "")), _num(r.get("wall_seconds"), ".1f"),
                         _num(r.get("kinetic_energy"), ".4g"), _num(r.get("enstrophy"), ".4g"),
                         _num(100 * r["max_density_error"] if _finite(r.get("max_density_error")) else None, ".2f")])
        return rows

    def summary(self) -> str:
        """The table of every variant (and the reasons of those that failed)."""
        head = ["#"] + self.wedge.keys + ["status", "steps", "wall s", "kinetic J", "enstrophy", "max rho err %"]
        rows = [head] + self.table_rows()
        widths = [max(len(r[c]) for r in rows) for c in range(len(head))]
        lines = ["  ".join(cell.ljust(w) for cell, w in zip(r, widths)).rstrip() for r in rows]
        lines.insert(1, "  ".join("-" * w for w in widths))
        for v in self.wedge.variants:
            r = self.rows.get(v.index)
            if r and r["status"] != "done" and r.get("reason"):
                lines.append(f"#{v.index} {r['status']}: {r['reason']}")
        return "\n".join(lines)

    def _relative(self, path) -> str:
        """A variant's file as wedge.csv names it: relative to wedge.csv's folder (so DIR can move)."""
        return os.path.relpath(path, self.wedge.csv.parent) if path else ""

    def write_csv(self) -> None:
        """wedge.csv, one row per variant in index order (pending: not finished yet); written to a
        private name and renamed over the reserved file, so a reader never sees half a file."""
        if self.wedge.csv is None:
            return
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\r\n")
        w.writerow(["index", *self.wedge.keys, *RESULT_COLUMNS])
        for v in self.wedge.variants:
            r = self.rows.get(v.index, {"status": "pending"})
            wrote = v.index not in self.rows or (r.get("frames") or 0) > 0  # pending: its reserved names
            r = dict(r, output=self._relative(v.outputs.usd) if wrote else "",
                     diagnostics=self._relative(v.outputs.csv) if wrote else "")
            w.writerow([v.index, *(_cell(v.params[k]) for k in self.wedge.keys), *(_cell(r.get(c, "")) for c in RESULT_COLUMNS)])
        tmp = self.wedge.csv.with_name(f".{self.wedge.csv.name}.{os.getpid()}.tmp")
        try:
            tmp.write_text(buf.getvalue(), newline="")
            os.replace(tmp, self.wedge.csv)
        except OSError as e:
            try:
                tmp.unlink()
            except OSError:
                pass
            from .errors import OutputError

            raise OutputError(self.wedge.csv, "--output-dir", f"cannot write: {e.strerror or e}") from None


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)


def _num(x, spec: str) -> str:
    return format(x, spec) if _finite(x) else "-"


def read_wedge_csv(path) -> list[dict]:
    """wedge.csv's rows as dicts of strings."""
    with open(path, newline="") as f:
        return list(csv.DictReader(f))
