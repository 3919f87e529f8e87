"""USD animation writer for warpsph.

:class:`UsdWriter` writes the fluid as a time-sampled ``UsdGeom.Points`` prim
(``/World/<fluid_name>``), wall boxes as ``UsdGeom.Mesh`` prims under
``/World/Walls`` and optional debug boundary samples under ``/World/Boundary``.
The file at ``path`` is republished after every frame, so a run killed at any
moment (also during a save) leaves a file that opens with ``Usd.Stage.Open``
and holds every frame completed before the last save started.

How the file is kept valid
--------------------------
``SdfLayer.Save`` is *not* atomic for crate (``.usdc``) files (checked with
strace on usd-core 26.11, and in crateFile.cpp): the first save writes a
sibling temp file and renames it, but every later save of the same file is an
in-place incremental update (``TfSafeOutputFile::Update``, ``rb+``) that
writes the new values *over* the old structural sections (tokens, fields,
paths, specs, table of contents) and rewrites the 88-byte bootstrap header at
offset 0 last.  A kill during that save leaves a header that points at a table
of contents that was already overwritten: a corrupt file.  Text (``.usda``)
saves and ``SdfLayer.Export`` do write a sibling temp file and rename it, but
they rewrite the whole layer every time.

Saving one growing crate layer every frame is also not linear: each save
rewrites every time-sampled attribute's list of sample times and value
offsets (16 bytes per frame and attribute) and leaves the previous lists
behind as garbage (4,000 frames of 1,000 particles made a 796 MB file whose
compacted copy was 184 MB), and the open layer's memory grows with them.  A
saved crate layer releases the values it holds (they are read back from the
file), and a layer saved only every K frames leaves K times less garbage.
So:

* ``.usdc``: during the run the frames go into *chunks*, small crate layers
  of the time samples of K consecutive frames (fluid and moving obstacles).
  The current chunk is saved every frame; a full one is compacted once
  (``SdfLayer.Export``, temp file + rename) and never written again.  ``path``
  is then a small *main* layer: it sublayers a *static* layer (prims, walls,
  obstacle meshes, no time samples) and reads every time-sampled value from
  the chunks through USD value clips (``clips`` metadata on ``/World``), with
  a ``times`` mapping that ends at the last published frame, so a chunk
  saved just ahead of the main layer shows no extra frame.  The static and
  current-chunk layers are saved incrementally to private working files and
  published by :class:`_CratePublisher` (the main layer, a few hundred bytes
  per chunk, is exported whole, temp file + rename): it brings one of two mirror
  files up to date, copying only the bytes the save may have touched (the
  header and everything from the old start of the structural sections on,
  read from the crate table of contents), and publishes it with ``os.link`` +
  ``os.replace``; the other mirror is the previously published inode, so no
  inode is written while a published name points at it.  K = bytes per frame
  / (16 bytes x attributes), so a chunk save's list overhead stays below one
  frame's data, at most 64 MB / bytes per frame, at least sqrt(frames) (the
  main layer lists every chunk), within [32, 2000].  :meth:`UsdWriter.close` merges the chunks
  into one crate layer, saved every ``10 x 16 bytes x attributes x frames /
  bytes per frame`` frames (so its garbage stays near 10 % and its memory
  flat), renames it onto ``path`` (a plain layer with ordinary time samples,
  as every USD reader expects) and removes the folder ``<path>.clips/`` that
  held the private files.  Disk use and memory are linear in the frames,
  the total write cost about twice the data (chunks, then the merge).
  Clips rather than periodic ``SdfLayer.Export`` compaction of one layer:
  the lists' garbage per frame grows with the frame count, so a compaction
  (a rewrite of the whole file) would be needed every few hundred frames,
  quadratic in total, and the layer would still grow in memory.
* ``.usda``: the layer is in memory and is exported each frame to
  ``<path>.tmp-<pid>-<n>.usda`` and renamed onto ``path``.  Text is
  inherently O(file) per save (the whole layer is re-serialised).

A SIGKILL leaves ``path`` complete: for ``.usdc`` it is the main layer and
reads its frames from the chunks in ``<path>.clips/`` (USD resolves value clips in every
``Usd.Stage`` reader: usdview, Houdini, Omniverse; keep the folder beside the
file, or make a standalone copy with ``usdcat --flatten``).  Durability
against power loss (fsync) is not attempted.

Private files and failures
--------------------------
Every private file carries ``tmp-<pid>-<n>`` in its name: ``<path>.tmp-<pid>-<n>.*`` beside the
output (the ``.usda`` export, the main layer's export), and ``<name>.tmp-<pid>-<n>.*`` in
``<path>.clips/`` (working files, mirrors, a full chunk's export, the merge).  The published
``static.usdc`` and ``chunk-NNNNN.usdc`` carry none.  :func:`remove_stale_private_files` removes the
private files of dead processes, and a clips folder only when no file refers to it.  Before every
save the writer checks the free space (USD crashes with SIGSEGV on a full disk), keeping room for
the merge at close, which writes a full copy of the frames while the chunks are still on disk; a
save that fails, or finds too little room, raises ``OSError`` and leaves ``path`` as last
published (every frame before it readable; for ``.usdc`` through ``<path>.clips/``, which then
keeps only its published files).
"""

