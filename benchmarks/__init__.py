"""Speed and scale benchmarks of enginehealth (issue 5), side by side with scipy and
skfuzzy.control.

``python -m benchmarks [--quick] [--out FILE.md] [--only SECTION ...]`` runs every
section in one command and prints one markdown table per section, headed by the
machine it ran on. Sections (each also runnable alone as ``python -m benchmarks.<name>``):

* :mod:`benchmarks.integrators` -- CVODES vs scipy ``solve_ivp`` on the same CasADi RHS;
* :mod:`benchmarks.steps` -- where CVODES' steps go (issue 31): counters, step size
  along the cycle, the Jacobian's limiting modes, output cost, CVODES options;
* :mod:`benchmarks.fuzzy` -- vectorised impact/risk vs ``skfuzzy.control``;
* :mod:`benchmarks.end_to_end` -- ``enginehealth report --all`` vs bare imports, and the
  real-time factor of each preset;
* :mod:`benchmarks.scale` -- a speed x damping sweep of N = 1, 10, 100 runs, serial vs
  parallel, with peak memory;
* :mod:`benchmarks.monitor` -- ``enginehealth monitor`` on a 5-channel 51.2 kHz stream:
  load on one core, latency, sustained throughput.

See ``benchmarks/README.md`` for what each section measures and the last full run.
"""

#: Section module names, in run order.
SECTIONS: tuple[str, ...] = ("integrators", "steps", "fuzzy", "end_to_end", "scale", "formats",
                             "monitor", "cluster")

__all__ = ["SECTIONS"]
