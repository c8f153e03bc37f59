"""Start-up: the command line and the report path leave the heavy plotting imports to
the functions that plot (docs/performance.md). Checked in a fresh interpreter."""

from __future__ import annotations

import os
import subprocess
import sys

#: Modules that only figures or the skfuzzy reference evaluation need.
LAZY = ("matplotlib", "skfuzzy.control")


def test_cli_and_report_modules_do_not_import_the_plotting_stack():
    code = ("import sys\n"
            "import enginehealth.cli, enginehealth.inference\n"
            "import enginehealth.reports.assessment, enginehealth.reports.writer\n"
            f"print(','.join(m for m in {LAZY!r} if m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "", f"imported at start-up: {out}"


def test_the_command_line_loads_no_job_until_a_command_runs():
    """``enginehealth --help`` and a usage error answer without the jobs: importing one
    job loads them all and scipy.signal (2.3 s of a 2.4 s start-up, measured)."""
    code = ("import sys\n"
            "import enginehealth.cli\n"
            "print(','.join(m for m in ('enginehealth.jobs', 'scipy.signal', "
            "'enginehealth.inference') if m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "", f"imported by the command line at start-up: {out}"


def test_the_jobs_run_without_networkx():
    """networkx is a test-extra dependency: only skfuzzy.control (the reference
    evaluation of tests and benchmarks) needs it; a report must not."""
    code = (
        "import sys\n"
        "class Block:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name == 'networkx' or name.startswith(('networkx.', 'skfuzzy.control')):\n"
        "            raise ImportError(f'{name} is blocked')\n"
        "sys.meta_path.insert(0, Block())\n"
        "from enginehealth.jobs.report import report\n"
        "from enginehealth.model.settings import SimulationSettings\n"
        "done = report(['piston-fault'], out=None,\n"
        "              settings=SimulationSettings(cycles=1, warmup_cycles=1))\n"
        "print(len(done.assessment.summary))\n")
    env = {**os.environ, "ENGINEHEALTH_JIT": "0"}  # no compile: the import graph is the point
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, env=env).stdout.strip()
    assert out == "5"  # one row per component
