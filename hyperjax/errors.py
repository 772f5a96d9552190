"""Typed errors raised by hyperjax before any numerical work is done."""


class HyperjaxError(Exception):
    """Base class of every error hyperjax raises on purpose."""


class InvalidParameterError(HyperjaxError, ValueError):
    """A parameter is outside its allowed range; the message says what is allowed."""


class LMIInfeasibleError(HyperjaxError):
    """An LMI design has no solution; the message names the infeasible constraint set."""


class LMISolverError(HyperjaxError):
    """The conic solver did not return a usable, certifiable solution."""


class CertificateError(HyperjaxError):
    """A pair (P, K) fails the independent matrix-inequality certificate."""


class NotDifferentiableError(HyperjaxError):
    """A gradient was requested through a computation that has no derivative."""


class ConfigError(HyperjaxError):
    """A sweep configuration is invalid; the message gives the key path."""


class OutputFolderError(ConfigError):
    """An output folder cannot be used (not a folder, not writable, held by another run)."""


class IncompleteResultsError(HyperjaxError):
    """A run could not assemble every planned result (a chunk is missing or corrupt)."""


class OutputInterrupted(KeyboardInterrupt):
    """A Ctrl-C during a run that writes output; the message says what became of it."""
