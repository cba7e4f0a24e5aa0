//! Hierarchical calibration of the whole hand (Cerveri et al. 2005, "Kinematic
//! Chain Computation", Figs. 5 and 6).
//!
//! 1. Every segment with three or more markers gets a technical frame (TCS),
//!    tracked through the trial by [`handkin_fit::track_segment`]; the
//!    forearm's origin is the midpoint of its first two markers (the radius
//!    and ulna styloids).
//! 2. Each joint's distal markers are expressed in its proximal segment's TCS,
//!    where their motion is a pure rotation, and fitted there:
//!    - centres: the wrist (dorsum markers in the forearm TCS), each finger's
//!      MCP (proximal-phalanx markers in the dorsum TCS) and the thumb's TM
//!      (metacarpal markers in the dorsum TCS: the TM joint lies between the
//!      trapezium, part of our carpus/dorsum segment, and the first
//!      metacarpal; the paper's "proximal phalanx … hand TCS" would fit the
//!      thumb's MCP and TM motions together, and across the wrist);
//!    - axes: each finger's PIP (middle-phalanx markers in the proximal
//!      phalanx TCS) and DIP (the distal marker in the middle phalanx TCS),
//!      the thumb's MCP (proximal-phalanx markers in the metacarpal TCS) and
//!      IP (the distal marker in the proximal phalanx TCS), and the wrist's
//!      flexion axis (dorsum markers in the forearm TCS, over the frames of
//!      flexion without deviation, which the tool finds by itself: see
//!      [`flexion_frames`]).
//! 3. The chain is built in the lab at the reference frame (frame 0), from
//!    each segment's calibrated template fitted to that frame:
//!    - a DIP axis more than [`AXES_AGREE_DEG`] from its PIP axis (its single
//!      marker's arc failed to fix its plane) is refitted parallel to the PIP
//!      axis, the planar finger the paper's Fig. 6 assumes, with a warning; the
//!      thumb's IP likewise against the thumb MCP's rotation axis (the
//!      principal direction of the proximal phalanx's rotations relative to the
//!      metacarpal, from six markers);
//!    - a finger's MCP flexion axis is the mean of its PIP and DIP axes; its
//!      PIP centre is the foot of the perpendicular from the MCP centre to the
//!      PIP axis, and its DIP centre the foot of the perpendicular from the
//!      PIP centre to the DIP axis (Fig. 6);
//!    - the thumb's TM and MCP flexion axes take the IP axis's direction (the
//!      MCP's own range is small); the MCP axis's point comes from a fit of its
//!      markers with that direction held;
//!      the MCP and IP centres are feet of perpendiculars as for a finger;
//!    - abduction axes (2-DoF joints) are the cross product of the segment to
//!      the next centre with the flexion axis: for the wrist, the segment to
//!      the index MCP centre, as the paper says.
//!
//! When the chosen method refuses one joint's data (a single distal marker
//! on a short, noisy arc can defeat the closed form, and ESM keeps the closed
//! form's direction for a single marker), that joint falls back to the
//! geometric fit, with a warning that says so; the joint's quality records
//! the method actually used.
//!
//! Flexion axes are oriented so that positive rotation flexes: a point
//! distal of the joint moves away from the dorsal side, where the markers are.
//! The rule reads the data, so it holds for both hands. Abduction axes are
//! then d × f (d towards the next centre, f the flexion axis) on a right hand
//! and f × d on a left one, so that on both hands positive rotation about
//! them moves the distal segment radially (towards the thumb side): radial
//! deviation at the wrist. A left hand is a mirror image, and the cross
//! product of two mirrored vectors is mirrored with the opposite sign.

use std::collections::BTreeMap;
use std::fmt;
use std::str::FromStr;

use handkin_fit::{
    AxisFit, AxisMethod, AxisOptions, CenterFit, CenterMethod, CenterOptions, DEFAULT_SEED,
    EsOptions, SegmentFrames, Trajectories, TwoAxisFit, TwoAxisOptions, express_in_segment,
    fit_axis, fit_center, fit_rigid, fit_shared_point, fit_two_axis, track_segment,
};
use handkin_io::MarkerData;
use nalgebra::{Isometry3, Point3, Unit, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde_json::{Value, json};

use crate::error::{Error, ErrorKind};
use crate::gate::{AxisLayout, CenterLayout, RomCheck, Targets, check_axis, check_center};
use crate::model::{
    AxesJson, Finger, FrameJson, JointId, JointJson, ModelJson, SegmentId, SegmentJson,
};
use crate::protocol::{Protocol, min_markers};
use crate::trial;
use crate::uncertainty::{
    BootstrapInfo, JointConfidence, LEVEL, MIN_REPLICATES, block_indices, block_length, cone,
    decorrelation_lag, ellipsoid, normal3, per_frame_rms,
};

/// The estimator used for every joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum CalMethod {
    /// The paper's evolution strategy.
    #[default]
    Esm,
    /// Gamage and Lasenby's closed forms.
    Cfs,
    /// Levenberg–Marquardt on the geometric costs.
    Geometric,
}

impl CalMethod {
    /// Every method.
    pub const ALL: [CalMethod; 3] = [Self::Esm, Self::Cfs, Self::Geometric];

    /// The lowercase name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Esm => "esm",
            Self::Cfs => "cfs",
            Self::Geometric => "geometric",
        }
    }

    /// The centre estimator this method uses.
    pub fn center(self) -> CenterMethod {
        match self {
            Self::Esm => CenterMethod::Esm,
            Self::Cfs => CenterMethod::Cfs,
            Self::Geometric => CenterMethod::Geometric,
        }
    }

    /// The axis estimator this method uses.
    pub fn axis(self) -> AxisMethod {
        match self {
            Self::Esm => AxisMethod::Esm,
            Self::Cfs => AxisMethod::Cfs,
            Self::Geometric => AxisMethod::Geometric,
        }
    }
}

impl fmt::Display for CalMethod {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for CalMethod {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|m| m.name().eq_ignore_ascii_case(s))
            .ok_or_else(|| format!("unknown method {s:?} (expected esm, cfs or geometric)"))
    }
}

/// Settings of a calibration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrationOptions {
    /// The estimator for every joint.
    pub method: CalMethod,
    /// Base seed of the evolution strategies (joint k uses `seed + k`) and of the bootstrap.
    pub seed: u64,
    /// Replicates of the block bootstrap that gives the confidence regions
    /// ([`crate::uncertainty`]); 0 (the library's default) for none. The
    /// command line's default is [`crate::uncertainty::DEFAULT_REPLICATES`].
    pub bootstrap: usize,
    /// The targets of the range-of-motion gate ([`crate::gate`]).
    pub targets: Targets,
    /// Fit the angle between the thumb TM's two axes instead of holding it at 90°
    /// (the TM's axes are not orthogonal: Hollister et al. 1992).
    pub free_tm_angle: bool,
    /// Where the wrist's abduction axis comes from.
    pub wrist_abduction: WristAbduction,
    /// Where the PIP and thumb MCP axes' directions come from.
    pub hinge_axes: HingeAxes,
    /// Where the 2-DoF joints' centres come from.
    pub ball_centers: BallCenters,
}

impl Default for CalibrationOptions {
    fn default() -> Self {
        Self {
            method: CalMethod::Esm,
            seed: DEFAULT_SEED,
            bootstrap: 0,
            targets: Targets::default(),
            free_tm_angle: false,
            wrist_abduction: WristAbduction::Fitted,
            hinge_axes: HingeAxes::Rotations,
            ball_centers: BallCenters::Poses,
        }
    }
}

/// Flexion axes of one digit that differ by more than this (degrees) are reported as disagreeing.
pub const AXES_AGREE_DEG: f64 = 15.0;

/// Below this range (degrees) about one of a 2-DoF joint's axes, the other axis is poorly determined.
pub const MIN_TWO_AXIS_RANGE_DEG: f64 = 10.0;

/// Where the direction of a hinge between two tracked segments (a finger's
/// PIP, the thumb's MCP) comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum HingeAxes {
    /// The principal direction of the two segments' relative rotations, with
    /// the expected noise scatter taken out; the point from the child's
    /// markers with that direction held (the default: on the coupled virtual
    /// hand it halves the PIP axis error and keeps the thumb MCP's, whose arc
    /// is short, under 1 deg; DESIGN.md).
    #[default]
    Rotations,
    /// The chosen method's free fit of the child's markers (the paper's).
    Markers,
}

impl HingeAxes {
    /// Every choice.
    pub const ALL: [HingeAxes; 2] = [Self::Rotations, Self::Markers];

    /// The lowercase name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Rotations => "rotations",
            Self::Markers => "markers",
        }
    }
}

impl FromStr for HingeAxes {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|m| m.name().eq_ignore_ascii_case(s))
            .ok_or_else(|| format!("unknown hinge axes {s:?} (expected rotations or markers)"))
    }
}

/// Where the centre of a 2-DoF joint (wrist, TM, MCP) comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum BallCenters {
    /// The point fixed in both segments' tracked frames, by linear least
    /// squares over all frames (SCoRE, Ehrig et al. 2006). The default: on the
    /// coupled virtual hand it is as good or better than the sphere fit for
    /// every 2-DoF joint, and less moved by the dorsum artefact (DESIGN.md).
    #[default]
    Poses,
    /// The chosen method's sphere fit of the child's markers in the parent's frame (the paper's).
    Markers,
}

impl BallCenters {
    /// Every choice.
    pub const ALL: [BallCenters; 2] = [Self::Poses, Self::Markers];

    /// The lowercase name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Poses => "poses",
            Self::Markers => "markers",
        }
    }
}

impl FromStr for BallCenters {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|m| m.name().eq_ignore_ascii_case(s))
            .ok_or_else(|| format!("unknown ball centres {s:?} (expected poses or markers)"))
    }
}

/// Where the wrist's abduction axis comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum WristAbduction {
    /// The two-axis fit's second axis (the default: it is the axis the wrist turns about).
    #[default]
    Fitted,
    /// The paper's construction: across the line from the wrist centre to the
    /// index MCP centre, perpendicular to the fitted flexion axis.
    Paper,
}

impl WristAbduction {
    /// Every choice.
    pub const ALL: [WristAbduction; 2] = [Self::Fitted, Self::Paper];

    /// The lowercase name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Fitted => "fitted",
            Self::Paper => "paper",
        }
    }
}

