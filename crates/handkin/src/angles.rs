//! Joint angles of any trial, measured with a calibrated model.
//!
//! # What is measured
//! For every frame, each joint's rotation of its child segment relative to
//! its parent, read in the joint's functional axes: flexion for every joint,
//! and abduction for the 2-DoF joints (wrist, thumb TM, finger MCPs). Angles
//! are in degrees in the public results, in (−180°, 180°].
//!
//! # The zero: the reference pose
//! Every angle is measured from the model's reference pose: the frame
//! `reference_frame` (frame 0) of the calibration trial, where every angle is
//! 0°. The model stores each segment's technical frame in the lab at that
//! pose (`segments.<id>.lab_from_segment`), so the child's reference
//! orientation in its parent is `R_ref = P_ref⁻¹ · C_ref`, and that one zero
//! serves the calibration trial and every other trial. In the virtual hand
//! ([`crate::virtual_hand`]) frame 0 is the anatomical rest pose (fingers
//! straight, in the plane of the palm), so its angles are anatomical angles;
//! in a real calibration trial they are anatomical only as far as the
//! subject started from the neutral pose.
//!
//! # Segments with three or more markers
//! [`crate::pose`] gives `lab_from_P(t)` and `lab_from_C(t)` for the parent
//! P and child C. The child's rotation relative to the reference pose, in
//! P's technical frame, is
//!
//! `Q(t) = (lab_from_P(t)⁻¹ · lab_from_C(t)) · R_ref⁻¹`,
//!
//! and the joint's axes in P's frame are the model's `axes_in_parent`.
//!
//! - **2-DoF joints** ([`flexion_abduction`]): `Q = R_a(φ) · R_f(θ)`, with the
//!   abduction axis `a` fixed in the parent and the flexion axis `f` (its
//!   reference direction) carried by the child, the composition of
//!   [`crate::virtual_hand`]. Since `R_f(θ)` leaves `f` alone, `Q f = R_a(φ) f`:
//!   φ is the signed angle about `a` from `f` to `Q f`, both projected on the
//!   plane normal to `a`. Then `R_a(−φ) · Q` is, on exact data, a rotation
//!   about `f` alone, and θ is its twist about `f` ([`twist_angle`]). Both
//!   steps are exact on noise-free data for any two non-parallel axes; with
//!   noise, the part of `Q` that neither axis explains (axial rotation) is
//!   left out.
//! - **1-DoF joints** with a tracked child: θ is the twist of `Q` about `f`
//!   (the swing–twist split of the rotation: `θ = 2 atan2(q⃗·f, w)` for the
//!   unit quaternion `(w, q⃗)`), exact for a pure rotation about `f`.
//! - **Single-marker segments** (the distal phalanges; [`hinge_angle`]): no
//!   technical frame, so the DIP (and thumb IP) angle comes from the one
//!   marker seen in the parent's technical frame, where it turns about the
//!   joint's axis (`center_in_parent`, `axes_in_parent.flexion`). θ is the
//!   signed angle about the axis from the marker's reference position (the
//!   model keeps it in the parent's frame, in `segments.<dp>.markers`) to its
//!   current position, both projected on the plane normal to the axis
//!   through the centre.
//!
//! # Signs
//! The model's axes carry the signs (see [`crate::calibrate`]): positive
//! rotation about a flexion axis flexes (negative extends), on both hands;
//! positive rotation about an abduction axis moves the child radially
//! (towards the thumb side): radial deviation at the wrist, radial motion of
//! every finger at its MCP (abduction of the index, adduction of the ring and
//! little fingers), and palmar abduction of the thumb at its TM, on both
//! hands.
//!
//! # Chain models
//! A model written by `calibrate --method chain` carries the whole
//! kinematic chain (`chain`). It is measured through that chain instead, by
//! inverse kinematics per frame warm-started from the frame before
//! ([`crate::chain_angles`]), so that segments with one or two markers get
//! their angles too; the angles have the same meaning, signs and zero, and
//! the same [`Angles`] result. Everything below describes models without a
//! chain, whose measurement is unchanged.
//!
//! # Missing data
//! A frame where a segment is undefined (fewer than three markers present) or
//! a single marker is missing leaves the affected joints' angles `None`, never
//! zero. Each segment or marker that is missing somewhere is reported once,
//! with its count of frames.

