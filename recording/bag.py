"""rosbag2-compatible MCAP bags: writer and reader (no node; ARCHITECTURE §8).

The ``mcap`` library does all MCAP framing (chunks, message indexes, summary
and statistics); rclpy's own serializer does CDR. What this module adds is
what rosbag2's MCAP storage plugin puts around them:

- profile ``ros2``; one schema per type, named ``pkg/msg/Type``, encoding
  ``ros2msg``, text from :func:`recording.typesupport.message_definition`;
- one channel per topic, message encoding ``cdr``, metadata
  ``offered_qos_profiles`` (YAML, :mod:`recording.qos`) and ``topic_type_hash``
  (RIHS01);
- log_time = receive time, publish_time = send time (ns since the epoch);
- a ``rosbag2`` metadata record holding the bag's metadata YAML, and, for a
  split recording, a bag folder with ``metadata.yaml`` and ``<name>_<i>.mcap``
  files, the layout ``ros2 bag record`` produces.

Reading accepts a single ``.mcap`` file or a bag folder, and any valid MCAP
layout (chunked or not, with or without chunk/message indexes, statistics,
repeated schemas/channels, summary offsets, record padding). The summary is
used only when it describes the whole file; otherwise, and when a file's
writer was killed (no footer), every record is read in one linear scan, and
:class:`Recovery` says how much of an unfinished file was usable. Channels
that are not ROS 2 (message encoding other than ``cdr``, schema encoding
other than ``ros2msg``/``ros2idl``) are refused with
:class:`UnsupportedEncodingError`; an empty or non-MCAP file raises
:class:`NotABagError`; each with a one-line message. No record is read, and no chunk
decompressed, beyond the per-chunk cap (:func:`max_chunk_bytes`), whatever sizes the
file claims: :class:`ChunkTooLargeError` names the chunk's offset and the cap.

:func:`recover` writes a finished, indexed copy of an unfinished file (or of
every unfinished file of a bag folder), which other readers can open.
"""
import heapq
import io
import math
import os
import shutil
import struct
import threading
import time
from dataclasses import dataclass, field
from dataclasses import replace as dataclass_replace
from typing import Optional

import lz4.frame
import yaml
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError, RecordLengthLimitExceeded
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from cm_base.paths import check_output, path_problem
from recording import typesupport
from recording.qos import profiles_to_yaml

MAGIC = b'\x89MCAP0\r\n'
ROS_DISTRO = 'jazzy'
LIBRARY = 'condition_monitoring_sim.recording'
# What can go wrong while decoding damaged MCAP bytes with the mcap library.
_DECODE_ERRORS = (McapError, EOFError, struct.error, ValueError, KeyError, IndexError,
                  MemoryError, OverflowError, UnicodeDecodeError, OSError,
                  zstandard.ZstdError, RuntimeError)   # RuntimeError: lz4's


class BagError(Exception):
    """A bag cannot be read or written; ``str()`` is one line for the user."""


class NotABagError(BagError):
    """The path is missing, empty, or not an MCAP file / rosbag2 folder."""


class ChunkTooLargeError(BagError):
    """A chunk (or any record) is larger than the per-chunk cap, stored or expanded."""


class UnsupportedEncodingError(BagError):
    """A channel is not ROS 2 data: message encoding not ``cdr``, or its schema is
    missing or not ``ros2msg``/``ros2idl`` (rosbag2 has no converter for it either)."""


MESSAGE_ENCODINGS = ('cdr',)
SCHEMA_ENCODINGS = ('ros2msg', 'ros2idl')

# The per-chunk cap: no record is read, and no chunk decompressed, beyond it, whatever
# size the file claims (writers here make ~1 MiB chunks, rosbag2 ~0.75 MiB). Reading
# holds at most a chunk stored, expanded, and the messages waiting for their turn in
# log time (the cap again, see _ordered), so the default keeps every bag command under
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


def _cap_text(limit):
    return (f'the per-chunk cap of {limit / (1 << 20):g} MiB (if the file is trusted, raise it '
            f'with --max-chunk-mb or {MAX_CHUNK_ENV})')


@dataclass
class TopicInfo:
    name: str
    type: str
    count: int = 0
    serialization_format: str = 'cdr'
    offered_qos_profiles: str = ''
    type_hash: str = ''


@dataclass
class Recovery:
    """How much of an unfinished file (writer killed, no summary) was readable."""
    path: str
    file_bytes: int
    valid_bytes: int
    chunks: int
    messages: int
    reason: str
    salvaged: int = 0   # of ``messages``: read from the complete start of a cut-off chunk
    damaged_chunks: int = 0   # complete chunks whose content is unreadable (skipped)

    @property
    def lost_bytes(self):
        return self.file_bytes - self.valid_bytes

    def __str__(self):
        head = (f'{self.path} is unfinished ({self.reason}): recovered {self.messages} messages '
                f'in {self.chunks} complete chunks' + (
                    f' ({self.salvaged} of them from the start of a cut-off chunk)'
                    if self.salvaged else '') + (
                    f', {self.damaged_chunks} damaged chunks skipped' if self.damaged_chunks
                    else '') + ', ')
        if not self.lost_bytes:
            return head + (f'all {self.file_bytes} bytes readable (only what the writer had not '
                           f'flushed is missing)')
        # rounded down: a few bytes lost must not print as 100.0 %
        pct = math.floor(1000.0 * self.valid_bytes / self.file_bytes) / 10 if self.file_bytes \
            else 0.0
        return head + (f'{self.valid_bytes} of {self.file_bytes} bytes ({pct:.1f} %); the last '
                       f'{self.lost_bytes} bytes (an incomplete record) are lost')


@dataclass
class BagInfo:
    path: str
    files: list
    size_bytes: int
    message_count: int
    start_ns: int
    end_ns: int
    topics: list
    compression: str = ''
    recoveries: list = field(default_factory=list)

    @property
    def duration_s(self):
        return max(0, self.end_ns - self.start_ns) / 1e9 if self.message_count else 0.0