from __future__ import annotations

import errno
import glob
import itertools
import math
import os
import pathlib
import re
import shutil
import struct
import time
import warnings

import numpy as np
from pxr import Gf, Sdf, Tf, Usd, UsdGeom, UsdPhysics, UsdShade, Vt

__all__ = ["UsdWriter", "read_frames", "WALL_FACES", "MATERIALS", "define_materials", "bind_material", "colormap"]

WALL_FACES = ("-x", "+x", "-y", "+y", "-z", "+z")

_GREY = Gf.Vec3f(0.5, 0.5, 0.5)
_CONTAINER_OPACITY = 0.3
_CRATE_IDENT = b"PXR-USDC"
_CRATE_BOOTSTRAP_SIZE = 88  # sizeof(Usd_CrateFile::_BootStrap)
_COPY_CHUNK = 8 << 20
_SLOW_TEXT_SAVE_S = 1.0
_SPACE_MARGIN = 256 << 10  # bytes kept free beyond a save's estimate
_MERGE_SPACE_FACTOR = 1.2  # the merge at close writes a full copy of the frames (and up to ~10 % garbage)
_CHUNK_FRAMES = (32, 2000)  # bounds of the frames per chunk
_CHUNK_BYTES = 64 << 20  # and of its data: the current chunk is on disk three times (working file, two mirrors)
_SAMPLE_LIST_BYTES = 16  # per frame and time-sampled attribute in a crate save: time + value offset
_MERGE_GARBAGE_SHARE = 0.1  # the merge at close saves often enough to keep its garbage near this share
_PUBLISHED_CLIP = re.compile(r"(static|chunk-\d+)\.usdc\Z")  # the files in <path>.clips/ a main layer reads
_seq = itertools.count()


# --------------------------------------------------------------------------- materials

MATERIALS = {
    # name: UsdPreviewSurface inputs. Water: clear, tinted blue, IOR 1.33 (UsdPreviewSurface has no
    # transmission input: a low opacity is how Blender, usdview (Storm) and Omniverse show it see-through)
    "water": {"diffuseColor": (0.55, 0.75, 0.95), "opacity": 0.35, "ior": 1.33, "roughness": 0.02,
              "metallic": 0.0, "specularColor": (1.0, 1.0, 1.0), "useSpecularWorkflow": 0},
    "glass": {"diffuseColor": (0.85, 0.9, 0.92), "opacity": 0.2, "ior": 1.5, "roughness": 0.05, "metallic": 0.0},
    "matte": {"diffuseColor": (0.6, 0.6, 0.6), "opacity": 1.0, "ior": 1.5, "roughness": 0.8, "metallic": 0.0},
}
"""UsdPreviewSurface inputs of the materials under /World/Looks: water (fluid points, surface mesh),
glass (containers: walls and meshes holding fluid inside), matte (solid walls and obstacles)."""


