"""Section 3: the whole command against bare imports, and each preset's real-time factor.

* ``enginehealth report --all --out TMPDIR`` as a subprocess (the console script's
  entry point ``enginehealth.cli:main`` run by this interpreter) against a bare
  ``python -c "import casadi, numpy, pandas, skfuzzy, click, tabulate"``, alternating.
  When the command is slower than the target, one extra run under cProfile splits it
  into its phases (children of the ``report`` command and of ``write_report``).
  ``--quick`` times ``enginehealth --help`` instead (start-up only) and says so.
* Real-time factor, single process: ``simulate(preset)`` with the default
  ``SimulationSettings``; ``info['simulated_s'] / info['wall_s']`` (the CVODES call) and
  simulated seconds per wall second of the whole ``simulate()`` call (outputs too). Two
  proposed option sets run alongside on the project's cycle-time integrator rebuilt with
  extra options (:func:`benchmarks.integrators.cycle_integrator`): JIT -O2, and Adams +
  JIT -O2.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from benchmarks.machine import (
    Section,
    SkipSectionError,
    Table,
    alternate,
    fmt_s,
    fmt_x,
    median,
    run_section,
    say,
    section_main,
    timed,
)

TITLE = "3. End to end: enginehealth report --all, and real-time factor"
RATIO_TARGET = 2.5
RTF_TARGET = 5.0
IMPORT_ONLY = "import casadi, numpy, pandas, skfuzzy, click, tabulate"
CLI = "from enginehealth.cli import main; main()"

#: Run the report under cProfile and print the profile's rows as JSON (last line).
PROFILE_DRIVER = r"""
import cProfile, json, pstats, sys, time
t0 = time.perf_counter()
prof = cProfile.Profile()
prof.enable()
try:
    from enginehealth.cli import main
    main(sys.argv[1:])
except SystemExit:
    pass
prof.disable()
wall = time.perf_counter() - t0
st = pstats.Stats(prof)
rows = []
for (fn, line, name), (cc, nc, tt, ct, callers) in st.stats.items():
    rows.append([fn, line, name, tt, ct,
                 [[c[0], c[1], c[2], v[3]] for c, v in callers.items()]])
