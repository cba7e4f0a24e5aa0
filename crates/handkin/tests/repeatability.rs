//! Repeatability over trials: zero for identical models, blind to where the
//! hand lies in the lab, small for simulated trials of one hand.

use handkin::calibrate::{CalMethod, CalibrationOptions, calibrate};
use handkin::io::MarkerData;
use handkin::model::{ModelJson, Side};
use handkin::protocol::Protocol;
use handkin::repeatability::{Repeatability, accuracy, repeatability};
use handkin::virtual_hand::{SimOptions, SimTrial, VirtualHand, simulate};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

fn trial(noise: f64, artifact: f64, seed: u64) -> SimTrial {
    let opts = SimOptions {
        noise_mm: noise,
        artifact_mm: artifact,
        rate_hz: 20.0,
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

fn model(data: &MarkerData, method: CalMethod) -> ModelJson {
    let opts = CalibrationOptions {
        method,
        ..CalibrationOptions::default()
    };
    calibrate(data, &Protocol::paper42(Side::Right), &opts).unwrap()
}

/// The largest spread of any kind over every joint.
fn largest(r: &Repeatability) -> (f64, f64) {
    let mut c: f64 = 0.0;
    let mut a: f64 = 0.0;
    for j in &r.joints {
        c = c.max(j.center_sd_mm);
        for s in j.center_principal_sd_mm {
            c = c.max(s);
        }
        a = a.max(j.flexion.sd_deg);
        if let Some(ab) = &j.abduction {
            a = a.max(ab.sd_deg);
        }
    }
    (c, a)
}

#[test]
fn identical_models_spread_nothing() {
    let m = model(&trial(1.0, 1.0, 5).markers, CalMethod::Geometric);
    let models: Vec<(String, ModelJson)> =
        (0..3).map(|k| (format!("t{k}.trc"), m.clone())).collect();
    let r = repeatability(&models).unwrap();
    assert_eq!(r.joints.len(), 16, "{:?}", r.notes);
    assert!(r.notes.is_empty(), "{:?}", r.notes);
    assert_eq!(r.estimates.len(), 3 * 16);
    for j in &r.joints {
        assert_eq!(j.n, 3);
        assert_eq!(
            j.abduction.is_some(),
            j.joint.ends_with("mcp") && j.joint != "thumb_mcp"
                || j.joint == "wrist"
                || j.joint == "thumb_tm"
        );
    }
    let (c, a) = largest(&r);
    assert!(c <= 1e-9 && a <= 1e-9, "{c} mm, {a} deg");
}

#[test]
fn fewer_than_two_models_is_an_error() {
    let m = model(&trial(1.0, 1.0, 5).markers, CalMethod::Geometric);
    assert!(repeatability(&[("a".into(), m)]).is_err());
    assert!(repeatability(&[]).is_err());
}

/// Each segment's technical frame re-chosen by its own rigid motion: the
/// alignment of the templates must undo it exactly.
#[test]
fn the_alignment_undoes_a_change_of_every_technical_frame() {
    let m = model(&trial(1.0, 1.0, 6).markers, CalMethod::Geometric);
    let mut moved = m.clone();
    let moves: Vec<(String, Isometry3<f64>)> = moved
        .segments
        .keys()
        .enumerate()
        .map(|(i, s)| {
            let x = i as f64;
            (
                s.clone(),
                Isometry3::from_parts(
                    Translation3::new(10.0 * x, -3.0 * x, 7.0),
                    UnitQuaternion::from_euler_angles(0.1 * x, -0.3, 0.2 * x + 0.5),
                ),
            )
        })
        .collect();
    for (s, iso) in &moves {
        for p in moved.segments.get_mut(s).unwrap().markers.values_mut() {
            *p = (iso * Point3::from(*p)).coords.into();
        }
        for j in moved.joints.values_mut().filter(|j| &j.parent == s) {
            j.center_in_parent = (iso * Point3::from(j.center_in_parent)).coords.into();
            let ax = &mut j.axes_in_parent;
            ax.flexion = (iso.rotation * Vector3::from(ax.flexion)).into();
            ax.abduction = ax
                .abduction
                .map(|a| (iso.rotation * Vector3::from(a)).into());
        }
    }
    let r = repeatability(&[("a".into(), m), ("b".into(), moved)]).unwrap();
    assert_eq!(r.joints.len(), 16);
    let (c, a) = largest(&r);
    assert!(c <= 1e-9 && a <= 1e-9, "{c} mm, {a} deg");
}

/// The whole trial moved in the lab before calibrating: nothing changes in
/// the common frame.
///
/// Levenberg–Marquardt (geometric) stops when its cost stalls at round-off,
/// which leaves differences of ~1e-5 mm between the two calibrations before
/// any alignment; the evolution strategy and the closed forms reproduce
/// themselves to ~1e-9, so they are the ones that can test the alignment at
/// 1e-6. The closed form is run at 0.3 mm, where its single-marker DIP axes
/// are well posed (see the calibration's own rigid-motion test).
#[test]
fn a_rigid_motion_of_the_whole_trial_changes_nothing() {
    let iso = Isometry3::from_parts(
        Translation3::new(-400.0, 150.0, 60.0),
        UnitQuaternion::from_euler_angles(0.5, -0.2, 2.5),
    );
    for (method, noise) in [(CalMethod::Esm, 1.0), (CalMethod::Cfs, 0.3)] {
        let sim = trial(noise, noise, 3);
        let mut moved = sim.markers.clone();
        for mk in moved.points.iter_mut() {
            for q in mk.iter_mut().flatten() {
                *q = iso * *q;
            }
        }
        let a = model(&sim.markers, method);
        let b = model(&moved, method);
        // The lab positions do differ: the test is not trivial.
        let (ca, cb) = (a.joints["wrist"].center, b.joints["wrist"].center);
        assert!((ca[0] - cb[0]).abs() > 10.0);
        let r = repeatability(&[("a".into(), a), ("b".into(), b)]).unwrap();
        assert_eq!(r.joints.len(), 16);
        let (c, ang) = largest(&r);
        // The iterative fits stop at a relative step, not at round-off.
        assert!(c <= 1e-4 && ang <= 1e-4, "{method}: {c} mm, {ang} deg");
    }
}

#[test]
fn four_simulated_trials_of_one_hand() {
    let models: Vec<(String, ModelJson)> = (0..4u64)
        .map(|k| {
            let sim = trial(1.0, 1.0, 100 + k);
            (
                format!("seed{k}"),
                model(&sim.markers, CalMethod::Geometric),
            )
        })
        .collect();
    let r = repeatability(&models).unwrap();
    assert_eq!(r.joints.len(), 16, "{:?}", r.notes);
    let mut report = String::new();
    for j in &r.joints {
        assert_eq!(j.n, 4);
        let sd = j.center_principal_sd_mm;
        assert!(sd.iter().all(|s| s.is_finite() && *s >= 0.0), "{j:?}");
        assert!(sd[0] >= sd[1] && sd[1] >= sd[2]);
        // The principal SDs add up to the RMS distance.
        let sum = (sd[0] * sd[0] + sd[1] * sd[1] + sd[2] * sd[2]).sqrt();
        assert!((sum - j.center_sd_mm).abs() < 1e-9 * (1.0 + sum));
        assert!(j.center_sd_mm.is_finite() && j.center_sd_mm > 0.0, "{j:?}");
        assert!(
            j.flexion.sd_deg.is_finite() && j.flexion.sd_deg > 0.0,
            "{j:?}"
        );
        if let Some(ab) = &j.abduction {
            assert!(ab.sd_deg.is_finite() && ab.sd_deg > 0.0, "{j:?}");
        }
        report += &format!(
            "{:<12} centre {:7.3} mm [{:.3} {:.3} {:.3}]  flexion {:7.3} deg  abduction {}\n",
            j.joint,
            j.center_sd_mm,
            sd[0],
            sd[1],
            sd[2],
            j.flexion.sd_deg,
            j.abduction
                .map(|a| format!("{:.3} deg", a.sd_deg))
                .unwrap_or_else(|| "-".into())
        );
    }
    eprintln!("{report}");
    let wrist = r.joint("wrist").unwrap();
    assert!(wrist.center_sd_mm < 5.0, "{report}");
}

#[test]
fn simulated_trials_of_the_virtual_hand() {
    let sim = SimOptions {
        rate_hz: 20.0,
        ..SimOptions::default()
    };
    let cal = CalibrationOptions {
        method: CalMethod::Cfs,
        ..CalibrationOptions::default()
    };
    let r = handkin::repeatability::simulated(
        &VirtualHand::adult_male_right(),
        &Protocol::paper42(Side::Right),
        &sim,
        &cal,
        3,
    )
    .unwrap();
    assert_eq!(r.trials.len(), 3);
    assert_eq!(r.trials[1], format!("sim-seed-{}", sim.seed + 1));
    assert_eq!(r.joints.len(), 16);
    assert!(r.joints.iter().all(|j| j.n == 3 && j.center_sd_mm > 0.0));
    let c = r.estimates.iter().filter(|e| e.trial == 2).count();
    assert_eq!(c, 16);
}

/// The truth against itself, with every technical frame re-chosen in one
/// copy: the alignment carries the truth into the common frame exactly, so
/// every error is zero.
#[test]
fn the_truth_has_no_error_against_itself() {
    let truth = trial(1.0, 1.0, 8).truth;
    let mut moved = truth.clone();
    let segs: Vec<String> = moved.segments.keys().cloned().collect();
    for (i, s) in segs.iter().enumerate() {
        let x = i as f64;
        let iso = Isometry3::from_parts(
            Translation3::new(4.0 * x, 7.0, -2.0 * x),
            UnitQuaternion::from_euler_angles(0.2 * x, 0.4, -0.1 * x),
        );
        for p in moved.segments.get_mut(s).unwrap().markers.values_mut() {
            *p = (iso * Point3::from(*p)).coords.into();
        }
        for j in moved.joints.values_mut().filter(|j| &j.parent == s) {
            j.center_in_parent = (iso * Point3::from(j.center_in_parent)).coords.into();
            let ax = &mut j.axes_in_parent;
            ax.flexion = (iso.rotation * Vector3::from(ax.flexion)).into();
            ax.abduction = ax
                .abduction
                .map(|a| (iso.rotation * Vector3::from(a)).into());
        }
    }
    let models = vec![
        ("moved".to_string(), moved),
        ("truth".to_string(), truth.clone()),
    ];
    let r = repeatability(&models).unwrap();
    let acc = accuracy(&r, &models[0].1, &truth).unwrap();
    assert_eq!(acc.len(), 16);
    for a in &acc {
        assert_eq!(a.n, 2);
        let worst = [
            a.center_rms_mm,
            a.center_bias_mm,
            a.flexion_rms_deg,
            a.flexion_bias_deg,
            a.abduction_rms_deg.unwrap_or(0.0),
            a.abduction_bias_deg.unwrap_or(0.0),
        ]
        .into_iter()
        .fold(0.0, f64::max);
        assert!(worst < 1e-6, "{a:?}");
        assert_eq!(
            a.abduction_rms_deg.is_some(),
            r.joint(&a.joint).unwrap().abduction.is_some()
        );
    }
}

/// Accuracy beside repeatability on calibrated trials: the centre's RMS error
/// splits into the bias and the spread, and no RMS error is below its spread.
#[test]
fn rms_error_is_bias_and_spread() {
    let sims: Vec<SimTrial> = (0..3u64).map(|k| trial(1.0, 1.0, 40 + k)).collect();
    let models: Vec<(String, ModelJson)> = sims
        .iter()
        .enumerate()
        .map(|(k, s)| (format!("t{k}"), model(&s.markers, CalMethod::Geometric)))
        .collect();
    let r = repeatability(&models).unwrap();
    let acc = accuracy(&r, &models[0].1, &sims[0].truth).unwrap();
    assert_eq!(acc.len(), 16);
    for a in &acc {
        let j = r.joint(&a.joint).unwrap();
        let split = (a.center_bias_mm.powi(2) + j.center_sd_mm.powi(2)).sqrt();
        assert!(
            (a.center_rms_mm - split).abs() < 1e-9 * (1.0 + split),
            "{}: {} vs {split}",
            a.joint,
            a.center_rms_mm
        );
        // Angles: the unit mean minimises the squared chords 2 − 2 cos θ, not θ²,
        // so the split holds to first order only; the RMS angle from the true
        // axis is still not below the spread about the mean, to within 2% (the
        // chord and the angle differ by θ²/24 relatively: under 1% up to 25°).
        assert!(
            a.flexion_rms_deg >= 0.98 * j.flexion.sd_deg,
            "{}: {} vs {}",
            a.joint,
            a.flexion_rms_deg,
            j.flexion.sd_deg
        );
        assert!(a.center_rms_mm > 0.0 && a.center_rms_mm.is_finite());
    }
    // A wrong truth is seen: the same trials against a truth moved 5 mm.
    let mut off = sims[0].truth.clone();
    for j in off.joints.values_mut() {
        j.center_in_parent[0] += 5.0;
    }
    let acc_off = accuracy(&r, &models[0].1, &off).unwrap();
    for (a, b) in acc.iter().zip(&acc_off) {
        assert!((b.center_bias_mm - a.center_bias_mm).abs() <= 5.0 + 1e-9);
        assert!(b.center_bias_mm > 5.0 - a.center_bias_mm - 1e-9, "{b:?}");
    }
}
