"""The engine's own baseline fingerprint: statistics against signals whose parts are known
by construction, the file's round trip and its loader against every malformed field,
hostile files and arbitrary input (property tests), and the calibration-offset test."""

from __future__ import annotations

import copy
import json
import math
import os
import re
import stat
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from enginehealth import COMPONENTS
from enginehealth.errors import ConfigError, InputError
from enginehealth.inference.diagnosis.fingerprint import (
    MAX_FINGERPRINT_BYTES,
    SENSOR_QUANTITY_UNITS,
    Fingerprint,
    Provenance,
    Sensor,
    fingerprint_from_cycles,
    fingerprint_from_record,
    is_fingerprint,
    level_stats,
    load_fingerprint,
    order_count,
    record_cycles,
    save_fingerprint,
    sensors_from_columns,
)
from enginehealth.inference.diagnosis.fingerprint_comparison import (
    calibration_offset,
    record_levels,
)
from enginehealth.inference.diagnosis.statistics import RECORD_MARGINS, compare_levels
from enginehealth.signals.record import VibrationRecord

S = 240          # samples per cycle (the analysis grid at 1600 rpm)
RPM = 1600.0
FS = S * RPM / 120.0
#: per component: amplitude [mm/s], two tones in periods per 720-degree cycle
TONES = {"piston": (1.2, 8, 21), "crankshaft": (0.9, 4, 14), "camshaft": (0.3, 6, 18),
         "timing_gear": (0.5, 10, 30), "valve_train": (0.7, 12, 36)}