@dataclass
class BagMessage:
    """One recorded message, still serialised (``data``: CDR bytes)."""
    topic: str
    type: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes
    sequence: int = 0

    def decode(self):
        from rclpy.serialization import deserialize_message
        return deserialize_message(self.data, typesupport.message_class(self.type))


# ----------------------------------------------------------------------------- writing

def _compression(name):
    try:
        return {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
                'none': CompressionType.NONE, '': CompressionType.NONE}[name]
    except KeyError:
        raise BagError(f'unknown compression {name!r} (zstd, lz4, none)') from None


class BagWriter:
    """Writes one rosbag2-compatible MCAP file.

    ``add_topic`` once per topic (any type installed in the environment), then
    ``write`` serialised CDR bytes or ``write_message`` a message object.
    ``flush()`` closes the open chunk and hands everything to the OS, so a
    killed process loses only what arrived after the last flush. ``close()``
    writes the summary (schemas, channels, statistics, chunk indexes) and the
    footer. Thread-safe.
    """

    def __init__(self, path, chunk_size=1024 * 1024, compression='zstd'):
        self.path = str(path)
        codec = _compression(compression)   # a bad name is refused before a file exists
        parent = os.path.dirname(os.path.abspath(self.path))
        try:
            os.makedirs(parent, exist_ok=True)
            self._file = open(self.path, 'wb')
        except OSError as exc:
            raise BagError(f'cannot write {self.path}: {exc.strerror or exc}') from None
        self._mcap = McapWriter(self._file, chunk_size=chunk_size, compression=codec)
        self._mcap.start(profile='ros2', library=LIBRARY)
        self.compression = compression
        self._lock = threading.Lock()
        self._schemas = {}   # type -> schema id
        self._channels = {}  # topic -> (channel id, TopicInfo)
        self.message_count = 0
        self.data_bytes = 0
        self.start_ns = None
        self.end_ns = None
        self.closed = False

    @property
    def topics(self):
        return [info for _, info in self._channels.values()]

    def add_topic(self, topic, type_name, offered_qos=()):
        """Register ``topic`` of ``type_name``; ``offered_qos`` = publishers' QoSProfiles
        (or an already-serialised YAML string). Returns the channel id."""
        type_name = typesupport.full_type_name(type_name)
        with self._lock:
            if topic in self._channels:
                return self._channels[topic][0]
            if type_name not in self._schemas:
                text = typesupport.message_definition(type_name)  # raises UnknownTypeError
                self._schemas[type_name] = self._mcap.register_schema(
                    type_name, 'ros2msg', text.encode('utf-8'))
            qos_yaml = offered_qos if isinstance(offered_qos, str) else \
                profiles_to_yaml(list(offered_qos))
            info = TopicInfo(topic, type_name, 0, 'cdr', qos_yaml,
                             typesupport.type_hash(type_name))
            cid = self._mcap.register_channel(
                topic, 'cdr', self._schemas[type_name],
                {'offered_qos_profiles': qos_yaml, 'topic_type_hash': info.type_hash})
            self._channels[topic] = (cid, info)
            return cid

    def add_recorded_topic(self, schema, channel):
        """Register a topic exactly as another file recorded it (mcap ``Schema`` and
        ``Channel`` records: schema text, QoS and hash metadata kept verbatim), for
        copies such as :func:`recover`. Returns the channel id."""
        with self._lock:
            if channel.topic in self._channels:
                return self._channels[channel.topic][0]
            if schema.name not in self._schemas:
                self._schemas[schema.name] = self._mcap.register_schema(
                    schema.name, schema.encoding, bytes(schema.data))
            meta = dict(channel.metadata)
            info = TopicInfo(channel.topic, schema.name, 0, channel.message_encoding,
                             meta.get('offered_qos_profiles', ''), meta.get('topic_type_hash', ''))
            cid = self._mcap.register_channel(channel.topic, channel.message_encoding,
                                              self._schemas[schema.name], meta)
            self._channels[channel.topic] = (cid, info)
            return cid

    def write(self, topic, data, log_time_ns, publish_time_ns=None, sequence=0):
        """Append one serialised message (bytes) on a registered topic."""
        log_time_ns = int(log_time_ns)
        publish_time_ns = log_time_ns if publish_time_ns is None else int(publish_time_ns)
        with self._lock:
            if self.closed:
                raise BagError(f'{self.path} is already closed')
            cid, info = self._channels[topic]
            self._mcap.add_message(cid, log_time_ns, data, publish_time_ns, sequence)
            info.count += 1
            self.message_count += 1
            self.data_bytes += len(data)
            if self.start_ns is None or log_time_ns < self.start_ns:
                self.start_ns = log_time_ns
            if self.end_ns is None or log_time_ns > self.end_ns:
                self.end_ns = log_time_ns

    def write_message(self, topic, msg, log_time_ns=None, publish_time_ns=None, offered_qos=()):
        """Serialise ``msg`` with rclpy and append it (registers the topic if new)."""
        from rclpy.serialization import serialize_message
        if topic not in self._channels:
            self.add_topic(topic, typesupport.type_name_of(msg), offered_qos)
        t = time.time_ns() if log_time_ns is None else log_time_ns
        self.write(topic, serialize_message(msg), t, publish_time_ns)

    def add_metadata(self, name, data):
        """A Metadata record (name, str -> str dict), e.g. copied from another file."""
        with self._lock:
            self._mcap.add_metadata(name, dict(data))

    def flush(self):
        """Close the open chunk (with its message index) and flush it to the OS."""
        with self._lock:
            if not self.closed:
                self._mcap.flush()

    def close(self):
        """Finish the file: rosbag2 metadata record, summary, footer. Idempotent."""
        with self._lock:
            if self.closed:
                return
            self.closed = True
            self._mcap.add_metadata('rosbag2', {'serialized_metadata': yaml.safe_dump(
                bag_metadata([self._file_entry()], self.topics, self.compression)
                ['rosbag2_bagfile_information'], sort_keys=False)})
            self._mcap.finish()
            self._file.close()

    def _file_entry(self):
        return {'path': os.path.basename(self.path), 'starting_time':
                {'nanoseconds_since_epoch': self.start_ns or 0},
                'duration': {'nanoseconds': (self.end_ns or 0) - (self.start_ns or 0)},
                'message_count': self.message_count}


