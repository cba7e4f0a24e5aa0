"""Trials to and from numpy arrays: round trips, and bad arrays refused
with clear messages (never a crash)."""

import numpy as np
import pytest

import handkin


def _points(frames=20, markers=4, seed=0):
    rng = np.random.default_rng(seed)
    p = rng.normal(300.0, 50.0, size=(frames, markers, 3))
    p[3, 1, :] = np.nan  # a gap
    p[7:9, 2, :] = np.nan
    return p


def test_from_array_round_trips():
    p = _points()
    labels = ["A", "B", "C", "D"]
    t = handkin.Trial.from_array(p, labels, 120.0, source="mine", first_frame=5)
    assert t.points.dtype == np.float64 and t.points.shape == (20, 4, 3)
    assert np.array_equal(t.points, p, equal_nan=True)
    assert t.labels == labels and t.rate_hz == 120.0 and t.units == "mm"
    assert t.source == "mine" and t.first_frame == 5 and len(t) == 20
    assert t.n_markers == 4 and t.time[2] == 2 / 120.0
    # The points are the trial's, read-only, and the same array each time.
    assert not t.points.flags.writeable
    with pytest.raises(ValueError):
        t.points[0, 0, 0] = 1.0
    assert t.points is t.points
    again = handkin.Trial.from_array(t.points, t.labels, t.rate_hz)
    assert np.array_equal(again.points, p, equal_nan=True)


def test_a_strided_view_is_read_as_its_values():
    p = _points(frames=10, markers=3)
    wide = np.zeros((10, 6, 3))
    wide[:, ::2, :] = p
    view = wide[:, ::2, :]
    assert not view.flags.c_contiguous
    t = handkin.Trial.from_array(view, ["A", "B", "C"], 100.0)
    assert np.array_equal(t.points, p, equal_nan=True)


def test_a_read_trial_round_trips_through_its_array_to_the_same_model(demo_trial, quiet):
    read = handkin.read(demo_trial)
    built = handkin.Trial.from_array(
        read.points, read.labels, read.rate_hz, source=read.source, first_frame=read.first_frame
    )
    assert np.array_equal(built.points, read.points, equal_nan=True)
    a = handkin.calibrate(read, method="geometric", bootstrap=0)
    b = handkin.calibrate(built, method="geometric", bootstrap=0)
    assert a.to_json() == b.to_json()


@pytest.mark.parametrize("dtype", [np.int64, np.float32, np.complex128, object])
def test_a_wrong_dtype_is_refused(dtype):
    p = np.zeros((5, 2, 3), dtype=dtype)
    with pytest.raises(handkin.DtypeError, match="float64") as e:
        handkin.Trial.from_array(p, ["A", "B"], 100.0)
    assert isinstance(e.value, TypeError) and isinstance(e.value, handkin.HandkinError)


def test_not_an_array_is_refused():
    with pytest.raises(handkin.DtypeError, match="numpy float64 array"):
        handkin.Trial.from_array([[[0.0, 0.0, 0.0]]], ["A"], 100.0)


@pytest.mark.parametrize(
    "shape, match",
    [
        ((5, 2), r"shape \(frames, markers, 3\), not \(5, 2\)"),
        ((5, 2, 2), r"not \(5, 2, 2\)"),
        ((5, 2, 3, 1), r"not \(5, 2, 3, 1\)"),
        ((0, 2, 3), "no frames"),
        ((5, 3, 3), "3 markers .* but 2 labels"),
    ],
)
def test_a_wrong_shape_is_refused(shape, match):
    with pytest.raises(handkin.InputError, match=match) as e:
        handkin.Trial.from_array(np.zeros(shape), ["A", "B"], 100.0)
    assert isinstance(e.value, ValueError)


def test_non_finite_values_are_refused_but_nan_gaps_are_not():
    p = np.zeros((5, 2, 3))
    p[2, 1, 0] = np.inf
    with pytest.raises(handkin.InputError, match=r"points\[2, 1\] .* must be finite"):
        handkin.Trial.from_array(p, ["A", "B"], 100.0)
    p[2, 1, 0] = np.nan
    with pytest.raises(handkin.InputError, match="NaN in all three"):
        handkin.Trial.from_array(p, ["A", "B"], 100.0)
    p[2, 1, :] = np.nan
    t = handkin.Trial.from_array(p, ["A", "B"], 100.0)
    assert np.isnan(t.points[2, 1]).all()


@pytest.mark.parametrize(
    "labels, rate, match",
    [
        (["A", "A"], 100.0, "both 'A'|both \"A\""),
        (["A", " "], 100.0, r"labels\[1\] is empty"),
        ([], 100.0, "labels is empty"),
        (["A", "B"], 0.0, "positive"),
        (["A", "B"], float("nan"), "positive"),
    ],
)
def test_bad_labels_and_rates_are_refused(labels, rate, match):
    with pytest.raises(handkin.InputError, match=match):
        handkin.Trial.from_array(np.zeros((5, 2, 3)), labels, rate)
