"""Hostile input for the record readers and the TOML readers.

Regression cases of the hostile-input issue (items 7, 14, 18) and property-based tests:
arbitrary bytes and edge-case numbers give a correct value or a clean package error
that names the file, never another exception, never unbounded memory or a block.
"""

from __future__ import annotations

import math
import os
import struct
import tempfile
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from enginehealth.config import MAX_TOML_BYTES, load_toml, parse_toml_file
from enginehealth.errors import ConfigError, EngineHealthError, InputError
from enginehealth.measurement.records import (
    MAX_LINE_BYTES,
    load_channel_map,
    parse_channel_map,
    read_csv_record,
    read_record,
    read_wav_record,
)
from enginehealth.measurement.validate import MAX_ABS_VALUE, MAX_SAMPLE_RATE_HZ

FS = 8000.0
MAP = '[channels.1]\ncolumn = "piston_accel_m_s2"\nfull_scale = 50.0\n'
FUZZ = settings(max_examples=150, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow])


def _wav_bytes(channels: int, bits: int, data: bytes, rate: int = 8000, tag: int = 1,
               block_align: int | None = None) -> bytes:
    """A RIFF/WAVE file built by hand (so that its header can be anything)."""
    align = channels * bits // 8 if block_align is None else block_align
    fmt = struct.pack("<HHIIHH", tag, channels, rate, (rate * align) % 2**32, align, bits)
    body = b"WAVE" + b"fmt " + struct.pack("<I", 16) + fmt + b"data" \
        + struct.pack("<I", len(data)) + data
    return b"RIFF" + struct.pack("<I", len(body)) + body


def _pcm24(values: np.ndarray) -> bytes:
    """Little-endian signed 24-bit samples, packed in 3 bytes each."""
    v = values.astype("<i4")
    return v.view(np.uint8).reshape(-1, 4)[:, :3].tobytes()


# ---------------------------------------------------------------------------------------
# item 7: no newline, zero-filled files
# ---------------------------------------------------------------------------------------

