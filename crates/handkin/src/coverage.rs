//! Are the confidence regions honest? The coverage of the bootstrap's 95%
//! regions ([`crate::uncertainty`]) over simulated trials of the virtual hand,
//! joint by joint.
//!
//! Trial `k` is the virtual hand simulated with the noise seed `sim.seed + k`,
//! calibrated with the bootstrap on; for every joint the check is whether the
//! simulator's true centre lies in the centre's ellipsoid and the true axes
//! in their cones. A region is honest when the truth falls inside it in
//! about 95% of trials; the issue asks for 90–99%. A region that covers far
//! less is too small for the error actually made, usually because the error
//! is a bias that the bootstrap cannot see (it resamples this trial's frames,
//! and a bias is the same in all of them).
//!
//! [`coverage`] varies only the noise seed, on one hand, one marker
//! placement, one motion and one artefact: regions tuned there need not hold
//! on a hand we did not build. [`coverage_varied`] varies what labs vary.
//!
//! # Varied trials ([`coverage_varied`], issue 15)
//! Trial `k` of a [`SeedSet`] has the seed `t = base + k`: base 0 for
//! [`SeedSet::Tune`], 1 000 000 for [`SeedSet::HeldOut`], and at most
//! [`SeedSet::SPAN`] trials a run, so the two sets share no seed. Tune a
//! change on the first; report it on the second. From `t`:
//! - **subject geometry and marker placement**: [`VirtualHand::subject`]`(t)`
//!   (its own seeded stream: hand length and breadth, every flexion axis
//!   turned by up to 3°, every marker moved by up to ±1.5 mm per coordinate,
//!   each 2-DoF joint's convention, and half the subjects' TM axes 70–90°
//!   apart; see [`crate::virtual_hand`], "Varied subjects");
//! - **motion**: [`HandMotion::coupled`]`(t)`: every DoF moving through the
//!   whole trial, the wrist's deviation coupled to its flexion (the
//!   dart-thrower's motion) and the DIPs to the PIPs;
//! - then, in this order, from ChaCha8 seeded with `t ^ 0x434F5652`
//!   ("COVR"):
//!   - **artefact amplitude** uniform in [0, 2] mm ([`VARIED_ARTIFACT_MM`]);
//!   - **artefact shape** [`ArtifactShape::Sinusoid`] with probability ½,
//!     else [`ArtifactShape::Ramp`];
//!   - **noise amplitude** uniform in [0.5, 1.5] mm ([`VARIED_NOISE_MM`]);
//!   - **noise model** [`NoiseModel::Half`], [`NoiseModel::Full`] or
//!     [`NoiseModel::Gauss`] with probability ⅓ each. The amplitude `a` means
//!     what it means for that model, so the standard deviation per coordinate
//!     ranges from 0.14 mm (half, 0.5 mm) to 1.5 mm (gauss, 1.5 mm);
//!   - **side**: a left hand ([`VirtualHand::mirrored`], calibrated with the
//!     protocol placed on the left) with probability ½, when
//!     [`VariedSettings::left_hands`] is on (the default); the draw is made
//!     either way, so turning left hands off changes nothing else;
//!   - **the noise seed**, one 64-bit draw.
//!
//! The calibration's base seed is `splitmix64(cal.seed ^ t)`, so that the
//! trials' bootstraps are independent too. Every draw is recorded in the
//! trial's [`TrialDraw`]; the same settings give the same trials, bit for
//! bit, whatever the threads. A trial that fails to simulate or calibrate
//! is an error naming its set, index and seed: nothing is dropped.
//!
//! The result ([`VariedCoverage`]) gives, per joint class (wrist, thumb TM,
//! thumb MCP, thumb IP, finger MCP, PIP, DIP) and per quantity (centre,
//! flexion axis, abduction axis), the share of regions that held the truth
//! with its counts (an estimate that came without a region counts as a
//! miss, and is counted in a column of its own; the per-joint table, as in
//! [`coverage`], counts only the regions given), the median region size
//! beside it (the ellipsoid's largest semi-axis in mm, or the cone's
//! half-angle in degrees), and the median and RMS error; the same over all centres, all axes and all
//! regions; issue 15's targets ([`VariedCoverage::targets`]: at least 90%
//! overall and 80% per class, a median largest centre semi-axis of at most
//! 4 mm and a median cone of at most 6°) with whether each is met; the
//! coverage split by each draw ([`VariedCoverage::by_draw`]); the joint-by-
//! joint table of [`coverage`]; and every trial's draws.
//!
//! # Example
//! ```no_run
//! use handkin::calibrate::CalibrationOptions;
//! use handkin::coverage::coverage;
//! use handkin::protocol::Protocol;
//! use handkin::virtual_hand::{SimOptions, VirtualHand};
//!
//! let cal = CalibrationOptions { bootstrap: 50, ..CalibrationOptions::default() };
//! let hand = VirtualHand::adult_male_right();
//! let protocol = Protocol::paper42(handkin::model::Side::Right);
//! let c = coverage(&hand, &protocol, &SimOptions::default(), &cal, 100)?;
//! for j in &c.joints {
//!     println!("{}: centre {:.0}%", j.joint, 100.0 * j.center.rate());
//! }
//! # Ok::<(), handkin::Error>(())
//! ```
//!
//! And over varied hands, on the held-out seeds:
//! ```no_run
//! use handkin::calibrate::CalibrationOptions;
//! use handkin::coverage::{SeedSet, VariedSettings, coverage_varied};
//! use handkin::protocol::Protocol;
//!
//! let cal = CalibrationOptions { bootstrap: 30, ..CalibrationOptions::default() };
//! let protocol = Protocol::paper42(handkin::model::Side::Right);
//! let c = coverage_varied(&protocol, &cal, &VariedSettings::new(SeedSet::HeldOut, 100))?;
//! for t in c.targets() {
//!     println!("{}: {:.3} ({})", t.what, t.value, if t.pass { "met" } else { "missed" });
//! }
//! print!("{}", c.markdown());
//! # Ok::<(), handkin::Error>(())
//! ```

