"""Stream decoders (``enginehealth.measurement.stream``): exact on good input, and on any
bytes a clean result or a package error, never a crash; the result does not depend on how
the stream is cut into reads (property-based, hypothesis)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from enginehealth.errors import EngineHealthError, InputError
from enginehealth.measurement.stream import CsvDecoder, FrameDecoder, open_source

HEADER = b"time_s,piston_accel_g,tdc_pulse\n"


def _feed(dec, data: bytes, cuts: list[int]):
    out, last = [], 0
    for c in sorted(set(cuts)) + [len(data)]:
        b = dec.feed(data[last:c], 0.0, final=c == len(data))
        if b is not None:
            out.append(b)
        last = c
    return out


def _joined(blocks):
    vals = np.concatenate([b.values for b in blocks if b.values.size] or [np.empty((0, 2))])
    idx = np.concatenate([b.index for b in blocks] or [np.empty(0, dtype=np.int64)])
    bad = [(m.line, m.reason) for b in blocks for m in b.malformed]
    return vals, idx, bad


def test_csv_values_units_line_numbers_and_gaps():
    rows = [f"{k / 1000:.3f},{k},{k % 2}" for k in range(200)]
    rows[50] = "0.050,abc,0"            # line 52
    rows[70] = "0.0705,70,0"            # off the grid
    del rows[120:125]                   # 5 dropped samples
    data = HEADER + ("\n".join(rows) + "\n").encode()
    vals, idx, bad = _joined(_feed(CsvDecoder("s"), data, [300, 301, 2000]))
    assert [b[0] for b in bad] == [52, 72]
    assert "not a number" in bad[0][1] and "off the sample grid" in bad[1][1]
    assert idx[0] == 0 and 120 not in idx and 125 in idx
    k = idx
    np.testing.assert_allclose(vals[:, 0], k * 9.80665)  # g -> m/s^2
    np.testing.assert_array_equal(vals[:, 1], k % 2)


def test_a_header_outside_the_grammar_is_refused_with_the_closest_name():
    with pytest.raises(InputError, match="line 1.*piston_acel_g.*piston_accel_g"):
        CsvDecoder("s").feed(b"time_s,piston_acel_g\n0,1\n", 0.0)
    with pytest.raises(InputError, match="--fs"):
        CsvDecoder("s").feed(b"piston_accel_g\n1\n", 0.0)


def test_non_finite_cells_are_kept_as_nan_not_dropped():
    data = HEADER + b"".join(b"%g,%s,0\n" % (k / 1000, b"nan" if k == 80 else b"1")
                             for k in range(100))
    vals, idx, bad = _joined(_feed(CsvDecoder("s"), data, []))
    assert not bad and idx.size == 100 and np.isnan(vals[80, 0])


@settings(max_examples=60, deadline=None)
@given(body=st.binary(max_size=3000), cuts=st.lists(st.integers(0, 3100), max_size=6))
def test_any_bytes_after_a_header_decode_or_fail_cleanly(body, cuts):
    data = HEADER + body
    try:
        blocks = _feed(CsvDecoder("s", fs_hz=1000.0), data, [c for c in cuts if c < len(data)])
    except EngineHealthError:
        return
    vals, idx, _ = _joined(blocks)
    assert vals.shape[0] == idx.size and np.all(np.diff(idx) > 0)
    assert not np.isinf(vals).any()


@settings(max_examples=40, deadline=None)
@given(values=st.lists(st.floats(allow_nan=True, allow_infinity=True, width=32), min_size=0,
                       max_size=90),
       cuts=st.lists(st.integers(0, 400), max_size=5))
def test_frames_do_not_depend_on_how_the_stream_is_cut(tmp_path_factory, values, cuts):
    cmap = tmp_path_factory.mktemp("m") / "map.toml"
    cmap.write_text('[channels.1]\ncolumn = "piston_accel_m_s2"\nfull_scale = 2.0\n'
                    '[channels.3]\ncolumn = "tdc_pulse"\nfull_scale = 1.0\n')
    data = np.asarray(values, dtype="<f4").tobytes()
    whole = _joined(_feed(FrameDecoder("s", cmap, 1000.0), data, []))
    parts = _joined(_feed(FrameDecoder("s", cmap, 1000.0), data,
                          [c for c in cuts if c < len(data)]))
    np.testing.assert_array_equal(whole[0], parts[0])
    np.testing.assert_array_equal(whole[1], parts[1])
    n = len(values) // 3
    raw = np.asarray(values[:3 * n], dtype="<f4").reshape(n, 3).astype(float)
    expect = raw[:, [0, 2]] * [2.0, 1.0]
    expect[~np.isfinite(expect) | (np.abs(expect) > 1e12)] = np.nan  # MAX_ABS_VALUE
    np.testing.assert_array_equal(whole[0], expect)
    assert bool(whole[2]) == (len(values) % 3 != 0)  # a partial last frame is reported


def test_bad_sources_are_clear_errors(tmp_path):
    with pytest.raises(InputError, match="directory"):
        open_source(str(tmp_path))
    with pytest.raises(InputError, match="tcp://HOST:PORT"):
        open_source("tcp://nohost")
    with pytest.raises(InputError, match="cannot open"):
        open_source(str(tmp_path / "missing.csv"))


def test_a_clock_that_goes_back_starts_a_new_time_base():
    rows = [f"{5 + k / 1000:.3f},{k},0" for k in range(100)]       # from 5 s on
    rows += [f"{k / 1000:.3f},{100 + k},0" for k in range(50)]   # the logger restarted at 0
    rows.insert(120, "0.010,1,0")                                   # a small step back
    data = HEADER + ("\n".join(rows) + "\n").encode()
    blocks = _feed(CsvDecoder("s", fs_hz=1000.0), data, [1500])
    vals, idx, bad = _joined(blocks)
    starts = [b.index[r] for b in blocks for r in b.restarts]
    assert starts == [100]                      # the first row after the restart
    np.testing.assert_array_equal(idx, np.arange(150))
    np.testing.assert_allclose(vals[:, 0], np.arange(150) * 9.80665)
    assert [b[0] for b in bad] == [122] and "does not increase" in bad[0][1]


@pytest.mark.parametrize(("fs", "decimals"), [(25_600.0, 8), (25_600.0, 6), (51_200.0, 7),
                                              (44_100.0, 8), (44_100.0, 6)])
@pytest.mark.parametrize("read", [4096, 1 << 20])
def test_rounded_time_stamps_stay_on_the_grid_of_the_rate_over_the_longest_span(fs, decimals,
                                                                                read):
    """Time stamps printed with few decimals (their rounding is 0.01-1.3 % of a step,
    which the record reader accepts step by step): every line is on the grid and the
    rate comes out exact, in small reads and in one large one (issue 25 item 10: from
    the first 64 steps' median 25.6 kHz at 8 decimals was 25601.6 Hz, and every line
    after the first ~4,000 was off its grid)."""
    n = 120_000
    t = np.arange(n) / fs
    data = b"time_s,piston_accel_g\n" + "".join(
        f"{x:.{decimals}f},{k % 7}\n" for k, x in enumerate(t)).encode()
    dec = CsvDecoder("s")
    vals, idx, bad = _joined(_feed(dec, data, list(range(read, len(data), read))))
    assert bad == []
    np.testing.assert_array_equal(idx, np.arange(n))
    assert abs(dec.fs_hz / fs - 1.0) < 1e-6


def test_a_stream_that_stalls_inside_a_line_drops_that_line(tmp_path):
    """A followed file that stops being written in the middle of its last number (a
    logger that hung): with the idle timeout the stream ends there, and the cut line is
    dropped as malformed, not read as a shorter number (it was: 3.25 for 3.2567)."""
    from enginehealth.measurement.stream import blocks
    rows = "".join(f"{k / 1000:.3f},{k}.5\n" for k in range(100))
    path = tmp_path / "live.csv"
    path.write_bytes(b"time_s,piston_accel_m_s2\n" + rows.encode() + b"0.100,3.25")
    src = open_source(str(path), idle_timeout_s=0.2)
    vals, idx, bad = _joined(list(blocks(src, CsvDecoder(src.name))))
    src.close()
    assert src.stalled_s is not None and src.stalled_s >= 0.2
    assert idx.tolist() == list(range(100)) and vals[-1, 0] == 99.5
    assert len(bad) == 1 and bad[0][0] == 102 and "stopped inside this line" in bad[0][1]


# --------------------------------------------------------------------------------------
# a followed file truncated, rewritten or replaced (issue 26 item 7)
# --------------------------------------------------------------------------------------

def _rows(t0: float, n: int, v0: int) -> bytes:
    return "".join(f"{t0 + k / 1000:.3f},{v0 + k}\n" for k in range(n)).encode()


def _pull(gen, until, steps: int = 200) -> list:
    """Blocks from ``gen`` until ``until(blocks)`` holds (at most ``steps`` reads)."""
    got: list = []
    for _ in range(steps):
        got.append(next(gen))
        if until(got):
            break
    return got


@settings(max_examples=25, deadline=None)
@given(how=st.sampled_from(["in place", "replaced", "truncated, then written"]),
       n_old=st.integers(10, 300), n_read=st.integers(1, 300), n_new=st.integers(70, 600),
       head_again=st.booleans(), cut=st.integers(0, 12))
def test_a_followed_file_rewritten_is_read_again_from_its_start(tmp_path_factory, how, n_old,
                                                                n_read, n_new, head_again,
                                                                cut):
    """tail -F: the monitor had read part of a file (possibly inside a line) when the
    logger truncated it, rewrote it in place (longer than what was read, so its size
    cannot tell) or replaced it by a new file. Every row of the new content is read, as
    a new time base after a reopened block, and nothing of it is spliced onto the old
    rows (before: the new rows were never read, or read from the old position on)."""
    from enginehealth.measurement.stream import blocks
    head = b"time_s,piston_accel_m_s2\n"
    path = tmp_path_factory.mktemp("f") / "live.csv"
    old = head + _rows(7.0, n_old, 0)
    read = old[:len(head) + min(n_read, n_old) * 10 + cut]   # "7.000,0\n" lines ~10 bytes
    path.write_bytes(read)
    src = open_source(str(path))
    dec = CsvDecoder(src.name, fs_hz=1000.0)
    gen = blocks(src, dec)
    before = _pull(gen, lambda b: not b[-1].values.size and not b[-1].malformed)
    new = (head if head_again else b"") + _rows(0.0, n_new, 10_000)
    if how == "in place":
        path.write_bytes(new)
    elif how == "replaced":
        other = path.with_name("new.csv")
        other.write_bytes(new)
        other.replace(path)
    else:
        path.write_bytes(b"")
        before += _pull(gen, lambda b: bool(getattr(b[-1], "reopened", "")), 40)
        with path.open("ab") as fh:
            fh.write(new)
    after = _pull(gen, lambda b: sum(x.index.size for x in b) >= n_new)
    src.close()
    got = before + after
    reopened = [k for k, b in enumerate(got) if getattr(b, "reopened", "")]
    first = reopened[0] if reopened else len(before)
    # what was read of the old file (rows the rate was held for may come later), then
    # the whole new file
    vals = np.concatenate([b.values[:, 0] for b in got if b.values.size])
    m = vals.size - n_new
    np.testing.assert_array_equal(vals[:m], np.arange(m))
    np.testing.assert_array_equal(vals[m:], 10_000 + np.arange(n_new))
    assert not [m for b in got[first:] for m in b.malformed]
    assert len(reopened) == 1 and str(path) in got[first].reopened
    idx = np.concatenate([b.index for b in got])
    assert np.all(np.diff(idx) > 0)


# --------------------------------------------------------------------------------------
# --fs against the stream's own time_s (issue 26 item 8)
# --------------------------------------------------------------------------------------

@settings(max_examples=40, deadline=None)
@given(fs=st.sampled_from([1000.0, 25_600.0, 51_200.0]),
       ratio=st.floats(0.2, 5.0).filter(lambda r: abs(r - 1.0) > 0.011) | st.floats(0.996, 1.004),
       decimals=st.integers(7, 9))
def test_fs_that_contradicts_time_s_is_refused(fs, ratio, decimals):
    """--fs 25600 for stamps of 51.2 kHz dropped 23,040 lines and interpolated 57,598
    samples without a word; now a rate more than 1 % from the stamps' is refused with
    one line, and within it the stamps set the grid (a rate 0.4 % off moved every line
    after the 62nd off it)."""
    t = np.arange(200) / fs
    data = b"time_s,piston_accel_m_s2\n" + "".join(
        f"{x:.{decimals}f},{k}\n" for k, x in enumerate(t)).encode()
    dec = CsvDecoder("s", fs_hz=fs * ratio)
    if abs(ratio - 1.0) > 0.01:
        with pytest.raises(InputError, match=r"s: --fs .* Hz contradicts the stream's time_s"):
            _feed(dec, data, [len(data) // 2])
    else:  # the stamps set the grid; --fs agreed with them
        vals, idx, bad = _joined(_feed(dec, data, [len(data) // 2]))
        assert bad == [] and idx.tolist() == list(range(200))
        assert abs(dec.fs_hz / fs - 1.0) < 1e-6


# --------------------------------------------------------------------------------------
# one corrupt time stamp (issue 26 item 14)
# --------------------------------------------------------------------------------------

@settings(max_examples=80, deadline=None)
@given(row=st.integers(1, 398),
       x=st.floats(3700.0, 1e300) | st.floats(-1e300, -3700.0),
       cuts=st.lists(st.integers(0, 5000), max_size=4),
       fs=st.sampled_from([None, 1000.0]))
def test_one_corrupt_time_stamp_is_one_dropped_line(row, x, cuts, fs):
    """One stamp of 5e15 or 1e300 s was "does not increase" (the wrong reason), then a
    false "stream restarted", with numpy's "invalid value encountered in cast"; now that
    line is dropped for its stamp and the rest is one time base."""
    rows = [f"{k / 1000:.3f},{k}" for k in range(400)]
    rows[row] = f"{x!r},{row}"
    data = ("time_s,piston_accel_m_s2\n" + "\n".join(rows) + "\n").encode()
    if x < 0:  # a stamp far back ending a read is a restart (a logger's clock went back)
        end = data.index(b"\n", data.index(rows[row].encode())) + 1
        nxt = data.index(b"\n", end) + 1
        cuts = [c for c in cuts if not end <= c < nxt]
    blocks = _feed(CsvDecoder("s", fs_hz=fs), data, [c for c in cuts if c < len(data)])
    vals, idx, bad = _joined(blocks)
    assert [b[0] for b in bad] == [row + 2] and "corrupt time stamp" in bad[0][1]
    assert not [r for b in blocks for r in b.restarts]
    np.testing.assert_array_equal(idx, np.delete(np.arange(400), row))
