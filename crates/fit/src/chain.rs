//! A whole kinematic tree fitted to every marker of every frame at once.
//!
//! The hierarchical method fits one joint at a time, from segments that each
//! carry a technical frame of three markers. A model of the whole chain
//! needs no such frame: a segment's pose follows from its parent's pose and
//! its joint's angles, so one marker on a hinge segment is enough. This is
//! the "global optimisation" of inverse kinematics (Lu and O'Connor 1999)
//! with the model's geometry among the unknowns, solved as bundle adjusters
//! solve their problems (Triggs, McLauchlan, Hartley and Fitzgibbon 2000):
//!
//! - **Unknowns.** The model: each joint's centre and axes in its parent and
//!   each marker's position in its segment ([`ChainModel`]). Each frame: the
//!   root's pose and every joint's angles ([`ChainPose`]).
//! - **Cost.** The sum over frames and markers of a robust loss of the marker
//!   residual `|p_model − p_observed|` (Huber's, with the threshold in
//!   [`ChainOptions::huber_mm`]); missing samples drop out.
//! - **Solver.** Levenberg–Marquardt with Marquardt's diagonal damping. The
//!   normal equations have an arrow shape: the frames' blocks touch one
//!   another only through the model. Each frame's block is eliminated
//!   (the Schur complement), the reduced system in the model's parameters is
//!   solved by Cholesky, and the frames' steps follow by back-substitution.
//!   Frames are processed in parallel.
//!
//! # The joints
//! A segment's coordinates coincide with its parent's, moved to the joint's
//! centre, when the joint's angles are zero. A point `y` of the child is at
//! `x` in the parent:
//! - hinge: `x = c + Rot(u, θ) y`;
//! - two-axis (universal joint): `x = c + Rot(u, θ₁) (o + Rot(v, θ₂) y)`, with `u`
//!   fixed in the parent and `v` fixed in the child, at an angle β to `u`
//!   (held at 90° unless freed), and `o` an optional offset along their
//!   common normal (zero for intersecting axes);
//! - ball: `x = c + R y`, a free rotation.
//!
//! The joint's axes are the columns of one rotation (`u` its x axis, `v` in
//! its x–y plane, the common normal its z axis), perturbed by small
//! rotations, so that unit lengths and orthogonality hold exactly.
//!
//! # Gauge freedoms
//! Some parameter changes leave every marker where it is. The damping keeps
//! the steps along them small, and [`fit_chain`] resolves those that matter
//! at the end:
//! - a hinge's centre may slide along its axis (the child's markers and
//!   joints slide back): it is put at the foot of the perpendicular from the
//!   parent segment's origin, which is the parent joint's centre, as the
//!   paper's Fig. 6 builds the PIP and DIP centres;
//! - the zero of each joint angle, absorbed by the child's coordinates, and
//!   the root's coordinates, absorbed by its pose in every frame: these
//!   change no centre or axis in the lab and are left where the start put
//!   them.

use nalgebra::{
    Cholesky, DMatrix, DVector, Dyn, Isometry3, Matrix3, Point3, Translation3, Unit,
    UnitQuaternion, Vector3,
};
use rayon::prelude::*;

use crate::error::{FitError, FitErrorKind};

/// How a joint moves its child.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// One axis, fixed in both segments.
    Hinge,
    /// Two axes: one fixed in the parent, one in the child (a universal joint).
    TwoAxis {
        /// Whether the angle β between the axes is fitted (else it is held at 90°).
        free_beta: bool,
        /// Whether the axes may be offset along their common normal.
        offset: bool,
    },
    /// A free rotation about a centre.
    Ball,
    /// A hinge whose axis is its parent joint's hinge axis, the planar digit
    /// the paper's Fig. 6 assumes: only its centre is fitted. Its parent's
    /// joint must be a [`JointKind::Hinge`].
    ParallelHinge,
}

impl JointKind {
    /// How many of the model's parameters the joint has.
    fn n_model(self) -> usize {
        match self {
            Self::Hinge => 6,
            Self::TwoAxis { free_beta, offset } => 6 + usize::from(free_beta) + usize::from(offset),
            Self::Ball | Self::ParallelHinge => 3,
        }
    }

    /// How many angles the joint has in each frame.
    pub fn n_angles(self) -> usize {
        match self {
            Self::Hinge | Self::ParallelHinge => 1,
            Self::TwoAxis { .. } => 2,
            Self::Ball => 3,
        }
    }
}

/// One joint's geometry, in its parent's coordinates.
#[derive(Debug, Clone, PartialEq)]
pub struct ChainJoint {
    /// The kind of joint.
    pub kind: JointKind,
    /// The centre, in the parent's coordinates (mm).
    pub center: Point3<f64>,
    /// The joint's axes as one rotation of the parent's coordinates: `u` is
    /// its x axis; `v` lies in its x–y plane at β from `u`; the common normal
    /// is its z axis. A ball joint ignores it.
    pub axes: UnitQuaternion<f64>,
    /// The angle between `u` and `v` (radians; two-axis joints).
    pub beta: f64,
    /// The offset of `v` from `u` along their common normal (mm; two-axis joints).
    pub offset: f64,
}

impl ChainJoint {
    /// A hinge about `axis` through `center`.
    pub fn hinge(center: Point3<f64>, axis: Unit<Vector3<f64>>) -> Self {
        Self {
            kind: JointKind::Hinge,
            center,
            axes: frame_with_x(axis, None),
            beta: std::f64::consts::FRAC_PI_2,
            offset: 0.0,
        }
    }

    /// A two-axis joint: `u` fixed in the parent, `v` in the child (both given
    /// in the parent's coordinates at zero angles). With `free_beta` false,
    /// `v` is made orthogonal to `u`.
    pub fn two_axis(
        center: Point3<f64>,
        u: Unit<Vector3<f64>>,
        v: Unit<Vector3<f64>>,
        free_beta: bool,
        offset: Option<f64>,
    ) -> Self {
        let axes = frame_with_x(u, Some(v));
        let beta = if free_beta {
            u.dot(&v).clamp(-1.0, 1.0).acos()
        } else {
            std::f64::consts::FRAC_PI_2
        };
        Self {
            kind: JointKind::TwoAxis {
                free_beta,
                offset: offset.is_some(),
            },
            center,
            axes,
            beta,
            offset: offset.unwrap_or(0.0),
        }
    }

    /// A hinge through `center` whose axis is its parent joint's hinge axis
    /// ([`JointKind::ParallelHinge`]); the fit copies that axis in.
    pub fn parallel_hinge(center: Point3<f64>) -> Self {
        Self {
            kind: JointKind::ParallelHinge,
            ..Self::ball(center)
        }
    }

    /// A ball joint about `center`.
    pub fn ball(center: Point3<f64>) -> Self {
        Self {
            kind: JointKind::Ball,
            center,
            axes: UnitQuaternion::identity(),
            beta: std::f64::consts::FRAC_PI_2,
            offset: 0.0,
        }
    }

    /// The first axis `u` (the hinge's axis), fixed in the parent, in the parent's coordinates.
    pub fn first_axis(&self) -> Unit<Vector3<f64>> {
        Unit::new_unchecked(self.axes * Vector3::x())
    }

    /// The second axis `v`, fixed in the child, in the child's coordinates.
    pub fn second_axis(&self) -> Unit<Vector3<f64>> {
        Unit::new_normalize(self.axes * Vector3::new(self.beta.cos(), self.beta.sin(), 0.0))
    }

    /// The common normal of `u` and `v`.
    fn normal(&self) -> Vector3<f64> {
        self.axes * Vector3::z()
    }
}

/// A rotation whose x axis is `x` and, if given, whose x–y plane holds `y`.
fn frame_with_x(x: Unit<Vector3<f64>>, y: Option<Unit<Vector3<f64>>>) -> UnitQuaternion<f64> {
    let helper = y
        .map(|y| y.into_inner())
        .filter(|y| x.cross(y).norm() > 1e-6)
        .unwrap_or_else(|| {
            if x.x.abs() < 0.9 {
                Vector3::x()
            } else {
                Vector3::y()
            }
        });
    let z = x.cross(&helper).normalize();
    let yy = z.cross(&x);
    let m = Matrix3::from_columns(&[x.into_inner(), yy, z]);
    UnitQuaternion::from_matrix(&m)
}

