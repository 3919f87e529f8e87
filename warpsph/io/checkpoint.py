"""Checkpoints: `Simulation.state_dict()` (every State field, plug-in fields and warm-start pressures
included, in the live (cell-reordered) particle order; the clock; the step counter, which sets the
reorder phase; `solver.state_dict()`, the solvers' warm-start history) saved to a compressed .npz, and
`Simulation.load_state_dict` on load, so a run can stop and go on bit for bit: the neighbour sums of
the resumed run add the same terms in the same order. The format (FORMAT) is unchanged by the move to
state dicts. The last written frame and the frame rate let `warpsph run --resume` continue the frame
numbers."""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
from ..errors import WarpsphError

FORMAT = "warpsph-checkpoint-2"


def save_checkpoint(sim, path, *, frame: int | None = None, fps: float | None = None) -> Path:
    """Write `sim.state_dict()` to `path` (.npz), atomically (temp file + rename); `frame`, `fps`: the last
    frame written and the frame rate of the run (for --resume)."""
    path = Path(path)
    sd = sim.state_dict()
    arrays = {f"field_{name}": a for name, a in sd["fields"].items()}  # live order
    solver = sd["solver"]
    meta = {"format": FORMAT, "time": sd["time"], "step_count": sd["step_count"], "dt": solver["dt"],
            "fluid_count": sd["fluid_count"], "solver": solver["name"],
            "last_dt": solver["last_dt"], "frame": frame, "fps": fps,
            "removed_count": sd["removed_count"]}
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, meta=np.array(json.dumps(meta)), **arrays)
        os.replace(tmp, path)
    except OSError as e:  # e.g. a full disk: no temp file left, the error names the checkpoint
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise OSError(e.errno, e.strerror or str(e), str(path)) from None
    return path


def load_checkpoint(sim, path) -> dict:
    """Restore a checkpoint written by `save_checkpoint` for the same scene into `sim`
    (`sim.load_state_dict`); returns its metadata ({"time", "step_count", "frame", "fps", ...})."""
    path = Path(path)
    try:
        data = np.load(path, allow_pickle=False)
        meta = json.loads(str(data["meta"]))
    except (OSError, ValueError, KeyError) as e:
        raise WarpsphError(f"{path}: not a readable warpsph checkpoint ({e})") from None
    if meta.get("format") != FORMAT:
        raise WarpsphError(f"{path}: format {meta.get('format')!r} is not {FORMAT!r}")
    fields = {name[len("field_"):]: data[name] for name in data.files if name.startswith("field_")}
    sim.load_state_dict({"fields": fields, "time": meta["time"], "step_count": meta["step_count"],
                         "fluid_count": meta["fluid_count"], "removed_count": meta.get("removed_count", 0),
                         "solver": {"name": meta["solver"], "dt": meta["dt"], "last_dt": meta.get("last_dt")}},
                        where=str(path))
    return meta
