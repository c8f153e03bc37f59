"""Shared fixtures. Names are distinctive so that fixtures of other test modules do not clash."""

from __future__ import annotations

import os
import signal
from collections.abc import Callable, Mapping, Sequence

import numpy as np
import pytest

from enginehealth import COMPONENTS
from enginehealth.model.result import SimulationResult

#: Base vibration of each synthetic component: (amplitude [mm/s], order, second order).
SYNTHETIC_BASE = {
    "piston": (1.2, 4.0, 12.0),
    "crankshaft": (0.9, 2.0, 7.0),
    "camshaft": (0.3, 3.0, 9.0),
    "timing_gear": (0.5, 5.0, 15.0),
    "valve_train": (0.7, 6.0, 18.0),
}


def make_synthetic_result(
    scenario: str = "medium-rpm",
    rpm: float = 1600.0,
    n_cycles: int = 6,
    fs_hz: float = 20_000.0,
    seed: int = 0,
    scale: Mapping[str, float] | None = None,
    sector_gain: Mapping[str, tuple[float, float, float]] | None = None,
    bursts: Mapping[str, Sequence[tuple[int, float]]] | None = None,
    burst_amplitude: float = 3.0,
) -> SimulationResult:
    """A SimulationResult of sines, seeded noise and optional, exactly placed changes.

    Each component's velocity is ``a (sin(2 pi o1 f t) + 0.4 sin(2 pi o2 f t + 1)) +
    0.02 a noise`` with ``f = rpm / 60`` and orders on the record's FFT grid (whole
    cycles), then: ``scale[c]`` multiplies it; ``sector_gain[c] = (start_deg, end_deg,
    g)`` multiplies it by ``g`` where the crank angle is in [start, end); ``bursts[c]``
    is a list of ``(cycle, crank_deg)`` where a 3 ms Hann-windowed 700 Hz burst of
    amplitude ``burst_amplitude * a`` starts.
    """
    n = int(round(n_cycles * 120.0 / rpm * fs_hz))
    t = np.arange(n) / fs_hz
    crank = np.mod(t * rpm / 60.0 * 360.0, 720.0)
    f1 = rpm / 60.0
    rng = np.random.default_rng(seed)
    vel: dict[str, np.ndarray] = {}
    for c in COMPONENTS:
        a, o1, o2 = SYNTHETIC_BASE[c]
        x = a * (np.sin(2 * np.pi * o1 * f1 * t) + 0.4 * np.sin(2 * np.pi * o2 * f1 * t + 1.0))
        x = x + 0.02 * a * rng.standard_normal(n)
        if scale and c in scale:
            x = x * scale[c]
        if sector_gain and c in sector_gain:
            lo, hi, g = sector_gain[c]
            x = np.where((crank >= lo) & (crank < hi), g * x, x)
        if bursts and c in bursts:
            m = int(round(0.003 * fs_hz))
            w = 0.5 - 0.5 * np.cos(2 * np.pi * np.arange(m) / m)
            tone = np.sin(2 * np.pi * 700.0 * np.arange(m) / fs_hz)
            for cycle, deg in bursts[c]:
                i0 = int(round((cycle * 720.0 + deg) / 720.0 * 120.0 / rpm * fs_hz))
                x[i0:i0 + m] += burst_amplitude * a * w * tone
        vel[c] = x
    zeros = {c: np.zeros(n) for c in COMPONENTS}
    return SimulationResult(
        scenario=scenario, rpm=float(rpm), fs_hz=float(fs_hz), t_s=t, crank_deg=crank,
        velocity_mm_s=vel, displacement_m=dict(zeros), acceleration_m_s2=dict(zeros),
        pressure_pa=1e5 + 1e6 * np.maximum(np.cos(np.deg2rad(crank)), 0.0) ** 8,
        seed=seed, info={"synthetic": True},
    )


@pytest.fixture(scope="session")
def synthetic_result() -> Callable[..., SimulationResult]:
    """Factory of synthetic results (see :func:`make_synthetic_result`)."""
    return make_synthetic_result


@pytest.fixture(scope="session", autouse=True)
def compiled_model_cache(tmp_path_factory):
    """One private compiled-model cache for the session (CLI subprocesses inherit it), so
    tests neither read nor fill the user's cache; the first test that simulates compiles
    (~1.5 s). Without a C compiler the suite runs interpreted (same bits) instead of
    failing on the fallback warning."""
    from enginehealth.model import compiled

    saved = {k: os.environ.get(k) for k in (compiled.ENV_CACHE_DIR, compiled.ENV_JIT)}
    if os.environ.get("PYTEST_XDIST_WORKER"):
        # the workers of one run (pytest-xdist) share one cache beside their temporary
        # folders: each would otherwise compile every integrator again (the sensitivity
        # integrator takes 20-30 s); entries are written atomically, so a race is safe
        cache = tmp_path_factory.getbasetemp().parent / "compiled-model-cache"
        cache.mkdir(mode=0o700, exist_ok=True)
    else:
        cache = tmp_path_factory.mktemp("compiled-model-cache")
    os.environ[compiled.ENV_CACHE_DIR] = str(cache)
    if compiled.find_compiler() is None:
        os.environ[compiled.ENV_JIT] = "0"
    yield
    for key, value in saved.items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value


@pytest.fixture(autouse=True)
def _signal_handlers_restored():
    """Each test starts with the process's SIGINT/SIGTERM handlers as the session had them
    and leaves them so: a library (a Dask cluster, a worker initialiser run in-process)
    that changes them must not decide whether a later test sees Ctrl-C."""
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    yield
    for s, handler in saved.items():
        if signal.getsignal(s) is not handler and handler is not None:
            signal.signal(s, handler)
