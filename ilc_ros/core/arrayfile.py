"""Crash-safe named-array files: atomic writes, SHA-256 checked, read without pickles.

Every learning memory of every system is stored this way. A file is a NumPy ``.npz`` holding
the arrays, a ``format_version`` and a ``checksum`` (SHA-256 over names, dtypes, shapes and
bytes). It is written to a temporary file that is fsync'ed and renamed over the old one (then
the directory is fsync'ed), so a process killed at any moment leaves the old or the new complete
file; it is read with ``allow_pickle=False``, so reading never runs code.
"""

import hashlib
import os
import tempfile

import numpy as np

from ilc_ros.core.errors import MemoryFileError


def _checksum(arrays):
    h = hashlib.sha256()
    for name in sorted(arrays):
        arr = np.ascontiguousarray(arrays[name])
        h.update(name.encode())
        h.update(str(arr.dtype).encode())
        h.update(str(arr.shape).encode())
        h.update(arr.tobytes())
    return h.hexdigest()


def write_arrays_atomic(path, arrays):
    """Write named arrays plus their SHA-256 to ``path`` atomically (temp, fsync, rename)."""
    path = os.path.abspath(path)
    directory = os.path.dirname(path)
    os.makedirs(directory, exist_ok=True)
    arrays = dict(arrays)
    arrays['checksum'] = np.array(_checksum(arrays))
    prefix = '.' + os.path.basename(path) + '.'
    for stale in os.listdir(directory):   # left by a writer killed mid-write
        if stale.startswith(prefix) and stale.endswith('.tmp'):
            try:
                os.unlink(os.path.join(directory, stale))
            except OSError:
                pass
    fd, tmp = tempfile.mkstemp(prefix=prefix, suffix='.tmp', dir=directory)
    try:
        with os.fdopen(fd, 'wb') as f:
            np.savez(f, **arrays)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    dir_fd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def read_arrays_checked(path, version):
    """Read arrays written by :func:`write_arrays_atomic`; MemoryFileError if unusable.

    No pickles (``allow_pickle=False``), the format version and the checksum are checked.
    """
    if not os.path.exists(path):
        raise MemoryFileError(f'memory file {path} does not exist')
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {name: npz[name] for name in npz.files}
    except Exception as exc:  # noqa: B902 -- whatever a damaged file makes numpy/zipfile raise
        raise MemoryFileError(f'memory file {path} is corrupt or not a memory file: '
                              f'{type(exc).__name__}: {exc}') from None
    if 'checksum' not in arrays or 'format_version' not in arrays:
        raise MemoryFileError(f'memory file {path} is not an ilc_ros memory file')
    found = arrays['format_version']
    if found.shape != () or found.dtype.kind not in 'iu' or int(found) != version:
        raise MemoryFileError(f'memory file {path} has format {found.tolist()!r}; this '
                              f'version reads format {version}')
    stored = str(arrays.pop('checksum'))
    if _checksum(arrays) != stored:
        raise MemoryFileError(f'memory file {path} is corrupt: checksum mismatch')
    return arrays
