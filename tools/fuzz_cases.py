"""The mutations of tools/fuzz.py (random bytes, truncation, flipped bytes and words,
hostile numbers, mutated lines, a soup of the format's own words) and the cases they make:
each damaged seed file written into a folder of its own.
"""

from __future__ import annotations

import random
import re
import struct
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

from fuzz_seeds import FORMATS, SAMPLES, Format

_HOSTILE_NUMBERS = [
    b"nan", b"-nan", b"inf", b"-inf", b"1e309", b"-1e309", b"1e-320", b"0", b"-0", b"-1",
    b"-2", b"255", b"256", b"65536", b"2147483647", b"2147483648", b"4294967295",
    b"4294967296", b"-2147483649", b"18446744073709551616", b"99999999999999999999999",
    b"0x10", b"1,5", b"1.2.3", b"", b"+", b"-", b"e", b"1e", b"a", b"1_000", b"\xff",
    # magnitudes a gripper or pose value must refuse: past 10 m, far past, too fine
    b"10001", b"1e12", b"-1e12", b"1e300", b"1e-9", b"0.0001",
]
_HOSTILE_WORDS = [0, 1, 0xFF, 0x7FFFFFFF, 0x80000000, 0xFFFFFFFF, 0x7FC00000, 0x7F800000,
                  0x3F800000, 0x00800000, 0x0000FFFF, 0x10000000]
_NUMBER = re.compile(rb"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def _random_bytes(data: bytes, rng: random.Random) -> bytes:
    return rng.randbytes(rng.choice([1, 7, 84, 100, 500, 2048, 5000]))


def _header_then_random(data: bytes, rng: random.Random) -> bytes:
    keep = rng.randint(1, min(len(data), 400))
    return data[:keep] + rng.randbytes(rng.randint(0, 2000))


def _truncate(data: bytes, rng: random.Random) -> bytes:
    return data[: rng.randrange(0, len(data))]


def _flip_bytes(data: bytes, rng: random.Random) -> bytes:
    out = bytearray(data)
    for _ in range(rng.choice([1, 2, 5, 20])):
        out[rng.randrange(len(out))] = rng.randrange(256)
    return bytes(out)


def _overwrite_words(data: bytes, rng: random.Random) -> bytes:
    out = bytearray(data)
    for _ in range(rng.choice([1, 2, 4])):
        at = rng.randrange(0, max(1, len(out) - 4))
        out[at:at + 4] = struct.pack("<I", rng.choice(_HOSTILE_WORDS))
    return bytes(out[: len(data)])


def _mutate_numbers(data: bytes, rng: random.Random) -> bytes:
    spans = [m.span() for m in _NUMBER.finditer(data)]
    if not spans:
        return _flip_bytes(data, rng)
    chosen = sorted(rng.sample(spans, min(len(spans), rng.choice([1, 2, 3, 8]))), reverse=True)
    out = data
    for start, end in chosen:
        out = out[:start] + rng.choice(_HOSTILE_NUMBERS) + out[end:]
    return out


def _mutate_lines(data: bytes, rng: random.Random) -> bytes:
    lines = data.split(b"\n")
    for _ in range(rng.choice([1, 2, 4])):
        i = rng.randrange(len(lines))
        op = rng.choice(["delete", "duplicate", "swap", "garbage", "split", "repeat"])
        if op == "delete" and len(lines) > 1:
            del lines[i]
        elif op == "duplicate":
            lines.insert(i, lines[i])
        elif op == "swap":
            j = rng.randrange(len(lines))
            lines[i], lines[j] = lines[j], lines[i]
        elif op == "garbage":
            lines.insert(i, rng.choice([b"garbage line", b"v a b c", b"f 1 2", b"f 0 0 0",
                                        b"f -99 1 2", b"element vertex -1", b"end_header",
                                        b"DATA ascii", b"\x00\x00", rng.randbytes(12)]))
        elif op == "split":
            lines[i : i + 1] = lines[i].split(b" ", 1)
        elif op == "repeat":
            lines.extend([lines[i]] * rng.choice([10, 1000]))
    return b"\n".join(lines)


def _word_soup(data: bytes, rng: random.Random) -> bytes:
    """Lines made of the seed's own words and hostile numbers, in random order."""
    words = data.split() or [b"x"]
    lines = []
    for _ in range(rng.randint(1, 60)):
        n = rng.randint(1, 7)
        line = [rng.choice(words) if rng.random() < 0.7 else rng.choice(_HOSTILE_NUMBERS)
                for _ in range(n)]
        lines.append(b" ".join(line))
    head = data.split(b"\n", 1)[0] if rng.random() < 0.5 else b""
    return b"\n".join([head, *lines]) + b"\n"


MUTATIONS: dict[str, Callable[[bytes, random.Random], bytes]] = {
    "random": _random_bytes,
    "header+random": _header_then_random,
    "truncate": _truncate,
    "flip": _flip_bytes,
    "words": _overwrite_words,
    "numbers": _mutate_numbers,
    "lines": _mutate_lines,
    "soup": _word_soup,
}


@dataclass(frozen=True, slots=True)
class Case:
    """One hostile input: which format and mutation made it, and where it is."""

    index: int
    format: str
    mutation: str
    path: Path


def make_cases(
    folder: Path,
    formats: Iterable[str],
    cases_per_format: int,
    *,
    seed: int,
    mutations: Iterable[str] = tuple(MUTATIONS),
) -> list[Case]:
    """Write *cases_per_format* mutated files per format into *folder* (deterministic).

    The first cases of a format take the *mutations* in turn, the rest at random.
    """
    folder.mkdir(parents=True, exist_ok=True)
    mutations = list(mutations)
    out: list[Case] = []
    for name in formats:
        fmt = FORMATS[name]
        rng = random.Random(f"{seed}:{name}")
        seeds = [s() for s in fmt.seeds]
        for k in range(cases_per_format):
            mutation = mutations[k] if k < len(mutations) else rng.choice(mutations)
            data = MUTATIONS[mutation](rng.choice(seeds), rng)
            out.append(_write_case(folder / f"{name}_{k:04d}", fmt, data,
                                   index=len(out), mutation=mutation))
    return out


def seed_cases(folder: Path, formats: Iterable[str]) -> list[Case]:
    """Every valid seed file of *formats*, unchanged (each must read)."""
    out: list[Case] = []
    for name in formats:
        fmt = FORMATS[name]
        for k, make in enumerate(fmt.seeds):
            out.append(_write_case(folder / f"{name}_seed{k}", fmt, make(),
                                   index=len(out), mutation="none"))
    return out


def _write_case(case_dir: Path, fmt: Format, data: bytes, *, index: int, mutation: str) -> Case:
    case_dir.mkdir(parents=True, exist_ok=True)
    path = case_dir / f"case{fmt.suffix}"
    path.write_bytes(data)
    if fmt.kind == "gripper":  # a gripper that names its mesh finds it beside it
        (case_dir / "cup_mesh.stl").write_bytes((SAMPLES / "grippers/cup_mesh.stl").read_bytes())
    return Case(index, fmt.name, mutation, path)

