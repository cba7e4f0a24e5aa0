//! Joint angles through the calibrated chain: inverse kinematics per frame.
//!
//! A model written by `calibrate --method chain` keeps the whole kinematic
//! tree in its `chain` key ([`crate::model::ChainJson`]): each joint's kind, centre and
//! axes in its parent's coordinates, and (in `segments.<id>.markers`) each
//! marker's position in its segment's coordinates. [`chain_model`] rebuilds
//! the [`ChainModel`] of [`handkin_fit`] from it.
//!
//! # Measuring
//! Each frame's state (the root's pose and every joint's angles) is fitted
//! to that frame's markers with the model held ([`handkin_fit::fit_chain_pose`],
//! plain least squares), started from the previous frame's state; frame 0
//! starts from the reference pose ([`reference_pose`]). Where the root has
//! three markers present, the start's root pose is first refitted to them
//! ([`handkin_fit::fit_rigid`]). A segment needs no technical frame, so a
//! phalanx with one or two markers still gets its joint's angles.
//!
//! # The angles
//! Every angle is measured from the reference pose (frame 0 of the
//! calibration trial, `reference_angles_deg`), in degrees, in (−180°, 180°]:
//! - a hinge: flexion = θ − θ_ref;
//! - a two-axis joint: the child turns by `Rot(u, θ₁) Rot(v, θ₂)`, `u` fixed
//!   in the parent and `v` in the child. Relative to the reference this is
//!   `Rot(u, θ₁ − θ₁ref) · Rot(v_ref, θ₂ − θ₂ref)`, with `v_ref` the child's
//!   axis at the reference pose: the composition [`crate::angles`] measures
//!   (the parent's axis first, then the child's). `first_axis` says whether
//!   `u` is the flexion or the abduction axis; the other angle is the other.
//! - a ball joint: not measured; its columns are empty.
//!
//! The calibration points the axes so that positive rotation flexes (and
//! abducts radially), as in [`crate::angles`], and the chain keeps those
//! directions: no sign is flipped here.
//!
//! # Missing data
//! A segment none of whose markers, nor any of its descendants', is present
//! in a frame leaves its joint's angles (and so its descendants') empty in
//! that frame; the inverse kinematics holds such angles at their start.
//! Where the root has fewer than three markers and the frame's markers leave
//! its pose undetermined (the chain's Jacobian has a null direction that
//! moves the root), every angle of the frame is empty and the next frame
//! starts from the last frame that was placed. Each joint with empty frames
//! is reported once, with their count.

use handkin_fit::{
    ChainJoint, ChainModel, ChainOptions, ChainPose, ChainSegment, JointAngles, JointKind,
    chain_markers, fit_chain_pose, fit_rigid,
};
use handkin_io::MarkerData;
use nalgebra::{DMatrix, Isometry3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};

use crate::angles::{Angles, JointSeries, TwoAxisOrder, frame_isometry};
use crate::error::{Error, ErrorKind};
use crate::model::{ChainSegmentJson, JointId, ModelJson, SegmentId};
use crate::virtual_hand::Dof;

/// The inverse kinematics of every frame: plain least squares, warm-started,
/// so a few iterations suffice; stopped far below the noise (a nanometre or
/// a microradian per step).
pub const IK_OPTIONS: ChainOptions = ChainOptions {
    huber_mm: None,
    max_iterations: 30,
    tolerance: 1e-12,
    step_tolerance: 1e-6,
};

fn request(msg: String) -> Error {
    Error::new(ErrorKind::Request, msg)
}

