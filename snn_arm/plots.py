"""Figures of thesis chapter 5, made from a results folder of ``snn-arm run``.

    snn-arm plot DIR [DIR ...] [--combined PATH]

Nothing is re-trained: every figure is read from ``DIR/spec.json`` and the per-run
``DIR/runs/<method>/run_<r>.npz`` files (see ``snn_arm.results``). Figures are PNG
files written into ``DIR/figures/``, next to the results they come from:

    learning_curves.png      negative final distance per episode, mean and spread over
                             runs, one line per method (thesis 5.2, 5.3, 5.8, 5.12)
    weights_<method>.png     weight matrix of run 0, state layer x action layer (5.4-5.7);
                             navigate: one panel per snapshot, episodes 1, 10, 100, 1000 (5.13);
                             with a hidden layer its two blocks, state x hidden and hidden x action
    arm_<method>.png         reach: the greedy arm of run 0, one panel per target (5.1, 5.9)
    per_pattern.png          complex XOR / parity (the report's beyond-the-thesis part): the greedy
                             distance per bit pattern, per method
    trajectory_<method>.png  navigate: one greedy episode of run 0 at a few steps (5.10)
    distance_map.png         navigate: the BFS distance of every cell (5.11)

Arm poses are read from MuJoCo (body and site positions), never from a kinematics formula.
"""

from __future__ import annotations

import dataclasses
import pathlib
import re
import sys

import matplotlib

matplotlib.use("Agg")  # files only, no display

import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib import patches  # noqa: E402

from snn_arm import files, suite  # noqa: E402
from snn_arm import network as net  # noqa: E402
from snn_arm import results as results_lib  # noqa: E402
from snn_arm import spec as spec_lib  # noqa: E402
from snn_arm.learners import params as learner_params  # noqa: E402
from snn_arm.suite import reach  # noqa: E402

DPI = 100
FIGURES = "figures"
SMOOTHING = 50          # moving-average window = episodes / SMOOTHING (at least 1)
TRAJECTORY_PANELS = 4   # navigate: moments of the greedy episode shown
POSE_SEED = 0           # seeds the greedy policy's tie-breaking and the reach states drawn
# --- reading a results folder ----------------------------------------------------------

def load_results(results_dir) -> tuple[spec_lib.Spec, dict[str, list[dict]]]:
    """The spec and, per method slug, the list of run dicts (arrays of the .npz files).

    Raises FileNotFoundError or ValueError naming the missing, damaged or diverged file (and how
    to make it) for a folder that is not a ``snn-arm run`` output or whose runs are unfinished.
    """
    out = pathlib.Path(results_dir)
    if not out.is_dir():
        raise FileNotFoundError(f"no folder {out}")
    spec = results_lib.summary_spec(out)
    return spec, {method.slug: results_lib.load_runs(out, spec, method) for method in spec.methods}


def figures_dir(results_dir) -> pathlib.Path:
    """``DIR/figures``; ValueError if it leads out of DIR (a symlink in a folder from someone else)."""
    return files.check_inside(results_dir, pathlib.Path(results_dir) / FIGURES)


def _save(fig, path) -> pathlib.Path:
    path = pathlib.Path(path)
    files.atomic_write(path, lambda f: fig.savefig(f, dpi=DPI, format="png"))
    plt.close(fig)
    return path


# --- learning curves (5.2, 5.3, 5.8, 5.12) ---------------------------------------------