use std::fmt::Write as _;

use handkin_io::MarkerData;
use nalgebra::{
    Isometry3, Matrix3, Point3, Rotation3, Translation3, Unit, UnitQuaternion, Vector3,
};

use crate::chain_angles::ChainMeasurer;
use crate::error::{Error, ErrorKind};
use crate::model::{FrameJson, JointId, ModelJson, SegmentId};
use crate::pose::{SegmentPoses, Templates, poses_of, resolve};
use crate::virtual_hand::Dof;

/// The measured angles of one joint, degrees, one value per frame (`None` where missing).
#[derive(Debug, Clone, PartialEq)]
pub struct JointSeries {
    /// The joint.
    pub joint: JointId,
    /// Flexion (positive) and extension (negative), degrees.
    pub flexion_deg: Vec<Option<f64>>,
    /// Abduction of a 2-DoF joint, positive radial (palmar for the thumb), degrees.
    pub abduction_deg: Option<Vec<Option<f64>>>,
}

impl JointSeries {
    /// The series of one degree of freedom (`None` for abduction of a 1-DoF joint).
    pub fn dof(&self, dof: Dof) -> Option<&[Option<f64>]> {
        match dof {
            Dof::Flexion => Some(&self.flexion_deg),
            Dof::Abduction => self.abduction_deg.as_deref(),
        }
    }
}

/// The range of motion of one joint's degree of freedom over a trial.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RangeOfMotion {
    /// The joint.
    pub joint: JointId,
    /// Flexion or abduction.
    pub dof: Dof,
    /// The smallest angle reached, degrees (`None` when no frame has data).
    pub min_deg: Option<f64>,
    /// The largest angle reached, degrees.
    pub max_deg: Option<f64>,
    /// Frames with a value.
    pub frames: usize,
}

impl RangeOfMotion {
    /// max − min, degrees.
    pub fn rom_deg(&self) -> Option<f64> {
        Some(self.max_deg? - self.min_deg?)
    }
}

/// Every joint's angles through one trial.
#[derive(Debug, Clone, PartialEq)]
pub struct Angles {
    /// Where the markers came from.
    pub source: String,
    /// Sampling rate, Hz.
    pub rate_hz: f64,
    /// Number of frames.
    pub n_frames: usize,
    /// One entry per joint, in [`JointId::all`] order (a chain model: per
    /// joint of its chain, so a digit the protocol left out has none).
    pub joints: Vec<JointSeries>,
    /// Warnings, each once (a segment or marker missing in some frames, the file's own warnings).
    pub warnings: Vec<String>,
}

impl Angles {
    /// The joint's series.
    pub fn joint(&self, joint: JointId) -> Option<&JointSeries> {
        self.joints.iter().find(|s| s.joint == joint)
    }

    /// The columns after `frame,time`: `<joint>.flexion` for every joint, then
    /// `<joint>.abduction` for every 2-DoF joint, both in [`JointId::all`] order,
    /// with their series.
    pub fn columns(&self) -> Vec<(String, &[Option<f64>])> {
        let mut out: Vec<(String, &[Option<f64>])> = self
            .joints
            .iter()
            .map(|s| (format!("{}.flexion", s.joint), s.flexion_deg.as_slice()))
            .collect();
        for s in &self.joints {
            if let Some(a) = &s.abduction_deg {
                out.push((format!("{}.abduction", s.joint), a.as_slice()));
            }
        }
        out
    }

    /// The header of [`Angles::to_csv`]: `frame,time,` then [`Angles::columns`].
    pub fn header(&self) -> Vec<String> {
        let mut h = vec!["frame".to_string(), "time".to_string()];
        h.extend(self.columns().into_iter().map(|(name, _)| name));
        h
    }

    /// The angles as CSV: one row per frame, `frame` the 0-based index,
    /// `time` in seconds from the first frame, angles in degrees with 6
    /// decimals, an empty cell where an angle is missing.
    pub fn to_csv(&self) -> String {
        let columns = self.columns();
        let mut out = self.header().join(",");
        out.push('\n');
        for f in 0..self.n_frames {
            let _ = write!(out, "{f},{:.6}", f as f64 / self.rate_hz);
            for (_, series) in &columns {
                out.push(',');
                if let Some(v) = series.get(f).copied().flatten() {
                    let text = format!("{v:.6}");
                    // No "-0.000000": a value that rounds to zero is written as zero.
                    out.push_str(if text == "-0.000000" {
                        "0.000000"
                    } else {
                        &text
                    });
                }
            }
            out.push('\n');
        }
        out
    }

