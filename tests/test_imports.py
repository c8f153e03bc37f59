"""Start-up: the command line and the report path leave the heavy plotting imports to
the functions that plot (README, Performance). Checked in a fresh interpreter."""

from __future__ import annotations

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
