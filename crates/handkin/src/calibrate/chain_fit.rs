//! The whole hand as one kinematic chain (`--method chain`).
//!
//! Takes the trial and the protocol; gives the model file, with the chain's
//! geometry in `chain` beside the keys every method writes. The hand's
//! segments form a tree rooted at the forearm (or at the dorsum when the
//! protocol leaves the forearm out); each joint is a hinge, a two-axis
//! (universal) joint or a ball, and the whole tree is fitted to every marker
//! of every frame at once by [`handkin_fit::fit_chain`]: sparse
//! Levenberg–Marquardt with each frame's block eliminated, under Huber's
//! loss. A segment needs no technical frame, so one marker on a hinge
//! segment is enough.
//!
//! - **Start.** Where every segment has a technical frame, the geometric
//!   hierarchical calibration; each frame's state then comes from inverse
//!   kinematics, warm-started from the frame before.
//! - **Coordinates.** A segment's coordinates are its parent's, moved to the
//!   joint's centre, when its angles are zero; the start puts the zero at
//!   the reference frame, so every segment's coordinates are the root's
//!   turned nowhere at frame 0. `segments.<id>.markers` are in them, and
//!   `center_in_parent` and `axes_in_parent` too.
//! - **Gauge.** A hinge's centre is the foot of the perpendicular from the
//!   parent's origin (the parent joint's centre) to its axis, the paper's
//!   Fig. 6 construction.
//! - **Robust loss.** Huber's threshold is 2.5 times the median marker
//!   residual at the start (at least [`HUBER_MIN_MM`]): for Gaussian noise
//!   that is about 3.9 σ per coordinate, so clean samples keep the full
//!   quadratic pull and a ghost sample only a linear one.

use std::collections::BTreeMap;

use handkin_fit::{
    ChainJoint, ChainModel, ChainOptions, ChainPose, ChainSegment, ChainStop, JointAngles,
    JointKind, chain_markers, chain_segment_poses, fit_chain_pose, fit_chain_with_priors,
    fit_rigid,
};
use handkin_io::MarkerData;
use nalgebra::{Isometry3, Point3, Unit, UnitQuaternion, Vector3};
use rayon::prelude::*;
use serde_json::json;

use crate::error::{Error, ErrorKind};
use crate::model::{
    AxesJson, ChainJson, ChainSegmentJson, Finger, FrameJson, JointId, JointJson, ModelJson,
    SegmentId, SegmentJson,
};
use crate::protocol::{JointModel, Protocol};

use super::{
    CalMethod, Calibration, CalibrationOptions, ResidualSeries, calibrate_full, frame_json, vec3,
};
use crate::angles::frame_isometry;

/// The smallest Huber threshold, mm: below it a noise-free trial's
/// rounding would count as outliers.
pub const HUBER_MIN_MM: f64 = 0.05;

/// The most frames of the coarse fit that starts the fit of every frame.
pub const COARSE_FRAMES: usize = 300;

/// Inverse kinematics for the starting states: plain least squares.
const IK: ChainOptions = ChainOptions {
    huber_mm: None,
    max_iterations: 50,
    tolerance: 1e-10,
    step_tolerance: 1e-7,
};

/// One segment of the chain, with what the model file needs to name it.
struct Node {
    seg: SegmentId,
    joint: Option<JointId>,
    parent: Option<usize>,
    labels: Vec<String>,
    /// Whether the joint's first axis (fixed in the parent) is its flexion axis.
    first_is_flexion: bool,
    /// Whether the chain runs against the anatomy here: a forearm with one
    /// or two markers hangs from the dorsum (the root) by the wrist, so the
    /// chain's parent is the joint's child. Its chain angles are the
    /// forearm's against the dorsum, the wrist's angles negated.
    reversed: bool,
}

fn request(msg: String) -> Error {
    Error::new(ErrorKind::Request, msg)
}

/// The protocol's segments as a tree, root first.
fn nodes(protocol: &Protocol, source: &str) -> Result<Vec<Node>, Error> {
    // Listed, with markers or (a segment posed through the chain) without.
    let present = |s: SegmentId| protocol.has(s);
    let forearm = protocol.labels(SegmentId::Forearm).len();
    let dorsum = protocol.labels(SegmentId::Dorsum).len();
    // A forearm with one or two markers cannot be the root; it hangs from
    // the dorsum by the wrist instead.
    let hanging = (1..3).contains(&forearm);
    if hanging && dorsum < 3 {
        return Err(request(format!(
            "{source}: the forearm carries {forearm} marker(s) and the dorsum {dorsum}: the chain's root \
             needs 3 on one of them (the forearm's 3 make it the root; with fewer, the dorsum's 3 do and \
             the forearm hangs from it by the wrist)"
        )));
    }
    if dorsum < 3 && forearm == 0 {
        return Err(request(format!(
            "{source}: the dorsum is the chain's root and needs 3 markers, has {dorsum}"
        )));
    }
    let mut out: Vec<Node> = Vec::new();
    for seg in SegmentId::all() {
        if !present(seg) || (hanging && seg == SegmentId::Forearm) {
            continue;
        }
        let joint = JointId::with_child(seg);
        let parent = joint.and_then(|j| out.iter().position(|n| n.seg == j.parent()));
        let (joint, parent) = match (joint, parent) {
            (Some(j), Some(p)) => (Some(j), Some(p)),
            _ if out.is_empty() => (None, None),
            (Some(j), None) => {
                return Err(request(format!(
                    "{source}: segment {seg} has markers but its parent {} does not",
                    j.parent()
                )));
            }
            (None, _) => (None, None),
        };
        out.push(Node {
            seg,
            joint,
            parent,
            labels: protocol.labels(seg),
            first_is_flexion: true,
            reversed: false,
        });
        if hanging && seg == SegmentId::Dorsum {
            out.push(Node {
                seg: SegmentId::Forearm,
                joint: Some(JointId::Wrist),
                parent: Some(out.len() - 1),
                labels: protocol.labels(SegmentId::Forearm),
                first_is_flexion: true,
                reversed: true,
            });
        }
    }
    Ok(out)
}

/// The chain's segments, for the start.
fn tree(nodes: &[Node]) -> super::chain_start::Tree {
    let mut first = Vec::with_capacity(nodes.len());
    let mut m = 0;
    for n in nodes {
        first.push(m);
        m += n.labels.len();
    }
    super::chain_start::Tree {
        segs: nodes.iter().map(|n| n.seg).collect(),
        parents: nodes.iter().map(|n| n.parent).collect(),
        first,
        counts: nodes.iter().map(|n| n.labels.len()).collect(),
    }
}

/// The kind of each joint: the protocol's model (the paper's by default:
/// two axes for the 2-DoF joints, else a hinge). A hinge whose child carries
/// one marker and whose parent's joint is a hinge (a DIP, the thumb's IP)
/// takes its parent's axis, the planar-digit prior of the hierarchical
/// calibration: one marker's arc fixes its plane poorly.
fn kind(joint: JointId, protocol: &Protocol, opts: &CalibrationOptions) -> JointKind {
    match protocol.joint_model(joint) {
        JointModel::TwoAxis { free_beta, offset } => JointKind::TwoAxis {
            free_beta: free_beta || (joint == JointId::ThumbTm && opts.free_tm_angle),
            offset,
        },
        JointModel::Ball => JointKind::Ball,
        JointModel::Hinge => {
            let parent_joint = JointId::with_child(joint.parent());
            let parent_is_hinge = parent_joint.is_some_and(|pj| {
                protocol.has(pj.parent()) && protocol.joint_model(pj) == JointModel::Hinge
            });
            if protocol.labels(joint.child()).len() == 1 && parent_is_hinge {
                JointKind::ParallelHinge
            } else {
                JointKind::Hinge
            }
        }
    }
}

