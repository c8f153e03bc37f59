"""Convergence of the contact smoothing and of the integrator tolerances.

``python -m benchmarks.contacts smoothing`` runs every preset with the contact smoothing
(``backlash_smoothing`` for skirt, bearing and backlash, ``contact_smoothing_m`` for the
valve-train contacts) at the default and halved once and twice, and prints per preset
and component the ISO-band velocity RMS [mm/s], the relative change per halving and the
CVODES step count. ``python -m benchmarks.contacts tolerance`` compares the default
tolerances with reltol 1e-11 / abstol 1e-8 (docs/integration.md).
"""

from __future__ import annotations

import sys
import time

from enginehealth import COMPONENTS
from enginehealth.model.parameters import ParameterSet
from enginehealth.model.runtime import Runtime
from enginehealth.model.scenarios import PRESETS
from enginehealth.model.settings import SimulationSettings
from enginehealth.model.simulate import simulate
from enginehealth.signals.metrics import velocity_rms


def rms_table(params: ParameterSet, settings: SimulationSettings, rt: Runtime
              ) -> dict[str, tuple[dict[str, float], int]]:
    """Per preset: ISO RMS per component [mm/s] and the CVODES step count."""
    out = {}
    for name, sc in PRESETS.items():
        res = simulate(sc, params, settings, rt)
        out[name] = ({c: velocity_rms(res.velocity_mm_s[c], res.fs_hz, res.rpm)
                      for c in COMPONENTS}, res.info["steps"])
    return out


def smoothing(factors: tuple[float, ...] = (1.0, 0.5, 0.25)) -> None:
    base = ParameterSet.default()
    rt = Runtime()
    settings = SimulationSettings()
    tables = []
    for f in factors:
        ps = base.with_overrides({
            "timing_gear": {"backlash_smoothing": base["backlash_smoothing"] * f},
            "valve_train": {"contact_smoothing_m": base["contact_smoothing_m"] * f}})
        t0 = time.perf_counter()
        tables.append(rms_table(ps, settings, rt))
        print(f"# factor {f}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    print("preset,component," + ",".join(f"rms_x{f:g}" for f in factors)
          + "," + ",".join(f"change_x{f:g}" for f in factors[1:]))
    for name in PRESETS:
        for c in COMPONENTS:
            vals = [t[name][0][c] for t in tables]
            ch = [abs(vals[i] / vals[i - 1] - 1.0) for i in range(1, len(vals))]
            print(f"{name},{c}," + ",".join(f"{v:.4f}" for v in vals) + ","
                  + ",".join(f"{x:.2%}" for x in ch))
        print(f"{name},steps," + ",".join(str(t[name][1]) for t in tables))


def tolerance(tols: tuple[tuple[float, float], ...] = ((1e-6, 1e-3), (1e-7, 1e-4),
                                                        (1e-8, 1e-5), (1e-11, 1e-8)),
              method: str = "adams") -> None:
    rt = Runtime()
    tables = []
    for rtol, atol in tols:
        t0 = time.perf_counter()
        tables.append(rms_table(ParameterSet.default(),
                                SimulationSettings(reltol=rtol, abstol=atol, method=method), rt))
        print(f"# {rtol:g}/{atol:g}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    ref = tables[-1]
    print("preset,component," + ",".join(f"dev_{r:g}" for r, _ in tols[:-1]))
    for name in PRESETS:
        for c in COMPONENTS:
            devs = [abs(t[name][0][c] / ref[name][0][c] - 1.0) for t in tables[:-1]]
            print(f"{name},{c}," + ",".join(f"{d:.1e}" for d in devs))
        print(f"{name},steps," + ",".join(str(t[name][1]) for t in tables))


if __name__ == "__main__":
    {"smoothing": smoothing, "tolerance": tolerance}[sys.argv[1] if len(sys.argv) > 1
                                                     else "smoothing"]()
