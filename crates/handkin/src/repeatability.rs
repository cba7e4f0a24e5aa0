//! Repeatability of the calibrated joints over several trials of one subject
//! (Cerveri et al. 2005, "Real Movements" and Fig. 9).
//!
//! Each trial is calibrated on its own; the question is how much its joint
//! centres and axes move from one trial to the next. The answer needs the
//! estimates of all trials in one frame, and the lab will not do: the hand
//! lies somewhere different in every trial.
//!
//! # The common frame
//! A joint's centre and axes are taken in its *parent* segment's technical
//! frame (the model's `center_in_parent` and `axes_in_parent`), where the
//! hand's posture no longer matters. Those frames still differ a little
//! between trials (markers are re-applied, and the frame is built from
//! noisy marker positions), so each trial's frame is mapped onto the
//! reference trial's (the first model given): the parent's marker template of
//! trial `k` is fitted, label by label, onto the template of the reference
//! trial with [`handkin_fit::fit_rigid`], giving `T_k` (reference from
//! trial `k`; the identity for the reference itself). Then
//!
//! - centre: `c'_k = T_k · c_k`;
//! - axes: `a'_k = R_k · a_k`, with `R_k` the rotation of `T_k`.
//!
//! A trial whose parent template shares fewer than three labels with the
//! reference's, or whose shared markers are collinear, is left out of that
//! joint (see [`JointRepeatability::n`] and [`Repeatability::notes`]).
//!
//! # The measures
//! With `n` aligned estimates of one joint:
//!
//! - **centre, principal SDs** ([`JointRepeatability::center_principal_sd_mm`]):
//!   the square roots of the eigenvalues of the centres' covariance
//!   `Σ (c'_k − c̄)(c'_k − c̄)ᵀ / n`, largest first, mm: the spread along each
//!   principal direction of the cloud of centres;
//! - **centre, RMS distance** ([`JointRepeatability::center_sd_mm`]): the
//!   root mean square distance of the centres from their mean, mm. With the
//!   same `1/n` normalisation it is the square root of the sum of the three
//!   principal variances;
//! - **axis, RMS angle** ([`AxisSpread::sd_deg`]): each axis is first turned
//!   to point the same way as the reference trial's (an axis and its
//!   opposite are one line), the unit mean of the aligned axes is taken,
//!   and the spread is the root mean square angle of the axes from that
//!   mean, degrees. Flexion for every joint, abduction for the 2-DoF ones.
//!
//! All use `1/n`, not `1/(n − 1)`: they describe the trials at hand. With
//! few trials they understate the spread a new trial would show, and `n`
//! centres span at most `n − 1` dimensions: with two trials the second and
//! third principal SDs are zero, with three the third.
//!
//! # Trials, windows, simulations
//! - [`calibrate_trials`] calibrates real trials in parallel (each failure
//!   kept with its trial's name) for [`repeatability`].
//! - [`windows`] measures one centre over contiguous time windows of one
//!   trial, when there is only one: each window is fitted as
//!   [`crate::joint::fit_center_in`] fits a whole trial, and the windows'
//!   proximal frames are aligned by their templates exactly as trials' are.
//!   Windows share the marker placement and the session, so their spread is
//!   a floor for the spread between sessions.
//! - [`simulated`] runs the measurement on `n` trials of the virtual hand
//!   ([`crate::virtual_hand`]) that differ only in the seed of their noise.
//!   Real trials differ in more (the motion, the markers' placement, the
//!   artefact), so these spreads are a floor rather than a prediction. The
//!   paper's Fig. 9 on the virtual hand, with trials whose motion and
//!   artefact differ too, is [`crate::experiments::fig9`].
//!
//! # Repeatability is not accuracy
//! A small spread says that the method gives the same answer from trial to
//! trial, not that the answer is right: a bias common to every trial (a soft
//! tissue artefact that repeats with the motion, a marker placed off the
//! bone the same way each time, a method's systematic error) is invisible
//! here. The paper measures repeatability on real hands for this reason:
//! accuracy would need the bones themselves (pins, radiographs), and is
//! measured only on simulated data, where the truth is known. There,
//! [`accuracy`] carries the true model into the common frame as it carries
//! every trial, and gives each joint's RMS error and bias beside its spread;
//! for the centre, `rms_error² = bias² + spread²`.

use std::collections::BTreeMap;

use handkin_fit::fit_rigid;
use nalgebra::{Isometry3, Matrix3, Point3, SymmetricEigen, Vector3};

use rayon::prelude::*;

