"""The settings of a simulation: integrator tolerances and method, output grid, run length.

Their own module because both the runtime (which builds and caches the integrator a
``SimulationSettings`` keys) and the simulation (which runs it) need them; the runtime
must not import the simulation that uses it.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from typing import Any

from enginehealth.errors import ConfigError

#: CVODES linear multistep methods (``SimulationSettings.method``).
METHODS = ("adams", "bdf")
#: Settings that set only how many cycles are integrated, not the integrator.
RUN_LENGTH_FIELDS = ("cycles", "warmup_cycles")


@dataclass(frozen=True)
class SimulationSettings:
    """Integrator and output settings.

    Attributes
    ----------
    cycles : int
        Steady-state 720-degree cycles kept in the result.
    warmup_cycles : int
        Cycles simulated first and discarded (start-up transient from rest deviations).
    samples_per_cycle : int
        Output samples per cycle; ``fs = samples_per_cycle * rpm / 120`` [Hz]. The default
        2400 gives >= 20 kHz for every speed >= 500 rpm, resolving the 10-1000 Hz ISO
        band and the valve-train modes (1.5-7.6 kHz).
    reltol, abstol : float
        CVODES tolerances; ``abstol`` applies to scaled states (1e-3 = 1 nm, 1 um/s,
        1 nrad, 1 urad/s), ``reltol`` relative.
    max_num_steps : int
        CVODES step budget between two output samples (``CVodeSetMaxNumSteps``).
    method : str
        CVODES linear multistep method, ``"adams"`` (default) or ``"bdf"``, both with
        Newton iteration. Measured at the default tolerances (reltol 1e-6, abstol 1e-3)
        against reltol 1e-11 / abstol 1e-8 with Adams (``python -m benchmarks.contacts
        tolerance``, docs/integration.md): every preset's ISO RMS within
        3.2e-4 (spring-fatigue; the five report presets 3.5e-5 to 7.4e-5; one cycle
        per call, see :func:`enginehealth.model.simulate.integrate_cycles`). Every
        preset converges; none is chaotic at these tolerances.
    cvodes_options : dict
        Further options passed to ``casadi.integrator`` verbatim. The integrator is
        compiled and cached by :mod:`enginehealth.model.compiled` unless these hold
        CasADi's own ``jit*`` or ``compiler`` options (then they decide).
    """

    cycles: int = 8
    warmup_cycles: int = 3
    samples_per_cycle: int = 2400
    reltol: float = 1e-6
    abstol: float = 1e-3
    max_num_steps: int = 10_000_000
    method: str = "adams"
    cvodes_options: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        checks = [
            ("cycles", self.cycles, 1, 1000), ("warmup_cycles", self.warmup_cycles, 0, 1000),
            ("samples_per_cycle", self.samples_per_cycle, 360, 100_000),
        ]
        for name, value, lo, hi in checks:
            if not isinstance(value, int) or not lo <= value <= hi:
                raise ConfigError(f"simulation setting {name} = {value!r} must be an integer "
                                  f"in [{lo}, {hi}]")
        for name, value in (("reltol", self.reltol), ("abstol", self.abstol)):
            if not 0.0 < value < 1.0:
                raise ConfigError(f"simulation setting {name} = {value!r} must be in (0, 1)")
        if self.method not in METHODS:
            raise ConfigError(f"simulation setting method = {self.method!r} must be one of "
                              f"{', '.join(METHODS)}")

    def key(self) -> str:
        """Hashable identity of all the settings (nested options included)."""
        return json.dumps(asdict(self), sort_keys=True, default=repr)

    def integrator_key(self) -> str:
        """Identity of what the one-cycle integrator depends on: :meth:`key` without
        ``cycles`` and ``warmup_cycles`` (the run's length is the number of calls)."""
        fields = asdict(self)
        for name in RUN_LENGTH_FIELDS:
            del fields[name]
        return json.dumps(fields, sort_keys=True, default=repr)
