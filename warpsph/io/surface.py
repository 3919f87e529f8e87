"""Fluid surface meshes reconstructed from the particle frames of a warpsph USD file.

:func:`reconstruct` turns one frame's particles into a triangle mesh with pysplashsurf (SPH colour
field + marching cubes, MIT licence, numpy only; the ``surface`` extra: ``pip install 'warpsph[surface]'``).
:func:`write_surface_layer` does it for every frame of a particle file and writes a *surface layer*: a
USD file that sublayers the particle file (by a relative path) and adds a time-sampled ``UsdGeom.Mesh``
``/World/<Fluid>Surface`` (points, faceVertexCounts/Indices, vertex normals, vertex velocities
interpolated from the particles, extent) bound to the water material. The particle file opens alone as
before; the surface file opens alone too (it shows the surface over the particles, walls and
obstacles of the sublayer; a missing particle file leaves the mesh alone on the stage).

The layer is written to a private file ``<output>.tmp-<pid>-<n>.usdc`` (saved every few frames, so
memory stays flat) and renamed onto the output when every frame is done: a killed run leaves the
output as it was (the CLI's empty reservation) and a private file that the next run of that name removes.
"""
from __future__ import annotations

import itertools
import math
import os
import pathlib
import time
from dataclasses import dataclass, field

import numpy as np
from pxr import Gf, Sdf, Tf, Usd, UsdGeom, Vt

from ..errors import WarpsphError
from ..params import defaults
from .usd import UsdWriter, bind_material, define_materials, remove_stale_private_files

_seq = itertools.count()
_SAVE_EVERY = 16  # frames between saves of the private layer (a saved crate layer releases its values)


class SurfaceError(WarpsphError):
    """A surface reconstruction a user asked for cannot be made: `<file>: <key>: <reason>`."""

    def __init__(self, path, key, reason):
        super().__init__(f"{path}: {key}: {reason}")


def default_params() -> dict:
    """The [output.surface] defaults (warpsph.scene.SURFACE)."""
    from ..scene import SURFACE

    return defaults(SURFACE)


def _pysplashsurf(path):
    try:
        import pysplashsurf
    except ImportError:
        raise SurfaceError(path, "surface", "needs pysplashsurf: pip install 'warpsph[surface]'") from None
    return pysplashsurf


@dataclass
class SurfaceMesh:
    """A triangle mesh: vertices (M, 3) [m], triangles (K, 3) vertex indices (counter-clockwise seen from
    outside), normals (M, 3) unit outward, velocities (M, 3) [m/s] interpolated from the particles."""

    vertices: np.ndarray
    triangles: np.ndarray
    normals: np.ndarray
    velocities: np.ndarray


def reconstruct(positions, velocities, particle_radius: float, params: dict | None = None, *, path="surface") -> SurfaceMesh:
    """The surface of one frame: positions, velocities (N, 3) [m, m/s], particle radius r [m], `params`
    an [output.surface] dict (missing keys: defaults). An empty frame gives an empty mesh; particles whose
    position or velocity is not finite (a blown-up frame; pysplashsurf panics on them) are left out."""
    p = {**default_params(), **(params or {})}
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    vel = np.asarray(velocities if velocities is not None else np.zeros_like(pos), dtype=np.float64).reshape(-1, 3)
    finite = np.isfinite(pos).all(axis=1) & np.isfinite(vel).all(axis=1)
    pos, vel = np.ascontiguousarray(pos[finite]), np.ascontiguousarray(vel[finite])
    empty = SurfaceMesh(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32), np.zeros((0, 3), np.float32),
                        np.zeros((0, 3), np.float32))
    if len(pos) == 0:
        return empty
    pss = _pysplashsurf(path)
    smoothing = int(p["smoothing_iterations"])
    result = pss.reconstruction_pipeline(
        pos, attributes_to_interpolate={"velocity": vel}, particle_radius=float(particle_radius),
        smoothing_length=float(p["smoothing_length"]), cube_size=float(p["cube_size"]),
        iso_surface_threshold=float(p["iso_threshold"]), compute_normals=True,
        mesh_smoothing_iters=smoothing or None, mesh_smoothing_weights=True,
        decimate_barnacles=bool(p["decimate"]), mesh_cleanup=bool(p["decimate"]))
    mesh_data = result[0] if isinstance(result, tuple) else result
    mesh = mesh_data.mesh
    v = np.asarray(mesh.vertices, dtype=np.float32).reshape(-1, 3)
    t = np.asarray(mesh.triangles, dtype=np.int32).reshape(-1, 3)
    if len(t) == 0:
        return empty
    attrs = mesh_data.point_attributes
    normals = np.asarray(attrs["normals"], dtype=np.float32).reshape(-1, 3) if "normals" in attrs else _vertex_normals(v, t)
    vv = np.asarray(attrs["velocity"], dtype=np.float32).reshape(-1, 3) if "velocity" in attrs else np.zeros_like(v)
    return SurfaceMesh(v, t, normals, vv)


