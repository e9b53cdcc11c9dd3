"""Atomic file writes: a temporary file in the destination folder, then one ``os.replace``.

A writer that fails half-way leaves no output file (and no temporary file) behind, and an
existing file at the destination is only replaced once the new content is complete. A process
killed mid-write (SIGKILL) can leave only a hidden ``.<name>.*.tmp<suffix>`` file, never a
truncated file under the destination name. The finished file gets the mode an ordinary
``open(path, "w")`` would give it (``0o666`` less the process umask), not ``mkstemp``'s ``0o600``.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path


def current_umask() -> int:
    """The process umask, read without changing it where the OS allows (Linux ``/proc``)."""
    with contextlib.suppress(OSError, ValueError):
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    mask = os.umask(0o022)  # portable fallback: read by setting, then restore at once
    os.umask(mask)
    return mask


def _fsync_dir(folder: Path) -> None:
    """Make a rename in ``folder`` durable (best effort: not every OS/filesystem allows it)."""
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; on success it is synced and renamed onto ``path``.

    The temporary path keeps ``path``'s suffix, so suffix-driven writers (matplotlib, SB3's
    ``save``) pick the right format. On any exception the temporary file is removed and the
    exception re-raised.

    :param path: the final destination
    """
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{path}: is a directory, not an output file")
    if not path.parent.exists():
        raise ValueError(f"{path}: folder {path.parent} does not exist")
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=f".tmp{path.suffix}")
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        os.chmod(tmp_path, 0o666 & ~current_umask())
        yield tmp_path
        with open(tmp_path, "rb") as fh:  # the writer may not have synced (e.g. zipfile)
            os.fsync(fh.fileno())
        os.replace(tmp_path, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        raise
    _fsync_dir(path.parent)


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically.

    :param path: destination file
    :param text: the whole content
    """
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically.

    :param path: destination file
    :param data: the whole content
    """
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)


def save_model_atomic(model: object, path: str | os.PathLike) -> Path:
    """``model.save`` (any SB3 algorithm) to ``path`` atomically; a ``.zip`` suffix is added if missing.

    :param model: an SB3 ``BaseAlgorithm``
    :param path: destination zip
    :return: the path written
    """
    path = Path(path)
    if path.suffix != ".zip":
        path = path.with_name(path.name + ".zip")
    with atomic_path(path) as tmp:
        model.save(tmp)  # type: ignore[attr-defined]
    return path
