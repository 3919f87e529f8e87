"""Neighbour search: a cell list (or `warp.HashGrid`) -> CSR neighbour lists, cell reordering, periodic images.

Each step builds one CSR list fluid->fluid and one fluid->boundary; every SPH pass of the step reads
them instead of querying the grid again. A list stores, per pair, the neighbour's index, gradW_ij (the
pressure solve's gradient) and W_ij, 20 bytes a pair; the passes compute x_ij from the positions.
The lists of one step are built one after the other and share one query scratch (`SharedScratch`).

In a box without periodic axes the points are binned into a `CellList`: cells of width h on the same
lattice as `warp.HashGrid`'s (multiples of h), the points sorted by cell with x fastest (a radix sort)
and copied in that order, so the cells within h of a query point form 9 contiguous runs (one per y, z
row) that the query reads straight through, visiting the cells and the points in each cell in the
hash grid's order (so the lists, and every sum over them, are the hash grid's); measured 1.8 x
faster than the hash-grid query on the 3D dam break. Points outside the box are binned into its edge
cells (the query ranges are clamped the same way, so no pair is lost).
Periodic axes are handled by `warp.HashGrid`, querying the shifted images of a particle near the domain
faces; every pass then uses minimum-image displacements (`sph.displacement`).
"""
from __future__ import annotations

import numpy as np
import warp as wp

from . import warp_runtime
from .parallel import launch_particles, once, reduction_array, run_if
from .sph import KernelParams, cubic_grad, cubic_w, displacement

wp.set_module_options({"enable_backward": False})  # forward simulation only: half the compile time


@wp.func
def image_reaches(image: int, x: wp.vec3, lo: wp.vec3, hi: wp.vec3, period: wp.vec3, h: float) -> bool:
    """Whether periodic image `image` (0..26, 13 = none) of x can have neighbours within h."""
    code = image
    ok = bool(True)
    for axis in range(3):
        o = code % 3 - 1
        code = code / 3
        if o != 0:
            if period[axis] <= 0.0:
                ok = False
            elif o > 0 and x[axis] - lo[axis] >= h:
                ok = False
            elif o < 0 and hi[axis] - x[axis] >= h:
                ok = False
    return ok


@wp.func
def image_offset(image: int, period: wp.vec3) -> wp.vec3:
    """Displacement added to the query point for periodic image `image` (0..26)."""
    code = image
    s = wp.vec3(0.0)
    for axis in range(3):
        o = code % 3 - 1
        code = code / 3
        s[axis] = float(o) * period[axis]
    return s


@wp.func
def keep_if(accept: bool, j: int, scratch: wp.array(dtype=int), row_start: int, c: int, stride: int) -> int:
    """A candidate j appended without a branch: scratch[row_start + min(c, stride - 1)] = j always, and the
    count c returned + 1 when accept (a rejected j is overwritten by the next candidate; past the stride
    the count goes on and the last entry is scratch, the list being redone with a larger stride). About
    one candidate in six is kept, at random: the branch it replaces mispredicted often enough to cost a
    quarter of the query (measured 5.5 -> 4.1 ms at 8,000 particles, one thread)."""
    scratch[row_start + wp.min(c, stride - 1)] = j
    return c + wp.where(accept, 1, 0)


@wp.func
def gather_neighbors(grid: wp.uint64, y: wp.vec3, points: wp.array(dtype=wp.vec3), h: float, row: int, excluded: int, stride: int,
                     scratch: wp.array(dtype=int), c: int) -> int:
    """Append the points within h of y (a query point or its periodic image) to scratch row `row`
    (stride entries; the count c goes on past the stride), leaving out point `excluded` (-1: none);
    returns the new count."""
    h2 = h * h
    for j in wp.hash_grid_query(grid, y, h):
        d = y - points[j]
        c = keep_if(wp.dot(d, d) < h2 and j != excluded, j, scratch, row * stride, c, stride)
    return c


