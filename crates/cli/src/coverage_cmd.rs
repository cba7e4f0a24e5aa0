//! `handkin coverage`: are the confidence regions honest? Over N simulated
//! trials of the virtual hand, how often each joint's 95% region held the
//! truth (see [`handkin::coverage`]).
//!
//! Without `--vary`, the trials are the adult male hand on the phased motion,
//! differing only in their noise seed ([`handkin::coverage::coverage`]).
//! With `--vary`, every trial is another subject, marker placement, coupled
//! motion, artefact and noise, from the `--seeds tune` or `--seeds held-out`
//! set ([`handkin::coverage::coverage_varied`]); the report is per joint
//! class and quantity, with the regions' sizes beside their rates and issue
//! 15's targets. `--json` prints it as JSON instead of Markdown.

use std::path::PathBuf;

use handkin::calibrate::{CalMethod, CalibrationOptions};
use handkin::coverage::{SeedSet, VariedSettings, coverage, coverage_varied};
use handkin::model::Side;
use handkin::protocol::Protocol;
use handkin::virtual_hand::{NOMINAL_DURATION_S, SimOptions, VirtualHand};
use handkin_fit::DEFAULT_SEED;

use crate::calibrate_cmd::write_atomic;

/// Arguments of `handkin coverage`.
#[derive(Debug, clap::Args)]
pub struct CoverageArgs {
    /// Simulated trials (the check uses 100).
    #[arg(long, default_value_t = 100)]
    pub trials: usize,
    /// Bootstrap replicates per trial.
    #[arg(long, default_value_t = handkin::uncertainty::DEFAULT_REPLICATES)]
    pub bootstrap: usize,
    /// The estimator: esm, cfs or geometric.
    #[arg(long, default_value = "esm")]
    pub method: CalMethod,
    /// Random noise amplitude, mm (drawn per trial with --vary).
    #[arg(long, default_value_t = 1.0, conflicts_with = "vary")]
    pub noise: f64,
    /// Dorsum artefact amplitude, mm (drawn per trial with --vary).
    #[arg(long, default_value_t = 1.0, conflicts_with = "vary")]
    pub artifact: f64,
    /// Seed of the first trial's noise; trial k uses seed + k (with --vary the
    /// trial seeds come from --seeds).
    #[arg(long, default_value_t = 2005, conflicts_with = "vary")]
    pub sim_seed: u64,
    /// Base seed of the calibration and its bootstrap (with --vary, every
    /// trial's is derived from it and the trial's seed).
    #[arg(long, default_value_t = DEFAULT_SEED)]
    pub seed: u64,
    /// Duration of every trial, s.
    #[arg(long, default_value_t = NOMINAL_DURATION_S)]
    pub duration: f64,
    /// Sampling rate, Hz.
    #[arg(long, default_value_t = 100.0)]
    pub rate: f64,
    /// Vary the subject, marker placement, motion, artefact, noise and side
    /// per trial (issue 15), and report per joint class.
    #[arg(long)]
    pub vary: bool,
    /// With --vary: the trial seeds, `tune` (0, 1, …) or `held-out`
    /// (1000000, 1000001, …).
    #[arg(long, default_value = "tune", requires = "vary")]
    pub seeds: SeedSet,
    /// With --vary: right hands only (by default half the trials are left hands).
    #[arg(long, requires = "vary")]
    pub right_only: bool,
    /// With --vary: print the report as JSON instead of Markdown.
    #[arg(long, requires = "vary")]
    pub json: bool,
    /// Write the report here as well.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Runs `handkin coverage`.
pub fn run(a: &CoverageArgs) -> anyhow::Result<()> {
    crate::bounds::count("--trials", a.trials, crate::bounds::MAX_TRIALS)?;
    crate::bounds::count("--bootstrap", a.bootstrap, crate::bounds::MAX_BOOTSTRAP)?;
    crate::bounds::frames(a.duration, a.rate)?;
    if let Some(out) = &a.out {
        crate::bounds::outputs(&[], &[("--out", out)], &[])?;
    }
    for (name, v) in [("--noise", a.noise), ("--artifact", a.artifact)] {
        if !(v.is_finite() && v >= 0.0) {
            anyhow::bail!("{name} {v} must be a non-negative number of mm");
        }
    }
    let protocol = Protocol::paper42(Side::Right);
    let cal = CalibrationOptions {
        method: a.method,
        seed: a.seed,
        bootstrap: a.bootstrap,
        ..CalibrationOptions::default()
    };
    let start = std::time::Instant::now();
    let text = if a.vary {
        let settings = VariedSettings {
            duration_s: a.duration,
            rate_hz: a.rate,
            left_hands: !a.right_only,
            ..VariedSettings::new(a.seeds, a.trials)
        };
        let c = coverage_varied(&protocol, &cal, &settings)?;
        let seconds = start.elapsed().as_secs_f64();
        if a.json {
            let mut v = c.json();
            v["seconds"] = serde_json::json!(seconds);
            format!("{}\n", serde_json::to_string_pretty(&v)?)
        } else {
            format!(
                "{}\n{:.1} s in all, {:.2} s per trial (wall time, on this machine).\n",
                c.markdown(),
                seconds,
                seconds / c.trials.len() as f64
            )
        }
    } else {
        let sim = SimOptions {
            duration_s: a.duration,
            rate_hz: a.rate,
            noise_mm: a.noise,
            artifact_mm: a.artifact,
            seed: a.sim_seed,
            ..SimOptions::default()
        };
        let c = coverage(
            &VirtualHand::adult_male_right(),
            &protocol,
            &sim,
            &cal,
            a.trials,
        )?;
        // Said only when not the default, so that the default text stays as it was.
        let nominal = SimOptions::default();
        let length = if (sim.duration_s, sim.rate_hz) == (nominal.duration_s, nominal.rate_hz) {
            String::new()
        } else {
            format!(", {} s at {} Hz", a.duration, a.rate)
        };
        format!(
            "Coverage of the 95% regions over {} trials of the virtual hand ({} noise {} mm, artefact {} mm{length}; {}, \
             {} bootstrap replicates), {:.1} s:\n\n{}",
            c.trials,
            sim.noise_model,
            a.noise,
            a.artifact,
            a.method,
            a.bootstrap,
            start.elapsed().as_secs_f64(),
            c.markdown()
        )
    };
    print!("{text}");
    if let Some(out) = &a.out {
        write_atomic(out, text.as_bytes())?;
    }
    Ok(())
}
