//! The paper's single-joint validation as a Monte Carlo experiment: Fig. 7,
//! Fig. 8 and Table 1 of Cerveri et al. (2005), run on the simulator of
//! [`crate::sim`] and fitted by every estimator of [`handkin_fit`].
//!
//! # Experiments ([`Experiment`])
//! RoM ∈ {10, 20, 30, 40, 90}° in each ([`ROMS_DEG`]); levels ∈ {0.1, 0.5, 1, 2} mm ([`LEVELS_MM`]).
//! - [`Experiment::Fig7`]: centre of rotation, random noise a ∈ levels, no artefact;
//! - [`Experiment::Fig8`]: centre of rotation, noise 0.5 mm, radial artefact s ∈ levels;
//! - [`Experiment::Table1`]: axis direction, noise a ∈ {0.5, 1} mm, artefact s ∈ levels,
//!   in the direction [`Settings::axis_artifact`] (tangential by default).
//!
//! The whole-hand experiment of the paper's Table 2 (every joint calibrated
//! from simulated trials of the virtual hand) is in [`table2`]; its
//! reliability experiment (Fig. 9: the repeatability of every joint over
//! trials of one subject, with the accuracy beside it) in [`fig9`]. The
//! whole-chain fit against the hierarchical calibration, per joint class, on
//! the coupled motion (issue 13), is in [`chain_compare`].
//!
//! Centre conditions are fitted with cfs, bcls, bcls-direct, esm and geometric; axis
//! conditions with cfs, esm and geometric. Every method fits the same noisy
//! trial, so their errors differ by the method only.
//!
//! # Error measure
//! As in the paper: Δ = RMS over trials of the distance between the estimated
//! and the true centre (mm), or of the angle between the estimated and the
//! true axis direction, whatever the sign (degrees). A trial on which an
//! estimator returns an error is counted in [`MethodStats::failures`] and left
//! out of that method's Δ; it is never dropped silently.
//!
//! Centres are estimated by [`handkin_fit::estimate_center`], which makes the
//! structural checks of `fit_center` but not its diagnostic refusals (residual
//! spread against motion, range of motion): a fit that a user would be warned
//! off is still an estimate, and leaving it out would flatter the estimator.
//! Axes are fitted by [`handkin_fit::fit_axis`], whose refusals (for instance
//! noise as large as the motion) count as failures.
//!
//! # Seeds
//! Each trial's seed is a function of the base seed, the experiment, the
//! condition and the trial index only ([`trial_seed`]), mixed by SplitMix64
//! ([`splitmix64`]). The condition enters by the bit patterns of its three
//! numbers, not by its position in a list, so a run on a subset of
//! conditions gives exactly the numbers of the full run, and the same
//! conditions under another noise model or artefact direction see the same
//! random draws. The evolution strategy of `esm` gets its own seed derived
//! from the trial's ([`es_seed`]). Trials are independent units of work whose
//! results are gathered in a fixed order, so the results, to the last bit, do
//! not depend on the number of threads.
//!
//! # Precision limit
//! For each condition, [`precision_limit`] is the first-order least-squares
//! limit σ·sqrt(trace((JᵀJ)⁻¹)) of the geometric cost at the truth, on the
//! noise-free trajectory ([`JointTrial::clean`], artefact included), with σ
//! the noise's standard deviation per coordinate ([`NoiseModel::sd`]). It is
//! the RMS error that noise alone causes in an estimator that minimises that
//! cost, to first order: what the data allow. The bias that an artefact
//! causes comes on top and is not part of it.
//! - Centre: residuals r_ij = ‖p_ij − c‖ − R̄_i(c) with the radii projected out;
//!   J (analytic) is −(u_ij − ū_i)ᵀ with u_ij the unit vector from c to p_ij.
//! - Axis direction: the circle-fit residuals h_ij − h̄_i (along the axis) and
//!   ρ_ij − ρ̄_i (distance from it), in four parameters: two angles that tilt
//!   the direction and two offsets of the point. J by central differences
//!   (step 1e-6); the limit is σ·sqrt of the trace of the 2×2 direction block
//!   of (JᵀJ)⁻¹, in degrees.
//!
//! # Files ([`StudyResult::csv`], [`StudyResult::svg`])
//! The CSV has exactly the columns `method,rom_deg,noise_mm,artifact_mm,trials,error`,
//! where `trials` is the number of trials the error is the RMS of (the trials
//! run minus the failures) and `error` is Δ (mm or degrees; `NaN` if every trial failed).
//! The SVG plots Δ against RoM on a log axis, one line per method and level.
//!
//! # Example
//! ```
//! use handkin::experiments::{self, Condition, Experiment, Settings, Study};
//!
//! let settings = Settings { trials: 2, ..Settings::default() };
//! let at = Condition::new(90.0, 1.0, 0.0);
//! let study = Study::filtered(Experiment::Fig7, settings, |c| *c == at);
//! // On the global rayon pool; wrap in `ThreadPool::install` to choose the threads.
//! let results = experiments::run(&[study], &|| {});
//! let esm = results[0].get("esm", &at).expect("esm ran");
//! assert_eq!((esm.successes, esm.failures), (2, 0));
//! assert!(esm.error < 1.0); // mm
//! assert!(results[0].csv().starts_with("method,rom_deg,noise_mm,artifact_mm,trials,error\n"));
//! ```

use std::fmt::Write as _;
use std::str::FromStr;

use handkin_fit::{
    AxisMethod, AxisOptions, CenterMethod, CenterOptions, EsOptions, FitErrorKind, estimate_center,
    fit_axis,
};
use nalgebra::Vector3;
use rayon::prelude::*;

use crate::sim::{ArtifactDirection, ArtifactShape, JointTrial, NoiseModel};

/// The ranges of motion of every experiment, degrees.
pub const ROMS_DEG: [f64; 5] = [10.0, 20.0, 30.0, 40.0, 90.0];

/// The noise and artefact amplitudes, mm.
pub const LEVELS_MM: [f64; 4] = [0.1, 0.5, 1.0, 2.0];

/// The fixed noise amplitude of Fig. 8, mm.
pub const FIG8_NOISE_MM: f64 = 0.5;

/// The two noise amplitudes of Table 1, mm.
pub const TABLE1_NOISE_MM: [f64; 2] = [0.5, 1.0];

/// Trials per condition, as in the paper.
pub const DEFAULT_TRIALS: usize = 25;

/// The base seed when none is given (the estimators' default, "HAND" in ASCII).
pub const DEFAULT_SEED: u64 = handkin_fit::DEFAULT_SEED;

/// One of the paper's three single-joint experiments.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Experiment {
    /// Centre of rotation against random noise (Fig. 7).
    Fig7,
    /// Centre of rotation against radial soft-tissue artefact, noise 0.5 mm (Fig. 8).
    Fig8,
    /// Axis direction against artefact, at two noise levels (Table 1).
    Table1,
}

/// What an experiment estimates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Target {
    /// A centre of rotation; errors in mm.
    Center,
    /// A hinge axis direction; errors in degrees.
    Axis,
}

impl Experiment {
    /// The three experiments, in the paper's order.
    pub const ALL: [Experiment; 3] = [Self::Fig7, Self::Fig8, Self::Table1];

    /// The name used on the command line and in file names.
    pub fn name(self) -> &'static str {
        match self {
            Self::Fig7 => "fig7",
            Self::Fig8 => "fig8",
            Self::Table1 => "table1",
        }
    }

    /// A one-line description.
    pub fn title(self) -> &'static str {
        match self {
            Self::Fig7 => "Fig. 7: centre of rotation, random noise, no artefact",
            Self::Fig8 => "Fig. 8: centre of rotation, noise 0.5 mm, radial artefact",
            Self::Table1 => "Table 1: axis direction, noise 0.5 and 1 mm, artefact",
        }
    }

    /// What it estimates.
    pub fn target(self) -> Target {
        match self {
            Self::Fig7 | Self::Fig8 => Target::Center,
            Self::Table1 => Target::Axis,
        }
    }

    /// The unit of its errors.
    pub fn unit(self) -> &'static str {
        match self.target() {
            Target::Center => "mm",
            Target::Axis => "deg",
        }
    }

    /// A number that identifies the experiment in [`trial_seed`].
    pub fn code(self) -> u64 {
        match self {
            Self::Fig7 => 7,
            Self::Fig8 => 8,
            Self::Table1 => 1,
        }
    }

    /// The estimators it compares.
    pub fn methods(self) -> Vec<Method> {
        match self.target() {
            Target::Center => CenterMethod::ALL.into_iter().map(Method::Center).collect(),
            Target::Axis => AxisMethod::ALL.into_iter().map(Method::Axis).collect(),
        }
    }

    /// Its conditions, level-major: for each level (noise for Fig. 7, artefact
    /// for Fig. 8; noise, then artefact, for Table 1), every RoM in increasing order.
    pub fn conditions(self) -> Vec<Condition> {
        let mut out = Vec::new();
        match self {
            Self::Fig7 => {
                for a in LEVELS_MM {
                    out.extend(ROMS_DEG.map(|r| Condition::new(r, a, 0.0)));
                }
            }
            Self::Fig8 => {
                for s in LEVELS_MM {
                    out.extend(ROMS_DEG.map(|r| Condition::new(r, FIG8_NOISE_MM, s)));
                }
            }
            Self::Table1 => {
                for a in TABLE1_NOISE_MM {
                    for s in LEVELS_MM {
                        out.extend(ROMS_DEG.map(|r| Condition::new(r, a, s)));
                    }
                }
            }
        }
        out
    }

    /// The numbers the paper gives for this experiment (see [`PaperValue`]).
    pub fn paper_values(self) -> Vec<PaperValue> {
        paper_values(self)
    }
}