/// One segment of the tree.
#[derive(Debug, Clone, PartialEq)]
pub struct ChainSegment {
    /// The parent segment's index (`None` for the root, which must be segment 0).
    pub parent: Option<usize>,
    /// The joint to the parent (`None` for the root).
    pub joint: Option<ChainJoint>,
    /// The segment's markers, in its coordinates (mm).
    pub markers: Vec<Point3<f64>>,
}

/// A kinematic tree: segment 0 is the root, and every other segment's parent
/// comes before it.
#[derive(Debug, Clone, PartialEq)]
pub struct ChainModel {
    /// The segments, root first.
    pub segments: Vec<ChainSegment>,
}

/// One joint's angles in one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointAngles {
    /// The hinge's angle, or the two-axis joint's angles about `u` and `v` (radians).
    pub angles: [f64; 2],
    /// A ball joint's rotation of the child in the parent's coordinates.
    pub rotation: UnitQuaternion<f64>,
}

impl Default for JointAngles {
    fn default() -> Self {
        Self {
            angles: [0.0; 2],
            rotation: UnitQuaternion::identity(),
        }
    }
}

/// The chain's state in one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct ChainPose {
    /// The root's pose in the lab.
    pub root: Isometry3<f64>,
    /// Each segment's joint angles (index 0, the root, is unused).
    pub joints: Vec<JointAngles>,
}

/// Settings of [`fit_chain`] and [`fit_chain_pose`].
#[derive(Debug, Clone, PartialEq)]
pub struct ChainOptions {
    /// Huber's threshold on a marker's residual (mm): beyond it a sample's
    /// pull grows linearly, not quadratically. `None` for plain least squares.
    pub huber_mm: Option<f64>,
    /// The most Levenberg–Marquardt iterations.
    pub max_iterations: usize,
    /// Stop when an accepted step lowers the cost by less than this fraction.
    pub tolerance: f64,
    /// Stop when no parameter of an accepted step exceeds this (mm or
    /// radians): the model's for [`fit_chain`], the frame's for
    /// [`fit_chain_pose`].
    pub step_tolerance: f64,
}

impl Default for ChainOptions {
    fn default() -> Self {
        Self {
            huber_mm: Some(2.0),
            max_iterations: 100,
            tolerance: 1e-9,
            step_tolerance: 1e-4,
        }
    }
}

/// A weak prior on a length of the chain, for joints the motion may not
/// determine. Each adds `0.5 · weight · (ℓ − length)²` (mm²) to the cost.
/// Both lengths are distances between points of one segment, so that no
/// gauge freedom (the root's coordinates, carried into every segment's, or
/// a joint angle's zero) can meet the prior in place of the geometry.
///
/// For a prior to weigh as a standard deviation `σ_prior` against markers
/// of noise `σ_marker`, take `weight = (σ_marker / σ_prior)²`: where the
/// motion determines the geometry its pull is that of one sample among
/// thousands; where it does not, it holds the length instead of letting it
/// drift along the directions the data leave free.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ChainPrior {
    /// The distance from a joint's centre to its parent segment's origin
    /// (the parent joint's centre): the parent's length. `segment` is the
    /// child of the joint.
    Length {
        /// The segment whose joint the prior is on.
        segment: usize,
        /// The prior length, mm.
        length: f64,
        /// Its weight (see above).
        weight: f64,
    },
    /// The distance from a joint's centre to one of its parent's markers
    /// (`marker` numbers the markers segment by segment): for a joint whose
    /// parent is the root, whose origin is no anatomical point.
    CentreToMarker {
        /// The segment whose joint the prior is on.
        segment: usize,
        /// A marker of that segment's parent, in the model's order.
        marker: usize,
        /// The prior distance, mm.
        length: f64,
        /// Its weight (see above).
        weight: f64,
    },
    /// A joint's first axis (a hinge's axis) parallel, or perpendicular,
    /// to its parent joint's axis that is fixed in the parent segment (a
    /// hinge's axis, a two-axis joint's second axis): `0.5 · weight ·
    /// (length · |u × a|)²`, or with `u · a`, the tilt as the distance it
    /// moves a point `length` from the joint. Both axes turn with any gauge
    /// of the coordinates, so only the geometry can meet it.
    AxisToParent {
        /// The segment whose joint the prior is on.
        segment: usize,
        /// Parallel (else perpendicular) to the parent's axis.
        parallel: bool,
        /// The lever arm that turns the tilt into millimetres.
        length: f64,
        /// Its weight (see above).
        weight: f64,
    },
    /// The distance from a marker to its segment's origin (the segment's
    /// joint centre). `marker` numbers the markers segment by segment.
    MarkerRadius {
        /// The marker, in the model's order.
        marker: usize,
        /// The prior distance, mm.
        length: f64,
        /// Its weight (see above).
        weight: f64,
    },
}

impl ChainPrior {
    fn weight(&self) -> f64 {
        match *self {
            Self::Length { weight, .. }
            | Self::CentreToMarker { weight, .. }
            | Self::AxisToParent { weight, .. }
            | Self::MarkerRadius { weight, .. } => weight,
        }
    }

    fn target(&self) -> f64 {
        match *self {
            Self::Length { length, .. }
            | Self::CentreToMarker { length, .. }
            | Self::AxisToParent { length, .. }
            | Self::MarkerRadius { length, .. } => length,
        }
    }

    /// The vector whose length the prior is on, and the first of the three
    /// parameters of each point it joins, with the sign it enters with.
    /// Across a hinge's axis only: along it a hinge's centre slides freely
    /// (a gauge freedom), and its child's markers slide back.
    fn vector(&self, model: &ChainModel, layout: &Layout) -> Option<(Vector3<f64>, Vec<Signed>)> {
        let across = |s: usize, v: Vector3<f64>| match model.segments[s].joint.as_ref() {
            Some(j) if matches!(j.kind, JointKind::Hinge | JointKind::ParallelHinge) => {
                let u = j.first_axis().into_inner();
                v - u * u.dot(&v)
            }
            _ => v,
        };
        let marker_at = |marker: usize| -> Option<(usize, Vector3<f64>)> {
            let s = *layout.marker_segment.get(marker)?;
            let first: usize = model.segments[..s].iter().map(|x| x.markers.len()).sum();
            Some((s, model.segments[s].markers.get(marker - first)?.coords))
        };
        match *self {
            Self::Length { segment, .. } => {
                let j = model.segments.get(segment)?.joint.as_ref()?;
                Some((
                    across(segment, j.center.coords),
                    vec![(layout.joint[segment], 1.0)],
                ))
            }
            Self::CentreToMarker {
                segment, marker, ..
            } => {
                let seg = model.segments.get(segment)?;
                let j = seg.joint.as_ref()?;
                let (s, m) = marker_at(marker)?;
                // Only the centre answers to the prior: the parent's markers
                // are what it is measured from, and their template is the
                // data's to fix.
                (Some(s) == seg.parent)
                    .then(|| (j.center.coords - m, vec![(layout.joint[segment], 1.0)]))
            }
            Self::MarkerRadius { marker, .. } => {
                let (s, m) = marker_at(marker)?;
                Some((across(s, m), vec![(layout.marker[marker], 1.0)]))
            }
            Self::AxisToParent { .. } => None,
        }
    }

    /// An axis prior's residual (`length · (u × a)`, or `length · (u · a)`
    /// in its first component) and its Jacobian in the joint's three axis
    /// parameters (a small turn ω of the axes moves u by ω × u), with the
    /// first of those parameters. The parent's axis is held: it is the
    /// data's to fix.
    fn axis_residual(
        &self,
        model: &ChainModel,
        layout: &Layout,
    ) -> Option<(Vector3<f64>, Matrix3<f64>, usize)> {
        let Self::AxisToParent {
            segment,
            parallel,
            length,
            ..
        } = *self
        else {
            return None;
        };
        let seg = model.segments.get(segment)?;
        let j = seg.joint.as_ref()?;
        if !matches!(j.kind, JointKind::Hinge | JointKind::TwoAxis { .. }) {
            return None;
        }
        let pj = model.segments.get(seg.parent?)?.joint.as_ref()?;
        let a = match pj.kind {
            JointKind::Hinge | JointKind::ParallelHinge => pj.first_axis().into_inner(),
            JointKind::TwoAxis { .. } => pj.second_axis().into_inner(),
            JointKind::Ball => return None,
        };
        let u = j.first_axis().into_inner();
        let turn = |e: usize| Vector3::ith(e, 1.0).cross(&u);
        let (r, jac) = if parallel {
            (
                length * u.cross(&a),
                Matrix3::from_columns(&[0, 1, 2].map(|e| length * turn(e).cross(&a))),
            )
        } else {
            let mut jac = Matrix3::zeros();
            for e in 0..3 {
                jac[(0, e)] = length * turn(e).dot(&a);
            }
            (Vector3::new(length * u.dot(&a), 0.0, 0.0), jac)
        };
        Some((r, jac, layout.joint[segment] + 3))
    }
}

