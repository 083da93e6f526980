"""Rollout videos: episodes seen from the ``top`` camera while the physics moves.

    snn-arm render navigate default --weights results/fig5_12_navigate/runs/vf_global/run_0.npz --greedy

Frames are sampled at the video's frame rate from the physics substeps, not only at
decisions: during a rollout ``physics.step`` is replaced, on that one Physics instance, by
a loop of single substeps that renders a frame whenever the simulated time reaches the
next frame time. ``control.Environment.step`` itself runs unchanged (before_step,
after_step, reward, observation, step count and time limit, termination), so a rendered
episode is the same episode as an unrendered one; re-implementing that bookkeeping
outside dm_control would be a second copy to keep in sync. Each frame shows the walls,
the target's red cross, the end effector's trail and a caption (episode, step, reward).

The OpenGL backend is MuJoCo's ``MUJOCO_GL`` (``egl`` unless the user chose one; set in
``snn_arm/__init__.py``). Nothing here imports MuJoCo at module level, so the CLI can
register the command even when the backend cannot load, and report that in one line.
"""

from __future__ import annotations

import contextlib
import gc
import os
import pathlib
import sys
import time
import warnings

import numpy as np

VIDEO_FORMATS = (".mp4", ".gif")
DEFAULT_SIZE = (480, 480)     # width, height in pixels
DEFAULT_FPS = 30.0
HOLD_SECONDS = 0.5            # the final frame of each episode is held this long
DEFAULT_BETA = {"navigate": 50.0, "reach": 2.5}   # VF global's in tasks/fig5_*.toml, for a run file without its spec
TRAIL_RGBA = np.array([1.0, 0.55, 0.0, 1.0], np.float32)   # amber, apart from arm blue and target red
TRAIL_SPACING = 1.0           # EE radii: the trail gets a point when the EE moved this far
MAX_TRAIL = 400               # segments drawn, the newest; each is a geom, and geoms cost render time
# Costs without showing anything in this scene (no skybox or fog asset, nothing casts a
# shadow or reflects); the model already sets shadowsize=0 and offsamples=0.
RENDER_FLAGS = {"shadow": False, "reflection": False, "skybox": False, "fog": False, "haze": False}


_BACKENDS = {"egl": "headless, GPU or Mesa", "osmesa": "software, needs libOSMesa", "glfw": "needs a display"}


class RenderError(RuntimeError):
    """No OpenGL context could be made with the chosen ``MUJOCO_GL`` backend."""


def _backend_message(error, warned=()) -> str:
    """One line: which backend failed, why (an exception or its text), and how to choose another."""
    from snn_arm import gl

    backend = os.environ.get("MUJOCO_GL", "")
    reasons = list(dict.fromkeys(gl.GL_WARNINGS + [str(w.message) for w in warned]))  # GLFW repeats itself
    cause = error if isinstance(error, str) else f"{type(error).__name__}: {error}"
    reason = "; ".join(" ".join(r.split()) for r in reasons + [cause])
    others = ", ".join(f"MUJOCO_GL={b} ({hint})" for b, hint in _BACKENDS.items() if b != backend)
    return (f"cannot make an OpenGL context with MUJOCO_GL={backend or '(unset)'} ({reason}); "
            f"choose another backend, e.g. {others}")


def _with_opengl(make):
    """``make()``, with a failure to load the backend or make a context turned into one RenderError.

    The backend is chosen when MuJoCo and dm_control are first imported, and fails in
    many ways (ImportError, RuntimeError, mujoco.FatalError, an AttributeError from
    PyOpenGL without libOSMesa), so every error but a bad argument counts. GLFW reports
    the real cause ("Failed to open display") as a warning; it goes into the message.
    """
    with warnings.catch_warnings(record=True) as warned:
        warnings.simplefilter("always")
        try:
            result = make()
        except ValueError:
            raise
        except Exception as error:  # noqa: BLE001 - see the docstring
            message = _backend_message(error, warned)
            # The traceback's frames hold a half-made GL context whose __del__ raises;
            # free it now with its noise silenced, not at exit as a stray traceback.
            hook, sys.unraisablehook = sys.unraisablehook, lambda unraisable: None
            try:
                error.__traceback__ = None
                del error
                gc.collect()
            finally:
                sys.unraisablehook = hook
            raise RenderError(message) from None
    for w in warned:  # it worked: pass the warnings on
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return result