@wp.func
def unreachable(x: wp.vec3, lo: wp.vec3, h: float, near: wp.array(dtype=wp.uint8), near_dims: wp.vec3i) -> bool:
    """Whether x lies in a cell (size h from lo) that `NeighborList.mark_reachable_cells` left unmarked: no
    point within h (False without a mask, near_dims[0] = 0, and outside the masked box)."""
    if near_dims[0] == 0:
        return False
    p = (x - lo) / h
    cx = int(wp.floor(p[0]))
    cy = int(wp.floor(p[1]))
    cz = int(wp.floor(p[2]))
    if cx < 0 or cy < 0 or cz < 0 or cx >= near_dims[0] or cy >= near_dims[1] or cz >= near_dims[2]:
        return False
    return near[(cz * near_dims[1] + cy) * near_dims[0] + cx] == wp.uint8(0)


@wp.kernel
def query_neighbors(first: int, grid: wp.uint64, query: wp.array(dtype=wp.vec3), points: wp.array(dtype=wp.vec3),
                    lo: wp.vec3, hi: wp.vec3, period: wp.vec3, h: float, exclude_self: int, stride: int,
                    near: wp.array(dtype=wp.uint8), near_dims: wp.vec3i,
                    scratch: wp.array(dtype=int), counts: wp.array(dtype=int), largest: wp.array(dtype=int)):
    """One grid query per particle: neighbours into a fixed-stride scratch (the true count is kept
    even when it exceeds the stride, so the caller can grow the stride and query again).
    With a `near` mask (near_dims[0] > 0), particles in cells no point can reach skip the query."""
    i = first + wp.tid()
    x = query[i]
    c = int(0)
    if unreachable(x, lo, h, near, near_dims):
        counts[i] = 0
        return
    periodic = period[0] > 0.0 or period[1] > 0.0 or period[2] > 0.0
    excluded = int(-1)
    if exclude_self != 0:
        excluded = i
    if not periodic:  # the common case, without the image loop
        c = gather_neighbors(grid, x, points, h, i, excluded, stride, scratch, c)
    else:
        for image in range(27):
            if image_reaches(image, x, lo, hi, period, h):
                own = int(-1)
                if image == 13:  # only the particle itself, not its images, is left out
                    own = excluded
                c = gather_neighbors(grid, x + image_offset(image, period), points, h, i, own, stride, scratch, c)
    counts[i] = c
    wp.atomic_max(largest, 0, c)


@wp.kernel
def neighbor_capacity_kernel(largest: wp.array(dtype=int), offsets: wp.array(dtype=int), n: int, stride: int, capacity: int, slot: int,
                             ok: wp.array(dtype=int), overflow: wp.array(dtype=wp.float64)):
    """In a captured search: when a particle has more neighbours than the scratch stride or the list more
    pairs than the pair arrays hold, ok[0] = 0 and overflow[slot] = 1 (the step is skipped and redone
    eagerly with larger lists)."""
    big = int(0)
    for s in range(largest.shape[0]):  # one slot per particle range
        big = wp.max(big, largest[s])
    if big > stride or offsets[n] > capacity:
        ok[0] = 0
        overflow[slot] = wp.float64(1.0)


@wp.kernel
def compact_neighbors(first: int, query: wp.array(dtype=wp.vec3), points: wp.array(dtype=wp.vec3), scratch: wp.array(dtype=int),
                      counts: wp.array(dtype=int), offsets: wp.array(dtype=int), stride: int, kp: KernelParams,
                      ok: wp.array(dtype=int), needed: wp.array(dtype=int), indices: wp.array(dtype=int), pair_grad: wp.array(dtype=wp.vec3),
                      pair_w: wp.array(dtype=float)):
    """Scratch -> CSR, with gradW_ij and W_ij per pair; nothing while ok[0] = 0 (the list overflowed its arrays) or
    needed[0] = 0 (the step reuses the lists): device-side conditions, so a captured search decides alone."""
    if ok[0] == 0 or needed[0] == 0:
        return
    i = first + wp.tid()
    start = offsets[i]
    xi = query[i]
    c = int(0)
    c_end = counts[i]
    while c < c_end:
        j = scratch[i * stride + c]
        indices[start + c] = j
        d = displacement(xi, points[j], kp.period)
        pair_grad[start + c] = cubic_grad(d, kp)
        pair_w[start + c] = cubic_w(wp.length(d), kp)
        c += 1


