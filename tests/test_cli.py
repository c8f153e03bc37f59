"""CLI contract: help everywhere, exit codes 0 / 1 / 2, clear messages, no traceback,
no partial output. Runs short simulations only through the simulate command."""

from __future__ import annotations

from pathlib import Path

import pytest
from click.testing import CliRunner

from enginehealth import __version__
from enginehealth.cli import cli


@pytest.fixture()
def runner() -> CliRunner:
    return CliRunner()


def _no_traceback(result) -> None:
    assert "Traceback" not in result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)


def test_version(runner):
    res = runner.invoke(cli, ["--version"])
    assert res.exit_code == 0 and __version__ in res.output


@pytest.mark.parametrize("command", sorted(cli.commands))
def test_every_command_has_help_with_text(runner, command):
    res = runner.invoke(cli, [command, "-h"])
    assert res.exit_code == 0
    assert cli.commands[command].help, f"{command} has no docstring help"
    assert "Usage:" in res.output


def test_group_help_has_examples(runner):
    res = runner.invoke(cli, ["--help"])
    assert res.exit_code == 0 and "Examples:" in res.output


@pytest.mark.parametrize("command", ["simulate", "report"])
def test_unknown_scenario_suggests_closest(runner, tmp_path, command):
    # a name on the command line that names nothing is a usage error (exit 2)
    res = runner.invoke(cli, [command, "medium-rmp", "--out", str(tmp_path / "o")])
    assert res.exit_code == 2
    assert "unknown scenario 'medium-rmp'" in res.output and "medium-rpm" in res.output
    assert not (tmp_path / "o").exists()
    _no_traceback(res)


def test_usage_error_is_exit_2(runner):
    res = runner.invoke(cli, ["simulate", "--no-such-option"])
    assert res.exit_code == 2
    res = runner.invoke(cli, ["simulate", "medium-rpm", "--all"])
    assert res.exit_code == 2 and "not both" in res.output


def test_out_is_a_file(runner, tmp_path):
    target = tmp_path / "file.txt"
    target.write_text("keep me")
    res = runner.invoke(cli, ["report", "medium-rpm", "--out", str(target)])
    assert res.exit_code == 1 and "not a directory" in res.output
    assert target.read_text() == "keep me"
    _no_traceback(res)


def test_out_parent_missing(runner, tmp_path):
    res = runner.invoke(cli, ["simulate", "medium-rpm", "--out", str(tmp_path / "a" / "b")])
    assert res.exit_code == 1 and "does not exist" in res.output


@pytest.mark.parametrize(("text", "needle"), [
    ("[scenarios.x\nrpm = 1", "line 1"),                           # TOML syntax, with line
    ("[unknown]\n", "unknown key 'unknown'"),                       # unknown top-level table
    ("[parameters.piston]\npiston_mass_kg = -1\n", "outside the allowed range"),
    ("[parameters.piston]\npiston_mas_kg = 1\n", "did you mean 'piston_mass_kg'"),
    ("[scenarios.slow]\nrpm = 'fast'\n", "expected a number"),
    ("[scenarios.slow]\nrpm = 100\n", "outside the allowed range [300, 2600]"),
    ("[scenarios.slow]\nrpm = 900\nrmp = 3\n", "unknown key 'rmp'"),
])
def test_bad_config_is_clear(runner, tmp_path, text, needle):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    res = runner.invoke(cli, ["simulate", "medium-rpm", "--config", str(cfg),
                              "--out", str(tmp_path / "o")])
    assert res.exit_code == 1, res.output
    assert str(cfg) in res.output and needle in res.output, res.output
    assert not (tmp_path / "o").exists()
    _no_traceback(res)


@pytest.mark.parametrize("command", ["scenarios", "parameters", "report", "simulate",
                                     "sweep"])
def test_missing_config_file_is_a_usage_error(runner, tmp_path, command):
    res = runner.invoke(cli, [command, "--config", str(tmp_path / "nope.toml"),
                              "--out", str(tmp_path / "o")] if command in (
        "report", "simulate") else [command, "--config", str(tmp_path / "nope.toml")])
    assert res.exit_code == 2, res.output
    assert "'--config'" in res.stderr and "nope.toml" in res.stderr
    assert "does not exist" in res.stderr and not (tmp_path / "o").exists()


def test_unreadable_config_file_is_a_data_error(runner, tmp_path):
    cfg = tmp_path / "locked.toml"
    cfg.write_bytes(b"\xff\xfe not UTF-8")
    res = runner.invoke(cli, ["scenarios", "--config", str(cfg)])
    assert res.exit_code == 1 and str(cfg) in res.output


def test_usage_line_shows_scenarios_as_optional(runner):
    for command in ("report", "simulate"):
        res = runner.invoke(cli, [command, "--help"], prog_name="enginehealth")
        assert f"Usage: enginehealth {command} [OPTIONS] [SCENARIO]...\n" in res.output


