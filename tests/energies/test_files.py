"""energies.files.write_atomically: text or bytes, never a silent replace, the usual file mode.
What a failure midway leaves behind is fuzzed for it and every writer in tests/test_fuzz_writers.py.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from energies.files import write_atomically


def test_it_writes_text_or_bytes_and_never_replaces_silently(tmp_path: Path) -> None:
    target = tmp_path / "blob.bin"
    payload = bytes(range(256)) * 3
    assert write_atomically(target, payload) == target
    assert target.read_bytes() == payload
    with pytest.raises(FileExistsError, match="blob.bin: exists; pass overwrite=True"):
        write_atomically(target, "text")
    assert target.read_bytes() == payload
    write_atomically(target, "tëxt\n", overwrite=True)
    assert target.read_bytes() == "tëxt\n".encode()  # UTF-8 whatever the locale
    assert [p.name for p in tmp_path.iterdir()] == ["blob.bin"]  # no temporary left behind


def test_a_file_that_appears_while_writing_is_kept(tmp_path: Path, monkeypatch) -> None:
    """Without overwrite the last step is a hard link, which fails if the name was taken after
    the first check (another writer): that writer's file stays and no temporary is left."""
    target = tmp_path / "guidance.json"
    fsync = os.fsync

    def and_meanwhile(fd: int) -> None:
        fsync(fd)
        target.write_text("theirs")

    monkeypatch.setattr(os, "fsync", and_meanwhile)
    with pytest.raises(FileExistsError, match="guidance.json: exists"):
        write_atomically(target, "ours")
    assert target.read_text() == "theirs"
    assert [p.name for p in tmp_path.iterdir()] == ["guidance.json"]


def test_it_creates_folders_and_gives_the_umask_mode(tmp_path: Path) -> None:
    """Not mkstemp's 0600: a saved config is readable as any other file the user writes."""
    mask = os.umask(0o022)
    os.umask(mask)
    target = write_atomically(tmp_path / "a" / "b" / "notes.txt", "x")
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~mask