/// The chain at the hierarchical calibration's solution: every joint's
/// centre and axes and every marker at the reference frame, in chain
/// coordinates (the root's, moved to each joint's centre).
fn hierarchical_start(
    data: &MarkerData,
    protocol: &Protocol,
    opts: &CalibrationOptions,
    nodes: &mut [Node],
) -> Result<(ChainModel, ChainPose, Vec<String>), Error> {
    let start_opts = CalibrationOptions {
        method: CalMethod::Geometric,
        bootstrap: 0,
        ..*opts
    };
    let hm = calibrate_full(data, protocol, &start_opts)?.model;
    let root = &nodes[0];
    let root_frame = hm
        .segments
        .get(&root.seg.id())
        .and_then(|s| s.lab_from_segment.as_ref())
        .map(frame_isometry)
        .ok_or_else(|| {
            request(format!(
                "{}: the start has no frame for {}",
                data.source, root.seg
            ))
        })?;
    let r0 = root_frame.rotation;
    let into = |v: &Vector3<f64>| r0.inverse() * v;
    // Each segment's lab markers at the reference frame, from the start's templates.
    let lab_markers = |seg: SegmentId, labels: &[String]| -> Vec<Point3<f64>> {
        let Some(s) = hm.segments.get(&seg.id()) else {
            return Vec::new();
        };
        let place = s.lab_from_segment.as_ref().map(frame_isometry).or_else(|| {
            let j = JointId::with_child(seg)?;
            hm.segments
                .get(&j.parent().id())?
                .lab_from_segment
                .as_ref()
                .map(frame_isometry)
        });
        labels
            .iter()
            .map(|l| {
                let p = s
                    .markers
                    .get(l)
                    .map(|v| Point3::from(*v))
                    .unwrap_or_else(Point3::origin);
                place.map_or(p, |f| f * p)
            })
            .collect()
    };
    let mut origins: Vec<Vector3<f64>> = vec![root_frame.translation.vector; nodes.len()];
    let mut segments = Vec::with_capacity(nodes.len());
    for i in 0..nodes.len() {
        let node = &nodes[i];
        let Some(joint) = node.joint else {
            segments.push(ChainSegment {
                parent: None,
                joint: None,
                markers: lab_markers(node.seg, &node.labels)
                    .iter()
                    .map(|p| root_frame.inverse_transform_point(p))
                    .collect(),
            });
            continue;
        };
        let parent = node.parent.unwrap_or(0);
        let jj = hm
            .joints
            .get(&joint.id())
            .ok_or_else(|| request(format!("{}: the start has no joint {joint}", data.source)))?;
        let center = Vector3::from(jj.center);
        origins[i] = center;
        let flexion = Unit::new_normalize(into(&Vector3::from(jj.axes.flexion)));
        let k = kind(joint, protocol, opts);
        let cj = match k {
            JointKind::Hinge => {
                ChainJoint::hinge(Point3::from(into(&(center - origins[parent]))), flexion)
            }
            JointKind::TwoAxis { free_beta, offset } => {
                let abduction = Unit::new_normalize(into(&Vector3::from(
                    jj.axes.abduction.ok_or_else(|| {
                        request(format!(
                            "{}: the start's {joint} has no abduction axis",
                            data.source
                        ))
                    })?,
                )));
                let fixed = jj
                    .quality
                    .as_ref()
                    .and_then(|q| q.as_array())
                    .and_then(|a| a.iter().find_map(|q| q.get("fixed_in_parent")?.as_str()))
                    .unwrap_or("flexion");
                let first_is_flexion = fixed != "abduction";
                nodes[i].first_is_flexion = first_is_flexion;
                let (u, v) = if first_is_flexion {
                    (flexion, abduction)
                } else {
                    (abduction, flexion)
                };
                ChainJoint::two_axis(
                    Point3::from(into(&(center - origins[parent]))),
                    u,
                    v,
                    free_beta,
                    offset.then_some(0.0),
                )
            }
            JointKind::Ball => ChainJoint::ball(Point3::from(into(&(center - origins[parent])))),
            JointKind::ParallelHinge => {
                ChainJoint::parallel_hinge(Point3::from(into(&(center - origins[parent]))))
            }
        };
        let node = &nodes[i];
        segments.push(ChainSegment {
            parent: Some(parent),
            joint: Some(cj),
            markers: lab_markers(node.seg, &node.labels)
                .iter()
                .map(|p| Point3::from(into(&(p.coords - center))))
                .collect(),
        });
    }
    let pose0 = ChainPose {
        root: root_frame,
        joints: vec![JointAngles::default(); nodes.len()],
    };
    Ok((ChainModel { segments }, pose0, hm.warnings))
}

