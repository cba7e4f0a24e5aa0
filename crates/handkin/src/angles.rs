//! Joint angles of any trial, measured with a calibrated model.
//!
//! # What is measured
//! For every frame, each joint's rotation of its child segment relative to
//! its parent, read in the joint's functional axes: flexion for every joint,
//! and abduction for the 2-DoF joints (wrist, thumb TM, finger MCPs). Angles
//! are in degrees in the public results, in (−180°, 180°].
//!
//! # The zero: the reference pose, then the model's zero
//! Every angle is first measured from the model's reference pose: the frame
//! `reference_frame` (frame 0) of the calibration trial. The model's `zero`
//! ([`crate::zero`]: by default where the bones are in line) is then
//! subtracted, as one constant offset per angle; a model without one reads
//! 0 at the reference pose. The model stores each segment's technical frame in the lab at that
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
//! - **2-DoF joints** ([`flexion_abduction_in_order`]): split in the order
//!   the calibration found, the axis fixed in the parent first. The model
//!   records which axis that is in the joint's `quality`
//!   (`"fixed_in_parent": "flexion"` or `"abduction"`, from the two-axis fit
//!   or the whole chain; [`recorded_parent_axis`]):
//!   - abduction fixed in the parent: `Q = R_a(φ) · R_f(θ)`, the flexion
//!     axis `f` (its reference direction) carried by the child;
//!   - flexion fixed in the parent: `Q = R_f(θ) · R_a(φ)`, the abduction
//!     axis `a` carried by the child.
//!
//!   Both are the compositions of [`crate::virtual_hand`]'s two conventions.
//!   A model that records no order (a model file from before it was
//!   recorded, or a simulation's truth) is split abduction first, as before.
//!   A wrist calibrated with `--wrist-abduction paper` records the order of
//!   its two-axis fit too (only its abduction axis is the paper's
//!   construction), and is split in that order.
//!   [`two_axis_angles`] splits `Q = R_u(α) · R_v(β)` (`u` the parent's
//!   axis, `v` the child's): since `R_v(β)` leaves `v` alone,
//!   `Q v = R_u(α) v`, so α is the signed angle about `u` from `v` to `Q v`,
//!   both projected on the plane normal to `u`. Then `R_u(−α) · Q` is, on
//!   exact data, a rotation about `v` alone, and β is its twist about `v`
//!   ([`twist_angle`]). Both steps are exact on noise-free data for any two
//!   non-parallel axes; with noise, the part of `Q` that neither axis
//!   explains (axial rotation) is left out. Split in the other order, the
//!   same rotation gives other angles once both degrees of freedom have
//!   moved (see `tests/angles_order.rs`). [`JointSeries::order`] says which
//!   order each joint was split in.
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
//! # The trial's side
//! A model measures trials of its own hand only: a left hand's markers read
//! through a right hand's model turn flexion into extension and give
//! abductions unrelated to the true ones (on the virtual hand, noise-free:
//! every flexion correlates −0.86 to −1.00 with the truth, except the
//! thumb TM's, and the abductions −0.1 to 0.5). [`Measurer::trial_side`]
//! reads which hand a trial's markers are on from joint centres fitted to
//! the trial's own motion, as the calibration reads a model's
//! ([`crate::calibrate::side_from_geometry`]); `handkin angles` refuses a
//! trial of the other hand, and warns where the side cannot be read.
//!
//! # Missing data
//! A frame where a segment is undefined (fewer than three markers present) or
//! a single marker is missing leaves the affected joints' angles `None`, never
//! zero. Each segment or marker that is missing somewhere is reported once,
//! with its count of frames.

use std::fmt::Write as _;

use handkin_io::MarkerData;
use nalgebra::{
    Isometry3, Matrix3, Matrix6, Point3, Rotation3, Translation3, Unit, UnitQuaternion, Vector3,
    Vector6,
};

