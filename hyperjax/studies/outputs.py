"""Output folders and files: one guard for every subcommand that writes (lock, refuse, stage, swap).

``staged_output(path, ...)`` is the only way a subcommand writes its output. It

1. checks the target (a file where a folder should be, a parent that is a file, a parent
   that cannot be written, a full disk) and locks it (``FolderLock``: a second run into it
   fails at once, naming the holder);
2. refuses a target that already holds output of any kind unless ``overwrite`` (or, where
   the run has resumable units such as the sweep's chunks, ``resume``) is given;
3. yields a staging folder (or file), the sibling ``.NAME.hyperjax-partial``, into which the
   run writes everything: tables, report, plots, resolved config;
4. when the run returns, swaps the staging folder in with renames (the old output to
   ``.NAME.hyperjax-old``, the new one to NAME, the old one deleted), with SIGINT held.

An interrupted or failed run leaves the target exactly as it was. Its staging folder is kept
only where it holds finished units (``resume``: the next run with ``--resume`` continues from
them), and removed otherwise. A swap cut off between its two renames (kill -9, power loss) is
put right by the next run into the same target. Every failure is an OutputFolderError (exit
status 2) that says what happened to the target and what to do; a Ctrl-C is re-raised as
OutputInterrupted, whose message says the same.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import signal
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from hyperjax.errors import OutputFolderError, OutputInterrupted
from hyperjax.studies.io import FolderLock, write_probe

_PARTIAL = ".hyperjax-partial"
_OLD = ".hyperjax-old"
_LEGACY_LOCK = ".hyperjax.lock"  # the lock file inside the folder, before locks moved beside it


@dataclass(frozen=True)
class Units:
    """Resumable units of a run: files ``pattern`` in the subfolder ``folder`` of the output."""

    folder: str  # "chunks"
    pattern: str  # "c*-*.csv"


def sibling(target: Path, suffix: str) -> Path:
    """Return ``.NAME<suffix>`` beside ``target``."""
    return target.parent / f".{target.name}{suffix}"


def _target(path: str | Path) -> Path:
    """The absolute target (a symlink followed: the folder it names is the one swapped)."""
    out = Path(os.path.abspath(Path(path).expanduser()))
    if out.is_symlink():
        out = out.resolve()
    if out.name in ("", ".", ".."):
        raise OutputFolderError(f"--out {path}: give a folder name, not the root of the disk")
    return out


def _check_writable(out: Path, is_file: bool) -> None:
    """Raise OutputFolderError unless ``out`` can be created and its parent written."""
    what = "--out"
    if out.exists() and not is_file and not out.is_dir():
        raise OutputFolderError(f"{what} {out}: is a file, not a folder; choose another --out")
    if is_file and out.is_dir():
        raise OutputFolderError(f"{what} {out}: is a folder, not a file; give a file path")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise OutputFolderError(
            f"{what} {out}: a parent of it is a file, not a folder; choose another --out"
        ) from None
    except OSError as exc:
        raise OutputFolderError(
            f"{what} {out}: cannot create its folder ({exc.strerror or exc}); choose another --out"
        ) from None
    why = write_probe(out.parent)
    if why is not None:
        raise OutputFolderError(
            f"{what} {out}: cannot write there ({why}): the output is staged in {out.parent} "
            "and swapped in at the end; free space, make that folder writable or choose "
            "another --out"
        )


def _holdings(out: Path, is_file: bool) -> list[str]:
    """What ``out`` holds: its entries (folders marked with a slash); [] for nothing."""
    if is_file:
        return [out.name] if out.exists() else []
    if not out.is_dir():
        return []
    names = sorted(p.name + ("/" if p.is_dir() else "") for p in out.iterdir())
    return [n for n in names if n != _LEGACY_LOCK]


def _count_units(folder: Path, units: Units | None) -> int:
    if units is None or not (folder / units.folder).is_dir():
        return 0
    return sum(p.is_file() for p in (folder / units.folder).glob(units.pattern))


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    else:
        path.unlink(missing_ok=True)


def _recover(out: Path, log) -> None:
    """Finish or undo a swap cut off by kill -9: the old output back if the new one is missing."""
    old = sibling(out, _OLD)
    if not old.exists() and not old.is_symlink():
        return
    if out.exists():
        _remove(old)  # the new output was in place: only the clean-up was left
    else:
        os.rename(old, out)
        log(f"restored {out} from {old}, left by a run stopped in the middle of its swap")


def _seed(stage: Path, out: Path, units: Units) -> int:
    """Link the finished units of a completed run (``out/chunks``) into a new staging folder."""
    source = out / units.folder
    if not source.exists():
        return 0
    if not source.is_dir():
        raise OutputFolderError(
            f"{source}: is a file, not a folder of {units.folder}; nothing can be resumed "
            "from it: rerun with --overwrite instead of --resume"
        )
    (stage / units.folder).mkdir(parents=True, exist_ok=True)
    count = 0
    for path in sorted(source.iterdir()):
        if not path.is_file():  # a folder named like a unit is not one: it is recomputed
            continue
        target = stage / units.folder / path.name
        try:
            os.link(path, target)  # files are only ever replaced by rename, never edited
        except OSError:
            shutil.copy2(path, target)
        count += path.match(units.pattern)
    return count


@contextlib.contextmanager
def _sigint_held():
    """Block SIGINT in this thread (a Ctrl-C waits until the block is left)."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    held = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, held)


