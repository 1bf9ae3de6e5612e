"""Device drivers by name: the built-in ones plus entry points in group ``brdflab.devices``.

A driver is a factory ``factory(settings, *, limits, clock, name) -> device`` where
``settings`` is a :class:`~devices.settings.Section` over the role's table (the factory reads
its keys and calls ``settings.finish()`` so unknown keys are errors) and ``limits`` are the
role's :class:`~devices.protocols.SoftLimits` from ``[geometry.limits]``; camera factories
get ``geometry`` (the rig's :class:`~devices.config.Geometry`) instead of ``limits``,
``factory(settings, *, geometry, clock, name)``. Factories do no I/O;
``connect()`` does. A lab publishes its own driver from its package's ``pyproject.toml``::

    [project.entry-points."brdflab.devices"]
    my-drive = "mylab.drive:from_settings"
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from importlib import metadata
from typing import Any

from core.errors import ConfigError

GROUP = "brdflab.devices"

Factory = Callable[..., Any]

#: Built-in drivers: name -> "module:attribute" (imported on first use).
BUILTIN: dict[str, str] = {
    "modbus-tcp": "devices.modbus_turntable:from_tcp_settings",
    "modbus-rtu": "devices.modbus_turntable:from_rtu_settings",
    "zaber": "devices.zaber_stage:from_settings",
    "sim": "devices.cameras.sim_camera:from_settings",
    "tethered": "devices.cameras.tethered:from_settings",
    "gphoto2": "devices.cameras.gphoto2_camera:from_settings",
}


def available() -> dict[str, str]:
    """Driver names and where they come from (``module:attr``); entry points override built-ins."""
    found = dict(BUILTIN)
    for ep in metadata.entry_points(group=GROUP):
        found[ep.name] = ep.value
    return found


def load(name: str, *, where: str = "driver") -> Factory:
    """The factory of driver ``name``; a :class:`ConfigError` naming ``where`` if unknown."""
    for ep in metadata.entry_points(group=GROUP):
        if ep.name == name:
            try:
                return ep.load()
            except Exception as err:  # a broken plugin must not look like a brdflab bug
                raise ConfigError(
                    f"{where}: driver {name!r} ({ep.value}) failed to load: "
                    f"{type(err).__name__}: {err}"
                ) from err
    if name in BUILTIN:
        module, _, attr = BUILTIN[name].partition(":")
        return getattr(importlib.import_module(module), attr)
    known = ", ".join(sorted(available()))
    raise ConfigError(f"{where}: unknown driver {name!r} (known: {known})")
