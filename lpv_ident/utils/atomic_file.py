"""
Replace a file atomically, keeping the version it replaces as a fallback.

:func:`write_atomic` writes the new content to a temporary file in the same directory, flushes
and fsyncs it, keeps the current file as ``<name>.prev`` (a hard link, so the current name
never disappears) and renames the temporary file over the current one; the directory is
fsynced last. Whatever moment the writer is killed at, ``path`` holds either the old or the
new content, whole, and ``<name>.prev`` the one before: a reader never meets a half-written
file under either name. Temporary files left by a killed writer are removed on the next write.
"""

import os
from pathlib import Path
from typing import Union

PREVIOUS_SUFFIX = '.prev'
_TMP_MARK = '.tmp-'


def previous_path(path: Union[str, Path]) -> Path:
    """Return where :func:`write_atomic` keeps the version before the current one."""
    path = Path(path)
    return path.with_name(path.name + PREVIOUS_SUFFIX)


def _temporary(path: Path, tag: str) -> Path:
    return path.with_name(f'.{path.name}{_TMP_MARK}{tag}-{os.getpid()}')


def _fsync_directory(directory: Path) -> None:
    try:
        handle = os.open(directory, os.O_RDONLY)
    except OSError:   # some platforms cannot open a directory; the rename is still atomic
        return
    try:
        os.fsync(handle)
    finally:
        os.close(handle)


def remove_stale_temporaries(path: Union[str, Path]) -> int:
    """Remove temporary files a killed :func:`write_atomic` left beside ``path``; count them."""
    path = Path(path)
    removed = 0
    for stale in path.parent.glob(f'.{path.name}{_TMP_MARK}*'):
        try:
            stale.unlink()
            removed += 1
        except FileNotFoundError:
            pass
    return removed


def write_atomic(path: Union[str, Path], data: bytes, keep_previous: bool = True) -> None:
    """
    Replace ``path`` by ``data`` atomically; the replaced content stays in ``<name>.prev``.

    Raises OSError when the directory is not writable; ``path`` is then unchanged.
    """
    path = Path(path)
    remove_stale_temporaries(path)
    tmp = _temporary(path, 'new')
    try:
        with open(tmp, 'xb') as stream:
            stream.write(data)
            stream.flush()
            os.fsync(stream.fileno())
        if keep_previous and path.is_file():
            # A second name for the current content, then renamed over the old fallback:
            # `path` itself stays in place until the final rename.
            link = _temporary(path, 'prev')
            try:
                os.link(path, link)
            except OSError:   # no hard links here: copy instead
                with open(path, 'rb') as source, open(link, 'xb') as copy:
                    copy.write(source.read())
                    copy.flush()
                    os.fsync(copy.fileno())
            os.replace(link, previous_path(path))
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    _fsync_directory(path.parent)
