//! One joint fitted from a trial: the markers that move, optionally expressed
//! in the technical frame of the segment they move against.

use handkin_fit::{
    AxisFit, AxisOptions, CenterFit, CenterOptions, SegmentFrames, Trajectories,
    express_in_segment, fit_axis, fit_center, track_segment,
};
use handkin_io::MarkerData;
use nalgebra::{Isometry3, Point3, Unit, Vector3};
use serde::Serialize;

use crate::error::Error;
use crate::trial;

/// The proximal segment's technical frame, as used by a fit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FrameInfo {
    /// The labels that define it.
    pub markers: Vec<String>,
    /// Their positions in the technical frame (the rigid reference shape,
    /// the mean over the trial), in the order of `markers`, mm.
    pub reference_shape: Vec<Point3<f64>>,
    /// The 0-based frame whose pose maps the estimate to the lab.
    pub reference_frame: usize,
    /// `lab_from_segment` at that frame.
    pub lab_from_segment: Isometry3<f64>,
    /// RMS misfit of the rigid reference shape over the trial, mm.
    pub rigid_rms_mm: f64,
    /// Frames in which the frame could not be built (fewer than three markers).
    pub undefined_frames: usize,
}

/// A centre fitted from a file.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct JointCenter {
    /// The centre in the lab at the reference frame (or in the file's frame without a segment), mm.
    pub center_lab: Point3<f64>,
    /// The centre in the segment's technical frame, when one is used.
    pub center_in_segment: Option<Point3<f64>>,
    /// The proximal segment, when one is used.
    pub frame: Option<FrameInfo>,
    /// The estimator's result, in the frame it was fitted in.
    pub fit: CenterFit,
}

/// An axis fitted from a file.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct JointAxis {
    /// A point of the axis in the lab at the reference frame (or in the file's frame), mm.
    pub point_lab: Point3<f64>,
    /// The axis direction in the same frame.
    pub direction_lab: Unit<Vector3<f64>>,
    /// The point in the segment's technical frame, when one is used.
    pub point_in_segment: Option<Point3<f64>>,
    /// The direction in the segment's technical frame, when one is used.
    pub direction_in_segment: Option<Unit<Vector3<f64>>>,
    /// The proximal segment, when one is used.
    pub frame: Option<FrameInfo>,
    /// The estimator's result, in the frame it was fitted in.
    pub fit: AxisFit,
}

fn prepare(
    data: &MarkerData,
    moving: &[String],
    frame: Option<&[String]>,
) -> Result<(Trajectories, Option<(SegmentFrames, FrameInfo)>), Error> {
    let t = trial::select(data, moving)?;
    let Some(frame) = frame else {
        return Ok((t, None));
    };
    if let Some(dup) = moving.iter().find(|m| frame.contains(m)) {
        return Err(Error::new(
            crate::error::ErrorKind::Request,
            format!(
                "{}: marker {dup:?} is both moving and in the frame",
                data.source
            ),
        ));
    }
    let ft = trial::select(data, frame)?;
    let seg = track_segment(&ft).map_err(|e| {
        Error::fit(
            format!("{}: frame markers {}", data.source, frame.join(",")),
            e,
        )
    })?;
    let local = express_in_segment(&t, &seg).map_err(|e| Error::fit(&data.source, e))?;
    let (j, lab_from_segment) = seg
        .first_defined()
        .ok_or_else(|| Error::new(crate::error::ErrorKind::Request, "segment never defined"))?;
    let info = FrameInfo {
        markers: frame.to_vec(),
        reference_shape: seg.reference.clone(),
        reference_frame: j,
        lab_from_segment,
        rigid_rms_mm: seg.rms_mm,
        undefined_frames: seg.undefined_frames(),
    };
    Ok((local, Some((seg, info))))
}

/// The warning for frames in which the proximal frame could not be built, if any.
fn undefined_warning(info: &FrameInfo, seg: &SegmentFrames) -> Option<String> {
    (info.undefined_frames > 0).then(|| {
        format!(
            "the frame of {} is undefined in {} of {} frames (fewer than three markers): those frames were skipped",
            info.markers.join(","),
            info.undefined_frames,
            seg.lab_from_segment.len()
        )
    })
}

fn context(data: &MarkerData, moving: &[String]) -> String {
    format!("{}: markers {}", data.source, moving.join(","))
}

/// Fits the centre about which `moving` rotate, in the frame of `frame` if given.
///
/// # Errors
/// [`crate::ErrorKind::UnknownMarker`] for labels not in the file;
/// [`crate::ErrorKind::Fit`] when the frame cannot be built or the estimator
/// refuses the data (the message names the file and markers).
pub fn fit_center_in(
    data: &MarkerData,
    moving: &[String],
    frame: Option<&[String]>,
    opts: &CenterOptions,
) -> Result<JointCenter, Error> {
    let (t, seg) = prepare(data, moving, frame)?;
    let mut fit = fit_center(&t, opts).map_err(|e| Error::fit(context(data, moving), e))?;
    let Some((seg, info)) = seg else {
        return Ok(JointCenter {
            center_lab: fit.center,
            center_in_segment: None,
            frame: None,
            fit,
        });
    };
    if let Some(w) = undefined_warning(&info, &seg) {
        fit.warnings.push(w);
    }
    Ok(JointCenter {
        center_lab: info.lab_from_segment * fit.center,
        center_in_segment: Some(fit.center),
        frame: Some(info),
        fit,
    })
}

