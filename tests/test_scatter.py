"""Cycle-to-cycle combustion scatter (issue 11): fields, draws, smoothness, and what a
simulation with scatter shows.

Independent reasons the numbers are right:

* the scatter multiplies the combustion pressure rise, so the ratio of a cycle's
  fired-to-motored pressure rise to the mean engine's is ``1 + delta_k`` at every angle
  (the motored pressure comes from a separate load-0 run, not from the code under test);
* the IMEP of each cycle is the closed integral of ``p dV`` of the simulated pressure over
  the crank-slider volume (geometry from the datasheet); the motored cycle does almost no
  net work, so the CoV of IMEP (Heywood's measure of cyclic variability) follows the CoV of
  the heat released;
* a shift of the start of combustion moves the whole burn (durations unchanged), so the
  angle of half the cycle's pressure rise (CA50 of the pressure ratio) moves by the shift;
* a sample of ``N`` cycles estimates a standard deviation with relative standard error
  ``1 / sqrt(2 (N - 1))`` (normal theory), which bounds how far a record's CoV may stand
  from the set value.
"""

from __future__ import annotations

import dataclasses
import math

import casadi as ca
import numpy as np
import pytest

from enginehealth.cycle import CYCLE_DEG
from enginehealth.errors import ConfigError
from enginehealth.inference.diagnosis.synchronous import sync_levels, synchronous_average
from enginehealth.model import cylinder
from enginehealth.model.engine import STATE_NAMES, EngineModel
from enginehealth.model.parameters import ParameterSet
from enginehealth.model.scenarios import (
    PRESETS,
    SCATTER_STREAM,
    Scenario,
    fault_fields,
    numeric_fields,
    scenario_from_table,
    sweep_fields,
)
from enginehealth.model.settings import SimulationSettings
from enginehealth.model.simulate import simulate

PS = ParameterSet.default()
SCATTER_FIELDS = ("combustion_cov", "combustion_timing_sd_deg")
N = cylinder.N_SCATTER_CYCLES


# ----------------------------------------------------------------------------------------
# Scenario fields and draws
# ----------------------------------------------------------------------------------------
def test_scatter_fields_have_ranges_units_sources_and_are_no_fault_or_sweep_axis():
    fields = {f.name: f for f in numeric_fields()}
    faults = {f.name for f in fault_fields()}
    sweeps = {f.name for f in sweep_fields()}
    for name in SCATTER_FIELDS:
        f = fields[name]
        assert f.default == 0.0 and f.metadata["range"][0] == 0.0 and f.metadata["unit"]
        assert f.metadata["source"].startswith(("literature:", "estimate:"))
        assert name not in faults and name not in sweeps  # severity never sizes them
    assert "Heywood" in fields["combustion_cov"].metadata["source"]
    s = dataclasses.replace(PRESETS["medium-rpm"], name="x", combustion_cov=0.02,
                            combustion_timing_sd_deg=0.3)
    assert s.healthy and s.baseline_name == "x"  # scatter is no fault


@pytest.mark.parametrize("field,value", [("combustion_cov", 0.11), ("combustion_cov", -0.01),
                                         ("combustion_timing_sd_deg", 3.5),
                                         ("combustion_cov", math.nan)])
def test_scatter_out_of_range_is_refused_with_the_field_and_range(field, value):
    with pytest.raises(ConfigError, match=field):
        Scenario("x", "x", rpm=1600.0, **{field: value})
    with pytest.raises(ConfigError, match=rf"scenarios\.x\.{field}"):
        scenario_from_table("x", {"rpm": 1600, field: value}, "cfg.toml: scenarios.x")


def test_scatter_draws_are_seeded_standardised_and_leave_the_noise_tones_alone():
    s = PRESETS["piston-fault"]
    dev, shift = s.scatter_draws()
    assert dev.shape == shift.shape == (N,)
    for z in (dev, shift):
        assert abs(z.mean()) < 1e-15 and z.std() == pytest.approx(1.0, rel=1e-14)
    assert np.array_equal(dev, s.scatter_draws()[0])  # deterministic
    assert not np.allclose(dev, shift)  # two streams
    other = dataclasses.replace(s, seed=s.seed + 1)
    assert not np.allclose(dev, other.scatter_draws()[0])
    # the draws are Gaussian before standardising: the stream is default_rng([seed, 1])
    raw = np.random.default_rng([s.seed, SCATTER_STREAM]).standard_normal((2, N))
    assert np.corrcoef(raw[0], dev)[0, 1] == pytest.approx(1.0, abs=1e-12)
    # the noise tones are drawn from default_rng(seed) as before: scatter does not move them
    scattered = dataclasses.replace(s, combustion_cov=0.03, combustion_timing_sd_deg=0.5)
    op, op_s = s.operating(), scattered.operating()
    assert {k for k in op if op[k] != op_s[k]} == set(SCATTER_FIELDS)
    assert set(op) <= set(EngineModel().parameter_names)


