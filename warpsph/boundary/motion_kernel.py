"""The Warp kernel that places moving boundary particles (`Model.move_boundaries`; the poses come from
`boundary.motion.BoundaryGroup.pose`)."""
from __future__ import annotations

import warp as wp

wp.set_module_options({"enable_backward": False})  # forward simulation only: half the compile time


@wp.kernel
def move_boundary_kernel(rest: wp.array(dtype=wp.vec3), motion: wp.array(dtype=int), pivot: wp.array(dtype=wp.vec3),
                         state: wp.array(dtype=wp.vec3), position: wp.array(dtype=wp.vec3), velocity: wp.array(dtype=wp.vec3),
                         motion_velocity: wp.array(dtype=wp.vec3), angular_velocity: wp.array(dtype=wp.vec3)):
    """Rigid kinematic motion: x = c(t) + R (x0 - c0), velocity (and motion velocity) v + omega x (x - c(t)); state rows per
    obstacle k: R rows at 6k..6k+2, then c(t), v, omega."""
    b = wp.tid()
    k = motion[b]
    if k >= 0:
        base = 6 * k
        d = rest[b] - pivot[k]
        x = state[base + 3] + wp.vec3(wp.dot(state[base], d), wp.dot(state[base + 1], d), wp.dot(state[base + 2], d))
        position[b] = x
        velocity[b] = state[base + 4] + wp.cross(state[base + 5], x - state[base + 3])
        motion_velocity[b] = velocity[b]
        angular_velocity[b] = state[base + 5]
