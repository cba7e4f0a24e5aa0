//! Axis of rotation of markers moving on circles about one common hinge axis.
//!
//! - [`AxisMethod::Cfs`]: Gamage and Lasenby (2002), paper Eq. 2. Each marker's
//!   trajectory lies in a plane normal to the axis, so the direction is the
//!   eigenvector of the smallest eigenvalue of Σ_i N_i Cov_i. The point solves
//!   the sphere equations of Eq. 1 restricted to the plane normal to that
//!   direction (on a hinge the centre is free along the axis, so the 3×3 system
//!   is singular; restricted to the plane it is not).
//! - [`AxisMethod::Esm`]: the paper's two steps, each an evolution strategy in three dimensions.
//!   1. The point: Eq. 4 (the centre cost) minimised inside the ball of Eq. 5,
//!      of radius δ_a = max(0.5 d̄, 5 mm) around the CFS point, where d̄ is the
//!      markers' mean distance from the CFS axis. Eq. 4 is flat along a hinge
//!      axis, so the ball is what keeps the point bounded; only its position
//!      across the axis matters.
//!   2. The direction: Eq. 6 with the square inside the sum over frames,
//!      f(a) = Σ_i β d_i Σ_j ((p_ij − m_i)·â)², â = a/‖a‖. m_i, the centre of
//!      marker i's circle, is the projection of its mean p̄_i on the axis, so
//!      (p_ij − m_i)·â = (p_ij − p̄_i)·â and f(a) = âᵀ W â with
//!      W = Σ_i β d_i N_i Cov_i, evaluated in O(1). The weights d_i (each marker's
//!      mean distance from the axis through the step-1 point along the CFS
//!      direction) are held fixed during the solve: weights that follow each
//!      candidate axis would make an axis through the markers a false minimum.
//!      β = 0.5; it scales f and so cannot move its minimum. Because f is flat
//!      along a itself, the search adds λ₂(W)(‖a‖ − 1)², which is zero on the
//!      unit sphere and makes the length of a determined.
//! - [`AxisMethod::Geometric`]: one common axis fitted to every marker's circle
//!   by Levenberg–Marquardt: Σ_i Σ_j [(h_ij − h̄_i)² + (ρ_ij − ρ̄_i)²], where h is
//!   a sample's coordinate along the axis and ρ its distance from it; the
//!   per-marker plane offsets h̄_i and radii ρ̄_i are projected out, leaving
//!   four parameters (two for the direction, two for the point). When the
//!   closed form's plane normal is ambiguous (λ₂ < 10 λ₃: a short arc whose
//!   sagitta is as small as the noise), it also starts from the other
//!   candidate normal and keeps the better fit, with a warning.
//!
//! - [`fit_axis_held`]: the direction given, only the point fitted: the
//!   geometric cost above with the axis held parallel to the given direction,
//!   which for markers flattened onto one plane normal to it is the fit of
//!   concentric circles in that plane: two parameters, by Newton's method on
//!   the cost with the radii projected out.
//!
//! The reported point is the point of the axis closest to the centroid of all
//! samples, so that estimates by different methods compare directly, and the
//! direction's sign is chosen so that its largest component is positive.

use std::fmt;
use std::str::FromStr;

use nalgebra::{Matrix3, Matrix4, Point3, Unit, Vector3, Vector4};
use serde::Serialize;

use crate::center::{self, Algebraic};
use crate::data::{Cloud, Trajectories};
use crate::diag::{self, MarkerRadius};
use crate::error::{FitError, FitErrorKind};
use crate::es::{self, Ball, EsOptions, EsReport};

/// Out-of-plane spread ratio λ₃/λ₁ above which a fit warns that the motion is not a hinge.
pub const PLANARITY_WARN: f64 = 0.05;

/// How to estimate an axis of rotation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum AxisMethod {
    /// Gamage and Lasenby's closed form (paper Eq. 2).
    Cfs,
    /// The paper's two-step evolution strategy (Eqs. 4–6).
    Esm,
    /// Levenberg–Marquardt fit of one axis to every marker's circle.
    Geometric,
}

impl AxisMethod {
    /// Every method.
    pub const ALL: [AxisMethod; 3] = [Self::Cfs, Self::Esm, Self::Geometric];

    /// The lowercase name used on the command line and in files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Cfs => "cfs",
            Self::Esm => "esm",
            Self::Geometric => "geometric",
        }
    }
}

