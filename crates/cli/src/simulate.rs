//! `handkin simulate`: a whole-hand trial of the virtual hand with its truth
//! (Cerveri et al. 2005, Experimental Validation, "Kinematic Chain").
//!
//! Writes three files into `--out` (created if missing), each to a temporary
//! file in that directory and then renamed, so that a reader never sees half
//! a file:
//! - `trial.trc`: the 42 markers of the paper's protocol, mm;
//! - `truth.json`: the true model, in the schema `handkin calibrate` writes
//!   (`method: "truth"`);
//! - `angles.csv`: the true joint angles of every frame, degrees.
//!
//! The hand, its motion and the noise are described in
//! [`handkin::virtual_hand`]. `--motion` picks the articulated motion:
//! `phased` (the default, [`HandMotion::standard`]: the paper's phases, one
//! degree of freedom at a time) or `coupled` ([`HandMotion::coupled`] seeded
//! with `--seed`: every degree of freedom moving through the whole trial in
//! overlapping excursions). `--subject SEED` simulates
//! [`VirtualHand::subject`] instead of the adult male hand.

use std::path::PathBuf;

use anyhow::Context as _;
use handkin::model::Side;
use handkin::protocol::Protocol;
use handkin::sim::NoiseModel;
use handkin::virtual_hand::{self, HandMotion, SimOptions, VirtualHand};

/// Arguments of `handkin simulate`.
#[derive(Debug, clap::Args)]
pub struct SimulateArgs {
    /// Directory for trial.trc, truth.json and angles.csv (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Seed of the random noise (and of the coupled motion): the same seed gives the same files.
    #[arg(long, default_value_t = virtual_hand::DEFAULT_SEED)]
    pub seed: u64,
    /// The articulated motion: phased (the paper's phases, one degree of freedom at a time) or
    /// coupled (every degree of freedom moving through the whole trial in overlapping
    /// excursions, with the wrist's dart-thrower coupling and the DIPs following the PIPs;
    /// drawn from --seed).
    #[arg(long, default_value = "phased", value_parser = parse_motion)]
    pub motion: MotionKind,
    /// Simulate a varied subject drawn from this seed (hand size, joint axes, marker placement,
    /// 2-DoF conventions, TM axes angle) instead of the adult male hand.
    #[arg(long, value_name = "SEED")]
    pub subject: Option<u64>,
    /// Random noise amplitude on every marker coordinate, mm.
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    pub noise: f64,
    /// Amplitude of the four dorsum markers' displacement, in phase with the little finger's flexion, mm.
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    pub artifact: f64,
    /// Noise model: half (uniform ±a/2), full (uniform ±a) or gauss (sd a).
    #[arg(long, default_value = "half")]
    pub noise_model: NoiseModel,
    /// Which hand: right, or left (the mirror image of the right).
    #[arg(long, default_value = "right", value_parser = parse_side)]
    pub side: Side,
    /// Duration, s (the motion's phases scale with it).
    #[arg(long, default_value_t = virtual_hand::NOMINAL_DURATION_S)]
    pub duration: f64,
    /// Sampling rate, Hz.
    #[arg(long, default_value_t = 100.0)]
    pub rate: f64,
}

/// The articulated motion of `handkin simulate --motion`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MotionKind {
    /// [`HandMotion::standard`]: the paper's phases (the default).
    Phased,
    /// [`HandMotion::coupled`], seeded with `--seed`.
    Coupled,
}

impl MotionKind {
    fn name(self) -> &'static str {
        match self {
            Self::Phased => "phased",
            Self::Coupled => "coupled",
        }
    }
}

fn parse_motion(s: &str) -> Result<MotionKind, String> {
    match s.to_ascii_lowercase().as_str() {
        "phased" => Ok(MotionKind::Phased),
        "coupled" => Ok(MotionKind::Coupled),
        _ => Err(format!("unknown motion {s:?} (expected phased or coupled)")),
    }
}

