"""USD animation writer for warpsph.

:class:`UsdWriter` writes the fluid as a time-sampled ``UsdGeom.Points`` prim
(``/World/<fluid_name>``), wall boxes as ``UsdGeom.Mesh`` prims under
``/World/Walls`` and optional debug boundary samples under ``/World/Boundary``.
The file at ``path`` is republished after every frame, so a run killed at any
moment (also during a save) leaves a file that opens with ``Usd.Stage.Open``
and holds every frame completed before the last save started.

The package is split by job, and every name stays importable from here:

* this module: :class:`UsdWriter` (prims, walls, obstacles, frames) and the
  geometry helpers it uses;
* :mod:`warpsph.io.usd_publish`: how the file is kept valid (value-clip
  chunks under ``<path>.clips/``, mirrors, the merge at close, free-space
  checks, private file names, :func:`remove_stale_private_files`); its
  docstring explains the crash-safety design;
* :mod:`warpsph.io.usd_looks`: materials (``MATERIALS``,
  :func:`define_materials`, :func:`bind_material`) and :func:`colormap`;
* :mod:`warpsph.io.usd_read`: :func:`read_frames`.
"""

from __future__ import annotations

import os
import pathlib
import shutil
import warnings

import numpy as np

# Crate files are read with pread, not memory-mapped: the writer reads back its own chunks (the merge at
# close), and mapped pages stay in the process's resident memory (+1 frame of data a frame read).
os.environ.setdefault("USDC_USE_PREAD", "1")
from pxr import Gf, Sdf, Tf, Usd, UsdGeom, Vt  # noqa: E402

from .usd_looks import _CONTAINER_OPACITY, _GREY, MATERIALS, bind_material, colormap, define_materials
from .usd_publish import _Publishing, _seq, _silent_unlink, remove_stale_private_files
from .usd_read import read_frames

__all__ = ["UsdWriter", "read_frames", "WALL_FACES", "MATERIALS", "define_materials", "bind_material", "colormap"]

WALL_FACES = ("-x", "+x", "-y", "+y", "-z", "+z")


# --------------------------------------------------------------------------- helpers


def _vec3(v, what):
    v = tuple(float(x) for x in v)
    if len(v) != 3:
        raise ValueError(f"{what} must have 3 components, got {len(v)}")
    return v


def _as_vec3f_array(a, n, what):
    a = np.ascontiguousarray(np.asarray(a, dtype=np.float32))
    if a.ndim != 2 or a.shape[1] != 3 or (n is not None and a.shape[0] != n):
        want = f"({n}, 3)" if n is not None else "(N, 3)"
        raise ValueError(f"{what} must have shape {want}, got {a.shape}")
    if a.shape[0] == 0:
        return Vt.Vec3fArray()
    return Vt.Vec3fArray.FromNumpy(a)


def _as_float_array(a, n, what):
    a = np.ascontiguousarray(np.asarray(a, dtype=np.float32))
    if a.ndim != 1 or (n is not None and a.shape[0] != n):
        raise ValueError(f"{what} must have shape ({n},), got {a.shape}")
    if a.shape[0] == 0:
        return Vt.FloatArray()
    return Vt.FloatArray.FromNumpy(a)


def _primvar_type(ncomp: int, half: bool):
    """The Sdf type of a primvar of 1 or 3 components: float[] / vector3f[], or half[] / half3[]."""
    if half:
        return Sdf.ValueTypeNames.HalfArray if ncomp == 1 else Sdf.ValueTypeNames.Half3Array
    return Sdf.ValueTypeNames.FloatArray if ncomp == 1 else Sdf.ValueTypeNames.Vector3fArray


def _as_int64_array(a, n, what):
    a = np.asarray(a)
    if a.ndim != 1 or a.shape[0] != n:
        raise ValueError(f"{what} must have shape ({n},), got {a.shape}")
    if a.size and not np.issubdtype(a.dtype, np.integer):
        raise ValueError(f"{what} must be integers, got dtype {a.dtype}")
    a = np.ascontiguousarray(a, dtype=np.int64)
    if a.shape[0] == 0:
        return Vt.Int64Array()
    return Vt.Int64Array.FromNumpy(a)


