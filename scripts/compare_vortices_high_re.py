#!/usr/bin/env python3
"""The seed's comparison where the methods should differ: the lid-driven cavity at high Reynolds number.

Runs scenes/lid_driven_cavity_re1000_2d.toml with nu = --nu (default 1e-4: Re = 10,000) at --n x --n
particles for classical SPH, vorticity confinement and the micropolar model at two or three transfer
coefficients, every column with the same XSPH (0.02) and shifting, and prints per method:
- kinetic energy and enstrophy at the end and their time means over the second half,
- the number of vortex cores: connected regions of the Okubo-Weiss parameter
  W = s_n^2 + s_s^2 - omega^2 (s_n = du/dx - dv/dy, s_s = dv/dx + du/dy, omega = dv/dx - du/dy, from the
  velocity interpolated on a grid of spacing 2r) below -0.2 std(W) (Isern-Fontanet et al. 2003), of at
  least 4 grid cells, farther than h from the walls,
and writes a figure with the vorticity fields side by side on one colour scale and the kinetic energy
and enstrophy over time (--figure, needs the `plot` extra). --save DIR keeps each method's results as
it finishes (DIR/<method>.npz); --load DIR redoes the table, CSV rows and figure from them.

  python scripts/compare_vortices_high_re.py --n 200 --end-time 4 --set fluid.shifting=0 --figure scripts/results/cavity_high_re.png
      # 200 x 200: about 470 steps and 60 CPU s per simulated second per method on one core
"""
from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

import warpsph  # noqa: E402
from warpsph.errors import WarpsphError  # noqa: E402
from warpsph.probes import interpolate  # noqa: E402

XSPH = "fluid.xsph=0.02"
METHODS = {
    "classical": [],
    "confinement": ['fluid.vorticity="confinement"', "fluid.confinement.epsilon=0.01"],
    "micropolar nu_t 0.001": ['fluid.vorticity="micropolar"', "fluid.micropolar.transfer_coefficient=0.001",
                              "fluid.micropolar.inverse_microinertia=0.5", "fluid.micropolar.angular_xsph=0.05"],
    "micropolar nu_t 0.005": ['fluid.vorticity="micropolar"', "fluid.micropolar.transfer_coefficient=0.005",
                              "fluid.micropolar.inverse_microinertia=0.5", "fluid.micropolar.angular_xsph=0.05"],
}


def velocity_grid(sim, spacing: float):
    """(g, U, V): u and v on the grid g x g of the unit square, first-order MLS interpolation."""
    f = sim.fluid_numpy()
    g = np.arange(0.5 * spacing, 1.0, spacing)
    X, Y = np.meshgrid(g, g, indexing="ij")
    pts = np.c_[X.ravel(), Y.ravel(), np.zeros(X.size)]
    kw = dict(mass=f["mass"], density=f["density"], h=sim.model.support_radius, dimension=2, order=1)
    u = interpolate(pts, f["position"], f["velocity"][:, 0], **kw).reshape(X.shape)
    v = interpolate(pts, f["position"], f["velocity"][:, 1], **kw).reshape(X.shape)
    return g, np.nan_to_num(u), np.nan_to_num(v)


def label_regions(mask: np.ndarray) -> list[int]:
    """Sizes of the 4-connected regions of a boolean grid (a flood fill; no scipy)."""
    seen = np.zeros_like(mask, dtype=bool)
    sizes = []
    nx, ny = mask.shape
    for i0, j0 in zip(*np.nonzero(mask)):
        if seen[i0, j0]:
            continue
        stack, size = [(i0, j0)], 0
        seen[i0, j0] = True
        while stack:
            i, j = stack.pop()
            size += 1
            for a, b in ((i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)):
                if 0 <= a < nx and 0 <= b < ny and mask[a, b] and not seen[a, b]:
                    seen[a, b] = True
                    stack.append((a, b))
        sizes.append(size)
    return sizes


