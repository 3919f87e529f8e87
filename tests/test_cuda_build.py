"""Every kernel module compiles for a CUDA GPU (sm_90 through NVRTC, which ships with warp-lang), so
the code the CPU tests run also builds for `cuda:N`, with no GPU or driver on the machine
(scripts/compile_cuda.py; about 10 s with an empty kernel cache). Skipped where this Warp build has
no NVRTC."""
import subprocess
import sys
from pathlib import Path

import pytest
import warp as wp

ROOT = Path(__file__).resolve().parents[1]


def nvrtc_archs():
    wp.init()
    from warp._src.context import runtime

    return getattr(runtime, "nvrtc_supported_archs", None) or set()


@pytest.mark.skipif(90 not in nvrtc_archs(), reason="this Warp build cannot compile for sm_90 (no NVRTC)")
def test_every_kernel_module_compiles_for_cuda(tmp_path, load_script):
    code = (f"import warp as wp; wp.config.kernel_cache_dir = {str(tmp_path)!r}; import runpy, sys; "
            f"sys.argv = ['compile_cuda.py', '--arch', '90']; runpy.run_path({str(ROOT / 'scripts' / 'compile_cuda.py')!r}, run_name='__main__')")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600, cwd=ROOT)
    lines = [line for line in result.stdout.splitlines() if line.startswith(("ok ", "FAIL "))]
    modules = load_script("compile_cuda").MODULES  # one line per kernel module the script knows
    assert len(modules) >= 13
    assert result.returncode == 0 and len(lines) == len(modules) and all(line.startswith("ok ") for line in lines), result.stdout + result.stderr
