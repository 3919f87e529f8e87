"""Per-frame particle files beside the USD: VTK XML PolyData (`.vtp`, ParaView) and binary PLY (`.ply`, Houdini).

A run with `--format usd,vtp,ply` writes, for every frame it writes to `<stem>.usdc`, the files
`<stem>.frames/<stem>.<frame:04d>.vtp` and `.ply` (frame = the USD time code). Each file is written to
a private temporary name in that folder and renamed when whole, so an interrupted run leaves only
whole files. Every array the USD gets goes in (docs/formats.md):

* `.vtp`: written here (meshio has no PolyData writer): one Verts cell per point, the arrays as
  PointData, raw appended binary data, little-endian, header_type UInt64; `read_vtp` reads it back.
* `.ply`: meshio's binary little-endian PLY writer (the `formats` extra); one vertex property per
  component (`vx vy vz`, `vorticity_x` ..., `density`), ids as int32 (PLY has no standard int64).
"""
from __future__ import annotations

import os
import re
import sys
from pathlib import Path

import numpy as np

FRAME_FORMATS = ("vtp", "ply")
"""The per-frame formats (`usd` is the animation itself)."""

PRIVATE_PREFIX = ".warpsph-tmp-"
"""Start of the name of a frame file being written (renamed to its own name when whole)."""

_VTK_TYPES = {np.dtype(np.float32): "Float32", np.dtype(np.float64): "Float64", np.dtype(np.int32): "Int32",
              np.dtype(np.int64): "Int64", np.dtype(np.uint8): "UInt8"}
_NUMPY_TYPES = {v: k for k, v in _VTK_TYPES.items()}


def frames_dir(usd_path) -> Path:
    """The folder of the per-frame files of the USD `usd_path`: `<stem>.frames` beside it."""
    usd_path = Path(usd_path)
    return usd_path.with_name(f"{usd_path.stem}.frames")


def frame_file(folder, stem: str, frame: int, fmt: str) -> Path:
    """`folder/<stem>.<frame:04d>.<fmt>`."""
    return Path(folder) / f"{stem}.{int(frame):04d}.{fmt}"


def require_meshio(formats) -> None:
    """Raise a one-line WarpsphError when `formats` has 'ply' and meshio is not installed."""
    if "ply" not in formats:
        return
    try:
        import meshio  # noqa: F401
    except ImportError:
        from ..errors import WarpsphError

        raise WarpsphError('--format: ply: needs meshio; pip install "warpsph[formats]"') from None


def components(name: str, values: np.ndarray) -> list[tuple[str, np.ndarray]]:
    """The scalar columns of one array for PLY: (n,) -> [(name, v)]; (n, 3) velocity -> vx vy vz,
    any other (n, 3) -> name_x, name_y, name_z."""
    a = np.asarray(values)
    if a.ndim == 1:
        return [(name, a)]
    prefix = "v" if name == "velocity" else f"{name}_"
    return [(f"{prefix}{axis}", a[:, k]) for k, axis in enumerate("xyz")]


# --------------------------------------------------------------------------- VTK XML PolyData


def vtp_bytes(points: np.ndarray, arrays: dict) -> bytes:
    """A VTK XML PolyData file: points (n, 3), one Verts cell per point, `arrays` name -> (n,) or (n, 3)
    as PointData (float32/float64/int32/int64 kept as they are; float16 stored as Float32, which VTK
    XML has no 16-bit type for). Raw appended data, little-endian, UInt64 block headers."""
    pts = np.ascontiguousarray(points, dtype="<f4").reshape(-1, 3)
    n = len(pts)
    blocks = []  # the appended blocks, little-endian bytes, in order

    def block(values) -> int:
        offset = sum(8 + len(b) for b in blocks)
        a = np.ascontiguousarray(values)
        blocks.append(a.astype(a.dtype.newbyteorder("<"), copy=False).tobytes())
        return offset

    point_data = []
    for name, values in arrays.items():
        a = np.asarray(values)
        if a.dtype == np.float16:
            a = a.astype(np.float32)
        if a.dtype not in _VTK_TYPES or a.shape[0] != n or a.ndim not in (1, 2):
            raise ValueError(f"array {name!r}: expected ({n},) or ({n}, k) of {sorted(map(str, _VTK_TYPES))}, got {a.shape} {a.dtype}")
        ncomp = 1 if a.ndim == 1 else a.shape[1]
        point_data.append(f'<DataArray type="{_VTK_TYPES[a.dtype]}" Name="{name}" NumberOfComponents="{ncomp}" '
                          f'format="appended" offset="{block(a)}"/>')
    points_xml = f'<DataArray type="Float32" Name="Points" NumberOfComponents="3" format="appended" offset="{block(pts)}"/>'
    conn = block(np.arange(n, dtype=np.int64))
    offs = block(np.arange(1, n + 1, dtype=np.int64))
    head = "\n".join([
        '<?xml version="1.0"?>',
        '<VTKFile type="PolyData" version="1.0" byte_order="LittleEndian" header_type="UInt64">',
        "<PolyData>",
        f'<Piece NumberOfPoints="{n}" NumberOfVerts="{n}" NumberOfLines="0" NumberOfStrips="0" NumberOfPolys="0">',
        "<PointData>", *point_data, "</PointData>",
        "<Points>", points_xml, "</Points>",
        "<Verts>",
        f'<DataArray type="Int64" Name="connectivity" NumberOfComponents="1" format="appended" offset="{conn}"/>',
        f'<DataArray type="Int64" Name="offsets" NumberOfComponents="1" format="appended" offset="{offs}"/>',
        "</Verts>",
        "</Piece>",
        "</PolyData>",
        '<AppendedData encoding="raw">',
        "_",
    ]).encode()
    data = b"".join(np.uint64(len(b)).astype("<u8").tobytes() + b for b in blocks)
    return head + data + b"\n</AppendedData>\n</VTKFile>\n"


