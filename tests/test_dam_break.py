"""Dam break: the 2D collapse of Martin & Moyce (1952) against their surge-front data, and 3D dam breaks
with both solvers staying finite and inside the container.

2D (scenes/dam_break_2d.toml): a column a = 0.25 m wide, H = 2a high against the back wall x = 0.
Front z: the farthest point where the fluid is at least 2 particles high, plus r (probes.surge_front);
T = t sqrt(2 g / a), Z = z / a. The simulated Z(T) is sampled after every step (full adaptive steps,
Simulation.step()) and compared at every reference point with T <= 3 of both series
(warpsph/data/martin_moyce_1952_front.csv, with its citation), at r = 0.005 m (1250 particles, a column of
25 x 50 particles).
"""
import math
from pathlib import Path

import numpy as np
import pytest

from warpsph.data import read_reference
from warpsph.probes import fit_time_shift, surge_front
from warpsph.scene import load_scene
from warpsph.simulation import Simulation

ROOT = Path(__file__).resolve().parents[1]
A = 0.25  # column width [m]
G = 9.81
T_MAX = 3.0
R2D = 0.005


def reference(t_max=T_MAX):
    ref = read_reference("martin_moyce_1952_front")
    assert list(ref) == ["series", "T", "Z"]
    t, z = ref["T"], ref["Z"]
    keep = t <= t_max
    return t[keep], z[keep]


def assert_inside(x, lo, hi, r, d):
    """Particle centres inside the container's inner box up to r (the particle's own radius; the first
    boundary layer sits about 1.2 r beyond the wall surface)."""
    assert np.all(np.isfinite(x))
    for a in range(d):
        assert x[:, a].min() >= lo[a] - r and x[:, a].max() <= hi[a] + r, ("xyz"[a], x[:, a].min(), x[:, a].max())


@pytest.fixture(scope="module")
def front_2d(device):
    end = T_MAX * 1.04 / math.sqrt(2 * G / A)  # a little past T = 3 so the last reference point interpolates
    scene = load_scene(ROOT / "scenes" / "dam_break_2d.toml",
                       overrides=[f"simulation.particle_radius={R2D}", f"simulation.end_time={end}"])
    sim = Simulation(scene, device=device)
    T, Z = [0.0], [surge_front(sim.state.position.numpy(), R2D) / A]
    while sim.time < end:
        sim.step()
        x = sim.state.position.numpy()
        T.append(sim.time * math.sqrt(2 * G / A))
        Z.append(surge_front(x, R2D) / A)
    t_ref, z_ref = reference()
    z_sim = np.interp(t_ref, T, Z)
    return dict(sim=sim, T=np.array(T), Z=np.array(Z), t_ref=t_ref, z_ref=z_ref, z_sim=z_sim,
                rel=(z_sim - z_ref) / z_ref)


def test_dam_break_2d_sane(front_2d):
    """Finite, inside the 2 m x 1 m tank, Z(0) = 1 (the column face at x = a), the front advances
    (Z never falls back by more than one spacing 2r / a: the thickness front moves in steps of a column
    2r wide), reaches Z > 2.5 by T = 2.5, and is never behind the data by more than 10 % nor ahead by more
    than 20 % before any shift (a guard against regressions and blow-ups)."""
    sim, T, Z, rel = front_2d["sim"], front_2d["T"], front_2d["Z"], front_2d["rel"]
    x = sim.fluid_numpy()["position"]
    assert_inside(x, (0.0, 0.0), (2.0, 1.0), R2D, 2)
    assert Z[0] == pytest.approx(1.0, abs=1e-6)
    assert np.all(np.diff(Z) >= -2 * R2D / A)
    assert np.interp(2.5, T, Z) > 2.5
    assert rel.min() >= -0.10 and rel.max() <= 0.20, np.round(rel, 3)


def test_dam_break_2d_front_matches_martin_moyce_after_the_release_delay(front_2d):
    """Martin & Moyce's clock starts while the gate is still being removed, so their front lags by a release
    delay dT. The front here is the farthest point where the fluid is at least 2 particles high
    (probes.surge_front). Fitting dT (least squares of the relative error over the points with T <= 3):
    dT lies in [0, 0.25] and every point is within 5 % of the data after the shift. Measured at r = 0.005:
    dT = 0.153, errors -4.6 .. +3.5 %; without the shift +1.4 .. +15.6 %."""
    t_ref, z_ref = reference(T_MAX)
    shift, rel = fit_time_shift(front_2d["T"], front_2d["Z"], t_ref, z_ref)
    assert len(rel) == 9  # the points of both series with T <= 3
    assert 0.0 <= shift <= 0.25, shift
    assert np.abs(rel).max() <= 0.05, " ".join(f"T={t:.3f}: {100 * e:+.1f}%" for t, e in zip(t_ref, rel))


