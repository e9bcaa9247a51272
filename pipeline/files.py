"""Atomic file output and content hashes.

Every file gravcomp writes goes through :class:`AtomicBatch` (or :func:`atomic_write_text`): it is
written to a temporary file in the destination directory and renamed over the destination only
when complete, so a failure never leaves a half-written file and never damages an earlier output.
A command that writes several entries of a folder (``rehearse``) builds them in a
:class:`StagedFolder` and swaps them in together. JSON goes through :func:`json_text` (strictly
valid, no ``NaN``); inputs are checked by :func:`check_file` (a regular file of bounded size).
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import io
import json
import math
import os
import shutil
import signal
import stat
import tempfile
import threading
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from types import CodeType, FrameType
from typing import IO, TYPE_CHECKING, Any

import numpy as np

from gravcomp.pipeline.errors import InputError, Interrupted, OutputError

if TYPE_CHECKING:
    from matplotlib.figure import Figure

_received: list[int] = []
"""The signals received since :func:`reset_interrupts` (an interrupt raised inside a finaliser or a
weak-reference callback is swallowed by Python; this remembers it)."""


_holding = 0
"""How many :func:`held_signals` blocks the main thread is in."""


_CLEANUP: set[CodeType] = set()
"""The code of the outputs' clean-ups (a batch's and a staged folder's ``__exit__``): an interrupt
that lands in one, even as it begins (outside any :func:`held_signals`), is remembered, not raised,
so that the clean-up runs to its end."""


def interrupt(signum: int, frame: FrameType | None = None) -> None:
    """The CLI's handler of SIGINT and SIGTERM: remember the signal and raise :class:`Interrupted`;
    inside :func:`held_signals` (the block raises it as it ends) or a clean-up (:data:`_CLEANUP`,
    which raises it when it has finished) only remember it."""
    _received.append(signum)
    if _holding or _in_cleanup(frame):
        return
    raise Interrupted(signum)


def _in_cleanup(frame: FrameType | None) -> bool:
    while frame is not None:
        if frame.f_code in _CLEANUP:
            return True
        frame = frame.f_back
    return False


def check_interrupt() -> None:
    """Raise :class:`Interrupted` if a signal came, even one whose exception was swallowed: called
    before any output is swapped in, so an interrupted run never replaces an earlier output."""
    if _received:
        raise Interrupted(_received[0])


def run_interruptible(func: Callable[[Any], object], args: Any) -> int:
    """``int(func(args))``, with any exception raised after a signal came turned into that
    signal's :class:`Interrupted`: a C extension can swallow the interrupt raised inside it and
    raise its own error instead (matplotlib's Agg renderer answers with ``ValueError: Invalid
    bounding box`` when SIGINT lands mid-draw), which must not reach the user as a traceback."""
    try:
        code = int(func(args))   # type: ignore[call-overload]
    except Exception:
        if _received:
            raise Interrupted(_received[0]) from None
        raise
    check_interrupt()      # one only remembered (in a clean-up, after the last swap): still the signal's exit
    return code


def reset_interrupts() -> None:
    """Forget earlier signals and outputs (the start of a command)."""
    _received.clear()
    _swapped.clear()


_swapped: list[Path] = []
"""The outputs swapped in since :func:`reset_interrupts`."""


def swapped() -> list[Path]:
    """The outputs this command has swapped in (complete) so far."""
    return list(_swapped)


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
    ends without an exception every temporary file is closed (a full disk shows here) and then
    renamed onto its destination with SIGINT and SIGTERM held back, so the renames are not split
    by an interrupt; a rename that fails puts back what was there. On any exception (an interrupt
    included) every temporary file is deleted and no destination is touched.

    Raises:
        OutputError: a file could not be written or closed (its error named), or a destination
            exists and is not a regular file.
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
        refuse_special(dest)
        if dest.is_dir():   # a file's rename would move the folder aside and delete it
            raise InputError(dest, "", "a file to write, not an existing directory (it is left as it is)")
        # signals held from the temporary file's creation until it is listed: one that came in
        # between would leave a file no one deletes
        with held_signals():
            try:
                fd, tmp = tempfile.mkstemp(prefix=f".{dest.name}.", suffix=suffix, dir=directory)
            except OSError as exc:
                raise InputError(dest, "", f"cannot write to directory {directory} ({exc.strerror})") from exc
            fh = os.fdopen(fd, mode, newline="" if "b" not in mode else None)
            self._pending.append((tmp, dest, fh))
        try:
            os.chmod(tmp, 0o666 & ~_umask())
        except OSError as exc:
            raise InputError(dest, "", f"cannot write to directory {directory} ({exc.strerror})") from exc
        return fh

    def path(self, path: str | Path) -> Path:
        """A temporary file's path beside ``path`` (same extension), for writers that want a name."""
        fh = self.open(path, "wb", suffix=".tmp" + Path(path).suffix)
        fh.close()
        return Path(self._pending[-1][0])

    def _discard(self) -> None:
        with held_signals():
            self._discard_now()

    def _discard_now(self) -> None:
        for tmp, _, fh in self._pending:
            with contextlib.suppress(OSError, ValueError):
                fh.close()
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        self._pending.clear()

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            self._discard()
            return
        try:       # an interrupt that lands here is remembered, and raised before anything is swapped in
            for _, dest, fh in self._pending:
                try:
                    fh.close()
                except OSError as err:
                    raise OutputError(dest, f"cannot be written ({err.strerror or err})") from None
            with held_signals():
                check_interrupt()     # inside the held block: none can come between it and the swap
                swap_in([(Path(tmp), dest) for tmp, dest, _ in self._pending])
        finally:
            self._discard()