def bag_metadata(files, topics, compression=''):
    """rosbag2's ``metadata.yaml`` content (version 9, as Jazzy writes it) for
    ``files`` (entries from :meth:`BagWriter._file_entry`) and merged topic counts."""
    starts = [f['starting_time']['nanoseconds_since_epoch'] for f in files if f['message_count']]
    ends = [f['starting_time']['nanoseconds_since_epoch'] + f['duration']['nanoseconds']
            for f in files if f['message_count']]
    start = min(starts) if starts else 0
    return {'rosbag2_bagfile_information': {
        'version': 9,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': (max(ends) - start) if ends else 0},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': sum(f['message_count'] for f in files),
        'topics_with_message_count': [
            {'topic_metadata': {
                'name': t.name, 'type': t.type, 'serialization_format': t.serialization_format,
                'offered_qos_profiles': yaml.safe_load(t.offered_qos_profiles) or [],
                'type_description_hash': t.type_hash},
             'message_count': t.count} for t in topics],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [f['path'] for f in files],
        'files': files,
        'custom_data': None,
        'ros_distro': ROS_DISTRO,
    }}


class SplitBagWriter:
    """A recording that may be split by size or duration.

    Without splitting: one ``.mcap`` file at ``path``. With splitting: a bag
    folder ``path`` minus ``.mcap`` holding ``<name>_0.mcap``, ``<name>_1.mcap``
    ... and ``metadata.yaml`` (rewritten at each split, so a crash leaves a
    readable folder), as ``ros2 bag record --max-bag-size/--max-bag-duration`` does.
    """

    def __init__(self, path, split_size_bytes=0, split_duration_ns=0, **writer_kw):
        self.split = bool(split_size_bytes or split_duration_ns)
        self.split_size_bytes = int(split_size_bytes)
        self.split_duration_ns = int(split_duration_ns)
        self._kw = writer_kw
        self._topics = {}  # topic -> (type, qos yaml)
        self._done_files = []
        self._done_counts = {}
        self._lock = threading.RLock()
        base = str(path)
        if self.split:
            self.folder = base[:-5] if base.endswith('.mcap') else base
            self.name = os.path.basename(os.path.normpath(self.folder))
            self.path = self.folder
        else:
            self.folder = None
            self.path = base if base.endswith('.mcap') else base + '.mcap'
        self._refuse_existing()
        self._open_next()

    def _refuse_existing(self):
        """Opening for writing truncates: never do that to a recording (finished or
        killed) or to any other file at the path; a split bag's folder may exist but hold
        no .mcap file or metadata.yaml (its files would be rewritten one by one)."""
        if self.split:
            names = sorted(os.listdir(self.folder)) if os.path.isdir(self.folder) else []
            targets = [os.path.join(self.folder, n) for n in names if n.endswith('.mcap')]
            targets += [os.path.join(self.folder, n) for n in names if n == 'metadata.yaml']
            if os.path.lexists(self.folder) and not os.path.isdir(self.folder):
                targets = [self.folder]
        else:
            targets = [self.path] if os.path.lexists(self.path) else []
        for p in targets:
            if _is_unfinished(p):
                raise BagError(f'{p} is an unfinished recording (its writer was killed): not '
                               f'overwritten; `cm_sim bag recover {p}` makes a finished copy, '
                               f'or remove it')
        if targets:
            what = 'a finished recording' if _is_mcap(targets[0]) else 'an existing file'
            raise BagError(f'{targets[0]} is {what}: not overwritten; give another output '
                           'or remove it')

    def _open_next(self):
        if self.split:
            index = len(self._done_files)
            file_path = os.path.join(self.folder, f'{self.name}_{index}.mcap')
        else:
            file_path = self.path
        self.current = BagWriter(file_path, **self._kw)
        for topic, (type_name, qos_yaml) in self._topics.items():
            self.current.add_topic(topic, type_name, qos_yaml)
        if self.split:
            self._write_metadata()

    def add_topic(self, topic, type_name, offered_qos=()):
        with self._lock:
            cid = self.current.add_topic(topic, type_name, offered_qos)
            info = self.current._channels[topic][1]
            self._topics[topic] = (info.type, info.offered_qos_profiles)
            return cid

    def write(self, topic, data, log_time_ns, publish_time_ns=None):
        with self._lock:
            w = self.current
            full = self.split_size_bytes and w.data_bytes >= self.split_size_bytes
            long = self.split_duration_ns and log_time_ns - (w.start_ns or log_time_ns) >= \
                self.split_duration_ns
            if self.split and w.message_count and (full or long):
                self._rotate()
            self.current.write(topic, data, log_time_ns, publish_time_ns)

    def _rotate(self):
        w = self.current
        w.close()
        self._done_files.append(w._file_entry())
        for t in w.topics:
            self._done_counts[t.name] = self._done_counts.get(t.name, 0) + t.count
        self._open_next()

    @property
    def message_count(self):
        return sum(e['message_count'] for e in self._done_files) + self.current.message_count

    def topic_counts(self):
        counts = dict(self._done_counts)
        for t in self.current.topics:
            counts[t.name] = counts.get(t.name, 0) + t.count
        return counts

    def flush(self):
        with self._lock:
            self.current.flush()

    def close(self):
        with self._lock:
            if self.current.closed:
                return
            self.current.close()
            if self.split:
                self._write_metadata(final=True)

    def _write_metadata(self, final=False):
        files = list(self._done_files)
        if final:
            files.append(self.current._file_entry())
        counts = self.topic_counts() if final else dict(self._done_counts)
        topics = [TopicInfo(name, type_name, counts.get(name, 0), 'cdr', qos,
                            typesupport.type_hash(type_name))
                  for name, (type_name, qos) in self._topics.items()]
        text = yaml.safe_dump(bag_metadata(files, topics, ''), sort_keys=False)
        tmp = os.path.join(self.folder, 'metadata.yaml.tmp')
        with open(tmp, 'w') as f:
            f.write(text)
        os.replace(tmp, os.path.join(self.folder, 'metadata.yaml'))


