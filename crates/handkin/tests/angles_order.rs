//! The order a 2-DoF joint's rotation is split in (issue 14, item 7): the
//! calibration finds which axis is fixed in the parent and records it
//! (`fixed_in_parent`); the angles follow it.

use handkin::angles::{
    Angles, TwoAxisOrder, flexion_abduction, flexion_abduction_in_order, measure,
    recorded_parent_axis, two_axis_angles,
};
use handkin::calibrate::{CalMethod, CalibrationOptions, calibrate};
use handkin::model::{JointId, ModelJson, Side};
use handkin::protocol::Protocol;
use handkin::virtual_hand::{Dof, HandMotion, SimOptions, SimTrial, VirtualHand, simulate};
use handkin::zero::ZeroRule;
use nalgebra::{Unit, UnitQuaternion, Vector3};

/// A small deterministic generator (SplitMix64), uniform in [0, 1).
struct Uniform(u64);

impl Uniform {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }

    fn between(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }

    fn direction(&mut self) -> Unit<Vector3<f64>> {
        loop {
            let v = Vector3::new(
                self.between(-1.0, 1.0),
                self.between(-1.0, 1.0),
                self.between(-1.0, 1.0),
            );
            if v.norm() > 0.1 && v.norm() <= 1.0 {
                return Unit::new_normalize(v);
            }
        }
    }
}

#[test]
fn either_order_is_split_exactly_for_any_two_non_parallel_axes() {
    let mut u = Uniform(14);
    let mut worst: f64 = 0.0;
    let mut tested = 0;
    while tested < 2000 {
        let (f, a) = (u.direction(), u.direction());
        // Any angle between the axes, perpendicular or not, but not near parallel.
        if f.dot(&a).abs() > 0.95 {
            continue;
        }
        tested += 1;
        // Flexion in (−π, π), abduction within ±80°: where the split is unique.
        let theta = u.between(-3.1, 3.1);
        let phi = u.between(-1.4, 1.4);
        let (rf, ra) = (
            UnitQuaternion::from_axis_angle(&f, theta),
            UnitQuaternion::from_axis_angle(&a, phi),
        );
        for (parent_axis, q) in [(Dof::Abduction, ra * rf), (Dof::Flexion, rf * ra)] {
            for q in [q, UnitQuaternion::new_unchecked(-q.into_inner())] {
                let (t, p) = flexion_abduction_in_order(&q, &f, &a, parent_axis);
                let e = (t - theta).abs().max((p - phi).abs());
                worst = worst.max(e);
                assert!(
                    e < 1e-9,
                    "{parent_axis:?} fixed: ({theta}, {phi}) split as ({t}, {p}); axes {f:?} {a:?}"
                );
            }
        }
        // The general split, and the old name for the abduction-first order.
        let (alpha, beta) = two_axis_angles(&(rf * ra), &f, &a);
        assert!((alpha - theta).abs() < 1e-9 && (beta - phi).abs() < 1e-9);
        assert_eq!(
            flexion_abduction(&(ra * rf), &f, &a),
            flexion_abduction_in_order(&(ra * rf), &f, &a, Dof::Abduction)
        );
    }
    eprintln!("{tested} random axis pairs and angles, both orders: worst error {worst:e} rad");
    // The wrong order is not exact once both degrees of freedom move.
    let f = Unit::new_normalize(Vector3::new(1.0, 0.0, 0.0));
    let a = Unit::new_normalize(Vector3::new(0.0, 0.0, 1.0));
    let q = UnitQuaternion::from_axis_angle(&f, 1.0) * UnitQuaternion::from_axis_angle(&a, 0.5);
    let (t, p) = flexion_abduction(&q, &f, &a);
    assert!((t - 1.0).abs() + (p - 0.5).abs() > 0.05, "{t} {p}");
}

/// The hand with every 2-DoF joint's parent-fixed axis set to `axis`.
fn with_convention(mut hand: VirtualHand, axis: Dof) -> VirtualHand {
    for (j, g) in hand.joints.iter_mut() {
        if j.dof() == 2 {
            g.parent_axis = axis;
        }
    }
    hand
}

/// A noise-free coupled trial (every DoF moving through the whole trial).
fn coupled(hand: &VirtualHand, seed: u64) -> SimTrial {
    let opts = SimOptions {
        noise_mm: 0.0,
        artifact_mm: 0.0,
        rate_hz: 25.0,
        seed,
        motion: HandMotion::coupled(seed),
        ..SimOptions::default()
    };
    simulate(hand, &opts, &Protocol::paper42(Side::Right)).unwrap()
}