def swap_in(moves: list[tuple[Path, Path]]) -> None:
    """Rename each source onto its destination (files or directories); if one rename fails, the
    earlier ones are undone and the destinations are as they were.

    Raises:
        OutputError: a rename failed (its destination named).
    """
    done: list[tuple[Path, Path, Path | None]] = []     # (source, destination, what was there moved aside)
    aside = None
    try:
        for src, dest in moves:
            aside = None
            if os.path.lexists(dest):
                aside = dest.with_name(f".{dest.name}.old-{os.getpid()}")
                _remove(aside)
                try:
                    if not dest.is_file() or dest.is_symlink():
                        raise IsADirectoryError
                    os.link(dest, aside)          # the old file stays in place until replaced at once
                except OSError:
                    os.rename(dest, aside)        # a folder (or no hard links): moved aside, then replaced
            os.replace(src, dest)
            done.append((src, dest, aside))
    except OSError as err:
        failed = dest
        if aside is not None:
            with contextlib.suppress(OSError):
                if os.path.lexists(dest) and not dest.is_dir():
                    _remove(aside)                # the link of a file never moved: nothing to undo
                else:
                    os.rename(aside, dest)
        for src, dest, aside in reversed(done):
            with contextlib.suppress(OSError):
                if aside is not None and not dest.is_dir():
                    os.replace(aside, dest)       # the old file back over the new one
                else:
                    os.replace(dest, src)
                    if aside is not None:
                        os.rename(aside, dest)
        raise OutputError(failed, f"cannot be replaced ({err.strerror or err})") from None
    for _, dest, aside in done:
        _swapped.append(dest)
        if aside is not None:
            _remove(aside)


def _remove(path: Path) -> None:
    """Delete a file or a directory tree if it exists."""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        with contextlib.suppress(FileNotFoundError, OSError):
            path.unlink()


@contextlib.contextmanager
def held_signals() -> Iterator[None]:
    """Hold SIGINT and SIGTERM back while the block runs (they are delivered after it).

    The main thread blocks them; a signal the kernel hands to another thread (any thread that does
    not block it: a BLAS or a process pool's helper thread) still runs :func:`interrupt` in the
    main thread inside the block, which then only remembers it, and the block raises it as it
    ends."""
    global _holding
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held = {signal.SIGINT, signal.SIGTERM}
    before = len(_received)
    _holding += 1          # first: a signal handled as the mask is set (CPython checks there) is only remembered
    old = None
    try:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, held)
        yield
    finally:
        _holding -= 1
        if old is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)   # a signal the mask held is delivered here
    if not _holding and len(_received) > before:
        raise Interrupted(_received[before])