print(json.dumps({"wall": wall, "rows": rows}))
"""


@dataclass(frozen=True)
class Config:
    """Sizes of one run."""

    reps: int
    full_command: bool     # False: time `enginehealth --help` instead of report --all
    presets: tuple[str, ...]
    settings: dict[str, int]    # SimulationSettings overrides for the RTF runs
    proposed: bool              # also time the proposed CVODES options
    profile: bool


FULL = Config(reps=3, full_command=True,
              presets=("high-rpm", "medium-rpm", "low-rpm", "piston-fault", "crankshaft-fault"),
              settings={}, proposed=True, profile=True)
QUICK = Config(reps=1, full_command=False, presets=("medium-rpm",),
               settings={"cycles": 1, "warmup_cycles": 0}, proposed=False, profile=False)


def _run(cmd: list[str], cwd: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, env=env, check=False)


def _tail(text: str, n: int = 3) -> str:
    lines = [ln for ln in text.strip().splitlines() if ln.strip()]
    return " / ".join(lines[-n:]) if lines else "(no output)"


def _cli_available(cwd: str) -> str:
    """Empty when ``enginehealth report --all`` can be run, else the reason."""
    if importlib.util.find_spec("enginehealth.cli") is None:
        return "enginehealth.cli has not landed yet"
    r = _run([sys.executable, "-c", CLI, "report", "--help"], cwd)
    if r.returncode != 0 or "--all" not in r.stdout:
        return f"`enginehealth report --help` does not offer --all yet ({_tail(r.stderr)})"
    return ""


def _command_part(section: Section, cfg: Config) -> None:
    work = tempfile.mkdtemp(prefix="bench_e2e_")
    try:
        reason = _cli_available(work)
        if reason:
            section.notes.append(f"SKIPPED the command comparison: {reason}")
            section.target(f"report --all <= {RATIO_TARGET:g}x import-only", "-", None)
            return
        counter = [0]
        if cfg.full_command:
            label = "enginehealth report --all --out TMPDIR"

            def args() -> list[str]:
                counter[0] += 1
                return ["report", "--all", "--out", os.path.join(work, f"out{counter[0]}")]
        else:
            label = "enginehealth --help (quick: start-up only)"

            def args() -> list[str]:
                return ["--help"]

        failures: list[str] = []

        def command() -> None:
            r = _run([sys.executable, "-c", CLI, *args()], work)
            if r.returncode != 0:
                failures.append(f"exit {r.returncode}: {_tail(r.stderr)}")

        def import_only() -> None:
            _run([sys.executable, "-c", IMPORT_ONLY], work)

        say(f"end_to_end: {label} vs import-only, {cfg.reps} reps")
        times, _ = alternate({"import-only": import_only, label: command}, cfg.reps)
        if failures:
            section.notes.append(f"SKIPPED the command comparison: `{label}` failed "
                                 f"({failures[-1]})")
            section.target(f"report --all <= {RATIO_TARGET:g}x import-only", "-", None)
            return
        t_imp, t_cmd = median(times["import-only"]), median(times[label])
        section.tables.append(Table(
            f"Command vs bare imports (subprocess wall, median of {cfg.reps})",
            ["command", "wall", "vs import-only"],
            [[f'`python -c "{IMPORT_ONLY}"`', fmt_s(t_imp), "1x"],
             [f"`{label}`", fmt_s(t_cmd), fmt_x(t_cmd / t_imp)]]))
        ok = t_cmd / t_imp <= RATIO_TARGET
        if cfg.full_command:
            section.target(f"report --all <= {RATIO_TARGET:g}x import-only",
                           fmt_x(t_cmd / t_imp), ok)
            if cfg.profile and not ok:
                _profile_command(section, work)
        else:
            section.target(f"report --all <= {RATIO_TARGET:g}x import-only "
                           "(quick: --help only)", fmt_x(t_cmd / t_imp), None)
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _profile_command(section: Section, work: str) -> None:
    """One cProfiled ``report --all``: the phases of the command."""
    say("end_to_end: profiling report --all")
    r = _run([sys.executable, "-c", PROFILE_DRIVER, "report", "--all", "--out",
              os.path.join(work, "profiled")], work)
    try:
        data = json.loads(r.stdout.strip().splitlines()[-1])
    except (ValueError, IndexError):
        section.notes.append(f"profile of report --all failed: {_tail(r.stderr)}")
        return
    wall = data["wall"]
    rows = data["rows"]

    def children(fn_suffix: str, name: str) -> list[tuple[str, float]]:
        out = []
        for fn, line, func, _tt, _ct, callers in rows:
            for cfn, _cline, cname, ct in callers:
                if cfn.endswith(fn_suffix) and cname == name:
                    where = fn.rsplit("/", 1)[-1] if fn.startswith("/") else fn
                    out.append((f"{func} ({where}:{line})", ct))
        return sorted(out, key=lambda kv: kv[1], reverse=True)

    table = Table(f"Profile of one `report --all` (cProfile, {fmt_s(wall)} in-process "
                  "wall; simulations run in 2 forked workers, so simulate_many is the "
                  "parent's wait)", ["phase", "called from", "cumulative", "share"])
    for parent_file, parent in (("enginehealth/cli.py", "report"),
                                ("reports/writer.py", "write_report"),
                                ("reports/assessment.py", "assess_results")):
        for func, ct in children(parent_file, parent)[:6]:
            if ct >= 0.02 * wall:
                table.rows.append([func, parent, fmt_s(ct), f"{ct / wall:.0%}"])
    # cProfile counts a recursive function's outermost calls only: all imports
    imports = max((ct for _fn, _l, func, _tt, ct, _c in rows if func == "_find_and_load"),
                  default=0.0)
    table.rows.append(["(all imports, `_find_and_load`)", "anywhere", fmt_s(imports),
                       f"{imports / wall:.0%}"])
    section.tables.append(table)


def _rtf_part(section: Section, cfg: Config) -> None:
    from benchmarks.integrators import jit_workdir

    with jit_workdir() as jit_dir:
        _rtf_measure(section, cfg, jit_dir)


def _rtf_measure(section: Section, cfg: Config, jit_dir: str) -> None:
    from benchmarks.integrators import cycle_integrator, jit_options
    from enginehealth.model.engine import engine_model
    from enginehealth.model.parameters import ParameterSet
    from enginehealth.model.scenarios import PRESETS
    from enginehealth.model.simulate import SimulationSettings, simulate

    model = engine_model()
    settings = SimulationSettings(**cfg.settings)
    simulate(PRESETS[cfg.presets[0]], settings=settings)  # build the shared integrator
    proposed: dict[str, Any] = {}
    build: dict[str, float] = {}
    if cfg.proposed and shutil.which("gcc"):
        for label, opts in (("jit -O2", jit_options(jit_dir)),
                            ("Adams + jit -O2", {**jit_options(jit_dir),
                                                 "linear_multistep_method": "adams"})):
            build[label], proposed[label] = timed(
                lambda o=opts: cycle_integrator(settings, o))
    table = Table(
        f"Real-time factor per preset, single process (cycles={settings.cycles}, "
        f"warmup_cycles={settings.warmup_cycles}, {settings.samples_per_cycle} samples/cycle, "
        f"median of {cfg.reps})",
        ["preset", "simulated", "side", "CVODES wall", "RTF (CVODES call)",
         "whole simulate()", "RTF (whole call)", "steps"])
    rtfs: list[float] = []
    best: dict[str, list[float]] = {}
    for name in cfg.presets:
        say(f"end_to_end: real-time factor {name}")
        sc = PRESETS[name]
        p = model.parameter_vector(sc.parameters(ParameterSet.default()), **sc.operating())
        info: list[dict[str, Any]] = []

        def project(sc: Any = sc, info: list[dict[str, Any]] = info) -> None:
            info.append(simulate(sc, settings=settings).info)

        funcs: dict[str, Callable[[], Any]] = {"project simulate()": project}
        for label, integ in proposed.items():
            funcs[label] = (lambda f=integ, pv=p: (
                np.asarray(f(x0=np.zeros(f.size1_in("x0")), p=pv)["xf"]), f.stats()))
        times, last = alternate(funcs, cfg.reps)
        wall = median([i["wall_s"] for i in info])
        sim_s = info[0]["simulated_s"]
        whole = median(times["project simulate()"])
        rtfs.append(sim_s / wall)
        table.rows.append([name, f"{sim_s:.3f} s", "project simulate()", fmt_s(wall),
                           f"{sim_s / wall:.2f}", fmt_s(whole), f"{sim_s / whole:.2f}",
                           info[-1]["steps"]])
        for label in proposed:
            t = median(times[label])
            best.setdefault(label, []).append(sim_s / t)
            table.rows.append([name, f"{sim_s:.3f} s",
                               f"cycle integrator + {label} (build {fmt_s(build[label])})",
                               fmt_s(t), f"{sim_s / t:.2f}", "-", "-",
                               int(last[label][1]["nsteps"])])
    section.tables.append(table)
    section.target(f"real-time factor >= {RTF_TARGET:g} (worst preset, CVODES call)",
                   f"{min(rtfs):.2f}", min(rtfs) >= RTF_TARGET)
    for label, values in best.items():
        section.target(f"same, proposed {label}", f"{min(values):.2f}",
                       min(values) >= RTF_TARGET)
    section.notes.append(
        "RTF (CVODES call) = `info['simulated_s'] / info['wall_s']`, warm-up cycles "
        "included in both; RTF (whole call) also pays the output evaluation "
        "(`model.outputs.map`) and conversions inside `simulate()`.")


def _body(section: Section, cfg: Config) -> None:
    parts_failed = []
    for part in (_command_part, _rtf_part):
        try:
            part(section, cfg)
        except SkipSectionError as exc:
            parts_failed.append(str(exc))
    if parts_failed:
        section.notes += [f"SKIPPED: {m}" for m in parts_failed]


def run(quick: bool = False) -> Section:
    """Run the section (``quick``: ``--help`` only, one preset at 1 cycle, 1 repetition)."""
    cfg = QUICK if quick else FULL
    return run_section(TITLE, lambda s: _body(s, cfg))


def main(argv: list[str] | None = None) -> None:
    """``python -m benchmarks.end_to_end [--quick]``."""
    section_main(__doc__, run, argv)


if __name__ == "__main__":
    main()