use crate::calibrate::{CalibrationOptions, calibrate};
use crate::error::{Error, ErrorKind};
use crate::joint::{JointCenter, fit_center_in};
use crate::model::{JointId, ModelJson, SegmentJson};
use crate::protocol::Protocol;
use crate::trial;
use crate::virtual_hand::{SimOptions, VirtualHand, simulate};
use handkin_fit::{CenterOptions, MIN_FRAMES};
use handkin_io::MarkerData;

/// One trial's estimate of one joint, in the common frame.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialEstimate {
    /// Index of the trial in the models given to [`repeatability`].
    pub trial: usize,
    /// The trial's name (its file).
    pub name: String,
    /// The joint's id.
    pub joint: String,
    /// The centre in the reference trial's parent frame, mm.
    pub center: [f64; 3],
    /// The flexion axis, unit, as the trial gave it (not sign-aligned).
    pub flexion: [f64; 3],
    /// The abduction axis, unit (2-DoF joints).
    pub abduction: Option<[f64; 3]>,
}

/// The spread of one axis over the trials.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisSpread {
    /// The unit mean axis, sign-aligned to the reference trial's.
    pub mean: [f64; 3],
    /// Root mean square angle of the axes from the mean, degrees.
    pub sd_deg: f64,
    /// The largest angle of one axis from the mean, degrees.
    pub max_deg: f64,
    /// How many trials gave this axis.
    pub n: usize,
}

/// The repeatability of one joint.
#[derive(Debug, Clone, PartialEq)]
pub struct JointRepeatability {
    /// The joint's id.
    pub joint: String,
    /// The parent segment's id: the frame of every number here.
    pub parent: String,
    /// Number of trials used.
    pub n: usize,
    /// The mean centre in the reference trial's parent frame, mm.
    pub mean_center: [f64; 3],
    /// SD of the centres along each principal direction, largest first, mm.
    pub center_principal_sd_mm: [f64; 3],
    /// The principal directions, unit, in the same order.
    pub center_principal_dirs: [[f64; 3]; 3],
    /// RMS distance of the centres from their mean, mm.
    pub center_sd_mm: f64,
    /// The flexion axis's spread.
    pub flexion: AxisSpread,
    /// The abduction axis's spread (2-DoF joints).
    pub abduction: Option<AxisSpread>,
}

/// The repeatability of every joint over several trials.
#[derive(Debug, Clone, PartialEq)]
pub struct Repeatability {
    /// The trials' names, in the order given; the first is the reference.
    pub trials: Vec<String>,
    /// Every joint with at least two aligned estimates, in [`JointId::all`] order
    /// (joints with other ids follow, by id).
    pub joints: Vec<JointRepeatability>,
    /// Every estimate in the common frame, by trial then joint.
    pub estimates: Vec<TrialEstimate>,
    /// Trials left out of a joint, and joints left out, one sentence each.
    pub notes: Vec<String>,
}

impl Repeatability {
    /// The joint with this id.
    pub fn joint(&self, id: &str) -> Option<&JointRepeatability> {
        self.joints.iter().find(|j| j.joint == id)
    }
}

/// The spread of a cloud of centres (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CenterSpread {
    /// How many centres.
    pub n: usize,
    /// Their mean, mm.
    pub mean: [f64; 3],
    /// SD along each principal direction, largest first, mm.
    pub principal_sd_mm: [f64; 3],
    /// The principal directions, unit, in the same order.
    pub principal_dirs: [[f64; 3]; 3],
    /// RMS distance from the mean, mm.
    pub sd_mm: f64,
}

/// The spread of `centers` with the `1/n` normalisation of the module docs.
/// NaN everywhere for an empty slice.
pub fn center_spread(centers: &[Vector3<f64>]) -> CenterSpread {
    let n = centers.len() as f64;
    let mean = centers.iter().sum::<Vector3<f64>>() / n;
    let mut cov = Matrix3::zeros();
    for c in centers {
        let d = c - mean;
        cov += d * d.transpose();
    }
    cov /= n;
    let eig = SymmetricEigen::new(cov);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let principal_sd_mm = order.map(|i| eig.eigenvalues[i].max(0.0).sqrt());
    let principal_dirs = order.map(|i| {
        let v = eig.eigenvectors.column(i);
        [v[0], v[1], v[2]]
    });
    let sd_mm = (centers
        .iter()
        .map(|c| (c - mean).norm_squared())
        .sum::<f64>()
        / n)
        .sqrt();
    CenterSpread {
        n: centers.len(),
        mean: mean.into(),
        principal_sd_mm,
        principal_dirs,
        sd_mm,
    }
}

