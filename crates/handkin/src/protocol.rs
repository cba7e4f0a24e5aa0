//! Marker protocols: which labels sit on which segment, and each joint's model.
//!
//! A protocol is data, a TOML file (see `protocols/cerveri2005-42.toml`, which
//! `handkin protocol --print-default` writes). Users remap the labels to
//! their lab's names and give a subject prefix such as `Subject:`; the maths
//! never sees a literal label.
//!
//! A protocol describes a lab's marker set, not one calibration method's
//! needs: a listed segment carries one marker or more; a digit (all of its
//! segments), the thumb or the forearm may be left out, and the joints that
//! hang on a missing segment are skipped ([`Protocol::skipped_joints`]); the
//! dorsum, on which every other joint hangs, is required. An optional
//! `[joints]` table declares a joint's model ([`JointModel`]); the defaults
//! are the paper's. The hierarchical calibration needs more than that (a
//! technical frame, three markers, on every segment but the distal phalanges;
//! every segment; the paper's models): [`Protocol::hierarchical_faults`] says
//! where a protocol falls short of it.
//!
//! Every fault of a protocol file is reported at once, one per line, each
//! naming its segment, label or joint.

use std::collections::BTreeMap;
use std::fmt;

use serde::Deserialize;

use crate::error::{Error, ErrorKind};
use crate::model::{Finger, JointId, SegmentId, Side};

/// The default protocol file, as shipped in `protocols/`.
pub const DEFAULT_TOML: &str = include_str!("../../../protocols/cerveri2005-42.toml");

/// A joint's kinematic model, as a protocol's `[joints]` table declares it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum JointModel {
    /// One axis fixed in both segments: flexion only (`"hinge"`).
    Hinge,
    /// Two axes, one fixed in the parent and one in the child, a universal
    /// joint (`"two-axis"`).
    TwoAxis {
        /// The angle β between the two axes is fitted (`beta = "free"`);
        /// otherwise it is held at 90° (`beta = "orthogonal"`, the default).
        free_beta: bool,
        /// The two axes may pass each other at a distance (`axes = "offset"`);
        /// otherwise they meet at the centre (`axes = "intersecting"`, the default).
        offset: bool,
    },
    /// A centre only, no axes (`"ball"`).
    Ball,
}

impl JointModel {
    /// The model names a protocol file accepts.
    pub const NAMES: [&'static str; 3] = ["hinge", "two-axis", "ball"];

    /// The paper's model of each joint, the default: two orthogonal,
    /// intersecting axes for the wrist, the thumb's TM and the finger MCPs;
    /// a hinge for the PIPs, DIPs and the thumb's MCP and IP.
    pub fn paper(joint: JointId) -> JointModel {
        match joint.dof() {
            2 => Self::TwoAxis {
                free_beta: false,
                offset: false,
            },
            _ => Self::Hinge,
        }
    }

    /// The name used in protocol files: `hinge`, `two-axis` or `ball`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Hinge => "hinge",
            Self::TwoAxis { .. } => "two-axis",
            Self::Ball => "ball",
        }
    }
}

impl fmt::Display for JointModel {
    /// `hinge`, `ball`, or `two-axis (orthogonal, intersecting)` and its variants.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::TwoAxis { free_beta, offset } => write!(
                f,
                "two-axis ({}, {})",
                if free_beta { "free beta" } else { "orthogonal" },
                if offset { "offset" } else { "intersecting" }
            ),
            other => f.write_str(other.name()),
        }
    }
}

