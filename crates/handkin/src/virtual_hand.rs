//! The virtual hand: a whole-hand skeleton with known joints, skin markers
//! placed per the protocol, and an articulated motion, for testing the
//! hierarchical calibration against the truth (Cerveri et al. 2005,
//! Experimental Validation, "Kinematic Chain").
//!
//! This module never calls the calibration code: it only turns a known
//! skeleton into markers, so that a bug in one cannot hide in the other. The
//! one helper it shares is [`handkin_fit::principal_frame`], a generic piece
//! of geometry, used to define each segment's technical frame in the truth
//! exactly as the calibration defines it.
//!
//! # Hand frame and sign conventions
//! The skeleton is given for a **right** hand at rest, in a *hand frame*
//! whose origin is the wrist centre: **x** distal along the third metacarpal
//! (the middle finger's ray), **y** dorsal, **z** = x × y. By the right-hand
//! rule z points to the **ulnar** side of a right hand (palm down, fingers
//! away from you: x forward, y up, so z points right, towards the little
//! finger). Radial is −z.
//!
//! - **Flexion**: every flexion axis points roughly radially (−z) for a
//!   right hand, so that a positive rotation about it moves the distal
//!   segment palmar (−y): positive flexion flexes, negative extends.
//! - **Abduction** (2-DoF joints): the axis is `d × f`, with `d` the unit
//!   vector from the joint centre to the next centre distally (for the wrist:
//!   to the index MCP centre, as the paper builds the wrist frame) and `f` the
//!   flexion axis; it points dorsally (right hand; see below for the left).
//!   A positive rotation about it moves the distal segment towards the side
//!   the flexion axis points to: radially.
//!   So positive wrist abduction is radial deviation, positive MCP abduction
//!   moves every finger radially (abduction for the index, adduction for the
//!   ring and little fingers), and positive TM abduction is palmar abduction
//!   of the thumb (see below).
//! - A 2-DoF joint has two conventions, set by [`JointGeometry::parent_axis`]
//!   (the axis fixed in the parent segment):
//!   - [`Dof::Abduction`] (the default, every joint of
//!     [`VirtualHand::adult_male_right`]): the child turns by
//!     `R = R_abd(φ) · R_flex(θ)`; the abduction axis is fixed in the parent,
//!     the flexion axis is carried by the child;
//!   - [`Dof::Flexion`]: `R = R_flex(θ) · R_abd(φ)`; the flexion axis is fixed
//!     in the parent, the abduction axis is carried by the child.
//!
//!   The true angles (θ, φ) are defined by that product: the rotation of the
//!   child relative to its parent since frame 0, with both axes given as at
//!   rest. At rest (θ = φ = 0) both conventions give the axes the directions
//!   given here, so the truth at frame 0 is the same for both; they differ
//!   once both DoFs have moved. The axes are perpendicular, except the
//!   thumb's TM axes of [`VirtualHand::with_tm_axes_angle`].
//! - A **left** hand ([`VirtualHand::mirrored`]) is the mirror image of the
//!   right one: the right hand is simulated and every lab position is
//!   mirrored at the end, x → −x. Rotation axes are pseudo-vectors: a lab
//!   axis `a` becomes `−M a` (M the mirror), so that the angles are the same
//!   numbers with the same anatomical meaning for both sides (positive
//!   flexion flexes, positive wrist abduction is radial deviation). For a
//!   left hand the flexion axes therefore point ulnarly, and the abduction
//!   axes are `f × d` = −(d × f), pointing palmarly.
//!
//! # Skeleton (an adult male right hand)
//! Hand length (wrist crease to the tip of the middle finger) 190 mm and hand
//! breadth 87 mm, typical of adult men. Segment lengths are ratios of hand
//! length from Buchholz, Armstrong and Goldstein (1992), "Anthropometric data
//! for describing the kinematics of the human hand", *Ergonomics* 35(3):
//! 261–273. We could not consult their tables directly: the ratios below are
//! those attributed to Buchholz et al. in the source of an open kinematic
//! hand model (following van der Hulst et al. 2012) that we consulted, and
//! are not checked against the original paper. Joint-to-joint lengths, mm
//! (ratio × 190):
//!
//! | digit  | wrist→MCP | proximal | middle | distal |
//! |--------|-----------|----------|--------|--------|
//! | index  | 0.447 (84.9) | 0.245 (46.6) | 0.143 (27.2) | 0.097 (18.4) |
//! | middle | 0.446 (84.7) | 0.266 (50.5) | 0.170 (32.3) | 0.108 (20.5) |
//! | ring   | 0.421 (80.0) | 0.244 (46.4) | 0.165 (31.4) | 0.107 (20.3) |
//! | little | 0.414 (78.7) | 0.204 (38.8) | 0.117 (22.2) | 0.093 (17.7) |
//! | thumb  | TM→MCP 0.251 (47.7) | 0.196 (37.2) | — | 0.158 (30.0) |
//!
//! "wrist→MCP" is the distance from the wrist centre to the MCP centre (the
//! metacarpal, carried by the dorsum segment, plus the carpus). The MCP
//! centres spread across the palm: the index 0.251 × breadth (21.8 mm)
//! radial of the middle finger's ray (same source); the ring 0.21 × breadth
//! (18.3 mm) and the little finger 0.40 × breadth (34.8 mm) ulnar (our
//! estimates of the usual knuckle spacing); they lie 2, 0, 3 and 7 mm palmar
//! of the wrist centre (the transverse metacarpal arch), and their distance
//! along x follows from the wrist→MCP distance. The thumb's TM centre is
//! 0.073 × length (13.9 mm) distal of the wrist centre and 0.196 × breadth
//! (17.1 mm) radial (same source), and 8 mm palmar (ours).
//!
//! Fingers are straight at rest, splayed in the plane of the palm by −8°
//! (index, i.e. radially), 0°, +6° and +12° (little) from x. Within a finger
//! the MCP, PIP and DIP flexion axes are parallel and perpendicular to the
//! finger's long axis (each finger flexes in one plane, the assumption
//! behind the paper's Fig. 6), but they differ between fingers: each is the
//! radial direction of its splayed ray, rolled about the ray by −2°, +2°, +5°
//! and +8° (a positive roll makes the fingertip drift radially as it flexes,
//! so that flexed fingers converge). The thumb's metacarpal points 35°
//! radially and 15° palmar of x; it is pronated 75° about its long axis
//! relative to the fingers, so that its nail faces mostly radially and its
//! pulp the palm; its TM, MCP and IP flexion axes are
//! parallel (the paper gives the TM and MCP flexion axes the IP's
//! direction), and its flexion brings the tip across the palm towards the
//! little finger; its abduction axis is the nail direction at rest (palmar
//! abduction). The wrist's flexion axis is the radial direction tilted 4°
//! about x (its radial end dorsal) and then 6° about y (its radial end
//! proximal).
//!
//! # Markers
//! Rigid on their segments, per the protocol (labels from
//! [`Protocol::labels`], in protocol order; a protocol may list fewer markers
//! than the layout below, down to its minimum, but not more). Phalanx
//! markers are given in the segment's local frame (along the bone from the
//! proximal joint centre, as a fraction of its length; dorsal; and sideways
//! along −flexion axis, i.e. ulnar for a right-hand finger), mm:
//!
//! - finger proximal phalanx: (0.20, 9, −3s), (0.78, 7, 3s), (0.40, 1, 9s);
//! - finger middle phalanx: (0.18, 7.5, −3s), (0.82, 6, 3.5s), (0.40, 0, 7.5s);
//! - finger distal phalanx: (0.55, 6.5, 0), on the nail;
//!
//! with s = −1 (the lateral marker on the radial side) for the index and
//! middle fingers and +1 (ulnar side) for the ring and little fingers;
//! thumb metacarpal (0.20, 10, −3), (0.78, 8, 3.5), (0.40, 1.5, 10); thumb
//! proximal phalanx (0.20, 8.5, −3), (0.78, 7, 3), (0.40, 1, 8.5); thumb
//! distal phalanx (0.50, 7, 0), on the nail. Every phalanx marker is
//! 6.5–10.4 mm from the bone axis: two dorsal ones near either end of the
//! bone, slightly to either side, and a lateral one. They are never
//! collinear, and the first marker lies 8.8 mm or more from the centroid
//! along the first principal axis and the second 3.2 mm or more along the
//! second (for the adult male hand), so that the signs of the technical
//! frames' axes (set by those two markers) are robust to noise (a
//! [`VirtualHand::subject`] keeps 70% of these margins). In the hand frame, mm: forearm RSP
//! (−10, −3, −29) and USP (−16, 3, 27) on the styloids, WRS (−32, 20, 3) on
//! the dorsal wrist; dorsum DOR1 (22, 17, −15), DOR2 (70, 13, 17),
//! DOR3 (66, 14, −17), DOR4 (26, 16, 13), over the bases and heads of the
//! second and fifth metacarpals.
//!
//! # Motion ([`HandMotion::standard`])
//! Frame 0 is the rest pose (every angle 0). Each degree of freedom is a sum
//! of raised-cosine excursions, `peak · ½(1 − cos 2π(t − t₀)/(t₁ − t₀))` on
//! [t₀, t₁], which leave and return to 0 with zero velocity. Times are for
//! the nominal 15 s; another duration scales them. Degrees:
//!
//! | phase | s | what moves |
//! |-------|---|------------|
//! | 1 | 0.3–2.3 | wrist flexion alone: +50, then −40 (extension) |
//! | 2 | 2.3–3.8 | wrist abduction alone: +15 (radial), then −25 (ulnar) |
//! | 3 | 3.8–5.3 | MCP abduction alone, all fingers: +15, then −15 |
//! | 4 | 5.3–7.0 | MCP flexion alone: 85, 90, 85, 80 (index to little) |
//! | 5 | 7.0–8.8 | PIP 95, 100, 100, 95 (7.0–8.7) with DIP 70 (7.1–8.8), MCPs straight |
//! | 6 | 8.8–10.4 | a fist: MCP 75, PIP 85 (from 8.9), DIP 60 (from 9.0), with MCP abduction +8 then −8 (9.0–10.4) |
//! | 7 | 10.4–11.6 | TM flexion alone: +30, then −20 |
//! | 8 | 11.6–12.8 | TM abduction alone: +25, then −20 |
//! | 9 | 12.8–13.8 | TM flexion +25 (12.8–13.6) and abduction +20 (13.0–13.8) together |
//! | 10 | 13.8–15.0 | thumb MCP 40 (13.8–14.6) and IP 70 (14.0–15.0), overlapping |
//!
//! So every finger flexion (MCP, PIP, DIP) and the thumb's IP sweep 70° or
//! more. Throughout, the whole forearm also moves in the lab
//! ([`LabMotion::standard`]): its wrist centre by 30, 25 and 20 mm along lab
//! X, Y and Z (1, 1.5 and 2 sine cycles per trial) and its orientation by a
//! rotation vector of 15°, 20° and 25° about X, Y and Z (1, 0.5 and 1.5
//! cycles), so that no segment rotates about a fixed lab point and the
//! calibration must decouple the chain from proximal to distal. At rest the
//! wrist centre is at (300, 200, 900) mm in the lab (z up); the fingers point
//! along (cos 30°, sin 30°, 0) and the dorsum faces up, rolled 15° about the
//! fingers' direction.
//!
//! # Coupled motion ([`HandMotion::coupled`])
//! The phased motion moves one DoF at a time and rests most of the trial; a
//! person moves everything at once. In `HandMotion::coupled(seed)` (15
//! nominal seconds) every DoF of the 16 joints (22 in all) moves through the
//! whole trial: its own excursions form a seeded chain, each of 0.8–2.5 s,
//! the first starting in [0, 0.2] s and each next one starting before the
//! previous one ends (overlapping it by 20–45% of the shorter of the two, so
//! never three at once), until one ends at or after 15 s. A DoF is thus
//! rarely at rest and no DoF ever moves alone. Frame 0 is the rest pose
//! (every excursion starts at t ≥ 0). Peaks are drawn with a sign and a size
//! per excursion, degrees:
//!
//! | DoF | range | positive peaks | negative peaks (probability) |
//! |-----|-------|----------------|------------------------------|
//! | wrist flexion | −36…50 | 25–50 | −20…−36 (½) |
//! | wrist deviation, own | −25…15 | 4–10 (radial) | −6…−15 (ulnar, ½) |
//! | TM flexion | −20…30 | 12–30 | −8…−20 (0.45) |
//! | TM abduction | −20…25 | 10–25 | −8…−20 (0.45) |
//! | thumb MCP | −10…40 | 20–40 | −4…−10 (0.15) |
//! | thumb IP | −10…70 | 30–70 | −4…−10 (0.15) |
//! | finger MCP flexion | −10…m | 0.45 m – m | −4…−10 (0.15) |
//! | finger MCP abduction | −15…15 | 6–15 | −6…−15 (½) |
//! | PIP | −10…p | 0.45 p – p | −4…−10 (0.15) |
//! | DIP, own | −10…70 | 8–20 | −3…−8 (0.3) |
//!
//! with m = 85, 90, 85, 80 and p = 95, 100, 100, 95 (index to little), as in
//! the phased motion. Two couplings, as extra excursions so that
//! [`HandMotion::angle_deg`] stays a plain sum:
//! - **the dart-thrower's motion**: the wrist's deviation carries, on top of
//!   its own excursions, −0.4 × its flexion (radial extension, ulnar
//!   flexion): one abduction excursion per flexion excursion, same times,
//!   peak −0.4 × the flexion peak. The wrist's extension stops at 36° so that
//!   this share alone stays within 15° radial;
//! - **the DIP follows the PIP**: half of each PIP excursion, same times, on
//!   top of the DIP's own smaller ones.
//!
//! Every DoF stays within its range: each own excursion's peak, in time
//! order, is clamped so that the sum with the excursions before it (and the
//! coupled ones) stays 0.5° inside the range at every 10 ms and at every
//! excursion's midpoint. The draws come from ChaCha8 seeded with
//! `seed ^ 0x4D4F544E`, DoF by DoF in [`JointId::all`] order (flexion, then
//! abduction): the start, then per excursion its duration, sign and size,
//! and the overlap with the next one. In the list the coupled excursions of a
//! DoF precede its own. [`HandMotion::range_deg`] samples the summed motion
//! (every 10 ms, each excursion's midpoint, and finely around every sampled
//! extremum), since excursions overlap.
//!
//! [`HandMotion::varied`] gives the same motion performed again: each
//! excursion's peak and timing changed by a seeded, bounded amount, for
//! trials that repeat one task (the paper's Fig. 9, see
//! [`crate::experiments::fig9`]). Frame 0 stays the rest pose.
//!
//! # Tilted thumb axes ([`VirtualHand::with_tm_axes_angle`])
//! The TM joint's axes are not perpendicular in a real thumb.
//! `with_tm_axes_angle(deg)` turns the TM abduction axis about the common
//! normal of the two axes (flexion × abduction), in their plane, so that
//! the angle between the TM flexion and abduction axes is `deg` (90: as
//! above; 75: the abduction axis leans 15° towards the flexion axis). Both
//! axes pass through the TM centre; the truth gives the tilted axis, and
//! the TM's functional frame takes as y the abduction axis made orthogonal
//! to x.
//!
//! # Varied subjects ([`VirtualHand::subject`])
//! `VirtualHand::subject(seed)` is a right hand drawn from ChaCha8 seeded
//! with `seed ^ 0x5355424A`, in this order:
//! - hand length uniform in [170, 205] mm, breadth = length × [0.43, 0.49],
//!   and the skeleton and markers of [`VirtualHand::right_hand`] for them;
//! - every flexion axis turned about a seeded direction perpendicular to it
//!   by up to 3° (uniform): the wrist's (so its tilts of 4° about x and 6°
//!   about y each vary by up to ±3°), then the TM's, thumb MCP's and IP's
//!   each on its own, then each finger's MCP, PIP and DIP axes together by up
//!   to 2° and its DIP's by up to 1° more (so they stay parallel within a
//!   finger up to at most 1° between PIP and DIP, and no axis turns by more
//!   than 3°). The abduction axes stay `d × f` for the turned `f`, so
//!   perpendicular to it. The axes no longer need be exactly perpendicular to
//!   the bones, on which the markers were placed;
//! - every marker moved by an offset uniform in ±1.5 mm per coordinate of the
//!   hand frame. A segment's offsets are drawn again (up to 64 times, else
//!   its markers stay in place) until the first marker's distance from the
//!   centroid along the first principal axis and the second marker's along
//!   the second are still at least 70% of their values before the offsets,
//!   so the technical frames stay well defined and signed robustly (over
//!   500 seeds, for a phalanx, at least 6.5 and 2.2 mm, against 8.8 and 3.2
//!   mm for the adult male hand); the phalanx markers are then 4.9–12.4 mm
//!   from the bone axis. The dorsum artefact's direction is recomputed from the moved
//!   dorsum markers;
//! - per 2-DoF joint, in [`JointId::all`] order, its
//!   [`JointGeometry::parent_axis`]: flexion or abduction with probability ½
//!   each;
//! - with probability ½, TM axes `deg` apart with `deg` uniform in [70, 90]
//!   ([`VirtualHand::with_tm_axes_angle`]); else perpendicular.
//!
//! The same seed gives the same hand, bit for bit.
//!
//! # Noise
//! As the paper's "Kinematic Chain" paragraph: on every marker, per
//! coordinate and per sample, random noise of amplitude `noise_mm` drawn per
//! [`NoiseModel`] (default [`NoiseModel::Half`], uniform in [−a/2, a/2]);
//! and on the four dorsum markers a systematic displacement
//! `artifact_mm · s(t)` along a direction fixed in the dorsum and parallel to
//! its surface: the hand's distal direction x projected onto the plane of
//! the dorsum markers at rest (the skin pulled distally over the knuckles),
//! (0.998, −0.067, −0.002) in the hand frame.
//! `s(t) ∈ [0, 1]` is the little finger's MCP flexion divided by its largest
//! value in the motion (0 when the little finger is straight).
//!
//! How the displacement follows `s(t)` is the hand's
//! [`VirtualHand::artifact_shape`] ([`ArtifactShape`]):
//! - [`ArtifactShape::Ramp`] (the default of every built-in hand, and of
//!   [`VirtualHand::subject`]): `artifact_mm · s(t)`, as above: 0 at rest,
//!   the skin pulled distally by up to `artifact_mm` as the little finger
//!   flexes;
//! - [`ArtifactShape::Sinusoid`]: the paper's literal ±s,
//!   `artifact_mm · (2 s(t) − 1)`, from −`artifact_mm` (proximally) with the
//!   little finger straight to +`artifact_mm` at its largest flexion. At rest
//!   (frame 0) the dorsum markers are therefore displaced by −`artifact_mm`,
//!   so the reference pose carries the artefact too, while the truth (made
//!   from the clean markers) does not. A motion in which the little finger
//!   never flexes has `s = 0` throughout: a constant displacement of
//!   −`artifact_mm`.
//!
//! The shape changes only this factor: a hand with the default shape gives
//! the same bits as before the option existed. The noise is
//! drawn from ChaCha8 seeded with [`SimOptions::seed`], marker by marker and
//! frame by frame: the same seed gives the same bits. The noise is added
//! after mirroring.
//!
//! # Truth
//! A [`ModelJson`] with `method: "truth"` and `reference_frame: 0`, in the
//! lab at frame 0 (the rest pose). Each segment with three or more markers
//! has the technical frame the calibration uses: [`principal_frame`] of its
//! clean markers at frame 0, in protocol order (origin at their centroid;
//! axes signed towards the first and second markers), except that the
//! forearm's origin is moved to the midpoint of its first two markers (the
//! styloids), keeping the rotation. `segments.<id>.markers` are the clean
//! markers in that frame; a distal phalanx (one marker) gives its marker in
//! its **parent's** technical frame at frame 0, and no `lab_from_segment`.
//! Each joint gives its centre and axes in the lab and in its parent's
//! technical frame (the same for either convention of a 2-DoF joint: at
//! frame 0 parent and child agree), and a functional frame: origin the
//! centre, x the flexion axis, y the abduction axis (2-DoF joints; made
//! orthogonal to x when the axes are not perpendicular) or else the child's
//! long axis (towards its next centre, or the fingertip) made orthogonal to
//! x, z = x × y.
//!
//! # Angles
//! [`SimTrial::true_angles`] gives, per joint in [`JointId::all`] order, the
//! flexion (and, for 2-DoF joints, abduction) of every frame in degrees:
//! the θ and φ of the joint's rotation `R_abd(φ) · R_flex(θ)` or
//! `R_flex(θ) · R_abd(φ)` (per its [`JointGeometry::parent_axis`]) about its
//! axes at rest;
//! [`SimTrial::angles_csv`] writes them as `frame,time,<joint>.flexion...,`
//! `<joint>.abduction...` (every flexion first, in [`JointId::all`] order,
//! then the abductions of the 2-DoF joints in the same order), where `frame`
//! is the 0-based frame index (the TRC's `Frame#` minus 1) and `time` is in
//! seconds.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use handkin_fit::principal_frame;
use handkin_io::{FileFormat, MarkerData, Units};
use nalgebra::{
    Isometry3, Matrix3, Point3, Rotation3, Translation3, Unit, UnitQuaternion, Vector3,
};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::error::{Error, ErrorKind};
use crate::model::{
    AxesJson, Finger, FrameJson, JointId, JointJson, ModelJson, SegmentId, SegmentJson, Side,
};
use crate::protocol::{Protocol, min_markers};
use crate::sim::NoiseModel;

