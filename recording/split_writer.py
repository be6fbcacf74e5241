"""A recording split by size or duration into a rosbag2 bag folder (no node;
ARCHITECTURE §8)."""
import os
import threading
from typing import Optional

import yaml

from recording import typesupport
from recording.errors import BagError
from recording.metadata import TopicInfo, bag_metadata
from recording.scan import is_mcap, is_unfinished
from recording.writer import BagWriter


class SplitBagWriter:
    """A recording that may be split by size or duration.

    Without splitting: one ``.mcap`` file at ``path``. With splitting: a bag
    folder ``path`` minus ``.mcap`` holding ``<name>_0.mcap``, ``<name>_1.mcap``
    ... and ``metadata.yaml`` (rewritten at each split, so a crash leaves a
    readable folder), as ``ros2 bag record --max-bag-size/--max-bag-duration`` does.
    """

    def __init__(self, path: str, split_size_bytes: int = 0, split_duration_ns: int = 0,
                 **writer_kw) -> None:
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
            if is_unfinished(p):
                raise BagError(f'{p} is an unfinished recording (its writer was killed): not '
                               f'overwritten; `cm_sim bag recover {p}` makes a finished copy, '
                               f'or remove it')
        if targets:
            what = 'a finished recording' if is_mcap(targets[0]) else 'an existing file'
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

    def add_topic(self, topic: str, type_name: str, offered_qos=()) -> int:
        """Register ``topic`` (see :meth:`BagWriter.add_topic`), in every later file too."""
        with self._lock:
            cid = self.current.add_topic(topic, type_name, offered_qos)
            info = self.current.topic_info(topic)
            self._topics[topic] = (info.type, info.offered_qos_profiles)
            return cid

    def write(self, topic: str, data: bytes, log_time_ns: int,
              publish_time_ns: Optional[int] = None) -> None:
        """Append one serialised message, starting the next file first when this one is
        full (``split_size_bytes``) or long (``split_duration_ns``)."""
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
        self._done_files.append(w.file_entry())
        for t in w.topics:
            self._done_counts[t.name] = self._done_counts.get(t.name, 0) + t.count
        self._open_next()

    @property
    def message_count(self) -> int:
        """Messages written, over every file."""
        return sum(e['message_count'] for e in self._done_files) + self.current.message_count

    def topic_counts(self) -> dict:
        """Messages written per topic, over every file."""
        counts = dict(self._done_counts)
        for t in self.current.topics:
            counts[t.name] = counts.get(t.name, 0) + t.count
        return counts

    def flush(self) -> None:
        """Flush the open file (see :meth:`BagWriter.flush`)."""
        with self._lock:
            self.current.flush()

    def close(self) -> None:
        """Finish the open file and, when split, the final ``metadata.yaml``. Idempotent."""
        with self._lock:
            if self.current.closed:
                return
            self.current.close()
            if self.split:
                self._write_metadata(final=True)

    def _write_metadata(self, final=False):
        files = list(self._done_files)
        if final:
            files.append(self.current.file_entry())
        counts = self.topic_counts() if final else dict(self._done_counts)
        topics = [TopicInfo(name, type_name, counts.get(name, 0), 'cdr', qos,
                            typesupport.type_hash(type_name))
                  for name, (type_name, qos) in self._topics.items()]
        text = yaml.safe_dump(bag_metadata(files, topics, ''), sort_keys=False)
        tmp = os.path.join(self.folder, 'metadata.yaml.tmp')
        with open(tmp, 'w') as f:
            f.write(text)
        os.replace(tmp, os.path.join(self.folder, 'metadata.yaml'))