def define_materials(stage) -> dict:
    """Define /World/Looks/{Water,Glass,Matte} (UsdPreviewSurface) on `stage`; name -> UsdShade.Material."""
    UsdGeom.Scope.Define(stage, "/World/Looks")
    out = {}
    for name, inputs in MATERIALS.items():
        path = f"/World/Looks/{name.capitalize()}"
        mat = UsdShade.Material.Define(stage, path)
        shader = UsdShade.Shader.Define(stage, path + "/PreviewSurface")
        shader.CreateIdAttr("UsdPreviewSurface")
        for key, value in inputs.items():
            if isinstance(value, tuple):
                shader.CreateInput(key, Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(*value))
            elif isinstance(value, int):
                shader.CreateInput(key, Sdf.ValueTypeNames.Int).Set(value)
            else:
                shader.CreateInput(key, Sdf.ValueTypeNames.Float).Set(float(value))
        mat.CreateSurfaceOutput().ConnectToSource(shader.ConnectableAPI(), "surface")
        out[name] = mat
    return out


def bind_material(prim, material) -> None:
    """Bind `material` to `prim` (UsdShade.MaterialBindingAPI, applied)."""
    UsdShade.MaterialBindingAPI.Apply(prim).Bind(material)


def colormap(values, vmax: float) -> np.ndarray:
    """Blue -> cyan -> yellow -> red colours (N, 3) for values (N,) on [0, vmax] (clamped)."""
    x = np.clip(np.asarray(values, dtype=np.float64) / max(float(vmax), 1e-30), 0.0, 1.0)
    stops = np.array([[0.1, 0.25, 0.9], [0.1, 0.85, 0.95], [0.95, 0.9, 0.15], [0.9, 0.15, 0.1]])
    s = x * (len(stops) - 1)
    i = np.minimum(s.astype(int), len(stops) - 2)
    w = (s - i)[:, None]
    return ((1 - w) * stops[i] + w * stops[i + 1]).astype(np.float32)


# --------------------------------------------------------------------------- helpers


def _crate_min_section_start(path):
    """Start of the first structural section of a crate file, or None if unreadable.

    Layout (crateFile.cpp): bootstrap = ident[8], version[8], int64 tocOffset, reserved;
    at tocOffset: uint64 count, then count x (char name[16], int64 start, int64 size).
    An incremental save only writes the bootstrap and bytes at/after this offset.
    """
    try:
        with open(path, "rb") as f:
            boot = f.read(_CRATE_BOOTSTRAP_SIZE)
            if len(boot) < 24 or boot[:8] != _CRATE_IDENT:
                return None
            (toc,) = struct.unpack_from("<q", boot, 16)
            size = os.fstat(f.fileno()).st_size
            if toc < _CRATE_BOOTSTRAP_SIZE or toc + 8 > size:
                return None
            f.seek(toc)
            (count,) = struct.unpack("<Q", f.read(8))
            if count > 1024 or toc + 8 + 32 * count > size:
                return None
            raw = f.read(32 * count)
            starts = [struct.unpack_from("<q", raw, 32 * i + 16)[0] for i in range(count)]
    except OSError:
        return None
    start = min(starts) if starts else _CRATE_BOOTSTRAP_SIZE
    if start < _CRATE_BOOTSTRAP_SIZE or start > size:
        return None
    return start


def _copy_range(src, dst, start, stop):
    src.seek(start)
    dst.seek(start)
    remaining = stop - start
    while remaining > 0:
        buf = src.read(min(_COPY_CHUNK, remaining))
        if not buf:
            raise OSError("short read while mirroring the USD working file")
        dst.write(buf)
        remaining -= len(buf)


def _silent_unlink(p):
    try:
        os.unlink(p)
    except FileNotFoundError:
        pass
    except OSError:
        pass


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # e.g. another user's process
        return True
    return True


def _stale(entry: str, pattern) -> bool:
    """`entry` is a private file (its name matches `pattern`, group 'pid') of a process that no longer runs."""
    m = pattern.match(entry)
    return bool(m) and int(m.group("pid")) != os.getpid() and not _pid_alive(int(m.group("pid")))


def _refers_to_clips(main, clips) -> bool:
    """Whether the USD file `main` is a main layer that reads its frames from the folder `clips`."""
    try:
        if os.path.getsize(main) == 0:
            return False  # a name reserved for a run that never published
        layer = Sdf.Layer.OpenAsAnonymous(str(main), metadataOnly=True)
    except Exception:
        return False
    if layer is None:
        return False
    return any(p.startswith(f"./{clips.name}/") for p in layer.subLayerPaths)


