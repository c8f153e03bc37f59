"""What a measured record can be trusted for, before and behind each judgement.

A simulated record knows its crank angle exactly, has no sensor and no background; a
measured one has none of these guarantees. For a measured record
(``provenance["source"] == "measurement"``)
:func:`enginehealth.inference.diagnosis.pipeline.diagnose` uses the steps here, in this
order:

1. **Sensor checks** (:func:`sensor_verdict`). The checks that need the raw channel
   (dead, flat, clipped against full scale, mains pickup) were made when the file was
   read (``provenance["sensor_checks"]``); here the ones that need the baseline are added
   (disconnected, implausibly low). A channel that fails is a *sensor fault*: it is
   reported with its own action and never judged as a healthy or a faulty component.
2. **Crank phase** (:func:`align_phase`). With a once-per-cycle TDC pulse the phase is
   known. Otherwise the record's cycle average (all channels that passed their checks)
   is aligned with the baseline's by circular cross-correlation over 720 degrees
   (:func:`enginehealth.inference.diagnosis.phase.estimate_phase`); a once-per-revolution pulse only
   leaves firing against gas-exchange TDC open (:func:`~enginehealth.inference.diagnosis.phase.
   resolve_revolution`). The record is then trimmed to start at firing TDC. Below
   :data:`~enginehealth.inference.diagnosis.phase.PHASE_MIN_CONFIDENCE` the phase is left as
   assumed and every sector-based verdict and failure-mode match is withheld; overall
   RMS, zone, impact and risk still stand.
3. **Synchronous and background**
   (:func:`~enginehealth.inference.diagnosis.synchronous.synchronous_average`). Averaging
   over the record's cycles separates what the engine makes (synchronous, repeats every
   cycle) from non-synchronous ship background and sensor noise. The ISO RMS and zone stay
   on the whole band signal, as the standard defines them; level statistics and shape
   judgements use the synchronous part; both levels are reported.
4. **Statistics** (:func:`enginehealth.inference.diagnosis.statistics.compare_levels`). The
   synchronous overall and 16 sector levels are tested against the baseline's with the
   record's own cycle-to-cycle scatter, Sidak-corrected so that a healthy engine raises a
   component anomaly in at most 1 % of records (:data:`FALSE_ALARM_RATE`); against the
   model a change must also exceed the model-uncertainty margins (x1.25 overall, x1.5 per
   sector); against an earlier record of the engine it must exceed the repeatability of
   a measurement point between sessions (:data:`REPEATABILITY_MARGINS`, x1.10 overall,
   x1.25 per sector: remounting, temperature, load; an *estimate* until a site measures
   its own), because the within-record scatter does not see those and would call a 3 %
   difference between two quiet records "significant".
5. **Local non-synchronous rise** (:func:`background_excess`). A fault can raise a
   part's vibration mostly *off* the engine orders (rough piston/liner contact, a
   chaotic slap: the piston preset's background is 1.5x the healthy level while its
   synchronous part rises only 1.3x), which the synchronous test cannot see. Ship
   background and sensor noise reach every channel; a rise of one channel's
   non-synchronous level far above the others' is the part's own. It is flagged when
   the channel's whole-band RMS exceeds the model margin (x1.25) with significance
   (per-cycle scatter, the record's Sidak threshold), the channel sees the engine (its
   synchronous part at least half the healthy level; the crank phase established), and
   its background, relative to the healthy level, is at least :data:`BACKGROUND_EXCESS_MIN` and
   :data:`BACKGROUND_EXCESS_FACTOR` times the median of the other channels' (three or
   more channels that passed their checks) — in the whole band, or above
   :data:`BACKGROUND_MIN_CENTROID_HZ` (:func:`background_high_fraction`), where sensor
   noise integrated from acceleration and the ship's low background raise every channel
   little, so that a noisy neighbour channel does not hide the part's own rise.
6. **Shape** (:func:`shape_tests`). Kurtosis, crest factor and spectral centroid of the
   synchronous cycle count as "spread" only when their change exceeds the fixed threshold
   of :mod:`enginehealth.inference.diagnosis.anomaly` (+1, x1.5, x1.25) by ``z_crit`` jackknife
   standard errors (leave-one-cycle-out averages of record and baseline), ``z_crit`` from
   the same Sidak family (20 tests per component: 17 levels and 3 shape statistics).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np

from enginehealth.cycle import CYCLE_DEG, N_SECTORS
from enginehealth.errors import InputError
from enginehealth.inference.diagnosis.features import Features, signal_features
from enginehealth.inference.diagnosis.phase import (
    PHASE_MIN_CONFIDENCE,
    estimate_phase,
    resolve_revolution,
)
from enginehealth.inference.diagnosis.sensor_check import check_disconnected, check_low
from enginehealth.inference.diagnosis.statistics import (
    DEFAULT_ALPHA,
    MODEL_MARGINS,
    SILENT_MM_S,
    TESTS_PER_COMPONENT,
    LevelVerdict,
    Margins,
    compare_levels,
)
from enginehealth.inference.diagnosis.synchronous import (
    SynchronousAverage,
    SyncLevels,
    as_cycles,
    sync_levels,
    synchronous_average,
)
from enginehealth.signals.metrics import band_limited
from enginehealth.signals.record import VibrationRecord

#: Family-wise false-alarm probability of one record's component anomalies [-].
FALSE_ALARM_RATE = DEFAULT_ALPHA

#: Minimum changes against an earlier record of the same engine: session-to-session
#: repeatability of a measurement point (*estimate*, module docstring step 4).
REPEATABILITY_MARGINS = Margins(math.log(1.10), math.log(1.25))

#: ``provenance["phase_source"]`` values: how the crank angle of a record is known.
PHASE_SOURCES = ("model", "tdc_pulse", "rev_pulse", "assumed")


@dataclass(frozen=True)
class PhaseInfo:
    """How a record's crank angle is known.

    Attributes
    ----------
    source : str
        ``"model"`` (simulated), ``"pulse"`` (once-per-cycle TDC pulse), ``"pulse +
        correlation"`` (once-per-revolution pulse, firing TDC found by correlation),
        ``"estimated"`` (no pulse: correlation with the baseline), ``"assumed"`` (no
        pulse and no usable correlation: firing TDC at the first sample), ``"speed not
        confirmed"`` (:data:`SPEED_NOT_CONFIRMED`).
    offset_deg : float
        Crank angle of the record's first sample found by correlation [deg] (0 when not
        estimated); the record was trimmed to start at firing TDC.
    confidence : float
        1 for a model or a TDC pulse, else the correlation's confidence in [0, 1].
    reliable : bool
        Whether sector verdicts and failure-mode matches stand.
    explanation : str
        One line for the report.
    """

    source: str
    offset_deg: float
    confidence: float
    reliable: bool
    explanation: str


KNOWN_PHASE = PhaseInfo("model", 0.0, 1.0, True, "crank angle exact (simulation)")
#: A record whose told speed its vibration does not show (``provenance["speed_confirmed"]``
#: False, :func:`enginehealth.measurement.processing.track_speed`): its crank-angle grid
#: may be at a speed the engine did not run at, so the crank angle is unknown and, beyond
#: what an unknown phase withholds, so is every verdict against the baseline.
SPEED_NOT_CONFIRMED = PhaseInfo(
    "speed not confirmed", 0.0, 0.0, False,
    "the record does not show the speed it was given, so its cycles and crank angles are "
    "unknown: every verdict against the baseline is withheld")


def is_measured(record: VibrationRecord) -> bool:
    """Whether a record comes from a file (and so needs the checks of this module)."""
    return record.provenance.get("source") == "measurement"


@dataclass(frozen=True)
class SensorVerdict:
    """What the sensor checks say of one channel.

    Attributes
    ----------
    text : str
        ``"ok"`` or the reasons the channel cannot be judged (``"; "``-joined).
    low_level_only : bool
        The only reason is the implausibly low level (:func:`~enginehealth.inference.
        sensor_check.check_low`): a sound sensor on a part a fault has quietened reads
        the same, so the diagnosis may say what the fitted fault predicts there.
    """

    text: str
    low_level_only: bool = False


def sensor_verdict(record: VibrationRecord, component: str, band_mm_s: np.ndarray,
                   baseline_vrms_mm_s: float) -> SensorVerdict:
    """The sensor checks of one channel (module docstring, step 1)."""
    raw = dict(record.provenance.get("sensor_checks", {})).get(component, "ok")
    if raw != "ok":
        return SensorVerdict(raw)
    what = f"{record.name}: {component}"
    s = record.samples_per_cycle
    if baseline_vrms_mm_s <= 0.0 or band_mm_s.size < s:
        return SensorVerdict("ok")
    disconnected = check_disconnected(band_mm_s, s, baseline_vrms_mm_s, what)
    if disconnected:
        return SensorVerdict(disconnected)
    level = float(np.sqrt(np.mean(as_cycles(band_mm_s, s, what) ** 2)))
    low = check_low(level, baseline_vrms_mm_s, what)
    return SensorVerdict(low, low_level_only=True) if low else SensorVerdict("ok")


def _cycle_means(signals: Mapping[str, np.ndarray], components: Sequence[str],
                 s: int) -> np.ndarray:
    return np.stack([as_cycles(signals[c], s).mean(axis=0) for c in components])


def align_phase(record: VibrationRecord, baseline: VibrationRecord,
                band: Mapping[str, np.ndarray], base_band: Mapping[str, np.ndarray],
                components: Sequence[str]) -> tuple[int, PhaseInfo]:
    """Where firing TDC is in a measured record (module docstring, step 2).

    Parameters
    ----------
    record, baseline : VibrationRecord
        The record (its ``provenance["phase_source"]``) and its baseline, which starts at
        firing TDC.
    band, base_band : mapping of str to ndarray
        Their ISO-band velocities [mm/s].
    components : sequence of str
        Channels to correlate (those that passed their sensor checks).

    Returns
    -------
    (start, PhaseInfo)
        The first sample at firing TDC (0 when the phase is known or not reliable) and
        how the phase is known.
    """
    source = record.provenance.get("phase_source", "assumed")
    if not record.provenance.get("speed_confirmed", True):
        return 0, SPEED_NOT_CONFIRMED
    if source == "tdc_pulse":
        return 0, PhaseInfo("pulse", 0.0, 1.0, True,
                            "crank angle from the once-per-cycle TDC pulse")
    s = record.samples_per_cycle
    if not components or record.n_samples < 2 * s:
        return 0, PhaseInfo("assumed", 0.0, 0.0, False, "no channel to estimate the crank "
                            "phase from: firing TDC assumed at the first sample")
    rec_avg = _cycle_means(band, components, s)
    base_avg = _cycle_means(base_band, components, s)
    threshold = f"(confidence threshold {PHASE_MIN_CONFIDENCE:g})"
    if source == "rev_pulse":
        dec = resolve_revolution(rec_avg, base_avg)
        if not dec.reliable:
            return 0, PhaseInfo("pulse, revolution unresolved", 0.0, dec.confidence, False,
                                f"once-per-revolution pulse: firing or gas-exchange TDC "
                                f"could not be told apart by correlation, confidence "
                                f"{dec.confidence:.2f} {threshold}; first pulse taken as "
                                "firing TDC, sector verdicts withheld")
        start = (s // 2) if dec.offset_deg else 0
        return start, PhaseInfo("pulse + correlation", dec.offset_deg, dec.confidence, True,
                                f"once-per-revolution pulse; firing TDC at the "
                                f"{'second' if start else 'first'} pulse by correlation with "
                                f"the baseline (confidence {dec.confidence:.2f} {threshold})")
    est = estimate_phase(rec_avg, base_avg)
    if not est.reliable:
        return 0, PhaseInfo("assumed", est.offset_deg, est.confidence, False,
                            f"no pulse; correlation with the baseline is not conclusive "
                            f"(confidence {est.confidence:.2f} {threshold}): firing TDC "
                            "assumed at the first sample, sector verdicts and failure-mode "
                            "matches withheld")
    k = int(round(est.offset_deg / (CYCLE_DEG / s))) % s
    start = (s - k) % s
    return start, PhaseInfo("estimated", est.offset_deg, est.confidence, True,
                            f"no pulse; crank phase estimated by correlating the cycle "
                            f"average of {est.channels_used} channel(s) with the baseline: "
                            f"the record starts {est.offset_deg:.1f}° after firing TDC "
                            f"(confidence {est.confidence:.2f} {threshold})")


def trimmed(record: VibrationRecord, start: int) -> VibrationRecord:
    """The record from sample ``start`` (firing TDC) on, in whole cycles."""
    s = record.samples_per_cycle
    n = (record.n_samples - start) // s * s
    if start == 0 and n == record.n_samples:
        return record
    keep = slice(start, start + n)
    return replace(record, crank_deg=record.crank_deg[:n],
                   velocity_mm_s={c: v[keep] for c, v in record.velocity_mm_s.items()},
                   provenance={**record.provenance, "trimmed_samples": start})


#: Background (non-synchronous) level relative to the healthy level from which a channel's
#: own non-synchronous rise counts (half the healthy level), and how far above the other
#: channels' median it must be (*estimates*, measured in ``benchmarks.diagnosis``).
BACKGROUND_EXCESS_MIN = 0.5
BACKGROUND_EXCESS_FACTOR = 3.0
#: Channels needed to tell a part's own non-synchronous rise from a shared background.
BACKGROUND_EXCESS_MIN_CHANNELS = 3
#: Least power-weighted mean frequency of a part's own non-synchronous rise [Hz]: sensor
#: noise integrated from acceleration sits at about 46 Hz over 10-1000 Hz and ship
#: structure-borne background is low too, while rough contact and impacts are broadband
#: (the piston preset's background: about 600 Hz). *Estimate*, measured in
#: ``benchmarks.diagnosis``.
BACKGROUND_MIN_CENTROID_HZ = 150.0
#: A rise off the engine orders centred *below* BACKGROUND_MIN_CENTROID_HZ still counts
#: when it is this large in the whole band (x the baseline) and the channel's own (its
#: non-synchronous share BACKGROUND_EXCESS_FACTOR times the other channels' median):
#: ship background reaches every channel. Healthy records can come close on one channel:
#: white sensor noise of 30 % of an impact-dominated channel's acceleration RMS,
#: integrated, put a healthy valve train at 3.2-3.8x its baseline beside 1.2-1.9x on the
#: others (benchmarks.diagnosis, 525 healthy records), hence 5x (about two ISO zones up;
#: an *estimate*). Found on excess valve clearance at 2200 rpm, 10 cycles of a drifting
#: speed with tones and noise: the valve train at 9.8x the baseline in the whole band, its
#: impacts smeared off the average (synchronous part 3.5x, background 9.2x, centred at
#: 72 Hz), read as "no change". It may be the part or its sensor (a loose mount, a
#: cable): the report says both.
LOCAL_LOW_MIN_RATIO = 5.0


def _background_power(avg: SynchronousAverage, fs_hz: float, rpm: float
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Frequencies [Hz] and power of a channel's non-synchronous part within the ISO band
    (summed over cycles)."""
    from enginehealth.signals.band import iso_band_hz

    lo, hi = iso_band_hz(rpm)
    power = np.sum(np.abs(np.fft.rfft(avg.residual, axis=1)) ** 2, axis=0)
    f = np.fft.rfftfreq(avg.residual.shape[1], 1.0 / fs_hz)
    inband = (f >= lo) & (f <= hi)
    return f[inband], power[inband]