impl fmt::Display for AxisMethod {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for AxisMethod {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|m| m.name().eq_ignore_ascii_case(s))
            .ok_or_else(|| format!("unknown axis method {s:?} (expected cfs, esm or geometric)"))
    }
}

/// Settings of an axis fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisOptions {
    /// The estimator.
    pub method: AxisMethod,
    /// Settings of both evolution strategies (ESM only; the direction step uses `seed + 1`).
    pub es: EsOptions,
    /// β of Eq. 6 (ESM only); must be positive. It scales the cost and cannot move its minimum.
    pub beta: f64,
    /// A starting line (point, direction) for the geometric fit instead of
    /// the closed form, in the frame of the input; with it, the second start
    /// from the other plane normal is skipped. For refits near a known
    /// answer (the bootstrap's replicates), which are then not refused for
    /// their noise-to-motion ratio (the range limits still refuse).
    /// Ignored by cfs and esm.
    pub start: Option<(Point3<f64>, Unit<Vector3<f64>>)>,
}

impl Default for AxisOptions {
    fn default() -> Self {
        Self {
            method: AxisMethod::Esm,
            es: EsOptions::default(),
            beta: 0.5,
            start: None,
        }
    }
}

impl AxisOptions {
    /// Default settings for one method.
    pub fn with_method(method: AxisMethod) -> Self {
        Self {
            method,
            ..Self::default()
        }
    }
}

/// An axis of rotation and how far the data support it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AxisFit {
    /// The point of the axis closest to the centroid of the samples, mm.
    pub point: Point3<f64>,
    /// The unit direction; its largest component is positive.
    pub direction: Unit<Vector3<f64>>,
    /// The estimator used.
    pub method: AxisMethod,
    /// RMS over all samples of the distance from the marker's fitted circle, mm.
    pub rms_mm: f64,
    /// Each marker's mean distance from the axis and its spread.
    pub markers: Vec<MarkerRadius>,
    /// Frames in which at least one used marker is present.
    pub frames_used: usize,
    /// Frames with no used marker.
    pub frames_skipped: usize,
    /// Range of rotation about the axis that the data cover, degrees.
    pub rom_deg: f64,
    /// Reciprocal condition number λ₂/λ₁ of the in-plane sphere equations
    /// that locate the point: small for short arcs.
    pub conditioning: f64,
    /// λ₃/λ₁ of Σ_i Cov_i, the spread out of the plane of rotation over the
    /// spread along the arcs: 0 for a noise-free hinge, larger with noise and
    /// with motion that leaves the plane.
    pub planarity: f64,
    /// What the point step of the evolution strategy did (ESM only).
    pub es_point: Option<EsReport>,
    /// What the direction step of the evolution strategy did (ESM only).
    pub es_direction: Option<EsReport>,
    /// Iterations of Levenberg–Marquardt (geometric only).
    pub iterations: Option<usize>,
    /// Quality warnings, in words a user can act on.
    pub warnings: Vec<String>,
}

/// A line in the cloud's shifted coordinates.
#[derive(Debug, Clone, Copy)]
struct Line {
    point: Vector3<f64>,
    dir: Vector3<f64>,
}

impl Line {
    /// The same line, with its point moved to the foot of the perpendicular from `g`.
    fn through_nearest(self, g: &Vector3<f64>) -> Self {
        let dir = self.dir.normalize();
        Self {
            point: self.point + dir * dir.dot(&(g - self.point)),
            dir,
        }
    }

    fn distance(&self, q: &Vector3<f64>) -> f64 {
        let w = q - self.point;
        (w - self.dir * self.dir.dot(&w)).norm()
    }
}

fn cfs_line(alg: &Algebraic) -> Result<Line, FitError> {
    let dir = alg.vecs[2];
    if alg.eig[1] <= 0.0 {
        return Err(FitError::new(
            FitErrorKind::IllPosed,
            format!(
                "the markers move along a line (spread eigenvalues {:.3e}, {:.3e}, {:.3e} mm²): \
                 no plane of rotation",
                alg.eig[0], alg.eig[1], alg.eig[2]
            ),
        ));
    }
    let mut point = Vector3::zeros();
    for k in 0..2 {
        point += alg.vecs[k] * (alg.vecs[k].dot(&alg.rhs) / (2.0 * alg.eig[k]));
    }
    Ok(Line { point, dir })
}

