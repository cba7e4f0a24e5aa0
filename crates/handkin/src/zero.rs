//! The angles' zero: the pose from which a model measures every joint.
//!
//! A model measures each joint's rotation from its reference pose, the
//! calibration trial's frame `reference_frame` ([`crate::angles`]). Real
//! trials seldom start with the hand in line: a finger flexed 40° at frame 0
//! reads −40° when it is straight. The model's `zero` moves each joint's zero
//! to a pose the user chooses, as constant offsets subtracted from the angles
//! measured from the reference pose. That is exact, not a linearisation: for
//! a 2-DoF joint split as `Q = R_u(α) · R_v(β)` (`u` the axis fixed in the
//! parent), the rotation from a zero pose `Q₀ = R_u(α₀) · R_v(β₀)` is
//! `Q · Q₀⁻¹ = R_u(α − α₀) · R_v′(β − β₀)`, with `v′ = R_u(α₀) v` the child's
//! axis carried to the zero pose; a hinge is the case with no `u`.
//!
//! Three rules ([`ZeroRule`]):
//! - **functional** (the default): 0 where the bones are in line. Each bone's
//!   long axis is the line through its two joint centres at the reference
//!   pose: the metacarpal's from the wrist to the MCP, the proximal
//!   phalanx's from the MCP to the PIP, the middle phalanx's from the PIP to
//!   the DIP; the thumb metacarpal's from the TM to the thumb's MCP, its
//!   proximal phalanx's from the MCP to the IP. The thumb TM is zero when its
//!   metacarpal lies along the index metacarpal (wrist to index MCP), the
//!   reference of clinical thumb goniometry. A joint's zero is the rotation,
//!   in its own axes and order, that brings its child's long axis onto its
//!   parent's ([`bones_in_line`]); what a hinge cannot reach (the two lines
//!   not in one plane normal to its axis) is recorded as `misalignment_deg`.
//!   A joint without both lines keeps the reference pose, with the reason:
//!   the wrist (the model has no elbow, so no forearm long axis), the DIPs
//!   and the thumb's IP (no joint beyond the distal phalanx; its one nail
//!   marker sits above the bone, 27–37° off its axis on the virtual hand),
//!   and any joint whose neighbouring centre the model lacks.
//! - **frame:N**: 0 at frame N of the calibration trial (0-based, as the
//!   trial was calibrated): the angles the model measures there.
//! - **static:FILE**: 0 at a static trial: the median of each joint's
//!   angles over its frames, with a warning where a joint moved more than
//!   [`STATIC_MOTION_DEG`] in it.

use std::collections::BTreeMap;

use nalgebra::{Unit, Vector3};
use serde::{Deserialize, Serialize};

use crate::angles::{Angles, TwoAxisOrder};
use crate::error::{Error, ErrorKind};
use crate::model::{Finger, JointId, ModelJson};
use crate::virtual_hand::Dof;

/// A static trial's joint that moves more than this (degrees, 5th to 95th
/// percentile) is warned about: its zero is then an average pose.
pub const STATIC_MOTION_DEG: f64 = 5.0;

/// Which pose the angles are measured from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ZeroRule {
    /// Where the bones are in line (see the module docs).
    #[default]
    Functional,
    /// Frame N of the calibration trial, 0-based.
    Frame(usize),
}

impl ZeroRule {
    /// The rule's name, as `--zero` takes it.
    pub fn name(self) -> String {
        match self {
            Self::Functional => "functional".into(),
            Self::Frame(n) => format!("frame:{n}"),
        }
    }
}

/// A zero as the user asks for it (`--zero`): a rule the calibration
/// applies, or a static trial's file.
#[derive(Debug, Clone, PartialEq)]
pub enum ZeroChoice {
    /// `functional` or `frame:N`.
    Rule(ZeroRule),
    /// `static:FILE`.
    Static(std::path::PathBuf),
}

impl std::str::FromStr for ZeroChoice {
    type Err = String;

    /// Reads `functional`, `frame:N` or `static:FILE`; the error names what
    /// was expected.
    fn from_str(s: &str) -> Result<Self, String> {
        if s == "functional" {
            return Ok(Self::Rule(ZeroRule::Functional));
        }
        if let Some(n) = s.strip_prefix("frame:") {
            return n
                .parse::<usize>()
                .map(|n| Self::Rule(ZeroRule::Frame(n)))
                .map_err(|_| format!("frame:{n}: N must be a frame number, 0 or more"));
        }
        if let Some(f) = s.strip_prefix("static:") {
            if f.is_empty() {
                return Err("static:FILE needs the static trial's file".into());
            }
            return Ok(Self::Static(f.into()));
        }
        Err(format!(
            "{s:?}: expected functional, frame:N or static:FILE"
        ))
    }
}