def _fsync_dir(folder: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _swap(stage: Path, out: Path) -> None:
    """Put ``stage`` in the place of ``out`` (the old output is deleted once the new is in)."""
    if not stage.is_dir():  # one file: renamed over the old one
        if stage.exists():
            os.replace(stage, out)
        return
    old = sibling(out, _OLD)
    if out.is_dir() and not any(out.iterdir()):
        out.rmdir()  # an empty folder holds nothing worth keeping aside
    if out.exists():
        os.rename(out, old)
    os.rename(stage, out)
    _fsync_dir(out.parent)
    if old.exists():
        _remove(old)


def _default_log(msg: str) -> None:
    print(f"[hyperjax] {msg}", file=sys.stderr, flush=True)


def _os_message(exc: OSError) -> str:
    where = f"{exc.filename}: " if exc.filename else ""
    if exc.errno == errno.ENOSPC:
        fix = "free some space"
    elif exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
        fix = "make the folder writable or choose another --out"
    elif exc.errno == errno.EFBIG:
        fix = "the file system refuses files this large: choose another --out"
    else:
        fix = "remove what is in the way or choose another --out"
    return f"{where}{exc.strerror or exc}; {fix}"


@contextlib.contextmanager
def staged_output(
    path: str | Path,
    *,
    overwrite: bool = False,
    resume: bool = False,
    units: Units | None = None,
    is_file: bool = False,
    log=None,
) -> Iterator[Path]:
    """Lock ``path``, refuse it if it holds output, yield a staging path, swap it in at the end.

    Args:
        path: the output folder (or file, ``is_file=True``).
        overwrite: replace what ``path`` holds (only once the run has finished).
        resume: continue an interrupted run from its finished units, else reuse the units of
            the completed run in ``path``; the rest of the output is replaced at the end.
        units: the run's resumable units (None: the run cannot be resumed).
        is_file: the output is one file (bench): staged beside it, with the old one copied in
            first when ``overwrite`` so that the writer may merge into it.
        log: where notes go (default: stderr).
    Yields:
        the staging folder (or file) to write into, empty unless resuming.
    Raises:
        OutputFolderError: the target cannot be used, holds output, or a write failed.
        OutputInterrupted: a Ctrl-C during the run; the message says what is where.

    Example:
        >>> with staged_output("results/mine", overwrite=True) as stage:  # doctest: +SKIP
        ...     write_atomic(stage / "report.md", text)
    """
    log = log or _default_log
    if resume and units is None:
        raise ValueError("resume needs resumable units")
    out = _target(path)
    _check_writable(out, is_file)
    stage = sibling(out, _PARTIAL)
    lock = FolderLock(out)
    if not (lock.path.exists() or overwrite or resume) and _holdings(out, is_file):
        _prepare(out, stage, overwrite, resume, units, is_file, log)  # refused, creating no lock
    with lock:
        try:
            _recover(out, log)
            stage = _prepare(out, stage, overwrite, resume, units, is_file, log)
        except OSError as exc:
            raise OutputFolderError(f"--out {out}: {_os_message(exc)}") from None
        try:
            yield stage
        except KeyboardInterrupt:
            raise OutputInterrupted(_abandon(out, stage, units)) from None
        except OSError as exc:
            raise OutputFolderError(
                f"writing the output failed: {_os_message(exc)}. {_abandon(out, stage, units)}"
            ) from None
        except BaseException:
            _abandon(out, stage, units)
            raise
        try:
            with _sigint_held():
                _swap(stage, out)
        except OSError as exc:
            raise OutputFolderError(
                f"{out}: the finished output could not be moved in from {stage} "
                f"({_os_message(exc)}); it is complete there"
            ) from None
        except KeyboardInterrupt:  # the Ctrl-C held during the swap
            raise OutputInterrupted(f"the run had finished: {out} holds its new output") from None


def _prepare(out, stage, overwrite, resume, units, is_file, log) -> Path:
    """Refuse a used target without the flag that allows it; return the prepared staging path."""
    holds = _holdings(out, is_file)
    kept = _count_units(stage, units) if stage.is_dir() else 0
    flags = "--overwrite to replace it"
    if units is not None:
        flags = f"--resume to reuse its finished {units.folder} and replace the rest, or {flags}"
    if not (overwrite or resume):
        if holds:
            more = f" and {len(holds) - 4} more" if len(holds) > 4 else ""
            listed = ", ".join(holds[:4]) + more
            left = (
                f"; an interrupted run also left its {kept} finished {units.folder} in {stage}"
                if kept
                else ""
            )
            raise OutputFolderError(
                f"{out} already holds output ({listed}){left}; nothing was changed. Rerun "
                f"with {flags}, or choose another --out"
            )
        if kept:
            raise OutputFolderError(
                f"{stage} holds {kept} finished {units.folder} of an interrupted run into {out}; "
                f"nothing was changed. Rerun with --resume to continue from them, or with "
                "--overwrite to discard them"
            )
    if resume and kept:
        log(f"resume: continuing the interrupted run in {stage} ({kept} {units.folder})")
        return stage
    if stage.exists() or stage.is_symlink():
        _remove(stage)
    if is_file:
        if overwrite and out.exists():
            shutil.copy2(out, stage)  # the writer may keep parts of it (bench's sections)
        return stage
    stage.mkdir()
    if resume:
        seeded = _seed(stage, out, units)
        if seeded:
            log(f"resume: {seeded} {units.folder} of the run in {out} linked into {stage}")
    return stage


def _abandon(out: Path, stage: Path, units: Units | None) -> str:
    """Clean up after a run that did not finish; return what became of the output."""
    kept = _count_units(stage, units) if stage.is_dir() else 0
    if not kept:
        with contextlib.suppress(OSError):
            _remove(stage)
    said = f"{out} is as it was before this run"
    if kept:
        return (
            f"{said}; its {kept} finished {units.folder} are kept in {stage}: rerun the same "
            "command with --resume to continue from them"
        )
    return f"{said}, and nothing of this run was kept: rerun the same command to start again"


__all__ = ["OutputInterrupted", "Units", "sibling", "staged_output"]
