"""Model (static arrays), State (per-particle arrays that change) and ModelBuilder (scene -> arrays)."""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import warp as wp

from .analytic import taylor_green_block_velocity

from .boundary.fill import inside_mesh_by, outside_obstacles
from .boundary.lattice import box_wall_count, box_wall_particles, fluid_block_count, fluid_block_particles
from .boundary.motion import BoundaryGroup, obstacle_keyframes
from .boundary.motion_kernel import move_boundary_kernel
from .boundary.volumes import boundary_volumes
from .neighbors import any_within
from .sph import kernel_params, particle_mass

wp.set_module_options({"enable_backward": False})  # forward simulation only: half the compile time


@dataclass
class Model:
    """Static data of a simulation (Newton-style Model/State split).

    boundary_position: boundary particle positions [m], shape (boundary_count,), vec3.
    boundary_velocity: the velocity the fluid meets at each boundary particle (no-slip, curls) [m/s],
      shape (boundary_count,), vec3: a sliding wall's prescribed velocity, a moving obstacle's rigid velocity.
    boundary_motion_velocity: how fast the boundary particle itself moves, dx_b/dt [m/s], same shape:
      zero on walls (a sliding lid keeps its particles in place), the rigid velocity on moving obstacles.
    boundary_psi: rest density times Akinci volume rho0 V_b [kg], shape (boundary_count,), float.
    boundary_noslip: 1 for no-slip walls, 0 for free-slip, shape (boundary_count,), float.
    """

    device: str
    dimension: int
    particle_radius: float
    support_radius: float
    rest_density: float
    particle_mass: float
    gravity: tuple
    domain_lo: tuple
    domain_hi: tuple
    period: tuple
    kernel: object
    fluid_count: int
    boundary_count: int
    boundary_position: wp.array
    boundary_velocity: wp.array
    boundary_psi: wp.array
    boundary_noslip: wp.array
    boundary_groups: list = field(default_factory=list)
    boundary_angular_velocity: wp.array = None
    """Angular velocity of the wall a boundary particle belongs to [rad/s], shape (boundary_count,), vec3."""
    boundary_motion_velocity: wp.array = None
    """dx_b/dt of each boundary particle [m/s], shape (boundary_count,), vec3 (class docstring)."""
    boundary_rest_position: wp.array = None
    """Boundary positions at t = 0 [m], shape (boundary_count,), vec3 (moving obstacles start there)."""
    boundary_motion: wp.array = None
    """Per boundary particle: index of its obstacle's motion in motion_* (-1: the particle does not move)."""
    motion_pivot: wp.array = None
    """Per moving obstacle: pivot at t = 0 [m], vec3."""
    motion_state: wp.array = None
    """Per moving obstacle and step: rotation R(t) (mat33) and pivot c(t), v, omega (vec3) packed as
    4 x 3 rows of a mat33 pair; uploaded each step (a few floats per obstacle)."""

    def __post_init__(self):
        if self.boundary_motion_velocity is None:  # boundaries that do not move (a Model built without ModelBuilder)
            self.boundary_motion_velocity = wp.zeros(max(self.boundary_count, 1), dtype=wp.vec3, device=self.device)

    @property
    def moving(self) -> bool:
        """Whether any boundary particle moves (then the wall grid is rebuilt every step)."""
        return any(g.moving for g in self.boundary_groups)

    def move_boundaries(self, t: float) -> None:
        """Place moving boundary particles at time t [s] and set their rigid velocity v + omega x (x - c(t))."""
        if not self.moving:
            return
        rows = []
        for g in self.boundary_groups:
            if g.moving:
                R, c, v, w = g.pose(t)
                rows.append(np.concatenate([R, np.stack([c, v, w])]))
        self.motion_state.assign(np.asarray(rows, dtype=np.float32).reshape(-1, 3))
        wp.launch(move_boundary_kernel, dim=self.boundary_count,
                  inputs=[self.boundary_rest_position, self.boundary_motion, self.motion_pivot, self.motion_state],
                  outputs=[self.boundary_position, self.boundary_velocity, self.boundary_motion_velocity, self.boundary_angular_velocity],
                  device=self.device)

    @property
    def spacing(self) -> float:
        """Lattice spacing 2r [m]."""
        return 2.0 * self.particle_radius


