"""The `ttjax` command line: one subcommand per module in this package.

Each module `ttjax/cli/<name>.py` defines `HELP` (one line), `add_arguments(parser)`
and `run(args) -> int`; this file discovers them, so adding a subcommand is
adding a file. Optional: `out_kind(args) -> "dir" | "file"` (what --out names; default a
folder) and `check_out(args)` (a subcommand's own --out rule), both run before any work.

The contract every subcommand keeps: a bad flag or input file is one line on stderr,
`ttjax <sub>: error: <file or field>: <problem>`, exit status 2, and nothing written.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import io
import os
import pkgutil
import sys
import tempfile
from pathlib import Path

from ttjax.errors import InputError


class HelpFormatter(argparse.HelpFormatter):
    """Every option's default at the end of its help, `(default: X)`, the same way in every
    subcommand; none where the default is None or off (a store_true flag) or the help says it."""

    def _get_help_string(self, action):
        text = action.help or ""
        if "%(default)" in text or "default:" in text or action.default is None or action.default is False \
                or action.default == argparse.SUPPRESS:
            return text
        if action.option_strings or action.nargs in (argparse.OPTIONAL, argparse.ZERO_OR_MORE):
            d = action.default
            shown = " ".join(map(str, d)) if isinstance(d, (list, tuple)) else "%(default)s"
            if isinstance(d, (list, tuple)) and not d:
                return text
            return f"{text} (default: {shown})"
        return text


class Parser(argparse.ArgumentParser):
    """argparse with one-line usage errors (`ttjax <sub>: error: ...`, exit 2) and HelpFormatter."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message):
        print(f"{self.prog}: error: {message} (see {self.prog} --help)", file=sys.stderr)
        sys.exit(2)


def _subcommands():
    pkg = importlib.import_module(__name__)
    for info in sorted(pkgutil.iter_modules(pkg.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        yield info.name.replace("_", "-"), f"{__name__}.{info.name}"


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("ttjax")
    except Exception:   # not installed (a checkout on PYTHONPATH): the package's own
        from ttjax import __version__

        return __version__


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="ttjax", description="ttjax: train table-tennis robot policies (ABB IRB 120T on a Festo "
        "gantry) in JAX/MJX; every subcommand has --help")
    parser.add_argument("--version", action="version", version=f"ttjax {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    sub.required = True
    for name, modname in _subcommands():
        mod = importlib.import_module(modname)
        p = sub.add_parser(name, help=mod.HELP, description=mod.HELP)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run, _module=mod)
    return parser


def _nearest_existing(path: Path) -> Path:
    p = path
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def check_out(path: str, kind: str = "dir", field: str = "--out") -> None:
    """Before any work: --out can be written. A folder (kind "dir") must not be an existing file;
    a file must not be an existing folder; the nearest existing folder above it must take a new
    entry (probed with a temporary folder, removed at once). Nothing is left behind."""
    out = Path(path)
    if kind == "dir" and out.exists() and not out.is_dir():
        raise InputError("exists and is a file, not a folder", file=str(out), field=field)
    if kind == "file" and out.is_dir():
        raise InputError("is a folder, expected a file name", file=str(out), field=field)
    base = _nearest_existing(out.parent if kind == "file" or not out.exists() else out)
    if not base.is_dir():
        raise InputError(f"cannot be created: {base} is a file, not a folder", file=str(out), field=field)
    try:
        probe = tempfile.mkdtemp(dir=base, prefix=".ttjax-write-check.")
        os.rmdir(probe)
    except OSError as err:
        raise InputError(f"cannot write in {base}: {err.strerror}", file=str(out), field=field) from None


RUN_MARKERS = ("config.json", "checkpoints", "metrics.csv", "summary.json", "sweep.json")


def refuse_previous_run(out: str, hint: str = "name a new folder") -> None:
    """Before any work: a --out folder holding a training run (its config.json, checkpoints/,
    metrics.csv, summary.json; a sweep's too, one or two levels down) is not trained into anew, so
    an old run's checkpoints and rows never mix with a new one's."""
    d = Path(out)
    if not d.is_dir():
        return
    found = [m for m in RUN_MARKERS if (d / m).exists()] + \
        [str(p.relative_to(d)) for p in list(d.glob("*/checkpoints")) + list(d.glob("*/*/checkpoints"))][:1]
    if found:
        raise InputError(f"holds a previous run ({', '.join(found[:3])}); {hint}", file=str(d), field="--out")


def _quiet_third_party() -> None:
    """mujoco.mjx prints "Failed to import warp ..." (to stdout) on import where the optional
    warp GPU backend is absent: import it once here with that print swallowed. orbax logs
    warnings through absl (e.g. a checkpoint's missing metadata file): errors only."""
    import logging

    logging.getLogger("absl").setLevel(logging.ERROR)
    with contextlib.redirect_stdout(io.StringIO()):
        try:
            import mujoco.mjx  # noqa: F401
        except ImportError:
            pass


def _file_of(tb) -> str | None:
    """The file a failed read was reading: an open text file, or a `path`/`file` local, in the
    innermost frame of the traceback that has one."""
    frames = []
    while tb is not None:
        frames.append(tb.tb_frame)
        tb = tb.tb_next
    for frame in reversed(frames):
        for name, value in frame.f_locals.items():
            if isinstance(value, io.TextIOWrapper) and isinstance(getattr(value, "name", None), str):
                return value.name
        for name in ("path", "file", "filename"):
            value = frame.f_locals.get(name)
            if isinstance(value, (str, Path)):
                return str(value)
    return None


def main(argv: list[str] | None = None) -> int:
    if (sys.argv[1:] if argv is None else list(argv)) == ["--version"]:   # without importing every command
        print(f"ttjax {_version()}")
        return 0
    if argv is None and sys.argv[1:2] == ["sysid"]:
        # This process is `ttjax sysid`: numpy's and OpenBLAS's kernels pinned before numpy loads
        # (ttjax.sysid.pin_host_numerics; the subcommands' modules import it).
        from ttjax.sysid import pin_host_numerics

        pin_host_numerics()
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        mod = args._module
        out = getattr(args, "out", None)
        if out:
            kind = mod.out_kind(args) if hasattr(mod, "out_kind") else "dir"
            check_out(out, kind)
        if hasattr(mod, "check_out"):
            mod.check_out(args)
        _quiet_third_party()
        rc = args._run(args)
    except InputError as err:
        print(f"ttjax {args.command}: error: {err}", file=sys.stderr)
        return 2
    except UnicodeDecodeError as err:   # a reader not behind ttjax.errors.read_text: name its file
        where = _file_of(err.__traceback__)
        print(f"ttjax {args.command}: error: {where + ': ' if where else ''}not UTF-8 text ({err.reason} "
              f"at byte {err.start})", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"ttjax {args.command}: interrupted", file=sys.stderr)
        return 130
    return int(rc or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
