"""The hopper-policy report's (thesis ch. 4) experiments checked on their own; the --quick run's
data (tabulation, the three policies, verification, robustness, the UKF study) is checked on the
main job in tests/test_main_job.py."""

import numpy as np


def test_damping_energy_drop_of_the_periodic_motion_is_the_printed_one():
    """4.4.3.5: damping c_v = 100 and 200 N s/m reduce the total energy of the periodic motion
    (x* = {5, 1.3} with its own controls u* = {0.3465, 0, 0}) at the next step by 6 % and 10 %
    (printed to the percent); the energy lost is the damper's work, TE0 - TE1 > 0, growing with c_v."""
    from stepmap.optim.core.limit_cycle import fixed_point
    from stepmap.optim.core.step_map import step_map

    lc = fixed_point("hopper", [5.0, 1.3], free=("theta",))
    p, F = dict(lc.parameters), step_map("hopper")

    def TE(x):
        return p["m"] * (x[0] ** 2 / 2 + p["g"] * x[1])
    drops = {}
    for cv in (100.0, 200.0):
        r = F([5.0, 1.3], list(lc.controls.values()), parameters={**p, "c_v": cv})
        drops[cv] = 1 - TE(list(r.next_state.values())) / TE([5.0, 1.3])
    assert round(100 * drops[100.0]) == 6 and round(100 * drops[200.0]) == 10
    assert 0 < drops[100.0] < drops[200.0]


def test_normal_noise_reads_sigma_as_a_standard_deviation():
    """ControlNoise / SensorNoise with distribution="normal": sigma N(0, 1) (one-sided controls:
    sigma |N(0, 1)|, mean sigma sqrt(2 / pi)); uniform keeps sigma U(low, high); a bad name exits 2."""
    import pytest

    from stepmap.errors import InputError
    from stepmap.optim.studies.disturbances import ControlNoise, SensorNoise
    from stepmap.optim.studies.robustness import StepInputs

    rng, n, s = np.random.default_rng(0), 200_000, 0.3
    two = ControlNoise(["a", "b"], ["a"], s, distribution="normal").applied_controls(np.zeros((n, 2)), None, rng)
    one = ControlNoise(["a", "b"], ["b"], s, 0.0, 1.0, distribution="normal").applied_controls(np.zeros((n, 2)), None, rng)
    assert abs(two[:, 0].std() - s) < 0.01 * s and abs(two[:, 0].mean()) < 0.01 and not two[:, 1].any()
    assert one[:, 1].min() >= 0 and abs(one[:, 1].mean() - s * np.sqrt(2 / np.pi)) < 0.01 * s
    inputs = StepInputs(0, np.zeros((n, 1)), np.zeros((n, 1)), np.zeros((n, 0)), np.arange(n))
    SensorNoise(["y"], ["y"], s, distribution="normal").before_control(inputs, rng)
    assert abs(inputs.measured.std() - s) < 0.01 * s and not inputs.true_state.any()
    uni = ControlNoise(["a"], ["a"], s).applied_controls(np.zeros((n, 1)), None, rng)
    assert uni.max() <= s and abs(uni.std() - s / np.sqrt(3)) < 0.01 * s
    with pytest.raises(InputError, match="distribution"):
        ControlNoise(["a"], ["a"], s, distribution="gauss")