    /// Each joint's range of motion: flexion for every joint, then abduction
    /// for the 2-DoF joints, in [`JointId::all`] order within each.
    pub fn ranges(&self) -> Vec<RangeOfMotion> {
        let mut out = Vec::new();
        for dof in [Dof::Flexion, Dof::Abduction] {
            for s in &self.joints {
                let Some(series) = s.dof(dof) else { continue };
                let mut r = RangeOfMotion {
                    joint: s.joint,
                    dof,
                    min_deg: None,
                    max_deg: None,
                    frames: 0,
                };
                for v in series.iter().flatten() {
                    r.frames += 1;
                    r.min_deg = Some(r.min_deg.map_or(*v, |m: f64| m.min(*v)));
                    r.max_deg = Some(r.max_deg.map_or(*v, |m: f64| m.max(*v)));
                }
                out.push(r);
            }
        }
        out
    }
}

/// Wraps an angle in radians into (−π, π].
fn wrap(a: f64) -> f64 {
    let w = a.rem_euclid(std::f64::consts::TAU);
    if w > std::f64::consts::PI {
        w - std::f64::consts::TAU
    } else {
        w
    }
}

/// The signed angle about unit `axis` from `u` to `v`, both projected on the
/// plane normal to `axis`; radians. `None` when either lies on the axis.
fn signed_angle_about(
    axis: &Unit<Vector3<f64>>,
    u: &Vector3<f64>,
    v: &Vector3<f64>,
) -> Option<f64> {
    let a = axis.as_ref();
    let up = u - a * a.dot(u);
    let vp = v - a * a.dot(v);
    let scale = u.norm() * v.norm();
    if up.norm() <= 1e-12 * scale.max(1e-300) || vp.norm() <= 1e-12 * scale.max(1e-300) {
        return None;
    }
    Some(a.dot(&up.cross(&vp)).atan2(up.dot(&vp)))
}

/// The twist of rotation `q` about unit `axis` (the swing–twist split), radians in (−π, π].
///
/// Exact for a rotation about `axis`; for any other, the rotation about
/// `axis` that remains once the swing (a rotation about an axis normal to
/// `axis`) is taken out.
pub fn twist_angle(q: &UnitQuaternion<f64>, axis: &Unit<Vector3<f64>>) -> f64 {
    wrap(2.0 * q.imag().dot(axis.as_ref()).atan2(q.w))
}

/// Splits `q = R_a(φ) · R_f(θ)` into (θ, φ), radians: `abduction` (a) fixed in
/// the parent, `flexion` (f) carried by the child (see the module docs).
///
/// Exact when `q` is such a composition and the axes are not parallel.
pub fn flexion_abduction(
    q: &UnitQuaternion<f64>,
    flexion: &Unit<Vector3<f64>>,
    abduction: &Unit<Vector3<f64>>,
) -> (f64, f64) {
    let moved = q * flexion.into_inner();
    let phi = signed_angle_about(abduction, flexion.as_ref(), &moved).unwrap_or(0.0);
    let rest = UnitQuaternion::from_axis_angle(abduction, -phi) * q;
    (twist_angle(&rest, flexion), phi)
}

/// The hinge angle of a point turning about the line through `center` along
/// unit `axis`: the signed angle (right-hand rule about `axis`) from
/// `reference` to `current`, both projected on the plane normal to the axis;
/// radians. `None` when either point lies on the axis.
pub fn hinge_angle(
    center: &Point3<f64>,
    axis: &Unit<Vector3<f64>>,
    reference: &Point3<f64>,
    current: &Point3<f64>,
) -> Option<f64> {
    signed_angle_about(axis, &(reference - center), &(current - center))
}

fn unit(v: [f64; 3], what: &str) -> Result<Unit<Vector3<f64>>, Error> {
    let v = Vector3::from(v);
    if !(v.iter().all(|x| x.is_finite()) && v.norm() > 1e-9) {
        return Err(Error::new(
            ErrorKind::Request,
            format!("the model's {what} is not a direction: {v:?}"),
        ));
    }
    Ok(Unit::new_normalize(v))
}

