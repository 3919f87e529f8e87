"""The vortex comparison scripts: scripts/compare_box_vortex_peer.py (the Lamb-Oseen box vortex in warpsph
and SPlisHSPlasH) and scripts/compare_vortices_high_re.py (the high-Re cavity), on tiny inputs."""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from warpsph.errors import WarpsphError


def test_lamb_oseen_peaks_at_u_max_on_its_ring(load_script):
    """The initial field turns counter-clockwise about (0.5, 0.5), is 0 at the centre and peaks at
    U_MAX = 1 m/s on the ring rho = 1.1209 rc (nowhere faster)."""
    box = load_script("compare_box_vortex_peer")
    angle = np.linspace(0.0, 2.0 * math.pi, 16, endpoint=False)
    radii = np.linspace(0.0, 0.45, 91)
    for rho in (1.1209 * box.CORE, *radii):
        p = np.c_[0.5 + rho * np.cos(angle), 0.5 + rho * np.sin(angle), np.zeros_like(angle)]
        v = box.lamb_oseen(p)
        speed = np.linalg.norm(v, axis=1)
        assert np.all(speed <= box.U_MAX * (1 + 1e-6))
        if rho == 0.0:
            np.testing.assert_allclose(speed, 0.0, atol=1e-12)
        else:
            np.testing.assert_allclose(speed, speed[0], rtol=1e-12)  # axisymmetric
            assert np.all((p[:, 0] - 0.5) * v[:, 1] - (p[:, 1] - 0.5) * v[:, 0] > 0)  # counter-clockwise
    p = np.array([[0.5 + 1.1209 * box.CORE, 0.5, 0.0]])
    assert np.linalg.norm(box.lamb_oseen(p)) == pytest.approx(box.U_MAX, rel=1e-4)


def test_box_vortex_peer_fills_warpsph_lattice(load_script, tmp_path):
    """SPlisHSPlasH's fluid block (dense mode 0 fills start + 2r, start + 4r, ... up to end - 2r, then
    translates) gives exactly warpsph's lattice of the unit square at 10 x 10, the peer's box mesh lies
    2r outside it, both take the same micropolar coefficients (angular_xsph = viscosityOmega x
    inertiaInverse) and SPlisHSPlasH's cflFactor is warpsph's cfl / 0.4."""
    import warpsph
    from warpsph.scene.loading import parse_scene

    box = load_script("compare_box_vortex_peer")
    n, r = 10, 0.05
    sim = warpsph.Simulation(parse_scene(box.warpsph_scene(n, 0.01, True), "box.toml"))
    ours = sim.fluid_numpy()["position"][:, :2]
    peer = box.peer_scene(n, True, str(tmp_path))
    block, mesh, config = peer["FluidBlocks"][0], peer["RigidBodies"][0], peer["Configuration"]
    axes = [np.arange(block["start"][k] + 2 * r, block["end"][k] - 2 * r + 1e-9, 2 * r) + block["translation"][k] for k in range(2)]
    X, Y = np.meshgrid(*axes, indexing="ij")
    theirs = np.c_[X.ravel(), Y.ravel()]
    assert box.lattice_offset(ours, theirs) < 1e-6 and len(ours) == n * n
    assert box.lattice_offset(ours, theirs[1:]) == math.inf
    lo = np.array(mesh["translation"][:2]) - np.array(mesh["scale"][:2]) / 2
    np.testing.assert_allclose(lo, [-2 * r, -2 * r])
    assert config["sim2D"] and config["particleRadius"] == pytest.approx(r)
    assert config["cflFactor"] == pytest.approx(sim.scene.simulation.cfl / 0.4)
    mp = peer["Materials"][0]["Bender et al. 2017"]
    ours_mp = sim.scene.fluid.vorticity_options
    assert mp["vorticity"] == pytest.approx(box.MICROPOLAR["nu_t"])
    assert "viscosityBoundary" not in peer["Materials"][0]["Standard viscosity"]
    assert sim.scene.walls[0].slip == "free-slip"
    assert ours_mp["angular_xsph"] == pytest.approx(mp["viscosityOmega"] * mp["inertiaInverse"])


def test_high_re_saved_runs_load_back_and_are_checked(load_script, tmp_path):
    """compare_vortices_high_re.py --save writes each method's figures and series; --load reads them back
    equal, refuses a run saved at another --end-time or --n, and logs the run's own arguments."""
    cav = load_script("compare_vortices_high_re")
    row = {"name": "micropolar nu_t 0.005", "ke": 1.5, "enstrophy": 40.0, "ke_mean": 1.2, "enstrophy_mean": 42.0,
           "cores": 7, "grid": np.linspace(0.05, 0.95, 10), "omega": np.arange(100.0).reshape(10, 10), "wall": 3.0,
           "steps": 12, "time": np.array([0.0, 0.5, 1.0]), "ke_series": np.array([0.0, 1.0, 1.5]),
           "enstrophy_series": np.array([8.0, 30.0, 40.0])}
    cav.save_run(tmp_path, row)
    back = cav.load_run(tmp_path / "micropolar_nu_t_0.005.npz")
    assert back["name"] == row["name"] and back["cores"] == 7 and back["ke_mean"] == 1.2
    np.testing.assert_array_equal(back["omega"], row["omega"])
    np.testing.assert_array_equal(back["enstrophy_series"], row["enstrophy_series"])
    assert cav.check_loaded(back, SimpleNamespace(n=10, end_time=1.0, load=str(tmp_path))) is back
    with pytest.raises(WarpsphError, match="t = 1 s"):
        cav.check_loaded(back, SimpleNamespace(n=10, end_time=4.0, load=str(tmp_path)))
    with pytest.raises(WarpsphError, match="10 x 10"):
        cav.check_loaded(back, SimpleNamespace(n=20, end_time=1.0, load=str(tmp_path)))
    assert cav.run_arguments(["--n", "200", "--load", "d", "--csv", "x.csv"]) == ["--n", "200", "--csv", "x.csv"]
    assert cav.run_arguments(["--load=d", "--n", "2"]) == ["--n", "2"]


def test_high_re_vortex_regions_are_four_connected(load_script):
    """label_regions: diagonal neighbours are separate regions, a plus sign is one."""
    cav = load_script("compare_vortices_high_re")
    diag = np.eye(4, dtype=bool)
    assert sorted(cav.label_regions(diag)) == [1, 1, 1, 1]
    plus = np.zeros((5, 5), dtype=bool)
    plus[2, :] = plus[:, 2] = True
    assert cav.label_regions(plus) == [9]