@pytest.mark.parametrize("value", ["1000:2200", "1000:2200:x", "a,b", "1:2:0", "nan"])
def test_malformed_sweep_grid_is_a_usage_error(runner, tmp_path, value):
    res = runner.invoke(cli, ["sweep", "--rpm", value, "--out", str(tmp_path / "s.csv")])
    assert res.exit_code == 2, res.output
    assert "Invalid value for '--rpm'" in res.stderr and "Usage:" in res.stderr
    assert not (tmp_path / "s.csv").exists()


def test_sweep_value_out_of_range_is_a_usage_error(runner, tmp_path):
    res = runner.invoke(cli, ["sweep", "--rpm", "1600", "--piston-damping", "9",
                              "--out", str(tmp_path / "s.csv")])
    assert res.exit_code == 2 and "outside the allowed range [0.01, 2]" in res.stderr


def test_group_lists_its_choices(runner):
    res = runner.invoke(cli, ["parameters", "--help"])
    assert "[crank_slider|combustion|" in res.output.replace("\n", "").replace(" ", "")
    res = runner.invoke(cli, ["parameters", "--group", "valve_trian"])
    assert res.exit_code == 2
    assert "'valve_trian' is not one of" in res.stderr and "'valve_train'" in res.stderr


def test_listings_as_json_parse_back(runner, tmp_path):
    import json
    cfg = tmp_path / "c.toml"
    cfg.write_text('[scenarios.idle]\nrpm = 800\nload = 0.3\ndescription = "idle, check"\n')
    res = runner.invoke(cli, ["scenarios", "--config", str(cfg), "--format", "json"])
    assert res.exit_code == 0 and res.stderr == ""
    rows = {r["name"]: r for r in json.loads(res.stdout)}
    assert rows["idle"]["rpm"] == 800 and rows["idle"]["load"] == 0.3
    assert rows["idle"]["description"] == "idle, check" and rows["idle"]["healthy"] is True
    assert rows["piston-fault"]["healthy"] is False
    assert rows["piston-fault"]["baseline"] == "medium-rpm"
    res = runner.invoke(cli, ["parameters", "--format", "json"])
    from enginehealth.model.parameters import ParameterSet
    table = ParameterSet.default().table(priors=True)
    assert json.loads(res.stdout) == table  # every value to the last bit (float repr)
    # the priors are listed: the datasheet bore has none, the estimated con-rod one
    rows = {r["name"]: r for r in json.loads(res.stdout)}
    assert rows["bore_m"]["prior"] == "none"
    assert rows["conrod_length_m"]["prior"] == "lognormal" and rows["conrod_length_m"][
        "prior_lo"] < 0.145 < rows["conrod_length_m"]["prior_hi"]


def test_listings_as_csv_parse_back(runner):
    import csv
    import io
    res = runner.invoke(cli, ["parameters", "--group", "crank_slider", "--format", "csv"])
    assert res.exit_code == 0
    rows = list(csv.DictReader(io.StringIO(res.stdout)))
    assert [r["name"] for r in rows] == ["bore_m", "stroke_m", "conrod_length_m",
                                         "reciprocating_mass_kg"]
    assert float(rows[0]["value"]) == 0.085  # datasheet bore, 85 mm
    res = runner.invoke(cli, ["scenarios", "--format", "csv"])
    rows = list(csv.DictReader(io.StringIO(res.stdout)))
    assert {r["name"] for r in rows} >= {"medium-rpm", "piston-fault"}
    assert float(next(r for r in rows if r["name"] == "high-rpm")["rpm"]) == 2200
    res = runner.invoke(cli, ["scenarios", "--format", "xml"])
    assert res.exit_code == 2 and "'xml' is not one of" in res.stderr


