"""Per-frame particle files (.vtp, .ply), export selection, half precision and --device auto (docs/formats.md).

Every test runs a tiny scene on the CPU (tests/data/tiny_2d.toml: 25 particles, tiny_3d.toml: 64
micropolar particles) through `warpsph run` and reads back what it wrote: the USD with pxr, the .vtp
with xml.etree + numpy (io/frames.read_vtp) and meshio's .vtu, the .ply with meshio and a header parse.
"""
import os
import sys
from pathlib import Path

import numpy as np
import pytest
from pxr import Usd

from warpsph.cli import main
from warpsph.io import frames as frame_io
from warpsph.io.frames import frame_file, frames_dir, read_vtp
from warpsph.io.usd import read_frames
from warpsph.warp_runtime import resolve_device

DATA = Path(__file__).parent / "data"
TINY_2D, TINY_3D = DATA / "tiny_2d.toml", DATA / "tiny_3d.toml"
ALL_2D = ("velocity", "density", "pressure", "vorticity", "vorticityMagnitude")


def run(scene, out, *flags, scene_text=None):
    """`warpsph run` in-process, quiet; scene_text: extra TOML appended to a copy of `scene`."""
    if scene_text is not None:
        copy = Path(out).with_name(Path(scene).name)
        copy.write_text(Path(scene).read_text() + "\n" + scene_text)
        scene = copy
    return main(["run", str(scene), "-q", "-o", str(out), *flags])


def usd_arrays(usd, k):
    """Frame k of a run's USD: (time code, points, {name: array} of velocity, the primvars and id)."""
    r = read_frames(usd)
    arrays = {name: values[k] for name, values in r["primvars"].items() if values[k] is not None}
    if r["velocities"][k] is not None:
        arrays["velocity"] = r["velocities"][k]
    arrays["id"] = r["ids"][k]
    return int(r["times"][k]), r["positions"][k], arrays


def ply_header_and_data(path):
    """Parse a binary PLY by hand: (format line, vertex count, [(type, name)], structured array)."""
    raw = Path(path).read_bytes()
    end = raw.index(b"end_header\n") + len(b"end_header\n")
    lines = raw[:end].decode("ascii").splitlines()
    assert lines[0] == "ply"
    fmt = next(line for line in lines if line.startswith("format "))
    count = int(next(line for line in lines if line.startswith("element vertex ")).split()[2])
    props = [tuple(line.split()[1:3]) for line in lines if line.startswith("property ")]
    types = {"float": "<f4", "int32": "<i4", "int": "<i4", "double": "<f8"}
    dtype = np.dtype([(name, types[t]) for t, name in props])
    assert len(raw) - end == count * dtype.itemsize
    return fmt, count, props, np.frombuffer(raw, dtype, count, end)


@pytest.fixture(scope="module")
def run_2d(tmp_path_factory):
    out = tmp_path_factory.mktemp("fmt2d") / "t.usdc"
    assert run(TINY_2D, out, "--format", "usd,vtp,ply") == 0
    return out


def test_vtp_holds_every_usd_array_of_every_frame(run_2d):
    r = read_frames(run_2d)
    folder = frames_dir(run_2d)
    assert folder == run_2d.with_name("t.frames")
    assert sorted(p.name for p in folder.glob("*.vtp")) == [f"t.{int(t):04d}.vtp" for t in r["times"]]
    assert r["frames"] == 3
    for k in range(r["frames"]):
        t, points, arrays = usd_arrays(run_2d, k)
        d = read_vtp(frame_file(folder, "t", t, "vtp"))
        n = len(points)
        np.testing.assert_array_equal(d["points"], points.astype(np.float32))
        assert np.all(d["points"][:, 2] == 0.0)  # 2D: z = 0
        np.testing.assert_array_equal(d["verts"][0], np.arange(n))
        np.testing.assert_array_equal(d["verts"][1], np.arange(1, n + 1))
        assert set(d["point_data"]) == set(ALL_2D) | {"id"}
        for name, values in arrays.items():
            np.testing.assert_array_equal(d["point_data"][name], values, err_msg=name)
        assert d["point_data"]["id"].dtype == np.int64
        assert d["point_data"]["velocity"].shape == (n, 3) and d["point_data"]["density"].shape == (n,)
        assert np.all(d["point_data"]["density"] > 500.0)  # real water densities, not zeros


def test_vtp_matches_a_meshio_vtu_of_the_same_frame(run_2d, tmp_path):
    meshio = pytest.importorskip("meshio")
    t, points, arrays = usd_arrays(run_2d, 2)
    vtu = tmp_path / "same.vtu"
    meshio.write_points_cells(str(vtu), points.astype(np.float32), [("vertex", np.arange(len(points)).reshape(-1, 1))],
                              point_data={k: np.asarray(v) for k, v in arrays.items()})
    m = meshio.read(str(vtu))
    d = read_vtp(frame_file(frames_dir(run_2d), "t", t, "vtp"))
    np.testing.assert_array_equal(d["points"], m.points)
    for name in arrays:
        np.testing.assert_array_equal(d["point_data"][name], m.point_data[name], err_msg=name)


