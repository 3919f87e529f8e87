"""The `warpsph` command line (warpsph.cli): malformed input fails cleanly, a good run writes what it says.

Every error a user can cause exits with status 2 and prints exactly one line on stderr,
`warpsph: error: ...`, naming the file, key or flag at fault, with no traceback and without creating
any output file. Runs happen inside pytest's tmp_path (cwd and --output), so nothing leaks elsewhere.
"""
import csv
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from warpsph.cli import main
from warpsph.io.usd import read_frames

ROOT = Path(__file__).resolve().parents[1]

GOOD = (Path(__file__).parent / "data" / "tiny_2d.toml").read_text()  # the shared tiny scene

# the one native (C) warning Warp prints on machines without a CUDA driver; not warpsph's output
NATIVE_WARNING = "Warp CUDA warning: Could not find or load the NVIDIA CUDA driver"


cli = main  # main(argv) returns the exit status, argparse's usage errors (2) and --help (0) included


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


def edit(text, old, new):
    assert old in text, old
    return text.replace(old, new, 1)


BAD_SCENES = {
    # name: (scene text, words the message must contain)
    "syntax": ("[simulation\ndimension = 2\n", ["invalid TOML"]),
    "unknown_key": (edit(GOOD, "fps = 20", "fps = 20\nbogus = 1"), ["simulation.bogus", "unknown key"]),
    "wrong_type": (edit(GOOD, "dimension = 2", 'dimension = "two"'), ["simulation.dimension"]),
    "negative_radius": (edit(GOOD, "particle_radius = 0.02", "particle_radius = -0.02"), ["simulation.particle_radius", "> 0"]),
    "empty_block": (edit(GOOD, "max = [0.2, 0.2]", "max = [0.01, 0.2]"), ["fluid_blocks[0]", "empty"]),
    "overlap_wall": (edit(GOOD, "max = [0.2, 0.2]", "max = [0.6, 0.2]"), ["fluid_blocks[0]", "Tank"]),
    "unknown_solver": (GOOD + '\n[solver]\nname = "sph9000"\n', ["solver.name", "sph9000"]),
    "missing_fluid": (GOOD.replace("[fluid]\nviscosity = 0.001\n", ""), ["fluid", "missing"]),
}

BAD_ARGS = {
    # name: (extra argv after `run good.toml`, words the message must contain)
    "set_without_equals": (["--set", "nokeyvalue"], ["--set", "nokeyvalue"]),
    "set_bad_value": (["--set", "simulation.particle_radius=abc"], ["simulation.particle_radius", "abc"]),
    "set_unknown_key": (["--set", "simulation.radius=0.01"], ["simulation.radius"]),
    "device_cuda99": (["--device", "cuda:99"], ["--device", "cuda:99"]),
    "device_gpu": (["--device", "gpu"], ["--device", "gpu"]),
    "fps_zero": (["--fps", "0"], ["--fps"]),
    "fps_text": (["--fps", "abc"], ["--fps", "abc"]),
    "end_time_negative": (["--end-time", "-1"], ["--end-time"]),
    "output_suffix": (["--output", "out.txt"], ["--output", "out.txt"]),
}


def check_one_line_error(capsys, status, words, before, tmp_path):
    err_lines = [l for l in capsys.readouterr().err.splitlines() if l.strip() and not l.startswith(NATIVE_WARNING)]
    assert status == 2
    assert len(err_lines) == 1, err_lines
    line = err_lines[0]
    assert line.startswith("warpsph: error: ")
    assert "Traceback" not in line
    for w in words:
        assert w in line, (w, line)
    assert sorted(os.listdir(tmp_path)) == before, "an output file was created"


@pytest.mark.parametrize("name", sorted(BAD_SCENES))
def test_bad_scene(name, tmp_path, monkeypatch, capsys):
    """Malformed scene file -> status 2, one line naming the file and the key."""
    monkeypatch.chdir(tmp_path)
    text, words = BAD_SCENES[name]
    path = write(tmp_path, f"{name}.toml", text)
    before = sorted(os.listdir(tmp_path))
    status = cli(["run", str(path), "--output", str(tmp_path / "out.usda"), "-q"])
    check_one_line_error(capsys, status, [path.name] + words, before, tmp_path)


