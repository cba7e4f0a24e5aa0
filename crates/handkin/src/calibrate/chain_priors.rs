//! Which of the chain's joints the motion determines, and the priors that
//! hold the others.
//!
//! # Determined by the data, or by the prior
//! After the coarse fit, each joint's precision is predicted the way the
//! range-of-motion gate ([`crate::gate`]) predicts it for the hierarchical
//! calibration: the markers of its child and of every segment beyond,
//! placed where the fit put them, moved through the range its fitted angles
//! span, with the noise its residuals show, over every frame of the trial.
//! For a 2-DoF joint that is the centre's error ([`CenterLayout`]); for a
//! hinge, the error of its place across the axis, where its centre lies
//! ([`AxisLayout::expected_point_mm`]). A joint whose predicted error is
//! above its prior's standard deviation is *prior-determined*: the data say
//! less about it than the hand's proportions do.
//!
//! # The priors
//! Lengths between points of one segment ([`ChainPrior`]), so that no gauge
//! freedom can meet them in place of the geometry:
//! - a joint whose parent is a digit's segment: its distance from the
//!   parent's proximal joint, the parent's length from the hand's
//!   proportions ([`super::anthropometry`]), σ = [`PRIOR_SD_FRACTION`] of it;
//! - a joint whose parent is the root (an MCP, the TM, the wrist): its
//!   distances to the root's markers where the start put them, σ =
//!   [`ROOT_PRIOR_SD_MM`].
//!
//! A prior binds only prior-determined joints, and there it weighs as every
//! frame of the trial holding the length at its σ, against the markers'
//! noise: a still joint's per-frame angles absorb noise, which gives its
//! geometry a spurious curvature of that order, and a prior weighed as one
//! sample would not hold it. Determined joints carry no prior at all.

use handkin_fit::{ChainModel, ChainPose, ChainPrior, JointKind, chain_segment_poses};
use nalgebra::{Point3, Vector3};

use super::anthropometry::{PRIOR_SD_FRACTION, length_ratio};
use super::chain_start::Tree;
use crate::gate::{AxisLayout, CenterLayout};

/// The prior's standard deviation on a root joint's distances to the
/// root's markers, mm: about where a hand's joint lies under its markers.
pub const ROOT_PRIOR_SD_MM: f64 = 5.0;

/// The widest range a joint's angle is taken to span, degrees: no joint of
/// the hand turns further, and a fitted angle that does is one the markers
/// do not hold.
pub const MAX_RANGE_DEG: f64 = 180.0;

/// What the data say of one joint.
#[derive(Debug, Clone)]
pub(super) struct Determination {
    /// The predicted error of the joint's centre (across the axis, for a
    /// hinge), mm.
    pub(super) expected_mm: f64,
    /// The prior's standard deviation, mm.
    pub(super) prior_sd_mm: f64,
    /// The flexion range its fitted angles span, degrees.
    pub(super) rom_deg: f64,
    /// The abduction range, degrees (2-DoF joints).
    pub(super) abduction_rom_deg: Option<f64>,
    /// The flexion range that would bring the predicted error under the
    /// prior's σ, degrees, if one up to [`crate::gate::MAX_ROM_DEG`] does.
    pub(super) rom_needed_deg: Option<f64>,
    /// The gate's layout, for the model's `rom_check`.
    pub(super) layout: Layout,
    /// Whether the fine fit holds it by its prior (prior-determined, or put
    /// where no hand has a joint by the coarse fit).
    pub(super) held: bool,
    /// How far the markers beyond it move against its parent: the 95th
    /// percentile of their samples' distances, in the parent's coordinates,
    /// from their mean place, mm (the largest over those markers).
    pub(super) motion_mm: f64,
    /// The least motion that can show a joint, mm ([`min_motion_mm`]).
    pub(super) min_motion_mm: f64,
    /// The markers on its child and the segments beyond.
    pub(super) markers_beyond: usize,
    /// The degrees of freedom of the joint and of every joint beyond it.
    pub(super) dof_beyond: usize,
    /// Whether the joint has two axes.
    pub(super) two_axis: bool,
}

/// The least motion of a joint's markers against its parent, mm, that can
/// show the joint: [`MIN_MOTION_MM`], or [`MIN_MOTION_NOISE`] times the
/// markers' noise if that is more. Below it the joint's fitted angles are
/// noise, however wide they swing.
pub fn min_motion_mm(noise_mm: f64) -> f64 {
    MIN_MOTION_MM.max(MIN_MOTION_NOISE * noise_mm)
}

