"""vf_global_novelty: VF global with traces whose rewards gain novelty / sqrt(n(s')), on hand-computed
steps; its checkpoint keeps the visit counts, so a resumed run is the plain one; bad input is named."""

import math

import numpy as np
import pytest
from dm_env import specs

from snn_arm import learners, runner
from snn_arm import network as net
from snn_arm import spec as spec_lib
from snn_arm.learners.novelty import VFGlobalNovelty


def _network(n_states):
    return net.Network({"s": specs.DiscreteArray(n_states)}, specs.BoundedArray((1,), np.int8, 0, 1))


def _s(i):
    return {"s": np.int64(i)}


def test_novelty_by_hand():
    # test_delayed_learners' episode of VF global with traces (states 0, 1, 2, rewards 1, 0, 2), each
    # state new: the two steps that go on gain 0.5 / sqrt(1), the last one (terminal) nothing.
    network = _network(3)
    network.theta[:] = [[1.0, 0.0], [0.0, 2.0], [0.5, 0.0]]
    learner = VFGlobalNovelty(network, learners.EpsilonGreedy(0.0), alpha=0.1, gamma=0.9, lam=0.5, seed=0,
                              novelty=0.5)
    learner.act(_s(0))
    learner.observe(1.0, last=False)
    learner.act(_s(1))
    # delta = 1 + 0.5 + 0.9 * 2 - 1 = 2.3 on e(0, 0) = 1
    assert network.theta[0, 0] == pytest.approx(1.23)
    learner.observe(0.0, last=False)
    learner.act(_s(2))
    # delta = 0 + 0.5 + 0.9 * 0.5 - 2 = -1.05 on e(0, 0) = 0.45, e(1, 1) = 1
    assert network.theta[0, 0] == pytest.approx(1.23 - 0.105 * 0.45)
    assert network.theta[1, 1] == pytest.approx(2 - 0.105)
    learner.observe(2.0, last=True)  # terminal: delta = 2 - 0.5 = 1.5, no bonus; e = 0.2025, 0.45, 1
    assert network.theta == pytest.approx(np.array([[1.23 - 0.105 * 0.45 + 0.15 * 0.2025, 0.0],
                                                    [0.0, 1.895 + 0.15 * 0.45],
                                                    [0.65, 0.0]]))
    assert learner.visits.tolist() == [1, 1, 1]


def test_the_bonus_falls_with_the_visits_and_a_cut_off_earns_it():
    network = _network(1)
    network.theta[:] = [[1.0, 0.0]]
    learner = VFGlobalNovelty(network, learners.EpsilonGreedy(0.0), alpha=0.1, gamma=0.5, lam=1.0, seed=0,
                              novelty=1.0)
    learner.act(_s(0))                                  # visit 1
    learner.observe(0.0, last=True, next_observation=_s(0))  # cut off: s' = 0 is visit 2, Q(s', a') = 1
    theta = 1 + 0.1 * (0 + 1 / math.sqrt(2) + 0.5 * 1 - 1)
    assert network.theta[0, 0] == pytest.approx(theta)
    learner.act(_s(0))                                  # visit 3, a new episode: nothing pending
    assert network.theta[0, 0] == pytest.approx(theta)
    learner.observe(0.0, last=False)
    learner.act(_s(0))                                  # visit 4: delta = 0 + 1/2 + 0.5 theta - theta
    assert network.theta[0, 0] == pytest.approx(theta + 0.1 * (0.5 - 0.5 * theta))
    assert learner.visits.tolist() == [4]


def test_the_checkpoint_keeps_the_visits():
    learner = learners.make("vf_global_novelty", _network(3), {"gamma": 0.9, "novelty": 0.3}, seed=0)
    for s in (0, 2, 2):
        learner.act(_s(s))
        learner.observe(0.0, last=False)
    learner.observe(0.0, last=True)
    fresh = learners.make("vf_global_novelty", _network(3), {"gamma": 0.9, "novelty": 0.3}, seed=0)
    fresh.restore(learners.data_state(learner))
    assert fresh.visits.tolist() == [1, 0, 2]
    with pytest.raises(ValueError, match=r"visit counts: 3 counts >= 0 expected, got shape \(2,\)"):
        fresh.restore({**learner.state(), "visits": np.zeros(2)})


@pytest.mark.parametrize("method, message", [
    ({"learner": "vf_global_novelty"}, r"methods\[0\]: vf_global_novelty: .* needs gamma > 0, got gamma = 0"),
    ({"learner": "vf_global_novelty", "gamma": 0.9, "novelty": 0}, r"methods\[0\].novelty: must be > 0"),
    ({"learner": "vf_global_novelty", "gamma": 0.9, "hidden": 4}, r"traces need the two-layer network"),
])
def test_bad_novelty_params_are_named(method, message):
    with pytest.raises(ValueError, match=message):
        spec_lib.parse_spec({"domain": "navigate", "task": "generated_sparse", "runs": 1, "episodes": 2,
                             "methods": [method]}, name="bad")


def test_a_resumed_novelty_run_is_the_plain_one(tmp_path, monkeypatch):
    from runs import arrays, assert_same_arrays, stop_after

    spec = spec_lib.parse_spec({"domain": "navigate", "task": "generated_sparse", "runs": 1, "episodes": 12,
                                "task_kwargs": {"max_steps": 30}, "eval_every": 4, "methods": [
                                    {"learner": "vf_global_novelty", "alpha": 0.05, "gamma": 0.9, "lambda": 0.5,
                                     "novelty": 1.0}]}, name="tiny")
    runner.run_spec(spec, tmp_path / "plain", workers=1, progress_bar=False)
    expected = arrays(tmp_path / "plain", spec)
    monkeypatch.setattr(runner, "CHECK_SECONDS", -1.0)  # look for a stop request after every episode
    out = tmp_path / "stopped"
    runner.prepare(spec, out, resume=False)
    for stop_at in (3, 7):
        with pytest.raises(runner.Interrupted):
            runner.run_job(spec, 0, 0, out, should_stop=stop_after(stop_at))
    assert runner.run_job(spec, 0, 0, out) == "done"
    assert_same_arrays(expected, arrays(out, spec))