def test_missing_file(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    status = cli(["run", str(tmp_path / "nothere.toml"), "-q"])
    check_one_line_error(capsys, status, ["nothere.toml", "not found"], [], tmp_path)


def test_bad_thread_count(tmp_path, monkeypatch, capsys):
    """A malformed WARPSPH_CPU_THREADS -> status 2, one line naming the variable, no output file."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("WARPSPH_CPU_THREADS", "many")
    path = write(tmp_path, "good.toml", GOOD)
    before = sorted(os.listdir(tmp_path))
    status = cli(["run", str(path), "-q", "--output", str(tmp_path / "out.usda")])
    check_one_line_error(capsys, status, ["WARPSPH_CPU_THREADS", "many"], before, tmp_path)


@pytest.mark.parametrize("name", sorted(BAD_ARGS))
def test_bad_arguments(name, tmp_path, monkeypatch, capsys):
    """Bad --set / --device / --fps / --end-time / --output -> status 2, one line naming the flag or key."""
    monkeypatch.chdir(tmp_path)
    path = write(tmp_path, "good.toml", GOOD)
    extra, words = BAD_ARGS[name]
    argv = ["run", str(path), "-q"] + extra
    if "--output" not in extra:
        argv += ["--output", str(tmp_path / "out.usda")]
    before = sorted(os.listdir(tmp_path))
    check_one_line_error(capsys, cli(argv), words, before, tmp_path)


def test_bad_scene_through_subprocess(tmp_path):
    """`python -m warpsph run bad.toml`: status 2, no traceback, one warpsph line on stderr, no file written."""
    write(tmp_path, "bad.toml", BAD_SCENES["negative_radius"][0])
    proc = subprocess.run([sys.executable, "-m", "warpsph", "run", "bad.toml", "-q"], cwd=tmp_path, capture_output=True,
                          text=True, timeout=120, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = [l for l in proc.stderr.splitlines() if l.strip() and not l.startswith(NATIVE_WARNING)]
    assert lines == ["warpsph: error: bad.toml: simulation.particle_radius: must be > 0, got -0.02"]
    assert sorted(os.listdir(tmp_path)) == ["bad.toml"]


def test_good_run_writes_frames_and_diagnostics(tmp_path, monkeypatch, capsys):
    """A tiny 2D scene, --end-time 0.1 at 20 fps: status 0, x.usda opens with end_time * fps + 1 = 3 frames of
    25 particles with the density/pressure/vorticity primvars, and x.diagnostics.csv has one row per frame.
    Running again without --overwrite writes x.1.usda and leaves x.usda untouched."""
    monkeypatch.chdir(tmp_path)
    path = write(tmp_path, "tiny.toml", GOOD)
    out = tmp_path / "x.usda"
    assert cli(["run", str(path), "--output", str(out), "--end-time", "0.1", "-q"]) == 0
    frames = read_frames(out)
    assert frames["frames"] == round(0.1 * 20) + 1
    assert frames["fps"] == pytest.approx(20.0)
    assert all(p.shape == (25, 3) for p in frames["positions"])
    assert {"density", "pressure", "vorticity", "vorticityMagnitude"} <= set(frames["primvars"])
    diag = tmp_path / "x.diagnostics.csv"
    with open(diag, newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == frames["frames"]
    assert [float(r["time"]) for r in rows] == pytest.approx([0.0, 0.05, 0.1])
    capsys.readouterr()
    stamp = out.read_bytes(), out.stat().st_mtime_ns
    assert cli(["run", str(path), "--output", str(out), "--end-time", "0.1", "-q"]) == 0
    assert (out.read_bytes(), out.stat().st_mtime_ns) == stamp
    assert (tmp_path / "x.1.usda").exists()
    assert read_frames(tmp_path / "x.1.usda")["frames"] == 3
    assert "x.1.usda" in capsys.readouterr().err
    assert sorted(os.listdir(tmp_path)) == ["tiny.toml", "x.1.diagnostics.csv", "x.1.usda", "x.diagnostics.csv", "x.usda"]


def test_info_prints_particle_counts(tmp_path, capsys):
    """`warpsph info` prints the resolved parameters and the fluid / boundary particle counts (25 fluid
    particles: a 0.2 m square at spacing 2r = 0.04 m) and writes nothing."""
    path = write(tmp_path, "tiny.toml", GOOD)
    assert cli(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "fluid particles: 25" in out
    assert "boundary particles: " in out and "Tank: " in out
    assert "simulation.particle_radius = 0.02" in out
    assert sorted(os.listdir(tmp_path)) == ["tiny.toml"]


def test_quiet_run_prints_nothing_on_stdout(tmp_path):
    """`warpsph run -q` of a good scene: status 0 and an empty stdout ('no progress bar or summary')."""
    write(tmp_path, "tiny.toml", GOOD)
    proc = subprocess.run([sys.executable, "-m", "warpsph", "run", "tiny.toml", "-o", "x.usda", "--end-time", "0.05", "-q"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=120, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == ""


def test_switch_solver_with_set(capsys):
    """The README's example of switching a shipped scene to WCSPH from the command line is accepted."""
    assert cli(["info", str(ROOT / "scenes" / "dam_break.toml"), "--set", "simulation.particle_radius=0.05",
                "--set", "solver.name=wcsph"]) == 0, capsys.readouterr().err


def test_ctrl_c_keeps_every_frame_readable(tmp_path):
    """Ctrl-C (SIGINT) during a run: exit status 130, the USD file opens and holds every frame written so
    far, and the diagnostics CSV has one row per frame."""
    import signal
    import time

    out = tmp_path / "run.usdc"
    scene = ROOT / "scenes" / "dam_break_2d.toml"
    proc = subprocess.Popen([sys.executable, "-m", "warpsph", "run", str(scene), "--output", str(out), "--quiet",
                             "--end-time", "100", "--set", "simulation.particle_radius=0.01", "--fps", "200"],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    csv_path = out.with_suffix(".diagnostics.csv")
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        if csv_path.exists() and len(csv_path.read_text().splitlines()) >= 4:  # header + 3 frames
            break
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    frames = read_frames(out)
    rows = list(csv.DictReader(open(csv_path)))
    assert frames["frames"] >= 3 and len(rows) == frames["frames"]
    assert all(len(p) == len(frames["positions"][0]) for p in frames["positions"])
    assert "Traceback" not in err
    assert not list(tmp_path.glob("*.tmp-*")), "temporary files left behind"


def test_the_summary_says_how_many_steps_replayed_the_step_graph(tmp_path, capsys):
    """`warpsph run` ends with the device and the step graph's use: with --graph on every step but the
    first (eager, it compiles and sizes the buffers) replays the one capture; with --graph off none."""
    import re

    scene = str(ROOT / "scenes" / "hydrostatic_2d.toml")
    for mode, expected in (("on", r"on cpu, step graph: (\d+) of (\d+) steps replayed \(1 capture\)"), ("off", r"on cpu, no step graph")):
        out = tmp_path / f"{mode}.usdc"
        assert cli(["run", scene, "--end-time", "0.05", "--graph", mode, "--output", str(out)]) == 0
        match = re.search(expected, capsys.readouterr().out)
        assert match, mode
        if mode == "on":
            replayed, steps = map(int, match.groups())
            assert replayed == steps - 1 > 0


def test_an_existing_checkpoint_is_never_replaced(tmp_path, monkeypatch, capsys):
    """A run with --checkpoint-every whose <output>.checkpoint.npz is already there (a killed run's, say, its
    USD deleted since) takes the next free name x.1.* and says so: the old checkpoint keeps its bytes.
    --overwrite replaces it."""
    monkeypatch.chdir(tmp_path)
    path = write(tmp_path, "tiny.toml", GOOD)
    old = tmp_path / "x.checkpoint.npz"
    old.write_bytes(b"a checkpoint the user keeps")
    assert cli(["run", str(path), "-o", "x.usdc", "--end-time", "0.05", "--checkpoint-every", "1"]) == 0
    said = capsys.readouterr()
    notice = [line for line in (said.out + said.err).splitlines() if "instead" in line]
    assert len(notice) == 1 and "x.checkpoint.npz" in notice[0] and "writing x.1.usdc" in notice[0], said
    assert old.read_bytes() == b"a checkpoint the user keeps"
    assert (tmp_path / "x.1.checkpoint.npz").stat().st_size > 0 and not (tmp_path / "x.usdc").exists()
    assert cli(["run", str(path), "-o", "x.usdc", "--end-time", "0.05", "--checkpoint-every", "1", "--overwrite", "-q"]) == 0
    assert old.read_bytes()[:2] == b"PK"  # now the run's own (.npz is a zip)


def test_checkpoint_and_resume_continue_the_frames_bit_for_bit(tmp_path, monkeypatch, capsys):
    """--checkpoint-every 2 to 0.15 s writes x.checkpoint.npz (frame 3, the last); --resume it to 0.3 s
    writes x.1.usdc with frames 3..6, and frame 6 equals frame 6 of one uninterrupted run to 0.3 s
    bit for bit (one thread). A checkpoint of another scene is refused in one line, status 2."""
    monkeypatch.setenv("WARPSPH_CPU_THREADS", "1")
    monkeypatch.chdir(tmp_path)
    path = write(tmp_path, "tiny.toml", GOOD)
    assert cli(["run", str(path), "-o", "x.usdc", "--end-time", "0.15", "--checkpoint-every", "2", "-q"]) == 0
    ckpt = tmp_path / "x.checkpoint.npz"
    assert ckpt.exists() and read_frames("x.usdc")["times"] == [0, 1, 2, 3]
    assert cli(["run", str(path), "-o", "x.usdc", "--end-time", "0.3", "--resume", str(ckpt), "-q"]) == 0
    resumed = read_frames("x.1.usdc")
    assert resumed["times"] == [3, 4, 5, 6]
    assert cli(["run", str(path), "-o", "full.usdc", "--end-time", "0.3", "-q"]) == 0
    full = read_frames("full.usdc")
    assert full["times"] == list(range(7))
    order = np.argsort(resumed["ids"][-1])
    np.testing.assert_array_equal(resumed["positions"][-1][order], full["positions"][-1][np.argsort(full["ids"][-1])])
    np.testing.assert_array_equal(resumed["positions"][0], read_frames("x.usdc")["positions"][-1])
    capsys.readouterr()
    other = write(tmp_path, "other.toml", edit(GOOD, "max = [0.2, 0.2]", "max = [0.3, 0.2]"))
    assert cli(["run", str(other), "-o", "y.usdc", "--resume", str(ckpt), "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert [line for line in err if NATIVE_WARNING not in line][-1].startswith("warpsph: error: ")
    assert "x.checkpoint.npz" in err[-1] and "does not match" in err[-1]
    assert cli(["run", str(path), "--checkpoint-every", "0", "-q"]) == 2
