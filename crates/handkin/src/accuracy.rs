//! How far a calibrated model lies from a known truth, with the model placed
//! by its own templates on the true markers of the reference frame.
//!
//! A model's lab values carry the noise of the trial's reference frame, and
//! two models of one hand can differ by that alone. To score the calibration
//! itself, each joint's centre and axes are taken in its parent's technical
//! frame (`center_in_parent`, `axes_in_parent`), and that frame is placed in
//! the lab by fitting the model's own template of the parent segment
//! (`segments.<parent>.markers`) to the truth's noise-free markers of that
//! segment at frame 0 (the truth's template placed by its `lab_from_segment`).
//! The result is compared with the truth's lab values. This is the scoring of
//! an independent virtual hand, and of every accuracy test of the calibration.

use std::collections::BTreeMap;

use handkin_fit::fit_rigid;
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::model::{FrameJson, JointId, ModelJson, SegmentId};

/// The errors of one joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointError {
    /// Distance of the placed centre from the true one, mm.
    pub center_mm: f64,
    /// Distance of the placed centre from the true flexion axis's line, mm
    /// (for a hinge, the part of the error its motion can fix: where along
    /// the axis the centre lies is a convention, the paper's Fig. 6).
    pub off_axis_mm: f64,
    /// Angle of the placed flexion axis from the true one, degrees (signed
    /// directions: an axis pointing the wrong way is 180° off).
    pub flexion_deg: f64,
    /// The same for the abduction axis of a 2-DoF joint.
    pub abduction_deg: Option<f64>,
}

fn point(v: &[f64; 3]) -> Point3<f64> {
    Point3::new(v[0], v[1], v[2])
}

fn vector(v: &[f64; 3]) -> Vector3<f64> {
    Vector3::new(v[0], v[1], v[2])
}

fn isometry(f: &FrameJson) -> Isometry3<f64> {
    let r = Matrix3::from_columns(&[vector(&f.x), vector(&f.y), vector(&f.z)]);
    Isometry3::from_parts(
        Translation3::from(vector(&f.origin)),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)),
    )
}

fn angle_deg(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    (a.normalize().dot(&b.normalize()))
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees()
}

/// The model's template of `seg` fitted onto the truth's markers of it at
/// frame 0: `lab_from_model_segment`. `None` when the segment has no
/// template in either, or fewer than three shared labels.
pub fn placed_segment(
    model: &ModelJson,
    truth: &ModelJson,
    seg: SegmentId,
) -> Option<Isometry3<f64>> {
    let m = model.segments.get(&seg.id())?;
    let t = truth.segments.get(&seg.id())?;
    let lab_from_truth = isometry(t.lab_from_segment.as_ref()?);
    let mut a = Vec::new();
    let mut b = Vec::new();
    for (label, p) in &m.markers {
        if let Some(q) = t.markers.get(label) {
            a.push(point(p));
            b.push(Some(lab_from_truth * point(q)));
        }
    }
    if a.len() < 3 {
        return None;
    }
    fit_rigid(&a, &b)
}

/// Every joint's errors, the model placed by its own templates on the truth's
/// frame-0 markers (see the module docs). A joint whose parent cannot be
/// placed is left out.
pub fn placed_errors(model: &ModelJson, truth: &ModelJson) -> BTreeMap<JointId, JointError> {
    let mut out = BTreeMap::new();
    for j in JointId::all() {
        let (Some(mj), Some(tj)) = (model.joints.get(&j.id()), truth.joints.get(&j.id())) else {
            continue;
        };
        let Some(pose) = placed_segment(model, truth, j.parent()) else {
            continue;
        };
        let center = pose * point(&mj.center_in_parent);
        let flexion = pose.rotation * vector(&mj.axes_in_parent.flexion);
        let abduction = match (mj.axes_in_parent.abduction, tj.axes.abduction) {
            (Some(a), Some(b)) => Some(angle_deg(&(pose.rotation * vector(&a)), &vector(&b))),
            _ => None,
        };
        let (tc, tf) = (point(&tj.center), vector(&tj.axes.flexion).normalize());
        let d = center - tc;
        out.insert(
            j,
            JointError {
                center_mm: d.norm(),
                off_axis_mm: (d - tf * tf.dot(&d)).norm(),
                flexion_deg: angle_deg(&flexion, &vector(&tj.axes.flexion)),
                abduction_deg: abduction,
            },
        );
    }
    out
}
