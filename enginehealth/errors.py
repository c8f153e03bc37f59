"""One exception family for the package; only the CLI turns these into exit codes."""


class EngineHealthError(Exception):
    """Base class of every error enginehealth raises on purpose."""


class ConfigError(EngineHealthError):
    """Invalid parameters, scenario definitions or configuration files (exit code 1)."""


class InputError(EngineHealthError):
    """Invalid data handed to a public function or read from a record (exit code 1)."""


class SolverError(EngineHealthError):
    """The integrator failed; the message names the scenario and a hint to fix it."""
