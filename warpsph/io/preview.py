"""Quick preview images of a run: Warp kernels, no renderer dependency (same code on CPU and CUDA).

Particles are splatted as shaded spheres (a depth pass with ``wp.atomic_min``, then a shading pass
that colours the pixels whose depth a particle won), the surface mesh and the obstacles (opaque grey)
are ray-cast (``wp.Mesh``, ``wp.mesh_query_ray``, vertex normals interpolated). Both stand on a checkered floor at the bottom
of the scene, from a default camera that frames the walls, obstacles and fluid (looking down at
about 30 degrees, 40 degrees vertical field of view). Images are written as 8-bit RGB PNG by
:func:`write_png` (zlib + struct).
"""
from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass

import numpy as np
import warp as wp

_FOV_DEG = 40.0
_VIEW_DIR = (0.55, 0.55, 1.0)  # from the scene centre towards the camera (+z front, +y up)
_LIGHT = (0.4, 0.8, 0.45)
_MAX_SPLAT_PX = 96  # a particle's screen radius is clamped to this many pixels


@dataclass
class Camera:
    """A pinhole camera: eye [m], orthonormal forward/right/up, focal length [pixels], image size [pixels]."""

    eye: tuple
    forward: tuple
    right: tuple
    up: tuple
    focal: float
    width: int
    height: int


