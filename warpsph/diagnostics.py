"""Per-frame diagnostics (docs/methods.md): energy, enstrophy, momenta, density error, solver effort."""
from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

COLUMNS = (
    "frame", "time", "steps", "dt", "kinetic_energy", "spin_energy", "enstrophy",
    "linear_momentum_x", "linear_momentum_y", "linear_momentum_z",
    "angular_momentum_orbital_x", "angular_momentum_orbital_y", "angular_momentum_orbital_z",
    "angular_momentum_spin_x", "angular_momentum_spin_y", "angular_momentum_spin_z",
    "max_density_error", "mean_density_error", "max_expansion_error", "mean_pressure_iterations", "mean_divergence_iterations",
    "fluid_particles", "removed_particles", "removed_mass",
)
"""Columns of the diagnostics CSV. Energies [J] (spin: 1/2 m Theta |omega|^2 summed, micropolar only), momenta
[kg m/s], angular momenta [kg m^2/s] (orbital: about the centre of mass, from positions unwrapped across
periodic boundaries), enstrophy sum_i V_i |<curl v>_i|^2 [m^3/s^2] (m^2/s^2 per unit depth in 2D), density
errors as fractions of rho0: max/mean_density_error count compression only, max(rho_i - rho0, 0) / rho0 (what
the pressure solve removes; free-surface particles have a cut kernel support and a low density sum),
max_expansion_error is the largest max(rho0 - rho_i, 0) / rho0 (meaningful in confined flows, which have no
free surface); fluid_particles: particles simulated, removed_particles: removed so far for leaving the
domain, removed_mass their mass [kg] (fluid_particles + removed_particles is the initial count)."""


def frame_diagnostics(*, mass: float, rest_density: float, position, velocity, density, curl, angular_velocity=None,
                      microinertia: float = 0.0) -> dict:
    """Diagnostics of one frame from host arrays (n, 3) / (n,); position unwrapped across periodic
    boundaries (the orbital angular momentum is taken about its mean); angular_velocity and
    microinertia Theta [m^2] give the spin part m Theta omega of the angular momentum (micropolar)."""
    x = np.asarray(position, dtype=np.float64)
    v = np.asarray(velocity, dtype=np.float64)
    rho = np.asarray(density, dtype=np.float64)
    w = np.asarray(curl, dtype=np.float64)
    volume = mass / rho
    err = np.maximum(rho - rest_density, 0.0) / rest_density
    expansion = np.maximum(rest_density - rho, 0.0) / rest_density
    p = mass * v.sum(axis=0)
    centre = x.mean(axis=0) if len(x) else np.zeros(3)
    lo = mass * np.cross(x - centre, v).sum(axis=0)
    spin = np.zeros(3)
    spin_energy = 0.0
    if angular_velocity is not None:
        omega = np.asarray(angular_velocity, dtype=np.float64)
        spin = mass * microinertia * omega.sum(axis=0)
        spin_energy = 0.5 * mass * microinertia * float((omega * omega).sum())
    return {
        "kinetic_energy": 0.5 * mass * float((v * v).sum()), "spin_energy": spin_energy,
        "enstrophy": float((volume * (w * w).sum(axis=1)).sum()),
        "linear_momentum": p, "angular_momentum_orbital": lo, "angular_momentum_spin": spin,
        "max_density_error": float(err.max()) if len(err) else 0.0,
        "mean_density_error": float(err.mean()) if len(err) else 0.0,
        "max_expansion_error": float(expansion.max()) if len(expansion) else 0.0,
    }


def flatten(row: dict) -> dict:
    """A diagnostics dict with vector entries split into _x/_y/_z columns."""
    out = {}
    for key, value in row.items():
        if isinstance(value, np.ndarray):
            for axis, comp in zip("xyz", value):
                out[f"{key}_{axis}"] = float(comp)
        else:
            out[key] = value
    return out


def diagnostics_path(output) -> Path:
    """The diagnostics CSV beside a USD output: <output stem>.diagnostics.csv."""
    return Path(output).with_suffix(".diagnostics.csv")


class DiagnosticsWriter:
    """CSV beside the USD output, one row per frame, written through to the file every frame (an
    interrupted run keeps its rows). A row that cannot be written whole (a full disk) is cut off again,
    and `drop_last()` removes the last row (its frame's USD sample failed), so the file always ends
    with a complete row."""

    def __init__(self, path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb", buffering=0)  # not a text file: a failed write leaves no buffer behind
        self._last_start = None  # offset of the last row
        self._append(",".join(COLUMNS) + "\r\n")

    def _append(self, text: str) -> int:
        start = self._file.tell()
        data = text.encode()
        try:
            done = 0
            while done < len(data):
                done += self._file.write(data[done:])
        except OSError:
            self._file.truncate(start)
            self._file.seek(start)
            raise
        return start

    def write(self, row: dict) -> None:
        buf = io.StringIO()
        csv.DictWriter(buf, fieldnames=COLUMNS, extrasaction="ignore").writerow(flatten(row))
        try:
            self._last_start = self._append(buf.getvalue())
        except OSError as e:  # name the file (a failed write does not)
            raise OSError(e.errno, e.strerror, str(self.path)) from None

    def drop_last(self) -> None:
        """Remove the row written last (once; the header stays)."""
        if self._last_start is not None:
            self._file.truncate(self._last_start)
            self._file.seek(self._last_start)
            self._last_start = None

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()


def read_diagnostics(path) -> dict[str, np.ndarray]:
    """Read a diagnostics CSV into a dict of column name -> numpy array."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return {c: np.array([float(r[c]) for r in rows]) for c in (rows[0].keys() if rows else COLUMNS)}
