"""A bag read: one ``.mcap`` file or a rosbag2 bag folder, its messages merged in log
time over files (no node; ARCHITECTURE §8).

The summary of a file is used only when it describes the whole file; otherwise, and
when a file's writer was killed (no footer), it is scanned
(:class:`recording.mcap_file.McapFile`). An empty or non-MCAP file raises
:class:`NotABagError`; no record is read, and no chunk decompressed, beyond the
per-chunk cap (:func:`recording.errors.max_chunk_bytes`).
"""
import heapq
from typing import Iterator, Optional

from recording.mcap_file import McapFile
from recording.metadata import BagInfo, BagMessage, TopicInfo, bag_files


class BagReader:
    """Read a bag: one ``.mcap`` file or a rosbag2 bag folder (metadata.yaml and/or
    ``*.mcap``). ``recoveries`` lists files that were unfinished (see :class:`Recovery`).
    ``max_chunk_mb``: the per-chunk cap (MiB; default :func:`max_chunk_bytes`)."""

    def __init__(self, path: str, max_chunk_mb: Optional[float] = None) -> None:
        self.path = str(path)
        self._files = open_all(bag_files(self.path), max_chunk_mb)

    @property
    def recoveries(self) -> list:
        """Recovery per file that was unfinished, or found damaged (also while reading)."""
        return [f.recovery for f in self._files if f.recovery is not None]

    def close(self) -> None:
        """Close every file."""
        for f in self._files:
            f.close()

    def __enter__(self) -> 'BagReader':
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def topics(self) -> list:
        """TopicInfo per topic (types, counts, QoS, hash), merged over files."""
        return merge_topics(self._files)

    def schemas(self) -> dict:
        """``{type name: (schema encoding, schema text)}`` the bag carries (the first file
        that defines a type wins), for decoding types not installed here."""
        out = {}
        for f in self._files:
            for s in f.schemas.values():
                if s.name not in out:
                    out[s.name] = (s.encoding, bytes(s.data).decode('utf-8', 'replace'))
        return out

    def info(self) -> BagInfo:
        """Files, size, counts, span, topics, compression and recoveries of the bag."""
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

    def messages(self, topics: Optional[list] = None) -> Iterator[BagMessage]:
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

    def read(self, topics: Optional[list] = None) -> Iterator[tuple]:
        """``(topic, type, log_time_ns, message)`` in log-time order, messages deserialised."""
        for m in self.messages(topics):
            yield m.topic, m.type, m.log_time_ns, m.decode()


def open_all(paths: list, max_chunk_mb: Optional[float] = None) -> list:
    """McapFile per path, all open (none left open when one fails)."""
    files = []
    try:
        for p in paths:
            files.append(McapFile(p, max_chunk_mb))
    except BaseException:
        for f in files:
            f.close()
        raise
    return files


def merge_topics(files: list) -> list:
    """TopicInfo per topic over open McapFile objects, counts summed."""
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
