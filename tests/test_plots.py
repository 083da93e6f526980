"""The figures of ``snn-arm plot``: made from result files, every one written and readable."""

import shutil

import matplotlib.image
import numpy as np
import pytest

from snn_arm import cli, plots, runner, suite
from snn_arm import spec as spec_lib

# A 9 x 9 map for a 3-link arm: base in the centre, the end effector starts 3 cells to +x.
TINY_MAP = """\
.........
.........
..####...
..#T.....
..#......
....B..S.
.........
.........
.........
"""


@pytest.fixture(scope="module")
def reach_dir(tmp_path_factory):
    spec = spec_lib.parse_spec(dict(
        domain="reach", task="complex_bit", task_kwargs={"n_links": 3, "n_state_bits": 3}, runs=2, episodes=30,
        methods=[{"name": "VF global", "learner": "vf_global", "alpha": 0.02, "beta": 2.5},
                 {"name": "REINFORCE", "learner": "reinforce", "alpha": 0.005, "beta": 1.0}]), name="tiny_reach")
    out = tmp_path_factory.mktemp("reach")
    runner.run_spec(spec, out, workers=1, progress_bar=False)
    return out


@pytest.fixture(scope="module")
def navigate_dir(tmp_path_factory):
    spec = spec_lib.parse_spec(dict(
        domain="navigate", task="default", task_kwargs={"grid": TINY_MAP, "n_links": 3, "max_steps": 20}, runs=2,
        episodes=2, methods=[{"name": "VF global", "learner": "vf_global", "alpha": 0.001, "beta": 50.0}]),
        name="tiny_navigate")
    out = tmp_path_factory.mktemp("navigate")
    runner.run_spec(spec, out, workers=1, progress_bar=False)
    return out


def assert_png(path):
    assert path.exists(), path
    assert path.stat().st_size < 400_000, f"{path.name} is {path.stat().st_size} bytes"
    image = matplotlib.image.imread(path)
    assert image.ndim == 3 and image.shape[2] in (3, 4) and min(image.shape[:2]) >= 150, image.shape
    assert image.std() > 0.01, f"{path.name} is blank"


def test_reach_folder_gets_curves_weights_and_arm_poses(reach_dir):
    paths = plots.make_figures(reach_dir)
    names = sorted(p.name for p in paths)
    assert names == sorted(["learning_curves.png", "weights_vf_global.png", "weights_reinforce.png",
                            "arm_vf_global.png", "arm_reinforce.png"])
    for path in paths:
        assert path.parent == reach_dir / "figures"
        assert_png(path)


def test_navigate_folder_gets_distance_map_and_trajectory(navigate_dir):
    paths = plots.make_figures(navigate_dir)
    assert sorted(p.name for p in paths) == sorted(["learning_curves.png", "distance_map.png",
                                                    "weights_vf_global.png", "trajectory_vf_global.png"])
    for path in paths:
        assert_png(path)


def test_cli_prints_every_path_and_draws_folders_together(reach_dir, navigate_dir, tmp_path, capsys):
    combined = tmp_path / "together.png"
    assert cli.main(["plot", str(reach_dir), "--combined", str(combined), "--labels", "bit"]) == 0
    printed = capsys.readouterr().out.split()
    assert str(reach_dir / "figures" / "learning_curves.png") in printed and str(combined) in printed
    assert_png(combined)
    path = plots.learning_curves_figure([reach_dir, navigate_dir], tmp_path / "two.png")
    assert_png(path)
    with pytest.raises(ValueError, match="1 labels for 2 result folders"):
        plots.learning_curves_figure([reach_dir, navigate_dir], tmp_path / "x.png", labels=["a"])


def test_curve_is_the_negative_mean_distance_with_the_spread_over_runs():
    final = np.array([[4.0, 2.0, 0.0, 0.0], [2.0, 2.0, 2.0, 0.0]])
    episode, mean, std = plots.smoothed_curves(final, window=1)
    np.testing.assert_array_equal(episode, [1, 2, 3, 4])
    np.testing.assert_allclose(mean, -final.mean(axis=0))
    np.testing.assert_allclose(std, final.std(axis=0))
    episode, mean, std = plots.smoothed_curves(final, window=2)
    np.testing.assert_array_equal(episode, [2, 3, 4])
    np.testing.assert_allclose(mean, [-2.5, -1.5, -0.5])  # moving average of each run, then the mean
    np.testing.assert_allclose(std, [0.5, 0.5, 0.5])


def test_arm_points_are_mujocos_joints_and_end_effector(fk):
    env = suite.load("reach", "constant", task_kwargs={"n_links": 3, "random": 0})
    env.reset()
    q = np.array([0.4, -1.1, 2.0])
    env.physics.data.qpos[:] = q
    env.physics.forward()
    points = plots.arm_points(env.physics)
    assert points.shape == (4, 2)
    np.testing.assert_allclose(points[0], [0, 0], atol=1e-9)  # the base joint
    np.testing.assert_allclose(points[1], fk(q[:1]), atol=1e-9)
    np.testing.assert_allclose(points[-1], fk(q), atol=1e-9)
    np.testing.assert_allclose(points[-1], env.physics.end_effector_position())


def test_folder_without_spec_says_what_it_is_not(tmp_path):
    with pytest.raises(FileNotFoundError, match="no spec.json in .*: is it a `snn-arm run` output folder"):
        plots.make_figures(tmp_path)
    with pytest.raises(FileNotFoundError, match="no folder"):
        plots.make_figures(tmp_path / "nowhere")


def test_unfinished_run_names_the_missing_file_and_how_to_resume(reach_dir, tmp_path):
    partial = tmp_path / "partial"
    shutil.copytree(reach_dir, partial)
    (partial / "runs" / "vf_global" / "run_1.npz").unlink()
    with pytest.raises(FileNotFoundError) as error:
        plots.make_figures(partial)
    message = str(error.value)
    assert message.startswith("runs/vf_global/run_1.npz missing: the run is unfinished")
    assert f"--out {partial}" in message and "--resume" in message and "--runs 2 --episodes 30" in message


def test_a_control_folder_s_curve_is_its_mean_return_and_does_not_share_an_axis_with_distances(
        reach_dir, tmp_path, monkeypatch):
    from matplotlib.axes import Axes

    # One greedy evaluation of one episode after each: not drawn, and each episode is 1000 physics steps.
    spec = spec_lib.parse_spec({"domain": "cartpole", "task": "balance", "runs": 2, "episodes": 4, "eval_episodes": 1,
                                "task_kwargs": {"repeat": 8},
                                "methods": [{"name": "AC", "learner": "actor_critic", "gamma": 0.9}]}, name="tiny")
    runner.run_spec(spec, tmp_path / "tiny", workers=1, progress_bar=False)
    returns = np.stack([np.load(tmp_path / "tiny" / "runs" / "ac" / f"run_{r}.npz")["return"] for r in range(2)])
    drawn, plot = [], Axes.plot
    monkeypatch.setattr(Axes, "plot", lambda self, x, y, **kw: drawn.append(np.asarray(y)) or plot(self, x, y, **kw))
    assert_png(plots.learning_curves_figure([tmp_path / "tiny"], tmp_path / "curves.png"))
    np.testing.assert_allclose(drawn[0], returns.mean(axis=0))  # 4 episodes: not smoothed
    assert returns.mean() > 100  # dm_control's returns, not 1 - the last reward
    with pytest.raises(ValueError, match="returns and the arm's distances cannot share"):
        plots.learning_curves_figure([reach_dir, tmp_path / "tiny"], tmp_path / "x.png")