impl std::fmt::Display for Experiment {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Experiment {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|e| e.name().eq_ignore_ascii_case(s))
            .ok_or_else(|| format!("unknown experiment {s:?} (expected fig7, fig8 or table1)"))
    }
}

/// An estimator of a centre or of an axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Method {
    /// A centre estimator.
    Center(CenterMethod),
    /// An axis estimator.
    Axis(AxisMethod),
}

impl Method {
    /// The lowercase name (`cfs`, `bcls`, `esm`, `geometric`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Center(m) => m.name(),
            Self::Axis(m) => m.name(),
        }
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// One simulated condition.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Condition {
    /// Flexion range of motion, degrees.
    pub rom_deg: f64,
    /// Random noise amplitude, mm.
    pub noise_mm: f64,
    /// Soft-tissue artefact amplitude, mm.
    pub artifact_mm: f64,
}

impl Condition {
    /// A condition from its three numbers.
    pub fn new(rom_deg: f64, noise_mm: f64, artifact_mm: f64) -> Self {
        Self {
            rom_deg,
            noise_mm,
            artifact_mm,
        }
    }

    /// The key that enters [`trial_seed`]: a mix of the three numbers' bit patterns.
    pub fn seed_key(&self) -> u64 {
        let mut h = splitmix64(self.rom_deg.to_bits());
        h = splitmix64(h ^ self.noise_mm.to_bits());
        splitmix64(h ^ self.artifact_mm.to_bits())
    }
}

/// Choices of a run that the paper leaves open, and its size.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    /// Trials per condition.
    pub trials: usize,
    /// The base seed of [`trial_seed`].
    pub seed: u64,
    /// How the random noise is drawn.
    pub noise_model: NoiseModel,
    /// The artefact direction of the axis experiment (the centre experiment's is radial).
    pub axis_artifact: ArtifactDirection,
    /// Factor applied to the marker layout ([`JointTrial::marker_scale`]).
    pub marker_scale: f64,
    /// The artefact's time course, both experiments ([`JointTrial::artifact_shape`]).
    pub artifact_shape: ArtifactShape,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            trials: DEFAULT_TRIALS,
            seed: DEFAULT_SEED,
            noise_model: NoiseModel::Half,
            axis_artifact: ArtifactDirection::Tangential,
            marker_scale: 1.0,
            artifact_shape: ArtifactShape::Ramp,
        }
    }
}

/// One experiment to run: which, with what settings, over which conditions.
#[derive(Debug, Clone, PartialEq)]
pub struct Study {
    /// The experiment.
    pub experiment: Experiment,
    /// Its settings.
    pub settings: Settings,
    /// The conditions to run; [`Study::new`] takes all of [`Experiment::conditions`].
    pub conditions: Vec<Condition>,
}

impl Study {
    /// Every condition of `experiment`.
    pub fn new(experiment: Experiment, settings: Settings) -> Self {
        Self {
            experiment,
            settings,
            conditions: experiment.conditions(),
        }
    }

    /// Only the conditions of `experiment` that `keep` accepts.
    pub fn filtered(
        experiment: Experiment,
        settings: Settings,
        keep: impl Fn(&Condition) -> bool,
    ) -> Self {
        Self {
            experiment,
            settings,
            conditions: experiment.conditions().into_iter().filter(keep).collect(),
        }
    }

    /// The simulated trial `trial` of `condition`, with its noise seed.
    pub fn trial(&self, condition: &Condition, trial: usize) -> JointTrial {
        let seed = trial_seed(self.settings.seed, self.experiment, condition, trial);
        let base = match self.experiment.target() {
            Target::Center => JointTrial::center(
                condition.rom_deg,
                condition.noise_mm,
                condition.artifact_mm,
                seed,
            ),
            Target::Axis => JointTrial {
                artifact: self.settings.axis_artifact,
                ..JointTrial::axis(
                    condition.rom_deg,
                    condition.noise_mm,
                    condition.artifact_mm,
                    seed,
                )
            },
        };
        JointTrial {
            noise_model: self.settings.noise_model,
            marker_scale: self.settings.marker_scale,
            artifact_shape: self.settings.artifact_shape,
            ..base
        }
    }

    /// Units of work (trials) in this study.
    pub fn units(&self) -> usize {
        self.conditions.len() * self.settings.trials
    }
}

pub use crate::seed::splitmix64;

/// The noise seed of one trial: with `m` = [`splitmix64`],
/// `m(m(m(m(base) ^ experiment.code()) ^ condition.seed_key()) ^ trial)`.
pub fn trial_seed(base: u64, experiment: Experiment, condition: &Condition, trial: usize) -> u64 {
    let mut h = splitmix64(base);
    h = splitmix64(h ^ experiment.code());
    h = splitmix64(h ^ condition.seed_key());
    splitmix64(h ^ trial as u64)
}

/// The seed of the evolution strategy for a trial with noise seed `trial_seed`.
pub fn es_seed(trial_seed: u64) -> u64 {
    // "ES" in ASCII, so that the two streams differ.
    splitmix64(trial_seed ^ 0x4553)
}

/// How one estimator did over the trials of one condition.
#[derive(Debug, Clone, PartialEq)]
pub struct MethodStats {
    /// The estimator.
    pub method: Method,
    /// Δ: RMS of the error over the successful trials (mm or degrees); NaN if none succeeded.
    pub error: f64,
    /// The largest error of a successful trial.
    pub max_error: f64,
    /// Trials the estimator fitted.
    pub successes: usize,
    /// Trials on which it returned an error.
    pub failures: usize,
    /// The kind and message of the first failure, if any.
    pub first_failure: Option<(FitErrorKind, String)>,
}

/// The results of one condition.
#[derive(Debug, Clone, PartialEq)]
pub struct ConditionResult {
    /// The condition.
    pub condition: Condition,
    /// The first-order precision limit, mm or degrees ([`precision_limit`]).
    pub limit: f64,
    /// One entry per method, in the order of [`Experiment::methods`].
    pub methods: Vec<MethodStats>,
}

/// The results of one [`Study`].
#[derive(Debug, Clone, PartialEq)]
pub struct StudyResult {
    /// The experiment.
    pub experiment: Experiment,
    /// The settings it ran with.
    pub settings: Settings,
    /// One entry per condition, in the study's order.
    pub conditions: Vec<ConditionResult>,
}

/// What one estimator gave on one trial: the error, or why it failed.
type Outcome = Result<f64, (FitErrorKind, String)>;

/// Angle between two directions regardless of sign, degrees (exact near 0).
fn axis_angle_deg(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    a.cross(b).norm().atan2(a.dot(b).abs()).to_degrees()
}

/// Simulates one trial and fits it with every method of the study.
fn run_trial(study: &Study, condition: &Condition, trial: usize) -> Vec<Outcome> {
    let sim = study.trial(condition, trial);
    let methods = study.experiment.methods();
    let data = match sim.markers() {
        Ok(d) => d,
        Err(e) => {
            return methods
                .iter()
                .map(|_| Err((e.kind(), e.message().to_string())))
                .collect();
        }
    };
    let es = EsOptions {
        seed: es_seed(sim.seed),
        ..EsOptions::default()
    };
    methods
        .iter()
        .map(|&m| match m {
            Method::Center(method) => estimate_center(&data, &CenterOptions { method, es })
                .map(|f| (f.center - sim.true_center()).norm()),
            Method::Axis(method) => fit_axis(
                &data,
                &AxisOptions {
                    method,
                    es,
                    ..AxisOptions::default()
                },
            )
            .map(|f| axis_angle_deg(&f.direction, &sim.true_axis())),
        })
        .map(|r| r.map_err(|e| (e.kind(), e.message().to_string())))
        .collect()
}

