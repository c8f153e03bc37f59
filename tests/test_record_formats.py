"""The DAQ formats (issue 14, "Data formats"): TDMS, UFF 58, MATLAB v5 / v7.3, HDF5, 24-bit WAV.

Each format is written with its own library (npTDMS, pyuff, scipy.io, h5py), never by
our reader's code, and read back: the record must equal what the same samples give as a
CSV file (the established reader), with the same validation and the same messages
naming the file and the channel. Hostile input is fuzzed per reader with hypothesis.
"""

from __future__ import annotations

import logging
import struct
import tempfile
from pathlib import Path

import h5py
import numpy as np
import pytest
import scipy.io
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from nptdms import ChannelObject, TdmsWriter

from enginehealth.errors import ConfigError, EngineHealthError, InputError
from enginehealth.measurement.formats.common import optional_module
from enginehealth.measurement.formats.hdf5 import write_hdf5_record
from enginehealth.measurement.records import (
    STANDARD_GRAVITY_M_S2,
    expand_record_paths,
    read_record,
)

FS = 2000.0
N = 400
FUZZ = settings(max_examples=40, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


def signals() -> dict[str, np.ndarray]:
    t = np.arange(N) / FS
    return {"piston_accel_g": np.sin(2 * np.pi * 50 * t),
            "crankshaft_velocity_mm_s": 3.0 * np.cos(2 * np.pi * 30 * t),
            "tdc_pulse": (np.arange(N) % 100 < 5).astype(float)}


def write_csv(path: Path, cols: dict[str, np.ndarray]) -> Path:
    t = np.arange(N) / FS
    names = ["time_s", *cols]
    rows = np.column_stack([t, *cols.values()])
    np.savetxt(path, rows, delimiter=",", header=",".join(names), comments="", fmt="%.17g")
    return path


def write_tdms(path: Path, cols: dict[str, np.ndarray], props: dict | None = None) -> Path:
    with TdmsWriter(str(path)) as w:
        w.write_segment([ChannelObject("Vibration", n, v, properties={
            "wf_increment": 1.0 / FS, **(props or {}).get(n, {})}) for n, v in cols.items()])
    return path


def uff_set(name: str, v: np.ndarray, unit: str = "", dt: float = 1.0 / FS) -> dict:
    import pyuff

    return pyuff.prepare_58(
        binary=0, func_type=1, rsp_node=1, rsp_dir=1, ref_node=1, ref_dir=1, id1=name,
        data=v, x=np.arange(v.size) * dt, abscissa_spacing=1, abscissa_inc=dt,
        abscissa_min=0.0, ordinate_axis_units_lab=unit, abscissa_axis_units_lab="s",
        rsp_ent_name="e", ref_ent_name="e", ord_data_type=4, num_pts=v.size,
        abscissa_spec_data_type=17, ordinate_spec_data_type=12, orddenom_spec_data_type=0,
        z_axis_spec_data_type=0)


def write_uff(path: Path, cols: dict[str, np.ndarray], units: dict | None = None) -> Path:
    import pyuff

    pyuff.UFF(str(path)).write_sets([uff_set(n, v, (units or {}).get(n, ""))
                                     for n, v in cols.items()], mode="overwrite")
    return path


def write_mat(path: Path, cols: dict[str, np.ndarray]) -> Path:
    scipy.io.savemat(path, {**cols, "fs_hz": FS, "operator": "A. Engineer"})
    return path


def write_mat73(path: Path, cols: dict[str, np.ndarray]) -> Path:
    """The layout MATLAB's ``save -v7.3`` writes: a 512-byte text header, then HDF5,
    column vectors stored as (1, n) datasets."""
    with h5py.File(path, "w", userblock_size=512) as h5:
        for n, v in cols.items():
            h5.create_dataset(n, data=v.reshape(1, -1))
        h5.create_dataset("fs_hz", data=np.array([[FS]]))
    with path.open("r+b") as fh:
        fh.write(b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: test HDF5 schema 1.00 .")
    return path


def write_h5(path: Path, cols: dict[str, np.ndarray]) -> Path:
    return write_hdf5_record(path, cols, FS, units={"piston_accel_g": "g"})


WRITERS = {"tdms": write_tdms, "uff": write_uff, "mat": write_mat, "mat73": write_mat73,
           "h5": write_h5}
SUFFIX = {"tdms": ".tdms", "uff": ".uff", "mat": ".mat", "mat73": ".mat", "h5": ".h5"}


@pytest.mark.parametrize("fmt", sorted(WRITERS))
def test_each_format_reads_like_the_same_csv(tmp_path, fmt):
    cols = signals()
    ref = read_record(write_csv(tmp_path / "ref.csv", cols))
    rec = read_record(WRITERS[fmt](tmp_path / f"rec{SUFFIX[fmt]}", cols))
    assert rec.fs_hz == pytest.approx(FS, rel=1e-12) and rec.n_samples == N
    got = {c.spec.column: c.values for c in rec.channels}
    want = {c.spec.column: c.values for c in ref.channels}
    assert sorted(got) == sorted(want)
    # ASCII UFF 58 as pyuff writes it keeps 12 significant digits: 5e-12 relative
    # and the CSV reference itself: pandas' default ("high") float parser may land one
    # ulp off the correctly rounded value (seen with pandas 2.1): 1e-15 relative
    rtol = 5e-12 if fmt == "uff" else 1e-15
    for name, values in want.items():
        np.testing.assert_allclose(got[name], values, rtol=rtol, atol=1e-15)
    # g is converted to m/s^2 exactly as for CSV: 1 g = 9.80665 m/s^2 (ISO 80000-3)
    assert np.max(got["piston_accel_g"]) == pytest.approx(
        STANDARD_GRAVITY_M_S2 * np.max(cols["piston_accel_g"]), rel=1e-12)
    assert rec.source_format in ("tdms", "uff58", "mat", "mat-v7.3", "hdf5")


def test_mat_notes_ignored_variables(tmp_path):
    rec = read_record(write_mat(tmp_path / "r.mat", signals()))
    assert any("'operator'" in n and "ignored" in n for n in rec.notes)


def test_channel_map_names_daq_channels(tmp_path):
    cols = signals()
    named = {"Ch 1": cols["piston_accel_g"], "Ch 2": cols["tdc_pulse"],
             "Temperature": np.full(N, 40.0)}
    path = write_tdms(tmp_path / "daq.tdms", named)
    with pytest.raises(InputError, match=r"daq.tdms.*'Vibration/Ch 1'.*channel map"):
        read_record(path)
    cmap = tmp_path / "daq.toml"   # beside the record: found without --channel-map
    cmap.write_text('[channels."Ch 1"]\ncolumn = "piston_accel_g"\nfull_scale = 50.0\n'
                    '[channels."Vibration/Ch 2"]\ncolumn = "tdc_pulse"\n')
    rec = read_record(path)
    assert rec.components == ("piston",)
    assert rec.vibration[0].full_scale == pytest.approx(50.0 * STANDARD_GRAVITY_M_S2)
    assert any("'Vibration/Temperature'" in n and "ignored" in n for n in rec.notes)
    bad = tmp_path / "bad.toml"
    bad.write_text('[channels."Ch 9"]\ncolumn = "piston_accel_g"\n')
    with pytest.raises(InputError, match="names channel 'Ch 9'.*does not hold"):
        read_record(path, channel_map=bad)
    bad.write_text('[channels."Ch 1"]\ncolumn = "pistn_accel_g"\n')
    with pytest.raises(ConfigError, match="did you mean 'piston_accel_g'"):
        read_record(path, channel_map=bad)


def test_stated_unit_must_match_the_column(tmp_path):
    cols = signals()
    path = write_uff(tmp_path / "u.uff", cols, units={"piston_accel_g": "m/s^2"})
    with pytest.raises(InputError, match=r"unit 'm/s\^2'.*'piston_accel_g'.*"
                                         r"map it to piston_accel_m_s2"):
        read_record(path)
    path = write_tdms(tmp_path / "t.tdms", cols,
                      {"crankshaft_velocity_mm_s": {"unit_string": "in/s"}})
    with pytest.raises(InputError, match="unit 'in/s'"):
        read_record(path)
    ok = write_tdms(tmp_path / "ok.tdms", cols, {"piston_accel_g": {"unit_string": "g"}})
    assert read_record(ok).components == ("piston", "crankshaft")


def test_fs_overrides_the_files_time_base_with_a_warning(tmp_path):
    path = write_h5(tmp_path / "r.h5", signals())
    rec = read_record(path, fs_hz=4000.0)
    assert rec.fs_hz == 4000.0
    assert "--fs 4000 Hz overrides" in rec.warnings[0]
    assert read_record(path).warnings == ()


def test_channels_of_different_rates_or_lengths_are_refused(tmp_path):
    cols = signals()
    with TdmsWriter(str(tmp_path / "r.tdms")) as w:
        w.write_segment([
            ChannelObject("g", "piston_accel_g", cols["piston_accel_g"],
                          properties={"wf_increment": 1.0 / FS}),
            ChannelObject("g", "rpm", np.full(N, 1600.0), properties={"wf_increment": 0.1})])
    with pytest.raises(InputError, match="share one sample rate"):
        read_record(tmp_path / "r.tdms")
    write_hdf5_record(tmp_path / "ok.h5", {"piston_accel_g": cols["piston_accel_g"]}, FS)
    with h5py.File(tmp_path / "ok.h5", "a") as h5:
        h5.create_dataset("rpm", data=np.full(N - 1, 1600.0))
    with pytest.raises(InputError, match="differ in length"):
        read_record(tmp_path / "ok.h5")


def test_no_sample_rate_asks_for_fs(tmp_path):
    cols = signals()
    scipy.io.savemat(tmp_path / "r.mat", cols)
    with pytest.raises(InputError, match="time_s.*--fs"):
        read_record(tmp_path / "r.mat")
    assert read_record(tmp_path / "r.mat", fs_hz=FS).n_samples == N


def test_nan_is_refused_or_filled_as_for_csv(tmp_path):
    cols = signals()
    cols["piston_accel_g"] = cols["piston_accel_g"].copy()
    cols["piston_accel_g"][[10, 11]] = np.nan
    path = write_h5(tmp_path / "r.h5", cols)
    with pytest.raises(InputError, match=r"piston_accel_g: 2 missing or non-finite value\(s\) "
                                         r"at rows 11, 12.*--interpolate-gaps"):
        read_record(path)
    rec = read_record(path, interpolate_gaps=True)
    assert np.isfinite(rec.vibration[1].values).all()
    assert any("filled 0 missing sample(s) and 2 non-finite" in n for n in rec.notes)


def test_a_directory_collects_every_format(tmp_path):
    cols = signals()
    for fmt, writer in WRITERS.items():
        writer(tmp_path / f"r_{fmt}{SUFFIX[fmt]}", cols)
    (tmp_path / "notes.txt").write_text("not a record")
    found = expand_record_paths([tmp_path])
    assert sorted(p.suffix for p in found) == [".h5", ".mat", ".mat", ".tdms", ".uff"]


def test_missing_library_names_the_extra():
    with pytest.raises(InputError, match=r"needs the nosuchlib package.*enginehealth\[daq\]"):
        optional_module("nosuchlib_for_enginehealth", "nosuchlib", "XYZ records")


# --------------------------------------------------------------------------------------
# 24-bit WAV
# --------------------------------------------------------------------------------------

def wav24(path: Path, codes: np.ndarray, rate: int = 8000) -> Path:
    frames = b"".join(int(v).to_bytes(3, "little", signed=True) for v in codes)
    fmt = struct.pack("<IHHIIHH", 16, 1, 1, rate, rate * 3, 3, 24)
    path.write_bytes(b"RIFF" + struct.pack("<I", 36 + len(frames)) + b"WAVE" + b"fmt "
                     + fmt + b"data" + struct.pack("<I", len(frames)) + frames)
    return path


def test_24_bit_wav_full_scale_is_2_to_the_23(tmp_path):
    """A 24-bit code k reads as full_scale * k / 2^23 (full scale = 2^23 codes): the
    largest code 2^23 - 1 just below full scale, one code the quantisation step."""
    codes = np.array([0, 1, -1, 2**22, 2**23 - 1, -(2**23)] * 50)
    path = wav24(tmp_path / "r.wav", codes)
    (tmp_path / "r.toml").write_text('[channels.1]\ncolumn = "piston_accel_m_s2"\n'
                                     "full_scale = 50.0\n")
    rec = read_record(path)
    ch = rec.channels[0]
    np.testing.assert_allclose(ch.values, 50.0 * codes / 2**23, rtol=0, atol=1e-12)
    assert ch.step == pytest.approx(50.0 / 2**23)
    assert ch.full_scale == pytest.approx(50.0 * (2**23 - 1) / 2**23)


# --------------------------------------------------------------------------------------
# hostile input, per reader
# --------------------------------------------------------------------------------------

def _read_quietly(path: Path, **kw: object) -> None:
    try:
        read_record(path, **kw)
    except EngineHealthError as exc:
        assert str(path) in str(exc)


@pytest.fixture(scope="module")
def valid_bytes() -> dict[str, bytes]:
    with tempfile.TemporaryDirectory() as d:
        out = {}
        for fmt, writer in WRITERS.items():
            p = writer(Path(d) / f"v{SUFFIX[fmt]}", signals())
            out[fmt] = p.read_bytes()
    return out


@FUZZ
@given(fmt=st.sampled_from(sorted(WRITERS)), cut=st.floats(0.0, 1.0),
       flips=st.lists(st.tuples(st.floats(0.0, 1.0), st.integers(0, 255)), max_size=4))
def test_truncated_or_corrupted_files_give_a_clean_error(valid_bytes, fmt, cut, flips):
    data = bytearray(valid_bytes[fmt][:int(len(valid_bytes[fmt]) * cut)])
    for where, value in flips:
        if data:
            data[min(int(where * len(data)), len(data) - 1)] = value
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / f"x{SUFFIX[fmt]}"
        path.write_bytes(bytes(data))
        _read_quietly(path)


@FUZZ
@given(fmt=st.sampled_from(["tdms", "h5", "mat"]),
       values=st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64),
                       min_size=0, max_size=40),
       name=st.sampled_from(["piston_accel_g", "Piston Accel", "", "piston_accel_g ",
                             "ü/ñ", "rpm", "time_s", "tdc_pulse", "x" * 300]))
