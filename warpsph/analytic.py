"""Analytic flows for setting up and checking runs (host-side numpy)."""
from __future__ import annotations

import math

import numpy as np


def taylor_green_velocity(positions, speed: float, period: float = 1.0) -> np.ndarray:
    """2D Taylor-Green vortex u = U sin(kx) cos(ky), v = -U cos(kx) sin(ky), k = 2 pi / period:
    velocities (n, 3) [m/s] at positions (n, 3) [m] (z component 0). Divergence-free, periodic in x
    and y with the given period [m]."""
    x = np.asarray(positions, dtype=np.float64)
    k = 2.0 * math.pi / period
    v = np.zeros_like(x)
    v[:, 0] = speed * np.sin(k * x[:, 0]) * np.cos(k * x[:, 1])
    v[:, 1] = -speed * np.cos(k * x[:, 0]) * np.sin(k * x[:, 1])
    return v


def taylor_green_energy(t: float, viscosity: float, period: float = 1.0) -> float:
    """Kinetic energy ratio E(t)/E(0) of the decaying Taylor-Green vortex: exp(-2 nu k^2 t) per velocity
    component squared, E/E0 = exp(-4 nu k^2 t) = exp(-16 pi^2 nu t / period^2); t [s], nu [m^2/s]."""
    k = 2.0 * math.pi / period
    return math.exp(-4.0 * viscosity * k * k * t)


def taylor_green_block_velocity(positions, lo, hi, speed: float) -> np.ndarray:
    """One Taylor-Green period over the box [lo, hi] [m]: u = U sin(kx x') cos(ky y'), v = -U (kx / ky)
    cos(kx x') sin(ky y'), x' = x - lo, k = 2 pi / extent; velocities (n, 3) [m/s], divergence-free."""
    x = np.asarray(positions, dtype=np.float64)
    kx = 2.0 * math.pi / (float(hi[0]) - float(lo[0]))
    ky = 2.0 * math.pi / (float(hi[1]) - float(lo[1]))
    xs, ys = kx * (x[:, 0] - float(lo[0])), ky * (x[:, 1] - float(lo[1]))
    v = np.zeros_like(x)
    v[:, 0] = speed * np.sin(xs) * np.cos(ys)
    v[:, 1] = -speed * (kx / ky) * np.cos(xs) * np.sin(ys)
    return v
