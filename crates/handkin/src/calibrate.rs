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
    EsOptions, SegmentFrames, Trajectories, express_in_segment, fit_axis, fit_center, fit_rigid,
    track_segment,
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
}

impl Default for CalibrationOptions {
    fn default() -> Self {
        Self {
            method: CalMethod::Esm,
            seed: DEFAULT_SEED,
            bootstrap: 0,
            targets: Targets::default(),
        }
    }
}

/// Flexion axes of one digit that differ by more than this (degrees) are reported as disagreeing.
pub const AXES_AGREE_DEG: f64 = 15.0;

/// Above this deviation (degrees) from the mean deviation a frame is not "flexion only".
pub const FLEXION_ONLY_DEG: f64 = 3.0;

/// A line in the lab.
#[derive(Debug, Clone, Copy)]
struct Line {
    point: Point3<f64>,
    dir: Unit<Vector3<f64>>,
}

impl Line {
    fn foot_of(&self, p: &Point3<f64>) -> Point3<f64> {
        self.point + self.dir.as_ref() * self.dir.dot(&(p - self.point))
    }
}

/// What one single-joint fit gives, mapped to the lab at frame 0, with its
/// residual series and gate check (not computed in bootstrap replicates).
enum Out {
    Center(Point3<f64>, CenterFit, Option<Extras>),
    Axis(Line, AxisFit, Option<Extras>),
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
            Out::Axis(..) => unreachable!("a centre job gave an axis"),
        }
    }

    /// The axis, with the extras moved into `sink`.
    fn axis(self, sink: &mut Vec<Extras>) -> (Line, AxisFit) {
        match self {
            Out::Axis(l, f, e) => {
                sink.extend(e);
                (l, f)
            }
            Out::Center(..) => unreachable!("an axis job gave a centre"),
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
}

struct Calib<'a> {
    data: &'a MarkerData,
    protocol: &'a Protocol,
    opts: &'a CalibrationOptions,
    frames: BTreeMap<SegmentId, SegmentFrames>,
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
        self.frames[&seg].lab_from_segment[0].unwrap_or_else(Isometry3::identity)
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
        let opts = CenterOptions {
            method: self.opts.method.center(),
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
        let mut warnings = Vec::new();
        let parent = joint.parent();
        let key = (joint, what.to_string());
        let opts = AxisOptions {
            method: self.opts.method.axis(),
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
        let pose = self.pose0(parent);
        let line = Line {
            point: pose * fit.point,
            dir: Unit::new_normalize(pose.rotation * fit.direction.into_inner()),
        };
        let extras = (!self.replicate).then(|| self.axis_extras(joint, t, &fit, what));
        Ok((Out::Axis(line, fit, extras), warnings))
    }

    /// Refits a one-marker hinge with its axis held parallel to `dir` (lab, frame 0):
    /// the marker's samples, in the parent's frame, are projected onto the plane
    /// normal to that direction, so that the fit has only the point to find.
    fn refit_parallel(
        &self,
        joint: JointId,
        dir: &Unit<Vector3<f64>>,
        what: &str,
    ) -> Result<((Line, AxisFit), Vec<String>), Error> {
        let t = self.local(joint.child(), joint.parent())?;
        let d = self.pose0(joint.parent()).rotation.inverse() * dir.into_inner();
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
                    .map(|p| p.map(|p| p - d * (d.dot(&p.coords) - mean_h)))
                    .collect()
            })
            .collect();
        let flat = Trajectories::new(t.labels().to_vec(), samples)
            .map_err(|e| Error::fit(self.source(), e))?;
        let (out, w) = self.axis(joint, &flat, what)?;
        // The free fit's residuals and gate check stand for the joint.
        Ok((out.axis(&mut Vec::new()), w))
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
        self.protocol
            .labels(seg)
            .iter()
            .filter_map(|l| self.data.marker_index(l))
            .filter_map(|i| self.data.trajectory(i).first().copied().flatten())
            .collect()
    }
}

