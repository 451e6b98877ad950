"""The simplest walking model (Garcia et al. 1998) with a hip actuator: thesis ch. 2.

The limit m/M -> 0 of the compass gait with point feet, taken symbolically; the derived
equations equal eqs 2.3, 2.4 (single stance) and 2.6-2.9 (foot-strike), with the collision
event 2.5 (step-down h) and the failure modes of 2.3.2 (falling backwards, flight phase eq 2.10).
"""

from ..model import Model
from . import midstance_walker


def build(scuffing: bool = False) -> Model:
    return midstance_walker.build(
        "simplest_walker",
        doc="Point-mass hip, massless point feet, slope gamma; section at mid-stance; "
            "foot placement phi_minus through a time-based swing trajectory (2.4.3).",
        thesis="ch. 2, eqs 2.2-2.10, 2.19-2.20; Garcia et al. 1998",
        level_ground=False, scuffing=scuffing)
