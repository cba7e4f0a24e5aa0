//! Tracking and the reference pose: the first stage.
//!
//! Takes the trial's markers and the protocol; gives every segment with three
//! or more markers its technical frame in every frame
//! ([`handkin_fit::track_segment`]) and its reference pose at frame 0, fitted
//! over the reference window (the longest at the start of the trial over which
//! the markers follow quadratics in time within their noise:
//! [`REFERENCE_WINDOWS_S`]). Also here, for the later stages: the segments'
//! relative rotations and their principal directions and ranges, the carrying
//! of a joint's fixed points and axis directions from the parent's frame into
//! the child's by all frames, each segment's marker noise, and the warnings
//! for segments whose markers do not move as one rigid body.

use std::collections::BTreeMap;

use handkin_fit::{SegmentFrames, fit_rigid, track_segment};
use nalgebra::{Isometry3, Point3, Unit, UnitQuaternion, Vector3};
use rayon::prelude::*;

use crate::error::{Error, ErrorKind};
use crate::model::{JointId, SegmentId};
use crate::protocol::min_markers;
use crate::trial;

use super::{Calib, joint_name};

impl Calib<'_> {
    /// `p`, a point that `joint` leaves in place (its centre, or a point of its
    /// hinge axis), from the parent's frame into the child's: the mean over
    /// every frame where both are defined of `child_from_parent(t) · p`.
    pub(super) fn carry_point(&self, joint: JointId, p: &Point3<f64>) -> Point3<f64> {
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
    pub(super) fn carry_direction(
        &self,
        joint: JointId,
        d: &Unit<Vector3<f64>>,
    ) -> Unit<Vector3<f64>> {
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

    pub(super) fn track(&mut self) -> Result<(), Error> {
        // Each segment on its own, in parallel; gathered in the fixed order, so
        // that the first error and the warnings do not depend on the threads.
        let segments: Vec<SegmentId> = SegmentId::all()
            .into_iter()
            .filter(|s| min_markers(*s) >= 3)
            .collect();
        let this = &*self;
        let tracked: Vec<Result<Tracked, Error>> = segments
            .par_iter()
            .map(|seg| this.track_one(*seg))
            .collect();
        for (seg, r) in segments.into_iter().zip(tracked) {
            let Tracked {
                frames,
                window,
                pose0,
                warning,
            } = r?;
            self.warnings.extend(warning);
            if let Some(p) = pose0 {
                self.pose0.insert(seg, p);
            }
            self.windows.insert(seg, window);
            self.frames.insert(seg, frames);
        }
        self.align_reference_poses();
        Ok(())
    }

    /// Each joint's pose at frame 0, the zero of its angles, from the
    /// joint's own motion (DESIGN.md, "How is each joint's zero found?"):
    /// for a child with a technical frame, its rotation relative to the
    /// parent; for a one-marker child, its marker in the parent's frame. Each
    /// is estimated at frame 0 from its series over the start of the
    /// unfiltered trial ([`start_value`]). Then the reference poses are made
    /// to agree with those rotations: the dorsum ([`ANCHOR`]) keeps its own,
    /// the forearm is turned onto it and every other segment onto its parent,
    /// from the wrist outwards (each keeps its own origin).
    fn align_reference_poses(&mut self) {
        let rate = self.data.rate_hz;
        // Only the start is needed: the longest window, and a little more.
        let span = ((JOINT_WINDOWS_S[JOINT_WINDOWS_S.len() - 1] * rate).ceil() as usize + 2)
            .min(self.raw.n_frames());
        let raw: BTreeMap<SegmentId, Vec<Option<Isometry3<f64>>>> = self
            .frames
            .keys()
            .map(|seg| (*seg, self.raw_frames(*seg, span)))
            .collect();
        for joint in JointId::all() {
            let (parent, child) = (joint.parent(), joint.child());
            let Some(pf) = raw.get(&parent) else {
                continue;
            };
            if let Some(cf) = raw.get(&child) {
                let rel = relative_rotations_of(pf, cf);
                let Some(Some(r0)) = rel.first().copied() else {
                    continue;
                };
                let series: Vec<Option<Vector3<f64>>> = rel
                    .iter()
                    .map(|r| r.map(|r| (r0.inverse() * r).scaled_axis()))
                    .collect();
                let Some(start) = start_value(&series, rate) else {
                    continue;
                };
                let rel0 = r0 * UnitQuaternion::from_scaled_axis(start.value);
                let (p0, c0) = (self.pose0(parent), self.pose0(child));
                let (moved, pose) = aligned_pose((parent, &p0), (child, &c0), &rel0);
                self.pose0.insert(moved, pose);
                self.relative0.insert(child, (rel0, start.se));
            } else {
                let mut at0 = Vec::new();
                for label in self.protocol.labels(child) {
                    let Some(i) = self.raw.marker_index(&label) else {
                        continue;
                    };
                    let series: Vec<Option<Vector3<f64>>> = self
                        .raw
                        .trajectory(i)
                        .iter()
                        .zip(pf)
                        .map(|(m, f)| match (m, f) {
                            (Some(m), Some(f)) => Some(f.inverse_transform_point(m).coords),
                            _ => None,
                        })
                        .collect();
                    if let Some(start) = start_value(&series, rate) {
                        at0.push((Point3::from(start.value), start.se));
                    }
                }
                if !at0.is_empty() {
                    self.marker0.insert(child, at0);
                }
            }
        }
    }

    /// One segment's technical frames, reference window and reference pose.
    fn track_one(&self, seg: SegmentId) -> Result<Tracked, Error> {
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
        let warning = (undefined > 0).then(|| {
            format!(
                "segment {seg}: undefined in {undefined} of {} frames (fewer than three markers); those frames are skipped",
                sf.lab_from_segment.len()
            )
        });
        let window = reference_window(t.samples(), segment_noise_sd(&sf), self.data.rate_hz);
        let at_start: Vec<Option<Point3<f64>>> = t
            .samples()
            .iter()
            .map(|m| smoothed_at_start(m, window))
            .collect();
        let pose0 = fit_rigid(&sf.reference, &at_start);
        Ok(Tracked {
            frames: sf,
            window,
            pose0,
            warning,
        })
    }

    /// A tracked segment's technical frames over the first `span` frames of
    /// the unfiltered trial (`Calib::raw`): its template fitted to the raw
    /// markers, or the tracked frames themselves when the trial was not filtered.
    fn raw_frames(&self, seg: SegmentId, span: usize) -> Vec<Option<Isometry3<f64>>> {
        let sf = &self.frames[&seg];
        if std::ptr::eq(self.raw, self.data) {
            return sf.lab_from_segment.iter().take(span).copied().collect();
        }
        let labels = self.protocol.labels(seg);
        let Ok(t) = trial::select(self.raw, &labels) else {
            return vec![None; span];
        };
        (0..span)
            .map(|k| {
                let at: Vec<Option<Point3<f64>>> = t
                    .samples()
                    .iter()
                    .map(|m| m.get(k).copied().flatten())
                    .collect();
                fit_rigid(&sf.reference, &at)
            })
            .collect()
    }
}

/// The segment whose reference pose stays its own when each joint's zero
/// is applied ([`Calib::align_reference_poses`]): the dorsum, the parent of
/// every finger and of the thumb, with the widest of the hand's marker
/// clusters. The forearm is turned onto it, every other segment onto its
/// parent.
pub(super) const ANCHOR: SegmentId = SegmentId::Dorsum;

/// The reference poses of `parent` and `child` made to agree with the
/// child's rotation `rel` relative to the parent at frame 0, by the
/// [`ANCHOR`] rule: when the child is the anchor, its parent is turned onto
/// it; otherwise the child is turned onto its parent. The segment turned
/// keeps its origin. Gives that segment and its new pose.
pub(super) fn aligned_pose(
    (parent, parent_pose): (SegmentId, &Isometry3<f64>),
    (child, child_pose): (SegmentId, &Isometry3<f64>),
    rel: &UnitQuaternion<f64>,
) -> (SegmentId, Isometry3<f64>) {
    if child == ANCHOR {
        let turned = child_pose.rotation * rel.inverse();
        (
            parent,
            Isometry3::from_parts(parent_pose.translation, turned),
        )
    } else {
        let turned = parent_pose.rotation * rel;
        (child, Isometry3::from_parts(child_pose.translation, turned))
    }
}

/// What [`Calib::track_one`] gives for one segment.
struct Tracked {
    frames: SegmentFrames,
    window: usize,
    pose0: Option<Isometry3<f64>>,
    warning: Option<String>,
}

/// The child's rotation relative to the parent, `parent_from_child`, in every
/// frame where both segments are defined.
pub(super) fn relative_rotations(
    parent: &SegmentFrames,
    child: &SegmentFrames,
) -> Vec<Option<UnitQuaternion<f64>>> {
    relative_rotations_of(&parent.lab_from_segment, &child.lab_from_segment)
}

/// [`relative_rotations`] of two series of poses in the lab.
fn relative_rotations_of(
    parent: &[Option<Isometry3<f64>>],
    child: &[Option<Isometry3<f64>>],
) -> Vec<Option<UnitQuaternion<f64>>> {
    parent
        .iter()
        .zip(child)
        .map(|(p, c)| match (p, c) {
            (Some(p), Some(c)) => Some(p.rotation.inverse() * c.rotation),
            _ => None,
        })
        .collect()
}

/// The rotation vectors of the child relative to the parent, about the mean
/// of all the frames' relative rotations (never one frame's), in the parent's frame.
pub(super) fn rotation_vectors(
    parent: &SegmentFrames,
    child: &SegmentFrames,
) -> Vec<Option<Vector3<f64>>> {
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
/// of the rotation vectors' components along them, frame by frame at
/// `rate_hz`, smoothed in time ([`super::plausibility::smoothed_range_deg`]). `None` without
/// two frames where both segments are defined.
pub(super) fn rotation_ranges(
    parent: &SegmentFrames,
    child: &SegmentFrames,
    rate_hz: f64,
) -> Option<(Vector3<f64>, Vector3<f64>, f64, f64)> {
    let omegas = rotation_vectors(parent, child);
    if omegas.iter().flatten().count() < 2 {
        return None;
    }
    let [e1, e2, _] = principal_rotation_directions(&omegas);
    let range = |e: &Vector3<f64>| {
        let v: Vec<Option<f64>> = omegas.iter().map(|w| w.map(|w| w.dot(e))).collect();
        super::plausibility::smoothed_range_deg(&v, rate_hz).unwrap_or(0.0)
    };
    Some((e1, e2, range(&e1), range(&e2)))
}

/// The candidate lengths of the window at the start of the trial over which
/// a segment's reference pose is fitted, s: the longest over which the
/// segment's markers follow quadratics in time to within their noise is taken
/// (see `reference_window`).
pub const REFERENCE_WINDOWS_S: [f64; 7] = [0.05, 0.07, 0.1, 0.14, 0.2, 0.28, 0.4];

/// (1, k, k²): the quadratic-in-time basis at frame k.
fn time_basis(k: usize) -> nalgebra::Vector3<f64> {
    let x = k as f64;
    nalgebra::Vector3::new(1.0, x, x * x)
}

/// The inverse of the quadratic's normal matrix Σ b(k) b(k)ᵀ over the frames
/// `ks`; `None` with fewer than four frames or a singular matrix.
fn quadratic_inverse(ks: &[usize]) -> Option<nalgebra::Matrix3<f64>> {
    normal_inverse(ks, time_basis)
}

/// The inverse of the normal matrix Σ b(k) b(k)ᵀ of `basis` over the frames
/// `ks`; `None` with fewer than four frames or a singular matrix.
fn normal_inverse<const N: usize>(
    ks: &[usize],
    basis: impl Fn(usize) -> nalgebra::SVector<f64, N>,
) -> Option<nalgebra::SMatrix<f64, N, N>> {
    if ks.len() < 4 {
        return None;
    }
    ks.iter()
        .fold(nalgebra::SMatrix::<f64, N, N>::zeros(), |m, &k| {
            m + basis(k) * basis(k).transpose()
        })
        .try_inverse()
}

/// The residual sum of squares of the least-squares quadratic in time through
/// `(k, y)`, and its degrees of freedom.
fn quadratic_residual(ks: &[usize], ys: &[f64]) -> Option<(f64, usize)> {
    let inv = quadratic_inverse(ks)?;
    let rhs = ks
        .iter()
        .zip(ys)
        .fold(nalgebra::Vector3::zeros(), |r, (&k, y)| {
            r + time_basis(k) * *y
        });
    let coef = inv * rhs;
    let ss = ks
        .iter()
        .zip(ys)
        .map(|(&k, y)| (y - coef.dot(&time_basis(k))).powi(2))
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
    weights_at_zero(ks, time_basis)
}

/// Weights `w` over the frames `ks` such that Σ wᵢ yᵢ is the value at frame 0
/// of the least-squares fit of `basis` through the samples yᵢ, for a basis
/// whose first function is 1 at frame 0 and the others 0 there; `None` with
/// fewer than four frames or a singular normal matrix.
fn weights_at_zero<const N: usize>(
    ks: &[usize],
    basis: impl Fn(usize) -> nalgebra::SVector<f64, N>,
) -> Option<Vec<f64>> {
    let inv = normal_inverse(ks, &basis)?;
    // value at 0 = e₀ᵀ M⁻¹ Σ b(k) y_k.
    let row = inv.row(0).into_owned();
    Some(ks.iter().map(|&k| (row * basis(k))[0]).collect())
}

/// A marker's position at frame 0 from its samples over the first `window`
/// frames (the quadratic of [`endpoint_weights`]), or its frame-0 sample
/// when too few are present.
pub(super) fn smoothed_at_start(
    samples: &[Option<Point3<f64>>],
    window: usize,
) -> Option<Point3<f64>> {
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

/// The candidate lengths of the window over which a joint's pose at frame 0
/// is estimated from its own motion, s ([`start_value`]): longer than
/// [`REFERENCE_WINDOWS_S`], since a joint's relative motion is slower and
/// smoother than its markers' paths in the lab.
pub const JOINT_WINDOWS_S: [f64; 10] = [0.1, 0.14, 0.2, 0.28, 0.4, 0.56, 0.8, 1.12, 1.6, 2.24];

/// The median of χ² with one degree of freedom.
const CHI2_1_MEDIAN: f64 = 0.454_936_423_119_572_8;

/// σ of each component of a series' white noise, from its sixth
/// differences (binomial weights 1, −6, 15, −20, 15, −6, 1: variance 924σ²
/// for white noise; a smooth motion adds only its sixth derivative × Δt⁶,
/// nothing at motion-capture rates, so noise-free data give σ ≈ 0): the
/// median of their squares, over 924 times the median of χ²₁, so that a few
/// outliers do not count. Per component, since a technical frame's rotation
/// is noisier about some directions than others. NaN with no seven
/// consecutive samples.
fn series_noise_sd(series: &[Option<Vector3<f64>>]) -> Vector3<f64> {
    const WEIGHTS: [f64; 7] = [1.0, -6.0, 15.0, -20.0, 15.0, -6.0, 1.0];
    let mut d2: [Vec<f64>; 3] = Default::default();
    for w in series.windows(WEIGHTS.len()) {
        if w.iter().all(Option::is_some) {
            let sixth: Vector3<f64> = w
                .iter()
                .zip(WEIGHTS)
                .filter_map(|(x, c)| x.map(|x| x * c))
                .sum();
            for (i, v) in d2.iter_mut().enumerate() {
                v.push(sixth[i] * sixth[i]);
            }
        }
    }
    Vector3::from_fn(|i, _| {
        let v = &mut d2[i];
        if v.is_empty() {
            return f64::NAN;
        }
        v.sort_by(f64::total_cmp);
        (v[v.len() / 2] / (924.0 * CHI2_1_MEDIAN)).sqrt()
    })
}

/// A series' value at frame 0, estimated from its start.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct StartValue {
    /// The estimate.
    pub value: Vector3<f64>,
    /// Its standard error, per component (from the series' own noise).
    pub se: Vector3<f64>,
    /// The window it was fitted over, frames.
    pub window: usize,
}

/// How many standard errors each window's interval spans in the
/// intersection-of-confidence-intervals rule of [`start_value`], for the
/// full quadratic.
pub const ICI_GAMMA: f64 = 1.0;

/// The same for the quadratic from rest (no linear term) of [`start_value`].
pub const REST_ICI_GAMMA: f64 = 1.0;

/// The quadratic from rest is kept when it lies within this many of the
/// full quadratic's standard errors of the full quadratic's estimate, in
/// every component ([`start_value`]).
pub const REST_ACCEPT_SE: f64 = 2.0;

/// The half-width of frame 0's own interval in [`ici_start`], in its noise's σ.
pub const FRAME0_SE: f64 = 3.0;

/// The curve fitted over a window at the start by [`start_value`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum StartCurve {
    /// a + b·t + c·t²: any smooth motion.
    Quadratic,
    /// a + c·t²: a motion that starts from rest (zero velocity at frame 0).
    FromRest,
}

impl StartCurve {
    /// Weights `w` over the frames `ks` such that Σ wᵢ yᵢ is the value at
    /// frame 0 of the least-squares curve through the samples yᵢ; `None`
    /// with fewer than four frames.
    fn endpoint_weights(self, ks: &[usize]) -> Option<Vec<f64>> {
        match self {
            StartCurve::Quadratic => endpoint_weights(ks),
            StartCurve::FromRest => {
                weights_at_zero(ks, |k| nalgebra::Vector2::new(1.0, (k * k) as f64))
            }
        }
    }
}

/// `series` at frame 0 (which must be present), estimated from its start
/// (DESIGN.md, "How is each joint's zero found?"). Two estimates, each by
/// the intersection of confidence intervals over the windows of
/// [`JOINT_WINDOWS_S`] ([`ici_start`]): the full quadratic's (Γ =
/// [`ICI_GAMMA`]), which follows any smooth motion, and the quadratic from
/// rest's (Γ = [`REST_ICI_GAMMA`]), which has a quarter of its variance over
/// the same window but assumes the motion starts from rest. The second is
/// taken when it lies within [`REST_ACCEPT_SE`] of the first's standard
/// errors in every component, the first otherwise (a trial cut in the middle
/// of a motion); the second's standard error then counts its gap to the
/// first as a bias it may carry, √(se² + gap²) per component. Frame 0
/// itself when no window has four samples, or the series has no noise
/// (noise-free data keep their exact start).
pub(super) fn start_value(series: &[Option<Vector3<f64>>], rate_hz: f64) -> Option<StartValue> {
    let first = (*series.first()?)?;
    let sd = series_noise_sd(series);
    let at0 = StartValue {
        value: first,
        se: sd.map(|x| if x.is_finite() { x } else { 0.0 }),
        window: 1,
    };
    // A component without noise (σ = 0: noise-free data, or a component
    // that stays put, as a hinge's unused second angle) keeps a zero-width
    // interval, widened only by round-off.
    let noisy = sd.iter().all(|x| x.is_finite()) && sd.iter().any(|x| *x > 0.0);
    if !(noisy && rate_hz.is_finite() && rate_hz > 0.0) {
        return Some(at0);
    }
    let full = ici_start(series, &sd, rate_hz, StartCurve::Quadratic, ICI_GAMMA, at0);
    let rest = ici_start(
        series,
        &sd,
        rate_hz,
        StartCurve::FromRest,
        REST_ICI_GAMMA,
        at0,
    );
    let gap = rest.value - full.value;
    let agrees = (0..3).all(|i| gap[i].abs() <= REST_ACCEPT_SE * full.se[i]);
    if !agrees {
        return Some(full);
    }
    // Its standard error counts the gap to the full quadratic as a bias
    // that the curve from rest may carry.
    let se = rest.se.zip_map(&gap, |s, g| s.hypot(g));
    Some(StartValue { se, ..rest })
}

/// The intersection-of-confidence-intervals rule (Goldenshluger and
/// Nemirovski 1997; Katkovnik 1999) for [`start_value`]: each window of
/// [`JOINT_WINDOWS_S`] gives the value at frame 0 of the least-squares
/// `curve` through the series over it, and the interval ± `gamma` standard
/// errors per component (σ = `sd`); the longest window whose interval still
/// meets those of every shorter one is taken. Frame 0 alone (`at0`) is the
/// shortest, with the interval ± [`FRAME0_SE`] σ: a curve that is biased
/// already over the shortest window leaves it (on noise-free data, where σ
/// is nearly 0, frame 0 is kept exactly), while frame 0's own noise, at
/// ± Γσ, would end the search at once whenever it put frame 0 more than Γσ
/// off, and keep that noise whole. A longer window averages more noise
/// away; once its curve no longer follows the motion, its estimate leaves
/// the shorter windows' intervals.
fn ici_start(
    series: &[Option<Vector3<f64>>],
    sd: &Vector3<f64>,
    rate_hz: f64,
    curve: StartCurve,
    gamma: f64,
    at0: StartValue,
) -> StartValue {
    let slack = |v: &Vector3<f64>| v.map(|x| 1e-12 * (1.0 + x.abs()));
    let n = series.len();
    let first = at0.value;
    let mut best = at0;
    let (mut lo, mut hi) = (
        first - sd * FRAME0_SE - slack(&first),
        first + sd * FRAME0_SE + slack(&first),
    );
    for secs in JOINT_WINDOWS_S {
        let w = ((secs * rate_hz).round() as usize).min(n);
        if w <= best.window {
            continue;
        }
        let ks: Vec<usize> = (0..w).filter(|&k| series[k].is_some()).collect();
        let Some(weights) = curve.endpoint_weights(&ks) else {
            continue;
        };
        let value: Vector3<f64> = ks
            .iter()
            .zip(&weights)
            .filter_map(|(&k, wk)| series[k].map(|v| v * *wk))
            .sum();
        let se = sd * weights.iter().map(|x| x * x).sum::<f64>().sqrt();
        lo = lo.sup(&(value - se * gamma - slack(&value)));
        hi = hi.inf(&(value + se * gamma + slack(&value)));
        if (0..3).any(|i| lo[i] > hi[i]) {
            break;
        }
        best = StartValue {
            value,
            se,
            window: w,
        };
    }
    best
}

/// The variance of [`smoothed_at_start`] over a full window, as a fraction of
/// one sample's: Σ wᵢ².
pub(super) fn window_variance_factor(window: usize) -> f64 {
    let ks: Vec<usize> = (0..window).collect();
    endpoint_weights(&ks).map_or(1.0, |w| w.iter().map(|x| x * x).sum())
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
pub(super) fn deformation_warnings(frames: &BTreeMap<SegmentId, SegmentFrames>) -> Vec<String> {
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
                "segment {seg}: its markers move relative to one another by σ {sd:.2} mm (rigid_rms_mm {:.2}), \
                 {:.1} times the {median:.2} mm of the trial's other segments (skin artefact, or a loose \
                 marker). The joints fitted in its frame ({}) may carry a bias of that order, which their \
                 confidence regions do not include",
                frames[seg].rms_mm,
                sd / median,
                joints.join(", ")
            )
        })
        .collect()
}

