"""Markdown and CSV text of the reports: tables through tabulate (GitHub format), the text
around them, and the one number formatter every report uses.

Every function here is pure: it reads an :class:`~enginehealth.reports.assessment.Assessment`
(and the ``meta`` dict of the run) and returns text, so the writer only places files.

Layout rules: prose is wrapped at :data:`WRAP` characters; a table wider than
:data:`LINE_LIMIT` characters is split into tables that repeat its key column(s), and a
column too wide for any table (actions, causes, descriptions) is printed below it as one
wrapped bullet per row. Numbers go through :func:`number` (fixed decimals, "—" for a
value that does not exist, e.g. a component a record does not measure), CSV floats
through :func:`csv_number` (:data:`CSV_DECIMALS` decimals at most, trailing zeros dropped:
``2200.0``, ``1.516723``), so two runs give the same bytes.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd
from tabulate import tabulate

from enginehealth import COMPONENTS
from enginehealth.inference.diagnosis.anomaly import TRANSMITTED_FRACTION, sector_ranges
from enginehealth.inference.diagnosis.signatures import SIGNATURE_ATTRIBUTION
from enginehealth.inference.risk.knowledge import DEFAULT_KNOWLEDGE_PATH
from enginehealth.inference.risk.zones import ZoneTable
from enginehealth.model.result import SimulationResult
from enginehealth.reports.assessment import Assessment
from enginehealth.reports.campbell import crossings_lines
from enginehealth.reports.performance import performance_markdown, performance_of

#: The ISO scope caveat every report carries (domain.md section 3).
ISO_CAVEAT = (
    "ISO 10816-3 (ISO 20816-3) covers machines above 15 kW and ISO 10816-6 (reciprocating "
    "machines, marine auxiliaries included) machines above 100 kW. The 6.3 kW Yanmar TF85 is "
    "below both, so the vibration zones used here (Good / Satisfactory / Unsatisfactory / "
    "Unacceptable) are a convention the source study adopts, not a requirement of the standard."
)
BASELINE_CAVEAT = (
    "ISO 10816-6 also warns that valve and piston faults may not show in broadband casing "
    "vibration. Each component is therefore also compared with the healthy engine at the same "
    "speed; an anomaly against that baseline calls for its failure mode's action even when the "
    "zone is Good and the risk level is 1."
)


#: Longest line the markdown reports print [characters] (a table split at this width).
LINE_LIMIT = 200
#: Width prose and bullets are wrapped at [characters].
WRAP = 100
#: Decimals of CSV floats (summary.csv, sectors.csv): the tables are rounded to 6 (velocity
#: RMS) or 4 decimals (everything else) before, so this loses nothing.
CSV_DECIMALS = 6
#: What a table prints for a value that does not exist (not measured, not judged).
MISSING = "—"


def number(value: Any, decimals: int = 3, *, trim: bool = False,
           significant: int | None = None) -> str:
    """The one number formatter of every report.

    Parameters
    ----------
    value : float or None
        The number; None and NaN (a value that does not exist) print :data:`MISSING`.
    decimals : int
        Fixed decimals.
    trim : bool
        Drop trailing zeros and a bare decimal point (``1600.00`` -> ``1600``).
    significant : int, optional
        Significant digits instead of fixed decimals (parameter values: ``2e+08``).
    """
    if value is None or isinstance(value, str):
        return MISSING if value is None else value
    v = float(value)
    if math.isnan(v):
        return MISSING
    if v == 0.0:
        v = 0.0  # no "-0.000"
    text = f"{v:.{significant}g}" if significant is not None else f"{v:.{decimals}f}"
    if trim and "." in text and "e" not in text:
        text = text.rstrip("0").rstrip(".")
    return text


def fmt(value: float, decimals: int = 3) -> str:
    """Fixed-decimal text of a float (:func:`number`)."""
    return number(value, decimals)


def rpm_text(rpm: float) -> str:
    """Crank speed as the reports print it: ``1600``, ``1598.7`` [rev/min]."""
    return number(rpm, 2, trim=True)


def csv_number(value: float) -> str:
    """A CSV float: at most :data:`CSV_DECIMALS` decimals, trailing zeros dropped but one
    kept so the column reads back as a float (``2200.0``, ``1.516723``, ``0.00005``)."""
    text = number(value, CSV_DECIMALS, trim=True)
    return text if "." in text or text == MISSING else text + ".0"


def csv_text(frame: pd.DataFrame) -> str:
    """A table as CSV text: floats by :func:`csv_number`, missing values as empty fields."""
    return frame.to_csv(index=False, float_format=csv_number, lineterminator="\n")


def wrap(text: str, width: int = WRAP, bullet: str = "") -> str:
    """A paragraph wrapped at ``width``; with ``bullet`` (e.g. ``"- "``) as a list item whose
    continuation lines are indented under its text. Words and links are never broken."""
    return textwrap.fill(" ".join(text.split()), width=width, initial_indent=bullet,
                         subsequent_indent=" " * len(bullet), break_long_words=False,
                         break_on_hyphens=False)


def bullets(items: Sequence[str], width: int = WRAP) -> list[str]:
    """Wrapped markdown list items, one per item (each may span several lines)."""
    return [wrap(item, width, "- ") for item in items]


def md_table(rows: Sequence[Sequence[Any]] | pd.DataFrame, headers: Sequence[str] | None = None
             ) -> str:
    """A GitHub-flavoured markdown table; cells are printed as given (no number parsing).

    Parameters
    ----------
    rows : sequence of rows or DataFrame
        Cell values (already formatted strings are printed unchanged; floats through
        :func:`number` with 6 significant digits, None and NaN as :data:`MISSING`).
    headers : sequence of str, optional
        Column headers (the DataFrame's columns by default).
    """
    if isinstance(rows, pd.DataFrame):
        headers = list(rows.columns) if headers is None else list(headers)
        rows = rows.astype(object).values.tolist()
    cells = [[_cell(v) for v in row] for row in rows]
    return tabulate(cells, headers=list(headers or []), tablefmt="github",
                    disable_numparse=True)


def _cell(value: Any) -> str:
    if value is None or isinstance(value, float):
        return number(value, significant=6)
    text = str(value)
    return text.replace("|", "\\|").replace("\n", " ")


def _width(headers: Sequence[str], rows: Sequence[Sequence[str]], cols: Sequence[int]) -> int:
    """Longest line of the table of columns ``cols`` as :func:`md_table` prints it."""
    table = md_table([[r[k] for k in cols] for r in rows], [headers[k] for k in cols])
    return max(len(line) for line in table.splitlines())


def split_table(rows: Sequence[Sequence[Any]], headers: Sequence[str], key: int = 1,
                limit: int = LINE_LIMIT, group: int = 1) -> str:
    """A table that fits in ``limit`` characters a line: its columns packed, in order,
    into as few tables as fit, each repeating the first ``key`` columns; a column too
    wide for any table is printed after them as one wrapped bullet per row
    (``- **key** — Header: value. Header: value.``).

    Parameters
    ----------
    rows : sequence of rows
        Cell values (as for :func:`md_table`).
    headers : sequence of str
        Column headers.
    key : int
        Leading columns that name a row (repeated in every part).
    limit : int
        Longest line [characters].
    group : int
        Columns after the key that stay together (e.g. a component's level, baseline
        and ratio).
    """
    text = [[_cell(v) for v in row] for row in rows]
    heads = list(headers)
    keys = list(range(key))
    groups: list[list[int]] = []
    long: list[int] = []
    current: list[int] = []
    for start in range(key, len(heads), group):
        unit = list(range(start, min(start + group, len(heads))))
        if _width(heads, text, keys + unit) > limit:
            long += unit
        elif _width(heads, text, keys + current + unit) <= limit:
            current += unit
        else:
            groups.append(current)
            current = unit
    if current or not groups:
        groups.append(current)
    out = []
    for g in groups:
        if not g and long and key == 0:
            continue
        cols = keys + g
        out.append(md_table([[r[k] for k in cols] for r in text], [heads[k] for k in cols]))
    if long:
        items = []
        for r in text:
            name = " — ".join(r[k] for k in keys)
            facts = " ".join(f"{heads[k][:1].upper()}{heads[k][1:]}: {_sentence(r[k])}"
                             for k in long)
            items.append(f"**{name}** — {facts}" if name else facts)
        out.append("\n".join(bullets(items)))
    return "\n\n".join(out)


def _anomaly_cell(row: pd.Series) -> str:
    """"yes" / "no", or MISSING where the verdict was withheld ("not judged: ...")."""
    if str(row["failure_mode"]).startswith("not judged"):
        return MISSING
    return "yes" if row["anomaly"] else "no"


def _level_text(row: pd.Series) -> str:
    if int(row["risk_level"]) == 0:
        return "not judged"
    return f"{int(row['risk_level'])} ({row['risk_label']})"


KIND_WORDS = {"amplitude": "a level rise",
              "spread": "spikes (vibration spread across frequency)",
              "both": "a level rise with spikes (spread across frequency)",
              "none": "no change"}


def _ranges_text(ranges: Sequence[tuple[float, float]]) -> str:
    if not ranges:
        return "over the whole cycle"
    parts = [f"{a:g}–{b:g}°" for a, b in ranges]
    where = parts[0] if len(parts) == 1 else ", ".join(parts[:-1]) + " and " + parts[-1]
    return f"at {where} of the 720° cycle"


def signature_text(signature: Any) -> str:
    """A failure mode's vibration signature in words: ``"a level rise on the piston at
    135–360° and 495–720° of the 720° cycle"``."""
    parts = ", ".join(c.replace("_", " ") for c in signature.components)
    return (f"{KIND_WORDS.get(signature.kind, signature.kind)} on the {parts} "
            f"{_ranges_text(list(signature.sectors_deg))}")


def anomaly_text(anomaly: Any) -> str:
    """Where and how a flagged component departs from its baseline, in words."""
    return (f"{KIND_WORDS.get(anomaly.kind, anomaly.kind)} "
            f"{_ranges_text(sector_ranges(anomaly.sectors, len(anomaly.sector_ratios)))}")


def scenario_table(assessment: Assessment, scenario: str) -> str:
    """The per-scenario table: zone, impact, risk, anomaly, failure mode and action.

    A scenario that is its own baseline (a healthy preset: the reference) shows
    "reference" instead of a baseline and a ratio of 1 against itself."""
    df = assessment.summary[assessment.summary["scenario"] == scenario]
    reference = assessment.is_reference(scenario)
    rows = []
    for _, r in df.iterrows():
        judged = int(r["risk_level"]) > 0
        rows.append([
            r["component"], number(r["vrms_mm_s"], 3), r["zone"], number(r["impact"], 2),
            number(r["likelihood"], 1), number(r["risk_score"], 2), _level_text(r),
            "reference" if reference else number(r["baseline_vrms_mm_s"], 3),
            MISSING if reference or not judged else number(r["deviation_ratio"], 2),
            _anomaly_cell(r) if judged else MISSING,
            r["failure_mode"], r["action"],
        ])
    return split_table(rows, ["component", "v_rms [mm/s]", "zone", "impact", "likelihood",
                              "risk score", "risk level", "baseline v_rms [mm/s]",
                              "ratio to baseline", "anomaly", "failure mode", "action"])


def anomaly_lines(assessment: Assessment, scenario: str) -> list[str]:
    """One wrapped bullet per component: the anomaly explanation and the matched mode."""
    items = []
    reference = assessment.is_reference(scenario)
    for c in COMPONENTS:
        if c not in assessment.anomalies[scenario]:
            items.append(f"{c}: not measured in this record (no {c} column); left out of "
                         "the assessment.")
            continue
        if reference:
            j = assessment.judgements.get(scenario, {}).get(c)
            vrms = j.vrms_mm_s if j is not None else assessment.anomalies[scenario][c].vrms_mm_s
            items.append(f"{c}: the healthy reference, {number(vrms, 3)} mm/s; the scenarios "
                         f"at {rpm_text(_rpm(assessment, scenario))} rpm are compared with it.")
            continue
        an = assessment.anomalies[scenario][c]
        m = assessment.matches[scenario][c]
        text = an.explanation
        source = assessment.transmitted.get(scenario, {}).get(c)
        if an.flag and source is not None:
            part = source.replace("_", " ")
            if an.attribution.startswith(SIGNATURE_ATTRIBUTION):
                text += f" Taken as transmitted from the {part}. {an.attribution}"
            else:
                text += (f" Its change is below {TRANSMITTED_FRACTION:.0%} of the {part}'s, "
                         f"the largest in this record: taken as transmitted from the {part}."
                         + (f" {an.attribution}" if an.attribution else ""))
        elif an.flag:
            if an.attribution:
                text += f" {an.attribution}"
            if m is None:
                text += " No failure mode of a fitting kind is known for this component."
            else:
                text += (f" Best-fitting failure mode: **{m.mode.name}** (it shows as "
                         f"{signature_text(m.mode.signature)}; fit score {m.score:.2f} of "
                         f"at most 2.1).")
        items.append(text)
    return bullets(items)


def _rpm(assessment: Assessment, scenario: str) -> float:
    part = assessment.summary[assessment.summary["scenario"] == scenario]
    return float(part["rpm"].iloc[0])


def sector_table(assessment: Assessment, scenario: str) -> str:
    """Sector RMS of each component per 45° sector, with the baseline's and their ratio:
    the columns of ``sectors.csv`` in the same order (a reference scenario shows its own
    levels only)."""
    df = assessment.sectors[scenario].reset_index(drop=True)
    reference = assessment.is_reference(scenario)
    headers = ["sector", "crank angle [deg]"]
    for c in COMPONENTS:
        headers += [f"{c} [mm/s]"]
        if not reference:
            headers += [f"{c} baseline [mm/s]", f"{c} ratio"]
    rows = []
    for _, r in df.iterrows():
        row: list[Any] = [int(r["sector"]), f"{r['start_deg']:g}–{r['end_deg']:g}"]
        for c in COMPONENTS:
            row += [number(r[f"{c}_vrms_mm_s"], 4)]
            if not reference:
                row += [number(r[f"{c}_baseline_vrms_mm_s"], 4), number(r[f"{c}_ratio"], 2)]
        rows.append(row)
    return split_table(rows, headers, key=2, group=1 if reference else 3)


def rules_table(assessment: Assessment, scenario: str) -> str:
    """The fuzzy rules that fired behind each component's impact and risk."""
    df = assessment.rules[assessment.rules["scenario"] == scenario]
    if df.empty:
        return "No rule fired."
    rows = [[r["component"], r["system"], r["rule"], fmt(r["strength"], 4)]
            for _, r in df.iterrows()]
    return md_table(rows, ["component", "system", "rule", "firing strength"])


def worksheet(assessment: Assessment) -> str:
    """The FMEA worksheet: every known failure mode, with where the run indicated it.

    Risk level is the fuzzy risk-matrix level (it replaces the classic RPN, whose
    occurrence scale the likelihood table already gives); for a mode the run indicated it
    is the highest level among the scenarios that indicated it, otherwise the component's
    highest level in the run. The action is the mode's action at that level. The short
    columns form the table; cause, effect, signature and action follow it, one bullet per
    mode.
    """
    summary = assessment.summary
    rows = []
    for m in assessment.knowledge.modes():
        comp_rows = summary[summary["component"] == m.component]
        if comp_rows.empty:  # a component no assessed record measures (enginehealth assess)
            continue
        indicated = [s for s in assessment.scenarios
                     if (mt := assessment.matches[s].get(m.component)) is not None
                     and mt.mode.id == m.id]
        pool = comp_rows[comp_rows["scenario"].isin(indicated)] if indicated else comp_rows
        level = int(pool["risk_level"].max())
        like = float(comp_rows["likelihood"].iloc[0])
        judged = level >= 1  # level 0: every record's sensor on this part failed its checks
        rows.append([
            m.component, m.name, m.severity, m.detection, number(like, 1),
            level if judged else MISSING,
            ", ".join(indicated) if indicated else MISSING, m.cause,
            f"{m.local_effect} → {m.end_effect}", signature_text(m.signature),
            m.action(level) if judged else
            "Not judged: the sensor on this part failed its checks in every record; "
            "check the sensor and its cable.",
        ])
    return split_table(rows, ["component", "failure mode", "severity", "detection",
                              "likelihood", "risk level", "indicated by", "cause",
                              "effect (local → end)", "shows as", "action"], key=2,
                       limit=min(LINE_LIMIT, 150))


def _zone_text(table: ZoneTable) -> str:
    return (f"{table.name}: Good / Satisfactory / Unsatisfactory / Unacceptable split at "
            + " / ".join(f"{v:g}" for v in zone_limits(table)) + " mm/s")


def zone_limits(table: ZoneTable) -> tuple[float, ...]:
    """The three zone boundaries A/B, B/C, C/D of a zone table [mm/s]."""
    return tuple(float(v) for v in table.limits_mm_s)


def _likelihood_rows(assessment: Assessment) -> list[list[str]]:
    from enginehealth.inference.risk.likelihood_scale import DEFAULT_LIKELIHOOD

    rows = []
    summary = assessment.summary
    for c in COMPONENTS:
        rows_c = summary[summary["component"] == c]
        if rows_c.empty:  # a component no assessed record measures (enginehealth assess)
            continue
        used = float(rows_c["likelihood"].iloc[0])
        default = DEFAULT_LIKELIHOOD.get(c) if hasattr(DEFAULT_LIKELIHOOD, "get") else None
        reason = getattr(default, "reason", "") if default is not None else ""
        default_value = getattr(default, "value", None) if default is not None else None
        if default_value is not None and abs(float(default_value) - used) > 1e-9:
            reason = f"overridden in config (default {float(default_value):g}: {reason})"
        rows.append([c, fmt(used, 1), reason])
    return rows


def _intervals(model: Any) -> str:
    (b_lo, b_hi), (e_lo, e_hi) = model.interval()
    return f"{b_lo:.2f}-{b_hi:.2f}; {e_lo:,.0f}-{e_hi:,.0f} h"


def likelihood_section(assessment: Assessment, console: bool = False) -> str:
    """The numbers behind each likelihood and the spread of each risk.

    Markdown for ``fmea.md`` (``console=False``): the horizon, hours, life models and
    Monte Carlo seed, the rules (probability bands, evidence steps) and one row per
    judgement. ``console=True``: a few plain lines for the terminal (the judgements whose
    likelihood the hours or the evidence raised, or why the default was used).
    """
    from enginehealth.inference.risk.likelihood import EVIDENCE_RULES, PROBABILITY_BANDS
    from enginehealth.inference.risk.likelihood_scale import LIKELIHOOD_TERMS

    la = assessment.likelihood
    if la is None:
        if console:
            return ""
        return "\n".join(["### Failure likelihood per component", "",
                          split_table(_likelihood_rows(assessment),
                                      ["component", "likelihood (1..5)", "reason"]), ""]) + "\n"
    st = la.settings
    judged = [la.judged[(s, c)] for s in assessment.scenarios
              for c in assessment.judgements.get(s, {}) if (s, c) in la.judged]
    if console:
        if not st.has_hours:
            return ("likelihood: the defaults (1, Rare) — no running hours or history given "
                    "(--hours, --history, [engine] running_hours)\n")
        lines = [f"likelihood over the next {st.horizon_h:,.0f} h: {j.record} {j.component}: "
                 f"{j.reason}; risk {j.spread.text() if j.spread else 'not judged'}"
                 for j in judged if j.step > 0 or j.life_class > 1]
        return "".join(f"{line}\n" for line in lines)
    pct = lambda p: "—" if not math.isfinite(p) else f"{100 * p:.3g} %"  # noqa: E731
    hours = ("not given" if st.running_hours is None else f"{st.running_hours:,.0f} h")
    out = ["### Failure likelihood and risk spread", ""]
    if not st.has_hours:
        out += [wrap("No running hours or maintenance history were given (`--hours`, "
                     "`[engine] running_hours`, `[engine.hours_since_overhaul]`, `--history`), "
                     "so every likelihood is its default or config value (1, Rare: an "
                     "estimate consistent with the source study's level-1 risk); the life "
                     "models and the vibration evidence are not used."), ""]
    out += [*bullets([f"Engine running hours: {hours}; history: "
                      f"{st.history.source if st.history is not None else 'none'}; horizon "
                      f"{st.horizon_h:,.0f} running hours.",
                      f"Risk spread: seeded Monte Carlo, {st.samples} samples per judgement, "
                      f"seed {st.seed} (Weibull parameters from their log-normal, running "
                      f"hours with a relative sd of {st.hours_sd_fraction:g}, the level "
                      "re-estimated on bootstrap resamples of the record's cycles); 'level L "
                      "(a-b), p %' is the judged level, the central 90 % of the sampled levels "
                      "and the share of samples at L."]), "",
            split_table([[c, f"{lf.model.shape:.2f}", f"{lf.model.scale_h:,.0f}",
                       "—" if lf.age_h is None else f"{lf.age_h:,.0f}",
                       "—" if lf.age_h is None else pct(float(lf.model.conditional_failure(
                           lf.age_h, st.horizon_h))),
                       _intervals(lf.model),
                       lf.model.source + (f" ({lf.note})" if lf.note else "")]
                      for c, lf in la.lives.items()],
                        ["component", "Weibull shape", "scale [h]", "age [h]",
                         f"P(failure within {st.horizon_h:,.0f} h)",
                         "90 % intervals (shape; scale)", "source"]), "",
            "Rules: the failure probability within the horizon gives a class, the vibration "
            "evidence adds a step, the likelihood is their sum (at most 5).", "",
            md_table([[f"{'below' if k < 4 else 'from'} "
                       f"{100 * PROBABILITY_BANDS[min(k, 3)]:g} %"
                       + (f" (from {100 * PROBABILITY_BANDS[k - 1]:g} %)" if 0 < k < 4 else ""),
                       f"{k + 1} {LIKELIHOOD_TERMS[k]}"] for k in range(5)],
                     ["P within the horizon", "class"]), "",
            md_table([[cond, f"+{step}"] for cond, step in EVIDENCE_RULES],
                     ["vibration evidence", "step"]), "",
            split_table([[j.record, j.component, pct(j.probability),
                          str(j.life_class) if j.life_class else "—", f"+{j.step}",
                          fmt(j.value, 0) if math.isfinite(j.value) else "—",
                          j.spread.text() if j.spread else "not judged", j.reason]
                         for j in judged],
                        ["scenario", "component", "P", "class", "evidence", "likelihood",
                         "risk level (90 % range), share", "reason"], key=2), ""]
    return "\n".join(out) + "\n"


def _as_rows(table: Any) -> tuple[list[str], list[list[Any]]]:
    if isinstance(table, pd.DataFrame):
        return list(table.columns), table.astype(object).values.tolist()
    rows = list(table)
    if rows and isinstance(rows[0], Mapping):
        headers = list(dict.fromkeys(k for r in rows for k in r))
        return headers, [[r.get(h, "") for h in headers] for r in rows]
    return [], [list(r) if isinstance(r, list | tuple) else [r] for r in rows]


def version_lines(meta: Mapping[str, Any]) -> list[str]:
    """The recognisable version lines the golden test normalises."""
    lines = [f"- enginehealth version: {meta.get('version', 'unknown')}"]
    pkgs = meta.get("package_versions") or {}
    if isinstance(pkgs, Mapping):
        text = ", ".join(f"{k} {v}" for k, v in pkgs.items())
    else:
        text = ", ".join(str(p) for p in pkgs)
    lines.append(f"- package versions: {text or 'not recorded'}")
    return lines


#: ``meta`` keys printed in their own place; any other key is printed as ``- key: value``.
#: ``zone_table`` and ``likelihood`` are shown from the assessment's settings instead.
_KNOWN_META = ("version", "package_versions", "seeds", "parameter_sources", "parameters",
               "judged_against",
               "scenarios", "zone_table", "likelihood", "crossings")


def _is_empty(table: Any) -> bool:
    if table is None:
        return True
    if isinstance(table, pd.DataFrame):
        return table.empty
    return not list(table)


def _is_measured(result: SimulationResult) -> bool:
    return bool(result.info.get("record"))


def parameters_appendix(meta: Mapping[str, Any]) -> str:
    """The parameter sources and scenario definitions of the run (``meta``)."""
    out = ["### Parameter sources", ""]
    sources = meta.get("parameter_sources", meta.get("parameters"))
    if _is_empty(sources):
        out.append("Not recorded for this run.")
    else:
        headers, rows = _as_rows(sources)
        out.append(split_table(rows, headers, key=2))
    scen = meta.get("scenarios")
    if not _is_empty(scen):
        headers, rows = _as_rows(scen)
        out += ["", "### Scenario definitions", "", split_table(rows, headers)]
    return "\n".join(out) + "\n"


def assumptions(assessment: Assessment, results: Sequence[SimulationResult],
                meta: Mapping[str, Any]) -> str:
    """The assumptions: ISO caveat, zones, thresholds, likelihoods, seeds, versions."""
    th = assessment.thresholds
    items = [ISO_CAVEAT, BASELINE_CAVEAT,
             f"Zones: {_zone_text(assessment.settings.zone_table)} "
             f"(velocity RMS, 10–1000 Hz; 2–1000 Hz below 600 rpm).",
             f"Anomaly limits against the healthy baseline at the same speed: overall "
             f"RMS ratio >= {th.overall_ratio:g} (the 25 % change ISO 10816 practice treats as "
             f"significant), a 45° sector RMS ratio >= {th.sector_ratio:g} where the sector "
             f"holds at least {th.sector_min_fraction:g} x the baseline RMS, a kurtosis rise "
             f"(record minus baseline) >= {th.kurtosis_rise:g}, a crest-factor or "
             f"spectral-centroid ratio >= {th.crest_ratio:g} / {th.centroid_ratio:g}.",
             "Risk: fuzzy risk matrix of the source study (likelihood x impact, ranks 1..25, "
             "levels by the bands 1–5, 6–11, 12–15, 16–19, 20–25).",
             "Baselines: " + ", ".join(
                 f"{s} is the healthy reference" if s == b else f"{s} against {b}"
                 for s, b in assessment.baseline_of.items()) + ".",
             "Cycles: every report counts the whole 720° cycles the judgement scored.",
             f"FMEA knowledge: {_knowledge_sources(assessment)}."]
    out = ["## Appendix C — Assumptions", "", *bullets(items),
           "", likelihood_section(assessment).rstrip("\n")]
    measured = {r.scenario for r in results if _is_measured(r)}
    seeds = meta.get("seeds") or {r.scenario: r.seed for r in results}
    seeds = {k: v for k, v in seeds.items() if k not in measured}
    run = []
    if seeds:
        run.append("seeds: " + ", ".join(f"{k} {v}" for k, v in seeds.items())
                   + (" (measured records have none)" if measured else ""))
    runs = sorted({_simulation_text(r.info) for r in results if "reltol" in r.info})
    if runs:
        run.append("simulation: " + "; ".join(runs))
    run += [f"{key}: {value}" for key, value in meta.items() if key not in _KNOWN_META]
    out += ["", "### Run", "", *bullets(run), *version_lines(meta)]
    return "\n".join(out) + "\n"


def _simulation_text(info: Mapping[str, Any]) -> str:
    """How a result was integrated, from its ``info`` (enough to reproduce it)."""
    return (f"CVODES {info.get('method', 'bdf')}, reltol {info['reltol']:g}, abstol "
            f"{info['abstol']:g} on the scaled states, {info.get('warmup_cycles', '?')} "
            f"warm-up + {info.get('cycles', '?')} kept cycles of "
            f"{info.get('samples_per_cycle', '?')} samples")


def _knowledge_sources(assessment: Assessment) -> str:
    names = []
    for src in assessment.knowledge.sources:
        if Path(src).resolve() == DEFAULT_KNOWLEDGE_PATH.resolve():
            names.append("enginehealth/reports/fmea_knowledge.toml (packaged)")
        else:
            names.append(src)
    return ", ".join(names) or "none"


_ZONE_ORDER = ("Good", "Satisfactory", "Unsatisfactory", "Unacceptable")


def worst_zone(zones: Sequence[str]) -> str:
    """The worst ISO zone among judged components ("not judged" when none was judged)."""
    judged = [z for z in zones if z in _ZONE_ORDER]
    return max(judged, key=_ZONE_ORDER.index) if judged else "not judged"


def top_action(part: pd.DataFrame) -> tuple[str, str]:
    """``(component, action)`` a record calls for first: the source anomaly (not one
    transmitted from another part) of highest risk level and largest change, else a
    sensor fault, else the action of the highest risk level."""
    sources = part[part["anomaly"].astype(bool)
                   & ~part["failure_mode"].astype(str).str.startswith("transmitted")]
    if not sources.empty:
        row = sources.sort_values(["risk_level", "deviation_ratio"], ascending=False).iloc[0]
        return str(row["component"]), str(row["action"])
    faulty = part[part["sensor_check"].astype(str) != "ok"]
    if not faulty.empty:
        return str(faulty.iloc[0]["component"]), str(faulty.iloc[0]["action"])
    row = part.sort_values("risk_level", ascending=False, kind="stable").iloc[0]
    return "", str(row["action"])


def findings_table(assessment: Assessment) -> str:
    """Findings at a glance: one bullet per record with its worst zone, highest risk,
    flagged components (sources with their failure mode and change; components that only
    follow a source through the couplings; sensor faults), the top action and links to
    its report and figures."""
    items = []
    summary = assessment.summary
    for s in assessment.scenarios:
        part = summary[summary["scenario"] == s]
        level = int(part["risk_level"].max())
        label = str(part.loc[part["risk_level"].idxmax(), "risk_label"])
        against = ("the healthy reference" if assessment.is_reference(s)
                   else f"against {assessment.baseline_of[s]}")
        flagged = part[part["anomaly"].astype(bool)]
        transmitted = flagged["failure_mode"].astype(str).str.startswith("transmitted")
        src = [f"{r['component']} ({r['failure_mode']}, {number(r['deviation_ratio'], 2)} x "
               f"the baseline's RMS)" for _, r in flagged[~transmitted].iterrows()]
        follow = [str(c) for c in flagged[transmitted]["component"]]
        faulty = [f"{r['component']} ({r['sensor_check']})"
                  for _, r in part[part["sensor_check"].astype(str) != "ok"].iterrows()]
        if src or follow:
            what = "flagged: " + (", ".join(src) if src else "no source")
            if follow:
                what += "; following it through the couplings: " + ", ".join(follow)
        else:
            withheld = sorted({str(m) for m in part["failure_mode"]
                               if str(m).startswith("not judged:")})
            what = ("not judged against the baseline (" + "; ".join(
                m.removeprefix("not judged: ") for m in withheld) + ")" if withheld
                else "nothing flagged against the baseline")
        if faulty:
            what += "; sensor fault, not judged: " + ", ".join(faulty)
        comp, action = top_action(part)
        level_text = f"{level} ({label})" if level > 0 else "not judged"
        items.append(
            f"**{s}** ({rpm_text(float(part['rpm'].iloc[0]))} rpm, {against}): worst zone "
            f"{worst_zone(list(part['zone'].astype(str)))}, highest risk level {level_text}; "
            f"{what}. Top action{f' ({comp})' if comp else ''}: {_sentence(action)} "
            f"[report]({s}/report.md) · [figures]({s}/report.md#figures)")
    return "\n".join(bullets(items))


def _sentence(text: str) -> str:
    text = text.strip()
    return text if text.endswith((".", "!", "?")) else text + "."


def _header_line(assessment: Assessment, result: SimulationResult) -> str:
    """Speed, cycles scored, sample rate, baseline and seed (simulations) or source
    (measured records) of one record."""
    s = result.scenario
    cycles = assessment.cycles.get(s) or int(result.n_cycles + 1e-9)
    text = (f"{rpm_text(result.rpm)} rpm; {cycles} whole 720° cycles scored at "
            f"{number(result.fs_hz, 0)} Hz; ")
    text += ("the healthy reference at this speed" if assessment.is_reference(s)
             else f"healthy baseline: {assessment.baseline_of[s]}")
    if _is_measured(result):
        path = result.info.get("path")
        text += f"; measured record{f' {path}' if path else ''} (no seed: nothing random)"
    else:
        text += f"; seed {result.seed}"
    return text + "."


def fmea_markdown(assessment: Assessment, results: Sequence[SimulationResult],
                  meta: Mapping[str, Any]) -> str:
    """The whole ``fmea.md``: findings at a glance, the FMEA worksheet, each scenario's
    table, then an appendix with parameters, fired rules and assumptions."""
    by_name = {r.scenario: r for r in results}
    out = ["# FMEA report — Yanmar TF85 auxiliary diesel", "",
           wrap("Vibration zone, fuzzy impact and risk of each component, its anomaly "
                "against the healthy engine at the same speed, the failure mode that fits, "
                "and what to do. Details per scenario follow the worksheet; parameters, "
                "fired rules and assumptions are in the appendix."), ""]
    if meta.get("judged_against"):
        out += [wrap(f"**Judged against {meta['judged_against']}.**"), ""]
    out += ["## Findings at a glance", "", findings_table(assessment), "",
           "## FMEA worksheet", "",
           wrap("Severity and detection on the 1..10 FMEA scales (detection 10 = vibration "
                "monitoring will almost surely miss it); likelihood 1..5 as in the risk "
                "matrix; risk level from the fuzzy risk matrix, which stands in for an RPN."),
           "", worksheet(assessment), "", "## Scenarios", ""]
    for s in assessment.scenarios:
        out += [f"### Scenario {s}", "", wrap(_header_line(assessment, by_name[s])), "",
                scenario_table(assessment, s), ""]
        out += anomaly_lines(assessment, s) + [""]
    out += ["## Appendix A — Parameters", "", parameters_appendix(meta),
            "## Appendix B — Fired rules", "",
            wrap("The fuzzy rules behind each judgement, with their firing strength at the "
                 "component's velocity RMS (impact) and at its impact and likelihood (risk)."),
            ""]
    for s in assessment.scenarios:
        out += [f"### Fired rules: {s}", "", rules_table(assessment, s), ""]
    out.append(assumptions(assessment, results, meta))
    return "\n".join(out)


def signal_quality_lines(assessment: Assessment, scenario: str) -> list[str]:
    """How far a measured record can be trusted: crank phase, sensor checks, synchronous
    and background levels and the statistic behind each level verdict (empty for a
    simulation, whose phase is exact and which has no sensor)."""
    phase = assessment.phase.get(scenario)
    if phase is None or phase.source == "model":
        return []
    rows = []
    for c, j in assessment.judgements.get(scenario, {}).items():
        rows.append([c, j.sensor_check, number(j.vrms_mm_s, 3), number(j.sync_vrms_mm_s, 3),
                     number(j.background_vrms_mm_s, 3), j.statistic or MISSING])
    return ["## Signal quality", "",
            wrap(f"Crank phase: {phase.source.replace('_', ' ')} — {phase.explanation}."), "",
            wrap("The ISO RMS and zone are taken on the whole band, as the standard defines "
                 "them; the level and shape verdicts on the engine-synchronous part "
                 "(time-synchronous average over the record's cycles), tested against the "
                 "baseline with the record's own cycle-to-cycle scatter at a 1 % false-alarm "
                 "rate per record."), "",
            split_table(rows, ["component", "sensor check", "whole band [mm/s]",
                               "synchronous [mm/s]", "background [mm/s]", "level statistic"]),
            ""]


def scenario_markdown(assessment: Assessment, result: SimulationResult,
                      meta: Mapping[str, Any], figures: Sequence[str]) -> str:
    """The ``<scenario>/report.md``: table, anomalies, sectors, rules, figures, caveat."""
    s = result.scenario
    flagged = [c for c, an in assessment.anomalies[s].items() if an.flag]
    if assessment.is_reference(s):
        headline = (f"This is the healthy reference at {rpm_text(result.rpm)} rpm: the "
                    "scenarios at this speed are compared with it.")
    elif not flagged:
        headline = "No component departs from the healthy baseline."
    else:
        headline = "Anomaly against the healthy baseline: " + "; ".join(
            f"{c}: {anomaly_text(assessment.anomalies[s][c])}" for c in flagged) + "."
    faulty = [c for c, j in assessment.judgements.get(s, {}).items() if j.sensor_check != "ok"]
    if faulty:
        headline += (" Sensor fault, not judged: " + ", ".join(faulty)
                     + " (check the sensor and its cable).")
    absent = [c for c in COMPONENTS if c not in assessment.anomalies[s]]
    out = [f"# Scenario {s}", "", wrap(_header_line(assessment, result)), "",
           wrap(headline), "", "## Assessment", "", scenario_table(assessment, s), ""]
    out += signal_quality_lines(assessment, s)
    out += ["## Against the healthy baseline", ""]
    out += anomaly_lines(assessment, s)
    title = ("## Sector RMS (45° sectors of the 720° cycle, 0 = firing TDC)")
    note = ("Velocity RMS of each component in each 45° sector; the same columns as "
            "sectors.csv" + ("." if assessment.is_reference(s) else
                             ", with the baseline's and the ratio the anomaly test reads "
                             "(regularised by 5 % of the baseline's overall RMS, so a nearly "
                             "silent sector does not give a large ratio)."))
    if absent:
        note += (" " + MISSING + ": not measured in this record ("
                 + ", ".join(absent) + ").")
    out += ["", title, "", wrap(note), "", sector_table(assessment, s), "",
            "## Fired rules", "", rules_table(assessment, s), "", "## Figures", ""]
    from enginehealth.reports.figures import FIGURE_CAPTIONS  # the figure lines

    out += [f"![{FIGURE_CAPTIONS.get(f, f)}]({f})" for f in figures]
    out += ["", performance_markdown(result).rstrip("\n")] if performance_of(result) else []
    out += ["", *crossings_lines(meta, s)] if meta.get("crossings") else []
    out += ["", "## Caveat", "", wrap(ISO_CAVEAT), "", wrap(BASELINE_CAVEAT), ""]
    out += version_lines(meta)
    return "\n".join(out) + "\n"


def console_summary(assessment: Assessment) -> str:
    """A compact table for the terminal: one line per scenario and component."""
    rows = []
    for _, r in assessment.summary.iterrows():
        reference = assessment.is_reference(str(r["scenario"]))
        rows.append([r["scenario"], r["component"], number(r["vrms_mm_s"], 3), r["zone"],
                     number(r["impact"], 2), _level_text(r),
                     "reference" if reference else number(r["deviation_ratio"], 2),
                     _anomaly_cell(r), r["failure_mode"]])
    return md_table(rows, ["scenario", "component", "v_rms [mm/s]", "zone", "impact",
                           "risk level", "ratio to baseline", "anomaly", "failure mode"])
