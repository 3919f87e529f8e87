"""Scene files: schema (dataclasses), TOML loading, `--set` overrides and validation.

Every section is declared once as a tuple of `Param` (params.py); validation, defaults and
`scene_reference()` all read these tables and the solver / vorticity registries. Every problem is a
one-line `SceneError(path, key_path, reason)`, raised at the first error found.

Modules, each importing only those before it: `schema` (the `Param` tables and the dataclasses),
`validation` (value, key and geometry checks), `overrides` (`--set`), `loading` (`load_scene`,
`parse_scene`, the section parsers), `reference` (`scene_reference()`, docs/scenes.md). This package
re-exports their public names, so `from warpsph.scene import X` works for each of them.
"""
from .schema import (AXES, DOMAIN, FACES, FLUID_BLOCK, KEYFRAME, MATERIAL, MIN_RADIUS, OBSTACLE, OUTPUT,
                     PLACED_MESH, PLACED_OPTIONAL, POSITION_RESOLUTION, RESERVED_PRIMS, SECTIONS, SIMULATION,
                     SOLVER, SURFACE, TOL, WALL, DomainConfig, FluidBlock, MaterialConfig, ObstacleConfig,
                     OutputConfig, Scene, SimulationConfig, SolverConfig, WallConfig, wall_inner_box)
from .overrides import _parse_value, _split_key, apply_overrides  # noqa: F401 (wedge.py: the private two)
from .loading import load_scene, parse_scene
from .reference import _toml, scene_reference  # noqa: F401 (wedge.py: _toml)

__all__ = ["Scene", "SimulationConfig", "DomainConfig", "SolverConfig", "MaterialConfig", "FluidBlock",
           "WallConfig", "OutputConfig", "SURFACE", "load_scene", "parse_scene", "apply_overrides", "scene_reference",
           "wall_inner_box", "SECTIONS"]
