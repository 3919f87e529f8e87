"""Per-particle launches split over the CPU's cores.

Warp runs a CPU kernel on one thread. A kernel over particles i = first + tid, tid in [0, count), can
instead run as contiguous ranges of particles on several threads at once: Warp calls the compiled
kernel through ctypes, which releases the GIL, so the ranges run in parallel. Kernels written for this
take `first: int` as their first parameter. A range writes only its own particles' entries; a kernel
that reduces into one slot (an error sum, a maximum) gets a one-slot view per range of a reduction array
(`reduction_array`: `REDUCTION_SLOTS` slots, `SLOT_STRIDE` elements apart so that no two threads write
one cache line), which the caller then sums (`slot_sum`) or maximises. Nothing changes on CUDA:
there the launch is one range.

Launched one by one (an eager step), each split launch wakes the other threads, a fixed fraction of a
millisecond; a captured step (below) pays only a spin barrier per launch and gains from about 500
particles on (measured on 2 cores: docs/performance.md). Scenes of fewer than `MIN_PARALLEL_PARTICLES`
particles run in one range.

A captured step (solvers/graph.py) runs on every thread without a per-launch hand-off: it is captured
once per thread (`split_capture(k, T)`), thread k's graph holding range k of every particle launch, the
other device operations (`once`: reductions, scans, memsets, one-thread kernels) in thread 0's graph
only, and a spin barrier (`barrier`) after each; `replay_split` replays the T graphs at once, one per
thread. Both graphs take the same branches: every loop or branch condition is written before a barrier
and read after it (`loop_while`, `run_if` put barriers around the bodies).
"""
from __future__ import annotations

import contextlib
import ctypes
import os
import threading
from concurrent.futures import ThreadPoolExecutor

import warp as wp

from .errors import WarpsphError

wp.set_module_options({"enable_backward": False})

MIN_PARALLEL_PARTICLES = 1000  # below this a launch runs as one range (a captured split step gains from ~500 on)
REDUCTION_SLOTS = 16  # slots of a per-range reduction array (at most this many ranges)
SLOT_STRIDE = 16  # elements between two slots: 64 bytes of 4-byte values, one cache line each
SLOT_STRIDE_CONST = wp.constant(SLOT_STRIDE)


def reduction_array(dtype, device) -> wp.array:
    """A zeroed per-range reduction array: slot k is element k * SLOT_STRIDE (the others stay 0)."""
    return wp.zeros(REDUCTION_SLOTS * SLOT_STRIDE, dtype=dtype, device=device)


def cpu_threads() -> int:
    """Threads for CPU launches: WARPSPH_CPU_THREADS if set (1 = serial), else the usable cores."""
    value = os.environ.get("WARPSPH_CPU_THREADS")
    if value:
        try:
            threads = int(value)
        except ValueError:
            threads = 0
        if threads < 1:
            raise WarpsphError(f"WARPSPH_CPU_THREADS: expected a whole number of threads >= 1, got {value!r}")
        return min(REDUCTION_SLOTS, threads)
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    return max(1, min(REDUCTION_SLOTS, cores))


_pool: ThreadPoolExecutor | None = None
_pool_size = 0


def _executor(workers: int) -> ThreadPoolExecutor:
    global _pool, _pool_size
    if _pool is None or _pool_size < workers:
        if _pool is not None:
            _pool.shutdown(wait=False)
        _pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="warpsph-cpu")
        _pool_size = workers
    return _pool


def _forget_pool_after_fork() -> None:
    """A forked child inherits the pool object but not its threads: start a fresh one there."""
    global _pool, _pool_size
    _pool, _pool_size = None, 0


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_pool_after_fork)


_serial = threading.local()
_split: tuple[int, int] | None = None  # (k, T) while thread k's graph of a T-thread step is being captured


@contextlib.contextmanager
def serial_launches():
    """Within the block every particle launch of this thread is one range: a graph capture records the
    launches of the capturing thread only (warp's CPU capture is thread-local)."""
    depth = getattr(_serial, "depth", 0)
    _serial.depth = depth + 1
    try:
        yield
    finally:
        _serial.depth = depth


