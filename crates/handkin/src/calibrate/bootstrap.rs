//! Confidence regions: the block bootstrap and the noise-injection bias.
//!
//! Takes the main calibration (its tracked segments, its chain and the
//! residual series of its fits); refits the chain on block-resampled frames,
//! with the reference pose redrawn, and on the trial with fresh noise added;
//! gives every joint's confidence regions (centre ellipsoid, axis cones,
//! centred on the bias-corrected estimate), how they were made
//! ([`BootstrapInfo`]), and warnings for failed replicates.

use std::collections::BTreeMap;

use handkin_fit::{SegmentFrames, fit_rigid};
use handkin_io::MarkerData;
use nalgebra::{Isometry3, Point3, Unit, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::model::{JointId, SegmentId};
use crate::seed::splitmix64;
use crate::uncertainty::{
    BootstrapInfo, JointConfidence, LEVEL, MIN_REPLICATES, MODEL_ERROR_DEG, MODEL_ERROR_MM,
    block_indices, block_length, cone, decorrelation_lag, ellipsoid, normal3,
};

use super::chain::{Solution, Solved, solve};
use super::reference::{aligned_pose, segment_noise_sd, window_variance_factor};
use super::{CalMethod, Calib, CalibrationOptions, Extras, MarkerAtStart, Starts};

/// One replicate's estimates: centre, flexion axis and abduction axis of every joint, lab at frame 0.
type Replicate = BTreeMap<JointId, (Point3<f64>, Unit<Vector3<f64>>, Option<Unit<Vector3<f64>>>)>;

/// The seed of bootstrap replicate `r`.
fn replicate_seed(base: u64, r: usize) -> u64 {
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
pub(super) fn run_bootstrap(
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
        CalMethod::Esm | CalMethod::Geometric | CalMethod::Chain => CalMethod::Geometric,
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
                splitmix64(seed),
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
            // Each joint's zero redrawn too, from the wrist outwards: the
            // child turned onto its (redrawn) parent by the relative rotation
            // at frame 0, with fresh noise of that estimate's own size, and
            // each one-marker segment's markers likewise.
            for j in JointId::all() {
                let (parent, child) = (j.parent(), j.child());
                if let (Some((rel0, se)), Some(p), Some(ch)) = (
                    c.relative0.get(&child),
                    poses.get(&parent).copied(),
                    poses.get(&child).copied(),
                ) {
                    let turn =
                        UnitQuaternion::from_scaled_axis(normal3(&mut rng).component_mul(se));
                    let (moved, pose) = aligned_pose((parent, &p), (child, &ch), &(rel0 * turn));
                    poses.insert(moved, pose);
                }
            }
            let marker0: BTreeMap<SegmentId, Vec<MarkerAtStart>> = c
                .marker0
                .iter()
                .map(|(seg, ms)| {
                    let redrawn = ms
                        .iter()
                        .map(|(p, se)| (p + normal3(&mut rng).component_mul(se), *se))
                        .collect();
                    (*seg, redrawn)
                })
                .collect();
            let data = resample(c.data, &idx);
            let cr = Calib {
                data: &data,
                raw: &data,
                protocol: c.protocol,
                opts: &rep_opts,
                frames,
                pose0: poses,
                windows: c.windows.clone(),
                relative0: c.relative0.clone(),
                marker0,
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
                center: ellipsoid(&centers, &bc, MODEL_ERROR_MM),
                flexion: cone(&est.flexion, &flex, &bf, MODEL_ERROR_DEG),
                abduction: est
                    .abduction
                    .and_then(|a| cone(&a, &abd, &ba, MODEL_ERROR_DEG)),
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
        // With the calibration's own frames, its reference poses and zeros
        // too; without, the replicate tracks and finds its own.
        fn kept<T: Clone + Default>(keep: bool, v: &T) -> T {
            if keep { v.clone() } else { T::default() }
        }
        let keep = frames.is_some();
        let mut cr = Calib {
            data,
            raw: data,
            protocol: c.protocol,
            opts,
            frames: frames.cloned().unwrap_or_default(),
            pose0: kept(keep, &c.pose0),
            windows: kept(keep, &c.windows),
            relative0: kept(keep, &c.relative0),
            marker0: kept(keep, &c.marker0),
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
