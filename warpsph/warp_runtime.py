"""Warp's runtime, started quietly: warpsph's own output stays the only output of a run."""
from __future__ import annotations

import os
import sys
import tempfile

CUDA_DRIVER_NOTICE = b"Warp CUDA warning: Could not find or load the NVIDIA CUDA driver"
"""What Warp's native library prints on stderr at start-up on a machine without a CUDA driver. CPU runs
do not need a driver, and a CUDA device asked for is reported by Simulation (`--device`) instead."""


def resolve_device(name: str, cuda_devices=None) -> str:
    """A --device value as a Warp device name: "auto" -> the first CUDA device ("cuda:0") if there is one,
    else "cpu"; any other name is returned as it is (Simulation and the renderers check it).
    `cuda_devices`: the CUDA device names to choose from (default: Warp's, wp.get_cuda_devices())."""
    if name != "auto":
        return name
    if cuda_devices is None:
        import warp as wp

        init()
        cuda_devices = [str(d) for d in wp.get_cuda_devices()]
    return str(cuda_devices[0]) if len(cuda_devices) else "cpu"


def usable_device(name: str) -> str:
    """`resolve_device(name)`, checked by Warp: a name Warp cannot use is a one-line WarpsphError (--device)."""
    import warp as wp

    from .errors import WarpsphError

    device = resolve_device(name)
    init()
    try:
        return str(wp.get_device(device))
    except Exception as e:  # warp raises plain RuntimeError/ValueError for unknown devices
        reason = " ".join(str(e).split())
        raise WarpsphError(f"--device: cannot use device '{device}': {reason}") from None


def init() -> None:
    """wp.init() without the native CUDA-driver notice; any other native output of the start-up is
    passed on to stderr. A no-op once Warp is initialised."""
    import warp as wp
    from warp._src import context

    if getattr(context, "runtime", None) is not None:
        return
    with _native_stderr_filtered(CUDA_DRIVER_NOTICE):
        wp.init()


class _native_stderr_filtered:
    """Route file descriptor 2 to a temporary file for the block, then copy to stderr every line that
    does not start with `prefix` (native libraries write there directly, below Python's sys.stderr)."""

    def __init__(self, prefix: bytes):
        self.prefix = prefix

    def __enter__(self):
        try:
            sys.stderr.flush()
            self.saved = os.dup(2)
            self.tmp = tempfile.TemporaryFile()
            os.dup2(self.tmp.fileno(), 2)
        except (OSError, ValueError, AttributeError):  # no fd 2 (embedded interpreters): leave it alone
            self.saved = None
        return self

    def __exit__(self, *exc):
        if self.saved is None:
            return False
        os.dup2(self.saved, 2)
        os.close(self.saved)
        self.tmp.seek(0)
        kept = [line for line in self.tmp.read().splitlines(keepends=True) if not line.startswith(self.prefix)]
        self.tmp.close()
        if kept:
            os.write(2, b"".join(kept))
        return False