/// The closed-form line with the plane normal taken along the second-smallest
/// spread instead: the other candidate when a short arc's in-plane minor
/// spread (its sagitta) is as small as the noise across the plane.
fn alternative_line(alg: &Algebraic) -> Line {
    let dir = alg.vecs[1];
    let mut point = Vector3::zeros();
    for k in [0usize, 2] {
        if alg.eig[k] > 0.0 {
            point += alg.vecs[k] * (alg.vecs[k].dot(&alg.rhs) / (2.0 * alg.eig[k]));
        }
    }
    Line { point, dir }
}

/// Below this ratio λ₂/λ₃ the plane normal is ambiguous, and `geometric`
/// also starts from the other candidate normal, keeping the better circle fit.
pub const NORMAL_AMBIGUITY: f64 = 10.0;

/// Mean distance of each marker from a line.
fn mean_distances(cloud: &Cloud, line: &Line) -> Vec<f64> {
    cloud
        .markers
        .iter()
        .map(|m| {
            (0..m.len())
                .map(|j| line.distance(&m.point(j)))
                .sum::<f64>()
                / m.len() as f64
        })
        .collect()
}

fn esm_line(
    cloud: &Cloud,
    alg: &Algebraic,
    start: Line,
    opts: &AxisOptions,
    warnings: &mut Vec<String>,
) -> Result<(Line, EsReport, EsReport), FitError> {
    let d = mean_distances(cloud, &start);
    let dbar = d.iter().sum::<f64>() / d.len() as f64;
    // Step 1: the point, by Eq. 4 inside the ball of Eq. 5.
    let r0 = center::mean_radii(cloud, &start.point);
    let ball = Ball {
        center: start.point,
        radius: (0.5 * dbar).max(5.0),
    };
    let c0 = center::start_covariance(cloud, &start.point, &r0, (0.1 * dbar).clamp(0.5, 20.0));
    let (point, rep_point) = es::minimize(
        |c| center::sphere_cost(cloud, c, &r0),
        start.point,
        c0,
        Some(ball),
        &opts.es,
        cloud.n_samples() >= center::PARALLEL_MIN_SAMPLES,
    );
    // Step 2: the direction, by Eq. 6 with weights fixed at the step-1 axis.
    let fixed = Line {
        point,
        dir: start.dir,
    };
    let weights = mean_distances(cloud, &fixed);
    let mut w = Matrix3::zeros();
    for (mom, di) in alg.moments.iter().zip(&weights) {
        w += mom.scatter() * (opts.beta * di);
    }
    let (wev, _) = diag::eigen_desc(&w);
    let stiff = wev[1].max(f64::MIN_POSITIVE);
    let cost = |a: &Vector3<f64>| {
        let n = a.norm();
        if n == 0.0 {
            return f64::INFINITY;
        }
        let u = a / n;
        (u.transpose() * w * u)[0] + stiff * (n - 1.0) * (n - 1.0)
    };
    let dir_opts = EsOptions {
        seed: opts.es.seed.wrapping_add(1),
        tol_step: 1e-12,
        ..opts.es
    };
    let (a, rep_dir) = es::minimize(
        cost,
        start.dir,
        Matrix3::identity() * 0.0025,
        None,
        &dir_opts,
        false,
    );
    for (rep, what) in [(&rep_point, "point"), (&rep_dir, "direction")] {
        if rep.stop == es::EsStop::MaxGenerations {
            warnings.push(format!(
                "esm: the {what} search stopped at the cap of {} generations before it was stable",
                opts.es.max_generations
            ));
        }
    }
    Ok((
        Line {
            point,
            dir: a.normalize(),
        },
        rep_point,
        rep_dir,
    ))
}

/// Orthonormal basis of the plane normal to a unit vector.
fn plane_basis(a: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let e1 = diag::any_orthogonal(a);
    (e1, a.cross(&e1))
}

