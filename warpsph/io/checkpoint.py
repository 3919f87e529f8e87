"""Checkpoints: every State field (angular velocity and warm-start pressures included) in the live
(cell-reordered) particle order, the clock, the step counter (which sets the reorder phase) and the
solvers' warm-start history, saved to a compressed .npz, so a run can stop and go on bit for bit: the
neighbour sums of the resumed run add the same terms in the same order. The last written frame and
the frame rate let `warpsph run --resume` continue the frame numbers."""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import warp as wp

from ..errors import WarpsphError

FORMAT = "warpsph-checkpoint-2"


def save_checkpoint(sim, path, *, frame: int | None = None, fps: float | None = None) -> Path:
    """Write `sim`'s state to `path` (.npz), atomically (temp file + rename); `frame`, `fps`: the last
    frame written and the frame rate of the run (for --resume)."""
    path = Path(path)
    arrays = {f"field_{name}": arr.numpy() for name, arr in sim.state.fields.items()}  # live order
    meta = {"format": FORMAT, "time": sim.time, "step_count": sim.step_count, "dt": sim.solver.dt,
            "fluid_count": sim.model.fluid_count, "solver": sim.solver.name,
            "last_dt": sim.solver.solve_history(), "frame": frame, "fps": fps,
            "removed_count": sim.removed_count}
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
    """Restore a checkpoint written by `save_checkpoint` for the same scene into `sim`; returns its
    metadata ({"time", "step_count", "frame", "fps", ...})."""
    path = Path(path)
    try:
        data = np.load(path, allow_pickle=False)
        meta = json.loads(str(data["meta"]))
    except (OSError, ValueError, KeyError) as e:
        raise WarpsphError(f"{path}: not a readable warpsph checkpoint ({e})") from None
    if meta.get("format") != FORMAT:
        raise WarpsphError(f"{path}: format {meta.get('format')!r} is not {FORMAT!r}")
    removed = int(meta.get("removed_count", 0))
    if meta["fluid_count"] + removed == sim.model.fluid_count + sim.removed_count and meta["solver"] == sim.solver.name \
            and meta["fluid_count"] != sim.model.fluid_count:
        sim._resize(np.arange(meta["fluid_count"]))  # particles had left the domain: the fields are overwritten below
    if meta["fluid_count"] != sim.model.fluid_count or meta["solver"] != sim.solver.name:
        raise WarpsphError(f"{path}: checkpoint of {meta['fluid_count']} particles ({meta['solver']}) does not match "
                           f"this simulation ({sim.model.fluid_count} particles, {sim.solver.name})")
    missing = [name for name in sim.state.fields if f"field_{name}" not in data]
    if missing:
        raise WarpsphError(f"{path}: checkpoint lacks fields {', '.join(missing)} (saved with another vorticity method?)")
    for name, arr in list(sim.state.fields.items()):
        arr.assign(wp.array(data[f"field_{name}"], dtype=arr.dtype, device=sim.device))  # in place: a captured step stays valid
    sim.time, sim.step_count = float(meta["time"]), int(meta["step_count"])
    sim.removed_count = removed
    sim.solver.restore_history(float(meta["dt"]), meta.get("last_dt") or {})
    return meta