def vortex_cores(sim) -> tuple[int, np.ndarray, np.ndarray]:
    """(count, grid, vorticity grid) of Okubo-Weiss vortex cores (module docstring)."""
    spacing = sim.model.spacing
    g, u, v = velocity_grid(sim, spacing)
    du_dx, du_dy = np.gradient(u, spacing)
    dv_dx, dv_dy = np.gradient(v, spacing)
    sn, ss, omega = du_dx - dv_dy, dv_dx + du_dy, dv_dx - du_dy
    w = sn**2 + ss**2 - omega**2
    h = sim.model.support_radius
    inner = (g[:, None] > h) & (g[:, None] < 1 - h) & (g[None, :] > h) & (g[None, :] < 1 - h)
    core = inner & (w < -0.2 * w[inner].std())
    return sum(1 for s in label_regions(core) if s >= 4), g, omega


def progress_printer(name: str, t0: float):
    """A sim.run progress callback printing the wall time at every whole simulated second."""
    last = [0]

    def report(sim) -> None:
        if int(sim.time) > last[0]:
            last[0] = int(sim.time)
            print(f"  {name}: t = {sim.time:.2f} s after {time.perf_counter() - t0:.0f} s wall, {sim.step_count} steps", flush=True)
    return report


def run(name: str, overrides: list[str], args) -> dict:
    scene = warpsph.load_scene(ROOT / "scenes" / "lid_driven_cavity_re1000_2d.toml",
                               overrides=[f"simulation.particle_radius={0.5 / args.n!r}", f"fluid.viscosity={args.nu!r}",
                                          f"simulation.end_time={args.end_time!r}", XSPH, *overrides, *args.set])
    sim = warpsph.Simulation(scene)
    t0 = time.perf_counter()
    sim.run(progress=progress_printer(name, t0))
    wall = time.perf_counter() - t0
    d = sim.frame_diagnostics
    half = [row for row in d if row["time"] >= 0.5 * args.end_time]
    cores, g, omega = vortex_cores(sim)
    row = {"name": name, "ke": d[-1]["kinetic_energy"], "enstrophy": d[-1]["enstrophy"],
           "ke_mean": float(np.mean([r["kinetic_energy"] for r in half])), "enstrophy_mean": float(np.mean([r["enstrophy"] for r in half])),
           "cores": cores, "grid": g, "omega": omega, "wall": wall, "steps": sim.step_count,
           "time": np.array([r["time"] for r in d]), "ke_series": np.array([r["kinetic_energy"] for r in d]),
           "enstrophy_series": np.array([r["enstrophy"] for r in d])}
    if args.save:
        save_run(Path(args.save), row)
    return row


def save_run(folder: Path, row: dict) -> None:
    """Write one method's figures, series and vorticity grid to folder/<name>.npz (for --load)."""
    folder.mkdir(parents=True, exist_ok=True)
    np.savez(folder / (row["name"].replace(" ", "_") + ".npz"), **{k: np.asarray(v) for k, v in row.items()})


def load_run(path: Path) -> dict:
    """A row written by save_run."""
    with np.load(path) as z:
        row = {k: z[k] for k in z.files}
    row["name"] = str(row["name"])
    for k in ("ke", "enstrophy", "ke_mean", "enstrophy_mean", "wall"):
        row[k] = float(row[k])
    row["cores"], row["steps"] = int(row["cores"]), int(row["steps"])
    return row


def run_arguments(argv: list[str]) -> list[str]:
    """The command-line arguments less --load DIR: the arguments of the run that made the figures."""
    out, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a == "--load":
            skip = True
        elif not a.startswith("--load="):
            out.append(a)
    return out


