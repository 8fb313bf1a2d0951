"""Open-channel hydraulics of a 2D reach: the relations the flume cases are checked against (the depths along
x of a run come from analysis/along_channel.py).

- Belanger (1828): the sequent depths of a hydraulic jump on a horizontal frictionless bed, from the momentum
  balance across it, y2 / y1 = (sqrt(1 + 8 Fr1^2) - 1) / 2 (Chow 1959, Open-Channel Hydraulics, eq. 15-3).
- Critical depth y_c = (q^2 / g)^(1/3) (Chow 1959, eq. 4-8 per unit width).
- Broad-crested weir: q = C_d (2/3)^(3/2) sqrt(g) H1^(3/2), H1 the upstream total head above the crest
  (Bos 1989, Discharge Measurement Structures, 3rd ed., ILRI Publ. 20, per unit width); C_d = 1 is critical
  flow on the crest with no loss.
"""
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
