#!/usr/bin/env python3
"""The gallery (docs/gallery/, docs/gallery.md) made by warpsph's own commands.

Every image is the output of `warpsph run`, `warpsph surface` and `warpsph preview`, run here as
subprocesses (`python -m warpsph ...`, the checkout's warpsph); the comparison sheets tile four such
previews into one PNG (warpsph.io.preview.read_png / write_png, no other change to the pixels).
docs/gallery.md lists each image with the exact commands that made it. The runs' USD files go to
--work (default: a temporary folder, removed at the end); the images are replaced (--overwrite).

  nice -n 10 python scripts/make_gallery.py            # about 3 minutes on 2 shared CPU cores
  python scripts/make_gallery.py --only splash         # one section

Needs the 'surface' and 'preview' extras (pysplashsurf; Pillow for the GIF).
"""
from __future__ import annotations

import argparse
import shlex
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from warpsph.io.preview import read_png, write_png  # noqa: E402

GALLERY = ROOT / "docs" / "gallery"
TILE = (240, 180)  # one tile of a comparison sheet [pixels]
GAP = 4
COMPARE_END = 1.0  # s of the comparison runs (the splash up the far wall)
COMPARE_COLOR_MAX = 15.0  # 1/s: the top of the vorticity colour map, the same in every run
# The seed's comparison on the 3D splash: the vorticity method and its options (docs/methods.md).
METHODS = [
    ("classical SPH", "none", []),
    ("vorticity confinement, epsilon = 0.1", "confinement", ['fluid.vorticity="confinement"', "fluid.confinement.epsilon=0.1"]),
    ("micropolar, nu_t = 0.002 m^2/s", "micropolar_0p002",
     ['fluid.vorticity="micropolar"', "fluid.micropolar.transfer_coefficient=0.002"]),
    ("micropolar, nu_t = 0.02 m^2/s", "micropolar_0p02",
     ['fluid.vorticity="micropolar"', "fluid.micropolar.transfer_coefficient=0.02"]),
]


@dataclass
class Entry:
    """One gallery section: a title, a caption, its images (paths under docs/), the commands that made them."""

    section: str
    title: str
    caption: str
    images: list = field(default_factory=list)
    commands: list = field(default_factory=list)
    seconds: float = 0.0


class Gallery:
    """Runs warpsph commands in `work`, records them for docs/gallery.md (paths shown relative to the repo)."""

    def __init__(self, work: Path):
        self.work = work

    def shown(self, arg: str) -> str:
        """An argument as docs/gallery.md shows it: the work folder as work/, the repository root left out."""
        return arg.replace(str(self.work), "work").replace(str(ROOT) + "/", "")

    def warpsph(self, entry: Entry, *args: str) -> None:
        """Run `warpsph ARGS` (this checkout's), record the command; stop the script when it fails."""
        cmd = [sys.executable, "-m", "warpsph", *args]
        entry.commands.append("warpsph " + " ".join(shlex.quote(self.shown(a)) for a in args))
        print("+", entry.commands[-1], flush=True)
        done = subprocess.run(cmd, cwd=ROOT)
        if done.returncode != 0:
            sys.exit(f"make_gallery: failed ({done.returncode}): {entry.commands[-1]}")

    def preview(self, entry: Entry, usd: Path, image: str, *flags: str) -> Path:
        """`warpsph preview USD -o docs/gallery/IMAGE FLAGS --overwrite -q`; the image's path."""
        out = GALLERY / image
        self.warpsph(entry, "preview", str(usd), "-o", str(out), *flags, "--overwrite", "-q")
        entry.images.append(out)
        return out