/// Hand length of the adult male hand, mm (wrist crease to the middle fingertip).
pub const HAND_LENGTH_MM: f64 = 190.0;

/// Hand breadth of the adult male hand at the metacarpal heads, mm.
pub const HAND_BREADTH_MM: f64 = 87.0;

/// The seed of `handkin simulate` when none is given.
pub const DEFAULT_SEED: u64 = 2005;

/// The duration the motion's times are written for, s.
pub const NOMINAL_DURATION_S: f64 = 15.0;

/// One rotational degree of freedom of a joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Dof {
    /// Flexion (positive) and extension (negative).
    Flexion,
    /// Abduction of a 2-DoF joint: positive towards the radial side (palmar for the thumb).
    Abduction,
}

impl Dof {
    /// The name used in column headers: `flexion` or `abduction`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Flexion => "flexion",
            Self::Abduction => "abduction",
        }
    }
}

/// A joint of the virtual hand at rest, in the hand frame (right hand).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointGeometry {
    /// The centre of rotation, mm.
    pub center: Point3<f64>,
    /// The flexion axis: a positive rotation about it flexes.
    pub flexion: Unit<Vector3<f64>>,
    /// The abduction axis of a 2-DoF joint, perpendicular to the flexion axis
    /// (except the thumb's TM axes after [`VirtualHand::with_tm_axes_angle`]).
    pub abduction: Option<Unit<Vector3<f64>>>,
    /// Which axis of a 2-DoF joint is fixed in the parent segment, the other
    /// one being carried by the child: [`Dof::Abduction`] turns the child by
    /// `R_abd(φ) · R_flex(θ)`, [`Dof::Flexion`] by `R_flex(θ) · R_abd(φ)` (see
    /// the module docs). Ignored for hinges; [`Dof::Abduction`] for every joint
    /// of [`VirtualHand::right_hand`].
    pub parent_axis: Dof,
}

