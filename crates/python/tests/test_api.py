"""The module's API: models, accessors, regions, warnings, errors, the GIL."""

import json
import threading
import time
import warnings

import numpy as np
import pytest

import handkin


@pytest.fixture(scope="module")
def model(demo_trial):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", handkin.HandkinWarning)
        return handkin.calibrate(demo_trial, method="geometric", bootstrap=10)


def test_accessors_give_arrays_from_the_model_file(model):
    d = model.to_dict()
    assert model.joints == [
        "wrist", "thumb_tm", "thumb_mcp", "thumb_ip",
        "index_mcp", "index_pip", "index_dip", "middle_mcp", "middle_pip", "middle_dip",
        "ring_mcp", "ring_pip", "ring_dip", "little_mcp", "little_pip", "little_dip",
    ]
    c = model.center("index_mcp")
    assert c.dtype == np.float64 and c.shape == (3,)
    assert c.tolist() == d["joints"]["index_mcp"]["center"]
    assert model.center("index_mcp", in_parent=True).tolist() == d["joints"]["index_mcp"]["center_in_parent"]
    f = model.axis("index_mcp", "flexion")
    assert f.tolist() == d["joints"]["index_mcp"]["axes"]["flexion"]
    assert abs(np.linalg.norm(f) - 1.0) < 1e-12
    assert model.axis("wrist", "abduction").tolist() == d["joints"]["wrist"]["axes"]["abduction"]
    assert model.side == "right" and model.method == "geometric" and model.reference_frame == 0


def test_confidence_regions(model, demo_trial, quiet):
    e = model.center_region("index_mcp")
    assert e["semi_axes_mm"].shape == (3,) and e["directions"].shape == (3, 3)
    assert e["covariance_mm2"].shape == (3, 3)
    assert e["semi_axes_mm"][0] >= e["semi_axes_mm"][2] > 0
    cone = model.axis_region("index_mcp", "flexion")
    assert cone["half_angle_deg"] > 0 and cone["directions"].shape == (2, 3)
    assert model.axis_region("index_pip", "abduction") is None
    plain = handkin.calibrate(demo_trial, method="geometric", bootstrap=0)
    assert plain.center_region("index_mcp") is None


def test_accessor_errors(model):
    with pytest.raises(handkin.InputError, match='no joint "elbow"'):
        model.center("elbow")
    with pytest.raises(handkin.InputError, match="hinge"):
        model.axis("index_pip", "abduction")
    with pytest.raises(handkin.InputError, match="unknown axis"):
        model.axis("wrist", "twist")


def test_save_load_and_dicts_round_trip(model, tmp_path):
    p = tmp_path / "hand.json"
    model.save(p)
    assert json.loads(p.read_text()) == model.to_dict()
    back = handkin.Model.load(p)
    assert back.path == str(p)
    # Reading a model parses its numbers as the command line does (serde_json
    # without float_roundtrip), to within an ulp, so that `angles` with a
    # loaded model gives the CLI's angles; the file itself is exact.
    _close(back.to_dict(), model.to_dict())
    _close(handkin.Model.from_dict(model.to_dict()).to_dict(), model.to_dict())
    with pytest.raises(handkin.FileError, match="cannot read the model"):
        handkin.Model.load(tmp_path / "none.json")
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(handkin.FileError, match="not a handkin model file"):
        handkin.Model.load(tmp_path / "bad.json")
    with pytest.raises(handkin.FileError, match="cannot write"):
        model.save(tmp_path / "no" / "such" / "dir.json")


def _close(a, b):
    if isinstance(a, dict):
        assert sorted(a) == sorted(b)
        for k in a:
            _close(a[k], b[k])
    elif isinstance(a, list):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            _close(x, y)
    elif isinstance(a, float):
        assert a == b or abs(a - b) <= 2 * np.spacing(abs(b)), (a, b)
    else:
        assert a == b


def test_warnings_go_through_the_warnings_module(demo_trial):
    with pytest.warns(handkin.HandkinWarning) as record:
        m = handkin.calibrate(demo_trial, method="geometric", bootstrap=0)
    assert [str(w.message) for w in record] == m.warnings
    assert record[0].filename == __file__
    with warnings.catch_warnings():
        warnings.simplefilter("error", handkin.HandkinWarning)
        with pytest.raises(handkin.HandkinWarning):
            handkin.calibrate(demo_trial, method="geometric", bootstrap=0)


