//! Rigid technical frames from three or more markers (Söderkvist and Wedin 1993).
//!
//! A segment's technical frame is defined once, from a reference shape: the
//! markers' positions in a frame whose origin is their centroid and whose axes
//! are the principal axes of the shape (by SVD), signed so that the first
//! axis points towards the first marker and the second towards the second,
//! and right-handed. In every frame of a trial the reference shape is then
//! fitted to the present markers by the least-squares rotation of Söderkvist
//! and Wedin (SVD of the cross-covariance with the determinant corrected, so
//! that a reflection is never returned). When tracking, the same rotation is
//! reached by a few Newton steps from the previous frame's (the SVD where
//! those do not converge), and the shape's collinearity with every marker
//! present is checked once. The reference shape is the mean,
//! over every complete frame, of the markers expressed in a first estimate of
//! the frame, so that noise in any one frame does not define the segment.

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::data::Trajectories;
use crate::error::{FitError, FitErrorKind};

/// A shape whose second singular value is below this fraction of the first is collinear.
pub const COLLINEAR_RATIO: f64 = 1e-3;

/// Markers spread less than this (mm RMS about their centroid) are coincident.
pub const COINCIDENT_MM: f64 = 1e-3;

/// The principal-axes frame of three or more points: `world_from_frame`.
///
/// # Errors
/// [`FitErrorKind::Shape`] for fewer than three points;
/// [`FitErrorKind::Collinear`] when the points are coincident (RMS spread
/// below [`COINCIDENT_MM`]) or collinear (second singular value below
/// [`COLLINEAR_RATIO`] of the first).
pub fn principal_frame(points: &[Point3<f64>]) -> Result<Isometry3<f64>, FitError> {
    if points.len() < 3 {
        return Err(FitError::new(
            FitErrorKind::Shape,
            format!(
                "a rigid frame needs 3 or more markers, got {}",
                points.len()
            ),
        ));
    }
    let n = points.len() as f64;
    let centroid = points.iter().map(|p| p.coords).sum::<Vector3<f64>>() / n;
    let mut s = Matrix3::zeros();
    for p in points {
        let d = p.coords - centroid;
        s += d * d.transpose();
    }
    let (vals, vecs) = crate::diag::eigen_desc(&s);
    let spread = (vals[0].max(0.0) / n).sqrt();
    if spread < COINCIDENT_MM {
        return Err(FitError::new(
            FitErrorKind::Collinear,
            format!("markers are coincident (spread {spread:.2e} mm)"),
        ));
    }
    let ratio = (vals[1].max(0.0) / vals[0]).sqrt();
    if ratio < COLLINEAR_RATIO {
        return Err(FitError::new(
            FitErrorKind::Collinear,
            format!(
                "markers are collinear (singular value ratio {ratio:.2e}, below {COLLINEAR_RATIO})"
            ),
        ));
    }
    let mut e1 = vecs[0];
    if e1.dot(&(points[0].coords - centroid)) < 0.0 {
        e1 = -e1;
    }
    let mut e2 = vecs[1];
    if e2.dot(&(points[1].coords - centroid)) < 0.0 {
        e2 = -e2;
    }
    let e3 = e1.cross(&e2);
    let rot = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[e1, e2, e3]));
    Ok(Isometry3::from_parts(
        Translation3::from(centroid),
        UnitQuaternion::from_rotation_matrix(&rot),
    ))
}

/// The rigid motion `b_from_a` that best maps points `a` onto `b` in least squares.
///
/// Pairs where `b` is missing are ignored. Returns `None` with fewer than three
/// pairs or when the present points of `a` are collinear.
pub fn fit_rigid(a: &[Point3<f64>], b: &[Option<Point3<f64>>]) -> Option<Isometry3<f64>> {
    let p = Pairs::of(a, b)?;
    if !spread_not_collinear(&p.saa()) {
        return None;
    }
    p.fit(None)
}

/// The present pairs of a rigid fit: their centroids, and the cross-covariance
/// Σ (b − b̄)(a − ā)ᵀ.
struct Pairs<'a> {
    a: &'a [Point3<f64>],
    b: &'a [Option<Point3<f64>>],
    ca: Vector3<f64>,
    cb: Vector3<f64>,
    h: Matrix3<f64>,
}

