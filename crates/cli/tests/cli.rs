//! The real binary, driven as a script would drive it.

use std::path::{Path, PathBuf};
use std::process::Output;

use serde_json::Value;

mod common;
use common::{handkin, testdata};

fn json_of(o: &Output) -> Value {
    assert!(
        o.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).expect("stdout is one JSON object")
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("handkin-cli-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn first_row(path: &str) -> Vec<f64> {
    let text = std::fs::read_to_string(path).unwrap();
    let line = text
        .lines()
        .skip(5)
        .find(|l| l.starts_with(|c: char| c.is_ascii_digit()))
        .unwrap();
    line.split('\t')
        .skip(2)
        .filter(|s| !s.trim().is_empty())
        .map(|s| s.trim().parse().unwrap())
        .collect()
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn unit(a: [f64; 3]) -> ([f64; 3], f64) {
    let n = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
    ([a[0] / n, a[1] / n, a[2] / n], n)
}

/// Harrington's regression for the right hip centre, in the lab, at the file's first frame.
fn harrington_right_hjc(path: &str) -> [f64; 3] {
    let v = first_row(path);
    let p = |i: usize| [v[3 * i], v[3 * i + 1], v[3 * i + 2]];
    let (rasis, lasis, rpsis, lpsis) = (p(0), p(1), p(2), p(3));
    let mid = |a: [f64; 3], b: [f64; 3]| {
        [
            (a[0] + b[0]) / 2.0,
            (a[1] + b[1]) / 2.0,
            (a[2] + b[2]) / 2.0,
        ]
    };
    let o = mid(rasis, lasis);
    let (z, pw) = unit(sub(rasis, lasis));
    let back = sub(o, mid(rpsis, lpsis));
    let (_, pd) = unit(back);
    let dz = back[0] * z[0] + back[1] * z[1] + back[2] * z[2];
    let (x, _) = unit([
        back[0] - dz * z[0],
        back[1] - dz * z[1],
        back[2] - dz * z[2],
    ]);
    let y = [
        z[1] * x[2] - z[2] * x[1],
        z[2] * x[0] - z[0] * x[2],
        z[0] * x[1] - z[1] * x[0],
    ];
    let (a, s, l) = (-0.24 * pd - 9.9, -0.30 * pw - 10.9, 0.33 * pw + 7.3);
    [0, 1, 2].map(|k| o[k] + a * x[k] + s * y[k] + l * z[k])
}

/// A 25 Hz virtual-hand trial written into `dir` by `handkin simulate`; its path.
fn simulate_into(dir: &Path) -> PathBuf {
    let sim = handkin(&["simulate", "--out", dir.to_str().unwrap(), "--rate", "25"]);
    assert!(
        sim.status.success(),
        "{}",
        String::from_utf8_lossy(&sim.stderr)
    );
    dir.join("trial.trc")
}

const HIP: &str = "biobuddy/derived/right_hip_frames1-499.trc";
const KNEE: &str = "biobuddy/derived/right_knee_frames300-821.trc";

#[test]
fn center_json_has_the_contract_fields() {
    let o = handkin(&[
        "center",
        &testdata(HIP),
        "--markers",
        "RLFE,RMFE,RTHI1,RTHI2,RTHI3",
        "--frame-markers",
        "RASIS,LASIS,LPSIS,RPSIS",
        "--json",
    ]);
    let v = json_of(&o);
    let c = v["center"].as_array().unwrap();
    assert_eq!(c.len(), 3);
    assert!(c.iter().all(|x| x.as_f64().unwrap().is_finite()));
    assert_eq!(v["method"], "esm");
    assert_eq!(v["frames_used"], 499);
    assert!(v["rms_mm"].as_f64().unwrap() > 0.0);
    assert!(v["rom_deg"].as_f64().unwrap() > 15.0);
    assert!(v["warnings"].is_array());
    assert_eq!(v["center_in_frame"].as_array().unwrap().len(), 3);
    // Harrington et al. (2007) regression from the pelvis markers at the same frame: an
    // independent estimate, itself good to 1-2 cm. The functional centre must land near it.
    let h = harrington_right_hjc(&testdata(HIP));
    let d = (0..3)
        .map(|k| (c[k].as_f64().unwrap() - h[k]).powi(2))
        .sum::<f64>()
        .sqrt();
    eprintln!("functional hip centre {c:?}, Harrington {h:?}: {d:.1} mm apart");
    assert!(
        d < 30.0,
        "hip centre {c:?} is {d} mm from Harrington's {h:?}"
    );
}

#[test]
fn every_center_method_runs_and_esm_matches_geometric_on_real_data() {
    let mut centers = Vec::new();
    for m in ["cfs", "bcls", "esm", "geometric"] {
        let v = json_of(&handkin(&[
            "center",
            &testdata(HIP),
            "--markers",
            "RLFE,RMFE,RTHI1,RTHI2,RTHI3",
            "--frame-markers",
            "RASIS,LASIS,LPSIS,RPSIS",
            "--method",
            m,
            "--json",
        ]));
        assert_eq!(v["method"], m);
        let c: Vec<f64> = v["center"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        centers.push(c);
    }
    let d: f64 = (0..3)
        .map(|k| (centers[2][k] - centers[3][k]).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(d < 1e-3, "esm vs geometric differ by {d} mm");
}

#[test]
fn a_real_hip_centre_gets_a_seeded_confidence_ellipsoid() {
    let run = |seed: &str| {
        json_of(&handkin(&[
            "center",
            &testdata(HIP),
            "--markers",
            "RLFE,RMFE,RTHI1,RTHI2,RTHI3",
            "--frame-markers",
            "RASIS,LASIS,LPSIS,RPSIS",
            "--method",
            "geometric",
            "--bootstrap",
            "30",
            "--seed",
            seed,
            "--json",
        ]))
    };
    let v = run("5");
    let conf = &v["confidence"];
    assert_eq!(conf["frame"], "technical frame");
    assert_eq!(conf["succeeded"], 30);
    let semi: Vec<f64> = conf["ellipsoid"]["semi_axes_mm"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    // Markers 148–414 mm from the hip over 56° of motion: a few mm to a couple of cm.
    assert!(semi[0] >= semi[1] && semi[1] >= semi[2], "{semi:?}");
    assert!(semi[2] > 0.5 && semi[0] < 40.0, "{semi:?}");
    assert_eq!(run("5")["confidence"], v["confidence"]);
    assert_ne!(run("6")["confidence"], v["confidence"]);
    // Without --bootstrap the contract is as before.
    let plain = json_of(&handkin(&[
        "center",
        &testdata(HIP),
        "--markers",
        "RLFE,RMFE,RTHI1,RTHI2,RTHI3",
        "--json",
    ]));
    assert!(plain["confidence"].is_null());
}

#[test]
fn axis_json_is_a_unit_vector_along_the_knee() {
    let v = json_of(&handkin(&[
        "axis",
        &testdata(KNEE),
        "--markers",
        "RATT,RLM,RSPH,RLEG1,RLEG2,RLEG3",
        "--frame-markers",
        "RGT,RTHI1,RTHI2,RTHI3",
        "--method",
        "geometric",
        "--json",
    ]));
    let d: Vec<f64> = v["direction"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    let n = d.iter().map(|x| x * x).sum::<f64>().sqrt();
    assert!((n - 1.0).abs() < 1e-12);
    assert_eq!(v["point"].as_array().unwrap().len(), 3);
    // The flexion axis runs roughly along the epicondyles RLFE -> RMFE (frame 400 of the file).
    let text = std::fs::read_to_string(testdata(KNEE)).unwrap();
    let row: Vec<f64> = text
        .lines()
        .nth(6)
        .unwrap()
        .split('\t')
        .filter_map(|s| s.trim().parse().ok())
        .collect();
    // Columns: frame, time, RGT xyz, RTHI1..3 xyz, RLFE xyz (index 14..17), RMFE xyz (17..20).
    let e: Vec<f64> = (0..3).map(|k| row[17 + k] - row[14 + k]).collect();
    let en = e.iter().map(|x| x * x).sum::<f64>().sqrt();
    let cos = (0..3).map(|k| d[k] * e[k] / en).sum::<f64>().abs();
    assert!(
        cos > 25f64.to_radians().cos(),
        "axis {d:?} vs epicondyles {e:?}: {} deg",
        cos.acos().to_degrees()
    );
}

#[test]
fn a_person_gets_a_summary() {
    let o = handkin(&[
        "center",
        &testdata(HIP),
        "--markers",
        "RLFE,RMFE,RTHI1",
        "--frame-markers",
        "RASIS,LASIS,LPSIS",
        "--method",
        "cfs",
    ]);
    assert!(o.status.success());
    let s = String::from_utf8_lossy(&o.stdout);
    assert!(
        s.contains("centre of rotation") && s.contains("residual RMS"),
        "{s}"
    );
}

#[test]
fn an_unknown_marker_exits_2_naming_the_file_and_the_nearest_labels() {
    let o = handkin(&["center", &testdata(HIP), "--markers", "RTHI1,RTHI2,RTHI9"]);
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("right_hip_frames1-499.trc") && e.contains("\"RTHI9\"") && e.contains("closest"),
        "{e}"
    );
    assert!(o.stdout.is_empty());
}

#[test]
fn a_missing_file_exits_2_naming_it() {
    let o = handkin(&["axis", "no/such/file.trc", "--markers", "A,B,C"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no/such/file.trc"));
}

#[test]
fn markers_that_do_not_move_are_refused_with_exit_2() {
    let dir = temp_dir("still");
    let path = dir.join("still.trc");
    let mut s = String::from(
        "PathFileType\t4\t(X/Y/Z)\tstill.trc\nDataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\n100\t100\t30\t3\tmm\n\
         Frame#\tTime\tA\t\t\tB\t\t\tC\t\t\n\t\tX1\tY1\tZ1\tX2\tY2\tZ2\tX3\tY3\tZ3\n\n",
    );
    for j in 0..30 {
        s.push_str(&format!(
            "{}\t{}\t1\t2\t3\t10\t2\t3\t1\t20\t3\n",
            j + 1,
            j as f64 / 100.0
        ));
    }
    std::fs::write(&path, &s).unwrap();
    let before = std::fs::read(&path).unwrap();
    let o = handkin(&[
        "center",
        path.to_str().unwrap(),
        "--markers",
        "A,B,C",
        "--json",
    ]);
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("still.trc") && e.contains("no motion"), "{e}");
    assert_eq!(
        std::fs::read(&path).unwrap(),
        before,
        "the input is never modified"
    );
}

#[test]
fn the_single_joint_demo_runs_every_method_against_the_truth() {
    let o = handkin(&["demo", "--joint"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = String::from_utf8_lossy(&o.stdout);
    for m in ["cfs", "bcls", "esm", "geometric"] {
        assert!(s.contains(m), "{m} missing from\n{s}");
    }
    assert!(s.contains("truth"));
}

#[test]
fn the_hand_demo_calibrates_every_joint_and_writes_its_files() {
    let dir = temp_dir("demo");
    let o = handkin(&[
        "demo",
        "--out",
        dir.to_str().unwrap(),
        "--method",
        "geometric",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = String::from_utf8_lossy(&o.stdout);
    for j in ["wrist", "thumb_tm", "thumb_ip", "index_mcp", "little_dip"] {
        assert!(s.contains(j), "{j} missing from\n{s}");
    }
    for f in ["trial.trc", "truth.json", "model.json", "report.txt"] {
        assert!(dir.join(f).exists(), "{f} not written");
    }
    let model: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("model.json")).unwrap()).unwrap();
    assert_eq!(model["joints"].as_object().unwrap().len(), 16);
    assert_eq!(model["method"], "geometric");
    // The wrist, fitted from four dorsum markers, is within 2 mm of the truth (issue 4's target).
    let truth: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("truth.json")).unwrap()).unwrap();
    let c = |v: &Value| -> Vec<f64> {
        v["joints"]["wrist"]["center"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    let (a, b) = (c(&model), c(&truth));
    let d = (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>().sqrt();
    assert!(d < 2.0, "wrist centre {d} mm from the truth");
}

#[test]
fn calibrate_writes_the_model_contract_and_never_its_input() {
    let dir = temp_dir("calibrate");
    let trial = simulate_into(&dir);
    let before = std::fs::read(&trial).unwrap();
    let out = dir.join("hand.json");
    let o = handkin(&[
        "calibrate",
        trial.to_str().unwrap(),
        "--method",
        "cfs",
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v = json_of(&o);
    assert_eq!(std::fs::read(&trial).unwrap(), before);
    let written: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(v, written, "--json prints what --out writes");
    for seg in [
        "forearm",
        "dorsum",
        "thumb_mc",
        "thumb_pp",
        "thumb_dp",
        "index_pp",
        "index_mp",
        "index_dp",
        "little_dp",
    ] {
        assert!(v["segments"][seg]["markers"].is_object(), "segment {seg}");
    }
    for (j, parent, dof) in [
        ("wrist", "forearm", 2),
        ("thumb_tm", "dorsum", 2),
        ("thumb_mcp", "thumb_mc", 1),
        ("thumb_ip", "thumb_pp", 1),
        ("ring_mcp", "dorsum", 2),
        ("ring_pip", "ring_pp", 1),
        ("ring_dip", "ring_mp", 1),
    ] {
        let jj = &v["joints"][j];
        assert_eq!(jj["parent"], parent, "{j}");
        for k in ["center", "center_in_parent"] {
            assert_eq!(jj[k].as_array().unwrap().len(), 3, "{j} {k}");
        }
        for k in ["axes", "axes_in_parent"] {
            assert_eq!(jj[k]["flexion"].as_array().unwrap().len(), 3, "{j} {k}");
            assert_eq!(jj[k]["abduction"].is_array(), dof == 2, "{j} {k}");
        }
    }
    assert_eq!(v["method"], "cfs");
    assert!(v["warnings"].is_array());
    // --out onto the input is refused.
    let o = handkin(&[
        "calibrate",
        trial.to_str().unwrap(),
        "--out",
        trial.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(std::fs::read(&trial).unwrap(), before);
}

#[test]
fn calibrate_gives_regions_and_gate_checks_and_checks_its_targets() {
    let dir = temp_dir("calibrate-regions");
    let trial = simulate_into(&dir);
    let o = handkin(&[
        "calibrate",
        trial.to_str().unwrap(),
        "--method",
        "geometric",
        "--bootstrap",
        "12",
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v = json_of(&o);
    assert_eq!(v["bootstrap"]["replicates"], 12);
    assert_eq!(v["bootstrap"]["refit_method"], "geometric");
    for (id, jj) in v["joints"].as_object().unwrap() {
        let semi = jj["confidence"]["center"]["semi_axes_mm"]
            .as_array()
            .unwrap();
        assert_eq!(semi.len(), 3, "{id}");
        assert!(
            jj["confidence"]["flexion"]["half_angle_deg"]
                .as_f64()
                .unwrap()
                > 0.0
        );
        let check = &jj["rom_check"][0];
        assert!(check["expected_error"].as_f64().unwrap() >= 0.0, "{id}");
        assert!(["mm", "deg"].contains(&check["unit"].as_str().unwrap()));
    }
    // The summary names the regions.
    let o = handkin(&[
        "calibrate",
        trial.to_str().unwrap(),
        "--method",
        "cfs",
        "--bootstrap",
        "10",
    ]);
    assert!(o.status.success());
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("95% centre mm") && text.contains("bootstrap replicates"),
        "{text}"
    );
    // --bootstrap 0: no regions at all.
    let o = handkin(&[
        "calibrate",
        trial.to_str().unwrap(),
        "--method",
        "cfs",
        "--bootstrap",
        "0",
        "--json",
    ]);
    let v = json_of(&o);
    assert!(v.get("bootstrap").is_none());
    assert!(v["joints"]["wrist"].get("confidence").is_none());
    // A target must be a positive number.
    let o = handkin(&["calibrate", trial.to_str().unwrap(), "--target-axis-deg=-1"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&o.stderr)
            .contains("--target-axis-deg -1 must be a positive number")
    );
}

#[test]
fn coverage_counts_the_regions_that_hold_the_truth() {
    let o = handkin(&[
        "coverage",
        "--trials",
        "2",
        "--bootstrap",
        "10",
        "--method",
        "cfs",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("| wrist |") && text.contains("| little_dip |"),
        "{text}"
    );
    assert!(text.contains("**all regions**"), "{text}");
    let o = handkin(&["coverage", "--trials", "0"]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn export_markers_adds_the_joint_centres_and_axes_to_the_trial() {
    let dir = temp_dir("export");
    let trial = simulate_into(&dir);
    let model = dir.join("hand.json");
    let o = handkin(&[
        "calibrate",
        trial.to_str().unwrap(),
        "--method",
        "geometric",
        "--out",
        model.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let m: Value = serde_json::from_str(&std::fs::read_to_string(&model).unwrap()).unwrap();
    for (ext, tol) in [("trc", 1e-5), ("c3d", 1e-3)] {
        let out = dir.join(format!("with_joints.{ext}"));
        let o = handkin(&[
            "export-markers",
            trial.to_str().unwrap(),
            "--model",
            model.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(
            o.status.success(),
            "{ext}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let data = handkin_io::read_markers(&out).unwrap();
        // 42 protocol markers, then per joint a centre and two axis ends, two more for 2-DoF joints.
        assert_eq!(data.n_markers(), 42 + 16 * 3 + 6 * 2, "{ext}");
        let i = data.marker_index("wrist_CoR").unwrap();
        let p = data.trajectory(i)[0].unwrap();
        let c: Vec<f64> = m["joints"]["wrist"]["center"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        let d = ((p.x - c[0]).powi(2) + (p.y - c[1]).powi(2) + (p.z - c[2]).powi(2)).sqrt();
        // The model's lab centre is at its reference pose, fitted over the
        // first 0.25 s; the exported marker follows frame 0's own pose, which
        // carries that frame's noise (1 mm uniform: 0.29 mm SD per coordinate).
        assert!(
            d < 1.0,
            "{ext}: wrist_CoR at frame 0 is {d} mm from the model's centre"
        );
        let plus = data.trajectory(data.marker_index("index_pip_FLEX+").unwrap())[5].unwrap();
        let minus = data.trajectory(data.marker_index("index_pip_FLEX-").unwrap())[5].unwrap();
        assert!(
            ((plus - minus).norm() - 40.0).abs() < 2.0 * tol,
            "{ext}: axis ends 40 mm apart"
        );
    }
    // The input is never the output.
    let o = handkin(&[
        "export-markers",
        trial.to_str().unwrap(),
        "--model",
        model.to_str().unwrap(),
        "--out",
        trial.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn protocol_check_accepts_a_sparse_set_and_lists_every_fault_of_a_bad_one() {
    let sparse = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../protocols/sparse-2marker.toml")
        .to_string_lossy()
        .into_owned();
    let o = handkin(&["protocol", "--check", &sparse]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.starts_with("protocol sparse-2marker (32 markers)"),
        "{out}"
    );
    assert!(
        out.contains("the hierarchical calibration cannot serve it"),
        "{out}"
    );
    assert!(
        out.contains("segment index_pp has 2 markers; its technical frame needs 3"),
        "{out}"
    );

    let dir = temp_dir("protocol-check");
    let bad = dir.join("bad.toml");
    let text = std::fs::read_to_string(&sparse)
        .unwrap()
        .replace("index_mp = [\"D2_MP1\", \"D2_MP2\"]", "")
        .replace("\"D5_DP\"", "\"D4_DP\"")
        .replace("wrist = \"two-axis\"", "wrist = \"universal\"");
    std::fs::write(&bad, text).unwrap();
    let o = handkin(&["protocol", "--check", bad.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    for want in [
        "3 faults in the protocol:",
        "\n  the index finger is listed in part:",
        "\n  marker \"D4_DP\" is on both ring_dp and little_dp",
        "\n  joint wrist: unknown model \"universal\"",
    ] {
        assert!(err.contains(want), "{want:?} in {err}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn huge_counts_and_clashing_outputs_are_refused_before_any_work() {
    // Issue 14, item 11: these used to abort allocating, overflow, or write
    // the report over the model after the work was done.
    let d = temp_dir("bounds");
    let sim = d.join("sim");
    let s = handkin(&[
        "simulate",
        "--out",
        sim.to_str().unwrap(),
        "--duration",
        "2",
        "--rate",
        "50",
    ]);
    assert!(s.status.success(), "{}", String::from_utf8_lossy(&s.stderr));
    let trial = sim.join("trial.trc");
    let trial = trial.to_str().unwrap();
    let model = d.join("hand.json");
    let model = model.to_str().unwrap();
    for (args, want) in [
        (
            vec!["calibrate", trial, "--bootstrap", "1000000000"],
            "--bootstrap 1000000000 is above the cap",
        ),
        (
            vec!["calibrate", trial, "--bootstrap", "18446744073709551615"],
            "above the cap",
        ),
        (
            vec!["calibrate", trial, "--out", model, "--report", model],
            "--out and --report are the same file",
        ),
        (
            vec!["calibrate", trial, "--out", "/no/such/dir/hand.json"],
            "does not exist",
        ),
        (
            vec![
                "reproduce",
                "fig7",
                "--trials",
                "4294967295",
                "--out",
                d.to_str().unwrap(),
            ],
            "--trials 4294967295 is above the cap",
        ),
        (
            vec![
                "simulate",
                "--duration",
                "1e9",
                "--out",
                d.to_str().unwrap(),
            ],
            "above the cap",
        ),
    ] {
        let o = handkin(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: {err}");
        // Refused before the work: no model was written.
        assert!(!Path::new(model).exists(), "{args:?} wrote {model}");
    }
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn a_left_hand_under_the_default_protocol_is_calibrated_as_left_and_an_explicit_right_is_refused() {
    // Issue 14, item 6.
    let d = temp_dir("side");
    let sim = d.join("sim");
    let s = handkin(&[
        "simulate",
        "--out",
        sim.to_str().unwrap(),
        "--side",
        "left",
        "--duration",
        "4",
        "--rate",
        "50",
    ]);
    assert!(s.status.success(), "{}", String::from_utf8_lossy(&s.stderr));
    let trial = sim.join("trial.trc");
    let trial = trial.to_str().unwrap();
    let model = d.join("hand.json");
    let o = handkin(&[
        "calibrate",
        trial,
        "--method",
        "geometric",
        "--bootstrap",
        "0",
        "--out",
        model.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let m: Value = serde_json::from_str(&std::fs::read_to_string(&model).unwrap()).unwrap();
    assert_eq!(m["side"], "left");
    assert!(String::from_utf8_lossy(&o.stderr).contains("side left read from the markers"));
    let o = handkin(&["calibrate", trial, "--side", "right", "--bootstrap", "0"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("the markers are a left hand's"));
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn a_reader_that_closes_the_pipe_ends_the_output_quietly() {
    // `handkin protocol --print-default | head -0`: the reader closes the
    // pipe before handkin writes; handkin stops as a Unix tool does
    // (SIGPIPE's status, 141), with no panic on stderr.
    use std::process::{Command, Stdio};
    // The pipe's read end is closed before the process starts, so its first
    // write fails whatever the timing (closing it after the spawn raced the
    // process's write into the pipe's buffer, and the run then exited 0).
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let child = Command::new(env!("CARGO_BIN_EXE_handkin"))
        .args(["protocol", "--print-default"])
        .stdout(writer)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(out.status.code(), Some(141), "{stderr}");
}