def default_camera(lo, hi, width: int = 640, height: int = 480) -> Camera:
    """A camera framing the box [lo, hi] (3 numbers each, m): the box's bounding sphere fits the image."""
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    centre, radius = 0.5 * (lo + hi), max(0.5 * float(np.linalg.norm(hi - lo)), 1e-6)
    back = np.asarray(_VIEW_DIR) / np.linalg.norm(_VIEW_DIR)
    half = math.radians(_FOV_DEG) / 2 * min(1.0, width / height)  # the narrower side bounds the fit
    eye = centre + back * radius / math.sin(half) * 1.02
    forward = -back
    right = np.cross(forward, [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    focal = 0.5 * height / math.tan(math.radians(_FOV_DEG) / 2)
    return Camera(tuple(eye), tuple(forward), tuple(right), tuple(up), float(focal), int(width), int(height))


@wp.func
def _ray_dir(i: int, j: int, w: int, h: int, f: wp.vec3, r: wp.vec3, u: wp.vec3, focal: float):
    x = (float(i) + 0.5 - 0.5 * float(w)) / focal
    y = (0.5 * float(h) - float(j) - 0.5) / focal
    return wp.normalize(f + x * r + y * u)


@wp.kernel
def _background(eye: wp.vec3, f: wp.vec3, r: wp.vec3, u: wp.vec3, focal: float, w: int, h: int,
                floor_y: float, lo: wp.vec3, hi: wp.vec3, tile: float,
                depth: wp.array(dtype=float), color: wp.array(dtype=wp.vec3)):
    """Sky gradient, and the checkered floor y = floor_y over [lo, hi] in x and z (padded by a third)."""
    tid = wp.tid()
    i = tid % w
    j = tid // w
    d = _ray_dir(i, j, w, h, f, r, u, focal)
    sky = wp.lerp(wp.vec3(0.92, 0.94, 0.97), wp.vec3(0.55, 0.65, 0.8), wp.clamp(0.5 + d[1], 0.0, 1.0))
    depth[tid] = 1.0e30
    color[tid] = sky
    if d[1] < -1.0e-6:
        t = (floor_y - eye[1]) / d[1]
        p = eye + t * d
        pad = 0.35 * (hi - lo)
        if t > 0.0 and p[0] > lo[0] - pad[0] and p[0] < hi[0] + pad[0] and p[2] > lo[2] - pad[2] and p[2] < hi[2] + pad[2]:
            k = int(wp.floor(p[0] / tile)) + int(wp.floor(p[2] / tile))
            c = 0.78
            if k % 2 == 0:
                c = 0.68
            depth[tid] = t * wp.dot(d, f)
            color[tid] = wp.vec3(c, c, c * 1.02)


@wp.func
def _splat_box(p: wp.vec3, radius: float, eye: wp.vec3, f: wp.vec3, r: wp.vec3, u: wp.vec3, focal: float, w: int, h: int):
    """(screen x, screen y, screen radius, view depth) of a sphere; radius < 0 when behind the camera."""
    d = p - eye
    z = wp.dot(d, f)
    if z <= radius:
        return wp.vec4(0.0, 0.0, -1.0, z)
    sx = 0.5 * float(w) + focal * wp.dot(d, r) / z
    sy = 0.5 * float(h) - focal * wp.dot(d, u) / z
    sr = wp.min(focal * radius / z, float(_MAX_SPLAT_PX))
    return wp.vec4(sx, sy, sr, z)


@wp.kernel
def _splat(pos: wp.array(dtype=wp.vec3), colors: wp.array(dtype=wp.vec3), radius: float, shade: int,
           eye: wp.vec3, f: wp.vec3, r: wp.vec3, u: wp.vec3, focal: float, w: int, h: int, light: wp.vec3,
           depth: wp.array(dtype=float), color: wp.array(dtype=wp.vec3)):
    """shade = 0: the nearest sphere depth per pixel (atomic min); 1: colour the pixels this particle won."""
    k = wp.tid()
    s = _splat_box(pos[k], radius, eye, f, r, u, focal, w, h)
    if s[2] <= 0.0:
        return
    i0 = wp.max(int(s[0] - s[2]), 0)
    i1 = wp.min(int(s[0] + s[2]) + 1, w)
    j0 = wp.max(int(s[1] - s[2]), 0)
    j1 = wp.min(int(s[1] + s[2]) + 1, h)
    base = colors[0]
    if colors.shape[0] > 1:
        base = colors[k]
    for j in range(j0, j1):
        for i in range(i0, i1):
            dx = (float(i) + 0.5 - s[0]) / s[2]
            dy = (float(j) + 0.5 - s[1]) / s[2]
            q = dx * dx + dy * dy
            if q <= 1.0:
                cz = wp.sqrt(1.0 - q)
                z = s[3] - radius * cz
                pix = j * w + i
                if shade == 0:
                    wp.atomic_min(depth, pix, z)
                elif depth[pix] == z:
                    n = dx * r - dy * u - cz * f
                    lam = wp.max(wp.dot(n, light), 0.0)
                    hv = wp.normalize(light - f)
                    spec = wp.pow(wp.max(wp.dot(n, hv), 0.0), 40.0)
                    color[pix] = base * (0.3 + 0.7 * lam) + wp.vec3(0.35 * spec)


@wp.kernel
def _raycast(mesh: wp.uint64, normals: wp.array(dtype=wp.vec3), tint: wp.vec3, see_through: float,
             eye: wp.vec3, f: wp.vec3, r: wp.vec3, u: wp.vec3, focal: float, w: int, h: int, light: wp.vec3,
             depth: wp.array(dtype=float), color: wp.array(dtype=wp.vec3)):
    """The nearest surface hit per pixel, shaded (Lambert, specular, a Fresnel-like rim) over what is behind
    (`see_through` of it shows where the surface faces the camera: 0.25 water, 0 solid)."""
    tid = wp.tid()
    d = _ray_dir(tid % w, tid // w, w, h, f, r, u, focal)
    q = wp.mesh_query_ray(mesh, eye, d, 1.0e6)
    if not q.result:
        return
    z = q.t * wp.dot(d, f)
    if z >= depth[tid]:
        return
    idx0 = wp.mesh_get_index(mesh, q.face * 3 + 0)
    idx1 = wp.mesh_get_index(mesh, q.face * 3 + 1)
    idx2 = wp.mesh_get_index(mesh, q.face * 3 + 2)
    n = wp.normalize(q.u * normals[idx0] + q.v * normals[idx1] + (1.0 - q.u - q.v) * normals[idx2])
    if wp.dot(n, d) > 0.0:
        n = -n
    lam = wp.max(wp.dot(n, light), 0.0)
    hv = wp.normalize(light - d)
    spec = wp.pow(wp.max(wp.dot(n, hv), 0.0), 60.0)
    rim = wp.pow(1.0 - wp.abs(wp.dot(n, d)), 3.0)
    behind = color[tid]
    lit = tint * (0.35 + 0.65 * lam)
    color[tid] = wp.lerp(lit, behind, see_through * (1.0 - rim)) + wp.vec3(0.5 * spec + 0.25 * rim)
    depth[tid] = z


def _vertex_normals(v, t):
    fn = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    n = np.zeros_like(v)
    for k in range(3):
        np.add.at(n, t[:, k], fn)
    return (n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)).astype(np.float32)


def _draw_mesh(vertices, triangles, normals, tint, see_through, cam, light, depth, color, device):
    """Ray-cast one triangle mesh (vertices (M, 3) [m], triangles (K, 3), normals (M, 3) or None) into the image."""
    v = np.asarray(vertices, np.float32).reshape(-1, 3)
    t = np.asarray(triangles, np.int32).reshape(-1, 3)
    n = _vertex_normals(v, t) if normals is None or len(normals) != len(v) else np.asarray(normals, np.float32)
    mesh = wp.Mesh(points=wp.array(v, dtype=wp.vec3, device=device), indices=wp.array(t.reshape(-1), dtype=int, device=device))
    nrm = wp.array(n, dtype=wp.vec3, device=device)
    wp.launch(_raycast, cam[-1] * cam[-2], inputs=[mesh.id, nrm, wp.vec3(*tint), float(see_through), *cam, light, depth, color],
              device=device)


def render(camera: Camera, *, floor_y: float, lo, hi, positions=None, radius: float = 0.0, colors=None,
           vertices=None, triangles=None, normals=None, solids=None, device="cpu") -> np.ndarray:
    """An image (height, width, 3) uint8: particles (positions (N, 3) [m], radius [m], colors (N, 3) or
    (1, 3) in [0, 1]) and/or a triangle mesh (vertices (M, 3), triangles (K, 3), vertex normals (M, 3)),
    with `solids` (vertices, triangles) drawn as opaque grey (the obstacles)."""
    w, h = camera.width, camera.height
    eye, f, r, u = (wp.vec3(*map(float, a)) for a in (camera.eye, camera.forward, camera.right, camera.up))
    light = wp.vec3(*(np.asarray(_LIGHT) / np.linalg.norm(_LIGHT)))
    depth = wp.zeros(w * h, dtype=float, device=device)
    color = wp.zeros(w * h, dtype=wp.vec3, device=device)
    lo3, hi3 = wp.vec3(*map(float, lo)), wp.vec3(*map(float, hi))
    tile = max(float(np.max(np.asarray(hi) - np.asarray(lo))) / 10.0, 1e-6)
    cam = (eye, f, r, u, float(camera.focal), w, h)
    wp.launch(_background, w * h, inputs=[*cam, float(floor_y), lo3, hi3, tile, depth, color], device=device)
    if solids is not None and len(solids[1]):
        _draw_mesh(solids[0], solids[1], None, (0.62, 0.6, 0.56), 0.0, cam, light, depth, color, device)
    if positions is not None and len(positions):
        pos = wp.array(np.asarray(positions, np.float32).reshape(-1, 3), dtype=wp.vec3, device=device)
        c = np.asarray(colors if colors is not None else [(0.2, 0.5, 0.95)], np.float32).reshape(-1, 3)
        col = wp.array(c, dtype=wp.vec3, device=device)
        for shade in (0, 1):
            wp.launch(_splat, len(pos), inputs=[pos, col, float(radius), shade, *cam, light, depth, color], device=device)
    if vertices is not None and triangles is not None and len(triangles):
        _draw_mesh(vertices, triangles, normals, (0.35, 0.6, 0.9), 0.25, cam, light, depth, color, device)
    img = color.numpy().reshape(h, w, 3)
    return (np.clip(img, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def write_png(path, image: np.ndarray) -> None:
    """Write an (height, width, 3) uint8 image as an 8-bit RGB PNG (no filter, zlib level 6)."""
    img = np.ascontiguousarray(image, dtype=np.uint8)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"image must have shape (height, width, 3), got {img.shape}")
    h, w = img.shape[:2]
    raw = np.concatenate([np.zeros((h, 1), np.uint8), img.reshape(h, w * 3)], axis=1).tobytes()

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    data = (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b""))
    with open(path, "wb") as fh:
        fh.write(data)


def read_png(path) -> np.ndarray:
    """Read back an 8-bit RGB PNG written by :func:`write_png` (filter 0 rows): (height, width, 3) uint8."""
    data = open(path, "rb").read()
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        raise ValueError(f"{path}: not a PNG file")
    pos, idat, w, h = 8, b"", 0, 0
    while pos < len(data):
        (n,) = struct.unpack(">I", data[pos:pos + 4])
        kind, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + n]
        if kind == b"IHDR":
            w, h = struct.unpack(">II", body[:8])
        elif kind == b"IDAT":
            idat += body
        pos += 12 + n
    rows = np.frombuffer(zlib.decompress(idat), np.uint8).reshape(h, 1 + 3 * w)
    return rows[:, 1:].reshape(h, w, 3)


def _mesh_at(mesh, t):
    from pxr import Usd

    tc = Usd.TimeCode(t)
    v = np.array(mesh.GetPointsAttr().Get(tc) or [], np.float32).reshape(-1, 3)
    idx = np.array(mesh.GetFaceVertexIndicesAttr().Get(tc) or [], np.int64)
    counts = np.array(mesh.GetFaceVertexCountsAttr().Get(tc) or [], np.int64)
    n = np.array(mesh.GetNormalsAttr().Get(tc) or [], np.float32).reshape(-1, 3)
    if len(counts) and np.all(counts == 3):
        return v, idx.reshape(-1, 3), n
    tris, k = [], 0  # fan-triangulate polygons (walls are quads)
    for c in counts:
        tris += [(idx[k], idx[k + a], idx[k + a + 1]) for a in range(1, c - 1)]
        k += c
    return v, np.array(tris, np.int64).reshape(-1, 3), None


def _surface_mesh(stage, path):
    """The first Mesh named *Surface under /World (a surface layer's), or SurfaceError."""
    from pxr import Usd, UsdGeom

    from .surface import SurfaceError

    for prim in Usd.PrimRange(stage.GetPrimAtPath("/World")):
        if prim.IsA(UsdGeom.Mesh) and prim.GetName().endswith("Surface"):
            return UsdGeom.Mesh(prim)
    raise SurfaceError(path, "--surface", "no surface mesh (render the output of `warpsph surface RUN.usdc`)")


def framing_box(particles, times, positions=None):
    """(lo, hi), 3 numbers each [m]: the walls and obstacles at every frame of `times`, and the fluid
    (`positions`, one (N, 3) array per frame; None: read from `particles`) padded by the particle radius."""
    from pxr import Usd, UsdGeom

    stage = particles.stage
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for k, t in enumerate(times):
        cache = UsdGeom.BBoxCache(Usd.TimeCode(t), [UsdGeom.Tokens.default_, UsdGeom.Tokens.render])
        for scope in ("/World/Walls", "/World/Obstacles"):
            prim = stage.GetPrimAtPath(scope)
            if prim:
                box = cache.ComputeWorldBound(prim).ComputeAlignedRange()
                if not box.IsEmpty():
                    lo, hi = np.minimum(lo, box.GetMin()), np.maximum(hi, box.GetMax())
        pos = positions[k] if positions is not None else particles.frame(t)[0]
        if len(pos):
            lo = np.minimum(lo, pos.min(axis=0) - particles.radius)
            hi = np.maximum(hi, pos.max(axis=0) + particles.radius)
    if not np.all(np.isfinite(lo)):
        lo, hi = np.zeros(3), np.ones(3)
    if particles.dimension == 2:
        lo[2], hi[2] = min(lo[2], -particles.radius), max(hi[2], particles.radius)
    return lo, hi


def _obstacle_triangles(stage, t):
    """(vertices (M, 3) [m], triangles (K, 3)): every Mesh under /World/Obstacles at frame t, in world space."""
    from pxr import Usd, UsdGeom

    scope = stage.GetPrimAtPath("/World/Obstacles")
    verts, tris, offset = [], [], 0
    if not scope:
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int64)
    xforms = UsdGeom.XformCache(Usd.TimeCode(t))
    for prim in Usd.PrimRange(scope):
        if not prim.IsA(UsdGeom.Mesh):
            continue
        v, tri, _ = _mesh_at(UsdGeom.Mesh(prim), t)
        if not len(tri):
            continue
        m = np.array(xforms.GetLocalToWorldTransform(prim), np.float64)  # row vectors: p' = [p 1] m
        verts.append(v @ m[:3, :3] + m[3, :3])
        tris.append(tri + offset)
        offset += len(v)
    if not verts:
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int64)
    return np.concatenate(verts).astype(np.float32), np.concatenate(tris)