/// `T_k`: the rigid motion that carries trial `k`'s template of a segment onto
/// the reference's, matched by label.
fn align(k: &SegmentJson, reference: &SegmentJson) -> Option<Isometry3<f64>> {
    let (a, b): (Vec<Point3<f64>>, Vec<Option<Point3<f64>>>) = k
        .markers
        .iter()
        .filter_map(|(label, p)| {
            reference
                .markers
                .get(label)
                .map(|q| (Point3::from(*p), Some(Point3::from(*q))))
        })
        .unzip();
    fit_rigid(&a, &b)
}

fn unit(v: Vector3<f64>) -> Option<Vector3<f64>> {
    let n = v.norm();
    (n.is_finite() && n > 0.0).then(|| v / n)
}

fn axis_spread(axes: &[Vector3<f64>]) -> Option<AxisSpread> {
    let first = *axes.first()?;
    let aligned: Vec<Vector3<f64>> = axes
        .iter()
        .map(|a| if a.dot(&first) < 0.0 { -a } else { *a })
        .collect();
    let mean = unit(aligned.iter().sum::<Vector3<f64>>())?;
    let angles: Vec<f64> = aligned
        .iter()
        // atan2 of |a × m| and a · m keeps precision at small angles, where acos does not.
        .map(|a| a.cross(&mean).norm().atan2(a.dot(&mean)).to_degrees())
        .collect();
    let n = angles.len() as f64;
    Some(AxisSpread {
        mean: mean.into(),
        sd_deg: (angles.iter().map(|x| x * x).sum::<f64>() / n).sqrt(),
        max_deg: angles.iter().fold(0.0, |m, &x| f64::max(m, x)),
        n: angles.len(),
    })
}

/// The spread of every joint's centre and axes over `models`, each named
/// (by its file), the first being the reference (see the module docs).
///
/// Errors with fewer than two models, or when they are not all of one side
/// (a left hand's frames are mirror images of a right hand's).
pub fn repeatability(models: &[(String, ModelJson)]) -> Result<Repeatability, Error> {
    if models.len() < 2 {
        return Err(Error::new(
            ErrorKind::Request,
            format!(
                "repeatability needs at least two trials, got {}",
                models.len()
            ),
        ));
    }
    let (ref_name, reference) = &models[0];
    if let Some((name, _)) = models.iter().find(|(_, m)| m.side != reference.side) {
        return Err(Error::new(
            ErrorKind::Request,
            format!("{name} is not of the same hand as {ref_name}"),
        ));
    }
    let mut ids: Vec<String> = JointId::all()
        .iter()
        .map(|j| j.id())
        .filter(|id| reference.joints.contains_key(id))
        .collect();
    for id in reference.joints.keys() {
        if !ids.contains(id) {
            ids.push(id.clone());
        }
    }

    let mut notes = Vec::new();
    // Per joint, the aligned estimates.
    let mut per_joint: BTreeMap<&str, Vec<TrialEstimate>> = BTreeMap::new();
    for (k, (name, model)) in models.iter().enumerate() {
        // One alignment per parent segment of this trial.
        let mut transforms: BTreeMap<&str, Option<Isometry3<f64>>> = BTreeMap::new();
        for id in &ids {
            let parent = &reference.joints[id].parent;
            let Some(joint) = model.joints.get(id) else {
                notes.push(format!("{name}: no joint {id}; left out of {id}"));
                continue;
            };
            if &joint.parent != parent {
                notes.push(format!(
                    "{name}: joint {id} has parent {} where {ref_name} has {parent}; left out of {id}",
                    joint.parent
                ));
                continue;
            }
            let t = *transforms.entry(parent.as_str()).or_insert_with(|| {
                if k == 0 {
                    return Some(Isometry3::identity());
                }
                match (model.segments.get(parent), reference.segments.get(parent)) {
                    (Some(a), Some(b)) => align(a, b),
                    _ => None,
                }
            });
            let Some(t) = t else {
                notes.push(format!(
                    "{name}: its {parent} template cannot be aligned to {ref_name}'s \
                     (fewer than three shared markers, or collinear); left out of {id}"
                ));
                continue;
            };
            let c = t * Point3::from(joint.center_in_parent);
            let Some(f) = unit(t.rotation * Vector3::from(joint.axes_in_parent.flexion)) else {
                notes.push(format!(
                    "{name}: joint {id} has no flexion direction; left out"
                ));
                continue;
            };
            let ab = joint
                .axes_in_parent
                .abduction
                .and_then(|a| unit(t.rotation * Vector3::from(a)));
            per_joint.entry(id).or_default().push(TrialEstimate {
                trial: k,
                name: name.clone(),
                joint: id.clone(),
                center: c.coords.into(),
                flexion: f.into(),
                abduction: ab.map(Into::into),
            });
        }
    }

    let mut joints = Vec::new();
    for id in &ids {
        let est = per_joint.get(id.as_str()).map(Vec::as_slice).unwrap_or(&[]);
        if est.len() < 2 {
            notes.push(format!(
                "joint {id}: only {} aligned estimate(s); no spread",
                est.len()
            ));
            continue;
        }
        let centers: Vec<Vector3<f64>> = est.iter().map(|e| Vector3::from(e.center)).collect();
        let spread = center_spread(&centers);
        let flex: Vec<Vector3<f64>> = est.iter().map(|e| Vector3::from(e.flexion)).collect();
        let abd: Vec<Vector3<f64>> = est
            .iter()
            .filter_map(|e| e.abduction.map(Vector3::from))
            .collect();
        let Some(flexion) = axis_spread(&flex) else {
            notes.push(format!(
                "joint {id}: the flexion axes cancel out; no spread"
            ));
            continue;
        };
        let abduction = if abd.len() >= 2 {
            axis_spread(&abd)
        } else {
            None
        };
        joints.push(JointRepeatability {
            joint: id.clone(),
            parent: reference.joints[id].parent.clone(),
            n: est.len(),
            mean_center: spread.mean,
            center_principal_sd_mm: spread.principal_sd_mm,
            center_principal_dirs: spread.principal_dirs,
            center_sd_mm: spread.sd_mm,
            flexion,
            abduction,
        });
    }

    let mut estimates: Vec<TrialEstimate> = per_joint.into_values().flatten().collect();
    let rank = |id: &str| ids.iter().position(|x| x == id).unwrap_or(usize::MAX);
    estimates.sort_by_key(|e| (e.trial, rank(&e.joint)));
    Ok(Repeatability {
        trials: models.iter().map(|(n, _)| n.clone()).collect(),
        joints,
        estimates,
        notes,
    })
}

