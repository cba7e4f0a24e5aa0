//! How far to trust each calibrated joint: 95% confidence regions for its
//! centre (an ellipsoid, mm) and axes (elliptical cones, degrees), from a
//! moving-block bootstrap over time.
//!
//! # The bootstrap
//! A calibration trial is a time series: neighbouring frames share their
//! noise's slow part (soft-tissue artefact moves with the motion, filters
//! smooth the markers), so frames cannot be resampled one by one without
//! understating the spread. And it is not stationary: each joint moves in
//! its own phase of the trial. Each replicate therefore refits every joint,
//! through the whole chain of the calibration (so that a PIP centre, a foot
//! of a perpendicular from the MCP centre, carries the MCP's uncertainty), on:
//!
//! - **frames resampled by a local block bootstrap** ([`block_indices`]): the
//!   trial is cut into strata of [`STRATUM_BLOCKS`] blocks and each stratum is
//!   refilled with blocks of `l` frames drawn within it, so that every phase
//!   of the motion keeps its frames. The block length ([`block_length`]) is
//!   `l = max(⌈n^{1/3}⌉, τ)`, capped at `n / 5`, where `n` is the number of
//!   frames and `τ` the lag at which the autocorrelation of the fits'
//!   residual series first falls below 1/e, averaged over the fits. `n^{1/3}`
//!   is the order that minimises the error of a block-bootstrap variance
//!   (Hall, Horowitz and Jing 1995); `τ` keeps blocks at least as long as the
//!   residuals stay correlated;
//! - **the reference pose redrawn**: the model is given in the lab at frame
//!   0, through each segment's template placed on frame 0's noisy markers,
//!   an error no resampling of frames can see. Each replicate places the
//!   template at frame 0, adds Gaussian noise of the segment's own σ (from
//!   its template fit) and fits the pose again; each joint's zero (the
//!   child's rotation relative to its parent at frame 0, estimated from the
//!   start of the trial) is redrawn with its own standard error.
//!
//! Half as many more replicates estimate **the bias that noise gives**:
//! fresh Gaussian noise of the trial's own σ is added to every marker, the
//! segments are tracked again and every joint refitted; the mean change from
//! the unperturbed refit is the bias estimate (the idea of SIMEX: adding
//! noise adds its bias again). It enters the regions, not the estimates.
//!
//! Replicates refit with the geometric fit (CFS for a CFS calibration),
//! starting from the main fit's answer. Each has its own seed, derived from
//! the base seed and its index only; they run in parallel and are gathered
//! in order, so the regions do not depend on the threads.
//!
//! # The regions
//! From the `R` replicate estimates, the sample covariance `S` (about their
//! mean, with `R − 1`) gives a normal-theory region about the calibration's
//! own estimate, of squared radius `k²` = [`prediction_radius2`]: Hotelling's
//! prediction radius for a covariance estimated from `R` replicates, which
//! tends to χ²(0.95) as `R` grows (χ²₃ = 7.815, χ²₂ = 5.991) and is larger
//! for few (p = 3: 8.93 at R = 50, 15.3 at R = 12):
//! - centre: `(x − ĉ)ᵀ S⁻¹ (x − ĉ) ≤ k²`, an ellipsoid whose semi-axes are
//!   `sqrt(k² λ_k)` along the eigenvectors of `S`;
//! - axis: each replicate axis is turned to the estimate's side and written
//!   as two small angles in the plane normal to the estimate; their 2×2
//!   covariance gives `wᵀ S⁻¹ w ≤ k²` (two dimensions), an elliptical cone. Its
//!   larger semi-axis is the cone's half-angle. A semi-axis is at most 90°:
//!   a cone that wide says that the data do not determine the axis.
//!
//! `S` is the block replicates' covariance plus `b bᵀ` (b the noise bias), a
//! round-off floor ([`CENTER_FLOOR_MM`], [`AXIS_FLOOR_RAD`]) and, in a
//! whole-hand calibration, a model-error term ([`MODEL_ERROR_MM`],
//! [`MODEL_ERROR_DEG`]: σ² times the identity) for the errors no resampling
//! can see, so the regions bound the error, not only the spread.
//!
//! A covariance needs far fewer replicates than a 95% percentile does, which
//! is what makes the default of [`DEFAULT_REPLICATES`] affordable. The
//! bootstrap measures the spread an estimate would show over repeated trials
//! of this motion and the bias noise gives; it cannot see a bias common to
//! every trial that noise does not cause (an artefact that repeats with the
//! motion); the model-error term stands for it. VALIDATION.md and DESIGN.md
//! ("Are the regions honest?") report the coverage reached on varied
//! virtual hands.

