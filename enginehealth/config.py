"""Reading TOML configuration with errors that name the file, the key and the bad value.

The one configuration file a user passes with ``--config`` may hold these tables, each
validated by the module that owns it:

``[parameters.<group>]``   overrides of the TF85 parameter set (``enginehealth.model.parameters``)
``[scenarios.<name>]``     user scenarios (``enginehealth.model.scenarios``)
``[inference]``            zone table and likelihoods (``enginehealth.inference``)
``[engine]``               running hours, hours since overhaul (``inference.risk.likelihood``)
``[reliability]``          horizon, Weibull models, Monte Carlo (``inference.risk.likelihood``)
``[sensors]``              each channel's sensor gain (``jobs.project``; written by calibrate)
``[calibration]``          the engine, date and records of a calibration (``jobs.project``)
"""

from __future__ import annotations

import difflib
import re
import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from enginehealth.errors import ConfigError

TOP_LEVEL_TABLES = ("parameters", "scenarios", "inference", "engine", "reliability",
                    "sensors", "calibration")


#: Largest TOML file read (configuration, channel maps) [bytes].
MAX_TOML_BYTES = 1 << 20


def parse_toml_file(path: str | Path, what: str = "config file") -> dict[str, Any]:
    """Parse a TOML file of at most :data:`MAX_TOML_BYTES` bytes.

    Parameters
    ----------
    path : path
        A regular file: a directory, FIFO or device (``/dev/zero``) is refused before
        reading, so that nothing blocks or reads without end.
    what : str
        What the file is, for messages.

    Raises
    ------
    ConfigError
        Unreadable or not a regular file, too large, not UTF-8, invalid TOML (the
        message of :mod:`tomllib` carries line and column) or nested too deeply.
    """
    from enginehealth.fileio import read_limited

    path = Path(path)
    raw = read_limited(path, MAX_TOML_BYTES, what, ConfigError)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise ConfigError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start}, "
                          f"line {line})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: invalid TOML: {exc}") from None
    except RecursionError:
        raise ConfigError(f"{path}: invalid TOML: arrays or tables nested too deeply") \
            from None
    except ValueError:  # int(): more digits than Python converts (4300)
        match = re.search(r"[0-9][0-9_]{4000,}", text)
        line = f" (line {text.count(chr(10), 0, match.start()) + 1})" if match else ""
        raise ConfigError(f"{path}: invalid TOML: an integer of thousands of digits{line}; "
                          f"TOML integers are 64-bit, from {_INT64[0]} to {_INT64[1]}") \
            from None
    _check_integers(data, path, "")
    return data


#: The integers TOML allows (the spec: 64-bit signed, others are an error).
_INT64 = (-(1 << 63), (1 << 63) - 1)


def _check_integers(value: Any, path: Path, key: str) -> None:  # noqa: ANN401
    """Refuse an integer outside 64 bits (TOML's range; beyond it no float either)."""
    if isinstance(value, dict):
        for k, v in value.items():
            _check_integers(v, path, f"{key}.{k}" if key else str(k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _check_integers(v, path, f"{key}[{i}]")
    elif isinstance(value, int) and not isinstance(value, bool) \
            and not _INT64[0] <= value <= _INT64[1]:
        raise ConfigError(f"{path}: {key}: an integer of {value.bit_length()} bits is "
                          f"outside TOML's 64-bit range ({_INT64[0]} to {_INT64[1]})")


def load_toml(path: str | Path) -> dict[str, Any]:
    """Read a ``--config`` file (:func:`parse_toml_file`) and check its top-level keys.

    Raises
    ------
    ConfigError
        As :func:`parse_toml_file`, or an unknown top-level table.
    """
    data = parse_toml_file(path, "config file")
    check_keys(data, TOP_LEVEL_TABLES, where=str(path))
    return data


def closest(name: str, candidates: Iterable[str]) -> str:
    """A ' (did you mean ...?)' hint, or an empty string when nothing is close."""
    matches = difflib.get_close_matches(name, list(candidates), n=3, cutoff=0.5)
    return f" (did you mean {', '.join(repr(m) for m in matches)}?)" if matches else ""


def check_keys(table: Mapping[str, Any], allowed: Iterable[str], where: str) -> None:
    """Reject keys not in ``allowed``, naming the location and the allowed keys."""
    allowed = list(allowed)
    for key in table:
        if key not in allowed:
            raise ConfigError(
                f"{where}: unknown key {key!r}{closest(key, allowed)}; "
                f"allowed keys: {', '.join(allowed)}"
            )


def number(value: Any, where: str, lo: float | None = None, hi: float | None = None,
           lo_open: bool = False) -> float:
    """A finite real number within [lo, hi] (``lo_open`` makes the lower bound strict)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{where}: expected a number, got {type(value).__name__} {value!r}")
    value = float(value)
    if value != value or value in (float("inf"), float("-inf")):
        raise ConfigError(f"{where}: expected a finite number, got {value!r}")
    too_low = lo is not None and (value <= lo if lo_open else value < lo)
    too_high = hi is not None and value > hi
    if too_low or too_high:
        left = "(" if lo_open else "["
        lo_s = "-inf" if lo is None else f"{lo:g}"
        hi_s = "inf" if hi is None else f"{hi:g}"
        raise ConfigError(f"{where}: value {value:g} is outside the allowed range "
                          f"{left}{lo_s}, {hi_s}]")
    return value
