//! The varied coverage harness (issue 15): the artefact's shapes, the seed
//! sets, the draws, the determinism of a run and the counting by class.

use handkin::calibrate::{CalMethod, CalibrationOptions};
use handkin::coverage::{
    Count, JointSample, Quantity, Sample, SeedSet, TrialDraw, VARIED_ARTIFACT_MM, VARIED_NOISE_MM,
    VariedCoverage, VariedSettings, VariedTrial, coverage_varied,
};
use handkin::experiments::chain_compare::Class;
use handkin::io::MarkerData;
use handkin::model::{Finger, JointId, SegmentId, Side};
use handkin::protocol::Protocol;
use handkin::sim::NoiseModel;
use handkin::virtual_hand::{ArtifactShape, Dof, HandMotion, SimOptions, VirtualHand, simulate};
use handkin::{Error, ErrorKind};
use nalgebra::{Point3, Vector3};

/// A short, coarse trial: enough for a calibration, fast enough for a test.
fn quick(seeds: SeedSet, trials: usize) -> VariedSettings {
    VariedSettings {
        duration_s: 6.0,
        rate_hz: 50.0,
        ..VariedSettings::new(seeds, trials)
    }
}

fn quick_cal() -> CalibrationOptions {
    CalibrationOptions {
        method: CalMethod::Geometric,
        bootstrap: 10,
        ..CalibrationOptions::default()
    }
}

fn right() -> Protocol {
    Protocol::paper42(Side::Right)
}

/// FNV-1a over the bits of every sample.
fn fingerprint(data: &MarkerData) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for p in data.points.iter().flatten() {
        let p = p.expect("the simulator leaves no gaps");
        for v in [p.x, p.y, p.z] {
            for b in v.to_bits().to_le_bytes() {
                h ^= u64::from(b);
                h = h.wrapping_mul(0x0000_0100_0000_01b3);
            }
        }
    }
    h
}

fn dorsum(data: &MarkerData, f: usize) -> Vec<Point3<f64>> {
    right()
        .labels(SegmentId::Dorsum)
        .iter()
        .map(|l| data.trajectory(data.marker_index(l).unwrap())[f].unwrap())
        .collect()
}

fn sim(shape: ArtifactShape, artifact_mm: f64) -> handkin::virtual_hand::SimTrial {
    let opts = SimOptions {
        noise_mm: 0.0,
        artifact_mm,
        rate_hz: 20.0,
        ..SimOptions::default()
    };
    let hand = VirtualHand::adult_male_right().with_artifact_shape(shape);
    simulate(&hand, &opts, &right()).unwrap()
}

#[test]
fn the_default_artefact_is_the_ramp_and_its_trial_is_unchanged() {
    // The default hand's trial, fingerprinted bit for bit. The value was taken
    // with this option in place; the same trial written by `handkin simulate`
    // before the option existed matched it to the TRC's last digit.
    let opts = SimOptions {
        duration_s: 3.0,
        rate_hz: 50.0,
        ..SimOptions::default()
    };
    let hand = VirtualHand::adult_male_right();
    assert_eq!(hand.artifact_shape, ArtifactShape::Ramp);
    let a = simulate(&hand, &opts, &right()).unwrap();
    let b = simulate(
        &hand.with_artifact_shape(ArtifactShape::Ramp),
        &opts,
        &right(),
    )
    .unwrap();
    assert_eq!(a, b);
    assert_eq!(fingerprint(&a.markers), STORED_DEFAULT_FINGERPRINT);
    // A subject keeps the ramp too.
    assert_eq!(VirtualHand::subject(3).artifact_shape, ArtifactShape::Ramp);
}

/// [`fingerprint`] of the default hand, 3 s at 50 Hz, default noise and
/// artefact, on x86-64 Linux (the trigonometry of another platform's libm
/// may differ in its last bit).
const STORED_DEFAULT_FINGERPRINT: u64 = 10_615_054_509_945_135_452;