def smoothing_window(episodes: int) -> int:
    return max(1, episodes // SMOOTHING)


def smoothed_curves(final_distance: np.ndarray, window: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(episode, mean, std) of the negative final distance, (runs, episodes) in.

    Each run is smoothed by a moving average over ``window`` episodes first, so the std is
    the spread between runs, not the episode-to-episode noise of a stochastic policy.
    ``episode`` (1-based) is the last episode of each window.
    """
    curves = -np.asarray(final_distance, float)
    cumsum = np.cumsum(np.pad(curves, ((0, 0), (1, 0))), axis=1)
    moving = (cumsum[:, window:] - cumsum[:, :-window]) / window
    episode = np.arange(window, curves.shape[1] + 1)
    return episode, moving.mean(axis=0), moving.std(axis=0)


def _distance_label(spec: spec_lib.Spec) -> str:
    if spec.domain == "navigate":
        return "negative distance to the target\n(BFS moves, end of episode)"
    return "negative distance to the target\n(link lengths, after the decision)"


def learning_curves_figure(result_dirs, path, labels=None, title=None) -> pathlib.Path:
    """Draws the learning curves of one or several results folders into one figure.

    One line per method of every folder: the mean over runs of the negative final distance
    per episode (dm_control's tasks: the episode's return), with a band of +-1 std over runs;
    each folder is smoothed with its own window (episodes / SMOOTHING). ``labels`` (one per
    folder) name the folders' lines; a folder of several methods adds the method's name. Used
    for thesis figure 5.8 with the four complex_* folders.
    """
    result_dirs = [pathlib.Path(d) for d in result_dirs]
    if labels is not None and len(labels) != len(result_dirs):
        raise ValueError(f"{len(labels)} labels for {len(result_dirs)} result folders")
    loaded = [load_results(d) for d in result_dirs]
    scores = {suite.score(spec.domain) for spec, _ in loaded}
    if len(scores) > 1:
        raise ValueError("dm_control tasks' returns and the arm's distances cannot share a figure's axis")
    by_return = scores == {"return"}
    windows = {smoothing_window(spec.episodes) for spec, _ in loaded}
    fig, ax = plt.subplots(figsize=(10, 4.5), layout="constrained")
    for k, (spec, runs) in enumerate(loaded):
        window = smoothing_window(spec.episodes)
        for method in spec.methods:
            if by_return:  # smoothed_curves draws the negative of what it is given
                episode, mean, std = smoothed_curves(-np.stack([r["return"] for r in runs[method.slug]]), window)
            else:
                episode, mean, std = smoothed_curves(np.stack([r["final_distance"] for r in runs[method.slug]]), window)
            if labels is not None:
                label = labels[k] if len(spec.methods) == 1 else f"{labels[k]}: {method.name}"
            elif len(loaded) == 1:
                label = method.name
            else:
                label = f"{spec.domain}/{spec.task}: {method.name}"
            if len(windows) > 1:
                label += f" (window {window})"
            line, = ax.plot(episode, mean, lw=1.2, label=label)
            # A distance is never negative: the band stops at 0 (on the target).
            ax.fill_between(episode, mean - std, mean + std if by_return else np.minimum(mean + std, 0.0),
                            color=line.get_color(), alpha=0.2, lw=0)
    spec0 = loaded[0][0]
    if len(windows) > 1:
        smoothing = f"moving average over episodes/{SMOOTHING}"
    else:
        window = windows.pop()
        smoothing = f"moving average over {window} episodes" if window > 1 else "not smoothed"
    runs_text = ", ".join(sorted({str(spec.runs) for spec, _ in loaded}))
    heading = title or (spec0.title if len(loaded) == 1 else "learning curves")
    ax.set_title(f"{heading}\n{smoothing}; band: \u00b11 std over {runs_text} runs", fontsize=10)
    ax.set_xlabel("episode")
    ax.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))
    if by_return:
        ax.set_ylabel("return of the episode\n(dm_control's, 0 to 1000)")
    else:
        ax.set_ylabel(_distance_label(spec0))
        ax.set_ylim(top=0.02 * max(1.0, -ax.get_ylim()[0]))  # show 0, on the target: the best possible
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))  # beside the curves, never over them
    return _save(fig, path)


# --- weight matrices (5.4-5.7, 5.13) ---------------------------------------------------

def _population_ticks(starts, sizes, names, max_labels=20):
    """Tick positions at population centres and their labels, at most ``max_labels`` shown."""
    every = -(-len(starts) // max_labels)
    centres = np.asarray(starts) + (np.asarray(sizes) - 1) / 2
    return centres[::every], [str(n) for n in names][::every]


@dataclasses.dataclass(frozen=True)
class _Layer:
    """How a weight matrix's rows or columns split into populations, for drawing."""

    starts: np.ndarray
    sizes: np.ndarray
    names: list
    what: str  # "state layer", "hidden layer" or "action layer"


def _state_layer(run: dict) -> _Layer:
    return _Layer(run["state_population_starts"], run["state_population_sizes"],
                  [str(n) for n in run["state_population_names"]], "state layer")


def _populations(n_neurons: int, size: int, what: str) -> _Layer:
    """``n_neurons`` in populations of ``size``, named by their index."""
    starts = np.arange(n_neurons // size) * size
    return _Layer(starts, np.full(len(starts), size), [str(k) for k in range(len(starts))], what)


def _draw_weights(ax, fig, weights: np.ndarray, rows: _Layer, cols: _Layer, title: str, labels=True,
                  max_labels=20) -> None:
    """Heat map of theta (pre-synaptic x post-synaptic neurons), populations delimited by lines."""
    limit = float(np.abs(weights).max()) or 1.0  # symmetric limits centre the colormap at 0
    image = ax.imshow(weights, cmap="RdBu_r", vmin=-limit, vmax=limit, aspect="auto", interpolation="nearest")
    fig.colorbar(image, ax=ax, fraction=0.06, label="weight \u03b8")
    # The populations' borders across the image, one collection each way (a line apiece costs ~10x more to draw)
    n_rows, n_cols = weights.shape
    ax.hlines(np.asarray(rows.starts[1:]) - 0.5, -0.5, n_cols - 0.5, color="0.2", lw=0.5)
    ax.vlines(np.asarray(cols.starts[1:]) - 0.5, -0.5, n_rows - 0.5, color="0.2", lw=0.5)
    if len(rows.starts) > 1:
        ax.set_yticks(*_population_ticks(rows.starts, rows.sizes, rows.names), fontsize=7)
        ylabel = f"{rows.what}: populations"
    else:  # one population (navigate: one neuron per grid cell): neuron indices
        if len(weights) <= 20:
            ax.set_yticks(range(len(weights)))
        else:
            ax.yaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))
        ylabel = f"{rows.what}: neurons of '{rows.names[0]}'"
    ax.set_xticks(*_population_ticks(cols.starts, cols.sizes, cols.names, max_labels), fontsize=7)
    if labels:
        ax.set_ylabel(ylabel)
        ax.set_xlabel(f"{cols.what}: populations ({int(cols.sizes[0])} neurons each)")
    ax.set_title(title, fontsize=10)


def weights_figure(spec: spec_lib.Spec, method: spec_lib.Method, run: dict, path) -> pathlib.Path:
    """Run 0's final weights; for navigate every snapshot, one panel each (thesis 5.13); with a
    hidden layer its two blocks, state -> hidden and hidden -> action."""
    hidden = learner_params.hidden_of(method.params)
    if hidden:
        return hidden_weights_figure(spec, method, run, hidden, path)
    episodes = run["snapshot_episodes"]
    shown = range(len(episodes)) if spec.domain == "navigate" else [len(episodes) - 1]
    n_state, n_action = run["snapshots"].shape[1:]
    rows, cols = _state_layer(run), _populations(n_action, int(run["action_population_size"]), "action layer")
    tall = n_state > 3 * n_action  # tall matrices side by side, wide ones one above the other
    n = len(shown)
    if tall:
        fig, axes = plt.subplots(1, n, figsize=(3.4 * n + 0.6, 9), squeeze=False, layout="constrained")
    else:
        height = float(np.clip(0.12 * n_state + 1.8, 2.4, 7))
        fig, axes = plt.subplots(n, 1, figsize=(9, height * n), squeeze=False, layout="constrained")
    for i, (ax, k) in enumerate(zip(axes.flat, shown)):
        # Tall panels side by side share the axis labels of the first one.
        _draw_weights(ax, fig, run["snapshots"][k], rows, cols, f"after episode {episodes[k]}",
                      labels=not tall or i == 0, max_labels=10 if tall else 20)
    fig.suptitle(f"{spec.domain}/{spec.task}, {method.name}: weights of run 0", fontsize=11)
    return _save(fig, path)


def hidden_weights_figure(spec: spec_lib.Spec, method: spec_lib.Method, run: dict, hidden: int,
                          path) -> pathlib.Path:
    """Run 0's final block matrix as its two synapse blocks: state -> hidden (the first
    computation step) beside hidden -> action (the second)."""
    theta = run["snapshots"][-1]
    n_state = int(run["state_population_sizes"].sum())
    n_hidden = net.HIDDEN_POPULATION_SIZE * hidden
    hidden_layer = _populations(n_hidden, net.HIDDEN_POPULATION_SIZE, "hidden layer")
    actions = _populations(theta.shape[1] - n_hidden, int(run["action_population_size"]), "action layer")
    fig, axes = plt.subplots(1, 2, figsize=(13, float(np.clip(0.12 * max(n_state, n_hidden) + 2.2, 3.0, 8))),
                             layout="constrained", width_ratios=[max(n_hidden, 8), theta.shape[1] - n_hidden])
    _draw_weights(axes[0], fig, theta[:n_state, :n_hidden], _state_layer(run), hidden_layer,
                  "step 1: state -> hidden")
    _draw_weights(axes[1], fig, theta[n_state:, n_hidden:], hidden_layer, actions, "step 2: hidden -> action")
    fig.suptitle(f"{spec.domain}/{spec.task}, {method.name}: weights of run 0 after episode "
                 f"{run['snapshot_episodes'][-1]}", fontsize=11)
    return _save(fig, path)


def per_pattern_figure(spec: spec_lib.Spec, table: dict[str, np.ndarray], path) -> pathlib.Path:
    """Bars of the final greedy policy's distance to the target per pattern of the state bits the
    task's rule reads: per method (``table``: name -> (runs, patterns)), mean over runs, 95 % CI."""
    from snn_arm import stats

    bits = reach.RULE_BITS[spec.task]
    labels = [format(k, f"0{bits}b") for k in range(2 ** bits)]
    fig, ax = plt.subplots(figsize=(9, 4), layout="constrained")
    width = 0.8 / len(table)
    for k, (name, rows) in enumerate(table.items()):
        cis = np.array([stats.bootstrap_ci(rows[:, p]) for p in range(len(labels))])  # (mean, low, high)
        x = np.arange(len(labels)) + (k - (len(table) - 1) / 2) * width
        ax.bar(x, cis[:, 0], width, yerr=[cis[:, 0] - cis[:, 1], cis[:, 2] - cis[:, 0]], capsize=2, label=name)
    ax.set_xticks(range(len(labels)), labels)
    ax.set(xlabel=f"first {bits} state bits", ylabel="greedy distance to the target\n(link lengths)")
    ax.set_title(f"{spec.domain}/{spec.task}: the final greedy policy per bit pattern\n"
                 f"mean over {spec.runs} runs, 95 % bootstrap CI", fontsize=10)
    ax.legend(fontsize=7)
    return _save(fig, path)


# --- arm poses (5.1, 5.9, 5.10) --------------------------------------------------------

def arm_points(physics) -> np.ndarray:
    """(n_links + 1, 2): the joints (bodies link1..linkN) and the end-effector site, from MuJoCo."""
    names = physics.named.data.xpos.axes.row.names
    links = sorted((n for n in names if re.fullmatch(r"link\d+", n)), key=lambda n: int(n[4:]))
    joints = np.array([physics.named.data.xpos[n][:2] for n in links])
    return np.vstack([joints, physics.named.data.site_xpos["end_effector"][:2]])


def _draw_arm(ax, points) -> None:
    """Links as a polyline through the joints; the end effector orange, the base a black square."""
    ax.plot(points[:, 0], points[:, 1], "-", color="tab:blue", lw=2.5, solid_capstyle="round")
    ax.plot(points[:-1, 0], points[:-1, 1], "o", color="navy", ms=3.5)
    ax.plot(*points[-1], "o", color="tab:orange", ms=6, mec="k", mew=0.5)
    ax.plot(0, 0, "s", color="k", ms=6)  # the base


def _draw_target(ax, xy, size=12) -> None:
    ax.plot(*xy, "x", color="red", ms=size, mew=2.5)


def _greedy(method: spec_lib.Method, run: dict, env):
    network = net.Network.from_env(env, hidden=learner_params.hidden_of(method.params))
    weights = network.check_weights(run["snapshots"][-1])
    return network.policy(weights, np.random.default_rng(POSE_SEED))


def _state_text(state, task: str) -> str:
    state = np.asarray(state)
    if state.ndim == 0:
        return f"state {int(state)}"
    shown = max(2, reach.RULE_BITS.get(task, 2))  # the bits the complex targets depend on
    return f"state bits {','.join(map(str, range(shown)))} = {','.join(str(b) for b in state[:shown])}"


def reach_poses_figure(spec: spec_lib.Spec, method: spec_lib.Method, run: dict, path) -> pathlib.Path:
    """The greedy arm of run 0's final weights on a state of each distinct target (5.1, 5.9)."""
    env = spec_lib.make_env(spec, POSE_SEED)
    act = _greedy(method, run, env)
    panels = {}  # target -> (state, arm points, distance)
    for _ in range(200):  # uniform states: the rarer target (OR: 1/4) is missed with p = 0.75^200
        step = env.reset()
        key = tuple(np.round(env.task.target, 6))
        if key in panels:
            continue
        state = step.observation["state"]
        env.step(act(step.observation))
        panels[key] = (state, arm_points(env.physics), env.task.distance_to_target(env.physics))
        if len(panels) == 2:
            break
    reach = float(np.abs(next(iter(panels))[0]))
    n = len(panels)
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 4.4), squeeze=False, layout="compressed")
    for ax, (target, (state, points, distance)) in zip(axes.flat, sorted(panels.items(), reverse=True)):
        ax.add_patch(patches.Circle((0, 0), reach, fill=False, ls="--", color="0.7", lw=0.8))
        _draw_target(ax, target)
        _draw_arm(ax, points)
        lim = 1.15 * reach
        ax.set(xlim=(-lim, lim), ylim=(-lim, lim), aspect="equal", xlabel="x (link lengths)", ylabel="y")
        ax.grid(alpha=0.3)
        ax.set_title(f"{_state_text(state, spec.task)}: target ({target[0]:g}, {target[1]:g})\n"
                     f"distance {distance:.2f}", fontsize=10)
    fig.suptitle(f"{spec.domain}/{spec.task}, {method.name}:\ngreedy policy of run 0 "
                 f"(weights after episode {run['snapshot_episodes'][-1]})", fontsize=10)
    return _save(fig, path)