def remove_stale_private_files(path) -> list:
    """Remove the private files (``<name>.tmp-<pid>-<n>.*``) that writers of ``path``, or of its numbered
    siblings ``<stem>.<k><suffix>``, left behind when they were killed: those whose process no longer
    runs. In their ``<name>.clips/`` folders the same goes for the private files (working files,
    mirrors); the folder itself is kept while a file refers to it (a killed run's file reads its
    frames from there: ``static.usdc``, ``chunk-NNNNN.usdc``), and removed with everything in it when
    no file does and no running writer has files in it. Returns the removed paths."""
    path = pathlib.Path(path)
    own = re.escape(path.stem) + r"(\.\d+)?" + re.escape(path.suffix)
    name = re.compile(own + r"\.tmp-(?P<pid>\d+)-\d+\.")
    folder = re.compile(own + r"\.clips\Z")
    inside = re.compile(r".*\.tmp-(?P<pid>\d+)-\d+\.")
    removed = []
    try:
        entries = os.listdir(path.parent)
    except OSError:
        return removed
    for entry in entries:
        if _stale(entry, name):
            _silent_unlink(path.parent / entry)
            removed.append(path.parent / entry)
        elif folder.match(entry) and (path.parent / entry).is_dir():
            clips = path.parent / entry
            try:
                files = os.listdir(clips)
            except OSError:
                continue
            live = [f for f in files if inside.match(f) and not _stale(f, inside)]
            if live or not files:
                continue  # a running writer's folder (empty: one that is just being set up)
            if not _refers_to_clips(path.parent / entry[: -len(".clips")], clips):
                shutil.rmtree(clips, ignore_errors=True)
                removed.append(clips)
                continue
            for f in files:  # the writer is gone: keep only what the published main layer reads
                if not _PUBLISHED_CLIP.match(f):
                    _silent_unlink(clips / f)
                    removed.append(clips / f)
    return removed


def _size(path) -> int:
    try:
        return os.stat(path).st_size
    except OSError:
        return 0


def _free_bytes(folder) -> float:
    """Bytes free to this user in the file system holding `folder` (inf when it cannot be told)."""
    try:
        st = os.statvfs(folder)
    except (OSError, AttributeError):
        return float("inf")
    return float(st.f_bavail) * st.f_frsize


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


class _CratePublisher:
    """One crate layer saved incrementally to its private working file `work` and published under
    `published` through two mirrors (module docstring); `base` names the private mirror files."""

    def __init__(self, layer, work, published, base):
        self.layer, self.work, self.published = layer, pathlib.Path(work), pathlib.Path(published)
        self.base = base
        self.link_tmp = pathlib.Path(base + ".link")
        self.mirrors = [pathlib.Path(base + ".a"), pathlib.Path(base + ".b")]
        self.dirty_from = [0, 0]  # per mirror: lowest working-file offset not yet copied
        self.next_mirror = 0
        self.use_links = True
        self.work_ino = os.stat(self.work).st_ino
        self.sections_start = _crate_min_section_start(self.work)

    def publish(self):
        """Save the layer and make `published` a complete copy of the working file."""
        if not self.layer.Save():
            raise OSError(f"cannot save USD working file {self.work}")
        # which bytes of the working file may this save have changed?
        ino = os.stat(self.work).st_ino
        if ino != self.work_ino or self.sections_start is None:
            touched = 0  # rewritten wholesale (or unknown layout): copy everything
        else:
            touched = self.sections_start
        self.work_ino = ino
        self.sections_start = _crate_min_section_start(self.work)
        self.dirty_from = [min(d, touched) for d in self.dirty_from]
        if self.use_links:
            try:
                self._publish_mirror()
                return
            except OSError:
                # e.g. no hard links on this file system: fall back to full copies
                self.use_links = False
                for m in self.mirrors:
                    _silent_unlink(m)
                _silent_unlink(self.link_tmp)
        tmp = str(self.link_tmp)
        shutil.copyfile(self.work, tmp)
        os.replace(tmp, self.published)

    def _publish_mirror(self):
        i = self.next_mirror
        mirror = self.mirrors[i]
        size = os.path.getsize(self.work)
        fd = os.open(mirror, os.O_RDWR | os.O_CREAT, 0o666)
        with open(self.work, "rb") as src, os.fdopen(fd, "r+b") as dst:
            start = min(self.dirty_from[i], size)
            _copy_range(src, dst, 0, min(_CRATE_BOOTSTRAP_SIZE, start))
            _copy_range(src, dst, start, size)
            dst.truncate(size)
        self.dirty_from[i] = size
        _silent_unlink(self.link_tmp)
        os.link(mirror, self.link_tmp)
        os.replace(self.link_tmp, self.published)
        self.next_mirror = 1 - i

    def release(self, *, keep_published=False):
        """Drop the layer and remove the private files (and `published` unless keep_published)."""
        self.layer = None
        for p in [*self.mirrors, self.link_tmp, self.work] + ([] if keep_published else [self.published]):
            _silent_unlink(p)


