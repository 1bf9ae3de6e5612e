"""``brdflab render F.binary --view sphere|slice|polar --out F.png``: preview images."""

from __future__ import annotations

import argparse

import numpy as np

from core import merl
from core.output import preview

VIEWS = ("sphere", "slice", "polar")
#: Image size of each view when --size is not given (polar: width; slice: at least this).
MAX_SIZE = 16384
DEFAULT_SIZE = {"sphere": 256, "slice": 360, "polar": 512}


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if not 1 <= value <= MAX_SIZE:
        raise argparse.ArgumentTypeError(f"expected an integer in 1..{MAX_SIZE}, got {text!r}")
    return value


def _finite_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = np.nan
    if not np.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def _positive_float(text: str) -> float:
    value = _finite_float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def _light(text: str) -> tuple[float, float]:
    """'THETA,PHI' in degrees → radians."""
    try:
        theta, phi = (float(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected THETA,PHI in degrees (e.g. 45,135), got {text!r}"
        ) from None
    return float(np.radians(theta)), float(np.radians(phi))


def register(sub):
    p = sub.add_parser(
        "render",
        help="preview image: lit sphere, thetaH x thetaD slice, or incidence-plane polar plot",
        description="Render a preview of a MERL file as a PNG, as Disney's BRDF Explorer shows "
        "it: a sphere under a point light (orthographic view), the table at one phiD "
        "(thetaH rows, thetaD columns), or the BRDF in the plane of incidence.",
    )
    p.add_argument("file", help="MERL .binary file")
    p.add_argument("--view", required=True, choices=VIEWS, help="what to draw")
    p.add_argument("--out", required=True, help="PNG file to write")
    p.add_argument(
        "--size", type=_positive_int, help="pixels: sphere 256, slice 360, polar width 512"
    )
    p.add_argument(
        "--theta-i", type=_finite_float, default=30.0, help="polar: incidence angle, degrees"
    )
    p.add_argument(
        "--phi-d", type=_finite_float, default=90.0, help="slice: phiD of the slice, degrees"
    )
    p.add_argument(
        "--light",
        type=_light,
        default=tuple(preview.DEFAULT_LIGHT),
        metavar="THETA,PHI",
        help="sphere: light direction in degrees, theta from the view, phi from image right "
        "towards up (default 45,135: upper left)",
    )
    p.add_argument(
        "--exposure", type=_positive_float, help="fixed exposure multiplier (default: automatic)"
    )
    p.add_argument(
        "--scale", choices=preview.SCALES, default="log", help="polar: radial; slice: values"
    )
    p.add_argument(
        "--nearest",
        action="store_true",
        help="nearest-bin lookup (as MERL's reader), not trilinear",
    )
    p.set_defaults(func=run)
    return p


def run(args, out) -> dict:
    brdf = merl.load(args.file)
    size = args.size or DEFAULT_SIZE[args.view]
    interpolation = "nearest" if args.nearest else "trilinear"
    result: dict = {"file": args.file, "view": args.view, "out": args.out}
    if args.view == "polar":
        plot = preview.polar(
            brdf,
            theta_i=np.radians(args.theta_i),
            scale=args.scale,
            size=size,
            interpolation=interpolation,
        )
        img8 = plot.image
        result.update(theta_i=args.theta_i, scale=args.scale)
    else:
        if args.view == "sphere":
            img = preview.sphere(brdf, size=size, light=args.light, interpolation=interpolation)
            result["light"] = [float(np.degrees(a)) for a in args.light]
        else:
            img = preview.slice_image(brdf, phi_d=np.radians(args.phi_d))
            if args.scale == "log":
                img = preview.log_compress(img)
            # Whole-pixel blocks per bin: the slice is a table, not a picture to smooth.
            k = max(1, size // max(img.shape[:2]))
            img = np.repeat(np.repeat(img, k, axis=0), k, axis=1)
            result["phi_d"] = args.phi_d
        exposure = args.exposure if args.exposure is not None else preview.auto_exposure(img)
        img8 = preview.to_srgb8(img, exposure=exposure, auto=False)
        result["exposure"] = exposure
    preview.write_png(args.out, img8)
    result["width"], result["height"] = int(img8.shape[1]), int(img8.shape[0])
    out.say(f"{args.out}: {args.view} of {args.file}, {result['width']} x {result['height']} px")
    return result
