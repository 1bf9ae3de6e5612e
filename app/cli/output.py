"""Human and JSON output of the command line, and progress on stderr."""

from __future__ import annotations

import json
import sys
import time
from typing import Any

import numpy as np


def _finite(obj: Any) -> Any:
    """NaN and ±inf become null: JSON has no spelling for them."""
    if isinstance(obj, float | np.floating):
        return float(obj) if np.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _finite(obj.tolist())
    return obj


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if hasattr(obj, "__fspath__"):
        return str(obj)
    raise TypeError(f"not JSON-serialisable: {type(obj).__name__}")


class Output:
    """Where a command reports: lines for people, one JSON object for programs.

    In JSON mode human lines are suppressed and progress goes to stderr only when
    it is a terminal, so stdout holds exactly one JSON document.
    """

    def __init__(self, *, json_mode: bool = False, stream=None, err=None) -> None:
        self.json_mode = json_mode
        self.stream = stream or sys.stdout
        self.err = err or sys.stderr
        self._last_progress = 0.0

    def say(self, line: str) -> None:
        """A line for a person (suppressed with ``--json``)."""
        if not self.json_mode:
            print(line, file=self.stream)

    def progress(
        self, done: int, total: int, what: str = "", *, started: float | None = None
    ) -> None:
        """Progress with an ETA on stderr, at most ten updates a second."""
        now = time.monotonic()
        if done < total and now - self._last_progress < 0.1:
            return
        self._last_progress = now
        if not self.err.isatty():
            if done == total and what:
                print(f"{what}: {done}/{total} done", file=self.err)
            return
        eta = ""
        if started is not None and 0 < done < total:
            remaining = (now - started) / done * (total - done)
            eta = f", ETA {remaining:.0f} s"
        end = "\n" if done >= total else ""
        print(
            f"\r{what}: {done}/{total} ({100 * done / max(total, 1):.0f} %{eta})  ",
            end=end,
            file=self.err,
            flush=True,
        )

    def finish(self, result: dict | None) -> None:
        if self.json_mode:
            print(
                json.dumps(_finite(result or {}), default=_jsonable, allow_nan=False),
                file=self.stream,
            )

    def fail(self, message: str, *, status: int = 2) -> int:
        message = " ".join(str(message).split())  # one line, whatever the cause wrote
        if self.json_mode:
            print(json.dumps({"error": message}), file=self.stream)
        print(f"brdflab: error: {message}", file=self.err)
        return status