def background_centroid_hz(avg: SynchronousAverage, fs_hz: float, rpm: float) -> float:
    """Power-weighted mean frequency of a channel's non-synchronous part within the ISO
    band [Hz]: sensor noise integrated from acceleration and structure-borne ship
    background sit low (white acceleration noise gives about 46 Hz over 10-1000 Hz),
    rough contact and impacts high."""
    f, power = _background_power(avg, fs_hz, rpm)
    total = float(power.sum())
    return float((f * power).sum() / total) if total > 0.0 else 0.0


def background_high_fraction(avg: SynchronousAverage, fs_hz: float, rpm: float) -> float:
    """Fraction of a channel's non-synchronous power within the ISO band that lies above
    :data:`BACKGROUND_MIN_CENTROID_HZ` [-]: where sensor noise integrated from
    acceleration (its velocity power falls as 1/f^2) and the low ship background have
    little, and rough contact and impacts most."""
    f, power = _background_power(avg, fs_hz, rpm)
    total = float(power.sum())
    high = float(power[f >= BACKGROUND_MIN_CENTROID_HZ].sum())
    return high / total if total > 0.0 else 0.0


def background_excess(sync: Mapping[str, SynchronousAverage],
                      baseline_vrms_mm_s: Mapping[str, float],
                      whole_band_vrms_mm_s: Mapping[str, float], fs_hz: float,
                      rpm: float) -> dict[str, str]:
    """Channels whose own non-synchronous level rose (module docstring, step 5):
    component -> the explanation, for those flagged."""
    from enginehealth.inference.diagnosis.statistics import sidak_threshold

    comps = [c for c in sync if baseline_vrms_mm_s.get(c, 0.0) > 0.0]
    if len(comps) < BACKGROUND_EXCESS_MIN_CHANNELS:
        return {}
    share = {c: sync[c].background_rms / baseline_vrms_mm_s[c] for c in comps}
    # the same above BACKGROUND_MIN_CENTROID_HZ, where a shared noise floor has little
    high = {c: share[c] * math.sqrt(background_high_fraction(sync[c], fs_hz, rpm))
            for c in comps}
    _, z = sidak_threshold(FALSE_ALARM_RATE, TESTS_PER_JUDGED_COMPONENT * len(comps))
    margin = MODEL_MARGINS.overall_log
    out: dict[str, str] = {}
    for c in comps:
        others = float(np.median([share[o] for o in comps if o != c]))
        ratio = whole_band_vrms_mm_s[c] / baseline_vrms_mm_s[c]
        logs = np.log(np.maximum(sync[c].cycle_rms, 1e-12))
        se = float(np.std(logs, ddof=1) / math.sqrt(logs.size)) if logs.size > 2 else 0.0
        excess = math.log(ratio) - margin
        significant = excess > 0.0 and (se == 0.0 or excess / se > z)
        engine_seen = sync[c].sync_rms >= BACKGROUND_EXCESS_MIN * baseline_vrms_mm_s[c]
        if not (significant and engine_seen and share[c] >= BACKGROUND_EXCESS_MIN):
            continue
        others_high = float(np.median([high[o] for o in comps if o != c]))
        whole = share[c] >= BACKGROUND_EXCESS_FACTOR * others
        above = high[c] >= BACKGROUND_EXCESS_MIN and \
            high[c] >= BACKGROUND_EXCESS_FACTOR * others_high
        if not (whole or above):
            continue
        centroid = background_centroid_hz(sync[c], fs_hz, rpm)
        low = centroid < BACKGROUND_MIN_CENTROID_HZ
        if low and not (whole and ratio >= LOCAL_LOW_MIN_RATIO):
            continue
        where = (f"{share[c]:.2f}x the healthy level against a median {others:.2f}x on "
                 "the other channels" if whole else
                 f"{high[c]:.2f}x the healthy level above "
                 f"{BACKGROUND_MIN_CENTROID_HZ:g} Hz against a median {others_high:.2f}x "
                 f"on the other channels ({share[c]:.2f}x in the whole band, where "
                 f"sensor noise and ship background raise every channel)")
        bar = f">= {LOCAL_LOW_MIN_RATIO:g}x" if low else f"> {math.exp(margin):.2f}x"
        why = (": low, where ship background sits, but on this channel alone, so the "
               "part's own vibration off the engine orders rose, or its sensor's (check "
               "the mount and the cable as well)" if low else
               f" (above {BACKGROUND_MIN_CENTROID_HZ:g} Hz, where sensor noise and ship "
               "background sit below): the part's own vibration off the engine orders rose")
        out[c] = (f"non-synchronous level {sync[c].background_rms:.3f} mm/s is {where}, "
                  f"and the whole-band RMS is {ratio:.2f}x the baseline's ({bar}, z = "
                  f"{excess / se if se else math.inf:.1f} > {z:.1f}), centred at "
                  f"{centroid:.0f} Hz{why}")
    return out


