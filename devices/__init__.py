"""Device protocols, drivers and simulators (no Qt).

- :mod:`devices.protocols` — ``RotaryAxis``, ``LinearAxis``, ``Camera``, ``Clock``,
  ``AxisStatus``, ``SoftLimits``; :mod:`devices.clock` — ``RealClock``, ``FakeClock``.
- :mod:`devices.config` — rig files (``load_rig``); :mod:`devices.registry` — drivers by name
  and entry points (group ``brdflab.devices``); :mod:`devices.settings` — validated reads.
- Drivers: :mod:`devices.modbus_turntable` (over :mod:`devices.modbus_transport`, map in
  :mod:`devices.modbus_map`), :mod:`devices.zaber_stage` (protocol in
  :mod:`devices.zaber_ascii`), cameras in :mod:`devices.cameras` (simulated, tethered
  folder, gphoto2).
- :mod:`devices.sim` — simulators speaking the real protocols; :mod:`devices.errors`.
"""