class State:
    """Per-particle arrays that change during a run, all shape (fluid_count,), on the model's device.

    position [m] vec3, velocity [m/s] vec3, density [kg/m^3], pressure [Pa], particle_id (stable ids,
    int32, kept through cell reordering), plus solver and plug-in fields registered with `add_field`
    (warm-start pressures, angular velocity [rad/s], ...). Every field is permuted by `reorder`.
    """

    def __init__(self, device: str):
        self.device = device
        self.fields: dict[str, wp.array] = {}

    def add_field(self, name: str, array: wp.array) -> wp.array:
        """Register a per-particle array that must follow the particles when they are reordered."""
        self.fields[name] = array
        setattr(self, name, array)
        return array

    def reorder(self, permutation: wp.array) -> None:
        """Permute every field in place so that new[i] = old[permutation[i]] (each array keeps its address,
        so a captured step stays valid)."""
        scratch = {}
        for arr in self.fields.values():
            tmp = scratch.get(arr.dtype)
            if tmp is None or tmp.shape != arr.shape:
                tmp = scratch[arr.dtype] = wp.empty_like(arr)
            wp.launch(gather_kernel, dim=arr.shape[0], inputs=[arr, permutation], outputs=[tmp], device=self.device)
            wp.copy(arr, tmp)


@wp.kernel
def gather_kernel(src: wp.array(dtype=Any), perm: wp.array(dtype=int), dst: wp.array(dtype=Any)):
    """dst[i] = src[perm[i]] (State.reorder)."""
    i = wp.tid()
    dst[i] = src[perm[i]]


for _dtype in (wp.vec3, wp.float32, wp.int32):  # the State fields' types, compiled with the module (CUDA ahead of time too)
    wp.overload(gather_kernel, {"src": wp.array(dtype=_dtype), "dst": wp.array(dtype=_dtype)})


FLUID_BYTES = {2: 1024, 3: 2048}
"""Memory per fluid particle [bytes] of a running simulation (state, solver fields, neighbour lists),
rounded up from measurements of the 3D dam break (about 1.7-2.2 kB at r = 0.012-0.02 m)."""
BOUNDARY_BYTES = 512
"""Memory per boundary particle [bytes]: its arrays plus the transient ones of the wall sampler."""
MESH_CANDIDATE_BYTES = 200
"""Memory per candidate point of the mesh surface sampler [bytes] (position, face, barycentrics, grid keys)."""
MAX_PARTICLES = 2**31 - 1
"""Particle ids and neighbour indices are int32."""


@dataclass
class SizeEstimate:
    """Particle counts and memory [bytes] a scene needs, estimated before anything is allocated."""

    fluid: float
    boundary: float
    memory: float

    def text(self) -> str:
        return (f"about {_count_text(self.fluid)} fluid and {_count_text(self.boundary)} boundary particles, "
                f"about {_bytes_text(self.memory)} of memory")


def _count_text(n: float) -> str:
    return f"{n:.3g}" if n >= 1e6 or not math.isfinite(n) else str(int(n))


