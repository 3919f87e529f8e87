#!/usr/bin/env python3
"""Import warpsph USD files into Blender (the `bpy` module) and print what Blender made of them.

For each file (a particle file of `warpsph run`, a surface layer of `warpsph surface`), in an empty
scene: bpy.ops.wm.usd_import, then every object with its type, its data (vertex / point / face
counts at two frames), its modifiers (a Mesh Sequence Cache for animated meshes and points), its constraints (a
Transform Cache for time-sampled transforms, with the world rotation at those frames),
and every material with its Principled BSDF inputs (Base Color, Alpha, IOR, Roughness) as Blender
converted them from UsdPreviewSurface. Needs bpy (Blender as a Python module; PyPI wheels for CPython
3.11, e.g. `python3.11 -m venv /tmp/bpyvenv && /tmp/bpyvenv/bin/pip install bpy`); warpsph itself
is not imported.

  /tmp/bpyvenv/bin/python scripts/check_blender_import.py RUN.usdc RUN.surface.usdc
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

bpy = None  # Blender's module, imported by main() after the arguments (--help works without it)


def _fmt(value) -> str:
    """A socket value as text: numbers to 3 decimals, vectors and colours as tuples."""
    try:
        return "(" + ", ".join(f"{float(x):.3f}" for x in value) + ")"
    except TypeError:
        return f"{float(value):.3f}" if isinstance(value, float) else str(value)


def _counts(obj, frame: int) -> str:
    """What an object's evaluated data holds at `frame` (modifiers and caches applied)."""
    bpy.context.scene.frame_set(frame)
    ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    data = ev.data
    if obj.type == "MESH":
        return f"{len(data.vertices)} vertices, {len(data.polygons)} faces"
    if obj.type == "POINTCLOUD":
        attrs = sorted(a.name for a in data.attributes if not a.name.startswith("."))
        return f"{len(data.points)} points, attributes {attrs}"
    return ""


def _world_rotation(obj, frame: int):
    """The object's evaluated world rotation at `frame`, XYZ Euler angles [degrees]."""
    bpy.context.scene.frame_set(frame)
    ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    return [math.degrees(a) for a in ev.matrix_world.to_euler()]


def _world_location(obj, frame: int):
    """The object's evaluated world location at `frame` [Blender units, m]."""
    bpy.context.scene.frame_set(frame)
    return tuple(obj.evaluated_get(bpy.context.evaluated_depsgraph_get()).matrix_world.translation)


def describe_objects(frames) -> None:
    """Print every object of the scene: type, data counts at `frames`, modifiers, materials."""
    for obj in sorted(bpy.data.objects, key=lambda o: o.name):
        parent = f" (parent {obj.parent.name})" if obj.parent else ""
        print(f"  object {obj.name!r}: {obj.type}{parent}")
        if obj.type in ("MESH", "POINTCLOUD"):
            for f in frames:
                print(f"    frame {f}: {_counts(obj, f)}")
        for m in obj.modifiers:
            extra = ""
            if m.type == "MESH_SEQUENCE_CACHE":
                extra = f" cache file {m.cache_file.filepath!r}, object path {m.object_path!r}, read {set(m.read_data)}"
            elif m.type == "NODES" and m.node_group is not None:
                extra = f" node group {m.node_group.name!r}"
            print(f"    modifier {m.name!r}: {m.type}{extra}")
        for c in obj.constraints:
            extra = f" cache file {c.cache_file.filepath!r}, object path {c.object_path!r}" if c.type == "TRANSFORM_CACHE" else ""
            print(f"    constraint {c.name!r}: {c.type}{extra}")
        if obj.animation_data is not None and obj.animation_data.action is not None:
            print(f"    animation: action {obj.animation_data.action.name!r}")
        if obj.constraints or (obj.animation_data is not None and obj.animation_data.action is not None):
            for f in frames:
                print(f"    frame {f}: world rotation (deg) {_fmt(_world_rotation(obj, f))}, "
                      f"location {_fmt(_world_location(obj, f))}")
        for slot in getattr(obj, "material_slots", []):
            print(f"    material slot: {slot.material.name if slot.material else None!r}")


def describe_materials() -> None:
    """Print every material's Principled BSDF inputs (what Blender made of UsdPreviewSurface)."""
    for mat in sorted(bpy.data.materials, key=lambda m: m.name):
        if mat.node_tree is None:
            print(f"  material {mat.name!r}: no nodes; diffuse {_fmt(mat.diffuse_color)}")
            continue
        bsdfs = [n for n in mat.node_tree.nodes if n.type == "BSDF_PRINCIPLED"]
        print(f"  material {mat.name!r}: nodes {sorted(n.type for n in mat.node_tree.nodes)}, "
              f"blend {getattr(mat, 'surface_render_method', getattr(mat, 'blend_method', '?'))}")
        for n in bsdfs:
            vals = []
            for name in ("Base Color", "Alpha", "IOR", "Roughness", "Transmission Weight", "Metallic"):
                sock = n.inputs.get(name)
                if sock is not None:
                    linked = " (linked)" if sock.is_linked else ""
                    vals.append(f"{name} {_fmt(sock.default_value)}{linked}")
            print("    Principled BSDF: " + ", ".join(vals))


def import_and_describe(path: Path, frames) -> None:
    """Import `path` into an empty scene and print what came in."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    result = bpy.ops.wm.usd_import(filepath=str(path))
    scene = bpy.context.scene
    print(f"{path.name}: usd_import {set(result)}; scene frames {scene.frame_start} to {scene.frame_end}, "
          f"{scene.render.fps} fps; {len(bpy.data.objects)} objects, {len(bpy.data.meshes)} meshes, "
          f"{len(getattr(bpy.data, 'pointclouds', []))} point clouds, {len(bpy.data.materials)} materials, "
          f"{len(bpy.data.cache_files)} cache files")
    describe_objects(frames)
    describe_materials()


def load_blender() -> None:
    """Import bpy (and mathutils); exit 2 with one line when this Python has no Blender module."""
    global bpy
    try:
        import bpy as _bpy
    except ImportError as e:
        print(f"{Path(__file__).name}: needs Blender's bpy module ({e}); e.g. python3.11 -m venv /tmp/bpyvenv && "
              "/tmp/bpyvenv/bin/pip install bpy", file=sys.stderr)
        raise SystemExit(2) from None
    bpy = _bpy


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="+", type=Path, help="warpsph USD files (particle file, surface layer)")
    ap.add_argument("--frames", type=int, nargs="+", default=[1, 20], help="frames to count the data at (default 1 20)")
    args = ap.parse_args(argv)
    load_blender()
    print(f"Blender {bpy.app.version_string}")
    for path in args.files:
        if not path.is_file():
            print(f"{path}: no such file", file=sys.stderr)
            return 2
        import_and_describe(path.resolve(), args.frames)
    return 0


if __name__ == "__main__":
    sys.exit(main())
