"""The simplest walking model on level ground with a hip spring and push-off (Kuo 2002): ch. 3.

The same limit as ``simplest_walker`` with gamma = 0, a torsional hip spring k (torque -k phi,
eq 3.2) and an impulsive push-off P along the trailing leg just before foot-strike; the impact
map from angular momentum then equals eqs 3.5-3.6.
"""

from ..model import Model
from . import midstance_walker


def build(scuffing: bool = False) -> Model:
    return midstance_walker.build(
        "kuo_walker",
        doc="Point-mass hip, massless point feet, level ground, hip spring k; section at mid-stance; "
            "controls: foot placement phi_minus and push-off P (3.4).",
        thesis="ch. 3, eqs 3.1-3.8; Kuo 2002",
        level_ground=True, scuffing=scuffing)