/// `lab_from_segment` of a model frame (origin and axes), made a proper rotation.
pub fn frame_isometry(f: &FrameJson) -> Isometry3<f64> {
    let m = Matrix3::from_columns(&[Vector3::from(f.x), Vector3::from(f.y), Vector3::from(f.z)]);
    let r = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&m));
    Isometry3::from_parts(Translation3::from(Vector3::from(f.origin)), r)
}

enum Source {
    /// The child has a technical frame: `R_ref⁻¹`.
    Rigid { ref_inverse: UnitQuaternion<f64> },
    /// The child is one marker: its index in the trial and reference position in the parent.
    Marker {
        label: String,
        index: usize,
        reference: Point3<f64>,
    },
}

struct Prepared {
    joint: JointId,
    flexion: Unit<Vector3<f64>>,
    abduction: Option<Unit<Vector3<f64>>>,
    center: Point3<f64>,
    source: Source,
}

/// A model made ready to measure trials: its markers resolved against one trial's labels.
///
/// A model with a `chain` (`calibrate --method chain`) is measured through
/// its chain by inverse kinematics ([`crate::chain_angles`]); any other
/// from its segments' technical frames (the module docs).
pub struct Measurer {
    templates: Templates,
    joints: Vec<Prepared>,
    chain: Option<ChainMeasurer>,
}

impl Measurer {
    /// Prepares `model` for trials labelled like `data`.
    ///
    /// # Errors
    /// [`ErrorKind::UnknownMarker`] listing every model marker missing from
    /// the file; [`ErrorKind::Request`] when the model lacks a joint, a
    /// segment's reference frame, or an axis, or (a chain model) as
    /// [`crate::chain_angles::chain_model`], or when the trial is about 1000
    /// times too small or large for a hand ([`crate::trial::check_hand_scale`]).
    pub fn new(model: &ModelJson, data: &MarkerData) -> Result<Self, Error> {
        let templates = resolve(model, data)?;
        let segments: Vec<Vec<String>> = model
            .segments
            .values()
            .map(|s| s.markers.keys().cloned().collect())
            .collect();
        crate::trial::check_hand_scale(data, &segments)?;
        if let Some(chain) = ChainMeasurer::new(model, data)? {
            return Ok(Self {
                templates,
                joints: Vec::new(),
                chain: Some(chain),
            });
        }
        let request = |m: String| Error::new(ErrorKind::Request, m);
        let reference = |seg: SegmentId| -> Result<Isometry3<f64>, Error> {
            model
                .segments
                .get(&seg.id())
                .and_then(|s| s.lab_from_segment.as_ref())
                .map(frame_isometry)
                .ok_or_else(|| {
                    request(format!(
                        "the model has no reference frame (lab_from_segment) for segment {seg}"
                    ))
                })
        };
        let mut joints = Vec::new();
        for joint in JointId::all() {
            let jj = model
                .joints
                .get(&joint.id())
                .ok_or_else(|| request(format!("the model has no joint {joint}")))?;
            let flexion = unit(jj.axes_in_parent.flexion, &format!("{joint} flexion axis"))?;
            let abduction = match (joint.dof(), jj.axes_in_parent.abduction) {
                (2, Some(a)) => Some(unit(a, &format!("{joint} abduction axis"))?),
                (2, None) => {
                    return Err(request(format!(
                        "the model's {joint} has no abduction axis; a 2-DoF joint needs one"
                    )));
                }
                _ => None,
            };
            let (parent, child) = (joint.parent(), joint.child());
            let child_markers = templates
                .segments
                .get(&child)
                .map_or(&[][..], Vec::as_slice);
            let source = if child_markers.len() >= 3 {
                let p = reference(parent)?;
                let c = reference(child)?;
                Source::Rigid {
                    ref_inverse: (p.rotation.inverse() * c.rotation).inverse(),
                }
            } else if joint.dof() == 1 && child_markers.len() == 1 {
                let m = &child_markers[0];
                Source::Marker {
                    label: m.label.clone(),
                    index: m.index,
                    reference: m.position,
                }
            } else {
                return Err(request(format!(
                    "segment {child} has {} markers in the model: {joint} needs a technical frame (3 or more), \
                     or a single marker for a 1-DoF joint",
                    child_markers.len()
                )));
            };
            if templates.segments.get(&parent).is_none_or(|m| m.len() < 3) {
                return Err(request(format!(
                    "segment {parent}, the parent of {joint}, needs 3 or more markers in the model"
                )));
            }
            joints.push(Prepared {
                joint,
                flexion,
                abduction,
                center: Point3::from(jj.center_in_parent),
                source,
            });
        }
        Ok(Self {
            templates,
            joints,
            chain: None,
        })
    }

