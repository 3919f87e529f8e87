"""Where resting fluid stops at the box walls of a scene (docs/surfaces.md, "Where walls are exported").

Runs SCENE to T seconds on the CPU, then prints per face of the first wall, in particle radii r: the
fluid centres' distance from the scene's wall plane (min, 10th percentile and median of the particles
within 1.5 r of it), from the wall's first boundary layer (min), how far the default surface mesh (3D,
pysplashsurf) reaches beyond the scene's plane, and how far the spheres (centre + r) and the mesh reach
beyond the exported plane (negative: they stay inside).

    python scripts/measure_wall_gap.py SCENE.toml T [--set KEY=VALUE ...]
"""
from __future__ import annotations

import argparse

import numpy as np


def face_table(sim) -> list[str]:
    """One line per listed face of the first wall group of `sim` (its current state)."""
    from warpsph.boundary.lattice import exported_wall_shift

    r, d = sim.model.particle_radius, sim.model.dimension
    _, f = sim.diagnostics()
    x = f["position"]
    b = sim.model.boundary_position.numpy()
    g = next(g for g in sim.model.boundary_groups if g.mesh is None)
    shift = exported_wall_shift(2 * r, g.layers, d)
    mesh = None
    if d == 3:
        from warpsph.io.surface import reconstruct

        mesh = reconstruct(x, f["velocity"], r).vertices
    lines = []
    for a in range(d):
        for sign, face, plane in ((1, f"-{'xyz'[a]}", g.lo[a]), (-1, f"+{'xyz'[a]}", g.hi[a])):
            if face not in g.faces:
                continue
            dist = sign * (x[:, a] - plane)
            layer = (sign * (b[g.start:g.stop, a] - plane))
            first = layer[layer < 0].max()
            near = dist[dist < 1.5 * r]
            line = (f"{face}: centre to plane min {dist.min() / r:.3f} p10 {np.percentile(near, 10) / r:.3f} "
                    f"median {np.median(near) / r:.3f}, to first layer min {(dist.min() - first) / r:.3f}, "
                    f"spheres beyond the exported plane {(r - dist.min() - shift) / r:.3f}")
            if mesh is not None:
                reach = -(sign * (mesh[:, a] - plane)).min()
                line += f", mesh beyond the scene plane {reach / r:.3f}, beyond the exported plane {(reach - shift) / r:.3f}"
            lines.append(line)
    return lines


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("scene")
    p.add_argument("end_time", type=float)
    p.add_argument("--set", action="append", default=[])
    args = p.parse_args(argv)
    from warpsph.scene import load_scene
    from warpsph.simulation import Simulation

    sim = Simulation(load_scene(args.scene, overrides=[f"simulation.end_time={args.end_time}", *args.set]), device="cpu")
    sim.run()
    print(f"{args.scene} {' '.join(args.set)}: {sim.model.fluid_count} particles, t = {sim.time:.3g} s, r = {sim.model.particle_radius:g} m")
    print("\n".join(face_table(sim)))


if __name__ == "__main__":
    main()
