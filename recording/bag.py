"""rosbag2-compatible MCAP bags: writer and reader (no node; DESIGN §8).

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

Reading accepts a single ``.mcap`` file or a bag folder. A file whose writer
was killed (no footer or summary) is read by scanning every complete record;
:class:`Recovery` says how much of it was usable. An empty or non-MCAP file
raises :class:`NotABagError` with a one-line message.
"""
import heapq
import io
import os
import struct
import threading
import time
from dataclasses import dataclass, field

import yaml
from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from recording import typesupport
from recording.qos import profiles_to_yaml

MAGIC = b'\x89MCAP0\r\n'
ROS_DISTRO = 'jazzy'
LIBRARY = 'condition_monitoring_sim.recording'
# What can go wrong while decoding damaged MCAP bytes with the mcap library.
_DECODE_ERRORS = (McapError, EOFError, struct.error, ValueError, KeyError, IndexError,
                  MemoryError, OverflowError, UnicodeDecodeError, OSError)


class BagError(Exception):
    """A bag cannot be read or written; ``str()`` is one line for the user."""


class NotABagError(BagError):
    """The path is missing, empty, or not an MCAP file / rosbag2 folder."""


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

    def __str__(self):
        pct = 100.0 * self.valid_bytes / self.file_bytes if self.file_bytes else 0.0
        return (f'{self.path} is unfinished ({self.reason}): recovered {self.messages} messages '
                f'in {self.chunks} complete chunks, {self.valid_bytes} of {self.file_bytes} '
                f'bytes ({pct:.1f} %); the rest is lost')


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

    def write(self, topic, data, log_time_ns, publish_time_ns=None):
        """Append one serialised message (bytes) on a registered topic."""
        log_time_ns = int(log_time_ns)
        publish_time_ns = log_time_ns if publish_time_ns is None else int(publish_time_ns)
        with self._lock:
            if self.closed:
                raise BagError(f'{self.path} is already closed')
            cid, info = self._channels[topic]
            self._mcap.add_message(cid, log_time_ns, data, publish_time_ns)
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
        self._open_next()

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
    if not os.path.exists(path):
        raise NotABagError(f'{path}: no such file or directory')
    if os.path.isdir(path):
        raise NotABagError(f'{path} is a directory without .mcap files')
    size = os.path.getsize(path)
    if size == 0:
        raise NotABagError(f'{path} is empty (0 bytes): not an MCAP bag')
    with open(path, 'rb') as f:
        head = f.read(len(MAGIC))
    if head != MAGIC:
        raise NotABagError(f'{path} is not an MCAP file (starts with {head[:8]!r}, '
                           f'expected the MCAP magic)')
    if size < 2 * len(MAGIC) + 8:
        raise NotABagError(f'{path} is an MCAP file cut off inside its header ({size} bytes): '
                           f'nothing to recover')
    return size


