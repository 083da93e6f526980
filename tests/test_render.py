"""Rollout videos: frames show what the camera sees, videos hold the frames they should,
rendering leaves the episode as it was, and failures are one clear line."""

import os
import pathlib
import re
import subprocess
import sys

import imageio.v2 as imageio
import numpy as np
import pytest
from PIL import Image

from snn_arm import cli as snn_cli
from snn_arm import network as net
from snn_arm import render, suite


def project(physics, point, width, height):
    """(row, col) of a world point, from the top camera's pose and fovy (row 0 is the top)."""
    cam = physics.model.name2id("top", "camera")
    # cam_xmat's columns are the camera's x (right), y (up) and z (backwards) axes in the world.
    rel = physics.data.cam_xmat[cam].reshape(3, 3).T @ (np.asarray(point, float) - physics.data.cam_xpos[cam])
    focal = (height / 2) / np.tan(np.radians(physics.model.cam_fovy[cam]) / 2)
    return int(height / 2 - focal * rel[1] / -rel[2]), int(width / 2 + focal * rel[0] / -rel[2])


def is_blue(rgb):
    r, g, b = (int(v) for v in rgb)
    return b > 200 and b > r + 60


def is_red(rgb):
    r, g, b = (int(v) for v in rgb)
    return r > 200 and r > g + 100 and r > b + 100


def is_grey(rgb):
    return int(max(rgb)) - int(min(rgb)) < 20


def cli(argv):
    """The command without cli.main's error printing, so a test sees the exception."""
    args = snn_cli.build_parser().parse_args(argv)
    return args.func(args)


def test_frame_shows_arm_target_and_trail_where_the_camera_projects_them():
    env = suite.load("reach", "constant", task_kwargs={"n_links": 2, "random": 0})
    env.reset()
    physics = env.physics
    q = np.array([np.pi / 6, np.pi / 2])
    physics.data.qpos[:] = q
    physics.data.mocap_pos[0] = [-1.2, -1.0, 0.0]
    physics.forward()
    width = height = 480
    image = render.frame(physics, (width, height), trail=[(0.5, -1.5), (1.5, -1.5)])
    assert image.shape == (height, width, 3) and image.dtype == np.uint8

    elbow = np.array([np.cos(q[0]), np.sin(q[0])])
    link1 = 0.5 * elbow
    link2 = elbow + 0.5 * np.array([np.cos(q.sum()), np.sin(q.sum())])
    for mid in (link1, link2):
        assert is_blue(image[project(physics, (*mid, 0), width, height)])
        # The mirror image across the x axis is floor: the frame is not flipped.
        assert is_grey(image[project(physics, (mid[0], -mid[1], 0), width, height)])
    # The cross's geoms sit 0.3 link lengths above the mocap body.
    assert is_red(image[project(physics, (-1.2, -1.0, 0.3), width, height)])
    assert is_grey(image[project(physics, (-1.2, 1.0, 0.3), width, height)])
    # The trail: amber, under the arm at 1.25 EE radii below z = 0.
    ee_radius = physics.model.geom_size[physics.model.name2id("end_effector", "geom"), 0]
    r, g, b = (int(v) for v in image[project(physics, (1.0, -1.5, -1.25 * ee_radius), width, height)])
    assert r > 200 and 100 < g < 200 and b < 60


def _two_random_reach_episodes(path, size, fps):
    env = suite.load("reach", "constant", task_kwargs={"random": 0})
    policy = render.random_policy(env.action_spec(), np.random.default_rng(0))
    return env, render.render_episodes(env, policy, 2, path, size=size, fps=fps)


def test_mp4_holds_every_frame_at_the_size_asked(tmp_path):
    path = tmp_path / "reach.mp4"
    _, result = _two_random_reach_episodes(path, size=(64, 48), fps=30)
    # Per episode: the start, 0.2 s of settling at 30 fps = 6 frames, and 0.5 s of hold = 15.
    assert result["frames"] == 2 * (1 + 6 + 15)
    assert result["rendered"] == 2 * (1 + 6 + 1)
    reader = imageio.get_reader(path, format="FFMPEG")
    assert reader.count_frames() == result["frames"]
    assert reader.get_data(0).shape == (48, 64, 3)
    assert reader.get_meta_data()["fps"] == 30


