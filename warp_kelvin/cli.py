"""The ``warp-kelvin`` command line."""

import argparse
import sys

from .errors import SceneError


def _demo(args):
    from .demo import run

    run()
    return 0


def build_parser():
    parser = argparse.ArgumentParser(prog="warp-kelvin", description="Kelvinlet brushes in Warp, baked to USD.")
    sub = parser.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="twist and drag a bar; print a summary")
    demo.set_defaults(run=_demo)
    return parser


def main(argv=None):
    """Entry point; exit status 0 on success, 2 on bad input, 1 on an internal error."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.run(args)
    except SceneError as err:
        print(f"warp-kelvin: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("warp-kelvin: interrupted", file=sys.stderr)
        return 130
