//! The whole-chain fit against the hierarchical calibration (issue 13, item
//! 3): both calibrate the same simulated trials of the virtual hand, and
//! every joint is scored against the truth, per joint class.
//!
//! # What one trial is
//! Trial `k` has the seed `s = first_seed + k`. For `k < trials` the hand is
//! [`VirtualHand::adult_male_right`] with every 2-DoF joint's parent-fixed
//! axis ([`crate::virtual_hand::JointGeometry::parent_axis`]) set to
//! abduction for an even `s` and to flexion for an odd one; after those come
//! `subjects` varied hands, [`VirtualHand::subject`]`(s)`, each with the
//! convention, size, axes and marker placement that its seed draws. Every
//! trial moves with [`HandMotion::coupled`]`(s)` (every joint through the
//! whole trial in overlapping motions, the wrist's deviation coupled to its
//! flexion), 15 s at 100 Hz, with the paper's noise (1 mm,
//! [`NoiseModel::Half`]: uniform in [−0.5, 0.5] mm on every coordinate) and
//! dorsum artefact (1 mm), and the noise seed `1000 + s`. These are the
//! trials of `crates/handkin/tests/coupled.rs` (seeds 0 to 9 there), so the
//! hierarchical column is what that test holds to the issue-12 limits.
//!
//! # The two calibrations
//! - hierarchical: [`calibrate`] with [`CalibrationOptions::default`] (ESM,
//!   the calibration's defaults, no bootstrap);
//! - chain: the same with [`CalMethod::Chain`], which starts from the
//!   geometric hierarchical calibration and fits the whole hand to every
//!   marker of every frame.
//!
//! Nothing is tuned for this comparison: both run with their defaults.
//!
//! # Measures
//! Each model is placed by its own templates on the truth's frame-0 markers
//! ([`placed_errors`]); per joint, the centre error (mm) and the worst axis
//! error, the larger of the flexion and abduction axes' angles from the
//! truth (degrees, signed directions). Per class ([`Class`]), the median
//! and the largest value over every trial and every joint of the class.
//! A calibration that returns an error is recorded with its trial and left
//! out; [`ChainCompareResult::failures`] counts them.
//!
//! # Time
//! The trials are simulated in parallel, but the calibrations run one after
//! the other, each on the current rayon pool (both methods are parallel
//! inside), so that each one's wall time is its own. The errors do not
//! depend on the number of threads; the times do.

use std::collections::BTreeMap;
use std::fmt::{self, Write as _};
use std::time::Instant;

use rayon::prelude::*;

use super::number;
use crate::accuracy::{JointError, placed_errors};
use crate::calibrate::{CalMethod, CalibrationOptions, calibrate};
use crate::model::{JointId, Side};
use crate::protocol::Protocol;
use crate::sim::NoiseModel;
use crate::virtual_hand::{Dof, HandMotion, SimOptions, SimTrial, VirtualHand, simulate};

/// The CSV header of [`ChainCompareResult::csv`].
pub const CSV_HEADER: &str = "trial,hand,seed,convention,method,joint,class,center_mm,flexion_deg,abduction_deg,worst_axis_deg,seconds";

/// The offset of a trial's noise seed from its seed (as in `tests/coupled.rs`).
pub const NOISE_SEED_OFFSET: u64 = 1000;

/// The joint classes of the tables.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Class {
    /// The wrist.
    Wrist,
    /// The thumb's trapeziometacarpal joint.
    ThumbTm,
    /// The thumb's metacarpophalangeal joint.
    ThumbMcp,
    /// The thumb's interphalangeal joint.
    ThumbIp,
    /// The four fingers' metacarpophalangeal joints.
    FingerMcp,
    /// The four proximal interphalangeal joints.
    Pip,
    /// The four distal interphalangeal joints.
    Dip,
}

impl Class {
    /// Every class, proximal first.
    pub const ALL: [Class; 7] = [
        Self::Wrist,
        Self::ThumbTm,
        Self::ThumbMcp,
        Self::ThumbIp,
        Self::FingerMcp,
        Self::Pip,
        Self::Dip,
    ];

    /// The class of `joint`.
    pub fn of(joint: JointId) -> Class {
        match joint {
            JointId::Wrist => Self::Wrist,
            JointId::ThumbTm => Self::ThumbTm,
            JointId::ThumbMcp => Self::ThumbMcp,
            JointId::ThumbIp => Self::ThumbIp,
            JointId::Mcp(_) => Self::FingerMcp,
            JointId::Pip(_) => Self::Pip,
            JointId::Dip(_) => Self::Dip,
        }
    }

