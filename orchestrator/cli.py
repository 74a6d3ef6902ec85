"""The ``rdob`` command line: build the FMUs, inspect them."""
import argparse
import sys


def _build(args):
    from components.build import build_all
    for path in build_all(args.out):
        print(f"built {path}")
    return 0


def _info(args):
    from .info import FMUFileError, describe
    status = 0
    for path in args.fmu:
        try:
            print(describe(path))
        except FMUFileError as exc:
            print(f"rdob info: {exc}", file=sys.stderr)
            status = 2
    return status


def main(argv=None):
    parser = argparse.ArgumentParser(prog="rdob", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("build", help="build all component FMUs")
    p.add_argument("--out", default="fmus", help="output folder (default: fmus/)")
    p.set_defaults(func=_build)
    p = sub.add_parser("info", help="print an FMU's inputs, outputs and parameters")
    p.add_argument("fmu", nargs="+", help="FMU file(s)")
    p.set_defaults(func=_info)
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except KeyboardInterrupt:
        print("rdob: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
