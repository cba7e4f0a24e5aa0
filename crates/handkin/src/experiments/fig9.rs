//! The paper's reliability experiment (Fig. 9, "Real Movements" under
//! Experimental Validation), on the virtual hand: the repeatability of every
//! joint's centre and flexion axis over trials of one subject, and, because
//! in simulation the truth is known, its accuracy beside it.
//!
//! # What one subject and one trial are
//! One subject is one [`VirtualHand::adult_male_right`] with the paper's 42
//! markers ([`Protocol::paper42`]), placed once: every trial has the same
//! bones and the same markers on them. Trial `k` is
//! [`crate::virtual_hand::simulate`] of that hand (15 s at 100 Hz by
//! default), and three things differ from one trial to the next:
//!
//! - **the noise**: its own seed, [`fig9_seed`] (1 mm, [`NoiseModel::Half`],
//!   as in Table 2);
//! - **the motion**: [`HandMotion::standard`] performed again by
//!   [`HandMotion::varied`], with every excursion's peak scaled by up to
//!   ±15% and every start and end time shifted by up to 25% of the shorter
//!   of its neighbouring intervals (0.15 to 0.4 s; [`Fig9Settings::motion`]);
//! - **the skin artefact**: the dorsum markers' displacement follows the
//!   varied motion (it is in phase with the little finger's MCP flexion),
//!   and its amplitude is drawn per trial, uniform in ±50% of 1 mm
//!   ([`Fig9Settings::artifact_variation`]).
//!
//! Why these. The paper's 25 real trials were one subject repeating one
//! task, so the motion cannot have been the same twice; the paper blames the
//! wrist's larger spread on the dorsum markers' deformation, which can only
//! show in a spread if it differs between trials. Trials that differ only in
//! their noise (what `handkin repeatability --simulate` does) would measure
//! the noise alone. The amounts were chosen once, before any result was
//! seen, as a plausible repetition of a task by one person, not to match the
//! paper; the paper does not say how much its trials differed. The hand's
//! path in the lab (its forearm motion) is the same in every trial: it does
//! not enter estimates made in the parent segments' frames except through
//! the noise, and the markers are not re-applied between trials.
//!
//! # Measures
//! Each trial is calibrated with each method ([`calibrate`]), and the
//! trials of one method go to [`repeatability`]: every joint's centre and
//! axes in its parent's technical frame, aligned onto the first trial's, then
//! the RMS distance of the centres from their mean (mm) and the RMS angle of
//! the axes from their mean axis (degrees). The paper's σ is "the standard
//! deviation of the … distributions" without saying how a 3D spread is made
//! one number; we report the RMS distance from the mean centre, which is
//! √3 times a per-coordinate SD when the spread is isotropic.
//!
//! Accuracy ([`accuracy`]): the truth of the reference trial is carried into
//! the common frame as the trials are (its parent template fitted onto the
//! reference's), and per joint we give the RMS distance of the trials'
//! centres from the true centre, the distance of their mean from it (the
//! bias, which repeatability cannot see), and the same for the axes. For the
//! centre, `rms_error² = bias² + spread²` exactly. (Table 2 measures the
//! error in the lab at the reference frame instead; the two agree to the
//! noise of the frames.)
//!
//! A calibration that returns an error is a failure of its method for that
//! trial, reported with the trial's number and left out of that method.
//!
//! # Seeds
//! Trial k's noise seed is `m(m(m(m(base) ^ 9) ^ key) ^ k)` ([`fig9_seed`]),
//! with `m` = [`splitmix64`] and `key` a mix of the noise and artefact
//! amplitudes' bit patterns, as in Table 2 with the code 9; its motion's
//! variation is seeded with `m(seed ^ 0x4d4f54)` ("MOT") and its artefact
//! amplitude is `1 + v·(2u − 1)` times the nominal one, with `u` the top 53
//! bits of `m(seed ^ 0x415254)` ("ART") over 2⁵³; the calibrations'
//! evolution strategies get [`es_seed`] of the noise seed. Every (trial,
//! method) calibration is a separate unit of parallel work, gathered in a
//! fixed order: the results do not depend on the number of threads.