def test_gif_plays_as_long_as_its_frames_and_has_a_caption(tmp_path):
    path = tmp_path / "reach.gif"
    env, result = _two_random_reach_episodes(path, size=(96, 80), fps=20)
    # 20 fps: 4 frames of settling, 10 of hold. Pillow merges identical frames into
    # longer ones, so the file's total delay, not its frame count, is what must match.
    assert result["frames"] == 2 * (1 + 4 + 10)
    with Image.open(path) as gif:
        durations = []
        for k in range(gif.n_frames):
            gif.seek(k)
            durations.append(gif.info["duration"])
        assert gif.size == (96, 80)
    assert sum(durations) == result["frames"] * 50
    # The first frame is the reset state (as frame() draws it) with a caption burnt in
    # at the top; below it the two agree to the pixel (this GIF's palette is exact).
    first = imageio.get_reader(path).get_data(0)[..., :3]
    env.reset()
    plain = render.frame(env.physics, (96, 80))
    rows = np.nonzero((first != plain).any(axis=(1, 2)))[0]
    assert rows.size and rows.min() == 0 and rows.max() < 40


def test_rendering_leaves_the_episode_unchanged_up_to_the_wall_touch(tmp_path):
    # Base joint and joint 5 forward: the EE touches the target box's wall at step 20.
    bits = np.zeros((10, 2), np.int8)
    bits[[0, 4], 0] = 1
    action = bits.reshape(-1)

    def play(with_video):
        env = suite.load("navigate", "default", task_kwargs={"random": 0})
        seen = []

        def policy(observation):
            seen.append((int(observation["state"]), observation["joint_angles"].copy()))
            return action

        if with_video:
            outcome = render.render_episodes(env, policy, 1, tmp_path / "nav.mp4", size=(32, 32))["episodes"][0]
            last = env.task.get_observation(env.physics)
            seen.append((int(last["state"]), last["joint_angles"].copy()))
        else:
            step, total, steps = env.reset(), 0.0, 0
            while not step.last():
                step = env.step(policy(step.observation))
                total, steps = total + step.reward, steps + 1
            seen.append((int(step.observation["state"]), step.observation["joint_angles"].copy()))
            outcome = {"return": total, "steps": steps, "wall_hit": env.task.hit_wall}
        return outcome, seen, env.physics.data.qpos.copy(), env.physics.data.time

    plain, rendered = play(False), play(True)
    assert plain[0]["wall_hit"] and rendered[0]["wall_hit"]
    assert rendered[0]["steps"] == plain[0]["steps"] == 20
    assert rendered[0]["return"] == plain[0]["return"]
    assert [s for s, _ in rendered[1]] == [s for s, _ in plain[1]]
    for (_, a), (_, b) in zip(rendered[1], plain[1]):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(rendered[2], plain[2])
    assert rendered[3] == plain[3]  # stopped at the same substep of the touch


@pytest.mark.parametrize("backend, cause", [
    ("glfw", "FatalError"),            # no display: fails when the context is made
    ("nonexistent", "RuntimeError"),   # fails when MuJoCo and dm_control are imported
])
def test_no_opengl_context_is_one_clear_line(tmp_path, backend, cause):
    out = tmp_path / "x.mp4"
    code = ("import sys; from snn_arm import cli; "
            f"sys.exit(cli.main(['render', 'reach', 'constant', '--out', {str(out)!r}]))")
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env["MUJOCO_GL"] = backend
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 1
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert lines[0].startswith(f"snn-arm render: error: cannot make an OpenGL context with MUJOCO_GL={backend} (")
    assert cause in lines[0] and "MUJOCO_GL=egl" in lines[0]
    assert "Traceback" not in done.stderr and not out.exists()


def test_bad_output_extension_and_size_are_refused(tmp_path, capsys):
    with pytest.raises(ValueError, match=r"'\.avi'.*\.mp4, \.gif"):
        cli(["render", "reach", "constant", "--out", str(tmp_path / "x.avi")])
    with pytest.raises(ValueError, match="none"):
        render.check_video_path(tmp_path / "video")
    with pytest.raises(ValueError, match="even width and height"):
        cli(["render", "reach", "constant", "--out", str(tmp_path / "x.mp4"), "--size", "65x48"])
    for bad in ("480", "0x480", "ax4", "4x4x4", "-4x4"):
        with pytest.raises(ValueError, match="WIDTHxHEIGHT|positive integers"):
            render.parse_size(bad)
    with pytest.raises(SystemExit) as exit_:
        cli(["render", "reach", "constant", "--size", "480"])
    assert exit_.value.code == 2 and "WIDTHxHEIGHT" in capsys.readouterr().err
    env = suite.load("reach", "constant")
    env.reset()
    with pytest.raises(ValueError, match="offscreen buffer"):
        render.frame(env.physics, (2000, 100))
    assert not list(tmp_path.iterdir())