@pytest.mark.parametrize("solver", ["dfsph", "wcsph"])
def test_dam_break_3d_stays_finite_and_inside(shipped_scene, device, solver):
    """3D dam break (1 m cube in the 4 x 3 x 1.5 m box), r = 0.1 m (125 particles), 0.5 s through
    Simulation.run: finite, inside the box, density error bounded (the run's own abort is at 20 %),
    and the column has collapsed: the front moved from x = -0.95 to beyond x = -0.5 (free fall of the
    1 m column gives a front speed of order sqrt(2 g H) ~ 4 m/s)."""
    scene = shipped_scene("dam_break", solver, ["simulation.particle_radius=0.1", "simulation.end_time=0.5"])
    sim = Simulation(scene, device=device)
    summary = sim.run()
    assert summary.simulated_time == pytest.approx(0.5)
    f = sim.fluid_numpy()
    x = f["position"]
    assert_inside(x, (-2.0, 0.0, -0.75), (2.0, 3.0, 0.75), 0.1, 3)
    assert np.all(np.isfinite(f["velocity"])) and np.all(np.isfinite(f["density"])) and np.all(np.isfinite(f["pressure"]))
    assert summary.max_density_error < 0.05
    assert x[:, 0].max() > -0.5
    assert np.linalg.norm(f["velocity"], axis=1).max() < 10.0


def test_peer_comparison_builds_the_same_column_for_splishsplash(load_script, tmp_path):
    """scripts/compare_dam_break_peer.py hands SPlisHSPlasH the scene's column: its fluid block, widened
    by r, fills the same lattice (centres r .. a - r: 25 x 50 at r = 0.005, as warpsph's 1250), the tank
    surface lies r outside warpsph's wall (where warpsph's first boundary layer sits), the kinematic
    viscosity acts on the walls too (no-slip), and the DFSPH tolerances are in percent (0.05 % = 0.0005).
    A scene the comparison cannot mirror (free-slip walls) is refused with a WarpsphError."""
    peer_scene = load_script("compare_dam_break_peer").peer_scene
    from warpsph.errors import WarpsphError

    r = R2D
    scene = load_scene(ROOT / "scenes" / "dam_break_2d.toml", overrides=[f"simulation.particle_radius={r}"])
    peer = peer_scene(scene, str(tmp_path))
    config, block, box = peer["Configuration"], peer["FluidBlocks"][0], peer["RigidBodies"][0]
    assert config["sim2D"] and config["particleRadius"] == r
    assert config["DFSPH"]["maxError"] == pytest.approx(0.05) and config["DFSPH"]["maxErrorV"] == pytest.approx(0.1)
    assert config["cflMaxTimeStepSize"] == scene.simulation.dt_max and config["cflFactor"] == pytest.approx(scene.simulation.cfl / 0.4)
    lo, hi = np.array(block["start"][:2]), np.array(block["end"][:2])
    np.testing.assert_allclose(lo, [-r, -r])
    np.testing.assert_allclose(hi, [A + r, 2 * A + r])
    centres = [np.arange(lo[k] + 2 * r, hi[k] - 2 * r + 1e-9, 2 * r) for k in range(2)]  # SPlisHSPlasH fills start + 2r .. end - 2r
    assert [len(c) for c in centres] == [25, 50]
    np.testing.assert_allclose(centres[0][[0, -1]], [r, A - r])
    centre, size = np.array(box["translation"][:2]), np.array(box["scale"][:2])
    np.testing.assert_allclose(centre - size / 2, [-r, -r])
    np.testing.assert_allclose(centre + size / 2, [2.0 + r, 1.0 + r])
    viscosity = peer["Materials"][0]["Standard viscosity"]
    assert viscosity["viscosity"] == viscosity["viscosityBoundary"] == scene.fluid.viscosity > 0
    free_slip = load_scene(ROOT / "scenes" / "dam_break_2d.toml", overrides=['walls[0].slip="free-slip"'])
    with pytest.raises(WarpsphError, match="no-slip"):
        peer_scene(free_slip, str(tmp_path))
