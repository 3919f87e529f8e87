"""Reading back the fluid animation of a file written by :class:`warpsph.io.usd.UsdWriter`
(:func:`read_frames`): used by the tests, the validation scripts and the preview."""

from __future__ import annotations

import pathlib

import numpy as np
from pxr import Sdf, Usd, UsdGeom

__all__ = ["read_frames"]


def _sample(attr, t):
    """The value at time t as a numpy array, None where it is blocked or missing."""
    v = attr.Get(Usd.TimeCode(t))
    return None if v is None else np.array(v)


def read_frames(path) -> dict:
    """Read back the fluid animation of a file written by :class:`UsdWriter`.

    Returns {"fps", "frames", "times", "start", "end", "positions", "velocities", "ids",
    "primvars": {name: [...]}, "dimension", "particle_radius", "fluid_path"}. The fluid is the first
    Points prim under /World that is not under /World/Boundary. Per-frame lists hold numpy arrays
    (None where a primvar is blocked or missing at that frame).
    """
    path = pathlib.Path(path)
    stage = Usd.Stage.Open(str(path))
    if stage is None:
        raise OSError(f"cannot open USD file {path}")
    meta = stage.GetRootLayer().customLayerData
    out = {
        "fps": stage.GetTimeCodesPerSecond(),
        "start": stage.GetStartTimeCode(),
        "end": stage.GetEndTimeCode(),
        "dimension": meta.get("warpsph:dimension"),
        "particle_radius": meta.get("warpsph:particleRadius"),
        "fluid_path": None,
        "frames": 0,
        "times": [],
        "positions": [],
        "velocities": [],
        "ids": [],
        "primvars": {},
    }
    world = stage.GetPrimAtPath("/World")
    boundary = Sdf.Path("/World/Boundary")
    fluid = None
    if world:
        for prim in Usd.PrimRange(world):
            if prim.GetPath().HasPrefix(boundary):
                continue
            if prim.IsA(UsdGeom.Points):
                fluid = UsdGeom.Points(prim)
                break
    if fluid is None:
        return out
    times = list(fluid.GetPointsAttr().GetTimeSamples())
    out.update(fluid_path=str(fluid.GetPath()), times=times, frames=len(times))
    out["positions"] = [_sample(fluid.GetPointsAttr(), t) for t in times]
    out["velocities"] = [_sample(fluid.GetVelocitiesAttr(), t) for t in times]
    out["ids"] = [None if a is None else a.astype(np.int64) for a in (_sample(fluid.GetIdsAttr(), t) for t in times)]
    for pv in UsdGeom.PrimvarsAPI(fluid).GetAuthoredPrimvars():
        attr = pv.GetAttr()
        if attr.GetNumTimeSamples() == 0:
            continue  # static primvars (displayColor)
        out["primvars"][pv.GetPrimvarName()] = [_sample(attr, t) for t in times]
    return out