/// See [`min_motion_mm`].
pub const MIN_MOTION_MM: f64 = 3.0;
/// See [`min_motion_mm`].
pub const MIN_MOTION_NOISE: f64 = 5.0;

impl Determination {
    /// Sets the prior's σ (mm), and with it the flexion range that would
    /// bring the predicted error under it.
    pub(super) fn set_prior_sd(&mut self, sd: f64) {
        self.prior_sd_mm = sd;
        self.rom_needed_deg = if self.expected_mm > sd {
            crate::gate::range_needed(|r| self.layout.expected_mm(r), self.rom_deg, sd)
        } else {
            None
        };
    }

    /// Whether its markers move too little against its parent to show it.
    pub(super) fn too_still(&self) -> bool {
        self.motion_mm < self.min_motion_mm
    }

    /// Whether the markers beyond the joint are too few to pose its part
    /// of the chain in one frame: three coordinates per marker against the
    /// degrees of freedom of the joint and of those beyond it. Then the
    /// data cannot tell its angles from theirs, whatever the motion (one
    /// fingertip marker beyond an MCP, a PIP and a DIP: 3 against 4).
    pub(super) fn too_few_markers(&self) -> bool {
        3 * self.markers_beyond < self.dof_beyond || self.one_marker_two_axes()
    }

    /// Whether one marker is all a two-axis joint has beyond it: it places
    /// the centre (its distance from it is fixed) but not the axes, since a
    /// turn about the line from the centre to the marker moves nothing, so
    /// any pair of axes that reaches the same places fits as well. (A
    /// forearm with one marker hanging from the dorsum: the wrist's axes
    /// came out 19 and 44 degrees off on the virtual hand.)
    pub(super) fn one_marker_two_axes(&self) -> bool {
        self.two_axis && self.markers_beyond == 1
    }

    /// Whether the prior, not the data, places the joint.
    pub(super) fn by_prior(&self) -> bool {
        // An expected error that is NaN counts as not determined.
        let determined = self.expected_mm.partial_cmp(&self.prior_sd_mm)
            != Some(std::cmp::Ordering::Greater)
            && self.expected_mm.is_finite();
        self.held
            || self.too_few_markers()
            || self.too_still()
            || self.rom_deg >= MAX_RANGE_DEG
            || !determined
    }
}

/// The gate's view of a joint.
#[derive(Debug, Clone)]
pub(super) enum Layout {
    Center(CenterLayout),
    Axis(AxisLayout),
}

impl Layout {
    fn expected_mm(&self, rom_deg: f64) -> f64 {
        match self {
            Self::Center(l) => l.expected_mm(rom_deg),
            Self::Axis(l) => l.expected_point_mm(rom_deg),
        }
    }
}

/// The length of segment `i`'s parent that a hand of length `hand_mm`
/// gives, mm, where the parent is a digit's segment with a joint of its own
/// (so that its origin is that joint's centre); `None` for a joint on the root.
fn parent_length_mm(tree: &Tree, model: &ChainModel, i: usize, hand_mm: f64) -> Option<f64> {
    let parent = tree.parents[i]?;
    model.segments[parent].joint.as_ref()?;
    length_ratio(tree.segs[parent]).map(|r| r * hand_mm)
}

/// The prior's σ for segment `i`'s joint at hand length `hand_mm`, mm.
pub(super) fn prior_sd_mm(tree: &Tree, model: &ChainModel, i: usize, hand_mm: f64) -> f64 {
    parent_length_mm(tree, model, i, hand_mm)
        .map_or(ROOT_PRIOR_SD_MM, |l| (PRIOR_SD_FRACTION * l).max(1.0))
}

/// Where the hand's proportions put a held joint, in its parent's
/// coordinates: its centre, and each of its child's markers' distance from
/// it (across the axis, for a hinge), by marker index in the chain's order.
#[derive(Debug, Clone)]
pub(super) struct Place {
    pub(super) segment: usize,
    pub(super) centre: Point3<f64>,
    pub(super) radii: Vec<(usize, f64)>,
}

