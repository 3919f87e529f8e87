"""warpsph: SPH fluids on NVIDIA Warp with vorticity confinement and the micropolar model, USD output.

Public API:
    load_scene(path, overrides=None) -> Scene
    Simulation(scene, device="cpu")  .step() .run(end_time=None, output=None) .time
                                     .fluid_numpy() .set_fluid_numpy(velocity=...)

The names load lazily (on first use), so `warpsph.cli` starts without Warp or USD and installs its
signal handlers before they load.
"""
from .errors import OutputError, SceneError, SimulationError, WarpsphError

__version__ = "0.1.0"

_LAZY = {"Scene": "scene", "load_scene": "scene", "parse_scene": "scene", "Simulation": "simulation", "RunSummary": "simulation"}

__all__ = ["load_scene", "parse_scene", "Scene", "Simulation", "RunSummary", "WarpsphError", "SceneError", "SimulationError",
           "OutputError", "__version__"]


def __getattr__(name):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
