"""Analytic models by name, built from parameters that may be command-line strings.

``make("ggx", roughness="0.1", fresnel="gold")`` is what ``brdflab synth ggx --param
roughness=0.1 --param fresnel=gold`` does. String values are parsed as a number, three
comma-separated numbers (R, G, B) or left as words; the model's constructor checks them.
A mixture's ``components`` is written ``"0.6*lambert(albedo=0.8) + 0.4*ggx(roughness=0.1)"``
(weights optional, three comma-separated numbers for a coloured weight).
"""

from __future__ import annotations

import inspect
import re
from collections.abc import Mapping

from core.errors import ConfigError
from core.materials.models.ashikhmin import AshikhminShirley
from core.materials.models.base import Material
from core.materials.models.lafortune import Lafortune
from core.materials.models.lambert import Lambert, OrenNayar
from core.materials.models.microfacet import GGX, Beckmann
from core.materials.models.mixture import Mixture
from core.materials.models.ward import Ward

MODELS: dict[str, type[Material]] = {
    cls.model: cls
    for cls in (Lambert, OrenNayar, GGX, Beckmann, Ward, AshikhminShirley, Lafortune, Mixture)
}

REQUIRED = "required"

# A "+" that is an exponent's sign ("1e+3") does not separate mixture components.
_EXPONENT_SIGN = re.compile(r"[0-9.][eE]$")


def _lookup(model: str) -> type[Material]:
    key = str(model).strip().lower().replace("_", "-")
    try:
        return MODELS[key]
    except KeyError:
        raise ConfigError(f"unknown model {model!r}; valid models: {', '.join(MODELS)}") from None


def parameters(model: str) -> dict[str, object]:
    """A model's parameters and their defaults (``"required"`` where there is none).

    The material's ``name`` is not listed: it is a label, not a parameter.
    """
    sig = inspect.signature(_lookup(model).__init__)
    return {
        p.name: REQUIRED if p.default is inspect.Parameter.empty else p.default
        for p in list(sig.parameters.values())[1:]
        if p.name != "name"
    }


def make(model: str, **params: object) -> Material:
    """Build a material of a named model.

    Parameters
    ----------
    model : str
        A key of :data:`MODELS` (case-insensitive, ``_`` read as ``-``).
    **params
        Constructor parameters, Python values or strings (see the module notes); ``name``
        labels the material.

    Raises
    ------
    ConfigError
        Unknown model or parameter, or a value the model refuses; one line that names it.
    """
    cls = _lookup(model)
    valid = parameters(cls.model)
    unknown = [k for k in params if k not in valid and k != "name"]
    if unknown:
        raise ConfigError(
            f"{cls.model}: unknown parameter {unknown[0]!r}; valid: {', '.join(valid) or 'none'}"
        )
    missing = [k for k, v in valid.items() if v == REQUIRED and k not in params]
    if missing:
        raise ConfigError(f"{cls.model}: parameter {missing[0]!r} is required")
    kwargs = {k: parse_value(v) if k != "name" else str(v) for k, v in params.items()}
    if cls is Mixture:
        kwargs["components"] = _components(params["components"])
    try:
        return cls(**kwargs)
    except ConfigError as err:
        raise ConfigError(f"{cls.model}: {err}") from None


def parse_value(value: object) -> object:
    """``"0.5"`` → 0.5, ``"0.1,0.2,0.3"`` → (0.1, 0.2, 0.3), other strings unchanged."""
    if not isinstance(value, str):
        return value
    text = value.strip()
    parts = [p.strip() for p in text.split(",")]
    try:
        numbers = tuple(float(p) for p in parts)
    except ValueError:
        return text
    return numbers[0] if len(numbers) == 1 else numbers


def parse_spec(text: str) -> Material:
    """``"ggx(roughness=0.1,fresnel=gold)"`` or a bare ``"lambert"`` → a material."""
    text = text.strip()
    match = re.fullmatch(r"([A-Za-z][\w-]*)\s*(?:\((.*)\))?", text, flags=re.DOTALL)
    if not match:
        raise ConfigError(f"cannot read material {text!r}; write it as model(key=value,...)")
    model, inner = match.group(1), match.group(2) or ""
    params: dict[str, str] = {}
    last = None
    for token in _split_top(inner, ","):
        if "=" in token.split("(")[0]:
            key, value = token.split("=", 1)
            last = key.strip()
            params[last] = value.strip()
        elif last is not None:  # the 2nd and 3rd of an RGB value "albedo=0.1,0.2,0.3"
            params[last] += "," + token.strip()
        elif token.strip():
            raise ConfigError(f"cannot read {token.strip()!r} in {text!r}; write key=value")
    return make(model, **params)


def _components(value: object) -> list[tuple[object, Material]]:
    """Mixture components from a spec string, ``params()`` dicts or (weight, Material) pairs."""
    if isinstance(value, str):
        out = []
        for term in _split_top(value, "+"):
            weight_text, star, spec = term.partition("*")
            if not star or "(" in weight_text:
                weight_text, spec = "1", term
            out.append((parse_value(weight_text), parse_spec(spec)))
        return out
    out = []
    for item in value:  # type: ignore[union-attr]
        if isinstance(item, Mapping):
            material = make(str(item.get("model")), **dict(item.get("params") or {}))
            out.append((item.get("weight", 1.0), material))
        else:
            out.append(tuple(item))
    return out


def _split_top(text: str, sep: str) -> list[str]:
    """Split ``text`` at ``sep`` outside parentheses (and not at an exponent's ``+``)."""
    parts, depth, start = [], 0, 0
    for i, ch in enumerate(text):
        if ch == "(":
            depth += 1
        elif ch == ")":
            depth -= 1
        elif ch == sep and depth == 0:
            if sep == "+" and _EXPONENT_SIGN.search(text[:i]):
                continue
            parts.append(text[start:i])
            start = i + 1
    if depth != 0:
        raise ConfigError(f"unbalanced parentheses in {text!r}")
    parts.append(text[start:])
    return [p for p in parts if p.strip()] if sep == "+" else parts
