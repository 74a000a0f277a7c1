"""Snapshot what o3dgrasp produces on every sample part x every sample gripper.

Runs the real ``o3dgrasp grasp`` command once per pair (one process for all of them, so
it is quick) and stores each JSON document, with its ``version`` field removed, and the
sorted entity paths of a recording of the first gripper on each part.  Two snapshots,
taken before and after a refactoring, must then be equal byte for byte:

    python tools/snapshot.py --out /tmp/before          # on the old code
    python tools/snapshot.py --out /tmp/after --compare /tmp/before
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PARTS = sorted((ROOT / "samples/parts").glob("*.stl"))
GRIPPERS = sorted((ROOT / "samples/grippers").glob("*.toml"))
#: Options that open more of the pipeline than the defaults do.
EXTRA_RUNS = {
    "angles": ["--angle-step", "30"],
    "paper": ["--cog", "projection", "--smoothness", "paper", "--views", "world"],
}


def _grasp(argv: list[str]) -> None:
    from o3dgrasp.cli import main

    with contextlib.redirect_stdout(io.StringIO()):
        code = main(["-q", "grasp", *argv])
    if code != 0:
        raise SystemExit(f"o3dgrasp grasp {' '.join(argv)} exited {code}")


def _entity_paths(rrd: Path) -> list[str]:
    from o3dgrasp.recording import read_recording

    return sorted(read_recording(rrd))


def take(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    for part in PARTS:
        for gripper in GRIPPERS:
            for label, extra in [("default", []), *EXTRA_RUNS.items()]:
                if label != "default" and gripper.stem not in ("cups_4", "pad_small"):
                    continue
                name = f"{part.stem}__{gripper.stem}__{label}.json"
                target = out / name
                mass = ["--mass", "1.0"]
                _grasp([str(part.relative_to(ROOT)), "-g", str(gripper.relative_to(ROOT)),
                        "--out", str(target), *mass, *extra])
                doc = json.loads(target.read_text())
                doc.pop("version", None)
                target.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
        rrd = out / f"{part.stem}.rrd"
        _grasp([str(part.relative_to(ROOT)), "-g", "samples/grippers/cups_4.toml", "-g",
                "samples/grippers/pad_small.toml", "--mass", "1.0", "--rrd", str(rrd)])
        (out / f"{part.stem}.entities.txt").write_text("\n".join(_entity_paths(rrd)) + "\n")
        rrd.unlink()
    print(f"wrote {len(list(out.glob('*')))} files to {out}")


def _same_rotation(q: list) -> list:
    """A half turn's quaternion (w = 0) has two spellings; this picks one (first non-zero > 0).

    Before version 0.2 the JSON wrote the one whose largest component is positive; now it
    writes scipy's canonical one (docs/formats.md), which is the same rotation.
    """
    if q[3] == 0:
        first = next((x for x in q if x != 0), 1.0)
        return [-x + 0.0 if first < 0 else x for x in q]
    return q


def _canonical(value):
    if isinstance(value, dict):
        return {k: _same_rotation(v) if k == "quaternion_xyzw" else _canonical(v)
                for k, v in value.items()}
    if isinstance(value, list):
        return [_canonical(v) for v in value]
    return value


def compare(a: Path, b: Path) -> int:
    names = sorted({p.name for p in a.iterdir()} | {p.name for p in b.iterdir()})
    differ, rotation_only = [], []
    for n in names:
        if not (a / n).is_file() or not (b / n).is_file():
            differ.append(n)
        elif (a / n).read_bytes() != (b / n).read_bytes():
            same = n.endswith(".json") and _canonical(json.loads((a / n).read_text())) == (
                _canonical(json.loads((b / n).read_text()))
            )
            (rotation_only if same else differ).append(n)
    for n in differ:
        print(f"differs: {n}")
    for n in rotation_only:
        print(f"same up to the spelling of half-turn quaternions: {n}")
    print(f"{len(names) - len(differ) - len(rotation_only)} of {len(names)} files identical, "
          f"{len(rotation_only)} the same up to half-turn quaternion signs, {len(differ)} differ")
    return 1 if differ else 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="directory for the snapshot")
    parser.add_argument("--compare", type=Path, help="an earlier snapshot to compare with")
    args = parser.parse_args()
    take(args.out)
    return compare(args.compare, args.out) if args.compare else 0


if __name__ == "__main__":
    sys.exit(main())