def _vertex_normals(v, t):
    """Area-weighted vertex normals (M, 3) of triangles t over vertices v."""
    fn = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    n = np.zeros_like(v)
    for k in range(3):
        np.add.at(n, t[:, k], fn)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)


def particle_volume(count: int, particle_radius: float, dimension: int = 3) -> float:
    """The volume the particles stand for: N (2r)^d [m^d]."""
    return count * (2.0 * particle_radius) ** dimension


def mesh_volume(mesh: SurfaceMesh) -> float:
    """Enclosed volume [m^3] of a closed, outward-oriented triangle mesh (divergence theorem)."""
    if len(mesh.triangles) == 0:
        return 0.0
    a, b, c = (mesh.vertices[mesh.triangles[:, k]].astype(np.float64) for k in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


@dataclass
class ParticleFile:
    """The fluid of a warpsph particle USD file, read frame by frame: `times` the frame numbers,
    `fluid_path` the Points prim, `radius` r [m], `dimension`, `surface` its recorded [output.surface]."""

    path: pathlib.Path
    stage: object
    fluid: object
    times: list
    radius: float
    dimension: int
    fps: float
    surface: dict = field(default_factory=dict)

    @property
    def fluid_path(self) -> str:
        return str(self.fluid.GetPath())

    def frame(self, t):
        """(positions (N, 3), velocities (N, 3) or None) at frame t."""
        pts = self.fluid.GetPointsAttr().Get(Usd.TimeCode(t))
        vel = self.fluid.GetVelocitiesAttr().Get(Usd.TimeCode(t))
        pos = np.array(pts, dtype=np.float64).reshape(-1, 3) if pts is not None else np.zeros((0, 3))
        v = np.array(vel, dtype=np.float64).reshape(-1, 3) if vel is not None and len(vel) == len(pos) else None
        return pos, v


def open_particles(path) -> ParticleFile:
    """Open a particle file written by warpsph; SurfaceError when it is not one."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise SurfaceError(path, "input", "no such file")
    try:
        stage = Usd.Stage.Open(str(path))
    except Exception:
        stage = None
    if stage is None:
        raise SurfaceError(path, "input", "not a readable USD file")
    world = stage.GetPrimAtPath("/World")
    fluid = None
    if world:
        for prim in Usd.PrimRange(world):
            if prim.GetPath().HasPrefix(Sdf.Path("/World/Boundary")):
                continue
            if prim.IsA(UsdGeom.Points):
                fluid = UsdGeom.Points(prim)
                break
    if fluid is None:
        raise SurfaceError(path, "/World", "no particle Points prim (not a warpsph particle file)")
    meta = stage.GetRootLayer().customLayerData
    radius = meta.get("warpsph:particleRadius") or (world.GetAttribute("warpsph:particleRadius").Get() if world else None)
    if not radius:
        raise SurfaceError(path, "warpsph:particleRadius", "missing (not a warpsph particle file)")
    dimension = int(meta.get("warpsph:dimension") or 3)
    times = [float(t) for t in fluid.GetPointsAttr().GetTimeSamples()]
    surface = dict(meta.get("warpsph:surface") or {})
    return ParticleFile(path, stage, fluid, times, float(radius), dimension, stage.GetTimeCodesPerSecond(), surface)


def parse_frames(text: str | None, times: list, path) -> list:
    """The frames of `times` selected by 'A:B' (frame numbers, both included; either may be left out) or 'N'."""
    if not times:
        raise SurfaceError(path, "/World", "the particle file holds no frames")
    if text is None:
        return list(times)
    try:
        if ":" in text:
            a, b = text.split(":", 1)
            lo = float(a) if a.strip() else -math.inf
            hi = float(b) if b.strip() else math.inf
        else:
            lo = hi = float(text)
    except ValueError:
        raise SurfaceError(path, "--frames", f"expected A:B or N (frame numbers), got '{text}'") from None
    chosen = [t for t in times if lo <= t <= hi]
    if not chosen:
        span = f"{times[0]:g} to {times[-1]:g}" if times else "none"
        raise SurfaceError(path, "--frames", f"no frame in '{text}' (the file has frames {span})")
    return chosen


@dataclass
class SurfaceSummary:
    """What write_surface_layer did: frames, seconds per frame (reconstruction + authoring), mesh sizes."""

    output: pathlib.Path
    frames: int = 0
    seconds: list = field(default_factory=list)
    triangles: list = field(default_factory=list)
    volume_ratio: list = field(default_factory=list)  # mesh volume / N (2r)^3 per frame

    @property
    def seconds_per_frame(self) -> float:
        return float(np.mean(self.seconds)) if self.seconds else 0.0


def surface_prim_path(particles: ParticleFile) -> str:
    return f"{particles.fluid_path}Surface"


def write_surface_layer(particles: ParticleFile, output, *, frames=None, params=None, progress=None) -> SurfaceSummary:
    """Reconstruct `frames` (frame numbers; None: all) of `particles` and write the surface layer to
    `output` (.usdc/.usda/.usd), which is replaced when done. `params`: [output.surface] values;
    `progress(done, total)` is called after every frame."""
    output = pathlib.Path(output)
    if particles.dimension != 3:
        raise SurfaceError(particles.path, "warpsph:dimension", "surface meshes need a 3D run")
    if output.resolve() == particles.path.resolve():
        raise SurfaceError(output, "--output", "is the particle file itself")
    params = {**default_params(), **(params or {})}
    frames = list(particles.times if frames is None else frames)
    _pysplashsurf(particles.path)  # fail before anything is written
    remove_stale_private_files(output)
    tmp = output.with_name(f"{output.name}.tmp-{os.getpid()}-{next(_seq)}{output.suffix if output.suffix != '.usd' else '.usdc'}")
    layer = Sdf.Layer.CreateNew(str(tmp))
    if layer is None:
        raise OSError(f"cannot create USD file {tmp}")
    summary = SurfaceSummary(output)
    try:
        layer.subLayerPaths = [os.path.relpath(particles.path.resolve(), output.resolve().parent)]
        stage = Usd.Stage.Open(layer)
        stage.SetEditTarget(Usd.EditTarget(layer))
        attrs = define_surface_stage(stage, layer, fps=particles.fps, radius=particles.radius,
                                     particles_path=str(layer.subLayerPaths[0]), mesh_path=surface_prim_path(particles),
                                     params=params)
        stage.SetStartTimeCode(frames[0] if frames else 0)
        stage.SetEndTimeCode(frames[-1] if frames else 0)
        for k, t in enumerate(frames):
            t0 = time.perf_counter()
            pos, vel = particles.frame(t)
            m = reconstruct(pos, vel, particles.radius, params, path=particles.path)
            _author(attrs, m, t)
            summary.seconds.append(time.perf_counter() - t0)
            summary.triangles.append(len(m.triangles))
            summary.volume_ratio.append(mesh_volume(m) / particle_volume(len(pos), particles.radius) if len(pos) else 0.0)
            summary.frames += 1
            if (k + 1) % _SAVE_EVERY == 0 and not layer.Save():
                raise OSError(f"cannot save USD file {tmp}")
            if progress is not None:
                progress(k + 1, len(frames))
        stage = None
        if not layer.Save():
            raise OSError(f"cannot save USD file {tmp}")
        layer = None
        os.replace(tmp, output)
    finally:
        try:
            os.unlink(tmp)
        except OSError:
            pass
    return summary


def define_surface_stage(stage, layer, *, fps, radius, particles_path, mesh_path, params) -> list:
    """Author the surface layer's stage settings, metadata (customLayerData), materials and the Mesh prim
    `mesh_path` on `stage` (whose edit target is `layer`); the Mesh's time-sampled attributes, for _author."""
    stage.SetTimeCodesPerSecond(fps)
    stage.SetFramesPerSecond(fps)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())
    layer.customLayerData = {"warpsph:particleRadius": float(radius), "warpsph:dimension": 3,
                             "warpsph:particles": str(particles_path),
                             "warpsph:surface": {k: v for k, v in params.items()}}
    mesh = UsdGeom.Mesh.Define(stage, mesh_path)
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreateOrientationAttr(UsdGeom.Tokens.rightHanded)
    mesh.CreateDoubleSidedAttr(False)
    mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
    mesh.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(0.15, 0.45, 0.9)]))
    attrs = [mesh.CreatePointsAttr(), mesh.CreateFaceVertexCountsAttr(), mesh.CreateFaceVertexIndicesAttr(),
             mesh.CreateNormalsAttr(), mesh.CreateVelocitiesAttr(), mesh.CreateExtentAttr()]
    looks = define_materials(stage)
    bind_material(mesh.GetPrim(), looks["water"])
    return attrs