def test_a_csv_without_newlines_is_refused_early_with_bounded_memory(tmp_path):
    """A preallocated logger file with no newline (item 7) is refused at the line that is
    too long, after reading about one line limit, not the whole 8 MB file."""
    path = tmp_path / "prealloc.csv"
    path.write_bytes(b"time_s,piston_accel_m_s2\n0,1\n0.000125,2\n" + b"7" * (8 << 20))
    tracemalloc.start()
    try:
        with pytest.raises(InputError) as err:
            read_record(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    msg = str(err.value)
    assert str(path) in msg and "line 4 is longer than 65536 bytes" in msg
    assert peak < 8 << 20  # the 8 MB line was never held whole


@pytest.mark.parametrize("tail", [b"\0" * 100, b"\0" * (3 * MAX_LINE_BYTES)])
def test_a_zero_filled_tail_is_refused_naming_the_line(tmp_path, tail):
    """A power loss leaves a zero-filled tail after the last whole line."""
    path = tmp_path / "cut.csv"
    path.write_bytes(b"time_s,piston_accel_m_s2\n0,1\n0.000125,2\n" + tail)
    with pytest.raises(InputError, match=r"cut\.csv: .*NUL byte in line 4"):
        read_record(path)


@pytest.mark.parametrize("content", [b"\0" * 4096, b"a" * (MAX_LINE_BYTES + 10),
                                     b"x" * (200 << 10) + b"\n0\n"])
def test_all_nul_or_huge_header_is_a_clean_error(tmp_path, content):
    """Item 14: an all-NUL file or a >128 KB header line was 'internal error: field
    larger than field limit'."""
    path = tmp_path / "h.csv"
    path.write_bytes(content)
    with pytest.raises(InputError, match=r"h\.csv: .*line 1"):
        read_record(path)


def test_a_line_at_the_limit_is_read_and_one_past_it_refused(tmp_path):
    """The limit is exact: padding a row to MAX_LINE_BYTES (newline excluded) still
    reads, one byte more does not."""
    head = b"time_s,piston_accel_m_s2\n0,1\n"
    pad = b" " * (MAX_LINE_BYTES - len(b"0.000125,2"))
    ok = tmp_path / "ok.csv"
    ok.write_bytes(head + pad + b"0.000125,2\n0.00025,3\n")
    assert read_csv_record(ok).channels[0].values.tolist() == [1.0, 2.0, 3.0]
    bad = tmp_path / "bad.csv"
    bad.write_bytes(head + b" " + pad + b"0.000125,2\n0.00025,3\n")
    with pytest.raises(InputError, match="line 3 is longer"):
        read_csv_record(bad)


def test_rows_that_average_too_long_are_refused_per_block(tmp_path):
    """Memory per block is bounded: short-chunked reading of padded rows is refused by
    the block budget, not by the line limit (each line is under it)."""
    rows = "".join(f"{i / FS:.9f},{i}{' ' * 1100}\n" for i in range(5000))
    path = tmp_path / "pad.csv"
    path.write_text("time_s,piston_accel_m_s2\n" + rows)
    with pytest.raises(InputError, match=r"pad\.csv: lines 1 to \d+ hold \d+ bytes, more "
                                         r"than 512 bytes per line on average"):
        read_csv_record(path, chunk_rows=4096)
    assert read_csv_record(path).n_samples == 5000  # a block of 2**20 rows may hold them


# ---------------------------------------------------------------------------------------
# item 14 and 18: devices, FIFOs, WAV headers, TOML size
# ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("device", ["/dev/zero", "/dev/null"])
def test_devices_are_refused_as_records_and_configs(device, tmp_path):
    if not os.path.exists(device):
        pytest.skip(f"no {device}")
    with pytest.raises(InputError, match="character device"):
        read_record(device)
    with pytest.raises(ConfigError, match=rf"{device}: cannot read config file: .*device"):
        load_toml(device)
    wav = tmp_path / "r.wav"
    wav.write_bytes(_wav_bytes(1, 16, b"\0\0" * 10))
    with pytest.raises(ConfigError, match="channel map: it is a character device"):
        read_wav_record(wav, channel_map=device)


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs")
def test_a_fifo_is_refused_without_blocking(tmp_path):
    """Item 18: a FIFO record blocked for ever (nobody writes to this one)."""
    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    with pytest.raises(InputError, match=r"pipe\.csv: cannot read record: it is a FIFO"):
        read_record(fifo)
    with pytest.raises(ConfigError, match="FIFO"):
        load_toml(fifo)


def test_toml_larger_than_the_limit_is_refused(tmp_path):
    path = tmp_path / "big.toml"
    path.write_bytes(b"# " + b"x" * MAX_TOML_BYTES + b"\n")
    with pytest.raises(ConfigError, match=r"big\.toml: config file is larger than 1 MiB"):
        load_toml(path)
    deep = tmp_path / "deep.toml"
    deep.write_text("a = " + "[" * 5000)
    with pytest.raises(ConfigError, match=r"deep\.toml: invalid TOML"):
        load_toml(deep)


def test_24_bit_wav_is_read_at_full_scale(tmp_path):
    """Item 14: 24-bit PCM was refused ('mmap=True not compatible with 3-byte container
    size'). A sine at half of full scale reads as half of full_scale."""
    n = 4000
    codes = np.round(0.5 * (2 ** 23) * np.sin(2 * np.pi * 50 * np.arange(n) / FS))
    path = tmp_path / "r24.wav"
    path.write_bytes(_wav_bytes(1, 24, _pcm24(codes)))
    (tmp_path / "r24.toml").write_text(MAP)
    rec = read_record(path)
    assert rec.fs_hz == FS and rec.n_samples == n
    expected = codes / 2 ** 23 * 50.0
    assert np.array_equal(rec.channels[0].values, expected)
    assert np.max(rec.channels[0].values) == pytest.approx(25.0, rel=1e-6)


@pytest.mark.parametrize(("raw", "needle"), [
    (_wav_bytes(0, 16, b"\0" * 64), "0 channels"),                         # ZeroDivisionError
    (_wav_bytes(1, 16, b"\0" * 64)[:30], "fmt chunk too short"),          # struct.error
    (_wav_bytes(1, 16, b"\0" * 64)[:10], "no RIFF/WAVE header"),
    (_wav_bytes(2, 16, b"\0" * 64, block_align=1), "bytes per frame"),
    (_wav_bytes(1, 16, b"\0" * 64, rate=0), "sample rate of 0 Hz"),
    (_wav_bytes(1, 16, b"\0" * 64)[:-20], "a file cut short"),
    (_wav_bytes(1, 16, b""), "holds none"),
    (_wav_bytes(1, 16, b"\0" * 64, tag=2), "not a readable WAV file"),    # ADPCM
])
def test_broken_wav_headers_are_clean_errors(tmp_path, raw, needle):
    path = tmp_path / "bad.wav"
    path.write_bytes(raw)
    (tmp_path / "bad.toml").write_text(MAP)
    with pytest.raises(InputError, match=rf"bad\.wav: .*{needle}"):
        read_record(path)


def test_huge_values_are_refused_naming_file_and_column(tmp_path):
    """Item 18: values x 1e300 gave numpy overflow warnings, then an error naming no
    file or column (warnings are errors in this suite, so a warning fails here too)."""
    t = np.arange(400) / FS
    path = tmp_path / "huge.csv"
    big = (np.sin(t) * 1e300).tolist()
    rows = "".join(f"{a!r},{b!r}\n" for a, b in zip(t.tolist(), big, strict=True))
    path.write_text("time_s,piston_accel_g\n" + rows)
    with pytest.raises(InputError, match=r"huge\.csv: column piston_accel_g: .*beyond "
                                         r"\+-1e\+12 .* at rows 2, "):
        read_record(path)
    wav = tmp_path / "huge.wav"
    wav.write_bytes(_wav_bytes(1, 64, np.full(64, 1e300).tobytes(), tag=3))
    (tmp_path / "huge.toml").write_text(MAP.replace("50.0", "1e300"))
    with pytest.raises(InputError, match=r"huge\.wav: column piston_accel_m_s2 \(channel 1\)"
                                         r": 64 value\(s\) beyond"):
        read_record(wav)


def test_time_stamps_out_of_range_are_refused(tmp_path):
    path = tmp_path / "t.csv"
    path.write_text("time_s,piston_accel_m_s2\n0,1\n1e-300,2\n2e-300,3\n")
    with pytest.raises(InputError, match="sample interval of 1e-300 s"):
        read_record(path)
    path.write_text("time_s,piston_accel_m_s2\n-1e308,1\n0,2\n1e308,3\n")
    with pytest.raises(InputError, match=r"time stamp -1e\+308 s at row 1"):
        read_record(path)
    with pytest.raises(InputError, match="--fs"):
        read_csv_record(path, fs_hz=1e300)


def test_a_time_jump_is_refused_before_its_samples_are_allocated(tmp_path):
    """With --interpolate-gaps a jump of 1e9 s used to become 8e12 interpolated
    samples; it is a gap longer than MAX_GAP_S, refused as it is read."""
    t = np.arange(200) / FS
    t[150:] += 1e9
    path = tmp_path / "jump.csv"
    path.write_text("time_s,piston_accel_m_s2\n"
                    + "".join(f"{a!r},1.5\n" for a in t.tolist()))
    with pytest.raises(InputError, match=r"jump\.csv: column time_s: \d+ missing samples "
                                         r".* row 151 .* at most 80 samples"):
        read_csv_record(path, interpolate_gaps=True)


# ---------------------------------------------------------------------------------------
# property-based: arbitrary bytes and numbers
# ---------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def scratch():
    with tempfile.TemporaryDirectory() as d:
        (Path(d) / "map.toml").write_text(MAP)
        yield Path(d)


def _clean(exc: EngineHealthError, path: Path) -> None:
    text = str(exc)
    assert str(path) in text and "\n" not in text.strip(), text


@FUZZ
@given(content=st.binary(max_size=3000), header=st.sampled_from(
    [b"", b"time_s,piston_accel_m_s2\n", b"piston_velocity_mm_s,rpm\n"]),
    fs=st.sampled_from([None, 1000.0]))
def test_fuzz_csv_bytes(scratch, content, header, fs):
    path = scratch / "fuzz.csv"
    path.write_bytes(header + content)
    try:
        rec = read_csv_record(path, fs_hz=fs)
    except (InputError, ConfigError) as exc:
        _clean(exc, path)
        return
    for ch in rec.channels:
        assert np.isfinite(ch.values).all() and (np.abs(ch.values) <= 9.81 * MAX_ABS_VALUE).all()
    assert 0 < rec.fs_hz <= MAX_SAMPLE_RATE_HZ


_edge = st.floats(allow_nan=True, allow_infinity=True) | st.sampled_from(
    [0.0, -0.0, 1e12, -1e12, 1.0000001e12, 5e-324, 1e308, -1e308])


@FUZZ
@given(values=st.lists(_edge, min_size=1, max_size=40))
def test_fuzz_csv_numbers(scratch, values):
    """Edge-case numbers in a column (sample rate given): the values exactly, or a clean
    error when one is non-finite or beyond MAX_ABS_VALUE, naming the file and column."""
    path = scratch / "numbers.csv"
    path.write_text("piston_accel_m_s2\n" + "".join(f"{v!r}\n" for v in values))
    ok = all(math.isfinite(v) and abs(v) <= MAX_ABS_VALUE for v in values)
    try:
        rec = read_csv_record(path, fs_hz=FS)
    except InputError as exc:
        assert not ok, exc
        _clean(exc, path)
        assert "piston_accel_m_s2" in str(exc)
        return
    assert ok
    assert rec.channels[0].values == pytest.approx(values, rel=1e-15, abs=0.0)


@FUZZ
@given(times=st.lists(_edge, min_size=2, max_size=30))
def test_fuzz_csv_time_column(scratch, times):
    path = scratch / "times.csv"
    path.write_text("time_s,piston_accel_m_s2\n" + "".join(f"{t!r},1\n" for t in times))
    try:
        rec = read_csv_record(path)
    except InputError as exc:
        _clean(exc, path)
        return
    assert 0 < rec.fs_hz <= MAX_SAMPLE_RATE_HZ and rec.n_samples == len(times)


@FUZZ
@given(content=st.binary(max_size=2000))
def test_fuzz_wav_bytes(scratch, content):
    path = scratch / "fuzz.wav"
    for raw in (content, b"RIFF" + content[:4] + b"WAVEfmt " + content[4:]):
        path.write_bytes(raw)
        try:
            read_wav_record(path, channel_map=scratch / "map.toml")
        except InputError as exc:
            _clean(exc, path)


@FUZZ
@given(channels=st.integers(0, 4), bits=st.sampled_from([0, 1, 8, 12, 16, 20, 24, 32, 64]),
       tag=st.sampled_from([1, 3, 0xFFFE, 7]), rate=st.sampled_from([0, 1, 8000, 2**32 - 1]),
       data=st.binary(max_size=600), cut=st.integers(0, 80))
def test_fuzz_wav_headers(scratch, channels, bits, tag, rate, data, cut):
    """Any header of a plausible shape: a record or a clean error."""
    path = scratch / "hdr.wav"
    raw = _wav_bytes(channels, bits, data, rate=rate, tag=tag)
    path.write_bytes(raw[:len(raw) - cut] if cut else raw)
    try:
        rec = read_wav_record(path, channel_map=scratch / "map.toml")
    except InputError as exc:
        _clean(exc, path)
        return
    v = rec.channels[0].values
    assert rec.fs_hz == rate and np.isfinite(v).all() and (np.abs(v) <= MAX_ABS_VALUE).all()


@FUZZ
@given(text=st.text(max_size=400) | st.binary(max_size=400).map(
    lambda b: b.decode("latin-1")))
def test_fuzz_toml_text(scratch, text):
    path = scratch / "fuzz.toml"
    path.write_bytes(text.encode("utf-8", "surrogatepass"))
    for read in (load_toml, load_channel_map):
        try:
            read(path)
        except ConfigError as exc:
            _clean(exc, path)


@FUZZ
@given(content=st.binary(max_size=400))
def test_fuzz_toml_bytes(scratch, content):
    path = scratch / "raw.toml"
    path.write_bytes(content)
    try:
        assert isinstance(parse_toml_file(path), dict)
    except ConfigError as exc:
        _clean(exc, path)


@FUZZ
@given(scale=_edge, column=st.text(max_size=30), channel=st.text(max_size=5))
def test_fuzz_channel_map_values(scratch, scale, column, channel):
    path = scratch / "values.toml"
    key = '"' + channel.replace("\\", "\\\\").replace('"', '\\"') + '"'
    scale_text = {math.inf: "inf", -math.inf: "-inf"}.get(scale, repr(scale))
    if scale != scale:
        scale_text = "nan"
    body = column.replace("\\", "\\\\").replace('"', '\\"')
    path.write_text(f'[channels.{key}]\ncolumn = "{body}"\nfull_scale = {scale_text}\n',
                    encoding="utf-8", errors="surrogatepass")
    try:
        mapping = load_channel_map(path)
    except ConfigError as exc:
        _clean(exc, path)
        return
    (spec, full_scale), = mapping.values()
    assert math.isfinite(full_scale) and full_scale > 0 and spec.column == column


# ---------------------------------------------------------------------------------------
# issue 26 item 3: small binary files that declare gigabytes
# ---------------------------------------------------------------------------------------

def _peak_while(fn) -> tuple[BaseException | None, int]:
    """What ``fn()`` raised (None if nothing) and the peak of memory numpy and Python
    allocated meanwhile [bytes]."""
    tracemalloc.start()
    try:
        try:
            fn()
            raised = None
        except Exception as exc:  # noqa: BLE001 - the test inspects it
            raised = exc
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    return raised, peak


def test_an_hdf5_dataset_declared_and_never_written_is_refused_unallocated(tmp_path):
    """A 2 kB HDF5 file declaring 2e7 float32 samples that were never written used to be
    read as 160 MB of fill values (2e8: 1.9 GB); it is refused before any is allocated."""
    h5py = pytest.importorskip("h5py")
    path = tmp_path / "declared.h5"
    with h5py.File(path, "w") as h5:
        h5.attrs["fs_hz"] = FS
        h5.create_dataset("piston_accel_g", shape=(20_000_000,), dtype="f4")
    assert path.stat().st_size < 4096
    err, peak = _peak_while(lambda: read_record(path))
    assert isinstance(err, InputError), err
    msg = str(err)
    assert str(path) in msg and "'piston_accel_g' declares 20000000 samples" in msg
    assert "never written" in msg and "\n" not in msg
    assert peak < 8 << 20


def test_hdf5_declared_gigasample_datasets_are_refused(tmp_path):
    """Two chunked, compressed datasets of 1e9 samples each, nothing stored: they asked for
    7.45 GiB; refused naming the first."""
    h5py = pytest.importorskip("h5py")
    path = tmp_path / "giga.h5"
    with h5py.File(path, "w") as h5:
        h5.attrs["fs_hz"] = FS
        for name in ("piston_accel_g", "crankshaft_accel_g"):
            h5.create_dataset(name, shape=(10**9,), dtype="f4", chunks=(1 << 16,),
                              compression="gzip")
    err, peak = _peak_while(lambda: read_record(path))
    assert isinstance(err, InputError), err
    assert "declares 1000000000 samples" in str(err) and str(path) in str(err)
    assert peak < 8 << 20


def test_a_compressed_hdf5_run_of_zeros_is_refused_by_its_expansion(tmp_path):
    """1.2e7 gzip-compressed zeros are stored in about 50 kB and would be 96 MB as float64:
    more than 64 times the file (and 64 MiB); refused before reading."""
    h5py = pytest.importorskip("h5py")
    path = tmp_path / "zeros.h5"
    with h5py.File(path, "w") as h5:
        h5.attrs["fs_hz"] = FS
        h5.create_dataset("piston_accel_g", data=np.zeros(12_000_000, dtype=np.uint8),
                          chunks=(1 << 20,), compression="gzip", compression_opts=9)
    assert path.stat().st_size < 200_000
    err, peak = _peak_while(lambda: read_record(path))
    assert isinstance(err, InputError), err
    msg = str(err)
    assert str(path) in msg and "dataset 'piston_accel_g' declares 12000000 samples" in msg
    assert "is this a record?" in msg
    assert peak < 16 << 20


def test_a_compressed_mat_file_of_zeros_is_refused_before_scipy_expands_it(tmp_path):
    """The MAT-file form (v5, zlib per variable): 1.2e7 zeros in about 20 kB; 1e8 took
    3 GB and 54 s. whosmat reads the headers only; refused naming the variable."""
    import scipy.io

    path = tmp_path / "zeros.mat"
    scipy.io.savemat(path, {"piston_accel_g": np.zeros(12_000_000, dtype=np.uint8),
                            "fs_hz": FS}, do_compression=True)
    assert path.stat().st_size < 200_000
    err, peak = _peak_while(lambda: read_record(path))
    assert isinstance(err, InputError), err
    msg = str(err)
    assert str(path) in msg and "variable 'piston_accel_g' declares 12000000 samples" in msg
    assert peak < 16 << 20


def test_mat_v73_shares_the_declared_size_check(tmp_path):
    """A MATLAB v7.3 file is HDF5 with a 512-byte header: the same refusal."""
    h5py = pytest.importorskip("h5py")
    path = tmp_path / "declared73.mat"
    with h5py.File(path, "w", userblock_size=512) as h5:
        h5.create_dataset("piston_accel_g", shape=(1, 20_000_000), dtype="f8")
        h5.create_dataset("fs_hz", data=np.array([[FS]]))
    with pytest.raises(InputError, match=r"declared73\.mat: dataset 'piston_accel_g' "
                                         r"declares 20000000 samples"):
        read_record(path)


_H5_FUZZ = settings(max_examples=40, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow,
                                           HealthCheck.function_scoped_fixture])