use std::fmt::Write as _;

use rayon::prelude::*;

use super::{es_seed, number, splitmix64};
use crate::calibrate::{CalMethod, CalibrationOptions, calibrate};
use crate::error::Error;
pub use crate::model::Quantity;
use crate::model::{Finger, JointId, ModelJson, Side};
use crate::protocol::Protocol;
use crate::repeatability::{JointAccuracy, Repeatability, accuracy, repeatability};
use crate::sim::NoiseModel;
use crate::virtual_hand::{
    HandMotion, MotionVariation, SimOptions, SimTrial, VirtualHand, simulate,
};

/// The code of Fig. 9 in [`fig9_seed`].
pub const CODE: u64 = 9;

/// The CSV header of [`Fig9Result::csv`].
pub const CSV_HEADER: &str = "method,joint,quantity,trials,spread,rms_error,bias";

/// What a run of Fig. 9 simulates, and how often.
#[derive(Debug, Clone, PartialEq)]
pub struct Fig9Settings {
    /// Simulated trials of the one subject (the paper: 25).
    pub trials: usize,
    /// The base seed of [`fig9_seed`].
    pub seed: u64,
    /// Duration of a trial, s (the paper: 15).
    pub duration_s: f64,
    /// Sampling rate, Hz (the paper: 100).
    pub rate_hz: f64,
    /// Random noise amplitude, mm (as Table 2: 1).
    pub noise_mm: f64,
    /// How the noise is drawn.
    pub noise_model: NoiseModel,
    /// Nominal dorsum artefact amplitude, mm (as Table 2: 1).
    pub artifact_mm: f64,
    /// The artefact amplitude of a trial is uniform in `[1 − v, 1 + v]` times
    /// the nominal one, with `v` this (default 0.5; in [0, 1]).
    pub artifact_variation: f64,
    /// How much the motion varies between trials (default: amplitude 0.15, timing 0.25).
    pub motion: MotionVariation,
    /// The calibration methods compared, in this order.
    pub methods: Vec<CalMethod>,
}

impl Default for Fig9Settings {
    fn default() -> Self {
        Self {
            trials: super::DEFAULT_TRIALS,
            seed: super::DEFAULT_SEED,
            duration_s: 15.0,
            rate_hz: 100.0,
            noise_mm: 1.0,
            noise_model: NoiseModel::Half,
            artifact_mm: 1.0,
            artifact_variation: 0.5,
            motion: MotionVariation {
                amplitude: 0.15,
                timing: 0.25,
            },
            methods: CalMethod::ALL.to_vec(),
        }
    }
}

impl Fig9Settings {
    /// The noise seed of trial `trial`.
    pub fn trial_seed(&self, trial: usize) -> u64 {
        fig9_seed(self.seed, self.noise_mm, self.artifact_mm, trial)
    }

    /// The dorsum artefact amplitude of trial `trial`, mm.
    pub fn artifact_of(&self, trial: usize) -> f64 {
        let bits = splitmix64(self.trial_seed(trial) ^ 0x41_5254) >> 11;
        let u = bits as f64 / (1u64 << 53) as f64;
        self.artifact_mm * (1.0 + self.artifact_variation * (2.0 * u - 1.0))
    }

    /// The simulator's settings for trial `trial`: its noise seed, its
    /// varied motion and its artefact amplitude.
    ///
    /// # Errors
    /// [`crate::ErrorKind::Request`] for a motion variation out of range (see
    /// [`HandMotion::varied`]) or an artefact variation outside [0, 1].
    pub fn sim_options(&self, trial: usize) -> Result<SimOptions, Error> {
        if !(0.0..=1.0).contains(&self.artifact_variation) {
            return Err(Error::new(
                crate::ErrorKind::Request,
                format!(
                    "fig9: the artefact variation ({}) must be in [0, 1]",
                    self.artifact_variation
                ),
            ));
        }
        let seed = self.trial_seed(trial);
        Ok(SimOptions {
            duration_s: self.duration_s,
            rate_hz: self.rate_hz,
            noise_mm: self.noise_mm,
            noise_model: self.noise_model,
            artifact_mm: self.artifact_of(trial),
            seed,
            motion: HandMotion::standard().varied(&self.motion, splitmix64(seed ^ 0x4d_4f54))?,
        })
    }

