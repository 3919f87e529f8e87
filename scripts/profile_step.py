#!/usr/bin/env python3
"""Time the pieces of one step on its own: neighbour search parts, the DFSPH passes, the forces.

Runs a shipped scene for a few steps (so the lists look like a running simulation's), then launches
each piece `--repeat` times and prints milliseconds per launch. Use it to see where a step's time
goes; `scripts/benchmark.py` times whole runs.

  python scripts/profile_step.py --radius 0.025                 # the 3D dam break, 8,000 particles
  python scripts/profile_step.py --scene lid_driven_cavity_2d --radius 0.01
  python scripts/profile_step.py --radius 0.025 --cell 0.5 0.75 1.0   # fluid query on grids of other cell sizes
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import warp as wp  # noqa: E402

import warpsph  # noqa: E402
import warpsph.cli  # noqa: E402
from warpsph.neighbors import query_neighbors  # noqa: E402
from warpsph.parallel import launch_particles  # noqa: E402


def per_launch_ms(f, repeat: int) -> float:
    f()  # warm (and compile)
    wp.synchronize()
    t0 = time.perf_counter()
    for _ in range(repeat):
        f()
    wp.synchronize()
    return 1000.0 * (time.perf_counter() - t0) / repeat


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", default="dam_break")
    ap.add_argument("--radius", type=float, default=0.025)
    ap.add_argument("--steps", type=int, default=30, help="steps run before timing")
    ap.add_argument("--repeat", type=int, default=10)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--cell", type=float, nargs="*", default=[],
                    help="also time the fluid query on hash grids with these cell sizes (fractions of h; warpsph uses 1)")
    a = ap.parse_args()
    wp.config.quiet = True
    scene = warpsph.load_scene(warpsph.cli.shipped_scenes()[a.scene], overrides=[f"simulation.particle_radius={a.radius}"])
    sim = warpsph.Simulation(scene, device=a.device, graph="off")
    for _ in range(a.steps):
        sim.step()
    s, st, m = sim.solver, sim.state, sim.model
    n = m.fluid_count
    s.update_neighbors(st)
    rows = []
    for name, nl, points in (("fluid", s.fluid_neighbors, st.position), ("boundary", s.boundary_neighbors, m.boundary_position)):
        if nl._empty:
            continue
        search = "cell list" if nl.cells is not None else "hash grid"
        rows += [(f"{name} {search} build", lambda nl=nl, p=points: nl.build_grid(p)),
                 (f"{name} query ({nl.total} pairs)", lambda nl=nl, p=points: nl._query(st.position, p)),
                 (f"{name} scan", lambda nl=nl: wp.utils.array_scan(nl.counts[:n], nl.offsets[1:], inclusive=True)),
                 (f"{name} compact (index, gradW_ij, W_ij)", lambda nl=nl, p=points: nl._compact(st.position, p, nl._always, nl._always))]
    nl = s.fluid_neighbors
    extent = [hi - lo for lo, hi in zip(m.domain_lo, m.domain_hi)]
    grids = []  # kept alive: a launch holds only the grid's id
    for fraction in (a.cell if nl.grid is not None else []):
        cell = fraction * nl.h
        dims = [max(1, min(128, int(-(-e // cell)) + 1)) for e in extent]  # capped as NeighborList's grid
        if m.dimension == 2:
            dims[2] = 1
        grid = wp.HashGrid(*dims, device=m.device)
        grid.build(st.position, cell)
        grids.append(grid)
        query = [grid.id, st.position, st.position, nl.lo, nl.hi, nl.period, nl.h, nl.exclude_self, nl.stride, nl.near, nl.near_dims]
        rows.append((f"fluid query, grid cells {fraction:g} h", lambda q=query: launch_particles(query_neighbors, n, q, [nl.scratch, nl.counts, nl.largest],
                                                                                            device=m.device, per_range=("largest",))))
    rows.append(("whole neighbour build (search + compact, both lists)", lambda: s.update_neighbors(st)))
    rows.append(("density", lambda: s.compute_density(st)))
    rows.append(("non-pressure forces", lambda: s.non_pressure_accelerations(st)))
    if s.name == "dfsph":
        from warpsph.solvers.dfsph import dfsph_corrected_gradient_factor_kernel, dfsph_density_factor_kernel
        from warpsph.sph import gradient_correction_kernel
        plain = int(s._reads_plain_factor())
        rows.append(("DFSPH density" + (" and factor" if plain else " (the corrected factor follows)"),
                     lambda: launch_particles(dfsph_density_factor_kernel, n, [s.ctx, 0, plain],
                                              [st.density, s.factor, s.neighbor_count, s.excess_sum], device=m.device)))
        if s.options["gradient_correction"]:
            out = s._corrected_context()
            rows.append(("gradient correction L_i", lambda: launch_particles(gradient_correction_kernel, n, [s.ctx, st.density], [s.correction],
                                                                            device=m.device)))
            rows.append(("corrected gradients and factor", lambda: launch_particles(dfsph_corrected_gradient_factor_kernel, n, [s.ctx, s.correction],
                                                                                    [out.fluid_grad, out.boundary_grad, s.factor_corrected],
                                                                                    device=m.device)))
        residual, correct = s._launches(st, st.kappa, divergence=0, warm=False, slot=0, corrected=bool(s.options["gradient_correction"]))
        rows += [("DFSPH residual pass", residual.launch), ("DFSPH correction pass", correct.launch)]
    print(f"{a.scene}: r = {a.radius} m, {n} fluid and {m.boundary_count} boundary particles, {sim.device}, after {a.steps} steps")
    for name, f in rows:
        print(f"  {name:58s} {per_launch_ms(f, a.repeat):8.2f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