/// The repeatability over `n` simulated trials of `hand` (see the module
/// docs): trial `k` is simulated with `sim` and the seed `sim.seed + k`,
/// calibrated with `cal`, and named `sim-seed-<seed>`. The trials run in
/// parallel; any failure is an error naming its seed, since simulated data
/// that cannot be calibrated is a bug to see, not a trial to skip.
pub fn simulated(
    hand: &VirtualHand,
    protocol: &Protocol,
    sim: &SimOptions,
    cal: &CalibrationOptions,
    n: usize,
) -> Result<Repeatability, Error> {
    let models = (0..n as u64)
        .into_par_iter()
        .map(|k| {
            let seed = sim.seed.wrapping_add(k);
            let opts = SimOptions {
                seed,
                ..sim.clone()
            };
            let name = format!("sim-seed-{seed}");
            let trial = simulate(hand, &opts, protocol)?;
            let model = calibrate(&trial.markers, protocol, cal)
                .map_err(|e| Error::new(e.kind(), format!("{name}: {e}")))?;
            Ok((name, model))
        })
        .collect::<Result<Vec<_>, Error>>()?;
    repeatability(&models)
}

/// Calibrates every trial, in parallel, each with `opts`: the first step of
/// [`repeatability`] on real files. The results keep the order of `trials`;
/// a trial that cannot be calibrated gives its error, prefixed with its
/// name, and does not stop the others.
pub fn calibrate_trials(
    trials: &[(String, &MarkerData)],
    protocol: &Protocol,
    opts: &CalibrationOptions,
) -> Vec<(String, Result<ModelJson, Error>)> {
    trials
        .par_iter()
        .map(|(name, data)| {
            let r = calibrate(data, protocol, opts)
                .map_err(|e| Error::new(e.kind(), format!("{name}: the calibration failed: {e}")));
            (name.clone(), r)
        })
        .collect()
}

/// How far one joint's estimates are from the truth, in the common frame.
///
/// In simulation both the spread and the error are known. With the `1/n`
/// normalisation of the module docs the centre's numbers obey
/// `rms_error² = bias² + spread²` exactly: the spread is what repeatability
/// sees, the bias (a systematic error shared by the trials) is what it cannot.
#[derive(Debug, Clone, PartialEq)]
pub struct JointAccuracy {
    /// The joint's id.
    pub joint: String,
    /// Trials compared with the truth.
    pub n: usize,
    /// RMS distance of the trials' centres from the true centre, mm.
    pub center_rms_mm: f64,
    /// Distance of the mean centre from the true centre, mm.
    pub center_bias_mm: f64,
    /// RMS angle of the trials' flexion axes from the true one, whatever the sign, degrees.
    pub flexion_rms_deg: f64,
    /// Angle of the mean flexion axis from the true one, degrees.
    pub flexion_bias_deg: f64,
    /// The same for the abduction axis (2-DoF joints).
    pub abduction_rms_deg: Option<f64>,
    /// The same for the abduction axis (2-DoF joints).
    pub abduction_bias_deg: Option<f64>,
}

