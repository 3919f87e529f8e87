"""`warpsph run --surface` (and output.surface.during_run): the surface layer written frame by frame
during the run, crash-safe like the particle file (signals, SIGKILL, a full disk, a blow-up), its
refusals before the run starts and its reserved name. A tiny 3D scene (125 particles, tests/data)."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pxr import Sdf, Usd, UsdGeom

from warpsph.cli import main
from warpsph.io import usd_publish
from warpsph.io.surface import SurfaceError, open_particles, reconstruct

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(__file__).parent / "data"
TINY3D = (DATA / "tiny_3d_tank.toml").read_text()
TINY2D = (DATA / "tiny_2d.toml").read_text()


cli = main  # main(argv) returns the exit status, argparse's usage errors (2) and --help (0) included


@pytest.fixture
def tiny(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "tiny.toml").write_text(TINY3D)
    return tmp_path


def surface_frames(path):
    """{frame: sorted vertices (M, 3)} of the surface mesh of a surface layer."""
    stage = Usd.Stage.Open(str(path))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/FluidSurface"))
    out = {}
    for t in mesh.GetPointsAttr().GetTimeSamples():
        v = np.array(mesh.GetPointsAttr().Get(t), dtype=np.float32).reshape(-1, 3)
        counts = np.array(mesh.GetFaceVertexCountsAttr().Get(t))
        assert len(v) > 100 and np.all(counts == 3) and len(mesh.GetFaceVertexIndicesAttr().Get(t)) == 3 * len(counts)
        out[int(t)] = v[np.lexsort(v.T)]
    return out


def assert_matches_particles(surface, particles, *, every_frame=True):
    """Each surface frame is the reconstruction (defaults) of the particle file's frame of that number;
    with every_frame the surface has every particle frame (else a leading subset, at least 3)."""
    got = surface_frames(surface)
    pf = open_particles(particles)
    times = [int(t) for t in pf.times]
    if every_frame:
        assert sorted(got) == times
    else:
        assert len(got) >= 3 and sorted(got) == times[: len(got)], (sorted(got), times)
    for t, v in got.items():
        pos, vel = pf.frame(t)
        m = reconstruct(pos, vel, pf.radius)
        want = m.vertices[np.lexsort(m.vertices.T)]
        assert want.shape == v.shape and np.allclose(want, v, atol=1e-6), t


def test_run_surface_writes_a_surface_layer_with_every_frame(tiny, capsys):
    """--surface: run.surface.usdc sublayers run.usdc (relative), holds the surface of every particle
    frame (the same mesh `warpsph surface` makes of that frame), merged into one file (no clips folder);
    one progress bar; the summary gives the surface time per frame."""
    assert cli(["run", "tiny.toml", "-o", "run.usdc", "--surface"]) == 0
    out, err = capsys.readouterr()
    assert "0.100/0.100 s" in err and "frame" not in err  # the one progress bar, in simulated seconds
    line = next(x for x in out.splitlines() if x.startswith("warpsph: surface: "))
    assert line.startswith("warpsph: surface: 5 frames to run.surface.usdc (") and line.endswith(" s per frame, sublayers run.usdc)")
    assert float(line.split("(")[1].split()[0]) > 0
    assert sorted(os.listdir(tiny)) == ["run.diagnostics.csv", "run.surface.usdc", "run.usdc", "tiny.toml"]
    layer = Sdf.Layer.FindOrOpen(str(tiny / "run.surface.usdc"))
    assert list(layer.subLayerPaths) == ["run.usdc"] and layer.customLayerData["warpsph:particles"] == "run.usdc"
    assert layer.customLayerData["warpsph:particleRadius"] == 0.01
    stage = Usd.Stage.Open(str(tiny / "run.surface.usdc"))
    assert stage.GetPrimAtPath("/World/Fluid") and stage.GetPrimAtPath("/World/Walls/Tank")
    assert stage.GetEndTimeCode() == 4 and stage.GetTimeCodesPerSecond() == 40
    assert_matches_particles(tiny / "run.surface.usdc", tiny / "run.usdc")


def test_scene_key_during_run_writes_the_surface_and_api(tiny, capsys):
    """output.surface.during_run = true does what --surface does; Simulation.run(surface=path) too."""
    assert cli(["run", "tiny.toml", "-q", "-o", "a.usdc", "--set", "output.surface.during_run=true"]) == 0
    assert_matches_particles(tiny / "a.surface.usdc", tiny / "a.usdc")

    from warpsph.scene import load_scene
    from warpsph.simulation import Simulation

    sim = Simulation(load_scene(tiny / "tiny.toml", overrides=["simulation.end_time=0.05"]), device="cpu")
    summary = sim.run(output=tiny / "b.usdc", surface=tiny / "mesh.usdc")
    assert summary.surface == str(tiny / "mesh.usdc") and summary.surface_frames == summary.frames == 3
    assert summary.surface_seconds_per_frame > 0
    assert list(Sdf.Layer.FindOrOpen(str(tiny / "mesh.usdc")).subLayerPaths) == ["b.usdc"]
    assert_matches_particles(tiny / "mesh.usdc", tiny / "b.usdc")
    (tiny / "c.surface.usdc").write_text("mine")  # surface=True never replaces a file at the derived name
    sim = Simulation(load_scene(tiny / "tiny.toml", overrides=["simulation.end_time=0.05"]), device="cpu")
    with pytest.raises(SurfaceError, match="c.surface.usdc: --surface: exists"):
        sim.run(output=tiny / "c.usdc", surface=True)
    assert (tiny / "c.surface.usdc").read_text() == "mine" and not (tiny / "c.usdc").exists()


def test_2d_scene_is_refused_before_the_run(tiny, capsys):
    (tiny / "tiny.toml").write_text(TINY2D)
    assert cli(["run", "tiny.toml", "-q", "-o", "run.usdc", "--surface"]) == 2
    assert capsys.readouterr().err.splitlines() == ["warpsph: error: tiny.toml: --surface: surface meshes need a 3D scene"]
    assert sorted(os.listdir(tiny)) == ["tiny.toml"]


def test_without_pysplashsurf_one_line_naming_the_extra(tiny, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "pysplashsurf", None)  # import pysplashsurf raises ImportError
    assert cli(["run", "tiny.toml", "-q", "-o", "run.usdc", "--set", "output.surface.during_run=true"]) == 2
    assert capsys.readouterr().err.splitlines() == [
        "warpsph: error: tiny.toml: surface: needs pysplashsurf: pip install 'warpsph[surface]'"]
    assert sorted(os.listdir(tiny)) == ["tiny.toml"]


def test_an_existing_surface_file_is_never_replaced(tiny, capsys):
    """run.surface.usdc exists (a user's file): the run takes run.1.* for all three and says so."""
    (tiny / "run.surface.usdc").write_text("mine")
    assert cli(["run", "tiny.toml", "-q", "-o", "run.usdc", "--surface"]) == 0
    assert (tiny / "run.surface.usdc").read_text() == "mine" and not (tiny / "run.usdc").exists()
    assert capsys.readouterr().err.splitlines() == [
        "warpsph: run.surface.usdc exists; writing run.1.usdc and run.1.diagnostics.csv and run.1.surface.usdc "
        "instead (--overwrite replaces it)"]
    assert list(Sdf.Layer.FindOrOpen(str(tiny / "run.1.surface.usdc")).subLayerPaths) == ["run.1.usdc"]
    assert_matches_particles(tiny / "run.1.surface.usdc", tiny / "run.1.usdc")


def start(tmp_path):
    (tmp_path / "tiny.toml").write_text(TINY3D)
    return subprocess.Popen([sys.executable, "-m", "warpsph", "run", "tiny.toml", "-o", "run.usdc", "-q", "--surface",
                             "--end-time", "100", "--fps", "200"], cwd=tmp_path, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})