/// A point's first parameter, and the sign it enters a prior's vector with.
type Signed = (usize, f64);

/// The priors' share of the cost.
fn prior_cost(model: &ChainModel, layout: &Layout, priors: &[ChainPrior]) -> f64 {
    priors
        .iter()
        .filter_map(|p| {
            if let Some((r, _, _)) = p.axis_residual(model, layout) {
                return Some(0.5 * p.weight() * r.norm_squared());
            }
            let (v, _) = p.vector(model, layout)?;
            Some(0.5 * p.weight() * (v.norm() - p.target()).powi(2))
        })
        .sum()
}

/// Adds the priors' normal equations (Gauss–Newton) to the model's block.
fn add_priors(
    model: &ChainModel,
    layout: &Layout,
    priors: &[ChainPrior],
    u: &mut DMatrix<f64>,
    bg: &mut DVector<f64>,
) {
    for p in priors {
        if let Some((r, jac, g)) = p.axis_residual(model, layout) {
            let w = p.weight();
            let jtj = jac.transpose() * jac;
            let jtr = jac.transpose() * r;
            for a in 0..3 {
                bg[g + a] -= w * jtr[a];
                for b in 0..3 {
                    u[(g + a, g + b)] += w * jtj[(a, b)];
                }
            }
            continue;
        }
        let Some((v, at)) = p.vector(model, layout) else {
            continue;
        };
        let Some(dir) = v.try_normalize(1e-9) else {
            continue;
        };
        let r = v.norm() - p.target();
        let w = p.weight();
        for &(g, sg) in &at {
            for a in 0..3 {
                bg[g + a] -= w * r * sg * dir[a];
                for &(h, sh) in &at {
                    for b in 0..3 {
                        u[(g + a, h + b)] += w * sg * sh * dir[a] * dir[b];
                    }
                }
            }
        }
    }
}

/// Why a chain fit stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChainStop {
    /// The cost fell by less than the tolerance.
    Converged,
    /// No damping gave a step that lowered the cost.
    NoDescent,
    /// The iteration limit.
    MaxIterations,
}

/// What [`fit_chain`] found.
#[derive(Debug, Clone)]
pub struct ChainFit {
    /// The fitted model.
    pub model: ChainModel,
    /// The fitted state of every frame.
    pub poses: Vec<ChainPose>,
    /// The root-mean-square marker residual over every present sample (mm).
    pub rms_mm: f64,
    /// Each marker's root-mean-square residual (mm), in the model's marker order.
    pub marker_rms_mm: Vec<f64>,
    /// Samples whose residual ends beyond Huber's threshold.
    pub outliers: usize,
    /// Accepted iterations.
    pub iterations: usize,
    /// Why it stopped.
    pub stop: ChainStop,
}

/// Where each parameter lives in the model's and the frame's vectors.
struct Layout {
    /// First model parameter of each segment's joint.
    joint: Vec<usize>,
    /// First model parameter of each marker (markers numbered segment by segment).
    marker: Vec<usize>,
    /// Each marker's segment.
    marker_segment: Vec<usize>,
    /// First frame parameter of each segment's joint angles (the root's pose is 0..6).
    angle: Vec<usize>,
    n_model: usize,
    n_frame: usize,
}

impl Layout {
    fn new(model: &ChainModel) -> Self {
        let mut joint = vec![0; model.segments.len()];
        let mut angle = vec![0; model.segments.len()];
        let (mut g, mut f) = (0, 6);
        for (s, seg) in model.segments.iter().enumerate() {
            if let Some(j) = &seg.joint {
                joint[s] = g;
                g += j.kind.n_model();
                angle[s] = f;
                f += j.kind.n_angles();
            }
        }
        let mut marker = Vec::new();
        let mut marker_segment = Vec::new();
        for (s, seg) in model.segments.iter().enumerate() {
            for _ in &seg.markers {
                marker.push(g);
                marker_segment.push(s);
                g += 3;
            }
        }
        Self {
            joint,
            marker,
            marker_segment,
            angle,
            n_model: g,
            n_frame: f,
        }
    }
}

/// Every segment's placement in the lab in one frame, with what the
/// derivatives need.
struct Kinematics {
    /// Each segment's rotation, lab from segment.
    rot: Vec<Matrix3<f64>>,
    /// Each segment's origin in the lab.
    origin: Vec<Vector3<f64>>,
    /// Each joint's centre in the lab.
    center: Vec<Vector3<f64>>,
    /// Each joint's `u` in the lab.
    u: Vec<Vector3<f64>>,
    /// Each two-axis joint's `v` in the lab.
    v: Vec<Vector3<f64>>,
    /// Each two-axis joint's common normal, turned by the first angle, in the lab.
    n: Vec<Vector3<f64>>,
}

fn axis_rotation(axis: &Vector3<f64>, angle: f64) -> Matrix3<f64> {
    *nalgebra::Rotation3::from_axis_angle(&Unit::new_unchecked(*axis), angle).matrix()
}

fn kinematics(model: &ChainModel, pose: &ChainPose) -> Kinematics {
    let n = model.segments.len();
    let mut k = Kinematics {
        rot: vec![Matrix3::identity(); n],
        origin: vec![Vector3::zeros(); n],
        center: vec![Vector3::zeros(); n],
        u: vec![Vector3::zeros(); n],
        v: vec![Vector3::zeros(); n],
        n: vec![Vector3::zeros(); n],
    };
    k.rot[0] = *pose.root.rotation.to_rotation_matrix().matrix();
    k.origin[0] = pose.root.translation.vector;
    for s in 1..n {
        let seg = &model.segments[s];
        let (Some(p), Some(j)) = (seg.parent, &seg.joint) else {
            continue;
        };
        let (rp, op) = (k.rot[p], k.origin[p]);
        let c = op + rp * j.center.coords;
        let a = &pose.joints[s];
        let u = j.first_axis().into_inner();
        let (rel, origin) = match j.kind {
            JointKind::Hinge | JointKind::ParallelHinge => {
                (axis_rotation(&u, a.angles[0]), j.center.coords)
            }
            JointKind::TwoAxis { .. } => {
                let r1 = axis_rotation(&u, a.angles[0]);
                let v = j.second_axis().into_inner();
                let r2 = axis_rotation(&v, a.angles[1]);
                k.v[s] = rp * r1 * v;
                k.n[s] = rp * r1 * j.normal();
                (r1 * r2, j.center.coords + r1 * (j.offset * j.normal()))
            }
            JointKind::Ball => (*a.rotation.to_rotation_matrix().matrix(), j.center.coords),
        };
        k.center[s] = c;
        k.u[s] = rp * u;
        k.rot[s] = rp * rel;
        k.origin[s] = op + rp * origin;
    }
    k
}

/// The lab position of every marker of the model in one frame, segment by segment.
pub fn chain_markers(model: &ChainModel, pose: &ChainPose) -> Vec<Point3<f64>> {
    let k = kinematics(model, pose);
    model
        .segments
        .iter()
        .enumerate()
        .flat_map(|(s, seg)| {
            let (r, o) = (k.rot[s], k.origin[s]);
            seg.markers
                .iter()
                .map(move |m| Point3::from(o + r * m.coords))
        })
        .collect()
}

/// Every segment's pose in the lab (lab from segment) in one frame.
pub fn chain_segment_poses(model: &ChainModel, pose: &ChainPose) -> Vec<Isometry3<f64>> {
    let k = kinematics(model, pose);
    (0..model.segments.len())
        .map(|s| {
            let q = UnitQuaternion::from_matrix(&k.rot[s]);
            Isometry3::from_parts(Translation3::from(k.origin[s]), q)
        })
        .collect()
}

/// Huber's loss of a residual of length `r` and its weight in the normal equations.
fn robust(r: f64, huber: Option<f64>) -> (f64, f64) {
    match huber {
        Some(d) if r > d => (d * (r - 0.5 * d), d / r),
        _ => (0.5 * r * r, 1.0),
    }
}