/// Angle between two lines (directions whatever their sign), degrees.
fn line_angle_deg(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    // atan2 keeps precision at small angles, where acos does not.
    a.cross(b).norm().atan2(a.dot(b).abs()).to_degrees()
}

/// The accuracy of every joint of `rep` against `truth`, a model of the
/// same hand with the true centres and axes (the virtual hand's
/// [`crate::virtual_hand::SimTrial::truth`]). `reference` is the model
/// whose technical frames are the common frame of `rep` (the first of the
/// models given to [`repeatability`]). The truth is carried into that frame
/// as every trial is: its parent template is fitted onto the reference's.
///
/// # Errors
/// [`ErrorKind::Request`] when the truth lacks a joint of `rep`, or its parent
/// template cannot be aligned onto the reference's.
pub fn accuracy(
    rep: &Repeatability,
    reference: &ModelJson,
    truth: &ModelJson,
) -> Result<Vec<JointAccuracy>, Error> {
    rep.joints
        .iter()
        .map(|j| {
            let id = &j.joint;
            let t = truth.joints.get(id).ok_or_else(|| {
                Error::new(ErrorKind::Request, format!("the truth has no joint {id}"))
            })?;
            let iso = match (
                truth.segments.get(&j.parent),
                reference.segments.get(&j.parent),
            ) {
                (Some(a), Some(b)) => align(a, b),
                _ => None,
            }
            .ok_or_else(|| {
                Error::new(
                    ErrorKind::Request,
                    format!(
                        "joint {id}: the truth's {} template cannot be aligned to the reference's",
                        j.parent
                    ),
                )
            })?;
            let c = (iso * Point3::from(t.center_in_parent)).coords;
            let f = iso.rotation * Vector3::from(t.axes_in_parent.flexion);
            let a = t
                .axes_in_parent
                .abduction
                .map(|a| iso.rotation * Vector3::from(a));
            let est: Vec<&TrialEstimate> =
                rep.estimates.iter().filter(|e| &e.joint == id).collect();
            let n = est.len() as f64;
            let rms = |v: &mut dyn Iterator<Item = f64>| (v.map(|x| x * x).sum::<f64>() / n).sqrt();
            let abd: Vec<Vector3<f64>> = est
                .iter()
                .filter_map(|e| e.abduction.map(Vector3::from))
                .collect();
            let (abduction_rms_deg, abduction_bias_deg) = match (a, &j.abduction) {
                (Some(a), Some(spread)) if !abd.is_empty() => (
                    Some(
                        (abd.iter()
                            .map(|x| line_angle_deg(x, &a).powi(2))
                            .sum::<f64>()
                            / abd.len() as f64)
                            .sqrt(),
                    ),
                    Some(line_angle_deg(&Vector3::from(spread.mean), &a)),
                ),
                _ => (None, None),
            };
            Ok(JointAccuracy {
                joint: id.clone(),
                n: est.len(),
                center_rms_mm: rms(&mut est.iter().map(|e| (Vector3::from(e.center) - c).norm())),
                center_bias_mm: (Vector3::from(j.mean_center) - c).norm(),
                flexion_rms_deg: rms(&mut est
                    .iter()
                    .map(|e| line_angle_deg(&Vector3::from(e.flexion), &f))),
                flexion_bias_deg: line_angle_deg(&Vector3::from(j.flexion.mean), &f),
                abduction_rms_deg,
                abduction_bias_deg,
            })
        })
        .collect()
}

/// One time window's fit in [`windows`].
#[derive(Debug, Clone, PartialEq)]
pub struct WindowFit {
    /// The window's index, 0-based.
    pub window: usize,
    /// Its first frame, 0-based index into the trial.
    pub first: usize,
    /// Its last frame (inclusive), 0-based index into the trial.
    pub last: usize,
    /// The centre in the common frame (the reference window's technical frame), mm.
    pub center: [f64; 3],
    /// The fit's residual RMS, mm.
    pub rms_mm: f64,
    /// The range of motion the fit saw, degrees.
    pub rom_deg: f64,
    /// Frames the fit used.
    pub frames_used: usize,
    /// The fit's warnings.
    pub warnings: Vec<String>,
}

/// A window whose fit failed, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct WindowFailure {
    /// The window's index, 0-based.
    pub window: usize,
    /// Its first frame, 0-based.
    pub first: usize,
    /// Its last frame (inclusive), 0-based.
    pub last: usize,
    /// The error, naming the file, the frames and the markers.
    pub error: String,
}

