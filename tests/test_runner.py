import json

import numpy as np
import pytest
from runs import arrays, assert_same_arrays, run, stop_after, tiny

from snn_arm import results, runner
from snn_arm import spec as spec_lib


def test_runner_writes_runs_snapshots_and_summary(tmp_path):
    spec, summary = run(tmp_path, tiny(episodes=120), workers=1)
    for m in spec.methods:
        for r in range(spec.runs):
            with np.load(results.run_path(tmp_path, m, r)) as z:
                assert z["final_distance"].shape == (120,) and z["return"].shape == (120,)
                assert np.allclose(z["final_distance"], -z["return"])  # reach: reward = -distance
                assert z["snapshot_episodes"].tolist() == [1, 10, 100, 120]
                assert z["snapshots"].shape == (4, 1, 12)
                assert z["eval_episode"][-1] == 120
    assert set(summary["methods"]) == {"VF global", "CMA-ES"}
    on_disk = json.loads((tmp_path / "results.json").read_text())
    assert on_disk["spec"]["episodes"] == 120 and "mujoco" in on_disk["versions"]
    assert not list(tmp_path.rglob("*.tmp")) and not list(tmp_path.rglob("*.ckpt"))


def test_summary_says_what_the_run_files_say(tmp_path):
    """Every number of results.json, recomputed here from the per-episode arrays."""
    data = dict(domain="navigate", task="default", runs=2, episodes=40, seed=3, eval_every=5,
                task_kwargs={"n_links": 3, "grid": "T......\n.......\n...B...\n", "max_steps": 25},
                methods=[{"name": "VF global", "learner": "vf_global", "alpha": 0.001, "beta": 50.0}])
    spec, summary = run(tmp_path, data, workers=1)
    m = summary["methods"]["VF global"]
    tail = 2  # ceil(5 % of 40)
    assert summary["last5_episodes"] == tail
    hits_seen = walls_seen = 0
    for r in range(2):
        with np.load(results.run_path(tmp_path, spec.methods[0], r)) as z:
            final, hit, wall, ret = z["final_distance"], z["hit"], z["wall_hit"], z["return"]
            assert m["last5_final_distance_per_run"][r] == pytest.approx(final[-2:].sum() / 2, abs=1e-5)
            assert m["last5_return_per_run"][r] == pytest.approx(ret[-2:].sum() / 2, abs=1e-5)
            assert m["last5_hit_rate_per_run"][r] == pytest.approx(hit[-2:].sum() / 2)
            hits_seen += hit[-2:].sum()
            walls_seen += wall[-2:].sum()
            first = [e for e, h in zip(z["eval_episode"], z["eval_hit_rate"]) if h == 1.0]
            assert m["first_greedy_hit_episode"][r] == (int(first[0]) if first else None)
            assert z["eval_episode"].tolist() == list(range(5, 41, 5))
    assert m["last5_hit_rate_mean"] == pytest.approx(hits_seen / 4)
    assert m["last5_wall_hit_rate_mean"] == pytest.approx(walls_seen / 4)
    assert m["last5_final_distance_mean"] == pytest.approx(np.mean(m["last5_final_distance_per_run"]))


def test_first_greedy_hit_is_the_first_evaluation_where_every_episode_hits(tmp_path):
    """docs/experiments.md: the first evaluation at which the greedy policy hit in *every* evaluation
    episode; a run whose evaluations only ever partly hit never had one."""
    spec, _ = run(tmp_path, tiny(runs=2, eval_every=10, eval_episodes=2, methods=tiny()["methods"][:1]), workers=1)
    for r, rates in enumerate([[0.0, 0.5, 1.0, 0.5], [0.5, 0.5, 0.5, 0.5]]):  # evaluations after 10, 20, 30, 40
        path = results.run_path(tmp_path, spec.methods[0], r)
        with np.load(path) as z:
            arrays = dict(z)
        np.savez_compressed(path, **{**arrays, "eval_hit_rate": np.array(rates)})
    assert results.summarise(spec, tmp_path)["methods"]["VF global"]["first_greedy_hit_episode"] == [30, None]


