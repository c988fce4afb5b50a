"""Conversions between product units (mm, N) and the thesis' (counts of 0.03125 mm, dN)."""

import pytest
from hypothesis import given
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from grindforce.control import units

values = st.floats(-1e6, 1e6, allow_nan=False)


def test_constants():
    assert units.MM_PER_COUNT == 0.03125  # the smallest ALTER step, section 3
    assert units.N_PER_DN == 0.1
    assert units.SAMPLE_PERIOD == 0.028  # the VAL-II ALTER cycle
    assert units.THESIS_DELAY_TICKS == 5  # 4 in VAL-II + 1 in the interface, section 6.2


@pytest.mark.parametrize("fn, x, expected", [
    (units.counts_to_mm, 32.0, 1.0), (units.mm_to_counts, 1.5, 48.0),  # table 4: 1.5 mm at PFINISH
    (units.dn_to_n, 400.0, 40.0), (units.n_to_dn, 45.0, 450.0),  # the thesis' 400 dN maximum
    (units.a_from_thesis, 0.011, 0.352), (units.b_from_thesis, 0.17, 0.544),
    (units.gain_from_thesis, 0.3, 0.09375),  # figure 29's K = 0.3 count/dN
])
def test_known_values(fn, x, expected):
    assert_allclose(fn(x), expected, rtol=1e-14)


@given(values)
def test_round_trips(x):
    for there, back in [(units.counts_to_mm, units.mm_to_counts), (units.dn_to_n, units.n_to_dn),
                        (units.a_from_thesis, units.a_to_thesis), (units.b_from_thesis, units.b_to_thesis),
                        (units.gain_from_thesis, units.gain_to_thesis)]:
        assert_allclose(back(there(x)), x, rtol=1e-14, atol=1e-300)


@given(st.floats(1e-4, 10.0), st.floats(1e-4, 10.0))
def test_loop_gain_is_unit_free(k_count_per_dn, b_dn_per_count):
    """K P (eq. 31-32) is dimensionless: the same number in both unit systems."""
    kp_thesis = k_count_per_dn * b_dn_per_count
    kp_product = units.gain_from_thesis(k_count_per_dn) * units.b_from_thesis(b_dn_per_count)
    assert_allclose(kp_product, kp_thesis, rtol=1e-14)


@given(st.floats(1e-4, 10.0), st.floats(-1e3, 1e3))
def test_a_times_deflection_is_unit_free(a_per_count, d_counts):
    assert_allclose(units.a_from_thesis(a_per_count) * units.counts_to_mm(d_counts), a_per_count * d_counts,
                    rtol=1e-14, atol=1e-300)