/// The priors of the held joints, at the places the hand's proportions
/// give them, weighed as `frames` samples each against marker noise
/// `noise_mm` (per coordinate):
/// - a parent that is a digit's segment: the parent's length from the
///   proportions, and the child's markers' distances from the centre;
/// - a parent that is the root: the centre's distances to its markers.
#[allow(clippy::too_many_arguments)]
pub(super) fn priors(
    tree: &Tree,
    model: &ChainModel,
    places: &[Place],
    first_is_flexion: &[bool],
    hand_mm: f64,
    noise_mm: f64,
    frames: usize,
) -> Vec<ChainPrior> {
    let mut out = Vec::new();
    for place in places {
        let i = place.segment;
        let Some(parent) = tree.parents[i] else {
            continue;
        };
        let sd = prior_sd_mm(tree, model, i, hand_mm);
        let weight = frames as f64 * (noise_mm / sd).powi(2);
        // A held hinge's axis: parallel to its parent joint's flexion axis
        // where that is fixed in the parent segment, else across its
        // abduction axis (a digit flexes about nearly parallel axes).
        let own = model.segments[i].joint.as_ref().map(|j| j.kind);
        let parent_kind = model.segments[parent].joint.as_ref().map(|j| j.kind);
        let parallel = match parent_kind {
            Some(JointKind::Hinge | JointKind::ParallelHinge) => Some(true),
            Some(JointKind::TwoAxis { .. }) => Some(!first_is_flexion[parent]),
            _ => None,
        };
        if let (Some(JointKind::Hinge), Some(parallel)) = (own, parallel) {
            let lever = length_ratio(tree.segs[i]).map_or(20.0, |r| r * hand_mm);
            out.push(ChainPrior::AxisToParent {
                segment: i,
                parallel,
                length: lever,
                weight,
            });
        }
        match parent_length_mm(tree, model, i, hand_mm) {
            Some(length) => {
                out.push(ChainPrior::Length {
                    segment: i,
                    length,
                    weight,
                });
                for &(marker, length) in &place.radii {
                    out.push(ChainPrior::MarkerRadius {
                        marker,
                        length,
                        weight,
                    });
                }
            }
            _ => {
                for (k, m) in model.segments[parent].markers.iter().enumerate() {
                    out.push(ChainPrior::CentreToMarker {
                        segment: i,
                        marker: tree.first[parent] + k,
                        length: (place.centre - m).norm(),
                        weight,
                    });
                }
            }
        }
    }
    out
}

/// An orthonormal frame whose third axis is `z` (and second `y`'s part across it).
fn frame_about(z: &Vector3<f64>, y: Option<&Vector3<f64>>) -> [Vector3<f64>; 3] {
    let z = z.normalize();
    let helper = y.copied().unwrap_or_else(|| {
        if z.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        }
    });
    let y = (helper - z * z.dot(&helper)).normalize();
    [y.cross(&z), y, z]
}