def _particle_colors(particles, t, count):
    """The fluid's displayColor at frame t, (count, 3) or (1, 3) in [0, 1]; None when it has none that fits."""
    from pxr import Usd, UsdGeom

    pv = UsdGeom.PrimvarsAPI(particles.fluid).GetPrimvar("displayColor")
    if pv:
        c = pv.GetAttr().Get(Usd.TimeCode(t))
        if c is not None and len(c) in (1, count):
            return np.array(c, np.float32).reshape(-1, 3)
    return None


def render_frame(particles, t, camera, lo, hi, *, surface_mesh=None, device="cpu"):
    """(image (height, width, 3) uint8, particle count, triangle count) of frame t: the obstacles, and the
    particles or the `surface_mesh` (a UsdGeom.Mesh) when one is given."""
    pos, _ = particles.frame(t)
    kw = dict(floor_y=float(lo[1]), lo=lo, hi=hi, solids=_obstacle_triangles(particles.stage, t), device=device)
    if surface_mesh is not None:
        v, tri, n = _mesh_at(surface_mesh, t)
        return render(camera, vertices=v, triangles=tri, normals=n, **kw), len(pos), len(tri)
    colors = _particle_colors(particles, t, len(pos))
    return render(camera, positions=pos, radius=particles.radius, colors=colors, **kw), len(pos), 0