impl ZeroChoice {
    /// The rule the calibration itself applies: a static trial's zero is set
    /// after it ([`set_static`]), over the functional one.
    pub fn rule(&self) -> ZeroRule {
        match self {
            Self::Rule(r) => *r,
            Self::Static(_) => ZeroRule::Functional,
        }
    }
}

/// Sets `model`'s zero at the static trial in `path` (read, never
/// modified): the trial measured from the reference pose, each joint's
/// median angles ([`at_static`]); the warnings join the model's.
///
/// # Errors
/// The file's read error, the measurement's (missing markers, a trial of
/// the other hand), or [`at_static`]'s.
pub fn set_static(model: &mut ModelJson, path: &std::path::Path) -> Result<(), Error> {
    let data = crate::trial::read(path)?;
    model.zero = None;
    let angles = match crate::commands::measure_trial(model, &data, "being calibrated") {
        Ok(angles) => angles,
        Err(crate::commands::TrialError::Refused(e) | crate::commands::TrialError::Side(e)) => {
            return Err(e);
        }
    };
    let (zero, warnings) = at_static(&angles, &path.display().to_string())?;
    model.zero = Some(zero);
    model.warnings.extend(warnings);
    Ok(())
}

/// The model's zero (`zero` in the model file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ZeroJson {
    /// The rule: `functional`, `frame:N` or `static:FILE`.
    pub rule: String,
    /// Joint id → its zero, as angles measured from the reference pose.
    pub joints: BTreeMap<String, JointZeroJson>,
}

/// One joint's zero.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JointZeroJson {
    /// The flexion, measured from the reference pose, that reads 0, degrees.
    pub flexion_deg: f64,
    /// The same for the abduction of a 2-DoF joint, degrees.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub abduction_deg: Option<f64>,
    /// What set it: `bones in line`, `reference frame`, `frame N` or `static trial`.
    pub from: String,
    /// The angle left between the two long axes at the zero, degrees
    /// (functional rule: a hinge whose axis is not normal to both lines).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub misalignment_deg: Option<f64>,
    /// Why the zero is not the rule's (a joint kept at the reference pose).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub note: Option<String>,
}

impl ZeroJson {
    /// The offset of `joint`'s `dof`, degrees (0 when the model records none).
    pub fn offset(&self, joint: JointId, dof: Dof) -> f64 {
        self.joints
            .get(&joint.id())
            .and_then(|z| match dof {
                Dof::Flexion => Some(z.flexion_deg),
                Dof::Abduction => z.abduction_deg,
            })
            .unwrap_or(0.0)
    }

    /// The joints kept at the reference pose, grouped by reason, in one
    /// line (`None` when every joint follows the rule).
    pub fn kept_at_reference(&self) -> Option<String> {
        let mut by_note: Vec<(&str, Vec<&str>)> = Vec::new();
        for (j, z) in &self.joints {
            let Some(n) = &z.note else { continue };
            match by_note.iter_mut().find(|(m, _)| m == n) {
                Some((_, js)) => js.push(j),
                None => by_note.push((n, vec![j])),
            }
        }
        (!by_note.is_empty()).then(|| {
            by_note
                .iter()
                .map(|(n, js)| format!("{} ({n})", js.join(", ")))
                .collect::<Vec<_>>()
                .join("; ")
        })
    }
}

/// Subtracts the model's zero from `angles` (measured from the reference
/// pose), each result wrapped into (−180°, 180°].
pub fn apply(zero: &ZeroJson, angles: &mut Angles) {
    for s in &mut angles.joints {
        let f0 = zero.offset(s.joint, Dof::Flexion);
        shift(&mut s.flexion_deg, f0);
        if let Some(a) = s.abduction_deg.as_mut() {
            shift(a, zero.offset(s.joint, Dof::Abduction));
        }
    }
}

fn shift(series: &mut [Option<f64>], by: f64) {
    if by == 0.0 {
        return;
    }
    for v in series.iter_mut().flatten() {
        *v = wrap_deg(*v - by);
    }
}

/// `deg` wrapped into (−180, 180].
fn wrap_deg(deg: f64) -> f64 {
    let w = deg.rem_euclid(360.0);
    if w > 180.0 { w - 360.0 } else { w }
}

