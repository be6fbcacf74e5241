"""Messages decoded from the schemas a bag carries, and flattened to dotted fields.

No ROS import and no installed message package: an MCAP bag stores, per type, its
definition (``ros2msg``: the .msg text followed by each dependency after a line of 80
``=`` and ``MSG: pkg/Type``; ``ros2idl``: the same with ``IDL: pkg/msg/Type`` and IDL
text), so any robot's recording can be read where its packages are not installed.
rosbags' type system parses the definitions and deserialises the CDR bytes.

Flattened names join nested fields and array indices with ``.``:
``linear_acceleration.x``, ``position.0``, ``covariance.8``.
"""
import dataclasses
import functools
from collections.abc import Iterable, Iterator, Mapping
from typing import Any

import numpy as np
from rosbags.typesys import Stores, TypesysError, get_types_from_idl, get_types_from_msg
from rosbags.interfaces import Nodetype
from rosbags.typesys import get_typestore
from rosbags.typesys.store import Typestore

from cm_base.arrays import FloatArray, IntArray
from recording.errors import BagError
from recording.typesupport import SEPARATOR


# CDR alignment padding after the last field (8-byte types align to 8)
MAX_TRAILING_BYTES = 7


class SchemaError(BagError):
    """A bag's schema cannot be parsed or does not decode its messages (one line)."""


class FieldError(BagError):
    """A field path that a message does not have, or that is not a number (one line)."""


def _idl_sections(text: str) -> list[str]:
    """The IDL texts of a ``ros2idl`` schema, one per ``IDL: name`` section (a plain
    IDL text without sections is one)."""
    rule = SEPARATOR + '\n'
    if not text.startswith(rule + 'IDL: '):
        return [text]
    return [part.split('\n', 1)[1] if '\n' in part else ''
            for part in text.split(rule) if part.startswith('IDL: ')]


class SchemaDecoder:
    """Deserialises CDR messages with the definitions a bag carries.

    Parameters
    ----------
    schemas : mapping
        ``{type name: (schema encoding, schema text)}``, e.g. ``BagReader.schemas()``.

    Each type gets its own type store, built on first use: two schemas may define a
    shared dependency (``std_msgs/msg/Header``) differently, one store would refuse it.
    """

    def __init__(self, schemas: Mapping[str, tuple[str, str]]) -> None:
        self._schemas = dict(schemas)
        self._stores: dict[str, tuple[Typestore, str]] = {}

    def _store(self, type_name: str) -> tuple[Typestore, str]:
        """(type store, the name of ``type_name`` in it), built on first use."""
        known = self._stores.get(type_name)
        if known is not None:
            return known
        if type_name not in self._schemas:
            raise SchemaError(f'the bag carries no schema for {type_name}')
        encoding, text = self._schemas[type_name]
        name = type_name
        try:
            if encoding == 'ros2msg' and _is_service_event(type_name, text):
                name, types = _service_event_types(type_name, text)
            elif encoding == 'ros2msg':
                types = get_types_from_msg(text, type_name)
            elif encoding == 'ros2idl':
                types = {}
                for section in _idl_sections(text):
                    types.update(get_types_from_idl(section))
            else:
                raise SchemaError(f'schema of {type_name} has encoding {encoding!r}, '
                                  f'not ros2msg or ros2idl')
            store = get_typestore(Stores.EMPTY)
            store.register(_with_standard_types(types))
        except (TypesysError, ValueError, KeyError, IndexError) as exc:
            raise SchemaError(f'the schema of {type_name} in the bag cannot be parsed '
                              f'({type(exc).__name__}: {_one_line(exc)})') from None
        if name not in store.types:
            raise SchemaError(f'the schema named {type_name} does not define that type')
        self._stores[type_name] = store, name
        return store, name

    def decode(self, type_name: str, data: bytes) -> object:
        """The message (a rosbags dataclass) of ``type_name`` serialised as CDR ``data``."""
        store, name = self._store(type_name)
        raw = memoryview(data)
        if len(raw) < 4 or bytes(raw[:2]) not in (b'\x00\x00', b'\x00\x01'):
            raise SchemaError(f'a {type_name} message is not CDR (encapsulation '
                              f'{bytes(raw[:2]).hex() or "missing"})')
        msgdef = store.get_msgdef(name)
        read = msgdef.deserialize_cdr_le if raw[1] else msgdef.deserialize_cdr_be
        try:
            msg, end = read(raw[4:], 0, msgdef.cls, store)
        except Exception as exc:   # noqa: BLE001 - generated code raises anything on bad bytes
            raise SchemaError(f'a {type_name} message does not decode with the bag\'s schema '
                              f'({type(exc).__name__}: {_one_line(exc)})') from None
        # rosbags' own check allows 3 bytes after the end; Fast-CDR leaves up to 7 of
        # alignment (after an empty trailing float64[]), which ROS reads without complaint
        if len(raw) - 4 - end > MAX_TRAILING_BYTES:
            raise SchemaError(f'a {type_name} message is {len(raw) - 4 - end} bytes longer '
                              f'than its schema says: not this type')
        return msg


