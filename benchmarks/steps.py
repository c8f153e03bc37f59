"""Section 1c: where the CVODES steps go (issue 31, first item).

``python -m benchmarks.steps [--quick]``. Nothing here changes the product: it measures
the project's one-cycle integrator (``runtime.build_cycle_integrator``: cycle-time ODE,
``SimulationSettings()`` tolerances and method, 2400 outputs per cycle) on the presets,
one steady-state cycle each (cycle index ``warmup``, from the state the chained warm-up
cycles end in), and answers:

* **Counters** (``Function.stats()`` after the call through ``simulate.evaluate``):
  steps per cycle, RHS evaluations, Newton iterations, linear-solver set-ups (= Jacobian
  evaluations), error-test and convergence failures, per step; and the split of the wall
  time of the call into the RHS (``t_wall_daeF``), the Jacobian (``t_wall_jacF``) and the
  rest (CVODES' own work: linear algebra, step and order selection, output
  interpolation; CasADi's wrapper). Compiled as the project compiles it (private cache).
* **Step profile**: the same cycle integrated once more with the RHS wrapped in an MX
  expression that adds the output of a ``casadi.Callback`` returning 0.0 (it records
  the time of every RHS evaluation; the counters and states are identical to the
  plain integrator's, checked). Attempts are the runs of evaluations at one time, an
  attempt followed by an earlier time failed; the rest are the accepted steps. Their
  size along the cycle, in crank degrees per 20-degree sector, and where it is smallest.
* **Limiting modes**: at the median-step instant and at the instant of the smallest
  step outside the cycle's first 2 degrees (CVODES restarts at every cycle start, order
  1 and a 1e-12 step), the eigenvalues of ``d rhs / d x`` (the scaled states: same
  eigenvalues as the physical ones) and, for the modes of largest ``h |lambda|``, their
  frequency ``|Im lambda| / 2 pi``, damping ratio ``-Re lambda / |lambda|``, the state
  that dominates the eigenvector, and ``h |lambda|`` (steps per period = 2 pi / (h |Im
  lambda|)).
* **Output cost**: the worst preset's cycle with 2400, 240 and 24 outputs per cycle
  (same ODE, tolerances, options; separate compiled integrators), alternating.
* **CVODES options**, alternating on the worst preset (steps, wall, ratio to the
  default), then every preset's ISO RMS (``warmup`` + ``cycles`` chained cycles,
  kept cycles only, the default's run as reference): a variant is acceptable when every
  preset's every component stays within 1e-4 relative.

``--quick``: medium-rpm, from rest (no warm-up), interpreted, 2 repetitions, one option
variant, RMS over 1 + 1 cycles.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import numpy as np

from benchmarks.machine import (
    Section,
    Table,
    alternate,
    fmt_e,
    fmt_s,
    fmt_x,
    median,
    private_compile_cache,
    run_section,
    say,
    section_main,
)

TITLE = "1c. Integrator: where the steps go (issue 31)"
ACCEPTABLE = 1e-4
TIGHT = (1e-10, 1e-7)
RT_TARGET = 5.0
SECTOR_DEG = 20.0
RESTART_DEG = 2.0

#: (label, extra CVODES options) of the option study; the first is the default
VARIANTS: tuple[tuple[str, dict[str, Any]], ...] = (
    ("default (Adams, Newton, max order 12)", {}),
    ("max_order 5", {"max_order": 5}),
    ("max_order 3", {"max_order": 3}),
    # CasADi 3.8's cvodes plugin reads "max_order"; "max_multistep_order" is accepted
    # and ignored (identical counters): a row to show it
    ("max_multistep_order 5 (ignored)", {"max_multistep_order": 5}),
    ("linear_solver csparse", {"linear_solver": "csparse"}),
    ("linear_solver lapacklu", {"linear_solver": "lapacklu"}),
    ("always_recalculate_jacobian false", {"always_recalculate_jacobian": False}),
    ("nonlinear_solver_iteration functional", {"nonlinear_solver_iteration": "functional"}),
    ("newton_scheme gmres", {"newton_scheme": "gmres"}),
    ("max_step_size 0.1 deg", {"max_step_size": 0.1 / 720.0}),
    ("BDF (method)", {"linear_multistep_method": "bdf"}),
)


@dataclass(frozen=True)
class Config:
    presets: tuple[str, ...]
    worst: str
    warmup: int
    cycles: int           # kept cycles of the RMS study
    reps: int
    compile_it: bool
    variants: tuple[tuple[str, dict[str, Any]], ...]
    outputs: tuple[int, ...] = (2400, 240, 24)


def _all_presets() -> tuple[str, ...]:
    from enginehealth.model.scenarios import PRESETS

    return tuple(PRESETS)


FULL = Config(presets=(), worst="piston-fault", warmup=3, cycles=8, reps=5, compile_it=True,
              variants=VARIANTS)
QUICK = Config(presets=("medium-rpm",), worst="medium-rpm", warmup=0, cycles=1, reps=2,
               compile_it=False, variants=VARIANTS[:2], outputs=(2400, 240))


# --------------------------------------------------------------------------------------
# integrators
# --------------------------------------------------------------------------------------
def cycle_integrator(samples: int = 2400, extra: dict[str, Any] | None = None,
                     compile_it: bool = True) -> Any:
    """``runtime.build_cycle_integrator``'s Function for ``samples`` outputs per cycle
    and the default settings' CVODES options plus ``extra`` (the same ODE, compiled
    through ``compiled()`` under a key of this section, or interpreted)."""
    import casadi as ca

    from enginehealth.model.compiled import compiled, fingerprint
    from enginehealth.model.runtime import Runtime, cvodes_options, cycle_ode
    from enginehealth.model.settings import SimulationSettings

    s, x, p, k, ode = cycle_ode(Runtime().model())
    grid = np.arange(1, samples + 1) / samples
    opts = {**cvodes_options(SimulationSettings()), **(extra or {})}

    def build(jit: dict[str, Any]) -> Any:
        return ca.integrator("steps_cycle", "cvodes",
                             {"t": s, "x": x, "p": ca.vertcat(p, k), "ode": ode},
                             0.0, grid, {**jit, **opts})

    if not compile_it:
        return build({})
    key = fingerprint("benchmarks-steps-1", ca.Function("f", [s, x, p, k], [ode]).serialize(),
                      json.dumps(opts, sort_keys=True, default=repr), str(samples))
    return compiled("steps_cycle", key, build)


def recording_integrator(samples: int = 2400) -> tuple[Any, list[float], Any]:
    """The default cycle integrator, interpreted, whose RHS also records the time of
    each evaluation (an MX ODE adding a Callback's 0.0). Returns (Function, the list the
    times go to, the Callback, which must outlive the Function)."""
    import casadi as ca

    from enginehealth.cycle import cycle_period_s
    from enginehealth.model.runtime import Runtime, cvodes_options
    from enginehealth.model.settings import SimulationSettings

    times: list[float] = []

    class Recorder(ca.Callback):
        def __init__(self) -> None:
            ca.Callback.__init__(self)
            self.construct("steps_recorder", {})

        def get_n_in(self) -> int:
            return 1

        def get_n_out(self) -> int:
            return 1

        def eval(self, arg: Any) -> list[float]:
            times.append(float(arg[0]))
            return [0.0]

    recorder = Recorder()
    model = Runtime().model()
    n_x, n_p = model.rhs.nnz_in(1), model.rhs.nnz_in(2)
    s, k = ca.MX.sym("s"), ca.MX.sym("k")
    x, p = ca.MX.sym("x", n_x), ca.MX.sym("p", n_p)
    period = cycle_period_s(p[model.index("rpm")])
    ode = period * model.rhs((k + s) * period, x, p)
    ode = ode + ca.vertcat(recorder(s), ca.MX.zeros(n_x - 1))
    grid = np.arange(1, samples + 1) / samples
    function = ca.integrator("steps_recording", "cvodes",
                             {"t": s, "x": x, "p": ca.vertcat(p, k), "ode": ode}, 0.0, grid,
                             cvodes_options(SimulationSettings()))
    return function, times, recorder


def accepted_steps(times: list[float]) -> np.ndarray:
    """Accepted step ends (cycle time) from the sequence of RHS evaluation times."""
    stack: list[float] = []
    for value in times:
        if stack and value == stack[-1]:
            continue
        while stack and value <= stack[-1]:
            stack.pop()  # a failed attempt (error test or convergence)
        stack.append(value)
    return np.asarray(stack)


class Runner:
    """One steady-state cycle through ``simulate.evaluate``; per-call counters (the
    buffer API accumulates the sub-function counters ``n_call_*`` / ``t_wall_*``)."""

    ACC = ("n_call_daeF", "n_call_jacF", "t_wall_daeF", "t_wall_jacF")

    def __init__(self, integrator: Any, x0: np.ndarray, pk: np.ndarray) -> None:
        self.integrator, self.x0, self.pk = integrator, x0, pk
        self.previous = dict.fromkeys(self.ACC, 0.0)

    def __call__(self) -> tuple[np.ndarray, dict[str, float]]:
        from enginehealth.model.simulate import evaluate

        xf, st = evaluate(self.integrator, {"x0": self.x0, "p": self.pk}, "xf")
        now = {k: float(st.get(k, 0.0)) for k in self.ACC}
        accumulated = now["n_call_daeF"] > st["nfevals"]
        call = {k: now[k] - self.previous[k] if accumulated else now[k] for k in self.ACC}
        self.previous.update(now)
        out = {k: float(st[k]) for k in ("nsteps", "nfevals", "nniters", "nlinsetups",
                                          "netfails", "nncfails")}
        out.update(t_rhs=call["t_wall_daeF"], t_jac=call["t_wall_jacF"],
                   n_jac=call["n_call_jacF"])
        return xf, out


@dataclass
class Case:
    """One preset's steady-state cycle: parameters, start state, period."""

    name: str
    p: np.ndarray
    pk: np.ndarray
    x0: np.ndarray
    rpm: float
    period: float


