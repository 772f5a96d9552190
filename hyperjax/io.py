"""Files: atomic writes and the CSV tables hyperjax writes and reads back.

Every result file is written atomically (a temporary file in the same folder, flushed, renamed
over the target), so a reader or a crash never sees half a file. CSV floats round-trip exactly.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pandas as pd

# Columns whose type pandas cannot infer from the text alone.
NULLABLE_INT_COLUMNS = ("solver_spec", "iterations", "steps_per_update")
STR_COLUMNS = ("controller", "solver", "sampling", "integrator")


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


__all__ = ["NULLABLE_INT_COLUMNS", "STR_COLUMNS", "read_csv", "to_csv", "write_atomic"]