def wait_for_rows(proc, csv_path, n):
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        if csv_path.exists() and len(csv_path.read_text().splitlines()) >= n + 1:
            return
        time.sleep(0.05)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=lambda s: signal.Signals(s).name)
def test_signal_mid_run_keeps_every_surface_frame(signum, tmp_path):
    """A signal after a few frames: exit 128 + signum, one line naming both files; the surface layer has
    exactly the particle file's frames, each the surface of that frame; no private files."""
    proc = start(tmp_path)
    wait_for_rows(proc, tmp_path / "run.diagnostics.csv", 4)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 128 + signum, err
    frames = len(open_particles(tmp_path / "run.usdc").times)
    assert err.splitlines() == [f"warpsph: interrupted by {signal.Signals(signum).name}: wrote {frames} frames to run.usdc "
                                f"and diagnostics to run.diagnostics.csv, {frames} surface frames to run.surface.usdc"], err
    assert sorted(os.listdir(tmp_path)) == ["run.diagnostics.csv", "run.surface.usdc", "run.usdc", "tiny.toml"]
    assert_matches_particles(tmp_path / "run.surface.usdc", tmp_path / "run.usdc")


def test_sigkill_mid_run_leaves_a_readable_surface_layer(tmp_path, monkeypatch, capsys):
    """SIGKILL (no handler runs): run.surface.usdc is the main layer reading its frames from
    run.surface.usdc.clips/; every surface frame in it is the surface of the particle frame of that number,
    and the next run of that name leaves the killed run's files alone (it takes run.1.*)."""
    proc = start(tmp_path)
    wait_for_rows(proc, tmp_path / "run.diagnostics.csv", 4)
    proc.kill()
    proc.communicate(timeout=60)
    assert (tmp_path / "run.surface.usdc.clips").is_dir()
    assert_matches_particles(tmp_path / "run.surface.usdc", tmp_path / "run.usdc", every_frame=False)
    before = sorted(surface_frames(tmp_path / "run.surface.usdc"))
    monkeypatch.chdir(tmp_path)
    assert cli(["run", "tiny.toml", "-q", "-o", "run.usdc", "--surface"]) == 0
    assert sorted(surface_frames(tmp_path / "run.surface.usdc")) == before
    assert_matches_particles(tmp_path / "run.1.surface.usdc", tmp_path / "run.1.usdc")