def _bytes_text(b: float) -> str:
    if not math.isfinite(b):
        return "unbounded"
    for unit, size in (("PB", 1e15), ("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if b >= size:
            return f"{b / size:.3g} {unit}"
    return f"{b / 1e3:.3g} kB"


def available_memory(device: str = "cpu") -> float:
    """Memory [bytes] a run may use: the host's available memory (/proc/meminfo MemAvailable, else
    free pages), and no more than the GPU's free memory on a CUDA device."""
    host = math.inf
    try:
        with open("/proc/meminfo") as f:
            host = next(int(line.split()[1]) * 1024.0 for line in f if line.startswith("MemAvailable:"))
    except (OSError, StopIteration, ValueError, IndexError):
        try:
            host = float(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
        except (OSError, ValueError, AttributeError):
            pass
    if str(device).startswith("cuda"):
        try:
            host = min(host, float(wp.get_device(device).free_memory))
        except Exception:  # noqa: BLE001 - an unknown device is reported by Simulation
            pass
    return host


class ModelBuilder:
    """Turns a validated `Scene` into a `Model` and an initial `State`."""

    def __init__(self, scene, device: str = "cpu"):
        self.scene = scene
        self.device = device
        self._size_checked = False

    def estimate(self) -> SizeEstimate:
        """Fluid and boundary particle counts (upper bounds) and the memory [bytes] they need, computed
        from the scene's boxes and mesh areas without building any particle."""
        return SizeEstimate(*map(sum, zip(*self._estimates().values())))

    def _estimates(self) -> dict:
        """Scene key -> (fluid count, boundary count, memory [bytes]) of each block, wall and obstacle."""
        sim = self.scene.simulation
        d, r = sim.dimension, sim.particle_radius
        out = {}
        for i, b in enumerate(self.scene.fluid_blocks):
            n = fluid_block_count(b.min, b.max, spacing=2 * r, dimension=d)
            # a mesh-shaped block's inside test samples its surface at spacing r / 2: about 29 candidates per (r/2)^2
            candidates = 0.0 if b.mesh is None else 29.0 * b.mesh.area / (0.5 * r) ** 2
            out[f"fluid_blocks[{i}]"] = (n, 0.0, FLUID_BYTES[d] * n + MESH_CANDIDATE_BYTES * candidates)
        for i, w in enumerate(self.scene.walls):
            n = box_wall_count(w.min, w.max, spacing=2 * r, layers=w.layers, inside=w.inside, dimension=d)
            out[f"walls[{i}]"] = (0.0, n, BOUNDARY_BYTES * n)
        for i, ob in enumerate(self.scene.obstacles):
            s = ob.spacing or r
            n = 2.2 * ob.layers * ob.mesh.area / s**2  # about 1.8-2.2 samples per s^2 (boundary/mesh.py)
            candidates = 29.0 * ob.mesh.area / s**2  # the sampler's sub-edge 0.2 s lattice
            out[f"obstacles[{i}]"] = (0.0, n, BOUNDARY_BYTES * n + MESH_CANDIDATE_BYTES * candidates)
        return out

    def check_size(self) -> SizeEstimate:
        """`estimate()`, refused with a SceneError when the counts overflow int32 or the memory exceeds
        what is available; the key is simulation.particle_radius, or the block, wall or obstacle that
        needs most of it."""
        from .errors import SceneError

        parts = self._estimates()
        est = SizeEstimate(*map(sum, zip(*parts.values())))
        total = est.fluid + est.boundary
        available = available_memory(self.device)
        if total > MAX_PARTICLES or est.memory > available:
            limit = (f"more than the {MAX_PARTICLES} particles int32 indices allow" if total > MAX_PARTICLES
                     else f"more than the {_bytes_text(available)} available")
            worst = max(parts, key=lambda k: parts[k][2])
            key = worst if parts[worst][2] > 0.5 * est.memory and len(parts) > 1 and not worst.startswith("fluid") \
                else "simulation.particle_radius"
            raise SceneError(self.scene.path, key, f"particle_radius = {self.scene.simulation.particle_radius:g} m gives "
                             f"{est.text()}: "
                             f"{limit} (use a larger particle_radius or a smaller scene)")
        self._size_checked = True
        return est

    def fluid_positions(self) -> tuple[np.ndarray, np.ndarray]:
        """Fluid positions [m] (n, 3) and velocities [m/s] (n, 3) from the scene's fluid blocks, shaped by
        the obstacles: points inside a solid obstacle or closer than 2r to its boundary samples are left
        out, and so are points outside a closed container mesh."""
        if not self._size_checked:
            self.check_size()
        sim = self.scene.simulation
        pos, vel = [], []
        for block in self.scene.fluid_blocks:
            p = fluid_block_particles(block.min, block.max, spacing=2 * sim.particle_radius, dimension=sim.dimension)
            if block.mesh is not None:
                p = p[inside_mesh_by(block.mesh, p, sim.particle_radius)]
            pos.append(p)
            v = np.tile(np.asarray(block.velocity, dtype=np.float64), (len(p), 1))
            if block.taylor_green:
                v += taylor_green_block_velocity(p, block.min, block.max, block.taylor_green)
            vel.append(v)
        self._check_block_overlap(pos)
        pos, vel = np.concatenate(pos), np.concatenate(vel)
        if self.scene.obstacles:
            keep = self._outside_obstacles(pos)
            pos, vel = pos[keep], vel[keep]
        return pos, vel

    def _check_block_overlap(self, blocks: list) -> None:
        """Refuse mesh-shaped fluid blocks whose particles come within half a spacing (r) of another
        block's, i.e. blocks that overlap (box-shaped pairs are refused at load, scene/validation.py)."""
        from .errors import SceneError

        spacing = 2.0 * self.scene.simulation.particle_radius
        items = self.scene.fluid_blocks
        for i, (bi, pi) in enumerate(zip(items, blocks)):
            for j, (bj, pj) in enumerate(zip(items[:i], blocks)):
                if bi.mesh is None and bj.mesh is None or not len(pi) or not len(pj):
                    continue
                if any_within(pi, pj, 0.5 * spacing).any():
                    raise SceneError(self.scene.path, f"fluid_blocks[{i}]", f"overlaps fluid_blocks[{j}]: their particles "
                                     f"come closer than r = {0.5 * spacing:g} m (on top of each other)")

    def _outside_obstacles(self, points: np.ndarray) -> np.ndarray:
        """Mask of fluid lattice points that obstacles leave free (see `fluid_positions`)."""
        return outside_obstacles(points, self.scene.obstacles, self._obstacle_samples(),
                                 self.scene.simulation.particle_radius, self.scene.path)

    def _obstacle_samples(self) -> list:
        """Boundary samples [m] (k, 3) of every obstacle, computed once (deterministic, seeded)."""
        if not self.scene.obstacles:
            return []
        if getattr(self, "_samples", None) is None:
            from .boundary import mesh as meshes

            r = self.scene.simulation.particle_radius
            results = [meshes.cached_surface_samples(ob.mesh, ob.spacing or r, layers=ob.layers, inward=not ob.inside, seed=k)
                       for k, ob in enumerate(self.scene.obstacles)]
            self._samples = [samples for samples, _ in results]
            self.cache_hits = [hit for _, hit in results]
        return self._samples

    def boundary_particles(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list]:
        """Boundary positions (m, 3), velocities (m, 3), no-slip flags (m,) and the per-wall groups."""
        if not self._size_checked:
            self.check_size()
        sim = self.scene.simulation
        pos, vel, noslip, groups = [], [], [], []
        start = 0
        for wall in self.scene.walls:
            p = box_wall_particles(wall.min, wall.max, spacing=2 * sim.particle_radius, layers=wall.layers,
                                   inside=wall.inside, faces=wall.faces, dimension=sim.dimension)
            pos.append(p)
            vel.append(np.tile(np.asarray(wall.velocity, dtype=np.float64), (len(p), 1)))
            noslip.append(np.full(len(p), 1.0 if wall.slip == "no-slip" else 0.0))
            groups.append(BoundaryGroup(wall.name, start, start + len(p), tuple(wall.min), tuple(wall.max), wall.inside,
                                        tuple(wall.faces), tuple(wall.velocity), wall.slip, layers=wall.layers))
            start += len(p)
        for ob, p in zip(self.scene.obstacles, self._obstacle_samples()):
            pos.append(p)
            vel.append(np.zeros_like(p))
            noslip.append(np.full(len(p), 1.0 if ob.slip == "no-slip" else 0.0))
            lo, hi = ob.mesh.bounds
            groups.append(BoundaryGroup(ob.name, start, start + len(p), tuple(lo), tuple(hi), ob.inside, (), (0.0, 0.0, 0.0),
                                        ob.slip, mesh=ob.mesh, linear_velocity=tuple(ob.linear_velocity),
                                        angular_velocity=tuple(ob.angular_velocity), pivot=tuple(ob.pivot),
                                        keyframes=obstacle_keyframes(ob)))
            start += len(p)
        if not pos:
            return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), groups
        return np.concatenate(pos), np.concatenate(vel), np.concatenate(noslip), groups

    def finalize(self) -> tuple[Model, State]:
        """Build the Model and the initial State (positions, velocities, ids)."""
        sc = self.scene
        sim, dom, fl = sc.simulation, sc.domain, sc.fluid
        d, r = sim.dimension, sim.particle_radius
        h = 4.0 * r
        lo, hi = tuple(dom.min), tuple(dom.max)
        period = tuple((hi[a] - lo[a]) if dom.periodic[a] else 0.0 for a in range(3))
        kp = kernel_params(h, d, period)
        # the mass rule (fluid.particle_mass); by default a particle in the interior of the rest lattice has density rho0
        mass = particle_mass(fl.particle_mass, fl.rest_density, 2 * r, h, d)
        bpos, bvel, bnoslip, groups = self.boundary_particles()
        dev = self.device
        bpos_wp = wp.array(bpos.astype(np.float32), dtype=wp.vec3, device=dev)
        volumes = boundary_volumes(bpos_wp, kp, lo=lo, hi=hi, period=period, dimension=d, device=dev)
        psi = wp.array(volumes.numpy() * fl.rest_density, dtype=float, device=dev)
        model = Model(
            device=dev, dimension=d, particle_radius=r, support_radius=h, rest_density=fl.rest_density,
            particle_mass=float(mass), gravity=tuple(sim.gravity), domain_lo=lo, domain_hi=hi, period=period,
            kernel=kp, fluid_count=0, boundary_count=len(bpos), boundary_position=bpos_wp,
            boundary_velocity=wp.array(bvel.astype(np.float32), dtype=wp.vec3, device=dev),
            boundary_psi=psi, boundary_noslip=wp.array(bnoslip.astype(np.float32), dtype=float, device=dev),
            boundary_groups=groups,
            boundary_angular_velocity=wp.zeros(max(len(bpos), 1), dtype=wp.vec3, device=dev),
        )
        if model.moving:
            motion = np.full(len(bpos), -1, dtype=np.int32)
            moving = [g for g in groups if g.moving]
            for k, g in enumerate(moving):
                motion[g.start:g.stop] = k
            model.boundary_rest_position = wp.clone(bpos_wp)
            model.boundary_motion = wp.array(motion, dtype=int, device=dev)
            model.motion_pivot = wp.array(np.array([g.pivot for g in moving], dtype=np.float32), dtype=wp.vec3, device=dev)
            model.motion_state = wp.zeros(6 * len(moving), dtype=wp.vec3, device=dev)
            model.move_boundaries(0.0)
        pos, vel = self.fluid_positions()
        model.fluid_count = len(pos)
        state = State(dev)
        n = len(pos)
        state.add_field("position", wp.array(pos.astype(np.float32), dtype=wp.vec3, device=dev))
        state.add_field("velocity", wp.array(vel.astype(np.float32), dtype=wp.vec3, device=dev))
        state.add_field("density", wp.full(n, fl.rest_density, dtype=float, device=dev))
        state.add_field("pressure", wp.zeros(n, dtype=float, device=dev))
        state.add_field("particle_id", wp.array(np.arange(n, dtype=np.int32), dtype=int, device=dev))
        return model, state
