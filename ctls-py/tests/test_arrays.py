"""ctls.radar.locate_arrays: NumPy in and out, the numbers of locate."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from ctls import radar


def arrays_of(case):
    """A range-sum case's fields as arrays (the bias model left to the
    caller)."""
    a = radar.case_arrays(case)
    del a["azimuth_bias"], a["range_bias"]
    return a


def assert_same(arrays_result, dict_result):
    # The JSON route reads its numbers correctly rounded, as Python wrote
    # them, and the arrays carry the same doubles: the two routes solve the
    # same case and must agree to the bit.
    same = np.testing.assert_array_equal
    targets = dict_result["targets"]
    same(arrays_result["positions"], [t["position"] for t in targets])
    same(arrays_result["covariance"], [t["covariance"] for t in targets])
    same(arrays_result["azimuth_bias"], [t["azimuth_bias"] for t in targets])
    same(arrays_result["range_bias"], dict_result["range_bias"])
    d = dict_result["diagnostics"]
    same(arrays_result["range_bias_std"], d["range_bias_std"])
    assert arrays_result["converged"] == d["converged"]
    assert arrays_result["iterations"] == d["iterations"]
    assert arrays_result["cost"] == d["cost"]


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    azimuth_std=st.floats(1e-4, 0.05),
    tdoa_std=st.floats(1e-11, 1e-8),
)
def test_arrays_equal_the_dict_route(seed, azimuth_std, tdoa_std):
    case = radar.simulate(seed=seed, ranges=True, azimuth_std=azimuth_std, tdoa_std=tdoa_std)
    assert_same(radar.locate_arrays(**arrays_of(case)), radar.locate(case))


def test_bias_models_and_estimators():
    case = radar.simulate(scenario="random", seed=9, ranges=True, transmitters=6, targets=12)
    for azimuth_bias in ("per_target", "common", "none"):
        for estimator in ("default", "ml"):
            c = dict(case, bias_model={"azimuth": azimuth_bias, "range": "per_transmitter"})
            got = radar.locate_arrays(**arrays_of(c), azimuth_bias=azimuth_bias, estimator=estimator)
            assert_same(got, radar.locate(c, estimator=estimator))


def test_large_p_is_a_few_arrays():
    case = radar.simulate(scenario="random", seed=10, ranges=True, transmitters=10, targets=2000)
    got = radar.locate_arrays(**arrays_of(case))
    assert got["positions"].shape == (2000, 2) and got["positions"].dtype == np.float64
    assert got["covariance"].shape == (2000, 2, 2)
    assert got["converged"]


def test_dtype_shape_and_layout_errors_are_clear():
    a = arrays_of(radar.simulate(seed=11, ranges=True))
    with pytest.raises(TypeError, match="azimuth: expected real numbers, got an array of dtype complex128"):
        radar.locate_arrays(**{**a, "azimuth": a["azimuth"] + 0j})
    with pytest.raises(TypeError, match="transmitters: expected real numbers, got an array of dtype <U"):
        radar.locate_arrays(**{**a, "transmitters": a["transmitters"].astype(str)})
    with pytest.raises(ValueError, match=r"receiver: expected shape \(2,\), got \(3,\)"):
        radar.locate_arrays(**{**a, "receiver": np.zeros(3)})
    with pytest.raises(ValueError, match=r"transmitters: expected shape \(n, 2\), got \(10,\)"):
        radar.locate_arrays(**{**a, "transmitters": a["transmitters"][:, 0]})
    with pytest.raises(ValueError, match=r"bistatic_range: expected shape \(8, 10\), got \(8, 9\)"):
        radar.locate_arrays(**{**a, "bistatic_range": a["bistatic_range"][:, :9]})
    with pytest.raises(ValueError, match="targets\\[2\\].azimuth: must be a finite number"):
        az = a["azimuth"].copy()
        az[2] = np.nan
        radar.locate_arrays(**{**a, "azimuth": az})
    with pytest.raises(ValueError, match="azimuth_bias: expected per_target, common or none"):
        radar.locate_arrays(**a, azimuth_bias="per_track")
    # Views, Fortran order and float32 are converted, not refused.
    base = radar.locate_arrays(**a)
    fortran = radar.locate_arrays(**{**a, "bistatic_range": np.asfortranarray(a["bistatic_range"])})
    np.testing.assert_array_equal(fortran["positions"], base["positions"])
    strided = np.repeat(a["azimuth"], 2)[::2]
    np.testing.assert_array_equal(radar.locate_arrays(**{**a, "azimuth": strided})["positions"], base["positions"])


def test_case_arrays_of_a_delay_case():
    case = radar.simulate(seed=16)
    a = radar.case_arrays(case)
    assert a["bistatic_range"].shape == (8, 10) and a["azimuth_bias"] == "per_target"
    got = radar.locate_arrays(**a)
    want = radar.locate(case)
    # Delays converted in NumPy rather than in Rust: equal to rounding.
    np.testing.assert_allclose(got["positions"], [t["position"] for t in want["targets"]], rtol=1e-10)