/// A frame's share of the normal equations: its own block, its coupling to
/// the model and its right-hand side. The model's own block is added to the
/// caller's accumulator.
struct FrameBlock {
    v: DMatrix<f64>,
    w: DMatrix<f64>,
    b: DVector<f64>,
}

/// Columns of one marker sample's Jacobian (3 rows each).
#[derive(Default)]
struct Columns {
    model: Vec<(usize, Vector3<f64>)>,
    frame: Vec<(usize, Vector3<f64>)>,
}

/// The Jacobian columns of marker `m` at lab position `p` in one frame.
fn columns(
    model: &ChainModel,
    layout: &Layout,
    k: &Kinematics,
    m: usize,
    p: &Vector3<f64>,
    with_model: bool,
    cols: &mut Columns,
) {
    cols.model.clear();
    cols.frame.clear();
    let s0 = layout.marker_segment[m];
    let t = k.origin[0];
    for e in 0..3 {
        let axis = Vector3::ith(e, 1.0);
        cols.frame.push((e, axis.cross(&(p - t))));
        cols.frame.push((3 + e, axis));
    }
    if with_model {
        let r = k.rot[s0];
        for e in 0..3 {
            cols.model
                .push((layout.marker[m] + e, r.column(e).into_owned()));
        }
    }
    let mut s = s0;
    while let Some(parent) = model.segments[s].parent {
        let Some(j) = &model.segments[s].joint else {
            break;
        };
        let c = k.center[s];
        let (rp, rs, os) = (k.rot[parent], k.rot[s], k.origin[s]);
        let fa = layout.angle[s];
        match j.kind {
            JointKind::Hinge | JointKind::ParallelHinge => {
                cols.frame.push((fa, k.u[s].cross(&(p - c))));
            }
            JointKind::TwoAxis { .. } => {
                cols.frame.push((fa, k.u[s].cross(&(p - c))));
                cols.frame.push((fa + 1, k.v[s].cross(&(p - os))));
            }
            JointKind::Ball => {
                for e in 0..3 {
                    cols.frame
                        .push((fa + e, Vector3::ith(e, 1.0).cross(&(p - c))));
                }
            }
        }
        if with_model {
            let g = layout.joint[s];
            for e in 0..3 {
                cols.model.push((g + e, rp.column(e).into_owned()));
            }
            // A turn of the axes; a parallel hinge's axis turns with its parent joint's.
            let axes_at = match j.kind {
                JointKind::Ball => None,
                JointKind::ParallelHinge => Some(layout.joint[parent] + 3),
                _ => Some(g + 3),
            };
            if let Some(a) = axes_at {
                for e in 0..3 {
                    let col = rp.column(e).cross(&(p - c)) - rs.column(e).cross(&(p - os));
                    cols.model.push((a + e, col));
                }
            }
            if let JointKind::TwoAxis { free_beta, offset } = j.kind {
                let mut next = g + 6;
                if free_beta {
                    let n_child = rs * j.normal();
                    cols.model.push((next, (k.n[s] - n_child).cross(&(p - os))));
                    next += 1;
                }
                if offset {
                    cols.model.push((next, k.n[s]));
                }
            }
        }
        s = parent;
    }
}

/// The cost of one frame and, if asked, its block of the normal equations
/// (its model block added to `u`, `bg`).
#[allow(clippy::too_many_arguments)]
fn frame_system(
    model: &ChainModel,
    layout: &Layout,
    pose: &ChainPose,
    observed: &[Option<Point3<f64>>],
    huber: Option<f64>,
    with_model: bool,
    acc: Option<(&mut DMatrix<f64>, &mut DVector<f64>)>,
) -> (f64, FrameBlock) {
    let k = kinematics(model, pose);
    let nf = layout.n_frame;
    let ng = if with_model { layout.n_model } else { 0 };
    let mut block = FrameBlock {
        v: DMatrix::zeros(nf, nf),
        w: DMatrix::zeros(ng, nf),
        b: DVector::zeros(nf),
    };
    let mut cost = 0.0;
    let mut cols = Columns::default();
    let mut acc = acc;
    let mut m = 0;
    for (s, seg) in model.segments.iter().enumerate() {
        for local in &seg.markers {
            let idx = m;
            m += 1;
            let Some(obs) = observed.get(idx).copied().flatten() else {
                continue;
            };
            let p = k.origin[s] + k.rot[s] * local.coords;
            let r = p - obs.coords;
            let (rho, w) = robust(r.norm(), huber);
            cost += rho;
            columns(model, layout, &k, idx, &p, with_model, &mut cols);
            for &(i, ci) in &cols.frame {
                block.b[i] -= w * ci.dot(&r);
                for &(j, cj) in &cols.frame {
                    block.v[(i, j)] += w * ci.dot(&cj);
                }
            }
            if let Some((u, bg)) = acc.as_mut() {
                for &(i, ci) in &cols.model {
                    bg[i] -= w * ci.dot(&r);
                    for &(j, cj) in &cols.model {
                        u[(i, j)] += w * ci.dot(&cj);
                    }
                    for &(j, cj) in &cols.frame {
                        block.w[(i, j)] += w * ci.dot(&cj);
                    }
                }
            }
        }
    }
    (cost, block)
}

fn frame_cost(
    model: &ChainModel,
    pose: &ChainPose,
    observed: &[Option<Point3<f64>>],
    huber: Option<f64>,
) -> f64 {
    chain_markers(model, pose)
        .iter()
        .zip(observed)
        .filter_map(|(p, o)| o.map(|o| robust((p - o).norm(), huber).0))
        .sum()
}

fn small_rotation(w: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(*w)
}

/// The model moved by the step `d` of its parameters.
fn step_model(model: &ChainModel, layout: &Layout, d: &DVector<f64>) -> ChainModel {
    let mut out = model.clone();
    for (s, seg) in out.segments.iter_mut().enumerate() {
        if let Some(j) = seg.joint.as_mut() {
            let g = layout.joint[s];
            j.center += Vector3::new(d[g], d[g + 1], d[g + 2]);
            if !matches!(j.kind, JointKind::Ball | JointKind::ParallelHinge) {
                let w = Vector3::new(d[g + 3], d[g + 4], d[g + 5]);
                j.axes = small_rotation(&w) * j.axes;
            }
            if let JointKind::TwoAxis { free_beta, offset } = j.kind {
                let mut next = g + 6;
                if free_beta {
                    j.beta += d[next];
                    next += 1;
                }
                if offset {
                    j.offset += d[next];
                }
            }
        }
    }
    tie_axes(&mut out);
    let mut m = 0;
    for seg in &mut out.segments {
        for p in &mut seg.markers {
            let g = layout.marker[m];
            p.coords += Vector3::new(d[g], d[g + 1], d[g + 2]);
            m += 1;
        }
    }
    out
}

/// Gives each parallel hinge its parent joint's axes.
fn tie_axes(model: &mut ChainModel) {
    for s in 1..model.segments.len() {
        let Some(parent) = model.segments[s].parent else {
            continue;
        };
        let parent_axes = model.segments[parent].joint.as_ref().map(|j| j.axes);
        if let (Some(j), Some(axes)) = (model.segments[s].joint.as_mut(), parent_axes)
            && j.kind == JointKind::ParallelHinge
        {
            j.axes = axes;
        }
    }
}

/// A frame's state moved by the step `d` of its parameters.
fn step_pose(model: &ChainModel, layout: &Layout, pose: &ChainPose, d: &[f64]) -> ChainPose {
    let mut out = pose.clone();
    let w = Vector3::new(d[0], d[1], d[2]);
    let rot = small_rotation(&w) * pose.root.rotation;
    out.root = Isometry3::from_parts(
        Translation3::from(pose.root.translation.vector + Vector3::new(d[3], d[4], d[5])),
        rot,
    );
    let needs_parents = model
        .segments
        .iter()
        .any(|s| matches!(s.joint.as_ref().map(|j| j.kind), Some(JointKind::Ball)));
    let k = needs_parents.then(|| kinematics(model, pose));
    for (s, seg) in model.segments.iter().enumerate() {
        let Some(j) = &seg.joint else { continue };
        let f = layout.angle[s];
        match j.kind {
            JointKind::Hinge | JointKind::ParallelHinge => out.joints[s].angles[0] += d[f],
            JointKind::TwoAxis { .. } => {
                out.joints[s].angles[0] += d[f];
                out.joints[s].angles[1] += d[f + 1];
            }
            JointKind::Ball => {
                if let (Some(k), Some(p)) = (&k, seg.parent) {
                    let lab = Vector3::new(d[f], d[f + 1], d[f + 2]);
                    let local = k.rot[p].transpose() * lab;
                    out.joints[s].rotation = small_rotation(&local) * pose.joints[s].rotation;
                }
            }
        }
    }
    out
}

