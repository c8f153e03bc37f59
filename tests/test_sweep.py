"""`enginehealth sweep`: grid, one row per run, deviation from the healthy run, errors."""

from __future__ import annotations

import pandas as pd
import pytest
from click.testing import CliRunner

from enginehealth import COMPONENTS
from enginehealth.cli import cli
from enginehealth.errors import ConfigError
from enginehealth.jobs.sweep import HEADER, SweepSpec, parse_values


def test_parse_values():
    assert parse_values("1000:2200:4", "--rpm") == (1000.0, 1400.0, 1800.0, 2200.0)
    assert parse_values("0.3, 1", "--x") == (0.3, 1.0)
    assert parse_values("1600:1600:1", "--rpm") == (1600.0,)
    for bad in ("a,b", "1:2", "1:2:0"):
        with pytest.raises(ConfigError, match="START:STOP:COUNT"):
            parse_values(bad, "--rpm")


def test_spec_is_the_product_and_checks_ranges():
    spec = SweepSpec(rpm=(1000.0, 1600.0), piston_damping_factor=(0.3, 0.6, 1.0))
    runs = list(spec.scenarios())
    assert len(runs) == 6 and runs[0].name == "run-0001"
    assert [(r.rpm, r.piston_damping_factor) for r in runs[:3]] == [
        (1000.0, 0.3), (1000.0, 0.6), (1000.0, 1.0)]
    with pytest.raises(ConfigError, match=r"--rpm: value 100 is outside the allowed range"):
        SweepSpec(rpm=(100.0,))


def test_sweep_command_writes_one_row_per_run(tmp_path):
    out = tmp_path / "s.csv"
    res = CliRunner().invoke(cli, ["sweep", "--rpm", "1600", "--piston-clearance", "1,2",
                                   "--cycles", "2", "--warmup", "1", "--jobs", "1",
                                   "--out", str(out), "--quiet"])
    assert res.exit_code == 0, res.output
    frame = pd.read_csv(out)
    assert tuple(frame.columns) == HEADER and len(frame) == 2
    healthy, worn = frame.iloc[0], frame.iloc[1]
    # the healthy grid point is the baseline itself: every ratio exactly 1
    for c in COMPONENTS:
        assert healthy[f"{c}_deviation_ratio"] == pytest.approx(1.0, abs=1e-4)
    # a doubled skirt clearance lets the piston slap: it rises and is flagged
    assert worn["piston_deviation_ratio"] >= 1.25 and "piston" in str(worn["flagged"])
    assert not any(p.name.startswith(".") for p in tmp_path.iterdir())


def test_sweep_bad_input(tmp_path):
    runner = CliRunner()
    res = runner.invoke(cli, ["sweep", "--rpm", "fast", "--out", str(tmp_path / "s.csv")])
    # a value that is not a number is a usage error naming the option (exit 2)
    assert res.exit_code == 2 and "Invalid value for '--rpm': 'fast'" in res.output
    res = runner.invoke(cli, ["sweep", "--rpm", "1600", "--out", str(tmp_path / "no" / "s.csv")])
    assert res.exit_code == 1 and "does not exist" in res.output
    res = runner.invoke(cli, ["sweep", "--rpm", "1600", "--out", str(tmp_path)])
    assert res.exit_code == 1 and "is a directory" in res.output


def test_parallel_sweep_writes_the_same_bytes_as_serial(tmp_path):
    """Rows come back in grid order whatever the worker count: byte-identical files."""
    outs = []
    for jobs in ("1", "2"):
        out = tmp_path / f"s{jobs}.csv"
        res = CliRunner().invoke(cli, ["sweep", "--rpm", "1200,1600", "--cycles", "1",
                                       "--warmup", "1", "--jobs", jobs, "--out", str(out),
                                       "--quiet"])
        assert res.exit_code == 0, res.output
        outs.append(out.read_bytes())
    assert outs[0] == outs[1]


def test_sweep_status_line_goes_to_stderr_and_quiet_silences_it(tmp_path):
    out = tmp_path / "s.csv"
    args = ["sweep", "--rpm", "1600", "--cycles", "1", "--warmup", "1", "--jobs", "1",
            "--out", str(out)]
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 0, res.output
    assert res.stdout == "" and res.stderr.strip().endswith(f"1 runs -> {out}")
    res = CliRunner().invoke(cli, [*args, "-q"])
    assert res.exit_code == 0 and res.stdout == "" and res.stderr == ""


def test_each_grid_point_is_simulated_once_and_progress_counts_runs(tmp_path, monkeypatch):
    """A healthy run is its grid point's baseline: 2 speeds x (healthy, worn) = 4 runs
    need 4 simulations (2 baselines + 2 worn runs), not 6; progress goes 1..4 runs."""
    import importlib

    from enginehealth.model.settings import SimulationSettings
    sweep_job = importlib.import_module("enginehealth.jobs.sweep")  # the module, not the job
    simulated = []
    real = sweep_job.simulate

    def counting(scenario, *args, **kwargs):
        simulated.append((scenario.rpm, scenario.piston_clearance_factor))
        return real(scenario, *args, **kwargs)

    monkeypatch.setattr(sweep_job, "simulate", counting)
    seen = []
    n = sweep_job.sweep(SweepSpec(rpm=(1200.0, 1600.0), piston_clearance_factor=(1.0, 2.0)),
                        tmp_path / "s.csv", settings=SimulationSettings(cycles=1,
                                                                        warmup_cycles=1),
                        jobs=1, progress=seen.append)
    assert n == 4 and seen == [1, 2, 3, 4]
    assert sorted(simulated) == [(1200.0, 1.0), (1200.0, 2.0), (1600.0, 1.0), (1600.0, 2.0)]
    assert len(pd.read_csv(tmp_path / "s.csv")) == 4


def test_sweeps_of_different_lengths_share_one_compiled_integrator(tmp_path, monkeypatch):
    """Issue 14: every ``--cycles/--warmup`` pair compiled the model again and stored
    another 6-11 MB entry. The compiled integrator covers one cycle, so two sweeps of
    different lengths leave one integrator entry in the cache directory."""
    from enginehealth.model import compiled

    if compiled.find_compiler() is None:
        pytest.skip("no C compiler")
    cache = tmp_path / "cache"
    monkeypatch.setenv(compiled.ENV_CACHE_DIR, str(cache))
    monkeypatch.setenv(compiled.ENV_JIT, "1")
    for cycles, warmup in (("1", "0"), ("2", "1")):
        out = tmp_path / f"s{cycles}.csv"
        res = CliRunner().invoke(cli, ["sweep", "--rpm", "1600", "--cycles", cycles,
                                       "--warmup", warmup, "--jobs", "1", "--out", str(out),
                                       "--quiet"])
        assert res.exit_code == 0, res.output
        assert len(pd.read_csv(out)) == 1
    entries = sorted(p.name for p in cache.iterdir())
    assert len([n for n in entries if n.startswith("engine_cycles-")]) == 1, entries