fn calibrated(sim: &SimTrial, method: CalMethod) -> ModelJson {
    let opts = CalibrationOptions {
        method,
        // From frame 0, the simulator's zero (its rest pose), so that the
        // angles compare with its truth; tests/zero.rs checks the functional zero.
        zero: ZeroRule::Frame(0),
        ..CalibrationOptions::default()
    };
    calibrate(&sim.markers, &Protocol::paper42(Side::Right), &opts).unwrap()
}

/// Per 2-DoF joint: the largest |measured − true| flexion and abduction, degrees.
fn two_dof_errors(angles: &Angles, sim: &SimTrial) -> Vec<(JointId, f64, f64)> {
    let worst = |m: &[Option<f64>], t: &[f64]| {
        m.iter()
            .zip(t)
            .map(|(m, t)| (m.expect("no missing value") - t).abs())
            .fold(0.0, f64::max)
    };
    sim.true_angles
        .iter()
        .filter_map(|t| {
            let m = angles.joint(t.joint).unwrap();
            let (ma, ta) = (m.abduction_deg.as_ref()?, t.abduction_deg.as_ref()?);
            Some((
                t.joint,
                worst(&m.flexion_deg, &t.flexion_deg),
                worst(ma, ta),
            ))
        })
        .collect()
}

fn report(errors: &[(JointId, f64, f64)]) -> String {
    errors
        .iter()
        .map(|(j, f, a)| format!("  {j}: flexion {f:.4}, abduction {a:.4} deg\n"))
        .collect()
}

fn worst_of(errors: &[(JointId, f64, f64)]) -> f64 {
    errors.iter().map(|e| e.1.max(e.2)).fold(0.0, f64::max)
}

/// The model with every `fixed_in_parent` taken out: a model file from
/// before the order was recorded.
fn without_order(model: &ModelJson) -> ModelJson {
    let mut m = model.clone();
    for j in m.joints.values_mut() {
        if let Some(serde_json::Value::Array(entries)) = j.quality.as_mut() {
            for e in entries {
                if let Some(o) = e.as_object_mut() {
                    o.remove("fixed_in_parent");
                }
            }
        }
    }
    m
}

/// Noise-free, a geometric calibration's angles in the right order are exact
/// to rounding here (about 1e-11 deg); the bound leaves room for the
/// reference pose, fitted over the first 0.25 s (tests/angles.rs).
const NEAR_EXACT_DEG: f64 = 0.01;

#[test]
fn flexion_fixed_in_the_parent_is_measured_in_the_calibrated_order() {
    let hand = with_convention(VirtualHand::adult_male_right(), Dof::Flexion);
    let sim = coupled(&hand, 3);
    let model = calibrated(&sim, CalMethod::Geometric);
    // The calibration found flexion fixed in the parent at every 2-DoF joint.
    for j in JointId::all().into_iter().filter(|j| j.dof() == 2) {
        assert_eq!(
            recorded_parent_axis(&model.joints[&j.id()]),
            Some(Dof::Flexion),
            "{j}"
        );
    }
    let angles = measure(&model, &sim.markers).unwrap();
    for s in &angles.joints {
        let want = (s.joint.dof() == 2).then_some(TwoAxisOrder {
            parent_axis: Dof::Flexion,
            recorded: true,
        });
        assert_eq!(s.order, want, "{}", s.joint);
    }
    let errors = two_dof_errors(&angles, &sim);
    let worst = worst_of(&errors);
    // The same model split abduction first, as before the order was read.
    let old = measure(&without_order(&model), &sim.markers).unwrap();
    assert!(old.joints.iter().all(|s| {
        s.order
            .is_none_or(|o| !o.recorded && o.parent_axis == Dof::Abduction)
    }));
    let old_errors = two_dof_errors(&old, &sim);
    let old_worst = worst_of(&old_errors);
    eprintln!(
        "flexion fixed in the parent, noise-free coupled trial, geometric calibration:\n\
         in the calibrated order, worst 2-DoF error {worst:.2e} deg:\n{}\
         abduction first (the old order), worst {old_worst:.3} deg:\n{}",
        report(&errors),
        report(&old_errors)
    );
    assert!(
        worst < NEAR_EXACT_DEG,
        "calibrated order:\n{}",
        report(&errors)
    );
    // The old order was off by far more, most at the joints that move most in both.
    assert!(old_worst > 100.0 * worst && old_worst > 0.5, "{old_worst}");
    let wrist = old_errors.iter().find(|e| e.0 == JointId::Wrist).unwrap();
    assert!(wrist.1.max(wrist.2) > 0.5, "{wrist:?}");
    // The 1-DoF joints do not depend on the order.
    for (a, b) in angles.joints.iter().zip(&old.joints) {
        if a.joint.dof() == 1 {
            assert_eq!(a.flexion_deg, b.flexion_deg, "{}", a.joint);
        }
    }
}