/// The functional zero of `model`: every joint's bones in line (module docs).
pub fn functional(model: &ModelJson) -> ZeroJson {
    let mut joints = BTreeMap::new();
    for (id, joint) in &model.joints {
        let Some(j) = JointId::from_id(id) else {
            continue;
        };
        let z = match functional_joint(model, j) {
            Ok(z) => z,
            Err(note) => JointZeroJson {
                flexion_deg: 0.0,
                abduction_deg: joint.axes.abduction.map(|_| 0.0),
                from: "reference frame".into(),
                misalignment_deg: None,
                note: Some(note),
            },
        };
        joints.insert(id.clone(), z);
    }
    ZeroJson {
        rule: ZeroRule::Functional.name(),
        joints,
    }
}

/// The joints whose centres give the parent's and the child's long axes of
/// `j`: (proximal end of the parent's line, distal end of the child's).
fn bone_ends(j: JointId) -> Result<(JointId, JointId), String> {
    match j {
        JointId::Wrist => Err("the model has no elbow, so the forearm has no long axis".into()),
        JointId::Dip(_) | JointId::ThumbIp => Err(
            "no joint lies beyond the distal phalanx to give its long axis, and its nail \
             marker sits above the bone"
                .into(),
        ),
        JointId::Mcp(f) => Ok((JointId::Wrist, JointId::Pip(f))),
        JointId::Pip(f) => Ok((JointId::Mcp(f), JointId::Dip(f))),
        JointId::ThumbTm => Ok((JointId::Wrist, JointId::ThumbMcp)),
        JointId::ThumbMcp => Ok((JointId::ThumbTm, JointId::ThumbIp)),
    }
}

fn functional_joint(model: &ModelJson, j: JointId) -> Result<JointZeroJson, String> {
    let (proximal, distal) = bone_ends(j)?;
    let centre = |k: JointId| -> Result<Vector3<f64>, String> {
        model
            .joints
            .get(&k.id())
            .map(|jj| Vector3::from(jj.center))
            .ok_or_else(|| format!("the model has no {k}, an end of its bones' long axes"))
    };
    let joint = &model.joints[&j.id()];
    let c = centre(j)?;
    // The parent's line ends at this joint; the TM's parent line is the index metacarpal.
    let parent_line = match j {
        JointId::ThumbTm => centre(JointId::Mcp(Finger::Index))? - centre(proximal)?,
        _ => c - centre(proximal)?,
    };
    let child_line = centre(distal)? - c;
    let (Some(t), Some(w)) = (unit(&parent_line), unit(&child_line)) else {
        return Err("two of its bones' joint centres coincide".into());
    };
    let flexion = unit(&Vector3::from(joint.axes.flexion)).ok_or("its flexion axis is zero")?;
    let abduction = joint.axes.abduction.map(Vector3::from);
    let aligned = match abduction {
        None => hinge_in_line(&flexion, &w, &t).map(|(th, m)| (th, None, m)),
        Some(a) => {
            let a = unit(&a).ok_or("its abduction axis is zero")?;
            let order = TwoAxisOrder::of(joint);
            let (u, v) = match order.parent_axis {
                Dof::Abduction => (a, flexion),
                Dof::Flexion => (flexion, a),
            };
            bones_in_line(&u, &v, &w, &t).map(|(al, be, m)| match order.parent_axis {
                Dof::Abduction => (be, Some(al), m),
                Dof::Flexion => (al, Some(be), m),
            })
        }
    };
    let (flex, abd, mis) =
        aligned.ok_or("its long axes lie along its axis, so no rotation about it lines them up")?;
    Ok(JointZeroJson {
        flexion_deg: flex.to_degrees(),
        abduction_deg: abd.map(f64::to_degrees),
        from: "bones in line".into(),
        misalignment_deg: Some(mis.to_degrees()),
        note: None,
    })
}

fn unit(v: &Vector3<f64>) -> Option<Unit<Vector3<f64>>> {
    Unit::try_new(*v, 1e-9)
}

/// The zero at the reference pose itself: every offset 0.
pub fn reference(model: &ModelJson) -> ZeroJson {
    let joints = model
        .joints
        .iter()
        .map(|(id, j)| {
            (
                id.clone(),
                JointZeroJson {
                    flexion_deg: 0.0,
                    abduction_deg: j.axes.abduction.map(|_| 0.0),
                    from: "reference frame".into(),
                    misalignment_deg: None,
                    note: None,
                },
            )
        })
        .collect();
    ZeroJson {
        rule: ZeroRule::Frame(model.reference_frame).name(),
        joints,
    }
}