# ----------------------------------------------------------------------------- reading

def _check_mcap_file(path):
    """NotABagError unless ``path`` is a non-empty file starting with the MCAP magic."""
    problem = path_problem(path)
    if problem:
        raise NotABagError(problem)
    if os.path.isdir(path):
        raise NotABagError(f'{path} is a directory without .mcap files')
    size = os.path.getsize(path)
    if size == 0:
        raise NotABagError(f'{path} is empty (0 bytes): not an MCAP bag')
    try:
        with open(path, 'rb') as f:
            head = f.read(len(MAGIC))
    except OSError as exc:
        raise NotABagError(f'cannot read {path}: {exc.strerror or exc}') from None
    if head != MAGIC:
        raise NotABagError(f'{path} is not an MCAP file (starts with {head[:8]!r}, '
                           f'expected the MCAP magic)')
    if size < 2 * len(MAGIC) + 8:
        raise NotABagError(f'{path} is an MCAP file cut off inside its header ({size} bytes): '
                           f'nothing to recover')
    return size


_FOOTER_BYTES = 1 + 8 + 20 + len(MAGIC)  # opcode, length, Footer fields, closing magic
_PIECE = 1 << 20   # bytes decompressed per step


def _inflate(compression, data, limit, where):
    """The decompressed bytes of a chunk's records, never more than ``limit``: zstd and
    lz4 are decoded as streams that stop at the cap, so the size a chunk (or its zstd
    frame) claims is never what memory follows. A cut-off stream gives what precedes the
    cut (both codecs decode block by block). ChunkTooLargeError beyond ``limit``."""
    if compression == '':
        out = data
    elif compression == 'zstd':
        stream = zstandard.ZstdDecompressor().stream_reader(io.BytesIO(data),
                                                            read_across_frames=True)
        out = bytearray()
        while len(out) <= limit:
            piece = stream.read(min(_PIECE, limit + 1 - len(out)))
            if not piece:
                break
            out += piece
    elif compression == 'lz4':
        lz4d = lz4.frame.LZ4FrameDecompressor()
        out, feed = bytearray(), data
        while len(out) <= limit and not lz4d.eof:
            piece = lz4d.decompress(feed, max_length=min(_PIECE, limit + 1 - len(out)))
            feed = b''
            if not piece:
                break
            out += piece
    else:
        raise McapError(f'unsupported chunk compression {compression!r}')
    if len(out) > limit:
        raise ChunkTooLargeError(f'{where} expands to more than {_cap_text(limit)}')
    return bytes(out)   # BytesIO shares bytes but copies a bytearray: one copy held, not two


def _chunk_records(chunk, limit, where, validate_crc=False):
    """Schema, Channel and Message records of a complete Chunk, decompressed within
    ``limit``; a decode error (McapError, ...) when its content is damaged."""
    raw = _inflate(chunk.compression, chunk.data, limit, where)
    if chunk.compression and len(raw) != chunk.uncompressed_size:
        raise McapError(f'{where} decompresses to {len(raw)} bytes, its header says '
                        f'{chunk.uncompressed_size}')
    # the mcap library's parser (and CRC check) on the bytes already expanded here
    return breakup_chunk(dataclass_replace(chunk, compression='', data=raw), validate_crc)


def _too_large(f, offset, size, limit, where):
    """ChunkTooLargeError for the record at ``offset`` when the mcap reader refused its
    length (RecordLengthLimitExceeded) and the file really holds it; None when its
    length reaches past the end of the file (a cut-off or damaged record)."""
    f.seek(offset)
    head = f.read(9)
    if len(head) < 9:
        return None
    opcode, length = struct.unpack('<BQ', head)
    if offset + 9 + length > size:
        return None
    return ChunkTooLargeError(f'{where}: the record at byte {offset} (opcode {opcode:#04x}) is '
                              f'{length} bytes, over {_cap_text(limit)}')


def _salvage_chunk(f, offset, limit, where):
    """Schema, Channel and Message records that are complete at the start of the cut-off
    Chunk record at ``offset`` (writer killed while writing it); [] if there is none.
    At most ``limit`` bytes are read and expanded (ChunkTooLargeError beyond)."""
    f.seek(offset)
    data = f.read(limit)
    head = struct.Struct('<BQQQQI')   # opcode, length, start, end, uncompressed size, crc
    if len(data) < head.size + 4 or data[0] != Opcode.CHUNK:
        return []
    pos = head.size
    (name_len,) = struct.unpack_from('<I', data, pos)
    compression = data[pos + 4:pos + 4 + name_len].decode('utf-8', 'replace')
    pos += 4 + name_len + 8   # records length: the cut made it a lie
    if compression not in ('zstd', 'lz4', ''):
        return []
    try:
        raw = _inflate(compression, data[pos:], limit, f'{where}: the cut-off chunk at byte '
                                                       f'{offset}')
    except (zstandard.ZstdError, RuntimeError, ValueError, MemoryError):
        return []   # a damaged stream: nothing to salvage
    out, at = [], 0
    readers = {Opcode.SCHEMA: Schema.read, Opcode.CHANNEL: Channel.read}
    while at + 9 <= len(raw):
        opcode, length = struct.unpack_from('<BQ', raw, at)
        if at + 9 + length > len(raw):
            break
        body = ReadDataStream(io.BytesIO(raw[at + 9:at + 9 + length]))
        try:
            if opcode == Opcode.MESSAGE:
                out.append(Message.read(body, length))
            elif opcode in readers:
                out.append(readers[opcode](body))
        except _DECODE_ERRORS:
            break
        at += 9 + length
    return out


class _IndexUnusable(Exception):
    """A summary chunk index points at something that is not that chunk."""


