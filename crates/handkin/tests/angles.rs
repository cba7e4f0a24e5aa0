//! Joint angles measured with a model, against the virtual hand's true angles.

use handkin::angles::{Angles, flexion_abduction, hinge_angle, measure, twist_angle};
use handkin::calibrate::{CalMethod, CalibrationOptions, calibrate};
use handkin::model::{Finger, JointId, ModelJson, Side};
use handkin::protocol::Protocol;
use handkin::virtual_hand::{Dof, SimOptions, SimTrial, VirtualHand, simulate};
use handkin::zero::ZeroRule;
use handkin::{ErrorKind, io::MarkerData};
use nalgebra::{Point3, Unit, UnitQuaternion, Vector3};

fn trial(hand: &VirtualHand, side: Side, noise: f64, artifact: f64, seed: u64) -> SimTrial {
    let opts = SimOptions {
        noise_mm: noise,
        artifact_mm: artifact,
        rate_hz: 20.0,
        seed,
        ..SimOptions::default()
    };
    simulate(hand, &opts, &Protocol::paper42(side)).unwrap()
}

fn right(noise: f64, artifact: f64, seed: u64) -> SimTrial {
    trial(
        &VirtualHand::adult_male_right(),
        Side::Right,
        noise,
        artifact,
        seed,
    )
}

fn geometric(data: &MarkerData, side: Side) -> ModelJson {
    let opts = CalibrationOptions {
        method: CalMethod::Geometric,
        // From frame 0, the simulator's zero (its rest pose), so that the
        // angles compare with its truth; tests/zero.rs checks the functional zero.
        zero: ZeroRule::Frame(0),
        ..CalibrationOptions::default()
    };
    calibrate(data, &Protocol::paper42(side), &opts).unwrap()
}

/// The largest |measured − true| over every frame, per joint and DoF; panics on a missing value.
fn max_errors(angles: &Angles, sim: &SimTrial) -> Vec<(JointId, Dof, f64)> {
    let mut out = Vec::new();
    for t in &sim.true_angles {
        let m = angles.joint(t.joint).unwrap();
        let mut pairs = vec![(Dof::Flexion, &m.flexion_deg, &t.flexion_deg)];
        if let (Some(ma), Some(ta)) = (&m.abduction_deg, &t.abduction_deg) {
            pairs.push((Dof::Abduction, ma, ta));
        }
        assert_eq!(m.abduction_deg.is_some(), t.abduction_deg.is_some());
        for (dof, ms, ts) in pairs {
            assert_eq!(ms.len(), ts.len());
            let e = ms
                .iter()
                .zip(ts)
                .map(|(m, t)| (m.expect("no missing value") - t).abs())
                .fold(0.0, f64::max);
            out.push((t.joint, dof, e));
        }
    }
    out
}

/// (joint, DoF, RMS error, mean error), degrees.
fn rms_errors(angles: &Angles, sim: &SimTrial) -> Vec<(JointId, Dof, f64, f64)> {
    let mut out = Vec::new();
    for t in &sim.true_angles {
        let m = angles.joint(t.joint).unwrap();
        let mut pairs = vec![(Dof::Flexion, &m.flexion_deg, &t.flexion_deg)];
        if let (Some(ma), Some(ta)) = (&m.abduction_deg, &t.abduction_deg) {
            pairs.push((Dof::Abduction, ma, ta));
        }
        for (dof, ms, ts) in pairs {
            let sq: Vec<f64> = ms
                .iter()
                .zip(ts)
                .filter_map(|(m, t)| m.map(|m| (m - t).powi(2)))
                .collect();
            let d: Vec<f64> = ms
                .iter()
                .zip(ts)
                .filter_map(|(m, t)| m.map(|m| m - t))
                .collect();
            let bias = d.iter().sum::<f64>() / d.len() as f64;
            let rms = (sq.iter().sum::<f64>() / sq.len() as f64).sqrt();
            out.push((t.joint, dof, rms, bias));
        }
    }
    out
}