# ----------------------------------------------------------------------------------------
# The per-cycle values in the model: exact within a cycle, smooth between, no jump
# ----------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def scatter_fn():
    """cycle_scatter as a CasADi function of the crank angle and the scatter entries."""
    phi = ca.SX.sym("phi")
    names = list(cylinder.SCATTER_DEFAULTS)
    q = ca.SX.sym("q", len(names))
    pv = {n: q[i] for i, n in enumerate(names)}
    delta, shift = cylinder.cycle_scatter(phi, pv)
    f = ca.Function("scatter", [phi, q], [delta, shift])
    s = dataclasses.replace(PRESETS["medium-rpm"], name="x", combustion_cov=0.02,
                            combustion_timing_sd_deg=0.4, seed=11)
    op = s.scatter_operating()
    return f, np.array([op[n] for n in names]), s


def _eval(f, q, phi_rad):
    out = f.map(len(phi_rad))(np.asarray(phi_rad, dtype=float)[None, :], q)
    return np.array(out[0]).ravel(), np.array(out[1]).ravel()


def test_each_cycle_takes_its_own_slot_exactly_over_its_combustion(scatter_fn):
    f, q, s = scatter_fn
    dev, shift = s.scatter_draws()
    cycles = np.arange(0, 2 * N + 3)  # past the repetition: cycle n takes slot n mod 64
    for off_deg in (-280.0, -150.0, 0.0, 60.0, 150.0, 280.0):  # within 283 deg: logistic = 1.0
        phi = np.radians(CYCLE_DEG * cycles + off_deg)
        d, sh = _eval(f, q, phi)
        assert np.array_equal(d, 0.02 * dev[cycles % N]), off_deg
        assert np.array_equal(sh, 0.4 * shift[cycles % N]), off_deg


def test_the_blend_is_smooth_at_the_gas_exchange_tdc_and_the_slot_switch_has_no_jump(scatter_fn):
    f, q, s = scatter_fn
    dev, _ = s.scatter_draws()
    # the blend: monotone from cycle 4's value to cycle 5's over a few degrees around 360
    deg = np.linspace(4 * CYCLE_DEG + 270.0, 4 * CYCLE_DEG + 450.0, 3601)
    d, _ = _eval(f, q, np.radians(deg))
    lo, hi = 0.02 * dev[4], 0.02 * dev[5]
    assert d[0] == lo and d[-1] == hi
    frac = (d - lo) / (hi - lo)  # 0 -> 1 across the blend
    assert np.all(np.diff(frac) >= -1e-12)
    assert np.interp(0.5, frac, deg) == pytest.approx(4 * CYCLE_DEG + 360.0, abs=0.05)
    rise_deg = np.interp(0.9, frac, deg) - np.interp(0.1, frac, deg)
    # logistic of scale 2 deg: 10-90 % over 2 ln 9 scales = 8.8 deg
    assert rise_deg == pytest.approx(2.0 * math.log(9.0) * cylinder.SCATTER_BLEND_DEG, rel=0.01)
    # the slot indices switch at firing TDC of the other parity: bit-identical either side
    for n in (1, 2, 3, 63, 64, 65):
        phi0 = math.radians(CYCLE_DEG * n)
        sides = np.array([np.nextafter(phi0, -np.inf), phi0, np.nextafter(phi0, np.inf)])
        for part in _eval(f, q, sides):
            assert part[0] == part[1] == part[2], n


