"""All-or-nothing outputs (issue 10): ``rehearse`` and ``check`` interrupted by SIGINT or SIGTERM at
random instants, or on a full disk, leave the earlier output complete or the new one complete,
never a mix, and no temporary file; other files in the folder are kept; two runs cannot write
into one folder at once; ``-o`` is never an input or a device."""

from __future__ import annotations

import contextlib
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gravcomp.cli import main
from gravcomp.pipeline.errors import Interrupted
from gravcomp.pipeline.files import StagedFolder, interrupt, reset_interrupts, run_interruptible
from tests.conftest import REPO

SHORT_KEYFRAMES = """duration_s,j1_deg,j2_deg,j3_deg,j4_deg,j5_deg,j6_deg,j7_deg,base_x_mm,base_z_mm,base_yaw_deg
0,0,0,90,180,-30,-90,0,0,0,0
6,-60,0,90,180,-30,-90,0,0,0,0
6,-60,0,60,160,-30,-90,0,0,0,0
"""
"""A 12 s campaign: long enough to interrupt at any stage, short enough to rehearse often."""

TEMPORARY = (".gravcomp-stage-", ".tmp", ".old-")


def _short(campaign_copy: Path) -> Path:
    (campaign_copy.parent / "keyframes.csv").write_text(SHORT_KEYFRAMES)
    return campaign_copy


def _state(folder: Path) -> dict[str, int]:
    """Every file under ``folder`` (relative path → inode), the lock and unrelated files aside."""
    return {str(p.relative_to(folder)): p.stat().st_ino for p in sorted(folder.rglob("*"))
            if p.is_file() and p.name not in (StagedFolder.LOCK, "keep.txt")}


def _temporaries(folder: Path) -> list[str]:
    return [str(p) for p in folder.rglob("*") if any(t in p.name for t in TEMPORARY)]


def _run(args: list[str], **kw) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.Popen([sys.executable, "-m", "gravcomp", *args], cwd=REPO, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)


def _complete(args: list[str]) -> None:
    proc = _run(args)
    _, err = proc.communicate(timeout=600)
    assert proc.returncode in (0, 1), err


def _assert_old_or_new(before: dict[str, int], after: dict[str, int]) -> bool:
    """``after`` is ``before`` unchanged, or a complete new output (the same files, every one
    replaced). Returns whether it is the new one."""
    if after == before:
        return False
    assert set(after) == set(before), f"files differ: {set(after) ^ set(before)}"
    kept = [p for p in after if after[p] == before[p]]
    assert not kept, f"a mix of two runs: {kept[:5]} kept, others replaced"
    return True


@pytest.mark.parametrize(("command", "controllers", "seed", "latest_s"), [
    pytest.param("rehearse", "mpc,pid", 10, 9.0, marks=pytest.mark.slow),
    pytest.param("rehearse", "mpc", 12, 7.0, marks=pytest.mark.slow),     # check/ written beside the loop
    pytest.param("check", None, 11, 2.5, marks=pytest.mark.slow)])
def test_signals_at_random_instants_leave_old_or_new(campaign_copy: Path, tmp_path: Path, command: str,
                                                     controllers: str | None, seed: int, latest_s: float) -> None:
    campaign = _short(campaign_copy)
    out = tmp_path / "out"
    args = [command, str(campaign), "-o", str(out)] + (["--controllers", controllers] if controllers else [])
    _complete(args)
    (out / "keep.txt").write_text("not ours\n")
    before = _state(out)
    assert before
    rng = random.Random(seed)
    instants = sorted(rng.uniform(0.5, latest_s) for _ in range(4))
    interrupted = 0
    for i, instant in enumerate(instants):
        sig = (signal.SIGINT, signal.SIGTERM)[i % 2]
        proc = _run(args)
        time.sleep(instant)
        with contextlib.suppress(ProcessLookupError):
            proc.send_signal(sig)
        _, err = proc.communicate(timeout=600)
        assert proc.returncode in (0, 1, 130, 143), err
        assert "Traceback" not in err, err
        after = _state(out)
        assert not _temporaries(out), _temporaries(out)
        assert not (out / StagedFolder.LOCK).exists()     # the lock goes with the run that held it
        assert (out / "keep.txt").read_text() == "not ours\n"
        new = _assert_old_or_new(before, after)
        if proc.returncode in (130, 143):
            interrupted += 1
            # replaced only when the signal came as the outputs were swapped in, and then it says so
            assert not new or "after its outputs were complete" in err, err
        before = after
    assert interrupted >= 2, "the signals came after the runs had finished: nothing was tested"


