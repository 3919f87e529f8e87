"""scripts/cavity_reference_fd.py: the finite-difference cavity reference that validate_cavity.py --fd-reference uses."""
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("scipy")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
from cavity_reference_fd import solve_cavity  # noqa: E402


def test_stokes_limit_converges_at_second_order_to_the_biharmonic_value():
    """Re -> 0 (Re = 0.01): the Stokes cavity, psi_min = -0.1000 at (0.500, 0.764) (biharmonic solutions).
    The scheme is second order in the grid step d: psi(0.5, 0.75), a node of every grid, changes from the
    16 to the 32 and from the 32 to the 64 grid in the ratio 4 (within 3..5; measured 4.6); at 64 x 64
    psi_min is within 3e-4 of -0.1000 (measured -0.10002) and within one cell of (0.5, 0.764); the problem
    is linear, so Picard stops after a few iterations."""
    at_node = {}
    for n in (16, 32, 64):
        psi, _, _, iterations = solve_cavity(n, 0.01)
        at_node[n] = psi[n // 2, 3 * n // 4]
    ratio = (at_node[16] - at_node[32]) / (at_node[32] - at_node[64])
    assert 3.0 < ratio < 5.0, ratio
    assert iterations <= 5, iterations
    k = np.unravel_index(np.argmin(psi), psi.shape)
    assert abs(psi[k] + 0.1000) < 3e-4, psi[k]
    assert np.all(np.abs(np.array(k) / 64 - [0.5, 0.764]) <= 1 / 64 + 1e-12), k


def test_re100_primary_vortex_against_ghia():
    """Re = 100 at 64 x 64: psi_min within 1 % of Ghia, Ghia & Shin (1982), -0.1034 at (0.617, 0.734), its
    centre within one cell (measured: -0.10272 at (0.609, 0.734); 128 x 128: -0.10332)."""
    psi, _, _, _ = solve_cavity(64, 100.0)
    k = np.unravel_index(np.argmin(psi), psi.shape)
    assert abs(psi[k] / -0.1034 - 1.0) < 0.01, psi[k]
    assert np.all(np.abs(np.array(k) / 64 - [0.617, 0.734]) <= 1 / 64 + 1e-12), k
