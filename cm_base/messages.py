"""The one conversion helper per message kind, shared by every node (ARCHITECTURE §4).

Labelled Float64MultiArray: a 2-D table, row-major.
``layout.dim[0]``: label = what a row is (``samples`` for sample blocks,
``modes``, ``bins`` ...), size = rows, stride = rows*cols.
``layout.dim[1]``: label = comma-separated column names, size = cols, stride = cols.
A set of labelled scalars is a one-row table.
"""
import array
import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from cm_base.status import Level


class LayoutError(ValueError):
    """A message does not follow the labelled-table layout; the text says why."""


def table_to_msg(table: ArrayLike, columns: Iterable[str],
                 row_label: str = 'samples') -> Float64MultiArray:
    """Build a labelled Float64MultiArray.

    Parameters
    ----------
    table : array_like, shape (rows, cols) or (cols,)
        The values; a 1-D one is one row.
    columns : iterable of str
        The column names, ``cols`` of them, non-empty and without commas.
    row_label : str
        What a row is (``samples``, ``modes``, ``bins`` ...).

    Returns
    -------
    Float64MultiArray
        The table in the labelled layout of this module's docstring.

    Raises
    ------
    LayoutError
        If the shape and the names disagree, or a name is empty or has a comma.
    """
    arr = np.asarray(table, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr.reshape(1, -1)
    columns = list(columns)
    if arr.ndim != 2 or arr.shape[1] != len(columns):
        raise LayoutError(f'table shape {arr.shape} does not match {len(columns)} column names')
    if any((',' in c) or not c for c in columns):
        raise LayoutError('column names must be non-empty and contain no comma')
    rows, cols = arr.shape
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=row_label, size=rows, stride=rows * cols),
                      MultiArrayDimension(label=','.join(columns), size=cols, stride=cols)]
    msg.layout.data_offset = 0
    # array('d') filled from the contiguous buffer is rclpy's fast path for float64[].
    data = array.array('d')
    data.frombytes(np.ascontiguousarray(arr).tobytes())
    msg.data = data
    return msg


def msg_to_table(msg: Float64MultiArray, require: Iterable[str] = (),
                 row_label: str | None = None) -> tuple[NDArray[np.float64], list[str]]:
    """Parse a labelled Float64MultiArray.

    Parameters
    ----------
    msg : Float64MultiArray
        A message in the labelled layout.
    require : iterable of str
        Column names that must be present.
    row_label : str or None
        The row label expected (None: any).

    Returns
    -------
    table : ndarray, shape (rows, cols)
        The values (a view of the message's data).
    columns : list of str
        The column names.

    Raises
    ------
    LayoutError
        With a one-line reason for anything malformed: wrong number of dims, sizes
        that disagree with the data length, duplicate or missing column names, or an
        unexpected row label.
    """
    dims = list(msg.layout.dim)
    if len(dims) != 2:
        raise LayoutError(f'expected 2 layout dims (rows, columns), got {len(dims)}')
    rows, cols = int(dims[0].size), int(dims[1].size)
    columns = [c.strip() for c in dims[1].label.split(',')] if dims[1].label else []
    if len(columns) != cols:
        raise LayoutError(f'{len(columns)} column labels for {cols} columns')
    if len(set(columns)) != len(columns):
        raise LayoutError('duplicate column labels')
    if row_label is not None and dims[0].label != row_label:
        raise LayoutError(f'row label {dims[0].label!r}, expected {row_label!r}')
    offset = int(msg.layout.data_offset)
    data = np.asarray(msg.data, dtype=np.float64)
    if data.size != offset + rows * cols:
        raise LayoutError(f'data length {data.size} != offset {offset} + {rows} x {cols}')
    if rows == 0 or cols == 0:
        raise LayoutError('empty table')
    missing = [c for c in require if c not in columns]
    if missing:
        raise LayoutError('missing column(s): ' + ', '.join(missing))
    return data[offset:].reshape(rows, cols), columns


def scalars_to_msg(values: Mapping[str, float],
                   row_label: str = 'values') -> Float64MultiArray:
    """Build a one-row labelled table from an ordered mapping name -> float."""
    return table_to_msg(np.array([[float(v) for v in values.values()]]), list(values), row_label)


def msg_to_scalars(msg: Float64MultiArray) -> dict[str, float]:
    """Read a labelled table's first row as name -> float (scalars_to_msg's inverse)."""
    arr, cols = msg_to_table(msg)
    return dict(zip(cols, arr[0].tolist()))


def seconds_to_time(t_s: float) -> Time:
    """Convert non-negative seconds (s) to a builtin_interfaces/Time."""
    sec = int(math.floor(t_s))
    nsec = int(round((t_s - sec) * 1e9))
    if nsec >= 1_000_000_000:
        sec, nsec = sec + 1, nsec - 1_000_000_000
    return Time(sec=sec, nanosec=nsec)


def time_to_seconds(stamp: Time) -> float:
    """Convert a builtin_interfaces/Time to seconds (s)."""
    return float(stamp.sec + stamp.nanosec * 1e-9)


def value_text(v: object) -> str:
    """Write a KeyValue value.

    Floats so that ``float()`` reads the same float back (repr: an epoch time keeps
    its microseconds), bools as true/false, the rest as str.
    """
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (np.floating,)):
        return repr(float(v))
    return str(v)


def make_status(name: str, hardware_id: str, level: Level | int | str, message: str,
                values: Mapping[str, Any]) -> DiagnosticStatus:
    """Build a DiagnosticStatus in the diagnostic_updater style: level, words, key/values.

    Parameters
    ----------
    name, hardware_id, message : str
        The status's fields.
    level : Level, int or str
        A status.Level, its int, or 'OK' | 'WARN' | 'ERROR' | 'STALE'.
    values : mapping
        Ordered key/values; numbers kept exact (``value_text``).

    Returns
    -------
    DiagnosticStatus
    """
    level = Level[level] if isinstance(level, str) else Level(level)
    st = DiagnosticStatus()
    st.level = bytes([int(level)])
    st.name = name
    st.hardware_id = hardware_id
    st.message = message
    st.values = [KeyValue(key=str(k), value=value_text(v)) for k, v in values.items()]
    return st


def level_name(level: bytes | bytearray | int) -> str:
    """Name a DiagnosticStatus level (bytes or int): 'OK', 'WARN', 'ERROR' or 'STALE'."""
    if isinstance(level, (bytes, bytearray)):
        level = level[0]
    try:
        return Level(level).name
    except ValueError:
        raise ValueError(f'unknown diagnostic level {level!r}') from None
