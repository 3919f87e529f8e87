"""The wedge's contact sheet: the last frame of every variant, rendered by `warpsph preview`'s renderer
and tiled into one PNG in variant order (left to right, top to bottom; a variant without frames is a
grey tile). The index of each tile is the variant's row in wedge.csv."""
from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np

TILE = (320, 240)  # width, height of one tile [pixels]
GAP = 4  # pixels between tiles


def contact_sheet(plan, rows: dict, output: Path, *, device: str = "cpu") -> int:
    """Render the variants' last frames into the PNG `output` (reserved by the caller); returns the number
    of tiles with a picture. rows: the Board's rows by variant index (status, the output file)."""
    from ..io.preview import read_png, render_file, write_png

    n = len(plan.variants)
    cols = max(1, math.ceil(math.sqrt(n)))
    lines = math.ceil(n / cols)
    w, h = TILE
    sheet = np.full((lines * h + (lines - 1) * GAP, cols * w + (cols - 1) * GAP, 3), 255, dtype=np.uint8)
    drawn = 0
    with tempfile.TemporaryDirectory() as tmp:
        for k, v in enumerate(plan.variants):
            tile = np.full((h, w, 3), 160, dtype=np.uint8)
            usd = v.outputs.usd if v.outputs is not None else None
            if usd is not None and Path(usd).is_file() and Path(usd).stat().st_size > 0:
                png = Path(tmp) / f"{v.index}.png"
                render_file(usd, png, width=w, height=h, device=device)
                tile = read_png(png)[:, :, :3]
                drawn += 1
            r, c = divmod(k, cols)
            sheet[r * (h + GAP):r * (h + GAP) + h, c * (w + GAP):c * (w + GAP) + w] = tile
    write_png(output, sheet)
    return drawn
