"""The wedge as the user sees it: `Board` (the progress bar over variants with the running ones'
simulated time, wedge.csv rewritten whole at every change, the summary table) and `read_wedge_csv`."""
from __future__ import annotations

import csv
import io
import math
import os
import sys

from .. import interrupts
from .planning import RESULT_COLUMNS, Wedge

# --- wedge.csv, progress, summary ------------------------------------------------------------------------

def _cell(value) -> str:
    from ..scene import _toml

    if isinstance(value, str):
        return value
    if isinstance(value, float) and not math.isfinite(value):
        return ""
    if isinstance(value, float):
        return repr(value)
    return _toml(value)


class Board:
    """The wedge's state seen by the user: the progress bar over variants (with the running ones'
    simulated time), wedge.csv rewritten whole at every change (pending variants marked so), the table."""

    def __init__(self, wedge: Wedge, *, quiet: bool = False):
        self.wedge = wedge
        self.rows = {}
        self.running = {}
        self.quiet = quiet
        self.bar = None
        self.end = {v.index: v.scene.simulation.end_time for v in wedge.variants}
        if not quiet:
            from tqdm import tqdm

            self.bar = tqdm(total=len(wedge.variants), unit="variant", file=sys.stderr, dynamic_ncols=True)
        self.write_csv()

    def _write(self, text: str) -> None:
        if self.bar is not None:
            self.bar.write(text, file=sys.stderr)
        else:
            print(text, file=sys.stderr)

    def started(self, index: int) -> None:
        self.running[index] = 0.0
        self._postfix()

    def progress(self, index: int, t: float) -> None:
        if index not in self.rows:
            self.running[index] = t
            self._postfix()

    def _postfix(self) -> None:
        if self.bar is not None:
            shown = [f"#{i} {t:.3g}/{self.end[i]:.3g} s" for i, t in sorted(self.running.items())[:4]]
            self.bar.set_postfix_str(", ".join(shown) + (" ..." if len(self.running) > 4 else ""))

    def stopping(self, signum: int) -> None:
        self._write(f"warpsph: {interrupts.signal_name(signum)}: stopping the running variants after their current "
                    f"step, not starting the others")

    def finished(self, result: dict) -> None:
        index = result["index"]
        if index in self.rows:
            return
        self.rows[index] = result
        self.running.pop(index, None)
        for w in result.get("warnings", []):
            self._write(f"warpsph: variant {index}: warning: {w}")
        if result["status"] == "failed":
            self._write(f"warpsph: variant {index} failed: {result['reason']}")
        if self.bar is not None:
            self.bar.update(1)
            self._postfix()
        self.write_csv()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()

    def table_rows(self) -> list[list[str]]:
        rows = []
        for v in self.wedge.variants:
            r = self.rows.get(v.index, {"status": "pending"})
            rows.append([str(v.index)] + [v.texts[k] for k in self.wedge.keys] +
                        [r["status"], str(r.get("steps", "")), _num(r.get("wall_seconds"), ".1f"),
                         _num(r.get("kinetic_energy"), ".4g"), _num(r.get("enstrophy"), ".4g"),
                         _num(100 * r["max_density_error"] if _finite(r.get("max_density_error")) else None, ".2f")])
        return rows

    def summary(self) -> str:
        """The table of every variant (and the reasons of those that failed)."""
        head = ["#"] + self.wedge.keys + ["status", "steps", "wall s", "kinetic J", "enstrophy", "max rho err %"]
        rows = [head] + self.table_rows()
        widths = [max(len(r[c]) for r in rows) for c in range(len(head))]
        lines = ["  ".join(cell.ljust(w) for cell, w in zip(r, widths)).rstrip() for r in rows]
        lines.insert(1, "  ".join("-" * w for w in widths))
        for v in self.wedge.variants:
            r = self.rows.get(v.index)
            if r and r["status"] != "done" and r.get("reason"):
                lines.append(f"#{v.index} {r['status']}: {r['reason']}")
        return "\n".join(lines)

    def _relative(self, path) -> str:
        """A variant's file as wedge.csv names it: relative to wedge.csv's folder (so DIR can move)."""
        return os.path.relpath(path, self.wedge.csv.parent) if path else ""

    def write_csv(self) -> None:
        """wedge.csv, one row per variant in index order (pending: not finished yet); written to a
        private name and renamed over the reserved file, so a reader never sees half a file."""
        if self.wedge.csv is None:
            return
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\r\n")
        w.writerow(["index", *self.wedge.keys, *RESULT_COLUMNS])
        for v in self.wedge.variants:
            r = self.rows.get(v.index, {"status": "pending"})
            wrote = v.index not in self.rows or (r.get("frames") or 0) > 0  # pending: its reserved names
            r = dict(r, output=self._relative(v.outputs.usd) if wrote else "",
                     diagnostics=self._relative(v.outputs.csv) if wrote else "")
            w.writerow([v.index, *(_cell(v.params[k]) for k in self.wedge.keys), *(_cell(r.get(c, "")) for c in RESULT_COLUMNS)])
        tmp = self.wedge.csv.with_name(f".{self.wedge.csv.name}.{os.getpid()}.tmp")
        try:
            tmp.write_text(buf.getvalue(), newline="")
            os.replace(tmp, self.wedge.csv)
        except OSError as e:
            try:
                tmp.unlink()
            except OSError:
                pass
            from ..errors import OutputError

            raise OutputError(self.wedge.csv, "--output-dir", f"cannot write: {e.strerror or e}") from None


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)


def _num(x, spec: str) -> str:
    return format(x, spec) if _finite(x) else "-"


def read_wedge_csv(path) -> list[dict]:
    """wedge.csv's rows as dicts of strings."""
    with open(path, newline="") as f:
        return list(csv.DictReader(f))