    /// The name used in tables and files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Wrist => "wrist",
            Self::ThumbTm => "thumb TM",
            Self::ThumbMcp => "thumb MCP",
            Self::ThumbIp => "thumb IP",
            Self::FingerMcp => "finger MCP",
            Self::Pip => "PIP",
            Self::Dip => "DIP",
        }
    }
}

impl fmt::Display for Class {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// What a run simulates and compares.
#[derive(Debug, Clone, PartialEq)]
pub struct ChainCompareSettings {
    /// Trials of the adult male right hand, conventions alternating (default 10).
    pub trials: usize,
    /// Trials of varied subjects after them, one hand each (default 3).
    pub subjects: usize,
    /// The seed of the first trial; trial `k` has `first_seed + k` (default 0).
    pub first_seed: u64,
    /// Duration of a trial, s (the paper: 15).
    pub duration_s: f64,
    /// Sampling rate, Hz (the paper: 100).
    pub rate_hz: f64,
    /// Random noise amplitude, mm (the paper: 1).
    pub noise_mm: f64,
    /// How the noise is drawn (default: uniform in [−a/2, a/2]).
    pub noise_model: NoiseModel,
    /// Dorsum artefact amplitude, mm (the paper: 1).
    pub artifact_mm: f64,
}

impl Default for ChainCompareSettings {
    fn default() -> Self {
        Self {
            trials: 10,
            subjects: 3,
            first_seed: 0,
            duration_s: 15.0,
            rate_hz: 100.0,
            noise_mm: 1.0,
            noise_model: NoiseModel::Half,
            artifact_mm: 1.0,
        }
    }
}

/// Which virtual hand a trial simulates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Hand {
    /// [`VirtualHand::adult_male_right`], every 2-DoF joint's parent-fixed axis this one.
    AdultMale(Dof),
    /// [`VirtualHand::subject`] of the trial's seed.
    Subject,
}

impl Hand {
    /// `adult_male` or `subject`.
    pub fn name(self) -> &'static str {
        match self {
            Self::AdultMale(_) => "adult_male",
            Self::Subject => "subject",
        }
    }
}

impl ChainCompareSettings {
    /// Every trial: adult-male trials first, then the subjects.
    pub fn count(&self) -> usize {
        self.trials + self.subjects
    }

    /// The seed of trial `trial`.
    pub fn seed_of(&self, trial: usize) -> u64 {
        self.first_seed + trial as u64
    }

    /// The hand of trial `trial`.
    pub fn hand_kind(&self, trial: usize) -> Hand {
        if trial < self.trials {
            Hand::AdultMale(if self.seed_of(trial).is_multiple_of(2) {
                Dof::Abduction
            } else {
                Dof::Flexion
            })
        } else {
            Hand::Subject
        }
    }

    /// The virtual hand of trial `trial`.
    pub fn hand(&self, trial: usize) -> VirtualHand {
        match self.hand_kind(trial) {
            Hand::AdultMale(axis) => {
                let mut hand = VirtualHand::adult_male_right();
                for (j, g) in hand.joints.iter_mut() {
                    if j.dof() == 2 {
                        g.parent_axis = axis;
                    }
                }
                hand
            }
            Hand::Subject => VirtualHand::subject(self.seed_of(trial)),
        }
    }

    /// The simulator's settings for trial `trial`.
    pub fn sim_options(&self, trial: usize) -> SimOptions {
        let seed = self.seed_of(trial);
        SimOptions {
            duration_s: self.duration_s,
            rate_hz: self.rate_hz,
            noise_mm: self.noise_mm,
            noise_model: self.noise_model,
            artifact_mm: self.artifact_mm,
            seed: NOISE_SEED_OFFSET + seed,
            motion: HandMotion::coupled(seed),
        }
    }

    /// Calibrations to run: two per trial.
    pub fn units(&self) -> usize {
        2 * self.count()
    }
}

/// The two calibrations compared, hierarchical first.
pub const METHODS: [CalMethod; 2] = [CalMethod::Esm, CalMethod::Chain];

/// What one calibration of one trial gave.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibrated {
    /// Every joint's errors; empty if the calibration failed.
    pub errors: BTreeMap<JointId, JointError>,
    /// Wall time of the calibration, s.
    pub seconds: f64,
    /// Why the calibration failed, if it did.
    pub failure: Option<String>,
}