def test_scenarios_lists_presets_and_user_scenarios(runner, tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text('[scenarios.idle]\nrpm = 800\ndescription = "idle check"\n')
    res = runner.invoke(cli, ["scenarios", "--config", str(cfg)])
    assert res.exit_code == 0
    for name in ("high-rpm", "medium-rpm", "low-rpm", "piston-fault", "crankshaft-fault",
                 "idle"):
        assert name in res.output


def test_parameters_lists_sources(runner):
    res = runner.invoke(cli, ["parameters", "--group", "crank_slider"])
    assert res.exit_code == 0 and "bore_m" in res.output and "datasheet" in res.output
    res = runner.invoke(cli, ["parameters", "--group", "crank"])
    assert res.exit_code == 2


def test_simulate_writes_contract_columns(runner, tmp_path):
    cfg = tmp_path / "c.toml"
    # a user scenario proves the TOML path end to end; short run via few cycles is not a
    # CLI option, so keep the default settings but one scenario only
    cfg.write_text('[scenarios.check]\nrpm = 1800\nload = 0.5\n')
    out = tmp_path / "sim"
    res = runner.invoke(cli, ["simulate", "check", "--config", str(cfg), "--out", str(out),
                              "--quiet"])
    assert res.exit_code == 0, res.output
    import pandas as pd
    frame = pd.read_csv(out / "check" / "timeseries.csv")
    expected = ["t_s", "crank_deg"] + [f"{c}_velocity_mm_s" for c in
                                       ("piston", "crankshaft", "camshaft", "timing_gear",
                                        "valve_train")]
    assert list(frame.columns[:7]) == expected
    assert frame["crank_deg"].between(0, 720, inclusive="left").all()
    # uniform time at fs = 2400 samples per cycle * rpm / 120
    dt = frame["t_s"].diff().dropna()
    assert dt.sub(120 / 1800 / 2400).abs().max() < 2e-9  # ns printing, 1e-9 per value
    assert not any(p.name.startswith(".") for p in Path(tmp_path).iterdir())


def test_unwritable_location_is_a_clear_error(runner, tmp_path, monkeypatch):
    """A location where the staging directory cannot be made (a read-only or virtual
    file system) is a clear error naming --out, not an internal error."""
    import tempfile

    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(tempfile, "mkdtemp", refuse)
    res = runner.invoke(cli, ["simulate", "medium-rpm", "--out", str(tmp_path / "o")])
    assert res.exit_code == 1
    assert "--out" in res.output and "Permission denied" in res.output
    _no_traceback(res)


def test_user_fault_without_baseline_is_compared_with_its_healthy_twin(runner, tmp_path):
    """A faulty user scenario that names no baseline is compared with the healthy engine
    at its own speed and load (not with itself, which could never flag anything)."""
    cfg = tmp_path / "c.toml"
    cfg.write_text("[scenarios.worn-skirt]\nrpm = 1600\npiston_clearance_factor = 2.0\n")
    out = tmp_path / "r"
    res = runner.invoke(cli, ["report", "worn-skirt", "--config", str(cfg), "--out", str(out),
                              "--quiet"])
    assert res.exit_code == 0, res.output
    import pandas as pd
    rows = pd.read_csv(out / "summary.csv").set_index("component")
    assert bool(rows.loc["piston", "anomaly"]) and rows.loc["piston", "deviation_ratio"] > 1.25
    assert "worn-skirt.healthy" in (out / "fmea.md").read_text()
    assert sorted(p.name for p in out.iterdir()) == [".enginehealth-manifest.json", "fmea.md",
                                                     "summary.csv", "worn-skirt"]


def test_progress_bar_on_a_terminal_only(monkeypatch):
    """docs/guarantees.md: a progress bar on a terminal; --quiet silences it; never in a pipe."""
    import io
    import sys

    import enginehealth.cli as cli_mod

    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    monkeypatch.setattr(sys, "stderr", Terminal())
    assert cli_mod._progress(3, quiet=False, label="simulating").hidden is False
    assert cli_mod._progress(3, quiet=True, label="simulating").hidden is True
    monkeypatch.setattr(sys, "stderr", io.StringIO())  # a pipe or a file
    assert cli_mod._progress(3, quiet=False, label="simulating").hidden is True


def test_solver_failure_names_the_scenario(monkeypatch):
    """A CVODES failure becomes a SolverError naming the scenario and a hint."""
    from enginehealth.errors import SolverError
    from enginehealth.model.scenarios import PRESETS
    from enginehealth.model.settings import SimulationSettings
    from enginehealth.model.simulate import simulate

    tiny = SimulationSettings(cycles=1, warmup_cycles=0, max_num_steps=10)
    with pytest.raises(SolverError, match=r"scenario 'medium-rpm'.*max_num_steps"):
        simulate(PRESETS["medium-rpm"], settings=tiny)


def test_main_turns_a_bug_into_a_message_not_a_traceback(monkeypatch, capsys):
    """The console entry point: an unexpected exception prints one message, exit 1."""
    import enginehealth.cli as cli_mod

    def broken(*args, **kwargs):
        raise ZeroDivisionError("boom")

    monkeypatch.setattr(cli_mod.cli, "main", broken)
    monkeypatch.delenv("ENGINEHEALTH_DEBUG", raising=False)
    with pytest.raises(SystemExit) as info:
        cli_mod.main(["scenarios"])
    assert info.value.code == 1
    err = capsys.readouterr().err
    assert "internal error: ZeroDivisionError: boom" in err and "Traceback" not in err


def test_bad_inference_table_is_refused_by_every_command(runner, tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[inference]\nzone_tabel = 'x'\n")
    for command in (["scenarios"], ["parameters"], ["simulate", "medium-rpm", "--out",
                                                      str(tmp_path / "o")]):
        res = runner.invoke(cli, command + ["--config", str(cfg)])
        assert res.exit_code == 1 and "zone_tabel" in res.output, (command, res.output)
    assert not (tmp_path / "o").exists()