@_H5_FUZZ
@given(declared=st.integers(2, 10**10), written=st.integers(0, 20_000),
       dtype=st.sampled_from(["u1", "i2", "f4", "f8"]),
       layout=st.sampled_from(["contiguous", "chunked", "gzip"]))
def test_fuzz_hdf5_declared_sizes(scratch, declared, written, dtype, layout):
    """Any declared length, any part of it written, any layout: the record is read (only
    when every sample is stored, at 8 bytes a sample) or refused cleanly, and memory
    never exceeds what the samples written could justify."""
    h5py = pytest.importorskip("h5py")
    from enginehealth.measurement.formats.common import MIN_DECODED_BYTES

    path = scratch / "declared-fuzz.h5"  # no declared-fuzz.toml beside it
    written = min(written, declared)
    chunks = None if layout == "contiguous" else (min(declared, 4096),)
    if layout == "contiguous" and declared * np.dtype(dtype).itemsize > 1 << 24:
        declared = (1 << 24) // np.dtype(dtype).itemsize  # HDF5 would allocate it whole
        written = min(written, declared)
    with h5py.File(path, "w") as h5:
        h5.attrs["fs_hz"] = FS
        ds = h5.create_dataset("piston_accel_g", shape=(declared,), dtype=dtype,
                               chunks=chunks,
                               compression="gzip" if layout == "gzip" else None)
        if written:
            ds[:written] = (np.arange(written) % 7).astype(dtype)
    err, peak = _peak_while(lambda: read_record(path))
    if err is None:
        assert 8 * declared <= max(64 * path.stat().st_size, MIN_DECODED_BYTES)
    else:
        assert isinstance(err, EngineHealthError), repr(err)
        assert str(path) in str(err) and "\n" not in str(err)
    assert peak < 3 * max(64 * path.stat().st_size, MIN_DECODED_BYTES) + (8 << 20)


