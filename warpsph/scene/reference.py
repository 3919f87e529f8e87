"""The generated scene reference (docs/scenes.md, via scripts/update_readme.py): every section and
key from the schema's `Param` tables and the solvers' and vorticity methods' `PARAMETERS`."""
from __future__ import annotations

import json

from ..forces import VORTICITY_METHODS
from ..solvers import SOLVERS
from .schema import KEYFRAME, SECTIONS, SURFACE
from .validation import _fmt, _range_text


_DEFAULT_TEXT = {("domain", "min"): "computed", ("domain", "max"): "computed",
                 ("walls", "faces"): "all faces of the dimension", ("obstacles", "mesh"): "one of mesh, primitive",
                 ("obstacles", "primitive"): "one of mesh, primitive", ("obstacles", "rotate_euler"): "none",
                 **{("obstacles", d): "per primitive" for d in ("size", "radius", "height", "major_radius", "minor_radius")}}


def _toml(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml(c) for c in v) + "]"
    return _fmt(v)


def _md_table(section: str, params) -> list:
    rows = ["| key | type | default | range | unit | meaning |", "|---|---|---|---|---|---|"]
    for p in params:
        default = _DEFAULT_TEXT.get((section, p.name)) or ("required" if p.default is None else f"`{_toml(p.default)}`")
        rng = ", ".join(f"`{_toml(c)}`" for c in p.choices) if p.choices else _range_text(p)
        cells = [f"`{p.name}`", p.kind, default, rng, p.unit, p.doc]
        rows.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    return rows + [""]


_SECTION_NOTES = {
    "simulation": "Required. Vectors: 3 numbers in 3D; 2 or 3 in 2D (z = 0).",
    "domain": "Optional. Absent min/max: bounding box of walls and fluid blocks, padded by "
              "(layers + 1) x 2r per side (no z padding in 2D).",
    "solver": "Optional. The remaining keys are the chosen solver's options (below).",
    "fluid": "Required. Options of a vorticity method go in `[fluid.<method>]` (below).",
    "fluid_blocks": "Array of tables, at least one. Each must lie inside the domain and every "
                    "container, and outside every solid box.",
    "walls": "Array of tables, optional.",
    "obstacles": "Array of tables, optional, 3D scenes. A mesh file or a primitive, scaled, rotated, then translated; "
                 "sampled on its surface (spacing about r, no holes wider than the spacing). Fluid lattice points inside a "
                 "solid obstacle or closer than 2r to its samples (where the fluid would start compressed) are left out (outside a closed container mesh too).",
    "output": "Optional.",
}


def scene_reference() -> str:
    """Markdown reference of every scene section and key, generated from the validation tables."""
    out = ["# Scene file reference", ""]
    for name, params in SECTIONS.items():
        header = f"[[{name}]]" if name in ("fluid_blocks", "walls", "obstacles") else f"[{name}]"
        out += [f"## `{header}`", "", _SECTION_NOTES[name], ""] + _md_table(name, params)
        if name == "obstacles":
            out += ["### `[[obstacles.keyframes]]`", "", "Keyframed motion instead of constant velocities: poses "
                    "relative to the placed shape, interpolated linearly (offsets) and by slerp (rotations); the "
                    "obstacle holds the first pose before it and the last after it. At least two keys.", ""]
            out += _md_table("obstacles.keyframes", KEYFRAME)
        if name == "output":
            out += ["### `[output.surface]`", "", "Surface reconstruction by `warpsph surface` (pysplashsurf, the "
                    "`surface` extra; docs/surfaces.md). The particle file records this table, so `warpsph surface "
                    "RUN.usdc` uses it; the command's flags override it.", ""]
            out += _md_table("output.surface", SURFACE)
    for name, cls in SOLVERS.items():
        out += [f"### `[solver]` name = \"{name}\"", "", (cls.__doc__ or "").strip(), ""]
        out += _md_table("solver", cls.PARAMETERS) if cls.PARAMETERS else ["No options.", ""]
    for name, cls in VORTICITY_METHODS.items():
        out += [f"### `[fluid.{name}]`", "", (cls.__doc__ or "").strip(), ""]
        out += _md_table(f"fluid.{name}", cls.PARAMETERS) if cls.PARAMETERS else ["No options.", ""]
    return "\n".join(out)
