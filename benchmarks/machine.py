"""The machine a benchmark ran on, and the measuring helpers every section shares.

* :func:`machine_info` / :func:`machine_markdown`: CPU model (``/proc/cpuinfo``), cores,
  load, Python, the versions of casadi, numpy, scipy, scikit-fuzzy and pandas, and the C
  compiler the model is compiled with (or that it runs interpreted).
* :func:`alternate`: run several competing callables round-robin, ``reps`` times, so a
  burst of load from other users of the machine hits every side alike; the sections
  report medians and ratios of medians.
* :class:`Table` and :class:`Section`: a section's result, rendered as markdown.
* :func:`private_compile_cache`: a temporary compiled-model cache for a block, so that
  the benchmarks' own compiled functions never enter (or evict from) the user's cache.
"""

from __future__ import annotations

import contextlib
import gc
import importlib.metadata as md
import os
import platform
import shutil
import statistics
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

#: Libraries whose versions are stated with every run.
LIBRARIES: tuple[str, ...] = ("casadi", "numpy", "scipy", "scikit-fuzzy", "pandas", "click",
                              "matplotlib")


def cpu_model() -> str:
    """CPU model name from ``/proc/cpuinfo`` (``platform.processor()`` elsewhere)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def usable_cores() -> int:
    """Cores this process may run on (affinity mask), falling back to ``os.cpu_count``."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def machine_info() -> dict[str, str]:
    """Machine, interpreter and library versions as ``{label: value}``."""
    info = {
        "CPU": cpu_model(),
        "cores": f"{usable_cores()} usable ({os.cpu_count()} logical)",
        "OS": f"{platform.system()} {platform.release()}",
        "Python": f"{platform.python_implementation()} {platform.python_version()}",
    }
    try:
        load = os.getloadavg()
        info["load average at start"] = " / ".join(f"{x:.2f}" for x in load)
    except OSError:
        pass
    for lib in LIBRARIES:
        try:
            info[lib] = md.version(lib)
        except md.PackageNotFoundError:
            info[lib] = "not installed"
    info["C compiler (model JIT)"] = compiler_info()
    info["enginehealth commit"] = source_revision()
    return info


def compiler_info() -> str:
    """The compiler :mod:`enginehealth.model.compiled` uses and its flags, or why the model
    runs in CasADi's interpreter."""
    try:
        from enginehealth.model import compiled
    except ImportError:
        return "enginehealth.model.compiled not available (interpreter)"
    if not compiled.jit_enabled():
        return f"off ({compiled.ENV_JIT}=0): interpreter"
    path = compiled.find_compiler()
    if path is None:
        return "none found: interpreter"
    return f"{compiled._compiler_identity(path)} ({' '.join(compiled.COMPILER_FLAGS)})"


def source_revision() -> str:
    """``git`` commit of the checkout being measured, ``+ uncommitted changes`` when the
    package has local edits (other engineers work in the same tree)."""
    import subprocess

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    try:
        head = subprocess.run(["git", "-C", root, "rev-parse", "--short", "HEAD"],
                              capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", root, "status", "--porcelain", "--",
                                "enginehealth"], capture_output=True, text=True,
                               check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + (" + uncommitted changes in enginehealth/" if dirty else "")


def machine_markdown(info: dict[str, str] | None = None) -> str:
    """The machine as a two-column markdown table."""
    info = info or machine_info()
    return Table("Machine", ["item", "value"], [[k, v] for k, v in info.items()]).to_markdown()


# --------------------------------------------------------------------------------------
# measuring
# --------------------------------------------------------------------------------------
def timed(func: Callable[[], Any]) -> tuple[float, Any]:
    """``(wall seconds, result)`` of one call."""
    start = time.perf_counter()
    result = func()
    return time.perf_counter() - start, result


def alternate(funcs: dict[str, Callable[[], Any]], reps: int,
              ) -> tuple[dict[str, list[float]], dict[str, Any]]:
    """Run every callable once per repetition, round-robin, ``reps`` times.

    The order inside a repetition rotates too, so no side always runs first (right after
    a cache-cold start or a burst of load). Returns the wall times of each label and the
    result of its last call.
    """
    labels = list(funcs)
    times: dict[str, list[float]] = {k: [] for k in labels}
    last: dict[str, Any] = {}
    for rep in range(max(1, reps)):
        shift = rep % len(labels)
        for label in labels[shift:] + labels[:shift]:
            wall, last[label] = timed(funcs[label])
            times[label].append(wall)
    return times, last


def median(values: Sequence[float]) -> float:
    """Median (NaN for an empty sequence)."""
    return float(statistics.median(values)) if values else float("nan")


def fmt_s(seconds: float) -> str:
    """Seconds with a unit that keeps three significant digits."""
    if seconds != seconds:  # NaN
        return "-"
    if seconds >= 1.0:
        return f"{seconds:.3g} s"
    if seconds >= 1e-3:
        return f"{seconds * 1e3:.3g} ms"
    if seconds >= 1e-6:
        return f"{seconds * 1e6:.3g} us"
    return f"{seconds * 1e9:.3g} ns"


