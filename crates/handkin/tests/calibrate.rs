//! The whole-hand calibration against the virtual hand's truth.

use handkin::calibrate::{CalMethod, CalibrationOptions, calibrate};
use handkin::model::{JointId, ModelJson, Side};
use handkin::protocol::Protocol;
use handkin::virtual_hand::{SimOptions, SimTrial, VirtualHand, simulate};
use handkin::{ErrorKind, io::MarkerData};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

fn trial(noise: f64, artifact: f64, rate_hz: f64, seed: u64) -> SimTrial {
    let opts = SimOptions {
        noise_mm: noise,
        artifact_mm: artifact,
        rate_hz,
        seed,
        ..SimOptions::default()
    };
    simulate(
        &VirtualHand::adult_male_right(),
        &opts,
        &Protocol::paper42(Side::Right),
    )
    .unwrap()
}

fn opts(method: CalMethod) -> CalibrationOptions {
    CalibrationOptions {
        method,
        ..CalibrationOptions::default()
    }
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Signed angle: the flexion axes must also point the same way.
fn signed_angle(a: [f64; 3], b: [f64; 3]) -> f64 {
    (a[0] * b[0] + a[1] * b[1] + a[2] * b[2])
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees()
}

fn errors(model: &ModelJson, truth: &ModelJson, j: JointId) -> (f64, f64) {
    let (m, t) = (&model.joints[&j.id()], &truth.joints[&j.id()]);
    (
        dist(m.center, t.center),
        signed_angle(m.axes.flexion, t.axes.flexion),
    )
}

/// The reference pose's bias on noise-free data (a quadratic fitted over the
/// first 0.25 s of a trial whose forearm moves in the lab: about 2e-3 mm and
/// 1e-3 deg at 20 Hz), mm and degrees.
const REFERENCE_LAB_MM: f64 = 0.01;
const REFERENCE_LAB_DEG: f64 = 0.01;

#[test]
fn noise_free_trials_recover_every_joint_exactly_with_every_method() {
    let sim = trial(0.0, 0.0, 20.0, 1);
    for m in CalMethod::ALL {
        let model = calibrate(&sim.markers, &Protocol::paper42(Side::Right), &opts(m)).unwrap();
        assert_eq!(model.joints.len(), 16);
        for j in JointId::all() {
            let (dc, da) = errors(&model, &sim.truth, j);
            // Lab values go through the reference pose, a quadratic over the
            // first 0.25 s that is exact only up to the motion's third-order
            // terms (REFERENCE_LAB_*); values in the parent's frame do not.
            assert!(dc < REFERENCE_LAB_MM, "{m} {j}: centre {dc:e} mm");
            assert!(da < REFERENCE_LAB_DEG, "{m} {j}: flexion axis {da:e} deg");
            let (mj, tj) = (&model.joints[&j.id()], &sim.truth.joints[&j.id()]);
            assert!(
                dist(mj.center_in_parent, tj.center_in_parent) < 1e-6,
                "{m} {j}: centre in parent"
            );
            if let (Some(a), Some(b)) = (mj.axes.abduction, tj.axes.abduction) {
                assert!(
                    signed_angle(a, b) < REFERENCE_LAB_DEG,
                    "{m} {j}: abduction {}",
                    signed_angle(a, b)
                );
            }
            assert_eq!(mj.axes.abduction.is_some(), j.dof() == 2, "{j}");
        }
    }
}

#[test]
fn at_the_papers_noise_the_errors_stay_within_bounds() {
    // 1 mm uniform noise and the 1 mm dorsum artefact (paper, "Kinematic Chain").
    let sim = trial(1.0, 1.0, 100.0, 7);
    let model = calibrate(
        &sim.markers,
        &Protocol::paper42(Side::Right),
        &opts(CalMethod::Geometric),
    )
    .unwrap();
    let mut report = String::new();
    for j in JointId::all() {
        let (dc, da) = errors(&model, &sim.truth, j);
        report.push_str(&format!("{j}: {dc:.2} mm, {da:.2} deg\n"));
        // The paper's phased motion. The issue-12 limits (what a plain
        // least-squares calibration reaches) for the joints whose markers it
        // moves enough: wrist, TM, MCPs, PIPs. The one-marker DIPs and the
        // thumb's MCP and IP move 40–70° in under 2 s of the 15 s here; their
        // limits are checked on the coupled motion (tests/coupled.rs), and
        // here only that they come out finite and on the right side.
        let (c_max, a_max) = match j {
            JointId::Wrist => (1.0, 2.0),
            JointId::ThumbTm => (1.5, 3.0),
            JointId::Mcp(_) => (2.0, 3.0),
            JointId::Pip(_) => (2.5, 1.5),
            JointId::Dip(_) | JointId::ThumbMcp | JointId::ThumbIp => (f64::MAX, 90.0),
        };
        assert!(dc < c_max && da < a_max, "{j}: {dc} mm, {da} deg\n{report}");
    }
    eprintln!("{report}");
}

#[test]
fn a_rigid_motion_of_the_whole_trial_moves_the_model_with_it() {
    let iso = Isometry3::from_parts(
        Translation3::new(-400.0, 150.0, 60.0),
        UnitQuaternion::from_euler_angles(0.5, -0.2, 2.5),
    );
    let p = Protocol::paper42(Side::Right);
    // At 1 mm the closed form's single-marker DIP axes are ill-posed (two nearly
    // equal eigenvalues), so round-off alone can move them: cfs is checked at
    // 0.3 mm, where every axis is determined, and geometric at the paper's noise.
    for (m, noise) in [(CalMethod::Cfs, 0.3), (CalMethod::Geometric, 1.0)] {
        let sim = trial(noise, noise, 25.0, 3);
        let mut moved: MarkerData = sim.markers.clone();
        for mk in moved.points.iter_mut() {
            for q in mk.iter_mut().flatten() {
                *q = iso * *q;
            }
        }
        let a = calibrate(&sim.markers, &p, &opts(m)).unwrap();
        let b = calibrate(&moved, &p, &opts(m)).unwrap();
        for j in JointId::all() {
            let (ja, jb) = (&a.joints[&j.id()], &b.joints[&j.id()]);
            let c = iso * Point3::from(ja.center);
            let dc = dist([c.x, c.y, c.z], jb.center);
            // As for the axes below: round-off, amplified along the thumb's poorly determined axis.
            assert!(dc < 1e-3, "{m} {j}: {dc} mm");
            let f = iso.rotation * Vector3::from(ja.axes.flexion);
            let da = signed_angle([f.x, f.y, f.z], jb.axes.flexion);
            // Levenberg–Marquardt stops when the cost stalls at round-off (~1e-8 rad), and a
            // poorly determined axis (the thumb IP's) amplifies that: 1e-3 deg still catches
            // any frame-convention error, which would show as degrees.
            assert!(da < 1e-3, "{m} {j}: {da} deg");
            // In the parent's technical frame nothing changes.
            assert!(
                dist(ja.center_in_parent, jb.center_in_parent) < 1e-3,
                "{m} {j}"
            );
        }
    }
}

#[test]
fn missing_protocol_markers_are_named() {
    let sim = trial(0.5, 0.0, 20.0, 4);
    let mut data = sim.markers.clone();
    for l in data.labels.iter_mut() {
        if l == "D3_MP2" || l == "WRS" {
            *l = format!("{l}_renamed");
        }
    }
    let e = calibrate(
        &data,
        &Protocol::paper42(Side::Right),
        &opts(CalMethod::Cfs),
    )
    .unwrap_err();
    assert_eq!(e.kind(), ErrorKind::UnknownMarker);
    let msg = e.to_string();
    assert!(
        msg.contains("\"D3_MP2\"")
            && msg.contains("\"WRS\"")
            && msg.contains("2 of the protocol's 42"),
        "{msg}"
    );
    assert!(
        msg.contains("D3_MP2_renamed"),
        "the closest label is suggested: {msg}"
    );
}

#[test]
fn the_same_seed_gives_the_same_model() {
    let sim = trial(1.0, 1.0, 20.0, 5);
    let p = Protocol::paper42(Side::Right);
    let a = calibrate(&sim.markers, &p, &opts(CalMethod::Esm)).unwrap();
    let b = calibrate(&sim.markers, &p, &opts(CalMethod::Esm)).unwrap();
    assert_eq!(
        serde_json::to_string(&a).unwrap(),
        serde_json::to_string(&b).unwrap()
    );
}

#[test]
fn a_left_hand_goes_through_the_same_code_and_comes_out_exact() {
    let opts_sim = SimOptions {
        noise_mm: 0.0,
        artifact_mm: 0.0,
        rate_hz: 20.0,
        ..SimOptions::default()
    };
    let protocol = Protocol::paper42(Side::Left);
    let sim = simulate(
        &VirtualHand::adult_male_right().mirrored(),
        &opts_sim,
        &protocol,
    )
    .unwrap();
    let model = calibrate(&sim.markers, &protocol, &opts(CalMethod::Geometric)).unwrap();
    assert_eq!(model.side, Side::Left);
    for j in JointId::all() {
        let (dc, da) = errors(&model, &sim.truth, j);
        assert!(
            dc < REFERENCE_LAB_MM && da < REFERENCE_LAB_DEG,
            "{j}: {dc} mm, {da} deg"
        );
        let (mj, tj) = (&model.joints[&j.id()], &sim.truth.joints[&j.id()]);
        if let (Some(a), Some(b)) = (mj.axes.abduction, tj.axes.abduction) {
            // Signed: positive abduction means the same (radial) on both hands.
            assert!(
                signed_angle(a, b) < REFERENCE_LAB_DEG,
                "{j}: abduction {} deg",
                signed_angle(a, b)
            );
        }
    }
}

#[test]
fn a_trial_in_metres_gives_the_same_model_in_mm() {
    let sim = trial(1.0, 1.0, 20.0, 8);
    // The same trial written as TRC text in metres, then read back.
    let d = &sim.markers;
    let mut text = format!(
        "PathFileType\t4\t(X/Y/Z)\tm.trc\nDataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\n{}\t{}\t{}\t{}\tm\nFrame#\tTime",
        d.rate_hz,
        d.rate_hz,
        d.n_frames(),
        d.n_markers()
    );
    for l in &d.labels {
        text.push_str(&format!("\t{l}\t\t"));
    }
    text.push_str("\n\t");
    for k in 1..=d.n_markers() {
        text.push_str(&format!("\tX{k}\tY{k}\tZ{k}"));
    }
    text.push_str("\n\n");
    for f in 0..d.n_frames() {
        text.push_str(&format!("{}\t{}", f + 1, d.time_of(f)));
        for m in 0..d.n_markers() {
            match d.points[m][f] {
                Some(p) => text.push_str(&format!(
                    "\t{:.12}\t{:.12}\t{:.12}",
                    p.x / 1e3,
                    p.y / 1e3,
                    p.z / 1e3
                )),
                None => text.push_str("\t\t\t"),
            }
        }
        text.push('\n');
    }
    let metres = handkin::io::parse_trc(&text, "m.trc").unwrap();
    let p = Protocol::paper42(Side::Right);
    let a = calibrate(&sim.markers, &p, &opts(CalMethod::Geometric)).unwrap();
    let b = calibrate(&metres, &p, &opts(CalMethod::Geometric)).unwrap();
    for j in JointId::all() {
        let d = dist(a.joints[&j.id()].center, b.joints[&j.id()].center);
        // 12 decimals of metres are 1e-9 mm: the model agrees to well under a micrometre.
        assert!(d < 1e-4, "{j}: {d} mm");
    }
}

#[test]
fn a_trial_in_the_wrong_units_is_refused_and_the_likely_unit_named() {
    // Issue 14, item 5: a TRC in metres labelled mm reported "no motion", and
    // a C3D declaring m while holding mm put the wrist 300 m away.
    let sim = trial(1.0, 1.0, 50.0, 3);
    let protocol = Protocol::paper42(Side::Right);
    for (scale, want) in [
        (1e-3, "likely in metres"),
        (1e3, "millimetres declared as metres"),
    ] {
        let mut data = sim.markers.clone();
        for track in &mut data.points {
            for p in track.iter_mut().flatten() {
                *p = Point3::from(p.coords * scale);
            }
        }
        for method in [CalMethod::Geometric, CalMethod::Chain] {
            let e = calibrate(&data, &protocol, &opts(method)).unwrap_err();
            assert_eq!(e.kind(), ErrorKind::Request);
            assert!(e.to_string().contains(want), "{scale} {method}: {e}");
        }
    }
    // The right units pass the check.
    assert!(calibrate(&sim.markers, &protocol, &opts(CalMethod::Geometric)).is_ok());
}

#[test]
fn the_side_is_read_from_the_markers_whatever_side_the_protocol_says() {
    // Issue 14, item 6: a left hand calibrated with the default (right)
    // protocol recorded "right" with no warning. The geometry says which.
    use handkin::calibrate::side_from_geometry;
    let sim = trial(1.0, 1.0, 50.0, 5);
    let left_hand = VirtualHand::adult_male_right().mirrored();
    let left = simulate(
        &left_hand,
        &SimOptions {
            rate_hz: 50.0,
            seed: 5,
            ..SimOptions::default()
        },
        &Protocol::paper42(Side::Left),
    )
    .unwrap();
    for (data, truth) in [(&sim.markers, Side::Right), (&left.markers, Side::Left)] {
        for said in [Side::Right, Side::Left] {
            let model =
                calibrate(data, &Protocol::paper42(said), &opts(CalMethod::Geometric)).unwrap();
            assert_eq!(
                side_from_geometry(&model),
                Some(truth),
                "{truth:?} said {said:?}"
            );
            // A contradiction travels with the model as a warning.
            let warned = model.warnings.iter().any(|w| w.contains("markers are a"));
            assert_eq!(warned, said != truth, "{:?}", model.warnings);
        }
    }
    let chain = calibrate(
        &left.markers,
        &Protocol::paper42(Side::Right),
        &opts(CalMethod::Chain),
    );
    assert_eq!(side_from_geometry(&chain.unwrap()), Some(Side::Left));
}