/// Cost, gradient of ½cost and Gauss–Newton matrix of the circle fit, in the
/// local parameters (θ₁, θ₂, φ₁, φ₂) about `line`.
///
/// One pass per marker: with residuals v − v̄ and Jacobian rows g − ḡ,
/// Σ(g − ḡ)(g − ḡ)ᵀ = Σggᵀ − N ḡḡᵀ and Σ(g − ḡ)(v − v̄) = Σgv − v̄Σg.
fn circle_system(cloud: &Cloud, line: &Line) -> (f64, Vector4<f64>, Matrix4<f64>) {
    let a = line.dir;
    let (e1, e2) = plane_basis(&a);
    let p0 = line.point;
    let mut f = 0.0;
    let mut g = Vector4::zeros();
    let mut h = Matrix4::zeros();
    for m in &cloud.markers {
        let n = m.len() as f64;
        // Sums for the axial part: g_h = (w1, w2, 0, 0), v = h.
        let (mut sh, mut shh, mut s1, mut s2) = (0.0, 0.0, 0.0, 0.0);
        let (mut s11, mut s12, mut s22, mut s1h, mut s2h) = (0.0, 0.0, 0.0, 0.0, 0.0);
        // Sums for the radial part: g_r = (k w1, k w2, −r1, −r2), v = ρ.
        let (mut sr, mut srr) = (0.0, 0.0);
        let mut sg = Vector4::zeros();
        let mut sgv = Vector4::zeros();
        let mut sgg = Matrix4::zeros();
        for j in 0..m.len() {
            let w = m.point(j) - p0;
            let hj = a.dot(&w);
            let (w1, w2) = (e1.dot(&w), e2.dot(&w));
            sh += hj;
            shh += hj * hj;
            s1 += w1;
            s2 += w2;
            s11 += w1 * w1;
            s12 += w1 * w2;
            s22 += w2 * w2;
            s1h += w1 * hj;
            s2h += w2 * hj;
            // In the plane normal to the axis, w's components are (w1, w2): ρ = |(w1, w2)|.
            // A plain square root: millimetre offsets cannot overflow, and libm's
            // `hypot` took a fifth of a whole-hand geometric calibration.
            let rho = (w1 * w1 + w2 * w2).sqrt();
            if rho > 1e-9 {
                let inv = 1.0 / rho;
                let k = -hj * inv;
                let gr = Vector4::new(k * w1, k * w2, -w1 * inv, -w2 * inv);
                sr += rho;
                srr += rho * rho;
                sg += gr;
                sgv += gr * rho;
                sgg += gr * gr.transpose();
            }
        }
        let hbar = sh / n;
        f += shh - sh * hbar;
        g[0] += s1h - hbar * s1;
        g[1] += s2h - hbar * s2;
        h[(0, 0)] += s11 - s1 * s1 / n;
        h[(0, 1)] += s12 - s1 * s2 / n;
        h[(1, 0)] += s12 - s1 * s2 / n;
        h[(1, 1)] += s22 - s2 * s2 / n;
        let rbar = sr / n;
        f += srr - sr * rbar;
        g += sgv - sg * rbar;
        h += sgg - sg * sg.transpose() / n;
    }
    (f, g, h)
}

fn apply_step(line: &Line, step: &Vector4<f64>, g: &Vector3<f64>) -> Line {
    let (e1, e2) = plane_basis(&line.dir);
    let dir = (line.dir + e1 * step[0] + e2 * step[1]).normalize();
    let point = line.point + e1 * step[2] + e2 * step[3];
    Line { point, dir }.through_nearest(g)
}

/// Relative distance still to go at which a fit stops (see [`geometric_line`]).
const GO_TOL: f64 = 1e-7;

/// The same for a refit from a given start (a bootstrap replicate): about
/// 0.3 µm at a 30 mm scale, a thousandth of the smallest confidence region.
const GO_TOL_REFIT: f64 = 1e-5;