use nalgebra::{Point3, Unit, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::calibrate::{CalibrationOptions, calibrate};
use crate::error::{Error, ErrorKind};
use crate::experiments::chain_compare::Class;
pub use crate::model::Quantity;
use crate::model::{JointId, JointJson, ModelJson, Side};
use crate::protocol::Protocol;
use crate::seed::splitmix64;
use crate::sim::NoiseModel;
use crate::uncertainty::MIN_REPLICATES;
use crate::virtual_hand::{ArtifactShape, HandMotion, SimOptions, VirtualHand, simulate};

/// How often the truth fell inside one kind of region.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Count {
    /// Trials whose region held the truth.
    pub inside: usize,
    /// Trials that gave a region.
    pub trials: usize,
}

impl Count {
    /// The share of trials whose region held the truth (NaN with none).
    pub fn rate(&self) -> f64 {
        self.inside as f64 / self.trials as f64
    }

    fn add(&mut self, inside: Option<bool>) {
        if let Some(i) = inside {
            self.trials += 1;
            self.inside += usize::from(i);
        }
    }
}

/// The coverage of one joint's regions, with the errors they had to cover.
#[derive(Debug, Clone, PartialEq)]
pub struct JointCoverage {
    /// The joint's id.
    pub joint: String,
    /// The centre's ellipsoid.
    pub center: Count,
    /// The flexion axis's cone.
    pub flexion: Count,
    /// The abduction axis's cone (2-DoF joints).
    pub abduction: Count,
    /// RMS over the trials of the centre's error, mm.
    pub center_rms_error_mm: f64,
    /// RMS over the trials of the ellipsoid's largest semi-axis, mm.
    pub center_rms_semi_axis_mm: f64,
    /// RMS over the trials of the flexion axis's error, degrees.
    pub flexion_rms_error_deg: f64,
    /// RMS over the trials of the flexion cone's half-angle, degrees.
    pub flexion_rms_half_angle_deg: f64,
}

/// The coverage over all trials.
#[derive(Debug, Clone, PartialEq)]
pub struct Coverage {
    /// Trials run.
    pub trials: usize,
    /// One entry per joint, in [`JointId::all`] order.
    pub joints: Vec<JointCoverage>,
}

fn point(a: &[f64; 3]) -> Point3<f64> {
    Point3::new(a[0], a[1], a[2])
}

fn vector(a: &[f64; 3]) -> Vector3<f64> {
    Vector3::new(a[0], a[1], a[2])
}

fn angle_deg(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    vector(a)
        .normalize()
        .dot(&vector(b).normalize())
        .abs()
        .min(1.0)
        .acos()
        .to_degrees()
}

/// Whether each region of `est` holds `truth`: (centre, flexion, abduction).
fn inside(est: &JointJson, truth: &JointJson) -> (Option<bool>, Option<bool>, Option<bool>) {
    let Some(conf) = &est.confidence else {
        return (None, None, None);
    };
    let center = conf
        .center
        .as_ref()
        .map(|e| e.contains(&point(&est.center), &point(&truth.center)));
    let flexion = conf.flexion.as_ref().map(|c| {
        c.contains(
            &Unit::new_normalize(vector(&est.axes.flexion)),
            &vector(&truth.axes.flexion),
        )
    });
    let abduction = match (&conf.abduction, est.axes.abduction, truth.axes.abduction) {
        (Some(c), Some(a), Some(t)) => {
            Some(c.contains(&Unit::new_normalize(vector(&a)), &vector(&t)))
        }
        _ => None,
    };
    (center, flexion, abduction)
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

/// Runs `trials` simulated trials (see the module docs) and counts, joint by
/// joint, how often each 95% region held the truth.
///
/// # Errors
/// [`ErrorKind::Request`] when `cal.bootstrap` is 0 or `trials` is 0; a
/// simulation or calibration that fails is an error naming its seed, since
/// simulated data that cannot be calibrated is a bug to see.
pub fn coverage(
    hand: &VirtualHand,
    protocol: &Protocol,
    sim: &SimOptions,
    cal: &CalibrationOptions,
    trials: usize,
) -> Result<Coverage, Error> {
    if cal.bootstrap == 0 || trials == 0 {
        return Err(Error::new(
            ErrorKind::Request,
            format!(
                "coverage needs a bootstrap and trials (got {} replicates, {trials} trials)",
                cal.bootstrap
            ),
        ));
    }
    let results: Vec<Vec<JointSample>> = (0..trials as u64)
        .into_par_iter()
        .map(|k| {
            let seed = sim.seed.wrapping_add(k);
            let opts = SimOptions {
                seed,
                ..sim.clone()
            };
            let trial = simulate(hand, &opts, protocol)?;
            let model = calibrate(&trial.markers, protocol, cal)
                .map_err(|e| Error::new(e.kind(), format!("sim-seed-{seed}: {e}")))?;
            Ok(measure(&model, &trial.truth))
        })
        .collect::<Result<_, Error>>()?;
    Ok(Coverage {
        trials,
        joints: joint_table(results.iter().map(Vec::as_slice)),
    })
}

/// What one region of one joint in one trial gave.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Whether the region held the truth; `None` when the calibration gave no region.
    pub inside: Option<bool>,
    /// The estimate's error: mm for a centre, degrees (between the lines) for an axis.
    pub error: f64,
    /// The region's size: the ellipsoid's largest semi-axis (mm) or the cone's
    /// half-angle (degrees); `None` without a region.
    pub width: Option<f64>,
}

