"""Open-channel hydraulics of a 2D reach: the relations the flume cases are checked against (the depths along
x of a run come from analysis/along_channel.py).

- Belanger (1828): the sequent depths of a hydraulic jump on a horizontal frictionless bed, from the momentum
  balance across it, y2 / y1 = (sqrt(1 + 8 Fr1^2) - 1) / 2 (Chow 1959, Open-Channel Hydraulics, eq. 15-3).
- Critical depth y_c = (q^2 / g)^(1/3) (Chow 1959, eq. 4-8 per unit width).
- Broad-crested weir: q = C_d (2/3)^(3/2) sqrt(g) H1^(3/2), H1 the upstream total head above the crest
  (Bos 1989, Discharge Measurement Structures, 3rd ed., ILRI Publ. 20, per unit width); C_d = 1 is critical
  flow on the crest with no loss.
- Gradually varied flow: dh/dx = (S0 - S_f) / (1 - Fr^2), Fr^2 = q^2 / (g h^3), per unit width (Chow 1959,
  eq. 9-13), integrated upstream from a downstream control; S_f(h) is the slope that would carry q in uniform
  flow at depth h (for the flume cases, the closure's own 1D equilibrium: equilibrium.friction_slope).
"""
from typing import Callable

import numpy as np


def belanger_ratio(froude: float) -> float:
    """y2 / y1 of a hydraulic jump whose upstream Froude number is ``froude``."""
    return 0.5 * (np.sqrt(1.0 + 8.0 * froude * froude) - 1.0)


def critical_depth(q: float, g: float) -> float:
    """y_c = (q^2 / g)^(1/3) [m] for a discharge per unit width q [m^2/s]."""
    return (q * q / g) ** (1.0 / 3.0)


def weir_discharge_coefficient(q: float, head: float, g: float) -> float:
    """C_d of a broad-crested weir passing q [m^2/s] under the upstream total head ``head`` [m] above its crest."""
    return q / ((2.0 / 3.0) ** 1.5 * np.sqrt(g) * head ** 1.5)


def gradually_varied_profile(x: np.ndarray, control: float, q: float, slope: float,
                             friction_slope: Callable[[float], float], g: float, steps: int = 20) -> np.ndarray:
    """Depths h(x) of a subcritical gradually varied flow at the increasing stations ``x`` [m], h = ``control`` at
    x[-1] (the tailwater), integrated upstream with classical Runge-Kutta, ``steps`` sub-steps per interval."""
    def dhdx(h):  # Chow 1959, eq. 9-13, per unit width
        froude2 = q * q / (g * h ** 3)
        if froude2 >= 1.0:
            raise ValueError(f"the flow is critical or supercritical at depth {h:g} m: no subcritical profile")
        return (slope - friction_slope(h)) / (1.0 - froude2)

    x = np.asarray(x, float)
    h = np.empty_like(x)
    h[-1] = control
    for i in range(len(x) - 1, 0, -1):
        d, dx = h[i], (x[i - 1] - x[i]) / steps
        for _ in range(steps):
            k1 = dhdx(d)
            k2 = dhdx(d + 0.5 * dx * k1)
            k3 = dhdx(d + 0.5 * dx * k2)
            k4 = dhdx(d + dx * k3)
            d += dx * (k1 + 2.0 * k2 + 2.0 * k3 + k4) / 6.0
        h[i - 1] = d
    return h
