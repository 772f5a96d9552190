"""Ctrl-C that is never lost: a SIGINT handler installed before JAX starts.

JAX runs Python callbacks from its garbage-collection hook; a KeyboardInterrupt raised inside
one is printed as "Exception ignored in _xla_gc_callback" and swallowed, and the run goes on.
``install()`` (called by the command line before anything imports JAX) records every SIGINT
and raises KeyboardInterrupt as usual; long loops call ``raise_if_interrupted()`` at safe
points (after each chunk), so an interrupt that was swallowed still stops the run there.
"""

from __future__ import annotations

import signal

_requested = False


def _in_gc_callback(frame) -> bool:
    while frame is not None:
        if frame.f_code.co_name == "_xla_gc_callback":
            return True
        frame = frame.f_back
    return False


def _handler(signum, frame):
    global _requested
    _requested = True
    # raised inside JAX's gc callback it would be swallowed (and printed as "Exception
    # ignored"): leave it to the next raise_if_interrupted() instead
    if not _in_gc_callback(frame):
        raise KeyboardInterrupt


def install() -> None:
    """Install the recording SIGINT handler (main thread only; a no-op elsewhere)."""
    try:
        signal.signal(signal.SIGINT, _handler)
    except ValueError:  # not the main thread
        pass


def requested() -> bool:
    """Whether a SIGINT arrived since install() (or the last reset())."""
    return _requested


def reset() -> None:
    global _requested
    _requested = False


def raise_if_interrupted() -> None:
    """Raise KeyboardInterrupt if a SIGINT arrived, even one that was swallowed elsewhere."""
    if _requested:
        raise KeyboardInterrupt


__all__ = ["install", "raise_if_interrupted", "requested", "reset"]