use handkin_fit::Trajectories;
use nalgebra::{Matrix2, Matrix3, Point3, SymmetricEigen, Unit, Vector2, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// The replicates of the bootstrap when none is asked for.
pub const DEFAULT_REPLICATES: usize = 50;

/// The most replicates a calibration takes: 200 times the default, about
/// four minutes of a 1500-frame trial on 2 cores; more is refused, never
/// allocated.
pub const MAX_REPLICATES: usize = 10_000;

/// The confidence level of every region.
pub const LEVEL: f64 = 0.95;

/// χ²₃ at 0.95: the squared Mahalanobis radius of a 95% ellipsoid in 3D.
pub const CHI2_3_95: f64 = 7.814_727_903_251_178;

/// χ²₂ at 0.95 (= −2 ln 0.05): the squared Mahalanobis radius of a 95% ellipse in 2D.
pub const CHI2_2_95: f64 = 5.991_464_547_107_979;

/// The squared Mahalanobis radius of a 95% prediction region in `p`
/// dimensions from a covariance estimated on `r` replicates (Hotelling):
/// `p (r² − 1) / (r (r − p)) · F(p, r − p; 0.95)`. It tends to χ²_p(0.95) as
/// `r` grows and is much larger for few replicates (p = 3: 15.3 at r = 12,
/// 8.93 at r = 50), so that a region drawn from few replicates is not too
/// small for their own scatter. Infinite when `r ≤ p`.
pub fn prediction_radius2(p: usize, r: usize) -> f64 {
    if r <= p {
        return f64::INFINITY;
    }
    let (pf, rf) = (p as f64, r as f64);
    pf * (rf * rf - 1.0) / (rf * (rf - pf)) * f_quantile(pf, rf - pf, LEVEL)
}

/// ln Γ(x) for x a positive multiple of ½, exactly by the recurrence from
/// Γ(1) = 1 and Γ(½) = √π (the F distribution's halves need no more).
fn ln_gamma_half(x: f64) -> f64 {
    let (mut v, mut acc) = if (x.fract() - 0.5).abs() < 1e-9 {
        (0.5, 0.5 * std::f64::consts::PI.ln())
    } else {
        (1.0, 0.0)
    };
    while v < x - 1e-9 {
        acc += v.ln();
        v += 1.0;
    }
    acc
}

/// The regularised incomplete beta function I_x(a, b), for a and b
/// multiples of ½, by its continued fraction (modified Lentz).
fn incomplete_beta(x: f64, a: f64, b: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 1.0;
    }
    if x > (a + 1.0) / (a + b + 2.0) {
        return 1.0 - incomplete_beta(1.0 - x, b, a);
    }
    let ln_front = a * x.ln() + b * (1.0 - x).ln() - ln_gamma_half(a) - ln_gamma_half(b)
        + ln_gamma_half(a + b);
    const TINY: f64 = 1e-300;
    let (mut c, mut d) = (1.0, 1.0 - (a + b) * x / (a + 1.0));
    if d.abs() < TINY {
        d = TINY;
    }
    d = 1.0 / d;
    let mut f = d;
    for m in 1..500 {
        let m = m as f64;
        // The even step, then the odd one.
        for num in [
            m * (b - m) * x / ((a + 2.0 * m - 1.0) * (a + 2.0 * m)),
            -(a + m) * (a + b + m) * x / ((a + 2.0 * m) * (a + 2.0 * m + 1.0)),
        ] {
            d = 1.0 + num * d;
            if d.abs() < TINY {
                d = TINY;
            }
            c = 1.0 + num / c;
            if c.abs() < TINY {
                c = TINY;
            }
            d = 1.0 / d;
            f *= c * d;
        }
        if (c * d - 1.0).abs() < 1e-15 {
            break;
        }
    }
    ln_front.exp() * f / a
}