/// The repeatability of one centre over contiguous time windows of one trial.
#[derive(Debug, Clone, PartialEq)]
pub struct WindowRepeatability {
    /// The trial's name (its file).
    pub source: String,
    /// Frames in the trial.
    pub n_frames: usize,
    /// Windows asked for.
    pub windows: usize,
    /// The index of the window whose technical frame is the common frame
    /// (the first that fitted).
    pub reference: usize,
    /// Every window that fitted, in time order.
    pub fits: Vec<WindowFit>,
    /// Every window that did not.
    pub failures: Vec<WindowFailure>,
    /// The spread of the fitted centres.
    pub spread: CenterSpread,
}

/// The `k`-th of `n` contiguous windows over `frames` frames: `[first, last]`,
/// sizes differing by at most one.
fn window_range(frames: usize, n: usize, k: usize) -> (usize, usize) {
    (k * frames / n, (k + 1) * frames / n - 1)
}

/// Frames `first..=last` of `data`, named after them.
fn window_of(data: &MarkerData, first: usize, last: usize) -> MarkerData {
    MarkerData {
        source: format!(
            "{} [frames {}–{}]",
            data.source,
            data.first_frame + first as i64,
            data.first_frame + last as i64
        ),
        points: data
            .points
            .iter()
            .map(|p| p[first..=last].to_vec())
            .collect(),
        labels: data.labels.clone(),
        rate_hz: data.rate_hz,
        first_frame: data.first_frame + first as i64,
        declared_units: data.declared_units,
        // The file's warnings are the caller's to report, once.
        warnings: Vec::new(),
        format: data.format,
        software: data.software.clone(),
    }
}