/// The slow motion of the whole forearm in the lab, about the wrist centre.
///
/// At the fraction `u = t / duration` of the trial the wrist centre is
/// displaced by `translation_mm[i] · sin(2π k_i u)` along lab axis i
/// (k = 1, 1.5, 2 cycles) and the hand is turned about the wrist centre by
/// the rotation vector with components `rotation_deg[i] · sin(2π m_i u)`
/// (m = 1, 0.5, 1.5 cycles). Both are zero at frame 0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LabMotion {
    /// Amplitudes of the displacement along lab X, Y, Z, mm.
    pub translation_mm: [f64; 3],
    /// Amplitudes of the rotation-vector components about lab X, Y, Z, degrees.
    pub rotation_deg: [f64; 3],
}

const TRANSLATION_CYCLES: [f64; 3] = [1.0, 1.5, 2.0];
const ROTATION_CYCLES: [f64; 3] = [1.0, 0.5, 1.5];

impl LabMotion {
    /// No motion: the forearm stays where it is at rest.
    pub fn none() -> Self {
        Self {
            translation_mm: [0.0; 3],
            rotation_deg: [0.0; 3],
        }
    }

    /// The default: 30, 25, 20 mm and 15°, 20°, 25°.
    pub fn standard() -> Self {
        Self {
            translation_mm: [30.0, 25.0, 20.0],
            rotation_deg: [15.0, 20.0, 25.0],
        }
    }

    /// The lab-from-lab displacement at the fraction `u` of the trial, about `pivot`.
    fn at(&self, u: f64, pivot: &Point3<f64>) -> Isometry3<f64> {
        let wave = |a: f64, k: f64| a * (std::f64::consts::TAU * k * u).sin();
        let d = Vector3::from_fn(|i, _| wave(self.translation_mm[i], TRANSLATION_CYCLES[i]));
        let r =
            Vector3::from_fn(|i, _| wave(self.rotation_deg[i], ROTATION_CYCLES[i]).to_radians());
        Isometry3::translation(d.x, d.y, d.z)
            * Isometry3::rotation_wrt_point(UnitQuaternion::from_scaled_axis(r), *pivot)
    }
}

/// How the dorsum artefact's displacement follows `s(t)`, the little finger's
/// MCP flexion over its largest value (see the module docs, "Noise").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum ArtifactShape {
    /// `artifact_mm · s(t)`: 0 at rest, `artifact_mm` distally at full flexion.
    #[default]
    Ramp,
    /// `artifact_mm · (2 s(t) − 1)`: the paper's ±s, from −`artifact_mm` at
    /// rest to +`artifact_mm` at full flexion.
    Sinusoid,
}

impl ArtifactShape {
    /// Both shapes, the default first.
    pub const ALL: [ArtifactShape; 2] = [Self::Ramp, Self::Sinusoid];

    /// The name used on the command line and in tables.
    pub fn name(self) -> &'static str {
        match self {
            Self::Ramp => "ramp",
            Self::Sinusoid => "sinusoid",
        }
    }

    /// The factor of `artifact_mm` for `s ∈ [0, 1]`.
    pub fn factor(self, s: f64) -> f64 {
        match self {
            Self::Ramp => s,
            Self::Sinusoid => 2.0 * s - 1.0,
        }
    }
}

impl std::fmt::Display for ArtifactShape {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for ArtifactShape {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|m| m.name().eq_ignore_ascii_case(s))
            .ok_or_else(|| format!("unknown artefact shape {s:?} (expected ramp or sinusoid)"))
    }
}

/// A whole hand with known joints and markers.
///
/// The geometry fields always describe a **right** hand in its hand frame
/// (see the [module docs](self)); [`VirtualHand::side`] says whether the
/// simulation mirrors it into a left hand.
#[derive(Debug, Clone, PartialEq)]
pub struct VirtualHand {
    /// Which hand is simulated; a left hand is the mirror image of this right hand.
    pub side: Side,
    /// Hand length, mm.
    pub hand_length_mm: f64,
    /// Hand breadth, mm.
    pub hand_breadth_mm: f64,
    /// Every joint at rest, hand frame.
    pub joints: BTreeMap<JointId, JointGeometry>,
    /// The tip of each distal phalanx (finger and thumb), hand frame.
    pub tips: BTreeMap<SegmentId, Point3<f64>>,
    /// The markers of each segment at rest, hand frame, in protocol order.
    pub markers: BTreeMap<SegmentId, Vec<Point3<f64>>>,
    /// The direction of the dorsum artefact, fixed in the dorsum, hand frame at rest.
    pub artifact_direction: Unit<Vector3<f64>>,
    /// How the dorsum artefact follows the motion (default [`ArtifactShape::Ramp`]).
    pub artifact_shape: ArtifactShape,
    /// The hand frame in the lab at frame 0 (`lab_from_hand`).
    pub lab_from_hand: Isometry3<f64>,
    /// The forearm's motion in the lab.
    pub lab_motion: LabMotion,
}

/// One finger's anthropometry (see the module docs).
struct FingerSpec {
    finger: Finger,
    /// Wrist centre to MCP centre, × hand length.
    wrist_to_mcp: f64,
    /// MCP centre along z (ulnar positive), × hand breadth.
    ulnar: f64,
    /// MCP centre along y, mm (negative: palmar).
    dorsal_mm: f64,
    /// Splay of the ray from x in the palm plane, degrees (ulnar positive).
    splay_deg: f64,
    /// Roll of the flexion axes about the ray, degrees.
    roll_deg: f64,
    /// Proximal, middle and distal phalanx, × hand length.
    phalanges: [f64; 3],
    /// Side of the lateral markers: −1 radial, +1 ulnar.
    lateral: f64,
}

const FINGERS: [FingerSpec; 4] = [
    FingerSpec {
        finger: Finger::Index,
        wrist_to_mcp: 0.447,
        ulnar: -0.251,
        dorsal_mm: -2.0,
        splay_deg: -8.0,
        roll_deg: -2.0,
        phalanges: [0.245, 0.143, 0.097],
        lateral: -1.0,
    },
    FingerSpec {
        finger: Finger::Middle,
        wrist_to_mcp: 0.446,
        ulnar: 0.0,
        dorsal_mm: 0.0,
        splay_deg: 0.0,
        roll_deg: 2.0,
        phalanges: [0.266, 0.170, 0.108],
        lateral: -1.0,
    },
    FingerSpec {
        finger: Finger::Ring,
        wrist_to_mcp: 0.421,
        ulnar: 0.21,
        dorsal_mm: -3.0,
        splay_deg: 6.0,
        roll_deg: 5.0,
        phalanges: [0.244, 0.165, 0.107],
        lateral: 1.0,
    },
    FingerSpec {
        finger: Finger::Little,
        wrist_to_mcp: 0.414,
        ulnar: 0.40,
        dorsal_mm: -7.0,
        splay_deg: 12.0,
        roll_deg: 8.0,
        phalanges: [0.204, 0.117, 0.093],
        lateral: 1.0,
    },
];

/// Thumb metacarpal, proximal and distal phalanx, × hand length.
const THUMB_BONES: [f64; 3] = [0.251, 0.196, 0.158];

/// Marker layouts in a segment's local frame: (along, as a fraction of the
/// segment's length; dorsal, mm; sideways, mm, times the finger's lateral side).
type Layout = &'static [[f64; 3]];
const FINGER_PP: Layout = &[[0.20, 9.0, -3.0], [0.78, 7.0, 3.0], [0.40, 1.0, 9.0]];
const FINGER_MP: Layout = &[[0.18, 7.5, -3.0], [0.82, 6.0, 3.5], [0.40, 0.0, 7.5]];
const FINGER_DP: Layout = &[[0.55, 6.5, 0.0]];
const THUMB_MC: Layout = &[[0.20, 10.0, -3.0], [0.78, 8.0, 3.5], [0.40, 1.5, 10.0]];
const THUMB_PP: Layout = &[[0.20, 8.5, -3.0], [0.78, 7.0, 3.0], [0.40, 1.0, 8.5]];
const THUMB_DP: Layout = &[[0.50, 7.0, 0.0]];

/// Forearm markers RSP, USP, WRS in the hand frame, mm.
const FOREARM: [[f64; 3]; 3] = [[-10.0, -3.0, -29.0], [-16.0, 3.0, 27.0], [-32.0, 20.0, 3.0]];
/// Dorsum markers DOR1..DOR4 in the hand frame, mm.
const DORSUM: [[f64; 3]; 4] = [
    [22.0, 17.0, -15.0],
    [70.0, 13.0, 17.0],
    [66.0, 14.0, -17.0],
    [26.0, 16.0, 13.0],
];

fn unit(v: Vector3<f64>) -> Unit<Vector3<f64>> {
    Unit::new_normalize(v)
}

fn turn(axis: &Unit<Vector3<f64>>, deg: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(axis, deg.to_radians())
}

/// A bone: its proximal centre, length and local frame (x along it, y dorsal, z = x × y = −flexion).
struct Bone {
    origin: Point3<f64>,
    length: f64,
    x: Unit<Vector3<f64>>,
    y: Unit<Vector3<f64>>,
    z: Unit<Vector3<f64>>,
}

impl Bone {
    /// A bone along `x` flexing about `flexion` (perpendicular to `x`).
    fn new(
        origin: Point3<f64>,
        length: f64,
        x: Unit<Vector3<f64>>,
        flexion: &Unit<Vector3<f64>>,
    ) -> Self {
        let y = unit(x.cross(flexion));
        let z = unit(x.cross(&y));
        Self {
            origin,
            length,
            x,
            y,
            z,
        }
    }

    fn end(&self) -> Point3<f64> {
        self.origin + self.x.into_inner() * self.length
    }