/// The quantile q of the F distribution with (d1, d2) degrees of freedom
/// (multiples of ½ each), by bisection on its distribution function.
fn f_quantile(d1: f64, d2: f64, q: f64) -> f64 {
    let cdf = |f: f64| incomplete_beta(d1 * f / (d1 * f + d2), d1 / 2.0, d2 / 2.0);
    let mut hi = 1.0;
    while cdf(hi) < q && hi < 1e12 {
        hi *= 2.0;
    }
    let mut lo = 0.0;
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if cdf(mid) < q {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo < 1e-12 * hi {
            break;
        }
    }
    0.5 * (lo + hi)
}

/// A floor under every centre region's standard deviation, mm: round-off,
/// so that noise-free data give a region that holds its exact answer.
pub const CENTER_FLOOR_MM: f64 = 1e-6;

/// A floor under every axis region's standard deviation, radians (round-off).
pub const AXIS_FLOOR_RAD: f64 = 1e-8;

/// The model-error term of a whole-hand calibration's centre regions: an
/// isotropic σ per coordinate, mm, added to the bootstrap's covariance for
/// the errors no resampling of the trial can see (a skin artefact that moves
/// with the motion, the model's structure, a hinge centre's place along its
/// axis). Chosen on the `tune` seeds of `handkin coverage --vary` and
/// reported on the `held-out` ones (DESIGN.md, "Are the regions honest?").
pub const MODEL_ERROR_MM: f64 = 0.75;

/// The model-error term of a whole-hand calibration's axis cones: σ per
/// tilt angle, degrees (as [`MODEL_ERROR_MM`]).
pub const MODEL_ERROR_DEG: f64 = 1.0;

/// Fewer successful replicates than this give no region: a covariance needs a few.
pub const MIN_REPLICATES: usize = 10;

/// A 95% confidence ellipsoid for a centre, in the lab at the reference frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Ellipsoid {
    /// Semi-axes, mm, largest first.
    pub semi_axes_mm: [f64; 3],
    /// The unit direction of each semi-axis, in the same order.
    pub directions: [[f64; 3]; 3],
    /// The squared Mahalanobis radius of the region ([`prediction_radius2`]
    /// for 3 dimensions and the replicates it was drawn from).
    pub radius2: f64,
    /// The covariance the region is drawn from, mm²: the block bootstrap's
    /// covariance plus the outer product of the noise bias (see the module docs).
    pub covariance_mm2: [[f64; 3]; 3],
    /// The bias that noise gives the centre, estimated by noise injection, mm
    /// (lab axes); zero when not estimated.
    pub noise_bias_mm: [f64; 3],
    /// The model-error term in the covariance, σ per coordinate, mm
    /// ([`MODEL_ERROR_MM`] for a whole-hand calibration; 0 for a single
    /// centre, and in files written before it).
    #[serde(default)]
    pub model_error_mm: f64,
}