class _McapFile:
    """One MCAP file. Its summary is used when it describes the whole file
    (statistics, every channel and schema, one chunk index per chunk); anything
    less, or no footer (writer killed), and the file is read in one linear scan."""

    def __init__(self, path, max_chunk_mb=None):
        self.path = path
        self.limit = max_chunk_bytes(max_chunk_mb)
        self.size = _check_mcap_file(path)
        self.recovery = None
        self.compression = ''
        self.metadata = []   # Metadata records (name, dict), from a scan only
        self._f = open(path, 'rb')
        try:
            self._open()
        except BaseException:
            self._f.close()
            raise

    def _open(self):
        # per chunk: (file offset, start log time, channel ids or None, records or None);
        # records are kept only for the salvaged part of an incomplete last chunk
        self._groups = []
        self.finished = self._read_footer()
        summary = None
        if self.finished:
            try:
                self._f.seek(0)
                summary = SeekingReader(self._f).get_summary()
            except _DECODE_ERRORS:
                summary = None
        self.indexed = summary is not None and self._summary_is_whole(summary)
        if self.indexed:
            self._from_summary(summary)
        elif self.finished:
            self._scan(None)   # a valid file whose summary is partial or absent
        else:
            self._scan('no footer: the writer did not finish')
        self._check_encodings()

    def close(self):
        self._f.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _read_footer(self):
        if self.size < len(MAGIC) + _FOOTER_BYTES:
            return False
        self._f.seek(-_FOOTER_BYTES, io.SEEK_END)
        tail = self._f.read(_FOOTER_BYTES)
        opcode, length = struct.unpack_from('<BQ', tail)
        return tail[-len(MAGIC):] == MAGIC and opcode == Opcode.FOOTER and length == 20

    def _summary_is_whole(self, s):
        """True when the summary alone gives info() and an indexed read of every message."""
        st = s.statistics
        if st is None or len(s.channels) < st.channel_count or len(s.schemas) < st.schema_count:
            return False
        if any(cid not in s.channels for cid, n in st.channel_message_counts.items() if n):
            return False
        if any(c.schema_id and c.schema_id not in s.schemas for c in s.channels.values()):
            return False
        if st.message_count and (not st.chunk_count or len(s.chunk_indexes) != st.chunk_count):
            return False   # messages outside chunks, or chunks not indexed: scan for them
        for ci in s.chunk_indexes:   # each index must point at its chunk (9 bytes read each)
            self._f.seek(ci.chunk_start_offset)
            head = self._f.read(9)
            if len(head) != 9 or struct.unpack('<BQ', head) != (Opcode.CHUNK, ci.chunk_length - 9):
                return False
        return True

    def _from_summary(self, s):
        st = s.statistics
        self.schemas = dict(s.schemas)
        self.channels = dict(s.channels)
        self.counts = {cid: n for cid, n in st.channel_message_counts.items()}
        self.message_count = st.message_count
        self.start_ns, self.end_ns = st.message_start_time, st.message_end_time
        self.compression = ','.join(sorted({c.compression for c in s.chunk_indexes
                                            if c.compression})) or ''
        self._groups = [(ci.chunk_start_offset, ci.message_start_time,
                         frozenset(ci.message_index_offsets) or None, None)
                        for ci in sorted(s.chunk_indexes, key=lambda c: c.chunk_start_offset)]

    def _scan(self, reason):
        """Read every complete record from the start; remember where each message group
        (a chunk, or a message outside chunks) begins, for ordered reading later.
        ``reason`` is None for a finished file (nothing can be missing)."""
        self.schemas, self.channels, self.counts, self.metadata = {}, {}, {}, []
        self.message_count, self.start_ns, self.end_ns = 0, None, None
        self._groups = []
        valid = len(MAGIC)
        chunks = damaged = 0
        compressions = set()
        tracking = self._f  # buffered: tell() is the reader's true position
        self._f.seek(0)
        error = None
        try:
            reader = StreamReader(tracking, emit_chunks=True, record_size_limit=self.limit)
            start = len(MAGIC)
            for record in reader.records:
                end = tracking.tell()
                if isinstance(record, Chunk):
                    try:   # a chunk whose content is damaged is skipped: the framing holds
                        inner = _chunk_records(record, self.limit,
                                               f'{self.path}: the chunk at byte {start}', True)
                    except _DECODE_ERRORS:
                        inner = []
                        damaged += 1
                    msgs = [r for r in inner if isinstance(r, Message)]
                    self._take_defs(inner)
                    if msgs:
                        self._groups.append((start, min(m.log_time for m in msgs), None, None))
                        self._count(msgs)
                    chunks += 1
                    if record.compression:
                        compressions.add(record.compression)
                elif isinstance(record, Message):
                    self._groups.append((start, record.log_time, None, None))
                    self._count([record])
                elif isinstance(record, Metadata):
                    self.metadata.append((record.name, dict(record.metadata)))
                else:
                    self._take_defs([record])
                valid, start = end, end
        except RecordLengthLimitExceeded as exc:
            error = _too_large(self._f, start, self.size, self.limit, self.path)
            if error is not None:
                raise error from None
            error = exc
        except _DECODE_ERRORS as exc:
            error = exc
        salvaged = 0
        if error is not None:   # the complete messages at the start of a cut-off chunk
            inner = _salvage_chunk(self._f, valid, self.limit, self.path)
            msgs = [r for r in inner if isinstance(r, Message)]
            self._take_defs(inner)
            if msgs:
                self._groups.append((valid, min(m.log_time for m in msgs), None, inner))
                self._count(msgs)
                salvaged = len(msgs)
        self.compression = ','.join(sorted(compressions))
        if self.start_ns is None:
            self.start_ns = self.end_ns = 0
        if reason is None and error is None and not damaged:
            return  # finished, merely not indexed: nothing lost
        if reason is None:
            reason = 'damaged' + (f' ({type(error).__name__})' if error is not None else '')
        if error is not None and valid < self.size:
            reason += f', cut off at byte {valid}'
        self.recovery = Recovery(self.path, self.size, valid, chunks - damaged,
                                 self.message_count, reason, salvaged, damaged)

    def _take_defs(self, records):
        for r in records:
            if isinstance(r, Schema):
                self.schemas[r.id] = r
            elif isinstance(r, Channel):
                self.channels[r.id] = r

    def _count(self, msgs):
        for m in msgs:
            self.counts[m.channel_id] = self.counts.get(m.channel_id, 0) + 1
            self.start_ns = m.log_time if self.start_ns is None else min(self.start_ns, m.log_time)
            self.end_ns = m.log_time if self.end_ns is None else max(self.end_ns, m.log_time)
        self.message_count += len(msgs)

    def _check_encodings(self):
        """UnsupportedEncodingError for the first channel that is not ROS 2 data."""
        for ch in sorted(self.channels.values(), key=lambda c: c.id):
            where = f'{self.path}: topic {ch.topic}'
            if ch.message_encoding not in MESSAGE_ENCODINGS:
                raise UnsupportedEncodingError(
                    f'{where} has message encoding {ch.message_encoding!r}; only ROS 2 CDR '
                    f'(cdr) messages can be read')
            if not ch.schema_id:
                raise UnsupportedEncodingError(f'{where} has no schema: its type is unknown')
            schema = self.schemas.get(ch.schema_id)
            if schema is None:
                raise BagError(f'{where} refers to schema {ch.schema_id}, which is not in the '
                               f'file: damaged')
            if schema.encoding not in SCHEMA_ENCODINGS:
                raise UnsupportedEncodingError(
                    f'{where} has schema encoding {schema.encoding!r} (type {schema.name!r}); '
                    f'only ROS 2 schemas ({", ".join(SCHEMA_ENCODINGS)}) can be read')

    def topic_type(self, channel):
        schema = self.schemas.get(channel.schema_id)
        return schema.name if schema is not None else ''

    def messages(self, topics=None):
        """(log_time, seq, BagMessage) in log-time order (ties: file order). From the chunk
        index when the summary is whole; if that read fails, a linear scan takes over
        and continues after the messages already given."""
        done = 0
        if self.indexed:
            try:
                for item in self._ordered(topics):
                    yield item
                    done += 1
                return
            except (_IndexUnusable,) + _DECODE_ERRORS:
                # Everything given so far came before the unreadable chunk in log time, so
                # it is also the start of the scan's order (which skips damaged chunks).
                self.indexed = False
                self._scan(None)
        try:
            for i, item in enumerate(self._ordered(topics)):
                if i >= done:
                    yield item
        except (_IndexUnusable,) + _DECODE_ERRORS as exc:
            raise BagError(f'{self.path} is damaged inside ({type(exc).__name__}: {exc})') from None

    def _bag_message(self, channel, m):
        return BagMessage(channel.topic, self.topic_type(channel), m.log_time, m.publish_time,
                          bytes(m.data), m.sequence)

    def _record_at(self, offset):
        self._f.seek(offset)
        try:
            record = next(StreamReader(self._f, skip_magic=True, emit_chunks=True,
                                       record_size_limit=self.limit).records, None)
        except RecordLengthLimitExceeded:
            error = _too_large(self._f, offset, self.size, self.limit, self.path)
            if error is not None:
                raise error from None
            raise
        if isinstance(record, Chunk):
            return _chunk_records(record, self.limit, f'{self.path}: the chunk at byte {offset}')
        if isinstance(record, Message):
            return [record]
        raise _IndexUnusable(f'no chunk or message at byte {offset}')

    def _ordered(self, topics):
        # A group may start before earlier groups end (threads interleave), so a message
        # is released only once no later group can start before it: suffix minimum of the
        # groups' start times. Memory follows the overlap, so it is capped too: messages
        # held waiting for their turn may not exceed the per-chunk cap.
        wanted = None if topics is None else set(topics)
        ids = None if wanted is None else {cid for cid, ch in self.channels.items()
                                           if ch.topic in wanted}
        groups = [g for g in self._groups if ids is None or g[2] is None or g[2] & ids]
        suffix_min = [0] * (len(groups) + 1)
        suffix_min[-1] = float('inf')
        for i in range(len(groups) - 1, -1, -1):
            suffix_min[i] = min(groups[i][1], suffix_min[i + 1])
        heap, seq, held = [], 0, 0
        for i, (offset, _, _, kept) in enumerate(groups):
            for r in (kept if kept is not None else self._record_at(offset)):
                if isinstance(r, Message):
                    channel = self.channels.get(r.channel_id)
                    if channel is None or (ids is not None and r.channel_id not in ids):
                        continue
                    heapq.heappush(heap, (r.log_time, seq, self._bag_message(channel, r)))
                    seq += 1
                    held += len(r.data)
                    if held > self.limit:
                        raise ChunkTooLargeError(
                            f'{self.path}: the chunks up to byte {offset} overlap in log time '
                            f'by more than {_cap_text(self.limit)}: they cannot be put in '
                            f'order within it')
            while heap and heap[0][0] < suffix_min[i + 1]:
                item = heapq.heappop(heap)
                held -= len(item[2].data)
                yield item
        while heap:
            yield heapq.heappop(heap)