@dataclass
class PreviewSummary:
    """What render_file drew: the frame, particle and triangle counts, the seconds it took."""

    frame: float
    particles: int
    triangles: int
    seconds: float


def _open_run(path, surface):
    """(ParticleFile, surface UsdGeom.Mesh or None) of `path`; SurfaceError when it has no frames."""
    from .surface import SurfaceError, open_particles

    particles = open_particles(path)
    if not particles.times:
        raise SurfaceError(path, "/World", "the file holds no frames")
    return particles, (_surface_mesh(particles.stage, path) if surface else None)


def render_file(path, output, *, frame=None, surface=False, width=640, height=480, device="cpu") -> PreviewSummary:
    """Render frame `frame` (a frame number; None: the last) of the USD file `path` to the PNG `output`:
    the particles, or with `surface` the first Mesh named *Surface under /World (`path` is then a
    surface layer, `warpsph surface`'s output). The camera frames the walls, obstacles and the fluid."""
    import time

    from .surface import SurfaceError

    t0 = time.perf_counter()
    particles, surf = _open_run(path, surface)
    times = particles.times
    t = times[-1] if frame is None else float(frame)
    if t not in times:
        raise SurfaceError(path, "--frame", f"no frame {frame} (the file has frames {times[0]:g} to {times[-1]:g})")
    lo, hi = framing_box(particles, [t])
    camera = default_camera(lo, hi, width, height)
    image, count, tris = render_frame(particles, t, camera, lo, hi, surface_mesh=surf, device=device)
    write_png(output, image)
    return PreviewSummary(t, count, tris, time.perf_counter() - t0)


