"""FMEA knowledge: failure modes of the TF85's monitored parts, loaded from editable TOML.

The knowledge lives in ``enginehealth/reports/fmea_knowledge.toml`` (its header documents
the layout); :func:`load_knowledge` reads it, checks every key and value, and can extend
it with a user's file of the same layout. :meth:`Knowledge.match` picks the failure mode
whose vibration signature best fits an anomaly found against the healthy baseline
(:mod:`enginehealth.inference.diagnosis.anomaly`); :func:`action_for` gives a judged
component its failure-mode name and action.

Matching
--------
For an anomaly on component ``c`` of kind ``k`` (``"amplitude"``, ``"spread"`` or
``"both"``) in the set ``F`` of flagged 45-degree crank-angle sectors, every mode whose
signature lists ``c`` is scored ::

    score = kind_fit(k, mode.kind) + sector_fit(F, mode.sectors) + 0.1 * [mode belongs to c]

``kind_fit`` is 1 for the same kind; 0.6 when one side is ``"both"`` and the other is
contained in it, except that an anomaly of kind ``"both"`` fits an amplitude-only mode
with 0.4, because a rise in level accompanies almost any fault while spread is the more
specific evidence; 0 for amplitude against spread (such modes are not candidates).
``sector_fit`` is the Jaccard index ``|F & M| / |F | M|`` of the flagged sectors and the
mode's sectors ``M``; with no flagged sector (a diffuse change) it is the share of the
cycle the mode covers, ``|M| / 16``, so diffuse anomalies fit whole-cycle modes. Ties go
to the more severe mode, then to the order of the file.
"""

from __future__ import annotations

import re
import tomllib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from enginehealth import COMPONENTS
from enginehealth.config import check_keys, closest
from enginehealth.cycle import CYCLE_DEG, N_SECTORS, sector_width_deg
from enginehealth.errors import ConfigError

#: The packaged knowledge file. It stays in ``enginehealth/reports/``, the place reports
#: print and users' configs name, although its matching lives here.
DEFAULT_KNOWLEDGE_PATH = Path(__file__).parents[2] / "reports" / "fmea_knowledge.toml"

#: Signature kinds: overall RMS rise, spectral spread (kurtosis, crest factor, spikes), both.
KINDS: tuple[str, ...] = ("amplitude", "spread", "both")

#: Risk levels that must each carry an action.
LEVELS: tuple[int, ...] = (1, 2, 3, 4, 5)

#: The sector width used for matching [deg].
SECTOR_DEG = sector_width_deg(N_SECTORS)

_ID_RE = re.compile(r"^[a-z][a-z0-9_]*$")
_TOP_KEYS = ("version", "components")
_COMPONENT_KEYS = ("description", "modes")
_MODE_KEYS = ("id", "name", "cause", "local_effect", "end_effect", "severity", "detection",
              "signature", "actions", "source")
_MODE_REQUIRED = ("id", "name", "cause", "local_effect", "end_effect", "severity", "detection",
                  "signature", "actions")
_SIGNATURE_KEYS = ("components", "sectors_deg", "kind")


@dataclass(frozen=True)
class Signature:
    """How a failure mode shows in vibration.

    Attributes
    ----------
    components : tuple of str
        Components whose vibration shows the mode (names from ``COMPONENTS``).
    sectors_deg : tuple of (float, float)
        Crank-angle ranges ``[start, end)`` of the 720-degree cycle where it shows [deg],
        0 = firing TDC.
    kind : str
        ``"amplitude"``, ``"spread"`` or ``"both"``.
    """

    components: tuple[str, ...]
    sectors_deg: tuple[tuple[float, float], ...]
    kind: str

    def sector_indices(self, n_sectors: int = N_SECTORS) -> frozenset[int]:
        """Indices (0-based) of the ``n_sectors`` equal sectors of 0–720° the ranges overlap."""
        width = CYCLE_DEG / n_sectors
        out = set()
        for i in range(n_sectors):
            lo, hi = i * width, (i + 1) * width
            if any(min(hi, b) - max(lo, a) > 0.0 for a, b in self.sectors_deg):
                out.add(i)
        return frozenset(out)

    def describe(self) -> str:
        """One line for reports, e.g. ``"piston; 135–360°; amplitude"``."""
        ranges = ", ".join(f"{a:g}–{b:g}°" for a, b in self.sectors_deg)
        return f"{', '.join(self.components)}; {ranges}; {self.kind}"


