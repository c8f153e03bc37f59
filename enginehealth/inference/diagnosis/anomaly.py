"""Anomaly against the healthy baseline: has a component's vibration changed, and how?

ISO 10816-6 warns that valve and piston faults may not show in broadband casing
vibration, and the source study's piston fault stays inside the standard's Good /
Satisfactory zones. A fixed zone table therefore misses it; a comparison with the same
engine's healthy vibration at the same speed does not. This module compares one
component's signal with the healthy baseline's and says whether, where and in what way
it departs.

What is compared
----------------
The features of each signal (:mod:`~enginehealth.inference.diagnosis.features`, the
stage before): the band-limited velocity RMS, the RMS in each of the 16 crank-angle
sectors of 45 degrees, the kurtosis, the crest factor, the spectral centroid of the ISO
band and the peak in each sector. A measured record's change is decided from its
evidence (:func:`measured_anomalies`: the level statistics and shape tests of
:mod:`~enginehealth.inference.diagnosis.evidence`), the whole-band comparison kept for
the ratio it reports.

Two kinds of change are told apart, as the source study tells its two faults apart:

``amplitude``
    the level rises (the piston fault "changes amplitude most");
``spread``
    the energy spreads: spikes, a more impulsive waveform, energy moved to higher
    frequencies (the crankshaft fault "changes how vibration spreads").

Thresholds (:class:`AnomalyThresholds`) and why
------------------------------------------------
``overall_ratio = 1.25``
    ISO 10816-1 / 10816-3 ("criterion II", change in vibration magnitude) regard a
    change from the established baseline of more than 25 % of the zone B upper limit as
    significant even while the level stays inside a zone, and 25 % above baseline is the
    usual trending alarm of condition monitoring. Here the 25 % is taken of the baseline
    itself: the TF85 is below the standard's scope (its zones are a convention) and its
    healthy levels sit deep in zone A, where 25 % of the zone B limit (1.1 mm/s) would
    hide the study's piston fault. A ratio of 1.25 is about 2 dB of velocity.
``sector_ratio = 1.5`` with ``sector_min_fraction = 0.5``
    a sector is one sixteenth of the cycle, so its RMS scatters more than the overall
    value and a fault confined to it (piston slap over 135–360 deg) dilutes in the
    overall RMS; a stricter 50 % rise is asked of a sector, and only where the sector
    carries meaningful energy: its RMS must be at least half the baseline's overall
    RMS (at least a quarter of an average sector's energy), so that quiet sectors
    doubling from almost nothing do not count. Sector ratios are regularised,
    ``(s + e) / (b + e)`` with ``e = 0.05`` times the baseline's overall RMS, for the
    same reason.
``kurtosis_rise = 1.0``
    kurtosis is 1.5 for a pure tone and 3 for Gaussian noise; impulsive (bearing-defect)
    vibration is usually taken as above 4. A rise of 1.0 is two thirds of the way from
    a tone to noise, far beyond the scatter of a repeated healthy cycle (which is zero
    for the deterministic model).
``crest_ratio = 1.5``
    spikes raise the peak-to-RMS ratio, but so does a level rise confined to part of the
    cycle: a sine doubled over a fraction ``p`` of the cycle has crest factor
    ``2 sqrt(2) / sqrt(1 + 3 p)``, 44 % above the sine's for ``p = 5/16`` (the study's
    135–360 deg piston fault). A rise must exceed 50 % to count as spikes. The same
    construction bounds the kurtosis: ``1.5 (1 + 15 p) / (1 + 3 p)^2`` rises by at most
    0.84 over any ``p``, below ``kurtosis_rise``.
``centroid_ratio = 1.25``
    the same 25 % significance as the level, applied to the spectral centroid (energy
    moved up in frequency); it is scale-free, so a pure level change leaves it at 1.
``peak_ratio = 1.5``
    used only to say *where* a spread anomaly sits: sectors whose peak grew by 50 % and
    exceeds the baseline's largest peak of the whole cycle.

A rise in level (``amplitude``) is flagged by the overall ratio or by any meaningful
sector; a spread by kurtosis, crest factor or centroid. Both together give kind
``"both"``. Decreases are not flagged. Comparing a signal with itself gives ratios of
exactly 1 and changes of exactly 0, so a healthy scenario, its own baseline, never flags.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from enginehealth import COMPONENTS
from enginehealth.cycle import CYCLE_DEG, N_SECTORS, sector_width_deg
from enginehealth.errors import InputError
from enginehealth.inference.diagnosis.evidence import (
    SECTOR_MIN_SNR,
    SECTOR_NOISE_ALPHA,
    SPEED_NOT_CONFIRMED,
    MeasuredEvidence,
    PhaseInfo,
    background_excess,
    sector_heard,
)
from enginehealth.inference.diagnosis.features import Features, signal_features
from enginehealth.signals.record import VibrationRecord

#: Sector width of the crank-angle analysis [deg] (16 sectors over the 720-degree cycle).
SECTOR_DEG = sector_width_deg(N_SECTORS)

#: Below this RMS [mm/s] a signal counts as silent; a silent baseline makes ratios undefined.
SILENT_MM_S = 1e-6


@dataclass(frozen=True)
class AnomalyThresholds:
    """Thresholds of the comparison with the baseline (justified in the module docstring).

    Attributes
    ----------
    overall_ratio : float
        Overall velocity RMS / baseline RMS that flags an amplitude anomaly [-].
    sector_ratio : float
        Sector RMS ratio that flags an amplitude anomaly in that sector [-].
    sector_min_fraction : float
        A sector counts only when its RMS is at least this fraction of the baseline's
        overall RMS [-].
    sector_floor_fraction : float
        Regularisation ``e`` of sector ratios as a fraction of the baseline's overall RMS [-].
    kurtosis_rise : float
        Increase of kurtosis over the baseline that flags a spread anomaly [-].
    crest_ratio : float
        Crest factor / baseline crest factor that flags a spread anomaly [-].
    centroid_ratio : float
        Spectral centroid / baseline centroid that flags a spread anomaly [-].
    peak_ratio : float
        Sector peak / baseline sector peak that places a spread anomaly in a sector [-].
    """

    overall_ratio: float = 1.25
    sector_ratio: float = 1.5
    sector_min_fraction: float = 0.5
    sector_floor_fraction: float = 0.05
    kurtosis_rise: float = 1.0
    crest_ratio: float = 1.5
    centroid_ratio: float = 1.25
    peak_ratio: float = 1.5


DEFAULT_THRESHOLDS = AnomalyThresholds()


@dataclass(frozen=True)
class Anomaly:
    """How a component's vibration departs from the healthy baseline at the same speed.

    Attributes
    ----------
    component : str
        Component compared.
    flag : bool
        True when any threshold is crossed.
    kind : str
        ``"none"``, ``"amplitude"``, ``"spread"`` or ``"both"``.
    deviation_ratio : float
        Velocity RMS / baseline velocity RMS [-].
    vrms_mm_s, baseline_vrms_mm_s : float
        The two RMS values [mm/s].
    sector_ratios : tuple of float
        Regularised sector RMS ratios [-], one per 45-degree sector.
    sectors : tuple of int
        0-based indices of the sectors where the anomaly shows (sector ``i`` covers
        ``[45 i, 45 (i + 1))`` degrees).
    kurtosis_change : float
        Kurtosis minus the baseline's [-].
    crest_ratio, centroid_ratio : float
        Crest factor and spectral centroid relative to the baseline [-].
    amplitude, spread : bool
        Which kind of evidence crossed its threshold.
    explanation : str
        One paragraph for the reports.
    sector_vrms_mm_s, baseline_sector_vrms_mm_s : tuple of float
        Band-limited RMS of each 45-degree sector of the signal and of its baseline
        [mm/s] (empty where not known), the values ``sector_ratios`` regularises.
    attribution : str
        How the source of this anomaly was decided, when not by the largest-change rule
        (:mod:`enginehealth.inference.diagnosis.signatures`); empty otherwise.
    """

    component: str
    flag: bool
    kind: str
    deviation_ratio: float
    vrms_mm_s: float
    baseline_vrms_mm_s: float
    sector_ratios: tuple[float, ...]
    sectors: tuple[int, ...]
    kurtosis_change: float
    crest_ratio: float
    centroid_ratio: float
    amplitude: bool
    spread: bool
    explanation: str = field(default="", compare=False)
    sector_vrms_mm_s: tuple[float, ...] = ()
    baseline_sector_vrms_mm_s: tuple[float, ...] = ()
    attribution: str = field(default="", compare=False)

    @property
    def sector_ranges_deg(self) -> list[tuple[float, float]]:
        """The flagged sectors merged into contiguous crank-angle ranges [deg]."""
        return sector_ranges(self.sectors, len(self.sector_ratios))


def sector_ranges(sectors: tuple[int, ...] | list[int], n_sectors: int = 16
                  ) -> list[tuple[float, float]]:
    """Merge 0-based sector indices into contiguous ``(start, end)`` ranges [deg]."""
    width = CYCLE_DEG / n_sectors
    out: list[tuple[float, float]] = []
    for i in sorted(set(sectors)):
        lo, hi = i * width, (i + 1) * width
        if out and abs(out[-1][1] - lo) < 1e-9:
            out[-1] = (out[-1][0], hi)
        else:
            out.append((lo, hi))
    return out


def format_ranges(ranges: list[tuple[float, float]]) -> str:
    """``[(135, 360)]`` -> ``"135–360°"``; empty -> ``"whole cycle"``."""
    if not ranges:
        return "whole cycle"
    return ", ".join(f"{a:g}–{b:g}°" for a, b in ranges)


def sector_flag_levels(baseline_sector_rms_mm_s: np.ndarray | tuple[float, ...],
                       baseline_vrms_mm_s: float,
                       thresholds: AnomalyThresholds = DEFAULT_THRESHOLDS) -> np.ndarray:
    """The least sector RMS [mm/s] at which :func:`compare_features` flags each sector as
    an amplitude anomaly: the regularised ratio reaches ``sector_ratio`` and the sector
    carries ``sector_min_fraction`` of the baseline's overall RMS (module docstring).

    Parameters
    ----------
    baseline_sector_rms_mm_s : array_like
        The baseline's RMS in each sector [mm/s].
    baseline_vrms_mm_s : float
        The baseline's overall velocity RMS [mm/s].
    thresholds : AnomalyThresholds
        The thresholds the comparison used.

    Returns
    -------
    ndarray
        One level per sector [mm/s]; a sector at or above it is flagged (to rounding).
    """
    th = thresholds
    b = np.asarray(baseline_sector_rms_mm_s, dtype=float)
    eps = th.sector_floor_fraction * baseline_vrms_mm_s + SILENT_MM_S
    return np.maximum(th.sector_ratio * (b + eps) - eps,
                      th.sector_min_fraction * baseline_vrms_mm_s)


def _ratio(value: float, base: float, floor: float) -> float:
    """``value / base`` with a silent baseline handled: 1 when both are below ``floor``."""
    if base <= floor:
        return 1.0 if value <= floor else value / floor
    return value / base


def _finite(value: float) -> float:
    """NaN (the shape statistics of a silent signal) counts as 0."""
    return float(value) if np.isfinite(value) else 0.0


def _difference(value: float, base: float) -> float:
    """``value - base``; 0 when either is undefined (a silent signal has no kurtosis)."""
    return float(value - base) if np.isfinite(value) and np.isfinite(base) else 0.0


def compare_features(component: str, features: Features, baseline: Features,
                     thresholds: AnomalyThresholds = DEFAULT_THRESHOLDS) -> Anomaly:
    """Compare one component's features with its healthy baseline's.

    Parameters
    ----------
    component : str
        Component name (one of ``COMPONENTS``), used in the explanation.
    features, baseline : Features
        Of the signal under test and of the healthy baseline at the same speed.
    thresholds : AnomalyThresholds
        Decision thresholds.

    Returns
    -------
    Anomaly
    """
    if component not in COMPONENTS:
        raise InputError(f"unknown component {component!r}; allowed: {', '.join(COMPONENTS)}")
    n = len(features.sector_rms_mm_s)
    if n != len(baseline.sector_rms_mm_s):
        raise InputError(f"{component}: {n} sectors against {len(baseline.sector_rms_mm_s)} "
                         f"in the baseline")
    th = thresholds
    vb = baseline.vrms_mm_s
    ratio = _ratio(features.vrms_mm_s, vb, SILENT_MM_S)

    s = np.asarray(features.sector_rms_mm_s)
    b = np.asarray(baseline.sector_rms_mm_s)
    eps = th.sector_floor_fraction * vb + SILENT_MM_S
    sector_ratios = (s + eps) / (b + eps)
    meaningful = s >= th.sector_min_fraction * vb
    amp_sectors = np.flatnonzero((sector_ratios >= th.sector_ratio) & meaningful)

    kurt_change = _difference(features.kurtosis, baseline.kurtosis)
    crest = _ratio(_finite(features.crest_factor), _finite(baseline.crest_factor), 1e-12)
    centroid = _ratio(features.centroid_hz, baseline.centroid_hz, 1e-12)

    amplitude = bool(ratio >= th.overall_ratio or amp_sectors.size > 0)
    spread = bool(kurt_change >= th.kurtosis_rise or crest >= th.crest_ratio
                  or centroid >= th.centroid_ratio)
    sectors = set(int(i) for i in amp_sectors)
    if spread:
        p = np.asarray(features.sector_peak_mm_s)
        pb = np.asarray(baseline.sector_peak_mm_s)
        peps = th.sector_floor_fraction * float(pb.max(initial=0.0)) + SILENT_MM_S
        spikes = np.flatnonzero(((p + peps) / (pb + peps) >= th.peak_ratio)
                                & (p >= pb.max(initial=0.0)))
        sectors.update(int(i) for i in spikes)
    kind = {(False, False): "none", (True, False): "amplitude",
            (False, True): "spread", (True, True): "both"}[(amplitude, spread)]
    sector_tuple = tuple(sorted(sectors))
    explanation = _explain(component, kind, ratio, features, baseline, sector_ratios,
                           sector_tuple, kurt_change, crest, centroid, th)
    return Anomaly(
        component=component, flag=kind != "none", kind=kind, deviation_ratio=float(ratio),
        vrms_mm_s=features.vrms_mm_s, baseline_vrms_mm_s=vb,
        sector_ratios=tuple(float(v) for v in sector_ratios), sectors=sector_tuple,
        kurtosis_change=float(kurt_change), crest_ratio=float(crest),
        centroid_ratio=float(centroid), amplitude=amplitude, spread=spread,
        explanation=explanation,
        sector_vrms_mm_s=tuple(float(v) for v in features.sector_rms_mm_s),
        baseline_sector_vrms_mm_s=tuple(float(v) for v in baseline.sector_rms_mm_s),
    )


def _change_text(name: str, value: float, base: float, unit: str = "") -> str:
    """``"kurtosis 22.60 -> 7.39"``: the record's value after the baseline's, in words
    where one of them is undefined (a silent signal has no kurtosis or crest factor)."""
    if not (math.isfinite(value) and math.isfinite(base)):
        return f"{name} not defined (a silent signal)"
    return f"{name} {base:.2f} -> {value:.2f}{unit}"


def _explain(component: str, kind: str, ratio: float, f: Features, b: Features,
             sector_ratios: np.ndarray, sectors: tuple[int, ...], kurt_change: float,
             crest: float, centroid: float, th: AnomalyThresholds) -> str:
    """One paragraph: each quantity as baseline -> record, its change and the limit that
    flags it (a kurtosis change is a difference, the others are ratios)."""
    n = len(sector_ratios)
    worst = int(np.argmax(sector_ratios))
    w = CYCLE_DEG / n
    facts = (f"velocity RMS {b.vrms_mm_s:.3f} -> {f.vrms_mm_s:.3f} mm/s ({ratio:.2f} x the "
             f"healthy baseline, limit {th.overall_ratio:g} x); largest 45° sector ratio "
             f"{sector_ratios[worst]:.2f} x at {worst * w:g}–{(worst + 1) * w:g}° (limit "
             f"{th.sector_ratio:g} x); {_change_text('kurtosis', f.kurtosis, b.kurtosis)} "
             f"(change {kurt_change:+.2f}, limit {th.kurtosis_rise:+.1f}); "
             f"{_change_text('crest factor', f.crest_factor, b.crest_factor)} ({crest:.2f} x, "
             f"limit {th.crest_ratio:g} x); "
             f"{_change_text('spectral centroid', f.centroid_hz, b.centroid_hz, ' Hz')} "
             f"({centroid:.2f} x, limit {th.centroid_ratio:g} x)")
    if kind == "none":
        return f"{component}: no significant change from the healthy baseline — {facts}."
    what = {"amplitude": "the vibration level rose",
            "spread": "the vibration spread across frequency (spikes, impulsiveness)",
            "both": "the vibration level rose and spread across frequency"}[kind]
    where = format_ranges(sector_ranges(sectors, n))
    return f"{component}: anomaly — {what}, at {where} of the 720° cycle; {facts}."


def detect_anomaly(signal_mm_s: np.ndarray, baseline_mm_s: np.ndarray, fs_hz: float,
                   rpm: float, crank_deg: np.ndarray, baseline_crank_deg: np.ndarray,
                   component: str, thresholds: AnomalyThresholds = DEFAULT_THRESHOLDS
                   ) -> Anomaly:
    """Compare a component's velocity signal with the healthy baseline's at the same speed.

    Parameters
    ----------
    signal_mm_s, baseline_mm_s : ndarray
        Velocity of the component under test and of the healthy baseline [mm/s].
    fs_hz : float
        Sample rate of both [Hz].
    rpm : float
        Crank speed of both [rev/min].
    crank_deg, baseline_crank_deg : ndarray
        Crank angle of each sample, 0 <= angle < 720 [deg].
    component : str
        Component name.
    thresholds : AnomalyThresholds
        Decision thresholds.

    Returns
    -------
    Anomaly
    """
    f = signal_features(signal_mm_s, fs_hz, rpm, crank_deg)
    b = signal_features(baseline_mm_s, fs_hz, rpm, baseline_crank_deg)
    return compare_features(component, f, b, thresholds)


def measured_anomaly(component: str, whole_band: Anomaly, ev: MeasuredEvidence,
                      phase: PhaseInfo, local_excess: str | None = None) -> Anomaly:
    """A measured component's anomaly: the level from the statistics of its synchronous
    part or from its own non-synchronous rise (``local_excess``), the shape (kurtosis,
    crest factor, centroid) from the synchronous part; the ratio reported stays the
    whole band's."""
    v = ev.verdicts[component]
    shape = compare_features(component, ev.sync_features[component],
                             ev.base_sync_features[component])
    overall_up = bool(v.overall.flag and v.overall.direction == "increase")
    heard = sector_heard(ev.sync[component])
    unheard = [t.label for k, t in enumerate(v.sector_tests)
               if t.flag and t.direction == "increase" and not heard[k]]
    if phase.reliable:
        # a sector rise counts only where the synchronous level is above the average's
        # own noise (evidence.SECTOR_MIN_SNR)
        level_sectors = [k for k, t in enumerate(v.sector_tests)
                         if t.flag and t.direction == "increase" and heard[k]]
        amplitude = overall_up or bool(level_sectors)
    else:  # sector verdicts withheld: the overall level alone
        amplitude = bool(v.overall.flag and v.overall.direction == "increase")
        level_sectors = []
    amplitude = amplitude or local_excess is not None
    spread = ev.shape[component].spread
    kind = {(False, False): "none", (True, False): "amplitude",
            (False, True): "spread", (True, True): "both"}[(amplitude, spread)]
    sectors = set(level_sectors)
    if spread and phase.reliable:
        sectors.update(shape.sectors)
    sync = ev.sync[component]
    sync_rose = (overall_up or bool(level_sectors)) if phase.reliable else overall_up
    level_text = ("the engine-synchronous vibration level rose" if sync_rose or not
                  local_excess else "its own vibration off the engine orders rose")
    head = ("no significant change from the healthy baseline" if kind == "none" else
            {"amplitude": f"anomaly — {level_text}",
             "spread": "anomaly — the vibration spread across frequency (spikes)",
             "both": "anomaly — the level rose and spread across frequency"}[kind])
    explanation = (
        f"{component}: {head}. Whole-band RMS {whole_band.vrms_mm_s:.3f} mm/s "
        f"({whole_band.deviation_ratio:.2f} x the baseline's); synchronous part "
        f"{sync.sync_rms:.3f} mm/s, non-synchronous background {sync.background_rms:.3f} "
        f"mm/s over {sync.n_cycles} cycles. Level test: {v.explanation}. Shape test, "
        f"{ev.shape[component].explanation}."
        + (f" Off the engine orders: {local_excess}." if local_excess else "")
        + (f" Not counted: {', '.join(unheard)} rose within the noise left in its cycle "
           f"average ({SECTOR_MIN_SNR:g} noise errors, or the level such noise reaches once "
           f"in {1 / SECTOR_NOISE_ALPHA:,.0f} averages: leftover noise, not the engine)."
           if unheard else "")
        + ("" if phase.reliable else f" Crank phase: {phase.explanation}."))
    return replace(whole_band, flag=kind != "none", kind=kind,
                   sector_ratios=tuple(float(t.ratio) for t in v.sector_tests),
                   sectors=tuple(sorted(sectors)), kurtosis_change=shape.kurtosis_change,
                   crest_ratio=shape.crest_ratio, centroid_ratio=shape.centroid_ratio,
                   amplitude=amplitude, spread=spread, explanation=explanation)