def test_navigate_runs_record_steps_and_walls(tmp_path):
    data = dict(domain="navigate", task="default", runs=1, episodes=3, seed=0,
                task_kwargs={"n_links": 3, "grid": "T......\n.......\n...B...\n", "max_steps": 30},
                methods=[{"learner": "vf_global", "alpha": 0.001, "beta": 50.0}])
    spec, _ = run(tmp_path, data, workers=1)
    with np.load(results.run_path(tmp_path, spec.methods[0], 0)) as z:
        assert ((z["steps"] >= 1) & (z["steps"] <= 30)).all()
        assert (z["wall_hit"] | z["hit"] | (z["steps"] == 30)).all()  # how each episode ended


def test_runs_are_independent_and_methods_share_a_run_s_states(tmp_path):
    """Each run has its own task and learner seeds; within a run every method sees the same
    task seed (the same state sequence), so methods compare on the same states."""
    data = tiny(task="binary", runs=3, methods=[{"name": "VF global", "learner": "vf_global"},
                                                {"name": "VF local", "learner": "vf_local"}])
    spec, _ = run(tmp_path, data, workers=1)
    got = arrays(tmp_path, spec)
    seeds = {(m, r): got[(m, r, "seeds")] for m in ("VF global", "VF local") for r in range(3)}
    env_seeds = {r: {int(seeds[(m, r)][0]) for m in ("VF global", "VF local")} for r in range(3)}
    assert all(len(s) == 1 for s in env_seeds.values())               # shared within a run
    assert len({next(iter(s)) for s in env_seeds.values()}) == 3      # different between runs
    assert len({int(s[2]) for s in seeds.values()}) == 6              # a learner seed per method and run
    returns = [got[("VF global", r, "return")] for r in range(3)]
    assert not np.array_equal(returns[0], returns[1]) and not np.array_equal(returns[1], returns[2])


def test_same_results_whatever_the_worker_count(tmp_path):
    spec, _ = run(tmp_path / "one", tiny(), workers=1)
    run(tmp_path / "two", tiny(), workers=2)
    assert_same_arrays(arrays(tmp_path / "one", spec), arrays(tmp_path / "two", spec))
    other = spec_lib.parse_spec(tiny(seed=2), name="tiny")
    runner.run_spec(other, tmp_path / "other", workers=1, progress_bar=False)
    a, c = arrays(tmp_path / "one", spec), arrays(tmp_path / "other", other)
    assert any(not np.array_equal(a[k], c[k]) for k in a)


@pytest.mark.parametrize("data, together", [
    (tiny(task="binary", task_kwargs={"n_links": 4}, runs=2, episodes=150, eval_every=37,
          methods=[{"learner": "vf_global"}, {"learner": "cma_es"}, {"learner": "reinforce"},
                   {"name": "traces", "learner": "vf_global", "gamma": 0.5},
                   {"name": "hidden", "learner": "vf_global", "hidden": 2},
                   {"name": "baseline", "learner": "actor_critic", "gamma": 0.0, "lambda": 0.0}]), [0, 2, 3, 5]),
    (tiny(task="complex_bit", task_kwargs={}, runs=4, episodes=60,
          methods=[{"learner": "vf_local", "epsilon": 0.1}, {"name": "softmax", "learner": "vf_local", "beta": 3.0}]),
     [0, 1]),
    (dict(domain="navigate", task="default", runs=4, episodes=6, seed=2,
          methods=[{"learner": "vf_global", "alpha": 0.001, "beta": 50.0}]), [0]),
    # traces: episodes ended by a wall or the target, and cut off by the time limit (the TD target's bootstrap)
    (dict(domain="navigate", task="default_sparse", runs=4, episodes=8, seed=3, task_kwargs={"max_steps": 40},
          methods=[{"learner": "vf_global", "alpha": 0.01, "beta": 5.0, "gamma": 0.9, "lambda": 0.8},
                   {"learner": "vf_local", "alpha": 0.01, "epsilon": 0.2, "gamma": 0.98, "lambda": 0.5},
                   {"learner": "actor_critic"}, {"learner": "reinforce_mc", "gamma": 0.9}]), [0, 1, 2, 3]),
], ids=["reach-binary", "complex_bit", "navigate", "navigate-traces"])
def test_runs_in_lockstep_give_the_files_of_runs_one_by_one(tmp_path, data, together):
    """A method's runs stepped together (one batch of arms, the learners' weights on a run axis):
    the files of its runs one by one, bit for bit (navigate: episodes of different lengths, so the
    runs reach their boundaries apart); the other methods (CMA-ES, a hidden layer) run alone."""
    spec, _ = run(tmp_path / "single", data, workers=1, lockstep=False)
    assert runner.lockstep_methods(spec) == together
    jobs = [(k, r) for k in range(len(spec.methods)) for r in range(spec.runs)]
    for workers in (1, 2):  # every run of those methods steps in lockstep
        groups = runner._groups(jobs, set(together), workers)
        assert sorted(job for lockstep, g in groups if lockstep for job in g) == [j for j in jobs if j[0] in together]
    run(tmp_path / "lockstep", data, workers=1)
    run(tmp_path / "lockstep2", data, workers=2)
    expected = arrays(tmp_path / "single", spec)
    assert_same_arrays(expected, arrays(tmp_path / "lockstep", spec))
    assert_same_arrays(expected, arrays(tmp_path / "lockstep2", spec))