def _set_sample(attr, value, t) -> None:
    attr.Set(value, Usd.TimeCode(t))


def _author(attrs, m: SurfaceMesh, t: float, set_sample=_set_sample) -> None:
    """Author mesh `m` at time t on the Mesh attributes of define_surface_stage; `set_sample(attr, value, t)`
    writes one sample (SurfaceWriter: into the current chunk)."""
    points, counts, indices, normals, velocities, extent = attrs
    n = len(m.triangles)
    if len(m.vertices):
        set_sample(points, Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(m.vertices)), t)
        set_sample(normals, Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(m.normals)), t)
        set_sample(velocities, Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(m.velocities)), t)
        set_sample(indices, Vt.IntArray.FromNumpy(np.ascontiguousarray(m.triangles.reshape(-1).astype(np.int32))), t)
        set_sample(counts, Vt.IntArray.FromNumpy(np.full(n, 3, np.int32)), t)
        lo, hi = m.vertices.min(axis=0), m.vertices.max(axis=0)
        set_sample(extent, Vt.Vec3fArray([Gf.Vec3f(*map(float, lo)), Gf.Vec3f(*map(float, hi))]), t)
    else:
        for a in (points, normals, velocities):
            set_sample(a, Vt.Vec3fArray(), t)
        set_sample(indices, Vt.IntArray(), t)
        set_sample(counts, Vt.IntArray(), t)
        set_sample(extent, Vt.Vec3fArray([Gf.Vec3f(0.0), Gf.Vec3f(0.0)]), t)


