"""Scene validation: checks of single values against their `Param` (type, range, choices, vectors
of the scene's dimension), of keys (did-you-mean hints) and of the geometry (boxes, fluid inside its
containers, resolvable particle radius). Every problem is one `SceneError(path, key_path, reason)`
on one line, raised at the first error found.
"""
from __future__ import annotations

import datetime
import difflib
import json
import math
import re

import numpy as np

from ..boundary.motion import axis_angle_matrix, rotation_vector
from ..errors import SceneError
from ..params import Param
from .schema import AXES, MIN_RADIUS, POSITION_RESOLUTION, TOL, DomainConfig, FluidBlock, wall_inner_box


class _Ctx:
    """What checks need besides the value: the file (for messages) and the dimension."""

    def __init__(self, path):
        self.path = path
        self.dim = None

    def fail(self, key, reason):
        raise SceneError(self.path, key, _one_line(reason))


def _one_line(text: str) -> str:
    return text.replace("\r", "\\r").replace("\n", "\\n")


def _join(prefix: str, name) -> str:
    name = str(name)
    seg = name if re.fullmatch(r"[A-Za-z0-9_-]+", name) else json.dumps(name)
    return f"{prefix}.{seg}" if prefix else seg


def _type_name(v) -> str:
    names = ((bool, "boolean"), (int, "integer"), (float, "float"), (str, "string"), (dict, "table"),
             ((list, tuple), "array"), ((datetime.date, datetime.time), "datetime"))
    return next((n for t, n in names if isinstance(v, t)), type(v).__name__)


def _describe(v) -> str:
    """E.g. "string 'abc'", "boolean true", "table" (for messages)."""
    if isinstance(v, dict):
        return "table"
    if isinstance(v, bool):
        text = "true" if v else "false"
    elif isinstance(v, (datetime.date, datetime.time)):
        text = v.isoformat()
    else:
        text = repr(v)
    if len(text) > 40:
        text = text[:37] + "..."
    return f"{_type_name(v)} {text}"


def _fmt(x) -> str:
    return f"{x:.10g}" if isinstance(x, float) else str(x)


def _fmt_vec(v) -> str:
    return "[" + ", ".join(_fmt(c) for c in v) + "]"


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _table(ctx, v, key) -> dict:
    if not isinstance(v, dict):
        ctx.fail(key, f"expected a table, got {_describe(v)}")
    return v


def _check_keys(ctx, raw: dict, allowed, key) -> None:
    """Unknown key -> error with a did-you-mean suggestion."""
    allowed = list(allowed)
    for k in raw:
        if k not in allowed:
            close = difflib.get_close_matches(str(k), allowed, n=1)
            hint = f"did you mean {close[0]!r}?" if close else "expected one of " + ", ".join(allowed)
            ctx.fail(_join(key, k), f"unknown key ({hint})")


def _read_table(ctx, raw: dict, params, key, *, extra=(), optional=(), planar=True) -> dict:
    """Validate `raw` against `params` (plus `extra` allowed keys); fill defaults.
    `optional`: keys without default that may be absent (-> None)."""
    _check_keys(ctx, raw, [p.name for p in params] + list(extra), key)
    out = {}
    for p in params:
        k = _join(key, p.name)
        if p.name in raw:
            out[p.name] = _check_value(ctx, p, raw[p.name], k, planar)
        elif p.default is None and p.name not in optional:
            ctx.fail(k, "missing required key")
        else:
            out[p.name] = _default(p)
    return out


def _default(p: Param):
    if p.default is None:
        return None
    if p.kind in ("vec3", "strlist"):
        return tuple(float(c) if p.kind == "vec3" else c for c in p.default)
    return float(p.default) if p.kind == "float" else p.default


def _check_value(ctx, p: Param, v, key, planar=True):
    """One value by its Param kind, with bounds and choices; returns it normalised."""
    if p.kind == "float":
        return _check_bounds(ctx, p, _number(ctx, v, key), key)
    if p.kind == "int":
        if not isinstance(v, int) or isinstance(v, bool):
            ctx.fail(key, f"expected an integer, got {_describe(v)}")
        return _check_bounds(ctx, p, v, key)
    if p.kind == "bool":
        if not isinstance(v, bool):
            ctx.fail(key, f"expected true or false, got {_describe(v)}")
        return v
    if p.kind == "str":
        if not isinstance(v, str):
            ctx.fail(key, f"expected a string, got {_describe(v)}")
        return _check_choice(ctx, p, v, key)
    if p.kind == "vec3":
        return _vector(ctx, v, key, planar)
    if p.kind == "strlist":
        return _strlist(ctx, p, v, key)
    raise AssertionError(f"unknown Param kind {p.kind!r}")