def check_opengl() -> None:
    """RenderError (one line) unless the ``MUJOCO_GL`` backend loads and makes a context."""
    from snn_arm import gl

    gl.import_mujoco()
    if gl.GL_ERROR is not None:  # the backend did not even load; MuJoCo runs without it
        raise RenderError(_backend_message(gl.GL_ERROR))

    def probe():
        from dm_control import mujoco as dm_mujoco
        return dm_mujoco.Physics.from_xml_string("<mujoco/>").contexts

    _with_opengl(probe)


def check_size(size, physics=None) -> tuple[int, int]:
    """(width, height) as positive ints, within the model's offscreen buffer if given."""
    try:
        width, height = (int(v) for v in size)
        valid = width > 0 and height > 0 and (width, height) == tuple(size)
    except (TypeError, ValueError):
        valid = False
    if not valid:
        raise ValueError(f"size must be two positive integers (width, height), got {size!r}")
    if physics is not None:
        buffer = physics.model.vis.global_
        if width > buffer.offwidth or height > buffer.offheight:
            raise ValueError(f"size {width}x{height} exceeds the model's offscreen buffer "
                             f"{buffer.offwidth}x{buffer.offheight}")
    return width, height


def parse_size(text: str) -> tuple[int, int]:
    """'480x480' -> (480, 480); ValueError naming the expected form otherwise."""
    parts = str(text).lower().split("x")
    if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
        raise ValueError(f"size must look like WIDTHxHEIGHT, e.g. 480x480, got {text!r}")
    return check_size((int(parts[0]), int(parts[1])))


def check_video_path(path, size=None) -> pathlib.Path:
    """The path as a Path if its extension is a VIDEO_FORMATS one (and mp4 gets even sizes)."""
    path = pathlib.Path(path)
    suffix = path.suffix.lower()
    if suffix not in VIDEO_FORMATS:
        raise ValueError(f"unsupported video extension {path.suffix or '(none)'!r} in {str(path)!r}; "
                         f"use one of {', '.join(VIDEO_FORMATS)}")
    if suffix == ".mp4" and size is not None and (size[0] % 2 or size[1] % 2):
        # H.264 in yuv420p, the pixel format every player reads, halves the chroma planes.
        raise ValueError(f"mp4 needs an even width and height, got {size[0]}x{size[1]}")
    return path


class TopCamera:
    """The model's ``top`` camera at one size, kept for many frames (dm_control's
    ``physics.render`` builds a new camera and scene per call). ``trail`` holds (x, y)
    points of the end effector, drawn as an amber line under the arm."""

    def __init__(self, physics, size=DEFAULT_SIZE):
        width, height = check_size(size, physics)
        self.physics = physics
        self.trail: list[np.ndarray] = []
        import mujoco
        ee = mujoco.mj_name2id(physics.model.ptr, mujoco.mjtObj.mjOBJ_GEOM, "end_effector")
        self._ee_radius = float(physics.model.geom_size[ee, 0]) if ee >= 0 else 0.0  # no arm: no trail
        # dm_control's own domains (cart-pole, pendulum) have no "top" camera: their first one.
        camera_id = "top" if mujoco.mj_name2id(physics.model.ptr, mujoco.mjtObj.mjOBJ_CAMERA, "top") >= 0 else 0
        self._trail_z = -1.25 * self._ee_radius  # under the arm's capsules (half the EE's radius), over the floor
        self._trail_width = max(1.0, height / 160)  # pixels
        from dm_control.mujoco import engine
        # The first camera of a Physics makes its OpenGL context.
        self._camera = _with_opengl(lambda: engine.Camera(physics, height=height, width=width, camera_id=camera_id,
                                                          scene_callback=self._draw_trail))

    def _draw_trail(self, physics, scene) -> None:
        import mujoco
        points = self.trail[-(min(MAX_TRAIL, scene.maxgeom - scene.ngeom) + 1):]  # the newest that fit
        for a, b in zip(points[:-1], points[1:]):
            scene.ngeom += 1  # first: scene.geoms holds only the first ngeom geoms
            geom = scene.geoms[scene.ngeom - 1]
            # Lines, not capsules: a capsule is a tessellated mesh and hundreds of them halve the frame rate.
            mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_LINE, np.zeros(3), np.zeros(3), np.eye(3).ravel(),
                                TRAIL_RGBA)
            mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_LINE, self._trail_width,
                                 np.array([a[0], a[1], self._trail_z]), np.array([b[0], b[1], self._trail_z]))

    def add_trail_point(self, point) -> None:
        """Appends the EE position when it moved far enough from the last trail point."""
        point = np.asarray(point, float)[:2]
        if not self.trail or np.linalg.norm(point - self.trail[-1]) >= TRAIL_SPACING * self._ee_radius:
            self.trail.append(point.copy())

    def render(self) -> np.ndarray:
        """An (height, width, 3) uint8 image; row 0 is the top (+y)."""
        return self._camera.render(render_flag_overrides=dict(RENDER_FLAGS))