#: A uniform gain on every channel (another mount, another amplifier gain): the channels'
#: synchronous level ratios agree within 10 %, the common ratio is at least 10 % off 1,
#: and each channel's sector shape (sector level / channel level) agrees within 0.2 of
#: the channel's level in every sector (a fault that doubles one sector of equal share
#: moves it by about 0.8; the measured records' quiet valve-train sectors differ from the
#: model's by about 0.07). *Estimates*; at least 3 channels. When a strict majority of
#: the channels (3 or more) share the gain and one or two depart from it, the gain is
#: still the installation's: the departing channels are judged against the baseline at
#: that gain, so a fault on one channel of a record with another mount gain shows.
GAIN_AGREEMENT = 1.10
GAIN_MIN_FACTOR = 1.10
GAIN_SHAPE_TOLERANCE = 0.2
#: A sector's shape change counts beyond this many of its standard errors (the noise left
#: in a short average of a noisy channel moves a sector's share by 0.3 and more: a record
#: of 11 cycles with 8 % sensor noise, tones and broadband background was refused a common
#: gain of 0.78 that four of its five channels shared, and its piston fault went unseen).
GAIN_SHAPE_ERRORS = 3.0
GAIN_MIN_CHANNELS = 3


def uniform_gain(record: Mapping[str, SynchronousAverage],
                 baseline: Mapping[str, SynchronousAverage]) -> tuple[float, bool, str]:
    """Whether a record differs from its baseline by one gain on every channel with the
    crank-angle shape unchanged: ``(common gain, uniform, explanation)``. Compared on
    the bias-corrected synchronous levels, so neither background nor noise enters."""
    comps = [c for c in record if c in baseline and record[c].sync_rms > 0.0
             and baseline[c].sync_rms > 0.0]
    if len(comps) < GAIN_MIN_CHANNELS:
        return math.nan, False, (f"{len(comps)} channel(s): a uniform gain needs at least "
                                 f"{GAIN_MIN_CHANNELS} to be told from a level change")
    logs = {c: math.log(record[c].sync_rms / baseline[c].sync_rms) for c in comps}
    common = float(np.median(list(logs.values())))
    per = ", ".join(f"{c} x{math.exp(v):.2f}" for c, v in logs.items())
    off = [c for c in comps if abs(logs[c] - common) > math.log(GAIN_AGREEMENT)]
    agree = [c for c in comps if c not in off]
    # one gain on most channels (a strict majority, at least GAIN_MIN_CHANNELS), the
    # others departing from it: the gain is the installation's, the departures are judged
    # against the baseline at that gain (where a fault on one channel then shows)
    if off and (len(agree) < GAIN_MIN_CHANNELS or 2 * len(agree) <= len(comps)):
        return math.exp(common), False, (f"not one gain: {', '.join(off)} differ(s) from the "
                                         f"common x{math.exp(common):.2f} by more than "
                                         f"{GAIN_AGREEMENT - 1:.0%} ({per})")
    if off:
        common = float(np.median([logs[c] for c in agree]))
    worst, where = 0.0, ""
    for c in agree:
        rs = record[c].sector_sync_rms / record[c].sync_rms
        bs = baseline[c].sector_sync_rms / baseline[c].sync_rms
        # a sector's share is known only to its noise (jackknife over cycles, record and
        # baseline): a change within GAIN_SHAPE_ERRORS of it is not a change of shape
        noise = GAIN_SHAPE_ERRORS * np.hypot(sync_levels(record[c]).sectors_se
                                             / record[c].sync_rms,
                                             sync_levels(baseline[c]).sectors_se
                                             / baseline[c].sync_rms)
        change = np.maximum(np.abs(rs - bs) - noise, 0.0)
        j = int(np.argmax(change))
        if change[j] > worst:
            worst, where = float(change[j]), f"{c} sector {j * 45}-{(j + 1) * 45} deg"
    if worst > GAIN_SHAPE_TOLERANCE:
        return math.exp(common), False, (f"one gain x{math.exp(common):.2f} ({per}) but the "
                                         f"shape changed at {where} (by {worst:.2f} of the "
                                         f"channel's level beyond {GAIN_SHAPE_ERRORS:g} "
                                         f"standard errors, allowed "
                                         f"{GAIN_SHAPE_TOLERANCE:g})")
    uniform = abs(common) >= math.log(GAIN_MIN_FACTOR)
    which = "every channel" if not off else f"{', '.join(agree)}"
    rest = "" if not off else (f"; {', '.join(off)} depart(s) from that gain and "
                               "is judged at it")
    return math.exp(common), uniform, (f"{which} x{math.exp(common):.2f} of the baseline "
                                       f"({per}) with the crank-angle shape unchanged (every "
                                       f"sector within {GAIN_SHAPE_TOLERANCE:g} of the "
                                       f"channel's level beyond {GAIN_SHAPE_ERRORS:g} "
                                       f"standard errors){rest}")