/// Markers per segment, and the joints' declared models.
#[derive(Debug, Clone, PartialEq)]
pub struct Protocol {
    /// The protocol's name, recorded in the model.
    pub name: String,
    /// Which hand it is placed on.
    pub side: Side,
    /// A prefix put before every label (`Subject:`), or empty.
    pub prefix: String,
    /// The listed segments, each with one label or more.
    segments: BTreeMap<SegmentId, Vec<String>>,
    /// The models the `[joints]` table declares; the others are [`JointModel::paper`].
    joints: BTreeMap<JointId, JointModel>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ProtocolToml {
    name: String,
    #[serde(default)]
    side: Side,
    #[serde(default)]
    prefix: String,
    segments: toml::Table,
    #[serde(default)]
    joints: toml::Table,
}

/// The markers the *hierarchical* calibration needs on a segment: three for
/// the technical frame it tracks, one for a distal phalanx, whose markers it
/// fits in their parent's frame. A protocol itself accepts one marker or more
/// on any segment it lists; [`Protocol::hierarchical_faults`] compares the two.
pub fn min_markers(s: SegmentId) -> usize {
    match s {
        SegmentId::ThumbDp | SegmentId::Dp(_) => 1,
        _ => 3,
    }
}

/// The digits, each named for messages with its segments proximal to distal:
/// a digit is in a protocol whole or not at all.
fn digits() -> Vec<(String, [SegmentId; 3])> {
    let mut v = vec![(
        "the thumb".to_string(),
        [SegmentId::ThumbMc, SegmentId::ThumbPp, SegmentId::ThumbDp],
    )];
    for f in Finger::ALL {
        v.push((
            format!("the {} finger", f.name()),
            [SegmentId::Pp(f), SegmentId::Mp(f), SegmentId::Dp(f)],
        ));
    }
    v
}

/// The digit a segment belongs to, if any.
fn digit_of(seg: SegmentId) -> Option<(String, [SegmentId; 3])> {
    digits().into_iter().find(|(_, segs)| segs.contains(&seg))
}

fn ids(segs: &[SegmentId]) -> String {
    segs.iter().map(|s| s.id()).collect::<Vec<_>>().join(", ")
}

/// One `[joints]` value: a model name, or a table `{ model, beta, axes }`.
/// Every fault goes to `faults`; `None` when there was one.
fn parse_model(
    joint: JointId,
    value: &toml::Value,
    faults: &mut Vec<String>,
) -> Option<JointModel> {
    let names = JointModel::NAMES
        .iter()
        .map(|n| format!("{n:?}"))
        .collect::<Vec<_>>()
        .join(", ");
    let before = faults.len();
    let (model, beta, axes) = match value {
        toml::Value::String(s) => (Some(s.as_str()), None, None),
        toml::Value::Table(t) => {
            let mut get = |key: &str| match t.get(key) {
                None => None,
                Some(toml::Value::String(s)) => Some(s.as_str()),
                Some(other) => {
                    faults.push(format!(
                        "joint {joint}: {key} must be a string, not {}",
                        other.type_str()
                    ));
                    None
                }
            };
            let (model, beta, axes) = (get("model"), get("beta"), get("axes"));
            for key in t.keys() {
                if !["model", "beta", "axes"].contains(&key.as_str()) {
                    faults.push(format!(
                        "joint {joint}: unknown key {key:?} (expected model, beta, axes)"
                    ));
                }
            }
            if model.is_none() && !t.contains_key("model") {
                faults.push(format!("joint {joint}: no model (expected one of {names})"));
            }
            (model, beta, axes)
        }
        other => {
            faults.push(format!(
                "joint {joint}: expected a model name ({names}) or a table such as \
                 {{ model = \"two-axis\", beta = \"free\" }}, not {}",
                other.type_str()
            ));
            return None;
        }
    };
    let free_beta = match beta {
        None | Some("orthogonal") => false,
        Some("free") => true,
        Some(b) => {
            faults.push(format!(
                "joint {joint}: unknown beta {b:?} (expected \"orthogonal\" or \"free\")"
            ));
            false
        }
    };
    let offset = match axes {
        None | Some("intersecting") => false,
        Some("offset") => true,
        Some(a) => {
            faults.push(format!(
                "joint {joint}: unknown axes {a:?} (expected \"intersecting\" or \"offset\")"
            ));
            false
        }
    };
    let parsed = match model? {
        "hinge" => JointModel::Hinge,
        "ball" => JointModel::Ball,
        "two-axis" => JointModel::TwoAxis { free_beta, offset },
        m => {
            faults.push(format!(
                "joint {joint}: unknown model {m:?} (expected one of {names})"
            ));
            return None;
        }
    };
    if !matches!(parsed, JointModel::TwoAxis { .. }) {
        for (key, given) in [("beta", beta), ("axes", axes)] {
            if given.is_some() {
                faults.push(format!(
                    "joint {joint}: {key} applies only to model \"two-axis\", not {:?}",
                    parsed.name()
                ));
            }
        }
    }
    (faults.len() == before).then_some(parsed)
}

impl Protocol {
    /// The paper's 42 markers (Fig. 2), on a hand of the given side.
    pub fn paper42(side: Side) -> Self {
        let mut p = Self::from_toml(DEFAULT_TOML, "the built-in protocol")
            .unwrap_or_else(|e| unreachable!("the built-in protocol is valid: {e}"));
        p.side = side;
        p
    }

