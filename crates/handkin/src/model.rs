//! The hand skeleton of Cerveri et al. (2005): segments, joints, and the
//! model file that calibration writes and the virtual hand's truth shares.
//!
//! The chain is forearm → wrist (2 DoF) → dorsum (carpus and metacarpals II–V
//! as one segment); each finger: MCP (2 DoF) → proximal phalanx → PIP (1) →
//! middle phalanx → DIP (1) → distal phalanx; the thumb: TM (2 DoF) →
//! metacarpal → MCP (1) → proximal phalanx → IP (1) → distal phalanx.

use std::collections::BTreeMap;
use std::fmt;

use serde::{Deserialize, Serialize};

/// One of the four fingers (the thumb is apart: its chain differs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Finger {
    /// Digit II.
    Index,
    /// Digit III.
    Middle,
    /// Digit IV.
    Ring,
    /// Digit V.
    Little,
}

impl Finger {
    /// Every finger, radial to ulnar.
    pub const ALL: [Finger; 4] = [Self::Index, Self::Middle, Self::Ring, Self::Little];

    /// The lowercase name used in ids.
    pub fn name(self) -> &'static str {
        match self {
            Self::Index => "index",
            Self::Middle => "middle",
            Self::Ring => "ring",
            Self::Little => "little",
        }
    }

    /// The digit number, 2 to 5, used in the default marker labels (`D2_PP1`).
    pub fn digit(self) -> u8 {
        match self {
            Self::Index => 2,
            Self::Middle => 3,
            Self::Ring => 4,
            Self::Little => 5,
        }
    }
}

/// A rigid segment of the model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum SegmentId {
    /// The distal forearm: the root of the chain.
    Forearm,
    /// The carpus and metacarpals II–V.
    Dorsum,
    /// The thumb's metacarpal.
    ThumbMc,
    /// The thumb's proximal phalanx.
    ThumbPp,
    /// The thumb's distal phalanx.
    ThumbDp,
    /// A finger's proximal phalanx.
    Pp(Finger),
    /// A finger's middle phalanx.
    Mp(Finger),
    /// A finger's distal phalanx.
    Dp(Finger),
}

impl SegmentId {
    /// Every segment, proximal to distal, thumb first.
    pub fn all() -> Vec<SegmentId> {
        let mut v = vec![
            Self::Forearm,
            Self::Dorsum,
            Self::ThumbMc,
            Self::ThumbPp,
            Self::ThumbDp,
        ];
        for f in Finger::ALL {
            v.extend([Self::Pp(f), Self::Mp(f), Self::Dp(f)]);
        }
        v
    }

    /// The id used in files: `forearm`, `dorsum`, `thumb_mc`, `index_pp`, ...
    pub fn id(self) -> String {
        match self {
            Self::Forearm => "forearm".into(),
            Self::Dorsum => "dorsum".into(),
            Self::ThumbMc => "thumb_mc".into(),
            Self::ThumbPp => "thumb_pp".into(),
            Self::ThumbDp => "thumb_dp".into(),
            Self::Pp(f) => format!("{}_pp", f.name()),
            Self::Mp(f) => format!("{}_mp", f.name()),
            Self::Dp(f) => format!("{}_dp", f.name()),
        }
    }

    /// The segment with this id.
    pub fn from_id(id: &str) -> Option<SegmentId> {
        Self::all().into_iter().find(|s| s.id() == id)
    }
}

impl fmt::Display for SegmentId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.id())
    }
}

/// One of the 16 joints.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum JointId {
    /// Radiocarpal and midcarpal joints together: flexion and abduction (radial/ulnar deviation).
    Wrist,
    /// The thumb's trapeziometacarpal joint: flexion and abduction.
    ThumbTm,
    /// The thumb's metacarpophalangeal joint: flexion.
    ThumbMcp,
    /// The thumb's interphalangeal joint: flexion.
    ThumbIp,
    /// A finger's metacarpophalangeal joint: flexion and abduction.
    Mcp(Finger),
    /// A finger's proximal interphalangeal joint: flexion.
    Pip(Finger),
    /// A finger's distal interphalangeal joint: flexion.
    Dip(Finger),
}

