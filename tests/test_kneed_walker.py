"""McGeer's kneed walker (examples/models/kneed_walker.py), a user model with a phase that
changes dimension: certificates on its cycles and the example script.

Certificates: periodicity re-simulated on the exact map, the guards zero at the phase ends,
energy conserved within each passive phase, the impact losses equal to the slope's work over a
cycle, the exact step against an independent event-dense scipy integration of the same
generated flows, and both fixed-point formulations agreeing."""

import runpy
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from stepmap.optim.core.limit_cycle import fixed_point
from stepmap.optim.core.step_map import step_map

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


@pytest.fixture(scope="module")
def walker():
    import stepmap

    return step_map(stepmap.load_model(str(EXAMPLES / "models" / "kneed_walker.py")))


@pytest.fixture(scope="module")
def gait(walker):
    return fixed_point(walker, [0.24, -1.1, -0.06])


def test_the_stable_gait_and_its_certificates(walker, gait):
    F = walker
    assert gait.ok and gait.stable and gait.max_multiplier < 1
    x = np.array(list(gait.state.values()))
    r = F(x)
    assert r.ok and np.abs(r.next_vector - x).max() < 1e-10
    o = r.outputs
    # passive phases conserve energy; the knee and heel strikes lose it; the slope pays for it
    assert o["energy_before_knee_strike"] == pytest.approx(o["energy"], abs=1e-9)
    assert o["energy_before_heel_strike"] == pytest.approx(o["energy_after_knee_strike"], abs=1e-9)
    knee = o["energy_before_knee_strike"] - o["energy_after_knee_strike"]
    heel = o["energy_before_heel_strike"] - o["energy_after_heel_strike"]
    assert knee > 0 and heel > 0
    assert knee + heel == pytest.approx(o["slope_work"], abs=1e-9)
    # the guards at the phase ends: knee straight at knee strike, both feet on the slope at heel strike
    ends = F.phase_ends(x)
    theta, thigh, shank = ends["unlocked"][:3]
    assert abs(thigh - shank) < 1e-12
    th_l, al_l = ends["locked"][:2]
    assert abs(np.cos(th_l) - np.cos(al_l)) < 1e-12 and np.sin(al_l) > np.sin(th_l)
    # a knee that really flexes, and a gait with the section's sign conventions
    assert 0 < o["knee_strike_time"] < o["step_time"] == pytest.approx(gait.period)


def test_an_unstable_gait_is_reported(walker):
    lc = fixed_point(walker, [0.19, -1.1, -0.1])
    assert lc.ok and not lc.stable and lc.max_multiplier > 1
    assert abs(lc.state["theta"] - 0.2386) > 1e-3            # another cycle than the stable gait


def _scipy_step(m, x, u, p):
    """The same step by solve_ivp (DOP853, dense events) on the generated flows and maps."""
    fns = m.functions
    c = np.asarray(fns["constants"](x, u, p)).ravel()
    z = np.asarray(fns["entry"](x, u, p, c)[0]).ravel()
    for ph in m.meta.phases:
        name = ph.name
        flow, events = fns[f"{name}_flow"], fns[f"{name}_events"]

        def rhs(t, zz):
            return np.asarray(flow(zz, t, c, u, p)[0]).ravel()

        def guard(t, zz):
            g, _, en = events(zz, t, c, u, p)
            return float(g[0]) if float(en[0]) > 0 else 1.0
        guard.terminal, guard.direction = True, -1
        sol = solve_ivp(rhs, (0, 10), z, method="DOP853", rtol=1e-12, atol=1e-12, events=guard)
        assert sol.t_events[0].size, name
        t_end, z_end = sol.t_events[0][0], sol.y_events[0][0]
        z = np.asarray(fns[f"{name}_transition"](z_end, t_end, c, u, p)[0]).ravel()
    return z


def test_exact_step_against_scipy(walker, gait, rng):
    m = walker.model
    u, p = np.zeros(0), m.parameter_vector()
    x0 = np.array(list(gait.state.values()))
    for _ in range(3):
        x = x0 + rng.uniform(-0.01, 0.01, 3)
        r = walker(x)
        assert r.ok
        np.testing.assert_allclose(r.next_vector, _scipy_step(m, x, u, p), rtol=0, atol=1e-8)


@pytest.mark.slow
def test_multiple_shooting_agrees(walker, gait):
    lc = fixed_point(walker, [0.24, -1.1, -0.06], formulation="multiple")
    assert lc.ok, lc.message
    np.testing.assert_allclose(list(lc.state.values()), list(gait.state.values()), atol=1e-9)


@pytest.mark.slow
def test_example_script_runs(monkeypatch, capsys):
    """examples/kneed_walker.py as a user runs it (quick mode)."""
    monkeypatch.setenv("STEPMAP_EXAMPLES_QUICK", "1")
    monkeypatch.chdir(EXAMPLES)
    runpy.run_path(str(EXAMPLES / "kneed_walker.py"), run_name="__main__")
    out = capsys.readouterr().out
    assert "stable gait" in out and "NOT stable" in out and "impact losses" in out