/// The rotation vectors of the child relative to the parent, from the first
/// frame where both are defined, in the parent's frame.
fn relative_rotations(parent: &SegmentFrames, child: &SegmentFrames) -> Vec<Option<Vector3<f64>>> {
    let rel: Vec<Option<UnitQuaternion<f64>>> = parent
        .lab_from_segment
        .iter()
        .zip(&child.lab_from_segment)
        .map(|(p, c)| match (p, c) {
            (Some(p), Some(c)) => Some(p.rotation.inverse() * c.rotation),
            _ => None,
        })
        .collect();
    let Some(r0) = rel.iter().flatten().next().copied() else {
        return vec![None; rel.len()];
    };
    rel.iter()
        .map(|r| r.map(|r| (r * r0.inverse()).scaled_axis()))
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
    let omegas = relative_rotations(parent, child);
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

/// The frames of a 2-DoF joint's motion that are flexion without deviation,
/// found from the relative rotations alone.
///
/// The rotation of the child relative to the parent, from the reference
/// frame, is taken as a rotation vector in every frame. Their principal
/// directions give the flexion (largest spread) and deviation (second)
/// directions. Frames whose deviation component is within [`FLEXION_ONLY_DEG`]
/// of its median are candidates; of those, the ones within three robust
/// standard deviations (1.4826 × their median absolute deviation) are flexion only. Returns the mask and
/// the principal flexion direction (in the parent's frame).
pub fn flexion_frames(
    parent: &SegmentFrames,
    child: &SegmentFrames,
) -> (Vec<bool>, Option<Vector3<f64>>) {
    let omegas = relative_rotations(parent, child);
    if omegas.iter().all(Option::is_none) {
        return (vec![false; omegas.len()], None);
    }
    let [e1, e2, _] = principal_rotation_directions(&omegas);
    let mut dev: Vec<f64> = omegas.iter().flatten().map(|w| w.dot(&e2)).collect();
    dev.sort_by(f64::total_cmp);
    let median = dev.get(dev.len() / 2).copied().unwrap_or(0.0);
    // Within FLEXION_ONLY_DEG of the median are the candidates; their own robust
    // spread (1.4826 × median absolute deviation) is the noise of the rotation
    // estimates, and three of it is the final tolerance, so that noise-free
    // data keep only the frames with no deviation at all.
    let wide = FLEXION_ONLY_DEG.to_radians();
    let mut near: Vec<f64> = dev
        .iter()
        .map(|d| (d - median).abs())
        .filter(|d| *d <= wide)
        .collect();
    near.sort_by(f64::total_cmp);
    let mad = near.get(near.len() / 2).copied().unwrap_or(0.0);
    let tol = (3.0 * 1.4826 * mad).clamp(1e-9, wide);
    let mask = omegas
        .iter()
        .map(|w| w.is_some_and(|w| (w.dot(&e2) - median).abs() <= tol))
        .collect();
    (mask, Some(e1))
}

fn mask_frames(t: &Trajectories, keep: &[bool]) -> Result<Trajectories, handkin_fit::FitError> {
    let samples = t
        .samples()
        .iter()
        .map(|s| {
            s.iter()
                .zip(keep)
                .map(|(p, k)| if *k { *p } else { None })
                .collect()
        })
        .collect();
    Trajectories::new(t.labels().to_vec(), samples)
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

/// The fits and the chain (Fig. 6) on the tracked segments of `c`.
fn solve(c: &Calib) -> Result<Solution, Error> {
    let mut warnings: Vec<String> = Vec::new();
    // The wrist's flexion axis is fitted over the frames of flexion without deviation.
    let (mask, principal) = flexion_frames(
        &c.frames[&SegmentId::Forearm],
        &c.frames[&SegmentId::Dorsum],
    );
    let kept = mask.iter().filter(|k| **k).count();
    let dorsum_local = c.local(SegmentId::Dorsum, SegmentId::Forearm)?;
    let masked = mask_frames(&dorsum_local, &mask).map_err(|e| Error::fit(c.source(), e))?;

    // Every single-joint fit is independent of the others: run them in parallel,
    // in a fixed order, so that the model and its warnings do not depend on the threads.
    let mut jobs = vec![Job::Center(JointId::Wrist), Job::Center(JointId::ThumbTm)];
    for f in Finger::ALL {
        jobs.push(Job::Center(JointId::Mcp(f)));
        jobs.push(Job::Axis(
            JointId::Pip(f),
            c.local(SegmentId::Mp(f), SegmentId::Pp(f))?,
            "axis",
        ));
        jobs.push(Job::Axis(
            JointId::Dip(f),
            c.local(SegmentId::Dp(f), SegmentId::Mp(f))?,
            "axis",
        ));
    }
    jobs.push(Job::Axis(
        JointId::ThumbMcp,
        c.local(SegmentId::ThumbPp, SegmentId::ThumbMc)?,
        "axis",
    ));
    jobs.push(Job::Axis(
        JointId::ThumbIp,
        c.local(SegmentId::ThumbDp, SegmentId::ThumbPp)?,
        "axis",
    ));
    jobs.push(Job::Axis(JointId::Wrist, masked, "flexion axis"));
    let mut results: Vec<Result<(Out, Vec<String>), Error>> = jobs
        .par_iter()
        .map(|job| match job {
            Job::Center(j) => c.center(*j),
            Job::Axis(j, t, what) => c.axis(*j, t, what),
        })
        .collect();
    let wrist_axis_result = results
        .pop()
        .unwrap_or_else(|| unreachable!("the wrist job is last"));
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
    let (tm_c, tm_fit) = next().center(&mut extras);
    let mut mcp = BTreeMap::new();
    let mut pip = BTreeMap::new();
    let mut dip = BTreeMap::new();
    for f in Finger::ALL {
        mcp.insert(f, next().center(&mut extras));
        pip.insert(f, next().axis(&mut extras));
        dip.insert(f, next().axis(&mut extras));
    }
    let (tmcp_line, tmcp_fit) = next().axis(&mut extras);
    let (ip_line, ip_fit) = next().axis(&mut extras);
    let (wrist_axis, wrist_axis_quality) = match wrist_axis_result
        .map(|(o, w)| (o.axis(&mut extras), w))
    {
        Ok(((line, fit), w)) => {
            warnings.extend(w);
            (
                line.dir,
                axis_quality(&fit, "flexion axis, flexion-only frames"),
            )
        }
        Err(e) => {
            let dir = principal.unwrap_or_else(Vector3::x);
            warnings.push(format!(
                "wrist flexion axis: no fit over the {kept} flexion-only frames ({e}); using the principal \
                 direction of the wrist's rotations instead"
            ));
            let pose = c.pose0(SegmentId::Forearm);
            (
                Unit::new_normalize(pose.rotation * dir),
                json!({"fit": "flexion axis", "kind": "principal rotation direction", "frames_used": kept}),
            )
        }
    };

    // A finger's flexion axes are nearly parallel (the planar finger behind Fig. 6). A DIP
    // axis far from its PIP axis means its single marker's arc did not fix its plane:
    // refit it parallel to the PIP axis. The thumb's IP likewise against its MCP.
    let mut constrained: BTreeMap<JointId, f64> = BTreeMap::new();
    for f in Finger::ALL {
        let (pip_line, _) = pip[&f];
        let apart = pip_line
            .dir
            .dot(&dip[&f].0.dir)
            .abs()
            .min(1.0)
            .acos()
            .to_degrees();
        if apart > AXES_AGREE_DEG {
            let joint = JointId::Dip(f);
            let (refit, w) =
                c.refit_parallel(joint, &pip_line.dir, "axis, parallel to the PIP axis")?;
            warnings.extend(w);
            warnings.push(format!(
                "{joint} axis: {apart:.1} deg from the PIP axis (above {AXES_AGREE_DEG} deg), so the single DIP \
                 marker's arc did not fix its plane; refitted parallel to the PIP axis (the planar finger). \
                 Widen the DIP range or add a DIP marker to fit it freely"
            ));
            constrained.insert(joint, apart);
            dip.insert(f, refit);
        }
    }
    // The thumb's reference direction: the thumb MCP's rotation axis from the
    // relative rotations of its two tracked segments (six markers), steadier than
    // any single arc. Without rotations, the MCP's own fitted axis.
    let thumb_ref = match flexion_frames(
        &c.frames[&SegmentId::ThumbMc],
        &c.frames[&SegmentId::ThumbPp],
    )
    .1
    {
        Some(e) if e.norm() > 0.0 => {
            let d = Unit::new_normalize(c.pose0(SegmentId::ThumbMc).rotation * e);
            if d.dot(&tmcp_line.dir) < 0.0 { -d } else { d }
        }
        _ => tmcp_line.dir,
    };
    let thumb_apart = thumb_ref
        .dot(&ip_line.dir)
        .abs()
        .min(1.0)
        .acos()
        .to_degrees();
    let (ip_line, ip_fit) = if thumb_apart > AXES_AGREE_DEG {
        let (refit, w) = c.refit_parallel(
            JointId::ThumbIp,
            &thumb_ref,
            "axis, parallel to the thumb MCP axis",
        )?;
        warnings.extend(w);
        warnings.push(format!(
            "thumb_ip axis: {thumb_apart:.1} deg from the thumb MCP's rotation axis (above {AXES_AGREE_DEG} deg), so \
             the single IP marker's arc did not fix its plane; refitted parallel to the thumb MCP axis. The TM and \
             MCP flexion axes take the IP axis's direction, as in the paper"
        ));
        constrained.insert(JointId::ThumbIp, thumb_apart);
        refit
    } else {
        (ip_line, ip_fit)
    };

    // The chain (Fig. 6), in the lab at frame 0.
    let mut solved: BTreeMap<JointId, Solved> = BTreeMap::new();
    let mcp_mean = centroid(&Finger::ALL.iter().map(|f| mcp[f].0).collect::<Vec<_>>());
    for f in Finger::ALL {
        let (mcp_c, ref mcp_fit) = mcp[&f];
        let (pip_line, ref pip_fit) = pip[&f];
        let (dip_line, ref dip_fit) = dip[&f];
        let pip_c = pip_line.foot_of(&mcp_c);
        let dip_c = dip_line.foot_of(&pip_c);
        let dip_dir = if dip_line.dir.dot(&pip_line.dir) < 0.0 {
            -dip_line.dir
        } else {
            dip_line.dir
        };
        let apart = pip_line
            .dir
            .dot(&dip_dir)
            .clamp(-1.0, 1.0)
            .acos()
            .to_degrees();
        let (mcp_dir, mcp_axis_note) = if apart <= AXES_AGREE_DEG {
            (
                Unit::new_normalize(pip_line.dir.into_inner() + dip_dir.into_inner()),
                "mean of the PIP and DIP axes",
            )
        } else {
            warnings.push(format!(
                "{} DIP axis is {apart:.1} deg from the PIP axis (above {AXES_AGREE_DEG} deg): a finger's flexion \
                 axes should be nearly parallel, so the single DIP marker's arc did not determine its plane; \
                 the MCP flexion axis uses the PIP axis alone. Widen the DIP range or add a DIP marker",
                f.name()
            ));
            (pip_line.dir, "the PIP axis (the DIP axis disagreed)")
        };
        let pp = c.markers0(SegmentId::Pp(f));
        let mp = c.markers0(SegmentId::Mp(f));
        let dp = c.markers0(SegmentId::Dp(f));
        let d_mcp = (pip_c - mcp_c).normalize();
        let d_pip = (dip_c - pip_c).normalize();
        let f_mcp = orient_flexion(
            mcp_dir,
            &d_mcp,
            &orthogonal(&(centroid(&pp) - mcp_c), &d_mcp),
        );
        let f_pip = orient_flexion(
            pip_line.dir,
            &d_pip,
            &orthogonal(&(centroid(&mp) - pip_c), &d_pip),
        );
        let f_dip = orient_flexion(
            dip_line.dir,
            &d_pip,
            &orthogonal(&(centroid(&dp) - dip_c), &d_pip),
        );
        let a_mcp = Unit::new_normalize(d_mcp.cross(&f_mcp));
        solved.insert(
            JointId::Mcp(f),
            Solved {
                center: mcp_c,
                flexion: f_mcp,
                abduction: Some(a_mcp),
                distal: d_mcp,
                quality: vec![
                    center_quality(mcp_fit, "center"),
                    json!({"flexion_axis": mcp_axis_note, "pip_dip_angle_deg": apart}),
                ],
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
                    json!({"center": "foot of the perpendicular from the PIP centre"}),
                ],
            },
        );
    }
    // The thumb.
    // The thumb MCP axis takes the IP axis's direction (the paper), and its point
    // from a fit of the proximal-phalanx markers with that direction held.
    let tmcp_axis = match c.refit_parallel(
        JointId::ThumbMcp,
        &ip_line.dir,
        "axis, parallel to the IP axis",
    ) {
        Ok(((line, _), w)) => {
            warnings.extend(w);
            Line {
                point: line.point,
                dir: ip_line.dir,
            }
        }
        Err(e) => {
            warnings.push(format!(
                "thumb_mcp axis: no fit with the IP axis's direction held ({e}); its free fit's point is used"
            ));
            Line {
                point: tmcp_line.point,
                dir: ip_line.dir,
            }
        }
    };
    let tmcp_c = tmcp_axis.foot_of(&tm_c);
    let ip_c = ip_line.foot_of(&tmcp_c);
    let d_tm = (tmcp_c - tm_c).normalize();
    let d_tmcp = (ip_c - tmcp_c).normalize();
    let mc = c.markers0(SegmentId::ThumbMc);
    let tpp = c.markers0(SegmentId::ThumbPp);
    let tdp = c.markers0(SegmentId::ThumbDp);
    let f_tm = orient_flexion(
        ip_line.dir,
        &d_tm,
        &orthogonal(&(centroid(&mc) - tm_c), &d_tm),
    );
    let f_tmcp = orient_flexion(
        ip_line.dir,
        &d_tmcp,
        &orthogonal(&(centroid(&tpp) - tmcp_c), &d_tmcp),
    );
    let f_ip = orient_flexion(
        ip_line.dir,
        &d_tmcp,
        &orthogonal(&(centroid(&tdp) - ip_c), &d_tmcp),
    );
    solved.insert(
        JointId::ThumbTm,
        Solved {
            center: tm_c,
            flexion: f_tm,
            abduction: Some(Unit::new_normalize(d_tm.cross(&f_tm))),
            distal: d_tm,
            quality: vec![
                center_quality(&tm_fit, "center"),
                json!({"flexion_axis": "the IP axis's direction"}),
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
                axis_quality(
                    &tmcp_fit,
                    "axis (its point; the direction is the IP axis's)",
                ),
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
                axis_quality(&ip_fit, "axis"),
                json!({"center": "foot of the perpendicular from the thumb MCP centre"}),
            ],
        },
    );
    // The wrist.
    let index_mcp = mcp[&Finger::Index].0;
    let d_wrist = (mcp_mean - wrist_c).normalize();
    let dorsum = c.markers0(SegmentId::Dorsum);
    let f_wrist = orient_flexion(
        wrist_axis,
        &d_wrist,
        &orthogonal(&(centroid(&dorsum) - wrist_c), &d_wrist),
    );
    let a_wrist = Unit::new_normalize((index_mcp - wrist_c).cross(&f_wrist));
    solved.insert(
        JointId::Wrist,
        Solved {
            center: wrist_c,
            flexion: f_wrist,
            abduction: Some(a_wrist),
            distal: d_wrist,
            quality: vec![center_quality(&wrist_fit, "center"), wrist_axis_quality],
        },
    );

    for (j, apart) in &constrained {
        if let Some(sv) = solved.get_mut(j) {
            sv.quality.push(json!({
                "axis": "refitted parallel to the proximal joint's axis",
                "free_fit_apart_deg": apart,
            }));
        }
    }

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
            for (seg, sf) in &c.frames {
                let pose0 = c.pose0(*seg);
                // The reference pose redrawn: the template at frame 0 with fresh
                // noise of the segment's own size (σ from its template fit).
                let sd = segment_noise_sd(sf);
                let moved: Vec<Option<Point3<f64>>> = sf
                    .reference
                    .iter()
                    .map(|m| Some(pose0 * (m + normal3(&mut rng) * sd)))
                    .collect();
                let redrawn = fit_rigid(&sf.reference, &moved).unwrap_or(pose0);
                let mut lab: Vec<Option<Isometry3<f64>>> =
                    idx.iter().map(|&i| sf.lab_from_segment[i]).collect();
                lab[0] = Some(redrawn);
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
        .filter(|(_, sd)| *sd > DEFORMATION_RATIO_WARN * median)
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