impl FromStr for WristAbduction {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|m| m.name().eq_ignore_ascii_case(s))
            .ok_or_else(|| format!("unknown wrist abduction {s:?} (expected fitted or paper)"))
    }
}

/// What one single-joint fit gives (a centre mapped to the lab at frame 0),
/// with its residual series and gate check (not computed in bootstrap replicates).
enum Out {
    Center(Point3<f64>, CenterFit, Option<Extras>),
    Axis(AxisFit, Option<Extras>),
    TwoAxis(TwoAxisFit),
}

impl Out {
    /// The centre, with the extras moved into `sink`.
    fn center(self, sink: &mut Vec<Extras>) -> (Point3<f64>, CenterFit) {
        match self {
            Out::Center(c, f, e) => {
                sink.extend(e);
                (c, f)
            }
            // The jobs are built in a fixed order; a centre job gives a centre.
            _ => unreachable!("a centre job gave another fit"),
        }
    }

    /// The two-axis fit.
    fn two_axis(self) -> TwoAxisFit {
        match self {
            Out::TwoAxis(f) => f,
            _ => unreachable!("a two-axis job gave another fit"),
        }
    }

    /// The axis, with the extras moved into `sink`.
    fn axis(self, sink: &mut Vec<Extras>) -> AxisFit {
        match self {
            Out::Axis(f, e) => {
                sink.extend(e);
                f
            }
            _ => unreachable!("an axis job gave another fit"),
        }
    }
}

/// What the report and the gate need of one fit.
struct Extras {
    residual: ResidualSeries,
    check: RomCheck,
}

/// The residual of one joint's fit in every frame of the trial, for plots.
#[derive(Debug, Clone, PartialEq)]
pub struct ResidualSeries {
    /// The joint.
    pub joint: JointId,
    /// Which fit: `center`, `axis` or `flexion axis`.
    pub fit: String,
    /// The markers fitted (in the parent's frame).
    pub markers: Vec<String>,
    /// RMS over the markers present of the distance from the fitted sphere
    /// (centre) or circle (axis) at each frame, mm; `None` where no marker
    /// was present or the frame was not used.
    pub values_mm: Vec<Option<f64>>,
}

/// A calibration with all it found: the model file, and the per-frame
/// residuals of every fit, which are too long for the model file.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    /// The model, with its confidence regions and gate checks.
    pub model: ModelJson,
    /// One series per fit, in the order of [`JointId::all`] (the wrist has two).
    pub residuals: Vec<ResidualSeries>,
    /// The trial's frame rate, Hz: frame index `i` is at `i / rate_hz` s.
    pub rate_hz: f64,
    /// The file's number of frame index 0.
    pub first_frame: i64,
}

/// A joint's name as a person writes it: `index PIP`, `thumb TM`, `wrist`.
pub fn joint_name(j: JointId) -> String {
    match j.id().split_once('_') {
        Some((digit, joint)) => format!("{digit} {}", joint.to_uppercase()),
        None => j.id(),
    }
}

/// One single-joint fit to run.
enum Job<'a> {
    Center(JointId),
    Axis(JointId, Trajectories, &'a str),
    TwoAxis(JointId),
}

/// What [`Calib::one_marker_hinge`] gives: the axis in the parent's frame.
struct OneMarker {
    point: Point3<f64>,
    direction: Unit<Vector3<f64>>,
    fit: AxisFit,
    quality: Value,
    warnings: Vec<String>,
    extras: Option<Extras>,
}

struct Calib<'a> {
    data: &'a MarkerData,
    protocol: &'a Protocol,
    opts: &'a CalibrationOptions,
    frames: BTreeMap<SegmentId, SegmentFrames>,
    /// Each tracked segment's reference pose (frame 0), fitted over the
    /// reference window ([`reference_window`]).
    pose0: BTreeMap<SegmentId, Isometry3<f64>>,
    /// Each tracked segment's reference window, frames.
    windows: BTreeMap<SegmentId, usize>,
    warnings: Vec<String>,
    /// A bootstrap replicate: no residual series or gate checks.
    replicate: bool,
    /// Where each axis fit of the main calibration ended, in its parent's
    /// frame: the starts of the replicates' refits.
    starts: Option<&'a Starts>,
    /// The axis fits of this run, recorded for [`Calib::starts`].
    record: std::sync::Mutex<Starts>,
}

/// Axis fits by joint and fit, in the parent's frame.
type Starts = BTreeMap<(JointId, String), (Point3<f64>, Unit<Vector3<f64>>)>;

fn xyz(p: &Point3<f64>) -> [f64; 3] {
    [p.x, p.y, p.z]
}