def _draw_map(ax, grid) -> None:
    """Walls as grey cells, the target cell marked, faint cell lines; axes in link lengths."""
    x0, x1, y0, y1 = grid.bounds()
    s = grid.cell_size
    for _, lo, hi in grid.wall_rects():
        ax.add_patch(patches.Rectangle(lo, *(hi - lo), color="0.55", lw=0))
    ax.add_patch(patches.Rectangle(grid.cell_center(grid.target) - s / 2, s, s, color="red", alpha=0.15, lw=0))
    _draw_target(ax, grid.cell_center(grid.target), size=8)
    for axis in (ax.xaxis, ax.yaxis):  # integer ticks: cell centres when cells are one link long
        axis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))
    ax.set_xticks(np.arange(x0, x1 + s / 2, s), minor=True)
    ax.set_yticks(np.arange(y0, y1 + s / 2, s), minor=True)
    ax.grid(which="minor", color="0.85", lw=0.4)
    ax.set(xlim=(x0, x1), ylim=(y0, y1), aspect="equal")


def _run0_env(spec: spec_lib.Spec):
    """Run 0's task, so its own map when the task draws one per run (navigate's generated maps)."""
    return spec_lib.make_env(spec, POSE_SEED, run=0)


def _map_note(spec: spec_lib.Spec) -> str:
    return " (run 0's map; every run has its own)" if spec_lib.maps_per_run(spec) else ""