def make_case(name: str, cfg: Config, integrator: Any) -> Case:
    from enginehealth.cycle import cycle_period_s
    from enginehealth.model.runtime import Runtime
    from enginehealth.model.scenarios import PRESETS
    from enginehealth.model.simulate import evaluate, scenario_vector

    model = Runtime().model()
    sc = PRESETS[name]
    p = np.asarray(scenario_vector(model, sc), dtype=float).ravel()
    x = np.zeros(model.rhs.nnz_in(1))
    for k in range(cfg.warmup):
        x = evaluate(integrator, {"x0": x, "p": np.append(p, float(k))}, "xf")[0][:, -1]
    return Case(name, p, np.append(p, float(cfg.warmup)), x, float(sc.rpm),
                float(cycle_period_s(sc.rpm)))


# --------------------------------------------------------------------------------------
# parts
# --------------------------------------------------------------------------------------
def counters_table(cfg: Config, cases: dict[str, Case], integrator: Any,
                   section: Section) -> Table:
    table = Table(
        f"CVODES counters and wall split, one steady-state cycle (cycle {cfg.warmup}), "
        f"default settings, 2400 outputs, {'compiled' if cfg.compile_it else 'interpreted'}, "
        f"median of {cfg.reps}",
        ["preset", "rpm", "steps/cycle", "RHS/step", "Newton it./step", "Jacobians/step",
         "err-test fails/step", "conv. fails", "wall/cycle", "x real time", "wall/step",
         "RHS", "Jacobian", "rest"])
    factors: dict[str, float] = {}
    for name, case in cases.items():
        say(f"steps: counters, {name}")
        runner = Runner(integrator, case.x0, case.pk)
        walls, last = alternate({"c": runner}, cfg.reps)
        wall = median(walls["c"])
        st = last["c"][1]
        n = st["nsteps"]
        table.rows.append([
            name, f"{case.rpm:g}", f"{n:.0f}", f"{st['nfevals'] / n:.2f}",
            f"{st['nniters'] / n:.2f}", f"{st['nlinsetups'] / n:.3f}",
            f"{st['netfails'] / n:.3f}", f"{st['nncfails']:.0f}", fmt_s(wall),
            f"{case.period / wall:.2f}", fmt_s(wall / n), f"{st['t_rhs'] / wall:.0%}",
            f"{st['t_jac'] / wall:.0%}", f"{1 - (st['t_rhs'] + st['t_jac']) / wall:.0%}"])
        factors[name] = case.period / wall
    worst = min(factors, key=factors.get)
    section.target(f"issue 31: every preset's steady-state cycle >= {RT_TARGET:g}x real time "
                   "(the CVODES call alone)", f"{factors[worst]:.2f}x ({worst})",
                   factors[worst] >= RT_TARGET)
    return table