fn vec3(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

fn center_quality(f: &CenterFit, what: &str) -> Value {
    json!({
        "fit": what,
        "kind": "center",
        "method": f.method.name(),
        "rom_deg": f.rom_deg,
        "rms_mm": f.rms_mm,
        "conditioning": f.conditioning,
        "frames_used": f.frames_used,
        "frames_skipped": f.frames_skipped,
        "warnings": f.warnings,
    })
}

fn axis_quality(f: &AxisFit, what: &str) -> Value {
    json!({
        "fit": what,
        "kind": "axis",
        "method": f.method.name(),
        "rom_deg": f.rom_deg,
        "rms_mm": f.rms_mm,
        "conditioning": f.conditioning,
        "planarity": f.planarity,
        "frames_used": f.frames_used,
        "frames_skipped": f.frames_skipped,
        "warnings": f.warnings,
    })
}

impl Calib<'_> {
    fn source(&self) -> &str {
        &self.data.source
    }

    fn select(&self, seg: SegmentId) -> Result<Trajectories, Error> {
        trial::select(self.data, &self.protocol.labels(seg))
    }

    fn pose0(&self, seg: SegmentId) -> Isometry3<f64> {
        // Every tracked segment was checked to be defined at frame 0.
        match self.pose0.get(&seg) {
            Some(p) => *p,
            None => self
                .frames
                .get(&seg)
                .and_then(|sf| sf.lab_from_segment[0])
                .unwrap_or_else(Isometry3::identity),
        }
    }

    /// What a 2-DoF joint's centre quality says it is.
    fn center_source(&self) -> &'static str {
        match self.opts.ball_centers {
            BallCenters::Poses => {
                "center: the point fixed in both segments' frames (SCoRE); the sphere fit's diagnostics"
            }
            BallCenters::Markers => "center",
        }
    }

    /// The angle between the two axes of a 2-DoF joint, `None` to fit it.
    fn beta(&self, joint: JointId) -> Option<f64> {
        (!(joint == JointId::ThumbTm && self.opts.free_tm_angle))
            .then_some(std::f64::consts::FRAC_PI_2)
    }

    /// `p`, a point that `joint` leaves in place (its centre, or a point of its
    /// hinge axis), from the parent's frame into the child's: the mean over
    /// every frame where both are defined of `child_from_parent(t) · p`.
    fn carry_point(&self, joint: JointId, p: &Point3<f64>) -> Point3<f64> {
        let (pf, cf) = (&self.frames[&joint.parent()], &self.frames[&joint.child()]);
        let (mut sum, mut n) = (Vector3::zeros(), 0usize);
        for (a, b) in pf.lab_from_segment.iter().zip(&cf.lab_from_segment) {
            if let (Some(a), Some(b)) = (a, b) {
                sum += b.inverse_transform_point(&(a * p)).coords;
                n += 1;
            }
        }
        if n == 0 {
            let rel = self.pose0(joint.child()).inverse() * self.pose0(joint.parent());
            return rel * p;
        }
        Point3::from(sum / n as f64)
    }

    /// `d`, the direction of `joint`'s hinge axis, from the parent's frame into
    /// the child's: the mean over every frame of `child_from_parent(t) · d`.
    fn carry_direction(&self, joint: JointId, d: &Unit<Vector3<f64>>) -> Unit<Vector3<f64>> {
        let (pf, cf) = (&self.frames[&joint.parent()], &self.frames[&joint.child()]);
        let mut sum = Vector3::zeros();
        for (a, b) in pf.lab_from_segment.iter().zip(&cf.lab_from_segment) {
            if let (Some(a), Some(b)) = (a, b) {
                sum += b.rotation.inverse() * (a.rotation * d.into_inner());
            }
        }
        if sum.norm() < 1e-12 {
            let rel =
                self.pose0(joint.child()).rotation.inverse() * self.pose0(joint.parent()).rotation;
            return Unit::new_normalize(rel * d.into_inner());
        }
        Unit::new_normalize(sum)
    }

    /// A hinge between two tracked segments: its direction from their relative
    /// rotations, its point from the child's markers with that direction held.
    fn rotation_hinge(&self, joint: JointId) -> Result<AxisFit, Error> {
        let (parent, child) = (joint.parent(), joint.child());
        let rel = relative_rotations(&self.frames[&parent], &self.frames[&child]);
        let d = handkin_fit::two_axis::fit_hinge_direction(
            &rel,
            &TwoAxisOptions {
                beta: None,
                parent_noise: self.rotation_noise(parent),
                child_noise: self.rotation_noise(child),
            },
        )
        .map_err(|e| Error::fit(self.source(), e))?;
        let t = self.local(child, parent)?;
        let (out, _) = self.refit_parallel(joint, &t, &d, "axis, direction from the rotations")?;
        let mut fit = out.axis(&mut Vec::new());
        fit.direction = d;
        Ok(fit)
    }

    /// The rotation noise of a segment's tracked frame, in its frame (rad²),
    /// from its template and the σ of its markers about it.
    fn rotation_noise(&self, seg: SegmentId) -> Option<nalgebra::Matrix3<f64>> {
        let sf = self.frames.get(&seg)?;
        let sd = segment_noise_sd(sf);
        if !sd.is_finite() {
            return None;
        }
        handkin_fit::two_axis::rotation_noise(&sf.reference, sd)
    }

    /// The two axes of a 2-DoF joint ([`fit_two_axis`]) from its segments' relative rotations.
    fn two_axis(&self, joint: JointId) -> Result<(Out, Vec<String>), Error> {
        let (parent, child) = (joint.parent(), joint.child());
        let rel = relative_rotations(&self.frames[&parent], &self.frames[&child]);
        let fit = fit_two_axis(
            &rel,
            &TwoAxisOptions {
                beta: self.beta(joint),
                parent_noise: self.rotation_noise(parent),
                child_noise: self.rotation_noise(child),
            },
        )
        .map_err(|e| {
            Error::fit(
                format!(
                    "{}: {joint} axes ({child} relative to {parent})",
                    self.source()
                ),
                e,
            )
        })?;
        let mut warnings = Vec::new();
        let ranges = [
            ("parent", fit.parent_range_deg),
            ("child", fit.child_range_deg),
        ];
        for (which, range) in ranges {
            if range < MIN_TWO_AXIS_RANGE_DEG {
                warnings.push(format!(
                    "{joint} axes: the rotation about the axis fixed in the {which} spans only {range:.1} deg (below \
                     {MIN_TWO_AXIS_RANGE_DEG} deg), so the other axis is poorly determined; move that degree of \
                     freedom further"
                ));
            }
        }
        Ok((Out::TwoAxis(fit), warnings))
    }

    /// A one-marker hinge (DIP, thumb IP): its axis parallel to the proximal
    /// hinge's, `prior` (in this joint's parent frame, carried by all frames),
    /// with only its point fitted; fitted freely only where the marker's arc
    /// fixes its plane ([`FREE_ARC_MIN`]) and agrees with the prior within
    /// [`AXES_AGREE_DEG`].
    fn one_marker_hinge(
        &self,
        joint: JointId,
        prior: &Unit<Vector3<f64>>,
        proximal: &str,
    ) -> Result<OneMarker, Error> {
        let t = self.local(joint.child(), joint.parent())?;
        let conditioning = arc_conditioning(&t);
        let mut warnings = Vec::new();
        if conditioning >= FREE_ARC_MIN {
            let (out, w) = self.axis(joint, &t, "axis")?;
            let mut sink = Vec::new();
            let fit = out.axis(&mut sink);
            let apart = fit.direction.dot(prior).abs().min(1.0).acos().to_degrees();
            if apart <= AXES_AGREE_DEG {
                return Ok(OneMarker {
                    point: fit.point,
                    direction: fit.direction,
                    fit,
                    quality: json!({
                        "axis": "fitted freely: the marker's arc fixes its plane",
                        "arc_conditioning": conditioning,
                        "free_fit_min_conditioning": FREE_ARC_MIN,
                        "apart_from_prior_deg": apart,
                    }),
                    warnings: w,
                    extras: sink.pop(),
                });
            }
            warnings.push(format!(
                "{joint} axis: its free fit lies {apart:.1} deg from the {proximal} axis (above {AXES_AGREE_DEG} deg), \
                 so it was held parallel to the {proximal} axis (the planar digit)"
            ));
        }
        let what = format!("axis, parallel to the {proximal} axis");
        let (out, w) = self.refit_parallel(joint, &t, prior, &what)?;
        warnings.extend(w);
        let mut sink = Vec::new();
        let fit = out.axis(&mut sink);
        Ok(OneMarker {
            point: fit.point,
            direction: *prior,
            fit,
            quality: json!({
                "axis": format!("parallel to the {proximal} axis (the planar digit); only its point fitted"),
                "arc_conditioning": conditioning,
                "free_fit_min_conditioning": FREE_ARC_MIN,
            }),
            warnings,
            extras: sink.pop(),
        })
    }

    fn track(&mut self) -> Result<(), Error> {
        for seg in SegmentId::all() {
            if min_markers(seg) < 3 {
                continue;
            }
            let labels = self.protocol.labels(seg);
            let t = self.select(seg)?;
            let mut sf = track_segment(&t).map_err(|e| {
                Error::fit(
                    format!("{}: segment {seg} ({})", self.source(), labels.join(",")),
                    e,
                )
            })?;
            if seg == SegmentId::Forearm {
                let mid = Point3::from((sf.reference[0].coords + sf.reference[1].coords) / 2.0);
                sf = sf.with_origin(&mid);
            }
            if sf.lab_from_segment[0].is_none() {
                return Err(Error::new(
                    ErrorKind::Fit,
                    format!(
                        "{}: segment {seg} is not defined at frame 0, the reference pose: fewer than three of {} are present there",
                        self.source(),
                        labels.join(",")
                    ),
                ));
            }
            let undefined = sf.undefined_frames();
            if undefined > 0 {
                self.warnings.push(format!(
                    "segment {seg}: undefined in {undefined} of {} frames (fewer than three markers); those frames are skipped",
                    sf.lab_from_segment.len()
                ));
            }
            let window = reference_window(t.samples(), segment_noise_sd(&sf), self.data.rate_hz);
            let at_start: Vec<Option<Point3<f64>>> = t
                .samples()
                .iter()
                .map(|m| smoothed_at_start(m, window))
                .collect();
            if let Some(p) = fit_rigid(&sf.reference, &at_start) {
                self.pose0.insert(seg, p);
            }
            self.windows.insert(seg, window);
            self.frames.insert(seg, sf);
        }
        Ok(())
    }

    fn es(&self, joint: JointId) -> EsOptions {
        let k = JointId::all().iter().position(|j| *j == joint).unwrap_or(0) as u64;
        EsOptions {
            seed: self.opts.seed.wrapping_add(k),
            ..EsOptions::default()
        }
    }

    fn local(&self, child: SegmentId, parent: SegmentId) -> Result<Trajectories, Error> {
        let t = self.select(child)?;
        express_in_segment(&t, &self.frames[&parent]).map_err(|e| Error::fit(self.source(), e))
    }

    fn center(&self, joint: JointId) -> Result<(Out, Vec<String>), Error> {
        let mut warnings = Vec::new();
        let (parent, child) = (joint.parent(), joint.child());
        let t = self.local(child, parent)?;
        let poses = self.opts.ball_centers == BallCenters::Poses;
        let opts = CenterOptions {
            // With the centre from the poses, the sphere fit gives only its
            // diagnostics: the fast deterministic one does.
            method: if poses {
                CenterMethod::Geometric
            } else {
                self.opts.method.center()
            },
            es: self.es(joint),
        };
        let context = || {
            format!(
                "{}: {joint} centre ({} in the frame of {parent})",
                self.source(),
                t.labels().join(",")
            )
        };
        let fit = match fit_center(&t, &opts) {
            Ok(f) => f,
            Err(e) if opts.method != CenterMethod::Geometric => {
                let geo = CenterOptions {
                    method: CenterMethod::Geometric,
                    ..opts
                };
                let f = fit_center(&t, &geo).map_err(|e| Error::fit(context(), e))?;
                warnings.push(format!(
                    "{joint} centre: {} refused the data ({}); the geometric fit was used instead",
                    opts.method,
                    e.message()
                ));
                f
            }
            Err(e) => return Err(Error::fit(context(), e)),
        };
        for w in &fit.warnings {
            warnings.push(format!("{joint} centre: {w}"));
        }
        let mut fit = fit;
        if poses {
            let (c, _) = fit_shared_point(&self.frames[&parent], &self.frames[&child])
                .map_err(|e| Error::fit(context(), e))?;
            fit.center = c;
        }
        let extras = (!self.replicate).then(|| self.center_extras(joint, &t, &fit));
        Ok((
            Out::Center(self.pose0(parent) * fit.center, fit, extras),
            warnings,
        ))
    }

    fn axis(
        &self,
        joint: JointId,
        t: &Trajectories,
        what: &str,
    ) -> Result<(Out, Vec<String>), Error> {
        self.axis_with(joint, t, what, self.opts.method.axis())
    }

    fn axis_with(
        &self,
        joint: JointId,
        t: &Trajectories,
        what: &str,
        method: AxisMethod,
    ) -> Result<(Out, Vec<String>), Error> {
        let mut warnings = Vec::new();
        let parent = joint.parent();
        let key = (joint, what.to_string());
        let opts = AxisOptions {
            method,
            es: self.es(joint),
            start: self.starts.and_then(|s| s.get(&key).copied()),
            ..AxisOptions::default()
        };
        let context = || {
            format!(
                "{}: {joint} {what} ({} in the frame of {parent})",
                self.source(),
                t.labels().join(",")
            )
        };
        let fit = match fit_axis(t, &opts) {
            Ok(f) => f,
            Err(e) if opts.method != AxisMethod::Geometric => {
                // The closed form (and ESM, which starts from it and keeps its direction
                // for a single marker) can fail where the circle fit does not.
                let geo = AxisOptions {
                    method: AxisMethod::Geometric,
                    ..opts
                };
                let f = fit_axis(t, &geo).map_err(|e| Error::fit(context(), e))?;
                warnings.push(format!(
                    "{joint} {what}: {} refused the data ({}); the geometric fit was used instead",
                    opts.method,
                    e.message()
                ));
                f
            }
            Err(e) => return Err(Error::fit(context(), e)),
        };
        for w in &fit.warnings {
            warnings.push(format!("{joint} {what}: {w}"));
        }
        if let Ok(mut r) = self.record.lock() {
            r.insert(key, (fit.point, fit.direction));
        }
        let extras = (!self.replicate).then(|| self.axis_extras(joint, t, &fit, what));
        Ok((Out::Axis(fit, extras), warnings))
    }

    /// Fits a hinge with its axis held parallel to `d` (the parent's frame): the
    /// child's samples `t`, in the parent's frame, are projected onto the plane
    /// normal to that direction, so that the fit has only the point to find
    /// (by the geometric fit, whatever the method).
    fn refit_parallel(
        &self,
        joint: JointId,
        t: &Trajectories,
        d: &Unit<Vector3<f64>>,
        what: &str,
    ) -> Result<(Out, Vec<String>), Error> {
        let present: Vec<f64> = t
            .samples()
            .iter()
            .flatten()
            .flatten()
            .map(|p| d.dot(&p.coords))
            .collect();
        let mean_h = present.iter().sum::<f64>() / present.len().max(1) as f64;
        let samples = t
            .samples()
            .iter()
            .map(|s| {
                s.iter()
                    .map(|p| p.map(|p| p - d.into_inner() * (d.dot(&p.coords) - mean_h)))
                    .collect()
            })
            .collect();
        let flat = Trajectories::new(t.labels().to_vec(), samples)
            .map_err(|e| Error::fit(self.source(), e))?;
        // With the direction given, what is left is a circle's centre in a
        // plane, for which the geometric fit is the least-squares answer; the
        // closed form and ESM are axis fits (direction and point) and gain
        // nothing here (ESM's point came out 2x worse on one-marker arcs).
        self.axis_with(joint, &flat, what, AxisMethod::Geometric)
    }

    /// The residual series and gate check of a centre fit (in the parent's frame).
    fn center_extras(&self, joint: JointId, t: &Trajectories, fit: &CenterFit) -> Extras {
        let c = fit.center;
        let values_mm = crate::uncertainty::sphere_residuals(t, &c);
        let (parent, child) = (joint.parent(), joint.child());
        // The rotation's principal directions in the parent's frame; the markers
        // relative to the centre in the frame (x, y, z) = (e1 × e2, e2, e1).
        let ranges = rotation_ranges(&self.frames[&parent], &self.frames[&child]);
        let (e1, e2, flex_deg, abd_deg) =
            ranges.unwrap_or((Vector3::z(), Vector3::y(), fit.rom_deg, 0.0));
        let e3 = e1.cross(&e2);
        let parent_from_child = self.pose0(parent).inverse() * self.pose0(child);
        let markers = self.frames[&child]
            .reference
            .iter()
            .map(|m| {
                let v = parent_from_child * m - c;
                Vector3::new(v.dot(&e3), v.dot(&e2), v.dot(&e1))
            })
            .collect();
        let layout = CenterLayout {
            markers,
            abduction_rom_deg: abd_deg,
            frames: fit.frames_used,
            noise_sd_mm: fit.rms_mm,
        };
        Extras {
            residual: ResidualSeries {
                joint,
                fit: "center".into(),
                markers: t.labels().to_vec(),
                values_mm,
            },
            check: check_center(
                &joint_name(joint),
                &layout,
                flex_deg,
                self.opts.targets.center_mm,
            ),
        }
    }

    /// The residual series and gate check of an axis fit (in the parent's frame).
    fn axis_extras(&self, joint: JointId, t: &Trajectories, fit: &AxisFit, what: &str) -> Extras {
        let (x0, a) = (fit.point, fit.direction);
        let h = |p: &Point3<f64>| a.dot(&(p - x0));
        let rho = |p: &Point3<f64>| ((p - x0) - a.into_inner() * h(p)).norm();
        // The markers at their first sample, in a frame whose z is the axis.
        let (u, v) = crate::uncertainty::tangent_basis(&a);
        let layout_markers: Vec<Vector3<f64>> = t
            .samples()
            .iter()
            .filter_map(|m| m.iter().flatten().next())
            .map(|p| {
                let d = p - x0;
                Vector3::new(d.dot(&u), d.dot(&v), d.dot(&a))
            })
            .collect();
        let means: Vec<(f64, f64)> = t
            .samples()
            .iter()
            .map(|m| {
                let (mut sr, mut sh, mut n) = (0.0, 0.0, 0usize);
                for p in m.iter().flatten() {
                    sr += rho(p);
                    sh += h(p);
                    n += 1;
                }
                let n = n.max(1) as f64;
                (sr / n, sh / n)
            })
            .collect();
        let values_mm = per_frame_rms(t, |i, p| {
            (rho(p) - means[i].0).powi(2) + (h(p) - means[i].1).powi(2)
        });
        let layout = AxisLayout {
            markers: layout_markers,
            frames: fit.frames_used,
            noise_sd_mm: fit.rms_mm / 2f64.sqrt(),
        };
        let name = match what {
            "flexion axis" => format!("{} flexion", joint_name(joint)),
            _ => joint_name(joint),
        };
        Extras {
            residual: ResidualSeries {
                joint,
                fit: what.to_string(),
                markers: t.labels().to_vec(),
                values_mm,
            },
            check: check_axis(&name, &layout, fit.rom_deg, self.opts.targets.axis_deg),
        }
    }

    /// Markers of a segment in the lab at frame 0, from its template where it has one.
    fn markers0(&self, seg: SegmentId) -> Vec<Point3<f64>> {
        if let Some(sf) = self.frames.get(&seg) {
            let pose = self.pose0(seg);
            return sf.reference.iter().map(|p| pose * p).collect();
        }
        // A one-marker segment: its marker smoothed over its parent's window.
        let window = JointId::all()
            .into_iter()
            .find(|j| j.child() == seg)
            .and_then(|j| self.windows.get(&j.parent()).copied())
            .unwrap_or(1);
        self.protocol
            .labels(seg)
            .iter()
            .filter_map(|l| self.data.marker_index(l))
            .filter_map(|i| smoothed_at_start(self.data.trajectory(i), window))
            .collect()
    }
}