# ---------------------------------------------------------------------------------------
# issue 26 item 4: samples that live in another file
# ---------------------------------------------------------------------------------------

def _external_h5(path: Path, target: Path, userblock: int = 0) -> Path:
    h5py = pytest.importorskip("h5py")
    with h5py.File(path, "w", userblock_size=userblock) as h5:
        h5.attrs["fs_hz"] = FS
        if userblock:  # MATLAB v7.3: the rate is a variable
            h5.create_dataset("fs_hz", data=np.array([[FS]]))
        h5.create_dataset("piston_accel_g", shape=(512,), dtype="u1",
                          external=[(str(target), 0, 512)])
    return path


@pytest.mark.parametrize("suffix", [".h5", ".mat"])
def test_hdf5_external_storage_is_refused_not_read(tmp_path, suffix):
    """A dataset whose raw data were the bytes of /etc/passwd was read and judged; the
    same for MAT v7.3 (HDF5 read by the same code)."""
    secret = tmp_path / "secret.txt"
    secret.write_bytes(b"root:x:0:0:root:/root:/bin/bash\n" * 16)
    path = _external_h5(tmp_path / f"ext{suffix}", secret, 512 if suffix == ".mat" else 0)
    with pytest.raises(InputError) as err:
        read_record(path)
    msg = str(err.value)
    assert str(path) in msg and "'piston_accel_g'" in msg and "external storage" in msg
    assert "root:" not in msg


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs")
def test_hdf5_external_storage_on_a_fifo_is_refused_without_blocking(tmp_path):
    """External storage on a FIFO hung the reader (HDF5 opens it blocking); in a child
    process so that a hang fails the test instead of stopping it."""
    import subprocess
    import sys

    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    path = _external_h5(tmp_path / "fifo.h5", fifo)
    code = ("import sys\nfrom enginehealth.errors import InputError\n"
            "from enginehealth.measurement.records import read_record\n"
            f"try:\n    read_record({str(path)!r})\nexcept InputError as e:\n"
            "    print(e)\n    sys.exit(3)\n")
    try:
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                              timeout=60, env={**os.environ, "PYTHONPATH": os.getcwd()})
    except subprocess.TimeoutExpired:
        pytest.fail("reading an HDF5 file with external storage on a FIFO blocked")
    assert proc.returncode == 3, proc.stderr
    assert "external storage" in proc.stdout


