"""Files: atomic writes and the CSV tables hyperjax writes and reads back.

Every result file is written atomically (a temporary file in the same folder, flushed, renamed
over the target), so a reader or a crash never sees half a file. CSV floats round-trip exactly.
"""

from __future__ import annotations

import datetime as _dt
import errno
import fcntl
import hashlib
import json
import os
import socket
import sys
import tempfile
from pathlib import Path

import pandas as pd

from hyperjax.errors import OutputFolderError

# Columns whose type pandas cannot infer from the text alone.
NULLABLE_INT_COLUMNS = ("solver_spec", "iterations", "steps_per_update")
STR_COLUMNS = ("controller", "solver", "sampling", "integrator", "design", "observer")


def _umask() -> int:
    """Return the process umask (read without leaving it changed)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_atomic(path: str | Path, data: str | bytes) -> None:
    """Write a file so that readers see either the old or the complete new content.

    The data goes to a temporary file in the same folder, is flushed to disk, then renamed
    over ``path`` (``os.replace`` is atomic on one file system). The file gets the usual
    permissions (0666 minus the umask; mkstemp alone would leave 0600).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    raw = data.encode() if isinstance(data, str) else data
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(raw)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def read_csv(source) -> pd.DataFrame:
    """Read a CSV written by hyperjax with exact floats and its column types."""
    df = pd.read_csv(source)
    for col in NULLABLE_INT_COLUMNS:
        if col in df:
            df[col] = df[col].astype("Int64")
    for col in STR_COLUMNS:
        if col in df:
            df[col] = df[col].astype(str)
    return df


def to_csv(df: pd.DataFrame, float_format: str | None = None) -> str:
    """Return a table as CSV text (round-trip floats unless a float_format is given)."""
    return df.to_csv(index=False, lineterminator="\n", float_format=float_format)


def checksum(text: str) -> str:
    """Return the first 16 hex digits of the SHA-256 of a text (chunk files carry it)."""
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def prepare_output_folder(path: str | Path) -> Path:
    """Create ``path`` if needed and check that files can be written there; return it resolved.

    Raises OutputFolderError (exit status 2 at the command line) naming the path and the reason:
    a file where the folder should be, a parent that is a file, no permission, a full disk.
    """
    out = Path(path).expanduser()
    if out.exists() and not out.is_dir():
        raise OutputFolderError(f"--out {out}: is a file, not a folder; choose another --out")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise OutputFolderError(
            f"--out {out}: a parent of it is a file, not a folder; choose another --out"
        ) from None
    except OSError as exc:
        raise OutputFolderError(f"--out {out}: cannot create it ({exc.strerror or exc})") from None
    why = write_probe(out)
    if why is not None:
        raise OutputFolderError(f"--out {out}: cannot write there ({why})")
    return out.resolve()


def write_probe(folder: Path) -> str | None:
    """Write and remove a small file in ``folder``; return why that failed (None: it worked)."""
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".hyperjax-probe.")
        try:
            os.write(fd, b"probe")
        finally:
            os.close(fd)
            os.unlink(probe)
    except OSError as exc:
        return "the disk is full" if exc.errno == errno.ENOSPC else (exc.strerror or str(exc))
    return None


class FolderLock:
    """An exclusive lock on an output folder (or file) for the lifetime of one run.

    ``.NAME.hyperjax.lock`` beside the target is locked with flock (released by the kernel
    when the process ends, even on kill -9) and holds who holds it; a second run into the same
    target fails at once with OutputFolderError naming the holder. The lock lies beside the
    target, not in it, because a finished run swaps a whole new folder in.
    """

    def __init__(self, target: str | Path):
        self.target = Path(os.path.abspath(Path(target).expanduser()))
        self.path = self.target.parent / f".{self.target.name}.hyperjax.lock"
        self.fd: int | None = None

    def __enter__(self) -> FolderLock:
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise OutputFolderError(
                f"{self.path}: cannot open the lock of {self.target} ({exc.strerror or exc}); "
                "if no hyperjax run is using it, remove it"
            ) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            try:
                holder = os.read(fd, 4096).decode(errors="replace").strip() or "unknown"
            finally:
                os.close(fd)
            raise OutputFolderError(
                f"{self.target}: another hyperjax run is writing into this folder "
                f"({holder}); wait for it to finish or choose another --out"
            ) from None
        info = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "since": _dt.datetime.now(_dt.UTC).replace(microsecond=0).isoformat(),
            "command": " ".join(sys.argv[:4]),
        }
        try:
            os.ftruncate(fd, 0)
            os.write(fd, json.dumps(info).encode())
        except OSError:  # who holds it is a courtesy: a full disk does not stop the lock
            pass
        self.fd = fd
        return self

    def __exit__(self, *exc) -> None:
        if self.fd is not None:
            os.ftruncate(self.fd, 0)
            fcntl.flock(self.fd, fcntl.LOCK_UN)
            os.close(self.fd)
            self.fd = None


__all__ = [
    "NULLABLE_INT_COLUMNS",
    "STR_COLUMNS",
    "FolderLock",
    "checksum",
    "prepare_output_folder",
    "read_csv",
    "to_csv",
    "write_atomic",
]