    /// Reads a protocol from TOML text; `source` names it in errors.
    ///
    /// # Errors
    /// [`ErrorKind::Request`] for a TOML syntax error, an unknown top-level
    /// key or table, or a missing or mistyped `name`, `side`, `prefix`,
    /// `[segments]` or `[joints]` (with its line: the first such fault only,
    /// as the file cannot be read past it), and otherwise
    /// for every one of these faults at once, one per line after a line that
    /// counts them (a single fault is one line, `source: fault`):
    /// - an unknown segment id, a segment that is not a list of labels, an
    ///   empty list, an empty label, a label used twice (on one segment or two);
    /// - no dorsum (every joint hangs on it), a digit listed in part (the
    ///   thumb's `thumb_mc`, `thumb_pp`, `thumb_dp`, or a finger's `_pp`, `_mp`,
    ///   `_dp`: all or none);
    /// - in `[joints]`: an unknown joint id, an unknown model, `beta` or
    ///   `axes` value or key (the message lists the accepted ones), `beta` or
    ///   `axes` on a model other than `two-axis`, or a model declared for a
    ///   joint whose parent or child segment is not in the protocol.
    pub fn from_toml(text: &str, source: &str) -> Result<Self, Error> {
        let raw: ProtocolToml = toml::from_str(text).map_err(|e| {
            Error::new(
                ErrorKind::Request,
                format!("{source}: {}", e.to_string().trim_end()),
            )
        })?;
        let mut faults = Vec::new();
        let mut segments = BTreeMap::new();
        let mut declared_empty: Vec<SegmentId> = Vec::new();
        for (id, value) in &raw.segments {
            let Some(seg) = SegmentId::from_id(id) else {
                faults.push(format!(
                    "unknown segment {id:?} (expected one of {})",
                    ids(&SegmentId::all())
                ));
                continue;
            };
            let Some(items) = value.as_array() else {
                faults.push(format!(
                    "segment {seg}: expected a list of marker labels, not {}",
                    value.type_str()
                ));
                continue;
            };
            // An empty list is a segment with no markers of its own, posed
            // through the chain from a marked segment beyond it (checked below).
            if items.is_empty() {
                declared_empty.push(seg);
            }
            let mut labels = Vec::new();
            for (k, item) in items.iter().enumerate() {
                match item.as_str().map(str::trim) {
                    Some("") => faults.push(format!("segment {seg}: label {} is empty", k + 1)),
                    Some(l) => labels.push(l.to_string()),
                    None => faults.push(format!(
                        "segment {seg}: label {} is a {}, not a string",
                        k + 1,
                        item.type_str()
                    )),
                }
            }
            segments.insert(seg, labels);
        }
        let mut seen: BTreeMap<&str, SegmentId> = BTreeMap::new();
        for (&seg, labels) in &segments {
            for l in labels {
                match seen.insert(l, seg) {
                    Some(other) if other == seg => {
                        faults.push(format!("marker {l:?} is listed twice on {seg}"));
                    }
                    Some(other) => {
                        faults.push(format!("marker {l:?} is on both {other} and {seg}"));
                    }
                    None => {}
                }
            }
        }
        // Present means listed, even with a faulty label: one fault per cause.
        let listed = |s: SegmentId| raw.segments.contains_key(&s.id());
        // A segment listed with no markers needs a marked segment beyond it
        // in its digit, whose pose the chain carries it by.
        for (digit, segs) in digits() {
            for (k, seg) in segs.iter().enumerate() {
                let empty = declared_empty.contains(seg);
                let marked_beyond = segs[k + 1..]
                    .iter()
                    .any(|b| listed(*b) && !declared_empty.contains(b));
                if empty && !marked_beyond {
                    faults.push(format!(
                        "segment {seg} has no markers and no segment of {digit} beyond it has any: list a \
                         marker on it or on a segment beyond it, or leave {digit} out"
                    ));
                }
            }
        }
        for seg in [SegmentId::Forearm, SegmentId::Dorsum] {
            if declared_empty.contains(&seg) {
                faults.push(format!(
                    "segment {seg} has no markers (list one or more, or leave the segment out)"
                ));
            }
        }
        if !listed(SegmentId::Dorsum) {
            faults.push(
                "segment dorsum is missing: it is required, every joint hangs on it".to_string(),
            );
        }
        for (digit, segs) in digits() {
            let (present, absent): (Vec<SegmentId>, Vec<SegmentId>) =
                segs.iter().partition(|s| listed(**s));
            if !present.is_empty() && !absent.is_empty() {
                faults.push(format!(
                    "{digit} is listed in part: {} {} but not {} (list all of {}, a segment without \
                     markers as [], or none)",
                    ids(&present),
                    if present.len() == 1 {
                        "is there"
                    } else {
                        "are there"
                    },
                    ids(&absent),
                    ids(&segs)
                ));
            }
        }
        let mut joints = BTreeMap::new();
        for (id, value) in &raw.joints {
            let Some(joint) = JointId::from_id(id) else {
                faults.push(format!(
                    "unknown joint {id:?} (expected one of {})",
                    JointId::all()
                        .iter()
                        .map(|j| j.id())
                        .collect::<Vec<_>>()
                        .join(", ")
                ));
                continue;
            };
            let model = parse_model(joint, value, &mut faults);
            // A missing dorsum is a fault of its own, not one per joint on it.
            let missing: Vec<SegmentId> = [joint.parent(), joint.child()]
                .into_iter()
                .filter(|s| !listed(*s) && *s != SegmentId::Dorsum)
                .collect();
            if !missing.is_empty() {
                faults.push(format!(
                    "joint {joint}: a model is declared but segment {} {} not in the protocol",
                    ids(&missing),
                    if missing.len() == 1 { "is" } else { "are" }
                ));
            } else if let Some(m) = model {
                joints.insert(joint, m);
            }
        }
        match faults.len() {
            0 => Ok(Self {
                name: raw.name,
                side: raw.side,
                prefix: raw.prefix,
                segments,
                joints,
            }),
            1 => Err(Error::new(
                ErrorKind::Request,
                format!("{source}: {}", faults[0]),
            )),
            n => Err(Error::new(
                ErrorKind::Request,
                format!(
                    "{source}: {n} faults in the protocol:\n  {}",
                    faults.join("\n  ")
                ),
            )),
        }
    }

