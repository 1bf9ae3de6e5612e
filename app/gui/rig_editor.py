"""The Rig page's rig-file editor, as plain functions (no Qt; the page runs them in workers).

An operator edits the TOML text of a rig, validates it (:func:`validate_text`, which goes
through :func:`devices.config.load_rig`, so every error is the same one-line error naming the
file and the key as on the command line), saves it under a new name (:func:`save_text`) and
applies it: the page reconnects with the edited :class:`~devices.config.RigConfig`. The rigs
shipped in ``resources/rigs`` are never overwritten: edits to them are saved to a user path
(:func:`user_rig_path`).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from core.atomic import atomic_write
from core.errors import ConfigError
from devices.config import RigConfig, builtin_rig, is_simulated, load_rig

from .user_folders import safe_name, user_config


def shipped_folder() -> Path:
    """The folder of the rigs shipped with brdflab (``resources/rigs``)."""
    return builtin_rig("sim").parent.resolve()


def is_shipped(path: str | Path) -> bool:
    """Whether ``path`` is (or would overwrite) a rig shipped with brdflab."""
    p = Path(path).expanduser()
    try:
        return p.resolve().parent == shipped_folder()
    except OSError:  # an unresolvable path is no shipped file
        return False


def rig_file(source: str) -> Path:
    """The file behind a rig choice: ``"sim"`` is the shipped ``sim.toml`` (likewise
    ``sim-small``)."""
    return builtin_rig(source) if is_simulated(source) else Path(source)


def read_text(source: str) -> str:
    """The TOML text of a rig choice; a ConfigError names a missing file."""
    path = rig_file(source)
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: rig file not found") from None
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{path}: cannot read the rig file ({err})") from None


def validate_text(text: str, *, name: str = "rig.toml") -> RigConfig:
    """Validate rig TOML text exactly as a rig file is validated.

    Parameters
    ----------
    text : str
        The TOML.
    name : str, keyword-only
        The file name errors name (the file being edited).

    Returns
    -------
    RigConfig
        With ``file`` set to ``name``.

    Raises
    ------
    ConfigError, FormatError
        One line naming ``name`` and the key (unknown key, bad value, bad TOML).
    """
    safe = Path(name).name or "rig.toml"
    if not safe.endswith(".toml"):
        safe += ".toml"
    with tempfile.TemporaryDirectory(prefix="brdflab-rig-") as tmp:
        path = Path(tmp) / safe
        path.write_text(text, encoding="utf-8")
        return load_rig(path)


def user_rig_path(name: str) -> Path:
    """A default place for an edited rig: ``<user config>/rigs/<name>.toml``."""
    return user_config("rigs", f"{safe_name(Path(name).stem) or 'rig'}.toml")


def save_text(text: str, path: str | Path) -> tuple[Path, RigConfig]:
    """Validate ``text`` and write it to ``path`` (atomically); never over a shipped rig.

    Returns
    -------
    (Path, RigConfig)
        The written file, and the rig it describes.

    Raises
    ------
    ConfigError
        ``path`` is a shipped rig, or the text does not validate.
    """
    path = Path(path).expanduser()
    if path.suffix != ".toml":
        path = path.with_name(path.name + ".toml")
    if is_shipped(path):
        raise ConfigError(
            f"{path}: a rig shipped with brdflab is never overwritten; save the edit under "
            "another name"
        )
    config = validate_text(text, name=path.name)
    path.parent.mkdir(parents=True, exist_ok=True)
    return atomic_write(path, text.encode("utf-8")), config
