"""What a rig's camera resolves near the specular peak: its pixel footprint in θh.

A pixel of a sphere D binned pixels across (the HDR images' 2×2-binned grid,
``core.acquisition.hdr.binned_camera``) spans 2/D radians of the sphere's normal at the centre
of the image. The pixel that holds the mirror point sees the BRDF averaged over normals within
about a half pixel of it, θh ≲ 1/D: bins with θh below that are *sub-pixel* — what the rig
measures there is one footprint mean per θd, not bin values (``docs/photo-plans.md``;
``/work/shared/REFERENCE.md``, "What one photo of a sphere measures"). On the simulated rig
(a 320×240 camera, the sphere ~102 binned pixels across) that is θh < 0.56°, the first 8 of
MERL's 90 θh bins; on a lab camera with the sphere 838 binned pixels across, θh < 0.068°, 3 bins.

The fit does better to treat as footprint means the bins within a whole pixel's span, 2/D
(:data:`FOOTPRINT_FACTOR`): the pixels beside the mirror point integrate them too, and a bin
whose own pixels' view is a blur of the peak is better made from the peak's fit than fitted
as a value (``docs/photo-plans.md``: 24 corpus materials, the paper's four measured).
A light of diameter d at distance R (the rig file's ``light_diameter_mm``, the arm's radius)
moves the half vector by up to half its angular radius, atan(d/2R)/2, and the pixel at the
mirror point sees the peak over both: the footprint is their sum (the union of the half
vectors a pixel's normals and the light's points make). On ``--rig sim-light`` (5 mm at
600 mm) that is 0.068° + 0.119°: 5 θh bins, not 3.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from core.acquisition.bench import Bench
from core.acquisition.hdr import binned_camera
from core.errors import ConfigError

#: The footprint in units of 1/D (D the sphere's diameter in binned pixels): 2, one pixel's
#: span of normals. Plans record theirs (``footprint_factor``); those made before it, 1.
FOOTPRINT_FACTOR = 2.0


def sphere_diameter_px(bench: Bench) -> float:
    """The sphere's apparent diameter in binned pixels (the HDR images' grid)."""
    cam = binned_camera(bench.camera)
    dist = float(np.linalg.norm(bench.sphere.centre - bench.camera.centre))
    r = bench.sphere.radius
    if dist <= r:
        raise ConfigError("the camera is inside the sphere")
    half_angle = math.asin(r / dist)
    return float(2.0 * 0.5 * (cam.fx + cam.fy) * math.tan(half_angle))


def footprint_theta_h(bench: Bench, *, factor: float = FOOTPRINT_FACTOR) -> float:
    """θh (radians) below which the rig's pixels average the peak: ``factor``/D, plus the
    light's :attr:`~core.acquisition.bench.LightArm.half_vector_blur` (0 for a point)."""
    if not (math.isfinite(factor) and factor > 0):
        raise ConfigError(f"footprint factor must be a positive number, got {factor}")
    return factor / sphere_diameter_px(bench) + bench.arm.half_vector_blur


def recorded_factor(meta: Mapping) -> float:
    """The footprint factor a photo plan records (``footprint_factor``; plans made before it
    record none and were made with 1)."""
    return float(meta.get("footprint_factor", 1.0))