    fn markers(&self, layout: Layout, side: f64) -> Vec<Point3<f64>> {
        layout
            .iter()
            .map(|[a, d, s]| {
                self.origin
                    + self.x.into_inner() * (a * self.length)
                    + self.y.into_inner() * *d
                    + self.z.into_inner() * (s * side)
            })
            .collect()
    }
}

impl VirtualHand {
    /// The typical adult male right hand of the module docs (190 mm long, 87 mm broad).
    pub fn adult_male_right() -> Self {
        Self::right_hand(HAND_LENGTH_MM, HAND_BREADTH_MM)
    }

    /// A right hand of the given length and breadth, mm: the bones scale with
    /// them, the markers' offsets from the bones do not.
    pub fn right_hand(hand_length_mm: f64, hand_breadth_mm: f64) -> Self {
        let (hl, hb) = (hand_length_mm, hand_breadth_mm);
        let mut joints = BTreeMap::new();
        let mut tips = BTreeMap::new();
        let mut markers = BTreeMap::new();
        let x = Vector3::x_axis();
        let y = Vector3::y_axis();
        let z = Vector3::z_axis();

        markers.insert(
            SegmentId::Forearm,
            FOREARM.iter().map(|p| Point3::from(*p)).collect(),
        );
        markers.insert(
            SegmentId::Dorsum,
            DORSUM.iter().map(|p| Point3::from(*p)).collect::<Vec<_>>(),
        );

        for spec in &FINGERS {
            let f = spec.finger;
            let (d, u_mm, y_mm) = (spec.wrist_to_mcp * hl, spec.ulnar * hb, spec.dorsal_mm);
            let mcp = Point3::new(
                (d * d - u_mm * u_mm - y_mm * y_mm).max(0.0).sqrt(),
                y_mm,
                u_mm,
            );
            let ray = turn(&y, -spec.splay_deg) * x;
            let radial = unit(-ray.cross(&y));
            let flexion = turn(&ray, spec.roll_deg) * radial;
            let [lp, lm, ld] = spec.phalanges.map(|r| r * hl);
            let pp = Bone::new(mcp, lp, ray, &flexion);
            let mp = Bone::new(pp.end(), lm, ray, &flexion);
            let dp = Bone::new(mp.end(), ld, ray, &flexion);
            joints.insert(
                JointId::Mcp(f),
                JointGeometry {
                    center: mcp,
                    flexion,
                    abduction: Some(unit(ray.cross(&flexion))),
                    parent_axis: Dof::Abduction,
                },
            );
            joints.insert(
                JointId::Pip(f),
                JointGeometry {
                    center: pp.end(),
                    flexion,
                    abduction: None,
                    parent_axis: Dof::Abduction,
                },
            );
            joints.insert(
                JointId::Dip(f),
                JointGeometry {
                    center: mp.end(),
                    flexion,
                    abduction: None,
                    parent_axis: Dof::Abduction,
                },
            );
            tips.insert(SegmentId::Dp(f), dp.end());
            markers.insert(SegmentId::Pp(f), pp.markers(FINGER_PP, spec.lateral));
            markers.insert(SegmentId::Mp(f), mp.markers(FINGER_MP, spec.lateral));
            markers.insert(SegmentId::Dp(f), dp.markers(FINGER_DP, spec.lateral));
        }

        // The thumb: metacarpal 35° radial and 15° palmar of x, pronated 75°.
        let tm = Point3::new(0.073 * hl, -8.0, -0.196 * hb);
        let (radial, palmar) = (35f64.to_radians(), 15f64.to_radians());
        let ray = unit(Vector3::new(
            palmar.cos() * radial.cos(),
            -palmar.sin(),
            -palmar.cos() * radial.sin(),
        ));
        let dorsal0 = unit(y.into_inner() - ray.into_inner() * ray.dot(&y));
        let nail = turn(&ray, -75.0) * dorsal0;
        let flexion = unit(-ray.cross(&nail));
        let [lmc, lpp, ldp] = THUMB_BONES.map(|r| r * hl);
        let mc = Bone::new(tm, lmc, ray, &flexion);
        let pp = Bone::new(mc.end(), lpp, ray, &flexion);
        let dp = Bone::new(pp.end(), ldp, ray, &flexion);
        joints.insert(
            JointId::ThumbTm,
            JointGeometry {
                center: tm,
                flexion,
                abduction: Some(unit(ray.cross(&flexion))),
                parent_axis: Dof::Abduction,
            },
        );
        joints.insert(
            JointId::ThumbMcp,
            JointGeometry {
                center: mc.end(),
                flexion,
                abduction: None,
                parent_axis: Dof::Abduction,
            },
        );
        joints.insert(
            JointId::ThumbIp,
            JointGeometry {
                center: pp.end(),
                flexion,
                abduction: None,
                parent_axis: Dof::Abduction,
            },
        );
        tips.insert(SegmentId::ThumbDp, dp.end());
        markers.insert(SegmentId::ThumbMc, mc.markers(THUMB_MC, 1.0));
        markers.insert(SegmentId::ThumbPp, pp.markers(THUMB_PP, 1.0));
        markers.insert(SegmentId::ThumbDp, dp.markers(THUMB_DP, 1.0));

        // The wrist: the radial direction tilted 4° about x, then 6° about y.
        let wrist_flexion = turn(&y, 6.0) * (turn(&x, 4.0) * -z);
        let index_mcp = joints[&JointId::Mcp(Finger::Index)].center;
        joints.insert(
            JointId::Wrist,
            JointGeometry {
                center: Point3::origin(),
                flexion: wrist_flexion,
                abduction: Some(unit(index_mcp.coords.cross(&wrist_flexion))),
                parent_axis: Dof::Abduction,
            },
        );

        // The artefact: x projected onto the plane of the dorsum markers.
        let normal = dorsum_normal(&markers[&SegmentId::Dorsum]);
        let artifact_direction = unit(x.into_inner() - normal * normal.dot(&x));

        // In the lab: hand x → lab X, y → lab Z, then rolled 15° about X and turned 30° about Z.
        let hand_to_lab_axes = Rotation3::from_matrix_unchecked(Matrix3::new(
            1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0,
        ));
        let rotation = Rotation3::from_axis_angle(&Vector3::z_axis(), 30f64.to_radians())
            * Rotation3::from_axis_angle(&Vector3::x_axis(), 15f64.to_radians())
            * hand_to_lab_axes;
        let lab_from_hand = Isometry3::from_parts(
            Translation3::new(300.0, 200.0, 900.0),
            UnitQuaternion::from_rotation_matrix(&rotation),
        );

        Self {
            side: Side::Right,
            hand_length_mm,
            hand_breadth_mm,
            joints,
            tips,
            markers,
            artifact_direction,
            artifact_shape: ArtifactShape::Ramp,
            lab_from_hand,
            lab_motion: LabMotion::standard(),
        }
    }

    /// The same hand with the dorsum artefact following the motion as
    /// `shape` says (see the module docs, "Noise").
    pub fn with_artifact_shape(mut self, shape: ArtifactShape) -> VirtualHand {
        self.artifact_shape = shape;
        self
    }

    /// The same hand with the thumb's TM abduction axis turned about the
    /// common normal of its two axes (flexion × abduction), in their plane,
    /// so that the angle between the TM flexion and abduction axes is `deg`
    /// degrees (90: the axes of [`VirtualHand::right_hand`]; below 90 the
    /// abduction axis leans towards the flexion axis). Both axes still pass
    /// through the TM centre, and the truth gives the tilted axis. `deg` is
    /// clamped to [1, 179]; a non-finite `deg`, or a hand whose TM axes are
    /// parallel or already `deg` apart, is returned unchanged.
    pub fn with_tm_axes_angle(mut self, deg: f64) -> VirtualHand {
        if !deg.is_finite() {
            return self;
        }
        let deg = deg.clamp(1.0, 179.0);
        if let Some(g) = self.joints.get_mut(&JointId::ThumbTm)
            && let Some(a) = g.abduction
        {
            let f = g.flexion.into_inner();
            let across = a.into_inner() - f * f.dot(&a);
            if across.norm() < 1e-12 || (f.angle(&a).to_degrees() - deg).abs() < 1e-12 {
                return self;
            }
            // In the plane of f and a: the angle to f is 90° − delta.
            let delta = (90.0 - deg).to_radians();
            g.abduction = Some(unit(across.normalize() * delta.cos() + f * delta.sin()));
        }
        self
    }

    /// A varied subject: a right hand of seeded size, axes and marker
    /// placement (see the module docs, "Varied subjects"). The same seed
    /// gives the same hand, bit for bit.
    pub fn subject(seed: u64) -> VirtualHand {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ SUBJECT_STREAM);
        let mut u = move || rng.random::<f64>();
        let length = SUBJECT_LENGTH_MM.0 + (SUBJECT_LENGTH_MM.1 - SUBJECT_LENGTH_MM.0) * u();
        let breadth = length * (SUBJECT_BREADTH.0 + (SUBJECT_BREADTH.1 - SUBJECT_BREADTH.0) * u());
        let mut hand = Self::right_hand(length, breadth);

        // Flexion axes: the wrist and each thumb joint turned on their own,
        // each finger's three together (and its DIP a little more).
        let mut turned: Vec<(JointId, Unit<Vector3<f64>>)> = Vec::new();
        for j in [
            JointId::Wrist,
            JointId::ThumbTm,
            JointId::ThumbMcp,
            JointId::ThumbIp,
        ] {
            let f = hand.joints[&j].flexion;
            turned.push((j, small_turn(&f, SUBJECT_AXIS_DEG, &mut u) * f));
        }
        for finger in Finger::ALL {
            let f = hand.joints[&JointId::Mcp(finger)].flexion;
            let q = small_turn(&f, SUBJECT_AXIS_DEG - SUBJECT_DIP_DEG, &mut u);
            let f_dip = q * hand.joints[&JointId::Dip(finger)].flexion;
            let q_dip = small_turn(&f_dip, SUBJECT_DIP_DEG, &mut u);
            turned.push((JointId::Mcp(finger), q * f));
            turned.push((
                JointId::Pip(finger),
                q * hand.joints[&JointId::Pip(finger)].flexion,
            ));
            turned.push((JointId::Dip(finger), q_dip * f_dip));
        }
        for (j, f) in turned {
            // The abduction axis stays d × f, d towards the next centre distally.
            let next = match j {
                JointId::Wrist => Some(hand.joints[&JointId::Mcp(Finger::Index)].center),
                _ => hand.far_end(j.child()),
            };
            if let Some(g) = hand.joints.get_mut(&j) {
                g.flexion = f;
                if let (Some(_), Some(next)) = (g.abduction, next) {
                    g.abduction = Some(unit((next - g.center).cross(&f)));
                }
            }
        }

        // Markers: each moved by a seeded offset, redrawn (per segment) until
        // its technical frame stays as well defined as the adult male hand's.
        for seg in SegmentId::all() {
            let Some(rest) = hand.markers.get(&seg).cloned() else {
                continue;
            };
            for _ in 0..SUBJECT_MARKER_TRIES {
                let moved: Vec<Point3<f64>> = rest
                    .iter()
                    .map(|p| {
                        let mut d = || SUBJECT_MARKER_MM * (2.0 * u() - 1.0);
                        p + Vector3::new(d(), d(), d())
                    })
                    .collect();
                if frame_stays_robust(&rest, &moved) {
                    hand.markers.insert(seg, moved);
                    break;
                }
            }
        }
        let normal = dorsum_normal(&hand.markers[&SegmentId::Dorsum]);
        let x = Vector3::x_axis();
        hand.artifact_direction = unit(x.into_inner() - normal * normal.dot(&x));