def frame(physics, size=DEFAULT_SIZE, trail=None) -> np.ndarray:
    """One image of ``physics`` from the ``top`` camera, (height, width, 3) uint8.

    ``trail`` is an optional sequence of (x, y) end-effector points to draw as a line.
    """
    camera = TopCamera(physics, size)
    camera.trail = [np.asarray(p, float)[:2] for p in (trail if trail is not None else ())]
    return camera.render()


_FONTS = {}


def signed(value: float, digits: int) -> str:
    """'+1.50', '-0.25', and '+0.00' rather than '-0.00' for a tiny negative number."""
    return f"{round(value, digits) + 0.0:+.{digits}f}"


def caption(image: np.ndarray, lines) -> np.ndarray:
    """The image with ``lines`` of text burnt into its top-left corner, on a dark box."""
    from PIL import Image, ImageDraw, ImageFont

    height = image.shape[0]
    size = max(8, height // 30)
    if size not in _FONTS:
        _FONTS[size] = ImageFont.load_default(size=size)
    font = _FONTS[size]
    picture = Image.fromarray(image)
    draw = ImageDraw.Draw(picture)
    text = "\n".join(lines)
    pad = max(2, size // 3)
    left, top, right, bottom = draw.multiline_textbbox((pad, pad), text, font=font)
    draw.rectangle((0, 0, right + pad, bottom + pad), fill=(20, 20, 20))
    draw.multiline_text((pad, pad), text, font=font, fill=(255, 255, 255))
    return np.asarray(picture)


@contextlib.contextmanager
def _video_writer(path: pathlib.Path, fps: float):
    """An imageio writer chosen by the extension: mp4 through ffmpeg, gif through Pillow.

    GIF stores frame delays in 10 ms units, so 30 fps plays at 33 fps there (20 or 25 fps
    are exact), and Pillow merges identical frames into one longer frame.
    """
    import imageio.v2 as imageio

    path.parent.mkdir(parents=True, exist_ok=True)
    # Written under a temporary name and renamed when complete: an interrupted or failed
    # render leaves no truncated video behind.
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    if path.suffix.lower() == ".mp4":
        writer = imageio.get_writer(tmp, format="FFMPEG", fps=fps, codec="libx264", macro_block_size=2,
                                    ffmpeg_log_level="error")
    else:
        writer = imageio.get_writer(tmp, format="GIF", duration=1000.0 / fps, loop=0)
    try:
        yield writer
        writer.close()
        os.replace(tmp, path)
    finally:
        writer.close()
        tmp.unlink(missing_ok=True)


@contextlib.contextmanager
def _substep_callback(physics, on_substep):
    """Makes ``physics.step(n)`` advance one substep at a time and call ``on_substep()``
    after each, on this instance only.

    Single substeps give the same trajectory: dm_control's legacy step (step2, steps,
    step1) and snn_arm's wall-checking step (step2, step1 per substep) both chain into
    the same sequence of MuJoCo calls. ``touched_wall`` is reset by every call of the
    original step and set on contact, so the episode's flag is the OR over substeps: on
    a touch the loop stops, as the original does, and the flag left set is that touch.
    """
    original = physics.step
    touched = getattr(physics, "touched_wall", lambda: False)

    def step(nstep: int = 1) -> None:
        for _ in range(nstep):
            original(1)
            on_substep()
            if touched():
                break

    physics.step = step  # an instance attribute, shadowing the class's method
    try:
        yield
    finally:
        del physics.step


def render_episodes(env, policy, episodes: int, path, size=DEFAULT_SIZE, fps: float = DEFAULT_FPS,
                    hold: float = HOLD_SECONDS, title: str = "") -> dict:
    """Plays ``episodes`` with ``policy(observation) -> action`` and writes them to ``path``.

    Frame n of an episode shows the physics after round(n * substeps_per_frame)
    substeps, so the video plays in real time; each episode's final state is held for
    ``hold`` seconds. Returns ``frames`` (written), ``rendered`` (drawn by OpenGL),
    ``seconds`` (wall time), ``fps_rendered`` (rendered / seconds, everything included)
    and per episode its ``return``, ``steps``, ``hit`` and ``wall_hit``.
    """
    size = check_size(size, env.physics)
    path = check_video_path(path, size)
    if not (isinstance(episodes, (int, np.integer)) and episodes >= 1):
        raise ValueError(f"episodes must be an integer >= 1, got {episodes!r}")
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number, got {fps!r}")
    physics, task = env.physics, env.task
    camera = TopCamera(physics, size)
    substeps_per_frame = 1.0 / (fps * physics.timestep())
    n_hold = int(round(hold * fps))
    clock = {"substep": 0, "frame": 0}
    has_arm = hasattr(physics, "end_effector_position")  # the trail follows the arm's end effector
    shown = {}  # what the caption says
    counts = {"frames": 0, "rendered": 0}
    outcomes = []

    def text(final=False):
        reward = "-" if shown["reward"] is None else signed(shown["reward"], 2)
        lines = [f"{title}  episode {shown['episode']}/{episodes}".strip(),
                 f"step {shown['step']}  reward {reward}  return {signed(shown['total'], 2)}"]
        if final:
            outcome = "wall" if task.hit_wall else (
                "target hit" if task.target_hit(physics) else f"distance {task.distance_to_target(physics):.2f}")
            lines.append(outcome)
        return lines

    started = time.perf_counter()
    with _video_writer(path, fps) as writer:
        def capture(final=False):
            image = caption(camera.render(), text(final))
            counts["rendered"] += 1
            for _ in range(n_hold if final else 1):
                writer.append_data(image)
                counts["frames"] += 1

        def on_substep():
            clock["substep"] += 1
            if has_arm:
                camera.add_trail_point(physics.end_effector_position())
            if clock["substep"] >= round((clock["frame"] + 1) * substeps_per_frame):
                clock["frame"] += 1
                capture()

        with _substep_callback(physics, on_substep):
            for episode in range(1, episodes + 1):
                step = env.reset()
                clock.update(substep=0, frame=0)
                camera.trail = [physics.end_effector_position()] if has_arm else []
                shown.update(episode=episode, step=0, reward=None, total=0.0)
                capture()
                while not step.last():
                    action = policy(step.observation)
                    shown["step"] += 1
                    step = env.step(action)
                    shown["reward"] = float(step.reward)
                    shown["total"] += step.reward
                if n_hold:
                    capture(final=True)
                outcomes.append({"return": shown["total"], "steps": shown["step"],
                                 "hit": bool(task.target_hit(physics)),
                                 "wall_hit": bool(task.hit_wall)})
    seconds = time.perf_counter() - started
    return {"path": str(path), "frames": counts["frames"], "rendered": counts["rendered"], "seconds": seconds,
            "fps_rendered": counts["rendered"] / seconds, "episodes": outcomes}


# --- policies ------------------------------------------------------------------------

def random_policy(action_spec, rng: np.random.Generator):
    """Uniformly random bits (partial actions)."""
    def act(observation):
        return rng.integers(action_spec.minimum, action_spec.maximum + 1, action_spec.shape).astype(action_spec.dtype)
    return act


def trained_method(weights_path):
    """(spec, method) a run file was trained with, read from the spec.json of its results folder
    (DIR/runs/<method>/run_<r>.npz), or None."""
    from snn_arm import results

    path = pathlib.Path(weights_path)
    folder = path.parent.parent.parent
    if not (folder / "spec.json").exists():
        return None
    spec = results.read_spec(folder)
    for method in spec.methods:
        if method.slug == path.parent.name:
            return spec, method
    return None


def _activation(method) -> dict:
    """{"beta": b} or {"epsilon": e} of a method (its params are stored resolved)."""
    params = method.params
    return {"epsilon": params["epsilon"]} if "epsilon" in params else {"beta": params["beta"]}


def load_weights(path, network) -> np.ndarray:
    """The last snapshot in a runner's run .npz, checked against ``network``'s shape; a missing,
    unreadable or foreign file is named in the error."""
    from snn_arm import checkpoint

    path = pathlib.Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no weights file {path}")
    run = checkpoint.load(path)  # data only
    if "snapshots" not in run:
        raise ValueError(f"{path} has no 'snapshots' array; expected a run .npz written by snn-arm run")
    return network.check_weights(run["snapshots"][-1], f"the weights in {path}")


def run(args) -> int:
    """The ``render`` command; an OpenGL failure is printed as one line, exit code 1.
    Bad input raises ValueError / FileNotFoundError for the CLI to print."""
    try:
        return _render(args)
    except RenderError as error:
        print(f"snn-arm render: error: {error}", file=sys.stderr)
        return 1


def _render(args) -> int:
    from snn_arm import files

    out = pathlib.Path(args.out or pathlib.Path("renders") / f"{args.domain}_{args.task}.mp4")
    files.check_writable(check_video_path(out, args.size))
    if args.weights is None and (args.greedy or args.beta is not None):
        raise ValueError("--greedy and --beta choose how a trained network plays; give --weights too")
    if args.greedy and args.beta is not None:
        raise ValueError("--greedy plays the top neuron; --beta is for the softmax policy, give one of them")
    check_opengl()  # before anything slow, and before importing MuJoCo outside the guard

    from snn_arm import network as net
    from snn_arm import suite
    from snn_arm.learners import params as learner_params

    # A run file's task_kwargs (a map, the bins of a dm_control task) shape its network: play on the same task.
    trained = trained_method(args.weights) if args.weights is not None else None
    if trained is not None and trained[1].recorded:
        raise ValueError(f"{args.weights}: {trained[1].name} was recorded from an external agent, which has no weights "
                         "to play")
    same_task = trained is not None and (trained[0].domain, trained[0].task) == (args.domain, args.task)
    task_kwargs = {**(trained[0].task_kwargs if same_task else {}), "random": args.seed}
    env = suite.load(args.domain, args.task, task_kwargs=task_kwargs)
    rng = np.random.default_rng(args.seed)
    if args.weights is None:
        policy, what = random_policy(env.action_spec(), rng), "random bits"
    else:
        # A hidden layer (the method's `hidden`) changes the weights' layout.
        network = net.Network.from_env(env, hidden=learner_params.hidden_of(trained[1].params if trained else {}))
        weights = load_weights(args.weights, network)
        if args.greedy:
            policy, what = network.policy(weights, rng), "greedy"
        else:
            activation = {"beta": args.beta} if args.beta is not None else (
                _activation(trained[1]) if trained is not None else None)
            if activation is None:
                if args.domain not in DEFAULT_BETA:
                    raise ValueError(f"no spec.json beside {args.weights} to read the method's beta from: give --beta")
                activation = {"beta": DEFAULT_BETA[args.domain]}
                print(f"no spec.json beside {args.weights}: playing softmax at beta {activation['beta']:g}")
            policy = network.policy(weights, rng, **activation)
            what = ", ".join(f"{k} {v:g}" for k, v in activation.items())
        what = f"{args.weights} ({what})"
    result = render_episodes(env, policy, args.episodes, out, size=args.size, fps=args.fps,
                             title=f"{args.domain}/{args.task}")
    print(f"{out}: {args.episodes} episode(s) of {args.domain}/{args.task}, policy {what}")
    for k, e in enumerate(result["episodes"], 1):
        outcome = "wall" if e["wall_hit"] else ("target hit" if e["hit"] else "")
        print(f"  episode {k}: {e['steps']} steps, return {signed(e['return'], 3)} {outcome}".rstrip())
    print(f"  {result['frames']} frames, {result['rendered']} rendered in {result['seconds']:.1f} s "
          f"({result['fps_rendered']:.0f} frames/s)")
    return 0