def surface_output_path(particle_output) -> pathlib.Path:
    """The surface layer's name beside a particle file: RUN.usdc -> RUN.surface.usdc (any USD suffix)."""
    p = pathlib.Path(particle_output)
    return p.with_name(f"{p.stem}.surface.usdc")


def require_surface(path, dimension: int, key: str = "--surface") -> None:
    """SurfaceError unless a run of `dimension` can write surfaces here (3D, pysplashsurf installed)."""
    if int(dimension) != 3:
        raise SurfaceError(path, key, "surface meshes need a 3D scene")
    _pysplashsurf(path)


class SurfaceWriter(UsdWriter):
    """The surface layer of a run, written frame by frame while it runs (`warpsph run --surface`): the
    layer format of write_surface_layer (it sublayers the particle file `particles`), saved and published
    after every frame by the particle writer's machinery (io/usd_publish.py: value-clip chunks in
    `<path>.clips/`, clip set "surface", merged at close), so an interrupted or failed run leaves every
    surface frame written so far readable. `.usdc`/`.usd` (crate) only."""

    _clip_set = "surface"

    def __init__(self, path, particles, *, fps: float, fluid_name: str, particle_radius: float, params=None):
        path = pathlib.Path(path)
        self._params = {**default_params(), **(params or {})}
        self._extra_sublayers = (os.path.relpath(pathlib.Path(particles).resolve(), path.resolve().parent),)
        self._mesh_name = f"{fluid_name}Surface"
        self.seconds = []  # per frame: reconstruction + save [s]
        self.triangles = []
        super().__init__(path, fps=fps, dimension=3, fluid_name=fluid_name, particle_radius=particle_radius, ascii=False)

    def _build_stage(self):
        self._surface_attrs = define_surface_stage(
            self._stage, self._layer, fps=self.fps, radius=self.particle_radius, particles_path=self._extra_sublayers[0],
            mesh_path=f"/World/{Tf.MakeValidIdentifier(self._mesh_name)}", params=self._params)
        self._stage.SetStartTimeCode(0)
        self._stage.SetEndTimeCode(0)

    def write_surface(self, frame: int, positions, velocities) -> SurfaceMesh:
        """Reconstruct the surface of one frame's particles (N, 3) [m, m/s] and save it at `frame`."""
        self._check_open()
        t0 = time.perf_counter()
        m = reconstruct(positions, velocities, self.particle_radius, self._params, path=self.path)
        _author(self._surface_attrs, m, frame, self._set)
        nbytes = 36 * len(m.vertices) + 16 * len(m.triangles)
        self._save_frame(int(frame), nbytes, nbytes)
        self.seconds.append(time.perf_counter() - t0)
        self.triangles.append(len(m.triangles))
        return m