/// The repeatability of the centre about which `moving` rotate in the
/// technical frame of `frame`, over `n_windows` contiguous time windows of one
/// trial: a stand-in for [`repeatability`] over trials when only one trial
/// is at hand.
///
/// The trial's frames are split into `n_windows` contiguous windows of equal
/// length (to one frame). In each window the centre is fitted as
/// [`crate::joint::fit_center_in`] fits it over a whole trial: the proximal
/// segment's technical frame is built from that window alone, and the moving
/// markers are fitted in it. Each window's frame is then mapped onto the
/// reference window's (the first that fitted) by fitting its marker template
/// onto the reference's, exactly as trials are aligned (see the module docs),
/// and the spread is measured as for trials. A window whose fit is refused is
/// reported in [`WindowRepeatability::failures`] and left out.
///
/// Windows of one trial share the marker placement, the session and the
/// subject's way of moving, and each sees only part of the motion: their
/// spread says how stable the fit is over the trial, not how it would
/// repeat over sessions.
///
/// # Errors
/// [`ErrorKind::Request`] for fewer than two windows, or windows shorter than
/// [`handkin_fit::MIN_FRAMES`] frames; [`ErrorKind::UnknownMarker`] for labels
/// not in the file, and [`ErrorKind::Request`] for a marker named twice or
/// both moving and in the frame (checked on the whole trial first);
/// [`ErrorKind::Fit`] when fewer than two windows fit, with the first
/// window's error. Every message names the file.
pub fn windows(
    data: &MarkerData,
    moving: &[String],
    frame: &[String],
    n_windows: usize,
    opts: &CenterOptions,
) -> Result<WindowRepeatability, Error> {
    let n = data.n_frames();
    if n_windows < 2 {
        return Err(Error::new(
            ErrorKind::Request,
            format!(
                "{}: repeatability over windows needs at least 2 windows, got {n_windows}",
                data.source
            ),
        ));
    }
    if n / n_windows < MIN_FRAMES {
        return Err(Error::new(
            ErrorKind::Request,
            format!(
                "{}: {n_windows} windows of its {n} frames would hold {} frames each; \
                 a window needs at least {MIN_FRAMES} (use at most {} windows)",
                data.source,
                n / n_windows,
                n / MIN_FRAMES
            ),
        ));
    }
    // Label errors once, for the whole file, rather than once per window.
    trial::select(data, moving)?;
    trial::select(data, frame)?;
    if let Some(dup) = moving.iter().find(|m| frame.contains(m)) {
        return Err(Error::new(
            ErrorKind::Request,
            format!(
                "{}: marker {dup:?} is both moving and in the frame",
                data.source
            ),
        ));
    }
    let results: Vec<(usize, usize, Result<JointCenter, Error>)> = (0..n_windows)
        .into_par_iter()
        .map(|k| {
            let (first, last) = window_range(n, n_windows, k);
            let w = window_of(data, first, last);
            (first, last, fit_center_in(&w, moving, Some(frame), opts))
        })
        .collect();
    let mut fits: Vec<(usize, usize, usize, JointCenter)> = Vec::new();
    let mut failures = Vec::new();
    for (k, (first, last, r)) in results.into_iter().enumerate() {
        match r {
            Ok(c) => fits.push((k, first, last, c)),
            Err(e) => failures.push(WindowFailure {
                window: k,
                first,
                last,
                error: e.to_string(),
            }),
        }
    }
    if fits.len() < 2 {
        return Err(Error::new(
            ErrorKind::Fit,
            format!(
                "{}: only {} of {n_windows} windows could be fitted; repeatability needs two{}",
                data.source,
                fits.len(),
                failures
                    .first()
                    .map_or(String::new(), |f| format!(" (first failure: {})", f.error))
            ),
        ));
    }
    let reference_shape = |c: &JointCenter| -> Vec<Point3<f64>> {
        c.frame
            .as_ref()
            .map_or_else(Vec::new, |f| f.reference_shape.clone())
    };
    let reference = reference_shape(&fits[0].3);
    let mut out = Vec::new();
    for (k, first, last, c) in fits {
        let here: Vec<Option<Point3<f64>>> = reference.iter().map(|p| Some(*p)).collect();
        // Window k's template carried onto the reference's (identity for the reference).
        let t = fit_rigid(&reference_shape(&c), &here);
        let (Some(t), Some(center)) = (t, c.center_in_segment) else {
            failures.push(WindowFailure {
                window: k,
                first,
                last,
                error: format!(
                    "{}: the frame's template cannot be aligned to the reference window's",
                    data.source
                ),
            });
            continue;
        };
        out.push(WindowFit {
            window: k,
            first,
            last,
            center: (t * center).coords.into(),
            rms_mm: c.fit.rms_mm,
            rom_deg: c.fit.rom_deg,
            frames_used: c.fit.frames_used,
            warnings: c.fit.warnings.clone(),
        });
    }
    failures.sort_by_key(|f| f.window);
    let centers: Vec<Vector3<f64>> = out.iter().map(|w| Vector3::from(w.center)).collect();
    Ok(WindowRepeatability {
        source: data.source.clone(),
        n_frames: n,
        windows: n_windows,
        reference: out.first().map_or(0, |w| w.window),
        spread: center_spread(&centers),
        fits: out,
        failures,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axis_spread_of_two_axes_is_half_their_angle() {
        let a = Vector3::new(1.0, 0.0, 0.0);
        let t = 2f64.to_radians();
        let b = Vector3::new(t.cos(), t.sin(), 0.0);
        // The second axis points the other way: the same line.
        let s = axis_spread(&[a, -b]).unwrap();
        assert!((s.sd_deg - 1.0).abs() < 1e-9, "{}", s.sd_deg);
        assert_eq!(s.n, 2);
    }

    #[test]
    fn center_spread_of_a_box_is_its_half_sides() {
        // The eight corners of a 6 × 4 × 2 mm box about (1, 2, 3).
        let mut c = Vec::new();
        for x in [-3.0, 3.0] {
            for y in [-2.0, 2.0] {
                for z in [-1.0, 1.0] {
                    c.push(Vector3::new(1.0 + x, 2.0 + y, 3.0 + z));
                }
            }
        }
        let s = center_spread(&c);
        assert_eq!(s.n, 8);
        for (a, b) in s.principal_sd_mm.iter().zip([3.0, 2.0, 1.0]) {
            assert!((a - b).abs() < 1e-12, "{:?}", s.principal_sd_mm);
        }
        assert!((s.sd_mm - 14f64.sqrt()).abs() < 1e-12, "{}", s.sd_mm);
        assert!((Vector3::from(s.mean) - Vector3::new(1.0, 2.0, 3.0)).norm() < 1e-12);
        // The first principal direction is x, either way.
        assert!((s.principal_dirs[0][0].abs() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn windows_cover_every_frame_once_in_order() {
        for (frames, n) in [(499, 5), (20, 2), (101, 10), (1500, 7)] {
            let mut next = 0;
            for k in 0..n {
                let (a, b) = window_range(frames, n, k);
                assert_eq!(a, next, "{frames} frames, {n} windows, window {k}");
                let len = b + 1 - a;
                assert!(len == frames / n || len == frames / n + 1, "{len}");
                next = b + 1;
            }
            assert_eq!(next, frames);
        }
    }

    /// A pelvis-like frame of four markers moving in the lab, and three markers
    /// of a second segment turning in it about `center` (given in the frame's
    /// own coordinates), with no noise.
    fn two_segments(frames: usize, center: Vector3<f64>) -> MarkerData {
        use nalgebra::{Rotation3, UnitQuaternion};
        let frame0 = [
            Vector3::new(120.0, 0.0, 0.0),
            Vector3::new(-120.0, 10.0, 0.0),
            Vector3::new(-60.0, -150.0, 20.0),
            Vector3::new(60.0, -150.0, -10.0),
        ];
        let moving0 = [
            Vector3::new(0.0, 0.0, -300.0),
            Vector3::new(40.0, 10.0, -250.0),
            Vector3::new(-30.0, 60.0, -200.0),
        ];
        let mut points: Vec<Vec<Option<Point3<f64>>>> = vec![Vec::new(); 7];
        for j in 0..frames {
            let t = j as f64 / frames as f64 * std::f64::consts::TAU;
            // The frame wanders in the lab ...
            let lab = Isometry3::from_parts(
                nalgebra::Translation3::new(500.0 + 30.0 * t.sin(), 200.0, 900.0),
                UnitQuaternion::from_euler_angles(0.2 * t.cos(), 0.1, 0.3 * t.sin()),
            );
            // ... and the second segment turns about the centre in it, in two DoF.
            let r = Rotation3::from_euler_angles(0.6 * (2.0 * t).sin(), 0.4 * (3.0 * t).cos(), 0.0);
            for (i, p) in frame0.iter().enumerate() {
                points[i].push(Some(lab * Point3::from(*p)));
            }
            for (i, p) in moving0.iter().enumerate() {
                points[4 + i].push(Some(lab * Point3::from(center + r * p)));
            }
        }
        MarkerData {
            source: "two-segments.trc".into(),
            labels: ["P1", "P2", "P3", "P4", "M1", "M2", "M3"]
                .map(String::from)
                .to_vec(),
            rate_hz: 100.0,
            first_frame: 1,
            declared_units: handkin_io::Units::Millimetres,
            points,
            warnings: Vec::new(),
            format: handkin_io::FileFormat::Trc,
            software: None,
        }
    }

    fn labels(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn exact_data_give_the_same_centre_in_every_window() {
        let data = two_segments(400, Vector3::new(80.0, -90.0, -60.0));
        let opts = CenterOptions::with_method(handkin_fit::CenterMethod::Geometric);
        let r = windows(
            &data,
            &labels(&["M1", "M2", "M3"]),
            &labels(&["P1", "P2", "P3", "P4"]),
            4,
            &opts,
        )
        .unwrap();
        assert_eq!((r.fits.len(), r.failures.len()), (4, 0), "{:?}", r.failures);
        assert_eq!((r.fits[0].first, r.fits[3].last), (0, 399));
        // Round-off only: the same point in every window, in the common frame.
        assert!(r.spread.sd_mm < 1e-6, "{} mm", r.spread.sd_mm);
        assert_eq!(r.spread.n, 4);
        // Without noise every window's frame is the whole trial's, so the centres
        // are the one the whole trial gives.
        let whole = fit_center_in(
            &data,
            &labels(&["M1", "M2", "M3"]),
            Some(&labels(&["P1", "P2", "P3", "P4"])),
            &opts,
        )
        .unwrap();
        let c = whole.center_in_segment.unwrap();
        assert!((Vector3::from(r.spread.mean) - c.coords).norm() < 1e-6);
    }

    #[test]
    fn too_few_windows_or_frames_are_refused_naming_the_file() {
        let data = two_segments(100, Vector3::new(80.0, -90.0, -60.0));
        let (m, f) = (
            labels(&["M1", "M2", "M3"]),
            labels(&["P1", "P2", "P3", "P4"]),
        );
        let opts = CenterOptions::default();
        for k in [0, 1] {
            let e = windows(&data, &m, &f, k, &opts).unwrap_err();
            assert_eq!(e.kind(), ErrorKind::Request);
            let msg = e.to_string();
            assert!(
                msg.contains("two-segments.trc") && msg.contains("at least 2"),
                "{msg}"
            );
        }
        // 100 frames hold at most 10 windows of 10 frames.
        assert!(windows(&data, &m, &f, 10, &opts).is_ok());
        let e = windows(&data, &m, &f, 11, &opts).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("two-segments.trc") && msg.contains("at most 10 windows"),
            "{msg}"
        );
        let e = windows(&data, &m, &f, 500, &opts).unwrap_err();
        assert!(e.to_string().contains("two-segments.trc"), "{e}");
        // A marker both moving and in the frame, and an unknown one.
        let e = windows(&data, &labels(&["M1", "M2", "P1"]), &f, 2, &opts).unwrap_err();
        assert!(e.to_string().contains("\"P1\" is both"), "{e}");
        let e = windows(&data, &labels(&["M1", "M9"]), &f, 2, &opts).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::UnknownMarker);
        assert!(e.to_string().contains("\"M9\""), "{e}");
    }
}