/// The child's rotation relative to the parent, `parent_from_child`, in every
/// frame where both segments are defined.
fn relative_rotations(
    parent: &SegmentFrames,
    child: &SegmentFrames,
) -> Vec<Option<UnitQuaternion<f64>>> {
    parent
        .lab_from_segment
        .iter()
        .zip(&child.lab_from_segment)
        .map(|(p, c)| match (p, c) {
            (Some(p), Some(c)) => Some(p.rotation.inverse() * c.rotation),
            _ => None,
        })
        .collect()
}

/// The rotation vectors of the child relative to the parent, about the mean
/// of all the frames' relative rotations (never one frame's), in the parent's frame.
fn rotation_vectors(parent: &SegmentFrames, child: &SegmentFrames) -> Vec<Option<Vector3<f64>>> {
    let rel = relative_rotations(parent, child);
    let mats: Vec<nalgebra::Matrix3<f64>> = rel
        .iter()
        .flatten()
        .map(|q| q.to_rotation_matrix().into_inner())
        .collect();
    if mats.is_empty() {
        return vec![None; rel.len()];
    }
    let mean = UnitQuaternion::from_matrix(&handkin_fit::two_axis::mean_rotation(&mats));
    rel.iter()
        .map(|r| r.map(|r| (r * mean.inverse()).scaled_axis()))
        .collect()
}

/// The principal directions of the rotation vectors (their uncentred scatter), largest first.
fn principal_rotation_directions(omegas: &[Option<Vector3<f64>>]) -> [Vector3<f64>; 3] {
    let mut m = nalgebra::Matrix3::zeros();
    for w in omegas.iter().flatten() {
        m += w * w.transpose();
    }
    let eig = nalgebra::SymmetricEigen::new(m);
    let mut idx = [0usize, 1, 2];
    idx.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    idx.map(|k| eig.eigenvectors.column(k).into_owned())
}

/// The child's rotation relative to the parent along its two principal
/// directions: (e1, e2, range along e1, range along e2), ranges in degrees
/// between the 1st and 99th percentiles (as `rom_deg`, DESIGN.md). `None`
/// without two frames where both segments are defined.
fn rotation_ranges(
    parent: &SegmentFrames,
    child: &SegmentFrames,
) -> Option<(Vector3<f64>, Vector3<f64>, f64, f64)> {
    let omegas = rotation_vectors(parent, child);
    if omegas.iter().flatten().count() < 2 {
        return None;
    }
    let [e1, e2, _] = principal_rotation_directions(&omegas);
    let range = |e: &Vector3<f64>| {
        let mut v: Vec<f64> = omegas.iter().flatten().map(|w| w.dot(e)).collect();
        v.sort_by(f64::total_cmp);
        let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
        (at(0.99) - at(0.01)).to_degrees()
    };
    Some((e1, e2, range(&e1), range(&e2)))
}

/// How far a hinge's relative rotations leave its axis: the RMS of the
/// rotation vectors' component across the axis `a` (parent's frame), and that
/// component's frame-to-frame noise (RMS of first differences over √2), degrees.
fn hinge_misfit(parent: &SegmentFrames, child: &SegmentFrames, a: &Vector3<f64>) -> (f64, f64) {
    let across: Vec<Vector3<f64>> = rotation_vectors(parent, child)
        .into_iter()
        .flatten()
        .map(|w| w - a * a.dot(&w))
        .collect();
    let n = across.len().max(2) as f64;
    let mean = across.iter().sum::<Vector3<f64>>() / n;
    let rms = (across
        .iter()
        .map(|w| (w - mean).norm_squared())
        .sum::<f64>()
        / n)
        .sqrt();
    let diffs: f64 = across
        .windows(2)
        .map(|w| (w[1] - w[0]).norm_squared())
        .sum();
    let noise = (diffs / (2.0 * (n - 1.0))).sqrt();
    (rms.to_degrees(), noise.to_degrees())
}

/// A model (hinge or two axes) whose residual is this many times its
/// frame-to-frame noise, and above [`MISFIT_MIN_DEG`], does not explain the motion.
pub const MISFIT_RATIO: f64 = 3.0;

/// The smallest residual (degrees) that [`MISFIT_RATIO`] can flag.
pub const MISFIT_MIN_DEG: f64 = 1.0;

/// A one-marker hinge is fitted freely only where its marker's arc fixes its
/// plane: λ₂/λ₃ of the marker's scatter at least this (else the planar-digit prior).
pub const FREE_ARC_MIN: f64 = 10.0;

/// λ₂/λ₃ of the scatter of one marker's samples: how well its arc fixes a plane.
fn arc_conditioning(t: &Trajectories) -> f64 {
    let pts: Vec<Point3<f64>> = t.samples().iter().flatten().flatten().copied().collect();
    if pts.len() < 3 {
        return 0.0;
    }
    let c = centroid(&pts);
    let s = pts.iter().fold(nalgebra::Matrix3::zeros(), |s, p| {
        s + (p - c) * (p - c).transpose()
    });
    let mut ev: Vec<f64> = nalgebra::SymmetricEigen::new(s)
        .eigenvalues
        .iter()
        .copied()
        .collect();
    ev.sort_by(|a, b| b.total_cmp(a));
    if ev[2] <= 0.0 {
        return f64::INFINITY;
    }
    ev[1] / ev[2]
}

/// The candidate lengths of the window at the start of the trial over which
/// a segment's reference pose is fitted, s: the longest over which the
/// segment's markers follow quadratics in time to within their noise is taken
/// ([`reference_window`]).
pub const REFERENCE_WINDOWS_S: [f64; 7] = [0.05, 0.07, 0.1, 0.14, 0.2, 0.28, 0.4];

/// The residual sum of squares of the least-squares quadratic in time through
/// `(k, y)`, and its degrees of freedom.
fn quadratic_residual(ks: &[usize], ys: &[f64]) -> Option<(f64, usize)> {
    if ks.len() < 4 {
        return None;
    }
    let basis = |k: usize| {
        let x = k as f64;
        nalgebra::Vector3::new(1.0, x, x * x)
    };
    let m = ks.iter().fold(nalgebra::Matrix3::zeros(), |m, &k| {
        m + basis(k) * basis(k).transpose()
    });
    let rhs = ks
        .iter()
        .zip(ys)
        .fold(nalgebra::Vector3::zeros(), |r, (&k, y)| r + basis(k) * *y);
    let coef = m.try_inverse()? * rhs;
    let ss = ks
        .iter()
        .zip(ys)
        .map(|(&k, y)| (y - coef.dot(&basis(k))).powi(2))
        .sum();
    Some((ss, ks.len() - 3))
}

