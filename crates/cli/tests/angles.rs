//! `handkin angles`, run as a script would run it: simulate, calibrate, measure.

use std::path::PathBuf;

use serde_json::Value;

mod common;
use common::{handkin, ok};

fn temp_dir(name: &str) -> PathBuf {
    common::temp_dir("angles", name)
}

#[test]
fn simulate_calibrate_then_measure() {
    let dir = temp_dir("chain");
    let d = dir.to_string_lossy().into_owned();
    ok(&handkin(&["simulate", "--out", &d, "--rate", "25"]));
    let trc = dir.join("trial.trc").to_string_lossy().into_owned();
    let model = dir.join("hand.json").to_string_lossy().into_owned();
    let out = dir.join("angles_measured.csv");
    let out_s = out.to_string_lossy().into_owned();
    ok(&handkin(&[
        "calibrate",
        &trc,
        "--method",
        "geometric",
        "--out",
        &model,
    ]));
    let stdout = ok(&handkin(&[
        "angles", &trc, "--model", &model, "--out", &out_s,
    ]));
    assert!(stdout.contains("index_pip"), "{stdout}");
    assert!(stdout.contains("angles written to"), "{stdout}");

    let csv = std::fs::read_to_string(&out).unwrap();
    let truth = std::fs::read_to_string(dir.join("angles.csv")).unwrap();
    let header = csv.lines().next().unwrap();
    let mut want = vec!["frame".to_string(), "time".to_string()];
    let joints = [
        "wrist",
        "thumb_tm",
        "thumb_mcp",
        "thumb_ip",
        "index_mcp",
        "index_pip",
        "index_dip",
        "middle_mcp",
        "middle_pip",
        "middle_dip",
        "ring_mcp",
        "ring_pip",
        "ring_dip",
        "little_mcp",
        "little_pip",
        "little_dip",
    ];
    want.extend(joints.iter().map(|j| format!("{j}.flexion")));
    want.extend(
        [
            "wrist",
            "thumb_tm",
            "index_mcp",
            "middle_mcp",
            "ring_mcp",
            "little_mcp",
        ]
        .iter()
        .map(|j| format!("{j}.abduction")),
    );
    assert_eq!(header, want.join(","));
    assert_eq!(Some(header), truth.lines().next());
    // 15 s at 25 Hz.
    assert_eq!(csv.lines().count(), 1 + 375);
    assert_eq!(truth.lines().count(), csv.lines().count());
    assert!(csv.lines().nth(1).unwrap().starts_with("0,0.000000,"));

    let o = handkin(&["angles", &trc, "--model", &model, "--json"]);
    let v: Value = serde_json::from_str(&ok(&o)).expect("--json prints one JSON object");
    assert_eq!(v["frames"], 375);
    assert_eq!(
        v["angles"]["index_pip.flexion"].as_array().unwrap().len(),
        375
    );
    let rom = v["joints"]["middle_pip"]["flexion"]["rom"]
        .as_f64()
        .unwrap();
    assert!((rom - 100.0).abs() < 15.0, "{rom}");
    assert!(v["joints"]["wrist"]["abduction"]["min"].as_f64().unwrap() < -15.0);

    let help = ok(&handkin(&["angles", "--help"]));
    assert!(help.contains("radial") && help.contains("ISB"), "{help}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_model_that_does_not_fit_the_file_is_an_error() {
    let dir = temp_dir("bad");
    std::fs::create_dir_all(&dir).unwrap();
    let model = dir.join("hand.json");
    std::fs::write(&model, "{\"not\": \"a model\"}").unwrap();
    let d = dir.to_string_lossy().into_owned();
    ok(&handkin(&[
        "simulate",
        "--out",
        &d,
        "--rate",
        "10",
        "--duration",
        "2",
    ]));
    let trc = dir.join("trial.trc").to_string_lossy().into_owned();
    let o = handkin(&["angles", &trc, "--model", &model.to_string_lossy()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("hand.json"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_chain_model_is_measured_through_its_chain() {
    let dir = temp_dir("wholechain");
    let d = dir.to_string_lossy().into_owned();
    ok(&handkin(&[
        "simulate", "--out", &d, "--rate", "20", "--motion", "coupled", "--seed", "5",
    ]));
    let trc = dir.join("trial.trc").to_string_lossy().into_owned();
    let model = dir.join("hand.json").to_string_lossy().into_owned();
    let out = dir.join("angles_measured.csv");
    let out_s = out.to_string_lossy().into_owned();
    ok(&handkin(&[
        "calibrate",
        &trc,
        "--method",
        "chain",
        "--out",
        &model,
    ]));
    let written: Value = serde_json::from_str(&std::fs::read_to_string(&model).unwrap()).unwrap();
    assert!(written["chain"]["segments"].is_array(), "a chain model");
    let stdout = ok(&handkin(&[
        "angles", &trc, "--model", &model, "--out", &out_s,
    ]));
    assert!(stdout.contains("model chain"), "{stdout}");
    let csv = std::fs::read_to_string(&out).unwrap();
    let truth = std::fs::read_to_string(dir.join("angles.csv")).unwrap();
    // The same columns as the truth's, and a value in every cell.
    assert_eq!(csv.lines().next(), truth.lines().next());
    assert_eq!(csv.lines().count(), 1 + 300);
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    for (row, t) in csv.lines().skip(1).zip(truth.lines().skip(1)) {
        let cells: Vec<&str> = row.split(',').collect();
        let want: Vec<&str> = t.split(',').collect();
        assert_eq!(cells.len(), header.len());
        for (c, (v, w)) in cells.iter().zip(&want).enumerate().skip(2) {
            let v: f64 = v.parse().unwrap_or_else(|_| panic!("{}: {v:?}", header[c]));
            let w: f64 = w.parse().unwrap();
            // The one-marker DIPs' calibration errors over their flexion
            // bound them; every other angle stays far closer.
            assert!((v - w).abs() < 25.0, "{} in {row}", header[c]);
        }
    }
    // The DIP (one marker on its phalanx) follows the truth.
    let col = header
        .iter()
        .position(|h| *h == "index_dip.flexion")
        .unwrap();
    let rms = (csv
        .lines()
        .skip(1)
        .zip(truth.lines().skip(1))
        .map(|(a, b)| {
            let a: f64 = a.split(',').nth(col).unwrap().parse().unwrap();
            let b: f64 = b.split(',').nth(col).unwrap().parse().unwrap();
            (a - b).powi(2)
        })
        .sum::<f64>()
        / 300.0)
        .sqrt();
    assert!(rms < 7.0, "index DIP RMS {rms:.2} deg");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_zero_is_chosen_at_calibrate_and_recorded_in_the_model() {
    let dir = temp_dir("zero");
    let d = dir.to_string_lossy().into_owned();
    // Little noise: one frame's angles are the zero, to that noise.
    ok(&handkin(&[
        "simulate", "--out", &d, "--rate", "25", "--noise", "0.2",
    ]));
    let trc = dir.join("trial.trc").to_string_lossy().into_owned();
    let model = dir.join("hand.json").to_string_lossy().into_owned();
    // The default: bones in line, the joints without bone lines named.
    let stdout = ok(&handkin(&["calibrate", &trc, "--out", &model]));
    assert!(stdout.contains("angles' zero: functional"), "{stdout}");
    assert!(stdout.contains("wrist (the model has no elbow"), "{stdout}");
    let m: Value = serde_json::from_str(&std::fs::read_to_string(&model).unwrap()).unwrap();
    assert_eq!(m["zero"]["rule"], "functional");
    assert_eq!(m["zero"]["joints"]["index_pip"]["from"], "bones in line");
    assert_eq!(m["zero"]["joints"]["index_dip"]["from"], "reference frame");

    // frame:N reads 0 at frame N (to one frame's noise, 0.2 mm).
    ok(&handkin(&[
        "calibrate",
        &trc,
        "--zero",
        "frame:40",
        "--out",
        &model,
    ]));
    let json = ok(&handkin(&["angles", &trc, "--model", &model, "--json"]));
    let v: Value = serde_json::from_str(&json).unwrap();
    assert_eq!(v["zero"]["rule"], "frame:40");
    let series = v["angles"].as_object().unwrap();
    for (name, values) in series {
        let at = values[40].as_f64().unwrap();
        assert!(at.abs() < 2.0, "{name} reads {at}° at the zero's frame");
    }

    // static:FILE: the same trial as a "static" one moves, and says so.
    let out = handkin(&[
        "calibrate",
        &trc,
        "--zero",
        &format!("static:{trc}"),
        "--out",
        &model,
    ]);
    assert!(out.status.success(), "{out:?}");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("is not still"), "{stderr}");

    // Refusals that name what is wrong.
    for (arg, says) in [
        ("frame:99999", "frame:99999"),
        ("static:/nonexistent/still.trc", "still.trc"),
        ("sideways", "expected functional, frame:N or static:FILE"),
    ] {
        let out = handkin(&["calibrate", &trc, "--zero", arg, "--out", &model]);
        assert!(!out.status.success(), "{arg}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(says), "{arg}: {stderr}");
    }
}

#[test]
fn wrong_units_are_named_and_units_and_scale_put_them_right() {
    let dir = temp_dir("units");
    let d = dir.to_string_lossy().into_owned();
    ok(&handkin(&["simulate", "--out", &d, "--rate", "25"]));
    let trc = dir.join("trial.trc").to_string_lossy().into_owned();
    let model = dir.join("hand.json").to_string_lossy().into_owned();
    let before = std::fs::read(&trc).unwrap();
    // A hand a tenth of its size, as a file in cm read as mm would be.
    let out = handkin(&["calibrate", &trc, "--scale", "0.1", "--out", &model]);
    assert!(out.status.success(), "{out:?}");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("units or scale"), "{stderr}");
    assert!(stderr.contains("--units mm|cm|m"), "{stderr}");
    // Read in cm (×10) after the same ×0.1: the hand is its size again, and
    // the model says what was done to the file.
    let out = handkin(&[
        "calibrate",
        &trc,
        "--scale",
        "0.1",
        "--units",
        "cm",
        "--out",
        &model,
    ]);
    assert!(out.status.success(), "{out:?}");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("units or scale"), "{stderr}");
    assert!(stderr.contains("read in cm (--units)"), "{stderr}");
    let m: Value = serde_json::from_str(&std::fs::read_to_string(&model).unwrap()).unwrap();
    let pip = m["joints"]["index_pip"]["center"][0].as_f64().unwrap();
    let truth: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("truth.json")).unwrap()).unwrap();
    let want = truth["joints"]["index_pip"]["center"][0].as_f64().unwrap();
    assert!((pip - want).abs() < 3.0, "{pip} vs {want}");
    // The input file is never modified, and a senseless factor is refused.
    assert_eq!(std::fs::read(&trc).unwrap(), before);
    for bad in ["0", "-2", "1e9", "NaN"] {
        let arg = format!("--scale={bad}");
        let out = handkin(&["calibrate", &trc, &arg, "--out", &model]);
        assert!(!out.status.success(), "--scale {bad}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains("--scale"), "{bad}: {stderr}");
    }
    let out = handkin(&["calibrate", &trc, "--units", "furlong"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("expected mm, cm or m"));
}
