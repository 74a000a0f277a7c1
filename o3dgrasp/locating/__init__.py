"""Locating parts in a bin's scan from their CAD (``o3dgrasp locate``; docs/locating.md).

- :mod:`.model`: each part's planar faces, outlines and surface samples;
- :mod:`.scene`: the scan as a range image, the bin taken out, smooth regions;
- :mod:`.search`: a region's plane matched to a face, aligned in 2-D;
- :mod:`.verify`: a pose checked against what the sensor sees;
- :mod:`.symmetry`: the rigid motions that put a part onto itself;
- :mod:`.locate`: all of it, region by region (:func:`locate_parts`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .._lazy import lazy_names

if TYPE_CHECKING:
    from .locate import locate_parts

__all__ = ["locate_parts"]

__getattr__, __dir__ = lazy_names(globals(), {"locate_parts": "locate"}, __all__)