def fmt_x(ratio: float) -> str:
    """A ratio such as ``52.3x``."""
    if ratio != ratio:
        return "-"
    if ratio >= 1000.0:
        return f"{ratio:,.0f}x"
    return f"{ratio:.3g}x"


def fmt_e(value: float) -> str:
    """A small number in scientific notation."""
    if value != value:
        return "-"
    return f"{value:.2e}"


def verdict(ok: bool) -> str:
    """``met`` / ``MISSED``."""
    return "met" if ok else "MISSED"


def peak_rss_mb() -> float:
    """Peak resident set size of this process [MB] (``ru_maxrss``)."""
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


# --------------------------------------------------------------------------------------
# results
# --------------------------------------------------------------------------------------
@dataclass
class Table:
    """A titled markdown table."""

    title: str
    columns: list[str]
    rows: list[list[Any]] = field(default_factory=list)

    def to_markdown(self) -> str:
        """GitHub-flavoured markdown, with a ``###`` title."""
        cells = [[str(c) for c in row] for row in self.rows]
        widths = [max([len(h)] + [len(r[i]) for r in cells]) for i, h in enumerate(self.columns)]
        line = "| " + " | ".join(h.ljust(w) for h, w in zip(self.columns, widths, strict=True))
        lines = [f"### {self.title}", "", line + " |",
                 "|" + "|".join("-" * (w + 2) for w in widths) + "|"]
        for r in cells:
            lines.append("| " + " | ".join(c.ljust(w) for c, w in zip(r, widths, strict=True))
                         + " |")
        return "\n".join(lines)


@dataclass
class Section:
    """One benchmark section: tables, target verdicts and notes, or a skip reason."""

    title: str
    tables: list[Table] = field(default_factory=list)
    targets: list[tuple[str, str, str]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    skipped: str = ""
    seconds: float = 0.0

    def target(self, name: str, measured: str, ok: bool | None) -> None:
        """Record a target: its name, the measured value and met / MISSED / skipped."""
        self.targets.append((name, measured, "skipped" if ok is None else verdict(ok)))

    def to_markdown(self) -> str:
        """The section as markdown (``##`` title, tables, targets, notes)."""
        parts = [f"## {self.title}"]
        if self.skipped:
            parts.append(f"**SKIPPED**: {self.skipped}")
        for table in self.tables:
            parts.append(table.to_markdown())
        if self.targets:
            parts.append(Table("Targets", ["target", "measured", "verdict"],
                               [list(t) for t in self.targets]).to_markdown())
        if self.notes:
            parts.append("\n".join(f"* {n}" for n in self.notes))
        parts.append(f"_section took {self.seconds:.1f} s_")
        return "\n\n".join(parts)


def run_section(title: str, body: Callable[[Section], None]) -> Section:
    """Run ``body(section)``, timing it; an exception becomes a skip with its message
    (a benchmark reports what it could not measure rather than dying half way)."""
    section = Section(title)
    start = time.perf_counter()
    try:
        body(section)
    except SkipSectionError as exc:
        section.skipped = str(exc)
    except Exception as exc:  # noqa: BLE001 - reported, not hidden
        section.skipped = f"failed with {type(exc).__name__}: {exc}"
        if os.environ.get("BENCHMARKS_DEBUG"):
            raise
    section.seconds = time.perf_counter() - start
    return section


@contextlib.contextmanager
def private_compile_cache(prefix: str = "bench_cache_") -> Iterator[str]:
    """Run the block with ``ENGINEHEALTH_CACHE_DIR`` pointing at a fresh temporary
    directory (removed afterwards, the previous value restored).

    The benchmarks compile functions of their own (other grids, tolerances, methods);
    kept in the user's cache they would count against its size limit and could evict the
    entries other users of the checkout rely on. The working directory is a temporary
    one too, so that no compiler output can land in the checkout.
    """
    from enginehealth.model.compiled import ENV_CACHE_DIR

    old_env = os.environ.get(ENV_CACHE_DIR)
    old_cwd = os.getcwd()
    path = tempfile.mkdtemp(prefix=prefix)
    work = tempfile.mkdtemp(prefix=prefix + "cwd_")
    os.environ[ENV_CACHE_DIR] = path
    os.chdir(work)
    try:
        yield path
    finally:
        os.chdir(old_cwd)
        gc.collect()  # compiled Functions delete their generated C on destruction
        if old_env is None:
            os.environ.pop(ENV_CACHE_DIR, None)
        else:
            os.environ[ENV_CACHE_DIR] = old_env
        shutil.rmtree(path, ignore_errors=True)
        shutil.rmtree(work, ignore_errors=True)


class SkipSectionError(Exception):
    """Raised by a section (or part of one) that cannot run yet; the message says why."""


def say(message: str) -> None:
    """Progress on stderr (the tables go to stdout)."""
    print(f"[benchmarks] {message}", file=sys.stderr, flush=True)


def section_main(doc: str, run: Callable[[bool], Section],
                 argv: Sequence[str] | None = None) -> None:
    """Command line of one section module: ``python -m benchmarks.<section> [--quick]``."""
    import argparse

    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    print(run(ap.parse_args(argv).quick).to_markdown())
