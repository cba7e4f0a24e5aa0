//! Where the whole-chain calibration starts a joint whose own motion
//! cannot place it, and how it tells the two apart.
//!
//! The functional start fits each joint to its child's markers in its
//! parent's coordinates. On a real hand that fails at some joint (an arc too
//! short, a marker that hardly moves, a fit that lands hundreds of
//! millimetres away); one such joint must not stop the whole hand. Such a
//! joint starts instead from a hand of standard proportions
//! ([`super::anthropometry`]), scaled to the hand's size and placed on its
//! markers ([`anatomical_joint`]); the whole fit then improves it where the
//! data allow, and the priors ([`super::chain_fit`]) hold it where they do
//! not.

use handkin_fit::{ChainJoint, ChainModel, ChainPose, JointKind, chain_segment_poses};
use nalgebra::{Point3, Unit, Vector3};

use super::anthropometry::{length_ratio, metacarpal};
use crate::model::{Finger, SegmentId};

/// The chain's segments as the start sees them: ids, parents, and where
/// each segment's markers sit in the chain's marker order.
pub(super) struct Tree {
    pub(super) segs: Vec<SegmentId>,
    pub(super) parents: Vec<Option<usize>>,
    pub(super) first: Vec<usize>,
    pub(super) counts: Vec<usize>,
}

impl Tree {
    /// Segment `i` and every segment below it, in chain order.
    pub(super) fn subtree(&self, i: usize) -> Vec<usize> {
        let mut out = vec![i];
        for s in i + 1..self.segs.len() {
            if self.parents[s].is_some_and(|p| out.contains(&p)) {
                out.push(s);
            }
        }
        out
    }
}

/// What the anatomical guess knows of the hand.
pub(super) struct Anatomy {
    /// The hand's length, mm, as the markers show it (see [`hand_length_from_span`]).
    pub(super) hand_mm: f64,
    /// The normal of the root's markers' plane, in the root's coordinates.
    pub(super) normal: Vector3<f64>,
    /// The root's markers' centroid, in the root's coordinates.
    pub(super) root_centroid: Point3<f64>,
}

impl Anatomy {
    /// From the root's template (in its own coordinates) and the hand's length.
    pub(super) fn new(root_markers: &[Point3<f64>], hand_mm: f64) -> Self {
        let n = root_markers.len().max(1) as f64;
        let c = root_markers
            .iter()
            .fold(Vector3::zeros(), |a, p| a + p.coords)
            / n;
        let mut scatter = nalgebra::Matrix3::zeros();
        for p in root_markers {
            let d = p.coords - c;
            scatter += d * d.transpose();
        }
        let eig = nalgebra::SymmetricEigen::new(scatter);
        let normal = eig.eigenvectors.column(eig.eigenvalues.imin()).into_owned();
        Self {
            hand_mm,
            normal,
            root_centroid: Point3::from(c),
        }
    }
}

/// The share of hand length that the widest span between a hand's markers
/// (forearm left out) is taken to be: a fingertip to the far side of the
/// palm, or the thumb's tip to the little finger's, spans most of a hand.
pub const SPAN_SHARE_OF_HAND: f64 = 0.85;

/// The hand's length from its markers: the 95th percentile over frames of
/// the widest distance between two of them, over [`SPAN_SHARE_OF_HAND`].
/// Good to about a quarter: enough to scale a start, which the fit then
/// improves, and the priors use the hand length the fitted segments give.
pub(super) fn hand_length_from_span(tracks: &[&[Option<Point3<f64>>]]) -> Option<f64> {
    let n_frames = tracks.first().map_or(0, |t| t.len());
    let step = n_frames.div_ceil(200).max(1);
    let mut spans: Vec<f64> = (0..n_frames)
        .step_by(step)
        .filter_map(|f| {
            let pts: Vec<Point3<f64>> = tracks.iter().filter_map(|t| t[f]).collect();
            let mut widest: f64 = 0.0;
            for (a, p) in pts.iter().enumerate() {
                for q in &pts[a + 1..] {
                    widest = widest.max((p - q).norm());
                }
            }
            (pts.len() >= 2 && widest > 0.0).then_some(widest)
        })
        .collect();
    if spans.is_empty() {
        return None;
    }
    spans.sort_by(f64::total_cmp);
    let k = ((spans.len() - 1) as f64 * 0.95).round() as usize;
    Some(spans[k] / SPAN_SHARE_OF_HAND)
}

/// A segment's expected length, mm: a digit's from its ratio, the dorsum's
/// as the middle finger's metacarpal.
fn nominal_length(seg: SegmentId, hand_mm: f64) -> f64 {
    match seg {
        SegmentId::Dorsum => metacarpal(Finger::Middle) * hand_mm,
        SegmentId::Forearm => 0.3 * hand_mm,
        s => length_ratio(s).unwrap_or(0.2) * hand_mm,
    }
}