        // Which axis each 2-DoF joint fixes in its parent.
        for j in JointId::all().into_iter().filter(|j| j.dof() == 2) {
            let parent_axis = if u() < 0.5 {
                Dof::Flexion
            } else {
                Dof::Abduction
            };
            if let Some(g) = hand.joints.get_mut(&j) {
                g.parent_axis = parent_axis;
            }
        }

        // Half the subjects have non-orthogonal TM axes.
        if u() < 0.5 {
            let deg = SUBJECT_TM_DEG.0 + (SUBJECT_TM_DEG.1 - SUBJECT_TM_DEG.0) * u();
            hand = hand.with_tm_axes_angle(deg);
        }
        hand
    }

    /// The same hand simulated as its mirror image (right ↔ left).
    pub fn mirrored(&self) -> Self {
        let side = match self.side {
            Side::Right => Side::Left,
            Side::Left => Side::Right,
        };
        Self {
            side,
            ..self.clone()
        }
    }

    /// The far end of a segment at rest, hand frame: the centre of the joint
    /// it is the parent of, or its tip (distal phalanges). `None` for the
    /// forearm and dorsum, which have several.
    fn far_end(&self, seg: SegmentId) -> Option<Point3<f64>> {
        if let Some(tip) = self.tips.get(&seg) {
            return Some(*tip);
        }
        let mut children = JointId::all().into_iter().filter(|j| j.parent() == seg);
        match (children.next(), children.next()) {
            (Some(j), None) => self.joints.get(&j).map(|g| g.center),
            _ => None,
        }
    }
}

/// Mixed into the seed of [`VirtualHand::subject`] ("SUBJ").
const SUBJECT_STREAM: u64 = 0x5355_424A;
/// Range of a subject's hand length, mm.
pub const SUBJECT_LENGTH_MM: (f64, f64) = (170.0, 205.0);
/// Range of a subject's hand breadth, × hand length.
pub const SUBJECT_BREADTH: (f64, f64) = (0.43, 0.49);
/// Largest turn of a subject's flexion axis from the nominal one, degrees.
pub const SUBJECT_AXIS_DEG: f64 = 3.0;
/// Largest extra turn of a subject's DIP flexion axis from its PIP's, degrees.
pub const SUBJECT_DIP_DEG: f64 = 1.0;
/// Largest offset of a subject's marker from its nominal place, per coordinate, mm.
pub const SUBJECT_MARKER_MM: f64 = 1.5;
/// Range of a subject's TM axes angle when it is not 90°, degrees.
pub const SUBJECT_TM_DEG: (f64, f64) = (70.0, 90.0);
/// Draws of one segment's marker offsets before its markers are left in place.
const SUBJECT_MARKER_TRIES: usize = 64;
/// A subject's technical frame keeps this share of the adult male hand's margins.
const SUBJECT_FRAME_MARGIN: f64 = 0.7;

/// A seeded rotation turning `axis` by at most `max_deg`, about a direction
/// perpendicular to it (two draws: the direction, then the angle).
fn small_turn(
    axis: &Unit<Vector3<f64>>,
    max_deg: f64,
    u: &mut impl FnMut() -> f64,
) -> UnitQuaternion<f64> {
    let helper = if axis.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let e1 = axis.cross(&helper).normalize();
    let e2 = axis.cross(&e1);
    let psi = std::f64::consts::TAU * u();
    let about = unit(e1 * psi.cos() + e2 * psi.sin());
    turn(&about, max_deg * u())
}

/// Whether `moved` markers still define a technical frame as robustly as
/// `rest` do: the first marker's distance from the centroid along the first
/// principal axis and the second's along the second keep at least
/// [`SUBJECT_FRAME_MARGIN`] of their values at `rest` (segments with fewer
/// than three markers always pass).
fn frame_stays_robust(rest: &[Point3<f64>], moved: &[Point3<f64>]) -> bool {
    if rest.len() < 3 {
        return true;
    }
    let margins = |pts: &[Point3<f64>]| {
        principal_frame(pts).ok().map(|f| {
            let local = |p: &Point3<f64>| f.inverse_transform_point(p);
            (local(&pts[0]).x, local(&pts[1]).y)
        })
    };
    match (margins(rest), margins(moved)) {
        (Some((a0, b0)), Some((a, b))) => {
            a >= SUBJECT_FRAME_MARGIN * a0 && b >= SUBJECT_FRAME_MARGIN * b0
        }
        _ => false,
    }
}

/// The normal of the plane of the dorsum markers (their least principal axis).
fn dorsum_normal(points: &[Point3<f64>]) -> Vector3<f64> {
    let n = points.len().max(1) as f64;
    let c = points.iter().map(|p| p.coords).sum::<Vector3<f64>>() / n;
    let s = points.iter().fold(Matrix3::zeros(), |s, p| {
        s + (p.coords - c) * (p.coords - c).transpose()
    });
    let eig = s.symmetric_eigen();
    let k = eig.eigenvalues.imin();
    eig.eigenvectors.column(k).into_owned()
}

/// One raised-cosine excursion of one degree of freedom: from 0 to `peak_deg`
/// and back to 0 between `start_s` and `end_s` (nominal seconds).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Excursion {
    /// The joint.
    pub joint: JointId,
    /// Which of its degrees of freedom.
    pub dof: Dof,
    /// Start, nominal seconds.
    pub start_s: f64,
    /// End, nominal seconds.
    pub end_s: f64,
    /// The angle reached halfway, degrees.
    pub peak_deg: f64,
}

impl Excursion {
    fn at(&self, t: f64) -> f64 {
        let inside = t > self.start_s && t < self.end_s;
        if !inside {
            return 0.0;
        }
        let phase = std::f64::consts::TAU * (t - self.start_s) / (self.end_s - self.start_s);
        self.peak_deg * 0.5 * (1.0 - phase.cos())
    }
}

/// The articulated motion: excursions of every degree of freedom on a nominal timeline.
#[derive(Debug, Clone, PartialEq)]
pub struct HandMotion {
    /// The duration the times are written for, s; a trial of another duration scales them.
    pub nominal_duration_s: f64,
    /// Every excursion; those of one degree of freedom add up.
    pub excursions: Vec<Excursion>,
}

impl Default for HandMotion {
    fn default() -> Self {
        Self::standard()
    }
}

impl HandMotion {
    /// The ten phases of the module docs, over 15 nominal seconds.
    pub fn standard() -> Self {
        use Dof::{Abduction, Flexion};
        let mut e = Vec::new();
        let mut add = |joint, dof, start_s, end_s, peak_deg| {
            e.push(Excursion {
                joint,
                dof,
                start_s,
                end_s,
                peak_deg,
            })
        };
        // 1–2: the wrist alone, flexion then deviation.
        add(JointId::Wrist, Flexion, 0.3, 1.3, 50.0);
        add(JointId::Wrist, Flexion, 1.3, 2.3, -40.0);
        add(JointId::Wrist, Abduction, 2.3, 3.0, 15.0);
        add(JointId::Wrist, Abduction, 3.0, 3.8, -25.0);
        let mcp_flexion = [85.0, 90.0, 85.0, 80.0];
        let pip_flexion = [95.0, 100.0, 100.0, 95.0];
        for (k, f) in Finger::ALL.into_iter().enumerate() {
            // 3: MCP abduction alone.
            add(JointId::Mcp(f), Abduction, 3.8, 4.55, 15.0);
            add(JointId::Mcp(f), Abduction, 4.55, 5.3, -15.0);
            // 4: MCP flexion alone.
            add(JointId::Mcp(f), Flexion, 5.3, 7.0, mcp_flexion[k]);
            // 5: PIP and DIP together.
            add(JointId::Pip(f), Flexion, 7.0, 8.7, pip_flexion[k]);
            add(JointId::Dip(f), Flexion, 7.1, 8.8, 70.0);
            // 6: a fist, with a side-to-side sweep of the MCPs.
            add(JointId::Mcp(f), Flexion, 8.8, 10.4, 75.0);
            add(JointId::Pip(f), Flexion, 8.9, 10.4, 85.0);
            add(JointId::Dip(f), Flexion, 9.0, 10.4, 60.0);
            add(JointId::Mcp(f), Abduction, 9.0, 9.7, 8.0);
            add(JointId::Mcp(f), Abduction, 9.7, 10.4, -8.0);
        }
        // 7–9: the thumb's TM, one DoF at a time, then both.
        add(JointId::ThumbTm, Flexion, 10.4, 11.0, 30.0);
        add(JointId::ThumbTm, Flexion, 11.0, 11.6, -20.0);
        add(JointId::ThumbTm, Abduction, 11.6, 12.2, 25.0);
        add(JointId::ThumbTm, Abduction, 12.2, 12.8, -20.0);
        add(JointId::ThumbTm, Flexion, 12.8, 13.6, 25.0);
        add(JointId::ThumbTm, Abduction, 13.0, 13.8, 20.0);
        // 10: the thumb's MCP and IP.
        add(JointId::ThumbMcp, Flexion, 13.8, 14.6, 40.0);
        add(JointId::ThumbIp, Flexion, 14.0, 15.0, 70.0);
        Self {
            nominal_duration_s: NOMINAL_DURATION_S,
            excursions: e,
        }
    }

    /// The angle of one degree of freedom at nominal time `t_s`, degrees.
    pub fn angle_deg(&self, joint: JointId, dof: Dof, t_s: f64) -> f64 {
        self.excursions
            .iter()
            .filter(|e| e.joint == joint && e.dof == dof)
            .map(|e| e.at(t_s))
            .sum()
    }