def _copy_samples(src, dst, path, keep=None):
    """Copy the time samples of attribute `path` from layer src to dst (spec created as in src), only those
    at times in `keep` unless it is None; their times."""
    times = src.ListTimeSamplesForPath(path)
    if keep is not None:
        times = [t for t in times if t in keep]
    if not times:
        return ()
    if not dst.GetAttributeAtPath(path):
        prim = Sdf.CreatePrimInLayer(dst, path.GetPrimPath())
        Sdf.AttributeSpec(prim, path.name, src.GetAttributeAtPath(path).typeName)
    for t in times:
        dst.SetTimeSample(path, t, src.QueryTimeSample(path, t))
    return times


# --------------------------------------------------------------------------- writer


class UsdWriter:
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
    ):
        """`metadata`: extra customLayerData entries (e.g. "warpsph:surface", the scene's [output.surface]);
        `color_by`: "none" (one displayColor), "speed" or a scalar primvar's name (e.g. "vorticityMagnitude")
        mapped per particle by :func:`colormap` on [0, color_max] (0: the largest value so far)."""
        self.path = pathlib.Path(path)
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

    def _new_crate(self, name, published=None):
        """A crate layer in <path>.clips/ with its publisher (published as <name>.usdc there by default)."""
        base = str(self._clips_dir / f"{name}.{self._tag}")  # private names carry this process's id
        work = pathlib.Path(base + ".work.usdc")
        _silent_unlink(work)
        layer = Sdf.Layer.CreateNew(str(work))
        if layer is None:
            raise OSError(f"cannot create USD working file {work}")
        return _CratePublisher(layer, work, published or self._clips_dir / f"{name}.usdc", base)

    # ------------------------------------------------------------------ setup

    def _build_stage(self):
        st = self._stage
        world = UsdGeom.Xform.Define(st, "/World")
        st.SetDefaultPrim(world.GetPrim())
        UsdGeom.SetStageUpAxis(st, UsdGeom.Tokens.y)
        UsdGeom.SetStageMetersPerUnit(st, 1.0)
        UsdPhysics.SetStageKilogramsPerUnit(st, 1.0)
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
        """Author one frame (integer time code) of the fluid and save the file."""
        self._check_open()
        if isinstance(frame, bool) or int(frame) != frame or frame < 0:
            raise ValueError(f"frame must be a non-negative integer, got {frame!r}")
        frame = int(frame)
        pos = np.asarray(positions)
        if pos.ndim != 2 or pos.shape[1] != 3:
            raise ValueError(f"positions must have shape (N, 3), got {pos.shape}")
        n = pos.shape[0]
        pts = _as_vec3f_array(pos, n, "positions")
        vel = _as_vec3f_array(velocities, n, "velocities")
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
            pv_values[name] = (_as_float_array(a, n, name) if ncomp == 1 else _as_vec3f_array(a, n, name), ncomp)

        f = self._fluid
        self._set(f.GetPointsAttr(), pts, frame)
        self._set(f.GetVelocitiesAttr(), vel, frame)
        self._set(f.GetIdsAttr(), idv, frame)
        self._set(f.GetExtentAttr(), extent, frame)
        if self._color_by != "none":
            self._set(f.GetDisplayColorAttr(), self._colors(n, velocities, primvars or {}), frame)
        for name, (value, ncomp) in pv_values.items():
            if name not in self._primvars:
                type_name = Sdf.ValueTypeNames.FloatArray if ncomp == 1 else Sdf.ValueTypeNames.Vector3fArray
                pv = self._primvars_api.CreatePrimvar(name, type_name, UsdGeom.Tokens.vertex)
                self._primvars[name] = (pv, ncomp)
                self._static_dirty = True
                for earlier in self._times:  # appears late: earlier frames must not hold this array
                    self._set(pv.GetAttr(), Sdf.ValueBlock(), earlier)
            self._set(self._primvars[name][0].GetAttr(), value, frame)
        for name, (pv, _) in self._primvars.items():
            if name not in pv_values:  # absent this frame: block, so no stale array of the wrong length is held
                self._set(pv.GetAttr(), Sdf.ValueBlock(), frame)
        if not self.ascii:
            self._frame_bytes += sum(4 * len(v) * (3 if n == 3 else 1) for v, n in pv_values.values()) + 36 * n
            self._chunk_frames += frame not in self._time_set

        if frame not in self._time_set:
            self._time_set.add(frame)
            self._times.append(frame)
            self._frames_written += 1
        self._end = max(self._end, frame)
        self._stage.SetEndTimeCode(self._end)
        self._next_frame_bytes = sum(np.asarray(a).nbytes for a in (pos, velocities, ids, *(primvars or {}).values()))
        self._save()
        self._published.add(frame)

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

    def _set(self, attr, value, frame):
        """Author a time sample: on the stage for .usda, in the current chunk layer for .usdc."""
        if self.ascii:
            attr.Set(value, Usd.TimeCode(frame))
            return
        if self._chunk is None:  # first sample after a roll: start the next chunk here
            self._chunk = self._new_crate(f"chunk-{len(self._chunks):05d}")
            self._chunks.append((frame, self._chunk.published.name))
            self._chunk_frames = 0
            self._chunk_specs = {}
        path = attr.GetPath()
        spec = self._chunk_specs.get(path)
        if spec is None:
            prim = Sdf.CreatePrimInLayer(self._chunk.layer, path.GetPrimPath())
            spec = self._chunk_specs[path] = Sdf.AttributeSpec(prim, attr.GetName(), attr.GetTypeName())
        self._chunk.layer.SetTimeSample(spec.path, float(frame), value)

    # ------------------------------------------------------------------ saving

    def _check_space(self, *, final: bool = False):
        """Raise OSError(ENOSPC) unless the file system has room for the next save (or, `final`, for the
        close): USD's crate writer crashes the process (SIGSEGV) on a full disk.

        .usda: a save may write the whole file again plus the new frame and its private copies:
        2 x the file + 8 x the frame + 256 kB.
        .usdc: a frame's save writes the frame into the current chunk's working file and a mirror, and a
        full chunk is compacted once (a copy of the chunk); and the merge at close writes a full copy of
        every frame (plus its garbage) while the chunks are still on disk. So every save keeps room for
        that merge too (1.2 x the frames so far and this one), and a run stops with the error while the
        merge still fits, instead of at close: 4 x the frame + the current chunk + 1.2 x (frames + frame)
        + 256 kB; the close itself needs 1.2 x the frames + 256 kB."""
        frame = 0 if final else self._next_frame_bytes
        if self.ascii:
            size = self.path.stat().st_size if self.path.exists() else 0
            need = 2 * size + 8 * frame + _SPACE_MARGIN
        else:
            chunk = _size(self._chunk.work) if self._chunk is not None else 0
            static = _size(self._static.work) if self._static is not None else 0
            merged = _MERGE_SPACE_FACTOR * (static + self._compacted_bytes + chunk + frame)
            need = merged + _SPACE_MARGIN + (0 if final else 4 * frame + chunk)
        free = _free_bytes(self.path.parent)
        if free < need:
            raise OSError(errno.ENOSPC, f"no space left on device ({free / 1e6:.2f} MB free, a save needs about "
                                        f"{need / 1e6:.2f} MB)", str(self.path))

    def _save(self):
        t0 = time.perf_counter()
        try:
            self._check_space()
            if self.ascii:
                self._publish_text()
            else:
                self._publish_crate()
        except OSError:
            self._failed = True  # the published file keeps every frame saved before this one
            raise
        self.last_save_seconds = time.perf_counter() - t0
        self.save_seconds += self.last_save_seconds
        if self.ascii and self.last_save_seconds > _SLOW_TEXT_SAVE_S and not self._warned_slow:
            self._warned_slow = True
            warnings.warn(
                f"{self.path}: saving the .usda text file took {self.last_save_seconds:.1f} s; text is "
                "re-serialised in full every frame (cost grows with the number of frames), use .usdc "
                "for large runs",
                RuntimeWarning,
                stacklevel=3,
            )

    def _publish_text(self):
        tmp = str(self._export_tmp)
        if not self._layer.Export(tmp):
            raise OSError(f"cannot write USD file {tmp}")
        os.replace(tmp, self.path)

    def _publish_crate(self):
        """Publish this frame: the static layer when prims changed, the chunk, then the main layer;
        compact the chunk and start the next one when it is full."""
        if self._static_dirty:
            self._static.publish()
            self._static_dirty = False
        if self._chunk is not None:
            self._chunk.publish()
        self._publish_main()
        if self._chunk is not None and self._chunk_frames >= self._chunk_target():
            tmp = self._chunk.base + ".export.usdc"  # a private name (a kill leaves nothing unaccounted for)
            if not self._chunk.layer.Export(tmp):
                _silent_unlink(tmp)
                raise OSError(errno.EIO, "cannot write USD file", str(self._chunk.published))
            os.replace(tmp, self._chunk.published)
            self._compacted_bytes += _size(self._chunk.published)
            self._chunk.release(keep_published=True)
            self._chunk = None

    def _attr_count(self) -> int:
        return max(len(self._chunk_specs), 1)

    def _mean_frame_bytes(self) -> float:
        return max(self._frame_bytes / max(len(self._times), 1), 1.0)

    def _chunk_target(self) -> int:
        """Frames per chunk: a chunk save's sample lists stay below one frame's data, and at least
        sqrt(frames) so the main layer's clip list (exported every frame) stays short."""
        lo, hi = _CHUNK_FRAMES
        b = self._mean_frame_bytes()
        k = min(b / (_SAMPLE_LIST_BYTES * self._attr_count()), _CHUNK_BYTES / b)
        return min(hi, max(lo, math.isqrt(len(self._times)), int(k)))

    def _publish_main(self):
        """The main layer at `path`: the static layer's metadata, the static layer as sublayer, the chunks as clips."""
        main, src = self._main, self._layer.pseudoRoot
        for key in src.ListInfoKeys():
            if key != "subLayers":
                main.pseudoRoot.SetInfo(key, src.GetInfo(key))
        rel = f"./{self._clips_dir.name}/"
        static = rel + self._static.published.name
        if list(main.subLayerPaths) != [static]:
            main.subLayerPaths = [static]
        if self._chunks and self._times:
            first, last = float(min(self._times)), float(self._end)
            clips = {"assetPaths": Sdf.AssetPathArray([Sdf.AssetPath(rel + name) for _, name in self._chunks]),
                     "active": Vt.Vec2dArray([Gf.Vec2d(float(start), k) for k, (start, _) in enumerate(self._chunks)]),
                     "times": Vt.Vec2dArray([Gf.Vec2d(first, first), Gf.Vec2d(last, last)]),
                     "primPath": "/World"}
            world = main.GetPrimAtPath("/World") or Sdf.CreatePrimInLayer(main, "/World")
            world.SetInfo("clips", {"default": clips})
        # small (no samples): exported whole to a private name and renamed, so it leaves no garbage
        if not main.Export(str(self._main_tmp)):
            _silent_unlink(self._main_tmp)
            raise OSError(errno.EIO, "cannot write USD file", str(self.path))
        os.replace(self._main_tmp, self.path)

    def _merge(self, *, published_only=False):
        """One crate layer at `path` from the static layer and every chunk, saved in steps (flat memory);
        `published_only` (after a failed save): only the frames published before it, read from the
        published chunks."""
        keep = None
        if published_only:
            keep = {float(t) for t in self._published}
        elif self._chunk is not None:
            self._chunk.publish()
        work = self._clips_dir / f"merged.{self._tag}.work.usdc"
        _silent_unlink(work)
        merged = Sdf.Layer.CreateNew(str(work))
        if merged is None:
            raise OSError(f"cannot create USD working file {work}")
        merged.TransferContent(self._layer)
        if published_only:
            merged.endTimeCode = float(max(self._published))
        frames = pending = 0
        per_frame, attrs = self._mean_frame_bytes(), self._attr_count()
        for start, name in self._chunks:
            if published_only and not (self._clips_dir / name).exists():
                continue  # started by the frame whose save failed
            chunk = Sdf.Layer.OpenAsAnonymous(str(self._clips_dir / name))
            if chunk is None:
                raise OSError(f"cannot read USD chunk {self._clips_dir / name}")
            times = set()
            chunk.Traverse(chunk.pseudoRoot.path, lambda p: p.IsPropertyPath() and times.update(
                _copy_samples(chunk, merged, p, keep)))
            chunk = None
            frames += len(times)
            pending += len(times)
            if pending * per_frame * _MERGE_GARBAGE_SHARE >= _SAMPLE_LIST_BYTES * attrs * frames:
                if not merged.Save():
                    raise OSError(f"cannot save USD working file {work}")
                pending = 0
        if not merged.Save():
            raise OSError(f"cannot save USD working file {work}")
        os.replace(work, self.path)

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

    def _release(self):
        """Drop the layers and remove every private file; the clips folder goes once the frames are merged
        into `path`, else only its private files do (the published main layer reads the rest)."""
        self._primvars.clear()
        self._fluid = self._primvars_api = None
        self._stage = None
        self._layer = None
        self._main = None
        for pub in (self._static, self._chunk):
            if pub is not None:
                pub.release(keep_published=True)
        self._chunk = None
        self._chunk_specs = {}
        for m in self._mirrors:
            _silent_unlink(m)
        for p in (self._work, self._link_tmp, getattr(self, "_export_tmp", None), getattr(self, "_main_tmp", None)):
            if p is not None:
                _silent_unlink(p)
        for p in self.path.parent.glob(glob.escape(self._base) + ".*"):  # e.g. a save's own temp file, .work.XXXXXX
            _silent_unlink(p)
        if self._clips_dir is not None:
            if self._finalized or not self.path.exists():
                shutil.rmtree(self._clips_dir, ignore_errors=True)
            else:
                for p in self._clips_dir.glob(f"*.{glob.escape(self._tag)}.*"):
                    _silent_unlink(p)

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