impl<'a> Pairs<'a> {
    /// `None` with fewer than three pairs.
    fn of(a: &'a [Point3<f64>], b: &'a [Option<Point3<f64>>]) -> Option<Self> {
        let (mut sa, mut sb, mut n) = (Vector3::zeros(), Vector3::zeros(), 0usize);
        for (pa, pb) in a.iter().zip(b) {
            if let Some(pb) = pb {
                sa += pa.coords;
                sb += pb.coords;
                n += 1;
            }
        }
        if n < 3 {
            return None;
        }
        let (ca, cb) = (sa / n as f64, sb / n as f64);
        let mut h = Matrix3::zeros();
        for (pa, pb) in a.iter().zip(b) {
            if let Some(pb) = pb {
                h += (pb.coords - cb) * (pa.coords - ca).transpose();
            }
        }
        Some(Self { a, b, ca, cb, h })
    }

    /// Σ (a − ā)(a − ā)ᵀ over the present pairs.
    fn saa(&self) -> Matrix3<f64> {
        let mut saa = Matrix3::zeros();
        for (pa, pb) in self.a.iter().zip(self.b) {
            if pb.is_some() {
                let da = pa.coords - self.ca;
                saa += da * da.transpose();
            }
        }
        saa
    }

    /// The least-squares rigid motion: from `start` (a nearby rotation, such
    /// as the previous frame's) by Newton's method on the rotation, else (or
    /// when Newton does not converge) by the SVD of the cross-covariance.
    fn fit(&self, start: Option<&UnitQuaternion<f64>>) -> Option<Isometry3<f64>> {
        let rot = match start.and_then(|q| newton_rotation(&self.h, q)) {
            Some(q) => q,
            None => svd_rotation(&self.h)?,
        };
        let t = self.cb - rot * self.ca;
        Some(Isometry3::from_parts(Translation3::from(t), rot))
    }
}

/// Whether a spread Σ (a − ā)(a − ā)ᵀ is not collinear (nor coincident): its
/// second singular value at least [`COLLINEAR_RATIO`] of its first.
fn spread_not_collinear(saa: &Matrix3<f64>) -> bool {
    let (vals, _) = crate::diag::eigen_desc(saa);
    vals[0] > 0.0 && (vals[1].max(0.0) / vals[0]).sqrt() >= COLLINEAR_RATIO
}

/// The rotation R maximising tr(Rᵀ H) (Söderkvist and Wedin): U diag(1, 1, d) Vᵀ
/// from the SVD H = U S Vᵀ, d correcting the determinant.
fn svd_rotation(h: &Matrix3<f64>) -> Option<UnitQuaternion<f64>> {
    let svd = h.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let d = (u * v_t).determinant().signum();
    let r = u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * v_t;
    Some(UnitQuaternion::from_rotation_matrix(
        &Rotation3::from_matrix_unchecked(r),
    ))
}

/// Newton steps taken before [`newton_rotation`] gives up (and the SVD is used).
const NEWTON_MAX_STEPS: usize = 10;

/// The same rotation as [`svd_rotation`], by Newton's method from `start` on
/// R = R₀ exp([w]×): with M = R₀ᵀ H, the step is w = (tr M · I − sym M)⁻¹ γ,
/// γ = (M₃₂ − M₂₃, M₁₃ − M₃₁, M₂₁ − M₁₂), applied as the quaternion
/// q₀ (1, w/2), normalised. tr(Rᵀ H) has no local maximum on the rotations
/// but the global one (Wahba's problem), and the matrix inverted is positive
/// definite exactly where the cost is locally concave, so steps that shrink
/// to round-off with that matrix positive definite end at the SVD's answer.
/// `None` (use the SVD) when the matrix is not positive definite or the steps
/// do not shrink.
fn newton_rotation(h: &Matrix3<f64>, start: &UnitQuaternion<f64>) -> Option<UnitQuaternion<f64>> {
    let mut q = start.into_inner();
    for _ in 0..NEWTON_MAX_STEPS {
        let r = UnitQuaternion::new_unchecked(q)
            .to_rotation_matrix()
            .into_inner();
        let m = r.transpose() * h;
        let gamma = Vector3::new(
            m[(2, 1)] - m[(1, 2)],
            m[(0, 2)] - m[(2, 0)],
            m[(1, 0)] - m[(0, 1)],
        );
        let w = solve_spd3(
            &(Matrix3::identity() * m.trace() - (m + m.transpose()) * 0.5),
            &gamma,
        )?;
        q = (q * nalgebra::Quaternion::new(1.0, 0.5 * w.x, 0.5 * w.y, 0.5 * w.z)).normalize();
        // Quadratic convergence: after a step below 1e-8 rad, what is left is round-off.
        if w.norm_squared() < 1e-16 {
            return Some(UnitQuaternion::new_unchecked(q));
        }
    }
    None
}