def splash(g: Gallery) -> Entry:
    e = Entry("splash", "The splash (scenes/splash_3d.toml)",
              "The default scene: a cube of water thrown into an open tank, 2,197 particles, r = 15 mm. "
              "Frame 20 (t = 0.67 s): particles coloured by speed (0 to 3 m/s), and the surface; the GIF is the first second.")
    run = g.work / "splash.usdc"
    g.warpsph(e, "run", "scenes/splash_3d.toml", "-o", str(run), "--set", 'output.color_by="speed"',
              "--set", "output.color_max=3.0", "-q", "--overwrite")
    g.warpsph(e, "surface", str(run), "--frames", "20", "-q", "--overwrite")
    g.preview(e, run, "splash_particles.png", "--frame", "20", "--width", "320", "--height", "240")
    g.preview(e, g.work / "splash.surface.usdc", "splash_surface.png", "--surface", "--frame", "20",
              "--width", "320", "--height", "240")
    g.preview(e, run, "splash.gif", "--frames", "0:30", "--fps", "15", "--width", "200", "--height", "150")
    return e


def dam_break(g: Gallery) -> Entry:
    e = Entry("dam_break", "The dam break with an obstacle (scenes/dam_break_obstacle.toml)",
              "Shortened to 1 s and coarsened to r = 40 mm (the scene has r = 25 mm and 3 s) to keep the gallery "
              "within minutes: 1,728 particles. Frame 27 (t = 0.9 s): the surge parts round the wedge. Particles "
              "coloured by speed (0 to 4 m/s), and the surface.")
    run = g.work / "dam_break_obstacle.usdc"
    g.warpsph(e, "run", "scenes/dam_break_obstacle.toml", "-o", str(run), "--end-time", "1.0",
              "--set", "simulation.particle_radius=0.04", "--set", 'output.color_by="speed"',
              "--set", "output.color_max=4.0", "-q", "--overwrite")
    g.warpsph(e, "surface", str(run), "--frames", "27", "-q", "--overwrite")
    g.preview(e, run, "dam_break_particles.png", "--frame", "27", "--width", "320", "--height", "240")
    g.preview(e, g.work / "dam_break_obstacle.surface.usdc", "dam_break_surface.png", "--surface", "--frame", "27",
              "--width", "320", "--height", "240")
    return e


def paddle(g: Gallery) -> Entry:
    e = Entry("paddle", "The rotating paddle (scenes/rotating_paddle.toml)",
              "A box paddle spinning at 2 rad/s stirs the tank (micropolar, nu_t = 0.005 m^2/s), shortened to 2 s. "
              "Frame 60 (t = 2 s): particles coloured by vorticity magnitude (0 to 4 1/s), and the surface.")
    run = g.work / "rotating_paddle.usdc"
    g.warpsph(e, "run", "scenes/rotating_paddle.toml", "-o", str(run), "--end-time", "2.0",
              "--set", 'output.color_by="vorticityMagnitude"', "--set", "output.color_max=4.0", "-q", "--overwrite")
    g.warpsph(e, "surface", str(run), "--frames", "60", "-q", "--overwrite")
    g.preview(e, run, "paddle_particles.png", "--frame", "60", "--width", "320", "--height", "240")
    g.preview(e, g.work / "rotating_paddle.surface.usdc", "paddle_surface.png", "--surface", "--frame", "60",
              "--width", "320", "--height", "240")
    return e


