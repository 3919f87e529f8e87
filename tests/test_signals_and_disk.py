"""Runs that end early keep what they wrote: signals (SIGINT, SIGTERM, SIGHUP, Ctrl-C while imports
load), a full disk at the start and mid-run, outputs reserved against existing files and concurrent
runs, and private files of killed runs cleaned up.

Signals need real processes (a tiny 2D scene, about 2 s each); everything else runs in-process.
"""
import csv
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from warpsph.cli import main
from warpsph.io import usd_publish
from warpsph.io.usd import read_frames

ROOT = Path(__file__).resolve().parents[1]
TINY = (Path(__file__).parent / "data" / "tiny_2d.toml").read_text()  # the shared tiny scene


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def start(tmp_path, *extra):
    (tmp_path / "tiny.toml").write_text(TINY)
    return subprocess.Popen([sys.executable, "-m", "warpsph", "run", "tiny.toml", "-o", "run.usdc", "-q", *extra],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP], ids=lambda s: signal.Signals(s).name)
def test_signal_mid_run_keeps_every_frame(signum, tmp_path):
    """A signal after a few frames: exit 128 + signum, one line, frames in the USD == CSV rows, no private files."""
    proc = start(tmp_path, "--end-time", "100", "--fps", "200")
    csv_path = tmp_path / "run.diagnostics.csv"
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        if csv_path.exists() and len(csv_path.read_text().splitlines()) >= 4:
            break
        time.sleep(0.05)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 128 + signum, err
    name = signal.Signals(signum).name
    assert err.splitlines() == [f"warpsph: interrupted by {name}: wrote {read_frames(tmp_path / 'run.usdc')['frames']} frames to "
                                f"run.usdc and diagnostics to run.diagnostics.csv"], err
    frames = read_frames(tmp_path / "run.usdc")["frames"]
    assert frames >= 3 and len(rows(csv_path)) == frames
    assert sorted(os.listdir(tmp_path)) == ["run.diagnostics.csv", "run.usdc", "tiny.toml"]


def wait_for_warpsph_handlers(proc, timeout: float = 30.0) -> None:
    """Wait until the child runs warpsph's first code: its start-up handler for SIGTERM is installed
    (Linux: the SigCgt mask in /proc/<pid>/status; Python itself catches only SIGINT). A signal before
    that point lands in the interpreter's own start-up, which no program code can handle."""
    status = Path(f"/proc/{proc.pid}/status")
    if not status.exists():
        return
    bit = 1 << (signal.SIGTERM - 1)
    deadline = time.time() + timeout
    while time.time() < deadline and proc.poll() is None:
        try:
            caught = next(int(line.split()[1], 16) for line in status.read_text().splitlines() if line.startswith("SigCgt:"))
        except (OSError, StopIteration, ValueError):
            caught = 0
        if caught & bit:
            return
        time.sleep(0.005)


def test_ctrl_c_while_imports_load_is_one_line_and_130(tmp_path):
    """Ctrl-C right after warpsph's first code runs, and 0.35 s later (argparse, Warp, USD and the kernels
    loading; pxr used to swallow it there and the run exited 0, and before the handlers were installed
    first a Ctrl-C there was a traceback): exit 130, the one line, no traceback, no file."""
    for delay in (0.0, 0.35):
        proc = start(tmp_path, "--end-time", "100")
        wait_for_warpsph_handlers(proc)
        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 130, (delay, err)
        lines = err.splitlines()
        assert len(lines) == 1 and lines[0].startswith("warpsph: interrupted by SIGINT"), (delay, err)
        if lines[0] == "warpsph: interrupted by SIGINT":  # before the first frame: nothing left
            assert sorted(os.listdir(tmp_path)) == ["tiny.toml"], delay
        for p in tmp_path.iterdir():
            if p.name != "tiny.toml":
                p.unlink()


def test_two_runs_started_together_get_their_own_files(tmp_path):
    """Two runs with the same --output at once: one writes run.usdc, the other run.1.usdc, each with its
    own complete CSV."""
    a, b = start(tmp_path), start(tmp_path)
    errs = [p.communicate(timeout=120)[1] for p in (a, b)]
    assert a.returncode == b.returncode == 0, errs
    for name in ("run", "run.1"):
        assert read_frames(tmp_path / f"{name}.usdc")["frames"] == 3
        assert len(rows(tmp_path / f"{name}.diagnostics.csv")) == 3
    assert sorted(os.listdir(tmp_path)) == ["run.1.diagnostics.csv", "run.1.usdc", "run.diagnostics.csv", "run.usdc", "tiny.toml"]


# --- in-process

