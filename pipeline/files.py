"""Atomic file output and content hashes.

Every file gravcomp writes goes through :func:`atomic_write_text` or :func:`atomic_writer`: it is
written to a temporary file in the destination directory and renamed over the destination only
when complete, so a failure never leaves a half-written file and never damages an earlier output.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO

from pipeline.errors import InputError


def sha256_file(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_writer(path: str | Path, mode: str = "w") -> Iterator[IO]:
    """Open a temporary file beside ``path``; rename it onto ``path`` if the block succeeds.

    Raises:
        InputError: the destination directory does not exist or cannot be written.
    """
    with AtomicBatch() as batch:
        yield batch.open(path, mode)


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (temporary file, then rename)."""
    with atomic_writer(path, "w") as fh:
        fh.write(text)


class AtomicBatch:
    """Several output files that appear together or not at all.

    ``batch.open(path, mode)`` returns a temporary file beside ``path``; when the ``with`` block
    ends without an exception every temporary file is renamed onto its destination, otherwise all
    are deleted and no destination is touched.
    """

    def __init__(self) -> None:
        self._pending: list[tuple[str, Path, IO]] = []

    def __enter__(self) -> AtomicBatch:
        return self

    def open(self, path: str | Path, mode: str = "w", suffix: str = ".tmp") -> IO:
        dest = Path(path)
        directory = dest.parent if str(dest.parent) else Path(".")
        if not directory.is_dir():
            raise InputError(dest, "", f"output directory {directory} does not exist")
        try:
            fd, tmp = tempfile.mkstemp(prefix=f".{dest.name}.", suffix=suffix, dir=directory)
            os.chmod(tmp, 0o666 & ~_umask())
        except OSError as exc:
            raise InputError(dest, "", f"cannot write to directory {directory} ({exc.strerror})") from exc
        fh = os.fdopen(fd, mode, newline="" if "b" not in mode else None)
        self._pending.append((tmp, dest, fh))
        return fh

    def path(self, path: str | Path) -> Path:
        """A temporary file's path beside ``path`` (same extension), for writers that want a name."""
        fh = self.open(path, "wb", suffix=".tmp" + Path(path).suffix)
        fh.close()
        return Path(self._pending[-1][0])

    def __exit__(self, exc_type, exc, tb) -> None:
        for _, _, fh in self._pending:
            fh.close()
        if exc_type is None:
            for tmp, dest, _ in self._pending:
                os.replace(tmp, dest)
        else:
            for tmp, _, _ in self._pending:
                with contextlib.suppress(OSError):
                    os.unlink(tmp)
        self._pending.clear()


def write_outputs(out_dir: Path, texts: dict[str, str], figures: dict[str, object], dpi: int = 100) -> None:
    """Write text files and matplotlib figures (as PNG) into ``out_dir``, all or none; the
    figures are closed afterwards either way."""
    import matplotlib.pyplot as plt

    try:
        with AtomicBatch() as batch:
            for name, text in texts.items():
                batch.open(out_dir / name).write(text)
            for name, fig in figures.items():
                fig.savefig(batch.open(out_dir / name, "wb"), format="png", dpi=dpi)
    finally:
        for fig in figures.values():
            plt.close(fig)