/// A segment's reference window, in frames: the longest of
/// [`REFERENCE_WINDOWS_S`] over which every one of its markers' paths is a
/// quadratic in time to within the noise `sd` (pooled residual variance at
/// most sd²·(1 + 3√(2/dof)), a three-sigma bound), so that the smoother's
/// bias stays below what it removes of the noise; 1 (frame 0 alone) when even
/// the shortest is not.
fn reference_window(markers: &[Vec<Option<Point3<f64>>>], sd: f64, rate_hz: f64) -> usize {
    let n = markers.iter().map(Vec::len).max().unwrap_or(0);
    let mut best = 1;
    if !(sd.is_finite() && sd > 0.0 && rate_hz.is_finite() && rate_hz > 0.0) {
        return best;
    }
    for secs in REFERENCE_WINDOWS_S {
        let w = ((secs * rate_hz).round() as usize).min(n);
        if w < 5 || w <= best {
            continue;
        }
        let (mut ss, mut dof) = (0.0, 0usize);
        for m in markers {
            let ks: Vec<usize> = (0..w).filter(|&k| m[k].is_some()).collect();
            for axis in 0..3 {
                let ys: Vec<f64> = ks.iter().filter_map(|&k| m[k].map(|p| p[axis])).collect();
                if let Some((s, d)) = quadratic_residual(&ks, &ys) {
                    ss += s;
                    dof += d;
                }
            }
        }
        if dof == 0 {
            continue;
        }
        let bound = sd * sd * (1.0 + 3.0 * (2.0 / dof as f64).sqrt());
        if ss / dof as f64 > bound {
            break;
        }
        best = w;
    }
    best
}

/// Weights `w` over the frames `ks` such that Σ wᵢ yᵢ is the value at frame 0
/// of the least-squares quadratic in time through the samples yᵢ (a linear
/// smoother); `None` with fewer than four frames.
fn endpoint_weights(ks: &[usize]) -> Option<Vec<f64>> {
    if ks.len() < 4 {
        return None;
    }
    let basis = |k: usize| {
        let x = k as f64;
        nalgebra::Vector3::new(1.0, x, x * x)
    };
    let m = ks.iter().fold(nalgebra::Matrix3::zeros(), |m, &k| {
        m + basis(k) * basis(k).transpose()
    });
    let inv = m.try_inverse()?;
    // value at 0 = e₀ᵀ M⁻¹ Σ b(k) y_k.
    let row = inv.row(0).into_owned();
    Some(ks.iter().map(|&k| (row * basis(k))[0]).collect())
}

/// A marker's position at frame 0 from its samples over the first `window`
/// frames (the quadratic of [`endpoint_weights`]), or its frame-0 sample
/// when too few are present.
fn smoothed_at_start(samples: &[Option<Point3<f64>>], window: usize) -> Option<Point3<f64>> {
    let ks: Vec<usize> = (0..window.min(samples.len()))
        .filter(|&k| samples[k].is_some())
        .collect();
    match endpoint_weights(&ks) {
        Some(w) => {
            let v = ks
                .iter()
                .zip(&w)
                .filter_map(|(&k, wk)| samples[k].map(|p| p.coords * *wk))
                .sum::<Vector3<f64>>();
            Some(Point3::from(v))
        }
        None => samples.first().copied().flatten(),
    }
}

/// The variance of [`smoothed_at_start`] over a full window, as a fraction of
/// one sample's: Σ wᵢ².
fn window_variance_factor(window: usize) -> f64 {
    let ks: Vec<usize> = (0..window).collect();
    endpoint_weights(&ks).map_or(1.0, |w| w.iter().map(|x| x * x).sum())
}

/// Orients a flexion axis so that positive rotation moves `distal` away from the dorsal side.
fn orient_flexion(
    axis: Unit<Vector3<f64>>,
    distal: &Vector3<f64>,
    dorsal: &Vector3<f64>,
) -> Unit<Vector3<f64>> {
    if axis.cross(distal).dot(dorsal) > 0.0 {
        -axis
    } else {
        axis
    }
}

/// The component of `v` orthogonal to unit `d`, normalised.
fn orthogonal(v: &Vector3<f64>, d: &Vector3<f64>) -> Vector3<f64> {
    (v - d * d.dot(v)).normalize()
}

fn centroid(ps: &[Point3<f64>]) -> Point3<f64> {
    Point3::from(ps.iter().map(|p| p.coords).sum::<Vector3<f64>>() / ps.len().max(1) as f64)
}

/// The foot of the perpendicular from `p` to the line through `point` along unit `dir`.
fn foot(point: &Point3<f64>, dir: &Unit<Vector3<f64>>, p: &Point3<f64>) -> Point3<f64> {
    point + dir.as_ref() * dir.dot(&(p - point))
}

/// What the chain gives for one joint, in the lab at frame 0.
struct Solved {
    center: Point3<f64>,
    flexion: Unit<Vector3<f64>>,
    abduction: Option<Unit<Vector3<f64>>>,
    distal: Vector3<f64>,
    quality: Vec<Value>,
}

/// What the fits and the chain give, before the model file is written.
struct Solution {
    solved: BTreeMap<JointId, Solved>,
    warnings: Vec<String>,
    extras: Vec<Extras>,
}

/// A 2-DoF joint's two fitted axes in the lab at frame 0, labelled.
struct Labelled {
    flexion: Unit<Vector3<f64>>,
    abduction: Unit<Vector3<f64>>,
    quality: Value,
}

/// Labels a two-axis fit anatomically and orients it, in the lab at frame 0.
///
/// The flexion axis is the one more nearly parallel to `flexion_like`, the
/// flexion axis of the next hinge of the digit (a finger's PIP, the thumb's
/// MCP; for the wrist, the fingers' MCP flexion axes): a digit flexes about
/// nearly parallel axes, and its abduction axis runs dorsal–palmar, across
/// them. The axis fixed in the child is taken at frame 0 through the
/// reference pose, and then moved onto the cone of half-angle β about the
/// parent's axis where the model puts it (for β = 90°, the plane normal to
/// it): that drops the part of the reference pose's noise that the model
/// says cannot be there. The flexion axis is oriented so that positive
/// rotation flexes, the abduction axis along `distal × flexion` (radial on a
/// right hand; the left hand's sign is set with the rest).
fn label_two_axis(
    c: &Calib,
    joint: JointId,
    fit: &TwoAxisFit,
    center: &Point3<f64>,
    distal: &Vector3<f64>,
    flexion_like: &Vector3<f64>,
    warnings: &mut Vec<String>,
) -> Labelled {
    let (parent, child) = (joint.parent(), joint.child());
    let (p0, c0) = (c.pose0(parent), c.pose0(child));
    let u = fit.parent_axis.into_inner();
    let w = (p0.rotation.inverse() * c0.rotation) * fit.child_axis.into_inner();
    let across = w - u * u.dot(&w);
    let w = if across.norm() > 1e-12 {
        u * fit.beta.cos() + across.normalize() * fit.beta.sin()
    } else {
        w
    };
    let in_parent = Unit::new_normalize(p0.rotation * u);
    let in_child = Unit::new_normalize(p0.rotation * w);
    let dorsal = orthogonal(&(centroid(&c.markers0(child)) - center), distal);
    let reference = flexion_like.normalize();
    let (cp, cc) = (
        in_parent.dot(&reference).abs(),
        in_child.dot(&reference).abs(),
    );
    let parent_is_abduction = cc >= cp;
    let (flex, abd) = if parent_is_abduction {
        (in_child, in_parent)
    } else {
        (in_parent, in_child)
    };
    if (cp - cc).abs() < 0.3 {
        warnings.push(format!(
            "{joint} axes: both fitted axes lie about as near the next hinge's flexion axis (|cos| {cp:.2} and \
             {cc:.2}), so which is flexion and which abduction is uncertain; check the joint's axes in the report"
        ));
    }
    let flexion = orient_flexion(flex, distal, &dorsal);
    let along = distal.cross(&flexion);
    let abduction = if abd.dot(&along) < 0.0 { -abd } else { abd };
    let fixed = if parent_is_abduction {
        "abduction"
    } else {
        "flexion"
    };
    if fit.rms_deg > MISFIT_RATIO * fit.noise_deg && fit.rms_deg > MISFIT_MIN_DEG {
        warnings.push(format!(
            "{joint} axes: two fixed axes leave {:.2} deg RMS of the motion unexplained, {:.1} times the {:.2} deg \
             noise of the rotations: the joint moves in a way neither a hinge nor two fixed axes explain (skin \
             artefact, a marker that slid, or a joint whose axes move)",
            fit.rms_deg,
            fit.rms_deg / fit.noise_deg.max(1e-12),
            fit.noise_deg
        ));
    }
    let quality = json!({
        "fit": "two axes",
        "kind": "two-axis",
        "fixed_in_parent": fixed,
        "beta_deg": fit.beta.to_degrees(),
        "beta": if c.beta(joint).is_some() { "held" } else { "fitted" },
        "rms_deg": fit.rms_deg,
        "noise_deg": fit.noise_deg,
        "swapped_rms_deg": fit.other_rms_deg,
        "parent_axis_range_deg": fit.parent_range_deg,
        "child_axis_range_deg": fit.child_range_deg,
        "frames_used": fit.frames_used,
        "flexion_reference_cos_parent_child": [cp, cc],
    });
    Labelled {
        flexion,
        abduction,
        quality,
    }
}