def test_runs_in_lockstep_stopped_and_resumed_equal_runs_never_stopped(tmp_path, monkeypatch):
    data = dict(domain="navigate", task="default", runs=2, episodes=8, seed=4,
                methods=[{"learner": "vf_global", "alpha": 0.001, "beta": 50.0},
                         {"learner": "vf_local", "gamma": 0.9, "lambda": 0.7},  # one-step, and traces
                         {"learner": "actor_critic"}])
    spec, _ = run(tmp_path / "straight", data, workers=1, lockstep=False)
    monkeypatch.setattr(runner, "CHECK_SECONDS", -1.0)
    out = tmp_path / "stopped"
    runner.prepare(spec, out, resume=False)
    jobs = [(k, r) for k in range(3) for r in range(2)]
    for stop_at in (5, 20, 60):
        with pytest.raises(runner.Interrupted):
            runner.run_lockstep(spec, jobs, out, should_stop=stop_after(stop_at))
    assert runner.run_lockstep(spec, jobs, out) == ["done"] * 6
    assert_same_arrays(arrays(tmp_path / "straight", spec), arrays(out, spec))


@pytest.mark.parametrize("task, learner", [("binary", "vf_global"), ("complex_bit", "vf_local"),
                                           ("binary", "cma_es")])
def test_a_run_stopped_and_resumed_equals_one_never_stopped(tmp_path, monkeypatch, task, learner):
    """A job stopped at an episode boundary keeps a data-only checkpoint; resumed (several times),
    it gives the run file of an uninterrupted job bit for bit: weights, sampler, the task's own
    state sequence (many states here) and the greedy evaluation's."""
    data = tiny(task=task, runs=1, episodes=90, eval_every=7, methods=[{"learner": learner}])
    spec = spec_lib.parse_spec(data, name="tiny")
    runner.run_spec(spec, tmp_path / "straight", workers=1, progress_bar=False)
    monkeypatch.setattr(runner, "CHECK_SECONDS", -1.0)  # look for a stop request after every episode
    out = tmp_path / "stopped"
    runner.prepare(spec, out, resume=False)
    for stop_at in (13, 20, 31):
        with pytest.raises(runner.Interrupted):
            runner.run_job(spec, 0, 0, out, should_stop=stop_after(stop_at))
        ckpt = results.run_path(out, spec.methods[0], 0).with_suffix(".ckpt")
        assert ckpt.exists()
        with np.load(ckpt, allow_pickle=False) as z:  # data only: loads without pickle
            assert int(z["episode"]) > 0
    assert runner.run_job(spec, 0, 0, out) == "done"
    assert_same_arrays(arrays(tmp_path / "straight", spec), arrays(out, spec))


