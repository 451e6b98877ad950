"""`stepmap bench` (tools/bench.py): the problems it times are the ones it says it times.

Certificates: the user-model benchmark's baseline OCLF step (thesis eqs 4.7-4.8) is solved from its
start and meets the decrease condition on the exact map, where the passive step does not; its S
solves the discrete Lyapunov equation of the passive cycle; a failed first OCLF solve is recorded
as failed beside its time."""

import numpy as np
import pytest

from stepmap.optim.core.limit_cycle import fixed_point
from stepmap.optim.core.step_map import step_map
from stepmap.tools.bench import PIPELINE_ALPHA, PipelineCase, _pipeline_times, compass_gait_baseline, first_oclf
from toy_models import kicked_ball_declaration


def test_the_compass_gait_baseline_oclf_is_solved_and_needs_the_torque():
    case = compass_gait_baseline()
    F = step_map("compass_gait")
    u = F.model.control_vector(dict(case.controls or {}))
    lc = fixed_point(F, np.asarray(case.guess), u)
    assert lc.ok and lc.max_multiplier < 1                     # the passive cycle is stable
    x_star = np.array(list(lc.state.values()))
    oc, x0 = first_oclf(case, F, x_star, u)
    S = oc.lyapunov.S
    A = np.asarray(F.jacobian(x_star, u).dx_dx)
    np.testing.assert_allclose(A.T @ S @ A - S, -np.eye(3), atol=1e-9)
    assert np.all(np.linalg.eigvalsh(S) > 0)

    def V(x):
        return float((x - x_star) @ S @ (x - x_star))

    passive = F(x0, u)
    assert passive.ok and V(passive.next_vector) > (1 - PIPELINE_ALPHA) * V(x0)
    sol = oc.solve(x0, warm=u)
    assert sol.ok, sol.message
    torqued = F(x0, F.model.control_vector(sol.controls))
    assert torqued.ok and V(torqued.next_vector) <= (1 - PIPELINE_ALPHA) * V(x0) + 1e-9
    assert sol.controls["tau"] != pytest.approx(0.0, abs=1e-3)


@pytest.mark.slow
def test_a_failed_first_oclf_solve_is_recorded_as_failed():
    """The ball's kick limited to 0.1 m/s (its cycle's is 1 m/s) cannot keep it near the cycle:
    v' <= e v + 0.1 is far below v* (compiles into an empty cache: ~15 s)."""
    case = PipelineCase("ball", lambda: kicked_ball_declaration("bench_ball").builder.freeze(),
                        oclf={"controls": {"P": (0.0, 0.1)}})
    out = _pipeline_times(case)
    assert out["first_oclf_status"] == "infeasible"
    assert out["first_oclf_s"] > 0


def test_startup_commands_are_timed_warm_in_turns_and_a_revision_without_one_gets_nan(tmp_path, monkeypatch):
    """`stepmap bench`'s start-up figures (issue 27.3) time warm processes: each command runs first
    with STEPMAP_COMPILE=foreground (what it compiles is in the cache before it is timed), then
    without, the packages taking turns; a package whose command fails gets NaN, not a crash."""
    import math

    from stepmap.tools import bench

    log = tmp_path / "runs.txt"
    record = ("import os, sys; sys.path.insert(0, os.environ.get('PYTHONPATH', '')); "
              f"open({str(log)!r}, 'a').write(os.environ.get('PYTHONPATH', 'here') + ' ' "
              "+ os.environ.get('STEPMAP_COMPILE', 'default') + chr(10)); "
              "sys.exit(int(os.path.isfile(os.path.join(os.environ.get('PYTHONPATH', ''), 'no'))))")
    monkeypatch.setattr(bench, "STARTUP_COMMANDS", {"startup_record_s": ["-c", record]})
    other = tmp_path / "other"
    other.mkdir()
    out = bench.startup_seconds({"here": None, "other": other}, rounds=2)
    runs = log.read_text().splitlines()
    assert runs == ["here foreground", f"{other} foreground", "here default", f"{other} default",
                    f"{other} default", "here default"]
    assert set(out) == {"here", "other"} and all(v > 0 for f in out.values() for v in f.values())
    assert set(out["here"]) == {"startup_record_s", "startup_record_cpu_s"}
    (other / "no").write_text("")                       # the other package's command now fails
    out = bench.startup_seconds({"here": None, "other": other}, rounds=1)
    assert math.isnan(out["other"]["startup_record_s"]) and out["here"]["startup_record_s"] > 0
