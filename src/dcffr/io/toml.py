"""The one TOML reader of the package (scenarios, sweeps, product files, sites)."""

from __future__ import annotations

import stat
import tomllib
from pathlib import Path

from ..params import ScenarioError


def require_regular_file(path: Path, label: str) -> None:
    """Raise :class:`ScenarioError` unless ``path`` is an existing regular file."""
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        raise ScenarioError(f"{label}: file not found") from None
    except OSError as exc:
        raise ScenarioError(f"{label}: cannot read ({exc.strerror or exc})") from None
    if stat.S_ISDIR(mode):
        raise ScenarioError(f"{label}: is a folder, not a file")
    if not stat.S_ISREG(mode):
        raise ScenarioError(f"{label}: is not a regular file (a device, pipe or socket)")


def read_toml(path: str | Path, what: str) -> dict:
    """Parse a TOML file (UTF-8, a byte-order mark allowed). A missing, unreadable, non-regular,
    non-UTF-8, empty or invalid file is a :class:`ScenarioError` naming ``what`` and the path."""
    path = Path(path)
    label = f"{what} file {str(path)!r}"
    require_regular_file(path, label)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ScenarioError(f"{label}: cannot read ({exc.strerror or exc})") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{label}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset "
                            f"{exc.start}); save it as UTF-8") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{label}: invalid TOML ({exc})") from None
    if not data:
        raise ScenarioError(f"{label}: empty (no table or key)")
    return data
