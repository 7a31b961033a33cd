"""Exceptions that carry what a user needs to act on them."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ConfigIssue:
    """One problem in one input file, located to its line and column (1-based)."""

    file: str
    line: int
    col: int
    key: str          # dotted key path, e.g. "cameras[1].radius_px"
    message: str

    def __str__(self) -> str:
        return f"{self.file}:{self.line}:{self.col}: {self.key}: {self.message}"


class ConfigError(Exception):
    """A zone or scenario file was refused.  ``issues`` lists every problem."""

    def __init__(self, issues: list[ConfigIssue]):
        self.issues = list(issues)
        super().__init__("\n".join(str(i) for i in self.issues))


class HardwareError(Exception):
    """The hardware interface could not deliver an input or take a command."""
