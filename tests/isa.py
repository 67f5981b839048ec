"""Textbook ISA values the tests compare mavplan's air with, written apart from :mod:`mavplan.air`."""

from __future__ import annotations

import math


def isa_sigma(h_m: float) -> float:
    """The ISA density ratio at ``h_m`` (the textbook troposphere: ``(1 - 0.0065 h / 288.15)^4.25588``)."""
    return (1.0 - 0.0065 * h_m / 288.15) ** 4.25588


def isa_design_climb(h_m: float, eas_mps: float = 22.0, climb_mps: float = 5.0, margin: float = 0.8) -> float:
    """The design climb gradient at ``h_m`` in calm ISA air: margin * TECS_CLMB_MAX * sigma over
    the horizontal part of TAS = EAS / sqrt(sigma)."""
    sigma = isa_sigma(h_m)
    tas, vz = eas_mps / math.sqrt(sigma), margin * climb_mps * sigma
    return vz / math.sqrt(tas**2 - vz**2)
