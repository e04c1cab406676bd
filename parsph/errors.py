"""Exceptions that carry a message telling the user what to change."""


class ParsphError(Exception):
    """Base class of parsph errors; the command line exits with exit_code (2: refused before any work)."""
    exit_code = 2


class ConfigError(ParsphError):
    """Invalid configuration: the message names the key and what to change."""


class RuntimeGuardError(ParsphError):
    """A run-time check failed (NaN, lost particles, ...)."""


class CheckpointError(ParsphError):
    """A checkpoint or particle file cannot be used: the message says what differs or is broken."""


class OutputError(ParsphError):
    """The run cannot write its output (a full disk, a removed folder): it stops, naming the last good checkpoint."""
    exit_code = 1
