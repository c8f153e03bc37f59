"""Section 3: the whole command against bare imports, the first run, and each preset's
real-time factor -- the project as it runs by default (model compiled, cache warm).

* ``enginehealth report --all --out TMPDIR`` as a subprocess (the console script's
  entry point ``enginehealth.cli:main`` run by this interpreter) against a bare
  ``python -c "import enginehealth.cli, matplotlib, casadi, skfuzzy, pandas"`` (what any
  user of these libraries pays; target :data:`RATIO_TARGET`), alternating,
  with a **warm** compile cache (``ENGINEHEALTH_CACHE_DIR`` = a private directory filled
  by one untimed ``report --all`` first) and with a **cold** one (a fresh empty
  directory per run: the first run on a machine, which compiles). When the warm command
  is slower than the target, one extra run under cProfile splits it into its phases
  (children of the ``report`` command and of ``write_report``). ``--quick`` times
  ``enginehealth --help`` instead (start-up only, no cold row) and says so.
* First run: a fresh process that imports the project and calls ``simulate()`` twice,
  with the warm and with a cold cache; the difference between its first and second call
  is the build (load from the cache, or compile).
* Real-time factor, single process: the project's ``simulate(preset)`` with the default
  ``SimulationSettings`` (compiled integrator and outputs, built by one untimed call
  first); ``info['simulated_s'] / info['wall_s']`` (the CVODES call) and simulated
  seconds per wall second of the whole ``simulate()`` call.

The benchmark's caches are private temporary directories
(:func:`benchmarks.machine.private_compile_cache`); the user's cache is not touched.
"""

from __future__ import annotations

import contextlib
import gc
import importlib.util
import json
import os
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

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
)

TITLE = "3. End to end: enginehealth report --all, and real-time factor"
#: Issue 14: ``report --all`` (five presets, figures included) within 6x the bare imports.
RATIO_TARGET = 6.0
RTF_TARGET = 5.0
IMPORT_ONLY = "import enginehealth.cli, matplotlib, casadi, skfuzzy, pandas"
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
    settings: dict[str, int]    # SimulationSettings overrides for the RTF and first-run parts
    profile: bool
    first_run_preset: str = "medium-rpm"


FULL = Config(reps=3, full_command=True,
              presets=("high-rpm", "medium-rpm", "low-rpm", "piston-fault", "crankshaft-fault"),
              settings={}, profile=True)
QUICK = Config(reps=1, full_command=False, presets=("medium-rpm",),
               settings={"cycles": 1, "warmup_cycles": 0}, profile=False)

#: One process's first and second simulate(): imports, the first call (which builds or
#: loads the compiled integrator and output map), a second call (built), as JSON.
FIRST_RUN_DRIVER = r"""
import json, sys, time
t0 = time.perf_counter()
from enginehealth.model.scenarios import PRESETS
from enginehealth.model.simulate import simulate
from enginehealth.model.settings import SimulationSettings
t1 = time.perf_counter()
settings = SimulationSettings(**json.loads(sys.argv[2]))
simulate(PRESETS[sys.argv[1]], settings=settings)
t2 = time.perf_counter()
simulate(PRESETS[sys.argv[1]], settings=settings)
t3 = time.perf_counter()
print(json.dumps({"imports": t1 - t0, "first": t2 - t1, "second": t3 - t2}))
"""


def _run(cmd: list[str], cwd: str, cache: str | None = None
         ) -> subprocess.CompletedProcess[str]:
    """Run ``cmd``; ``cache``: the compiled-model cache directory it uses."""
    from enginehealth.model.compiled import ENV_CACHE_DIR

    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    if cache is not None:
        env[ENV_CACHE_DIR] = cache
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