/// A marker beyond a joint, in the joint's parent's coordinates.
#[derive(Debug, Clone, Copy)]
pub(super) struct Distal {
    /// Its segment.
    pub(super) segment: usize,
    /// Its index in the chain's marker order.
    pub(super) marker: usize,
    /// Its first sample, in the parent's coordinates.
    pub(super) at: Point3<f64>,
}

/// The first sample of each marker of segment `i` and the segments below
/// it, in the parent's coordinates, with its segment: the nearest segment's
/// first. A sample of a later frame is carried by the parent's pose there.
pub(super) fn distal_markers(
    model: &ChainModel,
    observed: &[Vec<Option<Point3<f64>>>],
    poses: &[ChainPose],
    tree: &Tree,
    i: usize,
    parent: usize,
) -> Vec<Distal> {
    let mut out = Vec::new();
    for s in tree.subtree(i) {
        let first = tree.first[s];
        for (k, track) in observed[first..first + tree.counts[s]].iter().enumerate() {
            let m = first + k;
            let Some((f, x)) = track
                .iter()
                .enumerate()
                .find_map(|(f, x)| x.map(|x| (f, x)))
            else {
                continue;
            };
            let at = chain_segment_poses(model, &poses[f])[parent];
            out.push(Distal {
                segment: s,
                marker: m,
                at: at.inverse_transform_point(&x),
            });
        }
    }
    out
}

/// How far a joint's centre lies from its parent segment's origin (the
/// parent joint's centre), mm: the parent's length. For a hinge, across
/// its axis, since along it the centre slides freely.
pub(super) fn parent_length(cj: &ChainJoint) -> f64 {
    let c = cj.center.coords;
    match cj.kind {
        JointKind::Hinge | JointKind::ParallelHinge => {
            let u = cj.first_axis().into_inner();
            (c - u * u.dot(&c)).norm()
        }
        _ => c.norm(),
    }
}

/// Whether a functional start's joint is one a hand can have: its centre
/// at a plausible distance from the parent's proximal joint (for a parent
/// that is a digit's segment) and from the child's markers. `Err` says why not.
pub(super) fn plausible(
    cj: &ChainJoint,
    seg: SegmentId,
    parent_seg: SegmentId,
    local: &[Vec<Option<Point3<f64>>>],
    hand_mm: f64,
) -> Result<(), String> {
    let c = cj.center.coords;
    let axes_ok = [cj.first_axis(), cj.second_axis()]
        .iter()
        .all(|u| u.iter().all(|x| x.is_finite()));
    if !c.iter().all(|x| x.is_finite()) || !axes_ok {
        return Err("the fit is not finite".into());
    }
    if let Some(r) = length_ratio(parent_seg) {
        let l = r * hand_mm;
        let across = parent_length(cj);
        if !(0.4 * l..=2.0 * l).contains(&across) {
            return Err(format!(
                "its centre lies {across:.0} mm from the {parent_seg}'s proximal joint, outside 0.4-2 times \
                 the {l:.0} mm that a hand of this size gives it"
            ));
        }
    }
    let firsts: Vec<Vector3<f64>> = local
        .iter()
        .filter_map(|t| t.iter().flatten().next().map(|p| p.coords))
        .collect();
    if !firsts.is_empty() {
        let mean = firsts.iter().sum::<Vector3<f64>>() / firsts.len() as f64;
        let reach = 1.5 * nominal_length(seg, hand_mm) + 20.0;
        let d = (mean - c).norm();
        if d > reach {
            return Err(format!(
                "its centre lies {d:.0} mm from the {seg}'s markers, beyond the {reach:.0} mm a hand of this \
                 size allows"
            ));
        }
    }
    Ok(())
}

