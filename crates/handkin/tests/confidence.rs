//! The bootstrap's confidence regions and the range-of-motion gate, on the
//! virtual hand.

use handkin::calibrate::{CalMethod, CalibrationOptions, calibrate, calibrate_full};
use handkin::coverage::coverage;
use handkin::model::{JointId, Side};
use handkin::protocol::Protocol;
use handkin::uncertainty::{MODEL_ERROR_DEG, MODEL_ERROR_MM, prediction_radius2};
use handkin::virtual_hand::{Dof, HandMotion, SimOptions, SimTrial, VirtualHand, simulate};
use nalgebra::{Point3, Unit, Vector3};

fn protocol() -> Protocol {
    Protocol::paper42(Side::Right)
}

fn trial(noise: f64, artifact: f64, seed: u64, motion: HandMotion) -> SimTrial {
    let opts = SimOptions {
        noise_mm: noise,
        artifact_mm: artifact,
        rate_hz: 20.0,
        seed,
        motion,
        ..SimOptions::default()
    };
    simulate(&VirtualHand::adult_male_right(), &opts, &protocol()).unwrap()
}

fn opts(bootstrap: usize) -> CalibrationOptions {
    CalibrationOptions {
        method: CalMethod::Geometric,
        bootstrap,
        ..CalibrationOptions::default()
    }
}

fn p(a: [f64; 3]) -> Point3<f64> {
    Point3::new(a[0], a[1], a[2])
}

fn v(a: [f64; 3]) -> Vector3<f64> {
    Vector3::new(a[0], a[1], a[2])
}

#[test]
fn every_joint_gets_its_regions_and_the_same_seed_gives_the_same_bits() {
    let sim = trial(1.0, 1.0, 11, HandMotion::standard());
    let a = calibrate_full(&sim.markers, &protocol(), &opts(12)).unwrap();
    let info = a.model.bootstrap.as_ref().expect("bootstrap info");
    // At 20 Hz the thumb MCP's short arc is near the noise-to-motion refusal,
    // and a replicate may cross it: counted and warned about, never silent.
    assert_eq!(info.replicates, 12);
    assert!(info.succeeded >= 9, "{info:?}");
    if info.succeeded < 12 {
        assert!(
            a.model.warnings.iter().any(|w| w.starts_with(&format!(
                "bootstrap: {} of 12 replicates failed",
                12 - info.succeeded
            ))),
            "{:?}",
            a.model.warnings
        );
    }
    assert!(info.block_frames >= 1 && info.noise_sd_mm > 0.0, "{info:?}");
    for j in JointId::all() {
        let c = a.model.joints[&j.id()]
            .confidence
            .as_ref()
            .expect("regions");
        let e = c.center.as_ref().expect("centre region");
        assert!(
            e.semi_axes_mm.iter().all(|s| s.is_finite() && *s > 0.0),
            "{j}: {e:?}"
        );
        assert!(e.semi_axes_mm[0] >= e.semi_axes_mm[2]);
        let f = c.flexion.as_ref().expect("flexion cone");
        assert!(
            f.half_angle_deg > 0.0 && f.half_angle_deg <= 90.0,
            "{j}: {f:?}"
        );
        assert_eq!(c.abduction.is_some(), j.dof() == 2, "{j}");
    }
    let b = calibrate_full(&sim.markers, &protocol(), &opts(12)).unwrap();
    assert_eq!(a.model, b.model);
    // The regions change with the seed; the estimates do not (geometric is deterministic).
    let other = CalibrationOptions {
        seed: 99,
        ..opts(12)
    };
    let c = calibrate_full(&sim.markers, &protocol(), &other).unwrap();
    let w = &JointId::Wrist.id();
    assert_eq!(a.model.joints[w].center, c.model.joints[w].center);
    assert_ne!(a.model.joints[w].confidence, c.model.joints[w].confidence);
}

#[test]
fn without_a_bootstrap_there_are_no_regions_and_the_model_is_unchanged() {
    let sim = trial(1.0, 1.0, 12, HandMotion::standard());
    let with = calibrate(&sim.markers, &protocol(), &opts(12)).unwrap();
    let without = calibrate(&sim.markers, &protocol(), &opts(0)).unwrap();
    assert!(without.bootstrap.is_none());
    for j in JointId::all() {
        let (a, b) = (&with.joints[&j.id()], &without.joints[&j.id()]);
        assert!(b.confidence.is_none());
        assert_eq!(a.center, b.center, "{j}");
        assert_eq!(a.axes, b.axes, "{j}");
    }
}