@dataclass
class Profile:
    ends: np.ndarray      # accepted step ends, cycle time, from 0
    sizes: np.ndarray     # step sizes, cycle time
    attempts: int
    stats: dict[str, float]


def step_profile(case: Case) -> Profile:
    from enginehealth.model.simulate import evaluate

    function, times, recorder = recording_integrator()
    xf, st = evaluate(function, {"x0": case.x0, "p": case.pk}, "xf")
    del recorder
    ends = accepted_steps(times)
    ends = ends[ends > 0.0]
    ends = np.concatenate([[0.0], ends])
    runs = sum(1 for i, v in enumerate(times) if i == 0 or v != times[i - 1])
    return Profile(ends, np.diff(ends), runs, {k: float(st[k]) for k in ("nsteps", "nfevals")})


def profile_table(profiles: dict[str, Profile]) -> Table:
    table = Table(
        "Step size along the cycle (accepted steps from the recorded RHS times; crank "
        "degrees of the 720-degree cycle)",
        ["preset", "steps (recorded / CVODES)", "RHS evals (recorded / CVODES)",
         f"steps in first {RESTART_DEG:g} deg (restart)", "median step", "10 % quantile",
         "smallest after restart (at)", f"densest {SECTOR_DEG:g}-deg sector (steps)",
         "sparsest sector (steps)"])
    for name, pr in profiles.items():
        deg = 720.0 * pr.sizes
        at = 720.0 * pr.ends[1:]
        late = at > RESTART_DEG
        i = int(np.argmin(np.where(late, deg, np.inf)))
        counts = sector_counts(pr)
        dense, sparse = int(np.argmax(counts)), int(np.argmin(counts))
        table.rows.append([
            name, f"{pr.sizes.size} / {pr.stats['nsteps']:.0f}",
            f"{pr.attempts} runs / {pr.stats['nfevals']:.0f}", f"{int(np.sum(~late))}",
            f"{np.median(deg):.4f} deg", f"{np.quantile(deg, 0.1):.4f} deg",
            f"{deg[i]:.2e} deg ({at[i]:.1f} deg)",
            f"{dense * SECTOR_DEG:g}-{(dense + 1) * SECTOR_DEG:g} ({counts[dense]})",
            f"{sparse * SECTOR_DEG:g}-{(sparse + 1) * SECTOR_DEG:g} ({counts[sparse]})"])
    return table