fn geometric_line(
    cloud: &Cloud,
    start: Line,
    tolerance: f64,
    warnings: &mut Vec<String>,
) -> Result<(Line, usize), FitError> {
    let g = cloud.centroid();
    let mut line = start.through_nearest(&g);
    let (mut f, mut grad, mut h) = circle_system(cloud, &line);
    let mut mu = 1e-3;
    let mut prev_size = f64::INFINITY;
    let max_iter = 200;
    let scale = mean_distances(cloud, &line)
        .iter()
        .cloned()
        .fold(1.0, f64::max);
    for it in 1..=max_iter {
        let damped = h + Matrix4::from_diagonal(&h.diagonal()) * mu;
        let Some(step) = damped.cholesky().map(|c| c.solve(&(-grad))) else {
            mu *= 10.0;
            if mu > 1e12 {
                return Err(FitError::new(
                    FitErrorKind::IllPosed,
                    "geometric: the circle-fit matrix is singular: the motion does not determine an axis",
                ));
            }
            continue;
        };
        let size = (step[0].hypot(step[1])) * scale + step[2].hypot(step[3]);
        // A step at round-off size cannot be judged by the cost: converged.
        if size < 1e-12 * (1.0 + scale) {
            return Ok((line, it));
        }
        let trial = apply_step(&line, &step, &g);
        let (ft, gt, ht) = circle_system(cloud, &trial);
        if ft.is_finite() && ft <= f {
            // Gauss–Newton converges only linearly on a circle fit's large residuals
            // (noisy data): with steps shrinking by r each, the distance left is
            // about size · r / (1 − r). Stop when that is below `tolerance` of the
            // scale (10⁻⁷: a few nanometres, a thousandth of any error noise allows).
            let r = size / prev_size;
            let stalled = prev_size.is_finite()
                && r < 1.0
                && size * r / (1.0 - r) < tolerance * (1.0 + scale);
            prev_size = size;
            line = trial;
            f = ft;
            grad = gt;
            h = ht;
            mu = (mu * 0.2).max(1e-12);
            if stalled || size < 1e-11 * (1.0 + scale) {
                return Ok((line, it));
            }
        } else {
            if -grad.dot(&step) <= 1e-13 * f.abs() {
                return Ok((line, it));
            }
            mu *= 10.0;
            if mu > 1e12 {
                return Ok((line, it));
            }
        }
    }
    warnings.push(format!(
        "geometric: Levenberg–Marquardt stopped at its cap of {max_iter} iterations"
    ));
    Ok((line, max_iter))
}

/// Estimates the hinge axis about which `t`'s markers rotate.
///
/// # Errors
/// - [`FitErrorKind::AllMissing`], [`FitErrorKind::TooFewFrames`] as for
///   [`crate::fit_center`];
/// - [`FitErrorKind::NoMotion`]: no marker moves more than
///   [`diag::NO_MOTION_MM`] RMS, the rotation about the axis is below
///   [`diag::ROM_MIN_DEG`], or the residual spread exceeds
///   [`diag::NOISE_TO_MOTION_MAX`] of the motion;
/// - [`FitErrorKind::IllPosed`]: the markers move along a line (no plane).
///
/// Motion that leaves the plane of rotation (a 2-DoF joint, or heavy noise) is
/// fitted, with a warning when the planarity exceeds [`PLANARITY_WARN`].
pub fn fit_axis(t: &Trajectories, opts: &AxisOptions) -> Result<AxisFit, FitError> {
    let (cloud, alg, planarity, mut warnings) = prepare(t)?;
    let g = cloud.centroid();
    let cfs = cfs_line(&alg)?.through_nearest(&g);
    let (mut es_point, mut es_direction, mut iterations) = (None, None, None);
    let line = match opts.method {
        AxisMethod::Cfs => cfs,
        AxisMethod::Esm => {
            let (l, rp, rd) = esm_line(&cloud, &alg, cfs, opts, &mut warnings)?;
            es_point = Some(rp);
            es_direction = Some(rd);
            l
        }
        AxisMethod::Geometric => {
            let given = opts.start.map(|(p, d)| {
                Line {
                    point: p.coords - cloud.origin,
                    dir: d.into_inner(),
                }
                .through_nearest(&g)
            });
            let tolerance = if given.is_some() {
                GO_TOL_REFIT
            } else {
                GO_TOL
            };
            let (mut l, mut it) =
                geometric_line(&cloud, given.unwrap_or(cfs), tolerance, &mut warnings)?;
            if given.is_none() && alg.eig[1] < NORMAL_AMBIGUITY * alg.eig[2] {
                let alt = alternative_line(&alg).through_nearest(&g);
                if let Ok((l2, it2)) = geometric_line(&cloud, alt, tolerance, &mut Vec::new())
                    && circle_system(&cloud, &l2).0 < circle_system(&cloud, &l).0
                {
                    warnings.push(format!(
                        "the plane of rotation was ambiguous (spread ratio λ₂/λ₃ {:.1}, below {NORMAL_AMBIGUITY}): \
                         the circle fit from the second-smallest spread direction fitted better and was kept",
                        alg.eig[1] / alg.eig[2].max(f64::MIN_POSITIVE)
                    ));
                    l = l2;
                    it += it2;
                }
            }
            iterations = Some(it);
            l
        }
    }
    .through_nearest(&g);
    finish(
        Fitted {
            cloud: &cloud,
            alg: &alg,
            t,
            line,
            planarity,
            method: opts.method,
            refit: opts.start.is_some(),
            es_point,
            es_direction,
            iterations,
        },
        warnings,
    )
}

