"""Which fault of the model explains a measured record's pattern of level changes.

A fault at one part changes the vibration of every part it is coupled to: a worn main
bearing raises the crankshaft by about 10 % at a quarter of the preset's clearance and
the piston, fed through the connecting rod, by about 6 %; a fatigued valve spring at
1600 rpm *lowers* the valve train, the camshaft and, most of all, the timing gear. The
largest relative change does not always sit at the faulty part, so naming the source by
it alone (:func:`~enginehealth.inference.diagnosis.anomaly.attribute_sources`) can name the wrong
part. The equation-based model knows how each of its fault types spreads through the
couplings; this module asks which one fits the record.

Method
------
1. **Signatures** (:class:`SignatureLibrary`). For every fault preset of the model (a
   preset with a fault field away from healthy: ``piston-fault``, ``crankshaft-fault``,
   ``gear-backlash-wear``, ``valve-clearance``, ``spring-fatigue``), the model is run at
   the record's speed (rounded to :data:`SPEED_STEP_RPM`) and the baseline's load with the
   preset's fault fields moved the fractions :data:`SEVERITIES` of the way from healthy,
   and once healthy (short runs, the severity module's :func:`library_settings
   <enginehealth.calibration.severity.library_settings>`). A signature is, per component,
   the log ratio of the ISO-band *synchronous* level (bias-corrected, as the diagnosis
   measures a record) to the healthy run's, at each severity; 0 at severity 0, linear in
   between.
2. **Fit** (:func:`explain`). The record's per-component synchronous log level ratios to
   its baseline ``u_c`` (after any calibration gain) are compared with each signature:
   ``J_k(s) = sum_c (u_c - g - v_kc(s))^2 / (se_c^2 + MODEL_SD^2) + g^2 /
   GAIN_PRIOR_SD^2`` over the judged components, minimised over ``s`` in [0, 1] on a
   fine grid. ``g`` is a common log gain: another mount, sensor or amplifier shifts every
   part's log ratio alike and is no fault. The uniform-gain test of
   :mod:`enginehealth.inference.diagnosis.evidence` takes such a gain out only when every part's
   shape is unchanged, and a fault changes the shape of the parts it feeds (excess valve
   clearance raises the camshaft's and the gear's 405-450 deg sector by half), so a
   record with both a fault and another gain reaches the fit with every part raised. The
   gain is the median part's residual (robust to the misfit a fault type leaves at one or
   two parts), shrunk by the prior :data:`GAIN_PRIOR_SD`; it is fitted when
   :data:`GAIN_MIN_PARTS` or more parts are judged (with fewer, a gain would swallow a
   fault that raises both) and kept only when it improves the best misfit by
   :data:`GAIN_MIN_IMPROVEMENT` (one more parameter), else it is 0. ``J_0`` is the
   healthy engine's misfit (``v = 0``, the same gain).
3. **Decision.** The best fault type names the source when it explains the record
   clearly better than no fault (``J_0 - J_best >= MIN_IMPROVEMENT``) and better than the
   runner-up fault type of *another* component (``J_other - J_best >= MIN_MARGIN``);
   otherwise the largest-change rule stands, and the report says why.

What it does not do: it sizes nothing (:mod:`enginehealth.calibration.severity` does, per
field), and it knows only the model's fault types at the baseline's load: a fault the
model does not have, or a record at another load, fits no signature well and leaves the
largest-change rule in charge. Simulated scenarios are not re-attributed (their crank
angle and level are exact, and a user's scenario may combine faults).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from enginehealth.errors import InputError

#: Fractions of the way from healthy to the preset at which each signature is simulated.
#: None of them is a severity of the detection benchmark's corpus (0.25, 0.5, 0.75, 1 of
#: the preset) except the preset itself, so the benchmark measures the fit between
#: library points, as a real fault of any size would be.
SEVERITIES: tuple[float, ...] = (0.3, 0.6, 1.0)
#: Speed step of the signature runs [rpm]: a record's speed is rounded to it, so records
#: within +-25 rpm share one set of runs. Measured between 1550 and 1600 rpm: the log
#: ratios differ by up to 0.085 (valve clearance at 0.6 of the preset; its lash impacts
#: move with speed), most by under 0.05, so at most 25 rpm off by about half that, below
#: :data:`MODEL_SD`.
SPEED_STEP_RPM = 50.0
#: Model-to-engine discrepancy of a log level ratio [log units]: an *estimate* (a
#: component's ratio to its own healthy level is much closer between model and engine
#: than the level itself; 0.05 is 5 %).
MODEL_SD = 0.05
#: Least improvement of the misfit over "no fault" for a fault type to be named (a
#: chi-square of one degree of freedom at 3 sigma is 9).
MIN_IMPROVEMENT = 9.0
#: Least margin of the best fault type over the best one of another component (chi-square
#: difference; 4 = 2 sigma).
MIN_MARGIN = 4.0
#: Prior spread of the common log gain of a record against its baseline [log units]: an
#: *estimate* of how far another accelerometer, mount or amplifier setting moves every
#: channel alike (sensitivity tolerance a few %, stud vs magnet or adhesive mounts some
#: 10-30 % apart below 1 kHz): 0.15 is x1.16 at one sd. Measured on the detection
#: corpus' 54 hardest records: 0.25 let a gain x0.61 and a full-size bearing fault that
#: cancels it on the piston and crankshaft fit a fatigued spring's quiet cam and valve
#: train as well as the spring did (source right 36/53 against 39/53 at 0.15).
GAIN_PRIOR_SD = 0.15
#: Judged parts from which the fit takes a free common gain (module docstring, step 2).
GAIN_MIN_PARTS = 4
#: Least improvement of the best misfit for the fit to take the common gain (one more
#: parameter: a chi-square of one degree of freedom at 3 sigma, as MIN_IMPROVEMENT).
GAIN_MIN_IMPROVEMENT = 9.0
#: Opening words of an attribution made by the signatures (reports look for them).
SIGNATURE_ATTRIBUTION = "Source by the model's fault signatures"
#: Points of the severity grid the misfit is minimised on.
FINE_POINTS = 201

#: Fault fields without a parameter group to scale (additive or scripted): their part.
_ADDITIVE_FIELD_COMPONENT = {"valve_clearance_excess_mm": "valve_train",
                             "piston_noise_rms_n": "piston",
                             "piston_slap_force_n": "piston",
                             "crank_spike_torque_n_m": "crankshaft"}


def field_component(name: str) -> str:
    """The component a fault field acts on.

    Raises
    ------
    InputError
        A field that is not a fault field of the model.
    """
    from enginehealth.model.scenarios import SCALED_PARAMETERS, fault_fields

    groups = {f: g for g, _, f in SCALED_PARAMETERS}
    if name in groups:
        return groups[name]
    if name in _ADDITIVE_FIELD_COMPONENT and name in {f.name for f in fault_fields()}:
        return _ADDITIVE_FIELD_COMPONENT[name]
    raise InputError(f"signatures: {name!r} is not a fault field the model maps to a part")


@dataclass(frozen=True)
class FaultType:
    """A fault preset of the model: its name, its part and the fault fields it moves."""

    name: str
    component: str
    fields: Mapping[str, tuple[float, float]]  # field -> (healthy, preset value)

    def scenario_fields(self, severity: float) -> dict[str, float]:
        """The fault fields ``severity`` of the way from healthy to the preset."""
        return {f: h + severity * (v - h) for f, (h, v) in self.fields.items()}


def fault_types() -> tuple[FaultType, ...]:
    """Every fault preset of the model (a preset with a fault field away from healthy),
    in preset order; the part is the one its fault fields act on."""
    from enginehealth.model.scenarios import PRESETS, fault_fields

    out = []
    for name, s in PRESETS.items():
        moved = {f.name: (float(f.metadata["healthy"]), float(getattr(s, f.name)))
                 for f in fault_fields() if getattr(s, f.name) != f.metadata["healthy"]}
        if not moved:
            continue
        parts = {field_component(f) for f in moved}
        if len(parts) != 1:
            raise InputError(f"signatures: preset {name!r} moves fault fields of "
                             f"{', '.join(sorted(parts))}; one part per fault type")
        out.append(FaultType(name, parts.pop(), moved))
    return tuple(out)


@dataclass(frozen=True)
class Signature:
    """One fault type's level changes at :data:`SEVERITIES` at one speed.

    ``log_ratios[c]`` has one entry per severity: ln(synchronous ISO-band level of
    component ``c`` at that severity / the healthy run's) [-].
    """

    fault: FaultType
    rpm: float
    load: float
    severities: tuple[float, ...]
    log_ratios: Mapping[str, np.ndarray]

    def predict(self, severity: np.ndarray, component: str) -> np.ndarray:
        """Log ratio of ``component`` at each ``severity`` (linear between the simulated
        severities, 0 at 0)."""
        xs = np.concatenate([[0.0], self.severities])
        ys = np.concatenate([[0.0], self.log_ratios[component]])
        return np.interp(severity, xs, ys)

    def predict_one(self, severity: float, component: str) -> float:
        """Log ratio of ``component`` at one ``severity`` (as :meth:`predict`)."""
        return float(self.predict(np.array([severity]), component)[0])


def _sync_level(record: Any, component: str) -> float:  # noqa: ANN401
    from enginehealth.inference.diagnosis.synchronous import synchronous_average
    from enginehealth.signals.metrics import band_limit

    band = band_limit(record.velocity_mm_s[component], record.fs_hz, record.rpm)
    return synchronous_average(band, record.samples_per_cycle, record.name).sync_rms


@dataclass
class SignatureLibrary:
    """Signatures built within one job, by (rounded speed, load): pass one to every
    :func:`~enginehealth.inference.diagnosis.pipeline.diagnose` call of a job so each set is
    simulated once. Not shared between jobs (no module state)."""

    params: Any = None
    settings: Any = None
    runtime: Any = None
    load: float = 0.75
    built: dict[tuple[float, float], tuple[Signature, ...]] = field(default_factory=dict)

    def at(self, rpm: float) -> tuple[Signature, ...]:
        """The signatures of every fault type at ``rpm`` rounded to
        :data:`SPEED_STEP_RPM` (simulated on first use)."""
        from enginehealth.calibration.severity import library_settings
        from enginehealth.model.scenarios import Scenario
        from enginehealth.model.simulate import simulate_many

        speed = round(float(rpm) / SPEED_STEP_RPM) * SPEED_STEP_RPM
        key = (speed, round(float(self.load), 9))
        if key in self.built:
            return self.built[key]
        types = fault_types()
        scenarios = [Scenario("signature-healthy", "signature: healthy", rpm=speed,
                              load=self.load)]
        for t in types:
            scenarios += [Scenario(f"signature-{t.name}-{k}",
                                   f"signature: {t.name} at {s:g} of the preset", rpm=speed,
                                   load=self.load, **t.scenario_fields(s))
                          for k, s in enumerate(SEVERITIES)]
        results = simulate_many(scenarios, self.params, library_settings(self.settings),
                                jobs=1, runtime=self.runtime)
        healthy = results[0].record
        comps = healthy.components
        base = {c: _sync_level(healthy, c) for c in comps}
        out = []
        for i, t in enumerate(types):
            runs = results[1 + i * len(SEVERITIES):1 + (i + 1) * len(SEVERITIES)]
            logs = {c: np.array([math.log(max(_sync_level(r.record, c), 1e-12)
                                          / max(base[c], 1e-12)) for r in runs])
                    for c in comps}
            out.append(Signature(t, speed, float(self.load), SEVERITIES, logs))
        self.built[key] = tuple(out)
        return self.built[key]


@dataclass(frozen=True)
class Explanation:
    """The fault type that explains a record's level changes, or why none does.

    Attributes
    ----------
    fault : str or None
        Fault preset name of the best fit, None when no fault type is decisive.
    component : str or None
        Its part (the source), None with ``fault``.
    severity : float
        Best fraction of the preset [-] (nan without a fit).
    misfit, healthy_misfit, runner_up_misfit : float
        ``J_best``, ``J_0`` and the best misfit of a fault type of another part [-].
    text : str
        One line for the report.
    gain_log : float
        The best fit's common log gain ``g`` [log units] (0 when not free).
    """

    fault: str | None
    component: str | None
    severity: float
    misfit: float
    healthy_misfit: float
    runner_up_misfit: float
    text: str
    gain_log: float = 0.0


def _fits(u: np.ndarray, w: np.ndarray, comps: Sequence[str],
          signatures: Sequence[Signature], prior: float | None
          ) -> tuple[float, float, list[tuple[float, float, Signature, float]]]:
    """``(J_0, its gain, [(J_k, severity, signature, gain), ...] best first)``; without
    a ``prior`` (its weight, 1 / GAIN_PRIOR_SD^2) the gain is held at 0."""

    def fit(residual: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if prior is None:
            return np.sum(residual * residual * w, axis=-1), np.zeros(residual.shape[:-1])
        # the common log gain: the median part's residual (a gain moves every part alike;
        # the misfit a fault type leaves at one or two parts must not move it), shrunk
        # by the prior as a weighted mean would be; and the misfit at that gain
        g = np.median(residual, axis=-1) * w.sum() / (w.sum() + prior)
        r = residual - g[..., None]
        return np.sum(r * r * w, axis=-1) + prior * g * g, g

    j0, g0 = fit(u)
    grid = np.linspace(0.0, 1.0, FINE_POINTS)
    fits = []
    for sig in signatures:
        pred = np.stack([sig.predict(grid, c) for c in comps], axis=1)  # (grid, comps)
        j, g = fit(u[None, :] - pred)
        k = int(np.argmin(j))
        fits.append((float(j[k]), float(grid[k]), sig, float(g[k])))
    fits.sort(key=lambda f: f[0])
    return float(j0), float(g0), fits


def explain(log_ratio: Mapping[str, float], se_log: Mapping[str, float],
            signatures: Sequence[Signature]) -> Explanation:
    """The fault type whose signature fits the record's synchronous log level ratios
    (module docstring, steps 2-3).

    Parameters
    ----------
    log_ratio, se_log : mapping of str to float
        Per judged component: ln(record level / baseline level) and its standard error.
    signatures : sequence of Signature
        From :meth:`SignatureLibrary.at`.
    """
    comps = [c for c in log_ratio if math.isfinite(log_ratio[c])
             and all(c in s.log_ratios for s in signatures)]
    if len(comps) < 2 or not signatures:
        return Explanation(None, None, math.nan, math.nan, math.nan, math.nan,
                           f"{len(comps)} judged part(s): too few to tell where a change "
                           "comes from by the model's fault signatures")
    u = np.array([log_ratio[c] for c in comps])
    var = np.array([max(se_log.get(c, 0.0), 0.0) ** 2 for c in comps]) + MODEL_SD ** 2
    w = 1.0 / var
    j0, g0, fits = _fits(u, w, comps, signatures, None)
    if len(comps) >= GAIN_MIN_PARTS:
        # the gain is one more parameter: taken only when it pays for itself
        with_gain = _fits(u, w, comps, signatures, 1.0 / GAIN_PRIOR_SD ** 2)
        if fits[0][0] - with_gain[2][0][0] >= GAIN_MIN_IMPROVEMENT:
            j0, g0, fits = with_gain
    jb, sb, best, gb = fits[0]
    other = [f for f in fits if f[2].fault.component != best.fault.component]
    jr = other[0][0] if other else math.inf
    name = best.fault.name
    part = best.fault.component.replace("_", " ")
    gain = (f" with every part x{math.exp(gb):.2f} (another mount or gain)"
            if abs(gb) >= math.log(1.05) else "")  # below 5 %: not worth a word
    facts = (f"best fault type {name} ({part}) at {sb:.2f} of the preset{gain}, misfit "
             f"{jb:.1f} against {j0:.1f} for no fault"
             + (f" and {jr:.1f} for {other[0][2].fault.name}" if other else "")
             + f" over {len(comps)} parts")
    if j0 - jb < MIN_IMPROVEMENT:
        return Explanation(None, None, sb, jb, j0, jr,
                           f"no fault type of the model explains the changes clearly "
                           f"({facts}; needs {MIN_IMPROVEMENT:g} better than no fault)",
                           float(g0))
    if jr - jb < MIN_MARGIN:
        return Explanation(None, None, sb, jb, j0, jr,
                           f"fault types of different parts fit alike ({facts}; needs a "
                           f"margin of {MIN_MARGIN:g})", float(g0))
    return Explanation(name, best.fault.component, sb, jb, j0, jr,
                       f"the pattern of level changes over the parts is the model's "
                       f"{name} ({facts})", gb)


__all__ = [
    "FINE_POINTS",
    "GAIN_MIN_IMPROVEMENT",
    "GAIN_MIN_PARTS",
    "GAIN_PRIOR_SD",
    "MIN_IMPROVEMENT",
    "MIN_MARGIN",
    "MODEL_SD",
    "SEVERITIES",
    "SIGNATURE_ATTRIBUTION",
    "SPEED_STEP_RPM",
    "Explanation",
    "FaultType",
    "Signature",
    "SignatureLibrary",
    "explain",
    "fault_types",
    "field_component",
]