def _command_part(section: Section, cfg: Config, work: str, warm_cache: str) -> None:
    reason = _cli_available(work)
    if reason:
        section.notes.append(f"SKIPPED the command comparison: {reason}")
        section.target(f"report --all <= {RATIO_TARGET:g}x import-only", "-", None)
        return
    counter = [0]

    def out_dir() -> str:
        counter[0] += 1
        return os.path.join(work, f"out{counter[0]}")

    if cfg.full_command:
        warm_label = "enginehealth report --all --out TMPDIR (warm compile cache)"
        cold_label = "enginehealth report --all --out TMPDIR (cold compile cache)"

        def args() -> list[str]:
            return ["report", "--all", "--out", out_dir()]
    else:
        warm_label = "enginehealth --help (quick: start-up only)"
        cold_label = ""

        def args() -> list[str]:
            return ["--help"]

    failures: list[str] = []

    def command(cache: str) -> None:
        r = _run([sys.executable, "-c", CLI, *args()], work, cache)
        if r.returncode != 0:
            failures.append(f"exit {r.returncode}: {_tail(r.stderr)}")

    def cold() -> None:
        cache = tempfile.mkdtemp(prefix="cold_cache_", dir=work)
        try:
            command(cache)
        finally:
            shutil.rmtree(cache, ignore_errors=True)

    funcs: dict[str, Callable[[], Any]] = {
        "import-only": lambda: _run([sys.executable, "-c", IMPORT_ONLY], work),
        warm_label: lambda: command(warm_cache)}
    if cold_label:
        funcs[cold_label] = cold
        say("end_to_end: one untimed report --all to fill the warm compile cache")
        command(warm_cache)
    say(f"end_to_end: {', '.join(funcs)}; {cfg.reps} reps")
    times, _ = alternate(funcs, cfg.reps)
    if failures:
        section.notes.append(f"SKIPPED the command comparison: the command failed "
                             f"({failures[-1]})")
        section.target(f"report --all <= {RATIO_TARGET:g}x import-only", "-", None)
        return
    t_imp = median(times["import-only"])
    table = Table(
        f"Command vs bare imports (subprocess wall, median of {cfg.reps}, alternating)",
        ["command", "wall", "vs import-only"],
        [[f'`python -c "{IMPORT_ONLY}"`', fmt_s(t_imp), "1x"]])
    for label in list(funcs)[1:]:
        t = median(times[label])
        table.rows.append([f"`{label}`", fmt_s(t), fmt_x(t / t_imp)])
    section.tables.append(table)
    t_warm = median(times[warm_label])
    ok = t_warm / t_imp <= RATIO_TARGET
    if cfg.full_command:
        t_cold = median(times[cold_label])
        section.target(f"report --all <= {RATIO_TARGET:g}x import-only (warm compile cache)",
                       fmt_x(t_warm / t_imp), ok)
        section.target("same, cold compile cache (a user's very first run)",
                       fmt_x(t_cold / t_imp), t_cold / t_imp <= RATIO_TARGET)
        section.notes.append(
            "warm compile cache: `ENGINEHEALTH_CACHE_DIR` = a private directory filled by "
            "one untimed `report --all` before the timed runs (what every run after a "
            "user's first one sees); cold: a fresh empty directory for each run, so the "
            f"integrator and the output function are compiled (cold - warm = "
            f"{fmt_s(t_cold - t_warm)}). The user's own cache is not touched.")
        if cfg.profile and not ok:
            _profile_command(section, work, warm_cache)
    else:
        section.target(f"report --all <= {RATIO_TARGET:g}x import-only "
                       "(quick: --help only)", fmt_x(t_warm / t_imp), None)


def _profile_command(section: Section, work: str, cache: str) -> None:
    """One cProfiled ``report --all`` (warm compile cache): the phases of the command."""
    say("end_to_end: profiling report --all")
    r = _run([sys.executable, "-c", PROFILE_DRIVER, "report", "--all", "--out",
              os.path.join(work, "profiled")], work, cache)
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

    table = Table(f"Profile of one `report --all` (cProfile, warm compile cache, "
                  f"{fmt_s(wall)} in-process wall; simulations run in 2 forked workers, so "
                  "simulate_many is the parent's wait)",
                  ["phase", "called from", "cumulative", "share"])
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


def _first_run_part(section: Section, cfg: Config, work: str, warm_cache: str) -> None:
    """A fresh process's first ``simulate()`` with a warm and with a cold compile cache."""
    settings = json.dumps(cfg.settings)
    cmd = [sys.executable, "-c", FIRST_RUN_DRIVER, cfg.first_run_preset, settings]
    failures: list[str] = []
    results: dict[str, list[dict[str, float]]] = {"warm": [], "cold": []}

    def once(kind: str, cache: str) -> None:
        r = _run(cmd, work, cache)
        try:
            results[kind].append(json.loads(r.stdout.strip().splitlines()[-1]))
        except (ValueError, IndexError):
            failures.append(f"exit {r.returncode}: {_tail(r.stderr)}")

    def cold() -> None:
        cache = tempfile.mkdtemp(prefix="cold_cache_", dir=work)
        try:
            once("cold", cache)
        finally:
            shutil.rmtree(cache, ignore_errors=True)

    say("end_to_end: first simulate() in a fresh process, warm vs cold compile cache")
    _run(cmd, work, warm_cache)  # untimed: fills the warm cache for these settings
    times, _ = alternate({"warm": lambda: once("warm", warm_cache), "cold": cold}, cfg.reps)
    if failures:
        section.notes.append(f"SKIPPED the first-run table: {failures[-1]}")
        return
    table = Table(
        f"First run: one fresh process, `simulate({cfg.first_run_preset!r})` twice "
        f"({_settings_text(cfg)}; median of {cfg.reps}, alternating)",
        ["compile cache", "process wall", "imports", "1st simulate() (build + run)",
         "2nd simulate() (run)", "1st - 2nd (compile or load)"])
    for kind, text in (("warm", "warm (entries loaded)"),
                       ("cold", "cold (empty: compiles)")):
        got = results[kind]
        first, second = (median([g[k] for g in got]) for k in ("first", "second"))
        table.rows.append([text, fmt_s(median(times[kind])),
                           fmt_s(median([g["imports"] for g in got])), fmt_s(first),
                           fmt_s(second), fmt_s(first - second)])
    section.tables.append(table)