def refuse_special(dest: Path) -> None:
    """A destination that exists must be a regular file (or a directory, for a folder output):
    writing onto a device, a FIFO or a socket would replace it by a file.

    Raises:
        OutputError: it is something else.
    """
    try:
        mode = os.lstat(dest).st_mode
    except FileNotFoundError:
        return
    except OSError as err:
        raise OutputError(dest, f"cannot be examined ({err.strerror})") from None
    if not (stat.S_ISREG(mode) or stat.S_ISDIR(mode) or stat.S_ISLNK(mode)):
        raise OutputError(dest, "exists and is not a regular file; refusing to replace it")


def refuse_inputs(outputs: list[Path], inputs: list[Path], where: tuple[str, str] = ("output", "path")) -> None:
    """No output may be, or contain, one of the run's inputs.

    Raises:
        InputError: an output is an input, at ``where`` (the command passes its ``-o``).
    """
    resolved_inputs = [_resolved(p) for p in inputs]
    for out in outputs:
        target = _resolved(out)
        for given, inp in zip(inputs, resolved_inputs, strict=True):
            if inp == target or target in inp.parents:
                raise InputError(*where, f"an output that is not one of the inputs: {out} would "
                                 f"overwrite {given}")


def _resolved(path: Path) -> Path:
    try:
        return Path(os.path.realpath(path))
    except (OSError, RuntimeError):
        return Path(os.path.abspath(path))


def check_file(path: Path, what: str, max_bytes: int) -> None:
    """An input file must exist, be a regular file and be at most ``max_bytes`` long.

    Raises:
        InputError: it is missing, is a directory, a device or a FIFO, or is too large.
    """
    try:
        info = os.stat(path)
    except FileNotFoundError:
        raise InputError(path, "", f"{what} does not exist") from None
    except (OSError, RuntimeError) as err:
        raise InputError(path, "", f"{what} cannot be read ({getattr(err, 'strerror', None) or err})") from None
    if not stat.S_ISREG(info.st_mode):
        raise InputError(path, "", f"{what} must be a regular file")
    if info.st_size > max_bytes:
        raise InputError(path, "", f"{what} of at most {max_bytes / 1024**2:.0f} MiB, got "
                         f"{info.st_size / 1024**2:.0f} MiB")


def json_text(data: object, where: str | Path) -> str:
    """``data`` as strictly valid JSON (indented, newline-terminated): a value that is not finite
    is an error, never a bare ``NaN``.

    Raises:
        OutputError: a value is not finite (its key path named).
    """
    bad = _non_finite(data, "")
    if bad is not None:
        raise OutputError(where, f"value {bad} is not finite; nothing was written")
    return json.dumps(data, indent=2, allow_nan=False) + "\n"


def finite_or_raise(table: np.ndarray, columns: list[str], where: str | Path) -> None:
    """A numeric table (rows, columns) about to be written must be finite.

    Raises:
        OutputError: a cell is not finite (its row and column named).
    """
    bad = np.argwhere(~np.isfinite(table))
    if bad.size:
        r, c = bad[0]
        raise OutputError(where, f"row {r + 2}, column {columns[c]!r} is not finite ({len(bad)} such cells); "
                          "nothing was written")


def _non_finite(data: object, key: str) -> str | None:
    if isinstance(data, float) and not math.isfinite(data):
        return key or "(top level)"
    if isinstance(data, dict):
        for k, v in data.items():
            found = _non_finite(v, f"{key}.{k}" if key else str(k))
            if found is not None:
                return found
    if isinstance(data, list | tuple):
        for i, v in enumerate(data):
            found = _non_finite(v, f"{key}[{i}]")
            if found is not None:
                return found
    return None