def _number(ctx, v, key, what="") -> float:
    if not _is_number(v):
        ctx.fail(key, f"{what}expected a number, got {_describe(v)}")
    try:
        x = float(v)
    except OverflowError:
        x = math.inf
    if not math.isfinite(x):
        ctx.fail(key, f"{what}must be a finite number, got {_describe(v)}")
    return x


def _range_text(p: Param) -> str:
    lo = None if p.low is None else _fmt(p.low)
    hi = None if p.high is None else _fmt(p.high)
    if lo is not None and hi is not None:
        return f"in {'(' if p.low_open else '['}{lo}, {hi}]"
    if lo is not None:
        return f"{'>' if p.low_open else '>='} {lo}"
    return f"<= {hi}" if hi is not None else ""


def _check_bounds(ctx, p: Param, x, key):
    low_ok = p.low is None or (x > p.low if p.low_open else x >= p.low)
    if not low_ok or (p.high is not None and x > p.high):
        ctx.fail(key, f"must be {_range_text(p)}, got {_fmt(x)}")
    return x


def _check_choice(ctx, p: Param, v: str, key, what=""):
    if p.choices is not None and v not in p.choices:
        close = difflib.get_close_matches(v, p.choices, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        ctx.fail(key, f"{what}must be one of {', '.join(map(repr, p.choices))}, got {v!r}{hint}")
    return v


def _vector(ctx, v, key, planar=True) -> tuple:
    """3 numbers (2D: 2 or 3, padded with z = 0; `planar`: a given z must be 0) -> 3-tuple."""
    sizes = (3,) if ctx.dim == 3 else (2, 3)
    want = "3 numbers" if ctx.dim == 3 else "2 or 3 numbers"
    if not isinstance(v, (list, tuple)):
        ctx.fail(key, f"expected an array of {want}, got {_describe(v)}")
    if len(v) not in sizes:
        ctx.fail(key, f"expected {want}, got {len(v)}")
    out = [_number(ctx, c, key, f"component {i}: ") for i, c in enumerate(v)]
    if len(out) == 2:
        out.append(0.0)
    if ctx.dim == 2 and planar and out[2] != 0.0:
        ctx.fail(key, f"z component must be 0 in 2D, got {_fmt(out[2])}")
    return tuple(out)


def _strlist(ctx, p: Param, v, key) -> tuple:
    if not isinstance(v, (list, tuple)):
        ctx.fail(key, f"expected an array of strings, got {_describe(v)}")
    seen = []
    for i, item in enumerate(v):
        if not isinstance(item, str):
            ctx.fail(key, f"entry {i}: expected a string, got {_describe(item)}")
        _check_choice(ctx, p, item, key, f"entry {i}: ")
        if ctx.dim == 2 and "z" in item:
            ctx.fail(key, f"entry {i}: {item!r} is not allowed in 2D")
        if item in seen:
            ctx.fail(key, f"duplicate entry {item!r}")
        seen.append(item)
    return tuple(seen)


def _identifier(ctx, name: str, key) -> None:
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name):
        ctx.fail(key, f"must be a valid USD identifier ([A-Za-z_][A-Za-z0-9_]*), got {name!r}")


def _section(ctx, data: dict, name: str, required=False) -> dict:
    if name not in data:
        if required:
            ctx.fail(name, f"missing required table [{name}]")
        return {}
    return _table(ctx, data[name], name)


def _array_of_tables(ctx, data: dict, name: str) -> list:
    v = data.get(name, [])
    if not isinstance(v, (list, tuple)):
        ctx.fail(name, f"expected an array of tables ([[{name}]]), got {_describe(v)}")
    return [_table(ctx, item, f"{name}[{i}]") for i, item in enumerate(v)]


def _check_box(ctx, lo, hi, key, what="min") -> None:
    """max > min on the axes of the dimension."""
    for a in range(ctx.dim):
        if hi[a] <= lo[a]:
            ctx.fail(f"{key}.max", f"must be > {what} on every axis, got {AXES[a]}: "
                                   f"max {_fmt(hi[a])} <= min {_fmt(lo[a])}")


