"""Akinci et al. 2012 boundary volumes: V_b = 1 / sum_k W_bk over all boundary neighbours (self included)."""
from __future__ import annotations

import warp as wp

from ..neighbors import NeighborList
from ..sph import KernelParams, cubic_w

wp.set_module_options({"enable_backward": False})  # forward simulation only: half the compile time


@wp.kernel
def boundary_volume_kernel(offsets: wp.array(dtype=int), pair_w: wp.array(dtype=float), kp: KernelParams, volumes: wp.array(dtype=float)):
    b = wp.tid()
    s = cubic_w(0.0, kp)
    n = offsets[b]
    n_end = offsets[b + 1]
    while n < n_end:
        s += pair_w[n]
        n += 1
    volumes[b] = 1.0 / s


def boundary_volumes(points: wp.array, kp: KernelParams, *, lo, hi, period, dimension: int, device) -> wp.array:
    """Volumes [m^d], shape (n,), of the boundary particles `points` taken all together."""
    n = points.shape[0]
    volumes = wp.zeros(n, dtype=float, device=device)
    if n == 0:
        return volumes
    nl = NeighborList(h=kp.h, lo=lo, hi=hi, period=period, device=device, exclude_self=True, dimension=dimension, kernel=kp)
    nl.build(points, points)
    wp.launch(boundary_volume_kernel, dim=n, inputs=[nl.offsets, nl.pair_w, kp], outputs=[volumes], device=device)
    return volumes