def test_angles_are_arrays_with_nan_where_missing(model, demo_trial, quiet):
    a = handkin.angles(demo_trial, model)
    assert a["time"].shape == (1500,)
    assert "wrist.abduction" in a and "index_pip.abduction" not in a
    # A fingertip marker hidden for 10 frames: its DIP is missing there.
    t = handkin.read(demo_trial)
    p = t.points.copy()
    k = t.labels.index("D2_DP")
    p[100:110, k, :] = np.nan
    hidden = handkin.Trial.from_array(p, t.labels, t.rate_hz)
    b = handkin.angles(hidden, model)
    assert np.isnan(b["index_dip.flexion"][100:110]).all()
    assert not np.isnan(b["index_dip.flexion"][:100]).any()
    f = handkin.angles(hidden, model, fill_gaps=20)
    assert f["filled"][100:110].tolist() == [1.0] * 10


def test_bad_arguments_are_input_errors(demo_trial):
    for kwargs, match in [
        (dict(method="magic"), "unknown method"),
        (dict(bootstrap=-1), "0 or more"),
        (dict(bootstrap=10**9), "above the cap"),
        (dict(side="middle"), "unknown side"),
        (dict(target_center_mm=0.0), "positive"),
        (dict(frames=(0, 10), time=(0.0, 1.0)), "together"),
        (dict(frames=(2000, None)), "frame"),
        (dict(lowpass=80.0), "cut-off"),
    ]:
        with pytest.raises(handkin.InputError, match=match):
            handkin.calibrate(demo_trial, **kwargs)
    with pytest.raises(handkin.InputError, match="Trial or the path"):
        handkin.calibrate(42)
    with pytest.raises(handkin.InputError, match="seed must be an integer"):
        handkin.calibrate(demo_trial, seed=-1)
    with pytest.raises(handkin.InputError, match="not a handkin model"):
        handkin.Model.from_dict({"joints": 3})
    with pytest.raises(handkin.InputError, match="noise"):
        handkin.simulate(noise=-1.0)


def test_a_fit_error_is_a_fit_error(demo_trial):
    # Three markers that never move relative to their frame: nothing to fit.
    with pytest.raises(handkin.HandkinError) as e:
        handkin.center(demo_trial, "DOR1,DOR2,DOR3", frame_markers="DOR1,DOR2,DOR4")
    assert isinstance(e.value, (handkin.FitError, handkin.InputError))
    with pytest.raises(handkin.ProtocolError, match="NOPE"):
        handkin.center(demo_trial, ["NOPE", "D2_PP1"])


def test_simulate_is_seeded(quiet):
    t1, truth1 = handkin.simulate(seed=3, noise=0.5, artifact=0.0)
    t2, _ = handkin.simulate(seed=3, noise=0.5, artifact=0.0)
    t3, _ = handkin.simulate(seed=4, noise=0.5, artifact=0.0)
    assert np.array_equal(t1.points, t2.points, equal_nan=True)
    assert not np.array_equal(t1.points, t3.points, equal_nan=True)
    assert t1.points.shape == (1500, 42, 3) and truth1.method == "truth"
    m = handkin.calibrate(t1, method="geometric", bootstrap=0)
    err = np.linalg.norm(m.center("index_pip") - truth1.center("index_pip"))
    assert err < 5.0


def test_the_gil_is_released_while_calibrating(demo_trial, quiet):
    trial = handkin.read(demo_trial)
    done = threading.Event()
    ticks = []

    def work():
        handkin.calibrate(trial, method="esm", bootstrap=20)
        done.set()

    start = time.perf_counter()
    th = threading.Thread(target=work)
    th.start()
    while not done.is_set():
        ticks.append(time.perf_counter())
        time.sleep(0.001)
    th.join()
    took = time.perf_counter() - start
    assert took > 0.2, "too quick to tell"
    # Held, the GIL would starve this loop for the whole calibration.
    gaps = np.diff([start, *ticks])
    assert gaps.max() < 0.5 * took, (gaps.max(), took)


def test_the_zero_is_chosen_at_calibration(model, demo_trial, quiet):
    # The default: 0 where the bones are in line, as the command line's.
    z = model.to_dict()["zero"]
    assert z["rule"] == "functional"
    assert z["joints"]["index_pip"]["from"] == "bones in line"
    assert z["joints"]["wrist"]["from"] == "reference frame"
    # frame:N: the angles read 0 about frame N. One frame's DIP angle carries
    # 3-4 deg of noise at the demo's 1 mm, so the test takes the mean of the
    # 11 frames the zero was smoothed over (measured: at most 1.6 deg).
    m = handkin.calibrate(demo_trial, method="geometric", bootstrap=0, zero="frame:300")
    assert m.to_dict()["zero"]["rule"] == "frame:300"
    a = handkin.angles(demo_trial, m)
    for name, values in a.items():
        if name != "time":
            near = float(np.mean(values[295:306]))
            assert abs(near) < 3.0, (name, near)
    with pytest.raises(handkin.InputError, match="expected functional"):
        handkin.calibrate(demo_trial, zero="sideways")
    with pytest.raises(handkin.InputError, match="frame:99999"):
        handkin.calibrate(demo_trial, method="geometric", bootstrap=0, zero="frame:99999")