class BagReader:
    """Read a bag: one ``.mcap`` file or a rosbag2 bag folder (metadata.yaml and/or
    ``*.mcap``). ``recoveries`` lists files that were unfinished (see :class:`Recovery`).
    ``max_chunk_mb``: the per-chunk cap (MiB; default :func:`max_chunk_bytes`)."""

    def __init__(self, path, max_chunk_mb=None):
        self.path = str(path)
        self._files = _open_all(self._resolve(self.path), max_chunk_mb)

    @property
    def recoveries(self):
        """Recovery per file that was unfinished, or found damaged (also while reading)."""
        return [f.recovery for f in self._files if f.recovery is not None]

    @staticmethod
    def _resolve(path):
        if not os.path.isdir(path):
            return [path]
        meta = os.path.join(path, 'metadata.yaml')
        names = []
        try:
            if os.path.isfile(meta):
                with open(meta) as f:
                    info = yaml.safe_load(f)['rosbag2_bagfile_information']
                names = [os.path.basename(p) for p in info.get('relative_file_paths', [])]
                if info.get('storage_identifier', 'mcap') != 'mcap':
                    raise NotABagError(f'{path} uses storage {info["storage_identifier"]!r}; '
                                       f'only mcap bags are supported')
            listed = os.listdir(path)
        except (yaml.YAMLError, KeyError, TypeError, AttributeError) as exc:
            raise NotABagError(f'{meta} is not a rosbag2 metadata file ({exc})') from None
        except OSError as exc:
            raise NotABagError(f'cannot read {exc.filename or path}: {exc.strerror or exc}') \
                from None
        on_disk = sorted((n for n in listed if n.endswith('.mcap')), key=lambda n: (len(n), n))
        for n in on_disk:  # files written after the last metadata update (crash)
            if n not in names:
                names.append(n)
        names = [n for n in names if os.path.exists(os.path.join(path, n))]
        if not names:
            raise NotABagError(f'{path} is a folder without .mcap files')
        return [os.path.join(path, n) for n in names]

    def close(self):
        for f in self._files:
            f.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def topics(self):
        """TopicInfo per topic (types, counts, QoS, hash), merged over files."""
        return _merge_topics(self._files)

    def schemas(self) -> dict:
        """``{type name: (schema encoding, schema text)}`` the bag carries (the first file
        that defines a type wins), for decoding types not installed here."""
        out = {}
        for f in self._files:
            for s in f.schemas.values():
                if s.name not in out:
                    out[s.name] = (s.encoding, bytes(s.data).decode('utf-8', 'replace'))
        return out

    def info(self):
        with_msgs = [f for f in self._files if f.message_count]
        return BagInfo(
            path=self.path, files=[f.path for f in self._files],
            size_bytes=sum(f.size for f in self._files),
            message_count=sum(f.message_count for f in self._files),
            start_ns=min((f.start_ns for f in with_msgs), default=0),
            end_ns=max((f.end_ns for f in with_msgs), default=0),
            topics=self.topics(),
            compression=','.join(sorted({f.compression for f in self._files if f.compression})),
            recoveries=list(self.recoveries))

    def messages(self, topics=None):
        """Every message (:class:`BagMessage`, still serialised) in log-time order,
        optionally only the given topics."""
        topics = None if topics is None else list(topics)
        if len(self._files) == 1:
            for _, _, m in self._files[0].messages(topics):
                yield m
            return

        def keyed(i, f):
            for t, seq, m in f.messages(topics):
                yield (t, i, seq), m

        streams = [keyed(i, f) for i, f in enumerate(self._files)]
        for _, m in heapq.merge(*streams, key=lambda item: item[0]):
            yield m

    def read(self, topics=None):
        """``(topic, type, log_time_ns, message)`` in log-time order, messages deserialised."""
        for m in self.messages(topics):
            yield m.topic, m.type, m.log_time_ns, m.decode()


