"""Analytic and published reference solutions used by the validation cases."""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np


def poiseuille_series(z: np.ndarray, t: float, force: float, nu: float, width: float, terms: int = 200) -> np.ndarray:
    """Start-up of body-force-driven flow between plates at z = 0 and z = width (Morris et al. 1997, eq. 21).

    u(z, t) = F/(2 nu) z (width - z) - sum_n 4 F width^2 / (nu pi^3 (2n+1)^3) sin(pi z (2n+1)/width)
              exp(-(2n+1)^2 pi^2 nu t / width^2)
    """
    z = np.asarray(z, dtype=float)
    u = force / (2.0 * nu) * z * (width - z)
    for n in range(terms):
        k = 2 * n + 1
        u -= (4.0 * force * width ** 2 / (nu * math.pi ** 3 * k ** 3) * np.sin(math.pi * z * k / width)
              * math.exp(-(k * math.pi) ** 2 * nu * t / width ** 2))
    return u


def film_profile(z: np.ndarray, depth: float, g_x: float, nu: float) -> np.ndarray:
    """Steady laminar film down a slope (Nusselt film): u(z) = g sin(theta) / (2 nu) z (2H - z)."""
    z = np.asarray(z, dtype=float)
    return g_x / (2.0 * nu) * z * (2.0 * depth - z)


def martin_moyce(path: str | Path) -> np.ndarray:
    """Martin & Moyce (1952), n^2 = 2: rows of (T = t sqrt(2g/a), z/a) from a CSV with '#' comments."""
    rows = []
    with open(path, newline="") as f:
        for row in csv.DictReader(line for line in f if not line.startswith("#")):
            rows.append((float(row["T"]), float(row["z_over_a"])))
    return np.array(sorted(rows))