def test_hdf5_virtual_datasets_are_refused(tmp_path):
    h5py = pytest.importorskip("h5py")
    src = tmp_path / "src.h5"
    with h5py.File(src, "w") as h5:
        h5.create_dataset("data", data=np.arange(512, dtype="f8"))
    path = tmp_path / "vds.h5"
    layout = h5py.VirtualLayout(shape=(512,), dtype="f8")
    layout[:] = h5py.VirtualSource(str(src), "data", shape=(512,))
    with h5py.File(path, "w") as h5:
        h5.attrs["fs_hz"] = FS
        h5.create_virtual_dataset("piston_accel_g", layout)
    with pytest.raises(InputError, match=r"vds\.h5: dataset 'piston_accel_g' is a virtual "
                                         r"dataset"):
        read_record(path)


# ---------------------------------------------------------------------------------------
# issue 26 item 12: TOML integers beyond 64 bits
# ---------------------------------------------------------------------------------------

_DIGITS = {"dec": "0123456789", "hex": "0123456789abcdef", "oct": "01234567", "bin": "01"}
_PREFIX = {"dec": "", "hex": "0x", "oct": "0o", "bin": "0b"}


@FUZZ
@given(n=st.integers(1, 9000), base=st.sampled_from(sorted(_DIGITS)), data=st.data(),
       negative=st.booleans(), underscore=st.booleans(),
       place=st.sampled_from(["engine", "array", "channel map"]))