/// x = A⁻¹ b for a symmetric 3×3 `a`, by its adjugate; `None` unless `a` is
/// positive definite (its leading minors positive) and `x` finite.
fn solve_spd3(a: &Matrix3<f64>, b: &Vector3<f64>) -> Option<Vector3<f64>> {
    let (a11, a12, a13, a22, a23, a33) = (
        a[(0, 0)],
        a[(0, 1)],
        a[(0, 2)],
        a[(1, 1)],
        a[(1, 2)],
        a[(2, 2)],
    );
    let (c11, c12, c13) = (
        a22 * a33 - a23 * a23,
        a13 * a23 - a12 * a33,
        a12 * a23 - a13 * a22,
    );
    let det = a11 * c11 + a12 * c12 + a13 * c13;
    let minor2 = a11 * a22 - a12 * a12;
    if !(a11 > 0.0 && minor2 > 0.0 && det > 0.0) {
        return None;
    }
    let (c22, c23, c33) = (a11 * a33 - a13 * a13, a12 * a13 - a11 * a23, minor2);
    let x = Vector3::new(
        c11 * b.x + c12 * b.y + c13 * b.z,
        c12 * b.x + c22 * b.y + c23 * b.z,
        c13 * b.x + c23 * b.y + c33 * b.z,
    ) / det;
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// Rigid fits of one reference shape to many frames: the shape's collinearity
/// with every marker present checked once, and each fit started from the
/// previous one's rotation.
struct Tracker<'a> {
    reference: &'a [Point3<f64>],
    /// Whether the whole shape is not collinear.
    full_ok: bool,
    last: Option<UnitQuaternion<f64>>,
}

impl<'a> Tracker<'a> {
    fn new(reference: &'a [Point3<f64>]) -> Self {
        let full: Vec<Option<Point3<f64>>> = reference.iter().copied().map(Some).collect();
        let full_ok = Pairs::of(reference, &full).is_some_and(|p| spread_not_collinear(&p.saa()));
        Self {
            reference,
            full_ok,
            last: None,
        }
    }

    /// [`fit_rigid`] of the reference shape to `b`.
    fn fit(&mut self, b: &[Option<Point3<f64>>]) -> Option<Isometry3<f64>> {
        let p = Pairs::of(self.reference, b)?;
        let ok = if b.iter().all(Option::is_some) {
            self.full_ok
        } else {
            spread_not_collinear(&p.saa())
        };
        if !ok {
            return None;
        }
        let f = p.fit(self.last.as_ref())?;
        self.last = Some(f.rotation);
        Some(f)
    }
}

/// A segment tracked through a trial by its technical frame.
#[derive(Debug, Clone, PartialEq)]
pub struct SegmentFrames {
    /// The markers' positions in the technical frame (the reference shape), mm.
    pub reference: Vec<Point3<f64>>,
    /// `lab_from_segment` in each frame, or `None` where fewer than three
    /// non-collinear markers were present.
    pub lab_from_segment: Vec<Option<Isometry3<f64>>>,
    /// RMS distance between the fitted reference shape and the markers, over all frames, mm.
    pub rms_mm: f64,
}

impl SegmentFrames {
    /// The first frame in which the segment is defined, with its pose.
    pub fn first_defined(&self) -> Option<(usize, Isometry3<f64>)> {
        self.lab_from_segment
            .iter()
            .enumerate()
            .find_map(|(j, f)| f.map(|f| (j, f)))
    }

    /// Frames in which the segment is not defined.
    pub fn undefined_frames(&self) -> usize {
        self.lab_from_segment.iter().filter(|f| f.is_none()).count()
    }