def write_figure(rows: list[dict], path: str, title: str) -> None:
    """Vorticity of each method side by side on one colour scale (3 x the pooled std), and below them
    kinetic energy [J] and enstrophy [1/s^2] over time [s] (needs the `plot` extra)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(rows)
    fig = plt.figure(figsize=(3.2 * max(n, 2), 6.4), constrained_layout=True)
    grid = fig.add_gridspec(2, 2 * n, height_ratios=(1.15, 0.85))
    lim = 3.0 * np.std(np.concatenate([r["omega"].ravel() for r in rows]))
    images = [fig.add_subplot(grid[0, 2 * k:2 * k + 2]) for k in range(n)]
    for ax, r in zip(images, rows):
        im = ax.imshow(r["omega"].T, origin="lower", extent=(0, 1, 0, 1), cmap="RdBu_r", vmin=-lim, vmax=lim)
        ax.set_title(f"{r['name']}\n{r['cores']} vortex cores", fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.colorbar(im, ax=images, label="vorticity [1/s]", shrink=0.8)
    energy, enstrophy = fig.add_subplot(grid[1, :n]), fig.add_subplot(grid[1, n:])
    for r in rows:
        energy.plot(r["time"], r["ke_series"], label=r["name"], lw=1.2)
        enstrophy.plot(r["time"], r["enstrophy_series"], label=r["name"], lw=1.2)
    energy.set(xlabel="time [s]", ylabel="kinetic energy [J]")
    enstrophy.set(xlabel="time [s]", ylabel="enstrophy [1/s$^2$]")
    energy.legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.savefig(path, dpi=90)
    if str(path).lower().endswith(".png"):
        from PIL import Image  # a matplotlib dependency

        with Image.open(path) as im:  # a 256-colour palette: a third of the size, same look
            small = im.convert("RGB").quantize(256)
        small.save(path, optimize=True)


def check_loaded(row: dict, args) -> dict:
    """A loaded row, checked against --n and --end-time (the run that saved it must match them)."""
    if len(row["grid"]) != args.n or abs(float(row["time"][-1]) - args.end_time) > 1e-6:
        raise WarpsphError(f"{args.load}: {row['name']}: saved at {len(row['grid'])} x {len(row['grid'])} to "
                           f"t = {float(row['time'][-1]):g} s, not --n {args.n} --end-time {args.end_time:g}")
    return row


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=100, help="particles per side (default 100)")
    ap.add_argument("--nu", type=float, default=1e-4, help="kinematic viscosity [m^2/s] (default 1e-4: Re = 10,000)")
    ap.add_argument("--end-time", type=float, default=10.0)
    ap.add_argument("--methods", nargs="+", default=list(METHODS), choices=list(METHODS))
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--figure")
    ap.add_argument("--csv", help="append the figures to this results CSV")
    ap.add_argument("--save", metavar="DIR", help="write each method's results to DIR/<method>.npz as it finishes")
    ap.add_argument("--load", metavar="DIR", help="read the methods' results from DIR (written by --save) instead of running")
    args = ap.parse_args()
    rows = []
    try:
        for name in args.methods:
            saved = Path(args.load or "") / (name.replace(" ", "_") + ".npz")
            rows.append(check_loaded(load_run(saved), args) if args.load else run(name, METHODS[name], args))
            r = rows[-1]
            print(f"{name}: {r['steps']} steps in {r['wall']:.0f} s wall", flush=True)
    except WarpsphError as e:
        print(f"compare_vortices_high_re.py: error: {e}", file=sys.stderr)
        return 2
    base = rows[0] if rows[0]["name"] == "classical" else None
    print(f"\nLid-driven cavity, Re = {1 / args.nu:g} ({args.n} x {args.n}, t = {args.end_time:g} s, XSPH 0.02 in every column)\n")
    print("| method | KE [J] | KE mean, 2nd half | enstrophy | enstrophy mean, 2nd half | vortex cores (Okubo-Weiss) | enstrophy vs classical |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        gain = f"{r['enstrophy_mean'] / base['enstrophy_mean']:.2f} x" if base else ""
        print(f"| {r['name']} | {r['ke']:.3f} | {r['ke_mean']:.3f} | {r['enstrophy']:.1f} | {r['enstrophy_mean']:.1f} | {r['cores']} | {gain} |")
    if args.csv:
        from resultlog import append_rows

        append_rows(args.csv, [{"case": f"cavity_re{1 / args.nu:g}_{args.n}x{args.n}_{r['name'].replace(' ', '_')}", "figure": k, "value": r[k]}
                               for r in rows for k in ("ke_mean", "enstrophy_mean", "cores")],
                    command="python scripts/compare_vortices_high_re.py " + shlex.join(run_arguments(sys.argv[1:])))
    if args.figure:
        write_figure(rows, args.figure, f"Lid-driven cavity, Re = {1 / args.nu:g}, {args.n} x {args.n}, t = {args.end_time:g} s")
        print(f"wrote {args.figure}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