@dataclass(frozen=True)
class FailureMode:
    """One FMEA line: a way a component fails, why, what follows, how it shows, what to do.

    Attributes
    ----------
    id, name : str
        Identifier and printed name.
    component : str
        Component the mode belongs to.
    cause, local_effect, end_effect : str
        FMEA text.
    severity : int
        1 (no noticeable effect) .. 10 (hazardous without warning).
    detection : int
        1 (vibration monitoring almost surely detects it) .. 10 (almost surely not).
    signature : Signature
        Vibration signature used for matching.
    actions : dict[int, str]
        Recommended action for each risk level 1..5.
    source : str
        Where the entry comes from ("study" for the source paper), may be empty.
    """

    id: str
    name: str
    component: str
    cause: str
    local_effect: str
    end_effect: str
    severity: int
    detection: int
    signature: Signature
    actions: dict[int, str]
    source: str = ""

    def action(self, level: int) -> str:
        """The recommended action at risk level ``level`` (1..5)."""
        try:
            return self.actions[int(level)]
        except KeyError:
            raise ConfigError(f"failure mode {self.id!r}: no action for risk level {level!r}; "
                              f"levels are {LEVELS}") from None


@dataclass(frozen=True)
class ComponentKnowledge:
    """The failure modes of one component, in file order."""

    component: str
    description: str
    modes: tuple[FailureMode, ...]


@dataclass(frozen=True)
class Match:
    """The failure mode that best fits an anomaly and how well (see module docstring)."""

    mode: FailureMode
    score: float


@dataclass(frozen=True)
class Knowledge:
    """All components' FMEA knowledge, with the files it was read from.

    Attributes
    ----------
    components : dict[str, ComponentKnowledge]
        Keyed by component, in ``COMPONENTS`` order.
    sources : tuple of str
        Files read, in order (the packaged file first).
    """

    components: dict[str, ComponentKnowledge]
    sources: tuple[str, ...] = field(default=())

    def modes(self) -> list[FailureMode]:
        """Every failure mode, component by component in ``COMPONENTS`` order."""
        return [m for ck in self.components.values() for m in ck.modes]

    def mode(self, mode_id: str) -> FailureMode:
        """The failure mode with id ``mode_id``; unknown ids raise :class:`ConfigError`."""
        for m in self.modes():
            if m.id == mode_id:
                return m
        ids = [m.id for m in self.modes()]
        raise ConfigError(f"unknown failure mode {mode_id!r}{closest(mode_id, ids)}")

    def match(self, component: str, kind: str, sectors: Iterable[int] = (),
              n_sectors: int = N_SECTORS) -> Match | None:
        """The failure mode whose signature best fits an anomaly, or None.

        Parameters
        ----------
        component : str
            Component the anomaly was found on.
        kind : str
            ``"amplitude"``, ``"spread"``, ``"both"``; ``"none"`` gives None.
        sectors : iterable of int
            0-based indices of the flagged crank-angle sectors (``n_sectors`` over 0–720°).
        n_sectors : int
            Number of equal sectors the indices refer to.

        Returns
        -------
        Match or None
            None when there is no anomaly or no mode of a compatible kind shows on
            ``component``.
        """
        if component not in COMPONENTS:
            raise ConfigError(f"unknown component {component!r}{closest(component, COMPONENTS)}")
        if kind == "none":
            return None
        if kind not in KINDS:
            raise ConfigError(f"unknown anomaly kind {kind!r}; allowed: none, {', '.join(KINDS)}")
        flagged = frozenset(int(s) for s in sectors)
        best: tuple[float, int, int] | None = None
        best_mode: FailureMode | None = None
        for order, m in enumerate(self.modes()):
            if component not in m.signature.components:
                continue
            k = kind_fit(kind, m.signature.kind)
            if k <= 0.0:
                continue
            own = m.signature.sector_indices(n_sectors)
            if flagged:
                s = len(flagged & own) / len(flagged | own)
            else:
                s = len(own) / n_sectors
            score = k + s + (0.1 if m.component == component else 0.0)
            key = (round(score, 12), m.severity, -order)
            if best is None or key > best:
                best, best_mode = key, m
        if best_mode is None or best is None:
            return None
        return Match(best_mode, best[0])


def kind_fit(anomaly_kind: str, mode_kind: str) -> float:
    """How well an anomaly's kind fits a signature's kind, 0..1 (see module docstring)."""
    if anomaly_kind == mode_kind:
        return 1.0
    if mode_kind == "both":
        return 0.6
    if anomaly_kind == "both":
        return 0.6 if mode_kind == "spread" else 0.4
    return 0.0