/// What [`fit_axis`] and [`fit_axis_held`] share before they fit: the
/// samples, their spread, the planarity, and the warning for dropped markers.
fn prepare(t: &Trajectories) -> Result<(Cloud, Algebraic, f64, Vec<String>), FitError> {
    let cloud = Cloud::new(t)?;
    let alg = Algebraic::new(&cloud);
    center::check_motion(&alg, t)?;
    let planarity = if alg.eig[0] > 0.0 {
        (alg.eig[2] / alg.eig[0]).max(0.0)
    } else {
        1.0
    };
    let mut warnings = Vec::new();
    if !cloud.dropped.is_empty() {
        warnings.push(format!(
            "left out markers with fewer than {} samples: {}",
            crate::MIN_FRAMES,
            cloud.dropped.join(", ")
        ));
    }
    Ok((cloud, alg, planarity, warnings))
}

/// A fitted line and what the fit knows of it, for [`finish`].
struct Fitted<'a> {
    cloud: &'a Cloud,
    alg: &'a Algebraic,
    t: &'a Trajectories,
    /// The line, relative to the cloud's origin.
    line: Line,
    planarity: f64,
    method: AxisMethod,
    /// Whether the fit started from a given axis.
    refit: bool,
    es_point: Option<EsReport>,
    es_direction: Option<EsReport>,
    iterations: Option<usize>,
}

/// What [`fit_axis`] and [`fit_axis_held`] share after they fit: the
/// finiteness check, the direction's sign, the conditioning and planarity
/// warnings and the residual summary.
fn finish(f: Fitted, mut warnings: Vec<String>) -> Result<AxisFit, FitError> {
    let Fitted {
        cloud,
        alg,
        t,
        line,
        planarity,
        method,
        refit,
        es_point,
        es_direction,
        iterations,
    } = f;
    if !(line.point.iter().chain(line.dir.iter())).all(|v| v.is_finite()) {
        return Err(FitError::new(
            FitErrorKind::Numerical,
            format!("{method}: the estimate is not finite"),
        ));
    }
    let mut dir = line.dir;
    let imax = dir.iamax();
    if dir[imax] < 0.0 {
        dir = -dir;
    }
    let line = Line {
        point: line.point,
        dir,
    };
    let conditioning = if alg.eig[0] > 0.0 {
        (alg.eig[1] / alg.eig[0]).max(0.0)
    } else {
        0.0
    };
    if planarity > PLANARITY_WARN {
        warnings.push(format!(
            "the motion leaves the plane of rotation (out-of-plane spread ratio {planarity:.3}, above \
             {PLANARITY_WARN}): noise, or not a pure hinge, so the axis is an average"
        ));
    }
    if conditioning < diag::CONDITIONING_WARN {
        warnings.push(format!(
            "poorly conditioned ({conditioning:.1e}): the arcs are short, so the axis position \
             across the plane of rotation is weakly determined"
        ));
    }
    let summary = summarize(cloud, alg, t, &line, refit)?;
    warnings.extend(summary.1);
    let s = summary.0;
    Ok(AxisFit {
        point: Point3::from(line.point + cloud.origin),
        direction: Unit::new_normalize(line.dir),
        method,
        rms_mm: s.rms,
        markers: s.markers,
        frames_used: cloud.frames_used,
        frames_skipped: cloud.frames_skipped,
        rom_deg: s.rom_deg,
        conditioning,
        planarity,
        es_point,
        es_direction,
        iterations,
        warnings,
    })
}

/// Newton steps [`held_point`] takes at most.
const HELD_MAX_STEPS: usize = 100;

