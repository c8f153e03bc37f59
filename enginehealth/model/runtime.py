"""The explicit runtime: the built engine model and its compiled CasADi functions.

Building the model's expressions costs ~25 ms, loading a compiled integrator from the
on-disk cache ~0.1 s, compiling it the first time ~1 s (:mod:`enginehealth.model.compiled`).
A :class:`Runtime` holds what has been built so that the jobs reuse it across
simulations; it is passed explicitly (to :func:`~enginehealth.model.simulate.simulate`,
to the jobs, to workers), so no module holds hidden state.

A Runtime pickles as an empty one: a worker process (a local pool today, a distributed
scheduler tomorrow) receives it as an argument and builds or loads from the compile cache
what it needs, once per batch of tasks (:func:`enginehealth.parallel.map_with_runtime`).
The results do not depend on where a Function was built: the compiled code is
bit-identical to CasADi's interpreter (tested).

Why the compiled integrator covers one cycle (issue 14). The serialised integrator embeds
its output grid (about 400 bytes per output point on top of ~0.4 MB), so a whole-grid
integrator keyed on ``cycles``/``warmup_cycles`` made a new 6-11 MB cache entry per
``--cycles/--warmup`` pair (1.9 GB for 1000 cycles). Two ways out were weighed:

* (a) *one cycle per call* (chosen): the grid is one cycle, the cycle index ``k`` is a
  parameter and the right-hand side sees ``t = (k + s) T_cycle`` as before; the key is
  the ODE, the tolerances, the method and ``samples_per_cycle``. One 1.4 MB entry serves
  every run length. Cost: a CVODES restart at each cycle start -- steps change by under
  1 % (either way), CPU time by a median 1.01x on the report grid and 1.08x on the
  sweep's (``python -m benchmarks.integrators cycles``); results move at the
  integrator-tolerance level only (every preset's ISO RMS within 3.2e-4 of reltol
  1e-11, and the tight runs of both arrangements agree to 2e-8);
  interpreter, cold compile and cache hit stay bit-identical.
* (b) *compile only the ODE* and build CVODES around it at run time: the earlier attempt
  (an external Function) was not bit-identical to the interpreted path (max |dx| = 116
  in scaled states on piston-fault after 2 cycles), most likely because the ODE's
  derivatives (the Newton Jacobian) are then no longer generated from the expression
  graph the interpreter evaluates; interpreter = compiled is the cache's central
  promise, and (a) keeps it without new entry kinds. Not taken.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable
from typing import Any

import casadi as ca
import numpy as np

from enginehealth import COMPONENTS
from enginehealth.cycle import cycle_period_s
from enginehealth.model.compiled import compiled, fingerprint
from enginehealth.model.engine import EngineModel
from enginehealth.model.settings import SimulationSettings
from enginehealth.parallel import signals_deferred

#: Part of every compiled-function cache key: bump when the way a Function is built changes.
BUILD_VERSION = "simulate-2"  # 2: one-cycle integrator, cycle index in p
#: CasADi options by which a user takes charge of compilation (see ``compiled``).
JIT_KEYS = frozenset({"jit", "jit_options", "compiler", "jit_serialize", "jit_cleanup",
                      "jit_name", "jit_temp_suffix"})
#: Integrators and output maps kept per runtime: a few settings at most; keeps memory flat.
CACHE_SIZE = 8
#: The outputs a SimulationResult holds (the model has more: forces, lifts, accelerations
#: that need the whole right-hand side); evaluating only these is ~5x cheaper.
RESULT_OUTPUTS: tuple[str, ...] = ("crank_deg", "cylinder_pressure_pa") + tuple(
    f"{c}_{q}" for c in COMPONENTS for q in ("velocity_mm_s", "displacement_m"))


def cvodes_options(settings: SimulationSettings) -> dict[str, Any]:
    """CasADi ``integrator`` options of CVODES for ``settings``."""
    return {"abstol": settings.abstol, "reltol": settings.reltol,
            "max_num_steps": settings.max_num_steps,
            "linear_multistep_method": settings.method, **settings.cvodes_options}


def cycle_ode(model: EngineModel) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX, ca.SX]:
    """The model's ODE in cycle time ``s = t / T_cycle``: ``(s, x, p, k, ode)`` with the
    cycle index ``k`` and ``ode = T_cycle f((k + s) T_cycle, x, p)`` (what every cycle
    integrator integrates; :func:`build_cycle_integrator`)."""
    t, x, p = model.rhs.sx_in()
    s = ca.SX.sym("s")
    k = ca.SX.sym("cycle_index")
    period = cycle_period_s(p[model.index("rpm")])
    return s, x, p, k, period * model.rhs((k + s) * period, x, p)


def build_cycle_integrator(model: EngineModel, settings: SimulationSettings) -> ca.Function:
    """CVODES over ONE cycle of ``settings``'s grid (compiled and cached when possible).

    The ODE is written in cycle time ``s = t / T_cycle``, so one integrator serves every
    speed: a scenario changes ``p`` only. It integrates ``s`` over ``[0, 1]`` with
    outputs at ``s = j / samples_per_cycle``, ``j = 1 ... samples_per_cycle``; its
    parameter vector is the model's ``p`` followed by the cycle index ``k`` (a float
    holding an integer), and the right-hand side sees the absolute time ``t = (k + s)
    T_cycle`` exactly where the whole-grid integrator saw ``t = s T_cycle``: the
    scripted excitations (the piston fault's seeded multi-tone noise ``sin(2 pi f t +
    phi)``, crank angle ``omega t``) run on across cycles unchanged.
    :func:`enginehealth.model.simulate.integrate_cycles` chains cycles ``k = 0, 1, ...``,
    each starting from the last state of the one before.

    The grid and so the compiled Function do not depend on ``cycles`` or
    ``warmup_cycles``: the cache key is the ODE, the tolerances, the method, the
    samples per cycle and the CVODES options (``SimulationSettings.integrator_key``),
    so every run length uses one cache entry (issue 14: the whole-grid integrator made
    a new 6-11 MB entry per ``--cycles/--warmup`` pair and 1.9 GB for 1000 cycles).
    Measured against the whole-grid call (``python -m benchmarks.integrators cycles``):
    with the CVODES restart at each cycle start the step count stays within 1 % (either
    way), CPU time is 1.01x (median, report grid) and 1.08x (sweep grid), and results
    agree with the whole-grid integrator to the integrator's tolerance (docs/integration.md).
    """
    s, x, p, k, ode = cycle_ode(model)
    n = settings.samples_per_cycle
    grid = np.arange(1, n + 1) / n
    pk = ca.vertcat(p, k)

    def build(jit_options: dict[str, Any]) -> ca.Function:
        return ca.integrator("engine_cycle", "cvodes", {"t": s, "x": x, "p": pk, "ode": ode},
                             0.0, grid, {**jit_options, **cvodes_options(settings)})

    if JIT_KEYS & set(settings.cvodes_options):
        return build({})  # the user compiles (or not) as they asked
    ode_function = ca.Function("engine_cycle_ode", [s, x, pk], [ode])
    return compiled("engine_cycles",
                    fingerprint(BUILD_VERSION, ode_function.serialize(),
                                settings.integrator_key()), build)


def build_outputs_function(model: EngineModel) -> ca.Function:
    """:data:`RESULT_OUTPUTS` as one Function of ``(t, x, p)`` (compiled when possible)."""
    symbols = model.outputs.sx_in()
    rows = [model.output_index[name] for name in RESULT_OUTPUTS]
    y = model.outputs(*symbols)[rows]

    def build(options: dict[str, Any]) -> ca.Function:
        return ca.Function("engine_result_outputs", symbols, [y], model.outputs.name_in(),
                           ["y"], options)

    return compiled("engine_outputs", fingerprint(BUILD_VERSION, build({}).serialize()),
                    build)


class Runtime:
    """The engine model and its integrators and output maps, built on first use.

    Not thread-safe (CasADi Functions are not either); one per process or thread.

    Examples
    --------
    >>> from enginehealth.model.runtime import Runtime
    >>> from enginehealth.model.scenarios import PRESETS
    >>> from enginehealth.model.simulate import simulate
    >>> rt = Runtime()
    >>> results = [simulate(PRESETS[n], runtime=rt) for n in ("low-rpm", "high-rpm")]
    """

    def __init__(self) -> None:
        self._model: EngineModel | None = None
        self._integrators: OrderedDict[str, ca.Function] = OrderedDict()
        self._output_maps: OrderedDict[int, ca.Function] = OrderedDict()
        self._outputs: ca.Function | None = None
        self._derived: OrderedDict[str, ca.Function] = OrderedDict()
        self._model_id: str | None = None

    # a worker gets an empty runtime and builds (or loads from disk) what it needs
    def __getstate__(self) -> dict[str, Any]:
        return {}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__()

    def model(self) -> EngineModel:
        """The coupled engine model (built once)."""
        if self._model is None:
            # signals held while CasADi builds the expressions: it polls for Ctrl-C
            # inside, and an interrupt raised there can be lost in its C++ code; held,
            # it lands when the model is built
            with signals_deferred():
                self._model = EngineModel()
        return self._model

    def model_id(self) -> str:
        """Hash of the model's right-hand side (its serialised expression graph): what
        a result kept on disk was computed with (computed once)."""
        if self._model_id is None:
            self._model_id = fingerprint(BUILD_VERSION, self.model().rhs.serialize())
        return self._model_id

    def integrator(self, settings: SimulationSettings) -> ca.Function:
        """The one-cycle CVODES integrator for ``settings`` (:func:`build_cycle_integrator`;
        built or loaded once per ``settings.integrator_key()``)."""
        return _cached(self._integrators, settings.integrator_key(),
                       lambda: build_cycle_integrator(self.model(), settings))

    def outputs_function(self) -> ca.Function:
        """:func:`build_outputs_function` of this runtime's model (built once)."""
        if self._outputs is None:
            self._outputs = build_outputs_function(self.model())
        return self._outputs

    def outputs_map(self, n: int) -> ca.Function:
        """:data:`RESULT_OUTPUTS` mapped over ``n`` samples, ``p`` shared by all of them.

        Building a map costs ~7 us per sample, so simulate() maps one cycle and loops.
        """
        return _cached(self._output_maps, n, lambda: self.outputs_function().map(
            "engine_outputs_map", "serial", n, [2], []))

    def derived(self, key: str, build: Callable[[], ca.Function]) -> ca.Function:
        """A Function made from this runtime's model by ``build`` (a sensitivity
        integrator, an output derivative), built or loaded once per ``key``."""
        return _cached(self._derived, key, build)

    def prepare(self, settings: SimulationSettings) -> Runtime:
        """Build (or load) everything a simulation with ``settings`` needs, now: so that
        the compile cache on disk is warm before workers start; returns self."""
        self.integrator(settings)
        self.outputs_map(settings.samples_per_cycle)
        return self


def _cached(cache: OrderedDict[Any, ca.Function], key: Any,
            build: Callable[[], ca.Function]) -> ca.Function:
    if key not in cache:
        if len(cache) >= CACHE_SIZE:
            cache.popitem(last=False)
        cache[key] = build()
    return cache[key]


__all__ = [
    "BUILD_VERSION",
    "RESULT_OUTPUTS",
    "Runtime",
    "build_cycle_integrator",
    "build_outputs_function",
    "cycle_ode",
    "cvodes_options",
]