def speed_withheld_anomaly(anomaly: Anomaly) -> Anomaly:
    """An anomaly verdict withheld because the record's speed is not confirmed: no flag,
    the measured levels kept, the explanation saying why."""
    return replace(anomaly, flag=False, kind="none", sectors=(), amplitude=False,
                   spread=False, explanation=(
                       f"{anomaly.component}: not judged against the baseline — the record "
                       "does not show the speed it was given, so its cycles, crank angles "
                       "and baseline are in doubt (whole-band RMS "
                       f"{anomaly.vrms_mm_s:.3f} mm/s, {anomaly.deviation_ratio:.2f} x the "
                       "baseline's at the speed given)."))


def measured_anomalies(record: VibrationRecord, found: Mapping[str, Anomaly],
                       ev: MeasuredEvidence, phase: PhaseInfo,
                       features: Mapping[str, Features], base_features: Mapping[str, Features]
                       ) -> tuple[dict[str, Anomaly], dict[str, str]]:
    """A measured record's anomalies from its evidence (:func:`measured_anomaly` of each
    component in ``found``, its whole-band comparison with the baseline; withheld when the
    speed is not confirmed), and the components flagged by their own rise off the engine
    orders with the reason (:func:`background_excess`; none without an established
    phase)."""
    ok = list(found)
    local = background_excess(
        {c: ev.sync[c] for c in ok}, {c: base_features[c].vrms_mm_s for c in ok},
        {c: features[c].vrms_mm_s for c in ok}, record.fs_hz, record.rpm) \
        if phase.reliable else {}
    out = {c: measured_anomaly(c, found[c], ev, phase, local.get(c)) for c in ok}
    if phase == SPEED_NOT_CONFIRMED:
        out = {c: speed_withheld_anomaly(a) for c, a in out.items()}
    return out, local


