"""Raw MCAP bytes below the ``mcap`` library's reader: the file checks, the capped
decompression of a chunk, the salvage of a cut-off chunk, and :class:`Recovery`,
what a linear scan of an unfinished file found (no node; ARCHITECTURE §8).

Nothing here reads, or expands, more than the per-chunk cap
(:func:`recording.errors.max_chunk_bytes`), whatever sizes the file claims.
"""
import io
import math
import os
import struct
from dataclasses import dataclass
from dataclasses import replace as dataclass_replace
from typing import BinaryIO, Optional

import lz4.frame
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import breakup_chunk

from cm_base.paths import path_problem
from recording.errors import ChunkTooLargeError, NotABagError, cap_text

MAGIC = b'\x89MCAP0\r\n'
# What can go wrong while decoding damaged MCAP bytes with the mcap library.
DECODE_ERRORS = (McapError, EOFError, struct.error, ValueError, KeyError, IndexError,
                 MemoryError, OverflowError, UnicodeDecodeError, OSError,
                 zstandard.ZstdError, RuntimeError)   # RuntimeError: lz4's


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
    def lost_bytes(self) -> int:
        """Bytes after the last complete record."""
        return self.file_bytes - self.valid_bytes

    def __str__(self) -> str:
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


def check_mcap_file(path: str) -> int:
    """NotABagError unless ``path`` is a non-empty file starting with the MCAP magic;
    returns its size in bytes."""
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


FOOTER_BYTES = 1 + 8 + 20 + len(MAGIC)  # opcode, length, Footer fields, closing magic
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
        raise ChunkTooLargeError(f'{where} expands to more than {cap_text(limit)}')
    return bytes(out)   # BytesIO shares bytes but copies a bytearray: one copy held, not two


def chunk_records(chunk: Chunk, limit: int, where: str, validate_crc: bool = False) -> list:
    """Schema, Channel and Message records of a complete Chunk, decompressed within
    ``limit``; a decode error (McapError, ...) when its content is damaged."""
    raw = _inflate(chunk.compression, chunk.data, limit, where)
    if chunk.compression and len(raw) != chunk.uncompressed_size:
        raise McapError(f'{where} decompresses to {len(raw)} bytes, its header says '
                        f'{chunk.uncompressed_size}')
    # the mcap library's parser (and CRC check) on the bytes already expanded here
    return breakup_chunk(dataclass_replace(chunk, compression='', data=raw), validate_crc)


def too_large(f: BinaryIO, offset: int, size: int, limit: int,
              where: str) -> Optional[ChunkTooLargeError]:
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
                              f'{length} bytes, over {cap_text(limit)}')


def salvage_chunk(f: BinaryIO, offset: int, limit: int, where: str) -> list:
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
        except DECODE_ERRORS:
            break
        at += 9 + length
    return out


def is_mcap(path: str) -> bool:
    """True when ``path`` is a file starting with the MCAP magic."""
    try:
        with open(path, 'rb') as f:
            return f.read(len(MAGIC)) == MAGIC
    except OSError:
        return False


def is_unfinished(path: str) -> bool:
    """True for an MCAP file without the closing magic (its writer did not finish)."""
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