# --------------------------------------------------------------------------- reader


def _sample(attr, t):
    """The value at time t as a numpy array, None where it is blocked or missing."""
    v = attr.Get(Usd.TimeCode(t))
    return None if v is None else np.array(v)


def read_frames(path) -> dict:
    """Read back the fluid animation of a file written by :class:`UsdWriter`.

    Returns {"fps", "frames", "times", "start", "end", "positions", "velocities", "ids",
    "primvars": {name: [...]}, "dimension", "particle_radius", "fluid_path"}. The fluid is the first
    Points prim under /World that is not under /World/Boundary. Per-frame lists hold numpy arrays
    (None where a primvar is blocked or missing at that frame).
    """
    path = pathlib.Path(path)
    stage = Usd.Stage.Open(str(path))
    if stage is None:
        raise OSError(f"cannot open USD file {path}")
    meta = stage.GetRootLayer().customLayerData
    out = {
        "fps": stage.GetTimeCodesPerSecond(),
        "start": stage.GetStartTimeCode(),
        "end": stage.GetEndTimeCode(),
        "dimension": meta.get("warpsph:dimension"),
        "particle_radius": meta.get("warpsph:particleRadius"),
        "fluid_path": None,
        "frames": 0,
        "times": [],
        "positions": [],
        "velocities": [],
        "ids": [],
        "primvars": {},
    }
    world = stage.GetPrimAtPath("/World")
    boundary = Sdf.Path("/World/Boundary")
    fluid = None
    if world:
        for prim in Usd.PrimRange(world):
            if prim.GetPath().HasPrefix(boundary):
                continue
            if prim.IsA(UsdGeom.Points):
                fluid = UsdGeom.Points(prim)
                break
    if fluid is None:
        return out
    times = list(fluid.GetPointsAttr().GetTimeSamples())
    out.update(fluid_path=str(fluid.GetPath()), times=times, frames=len(times))
    out["positions"] = [_sample(fluid.GetPointsAttr(), t) for t in times]
    out["velocities"] = [_sample(fluid.GetVelocitiesAttr(), t) for t in times]
    out["ids"] = [None if a is None else a.astype(np.int64) for a in (_sample(fluid.GetIdsAttr(), t) for t in times)]
    for pv in UsdGeom.PrimvarsAPI(fluid).GetAuthoredPrimvars():
        attr = pv.GetAttr()
        if attr.GetNumTimeSamples() == 0:
            continue  # static primvars (displayColor)
        out["primvars"][pv.GetPrimvarName()] = [_sample(attr, t) for t in times]
    return out
