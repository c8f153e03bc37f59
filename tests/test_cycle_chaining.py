"""The one-cycle integrator chained over cycles is the same ODE as one whole-grid call.

``simulate`` integrates one cycle per call, the cycle index ``k`` in the parameters and
``t = (k + s) T_cycle`` in the right-hand side (issue 14). Independent reasons it is
right:

* at a tight tolerance (reltol 1e-10) both arrangements converge to one solution of the
  ODE: the chained states agree with a whole-grid CVODES call built here from the
  model's own right-hand side to the tight tolerance's level -- on the piston fault,
  whose seeded multi-tone noise ``sin(2 pi f t + phi)`` runs on absolute time; with
  the cycle index left at 0 (time restarting each cycle) the second cycle is far off,
  so the check can fail;
* at the default tolerance the ISO RMS of both agree within the tolerance target 1e-3
  (docs/integration.md);
* a run is the same run continued: one warm-up cycle + one kept cycle is, bit for bit,
  the second cycle of two kept cycles (same calls, same bits); and a cache hit, a
  cold compile and the interpreter give equal bits.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from enginehealth import COMPONENTS
from enginehealth.cycle import cycle_period_s
from enginehealth.model import compiled as comp
from enginehealth.model.runtime import Runtime, cvodes_options
from enginehealth.model.scenarios import PRESETS
from enginehealth.model.settings import SimulationSettings
from enginehealth.model.simulate import evaluate, integrate_cycles, scenario_vector, simulate
from enginehealth.model.trajectories import ENV_TRAJECTORY_CACHE
from enginehealth.signals.metrics import velocity_rms

SAMPLES = 600  # 1.2 deg: enough to compare states, short to integrate


def _whole_grid(runtime: Runtime, settings: SimulationSettings, p: np.ndarray) -> np.ndarray:
    """States of one CVODES call over all cycles: the arrangement before issue 14."""
    model = runtime.model()
    _, x, pp = model.rhs.sx_in()
    s = ca.SX.sym("s")
    period = cycle_period_s(pp[model.index("rpm")])
    n = (settings.warmup_cycles + settings.cycles) * settings.samples_per_cycle
    grid = np.arange(1, n + 1) / settings.samples_per_cycle
    f = ca.integrator("whole_grid", "cvodes",
                      {"t": s, "x": x, "p": pp, "ode": period * model.rhs(s * period, x, pp)},
                      0.0, grid, cvodes_options(settings))
    return evaluate(f, {"x0": np.zeros(len(model.state_names)), "p": p}, "xf")[0]


def _velocities(runtime: Runtime, settings: SimulationSettings, p: np.ndarray,
                xf: np.ndarray) -> np.ndarray:
    model = runtime.model()
    n = xf.shape[1]
    t = np.arange(1, n + 1) * cycle_period_s(p[model.index("rpm")]) / settings.samples_per_cycle
    rows = [model.output_index[f"{c}_velocity_mm_s"] for c in COMPONENTS]
    return np.asarray(model.outputs.map(n, "serial")(t, xf, p))[rows]


def _relative(v: np.ndarray, ref: np.ndarray) -> float:
    """Largest over components of max |v - ref| / max |ref|."""
    return float(np.max(np.max(np.abs(v - ref), axis=1) / np.max(np.abs(ref), axis=1)))


def test_chained_cycles_converge_to_the_whole_grid_solution():
    settings = SimulationSettings(cycles=1, warmup_cycles=1, samples_per_cycle=SAMPLES,
                                  reltol=1e-10, abstol=1e-7)
    rt = Runtime()
    p = scenario_vector(rt.model(), PRESETS["piston-fault"])
    chained, _ = integrate_cycles(rt, settings, p)
    whole = _whole_grid(rt, settings, p)
    ref = _velocities(rt, settings, p, whole)
    deviation = _relative(_velocities(rt, settings, p, chained), ref)
    assert deviation < 1e-5, deviation
    # time restarting at each cycle (k = 0 twice) is another excitation in cycle 2
    integrator = rt.integrator(settings)
    first, _ = evaluate(integrator, {"x0": np.zeros(whole.shape[0]), "p": np.append(p, 0.0)},
                        "xf")
    wrong, _ = evaluate(integrator, {"x0": first[:, -1], "p": np.append(p, 0.0)}, "xf")
    n = SAMPLES
    wrong_dev = _relative(_velocities(rt, settings, p, np.hstack([first, wrong]))[:, n:],
                          ref[:, n:])
    assert wrong_dev > 100 * max(deviation, 1e-7), (wrong_dev, deviation)


def test_chained_iso_rms_agrees_with_the_whole_grid_call_at_the_default_tolerance():
    settings = SimulationSettings(cycles=2, warmup_cycles=1)
    rt = Runtime()
    res = simulate(PRESETS["piston-fault"], settings=settings, runtime=rt)
    p = scenario_vector(rt.model(), PRESETS["piston-fault"])
    n = settings.samples_per_cycle
    whole = _velocities(rt, settings, p, _whole_grid(rt, settings, p))[:, n - 1:-1]
    for i, c in enumerate(COMPONENTS):
        ours = velocity_rms(res.velocity_mm_s[c], res.fs_hz, res.rpm)
        theirs = velocity_rms(whole[i], res.fs_hz, res.rpm)
        assert ours == pytest.approx(theirs, rel=1e-3), c


def test_a_longer_warmup_is_the_same_run_continued(monkeypatch):
    monkeypatch.setenv(ENV_TRAJECTORY_CACHE, "0")  # two integrations, not one read back
    rt = Runtime()
    sc = PRESETS["crankshaft-fault"]
    two = simulate(sc, settings=SimulationSettings(cycles=2, warmup_cycles=0), runtime=rt)
    later = simulate(sc, settings=SimulationSettings(cycles=1, warmup_cycles=1), runtime=rt)
    n = later.t_s.size
    for c in COMPONENTS:
        assert np.array_equal(two.velocity_mm_s[c][n:], later.velocity_mm_s[c]), c
    assert two.info["steps"] == later.info["steps"] > 1000  # the same two cycles


@pytest.mark.skipif(comp.find_compiler() is None, reason="no C compiler")
def test_cold_compile_cache_hit_and_interpreter_give_the_same_bits(tmp_path, monkeypatch):
    monkeypatch.setenv(comp.ENV_CACHE_DIR, str(tmp_path / "cache"))
    monkeypatch.setenv(comp.ENV_JIT, "1")
    monkeypatch.setenv(ENV_TRAJECTORY_CACHE, "0")  # the compile cache's hit, not a kept run
    settings = SimulationSettings(cycles=1, warmup_cycles=1)
    sc = PRESETS["piston-fault"]
    cold = simulate(sc, settings=settings)  # a new Runtime: compiles into the empty cache
    hit = simulate(sc, settings=settings)   # another new Runtime: loads the entry
    assert len(list((tmp_path / "cache").glob("engine_cycles-*"))) == 1
    monkeypatch.setenv(comp.ENV_JIT, "0")
    interpreted = simulate(sc, settings=settings)
    for other in (hit, interpreted):
        assert other.info["steps"] == cold.info["steps"]
        for c in COMPONENTS:
            assert np.array_equal(other.velocity_mm_s[c], cold.velocity_mm_s[c]), c
        assert np.array_equal(other.pressure_pa, cold.pressure_pa)