fn stats(method: Method, outcomes: impl Iterator<Item = Outcome>) -> MethodStats {
    let (mut sum2, mut max, mut successes, mut failures) = (0.0, 0.0f64, 0usize, 0usize);
    let mut first_failure = None;
    for o in outcomes {
        match o {
            Ok(e) => {
                sum2 += e * e;
                max = max.max(e);
                successes += 1;
            }
            Err(f) => {
                failures += 1;
                first_failure.get_or_insert(f);
            }
        }
    }
    MethodStats {
        method,
        error: if successes > 0 {
            (sum2 / successes as f64).sqrt()
        } else {
            f64::NAN
        },
        max_error: if successes > 0 { max } else { f64::NAN },
        successes,
        failures,
        first_failure,
    }
}

/// The trials of all `studies`, the unit of [`run`]'s progress.
pub fn total_units(studies: &[Study]) -> usize {
    studies.iter().map(Study::units).sum()
}

/// Runs every trial of every study in parallel on the current rayon pool
/// (wrap the call in `ThreadPool::install` to choose the thread count), calling
/// `progress` once per finished trial, from any thread.
///
/// The results do not depend on the number of threads.
pub fn run(studies: &[Study], progress: &(dyn Fn() + Sync)) -> Vec<StudyResult> {
    let units: Vec<(usize, usize, usize)> = studies
        .iter()
        .enumerate()
        .flat_map(|(s, st)| {
            (0..st.conditions.len())
                .flat_map(move |c| (0..st.settings.trials).map(move |t| (s, c, t)))
        })
        .collect();
    let outcomes: Vec<Vec<Outcome>> = units
        .par_iter()
        .map(|&(s, c, t)| {
            let out = run_trial(&studies[s], &studies[s].conditions[c], t);
            progress();
            out
        })
        .collect();
    let limits: Vec<Vec<f64>> = studies
        .par_iter()
        .map(|st| {
            st.conditions
                .par_iter()
                .map(|c| precision_limit(st.experiment, c, &st.settings))
                .collect()
        })
        .collect();
    // Gather in the fixed order of `units`.
    let mut next = outcomes.into_iter();
    studies
        .iter()
        .zip(limits)
        .map(|(st, lim)| {
            let methods = st.experiment.methods();
            let conditions = st
                .conditions
                .iter()
                .zip(lim)
                .map(|(c, limit)| {
                    let trials: Vec<Vec<Outcome>> =
                        next.by_ref().take(st.settings.trials).collect();
                    let methods = methods
                        .iter()
                        .enumerate()
                        .map(|(k, &m)| stats(m, trials.iter().map(|t| t[k].clone())))
                        .collect();
                    ConditionResult {
                        condition: *c,
                        limit,
                        methods,
                    }
                })
                .collect();
            StudyResult {
                experiment: st.experiment,
                settings: st.settings,
                conditions,
            }
        })
        .collect()
}

/// The first-order least-squares precision limit of a condition (see the
/// module documentation): mm for a centre, degrees for an axis direction.
/// Infinite when the geometry does not determine the estimate; 0 without noise.
pub fn precision_limit(experiment: Experiment, condition: &Condition, settings: &Settings) -> f64 {
    let study = Study {
        experiment,
        settings: *settings,
        conditions: vec![*condition],
    };
    let sim = study.trial(condition, 0);
    let sigma = settings.noise_model.sd(condition.noise_mm);
    let clean = sim.clean();
    match experiment.target() {
        Target::Center => crate::gate::center_limit_mm(&clean, &sim.true_center(), sigma),
        Target::Axis => crate::gate::axis_limit_deg(&clean, sigma),
    }
}

/// A number the paper reports, with the condition it belongs to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaperValue {
    /// The estimator (ESM or CFS).
    pub method: Method,
    /// The condition.
    pub condition: Condition,
    /// Δ, mm or degrees.
    pub value: f64,
    /// Where it is printed.
    pub source: &'static str,
}

/// Table 1 of the paper: for noise 0.5 then 1 mm, artefact 0.1, 0.5, 1, 2 mm,
/// (ESM, CFS) at RoM 10, 20, 30, 40, 90°.
const TABLE1: [[[(f64, f64); 5]; 4]; 2] = [
    [
        [
            (0.15, 0.63),
            (0.07, 0.47),
            (0.05, 0.42),
            (0.05, 0.33),
            (0.03, 0.12),
        ],
        [
            (0.31, 1.18),
            (0.16, 1.08),
            (0.13, 0.77),
            (0.07, 0.89),
            (0.06, 0.24),
        ],
        [
            (0.72, 2.06),
            (0.77, 1.74),
            (0.51, 1.42),
            (0.12, 1.22),
            (0.10, 0.36),
        ],
        [
            (1.77, 3.37),
            (1.62, 2.89),
            (0.67, 2.53),
            (0.27, 2.04),
            (0.22, 0.86),
        ],
    ],
    [
        [
            (0.29, 1.26),
            (0.15, 0.90),
            (0.10, 0.81),
            (0.10, 0.74),
            (0.06, 0.24),
        ],
        [
            (0.62, 2.95),
            (0.31, 2.15),
            (0.25, 1.94),
            (0.15, 1.78),
            (0.11, 0.48),
        ],
        [
            (1.23, 3.83),
            (1.05, 2.88),
            (0.74, 2.68),
            (0.22, 2.30),
            (0.20, 0.71),
        ],
        [
            (2.23, 5.03),
            (1.98, 3.97),
            (0.84, 3.55),
            (0.34, 2.77),
            (0.28, 1.41),
        ],
    ],
];

/// The numbers the paper gives: for Fig. 7 and Fig. 8 only those quoted in
/// its text (the figures are plots), for Table 1 every cell.
pub fn paper_values(experiment: Experiment) -> Vec<PaperValue> {
    let c = |m| Method::Center(m);
    match experiment {
        Experiment::Fig7 => {
            let src = "text, Rotation Center, first session";
            [
                (c(CenterMethod::Cfs), 90.0, 1.27),
                (c(CenterMethod::Cfs), 10.0, 30.50),
                (c(CenterMethod::Esm), 90.0, 0.11),
                (c(CenterMethod::Esm), 10.0, 3.22),
            ]
            .into_iter()
            .map(|(method, rom, value)| PaperValue {
                method,
                condition: Condition::new(rom, 1.0, 0.0),
                value,
                source: src,
            })
            .collect()
        }
        Experiment::Fig8 => LEVELS_MM
            .into_iter()
            .zip([1.10, 2.04, 4.09, 15.18])
            .map(|(s, value)| PaperValue {
                method: c(CenterMethod::Esm),
                condition: Condition::new(10.0, FIG8_NOISE_MM, s),
                value,
                source: "text, Rotation Center, second session",
            })
            .collect(),
        Experiment::Table1 => {
            let mut out = Vec::new();
            for (a, rows) in TABLE1_NOISE_MM.into_iter().zip(TABLE1) {
                for (s, row) in LEVELS_MM.into_iter().zip(rows) {
                    for (rom, (esm, cfs)) in ROMS_DEG.into_iter().zip(row) {
                        for (m, value) in [(AxisMethod::Esm, esm), (AxisMethod::Cfs, cfs)] {
                            out.push(PaperValue {
                                method: Method::Axis(m),
                                condition: Condition::new(rom, a, s),
                                value,
                                source: "Table 1",
                            });
                        }
                    }
                }
            }
            out
        }
    }
}

impl StudyResult {
    /// The result of `method` at `condition`, if the study ran it.
    pub fn get(&self, method: &str, condition: &Condition) -> Option<&MethodStats> {
        self.conditions
            .iter()
            .find(|c| c.condition == *condition)?
            .methods
            .iter()
            .find(|m| m.method.name() == method)
    }

    /// The failures of every method over every condition.
    pub fn failures(&self) -> usize {
        self.conditions
            .iter()
            .flat_map(|c| &c.methods)
            .map(|m| m.failures)
            .sum()
    }