/// One trial: its hand, and both calibrations.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialResult {
    /// Index of the trial.
    pub trial: usize,
    /// Its seed.
    pub seed: u64,
    /// Its hand.
    pub hand: Hand,
    /// The convention of its 2-DoF joints: which axis is fixed in the parent
    /// (the wrist's, for a subject, whose joints draw theirs one by one).
    pub convention: Dof,
    /// The hierarchical calibration (ESM, defaults).
    pub hierarchical: Calibrated,
    /// The whole-chain fit.
    pub chain: Calibrated,
}

/// Median and largest value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stats {
    /// The median (the mean of the two middle values for an even count); NaN if none.
    pub median: f64,
    /// The largest value; NaN if none.
    pub max: f64,
    /// How many values.
    pub n: usize,
}

impl Stats {
    /// The median and largest of `values`.
    pub fn of(values: &[f64]) -> Stats {
        let mut v = values.to_vec();
        v.sort_by(f64::total_cmp);
        let n = v.len();
        if n == 0 {
            return Stats {
                median: f64::NAN,
                max: f64::NAN,
                n,
            };
        }
        let median = if n % 2 == 1 {
            v[n / 2]
        } else {
            0.5 * (v[n / 2 - 1] + v[n / 2])
        };
        Stats {
            median,
            max: v[n - 1],
            n,
        }
    }
}

/// One class's numbers for one method.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClassStats {
    /// Centre error, mm.
    pub center_mm: Stats,
    /// Worst axis error, degrees.
    pub axis_deg: Stats,
}

/// One class, both methods.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClassRow {
    /// The class.
    pub class: Class,
    /// The hierarchical calibration.
    pub hierarchical: ClassStats,
    /// The whole-chain fit.
    pub chain: ClassStats,
}

impl ClassRow {
    /// Whether the chain is at least as accurate as the hierarchical
    /// calibration, for the centre and for the axes: `(by median, by max)`.
    pub fn chain_at_least_as_accurate(&self) -> (bool, bool) {
        let (h, c) = (&self.hierarchical, &self.chain);
        (
            c.center_mm.median <= h.center_mm.median && c.axis_deg.median <= h.axis_deg.median,
            c.center_mm.max <= h.center_mm.max && c.axis_deg.max <= h.axis_deg.max,
        )
    }
}

/// The results of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct ChainCompareResult {
    /// The settings it ran with.
    pub settings: ChainCompareSettings,
    /// Every trial, in order.
    pub trials: Vec<TrialResult>,
}

fn measure(sim: &SimTrial, protocol: &Protocol, method: CalMethod) -> Calibrated {
    let opts = CalibrationOptions {
        method,
        ..CalibrationOptions::default()
    };
    let start = Instant::now();
    let model = calibrate(&sim.markers, protocol, &opts);
    let seconds = start.elapsed().as_secs_f64();
    match model {
        Ok(m) => Calibrated {
            errors: placed_errors(&m, &sim.truth),
            seconds,
            failure: None,
        },
        Err(e) => Calibrated {
            errors: BTreeMap::new(),
            seconds,
            failure: Some(e.to_string()),
        },
    }
}

/// The worst axis error of a joint: the larger of its flexion and abduction
/// axes' errors, degrees.
pub fn worst_axis_deg(e: &JointError) -> f64 {
    e.flexion_deg.max(e.abduction_deg.unwrap_or(0.0))
}

/// Runs the comparison on the current rayon pool, calling `progress` once
/// per finished calibration. The trials are simulated in parallel; the
/// calibrations run one at a time (see the module docs, "Time").
pub fn run(settings: &ChainCompareSettings, progress: &(dyn Fn() + Sync)) -> ChainCompareResult {
    let protocol = Protocol::paper42(Side::Right);
    let sims: Vec<Result<SimTrial, String>> = (0..settings.count())
        .into_par_iter()
        .map(|t| {
            simulate(&settings.hand(t), &settings.sim_options(t), &protocol)
                .map_err(|e| format!("simulation: {e}"))
        })
        .collect();
    let trials = sims
        .iter()
        .enumerate()
        .map(|(t, sim)| {
            let hand = settings.hand_kind(t);
            let convention = match hand {
                Hand::AdultMale(axis) => axis,
                Hand::Subject => settings.hand(t).joints[&JointId::Wrist].parent_axis,
            };
            let [hierarchical, chain] = METHODS.map(|m| {
                let c = match sim {
                    Ok(sim) => measure(sim, &protocol, m),
                    Err(e) => Calibrated {
                        errors: BTreeMap::new(),
                        seconds: 0.0,
                        failure: Some(e.clone()),
                    },
                };
                progress();
                c
            });
            TrialResult {
                trial: t,
                seed: settings.seed_of(t),
                hand,
                convention,
                hierarchical,
                chain,
            }
        })
        .collect();
    ChainCompareResult {
        settings: settings.clone(),
        trials,
    }
}