fn finite3(v: &[f64; 3]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// A unit quaternion from `[w, x, y, z]`, normalised; `None` if not finite or zero.
fn quaternion(q: &[f64; 4]) -> Option<UnitQuaternion<f64>> {
    let q = Quaternion::new(q[0], q[1], q[2], q[3]);
    (q.coords.iter().all(|x| x.is_finite()) && q.norm() > 1e-9)
        .then(|| UnitQuaternion::from_quaternion(q))
}

/// The joint kind named in a model file.
fn parse_kind(cs: &ChainSegmentJson) -> Result<JointKind, Error> {
    let seg = &cs.segment;
    match cs.kind.as_deref() {
        Some("hinge") => Ok(JointKind::Hinge),
        Some("hinge parallel to its parent's") => Ok(JointKind::ParallelHinge),
        Some("two-axis") => Ok(JointKind::TwoAxis {
            free_beta: cs.free_beta,
            offset: cs.offset,
        }),
        Some("ball") => Ok(JointKind::Ball),
        Some(other) => Err(request(format!(
            "the model's chain segment {seg}: unknown joint kind {other:?} (expected \"hinge\", \
             \"hinge parallel to its parent's\", \"two-axis\" or \"ball\")"
        ))),
        None => Err(request(format!(
            "the model's chain segment {seg}: a joint with no kind"
        ))),
    }
}

/// Rebuilds the whole-chain model of a model file: `None` for a model
/// without `chain` (a hierarchical calibration's, or a simulation's truth).
///
/// Each segment's markers are `segments.<id>.markers`, in the order of its
/// chain entry's `markers`; each joint's centre, axes (`[w, x, y, z]`),
/// β and offset come from the chain entry. A parallel hinge takes its parent
/// joint's axes, as the fit ties them.
///
/// # Errors
/// [`ErrorKind::Request`] naming the segment for a malformed chain: no
/// segments, a root with a parent or a joint, a segment whose parent is not
/// listed before it, an unknown segment, joint or kind, a joint that does
/// not join the segment to its parent, a marker missing from
/// `segments.<id>.markers`, a non-finite or zero centre, quaternion, β or
/// offset, or a parallel hinge whose parent's joint is not a hinge.
pub fn chain_model(model: &ModelJson) -> Result<Option<ChainModel>, Error> {
    let Some(chain) = &model.chain else {
        return Ok(None);
    };
    if chain.segments.is_empty() {
        return Err(request("the model's chain has no segments".into()));
    }
    let mut segments: Vec<ChainSegment> = Vec::with_capacity(chain.segments.len());
    for (i, cs) in chain.segments.iter().enumerate() {
        let seg = &cs.segment;
        let bad = |what: &str| request(format!("the model's chain segment {seg}: {what}"));
        let sid = SegmentId::from_id(seg).ok_or_else(|| bad("an unknown segment id"))?;
        if chain.segments[..i].iter().any(|p| &p.segment == seg) {
            return Err(bad("listed twice"));
        }
        let stored = model
            .segments
            .get(seg)
            .ok_or_else(|| bad("not among the model's segments"))?;
        let mut markers = Vec::with_capacity(cs.markers.len());
        for label in &cs.markers {
            let p = stored
                .markers
                .get(label)
                .ok_or_else(|| bad(&format!("marker {label} is not in segments.{seg}.markers")))?;
            if !finite3(p) {
                return Err(bad(&format!("marker {label} is not a finite position")));
            }
            markers.push(Point3::from(*p));
        }
        if i == 0 {
            if cs.parent.is_some() || cs.joint.is_some() {
                return Err(bad("the root (listed first) has a parent or a joint"));
            }
            segments.push(ChainSegment {
                parent: None,
                joint: None,
                markers,
            });
            continue;
        }
        let parent_id = cs
            .parent
            .as_ref()
            .ok_or_else(|| bad("no parent (only the root, listed first, has none)"))?;
        let parent = chain.segments[..i]
            .iter()
            .position(|p| &p.segment == parent_id)
            .ok_or_else(|| bad(&format!("its parent {parent_id} is not listed before it")))?;
        let joint_id = cs.joint.as_deref().ok_or_else(|| bad("no joint"))?;
        let joint = JointId::from_id(joint_id)
            .ok_or_else(|| bad(&format!("an unknown joint {joint_id:?}")))?;
        // A forearm hanging from the dorsum by the wrist runs against the
        // anatomy: the wrist's parent is the chain's child.
        let hanging = joint == JointId::Wrist
            && sid == SegmentId::Forearm
            && *parent_id == SegmentId::Dorsum.id();
        if !hanging && (joint.child() != sid || joint.parent().id() != *parent_id) {
            return Err(bad(&format!(
                "joint {joint} joins {} to {}, not {seg} to {parent_id}",
                joint.child(),
                joint.parent()
            )));
        }
        let kind = parse_kind(cs)?;
        if !finite3(&cs.center) || !cs.beta_deg.is_finite() || !cs.offset_mm.is_finite() {
            return Err(bad("a non-finite centre, beta_deg or offset_mm"));
        }
        let mut axes = quaternion(&cs.axes)
            .ok_or_else(|| bad("axes is not a unit quaternion [w, x, y, z]"))?;
        if kind == JointKind::ParallelHinge {
            let parent_joint = segments[parent].joint.as_ref();
            match parent_joint {
                Some(pj) if pj.kind == JointKind::Hinge => axes = pj.axes,
                _ => {
                    return Err(bad(&format!(
                        "a hinge parallel to its parent's, but the joint of {parent_id} is not a hinge"
                    )));
                }
            }
        }
        segments.push(ChainSegment {
            parent: Some(parent),
            joint: Some(ChainJoint {
                kind,
                center: Point3::from(cs.center),
                axes,
                beta: cs.beta_deg.to_radians(),
                offset: cs.offset_mm,
            }),
            markers,
        });
    }
    Ok(Some(ChainModel { segments }))
}

/// The chain's state at the model's reference frame: the root's pose
/// (`segments.<root>.lab_from_segment`) and every joint's reference angles
/// (`reference_angles_deg`, and `reference_rotation` for a ball joint).
/// `None` for a model without `chain`.
///
/// # Errors
/// [`ErrorKind::Request`] when the root has no `lab_from_segment` or a
/// reference value is not finite.
pub fn reference_pose(model: &ModelJson) -> Result<Option<ChainPose>, Error> {
    let Some(chain) = &model.chain else {
        return Ok(None);
    };
    let Some(root) = chain.segments.first() else {
        return Err(request("the model's chain has no segments".into()));
    };
    let frame = model
        .segments
        .get(&root.segment)
        .and_then(|s| s.lab_from_segment.as_ref())
        .ok_or_else(|| {
            request(format!(
                "the model has no reference frame (lab_from_segment) for the chain's root {}",
                root.segment
            ))
        })?;
    let root_pose = frame_isometry(frame);
    let mut joints = Vec::with_capacity(chain.segments.len());
    for cs in &chain.segments {
        if !cs.reference_angles_deg.iter().all(|a| a.is_finite()) {
            return Err(request(format!(
                "the model's chain segment {}: reference_angles_deg is not finite",
                cs.segment
            )));
        }
        let rotation = quaternion(&cs.reference_rotation).ok_or_else(|| {
            request(format!(
                "the model's chain segment {}: reference_rotation is not a unit quaternion",
                cs.segment
            ))
        })?;
        joints.push(JointAngles {
            angles: cs.reference_angles_deg.map(f64::to_radians),
            rotation,
        });
    }
    Ok(Some(ChainPose {
        root: root_pose,
        joints,
    }))
}

/// One joint of the chain, with what its angles need.
#[derive(Debug, Clone)]
struct ChainJointInfo {
    joint: JointId,
    /// Its child's index in the chain.
    segment: usize,
    kind: JointKind,
    /// Whether the first angle (about the axis fixed in the parent) is flexion.
    first_is_flexion: bool,
    /// The reference angles, radians.
    reference: [f64; 2],
    /// A forearm hanging from the dorsum: the chain's angles are the
    /// forearm's against the dorsum, so the wrist's are their negatives,
    /// and the axis fixed in the forearm is the chain's second.
    reversed: bool,
}

/// Every frame's fitted state, and where each segment was seen.
#[derive(Debug, Clone, PartialEq)]
pub struct ChainPoses {
    /// Each frame's state; `None` where the root could not be placed.
    pub poses: Vec<Option<ChainPose>>,
    /// Per frame, per chain segment: whether a marker of the segment or of
    /// one of its descendants was present.
    pub observed: Vec<Vec<bool>>,
    /// Per frame, the RMS distance of the present markers from the fitted
    /// chain, mm (`None` where the frame was not placed).
    pub rms_mm: Vec<Option<f64>>,
}

/// A chain model made ready to measure trials: its markers resolved against
/// one trial's labels.
#[derive(Debug, Clone)]
pub struct ChainMeasurer {
    model: ChainModel,
    reference: ChainPose,
    /// Each chain marker's index in the trial, in the chain's order.
    index: Vec<usize>,
    /// Each chain marker's segment.
    marker_segment: Vec<usize>,
    /// The chain's segment ids, in its order.
    segment_ids: Vec<SegmentId>,
    joints: Vec<ChainJointInfo>,
}

impl ChainMeasurer {
    /// Prepares the chain of `model` for trials labelled like `data`.
    /// `None` for a model without `chain`.
    ///
    /// # Errors
    /// As [`chain_model`] and [`reference_pose`]; [`ErrorKind::UnknownMarker`]
    /// listing every chain marker missing from the file.
    pub fn new(model: &ModelJson, data: &MarkerData) -> Result<Option<Self>, Error> {
        let (Some(chain_json), Some(chain)) = (&model.chain, chain_model(model)?) else {
            return Ok(None);
        };
        let reference = reference_pose(model)?.unwrap_or_else(|| unreachable!("a chain"));
        let mut index = Vec::new();
        let mut marker_segment = Vec::new();
        let mut missing = Vec::new();
        let mut total = 0;
        for (s, cs) in chain_json.segments.iter().enumerate() {
            for label in &cs.markers {
                total += 1;
                match crate::trial::model_marker_index(data, label) {
                    Some(i) => {
                        index.push(i);
                        marker_segment.push(s);
                    }
                    None => missing.push(label.clone()),
                }
            }
        }
        if !missing.is_empty() {
            return Err(crate::trial::missing_labels(
                data,
                &missing,
                total,
                "the model's",
            ));
        }
        let segment_ids: Vec<SegmentId> = chain_json
            .segments
            .iter()
            .map(|cs| SegmentId::from_id(&cs.segment).unwrap_or(SegmentId::Forearm))
            .collect();
        let mut joints = Vec::new();
        for joint in JointId::all() {
            let Some(s) = chain_json
                .segments
                .iter()
                .position(|cs| cs.joint.as_deref() == Some(joint.id().as_str()))
            else {
                continue;
            };
            let Some(cj) = chain.segments[s].joint.as_ref() else {
                continue;
            };
            joints.push(ChainJointInfo {
                joint,
                segment: s,
                kind: cj.kind,
                first_is_flexion: chain_json.segments[s].first_axis != "abduction",
                reference: reference.joints[s].angles,
                reversed: joint.child().id() != chain_json.segments[s].segment,
            });
        }
        Ok(Some(Self {
            model: chain,
            reference,
            index,
            marker_segment,
            segment_ids,
            joints,
        }))
    }

    /// The rebuilt chain.
    pub fn model(&self) -> &ChainModel {
        &self.model
    }

    /// The chain's state at the reference frame ([`reference_pose`]).
    pub fn reference(&self) -> &ChainPose {
        &self.reference
    }

    /// One frame's samples of the chain's markers, in the chain's order.
    fn frame(&self, data: &MarkerData, f: usize) -> Vec<Option<Point3<f64>>> {
        self.index
            .iter()
            .map(|&i| data.points.get(i).and_then(|t| t.get(f)).copied().flatten())
            .collect()
    }

    /// Per segment, whether a marker at or below it is present.
    fn seen(&self, frame: &[Option<Point3<f64>>]) -> Vec<bool> {
        let n = self.model.segments.len();
        let mut below = vec![false; n];
        for (m, s) in self.marker_segment.iter().enumerate() {
            if frame[m].is_some() {
                below[*s] = true;
            }
        }
        for s in (1..n).rev() {
            if let Some(p) = self.model.segments[s].parent
                && below[s]
            {
                below[p] = true;
            }
        }
        below
    }

    /// Every chain segment's pose in the lab in every frame of `data`
    /// (labelled as the trial given to [`ChainMeasurer::new`]), `None` where
    /// the frame was not placed or nothing at or beyond the segment was
    /// seen: what [`crate::pose::segment_poses`] gives for a chain model.
    pub fn segment_poses(&self, data: &MarkerData) -> crate::pose::SegmentPoses {
        let fitted = self.poses(data);
        let n = data.n_frames();
        let mut lab_from_segment: std::collections::BTreeMap<
            SegmentId,
            Vec<Option<Isometry3<f64>>>,
        > = self
            .segment_ids
            .iter()
            .map(|s| (*s, vec![None; n]))
            .collect();
        let mut empty = vec![0usize; self.segment_ids.len()];
        for (f, (pose, seen)) in fitted.poses.iter().zip(&fitted.observed).enumerate() {
            let lab = pose
                .as_ref()
                .map(|p| handkin_fit::chain_segment_poses(&self.model, p));
            for (i, seg) in self.segment_ids.iter().enumerate() {
                match (&lab, seen.get(i).copied().unwrap_or(false)) {
                    (Some(lab), true) => {
                        if let Some(track) = lab_from_segment.get_mut(seg) {
                            track[f] = Some(lab[i]);
                        }
                    }
                    _ => empty[i] += 1,
                }
            }
        }
        let warnings = self
            .segment_ids
            .iter()
            .zip(&empty)
            .filter(|(_, k)| **k > 0)
            .map(|(seg, k)| {
                format!(
                    "{}: segment {seg} is undefined in {k} of {n} frames",
                    data.source
                )
            })
            .collect();
        crate::pose::SegmentPoses {
            n_frames: n,
            lab_from_segment,
            warnings,
        }
    }

    /// Fits every frame of `data` (labelled as the trial given to
    /// [`ChainMeasurer::new`]), each started from the last frame placed.
    pub fn poses(&self, data: &MarkerData) -> ChainPoses {
        let n = data.n_frames();
        let n_root = self.model.segments[0].markers.len();
        let mut out = ChainPoses {
            poses: Vec::with_capacity(n),
            observed: Vec::with_capacity(n),
            rms_mm: Vec::with_capacity(n),
        };
        let mut prev = self.reference.clone();
        for f in 0..n {
            let frame = self.frame(data, f);
            out.observed.push(self.seen(&frame));
            let mut start = prev.clone();
            match fit_rigid(&self.model.segments[0].markers, &frame[..n_root]) {
                Some(root) => start.root = root,
                None => {
                    if !root_determined(&self.model, &start, &frame) {
                        out.poses.push(None);
                        out.rms_mm.push(None);
                        continue;
                    }
                }
            }
            let (pose, rms) = fit_chain_pose(&self.model, &frame, &start, &IK_OPTIONS)
                .unwrap_or_else(|_| unreachable!("the frame and the start match the chain"));
            prev = pose.clone();
            out.poses.push(Some(pose));
            out.rms_mm.push(Some(rms));
        }
        out
    }

    /// Measures every joint of the chain through `data` (labelled as the
    /// trial given to [`ChainMeasurer::new`]); see the module docs.
    pub fn measure(&self, data: &MarkerData) -> Angles {
        let fitted = self.poses(data);
        let n = data.n_frames();
        let mut warnings: Vec<String> = data
            .warnings
            .iter()
            .map(|w| format!("{}: {w}", data.source))
            .collect();
        let unplaced = fitted.poses.iter().filter(|p| p.is_none()).count();
        if unplaced > 0 {
            warnings.push(format!(
                "segment {} (the chain's root): fewer than 3 markers and the chain's pose \
                 undetermined in {unplaced} of {n} frames; every angle is empty there",
                self.segment_ids[0]
            ));
        }
        let mut joints = Vec::with_capacity(self.joints.len());
        for info in &self.joints {
            let mut flexion = Vec::with_capacity(n);
            let mut abduction = (info.joint.dof() == 2).then(|| Vec::with_capacity(n));
            let mut empty = 0usize;
            for (pose, seen) in fitted.poses.iter().zip(&fitted.observed) {
                let value = match pose {
                    Some(p) if seen[info.segment] => angles_of(info, &p.joints[info.segment]),
                    Some(_) => {
                        empty += 1;
                        (None, None)
                    }
                    None => (None, None),
                };
                flexion.push(value.0);
                if let Some(a) = abduction.as_mut() {
                    a.push(value.1);
                }
            }
            if empty > 0 {
                warnings.push(format!(
                    "segment {}: no marker on it or beyond it in {empty} of {n} frames; \
                     {} is empty there",
                    self.segment_ids[info.segment], info.joint
                ));
            }
            if info.kind == JointKind::Ball {
                warnings.push(format!(
                    "{}: a ball joint in the chain; its angles are not measured (empty)",
                    info.joint
                ));
            }
            let order = match info.kind {
                JointKind::TwoAxis { .. } => Some(TwoAxisOrder {
                    parent_axis: if info.first_is_flexion != info.reversed {
                        Dof::Flexion
                    } else {
                        Dof::Abduction
                    },
                    recorded: true,
                }),
                _ => None,
            };
            joints.push(JointSeries {
                joint: info.joint,
                flexion_deg: flexion,
                abduction_deg: abduction,
                order,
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

/// Wraps an angle in radians into (−π, π].
fn wrap(a: f64) -> f64 {
    let w = a.rem_euclid(std::f64::consts::TAU);
    if w > std::f64::consts::PI {
        w - std::f64::consts::TAU
    } else {
        w
    }
}

/// A joint's (flexion, abduction) from the reference, degrees.
fn angles_of(info: &ChainJointInfo, a: &JointAngles) -> (Option<f64>, Option<f64>) {
    let sign = if info.reversed { -1.0 } else { 1.0 };
    let d = |k: usize| Some(sign * wrap(a.angles[k] - info.reference[k]).to_degrees());
    match info.kind {
        JointKind::Hinge | JointKind::ParallelHinge => (d(0), None),
        JointKind::TwoAxis { .. } if info.first_is_flexion => (d(0), d(1)),
        JointKind::TwoAxis { .. } => (d(1), d(0)),
        JointKind::Ball => (None, None),
    }
}

/// Whether the present markers of `frame` fix the root's pose: no
/// direction of the frame's parameters (the root's pose and every joint's
/// angles) that moves the root leaves every present marker in place, to
/// first order at `pose`. Tested on the columns-normalised Jacobian of the
/// present markers' positions, by finite differences.
fn root_determined(model: &ChainModel, pose: &ChainPose, frame: &[Option<Point3<f64>>]) -> bool {
    let present: Vec<usize> = (0..frame.len()).filter(|&m| frame[m].is_some()).collect();
    if present.is_empty() {
        return false;
    }
    let base = chain_markers(model, pose);
    let h = 1e-6;
    let mut moved: Vec<ChainPose> = Vec::new();
    for k in 0..3 {
        let mut p = pose.clone();
        let mut t = Vector3::zeros();
        t[k] = h;
        p.root = Isometry3::from_parts(
            Translation3::from(p.root.translation.vector + t),
            p.root.rotation,
        );
        moved.push(p);
    }
    for k in 0..3 {
        let mut p = pose.clone();
        let mut w = Vector3::zeros();
        w[k] = h;
        // A small turn about the lab's axis k through the lab's origin.
        p.root = Isometry3::rotation(w) * p.root;
        moved.push(p);
    }
    for (s, seg) in model.segments.iter().enumerate() {
        let Some(j) = &seg.joint else { continue };
        match j.kind {
            JointKind::Hinge | JointKind::ParallelHinge | JointKind::TwoAxis { .. } => {
                for k in 0..j.kind.n_angles() {
                    let mut p = pose.clone();
                    p.joints[s].angles[k] += h;
                    moved.push(p);
                }
            }
            JointKind::Ball => {
                for k in 0..3 {
                    let mut p = pose.clone();
                    let mut w = Vector3::zeros();
                    w[k] = h;
                    p.joints[s].rotation = UnitQuaternion::new(w) * p.joints[s].rotation;
                    moved.push(p);
                }
            }
        }
    }
    let mut jac = DMatrix::zeros(3 * present.len(), moved.len());
    for (c, p) in moved.iter().enumerate() {
        let at = chain_markers(model, p);
        for (r, &m) in present.iter().enumerate() {
            let d = (at[m] - base[m]) / h;
            for k in 0..3 {
                jac[(3 * r + k, c)] = d[k];
            }
        }
    }
    // Unit columns; columns no present marker feels (unobserved joints) dropped.
    let keep: Vec<usize> = (0..jac.ncols())
        .filter(|&c| c < 6 || jac.column(c).norm() > 1e-9)
        .collect();
    let mut a = DMatrix::zeros(jac.nrows(), keep.len());
    for (i, &c) in keep.iter().enumerate() {
        let col = jac.column(c);
        let norm = col.norm();
        if norm > 0.0 {
            a.set_column(i, &(col / norm));
        }
    }
    let eig = (a.transpose() * &a).symmetric_eigen();
    let top = eig.eigenvalues.amax().max(f64::MIN_POSITIVE);
    // A null direction (σ below 1e-5 of the largest, for unit columns) with
    // a tenth of its weight or more on the root: the root may slide.
    (0..eig.eigenvalues.len()).all(|i| {
        eig.eigenvalues[i] > 1e-10 * top
            || eig.eigenvectors.column(i).rows(0, 6).norm_squared() < 1e-2
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calibrate::{CalMethod, CalibrationOptions, calibrate};
    use crate::model::Side;
    use crate::protocol::Protocol;
    use crate::virtual_hand::{HandMotion, SimOptions, SimTrial, VirtualHand, simulate};
    use crate::zero::ZeroRule;
    use handkin_fit::chain_segment_poses;

    /// 300 frames of the coupled motion at 20 Hz, the paper's noise and artefact.
    fn small_trial() -> SimTrial {
        let opts = SimOptions {
            rate_hz: 20.0,
            seed: 77,
            motion: HandMotion::coupled(7),
            ..SimOptions::default()
        };
        simulate(
            &VirtualHand::adult_male_right(),
            &opts,
            &Protocol::paper42(Side::Right),
        )
        .unwrap()
    }

    fn chain_calibration(sim: &SimTrial) -> ModelJson {
        let opts = CalibrationOptions {
            method: CalMethod::Chain,
            // From frame 0, the simulator's zero (its rest pose), so that the
            // angles compare with its truth; tests/zero.rs checks the functional zero.
            zero: ZeroRule::Frame(0),
            ..CalibrationOptions::default()
        };
        calibrate(&sim.markers, &Protocol::paper42(Side::Right), &opts).unwrap()
    }

    /// Each joint's lab centre at `pose`, by the rebuilt chain.
    fn lab_centres(
        model: &ModelJson,
        chain: &ChainModel,
        pose: &ChainPose,
    ) -> Vec<(String, Point3<f64>)> {
        let lab = chain_segment_poses(chain, pose);
        model
            .chain
            .as_ref()
            .unwrap()
            .segments
            .iter()
            .zip(&chain.segments)
            .filter_map(|(cs, seg)| {
                let (j, p, joint) = (cs.joint.clone()?, seg.parent?, seg.joint.as_ref()?);
                Some((j, lab[p] * joint.center))
            })
            .collect()
    }

    #[test]
    fn the_rebuilt_chain_reproduces_the_model_files_lab_centres() {
        let sim = small_trial();
        let model = chain_calibration(&sim);
        let chain = chain_model(&model).unwrap().unwrap();
        assert_eq!(chain.segments.len(), 17);
        let kind = |seg: &str| {
            let i = model
                .chain
                .as_ref()
                .unwrap()
                .segments
                .iter()
                .position(|s| s.segment == seg)
                .unwrap();
            chain.segments[i].joint.as_ref().map(|j| j.kind)
        };
        assert_eq!(kind("forearm"), None);
        assert!(matches!(kind("dorsum"), Some(JointKind::TwoAxis { .. })));
        assert_eq!(kind("index_mp"), Some(JointKind::Hinge));
        assert_eq!(kind("index_dp"), Some(JointKind::ParallelHinge));
        // The reference pose is the fit's frame 0: the file's lab centres, to rounding.
        let reference = reference_pose(&model).unwrap().unwrap();
        let centres = lab_centres(&model, &chain, &reference);
        assert_eq!(centres.len(), 16);
        for (j, c) in &centres {
            let want = Point3::from(model.joints[j].center);
            assert!((c - want).norm() < 1e-6, "{j}: {c} vs {want}");
        }
        // Inverse kinematics of frame 0 from that pose, with the model held
        // (plain least squares, not the fit's Huber loss): the same centres
        // within a small fraction of the 1 mm noise.
        let m = ChainMeasurer::new(&model, &sim.markers).unwrap().unwrap();
        let fitted = m.poses(&sim.markers);
        assert_eq!(fitted.poses.len(), sim.markers.n_frames());
        let pose0 = fitted.poses[0].as_ref().unwrap();
        let mut worst: f64 = 0.0;
        for (j, c) in lab_centres(&model, &chain, pose0) {
            worst = worst.max((c - Point3::from(model.joints[&j].center)).norm());
        }
        eprintln!("frame 0 by inverse kinematics: worst lab centre change {worst:.4} mm");
        assert!(worst < 0.01, "{worst} mm");
        // Every marker present, every frame placed, the residual at the noise.
        assert!(fitted.observed.iter().all(|o| o.iter().all(|&b| b)));
        let rms = fitted.rms_mm.iter().map(|r| r.unwrap()).fold(0.0, f64::max);
        assert!(rms < 1.0, "worst frame RMS {rms} mm");
    }

    #[test]
    fn a_model_without_a_chain_has_none_and_a_malformed_chain_is_named() {
        let sim = small_trial();
        assert_eq!(chain_model(&sim.truth).unwrap(), None);
        assert!(
            ChainMeasurer::new(&sim.truth, &sim.markers)
                .unwrap()
                .is_none()
        );
        let model = chain_calibration(&sim);
        let edit = |f: &dyn Fn(&mut ModelJson)| {
            let mut m = model.clone();
            f(&mut m);
            chain_model(&m).unwrap_err()
        };
        let e = edit(&|m| m.chain.as_mut().unwrap().segments[3].kind = Some("slider".into()));
        assert_eq!(e.kind(), ErrorKind::Request);
        let seg = model.chain.as_ref().unwrap().segments[3].segment.clone();
        assert!(
            e.to_string().contains(&seg) && e.to_string().contains("slider"),
            "{e}"
        );
        let e = edit(&|m| {
            m.segments.get_mut("index_mp").unwrap().markers.clear();
        });
        assert!(e.to_string().contains("index_mp"), "{e}");
        let e = edit(&|m| {
            let s = m.chain.as_mut().unwrap();
            let i = s
                .segments
                .iter()
                .position(|s| s.segment == "index_pp")
                .unwrap();
            s.segments[i].parent = Some("index_dp".into());
        });
        assert!(e.to_string().contains("index_pp"), "{e}");
        let e = edit(&|m| {
            let s = m.chain.as_mut().unwrap();
            let i = s
                .segments
                .iter()
                .position(|s| s.segment == "ring_mp")
                .unwrap();
            s.segments[i].axes = [0.0; 4];
        });
        assert!(e.to_string().contains("ring_mp"), "{e}");
    }

    #[test]
    fn an_undetermined_root_is_detected() {
        let sim = small_trial();
        let model = chain_calibration(&sim);
        let m = ChainMeasurer::new(&model, &sim.markers).unwrap().unwrap();
        let full = m.frame(&sim.markers, 10);
        let start = m.reference().clone();
        // One of the forearm's 3 markers gone: the dorsum (tied to the forearm
        // by the wrist's centre and its two angles) and the two left place it.
        // All three gone: the forearm may turn about the wrist's two axes.
        let mut two = full.clone();
        two[0] = None;
        assert!(root_determined(m.model(), &start, &two));
        let mut none = full.clone();
        for s in none.iter_mut().take(3) {
            *s = None;
        }
        assert!(!root_determined(m.model(), &start, &none));
        assert!(!root_determined(m.model(), &start, &vec![None; full.len()]));
    }
}