#: Shape statistics tested per component (kurtosis, crest factor, centroid).
SHAPE_TESTS = 3
#: Tests per component in the record's Sidak family: levels and shape.
TESTS_PER_JUDGED_COMPONENT = TESTS_PER_COMPONENT + SHAPE_TESTS


@dataclass(frozen=True)
class ShapeTest:
    """The shape of a component's synchronous cycle against the baseline's.

    Attributes
    ----------
    kurtosis_change, kurtosis_se : float
        Kurtosis minus the baseline's, and its standard error [-].
    crest_log, crest_se : float
        ln(crest factor / baseline's) and its standard error [-].
    centroid_log, centroid_se : float
        ln(spectral centroid / baseline's) and its standard error [-].
    z_crit : float
        Standard errors a change must clear beyond its threshold [-].
    spread : bool
        Any of the three clears its threshold by ``z_crit`` errors.
    explanation : str
        One line for the report.
    """

    kurtosis_change: float
    kurtosis_se: float
    crest_log: float
    crest_se: float
    centroid_log: float
    centroid_se: float
    z_crit: float
    spread: bool
    explanation: str


def _shape_stats(cycles: np.ndarray, fs_hz: float, band_hz: tuple[float, float]
                 ) -> np.ndarray:
    """(kurtosis, ln crest, ln centroid) of each row (one periodic cycle each)."""
    x = cycles - cycles.mean(axis=1, keepdims=True)
    var = np.mean(x * x, axis=1)
    safe = np.where(var > 0.0, var, 1.0)
    kurt = np.where(var > 0.0, np.mean(x ** 4, axis=1) / safe ** 2, 0.0)
    crest = np.where(var > 0.0, np.max(np.abs(x), axis=1) / np.sqrt(safe), 1.0)
    power = np.abs(np.fft.rfft(x, axis=1)) ** 2
    f = np.fft.rfftfreq(cycles.shape[1], 1.0 / fs_hz)
    inband = (f >= band_hz[0]) & (f <= band_hz[1])
    total = power[:, inband].sum(axis=1)
    centroid = np.where(total > 0.0, (power[:, inband] * f[inband]).sum(axis=1)
                        / np.where(total > 0.0, total, 1.0), 1.0)
    return np.stack([kurt, np.log(np.maximum(crest, 1e-12)),
                     np.log(np.maximum(centroid, 1e-12))], axis=1)