/// [`plausible`] for a fitted chain's joint `i`, at the reference frame
/// (`pose0`): its child's markers carried into the parent's coordinates
/// there; and the reach check of every model.
pub(super) fn plausible_fitted(
    model: &ChainModel,
    pose0: &ChainPose,
    tree: &Tree,
    i: usize,
    hand_mm: f64,
) -> Result<(), String> {
    let (Some(parent), Some(cj)) = (tree.parents[i], model.segments[i].joint.as_ref()) else {
        return Ok(());
    };
    let lab = chain_segment_poses(model, pose0);
    let local: Vec<Vec<Option<Point3<f64>>>> = model.segments[i]
        .markers
        .iter()
        .map(|m| vec![Some(lab[parent].inverse_transform_point(&(lab[i] * m)))])
        .collect();
    plausible(cj, tree.segs[i], tree.segs[parent], &local, hand_mm)?;
    // The reach check every model gets (`plausibility::centre_reach_warnings`).
    let mean =
        |ps: &[Vector3<f64>]| Point3::from(ps.iter().sum::<Vector3<f64>>() / ps.len() as f64);
    let parent_markers: Vec<Vector3<f64>> = model.segments[parent]
        .markers
        .iter()
        .map(|m| m.coords)
        .collect();
    let child_markers: Vec<Vector3<f64>> = local
        .iter()
        .filter_map(|t| t.first().copied().flatten().map(|p| p.coords))
        .collect();
    if parent_markers.is_empty() || child_markers.is_empty() {
        return Ok(());
    }
    let sides = [
        (tree.segs[parent], mean(&parent_markers)),
        (tree.segs[i], mean(&child_markers)),
    ];
    match super::plausibility::out_of_reach(&cj.center, sides) {
        Some((between, far)) => {
            let (what, d) = far[0];
            Err(format!(
                "its centre lies {d:.0} mm from the {what}'s markers, above {} times the {between:.0} mm \
                 between the two segments' markers",
                super::plausibility::CENTRE_REACH_RATIO
            ))
        }
        None => Ok(()),
    }
}

/// The anatomical guess of one joint, in its parent's coordinates, and
/// whether its first axis is its flexion axis:
/// - the centre: for a parent that is a digit's segment, its length along
///   the parent (towards its farthest marker, else the child's nearest);
///   for a parent that is the root, back from the digit's nearest marker
///   along the line from the root's centroid, by the lengths between (half
///   of the marker's own segment);
/// - the flexion axis: the parent joint's, else across the digit and the
///   root's plane normal; the abduction axis across both.
#[allow(clippy::too_many_arguments)]
pub(super) fn anatomical_joint(
    model: &ChainModel,
    tree: &Tree,
    first_is_flexion: &[bool],
    i: usize,
    parent: usize,
    distal: &[Distal],
    kind: JointKind,
    a: &Anatomy,
) -> (ChainJoint, bool) {
    let h = a.hand_mm;
    let near = distal.first().map(|d| (d.segment, d.at));
    let parent_joint = model.segments[parent].joint.as_ref();
    let centre = match (length_ratio(tree.segs[parent]), parent_joint) {
        (Some(r), Some(_)) => {
            let l = r * h;
            let far = model.segments[parent]
                .markers
                .iter()
                .map(|m| m.coords)
                .max_by(|x, y| x.norm().total_cmp(&y.norm()))
                .filter(|v| v.norm() > 0.3 * l);
            let dir = far
                .or(near.map(|(_, p)| p.coords))
                .and_then(|v| v.try_normalize(1e-9))
                .unwrap_or_else(Vector3::x);
            Point3::from(dir * l)
        }
        _ => match near {
            Some((s, q)) => {
                let d = (q - a.root_centroid)
                    .try_normalize(1e-9)
                    .unwrap_or_else(Vector3::x);
                let mut back = 0.5 * nominal_length(tree.segs[s], h);
                let mut k = s;
                while k != i {
                    let Some(p) = tree.parents[k] else { break };
                    back += nominal_length(tree.segs[p], h);
                    k = p;
                }
                q - d * back
            }
            None => a.root_centroid,
        },
    };
    let along = near
        .and_then(|(_, q)| (q - centre).try_normalize(1e-9))
        .unwrap_or_else(Vector3::x);
    let inherited = parent_joint.and_then(|pj| match pj.kind {
        JointKind::Hinge | JointKind::ParallelHinge => Some(pj.first_axis().into_inner()),
        JointKind::TwoAxis { .. } => Some(if first_is_flexion[parent] {
            pj.first_axis().into_inner()
        } else {
            pj.second_axis().into_inner()
        }),
        JointKind::Ball => None,
    });
    let flex = inherited.unwrap_or_else(|| along.cross(&a.normal));
    let flex = (flex - along * along.dot(&flex))
        .try_normalize(1e-9)
        .unwrap_or_else(|| along.cross(&Vector3::z()).normalize());
    let abd = flex.cross(&along).normalize();
    let (flex, abd) = (Unit::new_normalize(flex), Unit::new_normalize(abd));
    match kind {
        JointKind::Hinge => (ChainJoint::hinge(centre, flex), true),
        JointKind::ParallelHinge => (ChainJoint::parallel_hinge(centre), true),
        JointKind::TwoAxis { free_beta, offset } => (
            ChainJoint::two_axis(centre, abd, flex, free_beta, offset.then_some(0.0)),
            false,
        ),
        JointKind::Ball => (ChainJoint::ball(centre), true),
    }
}