/// A 95% confidence cone for an axis direction: an ellipse of small angles
/// in the plane normal to the estimated axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Cone {
    /// The cone's half-angle: its larger semi-axis, degrees.
    pub half_angle_deg: f64,
    /// Both semi-axes, degrees, larger first.
    pub semi_axes_deg: [f64; 2],
    /// The unit direction (normal to the axis) of each semi-axis, in the lab.
    pub directions: [[f64; 3]; 2],
    /// The size of the tilt that noise gives the axis, estimated by noise
    /// injection, degrees; zero when not estimated.
    pub noise_bias_deg: f64,
    /// The model-error term in the covariance, σ per tilt angle, degrees
    /// ([`MODEL_ERROR_DEG`] for a whole-hand calibration; 0 in files written
    /// before it).
    #[serde(default)]
    pub model_error_deg: f64,
}

/// A joint's confidence regions (those its degrees of freedom have).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct JointConfidence {
    /// The centre's ellipsoid.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub center: Option<Ellipsoid>,
    /// The flexion axis's cone.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub flexion: Option<Cone>,
    /// The abduction axis's cone (2-DoF joints).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub abduction: Option<Cone>,
}

/// How the regions were obtained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BootstrapInfo {
    /// Replicates asked for.
    pub replicates: usize,
    /// Replicates whose calibration succeeded; the regions use these.
    pub succeeded: usize,
    /// Frames per block.
    pub block_frames: usize,
    /// The confidence level of the regions.
    pub level: f64,
    /// The base seed of the replicates.
    pub seed: u64,
    /// The estimator the replicates refit with.
    pub refit_method: String,
    /// Noise-injection replicates behind the bias estimate (0: none).
    pub noise_replicates: usize,
    /// Of those, the ones that succeeded.
    pub noise_succeeded: usize,
    /// The noise added in them, σ per coordinate, mm.
    pub noise_sd_mm: f64,
}

/// The block length for `n` frames whose residuals stay correlated for
/// `tau` frames (see the module docs): `max(⌈n^{1/3}⌉, τ)`, at most `n / 5`,
/// at least 1.
pub fn block_length(n: usize, tau: usize) -> usize {
    let cube = (n as f64).cbrt().ceil() as usize;
    cube.max(tau).min(n / 5).max(1)
}

/// The lag (frames) at which the autocorrelation of a residual series first
/// falls below 1/e; missing samples are skipped pairwise. 1 for white noise,
/// 0 for a series too short or constant to say.
pub fn decorrelation_lag(series: &[Option<f64>]) -> usize {
    let present: Vec<f64> = series.iter().flatten().copied().collect();
    if present.len() < 8 {
        return 0;
    }
    let mean = present.iter().sum::<f64>() / present.len() as f64;
    let var = present.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / present.len() as f64;
    if var.is_nan() || var <= 0.0 {
        return 0;
    }
    let max_lag = series.len() / 4;
    for lag in 1..=max_lag {
        let (mut sum, mut count) = (0.0, 0usize);
        for (a, b) in series.iter().zip(&series[lag..]) {
            if let (Some(a), Some(b)) = (a, b) {
                sum += (a - mean) * (b - mean);
                count += 1;
            }
        }
        if count == 0 {
            continue;
        }
        if sum / count as f64 / var < (-1.0f64).exp() {
            return lag;
        }
    }
    max_lag
}

/// Blocks per stratum of the local block bootstrap ([`block_indices`]).
pub const STRATUM_BLOCKS: usize = 5;

/// Frame indices of one local block-bootstrap replicate of `n` frames in
/// blocks of `block`: the trial is cut into strata of `stratum_blocks`
/// blocks ([`STRATUM_BLOCKS`] for a whole hand; `None` for one stratum, the
/// plain moving-block bootstrap), and each stratum is refilled with blocks
/// whose starts are drawn uniformly within it (a stratum shorter than a block
/// is kept as it is). Every part of the motion keeps its share of the frames.
pub fn block_indices(
    n: usize,
    block: usize,
    stratum_blocks: Option<usize>,
    seed: u64,
) -> Vec<usize> {
    let block = block.clamp(1, n.max(1));
    let width = stratum_blocks.map_or(n.max(1), |k| block * k.max(1));
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::with_capacity(n + block);
    let mut start = 0;
    while start < n {
        let end = (start + width).min(n);
        if end - start <= block {
            out.extend(start..end);
        } else {
            let target = out.len() + (end - start);
            while out.len() < target {
                let b = rng.random_range(start..=end - block);
                out.extend(b..b + block);
            }
            out.truncate(target);
        }
        start = end;
    }
    out
}

