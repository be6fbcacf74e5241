"""rosbag2's view of a bag: the metadata YAML, the bag-folder layout, and the records
readers hand out (no node; ARCHITECTURE §8).

A split recording is a bag folder with ``metadata.yaml`` and ``<name>_<i>.mcap``
files, the layout ``ros2 bag record`` produces; each file also carries the bag's
metadata YAML in a ``rosbag2`` Metadata record.
"""
import os
from dataclasses import dataclass, field

import yaml

from recording import typesupport
from recording.errors import NotABagError

ROS_DISTRO = 'jazzy'


@dataclass
class TopicInfo:
    """One topic of a bag: type, message count, QoS YAML and type hash (RIHS01)."""
    name: str
    type: str
    count: int = 0
    serialization_format: str = 'cdr'
    offered_qos_profiles: str = ''
    type_hash: str = ''


@dataclass
class BagInfo:
    """What ``cm_sim bag info`` shows: files, size (bytes), counts, span (ns since the
    epoch), topics, compression, and the files that were unfinished."""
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
    def duration_s(self) -> float:
        """Log-time span of the messages [s]."""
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

    def decode(self) -> object:
        """The message object (needs the type's package installed)."""
        from rclpy.serialization import deserialize_message
        return deserialize_message(self.data, typesupport.message_class(self.type))


def bag_metadata(files: list, topics: list, compression: str = '') -> dict:
    """rosbag2's ``metadata.yaml`` content (version 9, as Jazzy writes it) for
    ``files`` (entries from :meth:`BagWriter.file_entry`) and merged topic counts."""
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


def bag_files(path: str) -> list:
    """The ``.mcap`` files of a bag, in order: ``[path]`` for a file; for a bag folder,
    those its ``metadata.yaml`` lists, then any written after its last update (a crash).
    NotABagError for a folder without them or with unreadable metadata."""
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