cli = main  # main(argv) returns the exit status, argparse's usage errors (2) and --help (0) included


@pytest.fixture
def tiny(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "tiny.toml").write_text(TINY)
    return tmp_path


def test_an_existing_csv_is_not_replaced(tiny, capsys):
    """run.diagnostics.csv alone exists (a file, then also a directory named so): the pair run.1 is taken
    and said; nothing that existed changes."""
    (tiny / "run.diagnostics.csv").write_text("mine\n")
    (tiny / "run.1.diagnostics.csv").mkdir()
    assert cli(["run", "tiny.toml", "-q", "-o", "run.usdc"]) == 0
    assert (tiny / "run.diagnostics.csv").read_text() == "mine\n"
    assert not (tiny / "run.usdc").exists() and not (tiny / "run.1.usdc").exists()
    assert read_frames(tiny / "run.2.usdc")["frames"] == len(rows(tiny / "run.2.diagnostics.csv")) == 3
    assert capsys.readouterr().err.splitlines() == [
        "warpsph: run.diagnostics.csv exists; writing run.2.usdc and run.2.diagnostics.csv instead (--overwrite replaces it)"]


def test_a_run_that_fails_before_its_first_frame_leaves_no_reserved_file(tiny, capsys):
    assert cli(["run", "tiny.toml", "-q", "-o", "run.usdc", "--device", "cuda:99"]) == 2
    assert sorted(os.listdir(tiny)) == ["tiny.toml"]