#[test]
fn the_sinusoid_displaces_the_dorsum_both_ways() {
    let artifact = 1.5;
    let none = sim(ArtifactShape::Ramp, 0.0);
    let ramp = sim(ArtifactShape::Ramp, artifact);
    let sine = sim(ArtifactShape::Sinusoid, artifact);
    // Only the dorsum markers move, in both shapes.
    let dorsum_idx: Vec<usize> = right()
        .labels(SegmentId::Dorsum)
        .iter()
        .map(|l| none.markers.marker_index(l).unwrap())
        .collect();
    for m in 0..none.markers.labels.len() {
        if !dorsum_idx.contains(&m) {
            assert_eq!(none.markers.points[m], ramp.markers.points[m]);
            assert_eq!(none.markers.points[m], sine.markers.points[m]);
        }
    }
    let little = &none
        .true_angles
        .iter()
        .find(|a| a.joint == JointId::Mcp(Finger::Little))
        .unwrap()
        .flexion_deg;
    // The simulator's own largest value (the motion sampled finely).
    let peak = HandMotion::standard()
        .range_deg(JointId::Mcp(Finger::Little), Dof::Flexion)
        .1;
    let (mut most_negative, mut most_positive) = (0.0f64, 0.0f64);
    assert_eq!(little.len(), none.markers.n_frames());
    for (f, little_deg) in little.iter().enumerate() {
        let s = (little_deg / peak).clamp(0.0, 1.0);
        let (a, r, q) = (
            dorsum(&none.markers, f),
            dorsum(&ramp.markers, f),
            dorsum(&sine.markers, f),
        );
        for ((a, r), q) in a.iter().zip(&r).zip(&q) {
            let (dr, ds): (Vector3<f64>, Vector3<f64>) = (r - a, q - a);
            // Ramp: artefact · s; sinusoid: artefact · (2s − 1), along one direction.
            assert!(
                (dr.norm() - artifact * s).abs() < 1e-6,
                "frame {f}: ramp {}",
                dr.norm()
            );
            assert!(
                (ds.norm() - artifact * (2.0 * s - 1.0).abs()).abs() < 1e-6,
                "frame {f}: sinusoid {}",
                ds.norm()
            );
            // The direction, from the two shapes: ds − 2 dr = −artefact · d.
            let d = -(ds - 2.0 * dr) / artifact;
            assert!((d.norm() - 1.0).abs() < 1e-6, "frame {f}");
            let along = ds.dot(&d);
            if f == 0 {
                // At rest the sinusoid pushes the dorsum proximally by the whole amplitude.
                assert!((along + artifact).abs() < 1e-6, "{along}");
            }
            most_negative = most_negative.min(along);
            most_positive = most_positive.max(along);
            if s > 0.05 {
                assert!(dr.dot(&d) > 0.0, "frame {f}: the ramp pulls distally");
            }
        }
        if f == 0 {
            // At rest the ramp leaves the markers exactly where they are.
            assert!(
                r.iter().zip(&a).all(|(r, a)| r == a),
                "the ramp is 0 at rest"
            );
        }
    }
    assert!((most_negative + artifact).abs() < 1e-6, "{most_negative}");
    assert!(most_positive > 0.9 * artifact, "{most_positive}");
}

#[test]
fn the_artefact_shape_reads_and_writes_its_name() {
    for shape in ArtifactShape::ALL {
        assert_eq!(shape.name().parse::<ArtifactShape>(), Ok(shape));
    }
    assert!("square".parse::<ArtifactShape>().is_err());
    assert_eq!(ArtifactShape::Sinusoid.factor(0.0), -1.0);
    assert_eq!(ArtifactShape::Ramp.factor(0.25), 0.25);
}

#[test]
fn the_two_seed_sets_share_no_seed() {
    let last_tune = SeedSet::Tune.seed(SeedSet::SPAN - 1);
    assert!(last_tune < SeedSet::HeldOut.seed(0));
    for set in SeedSet::ALL {
        assert_eq!(set.name().parse::<SeedSet>(), Ok(set));
    }
    assert!("train".parse::<SeedSet>().is_err());
    // A run longer than a set is refused before any work.
    let e = coverage_varied(
        &right(),
        &quick_cal(),
        &quick(SeedSet::Tune, SeedSet::SPAN + 1),
    )
    .unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Request);
    let e = coverage_varied(&right(), &quick_cal(), &quick(SeedSet::Tune, 0)).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Request);
    let no_bootstrap = CalibrationOptions {
        bootstrap: 0,
        ..quick_cal()
    };
    let e = coverage_varied(&right(), &no_bootstrap, &quick(SeedSet::Tune, 1)).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Request);
    // Fewer replicates than the bootstrap needs for a region are refused too.
    let too_few = CalibrationOptions {
        bootstrap: handkin::uncertainty::MIN_REPLICATES - 1,
        ..quick_cal()
    };
    let e = coverage_varied(&right(), &too_few, &quick(SeedSet::Tune, 1)).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Request);
    // The draws of the two sets differ.
    let (t, h) = (
        TrialDraw::draw(&quick(SeedSet::Tune, 1), 0, 1),
        TrialDraw::draw(&quick(SeedSet::HeldOut, 1), 0, 1),
    );
    assert_eq!((t.seed, h.seed), (0, 1_000_000));
    assert_ne!(t.noise_seed, h.noise_seed);
    assert_ne!(t.calibration_seed, h.calibration_seed);
}

