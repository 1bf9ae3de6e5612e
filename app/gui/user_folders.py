"""Where the GUI keeps the operator's files by default: the user data and config folders."""

from __future__ import annotations

import time
from pathlib import Path


def safe_name(name: str) -> str:
    """``name`` with everything but letters, digits, ``-`` and ``_`` replaced by ``_``."""
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in name)


def user_data(*parts: str) -> Path:
    """``<user data>/brdflab/<parts…>`` (platformdirs, imported on first use)."""
    import platformdirs

    return Path(platformdirs.user_data_dir("brdflab"), *parts)


def user_config(*parts: str) -> Path:
    """``<user config>/brdflab/<parts…>``."""
    import platformdirs

    return Path(platformdirs.user_config_dir("brdflab"), *parts)


def stamped_folder(kind: str, name: str) -> Path:
    """A fresh folder ``<user data>/<kind>/<name>-<YYYYmmdd-HHMMSS>`` (not created)."""
    return user_data(kind, f"{safe_name(name)}-{time.strftime('%Y%m%d-%H%M%S')}")