    /// Reads a protocol file.
    ///
    /// # Errors
    /// As [`Protocol::from_toml`], and [`ErrorKind::Read`] if the file cannot be read.
    pub fn read(path: &std::path::Path) -> Result<Self, Error> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| Error::new(ErrorKind::Read, format!("{}: {e}", path.display())))?;
        Self::from_toml(&text, &path.display().to_string())
    }

    /// Whether the protocol lists this segment.
    pub fn has(&self, seg: SegmentId) -> bool {
        self.segments.contains_key(&seg)
    }

    /// The segments the protocol lists, in [`SegmentId::all`] order.
    pub fn segments(&self) -> Vec<SegmentId> {
        SegmentId::all()
            .into_iter()
            .filter(|s| self.has(*s))
            .collect()
    }

    /// The joints whose parent and child segments are both listed, in
    /// [`JointId::all`] order.
    pub fn joints(&self) -> Vec<JointId> {
        JointId::all()
            .into_iter()
            .filter(|j| self.has(j.parent()) && self.has(j.child()))
            .collect()
    }

    /// The joints left out because a segment of theirs is, each with the
    /// reason (`"no forearm segment in the protocol"` for the wrist), in
    /// [`JointId::all`] order. Printed as `{joint}: {reason}`.
    pub fn skipped_joints(&self) -> Vec<(JointId, String)> {
        JointId::all()
            .into_iter()
            .filter_map(|j| {
                let absent = [j.parent(), j.child()]
                    .into_iter()
                    .find(|s| !self.has(*s))?;
                let reason = match digit_of(absent) {
                    Some((digit, _)) => format!("{digit} is not in the protocol"),
                    None => format!("no {absent} segment in the protocol"),
                };
                Some((j, reason))
            })
            .collect()
    }

    /// The joint's model: the one the `[joints]` table declares, else
    /// [`JointModel::paper`]'s.
    pub fn joint_model(&self, joint: JointId) -> JointModel {
        self.declared_model(joint)
            .unwrap_or_else(|| JointModel::paper(joint))
    }

    /// The model the `[joints]` table declares for the joint, if it does.
    pub fn declared_model(&self, joint: JointId) -> Option<JointModel> {
        self.joints.get(&joint).copied()
    }

    /// Where the hierarchical calibration (the paper's, `calibrate`) cannot
    /// serve this protocol, one line each, naming the segment or joint: a
    /// segment or digit left out, a segment that needs a technical frame with
    /// fewer than [`min_markers`] markers, a joint declared with a model
    /// other than [`JointModel::paper`]'s. Empty for the default protocol.
    pub fn hierarchical_faults(&self) -> Vec<String> {
        let mut faults = Vec::new();
        if !self.has(SegmentId::Forearm) {
            faults
                .push("segment forearm is not in the protocol (the wrist would be skipped)".into());
        }
        for (digit, segs) in digits() {
            if !segs.iter().any(|s| self.has(*s)) {
                faults.push(format!(
                    "segments {} ({digit}) are not in the protocol",
                    ids(&segs)
                ));
            }
        }
        for seg in self.segments() {
            let (n, need) = (self.segments[&seg].len(), min_markers(seg));
            if n < need {
                faults.push(format!(
                    "segment {seg} has {n} marker{}; its technical frame needs {need}",
                    if n == 1 { "" } else { "s" }
                ));
            }
        }
        for j in self.joints() {
            let (model, paper) = (self.joint_model(j), JointModel::paper(j));
            if model != paper {
                faults.push(format!(
                    "joint {j} is declared {model}; the hierarchical calibration fits only {paper}"
                ));
            }
        }
        faults
    }

    /// Refuses a protocol the hierarchical calibration cannot serve
    /// ([`Protocol::hierarchical_faults`]); `source` names the trial.
    ///
    /// # Errors
    /// [`ErrorKind::Request`] naming every such segment and joint, one per
    /// line, and the whole-chain method (`--method chain`), which serves
    /// such marker sets.
    pub fn check_hierarchical(&self, source: &str) -> Result<(), Error> {
        let faults = self.hierarchical_faults();
        if faults.is_empty() {
            return Ok(());
        }
        Err(Error::new(
            ErrorKind::Request,
            format!(
                "{source}: the hierarchical calibration cannot serve protocol {:?}:\n  {}\n\
                 the whole-chain method (--method chain) serves such marker sets",
                self.name,
                faults.join("\n  ")
            ),
        ))
    }

    /// The labels of one segment, with the prefix, in protocol order; empty
    /// for a segment the protocol leaves out.
    pub fn labels(&self, seg: SegmentId) -> Vec<String> {
        self.segments
            .get(&seg)
            .map(|v| v.iter().map(|l| format!("{}{l}", self.prefix)).collect())
            .unwrap_or_default()
    }

    /// Every label of the protocol, with the prefix.
    pub fn all_labels(&self) -> Vec<String> {
        SegmentId::all()
            .into_iter()
            .flat_map(|s| self.labels(s))
            .collect()
    }

    /// The labels of a finger's three segments, for messages.
    pub fn finger_labels(&self, f: Finger) -> Vec<String> {
        [SegmentId::Pp(f), SegmentId::Mp(f), SegmentId::Dp(f)]
            .into_iter()
            .flat_map(|s| self.labels(s))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SPARSE_TOML: &str = include_str!("../../../protocols/sparse-2marker.toml");

    /// The default protocol without the lines of these segments.
    fn without(segs: &[&str]) -> String {
        DEFAULT_TOML
            .lines()
            .filter(|l| !segs.iter().any(|s| l.starts_with(&format!("{s} = "))))
            .collect::<Vec<_>>()
            .join("\n")
    }

    fn fault_lines(e: &Error) -> Vec<String> {
        e.to_string()
            .lines()
            .skip(1)
            .map(|l| l.trim().to_string())
            .collect()
    }

    #[test]
    fn the_default_protocol_has_the_papers_42_markers() {
        let p = Protocol::paper42(Side::Right);
        assert_eq!(p.all_labels().len(), 42);
        assert_eq!(p.labels(SegmentId::Forearm), ["RSP", "USP", "WRS"]);
        assert_eq!(p.labels(SegmentId::Dp(Finger::Little)), ["D5_DP"]);
        assert_eq!(p.labels(SegmentId::ThumbMc), ["D1_MC1", "D1_MC2", "D1_MC3"]);
        assert_eq!(p.segments(), SegmentId::all());
        assert_eq!(p.joints(), JointId::all());
        assert!(p.skipped_joints().is_empty());
        assert!(p.hierarchical_faults().is_empty());
        assert!(p.check_hierarchical("t.c3d").is_ok());
        for j in JointId::all() {
            assert_eq!(p.joint_model(j), JointModel::paper(j));
            assert_eq!(p.declared_model(j), None);
        }
    }

    #[test]
    fn bad_protocols_are_refused_with_the_segment_named() {
        let cut = DEFAULT_TOML.replace("little_dp = [\"D5_DP\"]", "");
        let e = Protocol::from_toml(&cut, "p.toml").unwrap_err();
        assert!(e.to_string().contains("little_dp"), "{e}");
        let twice = DEFAULT_TOML.replace("\"D5_DP\"", "\"D4_DP\"");
        assert!(
            Protocol::from_toml(&twice, "p.toml")
                .unwrap_err()
                .to_string()
                .contains("D4_DP")
        );
        let unknown = format!("{DEFAULT_TOML}\n[extra]\n");
        assert!(Protocol::from_toml(&unknown, "p.toml").is_err());
        let prefixed = DEFAULT_TOML.replace("prefix = \"\"", "prefix = \"Subject:\"");
        let p = Protocol::from_toml(&prefixed, "p.toml").unwrap();
        assert_eq!(p.labels(SegmentId::Forearm)[0], "Subject:RSP");
    }

    #[test]
    fn a_sparse_protocol_is_accepted_and_the_hierarchical_faults_name_each_segment() {
        let p = Protocol::from_toml(SPARSE_TOML, "sparse.toml").unwrap();
        assert_eq!(p.name, "sparse-2marker");
        assert_eq!(p.all_labels().len(), 32);
        assert_eq!(p.segments(), SegmentId::all());
        assert_eq!(p.joints(), JointId::all());
        assert!(p.skipped_joints().is_empty());
        assert_eq!(p.labels(SegmentId::Pp(Finger::Ring)), ["D4_PP1", "D4_PP2"]);
        // The paper's models, declared explicitly, are no fault.
        assert_eq!(
            p.declared_model(JointId::ThumbTm),
            Some(JointModel::paper(JointId::ThumbTm))
        );
        let faults = p.hierarchical_faults();
        let two: Vec<SegmentId> = SegmentId::all()
            .into_iter()
            .filter(|s| p.labels(*s).len() == 2)
            .collect();
        assert_eq!(two.len(), 10);
        assert_eq!(faults.len(), two.len(), "{faults:?}");
        for (f, seg) in faults.iter().zip(&two) {
            assert_eq!(
                *f,
                format!("segment {seg} has 2 markers; its technical frame needs 3")
            );
        }
        // One marker on any segment is a valid protocol too.
        let one = DEFAULT_TOML.replace(
            "thumb_mc = [\"D1_MC1\", \"D1_MC2\", \"D1_MC3\"]",
            "thumb_mc = [\"D1_MC1\"]",
        );
        let p = Protocol::from_toml(&one, "one.toml").unwrap();
        assert_eq!(
            p.hierarchical_faults(),
            ["segment thumb_mc has 1 marker; its technical frame needs 3"]
        );
    }

    #[test]
    fn a_digit_the_thumb_or_the_forearm_may_be_left_out_and_their_joints_are_named() {
        let text = without(&[
            "forearm", "thumb_mc", "thumb_pp", "thumb_dp", "index_pp", "index_mp", "index_dp",
        ]);
        let p = Protocol::from_toml(&text, "p.toml").unwrap();
        assert!(!p.has(SegmentId::Forearm) && !p.has(SegmentId::ThumbDp));
        assert!(p.has(SegmentId::Dorsum) && p.has(SegmentId::Dp(Finger::Middle)));
        assert!(p.labels(SegmentId::Forearm).is_empty());
        assert_eq!(p.all_labels().len(), 42 - 3 - 7 - 7);
        let mut segs = vec![SegmentId::Dorsum];
        for f in [Finger::Middle, Finger::Ring, Finger::Little] {
            segs.extend([SegmentId::Pp(f), SegmentId::Mp(f), SegmentId::Dp(f)]);
        }
        assert_eq!(p.segments(), segs);
        let joints = p.joints();
        assert_eq!(joints.len(), 9);
        assert!(joints.iter().all(|j| p.has(j.parent()) && p.has(j.child())));
        let skipped: Vec<String> = p
            .skipped_joints()
            .into_iter()
            .map(|(j, why)| format!("{j}: {why}"))
            .collect();
        assert_eq!(
            skipped,
            [
                "wrist: no forearm segment in the protocol",
                "thumb_tm: the thumb is not in the protocol",
                "thumb_mcp: the thumb is not in the protocol",
                "thumb_ip: the thumb is not in the protocol",
                "index_mcp: the index finger is not in the protocol",
                "index_pip: the index finger is not in the protocol",
                "index_dip: the index finger is not in the protocol",
            ]
        );
        assert_eq!(
            p.hierarchical_faults(),
            [
                "segment forearm is not in the protocol (the wrist would be skipped)",
                "segments thumb_mc, thumb_pp, thumb_dp (the thumb) are not in the protocol",
                "segments index_pp, index_mp, index_dp (the index finger) are not in the protocol",
            ]
        );
    }

    #[test]
    fn a_partial_digit_or_no_dorsum_is_refused_with_the_digit_named() {
        let e = Protocol::from_toml(&without(&["index_mp"]), "p.toml").unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Request);
        assert_eq!(
            e.to_string(),
            "p.toml: the index finger is listed in part: index_pp, index_dp are there but not \
             index_mp (list all of index_pp, index_mp, index_dp, a segment without markers as [], or none)"
        );
        let e = Protocol::from_toml(&without(&["thumb_pp", "thumb_dp"]), "p.toml").unwrap_err();
        assert!(
            e.to_string()
                .contains("the thumb is listed in part: thumb_mc is there"),
            "{e}"
        );
        let e = Protocol::from_toml(&without(&["dorsum"]), "p.toml").unwrap_err();
        assert!(
            e.to_string()
                .starts_with("p.toml: segment dorsum is missing"),
            "{e}"
        );
    }

    #[test]
    fn a_segment_without_markers_is_accepted_when_a_marked_one_lies_beyond_it() {
        // The glove of ../shared/data/hand_embodiment: no markers on the
        // middle phalanx, one on the proximal and one on the tip.
        let text = DEFAULT_TOML.replace(
            "index_mp = [\"D2_MP1\", \"D2_MP2\", \"D2_MP3\"]",
            "index_mp = []",
        );
        let p = Protocol::from_toml(&text, "glove.toml").unwrap();
        assert!(p.has(SegmentId::Mp(Finger::Index)));
        assert!(p.labels(SegmentId::Mp(Finger::Index)).is_empty());
        // The hierarchical calibration cannot frame it, and says so.
        assert!(
            p.hierarchical_faults()
                .iter()
                .any(|f| f.starts_with("segment index_mp has 0 markers")),
            "{:?}",
            p.hierarchical_faults()
        );
        // With nothing marked beyond it, it is refused, and the message
        // names the way out that the in-part message also gives.
        let text = DEFAULT_TOML.replace("index_dp = [\"D2_DP\"]", "index_dp = []");
        let e = Protocol::from_toml(&text, "glove.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(
                "segment index_dp has no markers and no segment of the index finger beyond it"
            ),
            "{e}"
        );
        let text = DEFAULT_TOML.replace("index_mp = [\"D2_MP1\", \"D2_MP2\", \"D2_MP3\"]", "");
        let e = Protocol::from_toml(&text, "glove.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("a segment without markers as []"), "{e}");
    }

    #[test]
    fn every_fault_is_reported_in_one_run() {
        let text = DEFAULT_TOML
            .replace("dorsum = [\"DOR1\", \"DOR2\", \"DOR3\", \"DOR4\"]", "")
            .replace("middle_mp = [\"D3_MP1\", \"D3_MP2\", \"D3_MP3\"]", "")
            .replace("\"D5_MP3\"", "\"D4_MP3\"")
            .replace("\"D2_PP3\"", "\"D2_PP1\"")
            .replace("ring_dp = [\"D4_DP\"]", "ring_dp = []")
            .replace("index_dp = [\"D2_DP\"]", "index_dp = [\" \"]")
            + "pinky_pp = [\"X\"]\n\n[joints]\nindex_mc = \"hinge\"\nindex_mcp = \"twoaxis\"\n\
               thumb_tm = { model = \"two-axis\", beta = \"fixed\", axes = \"skew\", foo = 1 }\n\
               index_dip = { model = \"hinge\", beta = \"free\" }\nmiddle_pip = \"hinge\"\n\
               wrist = 3\n";
        let e = Protocol::from_toml(&text, "lab.toml").unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Request);
        let msg = e.to_string();
        let lines = fault_lines(&e);
        assert_eq!(
            msg.lines().next(),
            Some(format!("lab.toml: {} faults in the protocol:", lines.len()).as_str())
        );
        let expect = [
            "segment index_dp: label 1 is empty",
            "unknown segment \"pinky_pp\" (expected one of forearm, dorsum,",
            "segment ring_dp has no markers and no segment of the ring finger beyond it has any",
            "marker \"D2_PP1\" is listed twice on index_pp",
            "marker \"D4_MP3\" is on both ring_mp and little_mp",
            "segment dorsum is missing",
            "the middle finger is listed in part: middle_pp, middle_dp are there but not middle_mp",
            "unknown joint \"index_mc\" (expected one of wrist, thumb_tm,",
            "joint index_mcp: unknown model \"twoaxis\" (expected one of \"hinge\", \"two-axis\", \"ball\")",
            "joint thumb_tm: unknown beta \"fixed\" (expected \"orthogonal\" or \"free\")",
            "joint thumb_tm: unknown axes \"skew\" (expected \"intersecting\" or \"offset\")",
            "joint thumb_tm: unknown key \"foo\" (expected model, beta, axes)",
            "joint index_dip: beta applies only to model \"two-axis\", not \"hinge\"",
            "joint middle_pip: a model is declared but segment middle_mp is not in the protocol",
            "joint wrist: expected a model name (\"hinge\", \"two-axis\", \"ball\") or a table",
        ];
        for want in expect {
            assert_eq!(
                lines.iter().filter(|l| l.starts_with(want)).count(),
                1,
                "{want:?} in\n{msg}"
            );
        }
        // Each fault on its own line, once: the missing dorsum is not blamed
        // again on each joint declared on it.
        assert_eq!(lines.len(), expect.len(), "{msg}");
    }

    #[test]
    fn joint_models_are_parsed_and_default_to_the_papers() {
        let text = format!(
            "{DEFAULT_TOML}\n[joints]\nindex_mcp = \"two-axis\"\n\
             thumb_tm = {{ model = \"two-axis\", beta = \"free\" }}\n\
             middle_mcp = {{ model = \"two-axis\", axes = \"offset\" }}\n\
             index_dip = \"hinge\"\nwrist = \"ball\"\nring_pip = \"two-axis\"\n"
        );
        let p = Protocol::from_toml(&text, "p.toml").unwrap();
        let orthogonal = JointModel::TwoAxis {
            free_beta: false,
            offset: false,
        };
        assert_eq!(p.joint_model(JointId::Mcp(Finger::Index)), orthogonal);
        assert_eq!(
            p.joint_model(JointId::ThumbTm),
            JointModel::TwoAxis {
                free_beta: true,
                offset: false
            }
        );
        assert_eq!(
            p.joint_model(JointId::Mcp(Finger::Middle)),
            JointModel::TwoAxis {
                free_beta: false,
                offset: true
            }
        );
        assert_eq!(
            p.joint_model(JointId::Dip(Finger::Index)),
            JointModel::Hinge
        );
        assert_eq!(p.joint_model(JointId::Wrist), JointModel::Ball);
        // Undeclared: the paper's.
        assert_eq!(p.declared_model(JointId::Mcp(Finger::Little)), None);
        assert_eq!(p.joint_model(JointId::Mcp(Finger::Little)), orthogonal);
        assert_eq!(
            p.joint_model(JointId::Pip(Finger::Little)),
            JointModel::Hinge
        );
        assert_eq!(p.joint_model(JointId::ThumbMcp), JointModel::Hinge);
        assert_eq!(p.joint_model(JointId::ThumbIp), JointModel::Hinge);
        assert_eq!(JointModel::paper(JointId::ThumbTm), orthogonal);
        assert_eq!(
            orthogonal.to_string(),
            "two-axis (orthogonal, intersecting)"
        );
        // Only the ones that differ from the paper are the hierarchical calibration's faults.
        assert_eq!(
            p.hierarchical_faults(),
            [
                "joint wrist is declared ball; the hierarchical calibration fits only two-axis (orthogonal, intersecting)",
                "joint thumb_tm is declared two-axis (free beta, intersecting); the hierarchical calibration fits only two-axis (orthogonal, intersecting)",
                "joint middle_mcp is declared two-axis (orthogonal, offset); the hierarchical calibration fits only two-axis (orthogonal, intersecting)",
                "joint ring_pip is declared two-axis (orthogonal, intersecting); the hierarchical calibration fits only hinge",
            ]
        );
        for (bad, want) in [
            (
                "index_pip = \"Hinge\"",
                "joint index_pip: unknown model \"Hinge\"",
            ),
            ("thumb_tm = { beta = \"free\" }", "joint thumb_tm: no model"),
            (
                "wrist = { model = 2 }",
                "joint wrist: model must be a string, not integer",
            ),
            (
                "wrist = { model = \"ball\", axes = \"offset\" }",
                "joint wrist: axes applies only",
            ),
        ] {
            let e = Protocol::from_toml(&format!("{DEFAULT_TOML}\n[joints]\n{bad}\n"), "p.toml")
                .unwrap_err();
            assert!(e.to_string().starts_with(&format!("p.toml: {want}")), "{e}");
        }
    }

    #[test]
    fn a_model_for_a_left_out_joint_is_refused() {
        let text = format!("{}\n[joints]\nwrist = \"ball\"\n", without(&["forearm"]));
        let e = Protocol::from_toml(&text, "p.toml").unwrap_err();
        assert_eq!(
            e.to_string(),
            "p.toml: joint wrist: a model is declared but segment forearm is not in the protocol"
        );
    }

    #[test]
    fn the_hierarchical_calibration_refuses_a_sparse_protocol_naming_every_segment() {
        use crate::calibrate::{CalibrationOptions, calibrate};
        use crate::virtual_hand::{SimOptions, VirtualHand, simulate};
        // A short trial with every default marker: the sparse protocol's
        // labels are all in it, so only the protocol's shape is refused.
        let sim = simulate(
            &VirtualHand::adult_male_right(),
            &SimOptions {
                duration_s: 1.0,
                ..SimOptions::default()
            },
            &Protocol::paper42(Side::Right),
        )
        .unwrap();
        let sparse = Protocol::from_toml(SPARSE_TOML, "sparse.toml").unwrap();
        let e = calibrate(&sim.markers, &sparse, &CalibrationOptions::default()).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Request);
        let msg = e.to_string();
        assert!(
            msg.starts_with(&format!(
                "{}: the hierarchical calibration cannot serve protocol \"sparse-2marker\":\n",
                sim.markers.source
            )),
            "{msg}"
        );
        assert!(msg.ends_with("the whole-chain method (--method chain) serves such marker sets"));
        for seg in sparse.segments() {
            let named = msg.contains(&format!("segment {seg} has 2 markers"));
            assert_eq!(named, sparse.labels(seg).len() == 2, "{seg} in\n{msg}");
        }
        let partial = Protocol::from_toml(&without(&["forearm"]), "p.toml").unwrap();
        let e = calibrate(&sim.markers, &partial, &CalibrationOptions::default()).unwrap_err();
        assert!(
            e.to_string()
                .contains("segment forearm is not in the protocol"),
            "{e}"
        );
    }
}
