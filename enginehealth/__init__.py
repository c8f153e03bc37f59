"""enginehealth: early, explained vibration warnings for the Yanmar TF85 auxiliary diesel.

Data flows one way: ``model`` (CasADi equations, scenarios, CVODES simulation) ->
``signals`` (the one vibration record type; ``measurement`` reads files into it) ->
``inference`` (metrics, diagnosis, fuzzy ISO impact, fuzzy risk matrix) -> ``reports``
(tables, CSV / markdown / figures) -> ``jobs`` (report, assess, sweep, simulate: the
Python API) -> ``cli``.

The jobs are importable from here: ``from enginehealth import report, assess, sweep``
(loaded on first use, so that ``import enginehealth`` stays cheap).
"""

__version__ = "0.1.0"

#: The monitored components, in report order. Column names derive from these
#: (``<component>_velocity_mm_s``) and are a contract with downstream scripts.
COMPONENTS: tuple[str, ...] = ("piston", "crankshaft", "camshaft", "timing_gear", "valve_train")

#: Names served lazily from :mod:`enginehealth.jobs`.
_JOBS = ("Project", "SweepSpec", "assess", "report", "simulate_scenarios", "sweep")


def __getattr__(name: str) -> object:
    if name in _JOBS:
        from enginehealth import jobs
        return getattr(jobs, name)
    raise AttributeError(f"module 'enginehealth' has no attribute {name!r}")


__all__ = ["COMPONENTS", "__version__", *_JOBS]