/// One joint of one trial: its centre and axes against the truth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointSample {
    /// The joint.
    pub joint: JointId,
    /// The centre and its ellipsoid.
    pub center: Sample,
    /// The flexion axis and its cone.
    pub flexion: Sample,
    /// The abduction axis and its cone, when both the estimate and the truth have one.
    pub abduction: Option<Sample>,
}

impl JointSample {
    /// The sample of one quantity, if the joint has it.
    pub fn get(&self, q: Quantity) -> Option<&Sample> {
        match q {
            Quantity::Center => Some(&self.center),
            Quantity::Flexion => Some(&self.flexion),
            Quantity::Abduction => self.abduction.as_ref(),
        }
    }
}

/// Every joint present in both `model` and `truth`, in [`JointId::all`] order.
fn measure(model: &ModelJson, truth: &ModelJson) -> Vec<JointSample> {
    let mut out = Vec::new();
    for j in JointId::all() {
        let id = j.id();
        let (Some(est), Some(tr)) = (model.joints.get(&id), truth.joints.get(&id)) else {
            continue;
        };
        let (c, f, a) = inside(est, tr);
        let conf = est.confidence.as_ref();
        let center = Sample {
            inside: c,
            error: (point(&est.center) - point(&tr.center)).norm(),
            width: conf
                .and_then(|k| k.center.as_ref())
                .map(|e| e.semi_axes_mm[0]),
        };
        let flexion = Sample {
            inside: f,
            error: angle_deg(&est.axes.flexion, &tr.axes.flexion),
            width: conf
                .and_then(|k| k.flexion.as_ref())
                .map(|c| c.half_angle_deg),
        };
        let abduction = match (est.axes.abduction, tr.axes.abduction) {
            (Some(ea), Some(ta)) => Some(Sample {
                inside: a,
                error: angle_deg(&ea, &ta),
                width: conf
                    .and_then(|k| k.abduction.as_ref())
                    .map(|c| c.half_angle_deg),
            }),
            _ => None,
        };
        out.push(JointSample {
            joint: j,
            center,
            flexion,
            abduction,
        });
    }
    out
}

/// The joint-by-joint table over trials.
fn joint_table<'a>(trials: impl Iterator<Item = &'a [JointSample]> + Clone) -> Vec<JointCoverage> {
    let mut joints = Vec::new();
    for j in JointId::all() {
        let mut jc = JointCoverage {
            joint: j.id(),
            center: Count::default(),
            flexion: Count::default(),
            abduction: Count::default(),
            center_rms_error_mm: 0.0,
            center_rms_semi_axis_mm: 0.0,
            flexion_rms_error_deg: 0.0,
            flexion_rms_half_angle_deg: 0.0,
        };
        let (mut ce, mut cs, mut fe, mut fs) = (vec![], vec![], vec![], vec![]);
        for s in trials.clone().flatten().filter(|s| s.joint == j) {
            jc.center.add(s.center.inside);
            jc.flexion.add(s.flexion.inside);
            jc.abduction.add(s.abduction.and_then(|a| a.inside));
            ce.push(s.center.error);
            fe.push(s.flexion.error);
            cs.extend(s.center.width);
            fs.extend(s.flexion.width);
        }
        jc.center_rms_error_mm = rms(&ce);
        jc.center_rms_semi_axis_mm = rms(&cs);
        jc.flexion_rms_error_deg = rms(&fe);
        jc.flexion_rms_half_angle_deg = rms(&fs);
        joints.push(jc);
    }
    joints
}

impl Coverage {
    /// All regions of all joints together: (inside, regions).
    pub fn overall(&self) -> Count {
        let mut c = Count::default();
        for j in &self.joints {
            for k in [j.center, j.flexion, j.abduction] {
                c.inside += k.inside;
                c.trials += k.trials;
            }
        }
        c
    }

    /// A Markdown table of the coverage, joint by joint.
    pub fn markdown(&self) -> String {
        use std::fmt::Write as _;
        let pct = |c: &Count| {
            if c.trials == 0 {
                "—".to_string()
            } else {
                format!("{:.0}% ({}/{})", 100.0 * c.rate(), c.inside, c.trials)
            }
        };
        let mut s = String::from(
            "| joint | centre in ellipsoid | flexion in cone | abduction in cone | centre RMS error (mm) | RMS largest semi-axis (mm) | flexion RMS error (°) | RMS cone half-angle (°) |\n|---|---|---|---|---|---|---|---|\n",
        );
        for j in &self.joints {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {:.2} | {:.2} | {:.2} | {:.2} |",
                j.joint,
                pct(&j.center),
                pct(&j.flexion),
                pct(&j.abduction),
                j.center_rms_error_mm,
                j.center_rms_semi_axis_mm,
                j.flexion_rms_error_deg,
                j.flexion_rms_half_angle_deg
            );
        }
        let o = self.overall();
        let _ = writeln!(s, "| **all regions** | {} | | | | | | |", pct(&o));
        s
    }
}

/// One of the two disjoint sets of trial seeds of [`coverage_varied`]: trial
/// `k` of a set has the seed `base + k`, and a run may have at most
/// [`SeedSet::SPAN`] trials, so the two sets never share a seed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum SeedSet {
    /// The seeds a change is tuned on: 0, 1, 2, …
    #[default]
    Tune,
    /// The seeds a change is judged on, never tuned on: 1 000 000, 1 000 001, …
    HeldOut,
}

impl SeedSet {
    /// Both sets, [`SeedSet::Tune`] first.
    pub const ALL: [SeedSet; 2] = [Self::Tune, Self::HeldOut];

    /// The most trials of one set: the distance between the two bases.
    pub const SPAN: usize = 1_000_000;

