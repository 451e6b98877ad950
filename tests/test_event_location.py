"""Event location when the guard's rate vanishes at the grid state (optim/core/integrate.py).

Found on the ch. 7 grid (thesis 7.4.2.1): theta = 0.035, y = 1.01, Pb = Pt = 7 gives a stance so
short that the take-off guard 1 - l is crossed in the RK step that starts on the l' = 0 kink,
where d(1 - l)/dt = 0; the Henon step used to divide by it and returned a "successful" step
with a next apex of 1e27.  The independent scipy DOP853 reference (eqs 7.4-7.5) is the judge.
"""

import numpy as np
import pytest

from stepmap.optim.core import reference
from stepmap.optim.core.step_map import step_map


@pytest.mark.parametrize("row", [(0.5, 1.01, 0.035, 7.0, 7.0), (0.8333, 1.01, 0.035, 6.2222, 5.4444),
                                 (1.0, 1.01, 0.035, 7.0, 6.2222)])
def test_short_stance_matches_reference(row):
    F = step_map("hopper_nondim")
    r = F(np.array(row[:2]), np.array(row[2:]))
    ref = reference.hopper_nondim_step(*row)
    assert r.failure == ref.failure
    np.testing.assert_allclose(r.next_vector, ref.next_state, rtol=0, atol=1e-7)
    assert r.outputs["t_stance"] == pytest.approx(ref.outputs["t_stance"], abs=1e-7)
    assert r.outputs["energy"] == pytest.approx(ref.outputs["energy"], abs=1e-7)