    /// Every segment's pose in every frame of `data`, which must be labelled
    /// as the trial given to [`Measurer::new`] (markers are found by index;
    /// an index beyond the file reads as missing): the templates of the
    /// segments with three or more markers fitted to each frame (in a chain
    /// model, in the chain's segment coordinates). A chain's own fit of
    /// every frame is [`ChainMeasurer::poses`].
    pub fn poses(&self, data: &MarkerData) -> SegmentPoses {
        poses_of(&self.templates, data)
    }

    /// Measures every joint through `data` (labelled as the trial given to [`Measurer::new`]).
    pub fn measure(&self, data: &MarkerData) -> Angles {
        if let Some(chain) = &self.chain {
            return chain.measure(data);
        }
        let poses = self.poses(data);
        let n = poses.n_frames;
        let mut warnings: Vec<String> = data
            .warnings
            .iter()
            .map(|w| format!("{}: {w}", data.source))
            .collect();
        warnings.extend(poses.warnings.iter().cloned());
        let none = vec![None; n];
        let track = |seg: SegmentId| poses.lab_from_segment.get(&seg).unwrap_or(&none);
        let mut joints = Vec::with_capacity(self.joints.len());
        for p in &self.joints {
            let parent = track(p.joint.parent());
            let mut flexion = Vec::with_capacity(n);
            let mut abduction = p.abduction.map(|_| Vec::with_capacity(n));
            match &p.source {
                Source::Rigid { ref_inverse } => {
                    let child = track(p.joint.child());
                    for (pp, cc) in parent.iter().zip(child) {
                        let q = match (pp, cc) {
                            (Some(pp), Some(cc)) => {
                                Some(pp.rotation.inverse() * cc.rotation * ref_inverse)
                            }
                            _ => None,
                        };
                        match (&p.abduction, abduction.as_mut()) {
                            (Some(a), Some(out)) => {
                                let tf = q.map(|q| flexion_abduction(&q, &p.flexion, a));
                                flexion.push(tf.map(|t| t.0.to_degrees()));
                                out.push(tf.map(|t| t.1.to_degrees()));
                            }
                            _ => flexion.push(q.map(|q| twist_angle(&q, &p.flexion).to_degrees())),
                        }
                    }
                }
                Source::Marker {
                    label,
                    index,
                    reference,
                } => {
                    let marker = data.points.get(*index).map_or(&[][..], Vec::as_slice);
                    let mut absent = 0usize;
                    for (j, pp) in parent.iter().enumerate() {
                        let m = marker.get(j).copied().flatten();
                        if m.is_none() {
                            absent += 1;
                        }
                        let v = match (pp, m) {
                            (Some(pp), Some(m)) => hinge_angle(
                                &p.center,
                                &p.flexion,
                                reference,
                                &pp.inverse_transform_point(&m),
                            ),
                            _ => None,
                        };
                        flexion.push(v.map(f64::to_degrees));
                    }
                    if absent > 0 {
                        warnings.push(format!(
                            "marker {label} (segment {}): missing in {absent} of {n} frames; {} flexion is empty there",
                            p.joint.child(),
                            p.joint
                        ));
                    }
                }
            }
            joints.push(JointSeries {
                joint: p.joint,
                flexion_deg: flexion,
                abduction_deg: abduction,
            });
        }
        Angles {
            source: data.source.clone(),
            rate_hz: data.rate_hz,
            n_frames: n,
            joints,
            warnings: crate::each_once(warnings),
        }
    }
}

/// Measures every joint's angles through `data` with the calibrated `model`.
///
/// The trial may be the calibration trial or any other recorded with the
/// same markers; angles are from the model's reference pose (see the module
/// docs).
///
/// # Errors
/// As [`Measurer::new`].
pub fn measure(model: &ModelJson, data: &MarkerData) -> Result<Angles, Error> {
    Ok(Measurer::new(model, data)?.measure(data))
}
