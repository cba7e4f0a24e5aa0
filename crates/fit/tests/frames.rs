//! Rigid technical frames: exactness, invariance and degenerate shapes.

mod common;

use handkin_fit::{
    CenterMethod, CenterOptions, FitErrorKind, Trajectories, express_in_segment, fit_center,
    fit_rigid, principal_frame, track_segment,
};
use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

const EXACT: f64 = 1e-9;

fn shape() -> Vec<Point3<f64>> {
    vec![
        Point3::new(0.0, 0.0, 0.0),
        Point3::new(40.0, 5.0, 0.0),
        Point3::new(10.0, 30.0, 2.0),
        Point3::new(25.0, 20.0, 8.0),
    ]
}

#[test]
fn a_frame_composed_with_its_inverse_is_the_identity() {
    let f = principal_frame(&shape()).unwrap();
    let id = f * f.inverse();
    assert!((id.to_homogeneous() - nalgebra::Matrix4::identity()).norm() < 1e-12);
    assert!((f.rotation.to_rotation_matrix().matrix().determinant() - 1.0).abs() < 1e-12);
}

#[test]
fn fit_rigid_recovers_a_known_motion_and_never_a_reflection() {
    let a = shape();
    let iso = Isometry3::from_parts(
        Translation3::new(5.0, -7.0, 900.0),
        UnitQuaternion::from_euler_angles(1.0, 0.4, -2.2),
    );
    let b: Vec<Option<Point3<f64>>> = a.iter().map(|p| Some(iso * p)).collect();
    let f = fit_rigid(&a, &b).unwrap();
    assert!((f.to_homogeneous() - iso.to_homogeneous()).norm() < EXACT);
    // A mirrored target still gives a proper rotation.
    let mirrored: Vec<Option<Point3<f64>>> = a
        .iter()
        .map(|p| Some(Point3::new(-p.x, p.y, p.z)))
        .collect();
    let f = fit_rigid(&a, &mirrored).unwrap();
    assert!((f.rotation.to_rotation_matrix().matrix().determinant() - 1.0).abs() < 1e-12);
    // Three present markers suffice; two do not.
    let mut partial = b.clone();
    partial[3] = None;
    assert!(
        (fit_rigid(&a, &partial).unwrap().to_homogeneous() - iso.to_homogeneous()).norm() < EXACT
    );
    partial[2] = None;
    assert!(fit_rigid(&a, &partial).is_none());
}

#[test]
fn collinear_and_coincident_markers_are_refused() {
    let line = vec![
        Point3::new(0.0, 0.0, 0.0),
        Point3::new(1.0, 1.0, 1.0),
        Point3::new(3.0, 3.0, 3.0),
    ];
    assert_eq!(
        principal_frame(&line).unwrap_err().kind(),
        FitErrorKind::Collinear
    );
    let same = vec![Point3::new(4.0, 4.0, 4.0); 3];
    assert_eq!(
        principal_frame(&same).unwrap_err().kind(),
        FitErrorKind::Collinear
    );
    let t = Trajectories::complete(
        vec!["A".into(), "B".into(), "C".into()],
        line.iter().map(|p| vec![*p; 20]).collect(),
    )
    .unwrap();
    let err = track_segment(&t).unwrap_err();
    assert_eq!(err.kind(), FitErrorKind::Collinear);
    assert!(err.to_string().starts_with("frame 0:"), "{err}");
}

