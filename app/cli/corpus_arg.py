"""The ``--corpus`` argument of the commands that reconstruct."""

from __future__ import annotations

from typing import Any

from core import corpus as corpora
from core.errors import ConfigError
from core.reconstruct import CORPUS_METHODS


def load_for(method: str, folder: str | None, plan: Any) -> Any:
    """The corpus ``--corpus`` names, or None; a one-line error when ``method`` needs one."""
    if folder:
        return corpora.load(folder)
    if method in CORPUS_METHODS:
        made = plan.meta.get("corpus") if plan is not None else None
        hint = f" (the plan was made from {made})" if made and "/" in str(made) else ""
        raise ConfigError(f"--method {method} needs --corpus DIR{hint}")
    return None
