"""The recorder's and the player's configurations: frozen dataclasses, checked in one place.

Each node's parameter table (recording/node_params.py) maps its values onto one of these
(``from_parameters``); the node reads the typed fields. Construction checks every field
and names it in the ValueError; a change is ``dataclasses.replace`` (checked again).
No ROS import.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from recording.writer import COMPRESSIONS, DEFAULT_CHUNK_SIZE, DEFAULT_COMPRESSION

DEFAULT_EXCLUDE = ('/rosout', '/parameter_events')


@dataclass(frozen=True)
class RecorderConfig:
    """What the recorder records, where, and how often it writes (units in the names).

    Parameters
    ----------
    topics : topics to record (as given: relative names are resolved by the node);
        None = every topic the graph offers.
    exclude : topics left out when recording every topic.
    output : bag path; '' = the node's default name under bags/.
    split_size_mb : start a new file after this many MB (0 = never).
    split_duration_s : start a new file after this long (s, 0 = never).
    poll_period_s : graph polling period for new topics (s, wall clock).
    flush_period_s : longest time data stays in memory (s, wall clock).
    compression : chunk compression, one of ``recording.writer.COMPRESSIONS``.
    chunk_size_kb : chunk size before it is closed early (kB).
    queue_depth : subscription history depth (messages).
    """

    topics: tuple[str, ...] | None = None
    exclude: tuple[str, ...] = DEFAULT_EXCLUDE
    output: str = ''
    split_size_mb: float = 0.0
    split_duration_s: float = 0.0
    poll_period_s: float = 1.0
    flush_period_s: float = 1.0
    compression: str = DEFAULT_COMPRESSION
    chunk_size_kb: int = DEFAULT_CHUNK_SIZE // 1024
    queue_depth: int = 1000

    def __post_init__(self) -> None:
        if self.compression not in COMPRESSIONS:
            raise ValueError(f'compression must be one of {", ".join(COMPRESSIONS)}, '
                             f'got {self.compression!r}')
        _set(self, topics=_names('topics', self.topics) or None,
             exclude=_names('exclude', self.exclude) or (), output=str(self.output),
             split_size_mb=_number('split_size_mb', self.split_size_mb, 0.0),
             split_duration_s=_number('split_duration_s', self.split_duration_s, 0.0),
             poll_period_s=_number('poll_period_s', self.poll_period_s, 0.0, above=True),
             flush_period_s=_number('flush_period_s', self.flush_period_s, 0.0, above=True),
             chunk_size_kb=_number('chunk_size_kb', self.chunk_size_kb, 1, integer=True),
             queue_depth=_number('queue_depth', self.queue_depth, 1, integer=True))

    @property
    def split_size_bytes(self) -> int:
        """``split_size_mb`` in bytes (0 = no size split)."""
        return int(self.split_size_mb * 1e6)

    @property
    def split_duration_ns(self) -> int:
        """``split_duration_s`` in ns (0 = no time split)."""
        return int(self.split_duration_s * 1e9)

    @property
    def chunk_size_bytes(self) -> int:
        """``chunk_size_kb`` in bytes."""
        return self.chunk_size_kb * 1024

    @classmethod
    def from_parameters(cls, values: Mapping[str, Any]) -> RecorderConfig:
        """The configuration the recorder's parameter values give (names as in
        ``recorder --help``; ``autostart`` is the node's own)."""
        return cls(**_fields_of(cls, values))


