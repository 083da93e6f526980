"""The ``snn-arm`` command line."""

from __future__ import annotations

import argparse
import pathlib
import sys


def _export_models(args) -> int:
    from snn_arm import model

    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for name in model.DEFAULT_MODELS:
        path = out / f"{name}.xml"
        path.write_text(model.default_model(name))
        print(path)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="snn-arm", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("export-models", help="write the default MJCF models (viewable with python -m mujoco.viewer)")
    p.add_argument("--out", default="models", help="folder to write into (default: models)")
    p.set_defaults(func=_export_models)

    p = sub.add_parser("bench", help="measure settling, env.step against raw mj_step, learner and render cost")
    p.add_argument("--decisions", type=int, default=5000, help="decisions per throughput measurement")
    p.set_defaults(func=lambda args: __import__("snn_arm.bench").bench.run(args))
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, KeyError, FileNotFoundError) as error:
        # Bad input: one clear line, no traceback.
        print(f"snn-arm {args.command}: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
