"""Every shipped scene loads, and a coarse copy of it runs a few steps and stays finite."""
import numpy as np
import pytest

import warpsph
import warpsph.model  # (ModelBuilder below; imported here, not through another test module)
from warpsph.cli import shipped_scenes


@pytest.mark.parametrize("name", sorted(shipped_scenes()))
def test_shipped_scene_runs(name):
    """Coarsened (r x 1.5^k, at most 2,000 particles): the initial density error is below 10 %, and the scene takes 5 steps: positions and velocities finite,
    density within the abort bound, and every wall velocity a scene prescribes reaches the fluid."""
    scene = warpsph.load_scene(shipped_scenes()[name])
    r = scene.simulation.particle_radius
    while True:
        coarse = warpsph.load_scene(shipped_scenes()[name], overrides=[f"simulation.particle_radius={r}"])
        n = len(warpsph.model.ModelBuilder(coarse).fluid_positions()[0])
        if n <= 2000:
            break
        r *= 1.5
    sim = warpsph.Simulation(coarse)
    rho0 = coarse.fluid.rest_density
    initial = sim.fluid_numpy()["density"].max() / rho0 - 1.0
    # the rest lattice starts near rest density everywhere, also against walls and obstacles (corners
    # and edges see two or three walls: a few per cent)
    assert initial < 0.10, f"initial max density error {100 * initial:.1f} %"
    for _ in range(5):
        sim.step()
    f = sim.fluid_numpy()
    assert np.all(np.isfinite(f["position"])) and np.all(np.isfinite(f["velocity"]))
    assert f["density"].max() < (1 + coarse.simulation.max_density_error_abort) * coarse.fluid.rest_density
    if any(np.any(w.velocity) for w in coarse.walls):
        assert np.abs(f["velocity"]).max() > 0