def test_disk_filling_mid_run_keeps_the_surface_frames(tmp_path, monkeypatch, capsys):
    """The disk fills after a few saves: exit 2, one line; both files open and every surface frame is
    the surface of the particle frame of that number."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "tiny.toml").write_text(TINY3D)
    saves = []
    monkeypatch.setattr(usd_publish, "_free_bytes", lambda folder: saves.append(1) or (1e12 if len(saves) <= 14 else 1000.0))
    assert cli(["run", "tiny.toml", "-q", "-o", "run.usdc", "--surface", "--end-time", "1"]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and "no space left on device" in lines[0], lines
    assert_matches_particles(tmp_path / "run.surface.usdc", tmp_path / "run.usdc", every_frame=False)


def test_blow_up_keeps_the_surface_frames(tiny, capsys):
    """A run that blows up (here: the abort threshold set below the first step's density error) ends with
    its error line; the surface layer holds the surface of every frame written."""
    assert cli(["run", "tiny.toml", "-q", "-o", "run.usdc", "--surface", "--set",
                "simulation.max_density_error_abort=0.0001"]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and "max_density_error_abort" in lines[0], lines
    assert_matches_particles(tiny / "run.surface.usdc", tiny / "run.usdc")
    assert sorted(os.listdir(tiny)) == ["run.diagnostics.csv", "run.surface.usdc", "run.usdc", "tiny.toml"]


def test_wedge_reserves_the_surface_layer_of_variants_that_write_one(tiny, capsys):
    """A wedge whose scene sets output.surface.during_run reserves each variant's surface layer with its
    other files, so a user's file at that name moves the variant to the next free name."""
    from warpsph import wedge as wedges

    (tiny / "tiny.0.surface.usdc").write_text("mine")
    plan = wedges.plan_wedge(tiny / "tiny.toml", ["fluid.viscosity=0.001,0.002"], ["output.surface.during_run=true"],
                             output_dir=tiny)
    wedges.reserve_wedge(plan)
    try:
        assert [v.outputs.surface for v in plan.variants] == [tiny / "tiny.0.1.surface.usdc", tiny / "tiny.1.surface.usdc"]
        assert [v.outputs.usd for v in plan.variants] == [tiny / "tiny.0.1.usdc", tiny / "tiny.1.usdc"]
        assert all(v.outputs.surface.stat().st_size == 0 for v in plan.variants)
    finally:
        wedges.release(plan)
    assert (tiny / "tiny.0.surface.usdc").read_text() == "mine"
    assert not (tiny / "tiny.1.surface.usdc").exists()
