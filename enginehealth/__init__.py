"""enginehealth: early, explained vibration warnings for the Yanmar TF85 auxiliary diesel.

Data flows one way: ``model`` (CasADi equations, scenarios, CVODES simulation) ->
``inference`` (signal metrics, fuzzy ISO impact, fuzzy risk matrix) -> ``reports``
(FMEA, CSV / markdown / figures) -> ``cli``.
"""

__version__ = "0.1.0"

#: The monitored components, in report order. Column names derive from these
#: (``<component>_velocity_mm_s``) and are a contract with downstream scripts.
COMPONENTS: tuple[str, ...] = ("piston", "crankshaft", "camshaft", "timing_gear", "valve_train")

__all__ = ["COMPONENTS", "__version__"]
