//! `handkin`: centres and axes of rotation of the hand's joints from skin markers.
//!
//! Every subcommand prints a summary for a person, or one JSON object on
//! stdout with `--json`. Errors go to stderr, naming the file, marker or
//! frame, with exit code 2. A batch (`calibrate` or `angles` with several
//! files or `--out-dir`) in which some file failed exits with code 1. See
//! `handkin help <command>`.

mod angles_cmd;
mod batch;
mod bounds;
mod calibrate_cmd;
mod coverage_cmd;
mod demo;
mod export;
mod filter_cmd;
mod fit_cmd;
mod inspect;
mod repeatability_cmd;
mod reproduce;
mod simulate;
mod trial_args;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Functional calibration of the hand from skin-marker motion capture
/// (Cerveri et al., Ann. Biomed. Eng. 2005). Millimetres; angles in degrees at the edges.
#[derive(Debug, Parser)]
#[command(name = "handkin", version, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Fit the centre of rotation of markers on one segment.
    Center(fit_cmd::CenterArgs),
    /// Fit the hinge axis of rotation of markers on one segment.
    Axis(fit_cmd::AxisArgs),
    /// Calibrate the hand model (all 16 joints) from one trial, or from each of many (--out-dir).
    Calibrate(calibrate_cmd::CalibrateArgs),
    /// Print or check a marker protocol.
    Protocol(calibrate_cmd::ProtocolArgs),
    /// Write the trial plus virtual markers at the model's joint centres and axis ends (TRC or C3D).
    ExportMarkers(export::ExportArgs),
    /// Run the built-in example: the virtual hand calibrated and checked against its truth (--joint: one phalanx, every method).
    Demo(demo::DemoArgs),
    /// Describe a marker file: format, frames, rate, units, labels, gaps.
    Inspect(inspect::InspectArgs),
    /// Reproduce the paper's validation: Fig. 7, Fig. 8, Table 1 (single joints), Table 2 (the whole hand) and Fig. 9 (repeatability).
    Reproduce(reproduce::ReproduceArgs),
    /// Repeatability of every joint over several trials of one subject (--windows: of one centre over one trial).
    Repeatability(repeatability_cmd::RepeatabilityArgs),
    /// Check the confidence regions: how often they hold the truth over simulated trials.
    Coverage(coverage_cmd::CoverageArgs),
    /// Simulate a whole-hand trial of the virtual hand, with its true model and angles.
    Simulate(simulate::SimulateArgs),
    /// Measure joint angles in any trial, or in each of many (--out-dir), with a calibrated model.
    Angles(angles_cmd::AnglesArgs),
    /// Low-pass filter (and optionally trim) a trial and write it as TRC or C3D.
    Filter(filter_cmd::FilterArgs),
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Center(a) => fit_cmd::center(&a),
        Command::Axis(a) => fit_cmd::axis(&a),
        Command::Calibrate(a) => calibrate_cmd::run(&a),
        Command::Protocol(a) => calibrate_cmd::protocol(&a),
        Command::Demo(a) => demo::run(&a),
        Command::ExportMarkers(a) => export::run(&a),
        Command::Inspect(a) => inspect::run(&a),
        Command::Reproduce(a) => reproduce::run(&a),
        Command::Repeatability(a) => repeatability_cmd::run(&a),
        Command::Simulate(a) => simulate::run(&a),
        Command::Coverage(a) => coverage_cmd::run(&a),
        Command::Angles(a) => angles_cmd::run(&a),
        Command::Filter(a) => filter_cmd::run(&a),
    }
}

/// The exit status of a Unix tool killed by SIGPIPE (128 + 13).
const BROKEN_PIPE_STATUS: i32 = 141;

/// Whether a panic's message is `print!`'s on a closed standard output
/// (`handkin protocol --check FILE | head`).
fn is_broken_pipe(info: &std::panic::PanicHookInfo<'_>) -> bool {
    let payload = info.payload();
    let text = payload
        .downcast_ref::<String>()
        .map(String::as_str)
        .or_else(|| payload.downcast_ref::<&str>().copied())
        .unwrap_or("");
    text.contains("failed printing to stdout") && text.contains("Broken pipe")
}

fn main() -> ExitCode {
    // A reader that closes the pipe early ends the output, as it would any
    // Unix tool's: quietly, with SIGPIPE's status, not a panic's trace.
    let default_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        if is_broken_pipe(info) {
            std::process::exit(BROKEN_PIPE_STATUS);
        }
        default_hook(info);
    }));
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // A batch whose files did not all succeed: each file's error is
            // in its table already (and on stderr), so only the count here.
            if let Some(failed) = e.downcast_ref::<batch::Failed>() {
                eprintln!("handkin: {failed}");
                return ExitCode::from(1);
            }
            eprintln!("handkin: error: {e}");
            for cause in e.chain().skip(1) {
                eprintln!("  caused by: {cause}");
            }
            ExitCode::from(2)
        }
    }
}