def test_a_second_run_into_the_same_folder_is_refused(campaign_copy: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    with StagedFolder(out):
        code = main(["rehearse", str(_short(campaign_copy)), "-o", str(out), "--controllers", "pid"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "another gravcomp run is writing into this folder" in err[0]
    assert not [p for p in out.iterdir() if p.name != StagedFolder.LOCK]


@pytest.mark.slow
def test_rehearse_keeps_other_files_and_removes_a_stale_run(campaign_copy: Path, tmp_path: Path) -> None:
    campaign = _short(campaign_copy)
    out = tmp_path / "out"
    assert main(["rehearse", str(campaign), "-o", str(out), "--controllers", "mpc,pid"]) in (0, 1)
    (out / "reference.csv").write_text("t_s\n")
    assert main(["rehearse", str(campaign), "-o", str(out), "--controllers", "mpc"]) in (0, 1)
    names = {p.name for p in out.iterdir()}
    assert "reference.csv" in names and "mpc" in names and "check" in names
    assert "pid" not in names            # the earlier run's pid/ would mix two runs
    assert not _temporaries(out)


def _with_full_disk(tmp_path: Path):
    """A real full disk: a small tmpfs when this process may mount one, else a file-size limit
    (the kernel refuses writes beyond it with EFBIG, as a full disk refuses them with ENOSPC)."""
    mnt = tmp_path / "disk"
    mnt.mkdir()
    if os.geteuid() == 0 and shutil.which("mount"):
        done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=24m", "tmpfs", str(mnt)], capture_output=True)
        if done.returncode == 0:
            return mnt, True
    return mnt, False


@pytest.mark.slow
def test_a_full_disk_leaves_the_earlier_output_and_no_temporary_file(campaign_copy: Path, tmp_path: Path) -> None:
    campaign = _short(campaign_copy)
    mnt, mounted = _with_full_disk(tmp_path)
    try:
        out = mnt / "out"
        args = ["rehearse", str(campaign), "-o", str(out), "--controllers", "mpc,pid"]
        _complete(args)
        before = _state(out)
        if mounted:   # fill the disk to within 200 kB
            free = shutil.disk_usage(mnt).free
            with open(mnt / "filler", "wb") as fh:
                fh.write(b"\0" * max(0, free - 200_000))
            proc = _run(args)
        else:
            import resource

            def limit() -> None:
                signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
                resource.setrlimit(resource.RLIMIT_FSIZE, (200_000, 200_000))

            proc = _run(args, preexec_fn=limit)
        _, err = proc.communicate(timeout=600)
        lines = err.strip().splitlines()
        assert proc.returncode == 2, err
        assert "Traceback" not in err and len(lines) == 1 and "nothing written" in lines[0], err
        assert _state(out) == before and not _temporaries(out)
        if mounted:
            (mnt / "filler").unlink()
            assert shutil.disk_usage(mnt).used < 200_000 + sum((out / p).stat().st_size for p in before) + 2**20
    finally:
        if mounted:
            subprocess.run(["umount", str(mnt)], capture_output=True)


def test_outputs_onto_inputs_or_devices_are_refused(campaign_copy: Path, tmp_path: Path, capsys) -> None:
    keyframes = campaign_copy.parent / "keyframes.csv"
    original = keyframes.read_bytes()
    assert main(["reference", str(campaign_copy), "-o", str(keyframes)]) == 2
    assert "would overwrite" in capsys.readouterr().err
    assert keyframes.read_bytes() == original
    assert main(["reference", str(campaign_copy), "-o", "/dev/null"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a regular file" in err[0]
    assert Path("/dev/null").is_char_device()
    assert main(["rehearse", str(campaign_copy), "-o", str(campaign_copy)]) == 2
    assert "a directory" in capsys.readouterr().err
    assert main(["place", str(campaign_copy), "--write", str(campaign_copy)]) == 2
    assert "would overwrite" in capsys.readouterr().err


def _swallowing_extension(_args: object) -> int:
    """What matplotlib's Agg renderer does when SIGINT lands inside it: the interrupt raised by the
    handler is cleared in C and another error is raised in its place."""
    with contextlib.suppress(Interrupted):
        interrupt(signal.SIGINT)
    raise ValueError("Invalid bounding box")


def test_an_error_raised_after_a_signal_is_that_interrupt() -> None:
    reset_interrupts()
    try:
        with pytest.raises(Interrupted) as caught:
            run_interruptible(_swallowing_extension, None)
        assert caught.value.signum == signal.SIGINT
    finally:
        reset_interrupts()


def test_an_error_without_a_signal_stays_itself() -> None:
    reset_interrupts()

    def broken(_args: object) -> int:
        raise ValueError("a real bug")

    with pytest.raises(ValueError, match="a real bug"):
        run_interruptible(broken, None)
    assert run_interruptible(lambda _args: 3.0, None) == 3


SIGNAL_TRIES = 40
"""How many times the signal-at-``mkstemp`` test repeats itself with an idle thread beside the main
one (without the clean-ups' guard, about one try in five left a stage: tried 200 times)."""


@pytest.mark.parametrize("idle_thread", [False, True])
def test_a_signal_as_a_temporary_file_or_the_stage_is_made_leaves_neither(tmp_path: Path,
                                                                           monkeypatch: pytest.MonkeyPatch,
                                                                           idle_thread: bool) -> None:
    """SIGTERM delivered the instant ``mkstemp`` or ``mkdtemp`` returns (the CLI's handler raises
    :class:`Interrupted`): the batch still deletes the file, the staged folder its stage and its
    lock. Before they held the signals there, a ``check`` interrupted in CI left a
    ``.schedule.png.*.tmp``. With another thread alive (a BLAS's or a pool's) the kernel may hand
    the signal to it, and the handler then runs in the main thread even where the main thread holds
    the signals, or as a clean-up begins: it must only be remembered there, and raised after."""
    import threading

    if not idle_thread:
        _signal_at_mkstemp(tmp_path, monkeypatch)
        return
    stop = threading.Event()
    idle = threading.Thread(target=stop.wait, daemon=True)
    idle.start()
    try:
        for k in range(SIGNAL_TRIES):
            (tmp_path / str(k)).mkdir()
            _signal_at_mkstemp(tmp_path / str(k), monkeypatch)
    finally:
        stop.set()
        idle.join()


def _signal_at_mkstemp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import tempfile

    from gravcomp.pipeline.files import AtomicBatch

    made_file, made_dir = tempfile.mkstemp, tempfile.mkdtemp

    def mkstemp(*args, **kwargs):
        out = made_file(*args, **kwargs)
        os.kill(os.getpid(), signal.SIGTERM)     # pending now; delivered as soon as it is not held
        return out

    def mkdtemp(*args, **kwargs):
        out = made_dir(*args, **kwargs)
        os.kill(os.getpid(), signal.SIGTERM)
        return out

    old = signal.signal(signal.SIGTERM, interrupt)
    try:
        monkeypatch.setattr(tempfile, "mkstemp", mkstemp)
        with pytest.raises(Interrupted), AtomicBatch() as batch:
            batch.open(tmp_path / "report.md").write("never\n")
        assert list(tmp_path.iterdir()) == []
        monkeypatch.setattr(tempfile, "mkstemp", made_file)
        monkeypatch.setattr(tempfile, "mkdtemp", mkdtemp)
        out = tmp_path / "out"
        with pytest.raises(Interrupted), StagedFolder(out):
            pass
        assert list(out.iterdir()) == []            # neither the stage nor the lock
    finally:
        signal.signal(signal.SIGTERM, old)
        reset_interrupts()


def test_a_signal_only_remembered_still_ends_the_command_as_interrupted(tmp_path: Path) -> None:
    """A signal that lands in a clean-up is only remembered there (the clean-up runs to its end);
    if no later step raises it, :func:`run_interruptible` does as the command ends: the exit is
    the signal's, not a success; and a remembered signal keeps a batch from swapping its files in."""
    from gravcomp.pipeline import files
    from gravcomp.pipeline.files import AtomicBatch

    def remembered_in_a_clean_up(args) -> int:
        files._received.append(signal.SIGTERM)      # as interrupt() does inside a clean-up
        return 0

    try:
        with pytest.raises(Interrupted):
            run_interruptible(remembered_in_a_clean_up, None)
        with pytest.raises(Interrupted), AtomicBatch() as batch:
            batch.open(tmp_path / "report.md").write("never\n")
        assert list(tmp_path.iterdir()) == []
    finally:
        reset_interrupts()