FUZZ = settings(max_examples=150, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
PROV = Provenance(source="logs/commissioning.csv", recorded="2026-03-01",
                  created="2026-03-02T10:00:00+00:00", notes=("75 % load",))


def make_cycles(n: int = 60, seed: int = 0, scatter: float = 0.04, noise: float = 0.05,
                scale: dict[str, float] | None = None,
                components: tuple[str, ...] = COMPONENTS) -> dict[str, np.ndarray]:
    """Cycles ``(n, S)``: two tones times a per-cycle gain ``1 + scatter N(0, 1)`` plus white
    noise of ``noise`` times the amplitude; ``scale[c]`` multiplies everything (a gain)."""
    rng = np.random.default_rng(seed)
    u = np.arange(S) / S
    out = {}
    for c in components:
        a, m1, m2 = TONES[c]
        tone = a * (np.sin(2 * np.pi * m1 * u) + 0.4 * np.sin(2 * np.pi * m2 * u + 1.0))
        g = 1.0 + scatter * rng.standard_normal((n, 1))
        x = g * tone[None, :] + noise * a * rng.standard_normal((n, S))
        out[c] = x * (scale or {}).get(c, 1.0)
    return out


@pytest.fixture(scope="module")
def fp() -> Fingerprint:
    return fingerprint_from_cycles(make_cycles(), RPM, provenance=PROV)


@pytest.fixture(scope="module")
def good_doc(fp) -> dict:
    return fp.to_document()


def _write(tmp_path: Path, doc: object, name: str = "base.json") -> Path:
    path = tmp_path / name
    path.write_text(json.dumps(doc), encoding="utf-8")
    return path


# ---------------------------------------------------------------------------------------
# what a fingerprint holds, against known signals
# ---------------------------------------------------------------------------------------

def test_levels_of_a_tone_with_known_cycle_gains_are_the_closed_forms():
    """A tone of 16 periods per cycle has one whole period per 45-degree sector, so every
    sector RMS of cycle k is g_k A / sqrt 2: mean, sample std and the log statistics
    follow from the gains alone."""
    A, n = 2.0, 12
    g = 1.0 + 0.1 * np.sin(np.arange(n))  # known gains
    u = np.arange(S) / S
    X = g[:, None] * A * np.sin(2 * np.pi * 16 * u)[None, :]
    fp = fingerprint_from_cycles({"piston": X}, RPM)
    lv = fp.components["piston"].levels
    r = g * A / math.sqrt(2)
    assert lv.n_cycles == n and fp.n_cycles == n and fp.samples_per_cycle == S
    assert lv.cycle_rms_mean_mm_s == pytest.approx(r.mean(), rel=1e-12)
    assert lv.cycle_rms_std_mm_s == pytest.approx(r.std(ddof=1), rel=1e-10)
    assert lv.cycle_rms_log_mean == pytest.approx(np.log(r).mean(), rel=1e-12)
    assert lv.cycle_rms_log_std == pytest.approx(np.log(r).std(ddof=1), rel=1e-10)
    np.testing.assert_allclose(lv.sector_mean_mm_s, r.mean(), rtol=1e-12)
    np.testing.assert_allclose(lv.sector_std_mm_s, r.std(ddof=1), rtol=1e-9)
    np.testing.assert_allclose(lv.sector_log_mean, np.log(r).mean(), rtol=1e-12)
    cp = fp.components["piston"]
    np.testing.assert_allclose(cp.sync_average_mm_s, g.mean() * A * np.sin(2 * np.pi * 16 * u),
                               atol=1e-12)
    # 16 periods per 720 deg = engine order 8: the spectrum holds g_mean * A there only
    k = int(np.flatnonzero(fp.orders == 8.0)[0])
    assert cp.order_amplitude_mm_s[k] == pytest.approx(g.mean() * A, rel=1e-12)
    assert np.delete(cp.order_amplitude_mm_s, k).max() < 1e-12


def test_order_spectrum_reads_half_orders_and_stops_at_the_iso_band():
    u = np.arange(S) / S
    x = 0.8 * np.sin(2 * np.pi * 1 * u) + 0.3 * np.cos(2 * np.pi * 15 * u)  # orders 0.5, 7.5
    fp = fingerprint_from_cycles({"camshaft": np.tile(x, (5, 1))}, RPM)
    amp = fp.components["camshaft"].order_amplitude_mm_s
    assert fp.orders[0] == 0.5 and np.all(np.diff(fp.orders) == 0.5)
    assert amp[0] == pytest.approx(0.8, rel=1e-12)
    assert amp[list(fp.orders).index(7.5)] == pytest.approx(0.3, rel=1e-12)
    # 1000 Hz at 1600 rpm is order 37.5; the grid's Nyquist order (S / 4 = 60) is higher
    assert fp.orders[-1] == 37.5
    assert order_count(RPM, 48) == 23  # a coarse grid stops below its Nyquist order 12
    assert order_count(500.0, 2400) == 240  # 1000 Hz at 500 rpm is order 120


def test_sync_levels_are_those_of_the_synchronous_module(fp):
    from enginehealth.inference.diagnosis.synchronous import sync_levels, synchronous_average

    X = make_cycles()["crankshaft"]
    ref = sync_levels(synchronous_average(X.reshape(-1), S))
    got = fp.sync_levels("crankshaft")
    assert got.overall == ref.overall and got.overall_se == ref.overall_se
    np.testing.assert_array_equal(got.sectors, ref.sectors)
    np.testing.assert_array_equal(got.sectors_se, ref.sectors_se)
    assert got.n_cycles == 60
    with pytest.raises(InputError, match="no 'turbo'"):
        fp.sync_levels("turbo")


def test_a_later_healthy_record_passes_the_statistics_against_the_fingerprint(fp):
    """Fresh cycles of the same engine (another seed) against the fingerprint: no flag."""
    from enginehealth.inference.diagnosis.synchronous import sync_levels, synchronous_average

    later = make_cycles(seed=11)
    for c in COMPONENTS:
        lv = sync_levels(synchronous_average(later[c].reshape(-1), S))
        verdict = compare_levels(lv, fp.sync_levels(c), c, margins=RECORD_MARGINS)
        assert not verdict.flag, verdict.explanation


# ---------------------------------------------------------------------------------------
# the record view
# ---------------------------------------------------------------------------------------

def test_to_record_repeats_the_average_cycle_on_the_same_grid(fp):
    rec = fp.to_record(RPM, FS, 7, name="base")
    assert isinstance(rec, VibrationRecord) and rec.periodic and rec.name == "base"
    assert rec.components == COMPONENTS and rec.n_samples == 7 * S
    assert rec.samples_per_cycle == S and rec.n_cycles == pytest.approx(7.0)
    np.testing.assert_allclose(rec.crank_deg[:3], [0.0, 3.0, 6.0])
    np.testing.assert_array_equal(rec.velocity_mm_s["piston"],
                                  np.tile(fp.components["piston"].sync_average_mm_s, 7))
    assert rec.provenance["source"] == "fingerprint"
    assert rec.provenance["path"] == PROV.source


def test_to_record_resamples_the_cycle_exactly_to_another_grid():
    """A band-limited cycle on 240 samples shown on 256 (another speed, another grid) is
    the same tone sampled at the new crank angles."""
    u = np.arange(S) / S
    tone = lambda v: 1.3 * np.sin(2 * np.pi * 9 * v + 0.2) + 0.5 * np.cos(2 * np.pi * 40 * v)  # noqa: E731
    fp = fingerprint_from_cycles({"timing_gear": np.tile(tone(u), (4, 1))}, RPM)
    rpm2 = 1620.0
    rec = fp.to_record(rpm2, 256 * rpm2 / 120.0, 3)
    v = np.arange(3 * 256) / 256
    np.testing.assert_allclose(rec.velocity_mm_s["timing_gear"], tone(v), atol=1e-12)
    np.testing.assert_allclose(rec.crank_deg, (np.arange(3 * 256) % 256) * 720.0 / 256)


@pytest.mark.parametrize(("args", "msg"), [
    ((1800.0, 240 * 1800 / 120, 5), r"1600 rpm, the record runs at 1800 rpm \(12.5% apart"),
    ((1600.0, 3201.0, 5), "240.075 samples per cycle"),
    ((1600.0, 3200.0, 0), "n_cycles must be an integer >= 1"),
    ((float("nan"), 3200.0, 5), "speed must be a finite number"),
    ((1600.0, -1.0, 5), "sample rate must be a finite number"),
])
def test_to_record_refuses_bad_grids(fp, args, msg):
    with pytest.raises(InputError, match=msg):
        fp.to_record(*args)


def test_fingerprint_from_a_record_equals_the_one_from_its_cycles():
    cyc = make_cycles(n=10, components=("piston", "valve_train"))
    n = 10 * S
    rec = VibrationRecord(name="healthy", rpm=RPM, fs_hz=FS,
                          crank_deg=(np.arange(n) % S) * 3.0,
                          velocity_mm_s={c: x.reshape(-1) for c, x in cyc.items()},
                          provenance={"path": "healthy.csv"})
    got = fingerprint_from_record(rec)
    want = fingerprint_from_cycles(cyc, RPM, provenance=Provenance(source="healthy.csv"))
    assert got == want
    for c, x in record_cycles(rec).items():
        np.testing.assert_array_equal(x, cyc[c])
    shifted = VibrationRecord(name="late", rpm=RPM, fs_hz=FS, crank_deg=(np.arange(n) % S) * 3.0
                              + 90.0, velocity_mm_s={"piston": cyc["piston"].reshape(-1)})
    with pytest.raises(InputError, match="crank angle 90 deg"):
        fingerprint_from_record(shifted)


def test_sensors_from_record_columns():
    got = sensors_from_columns({"piston": "piston_accel_g", "camshaft": "camshaft_velocity_mm_s"},
                               {"piston": "block, thrust side, stud"})
    assert got["piston"] == Sensor("piston_accel_g", "accel", "g", "block, thrust side, stud")
    assert got["camshaft"] == Sensor("camshaft_velocity_mm_s", "velocity", "mm_s", "")
    with pytest.raises(InputError, match="'piston_accel_mm_s' is not piston_<quantity>_<unit>"):
        sensors_from_columns({"piston": "piston_accel_mm_s"})


def test_sensor_units_are_those_of_the_record_reader():
    from enginehealth.measurement.records import QUANTITY_UNITS

    assert SENSOR_QUANTITY_UNITS == QUANTITY_UNITS


@pytest.mark.parametrize(("change", "msg"), [
    ({"cycles": {"turbo": np.zeros((5, S))}}, r"unknown component\(s\) \['turbo'\]"),
    ({"cycles": {"piston": np.zeros((5, S)), "camshaft": np.zeros((5, 2 * S))}},
     "one shape"),
    ({"cycles": {"piston": np.zeros((2, S))}}, "2 cycles; a fingerprint needs at least 3"),
    ({"cycles": {"piston": np.zeros((5, 250))}}, "not a positive multiple of 16"),
    ({"cycles": {"piston": np.full((5, S), np.nan)}}, "not finite"),
    ({"rpm": 26.7}, r"speed 26.7 rpm is outside 100..5000"),
    ({"cycles": {"piston": np.zeros((5, 32))}}, "too coarse for the ISO band"),
    ({"sensors": {"crankshaft": Sensor("x", "velocity", "mm_s")}}, "sensors must be given"),
    ({"sensors": {"piston": Sensor("piston_accel_g", "accel", "mm_s")}},
     "'mm_s' is not a unit of accel"),
    ({"provenance": Provenance(created="last Tuesday")}, "not an ISO 8601"),
])
def test_fingerprint_from_cycles_refuses_bad_input(change, msg):
    kw = {"cycles": {"piston": make_cycles(n=5)["piston"]}, "rpm": RPM, **change}
    with pytest.raises(InputError, match=msg):
        fingerprint_from_cycles(kw.pop("cycles"), kw.pop("rpm"), **kw)


# ---------------------------------------------------------------------------------------
# the file: round trip and determinism
# ---------------------------------------------------------------------------------------

def test_round_trip_is_equal_and_bytes_are_deterministic(fp, tmp_path):
    a, b, c = tmp_path / "a.json", tmp_path / "b.json", tmp_path / "c.json"
    save_fingerprint(fp, a)
    again = fingerprint_from_cycles(make_cycles(), RPM, provenance=PROV)  # made anew
    save_fingerprint(again, b)
    back = load_fingerprint(a)
    save_fingerprint(back, c)
    assert a.read_bytes() == b.read_bytes() == c.read_bytes()
    assert back == fp and back is not fp
    assert back.provenance == PROV and back.sensors == fp.sensors
    for comp in COMPONENTS:
        x, y = fp.components[comp], back.components[comp]
        np.testing.assert_array_equal(x.sync_average_mm_s, y.sync_average_mm_s)  # exact
        np.testing.assert_array_equal(x.levels.sector_log_std, y.levels.sector_log_std)
        assert x.levels.cycle_rms_log_mean == y.levels.cycle_rms_log_mean
    doc = json.loads(a.read_text(encoding="utf-8"))  # plain JSON, self-describing
    assert doc["format"] == "enginehealth-fingerprint" and doc["version"] == 1
    assert "mm/s" in doc["units"]["sector_mean_mm_s"]
    assert len(doc["components"]["piston"]["sync_average_mm_s"]) == S
    assert max(len(line) for line in a.read_text().splitlines()) < 200  # diffable lines


def test_a_changed_fingerprint_is_not_equal(fp):
    other = fingerprint_from_cycles(make_cycles(seed=1), RPM, provenance=PROV)
    assert other != fp
    assert fp != "not a fingerprint"


def test_save_is_atomic_and_refuses_what_it_cannot_replace(fp, tmp_path):
    path = tmp_path / "base.json"
    path.write_text("old")
    save_fingerprint(fp, path)
    assert load_fingerprint(path) == fp
    assert sorted(p.name for p in tmp_path.iterdir()) == ["base.json"]  # no temp left
    with pytest.raises(ConfigError, match="is a directory"):
        save_fingerprint(fp, tmp_path)
    with pytest.raises(ConfigError, match="does not exist"):
        save_fingerprint(fp, tmp_path / "missing" / "base.json")


def test_save_refuses_a_fingerprint_that_would_not_load(fp, tmp_path):
    import dataclasses

    bad = dataclasses.replace(fp, rpm=10.0)
    with pytest.raises(InputError, match="fingerprint to save: rpm: 10.0 is outside"):
        save_fingerprint(bad, tmp_path / "x.json")
    assert not (tmp_path / "x.json").exists()


# ---------------------------------------------------------------------------------------
# the loader: every malformed field names its key path
# ---------------------------------------------------------------------------------------

def _set(doc: dict, path: tuple, value: object) -> dict:
    doc = copy.deepcopy(doc)
    node = doc
    for k in path[:-1]:
        node = node[k]
    if value is _DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return doc


_DELETE = object()
P = ("components", "piston")

MALFORMED = [
    (("format",), "enginehealth-output/1", "format: 'enginehealth-output/1' is not "
                                           "'enginehealth-fingerprint'"),
    (("format",), _DELETE, "format: missing is not 'enginehealth-fingerprint'"),
    (("version",), 2, "version: 2 is not supported (this enginehealth reads version 1)"),
    (("version",), "1", "version: '1' is not supported"),
    (("version",), True, "version: True is not supported"),
    (("version",), 1.0, "version: 1.0 is not supported"),
    (("rpm",), _DELETE, ": missing key 'rpm'"),
    (("colour",), "red", "unknown key 'colour'"),
    (("rpm",), 26.7, "rpm: 26.7 is outside 100..5000 rev/min"),
    (("rpm",), "1600", "rpm: expected a number, got text '1600'"),
    (("rpm",), None, "rpm: expected a number, got null"),
    (("samples_per_cycle",), 250, "samples_per_cycle: 250 is not a multiple of 16"),
    (("samples_per_cycle",), 240.0, "samples_per_cycle: expected a whole number"),
    (("samples_per_cycle",), 64, "samples_per_cycle: 64 samples per cycle at 1600 rpm is "
                                 "853.333 Hz, too coarse"),
    (("samples_per_cycle",), 1 << 20, "samples_per_cycle: 1048576 is outside 16..65536"),
    (("n_cycles",), 2, "n_cycles: 2 is outside 3..1000000000"),
    (("n_cycles",), -5, "n_cycles: -5 is outside"),
    (("n_sectors",), 8, "n_sectors: 8 is outside 16..16"),
    (("units", "sector_mean_mm_s"), "in/s", "units.sector_mean_mm_s: 'in/s' is not "
                                            "'mm/s, mean"),
    (("units",), [], "units: expected an object, got an array"),
    (("provenance", "created"), "last Tuesday", "provenance.created: 'last Tuesday' is not "
                                                "an ISO 8601"),
    (("provenance", "created"), 5, "provenance.created: expected text or null"),
    (("provenance", "notes"), "x", "provenance.notes: expected an array of text"),
    (("provenance", "notes"), ["ok", 3], "provenance.notes[1]: expected text"),
    (("provenance", "source"), "x" * 5000, "provenance.source: text of 5000 characters"),
    (("provenance", "tool_version"), _DELETE, "provenance: missing key 'tool_version'"),
    (("sensors", "piston"), _DELETE, "sensors: missing key 'piston'"),
    (("sensors", "piston", "quantity"), "displacement", "sensors.piston.quantity: "
                                                        "'displacement' is not one of"),
    (("sensors", "piston", "unit"), "g", "sensors.piston.unit: 'g' is not a unit of velocity"),
    (("sensors", "piston", "column"), "", "sensors.piston.column: is empty"),
    (("sensors", "piston", "serial"), "A1", "sensors.piston: unknown key 'serial'"),
    (("components",), {}, "components: holds no component"),
    (("components", "turbo"), {}, "components: unknown component 'turbo'"),
    (P + ("sector_mean_mm_s", 3), -1.0, "components.piston.sector_mean_mm_s[3]: -1.0 is "
                                        "negative"),
    (P + ("sync_rms_mm_s",), -0.5, "components.piston.sync_rms_mm_s: -0.5 is negative"),
    (P + ("cycle_rms_log_std",), -0.1, "components.piston.cycle_rms_log_std: -0.1 is negative"),
    (P + ("order_amplitude_mm_s", 0), -1e-3, "components.piston.order_amplitude_mm_s[0]: "
                                             "-0.001 is negative"),
    (P + ("sector_std_mm_s", 15), "0.1", "components.piston.sector_std_mm_s[15]: expected "
                                         "a number, got text"),
    (P + ("sector_std_mm_s", 2), True, "components.piston.sector_std_mm_s[2]: expected a "
                                       "number, got true/false"),
    (P + ("sector_std_mm_s", 2), 10**400, "components.piston.sector_std_mm_s[2]: 1000"),
    (P + ("sector_std_mm_s",), [0.1] * 15, "components.piston.sector_std_mm_s: 15 values, "
                                           "expected 16"),
    (P + ("sync_average_mm_s",), [0.0] * (S - 1), "components.piston.sync_average_mm_s: "
                                                  "239 values, expected 240"),
    (P + ("order_amplitude_mm_s",), [0.0] * 76, "components.piston.order_amplitude_mm_s: "
                                                "76 values, expected 75"),
    (P + ("sync_average_mm_s",), {"0": 1.0}, "components.piston.sync_average_mm_s: expected "
                                             "an array of 240 numbers, got an object"),
    (P + ("background_rms_mm_s",), _DELETE, "components.piston: missing key "
                                            "'background_rms_mm_s'"),
    (P + ("phase_deg",), 0.0, "components.piston: unknown key 'phase_deg'"),
    (P, [], "components.piston: expected an object, got an array"),
]


@pytest.mark.parametrize(("path", "value", "msg"), MALFORMED,
                         ids=[".".join(map(str, m[0])) + f"={m[1]!r:.20}" for m in MALFORMED])
def test_every_malformed_field_is_refused_naming_file_and_key_path(good_doc, tmp_path, path,
                                                                   value, msg):
    f = _write(tmp_path, _set(good_doc, path, value))
    with pytest.raises(InputError) as err:
        load_fingerprint(f)
    text = str(err.value)
    assert text.startswith(f"{f}: "), text
    assert msg in text, text


def test_nan_and_infinite_numbers_are_refused_naming_the_key(good_doc, tmp_path):
    for token, shown in (("NaN", "nan"), ("Infinity", "inf"), ("-1e999", "-inf")):
        text = json.dumps(_set(good_doc, P + ("sector_log_mean", 5), 123.25))
        f = tmp_path / "base.json"
        f.write_text(text.replace("123.25", token, 1))
        with pytest.raises(InputError, match=rf"sector_log_mean\[5\]: {shown} is not finite"):
            load_fingerprint(f)


def test_log_levels_may_be_negative_and_components_may_be_a_subset(good_doc, tmp_path):
    doc = _set(good_doc, P + ("sector_log_mean", 0), -7.5)  # ln of 0.55 um/s
    for c in ("camshaft", "timing_gear"):
        doc = _set(_set(doc, ("components", c), _DELETE), ("sensors", c), _DELETE)
    fp = load_fingerprint(_write(tmp_path, doc))
    assert fp.component_names == ("piston", "crankshaft", "valve_train")
    assert fp.components["piston"].levels.sector_log_mean[0] == -7.5


def test_components_out_of_order_and_duplicate_keys_are_refused(good_doc, tmp_path):
    doc = copy.deepcopy(good_doc)
    doc["components"] = dict(reversed(list(doc["components"].items())))
    with pytest.raises(InputError, match="components must be in the order piston, crankshaft"):
        load_fingerprint(_write(tmp_path, doc))
    text = json.dumps(good_doc).replace('"rpm": 1600.0', '"rpm": 1600.0, "rpm": 1000.0', 1)
    f = tmp_path / "dup.json"
    f.write_text(text)
    with pytest.raises(InputError, match="key 'rpm' appears twice"):
        load_fingerprint(f)


# ---------------------------------------------------------------------------------------
# hostile files
# ---------------------------------------------------------------------------------------

def test_truncated_garbage_and_non_utf8_files_are_refused(fp, tmp_path):
    good = tmp_path / "good.json"
    save_fingerprint(fp, good)
    raw = good.read_bytes()
    cases = {"cut.json": (raw[: len(raw) // 2], "not valid JSON"),
             "zeros.json": (raw[:1000] + b"\0" * 4096, "not valid JSON"),
             "empty.json": (b"", "not valid JSON"),
             "garbage.json": (bytes(range(256)) * 8, "not UTF-8 text"),
             "array.json": (b"[1, 2, 3]", "expected a JSON object, got an array"),
             "deep.json": (b"[" * 100_000 + b"]" * 100_000, "nested too deeply")}
    for name, (content, msg) in cases.items():
        f = tmp_path / name
        f.write_bytes(content)
        with pytest.raises(InputError, match=msg) as err:
            load_fingerprint(f)
        assert str(err.value).startswith(str(f)), name


def test_a_huge_file_is_refused_before_it_is_parsed(tmp_path):
    f = tmp_path / "huge.json"
    with open(f, "wb") as fh:  # sparse: no disk used
        fh.truncate(MAX_FINGERPRINT_BYTES + 1)
    with pytest.raises(InputError, match="larger than 64 MiB"):
        load_fingerprint(f)


def test_non_regular_files_are_refused_without_blocking(tmp_path):
    fifo = tmp_path / "pipe.json"
    os.mkfifo(fifo)
    for path, kind in ((tmp_path, "a directory"), (fifo, "a FIFO"),
                       (Path("/dev/zero"), "a character device")):
        with pytest.raises(InputError, match=f"it is {kind}"):
            load_fingerprint(path)
        assert not is_fingerprint(path)
    with pytest.raises(InputError, match="cannot read fingerprint"):
        load_fingerprint(tmp_path / "missing.json")


def test_an_unreadable_file_is_refused(fp, tmp_path):
    if os.geteuid() == 0:
        pytest.skip("root reads any file")
    f = tmp_path / "secret.json"
    save_fingerprint(fp, f)
    f.chmod(0)
    try:
        with pytest.raises(InputError, match="cannot read fingerprint"):
            load_fingerprint(f)
        assert not is_fingerprint(f)
    finally:
        f.chmod(stat.S_IRUSR | stat.S_IWUSR)


def test_is_fingerprint_tells_a_fingerprint_from_a_record(fp, tmp_path):
    f = tmp_path / "base.json"
    save_fingerprint(fp, f)
    assert is_fingerprint(f)
    bom = tmp_path / "bom.json"
    bom.write_bytes(b"\xef\xbb\xbf \n\t{\"format\": 1}")
    assert is_fingerprint(bom)  # meant as one; load_fingerprint says what is wrong
    csv = tmp_path / "run1.csv"
    csv.write_text("time_s,piston_accel_m_s2\n0,1\n")
    wav = tmp_path / "run1.wav"
    wav.write_bytes(b"RIFF\x24\0\0\0WAVEfmt ")
    assert not is_fingerprint(csv) and not is_fingerprint(wav)
    assert not is_fingerprint(tmp_path / "missing.json")
    empty = tmp_path / "empty"
    empty.write_bytes(b"")
    assert not is_fingerprint(empty)


# ---------------------------------------------------------------------------------------
# property tests: anything in -> a Fingerprint or an InputError, nothing else
# ---------------------------------------------------------------------------------------

_json_leaves = (st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True)
                | st.text(max_size=20))
_json_values = st.recursive(
    _json_leaves,
    lambda inner: st.lists(inner, max_size=6) | st.dictionaries(st.text(max_size=10), inner,
                                                                max_size=6),
    max_leaves=30)


def _load_or_input_error(path: Path) -> None:
    try:
        got = load_fingerprint(path)
    except InputError as exc:
        assert str(exc).startswith(str(path))
        return
    assert isinstance(got, Fingerprint)


@FUZZ
@given(content=st.binary(max_size=3000))
def test_arbitrary_bytes_give_an_input_error(tmp_path, content):
    f = tmp_path / "fuzz.json"
    f.write_bytes(content)
    _load_or_input_error(f)
    is_fingerprint(f)  # never raises


@FUZZ
@given(value=_json_values)
def test_arbitrary_json_documents_give_an_input_error(tmp_path, value):
    f = tmp_path / "fuzz.json"
    f.write_text(json.dumps(value))
    _load_or_input_error(f)


def _leaf_paths(node: object, prefix: tuple = ()) -> list[tuple]:
    if isinstance(node, dict):
        return [prefix] + [p for k, v in node.items() for p in _leaf_paths(v, prefix + (k,))]
    if isinstance(node, list):
        return [prefix] + [p for i, v in enumerate(node[:3]) for p in _leaf_paths(v, prefix + (i,))]
    return [prefix]


@settings(FUZZ, max_examples=300)
@given(data=st.data())
def test_any_field_of_a_valid_file_replaced_by_any_json_value(good_doc, tmp_path, data):
    """Deep mutations: a valid document with one field (at any depth) replaced by an
    arbitrary JSON value or deleted is a Fingerprint or an InputError."""
    paths = [p for p in _leaf_paths(good_doc) if p]
    path = data.draw(st.sampled_from(paths))
    value = data.draw(st.one_of(_json_leaves, _json_values, st.just(_DELETE)))
    doc = _set(good_doc, path, value)
    f = tmp_path / "fuzz.json"
    f.write_text(json.dumps(doc, allow_nan=True))
    _load_or_input_error(f)


@FUZZ
@given(x=st.floats(allow_nan=True, allow_infinity=True) | st.integers(-10**30, 10**30))
def test_an_edge_number_in_a_level_is_accepted_exactly_when_finite_and_non_negative(
        good_doc, tmp_path, x):
    f = tmp_path / "fuzz.json"
    f.write_text(json.dumps(_set(good_doc, P + ("sector_mean_mm_s", 7), x)))
    ok = math.isfinite(float(x)) and float(x) >= 0.0
    if ok:
        assert load_fingerprint(f).components["piston"].levels.sector_mean_mm_s[7] == float(x)
    else:
        with pytest.raises(InputError, match=r"components\.piston\.sector_mean_mm_s\[7\]: "):
            load_fingerprint(f)


# ---------------------------------------------------------------------------------------
# calibration offset
# ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("gain", [0.7, 1.4])
def test_a_uniform_gain_on_every_channel_is_a_calibration_difference(fp, gain):
    later = make_cycles(seed=5, scale=dict.fromkeys(COMPONENTS, gain))
    factor, uniform, text = calibration_offset({c: level_stats(x) for c, x in later.items()}, fp)
    assert uniform, text
    assert factor == pytest.approx(gain, rel=0.02)
    assert "calibration difference" in text and f"x{gain:.2f}" in text


def test_the_same_engine_again_is_uniform_with_factor_one(fp):
    later = make_cycles(seed=6)
    factor, uniform, text = calibration_offset({c: level_stats(x) for c, x in later.items()}, fp)
    assert uniform and factor == pytest.approx(1.0, rel=0.02)
    assert "levels match the fingerprint" in text


def test_a_rise_on_one_channel_is_not_a_calibration(fp):
    later = make_cycles(seed=7, scale={"piston": 2.0})
    factor, uniform, text = calibration_offset({c: level_stats(x) for c, x in later.items()}, fp)
    assert not uniform
    assert re.search(r"not a uniform offset: piston x(1\.9\d|2\.0\d) against", text), text
    assert "level change of the piston" in text and factor < 1.2


def test_a_shape_change_at_equal_overall_level_is_not_a_calibration(fp):
    """The crankshaft's 135-180 deg sector doubled and the others lowered so that the cycle
    power, hence the overall level, is unchanged (its tones spread power evenly enough)."""
    later = make_cycles(seed=8)
    x = later["crankshaft"].copy()
    sec = x.reshape(x.shape[0], 16, S // 16)
    p = np.mean(sec**2, axis=(0, 2))  # power per sector
    c = math.sqrt((p.sum() - 4.0 * p[3]) / (p.sum() - p[3]))
    sec *= c
    sec[:, 3, :] *= 2.0 / c
    levels = {k: level_stats(v) for k, v in later.items()}
    levels["crankshaft"] = level_stats(x)
    before = level_stats(make_cycles(seed=8)["crankshaft"]).cycle_rms_mean_mm_s
    assert levels["crankshaft"].cycle_rms_mean_mm_s == pytest.approx(before, rel=0.01)
    factor, uniform, text = calibration_offset(levels, fp)
    assert not uniform
    assert "crankshaft's crank-angle shape changed (sector 135-180 deg x1.9" in text \
        or "crankshaft's crank-angle shape changed (sector 135-180 deg x2.0" in text, text


def test_one_channel_alone_is_never_called_a_calibration(fp):
    later = make_cycles(seed=9, scale={"piston": 0.7}, components=("piston",))
    factor, uniform, text = calibration_offset({"piston": level_stats(later["piston"])}, fp)
    assert not uniform and factor == pytest.approx(0.7, rel=0.02)
    assert "one channel only" in text


def test_calibration_from_a_record_and_its_errors(fp):
    rec = fp.to_record(RPM, FS, 5)
    factor, uniform, _ = calibration_offset(record_levels(rec), fp)
    assert uniform and factor == pytest.approx(1.0, rel=0.02)
    with pytest.raises(InputError, match="no component in common"):
        calibration_offset({}, fp)
    silent = {c: level_stats(np.zeros((5, S))) for c in COMPONENTS}
    with pytest.raises(InputError, match="piston: the record is silent"):
        calibration_offset(silent, fp)


def test_the_models_faults_are_not_calibration_differences_and_a_gain_is():
    """On the model's engine at 1600 rpm (analysis grid): the piston fault (local, x2 on the
    piston) and the crankshaft fault (spread unevenly, x1.1-1.5) are level changes; the
    healthy engine read through a 0.7 gain on every channel is a calibration difference."""
    from enginehealth.measurement.processing import analysis_samples_per_cycle, resample_periodic
    from enginehealth.model.runtime import Runtime
    from enginehealth.model.scenarios import PRESETS
    from enginehealth.model.simulate import simulate

    runtime = Runtime()
    s = analysis_samples_per_cycle(RPM)

    def record(name: str, gain: float = 1.0) -> VibrationRecord:
        r = simulate(PRESETS[name], runtime=runtime)
        n = int(round(r.t_s.size * s / 2400))
        v = {c: gain * resample_periodic(r.velocity_mm_s[c], n, r.fs_hz, RPM) for c in COMPONENTS}
        return VibrationRecord(name, RPM, s * RPM / 120.0, (np.arange(n) % s) * 720.0 / s, v,
                               True)

    base = fingerprint_from_record(record("medium-rpm"))
    piston = calibration_offset(record_levels(record("piston-fault")), base)
    crank = calibration_offset(record_levels(record("crankshaft-fault")), base)
    gain = calibration_offset(record_levels(record("medium-rpm", 0.7)), base)
    assert not piston.uniform and "level change of the piston" in piston.explanation
    assert not crank.uniform and "level change of the crankshaft" in crank.explanation
    assert gain.uniform and gain.factor == pytest.approx(0.7, rel=1e-6)


def test_a_json_array_is_judged_as_a_fingerprint_not_as_a_csv_header(tmp_path):
    """Issue 26 item 18: a baseline '[1,2,3]' was read as a CSV record ("unknown column
    '[1'"); JSON (or a *.json name) is a fingerprint, and the loader says what is wrong."""
    for name, text in (("arr.txt", "[1,2,3]"), ("arr.json", " \n[1,2,3]"),
                       ("notjson.json", "time_s,piston_accel_m_s2\n")):
        path = tmp_path / name
        path.write_text(text)
        assert is_fingerprint(path)
        with pytest.raises(InputError, match=re.escape(str(path))) as err:
            load_fingerprint(path)
        assert "unknown column" not in str(err.value)


def test_a_byte_order_mark_before_a_fingerprint_is_read(fp, tmp_path):
    """Item 18: a BOM (Notepad's UTF-8) made a valid fingerprint 'not valid JSON'."""
    plain = save_fingerprint(fp, tmp_path / "base.json")
    bom = tmp_path / "bom.json"
    bom.write_bytes(b"\xef\xbb\xbf" + plain.read_bytes())
    assert load_fingerprint(bom) == load_fingerprint(plain)


# --------------------------------------------------------------------------------------
# levels that contradict the file's own average; a silent baseline (issue 26 item 18)
# --------------------------------------------------------------------------------------

@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(factor=st.floats(1e-300, 1e300).filter(lambda f: abs(f - 1.0) > 1e-3),
       field=st.sampled_from(["sync_rms_mm_s", "sector_sync_rms_mm_s"]),
       sector=st.integers(0, 15))
def test_a_level_inconsistent_with_the_file_s_own_average_is_refused(good_doc, tmp_path,
                                                                     factor, field, sector):
    """sync_rms_mm_s = 1e308 was accepted, though the file's own average and background
    give its level; now any stored level off from them is refused, naming the key."""
    comp = good_doc["components"]["piston"]
    if field == "sync_rms_mm_s":
        doc = _set(good_doc, P + (field,), comp[field] * factor)
        key = f"components.piston.{field}: "
    else:
        doc = _set(good_doc, P + (field, sector), comp[field][sector] * factor)
        key = f"components.piston.{field}[{sector}]: "
    f = _write(tmp_path, doc)
    with pytest.raises(InputError) as err:
        load_fingerprint(f)
    assert str(err.value).startswith(f"{f}: {key}") and "own average" in str(err.value)


def test_a_silent_fingerprint_is_refused_naming_its_file(good_doc, tmp_path):
    """An all-zero baseline said only "statistics: piston: the baseline is silent", at
    the first comparison; now its loading says which file."""
    comp = copy.deepcopy(good_doc["components"]["piston"])
    for k, v in comp.items():
        comp[k] = [0.0] * len(v) if isinstance(v, list) else 0.0
    f = _write(tmp_path, _set(good_doc, P, comp))
    with pytest.raises(InputError, match=rf"^{re.escape(str(f))}: components.piston."
                                         r"sync_rms_mm_s: 0 mm/s: the baseline is silent"):
        load_fingerprint(f)


def test_the_written_fingerprint_is_consistent_after_its_round_trip(fp, tmp_path):
    f = _write(tmp_path, fp.to_document())
    got = load_fingerprint(f)
    assert got.components["piston"].sync_rms_mm_s == fp.components["piston"].sync_rms_mm_s