#[test]
fn abduction_fixed_in_the_parent_is_unchanged_and_a_mixed_hand_follows_each_joint() {
    // Abduction fixed in the parent everywhere: the calibrated order is the
    // old one, and the angles are the same as split without the record.
    let hand = VirtualHand::adult_male_right();
    let sim = coupled(&hand, 4);
    let model = calibrated(&sim, CalMethod::Geometric);
    let angles = measure(&model, &sim.markers).unwrap();
    let worst = worst_of(&two_dof_errors(&angles, &sim));
    eprintln!("abduction fixed in the parent: worst 2-DoF error {worst:.2e} deg");
    assert!(worst < NEAR_EXACT_DEG, "{worst}");
    let old = measure(&without_order(&model), &sim.markers).unwrap();
    for (a, b) in angles.joints.iter().zip(&old.joints) {
        assert_eq!(a.flexion_deg, b.flexion_deg, "{}", a.joint);
        assert_eq!(a.abduction_deg, b.abduction_deg, "{}", a.joint);
    }
    // A hand whose joints differ: each joint split in its own order.
    let mut mixed = VirtualHand::adult_male_right();
    for (k, (j, g)) in mixed.joints.iter_mut().enumerate() {
        if j.dof() == 2 {
            g.parent_axis = if k % 2 == 0 {
                Dof::Flexion
            } else {
                Dof::Abduction
            };
        }
    }
    let sim = coupled(&mixed, 5);
    let model = calibrated(&sim, CalMethod::Geometric);
    let angles = measure(&model, &sim.markers).unwrap();
    let mut kinds = Vec::new();
    for s in angles.joints.iter().filter(|s| s.joint.dof() == 2) {
        let truth = mixed.joints[&s.joint].parent_axis;
        assert_eq!(s.order.map(|o| o.parent_axis), Some(truth), "{}", s.joint);
        kinds.push(truth);
    }
    assert!(kinds.contains(&Dof::Flexion) && kinds.contains(&Dof::Abduction));
    let errors = two_dof_errors(&angles, &sim);
    eprintln!("mixed conventions:\n{}", report(&errors));
    assert!(worst_of(&errors) < NEAR_EXACT_DEG, "{}", report(&errors));
}

#[test]
fn a_model_without_the_record_is_split_abduction_first() {
    // The simulator's truth records its order; without the record (an older
    // model file), abduction first, flagged as the default.
    let sim = coupled(&VirtualHand::adult_male_right(), 6);
    let mut bare = sim.truth.clone();
    for j in bare.joints.values_mut() {
        assert_eq!(
            recorded_parent_axis(j).is_some(),
            j.axes.abduction.is_some()
        );
        j.quality = None;
    }
    let angles = measure(&bare, &sim.markers).unwrap();
    for s in &angles.joints {
        let want = (s.joint.dof() == 2).then_some(TwoAxisOrder {
            parent_axis: Dof::Abduction,
            recorded: false,
        });
        assert_eq!(s.order, want, "{}", s.joint);
    }
    // An unknown word is no record either.
    let mut j = sim.truth.joints["wrist"].clone();
    j.quality = Some(serde_json::json!([{"fit": "two axes", "fixed_in_parent": "sideways"}]));
    assert_eq!(recorded_parent_axis(&j), None);
    assert_eq!(TwoAxisOrder::of(&j).parent_axis, Dof::Abduction);
    j.quality = Some(serde_json::json!([{"fit": "center"}, {"fixed_in_parent": "flexion"}]));
    assert_eq!(TwoAxisOrder::of(&j).formula(), "R = R_flex * R_abd");
}

#[test]
fn a_chain_model_is_split_in_its_chains_order() {
    let hand = with_convention(VirtualHand::adult_male_right(), Dof::Flexion);
    let opts = SimOptions {
        noise_mm: 0.0,
        artifact_mm: 0.0,
        rate_hz: 10.0,
        seed: 7,
        motion: HandMotion::coupled(7),
        ..SimOptions::default()
    };
    let sim = simulate(&hand, &opts, &Protocol::paper42(Side::Right)).unwrap();
    let model = calibrated(&sim, CalMethod::Chain);
    let angles = measure(&model, &sim.markers).unwrap();
    for s in angles.joints.iter().filter(|s| s.joint.dof() == 2) {
        assert_eq!(
            s.order,
            Some(TwoAxisOrder {
                parent_axis: Dof::Flexion,
                recorded: true
            }),
            "{}",
            s.joint
        );
        assert_eq!(
            recorded_parent_axis(&model.joints[&s.joint.id()]),
            Some(Dof::Flexion)
        );
    }
    let errors = two_dof_errors(&angles, &sim);
    eprintln!(
        "chain model, flexion fixed in the parent:\n{}",
        report(&errors)
    );
    assert!(worst_of(&errors) < 0.01, "{}", report(&errors));
}