/// The fits and the chain (Fig. 6) on the tracked segments of `c`.
///
/// Every point and direction is fitted in its joint's parent frame; one that
/// must cross a joint (an MCP centre into the proximal phalanx, a PIP axis into
/// the middle phalanx) is carried by the mean over all frames of the relative
/// pose ([`Calib::carry_point`], [`Calib::carry_direction`]), which a joint's
/// fixed points and axis do not change. Only the lab values go through the
/// reference pose.
fn solve(c: &Calib) -> Result<Solution, Error> {
    let mut warnings: Vec<String> = Vec::new();
    // Every fit that depends on no other: in parallel, in a fixed order, so that
    // the model and its warnings do not depend on the threads.
    let mut jobs = vec![
        Job::Center(JointId::Wrist),
        Job::TwoAxis(JointId::Wrist),
        Job::Center(JointId::ThumbTm),
        Job::TwoAxis(JointId::ThumbTm),
    ];
    for f in Finger::ALL {
        jobs.push(Job::Center(JointId::Mcp(f)));
        jobs.push(Job::TwoAxis(JointId::Mcp(f)));
        jobs.push(Job::Axis(
            JointId::Pip(f),
            c.local(SegmentId::Mp(f), SegmentId::Pp(f))?,
            "axis",
        ));
    }
    jobs.push(Job::Axis(
        JointId::ThumbMcp,
        c.local(SegmentId::ThumbPp, SegmentId::ThumbMc)?,
        "axis",
    ));
    let results: Vec<Result<(Out, Vec<String>), Error>> = jobs
        .par_iter()
        .map(|job| match job {
            Job::Center(j) => c.center(*j),
            Job::Axis(j, t, what) => c.axis(*j, t, what),
            Job::TwoAxis(j) => c.two_axis(*j),
        })
        .collect();
    let mut extras: Vec<Extras> = Vec::new();
    let mut outs = Vec::with_capacity(results.len());
    for r in results {
        let (out, w) = r?;
        warnings.extend(w);
        outs.push(out);
    }
    let mut outs = outs.into_iter();
    let mut next = || {
        outs.next()
            .unwrap_or_else(|| unreachable!("one result per job"))
    };
    let (wrist_c, wrist_fit) = next().center(&mut extras);
    let wrist_axes = next().two_axis();
    let (tm_c, tm_fit) = next().center(&mut extras);
    let tm_axes = next().two_axis();
    let mut mcp = BTreeMap::new();
    let mut pip = BTreeMap::new();
    for f in Finger::ALL {
        let centre = next().center(&mut extras);
        let axes = next().two_axis();
        mcp.insert(f, (centre, axes));
        pip.insert(f, next().axis(&mut extras));
    }
    let mut tmcp_fit = next().axis(&mut extras);
    if c.opts.hinge_axes == HingeAxes::Rotations {
        // The free fits above keep their residual series and gate checks; the
        // model takes the direction from the rotations.
        let refits: Vec<Result<AxisFit, Error>> = Finger::ALL
            .iter()
            .map(|f| JointId::Pip(*f))
            .chain([JointId::ThumbMcp])
            .collect::<Vec<_>>()
            .par_iter()
            .map(|j| c.rotation_hinge(*j))
            .collect();
        let mut refits = refits.into_iter();
        for f in Finger::ALL {
            if let Some(r) = refits.next() {
                pip.insert(f, r?);
            }
        }
        if let Some(r) = refits.next() {
            tmcp_fit = r?;
        }
    }

    // The one-marker hinges take their direction from the proximal hinge (the
    // planar digit), carried across it by all frames; a free fit only where the
    // marker's arc fixes its plane.
    let mut hinge_jobs: Vec<(JointId, Unit<Vector3<f64>>, &str)> = Finger::ALL
        .iter()
        .map(|f| {
            let p = &pip[f];
            (
                JointId::Dip(*f),
                c.carry_direction(JointId::Pip(*f), &p.direction),
                "PIP",
            )
        })
        .collect();
    hinge_jobs.push((
        JointId::ThumbIp,
        c.carry_direction(JointId::ThumbMcp, &tmcp_fit.direction),
        "thumb MCP",
    ));
    let hinge_results: Vec<Result<OneMarker, Error>> = hinge_jobs
        .par_iter()
        .map(|(j, d, name)| c.one_marker_hinge(*j, d, name))
        .collect();
    let mut one = BTreeMap::new();
    for ((j, ..), r) in hinge_jobs.iter().zip(hinge_results) {
        let r = r?;
        warnings.extend(r.warnings.iter().cloned());
        extras.extend(r.extras);
        one.insert(*j, (r.point, r.direction, r.fit, r.quality));
    }

    // Hinges that are not hinges.
    for (joint, fit) in Finger::ALL
        .iter()
        .map(|f| (JointId::Pip(*f), &pip[f]))
        .chain([(JointId::ThumbMcp, &tmcp_fit)])
    {
        let (rms, noise) = hinge_misfit(
            &c.frames[&joint.parent()],
            &c.frames[&joint.child()],
            &fit.direction,
        );
        if rms > MISFIT_RATIO * noise && rms > MISFIT_MIN_DEG {
            warnings.push(format!(
                "{joint} axis: the rotations leave the hinge's axis by {rms:.2} deg RMS, {:.1} times their {noise:.2} \
                 deg noise: the joint moves in a way a hinge does not explain (skin artefact, a marker that slid, or \
                 a second degree of freedom)",
                rms / noise.max(1e-12)
            ));
        }
    }

    let mut solved: BTreeMap<JointId, Solved> = BTreeMap::new();
    let lab = |seg: SegmentId, p: &Point3<f64>| c.pose0(seg) * p;
    let lab_dir = |seg: SegmentId, d: &Unit<Vector3<f64>>| {
        Unit::new_normalize(c.pose0(seg).rotation * d.into_inner())
    };
    let mcp_mean = centroid(&Finger::ALL.iter().map(|f| (mcp[f].0).0).collect::<Vec<_>>());
    // Each finger: the chain of Fig. 6, each centre the foot of the
    // perpendicular from the proximal centre, carried into the parent's frame.
    for f in Finger::ALL {
        let ((mcp_c, ref mcp_fit), ref mcp_axes) = mcp[&f];
        let pip_fit = &pip[&f];
        let (dip_point, dip_dir, ref dip_fit, ref dip_quality) = one[&JointId::Dip(f)];
        let (pp, mp) = (SegmentId::Pp(f), SegmentId::Mp(f));
        let mcp_in_pp = c.carry_point(JointId::Mcp(f), &mcp_fit.center);
        let pip_in_pp = foot(&pip_fit.point, &pip_fit.direction, &mcp_in_pp);
        let pip_in_mp = c.carry_point(JointId::Pip(f), &pip_in_pp);
        let dip_in_mp = foot(&dip_point, &dip_dir, &pip_in_mp);
        let pip_c = lab(pp, &pip_in_pp);
        let dip_c = lab(mp, &dip_in_mp);
        let d_mcp = (pip_c - mcp_c).normalize();
        let d_pip = (dip_c - pip_c).normalize();
        let labelled = label_two_axis(
            c,
            JointId::Mcp(f),
            mcp_axes,
            &mcp_c,
            &d_mcp,
            &lab_dir(pp, &pip_fit.direction),
            &mut warnings,
        );
        let f_pip = orient_flexion(
            lab_dir(pp, &pip_fit.direction),
            &d_pip,
            &orthogonal(&(centroid(&c.markers0(mp)) - pip_c), &d_pip),
        );
        let f_dip = orient_flexion(
            lab_dir(mp, &dip_dir),
            &d_pip,
            &orthogonal(&(centroid(&c.markers0(SegmentId::Dp(f))) - dip_c), &d_pip),
        );
        solved.insert(
            JointId::Mcp(f),
            Solved {
                center: mcp_c,
                flexion: labelled.flexion,
                abduction: Some(labelled.abduction),
                distal: d_mcp,
                quality: vec![center_quality(mcp_fit, c.center_source()), labelled.quality],
            },
        );
        solved.insert(
            JointId::Pip(f),
            Solved {
                center: pip_c,
                flexion: f_pip,
                abduction: None,
                distal: d_pip,
                quality: vec![
                    axis_quality(pip_fit, "axis"),
                    json!({"center": "foot of the perpendicular from the MCP centre"}),
                ],
            },
        );
        solved.insert(
            JointId::Dip(f),
            Solved {
                center: dip_c,
                flexion: f_dip,
                abduction: None,
                distal: d_pip,
                quality: vec![
                    axis_quality(dip_fit, "axis"),
                    dip_quality.clone(),
                    json!({"center": "foot of the perpendicular from the PIP centre"}),
                ],
            },
        );
    }

    // The thumb: TM centre and axes; the MCP axis from its three markers; the
    // IP axis parallel to it; centres as for a finger.
    let (mc, tpp) = (SegmentId::ThumbMc, SegmentId::ThumbPp);
    let tm_in_mc = c.carry_point(JointId::ThumbTm, &tm_fit.center);
    let tmcp_in_mc = foot(&tmcp_fit.point, &tmcp_fit.direction, &tm_in_mc);
    let tmcp_in_pp = c.carry_point(JointId::ThumbMcp, &tmcp_in_mc);
    let (ip_point, ip_dir, ref ip_fit, ref ip_quality) = one[&JointId::ThumbIp];
    let ip_in_pp = foot(&ip_point, &ip_dir, &tmcp_in_pp);
    let tmcp_c = lab(mc, &tmcp_in_mc);
    let ip_c = lab(tpp, &ip_in_pp);
    let d_tm = (tmcp_c - tm_c).normalize();
    let d_tmcp = (ip_c - tmcp_c).normalize();
    let tm_labelled = label_two_axis(
        c,
        JointId::ThumbTm,
        &tm_axes,
        &tm_c,
        &d_tm,
        &lab_dir(mc, &tmcp_fit.direction),
        &mut warnings,
    );
    let f_tmcp = orient_flexion(
        lab_dir(mc, &tmcp_fit.direction),
        &d_tmcp,
        &orthogonal(&(centroid(&c.markers0(tpp)) - tmcp_c), &d_tmcp),
    );
    let f_ip = orient_flexion(
        lab_dir(tpp, &ip_dir),
        &d_tmcp,
        &orthogonal(&(centroid(&c.markers0(SegmentId::ThumbDp)) - ip_c), &d_tmcp),
    );
    solved.insert(
        JointId::ThumbTm,
        Solved {
            center: tm_c,
            flexion: tm_labelled.flexion,
            abduction: Some(tm_labelled.abduction),
            distal: d_tm,
            quality: vec![
                center_quality(&tm_fit, c.center_source()),
                tm_labelled.quality,
            ],
        },
    );
    solved.insert(
        JointId::ThumbMcp,
        Solved {
            center: tmcp_c,
            flexion: f_tmcp,
            abduction: None,
            distal: d_tmcp,
            quality: vec![
                axis_quality(&tmcp_fit, "axis"),
                json!({"center": "foot of the perpendicular from the TM centre"}),
            ],
        },
    );
    solved.insert(
        JointId::ThumbIp,
        Solved {
            center: ip_c,
            flexion: f_ip,
            abduction: None,
            distal: d_tmcp,
            quality: vec![
                axis_quality(ip_fit, "axis"),
                ip_quality.clone(),
                json!({"center": "foot of the perpendicular from the thumb MCP centre"}),
            ],
        },
    );

    // The wrist: both axes from the two-axis fit, or (the paper's construction)
    // the abduction axis across the line to the index MCP centre.
    let index_mcp = (mcp[&Finger::Index].0).0;
    let d_wrist = (mcp_mean - wrist_c).normalize();
    let fingers_flexion: Vector3<f64> = Finger::ALL
        .iter()
        .map(|f| solved[&JointId::Mcp(*f)].flexion.into_inner())
        .sum();
    let wrist_labelled = label_two_axis(
        c,
        JointId::Wrist,
        &wrist_axes,
        &wrist_c,
        &d_wrist,
        &fingers_flexion,
        &mut warnings,
    );
    let a_wrist = match c.opts.wrist_abduction {
        WristAbduction::Fitted => wrist_labelled.abduction,
        WristAbduction::Paper => {
            Unit::new_normalize((index_mcp - wrist_c).cross(&wrist_labelled.flexion))
        }
    };
    let mut wrist_axes_quality = wrist_labelled.quality;
    wrist_axes_quality["abduction_axis"] = json!(match c.opts.wrist_abduction {
        WristAbduction::Fitted => "the two-axis fit's",
        WristAbduction::Paper =>
            "across the line from the wrist centre to the index MCP centre (the paper)",
    });
    solved.insert(
        JointId::Wrist,
        Solved {
            center: wrist_c,
            flexion: wrist_labelled.flexion,
            abduction: Some(a_wrist),
            distal: d_wrist,
            quality: vec![
                center_quality(&wrist_fit, c.center_source()),
                wrist_axes_quality,
            ],
        },
    );

    // Abduction axes: radial positive on both hands (see the module docs).
    if c.protocol.side == crate::model::Side::Left {
        for s in solved.values_mut() {
            s.abduction = s.abduction.map(|a| -a);
        }
    }

    Ok(Solution {
        solved,
        warnings,
        extras,
    })
}

