"""What can go wrong with a bag, and the per-chunk cap that bounds what reading holds.

Every error is a :class:`BagError` whose ``str()`` is one line for the user.
"""
import math
import os
from typing import Optional


class BagError(Exception):
    """A bag cannot be read or written; ``str()`` is one line for the user."""


class NotABagError(BagError):
    """The path is missing, empty, or not an MCAP file / rosbag2 folder."""


class ChunkTooLargeError(BagError):
    """A chunk (or any record) is larger than the per-chunk cap, stored or expanded."""


class UnsupportedEncodingError(BagError):
    """A channel is not ROS 2 data: message encoding not ``cdr``, or its schema is
    missing or not ``ros2msg``/``ros2idl`` (rosbag2 has no converter for it either)."""


# The per-chunk cap: no record is read, and no chunk decompressed, beyond it, whatever
# size the file claims (writers here make ~1 MiB chunks, rosbag2 ~0.75 MiB). Reading
# holds at most a chunk stored, expanded, and the messages waiting for their turn in
# log time (the cap again, see McapFile._ordered), so the default keeps every bag command under
# 512 MB.
MAX_CHUNK_ENV = 'CM_SIM_BAG_MAX_CHUNK_MB'
DEFAULT_MAX_CHUNK_MB = 64


def max_chunk_bytes(max_chunk_mb: Optional[float] = None) -> int:
    """The per-chunk cap in bytes: ``max_chunk_mb`` (MiB) if given, else the environment
    variable ``CM_SIM_BAG_MAX_CHUNK_MB``, else 64 MiB. BagError for a value that is not
    a positive number."""
    value, where = max_chunk_mb, '--max-chunk-mb'
    if value is None:
        value, where = os.environ.get(MAX_CHUNK_ENV) or DEFAULT_MAX_CHUNK_MB, MAX_CHUNK_ENV
    try:
        mib = float(value)
    except (TypeError, ValueError):
        mib = float('nan')
    if not mib > 0 or math.isinf(mib):
        raise BagError(f'{where}={value!r}: the per-chunk cap must be a positive number of MiB')
    return int(mib * (1 << 20))


def cap_text(limit: int) -> str:
    """The cap ``limit`` (bytes) and how to raise it, for an error message."""
    return (f'the per-chunk cap of {limit / (1 << 20):g} MiB (if the file is trusted, raise it '
            f'with --max-chunk-mb or {MAX_CHUNK_ENV})')