/// Marquardt's damping of a symmetric matrix, in place: the diagonal scaled
/// by `1 + lambda`, plus a floor for parameters that no sample touches.
fn damp(a: &mut DMatrix<f64>, lambda: f64) {
    let n = a.nrows();
    let mean = (0..n).map(|i| a[(i, i)]).sum::<f64>() / n.max(1) as f64;
    let floor = 1e-9 * mean.max(1e-12);
    for i in 0..n {
        a[(i, i)] = a[(i, i)] * (1.0 + lambda) + floor * (1.0 + lambda);
    }
}

fn check_model(model: &ChainModel, observed: &[Vec<Option<Point3<f64>>>]) -> Result<(), FitError> {
    let segs = &model.segments;
    if segs.is_empty() || segs[0].parent.is_some() || segs[0].joint.is_some() {
        return Err(FitError::new(
            FitErrorKind::Shape,
            "the chain's first segment must be its root, with no parent and no joint",
        ));
    }
    for (s, seg) in segs.iter().enumerate().skip(1) {
        match (seg.parent, &seg.joint) {
            (Some(p), Some(j)) if j.kind == JointKind::ParallelHinge => {
                let parent_kind = segs[p].joint.as_ref().map(|pj| pj.kind);
                if p >= s || parent_kind != Some(JointKind::Hinge) {
                    return Err(FitError::new(
                        FitErrorKind::Shape,
                        format!(
                            "chain segment {s}: a parallel hinge needs a hinge as its parent's joint"
                        ),
                    ));
                }
            }
            (Some(p), Some(_)) if p < s => {}
            _ => {
                return Err(FitError::new(
                    FitErrorKind::Shape,
                    format!("chain segment {s} needs a joint and a parent listed before it"),
                ));
            }
        }
    }
    let n_markers: usize = segs.iter().map(|s| s.markers.len()).sum();
    if observed.len() != n_markers {
        return Err(FitError::new(
            FitErrorKind::Shape,
            format!(
                "{} marker trajectories for a chain of {n_markers} markers",
                observed.len()
            ),
        ));
    }
    let n_frames = observed.first().map_or(0, Vec::len);
    if observed.iter().any(|m| m.len() != n_frames) {
        return Err(FitError::new(
            FitErrorKind::Shape,
            "marker trajectories of different lengths",
        ));
    }
    for (m, track) in observed.iter().enumerate() {
        if let Some(f) = track
            .iter()
            .position(|p| p.is_some_and(|p| !p.coords.iter().all(|x| x.is_finite())))
        {
            return Err(FitError::new(
                FitErrorKind::NonFinite,
                format!("marker {m}: non-finite sample at frame {f}"),
            ));
        }
    }
    Ok(())
}

/// Fits the whole chain, model and poses, to every marker of every frame.
///
/// `observed` holds one trajectory per model marker, in the model's order
/// (segment by segment); `start` the starting state of each frame. The
/// start must be near enough for Levenberg–Marquardt: a hierarchical
/// calibration, or a scaled model with poses from [`fit_chain_pose`].
///
/// # Errors
/// [`FitErrorKind::Shape`] if the model is not a tree with its root first,
/// or the trajectories or starting poses do not match it;
/// [`FitErrorKind::NonFinite`] for a non-finite sample;
/// [`FitErrorKind::Numerical`] if the cost is not finite at the start.
pub fn fit_chain(
    model: &ChainModel,
    observed: &[Vec<Option<Point3<f64>>>],
    start: &[ChainPose],
    options: &ChainOptions,
) -> Result<ChainFit, FitError> {
    fit_chain_with_priors(model, observed, start, options, &[])
}

/// [`fit_chain`] with weak priors on some of its lengths ([`ChainPrior`]).
///
/// # Errors
/// As [`fit_chain`]; also [`FitErrorKind::Shape`] for a prior on a
/// segment that has no joint, and [`FitErrorKind::NonFinite`] for a prior
/// that is not finite or has a negative weight.
pub fn fit_chain_with_priors(
    model: &ChainModel,
    observed: &[Vec<Option<Point3<f64>>>],
    start: &[ChainPose],
    options: &ChainOptions,
    priors: &[ChainPrior],
) -> Result<ChainFit, FitError> {
    check_model(model, observed)?;
    let layout = Layout::new(model);
    for p in priors {
        if p.vector(model, &layout).is_none() && p.axis_residual(model, &layout).is_none() {
            return Err(FitError::new(
                FitErrorKind::Shape,
                format!("a length prior on a joint or marker the chain does not have: {p:?}"),
            ));
        }
        if !(p.weight() >= 0.0 && p.weight().is_finite() && p.target().is_finite()) {
            return Err(FitError::new(
                FitErrorKind::NonFinite,
                format!("a length prior that is not finite: {p:?}"),
            ));
        }
    }
    let n_frames = observed.first().map_or(0, Vec::len);
    if start.len() != n_frames || start.iter().any(|p| p.joints.len() != model.segments.len()) {
        return Err(FitError::new(
            FitErrorKind::Shape,
            format!(
                "{} starting poses for {n_frames} frames of a {}-segment chain",
                start.len(),
                model.segments.len()
            ),
        ));
    }
    let mut model = model.clone();
    tie_axes(&mut model);
    let frames: Vec<Vec<Option<Point3<f64>>>> = (0..n_frames)
        .map(|f| observed.iter().map(|m| m[f]).collect())
        .collect();
    // Every sum over frames runs in fixed chunks of SUM_CHUNK frames, each
    // summed in frame order, and the chunks' sums are added in order: the
    // same bits on any number of threads (rayon's own sum and reduce split
    // the work where its scheduler happens to).
    let total_cost = |model: &ChainModel, poses: &[ChainPose]| -> f64 {
        let partial: Vec<f64> = frames
            .par_chunks(SUM_CHUNK)
            .zip(poses.par_chunks(SUM_CHUNK))
            .map(|(os, ps)| {
                os.iter()
                    .zip(ps)
                    .map(|(o, p)| frame_cost(model, p, o, options.huber_mm))
                    .sum::<f64>()
            })
            .collect();
        partial.iter().sum::<f64>() + prior_cost(model, &layout, priors)
    };
    let mut poses = start.to_vec();
    let mut cost = total_cost(&model, &poses);
    if !cost.is_finite() {
        return Err(FitError::new(
            FitErrorKind::Numerical,
            "the chain's starting cost is not finite",
        ));
    }
    let ng = layout.n_model;
    let mut lambda = 1e-4;
    let mut iterations = 0;
    let mut stop = ChainStop::MaxIterations;
    'outer: for _ in 0..options.max_iterations {
        // The normal equations at the current point.
        let chunks: Vec<(DMatrix<f64>, DVector<f64>, Vec<FrameBlock>)> = frames
            .par_chunks(SUM_CHUNK)
            .zip(poses.par_chunks(SUM_CHUNK))
            .map(|(os, ps)| {
                let mut u = DMatrix::zeros(ng, ng);
                let mut bg = DVector::zeros(ng);
                let mut blocks = Vec::with_capacity(os.len());
                for (o, p) in os.iter().zip(ps) {
                    let (_, block) = frame_system(
                        &model,
                        &layout,
                        p,
                        o,
                        options.huber_mm,
                        true,
                        Some((&mut u, &mut bg)),
                    );
                    blocks.push(block);
                }
                (u, bg, blocks)
            })
            .collect();
        let mut u = DMatrix::zeros(ng, ng);
        let mut bg = DVector::zeros(ng);
        let mut blocks: Vec<FrameBlock> = Vec::with_capacity(n_frames);
        for (cu, cb, cblocks) in chunks {
            u += cu;
            bg += cb;
            blocks.extend(cblocks);
        }
        add_priors(&model, &layout, priors, &mut u, &mut bg);
        loop {
            let Some((dg, df)) = schur_step(&u, &bg, &blocks, lambda) else {
                lambda *= 10.0;
                if lambda > 1e12 {
                    stop = ChainStop::NoDescent;
                    break 'outer;
                }
                continue;
            };
            let new_model = step_model(&model, &layout, &dg);
            let new_poses: Vec<ChainPose> = poses
                .par_iter()
                .zip(&df)
                .map(|(p, d)| step_pose(&model, &layout, p, d.as_slice()))
                .collect();
            let new_cost = total_cost(&new_model, &new_poses);
            if new_cost.is_finite() && new_cost < cost {
                let drop = (cost - new_cost) / cost.max(f64::MIN_POSITIVE);
                let tiny = dg.amax() < options.step_tolerance;
                model = new_model;
                poses = new_poses;
                cost = new_cost;
                iterations += 1;
                lambda = (lambda / 3.0).max(1e-9);
                if drop < options.tolerance || tiny {
                    stop = ChainStop::Converged;
                    break 'outer;
                }
                break;
            }
            lambda *= 4.0;
            if lambda > 1e12 {
                stop = if iterations > 0 {
                    ChainStop::Converged
                } else {
                    ChainStop::NoDescent
                };
                break 'outer;
            }
        }
    }
    slide_hinges(&mut model);
    let (rms_mm, marker_rms_mm, outliers) = residuals(&model, &poses, &frames, options.huber_mm);
    Ok(ChainFit {
        model,
        poses,
        rms_mm,
        marker_rms_mm,
        outliers,
        iterations,
        stop,
    })
}