/// One replicate's estimates: centre, flexion axis and abduction axis of every joint, lab at frame 0.
type Replicate = BTreeMap<JointId, (Point3<f64>, Unit<Vector3<f64>>, Option<Unit<Vector3<f64>>>)>;

/// The seed of bootstrap replicate `r`.
fn replicate_seed(base: u64, r: usize) -> u64 {
    use crate::experiments::splitmix64;
    splitmix64(splitmix64(base ^ 0x424F_4F54) ^ r as u64)
}

/// `data` with its frames taken in the order of `frames`.
fn resample(data: &MarkerData, frames: &[usize]) -> MarkerData {
    MarkerData {
        points: data
            .points
            .iter()
            .map(|m| frames.iter().map(|&f| m[f]).collect())
            .collect(),
        warnings: Vec::new(),
        ..data.clone()
    }
}

/// The block bootstrap of the whole calibration ([`crate::uncertainty`]):
/// the regions of every joint, how they were made, and warnings.
fn run_bootstrap(
    c: &Calib,
    solved: &BTreeMap<JointId, Solved>,
    extras: &[Extras],
) -> (
    BootstrapInfo,
    BTreeMap<JointId, JointConfidence>,
    Vec<String>,
) {
    let n = c.data.n_frames();
    let lags: Vec<usize> = extras
        .iter()
        .map(|e| decorrelation_lag(&e.residual.values_mm))
        .filter(|l| *l > 0)
        .collect();
    let tau = if lags.is_empty() {
        0
    } else {
        (lags.iter().sum::<usize>() as f64 / lags.len() as f64).round() as usize
    };
    let block = block_length(n, tau);
    let refit = match c.opts.method {
        CalMethod::Esm | CalMethod::Geometric => CalMethod::Geometric,
        CalMethod::Cfs => CalMethod::Cfs,
    };
    let rep_opts = CalibrationOptions {
        method: refit,
        bootstrap: 0,
        ..*c.opts
    };
    let starts: Starts = c.record.lock().map(|r| r.clone()).unwrap_or_default();
    let starts = &starts;
    let replicates: Vec<Result<Replicate, String>> = (0..c.opts.bootstrap)
        .into_par_iter()
        .map(|r| {
            let seed = replicate_seed(c.opts.seed, r);
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            // Frame 0 stays first: the reference pose, redrawn below.
            let mut idx = Vec::with_capacity(n + 1);
            idx.push(0);
            idx.extend(block_indices(
                n,
                block,
                Some(crate::uncertainty::STRATUM_BLOCKS),
                splitmix(seed),
            ));
            let mut frames = BTreeMap::new();
            let mut poses = BTreeMap::new();
            for (seg, sf) in &c.frames {
                let pose0 = c.pose0(*seg);
                // The reference pose redrawn: the template at frame 0 with fresh
                // noise of the segment's own size (σ from its template fit), as
                // much as the reference window's smoother leaves.
                let window = c.windows.get(seg).copied().unwrap_or(1);
                let sd = segment_noise_sd(sf) * window_variance_factor(window).sqrt();
                let moved: Vec<Option<Point3<f64>>> = sf
                    .reference
                    .iter()
                    .map(|m| Some(pose0 * (m + normal3(&mut rng) * sd)))
                    .collect();
                let redrawn = fit_rigid(&sf.reference, &moved).unwrap_or(pose0);
                let lab: Vec<Option<Isometry3<f64>>> =
                    idx.iter().map(|&i| sf.lab_from_segment[i]).collect();
                poses.insert(*seg, redrawn);
                frames.insert(
                    *seg,
                    SegmentFrames {
                        reference: sf.reference.clone(),
                        lab_from_segment: lab,
                        rms_mm: sf.rms_mm,
                    },
                );
            }
            let data = resample(c.data, &idx);
            let cr = Calib {
                data: &data,
                protocol: c.protocol,
                opts: &rep_opts,
                frames,
                pose0: poses,
                windows: c.windows.clone(),
                warnings: Vec::new(),
                replicate: true,
                starts: Some(starts),
                record: Default::default(),
            };
            solve(&cr)
                .map(|s| {
                    s.solved
                        .into_iter()
                        .map(|(j, s)| (j, (s.center, s.flexion, s.abduction)))
                        .collect()
                })
                .map_err(|e| e.to_string())
        })
        .collect();
    let (bias, noise) = noise_bias(c, &rep_opts, starts);
    let mut warnings = Vec::new();
    let ok: Vec<&Replicate> = replicates.iter().filter_map(|r| r.as_ref().ok()).collect();
    if let Some(Err(first)) = replicates.iter().find(|r| r.is_err()) {
        warnings.push(format!(
            "bootstrap: {} of {} replicates failed and were left out (the first: {first})",
            replicates.len() - ok.len(),
            replicates.len()
        ));
    }
    if ok.len() < MIN_REPLICATES {
        warnings.push(format!(
            "bootstrap: only {} replicates succeeded, fewer than {MIN_REPLICATES}: no confidence regions",
            ok.len()
        ));
    }
    let zero = (Vector3::zeros(), Vector3::zeros(), Vector3::zeros());
    let mut confidence = BTreeMap::new();
    for (j, est) in solved {
        let (bc, bf, ba) = bias.get(j).copied().unwrap_or(zero);
        let centers: Vec<Point3<f64>> = ok.iter().map(|r| r[j].0).collect();
        let flex: Vec<Vector3<f64>> = ok.iter().map(|r| r[j].1.into_inner()).collect();
        let abd: Vec<Vector3<f64>> = ok
            .iter()
            .filter_map(|r| r[j].2.map(|a| a.into_inner()))
            .collect();
        confidence.insert(
            *j,
            JointConfidence {
                center: ellipsoid(&centers, &bc),
                flexion: cone(&est.flexion, &flex, &bf),
                abduction: est.abduction.and_then(|a| cone(&a, &abd, &ba)),
            },
        );
    }
    let info = BootstrapInfo {
        replicates: replicates.len(),
        succeeded: ok.len(),
        block_frames: block,
        level: LEVEL,
        seed: c.opts.seed,
        refit_method: refit.name().to_string(),
        noise_replicates: noise.0,
        noise_succeeded: noise.1,
        noise_sd_mm: noise.2,
    };
    (info, confidence, warnings)
}

/// Per joint, the bias of centre, flexion and abduction axis.
type Bias = BTreeMap<JointId, (Vector3<f64>, Vector3<f64>, Vector3<f64>)>;

/// The bias that noise gives every estimate, by noise injection (see
/// [`crate::uncertainty`]): the trial refitted with `opts` as it is and
/// with fresh Gaussian noise of the trial's own size added to every marker,
/// the segments tracked again; the mean change is the bias estimate.
/// Returns the biases and (replicates, succeeded, σ mm).
fn noise_bias(
    c: &Calib,
    opts: &CalibrationOptions,
    starts: &Starts,
) -> (Bias, (usize, usize, f64)) {
    let count = c.opts.bootstrap.div_ceil(2);
    // σ per coordinate from the segments' template fits: RMS² · m / (3m − 6).
    let mut sds: Vec<f64> = c
        .frames
        .values()
        .map(segment_noise_sd)
        .filter(|s| s.is_finite())
        .collect();
    sds.sort_by(f64::total_cmp);
    let sigma = sds.get(sds.len() / 2).copied().unwrap_or(0.0);
    let refit = |data: &MarkerData, frames: Option<&BTreeMap<SegmentId, SegmentFrames>>| {
        let mut cr = Calib {
            data,
            protocol: c.protocol,
            opts,
            frames: frames.cloned().unwrap_or_default(),
            pose0: if frames.is_some() {
                c.pose0.clone()
            } else {
                BTreeMap::new()
            },
            windows: if frames.is_some() {
                c.windows.clone()
            } else {
                BTreeMap::new()
            },
            warnings: Vec::new(),
            replicate: true,
            starts: Some(starts),
            record: Default::default(),
        };
        if frames.is_none() {
            cr.track()?;
        }
        solve(&cr)
    };
    let Ok(base) = refit(c.data, Some(&c.frames)) else {
        return (BTreeMap::new(), (count, 0, sigma));
    };
    if sigma.is_nan() || sigma <= 0.0 {
        return (BTreeMap::new(), (0, 0, sigma));
    }
    let runs: Vec<Option<Solution>> = (0..count)
        .into_par_iter()
        .map(|r| {
            let mut rng = ChaCha8Rng::seed_from_u64(replicate_seed(c.opts.seed ^ 0x4E4F_4953, r));
            let mut data = c.data.clone();
            data.warnings.clear();
            for m in &mut data.points {
                for p in m.iter_mut().flatten() {
                    *p += normal3(&mut rng) * sigma;
                }
            }
            refit(&data, None).ok()
        })
        .collect();
    let ok: Vec<&Solution> = runs.iter().flatten().collect();
    let mut bias = BTreeMap::new();
    if ok.len() >= MIN_REPLICATES {
        let n = ok.len() as f64;
        let mean_axis = |est: &Unit<Vector3<f64>>, axes: Vec<Vector3<f64>>| {
            let sum: Vector3<f64> = axes
                .iter()
                .map(|a| if a.dot(est) < 0.0 { -a } else { *a })
                .sum();
            sum.normalize() - est.into_inner()
        };
        for (j, b) in &base.solved {
            let center = ok
                .iter()
                .map(|s| s.solved[j].center.coords)
                .sum::<Vector3<f64>>()
                / n
                - b.center.coords;
            let flexion = mean_axis(
                &b.flexion,
                ok.iter()
                    .map(|s| s.solved[j].flexion.into_inner())
                    .collect(),
            );
            let abduction = match b.abduction {
                Some(a) => mean_axis(
                    &a,
                    ok.iter()
                        .filter_map(|s| s.solved[j].abduction.map(|x| x.into_inner()))
                        .collect(),
                ),
                None => Vector3::zeros(),
            };
            bias.insert(*j, (center, flexion, abduction));
        }
    }
    (bias, (count, ok.len(), sigma))
}

