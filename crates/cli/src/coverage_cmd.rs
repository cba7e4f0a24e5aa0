//! `handkin coverage`: are the confidence regions honest? Over N simulated
//! trials of the virtual hand, how often each joint's 95% region held the
//! truth (see [`handkin::coverage`]).

use std::path::PathBuf;

use handkin::calibrate::{CalMethod, CalibrationOptions};
use handkin::coverage::coverage;
use handkin::model::Side;
use handkin::protocol::Protocol;
use handkin::virtual_hand::{SimOptions, VirtualHand};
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
    /// Random noise amplitude, mm.
    #[arg(long, default_value_t = 1.0)]
    pub noise: f64,
    /// Dorsum artefact amplitude, mm.
    #[arg(long, default_value_t = 1.0)]
    pub artifact: f64,
    /// Seed of the first trial's noise; trial k uses seed + k.
    #[arg(long, default_value_t = 2005)]
    pub sim_seed: u64,
    /// Base seed of the calibration and its bootstrap.
    #[arg(long, default_value_t = DEFAULT_SEED)]
    pub seed: u64,
    /// Write the Markdown table here as well.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Runs `handkin coverage`.
pub fn run(a: &CoverageArgs) -> anyhow::Result<()> {
    crate::bounds::count("--trials", a.trials, crate::bounds::MAX_TRIALS)?;
    crate::bounds::count("--bootstrap", a.bootstrap, crate::bounds::MAX_BOOTSTRAP)?;
    if let Some(out) = &a.out {
        crate::bounds::outputs(&[], &[("--out", out)], &[])?;
    }
    for (name, v) in [("--noise", a.noise), ("--artifact", a.artifact)] {
        if !(v.is_finite() && v >= 0.0) {
            anyhow::bail!("{name} {v} must be a non-negative number of mm");
        }
    }
    let protocol = Protocol::paper42(Side::Right);
    let sim = SimOptions {
        noise_mm: a.noise,
        artifact_mm: a.artifact,
        seed: a.sim_seed,
        ..SimOptions::default()
    };
    let cal = CalibrationOptions {
        method: a.method,
        seed: a.seed,
        bootstrap: a.bootstrap,
        ..CalibrationOptions::default()
    };
    let start = std::time::Instant::now();
    let c = coverage(
        &VirtualHand::adult_male_right(),
        &protocol,
        &sim,
        &cal,
        a.trials,
    )?;
    let text = format!(
        "Coverage of the 95% regions over {} trials of the virtual hand ({} noise {} mm, artefact {} mm; {}, \
         {} bootstrap replicates), {:.1} s:\n\n{}",
        c.trials,
        sim.noise_model,
        a.noise,
        a.artifact,
        a.method,
        a.bootstrap,
        start.elapsed().as_secs_f64(),
        c.markdown()
    );
    print!("{text}");
    if let Some(out) = &a.out {
        write_atomic(out, text.as_bytes())?;
    }
    Ok(())
}