/// σ per coordinate of a segment's markers about its template: the template
/// fit's RMS distance r over m markers leaves 3m − 6 degrees of freedom, so
/// σ² = r² · m / (3m − 6).
pub(super) fn segment_noise_sd(sf: &SegmentFrames) -> f64 {
    let m = sf.reference.len() as f64;
    sf.rms_mm * (m / (3.0 * m - 6.0)).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    const RATE_HZ: f64 = 100.0;

    /// `f(t)` on every component over 400 frames at 100 Hz, plus uniform
    /// noise of SD `sd` (seeded).
    fn series(f: impl Fn(f64) -> f64, sd: f64, seed: u64) -> Vec<Option<Vector3<f64>>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let half = sd * 3f64.sqrt();
        (0..400)
            .map(|k| {
                let y = f(k as f64 / RATE_HZ);
                Some(Vector3::from_fn(|_, _| y + rng.random_range(-half..=half)))
            })
            .collect()
    }

    #[test]
    fn a_noise_free_series_keeps_its_first_sample() {
        let s = series(|t| 3.0 + 20.0 * t * t - 4.0 * t * t * t, 0.0, 1);
        let v = start_value(&s, RATE_HZ).unwrap();
        assert_eq!(v.value, Vector3::repeat(3.0));
        assert_eq!(v.window, 1);
    }

    /// Over `draws` noise draws of `f` (SD 0.5), the RMS error at frame 0 of
    /// [`start_value`] and of the full quadratic alone, and the largest
    /// error of [`start_value`] in its own standard errors.
    fn errors(f: impl Fn(f64) -> f64 + Copy, draws: u64) -> (f64, f64, f64) {
        let truth = Vector3::repeat(f(0.0));
        let (mut rule, mut full_only, mut worst) = (0.0, 0.0, 0.0f64);
        for seed in 0..draws {
            let s = series(f, 0.5, seed);
            let sd = series_noise_sd(&s);
            let at0 = StartValue {
                value: s[0].unwrap(),
                se: sd,
                window: 1,
            };
            let full = ici_start(&s, &sd, RATE_HZ, StartCurve::Quadratic, ICI_GAMMA, at0);
            let v = start_value(&s, RATE_HZ).unwrap();
            rule += (v.value - truth).norm_squared();
            full_only += (full.value - truth).norm_squared();
            let z = (v.value - truth).component_div(&v.se).amax();
            worst = worst.max(z);
        }
        let n = 3.0 * draws as f64;
        ((rule / n).sqrt(), (full_only / n).sqrt(), worst)
    }

    #[test]
    fn a_still_start_is_estimated_from_rest_with_a_smaller_error() {
        // At rest for 1.5 s, then a smooth start. Measured over 40 draws:
        // RMS 0.137 against the full quadratic's 0.187 (Γ = 1 often ends
        // the search before the end of the rest); worst 2.93 SE.
        let (rule, full, worst) = errors(
            |t| {
                if t < 1.5 {
                    5.0
                } else {
                    5.0 + 30.0 * (t - 1.5).powi(2)
                }
            },
            40,
        );
        eprintln!("still start: RMS {rule:.3} against {full:.3}; worst {worst:.2} SE");
        assert!(rule < 0.85 * full, "{rule} vs {full}");
        assert!(worst < 4.0, "{worst}");
    }

    #[test]
    fn a_trial_cut_in_the_middle_of_a_motion_pays_a_little_and_says_so() {
        // Moving at 40 units/s from frame 0: the curve from rest (no linear
        // term) is biased, and is taken only when it agrees with the full
        // quadratic, its SE then counting the gap. Measured over 40 draws:
        // RMS 0.232 against the full quadratic's 0.182 (the price, DESIGN.md
        // "How is each joint's zero found?"); worst 3.70 SE, so its SE is
        // somewhat short of the bias there.
        let (rule, full, worst) = errors(|t| 2.0 + 40.0 * t - 10.0 * t * t, 40);
        eprintln!("moving start: RMS {rule:.3} against {full:.3}; worst {worst:.2} SE");
        assert!(rule < 1.5 * full, "{rule} vs {full}");
        assert!(worst < 4.5, "{worst}");
    }
}
