"""`warpsph wedge` (warpsph/wedge.py): the product of --vary values run in local worker processes or on a
Dask cluster. Each variant's files equal `warpsph run` with the same overrides on one thread, bit for
bit; wedge.csv has one row per variant; a failing variant is reported while the others finish; bad
--vary input is one line, exit 2 and nothing written; Ctrl-C keeps what was written and exits 130.
Tiny 2D tank (50 fluid particles, 0.1 s, 3 frames) so the file stays well under a minute on 2 cores.
"""
import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from warpsph.cli import main
from warpsph.io.usd import read_frames
from warpsph.wedge import default_workers, split_values

ROOT = Path(__file__).resolve().parents[1]
SCENE = str(ROOT / "scenes" / "hydrostatic_2d.toml")
TINY = ["--set", "simulation.particle_radius=0.05", "--end-time", "0.1"]


cli = main  # main(argv) returns the exit status, argparse's usage errors (2) and --help (0) included


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def single_run(tmp_path, monkeypatch, name, sets):
    """`warpsph run` of the tiny tank with these --set items, on one thread: the USD path."""
    monkeypatch.setenv("WARPSPH_CPU_THREADS", "1")
    out = tmp_path / "single" / f"{name}.usdc"
    argv = ["run", SCENE, *TINY, "-q", "-o", str(out)]
    for s in sets:
        argv += ["--set", s]
    assert cli(argv) == 0
    return out


def assert_same_files(a: Path, b: Path):
    """Two runs' USD frames (positions, velocities, ids, primvars) and diagnostics CSVs equal bit for bit."""
    fa, fb = read_frames(a), read_frames(b)
    assert fa["frames"] == fb["frames"] > 1
    for key in ("positions", "velocities", "ids"):
        for x, y in zip(fa[key], fb[key]):
            assert np.array_equal(x, y), key
    assert fa["primvars"].keys() == fb["primvars"].keys()
    for name in fa["primvars"]:
        for x, y in zip(fa["primvars"][name], fb["primvars"][name]):
            assert (x is None and y is None) or np.array_equal(x, y), name
    assert a.with_suffix(".diagnostics.csv").read_bytes() == b.with_suffix(".diagnostics.csv").read_bytes()


def test_local_wedge_equals_single_runs(tmp_path, monkeypatch, capsys):
    out = tmp_path / "wedge"
    status = cli(["wedge", SCENE, *TINY, "--vary", "fluid.viscosity=0.01,0.02,0.05", "--output-dir", str(out), "--workers", "2"])
    assert status == 0
    table = capsys.readouterr().out
    assert "fluid.viscosity" in table and table.count(" done ") == 3
    table_rows = rows(out / "wedge.csv")
    assert [r["index"] for r in table_rows] == ["0", "1", "2"]
    assert [r["fluid.viscosity"] for r in table_rows] == ["0.01", "0.02", "0.05"]
    assert {r["status"] for r in table_rows} == {"done"}
    for r in table_rows:
        assert int(r["steps"]) > 0 and int(r["frames"]) == 3 and float(r["simulated_time"]) == pytest.approx(0.1)
        assert float(r["kinetic_energy"]) > 0 and float(r["enstrophy"]) > 0 and 0 < float(r["max_density_error"]) < 0.1
    energies = [float(r["kinetic_energy"]) for r in table_rows]
    assert energies[0] > energies[1] > energies[2]  # more viscous: less kinetic energy after the drop
    for i, nu in enumerate(("0.01", "0.02", "0.05")):
        usd = out / table_rows[i]["output"]
        assert usd == out / f"hydrostatic_2d.{i}.usdc"
        assert_same_files(usd, single_run(tmp_path, monkeypatch, f"nu{nu}", [f"fluid.viscosity={nu}"]))
        assert rows(out / table_rows[i]["diagnostics"])[-1]["kinetic_energy"] == table_rows[i]["kinetic_energy"]