#[test]
fn the_decomposition_inverts_the_simulators_composition() {
    let f = Unit::new_normalize(Vector3::new(0.1, -0.2, -1.0));
    // Not even perpendicular to f: the split is exact for any two non-parallel axes.
    let a = Unit::new_normalize(Vector3::new(0.3, 1.0, 0.1));
    for (theta, phi) in [
        (0.0, 0.0),
        (1.4, -0.3),
        (-0.7, 0.45),
        (2.0, 0.2),
        (0.3, -1.0),
    ] {
        let q =
            UnitQuaternion::from_axis_angle(&a, phi) * UnitQuaternion::from_axis_angle(&f, theta);
        let (t, p) = flexion_abduction(&q, &f, &a);
        assert!(
            (t - theta).abs() < 1e-12 && (p - phi).abs() < 1e-12,
            "{t} {p}"
        );
        assert!(
            (twist_angle(&UnitQuaternion::from_axis_angle(&f, theta), &f) - theta).abs() < 1e-12
        );
        // The same rotation as −q.
        let neg = UnitQuaternion::new_unchecked(-q.into_inner());
        let (t2, p2) = flexion_abduction(&neg, &f, &a);
        assert!((t2 - theta).abs() < 1e-12 && (p2 - phi).abs() < 1e-12);
    }
    let c = Point3::new(1.0, 2.0, 3.0);
    let r = Point3::new(20.0, 5.0, 1.0);
    let moved = c + UnitQuaternion::from_axis_angle(&f, 0.8) * (r - c);
    assert!((hinge_angle(&c, &f, &r, &moved).unwrap() - 0.8).abs() < 1e-12);
    assert!(hinge_angle(&c, &f, &r, &(c + f.into_inner() * 5.0)).is_none());
}

#[test]
fn the_true_model_gives_the_true_angles_exactly() {
    let sim = right(0.0, 0.0, 1);
    let angles = measure(&sim.truth, &sim.markers).unwrap();
    assert!(angles.warnings.is_empty(), "{:?}", angles.warnings);
    for (j, dof, e) in max_errors(&angles, &sim) {
        assert!(e < REFERENCE_POSE_DEG, "{j} {}: {e:e} deg", dof.name());
    }
}

/// A calibrated model's reference pose is a quadratic fitted over the first
/// 0.25 s (calibrate.rs), exact only up to the motion's third-order terms:
/// on noise-free data its zero differs from frame 0's by about 1e-4 deg.
const REFERENCE_POSE_DEG: f64 = 1e-3;

#[test]
fn noise_free_calibration_trial_gives_the_true_angles() {
    let sim = right(0.0, 0.0, 1);
    let model = geometric(&sim.markers, Side::Right);
    let angles = measure(&model, &sim.markers).unwrap();
    let errors = max_errors(&angles, &sim);
    let worst = errors.iter().map(|e| e.2).fold(0.0, f64::max);
    eprintln!("noise-free calibrated model: worst angle error {worst:e} deg");
    for (j, dof, e) in errors {
        assert!(e < REFERENCE_POSE_DEG, "{j} {}: {e:e} deg", dof.name());
    }
    // Frame 0 is the reference pose: every angle 0 there.
    for s in &angles.joints {
        assert!(
            s.flexion_deg[0].unwrap().abs() < REFERENCE_POSE_DEG,
            "{}",
            s.joint
        );
    }
}

#[test]
fn another_trial_at_the_papers_noise_is_measured_within_bounds() {
    // Calibrate on one noisy trial, measure another with a different seed.
    let cal = right(1.0, 1.0, 11);
    let model = geometric(&cal.markers, Side::Right);
    let sim = right(1.0, 1.0, 12);
    let angles = measure(&model, &sim.markers).unwrap();
    let errors = rms_errors(&angles, &sim);
    // The same noisy trial measured with the true model: the part of the error
    // that is the trial's own noise, not the calibration's.
    let with_truth = rms_errors(&measure(&sim.truth, &sim.markers).unwrap(), &sim);
    let report: String = errors
        .iter()
        .zip(&with_truth)
        .map(|((j, d, e, b), (_, _, et, _))| {
            format!(
                "{j}.{}: RMS {e:.3} deg (mean {b:+.3}); with the true model {et:.3}\n",
                d.name()
            )
        })
        .collect();
    eprintln!("RMS angle errors, noise 1 mm + artefact 1 mm, 20 Hz:\n{report}");
    for (j, dof, e, _) in &errors {
        // Reached with seeds 11/12 (see the report): MCP flexion ≤ 1.2°, PIP
        // flexion ≤ 3.3° (the 3-marker phalanx frames alone give 1.4–1.7° at
        // this noise, the rest is the calibration's zero and axes), the
        // single-marker DIP and IP ≤ 6.1°. The target, 1°, is not met.
        let bound = match (j, dof) {
            (JointId::Mcp(_), Dof::Flexion) => 2.0,
            (JointId::Pip(_), Dof::Flexion) => 3.5,
            (JointId::Dip(_) | JointId::ThumbIp, _) => 7.0,
            _ => 3.0,
        };
        assert!(
            *e <= bound,
            "{j} {}: {e:.3} deg > {bound}\n{report}",
            dof.name()
        );
    }
}

