"""Targets compute, then render: the report comes from the saved data alone (``--render-only``)."""

import json
import shutil

import pytest

from stepmap.tools import reproduce
from stepmap.tools.cli import main
from stepmap.tools.reproduce import Context, Report, render_target, run_target


def rendered_again(name: str, tmp_path, ctx: Context) -> tuple[str, str]:
    """(report.md of a full run, report.md rendered from a copy of its data.json alone in a fresh
    folder, with a context that differs in every field a render must not read)."""
    run_target(name, ctx)
    first = (tmp_path / "run" / name / "report.md").read_text()
    fresh = tmp_path / "fresh" / name
    fresh.mkdir(parents=True)
    shutil.copy(tmp_path / "run" / name / reproduce.DATA_FILE, fresh / reproduce.DATA_FILE)
    other = Context(out=fresh, quick=not ctx.quick, seed=ctx.seed + 1000, workers=7, scheduler="tcp://nowhere:1",
                    resume=not ctx.resume)
    render_target(name, other)
    return first, (fresh / "report.md").read_text()


@pytest.fixture
def toy_targets(monkeypatch):
    """Two toy targets: one whose render reads its data only, one whose render reads the context."""
    reproduce.load_targets()

    def compute(ctx):
        return {"n": 3 if ctx.quick else 30, "seed": ctx.seed, "values": [0.5, float("nan")]}

    def good(data, ctx):
        return Report("toy", "Toy", f"{data['n']} values from seed {data['seed']}: {data['values']}")

    def bad(data, ctx):
        return Report("toy-bad", "Toy", f"{3 if ctx.quick else 30} values from seed {ctx.seed}")

    monkeypatch.setitem(reproduce.REGISTRY, "toy", reproduce.Target("toy", "toy", compute, good))
    monkeypatch.setitem(reproduce.REGISTRY, "toy-bad", reproduce.Target("toy-bad", "toy", compute, bad))


def test_render_only_repeats_the_report_from_the_data(tmp_path, toy_targets):
    first, again = rendered_again("toy", tmp_path, Context(out=tmp_path / "run", quick=True, seed=4))
    assert first == again and "3 values from seed 4: [0.5, None]" in first      # NaN is saved as null
    saved = json.loads((tmp_path / "run" / "toy" / "data.json").read_text())
    assert saved["target"] == "toy" and saved["data"]["n"] == 3


def test_a_render_that_reads_the_context_is_caught(tmp_path, toy_targets):
    first, again = rendered_again("toy-bad", tmp_path, Context(out=tmp_path / "run", quick=True, seed=4))
    assert first != again


def test_renders_needs_its_target_first():
    with pytest.raises(ValueError, match="no target"):
        reproduce.renders("no-such-target")(lambda data, ctx: None)


def test_render_only_without_data_is_a_user_error(tmp_path, capsys, toy_targets):
    code = main(["reproduce", "toy", "--render-only", "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "data.json" in err[0]


def test_render_only_from_the_command_line(tmp_path, capsys, toy_targets):
    assert main(["reproduce", "toy", "--quick", "--seed", "2", "--out", str(tmp_path)]) == 0
    first = (tmp_path / "toy" / "report.md").read_text()
    (tmp_path / "toy" / "report.md").unlink()
    capsys.readouterr()
    assert main(["reproduce", "toy", "--render-only", "--out", str(tmp_path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["n"] == 3
    assert (tmp_path / "toy" / "report.md").read_text() == first


def test_every_target_computes_then_renders():
    targets = reproduce.load_targets()
    assert len(targets) >= 14 and all(t.render is not None for t in targets.values())


def test_a_target_without_a_render_is_refused(monkeypatch):
    monkeypatch.setitem(reproduce.REGISTRY, "no-render", reproduce.Target("no-render", "", lambda ctx: {}))
    with pytest.raises(RuntimeError, match="without a render.*no-render"):
        reproduce.load_targets()


def test_fixed_points_renders_from_its_data(tmp_path):
    first, again = rendered_again("fixed-points", tmp_path, Context(out=tmp_path / "run", quick=True, seed=0))
    assert first == again and "passive cycle at gamma = 0.009: mid-stance rate theta_dot_0" in first