def test_vtp_opens_in_vtk(run_2d):
    vtk = pytest.importorskip("vtk")  # not a dependency; ParaView's reader, where it is installed
    from vtk.util.numpy_support import vtk_to_numpy

    path = frame_file(frames_dir(run_2d), "t", 1, "vtp")
    reader = vtk.vtkXMLPolyDataReader()
    reader.SetFileName(str(path))
    reader.Update()
    poly = reader.GetOutput()
    d = read_vtp(path)
    assert poly.GetNumberOfPoints() == poly.GetNumberOfVerts() == len(d["points"]) == 25
    np.testing.assert_array_equal(vtk_to_numpy(poly.GetPoints().GetData()), d["points"])
    for name, values in d["point_data"].items():
        np.testing.assert_array_equal(vtk_to_numpy(poly.GetPointData().GetArray(name)), values, err_msg=name)


def test_ply_reads_back_with_meshio_and_a_header_parse(run_2d):
    meshio = pytest.importorskip("meshio")
    t, points, arrays = usd_arrays(run_2d, 2)
    path = frame_file(frames_dir(run_2d), "t", t, "ply")
    fmt, count, props, data = ply_header_and_data(path)
    assert fmt == "format binary_little_endian 1.0" and count == len(points)
    names = [name for _, name in props]
    assert names == ["x", "y", "z", "vx", "vy", "vz", "density", "pressure", "vorticity_x", "vorticity_y", "vorticity_z",
                     "vorticityMagnitude", "id"]
    assert dict((n, t) for t, n in props)["density"] == "float" and dict((n, t) for t, n in props)["id"] == "int32"
    np.testing.assert_array_equal(np.stack([data["x"], data["y"], data["z"]], axis=1), points.astype(np.float32))
    np.testing.assert_array_equal(np.stack([data["vx"], data["vy"], data["vz"]], axis=1), arrays["velocity"])
    np.testing.assert_array_equal(data["vorticity_y"], arrays["vorticity"][:, 1])
    np.testing.assert_array_equal(data["density"], arrays["density"])
    np.testing.assert_array_equal(data["id"], arrays["id"])
    m = meshio.read(str(path))
    np.testing.assert_array_equal(m.points, points.astype(np.float32))
    np.testing.assert_array_equal(m.point_data["pressure"], arrays["pressure"])
    np.testing.assert_array_equal(m.point_data["vz"], arrays["velocity"][:, 2])


def test_3d_frames_carry_the_plugin_field(tmp_path):
    out = tmp_path / "t3.usdc"
    assert run(TINY_3D, out, "--format", "usd,vtp") == 0
    r = read_frames(out)
    assert r["frames"] == 3 and not list(frames_dir(out).glob("*.ply"))
    t, points, arrays = usd_arrays(out, 1)
    d = read_vtp(frame_file(frames_dir(out), "t3", t, "vtp"))
    assert len(points) == 64 and np.ptp(d["points"][:, 2]) > 0.1  # a real 3D block
    assert set(d["point_data"]) == set(ALL_2D) | {"angularVelocity", "id"}
    for name, values in arrays.items():
        np.testing.assert_array_equal(d["point_data"][name], values, err_msg=name)


def test_scene_key_and_flag(tmp_path):
    out = tmp_path / "a.usdc"
    assert run(TINY_2D, out, scene_text='[output]\nformats = ["usd", "vtp"]') == 0
    assert len(list(frames_dir(out).glob("a.*.vtp"))) == 3
    out = tmp_path / "b.usdc"
    assert run(TINY_2D, out, "--format", "usd", scene_text='[output]\nformats = ["usd", "vtp"]') == 0  # the flag wins
    assert not frames_dir(out).exists() and out.exists()


