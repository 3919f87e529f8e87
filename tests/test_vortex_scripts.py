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
    translates) gives exactly warpsph's lattice of the unit square at 10 x 10, both take the same
    micropolar coefficients (angular_xsph = viscosityOmega x inertiaInverse) and SPlisHSPlasH's cflFactor
    is warpsph's cfl / 0.4. Its walls: by default Akinci boundary particles read from WALLS_FILE, placed
    as read; the volume map's box lies 2r outside the lattice."""
    import warpsph
    from warpsph.scene.loading import parse_scene

    box = load_script("compare_box_vortex_peer")
    n, r = 10, 0.05
    sim = warpsph.Simulation(parse_scene(box.warpsph_scene(n, 0.01, True), "box.toml"))
    ours = sim.fluid_numpy()["position"][:, :2]
    peer = box.peer_scene(n, True, str(tmp_path))
    block, config = peer["FluidBlocks"][0], peer["Configuration"]
    axes = [np.arange(block["start"][k] + 2 * r, block["end"][k] - 2 * r + 1e-9, 2 * r) + block["translation"][k] for k in range(2)]
    X, Y = np.meshgrid(*axes, indexing="ij")
    theirs = np.c_[X.ravel(), Y.ravel()]
    assert box.lattice_offset(ours, theirs) < 1e-6 and len(ours) == n * n
    assert box.lattice_offset(ours, theirs[1:]) == math.inf
    walls = peer["RigidBodies"][0]
    assert config["boundaryHandlingMethod"] == 0 and walls["particleFile"] == box.WALLS_FILE  # Akinci 2012
    assert walls["translation"] == [0, 0, 0] and walls["scale"] == [1, 1, 1]
    vmap = box.peer_scene(n, True, str(tmp_path), boundary="volume-map")
    mesh = vmap["RigidBodies"][0]
    assert vmap["Configuration"]["boundaryHandlingMethod"] == 2 and "particleFile" not in mesh
    lo = np.array(mesh["translation"][:2]) - np.array(mesh["scale"][:2]) / 2
    np.testing.assert_allclose(lo, [-2 * r, -2 * r])
    with pytest.raises(ValueError, match="boundary"):
        box.peer_scene(n, True, str(tmp_path), boundary="mesh")
    assert config["sim2D"] and config["particleRadius"] == pytest.approx(r)
    assert config["cflFactor"] == pytest.approx(sim.scene.simulation.cfl / 0.4)
    mp = peer["Materials"][0]["Bender et al. 2017"]
    ours_mp = sim.scene.fluid.vorticity_options
    assert mp["vorticity"] == pytest.approx(box.MICROPOLAR["nu_t"])
    assert "viscosityBoundary" not in peer["Materials"][0]["Standard viscosity"]
    assert sim.scene.walls[0].slip == "free-slip"
    assert ours_mp["angular_xsph"] == pytest.approx(mp["viscosityOmega"] * mp["inertiaInverse"])


def test_box_vortex_walls_file_holds_warpsph_wall_particles(load_script, tmp_path):
    """The peer's boundary particles are warpsph's own wall particles (2 square rings, the first
    wall_offset(2r, 2, 2) outside the unit box, the second 2r farther, spacing 2r: (n + 4)^2 - n^2 of them),
    written in the bgeo V5 layout Partio reads: the header (magic "Bgeo", 'V', version 5, the point count,
    no primitives, groups or extra attributes), then x, y, z, w = 1 per point as big-endian float32, then
    the 2-byte trailer."""
    import struct

    from warpsph.boundary.lattice import wall_offset

    box = load_script("compare_box_vortex_peer")
    n, r = 10, 0.05
    walls = box.wall_particles(n)
    assert len(walls) == (n + 4) ** 2 - n * n
    ring = np.abs(walls[:, :2] - 0.5).max(axis=1)  # half the side of each particle's square ring
    first = 0.5 + wall_offset(2 * r, 2, 2)
    np.testing.assert_allclose(np.unique(np.round(ring, 6)), [first, first + 2 * r], atol=1e-6)
    np.testing.assert_array_equal(walls[:, 2], 0.0)
    path = tmp_path / box.WALLS_FILE
    box.write_bgeo(str(path), walls)
    data = path.read_bytes()
    assert data[:5] == b"BgeoV" and len(data) == 5 + 4 * 9 + 16 * len(walls) + 2
    version, points, prims, point_groups, prim_groups, point_attribs, vertex_attribs, prim_attribs, attribs = struct.unpack(">9i", data[5:41])
    assert (version, points) == (5, len(walls)) and prims == point_groups == prim_groups == point_attribs == vertex_attribs == prim_attribs == attribs == 0
    back = np.array(struct.unpack(f">{4 * len(walls)}f", data[41:41 + 16 * len(walls)])).reshape(-1, 4)
    np.testing.assert_allclose(back[:, :3], walls, atol=1e-7)
    assert np.all(back[:, 3] == 1.0) and data[-2:] == b"\x00\xff"


