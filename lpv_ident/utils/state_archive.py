"""
A checksummed state file: JSON metadata and named numpy arrays in one ``.npz``, written atomically.

The file stays a plain ``.npz`` (``np.load`` opens it): a ``meta`` member holds the JSON
metadata, one member per array. ``meta`` carries a SHA-256 over the metadata and over every
array's name, dtype, shape and bytes, so that a file altered anywhere is refused as a whole.
:func:`read_state` checks the container before it allocates anything (a damaged or crafted
header cannot ask for more memory than the file holds), allows only plain numeric arrays, and
raises :class:`StateError` with one line naming the file and the problem for anything else.
Writing goes through :func:`lpv_ident.utils.atomic_file.write_atomic`.
"""

import hashlib
import io
import json
import math
from pathlib import Path
import struct
from typing import Dict, Tuple, Union
import zipfile
import zlib

from lpv_ident.utils.atomic_file import write_atomic
from lpv_ident.utils.validation import InputError
import numpy as np

META = 'meta'
CHECKSUM_KEY = 'sha256'
#: Largest state file read (bytes): far above any identifier state, far below the memory.
MAX_STATE_BYTES = 1 << 30
_ALLOWED_KINDS = 'biuf'   # bool, signed and unsigned integers, floats


class StateError(InputError):
    """A state file is missing, damaged or inconsistent; the message says which and why."""


def _digest(meta: dict, arrays: Dict[str, np.ndarray]) -> str:
    """SHA-256 over the canonical metadata (without the checksum) and every array."""
    body = {key: value for key, value in meta.items() if key != CHECKSUM_KEY}
    sha = hashlib.sha256(json.dumps(body, sort_keys=True).encode('utf-8'))
    for name in sorted(arrays):
        arr = np.ascontiguousarray(arrays[name])
        sha.update(f'\0{name}\0{arr.dtype.str}\0{arr.shape}\0'.encode('utf-8'))
        sha.update(arr.tobytes())
    return sha.hexdigest()


def encode_state(meta: dict, arrays: Dict[str, np.ndarray]) -> bytes:
    """Return the bytes of a state file holding ``meta`` (JSON-able) and ``arrays``."""
    if META in arrays:
        raise InputError(f'an array may not be named {META!r}')
    meta = dict(meta, arrays=sorted(arrays))
    meta[CHECKSUM_KEY] = _digest(meta, arrays)
    buffer = io.BytesIO()
    np.savez(buffer, **{META: np.array(json.dumps(meta))}, **arrays)
    return buffer.getvalue()


def write_state(path: Union[str, Path], meta: dict, arrays: Dict[str, np.ndarray]) -> None:
    """Write ``meta`` and ``arrays`` to ``path`` atomically (the old file kept as .prev)."""
    write_atomic(path, encode_state(meta, arrays))


def _read_member(archive: zipfile.ZipFile, info: zipfile.ZipInfo, where: str) -> np.ndarray:
    """Read one .npy member after checking that its header matches what the file holds."""
    with archive.open(info) as stream:
        version = np.lib.format.read_magic(stream)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(stream)
        elif version == (2, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(stream)
        else:
            raise StateError(f'{where}: unsupported .npy version {version}')
        header_size = stream.tell()
        if dtype.hasobject:
            raise StateError(f'{where}: holds Python objects, which a state never does')
        is_meta = info.filename == META + '.npy'
        if dtype.kind not in _ALLOWED_KINDS and not (is_meta and dtype.kind == 'U'):
            raise StateError(f'{where}: dtype {dtype} is not a numeric dtype')
        count = math.prod(shape)
        if count < 0 or count * dtype.itemsize != info.file_size - header_size:
            raise StateError(f'{where}: header says shape {shape} of {dtype} '
                             f'({count * dtype.itemsize} bytes) but the member holds '
                             f'{info.file_size - header_size} bytes')
        data = stream.read()
    arr = np.frombuffer(data, dtype=dtype)
    order = 'F' if fortran else 'C'
    return arr.reshape(shape, order=order).copy()


def read_state(path: Union[str, Path]) -> Tuple[dict, Dict[str, np.ndarray]]:
    """
    Return ``(meta, arrays)`` of a state file written by :func:`write_state`.

    Raises :class:`StateError` for a missing, unreadable, truncated, altered or malformed file.
    Only the container is checked here; what the arrays mean is the caller's to validate.
    """
    path = Path(path)
    if not path.is_file():
        raise StateError(f'state file not found: {path}')
    size = path.stat().st_size
    if size > MAX_STATE_BYTES:
        raise StateError(f'{path}: {size} bytes is larger than any state ({MAX_STATE_BYTES})')
    try:
        raw = path.read_bytes()
        # The archive must end the file: its end record (22 bytes + comment) comes last.
        end = raw.rfind(b'PK\x05\x06')
        if end < 0 or end + 22 + int.from_bytes(raw[end + 20:end + 22], 'little') != len(raw):
            raise StateError(f'{path}: damaged or not a state file (no archive end record '
                             'at the end of the file)')
        with zipfile.ZipFile(io.BytesIO(raw)) as archive:
            infos = {info.filename: info for info in archive.infolist()}
            total = sum(info.file_size for info in infos.values())
            if total > MAX_STATE_BYTES:
                raise StateError(f'{path}: members claim {total} bytes uncompressed')
            if META + '.npy' not in infos:
                raise StateError(f'{path}: no {META!r} member, not a state file')
            meta_arr = _read_member(archive, infos.pop(META + '.npy'), f'{path}: {META}')
            try:
                meta = json.loads(str(meta_arr.reshape(())))
            except (ValueError, TypeError) as exc:
                raise StateError(f'{path}: metadata is not JSON ({exc})') from exc
            if not isinstance(meta, dict):
                raise StateError(f'{path}: metadata is not a JSON object')
            names = meta.get('arrays')
            member_names = sorted(name[:-4] for name in infos)
            if (not isinstance(names, list) or sorted(map(str, names)) != member_names
                    or any(not name.endswith('.npy') for name in infos)):
                raise StateError(f'{path}: members {member_names} do not match the arrays '
                                 f'listed in the metadata {names}')
            arrays = {name[:-4]: _read_member(archive, info, f'{path}: array {name[:-4]!r}')
                      for name, info in infos.items()}
    except StateError:
        raise
    except (zipfile.BadZipFile, zipfile.LargeZipFile, zlib.error, struct.error, EOFError,
            ValueError, KeyError, OSError, RuntimeError, NotImplementedError) as exc:
        raise StateError(f'{path}: damaged or not a state file ({type(exc).__name__}: '
                         f'{exc})') from exc
    if meta.get(CHECKSUM_KEY) != _digest(meta, arrays):
        raise StateError(f'{path}: checksum mismatch (the file was altered or damaged)')
    return meta, arrays
