"""Materials and colours of the USD output: UsdPreviewSurface looks under ``/World/Looks`` (water for
the fluid and the surface mesh, glass for containers, matte for solid walls and obstacles) and the
colour map of ``color_by`` (per-particle displayColor by speed or a scalar primvar)."""

from __future__ import annotations

import numpy as np
from pxr import Gf, Sdf, UsdGeom, UsdShade

__all__ = ["MATERIALS", "define_materials", "bind_material", "colormap"]

_GREY = Gf.Vec3f(0.5, 0.5, 0.5)
_CONTAINER_OPACITY = 0.3

MATERIALS = {
    # name: UsdPreviewSurface inputs. Water: clear, tinted blue, IOR 1.33 (UsdPreviewSurface has no
    # transmission input: a low opacity is how Blender, usdview (Storm) and Omniverse show it see-through)
    "water": {"diffuseColor": (0.55, 0.75, 0.95), "opacity": 0.35, "ior": 1.33, "roughness": 0.02,
              "metallic": 0.0, "specularColor": (1.0, 1.0, 1.0), "useSpecularWorkflow": 0},
    "glass": {"diffuseColor": (0.85, 0.9, 0.92), "opacity": 0.2, "ior": 1.5, "roughness": 0.05, "metallic": 0.0},
    "matte": {"diffuseColor": (0.6, 0.6, 0.6), "opacity": 1.0, "ior": 1.5, "roughness": 0.8, "metallic": 0.0},
}
"""UsdPreviewSurface inputs of the materials under /World/Looks: water (fluid points, surface mesh),
glass (containers: walls and meshes holding fluid inside), matte (solid walls and obstacles)."""


def define_materials(stage) -> dict:
    """Define /World/Looks/{Water,Glass,Matte} (UsdPreviewSurface) on `stage`; name -> UsdShade.Material."""
    UsdGeom.Scope.Define(stage, "/World/Looks")
    out = {}
    for name, inputs in MATERIALS.items():
        path = f"/World/Looks/{name.capitalize()}"
        mat = UsdShade.Material.Define(stage, path)
        shader = UsdShade.Shader.Define(stage, path + "/PreviewSurface")
        shader.CreateIdAttr("UsdPreviewSurface")
        for key, value in inputs.items():
            if isinstance(value, tuple):
                shader.CreateInput(key, Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(*value))
            elif isinstance(value, int):
                shader.CreateInput(key, Sdf.ValueTypeNames.Int).Set(value)
            else:
                shader.CreateInput(key, Sdf.ValueTypeNames.Float).Set(float(value))
        mat.CreateSurfaceOutput().ConnectToSource(shader.ConnectableAPI(), "surface")
        out[name] = mat
    return out


def bind_material(prim, material) -> None:
    """Bind `material` to `prim` (UsdShade.MaterialBindingAPI, applied)."""
    UsdShade.MaterialBindingAPI.Apply(prim).Bind(material)


def colormap(values, vmax: float) -> np.ndarray:
    """Blue -> cyan -> yellow -> red colours (N, 3) for values (N,) on [0, vmax] (clamped)."""
    x = np.clip(np.asarray(values, dtype=np.float64) / max(float(vmax), 1e-30), 0.0, 1.0)
    stops = np.array([[0.1, 0.25, 0.9], [0.1, 0.85, 0.95], [0.95, 0.9, 0.15], [0.9, 0.15, 0.1]])
    s = x * (len(stops) - 1)
    i = np.minimum(s.astype(int), len(stops) - 2)
    w = (s - i)[:, None]
    return ((1 - w) * stops[i] + w * stops[i + 1]).astype(np.float32)
