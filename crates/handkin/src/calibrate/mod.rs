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
//!      IP (the distal marker in the proximal phalanx TCS);
//!    - two axes: each 2-DoF joint's (the wrist, the thumb's TM, each
//!      finger's MCP), from the relative rotations of its two tracked
//!      segments (the universal-joint model, [`handkin_fit::fit_two_axis`]).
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
//!
//! # Where each stage lives
//! This module holds the options, the public results, the calibration's entry
//! points ([`calibrate`], [`calibrate_full`]) and the writing of the model
//! file; each stage has its own file, in the order they run:
//! 1. `reference.rs`: tracking of the segments, their reference pose at
//!    frame 0 over the reference window, relative rotations, and the carrying
//!    of points and directions across a joint by all frames;
//! 2. `centres.rs`: the 2-DoF joints' centres;
//! 3. `two_axis.rs`: the 2-DoF joints' two axes, labelled flexion and abduction;
//! 4. `hinges.rs`: the hinges' axes, free, from the rotations, or parallel to
//!    the proximal hinge;
//! 5. `chain.rs`: the fits run in order and the chain of Fig. 6 built from them;
//! 6. `bootstrap.rs`: the confidence regions (block bootstrap and
//!    noise-injection bias), when asked for;
//! 7. [`plausibility`]: the ranges of motion read from the fitted model and
//!    smoothed in time (used by the fits above), and the checks of the
//!    finished model: centres that lie beyond their segments, segments
//!    whose markers are not rigid.

pub mod anthropometry;
mod bootstrap;
mod centres;
mod chain;
mod chain_fit;
mod chain_priors;
mod chain_start;
mod hinges;
pub mod plausibility;
mod reference;
mod two_axis;

pub use hinges::FREE_ARC_MIN;
pub use reference::{DEFORMATION_MIN_MM, DEFORMATION_RATIO_WARN, REFERENCE_WINDOWS_S};
pub use two_axis::{MISFIT_MIN_DEG, MISFIT_RATIO};

use std::collections::BTreeMap;
use std::fmt;
use std::str::FromStr;

use handkin_fit::{
    AxisMethod, CenterMethod, DEFAULT_SEED, EsOptions, SegmentFrames, Trajectories,
    express_in_segment,
};
use handkin_io::MarkerData;
use nalgebra::{Isometry3, Point3, Unit, UnitQuaternion, Vector3};
use serde_json::Value;

use crate::error::Error;
use crate::gate::{RomCheck, Targets};
use crate::model::{AxesJson, FrameJson, JointId, JointJson, ModelJson, SegmentId, SegmentJson};
use crate::protocol::Protocol;
use crate::trial;

use bootstrap::run_bootstrap;
use chain::{Solution, solve};
use reference::{deformation_warnings, smoothed_at_start};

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
    /// The whole hand as one kinematic chain, fitted to every marker of
    /// every frame at once (`chain_fit.rs`); it serves marker sets with one
    /// or two markers on a segment. Where every segment has a technical
    /// frame it starts from the geometric hierarchical calibration.
    Chain,
}

impl CalMethod {
    /// The paper's three estimators, which the hierarchical calibration runs
    /// joint by joint (the experiments compare these).
    pub const ALL: [CalMethod; 3] = [Self::Esm, Self::Cfs, Self::Geometric];

    /// Every method a user may ask for.
    pub const EVERY: [CalMethod; 4] = [Self::Esm, Self::Cfs, Self::Geometric, Self::Chain];