use crate::chain_angles::ChainMeasurer;
use crate::error::{Error, ErrorKind};
use crate::model::{FrameJson, JointId, JointJson, ModelJson, SegmentId, Side};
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
    /// The order a 2-DoF joint's rotation was split in (`None` for a 1-DoF
    /// joint, and for a 2-DoF joint a chain model makes a ball or a hinge).
    pub order: Option<TwoAxisOrder>,
}

/// The order a 2-DoF joint's rotation is split into flexion and abduction.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TwoAxisOrder {
    /// The axis fixed in the parent, turned first: [`Dof::Abduction`] for
    /// `R = R_abd · R_flex`, [`Dof::Flexion`] for `R = R_flex · R_abd`.
    pub parent_axis: Dof,
    /// Whether the model records it (`fixed_in_parent`, or a chain's
    /// `first_axis`); if not, it is the default, abduction.
    pub recorded: bool,
}

impl TwoAxisOrder {
    /// The order of a joint of `model`: as recorded ([`recorded_parent_axis`]),
    /// else abduction fixed in the parent.
    pub fn of(joint: &JointJson) -> Self {
        match recorded_parent_axis(joint) {
            Some(parent_axis) => Self {
                parent_axis,
                recorded: true,
            },
            None => Self {
                parent_axis: Dof::Abduction,
                recorded: false,
            },
        }
    }

    /// The composition, as the angles' conventions write it:
    /// `R = R_abd * R_flex` or `R = R_flex * R_abd`.
    pub fn formula(self) -> &'static str {
        match self.parent_axis {
            Dof::Abduction => "R = R_abd * R_flex",
            Dof::Flexion => "R = R_flex * R_abd",
        }
    }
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

/// Splits `q = R_u(α) · R_v(β)` into (α, β), radians: `first` (u) fixed in
/// the parent, turned first; `second` (v) carried by the child, given at the
/// reference pose (see the module docs).
///
/// Since `R_v(β)` leaves `v` alone, `q v = R_u(α) v`: α is the signed angle
/// about `u` from `v` to `q v`, both projected on the plane normal to `u`;
/// then `R_u(−α) · q` is `R_v(β)`, and β is its twist about `v`. Exact when
/// `q` is such a composition and the axes are not parallel (they need not be
/// perpendicular); α is 0 when they are parallel.
pub fn two_axis_angles(
    q: &UnitQuaternion<f64>,
    first: &Unit<Vector3<f64>>,
    second: &Unit<Vector3<f64>>,
) -> (f64, f64) {
    let moved = q * second.into_inner();
    let alpha = signed_angle_about(first, second.as_ref(), &moved).unwrap_or(0.0);
    let rest = UnitQuaternion::from_axis_angle(first, -alpha) * q;
    (alpha, twist_angle(&rest, second))
}

/// Splits `q = R_a(φ) · R_f(θ)` into (θ, φ), radians: `abduction` (a) fixed in
/// the parent, `flexion` (f) carried by the child (see the module docs): the
/// order of a model that does not record which axis is fixed in the parent.
///
/// Exact when `q` is such a composition and the axes are not parallel.
pub fn flexion_abduction(
    q: &UnitQuaternion<f64>,
    flexion: &Unit<Vector3<f64>>,
    abduction: &Unit<Vector3<f64>>,
) -> (f64, f64) {
    let (phi, theta) = two_axis_angles(q, abduction, flexion);
    (theta, phi)
}

/// Splits `q` into (θ, φ), radians, in the order `parent_axis` names: the
/// axis fixed in the parent. [`Dof::Abduction`]: `q = R_a(φ) · R_f(θ)`
/// ([`flexion_abduction`]); [`Dof::Flexion`]: `q = R_f(θ) · R_a(φ)`, the
/// flexion axis fixed in the parent and the abduction axis carried by the
/// child.
///
/// Exact when `q` is such a composition and the axes are not parallel.
pub fn flexion_abduction_in_order(
    q: &UnitQuaternion<f64>,
    flexion: &Unit<Vector3<f64>>,
    abduction: &Unit<Vector3<f64>>,
    parent_axis: Dof,
) -> (f64, f64) {
    match parent_axis {
        Dof::Abduction => flexion_abduction(q, flexion, abduction),
        Dof::Flexion => two_axis_angles(q, flexion, abduction),
    }
}