#[test]
fn the_draws_cover_their_documented_ranges() {
    let settings = quick(SeedSet::Tune, 300);
    let right_only = VariedSettings {
        left_hands: false,
        ..settings.clone()
    };
    let (mut shapes, mut models, mut sides) = (vec![], vec![], vec![]);
    for k in 0..300 {
        let d = TrialDraw::draw(&settings, k, 7);
        assert_eq!(d, TrialDraw::draw(&settings, k, 7), "seeded");
        assert!((VARIED_ARTIFACT_MM.0..=VARIED_ARTIFACT_MM.1).contains(&d.artifact_mm));
        assert!((VARIED_NOISE_MM.0..=VARIED_NOISE_MM.1).contains(&d.noise_mm));
        assert!(
            (170.0..=205.0).contains(&d.hand_length_mm),
            "{}",
            d.hand_length_mm
        );
        assert!(
            (69.9..=90.0 + 1e-6).contains(&d.tm_axes_deg),
            "{}",
            d.tm_axes_deg
        );
        shapes.push(d.artifact_shape);
        models.push(d.noise_model);
        sides.push(d.side);
        // Turning left hands off changes the side only.
        let r = TrialDraw::draw(&right_only, k, 7);
        assert_eq!(r.side, Side::Right);
        assert_eq!(TrialDraw { side: d.side, ..r }, d);
        // The trial's hand and settings are what was drawn.
        let hand = d.hand();
        assert_eq!((hand.side, hand.artifact_shape), (d.side, d.artifact_shape));
        let opts = d.sim_options(&settings);
        assert_eq!(opts.motion, HandMotion::coupled(d.seed));
        assert_eq!(
            (opts.noise_mm, opts.artifact_mm, opts.seed),
            (d.noise_mm, d.artifact_mm, d.noise_seed)
        );
    }
    let share = |n: usize| n as f64 / 300.0;
    for shape in ArtifactShape::ALL {
        let p = share(shapes.iter().filter(|s| **s == shape).count());
        assert!((0.4..0.6).contains(&p), "{shape}: {p}");
    }
    for model in [NoiseModel::Half, NoiseModel::Full, NoiseModel::Gauss] {
        let p = share(models.iter().filter(|m| **m == model).count());
        assert!((0.25..0.42).contains(&p), "{model}: {p}");
    }
    let p = share(sides.iter().filter(|s| **s == Side::Left).count());
    assert!((0.4..0.6).contains(&p), "left: {p}");
}

#[test]
fn a_run_is_the_same_twice_and_counts_every_region_once() {
    let settings = quick(SeedSet::HeldOut, 2);
    let a = coverage_varied(&right(), &quick_cal(), &settings).unwrap();
    let b = coverage_varied(&right(), &quick_cal(), &settings).unwrap();
    assert_eq!(a, b);
    assert_eq!(a.json(), b.json());
    assert_eq!(a.markdown(), b.markdown());
    assert_eq!(a.trials.len(), 2);
    assert_eq!(a.trials[1].draw.seed, 1_000_001);
    // Every joint of every trial, and the classes add up to the whole.
    let n = a.trials.len();
    for t in &a.trials {
        assert_eq!(t.joints.len(), 16, "{:?}", t.draw);
    }
    let overall = a.overall();
    let by_class: usize = Class::ALL
        .iter()
        .map(|c| {
            let s = a.class_summary(*c);
            s.count.trials
        })
        .sum();
    assert_eq!(by_class, overall.count.trials);
    assert_eq!(overall.count.trials, n * (2 * 16 + 6));
    // Regions were given (a bootstrap of 10 replicates or more).
    assert!(overall.missing < overall.count.trials / 2, "{overall:?}");
    let per_joint: usize = a
        .joint_table()
        .joints
        .iter()
        .map(|j| j.center.inside + j.flexion.inside + j.abduction.inside)
        .sum();
    assert_eq!(per_joint, overall.count.inside);
    let rows = a.class_rows();
    let regions = |c: Class, q: Quantity| {
        rows.iter()
            .find(|r| r.class == c && r.quantity == q)
            .map(|r| r.summary.count.trials)
    };
    assert_eq!(regions(Class::FingerMcp, Quantity::Center), Some(4 * n));
    assert_eq!(regions(Class::FingerMcp, Quantity::Abduction), Some(4 * n));
    assert_eq!(regions(Class::Pip, Quantity::Abduction), None);
    assert_eq!(regions(Class::Wrist, Quantity::Abduction), Some(n));
    assert_eq!(rows.len(), 3 * 3 + 4 * 2);
    let text = a.markdown();
    for want in [
        "| finger MCP | centre |",
        "| thumb TM | abduction axis |",
        "### Targets",
        "| **all** | all regions |",
    ] {
        assert!(text.contains(want), "{want}\n{text}");
    }
}