/// The chain from the markers alone, for marker sets the hierarchical
/// calibration cannot serve. Segment by segment from the root, each joint is
/// fitted to its child's markers expressed in its parent's coordinates (the
/// parent's pose in every frame comes from inverse kinematics of the chain
/// built so far): a sphere fit for a two-axis or ball joint's centre, with
/// its flexion axis across the markers' main direction of motion on the
/// sphere and its abduction axis along it; a circle fit for a hinge. Then
/// every axis is oriented as the hierarchical calibration orients it, and
/// the frames' states are fitted again. Returns the model and the states
/// of the frames given.
fn functional_start(
    observed: &[Vec<Option<Point3<f64>>>],
    protocol: &Protocol,
    opts: &CalibrationOptions,
    nodes: &mut [Node],
    source: &str,
    hand_mm: f64,
) -> Result<FunctionalStart, Error> {
    use handkin_fit::{
        AxisMethod, AxisOptions, CenterMethod, CenterOptions, Trajectories, fit_axis, fit_center,
        track_segment,
    };
    let n_frames = observed.first().map_or(0, Vec::len);
    let tree = tree(nodes);
    let (first, counts) = (&tree.first, &tree.counts);
    let markers_of = |i: usize| &observed[first[i]..first[i] + counts[i]];
    let mut first_is_flexion = vec![true; nodes.len()];
    let mut starts: Vec<Option<String>> = vec![None; nodes.len()];
    let root_t = Trajectories::unlabelled(markers_of(0).to_vec())
        .map_err(|e| Error::fit(format!("{source}: {} (the chain's root)", nodes[0].seg), e))?;
    let root = track_segment(&root_t)
        .map_err(|e| Error::fit(format!("{source}: {} (the chain's root)", nodes[0].seg), e))?;
    let Some(root0) = root.lab_from_segment[0] else {
        return Err(request(format!(
            "{source}: the chain's root {} has fewer than 3 of its markers at frame 0",
            nodes[0].seg
        )));
    };
    let anatomy = &super::chain_start::Anatomy::new(&root.reference, hand_mm);
    let mut model = ChainModel {
        segments: vec![ChainSegment {
            parent: None,
            joint: None,
            markers: root.reference.clone(),
        }],
    };
    let mut last = root0;
    let mut poses: Vec<ChainPose> = root
        .lab_from_segment
        .iter()
        .map(|p| {
            if let Some(p) = p {
                last = *p;
            }
            ChainPose {
                root: last,
                joints: vec![JointAngles::default(); nodes.len()],
            }
        })
        .collect();
    for i in 1..nodes.len() {
        let (Some(joint), Some(parent)) = (nodes[i].joint, nodes[i].parent) else {
            continue;
        };
        // The child's markers in the parent's coordinates, frame by frame.
        let local: Vec<Vec<Option<Point3<f64>>>> = markers_of(i)
            .iter()
            .map(|track| {
                (0..n_frames)
                    .map(|f| {
                        let at = chain_segment_poses(&model, &truncated(&poses[f], i))[parent];
                        track[f].map(|x| at.inverse_transform_point(&x))
                    })
                    .collect()
            })
            .collect();
        let k = kind(joint, protocol, opts);
        // Why its own motion does not place the joint, if it does not.
        let why = |e: handkin_fit::FitError| e.message().to_string();
        let from_motion = || -> Result<(ChainJoint, bool), String> {
            let t = Trajectories::unlabelled(local.clone()).map_err(why)?;
            let mut fif = first_is_flexion[i];
            let cj = match k {
                JointKind::Hinge | JointKind::ParallelHinge => {
                    let held = (k == JointKind::ParallelHinge)
                        .then(|| {
                            model.segments[parent]
                                .joint
                                .as_ref()
                                .map(|j| j.first_axis())
                        })
                        .flatten();
                    let axis = match held {
                        Some(d) => handkin_fit::axis::fit_axis_held(
                            &t,
                            &d,
                            &AxisOptions::with_method(AxisMethod::Geometric),
                        ),
                        None => fit_axis(&t, &AxisOptions::with_method(AxisMethod::Geometric)),
                    }
                    .map_err(why)?;
                    let u = axis.direction;
                    let foot = axis.point.coords - u.into_inner() * axis.point.coords.dot(&u);
                    if k == JointKind::ParallelHinge {
                        ChainJoint::parallel_hinge(Point3::from(foot))
                    } else {
                        ChainJoint::hinge(Point3::from(foot), u)
                    }
                }
                JointKind::TwoAxis { .. } | JointKind::Ball => {
                    let c = fit_center(&t, &CenterOptions::with_method(CenterMethod::Geometric))
                        .map_err(why)?
                        .center;
                    let (flexion, abduction) = motion_axes(&local, &c);
                    match k {
                        JointKind::TwoAxis { free_beta, offset } => {
                            // With two or more markers the child's rotations are
                            // known through a ball joint, and the two-axis fit of
                            // the hierarchical calibration gives both axes and
                            // which is fixed in the parent; with one, the axes
                            // come from the motion, abduction fixed in the parent
                            // (the virtual hand's default convention).
                            let fitted = (counts[i] >= 2)
                                .then(|| {
                                    two_axis_from_rotations(
                                        &model, observed, &poses, i, parent, c, &local, free_beta,
                                    )
                                })
                                .flatten();
                            match fitted {
                                Some((u, v)) => {
                                    fif = u.dot(&flexion).abs() >= v.dot(&flexion).abs();
                                    ChainJoint::two_axis(c, u, v, free_beta, offset.then_some(0.0))
                                }
                                None => {
                                    fif = false;
                                    ChainJoint::two_axis(
                                        c,
                                        abduction,
                                        flexion,
                                        free_beta,
                                        offset.then_some(0.0),
                                    )
                                }
                            }
                        }
                        _ => ChainJoint::ball(c),
                    }
                }
            };
            Ok((cj, fif))
        };
        let distal = super::chain_start::distal_markers(&model, observed, &poses, &tree, i, parent);
        let attempt = from_motion().and_then(|(cj, fif)| {
            let (seg, parent_seg) = (nodes[i].seg, nodes[parent].seg);
            super::chain_start::plausible(&cj, seg, parent_seg, &local, hand_mm).map(|()| (cj, fif))
        });
        let (cj, fif) = match attempt {
            Ok(found) => found,
            Err(why) => {
                starts[i] = Some(why);
                super::chain_start::anatomical_joint(
                    &model,
                    &tree,
                    &first_is_flexion,
                    i,
                    parent,
                    &distal,
                    k,
                    anatomy,
                )
            }
        };
        first_is_flexion[i] = fif;
        let origin = cj.center.coords;
        let markers = local
            .iter()
            .map(|track| {
                let at = track.iter().flatten().next().copied().unwrap_or(cj.center);
                Point3::from(at.coords - origin)
            })
            .collect();
        model.segments.push(ChainSegment {
            parent: Some(parent),
            joint: Some(cj),
            markers,
        });
        poses = refit_states(&model, observed, &poses, i + 1);
    }
    for (n, f) in nodes.iter_mut().zip(first_is_flexion) {
        n.first_is_flexion = f;
    }
    relabel(&model, &poses, &mut *nodes);
    orient(&mut model, &mut poses, &mut *nodes, protocol.side);
    let poses = refit_states(&model, observed, &poses, nodes.len());
    Ok(FunctionalStart {
        model,
        poses,
        anatomical: starts,
    })
}

/// What the functional start gives: the model, every frame's state, and,
/// per segment, why its joint was started from the anatomical guess
/// (`None` where its own motion placed it).
struct FunctionalStart {
    model: ChainModel,
    poses: Vec<ChainPose>,
    anatomical: Vec<Option<String>>,
}

type Axis = Unit<Vector3<f64>>;

/// A two-axis joint's axes (fixed in the parent, fixed in the child) from
/// the child's rotations, found by inverse kinematics with the joint taken
/// as a ball about `c`; `None` where the two-axis fit refuses them.
#[allow(clippy::too_many_arguments)]
fn two_axis_from_rotations(
    model: &ChainModel,
    observed: &[Vec<Option<Point3<f64>>>],
    poses: &[ChainPose],
    i: usize,
    parent: usize,
    c: Point3<f64>,
    local: &[Vec<Option<Point3<f64>>>],
    free_beta: bool,
) -> Option<(Axis, Axis)> {
    let mut with_ball = model.clone();
    with_ball.segments.push(ChainSegment {
        parent: Some(parent),
        joint: Some(ChainJoint::ball(c)),
        markers: local
            .iter()
            .map(|track| {
                let at = track.iter().flatten().next().copied().unwrap_or(c);
                Point3::from(at.coords - c.coords)
            })
            .collect(),
    });
    let states = refit_states(&with_ball, observed, poses, i + 1);
    let rotations: Vec<Option<UnitQuaternion<f64>>> =
        states.iter().map(|p| Some(p.joints[i].rotation)).collect();
    let opts = handkin_fit::TwoAxisOptions {
        beta: (!free_beta).then_some(std::f64::consts::FRAC_PI_2),
        ..Default::default()
    };
    let fit = handkin_fit::fit_two_axis(&rotations, &opts).ok()?;
    Some((fit.parent_axis, fit.child_axis))
}

/// A pose cut to the first `n` segments.
fn truncated(pose: &ChainPose, n: usize) -> ChainPose {
    ChainPose {
        root: pose.root,
        joints: pose.joints[..n.min(pose.joints.len())].to_vec(),
    }
}

/// Every frame's state by inverse kinematics of the model's first `n`
/// segments (the model holds exactly those), each frame started from its
/// own previous state.
fn refit_states(
    model: &ChainModel,
    observed: &[Vec<Option<Point3<f64>>>],
    poses: &[ChainPose],
    n: usize,
) -> Vec<ChainPose> {
    let n_markers: usize = model.segments.iter().map(|s| s.markers.len()).sum();
    poses
        .par_iter()
        .enumerate()
        .map(|(f, p)| {
            let frame: Vec<Option<Point3<f64>>> =
                observed[..n_markers].iter().map(|m| m[f]).collect();
            let start = truncated(p, n);
            let mut out = p.clone();
            if let Ok((fitted, _)) = fit_chain_pose(model, &frame, &start, &IK) {
                out.root = fitted.root;
                out.joints[..n].copy_from_slice(&fitted.joints);
            }
            out
        })
        .collect()
}

/// A two-axis joint's axes from its child's markers' motion about the
/// centre `c`: flexion across the main direction of motion on the sphere,
/// abduction along it (both across the mean direction to the markers).
fn motion_axes(
    local: &[Vec<Option<Point3<f64>>>],
    c: &Point3<f64>,
) -> (Unit<Vector3<f64>>, Unit<Vector3<f64>>) {
    let mut mean = Vector3::zeros();
    let mut dirs: Vec<Vec<Vector3<f64>>> = Vec::new();
    for track in local {
        let d: Vec<Vector3<f64>> = track
            .iter()
            .flatten()
            .filter_map(|p| (p - c).try_normalize(1e-9))
            .collect();
        mean += d.iter().sum::<Vector3<f64>>();
        dirs.push(d);
    }
    let d = mean.try_normalize(1e-12).unwrap_or_else(Vector3::x);
    let mut scatter = nalgebra::Matrix3::zeros();
    for track in &dirs {
        let n = track.len().max(1) as f64;
        let m = track.iter().sum::<Vector3<f64>>() / n;
        for x in track {
            let t = (x - m) - d * d.dot(&(x - m));
            scatter += t * t.transpose();
        }
    }
    let eig = nalgebra::SymmetricEigen::new(scatter);
    let k = eig.eigenvalues.imax();
    let t1 = eig.eigenvectors.column(k).into_owned();
    let t1 = (t1 - d * d.dot(&t1))
        .try_normalize(1e-12)
        .unwrap_or_else(|| d.cross(&Vector3::z()).normalize());
    (Unit::new_normalize(d.cross(&t1)), Unit::new_normalize(t1))
}

