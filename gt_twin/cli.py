"""``gt-twin`` command line: one subcommand per module in :mod:`gt_twin.commands`.

Each subcommand module defines ``NAME``, ``HELP``, ``add_arguments(parser)`` and
``run(args) -> dict``. With ``--json`` the returned dict is printed as exactly one JSON
object on stdout; progress and logs go to stderr. Errors in the input (``InputError``,
``ValueError`` from validation, and command-line errors) exit with status 2 and a one-line
message; a solver that does not converge (``SolverError``) exits with status 3 and its
partial result. With ``--json`` both still print exactly one JSON object (``error`` set).
"""

from __future__ import annotations

import argparse
import importlib
import json
import pkgutil
import sys
from typing import Any

from gt_twin import commands, progress
from gt_twin.errors import GtTwinError, SolverError
from gt_twin.jsonio import to_jsonable


def _command_modules() -> list[Any]:
    mods = []
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        mods.append(importlib.import_module(f"{commands.__name__}.{info.name}"))
    return mods


class UsageError(Exception):
    """A command-line error (unknown flag, missing or malformed value)."""


class _Parser(argparse.ArgumentParser):
    """argparse that raises instead of printing usage and exiting, so --json holds."""

    def error(self, message: str) -> None:  # type: ignore[override]
        if "expected one argument" in message:
            message += " (a negative number needs the = form, e.g. --Ngen=-5e6)"
        raise UsageError(f"{self.prog}: {message}")


class _HelpFormatter(argparse.HelpFormatter):
    """Shows each option's default unless its help already names one, or it has none."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if ("default" in text or action.default in (None, False, argparse.SUPPRESS)
                or not action.option_strings):
            return text
        return text + " (default: %(default)s)"


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="gt-twin", description="gt_twin: digital twin of a GE PG9171E gas "
                     "turbine (steady and dynamic models, calibration, ROS 2 replay, "
                     "sim-to-real gap diagnosis). Every subcommand takes --json.")
    sub = parser.add_subparsers(dest="command", required=True)
    for mod in _command_modules():
        p = sub.add_parser(mod.NAME, help=mod.HELP, description=mod.HELP,
                           formatter_class=_HelpFormatter)
        p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        args = parser.parse_args(argv)
    except UsageError as exc:
        if "--json" in argv:
            cmd = next((a for a in argv if not a.startswith("-")), None)
            print(json.dumps({"error": str(exc), "command": cmd}))
        print(f"error: {exc}", file=sys.stderr)
        return 2
    progress.set_json(getattr(args, "json", False))  # bars: gt_twin.progress.enabled
    try:
        result = args._run(args)
    except SolverError as exc:
        print(f"gt-twin {args.command}: error: {exc}", file=sys.stderr)
        if getattr(args, "json", False):
            out = {**to_jsonable(exc.result), "error": str(exc), "command": args.command}
            print(json.dumps(out, allow_nan=False))
        elif exc.result.get("summary"):
            print(exc.result["summary"])
        return 3
    except (GtTwinError, ValueError, FileNotFoundError) as exc:
        msg = f"gt-twin {args.command}: error: {exc}"
        if getattr(args, "json", False):
            print(json.dumps({"error": str(exc), "command": args.command}))
        print(msg, file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(to_jsonable(result), allow_nan=False))
    elif result is not None:
        summary = result.get("summary") if isinstance(result, dict) else None
        print(summary if summary else json.dumps(to_jsonable(result), indent=2, allow_nan=False))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
