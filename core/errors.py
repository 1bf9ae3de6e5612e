"""Errors a user can cause and fix: the CLI and GUI show their message as one line."""


class BrdflabError(Exception):
    """Base of all user-facing errors; ``str(err)`` is a complete one-line message."""


class FormatError(BrdflabError, ValueError):
    """A file exists but its contents are not what its format requires."""


class ConfigError(BrdflabError, ValueError):
    """A configuration value or command option is wrong."""