    /// Calibrations to run: trials × methods.
    pub fn units(&self) -> usize {
        self.trials * self.methods.len()
    }
}

/// The noise seed of trial `trial`: `m(m(m(m(base) ^ CODE) ^ key) ^ trial)`
/// with `m` = [`splitmix64`] and `key = m(m(noise bits) ^ artefact bits)`.
pub fn fig9_seed(base: u64, noise_mm: f64, artifact_mm: f64, trial: usize) -> u64 {
    let key = splitmix64(splitmix64(noise_mm.to_bits()) ^ artifact_mm.to_bits());
    let mut h = splitmix64(base);
    h = splitmix64(h ^ CODE);
    h = splitmix64(h ^ key);
    splitmix64(h ^ trial as u64)
}

/// One method's results.
#[derive(Debug, Clone, PartialEq)]
pub struct MethodResult {
    /// The method.
    pub method: CalMethod,
    /// Trials whose calibration succeeded, by index.
    pub trials: Vec<usize>,
    /// Trials whose calibration failed: index and message.
    pub failures: Vec<(usize, String)>,
    /// The repeatability over the successful trials (`None` with fewer than two).
    pub repeatability: Option<Repeatability>,
    /// The accuracy of every joint of [`MethodResult::repeatability`].
    pub accuracy: Vec<JointAccuracy>,
}

/// Spread, RMS error and bias of one quantity of one joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measures {
    /// Trials.
    pub n: usize,
    /// Repeatability: RMS distance (mm) or angle (degrees) from the mean.
    pub spread: f64,
    /// Accuracy: RMS distance or angle from the truth.
    pub rms_error: f64,
    /// Distance or angle of the mean from the truth.
    pub bias: f64,
}

impl MethodResult {
    /// The measures of `joint`'s `quantity`, if the joint has them.
    pub fn measures(&self, joint: JointId, quantity: Quantity) -> Option<Measures> {
        let id = joint.id();
        let rep = self.repeatability.as_ref()?.joint(&id)?;
        let acc = self.accuracy.iter().find(|a| a.joint == id)?;
        Some(match quantity {
            Quantity::Center => Measures {
                n: rep.n,
                spread: rep.center_sd_mm,
                rms_error: acc.center_rms_mm,
                bias: acc.center_bias_mm,
            },
            Quantity::Flexion => Measures {
                n: rep.flexion.n,
                spread: rep.flexion.sd_deg,
                rms_error: acc.flexion_rms_deg,
                bias: acc.flexion_bias_deg,
            },
            Quantity::Abduction => {
                let ab = rep.abduction?;
                Measures {
                    n: ab.n,
                    spread: ab.sd_deg,
                    rms_error: acc.abduction_rms_deg?,
                    bias: acc.abduction_bias_deg?,
                }
            }
        })
    }
}

/// The results of a run of Fig. 9.
#[derive(Debug, Clone, PartialEq)]
pub struct Fig9Result {
    /// The settings it ran with.
    pub settings: Fig9Settings,
    /// One entry per method, in the order of the settings.
    pub methods: Vec<MethodResult>,
    /// The artefact amplitude of every trial, mm.
    pub artifact_mm: Vec<f64>,
    /// The peak MCP flexion of the index finger in every trial, degrees: one
    /// view of how much the motion varied.
    pub index_mcp_peak_deg: Vec<f64>,
}

