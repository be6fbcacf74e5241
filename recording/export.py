"""One topic of a bag as a table: CSV or Parquet (``cm_sim bag export``). No ROS import.

Messages are decoded from the bag's own schemas (:mod:`recording.schemas`), so any
type exports, installed here or not. Labelled Float64MultiArray tables (sample
blocks, cm_base.messages layout) give one row per sample with the
channel names as columns; any other type one row per message, its fields flattened
with dotted names (``linear_acceleration.x``, ``position.0``) after the log time:
``log_time_s`` in a CSV (exact decimal text), ``log_time_ns`` (int64) in Parquet.
A field a message lacks (a shorter array) is empty in CSV, null in Parquet.
"""
import csv
import os
from typing import Iterable, Optional

import numpy as np

from cm_base.errors import MissingDependency
from cm_base.messages import LayoutError, msg_to_table
from recording.errors import BagError
from recording.metadata import BagMessage
from recording.schemas import SchemaDecoder, flatten

FORMATS = ('csv', 'parquet')
PARQUET_SUFFIXES = ('.parquet', '.pq')


def export_format(output: str, fmt: Optional[str] = None) -> str:
    """``'csv'`` or ``'parquet'``: ``fmt`` if given, else by the output's suffix
    (``.parquet``/``.pq``; anything else and stdout ``-`` are CSV). BagError for an
    unknown format, or Parquet asked for stdout."""
    if fmt is None:
        fmt = 'parquet' if os.path.splitext(output)[1].lower() in PARQUET_SUFFIXES else 'csv'
    if fmt not in FORMATS:
        raise BagError(f'unknown export format {fmt!r} (formats: {", ".join(FORMATS)})')
    if fmt == 'parquet' and output == '-':
        raise BagError('Parquet is binary: give an output file, not - (stdout)')
    return fmt


def _tables(type_name, first_msg, decoded):
    """(columns, rows) of every message when they are labelled tables with the columns
    of the first, None when the first is not a labelled Float64MultiArray."""
    if type_name.split('/')[-1] != 'Float64MultiArray':
        return None
    try:
        _, columns = msg_to_table(first_msg)
    except (LayoutError, AttributeError, TypeError):
        return None

    def rows():
        for i, msg in enumerate(decoded):
            try:
                table, cols = msg_to_table(msg)
            except LayoutError as exc:
                raise BagError(f'message {i} is not a labelled table ({exc}): not one table') \
                    from None
            if cols != columns:
                raise BagError(f'message {i} has columns {cols}, the first had {columns}: '
                               f'not one table')
            yield table
    return columns, rows()


def _records(messages, decoder):
    """(header, [(log_time_ns, {name: value})]) of flattened messages, the header in
    order of first appearance."""
    header, seen, records = [], set(), []
    for m in messages:
        flat = flatten(decoder.decode(m.type, m.data))
        for key, _ in flat:
            if key not in seen:
                seen.add(key)
                header.append(key)
        records.append((m.log_time_ns, dict(flat)))
    return header, records


def export_topic(messages: Iterable[BagMessage], schemas: dict, out, fmt: str = 'csv') -> int:
    """Write the messages of one topic to ``out`` (a text file for CSV, a binary file
    for Parquet); return the number of rows.

    Parameters
    ----------
    messages : iterable of BagMessage
        One topic's messages, still serialised, in log-time order.
    schemas : dict
        ``{type name: (encoding, text)}`` of the bag (``BagReader.schemas()``).
    out : file
        Opened for writing (``newline=''`` for CSV; binary for Parquet).
    fmt : str
        ``'csv'`` or ``'parquet'``.
    """
    decoder = SchemaDecoder(schemas)
    messages = iter(messages)
    first = next(messages, None)
    if first is None:
        return _write(out, fmt, ['log_time_s' if fmt == 'csv' else 'log_time_ns'], [])
    first_msg = decoder.decode(first.type, first.data)
    rest = (decoder.decode(m.type, m.data) for m in messages)
    tables = _tables(first.type, first_msg, _chain(first_msg, rest))
    if tables is not None:
        columns, blocks = tables
        if fmt == 'csv':
            writer = csv.writer(out)
            writer.writerow(columns)
            rows = 0
            for table in blocks:
                writer.writerows(table.tolist())
                rows += len(table)
            return rows
        data = np.concatenate(list(blocks))
        return _write_parquet(out, {c: data[:, j] for j, c in enumerate(columns)}, len(data))
    header, records = _records(_chain(first, messages), decoder)
    if fmt == 'csv':
        rows = []
        for t_ns, values in records:
            sec, frac = divmod(t_ns, 10 ** 9)  # exact: a float would round the nanoseconds
            rows.append([f'{sec}.{frac:09d}'] + [values.get(k, '') for k in header])
        return _write(out, fmt, ['log_time_s'] + header, rows)
    columns = {'log_time_ns': [t for t, _ in records]}
    columns.update((k, [values.get(k) for _, values in records]) for k in header)
    return _write_parquet(out, columns, len(records))


def _write(out, fmt, header, rows):
    if fmt == 'parquet':
        return _write_parquet(out, {h: [] for h in header}, 0)
    writer = csv.writer(out)
    writer.writerow(header)
    writer.writerows(rows)
    return len(rows)


def _write_parquet(out, columns: dict, n_rows: int) -> int:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise MissingDependency("Parquet export needs pyarrow: pip install pyarrow (the "
                                "extra 'parquet'); CSV needs nothing") from None
    arrays = {}
    for name, values in columns.items():
        try:
            try:
                arrays[name] = pa.array(values, type=pa.int64() if name == 'log_time_ns'
                                        else None)
            except OverflowError:   # a uint64 field beyond int64, which Arrow infers
                arrays[name] = pa.array(values, type=pa.uint64())
        except (pa.ArrowInvalid, pa.ArrowTypeError, OverflowError) as exc:
            raise BagError(f'column {name} mixes value types Parquet cannot hold in one '
                           f'column ({exc})') from None
    pq.write_table(pa.table(arrays), out)
    return n_rows


def _chain(first, rest):
    yield first
    yield from rest