MAX_LIST_CELLS = 1 << 24  # a larger box is searched with a HashGrid (its cells are hashed, not all stored)


@wp.func
def cell_coord(v: float, base: int, inv: float, dim: int) -> int:
    """The cell index along one axis of coordinate v [m]: floor(v / h) (as `warp.HashGrid` computes it, v times
    the float32 1 / h) less the box's first cell `base`, clamped into [0, dim)."""
    return wp.clamp(int(wp.floor(v * inv)) - base, 0, dim - 1)


@wp.kernel
def cell_key_kernel(first: int, points: wp.array(dtype=wp.vec3), base: wp.vec3i, inv: float, dims: wp.vec3i,
                    keys: wp.array(dtype=int), ids: wp.array(dtype=int)):
    """keys[i] <- the linear cell index of point i (x fastest), ids[i] <- i (the radix sort's values)."""
    i = first + wp.tid()
    x = points[i]
    cx = cell_coord(x[0], base[0], inv, dims[0])
    cy = cell_coord(x[1], base[1], inv, dims[1])
    cz = cell_coord(x[2], base[2], inv, dims[2])
    keys[i] = (cz * dims[1] + cy) * dims[0] + cx
    ids[i] = i


@wp.kernel
def cell_start_kernel(first: int, keys: wp.array(dtype=int), n: int, cell_count: int, ids: wp.array(dtype=int),
                      points: wp.array(dtype=wp.vec3), start: wp.array(dtype=int), sorted_points: wp.array(dtype=wp.vec3)):
    """From the sorted keys: start[c] <- the first sorted index of a cell >= c (start[cell_count] = n), and the
    points copied in sorted order. Sorted point k writes the starts of the cells after its predecessor's up to
    its own, so every entry has one writer."""
    k = first + wp.tid()
    c = int(0)
    if k > 0:
        c = keys[k - 1] + 1
    while c <= keys[k]:
        start[c] = k
        c += 1
    if k == n - 1:
        c = keys[k] + 1
        while c <= cell_count:
            start[c] = n
            c += 1
    sorted_points[k] = points[ids[k]]


@wp.kernel
def cell_query_kernel(first: int, query: wp.array(dtype=wp.vec3), sorted_points: wp.array(dtype=wp.vec3), ids: wp.array(dtype=int),
                      start: wp.array(dtype=int), base: wp.vec3i, inv: float, dims: wp.vec3i, h: float, exclude_self: int, stride: int,
                      near: wp.array(dtype=wp.uint8), near_dims: wp.vec3i, near_lo: wp.vec3,
                      scratch: wp.array(dtype=int), counts: wp.array(dtype=int), largest: wp.array(dtype=int)):
    """`query_neighbors` on a `CellList`: the points within h of each query point into the scratch rows
    (the true count kept past the stride), reading the cells of each y, z row within h as one run."""
    i = first + wp.tid()
    x = query[i]
    if unreachable(x, near_lo, h, near, near_dims):
        counts[i] = 0
        return
    excluded = int(-1)
    if exclude_self != 0:
        excluded = i
    x0 = cell_coord(x[0] - h, base[0], inv, dims[0])
    x1 = cell_coord(x[0] + h, base[0], inv, dims[0])
    y1 = cell_coord(x[1] + h, base[1], inv, dims[1])
    z = cell_coord(x[2] - h, base[2], inv, dims[2])
    z1 = cell_coord(x[2] + h, base[2], inv, dims[2])
    h2 = h * h
    c = int(0)
    while z <= z1:
        y = cell_coord(x[1] - h, base[1], inv, dims[1])
        while y <= y1:
            row = (z * dims[1] + y) * dims[0]
            k = start[row + x0]
            k_end = start[row + x1 + 1]
            while k < k_end:
                d = x - sorted_points[k]
                j = ids[k]
                c = keep_if(wp.dot(d, d) < h2 and j != excluded, j, scratch, i * stride, c, stride)
                k += 1
            y += 1
        z += 1
    counts[i] = c
    wp.atomic_max(largest, 0, c)