def test_odd_values_and_names_give_a_value_or_a_clean_error(fmt, values, name):
    v = np.array(values, dtype=np.float64)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / f"x{SUFFIX[fmt]}"
        key = name or "unnamed"
        if fmt == "tdms":
            with TdmsWriter(str(path)) as w:
                w.write_segment([ChannelObject("g", key, v,
                                               properties={"wf_increment": 1.0 / FS})])
        elif fmt == "h5":
            with h5py.File(path, "w") as h5:
                h5.attrs["fs_hz"] = FS
                h5.create_dataset(key.replace("/", "_"), data=v)
        else:
            if not key.isidentifier():
                key = "piston_accel_g"
            scipy.io.savemat(path, {key: v, "fs_hz": FS})
        try:
            rec = read_record(path)
        except EngineHealthError as exc:
            assert str(path) in str(exc)
            return
        # accepted: nothing lost, every value finite and as written
        assert rec.n_samples == v.size and np.isfinite(rec.channels[0].values).all()


@pytest.mark.parametrize("kind", ["string", "int", "2d", "empty", "bool"])
def test_wrong_types_are_refused_or_read_without_loss(kind):
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "x.h5"
        with h5py.File(path, "w") as h5:
            h5.attrs["fs_hz"] = FS
            data = {"string": np.array([b"a", b"b"]), "int": np.arange(50, dtype=np.int16),
                    "2d": np.ones((20, 3)), "empty": np.zeros(0),
                    "bool": np.arange(50) % 2 == 0}[kind]
            h5.create_dataset("piston_accel_g", data=data)
        try:
            rec = read_record(path)
        except EngineHealthError as exc:
            assert str(path) in str(exc)
            return
        assert kind in ("int", "bool")
        np.testing.assert_allclose(rec.channels[0].values,
                                   STANDARD_GRAVITY_M_S2 * np.asarray(data, dtype=float),
                                   rtol=1e-15)


def test_nptdms_log_lines_become_the_record_s_warnings(tmp_path, capfd):
    """A TDMS file cut short: npTDMS printed "[nptdms.reader WARNING] ..." straight to
    stderr (issue 26 item 20); now its lines are the record's warnings, shown as the
    tool's, and the library's own stderr stays silent."""
    whole = write_tdms(tmp_path / "w.tdms", {"piston_accel_g": np.sin(np.arange(20_000))})
    cut = tmp_path / "cut.tdms"
    cut.write_bytes(whole.read_bytes()[:-1001])
    rec = read_record(cut)
    err = capfd.readouterr().err
    assert "[nptdms" not in err, err
    assert rec.warnings and all(w.startswith(f"{cut}: npTDMS: ") for w in rec.warnings)
    assert any("less data than expected" in w for w in rec.warnings)
    assert logging.getLogger("nptdms.reader").handlers  # npTDMS's own handler is back
