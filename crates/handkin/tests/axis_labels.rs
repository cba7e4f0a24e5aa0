//! Issue 22, item 2: no 2-DoF joint's flexion and abduction axes swapped,
//! by any method, on the virtual hand at 1 mm noise with a 2 mm dorsum
//! artefact in the paper's ±s shape, over ten varied subjects moving as a
//! person does (the coupled motion). A swap puts each axis about 90° from
//! its truth; the bar is 45°, halfway, so that an axis merely imprecise
//! does not count as swapped.

use handkin::calibrate::{CalMethod, CalibrationOptions, calibrate};
use handkin::model::{JointId, ModelJson, Side};
use handkin::protocol::Protocol;
use handkin::virtual_hand::{ArtifactShape, HandMotion, SimOptions, VirtualHand, simulate};
use nalgebra::Vector3;

fn angle_deg(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    let (a, b) = (Vector3::from(*a).normalize(), Vector3::from(*b).normalize());
    a.dot(&b).abs().clamp(-1.0, 1.0).acos().to_degrees()
}

/// Each 2-DoF joint's flexion and abduction axis errors, degrees, lab
/// values at the reference frame (the sign of an axis aside).
fn two_dof_errors(model: &ModelJson, truth: &ModelJson) -> Vec<(JointId, f64, f64)> {
    JointId::all()
        .into_iter()
        .filter(|j| j.dof() == 2)
        .filter_map(|j| {
            let (m, t) = (model.joints.get(&j.id())?, truth.joints.get(&j.id())?);
            let flex = angle_deg(&m.axes.flexion, &t.axes.flexion);
            let abd = angle_deg(&m.axes.abduction?, &t.axes.abduction?);
            Some((j, flex, abd))
        })
        .collect()
}

#[test]
fn no_two_axis_joint_comes_out_swapped_by_any_method_over_ten_subjects() {
    let mut worst: Vec<String> = Vec::new();
    for seed in 0..10u64 {
        let hand = VirtualHand::subject(seed).with_artifact_shape(ArtifactShape::Sinusoid);
        let opts = SimOptions {
            noise_mm: 1.0,
            artifact_mm: 2.0,
            seed: 2200 + seed,
            motion: HandMotion::coupled(seed),
            ..SimOptions::default()
        };
        let sim = simulate(&hand, &opts, &Protocol::paper42(Side::Right)).unwrap();
        for method in [CalMethod::Esm, CalMethod::Geometric, CalMethod::Chain] {
            let cal = CalibrationOptions {
                method,
                bootstrap: 0,
                ..CalibrationOptions::default()
            };
            let model = calibrate(&sim.markers, &Protocol::paper42(Side::Right), &cal).unwrap();
            for (j, flex, abd) in two_dof_errors(&model, &sim.truth) {
                if flex > 45.0 || abd > 45.0 {
                    worst.push(format!(
                        "subject {seed}, {method:?}, {j}: flexion {flex:.0} deg, abduction {abd:.0} deg off"
                    ));
                }
            }
        }
    }
    assert!(worst.is_empty(), "swapped:\n{}", worst.join("\n"));
}