@dataclass(frozen=True)
class PlayerConfig:
    """What the player plays and how (units in the names).

    Parameters
    ----------
    bag : bag path, .mcap file or bag folder ('' = given to the node otherwise).
    rate : playback speed factor (1 = recorded timing).
    start_offset_s : start this far into the bag (s).
    loop : play again from the start when done.
    topics : only these topics; None = all.
    remap : topic renames, (from, to) pairs.
    clock_hz : /clock publishing rate with the bag time (Hz, 0 = off).
    delay_s : wait before the first message (s, wall clock).
    wait_subscribers_s : first wait up to this long for every topic's subscriber (s).
    ack_timeout_s : at the end, wait up to this long for reliable acknowledgements (s).
    queue_depth : publisher history depth at least (messages).
    """

    bag: str = ''
    rate: float = 1.0
    start_offset_s: float = 0.0
    loop: bool = False
    topics: tuple[str, ...] | None = None
    remap: tuple[tuple[str, str], ...] = ()
    clock_hz: float = 0.0
    delay_s: float = 1.0
    wait_subscribers_s: float = 0.0
    ack_timeout_s: float = 3.0
    queue_depth: int = 100

    def __post_init__(self) -> None:
        pairs = tuple(tuple(p) for p in self.remap)
        if any(len(p) != 2 or not all(isinstance(s, str) and s for s in p) for p in pairs):
            raise ValueError(f'remap must be (from, to) pairs of topic names, got {self.remap!r}')
        _set(self, bag=str(self.bag), loop=bool(self.loop), remap=pairs,
             topics=_names('topics', self.topics) or None,
             rate=_number('rate', self.rate, 0.0, above=True),
             start_offset_s=_number('start_offset_s', self.start_offset_s, 0.0),
             clock_hz=_number('clock_hz', self.clock_hz, 0.0),
             delay_s=_number('delay_s', self.delay_s, 0.0),
             wait_subscribers_s=_number('wait_subscribers_s', self.wait_subscribers_s, 0.0),
             ack_timeout_s=_number('ack_timeout_s', self.ack_timeout_s, 0.0),
             queue_depth=_number('queue_depth', self.queue_depth, 1, integer=True))

    @property
    def remaps(self) -> dict[str, str]:
        """``remap`` as {recorded name: played name}."""
        return dict(self.remap)

    @classmethod
    def from_parameters(cls, values: Mapping[str, Any]) -> PlayerConfig:
        """The configuration the player's parameter values give (names as in ``player
        --help``); ``remap`` entries are 'from=to' or 'from:=to' strings (ValueError
        naming a malformed one)."""
        kw = _fields_of(cls, values)
        kw['remap'] = tuple(parse_remaps(kw.get('remap') or ()).items())
        return cls(**kw)


def parse_remaps(items: Iterable[str]) -> dict[str, str]:
    """['/a:=/b', '/c=/d', ...] -> {'/a': '/b', '/c': '/d'}; ValueError for a malformed entry.

    ('from=to' is accepted too: it needs no YAML quoting on the command line.)
    """
    out = {}
    for item in items:
        src, sep, dst = item.partition(':=') if ':=' in item else item.partition('=')
        if not sep or not src.strip() or not dst.strip():
            raise ValueError(f"remap entry {item!r} is not 'from:=to' or 'from=to'")
        out[src.strip()] = dst.strip()
    return out


def _fields_of(cls: type[RecorderConfig] | type[PlayerConfig],
               values: Mapping[str, Any]) -> dict[str, Any]:
    """The values that are fields of ``cls`` (the table's names are the fields' names)."""
    return {f.name: values[f.name] for f in dataclasses.fields(cls) if f.name in values}


def _set(config: object, **checked: Any) -> None:
    """Store the checked, normalised values in a frozen dataclass (once, at construction)."""
    for name, value in checked.items():
        object.__setattr__(config, name, value)


def _names(field: str, names: Iterable[str] | None) -> tuple[str, ...]:
    """Topic names as a tuple (an unset array is empty); ValueError for a non-name."""
    out = tuple(names or ())
    if not all(isinstance(n, str) and n for n in out):
        raise ValueError(f'{field} must be topic names, got {list(out)!r}')
    return out


def _number(field: str, value: Any, minimum: float, *, above: bool = False,
            integer: bool = False) -> Any:
    """``value`` as a float (an int with ``integer``), ValueError naming ``field`` when it
    is not a finite number at least ``minimum`` (greater than it with ``above``)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or \
            (integer and not float(value).is_integer()) or not math.isfinite(value):
        kind = 'a whole number' if integer else 'a finite number'
        raise ValueError(f'{field} must be {kind}, got {value!r}')
    if value < minimum or (above and value == minimum):
        raise ValueError(f'{field} must be {">" if above else ">="} {minimum:g}, got {value!r}')
    return int(value) if integer else float(value)
