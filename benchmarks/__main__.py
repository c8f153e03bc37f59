"""``python -m benchmarks [--quick] [--out FILE.md] [--only SECTION ...]``: every section
in one process, a markdown table per section, headed by the machine.

The speed and scale sections (:data:`benchmarks.SECTIONS`) run first, then the detection
section :mod:`benchmarks.diagnosis` (detection rates of ``assess`` on a perturbed model
corpus, about 10 minutes in full, 1 minute with ``--quick``) and
:mod:`benchmarks.engines` (engines drawn from the priors: nominal model, calibrated twin
and earlier record, about an hour with ``--jobs 2`` alone, 8 minutes with ``--quick``)."""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import time
from collections.abc import Sequence

from benchmarks import SECTIONS
from benchmarks.machine import machine_markdown, say

#: Every section ``python -m benchmarks`` runs, in order: speed and scale, then detection.
ALL_SECTIONS: tuple[str, ...] = (*SECTIONS, *(s for s in ("diagnosis", "engines")
                                               if s not in SECTIONS))


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface."""
    ap = argparse.ArgumentParser(
        prog="python -m benchmarks",
        description="Speed, scale and detection benchmarks of enginehealth.")
    ap.add_argument("--quick", action="store_true",
                    help="tiny configuration of every section (seconds, for smoke tests)")
    ap.add_argument("--out", metavar="FILE.md", help="also write the markdown to this file")
    ap.add_argument("--only", nargs="+", choices=ALL_SECTIONS, metavar="SECTION",
                    help=f"run only these sections ({', '.join(ALL_SECTIONS)})")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmarks; returns the exit status (0 even when targets are missed:
    benchmarks report, they do not judge)."""
    args = build_parser().parse_args(argv)
    start = time.perf_counter()
    mode = "quick" if args.quick else "full"
    parts = [f"# enginehealth benchmarks ({mode} run, {time.strftime('%Y-%m-%d %H:%M')})",
             machine_markdown()]
    print("\n\n".join(parts), flush=True)
    for name in args.only or ALL_SECTIONS:
        say(f"section {name} ({mode})")
        module = importlib.import_module(f"benchmarks.{name}")
        text = module.run(quick=args.quick).to_markdown()
        print("\n" + text, flush=True)
        parts.append(text)
    total = f"_all sections took {time.perf_counter() - start:.0f} s"
    try:
        total += ", load average at the end " + " / ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        pass
    total += "_"
    print("\n" + total)
    parts.append(total)
    if args.out:
        out = os.path.abspath(args.out)
        tmp = out + ".tmp"
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write("\n\n".join(parts) + "\n")
        os.replace(tmp, out)
        say(f"written {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