    /// The seed of the set's first trial.
    pub fn base(self) -> u64 {
        match self {
            Self::Tune => 0,
            Self::HeldOut => Self::SPAN as u64,
        }
    }

    /// The seed of trial `index` (0-based) of this set.
    pub fn seed(self, index: usize) -> u64 {
        self.base() + index as u64
    }

    /// The name used on the command line and in tables.
    pub fn name(self) -> &'static str {
        match self {
            Self::Tune => "tune",
            Self::HeldOut => "held-out",
        }
    }
}

impl std::fmt::Display for SeedSet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for SeedSet {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|m| m.name().eq_ignore_ascii_case(s))
            .ok_or_else(|| format!("unknown seed set {s:?} (expected tune or held-out)"))
    }
}

/// Range of a varied trial's dorsum artefact amplitude, mm (uniform).
pub const VARIED_ARTIFACT_MM: (f64, f64) = (0.0, 2.0);
/// Range of a varied trial's noise amplitude, mm (uniform).
pub const VARIED_NOISE_MM: (f64, f64) = (0.5, 1.5);
/// The noise models a varied trial draws from, each with probability ⅓.
pub const VARIED_NOISE_MODELS: [NoiseModel; 3] =
    [NoiseModel::Half, NoiseModel::Full, NoiseModel::Gauss];
/// Probability that a varied trial's artefact is [`ArtifactShape::Sinusoid`].
pub const VARIED_SINUSOID_P: f64 = 0.5;
/// Probability that a varied trial's hand is a left hand (when left hands are on).
pub const VARIED_LEFT_P: f64 = 0.5;
/// Mixed into a trial's seed for the draws of [`TrialDraw::draw`] ("COVR").
const VARIED_STREAM: u64 = 0x434F_5652;

/// What varies between the trials of [`coverage_varied`], and how many.
#[derive(Debug, Clone, PartialEq)]
pub struct VariedSettings {
    /// The set the trial seeds come from.
    pub seeds: SeedSet,
    /// Trials (at most [`SeedSet::SPAN`]).
    pub trials: usize,
    /// Duration of every trial, s (default 15, the motion's nominal length).
    pub duration_s: f64,
    /// Sampling rate, Hz (default 100).
    pub rate_hz: f64,
    /// Whether a trial may be a left hand (with probability [`VARIED_LEFT_P`]);
    /// default on.
    pub left_hands: bool,
}

impl VariedSettings {
    /// `trials` trials of `seeds`, 15 s at 100 Hz, left hands included.
    pub fn new(seeds: SeedSet, trials: usize) -> Self {
        Self {
            seeds,
            trials,
            duration_s: crate::virtual_hand::NOMINAL_DURATION_S,
            rate_hz: 100.0,
            left_hands: true,
        }
    }
}

/// What one trial of [`coverage_varied`] drew (see the module docs, "Varied
/// trials").
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrialDraw {
    /// The trial's index in its set.
    pub index: usize,
    /// The trial's seed: that of its subject, its motion and its draws.
    pub seed: u64,
    /// Which hand.
    pub side: Side,
    /// The subject's hand length, mm.
    pub hand_length_mm: f64,
    /// The subject's hand breadth, mm.
    pub hand_breadth_mm: f64,
    /// The angle between the subject's TM axes, degrees (90 or in [70, 90]).
    pub tm_axes_deg: f64,
    /// The dorsum artefact's amplitude, mm.
    pub artifact_mm: f64,
    /// The dorsum artefact's shape.
    pub artifact_shape: ArtifactShape,
    /// The noise amplitude, mm.
    pub noise_mm: f64,
    /// How the noise is drawn.
    pub noise_model: NoiseModel,
    /// The seed of the noise.
    pub noise_seed: u64,
    /// The base seed of the trial's calibration and bootstrap.
    pub calibration_seed: u64,
}

impl TrialDraw {
    /// The draws of trial `index` of `settings.seeds`, with `cal_seed` the
    /// base seed the calibration seeds are derived from. The same arguments
    /// give the same draw, bit for bit.
    pub fn draw(settings: &VariedSettings, index: usize, cal_seed: u64) -> TrialDraw {
        let seed = settings.seeds.seed(index);
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ VARIED_STREAM);
        let mut uniform = |(lo, hi): (f64, f64)| lo + (hi - lo) * rng.random::<f64>();
        let artifact_mm = uniform(VARIED_ARTIFACT_MM);
        let artifact_shape = if uniform((0.0, 1.0)) < VARIED_SINUSOID_P {
            ArtifactShape::Sinusoid
        } else {
            ArtifactShape::Ramp
        };
        let noise_mm = uniform(VARIED_NOISE_MM);
        let n = VARIED_NOISE_MODELS.len();
        let pick = ((uniform((0.0, 1.0)) * n as f64) as usize).min(n - 1);
        let noise_model = VARIED_NOISE_MODELS[pick];
        // Drawn even when left hands are off, so that the other draws stay the same.
        let left = uniform((0.0, 1.0)) < VARIED_LEFT_P;
        let side = if left && settings.left_hands {
            Side::Left
        } else {
            Side::Right
        };
        let noise_seed = rng.random::<u64>();
        let hand = VirtualHand::subject(seed);
        let tm_axes_deg = hand
            .joints
            .get(&JointId::ThumbTm)
            .and_then(|g| g.abduction.map(|a| g.flexion.angle(&a).to_degrees()))
            .unwrap_or(f64::NAN);
        TrialDraw {
            index,
            seed,
            side,
            hand_length_mm: hand.hand_length_mm,
            hand_breadth_mm: hand.hand_breadth_mm,
            tm_axes_deg,
            artifact_mm,
            artifact_shape,
            noise_mm,
            noise_model,
            noise_seed,
            calibration_seed: splitmix64(cal_seed ^ seed),
        }
    }

    /// The trial's virtual hand: the subject of its seed, with its artefact
    /// shape, mirrored for a left hand.
    pub fn hand(&self) -> VirtualHand {
        let hand = VirtualHand::subject(self.seed).with_artifact_shape(self.artifact_shape);
        match self.side {
            Side::Right => hand,
            Side::Left => hand.mirrored(),
        }
    }

    /// The trial's simulator settings: the coupled motion of its seed, its
    /// noise and artefact.
    pub fn sim_options(&self, settings: &VariedSettings) -> SimOptions {
        SimOptions {
            duration_s: settings.duration_s,
            rate_hz: settings.rate_hz,
            noise_mm: self.noise_mm,
            noise_model: self.noise_model,
            artifact_mm: self.artifact_mm,
            seed: self.noise_seed,
            motion: HandMotion::coupled(self.seed),
        }
    }

    /// The noise's standard deviation per coordinate, mm.
    pub fn noise_sd_mm(&self) -> f64 {
        self.noise_model.sd(self.noise_mm)
    }
}