    /// The results as CSV: `method,rom_deg,noise_mm,artifact_mm,trials,error`,
    /// method-major, then in the study's condition order.
    pub fn csv(&self) -> String {
        let mut out = String::from("method,rom_deg,noise_mm,artifact_mm,trials,error\n");
        for (k, m) in self.experiment.methods().iter().enumerate() {
            for c in &self.conditions {
                let s = &c.methods[k];
                let _ = writeln!(
                    out,
                    "{},{},{},{},{},{}",
                    m.name(),
                    c.condition.rom_deg,
                    c.condition.noise_mm,
                    c.condition.artifact_mm,
                    s.successes,
                    number(s.error)
                );
            }
        }
        out
    }

    /// The precision limits as CSV: `rom_deg,noise_mm,artifact_mm,limit`.
    pub fn limits_csv(&self) -> String {
        let mut out = String::from("rom_deg,noise_mm,artifact_mm,limit\n");
        for c in &self.conditions {
            let _ = writeln!(
                out,
                "{},{},{},{}",
                c.condition.rom_deg,
                c.condition.noise_mm,
                c.condition.artifact_mm,
                number(c.limit)
            );
        }
        out
    }

    /// The results as an SVG chart: Δ against RoM on a log axis, one line per
    /// method (dash pattern) and level (colour), the precision limit in thin grey
    /// and the paper's numbers as open markers. Table 1 gets one panel per noise level.
    pub fn svg(&self) -> String {
        svg::chart(self)
    }
}

/// A number for a CSV file: six significant digits, `NaN` and `inf` as such.
fn number(v: f64) -> String {
    if v.is_nan() {
        return "NaN".into();
    }
    if v.is_infinite() {
        return if v > 0.0 { "inf".into() } else { "-inf".into() };
    }
    if v == 0.0 {
        return "0".into();
    }
    let mag = v.abs().log10().floor() as i32;
    if !(-4..=6).contains(&mag) {
        return format!("{v:.5e}");
    }
    let decimals = (5 - mag).max(0) as usize;
    format!("{v:.decimals$}")
}

pub mod chain_compare;
pub mod fig9;

pub mod table2 {
    //! The paper's whole-hand validation (Table 2, "Kinematic Chain" under
    //! Experimental Validation): the calibration of all 16 joints of the virtual
    //! hand, repeated over simulated trials, joint by joint.
    //!
    //! # What one trial is
    //! [`crate::virtual_hand::simulate`] of [`VirtualHand::adult_male_right`] with
    //! the paper's 42 markers ([`Protocol::paper42`]), 15 s at 100 Hz, 1 mm of
    //! random noise ([`NoiseModel::Half`]) and 1 mm of dorsum artefact by
    //! default ([`Table2Settings`]); then [`calibrate`] with each method. Per
    //! joint, the centre error is the distance between the calibrated and the
    //! true centre at the reference frame (mm); the flexion-axis error is the
    //! angle between the calibrated and the true flexion axis, whatever the
    //! sign (degrees).
    //!
    //! # Error measure
    //! The paper's wording ("the RMS error of the distribution of the 25
    //! standard deviations with respect to the corresponding nominal values")
    //! admits several readings; we take the one of Fig. 7 and Table 1: the RMS
    //! over the trials of the error. A calibration that returns an error counts
    //! as a failure of that method for every joint, and is left out of its RMS.
    //!
    //! # Seeds
    //! Trial k's noise seed is `m(m(m(m(base) ^ 2) ^ key) ^ k)` ([`table2_seed`]),
    //! with `m` = [`splitmix64`], 2 the code of Table 2 and `key` a mix of the
    //! bit patterns of the noise and artefact amplitudes; the calibration's
    //! evolution strategies get [`es_seed`] of it. Trials are simulated in
    //! parallel, then every (trial, method) calibration is a separate unit of
    //! parallel work, gathered in a fixed order: the results do not depend on the
    //! number of threads.

    use crate::virtual_hand::HandMotion;
    use std::fmt::Write as _;

    use rayon::prelude::*;

    use super::{es_seed, number, splitmix64};
    use crate::calibrate::{CalMethod, CalibrationOptions, calibrate};
    use crate::model::{Finger, JointId, ModelJson, Side};
    use crate::protocol::Protocol;
    use crate::sim::NoiseModel;
    use crate::virtual_hand::{SimOptions, SimTrial, VirtualHand, simulate};

    /// The code of Table 2 in [`table2_seed`] (Fig. 7, Fig. 8 and Table 1 use 7, 8 and 1).
    pub const CODE: u64 = 2;

    /// The CSV header of [`Table2Result::csv`].
    pub const CSV_HEADER: &str = "method,joint,quantity,trials,error,failures";

    /// What a run of Table 2 simulates, and how often.
    #[derive(Debug, Clone, PartialEq)]
    pub struct Table2Settings {
        /// Simulated trials (the paper: 25).
        pub trials: usize,
        /// The base seed of [`table2_seed`].
        pub seed: u64,
        /// Duration of a trial, s (the paper: 15).
        pub duration_s: f64,
        /// Sampling rate, Hz (the paper: 100).
        pub rate_hz: f64,
        /// Random noise amplitude, mm (the paper: 1).
        pub noise_mm: f64,
        /// How the noise is drawn.
        pub noise_model: NoiseModel,
        /// Dorsum artefact amplitude, mm (the paper: 1).
        pub artifact_mm: f64,
        /// The calibration methods compared, in this order.
        pub methods: Vec<CalMethod>,
        /// `false`: the paper's phased motion ([`HandMotion::standard`]) and
        /// the paper's estimators (sphere and axis fits of the markers), as
        /// the paper's Table 2. `true`: the motion as a person makes it
        /// ([`HandMotion::coupled`], seeded by the trial's seed) and the
        /// calibration's defaults.
        pub coupled: bool,
    }

    impl Default for Table2Settings {
        fn default() -> Self {
            Self {
                trials: super::DEFAULT_TRIALS,
                seed: super::DEFAULT_SEED,
                duration_s: 15.0,
                rate_hz: 100.0,
                noise_mm: 1.0,
                noise_model: NoiseModel::Half,
                artifact_mm: 1.0,
                methods: CalMethod::ALL.to_vec(),
                coupled: false,
            }
        }
    }

    impl Table2Settings {
        /// The simulator's settings for trial `trial`.
        pub fn sim_options(&self, trial: usize) -> SimOptions {
            SimOptions {
                duration_s: self.duration_s,
                rate_hz: self.rate_hz,
                noise_mm: self.noise_mm,
                noise_model: self.noise_model,
                artifact_mm: self.artifact_mm,
                seed: table2_seed(self.seed, self.noise_mm, self.artifact_mm, trial),
                motion: if self.coupled {
                    HandMotion::coupled(table2_seed(
                        self.seed,
                        self.noise_mm,
                        self.artifact_mm,
                        trial,
                    ))
                } else {
                    HandMotion::standard()
                },
            }
        }

        /// Calibrations to run: trials × methods.
        pub fn units(&self) -> usize {
            self.trials * self.methods.len()
        }
    }

    /// The noise seed of trial `trial`: `m(m(m(m(base) ^ CODE) ^ key) ^ trial)`
    /// with `m` = [`splitmix64`] and `key = m(m(noise bits) ^ artefact bits)`.
    pub fn table2_seed(base: u64, noise_mm: f64, artifact_mm: f64, trial: usize) -> u64 {
        let key = splitmix64(splitmix64(noise_mm.to_bits()) ^ artifact_mm.to_bits());
        let mut h = splitmix64(base);
        h = splitmix64(h ^ CODE);
        h = splitmix64(h ^ key);
        splitmix64(h ^ trial as u64)
    }

    /// RMS and largest error of one quantity over the successful trials.
    #[derive(Debug, Clone, Copy, PartialEq)]
    pub struct ErrorStats {
        /// RMS over the successful trials; NaN if there were none.
        pub rms: f64,
        /// The largest error; NaN if there were none.
        pub max: f64,
    }

    /// One joint's results for one method.
    #[derive(Debug, Clone, PartialEq)]
    pub struct JointResult {
        /// The joint.
        pub joint: JointId,
        /// Centre error, mm.
        pub center_mm: ErrorStats,
        /// Flexion-axis direction error, degrees.
        pub flexion_deg: ErrorStats,
        /// Successful calibrations in which one of this joint's fits was refused
        /// by the method and redone with the geometric fit.
        pub fallbacks: usize,
    }

