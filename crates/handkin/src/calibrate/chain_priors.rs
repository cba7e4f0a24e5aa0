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
use nalgebra::Vector3;

use super::anthropometry::{PRIOR_SD_FRACTION, length_ratio};
use super::chain_start::Tree;
use crate::gate::{AxisLayout, CenterLayout, MAX_ROM_DEG, ROM_STEP_DEG};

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
    /// prior's σ, degrees, if one up to [`MAX_ROM_DEG`] does.
    pub(super) rom_needed_deg: Option<f64>,
    /// The gate's layout, for the model's `rom_check`.
    pub(super) layout: Layout,
    /// Whether the fine fit holds it by its prior (prior-determined, or put
    /// where no hand has a joint by the coarse fit).
    pub(super) held: bool,
}

impl Determination {
    /// Whether the prior, not the data, places the joint.
    pub(super) fn by_prior(&self) -> bool {
        self.held || self.rom_deg >= MAX_RANGE_DEG || !(self.expected_mm <= self.prior_sd_mm)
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

/// The prior's σ for segment `i`'s joint at hand length `hand_mm`, mm.
pub(super) fn prior_sd_mm(tree: &Tree, model: &ChainModel, i: usize, hand_mm: f64) -> f64 {
    let parent = tree.parents[i].unwrap_or(0);
    match (
        length_ratio(tree.segs[parent]),
        &model.segments[parent].joint,
    ) {
        (Some(r), Some(_)) => (PRIOR_SD_FRACTION * r * hand_mm).max(1.0),
        _ => ROOT_PRIOR_SD_MM,
    }
}

/// The priors of the joints in `held` (segment indices), weighed as
/// `frames` samples each against marker noise `noise_mm` (per coordinate).
pub(super) fn priors(
    tree: &Tree,
    model: &ChainModel,
    held: &[usize],
    hand_mm: f64,
    noise_mm: f64,
    frames: usize,
) -> Vec<ChainPrior> {
    let mut out = Vec::new();
    for &i in held {
        let Some(parent) = tree.parents[i] else {
            continue;
        };
        let Some(j) = model.segments[i].joint.as_ref() else {
            continue;
        };
        let sd = prior_sd_mm(tree, model, i, hand_mm);
        let weight = frames as f64 * (noise_mm / sd).powi(2);
        match (
            length_ratio(tree.segs[parent]),
            &model.segments[parent].joint,
        ) {
            (Some(r), Some(_)) => out.push(ChainPrior::Length {
                segment: i,
                length: r * hand_mm,
                weight,
            }),
            _ => {
                for (k, m) in model.segments[parent].markers.iter().enumerate() {
                    out.push(ChainPrior::CentreToMarker {
                        segment: i,
                        marker: tree.first[parent] + k,
                        length: (j.center - m).norm(),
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
    marker_rms_mm: &[f64],
    first_is_flexion: &[bool],
    rate_hz: f64,
    frames: usize,
    hand_mm: f64,
) -> Vec<Option<Determination>> {
    let n = tree.segs.len();
    let lab = chain_segment_poses(model, &poses[0]);
    (0..n)
        .map(|i| {
            let j = model.segments[i].joint.as_ref()?;
            let subtree = tree.subtree(i);
            // The markers beyond the joint, in the child's coordinates at the
            // reference frame, and their residual noise.
            let mut markers: Vec<Vector3<f64>> = Vec::new();
            let mut sq = Vec::new();
            for &s in &subtree {
                for (k, m) in model.segments[s].markers.iter().enumerate() {
                    let at = lab[i].inverse_transform_point(&(lab[s] * m));
                    markers.push(at.coords);
                    let r = marker_rms_mm[tree.first[s] + k];
                    if r.is_finite() {
                        sq.push(r * r);
                    }
                }
            }
            if markers.is_empty() {
                return None;
            }
            let rms = (sq.iter().sum::<f64>() / sq.len().max(1) as f64).sqrt();
            let noise = (rms / 3f64.sqrt()).max(0.01);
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
            let sd = prior_sd_mm(tree, model, i, hand_mm);
            let needed = if expected > sd {
                let mut r = (rom / ROM_STEP_DEG).floor() * ROM_STEP_DEG + ROM_STEP_DEG;
                let mut found = None;
                while r <= MAX_ROM_DEG + 1e-9 {
                    if layout.expected_mm(r) <= sd {
                        found = Some(r);
                        break;
                    }
                    r += ROM_STEP_DEG;
                }
                found
            } else {
                None
            };
            Some(Determination {
                expected_mm: expected,
                prior_sd_mm: sd,
                rom_deg: rom,
                abduction_rom_deg: abd,
                rom_needed_deg: needed,
                layout,
                held: false,
            })
        })
        .collect()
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
        let c = j.center.coords;
        let l = match j.kind {
            JointKind::Hinge | JointKind::ParallelHinge => {
                let u = j.first_axis().into_inner();
                (c - u * u.dot(&c)).norm()
            }
            _ => c.norm(),
        };
        lengths.push((tree.segs[parent], l));
    }
    super::anthropometry::hand_length_from(&lengths)
}