#: A flagged component whose level change is below this fraction of the largest change
#: in the same record is taken as fed by that component rather than as a source itself.
#: Vibration generated at one part loses energy along every transmission path (the
#: couplings of the model, the structure of the engine), so the source shows the largest
#: relative change; within 20 % of it a second, independent source stays possible.
TRANSMITTED_FRACTION = 0.8
#: A component without a flag of its own is still the source of a flagged neighbour's
#: rise when its own level rose by at least this fraction and more than the neighbour's
#: by :data:`TRANSMITTED_FRACTION`. A worn main bearing raises the crankshaft's level
#: over the whole cycle by about 10 % at a quarter of the preset's clearance (inside the
#: 10 % margin of the level test against the model) while the piston, fed through the
#: connecting rod, shows the same fault as a 2x rise in the one sector before firing TDC,
#: which alone passes its test. 5 % is an *estimate*: half the level test's 10 % overall
#: margin against the model. It never decides whether a record raises an alarm, only which
#: part is named once a neighbour is flagged. Caveat (model, measured): the engine's load
#: alone moves the crankshaft's level by -14 to +16 % and the piston's by -10 to +12 %
#: between load 0.5 and 1.0 against the baseline's 0.75, so a record at another load than
#: its baseline's can name the crankshaft for a flagged piston; give ``--load``.
UNFLAGGED_SOURCE_CHANGE = 0.05