/// One trial of [`coverage_varied`]: what it drew and what its regions did.
#[derive(Debug, Clone, PartialEq)]
pub struct VariedTrial {
    /// What was drawn.
    pub draw: TrialDraw,
    /// Every joint the calibration and the truth both have, in [`JointId::all`] order.
    pub joints: Vec<JointSample>,
}

impl VariedTrial {
    /// Every region of the trial: how many held the truth.
    pub fn regions(&self) -> Count {
        let mut c = Count::default();
        for j in &self.joints {
            for q in Quantity::ALL {
                if let Some(s) = j.get(q) {
                    c.add(s.inside);
                }
            }
        }
        c
    }
}

fn side_name(side: Side) -> &'static str {
    match side {
        Side::Right => "right",
        Side::Left => "left",
    }
}

/// Coverage and widths of a group of regions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Summary {
    /// Regions that held the truth, of the estimates made: an estimate
    /// that came without a region counts as a region that missed.
    pub count: Count,
    /// Estimates that came without a region (counted in `count` as misses).
    pub missing: usize,
    /// Median width of the regions: the ellipsoids' largest semi-axes (mm)
    /// or the cones' half-angles (degrees); NaN with none.
    pub median_width: f64,
    /// Median error of the estimates (mm or degrees); NaN with none.
    pub median_error: f64,
    /// RMS error of the estimates; NaN with none.
    pub rms_error: f64,
}

/// One row of the per-class table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClassRow {
    /// The joint class.
    pub class: Class,
    /// The quantity.
    pub quantity: Quantity,
    /// Its coverage and widths over every joint of the class and every trial.
    pub summary: Summary,
}

/// The coverage of the trials that drew one value (see [`VariedCoverage::by_draw`]).
#[derive(Debug, Clone, PartialEq)]
pub struct DrawRow {
    /// What was drawn: "artefact shape", "noise model", ...
    pub what: &'static str,
    /// The value or range the trials drew.
    pub value: String,
    /// How many trials drew it.
    pub trials: usize,
    /// Every region of those trials.
    pub all: Summary,
    /// Their centres' ellipsoids.
    pub centers: Summary,
    /// Their axes' cones.
    pub axes: Summary,
}

/// One target of issue 15 and whether it is met.
#[derive(Debug, Clone, PartialEq)]
pub struct Target {
    /// What is measured.
    pub what: String,
    /// The measured value (a share for rates, mm or degrees for widths).
    pub value: f64,
    /// The bound.
    pub bound: f64,
    /// Whether the value must be at least (rates) or at most (widths) the bound.
    pub at_least: bool,
    /// Whether it is met (false when the value is NaN).
    pub pass: bool,
}

/// The least overall coverage issue 15 asks for on held-out trials.
pub const TARGET_OVERALL: f64 = 0.90;
/// The least coverage of every joint class issue 15 asks for.
pub const TARGET_CLASS: f64 = 0.80;
/// The largest median of the ellipsoids' largest semi-axes, mm.
pub const TARGET_SEMI_AXIS_MM: f64 = 4.0;
/// The largest median cone half-angle, degrees.
pub const TARGET_CONE_DEG: f64 = 6.0;