impl JointId {
    /// The 16 joints in the order of the list.
    pub fn all() -> Vec<JointId> {
        let mut v = vec![Self::Wrist, Self::ThumbTm, Self::ThumbMcp, Self::ThumbIp];
        for f in Finger::ALL {
            v.extend([Self::Mcp(f), Self::Pip(f), Self::Dip(f)]);
        }
        v
    }

    /// The id used in files: `wrist`, `thumb_tm`, `index_mcp`, ...
    pub fn id(self) -> String {
        match self {
            Self::Wrist => "wrist".into(),
            Self::ThumbTm => "thumb_tm".into(),
            Self::ThumbMcp => "thumb_mcp".into(),
            Self::ThumbIp => "thumb_ip".into(),
            Self::Mcp(f) => format!("{}_mcp", f.name()),
            Self::Pip(f) => format!("{}_pip", f.name()),
            Self::Dip(f) => format!("{}_dip", f.name()),
        }
    }

    /// The joint with this id.
    pub fn from_id(id: &str) -> Option<JointId> {
        Self::all().into_iter().find(|j| j.id() == id)
    }

    /// The joint whose distal segment is `seg`; `None` for the forearm,
    /// the root of the chain.
    pub fn with_child(seg: SegmentId) -> Option<JointId> {
        Self::all().into_iter().find(|j| j.child() == seg)
    }

    /// Degrees of freedom: 2 (flexion and abduction) or 1 (flexion).
    pub fn dof(self) -> usize {
        match self {
            Self::Wrist | Self::ThumbTm | Self::Mcp(_) => 2,
            _ => 1,
        }
    }

    /// The proximal segment.
    pub fn parent(self) -> SegmentId {
        match self {
            Self::Wrist => SegmentId::Forearm,
            Self::ThumbTm | Self::Mcp(_) => SegmentId::Dorsum,
            Self::ThumbMcp => SegmentId::ThumbMc,
            Self::ThumbIp => SegmentId::ThumbPp,
            Self::Pip(f) => SegmentId::Pp(f),
            Self::Dip(f) => SegmentId::Mp(f),
        }
    }

    /// The distal segment.
    pub fn child(self) -> SegmentId {
        match self {
            Self::Wrist => SegmentId::Dorsum,
            Self::ThumbTm => SegmentId::ThumbMc,
            Self::ThumbMcp => SegmentId::ThumbPp,
            Self::ThumbIp => SegmentId::ThumbDp,
            Self::Mcp(f) => SegmentId::Pp(f),
            Self::Pip(f) => SegmentId::Mp(f),
            Self::Dip(f) => SegmentId::Dp(f),
        }
    }
}

impl fmt::Display for JointId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.id())
    }
}

/// The three figures of a joint that the experiments and the coverage
/// report give: its centre and its one or two axes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Quantity {
    /// The centre (mm; a region is an ellipsoid).
    Center,
    /// The flexion axis (degrees; a region is a cone).
    Flexion,
    /// The abduction axis of a 2-DoF joint (degrees; a cone).
    Abduction,
}

impl Quantity {
    /// All three, in table order.
    pub const ALL: [Quantity; 3] = [Self::Center, Self::Flexion, Self::Abduction];

    /// The name in tables and JSON: `centre`, `flexion axis` or `abduction axis`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Center => "centre",
            Self::Flexion => "flexion axis",
            Self::Abduction => "abduction axis",
        }
    }

    /// The CSV column name, with its unit: `center_mm`, `flexion_deg` or
    /// `abduction_deg`.
    pub fn csv_name(self) -> &'static str {
        match self {
            Self::Center => "center_mm",
            Self::Flexion => "flexion_deg",
            Self::Abduction => "abduction_deg",
        }
    }

    /// The unit of its errors and widths.
    pub fn unit(self) -> &'static str {
        match self {
            Self::Center => "mm",
            _ => "deg",
        }
    }
}

/// Which hand.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Side {
    /// The right hand.
    #[default]
    Right,
    /// The left hand, a mirror image of the right.
    Left,
}