/// On noise-free data the bootstrap's spread is at round-off, so each region
/// is the model-error term alone ([`MODEL_ERROR_MM`], [`MODEL_ERROR_DEG`]):
/// a sphere and a circular cone of that σ at the prediction radius, which
/// hold the exact answer.
#[test]
fn noise_free_data_give_regions_of_the_model_error_alone_that_hold_the_truth() {
    let sim = trial(0.0, 0.0, 13, HandMotion::standard());
    let cal = calibrate_full(&sim.markers, &protocol(), &opts(12)).unwrap();
    for j in JointId::all() {
        let (est, truth) = (&cal.model.joints[&j.id()], &sim.truth.joints[&j.id()]);
        let c = est.confidence.as_ref().unwrap();
        let e = c.center.as_ref().unwrap();
        let sphere = e.radius2.sqrt() * MODEL_ERROR_MM;
        for s in e.semi_axes_mm {
            assert!((s - sphere).abs() < 1e-3, "{j}: {e:?}");
        }
        assert_eq!(e.model_error_mm, MODEL_ERROR_MM);
        assert!(e.contains(&p(est.center), &p(truth.center)), "{j}");
        let f = c.flexion.as_ref().unwrap();
        let circle = prediction_radius2(2, 12).sqrt() * MODEL_ERROR_DEG;
        for s in f.semi_axes_deg {
            assert!((s - circle).abs() < 1e-3, "{j}: {f:?}");
        }
        let (ef, tf) = (v(est.axes.flexion), v(truth.axes.flexion));
        assert!(f.contains(&Unit::new_normalize(ef), &tf), "{j}");
    }
}

#[test]
fn residual_series_cover_every_frame_of_every_fit() {
    let sim = trial(1.0, 1.0, 14, HandMotion::standard());
    let cal = calibrate_full(&sim.markers, &protocol(), &opts(0)).unwrap();
    // 16 fits: 6 centres (wrist, TM, MCPs) and 10 axes (PIPs, DIPs, thumb MCP
    // and IP); the two-axis fits of the 2-DoF joints use rotations, not markers.
    assert_eq!(cal.residuals.len(), 16);
    let n = sim.markers.n_frames();
    for r in &cal.residuals {
        assert_eq!(r.values_mm.len(), n, "{}", r.joint);
        let present: Vec<f64> = r.values_mm.iter().flatten().copied().collect();
        assert!(present.len() > n / 10, "{} {}", r.joint, r.fit);
        let rms = (present.iter().map(|x| x * x).sum::<f64>() / present.len() as f64).sqrt();
        // 1 mm uniform noise: sd 0.29 mm per coordinate; the residuals are of that order.
        assert!(rms > 0.05 && rms < 2.0, "{} {}: {rms}", r.joint, r.fit);
    }
    assert_eq!(cal.rate_hz, 20.0);
}

#[test]
fn a_short_pip_range_is_warned_with_the_range_that_would_do() {
    // The index PIP flexes to a quarter of its usual peak.
    let mut motion = HandMotion::standard();
    for e in &mut motion.excursions {
        if e.joint == JointId::Pip(handkin::model::Finger::Index) && e.dof == Dof::Flexion {
            e.peak_deg *= 0.25;
        }
    }
    let sim = trial(1.0, 0.0, 15, motion);
    let model = calibrate(&sim.markers, &protocol(), &opts(0)).unwrap();
    let pip = &model.joints["index_pip"];
    let check = &pip.rom_check[0];
    assert_eq!(check.quantity, "flexion axis");
    assert!(check.rom_deg < 40.0, "{check:?}");
    assert!(check.expected_error > 1.0, "{check:?}");
    let w = check.warning.as_ref().expect("a warning");
    println!("the gate says: {w}");
    assert!(w.starts_with("index PIP: flexion range"), "{w}");
    assert!(model.warnings.contains(w));
    // The full-range PIPs of the other fingers pass at this noise.
    let middle = &model.joints["middle_pip"].rom_check[0];
    assert!(middle.warning.is_none(), "{middle:?}");
    assert!(middle.expected_error < check.expected_error);
    // Every joint is checked once: its centre, or its hinge axis.
    for j in JointId::all() {
        let n = model.joints[&j.id()].rom_check.len();
        assert_eq!(n, 1, "{j}");
    }
}

#[test]
fn without_noise_or_artefact_the_regions_cover_the_truth() {
    // A small run of the coverage check (VALIDATION.md reports 100 trials):
    // with noise alone, the regions must hold the truth most of the time.
    let sim = SimOptions {
        rate_hz: 20.0,
        artifact_mm: 0.0,
        ..SimOptions::default()
    };
    let c = coverage(
        &VirtualHand::adult_male_right(),
        &protocol(),
        &sim,
        &opts(20),
        4,
    )
    .unwrap();
    let all = c.overall();
    assert_eq!(all.trials, 4 * (16 + 16 + 6));
    assert!(all.rate() >= 0.8, "{}", c.markdown());
}

