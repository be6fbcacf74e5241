"""One MCAP file read: from its summary when that describes the whole file, else by
one linear scan (no node; ARCHITECTURE §8).

Any valid MCAP layout is accepted (chunked or not, with or without chunk/message
indexes, statistics, repeated schemas/channels, summary offsets, record padding).
A file whose writer was killed (no footer) is scanned, and its :class:`Recovery`
says how much was usable. Channels that are not ROS 2 (message encoding other than
``cdr``, schema encoding other than ``ros2msg``/``ros2idl``) are refused with
:class:`UnsupportedEncodingError`.
"""
import heapq
import io
import struct
from typing import Iterator, Optional

from mcap.exceptions import RecordLengthLimitExceeded
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from recording.errors import (BagError, ChunkTooLargeError, UnsupportedEncodingError,
                              cap_text, max_chunk_bytes)
from recording.metadata import BagMessage
from recording.scan import (DECODE_ERRORS, FOOTER_BYTES, MAGIC, Recovery, check_mcap_file,
                            chunk_records, salvage_chunk, too_large)

MESSAGE_ENCODINGS = ('cdr',)
SCHEMA_ENCODINGS = ('ros2msg', 'ros2idl')


class _IndexUnusable(Exception):
    """A summary chunk index points at something that is not that chunk."""


class McapFile:
    """One MCAP file. Its summary is used when it describes the whole file
    (statistics, every channel and schema, one chunk index per chunk); anything
    less, or no footer (writer killed), and the file is read in one linear scan."""

    def __init__(self, path: str, max_chunk_mb: Optional[float] = None) -> None:
        self.path = path
        self.limit = max_chunk_bytes(max_chunk_mb)
        self.size = check_mcap_file(path)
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
            except DECODE_ERRORS:
                summary = None
        self.indexed = summary is not None and self._summary_is_whole(summary)
        if self.indexed:
            self._from_summary(summary)
        elif self.finished:
            self._scan(None)   # a valid file whose summary is partial or absent
        else:
            self._scan('no footer: the writer did not finish')
        self._check_encodings()

    def close(self) -> None:
        self._f.close()

    def __enter__(self) -> 'McapFile':
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _read_footer(self):
        if self.size < len(MAGIC) + FOOTER_BYTES:
            return False
        self._f.seek(-FOOTER_BYTES, io.SEEK_END)
        tail = self._f.read(FOOTER_BYTES)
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
                        inner = chunk_records(record, self.limit,
                                               f'{self.path}: the chunk at byte {start}', True)
                    except DECODE_ERRORS:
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
            error = too_large(self._f, start, self.size, self.limit, self.path)
            if error is not None:
                raise error from None
            error = exc
        except DECODE_ERRORS as exc:
            error = exc
        salvaged = 0
        if error is not None:   # the complete messages at the start of a cut-off chunk
            inner = salvage_chunk(self._f, valid, self.limit, self.path)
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

    def needs_recovery(self) -> bool:
        """True for an unfinished, unindexed or damaged file; a finished, indexed one is
        read through once (chunk CRCs checked) to find out."""
        if self.recovery is None and self.indexed:
            self._scan(None)   # sets self.recovery when a chunk is damaged
            self.indexed = self.recovery is None
        return self.recovery is not None or not self.indexed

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

    def topic_type(self, channel: Channel) -> str:
        """The type name of ``channel`` ('' when its schema is unknown)."""
        schema = self.schemas.get(channel.schema_id)
        return schema.name if schema is not None else ''

    def messages(self, topics: Optional[list] = None) -> Iterator[tuple]:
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
            except (_IndexUnusable,) + DECODE_ERRORS:
                # Everything given so far came before the unreadable chunk in log time, so
                # it is also the start of the scan's order (which skips damaged chunks).
                self.indexed = False
                self._scan(None)
        try:
            for i, item in enumerate(self._ordered(topics)):
                if i >= done:
                    yield item
        except (_IndexUnusable,) + DECODE_ERRORS as exc:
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
            error = too_large(self._f, offset, self.size, self.limit, self.path)
            if error is not None:
                raise error from None
            raise
        if isinstance(record, Chunk):
            return chunk_records(record, self.limit, f'{self.path}: the chunk at byte {offset}')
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
                            f'by more than {cap_text(self.limit)}: they cannot be put in '
                            f'order within it')
            while heap and heap[0][0] < suffix_min[i + 1]:
                item = heapq.heappop(heap)
                held -= len(item[2].data)
                yield item
        while heap:
            yield heapq.heappop(heap)
