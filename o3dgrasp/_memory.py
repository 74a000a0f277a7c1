"""How much memory a run may plan to use: estimates are checked against it before the
arrays they describe are made, so that a run too large for the machine is one line, not a
machine brought to a halt."""

from __future__ import annotations

import os

from .errors import InvalidInputError

__all__ = ["MEMORY_SHARE", "available_memory_bytes", "check_fits"]

#: The share of the available memory a run may plan to use.
MEMORY_SHARE = 0.8


def available_memory_bytes() -> int:
    """The memory this machine can give a run now (Linux: MemAvailable), in bytes."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return 8 * 2**30


def check_fits(need_bytes: float, *, what: str, hint: str = "") -> None:
    """Refuse *what* (e.g. ``"g.toml: the footprints of g at 24 angles"``) when its
    *need_bytes* exceed :data:`MEMORY_SHARE` of the memory available: one line with both."""
    have = MEMORY_SHARE * available_memory_bytes()
    if need_bytes > have:
        raise InvalidInputError(
            f"{what} need about {_size(need_bytes)}, more than the memory available "
            f"({_size(have)})" + (f": {hint}" if hint else "")
        )


def _size(n: float) -> str:
    return f"{n / 2**30:.1f} GB" if n >= 2**30 else f"{n / 2**20:.0f} MB"