/// Frames per chunk of every sum over frames: fixed, so that the sums, and
/// with them the fit, are the same bits on any number of threads.
const SUM_CHUNK: usize = 32;

/// One Levenberg–Marquardt step by the Schur complement: the model's step
/// and each frame's. `None` if a damped block is not positive definite.
fn schur_step(
    u: &DMatrix<f64>,
    bg: &DVector<f64>,
    blocks: &[FrameBlock],
    lambda: f64,
) -> Option<(DVector<f64>, Vec<DVector<f64>>)> {
    let ng = u.nrows();
    let factored: Vec<Option<Cholesky<f64, Dyn>>> = blocks
        .par_iter()
        .map(|b| {
            let mut v = b.v.clone();
            damp(&mut v, lambda);
            Cholesky::new(v)
        })
        .collect();
    if factored.iter().any(Option::is_none) {
        return None;
    }
    let factored: Vec<Cholesky<f64, Dyn>> = factored.into_iter().flatten().collect();
    // In fixed chunks, added in order, as the normal equations (the same
    // bits on any number of threads).
    let chunks: Vec<(DMatrix<f64>, DVector<f64>)> = blocks
        .par_chunks(SUM_CHUNK)
        .zip(factored.par_chunks(SUM_CHUNK))
        .map(|(bs, chs)| {
            let mut s = DMatrix::zeros(ng, ng);
            let mut r = DVector::zeros(ng);
            for (b, ch) in bs.iter().zip(chs) {
                // X = L⁻¹ Wᵀ, so that W V⁻¹ Wᵀ = XᵀX and W V⁻¹ b = Xᵀ L⁻¹ b.
                let l = ch.l_dirty();
                // Xᵀ = W L⁻ᵀ, by solving X Lᵀ = ... one row of W at a time
                // would be slower than this one triangular solve of Wᵀ.
                if let (Some(x), Some(z)) = (
                    l.solve_lower_triangular(&b.w.transpose()),
                    l.solve_lower_triangular(&b.b),
                ) {
                    let xt = x.transpose();
                    // `gemm` (unlike `gemm_tr`) runs on the blocked kernel.
                    s.gemm(1.0, &xt, &x, 1.0);
                    r.gemv(1.0, &xt, &z, 1.0);
                }
            }
            (s, r)
        })
        .collect();
    let mut reduced = DMatrix::zeros(ng, ng);
    let mut rhs = DVector::zeros(ng);
    for (cs, cr) in chunks {
        reduced += cs;
        rhs += cr;
    }
    let mut s = u.clone();
    damp(&mut s, lambda);
    s -= reduced;
    let rhs = bg - rhs;
    let dg = if ng == 0 {
        DVector::zeros(0)
    } else {
        Cholesky::new(s)?.solve(&rhs)
    };
    let df = blocks
        .par_iter()
        .zip(&factored)
        .map(|(b, ch)| ch.solve(&(&b.b - b.w.tr_mul(&dg))))
        .collect();
    Some((dg, df))
}

/// The RMS residual over all samples, each marker's, and the count beyond Huber's threshold.
fn residuals(
    model: &ChainModel,
    poses: &[ChainPose],
    frames: &[Vec<Option<Point3<f64>>>],
    huber: Option<f64>,
) -> (f64, Vec<f64>, usize) {
    let n_markers: usize = model.segments.iter().map(|s| s.markers.len()).sum();
    let mut sum = vec![0.0; n_markers];
    let mut count = vec![0usize; n_markers];
    let mut outliers = 0;
    for (o, p) in frames.iter().zip(poses) {
        for (m, (q, obs)) in chain_markers(model, p).iter().zip(o).enumerate() {
            if let Some(obs) = obs {
                let r = (q - obs).norm();
                sum[m] += r * r;
                count[m] += 1;
                if huber.is_some_and(|h| r > h) {
                    outliers += 1;
                }
            }
        }
    }
    let total = sum.iter().sum::<f64>() / count.iter().sum::<usize>().max(1) as f64;
    let per = sum
        .iter()
        .zip(&count)
        .map(|(s, &c)| {
            if c > 0 {
                (s / c as f64).sqrt()
            } else {
                f64::NAN
            }
        })
        .collect();
    (total.sqrt(), per, outliers)
}

/// Puts each hinge's centre at the foot of the perpendicular from its
/// parent segment's origin to its axis, moving the child's markers and
/// joints so that no marker moves.
pub fn slide_hinges(model: &mut ChainModel) {
    for s in 1..model.segments.len() {
        let Some(j) = model.segments[s].joint.clone() else {
            continue;
        };
        if !matches!(j.kind, JointKind::Hinge | JointKind::ParallelHinge) {
            continue;
        }
        let u = j.first_axis().into_inner();
        let t = -j.center.coords.dot(&u);
        let shift = t * u;
        if let Some(jj) = model.segments[s].joint.as_mut() {
            jj.center += shift;
        }
        for m in &mut model.segments[s].markers {
            *m -= shift;
        }
        for c in s + 1..model.segments.len() {
            if model.segments[c].parent == Some(s)
                && let Some(jc) = model.segments[c].joint.as_mut()
            {
                jc.center -= shift;
            }
        }
    }
}

