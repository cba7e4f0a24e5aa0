//! Plausibility checks: ranges of motion that noise does not inflate, joint
//! centres that lie where a joint can be, fitted radii of a hand's size, and
//! segments whose markers move as one rigid body (issue 14, item 9).
//!
//! # Ranges of motion, measured robustly
//! The estimators' own `rom_deg` is the spread between the 1st and 99th
//! percentiles of each marker's angle about the fit, sample by sample
//! ([`handkin_fit::diag`]). Noise widens it, by some 2.3 σ of the angle at
//! each end, and an error of the fitted point (a short arc's centre placed
//! too near or too far) stretches or shrinks it. On the virtual hand with
//! its index PIP flexing 10° and 1 mm Gaussian noise it read 69°, so the
//! "below 15°" warning could not fire. The calibration and `handkin center`
//! / `handkin axis` read the range from the fitted model instead, as one
//! angle per frame:
//! - a hinge's: the child's rotation relative to the parent along the fitted
//!   axis direction, from the child's tracked frame, which no error of the
//!   axis's point changes; for a child of one or two markers, the weighted
//!   mean of the markers' angles about the fitted axis (weights their squared
//!   distances from it, so the inverses of their angles' noise variances),
//!   each from its mean ([`hinge_angles`]), which does depend on the point;
//! - a centre's: the rotation of the child relative to the parent (its
//!   tracked frame; for fewer than three markers, each frame's least-squares
//!   rotation of the markers about the fitted centre, [`rotations_about`]),
//!   as a rotation vector about the frames' mean rotation, along its
//!   principal direction (for a 2-DoF motion, the dominant one);
//! - a two-axis joint's: the rotation about each of its two fitted axes.
//!
//! That series is smoothed in time, by a running median over
//! [`ROM_MEDIAN_FRAMES`] samples (an outlying sample or two goes) and the
//! zero-lag Butterworth low-pass of [`crate::filter`] at [`ROM_LOWPASS_HZ`],
//! and its range is the spread between its extremes, less [`ROM_TAIL_S`] of
//! samples at either end ([`smoothed_range_deg`]). The low-pass takes the
//! noise's variance down by `1.04 fc / (fs / 2)`, to 6% at 100 Hz; a
//! raised-cosine flexion over 0.6 s (the virtual hand's briefest motion)
//! keeps 98% of its range. On the virtual hand without noise every hinge's
//! and centre's range comes out within 1.2% of the simulated one; with the
//! paper's noise (1 mm uniform) within 1.8° of that, and the index PIP
//! flexing 10° reads 11.7° (17° with 1 mm Gaussian noise, 3.5 times as
//! much). Bootstrap replicates, whose frames are resampled, keep the
//! estimators' ranges.
//!
//! # Where a centre can be
//! A joint lies between its two segments, so its centre lies about as far
//! from either segment's markers as the two segments' markers lie from each
//! other, never much farther. The check ([`centre_reach_warnings`]) compares
//! the distances from the centre to the centroids of the parent's and of the
//! child's markers (at the reference frame) with the distance between those
//! two centroids, a length no fitted centre enters (a segment length taken
//! between two fitted centres grows with the error it should catch), and
//! warns above [`CENTRE_REACH_RATIO`] times it. On the virtual hand (six
//! subjects, both motions, truth and calibration alike) the largest ratio is
//! 1.01 (the TM centre from the dorsum's markers), the next 0.91 (a DIP
//! centre from its nail marker).
//!
//! # Axes that a digit's flexion shares
//! A digit flexes about nearly parallel axes. An MCP flexion axis more than
//! [`AXIS_SPLAY_MAX_DEG`] from its PIP axis, or a PIP axis as far from its
//! DIP axis, is warned about ([`axis_alignment_warnings`]): the likeliest
//! cause is a 2-DoF joint whose two axes came out swapped or turned
//! together, which the motion did not tell apart.
//!
//! # A hand's size, and its units
//! The phalanges' lengths (joint centre to joint centre) over their ratios
//! of hand length ([`super::anthropometry`]) give the hand's length, the
//! median of what each implies. A hand outside
//! [`super::anthropometry::PLAUSIBLE_HAND_LENGTH_MM`] by a factor from an
//! adult hand outside [`UNITS_FACTOR`] is named as a units or scale problem
//! with that factor (a file in cm read as mm is 10 times too large); by a
//! smaller factor, as a hand whose joints are likely misplaced; a segment
//! outside [`SEGMENT_RATIO_RANGE`] times what the hand's own length gives it
//! is named ([`scale_warnings`]).
//!
//! # Radii of a hand's size
//! A single-joint fit (`handkin center`, `handkin axis`) knows no segments;
//! it warns when markers lie farther than [`HAND_RADIUS_MAX_MM`] from the
//! fitted centre or axis ([`radius_warning`]).
//!
//! # Rigid segments
//! A tracked segment's `rigid_rms_mm` is the RMS distance of its markers from
//! its rigid template over the trial ([`handkin_fit::SegmentFrames::rms_mm`]).
//! Above [`RIGID_RMS_WARN_MM`] the cluster is not rigid, or is very noisy,
//! whatever the other segments do ([`rigid_warning`]); the calibration's
//! deformation warning already speaks of a segment well above the others.