def _extent(points, pad):
    if len(points) == 0:
        return Vt.Vec3fArray([Gf.Vec3f(0.0), Gf.Vec3f(0.0)])
    lo = points.min(axis=0) - pad
    hi = points.max(axis=0) + pad
    return Vt.Vec3fArray([Gf.Vec3f(*map(float, lo)), Gf.Vec3f(*map(float, hi))])


def _box_face_quads(lo, hi, faces, inside):
    """Quads (4 corners each, counter-clockwise seen from the side the normal points to)."""
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    # corner loops whose right-hand normal points OUT of the box
    outward = {
        "-x": ([(x0, y0, z0), (x0, y0, z1), (x0, y1, z1), (x0, y1, z0)], (-1, 0, 0)),
        "+x": ([(x1, y0, z0), (x1, y1, z0), (x1, y1, z1), (x1, y0, z1)], (1, 0, 0)),
        "-y": ([(x0, y0, z0), (x1, y0, z0), (x1, y0, z1), (x0, y0, z1)], (0, -1, 0)),
        "+y": ([(x0, y1, z0), (x0, y1, z1), (x1, y1, z1), (x1, y1, z0)], (0, 1, 0)),
        "-z": ([(x0, y0, z0), (x0, y1, z0), (x1, y1, z0), (x1, y0, z0)], (0, 0, -1)),
        "+z": ([(x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1)], (0, 0, 1)),
    }
    quads = []
    for face in faces:
        loop, n = outward[face]
        if inside:  # container: fluid inside, normals point inward
            loop = loop[::-1]
            n = tuple(-c for c in n)
        quads.append((loop, n))
    return quads


# --------------------------------------------------------------------------- writer