/// Labels each two-axis joint's axes, distal joints first: flexion is the
/// axis more nearly parallel to the flexion axes of the joints beyond it (a
/// finger's PIP for its MCP, the thumb's MCP for the TM, the fingers' MCPs
/// for the wrist), as the hierarchical calibration labels them; where no
/// joint lies beyond, the axis whose angle spans the larger range.
fn relabel(model: &ChainModel, poses: &[ChainPose], nodes: &mut [Node]) {
    let lab = chain_segment_poses(model, &poses[0]);
    let n = nodes.len();
    for i in (1..n).rev() {
        let Some(j) = model.segments[i].joint.as_ref() else {
            continue;
        };
        let (Some(parent), JointKind::TwoAxis { .. }) = (nodes[i].parent, j.kind) else {
            continue;
        };
        let u = lab[parent].rotation * j.first_axis().into_inner();
        let v = lab[i].rotation * j.second_axis().into_inner();
        let mut reference: Option<Vector3<f64>> = None;
        for k in i + 1..n {
            if nodes[k].parent != Some(i) {
                continue;
            }
            let Some(jk) = model.segments[k].joint.as_ref() else {
                continue;
            };
            let flex = match jk.kind {
                JointKind::Hinge | JointKind::ParallelHinge => {
                    lab[i].rotation * jk.first_axis().into_inner()
                }
                JointKind::TwoAxis { .. } if nodes[k].first_is_flexion => {
                    lab[i].rotation * jk.first_axis().into_inner()
                }
                JointKind::TwoAxis { .. } => lab[k].rotation * jk.second_axis().into_inner(),
                JointKind::Ball => continue,
            };
            reference = Some(match reference {
                Some(r) if r.dot(&flex) < 0.0 => r - flex,
                Some(r) => r + flex,
                None => flex,
            });
        }
        nodes[i].first_is_flexion = match reference {
            Some(r) => u.dot(&r).abs() >= v.dot(&r).abs(),
            None => {
                let spread = |a: usize| {
                    let (lo, hi) = poses.iter().fold((f64::MAX, f64::MIN), |(lo, hi), p| {
                        let x = p.joints[i].angles[a];
                        (lo.min(x), hi.max(x))
                    });
                    hi - lo
                };
                spread(0) >= spread(1)
            }
        };
    }
}

/// Orients every axis as the hierarchical calibration does: positive
/// flexion moves the distal part away from the dorsal side, and positive
/// abduction is radial. The wrist's and the fingers' flexion axes follow the
/// hand's radial direction ([`radial_direction`]); a PIP, a DIP or the
/// thumb's IP without it follows the digit's joint before it
/// ([`digit_parent`]); the rest (the thumb's TM and MCP, a hand with one
/// finger), the side of the bone line its markers lie on. A flipped axis flips its
/// angle in every frame, so that no marker moves.
fn orient(
    model: &mut ChainModel,
    poses: &mut [ChainPose],
    nodes: &mut [Node],
    side: crate::model::Side,
) {
    let lab = chain_segment_poses(model, &poses[0]);
    let n = nodes.len();
    let radial = radial_direction(model, &lab, nodes, side);
    let mut dorsal_of: Vec<Option<Vector3<f64>>> = vec![None; n];
    // Each joint's flexion axis in the lab once oriented, for the joints
    // beyond it in the digit.
    let mut flexion_of: Vec<Option<Vector3<f64>>> = vec![None; n];
    for i in 1..n {
        let Some(parent) = nodes[i].parent else {
            continue;
        };
        let Some(j) = model.segments[i].joint.clone() else {
            continue;
        };
        let c = lab[parent] * j.center;
        let markers: Vec<Vector3<f64>> = model.segments[i]
            .markers
            .iter()
            .map(|m| (lab[i] * m).coords)
            .collect();
        let marker_mean = markers.iter().sum::<Vector3<f64>>() / markers.len().max(1) as f64;
        let next = (i + 1..n).find(|&k| nodes[k].parent == Some(i));
        let distal = match next {
            Some(k) => {
                (lab[i]
                    * model.segments[k]
                        .joint
                        .as_ref()
                        .map_or(Point3::origin(), |jk| jk.center))
                .coords
                    - c.coords
            }
            None => marker_mean - c.coords,
        };
        let distal = distal.try_normalize(1e-9).unwrap_or_else(Vector3::x);
        // A forearm hanging from the dorsum lies proximal of its joint.
        let distal = if nodes[i].reversed { -distal } else { distal };
        let off = marker_mean - c.coords;
        let across = off - distal * distal.dot(&off);
        let dorsal = if across.norm() > 1.0 {
            Some(across.normalize())
        } else {
            dorsal_of[parent]
        };
        dorsal_of[i] = dorsal;
        let parent_rot = lab[parent].rotation;
        let flips = match j.kind {
            JointKind::Hinge => {
                let u = parent_rot * j.first_axis().into_inner();
                let inner = digit_parent(nodes[i].joint).and_then(|pj| {
                    let k = nodes.iter().position(|nd| nd.joint == Some(pj))?;
                    flexion_of[k]
                });
                let flip = match (radial_rule(nodes[i].joint, radial), inner) {
                    (Some(r), _) => u.dot(&r) < 0.0,
                    // The digit's joint before it, already oriented: a digit
                    // flexes about nearly parallel axes, all one way.
                    (None, Some(f)) => u.dot(&f) < 0.0,
                    (None, None) => dorsal.is_some_and(|dv| u.cross(&distal).dot(&dv) > 0.0),
                };
                flexion_of[i] = Some(if flip { -u } else { u });
                if flip {
                    let joint = ChainJoint::hinge(j.center, -j.first_axis());
                    model.segments[i].joint = Some(joint);
                }
                [flip, false]
            }
            JointKind::TwoAxis { free_beta, offset } => {
                let u = j.first_axis();
                let r1 = UnitQuaternion::from_axis_angle(&u, poses[0].joints[i].angles[0]);
                let v_now = parent_rot * (r1 * j.second_axis().into_inner());
                let u_lab = parent_rot * u.into_inner();
                let (flex, abd) = if nodes[i].first_is_flexion {
                    (u_lab, v_now)
                } else {
                    (v_now, u_lab)
                };
                let flip_flex = match radial_rule(nodes[i].joint, radial) {
                    Some(r) => flex.dot(&r) < 0.0,
                    None => dorsal.is_some_and(|dv| flex.cross(&distal).dot(&dv) > 0.0),
                };
                let flex = if flip_flex { -flex } else { flex };
                flexion_of[i] = Some(flex);
                let mut along = distal.cross(&flex);
                if side == crate::model::Side::Left {
                    along = -along;
                }
                let flip_abd = abd.dot(&along) < 0.0;
                let (flip_u, flip_v) = if nodes[i].first_is_flexion {
                    (flip_flex, flip_abd)
                } else {
                    (flip_abd, flip_flex)
                };
                if flip_u || flip_v {
                    let su = if flip_u { -1.0 } else { 1.0 };
                    let sv = if flip_v { -1.0 } else { 1.0 };
                    let uu = Unit::new_unchecked(u.into_inner() * su);
                    let vv = Unit::new_unchecked(j.second_axis().into_inner() * sv);
                    let mut joint = ChainJoint::two_axis(
                        j.center,
                        uu,
                        vv,
                        free_beta,
                        offset.then_some(j.offset),
                    );
                    joint.beta = if free_beta {
                        uu.dot(&vv).clamp(-1.0, 1.0).acos()
                    } else {
                        j.beta
                    };
                    model.segments[i].joint = Some(joint);
                }
                [flip_u, flip_v]
            }
            _ => [false, false],
        };
        for p in poses.iter_mut() {
            for (a, flip) in flips.iter().enumerate() {
                if *flip {
                    p.joints[i].angles[a] = -p.joints[i].angles[a];
                }
            }
        }
    }
}