class StagedFolder:
    """A command's entries in an output folder, replaced all together or not at all.

    The entries (files and folders directly in ``folder``) are built in a temporary folder beside
    them, ``folder/.gravcomp-stage-XXXX``; :meth:`commit` swaps them in (SIGINT and SIGTERM held
    back; a failed rename undoes the earlier ones) and deletes the ``stale`` entries of an earlier
    run that this one did not make, so the folder never mixes two runs. Files of the folder that
    are not entries (a ``reference.csv``) are never touched. A lock file, ``folder/.gravcomp.lock``,
    keeps a second run out while one is writing (removed, still held, when the run ends; a run that
    locked a file since removed refuses too). On every exit path the temporary folder is deleted.

    Raises (on entering):
        OutputError: another run holds the lock, or the folder cannot be made.
    """

    LOCK = ".gravcomp.lock"

    def __init__(self, folder: Path, stale: tuple[str, ...] = ()) -> None:
        self.folder = Path(folder)
        self.stale = stale
        self.stage: Path | None = None
        self._lock: IO | None = None

    def __enter__(self) -> StagedFolder:
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            self._lock = open(self.folder / self.LOCK, "a")
        except OSError as err:
            raise OutputError(self.folder, f"cannot be made or written ({err.strerror})") from None
        try:
            fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
            # the holder before us may have removed the file after we opened it: ours must be the one there
            if os.stat(self.folder / self.LOCK).st_ino != os.fstat(self._lock.fileno()).st_ino:
                raise BlockingIOError
        except OSError:
            self._lock.close()
            self._lock = None
            raise OutputError(self.folder, "another gravcomp run is writing into this folder (its lock "
                              f"{self.LOCK} is held); nothing written") from None
        try:
            for stale in self.folder.glob(".gravcomp-stage-*"):   # a run killed outright (SIGKILL) left it
                shutil.rmtree(stale, ignore_errors=True)
            with held_signals():   # the stage recorded as it is made: a signal then cannot orphan it
                self.stage = Path(tempfile.mkdtemp(prefix=".gravcomp-stage-", dir=self.folder))
        except OSError as err:
            self._close()
            raise OutputError(self.folder, f"cannot be written ({err.strerror})") from None
        except BaseException:      # a signal before the block began: the lock and the stage go with it
            self._close()
            raise
        return self

    def path(self, name: str) -> Path:
        """Where to build the entry ``name`` (a file or a folder) [inside the temporary folder]."""
        if self.stage is None:
            raise RuntimeError("StagedFolder used outside its with block")
        return self.stage / name

    def commit(self) -> None:
        """Swap every built entry in and delete the stale ones."""
        if self.stage is None:
            raise RuntimeError("StagedFolder used outside its with block")
        built = sorted(p.name for p in self.stage.iterdir())
        for name in built:
            refuse_special(self.folder / name)
        with held_signals():
            check_interrupt()     # inside the held block: none can come between it and the swap
            swap_in([(self.stage / name, self.folder / name) for name in built])
            for name in self.stale:
                if name not in built:
                    _remove(self.folder / name)

    def __exit__(self, exc_type, exc, tb) -> None:
        self._close()
        if exc_type is None:
            check_interrupt()      # one that landed here, remembered until the release was done

    def _close(self) -> None:
        """The stage and the lock released, signals held back meanwhile."""
        with held_signals():
            self._release()

    def _release(self) -> None:
        if self.stage is not None:
            shutil.rmtree(self.stage, ignore_errors=True)
            self.stage = None
        if self._lock is not None:
            with contextlib.suppress(OSError):
                os.unlink(self.folder / self.LOCK)      # removed while still held: no run finds it stale
                fcntl.flock(self._lock, fcntl.LOCK_UN)
            self._lock.close()
            self._lock = None


_CLEANUP.update({AtomicBatch.__exit__.__code__, AtomicBatch._discard.__code__, StagedFolder.__exit__.__code__,
                 StagedFolder._close.__code__})


CSV_BLOCK_ROWS = 4096
""":func:`csv_lines` formats this many rows by one ``%`` (a few MB of text at a time)."""


def csv_lines(table: np.ndarray, fmt: str) -> list[str]:
    """Each row of ``table`` (K, C) as its cells in ``fmt`` (one ``%`` spec for every cell),
    comma-separated: the lines ``np.savetxt(..., delimiter=",", fmt=fmt)`` writes (its
    ``fmt % tuple(row)`` per row), formatted :data:`CSV_BLOCK_ROWS` rows at a time by one ``%`` each
    instead of a Python call per row. A column whose every cell is the same number, sign of zero
    included (a fixed base, a planar arm's y, offsets without a plan), is formatted once and
    written into the rows' template (9 of the default reference's 41 columns)."""
    table = np.asarray(table, dtype=float)
    if table.shape[0] == 0:
        return []
    first = table[0]
    same = (table == first).all(axis=0) & (np.signbit(table) == np.signbit(first)).all(axis=0)
    row = ",".join((fmt % first[j]).replace("%", "%%") if same[j] else fmt for j in range(table.shape[1]))
    varying = table[:, ~same]
    lines: list[str] = []
    for start in range(0, table.shape[0], CSV_BLOCK_ROWS):
        block = varying[start:start + CSV_BLOCK_ROWS]
        count = min(CSV_BLOCK_ROWS, table.shape[0] - start)
        lines += ("\n".join([row] * count) % tuple(block.ravel().tolist())).split("\n")
    return lines