def read_vtp(path) -> dict:
    """Read a `.vtp` written by `vtp_bytes`: {"points": (n, 3), "verts": (connectivity, offsets),
    "point_data": {name: array}} (xml.etree for the header, numpy for the appended blocks)."""
    from xml.etree import ElementTree  # here, not at import: 50 ms of every run's start-up for a reader few runs use

    raw = Path(path).read_bytes()
    marker = raw.index(b'<AppendedData encoding="raw">')
    start = raw.index(b"_", marker) + 1
    root = ElementTree.fromstring(raw[:marker] + b"</VTKFile>")
    if root.get("type") != "PolyData" or root.get("header_type") != "UInt64" or root.get("byte_order") != "LittleEndian":
        raise ValueError(f"{path}: not a little-endian UInt64-header VTK PolyData file")
    piece = root.find("PolyData/Piece")

    def array(el) -> np.ndarray:
        at = start + int(el.get("offset"))
        nbytes = int(np.frombuffer(raw, "<u8", 1, at)[0])
        a = np.frombuffer(raw, _NUMPY_TYPES[el.get("type")].newbyteorder("<"), nbytes // _NUMPY_TYPES[el.get("type")].itemsize, at + 8)
        ncomp = int(el.get("NumberOfComponents", "1"))
        return a.reshape(-1, ncomp) if ncomp > 1 else a

    verts = {el.get("Name"): array(el) for el in piece.find("Verts")}
    return {"points": array(piece.find("Points/DataArray")).reshape(-1, 3),
            "verts": (verts["connectivity"], verts["offsets"]),
            "point_data": {el.get("Name"): array(el) for el in piece.find("PointData")}}


# --------------------------------------------------------------------------- PLY (meshio)


def write_ply(path, points: np.ndarray, arrays: dict) -> None:
    """Binary little-endian PLY of the points (float32 x y z) with one vertex property per component of
    `arrays` (float32; integer arrays as int32), written by meshio."""
    import meshio

    if sys.byteorder != "little":  # meshio writes the machine's byte order
        raise OSError(f"{path}: PLY output needs a little-endian machine")
    point_data = {}
    for name, values in arrays.items():
        a = np.asarray(values)
        dtype = np.int32 if np.issubdtype(a.dtype, np.integer) else np.float32
        for column, v in components(name, a):
            point_data[column] = np.ascontiguousarray(v, dtype=dtype)
    meshio.write_points_cells(str(path), np.ascontiguousarray(points, dtype=np.float32).reshape(-1, 3), [],
                              point_data=point_data, file_format="ply", binary=True)


# --------------------------------------------------------------------------- the writer of a run


class FrameFilesWriter:
    """Writes the per-frame files of one run into `folder` (which exists): `write(frame, points, arrays)`
    makes `<stem>.<frame:04d>.<fmt>` for each format, each through a private name renamed when whole."""

    def __init__(self, folder, stem: str, formats):
        self.folder, self.stem = Path(folder), str(stem)
        self.formats = tuple(f for f in FRAME_FORMATS if f in formats)
        self.files_written = 0

    def write(self, frame: int, points: np.ndarray, arrays: dict) -> None:
        """One frame: points (n, 3) [m], arrays name -> (n,) or (n, 3) (the USD's primvars and 'id')."""
        for fmt in self.formats:
            final = frame_file(self.folder, self.stem, frame, fmt)
            tmp = self.folder / f"{PRIVATE_PREFIX}{os.getpid()}-{final.name}"
            try:
                if fmt == "vtp":
                    _write_bytes(tmp, vtp_bytes(points, arrays))
                else:
                    write_ply(tmp, points, arrays)
                os.replace(tmp, final)
            except BaseException:
                _unlink(tmp)
                raise
            self.files_written += 1

    def remove_private_files(self) -> None:
        """Remove the private files of killed runs in the folder (an interrupted write of this process too)."""
        for p in self.folder.glob(f"{PRIVATE_PREFIX}*"):
            _unlink(p)


def clear_frame_files(folder, stem: str) -> None:
    """Remove `<stem>.NNNN.vtp|ply` and private files from `folder` (the frames of a run --overwrite replaces)."""
    frame_name = re.compile(re.escape(stem) + r"\.[0-9]{4,}\.(" + "|".join(FRAME_FORMATS) + ")")
    for p in Path(folder).iterdir():
        if frame_name.fullmatch(p.name) or p.name.startswith(PRIVATE_PREFIX):
            _unlink(p)


def _write_bytes(path: Path, data: bytes) -> None:
    with open(path, "wb") as f:
        f.write(data)


def _unlink(path) -> None:
    try:
        os.unlink(path)
    except OSError:
        pass