    /// One method's results.
    #[derive(Debug, Clone, PartialEq)]
    pub struct MethodResult {
        /// The method.
        pub method: CalMethod,
        /// Calibrations that succeeded (the trials each RMS is over).
        pub successes: usize,
        /// Calibrations that returned an error.
        pub failures: usize,
        /// The first failure's message, if any.
        pub first_failure: Option<String>,
        /// Mean number of warnings per successful calibration.
        pub warnings_per_trial: f64,
        /// One entry per joint, in the order of [`JointId::all`].
        pub joints: Vec<JointResult>,
    }

    impl MethodResult {
        /// The result of `joint`.
        pub fn joint(&self, joint: JointId) -> Option<&JointResult> {
            self.joints.iter().find(|j| j.joint == joint)
        }
    }

    /// The results of a run of Table 2.
    #[derive(Debug, Clone, PartialEq)]
    pub struct Table2Result {
        /// The settings it ran with.
        pub settings: Table2Settings,
        /// One entry per method, in the order of the settings.
        pub methods: Vec<MethodResult>,
    }

    /// The paper's Table 2 row of a joint: (ESM centre, CFS centre) in mm and
    /// (ESM, CFS) flexion axis in degrees. The paper gives no ring or little rows.
    pub fn paper_row(joint: JointId) -> Option<([f64; 2], [f64; 2])> {
        Some(match joint {
            JointId::Wrist => ([0.90, 3.95], [0.41, 1.31]),
            JointId::ThumbTm => ([0.16, 1.27], [0.34, 2.20]),
            JointId::ThumbMcp => ([0.14, 1.38], [0.83, 1.75]),
            JointId::ThumbIp => ([0.21, 1.04], [0.92, 1.90]),
            JointId::Mcp(Finger::Index) => ([0.17, 0.77], [0.28, 2.15]),
            JointId::Pip(Finger::Index) => ([0.70, 1.49], [1.10, 2.12]),
            JointId::Dip(Finger::Index) => ([0.98, 1.69], [1.05, 3.76]),
            JointId::Mcp(Finger::Middle) => ([0.07, 0.64], [0.32, 2.33]),
            JointId::Pip(Finger::Middle) => ([0.70, 1.48], [1.12, 2.49]),
            JointId::Dip(Finger::Middle) => ([0.57, 1.37], [1.38, 3.06]),
            _ => return None,
        })
    }

    /// The paper's value for `method` (esm or cfs), `joint` and quantity
    /// (`center` true: centre, mm; false: flexion axis, degrees).
    pub fn paper_value(method: CalMethod, joint: JointId, center: bool) -> Option<f64> {
        let (c, f) = paper_row(joint)?;
        let k = match method {
            CalMethod::Esm => 0,
            CalMethod::Cfs => 1,
            CalMethod::Geometric | CalMethod::Chain => return None,
        };
        Some(if center { c[k] } else { f[k] })
    }

    /// Angle between two directions whatever their sign, degrees.
    fn angle_deg(a: [f64; 3], b: [f64; 3]) -> f64 {
        let (a, b) = (nalgebra::Vector3::from(a), nalgebra::Vector3::from(b));
        super::axis_angle_deg(&a, &b)
    }

    /// Per joint (order of [`JointId::all`]): centre error, axis error, fallback.
    type Errors = Vec<(f64, f64, bool)>;

    /// What one calibration gave: per-joint errors and its warning count, or why it failed.
    type Outcome = Result<(Errors, usize), String>;

    fn measure(model: &ModelJson, truth: &ModelJson, method: CalMethod) -> Result<Errors, String> {
        JointId::all()
            .into_iter()
            .map(|j| {
                let id = j.id();
                let (m, t) = match (model.joints.get(&id), truth.joints.get(&id)) {
                    (Some(m), Some(t)) => (m, t),
                    _ => return Err(format!("joint {id} missing from the model or the truth")),
                };
                let d: f64 = (0..3)
                    .map(|k| (m.center[k] - t.center[k]).powi(2))
                    .sum::<f64>()
                    .sqrt();
                // A fit the method refused, and the geometric fit replaced
                // (point-only refits are geometric by design, not a fallback).
                let refused = format!("{}: {} refused the data", j.id(), method.name());
                let fallback = model
                    .warnings
                    .iter()
                    .any(|w| w.starts_with(&j.id()) && w.contains(&refused[j.id().len()..]));
                Ok((d, angle_deg(m.axes.flexion, t.axes.flexion), fallback))
            })
            .collect()
    }

    fn rms(v: impl Iterator<Item = f64>) -> ErrorStats {
        let (mut s2, mut max, mut n) = (0.0, 0.0f64, 0usize);
        for e in v {
            s2 += e * e;
            max = max.max(e);
            n += 1;
        }
        if n == 0 {
            ErrorStats {
                rms: f64::NAN,
                max: f64::NAN,
            }
        } else {
            ErrorStats {
                rms: (s2 / n as f64).sqrt(),
                max,
            }
        }
    }

    /// Runs Table 2 on the current rayon pool (wrap the call in
    /// `ThreadPool::install` to choose the thread count), calling `progress`
    /// once per finished calibration, from any thread. The results do not
    /// depend on the number of threads.
    pub fn run(settings: &Table2Settings, progress: &(dyn Fn() + Sync)) -> Table2Result {
        let hand = VirtualHand::adult_male_right();
        let protocol = Protocol::paper42(Side::Right);
        let sims: Vec<Result<SimTrial, String>> = (0..settings.trials)
            .into_par_iter()
            .map(|t| {
                simulate(&hand, &settings.sim_options(t), &protocol)
                    .map_err(|e| format!("simulation: {e}"))
            })
            .collect();
        let units: Vec<(usize, usize)> = (0..settings.trials)
            .flat_map(|t| (0..settings.methods.len()).map(move |m| (t, m)))
            .collect();
        let outcomes: Vec<Outcome> = units
            .par_iter()
            .map(|&(t, k)| {
                let method = settings.methods[k];
                let out = sims[t].as_ref().map_err(Clone::clone).and_then(|sim| {
                    let defaults = CalibrationOptions {
                        method,
                        seed: es_seed(settings.sim_options(t).seed),
                        ..CalibrationOptions::default()
                    };
                    // The paper's estimators on the paper's motion, so that the
                    // methods are compared as the paper compares them.
                    let opts = if settings.coupled {
                        defaults
                    } else {
                        CalibrationOptions {
                            ball_centers: crate::calibrate::BallCenters::Markers,
                            hinge_axes: crate::calibrate::HingeAxes::Markers,
                            ..defaults
                        }
                    };
                    let model = calibrate(&sim.markers, &protocol, &opts)
                        .map_err(|e| format!("trial {t}: {e}"))?;
                    let errs = measure(&model, &sim.truth, method)?;
                    Ok((errs, model.warnings.len()))
                });
                progress();
                out
            })
            .collect();
        let joints = JointId::all();
        let methods = settings
            .methods
            .iter()
            .enumerate()
            .map(|(k, &method)| {
                let mine: Vec<&Outcome> = units
                    .iter()
                    .zip(&outcomes)
                    .filter(|((_, m), _)| *m == k)
                    .map(|(_, o)| o)
                    .collect();
                let ok: Vec<&(Errors, usize)> =
                    mine.iter().filter_map(|o| o.as_ref().ok()).collect();
                let first_failure = mine.iter().find_map(|o| o.as_ref().err().cloned());
                let warnings: usize = ok.iter().map(|(_, w)| w).sum();
                let joints = joints
                    .iter()
                    .enumerate()
                    .map(|(i, &joint)| JointResult {
                        joint,
                        center_mm: rms(ok.iter().map(|(e, _)| e[i].0)),
                        flexion_deg: rms(ok.iter().map(|(e, _)| e[i].1)),
                        fallbacks: ok.iter().filter(|(e, _)| e[i].2).count(),
                    })
                    .collect();
                MethodResult {
                    method,
                    successes: ok.len(),
                    failures: mine.len() - ok.len(),
                    first_failure,
                    warnings_per_trial: if ok.is_empty() {
                        f64::NAN
                    } else {
                        warnings as f64 / ok.len() as f64
                    },
                    joints,
                }
            })
            .collect();
        Table2Result {
            settings: settings.clone(),
            methods,
        }
    }

    impl Table2Result {
        /// The results of `method`, if it ran.
        pub fn method(&self, method: CalMethod) -> Option<&MethodResult> {
            self.methods.iter().find(|m| m.method == method)
        }