/// The signed angle about `k` from `a` to `b`, both projected on the plane
/// normal to `k`; `None` when either lies along `k`.
fn angle_about(k: &Unit<Vector3<f64>>, a: &Vector3<f64>, b: &Vector3<f64>) -> Option<f64> {
    let pa = a - k.into_inner() * k.dot(a);
    let pb = b - k.into_inner() * k.dot(b);
    if pa.norm() < 1e-6 || pb.norm() < 1e-6 {
        return None;
    }
    Some(k.dot(&pa.cross(&pb)).atan2(pa.dot(&pb)))
}

/// A hinge about `f`: the angle θ that turns the child's line `w` nearest
/// the parent's `t`, and the angle left between them (radians).
pub fn hinge_in_line(
    f: &Unit<Vector3<f64>>,
    w: &Unit<Vector3<f64>>,
    t: &Unit<Vector3<f64>>,
) -> Option<(f64, f64)> {
    let th = angle_about(f, w, t)?;
    let moved = nalgebra::Rotation3::from_axis_angle(f, th) * w.into_inner();
    Some((th, moved.angle(t)))
}

/// Residuals (radians) closer than this count as equal when choosing
/// between the two solutions of [`bones_in_line`]: 0.01°.
const RESIDUAL_TIE: f64 = 1.7e-4;

/// A 2-DoF joint split `Q = R_u(α) · R_v(β)`: the (α, β) with `Q w = t`
/// nearest the reference pose (the smaller largest angle of the two
/// solutions), and the angle left between `Q w` and `t` (radians; 0 unless
/// no rotation of the joint's can line them up, when `Q w` comes closest).
///
/// `Q w = t` means `R_v(β) w = R_u(−α) t =: x`: `x` lies on the cone about
/// `v` through `w` (`v·x = v·w`) and on the cone about `u` through `t`
/// (`u·x = u·t`), so `x = a u + b v ± s (u × v)/|u × v|`, with `a`, `b`
/// from the two dot products and `s` from `|x| = 1`.
pub fn bones_in_line(
    u: &Unit<Vector3<f64>>,
    v: &Unit<Vector3<f64>>,
    w: &Unit<Vector3<f64>>,
    t: &Unit<Vector3<f64>>,
) -> Option<(f64, f64, f64)> {
    let c = u.dot(v);
    let n = u.cross(v);
    let sin2 = n.norm_squared();
    if sin2 < 1e-6 {
        return None;
    }
    let n = n / sin2.sqrt();
    let (d1, d2) = (u.dot(t), v.dot(w));
    let a = (d1 - c * d2) / sin2;
    let b = (d2 - c * d1) / sin2;
    let p = u.into_inner() * a + v.into_inner() * b;
    let s = (1.0 - p.norm_squared()).max(0.0).sqrt();
    let mut best: Option<(f64, f64, f64)> = None;
    for x in [p + n * s, p - n * s] {
        let (Some(beta), Some(alpha)) = (angle_about(v, w, &x), angle_about(u, &x, t)) else {
            continue;
        };
        let q = nalgebra::Rotation3::from_axis_angle(u, alpha)
            * nalgebra::Rotation3::from_axis_angle(v, beta);
        let left = (q * w.into_inner()).angle(t);
        // The solution nearer the reference pose, unless it leaves the
        // lines clearly further apart (by more than RESIDUAL_TIE): the two
        // solutions' residuals differ by rounding alone where the cones
        // meet, and a rounding-sized preference once picked the far
        // solution, a finger turned half a turn about itself.
        let worse = |o: &(f64, f64, f64)| {
            (left - o.2) > RESIDUAL_TIE
                || ((left - o.2).abs() <= RESIDUAL_TIE
                    && alpha.abs().max(beta.abs()) >= o.0.abs().max(o.1.abs()))
        };
        if best.as_ref().is_none_or(|o| !worse(o)) {
            best = Some((alpha, beta, left));
        }
    }
    best
}