def attribute_sources(anomalies: dict[str, Anomaly],
                      fraction: float = TRANSMITTED_FRACTION,
                      changes: Mapping[str, float] | None = None,
                      unflagged_min_change: float | None = None) -> dict[str, str | None]:
    """For each flagged component, the component it is transmitted from (None = a source).

    The source is the flagged component with the largest level change ``ratio - 1``;
    another flagged component is *transmitted* when its own change is below ``fraction``
    of the source's. ``ratio`` is ``changes[c]`` where given (a measured record passes the
    ratio of its synchronous levels: sensor noise and ship background inflate every
    channel's whole-band ratio by their own share and so blur which part changed most),
    else the whole-band ``deviation_ratio``. With ``unflagged_min_change``, a component
    without a flag whose change is at least that competes as the source too (a flagged
    component may then map to a component that is not flagged: the caller flags it as
    the source, see :data:`UNFLAGGED_SOURCE_CHANGE`). Components without a flag map to
    None.
    """
    if not 0.0 < fraction <= 1.0:
        raise InputError(f"attribute_sources: fraction = {fraction!r} must be in (0, 1]")
    known = dict(changes or {})
    ratio = {c: known.get(c, a.deviation_ratio) for c, a in anomalies.items()}
    flagged = [c for c, a in anomalies.items() if a.flag]
    out: dict[str, str | None] = {c: None for c in anomalies}
    candidates = list(flagged)
    if unflagged_min_change is not None and flagged:
        candidates += [c for c, a in anomalies.items()
                       if not a.flag and ratio[c] - 1.0 >= unflagged_min_change]
    if len(candidates) < 2:
        return out
    source = max(candidates, key=lambda c: (ratio[c], -COMPONENTS.index(c)
                                            if c in COMPONENTS else 0))
    top = ratio[source] - 1.0
    if top <= 0.0:
        return out
    for c in flagged:
        if c != source and (ratio[c] - 1.0) < fraction * top:
            out[c] = source
    return out