def load_knowledge(extra: str | Path | Iterable[str | Path] | None = None) -> Knowledge:
    """Read the packaged FMEA knowledge, optionally extended by user files.

    Parameters
    ----------
    extra : path or iterable of paths, optional
        TOML files of the same layout as ``fmea_knowledge.toml``. A mode whose id already
        exists replaces that mode (it must stay under the same component); a new id adds
        a mode at the end of its component; a ``description`` replaces the description.

    Returns
    -------
    Knowledge

    Raises
    ------
    ConfigError
        Unreadable file, invalid TOML, unknown key, missing field or a value out of range;
        the message names the file and the key.
    """
    paths: list[Path] = [DEFAULT_KNOWLEDGE_PATH]
    if extra is not None:
        if isinstance(extra, str | Path):
            paths.append(Path(extra))
        else:
            paths.extend(Path(p) for p in extra)
    descriptions: dict[str, str] = {c: "" for c in COMPONENTS}
    modes: dict[str, list[FailureMode]] = {c: [] for c in COMPONENTS}
    for i, path in enumerate(paths):
        data = _read_toml(path)
        parsed_desc, parsed_modes = _parse_file(data, str(path), require_all=(i == 0))
        descriptions.update(parsed_desc)
        owner = {m.id: c for c, ms in modes.items() for m in ms}
        for c, new in parsed_modes.items():
            for j, m in enumerate(new):
                if m.id in owner and owner[m.id] != c:
                    raise ConfigError(
                        f"{path}: components.{c}.modes[{j}].id: {m.id!r} already names a "
                        f"mode of {owner[m.id]!r}; ids are unique across components")
                existing = [k for k, old in enumerate(modes[c]) if old.id == m.id]
                if existing:
                    modes[c][existing[0]] = m
                else:
                    modes[c].append(m)
                owner[m.id] = c
    return Knowledge(
        components={c: ComponentKnowledge(c, descriptions[c], tuple(modes[c]))
                    for c in COMPONENTS},
        sources=tuple(str(p) for p in paths),
    )


def _read_toml(path: Path) -> dict[str, Any]:
    """Read a knowledge file; I/O, encoding and syntax errors name the file."""
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read FMEA knowledge file "
                          f"({exc.strerror or exc})") from None
    try:
        return tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: invalid TOML: {exc}") from None


def _parse_file(data: Mapping[str, Any], where: str, require_all: bool
                ) -> tuple[dict[str, str], dict[str, list[FailureMode]]]:
    check_keys(data, _TOP_KEYS, where)
    if "version" in data and data["version"] != 1:
        raise ConfigError(f"{where}: version: only version 1 is understood, "
                          f"got {data['version']!r}")
    comps = data.get("components")
    if comps is None:
        raise ConfigError(f"{where}: missing table [components]")
    _expect(comps, dict, f"{where}: components")
    check_keys(comps, COMPONENTS, f"{where}: components")
    if require_all:
        for c in COMPONENTS:
            if c not in comps:
                raise ConfigError(f"{where}: components.{c}: missing (every component needs "
                                  f"failure modes)")
    descriptions: dict[str, str] = {}
    modes: dict[str, list[FailureMode]] = {}
    seen: dict[str, str] = {}
    for c, table in comps.items():
        key = f"{where}: components.{c}"
        _expect(table, dict, key)
        check_keys(table, _COMPONENT_KEYS, key)
        if "description" in table:
            descriptions[c] = _text(table["description"], f"{key}.description", allow_empty=True)
        raw_modes = table.get("modes", [])
        _expect(raw_modes, list, f"{key}.modes")
        if require_all and not raw_modes:
            raise ConfigError(f"{key}.modes: at least one failure mode is required")
        parsed = []
        for j, raw in enumerate(raw_modes):
            m = _parse_mode(raw, c, f"{key}.modes[{j}]")
            if m.id in seen:
                raise ConfigError(f"{key}.modes[{j}].id: duplicate id {m.id!r} "
                                  f"(also under {seen[m.id]!r})")
            seen[m.id] = c
            parsed.append(m)
        modes[c] = parsed
    return descriptions, modes


