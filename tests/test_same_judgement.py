"""``report``, ``assess`` and ``sweep`` give the same judgement for the same signal.

All three call one diagnosis (:func:`enginehealth.inference.diagnosis.pipeline.diagnose`). The
crankshaft-fault preset (crank damping x0.3, main-bearing clearance x2.5, no scripted
noise, so a sweep point with the same two factors is the same simulation) is run through:

* ``report`` (the job): simulated and judged against medium-rpm;
* ``sweep``: the grid point rpm 1600, crankshaft damping 0.3, bearing clearance 2.5, judged
  against the grid's healthy run at 1600 rpm (the same simulation as medium-rpm);
* ``assess``: the simulation written to a CSV as a logger would (velocity columns, time
  from firing TDC) and judged against the model's healthy engine at the measured speed.

Zones, risk levels and the set of flagged components must agree; the RMS values of
report and sweep are the same numbers, assess's differ only by the resampling to its
crank-angle grid.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from enginehealth import COMPONENTS
from enginehealth.jobs import Project, SweepSpec, assess_records, report, sweep
from enginehealth.model.runtime import Runtime
from enginehealth.model.settings import SimulationSettings

SETTINGS = SimulationSettings(cycles=10, warmup_cycles=3)  # 10 cycles: the fewest assess takes


@pytest.fixture(scope="module")
def runtime():
    return Runtime()


@pytest.fixture(scope="module")
def reported(runtime):
    return report(["crankshaft-fault"], out=None, settings=SETTINGS, runtime=runtime, jobs=1)


def test_report_and_sweep_judge_the_same_point_alike(reported, runtime, tmp_path):
    summary = reported.assessment.summary.set_index("component")
    out = tmp_path / "sweep.csv"
    n = sweep(SweepSpec(rpm=(1600.0,), crankshaft_damping_factor=(0.3,),
                        bearing_clearance_factor=(2.5,)),
              out, project=Project.load(), settings=SETTINGS, runtime=runtime, jobs=1)
    assert n == 1
    row = pd.read_csv(out).iloc[0]
    flagged = set(str(row["flagged"]).split(";")) - {"nan", ""}
    assert flagged == set(summary.index[summary["anomaly"]])
    assert flagged  # the fault is seen at all
    for c in COMPONENTS:
        assert row[f"{c}_zone"] == summary.loc[c, "zone"], c
        assert row[f"{c}_risk_level"] == summary.loc[c, "risk_level"], c
        assert row[f"{c}_vrms_mm_s"] == pytest.approx(summary.loc[c, "vrms_mm_s"], abs=2e-6)
        assert row[f"{c}_deviation_ratio"] == pytest.approx(summary.loc[c, "deviation_ratio"],
                                                            abs=1e-4)


def test_report_and_assess_judge_the_same_signal_alike(reported, runtime, tmp_path):
    summary = reported.assessment.summary.set_index("component")
    sim = reported.results[0]
    path = tmp_path / "crankshaft-fault.csv"
    cols = {"time_s": sim.t_s}
    cols.update({f"{c}_velocity_mm_s": sim.velocity_mm_s[c] for c in COMPONENTS})
    pd.DataFrame(cols).to_csv(path, index=False, float_format="%.10g")
    got = assess_records([path], rpm=1600.0, settings=SETTINGS, runtime=runtime)
    measured = got.assessment.summary.set_index("component")
    assert list(measured.index) == list(COMPONENTS)
    for col in ("zone", "risk_level", "anomaly", "failure_mode"):
        assert list(measured[col]) == list(summary[col]), col
    # the record's grid (S samples per cycle) and ISO-band processing keep the RMS to 1e-3
    assert np.allclose(measured["vrms_mm_s"], summary["vrms_mm_s"], rtol=1e-3)
