"""Fuzz o3dgrasp's file readers with hostile inputs, each case in a child process.

Every case starts from a small valid file of one format (written here, or a sample
file), is damaged by one mutation (random bytes, truncation at a random offset, flipped
bytes, mutated numbers, mutated lines, a soup of the format's own words), and is handed
to o3dgrasp in a child process.  A case passes when the child ends with exit code 0 or 2,
prints no traceback, and an error is one line that names the file.  A signal (a native
reader's segmentation fault), a hang, any other exit code or a traceback is a finding.

    python tools/fuzz.py --cases 40 --seed 1                 # every format, the real CLI
    python tools/fuzz.py --mode read --cases 500 obj ply_mesh  # readers only, many cases
    python tools/fuzz.py --list
    python tools/fuzz.py --cases 200 --keep /tmp/fuzz_found  # keep each failing input

``--mode cli`` runs ``python -m o3dgrasp grasp/evaluate`` per case (slow, the whole
pipeline).  ``--mode read`` runs many cases in one long-lived child (``load_bodies``
with the scan pipeline, ``load_gripper``, ``read_measurements``), restarted when a case
kills it, so a crash still points at its case; ``--readers-only`` stops a part file
after its reader.  tests/test_fuzz.py runs a bounded, seeded sample of both.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # tools/ is no package: its siblings
from fuzz_cases import MUTATIONS, Case, make_cases, seed_cases
from fuzz_run import (
    Outcome,
    cli_command,
    judge,
    read_case,
    read_file,
    read_listing,
    run_cli,
    run_cli_cases,
    run_read_cases,
    zygote_main,
)
from fuzz_seeds import FORMATS, Format

__all__ = [  # this tool's interface (tests/test_fuzz.py loads it by path), from its modules
    "FORMATS", "MUTATIONS", "Case", "Format", "Outcome", "cli_command", "judge", "main",
    "make_cases", "read_case", "read_file", "run_cli", "run_cli_cases", "run_read_cases",
    "seed_cases", "summarise",
]  # fmt: skip


# ------------------------------------------------------------------------------- report


def summarise(outcomes: list[Outcome]) -> str:
    """One line per format: how many cases passed, and each kind of finding with a case."""
    lines = []
    by_format: dict[str, list[Outcome]] = {}
    for o in outcomes:
        by_format.setdefault(o.case.format, []).append(o)
    for name, group in by_format.items():
        verdicts = Counter(o.verdict for o in group)
        bad = {v: n for v, n in verdicts.items() if v not in ("ok", "error")}
        line = f"{name:16s} {len(group):4d} cases: {verdicts['ok']} read, {verdicts['error']} refused"
        if bad:
            line += "; FINDINGS " + ", ".join(f"{v} x{n}" for v, n in sorted(bad.items()))
            by_mutation = Counter(o.case.mutation for o in group if not o.passed)
            line += " (from " + ", ".join(f"{m} {n}" for m, n in by_mutation.most_common()) + ")"
        lines.append(line)
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("formats", nargs="*", help="formats to fuzz (default: all; see --list)")
    parser.add_argument("--cases", type=int, default=20, help="cases per format (default 20)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--mode", choices=("cli", "read"), default="cli",
                        help="cli: the whole command per case; read: many cases in one "
                             "long-lived child, through load_bodies (fast)")
    parser.add_argument("--jobs", type=int, default=1, help="cases run at once (cli mode)")
    parser.add_argument("--timeout", type=float, default=60.0, help="seconds per case")
    parser.add_argument("--keep", type=Path, help="copy each failing input into this folder")
    parser.add_argument("--verbose", "-v", action="store_true", help="print every finding")
    parser.add_argument("--list", action="store_true", help="list the formats and mutations")
    parser.add_argument("--seeds", action="store_true",
                        help="run the valid seed files only (each must be read)")
    parser.add_argument("--readers-only", action="store_true",
                        help="read mode: stop after the reader (no scan pipeline, no make_part "
                             "splitting into bodies)")
    parser.add_argument("--warm", action="store_true",
                        help="cli mode: fork each case from a process that has imported the "
                             "command line (no interpreter start per case)")
    parser.add_argument("--child", metavar="LISTING", help=argparse.SUPPRESS)
    parser.add_argument("--zygote", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        return read_listing(args.child, pipeline=not args.readers_only)
    if args.zygote:
        return zygote_main()
    if args.list:
        for f in FORMATS.values():
            print(f"{f.name:16s} {f.suffix:6s} {f.kind}")
        print("mutations:", ", ".join(MUTATIONS))
        return 0
    unknown = sorted(set(args.formats) - set(FORMATS))
    if unknown:
        parser.error(f"unknown format {unknown[0]!r} (see --list)")
    formats = args.formats or list(FORMATS)
    start = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="o3dgrasp-fuzz-") as tmp:
        if args.seeds:
            cases = seed_cases(Path(tmp), formats)
        else:
            cases = make_cases(Path(tmp), formats, args.cases, seed=args.seed)

        def show(o: Outcome) -> None:
            if not o.passed and args.verbose:
                print(f"  {o.case.format}/{o.case.mutation} #{o.case.index}: {o.verdict}: "
                      f"{o.detail}", flush=True)

        if args.mode == "cli":
            outcomes = run_cli_cases(cases, jobs=args.jobs, timeout_s=args.timeout, progress=show,
                                     warm=args.warm)
        else:
            outcomes = run_read_cases(cases, timeout_s=args.timeout,
                                      pipeline=not args.readers_only, progress=show)
        if args.keep:
            args.keep.mkdir(parents=True, exist_ok=True)
            for o in outcomes:
                if not o.passed:
                    target = args.keep / f"{o.case.path.parent.name}{o.case.path.suffix}"
                    target.write_bytes(o.case.path.read_bytes())
    print(summarise(outcomes))
    failed = sum(not o.passed for o in outcomes)
    print(f"{len(outcomes)} cases ({args.mode}, seed {args.seed}) in "
          f"{time.monotonic() - start:.0f} s: {failed} findings")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
