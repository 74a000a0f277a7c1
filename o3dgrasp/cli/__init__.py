"""The ``o3dgrasp`` command line: a thin layer over the Python API.

Each subcommand lives in its own module with ``add_parser(subparsers)`` and ``run(args)``;
heavy modules are imported inside ``run`` so that ``o3dgrasp --help`` is instant.
Every :class:`~o3dgrasp.errors.O3dGraspError` becomes one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys

from .. import __version__
from ..errors import O3dGraspError
from . import batch, evaluate, export, fit_weights, grasp, grid, locate, pick, sources

__all__ = ["build_parser", "main"]

COMMANDS = (grasp, batch, export, grid, evaluate, fit_weights, locate, pick, sources)


class _Parser(argparse.ArgumentParser):
    """argparse, whose errors are one line (no usage dump) pointing at ``--help``."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _glue_values(parser: argparse.ArgumentParser, argv: list[str]) -> list[str]:
    """*argv* with each option that takes one value joined to a value starting with ``-``.

    argparse reads ``--bin -10,0,0,450,330,150`` or ``--up -z`` as two options; given as
    ``--bin=-10,…`` (or ``-g-x.toml`` for a short option) they are what the user meant.
    A value that is itself one of the command's options is left alone (``--out --rrd``
    is then the error it is).
    """
    out: list[str] = []
    current = parser
    i = 0
    while i < len(argv):
        token = argv[i]
        out.append(token)
        i += 1
        if token == "--":
            out.extend(argv[i:])
            break
        sub = next(
            (a for a in current._actions if isinstance(a, argparse._SubParsersAction)), None
        )
        if sub is not None and token in sub.choices:
            current = sub.choices[token]
            continue
        one_value = {
            o
            for a in current._actions
            if a.nargs is None and type(a).__name__ not in _FLAG_ACTIONS
            for o in a.option_strings
        }
        known = {o for a in current._actions for o in a.option_strings}
        if token in one_value and i < len(argv):
            value = argv[i]
            if value.startswith("-") and value != "-" and value.split("=")[0] not in known:
                out[-1] = f"{token}={value}" if token.startswith("--") else token + value
                i += 1
    return out


#: Actions whose nargs is None but take no value.
_FLAG_ACTIONS = {"_VersionAction", "_HelpAction", "_CountAction"}


class _OneLine(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        return f"o3dgrasp: {record.levelname.lower()}: {record.getMessage()}"


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="o3dgrasp",
        description=(
            "Generate and rank grasps for vacuum and magnetic grippers on flat workpieces "
            "(sheet metal) from the part's CAD mesh and the gripper's geometry."
        ),
        epilog="Run 'o3dgrasp COMMAND --help' for a command's options. Docs: docs/cli.md",
    )
    parser.add_argument("--version", action="version", version=f"o3dgrasp {__version__}")
    _add_verbosity(parser)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for command in COMMANDS:
        command.add_parser(sub)
    for command_parser in sub.choices.values():  # `o3dgrasp grasp … -q` works too
        _add_verbosity(command_parser, default=argparse.SUPPRESS)
    return parser


def _add_verbosity(parser: argparse.ArgumentParser, *, default=False) -> None:
    verbosity = parser.add_mutually_exclusive_group()
    verbosity.add_argument(
        "-v", "--verbose", action="store_true", default=default, help="also print progress details"
    )
    verbosity.add_argument(
        "-q", "--quiet", action="store_true", default=default, help="print errors only"
    )


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``o3dgrasp`` command; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(_glue_values(parser, sys.argv[1:] if argv is None else list(argv)))
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_OneLine())
    root = logging.getLogger("o3dgrasp")
    level = root.level  # restored at the end: a caller's own logging is left as it was
    root.addHandler(handler)
    root.setLevel(
        logging.ERROR if args.quiet else logging.INFO if args.verbose else logging.WARNING
    )
    try:
        return args.run(args) or 0
    except O3dGraspError as exc:
        print(f"o3dgrasp: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("o3dgrasp: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `o3dgrasp grasp … | head`: the reader left, nothing to report
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    finally:
        root.removeHandler(handler)
        root.setLevel(level)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
