"""Errors a user can cause and fix: the CLI and GUI show their message as one line."""


class BrdflabError(Exception):
    """Base of all user-facing errors; ``str(err)`` is a complete one-line message."""


class FormatError(BrdflabError, ValueError):
    """A file exists but its contents are not what its format requires."""


class ConfigError(BrdflabError, ValueError):
    """A configuration value or command option is wrong."""


def check_choice(what: str, value: object, options) -> None:
    """Raise ConfigError "unknown <what> <value>; choose from …" unless ``value`` is one of
    ``options`` (any iterable of names, listed in its own order)."""
    options = list(options)
    if value not in options:
        raise ConfigError(f"unknown {what} {value!r}; choose from {', '.join(options)}")
