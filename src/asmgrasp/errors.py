"""The package's exception family.

Every error asmgrasp raises on purpose derives from :class:`AsmgraspError`, so a caller (the CLI,
later the HTTP service) can catch one type and show its message. Messages name the offending value
and what was expected; tests assert them.
"""

from __future__ import annotations


class AsmgraspError(Exception):
    """Root of all deliberate asmgrasp errors."""


class ConfigError(AsmgraspError, ValueError):
    """A configuration value is out of range or of the wrong kind."""


class InputError(AsmgraspError, ValueError):
    """A user-supplied value (command-line argument, file) is not what was expected."""


class GeometryError(AsmgraspError):
    """A geometric construction failed (degenerate polygon, failed decomposition)."""


class ValidationError(GeometryError):
    """A generated part or fixture violates one of its constraints.

    Generators catch this and resample; it reaches a user only for parts loaded from disk.
    """


class SettingError(InputError):
    """A setting of a config dataclass is out of range: the message names the setting
    (``EvalConfig.parts must be ...``); the command line names the flag it came from instead."""

    def __init__(self, owner: str, setting: str, text: str) -> None:
        super().__init__(f"{owner}.{setting} {text}")
        self.owner, self.setting, self.text = owner, setting, text
