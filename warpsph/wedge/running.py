"""Running a wedge's variants: `run_variant` is the Simulation(...).run(output=...) of `warpsph run` with
the same overrides and WARPSPH_CPU_THREADS=1 (a variant's files equal that run's bit for bit; its own
failure is a row, never an exception); `run_local` runs the variants in spawned worker processes (one CPU
thread each, or one GPU each), `run_dask` on a running dask.distributed cluster (`connect`,
`check_shared`). A stop (Ctrl-C) sets a flag the running variants check after every step; variants not
started are not run, a second signal ends the workers at once."""
from __future__ import annotations

import math
import os
import signal
import sys
import time
import uuid
import warnings
from pathlib import Path

from .. import interrupts
from ..errors import WarpsphError
from .planning import Wedge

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

            from .. import warp_runtime
            from ..scene import load_scene
            from ..simulation import Simulation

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

    from .. import simulation, warp_runtime  # noqa: F401
    from ..io import usd  # noqa: F401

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

    def finish_pending():
        """Wait for the pending futures, reporting each as it ends (pending shrinks in place)."""
        while pending:
            done, _ = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
            pending.difference_update(done)
            drain()
            for f in done:
                board.finished(collect(f, futures[f]))

    signum = 0
    killed = False
    try:
        try:
            finish_pending()
        except KeyboardInterrupt as e:
            signum = getattr(e, "signum", signal.SIGINT)
            stop.set()  # the running variants stop after their current step
            board.stopping(signum)
            for f in list(pending):
                if f.cancel():
                    pending.discard(f)
                    board.finished(collect(f, futures[f]))
            try:
                finish_pending()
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
