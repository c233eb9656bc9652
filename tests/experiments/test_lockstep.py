"""assistron.experiments.lockstep: episodes stepped together with batched model calls give each
episode what it gets alone, to float tolerance, synchronous and asynchronous (simulated delay)
alike; an episode that fails fails alone; groups are cut balanced from the spec list."""

import numpy as np
import pytest

from assistron.assembly.system import Models
from assistron.experiments.harness import EpisodeSpec, run_episode
from assistron.experiments.lockstep import groups, run_lockstep
from assistron.users.profiles import population

USERS = population(17, seed=100)
CUT_S = 7.0  # the first plans come at ~2.3 s (after the user speaks), the detector at ~4.5 s

# Tolerances, from the measured differences: a batched float32 call differs from a call for one
# sample by <= 3e-6 (chunks, normalized) and 1e-7 (p_it) on this project's AMD EPYC; over 150
# ticks the chaotic simulation grew that to at most 8e-5 rad/s in the executed actions and 3e-3
# in p_it (both users, sync and async; over these 105 ticks less). The bounds leave ~10x of
# room for other CPUs and still catch a wrong row, noise draw or guidance (those change actions
# by 1e-2 and more).
ACTION_TOL = 1e-3  # rad/s
P_IT_TOL = 0.03


def _ticks(store: list):
    def observer(env, user, loop, t):
        rec = loop.records[-1]
        store.append((np.asarray(rec.executed), rec.mode.value, rec.p_it, rec.replanned))

    return observer


def _compare(alone: list, together: list) -> None:
    assert len(alone) == len(together) > 90
    for (a, mode_a, p_a, plan_a), (b, mode_b, p_b, plan_b) in zip(alone, together, strict=True):
        assert np.abs(a - b).max() < ACTION_TOL
        assert mode_a == mode_b and plan_a == plan_b and (p_a is None) == (p_b is None)
        if p_a is not None:
            assert abs(p_a - p_b) < P_IT_TOL


@pytest.mark.parametrize("execution", ["sync", "async"])
def test_two_episodes_in_lockstep_tick_as_they_do_alone(execution):
    specs = [EpisodeSpec("assistron", USERS[i], 100 + i, time_limit_s=CUT_S, execution=execution)
             for i in (0, 5)]  # fmt: skip
    alone = [[] for _ in specs]
    for spec, store in zip(specs, alone, strict=True):
        run_episode(spec, Models(), observer=_ticks(store))
    together = [[] for _ in specs]
    stats: dict[str, list[int]] = {}
    results = run_lockstep(specs, Models(), observers=[_ticks(s) for s in together], stats=stats)
    assert all(r.key == s.key for r, s in zip(results, specs, strict=True))
    for a, b in zip(alone, together, strict=True):
        _compare(a, b)
    # the episodes really were batched: one call for both, for plans and the detector
    assert 2 in stats["plan"] and stats["detect"]


def test_an_episode_that_raises_fails_alone_and_the_other_finishes():
    specs = [EpisodeSpec("direct", USERS[i], 100 + i, time_limit_s=2.0) for i in (0, 1)]

    def boom(env, user, loop, t):
        if t > 1.0:
            raise RuntimeError("observer failed")

    out = run_lockstep(specs, Models(), observers=[boom, None])
    assert isinstance(out[0], RuntimeError) and "observer failed" in str(out[0])
    alone = run_episode(specs[1], Models())
    assert out[1].to_dict() == alone.to_dict()  # Direct: no model, bit for bit


def test_groups_are_consecutive_and_balanced():
    specs = list(range(17))
    assert [len(g) for g in groups(specs, 16)] == [9, 8]
    assert [len(g) for g in groups(specs, 8)] == [6, 6, 5]
    assert [x for g in groups(specs, 5) for x in g] == specs
    assert groups(specs, 1) == [[x] for x in specs]
    assert groups([], 4) == []
    with pytest.raises(ValueError, match=">= 1"):
        groups(specs, 0)


@pytest.mark.parametrize("command", ["scene-recovery", "blending"])
def test_the_lockstep_and_render_flags_reach_the_sweep(monkeypatch, tmp_path, command):
    from assistron.app import cli
    from assistron.experiments import ablation, scene_recovery, sweep

    seen: dict = {}

    def fake_sweep(specs, *args, **kwargs):
        seen.update(specs=list(specs), **kwargs)
        return []

    monkeypatch.setattr(sweep, "run_sweep", fake_sweep)
    monkeypatch.setattr(scene_recovery, "report", lambda *a, **k: {"markdown": ""})
    monkeypatch.setattr(ablation, "report", lambda *a, **k: {"markdown": ""})
    base = ["experiment", command, "--users", "2", "--out", str(tmp_path)]
    assert cli.main(base) == 0
    assert seen["lockstep"] == 16 and {s.render_at for s in seen["specs"]} == {"consumer"}
    assert cli.main([*base, "--lockstep", "1", "--render", "full"]) == 0
    assert seen["lockstep"] == 1 and {s.render_at for s in seen["specs"]} == {"full"}
    assert cli.main([*base, "--lockstep", "0"]) == 2  # a UserError: exit 2, naming the fix