def load_figures() -> None:
    """Import matplotlib with its Agg backend, and pyplot (0.5 s here): what every figure function
    imports first, done ahead where it can overlap other work (``gravcomp rehearse``'s workers
    warm up with it: :mod:`gravcomp.mpc.workers`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot


PNG_COMPRESS_LEVEL = 1
"""zlib level of the PNG figures: the same pixels (PNG is lossless) in 40 % of level 6's encoding time
(PIL's default), for files about 15 % larger."""


def png_bytes(fig: Figure, dpi: int = 100) -> bytes:
    """``fig`` as PNG bytes at ``dpi`` (:data:`PNG_COMPRESS_LEVEL`), drawn once.

    A figure laid out by ``tight_layout()`` keeps a placeholder layout engine, and ``savefig``
    draws a figure with any engine twice (the first draw only lays it out, which the placeholder
    does not do): without the placeholder the same bytes come out in about 60 % of the time. A real
    engine (constrained layout) is kept, and the rcParams that would install one are held off."""
    import matplotlib
    from matplotlib.layout_engine import PlaceHolderLayoutEngine

    if isinstance(fig.get_layout_engine(), PlaceHolderLayoutEngine):
        with matplotlib.rc_context({"figure.autolayout": False, "figure.constrained_layout.use": False}):
            fig.set_layout_engine(None)
    out = io.BytesIO()
    fig.savefig(out, format="png", dpi=dpi, pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})
    return out.getvalue()


def pngs(figures: Mapping[str, Figure], dpi: int = 100) -> dict[str, bytes]:
    """Each of ``figures`` as PNG bytes at ``dpi`` (:func:`png_bytes`), by name; the figures are
    closed afterwards either way (what a figure drawn ahead of its report needs: ``gravcomp
    check`` draws those that do not depend on the plan beside the plan's QP)."""
    import matplotlib.pyplot as plt

    try:
        return {name: png_bytes(fig, dpi) for name, fig in figures.items()}
    finally:
        for fig in figures.values():
            plt.close(fig)


def given_images(images: Mapping[str, bytes] | None, groups: Sequence[Sequence[str]]) -> dict[str, bytes]:
    """``images`` (figures drawn ahead, by name) checked against the figures a report may take
    drawn: each of ``groups`` given whole or not at all, and no other name (ValueError: a caller's
    mistake, not the user's)."""
    drawn = dict(images or {})
    known = {name for group in groups for name in group}
    unknown = sorted(drawn.keys() - known)
    partial = [group for group in groups if drawn.keys() & set(group) and not set(group) <= drawn.keys()]
    if unknown or partial:
        raise ValueError(f"images: figures drawn ahead must be whole groups of {list(map(list, groups))}; "
                         f"got {sorted(drawn)}")
    return drawn


def write_outputs(out_dir: Path, texts: dict[str, str], figures: Mapping[str, Figure], dpi: int = 100,
                  images: Mapping[str, bytes] | None = None) -> None:
    """Write text files, matplotlib figures (as PNG, :func:`png_bytes`) and already rendered
    ``images`` (bytes) into ``out_dir``, all or none; the figures are closed afterwards either way."""
    import matplotlib.pyplot as plt

    try:
        with AtomicBatch() as batch:
            for name, text in texts.items():
                batch.open(out_dir / name).write(text)
            for name, fig in figures.items():
                batch.open(out_dir / name, "wb").write(png_bytes(fig, dpi))
            for name, data in (images or {}).items():
                batch.open(out_dir / name, "wb").write(data)
    finally:
        for fig in figures.values():
            plt.close(fig)