def particle_ranges(n: int, device) -> list[tuple[int, int]]:
    """(first, count) ranges covering particles [0, n): one on CUDA, for small n or in `serial_launches`,
    else one per CPU thread, each of at least MIN_PARALLEL_PARTICLES / 2 particles."""
    parallel = wp.get_device(device).is_cpu and n >= MIN_PARALLEL_PARTICLES and not getattr(_serial, "depth", 0)
    # each range keeps at least half the threshold (measured on 2 cores; more cores get as many ranges as that allows)
    threads = min(cpu_threads(), max(1, n // max(1, MIN_PARALLEL_PARTICLES // 2))) if parallel else 1
    bounds = [n * k // threads for k in range(threads + 1)]
    return [(bounds[k], bounds[k + 1] - bounds[k]) for k in range(threads)]


class ParticleLaunch:
    """A recorded launch of `kernel(first, *inputs, *outputs)` over particles [0, n), split into ranges
    (`particle_ranges`); `per_range` names the reduction arrays (REDUCTION_SLOTS slots) whose slot k
    range k accumulates into. `launch()` runs it (again); `set_param` changes a scalar for every range."""

    def __init__(self, kernel, n: int, inputs, outputs=(), *, device, per_range=()):
        names = [arg.label for arg in kernel.adj.args]
        if names[0] != "first":
            raise TypeError(f"{kernel.key}: a particle-range kernel takes `first: int` as its first parameter")
        params = list(inputs) + list(outputs)
        slots = {names.index(name) - 1 for name in per_range}
        self.ranges = [(first, count) for first, count in particle_ranges(int(n), device) if count > 0]
        self.commands = []
        for k, (first, count) in enumerate(self.ranges):
            args = [p[k * SLOT_STRIDE : k * SLOT_STRIDE + 1] if j in slots else p for j, p in enumerate(params)]
            self.commands.append(wp.launch(kernel, dim=count, inputs=[first, *args[: len(inputs)]], outputs=args[len(inputs) :],
                                           device=device, record_cmd=True))

    def set_param(self, name: str, value) -> None:
        for command in self.commands:
            command.set_param_by_name(name, value)

    def launch(self) -> None:
        commands = self.commands
        if _split is not None:  # capturing thread k's graph: its range (thread 0 takes a launch of one range)
            k = _split[0]
            if k < len(commands) and (len(commands) > 1 or k == 0):
                commands[k].launch()
            barrier()
            return
        if not commands:  # no particles
            return
        if len(commands) == 1:
            commands[0].launch()
            return
        pending = [_executor(len(commands) - 1).submit(c.launch) for c in commands[1:]]
        commands[0].launch()
        for f in pending:
            f.result()


ORDERED_SUM_BLOCKS = 256  # partial sums of `ordered_sum` (enough threads for a GPU, few adds on the CPU)


@wp.kernel
def _block_sums_kernel(values: wp.array(dtype=wp.vec3), count: int, partial: wp.array(dtype=wp.vec3)):
    """partial[b] = the sum of values[b count / B : (b + 1) count / B] in index order (B = partial's length)."""
    b = wp.tid()
    blocks = partial.shape[0]
    s = wp.vec3(0.0)
    for i in range(b * count // blocks, (b + 1) * count // blocks):
        s += values[i]
    partial[b] = s


@wp.kernel
def _partial_total_kernel(partial: wp.array(dtype=wp.vec3), total: wp.array(dtype=wp.vec3)):
    """total[0] = the sum of partial in index order."""
    s = wp.vec3(0.0)
    for b in range(partial.shape[0]):
        s += partial[b]
    total[0] = s


def ordered_sum(values: wp.array, count: int, partial: wp.array, total: wp.array) -> None:
    """total[0] <- the sum of values[:count] (vec3) in one fixed order, whatever the particle ranges: the same
    bits on any number of CPU threads (a per-range slot sum is not), with no allocation, so it can be
    recorded anywhere in a step graph (also in a conditional body on CUDA, where Warp's array_sum may
    allocate). partial: ORDERED_SUM_BLOCKS vec3 of scratch."""
    once(wp.launch, _block_sums_kernel, dim=partial.shape[0], inputs=[values, int(count)], outputs=[partial], device=values.device)
    once(wp.launch, _partial_total_kernel, dim=1, inputs=[partial], outputs=[total], device=values.device)


@wp.func
def slot_sum(a: wp.array(dtype=float), stride: int) -> float:
    """The sum of the slots a[0], a[stride], ... of a per-range reduction array in float32, added in numpy's
    order for the slot values (its pairwise sum for up to 128 values: eight running sums, then a tree), so it
    equals `a.numpy()[::stride].sum()` bit for bit."""
    n = (a.shape[0] + stride - 1) / stride
    res = float(0.0)
    if n < 8:
        for k in range(n):
            res += a[k * stride]
        return res
    r0 = float(a[0])
    r1 = float(a[stride])
    r2 = float(a[2 * stride])
    r3 = float(a[3 * stride])
    r4 = float(a[4 * stride])
    r5 = float(a[5 * stride])
    r6 = float(a[6 * stride])
    r7 = float(a[7 * stride])
    i = int(8)
    while i < n - n % 8:
        r0 += a[i * stride]
        r1 += a[(i + 1) * stride]
        r2 += a[(i + 2) * stride]
        r3 += a[(i + 3) * stride]
        r4 += a[(i + 4) * stride]
        r5 += a[(i + 5) * stride]
        r6 += a[(i + 6) * stride]
        r7 += a[(i + 7) * stride]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[i * stride]
        i += 1
    return res


def launch_particles(kernel, n: int, inputs, outputs=(), *, device, per_range=()) -> None:
    """Launch `kernel(first, *inputs, *outputs)` once over particles [0, n), split as `ParticleLaunch`
    (one range: a plain launch, slot 0 of each reduction array taking it all)."""
    if len(particle_ranges(int(n), device)) == 1 and _split is None:
        wp.launch(kernel, dim=int(n), inputs=[0, *inputs], outputs=list(outputs), device=device)
    else:
        ParticleLaunch(kernel, n, inputs, outputs, device=device, per_range=per_range).launch()


# --- the step on every thread: split capture and replay ----------------------------------------------

BARRIER_TIMEOUT_S = 600.0  # a thread that waits this long at one barrier gives the step up (the others stopped)

_BARRIER_SNIPPET = """
    int* c = (int*)counter.data;
    if (__atomic_load_n(c + 2, __ATOMIC_ACQUIRE) != 0)
        return 0;
    int gen = __atomic_load_n(c + 1, __ATOMIC_ACQUIRE);
    if (__atomic_add_fetch(c, 1, __ATOMIC_ACQ_REL) == threads) {
        __atomic_store_n(c, 0, __ATOMIC_RELAXED);
        __atomic_store_n(c + 1, gen + 1, __ATOMIC_RELEASE);
    } else {
        long spins = 0;
        long start = 0;
        while (__atomic_load_n(c + 1, __ATOMIC_ACQUIRE) == gen) {
#if defined(__x86_64__) || defined(__i386__)
            __builtin_ia32_pause();
#endif
            if (++spins > 20000 && yield_fn != 0) {
                ((void (*)(void))yield_fn)();
                if (clock_fn != 0 && (spins & 1023) == 0) {
                    long now = ((long (*)(long*))clock_fn)(0);
                    if (start == 0)
                        start = now;
                    else if (now - start > timeout_s || __atomic_load_n(c + 2, __ATOMIC_ACQUIRE) != 0) {
                        __atomic_store_n(c + 2, 1, __ATOMIC_RELEASE);
                        return 0;
                    }
                }
            }
        }
    }
    return 0;
"""


@wp.func_native(_BARRIER_SNIPPET)
def _barrier_wait(counter: wp.array(dtype=int), threads: int, yield_fn: wp.uint64, clock_fn: wp.uint64, timeout_s: int) -> int:
    """Wait until `threads` threads have arrived (counter: [arrived, generation, given up]); spins, then
    yields the core through `yield_fn` (the C library's sched_yield, 0: spin only). A thread that waits
    longer than timeout_s [s] by `clock_fn` (the C library's time) sets counter[2] = 1, and from then on
    every barrier of the step passes at once, so that no replay hangs (`replay_split` raises)."""
    ...


@wp.kernel
def barrier_kernel(counter: wp.array(dtype=int), threads: int, yield_fn: wp.uint64, clock_fn: wp.uint64, timeout_s: int):
    """One thread of a split step waits here for the others (CPU only; launched with dim = 1)."""
    _barrier_wait(counter, threads, yield_fn, clock_fn, timeout_s)


def _libc_address(name: str) -> int:
    try:
        return int(ctypes.cast(getattr(ctypes.CDLL(None), name), ctypes.c_void_p).value or 0)
    except (OSError, AttributeError, TypeError):  # no C library symbol (Windows): spin only, no time limit
        return 0


_barrier_counters: dict = {}


def _barrier_counter(device) -> wp.array:
    key = str(wp.get_device(device))
    if key not in _barrier_counters:
        _barrier_counters[key] = wp.zeros(3, dtype=int, device=device)
    return _barrier_counters[key]


_libc = None  # (sched_yield, time) addresses, 0 where there is none


def barrier(device="cpu") -> None:
    """In a split capture: every thread waits here for the others (nothing otherwise)."""
    if _split is None:
        return
    wp.launch(barrier_kernel, dim=1, inputs=[_barrier_counter(device), _split[1], wp.uint64(_libc[0]), wp.uint64(_libc[1]),
                                             int(BARRIER_TIMEOUT_S)], device=device)


def once(operation, *args, **kwargs):
    """Run a device operation that is not split into particle ranges (a one-thread kernel, a memset, a copy, a
    scan, a recorded `wp.Launch`): as is, or in a split capture on thread 0 only, then a barrier."""
    if _split is None:
        return operation(*args, **kwargs)
    result = operation(*args, **kwargs) if _split[0] == 0 else None
    barrier()
    return result


def loop_while(condition: wp.array, body) -> None:
    """`wp.capture_while(condition, body)`; in a split capture with barriers before the body and after the loop,
    so that no thread rewrites the condition while another still reads it."""
    _fenced(wp.capture_while, condition, body)


def run_if(condition: wp.array, body) -> None:
    """`wp.capture_if(condition, body)`, fenced like `loop_while` in a split capture."""
    _fenced(wp.capture_if, condition, body)


def _fenced(capture, condition: wp.array, body) -> None:
    """capture(condition, body) (`wp.capture_while` or `wp.capture_if`); in a split capture a barrier opens
    the body and one follows the construct."""
    if _split is None:
        capture(condition, body)
        return

    def fenced_body():
        barrier()
        body()

    capture(condition, fenced_body)
    barrier()


class SplitStepError(WarpsphError):
    """The threads of a split step lost each other (one stopped): the replayed step is not valid."""


def split_threads(n: int, device) -> int:
    """How many graphs a captured step of n particles is split into: the particle ranges of a launch
    (1 on CUDA and for small scenes)."""
    return len(particle_ranges(int(n), device))


@contextlib.contextmanager
def split_capture(k: int, threads: int):
    """Within the block (one `wp.ScopedCapture`) the launches record thread k's part of a `threads`-thread step."""
    global _split, _libc
    if _split is not None:
        raise RuntimeError("split captures do not nest")
    if _libc is None:
        _libc = (_libc_address("sched_yield"), _libc_address("time"))
    _barrier_counter("cpu")  # allocated before the capture (an array made during a capture belongs to that graph)
    _split = (int(k), int(threads))
    try:
        yield
    finally:
        _split = None


def replay_split(graphs) -> None:
    """Replay the graphs of a split step at once, graph k on thread k (graph 0 on the calling thread)."""
    if len(graphs) == 1:
        wp.capture_launch(graphs[0])
        return
    counter = _barrier_counter("cpu")
    counter.zero_()  # (a replay starts with no thread waiting)
    pending = [_executor(len(graphs) - 1).submit(wp.capture_launch, g) for g in graphs[1:]]
    wp.capture_launch(graphs[0])
    for f in pending:
        f.result()
    if int(counter.numpy()[2]) != 0:
        raise SplitStepError(f"a thread of the step split over {len(graphs)} threads waited more than {BARRIER_TIMEOUT_S:g} s for the "
                             f"others (they stopped); the step's results are not valid (WARPSPH_CPU_THREADS=1 runs on one thread)")