/// The zero at the angles `angles` measured at `frame` of the calibration
/// trial (measured from the reference pose, with no zero), each smoothed by
/// a local quadratic over the frames around it ([`FRAME_HALF_WINDOW_S`]).
/// At the model's reference frame use [`reference()`]: the reference pose is
/// already estimated from the joints' motion (DESIGN.md, "How is each
/// joint's zero found?"), better than any one frame's angles.
///
/// # Errors
/// [`ErrorKind::Request`] when `frame` is past the trial's end, or a
/// joint's angle is missing there (its markers unseen), naming the joints.
pub fn at_frame(angles: &Angles, frame: usize) -> Result<ZeroJson, Error> {
    if frame >= angles.n_frames {
        return Err(Error::new(
            ErrorKind::Request,
            format!(
                "--zero frame:{frame}: {} has {} frames (0 to {})",
                angles.source,
                angles.n_frames,
                angles.n_frames.saturating_sub(1)
            ),
        ));
    }
    let half = ((FRAME_HALF_WINDOW_S * angles.rate_hz).round() as usize).max(2);
    let mut joints = BTreeMap::new();
    let mut missing = Vec::new();
    for s in &angles.joints {
        let flex = local_value(&s.flexion_deg, frame, half);
        let abd = s
            .abduction_deg
            .as_ref()
            .map(|a| local_value(a, frame, half));
        match (flex, abd) {
            (Some(f), None) | (Some(f), Some(Some(_))) => {
                joints.insert(
                    s.joint.id(),
                    JointZeroJson {
                        flexion_deg: f,
                        abduction_deg: abd.flatten(),
                        from: format!("frame {frame}"),
                        misalignment_deg: None,
                        note: None,
                    },
                );
            }
            _ => missing.push(s.joint.id()),
        }
    }
    if !missing.is_empty() {
        return Err(Error::new(
            ErrorKind::Request,
            format!(
                "--zero frame:{frame}: {} cannot be measured at frame {frame} of {} \
                 (markers unseen there); choose a frame where they are seen",
                missing.join(", "),
                angles.source
            ),
        ));
    }
    Ok(ZeroJson {
        rule: ZeroRule::Frame(frame).name(),
        joints,
    })
}

/// The time either side of `frame:N` whose angles smooth its zero, s
/// (at least two frames).
pub const FRAME_HALF_WINDOW_S: f64 = 0.05;

/// The value of `series` at `at` (which must be present) from a quadratic
/// fitted to it over `half` frames either side: one frame's marker noise is
/// not put into every later angle. Angles are unwrapped about the value at
/// `at`.
fn local_value(series: &[Option<f64>], at: usize, half: usize) -> Option<f64> {
    let centre = series[at]?;
    let lo = at.saturating_sub(half);
    let hi = (at + half).min(series.len() - 1);
    let mut ata = nalgebra::Matrix3::<f64>::zeros();
    let mut atb = Vector3::<f64>::zeros();
    let mut n = 0;
    for (k, v) in series.iter().enumerate().take(hi + 1).skip(lo) {
        let Some(v) = v else { continue };
        let x = k as f64 - at as f64;
        let row = Vector3::new(1.0, x, x * x);
        ata += row * row.transpose();
        atb += row * wrap_deg(v - centre);
        n += 1;
    }
    if n < 5 {
        return Some(centre);
    }
    let fit = ata.cholesky().map(|c| c.solve(&atb))?;
    Some(wrap_deg(centre + fit[0]))
}

/// The zero at a static trial: each joint's median angles over `angles`
/// (the static trial measured from the reference pose), and warnings for
/// joints that move more than [`STATIC_MOTION_DEG`] in it.
///
/// # Errors
/// [`ErrorKind::Request`] naming the joints never measured in the trial.
pub fn at_static(angles: &Angles, name: &str) -> Result<(ZeroJson, Vec<String>), Error> {
    let mut joints = BTreeMap::new();
    let mut missing = Vec::new();
    let mut moved = Vec::new();
    for s in &angles.joints {
        let f = robust(&s.flexion_deg);
        let a = s.abduction_deg.as_ref().map(|a| robust(a));
        let (Some((flex, fr)), abd) = (f, a) else {
            missing.push(s.joint.id());
            continue;
        };
        if matches!(abd, Some(None)) {
            missing.push(s.joint.id());
            continue;
        }
        let abd = abd.flatten();
        let spread = fr.max(abd.map_or(0.0, |x| x.1));
        if spread > STATIC_MOTION_DEG {
            moved.push(format!("{} {spread:.1}°", s.joint));
        }
        joints.insert(
            s.joint.id(),
            JointZeroJson {
                flexion_deg: flex,
                abduction_deg: abd.map(|x| x.0),
                from: "static trial".into(),
                misalignment_deg: None,
                note: None,
            },
        );
    }
    if !missing.is_empty() {
        return Err(Error::new(
            ErrorKind::Request,
            format!(
                "--zero static:{name}: {} cannot be measured in the static trial \
                 (their markers are never seen there)",
                missing.join(", ")
            ),
        ));
    }
    let mut warnings = Vec::new();
    if !moved.is_empty() {
        warnings.push(format!(
            "--zero static:{name}: the static trial is not still at {} (5th to 95th \
             percentile of the angle); their zero is the median pose",
            moved.join(", ")
        ));
    }
    Ok((
        ZeroJson {
            rule: format!("static:{name}"),
            joints,
        },
        warnings,
    ))
}

