"""The device check: the standard case at an accelerator-filling batch, with peak memory."""

from __future__ import annotations

import jax

from hyperjax.studies.bench.cases import CASES
from hyperjax.studies.bench.measure import _rss_mb, measure_case


def peak_device_memory() -> tuple[float, str]:
    """Return (peak MB, what it is): the device's peak bytes in use where JAX reports it
    (GPU, TPU), else this process's peak RSS (CPU), labelled as such."""
    stats = jax.devices()[0].memory_stats() or {}
    peak = stats.get("peak_bytes_in_use")
    if peak is not None:
        return peak / 2**20, "device peak_bytes_in_use (device 0)"
    return _rss_mb(), "process peak RSS (no device memory stats on this platform)"


def device_check(batch: int, steps: int, repeats: int, budget_s: float) -> dict:
    """Run the standard case at an accelerator-filling batch; return its row.

    The row's notes give the peak memory and what kind it is (device or process RSS).
    """
    case = CASES["he_exact"]
    row = measure_case(case, batch, steps, repeats, budget_s, _rss_mb())
    peak, kind = peak_device_memory()
    row["case"] = "device_check:he_exact"
    row["peak_rss_mb"] = _rss_mb()
    row["notes"] = f"peak memory {peak:.0f} MB ({kind}); {case.description}"
    return row