fn of(t: &TrialResult, method: CalMethod) -> &Calibrated {
    if method == CalMethod::Chain {
        &t.chain
    } else {
        &t.hierarchical
    }
}

/// `b / a`, as text.
fn ratio(a: f64, b: f64) -> String {
    let r = b / a;
    if r.is_finite() {
        format!("{r:.2}")
    } else {
        "–".into()
    }
}

fn yes(b: bool) -> &'static str {
    if b { "yes" } else { "**no**" }
}

impl ChainCompareResult {
    /// Calibrations that failed, over both methods.
    pub fn failures(&self) -> usize {
        self.trials
            .iter()
            .map(|t| {
                usize::from(t.hierarchical.failure.is_some())
                    + usize::from(t.chain.failure.is_some())
            })
            .sum()
    }

    /// One class's numbers for `method` (the hierarchical one unless `Chain`),
    /// over every successful trial and every joint of the class.
    pub fn class_stats(&self, method: CalMethod, class: Class) -> ClassStats {
        let (mut c, mut a) = (Vec::new(), Vec::new());
        for t in &self.trials {
            for (j, e) in &of(t, method).errors {
                if Class::of(*j) == class {
                    c.push(e.center_mm);
                    a.push(worst_axis_deg(e));
                }
            }
        }
        ClassStats {
            center_mm: Stats::of(&c),
            axis_deg: Stats::of(&a),
        }
    }

    /// Every class, both methods.
    pub fn rows(&self) -> Vec<ClassRow> {
        Class::ALL
            .into_iter()
            .map(|class| ClassRow {
                class,
                hierarchical: self.class_stats(CalMethod::Esm, class),
                chain: self.class_stats(CalMethod::Chain, class),
            })
            .collect()
    }

    /// The wall times of `method`'s successful calibrations, s.
    pub fn seconds(&self, method: CalMethod) -> Stats {
        let v: Vec<f64> = self
            .trials
            .iter()
            .map(|t| of(t, method))
            .filter(|c| c.failure.is_none())
            .map(|c| c.seconds)
            .collect();
        Stats::of(&v)
    }

    /// Whether the chain is at least as accurate as the hierarchical
    /// calibration for every class, centre and axes: `(by median, by max)`.
    pub fn bar_met(&self) -> (bool, bool) {
        self.rows().iter().fold((true, true), |(m, x), r| {
            let (a, b) = r.chain_at_least_as_accurate();
            (m && a, x && b)
        })
    }

    /// Every joint of every trial and method, with the columns of
    /// [`CSV_HEADER`]; `abduction_deg` is empty for a hinge; a failed
    /// calibration is one row with joint `failed` and its time.
    pub fn csv(&self) -> String {
        let mut out = format!("{CSV_HEADER}\n");
        for t in &self.trials {
            for m in METHODS {
                let c = of(t, m);
                let head = format!(
                    "{},{},{},{},{}",
                    t.trial,
                    t.hand.name(),
                    t.seed,
                    t.convention.name(),
                    m.name()
                );
                if c.failure.is_some() {
                    let _ = writeln!(out, "{head},failed,,,,,,{}", number(c.seconds));
                }
                for (j, e) in &c.errors {
                    let _ = writeln!(
                        out,
                        "{head},{j},{},{},{},{},{},{}",
                        Class::of(*j).name(),
                        number(e.center_mm),
                        number(e.flexion_deg),
                        e.abduction_deg.map_or(String::new(), number),
                        number(worst_axis_deg(e)),
                        number(c.seconds)
                    );
                }
            }
        }
        out
    }

    /// One line on what was simulated.
    pub fn settings_line(&self) -> String {
        let s = &self.settings;
        let seeds = |a: usize, b: usize| match b - a {
            0 => "none".to_string(),
            1 => format!("seed {}", s.seed_of(a)),
            _ => format!("seeds {}–{}", s.seed_of(a), s.seed_of(b - 1)),
        };
        format!(
            "{} trials of the adult male right hand ({}, the 2-DoF joints' parent-fixed axis \
             abduction for even seeds and flexion for odd ones) and {} of varied subjects \
             (`VirtualHand::subject(seed)`, {}, each with its own size, axes, markers and \
             conventions); each with the coupled motion `HandMotion::coupled(seed)`, {} s at {} Hz, \
             noise {} mm ({}, sd {:.3}·a) on every coordinate with noise seed {} + seed, dorsum \
             artefact {} mm; the paper's 42 markers",
            s.trials,
            seeds(0, s.trials),
            s.subjects,
            seeds(s.trials, s.count()),
            s.duration_s,
            s.rate_hz,
            s.noise_mm,
            s.noise_model,
            s.noise_model.sd(1.0),
            NOISE_SEED_OFFSET,
            s.artifact_mm
        )
    }