    /// The same segment with its technical frame's origin moved to `origin`
    /// (given in the current technical frame); the axes are kept.
    pub fn with_origin(&self, origin: &Point3<f64>) -> SegmentFrames {
        let shift = Translation3::from(origin.coords);
        SegmentFrames {
            reference: self
                .reference
                .iter()
                .map(|p| Point3::from(p.coords - origin.coords))
                .collect(),
            lab_from_segment: self
                .lab_from_segment
                .iter()
                .map(|f| f.map(|f| f * shift))
                .collect(),
            rms_mm: self.rms_mm,
        }
    }
}

/// Tracks the technical frame of the segment that carries `markers`.
///
/// # Errors
/// [`FitErrorKind::Shape`] for fewer than three markers;
/// [`FitErrorKind::AllMissing`] when no frame has every marker present (the
/// reference shape needs one); [`FitErrorKind::Collinear`] when the markers
/// are collinear or coincident in the first complete frame (the message names
/// that frame); [`FitErrorKind::TooFewFrames`] when the segment is defined in
/// fewer than [`crate::MIN_FRAMES`] frames.
pub fn track_segment(markers: &Trajectories) -> Result<SegmentFrames, FitError> {
    let m = markers.n_markers();
    if m < 3 {
        return Err(FitError::new(
            FitErrorKind::Shape,
            format!(
                "a technical frame needs 3 or more markers, got {m} ({})",
                markers.labels().join(", ")
            ),
        ));
    }
    let n = markers.n_frames();
    let complete =
        |j: usize| -> Option<Vec<Point3<f64>>> { (0..m).map(|i| markers.marker(i)[j]).collect() };
    let first = (0..n)
        .find_map(|j| complete(j).map(|p| (j, p)))
        .ok_or_else(|| {
            FitError::new(
                FitErrorKind::AllMissing,
                format!(
                    "no frame has all of {} present, so no reference shape can be taken",
                    markers.labels().join(", ")
                ),
            )
        })?;
    let pose = principal_frame(&first.1)
        .map_err(|e| FitError::new(e.kind(), format!("frame {}: {}", first.0, e.message())))?;
    let mut reference: Vec<Point3<f64>> = first
        .1
        .iter()
        .map(|p| pose.inverse_transform_point(p))
        .collect();
    // One refinement: the mean shape over every complete frame.
    let mut sum = vec![Vector3::zeros(); m];
    let mut count = 0usize;
    let mut tracker = Tracker::new(&reference);
    let mut row = vec![None; m];
    for j in 0..n {
        for (i, r) in row.iter_mut().enumerate() {
            *r = markers.marker(i)[j];
        }
        if row.iter().any(Option::is_none) {
            continue;
        }
        if let Some(f) = tracker.fit(&row) {
            for (s, q) in sum.iter_mut().zip(row.iter().flatten()) {
                *s += f.inverse_transform_point(q).coords;
            }
            count += 1;
        }
    }
    if count > 0 {
        let mean: Vec<Point3<f64>> = sum.iter().map(|s| Point3::from(s / count as f64)).collect();
        let pose = principal_frame(&mean)?;
        reference = mean
            .iter()
            .map(|p| pose.inverse_transform_point(p))
            .collect();
    }
    let mut frames = Vec::with_capacity(n);
    let mut sq = 0.0;
    let mut k = 0usize;
    let mut tracker = Tracker::new(&reference);
    for j in 0..n {
        for (i, r) in row.iter_mut().enumerate() {
            *r = markers.marker(i)[j];
        }
        let f = tracker.fit(&row);
        if let Some(f) = &f {
            for (a, b) in reference.iter().zip(&row) {
                if let Some(b) = b {
                    sq += (f * a - b).norm_squared();
                    k += 1;
                }
            }
        }
        frames.push(f);
    }
    let defined = frames.iter().filter(|f| f.is_some()).count();
    if defined < crate::MIN_FRAMES {
        return Err(FitError::new(
            FitErrorKind::TooFewFrames,
            format!(
                "the frame of {} is defined in {defined} frames, fewer than {}",
                markers.labels().join(", "),
                crate::MIN_FRAMES
            ),
        ));
    }
    Ok(SegmentFrames {
        reference,
        lab_from_segment: frames,
        rms_mm: if k > 0 { (sq / k as f64).sqrt() } else { 0.0 },
    })
}

