"""App tests: Qt draws offscreen (set before anything imports Qt), settings stay in tmp."""

from __future__ import annotations

import os

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