    /// The comparison as Markdown: two tables per class (centre, worst
    /// axis) with both methods' median and largest error and their ratio
    /// (chain over hierarchical), the verdict per class, and the wall times.
    pub fn markdown(&self) -> String {
        let rows = self.rows();
        let mut s = String::new();
        for (what, unit, pick) in [
            (
                "centre error",
                "mm",
                (|c: &ClassStats| c.center_mm) as fn(&ClassStats) -> Stats,
            ),
            ("worst axis error", "deg", |c: &ClassStats| c.axis_deg),
        ] {
            let _ = writeln!(
                s,
                "| class ({what}, {unit}) | joints × trials | hierarchical median | chain median | ratio | hierarchical max | chain max | ratio |"
            );
            let _ = writeln!(s, "|---|---:|---:|---:|---:|---:|---:|---:|");
            for r in &rows {
                let (h, c) = (pick(&r.hierarchical), pick(&r.chain));
                let n = if h.n == c.n {
                    h.n.to_string()
                } else {
                    format!("{} / {}", h.n, c.n)
                };
                let _ = writeln!(
                    s,
                    "| {} | {n} | {:.3} | {:.3} | {} | {:.3} | {:.3} | {} |",
                    r.class,
                    h.median,
                    c.median,
                    ratio(h.median, c.median),
                    h.max,
                    c.max,
                    ratio(h.max, c.max)
                );
            }
            let _ = writeln!(s);
        }
        let _ = writeln!(
            s,
            "Ratio: chain over hierarchical (below 1: the chain is more accurate). \
             `joints × trials`: the values each median and max is over.\n"
        );
        let _ = writeln!(
            s,
            "| class | chain at least as accurate, by median (centre and axis) | by max (centre and axis) |"
        );
        let _ = writeln!(s, "|---|---|---|");
        for r in &rows {
            let (h, c) = (&r.hierarchical, &r.chain);
            let part = |a: Stats, b: Stats| yes(b.median <= a.median);
            let partx = |a: Stats, b: Stats| yes(b.max <= a.max);
            let _ = writeln!(
                s,
                "| {} | centre {}, axis {} | centre {}, axis {} |",
                r.class,
                part(h.center_mm, c.center_mm),
                part(h.axis_deg, c.axis_deg),
                partx(h.center_mm, c.center_mm),
                partx(h.axis_deg, c.axis_deg)
            );
        }
        let _ = writeln!(s);
        let (by_median, by_max) = self.bar_met();
        let failing = |median: bool| -> Vec<String> {
            rows.iter()
                .filter(|r| {
                    let (a, b) = r.chain_at_least_as_accurate();
                    !(if median { a } else { b })
                })
                .map(|r| r.class.name().to_string())
                .collect()
        };
        let verdict = |met: bool, median: bool| {
            if met {
                "met for every class".to_string()
            } else {
                format!("**not met** ({})", failing(median).join(", "))
            }
        };
        let _ = writeln!(
            s,
            "**The issue's bar** (the chain at least as accurate as the hierarchical calibration \
             for every class, centre and worst axis): by median {}; by max {}.\n",
            verdict(by_median, true),
            verdict(by_max, false)
        );
        let (h, c) = (self.seconds(CalMethod::Esm), self.seconds(CalMethod::Chain));
        let _ = writeln!(
            s,
            "**Wall time per calibration** (one at a time, each on the whole thread pool): \
             hierarchical median {:.2} s, max {:.2} s ({} calibrations); chain median {:.2} s, \
             max {:.2} s ({} calibrations); the chain takes {} times as long by median.\n",
            h.median,
            h.max,
            h.n,
            c.median,
            c.max,
            c.n,
            ratio(h.median, c.median)
        );
        if self.failures() == 0 {
            let _ = writeln!(s, "No calibration failed.\n");
        } else {
            for t in &self.trials {
                for (m, c) in [("hierarchical", &t.hierarchical), ("chain", &t.chain)] {
                    if let Some(f) = &c.failure {
                        let _ = writeln!(
                            s,
                            "- trial {} (seed {}): the {m} calibration failed, left out: {f}",
                            t.trial, t.seed
                        );
                    }
                }
            }
            let _ = writeln!(s);
        }
        s
    }
}
