"""Crash-safe publishing of the USD output of :class:`warpsph.io.usd.UsdWriter`.

The writer's file at ``path`` is republished after every frame, so a run killed at any moment (also
during a save) leaves a file that opens with ``Usd.Stage.Open`` and holds every frame completed
before the last save started. This module holds that machinery: the value-clip chunks under
``<path>.clips/``, the two-mirror publisher, the merge at close, the free-space checks, the private
file names and the removal of stale private files (:func:`remove_stale_private_files`).
:class:`_Publishing` is the part of :class:`~warpsph.io.usd.UsdWriter` that saves and publishes;
the writer itself (``io/usd.py``) authors the prims and the frames.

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

from pxr import Gf, Sdf, Usd, Vt

__all__ = ["remove_stale_private_files"]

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
    """Bytes [start, stop) of the open binary file src to the same offsets of dst: inside the kernel
    (`os.copy_file_range`, no round trip through Python's buffers: at 64,000 particles a frame's publish
    copies about 3 MB) where the platform and file system allow it, else through a buffer."""
    copy = getattr(os, "copy_file_range", None)
    if copy is not None and stop > start:
        dst.flush()
        offset = start
        try:
            while offset < stop:
                n = copy(src.fileno(), dst.fileno(), stop - offset, offset, offset)
                if n == 0:
                    raise OSError("short read while mirroring the USD working file")
                offset += n
            return
        except OSError as e:
            if e.errno not in (errno.EXDEV, errno.ENOSYS, errno.EINVAL, errno.EOPNOTSUPP, errno.EBADF):
                raise
            start = offset  # not supported here: the rest through a buffer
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


def _sampled_attributes(src, keep=None) -> dict:
    """{attribute path: its sample times} of layer src, only the times in `keep` unless it is None (paths
    with no such time left out)."""
    found = {}

    def visit(path):
        if path.IsPropertyPath():
            times = [t for t in src.ListTimeSamplesForPath(path) if keep is None or t in keep]
            if times:
                found[path] = set(times)

    src.Traverse(src.pseudoRoot.path, visit)
    return found


def _copy_frame(src, dst, attributes: dict, t) -> None:
    """Copy the samples at time t of `attributes` (`_sampled_attributes` of src) from layer src to dst,
    creating each attribute's spec as in src."""
    for path, times in attributes.items():
        if t not in times:
            continue
        if not dst.GetAttributeAtPath(path):
            prim = Sdf.CreatePrimInLayer(dst, path.GetPrimPath())
            Sdf.AttributeSpec(prim, path.name, src.GetAttributeAtPath(path).typeName)
        dst.SetTimeSample(path, t, src.QueryTimeSample(path, t))


# --------------------------------------------------------------------------- the writer's saving half


class _Publishing:
    """The saving and publishing methods of :class:`~warpsph.io.usd.UsdWriter` (module docstring): the
    private crate layers and their publishers, the per-frame save with its free-space check, the main
    layer with its value clips, the merge at close and the removal of the private files.

    Two class attributes let another layer reuse it (the surface layer of `warpsph run --surface`,
    io/surface.py): `_clip_set`, the name of the value-clip set on /World (distinct names keep two
    writers' clips apart on a stage that sublayers both files), and `_extra_sublayers`, layer paths
    (relative to `path`'s folder) that the main layer and the merged file sublayer after the static one."""

    _clip_set = "default"
    _extra_sublayers = ()

    def _new_crate(self, name, published=None):
        """A crate layer in <path>.clips/ with its publisher (published as <name>.usdc there by default)."""
        base = str(self._clips_dir / f"{name}.{self._tag}")  # private names carry this process's id
        work = pathlib.Path(base + ".work.usdc")
        _silent_unlink(work)
        layer = Sdf.Layer.CreateNew(str(work))
        if layer is None:
            raise OSError(f"cannot create USD working file {work}")
        return _CratePublisher(layer, work, published or self._clips_dir / f"{name}.usdc", base)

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
        sublayers = [rel + self._static.published.name, *self._extra_sublayers]
        if list(main.subLayerPaths) != sublayers:
            main.subLayerPaths = sublayers
        if self._chunks and self._times:
            first, last = float(min(self._times)), float(self._end)
            clips = {"assetPaths": Sdf.AssetPathArray([Sdf.AssetPath(rel + name) for _, name in self._chunks]),
                     "active": Vt.Vec2dArray([Gf.Vec2d(float(start), k) for k, (start, _) in enumerate(self._chunks)]),
                     "times": Vt.Vec2dArray([Gf.Vec2d(first, first), Gf.Vec2d(last, last)]),
                     "primPath": "/World"}
            world = main.GetPrimAtPath("/World") or Sdf.CreatePrimInLayer(main, "/World")
            world.SetInfo("clips", {self._clip_set: clips})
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
        if self._extra_sublayers:
            merged.subLayerPaths = list(self._extra_sublayers)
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
            attributes = _sampled_attributes(chunk, keep)
            for t in sorted(set().union(*attributes.values())):  # frame by frame: a save releases the frames it wrote
                _copy_frame(chunk, merged, attributes, t)
                frames += 1
                pending += 1
                if pending * per_frame * _MERGE_GARBAGE_SHARE >= _SAMPLE_LIST_BYTES * attrs * frames:
                    if not merged.Save():
                        raise OSError(f"cannot save USD working file {work}")
                    pending = 0
            chunk = None
        if not merged.Save():
            raise OSError(f"cannot save USD working file {work}")
        os.replace(work, self.path)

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