def _is_service_event(type_name: str, text: str) -> bool:
    """rosbag2 records a service's events (``pkg/srv/Name_Event``) with the .srv text as
    their schema: request fields, ``---``, response fields."""
    parts = type_name.split('/')
    return (len(parts) == 3 and parts[1] == 'srv' and parts[2].endswith('_Event')
            and any(line.strip() == '---' for line in text.splitlines()))


def _service_event_types(type_name: str, text: str) -> tuple[str, dict[str, Any]]:
    """(name in the store, types) of a service event from its .srv text: the event is
    ``ServiceEventInfo info``, ``Request[<=1] request``, ``Response[<=1] response``
    (rosidl's service introspection). Named under ``pkg/msg/``: rosbags' .msg parser
    does not keep ``srv`` namespaces apart; names do not change the CDR layout."""
    pkg, _, name = type_name.split('/')
    base = name[:-len('_Event')]
    lines = text.splitlines()
    cut = next(i for i, line in enumerate(lines) if line.strip() == '---')
    request, response = f'{pkg}/msg/{base}_Request', f'{pkg}/msg/{base}_Response'
    types = {}
    types.update(get_types_from_msg('\n'.join(lines[:cut]) + '\n', request))
    types.update(get_types_from_msg('\n'.join(lines[cut + 1:]) + '\n', response))
    event = f'{pkg}/msg/{name}'
    types.update(get_types_from_msg(f'service_msgs/msg/ServiceEventInfo info\n'
                                    f'{request}[<=1] request\n{response}[<=1] response\n',
                                    event))
    return event, types


def _referenced(node: tuple[Any, Any]) -> list[str]:
    """Type names a rosbags field definition refers to."""
    kind, detail = node
    if kind == Nodetype.NAME:
        return [detail]
    if kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
        return _referenced(detail[0])
    return []


def _with_standard_types(types: dict[str, Any]) -> dict[str, Any]:
    """``types`` completed by the standard ROS 2 Jazzy types they refer to but the bag
    does not define (a service event's ServiceEventInfo: rosbag2 stores only the .srv)."""
    out, todo, jazzy = dict(types), list(types), None
    while todo:
        for _, field in out[todo.pop()][1]:
            for ref in _referenced(field):
                if ref in out:
                    continue
                jazzy = jazzy or get_typestore(Stores.ROS2_JAZZY)
                if ref not in jazzy.fielddefs:
                    raise SchemaError(f'type {ref} is neither in the bag nor a standard '
                                      f'ROS 2 type')
                out[ref] = jazzy.fielddefs[ref]
                todo.append(ref)
    return out


def _one_line(exc: BaseException) -> str:
    return ' '.join(str(exc).split())[:200]


def _is_message(value: object) -> bool:
    return hasattr(type(value), '__dataclass_fields__') and not isinstance(value, type)


def _field_names(msg: object) -> tuple[str, ...]:
    """The data fields of a decoded message, in definition order: rosbags also makes
    its constants and ``__msgtype__`` dataclass fields, annotated ``ClassVar``."""
    return _class_fields(type(msg))  # type: ignore[arg-type]  # classes hash; mypy's Hashable misses it


@functools.lru_cache(maxsize=None)
def _class_fields(cls: type) -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(cls)
                 if not str(f.type).startswith('ClassVar'))


