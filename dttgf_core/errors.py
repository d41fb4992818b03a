"""The one exception hierarchy of dttgf.

The service maps these classes once to HTTP and gRPC codes; the library only
raises them. Every error that comes from bad input names the offending field.
"""

from __future__ import annotations


class DTTGFError(Exception):
    """Base class of every error dttgf raises on purpose."""


class InvalidInputError(DTTGFError, ValueError):
    """The caller passed data that cannot be planned (HTTP 422 / INVALID_ARGUMENT)."""

    def __init__(self, field: str, message: str) -> None:
        self.field = field
        self.message = message
        super().__init__(f"{field}: {message}")


class UnknownNameError(InvalidInputError, KeyError):
    """A registry lookup failed; the message lists the valid names."""

    def __init__(self, field: str, name: str, valid: list[str]) -> None:
        self.name = name
        self.valid = sorted(valid)
        super().__init__(field, f"unknown name {name!r}; valid names are {', '.join(self.valid)}")

    def __str__(self) -> str:  # KeyError would otherwise quote the message
        return f"{self.field}: {self.message}"


class TooLargeError(DTTGFError):
    """The input exceeds a configured size limit (HTTP 413 / RESOURCE_EXHAUSTED).

    ``field`` names the part of the input at fault when one is (e.g. ``sites``)."""

    def __init__(self, message: str, field: str | None = None) -> None:
        self.field = field
        super().__init__(message)


class CancelledError(DTTGFError):
    """The caller asked the computation to stop."""


class ModelError(DTTGFError):
    """A model checkpoint is missing, corrupt or of the wrong version."""