fn parse_side(s: &str) -> Result<Side, String> {
    match s.to_ascii_lowercase().as_str() {
        "right" => Ok(Side::Right),
        "left" => Ok(Side::Left),
        _ => Err(format!("unknown side {s:?} (expected right or left)")),
    }
}

fn side_name(side: Side) -> &'static str {
    match side {
        Side::Right => "right",
        Side::Left => "left",
    }
}

/// Runs `handkin simulate`.
pub fn run(args: &SimulateArgs) -> anyhow::Result<()> {
    if !(args.noise.is_finite() && args.noise >= 0.0) {
        anyhow::bail!(
            "--noise must be a finite number of mm, 0 or more, not {}",
            args.noise
        );
    }
    if !args.artifact.is_finite() {
        anyhow::bail!(
            "--artifact must be a finite number of mm, not {}",
            args.artifact
        );
    }
    if !(args.duration.is_finite() && args.duration > 0.0) {
        anyhow::bail!(
            "--duration must be a positive number of seconds, not {}",
            args.duration
        );
    }
    if !(args.rate.is_finite() && args.rate > 0.0) {
        anyhow::bail!("--rate must be a positive number of Hz, not {}", args.rate);
    }
    crate::bounds::frames(args.duration, args.rate)?;
    crate::bounds::outputs(&[], &[], &[("--out", &args.out)])?;
    let mut hand = match args.subject {
        Some(seed) => VirtualHand::subject(seed),
        None => VirtualHand::adult_male_right(),
    };
    if args.side == Side::Left {
        hand = hand.mirrored();
    }
    let protocol = Protocol::paper42(args.side);
    let opts = SimOptions {
        duration_s: args.duration,
        rate_hz: args.rate,
        noise_mm: args.noise,
        noise_model: args.noise_model,
        artifact_mm: args.artifact,
        seed: args.seed,
        motion: match args.motion {
            MotionKind::Phased => HandMotion::standard(),
            MotionKind::Coupled => HandMotion::coupled(args.seed),
        },
    };
    let subject = match args.subject {
        Some(seed) => format!("subject {seed}, {:.1} mm long", hand.hand_length_mm),
        None => "adult male".to_string(),
    };
    let trial = virtual_hand::simulate(&hand, &opts, &protocol)?;

    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create directory {}", args.out.display()))?;
    let trc = args.out.join("trial.trc");
    let truth = args.out.join("truth.json");
    let angles = args.out.join("angles.csv");

    handkin::io::write_trc(&trial.markers, &trc)?;
    println!(
        "wrote {}: {} markers, {} frames at {} Hz ({} hand, {}; {} motion; noise {} mm {}, dorsum artefact {} mm, seed {})",
        trc.display(),
        trial.markers.n_markers(),
        trial.markers.n_frames(),
        args.rate,
        side_name(args.side),
        subject,
        args.motion.name(),
        args.noise,
        args.noise_model,
        args.artifact,
        args.seed
    );

    let mut json =
        serde_json::to_string_pretty(&trial.truth).context("cannot serialise the truth")?;
    json.push('\n');
    crate::calibrate_cmd::write_atomic(&truth, json.as_bytes())?;
    println!(
        "wrote {}: {} joints, {} segments (method {}, protocol {}, reference frame {})",
        truth.display(),
        trial.truth.joints.len(),
        trial.truth.segments.len(),
        trial.truth.method,
        trial.truth.protocol,
        trial.truth.reference_frame
    );

    crate::calibrate_cmd::write_atomic(&angles, trial.angles_csv().as_bytes())?;
    let n_angles: usize = trial.true_angles.iter().map(|a| a.joint.dof()).sum();
    println!(
        "wrote {}: {} angles of {} joints, {} frames, degrees",
        angles.display(),
        n_angles,
        trial.true_angles.len(),
        trial.markers.n_frames()
    );
    Ok(())
}
