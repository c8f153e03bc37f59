"""timeseries.csv is formatted with numpy (format_g7): the bytes must be printf's, for every
layout %g uses, the rounding edge cases and random values, and the whole file must equal
the row-by-row printf text."""

from __future__ import annotations

import io

import numpy as np
import pytest

from enginehealth.reports.timeseries import FLOAT_FORMAT, format_g7, timeseries_csv


def _as_text(values: np.ndarray) -> list[str]:
    return [bytes(col).rstrip(b"\0").decode("ascii") for col in format_g7(values).T]


def _check(values) -> None:
    values = np.asarray(values, dtype=float)
    want = [FLOAT_FORMAT % x for x in values.tolist()]
    got = _as_text(values)
    bad = [(x, g, w) for x, g, w in zip(values.tolist(), got, want, strict=True) if g != w]
    assert not bad, bad[:10]


def test_every_layout_of_percent_g():
    # fixed notation for exponents -4..6, exponential beyond, with 1..7 significant
    # digits (trailing zeros dropped), both signs, two- and three-digit exponents
    values = []
    for exponent in [*range(-4, 7), -5, -9, -10, -99, -100, -123, 7, 9, 10, 99, 100, 250]:
        for digits in ("1", "12", "123", "1234", "12345", "123456", "1234567", "9999999",
                       "1000001", "1200000"):
            mantissa = digits[0] + "." + digits[1:] if len(digits) > 1 else digits
            for sign in ("", "-"):
                values.append(float(f"{sign}{mantissa}e{exponent}"))
    _check(values)


def test_rounding_edges_zeros_and_non_finite_values():
    ties = (np.arange(1_000_000, 1_002_000) + 0.5)  # exact halves: round half to even
    _check(np.concatenate([
        ties, ties * 1e-3, ties * 2.0 ** -20, -ties * 1e4,
        [0.0, -0.0, 9999999.5, 9999998.5, 99999995.0, 0.000099999995, 9.9999995e-5,
         1e-5, 1e-4, 0.0001, 999999.95, 9999999.0, 10000000.0, 1234567.5, 12345675.0,
         5e-324, 1e-300, 1e-281, 1e281, 1.7976931348623157e308, np.inf, -np.inf, np.nan,
         0.5, 1.5, 2.5, 7e-5, 6.9999995e-5],
        10.0 ** np.arange(-300, 301, 7), np.nextafter(10.0 ** np.arange(-40, 40), 0.0),
        np.nextafter(10.0 ** np.arange(-40, 40), np.inf),
    ]))


def test_random_values_over_every_magnitude():
    rng = np.random.default_rng(20240611)
    _check(rng.standard_normal(100_000) * 10.0 ** rng.uniform(-15, 15, 100_000))
    _check(rng.standard_normal(20_000) * 10.0 ** rng.uniform(-300, 300, 20_000))
    _check(rng.integers(-10**9, 10**9, 5_000).astype(float))


def _printf_csv(result) -> str:
    """The reference: every row through printf (what np.savetxt writes)."""
    frame = result.to_frame()
    buf = io.StringIO()
    buf.write(",".join(frame.columns) + "\n")
    np.savetxt(buf, frame.to_numpy(dtype=float),
               fmt=["%.9f"] + [FLOAT_FORMAT] * (frame.shape[1] - 1), delimiter=",",
               newline="\n")
    return buf.getvalue()


@pytest.mark.parametrize("n_cycles", [1, 2])
def test_the_file_is_the_printf_text(synthetic_result, n_cycles):
    r = synthetic_result("piston-fault", n_cycles=n_cycles, seed=3,
                         sector_gain={"piston": (135.0, 360.0, 2.0)})
    assert timeseries_csv(r) == _printf_csv(r)


def test_long_times_and_an_empty_record(synthetic_result):
    import dataclasses

    r = synthetic_result("medium-rpm", n_cycles=1)
    late = dataclasses.replace(r, t_s=r.t_s + 12_345_678.0)  # wider time fields
    assert timeseries_csv(late) == _printf_csv(late)
    empty = dataclasses.replace(
        r, t_s=r.t_s[:0], crank_deg=r.crank_deg[:0], pressure_pa=r.pressure_pa[:0],
        velocity_mm_s={c: v[:0] for c, v in r.velocity_mm_s.items()},
        displacement_m={c: v[:0] for c, v in r.displacement_m.items()},
        acceleration_m_s2={c: v[:0] for c, v in r.acceleration_m_s2.items()})
    assert timeseries_csv(empty) == _printf_csv(empty)
