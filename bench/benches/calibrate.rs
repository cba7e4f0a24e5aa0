//! Median wall time of one whole-hand calibration (issue 4): one simulated
//! 15 s, 100 Hz, 42-marker trial of the virtual hand, calibrated with each
//! method.
//!
//! Run with `cargo bench -p handkin-bench --bench calibrate`. No timing
//! framework: the trial is simulated once; each method is warmed up, then
//! timed over enough repetitions to fill about two seconds, and the median
//! is printed with its ratio to the target (esm ≤ 100 ms, geometric
//! ≤ 20 ms; cfs and chain have none). One thread for the hierarchical
//! methods, which are serial; the whole-chain fit uses every core.
//! Method names after `--` (e.g. `-- esm`) time only those methods, which
//! is handy under a profiler.

use std::hint::black_box;
use std::time::{Duration, Instant};

use handkin::calibrate::{CalMethod, CalibrationOptions, calibrate};
use handkin::model::Side;
use handkin::protocol::Protocol;
use handkin::virtual_hand::{SimOptions, VirtualHand, simulate};

/// Warms up with two runs, then times repetitions filling about `fill`; returns the median and the count.
fn median_time(fill: Duration, mut f: impl FnMut()) -> (Duration, usize) {
    f();
    let start = Instant::now();
    f();
    let once = start.elapsed().max(Duration::from_micros(1));
    let reps = ((fill.as_secs_f64() / once.as_secs_f64()) as usize).clamp(5, 10_000);
    let mut times: Vec<Duration> = (0..reps)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed()
        })
        .collect();
    times.sort();
    (times[reps / 2], reps)
}

fn main() {
    let protocol = Protocol::paper42(Side::Right);
    let sim = simulate(
        &VirtualHand::adult_male_right(),
        &SimOptions::default(),
        &protocol,
    )
    .expect("the default trial simulates");
    println!(
        "calibrate: one trial, {} frames × {} markers (15 s at 100 Hz, noise 1 mm, artefact 1 mm)",
        sim.markers.n_frames(),
        sim.markers.labels.len()
    );
    println!(
        "{:<10} {:>10} {:>6} {:>10} {:>8}",
        "method", "median ms", "reps", "target ms", "ratio"
    );
    let only: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    for method in CalMethod::EVERY {
        if !only.is_empty() && !only.iter().any(|o| o == method.name()) {
            continue;
        }
        let opts = CalibrationOptions {
            method,
            ..CalibrationOptions::default()
        };
        let (t, reps) = median_time(Duration::from_secs(2), || {
            let model = calibrate(black_box(&sim.markers), &protocol, &opts)
                .expect("the default trial calibrates");
            black_box(model);
        });
        let ms = t.as_secs_f64() * 1e3;
        let target = match method {
            CalMethod::Esm => Some(100.0),
            CalMethod::Geometric => Some(20.0),
            CalMethod::Cfs | CalMethod::Chain => None,
        };
        println!(
            "{:<10} {ms:>10.2} {reps:>6} {:>10} {:>8}",
            method.name(),
            target.map_or("—".to_string(), |v| format!("{v:.0}")),
            target.map_or("—".to_string(), |v| format!("×{:.2}", ms / v))
        );
    }
}