    /// The same motion performed again, a little differently: a seeded
    /// variation of every excursion's amplitude and timing, for trials that
    /// are repetitions of one task rather than copies of one recording.
    ///
    /// - **Amplitude.** Each excursion's peak is multiplied by `1 + a·u`, with
    ///   `a` = [`MotionVariation::amplitude`] and `u` uniform in [−1, 1],
    ///   drawn per excursion.
    /// - **Timing.** The times at which excursions start or end are knots of
    ///   a monotone, piecewise-linear warp of the nominal timeline: 0 and the
    ///   nominal duration stay fixed (frame 0 stays the rest pose, the truth's
    ///   reference), and every other knot moves by `b·g·u`, with `b` =
    ///   [`MotionVariation::timing`], `g` the shorter of its two intervals to
    ///   the neighbouring knots and `u` uniform in [−1, 1]. Since `b < 0.5`, no
    ///   two knots can cross: excursions keep their order, those that followed
    ///   one another still do, and those that overlapped still overlap.
    ///
    /// The draws come from ChaCha8 seeded with `seed`: the knots in time
    /// order, then the excursions in list order. The same seed gives the same
    /// motion on every machine.
    ///
    /// # Errors
    /// [`ErrorKind::Request`] when `amplitude` is not in [0, 1) or `timing`
    /// not in [0, 0.5), or either is not finite.
    pub fn varied(&self, variation: &MotionVariation, seed: u64) -> Result<HandMotion, Error> {
        let (a, b) = (variation.amplitude, variation.timing);
        if !((0.0..1.0).contains(&a) && (0.0..0.5).contains(&b)) {
            return Err(request(format!(
                "motion variation: the amplitude factor ({a}) must be in [0, 1) and the timing \
                 factor ({b}) in [0, 0.5)"
            )));
        }
        let end = self.nominal_duration_s;
        let mut knots: Vec<f64> = self
            .excursions
            .iter()
            .flat_map(|e| [e.start_s, e.end_s])
            .filter(|t| *t > 0.0 && *t < end)
            .collect();
        knots.push(0.0);
        knots.push(end);
        knots.sort_by(f64::total_cmp);
        knots.dedup();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut u = || 2.0 * rng.random::<f64>() - 1.0;
        let mut moved = knots.clone();
        for i in 1..knots.len().saturating_sub(1) {
            let g = f64::min(knots[i] - knots[i - 1], knots[i + 1] - knots[i]);
            moved[i] = knots[i] + b * g * u();
        }
        // Piecewise-linear through the knots; the identity outside [0, end].
        let warp = |t: f64| -> f64 {
            match knots.iter().position(|k| *k >= t) {
                Some(0) | None => t,
                Some(i) => {
                    let f = (t - knots[i - 1]) / (knots[i] - knots[i - 1]);
                    moved[i - 1] + f * (moved[i] - moved[i - 1])
                }
            }
        };
        let excursions = self
            .excursions
            .iter()
            .map(|e| Excursion {
                start_s: warp(e.start_s),
                end_s: warp(e.end_s),
                peak_deg: e.peak_deg * (1.0 + a * u()),
                ..*e
            })
            .collect();
        Ok(HandMotion {
            nominal_duration_s: end,
            excursions,
        })
    }

    /// The range the motion gives one degree of freedom over the nominal
    /// trial, (min, max) degrees, including the rest angle 0.
    ///
    /// The summed angle is sampled every 10 ms over [0, nominal duration]
    /// and at the midpoint of each of the degree of freedom's excursions
    /// (where a lone excursion peaks): exact when its excursions do not
    /// overlap, as in [`HandMotion::standard`], and within a few hundredths of
    /// a degree of the true extremes of overlapping ones, as in
    /// [`HandMotion::coupled`].
    pub fn range_deg(&self, joint: JointId, dof: Dof) -> (f64, f64) {
        let mine: Vec<Excursion> = self
            .excursions
            .iter()
            .filter(|e| e.joint == joint && e.dof == dof)
            .copied()
            .collect();
        let value = |t: f64| mine.iter().map(|e| e.at(t)).sum::<f64>();
        let grid = grid_times(self.nominal_duration_s).len();
        let times = check_times(&mine, self.nominal_duration_s);
        let values: Vec<f64> = times.iter().map(|t| value(*t)).collect();
        let mut range = values.iter().fold((0.0, 0.0), |(lo, hi), v| {
            (f64::min(lo, *v), f64::max(hi, *v))
        });
        // Between grid times: every local extremum of the grid (its first
        // entries) sampled again every 0.2 ms on either side.
        for i in 1..grid.saturating_sub(1) {
            let (a, b, c) = (values[i - 1], values[i], values[i + 1]);
            let flat = a == b && b == c;
            if !flat && ((b >= a && b >= c) || (b <= a && b <= c)) {
                let (t0, t1) = (times[i - 1], times[i + 1]);
                for k in 1..100 {
                    let v = value(t0 + (t1 - t0) * f64::from(k) / 100.0);
                    range = (range.0.min(v), range.1.max(v));
                }
            }
        }
        range
    }

    /// Every degree of freedom of the 16 joints moving through the whole
    /// trial in overlapping smooth excursions, as a person moves: see the
    /// module docs, "Coupled motion". Seeded: the same seed gives the same
    /// motion, bit for bit; frame 0 is the rest pose.
    pub fn coupled(seed: u64) -> HandMotion {
        let end = NOMINAL_DURATION_S;
        let plans = coupled_plans();
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ COUPLED_STREAM);
        let mut own: Vec<Vec<Excursion>> =
            plans.iter().map(|plan| plan.chain(&mut rng, end)).collect();
        let index = |joint: JointId, dof: Dof| {
            plans
                .iter()
                .position(|p| p.joint == joint && p.dof == dof)
                .unwrap_or(0)
        };
        // What each degree of freedom carries from another one.
        let derived = |joint: JointId, dof: Dof| match (joint, dof) {
            (JointId::Wrist, Dof::Abduction) => {
                Some((JointId::Wrist, Dof::Flexion, WRIST_COUPLING))
            }
            (JointId::Dip(f), Dof::Flexion) => Some((JointId::Pip(f), Dof::Flexion, DIP_COUPLING)),
            _ => None,
        };
        // First the sources (every degree of freedom that carries nothing),
        // then those that carry a share of a source's final excursions.
        let mut carried: Vec<Vec<Excursion>> = vec![Vec::new(); plans.len()];
        for pass in [false, true] {
            for (k, plan) in plans.iter().enumerate() {
                let from = derived(plan.joint, plan.dof);
                if from.is_some() != pass {
                    continue;
                }
                if let Some((joint, dof, share)) = from {
                    carried[k] = own[index(joint, dof)]
                        .iter()
                        .map(|e| Excursion {
                            joint: plan.joint,
                            dof: plan.dof,
                            peak_deg: share * e.peak_deg,
                            ..*e
                        })
                        .collect();
                }
                fit_in_range(
                    &mut own[k],
                    &carried[k],
                    plan.lo + COUPLED_MARGIN_DEG,
                    plan.hi - COUPLED_MARGIN_DEG,
                    end,
                );
            }
        }
        let excursions = carried
            .into_iter()
            .zip(own)
            .flat_map(|(c, o)| c.into_iter().chain(o))
            .collect();
        HandMotion {
            nominal_duration_s: end,
            excursions,
        }
    }
}

/// Mixed into the seed of [`HandMotion::coupled`] ("MOTN").
const COUPLED_STREAM: u64 = 0x4D4F_544E;
/// The wrist's deviation carries this share of its flexion (the dart-thrower's motion).
const WRIST_COUPLING: f64 = -0.4;
/// A finger's DIP carries this share of its PIP's flexion.
const DIP_COUPLING: f64 = 0.5;
/// The coupled motion keeps this far inside each range, degrees.
const COUPLED_MARGIN_DEG: f64 = 0.5;
/// Shortest and longest excursion of the coupled motion, nominal seconds.
const COUPLED_DURATION_S: (f64, f64) = (0.8, 2.5);
/// Overlap of consecutive excursions of one degree of freedom, as a
/// fraction of the shorter of the two (below ½: never three at once).
const COUPLED_OVERLAP: (f64, f64) = (0.2, 0.45);

/// One degree of freedom of the coupled motion: its range and how its own
/// excursions' peaks are drawn.
struct DofPlan {
    joint: JointId,
    dof: Dof,
    /// The physiological range, degrees.
    lo: f64,
    hi: f64,
    /// Probability of a positive peak.
    positive: f64,
    /// Sizes of positive and negative peaks, degrees (each from low to high magnitude).
    up: (f64, f64),
    down: (f64, f64),
}

impl DofPlan {
    /// A seeded chain of overlapping excursions from near 0 to past `end`.
    fn chain(&self, rng: &mut ChaCha8Rng, end: f64) -> Vec<Excursion> {
        let mut u = || rng.random::<f64>();
        let lerp = |(a, b): (f64, f64), t: f64| a + (b - a) * t;
        let mut out = Vec::new();
        let mut start = 0.2 * u();
        let mut duration = lerp(COUPLED_DURATION_S, u());
        loop {
            let size = if u() < self.positive {
                self.up
            } else {
                self.down
            };
            let peak_deg = lerp(size, u());
            out.push(Excursion {
                joint: self.joint,
                dof: self.dof,
                start_s: start,
                end_s: start + duration,
                peak_deg,
            });
            if start + duration >= end {
                return out;
            }
            let next = lerp(COUPLED_DURATION_S, u());
            let overlap = lerp(COUPLED_OVERLAP, u()) * duration.min(next);
            start += duration - overlap;
            duration = next;
        }
    }
}

/// The degrees of freedom of the coupled motion, in [`JointId::all`] order,
/// flexion before abduction (see the module docs for the ranges).
fn coupled_plans() -> Vec<DofPlan> {
    let plan = |joint, dof, (lo, hi), positive, up, down| DofPlan {
        joint,
        dof,
        lo,
        hi,
        positive,
        up,
        down,
    };
    use Dof::{Abduction, Flexion};
    let mut v = vec![
        // Extension limited to 36° so that its radial share (0.4 × 36 = 14.4°) stays within 15°.
        plan(
            JointId::Wrist,
            Flexion,
            (-36.0, 50.0),
            0.5,
            (25.0, 50.0),
            (-20.0, -36.0),
        ),
        plan(
            JointId::Wrist,
            Abduction,
            (-25.0, 15.0),
            0.5,
            (4.0, 10.0),
            (-6.0, -15.0),
        ),
        plan(
            JointId::ThumbTm,
            Flexion,
            (-20.0, 30.0),
            0.55,
            (12.0, 30.0),
            (-8.0, -20.0),
        ),
        plan(
            JointId::ThumbTm,
            Abduction,
            (-20.0, 25.0),
            0.55,
            (10.0, 25.0),
            (-8.0, -20.0),
        ),
        plan(
            JointId::ThumbMcp,
            Flexion,
            (-10.0, 40.0),
            0.85,
            (20.0, 40.0),
            (-4.0, -10.0),
        ),
        plan(
            JointId::ThumbIp,
            Flexion,
            (-10.0, 70.0),
            0.85,
            (30.0, 70.0),
            (-4.0, -10.0),
        ),
    ];
    let mcp = [85.0, 90.0, 85.0, 80.0];
    let pip = [95.0, 100.0, 100.0, 95.0];
    for (k, f) in Finger::ALL.into_iter().enumerate() {
        let (m, p) = (mcp[k], pip[k]);
        v.push(plan(
            JointId::Mcp(f),
            Flexion,
            (-10.0, m),
            0.85,
            (0.45 * m, m),
            (-4.0, -10.0),
        ));
        v.push(plan(
            JointId::Mcp(f),
            Abduction,
            (-15.0, 15.0),
            0.5,
            (6.0, 15.0),
            (-6.0, -15.0),
        ));
        v.push(plan(
            JointId::Pip(f),
            Flexion,
            (-10.0, p),
            0.85,
            (0.45 * p, p),
            (-4.0, -10.0),
        ));
        // On top of half the PIP's flexion.
        v.push(plan(
            JointId::Dip(f),
            Flexion,
            (-10.0, 70.0),
            0.7,
            (8.0, 20.0),
            (-3.0, -8.0),
        ));
    }
    v
}