use handkin_fit::Trajectories;
use handkin_fit::diag::{MarkerRadius, ROM_WARN_DEG, is_low_rom_warning};
use handkin_io::{FileFormat, MarkerData, Units};
use nalgebra::{Matrix3, Point3, Rotation3, SymmetricEigen, Unit, Vector3};

use crate::model::{JointId, ModelJson, SegmentId};

/// The cut-off of the low-pass applied to an angle series before its range
/// is taken, Hz: above the 1–2 Hz of the motions of a calibration trial (a
/// raised-cosine flexion over 0.6 s keeps 98% of its range), well below
/// physiological tremor (8–12 Hz) and most of the noise.
pub const ROM_LOWPASS_HZ: f64 = 3.0;

/// The running median before the low-pass, samples (odd): removes runs of
/// up to two outlying samples.
pub const ROM_MEDIAN_FRAMES: usize = 5;

/// The range of a smoothed angle series leaves out, at each end, the values
/// reached for this long in all, s (at least one sample): a sample the
/// running median missed cannot set it, and a brief excursion keeps nearly
/// all its range (a raised-cosine flexion over 0.6 s, 98%). A fraction of
/// the trial instead (the estimators' 1st–99th percentiles) would cut a
/// fixed share of a brief excursion: 5% of a 1 s flexion in a 15 s trial.
pub const ROM_TAIL_S: f64 = 0.05;

/// A joint centre farther than this many times the distance between its
/// parent's and its child's marker centroids from either is warned about.
pub const CENTRE_REACH_RATIO: f64 = 1.5;

/// A single-joint fit warns when a marker lies farther than this from the
/// fitted centre or axis, mm. A hand joint's markers lie within about half a
/// hand's length of it: the farthest are the dorsum's markers at the
/// knuckles, from the wrist centre (74 mm on the virtual adult male hand,
/// whose hand is 190 mm long; about 110 mm on a large 220 mm hand); every
/// other joint's lie within 45 mm. Markers up the forearm, fitted against
/// the hand, may lie farther: the warning says to ignore it for them. The
/// ghost sample of issue 14 put the index MCP's markers 127–138 mm from a
/// centre 135 mm off.
pub const HAND_RADIUS_MAX_MM: f64 = 120.0;

/// A segment whose markers stay farther than this (RMS, mm) from its rigid
/// template is warned about. It is several times the RMS that marker noise
/// gives a three- or four-marker cluster (σ to 1.22 σ, 0.3–0.4 mm at the
/// paper's 1 mm uniform noise and on good optical systems), and the
/// tolerance of the gap fill's rigid fill (`RIGID_TOLERANCE_MM`, 2 mm);
/// on a 20 mm phalanx cluster it is a frame orientation error of about 6°.
pub const RIGID_RMS_WARN_MM: f64 = 2.0;

