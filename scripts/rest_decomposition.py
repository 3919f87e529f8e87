#!/usr/bin/env python3
"""One DFSPH step from v = 0 on a settled tank, split by the pressure operator (issue 14).

G (2n x n): the pressure force G kappa_i = sum_j m (kappa_i + kappa_j) g_ij + sum_b psi_b kappa_i g_ib that the solves
apply (the corrected g_ij with solver.gradient_correction, else plain gradW_ij); its adjoint G^T is the discrete divergence
D of the solves. A converged step without density error leaves v = dt (g - G kappa) = dt P g, P the projection onto
ker G^T; no kappa at all can cancel the part of g outside range(G). Settles scenes/hydrostatic_2d.toml at radius R for
SETTLE s (CFL step), sets v = 0, runs one step and prints the step's |v| / (g dt), the least-squares remainder
min_kappa |g - G kappa| (what no pressure can remove) and how much of the step it explains.

  python scripts/rest_decomposition.py 0.025 1.5
  python scripts/rest_decomposition.py 0.025 12 solver.gradient_correction=false solver.warm_start=false
"""
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import warpsph  # noqa: E402
import warpsph.cli  # noqa: E402

r = float(sys.argv[1]) if len(sys.argv) > 1 else 0.025
settle = float(sys.argv[2]) if len(sys.argv) > 2 else 1.5
extra = sys.argv[3:]
scene = warpsph.load_scene(warpsph.cli.shipped_scenes()["hydrostatic_2d"],
                           overrides=[f"simulation.particle_radius={r}", "simulation.end_time=1000", *extra])
sim = warpsph.Simulation(scene)
t0 = time.time()
while sim.time < settle:
    sim.step()
st, so, m = sim.state, sim.solver, sim.model
if so.options["gradient_correction"] and not so.options["density_gradient_correction"]:
    sys.exit("the two solves use different gradients here: set both corrections alike")
print(f"settled {sim.time:.2f}s n={m.fluid_count} in {time.time()-t0:.0f}s; max|v| {np.linalg.norm(st.velocity.numpy(),axis=1).max():.3e}")
st.velocity.zero_()
so.step_graph.invalidate()
sim.step()
dt = so.dt
v = st.velocity.numpy()[:, :2]
n = m.fluid_count
ctx = so.ctx_corrected if so.options["gradient_correction"] else so.ctx
fo, fi = ctx.fluid_offsets.numpy(), ctx.fluid_indices.numpy()
fg = ctx.fluid_grad.numpy()[:, :2]
bo, bi = ctx.boundary_offsets.numpy(), ctx.boundary_indices.numpy()
bg = ctx.boundary_grad.numpy()[:, :2]
psi = m.boundary_psi.numpy()
mass = m.particle_mass
# G: (2n x n), G kappa_i = sum_j m (k_i + k_j) g_ij + sum_b psi_b k_i g_ib
G = np.zeros((n, 2, n))
for i in range(n):
    for q in range(fo[i], fo[i + 1]):
        j = fi[q]
        G[i, :, i] += mass * fg[q]
        G[i, :, j] += mass * fg[q]
    for q in range(bo[i], bo[i + 1]):
        G[i, :, i] += psi[bi[q]] * bg[q]
G2 = G.reshape(2 * n, n)
kappa = st.kappa.numpy() + st.kappa_divergence.numpy()
gvec = np.tile(np.array(m.gravity[:2]), n)
a_step = v.reshape(-1) / dt  # v_end / dt [m/s^2]
visc = a_step - (gvec - G2 @ kappa)
klsq, *_ = np.linalg.lstsq(G2, gvec, rcond=None)
rem = (gvec - G2 @ klsq).reshape(n, 2)
rms = lambda a: float(np.sqrt(np.mean(np.sum(a.reshape(n, 2) ** 2, axis=1))))
gm = 9.81
print(f"dt {dt:.3e} s, g dt {gm*dt:.3e} m/s")
print(f"actual step: RMS |v|/dt {rms(a_step)/gm:.2e} g, max {np.linalg.norm(a_step.reshape(n,2),axis=1).max()/gm:.2e} g; "
      f"|v_end - dt(g - G kappa)|/dt RMS {rms(visc)/gm:.2e} g (viscosity + round-off)")
print(f"best any kappa (least squares): RMS |g - G kappa| {rms(rem)/gm:.2e} g, max {np.linalg.norm(rem,axis=1).max()/gm:.2e} g")
# D = G^T check: D(rem) should vanish
print(f"G^T rem / |G^T| ~ {np.abs(G2.T @ rem.reshape(-1)).max():.2e} (0: remainder is discrete-divergence-free)")
# correlation of actual step with remainder
a2 = a_step.reshape(n, 2)
c = np.sum(a2 * rem) / math.sqrt(np.sum(a2**2) * np.sum(rem**2))
print(f"correlation(actual dv, remainder) {c:.3f}; RMS |dv/dt - remainder| {rms(a2 - rem)/gm:.2e} g")
# what the solve's kappa vs lsq differ by
print(f"kappa solve vs lsq: RMS diff / RMS kappa {np.sqrt(np.mean((kappa-klsq)**2))/np.sqrt(np.mean(kappa**2)):.3f}")