def flatten(msg: Any, prefix: str = '') -> list[tuple[str, Any]]:
    """A decoded message as an ordered list of ``(name, scalar)``: nested fields and
    array elements joined with ``.`` (``linear_acceleration.x``, ``position.0``).
    Numbers come out as Python int/float/bool, strings as str."""
    out: list[tuple[str, Any]] = []
    if _is_message(msg):
        for name in _field_names(msg):
            out.extend(flatten(getattr(msg, name), f'{prefix}.{name}' if prefix else name))
    elif isinstance(msg, np.ndarray) and msg.dtype.kind in 'biuf':
        # a primitive array: numbers as Python scalars, without recursing per element
        stem = f'{prefix}.' if prefix else ''
        out.extend((f'{stem}{i}', v) for i, v in enumerate(msg.tolist()))
    elif isinstance(msg, (list, tuple, np.ndarray, bytes, bytearray)):
        for i, item in enumerate(msg):
            out.extend(flatten(item, f'{prefix}.{i}' if prefix else str(i)))
    elif isinstance(msg, np.generic):
        out.append((prefix, msg.item()))
    else:
        out.append((prefix, msg))
    return out


def field_value(msg: Any, path: str) -> Any:
    """The value at a dotted ``path`` of a decoded message (``position.0``); FieldError
    when there is none."""
    value = msg
    for part in path.split('.'):
        if _is_message(value):
            if part not in _field_names(value):
                raise FieldError(f'no field {path!r} (the message has {_names_text(msg)})')
            value = getattr(value, part)
        elif isinstance(value, (list, tuple, np.ndarray, bytes, bytearray)) and part.isdigit():
            if int(part) >= len(value):
                raise FieldError(f'{path!r}: index {part} beyond the {len(value)} elements')
            value = value[int(part)]
        else:
            raise FieldError(f'no field {path!r} (the message has {_names_text(msg)})')
    return value.item() if isinstance(value, np.generic) else value


def _names_text(msg: Any, limit: int = 12) -> str:
    names = [name for name, _ in flatten(msg)]
    return ', '.join(names[:limit]) + (f', ... ({len(names)} fields)' if len(names) > limit
                                       else '')


def stamp_ns(msg: Any) -> int | None:
    """``header.stamp`` of a decoded message in ns since the epoch, or None when it has no
    header stamp (the sensor's time, where there is one, rather than the arrival time)."""
    stamp = getattr(getattr(msg, 'header', None), 'stamp', None)
    if stamp is None or not hasattr(stamp, 'sec') or not hasattr(stamp, 'nanosec'):
        return None
    return int(stamp.sec) * 10 ** 9 + int(stamp.nanosec)


def numeric_fields(messages: Iterable[Any], fields: list[str]) -> FloatArray:
    """(n, len(fields)) float64 of the ``fields`` (dotted paths) of decoded messages;
    FieldError for a field that is absent or not a number."""
    rows: list[list[float]] = []
    for i, msg in enumerate(messages):
        row: list[float] = []
        for path in fields:
            value = field_value(msg, path)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise FieldError(f'field {path!r} of message {i} is '
                                 f'{type(value).__name__}, not a number')
            row.append(float(value))   # NaN/inf kept: analyze reports them as gaps
        rows.append(row)
    return np.array(rows, dtype=np.float64).reshape(len(rows), len(fields))


def topic_fields(reader: Any, topic: str,
                 fields: list[str]) -> tuple[IntArray, FloatArray, str]:
    """``(times_ns (n,) int64, values (n, len(fields)) float64, clock)`` of one topic of
    an open BagReader, one row per message, decoded from the bag's schemas.

    The time is each message's ``header.stamp`` (the sensor's clock) when the type has
    one and the first message's is set, else the log (arrival) time; ``clock`` says
    which (``'header.stamp'`` or ``'log_time'``). BagError when the topic is absent or
    empty, FieldError for a field that is absent or not a number.
    """
    topics = {t.name: t for t in reader.topics()}
    if topic not in topics:
        raise BagError(f'topic {topic} is not in {reader.path} '
                       f'(topics: {", ".join(sorted(topics)) or "none"})')
    decoder = SchemaDecoder(reader.schemas())
    times: list[int | None] = []
    clock: list[str] = []

    def decoded() -> Iterator[Any]:   # one message at a time: only the chosen fields are kept
        for m in reader.messages([topic]):
            msg = decoder.decode(m.type, m.data)
            if not clock:
                clock.append('header.stamp' if stamp_ns(msg) else 'log_time')
            times.append(stamp_ns(msg) if clock[0] == 'header.stamp' else m.log_time_ns)
            yield msg
    values = numeric_fields(decoded(), fields)
    if not times:
        raise BagError(f'topic {topic} of {reader.path} has no messages')
    return np.array(times, dtype=np.int64), values, clock[0]