# ---------------------------------------------------------------------------------------------
# Geometry


def _check_extent(ctx, block: FluidBlock, spacing: float, key) -> None:
    for a in range(ctx.dim):
        extent = block.max[a] - block.min[a]
        if extent < spacing * (1.0 - 1e-9):
            ctx.fail(key, f"empty fluid block: extent {_fmt(extent)} along {AXES[a]} is smaller than "
                          f"the particle spacing 2r = {_fmt(spacing)}")


def _keyframe_turn(a: dict, b: dict) -> float:
    """Rotation [deg] from keyframe a's pose to b's: the angle difference where both turn about one axis
    (or one does not turn), so 270 after 0 counts as 270; else the angle of the relative rotation."""
    ua, ub = (np.asarray(k["rotate_axis"], dtype=np.float64) for k in (a, b))
    if a["rotate_angle"] == 0 or b["rotate_angle"] == 0 or np.allclose(ua / np.linalg.norm(ua), ub / np.linalg.norm(ub)):
        return abs(b["rotate_angle"] - a["rotate_angle"])
    relative = axis_angle_matrix(ub, b["rotate_angle"]) @ axis_angle_matrix(ua, a["rotate_angle"]).T
    return float(np.degrees(np.linalg.norm(rotation_vector(relative))))


def _inside(box, outer, dim) -> bool:
    return all(box[0][a] >= outer[0][a] - TOL and box[1][a] <= outer[1][a] + TOL for a in range(dim))


def _overlaps(box, other, dim) -> bool:
    return all(min(box[1][a], other[1][a]) - max(box[0][a], other[0][a]) > TOL for a in range(dim))


def _check_resolution(ctx, radius: float, domain: DomainConfig) -> None:
    """The particle radius is representable: at least MIN_RADIUS and, with float32 positions, a spacing
    2r of at least POSITION_RESOLUTION times the largest domain coordinate [m]."""
    if radius < MIN_RADIUS:
        ctx.fail("simulation.particle_radius", f"must be >= {MIN_RADIUS:g} m, got {radius:g}")
    size = max(abs(c) for c in domain.min + domain.max)
    if 2.0 * radius < POSITION_RESOLUTION * size:
        ctx.fail("simulation.particle_radius", f"{radius:g} m is too small for a domain reaching {size:g} m: float32 "
                 f"positions need a spacing 2r >= {POSITION_RESOLUTION:g} x {size:g} m (r >= {0.5 * POSITION_RESOLUTION * size:g} m)")


def _check_geometry(ctx, domain: DomainConfig, blocks: list, walls: list) -> None:
    """Fluid inside the explicit domain, inside every container, outside every solid box; box-shaped
    fluid blocks do not overlap each other (mesh-shaped ones are checked particle by particle, model.py)."""
    dim = ctx.dim
    for i, b in enumerate(blocks):
        key, box = f"fluid_blocks[{i}]", (b.min, b.max)
        for j, other in enumerate(blocks[:i]):
            if b.mesh is None and other.mesh is None and _overlaps(box, (other.min, other.max), dim):
                ctx.fail(key, f"overlaps fluid_blocks[{j}]: block {_fmt_vec(b.min)}..{_fmt_vec(b.max)} and "
                              f"{_fmt_vec(other.min)}..{_fmt_vec(other.max)} would put particles on top of each other")
        if domain.explicit and not _inside(box, (domain.min, domain.max), dim):
            ctx.fail(key, f"outside the domain: block {_fmt_vec(b.min)}..{_fmt_vec(b.max)} is not inside "
                          f"domain {_fmt_vec(domain.min)}..{_fmt_vec(domain.max)}")
        for w in walls:
            if w.inside and not _inside(box, wall_inner_box(w, dim), dim):
                ctx.fail(key, f"overlaps wall {w.name!r} (outside its inner box "
                              f"{_fmt_vec(w.min)}..{_fmt_vec(w.max)})")
            if not w.inside and _overlaps(box, (w.min, w.max), dim):
                ctx.fail(key, f"intersects solid wall {w.name!r} (inside = false, box "
                              f"{_fmt_vec(w.min)}..{_fmt_vec(w.max)})")