/// Fits the hinge axis about which `moving` rotate, in the frame of `frame` if given.
///
/// # Errors
/// As [`fit_center_in`].
pub fn fit_axis_in(
    data: &MarkerData,
    moving: &[String],
    frame: Option<&[String]>,
    opts: &AxisOptions,
) -> Result<JointAxis, Error> {
    let (t, seg) = prepare(data, moving, frame)?;
    let mut fit = fit_axis(&t, opts).map_err(|e| Error::fit(context(data, moving), e))?;
    let Some((seg, info)) = seg else {
        return Ok(JointAxis {
            point_lab: fit.point,
            direction_lab: fit.direction,
            point_in_segment: None,
            direction_in_segment: None,
            frame: None,
            fit,
        });
    };
    if let Some(w) = undefined_warning(&info, &seg) {
        fit.warnings.push(w);
    }
    Ok(JointAxis {
        point_lab: info.lab_from_segment * fit.point,
        direction_lab: Unit::new_normalize(
            info.lab_from_segment.rotation * fit.direction.into_inner(),
        ),
        point_in_segment: Some(fit.point),
        direction_in_segment: Some(fit.direction),
        frame: Some(info),
        fit,
    })
}

/// A single centre's 95% confidence region and how it was made (see
/// [`center_region`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CenterRegion {
    /// The ellipsoid, in the frame the centre was fitted in (the proximal
    /// segment's technical frame, or the file's frame without one).
    pub ellipsoid: crate::uncertainty::Ellipsoid,
    /// Replicates asked for, and those that succeeded.
    pub replicates: usize,
    /// Replicates whose fit succeeded.
    pub succeeded: usize,
    /// Frames per block.
    pub block_frames: usize,
    /// The noise added in the noise-injection replicates, σ per coordinate, mm.
    pub noise_sd_mm: f64,
}

/// The 95% confidence region of the centre about which `moving` rotate, in
/// the frame of `frame` if given: the bootstrap of [`crate::uncertainty`]
/// for one joint. `replicates` local block-bootstrap replicates of the
/// (local) trajectories give the covariance, and half as many
/// noise-injection replicates (Gaussian noise of σ = the fit's residual RMS,
/// one component of the noise) the bias that noise gives. The blocks are
/// drawn over the whole trial, not within strata as for the hand. Every replicate is
/// refitted with the geometric fit (CFS for a CFS fit), which minimises the
/// same cost as ESM. The reference pose does not enter: the region is in the
/// frame the centre was fitted in. `None` when fewer than
/// [`crate::uncertainty::MIN_REPLICATES`] replicates succeed.
///
/// # Errors
/// As [`fit_center_in`].
pub fn center_region(
    data: &MarkerData,
    moving: &[String],
    frame: Option<&[String]>,
    opts: &CenterOptions,
    fit: &CenterFit,
    replicates: usize,
    seed: u64,
) -> Result<Option<CenterRegion>, Error> {
    use crate::uncertainty::{block_indices, block_length, decorrelation_lag, ellipsoid};
    use handkin_fit::{CenterMethod, estimate_center};
    use rand::SeedableRng;
    use rayon::prelude::*;

    let (t, _) = prepare(data, moving, frame)?;
    let n = t.n_frames();
    let residual = crate::uncertainty::sphere_residuals(&t, &fit.center);
    let block = block_length(n, decorrelation_lag(&residual));
    let refit = CenterOptions {
        method: if opts.method == CenterMethod::Cfs {
            CenterMethod::Cfs
        } else {
            CenterMethod::Geometric
        },
        ..*opts
    };
    let with_samples = |samples: Vec<Vec<Option<Point3<f64>>>>| {
        Trajectories::new(t.labels().to_vec(), samples)
            .ok()
            .and_then(|tr| estimate_center(&tr, &refit).ok())
            .map(|e| e.center)
    };
    let mix = crate::seed::splitmix64;
    let centres: Vec<Point3<f64>> = (0..replicates)
        .into_par_iter()
        .filter_map(|r| {
            // One stratum: a single joint's trial is one motion throughout (see
            // DESIGN.md on why strata would make its regions too small).
            let idx = block_indices(n, block, None, mix(mix(seed ^ 0x4A4F_494E) ^ r as u64));
            with_samples(
                t.samples()
                    .iter()
                    .map(|m| idx.iter().map(|&f| m[f]).collect())
                    .collect(),
            )
        })
        .collect();
    let sigma = fit.rms_mm;
    let base = estimate_center(&t, &refit).map(|e| e.center).ok();
    let noisy: Vec<Point3<f64>> = (0..replicates.div_ceil(2))
        .into_par_iter()
        .filter_map(|r| {
            let mut rng =
                rand_chacha::ChaCha8Rng::seed_from_u64(mix(mix(seed ^ 0x4E4F_4953) ^ r as u64));
            with_samples(
                t.samples()
                    .iter()
                    .map(|m| {
                        m.iter()
                            .map(|p| p.map(|p| p + crate::uncertainty::normal3(&mut rng) * sigma))
                            .collect()
                    })
                    .collect(),
            )
        })
        .collect();
    let bias = match base {
        Some(b) if noisy.len() >= crate::uncertainty::MIN_REPLICATES => {
            noisy.iter().map(|p| p.coords).sum::<Vector3<f64>>() / noisy.len() as f64 - b.coords
        }
        _ => Vector3::zeros(),
    };
    Ok(ellipsoid(&centres, &bias, 0.0).map(|e| CenterRegion {
        ellipsoid: e,
        replicates,
        succeeded: centres.len(),
        block_frames: block,
        noise_sd_mm: sigma,
    }))
}