def test_failing_variant_is_reported_and_the_others_finish(tmp_path, capsys):
    out = tmp_path / "wedge"
    out.mkdir()
    mine = out / "hydrostatic_2d.0.usdc"
    mine.write_text("a user's file")  # never replaced: variant 0 takes the next free name
    status = cli(["wedge", SCENE, *TINY, "-q", "--vary", "simulation.max_density_error_abort=0.001,0.2",
                  "--output-dir", str(out), "--workers", "2"])
    assert status == 1  # a variant failed
    assert mine.read_text() == "a user's file"
    err = capsys.readouterr().err
    assert "variant 0 failed: simulation stopped" in err and "1 done, 1 failed" in err
    failed, done = rows(out / "wedge.csv")
    assert failed["status"] == "failed" and "max_density_error_abort" in failed["reason"] and "\n" not in failed["reason"]
    assert 0 < int(failed["steps"]) < int(done["steps"])
    assert failed["output"] == "hydrostatic_2d.0.1.usdc"  # its frames before the blow-up are kept
    assert read_frames(out / failed["output"])["frames"] >= 1
    assert done["status"] == "done" and done["reason"] == "" and read_frames(out / done["output"])["frames"] == 3


def test_dask_local_cluster(tmp_path, monkeypatch):
    distributed = pytest.importorskip("distributed", reason="dask.distributed is not installed (pip install -e \".[cluster]\")")
    monkeypatch.setenv("WARPSPH_CPU_THREADS", "1")  # the in-process worker sets it; restored after the test
    out = tmp_path / "wedge"
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        status = cli(["wedge", SCENE, *TINY, "-q", "--vary", "fluid.viscosity=0.01,0.05", "--output-dir", str(out),
                      "--scheduler", cluster.scheduler_address])
    assert status == 0
    table_rows = rows(out / "wedge.csv")
    assert [(r["fluid.viscosity"], r["status"]) for r in table_rows] == [("0.01", "done"), ("0.05", "done")]
    assert_same_files(out / "hydrostatic_2d.1.usdc", single_run(tmp_path, monkeypatch, "nu0.05", ["fluid.viscosity=0.05"]))


def test_unreachable_scheduler_is_one_line(tmp_path, monkeypatch, capsys):
    pytest.importorskip("distributed", reason="dask.distributed is not installed")
    import warpsph.wedge.running

    monkeypatch.setattr(warpsph.wedge.running, "CONNECT_TIMEOUT_S", 1.0)
    out = tmp_path / "wedge"
    status = cli(["wedge", SCENE, *TINY, "--vary", "fluid.viscosity=0.01,0.05", "--output-dir", str(out),
                  "--scheduler", "tcp://127.0.0.1:9"])
    err = capsys.readouterr().err
    assert status == 2 and err.startswith("warpsph: error: --scheduler: cannot connect") and err.count("\n") == 1
    assert not out.exists()


BAD_VARY = {
    # name: (--vary items, words the one line must contain)
    "unknown_key": (["fluid.bogus=1,2"], ["fluid.bogus", "unknown key"]),
    "wrong_type": (["fluid.viscosity=0.01,abc"], ["fluid.viscosity", "expected a number", "variant 1"]),
    "empty_list": (["fluid.viscosity="], ["fluid.viscosity", "empty"]),
    "empty_value": (["fluid.viscosity=0.1,,0.2"], ["fluid.viscosity", "empty value"]),
    "out_of_range": (["fluid.viscosity=0.01", "simulation.cfl=0.4,-1"], ["simulation.cfl", "variant 1"]),
    "no_equals": (["fluid.viscosity"], ["--vary", "KEY=V1,V2"]),
    "twice": (["fluid.viscosity=0.1", "fluid.viscosity=0.2"], ["fluid.viscosity", "twice"]),
    "also_set": (["simulation.particle_radius=0.05,0.04"], ["simulation.particle_radius", "--set"]),
    "too_fine": (["simulation.particle_radius=0.05,1e-6"], ["simulation.particle_radius", "variant 1"]),
    "none": ([], ["--vary", "at least one"]),
}


@pytest.mark.parametrize("name", sorted(BAD_VARY))
def test_bad_vary_is_one_line_and_writes_nothing(tmp_path, monkeypatch, capsys, name):
    items, words = BAD_VARY[name]
    monkeypatch.chdir(tmp_path)
    sets = [] if name in ("too_fine",) else ["--set", "simulation.particle_radius=0.05"]
    argv = ["wedge", SCENE, *sets, "--end-time", "0.1", "--output-dir", "out"]
    for item in items:
        argv += ["--vary", item]
    assert cli(argv) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.startswith("warpsph: error: ") and captured.err.count("\n") == 1, captured.err
    for w in words:
        assert w in captured.err, (w, captured.err)
    assert list(tmp_path.iterdir()) == []