def navigate_trajectory_figure(spec: spec_lib.Spec, method: spec_lib.Method, run: dict,
                               path) -> pathlib.Path:
    """One greedy episode of run 0's final weights: arm and EE path at a few steps (5.10)."""
    env = _run0_env(spec)
    act = _greedy(method, run, env)
    step = env.reset()
    poses, distances = [arm_points(env.physics)], [env.task.distance_to_target()]
    while not step.last():
        step = env.step(act(step.observation))
        poses.append(arm_points(env.physics))
        distances.append(env.task.distance_to_target())
    outcome = ("target hit" if env.task.target_hit() else "wall hit (or left the map)" if env.task.hit_wall
               else "cut off at the step limit")
    shown = np.unique(np.linspace(0, len(poses) - 1, TRAJECTORY_PANELS).round().astype(int))
    path_xy = np.array([p[-1] for p in poses])
    fig, axes = plt.subplots(1, len(shown), figsize=(3.6 * len(shown), 4.2), squeeze=False, layout="compressed")
    for ax, t in zip(axes.flat, shown):
        _draw_map(ax, env.task.grid)
        ax.plot(path_xy[:t + 1, 0], path_xy[:t + 1, 1], "-", color="tab:orange", lw=1, alpha=0.8)
        _draw_arm(ax, poses[t])
        ax.set_title(f"step {t}: distance {distances[t]}" + (f"\n{outcome}" if t == shown[-1] else ""), fontsize=9)
        ax.tick_params(labelsize=7)
    fig.suptitle(f"{spec.domain}/{spec.task}, {method.name}: a greedy episode of run 0 "
                 f"(weights after episode {run['snapshot_episodes'][-1]}); orange: end-effector path", fontsize=10)
    return _save(fig, path)