fn sample(inside: bool, error: f64, width: f64) -> Sample {
    Sample {
        inside: Some(inside),
        error,
        width: Some(width),
    }
}

#[test]
fn rates_widths_and_targets_are_counted_by_class() {
    // Two made-up trials: the wrist's regions always hold, the index MCP's
    // centre never, the index PIP has no region.
    let draw = TrialDraw::draw(&quick(SeedSet::Tune, 2), 0, 1);
    let joints = |k: f64| {
        vec![
            JointSample {
                joint: JointId::Wrist,
                center: sample(true, 0.5 * k, 2.0 * k),
                flexion: sample(true, 1.0, 3.0),
                abduction: Some(sample(true, 1.0, 5.0)),
            },
            JointSample {
                joint: JointId::Mcp(Finger::Index),
                center: sample(false, 1.0, 6.0),
                flexion: sample(true, 2.0, 9.0),
                abduction: Some(sample(false, 3.0, 9.0)),
            },
            JointSample {
                joint: JointId::Pip(Finger::Index),
                center: Sample {
                    inside: None,
                    error: 4.0,
                    width: None,
                },
                flexion: sample(true, 1.0, 7.0),
                abduction: None,
            },
        ]
    };
    let c = VariedCoverage {
        settings: quick(SeedSet::Tune, 2),
        method: "geometric".into(),
        bootstrap: 8,
        trials: vec![
            VariedTrial {
                draw,
                joints: joints(1.0),
            },
            VariedTrial {
                draw: TrialDraw {
                    index: 1,
                    seed: 1,
                    ..draw
                },
                joints: joints(2.0),
            },
        ],
    };
    let wrist = c.class_summary(Class::Wrist);
    assert_eq!(
        wrist.count,
        Count {
            inside: 6,
            trials: 6
        }
    );
    let mcp = c.class_summary(Class::FingerMcp);
    assert_eq!(
        mcp.count,
        Count {
            inside: 2,
            trials: 6
        }
    );
    let pip = c.class_summary(Class::Pip);
    // The two centres without a region count as misses.
    assert_eq!(
        (pip.count, pip.missing),
        (
            Count {
                inside: 2,
                trials: 4
            },
            2
        )
    );
    let centres = c.centers();
    // Wrist 2 and 4 mm, index MCP 6 and 6: median 5; the PIP gave none.
    assert_eq!(centres.median_width, 5.0);
    assert_eq!(
        centres.count,
        Count {
            inside: 2,
            trials: 6
        }
    );
    // Errors: 0.5, 1, 1, 1, 4, 4 → median 1.
    assert_eq!(centres.median_error, 1.0);
    let axes = c.axes();
    // 3, 5, 9, 9, 7 twice each: median 7.
    assert_eq!(axes.median_width, 7.0);
    let o = c.overall();
    assert_eq!(
        o.count,
        Count {
            inside: 10,
            trials: 16
        }
    );
    let targets = c.targets();
    let get = |what: &str| targets.iter().find(|t| t.what == what).unwrap().clone();
    assert!(!get("all regions").pass);
    assert!(get("wrist regions").pass);
    assert!(!get("finger MCP regions").pass);
    assert!(!get("median largest centre semi-axis (mm)").pass);
    assert!(!get("median cone half-angle (°)").pass);
    // A class without regions cannot pass.
    assert!(!get("DIP regions").pass);
}

#[test]
fn a_trial_that_cannot_run_is_an_error_naming_its_seed() {
    let bad = VariedSettings {
        rate_hz: 0.0,
        ..quick(SeedSet::HeldOut, 1)
    };
    let e: Error = coverage_varied(&right(), &quick_cal(), &bad).unwrap_err();
    assert!(e.to_string().contains("seed 1000000"), "{e}");
}
