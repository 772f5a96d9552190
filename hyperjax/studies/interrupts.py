"""Ctrl-C that is never lost, and never raised where it does harm.

The command line's SIGINT handler records every SIGINT and raises KeyboardInterrupt as usual,
except where that exception would do harm; there it only records the request, and long loops
call ``raise_if_interrupted()`` at safe points (after each chunk), so the run stops there:

- inside JAX's garbage-collection hook, where a KeyboardInterrupt is printed as "Exception
  ignored in _xla_gc_callback", swallowed, and the run goes on;
- inside an import: raised in the middle of numpy's or JAX's import it breaks the module being
  imported (numpy's C-level import prints its traceback and turns it into "ImportError:
  numpy._core.multiarray failed to import"; an extension module interrupted in its own
  initialisation can crash the process). JAX still imports modules at its first compilation.

Start-up itself imports numpy and JAX and every subcommand's module, so the command line holds
SIGINT for all of it: ``hold()`` blocks the signal in the main thread before anything else
happens (threads started meanwhile inherit the block), ``release()`` restores the mask once
start-up is done, and a Ctrl-C that came meanwhile is raised there, as one KeyboardInterrupt at
a known point.
"""

from __future__ import annotations

import signal

_requested = False

_IMPORT_FRAMES = "<frozen importlib._bootstrap"  # _bootstrap and _bootstrap_external


def _unsafe_to_raise(frame) -> bool:
    """Whether ``frame`` runs inside JAX's gc callback or inside an import."""
    while frame is not None:
        code = frame.f_code
        if code.co_name == "_xla_gc_callback" or code.co_filename.startswith(_IMPORT_FRAMES):
            return True
        frame = frame.f_back
    return False


def _handler(signum, frame):
    global _requested
    _requested = True
    # raised inside JAX's gc callback it would be swallowed, inside an import it would break
    # the module being imported: leave it to the next raise_if_interrupted() instead
    if not _unsafe_to_raise(frame):
        raise KeyboardInterrupt


def install() -> None:
    """Install the recording SIGINT handler (main thread only; a no-op elsewhere)."""
    try:
        signal.signal(signal.SIGINT, _handler)
    except ValueError:  # not the main thread
        pass


def hold():
    """Block SIGINT in this thread until ``release(held)``; return ``held`` (None: no-op).

    A SIGINT sent meanwhile stays pending in the kernel and is handled by release(). Where
    ``signal.pthread_sigmask`` is missing (Windows) nothing is blocked: the handler's
    deferral inside imports and release()'s check are what remain.
    """
    if not hasattr(signal, "pthread_sigmask"):
        return None
    try:
        return signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    except KeyboardInterrupt:  # one that was already on its way: do not leave SIGINT blocked
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
        raise


def release(held) -> None:
    """Restore the signal mask ``hold()`` changed; raise KeyboardInterrupt for a SIGINT held
    meanwhile, or for one that was recorded without raising (inside an import)."""
    if held is not None:
        signal.pthread_sigmask(signal.SIG_SETMASK, held)  # runs the handler of a pending SIGINT
    raise_if_interrupted()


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


__all__ = ["hold", "install", "raise_if_interrupted", "release", "requested", "reset"]
