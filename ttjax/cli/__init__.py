"""The `ttjax` command line: one subcommand per module in this package.

Each module `ttjax/cli/<name>.py` defines `HELP` (one line), `add_arguments(parser)`
and `run(args) -> int`; this file discovers them, so adding a subcommand is
adding a file.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from ttjax.errors import InputError


def _subcommands():
    pkg = importlib.import_module(__name__)
    for info in sorted(pkgutil.iter_modules(pkg.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        yield info.name.replace("_", "-"), f"{__name__}.{info.name}"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ttjax", description="ttjax: train table-tennis robot policies (ABB IRB 120T on a Festo "
        "gantry) in JAX/MJX; every subcommand has --help")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name, modname in _subcommands():
        mod = importlib.import_module(modname)
        p = sub.add_parser(name, help=mod.HELP, description=mod.HELP)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        rc = args._run(args)
    except InputError as err:
        print(f"ttjax {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"ttjax {args.command}: interrupted", file=sys.stderr)
        return 130
    return int(rc or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
