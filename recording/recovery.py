"""Finished, indexed copies of unfinished recordings, and finding them (no node;
ARCHITECTURE §8).

:func:`recover` writes what is readable of an unfinished file (or of every unfinished
file of a bag folder) as a file other MCAP readers can open; the input is only read.
"""
import os
import shutil
from dataclasses import dataclass
from typing import Optional

import yaml

from cm_base.paths import check_output
from recording.errors import BagError
from recording.mcap_file import McapFile
from recording.metadata import bag_files, bag_metadata
from recording.reader import merge_topics, open_all
from recording.scan import is_unfinished
from recording.writer import BagWriter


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

    def __str__(self) -> str:
        what = f'{self.messages} messages on {len(self.topics)} topics, {self.duration_s:.3f} s'
        if self.action == 'complete':
            return f'{self.source} is finished and indexed: nothing to recover ({what})'
        if self.action == 'copied':
            return f'{self.source} is finished: copied to {self.output} ({what})'
        text = f'recovered {self.source} -> {self.output}: {what}'
        if self.topics:
            text += ' (' + ', '.join(f'{t} {n}' for t, n in sorted(self.topics.items())) + ')'
        return text

    def lost_text(self) -> Optional[str]:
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


def _recovered_compression(f):
    return f.compression if f.compression in ('zstd', 'lz4') else (
        'zstd' if f.compression else 'none')


def _write_recovered(f, dst):
    """Write everything readable of the open McapFile ``f`` to ``dst`` as a finished,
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
        w.abort()
        raise
    topics = {t.name: t.count for t in w.topics}
    span = ((w.end_ns or 0) - (w.start_ns or 0)) / 1e9
    return RecoveredFile(f.path, dst, 'recovered', w.message_count, topics, span, f.recovery,
                         max(0, f.message_count - w.message_count))


def _summary_of(f, action, output=''):
    topics = {t.name: t.count for t in merge_topics([f])}
    span = max(0, f.end_ns - f.start_ns) / 1e9 if f.message_count else 0.0
    return RecoveredFile(f.path, output, action, f.message_count, topics, span)


def _refuse_existing(out):
    if os.path.lexists(out):
        raise BagError(f'{out} already exists: not overwritten (remove it or give -o OUT)')


def recover(path: str, out: Optional[str] = None,
            max_chunk_mb: Optional[float] = None) -> tuple:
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
    with McapFile(path, max_chunk_mb) as f:
        if not f.needs_recovery():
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
    files = open_all(bag_files(folder), max_chunk_mb)
    try:
        if not any(f.needs_recovery() for f in files):
            return None, [_summary_of(f, 'complete') for f in files]
        out = str(out) if out is not None else folder + '.recovered'
        _refuse_existing(out)
        os.makedirs(out)
        try:
            results = []
            for f in files:
                dst = os.path.join(out, os.path.basename(f.path))
                if f.needs_recovery():
                    results.append(_write_recovered(f, dst))
                else:
                    _link_or_copy(f.path, dst)
                    results.append(_summary_of(f, 'copied', dst))
            written = open_all([r.output for r in results])   # as any reader sees them
            try:
                entries = [{'path': os.path.basename(g.path),
                            'starting_time': {'nanoseconds_since_epoch':
                                              g.start_ns if g.message_count else 0},
                            'duration': {'nanoseconds':
                                         g.end_ns - g.start_ns if g.message_count else 0},
                            'message_count': g.message_count} for g in written]
                topics = merge_topics(written)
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


def unfinished_files(folder: str, exclude=()) -> list:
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
            if any(is_unfinished(os.path.join(p, n)) for n in inner
                   if os.path.abspath(os.path.join(p, n)) not in skip):
                out.append(p)
        elif name.endswith('.mcap') and not name.endswith('.recovered.mcap') and \
                not os.path.exists(p[:-5] + '.recovered.mcap') and is_unfinished(p):
            out.append(p)
    return out