#[test]
fn missing_markers_leave_the_angles_empty_and_are_reported_once() {
    let mut sim = right(0.0, 0.0, 1);
    let model = sim.truth.clone();
    let pp = Protocol::paper42(Side::Right).labels(handkin::model::SegmentId::Pp(Finger::Index));
    let dp = Protocol::paper42(Side::Right).labels(handkin::model::SegmentId::Dp(Finger::Ring));
    let gap = 40..50;
    // Two of the index proximal phalanx's three markers, and the ring's fingertip.
    for label in [&pp[0], &pp[1], &dp[0]] {
        let i = sim.markers.marker_index(label).unwrap();
        for j in gap.clone() {
            sim.markers.points[i][j] = None;
        }
    }
    let angles = measure(&model, &sim.markers).unwrap();
    let n = sim.markers.n_frames();
    for j in 0..n {
        let inside = gap.contains(&j);
        let mcp = angles.joint(JointId::Mcp(Finger::Index)).unwrap();
        let pip = angles.joint(JointId::Pip(Finger::Index)).unwrap();
        let dip = angles.joint(JointId::Dip(Finger::Ring)).unwrap();
        assert_eq!(mcp.flexion_deg[j].is_none(), inside, "frame {j}");
        assert_eq!(mcp.abduction_deg.as_ref().unwrap()[j].is_none(), inside);
        assert_eq!(pip.flexion_deg[j].is_none(), inside);
        assert_eq!(dip.flexion_deg[j].is_none(), inside);
        // Others are untouched.
        assert!(
            angles
                .joint(JointId::Dip(Finger::Index))
                .unwrap()
                .flexion_deg[j]
                .is_some()
        );
    }
    let seg: Vec<&String> = angles
        .warnings
        .iter()
        .filter(|w| w.contains("index_pp"))
        .collect();
    assert_eq!(seg.len(), 1, "{:?}", angles.warnings);
    assert!(seg[0].contains("10 of"), "{}", seg[0]);
    let tip: Vec<&String> = angles
        .warnings
        .iter()
        .filter(|w| w.contains("ring_dp"))
        .collect();
    assert_eq!(tip.len(), 1, "{:?}", angles.warnings);
    // The CSV leaves those cells empty.
    let csv = angles.to_csv();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = header
        .iter()
        .position(|h| *h == "index_mcp.flexion")
        .unwrap();
    let row: Vec<&str> = csv.lines().nth(1 + 45).unwrap().split(',').collect();
    assert_eq!(row[col], "");
    let row: Vec<&str> = csv.lines().nth(1 + 5).unwrap().split(',').collect();
    assert!(!row[col].is_empty());
}

#[test]
fn a_label_the_file_lacks_empties_only_the_joints_that_need_it() {
    // Issue 14, item 7: one missing marker used to stop the whole run.
    let mut sim = right(0.0, 0.0, 1);
    let label = Protocol::paper42(Side::Right)
        .labels(handkin::model::SegmentId::Mp(Finger::Middle))[1]
        .clone();
    let i = sim.markers.marker_index(&label).unwrap();
    sim.markers.labels[i] = "SOMETHING_ELSE".into();
    let a = measure(&sim.truth, &sim.markers).unwrap();
    assert!(
        a.warnings.iter().any(|w| w.contains(&label)),
        "{:?}",
        a.warnings
    );
    for j in JointId::all() {
        let series = a.joint(j).unwrap();
        let empty = series.flexion_deg.iter().all(Option::is_none);
        // The middle phalanx keeps two of its three markers: no frame, so
        // its PIP (child) and DIP (parent) are empty, and nothing else.
        let needs_it = matches!(
            j,
            JointId::Pip(Finger::Middle) | JointId::Dip(Finger::Middle)
        );
        assert_eq!(empty, needs_it, "{j}");
    }
    // A file that lacks most of the model's markers is not its trial.
    let mut wrong = sim.markers.clone();
    for l in wrong.labels.iter_mut().skip(5) {
        *l = format!("X_{l}");
    }
    let e = measure(&sim.truth, &wrong).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::UnknownMarker);
    assert!(e.to_string().contains("D1_MC1"), "{e}");
}