/// A segment whose markers move relative to each other by this much more
/// than the trial's typical noise (the ratio of σ's) is warned about.
pub const DEFORMATION_RATIO_WARN: f64 = 1.3;

/// A segment whose markers keep to their template within this σ (mm) is not
/// warned about, whatever the ratio (noise-free data have ratios of round-off).
pub const DEFORMATION_MIN_MM: f64 = 0.05;

/// Warnings for segments whose markers do not move as one rigid body: σ about
/// their template well above the median over the segments (see
/// [`DEFORMATION_RATIO_WARN`]). Skin artefact that moves with the motion biases
/// every joint fitted in such a segment's frame, and neither resampling nor
/// noise injection can see it, so the confidence regions do not include it.
fn deformation_warnings(frames: &BTreeMap<SegmentId, SegmentFrames>) -> Vec<String> {
    let sds: Vec<(SegmentId, f64)> = frames
        .iter()
        .map(|(s, sf)| (*s, segment_noise_sd(sf)))
        .filter(|(_, sd)| sd.is_finite())
        .collect();
    let mut sorted: Vec<f64> = sds.iter().map(|(_, sd)| *sd).collect();
    sorted.sort_by(f64::total_cmp);
    let Some(&median) = sorted.get(sorted.len() / 2) else {
        return Vec::new();
    };
    if median <= 0.0 {
        return Vec::new();
    }
    sds.iter()
        .filter(|(_, sd)| *sd > DEFORMATION_RATIO_WARN * median && *sd > DEFORMATION_MIN_MM)
        .map(|(seg, sd)| {
            let joints: Vec<String> = JointId::all()
                .into_iter()
                .filter(|j| j.parent() == *seg)
                .map(joint_name)
                .collect();
            format!(
                "segment {seg}: its markers move relative to one another by σ {sd:.2} mm, {:.1} times the \
                 {median:.2} mm of the trial's other segments (skin artefact, or a loose marker). The joints \
                 fitted in its frame ({}) may carry a bias of that order, which their confidence regions do \
                 not include",
                sd / median,
                joints.join(", ")
            )
        })
        .collect()
}

/// σ per coordinate of a segment's markers about its template: the template
/// fit's RMS distance r over m markers leaves 3m − 6 degrees of freedom, so
/// σ² = r² · m / (3m − 6).
fn segment_noise_sd(sf: &SegmentFrames) -> f64 {
    let m = sf.reference.len() as f64;
    sf.rms_mm * (m / (3.0 * m - 6.0)).sqrt()
}

fn splitmix(x: u64) -> u64 {
    crate::experiments::splitmix64(x)
}

/// Calibrates the hand model from one trial in which every DoF moves.
///
/// # Errors
/// - [`ErrorKind::UnknownMarker`] listing every protocol marker missing from
///   the file, with the closest labels present;
/// - [`ErrorKind::Fit`] when a segment's frame cannot be built (collinear
///   markers, too few frames, undefined at frame 0) or a joint's fit refuses
///   its data; the message names the file, the joint and the markers.
pub fn calibrate(
    data: &MarkerData,
    protocol: &Protocol,
    opts: &CalibrationOptions,
) -> Result<ModelJson, Error> {
    calibrate_full(data, protocol, opts).map(|c| c.model)
}

/// [`calibrate`], with the residual series of every fit as well (for the report).
///
/// # Errors
/// As [`calibrate`]. A bootstrap replicate that fails is counted in
/// [`crate::uncertainty::BootstrapInfo::succeeded`], never an error.
pub fn calibrate_full(
    data: &MarkerData,
    protocol: &Protocol,
    opts: &CalibrationOptions,
) -> Result<Calibration, Error> {
    let missing: Vec<String> = protocol
        .all_labels()
        .into_iter()
        .filter(|l| data.marker_index(l).is_none())
        .collect();
    if !missing.is_empty() {
        return Err(trial::missing_labels(
            data,
            &missing,
            protocol.all_labels().len(),
            "the protocol's",
        ));
    }
    let mut c = Calib {
        data,
        protocol,
        opts,
        frames: BTreeMap::new(),
        pose0: BTreeMap::new(),
        windows: BTreeMap::new(),
        warnings: data
            .warnings
            .iter()
            .map(|w| format!("{}: {w}", data.source))
            .collect(),
        replicate: false,
        starts: None,
        record: Default::default(),
    };
    c.track()?;
    c.warnings.extend(deformation_warnings(&c.frames));
    let Solution {
        mut solved,
        warnings: solve_warnings,
        extras,
    } = solve(&c)?;
    c.warnings.extend(solve_warnings);
    let (bootstrap, confidence) = if opts.bootstrap > 0 {
        let (info, conf, w) = run_bootstrap(&c, &solved, &extras);
        c.warnings.extend(w);
        (Some(info), conf)
    } else {
        (None, BTreeMap::new())
    };
    let mut checks: BTreeMap<JointId, Vec<RomCheck>> = BTreeMap::new();
    for e in &extras {
        if let Some(w) = &e.check.warning {
            c.warnings.push(w.clone());
        }
        checks
            .entry(e.residual.joint)
            .or_default()
            .push(e.check.clone());
    }

    // The model file.
    let mut joints = BTreeMap::new();
    for j in JointId::all() {
        let Some(s) = solved.remove(&j) else {
            unreachable!("the chain solves every joint")
        };
        let parent = c.pose0(j.parent());
        let to_parent =
            |v: &Unit<Vector3<f64>>| vec3(&(parent.rotation.inverse() * v.into_inner()));
        // A proper frame even when the abduction axis is not exactly orthogonal to flexion.
        let y = match s.abduction {
            Some(a) => Unit::new_normalize(orthogonal(&a, &s.flexion)),
            None => Unit::new_normalize(orthogonal(&s.distal, &s.flexion)),
        };
        let z = s.flexion.cross(&y);
        joints.insert(
            j.id(),
            JointJson {
                center: xyz(&s.center),
                axes: AxesJson {
                    flexion: vec3(&s.flexion),
                    abduction: s.abduction.map(|a| vec3(&a)),
                },
                parent: j.parent().id(),
                child: j.child().id(),
                center_in_parent: xyz(&parent.inverse_transform_point(&s.center)),
                axes_in_parent: AxesJson {
                    flexion: to_parent(&s.flexion),
                    abduction: s.abduction.map(|a| to_parent(&a)),
                },
                functional_frame: Some(FrameJson {
                    origin: xyz(&s.center),
                    x: vec3(&s.flexion),
                    y: vec3(&y),
                    z: vec3(&z),
                }),
                quality: Some(Value::Array(s.quality)),
                confidence: confidence.get(&j).cloned(),
                rom_check: checks.remove(&j).unwrap_or_default(),
            },
        );
    }
    let mut segments = BTreeMap::new();
    for seg in SegmentId::all() {
        let labels = protocol.labels(seg);
        let seg_json = if let Some(sf) = c.frames.get(&seg) {
            let pose = c.pose0(seg);
            let r = pose.rotation.to_rotation_matrix();
            SegmentJson {
                markers: labels
                    .iter()
                    .cloned()
                    .zip(sf.reference.iter().map(xyz))
                    .collect(),
                lab_from_segment: Some(FrameJson {
                    origin: xyz(&Point3::from(pose.translation.vector)),
                    x: vec3(&r.matrix().column(0).into_owned()),
                    y: vec3(&r.matrix().column(1).into_owned()),
                    z: vec3(&r.matrix().column(2).into_owned()),
                }),
            }
        } else {
            // A one-marker segment: its marker in its parent's frame at frame 0.
            let parent = match seg {
                SegmentId::ThumbDp => SegmentId::ThumbPp,
                SegmentId::Dp(f) => SegmentId::Mp(f),
                _ => continue,
            };
            let pose = c.pose0(parent);
            let at0 = c.markers0(seg);
            SegmentJson {
                markers: labels
                    .iter()
                    .cloned()
                    .zip(at0.iter().map(|p| xyz(&pose.inverse_transform_point(p))))
                    .collect(),
                lab_from_segment: None,
            }
        };
        segments.insert(seg.id(), seg_json);
    }
    let mut warnings = Vec::new();
    for w in c.warnings {
        if !warnings.contains(&w) {
            warnings.push(w);
        }
    }
    let model = ModelJson {
        handkin_version: env!("CARGO_PKG_VERSION").to_string(),
        side: protocol.side,
        method: opts.method.name().to_string(),
        protocol: protocol.name.clone(),
        reference_frame: 0,
        segments,
        joints,
        bootstrap,
        warnings,
    };
    Ok(Calibration {
        model,
        residuals: extras.into_iter().map(|e| e.residual).collect(),
        rate_hz: data.rate_hz,
        first_frame: data.first_frame,
    })
}