def test_box_vortex_curves_on_one_grid_and_the_published_method(load_script):
    """ke_on_grid interpolates (t, KE) samples taken at the first step past each multiple of
    SAMPLE_INTERVAL linearly onto the multiples themselves (exact for a KE linear in t), normalised by
    KE(0); PUBLISHED_METHOD switches warpsph's solves to plain kernel gradients and SPlisHSPlasH's Jacobi
    weight 0.5, its particle mass to rho0 (2r)^2, and nothing else; the vortex of a smaller core keeps its
    peak speed (Gamma proportional to rc)."""
    from warpsph.scene.loading import parse_scene
    from warpsph.scene.overrides import apply_overrides

    box = load_script("compare_box_vortex_peer")
    t = np.array([0.0, 0.1013, 0.2021, 0.3008])
    curve = np.c_[t, 10.0 - 5.0 * t]
    np.testing.assert_allclose(box.ke_on_grid(curve, 10.0, 0.3), 1.0 - 0.5 * np.array([0.0, 0.1, 0.2, 0.3]), atol=1e-12)
    base = box.warpsph_scene(10, 0.01, True)
    published = parse_scene(apply_overrides(base, list(box.PUBLISHED_METHOD), "box.toml"), "box.toml")
    default = parse_scene(base, "box.toml")
    changed = {"gradient_correction": (True, False), "relaxation": (1.0, 0.5)}
    for key, (ours, theirs) in changed.items():
        assert default.solver.options[key] == ours and published.solver.options[key] == theirs
    assert {k: v for k, v in published.solver.options.items() if k not in changed} == \
        {k: v for k, v in default.solver.options.items() if k not in changed}
    assert (default.fluid.particle_mass, published.fluid.particle_mass) == ("rest_lattice", "spacing_volume")
    assert published.to_dict()["fluid"] == {**default.to_dict()["fluid"], "particle_mass": "spacing_volume"}
    assert box.circulation(0.05) == pytest.approx(box.circulation(0.1) / 2)
    p = np.array([[0.5 + 1.1209 * 0.05, 0.5, 0.0]])
    assert np.linalg.norm(box.lamb_oseen(p, 0.05)) == pytest.approx(box.U_MAX, rel=1e-4)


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


# SPlisHSPlasH 2.19's KE(t) / KE(0) at t = 0.1, 0.2, ..., 0.5 s of the box vortex (rc = 0.1 m) at 35 x 35,
# its walls warpsph's wall particles, printed by
#   python scripts/compare_box_vortex_peer.py --n 35 --end-time 0.5 --published
PEER_BOX_VORTEX_35 = {"classical": [0.848, 0.675, 0.573, 0.521, 0.475], "micropolar": [0.849, 0.680, 0.584, 0.536, 0.496]}


def test_box_vortex_published_method_follows_splishsplash(load_script):
    """warpsph run as PUBLISHED_METHOD (plain kernel gradients, SPlisHSPlasH's particle mass and Jacobi
    weight) follows SPlisHSPlasH's stored KE(t) / KE(0) of the 35 x 35 box vortex over its first 0.5 s
    within 0.01 for classical SPH and the micropolar model, and the micropolar gain KE_micropolar -
    KE_classical at 0.5 s within 0.005. The tolerance is warpsph's own spread: a 0.1 % smaller dt_max
    (110 steps instead of 105) moves its KE(0.5 s) by 0.008 (its gain by < 0.001); measured: curves
    within 0.005, gain 0.0201 against 0.0204. warpsph's defaults keep 0.135 more at 0.2 s, and plain
    gradients alone (with warpsph's mass and relaxation 1) 0.034 more at 0.2 s and 0.05 at 0.3 s: the
    test fails without all three settings."""
    box = load_script("compare_box_vortex_peer")
    end = 0.5
    ours = {}
    for name, micropolar in (("classical", False), ("micropolar", True)):
        w = box.run_warpsph(35, end, micropolar, box.CORE, list(box.PUBLISHED_METHOD))
        ours[name] = box.ke_on_grid(w["curve"], w["ke0"], end)[1:]
        np.testing.assert_allclose(ours[name], PEER_BOX_VORTEX_35[name], atol=0.01, err_msg=name)
    gain = ours["micropolar"][-1] - ours["classical"][-1]
    peer_gain = PEER_BOX_VORTEX_35["micropolar"][-1] - PEER_BOX_VORTEX_35["classical"][-1]
    assert gain == pytest.approx(peer_gain, abs=0.005)