def test_split_values_keeps_arrays_and_strings():
    assert split_values("0.01, 0.05,0.1") == ["0.01", "0.05", "0.1"]
    assert split_values('[0, 1],[1, 0], "a,b", \'c,d\', {x = 1, y = 2}') == ["[0, 1]", "[1, 0]", '"a,b"', "'c,d'", "{x = 1, y = 2}"]


def test_default_workers_never_exceeds_variants_or_memory(monkeypatch):
    from types import SimpleNamespace

    import warpsph.model

    small = [SimpleNamespace(memory=1e6)] * 3
    assert 1 <= default_workers(small) <= 3
    monkeypatch.setattr(warpsph.model, "available_memory", lambda device="cpu": 2.5e9)
    assert default_workers([SimpleNamespace(memory=1.4e9)] * 8) == 1  # 0.8 x 2.5 GB holds one (1.4 + 0.6 GB)


def test_ctrl_c_keeps_finished_frames_and_exits_130(tmp_path):
    out = tmp_path / "wedge"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "warpsph", "wedge", SCENE, "--set", "simulation.particle_radius=0.05",
                             "--end-time", "100", "-q", "--workers", "1", "--vary", "fluid.viscosity=0.01,0.02",
                             "--output-dir", str(out)], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)
    diag = out / "hydrostatic_2d.0.diagnostics.csv"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        if diag.exists() and diag.read_text().count("\n") >= 3:  # header and two frames
            break
        time.sleep(0.2)
    assert proc.poll() is None, proc.communicate()
    os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C: to the whole process group
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr.decode()
    first, second = rows(out / "wedge.csv")
    assert first["status"] == "interrupted" and int(first["frames"]) >= 2
    assert read_frames(out / "hydrostatic_2d.0.usdc")["frames"] == int(first["frames"])
    assert second["status"] == "interrupted" and second["reason"].startswith("not started") and second["output"] == ""
    assert sorted(p.name for p in out.iterdir()) == ["hydrostatic_2d.0.diagnostics.csv", "hydrostatic_2d.0.usdc", "wedge.csv"]


def test_contact_sheet_tiles_the_last_frames_in_variant_order(tmp_path, capsys):
    """--contact-sheet: one tile (320 x 240) per variant, left to right, each the variant's last frame as
    `warpsph preview` renders it (many colours); a variant whose file holds no frame is a plain grey tile."""
    from types import SimpleNamespace

    from warpsph.io.preview import read_png
    from warpsph.wedge.contact import contact_sheet

    out = tmp_path / "wedge"
    sheet = tmp_path / "sheet.png"
    status = cli(["wedge", SCENE, *TINY, "-q", "--vary", "fluid.viscosity=0.01,0.05", "--output-dir", str(out),
                  "--workers", "2", "--contact-sheet", str(sheet)])
    assert status == 0
    image = read_png(sheet)
    assert image.shape == (240, 2 * 320 + 4, 3)
    for tile in (image[:, :320], image[:, 324:]):
        assert len(np.unique(tile.reshape(-1, 3), axis=0)) > 20
    assert "contact sheet of 2 of 2 variants" in capsys.readouterr().err
    missing = SimpleNamespace(variants=[SimpleNamespace(index=0, outputs=SimpleNamespace(usd=tmp_path / "none.usdc"))])
    assert contact_sheet(missing, {}, tmp_path / "grey.png") == 0
    assert np.all(read_png(tmp_path / "grey.png") == 160)


def test_contact_sheet_path_is_checked_before_anything_runs(tmp_path, capsys):
    out = tmp_path / "wedge"
    assert cli(["wedge", SCENE, *TINY, "-q", "--vary", "fluid.viscosity=0.01,0.02", "--output-dir", str(out),
                "--contact-sheet", str(tmp_path / "sheet.jpg")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "--contact-sheet" in err[0]
    assert not out.exists() or not any(out.iterdir())