/// The paper's Fig. 9 figures quoted in its text, for `method` (esm or cfs),
/// `joint` and `quantity` (centre mm, or flexion axis degrees). The figure
/// itself is a bar chart of the wrist, thumb, index and middle fingers; only
/// these values are given as numbers.
pub fn paper_value(method: CalMethod, joint: JointId, quantity: Quantity) -> Option<f64> {
    use Finger::{Index, Middle};
    use JointId::{Dip, Mcp, Pip, ThumbTm, Wrist};
    let v = match (method, quantity, joint) {
        (CalMethod::Cfs, Quantity::Center, Wrist) => 9.04,
        (CalMethod::Cfs, Quantity::Center, Mcp(Index)) => 1.88,
        (CalMethod::Cfs, Quantity::Center, Pip(Index)) => 4.47,
        (CalMethod::Cfs, Quantity::Center, Dip(Index)) => 5.34,
        (CalMethod::Cfs, Quantity::Flexion, Wrist) => 3.64,
        (CalMethod::Cfs, Quantity::Flexion, Pip(Index)) => 2.21,
        (CalMethod::Cfs, Quantity::Flexion, Dip(Index)) => 3.82,
        (CalMethod::Esm, Quantity::Center, Wrist) => 3.06,
        (CalMethod::Esm, Quantity::Center, ThumbTm) => 0.48,
        (CalMethod::Esm, Quantity::Center, Mcp(Index)) => 0.34,
        (CalMethod::Esm, Quantity::Center, Mcp(Middle)) => 0.39,
        (CalMethod::Esm, Quantity::Center, Pip(Index)) => 1.54,
        (CalMethod::Esm, Quantity::Center, Pip(Middle)) => 1.89,
        (CalMethod::Esm, Quantity::Center, Dip(Index)) => 2.18,
        (CalMethod::Esm, Quantity::Center, Dip(Middle)) => 2.26,
        (CalMethod::Esm, Quantity::Flexion, Pip(Index)) => 0.40,
        (CalMethod::Esm, Quantity::Flexion, Dip(Index)) => 0.80,
        _ => return None,
    };
    Some(v)
}

/// Every value of [`paper_value`]: (method, joint, quantity, value), ESM first.
pub fn paper_values() -> Vec<(CalMethod, JointId, Quantity, f64)> {
    let mut out = Vec::new();
    for m in [CalMethod::Esm, CalMethod::Cfs] {
        for q in [Quantity::Center, Quantity::Flexion] {
            for j in JointId::all() {
                if let Some(v) = paper_value(m, j, q) {
                    out.push((m, j, q, v));
                }
            }
        }
    }
    out
}

/// What one calibration gave.
type Outcome = Result<ModelJson, String>;

/// Runs Fig. 9 on the current rayon pool (wrap the call in
/// `ThreadPool::install` to choose the thread count), calling `progress`
/// once per finished calibration, from any thread. The results do not
/// depend on the number of threads.
///
/// # Errors
/// [`crate::ErrorKind::Request`] for settings the simulator refuses (see
/// [`Fig9Settings::sim_options`] and [`simulate`]), naming the trial. A
/// calibration that fails is not an error of the run: it is a failure of its
/// method, in [`MethodResult::failures`].
pub fn run(settings: &Fig9Settings, progress: &(dyn Fn() + Sync)) -> Result<Fig9Result, Error> {
    let hand = VirtualHand::adult_male_right();
    let protocol = Protocol::paper42(Side::Right);
    let sims: Vec<SimTrial> = (0..settings.trials)
        .into_par_iter()
        .map(|t| {
            let opts = settings.sim_options(t)?;
            simulate(&hand, &opts, &protocol)
                .map_err(|e| Error::new(e.kind(), format!("fig9 trial {t}: {e}")))
        })
        .collect::<Result<_, _>>()?;
    let units: Vec<(usize, usize)> = (0..settings.trials)
        .flat_map(|t| (0..settings.methods.len()).map(move |m| (t, m)))
        .collect();
    let outcomes: Vec<Outcome> = units
        .par_iter()
        .map(|&(t, k)| {
            let opts = CalibrationOptions {
                method: settings.methods[k],
                seed: es_seed(settings.trial_seed(t)),
                // The paper's estimators throughout (as Table 2).
                ball_centers: crate::calibrate::BallCenters::Markers,
                hinge_axes: crate::calibrate::HingeAxes::Markers,
                ..CalibrationOptions::default()
            };
            let out = calibrate(&sims[t].markers, &protocol, &opts)
                .map_err(|e| format!("trial {t}: {e}"));
            progress();
            out
        })
        .collect();
    let mut methods = Vec::new();
    for (k, &method) in settings.methods.iter().enumerate() {
        let mut models = Vec::new();
        let mut trials = Vec::new();
        let mut failures = Vec::new();
        for ((t, _), o) in units.iter().zip(&outcomes).filter(|((_, m), _)| *m == k) {
            match o {
                Ok(m) => {
                    models.push((format!("trial-{t}"), m.clone()));
                    trials.push(*t);
                }
                Err(e) => failures.push((*t, e.clone())),
            }
        }
        let (rep, acc) = if models.len() >= 2 {
            let rep = repeatability(&models)?;
            // Every trial has the same truth (one hand, one rest pose at frame 0);
            // the reference trial's is used.
            let acc = accuracy(&rep, &models[0].1, &sims[trials[0]].truth)?;
            (Some(rep), acc)
        } else {
            (None, Vec::new())
        };
        methods.push(MethodResult {
            method,
            trials,
            failures,
            repeatability: rep,
            accuracy: acc,
        });
    }
    let index_mcp = JointId::Mcp(Finger::Index);
    let index_mcp_peak_deg = sims
        .iter()
        .map(|s| {
            s.true_angles
                .iter()
                .find(|a| a.joint == index_mcp)
                .map_or(f64::NAN, |a| {
                    a.flexion_deg.iter().copied().fold(f64::NAN, f64::max)
                })
        })
        .collect();
    Ok(Fig9Result {
        artifact_mm: (0..settings.trials)
            .map(|t| settings.artifact_of(t))
            .collect(),
        index_mcp_peak_deg,
        settings: settings.clone(),
        methods,
    })
}