/// A joint's axes in one frame, unit vectors. `abduction` only for 2-DoF joints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AxesJson {
    /// The flexion axis: positive rotation about it flexes the joint.
    pub flexion: [f64; 3],
    /// The abduction axis (2-DoF joints).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub abduction: Option<[f64; 3]>,
}

/// A functional frame: origin at the joint centre; x, y, z unit axes, all in the lab at the reference frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameJson {
    /// Origin, mm.
    pub origin: [f64; 3],
    /// First axis: the flexion axis.
    pub x: [f64; 3],
    /// Second axis: the abduction axis for 2-DoF joints, else the segment's long axis made orthogonal.
    pub y: [f64; 3],
    /// Third axis, x × y.
    pub z: [f64; 3],
}

/// One joint of the model file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JointJson {
    /// The centre in the lab at the reference frame, mm.
    pub center: [f64; 3],
    /// The axes in the lab at the reference frame.
    pub axes: AxesJson,
    /// The proximal segment's id.
    pub parent: String,
    /// The distal segment's id.
    pub child: String,
    /// The centre in the parent's technical frame, mm.
    pub center_in_parent: [f64; 3],
    /// The axes in the parent's technical frame.
    pub axes_in_parent: AxesJson,
    /// The functional frame in the lab at the reference frame.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub functional_frame: Option<FrameJson>,
    /// How well the data supported this joint (calibration only).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub quality: Option<serde_json::Value>,
    /// 95% confidence regions of the centre and axes, from the block
    /// bootstrap (calibration with `--bootstrap N`, N > 0, only).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub confidence: Option<crate::uncertainty::JointConfidence>,
    /// The range-of-motion gate: the error expected for the range and noise
    /// this joint's fit saw (calibration only).
    #[serde(skip_serializing_if = "Vec::is_empty", default)]
    pub rom_check: Vec<crate::gate::RomCheck>,
    /// What places the joint (whole-chain calibration only): `"data"`, its
    /// markers' motion, or `"prior"`, the hand's proportions, where the
    /// motion says less about it than they do.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub determined: Option<String>,
}

/// One segment of the model file: its markers in its own technical frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SegmentJson {
    /// Marker label → position in the segment's technical frame, mm.
    pub markers: BTreeMap<String, [f64; 3]>,
    /// The technical frame in the lab at the reference frame: origin then x, y, z axes.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub lab_from_segment: Option<FrameJson>,
}

/// The model file: what `handkin calibrate` writes and `handkin simulate` gives as truth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelJson {
    /// The handkin version that wrote it.
    pub handkin_version: String,
    /// Which hand.
    pub side: Side,
    /// The estimator (`truth` for a simulation's truth).
    pub method: String,
    /// The protocol's name.
    pub protocol: String,
    /// The 0-based frame of the trial at which lab coordinates are given.
    pub reference_frame: usize,
    /// Segment id → its markers.
    pub segments: BTreeMap<String, SegmentJson>,
    /// Joint id → its centre and axes.
    pub joints: BTreeMap<String, JointJson>,
    /// How the confidence regions were obtained (calibration with a bootstrap only).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub bootstrap: Option<crate::uncertainty::BootstrapInfo>,
    /// Warnings of the calibration, each once.
    #[serde(default)]
    pub warnings: Vec<String>,
    /// The whole kinematic chain (`method: chain` only), from which `angles`
    /// measures by inverse kinematics.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub chain: Option<ChainJson>,
    /// The angles' zero ([`crate::zero`]): per joint, the angles measured
    /// from the reference pose that read 0. A model without one (a
    /// simulation's truth, an older file) measures from the reference pose.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub zero: Option<crate::zero::ZeroJson>,
}