class CellList:
    """Points binned into cells of width h over the box [lo, hi] (on `warp.HashGrid`'s lattice: cell c holds
    floor(x / h) = c + base), sorted by cell (x fastest).

    After `build(points)`: ids (sorted index -> point index, int32), sorted_points (vec3, in sorted order) and
    start (shape (cells + 1,): the first sorted index of each cell, start[cells] = n). `fits(lo, hi, h)` says
    whether a box is small enough to store every cell."""

    def __init__(self, lo, hi, h: float, device):
        self.inv = float(np.float32(1.0) / np.float32(h))  # HashGrid's float32 1 / cell width
        self.base, self.dims = self._lattice(lo, hi, h)
        self.cell_count = int(np.prod(self.dims))
        self.device = device
        self.start = wp.zeros(self.cell_count + 1, dtype=int, device=device)
        self.keys = self.ids = self.sorted_points = None

    @staticmethod
    def _lattice(lo, hi, h: float):
        inv = np.float32(1.0) / np.float32(h)
        base = np.floor(np.asarray(lo, dtype=np.float32) * inv).astype(int)
        top = np.floor(np.asarray(hi, dtype=np.float32) * inv).astype(int)
        return base, np.maximum(1, top - base + 1)

    @classmethod
    def fits(cls, lo, hi, h: float) -> bool:
        return float(np.prod(cls._lattice(lo, hi, h)[1].astype(float))) <= MAX_LIST_CELLS

    def build(self, points: wp.array) -> None:
        """Bin and sort `points` (vec3, on this device); arrays are reallocated only when n grows."""
        n = points.shape[0]
        if self.keys is None or self.keys.shape[0] < 2 * n:
            self.keys = wp.empty(2 * max(n, 1), dtype=int, device=self.device)  # (the radix sort's scratch half)
            self.ids = wp.empty(2 * max(n, 1), dtype=int, device=self.device)
            self.sorted_points = wp.empty(max(n, 1), dtype=wp.vec3, device=self.device)
        if n == 0:
            return
        base, dims = wp.vec3i(*[int(b) for b in self.base]), wp.vec3i(*[int(d) for d in self.dims])
        launch_particles(cell_key_kernel, n, [points, base, self.inv, dims], [self.keys, self.ids], device=self.device)
        once(wp.utils.radix_sort_pairs, self.keys, self.ids, n)
        launch_particles(cell_start_kernel, n, [self.keys, n, self.cell_count, self.ids, points], [self.start, self.sorted_points],
                         device=self.device)

    def query_inputs(self) -> list:
        return [self.sorted_points, self.ids, self.start, wp.vec3i(*[int(b) for b in self.base]), self.inv,
                wp.vec3i(*[int(d) for d in self.dims])]

    def arrays(self) -> tuple:
        return (self.start, self.keys, self.ids, self.sorted_points)


class SharedScratch:
    """The query scratch of lists built one after the other (int32, query_count x stride entries): a list's
    query fills it and its compaction empties it before the next list's query. Grows only in an eager
    search (a captured step reads it where it is)."""

    def __init__(self, device):
        self.device = device
        self.array = None

    def reserve(self, size: int) -> wp.array:
        """The buffer, at least `size` entries long."""
        if self.array is None or self.array.shape[0] < size:
            self.array = wp.empty(max(size, 1), dtype=int, device=self.device)
        return self.array