def test_fuzz_toml_integers_of_any_size(scratch, n, base, data, negative, underscore,
                                        place):
    """An integer of any number of digits (1 to 9000), in any base, anywhere: a value
    within TOML's 64 bits, or a ConfigError naming the file (5000 digits were 'internal
    error ... Please report this' from int(), 400 an OverflowError when made a float)."""
    alphabet = _DIGITS[base]
    head = data.draw(st.sampled_from(alphabet[1:]))
    tail = data.draw(st.sampled_from(["0", "1", alphabet[-1]])) * (n - 1)
    digits = head + tail
    if underscore and n > 2:
        digits = digits[0] + "_" + digits[1:]
    text = ("-" if negative and base == "dec" else "") + _PREFIX[base] + digits
    path = scratch / "ints.toml"
    body = {"engine": f"[engine]\nrunning_hours = {text}\n",
            "array": f"[scenarios.x]\nfactors = [1, {text}]\n",
            "channel map": f'[channels.a]\ncolumn = "piston_accel_g"\nfull_scale = {text}\n'}
    path.write_text(body[place])
    try:
        if place == "channel map":
            parse_channel_map(path, numbered=False)
        else:
            got = parse_toml_file(path)
            leaf = got["engine"]["running_hours"] if place == "engine" \
                else got["scenarios"]["x"]["factors"][1]
            assert -(1 << 63) <= leaf < 1 << 63
    except ConfigError as exc:
        _clean(exc, path)


@pytest.mark.parametrize("digits", [5000, 400])
def test_a_huge_toml_integer_is_a_one_line_config_error(tmp_path, digits):
    from click.testing import CliRunner

    from enginehealth.cli import cli

    path = tmp_path / "big.toml"
    path.write_text(f"[engine]\nrunning_hours = {'1' * digits}\n")
    with pytest.raises(ConfigError, match=r"big\.toml: .*(line 2|engine\.running_hours).*"
                                          r"64-bit"):
        load_toml(path)
    res = CliRunner().invoke(cli, ["scenarios", "--config", str(path)])
    assert res.exit_code == 1 and isinstance(res.exception, SystemExit), res.exception
    assert f"Error: {path}" in res.output and "internal error" not in res.output