/// A proximal segment moving through the lab, and a distal one rotating about a
/// point fixed in it: in the proximal frame the distal markers make a pure rotation.
#[test]
fn hierarchical_decoupling_turns_compound_motion_into_pure_rotation() {
    let n = 200;
    let prox = shape();
    let center_in_prox = Vector3::new(20.0, 10.0, 30.0);
    let distal = common::LOCAL;
    let mut prox_t = vec![Vec::new(); prox.len()];
    let mut dist_t = vec![Vec::new(); distal.len()];
    for j in 0..n {
        let t = j as f64 / n as f64 * std::f64::consts::TAU;
        let lab_from_prox = Isometry3::from_parts(
            Translation3::new(300.0 * t.sin(), 100.0 * t, 50.0 * t.cos()),
            UnitQuaternion::from_euler_angles(0.8 * t.sin(), 0.3 * t, -0.5 * t.cos()),
        );
        let rel = Rotation3::from_euler_angles(0.2 * (3.0 * t).sin(), 0.0, 0.7 * t.sin());
        for (o, p) in prox_t.iter_mut().zip(&prox) {
            o.push(Some(lab_from_prox * p));
        }
        for (o, l) in dist_t.iter_mut().zip(distal) {
            let p_in_prox = Point3::from(center_in_prox + rel * Vector3::from(l));
            o.push(Some(lab_from_prox * p_in_prox));
        }
    }
    let labels = |k: &str, m: usize| (0..m).map(|i| format!("{k}{i}")).collect::<Vec<_>>();
    let prox_tr = Trajectories::new(labels("P", prox.len()), prox_t).unwrap();
    let dist_tr = Trajectories::new(labels("D", distal.len()), dist_t).unwrap();
    let seg = track_segment(&prox_tr).unwrap();
    assert!(seg.rms_mm < 1e-9);
    let local = express_in_segment(&dist_tr, &seg).unwrap();
    let fit = fit_center(&local, &CenterOptions::with_method(CenterMethod::Geometric)).unwrap();
    // The centre in the technical frame, mapped back to the lab at frame 0, is the true one.
    let (j0, lab_from_seg) = seg.first_defined().unwrap();
    assert_eq!(j0, 0);
    let lab_from_prox0 = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, 50.0),
        UnitQuaternion::from_euler_angles(0.0, 0.0, -0.5),
    );
    let truth = lab_from_prox0 * Point3::from(center_in_prox);
    assert!(
        (lab_from_seg * fit.center - truth).norm() < EXACT,
        "{}",
        (lab_from_seg * fit.center - truth).norm()
    );
    assert!(fit.rms_mm < 1e-9);
}

/// Two frames joined at a ball: `parent` moves in the lab, the child turns
/// about `center` (given in the parent's frame) by two angles.
fn ball_pair(
    center: Point3<f64>,
    child_offset: Isometry3<f64>,
    hinge_only: bool,
) -> (handkin_fit::SegmentFrames, handkin_fit::SegmentFrames) {
    let (mut a, mut b) = (Vec::new(), Vec::new());
    for k in 0..200 {
        let t = k as f64 / 200.0 * std::f64::consts::TAU;
        let lab_from_parent = Isometry3::from_parts(
            Translation3::new(100.0 + 20.0 * t.sin(), 50.0 * t.cos(), 900.0),
            UnitQuaternion::from_euler_angles(0.3 * t.sin(), 0.2, 0.4 * (2.0 * t).cos()),
        );
        let (phi, theta) = (
            0.8 * (2.0 * t).sin(),
            if hinge_only { 0.0 } else { 0.4 * t.cos() },
        );
        let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), phi)
            * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), theta);
        let parent_from_child = Isometry3::rotation_wrt_point(turn, center) * child_offset;
        a.push(Some(lab_from_parent));
        b.push(Some(lab_from_parent * parent_from_child));
    }
    let seg = |lab| handkin_fit::SegmentFrames {
        reference: shape(),
        lab_from_segment: lab,
        rms_mm: 0.0,
    };
    (seg(a), seg(b))
}

#[test]
fn the_shared_point_of_two_frames_is_the_ball_centre() {
    let center = Point3::new(12.0, -30.0, 5.0);
    let offset = Isometry3::from_parts(
        Translation3::new(15.0, -40.0, 2.0),
        UnitQuaternion::from_euler_angles(0.5, -0.3, 1.1),
    );
    let (a, b) = ball_pair(center, offset, false);
    let (c, rms) = handkin_fit::fit_shared_point(&a, &b).unwrap();
    assert!((c - center).norm() < EXACT, "{c}");
    assert!(rms < EXACT);
    // A hinge fixes a line, not a point: refused with the numbers.
    let (a, b) = ball_pair(center, offset, true);
    let e = handkin_fit::fit_shared_point(&a, &b).unwrap_err();
    assert_eq!(e.kind(), FitErrorKind::IllPosed, "{e}");
}

#[test]
fn a_hinges_direction_comes_from_its_rotations() {
    let offset = Isometry3::from_parts(
        Translation3::new(15.0, -40.0, 2.0),
        UnitQuaternion::from_euler_angles(0.5, -0.3, 1.1),
    );
    let (a, b) = ball_pair(Point3::new(1.0, 2.0, 3.0), offset, true);
    let rel: Vec<_> = a
        .lab_from_segment
        .iter()
        .zip(&b.lab_from_segment)
        .map(|(p, c)| Some(p.unwrap().rotation.inverse() * c.unwrap().rotation))
        .collect();
    let d = handkin_fit::two_axis::fit_hinge_direction(&rel, &Default::default()).unwrap();
    assert!(d.dot(&Vector3::z()).abs() > 1.0 - 1e-12, "{d:?}");
}