/// The distance of every sample from the sphere about `center` that fits
/// its marker (radius: the marker's mean distance), as the RMS over the
/// markers present in each frame, mm: a centre fit's residual over time.
pub fn sphere_residuals(t: &Trajectories, center: &Point3<f64>) -> Vec<Option<f64>> {
    let radii: Vec<f64> = t
        .samples()
        .iter()
        .map(|m| {
            let d: Vec<f64> = m.iter().flatten().map(|p| (p - center).norm()).collect();
            d.iter().sum::<f64>() / d.len().max(1) as f64
        })
        .collect();
    per_frame_rms(t, |i, p| ((p - center).norm() - radii[i]).powi(2))
}

/// The root mean square over the markers present of `sq(marker, point)` in every frame.
pub fn per_frame_rms(
    t: &Trajectories,
    sq: impl Fn(usize, &Point3<f64>) -> f64,
) -> Vec<Option<f64>> {
    (0..t.n_frames())
        .map(|j| {
            let (mut sum, mut n) = (0.0, 0usize);
            for (i, m) in t.samples().iter().enumerate() {
                if let Some(p) = &m[j] {
                    sum += sq(i, p);
                    n += 1;
                }
            }
            (n > 0).then(|| (sum / n as f64).sqrt())
        })
        .collect()
}

/// A vector of three independent standard normal draws (Box–Muller).
pub fn normal3(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    let mut one = || {
        let u: f64 = 1.0 - rng.random::<f64>();
        let v: f64 = rng.random();
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    };
    Vector3::new(one(), one(), one())
}

/// The sample covariance (with `n − 1`) of points about their mean.
fn covariance3(points: &[Vector3<f64>]) -> Matrix3<f64> {
    let n = points.len() as f64;
    let mean = points.iter().sum::<Vector3<f64>>() / n;
    points
        .iter()
        .map(|p| (p - mean) * (p - mean).transpose())
        .sum::<Matrix3<f64>>()
        / (n - 1.0)
}

/// The 95% ellipsoid of replicate centres (see the module docs), or `None`
/// with fewer than [`MIN_REPLICATES`] of them.
/// `model_error_mm` is the σ of an isotropic model-error term added to the
/// covariance (0 for none; [`MODEL_ERROR_MM`] in a whole-hand calibration).
pub fn ellipsoid(
    replicates: &[Point3<f64>],
    bias: &Vector3<f64>,
    model_error_mm: f64,
) -> Option<Ellipsoid> {
    if replicates.len() < MIN_REPLICATES {
        return None;
    }
    let pts: Vec<Vector3<f64>> = replicates.iter().map(|p| p.coords).collect();
    let cov = covariance3(&pts)
        + bias * bias.transpose()
        + Matrix3::identity() * (CENTER_FLOOR_MM.powi(2) + model_error_mm.powi(2));
    let e = SymmetricEigen::new(cov);
    let mut idx = [0usize, 1, 2];
    idx.sort_by(|&a, &b| e.eigenvalues[b].total_cmp(&e.eigenvalues[a]));
    let radius2 = prediction_radius2(3, replicates.len());
    let semi = idx.map(|k| (radius2 * e.eigenvalues[k].max(0.0)).sqrt());
    let dirs = idx.map(|k| {
        let v = e.eigenvectors.column(k);
        [v[0], v[1], v[2]]
    });
    Some(Ellipsoid {
        semi_axes_mm: semi,
        directions: dirs,
        radius2,
        covariance_mm2: [0, 1, 2].map(|r| [0, 1, 2].map(|c| cov[(r, c)])),
        noise_bias_mm: [bias.x, bias.y, bias.z],
        model_error_mm,
    })
}