/// What the coarse fit says of every joint (indexed by segment; `None` for
/// the root and for joints with no marker beyond them).
#[allow(clippy::too_many_arguments)]
pub(super) fn determine(
    tree: &Tree,
    model: &ChainModel,
    poses: &[ChainPose],
    observed: &[Vec<Option<Point3<f64>>>],
    first_is_flexion: &[bool],
    rate_hz: f64,
    hand_mm: f64,
) -> Vec<Option<Determination>> {
    let n = tree.segs.len();
    let lab = chain_segment_poses(model, &poses[0]);
    let (marker_rms_mm, marker_tau) = residual_stats(model, poses, observed);
    let n_frames = poses.len();
    (0..n)
        .map(|i| {
            let j = model.segments[i].joint.as_ref()?;
            let subtree = tree.subtree(i);
            // The markers beyond the joint, in the child's coordinates at the
            // reference frame, and their residual noise.
            let mut markers: Vec<Vector3<f64>> = Vec::new();
            let mut sq = Vec::new();
            let mut taus = Vec::new();
            for &s in &subtree {
                for (k, m) in model.segments[s].markers.iter().enumerate() {
                    let at = lab[i].inverse_transform_point(&(lab[s] * m));
                    markers.push(at.coords);
                    let r = marker_rms_mm[tree.first[s] + k];
                    if r.is_finite() {
                        sq.push(r * r);
                    }
                    taus.push(marker_tau[tree.first[s] + k]);
                }
            }
            if markers.is_empty() {
                return None;
            }
            let markers_beyond = markers.len();
            let rms = (sq.iter().sum::<f64>() / sq.len().max(1) as f64).sqrt();
            let noise = (rms / 3f64.sqrt()).max(0.01);
            let tau = (taus.iter().sum::<f64>() / taus.len() as f64).max(1.0);
            // Residuals correlated over time count as fewer samples.
            let frames = ((n_frames as f64 / tau).round() as usize).max(2);
            let series = |a: usize| -> Vec<Option<f64>> {
                poses.iter().map(|p| Some(p.joints[i].angles[a])).collect()
            };
            // A joint turns through less than a half turn; an angle that
            // spins further is a joint whose markers do not hold it.
            let range = |a: usize| {
                super::plausibility::smoothed_range_deg(&series(a), rate_hz)
                    .unwrap_or(0.0)
                    .min(MAX_RANGE_DEG)
            };
            let (layout, rom, abd) = match j.kind {
                JointKind::Hinge | JointKind::ParallelHinge => {
                    let u = j.first_axis().into_inner();
                    let [e1, e2, e3] = frame_about(&u, None);
                    let local = markers
                        .iter()
                        .map(|m| Vector3::new(m.dot(&e1), m.dot(&e2), m.dot(&e3)))
                        .collect();
                    let l = AxisLayout {
                        markers: local,
                        frames,
                        noise_sd_mm: noise,
                    };
                    (Layout::Axis(l), range(0), None)
                }
                JointKind::TwoAxis { .. } => {
                    // The child's axis in its coordinates at the reference frame.
                    let r1 = nalgebra::UnitQuaternion::from_axis_angle(
                        &j.first_axis(),
                        poses[0].joints[i].angles[0],
                    );
                    let r2 = nalgebra::UnitQuaternion::from_axis_angle(
                        &j.second_axis(),
                        poses[0].joints[i].angles[1],
                    );
                    let to_child = (r1 * r2).inverse();
                    let u = to_child * j.first_axis().into_inner();
                    let v = j.second_axis().into_inner();
                    let (flex, abd, a_flex, a_abd) = if first_is_flexion[i] {
                        (u, v, 0, 1)
                    } else {
                        (v, u, 1, 0)
                    };
                    let [e1, e2, e3] = frame_about(&flex, Some(&abd));
                    let local: Vec<Vector3<f64>> = markers
                        .iter()
                        .map(|m| Vector3::new(m.dot(&e1), m.dot(&e2), m.dot(&e3)))
                        .collect();
                    let abd_rom = range(a_abd);
                    let l = CenterLayout {
                        markers: local,
                        abduction_rom_deg: abd_rom,
                        frames,
                        noise_sd_mm: noise,
                    };
                    (Layout::Center(l), range(a_flex), Some(abd_rom))
                }
                JointKind::Ball => {
                    let angle: Vec<Option<f64>> = poses
                        .iter()
                        .map(|p| Some(p.joints[i].rotation.angle()))
                        .collect();
                    let rom = super::plausibility::smoothed_range_deg(&angle, rate_hz)
                        .unwrap_or(0.0)
                        .min(MAX_RANGE_DEG);
                    let l = CenterLayout {
                        markers,
                        abduction_rom_deg: rom,
                        frames,
                        noise_sd_mm: noise,
                    };
                    (Layout::Center(l), rom, Some(rom))
                }
            };
            let expected = layout.expected_mm(rom);
            let mut d = Determination {
                expected_mm: expected,
                prior_sd_mm: f64::NAN,
                rom_deg: rom,
                abduction_rom_deg: abd,
                rom_needed_deg: None,
                layout,
                held: false,
                motion_mm: subtree_motion(model, poses, observed, tree, &subtree, i),
                min_motion_mm: min_motion_mm(noise),
                markers_beyond,
                two_axis: matches!(j.kind, JointKind::TwoAxis { .. }),
                dof_beyond: subtree
                    .iter()
                    .filter_map(|&s| model.segments[s].joint.as_ref())
                    .map(|js| match js.kind {
                        JointKind::Hinge | JointKind::ParallelHinge => 1,
                        JointKind::TwoAxis { .. } => 2,
                        JointKind::Ball => 3,
                    })
                    .sum(),
            };
            d.set_prior_sd(prior_sd_mm(tree, model, i, hand_mm));
            Some(d)
        })
        .collect()
}