/// The result of [`coverage_varied`].
#[derive(Debug, Clone, PartialEq)]
pub struct VariedCoverage {
    /// What was run.
    pub settings: VariedSettings,
    /// The calibration's method.
    pub method: String,
    /// Bootstrap replicates per trial.
    pub bootstrap: usize,
    /// Every trial, in index order.
    pub trials: Vec<VariedTrial>,
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

/// Runs the varied trials of `settings` (see the module docs, "Varied
/// trials"): each a different subject, placement, coupled motion, artefact
/// and noise, simulated, calibrated with `protocol`'s markers and `cal`, and
/// compared with its truth. `protocol` is placed on the trial's side (its
/// `side` is replaced); `cal.seed` is the base of every trial's calibration
/// seed.
///
/// # Errors
/// [`ErrorKind::Request`] when `cal.bootstrap` is below
/// [`MIN_REPLICATES`] (fewer give no regions), `settings.trials` is 0, or
/// `settings.trials` is above [`SeedSet::SPAN`]; a trial that fails to
/// simulate or calibrate is an error naming its set, index and seed.
pub fn coverage_varied(
    protocol: &Protocol,
    cal: &CalibrationOptions,
    settings: &VariedSettings,
) -> Result<VariedCoverage, Error> {
    if cal.bootstrap < MIN_REPLICATES || settings.trials == 0 || settings.trials > SeedSet::SPAN {
        return Err(Error::new(
            ErrorKind::Request,
            format!(
                "varied coverage needs at least {MIN_REPLICATES} bootstrap replicates (fewer give no regions) \
                 and 1 to {} trials (got {} replicates, {} trials)",
                SeedSet::SPAN,
                cal.bootstrap,
                settings.trials
            ),
        ));
    }
    let trials = (0..settings.trials)
        .into_par_iter()
        .map(|k| {
            let draw = TrialDraw::draw(settings, k, cal.seed);
            let name = format!(
                "varied coverage, {} trial {k} (seed {})",
                settings.seeds, draw.seed
            );
            let mut protocol = protocol.clone();
            protocol.side = draw.side;
            let trial = simulate(&draw.hand(), &draw.sim_options(settings), &protocol)
                .map_err(|e| Error::new(e.kind(), format!("{name}: simulation: {e}")))?;
            let cal = CalibrationOptions {
                seed: draw.calibration_seed,
                ..*cal
            };
            let model = calibrate(&trial.markers, &protocol, &cal)
                .map_err(|e| Error::new(e.kind(), format!("{name}: calibration: {e}")))?;
            Ok(VariedTrial {
                draw,
                joints: measure(&model, &trial.truth),
            })
        })
        .collect::<Result<Vec<_>, Error>>()?;
    Ok(VariedCoverage {
        settings: settings.clone(),
        method: cal.method.to_string(),
        bootstrap: cal.bootstrap,
        trials,
    })
}

impl VariedCoverage {
    /// The summary of every region of the trials `trial` keeps, the joints
    /// `joint` keeps and the quantities `quantity` keeps.
    pub fn summary(
        &self,
        trial: impl Fn(&TrialDraw) -> bool,
        joint: impl Fn(JointId) -> bool,
        quantity: impl Fn(Quantity) -> bool,
    ) -> Summary {
        let mut count = Count::default();
        let mut missing = 0;
        let (mut widths, mut errors) = (Vec::new(), Vec::new());
        for t in self.trials.iter().filter(|t| trial(&t.draw)) {
            for j in t.joints.iter().filter(|j| joint(j.joint)) {
                for q in Quantity::ALL.into_iter().filter(|q| quantity(*q)) {
                    let Some(s) = j.get(q) else {
                        continue;
                    };
                    // An estimate without a region is a region that missed.
                    count.add(Some(s.inside.unwrap_or(false)));
                    missing += usize::from(s.inside.is_none());
                    widths.extend(s.width);
                    errors.push(s.error);
                }
            }
        }
        Summary {
            count,
            missing,
            median_width: median(&mut widths),
            median_error: median(&mut errors),
            rms_error: if errors.is_empty() {
                f64::NAN
            } else {
                rms(&errors)
            },
        }
    }

    /// One row per joint class and quantity the class has, classes proximal first.
    pub fn class_rows(&self) -> Vec<ClassRow> {
        let mut rows = Vec::new();
        for class in Class::ALL {
            for quantity in Quantity::ALL {
                let summary = self.summary(|_| true, |j| Class::of(j) == class, |q| q == quantity);
                if summary.count.trials > 0 {
                    rows.push(ClassRow {
                        class,
                        quantity,
                        summary,
                    });
                }
            }
        }
        rows
    }

    /// Every region of one class, all its quantities together.
    pub fn class_summary(&self, class: Class) -> Summary {
        self.summary(|_| true, |j| Class::of(j) == class, |_| true)
    }

    /// Every region of every joint and trial.
    pub fn overall(&self) -> Summary {
        self.summary(|_| true, |_| true, |_| true)
    }

    /// Every centre's ellipsoid.
    pub fn centers(&self) -> Summary {
        self.summary(|_| true, |_| true, |q| q == Quantity::Center)
    }

    /// Every axis's cone, flexion and abduction.
    pub fn axes(&self) -> Summary {
        self.summary(|_| true, |_| true, |q| q != Quantity::Center)
    }

    /// Issue 15's targets: the overall rate, every class's rate, the median
    /// largest semi-axis of the centres and the median cone of the axes.
    pub fn targets(&self) -> Vec<Target> {
        let at_least = |what: String, value: f64, bound: f64| Target {
            what,
            value,
            bound,
            at_least: true,
            pass: value >= bound,
        };
        let at_most = |what: String, value: f64, bound: f64| Target {
            what,
            value,
            bound,
            at_least: false,
            pass: value <= bound,
        };
        let mut v = vec![at_least(
            "all regions".into(),
            self.overall().count.rate(),
            TARGET_OVERALL,
        )];
        for class in Class::ALL {
            v.push(at_least(
                format!("{class} regions"),
                self.class_summary(class).count.rate(),
                TARGET_CLASS,
            ));
        }
        v.push(at_most(
            "median largest centre semi-axis (mm)".into(),
            self.centers().median_width,
            TARGET_SEMI_AXIS_MM,
        ));
        v.push(at_most(
            "median cone half-angle (°)".into(),
            self.axes().median_width,
            TARGET_CONE_DEG,
        ));
        v
    }

    /// The joint-by-joint table of [`coverage`], over these trials.
    pub fn joint_table(&self) -> Coverage {
        Coverage {
            trials: self.trials.len(),
            joints: joint_table(self.trials.iter().map(|t| t.joints.as_slice())),
        }
    }