def _jackknife(cycles: np.ndarray, fs_hz: float, band_hz: tuple[float, float]
               ) -> tuple[np.ndarray, np.ndarray]:
    """Shape statistics of the cycle average and their jackknife standard errors."""
    n = cycles.shape[0]
    full = _shape_stats(cycles.mean(axis=0)[None, :], fs_hz, band_hz)[0]
    if n < 3:
        return full, np.zeros(3)
    loo = (cycles.sum(axis=0)[None, :] - cycles) / (n - 1.0)
    stats = _shape_stats(loo, fs_hz, band_hz)
    dev = stats - stats.mean(axis=0)
    return full, np.sqrt((n - 1.0) / n * np.sum(dev * dev, axis=0))


def shape_tests(band: np.ndarray, base_band: np.ndarray, samples_per_cycle: int,
                fs_hz: float, rpm: float, n_components: int,
                thresholds: tuple[float, float, float] = (1.0, 1.5, 1.25)) -> ShapeTest:
    """Spread of a component's synchronous cycle against the baseline's (module
    docstring, step 5). ``thresholds``: kurtosis rise, crest-factor and centroid ratios
    (those of :class:`~enginehealth.inference.diagnosis.anomaly.AnomalyThresholds`)."""
    from enginehealth.inference.diagnosis.statistics import sidak_threshold
    from enginehealth.signals.band import iso_band_hz

    s = samples_per_cycle
    band_hz = iso_band_hz(rpm)
    r, se_r = _jackknife(as_cycles(band, s), fs_hz, band_hz)
    b, se_b = _jackknife(as_cycles(base_band, s), fs_hz, band_hz)
    d = r - b
    se = np.sqrt(se_r ** 2 + se_b ** 2)
    _, z = sidak_threshold(FALSE_ALARM_RATE, TESTS_PER_JUDGED_COMPONENT * max(1, n_components))
    limits = np.array([thresholds[0], np.log(thresholds[1]), np.log(thresholds[2])])
    clears = d - z * se >= limits
    names = ("kurtosis change", "ln crest-factor ratio", "ln centroid ratio")
    parts = [f"{name} {value:+.2f} ± {err:.2f} (needs > {lim:.2f} by {z:.1f} errors)"
             for name, value, err, lim in zip(names, d, se, limits, strict=True)]
    return ShapeTest(float(d[0]), float(se[0]), float(d[1]), float(se[1]), float(d[2]),
                     float(se[2]), float(z), bool(clears.any()),
                     "shape of the synchronous cycle: " + "; ".join(parts))