def sector_counts(pr: Profile) -> np.ndarray:
    bins = np.arange(0.0, 720.0 + SECTOR_DEG, SECTOR_DEG)
    return np.histogram(720.0 * pr.ends[1:], bins)[0]


def sector_table(name: str, pr: Profile) -> Table:
    counts = sector_counts(pr)
    at = 720.0 * pr.ends[1:]
    deg = 720.0 * pr.sizes
    rows = []
    for j, c in enumerate(counts):
        lo, hi = j * SECTOR_DEG, (j + 1) * SECTOR_DEG
        inside = deg[(at > lo) & (at <= hi)]
        rows.append([f"{lo:g}-{hi:g}", f"{c}",
                     f"{np.median(inside):.4f}" if inside.size else "-",
                     f"{np.min(inside):.2e}" if inside.size else "-"])
    return Table(f"Steps per {SECTOR_DEG:g}-degree sector, {name}",
                 ["crank deg", "steps", "median step [deg]", "smallest [deg]"], rows)


def mode_rows(name: str, case: Case, pr: Profile, top: int = 6) -> list[list[str]]:
    """Eigenvalues of the Jacobian at the median-step and smallest-step instants."""
    import casadi as ca

    from enginehealth.model.runtime import Runtime
    from enginehealth.model.simulate import evaluate

    model = Runtime().model()
    t, x, p = model.rhs.sx_in()
    jac = ca.Function("steps_jac", [t, x, p], [ca.densify(ca.jacobian(model.rhs(t, x, p), x))])
    at = pr.ends[1:]
    late = 720.0 * at > RESTART_DEG
    small = int(np.argmin(np.where(late, pr.sizes, np.inf)))
    med = int(np.argsort(pr.sizes)[pr.sizes.size // 2])
    picks = sorted({("median step", med), ("smallest step", small)}, key=lambda q: at[q[1]])
    tight = cycle_integrator_at([at[i] for _, i in picks])
    states = evaluate(tight, {"x0": case.x0, "p": case.pk}, "xf")[0]
    rows = []
    for j, (what, i) in enumerate(picks):
        h = pr.sizes[i] * case.period
        a = np.asarray(jac((case.pk[-1] + at[i]) * case.period, states[:, j], case.p))
        lam, vec = np.linalg.eig(a)
        order = np.argsort(-np.abs(lam))
        seen = 0
        for q in order:
            if lam[q].imag < 0 or seen >= top:
                continue
            seen += 1
            dominant = model.state_names[int(np.argmax(np.abs(vec[:, q])))]
            f = abs(lam[q].imag) / (2 * np.pi)
            rows.append([name, f"{what}, {720 * at[i]:.1f} deg, h = {fmt_s(h)}",
                         f"{lam[q].real:.4g} {'+' if lam[q].imag >= 0 else '-'} "
                         f"{abs(lam[q].imag):.4g}j", f"{f:,.0f}" if f else "0 (real)",
                         f"{-lam[q].real / abs(lam[q]):.3f}", dominant,
                         f"{h * abs(lam[q]):.3f}",
                         f"{2 * np.pi / (h * abs(lam[q].imag)):.1f}" if f else "-"])
    return rows


def cycle_integrator_at(s_points: list[float]) -> Any:
    """Tight (reltol 1e-10 / abstol 1e-7) interpreted cycle integrator with outputs at
    ``s_points``: the states at the chosen instants."""
    import casadi as ca

    from enginehealth.model.runtime import Runtime, cycle_ode

    s, x, p, k, ode = cycle_ode(Runtime().model())
    return ca.integrator("steps_at", "cvodes", {"t": s, "x": x, "p": ca.vertcat(p, k),
                                                "ode": ode},
                         0.0, np.asarray(s_points), {"reltol": 1e-10, "abstol": 1e-7,
                                                     "max_num_steps": 10_000_000})


def output_table(cfg: Config, case: Case) -> tuple[Table, str]:
    funcs, runners = {}, {}
    for n in cfg.outputs:
        funcs[n] = cycle_integrator(n, compile_it=cfg.compile_it)
        runners[f"{n}"] = Runner(funcs[n], case.x0, case.pk)
    walls, last = alternate(runners, cfg.reps)
    ref = median(walls[str(cfg.outputs[0])])
    table = Table(
        f"Output cost: {case.name}, one steady-state cycle, same tolerances and options, "
        f"median of {cfg.reps} alternating",
        ["outputs/cycle", "steps", "RHS evals", "wall", "vs 2400", "RHS time", "rest"])
    for n in cfg.outputs:
        st = last[str(n)][1]
        w = median(walls[str(n)])
        table.rows.append([f"{n}", f"{st['nsteps']:.0f}", f"{st['nfevals']:.0f}", fmt_s(w),
                           fmt_x(w / ref), fmt_s(st["t_rhs"]),
                           fmt_s(w - st["t_rhs"] - st["t_jac"])])
    low = median(walls[str(cfg.outputs[1])])
    n0, n1 = cfg.outputs[0], cfg.outputs[1]
    note = (f"output cost ({case.name}): {n0} outputs per cycle cost {fmt_s(ref - low)} more "
            f"than {n1} ({(ref - low) / ref:.0%} of the {n0}-output call, "
            f"{fmt_s((ref - low) / (n0 - n1))} per output sample)")
    return table, note


def _iso(case_name: str, cfg: Config, integrator: Any) -> dict[str, float]:
    """ISO RMS per component over the kept cycles of ``warmup + cycles`` chained calls."""
    from benchmarks.integrators import iso_rms_of_states
    from enginehealth.model.runtime import Runtime
    from enginehealth.model.scenarios import PRESETS
    from enginehealth.model.settings import SimulationSettings
    from enginehealth.model.simulate import evaluate, scenario_vector

    model = Runtime().model()
    sc = PRESETS[case_name]
    p = np.asarray(scenario_vector(model, sc), dtype=float).ravel()
    settings = SimulationSettings(cycles=cfg.cycles, warmup_cycles=cfg.warmup)
    n = settings.samples_per_cycle
    xf = np.empty((model.rhs.nnz_in(1), (cfg.warmup + cfg.cycles) * n))
    x = np.zeros(model.rhs.nnz_in(1))
    for k in range(cfg.warmup + cfg.cycles):
        block = evaluate(integrator, {"x0": x, "p": np.append(p, float(k))}, "xf")[0]
        xf[:, k * n:(k + 1) * n] = block
        x = block[:, -1]
    return iso_rms_of_states(model, settings, p, xf, sc.rpm)


def options_table(cfg: Config, case: Case, presets: tuple[str, ...]) -> tuple[Table, list[str]]:
    built: dict[str, Any] = {}
    failed: dict[str, str] = {}
    for label, extra in cfg.variants:
        say(f"steps: option variant {label}")
        try:
            f = cycle_integrator(2400, extra, compile_it=cfg.compile_it)
            Runner(f, case.x0, case.pk)()
            built[label] = f
        except Exception as exc:  # noqa: BLE001 - a variant CVODES refuses is a finding
            failed[label] = str(exc).strip().splitlines()[-1][:120]
    runners = {label: Runner(f, case.x0, case.pk) for label, f in built.items()}
    walls, last = alternate(runners, cfg.reps)
    default = cfg.variants[0][0]
    ref_wall = median(walls[default])
    say("steps: ISO RMS of every preset, default and reltol 1e-10 / abstol 1e-7 reference")
    ref_rms = {name: _iso(name, cfg, built[default]) for name in presets}
    tight = cycle_integrator(2400, {"reltol": TIGHT[0], "abstol": TIGHT[1]},
                             compile_it=cfg.compile_it)
    tight_rms = {name: _iso(name, cfg, tight) for name in presets}

    def worst(rms: dict[str, dict[str, float]], ref: dict[str, dict[str, float]]) -> float:
        return max(abs(rms[n][c] / ref[n][c] - 1.0) for n in ref for c in ref[n])
    table = Table(
        f"CVODES options on {case.name} (one steady-state cycle, compiled as the project "
        f"is: {cfg.compile_it}, median of {cfg.reps} alternating) and every preset's ISO "
        f"RMS ({cfg.warmup} + {cfg.cycles} cycles) against the default",
        ["variant", "steps", "RHS evals", "Newton it.", "Jacobians", "err-test fails",
         "wall", "default / variant", f"max ISO RMS change ({len(presets)} presets)",
         f"within {ACCEPTABLE:g}", "max ISO RMS error vs tight ref"])
    notes = []
    for label, _ in cfg.variants:
        if label in failed:
            table.rows.append([label, "-", "-", "-", "-", "-", "-", "-", "-",
                               f"failed: {failed[label]}", "-"])
            continue
        st = last[label][1]
        w = median(walls[label])
        say(f"steps: ISO RMS, {label}")
        try:
            rms = ref_rms if label == default else {
                name: _iso(name, cfg, built[label]) for name in presets}
            change, error = worst(rms, ref_rms), worst(rms, tight_rms)
        except Exception as exc:  # noqa: BLE001
            change = error = float("inf")
            notes.append(f"{label}: a preset failed ({str(exc).splitlines()[-1][:80]})")
        table.rows.append([label, f"{st['nsteps']:.0f}", f"{st['nfevals']:.0f}",
                           f"{st['nniters']:.0f}", f"{st['nlinsetups']:.0f}",
                           f"{st['netfails']:.0f}", fmt_s(w), fmt_x(ref_wall / w),
                           fmt_e(change), "yes" if change <= ACCEPTABLE else "NO",
                           fmt_e(error)])
    return table, notes


def _body(section: Section, cfg: Config) -> None:
    presets = cfg.presets or _all_presets()
    with private_compile_cache("bench_steps_"):
        default = cycle_integrator(2400, compile_it=cfg.compile_it)
        cases = {name: make_case(name, cfg, default) for name in presets}
        section.tables.append(counters_table(cfg, cases, default, section))
        profiles = {}
        for name, case in cases.items():
            say(f"steps: profile, {name}")
            profiles[name] = step_profile(case)
        section.tables.append(profile_table(profiles))
        section.tables.append(sector_table(cfg.worst, profiles[cfg.worst]))
        modes = Table(
            "Largest-|lambda| modes of d rhs / d x at the median-step and smallest-step "
            "instants (one row per complex pair; h|lambda| with the step CVODES took there)",
            ["preset", "instant", "lambda [1/s]", "f [Hz]", "damping", "dominant state",
             "h |lambda|", "steps per period"])
        for name in presets:
            modes.rows.extend(mode_rows(name, cases[name], profiles[name],
                                        top=4 if name != cfg.worst else 6))
        section.tables.append(modes)
        out_table, note = output_table(cfg, cases[cfg.worst])
        section.tables.append(out_table)
        section.notes.append(note)
        opt_table, notes = options_table(cfg, cases[cfg.worst], presets)
        section.tables.append(opt_table)
        section.notes.extend(notes)


def run(quick: bool = False) -> Section:
    """Run the study (``quick``: medium-rpm from rest, interpreted, one option variant)."""
    cfg = QUICK if quick else FULL
    return run_section(TITLE, lambda s: _body(s, cfg))


def main(argv: list[str] | None = None) -> None:
    """``python -m benchmarks.steps [--quick]``."""
    import sys

    section_main(__doc__, run, list(sys.argv[1:] if argv is None else argv))


if __name__ == "__main__":
    main()