def test_no_scatter_gives_the_mean_engine_bit_for_bit_in_pressure_and_rhs():
    # cylinder pressure: scatter (0, 0) vs none, over two cycles
    phi = ca.SX.sym("phi")
    pv = {n: float(PS[n]) for n in PS.names()}
    plain = ca.Function("p", [phi], [cylinder.cylinder_pressure(phi, 0.75, pv, 1600.0)])
    zero = ca.Function("p0", [phi], [cylinder.cylinder_pressure(phi, 0.75, pv, 1600.0,
                                                                scatter=(0.0 * phi, 0.0 * phi))])
    grid = np.radians(np.linspace(-360.0, 1080.0, 9001))[None, :]
    assert np.array_equal(np.array(plain.map(grid.size)(grid)),
                          np.array(zero.map(grid.size)(grid)))
    # the model's right-hand side: zero CoV and spread kill the draws exactly
    model = EngineModel()
    s = PRESETS["medium-rpm"]
    drawn = dataclasses.replace(s, seed=99)
    p0 = model.parameter_vector(s.parameters(PS), **{**s.operating(),
                                                     **cylinder.SCATTER_DEFAULTS})
    p1 = model.parameter_vector(s.parameters(PS), **drawn.operating())
    assert not np.array_equal(p0, p1)
    rng = np.random.default_rng(3)
    t = rng.uniform(0.0, 0.5, 400)[None, :]
    x = rng.normal(0.0, 1.0, (len(STATE_NAMES), 400))
    f = model.rhs.map(400)
    assert np.array_equal(np.array(f(t, x, p0)), np.array(f(t, x, p1)))


# ----------------------------------------------------------------------------------------
# A simulation with scatter
# ----------------------------------------------------------------------------------------
SETTINGS = SimulationSettings(cycles=8, warmup_cycles=1)
SPC = SETTINGS.samples_per_cycle
#: Scatter slot of the combustion in each kept cycle (kept cycles run from firing TDC to
#: firing TDC; the first firing TDC after the warm-up is that of scatter cycle 1).
SLOTS = np.arange(SETTINGS.warmup_cycles, SETTINGS.warmup_cycles + SETTINGS.cycles) % N
COV, SD_DEG, SEED = 0.02, 0.4, 5


@pytest.fixture(scope="module")
def runs():
    base = PRESETS["medium-rpm"]
    cases = {"mean": base, "motored": dataclasses.replace(base, name="m", load=0.0),
             "cov": dataclasses.replace(base, name="c", combustion_cov=COV, seed=SEED),
             "timing": dataclasses.replace(base, name="t", combustion_timing_sd_deg=SD_DEG,
                                           seed=SEED)}
    return {k: simulate(s, settings=SETTINGS) for k, s in cases.items()}, cases


def _cycles(x):
    return np.asarray(x).reshape(-1, SPC)


def _volume(crank_deg):
    """Cylinder volume [m^3] of the crank-slider (datasheet bore and stroke)."""
    r, l_rod = PS["stroke_m"] / 2.0, PS["conrod_length_m"]
    area = math.pi / 4.0 * PS["bore_m"] ** 2
    v_c = area * PS["stroke_m"] / (PS["compression_ratio"] - 1.0)
    ph, lam = np.radians(crank_deg), r / l_rod
    return v_c + area * (r * (1 - np.cos(ph)) + l_rod * (1 - np.sqrt(1 - (lam * np.sin(ph)) ** 2)))


def _imep(res):
    """IMEP of each cycle [Pa]: closed trapezoid of p dV over the 720-degree cycle."""
    P, C = _cycles(res.pressure_pa), _cycles(res.crank_deg)
    V = _volume(C)
    Pc, Vc = np.hstack([P, P[:, :1]]), np.hstack([V, V[:, :1]])
    work = np.sum(0.5 * (Pc[:, 1:] + Pc[:, :-1]) * np.diff(Vc, axis=1), axis=1)
    return work / (math.pi / 4.0 * PS["bore_m"] ** 2 * PS["stroke_m"])


def _rise(res, motored):
    """Fired over motored pressure minus 1 in each cycle, and the crank angle [0, 720)."""
    ratio = _cycles(res.pressure_pa) / _cycles(motored.pressure_pa) - 1.0
    return ratio, _cycles(res.crank_deg)


