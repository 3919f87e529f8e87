"""Measurements as data: rows appended to results/*.csv (date, commit, machine, command, case, figure,
value), from which the docs tables are made. One row per measured figure."""
from __future__ import annotations

import csv
import datetime
import os
import platform
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FIELDS = ("date", "commit", "machine", "command", "case", "figure", "value")


def commit() -> str:
    """The checkout's commit (short hash, '+' when the tree has uncommitted changes), or 'unknown'."""
    try:
        head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no"], capture_output=True, text=True).stdout.strip()
        return head + ("+" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def machine() -> str:
    """CPU model and core count, e.g. 'AMD EPYC 9R14, 2 cores'."""
    name = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                name = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{name}, {os.cpu_count()} cores"


def append_rows(path, rows, *, command: str) -> None:
    """Append rows ({"case", "figure", "value"}) to the CSV at path (header written when new)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    new = not path.exists() or path.stat().st_size == 0
    stamp = {"date": datetime.date.today().isoformat(), "commit": commit(), "machine": machine(), "command": command}
    with open(path, "a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=FIELDS)
        if new:
            w.writeheader()
        for row in rows:
            w.writerow({**stamp, **row})
