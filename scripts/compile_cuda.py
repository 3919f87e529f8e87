#!/usr/bin/env python3
"""Compile every warpsph kernel module for a CUDA architecture ahead of time, without a GPU.

Warp compiles CUDA kernels with NVRTC, which ships with warp-lang, so a machine without a GPU or a
CUDA driver can still check that the kernels build for `cuda:N` (the test suite runs on the CPU):

  python scripts/compile_cuda.py --arch 90      # sm_90 (H100); 80 = A100, 89 = L40/RTX 4090

Prints one line per module and exits with status 1 if any module fails to compile or leaves a
generic kernel uncompiled for want of overloads.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import warp as wp  # noqa: E402

MODULES = ["warpsph.sph", "warpsph.neighbors", "warpsph.model", "warpsph.solvers.common", "warpsph.solvers.dfsph",
           "warpsph.solvers.wcsph", "warpsph.forces.viscosity_standard", "warpsph.forces.viscosity_consistent",
           "warpsph.forces.confinement", "warpsph.forces.micropolar", "warpsph.shifting", "warpsph.boundary.volumes",
           "warpsph.boundary.motion_kernel", "warpsph.boundary.wall_velocity"]
"""Every module that defines Warp kernels (forces/viscosity.py defines none: its wall velocities live in
boundary/wall_velocity.py)."""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--arch", type=int, nargs="+", default=[90], help="CUDA compute capabilities, e.g. 80 86 90")
    a = ap.parse_args()
    wp.config.quiet = True
    wp.init()
    import warpsph.simulation  # noqa: F401  (imports every kernel module)

    failed = 0
    with tempfile.TemporaryDirectory() as out:
        for name in MODULES:
            t0 = time.perf_counter()
            try:
                module = wp.get_module(name)
                skipped = [key for key, k in module.kernels.items() if k.is_generic and not k.overloads]
                if skipped:  # AOT compilation leaves a generic kernel without overloads out: declare them (wp.overload)
                    raise RuntimeError(f"generic kernels without overloads would not be compiled: {', '.join(skipped)}")
                wp.compile_aot_module(name, arch=a.arch, module_dir=out)
            except Exception as e:  # report every module, then fail
                failed += 1
                print(f"FAIL {name}: {type(e).__name__}: {e}", flush=True)
                continue
            print(f"ok   {name} (sm_{'/'.join(map(str, a.arch))}, {time.perf_counter() - t0:.1f} s)", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
