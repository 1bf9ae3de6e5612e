"""Camera drivers: simulated (renders the bench), tethered folder, and gphoto2.

- :mod:`devices.cameras.sim_camera` — driver ``sim``: renders the sphere under the light at
  the turntable's actual angle and writes DNG raws; :mod:`devices.cameras.charuco` renders
  calibration board views.
- :mod:`devices.cameras.tethered` — driver ``tethered``: raws dropped into a folder.
- :mod:`devices.cameras.gphoto2_camera` — driver ``gphoto2`` (optional extra).
- Shared parts: :mod:`devices.cameras.dng` (writing DNG with pidng),
  :mod:`devices.cameras.raw_metadata` (reading raws with rawpy),
  :mod:`devices.cameras.sensor` (Bayer mosaic and noise model).
"""