/// The largest motion of the markers of `subtree` in the coordinates of
/// segment `i`'s parent, mm: each marker's samples carried by the parent's
/// fitted pose in their frame, the 95th percentile of their distances from
/// their mean.
fn subtree_motion(
    model: &ChainModel,
    poses: &[ChainPose],
    observed: &[Vec<Option<Point3<f64>>>],
    tree: &Tree,
    subtree: &[usize],
    i: usize,
) -> f64 {
    let Some(parent) = tree.parents[i] else {
        return 0.0;
    };
    let at: Vec<_> = poses
        .iter()
        .map(|p| chain_segment_poses(model, p)[parent])
        .collect();
    let mut worst: f64 = 0.0;
    for &s in subtree {
        let first = tree.first[s];
        for track in &observed[first..first + tree.counts[s]] {
            let local: Vec<Vector3<f64>> = track
                .iter()
                .zip(&at)
                .filter_map(|(x, pose)| x.map(|x| pose.inverse_transform_point(&x).coords))
                .collect();
            if local.len() < 2 {
                continue;
            }
            let mean = local.iter().sum::<Vector3<f64>>() / local.len() as f64;
            let mut d: Vec<f64> = local.iter().map(|v| (v - mean).norm()).collect();
            d.sort_by(f64::total_cmp);
            let k = ((d.len() - 1) as f64 * 0.95).round() as usize;
            worst = worst.max(d[k]);
        }
    }
    worst
}

/// Each marker's RMS residual (mm) and the integrated autocorrelation time
/// of its residuals (in frames, at least 1): `1 + 2 Σ ρ_k`, summed until
/// ρ_k first falls below 0.05 (Bartlett's effective sample size is the
/// frames over it). Averaged over the three coordinates.
fn residual_stats(
    model: &ChainModel,
    poses: &[ChainPose],
    observed: &[Vec<Option<Point3<f64>>>],
) -> (Vec<f64>, Vec<f64>) {
    let n_markers = observed.len();
    let mut resid: Vec<Vec<Option<Vector3<f64>>>> =
        vec![Vec::with_capacity(poses.len()); n_markers];
    for (f, p) in poses.iter().enumerate() {
        for (m, q) in handkin_fit::chain_markers(model, p).iter().enumerate() {
            resid[m].push(observed[m][f].map(|o| q - o));
        }
    }
    let rms = resid
        .iter()
        .map(|r| {
            let v: Vec<f64> = r.iter().flatten().map(|x| x.norm_squared()).collect();
            if v.is_empty() {
                f64::NAN
            } else {
                (v.iter().sum::<f64>() / v.len() as f64).sqrt()
            }
        })
        .collect();
    let tau = resid
        .iter()
        .map(|r| {
            let per: Vec<f64> = (0..3)
                .map(|c| {
                    let x: Vec<Option<f64>> = r.iter().map(|v| v.map(|v| v[c])).collect();
                    autocorrelation_time(&x)
                })
                .collect();
            per.iter().sum::<f64>() / 3.0
        })
        .collect();
    (rms, tau)
}

/// `1 + 2 Σ ρ_k` of a series with gaps (pairs with a gap are skipped), up
/// to the first lag whose ρ falls below 0.05, or a quarter of the series.
fn autocorrelation_time(x: &[Option<f64>]) -> f64 {
    let vals: Vec<f64> = x.iter().flatten().copied().collect();
    if vals.len() < 8 {
        return 1.0;
    }
    let mean = vals.iter().sum::<f64>() / vals.len() as f64;
    let var = vals.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / vals.len() as f64;
    if var.is_nan() || var <= 0.0 {
        return 1.0;
    }
    let mut tau = 1.0;
    for k in 1..x.len() / 4 {
        let (mut s, mut n) = (0.0, 0usize);
        for f in k..x.len() {
            if let (Some(a), Some(b)) = (x[f], x[f - k]) {
                s += (a - mean) * (b - mean);
                n += 1;
            }
        }
        if n == 0 {
            break;
        }
        let rho = s / n as f64 / var;
        if rho < 0.05 {
            break;
        }
        tau += 2.0 * rho;
    }
    tau
}

/// The hand length that the data-determined segments' lengths give, mm:
/// each digit segment between two joints the data place, over its ratio,
/// the median ([`super::anthropometry::hand_length_from`]).
pub(super) fn hand_length_from_model(
    tree: &Tree,
    model: &ChainModel,
    determined: &[Option<Determination>],
) -> Option<f64> {
    let data = |i: usize| determined[i].as_ref().is_some_and(|d| !d.by_prior());
    let mut lengths = Vec::new();
    for i in 1..tree.segs.len() {
        let Some(parent) = tree.parents[i] else {
            continue;
        };
        if !data(i) || !data(parent) || length_ratio(tree.segs[parent]).is_none() {
            continue;
        }
        let Some(j) = model.segments[i].joint.as_ref() else {
            continue;
        };
        lengths.push((tree.segs[parent], super::chain_start::parent_length(j)));
    }
    super::anthropometry::hand_length_from(&lengths)
}