/// The median of the values present and their 5th–95th percentile spread.
fn robust(series: &[Option<f64>]) -> Option<(f64, f64)> {
    let mut v: Vec<f64> = series.iter().flatten().copied().collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    Some((at(0.5), at(0.95) - at(0.05)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    fn u3(x: f64, y: f64, z: f64) -> Unit<Vector3<f64>> {
        Unit::new_normalize(Vector3::new(x, y, z))
    }

    #[test]
    fn two_axis_zero_recovers_the_rotation_that_bent_the_bone() {
        // Bones in line along x; the child turned by known angles about a
        // parent axis u and a child axis v (not orthogonal): the zero found
        // from the bent pose is those angles, and it lines the bones up.
        let u = u3(0.0, 0.2, 1.0);
        let v = u3(0.1, 1.0, 0.0);
        let t = u3(1.0, 0.0, 0.05);
        for (al, be) in [(0.3, -0.7), (-0.5, 1.1), (0.0, 0.4), (0.8, 0.0)] {
            // Q0 = R_u(al) R_v(be) brings the child from w onto t: w = Q0⁻¹ t.
            let q0 = Rotation3::from_axis_angle(&u, al) * Rotation3::from_axis_angle(&v, be);
            let w = Unit::new_normalize(q0.inverse() * t.into_inner());
            let (a, b, left) = bones_in_line(&u, &v, &w, &t).unwrap();
            assert!(left < 1e-9, "left {left}");
            assert!(
                (a - al).abs() < 1e-9 && (b - be).abs() < 1e-9,
                "{a} {b} vs {al} {be}"
            );
        }
    }

    #[test]
    fn of_two_solutions_the_one_nearer_the_reference_pose_is_chosen() {
        // Bones almost in line, the cones all but tangent: the near solution
        // is a degree or less, never the half turn that also lines them up.
        let u = u3(0.0, 0.0, 1.0);
        let v = u3(0.0, 1.0, 0.0);
        let t = u3(1.0, 0.0, 0.0);
        for (al, be) in [(0.01, 0.003), (-0.013, 0.002), (0.0, 1e-7), (2e-8, -3e-8)] {
            let q0 = Rotation3::from_axis_angle(&u, al) * Rotation3::from_axis_angle(&v, be);
            let w = Unit::new_normalize(q0.inverse() * t.into_inner());
            let (a, b, _) = bones_in_line(&u, &v, &w, &t).unwrap();
            assert!(a.abs() < 0.05 && b.abs() < 0.05, "{a} {b} for {al} {be}");
        }
    }

    #[test]
    fn hinge_zero_is_the_bend_and_reports_what_it_cannot_reach() {
        let f = u3(0.0, 1.0, 0.0);
        let t = u3(1.0, 0.0, 0.0);
        let w = Unit::new_normalize(Rotation3::from_axis_angle(&f, -0.6) * t.into_inner());
        let (th, left) = hinge_in_line(&f, &w, &t).unwrap();
        assert!((th - 0.6).abs() < 1e-12 && left < 1e-12);
        // A child line 10° out of the hinge's plane: that much is left.
        let w_out = u3(1.0, 10f64.to_radians().tan(), 0.0);
        let (_, left) = hinge_in_line(&f, &w_out, &t).unwrap();
        assert!(
            (left.to_degrees() - 10.0).abs() < 1e-9,
            "{}",
            left.to_degrees()
        );
    }

    #[test]
    fn offsets_wrap_into_the_half_open_turn() {
        assert_eq!(wrap_deg(190.0), -170.0);
        assert_eq!(wrap_deg(-180.0), 180.0);
        assert_eq!(wrap_deg(180.0), 180.0);
        assert!((wrap_deg(-30.5) + 30.5).abs() < 1e-12);
    }
}
