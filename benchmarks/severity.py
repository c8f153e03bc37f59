"""Fault severity, the thorough version of ``tests/test_severity.py``:
``python -m benchmarks.severity [--quick]``.

For every fault factor of the model (:func:`enginehealth.calibration.severity.severity_fields`)
at three speeds, records simulated at severities that are not library grid points (20,
50 and 80 % of the way between grid points, on the default 6-point grid) are sized
against a healthy record at the same speed; reported: how often the interval contains
the truth, the largest relative error of the point estimate, the median interval width,
and the cost of a library and of a fit. A second table sizes the same truths with
seeded white sensor noise (5 % of the healthy ISO-band RMS) added to record and
baseline, as a measured record has.

Targets (issue 12): the interval contains the truth and the point is within 25 % of it,
in every case.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from statistics import median

import numpy as np

from benchmarks.machine import Section, Table, run_section, section_main

TITLE = "Fault severity: off-grid truths bracketed, point within 25 %"


@dataclass(frozen=True)
class Config:
    speeds: tuple[float, ...]
    fractions: tuple[float, ...]
    grid_points: int
    noise: float


FULL = Config(speeds=(1000.0, 1600.0, 2200.0), fractions=(0.2, 0.5, 0.8), grid_points=6,
              noise=0.05)
QUICK = Config(speeds=(1600.0,), fractions=(0.5,), grid_points=4, noise=0.05)


def _noisy(record: object, level: float, seed: int) -> object:
    from enginehealth.signals.metrics import velocity_rms

    rng = np.random.default_rng(seed)
    vel = {}
    for c, v in record.velocity_mm_s.items():  # type: ignore[attr-defined]
        sd = level * velocity_rms(v, record.fs_hz, record.rpm)  # type: ignore[attr-defined]
        vel[c] = v + rng.normal(0.0, sd, v.size)
    return replace(record, velocity_mm_s=vel)  # type: ignore[type-var]


def _body(section: Section, cfg: Config) -> None:
    from enginehealth.calibration import severity as sv
    from enginehealth.model.runtime import Runtime
    from enginehealth.model.scenarios import Scenario
    from enginehealth.model.simulate import simulate

    rt = Runtime()
    tables = {False: Table("Clean records", ["field", "rpm", "cases", "bracketed",
                                             "max point error", "median width",
                                             "library [s]", "fit [ms]"]),
              True: Table(f"Records with {cfg.noise:.0%} white sensor noise (seeded)",
                          ["field", "rpm", "cases", "bracketed", "max point error",
                           "median width", "library [s]", "fit [ms]"])}
    all_ok = True
    worst = 0.0
    total = bracketed = 0
    for rpm in cfg.speeds:
        grids = {f: sv.default_grid(f, cfg.grid_points) for f in sv.severity_fields()}
        libs = sv.Libraries(runtime=rt, grids=grids)
        healthy = simulate(Scenario("healthy", "", rpm=rpm), runtime=rt).record
        for name in sv.severity_fields():
            comp = next(c for c in ("piston", "crankshaft") if name in sv.component_fields(c))
            t0 = time.perf_counter()
            libs.get(name, rpm)
            lib_s = time.perf_counter() - t0
            g = grids[name]
            truths = [g[k] + f * (g[k + 1] - g[k]) for k in range(len(g) - 1)
                      for f in cfg.fractions]
            recs = [simulate(Scenario("r", "", rpm=rpm, **{name: v}), runtime=rt).record
                    for v in truths]
            for noisy in (False, True):
                errs, widths, fits, inside = [], [], [], 0
                for i, (truth, rec) in enumerate(zip(truths, recs, strict=True)):
                    r = _noisy(rec, cfg.noise, 1000 + i) if noisy else rec
                    b = _noisy(healthy, cfg.noise, 2000 + i) if noisy else healthy
                    t1 = time.perf_counter()
                    s = sv.estimate(r, b, comp, libs, fields_=[name])
                    fits.append(time.perf_counter() - t1)
                    assert s is not None
                    ok = s.low <= truth <= s.high
                    inside += ok
                    errs.append(abs(s.factor - truth) / truth)
                    widths.append(s.high - s.low)
                err = max(errs)
                all_ok &= inside == len(truths) and err <= 0.25
                worst = max(worst, err)
                total += len(truths)
                bracketed += inside
                tables[noisy].rows.append([name, f"{rpm:g}", len(truths),
                                           f"{inside}/{len(truths)}", f"{err:.1%}",
                                           f"{median(widths):.3g}", f"{lib_s:.2f}",
                                           f"{1000 * median(fits):.0f}"])
    section.tables += [tables[False], tables[True]]
    section.target("interval contains the truth, every case", f"{bracketed}/{total}",
                   bracketed == total)
    section.target("point estimate within 25 % of the truth, every case",
                   f"largest error {worst:.1%}", worst <= 0.25)
    section.notes.append(
        f"default library: {cfg.grid_points} grid points from healthy to the range end, "
        f"{sv.LIBRARY_CYCLES} kept cycles each; records 8 cycles; truths at "
        f"{', '.join(f'{f:.0%}' for f in cfg.fractions)} between grid points; "
        f"all targets {'met' if all_ok else 'not all met'}")


def run(quick: bool = False) -> Section:
    """Run the section (``quick``: one speed, one truth per grid interval, 4 points)."""
    cfg = QUICK if quick else FULL
    return run_section(TITLE, lambda s: _body(s, cfg))


def main(argv: list[str] | None = None) -> None:
    """``python -m benchmarks.severity [--quick]``."""
    section_main(__doc__, run, argv)


if __name__ == "__main__":
    main()