def _open_all(paths, max_chunk_mb=None):
    files = []
    try:
        for p in paths:
            files.append(_McapFile(p, max_chunk_mb))
    except BaseException:
        for f in files:
            f.close()
        raise
    return files


# ----------------------------------------------------------------------------- recovery

@dataclass
class RecoveredFile:
    """What :func:`recover` did with one file of a bag."""
    source: str
    output: str          # '' when nothing was written
    action: str          # 'recovered' (copy written), 'copied' (finished file), 'complete'
    messages: int        # messages in the output (or in the source, for 'complete')
    topics: dict         # topic -> message count
    duration_s: float
    recovery: object = None   # the source's Recovery (None: it was finished)
    lost_messages: int = 0    # read from the source but not writable (no channel)

    def __str__(self):
        what = f'{self.messages} messages on {len(self.topics)} topics, {self.duration_s:.3f} s'
        if self.action == 'complete':
            return f'{self.source} is finished and indexed: nothing to recover ({what})'
        if self.action == 'copied':
            return f'{self.source} is finished: copied to {self.output} ({what})'
        text = f'recovered {self.source} -> {self.output}: {what}'
        if self.topics:
            text += ' (' + ', '.join(f'{t} {n}' for t, n in sorted(self.topics.items())) + ')'
        return text

    def lost_text(self):
        """One line: what the source lacked, or None when nothing was written."""
        rec = self.recovery
        if self.action != 'recovered':
            return None
        parts = []
        if rec is not None and rec.lost_bytes:
            parts.append(f'the last {rec.lost_bytes} of {rec.file_bytes} bytes of {self.source} '
                         f'(an incomplete record after byte {rec.valid_bytes}, holding an '
                         f'unknown number of messages)')
        if rec is not None and rec.damaged_chunks:
            parts.append(f'{rec.damaged_chunks} damaged chunks, whose messages cannot be read')
        if self.lost_messages:
            parts.append(f'{self.lost_messages} messages on channels the file never defined')
        if rec is not None and rec.reason.startswith('no footer'):   # the writer was killed
            if not parts:
                return 'lost: nothing that reached the disk (only what the writer had not flushed)'
            parts.append('what the writer had not flushed')
        return 'lost: ' + ('; '.join(parts) if parts else 'nothing (the file was finished)')


def _needs_recovery(f):
    """True for an unfinished, unindexed or damaged file; a finished, indexed one is
    read through once (chunk CRCs checked) to find out."""
    if f.recovery is None and f.indexed:
        f._scan(None)   # sets f.recovery when a chunk is damaged
        f.indexed = f.recovery is None
    return f.recovery is not None or not f.indexed


def _recovered_compression(f):
    return f.compression if f.compression in ('zstd', 'lz4') else (
        'zstd' if f.compression else 'none')


def _write_recovered(f, dst):
    """Write everything readable of the open _McapFile ``f`` to ``dst`` as a finished,
    indexed rosbag2 MCAP; remove ``dst`` again if that fails. Returns RecoveredFile."""
    w = BagWriter(dst, compression=_recovered_compression(f))
    try:
        for ch in sorted(f.channels.values(), key=lambda c: c.id):
            w.add_recorded_topic(f.schemas[ch.schema_id], ch)
        for name, data in f.metadata:
            if name != 'rosbag2':   # close() writes a new one for the copy
                w.add_metadata(name, data)
        for _, _, m in f.messages():
            w.write(m.topic, m.data, m.log_time_ns, m.publish_time_ns, m.sequence)
        w.close()
    except BaseException:
        w._file.close()
        os.remove(dst)
        raise
    topics = {t.name: t.count for t in w.topics}
    span = ((w.end_ns or 0) - (w.start_ns or 0)) / 1e9
    return RecoveredFile(f.path, dst, 'recovered', w.message_count, topics, span, f.recovery,
                         max(0, f.message_count - w.message_count))