        /// The RMS error of `method` at `joint`: centre (mm) if `center`, else flexion axis (deg).
        pub fn error(&self, method: CalMethod, joint: JointId, center: bool) -> f64 {
            self.method(method)
                .and_then(|m| m.joint(joint))
                .map_or(f64::NAN, |j| {
                    if center {
                        j.center_mm.rms
                    } else {
                        j.flexion_deg.rms
                    }
                })
        }

        /// Failed calibrations over every method.
        pub fn failures(&self) -> usize {
            self.methods.iter().map(|m| m.failures).sum()
        }

        /// The results as CSV with the columns of [`CSV_HEADER`]: method-major,
        /// then joints in the order of [`JointId::all`], `center_mm` before
        /// `flexion_deg`; `trials` is the number of calibrations the RMS is
        /// over, `failures` the number that returned an error.
        pub fn csv(&self) -> String {
            let mut out = format!("{CSV_HEADER}\n");
            for m in &self.methods {
                for j in &m.joints {
                    for (q, v) in [
                        ("center_mm", j.center_mm.rms),
                        ("flexion_deg", j.flexion_deg.rms),
                    ] {
                        let _ = writeln!(
                            out,
                            "{},{},{q},{},{},{}",
                            m.method,
                            j.joint,
                            m.successes,
                            number(v),
                            m.failures
                        );
                    }
                }
            }
            out
        }

        /// The results as an SVG dot plot: two panels (centre, flexion axis),
        /// one column per joint, a log y axis; ours as filled dots per method,
        /// the paper's ESM and CFS values as open marks.
        pub fn svg(&self) -> String {
            chart(self)
        }
    }

    fn colour(m: CalMethod) -> &'static str {
        match m {
            CalMethod::Esm => "#1b9e77",
            CalMethod::Cfs => "#d95f02",
            CalMethod::Geometric => "#7570b3",
            CalMethod::Chain => "#e7298a",
        }
    }

    fn short(j: JointId) -> String {
        j.id()
            .replace("thumb_", "thumb ")
            .replace('_', " ")
            .to_uppercase()
    }

    fn chart(r: &Table2Result) -> String {
        const W: f64 = 1100.0;
        const PANEL_H: f64 = 300.0;
        const LEFT: f64 = 80.0;
        const RIGHT: f64 = 170.0;
        const TOP: f64 = 70.0;
        const GAP: f64 = 70.0;
        let joints = JointId::all();
        let height = TOP + 2.0 * PANEL_H + GAP + 70.0;
        let mut s = String::new();
        let _ = writeln!(s, r#"<?xml version="1.0" encoding="UTF-8"?>"#);
        let _ = writeln!(
            s,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{W:.0}" height="{height:.0}" viewBox="0 0 {W:.0} {height:.0}" font-family="sans-serif" font-size="12">"#
        );
        let _ = writeln!(
            s,
            r#"<rect x="0" y="0" width="{W:.0}" height="{height:.0}" fill="white"/>"#
        );
        let st = &r.settings;
        let _ = writeln!(
            s,
            r#"<text x="{LEFT}" y="22" font-size="15" font-weight="bold">Table 2: whole-hand calibration, error per joint</text>"#
        );
        let _ = writeln!(
            s,
            r##"<text x="{LEFT}" y="40" fill="#444">{} trials, {} s at {} Hz, noise {} mm ({}), dorsum artefact {} mm, seed {}; RMS over trials</text>"##,
            st.trials,
            st.duration_s,
            st.rate_hz,
            st.noise_mm,
            st.noise_model,
            st.artifact_mm,
            st.seed
        );
        let x0 = LEFT;
        let x1 = W - RIGHT;
        let col_w = (x1 - x0) / joints.len() as f64;
        for (p, center) in [true, false].into_iter().enumerate() {
            let y0 = TOP + p as f64 * (PANEL_H + GAP);
            let y1 = y0 + PANEL_H;
            let mut vals: Vec<f64> = Vec::new();
            for m in &r.methods {
                for j in &joints {
                    vals.push(r.error(m.method, *j, center));
                }
            }
            for j in &joints {
                for m in [CalMethod::Esm, CalMethod::Cfs] {
                    vals.extend(paper_value(m, *j, center));
                }
            }
            let pos: Vec<f64> = vals
                .into_iter()
                .filter(|v| v.is_finite() && *v > 0.0)
                .collect();
            let lo = pos.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = pos.iter().copied().fold(0.0, f64::max);
            let (lo, hi) = if lo.is_finite() && hi > 0.0 {
                (lo, hi)
            } else {
                (0.1, 1.0)
            };
            let dlo = lo.log10().floor();
            let dhi = hi.log10().ceil().max(dlo + 1.0);
            let ymap = |v: f64| y1 - (v.log10() - dlo) / (dhi - dlo) * (y1 - y0);
            let _ = writeln!(
                s,
                r#"<text x="{x0:.1}" y="{:.1}" font-weight="bold">{}</text>"#,
                y0 - 8.0,
                if center {
                    "joint centre error (mm)"
                } else {
                    "flexion axis error (deg)"
                }
            );
            let mut d = dlo as i32;
            while d <= dhi as i32 {
                super::svg::decade_gridline(&mut s, d, ymap(10f64.powi(d)), x0, x1);
                d += 1;
            }
            let _ = writeln!(
                s,
                r#"<rect x="{x0:.1}" y="{y0:.1}" width="{:.1}" height="{PANEL_H:.1}" fill="none" stroke="black"/>"#,
                x1 - x0
            );
            for (i, j) in joints.iter().enumerate() {
                let cx = x0 + (i as f64 + 0.5) * col_w;
                if i > 0 {
                    let xl = x0 + i as f64 * col_w;
                    let _ = writeln!(
                        s,
                        r##"<line x1="{xl:.1}" y1="{y0:.1}" x2="{xl:.1}" y2="{y1:.1}" stroke="#f0f0f0"/>"##
                    );
                }
                let label = short(*j);
                let (digit, joint) = label.split_once(' ').unwrap_or((label.as_str(), ""));
                let _ = writeln!(
                    s,
                    r#"<text x="{cx:.1}" y="{:.1}" text-anchor="middle" font-size="10">{digit}<tspan x="{cx:.1}" dy="12">{joint}</tspan></text>"#,
                    y1 + 14.0
                );
                let n = r.methods.len().max(1) as f64;
                for (k, m) in r.methods.iter().enumerate() {
                    let v = r.error(m.method, *j, center);
                    let x = cx + (k as f64 - (n - 1.0) / 2.0) * col_w / (n + 1.0);
                    if v.is_finite() && v > 0.0 {
                        let _ = writeln!(
                            s,
                            r#"<circle cx="{x:.1}" cy="{:.1}" r="4" fill="{}"/>"#,
                            ymap(v),
                            colour(m.method)
                        );
                    }
                    if let Some(pv) = paper_value(m.method, *j, center) {
                        let y = ymap(pv);
                        let _ = writeln!(
                            s,
                            r#"<rect x="{:.1}" y="{:.1}" width="10" height="10" fill="none" stroke="{}" stroke-width="1.6"/>"#,
                            x - 5.0,
                            y - 5.0,
                            colour(m.method)
                        );
                    }
                }
            }
        }
        let lx = W - RIGHT + 15.0;
        let mut ly = TOP + 10.0;
        let _ = writeln!(
            s,
            r#"<text x="{lx:.1}" y="{ly:.1}" font-weight="bold">method</text>"#
        );
        for m in &r.methods {
            ly += 20.0;
            let _ = writeln!(
                s,
                r#"<circle cx="{:.1}" cy="{:.1}" r="4" fill="{}"/>"#,
                lx + 6.0,
                ly - 4.0,
                colour(m.method)
            );
            let _ = writeln!(
                s,
                r#"<text x="{:.1}" y="{ly:.1}">ours, {}</text>"#,
                lx + 18.0,
                m.method
            );
        }
        for m in [CalMethod::Esm, CalMethod::Cfs] {
            ly += 20.0;
            let _ = writeln!(
                s,
                r#"<rect x="{:.1}" y="{:.1}" width="10" height="10" fill="none" stroke="{}" stroke-width="1.6"/>"#,
                lx + 1.0,
                ly - 9.0,
                colour(m)
            );
            let _ = writeln!(
                s,
                r#"<text x="{:.1}" y="{ly:.1}">paper, {m}</text>"#,
                lx + 18.0
            );
        }
        s.push_str("</svg>\n");
        s
    }
}

mod svg {
    //! A small hand-written SVG line chart with a logarithmic y axis.

    use std::fmt::Write as _;

    use super::{Experiment, Method, StudyResult, Target};

