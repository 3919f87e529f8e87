"""USD animation writer (fast: no simulation, synthetic data)."""
import filecmp
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from pxr import Gf, Sdf, Usd, UsdGeom, UsdPhysics

import warpsph.io.usd as usd_mod
import warpsph.io.usd_publish as publish_mod
from warpsph.io.usd import UsdWriter, read_frames

REPO = Path(__file__).resolve().parents[1]
RADIUS = 0.01
SIZES = [40, 37, 45, 0, 50]  # N varies between frames (one empty frame)


def synthetic_frames(seed=0, sizes=SIZES):
    rng = np.random.default_rng(seed)
    frames = []
    next_id = 0
    for n in sizes:
        frames.append(dict(
            positions=rng.random((n, 3)),  # float64 on purpose
            velocities=rng.normal(size=(n, 3)).astype(np.float32),
            ids=np.arange(next_id, next_id + n, dtype=np.int64),
            primvars={
                "density": 1000.0 + rng.normal(size=n),
                "pressure": rng.random(n).astype(np.float32),
                "vorticity": rng.normal(size=(n, 3)),
            },
        ))
        next_id += n
    return frames


def write_example(path, frames=None, dimension=3, **kw):
    frames = synthetic_frames() if frames is None else frames
    w = UsdWriter(path, fps=24.0, dimension=dimension, particle_radius=RADIUS, **kw)
    w.add_box_wall("Tank", (-1, 0, -0.5), (1, 2, 0.5), inside=True, faces=["-x", "+x", "-y", "-z", "+z"])
    w.add_box_wall("Paddle", (0.1, 0.2, -0.1), (0.3, 0.6, 0.1), inside=False, velocity=(0.5, 0, 0))
    w.add_boundary_points("TankSamples", np.random.default_rng(1).random((20, 3)), 2 * RADIUS)
    for i, fr in enumerate(frames):
        w.write_frame(i, **fr)
    assert w.frames_written == len(frames)
    w.close()
    w.close()  # idempotent
    return frames


def stage_errors(path):
    """Compliance errors: UsdUtils.ComplianceChecker where this USD has it, else UsdValidation."""
    from pxr import UsdUtils

    if hasattr(UsdUtils, "ComplianceChecker"):
        checker = UsdUtils.ComplianceChecker(rootPackageOnly=False, skipVariants=False)
        checker.CheckCompliance(str(path))
        return list(checker.GetErrors())
    from pxr import UsdValidation

    stage = Usd.Stage.Open(str(path))
    ctx = UsdValidation.ValidationContext(UsdValidation.ValidationRegistry().GetOrLoadAllValidators())
    rng = UsdValidation.ValidationTimeRange(Gf.Interval(stage.GetStartTimeCode(), stage.GetEndTimeCode()), True)
    errors = list(ctx.Validate(stage, rng)) + list(ctx.Validate(stage.GetRootLayer()))
    return [f"{e.GetName()}: {e.GetMessage()}" for e in errors
            if e.GetType() == UsdValidation.ValidationErrorType.Error]


