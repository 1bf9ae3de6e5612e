"""The ``--corpus`` argument of the commands that reconstruct."""

from __future__ import annotations

from typing import Any

from core.errors import ConfigError
from core.materials import corpus as corpora
from core.plans import corpus_folder
from core.reconstruction.reconstruct import CORPUS_METHODS


def load_for(method: str, folder: str | None, plan: Any) -> Any:
    """The corpus ``--corpus`` names, or None; a one-line error when ``method`` needs one."""
    if folder:
        return corpora.load(folder)
    if method in CORPUS_METHODS:
        made = corpus_folder(plan)
        hint = f" (the plan was made from {made})" if made else ""
        raise ConfigError(f"method {method} needs a corpus: --corpus DIR{hint}")
    return None
