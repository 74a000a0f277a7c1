"""Reading a recording back: an ``.rrd`` file's data as numpy arrays, by entity path.

Decodes the Arrow record batches of :class:`rerun.chunk.RrdReader` (which needs only
pyarrow); the tests and tools/recording_picture.py compare them with the run's arrays.
Images come back on their view's (row, col) grid, exactly as they were logged.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import SourceError

__all__ = ["RecordedEntity", "read_recording"]


@dataclass(frozen=True, slots=True)
class RecordedEntity:
    """What one entity path of a recording holds.

    Attributes
    ----------
    path : str
    steps : tuple of int
        The ``step`` values it was logged at, sorted (empty if only static).
    static : bool
        Some of its data is static (on no timeline).
    values : dict
        ``"Archetype:component"`` (or the plain name of an ``AnyValues`` field) -> its
        latest value: images as numpy arrays (``DepthImage:buffer`` -> (H, W) float32),
        ``Transform3D:mat3x3`` as (1, 3, 3) matrices, other numeric batches as numpy
        arrays, text batches as lists of str, ragged batches (line strips) as lists of
        arrays.
    """

    path: str
    steps: tuple[int, ...]
    static: bool
    values: dict[str, Any]


def read_recording(path: str | os.PathLike[str]) -> dict[str, RecordedEntity]:
    """Read the data of an ``.rrd`` file (its first recording) back, by entity path.

    Static data wins over temporal data; of temporal data the row at the highest ``step``
    wins (the state at the end of the timeline, as the viewer shows it).

    Raises
    ------
    SourceError
        The file cannot be read as a Rerun recording.
    """
    from rerun.chunk import RrdReader

    try:
        chunks = RrdReader(str(path)).stream().to_chunks()
    except (ValueError, RuntimeError, OSError) as exc:  # missing / not an RRD file
        raise SourceError(f"{path}: not a readable Rerun recording ({exc})") from None
    latest: dict[str, dict[str, tuple]] = {}
    steps: dict[str, set[int]] = {}
    static: set[str] = set()
    for chunk in chunks:
        entity = chunk.entity_path
        rb = chunk.to_record_batch()
        timelines = set(chunk.timeline_names)
        names = [n for n in rb.schema.names if n not in timelines and not n.startswith("rerun.")]
        step_values = rb.column("step").to_pylist() if "step" in timelines else [None] * rb.num_rows
        if chunk.is_static:
            static.add(entity)
        for row, step in enumerate(step_values):
            if step is not None:
                steps.setdefault(entity, set()).add(step)
            rank = (1, 0) if chunk.is_static else (0, step if step is not None else -1)
            for name in names:
                cell = rb.column(name)[row]
                if not cell.is_valid:
                    continue
                slot = latest.setdefault(entity, {})
                if name not in slot or rank >= slot[name][0]:
                    slot[name] = (rank, cell, rb, row)
    out = {}
    for entity, slot in latest.items():
        values = {}
        for name, (_, cell, rb, row) in slot.items():
            if name.endswith(":format"):
                continue
            if name.endswith(":buffer"):
                fmt_name = name.replace(":buffer", ":format")
                fmt = slot[fmt_name][1].as_py()[0] if fmt_name in slot else None
                values[name] = _decode_image(cell, fmt)
            elif name.endswith(":mat3x3"):  # stored column-major
                values[name] = np.asarray(cell.as_py(), float).reshape(-1, 3, 3).transpose(0, 2, 1)
            else:
                values[name] = _decode(cell.as_py())
        out[entity] = RecordedEntity(
            entity, tuple(sorted(steps.get(entity, ()))), entity in static, values
        )
    return out


_CHANNEL_DTYPES = {
    6: np.uint8,
    7: np.int8,
    8: np.uint16,
    9: np.int16,
    10: np.uint32,
    11: np.int32,
    12: np.uint64,
    13: np.int64,
    33: np.float16,
    34: np.float32,
    35: np.float64,
}
_CHANNELS = {None: 1, 1: 1, 2: 3, 3: 4, 4: 3, 5: 4}  # ColorModel: L, RGB, RGBA, BGR, BGRA


def _decode_image(cell, fmt: dict | None) -> np.ndarray:
    data = cell.values[0].values.to_numpy(zero_copy_only=False)
    if fmt is None:
        return data
    dtype = _CHANNEL_DTYPES.get(fmt.get("channel_datatype"), np.uint8)
    image = np.frombuffer(data.tobytes(), dtype)
    channels = _CHANNELS.get(fmt.get("color_model"), 1)
    shape = (fmt["height"], fmt["width"]) + ((channels,) if channels > 1 else ())
    return image.reshape(shape)


def _decode(value):
    if isinstance(value, list) and value and all(isinstance(v, str) for v in value):
        return value
    try:
        array = np.asarray(value)
    except ValueError:  # ragged: line strips of different lengths
        return [np.asarray(v) for v in value]
    return value if array.dtype == object else array