/// The axis of a 2-DoF joint that its model records as fixed in the parent:
/// the `fixed_in_parent` (`"flexion"` or `"abduction"`) of the first entry of
/// its `quality` that has one (the calibration's two-axis fit, or the whole
/// chain's). `None` when none does (a model file from before it was
/// recorded, or a simulation's truth) or the value is another word.
pub fn recorded_parent_axis(joint: &JointJson) -> Option<Dof> {
    let entries = joint.quality.as_ref()?.as_array()?;
    let word = entries
        .iter()
        .find_map(|q| q.get("fixed_in_parent")?.as_str())?;
    match word {
        "flexion" => Some(Dof::Flexion),
        "abduction" => Some(Dof::Abduction),
        _ => None,
    }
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
    /// A 2-DoF joint's order.
    order: Option<TwoAxisOrder>,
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
    zero: Option<crate::zero::ZeroJson>,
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
                zero: model.zero.clone(),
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
                order: abduction.map(|_| TwoAxisOrder::of(jj)),
                center: Point3::from(jj.center_in_parent),
                source,
            });
        }
        Ok(Self {
            templates,
            joints,
            chain: None,
            zero: model.zero.clone(),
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

    /// Which hand the markers of `data` are on (labelled as the trial given
    /// to [`Measurer::new`], which was made from `model`), read as the
    /// calibration reads a model's ([`crate::calibrate::side_from_geometry`]):
    /// from the finger MCP centres, the wrist and the dorsum's markers.
    ///
    /// The centres must be the trial's own, fitted from its motion: the
    /// model's, carried by its templates, would show the model's side
    /// whatever the markers (a rigid fit turns a mirrored set of markers
    /// on a segment, nearly coplanar as they are, into the model's). So each
    /// finger MCP's centre is the point fixed in both the dorsum's and the
    /// proximal phalanx's technical frames through the trial (SCoRE, Ehrig
    /// et al. 2006), and the wrist's likewise between the forearm and the
    /// dorsum (or, where the wrist moved too little, the mean position of
    /// the forearm's markers), all in the dorsum's frame. Where a joint
    /// turned about one axis only, its centre along that axis comes from its
    /// child's markers, which does not depend on the side.
    ///
    /// [`TrialSide::Unread`] when the dorsum has fewer than three markers,
    /// the index or little finger's MCP moved too little (about 8°, 1 sd) or
    /// lacks a technical frame, there is neither a forearm nor a wrist
    /// centre, or the geometry is too flat to say.
    pub fn trial_side(&self, model: &ModelJson, data: &MarkerData) -> TrialSide {
        let unread = |why: String| TrialSide::Unread(why);
        // Only the segments read: the forearm, the dorsum and the fingers'
        // proximal phalanges.
        let needed = Templates {
            segments: self
                .templates
                .segments
                .iter()
                .filter(|(seg, _)| {
                    matches!(
                        seg,
                        SegmentId::Forearm | SegmentId::Dorsum | SegmentId::Pp(_)
                    )
                })
                .map(|(seg, m)| (*seg, m.clone()))
                .collect(),
            absent: Vec::new(),
        };
        let poses = poses_of(&needed, data);
        let track = |seg: SegmentId| poses.lab_from_segment.get(&seg);
        let template = |seg: SegmentId| -> Vec<Point3<f64>> {
            self.templates
                .segments
                .get(&seg)
                .map(|m| m.iter().map(|t| t.position).collect())
                .unwrap_or_default()
        };
        let Some(dorsum) = track(SegmentId::Dorsum) else {
            return unread(
                "the dorsum has fewer than three markers, so it has no technical frame".into(),
            );
        };
        let mut centres: Vec<(JointId, Point3<f64>)> = Vec::new();
        let mut unplaced = Vec::new();
        for joint in JointId::all()
            .into_iter()
            .filter(|j| matches!(j, JointId::Mcp(_)))
        {
            let placed = track(joint.child()).and_then(|child| {
                let prior = centroid(&template(joint.child()))?;
                functional_centre(dorsum, child, &prior)
            });
            match placed {
                Some((in_dorsum, _)) => centres.push((joint, in_dorsum)),
                None => unplaced.push(joint),
            }
        }
        for needed in [
            JointId::Mcp(crate::model::Finger::Index),
            JointId::Mcp(crate::model::Finger::Little),
        ] {
            if unplaced.contains(&needed) {
                return unread(format!(
                    "{needed}'s centre cannot be placed: that needs 3 or more markers on each of {} and \
                     {}, and the finger moving some 8 deg or more (1 sd) through the trial",
                    needed.parent(),
                    needed.child(),
                ));
            }
        }
        let wrist = track(SegmentId::Forearm).and_then(|forearm| {
            let prior = centroid(&template(SegmentId::Dorsum))?;
            if let Some((_, in_dorsum)) = functional_centre(forearm, dorsum, &prior) {
                return Some(in_dorsum);
            }
            // The forearm's markers, in the dorsum's frame, over the trial.
            let markers = centroid(&template(SegmentId::Forearm))?;
            let seen: Vec<Point3<f64>> = forearm
                .iter()
                .zip(dorsum)
                .filter_map(|(f, d)| {
                    Some(
                        d.as_ref()?
                            .inverse_transform_point(&(f.as_ref()? * markers)),
                    )
                })
                .collect();
            centroid(&seen)
        });
        let Some(wrist) = wrist else {
            return unread("the forearm has no technical frame to place the wrist".into());
        };
        // The model, moved into the dorsum's frame, with the trial's centres.
        let mut seen = model.clone();
        seen.joints
            .retain(|id, _| id == "wrist" || centres.iter().any(|(j, _)| j.id() == *id));
        let mut place = |id: String, c: &Point3<f64>| {
            if let Some(j) = seen.joints.get_mut(&id) {
                j.center = [c.x, c.y, c.z];
            }
        };
        place("wrist".into(), &wrist);
        for (j, c) in &centres {
            place(j.id(), c);
        }
        let Some(d) = seen.segments.get_mut("dorsum") else {
            return unread("the model has no dorsum".into());
        };
        d.lab_from_segment = Some(FrameJson {
            origin: [0.0; 3],
            x: [1.0, 0.0, 0.0],
            y: [0.0, 1.0, 0.0],
            z: [0.0, 0.0, 1.0],
        });
        d.markers = self
            .templates
            .segments
            .get(&SegmentId::Dorsum)
            .map(|m| {
                m.iter()
                    .map(|t| (t.label.clone(), [t.position.x, t.position.y, t.position.z]))
                    .collect()
            })
            .unwrap_or_default();
        if !seen.joints.contains_key("wrist") {
            return unread("the model has no wrist".into());
        }
        match crate::calibrate::side_from_geometry(&seen) {
            Some(side) => TrialSide::Read(side),
            None => unread(
                "the joint centres the trial's motion places lie too nearly in the plane of the \
                 dorsum's markers to say"
                    .into(),
            ),
        }
    }

    /// Measures every joint through `data` (labelled as the trial given to [`Measurer::new`]).
    pub fn measure(&self, data: &MarkerData) -> Angles {
        let mut angles = self.measure_from_reference(data);
        if let Some(zero) = &self.zero {
            crate::zero::apply(zero, &mut angles);
        }
        angles
    }

    /// Every joint's angles from the model's reference pose, before its zero.
    fn measure_from_reference(&self, data: &MarkerData) -> Angles {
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
                        match (&p.abduction, p.order, abduction.as_mut()) {
                            (Some(a), Some(order), Some(out)) => {
                                let tf = q.map(|q| {
                                    flexion_abduction_in_order(&q, &p.flexion, a, order.parent_axis)
                                });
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
                order: p.order,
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

/// What a trial's markers say of which hand they are on ([`Measurer::trial_side`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TrialSide {
    /// The side read from the markers.
    Read(Side),
    /// The markers do not say; why.
    Unread(String),
}

/// A joint's centre fitted from a trial's motion ([`functional_centre`]):
/// the smallest eigenvalue of the normal matrix, per frame, whose direction
/// counts as determined. The normal matrix per frame is
/// `[[I, −M], [−Mᵀ, I]]` with `M` the mean rotation of the child in the
/// parent; for a joint turning by θ about one axis, its eigenvalues are 0
/// (along the axis), 1 ± |mean e^{iθ}| (twice each) and 2, and
/// 1 − |mean e^{iθ}| ≈ var(θ)/2. So 0.01 asks for a spread of about 8°
/// (1 sd) of the child relative to the parent, above what the noise of a
/// phalanx's frame gives alone (a few degrees per frame at 1 mm of marker
/// noise: 0.001–0.004).
const CENTRE_SPREAD: f64 = 0.01;

/// The point fixed in both `parent` and `child` (their poses in the lab, per
/// frame) by linear least squares over the frames where both are tracked
/// (SCoRE, Ehrig et al. 2006): `(in the parent's frame, in the child's)`.
///
/// The directions of the two centres that the motion leaves undetermined
/// (a joint that turned about one axis: along it) are taken from `prior`,
/// given in the child's frame; `None` when the motion determines fewer than
/// 5 of the 6 (the child turned too little relative to the parent).
fn functional_centre(
    parent: &[Option<Isometry3<f64>>],
    child: &[Option<Isometry3<f64>>],
    prior: &Point3<f64>,
) -> Option<(Point3<f64>, Point3<f64>)> {
    let mut ata = Matrix6::<f64>::zeros();
    let mut atb = Vector6::<f64>::zeros();
    let mut prior_in_parent = Vector3::zeros();
    let mut n = 0usize;
    for (p, c) in parent.iter().zip(child) {
        let (Some(p), Some(c)) = (p, c) else { continue };
        // One frame: R_p x_p − R_c x_c = t_c − t_p.
        let rp = *p.rotation.to_rotation_matrix().matrix();
        let rc = *c.rotation.to_rotation_matrix().matrix();
        let m = rp.transpose() * rc;
        let b = c.translation.vector - p.translation.vector;
        let mut block = Matrix6::<f64>::identity();
        block.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-m));
        block
            .fixed_view_mut::<3, 3>(3, 0)
            .copy_from(&(-m.transpose()));
        ata += block;
        let (bp, bc) = (rp.transpose() * b, rc.transpose() * b);
        for k in 0..3 {
            atb[k] += bp[k];
            atb[3 + k] -= bc[k];
        }
        prior_in_parent += p.inverse_transform_point(&(c * prior)).coords;
        n += 1;
    }
    if n < 10 {
        return None;
    }
    let nf = n as f64;
    let mut x0 = Vector6::zeros();
    x0.fixed_rows_mut::<3>(0).copy_from(&(prior_in_parent / nf));
    x0.fixed_rows_mut::<3>(3).copy_from(&prior.coords);
    let r = atb - ata * x0;
    let eig = (ata / nf).symmetric_eigen();
    let mut x = x0;
    let mut kept = 0;
    for (k, &l) in eig.eigenvalues.iter().enumerate() {
        if l > CENTRE_SPREAD {
            let v = eig.eigenvectors.column(k);
            x += v * (v.dot(&r) / (l * nf));
            kept += 1;
        }
    }
    (kept >= 5).then(|| (Point3::new(x[0], x[1], x[2]), Point3::new(x[3], x[4], x[5])))
}

fn centroid(points: &[Point3<f64>]) -> Option<Point3<f64>> {
    (!points.is_empty()).then(|| {
        Point3::from(points.iter().map(|p| p.coords).sum::<Vector3<f64>>() / points.len() as f64)
    })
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