#: A sector's synchronous level counts as a rise only when it stands this many times above
#: the noise of its own cycle average (the sector's background RMS over sqrt(cycles)): a
#: level within a few noise errors of zero is the average's leftover noise and tones, whose
#: ratio to a nearly silent baseline sector is large and whose jackknife error is not
#: normal near zero (*estimate*; the false alarms of ``benchmarks.diagnosis`` under heavy
#: sensor noise came from sectors at 1-1.6 such errors).
SECTOR_MIN_SNR = 3.0
#: ... and only when noise of the record's own spectrum reaches the sector's level in the
#: average with probability below this (per sector). The average keeps the noise at the
#: cycle harmonics themselves: white acceleration noise integrated to velocity peaks at
#: the ISO band's 10-Hz edge, where at 1000 rpm the cycle's first harmonic (8.3 Hz) sits,
#: so the noise left in a 21-cycle average was 70 % one once-per-cycle sinusoid (two
#: degrees of freedom), 2.5x the level that independent cycles predict, and read as a
#: camshaft sector at 6.3x a silent baseline sector in a healthy record with 28 % noise.
#: 1e-5 leaves room for the error of a noise spectrum read from few bins: of 200 records
#: of such noise alone at 1000 rpm (21 cycles), the SNR rule above heard a sector in 13,
#: both rules in 2 (1e-4: 3, 1e-6: 1; ``tests/test_evidence.py``).
SECTOR_NOISE_ALPHA = 1e-5
#: Random draws of the average's noise behind each sector's distribution, their fixed
#: seed (deterministic verdicts), and the cycles whose spectrum gives the noise (the
#: first ones; enough bins between harmonics, cost bounded for long records).
SECTOR_NOISE_DRAWS = 200
SECTOR_NOISE_SEED = 20261215
SECTOR_NOISE_MAX_CYCLES = 64


