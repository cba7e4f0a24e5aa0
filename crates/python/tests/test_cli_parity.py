"""The module gives what the command line gives, on the same trial: the
same model file bit for bit, the same angles, the same single-joint fits,
the same error messages."""

import json

import numpy as np
import pytest

import handkin
from conftest import ROOT


def _calibrate_cli(cli, tmp_path, trial, *args):
    out = tmp_path / "cli.json"
    r = cli("calibrate", trial, "--out", out, *args)
    assert r.returncode == 0, r.stderr
    return out.read_bytes()


@pytest.mark.parametrize(
    "cli_args, kwargs",
    [
        (["--method", "geometric", "--bootstrap", "0"], dict(method="geometric", bootstrap=0)),
        (["--bootstrap", "8", "--seed", "11"], dict(bootstrap=8, seed=11)),
        (["--method", "cfs", "--bootstrap", "0", "--lowpass", "8"],
         dict(method="cfs", bootstrap=0, lowpass=8.0)),
    ],
)
def test_the_model_is_the_clis_bit_for_bit(cli, demo_trial, tmp_path, quiet, cli_args, kwargs):
    expected = _calibrate_cli(cli, tmp_path, demo_trial, *cli_args)
    # From the path, and from a Trial read from it.
    for given in (str(demo_trial), handkin.read(demo_trial)):
        model = handkin.calibrate(given, **kwargs)
        saved = tmp_path / "py.json"
        model.save(saved)
        assert saved.read_bytes() == expected
        assert (model.to_json() + "\n").encode() == expected
        assert model.to_dict() == json.loads(expected)


def test_a_left_hand_is_read_from_the_markers_as_the_cli_does(cli, left_trial, tmp_path, quiet):
    expected = _calibrate_cli(cli, tmp_path, left_trial, "--method", "geometric", "--bootstrap", "0")
    with pytest.warns(handkin.HandkinWarning, match="side left read from the markers"):
        model = handkin.calibrate(left_trial, method="geometric", bootstrap=0)
    assert model.side == "left"
    assert (model.to_json() + "\n").encode() == expected


def test_an_explicit_side_that_the_markers_contradict_is_the_clis_error(cli, left_trial, quiet):
    r = cli("calibrate", left_trial, "--method", "geometric", "--bootstrap", "0", "--side", "right")
    assert r.returncode == 2
    with pytest.raises(handkin.ProtocolError) as e:
        handkin.calibrate(left_trial, method="geometric", bootstrap=0, side="right")
    assert r.stderr == f"handkin: error: {e.value}\n"


def test_the_angles_are_the_clis(cli, demo_trial, tmp_path, quiet):
    model_path = tmp_path / "m.json"
    model_path.write_bytes(_calibrate_cli(cli, tmp_path, demo_trial, "--method", "geometric", "--bootstrap", "0"))
    r = cli("angles", demo_trial, "--model", model_path, "--json")
    assert r.returncode == 0, r.stderr
    expected = json.loads(r.stdout)["angles"]
    for model in (str(model_path), handkin.Model.load(model_path)):
        got = handkin.angles(demo_trial, model)
        # The CSV's columns, in its order (the JSON sorts its keys).
        assert sorted(got) == sorted(["time", *expected])
        for name, values in expected.items():
            want = np.array([np.nan if v is None else v for v in values], dtype=np.float64)
            assert got[name].dtype == np.float64
            assert np.array_equal(got[name], want, equal_nan=True), name
    assert got["time"][1] == 0.01


def _without_arrays(d):
    return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in d.items()}


def test_center_and_axis_are_the_clis(cli, demo_trial, quiet):
    markers, frame = "D2_PP1,D2_PP2,D2_PP3", "DOR1,DOR2,DOR3,DOR4"
    r = cli("center", demo_trial, "--markers", markers, "--frame-markers", frame,
            "--method", "geometric", "--bootstrap", "20", "--json")
    assert r.returncode == 0, r.stderr
    got = handkin.center(demo_trial, markers.split(","), frame, method="geometric", bootstrap=20)
    assert got["center"].shape == (3,)
    assert _without_arrays(got) == json.loads(r.stdout)

    markers, frame = "D2_MP1,D2_MP2,D2_MP3", "D2_PP1,D2_PP2,D2_PP3"
    r = cli("axis", demo_trial, "--markers", markers, "--frame-markers", frame, "--json")
    assert r.returncode == 0, r.stderr
    got = handkin.axis(demo_trial, markers, frame_markers=frame.split(","))
    assert got["direction"].shape == (3,)
    assert _without_arrays(got) == json.loads(r.stdout)


def _cli_message(stderr):
    """The CLI's error as the module words it: the error, then each
    "caused by" joined with ": " (a message may span lines)."""
    assert stderr.startswith("handkin: error: ")
    text = stderr[len("handkin: error: "):].rstrip("\n")
    return ": ".join(text.split("\n  caused by: "))


def test_errors_have_the_clis_messages(cli, demo_trial, tmp_path):
    missing = tmp_path / "missing.trc"
    r = cli("calibrate", missing)
    with pytest.raises(handkin.FileError) as e:
        handkin.calibrate(missing)
    assert str(e.value) == _cli_message(r.stderr)
    with pytest.raises(handkin.FileError) as e:
        handkin.read(missing)
    assert str(e.value) == _cli_message(r.stderr)

    # A protocol the hierarchical calibration cannot serve.
    sparse = ROOT / "protocols" / "sparse-2marker.toml"
    r = cli("calibrate", demo_trial, "--protocol", sparse, "--method", "esm", "--bootstrap", "0")
    assert r.returncode == 2
    with pytest.raises(handkin.ProtocolError) as e:
        handkin.calibrate(demo_trial, protocol=sparse, method="esm", bootstrap=0)
    assert str(e.value) == _cli_message(r.stderr)

    # A protocol whose markers the trial lacks.
    bad = tmp_path / "bad.toml"
    r = cli("protocol", "--print-default")
    bad.write_text(r.stdout.replace('"D2_PP1"', '"NOPE1"'))
    r = cli("calibrate", demo_trial, "--protocol", bad, "--bootstrap", "0")
    assert r.returncode == 2
    with pytest.raises(handkin.ProtocolError) as e:
        handkin.calibrate(demo_trial, protocol=bad, bootstrap=0)
    assert str(e.value) == _cli_message(r.stderr)
    assert "NOPE1" in str(e.value)
