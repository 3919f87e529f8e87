"""Akinci et al. 2012 boundary volumes: V_b = 1 / sum_k W_bk over all boundary neighbours (self included)."""
from __future__ import annotations

import warp as wp

from ..neighbors import NeighborList
from ..sph import KernelParams, cubic_w, displacement

wp.set_module_options({"enable_backward": False})  # forward simulation only: half the compile time


@wp.kernel
def boundary_volume_kernel(offsets: wp.array(dtype=int), indices: wp.array(dtype=int), points: wp.array(dtype=wp.vec3), kp: KernelParams,
                           volumes: wp.array(dtype=float)):
    """volumes[b] = 1 / (W(0) + sum_k W(x_bk)) over b's listed neighbours k [m^d]."""
    b = wp.tid()
    xb = points[b]
    s = cubic_w(0.0, kp)
    n = offsets[b]
    n_end = offsets[b + 1]
    while n < n_end:
        s += cubic_w(wp.length(displacement(xb, points[indices[n]], kp.period)), kp)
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
    wp.launch(boundary_volume_kernel, dim=n, inputs=[nl.offsets, nl.indices, points, kp], outputs=[volumes], device=device)
    return volumes