def harmonic_noise_variance(avg: SynchronousAverage) -> np.ndarray:
    """The noise each cycle harmonic ``h = 1 .. S/2`` of the cycle average still carries:
    ``E|A_h|^2`` of the average's rfft coefficient [(mm/s)^2 x S^2], read from the record's
    own spectrum between the harmonics (the mean periodogram of the bins within half a
    harmonic below ``h`` or above it, the larger: beside the ISO band's lower edge one
    side is filtered away; over the first :data:`SECTOR_NOISE_MAX_CYCLES` cycles), of
    which the average of ``N`` cycles keeps ``S / N`` times. Needs 3 cycles or more."""
    n, S = avg.residual.shape
    k = min(n, SECTOR_NOISE_MAX_CYCLES)
    x = (np.asarray(avg.residual[:k], dtype=float) + np.asarray(avg.average)).ravel()
    P = np.abs(np.fft.rfft(x)) ** 2 / x.size                  # periodogram, bins of 1/k
    harmonics = np.arange(1, S // 2 + 1)
    below = np.clip(harmonics[:, None] * k - np.arange(1, k // 2 + 1)[None, :], 0, P.size - 1)
    above = np.clip(harmonics[:, None] * k + np.arange(1, k // 2 + 1)[None, :], 0, P.size - 1)
    # the larger side: beside a band edge (the ISO band's 10 Hz) one side is filtered
    psd = np.maximum(P[below].mean(axis=1), P[above].mean(axis=1))  # noise at harmonic h
    return S * psd / n                                         # E|A_h|^2 in the average


def sector_noise_power(avg: SynchronousAverage) -> np.ndarray:
    """Per 45-degree sector: the mean-square level [(mm/s)^2] that the noise left in the
    cycle average reaches with probability :data:`SECTOR_NOISE_ALPHA` (shape (16,)).

    The noise at each cycle harmonic ``h`` is read from the record's own spectrum between
    the harmonics (the mean periodogram of the bins within half a harmonic below ``h`` or
    above it, the larger: beside the ISO band's lower edge one side is filtered away;
    over the first :data:`SECTOR_NOISE_MAX_CYCLES` cycles): a harmonic's coefficient in
    the average of ``N`` cycles carries ``S / N`` times that power. :data:`SECTOR_NOISE_DRAWS`
    averages of such noise (complex Gaussian coefficients, fixed seed) give each sector's
    mean-square level, fitted by a scaled chi-square with Satterthwaite's degrees of
    freedom ``nu = 2 m^2 / v`` (mean ``m``, variance ``v`` over the draws), whose
    ``1 - alpha`` quantile is returned. With fewer than 3 cycles: zeros (nothing to
    learn the noise from)."""
    from scipy.stats import chi2

    n, S = avg.residual.shape
    if n < 3:
        return np.zeros(N_SECTORS)
    var = harmonic_noise_variance(avg)
    rng = np.random.default_rng(SECTOR_NOISE_SEED)
    coef = np.zeros((SECTOR_NOISE_DRAWS, S // 2 + 1), dtype=complex)
    coef[:, 1:] = np.sqrt(var / 2.0) * (rng.standard_normal((SECTOR_NOISE_DRAWS, S // 2))
                                        + 1j * rng.standard_normal((SECTOR_NOISE_DRAWS,
                                                                    S // 2)))
    if S % 2 == 0:
        coef[:, -1] = coef[:, -1].real * math.sqrt(2.0)       # the real Nyquist term
    noise = np.fft.irfft(coef, n=S, axis=1)
    power = np.mean(noise.reshape(SECTOR_NOISE_DRAWS, N_SECTORS, S // N_SECTORS) ** 2,
                    axis=2)
    m = power.mean(axis=0)
    v = power.var(axis=0, ddof=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        nu = np.where(v > 0.0, 2.0 * m * m / np.where(v > 0.0, v, 1.0), 1e6)
    nu = np.clip(nu, 1.0, 1e6)
    return m * chi2.ppf(1.0 - SECTOR_NOISE_ALPHA, nu) / nu


def sector_heard(avg: SynchronousAverage) -> np.ndarray:
    """Per 45-degree sector: whether the synchronous level stands :data:`SECTOR_MIN_SNR`
    times above the noise of the cycle average there and the average's mean-square level
    in it above what noise alone reaches (:func:`sector_noise_power`) (bool, shape
    (16,))."""
    noise = avg.sector_background_rms / math.sqrt(max(avg.n_cycles, 1))
    return ((avg.sector_sync_rms > SECTOR_MIN_SNR * noise)
            & (avg.sector_sync_ms_raw > sector_noise_power(avg)))


def level_verdicts(record: Mapping[str, SynchronousAverage],
                   baseline: Mapping[str, SynchronousAverage], baseline_is_model: bool,
                   baseline_levels: Mapping[str, SyncLevels] | None = None
                   ) -> dict[str, LevelVerdict]:
    """The statistical level test of every judged component (module docstring, step 4);
    the Sidak family is every test of the record (20 per component, shape included).
    ``baseline_levels`` replace the levels of the baseline's own cycles where they are
    known better (a fingerprint keeps the scatter of the record it was made from)."""
    margins = MODEL_MARGINS if baseline_is_model else REPEATABILITY_MARGINS
    n_tests = TESTS_PER_JUDGED_COMPONENT * max(1, len(record))
    known = dict(baseline_levels or {})
    return {c: compare_levels(sync_levels(record[c]), known.get(c) or sync_levels(baseline[c]),
                              c, margins=margins, alpha=FALSE_ALARM_RATE, n_tests=n_tests)
            for c in record}


@dataclass(frozen=True)
class MeasuredEvidence:
    """What a measured record's judgement rests on besides its features."""

    sensor: dict[str, str]
    low_level_only: frozenset[str]
    band: dict[str, np.ndarray]
    sync: dict[str, SynchronousAverage]
    base_sync: dict[str, SynchronousAverage]
    verdicts: dict[str, LevelVerdict]
    sync_features: dict[str, Features]
    base_sync_features: dict[str, Features]
    shape: dict[str, ShapeTest]

    def statistic(self, component: str) -> str:
        v = self.verdicts.get(component)
        return v.explanation if v is not None else ""

#: Cycles of a synchronous average the shape features are computed on. Every feature
#: of an exactly periodic signal is the same for any count >= 2 (to rounding): RMS,
#: sector RMS and peaks, kurtosis and crest factor are means and maxima over identical
#: cycles; the centroid's spectrum has the same lines at the same frequencies, each
#: scaled alike; the dominant order's periodic Hann window spreads a line over +-1 bin
#: only, and lines of >= 2 cycles lie >= 2 bins apart, so each line bin reads its own
#: amplitude (one cycle would mix neighbouring harmonics). Test:
#: tests/test_assess_speed.py.
SYNC_FEATURE_CYCLES = 2

def _tiled(avg: np.ndarray, n: int) -> np.ndarray:
    return np.tile(avg, n)

def measured_evidence(record: VibrationRecord, baseline: VibrationRecord,
                       base_band: Mapping[str, np.ndarray], base_features: dict[str, Features]
                       ) -> tuple[VibrationRecord, PhaseInfo, MeasuredEvidence]:
    """Sensor checks, crank phase, synchronous part and level statistics of a measured
    record (the steps of the module docstring): the record as judged (trimmed to start at
    firing TDC), how its crank phase is known, and the evidence."""
    band = band_limited(record)
    checked = {c: sensor_verdict(record, c, band[c], base_features[c].vrms_mm_s)
               for c in record.components}
    sensor = {c: v.text for c, v in checked.items()}
    ok = [c for c in record.components if sensor[c] == "ok"]
    start, phase = align_phase(record, baseline, band, base_band, ok)
    if is_measured(baseline) and phase.reliable:
        base_phase = baseline.provenance.get("phase_source", "assumed")
        if base_phase != "tdc_pulse":
            phase = replace(phase, reliable=False, explanation=(
                f"{phase.explanation}; aligned with the baseline record, whose own crank "
                f"phase is {base_phase.replace('_', ' ')}: absolute crank angles unknown, "
                "failure-mode matches withheld"))
    record = trimmed(record, start)
    band = band_limited(record) if start else band
    s = record.samples_per_cycle
    sync = {c: synchronous_average(band[c], s, f"{record.name}: {c}") for c in ok}
    base_sync = {c: synchronous_average(base_band[c], s, f"{baseline.name}: {c}") for c in ok}
    known = baseline.provenance.get("sync_levels") or {}
    for c in ok:
        if is_measured(baseline) and c not in known and not base_sync[c].sync_rms > SILENT_MM_S:
            raise InputError(
                f"{baseline.provenance.get('path') or baseline.name}: the baseline's {c} "
                f"shows no engine-synchronous vibration on the cycles of {record.name} "
                f"({record.rpm:g} rpm) although it reads {base_features[c].vrms_mm_s:.3g} "
                "mm/s over the whole band: not a silent sensor, the record and its baseline "
                "have no common speed; compare records taken at the same speed")
    verdicts = level_verdicts(sync, base_sync,
                              baseline.provenance.get("source") == "simulation",
                              baseline.provenance.get("sync_levels"))
    n = record.n_samples // s

    def features_of(avg: SynchronousAverage, rec: VibrationRecord) -> Features:
        # the features of a periodic signal are those of any whole number >= 2 of its
        # cycles (issue 14: not the record's thousands; see SYNC_FEATURE_CYCLES)
        x = _tiled(avg.average, min(n, SYNC_FEATURE_CYCLES))
        return signal_features(x, rec.fs_hz, rec.rpm, rec.crank_deg[:x.size], band_limited=x)

    shape = {c: shape_tests(band[c], base_band[c], s, record.fs_hz, record.rpm, len(ok))
             for c in ok}
    return record, phase, MeasuredEvidence(
        sensor=sensor, low_level_only=frozenset(c for c, v in checked.items()
                                                if v.low_level_only),
        band=band, sync=sync, base_sync=base_sync, verdicts=verdicts,
        sync_features={c: features_of(sync[c], record) for c in ok},
        base_sync_features={c: features_of(base_sync[c], record) for c in ok},
        shape=shape)

__all__ = [
    "SYNC_FEATURE_CYCLES",
    "MeasuredEvidence",
    "FALSE_ALARM_RATE",
    "KNOWN_PHASE",
    "SPEED_NOT_CONFIRMED",
    "PHASE_SOURCES",
    "REPEATABILITY_MARGINS",
    "PhaseInfo",
    "SHAPE_TESTS",
    "ShapeTest",
    "TESTS_PER_JUDGED_COMPONENT",
    "BACKGROUND_EXCESS_FACTOR",
    "BACKGROUND_EXCESS_MIN",
    "BACKGROUND_EXCESS_MIN_CHANNELS",
    "BACKGROUND_MIN_CENTROID_HZ",
    "LOCAL_LOW_MIN_RATIO",
    "GAIN_AGREEMENT",
    "GAIN_MIN_CHANNELS",
    "GAIN_MIN_FACTOR",
    "GAIN_SHAPE_ERRORS",
    "GAIN_SHAPE_TOLERANCE",
    "align_phase",
    "background_centroid_hz",
    "background_excess",
    "background_high_fraction",
    "harmonic_noise_variance",
    "is_measured",
    "SECTOR_MIN_SNR",
    "SECTOR_NOISE_ALPHA",
    "SECTOR_NOISE_DRAWS",
    "SECTOR_NOISE_MAX_CYCLES",
    "SECTOR_NOISE_SEED",
    "sector_heard",
    "sector_noise_power",
    "level_verdicts",
    "measured_evidence",
    "SensorVerdict",
    "sensor_verdict",
    "shape_tests",
    "trimmed",
    "uniform_gain",
]