def test_primvars_selection(tmp_path):
    out = tmp_path / "s.usdc"
    assert run(TINY_2D, out, "--format", "usd,vtp,ply", scene_text='[output]\nprimvars = ["density", "vorticity"]') == 0
    stage = Usd.Stage.Open(str(out))
    fluid = stage.GetPrimAtPath("/World/Fluid")
    names = {a.GetName() for a in fluid.GetAttributes() if a.GetName().startswith("primvars:") and a.HasAuthoredValue()}
    assert names - {"primvars:displayColor", "primvars:displayOpacity"} == {"primvars:density", "primvars:vorticity"}
    assert not fluid.GetAttribute("velocities").GetTimeSamples()  # velocity not selected: not authored
    assert len(fluid.GetAttribute("points").GetTimeSamples()) == 3
    d = read_vtp(frame_file(frames_dir(out), "s", 2, "vtp"))
    assert list(d["point_data"]) == ["density", "vorticity", "id"]
    _, _, props, _ = ply_header_and_data(frame_file(frames_dir(out), "s", 2, "ply"))
    assert [n for _, n in props] == ["x", "y", "z", "density", "vorticity_x", "vorticity_y", "vorticity_z", "id"]
    out = tmp_path / "none.usdc"
    assert run(TINY_2D, out, "--format", "usd,vtp", scene_text="[output]\nprimvars = []") == 0
    assert list(read_vtp(frame_file(frames_dir(out), "none", 1, "vtp"))["point_data"]) == ["id"]


def test_half_precision_types_and_values(tmp_path):
    full, half = tmp_path / "f.usdc", tmp_path / "h.usdc"
    assert run(TINY_3D, full, "--format", "usd,vtp,ply") == 0
    assert run(TINY_3D, half, "--format", "usd,vtp,ply", scene_text='[output]\nprecision = "half"') == 0
    stages = [Usd.Stage.Open(str(p)) for p in (full, half)]
    fluid_f, fluid_h = (st.GetPrimAtPath("/World/Fluid") for st in stages)
    types = {n: str(fluid_h.GetAttribute(n).GetTypeName()) for n in
             ("primvars:density", "primvars:vorticityMagnitude", "primvars:vorticity", "primvars:angularVelocity", "points", "velocities")}
    assert types == {"primvars:density": "half[]", "primvars:vorticityMagnitude": "half[]", "primvars:vorticity": "half3[]",
                     "primvars:angularVelocity": "half3[]", "points": "point3f[]", "velocities": "vector3f[]"}
    assert str(fluid_f.GetAttribute("primvars:density").GetTypeName()) == "float[]"
    for name in ("primvars:density", "primvars:pressure", "primvars:vorticity", "primvars:angularVelocity"):
        for t in (0, 1, 2):
            a = np.asarray(fluid_f.GetAttribute(name).Get(t), dtype=np.float64)
            h = np.asarray(fluid_h.GetAttribute(name).Get(t), dtype=np.float64)
            assert np.asarray(fluid_h.GetAttribute(name).Get(t)).dtype == np.float16
            # within half precision: 2^-11 relative (round to nearest), and exactly float16(a)
            np.testing.assert_allclose(h, a, rtol=2.0 ** -11, atol=6.1e-5 * 2.0 ** -10, err_msg=name)
            np.testing.assert_array_equal(h, a.astype(np.float16).astype(np.float64), err_msg=name)
    np.testing.assert_array_equal(np.asarray(fluid_h.GetAttribute("points").Get(2)), np.asarray(fluid_f.GetAttribute("points").Get(2)))
    vf, vh = (read_vtp(frame_file(frames_dir(p), p.stem, 2, "vtp")) for p in (full, half))
    np.testing.assert_array_equal(vh["point_data"]["density"], vf["point_data"]["density"].astype(np.float16).astype(np.float32))
    assert not np.array_equal(vh["point_data"]["density"], vf["point_data"]["density"])  # it was rounded
    _, _, _, pf = ply_header_and_data(frame_file(frames_dir(full), "f", 2, "ply"))
    _, _, _, ph = ply_header_and_data(frame_file(frames_dir(half), "h", 2, "ply"))
    assert ph.dtype == pf.dtype  # PLY stays float32
    np.testing.assert_array_equal(ph["density"], pf["density"].astype(np.float16).astype(np.float32))


def test_frames_folder_is_reserved_like_the_usd(tmp_path, capsys):
    taken = tmp_path / "r.frames"
    taken.mkdir()
    (taken / "r.0000.vtp").write_text("someone else's")
    out = tmp_path / "r.usdc"
    assert main(["run", str(TINY_2D), "-o", str(out), "--format", "usd,vtp"]) == 0
    err = capsys.readouterr().err
    assert f"{taken} exists" in err and "r.1.usdc" in err
    assert (taken / "r.0000.vtp").read_text() == "someone else's" and not out.exists()
    assert len(list((tmp_path / "r.1.frames").glob("r.1.*.vtp"))) == 3
    # --overwrite replaces the run's frames (a longer run's extra frames go too), keeps other files
    (taken / "r.0099.vtp").write_text("old frame")
    (taken / "notes.txt").write_text("mine")
    assert run(TINY_2D, out, "--format", "usd,vtp", "--overwrite") == 0
    assert sorted(p.name for p in taken.iterdir()) == ["notes.txt", "r.0000.vtp", "r.0001.vtp", "r.0002.vtp"]
    assert len(read_vtp(taken / "r.0000.vtp")["points"]) == 25