/// Expresses `moving` in the segment's technical frame, frame by frame.
/// Samples where the segment is undefined become missing.
///
/// # Errors
/// [`FitErrorKind::Shape`] when the two have different frame counts.
pub fn express_in_segment(
    moving: &Trajectories,
    segment: &SegmentFrames,
) -> Result<Trajectories, FitError> {
    if moving.n_frames() != segment.lab_from_segment.len() {
        return Err(FitError::new(
            FitErrorKind::Shape,
            format!(
                "{} frames of markers but {} frames of the segment",
                moving.n_frames(),
                segment.lab_from_segment.len()
            ),
        ));
    }
    let samples = moving
        .samples()
        .iter()
        .map(|s| {
            s.iter()
                .zip(&segment.lab_from_segment)
                .map(|(p, f)| match (p, f) {
                    (Some(p), Some(f)) => Some(f.inverse_transform_point(p)),
                    _ => None,
                })
                .collect()
        })
        .collect();
    Trajectories::new(moving.labels().to_vec(), samples)
}

/// The point fixed in two tracked frames, by linear least squares over every
/// frame where both are defined (the symmetrical centre of rotation, SCoRE:
/// Ehrig, Taylor, Duda and Heller 2006, J Biomech 39:2798–2809): the `c_a` in
/// `a`'s frame and `c_b` in `b`'s minimising Σₜ ‖A(t) c_a − B(t) c_b‖², where
/// A and B map each frame to the lab. Returns `c_a` and the RMS of the
/// residual, mm.
///
/// # Errors
/// [`FitErrorKind::TooFewFrames`] with fewer than [`crate::MIN_FRAMES`] shared
/// frames; [`FitErrorKind::IllPosed`] when the relative motion does not fix a
/// point (a hinge, or no motion): the system's smallest singular value is
/// below 1e-6 of its largest.
pub fn fit_shared_point(
    a: &SegmentFrames,
    b: &SegmentFrames,
) -> Result<(Point3<f64>, f64), FitError> {
    let pairs: Vec<(Isometry3<f64>, Isometry3<f64>)> = a
        .lab_from_segment
        .iter()
        .zip(&b.lab_from_segment)
        .filter_map(|(x, y)| x.zip(*y))
        .collect();
    if pairs.len() < crate::MIN_FRAMES {
        return Err(FitError::new(
            FitErrorKind::TooFewFrames,
            format!(
                "shared point: {} frames with both segments defined, fewer than {}",
                pairs.len(),
                crate::MIN_FRAMES
            ),
        ));
    }
    // Normal equations of the 6 unknowns, accumulated frame by frame.
    let mut ata = nalgebra::Matrix6::<f64>::zeros();
    let mut aty = nalgebra::Vector6::<f64>::zeros();
    for (x, y) in &pairs {
        let (ra, rb) = (
            x.rotation.to_rotation_matrix().into_inner(),
            y.rotation.to_rotation_matrix().into_inner(),
        );
        let mut m = nalgebra::Matrix3x6::<f64>::zeros();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&ra);
        m.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-rb));
        let rhs = y.translation.vector - x.translation.vector;
        ata += m.transpose() * m;
        aty += m.transpose() * rhs;
    }
    let svd = ata.svd(true, true);
    let (smax, smin) = (svd.singular_values.max(), svd.singular_values.min());
    if smin.is_nan() || smin <= 1e-6 * smax {
        return Err(FitError::new(
            FitErrorKind::IllPosed,
            format!(
                "shared point: the relative motion does not fix a point (singular values {smin:.3e} of {smax:.3e}): \
                 a hinge or no motion"
            ),
        ));
    }
    let s = svd
        .solve(&aty, 0.0)
        .map_err(|e| FitError::new(FitErrorKind::Numerical, format!("shared point: {e}")))?;
    let (ca, cb) = (Point3::new(s[0], s[1], s[2]), Point3::new(s[3], s[4], s[5]));
    let ss: f64 = pairs
        .iter()
        .map(|(x, y)| (x * ca - y * cb).norm_squared())
        .sum();
    Ok((ca, (ss / pairs.len() as f64).sqrt()))
}