@dataclass
class AnimationSummary:
    """What render_animation drew: the frame numbers, the largest particle and triangle counts, frames
    per second of the file, the seconds it took."""

    frames: list
    particles: int
    triangles: int
    fps: float
    seconds: float


def render_animation(path, output, *, frames=None, surface=False, width=640, height=480, fps=None,
                     device="cpu", progress=None) -> AnimationSummary:
    """Render the frames `frames` (frame numbers; None: all) of `path` into the GIF or MP4 `output`
    (by its suffix; warpsph.io.animation) at `fps` frames per second (None: the run's own rate), from
    one camera that frames the walls, obstacles and the fluid over every frame of the run.
    `progress()` is called after each frame."""
    import time

    from .animation import open_writer

    t0 = time.perf_counter()
    particles, surf = _open_run(path, surface)
    frames = list(particles.times if frames is None else frames)
    rate = float(fps or particles.fps or 24.0)
    lo, hi = framing_box(particles, particles.times)
    camera = default_camera(lo, hi, width, height)
    most_particles = most_triangles = 0
    with open_writer(output, rate) as writer:
        for t in frames:
            image, count, tris = render_frame(particles, t, camera, lo, hi, surface_mesh=surf, device=device)
            writer.append(image)
            most_particles, most_triangles = max(most_particles, count), max(most_triangles, tris)
            if progress is not None:
                progress()
    return AnimationSummary(frames, most_particles, most_triangles, rate, time.perf_counter() - t0)