/// The direction a finger's or the wrist's flexion axis points for
/// flexion to be positive, in the lab at the reference pose: radially (from
/// the little finger's MCP towards the index's) on a right hand, ulnarly on
/// a left. Flexion turns the bone's distal direction `d` towards the palm,
/// `f × d · dorsal < 0`; with the dorsal normal `d × r` of a right hand (`r`
/// radial; `r × d` on a left) that is `f · r > 0` (left: `< 0`), and a
/// rotation about `f` leaves `f · r` as it is, so the rule holds in any
/// pose. It needs no marker on the dorsal side of a bone, as the markers'
/// offset from the bone line does: ART's joint points sit on the joints,
/// where that offset is noise (it reversed every MCP of ART's left hand).
/// `None` without two fingers' MCPs.
fn radial_direction(
    model: &ChainModel,
    lab: &[Isometry3<f64>],
    nodes: &[Node],
    side: crate::model::Side,
) -> Option<Vector3<f64>> {
    let mcp = |f: Finger| -> Option<Point3<f64>> {
        let i = nodes
            .iter()
            .position(|nd| nd.joint == Some(JointId::Mcp(f)))?;
        let parent = nodes[i].parent?;
        Some(lab[parent] * model.segments[i].joint.as_ref()?.center)
    };
    let present: Vec<Point3<f64>> = Finger::ALL.iter().filter_map(|&f| mcp(f)).collect();
    let (first, last) = (present.first()?, present.last()?);
    let r = (first - last).try_normalize(1e-6)?;
    Some(match side {
        crate::model::Side::Right => r,
        crate::model::Side::Left => -r,
    })
}

/// The joint before `joint` in its digit whose flexion axis it runs nearly
/// parallel to: a finger's MCP for its PIP, its PIP for its DIP, the
/// thumb's MCP for its IP (the paper gives the two one axis).
fn digit_parent(joint: Option<JointId>) -> Option<JointId> {
    match joint? {
        JointId::Pip(f) => Some(JointId::Mcp(f)),
        JointId::Dip(f) => Some(JointId::Pip(f)),
        JointId::ThumbIp => Some(JointId::ThumbMcp),
        _ => None,
    }
}

/// The radial rule's direction for `joint`'s flexion axis: the wrist's and
/// the fingers' joints ([`radial_direction`]); `None` for the thumb's, whose
/// flexion axes lie across the hand's.
fn radial_rule(joint: Option<JointId>, radial: Option<Vector3<f64>>) -> Option<Vector3<f64>> {
    match joint? {
        JointId::Wrist | JointId::Mcp(_) | JointId::Pip(_) | JointId::Dip(_) => radial,
        _ => None,
    }
}

/// Each chain marker's trajectory, in the chain's order.
fn observations(data: &MarkerData, nodes: &[Node]) -> Result<Vec<Vec<Option<Point3<f64>>>>, Error> {
    let mut out = Vec::new();
    let mut missing = Vec::new();
    for n in nodes {
        for l in &n.labels {
            match data.marker_index(l) {
                Some(i) => out.push(data.trajectory(i).to_vec()),
                None => missing.push(l.clone()),
            }
        }
    }
    if !missing.is_empty() {
        let total = nodes.iter().map(|n| n.labels.len()).sum();
        return Err(crate::trial::missing_labels(
            data,
            &missing,
            total,
            "the protocol's",
        ));
    }
    Ok(out)
}

/// Every frame's state by inverse kinematics, each started from the frame
/// before (the root from its own markers where it has three).
fn start_poses(
    model: &ChainModel,
    observed: &[Vec<Option<Point3<f64>>>],
    pose0: &ChainPose,
    options: &ChainOptions,
) -> Vec<ChainPose> {
    let n_frames = observed.first().map_or(0, Vec::len);
    let n_root = model.segments[0].markers.len();
    let mut out: Vec<ChainPose> = Vec::with_capacity(n_frames);
    let mut prev = pose0.clone();
    for f in 0..n_frames {
        let frame: Vec<Option<Point3<f64>>> = observed.iter().map(|m| m[f]).collect();
        let mut start = prev.clone();
        if let Some(root) = fit_rigid(&model.segments[0].markers, &frame[..n_root]) {
            start.root = root;
        }
        let pose = fit_chain_pose(model, &frame, &start, options)
            .map(|(p, _)| p)
            .unwrap_or(start);
        prev = pose.clone();
        out.push(pose);
    }
    out
}