class NeighborList:
    """CSR neighbour list of query points among a point set, rebuilt by `build`.

    offsets: shape (query_count + 1,), int32; the neighbours of query i are entries offsets[i]:offsets[i+1] of
    indices (int32 into the point set; self excluded when `exclude_self`), pair_grad (grad_i W_ij
    [1/m^(d+1)], vec3, at the build's positions; a solver may overwrite it in place with its corrected
    gradient for the rest of a step) and pair_w (W_ij [1/m^d] at the positions of the build or of the
    last `SolverBase.refresh_pairs`). scratch: a `SharedScratch` shared with the lists built before and
    after this one (a list of its own when None).
    """

    def __init__(self, *, h: float, lo, hi, period, device, exclude_self: bool, dimension: int, kernel: KernelParams,
                 scratch: SharedScratch | None = None):
        self.h = float(h)
        self.lo = wp.vec3(*lo)
        self.hi = wp.vec3(*hi)
        self.period = wp.vec3(*period)
        self.device = device
        self.kernel = kernel
        self.exclude_self = int(exclude_self)
        extent = np.asarray(hi, dtype=float) - np.asarray(lo, dtype=float)
        dims = [max(1, min(128, int(np.ceil(e / h)) + 1)) for e in extent]
        if dimension == 2:
            dims[2] = 1
        self.cell = self.h  # measured: h/2 cells cost 1.7x more on the CPU (a HashGrid's)
        warp_runtime.init()
        self._periodic = any(float(p) > 0.0 for p in period)
        self.cells = None if self._periodic or not CellList.fits(lo, hi, self.h) else CellList(lo, hi, self.h, device)
        self.grid = wp.HashGrid(*dims, device=device) if self.cells is None else None
        self.stride = 48 if dimension == 3 else 24
        self.offsets = None
        self.counts = None
        self._scratch = SharedScratch(device) if scratch is None else scratch
        self.total = 0  # pairs of the last eager `build` (a captured search does not update it)
        self._empty = True
        self.largest = reduction_array(int, device)  # one slot per particle range
        self.near = wp.zeros(1, dtype=wp.uint8, device=device)
        self.near_dims = wp.vec3i(0, 0, 0)
        self._always = wp.ones(1, dtype=int, device=device)  # the compaction's conditions in an eager search
        self._lo_np = np.asarray(lo, dtype=float)
        self._extent = np.asarray(hi, dtype=float) - self._lo_np
        self._allocate_pairs(1)

    @property
    def scratch(self) -> wp.array | None:
        """The query scratch this list reads (shared, `SharedScratch`)."""
        return self._scratch.array

    def _allocate_pairs(self, capacity: int) -> None:
        dev = self.device
        self.indices = wp.zeros(capacity, dtype=int, device=dev)
        self.pair_grad = wp.zeros(capacity, dtype=wp.vec3, device=dev)
        self.pair_w = wp.zeros(capacity, dtype=float, device=dev)

    def mark_reachable_cells(self, points: wp.array) -> None:
        """For a static point set (walls): mark the cells (size h over the domain) within one cell of a
        point, so queries from the other cells, which cannot have a neighbour, are skipped."""
        if self._periodic or points.shape[0] == 0:
            return
        dims = np.maximum(1, np.ceil(self._extent / self.h).astype(int))
        if int(np.prod(dims)) > 64_000_000:
            return
        cells = np.floor((points.numpy() - self._lo_np) / self.h).astype(int)
        near = np.zeros(dims[::-1], dtype=np.uint8)  # indexed [z, y, x]
        for off in np.stack(np.meshgrid(*[[-1, 0, 1]] * 3, indexing="ij"), -1).reshape(-1, 3):
            c = cells + off
            ok = np.all((c >= 0) & (c < dims), axis=1)
            near[c[ok, 2], c[ok, 1], c[ok, 0]] = 1
        self.near = wp.array(near.ravel(), dtype=wp.uint8, device=self.device)
        self.near_dims = wp.vec3i(*[int(d) for d in dims])

    def build(self, query: wp.array, points: wp.array, *, rebuild_grid: bool = True) -> None:
        """Rebuild the list for `query` points among `points` (both vec3 arrays on this device): grid,
        queries, counts, offsets and the CSR entries, growing the scratch stride and the pair
        arrays when they are too small. It reads two numbers back (the largest count and the total), so it
        runs outside a captured step (`search_on_device` is the captured form)."""
        n = query.shape[0]
        dev = self.device
        if self.offsets is None or self.offsets.shape[0] != n + 1:
            self.offsets = wp.zeros(n + 1, dtype=int, device=dev)
            self.counts = wp.zeros(max(n, 1), dtype=int, device=dev)
        self._empty = points.shape[0] == 0 or n == 0
        if self._empty:
            self.offsets.zero_()
            self.total = 0
            return
        if rebuild_grid:
            self.build_grid(points)
        while True:
            self._scratch.reserve(n * self.stride)
            self._query(query, points)
            largest = int(self.largest.numpy().max())
            if largest <= self.stride:
                wp.utils.array_scan(self.counts[:n], self.offsets[1:], inclusive=True)
                self.total = int(self.offsets[n : n + 1].numpy()[0])
                break
            self.stride = int(largest * 1.25) + 1  # rare: a compressed region; query again with room
        if self.indices.shape[0] < self.total:
            # room for a quarter more pairs (a start lattice's pairs at exactly h enter as it settles), but beyond a
            # tenth at most 250,000 (5 MB; a list that outgrows its room is redone eagerly and captured again)
            capacity = self.total + max(self.total // 10, min(self.total // 4, 250_000)) + 16
            if self.indices.shape[0] < 4 * n:  # a sparse list (a wall list as the fluid reaches the wall): room for 4 pairs a
                capacity = max(capacity, 2 * self.indices.shape[0], 4 * n)  # particle at once (each growth is a new capture)
            self._allocate_pairs(capacity)
        self._compact(query, points, self._always, self._always)

    @property
    def builds_in_graph(self) -> bool:
        """Whether a captured step builds this list's cells itself (a CPU cell list: plain kernels and a
        recorded radix sort), so that `build_grid` need not run before its replay."""
        return self.cells is not None and wp.get_device(self.device).is_cpu

    def build_grid(self, points: wp.array) -> None:
        """The cell list or hash grid of `points` (eagerly, or before a captured `search_on_device` reads it)."""
        if self._empty:
            return
        if self.cells is not None:
            self.cells.build(points)
        else:
            self.grid.build(points, self.cell)

    def search_on_device(self, query: wp.array, points: wp.array, *, ok: wp.array, overflow: wp.array, slot: int,
                         query_needed: wp.array | None = None, rebuild: bool = True) -> None:
        """`build` on the grid `build_grid` made, with the current stride and pair capacity and no host
        read (capturable): a list that does not fit sets ok[0] = 0 and overflow[slot] = 1
        (`neighbor_capacity_kernel`) instead of growing, and its entries are not written. With
        `query_needed` (int array) the grid query and the compaction run only while query_needed[0] != 0;
        otherwise the lists of the last search stand (the scan stays outside the condition: on CUDA it
        allocates scratch, which a conditional body may not).
        (The grid is built outside a captured step: on CUDA, Warp's grid update copies the grid's
        description from one host buffer shared by every grid, so two grids rebuilt inside one graph
        would both read the last one's at replay.) A list that `builds_in_graph` bins `points` first when
        `rebuild` (moving points)."""
        if self._empty:
            return
        n = query.shape[0]

        def search():
            if rebuild and self.builds_in_graph:
                self.cells.build(points)
            self._query(query, points)

        if query_needed is None:
            search()
        else:
            run_if(query_needed, search)
        once(wp.utils.array_scan, self.counts[:n], self.offsets[1:], inclusive=True)
        once(wp.launch, neighbor_capacity_kernel, dim=1, inputs=[self.largest, self.offsets, n, self.stride, self.indices.shape[0], int(slot)],
                  outputs=[ok, overflow], device=self.device)
        self._compact(query, points, ok, self._always if query_needed is None else query_needed)

    def _query(self, query: wp.array, points: wp.array) -> None:
        """counts, scratch (up to the stride) and `largest` from one grid query per query point."""
        once(self.largest.zero_)
        if self.cells is not None:
            launch_particles(cell_query_kernel, query.shape[0], [query, *self.cells.query_inputs(), self.h, self.exclude_self, self.stride,
                                                                 self.near, self.near_dims, self.lo],
                             [self.scratch, self.counts, self.largest], device=self.device, per_range=("largest",))
            return
        launch_particles(query_neighbors, query.shape[0], [self.grid.id, query, points, self.lo, self.hi, self.period, self.h,
                                                           self.exclude_self, self.stride, self.near, self.near_dims],
                         [self.scratch, self.counts, self.largest], device=self.device, per_range=("largest",))

    def _compact(self, query: wp.array, points: wp.array, ok: wp.array, needed: wp.array) -> None:
        """Scratch -> CSR with the pair gradients and weights, unless ok[0] = 0 or needed[0] = 0 (device only; capturable)."""
        launch_particles(compact_neighbors, query.shape[0], [query, points, self.scratch, self.counts, self.offsets, self.stride, self.kernel,
                                                             ok, needed], [self.indices, self.pair_grad, self.pair_w], device=self.device)

    def arrays(self) -> tuple:
        """Every array and launch constant a captured `compact` and the passes reading the list depend on."""
        search = self.cells.arrays() if self.cells is not None else (self.grid.id,)
        return (self.offsets, self.counts, self.scratch, self.indices, self.pair_grad, self.pair_w, self.stride, self._empty, self.near, *search)


@wp.kernel
def cell_keys(points: wp.array(dtype=wp.vec3), lo: wp.vec3, cell: float, dims: wp.vec3i,
              keys: wp.array(dtype=int), values: wp.array(dtype=int)):
    i = wp.tid()
    p = (points[i] - lo) / cell
    cx = wp.clamp(int(wp.floor(p[0])), 0, dims[0] - 1)
    cy = wp.clamp(int(wp.floor(p[1])), 0, dims[1] - 1)
    cz = wp.clamp(int(wp.floor(p[2])), 0, dims[2] - 1)
    keys[i] = (cz * dims[1] + cy) * dims[0] + cx
    values[i] = i


def cell_order(points: wp.array, *, lo, hi, cell: float, device) -> wp.array:
    """Permutation that sorts points by grid cell (stable), shape (n,), int32."""
    n = points.shape[0]
    extent = np.asarray(hi, dtype=float) - np.asarray(lo, dtype=float)
    dims = [max(1, int(np.ceil(e / cell))) for e in extent]
    while dims[0] * dims[1] * dims[2] >= 2**31:
        dims = [max(1, d // 2) for d in dims]
        cell *= 2.0
    keys = wp.empty(2 * n, dtype=int, device=device)
    values = wp.empty(2 * n, dtype=int, device=device)
    wp.launch(cell_keys, dim=n, inputs=[points, wp.vec3(*lo), float(cell), wp.vec3i(*dims)], outputs=[keys, values], device=device)
    wp.utils.radix_sort_pairs(keys, values, n)
    return values[:n]


@wp.kernel
def any_within_kernel(grid: wp.uint64, query: wp.array(dtype=wp.vec3), points: wp.array(dtype=wp.vec3), radius: float,
                      found: wp.array(dtype=int)):
    i = wp.tid()
    x = query[i]
    hit = int(0)
    for j in wp.hash_grid_query(grid, x, radius):
        if wp.length(x - points[j]) < radius:
            hit = 1
    found[i] = hit


def any_within(query, points, radius: float, device: str = "cpu") -> np.ndarray:
    """Host helper: mask (n,) of query points (n, 3) with a point of `points` (m, 3) closer than radius."""
    if len(points) == 0 or len(query) == 0:
        return np.zeros(len(query), dtype=bool)
    warp_runtime.init()
    q = wp.array(np.asarray(query, dtype=np.float32), dtype=wp.vec3, device=device)
    p = wp.array(np.asarray(points, dtype=np.float32), dtype=wp.vec3, device=device)
    grid = wp.HashGrid(128, 128, 128, device=device)
    grid.build(p, radius)
    found = wp.zeros(len(query), dtype=int, device=device)
    wp.launch(any_within_kernel, dim=len(query), inputs=[grid.id, q, p, float(radius)], outputs=[found], device=device)
    return found.numpy().astype(bool)