def test_resume_refuses_a_different_spec(tmp_path):
    run(tmp_path, tiny(), workers=1)
    with pytest.raises(ValueError, match="pass --resume"):
        run(tmp_path, tiny(), workers=1)
    with pytest.raises(ValueError, match="different spec .*episodes"):
        run(tmp_path, tiny(episodes=41), workers=1, resume=True)
    with pytest.raises(ValueError, match="runs can only grow"):
        run(tmp_path, tiny(runs=1), workers=1, resume=True)


def test_resume_with_more_runs_adds_runs_and_keeps_the_first(tmp_path):
    """Run r's seeds depend on r alone: a folder of 2 runs grown to 3 on resume holds the same
    files as 3 runs made at once, and the first 2 are not recomputed."""
    spec, _ = run(tmp_path / "at_once", tiny(runs=3), workers=1)
    out = tmp_path / "grown"
    run(out, tiny(runs=2), workers=1)
    first = results.run_path(out, spec.methods[0], 0)
    made = first.stat().st_mtime_ns
    run(out, tiny(runs=3), workers=1, resume=True)
    assert first.stat().st_mtime_ns == made
    assert json.loads((out / "spec.json").read_text())["runs"] == 3
    assert_same_arrays(arrays(tmp_path / "at_once", spec), arrays(out, spec))


def test_a_folder_being_grown_still_plots_and_reports_its_summary(tmp_path):
    """While more runs are being made, spec.json asks for them but results.json summarises the runs
    made: plots and the report read the summary's runs, not the unfinished ones."""
    from snn_arm import plots, report

    run(tmp_path / "grown", tiny(runs=2), workers=1)
    runner.prepare(spec_lib.parse_spec(tiny(runs=3), name="tiny"), tmp_path / "grown", resume=True)
    assert json.loads((tmp_path / "grown" / "spec.json").read_text())["runs"] == 3
    spec, runs = plots.load_results(tmp_path / "grown")
    assert spec.runs == 2 and all(len(r) == 2 for r in runs.values())
    assert report.stored_spec(tmp_path, "grown").runs == 2


def test_progress_counts_every_episode_once(tmp_path, monkeypatch):
    """The bar ends at the total: with 2 workers (one shared counter), and after a resume it starts
    from the episodes already done (finished runs and checkpoints)."""
    import tqdm

    bars = []

    class Bar(tqdm.tqdm):
        def close(self):
            bars.append((self.n, self.total, self.initial))
            super().close()

    monkeypatch.setattr(tqdm, "tqdm", Bar)
    spec = spec_lib.parse_spec(tiny(episodes=250), name="tiny")
    runner.run_spec(spec, tmp_path / "a", workers=2, progress_bar=True)
    assert bars[-1][:2] == (1000, 1000)
    out = tmp_path / "b"
    runner.prepare(spec, out, resume=False)
    monkeypatch.setattr(runner, "CHECK_SECONDS", -1.0)
    runner.run_job(spec, 0, 0, out)                              # one run finished: 250
    with pytest.raises(runner.Interrupted):
        runner.run_job(spec, 0, 1, out, should_stop=stop_after(40))  # one checkpointed at episode 40
    runner.run_spec(spec, out, workers=1, resume=True, progress_bar=True)
    assert bars[-1] == (1000, 1000, 290)


def test_a_spec_too_big_for_memory_is_refused_before_any_work(tmp_path):
    # 5e8 episodes pass the time bound; their logs (22 bytes an episode, three copies) need ~31 GiB a run
    spec = spec_lib.parse_spec(tiny(), name="tiny", episodes=5 * 10 ** 8)
    with pytest.raises(ValueError, match=r"episodes: the logs of 1 runs of 500000000 episodes at once would take "
                                         r"30.7 GiB"):
        runner.run_spec(spec, tmp_path / "out", workers=1, progress_bar=False)
    # runs in lockstep (VF global's four, on the one worker) are in memory at once
    spec = spec_lib.parse_spec(tiny(runs=4), name="tiny", episodes=10 ** 8)
    with pytest.raises(ValueError, match=r"episodes: the logs of 4 runs of 100000000 episodes at once would take "
                                         r"24.6 GiB"):
        runner.run_spec(spec, tmp_path / "out", workers=1, progress_bar=False)
    assert not (tmp_path / "out").exists()