@pytest.mark.parametrize("suffix", [".usdc", ".usda"])
def test_round_trip(tmp_path, suffix):
    path = tmp_path / "nested" / "dir" / f"anim{suffix}"  # parents are created
    frames = write_example(path)
    assert sorted(os.listdir(path.parent)) == [path.name]  # no private files left
    head = path.read_bytes()[:8]
    assert head == (b"PXR-USDC" if suffix == ".usdc" else b"#usda 1.")

    d = read_frames(path)
    assert d["fps"] == 24.0 and d["frames"] == len(frames)
    assert d["times"] == list(range(len(frames)))
    assert d["dimension"] == 3 and d["particle_radius"] == pytest.approx(RADIUS)
    assert d["fluid_path"] == "/World/Fluid"
    assert set(d["primvars"]) == {"density", "pressure", "vorticity"}
    for i, fr in enumerate(frames):
        n = len(fr["ids"])
        np.testing.assert_allclose(d["positions"][i].reshape(n, 3), fr["positions"], rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(d["velocities"][i].reshape(n, 3), fr["velocities"], rtol=1e-6)
        np.testing.assert_array_equal(d["ids"][i], fr["ids"])
        for name, want in fr["primvars"].items():
            got = d["primvars"][name][i]
            np.testing.assert_allclose(got.reshape(np.shape(want)), want, rtol=1e-6, atol=1e-7)

    stage = Usd.Stage.Open(str(path))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert UsdPhysics.GetStageKilogramsPerUnit(stage) == 1.0
    assert stage.GetTimeCodesPerSecond() == 24.0 and stage.GetFramesPerSecond() == 24.0
    assert stage.GetStartTimeCode() == 0 and stage.GetEndTimeCode() == len(frames) - 1
    assert stage.GetDefaultPrim().GetPath() == Sdf.Path("/World")
    assert stage.GetDefaultPrim().IsA(UsdGeom.Xform)
    meta = stage.GetRootLayer().customLayerData
    assert meta["warpsph:dimension"] == 3 and meta["warpsph:particleRadius"] == pytest.approx(RADIUS)
    world = stage.GetPrimAtPath("/World")
    assert world.GetAttribute("warpsph:dimension").Get() == 3

    fluid = UsdGeom.Points(stage.GetPrimAtPath("/World/Fluid"))
    pv_api = UsdGeom.PrimvarsAPI(fluid)
    for name, type_name in [("density", Sdf.ValueTypeNames.FloatArray),
                            ("pressure", Sdf.ValueTypeNames.FloatArray),
                            ("vorticity", Sdf.ValueTypeNames.Vector3fArray)]:
        pv = pv_api.GetPrimvar(name)
        assert pv and pv.GetInterpolation() == UsdGeom.Tokens.vertex
        assert pv.GetTypeName() == type_name
        assert list(pv.GetAttr().GetTimeSamples()) == list(range(len(frames)))
    # widths: one constant value 2r, authored once (not per frame)
    assert fluid.GetWidthsInterpolation() == UsdGeom.Tokens.constant
    assert fluid.GetWidthsAttr().GetNumTimeSamples() == 0
    assert list(fluid.GetWidthsAttr().Get()) == pytest.approx([2 * RADIUS])
    for i, fr in enumerate(frames):
        n = len(fr["ids"])
        if n:
            ext = np.array(fluid.GetExtentAttr().Get(i))
            p = np.asarray(fr["positions"], np.float32)
            np.testing.assert_allclose(ext[0], p.min(0) - RADIUS, rtol=1e-5)
            np.testing.assert_allclose(ext[1], p.max(0) + RADIUS, rtol=1e-5)

    tank = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Walls/Tank"))
    assert tank and len(tank.GetFaceVertexCountsAttr().Get()) == 5
    assert len(tank.GetPointsAttr().Get()) == 20 and list(tank.GetFaceVertexCountsAttr().Get()) == [4] * 5
    assert tank.GetDisplayOpacityAttr().Get()[0] == pytest.approx(0.3)
    assert tuple(tank.GetDisplayColorAttr().Get()[0]) == pytest.approx((0.5, 0.5, 0.5))
    paddle = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Walls/Paddle"))
    assert len(paddle.GetFaceVertexCountsAttr().Get()) == 6 and len(paddle.GetPointsAttr().Get()) == 24
    assert tuple(paddle.GetPrim().GetAttribute("warpsph:velocity").Get()) == (0.5, 0.0, 0.0)
    assert paddle.GetPrim().GetAttribute("warpsph:velocity").GetTypeName() == Sdf.ValueTypeNames.Float3
    bnd = UsdGeom.Points(stage.GetPrimAtPath("/World/Boundary/TankSamples"))
    assert len(bnd.GetPointsAttr().Get()) == 20 and bnd.GetPointsAttr().GetNumTimeSamples() == 0


def _face_normals(mesh):
    pts = np.array(mesh.GetPointsAttr().Get())
    idx = np.array(mesh.GetFaceVertexIndicesAttr().Get()).reshape(-1, 4)
    quads = pts[idx]
    wound = np.cross(quads[:, 1] - quads[:, 0], quads[:, 2] - quads[:, 1])
    wound /= np.linalg.norm(wound, axis=1, keepdims=True)
    authored = np.array(mesh.GetNormalsAttr().Get())
    np.testing.assert_allclose(wound, authored, atol=1e-6)  # winding agrees with the authored normals
    assert mesh.GetNormalsInterpolation() == UsdGeom.Tokens.uniform
    return quads.mean(axis=1), authored


def test_wall_normals_point_into_fluid(tmp_path):
    path = tmp_path / "walls.usda"
    write_example(path, frames=synthetic_frames(sizes=[5]))
    stage = Usd.Stage.Open(str(path))
    for name, inside in [("Tank", True), ("Paddle", False)]:
        mesh = UsdGeom.Mesh(stage.GetPrimAtPath(f"/World/Walls/{name}"))
        lo, hi = (np.array(v) for v in mesh.GetExtentAttr().Get())
        centres, normals = _face_normals(mesh)
        to_centre = np.einsum("ij,ij->i", (lo + hi) / 2 - centres, normals)
        assert np.all(to_centre > 0) if inside else np.all(to_centre < 0)


def test_2d_walls_are_thin_slabs_without_z_faces(tmp_path):
    path = tmp_path / "flat.usdc"
    w = UsdWriter(path, fps=30, dimension=2, particle_radius=RADIUS)
    w.add_box_wall("Box", (0, 0, -5), (1, 1, 5), inside=True)  # z range replaced, z faces dropped
    w.add_box_wall("Floor", (0, 0, 0), (1, 0.1, 0), inside=False, faces=["+y", "+z"])
    w.write_frame(0, positions=np.zeros((3, 3)), velocities=np.zeros((3, 3)), ids=np.arange(3))
    w.close()
    stage = Usd.Stage.Open(str(path))
    box = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Walls/Box"))
    assert len(box.GetFaceVertexCountsAttr().Get()) == 4
    z = np.array(box.GetPointsAttr().Get())[:, 2]
    assert z.min() == pytest.approx(-2 * RADIUS) and z.max() == pytest.approx(2 * RADIUS)
    _face_normals(box)
    floor = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Walls/Floor"))
    assert len(floor.GetFaceVertexCountsAttr().Get()) == 1
    assert stage.GetRootLayer().customLayerData["warpsph:dimension"] == 2


@pytest.mark.parametrize("suffix", [".usdc", ".usda"])
def test_compliance(tmp_path, suffix):
    path = tmp_path / f"anim{suffix}"
    write_example(path)
    assert stage_errors(path) == []


def test_compliance_checker_sees_errors(tmp_path):
    """The checker used above does report a non-compliant stage."""
    path = tmp_path / "bad.usda"
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.Xform.Define(stage, "/World")
    stage.GetRootLayer().Save()
    assert stage_errors(path)


def test_missing_primvar_is_blocked_and_new_primvar_created_late(tmp_path):
    path = tmp_path / "pv.usdc"
    w = UsdWriter(path, fps=10, dimension=3, particle_radius=RADIUS)
    z = lambda n: np.zeros((n, 3))
    w.write_frame(0, positions=z(4), velocities=z(4), ids=np.arange(4), primvars={"density": np.ones(4)})
    w.write_frame(1, positions=z(6), velocities=z(6), ids=np.arange(6),
                  primvars={"vorticityMagnitude": np.ones(6), "angularVelocity": np.ones((6, 3))})
    w.write_frame(2, positions=z(5), velocities=z(5), ids=np.arange(5), primvars={"density": np.full(5, 2.0)})
    w.close()
    d = read_frames(path)
    dens = d["primvars"]["density"]
    assert dens[0].tolist() == [1] * 4 and dens[1] is None and dens[2].tolist() == [2] * 5
    assert d["primvars"]["vorticityMagnitude"][0] is None and len(d["primvars"]["vorticityMagnitude"][1]) == 6
    assert np.shape(d["primvars"]["angularVelocity"][1]) == (6, 3)


def test_bad_input_is_rejected(tmp_path):
    with pytest.raises(ValueError):
        UsdWriter(tmp_path / "a.usdc", fps=30, dimension=3, particle_radius=RADIUS, ascii=True)
    with pytest.raises(ValueError):
        UsdWriter(tmp_path / "a.txt", fps=30, dimension=3, particle_radius=RADIUS)
    w = UsdWriter(tmp_path / "a.usd", fps=30, dimension=3, particle_radius=RADIUS, ascii=True)
    with pytest.raises(ValueError):
        w.write_frame(0, positions=np.zeros((3, 3)), velocities=np.zeros((2, 3)), ids=np.arange(3))
    with pytest.raises(ValueError):
        w.write_frame(0, positions=np.zeros((3, 3)), velocities=np.zeros((3, 3)), ids=np.arange(3),
                      primvars={"density": np.zeros(4)})
    with pytest.raises(ValueError):
        w.add_box_wall("W", (0, 0, 0), (1, 1, 1), inside=True, faces=["top"])
    w.write_frame(0, positions=np.zeros((3, 3)), velocities=np.zeros((3, 3)), ids=np.arange(3))
    w.close()
    with pytest.raises(RuntimeError):
        w.write_frame(1, positions=np.zeros((3, 3)), velocities=np.zeros((3, 3)), ids=np.arange(3))
    assert (tmp_path / "a.usd").read_bytes().startswith(b"#usda")  # .usd + ascii=True -> text
    assert read_frames(tmp_path / "a.usd")["frames"] == 1


def test_published_file_equals_working_file_every_frame(tmp_path, monkeypatch):
    """Every delta-copied mirror that is published (static layer, current chunk) is byte-identical
    to Sdf's working file, also across chunk boundaries."""
    monkeypatch.setattr(publish_mod, "_COPY_CHUNK", 1000)  # exercise chunked copies
    monkeypatch.setattr(publish_mod, "_CHUNK_FRAMES", (3, 3))  # chunks of 3 frames
    path = tmp_path / "delta.usdc"
    w = UsdWriter(path, fps=30, dimension=3, particle_radius=RADIUS)
    w.add_box_wall("Box", (0, 0, 0), (1, 1, 1), inside=True)
    frames = synthetic_frames(sizes=[300, 10, 2000, 0, 500, 501, 3])
    for i, fr in enumerate(frames):
        w.write_frame(i, **fr)
        live = [p for p in (w._static, w._chunk) if p is not None]
        assert len(live) == (1 if (i + 1) % 3 == 0 else 2), i
        for pub in live:
            assert filecmp.cmp(pub.published, pub.work, shallow=False), (i, pub.published)
        got = read_frames(path)
        assert got["frames"] == i + 1
        np.testing.assert_allclose(got["positions"][i], frames[i]["positions"].astype(np.float32).reshape(-1, 3))
    w.close()
    assert read_frames(path)["frames"] == 7


def test_publish_without_hard_links(tmp_path, monkeypatch):
    def no_link(*a, **k):
        raise OSError("hard links not supported")

    monkeypatch.setattr(usd_mod.os, "link", no_link)
    path = tmp_path / "copy.usdc"
    frames = write_example(path)
    assert read_frames(path)["frames"] == len(frames)
    assert os.listdir(tmp_path) == ["copy.usdc"]


CHILD = textwrap.dedent("""
    import sys, time
    import numpy as np
    from warpsph.io.usd import UsdWriter
    path, n, sleep = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
    w = UsdWriter(path, fps=30, dimension=3, particle_radius=0.01)
    w.add_box_wall("Box", (0, 0, 0), (1, 1, 1), inside=True)
    base = np.random.default_rng(0).random((n + 100, 3)).astype(np.float32)
    for f in range(1000000):
        m = n + f % 100  # the count changes every frame
        w.write_frame(f, positions=base[:m] + f, velocities=base[:m], ids=np.arange(m),
                      primvars={{"density": base[:m, 0], "vorticity": base[:m]}})
        print(f, flush=True)
        time.sleep(sleep)
""")


def _run_and_kill(tmp_path, suffix, n, sleep, frames_before_kill, extra_delay, tag):
    path = tmp_path / f"killed{tag}{suffix}"
    script = tmp_path / "child.py"
    script.write_text(CHILD.format())
    proc = subprocess.Popen([sys.executable, str(script), str(path), str(n), str(sleep)],
                            stdout=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": str(REPO)})
    try:
        done = [proc.stdout.readline() for _ in range(frames_before_kill)]
        assert all(line.strip() for line in done), "child died early"
        time.sleep(extra_delay)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    stage = Usd.Stage.Open(str(path))
    assert stage, f"{path} does not open"
    fluid = UsdGeom.Points(stage.GetPrimAtPath("/World/Fluid"))
    times = fluid.GetPointsAttr().GetTimeSamples()
    assert len(times) >= frames_before_kill
    assert list(times) == list(range(len(times)))
    assert stage.GetEndTimeCode() == len(times) - 1
    for t in times:
        m = len(fluid.GetPointsAttr().Get(t))
        assert m == len(fluid.GetIdsAttr().Get(t)) == len(fluid.GetVelocitiesAttr().Get(t))
        for name in ("density", "vorticity"):
            assert len(UsdGeom.PrimvarsAPI(fluid).GetPrimvar(name).Get(t)) == m
    return len(times)


@pytest.mark.parametrize("suffix", [".usdc", ".usda"])
def test_killed_between_frames(tmp_path, suffix):
    _run_and_kill(tmp_path, suffix, n=200, sleep=0.05, frames_before_kill=3, extra_delay=0.02, tag="")


def test_killed_during_saves(tmp_path):
    """No sleep and large frames, so most kills land inside a save (a plain in-place
    SdfLayer.Save of a .usdc corrupts the file in a sizeable fraction of such kills)."""
    rng = np.random.default_rng(0)
    for k in range(3):
        _run_and_kill(tmp_path, ".usdc", n=300_000, sleep=0.0, frames_before_kill=2,
                      extra_delay=float(rng.uniform(0, 0.3)), tag=str(k))


def test_names_are_sanitised_and_unique(tmp_path):
    path = tmp_path / "names.usdc"
    w = UsdWriter(path, fps=30, dimension=3, particle_radius=RADIUS, fluid_name="my fluid")
    w.add_box_wall("left wall", (0, 0, 0), (1, 1, 1), inside=False)
    w.add_box_wall("left wall", (2, 0, 0), (3, 1, 1), inside=False)
    w.add_boundary_points("1st", np.zeros((2, 3)), 0.02)
    w.write_frame(0, positions=np.zeros((2, 3)), velocities=np.zeros((2, 3)), ids=np.arange(2))
    w.close()
    stage = Usd.Stage.Open(str(path))
    assert stage.GetPrimAtPath("/World/Walls/left_wall").IsA(UsdGeom.Mesh)
    assert stage.GetPrimAtPath("/World/Walls/left_wall_1").IsA(UsdGeom.Mesh)
    assert stage.GetPrimAtPath("/World/Walls").IsA(UsdGeom.Scope)
    assert stage.GetPrimAtPath("/World/Boundary/_st").IsA(UsdGeom.Points)
    d = read_frames(path)
    assert d["fluid_path"] == "/World/my_fluid" and d["frames"] == 1


def _bytes_on_disk(path):
    """Bytes of `path` and of the private files beside it (<path>.clips/), each inode once."""
    seen, total = set(), 0
    clips = Path(str(path) + ".clips")
    for p in [Path(path), *(sorted(clips.iterdir()) if clips.exists() else [])]:
        st = os.stat(p)
        if st.st_ino not in seen:
            seen.add(st.st_ino)
            total += st.st_size
    return total


def test_long_output_is_linear_and_compact(tmp_path):
    """2,400 frames of 60 particles: the bytes on disk grow linearly with the frames during the run
    (equal increments per 800 frames), the published file reads every frame at any time, and the
    closed file is within 1.2 x its compacted copy (SdfLayer.Export)."""
    path = tmp_path / "long.usdc"
    rng = np.random.default_rng(3)
    n = 60
    ids = np.arange(n)
    w = UsdWriter(path, fps=60, dimension=3, particle_radius=RADIUS)
    w.add_box_wall("Box", (0, 0, 0), (1, 1, 1), inside=True)
    sizes = []
    for f in range(2400):
        w.write_frame(f, positions=rng.random((n, 3)), velocities=rng.random((n, 3)), ids=ids,
                      primvars={"density": rng.random(n), "vorticity": rng.random((n, 3))})
        if (f + 1) % 800 == 0:
            sizes.append(_bytes_on_disk(path))
    last = read_frames(path)
    assert last["frames"] == 2400 and last["end"] == 2399
    w.close()
    steps = np.diff([0] + sizes)
    assert steps.max() < 1.25 * steps.min(), f"bytes per 800 frames {steps} are not constant"
    size = path.stat().st_size
    Sdf.Layer.FindOrOpen(str(path)).Export(str(tmp_path / "compact.usdc"))
    compact = (tmp_path / "compact.usdc").stat().st_size
    assert size < 1.2 * compact, f"{size} bytes, compacted {compact}"
    assert sizes[-1] < 1.3 * compact, f"{sizes[-1]} bytes on disk during the run, compacted {compact}"
    assert sorted(os.listdir(tmp_path)) == ["compact.usdc", "long.usdc"]
    got = read_frames(path)
    assert got["frames"] == 2400 and got["times"] == list(range(2400))


@pytest.mark.parametrize("kernel_copy", ["native", "unsupported", "absent"])
def test_mirror_copy_range_copies_exactly_the_range(tmp_path, monkeypatch, kernel_copy):
    """usd_publish._copy_range(src, dst, start, stop) leaves dst = its old bytes outside [start, stop) and
    src's bytes inside, whether os.copy_file_range copies in the kernel, refuses (EXDEV: the buffered
    copy takes over) or does not exist."""
    import errno

    from warpsph.io import usd_publish

    rng = np.random.default_rng(3)
    data = rng.integers(0, 256, 3 * usd_publish._COPY_CHUNK // 2 + 17, dtype=np.uint8).tobytes()
    old = bytes(len(data))
    (tmp_path / "src").write_bytes(data)
    (tmp_path / "dst").write_bytes(old)
    if kernel_copy == "unsupported":
        def refuse(*args):
            raise OSError(errno.EXDEV, "cross-device")
        monkeypatch.setattr(usd_publish.os, "copy_file_range", refuse, raising=False)
    elif kernel_copy == "absent":
        monkeypatch.delattr(usd_publish.os, "copy_file_range", raising=False)
    start, stop = 1000, len(data) - 5
    with open(tmp_path / "src", "rb") as src, open(tmp_path / "dst", "r+b") as dst:
        usd_publish._copy_range(src, dst, start, stop)
    out = (tmp_path / "dst").read_bytes()
    assert out == old[:start] + data[start:stop] + old[stop:]