    /// The coverage split by each draw: artefact shape and amplitude, noise
    /// model, side, TM axes. Groups without trials are left out.
    pub fn by_draw(&self) -> Vec<DrawRow> {
        type Keep = Box<dyn Fn(&TrialDraw) -> bool>;
        let mut groups: Vec<(&'static str, String, Keep)> = Vec::new();
        for shape in ArtifactShape::ALL {
            groups.push((
                "artefact shape",
                shape.to_string(),
                Box::new(move |d| d.artifact_shape == shape),
            ));
        }
        let mid = 0.5 * (VARIED_ARTIFACT_MM.0 + VARIED_ARTIFACT_MM.1);
        groups.push((
            "artefact amplitude",
            format!("below {mid} mm"),
            Box::new(move |d| d.artifact_mm < mid),
        ));
        groups.push((
            "artefact amplitude",
            format!("{mid} mm or more"),
            Box::new(move |d| d.artifact_mm >= mid),
        ));
        for model in VARIED_NOISE_MODELS {
            groups.push((
                "noise model",
                model.to_string(),
                Box::new(move |d| d.noise_model == model),
            ));
        }
        for side in [Side::Right, Side::Left] {
            groups.push((
                "side",
                side_name(side).to_string(),
                Box::new(move |d| d.side == side),
            ));
        }
        groups.push((
            "TM axes",
            "orthogonal".into(),
            Box::new(|d| (d.tm_axes_deg - 90.0).abs() < 1e-6),
        ));
        groups.push((
            "TM axes",
            "tilted".into(),
            Box::new(|d| (d.tm_axes_deg - 90.0).abs() >= 1e-6),
        ));
        groups
            .into_iter()
            .map(|(what, value, keep)| DrawRow {
                what,
                value,
                trials: self.trials.iter().filter(|t| keep(&t.draw)).count(),
                all: self.summary(&keep, |_| true, |_| true),
                centers: self.summary(&keep, |_| true, |q| q == Quantity::Center),
                axes: self.summary(&keep, |_| true, |q| q != Quantity::Center),
            })
            .filter(|r| r.trials > 0)
            .collect()
    }

    /// The seeds run, as `first–last`.
    pub fn seed_range(&self) -> String {
        match (self.trials.first(), self.trials.last()) {
            (Some(a), Some(b)) if a.draw.seed != b.draw.seed => {
                format!("{}–{}", a.draw.seed, b.draw.seed)
            }
            (Some(a), _) => a.draw.seed.to_string(),
            _ => "none".into(),
        }
    }

    /// The same report as JSON: `settings`, `classes` (one entry per class
    /// and quantity), `class_totals`, `overall`, `centers`, `axes`, `targets`,
    /// `by_draw`, `joints` and `trials` (every trial's draws and its count).
    /// Values that do not exist (a median of nothing) are `null`.
    pub fn json(&self) -> serde_json::Value {
        use serde_json::json;
        let num = |v: f64| if v.is_finite() { json!(v) } else { json!(null) };
        let sum = |s: &Summary, unit: &str| {
            json!({
                "inside": s.count.inside,
                "regions": s.count.trials,
                "rate": num(s.count.rate()),
                "missing": s.missing,
                "median_width": num(s.median_width),
                "median_error": num(s.median_error),
                "rms_error": num(s.rms_error),
                "unit": unit,
            })
        };
        let count =
            |c: &Count| json!({"inside": c.inside, "regions": c.trials, "rate": num(c.rate())});
        let s = &self.settings;
        json!({
            "settings": {
                "seed_set": s.seeds.name(),
                "trials": self.trials.len(),
                "first_seed": self.trials.first().map(|t| t.draw.seed),
                "last_seed": self.trials.last().map(|t| t.draw.seed),
                "duration_s": s.duration_s,
                "rate_hz": s.rate_hz,
                "left_hands": s.left_hands,
                "method": self.method,
                "bootstrap": self.bootstrap,
                "artifact_mm": [VARIED_ARTIFACT_MM.0, VARIED_ARTIFACT_MM.1],
                "noise_mm": [VARIED_NOISE_MM.0, VARIED_NOISE_MM.1],
            },
            "classes": self.class_rows().iter().map(|r| {
                let mut v = sum(&r.summary, r.quantity.unit());
                v["class"] = json!(r.class.name());
                v["quantity"] = json!(r.quantity.name());
                v
            }).collect::<Vec<_>>(),
            "class_totals": Class::ALL.iter().map(|c| {
                let mut v = sum(&self.class_summary(*c), "");
                v["class"] = json!(c.name());
                v
            }).collect::<Vec<_>>(),
            "overall": sum(&self.overall(), ""),
            "centers": sum(&self.centers(), "mm"),
            "axes": sum(&self.axes(), "deg"),
            "targets": self.targets().iter().map(|t| json!({
                "what": t.what,
                "value": num(t.value),
                "bound": t.bound,
                "at_least": t.at_least,
                "pass": t.pass,
            })).collect::<Vec<_>>(),
            "by_draw": self.by_draw().iter().map(|r| json!({
                "what": r.what,
                "value": r.value,
                "trials": r.trials,
                "all": sum(&r.all, ""),
                "centers": sum(&r.centers, "mm"),
                "axes": sum(&r.axes, "deg"),
            })).collect::<Vec<_>>(),
            "joints": self.joint_table().joints.iter().map(|j| json!({
                "joint": j.joint,
                "center": count(&j.center),
                "flexion": count(&j.flexion),
                "abduction": count(&j.abduction),
                "center_rms_error_mm": num(j.center_rms_error_mm),
                "center_rms_semi_axis_mm": num(j.center_rms_semi_axis_mm),
                "flexion_rms_error_deg": num(j.flexion_rms_error_deg),
                "flexion_rms_half_angle_deg": num(j.flexion_rms_half_angle_deg),
            })).collect::<Vec<_>>(),
            "trials": self.trials.iter().map(|t| {
                let d = &t.draw;
                let c = t.regions();
                json!({
                    "index": d.index,
                    "seed": d.seed,
                    "side": side_name(d.side),
                    "hand_length_mm": d.hand_length_mm,
                    "hand_breadth_mm": d.hand_breadth_mm,
                    "tm_axes_deg": num(d.tm_axes_deg),
                    "artifact_mm": d.artifact_mm,
                    "artifact_shape": d.artifact_shape.name(),
                    "noise_mm": d.noise_mm,
                    "noise_model": d.noise_model.name(),
                    "noise_sd_mm": d.noise_sd_mm(),
                    "noise_seed": d.noise_seed,
                    "calibration_seed": d.calibration_seed,
                    "regions": count(&c),
                })
            }).collect::<Vec<_>>(),
        })
    }

    /// A Markdown report: what was run, the per-class table, the targets,
    /// coverage by draw, the per-joint table and every trial's draws.
    pub fn markdown(&self) -> String {
        use std::fmt::Write as _;
        let pct = |c: &Count| {
            if c.trials == 0 {
                "—".to_string()
            } else {
                format!("{:.0}% ({}/{})", 100.0 * c.rate(), c.inside, c.trials)
            }
        };
        let num = |v: f64, unit: &str| {
            if v.is_finite() {
                format!("{v:.2} {unit}")
            } else {
                "—".to_string()
            }
        };
        let s = &self.settings;
        let mut out = String::new();
        let _ = writeln!(
            out,
            "Varied coverage of the 95% regions: {} trials of the {} set (seeds {}), each a varied subject \
             (`VirtualHand::subject(seed)`){}, the coupled motion `HandMotion::coupled(seed)`, {} s at {} Hz, \
             artefact {}–{} mm ramp or sinusoid, noise {}–{} mm half, full or gauss; {}, {} bootstrap replicates.\n",
            self.trials.len(),
            s.seeds,
            self.seed_range(),
            if s.left_hands {
                ", right or left"
            } else {
                ", right hands only"
            },
            s.duration_s,
            s.rate_hz,
            VARIED_ARTIFACT_MM.0,
            VARIED_ARTIFACT_MM.1,
            VARIED_NOISE_MM.0,
            VARIED_NOISE_MM.1,
            self.method,
            self.bootstrap
        );
        out.push_str("### Per joint class\n\n");
        out.push_str(
            "| class | quantity | truth in region | median region size | median error | RMS error | no region |\n|---|---|---|---|---|---|---|\n",
        );
        // One row with every column: rate, width, errors, regions missing.
        let full_row = |out: &mut String, class: &str, quantity: &str, s: &Summary, u: &str| {
            let _ = writeln!(
                out,
                "| {class} | {quantity} | {} | {} | {} | {} | {} |",
                pct(&s.count),
                num(s.median_width, u),
                num(s.median_error, u),
                num(s.rms_error, u),
                s.missing
            );
        };
        for r in self.class_rows() {
            let (class, u) = (r.class.to_string(), r.quantity.unit());
            full_row(&mut out, &class, r.quantity.name(), &r.summary, u);
        }
        for class in Class::ALL {
            let c = self.class_summary(class);
            if c.count.trials > 0 {
                let _ = writeln!(
                    out,
                    "| **{class}** | all | {} | | | | {} |",
                    pct(&c.count),
                    c.missing
                );
            }
        }
        let o = self.overall();
        let (cs, ax) = (self.centers(), self.axes());
        full_row(&mut out, "**all**", "centres", &cs, "mm");
        full_row(&mut out, "**all**", "axes", &ax, "deg");
        let _ = writeln!(
            out,
            "| **all** | all regions | {} | | | | {} |",
            pct(&o.count),
            o.missing
        );
        out.push_str(
            "\nRegion size: the ellipsoid's largest semi-axis for a centre, the cone's half-angle for an axis.\n\n",
        );
        out.push_str("### Targets (issue 15, for held-out trials)\n\n| target | measured | bound | met |\n|---|---|---|---|\n");
        for t in self.targets() {
            let (value, bound) = if t.at_least {
                (
                    if t.value.is_finite() {
                        format!("{:.1}%", 100.0 * t.value)
                    } else {
                        "—".into()
                    },
                    format!("≥ {:.0}%", 100.0 * t.bound),
                )
            } else {
                (
                    if t.value.is_finite() {
                        format!("{:.2}", t.value)
                    } else {
                        "—".into()
                    },
                    format!("≤ {}", t.bound),
                )
            };
            let _ = writeln!(
                out,
                "| {} | {value} | {bound} | {} |",
                t.what,
                if t.pass { "yes" } else { "**no**" }
            );
        }
        out.push_str("\n### All regions by what was drawn\n\n| draw | value | trials | truth in region | median largest centre semi-axis | median cone half-angle |\n|---|---|---|---|---|---|\n");
        for r in self.by_draw() {
            let _ = writeln!(
                out,
                "| {} | {} | {} | {} | {} | {} |",
                r.what,
                r.value,
                r.trials,
                pct(&r.all.count),
                num(r.centers.median_width, "mm"),
                num(r.axes.median_width, "deg")
            );
        }
        out.push_str("\n### Per joint\n\n");
        out.push_str(&self.joint_table().markdown());
        out.push_str("\n### Trials\n\n| trial | seed | side | length (mm) | breadth (mm) | TM axes (°) | artefact (mm) | shape | noise (mm) | model | noise sd (mm) | regions held |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n");
        for t in &self.trials {
            let d = &t.draw;
            let c = t.regions();
            let _ = writeln!(
                out,
                "| {} | {} | {} | {:.1} | {:.1} | {:.1} | {:.2} | {} | {:.2} | {} | {:.2} | {} |",
                d.index,
                d.seed,
                side_name(d.side),
                d.hand_length_mm,
                d.hand_breadth_mm,
                d.tm_axes_deg,
                d.artifact_mm,
                d.artifact_shape,
                d.noise_mm,
                d.noise_model,
                d.noise_sd_mm(),
                pct(&c)
            );
        }
        out
    }
}
