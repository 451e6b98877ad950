"""The one registry of per-model objects (optim/infra/registry.py): built once, keyed by the
model's module and formulation hash, dropped by clear()."""

import threading
import time

import numpy as np

from stepmap.optim.core.model import builtin_model
from stepmap.optim.core.shooting import trace_step
from stepmap.optim.core.step_map import step_map
from stepmap.optim.infra import registry
from stepmap.optim.infra.registry import ModelKey


def test_step_maps_and_tracers_are_built_once_and_clear_drops_them():
    m = builtin_model("simplest_walker")
    F = step_map(m)
    assert step_map("simplest_walker") is F and step_map(F.model) is F
    x, u = [-0.19, 0.4, 0.2], [-0.4]
    trace_step(m, x, u)
    assert registry.count("step_map", m) == 1 and registry.count("step_tracer", m) == 1
    other = builtin_model("compass_gait")
    G = step_map(other)
    dropped = registry.clear(m)
    assert dropped >= 3                      # the step map, the tracer, the generated module
    assert registry.count(model=m) == 0 and registry.count("step_map", other) == 1
    assert step_map(m) is not F              # built again
    assert step_map(other) is G              # the other model's stayed
    registry.clear()
    assert registry.count() == 0
    assert step_map(other) is not G


def test_a_model_with_another_formulation_hash_is_another_entry():
    key = ModelKey("walker", "a" * 64)
    changed = ModelKey("walker", "b" * 64)
    first = registry.get("test_thing", key, 1, object)
    assert registry.get("test_thing", key, 1, object) is first
    assert registry.get("test_thing", changed, 1, object) is not first
    assert registry.get("test_thing", key, 2, object) is not first
    registry.clear(key)
    assert registry.count("test_thing", key) == 0 and registry.count("test_thing", changed) == 1
    registry.clear(changed)


def test_keep_drops_the_least_recently_used():
    key = ModelKey("walker", "c" * 64)
    objs = [registry.get("test_kept", key, i, object, keep=2) for i in range(2)]
    assert registry.get("test_kept", key, 0, object, keep=2) is objs[0]      # 0 is now the most recent
    registry.get("test_kept", key, 2, object, keep=2)                        # drops 1
    assert registry.count("test_kept") == 2
    assert registry.get("test_kept", key, 0, object, keep=2) is objs[0]
    assert registry.get("test_kept", key, 1, object, keep=2) is not objs[1]
    registry.clear(key)


def test_threads_asking_at_once_build_one_object():
    key = ModelKey("walker", "d" * 64)
    builds = []

    def build():
        builds.append(1)
        time.sleep(0.05)
        return object()

    got = []
    threads = [threading.Thread(target=lambda: got.append(registry.get("test_once", key, (), build)))
               for _ in range(4)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert len(builds) == 1 and len({id(g) for g in got}) == 1
    registry.clear(key)


def test_a_failed_build_is_not_registered():
    key = ModelKey("walker", "e" * 64)

    def fail():
        raise RuntimeError("no")

    for _ in range(2):
        try:
            registry.get("test_failing", key, (), fail)
        except RuntimeError:
            pass
    assert registry.count("test_failing") == 0
    assert isinstance(registry.get("test_failing", key, (), lambda: np.zeros(1)), np.ndarray)
    registry.clear(key)