/// The times at which a degree of freedom's range is checked: the
/// [`grid_times`] and then the midpoint of every excursion inside [0, `end`].
fn check_times(excursions: &[Excursion], end: f64) -> Vec<f64> {
    let mut times = grid_times(end);
    times.extend(
        excursions
            .iter()
            .map(|e| 0.5 * (e.start_s + e.end_s))
            .filter(|t| *t >= 0.0 && *t <= end),
    );
    times
}

/// Every 10 ms over [0, `end`] (at most 100 001 times), in order.
fn grid_times(end: f64) -> Vec<f64> {
    let mut times = vec![0.0];
    if end.is_finite() && end > 0.0 {
        let n = ((end / 0.01).ceil() as usize).clamp(1, 100_000);
        times.extend((1..=n).map(|i| end * i as f64 / n as f64));
    }
    times
}

/// Clamps the peaks of `own`, in order, so that their sum with `carried`
/// stays in [lo, hi] at every [`check_times`] time: each peak is clamped to
/// what the excursions before it (and `carried`, assumed in range) leave.
fn fit_in_range(own: &mut [Excursion], carried: &[Excursion], lo: f64, hi: f64, end: f64) {
    let all: Vec<Excursion> = carried.iter().chain(own.iter()).copied().collect();
    let times = check_times(&all, end);
    let mut placed: Vec<Excursion> = carried.to_vec();
    for e in own.iter_mut() {
        let shape = Excursion {
            peak_deg: 1.0,
            ..*e
        };
        let (mut p_lo, mut p_hi) = (f64::NEG_INFINITY, f64::INFINITY);
        for &t in &times {
            let w = shape.at(t);
            if w <= 1e-9 {
                continue;
            }
            let rest: f64 = placed.iter().map(|x| x.at(t)).sum();
            p_lo = p_lo.max((lo - rest) / w);
            p_hi = p_hi.min((hi - rest) / w);
        }
        e.peak_deg = if p_lo <= p_hi {
            e.peak_deg.clamp(p_lo, p_hi)
        } else {
            0.0
        };
        placed.push(*e);
    }
}

/// How much [`HandMotion::varied`] changes a motion from one performance to the next.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionVariation {
    /// Largest relative change of an excursion's peak: 0.15 lets a 90° flexion
    /// reach anywhere from 76.5° to 103.5°.
    pub amplitude: f64,
    /// Largest shift of a start or end time, as a fraction of the shorter
    /// interval to the neighbouring knots (below 0.5).
    pub timing: f64,
}

impl MotionVariation {
    /// No variation: the motion as written.
    pub fn none() -> Self {
        Self {
            amplitude: 0.0,
            timing: 0.0,
        }
    }
}

/// Settings of one simulated trial.
#[derive(Debug, Clone, PartialEq)]
pub struct SimOptions {
    /// Duration, s (default 15).
    pub duration_s: f64,
    /// Sampling rate, Hz (default 100).
    pub rate_hz: f64,
    /// Random noise amplitude on every marker coordinate, mm (default 1).
    pub noise_mm: f64,
    /// How the noise is drawn (default [`NoiseModel::Half`]).
    pub noise_model: NoiseModel,
    /// Amplitude of the dorsum markers' systematic displacement, mm (default 1).
    pub artifact_mm: f64,
    /// Seed of the noise.
    pub seed: u64,
    /// The articulated motion.
    pub motion: HandMotion,
}

impl Default for SimOptions {
    fn default() -> Self {
        Self {
            duration_s: NOMINAL_DURATION_S,
            rate_hz: 100.0,
            noise_mm: 1.0,
            noise_model: NoiseModel::Half,
            artifact_mm: 1.0,
            seed: DEFAULT_SEED,
            motion: HandMotion::standard(),
        }
    }
}

impl SimOptions {
    /// Number of frames: duration × rate, rounded.
    pub fn n_frames(&self) -> usize {
        (self.duration_s * self.rate_hz).round().max(0.0) as usize
    }
}

/// The true angles of one joint, degrees, one value per frame.
#[derive(Debug, Clone, PartialEq)]
pub struct JointAngles {
    /// The joint.
    pub joint: JointId,
    /// Flexion in every frame, degrees.
    pub flexion_deg: Vec<f64>,
    /// Abduction in every frame (2-DoF joints), degrees.
    pub abduction_deg: Option<Vec<f64>>,
}

/// A simulated trial and its truth.
#[derive(Debug, Clone, PartialEq)]
pub struct SimTrial {
    /// The markers (protocol labels, mm, `first_frame` 1), with noise and artefact.
    pub markers: MarkerData,
    /// The model at frame 0, in the schema the calibration writes.
    pub truth: ModelJson,
    /// The simulated angles of every joint, in [`JointId::all`] order.
    pub true_angles: Vec<JointAngles>,
}

impl SimTrial {
    /// The true angles as CSV text (see the module docs for the columns).
    pub fn angles_csv(&self) -> String {
        let mut out = String::from("frame,time");
        for a in &self.true_angles {
            let _ = write!(out, ",{}.flexion", a.joint);
        }
        for a in self
            .true_angles
            .iter()
            .filter(|a| a.abduction_deg.is_some())
        {
            let _ = write!(out, ",{}.abduction", a.joint);
        }
        out.push('\n');
        for f in 0..self.markers.n_frames() {
            let _ = write!(out, "{f},{:.6}", self.markers.time_of(f));
            for a in &self.true_angles {
                let _ = write!(out, ",{:.6}", a.flexion_deg[f]);
            }
            for v in self
                .true_angles
                .iter()
                .filter_map(|a| a.abduction_deg.as_ref())
            {
                let _ = write!(out, ",{:.6}", v[f]);
            }
            out.push('\n');
        }
        out
    }
}

/// Random noise of one model and amplitude.
struct Noise {
    model: NoiseModel,
    amplitude: f64,
    rng: ChaCha8Rng,
    spare: Option<f64>,
}

impl Noise {
    fn draw(&mut self) -> f64 {
        let a = self.amplitude;
        match self.model {
            NoiseModel::Half => a * (self.rng.random::<f64>() - 0.5),
            NoiseModel::Full => a * (2.0 * self.rng.random::<f64>() - 1.0),
            NoiseModel::Gauss => {
                if let Some(s) = self.spare.take() {
                    return a * s;
                }
                // Box–Muller: two independent normals from two uniforms.
                let u1 = 1.0 - self.rng.random::<f64>();
                let u2 = self.rng.random::<f64>();
                let r = (-2.0 * u1.ln()).sqrt();
                let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
                self.spare = Some(r * s);
                a * r * c
            }
        }
    }
}

fn request(message: String) -> Error {
    Error::new(ErrorKind::Request, message)
}

fn xyz(p: &Point3<f64>) -> [f64; 3] {
    [p.x, p.y, p.z]
}

