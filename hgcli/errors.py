"""The one exception family of hgcli.

The library raises these with a message a person can act on (what, where, what to do);
the CLI prints the message as one line and exits with ``exit_code``.
"""

from __future__ import annotations


class HgcliError(Exception):
    """Base of every error hgcli reports to a user."""

    exit_code = 1

    def __init__(self, message: str, *, hint: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.hint = hint

    def __str__(self) -> str:
        return f"{self.message} ({self.hint})" if self.hint else self.message


class ConfigError(HgcliError):
    """A configuration file or value is wrong."""


class RobotError(HgcliError):
    """A robot description cannot be loaded or used."""


class SessionError(HgcliError):
    """A session directory is missing, incomplete or corrupt."""


class IngestError(HgcliError):
    """A headset recording cannot be read."""


class SimulationError(HgcliError):
    """A simulated session cannot be made as asked."""


class RegistrationError(HgcliError):
    """The robot cannot be registered in the spatial mesh."""


class GuidanceError(HgcliError):
    """Joint commands cannot be computed from the session."""


class ExportError(HgcliError):
    """An output file cannot be written, or would be unsafe."""


class ReplayError(HgcliError):
    """A replay recording cannot be made."""


class LiveError(HgcliError):
    """A live link to a robot controller cannot start, or ended in a fault."""