def test_weights_of_the_wrong_shape_are_refused(tmp_path):
    wrong = tmp_path / "run_0.npz"
    np.savez(wrong, snapshots=np.zeros((2, 3, 40)), snapshot_episodes=np.array([1, 2]))
    out = tmp_path / "x.gif"
    with pytest.raises(ValueError, match=r"shape \(3, 40\).*needs \(1, 40\)"):
        cli(["render", "reach", "constant", "--weights", str(wrong), "--out", str(out)])
    no_snapshots = tmp_path / "other.npz"
    np.savez(no_snapshots, theta=np.zeros((1, 40)))
    with pytest.raises(ValueError, match="no 'snapshots'"):
        cli(["render", "reach", "constant", "--weights", str(no_snapshots), "--out", str(out)])
    with pytest.raises(FileNotFoundError):
        cli(["render", "reach", "constant", "--weights", str(tmp_path / "missing.npz"), "--out", str(out)])
    with pytest.raises(ValueError, match="--weights"):
        cli(["render", "reach", "constant", "--greedy", "--out", str(out)])
    assert not out.exists()


def test_trained_weights_play_their_last_snapshot(tmp_path, capsys):
    env = suite.load("reach", "constant")
    network = net.Network(env.observation_spec(), env.action_spec())
    # The last snapshot favours bits 11 in every joint (target angle 0: arm straight, on
    # the target); the first favours 00 and would miss it.
    last = np.zeros((network.n_state, network.n_action))
    last[:, 1::2] = 1.0
    run = tmp_path / "run_0.npz"
    np.savez(run, snapshots=np.stack([-last, last]), snapshot_episodes=np.array([1, 100]))
    out = tmp_path / "reach.gif"
    assert cli(["render", "reach", "constant", "--weights", str(run), "--greedy", "--out", str(out),
                "--size", "48x48"]) == 0
    printed = capsys.readouterr().out
    assert "greedy" in printed and re.search(r"return \+0\.000 target hit", printed)  # never "-0.000"
    assert out.exists()


def test_trained_weights_play_softmax_at_the_method_s_own_beta(tmp_path, capsys):
    """Without --greedy a run file plays its method's softmax (beta read from the run folder's
    spec.json), drawn with --seed: the same episodes as that policy played here directly."""
    from runs import run as run_spec
    from runs import tiny

    from snn_arm import results

    spec, _ = run_spec(tmp_path / "res", tiny(task="binary", task_kwargs={}, runs=1, episodes=300,
                                              methods=[{"name": "VF global", "learner": "vf_global", "beta": 4.0}]),
                       workers=1)
    weights_file = results.run_path(tmp_path / "res", spec.methods[0], 0)
    out = tmp_path / "x.gif"
    assert cli(["render", "reach", "binary", "--weights", str(weights_file), "--episodes", "3", "--seed", "7",
                "--out", str(out), "--size", "48x48"]) == 0
    printed = capsys.readouterr().out
    assert "(beta 4)" in printed
    shown = [float(x) for x in re.findall(r"return ([-+]\d+\.\d+)", printed)]
    env = suite.load("reach", "binary", task_kwargs={"random": 7})
    network = net.Network.from_env(env)
    with np.load(weights_file) as z:
        act = network.policy(z["snapshots"][-1], np.random.default_rng(7), beta=4.0)
    expected = []
    for _ in range(3):
        step = env.reset()
        step = env.step(act(step.observation))
        expected.append(round(step.reward, 3))
    assert shown == pytest.approx(expected, abs=1e-3)


def test_an_unwritable_video_path_fails_before_rendering(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("a file, not a folder")
    assert snn_cli.main(["render", "navigate", "default", "--out", str(blocker / "x.mp4")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"snn-arm render: error: cannot write {blocker / 'x.mp4'}")


@pytest.mark.parametrize("backend", ["EGL", "osmesa"])
def test_a_broken_gl_backend_stops_only_rendering(tmp_path, backend):
    """A typo (EGL) or a backend whose library is missing (osmesa without libOSMesa here) must not
    stop simulation: the tasks import, runs and exports work, and pytest collects every test."""
    env = {**os.environ, "MUJOCO_GL": backend}
    spec_file = tmp_path / "s.toml"
    spec_file.write_text('domain = "reach"\ntask = "constant"\nruns = 1\nepisodes = 20\n[[methods]]\n'
                         'learner = "vf_global"\n')
    for args in (["export-models", "--out", str(tmp_path / "m")],
                 ["run", str(spec_file), "--out", str(tmp_path / "r"), "--workers", "1"]):
        done = subprocess.run([sys.executable, "-m", "snn_arm.cli", *args], env=env, capture_output=True, text=True,
                              timeout=120)
        assert done.returncode == 0, done.stderr
    tests = pathlib.Path(__file__).parent
    # --assert=plain: collecting needs no assertion rewriting (a quarter of the collection's time)
    done = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q", "--assert=plain", str(tests)],
                          env=env, capture_output=True, text=True, timeout=300)
    summary = done.stdout.strip().splitlines()[-1]
    assert done.returncode == 0 and re.fullmatch(r"\d+ tests collected in .*", summary), done.stdout[-2000:]
