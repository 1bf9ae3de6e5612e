"""The connected rig (moved to :mod:`app.rig_link`: the scan runner shares it, without Qt)."""

from __future__ import annotations

from ..rig_link import RigLink

__all__ = ["RigLink"]
