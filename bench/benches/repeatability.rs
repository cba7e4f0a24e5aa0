//! Median wall time of the repeatability of 25 whole-hand trials with
//! `geometric` (issue 8: at most 2 s on 2 cores).
//!
//! Run with `cargo bench -p handkin-bench --bench repeatability`. No timing
//! framework. The 25 trials are those of `reproduce fig9` (the virtual hand,
//! 15 s at 100 Hz, 42 markers, noise, varied motion and dorsum artefact),
//! simulated once before any timing. One repetition is what `handkin
//! repeatability` does after reading its files: every trial calibrated, in
//! parallel on rayon's global pool ([`calibrate_trials`]), then the
//! alignment and the spreads ([`repeatability`]). A second line times the
//! same with the reading of the 25 trials from TRC files written to a
//! temporary directory, as the command runs on a user's files. Each case is
//! warmed up once, then repeated at least five times and for about ten
//! seconds; the median wall time is printed with the thread count and its
//! ratio to the 2 s target, and beside it the median CPU time (Linux) and
//! that divided by the threads: the wall time on idle cores if the work
//! splits evenly, which tells a slow run on a shared machine from slow code. `RAYON_NUM_THREADS` sets the threads (default: every
//! core). `-- quick` repeats each case five times only.

use std::hint::black_box;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use handkin::calibrate::{CalMethod, CalibrationOptions};
use handkin::experiments::fig9::Fig9Settings;
use handkin::io::MarkerData;
use handkin::model::Side;
use handkin::protocol::Protocol;
use handkin::repeatability::{calibrate_trials, repeatability};
use handkin::virtual_hand::{VirtualHand, simulate};
use rayon::prelude::*;

/// The target for 25 trials, seconds.
const TARGET_S: f64 = 2.0;
/// Trials per repetition.
const TRIALS: usize = 25;

/// CPU time of this process so far (user + system, every thread), seconds,
/// from `/proc/self/stat` in ticks of 1/100 s (Linux's usual USER_HZ); `None`
/// elsewhere.
fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // The command name is in parentheses and may hold spaces: count fields after it.
    let rest = &stat[stat.rfind(')')? + 1..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let utime: f64 = fields.get(11)?.parse().ok()?;
    let stime: f64 = fields.get(12)?.parse().ok()?;
    Some((utime + stime) / 100.0)
}

/// The median of a non-empty list.
fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Warms up once, then times at least five repetitions, filling about
/// `fill`; returns the median wall time, the median CPU time (NaN where it
/// cannot be read) and the count.
fn median_time(fill: Duration, mut f: impl FnMut()) -> (f64, f64, usize) {
    f();
    let start = Instant::now();
    let mut wall = Vec::new();
    let mut cpu = Vec::new();
    while wall.len() < 5 || start.elapsed() < fill {
        let c = cpu_seconds();
        let t = Instant::now();
        f();
        wall.push(t.elapsed().as_secs_f64());
        cpu.push(cpu_seconds().zip(c).map_or(f64::NAN, |(b, a)| b - a));
    }
    let n = wall.len();
    (median(&mut wall), median(&mut cpu), n)
}

/// Calibrates every trial and measures the spreads; panics on a failure, which
/// the simulated trials never give.
fn run(trials: &[(String, &MarkerData)], protocol: &Protocol, opts: &CalibrationOptions) {
    let models: Vec<_> = calibrate_trials(trials, protocol, opts)
        .into_iter()
        .map(|(name, r)| (name, r.expect("a simulated trial calibrates")))
        .collect();
    let rep = repeatability(&models).expect("25 models of one hand");
    assert_eq!(rep.joints.len(), 16);
    black_box(rep);
}

fn main() {
    let quick = std::env::args().any(|a| a == "quick");
    let fill = Duration::from_secs(if quick { 0 } else { 10 });
    let protocol = Protocol::paper42(Side::Right);
    let hand = VirtualHand::adult_male_right();
    let settings = Fig9Settings::default();
    let sims: Vec<MarkerData> = (0..TRIALS)
        .into_par_iter()
        .map(|t| {
            let opts = settings
                .sim_options(t)
                .expect("the default settings are valid");
            simulate(&hand, &opts, &protocol)
                .expect("the virtual hand simulates")
                .markers
        })
        .collect();
    let trials: Vec<(String, &MarkerData)> = sims
        .iter()
        .enumerate()
        .map(|(t, d)| (format!("trial-{t}"), d))
        .collect();
    let opts = CalibrationOptions {
        method: CalMethod::Geometric,
        ..CalibrationOptions::default()
    };
    let threads = rayon::current_num_threads();
    println!(
        "repeatability: {TRIALS} trials of {} frames × {} markers (fig9's trials), geometric, {threads} thread{}",
        sims[0].n_frames(),
        sims[0].labels.len(),
        if threads == 1 { "" } else { "s" }
    );
    println!(
        "{:<34} {:>9} {:>5} {:>9} {:>7} {:>11} {:>13}",
        "case", "median s", "reps", "target s", "ratio", "median CPU s", "CPU/threads s"
    );
    let line = |case: &str, (wall, cpu, reps): (f64, f64, usize)| {
        println!(
            "{case:<34} {wall:>9.3} {reps:>5} {TARGET_S:>9.1} {:>7} {cpu:>11.2} {:>13.2}",
            format!("×{:.2}", wall / TARGET_S),
            cpu / threads as f64
        );
    };
    line(
        "calibrate 25 + repeatability",
        median_time(fill, || run(&trials, &protocol, &opts)),
    );

    // The same from files, as `handkin repeatability *.trc` runs.
    let dir = std::env::temp_dir().join(format!(
        "handkin-bench-repeatability-{}",
        std::process::id()
    ));
    std::fs::create_dir_all(&dir).expect("a temporary directory");
    let paths: Vec<PathBuf> = sims
        .iter()
        .enumerate()
        .map(|(t, d)| {
            let p = dir.join(format!("trial-{t}.trc"));
            handkin::io::write_trc(d, &p).expect("the trial is written");
            p
        })
        .collect();
    let from_files = median_time(fill, || {
        let read: Vec<(String, MarkerData)> = paths
            .par_iter()
            .map(|p| {
                (
                    p.display().to_string(),
                    handkin::io::read_markers(p).expect("the trial reads back"),
                )
            })
            .collect();
        let trials: Vec<(String, &MarkerData)> = read.iter().map(|(n, d)| (n.clone(), d)).collect();
        run(&trials, &protocol, &opts);
    });
    line("read 25 TRC + calibrate + repeat.", from_files);
    let _ = std::fs::remove_dir_all(&dir);
}