/// Cost, gradient and Hessian (exact, and Gauss–Newton) in the plane of the
/// concentric-circle fit about `c`: Σ_i Σ_j (ρ_ij − ρ̄_i)², ρ_ij = |x_ij − c|,
/// the radii ρ̄_i projected out. With u = (x − c)/ρ and n_i samples:
/// ∇ = −2 Σ_i [Σ_j (x − c) − ρ̄_i Σ_j u] and
/// ∇² = 2 Σ_i [n_i I − (Σ_j u)(Σ_j u)ᵀ/n_i − ρ̄_i Σ_j (I − uuᵀ)/ρ].
fn held_system(
    markers: &[Vec<[f64; 2]>],
    c: &[f64; 2],
) -> (
    f64,
    nalgebra::Vector2<f64>,
    nalgebra::Matrix2<f64>,
    nalgebra::Matrix2<f64>,
) {
    use nalgebra::{Matrix2, Vector2};
    let (mut f, mut g, mut h, mut gn) = (0.0, Vector2::zeros(), Matrix2::zeros(), Matrix2::zeros());
    for m in markers {
        let (mut n, mut sr, mut srr) = (0.0, 0.0, 0.0);
        let (mut sx, mut sy, mut su, mut sv) = (0.0, 0.0, 0.0, 0.0);
        // Σ (I − uuᵀ)/ρ and Σ uuᵀ, upper triangles.
        let (mut a11, mut a12, mut a22) = (0.0, 0.0, 0.0);
        let (mut b11, mut b12, mut b22) = (0.0, 0.0, 0.0);
        for p in m {
            let (x, y) = (p[0] - c[0], p[1] - c[1]);
            let rho = (x * x + y * y).sqrt();
            if rho <= 1e-9 {
                continue;
            }
            let inv = 1.0 / rho;
            let (u, v) = (x * inv, y * inv);
            n += 1.0;
            sr += rho;
            srr += rho * rho;
            sx += x;
            sy += y;
            su += u;
            sv += v;
            a11 += (1.0 - u * u) * inv;
            a12 -= u * v * inv;
            a22 += (1.0 - v * v) * inv;
            b11 += u * u;
            b12 += u * v;
            b22 += v * v;
        }
        if n == 0.0 {
            continue;
        }
        let rbar = sr / n;
        f += srr - sr * rbar;
        g += Vector2::new(sx - rbar * su, sy - rbar * sv) * -2.0;
        h += Matrix2::new(
            n - su * su / n - rbar * a11,
            -su * sv / n - rbar * a12,
            -su * sv / n - rbar * a12,
            n - sv * sv / n - rbar * a22,
        ) * 2.0;
        gn += Matrix2::new(
            b11 - su * su / n,
            b12 - su * sv / n,
            b12 - su * sv / n,
            b22 - sv * sv / n,
        ) * 2.0;
    }
    (f, g, h, gn)
}

/// The centre, in the plane, of concentric circles through each marker's
/// samples (2-D coordinates), from `c`: Newton steps (Gauss–Newton where the
/// Hessian is not positive definite), halved until the cost does not rise,
/// until a step is below 1e-10 of the scale (quadratic convergence leaves
/// round-off after it). Gives the centre and the steps taken.
fn held_point(
    markers: &[Vec<[f64; 2]>],
    mut c: [f64; 2],
    scale: f64,
) -> Result<([f64; 2], usize), FitError> {
    let singular = || {
        FitError::new(
            FitErrorKind::IllPosed,
            "geometric: the circle-fit matrix is singular: the motion does not determine an axis",
        )
    };
    let (mut f, mut g, mut h, mut gn) = held_system(markers, &c);
    for it in 1..=HELD_MAX_STEPS {
        let step = h
            .cholesky()
            .or_else(|| gn.cholesky())
            .map(|ch| ch.solve(&(-g)))
            .ok_or_else(singular)?;
        if !step.iter().all(|x| x.is_finite()) {
            return Err(singular());
        }
        let mut t = 1.0;
        let mut accepted = None;
        for _ in 0..40 {
            let trial = [c[0] + t * step[0], c[1] + t * step[1]];
            let sys = held_system(markers, &trial);
            if sys.0.is_finite() && sys.0 <= f {
                accepted = Some((trial, sys));
                break;
            }
            t *= 0.5;
        }
        // No decrease along a descent direction: the cost is at its round-off floor.
        let Some((trial, sys)) = accepted else {
            return Ok((c, it));
        };
        let size = t * step.norm();
        c = trial;
        (f, g, h, gn) = sys;
        if size < 1e-10 * (1.0 + scale) {
            return Ok((c, it));
        }
    }
    Ok((c, HELD_MAX_STEPS))
}