class UsdWriter(_Publishing):
    """Writes an animation of particle frames to a USD stage (.usdc, or .usda by suffix or ascii=True)."""

    def __init__(
        self,
        path,
        *,
        fps: float,
        dimension: int,
        fluid_name: str = "Fluid",
        particle_radius: float,
        ascii: bool | None = None,
        metadata: dict | None = None,
        color_by: str = "none",
        color_max: float = 0.0,
        precision: str = "float",
    ):
        """`metadata`: extra customLayerData entries (e.g. "warpsph:surface", the scene's [output.surface]);
        `color_by`: "none" (one displayColor), "speed" or a scalar primvar's name (e.g. "vorticityMagnitude")
        mapped per particle by :func:`colormap` on [0, color_max] (0: the largest value so far);
        `precision`: "float" or "half" (the primvars as half[] / half3[]; points and velocities stay float)."""
        self.path = pathlib.Path(path)
        if precision not in ("float", "half"):
            raise ValueError(f"precision must be 'float' or 'half', got {precision!r}")
        self._half = precision == "half"
        self._half_overflow = set()  # primvars already warned about (a value beyond half's range)
        self._writing_frame = None
        self._color_by, self._color_max = str(color_by), float(color_max)
        self._color_seen = 0.0
        self._metadata = dict(metadata or {})
        suffix = self.path.suffix.lower()
        if suffix == ".usda":
            if ascii is False:
                raise ValueError(f"{self.path}: ascii=False conflicts with the .usda suffix")
            ascii = True
        elif suffix == ".usdc":
            if ascii:
                raise ValueError(f"{self.path}: ascii=True conflicts with the .usdc suffix")
            ascii = False
        elif suffix == ".usd":
            ascii = bool(ascii)
        else:
            raise ValueError(f"{self.path}: USD output needs a .usd, .usda or .usdc suffix")
        fps = float(fps)
        if not (fps > 0 and np.isfinite(fps)):
            raise ValueError(f"fps must be positive, got {fps}")
        if dimension not in (2, 3):
            raise ValueError(f"dimension must be 2 or 3, got {dimension}")
        particle_radius = float(particle_radius)
        if not (particle_radius > 0 and np.isfinite(particle_radius)):
            raise ValueError(f"particle_radius must be positive, got {particle_radius}")
        fluid_name = Tf.MakeValidIdentifier(str(fluid_name))  # e.g. "my fluid" -> "my_fluid"
        if fluid_name in ("Walls", "Boundary", "Obstacles"):
            raise ValueError(f"fluid_name {fluid_name!r} is reserved (/World/Walls, /World/Boundary, /World/Obstacles)")

        self.ascii = ascii
        self.fps = fps
        self.dimension = int(dimension)
        self.particle_radius = particle_radius
        self.fluid_name = fluid_name
        self._frames_written = 0
        self._times = []  # frame numbers written so far
        self._time_set = set()
        self._warned_slow = False
        self._end = 0
        self._closed = False
        self._failed = False  # a save failed: close() keeps the published file as it is
        self._next_frame_bytes = 0  # bytes of the frame about to be saved
        self._primvars = {}  # name -> (UsdGeom.Primvar, ncomp)
        self.save_seconds = 0.0  # total wall time spent saving/publishing
        self.last_save_seconds = 0.0

        self.path.parent.mkdir(parents=True, exist_ok=True)
        remove_stale_private_files(self.path)
        self._tag = f"tmp-{os.getpid()}-{next(_seq)}"
        base = f"{self.path.name}.{self._tag}"
        self._link_tmp = self.path.with_name(base + ".link")
        self._base = base
        self._work = None
        self._mirrors = []
        self._clips_dir = self._static = self._chunk = self._main = None
        self._static_dirty = False
        self._compacted_bytes = 0  # size of the full chunks, compacted
        self._published = set()  # frames saved and published (a failed save's frame is not)
        self._discarding = False
        self._finalized = False  # close() merged the frames into `path` (the clips folder is gone)
        try:
            self._open(base)
        except BaseException:  # nothing private is left behind
            self._closed = True
            self._release()
            raise

    def _open(self, base):
        """Create the layer (and, for .usdc, its private working file), build the stage and publish it."""
        if self.ascii:
            self._work = None
            self._export_tmp = self.path.with_name(base + ".usda")
            self._layer = Sdf.Layer.CreateAnonymous("warpsph.usda")
        else:
            # private files of this output (module docstring); a stale folder of an earlier run of the same
            # output name belongs to the file being replaced (the CLI never reserves a name whose folder exists)
            self._clips_dir = self.path.with_name(self.path.name + ".clips")
            shutil.rmtree(self._clips_dir, ignore_errors=True)
            self._check_space()
            self._clips_dir.mkdir()
            self._main_tmp = self.path.with_name(base + ".main.usdc")  # exported, then renamed onto `path`
            self._static = self._new_crate("static")
            self._layer = self._static.layer
            self._work = self._static.work
            self._main = Sdf.Layer.CreateAnonymous("warpsph-main.usdc")
            self._chunk = None  # _CratePublisher of the current chunk (None between a roll and the next frame)
            self._chunks = []  # (first frame, published name) of every chunk, the current one last
            self._chunk_frames = 0
            self._chunk_specs = {}  # attribute path -> its spec in the chunk layer
            self._frame_bytes = 0  # array bytes authored so far (mean frame size for the chunk length)
            self._static_dirty = True  # static prims changed since the static layer was last published

        self._stage = Usd.Stage.Open(self._layer)
        self._build_stage()
        self._save()

    # ------------------------------------------------------------------ setup

    def _build_stage(self):
        st = self._stage
        world = UsdGeom.Xform.Define(st, "/World")
        st.SetDefaultPrim(world.GetPrim())
        UsdGeom.SetStageUpAxis(st, UsdGeom.Tokens.y)
        UsdGeom.SetStageMetersPerUnit(st, 1.0)
        st.SetMetadata("kilogramsPerUnit", 1.0)  # UsdPhysics' stage metadata, without importing its Python module (20 ms)
        st.SetTimeCodesPerSecond(self.fps)
        st.SetFramesPerSecond(self.fps)
        st.SetStartTimeCode(0)
        st.SetEndTimeCode(0)
        self._layer.customLayerData = {
            "warpsph:dimension": self.dimension,
            "warpsph:particleRadius": self.particle_radius,
            **self._metadata,
        }
        wp = world.GetPrim()
        for attr_name, type_name, value in [
            ("warpsph:dimension", Sdf.ValueTypeNames.Int, self.dimension),
            ("warpsph:particleRadius", Sdf.ValueTypeNames.Double, self.particle_radius),
        ]:
            attr = wp.CreateAttribute(attr_name, type_name, custom=True, variability=Sdf.VariabilityUniform)
            attr.Set(value)

        self._fluid = UsdGeom.Points.Define(st, f"/World/{self.fluid_name}")
        self._fluid.CreatePointsAttr()
        self._fluid.CreateVelocitiesAttr()
        self._fluid.CreateIdsAttr()
        # every particle has the same width 2r: authored once, constant, not per frame
        self._fluid.CreateWidthsAttr(Vt.FloatArray([2.0 * self.particle_radius]))
        self._fluid.SetWidthsInterpolation(UsdGeom.Tokens.constant)
        self._fluid.CreateExtentAttr()
        if self._color_by == "none":
            self._fluid.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(0.15, 0.45, 0.9)]))
        else:  # time-sampled per particle (write_frame)
            self._fluid.CreateDisplayColorPrimvar(UsdGeom.Tokens.vertex)
        self._primvars_api = UsdGeom.PrimvarsAPI(self._fluid)
        self._looks = define_materials(st)
        bind_material(self._fluid.GetPrim(), self._looks["water"])

    def _check_open(self):
        if self._closed:
            raise RuntimeError(f"UsdWriter for {self.path} is closed")

    def _free_child_path(self, parent, name):
        """parent/<name> made a valid identifier ("left wall" -> "left_wall") and unique (_1, _2...)."""
        base = Tf.MakeValidIdentifier(str(name))
        candidate, k = base, 0
        while self._stage.GetPrimAtPath(f"{parent}/{candidate}"):
            k += 1
            candidate = f"{base}_{k}"
        return f"{parent}/{candidate}"

    @property
    def frames_written(self) -> int:
        return self._frames_written

    # ------------------------------------------------------------------ static geometry

    def add_box_wall(self, name: str, lo, hi, *, inside: bool, faces=None, velocity=(0, 0, 0)) -> None:
        """A wall box [lo, hi] as a UsdGeom.Mesh /World/Walls/<name>, normals pointing into the fluid."""
        self._check_open()
        self._static_dirty = True
        prim_path = self._free_child_path("/World/Walls", name)
        lo, hi = list(_vec3(lo, "lo")), list(_vec3(hi, "hi"))
        if faces is None:
            faces = list(WALL_FACES)
        else:
            faces = list(faces)
            bad = [f for f in faces if f not in WALL_FACES]
            if bad:
                raise ValueError(f"wall {name!r}: unknown faces {bad}; use {list(WALL_FACES)}")
            faces = [f for f in WALL_FACES if f in faces]  # canonical order, no duplicates
        if self.dimension == 2:
            lo[2], hi[2] = -2.0 * self.particle_radius, 2.0 * self.particle_radius
            faces = [f for f in faces if f[1] != "z"]
        if any(h < l for l, h in zip(lo, hi)):
            raise ValueError(f"wall {name!r}: hi {hi} is below lo {lo}")

        quads = _box_face_quads(lo, hi, faces, bool(inside))
        UsdGeom.Scope.Define(self._stage, "/World/Walls")
        mesh = UsdGeom.Mesh.Define(self._stage, prim_path)
        points = [Gf.Vec3f(*c) for loop, _ in quads for c in loop]
        mesh.CreatePointsAttr(Vt.Vec3fArray(points))
        mesh.CreateFaceVertexCountsAttr(Vt.IntArray([4] * len(quads)))
        mesh.CreateFaceVertexIndicesAttr(Vt.IntArray(list(range(4 * len(quads)))))
        mesh.CreateNormalsAttr(Vt.Vec3fArray([Gf.Vec3f(*n) for _, n in quads]))
        mesh.SetNormalsInterpolation(UsdGeom.Tokens.uniform)
        mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        mesh.CreateOrientationAttr(UsdGeom.Tokens.rightHanded)
        mesh.CreateDoubleSidedAttr(True)
        mesh.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*lo), Gf.Vec3f(*hi)]))
        mesh.CreateDisplayColorAttr(Vt.Vec3fArray([_GREY]))
        mesh.CreateDisplayOpacityAttr(Vt.FloatArray([_CONTAINER_OPACITY if inside else 1.0]))
        bind_material(mesh.GetPrim(), self._looks["glass" if inside else "matte"])
        prim = mesh.GetPrim()
        prim.CreateAttribute("warpsph:velocity", Sdf.ValueTypeNames.Float3, custom=True).Set(
            Gf.Vec3f(*_vec3(velocity, "velocity"))
        )
        prim.CreateAttribute("warpsph:inside", Sdf.ValueTypeNames.Bool, custom=True).Set(bool(inside))

    def add_mesh_obstacle(self, name: str, vertices, faces, *, inside: bool) -> None:
        """An obstacle's own triangles (not its boundary particles) as a UsdGeom.Mesh /World/Obstacles/<name>.

        vertices (n, 3) [m] in world coordinates, faces (m, 3) vertex indices."""
        self._check_open()
        self._static_dirty = True
        prim_path = self._free_child_path("/World/Obstacles", name)
        self._obstacle_paths = getattr(self, "_obstacle_paths", {})
        self._obstacle_paths[name] = prim_path
        v = np.asarray(vertices, dtype=np.float32).reshape(-1, 3)
        f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
        if len(f) == 0 or f.min() < 0 or f.max() >= len(v):
            raise ValueError(f"obstacle {name!r}: faces must index the {len(v)} vertices")
        UsdGeom.Scope.Define(self._stage, "/World/Obstacles")
        mesh = UsdGeom.Mesh.Define(self._stage, prim_path)
        mesh.CreatePointsAttr(_as_vec3f_array(v, None, "obstacle vertices"))
        mesh.CreateFaceVertexCountsAttr(Vt.IntArray([3] * len(f)))
        mesh.CreateFaceVertexIndicesAttr(Vt.IntArray([int(i) for i in f.ravel()]))
        mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        mesh.CreateOrientationAttr(UsdGeom.Tokens.rightHanded)
        mesh.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*map(float, v.min(axis=0))), Gf.Vec3f(*map(float, v.max(axis=0)))]))
        mesh.CreateDisplayColorAttr(Vt.Vec3fArray([_GREY]))
        mesh.CreateDisplayOpacityAttr(Vt.FloatArray([_CONTAINER_OPACITY if inside else 1.0]))
        bind_material(mesh.GetPrim(), self._looks["glass" if inside else "matte"])
        mesh.GetPrim().CreateAttribute("warpsph:inside", Sdf.ValueTypeNames.Bool, custom=True).Set(bool(inside))

    def set_obstacle_transform(self, name: str, frame: int, matrix) -> None:
        """Time-sample the rigid motion (4x4, column vectors, from its t = 0 pose) of obstacle `name`."""
        self._check_open()
        prim = self._stage.GetPrimAtPath(self._obstacle_paths[name])
        xf = UsdGeom.Xformable(prim)
        ops = xf.GetOrderedXformOps()
        op = ops[0] if ops else xf.AddTransformOp()
        self._static_dirty |= not ops
        self._set(op.GetAttr(), Gf.Matrix4d(np.asarray(matrix, dtype=np.float64).T.tolist()), int(frame))

    def add_boundary_points(self, name: str, positions: np.ndarray, widths: float) -> None:
        """Static Points prim /World/Boundary/<name> (debug; purpose "guide")."""
        self._check_open()
        self._static_dirty = True
        prim_path = self._free_child_path("/World/Boundary", name)
        pts_np = np.asarray(positions, dtype=np.float32).reshape(-1, 3)
        UsdGeom.Scope.Define(self._stage, "/World/Boundary")
        pts = UsdGeom.Points.Define(self._stage, prim_path)
        pts.CreatePointsAttr(_as_vec3f_array(pts_np, None, "boundary positions"))
        pts.CreateWidthsAttr(Vt.FloatArray([float(widths)]))
        pts.SetWidthsInterpolation(UsdGeom.Tokens.constant)
        pts.CreateExtentAttr(_extent(pts_np, 0.5 * float(widths)))
        pts.CreatePurposeAttr(UsdGeom.Tokens.guide)
        pts.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(0.8, 0.3, 0.2)]))

    # ------------------------------------------------------------------ frames

    def write_frame(self, frame: int, *, positions, velocities, ids, primvars: dict | None = None) -> None:
        """Author one frame (integer time code) of the fluid and save the file; velocities=None: not authored."""
        self._check_open()
        if isinstance(frame, bool) or int(frame) != frame or frame < 0:
            raise ValueError(f"frame must be a non-negative integer, got {frame!r}")
        frame = int(frame)
        self._writing_frame = frame
        pos = np.asarray(positions)
        if pos.ndim != 2 or pos.shape[1] != 3:
            raise ValueError(f"positions must have shape (N, 3), got {pos.shape}")
        n = pos.shape[0]
        pts = _as_vec3f_array(pos, n, "positions")
        vel = _as_vec3f_array(velocities, n, "velocities") if velocities is not None else None
        idv = _as_int64_array(ids, n, "ids")
        extent = _extent(np.asarray(pos, dtype=np.float32), self.particle_radius)

        # validate/convert every primvar before authoring anything
        pv_values = {}
        for name, arr in (primvars or {}).items():
            if not isinstance(name, str) or not Sdf.Path.IsValidNamespacedIdentifier(name):
                raise ValueError(f"primvar name {name!r} is not a valid USD identifier")
            a = np.asarray(arr)
            ncomp = 1 if a.ndim == 1 else (3 if a.ndim == 2 and a.shape[1] == 3 else None)
            if ncomp is None or a.shape[0] != n:
                raise ValueError(f"primvar {name!r} must have shape ({n},) or ({n}, 3), got {a.shape}")
            known = self._primvars.get(name)
            if known is not None and known[1] != ncomp:
                raise ValueError(f"primvar {name!r} changed from {known[1]} to {ncomp} components")
            pv_values[name] = (self._primvar_value(a, n, name, ncomp), ncomp)

        f = self._fluid
        self._set(f.GetPointsAttr(), pts, frame)
        if vel is not None:
            self._set(f.GetVelocitiesAttr(), vel, frame)
        self._set(f.GetIdsAttr(), idv, frame)
        self._set(f.GetExtentAttr(), extent, frame)
        if self._color_by != "none":
            self._set(f.GetDisplayColorAttr(), self._colors(n, velocities, primvars or {}), frame)
        for name, (value, ncomp) in pv_values.items():
            if name not in self._primvars:
                type_name = _primvar_type(ncomp, self._half)
                pv = self._primvars_api.CreatePrimvar(name, type_name, UsdGeom.Tokens.vertex)
                self._primvars[name] = (pv, ncomp)
                self._static_dirty = True
                for earlier in self._times:  # appears late: earlier frames must not hold this array
                    self._set(pv.GetAttr(), Sdf.ValueBlock(), earlier)
            self._set(self._primvars[name][0].GetAttr(), value, frame)
        for name, (pv, _) in self._primvars.items():
            if name not in pv_values:  # absent this frame: block, so no stale array of the wrong length is held
                self._set(pv.GetAttr(), Sdf.ValueBlock(), frame)
        authored = sum((2 if self._half else 4) * len(v) * (3 if n == 3 else 1) for v, n in pv_values.values()) + 36 * n
        self._save_frame(frame, authored, sum(np.asarray(a).nbytes for a in (pos, velocities, ids, *(primvars or {}).values()) if a is not None))

    def _save_frame(self, frame: int, authored_bytes: int, input_bytes: int) -> None:
        """Count the frame whose samples were just authored (`authored_bytes` of arrays; `input_bytes`, the
        caller's arrays, size the free-space check), save and publish it."""
        if not self.ascii:
            self._frame_bytes += authored_bytes
            self._chunk_frames += frame not in self._time_set
        if frame not in self._time_set:
            self._time_set.add(frame)
            self._times.append(frame)
            self._frames_written += 1
        self._end = max(self._end, frame)
        self._stage.SetEndTimeCode(self._end)
        self._next_frame_bytes = input_bytes
        self._save()
        self._published.add(frame)

    def _primvar_value(self, a, n, name, ncomp):
        """A primvar's Vt array: float[] / vector3f[], or half[] / half3[] with precision "half"."""
        if not self._half:
            return _as_float_array(a, n, name) if ncomp == 1 else _as_vec3f_array(a, n, name)
        with np.errstate(over="ignore"):
            h = np.ascontiguousarray(np.asarray(a, dtype=np.float16).reshape((n,) if ncomp == 1 else (n, 3)))
        if name not in self._half_overflow and np.isinf(h).any() and not np.isinf(np.asarray(a, dtype=np.float64)).any():
            self._half_overflow.add(name)
            warnings.warn(f"output.precision = 'half': values of {name!r} beyond +-65504 (half's range) are written as inf "
                          f"(first at frame {self._writing_frame})", stacklevel=2)
        if n == 0:
            return Vt.HalfArray() if ncomp == 1 else Vt.Vec3hArray()
        return Vt.HalfArray.FromNumpy(h) if ncomp == 1 else Vt.Vec3hArray.FromNumpy(h)

    def _colors(self, n, velocities, primvars):
        """displayColor (n colours) of this frame by `color_by` (speed: |velocity| [m/s])."""
        if self._color_by == "speed":
            v = np.linalg.norm(np.asarray(velocities, dtype=np.float64).reshape(n, 3), axis=1)
        elif self._color_by in primvars and np.asarray(primvars[self._color_by]).ndim == 1:
            v = np.asarray(primvars[self._color_by], dtype=np.float64)
        else:
            raise ValueError(f"color_by {self._color_by!r}: no scalar primvar of that name in this frame")
        if n:
            self._color_seen = max(self._color_seen, float(np.max(v)))
        return _as_vec3f_array(colormap(v, self._color_max or self._color_seen), n, "displayColor")
    def close(self) -> None:
        """Final save (.usdc: the merge of the chunks into one plain layer at `path`); idempotent. After a
        failed save (or a failed merge) `path` stays as last published: for .usdc the main layer, which
        reads its frames from `<path>.clips/` (kept, less the private files)."""
        if self._closed:
            return
        if self._failed:
            try:
                if not self.ascii and not self._discarding and self._published:
                    # the published frames into one standalone file, where they fit: every save kept room
                    # for this merge, so after a save refused for lack of space they do
                    self._check_space(final=True)
                    self._merge(published_only=True)
                    self._finalized = True
            except OSError:
                pass  # `path` stays the main layer that reads the published frames from <path>.clips/
            finally:
                self._closed = True
                self._release()
            return
        try:
            try:
                if self.ascii:
                    self._save()
                else:
                    self._check_space(final=True)
                    self._merge()
                    self._finalized = True
            except OSError:
                self._failed = True
                raise
        finally:
            self._closed = True
            self._release()

    def discard(self) -> None:
        """Close without saving and remove everything this writer created (`path` and its clips folder)."""
        self._failed = self._discarding = True
        self.close()
        _silent_unlink(self.path)
        if self._clips_dir is not None:
            shutil.rmtree(self._clips_dir, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        self.close()

    def __del__(self):
        try:
            if not getattr(self, "_closed", True):
                self.close()  # a last archive save makes `path` standalone (on failure it still reads the clips)
        except Exception:
            pass