/// Two unit vectors normal to `a` and to each other (a right-handed `u, v, a`).
pub fn tangent_basis(a: &Unit<Vector3<f64>>) -> (Vector3<f64>, Vector3<f64>) {
    let helper = if a.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let u = a.cross(&helper).normalize();
    let v = a.cross(&u);
    (u, v)
}

/// The small angles (radians) of `b`, turned to `a`'s side, in the tangent basis of `a`.
fn tangent_angles(a: &Unit<Vector3<f64>>, b: &Vector3<f64>) -> Vector2<f64> {
    let (u, v) = tangent_basis(a);
    let b = if b.dot(a) < 0.0 { -b } else { *b };
    let along = b.dot(a);
    Vector2::new(b.dot(&u).atan2(along), b.dot(&v).atan2(along))
}

/// The 2×2 covariance of replicate axes about their mean, in `estimate`'s
/// tangent plane (radians²), or `None` with fewer than [`MIN_REPLICATES`].
fn cone_covariance(
    estimate: &Unit<Vector3<f64>>,
    replicates: &[Vector3<f64>],
) -> Option<Matrix2<f64>> {
    if replicates.len() < MIN_REPLICATES {
        return None;
    }
    let w: Vec<Vector2<f64>> = replicates
        .iter()
        .map(|b| tangent_angles(estimate, b))
        .collect();
    let n = w.len() as f64;
    let mean = w.iter().sum::<Vector2<f64>>() / n;
    Some(
        w.iter()
            .map(|x| (x - mean) * (x - mean).transpose())
            .sum::<Matrix2<f64>>()
            / (n - 1.0),
    )
}

/// The 95% cone of replicate axes about `estimate` (see the module docs).
///
/// `model_error_deg` is the σ of an isotropic model-error term added to the
/// tilts' covariance (0 for none; [`MODEL_ERROR_DEG`] in a whole-hand
/// calibration).
pub fn cone(
    estimate: &Unit<Vector3<f64>>,
    replicates: &[Vector3<f64>],
    bias: &Vector3<f64>,
    model_error_deg: f64,
) -> Option<Cone> {
    let (u, v) = tangent_basis(estimate);
    let b = Vector2::new(bias.dot(&u), bias.dot(&v));
    let radius2 = prediction_radius2(2, replicates.len());
    let cov = cone_covariance(estimate, replicates)?
        + b * b.transpose()
        + Matrix2::identity() * (AXIS_FLOOR_RAD.powi(2) + model_error_deg.to_radians().powi(2));
    let e = SymmetricEigen::new(cov);
    let (big, small) = if e.eigenvalues[0] >= e.eigenvalues[1] {
        (0, 1)
    } else {
        (1, 0)
    };
    let dir = |k: usize| {
        let c = e.eigenvectors.column(k);
        let d = (u * c[0] + v * c[1]).normalize();
        [d.x, d.y, d.z]
    };
    // No line is more than 90° from another: a wider cone says only that the
    // data do not determine the axis, and is reported as 90°.
    let semi = |k: usize| {
        (radius2 * e.eigenvalues[k].max(0.0))
            .sqrt()
            .to_degrees()
            .min(90.0)
    };
    Some(Cone {
        half_angle_deg: semi(big),
        semi_axes_deg: [semi(big), semi(small)],
        directions: [dir(big), dir(small)],
        noise_bias_deg: b.norm().to_degrees(),
        model_error_deg,
    })
}

impl Ellipsoid {
    /// The squared Mahalanobis distance of `p` from `center` under this
    /// ellipsoid's covariance; inside the 95% region when ≤ its `radius2`.
    /// Infinite when the covariance is singular.
    pub fn mahalanobis2(&self, center: &Point3<f64>, p: &Point3<f64>) -> f64 {
        let cov = Matrix3::from_fn(|r, c| self.covariance_mm2[r][c]);
        let d = p - center;
        match cov.try_inverse() {
            Some(inv) => (d.transpose() * inv * d)[(0, 0)],
            None => f64::INFINITY,
        }
    }