def _parse_mode(raw: Any, component: str, key: str) -> FailureMode:
    _expect(raw, dict, key)
    check_keys(raw, _MODE_KEYS, key)
    for name in _MODE_REQUIRED:
        if name not in raw:
            raise ConfigError(f"{key}: missing field {name!r}")
    mode_id = _text(raw["id"], f"{key}.id")
    if not _ID_RE.match(mode_id):
        raise ConfigError(f"{key}.id: {mode_id!r} is not lower case letters, digits and "
                          f"underscores starting with a letter")
    sig = raw["signature"]
    _expect(sig, dict, f"{key}.signature")
    check_keys(sig, _SIGNATURE_KEYS, f"{key}.signature")
    for name in _SIGNATURE_KEYS:
        if name not in sig:
            raise ConfigError(f"{key}.signature: missing field {name!r}")
    comps = sig["components"]
    _expect(comps, list, f"{key}.signature.components")
    if not comps:
        raise ConfigError(f"{key}.signature.components: at least one component is required")
    for c in comps:
        if c not in COMPONENTS:
            raise ConfigError(f"{key}.signature.components: unknown component {c!r}"
                              f"{closest(str(c), COMPONENTS)}; allowed: {', '.join(COMPONENTS)}")
    ranges = sig["sectors_deg"]
    _expect(ranges, list, f"{key}.signature.sectors_deg")
    if not ranges:
        raise ConfigError(f"{key}.signature.sectors_deg: at least one [start, end] range "
                          f"is required")
    parsed_ranges = []
    for r in ranges:
        ok = (isinstance(r, list) and len(r) == 2
              and all(isinstance(v, int | float) and not isinstance(v, bool) for v in r))
        if not ok or not (0.0 <= r[0] < r[1] <= CYCLE_DEG):
            raise ConfigError(f"{key}.signature.sectors_deg: range {r!r} must be "
                              f"[start, end] with 0 <= start < end <= 720 (deg)")
        parsed_ranges.append((float(r[0]), float(r[1])))
    kind = sig["kind"]
    if kind not in KINDS:
        raise ConfigError(f"{key}.signature.kind: {kind!r} is not one of {', '.join(KINDS)}")
    actions = raw["actions"]
    _expect(actions, dict, f"{key}.actions")
    allowed = [str(level) for level in LEVELS]
    for level_key in actions:
        if level_key not in allowed:
            raise ConfigError(f"{key}.actions: bad risk level {level_key!r}; "
                              f"levels are {', '.join(allowed)}")
    for level_key in allowed:
        if level_key not in actions:
            raise ConfigError(f"{key}.actions: missing action for risk level {level_key}")
    return FailureMode(
        id=mode_id,
        name=_text(raw["name"], f"{key}.name"),
        component=component,
        cause=_text(raw["cause"], f"{key}.cause"),
        local_effect=_text(raw["local_effect"], f"{key}.local_effect"),
        end_effect=_text(raw["end_effect"], f"{key}.end_effect"),
        severity=_rating(raw["severity"], f"{key}.severity"),
        detection=_rating(raw["detection"], f"{key}.detection"),
        signature=Signature(tuple(comps), tuple(parsed_ranges), kind),
        actions={int(k): _text(actions[k], f"{key}.actions.{k}") for k in allowed},
        source=_text(raw.get("source", ""), f"{key}.source", allow_empty=True),
    )


def _expect(value: Any, typ: type, key: str) -> None:
    names = {dict: "table", list: "array", str: "string"}
    if not isinstance(value, typ):
        raise ConfigError(f"{key}: expected a {names.get(typ, typ.__name__)}, "
                          f"got {type(value).__name__} {value!r}")


def _text(value: Any, key: str, allow_empty: bool = False) -> str:
    _expect(value, str, key)
    text = " ".join(value.split())
    if not text and not allow_empty:
        raise ConfigError(f"{key}: must not be empty")
    return text


def _rating(value: Any, key: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= 10:
        raise ConfigError(f"{key}: expected an integer 1..10, got {value!r}")
    return int(value)


class AnomalyLike(Protocol):
    """What :func:`action_for` reads of an anomaly
    (:class:`enginehealth.inference.diagnosis.anomaly.Anomaly` is one): whether it is
    flagged and its kind."""

    @property
    def flag(self) -> bool: ...

    @property
    def kind(self) -> str: ...


def action_for(component: str, anomaly: AnomalyLike, source: str | None,
               match: Match | None, level: int) -> tuple[str, str]:
    """The failure-mode name and the action for a judged component at risk ``level``:
    ``"none"`` and the level's action without an anomaly; "transmitted from" the
    ``source`` and no separate action for a rise fed by another component; the matched
    mode's name and action at the level; "unclassified" with the level's action and an
    inspection of the part when no mode matched."""
    from enginehealth.inference.risk.matrix import RISK_LEVELS

    generic = RISK_LEVELS[level].action
    if not anomaly.flag:
        return "none", generic
    if source is not None:
        src = source.replace("_", " ")
        return (f"transmitted from {source}",
                f"No separate action: this rise follows the {src} finding through the "
                f"engine's couplings; recheck after the {src} is corrected.")
    if match is None:
        return ("unclassified",
                f"{generic} Inspect the {component.replace('_', ' ')}: its vibration departs "
                f"from the healthy baseline ({anomaly.kind}).")
    return match.mode.name, match.mode.action(level)