/// [`fit_axis`] with the axis's direction given: only its point is fitted, by
/// the geometric cost with the direction held (the method reported is
/// [`AxisMethod::Geometric`]); [`AxisOptions::start`]'s point, when given, is
/// the start instead of the closed form's. Meant for markers already
/// flattened onto one plane normal to `direction` (their heights about it
/// removed), where the held cost is the concentric-circle fit in that plane;
/// on other data the heights do not move the point, and the diagnostics
/// (which read the 3-D scatter) describe the data as given.
///
/// # Errors
/// As [`fit_axis`].
pub fn fit_axis_held(
    t: &Trajectories,
    direction: &Unit<Vector3<f64>>,
    opts: &AxisOptions,
) -> Result<AxisFit, FitError> {
    let (cloud, alg, planarity, warnings) = prepare(t)?;
    let g = cloud.centroid();
    let a = direction.into_inner();
    let p0 = match opts.start {
        Some((p, _)) => p.coords - cloud.origin,
        None => cfs_line(&alg)?.point,
    };
    let start = Line { point: p0, dir: a }.through_nearest(&g);
    let (e1, e2) = plane_basis(&a);
    let markers: Vec<Vec<[f64; 2]>> = cloud
        .markers
        .iter()
        .map(|m| {
            (0..m.len())
                .map(|j| {
                    let w = m.point(j) - start.point;
                    [e1.dot(&w), e2.dot(&w)]
                })
                .collect()
        })
        .collect();
    let scale = mean_distances(&cloud, &start)
        .iter()
        .cloned()
        .fold(1.0, f64::max);
    let (c, iterations) = held_point(&markers, [0.0, 0.0], scale)?;
    let line = Line {
        point: start.point + e1 * c[0] + e2 * c[1],
        dir: a,
    }
    .through_nearest(&g);
    finish(
        Fitted {
            cloud: &cloud,
            alg: &alg,
            t,
            line,
            planarity,
            method: AxisMethod::Geometric,
            refit: opts.start.is_some(),
            es_point: None,
            es_direction: None,
            iterations: Some(iterations),
        },
        warnings,
    )
}

struct AxisSummary {
    rms: f64,
    markers: Vec<MarkerRadius>,
    rom_deg: f64,
}

fn summarize(
    cloud: &Cloud,
    alg: &Algebraic,
    t: &Trajectories,
    line: &Line,
    refit: bool,
) -> Result<(AxisSummary, Vec<String>), FitError> {
    let a = line.dir;
    let mut markers = Vec::new();
    let mut sq = 0.0;
    let mut excursion2 = 0.0;
    let mut roms = Vec::new();
    let mut hs = Vec::new();
    let mut rs = Vec::new();
    for (m, mom) in cloud.markers.iter().zip(&alg.moments) {
        hs.clear();
        rs.clear();
        for j in 0..m.len() {
            let w = m.point(j) - line.point;
            let h = a.dot(&w);
            hs.push(h);
            rs.push((w - a * h).norm());
        }
        let (_, hsd) = diag::mean_sd(&hs);
        let (rmean, rsd) = diag::mean_sd(&rs);
        sq += (hsd * hsd + rsd * rsd) * m.len() as f64;
        markers.push(MarkerRadius {
            label: t.labels()[m.index].clone(),
            samples: m.len(),
            mean_radius_mm: rmean,
            radius_sd_mm: rsd,
        });
        excursion2 += diag::eigen_desc(&(mom.scatter() / mom.n)).0[0].max(0.0);
        let w = mom.mean() - line.point;
        let toward = w - a * a.dot(&w);
        let rom = if toward.norm() > 1e-9 {
            let toward = toward.normalize();
            let across = a.cross(&toward);
            let mut ang = diag::plane_angles(m, &line.point, &toward, &across);
            diag::angle_range_deg(&mut ang)
        } else {
            0.0
        };
        roms.push((rmean, rom));
    }
    let rms = (sq / cloud.n_samples() as f64).sqrt();
    let max_r = roms.iter().map(|r| r.0).fold(0.0, f64::max);
    let rom_deg = roms
        .iter()
        .filter(|r| r.0 >= 0.5 * max_r)
        .map(|r| r.1)
        .fold(0.0, f64::max);
    let excursion = (excursion2 / cloud.markers.len() as f64).sqrt();
    // A refit from a known answer (a bootstrap replicate of data the first fit
    // accepted) is not refused for its noise-to-motion ratio: leaving out the
    // replicates that cross it would shrink the spread they measure.
    let warnings = diag::judge(rms, excursion, rom_deg, diag::Fitted::Circles, refit)?;
    Ok((
        AxisSummary {
            rms,
            markers,
            rom_deg,
        },
        warnings,
    ))
}