fn vec3(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

fn frame_json(origin: &Point3<f64>, r: &Matrix3<f64>) -> FrameJson {
    FrameJson {
        origin: xyz(origin),
        x: vec3(&r.column(0).into_owned()),
        y: vec3(&r.column(1).into_owned()),
        z: vec3(&r.column(2).into_owned()),
    }
}

/// Simulates one trial of `hand` moving per `opts.motion`, with markers labelled per `protocol`.
///
/// # Errors
/// [`ErrorKind::Request`] for settings that give no frames or non-finite
/// values, a protocol for the other hand, a protocol segment with more
/// markers than the hand's layout, or a protocol the truth cannot be given
/// for (a segment left out, or fewer markers than [`min_markers`] where the
/// hand has that many), every such segment named; [`ErrorKind::Fit`] if a segment's markers
/// cannot define a technical frame (never for the built-in hand).
pub fn simulate(
    hand: &VirtualHand,
    opts: &SimOptions,
    protocol: &Protocol,
) -> Result<SimTrial, Error> {
    let finite = [
        opts.duration_s,
        opts.rate_hz,
        opts.noise_mm,
        opts.artifact_mm,
    ];
    if finite.iter().any(|v| !v.is_finite())
        || opts.duration_s <= 0.0
        || opts.rate_hz <= 0.0
        || opts.noise_mm < 0.0
    {
        return Err(request(format!(
            "virtual hand: duration ({} s) and rate ({} Hz) must be positive and finite, the noise ({} mm) finite and not negative, the artefact ({} mm) finite",
            opts.duration_s, opts.rate_hz, opts.noise_mm, opts.artifact_mm
        )));
    }
    let n = opts.n_frames();
    if n == 0 {
        return Err(request(format!(
            "virtual hand: {} s at {} Hz gives no frames",
            opts.duration_s, opts.rate_hz
        )));
    }
    if !(opts.motion.nominal_duration_s.is_finite() && opts.motion.nominal_duration_s > 0.0) {
        return Err(request(
            "virtual hand: the motion's nominal duration must be positive".into(),
        ));
    }
    if protocol.side != hand.side {
        return Err(request(format!(
            "virtual hand: protocol {:?} is placed on the {:?} hand but the hand is {:?}",
            protocol.name, protocol.side, hand.side
        )));
    }
    let segments = SegmentId::all();
    let mut layout: Vec<Placed> = Vec::new();
    let mut faults = Vec::new();
    for &seg in &segments {
        let labels = protocol.labels(seg);
        let rest = hand.markers.get(&seg).cloned().unwrap_or_default();
        let need = min_markers(seg).min(rest.len());
        if labels.len() > rest.len() {
            faults.push(format!(
                "puts {} markers on {seg}; the virtual hand has {} there",
                labels.len(),
                rest.len()
            ));
        } else if labels.is_empty() && need > 0 {
            faults.push(format!("leaves out {seg}; the truth needs every segment"));
        } else if labels.len() < need {
            faults.push(format!(
                "puts {} markers on {seg}; the truth's technical frame there needs {need}",
                labels.len()
            ));
        } else {
            let rest = rest[..labels.len()].to_vec();
            layout.push(Placed { seg, labels, rest });
        }
    }
    match faults.as_slice() {
        [] => {}
        [one] => {
            return Err(request(format!(
                "virtual hand: protocol {:?} {one}",
                protocol.name
            )));
        }
        many => {
            return Err(request(format!(
                "virtual hand: protocol {:?}:\n  {}",
                protocol.name,
                many.join("\n  ")
            )));
        }
    }
    let seg_index = |s: SegmentId| segments.iter().position(|x| *x == s).unwrap_or(0);

    // The angles of every frame.
    let to_nominal = opts.motion.nominal_duration_s / opts.duration_s;
    let times: Vec<f64> = (0..n).map(|j| j as f64 / opts.rate_hz).collect();
    let true_angles: Vec<JointAngles> = JointId::all()
        .into_iter()
        .map(|joint| {
            let series = |dof| {
                times
                    .iter()
                    .map(|t| opts.motion.angle_deg(joint, dof, t * to_nominal))
                    .collect::<Vec<f64>>()
            };
            JointAngles {
                joint,
                flexion_deg: series(Dof::Flexion),
                abduction_deg: (joint.dof() == 2).then(|| series(Dof::Abduction)),
            }
        })
        .collect();
    let little = JointId::Mcp(Finger::Little);
    let little_max = opts.motion.range_deg(little, Dof::Flexion).1;
    let little_flexion = &true_angles[JointId::all()
        .iter()
        .position(|j| *j == little)
        .unwrap_or(0)]
    .flexion_deg;

    // Every segment's pose in every frame: lab from hand frame at rest.
    let wrist = hand
        .joints
        .get(&JointId::Wrist)
        .map_or(Point3::origin(), |g| g.center);
    let pivot = hand.lab_from_hand * wrist;
    let geometry: Vec<&JointGeometry> = true_angles
        .iter()
        .map(|a| {
            hand.joints
                .get(&a.joint)
                .ok_or_else(|| request(format!("virtual hand: joint {} is missing", a.joint)))
        })
        .collect::<Result<_, _>>()?;
    let pose_at = |j: usize| {
        let mut pose = vec![Isometry3::identity(); segments.len()];
        pose[seg_index(SegmentId::Forearm)] =
            hand.lab_motion.at(times[j] / opts.duration_s, &pivot) * hand.lab_from_hand;
        for (a, g) in true_angles.iter().zip(&geometry) {
            let mut r = UnitQuaternion::from_axis_angle(&g.flexion, a.flexion_deg[j].to_radians());
            if let (Some(axis), Some(abd)) = (g.abduction, &a.abduction_deg) {
                let r_abd = UnitQuaternion::from_axis_angle(&axis, abd[j].to_radians());
                r = match g.parent_axis {
                    // Abduction fixed in the parent, flexion carried by the child.
                    Dof::Abduction => r_abd * r,
                    // Flexion fixed in the parent, abduction carried by the child.
                    Dof::Flexion => r * r_abd,
                };
            }
            let parent = pose[seg_index(a.joint.parent())];
            pose[seg_index(a.joint.child())] = parent * Isometry3::rotation_wrt_point(r, g.center);
        }
        pose
    };

    // Left hands: positions mirrored x → −x, axes as pseudo-vectors (−M a).
    let left = hand.side == Side::Left;
    let mirror_point = |p: Point3<f64>| if left { Point3::new(-p.x, p.y, p.z) } else { p };
    let mirror_axis = |v: Vector3<f64>| {
        if left {
            Vector3::new(v.x, -v.y, -v.z)
        } else {
            v
        }
    };

    // Clean markers plus the dorsum artefact, [marker][frame].
    let n_markers: usize = layout.iter().map(|p| p.labels.len()).sum();
    let mut points: Vec<Vec<Option<Point3<f64>>>> =
        (0..n_markers).map(|_| Vec::with_capacity(n)).collect();
    for (j, little_deg) in little_flexion.iter().enumerate() {
        let pose = pose_at(j);
        let s = if little_max > 0.0 {
            (little_deg / little_max).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let s = hand.artifact_shape.factor(s);
        let mut m = 0;
        for Placed { seg, rest, .. } in &layout {
            let p = pose[seg_index(*seg)];
            let shift = if *seg == SegmentId::Dorsum {
                p.rotation * hand.artifact_direction.into_inner() * (opts.artifact_mm * s)
            } else {
                Vector3::zeros()
            };
            for q in rest {
                points[m].push(Some(mirror_point(p * q + shift)));
                m += 1;
            }
        }
    }

    // The truth at frame 0, from the clean poses (no artefact, no noise).
    let pose0 = pose_at(0);
    let frame0 = Frame0 {
        pose: &pose0,
        seg_index: &seg_index,
        mirror_point: &mirror_point,
        mirror_axis: &mirror_axis,
    };
    let truth = truth(hand, protocol, &layout, &frame0)?;

    // Noise, marker by marker and frame by frame.
    let mut noise = Noise {
        model: opts.noise_model,
        amplitude: opts.noise_mm,
        rng: ChaCha8Rng::seed_from_u64(opts.seed),
        spare: None,
    };
    for p in points.iter_mut().flatten().flatten() {
        let d = Vector3::new(noise.draw(), noise.draw(), noise.draw());
        *p += d;
    }

    let markers = MarkerData {
        source: format!("virtual hand ({:?}, seed {})", hand.side, opts.seed).to_lowercase(),
        labels: layout
            .iter()
            .flat_map(|p| p.labels.iter().cloned())
            .collect(),
        rate_hz: opts.rate_hz,
        first_frame: 1,
        declared_units: Units::Millimetres,
        points,
        warnings: Vec::new(),
        format: FileFormat::Trc,
        software: Some(format!(
            "handkin {} virtual hand",
            env!("CARGO_PKG_VERSION")
        )),
    };
    Ok(SimTrial {
        markers,
        truth,
        true_angles,
    })
}

/// One segment's markers: its labels and their positions at rest, hand frame.
struct Placed {
    seg: SegmentId,
    labels: Vec<String>,
    rest: Vec<Point3<f64>>,
}

/// The poses of frame 0 and the mirror, for the truth.
struct Frame0<'a> {
    pose: &'a [Isometry3<f64>],
    seg_index: &'a dyn Fn(SegmentId) -> usize,
    mirror_point: &'a dyn Fn(Point3<f64>) -> Point3<f64>,
    mirror_axis: &'a dyn Fn(Vector3<f64>) -> Vector3<f64>,
}

impl Frame0<'_> {
    /// A point fixed in `seg`, given at rest in the hand frame, in the lab.
    fn point(&self, seg: SegmentId, p: &Point3<f64>) -> Point3<f64> {
        (self.mirror_point)(self.pose[(self.seg_index)(seg)] * p)
    }

    /// An axis fixed in `seg`, given at rest in the hand frame, in the lab.
    fn axis(&self, seg: SegmentId, a: &Unit<Vector3<f64>>) -> Unit<Vector3<f64>> {
        unit((self.mirror_axis)(
            self.pose[(self.seg_index)(seg)].rotation * a.into_inner(),
        ))
    }
}

/// The model file of the truth at frame 0.
fn truth(
    hand: &VirtualHand,
    protocol: &Protocol,
    layout: &[Placed],
    f0: &Frame0<'_>,
) -> Result<ModelJson, Error> {
    let rest_lab: BTreeMap<SegmentId, Vec<Point3<f64>>> = layout
        .iter()
        .map(|p| (p.seg, p.rest.iter().map(|q| f0.point(p.seg, q)).collect()))
        .collect();

    // Technical frames.
    let mut tcs: BTreeMap<SegmentId, Isometry3<f64>> = BTreeMap::new();
    for (seg, pts) in &rest_lab {
        if pts.len() < 3 {
            continue;
        }
        let frame = principal_frame(pts)
            .map_err(|e| Error::fit(format!("virtual hand: segment {seg}"), e))?;
        let frame = if *seg == SegmentId::Forearm {
            let mid = Point3::from((pts[0].coords + pts[1].coords) / 2.0);
            Isometry3::from_parts(Translation3::from(mid.coords), frame.rotation)
        } else {
            frame
        };
        tcs.insert(*seg, frame);
    }
    let frame_of = |seg: SegmentId| {
        tcs.get(&seg).copied().ok_or_else(|| {
            request(format!(
                "virtual hand: segment {seg} has no technical frame (fewer than three markers)"
            ))
        })
    };

    let mut joints = BTreeMap::new();
    for j in JointId::all() {
        let g = hand
            .joints
            .get(&j)
            .ok_or_else(|| request(format!("virtual hand: joint {j} is missing")))?;
        let parent = frame_of(j.parent())?;
        let center = f0.point(j.parent(), &g.center);
        // The axis fixed in the parent is seen from the parent, the other from
        // the child (at frame 0 both segments give the same lab directions).
        let (flexion_seg, abduction_seg) = match g.parent_axis {
            Dof::Abduction => (j.child(), j.parent()),
            Dof::Flexion => (j.parent(), j.child()),
        };
        let flexion = f0.axis(flexion_seg, &g.flexion);
        let abduction = g.abduction.map(|a| f0.axis(abduction_seg, &a));
        let y = match (abduction, hand.far_end(j.child())) {
            // Made orthogonal to the flexion axis when the axes are not (a tilted TM).
            (Some(a), _) if a.dot(&flexion).abs() > 1e-12 => {
                unit(a.into_inner() - flexion.into_inner() * a.dot(&flexion))
            }
            (Some(a), _) => a,
            (None, Some(end)) => {
                let d = f0.point(j.child(), &end) - center;
                unit(d - flexion.into_inner() * flexion.dot(&d))
            }
            (None, None) => {
                return Err(request(format!(
                    "virtual hand: segment {} has no far end",
                    j.child()
                )));
            }
        };
        let z = flexion.cross(&y);
        let in_parent =
            |a: &Unit<Vector3<f64>>| vec3(&(parent.rotation.inverse() * a.into_inner()));
        joints.insert(
            j.id(),
            JointJson {
                center: xyz(&center),
                axes: AxesJson {
                    flexion: vec3(&flexion),
                    abduction: abduction.map(|a| vec3(&a)),
                },
                parent: j.parent().id(),
                child: j.child().id(),
                center_in_parent: xyz(&parent.inverse_transform_point(&center)),
                axes_in_parent: AxesJson {
                    flexion: in_parent(&flexion),
                    abduction: abduction.as_ref().map(in_parent),
                },
                functional_frame: Some(FrameJson {
                    origin: xyz(&center),
                    x: vec3(&flexion),
                    y: vec3(&y),
                    z: vec3(&z),
                }),
                // The truth's own convention, so that `angles` splits a
                // 2-DoF joint of the truth in its true order.
                quality: abduction.is_some().then(|| {
                    serde_json::json!([{
                        "fit": "truth",
                        "fixed_in_parent": match g.parent_axis {
                            Dof::Flexion => "flexion",
                            Dof::Abduction => "abduction",
                        },
                    }])
                }),
                confidence: None,
                rom_check: Vec::new(),
                determined: None,
            },
        );
    }

    let mut segments = BTreeMap::new();
    for (seg, pts) in &rest_lab {
        let labels = protocol.labels(*seg);
        let json = match tcs.get(seg) {
            Some(frame) => SegmentJson {
                markers: labels
                    .into_iter()
                    .zip(pts.iter().map(|p| xyz(&frame.inverse_transform_point(p))))
                    .collect(),
                lab_from_segment: Some(frame_json(
                    &Point3::from(frame.translation.vector),
                    frame.rotation.to_rotation_matrix().matrix(),
                )),
            },
            None => {
                // One marker: given in the parent's technical frame.
                let parent = JointId::with_child(*seg)
                    .map(|j| j.parent())
                    .ok_or_else(|| request(format!("virtual hand: segment {seg} has no parent")))?;
                let frame = frame_of(parent)?;
                SegmentJson {
                    markers: labels
                        .into_iter()
                        .zip(pts.iter().map(|p| xyz(&frame.inverse_transform_point(p))))
                        .collect(),
                    lab_from_segment: None,
                }
            }
        };
        segments.insert(seg.id(), json);
    }

    Ok(ModelJson {
        handkin_version: env!("CARGO_PKG_VERSION").to_string(),
        side: hand.side,
        method: "truth".to_string(),
        protocol: protocol.name.clone(),
        reference_frame: 0,
        segments,
        joints,
        bootstrap: None,
        warnings: Vec::new(),
        chain: None,
        zero: None,
    })
}