# --- the distance map (5.11) -----------------------------------------------------------

def distance_map_figure(spec: spec_lib.Spec, path) -> pathlib.Path:
    """BFS distance of every cell to the target (thesis 5.11): walls grey, numbers in cells."""
    grid = _run0_env(spec).task.grid
    distances = grid.distances()
    rows, cols = grid.shape
    fig, ax = plt.subplots(figsize=(0.32 * cols + 1.8, 0.32 * rows + 1.0), layout="compressed")
    cmap = plt.get_cmap("viridis").with_extremes(bad="white")  # unreachable cells; walls are drawn over
    image = ax.imshow(np.ma.masked_less(distances, 0), cmap=cmap, extent=grid.bounds(), origin="upper",
                      interpolation="nearest")
    fig.colorbar(image, ax=ax, fraction=0.04, pad=0.02, label="distance (4-connected moves)")
    _draw_map(ax, grid)
    top = max(1, distances.max())
    for r in range(rows):
        for c in range(cols):
            if grid.walls[r, c] or (r, c) == grid.target:
                continue
            x, y = grid.cell_center((r, c))
            d = distances[r, c]
            ax.text(x, y, str(d) if d >= 0 else "-", ha="center", va="center", fontsize=6,
                    color="white" if 0 <= d < 0.6 * top else "black")
    ax.plot(0, 0, "s", mfc="none", mec="k", ms=9)  # the arm's base
    ax.set(xlabel="x (link lengths)", ylabel="y (link lengths)")
    fig.suptitle(f"{spec.domain}/{spec.task}{_map_note(spec)}: BFS distance of every cell to the target (red x)\n"
                 "walls grey, the arm's base framed", fontsize=10)
    return _save(fig, path)


# --- everything for one folder ---------------------------------------------------------

def make_figures(results_dir) -> list[pathlib.Path]:
    """Writes every figure that applies to a results folder into ``DIR/figures/``."""
    spec, runs = load_results(results_dir)
    out = figures_dir(results_dir)
    paths = [learning_curves_figure([results_dir], out / "learning_curves.png")]
    if spec.domain == "navigate":
        paths.append(distance_map_figure(spec, out / "distance_map.png"))
    for method in spec.methods:
        if method.recorded:
            print(f"{method.name}: recorded from an external agent, which has no weights: no weights, arm or "
                  "trajectory figures", file=sys.stderr)
            continue
        run = runs[method.slug][0]
        paths.append(weights_figure(spec, method, run, out / f"weights_{method.slug}.png"))
        if spec.domain == "navigate":
            paths.append(navigate_trajectory_figure(spec, method, run, out / f"trajectory_{method.slug}.png"))
        elif spec.domain == "reach":  # dm_control's domains (cart-pole, pendulum) have no arm
            paths.append(reach_poses_figure(spec, method, run, out / f"arm_{method.slug}.png"))
    return paths
