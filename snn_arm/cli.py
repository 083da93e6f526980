"""The ``snn-arm`` command line."""

from __future__ import annotations

import argparse
import math
import pathlib
import sys

import snn_arm

snn_arm.single_thread_blas()  # before numpy loads: the subcommands import it lazily

RANDOM_FILE = "renders/random_policy.json"  # the committed random-policy means (snn-arm random-policy)
REPORT_DIR = "renders/report"  # the committed report's spec folders (summaries without run files)


def positive(kind):
    """An argparse type: a positive (finite) int or float."""
    def parse(text):
        try:
            value = kind(text)
        except ValueError:
            value = None
        if value is None or not (math.isfinite(value) and value > 0):
            raise argparse.ArgumentTypeError(f"must be a positive {kind.__name__}, got {text!r}")
        return value
    parse.__name__ = kind.__name__
    return parse


def non_negative_int(text):
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text!r}")
    return value


def _size(text):
    from snn_arm import render

    try:
        return render.parse_size(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def _export_models(args) -> int:
    from snn_arm import model

    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    from snn_arm import files

    for name in model.DEFAULT_MODELS:
        path = out / f"{name}.xml"
        files.atomic_write(path, lambda f, name=name: f.write(model.default_model(name).encode()))
        print(path)
    return 0


def _run(args) -> int:
    from snn_arm import results as results_lib
    from snn_arm import runner, suite
    from snn_arm import spec as spec_lib

    spec = spec_lib.load_spec(args.spec, runs=args.runs, episodes=args.episodes, seed=args.seed)
    out = pathlib.Path(args.out or pathlib.Path("results") / spec.name)
    spec_lib.check_runnable(spec)
    if args.resume and (out / "spec.json").exists():  # a folder recorded by snn_arm.gym.Recorder
        spec_lib.check_runnable(results_lib.read_spec(out))
    with runner.interrupt_message(out):
        results = runner.run_spec(spec, out, workers=args.workers, resume=args.resume)
    score = suite.score(spec.domain)
    print(f"{spec.name}: {spec.runs} runs x {spec.episodes} episodes per method, "
          f"{score.replace('_', ' ')} over the last {results['last5_episodes']} episodes (mean +- std over runs):")
    for name, m in results["methods"].items():
        print(f"  {name:28s} {m[f'last5_{score}_mean']:8.3f} +- {m[f'last5_{score}_std']:.3f}")
    print(f"results: {out / 'results.json'}")
    return 0


def _sweep(args) -> int:
    from snn_arm import runner, sweep

    definition = sweep.load_sweep(args.sweep)
    out = pathlib.Path(args.out or pathlib.Path("results") / "sweeps" / definition.name)
    try:
        with runner.interrupt_message(out):
            summary = sweep.run_sweep(definition, out, address=args.address, workers=args.workers, resume=args.resume)
    except (ImportError, RuntimeError) as error:  # Ray missing, or a job failed: one line
        print(f"snn-arm sweep: error: {error}", file=sys.stderr)
        return 2
    print(sweep.report_lines(summary))
    print(f"summary: {out / sweep.SUMMARY_FILE}")
    return 0


def _reports(args):
    """The report folder the board reads: --reports, else the committed one where there is one; None: none."""
    if args.no_reports:
        return None
    if args.reports is not None:
        return args.reports
    return REPORT_DIR if pathlib.Path(REPORT_DIR).is_dir() else None


def _leaderboard(args) -> int:
    from snn_arm import leaderboard

    print(leaderboard.write(args.sweeps, args.results, args.out, run_folders=args.runs or (), random_file=args.random,
                            reports_dir=_reports(args)))
    return 0


def _random_policy(args) -> int:
    from snn_arm import aggregate, leaderboard

    tasks = leaderboard.board_tasks(args.sweeps, args.results, args.runs or (), _reports(args))
    given = leaderboard.arguments(args.sweeps, args.results, args.runs or (), _reports(args))
    command = f"snn-arm random-policy {given} --out {args.out}"
    aggregate.write_random(tasks, args.out, command)
    print(args.out)
    return 0


def _reproduce(args) -> int:
    from snn_arm import report, runner

    out = pathlib.Path(args.out or ("results/reproduce-quick" if args.quick else "results/reproduce"))
    with runner.interrupt_message(out):
        path = report.reproduce(out, tasks_dir=args.tasks, parts=args.part or ["thesis"], quick=args.quick,
                                runs=args.runs, episode_scale=args.episode_scale, workers=args.workers,
                                resume=args.resume)
    print(path.read_text().split("### Figure")[0])
    print(f"report: {path}")
    return 0


def _plot(args) -> int:
    from snn_arm import plots

    if args.labels is not None and not args.combined:
        raise ValueError("--labels name the lines of the --combined figure; give --combined PATH too")
    if args.labels is not None and len(args.labels) != len(args.dirs):
        raise ValueError(f"{len(args.labels)} labels for {len(args.dirs)} result folders")
    for d in args.dirs:
        for path in plots.make_figures(d):
            print(path)
    if args.combined:
        print(plots.learning_curves_figure(args.dirs, args.combined, labels=args.labels))
    return 0


def _bench(args) -> int:
    from snn_arm import bench

    return bench.run(args)


# --- learners: every installed one, and a smoke run of one against the contract (docs/learners.md) ---

def _learners(args) -> int:
    from snn_arm import learners
    from snn_arm.learners import params as P
    from snn_arm.learners import plugins

    broken = False
    for name, entry in plugins.entries().items():
        try:
            cls = learners.learner_class(name)
        except ValueError as error:  # listed all the same, with why it cannot be used
            print(f"{name}  ({entry.origin}): cannot be used: {error}")
            broken = True
            continue
        print(f"{name}  ({entry.origin}, {entry.value})")
        for key, param in cls.PARAMS.items():
            default = {id(P.REQUIRED): "required", id(P.OPTIONAL): "absent"}.get(id(param.default), repr(param.default))
            print(f"    {key:14s} {default:10s} {param.help}")
    return 1 if broken else 0


def _param(text):
    """KEY=VALUE, the value in TOML (as a spec writes it): alpha=0.1, options={CMA_diagonal=true}."""
    import tomllib

    key, sep, value = text.partition("=")
    try:
        if not sep or not key.strip().isidentifier():
            raise ValueError("not KEY=VALUE")
        return key.strip(), tomllib.loads(f"v = {value}")["v"]
    except (ValueError, tomllib.TOMLDecodeError) as error:
        raise argparse.ArgumentTypeError(f"must be KEY=VALUE with a TOML value (alpha=0.1), got {text!r} "
                                         f"({error})") from None


def _check_learner(args) -> int:
    from snn_arm import check_learner

    return check_learner.run(args.name, dict(args.param or []), episodes=args.episodes)


def _add_learner_commands(sub) -> None:
    p = sub.add_parser("learners", help="list every learner, built-in or from an installed package, with its "
                                        "hyperparameters (default, meaning)")
    p.set_defaults(func=_learners)
    p = sub.add_parser("check-learner", help="a short run of a learner on a small task: does it follow the contract "
                                             "of docs/learners.md?")
    p.add_argument("name", help="a learner's name, as a spec gives it (see snn-arm learners)")
    p.add_argument("--param", type=_param, action="append", metavar="KEY=VALUE",
                   help="a hyperparameter, the value in TOML (repeatable; default: the learner's defaults)")
    p.add_argument("--episodes", type=positive(int), default=30,
                   help="learning episodes before the checks of state and restore (default: %(default)s)")
    p.set_defaults(func=_check_learner)


def _report_arguments(p) -> None:
    group = p.add_mutually_exclusive_group()
    group.add_argument("--reports", metavar="DIR",
                       help="also the spec folders of this report (snn-arm reproduce --out DIR) that hold a summary "
                            f"(results.json), read without their run files: each method a row (default: {REPORT_DIR}, "
                            "the committed report, where there is one)")
    group.add_argument("--no-reports", action="store_true", help="no report folders")


def build_parser() -> argparse.ArgumentParser:
    from snn_arm import (
        render,  # imports no MuJoCo: the command is there even when GL is broken
        suite,  # loads MuJoCo with rendering disabled if the GL backend is broken (snn_arm.gl)
    )

    tasks = {}  # render's help names the registry's domains and tasks
    for domain, task in suite.ALL_TASKS:
        tasks.setdefault(domain, []).append(task)
    parser = argparse.ArgumentParser(
        prog="snn-arm", description="A stochastic spiking network learning to move a MuJoCo arm: run experiment "
                                    "specs, reproduce the report, make figures and videos, measure the physics.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {snn_arm.__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("export-models", help="write the default MJCF models (viewable with python -m mujoco.viewer)")
    p.add_argument("--out", default="models", help="folder to write into (default: models)")
    p.set_defaults(func=_export_models)

    p = sub.add_parser("run", help="run an experiment spec (tasks/*.toml): every method x run")
    p.add_argument("spec", help="a spec file, e.g. tasks/fig5_2_constant.toml")
    p.add_argument("--out", help="results folder (default: results/<spec name>)")
    p.add_argument("--runs", type=positive(int), help="override the spec's number of runs")
    p.add_argument("--episodes", type=positive(int), help="override the spec's episodes per run")
    p.add_argument("--seed", type=non_negative_int, help="override the spec's seed")
    p.add_argument("--workers", type=positive(int), help="parallel processes (default: one per core)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted run in --out")
    p.set_defaults(func=_run)

    p = sub.add_parser(
        "render", help="write a video of episodes seen from the top camera (mp4 or gif)",
        description="Plays episodes of a task (a random policy, or a trained network from a run .npz) and "
                    "writes a video from the top camera, frames sampled from the physics substeps. "
                    "OpenGL backend: MUJOCO_GL (default egl).")
    p.add_argument("domain", help=f"one of {', '.join(tasks)}")
    p.add_argument("task", help="the domain's task; " + "; ".join(f"{d}: {', '.join(t)}" for d, t in tasks.items()))
    p.add_argument("--weights", metavar="FILE", help="a run .npz from snn-arm run; its last snapshot is played "
                                                     "(default: uniformly random bits)")
    p.add_argument("--greedy", action="store_true", help="play the network's greedy policy, not its softmax")
    p.add_argument("--beta", type=positive(float),
                   help="softmax beta (default: the method's, from the run folder's spec.json)")
    p.add_argument("--episodes", type=positive(int), default=1, help="episodes to play (default: 1)")
    p.add_argument("--out", help="video file, .mp4 or .gif (default: renders/<domain>_<task>.mp4)")
    p.add_argument("--size", type=_size, default=render.DEFAULT_SIZE, metavar="WxH",
                   help="frame size in pixels (default: {}x{})".format(*render.DEFAULT_SIZE))
    p.add_argument("--fps", type=positive(float), default=render.DEFAULT_FPS,
                   help=f"frames per second (default: {render.DEFAULT_FPS:g})")
    p.add_argument("--seed", type=non_negative_int, default=0, help="seeds the task and the policy (default: 0)")
    p.set_defaults(func=render.run)

    p = sub.add_parser("plot", help="make the figures of results folders (into DIR/figures/), no re-training")
    p.add_argument("dirs", nargs="+", metavar="DIR", help="a results folder of `snn-arm run`")
    p.add_argument("--combined", metavar="PATH",
                   help="also draw all folders' learning curves into one figure (e.g. thesis fig 5.8)")
    p.add_argument("--labels", nargs="+", help="one legend label per DIR for --combined")
    p.set_defaults(func=_plot)

    p = sub.add_parser("reproduce", help="run every spec of the report's parts, make the figures, write REPORT.md")
    p.add_argument("--part", action="append",
                   help="a part of the report to run (repeatable; default: thesis, chapter 5; a wrong name lists "
                        "the parts)")
    p.add_argument("--quick", action="store_true", help="a scaled-down first look (3 runs, 1/4 of the episodes)")
    p.add_argument("--out", help="output folder (default: results/reproduce, or results/reproduce-quick with "
                                 "--quick)")
    p.add_argument("--tasks", default="tasks", help="folder of the specs (default: tasks)")
    p.add_argument("--runs", type=positive(int), help="override every spec's runs")
    p.add_argument("--episode-scale", type=positive(float), help="multiply every spec's episodes by this")
    p.add_argument("--workers", type=positive(int), help="parallel processes (default: one per core)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted reproduction in --out")
    p.set_defaults(func=_reproduce)

    p = sub.add_parser("sweep", help="run a sweep (tasks/sweeps/*.toml): every configuration x run, on Ray Tune")
    p.add_argument("sweep", help="a sweep file, e.g. tasks/sweeps/fig5_2_constant.toml")
    p.add_argument("--out", help="results folder (default: results/sweeps/<sweep name>)")
    p.add_argument("--address", help="a Ray cluster to run on (default: RAY_ADDRESS, else a local Ray on this "
                                     "machine's cores); --out must then be on a file system every node sees")
    p.add_argument("--workers", type=positive(int), help="jobs at once (default: one per core of the local Ray, "
                                                         "or every CPU of the cluster)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted sweep in --out")
    p.set_defaults(func=_sweep)

    p = sub.add_parser("leaderboard", help="per task, every method at the spec's and at its best setting, "
                                           "with confidence intervals, from the sweeps' result files")
    p.add_argument("--sweeps", default="tasks/sweeps", help="folder of the sweep files (default: tasks/sweeps)")
    p.add_argument("--results", default="renders/sweeps",
                   help="folder holding one results folder per sweep, named after it (default: renders/sweeps, the "
                        "committed summaries)")
    p.add_argument("--out", default="results/leaderboard.md",
                   help="markdown file to write; its figure goes beside it (default: results/leaderboard.md; "
                        "--out renders/leaderboard.md updates the committed page)")
    p.add_argument("--runs", nargs="+", metavar="DIR",
                   help="also finished run folders (snn-arm run's, or an agent's recorded by snn_arm.gym.Recorder): "
                        "each method a row beside the sweeps' rows of its task")
    p.add_argument("--random", default=RANDOM_FILE, metavar="FILE",
                   help="the random policy's means (snn-arm random-policy), the normalised scores' 0 (default: "
                        "%(default)s)")
    _report_arguments(p)
    p.set_defaults(func=_leaderboard)

    p = sub.add_parser("random-policy", help="measure the random policy's mean on every task of the leaderboard "
                                             "(the 0 of its normalised scores)")
    p.add_argument("--sweeps", default="tasks/sweeps", help="folder of the sweep files (default: tasks/sweeps)")
    p.add_argument("--results", default="renders/sweeps", help="their results folders (default: renders/sweeps)")
    p.add_argument("--runs", nargs="+", metavar="DIR", help="also the tasks of these finished run folders")
    _report_arguments(p)
    p.add_argument("--out", default=RANDOM_FILE, help="file to add the tasks it lacks to (default: %(default)s)")
    p.set_defaults(func=_random_policy)

    p = sub.add_parser("bench", help="measure settling, env.step and whole runs against raw mj_step, workers, "
                       "learner and render cost")
    p.add_argument("--decisions", type=positive(int), default=5000,
                   help="decisions per throughput measurement (default: %(default)s)")
    p.add_argument("--quick", action="store_true", help="every measurement at a tenth of its size: a first look")
    p.add_argument("--tasks", default="tasks", help="folder of the specs whose methods the whole runs are "
                   "(default: tasks)")
    p.add_argument("--results", help="also report the wall time of a reproduction in this folder")
    p.add_argument("--out", metavar="PATH", help="also write every measurement to this JSON file "
                   "(renders/bench.json: the speed tables of README.md and docs/)")
    p.set_defaults(func=_bench)
    _add_learner_commands(sub)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from snn_arm import gl

    gl.import_mujoco()  # every command but render works whatever MUJOCO_GL says
    try:
        return args.func(args)
    except (ValueError, OSError) as error:
        # Bad input or an unusable path: one clear line, no traceback.
        print(f"snn-arm {args.command}: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
