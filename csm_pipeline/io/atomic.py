"""Write a file so that a reader sees either the old content or the complete new one, never half."""

from __future__ import annotations

import errno
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO

from csm_pipeline.errors import OutputPathError


def _umask() -> int:
    current = os.umask(0)
    os.umask(current)
    return current


def _move_without_replacing(temporary: str, path: Path) -> None:
    """Hard-link ``temporary`` to ``path`` (refused by the kernel if ``path`` exists), then drop the temporary
    name. Where the file system has no hard links (FAT, some network mounts), ``path`` is first created empty
    with ``O_EXCL`` (refused likewise), which reserves the name, and the complete file renamed over that
    placeholder of this process's own: no writer that also refuses to replace can get in between."""
    try:
        os.link(temporary, path, follow_symlinks=False)
    except FileExistsError:
        raise
    except OSError as exc:
        if exc.errno not in (errno.EPERM, errno.EOPNOTSUPP, errno.ENOTSUP, errno.EMLINK):
            raise
        os.close(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o600))
        os.replace(temporary, path)
        return
    os.unlink(temporary)


def write_atomically(path: Path, write: Callable[[IO[bytes]], None], *, replace: bool = True) -> None:
    """Call ``write`` on a temporary file beside ``path``, then rename it over ``path``.

    Any :class:`OSError` (no space left, a directory in the way, no permission) removes the temporary file
    and becomes :class:`OutputPathError`; ``path`` keeps its old content. With ``replace=False`` the complete
    file is hard-linked into place instead, which the kernel refuses if ``path`` exists by then: a file that
    appeared while this one was written is never overwritten.
    """
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        raise OutputPathError(path, f"cannot write there: {exc.strerror}") from None
    try:
        with os.fdopen(handle, "wb") as stream:
            write(stream)
            stream.flush()
            os.fsync(stream.fileno())
        os.chmod(temporary, 0o666 & ~_umask())  # mkstemp makes it private; give it a normal file's mode
        if replace:
            os.replace(temporary, path)
        else:
            _move_without_replacing(temporary, path)
    except FileExistsError:
        Path(temporary).unlink(missing_ok=True)
        raise OutputPathError(
            path,
            "already exists (it appeared while this file was written) and is not "
            "overwritten: choose another name or remove it first",
        ) from None
    except OSError as exc:
        Path(temporary).unlink(missing_ok=True)
        raise OutputPathError(path, f"cannot write: {exc.strerror or exc}") from None
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
