"""``o3dgrasp sources``: the installed geometry sources, and the broken ones."""

from __future__ import annotations

import argparse
import sys

HELP = "list the installed geometry sources (part file readers)"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sources",
        help=HELP,
        description=(
            "List the geometry sources registered in the 'o3dgrasp.sources' entry-point "
            "group, in the order they are tried on a part file. A plugin that fails to "
            "load is listed as broken, with the reason. Pick one with "
            "'o3dgrasp grasp PART --source NAME'."
        ),
        epilog="Writing a source: docs/plugins.md",
    )
    p.set_defaults(run=run)


def run(args: argparse.Namespace, *, file=None) -> int:
    from ..sources import installed_sources

    file = file or sys.stdout
    entries = installed_sources()
    if not entries:
        print("no geometry sources installed", file=file)
        return 0
    width = max(len(e.name) for e in entries)
    for e in entries:
        if e.broken:
            print(f"{e.name:<{width}}  BROKEN  {e.target} ({e.distribution}): {e.error}", file=file)
            continue
        suffixes = " ".join(e.suffixes) or "any"
        print(f"{e.name:<{width}}  ok      {e.description}", file=file)
        print(
            f"{'':<{width}}          reads {suffixes}; from {e.distribution} ({e.target})",
            file=file,
        )
        for key, text in (getattr(e.source, "options", None) or {}).items():
            print(f"{'':<{width}}          --source-option {key}=...: {text}", file=file)
    return 0