impl ModelJson {
    /// Where the model holds a number that is not finite (a centre, an axis,
    /// a frame or a marker), as `joints.<id>.<field>` or
    /// `segments.<id>.<field>`: JSON would write it as `null`, which no
    /// reader of the model accepts. Empty for a sound model.
    pub fn non_finite(&self) -> Vec<String> {
        let bad = |v: &[f64]| v.iter().any(|x| !x.is_finite());
        let frame = |f: &FrameJson| bad(&f.origin) || bad(&f.x) || bad(&f.y) || bad(&f.z);
        let axes = |a: &AxesJson| bad(&a.flexion) || a.abduction.is_some_and(|b| bad(&b));
        let mut out = Vec::new();
        for (id, j) in &self.joints {
            for (field, is_bad) in [
                ("center", bad(&j.center)),
                ("axes", axes(&j.axes)),
                ("center_in_parent", bad(&j.center_in_parent)),
                ("axes_in_parent", axes(&j.axes_in_parent)),
                (
                    "functional_frame",
                    j.functional_frame.as_ref().is_some_and(frame),
                ),
            ] {
                if is_bad {
                    out.push(format!("joints.{id}.{field}"));
                }
            }
        }
        for (id, seg) in &self.segments {
            if seg.markers.values().any(|m| bad(m)) {
                out.push(format!("segments.{id}.markers"));
            }
            if seg.lab_from_segment.as_ref().is_some_and(frame) {
                out.push(format!("segments.{id}.lab_from_segment"));
            }
        }
        out
    }
}

/// The whole-chain model: each segment's joint in its parent's coordinates.
///
/// A segment's coordinates are its parent's, moved to the joint's centre,
/// when the joint's angles are zero (`segments.<id>.markers` are in them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChainJson {
    /// The segments, root first, each after its parent.
    pub segments: Vec<ChainSegmentJson>,
    /// The RMS marker residual over every sample of the fit, mm.
    pub rms_mm: f64,
    /// Huber's threshold of the fit's robust loss, mm.
    pub huber_mm: f64,
    /// Samples whose residual ended beyond the threshold.
    pub outliers: usize,
    /// Accepted Levenberg–Marquardt iterations.
    pub iterations: usize,
    /// Why the fit stopped: `converged`, `no descent` or `iteration limit`.
    pub stop: String,
    /// Where the fit started: `hierarchical` or `functional`.
    pub start: String,
}

/// One segment of [`ChainJson`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChainSegmentJson {
    /// The segment's id.
    pub segment: String,
    /// The parent segment's id (`None` for the root).
    pub parent: Option<String>,
    /// The joint to the parent (`None` for the root).
    pub joint: Option<String>,
    /// `hinge`, `two-axis` or `ball`.
    pub kind: Option<String>,
    /// The joint's centre in the parent's coordinates, mm.
    pub center: [f64; 3],
    /// The joint's axes as a rotation of the parent's coordinates, a unit
    /// quaternion `[w, x, y, z]`: its x axis is the first axis (fixed in the
    /// parent), the second axis lies in its x–y plane at `beta_deg`.
    pub axes: [f64; 4],
    /// The angle between a two-axis joint's axes, degrees.
    pub beta_deg: f64,
    /// Whether that angle was fitted.
    pub free_beta: bool,
    /// The offset of the second axis along the common normal, mm.
    pub offset_mm: f64,
    /// Whether the axes may be offset.
    pub offset: bool,
    /// Which axis is fixed in the parent: `flexion` or `abduction`.
    pub first_axis: String,
    /// The segment's marker labels, in the chain's order.
    pub markers: Vec<String>,
    /// The joint's angles at the reference frame, degrees: a hinge's in the
    /// first place, a two-axis joint's about its first then its second axis.
    /// Angles are measured from them.
    pub reference_angles_deg: [f64; 2],
    /// A ball joint's rotation at the reference frame, a unit quaternion `[w, x, y, z]`.
    pub reference_rotation: [f64; 4],
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sixteen_joints_and_their_ids_round_trip() {
        let all = JointId::all();
        assert_eq!(all.len(), 16);
        for j in &all {
            assert_eq!(JointId::from_id(&j.id()), Some(*j));
            assert_eq!(all.iter().filter(|k| k.child() == j.child()).count(), 1);
        }
        let ids: Vec<String> = all.iter().map(|j| j.id()).collect();
        assert_eq!(ids[..4], ["wrist", "thumb_tm", "thumb_mcp", "thumb_ip"]);
        assert_eq!(all.iter().filter(|j| j.dof() == 2).count(), 6);
        assert_eq!(SegmentId::all().len(), 17);
        for s in SegmentId::all() {
            assert_eq!(SegmentId::from_id(&s.id()), Some(s));
        }
    }
}