#[test]
fn a_segment_whose_markers_deform_is_named_with_the_joints_it_carries() {
    let mut sim = trial(1.0, 0.0, 16, HandMotion::standard());
    let clean = calibrate(&sim.markers, &protocol(), &opts(0)).unwrap();
    assert!(
        !clean.warnings.iter().any(|w| w.starts_with("segment ")),
        "{:?}",
        clean.warnings
    );
    // Extra independent jitter (±1.5 mm uniform) on the index proximal phalanx's markers.
    let labels = protocol().labels(handkin::model::SegmentId::Pp(handkin::model::Finger::Index));
    let mut state = 0x2545_f491_4f6c_dd1d_u64;
    let mut jitter = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        3.0 * ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5)
    };
    for l in &labels {
        let i = sim.markers.marker_index(l).unwrap();
        for p in sim.markers.points[i].iter_mut().flatten() {
            *p += Vector3::new(jitter(), jitter(), jitter());
        }
    }
    let model = calibrate(&sim.markers, &protocol(), &opts(0)).unwrap();
    let w = model
        .warnings
        .iter()
        .find(|w| w.starts_with("segment index_pp:"))
        .unwrap_or_else(|| panic!("{:?}", model.warnings));
    assert!(w.contains("(index PIP)"), "{w}");
    assert!(
        !model
            .warnings
            .iter()
            .any(|w| w.starts_with("segment middle_pp")),
        "{:?}",
        model.warnings
    );
}

#[test]
fn a_left_hand_with_gaps_gets_regions_that_hold_its_truth_when_noise_free() {
    // Noise-free left hand, with 5% of every marker's samples missing (never
    // frame 0, the reference pose): the bootstrap must cope with the gaps and
    // the mirrored signs, and its regions must hold the exact answer.
    let opts_sim = SimOptions {
        noise_mm: 0.0,
        artifact_mm: 0.0,
        rate_hz: 20.0,
        seed: 17,
        ..SimOptions::default()
    };
    let protocol = Protocol::paper42(Side::Left);
    let mut sim = simulate(
        &VirtualHand::adult_male_right().mirrored(),
        &opts_sim,
        &protocol,
    )
    .unwrap();
    for (m, traj) in sim.markers.points.iter_mut().enumerate() {
        for (f, p) in traj.iter_mut().enumerate().skip(1) {
            if (f * 7 + m * 13) % 20 == 0 {
                *p = None;
            }
        }
    }
    let cal = calibrate_full(&sim.markers, &protocol, &opts(20)).unwrap();
    let info = cal.model.bootstrap.as_ref().unwrap();
    // A replicate can lose the thumb IP's short arc (its refit parallel to the
    // thumb MCP axis then has too little range): counted and warned, never silent.
    assert!(info.succeeded >= 10, "{:?}", cal.model.warnings);
    assert_eq!(
        info.succeeded < 20,
        cal.model
            .warnings
            .iter()
            .any(|w| w.contains("replicates failed and were left out")),
        "{:?}",
        cal.model.warnings
    );
    for j in JointId::all() {
        let (est, truth) = (&cal.model.joints[&j.id()], &sim.truth.joints[&j.id()]);
        let c = est.confidence.as_ref().unwrap();
        let e = c.center.as_ref().unwrap();
        assert!(e.contains(&p(est.center), &p(truth.center)), "{j}: {e:?}");
        if let (Some(cone), Some(a), Some(t)) =
            (&c.abduction, est.axes.abduction, truth.axes.abduction)
        {
            assert!(
                cone.contains(&Unit::new_normalize(v(a)), &v(t)),
                "{j} abduction"
            );
        }
    }
}

#[test]
fn a_single_centres_region_holds_the_simulated_truth_most_of_the_time() {
    use handkin::fit::{CenterMethod, CenterOptions, fit_center};
    use handkin::io::{FileFormat, MarkerData, Units};
    use handkin::joint::center_region;
    use handkin::sim::JointTrial;
    // The paper's single joint (Fig. 7 layout), 40° of flexion with ±10° of
    // abduction and 1 mm noise, no artefact: 40 trials.
    let labels: Vec<String> = ["P1", "P2", "P3"].iter().map(|s| s.to_string()).collect();
    let opts = CenterOptions::with_method(CenterMethod::Geometric);
    let mut inside = 0;
    let trials = 40;
    for k in 0..trials {
        let sim = JointTrial::center(40.0, 1.0, 0.0, 100 + k);
        let t = sim.markers().unwrap();
        let data = MarkerData {
            source: format!("sim-{k}"),
            labels: labels.clone(),
            rate_hz: sim.rate_hz,
            first_frame: 1,
            declared_units: Units::Millimetres,
            points: t.samples().to_vec(),
            warnings: Vec::new(),
            format: FileFormat::Trc,
            software: None,
        };
        let fit = fit_center(&t, &opts).unwrap();
        let region = center_region(&data, &labels, None, &opts, &fit, 30, 7)
            .unwrap()
            .expect("a region");
        assert_eq!(region.succeeded, 30);
        if region.ellipsoid.contains(&fit.center, &sim.true_center()) {
            inside += 1;
        }
    }
    println!("single centre: {inside} of {trials} regions hold the truth");
    // 95% nominal; 34 is the 5% quantile of a binomial(40, 0.95). These seeds
    // give 38 (the same check over 100 trials with 100 replicates: 92).
    assert!(inside >= 34, "{inside} of {trials}");
}
