"""Each learner learns: short runs on a 4-link reach/constant, where all-zero weights (uniformly
random bits) end ~4.1 link lengths from the target on average."""

import numpy as np
import pytest
from runs import run, tiny

from snn_arm import learners, results, runner
from snn_arm import spec as spec_lib

# (learner, hyperparameters, episodes, the largest last-200 / first-100 distance ratio allowed)
LEARNING = [
    ("vf_global", {}, 1500, 0.3),                # the thesis's best: near the target
    ("vf_local", {"alpha": 0.05}, 2000, 0.3),
    ("cma_es", {}, 2000, 0.5),                   # minimises -return: closer, not farther
    ("reinforce", {"alpha": 0.1}, 2000, 0.85),   # improves, then stalls at a local optimum (thesis 5.1.1)
]


@pytest.mark.parametrize("learner, params, episodes, ratio", LEARNING)
def test_every_learner_learns(learner, params, episodes, ratio):
    for seed in range(3):
        spec = spec_lib.parse_spec(dict(domain="reach", task="constant", task_kwargs={"n_links": 4},
                                        methods=[{"learner": learner, **params}]))
        env = spec_lib.make_env(spec, seed)
        agent = spec_lib.make_learner(spec.methods[0], env, seed)
        observe = learners.observer(agent)
        d = [runner.play_episode(env, agent.act, observe)["final_distance"] for _ in range(episodes)]
        assert np.mean(d[:100]) > 3.5, "untrained, the bits are uniformly random"
        assert np.mean(d[-200:]) < ratio * np.mean(d[:100]), (seed, np.mean(d[:100]), np.mean(d[-200:]))


def test_the_greedy_evaluation_plays_the_top_neuron_of_every_population(tmp_path):
    """The run file's evaluations at the snapshot episodes equal the distance of the greedy action
    of that snapshot's weights, recomputed here (argmax per population, played once)."""
    data = tiny(runs=1, episodes=100, eval_every=10, task_kwargs={"n_links": 4},
                methods=[{"name": "VF global", "learner": "vf_global", "beta": 1.0}])
    spec, _ = run(tmp_path, data, workers=1)
    env = spec_lib.make_env(spec, 0)
    with np.load(results.run_path(tmp_path, spec.methods[0], 0)) as z:
        evals = dict(zip(z["eval_episode"].tolist(), z["eval_distance"]))
        for episode, weights in zip(z["snapshot_episodes"].tolist(), z["snapshots"]):
            if episode not in evals:
                continue
            u = weights[0].reshape(-1, 2)  # one state neuron; 2-neuron (binary) populations
            assert (u[:, 0] != u[:, 1]).all(), "no ties, so the greedy action is unique"
            env.reset()
            step = env.step(u.argmax(axis=1).astype(np.int8))
            assert evals[episode] == pytest.approx(-step.reward, abs=1e-9), episode