    /// The lowercase name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Esm => "esm",
            Self::Cfs => "cfs",
            Self::Geometric => "geometric",
            Self::Chain => "chain",
        }
    }

    /// The centre estimator this method uses.
    pub fn center(self) -> CenterMethod {
        match self {
            Self::Esm => CenterMethod::Esm,
            Self::Cfs => CenterMethod::Cfs,
            Self::Geometric | Self::Chain => CenterMethod::Geometric,
        }
    }

    /// The axis estimator this method uses.
    pub fn axis(self) -> AxisMethod {
        match self {
            Self::Esm => AxisMethod::Esm,
            Self::Cfs => AxisMethod::Cfs,
            Self::Geometric | Self::Chain => AxisMethod::Geometric,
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
        Self::EVERY
            .into_iter()
            .find(|m| m.name().eq_ignore_ascii_case(s))
            .ok_or_else(|| format!("unknown method {s:?} (expected esm, cfs, geometric or chain)"))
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
    /// Low-pass the trial at this cut-off, Hz, before tracking and fitting
    /// ([`crate::filter::lowpass`]); the joints' zero at frame 0 is still
    /// estimated from the unfiltered trial, whose noise is white (DESIGN.md,
    /// "How is each joint's zero found?"). `None` (the default): no filter.
    pub lowpass_hz: Option<f64>,
    /// The angles' zero the model records ([`crate::zero`]): where the bones
    /// are in line (the default), or a frame of this trial.
    pub zero: crate::zero::ZeroRule,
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
            lowpass_hz: None,
            zero: crate::zero::ZeroRule::Functional,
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

/// Which hand a calibrated model's markers describe, read from its geometry
/// at the reference frame: with `d` the direction from the wrist (or the
/// dorsum's markers) to the finger MCP centres, `r` from the little
/// finger's MCP centre to the index finger's (towards the thumb) and `n`
/// from the MCP centres to the dorsum's markers (the markers sit on the
/// back of the hand, the joints beneath), `(d × r) · n` is positive on a
/// right hand and negative on a left one. `None` when the model lacks the
/// index or little MCP, the dorsum's markers, or the figure is within a
/// tenth of its scale of zero.
pub fn side_from_geometry(model: &ModelJson) -> Option<crate::model::Side> {
    let center = |id: &str| model.joints.get(id).map(|j| Vector3::from(j.center));
    let dorsum = model.segments.get("dorsum")?;
    let place = dorsum
        .lab_from_segment
        .as_ref()
        .map(crate::angles::frame_isometry)?;
    let markers: Vec<Vector3<f64>> = dorsum
        .markers
        .values()
        .map(|p| (place * Point3::from(*p)).coords)
        .collect();
    if markers.is_empty() {
        return None;
    }
    let dorsal_at = markers.iter().sum::<Vector3<f64>>() / markers.len() as f64;
    let (index, little) = (center("index_mcp")?, center("little_mcp")?);
    let mcps: Vec<Vector3<f64>> = ["index_mcp", "middle_mcp", "ring_mcp", "little_mcp"]
        .iter()
        .filter_map(|id| center(id))
        .collect();
    let mcp_mean = mcps.iter().sum::<Vector3<f64>>() / mcps.len() as f64;
    let proximal = center("wrist").unwrap_or(dorsal_at);
    let d = (mcp_mean - proximal).try_normalize(1e-9)?;
    let r = index - little;
    let r = (r - d * d.dot(&r)).try_normalize(1e-9)?;
    let n = dorsal_at - mcp_mean;
    let n = n - d * d.dot(&n) - r * r.dot(&n);
    let scale = (dorsal_at - mcp_mean).norm().max(1e-9);
    let figure = d.cross(&r).dot(&n) / scale;
    if figure.abs() < 0.1 {
        return None;
    }
    Some(if figure > 0.0 {
        crate::model::Side::Right
    } else {
        crate::model::Side::Left
    })
}

/// A joint's name as a person writes it: `index PIP`, `thumb TM`, `wrist`.
pub fn joint_name(j: JointId) -> String {
    match j.id().split_once('_') {
        Some((digit, joint)) => format!("{digit} {}", joint.to_uppercase()),
        None => j.id(),
    }
}

/// One calibration run, read by every stage: the trial, the protocol and the
/// options, and what tracking found (each segment's frames, reference pose and
/// window); the stages add their warnings here, and the axis fits record
/// where they ended.
struct Calib<'a> {
    /// The trial the segments are tracked in and the joints fitted to
    /// (low-passed when `opts.lowpass_hz` asks).
    data: &'a MarkerData,
    /// The trial before the low-pass (the same as `data` without one): the
    /// joints' zero at frame 0 is estimated from its white noise
    /// (`reference::start_value`).
    raw: &'a MarkerData,
    protocol: &'a Protocol,
    opts: &'a CalibrationOptions,
    frames: BTreeMap<SegmentId, SegmentFrames>,
    /// Each tracked segment's reference pose (frame 0), fitted over the
    /// reference window (`reference::reference_window`).
    pose0: BTreeMap<SegmentId, Isometry3<f64>>,
    /// Each tracked segment's reference window, frames.
    windows: BTreeMap<SegmentId, usize>,
    /// Each tracked child's rotation relative to its parent at frame 0,
    /// estimated from the joint's motion (`reference::start_value`), and the
    /// standard errors of its rotation vector's components, rad (a turn
    /// applied on the right).
    relative0: BTreeMap<SegmentId, (UnitQuaternion<f64>, Vector3<f64>)>,
    /// Each one-marker segment's markers in the parent's frame at frame 0,
    /// with their standard errors per coordinate, mm.
    marker0: BTreeMap<SegmentId, Vec<MarkerAtStart>>,
    warnings: Vec<String>,
    /// A bootstrap replicate: no residual series or gate checks.
    replicate: bool,
    /// Where each axis fit of the main calibration ended, in its parent's
    /// frame: the starts of the replicates' refits.
    starts: Option<&'a Starts>,
    /// The axis fits of this run, recorded for [`Calib::starts`].
    record: std::sync::Mutex<Starts>,
}

/// A one-marker segment's marker in its parent's frame at frame 0, and the
/// standard error of each coordinate, mm.
type MarkerAtStart = (Point3<f64>, Vector3<f64>);

/// Axis fits by joint and fit, in the parent's frame.
type Starts = BTreeMap<(JointId, String), (Point3<f64>, Unit<Vector3<f64>>)>;

fn xyz(p: &Point3<f64>) -> [f64; 3] {
    [p.x, p.y, p.z]
}

fn vec3(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

/// A pose as the model file writes a frame: origin, then the x, y, z axes.
fn frame_json(pose: &Isometry3<f64>) -> FrameJson {
    let r = pose.rotation.to_rotation_matrix();
    let m = r.matrix();
    FrameJson {
        origin: vec3(&pose.translation.vector),
        x: vec3(&m.column(0).into_owned()),
        y: vec3(&m.column(1).into_owned()),
        z: vec3(&m.column(2).into_owned()),
    }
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

impl Calib<'_> {
    fn source(&self) -> &str {
        &self.data.source
    }

    /// The joints whose fits use a segment's frame (those it is the parent
    /// or the child of), by name.
    fn carried_by(&self, seg: SegmentId) -> Vec<String> {
        JointId::all()
            .into_iter()
            .filter(|j| j.parent() == seg || j.child() == seg)
            .map(joint_name)
            .collect()
    }

    /// [`plausibility::rigid_warning`] for every tracked segment that the
    /// deformation warnings `deformed` (relative to the other segments, which
    /// give its `rigid_rms_mm` too) do not already name.
    fn rigidity_warnings(&self, deformed: &[String]) -> Vec<String> {
        self.frames
            .iter()
            .filter(|(seg, _)| {
                let named = format!("segment {seg}: ");
                !deformed.iter().any(|w| w.starts_with(&named))
            })
            .filter_map(|(seg, sf)| {
                let joints = self.carried_by(*seg);
                plausibility::rigid_warning(
                    &format!("segment {seg}"),
                    sf.rms_mm,
                    &format!(
                        "; the joints fitted with its frame ({}) inherit that error",
                        joints.join(", ")
                    ),
                )
            })
            .collect()
    }

    /// A joint's quality record of its two segments' rigidity: each tracked
    /// segment's `rigid_rms_mm`, the RMS distance of its markers from its
    /// rigid template over the trial.
    fn rigidity_quality(&self, j: JointId) -> Option<Value> {
        let mut q = serde_json::Map::new();
        for (role, seg) in [("parent", j.parent()), ("child", j.child())] {
            if let Some(sf) = self.frames.get(&seg) {
                q.insert(role.into(), Value::String(seg.id()));
                q.insert(format!("{role}_rigid_rms_mm"), serde_json::json!(sf.rms_mm));
            }
        }
        (!q.is_empty()).then(|| {
            q.insert("kind".into(), Value::String("rigidity".into()));
            Value::Object(q)
        })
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

    /// Markers of a segment in the lab at frame 0, from its template where it has one.
    fn markers0(&self, seg: SegmentId) -> Vec<Point3<f64>> {
        if let Some(sf) = self.frames.get(&seg) {
            let pose = self.pose0(seg);
            return sf.reference.iter().map(|p| pose * p).collect();
        }
        // A one-marker segment: its markers in the parent's frame at frame 0,
        // from the joint's motion; else smoothed over its parent's window.
        let parent = JointId::with_child(seg).map(JointId::parent);
        if let (Some(at0), Some(parent)) = (self.marker0.get(&seg), parent) {
            let pose = self.pose0(parent);
            return at0.iter().map(|(p, _)| pose * p).collect();
        }
        let window = parent
            .and_then(|p| self.windows.get(&p).copied())
            .unwrap_or(1);
        self.protocol
            .labels(seg)
            .iter()
            .filter_map(|l| self.data.marker_index(l))
            .filter_map(|i| smoothed_at_start(self.data.trajectory(i), window))
            .collect()
    }
}

/// Calibrates the hand model from one trial in which every DoF moves.
///
/// # Errors
/// - [`ErrorKind::Request`](crate::ErrorKind::Request) for a protocol this
///   calibration cannot serve, naming every segment and joint at fault
///   ([`Protocol::hierarchical_faults`]) with a hierarchical method, for
///   more than [`crate::uncertainty::MAX_REPLICATES`] bootstrap replicates,
///   and for a trial about 1000 times too small or large for a hand (wrong
///   units, [`trial::check_hand_scale`]);
/// - [`ErrorKind::UnknownMarker`](crate::ErrorKind::UnknownMarker) listing every protocol marker missing from
///   the file, with the closest labels present;
/// - [`ErrorKind::Fit`](crate::ErrorKind::Fit) when a segment's frame cannot be built (collinear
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
    if opts.bootstrap > crate::uncertainty::MAX_REPLICATES {
        return Err(Error::new(
            crate::error::ErrorKind::Request,
            format!(
                "{}: {} bootstrap replicates is above the cap of {}",
                data.source,
                opts.bootstrap,
                crate::uncertainty::MAX_REPLICATES
            ),
        ));
    }
    let segments: Vec<Vec<String>> = SegmentId::all()
        .into_iter()
        .map(|s| protocol.labels(s))
        .collect();
    trial::check_hand_scale(data, &segments)?;
    let filtered = match opts.lowpass_hz {
        Some(hz) => Some(crate::filter::lowpass(data, hz)?),
        None => None,
    };
    let fit = filtered.as_ref().unwrap_or(data);
    let mut cal = if opts.method == CalMethod::Chain {
        chain_fit::calibrate_chain(fit, protocol, opts)?
    } else {
        hierarchical(fit, data, protocol, opts)?
    };
    if let Some(side) = side_from_geometry(&cal.model)
        && side != protocol.side
    {
        let name = |s: crate::model::Side| match s {
            crate::model::Side::Right => "right",
            crate::model::Side::Left => "left",
        };
        let warning = format!(
            "{}: the markers are a {} hand's (the thumb's side of the fingers, seen from the dorsum's markers), \
             but the protocol says {}: every abduction sign is reversed; calibrate with side {} \
             (--side {})",
            data.source,
            name(side),
            name(protocol.side),
            name(side),
            name(side)
        );
        if !cal.model.warnings.contains(&warning) {
            cal.model.warnings.push(warning);
        }
    }
    let bad = cal.model.non_finite();
    if !bad.is_empty() {
        return Err(Error::new(
            crate::error::ErrorKind::Fit,
            format!(
                "{}: the calibration gave values that are not numbers at {}; no model is written \
                 (please report this file)",
                data.source,
                bad.join(", ")
            ),
        ));
    }
    cal.model.zero = Some(match opts.zero {
        crate::zero::ZeroRule::Functional => crate::zero::functional(&cal.model),
        crate::zero::ZeroRule::Frame(n) if n == cal.model.reference_frame => {
            crate::zero::reference(&cal.model)
        }
        crate::zero::ZeroRule::Frame(n) => {
            crate::zero::at_frame(&crate::angles::measure(&cal.model, data)?, n)?
        }
    });
    Ok(cal)
}

/// The hierarchical calibration (the paper's), after the checks of [`calibrate_full`].
fn hierarchical(
    data: &MarkerData,
    raw: &MarkerData,
    protocol: &Protocol,
    opts: &CalibrationOptions,
) -> Result<Calibration, Error> {
    // A sparse or partial marker set is the whole-chain method's, not ours.
    protocol.check_hierarchical(&data.source)?;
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
        raw,
        protocol,
        opts,
        frames: BTreeMap::new(),
        pose0: BTreeMap::new(),
        windows: BTreeMap::new(),
        relative0: BTreeMap::new(),
        marker0: BTreeMap::new(),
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
    let deformed = deformation_warnings(&c.frames);
    let not_rigid = c.rigidity_warnings(&deformed);
    c.warnings.extend(deformed);
    c.warnings.extend(not_rigid);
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
                quality: Some(Value::Array({
                    let mut q = s.quality;
                    q.extend(c.rigidity_quality(j));
                    q
                })),
                confidence: confidence.get(&j).cloned(),
                rom_check: checks.remove(&j).unwrap_or_default(),
                determined: None,
            },
        );
    }
    let mut segments = BTreeMap::new();
    for seg in SegmentId::all() {
        let labels = protocol.labels(seg);
        let seg_json = if let Some(sf) = c.frames.get(&seg) {
            let pose = c.pose0(seg);
            SegmentJson {
                markers: labels
                    .iter()
                    .cloned()
                    .zip(sf.reference.iter().map(xyz))
                    .collect(),
                lab_from_segment: Some(frame_json(&pose)),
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
    let mut model = ModelJson {
        handkin_version: env!("CARGO_PKG_VERSION").to_string(),
        side: protocol.side,
        method: opts.method.name().to_string(),
        protocol: protocol.name.clone(),
        reference_frame: 0,
        segments,
        joints,
        bootstrap,
        warnings: Vec::new(),
        chain: None,
        zero: None,
    };
    c.warnings
        .extend(plausibility::centre_reach_warnings(&model));
    c.warnings
        .extend(plausibility::axis_alignment_warnings(&model));
    c.warnings.extend(plausibility::scale_warnings(&model));
    model.warnings = crate::each_once(c.warnings);
    Ok(Calibration {
        model,
        residuals: extras.into_iter().map(|e| e.residual).collect(),
        rate_hz: data.rate_hz,
        first_frame: data.first_frame,
    })
}