/// Fits one frame's state to its markers with the model held: inverse
/// kinematics, started from `start` (the previous frame's state, say).
///
/// `observed` holds the frame's sample of each model marker, in the
/// model's order. Joints none of whose descendants' markers are present
/// keep their starting angles; the second value says, for each segment,
/// whether any marker at or below it was present.
///
/// # Errors
/// [`FitErrorKind::Shape`] if `observed` or `start` do not match the model.
pub fn fit_chain_pose(
    model: &ChainModel,
    observed: &[Option<Point3<f64>>],
    start: &ChainPose,
    options: &ChainOptions,
) -> Result<(ChainPose, f64), FitError> {
    let n_markers: usize = model.segments.iter().map(|s| s.markers.len()).sum();
    if observed.len() != n_markers || start.joints.len() != model.segments.len() {
        return Err(FitError::new(
            FitErrorKind::Shape,
            format!(
                "{} samples for a chain of {n_markers} markers, or a pose of another chain",
                observed.len()
            ),
        ));
    }
    let layout = Layout::new(model);
    let mut pose = start.clone();
    let mut cost = frame_cost(model, &pose, observed, options.huber_mm);
    let mut lambda = 1e-4;
    for _ in 0..options.max_iterations {
        let (_, block) = frame_system(
            model,
            &layout,
            &pose,
            observed,
            options.huber_mm,
            false,
            None,
        );
        let mut accepted = false;
        while lambda < 1e12 {
            let mut v = block.v.clone();
            damp(&mut v, lambda);
            if let Some(ch) = Cholesky::new(v) {
                let d = ch.solve(&block.b);
                let next = step_pose(model, &layout, &pose, d.as_slice());
                let c = frame_cost(model, &next, observed, options.huber_mm);
                if c.is_finite() && c < cost {
                    let drop = (cost - c) / cost.max(f64::MIN_POSITIVE);
                    pose = next;
                    cost = c;
                    lambda = (lambda / 3.0).max(1e-9);
                    accepted = drop >= options.tolerance && d.amax() >= options.step_tolerance;
                    break;
                }
            }
            lambda *= 4.0;
        }
        if !accepted {
            break;
        }
    }
    let present = observed.iter().filter(|o| o.is_some()).count();
    let rms = if present == 0 {
        f64::NAN
    } else {
        let sum: f64 = chain_markers(model, &pose)
            .iter()
            .zip(observed)
            .filter_map(|(p, o)| o.map(|o| (p - o).norm_squared()))
            .sum();
        (sum / present as f64).sqrt()
    };
    Ok((pose, rms))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A root with three markers, a two-axis joint, then a hinge with one marker.
    fn finger(kind: JointKind) -> ChainModel {
        let root = ChainSegment {
            parent: None,
            joint: None,
            markers: vec![
                Point3::new(0.0, 0.0, 10.0),
                Point3::new(30.0, 0.0, 12.0),
                Point3::new(10.0, 25.0, 11.0),
            ],
        };
        let u = Unit::new_normalize(Vector3::new(0.0, 1.0, 0.1));
        let v = Unit::new_normalize(Vector3::new(0.1, 0.0, 1.0));
        let mcp = match kind {
            JointKind::TwoAxis { free_beta, offset } => ChainJoint::two_axis(
                Point3::new(60.0, 5.0, 0.0),
                u,
                if free_beta {
                    Unit::new_normalize(Vector3::new(0.0, 0.5, 1.0))
                } else {
                    v
                },
                free_beta,
                offset.then_some(2.0),
            ),
            JointKind::Ball => ChainJoint::ball(Point3::new(60.0, 5.0, 0.0)),
            JointKind::Hinge | JointKind::ParallelHinge => {
                ChainJoint::hinge(Point3::new(60.0, 5.0, 0.0), u)
            }
        };
        let mcp_axes = mcp.axes;
        let pp = ChainSegment {
            parent: Some(0),
            joint: Some(mcp),
            markers: vec![Point3::new(10.0, 0.0, 8.0), Point3::new(25.0, 2.0, 9.0)],
        };
        // With a hinge MCP, a PIP parallel to it (the planar-digit prior).
        let pip_joint = if kind == JointKind::ParallelHinge {
            ChainJoint {
                axes: mcp_axes,
                ..ChainJoint::parallel_hinge(Point3::new(40.0, 0.0, 0.0))
            }
        } else {
            ChainJoint::hinge(
                Point3::new(40.0, 0.0, 0.0),
                Unit::new_normalize(Vector3::new(0.05, 1.0, 0.0)),
            )
        };
        let pip = ChainSegment {
            parent: Some(1),
            joint: Some(pip_joint),
            markers: vec![Point3::new(15.0, 0.0, 7.0)],
        };
        ChainModel {
            segments: vec![root, pp, pip],
        }
    }

    fn motion(model: &ChainModel, n: usize) -> Vec<ChainPose> {
        (0..n)
            .map(|f| {
                let t = f as f64 / n as f64 * std::f64::consts::TAU;
                let mut joints = vec![JointAngles::default(); 3];
                joints[1].angles = [0.8 * t.sin(), 0.3 * (2.0 * t + 0.4).sin()];
                joints[1].rotation = UnitQuaternion::from_euler_angles(
                    0.3 * (2.0 * t).sin(),
                    0.8 * t.sin(),
                    0.2 * (3.0 * t).cos(),
                );
                joints[2].angles = [0.9 * (1.5 * t + 1.0).sin() + 0.5, 0.0];
                let root = Isometry3::new(
                    Vector3::new(100.0 + 20.0 * t.cos(), 50.0, 30.0 * t.sin()),
                    Vector3::new(0.1 * t.sin(), 0.2, 0.15 * t.cos()),
                );
                let _ = model;
                ChainPose { root, joints }
            })
            .collect()
    }

    fn observe(
        model: &ChainModel,
        poses: &[ChainPose],
        noise: f64,
        seed: u64,
    ) -> Vec<Vec<Option<Point3<f64>>>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n: usize = model.segments.iter().map(|s| s.markers.len()).sum();
        let mut out = vec![Vec::new(); n];
        for p in poses {
            for (m, q) in chain_markers(model, p).into_iter().enumerate() {
                let e = Vector3::from_fn(|_, _| noise * (rng.random::<f64>() - 0.5));
                out[m].push(Some(q + e));
            }
        }
        out
    }

    fn perturbed(model: &ChainModel) -> ChainModel {
        let mut m = model.clone();
        for seg in &mut m.segments {
            if let Some(j) = seg.joint.as_mut() {
                j.center += Vector3::new(2.0, -1.5, 1.0);
                j.axes = UnitQuaternion::from_euler_angles(0.05, -0.04, 0.03) * j.axes;
            }
            for p in &mut seg.markers {
                p.coords += Vector3::new(0.7, -0.5, 0.4);
            }
        }
        m
    }

    fn lab_axes(model: &ChainModel, pose: &ChainPose, s: usize) -> (Vector3<f64>, Vector3<f64>) {
        let k = kinematics(model, pose);
        (k.center[s], k.u[s])
    }

    #[test]
    fn exact_data_gives_back_the_model_for_every_joint_kind() {
        for kind in [
            JointKind::TwoAxis {
                free_beta: false,
                offset: false,
            },
            JointKind::TwoAxis {
                free_beta: true,
                offset: false,
            },
            JointKind::TwoAxis {
                free_beta: false,
                offset: true,
            },
            JointKind::Ball,
            JointKind::ParallelHinge,
        ] {
            let truth = finger(kind);
            let poses = motion(&truth, 200);
            let obs = observe(&truth, &poses, 0.0, 1);
            let start = perturbed(&truth);
            let fit = fit_chain(
                &start,
                &obs,
                &poses,
                &ChainOptions {
                    huber_mm: None,
                    step_tolerance: 1e-10,
                    ..Default::default()
                },
            )
            .unwrap();
            assert!(
                fit.rms_mm < 1e-6,
                "{kind:?}: rms {} after {:?}",
                fit.rms_mm,
                fit.stop
            );
            let (c_fit, u_fit) = lab_axes(&fit.model, &fit.poses[0], 1);
            let (c_true, u_true) = lab_axes(&truth, &poses[0], 1);
            // A hinge MCP's centre may slide along its axis (a gauge freedom).
            let mut d = c_fit - c_true;
            if kind == JointKind::ParallelHinge {
                d -= u_true * u_true.dot(&d);
            }
            assert!(
                d.norm() < 1e-5,
                "{kind:?}: centre {}",
                (c_fit - c_true).norm()
            );
            if kind != JointKind::Ball {
                assert!(u_fit.cross(&u_true).norm() < 1e-6, "{kind:?}");
            }
            if let JointKind::TwoAxis {
                free_beta: true, ..
            } = kind
            {
                let b = truth.segments[1].joint.as_ref().unwrap().beta;
                let bf = fit.model.segments[1].joint.as_ref().unwrap().beta;
                assert!((b - bf).abs() < 1e-6, "beta {b} vs {bf}");
            }
            // The PIP hinge: its axis in the lab, and its centre at the foot
            // of the perpendicular from the proximal phalanx's origin.
            let (c2, u2) = lab_axes(&fit.model, &fit.poses[0], 2);
            let (t2, tu2) = lab_axes(&truth, &poses[0], 2);
            assert!(u2.cross(&tu2).norm() < 1e-6);
            let foot =
                |c: Vector3<f64>, u: Vector3<f64>, from: Vector3<f64>| c + u * (from - c).dot(&u);
            // (For offset axes the parent's origin is on its second axis, not at its centre.)
            // (The fitted origin: a hinge MCP's own slide moves it along the axis.)
            let want = foot(t2, tu2, kinematics(&fit.model, &fit.poses[0]).origin[1]);
            assert!(
                (c2 - want).norm() < 1e-5,
                "{kind:?}: pip centre {}",
                (c2 - want).norm()
            );
        }
    }

    #[test]
    fn noise_is_averaged_and_a_ghost_sample_does_not_pull_the_model() {
        let truth = finger(JointKind::TwoAxis {
            free_beta: false,
            offset: false,
        });
        let poses = motion(&truth, 400);
        let mut obs = observe(&truth, &poses, 1.0, 7);
        let clean = fit_chain(&perturbed(&truth), &obs, &poses, &ChainOptions::default()).unwrap();
        let (c_true, _) = lab_axes(&truth, &poses[0], 1);
        let (c_clean, _) = lab_axes(&clean.model, &clean.poses[0], 1);
        let err_clean = (c_clean - c_true).norm();
        assert!(err_clean < 0.5, "centre {err_clean} mm at 1 mm noise");
        // A ghost 100 mm away on the pip marker for one frame, and a gap.
        obs[5][100] = obs[5][100].map(|p| p + Vector3::new(100.0, 0.0, 0.0));
        obs[3][50] = None;
        let robust = fit_chain(&perturbed(&truth), &obs, &poses, &ChainOptions::default()).unwrap();
        let (c_rob, _) = lab_axes(&robust.model, &robust.poses[0], 1);
        assert!(
            (c_rob - c_clean).norm() < 0.1,
            "moved {}",
            (c_rob - c_clean).norm()
        );
        assert!(robust.outliers >= 1);
        let plain = fit_chain(
            &perturbed(&truth),
            &obs,
            &poses,
            &ChainOptions {
                huber_mm: None,
                ..Default::default()
            },
        )
        .unwrap();
        let (c_plain, _) = lab_axes(&plain.model, &plain.poses[0], 1);
        assert!((c_plain - c_clean).norm() > (c_rob - c_clean).norm());
    }

    #[test]
    fn a_length_prior_holds_a_still_joint_and_yields_to_a_moving_one() {
        let truth = finger(JointKind::TwoAxis {
            free_beta: false,
            offset: false,
        });
        // The proximal phalanx's length (MCP to PIP centre, in the lab at
        // frame 0: it carries no gauge) and the PIP's error across its axis.
        let pp_length = |m: &ChainModel, p: &ChainPose| {
            let k = kinematics(m, p);
            let (c, u) = (k.center[2], k.u[2]);
            // The foot of the perpendicular from the MCP's centre.
            let d = k.center[1] - c;
            (c + u * u.dot(&d) - k.center[1]).norm()
        };
        let true_length = truth.segments[2]
            .joint
            .as_ref()
            .unwrap()
            .center
            .coords
            .norm();
        // σ_prior 2 mm against the 0.29 mm marker noise, weighted as one
        // sample, or as every frame (300) holding that length.
        let prior = |length: f64, frames: f64| ChainPrior::Length {
            segment: 2,
            length,
            weight: frames * (0.29f64 / 2.0).powi(2),
        };
        // The PIP held still: its marker moves with the proximal phalanx, so
        // no motion says where its centre is.
        let mut still = motion(&truth, 300);
        for p in &mut still {
            p.joints[2].angles[0] = 0.5;
        }
        let obs = observe(&truth, &still, 1.0, 3);
        let opts = ChainOptions::default();
        let want = true_length + 5.0;
        let held = fit_chain_with_priors(
            &perturbed(&truth),
            &obs,
            &still,
            &opts,
            &[prior(want, 300.0)],
        )
        .unwrap();
        let got = pp_length(&held.model, &held.poses[0]);
        assert!(
            (got - want).abs() < 0.2,
            "a still PIP at {got} mm, the prior {want}"
        );
        // Its axis, which a still hinge leaves free, follows an axis prior:
        // here, parallel to the MCP's axis fixed in the proximal phalanx.
        let parallel = ChainPrior::AxisToParent {
            segment: 2,
            parallel: true,
            length: 20.0,
            weight: 300.0 * (0.29f64 / 2.0).powi(2),
        };
        let turned = fit_chain_with_priors(
            &perturbed(&truth),
            &obs,
            &still,
            &opts,
            &[prior(want, 300.0), parallel],
        )
        .unwrap();
        let pip_u = turned.model.segments[2]
            .joint
            .as_ref()
            .unwrap()
            .first_axis();
        let mcp_v = turned.model.segments[1]
            .joint
            .as_ref()
            .unwrap()
            .second_axis();
        let apart = pip_u.angle(&mcp_v).to_degrees();
        assert!(
            apart.min(180.0 - apart) < 2.0,
            "PIP axis {apart} deg from the MCP's"
        );
        // Moving, a prior 5 mm off weighted as one sample barely pulls it
        // from where the motion puts it.
        let moving = motion(&truth, 300);
        let obs = observe(&truth, &moving, 1.0, 4);
        let free = fit_chain(&perturbed(&truth), &obs, &moving, &opts).unwrap();
        let with = fit_chain_with_priors(
            &perturbed(&truth),
            &obs,
            &moving,
            &opts,
            &[prior(want, 1.0)],
        )
        .unwrap();
        let free_len = pp_length(&free.model, &free.poses[0]);
        let with_len = pp_length(&with.model, &with.poses[0]);
        assert!(
            (free_len - true_length).abs() < 0.5,
            "free {free_len} vs {true_length}"
        );
        assert!(
            (with_len - free_len).abs() < 0.3,
            "pulled from {free_len} to {with_len} mm"
        );
        // A marker's radius prior works the same way: none of them pulls a
        // determined marker.
        let radius = ChainPrior::MarkerRadius {
            marker: 5,
            length: truth.segments[2].markers[0].coords.norm() + 5.0,
            weight: (0.29f64 / 2.0).powi(2),
        };
        let with_r =
            fit_chain_with_priors(&perturbed(&truth), &obs, &moving, &opts, &[radius]).unwrap();
        let r_len = pp_length(&with_r.model, &with_r.poses[0]);
        assert!(
            (r_len - free_len).abs() < 0.3,
            "radius prior: {r_len} vs {free_len}"
        );
        // And a centre-to-marker prior on the MCP, 5 mm off: the MCP stays.
        let mcp = |m: &ChainModel, p: &ChainPose| lab_axes(m, p, 1).0;
        let to_marker = ChainPrior::CentreToMarker {
            segment: 1,
            marker: 0,
            length: (truth.segments[1].joint.as_ref().unwrap().center
                - truth.segments[0].markers[0])
                .norm()
                + 5.0,
            weight: (0.29f64 / 2.0).powi(2),
        };
        let with_m =
            fit_chain_with_priors(&perturbed(&truth), &obs, &moving, &opts, &[to_marker]).unwrap();
        let moved =
            (mcp(&with_m.model, &with_m.poses[0]) - mcp(&free.model, &free.poses[0])).norm();
        assert!(moved < 0.3, "the MCP moved {moved} mm");
        // A prior on the root, on a marker the chain lacks or not on the
        // joint's parent, or not finite, is refused.
        let not_parent = ChainPrior::CentreToMarker {
            segment: 2,
            marker: 0,
            length: 1.0,
            weight: 1.0,
        };
        let root = ChainPrior::Length {
            segment: 0,
            length: 1.0,
            weight: 1.0,
        };
        let nowhere = ChainPrior::MarkerRadius {
            marker: 99,
            length: 1.0,
            weight: 1.0,
        };
        let nan = ChainPrior::Length {
            segment: 2,
            length: f64::NAN,
            weight: 1.0,
        };
        for bad in [root, nowhere, nan, not_parent] {
            assert!(fit_chain_with_priors(&truth, &obs, &moving, &opts, &[bad]).is_err());
        }
    }

    #[test]
    fn inverse_kinematics_recovers_a_frame_from_the_previous_one() {
        let truth = finger(JointKind::TwoAxis {
            free_beta: false,
            offset: false,
        });
        let poses = motion(&truth, 100);
        let obs = observe(&truth, &poses, 0.0, 1);
        let frame: Vec<Option<Point3<f64>>> = obs.iter().map(|m| m[11]).collect();
        let (pose, rms) =
            fit_chain_pose(&truth, &frame, &poses[10], &ChainOptions::default()).unwrap();
        assert!(rms < 1e-6, "rms {rms}");
        for s in 1..3 {
            for a in 0..2 {
                assert!((pose.joints[s].angles[a] - poses[11].joints[s].angles[a]).abs() < 1e-6);
            }
        }
    }

    #[test]
    fn bad_shapes_are_refused() {
        let truth = finger(JointKind::Ball);
        let poses = motion(&truth, 20);
        let mut obs = observe(&truth, &poses, 0.0, 1);
        obs.pop();
        let e = fit_chain(&truth, &obs, &poses, &ChainOptions::default()).unwrap_err();
        assert_eq!(e.kind(), FitErrorKind::Shape);
        let mut obs = observe(&truth, &poses, 0.0, 1);
        obs[2][3] = Some(Point3::new(f64::NAN, 0.0, 0.0));
        let e = fit_chain(&truth, &obs, &poses, &ChainOptions::default()).unwrap_err();
        assert_eq!(e.kind(), FitErrorKind::NonFinite);
        assert!(e.message().contains("frame 3"));
    }
}