/// The range of an angle series (radians, `None` where undefined, one value
/// per frame at `rate_hz`), degrees: smoothed by a running median
/// over [`ROM_MEDIAN_FRAMES`] and the low-pass at [`ROM_LOWPASS_HZ`] (each
/// run of consecutive defined frames on its own; skipped when the rate is
/// too low for that cut-off), then the spread between its values with
/// [`ROM_TAIL_S`] of samples beyond them at either end. `None` with fewer
/// than two defined frames.
pub fn smoothed_range_deg(series: &[Option<f64>], rate_hz: f64) -> Option<f64> {
    let finite: Vec<Option<f64>> = series.iter().map(|x| x.filter(|x| x.is_finite())).collect();
    let median = running_median(&finite, ROM_MEDIAN_FRAMES);
    let smooth = lowpass_series(&median, rate_hz).unwrap_or(median);
    let mut v: Vec<f64> = smooth.into_iter().flatten().collect();
    if v.len() < 2 {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let tail = if rate_hz.is_finite() && rate_hz > 0.0 {
        (ROM_TAIL_S * rate_hz).round().max(1.0) as usize
    } else {
        1
    };
    let tail = tail.min((v.len() - 1) / 2);
    Some((v[v.len() - 1 - tail] - v[tail]).to_degrees())
}

/// A running median of width `width` (odd) within each run of defined
/// values; near a run's ends the window shrinks to stay centred.
fn running_median(series: &[Option<f64>], width: usize) -> Vec<Option<f64>> {
    let half = width / 2;
    let mut out = vec![None; series.len()];
    let mut k = 0;
    let mut buf = Vec::with_capacity(width);
    while k < series.len() {
        if series[k].is_none() {
            k += 1;
            continue;
        }
        let start = k;
        while k < series.len() && series[k].is_some() {
            k += 1;
        }
        let run: Vec<f64> = series[start..k].iter().flatten().copied().collect();
        for (i, o) in out[start..k].iter_mut().enumerate() {
            let h = half.min(i).min(run.len() - 1 - i);
            buf.clear();
            buf.extend_from_slice(&run[i - h..=i + h]);
            buf.sort_by(f64::total_cmp);
            *o = Some(buf[h]);
        }
    }
    out
}

/// The series through [`crate::filter::lowpass`] at [`ROM_LOWPASS_HZ`];
/// `None` when the rate does not allow that cut-off.
fn lowpass_series(series: &[Option<f64>], rate_hz: f64) -> Option<Vec<Option<f64>>> {
    if !(rate_hz.is_finite() && ROM_LOWPASS_HZ < 0.5 * rate_hz) {
        return None;
    }
    let data = MarkerData {
        source: "angle".into(),
        labels: vec!["angle".into()],
        rate_hz,
        first_frame: 0,
        declared_units: Units::Millimetres,
        points: vec![
            series
                .iter()
                .map(|x| x.map(|x| Point3::new(x, 0.0, 0.0)))
                .collect(),
        ],
        warnings: Vec::new(),
        format: FileFormat::Trc,
        software: None,
    };
    let out = crate::filter::lowpass(&data, ROM_LOWPASS_HZ).ok()?;
    Some(out.points[0].iter().map(|p| p.map(|p| p.x)).collect())
}

/// A hinge's angle in every frame (radians, `None` where none of its
/// markers is present): the rotation about the axis through `point` along
/// `dir` of the markers `t`, the weighted mean of each marker's angle about
/// the axis measured from its mean (see the module docs).
pub fn hinge_angles(
    t: &Trajectories,
    point: &Point3<f64>,
    dir: &Unit<Vector3<f64>>,
) -> Vec<Option<f64>> {
    let a = dir.into_inner();
    let n = t.n_frames();
    let radial = |p: &Point3<f64>| {
        let d = p - point;
        d - a * a.dot(&d)
    };
    // Each marker's angle series about the axis, from its mean direction (so
    // within ±180° of it for any motion of a joint, and never wrapped).
    let mut series: Vec<(Vec<Option<f64>>, f64)> = Vec::new();
    for m in t.samples() {
        let (sum, r2, count) = m
            .iter()
            .flatten()
            .map(radial)
            .fold((Vector3::zeros(), 0.0, 0usize), |(s, r2, c), v| {
                (s + v, r2 + v.norm_squared(), c + 1)
            });
        if count == 0 || sum.norm() < 1e-9 {
            continue;
        }
        let u = sum.normalize();
        let w = a.cross(&u);
        let angles: Vec<Option<f64>> = m
            .iter()
            .map(|p| {
                p.map(|p| {
                    let v = radial(&p);
                    v.dot(&w).atan2(v.dot(&u))
                })
            })
            .collect();
        series.push((angles, r2 / count as f64));
    }
    if series.is_empty() {
        return vec![None; n];
    }
    // Offsets from the frames where every marker is present (so that a gap
    // in one marker does not shift the mean), else from each marker's own.
    let common: Vec<usize> = (0..n)
        .filter(|&k| series.iter().all(|(s, _)| s[k].is_some()))
        .collect();
    let offsets: Vec<f64> = series
        .iter()
        .map(|(s, _)| {
            let vals: Vec<f64> = if common.len() >= handkin_fit::MIN_FRAMES {
                common.iter().filter_map(|&k| s[k]).collect()
            } else {
                s.iter().flatten().copied().collect()
            };
            vals.iter().sum::<f64>() / vals.len().max(1) as f64
        })
        .collect();
    (0..n)
        .map(|k| {
            let (mut sum, mut weight) = (0.0, 0.0);
            for ((s, w), off) in series.iter().zip(&offsets) {
                if let Some(x) = s[k] {
                    sum += w * (x - off);
                    weight += w;
                }
            }
            (weight > 0.0).then(|| sum / weight)
        })
        .collect()
}

/// Each frame's least-squares rotation of the markers `t` about the fixed
/// point `c`, from the frame with the most markers present (the first such);
/// with one marker, the smallest rotation that takes it there. `None` where
/// no marker is present.
pub fn rotations_about(t: &Trajectories, c: &Point3<f64>) -> Vec<Option<Matrix3<f64>>> {
    let n = t.n_frames();
    let present = |k: usize| t.samples().iter().filter(|m| m[k].is_some()).count();
    let Some(reference) = (0..n).max_by_key(|&k| (present(k), std::cmp::Reverse(k))) else {
        return Vec::new();
    };
    let refs: Vec<Option<Vector3<f64>>> = t
        .samples()
        .iter()
        .map(|m| m[reference].map(|p| p - c))
        .collect();
    (0..n)
        .map(|k| {
            let pairs: Vec<(Vector3<f64>, Vector3<f64>)> = t
                .samples()
                .iter()
                .zip(&refs)
                .filter_map(|(m, r)| Some(((*r)?, m[k]? - c)))
                .collect();
            rotation_about_point(&pairs)
        })
        .collect()
}

/// The rotations of the rigid cluster `t` (three or more markers) in the
/// frame `t` is given in, from its tracked technical frame; `None` for fewer
/// markers or a cluster that cannot be tracked.
pub fn cluster_rotations(t: &Trajectories) -> Option<Vec<Option<Matrix3<f64>>>> {
    if t.samples().len() < 3 {
        return None;
    }
    let sf = handkin_fit::track_segment(t).ok()?;
    Some(
        sf.lab_from_segment
            .iter()
            .map(|p| p.map(|p| p.rotation.to_rotation_matrix().into_inner()))
            .collect(),
    )
}

/// Rotation vectors of `rotations` about their mean rotation (the chordal
/// mean), in the frame the rotations are given in.
pub fn about_mean(rotations: &[Option<Matrix3<f64>>]) -> Vec<Option<Vector3<f64>>> {
    let defined: Vec<Matrix3<f64>> = rotations.iter().flatten().copied().collect();
    if defined.is_empty() {
        return vec![None; rotations.len()];
    }
    let mean = handkin_fit::two_axis::mean_rotation(&defined);
    rotations
        .iter()
        .map(|r| r.map(|r| Rotation3::from_matrix_unchecked(r * mean.transpose()).scaled_axis()))
        .collect()
}

/// The principal direction (largest eigenvalue of the uncentred scatter) of
/// rotation vectors.
pub fn principal_direction(omegas: &[Option<Vector3<f64>>]) -> Vector3<f64> {
    let m = omegas
        .iter()
        .flatten()
        .fold(Matrix3::zeros(), |m, w| m + w * w.transpose());
    let eig = SymmetricEigen::new(m);
    let k = eig.eigenvalues.imax();
    eig.eigenvectors.column(k).into_owned()
}

/// The components of rotation vectors along `dir`, radians.
pub fn along(omegas: &[Option<Vector3<f64>>], dir: &Vector3<f64>) -> Vec<Option<f64>> {
    omegas.iter().map(|w| w.map(|w| w.dot(dir))).collect()
}

/// The least-squares rotation taking each reference vector onto its current
/// one (both from the fixed point); with one pair, the smallest such
/// rotation. `None` with no pair or a degenerate one.
fn rotation_about_point(pairs: &[(Vector3<f64>, Vector3<f64>)]) -> Option<Matrix3<f64>> {
    match pairs {
        [] => None,
        [(r, v)] => {
            if r.norm() < 1e-9 || v.norm() < 1e-9 {
                return None;
            }
            let axis = r.cross(v);
            let angle = axis.norm().atan2(r.dot(v));
            Some(match Unit::try_new(axis, 1e-12) {
                Some(axis) => Rotation3::from_axis_angle(&axis, angle).into_inner(),
                None => Matrix3::identity(),
            })
        }
        _ => {
            let h = pairs
                .iter()
                .fold(Matrix3::zeros(), |h, (r, v)| h + v * r.transpose());
            let svd = h.svd(true, true);
            let (u, vt) = (svd.u?, svd.v_t?);
            let d = (u * vt).determinant().signum();
            Some(u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * vt)
        }
    }
}

/// The range of motion of a hinge fit to the markers `t` (in the parent's
/// frame, sampled at `rate_hz`), degrees: for a cluster of three or more
/// markers, its tracked rotation's component along the fitted direction
/// (which no error of the axis's point changes); for fewer, the markers'
/// angle about the fitted axis ([`hinge_angles`]); smoothed in time
/// ([`smoothed_range_deg`]).
pub fn hinge_rom_deg(
    t: &Trajectories,
    point: &Point3<f64>,
    dir: &Unit<Vector3<f64>>,
    rate_hz: f64,
) -> Option<f64> {
    let series = match cluster_rotations(t) {
        Some(r) => along(&about_mean(&r), dir),
        None => hinge_angles(t, point, dir),
    };
    smoothed_range_deg(&series, rate_hz)
}

/// The range of motion of a centre fit to the markers `t` (in the parent's
/// frame, sampled at `rate_hz`), degrees: their rotation (tracked, for a
/// cluster of three or more markers; else about the fitted centre,
/// [`rotations_about`]) as rotation vectors about the mean rotation, along
/// their principal direction, smoothed in time ([`smoothed_range_deg`]).
pub fn centre_rom_deg(t: &Trajectories, c: &Point3<f64>, rate_hz: f64) -> Option<f64> {
    let rotations = cluster_rotations(t).unwrap_or_else(|| rotations_about(t, c));
    let omegas = about_mean(&rotations);
    smoothed_range_deg(&along(&omegas, &principal_direction(&omegas)), rate_hz)
}

/// Replaces a fit's warning of a range below [`ROM_WARN_DEG`] (the
/// estimator's, on its unsmoothed range `raw_deg`) by one on the robust range
/// `rom_deg`: removed when the robust range is not below it, and added when
/// it is. `errors` is what to expect (`"centre errors of several mm"`).
pub fn restate_rom_warning(warnings: &mut Vec<String>, rom_deg: f64, raw_deg: f64, errors: &str) {
    warnings.retain(|w| !is_low_rom_warning(w));
    if rom_deg < ROM_WARN_DEG {
        warnings.push(format!(
            "range of motion {rom_deg:.1} deg (the fitted rotation, low-passed at {ROM_LOWPASS_HZ} Hz; \
             {raw_deg:.1} deg from the raw samples) is below {ROM_WARN_DEG} deg: expect {errors}"
        ));
    }
}

/// The warning for markers farther than [`HAND_RADIUS_MAX_MM`] from a
/// fitted centre (`what` = `"centre"`) or axis (`"axis"`), naming each with
/// its mean distance; `None` when every marker is nearer.
pub fn radius_warning(markers: &[MarkerRadius], what: &str) -> Option<String> {
    let far: Vec<String> = markers
        .iter()
        .filter(|m| m.mean_radius_mm > HAND_RADIUS_MAX_MM)
        .map(|m| format!("{} {:.1} mm", m.label, m.mean_radius_mm))
        .collect();
    (!far.is_empty()).then(|| {
        format!(
            "marker{} beyond a hand's scale from the fitted {what} ({}; a hand joint's markers lie within \
             {HAND_RADIUS_MAX_MM} mm of it): the {what} is likely wrong (an outlying sample, a mislabelled \
             marker, or markers that do not turn about one {what}); ignore this for markers up the forearm \
             or a joint larger than a hand's",
            if far.len() == 1 { "" } else { "s" },
            far.join(", ")
        )
    })
}

/// The warning for a cluster whose markers stay farther than
/// [`RIGID_RMS_WARN_MM`] from their rigid template, `None` below it. `what`
/// names it (`"segment index_pp"`, `"the frame of A,B,C"`); `carried` lists
/// what is fitted in its frame, if anything.
pub fn rigid_warning(what: &str, rigid_rms_mm: f64, carried: &str) -> Option<String> {
    (rigid_rms_mm > RIGID_RMS_WARN_MM).then(|| {
        format!(
            "{what}: its markers keep to their rigid shape only within {rigid_rms_mm:.2} mm RMS (rigid_rms_mm), \
             above {RIGID_RMS_WARN_MM} mm: the cluster is not rigid (skin artefact, a loose, sliding or \
             mislabelled marker, an outlying sample) or very noisy, and its frame with it{carried}"
        )
    })
}

/// The most, in degrees, that a digit's consecutive flexion axes may lie
/// apart before [`axis_alignment_warnings`] warns.
pub const AXIS_SPLAY_MAX_DEG: f64 = 30.0;

/// The range, as a multiple of the length a hand of its size gives it, of a
/// segment that [`scale_warnings`] lets pass.
pub const SEGMENT_RATIO_RANGE: (f64, f64) = (0.5, 1.8);

/// The factors of an adult hand's size between which an implausible hand
/// is put down to misplaced joints rather than units: wrong units give 2.54
/// (inches read as cm), 10 or more.
pub const UNITS_FACTOR: (f64, f64) = (0.55, 1.8);

/// Warnings for a digit's consecutive flexion axes more than
/// [`AXIS_SPLAY_MAX_DEG`] apart (see the module docs), for every method.
pub fn axis_alignment_warnings(model: &ModelJson) -> Vec<String> {
    let flexion = |j: JointId| {
        model
            .joints
            .get(&j.id())
            .map(|x| Vector3::from(x.axes.flexion))
            .and_then(|v| v.try_normalize(1e-12))
    };
    let mut pairs = vec![(JointId::ThumbMcp, JointId::ThumbIp)];
    for f in crate::model::Finger::ALL {
        pairs.push((JointId::Mcp(f), JointId::Pip(f)));
        pairs.push((JointId::Pip(f), JointId::Dip(f)));
    }
    pairs
        .into_iter()
        .filter_map(|(a, b)| {
            let (u, v) = (flexion(a)?, flexion(b)?);
            let deg = u.dot(&v).abs().clamp(0.0, 1.0).acos().to_degrees();
            (deg > AXIS_SPLAY_MAX_DEG).then(|| {
                let twin = if a.dof() == 2 {
                    format!(
                        "; its flexion and abduction axes may be swapped or turned together (check {a}'s \
                         abduction axis, and record a trial that moves its two degrees of freedom apart)"
                    )
                } else {
                    String::new()
                };
                format!(
                    "{a} flexion axis: {deg:.0} deg from the {b} flexion axis, above {AXIS_SPLAY_MAX_DEG:.0}: a \
                     digit flexes about nearly parallel axes{twin}"
                )
            })
        })
        .collect()
}

/// The phalanges' centre-to-centre lengths the model gives, mm.
fn segment_lengths(model: &ModelJson) -> Vec<(SegmentId, f64)> {
    // A joint the hand's proportions place (a chain's `determined: "prior"`)
    // measures nothing: its place came from the hand's size.
    let centre = |j: JointId| {
        model
            .joints
            .get(&j.id())
            .filter(|x| x.determined.as_deref() != Some("prior"))
            .map(|x| Vector3::from(x.center))
    };
    let mut pairs = vec![
        (SegmentId::ThumbMc, JointId::ThumbTm, JointId::ThumbMcp),
        (SegmentId::ThumbPp, JointId::ThumbMcp, JointId::ThumbIp),
    ];
    for f in crate::model::Finger::ALL {
        pairs.push((SegmentId::Pp(f), JointId::Mcp(f), JointId::Pip(f)));
        pairs.push((SegmentId::Mp(f), JointId::Pip(f), JointId::Dip(f)));
    }
    pairs
        .into_iter()
        .filter_map(|(s, a, b)| Some((s, (centre(b)? - centre(a)?).norm())))
        .collect()
}

/// Warnings for a hand whose size says its units are wrong, and for
/// segments whose length no hand of its size has (see the module docs).
pub fn scale_warnings(model: &ModelJson) -> Vec<String> {
    use super::anthropometry::{
        PLAUSIBLE_HAND_LENGTH_MM, REFERENCE_HAND_LENGTH_MM, expected_length_mm, hand_length_from,
    };
    let lengths = segment_lengths(model);
    let Some(hand) = hand_length_from(&lengths) else {
        return Vec::new();
    };
    let mut out = Vec::new();
    let (lo, hi) = PLAUSIBLE_HAND_LENGTH_MM;
    let factor = hand / REFERENCE_HAND_LENGTH_MM;
    if !(lo..=hi).contains(&hand) && (UNITS_FACTOR.0..=UNITS_FACTOR.1).contains(&factor) {
        // Too large or small for a hand, but by no factor that units give:
        // joints misplaced, more likely than a scale.
        out.push(format!(
            "hand size: the hand measures {hand:.0} mm from wrist crease to fingertip by its phalanges, outside \
             the {lo:.0}-{hi:.0} mm of a plausible hand, though by no factor that wrong units give ({factor:.2} \
             times an adult's): some of its joints are likely misplaced (see the other warnings), or the \
             file's scale is off (--scale F rescales it)"
        ));
        return out;
    }
    if !(lo..=hi).contains(&hand) {
        out.push(format!(
            "units or scale: the hand measures {hand:.0} mm from wrist crease to fingertip by its phalanges, \
             {factor:.2} times an adult hand ({REFERENCE_HAND_LENGTH_MM:.0} mm; a plausible hand is {lo:.0}-{hi:.0} \
             mm): check the file's units (a file in cm read as mm is 10 times too large, in inches read as cm \
             2.54 times), and read it in its true units (--units mm|cm|m) or rescale it (--scale F)"
        ));
        return out;
    }
    let (a, b) = SEGMENT_RATIO_RANGE;
    for (seg, l) in lengths {
        let Some(want) = expected_length_mm(seg, hand) else {
            continue;
        };
        let r = l / want;
        if !(a..=b).contains(&r) {
            out.push(format!(
                "{seg}: {l:.1} mm between its joint centres, {r:.2} times the {want:.0} mm a hand of this size \
                 ({hand:.0} mm) gives it, outside {a}-{b}: one of its joints is likely misplaced"
            ));
        }
    }
    out
}

/// The reason [`centre_reach_warnings`] gives, by which its warnings are known.
const REACH_REASON: &str = "a joint lies between its two segments";

/// Whether `warning` is one of [`centre_reach_warnings`].
pub fn is_centre_reach_warning(warning: &str) -> bool {
    warning.contains(REACH_REASON) && warning.contains(" centre: it lies ")
}

/// The reach rule (see the module docs): the distance between the two
/// segments' marker centroids, and each segment whose centroid lies farther
/// than [`CENTRE_REACH_RATIO`] times that from the centre `c`, with its
/// distance; `None` when none does, or the distance between is not positive.
pub(crate) fn out_of_reach(
    c: &Point3<f64>,
    sides: [(SegmentId, Point3<f64>); 2],
) -> Option<(f64, Vec<(SegmentId, f64)>)> {
    let between = (sides[0].1 - sides[1].1).norm();
    if !(between.is_finite() && between > 0.0) {
        return None;
    }
    let far: Vec<(SegmentId, f64)> = sides
        .into_iter()
        .map(|(seg, at)| (seg, (c - at).norm()))
        .filter(|(_, d)| *d > CENTRE_REACH_RATIO * between)
        .collect();
    (!far.is_empty()).then_some((between, far))
}

/// Warnings for joint centres that lie farther from either segment's markers
/// than [`CENTRE_REACH_RATIO`] times the distance between the two segments'
/// marker centroids, at the reference frame (see the module docs). Segments
/// without markers or a frame to place them are skipped.
pub fn centre_reach_warnings(model: &ModelJson) -> Vec<String> {
    let mut out = Vec::new();
    for j in JointId::all() {
        let Some(joint) = model.joints.get(&j.id()) else {
            continue;
        };
        let (Some(parent), Some(child)) = (
            segment_centroid(model, j.parent()),
            segment_centroid(model, j.child()),
        ) else {
            continue;
        };
        let c = Point3::from(joint.center);
        let Some((between, far)) = out_of_reach(&c, [(j.parent(), parent), (j.child(), child)])
        else {
            continue;
        };
        let distances: Vec<String> = far
            .iter()
            .map(|(seg, d)| format!("{d:.1} mm from the markers of {seg}"))
            .collect();
        let ratios: Vec<String> = far
            .iter()
            .map(|(_, d)| format!("{:.1}", d / between))
            .collect();
        out.push(format!(
            "{} centre: it lies {} (their centroid{}), {} times the {between:.1} mm between the markers of {} and \
             of {}, above {CENTRE_REACH_RATIO}: {REACH_REASON}, so the centre is likely wrong (an outlying \
             sample, a mislabelled marker, or too little motion)",
            super::joint_name(j),
            distances.join(" and "),
            if far.len() == 1 { "" } else { "s" },
            ratios.join(" and "),
            j.parent(),
            j.child()
        ));
    }
    out
}

/// The centroid of a segment's markers in the lab at the reference frame,
/// placed by its own technical frame or, for a one-marker segment, by its
/// parent's (as the model file gives it).
fn segment_centroid(model: &ModelJson, seg: crate::model::SegmentId) -> Option<Point3<f64>> {
    let s = model.segments.get(&seg.id())?;
    if s.markers.is_empty() {
        return None;
    }
    let frame = match &s.lab_from_segment {
        Some(f) => f,
        None => {
            let j = JointId::with_child(seg)?;
            model
                .segments
                .get(&j.parent().id())?
                .lab_from_segment
                .as_ref()?
        }
    };
    let place = crate::angles::frame_isometry(frame);
    let sum: Vector3<f64> = s
        .markers
        .values()
        .map(|p| (place * Point3::from(*p)).coords)
        .sum();
    Some(Point3::from(sum / s.markers.len() as f64))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_running_median_drops_a_ghost_and_keeps_a_ramp() {
        let mut s: Vec<Option<f64>> = (0..20).map(|k| Some(k as f64)).collect();
        s[7] = Some(100.0);
        s[12] = None;
        let m = running_median(&s, 5);
        // The ghost gives way to its neighbours (the median of 5, 6, 100, 8, 9).
        assert_eq!(m[7], Some(8.0));
        assert_eq!(m[6], Some(6.0));
        assert_eq!(m[12], None);
        assert_eq!(m[0], Some(0.0));
        assert_eq!(m[19], Some(19.0));
    }

    #[test]
    fn a_smooth_sweep_keeps_its_range() {
        // 40 deg raised cosine over 1 s at 100 Hz, still for 1 s either side.
        let s: Vec<Option<f64>> = (0..300)
            .map(|k| {
                let t = k as f64 / 100.0 - 1.0;
                let x = if (0.0..1.0).contains(&t) {
                    0.5 * (1.0 - (std::f64::consts::TAU * t).cos())
                } else {
                    0.0
                };
                Some(40f64.to_radians() * x)
            })
            .collect();
        let r = smoothed_range_deg(&s, 100.0).unwrap();
        assert!(r > 39.0 && r <= 40.0, "{r}");
    }
}