def _merge_topics(files):
    """TopicInfo per topic over open _McapFiles, counts summed."""
    out = {}
    for f in files:
        for cid, ch in f.channels.items():
            t = out.get(ch.topic)
            if t is None:
                t = out[ch.topic] = TopicInfo(
                    ch.topic, f.topic_type(ch), 0, ch.message_encoding,
                    ch.metadata.get('offered_qos_profiles', ''),
                    ch.metadata.get('topic_type_hash', ''))
            t.count += f.counts.get(cid, 0)
    return list(out.values())


def _summary_of(f, action, output=''):
    topics = {t.name: t.count for t in _merge_topics([f])}
    span = max(0, f.end_ns - f.start_ns) / 1e9 if f.message_count else 0.0
    return RecoveredFile(f.path, output, action, f.message_count, topics, span)


def _refuse_existing(out):
    if os.path.lexists(out):
        raise BagError(f'{out} already exists: not overwritten (remove it or give -o OUT)')


def recover(path, out=None, max_chunk_mb=None):
    """Write a finished, indexed copy of what is readable of an unfinished bag.

    ``path`` is an ``.mcap`` file (output default ``<name>.recovered.mcap`` beside
    it) or a rosbag2 bag folder (output default ``<folder>.recovered``: every file
    of the bag, the unfinished ones recovered and the finished ones copied, and a
    ``metadata.yaml`` listing them). The input is only read. Returns
    ``(output path or None, [RecoveredFile])``; None when nothing needed recovery.
    An existing output is never overwritten (BagError); an output that is the input
    (or a link to it) raises PathError.
    """
    path = str(path).rstrip(os.sep) or os.sep
    if out is not None:
        check_output(str(out), [path])
    if os.path.isdir(path):
        return _recover_folder(path, out, max_chunk_mb)
    with _McapFile(path, max_chunk_mb) as f:
        if not _needs_recovery(f):
            return None, [_summary_of(f, 'complete')]
        if out is None:
            base = path[:-5] if path.endswith('.mcap') else path
            out = base + '.recovered.mcap'
        out = str(out)
        _refuse_existing(out)
        return out, [_write_recovered(f, out)]


def _link_or_copy(src, dst):
    try:
        os.link(src, dst)   # same bytes, no space used; neither side is ever modified
    except OSError:
        shutil.copyfile(src, dst)


def _recover_folder(folder, out, max_chunk_mb):
    files = _open_all(BagReader._resolve(folder), max_chunk_mb)
    try:
        if not any(_needs_recovery(f) for f in files):
            return None, [_summary_of(f, 'complete') for f in files]
        out = str(out) if out is not None else folder + '.recovered'
        _refuse_existing(out)
        os.makedirs(out)
        try:
            results = []
            for f in files:
                dst = os.path.join(out, os.path.basename(f.path))
                if _needs_recovery(f):
                    results.append(_write_recovered(f, dst))
                else:
                    _link_or_copy(f.path, dst)
                    results.append(_summary_of(f, 'copied', dst))
            written = _open_all([r.output for r in results])   # as any reader sees them
            try:
                entries = [{'path': os.path.basename(g.path),
                            'starting_time': {'nanoseconds_since_epoch':
                                              g.start_ns if g.message_count else 0},
                            'duration': {'nanoseconds':
                                         g.end_ns - g.start_ns if g.message_count else 0},
                            'message_count': g.message_count} for g in written]
                topics = _merge_topics(written)
            finally:
                for g in written:
                    g.close()
            text = yaml.safe_dump(bag_metadata(entries, topics), sort_keys=False)
            with open(os.path.join(out, 'metadata.yaml'), 'w') as fh:
                fh.write(text)
        except BaseException:
            shutil.rmtree(out, ignore_errors=True)
            raise
        return out, results
    finally:
        for f in files:
            f.close()


def unfinished_files(folder, exclude=()):
    """MCAP files directly in ``folder`` or in its bag sub-folders whose writer did not
    finish them (MCAP magic at the start, none at the end), and that have no
    ``.recovered`` copy yet. A cheap check: 16 bytes read per file."""
    out = []
    skip = {os.path.abspath(p) for p in exclude}
    try:
        names = sorted(os.listdir(folder))
    except OSError:
        return out
    for name in names:
        p = os.path.join(folder, name)
        if name.endswith('.recovered') or os.path.abspath(p) in skip:
            continue
        if os.path.isdir(p):
            if os.path.exists(p + '.recovered'):
                continue
            try:
                inner = sorted(n for n in os.listdir(p) if n.endswith('.mcap'))
            except OSError:
                continue
            if any(_is_unfinished(os.path.join(p, n)) for n in inner
                   if os.path.abspath(os.path.join(p, n)) not in skip):
                out.append(p)
        elif name.endswith('.mcap') and not name.endswith('.recovered.mcap') and \
                not os.path.exists(p[:-5] + '.recovered.mcap') and _is_unfinished(p):
            out.append(p)
    return out


def _is_mcap(path):
    """True when ``path`` is a file starting with the MCAP magic."""
    try:
        with open(path, 'rb') as f:
            return f.read(len(MAGIC)) == MAGIC
    except OSError:
        return False


def _is_unfinished(path):
    try:
        with open(path, 'rb') as f:
            head = f.read(len(MAGIC))
            if head != MAGIC:
                return False
            f.seek(0, io.SEEK_END)
            if f.tell() < 2 * len(MAGIC):
                return True
            f.seek(-len(MAGIC), io.SEEK_END)
            return f.read(len(MAGIC)) != MAGIC
    except OSError:
        return False
