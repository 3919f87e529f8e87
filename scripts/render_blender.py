#!/usr/bin/env python3
"""A beauty render of one frame of a warpsph surface layer (or particle file) with Blender's Cycles.

Imports the file with bpy.ops.wm.usd_import (the materials come in as Principled BSDF), hides the
particles when a surface mesh came in, adds a sun, a sky-grey world and a floor plane, and frames
the walls, obstacles and fluid like `warpsph preview` (40 degrees field of view, looking down at
about 30 degrees). Cycles on the CPU, few samples: a check that the files render, not a production
set-up. Needs bpy only (Blender as a Python module, e.g. `pip install bpy` in a CPython 3.11 venv).

  /tmp/bpyvenv/bin/python scripts/render_blender.py RUN.surface.usdc --frame 20 -o beauty.png
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

bpy = Vector = None  # Blender's modules, imported by main() after the arguments (--help works without them)

FOV_DEG = 40.0
VIEW_DIR = (0.55, -1.0, 0.55)  # warpsph preview's (0.55, 0.55, 1) in Blender's z-up axes


def scene_box(objects):
    """(lo, hi) world-space corners of the objects' evaluated bounding boxes (Blender units = m)."""
    lo, hi = Vector((math.inf,) * 3), Vector((-math.inf,) * 3)
    deps = bpy.context.evaluated_depsgraph_get()
    for obj in objects:
        ev = obj.evaluated_get(deps)
        for corner in ev.bound_box:
            p = ev.matrix_world @ Vector(corner)
            lo, hi = Vector(map(min, lo, p)), Vector(map(max, hi, p))
    return lo, hi


def add_camera(lo, hi, width, height):
    """A camera whose view holds the box's bounding sphere."""
    centre, radius = (lo + hi) / 2, max((hi - lo).length / 2, 1e-6)
    back = Vector(VIEW_DIR).normalized()
    half = math.radians(FOV_DEG) / 2 * min(1.0, width / height)
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    cam.data.sensor_fit = "VERTICAL"
    cam.data.angle = math.radians(FOV_DEG)
    cam.location = centre + back * (radius / math.sin(half) * 1.02)
    cam.rotation_euler = (-back).to_track_quat("-Z", "Y").to_euler()
    bpy.context.scene.collection.objects.link(cam)
    bpy.context.scene.camera = cam


def add_lights_and_floor(lo, hi):
    """A sun from above the camera's side, a light grey world, a matte floor plane just under the box."""
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    sun.data.energy = 3.0
    sun.rotation_euler = (math.radians(40), math.radians(20), math.radians(30))
    bpy.context.scene.collection.objects.link(sun)
    world = bpy.data.worlds.new("World") if bpy.context.scene.world is None else bpy.context.scene.world
    bpy.context.scene.world = world
    world.color = (0.7, 0.75, 0.8)
    if world.node_tree is not None:
        bg = world.node_tree.nodes.get("Background")
        if bg is not None:
            bg.inputs["Color"].default_value = (0.7, 0.75, 0.8, 1.0)
            bg.inputs["Strength"].default_value = 0.8
    size = max(hi.x - lo.x, hi.y - lo.y) * 1.7
    bpy.ops.mesh.primitive_plane_add(size=size, location=((lo.x + hi.x) / 2, (lo.y + hi.y) / 2, lo.z - 1e-3))
    floor = bpy.context.active_object
    mat = bpy.data.materials.new("Floor")
    mat.diffuse_color = (0.6, 0.6, 0.6, 1.0)
    floor.data.materials.append(mat)


def load_blender() -> None:
    """Import bpy (and mathutils); exit 2 with one line when this Python has no Blender module."""
    global bpy, Vector
    try:
        import bpy as _bpy
        from mathutils import Vector as _Vector
    except ImportError as e:
        print(f"{Path(__file__).name}: needs Blender's bpy module ({e}); e.g. python3.11 -m venv /tmp/bpyvenv && "
              "/tmp/bpyvenv/bin/pip install bpy", file=sys.stderr)
        raise SystemExit(2) from None
    bpy, Vector = _bpy, _Vector


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("input", type=Path, help="surface layer (RUN.surface.usdc) or particle file")
    ap.add_argument("--frame", type=int, default=1, help="frame number (default 1)")
    ap.add_argument("--output", "-o", type=Path, required=True, help="PNG to write (replaced)")
    ap.add_argument("--samples", type=int, default=16, help="Cycles samples per pixel (default 16)")
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    args = ap.parse_args(argv)
    load_blender()
    t0 = time.perf_counter()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.wm.usd_import(filepath=str(args.input.resolve()))
    scene = bpy.context.scene
    scene.frame_set(args.frame)
    has_surface = any(o.type == "MESH" and o.name.endswith("Surface") for o in bpy.data.objects)
    for obj in bpy.data.objects:
        if obj.type == "POINTCLOUD" and has_surface:
            obj.hide_render = True
    shown = [o for o in bpy.data.objects if o.type in ("MESH", "POINTCLOUD") and not o.hide_render]
    lo, hi = scene_box(shown)
    add_camera(lo, hi, args.width, args.height)
    add_lights_and_floor(lo, hi)
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = args.samples
    scene.cycles.use_denoising = False
    scene.render.resolution_x, scene.render.resolution_y = args.width, args.height
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.render.filepath = str(args.output.resolve())
    bpy.ops.render.render(write_still=True)
    print(f"render_blender: frame {args.frame} of {args.input.name}, {args.width} x {args.height}, "
          f"{args.samples} samples, Cycles CPU, in {time.perf_counter() - t0:.1f} s; wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