impl Fig9Result {
    /// The results of `method`, if it ran.
    pub fn method(&self, method: CalMethod) -> Option<&MethodResult> {
        self.methods.iter().find(|m| m.method == method)
    }

    /// The measures of `method` at `joint` for `quantity`, if there are any.
    pub fn measures(
        &self,
        method: CalMethod,
        joint: JointId,
        quantity: Quantity,
    ) -> Option<Measures> {
        self.method(method)?.measures(joint, quantity)
    }

    /// The spread of `method` at `joint` for `quantity`; NaN if none.
    pub fn spread(&self, method: CalMethod, joint: JointId, quantity: Quantity) -> f64 {
        self.measures(method, joint, quantity)
            .map_or(f64::NAN, |m| m.spread)
    }

    /// Failed calibrations over every method.
    pub fn failures(&self) -> usize {
        self.methods.iter().map(|m| m.failures.len()).sum()
    }

    /// The results as CSV with the columns of [`CSV_HEADER`]: method-major,
    /// then joints in the order of [`JointId::all`], then the quantities
    /// (`center_mm`, `flexion_deg`, and `abduction_deg` for 2-DoF joints);
    /// `trials` is the number of trials the numbers are over; `spread` is the
    /// repeatability, `rms_error` and `bias` the accuracy against the truth.
    pub fn csv(&self) -> String {
        let mut out = format!("{CSV_HEADER}\n");
        for m in &self.methods {
            for j in JointId::all() {
                for q in Quantity::ALL {
                    if let Some(x) = m.measures(j, q) {
                        let _ = writeln!(
                            out,
                            "{},{},{},{},{},{},{}",
                            m.method,
                            j,
                            q.csv_name(),
                            x.n,
                            number(x.spread),
                            number(x.rms_error),
                            number(x.bias)
                        );
                    }
                }
            }
        }
        out
    }
}