def tile_sheet(tiles: list, output: Path, cols: int = 2) -> None:
    """Tile PNGs (all TILE sized) left to right, top to bottom, GAP white pixels apart, into `output`."""
    w, h = TILE
    rows = -(-len(tiles) // cols)
    sheet = np.full((rows * h + (rows - 1) * GAP, cols * w + (cols - 1) * GAP, 3), 255, np.uint8)
    for k, path in enumerate(tiles):
        r, c = divmod(k, cols)
        sheet[r * (h + GAP):r * (h + GAP) + h, c * (w + GAP):c * (w + GAP) + w] = read_png(path)
    write_png(output, sheet)


def comparison(g: Gallery) -> Entry:
    frame = int(round(COMPARE_END * 30))
    e = Entry("comparison", "Classical SPH, vorticity confinement, micropolar (the seed's comparison)",
              f"The splash (scenes/splash_3d.toml) to t = {COMPARE_END:g} s with each vorticity method, everything else "
              f"equal (XSPH 0.05, the scene's). Left to right, top to bottom: " + "; ".join(m[0] for m in METHODS)
              + f". Particles coloured by vorticity magnitude |curl v| (blue 0 to red {COMPARE_COLOR_MAX:g} 1/s), "
              f"and the surfaces, frame {frame}.")
    particles, surfaces = [], []
    w, h = TILE
    for _, tag, settings in METHODS:
        run = g.work / f"compare_{tag}.usdc"
        sets = [a for s in settings for a in ("--set", s)]
        g.warpsph(e, "run", "scenes/splash_3d.toml", "-o", str(run), "--end-time", f"{COMPARE_END:g}", *sets,
                  "--set", 'output.color_by="vorticityMagnitude"', "--set", f"output.color_max={COMPARE_COLOR_MAX:g}",
                  "-q", "--overwrite")
        g.warpsph(e, "surface", str(run), "--frames", str(frame), "-q", "--overwrite")
        for kind, flags, into in (("particles", [], particles), ("surface", ["--surface"], surfaces)):
            usd = run if kind == "particles" else g.work / f"compare_{tag}.surface.usdc"
            out = g.work / f"compare_{tag}_{kind}.png"
            g.warpsph(e, "preview", str(usd), "-o", str(out), *flags, "--frame", str(frame), "--width", str(w),
                      "--height", str(h), "--overwrite", "-q")
            into.append(out)
    for kind, tiles in (("particles", particles), ("surface", surfaces)):
        sheet = GALLERY / f"compare_{kind}.png"
        tile_sheet(tiles, sheet)
        e.images.append(sheet)
    e.commands.append("# then the four previews of each kind tiled 2 x 2 (scripts/make_gallery.py: tile_sheet)")
    return e


SECTIONS = {"splash": splash, "dam_break": dam_break, "paddle": paddle, "comparison": comparison}


def write_markdown(entries: list, total: float) -> None:
    """docs/gallery.md: every section's images and commands."""
    lines = ["# Gallery", "",
             "Made by `nice -n 10 python scripts/make_gallery.py` with warpsph's own commands (`warpsph run`, "
             "`warpsph surface`, `warpsph preview`; Warp kernels on the CPU, no other renderer). `work/` is the "
             "script's scratch folder. Each section lists the exact commands that made its images.", ""]
    for e in entries:
        lines += [f"## {e.title}", "", e.caption, ""]
        lines += [" ".join(f"![{p.stem}](gallery/{p.name})" for p in e.images), ""]
        lines += ["```sh", *e.commands, "```", "", f"({e.seconds:.0f} s on this machine's CPU.)", ""]
    lines += [f"All sections: {total / 60:.1f} minutes (2 CPU cores, shared, nice -n 10).", ""]
    (ROOT / "docs" / "gallery.md").write_text("\n".join(lines))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, help="folder for the runs' USD files (default: a temporary one, removed)")
    ap.add_argument("--only", choices=sorted(SECTIONS), action="append", help="make only this section (repeatable); "
                    "docs/gallery.md is then not rewritten")
    args = ap.parse_args(argv)
    GALLERY.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="warpsph-gallery-") as tmp:
        work = args.work or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        g = Gallery(work.resolve())
        entries, t_all = [], time.perf_counter()
        for name in args.only or SECTIONS:
            t0 = time.perf_counter()
            entries.append(SECTIONS[name](g))
            entries[-1].seconds = time.perf_counter() - t0
        total = time.perf_counter() - t_all
    if not args.only:
        write_markdown(entries, total)
    for e in entries:
        print(f"{e.section}: {e.seconds:.0f} s, " + ", ".join(f"{p.name} {p.stat().st_size // 1024} kB" for p in e.images))
    print(f"total {total:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