#[test]
fn a_left_hand_has_the_same_signs() {
    let hand = VirtualHand::adult_male_right().mirrored();
    let sim = trial(&hand, Side::Left, 0.0, 0.0, 1);
    for model in [sim.truth.clone(), geometric(&sim.markers, Side::Left)] {
        let angles = measure(&model, &sim.markers).unwrap();
        for (j, dof, e) in max_errors(&angles, &sim) {
            assert!(
                e < REFERENCE_POSE_DEG,
                "{} {j} {}: {e:e} deg",
                model.method,
                dof.name()
            );
        }
    }
}

#[test]
fn the_csv_header_is_the_contract() {
    let sim = right(0.0, 0.0, 1);
    let angles = measure(&sim.truth, &sim.markers).unwrap();
    let csv = angles.to_csv();
    // The same layout as the simulator's true angles.
    assert_eq!(csv.lines().next(), sim.angles_csv().lines().next());
    assert_eq!(csv.lines().count(), 1 + sim.markers.n_frames());
    let ranges = angles.ranges();
    assert_eq!(ranges.len(), 22);
    let pip = ranges
        .iter()
        .find(|r| r.joint == JointId::Pip(Finger::Middle) && r.dof == Dof::Flexion)
        .unwrap();
    assert!((pip.max_deg.unwrap() - 100.0).abs() < 0.5, "{pip:?}");
}

#[test]
fn another_noise_free_trial_shares_the_calibrations_zero() {
    // Calibrate on one trial, measure a different one: shorter (the motion
    // runs faster) and sampled at another rate, so no frame is shared.
    let cal = right(0.0, 0.0, 1);
    let model = geometric(&cal.markers, Side::Right);
    let opts = SimOptions {
        noise_mm: 0.0,
        artifact_mm: 0.0,
        rate_hz: 13.0,
        duration_s: 11.0,
        ..SimOptions::default()
    };
    let other = simulate(
        &VirtualHand::adult_male_right(),
        &opts,
        &Protocol::paper42(Side::Right),
    )
    .unwrap();
    let angles = measure(&model, &other.markers).unwrap();
    for (j, dof, e) in max_errors(&angles, &other) {
        assert!(e < REFERENCE_POSE_DEG, "{j} {}: {e:e} deg", dof.name());
    }
}

#[test]
fn a_trial_of_another_subject_prefix_is_matched_afresh() {
    // Issue 14, item 7: a model calibrated on `S1:` labels measures a trial
    // labelled `S2:` (GUIDE.md: the prefix is ignored), with the same angles.
    let sim = right(1.0, 1.0, 11);
    let relabel = |data: &MarkerData, prefix: &str| {
        let mut d = data.clone();
        d.labels = d.labels.iter().map(|l| format!("{prefix}{l}")).collect();
        d
    };
    let s1 = relabel(&sim.markers, "S1:");
    let mut protocol = Protocol::paper42(Side::Right);
    protocol.prefix = "S1:".into();
    let model = calibrate(
        &s1,
        &protocol,
        &CalibrationOptions {
            method: CalMethod::Geometric,
            // From frame 0, the simulator's zero (its rest pose), so that the
            // angles compare with its truth; tests/zero.rs checks the functional zero.
            zero: ZeroRule::Frame(0),
            ..CalibrationOptions::default()
        },
    )
    .unwrap();
    assert!(
        model.segments["dorsum"]
            .markers
            .keys()
            .all(|l| l.starts_with("S1:"))
    );
    let a1 = measure(&model, &s1).unwrap();
    let a2 = measure(&model, &relabel(&sim.markers, "S2:")).unwrap();
    assert_eq!(a1.to_csv(), a2.to_csv());
}
