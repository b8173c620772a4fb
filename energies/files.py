"""Writing user-visible files: one atomic writer for text and bytes that every writer calls.

The data goes to a temporary file in the target's folder, is flushed to disk, and is then renamed
into place, so a reader (or a crash) sees the complete old file or the complete new one, never a
partial one; on any failure the temporary file is removed. Without `overwrite` an existing file
is never replaced: the final step is a hard link, which fails atomically if the name exists.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def _current_umask() -> int:
    """The process umask, read once at import (setting it to read it races other threads)."""
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except OSError:
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_UMASK = _current_umask()


def _exists(target: Path) -> FileExistsError:
    return FileExistsError(f"{target}: exists; pass overwrite=True to replace it")


def _place_new(temporary: str, target: Path) -> None:
    """Moves `temporary` to `target` unless `target` exists, without a check-then-write race."""
    try:
        os.link(temporary, target)
    except FileExistsError:
        raise _exists(target) from None
    except OSError:  # a file system without hard links: check, then rename
        if target.exists():
            raise _exists(target) from None
        os.replace(temporary, target)


def write_atomically(
    path: str | os.PathLike[str], data: str | bytes, overwrite: bool = False
) -> Path:
    """Writes `data` (text is written as UTF-8) to `path` atomically and returns the path.

    Creates missing folders. Raises FileExistsError if `path` exists and `overwrite` is false;
    the existing file is then left as it was."""
    target = Path(path)
    if not isinstance(data, (str, bytes)):
        raise TypeError(f"{target}: the data must be str or bytes, got {type(data).__name__}")
    if target.exists() and not overwrite:
        raise _exists(target)
    payload = data.encode("utf-8") if isinstance(data, str) else data
    target.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(
        dir=target.parent, prefix=f".{target.name}.", suffix=".tmp"
    )
    try:
        with os.fdopen(handle, "wb") as out:
            out.write(payload)
            out.flush()
            os.fsync(out.fileno())
        os.chmod(temporary, 0o666 & ~_UMASK)  # mkstemp makes 0600; give the usual file mode
        if overwrite:
            os.replace(temporary, target)
        else:
            _place_new(temporary, target)
    finally:
        Path(temporary).unlink(missing_ok=True)  # gone after a rename; the spare after a link
    return target