def test_a_failed_frame_write_leaves_only_whole_files(tmp_path, monkeypatch, capsys):
    pytest.importorskip("meshio")
    calls = []

    def failing_ply(path, points, arrays):
        calls.append(Path(path))
        if len(calls) == 2:
            Path(path).write_bytes(b"ply\nhalf a file")
            raise OSError(28, "No space left on device", str(path))
        real_ply(path, points, arrays)

    real_ply = frame_io.write_ply
    monkeypatch.setattr(frame_io, "write_ply", failing_ply)
    out = tmp_path / "x.usdc"
    assert run(TINY_2D, out, "--format", "usd,vtp,ply") == 2
    assert "No space left" in capsys.readouterr().err
    assert all(p.name.startswith(frame_io.PRIVATE_PREFIX) and p.parent == frames_dir(out) for p in calls)
    names = sorted(p.name for p in frames_dir(out).iterdir())
    assert names == ["x.0000.ply", "x.0000.vtp", "x.0001.vtp"]  # frame 1's ply failed: no partial or private file
    assert read_frames(out)["frames"] == 1  # the USD holds the frames whose files are whole
    assert len(read_vtp(frames_dir(out) / "x.0001.vtp")["points"]) == 25


def test_ply_without_meshio_is_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "meshio", None)  # import meshio -> ImportError
    assert run(TINY_2D, tmp_path / "p.usdc", "--format", "usd,ply") == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines == ['warpsph: error: --format: ply: needs meshio; pip install "warpsph[formats]"']
    assert os.listdir(tmp_path) == []


def test_device_auto_resolution():
    assert resolve_device("auto", []) == "cpu"
    assert resolve_device("auto", ["cuda:0", "cuda:1"]) == "cuda:0"
    assert resolve_device("cpu", ["cuda:0"]) == "cpu"
    assert resolve_device("cuda:1", []) == "cuda:1"  # explicit names pass through (Warp checks them)


def test_run_and_preview_say_the_device(tmp_path, capsys):
    import warp as wp

    expected = "cuda:0" if wp.get_cuda_device_count() else "cpu"
    out = tmp_path / "d.usdc"
    assert main(["run", str(TINY_2D), "-o", str(out)]) == 0
    assert f"on {expected}," in _out_and_err(capsys)
    assert main(["preview", str(out), "-o", str(tmp_path / "d.png"), "--width", "32", "--height", "24"]) == 0
    assert f"on {expected};" in _out_and_err(capsys)
    assert main(["preview", str(out), "-o", str(tmp_path / "q.png"), "-q", "--width", "32", "--height", "24"]) == 0
    assert _out_and_err(capsys) == ""
    assert main(["preview", str(out), "-o", str(tmp_path / "e.png"), "--device", "gpu7"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("warpsph: error: --device: cannot use device 'gpu7'")
    assert not (tmp_path / "e.png").exists()


def _out_and_err(capsys):
    captured = capsys.readouterr()
    return captured.out + captured.err


def test_half_overflow_warns_once_and_writes_inf(tmp_path):
    from warpsph.io.usd import UsdWriter

    w = UsdWriter(tmp_path / "o.usda", fps=10, dimension=3, particle_radius=0.01, precision="half")
    pos = np.zeros((3, 3))
    with pytest.warns(UserWarning, match=r"'pressure' beyond \+-65504 .* frame 0"):
        w.write_frame(0, positions=pos, velocities=pos, ids=np.arange(3), primvars={"pressure": np.array([1.0, 7e4, 2e3])})
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # said once per primvar
        w.write_frame(1, positions=pos, velocities=pos, ids=np.arange(3), primvars={"pressure": np.array([1.0, 8e4, 2e3])})
    w.close()
    stage = Usd.Stage.Open(str(tmp_path / "o.usda"))
    p = np.asarray(stage.GetPrimAtPath("/World/Fluid").GetAttribute("primvars:pressure").Get(1), dtype=np.float64)
    assert p[0] == 1.0 and np.isinf(p[1]) and p[2] == 2000.0


def test_python_api_writes_the_scene_formats(tmp_path):
    import warpsph

    scene = warpsph.load_scene(TINY_2D, overrides=['output.formats=["usd", "vtp"]', 'output.primvars=["pressure"]'])
    summary = warpsph.Simulation(scene, device="auto").run(output=tmp_path / "api.usdc")
    assert summary.frames == 3 and summary.frame_files == 3 and summary.frames_dir == str(tmp_path / "api.frames")
    d = read_vtp(tmp_path / "api.frames" / "api.0002.vtp")
    assert list(d["point_data"]) == ["pressure", "id"]
    np.testing.assert_array_equal(d["point_data"]["pressure"], usd_arrays(tmp_path / "api.usdc", 2)[2]["pressure"])