    const PANEL_W: f64 = 560.0;
    const LEGEND_W: f64 = 230.0;
    const HEIGHT: f64 = 470.0;
    const LEFT: f64 = 70.0;
    const RIGHT: f64 = 20.0;
    const TOP: f64 = 72.0;
    const BOTTOM: f64 = 60.0;
    const X_MAX: f64 = 100.0;
    const COLOURS: [&str; 4] = ["#1b9e77", "#d95f02", "#7570b3", "#e7298a"];

    fn dash(method: Method) -> &'static str {
        match method.name() {
            "cfs" => "",
            "bcls" => "9 4",
            "bcls-direct" => "4 4",
            "esm" => "2 3",
            _ => "10 3 2 3",
        }
    }

    /// A decade's grid line across the panel from `x0` to `x1` at height `y`, labelled 10^`d` at its left.
    pub(super) fn decade_gridline(s: &mut String, d: i32, y: f64, x0: f64, x1: f64) {
        let _ = writeln!(
            s,
            r##"<line x1="{x0:.1}" y1="{y:.1}" x2="{x1:.1}" y2="{y:.1}" stroke="#ddd"/>"##
        );
        let label = if d >= 0 {
            format!("{}", 10f64.powi(d))
        } else {
            format!("{:.*}", (-d) as usize, 10f64.powi(d))
        };
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{:.1}" text-anchor="end">{label}</text>"#,
            x0 - 6.0,
            y + 4.0
        );
    }

    fn escape(s: &str) -> String {
        s.replace('&', "&amp;")
            .replace('<', "&lt;")
            .replace('>', "&gt;")
    }

    /// One panel: a noise level of Table 1, or the whole of Fig. 7 or Fig. 8.
    struct Panel {
        title: String,
        /// Condition indices in this panel.
        members: Vec<usize>,
    }

    /// The level that picks a line's colour.
    fn level(exp: Experiment, c: &super::Condition) -> f64 {
        match exp {
            Experiment::Fig7 => c.noise_mm,
            _ => c.artifact_mm,
        }
    }

    fn level_name(exp: Experiment) -> &'static str {
        match exp {
            Experiment::Fig7 => "noise",
            _ => "artefact",
        }
    }

    fn panels(r: &StudyResult) -> Vec<Panel> {
        let mut noises: Vec<f64> = Vec::new();
        if r.experiment == Experiment::Table1 {
            for c in &r.conditions {
                if !noises.contains(&c.condition.noise_mm) {
                    noises.push(c.condition.noise_mm);
                }
            }
            noises
                .iter()
                .map(|&a| Panel {
                    title: format!("random noise {a} mm"),
                    members: (0..r.conditions.len())
                        .filter(|&i| r.conditions[i].condition.noise_mm == a)
                        .collect(),
                })
                .collect()
        } else {
            let title = match r.experiment {
                Experiment::Fig8 => format!("random noise {} mm", super::FIG8_NOISE_MM),
                _ => "no artefact".to_string(),
            };
            vec![Panel {
                title,
                members: (0..r.conditions.len()).collect(),
            }]
        }
    }

    pub(super) fn chart(r: &StudyResult) -> String {
        let exp = r.experiment;
        let panels = panels(r);
        let paper = exp.paper_values();
        let mut levels: Vec<f64> = Vec::new();
        for c in &r.conditions {
            let l = level(exp, &c.condition);
            if !levels.contains(&l) {
                levels.push(l);
            }
        }
        let colour = |l: f64| {
            let i = levels.iter().position(|&x| x == l).unwrap_or(0);
            COLOURS[i % COLOURS.len()]
        };
        // The y range covers every finite positive value shown.
        let mut lo = f64::INFINITY;
        let mut hi = 0.0f64;
        let mut see = |v: f64| {
            if v.is_finite() && v > 0.0 {
                lo = lo.min(v);
                hi = hi.max(v);
            }
        };
        for c in &r.conditions {
            see(c.limit);
            for m in &c.methods {
                see(m.error);
            }
        }
        for p in &paper {
            if r.conditions.iter().any(|c| c.condition == p.condition) {
                see(p.value);
            }
        }
        if !(lo.is_finite() && hi > 0.0) {
            lo = 0.1;
            hi = 1.0;
        }
        let (dlo, mut dhi) = (lo.log10().floor(), hi.log10().ceil());
        if dhi <= dlo {
            dhi = dlo + 1.0;
        }
        let width = PANEL_W * panels.len() as f64 + LEGEND_W;
        let unit = match exp.target() {
            Target::Center => "centre error Δ (mm)",
            Target::Axis => "axis direction error Δ (deg)",
        };
        let mut s = String::new();
        let _ = writeln!(s, r#"<?xml version="1.0" encoding="UTF-8"?>"#);
        let _ = writeln!(
            s,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width:.0}" height="{HEIGHT:.0}" viewBox="0 0 {width:.0} {HEIGHT:.0}" font-family="sans-serif" font-size="12">"#
        );
        let _ = writeln!(
            s,
            r#"<rect x="0" y="0" width="{width:.0}" height="{HEIGHT:.0}" fill="white"/>"#
        );
        let s_ = &r.settings;
        let subtitle = format!(
            "{} trials per condition, noise model {}, seed {}{}{}",
            s_.trials,
            s_.noise_model,
            s_.seed,
            if exp.target() == Target::Axis {
                format!(", artefact {}", s_.axis_artifact)
            } else {
                String::new()
            },
            if s_.marker_scale != 1.0 {
                format!(", marker scale {}", s_.marker_scale)
            } else {
                String::new()
            }
        );
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="22" font-size="15" font-weight="bold">{}</text>"#,
            LEFT,
            escape(exp.title())
        );
        let _ = writeln!(
            s,
            r##"<text x="{:.1}" y="40" fill="#444">{}</text>"##,
            LEFT,
            escape(&subtitle)
        );
        let y0 = TOP;
        let y1 = HEIGHT - BOTTOM;
        let ymap = |v: f64| y1 - (v.log10() - dlo) / (dhi - dlo) * (y1 - y0);
        for (pi, panel) in panels.iter().enumerate() {
            let px = PANEL_W * pi as f64;
            let x0 = px + LEFT;
            let x1 = px + PANEL_W - RIGHT;
            let xmap = |rom: f64| x0 + rom / X_MAX * (x1 - x0);
            // Frame, grid and ticks.
            let _ = writeln!(
                s,
                r#"<text x="{:.1}" y="{:.1}" text-anchor="middle" font-weight="bold">{}</text>"#,
                (x0 + x1) / 2.0,
                y0 - 6.0,
                escape(&panel.title)
            );
            let mut d = dlo as i32;
            while d <= dhi as i32 {
                decade_gridline(&mut s, d, ymap(10f64.powi(d)), x0, x1);
                if d < dhi as i32 {
                    for k in 2..10 {
                        let y = ymap(k as f64 * 10f64.powi(d));
                        let _ = writeln!(
                            s,
                            r##"<line x1="{x0:.1}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="#999"/>"##,
                            x0 + 4.0
                        );
                    }
                }
                d += 1;
            }
            for rom in super::ROMS_DEG {
                let x = xmap(rom);
                let _ = writeln!(
                    s,
                    r##"<line x1="{x:.1}" y1="{y0:.1}" x2="{x:.1}" y2="{y1:.1}" stroke="#eee"/>"##
                );
                let _ = writeln!(
                    s,
                    r#"<text x="{x:.1}" y="{:.1}" text-anchor="middle">{rom}</text>"#,
                    y1 + 16.0
                );
            }
            let _ = writeln!(
                s,
                r#"<rect x="{x0:.1}" y="{y0:.1}" width="{:.1}" height="{:.1}" fill="none" stroke="black"/>"#,
                x1 - x0,
                y1 - y0
            );
            let _ = writeln!(
                s,
                r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">range of motion (deg)</text>"#,
                (x0 + x1) / 2.0,
                y1 + 36.0
            );
            let _ = writeln!(
                s,
                r#"<text transform="translate({:.1} {:.1}) rotate(-90)" text-anchor="middle">{}</text>"#,
                px + 18.0,
                (y0 + y1) / 2.0,
                escape(unit)
            );
            // Lines: one per method and level; the limit per level.
            let lines_of = |pick: &dyn Fn(usize) -> f64, l: f64| -> Vec<(f64, f64)> {
                panel
                    .members
                    .iter()
                    .filter(|&&i| level(exp, &r.conditions[i].condition) == l)
                    .map(|&i| (r.conditions[i].condition.rom_deg, pick(i)))
                    .filter(|(_, v)| v.is_finite() && *v > 0.0)
                    .collect()
            };
            let polyline = |s: &mut String,
                            pts: &[(f64, f64)],
                            col: &str,
                            dash: &str,
                            width: f64| {
                if pts.is_empty() {
                    return;
                }
                let p: Vec<String> = pts
                    .iter()
                    .map(|&(x, y)| format!("{:.1},{:.1}", xmap(x), ymap(y)))
                    .collect();
                let dash = if dash.is_empty() {
                    String::new()
                } else {
                    format!(r#" stroke-dasharray="{dash}""#)
                };
                let _ = writeln!(
                    s,
                    r#"<polyline points="{}" fill="none" stroke="{col}" stroke-width="{width}"{dash}/>"#,
                    p.join(" ")
                );
            };
            let mut limit_levels: Vec<f64> = Vec::new();
            for &l in &levels {
                let limit = lines_of(&|i| r.conditions[i].limit, l);
                // Fig. 8's limit is the same for every artefact level: draw it once.
                let key = limit.iter().map(|p| p.1).fold(0.0, |a: f64, b| a + b);
                if !limit_levels.contains(&key) {
                    limit_levels.push(key);
                    polyline(&mut s, &limit, "#888", "", 1.0);
                }
                for (k, &m) in exp.methods().iter().enumerate() {
                    let pts = lines_of(&|i| r.conditions[i].methods[k].error, l);
                    polyline(&mut s, &pts, colour(l), dash(m), 1.8);
                    for (x, y) in &pts {
                        let _ = writeln!(
                            s,
                            r#"<circle cx="{:.1}" cy="{:.1}" r="2.2" fill="{}"/>"#,
                            xmap(*x),
                            ymap(*y),
                            colour(l)
                        );
                    }
                }
            }
            // The paper's numbers.
            for p in &paper {
                let Some(&i) = panel
                    .members
                    .iter()
                    .find(|&&i| r.conditions[i].condition == p.condition)
                else {
                    continue;
                };
                let (x, y) = (xmap(p.condition.rom_deg), ymap(p.value));
                let col = colour(level(exp, &r.conditions[i].condition));
                if p.method.name() == "cfs" {
                    let _ = writeln!(
                        s,
                        r#"<rect x="{:.1}" y="{:.1}" width="9" height="9" fill="none" stroke="{col}" stroke-width="1.6"/>"#,
                        x - 4.5,
                        y - 4.5
                    );
                } else {
                    let _ = writeln!(
                        s,
                        r#"<path d="M {x:.1} {:.1} L {:.1} {y:.1} L {x:.1} {:.1} L {:.1} {y:.1} Z" fill="none" stroke="{col}" stroke-width="1.6"/>"#,
                        y - 6.0,
                        x + 6.0,
                        y + 6.0,
                        x - 6.0
                    );
                }
            }
        }
        // Legend.
        let lx = PANEL_W * panels.len() as f64 + 10.0;
        let mut ly = TOP + 4.0;
        let _ = writeln!(
            s,
            r#"<text x="{lx:.1}" y="{ly:.1}" font-weight="bold">{} (colour)</text>"#,
            level_name(exp)
        );
        for &l in &levels {
            ly += 18.0;
            let _ = writeln!(
                s,
                r#"<line x1="{lx:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="{}" stroke-width="3"/>"#,
                ly - 4.0,
                lx + 30.0,
                ly - 4.0,
                colour(l)
            );
            let _ = writeln!(s, r#"<text x="{:.1}" y="{ly:.1}">{l} mm</text>"#, lx + 38.0);
        }
        ly += 30.0;
        let _ = writeln!(
            s,
            r#"<text x="{lx:.1}" y="{ly:.1}" font-weight="bold">method (line)</text>"#
        );
        for m in exp.methods() {
            ly += 18.0;
            let d = dash(m);
            let d = if d.is_empty() {
                String::new()
            } else {
                format!(r#" stroke-dasharray="{d}""#)
            };
            let _ = writeln!(
                s,
                r#"<line x1="{lx:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="black" stroke-width="1.8"{d}/>"#,
                ly - 4.0,
                lx + 30.0,
                ly - 4.0
            );
            let _ = writeln!(s, r#"<text x="{:.1}" y="{ly:.1}">{m}</text>"#, lx + 38.0);
        }
        ly += 18.0;
        let _ = writeln!(
            s,
            r##"<line x1="{lx:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="#888" stroke-width="1"/>"##,
            ly - 4.0,
            lx + 30.0,
            ly - 4.0
        );
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{ly:.1}">precision limit</text>"#,
            lx + 38.0
        );
        ly += 30.0;
        let _ = writeln!(
            s,
            r#"<text x="{lx:.1}" y="{ly:.1}" font-weight="bold">paper (open marks)</text>"#
        );
        ly += 18.0;
        let _ = writeln!(
            s,
            r#"<rect x="{:.1}" y="{:.1}" width="9" height="9" fill="none" stroke="black" stroke-width="1.6"/>"#,
            lx + 10.5,
            ly - 8.5
        );
        let _ = writeln!(s, r#"<text x="{:.1}" y="{ly:.1}">CFS</text>"#, lx + 38.0);
        ly += 18.0;
        let (cx, cy) = (lx + 15.0, ly - 4.0);
        let _ = writeln!(
            s,
            r#"<path d="M {cx:.1} {:.1} L {:.1} {cy:.1} L {cx:.1} {:.1} L {:.1} {cy:.1} Z" fill="none" stroke="black" stroke-width="1.6"/>"#,
            cy - 6.0,
            cx + 6.0,
            cy + 6.0,
            cx - 6.0
        );
        let _ = writeln!(s, r#"<text x="{:.1}" y="{ly:.1}">ESM</text>"#, lx + 38.0);
        s.push_str("</svg>\n");
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn conditions_have_the_papers_sizes() {
        assert_eq!(Experiment::Fig7.conditions().len(), 20);
        assert_eq!(Experiment::Fig8.conditions().len(), 20);
        assert_eq!(Experiment::Table1.conditions().len(), 40);
        assert_eq!(paper_values(Experiment::Table1).len(), 80);
        assert!(
            paper_values(Experiment::Table1)
                .iter()
                .all(|p| Experiment::Table1.conditions().contains(&p.condition))
        );
    }

    #[test]
    fn seeds_differ_by_every_input() {
        let c = Condition::new(10.0, 0.5, 0.0);
        let s = trial_seed(1, Experiment::Fig7, &c, 0);
        assert_eq!(s, trial_seed(1, Experiment::Fig7, &c, 0));
        assert_ne!(s, trial_seed(2, Experiment::Fig7, &c, 0));
        assert_ne!(s, trial_seed(1, Experiment::Fig8, &c, 0));
        assert_ne!(s, trial_seed(1, Experiment::Fig7, &c, 1));
        assert_ne!(
            s,
            trial_seed(1, Experiment::Fig7, &Condition::new(20.0, 0.5, 0.0), 0)
        );
        // SplitMix64 of 0 is a published value.
        assert_eq!(splitmix64(0), 0xE220_A839_7B1D_CDAF);
    }

    #[test]
    fn numbers_keep_six_digits() {
        assert_eq!(number(1.27), "1.27000");
        assert_eq!(number(30.5), "30.5000");
        assert_eq!(number(0.0123456789), "0.0123457");
        assert_eq!(number(f64::NAN), "NaN");
        assert_eq!(number(1.5e-9), "1.50000e-9");
    }

    #[test]
    fn limits_shrink_with_range_of_motion_and_grow_with_noise() {
        let s = Settings::default();
        let lim = |e, r, a| precision_limit(e, &Condition::new(r, a, 0.0), &s);
        for e in [Experiment::Fig7, Experiment::Table1] {
            assert!(lim(e, 10.0, 1.0) > lim(e, 40.0, 1.0));
            assert!(lim(e, 40.0, 1.0) > lim(e, 90.0, 1.0));
            assert!((lim(e, 30.0, 2.0) / lim(e, 30.0, 1.0) - 2.0).abs() < 1e-9);
            assert_eq!(lim(e, 30.0, 0.0), 0.0);
        }
    }

    #[test]
    fn axis_angle_ignores_sign() {
        let z = Vector3::z();
        let t = Vector3::new(0.01, 0.0, -1.0);
        assert!((axis_angle_deg(&z, &t) - 0.01f64.atan().to_degrees()).abs() < 1e-12);
    }
}