def read_surface(path, frame=None):
    """(vertices (M, 3), triangles (K, 3)) of the first Mesh named *Surface under /World at `frame`
    (None: the first time sample) of a surface layer."""
    stage = Usd.Stage.Open(str(path))
    if stage is None:
        raise OSError(f"cannot open USD file {path}")
    for prim in Usd.PrimRange(stage.GetPrimAtPath("/World")):
        if prim.IsA(UsdGeom.Mesh) and prim.GetName().endswith("Surface"):
            mesh = UsdGeom.Mesh(prim)
            times = mesh.GetPointsAttr().GetTimeSamples()
            t = Usd.TimeCode(times[0] if frame is None and times else (frame or 0))
            v = np.array(mesh.GetPointsAttr().Get(t) or [], dtype=np.float32).reshape(-1, 3)
            idx = np.array(mesh.GetFaceVertexIndicesAttr().Get(t) or [], dtype=np.int64).reshape(-1, 3)
            return v, idx
    raise OSError(f"{path}: no surface mesh under /World")


__all__ = ["SurfaceMesh", "SurfaceError", "SurfaceWriter", "surface_output_path", "require_surface", "reconstruct", "write_surface_layer", "open_particles", "parse_frames",
           "particle_volume", "mesh_volume", "read_surface", "default_params"]