def test_a_scene_that_cannot_be_built_is_one_line_even_when_the_output_name_is_taken(tiny, capsys):
    """The free-name notice comes once the run has started: an oversized scene with run.usdc taken prints
    its error alone (one line), and leaves run.usdc as it was and no run.1 files."""
    (tiny / "run.usdc").write_text("mine")
    assert cli(["run", "tiny.toml", "-q", "-o", "run.usdc", "--set", "simulation.particle_radius=1e-5"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("warpsph: error: ") and "particle_radius" in err[0]
    assert sorted(os.listdir(tiny)) == ["run.usdc", "tiny.toml"] and (tiny / "run.usdc").read_text() == "mine"


def dead_pid():
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_stale_private_files_of_killed_runs_are_removed(tiny):
    """Private files of a killed writer (its pid gone) of run.usdc or run.1.usdc are removed at the next
    start; those of a live process (pid 1) and other names stay."""
    dead = dead_pid()
    stale = [f"run.usdc.tmp-{dead}-0.work.usdc", f"run.usdc.tmp-{dead}-0.a", f"run.1.usdc.tmp-{dead}-3.work.AbC123"]
    kept = ["run.usdc.tmp-1-0.a", f"other.usdc.tmp-{dead}-0.a"]
    for name in stale + kept:
        (tiny / name).write_text("x")
    assert cli(["run", "tiny.toml", "-q", "-o", "run.usdc"]) == 0
    assert sorted(os.listdir(tiny)) == sorted(kept + ["run.usdc", "run.diagnostics.csv", "tiny.toml"])


def test_full_disk_at_start(tiny, monkeypatch, capsys):
    """No room for the first save: one line naming the file, exit 2, no file at all (real full disks:
    test_disk_filling_mid_run_on_a_small_tmpfs)."""
    monkeypatch.setattr(usd_publish, "_free_bytes", lambda folder: 1000.0)
    assert cli(["run", "tiny.toml", "-q", "-o", "run.usdc"]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("warpsph: error: run.usdc: output: cannot write: no space left on device"), lines
    assert sorted(os.listdir(tiny)) == ["tiny.toml"]


@pytest.mark.parametrize("suffix", [".usdc", ".usda"])
def test_disk_filling_mid_run(suffix, tiny, monkeypatch, capsys):
    """The disk fills after 5 saves: exit 2, one line, the file opens with every frame saved before, as many
    CSV rows, no private files. A .usdc file whose frames cannot be merged at the end (here the free space
    drops to 1 kB at once) is the main layer that reads them from run.usdc.clips/, which then holds only
    the published static layer and chunks (a disk filling gradually leaves room for the merge:
    test_disk_filling_mid_run_on_a_small_tmpfs)."""
    saves = []
    monkeypatch.setattr(usd_publish, "_free_bytes", lambda folder: saves.append(1) or (1e12 if len(saves) <= 6 else 1000.0))
    out = tiny / f"run{suffix}"
    assert cli(["run", "tiny.toml", "-q", "-o", str(out), "--end-time", "1"]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and "no space left on device" in lines[0] and str(out) in lines[0], lines
    frames = read_frames(out)["frames"]
    assert frames >= 3 and len(rows(tiny / "run.diagnostics.csv")) == frames
    clips = [out.name + ".clips"] if suffix == ".usdc" else []
    assert sorted(os.listdir(tiny)) == sorted(["run.diagnostics.csv", out.name, "tiny.toml"] + clips)
    for folder in clips:
        assert all(re.fullmatch(r"static\.usdc|chunk-\d+\.usdc", f) for f in os.listdir(tiny / folder)), os.listdir(tiny / folder)


def test_a_csv_write_failure_leaves_matching_files(tiny, monkeypatch, capsys):
    """The CSV's disk fills at frame 4: exit 2, one line naming the CSV, USD frames == CSV rows == 3."""
    from warpsph import diagnostics

    real = diagnostics.DiagnosticsWriter._append
    count = []

    def failing(self, text):
        count.append(1)
        if len(count) == 5:  # header + 3 rows, then the 4th row fails
            raise OSError(28, "No space left on device")
        return real(self, text)

    monkeypatch.setattr(diagnostics.DiagnosticsWriter, "_append", failing)
    assert cli(["run", "tiny.toml", "-q", "-o", "run.usdc", "--end-time", "1"]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("warpsph: error: run.diagnostics.csv: output: cannot write"), lines
    assert read_frames(tiny / "run.usdc")["frames"] == len(rows(tiny / "run.diagnostics.csv")) == 3


@pytest.fixture
def small_tmpfs(tmp_path):
    """A 1 MB tmpfs (needs root, or mount rights); skipped where it cannot be mounted."""
    folder = tmp_path / "small"
    folder.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(folder)], capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tmpfs here (not root)")
    try:
        yield folder
    finally:
        subprocess.run(["umount", str(folder)], check=True)


def test_disk_filling_mid_run_on_a_small_tmpfs(small_tmpfs, tmp_path):
    """A real 1 MB file system filling up (USD's crate writer used to crash with SIGSEGV here, exit 139,
    leaving private files): exit 2, one line, every saved frame readable, CSV rows == frames, no private files."""
    (tmp_path / "tiny.toml").write_text(TINY)
    out = small_tmpfs / "run.usdc"
    proc = subprocess.run([sys.executable, "-m", "warpsph", "run", "tiny.toml", "-o", str(out), "-q", "--end-time", "20", "--fps", "100"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=300, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"warpsph: error: {out}: output: cannot write: no space left on device"), lines
    frames = read_frames(out)["frames"]
    assert frames > 10 and len(rows(small_tmpfs / "run.diagnostics.csv")) == frames
    assert sorted(os.listdir(small_tmpfs)) == ["run.diagnostics.csv", "run.usdc"]


KILLED_WRITER = """
import os, sys
import numpy as np
from warpsph.io.usd import UsdWriter
w = UsdWriter(sys.argv[1], fps=10, dimension=3, particle_radius=0.01)
for k in range(40):
    x = np.full((5, 3), 0.01 * k)
    w.write_frame(k, positions=x, velocities=x, ids=np.arange(5))
os._exit(0)  # like SIGKILL: no close, no merge
"""


def test_a_killed_runs_clips_folder_is_kept_while_its_file_reads_it(tiny, capsys):
    """A killed .usdc writer leaves its main layer reading the frames from run.usdc.clips/. The next start
    keeps that folder (less the dead writer's private files) and the file stays readable; the new run
    takes run.1.usdc. A folder no file refers to (its file deleted) is removed."""
    subprocess.run([sys.executable, "-c", KILLED_WRITER, "run.usdc"], cwd=tiny, check=True,
                   env={**os.environ, "PYTHONPATH": str(ROOT)})
    clips = tiny / "run.usdc.clips"
    assert any(".tmp-" in f for f in os.listdir(clips))  # the dead writer's working files and mirrors
    assert read_frames(tiny / "run.usdc")["frames"] == 40
    assert cli(["run", "tiny.toml", "-q", "-o", "run.usdc"]) == 0
    assert "writing run.1.usdc" in capsys.readouterr().err
    assert all(re.fullmatch(r"static\.usdc|chunk-\d+\.usdc", f) for f in os.listdir(clips)), os.listdir(clips)
    assert read_frames(tiny / "run.usdc")["frames"] == 40
    assert read_frames(tiny / "run.1.usdc")["frames"] > 0 and not (tiny / "run.1.usdc.clips").exists()

    (tiny / "run.usdc").unlink()
    assert cli(["run", "tiny.toml", "-q", "-o", "run.usdc"]) == 0
    assert sorted(os.listdir(tiny)) == sorted(["run.usdc", "run.diagnostics.csv", "run.1.usdc", "run.1.diagnostics.csv",
                                               "tiny.toml"])