def _settings_text(cfg: Config) -> str:
    from enginehealth.model.settings import SimulationSettings

    st = SimulationSettings(**cfg.settings)
    method = getattr(st, "method", None)
    return (f"cycles={st.cycles}, warmup_cycles={st.warmup_cycles}, "
            f"{st.samples_per_cycle} samples/cycle" + (f", {method}" if method else ""))


def _rtf_part(section: Section, cfg: Config) -> None:
    """Each preset's real-time factor with the project's ``simulate()`` as it is."""
    from enginehealth.model.scenarios import PRESETS
    from enginehealth.model.settings import SimulationSettings
    from enginehealth.model.simulate import simulate

    settings = SimulationSettings(**cfg.settings)
    say("end_to_end: real-time factor (untimed first call builds the integrator)")
    simulate(PRESETS[cfg.presets[0]], settings=settings)  # compile/load, outside the timing
    table = Table(
        f"Real-time factor per preset, single process, `simulate()` as the project runs it "
        f"(compiled, {_settings_text(cfg)}; median of {cfg.reps})",
        ["preset", "simulated", "CVODES call (`info['wall_s']`)", "RTF (CVODES call)",
         "whole simulate()", "RTF (whole call)", "CVODES share", "steps"])
    rtf_cvodes: list[float] = []
    rtf_whole: list[float] = []
    for name in cfg.presets:
        say(f"end_to_end: real-time factor {name}")
        info: list[dict[str, Any]] = []

        def project(sc: Any = PRESETS[name], info: list[dict[str, Any]] = info) -> None:
            info.append(simulate(sc, settings=settings).info)

        times, _ = alternate({"simulate": project}, cfg.reps)
        wall = median([i["wall_s"] for i in info])
        whole = median(times["simulate"])
        sim_s = info[0]["simulated_s"]
        rtf_cvodes.append(sim_s / wall)
        rtf_whole.append(sim_s / whole)
        table.rows.append([name, f"{sim_s:.3f} s", fmt_s(wall), f"{sim_s / wall:.2f}",
                           fmt_s(whole), f"{sim_s / whole:.2f}", f"{wall / whole:.0%}",
                           info[-1]["steps"]])
    section.tables.append(table)
    section.target(f"real-time factor >= {RTF_TARGET:g} (worst preset, CVODES call)",
                   f"{min(rtf_cvodes):.2f}", min(rtf_cvodes) >= RTF_TARGET)
    section.target(f"real-time factor >= {RTF_TARGET:g} (worst preset, whole simulate())",
                   f"{min(rtf_whole):.2f}", min(rtf_whole) >= RTF_TARGET)
    section.notes.append(
        "RTF (CVODES call) = `info['simulated_s'] / info['wall_s']`, warm-up cycles "
        "included in both; RTF (whole call) = simulated seconds per wall second of the "
        "whole `simulate()` call, which also evaluates the outputs and the sensor "
        "acceleration. The integrator and the output map are built (loaded from the "
        "section's private compile cache, compiled the first time) by one untimed call "
        "before the timing, as in any process after its first simulation.")


@contextlib.contextmanager
def _simulate_caches_restored() -> Iterator[None]:
    """``simulate()`` keeps the integrators and output maps it builds in module-level
    dicts. Those built inside the section come from its private compile cache, which is
    removed afterwards: drop them again on the way out (while the directory still exists,
    so CasADi can clean up after them), leaving the process as it was."""
    from enginehealth.model import simulate as sim

    saved = {name: dict(cache) for name in ("_INTEGRATORS", "_OUTPUT_MAPS")
             if isinstance(cache := getattr(sim, name, None), dict)}
    try:
        yield
    finally:
        for name, before in saved.items():
            cache = getattr(sim, name)
            cache.clear()
            cache.update(before)
        gc.collect()


def _body(section: Section, cfg: Config) -> None:
    from benchmarks.machine import private_compile_cache

    work = tempfile.mkdtemp(prefix="bench_e2e_")
    parts_failed = []
    try:
        with private_compile_cache("bench_e2e_cache_") as warm_cache:
            for part in (_command_part, _first_run_part):
                try:
                    part(section, cfg, work, warm_cache)
                except SkipSectionError as exc:
                    parts_failed.append(str(exc))
            try:
                with _simulate_caches_restored():
                    _rtf_part(section, cfg)
            except SkipSectionError as exc:
                parts_failed.append(str(exc))
    finally:
        shutil.rmtree(work, ignore_errors=True)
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