impl Fig9Result {
    /// The results as an SVG dot plot in the manner of the paper's Fig. 9:
    /// two panels (centre spread, flexion-axis spread), one column per joint,
    /// a log y axis; per method, our spread as a filled dot and our RMS error
    /// against the truth as an open circle; the paper's values as open squares.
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

fn chart(r: &Fig9Result) -> String {
    const W: f64 = 1130.0;
    const PANEL_H: f64 = 300.0;
    const LEFT: f64 = 80.0;
    const RIGHT: f64 = 220.0;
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
        r#"<text x="{LEFT}" y="22" font-size="15" font-weight="bold">Fig. 9: repeatability over trials of one virtual subject, and accuracy</text>"#
    );
    let _ = writeln!(
        s,
        r##"<text x="{LEFT}" y="40" fill="#444">{} trials, {} s at {} Hz, noise {} mm ({}), dorsum artefact {} mm ±{:.0}%, motion varied (amplitude ±{:.0}%, timing {:.0}%), seed {}</text>"##,
        st.trials,
        st.duration_s,
        st.rate_hz,
        st.noise_mm,
        st.noise_model,
        st.artifact_mm,
        100.0 * st.artifact_variation,
        100.0 * st.motion.amplitude,
        100.0 * st.motion.timing,
        st.seed
    );
    let x0 = LEFT;
    let x1 = W - RIGHT;
    let col_w = (x1 - x0) / joints.len() as f64;
    for (p, q) in [Quantity::Center, Quantity::Flexion]
        .into_iter()
        .enumerate()
    {
        let y0 = TOP + p as f64 * (PANEL_H + GAP);
        let y1 = y0 + PANEL_H;
        let mut vals: Vec<f64> = Vec::new();
        for m in &r.methods {
            for j in &joints {
                if let Some(x) = m.measures(*j, q) {
                    vals.extend([x.spread, x.rms_error]);
                }
            }
        }
        vals.extend(paper_values().into_iter().filter(|v| v.2 == q).map(|v| v.3));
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
            match q {
                Quantity::Center => "joint centre: spread over trials and RMS error (mm)",
                _ => "flexion axis: spread over trials and RMS error (deg)",
            }
        );
        let mut d = dlo as i32;
        while d <= dhi as i32 {
            let y = ymap(10f64.powi(d));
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
            let label = j
                .id()
                .replace("thumb_", "thumb ")
                .replace('_', " ")
                .to_uppercase();
            let (digit, joint) = label.split_once(' ').unwrap_or((label.as_str(), ""));
            let _ = writeln!(
                s,
                r#"<text x="{cx:.1}" y="{:.1}" text-anchor="middle" font-size="10">{digit}<tspan x="{cx:.1}" dy="12">{joint}</tspan></text>"#,
                y1 + 14.0
            );
            let n = r.methods.len().max(1) as f64;
            for (k, m) in r.methods.iter().enumerate() {
                let x = cx + (k as f64 - (n - 1.0) / 2.0) * col_w / (n + 1.0);
                if let Some(v) = m.measures(*j, q) {
                    if v.spread.is_finite() && v.spread > 0.0 {
                        let _ = writeln!(
                            s,
                            r#"<circle cx="{x:.1}" cy="{:.1}" r="4" fill="{}"><title>{} {j} spread {:.3}</title></circle>"#,
                            ymap(v.spread),
                            colour(m.method),
                            m.method,
                            v.spread
                        );
                    }
                    if v.rms_error.is_finite() && v.rms_error > 0.0 {
                        let _ = writeln!(
                            s,
                            r#"<circle cx="{x:.1}" cy="{:.1}" r="5" fill="none" stroke="{}" stroke-width="1.4"><title>{} {j} RMS error {:.3}</title></circle>"#,
                            ymap(v.rms_error),
                            colour(m.method),
                            m.method,
                            v.rms_error
                        );
                    }
                }
                if let Some(pv) = paper_value(m.method, *j, q) {
                    let _ = writeln!(
                        s,
                        r#"<rect x="{:.1}" y="{:.1}" width="10" height="10" fill="none" stroke="{}" stroke-width="1.6"><title>paper {} {j} {pv}</title></rect>"#,
                        x - 5.0,
                        ymap(pv) - 5.0,
                        colour(m.method),
                        m.method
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
            r#"<text x="{:.1}" y="{ly:.1}">ours, {}, spread</text>"#,
            lx + 18.0,
            m.method
        );
        ly += 20.0;
        let _ = writeln!(
            s,
            r#"<circle cx="{:.1}" cy="{:.1}" r="5" fill="none" stroke="{}" stroke-width="1.4"/>"#,
            lx + 6.0,
            ly - 4.0,
            colour(m.method)
        );
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{ly:.1}">ours, {}, RMS error</text>"#,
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
            r#"<text x="{:.1}" y="{ly:.1}">paper, {m}, spread</text>"#,
            lx + 18.0
        );
    }
    s.push_str("</svg>\n");
    s
}
