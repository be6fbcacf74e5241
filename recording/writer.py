"""One rosbag2-compatible MCAP file written (no node; ARCHITECTURE §8).

The ``mcap`` library does all MCAP framing (chunks, message indexes, summary and
statistics); rclpy's own serializer does CDR. What the writer adds is what rosbag2's
MCAP storage plugin puts around them:

- profile ``ros2``; one schema per type, named ``pkg/msg/Type``, encoding
  ``ros2msg``, text from :func:`recording.typesupport.message_definition`;
- one channel per topic, message encoding ``cdr``, metadata
  ``offered_qos_profiles`` (YAML, :mod:`recording.qos`) and ``topic_type_hash``
  (RIHS01);
- log_time = receive time, publish_time = send time (ns since the epoch);
- a ``rosbag2`` metadata record holding the bag's metadata YAML
  (:func:`recording.metadata.bag_metadata`).
"""
import os
import threading
import time
from typing import Optional

import yaml
from mcap.records import Channel, Schema
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from recording import typesupport
from recording.errors import BagError
from recording.metadata import TopicInfo, bag_metadata
from recording.qos import profiles_to_yaml

LIBRARY = 'condition_monitoring_sim.recording'
COMPRESSIONS = ('zstd', 'lz4', 'none')   # chunk compressions by name ('' = none)
DEFAULT_COMPRESSION = 'zstd'
DEFAULT_CHUNK_SIZE = 1024 * 1024         # bytes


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

    def __init__(self, path: str, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 compression: str = DEFAULT_COMPRESSION) -> None:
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
    def topics(self) -> list:
        """TopicInfo per registered topic, with the counts written so far."""
        return [info for _, info in self._channels.values()]

    def add_topic(self, topic: str, type_name: str, offered_qos=()) -> int:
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

    def add_recorded_topic(self, schema: Schema, channel: Channel) -> int:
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

    def topic_info(self, topic: str) -> TopicInfo:
        """The TopicInfo of a registered topic (KeyError for another)."""
        return self._channels[topic][1]

    def write(self, topic: str, data: bytes, log_time_ns: int,
              publish_time_ns: Optional[int] = None, sequence: int = 0) -> None:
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

    def write_message(self, topic: str, msg: object, log_time_ns: Optional[int] = None,
                      publish_time_ns: Optional[int] = None, offered_qos=()) -> None:
        """Serialise ``msg`` with rclpy and append it (registers the topic if new)."""
        from rclpy.serialization import serialize_message
        if topic not in self._channels:
            self.add_topic(topic, typesupport.type_name_of(msg), offered_qos)
        t = time.time_ns() if log_time_ns is None else log_time_ns
        self.write(topic, serialize_message(msg), t, publish_time_ns)

    def add_metadata(self, name: str, data: dict) -> None:
        """A Metadata record (name, str -> str dict), e.g. copied from another file."""
        with self._lock:
            self._mcap.add_metadata(name, dict(data))

    def flush(self) -> None:
        """Close the open chunk (with its message index) and flush it to the OS."""
        with self._lock:
            if not self.closed:
                self._mcap.flush()

    def close(self) -> None:
        """Finish the file: rosbag2 metadata record, summary, footer. Idempotent."""
        with self._lock:
            if self.closed:
                return
            self.closed = True
            self._mcap.add_metadata('rosbag2', {'serialized_metadata': yaml.safe_dump(
                bag_metadata([self.file_entry()], self.topics, self.compression)
                ['rosbag2_bagfile_information'], sort_keys=False)})
            self._mcap.finish()
            self._file.close()

    def abort(self) -> None:
        """Close the file unfinished and remove it (a copy that failed half way)."""
        with self._lock:
            self.closed = True
            self._file.close()
            os.remove(self.path)

    def file_entry(self) -> dict:
        """This file's entry in rosbag2's ``metadata.yaml`` ``files`` list."""
        return {'path': os.path.basename(self.path), 'starting_time':
                {'nanoseconds_since_epoch': self.start_ns or 0},
                'duration': {'nanoseconds': (self.end_ns or 0) - (self.start_ns or 0)},
                'message_count': self.message_count}