    /// Whether `p` lies in the 95% region about `center`.
    pub fn contains(&self, center: &Point3<f64>, p: &Point3<f64>) -> bool {
        self.mahalanobis2(center, p) <= self.radius2
    }
}

impl Cone {
    /// Whether the line of `axis` (either sign) lies in the 95% cone about
    /// `estimate`: its tangent angles, measured against the cone's ellipse.
    pub fn contains(&self, estimate: &Unit<Vector3<f64>>, axis: &Vector3<f64>) -> bool {
        let b = if axis.dot(estimate) < 0.0 {
            -axis
        } else {
            *axis
        };
        let along = b.dot(estimate);
        let mut m2 = 0.0;
        for (d, semi) in self.directions.iter().zip(self.semi_axes_deg) {
            let d = Vector3::new(d[0], d[1], d[2]);
            let angle = b.dot(&d).atan2(along).to_degrees();
            if semi <= 0.0 {
                if angle.abs() > 0.0 {
                    return false;
                }
                continue;
            }
            m2 += (angle / semi).powi(2);
        }
        m2 <= 1.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_chacha::ChaCha8Rng;

    /// A standard normal draw (Box–Muller), for the tests' synthetic clouds.
    fn normal(rng: &mut ChaCha8Rng) -> f64 {
        let u: f64 = rng.random::<f64>().max(1e-300);
        let v: f64 = rng.random();
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }

    #[test]
    fn f_quantiles_and_prediction_radii_match_their_tables() {
        // F(2, ν) has a closed form: (ν/2)(0.05^(−2/ν) − 1).
        for nu in [3.0, 10.0, 47.0] {
            let exact = nu / 2.0 * (0.05f64.powf(-2.0 / nu) - 1.0);
            assert!(
                (f_quantile(2.0, nu, 0.95) - exact).abs() < 1e-9 * exact,
                "{nu}"
            );
        }
        // Printed tables: F(3, 10) = 3.708, F(3, 9) = 3.863, F(1, 10) = t²(10) = 4.965.
        assert!((f_quantile(3.0, 10.0, 0.95) - 3.708).abs() < 1e-3);
        assert!((f_quantile(3.0, 9.0, 0.95) - 3.863).abs() < 1e-3);
        assert!((f_quantile(1.0, 10.0, 0.95) - 4.965).abs() < 1e-3);
        // Many replicates: the χ² radii.
        assert!((prediction_radius2(3, 1_000_000) - CHI2_3_95).abs() < 1e-3);
        assert!((prediction_radius2(2, 1_000_000) - CHI2_2_95).abs() < 1e-3);
        assert!(prediction_radius2(3, 12) > 15.0 && prediction_radius2(3, 12) < 15.5);
        assert_eq!(prediction_radius2(3, 3), f64::INFINITY);
    }

    #[test]
    fn block_indices_cover_n_frames_in_contiguous_blocks_within_strata() {
        let idx = block_indices(103, 10, Some(STRATUM_BLOCKS), 7);
        assert_eq!(idx.len(), 103);
        // Strata of 50 frames: 0..50, 50..100, 100..103 (shorter than a block: kept).
        for (k, chunk) in idx.chunks(50).enumerate() {
            let lo = 50 * k;
            assert!(
                chunk.iter().all(|&i| i >= lo && i < (lo + 50).min(103)),
                "{k}"
            );
            if chunk.len() == 50 {
                for b in chunk.chunks(10) {
                    for w in b.windows(2) {
                        assert_eq!(w[1], w[0] + 1);
                    }
                }
            }
        }
        assert_eq!(&idx[100..], &[100, 101, 102]);
        assert_eq!(idx, block_indices(103, 10, Some(STRATUM_BLOCKS), 7));
        assert_ne!(idx, block_indices(103, 10, Some(STRATUM_BLOCKS), 8));
    }

    #[test]
    fn block_length_follows_the_cube_root_and_the_correlation() {
        assert_eq!(block_length(1500, 1), 12);
        assert_eq!(block_length(1500, 40), 40);
        assert_eq!(block_length(1500, 1000), 300);
        assert_eq!(block_length(3, 0), 1);
    }

    #[test]
    fn decorrelation_lag_is_one_for_white_noise_and_long_for_a_smooth_series() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let white: Vec<Option<f64>> = (0..2000).map(|_| Some(normal(&mut rng))).collect();
        assert_eq!(decorrelation_lag(&white), 1);
        // A moving average of 30 white samples stays correlated for about 20 lags.
        let smooth: Vec<Option<f64>> = (0..1970)
            .map(|i| Some(white[i..i + 30].iter().flatten().sum::<f64>()))
            .collect();
        let lag = decorrelation_lag(&smooth);
        assert!((15..=25).contains(&lag), "{lag}");
    }