/// Every present sample's distance from the model.
fn residual_norms(
    model: &ChainModel,
    poses: &[ChainPose],
    observed: &[Vec<Option<Point3<f64>>>],
) -> Vec<f64> {
    poses
        .iter()
        .enumerate()
        .flat_map(|(f, p)| {
            chain_markers(model, p)
                .into_iter()
                .zip(observed.iter().map(move |m| m[f]))
                .filter_map(|(q, o)| o.map(|o| (q - o).norm()))
                .collect::<Vec<_>>()
        })
        .collect()
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Calibrates the hand as one kinematic chain (see the module docs).
pub(super) fn calibrate_chain(
    data: &MarkerData,
    protocol: &Protocol,
    opts: &CalibrationOptions,
) -> Result<Calibration, Error> {
    let source = data.source.clone();
    let mut nodes = nodes(protocol, &source)?;
    let observed = observations(data, &nodes)?;
    if data.n_frames() < handkin_fit::MIN_FRAMES {
        return Err(request(format!(
            "{source}: {} frames; the chain fit needs at least {}",
            data.n_frames(),
            handkin_fit::MIN_FRAMES
        )));
    }
    let n_frames = data.n_frames();
    // Coarse to fine: the model first from every `stride`-th frame, each
    // started by inverse kinematics from the frame before; then every frame,
    // each started from its coarse neighbour's state.
    let stride = n_frames.div_ceil(COARSE_FRAMES).max(1);
    let coarse: Vec<Vec<Option<Point3<f64>>>> = observed
        .iter()
        .map(|m| m.iter().step_by(stride).copied().collect())
        .collect();
    let hierarchical = protocol.hierarchical_faults().is_empty();
    let mut warnings: Vec<String> = data
        .warnings
        .iter()
        .map(|w| format!("{source}: {w}"))
        .collect();
    let tracks: Vec<&[Option<Point3<f64>>]> = observed
        .iter()
        .skip(nodes[0].labels.len())
        .map(Vec::as_slice)
        .collect();
    let span_hand_mm = super::chain_start::hand_length_from_span(&tracks)
        .unwrap_or(super::anthropometry::REFERENCE_HAND_LENGTH_MM);
    let (start, coarse_start, anatomical) = if hierarchical {
        let (start, pose0, w) = hierarchical_start(data, protocol, opts, &mut nodes)?;
        warnings = w;
        let poses = start_poses(&start, &coarse, &pose0, &IK);
        (start, poses, vec![None; nodes.len()])
    } else {
        warnings.extend(skipped_warning(protocol, &source));
        let fs = functional_start(&coarse, protocol, opts, &mut nodes, &source, span_hand_mm)?;
        (fs.model, fs.poses, fs.anatomical)
    };
    let tree = tree(&nodes);
    let residual_median = median(residual_norms(&start, &coarse_start, &coarse));
    let huber = (2.5 * residual_median).max(HUBER_MIN_MM);
    // The median length of a 3-D Gaussian residual is about 1.54 σ.
    let noise_mm = (residual_median / 1.54).max(0.05);
    let robust = ChainOptions {
        huber_mm: Some(huber),
        max_iterations: 100,
        tolerance: 1e-10,
        // A micrometre or a twentieth of a millidegree: far below the noise.
        step_tolerance: 1e-3,
    };
    let fail = |e| Error::fit(format!("{source}: chain fit"), e);
    // The coarse fit is free; then the data say which joints they
    // determine, and the others are held from the start on. (Holding the
    // joints started from the hand's proportions during the first coarse
    // fit, before the data had spoken, pulled ART's left hand 60 mm askew:
    // its thumb's points are not where a hand's proportions put them.)
    let first_is_flexion: Vec<bool> = nodes.iter().map(|n| n.first_is_flexion).collect();
    let mut fit =
        fit_chain_with_priors(&start, &coarse, &coarse_start, &robust, &[]).map_err(fail)?;
    let coarse_rate = data.rate_hz / stride as f64;
    let determine = |fit: &handkin_fit::ChainFit, hand_mm: f64| {
        super::chain_priors::determine(
            &tree,
            &fit.model,
            &fit.poses,
            &coarse,
            &first_is_flexion,
            coarse_rate,
            hand_mm,
        )
    };
    // Judged first with the hand's size from its span; then each prior's σ
    // from the size that the joints the data place give.
    let mut determined = determine(&fit, span_hand_mm);
    let hand_mm = super::chain_priors::hand_length_from_model(&tree, &fit.model, &determined)
        .unwrap_or(span_hand_mm);
    for (i, d) in determined.iter_mut().enumerate() {
        if let Some(d) = d {
            d.set_prior_sd(super::chain_priors::prior_sd_mm(
                &tree, &fit.model, i, hand_mm,
            ));
        }
    }
    // Held: what the data do not determine, and what the coarse fit put
    // where no hand has a joint.
    let mut implausible: Vec<Option<String>> = vec![None; nodes.len()];
    let mut held: Vec<usize> = Vec::new();
    for i in 1..nodes.len() {
        if let Err(why) =
            super::chain_start::plausible_fitted(&fit.model, &fit.poses[0], &tree, i, hand_mm)
        {
            implausible[i] = Some(why);
        }
        if implausible[i].is_some() || determined[i].as_ref().is_none_or(|d| d.by_prior()) {
            held.push(i);
        }
    }
    // The priors of the held joints at the places the hand's proportions
    // give them on `model`, weighed as `frames` samples.
    let hold = |model: &ChainModel,
                seen: &[Vec<Option<Point3<f64>>>],
                poses: &[ChainPose],
                held: &[usize],
                frames: usize| {
        let at = places(model, seen, poses, &tree, &nodes, held, hand_mm);
        super::chain_priors::priors(
            &tree,
            model,
            &at,
            &first_is_flexion,
            hand_mm,
            noise_mm,
            frames,
        )
    };
    // With joints held, the coarse fit again from the start, holding them
    // from the outset, so that no joint the free fit sent astray pulls the rest.
    if !held.is_empty() {
        let n_coarse = coarse.first().map_or(0, Vec::len);
        let priors = hold(&start, &coarse, &coarse_start, &held, n_coarse);
        fit = fit_chain_with_priors(&start, &coarse, &coarse_start, &robust, &priors)
            .map_err(fail)?;
    }
    let fine_priors = hold(&fit.model, &coarse, &fit.poses, &held, n_frames);
    if stride > 1 || !fine_priors.is_empty() {
        let poses: Vec<ChainPose> = (0..n_frames)
            .into_par_iter()
            .map(|f| {
                let near = &fit.poses[(f / stride).min(fit.poses.len() - 1)];
                let frame: Vec<Option<Point3<f64>>> = observed.iter().map(|m| m[f]).collect();
                fit_chain_pose(&fit.model, &frame, near, &IK).map_or_else(|_| near.clone(), |p| p.0)
            })
            .collect();
        let coarse_iterations = fit.iterations;
        fit = fit_chain_with_priors(&fit.model, &observed, &poses, &robust, &fine_priors)
            .map_err(fail)?;
        fit.iterations += coarse_iterations;
    }
    // A joint the fine fit moved to where no hand has one is held where the
    // start put it, and the fit run once more.
    let strays: Vec<usize> = (1..nodes.len())
        .filter(|i| !held.contains(i))
        .filter(|&i| {
            super::chain_start::plausible_fitted(&fit.model, &fit.poses[0], &tree, i, hand_mm)
                .map_err(|why| implausible[i] = Some(why))
                .is_err()
        })
        .collect();
    if !strays.is_empty() {
        held.extend(&strays);
        held.sort_unstable();
        let priors = hold(&fit.model, &observed, &fit.poses, &held, n_frames);
        let before = fit.iterations;
        fit = fit_chain_with_priors(&fit.model, &observed, &fit.poses, &robust, &priors)
            .map_err(fail)?;
        fit.iterations += before;
    }
    // Labels and signs from the fitted chain, not the start's.
    relabel(&fit.model, &fit.poses, &mut nodes);
    orient(&mut fit.model, &mut fit.poses, &mut nodes, protocol.side);
    for &i in &held {
        if let Some(d) = determined[i].as_mut() {
            d.held = true;
        }
    }
    let prior_held: Vec<(JointId, &super::chain_priors::Determination)> = held
        .iter()
        .filter_map(|&i| Some((nodes[i].joint?, determined[i].as_ref()?)))
        .collect();
    // Every joint the fit put where no hand has one, in one warning.
    let strayed: Vec<String> = (1..nodes.len())
        .filter_map(|i| Some(format!("{}: {}", nodes[i].joint?, implausible[i].as_ref()?)))
        .collect();
    if !strayed.is_empty() {
        warnings.push(format!(
            "{source}: chain fit: the fit put {} where no hand has a joint, so the hand's proportions hold \
             {}: {}",
            if strayed.len() == 1 { "a joint" } else { "joints" },
            if strayed.len() == 1 { "it" } else { "them" },
            strayed.join("; ")
        ));
    }
    if let Some(w) = prior_warning(&source, &prior_held) {
        warnings.push(w);
    }
    if opts.bootstrap > 0 {
        warnings.push(format!(
            "{source}: chain fit: no confidence regions: the bootstrap ({} replicates asked) is not yet \
             implemented for the whole-chain method",
            opts.bootstrap
        ));
    }
    if fit.stop == ChainStop::MaxIterations {
        warnings.push(format!(
            "{source}: chain fit: stopped at the iteration limit ({}) before converging",
            fit.iterations
        ));
    }
    if fit.outliers > 0 {
        warnings.push(format!(
            "{source}: chain fit: {} samples end more than {huber:.2} mm from the model and were down-weighted \
             (Huber's loss): ghost samples, label swaps or skin artefact",
            fit.outliers
        ));
    }
    let extras = ChainExtras {
        determined,
        anatomical,
        hand_mm,
    };
    Ok(model_file(
        data, protocol, opts, &nodes, &fit, &observed, huber, warnings, &extras,
    ))
}

/// Where the hand's proportions put each joint in `held`, in the model's
/// coordinates: [`super::chain_start::anatomical_joint`] on the model's
/// parent, and the child's markers' first samples carried into it (`poses`
/// are the states of the frames of `observed`).
fn places(
    model: &ChainModel,
    observed: &[Vec<Option<Point3<f64>>>],
    poses: &[ChainPose],
    tree: &super::chain_start::Tree,
    nodes: &[Node],
    held: &[usize],
    hand_mm: f64,
) -> Vec<super::chain_priors::Place> {
    let anatomy = super::chain_start::Anatomy::new(&model.segments[0].markers, hand_mm);
    let fif: Vec<bool> = nodes.iter().map(|n| n.first_is_flexion).collect();
    held.iter()
        .filter_map(|&i| {
            let parent = tree.parents[i]?;
            let kind = model.segments[i].joint.as_ref()?.kind;
            let distal =
                super::chain_start::distal_markers(model, observed, poses, tree, i, parent);
            let (guess, _) = super::chain_start::anatomical_joint(
                model, tree, &fif, i, parent, &distal, kind, &anatomy,
            );
            let u = model.segments[i]
                .joint
                .as_ref()
                .map(|j| j.first_axis().into_inner())?;
            let hinge = matches!(kind, JointKind::Hinge | JointKind::ParallelHinge);
            let radii = distal
                .iter()
                .filter(|d| d.segment == i)
                .map(|d| {
                    let v = d.at - guess.center;
                    let r = if hinge {
                        (v - u * u.dot(&v)).norm()
                    } else {
                        v.norm()
                    };
                    (d.marker, r)
                })
                .collect();
            Some(super::chain_priors::Place {
                segment: i,
                centre: guess.center,
                radii,
            })
        })
        .collect()
}

/// What the model file records of each joint beyond its geometry.
struct ChainExtras {
    determined: Vec<Option<super::chain_priors::Determination>>,
    anatomical: Vec<Option<String>>,
    hand_mm: f64,
}

/// The joints a protocol leaves out, in one warning: the digits together,
/// the wrist on its own.
fn skipped_warning(protocol: &Protocol, source: &str) -> Option<String> {
    let skipped = protocol.skipped_joints();
    if skipped.is_empty() {
        return None;
    }
    let mut reasons: Vec<String> = Vec::new();
    for (_, why) in &skipped {
        if !reasons.contains(why) {
            reasons.push(why.clone());
        }
    }
    let names: Vec<String> = skipped.iter().map(|(j, _)| j.id()).collect();
    Some(format!(
        "{source}: not calibrated, as the protocol leaves them out: {} ({})",
        names.join(", "),
        reasons.join("; ")
    ))
}

/// The one warning that names every prior-determined joint, with what
/// would determine it.
fn prior_warning(
    source: &str,
    held: &[(JointId, &super::chain_priors::Determination)],
) -> Option<String> {
    if held.is_empty() {
        return None;
    }
    let each: Vec<String> = held
        .iter()
        .map(|(j, d)| {
            let more = match d.rom_needed_deg {
                _ if 3 * d.markers_beyond < d.dof_beyond => format!(
                    "{} marker{} beyond it for the {} degrees of freedom of it and the joints beyond: no \
                     frame tells their angles apart; a marker on its child segment would",
                    d.markers_beyond,
                    if d.markers_beyond == 1 { "" } else { "s" },
                    d.dof_beyond
                ),
                _ if d.one_marker_two_axes() => "one marker beyond a two-axis joint places its centre but \
                     not its axes (a turn about the line to the marker moves nothing): a second marker, off \
                     that line, would"
                    .to_string(),
                _ if d.too_still() => format!(
                    "the markers beyond it move only {:.1} mm against {}, under the {:.1} mm that can show a \
                     joint: move it",
                    d.motion_mm,
                    j.parent(),
                    d.min_motion_mm
                ),
                _ if d.held && d.expected_mm <= d.prior_sd_mm => {
                    "the fit put it where no hand has a joint (see the warning on where), so its markers' \
                     motion, though enough, does not hold it"
                        .to_string()
                }
                _ if d.rom_deg >= super::chain_priors::MAX_RANGE_DEG => {
                    "its fitted angle spins through a half turn or more, so its markers do not hold it"
                        .to_string()
                }
                Some(r) => format!("{r:.0} deg of flexion would determine it"),
                None => format!(
                    "no flexion range up to {:.0} deg would: more markers beyond it would",
                    crate::gate::MAX_ROM_DEG
                ),
            };
            let expected = if d.expected_mm.is_finite() {
                format!("{:.1} mm", d.expected_mm)
            } else {
                "unbounded".to_string()
            };
            format!(
                "{j} (moved {:.0} deg; expected centre error {expected}, prior {:.1} mm; {more})",
                d.rom_deg, d.prior_sd_mm
            )
        })
        .collect();
    Some(format!(
        "{source}: chain fit: the motion does not determine {} joint{}, so the hand's proportions place \
         {} (determined: \"prior\"): {}",
        held.len(),
        if held.len() == 1 { "" } else { "s" },
        if held.len() == 1 { "it" } else { "them" },
        each.join("; ")
    ))
}

/// The model file of a chain fit.
#[allow(clippy::too_many_arguments)]
fn model_file(
    data: &MarkerData,
    protocol: &Protocol,
    opts: &CalibrationOptions,
    nodes: &[Node],
    fit: &handkin_fit::ChainFit,
    observed: &[Vec<Option<Point3<f64>>>],
    huber: f64,
    warnings: Vec<String>,
    extras: &ChainExtras,
) -> Calibration {
    let model = &fit.model;
    let pose0 = &fit.poses[0];
    let lab = chain_segment_poses(model, pose0);
    let start_name = if protocol.hierarchical_faults().is_empty() {
        "hierarchical"
    } else {
        "functional"
    };
    // Each segment's first marker index in the chain's order.
    let mut first = Vec::with_capacity(nodes.len());
    let mut m = 0;
    for seg in &model.segments {
        first.push(m);
        m += seg.markers.len();
    }
    let mut segments = BTreeMap::new();
    let mut chain_segments = Vec::new();
    let mut joints = BTreeMap::new();
    let mut residuals = Vec::new();
    for (i, node) in nodes.iter().enumerate() {
        let seg = &model.segments[i];
        segments.insert(
            node.seg.id(),
            SegmentJson {
                markers: node
                    .labels
                    .iter()
                    .cloned()
                    .zip(seg.markers.iter().map(|p| vec3(&p.coords)))
                    .collect(),
                lab_from_segment: Some(frame_json(&lab[i])),
            },
        );
        let cj = seg.joint.as_ref();
        chain_segments.push(ChainSegmentJson {
            segment: node.seg.id(),
            parent: node.parent.map(|p| nodes[p].seg.id()),
            joint: node.joint.map(|j| j.id()),
            kind: cj.map(|j| {
                match j.kind {
                    JointKind::Hinge => "hinge",
                    JointKind::ParallelHinge => "hinge parallel to its parent's",
                    JointKind::TwoAxis { .. } => "two-axis",
                    JointKind::Ball => "ball",
                }
                .to_string()
            }),
            center: cj.map_or([0.0; 3], |j| vec3(&j.center.coords)),
            axes: cj.map_or([1.0, 0.0, 0.0, 0.0], |j| {
                let q = j.axes.quaternion();
                [q.w, q.i, q.j, q.k]
            }),
            beta_deg: cj.map_or(90.0, |j| j.beta.to_degrees()),
            free_beta: cj.is_some_and(|j| {
                matches!(
                    j.kind,
                    JointKind::TwoAxis {
                        free_beta: true,
                        ..
                    }
                )
            }),
            offset_mm: cj.map_or(0.0, |j| j.offset),
            offset: cj.is_some_and(|j| matches!(j.kind, JointKind::TwoAxis { offset: true, .. })),
            first_axis: if node.first_is_flexion {
                "flexion"
            } else {
                "abduction"
            }
            .to_string(),
            markers: node.labels.clone(),
            reference_angles_deg: pose0.joints[i].angles.map(f64::to_degrees),
            reference_rotation: {
                let q = pose0.joints[i].rotation.quaternion();
                [q.w, q.i, q.j, q.k]
            },
        });
        let (Some(joint), Some(cj), Some(parent)) = (node.joint, cj, node.parent) else {
            continue;
        };
        // The joint in the lab at the reference frame, and in its parent.
        let parent_pose = lab[parent];
        let center_lab = parent_pose * cj.center;
        let u_parent = cj.first_axis().into_inner();
        let (flex_parent, abd_parent) = match cj.kind {
            JointKind::TwoAxis { .. } => {
                let r1 =
                    UnitQuaternion::from_axis_angle(&cj.first_axis(), pose0.joints[i].angles[0]);
                let v_parent = r1 * cj.second_axis().into_inner();
                if node.first_is_flexion {
                    (u_parent, Some(v_parent))
                } else {
                    (v_parent, Some(u_parent))
                }
            }
            _ => (u_parent, None),
        };
        let to_lab = |v: &Vector3<f64>| parent_pose.rotation * v;
        let flexion = to_lab(&flex_parent);
        let abduction = abd_parent.map(|a| to_lab(&a));
        // Towards the segment's markers, or (a segment posed through the
        // chain, with none) towards the next joint's centre.
        let beyond = if seg.markers.is_empty() {
            (i + 1..nodes.len())
                .find(|&k| nodes[k].parent == Some(i))
                .and_then(|k| model.segments[k].joint.as_ref())
                .map(|jk| lab[i] * jk.center)
        } else {
            Some(lab[i] * super::centroid(&seg.markers))
        };
        let distal = beyond.map_or(Vector3::zeros(), |p| p.coords - center_lab.coords);
        let y = match abduction {
            Some(a) => a - flexion * flexion.dot(&a),
            None => distal - flexion * flexion.dot(&distal),
        };
        // A direction along the flexion axis (or none) gives no second axis:
        // any normal to the flexion axis then serves, never a NaN.
        let y = y.try_normalize(1e-9).unwrap_or_else(|| {
            flexion
                .cross(&Vector3::x())
                .try_normalize(1e-6)
                .unwrap_or_else(|| flexion.cross(&Vector3::y()).normalize())
        });
        let d = extras.determined[i].as_ref();
        let child_rms = {
            let r = &fit.marker_rms_mm[first[i]..first[i] + seg.markers.len()];
            (r.iter().map(|x| x * x).sum::<f64>() / r.len().max(1) as f64).sqrt()
        };
        joints.insert(
            joint.id(),
            JointJson {
                center: vec3(&center_lab.coords),
                axes: AxesJson {
                    flexion: vec3(&flexion),
                    abduction: abduction.map(|a| vec3(&a)),
                },
                parent: joint.parent().id(),
                child: joint.child().id(),
                // In the joint's anatomical parent: the chain's own parent,
                // or (a forearm hanging from the dorsum) the chain's child.
                center_in_parent: if node.reversed {
                    vec3(&lab[i].inverse_transform_point(&center_lab).coords)
                } else {
                    vec3(&cj.center.coords)
                },
                axes_in_parent: if node.reversed {
                    let back = lab[i].rotation.inverse();
                    AxesJson {
                        flexion: vec3(&(back * flexion)),
                        abduction: abduction.map(|a| vec3(&(back * a))),
                    }
                } else {
                    AxesJson {
                        flexion: vec3(&flex_parent),
                        abduction: abd_parent.map(|a| vec3(&a)),
                    }
                },
                functional_frame: Some(FrameJson {
                    origin: vec3(&center_lab.coords),
                    x: vec3(&flexion),
                    y: vec3(&y),
                    z: vec3(&flexion.cross(&y)),
                }),
                quality: Some(serde_json::Value::Array(vec![json!({
                    "fit": "whole chain",
                    "kind": chain_segments[i].kind,
                    // The anatomical parent's axis: a hanging forearm's
                    // wrist carries the chain's second axis in the forearm.
                    "fixed_in_parent": match (node.reversed, node.first_is_flexion) {
                        (false, _) => chain_segments[i].first_axis.as_str(),
                        (true, true) => "abduction",
                        (true, false) => "flexion",
                    },
                    "beta_deg": cj.beta.to_degrees(),
                    "child_marker_rms_mm": child_rms,
                    "start": match &extras.anatomical[i] {
                        Some(_) => "a hand of standard proportions",
                        None => "its own motion",
                    },
                    "start_note": extras.anatomical[i],
                    "expected_center_error_mm": d.map(|d| d.expected_mm).filter(|x| x.is_finite()),
                    "prior_sd_mm": d.map(|d| d.prior_sd_mm),
                    "flexion_rom_deg": d.map(|d| d.rom_deg),
                    "marker_motion_mm": d.map(|d| d.motion_mm),
                    "abduction_rom_deg": d.and_then(|d| d.abduction_rom_deg),
                    "hand_length_mm": extras.hand_mm,
                })])),
                confidence: None,
                rom_check: d
                    .map(|d| rom_check(joint, d, &opts.targets))
                    .into_iter()
                    .collect(),
                determined: Some(
                    if d.is_none_or(|d| d.by_prior()) {
                        "prior"
                    } else {
                        "data"
                    }
                    .to_string(),
                ),
            },
        );
        residuals.push(ResidualSeries {
            joint,
            fit: "chain".to_string(),
            markers: node.labels.clone(),
            values_mm: frame_rms(fit, observed, first[i], seg.markers.len()),
        });
    }
    let unique = crate::each_once(warnings);
    let mut model_json = ModelJson {
        handkin_version: env!("CARGO_PKG_VERSION").to_string(),
        side: protocol.side,
        method: opts.method.name().to_string(),
        protocol: protocol.name.clone(),
        reference_frame: 0,
        segments,
        joints,
        bootstrap: None,
        warnings: unique,
        chain: Some(ChainJson {
            segments: chain_segments,
            rms_mm: fit.rms_mm,
            huber_mm: huber,
            outliers: fit.outliers,
            iterations: fit.iterations,
            stop: match fit.stop {
                ChainStop::Converged => "converged",
                ChainStop::NoDescent => "no descent",
                ChainStop::MaxIterations => "iteration limit",
            }
            .to_string(),
            start: start_name.to_string(),
        }),
        zero: None,
    };
    // Centres beyond their segments: the chain's own, not its start's.
    let reach = super::plausibility::centre_reach_warnings(&model_json);
    model_json
        .warnings
        .retain(|w| !super::plausibility::is_centre_reach_warning(w));
    model_json.warnings.extend(reach);
    let splay = super::plausibility::axis_alignment_warnings(&model_json);
    model_json.warnings.extend(splay);
    let scale = super::plausibility::scale_warnings(&model_json);
    model_json.warnings.extend(scale);
    Calibration {
        model: model_json,
        residuals,
        rate_hz: data.rate_hz,
        first_frame: data.first_frame,
    }
}

/// The range-of-motion gate's check of a chain joint: its centre (2-DoF
/// and ball joints) or its axis (hinges), for the range its fitted angles span.
fn rom_check(
    joint: JointId,
    d: &super::chain_priors::Determination,
    targets: &crate::gate::Targets,
) -> crate::gate::RomCheck {
    let name = super::joint_name(joint);
    match &d.layout {
        super::chain_priors::Layout::Center(l) => {
            crate::gate::check_center(&name, l, d.rom_deg, targets.center_mm)
        }
        super::chain_priors::Layout::Axis(l) => {
            crate::gate::check_axis(&format!("{name} flexion"), l, d.rom_deg, targets.axis_deg)
        }
    }
}

/// Per frame, the RMS residual of the chain's markers `first..first + n`
/// (`None` where none of them is present).
fn frame_rms(
    fit: &handkin_fit::ChainFit,
    observed: &[Vec<Option<Point3<f64>>>],
    first: usize,
    n: usize,
) -> Vec<Option<f64>> {
    fit.poses
        .iter()
        .enumerate()
        .map(|(f, pose)| {
            let at = chain_markers(&fit.model, pose);
            let sq: Vec<f64> = (first..first + n)
                .filter_map(|m| observed[m][f].map(|o| (at[m] - o).norm_squared()))
                .collect();
            (!sq.is_empty()).then(|| (sq.iter().sum::<f64>() / sq.len() as f64).sqrt())
        })
        .collect()
}