class _McapFile:
    """One MCAP file: summary when the writer finished it, else a recovery scan."""

    def __init__(self, path):
        self.path = path
        self.size = _check_mcap_file(path)
        self.recovery = None
        self.compression = ''
        self._f = open(path, 'rb')
        self.summary = None
        try:
            complete = self._has_footer()
            if complete:
                self._f.seek(0)
                self._reader = SeekingReader(self._f)
                self.summary = self._reader.get_summary()
        except _DECODE_ERRORS:
            complete, self.summary = False, None
        if complete and self.summary is not None and self.summary.statistics is not None:
            self._from_summary()
        else:
            self._scan(reason='no footer: the writer did not finish' if not complete
                       else 'no summary statistics')

    def close(self):
        self._f.close()

    def _has_footer(self):
        self._f.seek(-len(MAGIC), io.SEEK_END)
        return self._f.read(len(MAGIC)) == MAGIC

    def _from_summary(self):
        s = self.summary
        st = s.statistics
        self.schemas = dict(s.schemas)
        self.channels = dict(s.channels)
        self.counts = dict(st.channel_message_counts)
        self.message_count = st.message_count
        self.start_ns, self.end_ns = st.message_start_time, st.message_end_time
        self.compression = ','.join(sorted({c.compression for c in s.chunk_indexes
                                            if c.compression})) or ''

    def _scan(self, reason):
        """Read every complete record from the start; remember where each message group
        (a chunk, or a message outside chunks) begins, for ordered reading later."""
        self.schemas, self.channels, self.counts = {}, {}, {}
        self.message_count, self.start_ns, self.end_ns = 0, None, None
        self._groups = []  # (file offset, start log time)
        valid = len(MAGIC)
        chunks = 0
        compressions = set()
        tracking = self._f  # buffered: tell() is the reader's true position
        self._f.seek(0)
        error = None
        try:
            reader = StreamReader(tracking, emit_chunks=True)
            start = len(MAGIC)
            for record in reader.records:
                end = tracking.tell()
                if isinstance(record, Chunk):
                    inner = breakup_chunk(record)  # may raise on a damaged chunk
                    msgs = [r for r in inner if isinstance(r, Message)]
                    self._take_defs(inner)
                    if msgs:
                        self._groups.append((start, min(m.log_time for m in msgs)))
                        self._count(msgs)
                    chunks += 1
                    if record.compression:
                        compressions.add(record.compression)
                elif isinstance(record, Message):
                    self._groups.append((start, record.log_time))
                    self._count([record])
                else:
                    self._take_defs([record])
                valid, start = end, end
        except _DECODE_ERRORS as exc:
            error = exc
        self.compression = ','.join(sorted(compressions))
        if self.start_ns is None:
            self.start_ns = self.end_ns = 0
        if error is None and reason == 'no summary statistics':
            return  # complete, merely written without statistics: nothing lost
        if error is not None and valid < self.size:
            reason += f', cut off at byte {valid}'
        self.recovery = Recovery(self.path, self.size, valid, chunks, self.message_count, reason)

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

    def topic_type(self, channel):
        schema = self.schemas.get(channel.schema_id)
        return schema.name if schema is not None else ''

    def messages(self, topics=None):
        """(log_time, seq, BagMessage) in log-time order."""
        if self.recovery is None and self.summary is not None:
            yield from self._indexed(topics)
        else:
            yield from self._recovered(topics)

    def _bag_message(self, channel, m):
        return BagMessage(channel.topic, self.topic_type(channel), m.log_time, m.publish_time,
                          bytes(m.data))

    def _indexed(self, topics):
        try:
            for seq, (_, channel, m) in enumerate(self._reader.iter_messages(
                    topics=topics, log_time_order=True)):
                yield m.log_time, seq, self._bag_message(channel, m)
        except _DECODE_ERRORS as exc:
            raise BagError(f'{self.path} is damaged inside ({type(exc).__name__}: {exc})') from None

    def _recovered(self, topics):
        # A group may start before earlier groups end (threads interleave), so a message
        # is released only once no later group can start before it: suffix minimum of the
        # groups' start times. Memory stays bounded by the overlap.
        groups = self._groups
        suffix_min = [0] * (len(groups) + 1)
        suffix_min[-1] = float('inf')
        for i in range(len(groups) - 1, -1, -1):
            suffix_min[i] = min(groups[i][1], suffix_min[i + 1])
        heap, seq = [], 0
        wanted = None if topics is None else set(topics)
        for i, (offset, _) in enumerate(groups):
            self._f.seek(offset)
            record = next(StreamReader(self._f, skip_magic=True, emit_chunks=True).records)
            inner = breakup_chunk(record) if isinstance(record, Chunk) else [record]
            for r in inner:
                if isinstance(r, Message):
                    channel = self.channels.get(r.channel_id)
                    if channel is None or (wanted is not None and channel.topic not in wanted):
                        continue
                    heapq.heappush(heap, (r.log_time, seq, self._bag_message(channel, r)))
                    seq += 1
            while heap and heap[0][0] < suffix_min[i + 1]:
                yield heapq.heappop(heap)
        while heap:
            yield heapq.heappop(heap)


class BagReader:
    """Read a bag: one ``.mcap`` file or a rosbag2 bag folder (metadata.yaml and/or
    ``*.mcap``). ``recoveries`` lists files that were unfinished (see :class:`Recovery`)."""

    def __init__(self, path):
        self.path = str(path)
        self._files = [_McapFile(p) for p in self._resolve(self.path)]
        self.recoveries = [f.recovery for f in self._files if f.recovery is not None]

    @staticmethod
    def _resolve(path):
        if not os.path.isdir(path):
            return [path]
        meta = os.path.join(path, 'metadata.yaml')
        names = []
        if os.path.isfile(meta):
            try:
                with open(meta) as f:
                    info = yaml.safe_load(f)['rosbag2_bagfile_information']
                names = [os.path.basename(p) for p in info.get('relative_file_paths', [])]
                if info.get('storage_identifier', 'mcap') != 'mcap':
                    raise NotABagError(f'{path} uses storage {info["storage_identifier"]!r}; '
                                       f'only mcap bags are supported')
            except (yaml.YAMLError, KeyError, TypeError, AttributeError) as exc:
                raise NotABagError(f'{meta} is not a rosbag2 metadata file ({exc})') from None
        on_disk = sorted((n for n in os.listdir(path) if n.endswith('.mcap')),
                         key=lambda n: (len(n), n))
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
        out = {}
        for f in self._files:
            for cid, ch in f.channels.items():
                t = out.get(ch.topic)
                if t is None:
                    t = out[ch.topic] = TopicInfo(
                        ch.topic, f.topic_type(ch), 0, ch.message_encoding,
                        ch.metadata.get('offered_qos_profiles', ''),
                        ch.metadata.get('topic_type_hash', ''))
                t.count += f.counts.get(cid, 0)
        return list(out.values())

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