    #[test]
    fn a_normal_cloud_gives_the_chi_square_ellipsoid_and_its_coverage() {
        // Centres drawn from N(0, diag(4, 1, 0.25)): semi-axes sqrt(7.815·σ²).
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let sd = [2.0, 1.0, 0.5];
        let draw = |rng: &mut ChaCha8Rng| {
            Point3::new(
                sd[0] * normal(rng),
                sd[1] * normal(rng),
                sd[2] * normal(rng),
            )
        };
        let cloud: Vec<Point3<f64>> = (0..20000).map(|_| draw(&mut rng)).collect();
        let e = ellipsoid(&cloud, &Vector3::zeros(), 0.0).unwrap();
        for (k, s) in sd.iter().enumerate() {
            let want = (CHI2_3_95 * s * s).sqrt();
            assert!((e.semi_axes_mm[k] - want).abs() < 0.03 * want, "{k}: {e:?}");
        }
        let origin = Point3::origin();
        let inside = (0..4000)
            .filter(|_| e.contains(&origin, &draw(&mut rng)))
            .count();
        let rate = inside as f64 / 4000.0;
        assert!((0.935..=0.965).contains(&rate), "{rate}");
        assert!(ellipsoid(&cloud[..MIN_REPLICATES - 1], &Vector3::zeros(), 0.0).is_none());
    }

    #[test]
    fn a_cone_of_small_tilts_has_their_spread_and_its_coverage() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let a = Unit::new_normalize(Vector3::new(0.2, -0.3, 1.0));
        let (u, v) = tangent_basis(&a);
        let sd = [2f64.to_radians(), 0.5f64.to_radians()];
        let draw = |rng: &mut ChaCha8Rng| {
            let b = a.into_inner() + u * sd[0] * normal(rng) + v * sd[1] * normal(rng);
            // Either sign is the same line.
            if rng.random::<bool>() {
                b.normalize()
            } else {
                -b.normalize()
            }
        };
        let reps: Vec<Vector3<f64>> = (0..20000).map(|_| draw(&mut rng)).collect();
        let c = cone(&a, &reps, &Vector3::zeros(), 0.0).unwrap();
        let want = (CHI2_2_95.sqrt() * 2.0).abs();
        assert!((c.half_angle_deg - want).abs() < 0.03 * want, "{c:?}");
        let want_small = CHI2_2_95.sqrt() * 0.5;
        assert!(
            (c.semi_axes_deg[1] - want_small).abs() < 0.03 * want_small,
            "{c:?}"
        );
        let inside = (0..4000)
            .filter(|_| c.contains(&a, &draw(&mut rng)))
            .count();
        let rate = inside as f64 / 4000.0;
        assert!((0.935..=0.965).contains(&rate), "{rate}");
    }
}
