"""Paths the command line reads and writes.

Why an input cannot be read, and the one check every output goes through so that no
command ever writes onto one of its inputs.

No ROS import: the bag reader and every ``cm_sim`` command use it.
"""
import errno
import os
import stat
from collections.abc import Iterable
from typing import IO, Any


class PathError(Exception):
    """An output that would destroy an input, or a path that cannot be used.

    ``str()`` is one line for the user (``cm_sim`` prints it and exits 2).
    """


def path_problem(path: str) -> str:
    """Say in one line why ``path`` cannot be read, or '' when it can be opened.

    A symlink loop, a dangling symlink, a missing file, a component that is not a
    folder and a permission refusal each get their own wording (``os.path.exists``
    answers False for all of them, which used to read as "no such file").
    """
    try:
        st = os.stat(path)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            return f'{path} is a symlink loop (too many levels of symbolic links)'
        if exc.errno == errno.ENOENT and os.path.islink(path):
            return f'{path} is a symlink to {os.readlink(path)}, which does not exist'
        if exc.errno == errno.ENOENT:
            return f'{path}: no such file or directory'
        if exc.errno == errno.ENOTDIR:
            return f'{path}: a component of the path is not a directory'
        return f'cannot read {path}: {exc.strerror or exc}'
    if not (stat.S_ISREG(st.st_mode) or stat.S_ISDIR(st.st_mode)):
        return f'{path} is not a regular file or folder (a device, FIFO or socket)'
    if not os.access(path, os.R_OK):
        return f'cannot read {path}: permission denied'
    return ''


def _identities(inputs: Iterable[str]) -> dict[tuple[int, int], str]:
    """Map (st_dev, st_ino) -> input path.

    For every input and the files directly inside an input folder (a bag folder's
    .mcap files and metadata.yaml); links are resolved.
    """
    seen: dict[tuple[int, int], str] = {}
    for p in inputs:
        try:
            st = os.stat(p)
        except OSError:
            continue   # unreadable inputs are reported by their reader
        seen.setdefault((st.st_dev, st.st_ino), p)
        if stat.S_ISDIR(st.st_mode):
            try:
                names = os.listdir(p)
            except OSError:
                continue
            for n in names:
                try:
                    inner = os.stat(os.path.join(p, n))
                except OSError:
                    continue
                seen.setdefault((inner.st_dev, inner.st_ino), os.path.join(p, n))
    return seen


def check_output(output: str, inputs: Iterable[str] = ()) -> None:
    """Raise PathError when writing ``output`` would write onto one of ``inputs``.

    The comparison is by device and inode after following links, so the same path,
    another spelling of it, a symlink to an input and a hard link of one are all
    caught; inside an input folder, each of its files counts as an input. An output
    that does not exist yet is never an input. ``'-'`` (stdout) is always allowed.
    """
    if output == '-':
        return
    try:
        st = os.stat(output)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise PathError(f'output {output} is a symlink loop: nothing written') from None
        return   # absent (or a dangling link): opening it creates a new file
    hit = _identities(inputs).get((st.st_dev, st.st_ino))
    if hit is not None:
        same = os.path.abspath(output) == os.path.abspath(hit)
        how = '' if same else ' (a link to the same file)'
        raise PathError(f'output {output} is the input {hit}{how}: nothing written, the input '
                        f'is left as it was')


def open_output(output: str, inputs: Iterable[str] = (), mode: str = 'w',
                **kw: Any) -> IO[Any]:
    """Open ``output`` (``open(output, mode, **kw)``) after :func:`check_output`.

    An OSError becomes one PathError line ("cannot write OUT: reason").
    """
    check_output(output, inputs)
    try:
        return open(output, mode, **kw)
    except OSError as exc:
        raise PathError(f'cannot write {output}: {exc.strerror or exc}') from None