def test_heat_release_and_imep_scatter_by_the_set_cov(runs):
    res, cases = runs
    dev, _ = cases["cov"].scatter_draws()
    delta = COV * dev[SLOTS]
    rise, crank = _rise(res["cov"], res["motored"])
    rise0, _ = _rise(res["mean"], res["motored"])
    burn = (crank[0] > 30.0) & (crank[0] < 120.0)  # closed cycle, most fuel burned
    np.testing.assert_allclose(rise[:, burn] / rise0[:, burn],
                               np.repeat((1.0 + delta)[:, None], burn.sum(), axis=1), rtol=1e-6)
    # IMEP: its CoV is that of the heat released (the motored cycle does ~no net work)
    imep, imep0 = _imep(res["cov"]), _imep(res["mean"])
    assert np.std(imep0) / np.mean(imep0) < 1e-12  # no scatter without it
    set_cov = np.std(1.0 + delta, ddof=1) / np.mean(1.0 + delta)
    assert np.std(imep, ddof=1) / np.mean(imep) == pytest.approx(set_cov, rel=0.02)
    # the record's CoV samples the set one: within 3 standard errors for 8 cycles
    se = COV / math.sqrt(2.0 * (SETTINGS.cycles - 1))
    assert abs(set_cov - COV) < 3.0 * se
    # the peak pressure scatters less: by (p_max - p_mot) / p_max at the peak
    P, M = _cycles(res["cov"].pressure_pa), _cycles(res["motored"].pressure_pa)
    i = np.argmax(_cycles(res["mean"].pressure_pa)[0])
    peak = P.max(axis=1)
    share = 1.0 - M[0, i] / _cycles(res["mean"].pressure_pa)[0, i]
    assert 0.3 < share < 0.6
    assert np.std(peak, ddof=1) / np.mean(peak) == pytest.approx(share * set_cov, rel=0.1)
    # the mean cycle is the mean engine's within the standard error of the mean
    mean_shift = np.mean(delta)
    assert abs(mean_shift) < 3.0 * COV / math.sqrt(SETTINGS.cycles)
    # (where the cycles scatter: from the start of combustion on, not in round-off)
    diff = P.mean(axis=0) - _cycles(res["mean"].pressure_pa)[0]
    sem = P.std(axis=0, ddof=1) / math.sqrt(SETTINGS.cycles)
    burning = sem > 1e-3 * sem.max()
    assert np.max(np.abs(diff[burning]) / sem[burning]) < 3.0


def test_start_of_combustion_moves_by_the_set_shift(runs):
    res, cases = runs
    _, shift = cases["timing"].scatter_draws()
    rise, crank = _rise(res["timing"], res["motored"])
    ca50 = []
    for r, c in zip(rise, crank, strict=True):
        th = np.where(c >= 360.0, c - CYCLE_DEG, c)
        m = (th > -30.0) & (th < 150.0)
        r, th = r[m], th[m]
        j = int(np.argmax(r >= 0.5 * r.max()))
        ca50.append(th[j - 1] + (0.5 * r.max() - r[j - 1]) / (r[j] - r[j - 1])
                    * (th[j] - th[j - 1]))
    ca50 = np.array(ca50)
    set_shift = SD_DEG * shift[SLOTS]
    # sampled every 0.3 deg, linear interpolation: the burn curves match to 2e-3 deg
    np.testing.assert_allclose(ca50 - ca50.mean(), set_shift - set_shift.mean(), atol=2e-3)
    se = SD_DEG / math.sqrt(2.0 * (SETTINGS.cycles - 1))
    assert abs(np.std(ca50, ddof=1) - SD_DEG) < 3.0 * se
    # the heat released is unchanged by timing alone
    assert np.ptp(rise[:, np.argmin(np.abs(crank[0] - 130.0))]) < 1e-3 * rise.max()


def test_vibration_scatters_from_cycle_to_cycle_so_the_jackknife_errors_are_positive(runs):
    res, _ = runs
    for comp in ("piston", "crankshaft"):
        quiet = sync_levels(synchronous_average(res["mean"].velocity_mm_s[comp], SPC))
        for kind in ("cov", "timing"):
            avg = synchronous_average(res[kind].velocity_mm_s[comp], SPC)
            lv = sync_levels(avg)
            assert lv.overall_se > 20.0 * quiet.overall_se, (comp, kind)
            assert lv.overall_se > 1e-3 * lv.overall, (comp, kind)
            cov_rms = np.std(avg.cycle_rms, ddof=1) / np.mean(avg.cycle_rms)
            assert cov_rms > 0.002, (comp, kind)


def test_reports_list_the_scatter_of_every_scenario():
    # the report's appendix documents every scenario input (tests/golden/fmea.md lists
    # combustion_cov and combustion_timing_sd_deg, 0 for the presets)
    from enginehealth.reports.tables import parameters_appendix

    s = dataclasses.replace(PRESETS["medium-rpm"], name="x", combustion_cov=0.02,
                            combustion_timing_sd_deg=0.3)
    d = s.to_dict()
    assert (d["combustion_cov"], d["combustion_timing_sd_deg"]) == (0.02, 0.3)
    text = parameters_appendix({"scenarios": [PRESETS["medium-rpm"].to_dict(), d]})
    header = next(line for line in text.splitlines() if "combustion_cov" in line)
    assert "combustion_timing_sd_deg" in header
    row = next(line for line in text.splitlines()
               if line.startswith("| x ") and "0.02" in line)
    assert "0.3" in row
