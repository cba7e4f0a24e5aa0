//! Frames per second of `handkin angles`: every joint of a 1500-frame trial,
//! the segments' pose fitting included (issue 6 asks for 10,000 or more);
//! and through a chain model, by inverse kinematics (issue 13 asks for 5000).
//!
//! Run with `cargo bench -p handkin-bench --bench angles`. The trial is the
//! virtual hand's standard motion at 100 Hz with the paper's noise, measured
//! with its true model; the model is prepared once (label look-up), as
//! `handkin angles` does for one file. Each repetition is timed; the median
//! is printed.

use std::hint::black_box;
use std::time::{Duration, Instant};

use handkin::angles::{Measurer, measure};
use handkin::calibrate::{CalMethod, CalibrationOptions, calibrate};
use handkin::model::Side;
use handkin::protocol::Protocol;
use handkin::virtual_hand::{SimOptions, VirtualHand, simulate};

fn median(mut f: impl FnMut(), budget: Duration) -> (Duration, usize) {
    f();
    let start = Instant::now();
    let mut times = Vec::new();
    while times.len() < 5 || (start.elapsed() < budget && times.len() < 10_000) {
        let t = Instant::now();
        f();
        times.push(t.elapsed());
    }
    times.sort();
    (times[times.len() / 2], times.len())
}

fn main() {
    // `cargo test --benches` runs this binary without `--bench`: keep it short then.
    let quick = !std::env::args().any(|a| a == "--bench");
    let opts = SimOptions {
        duration_s: 15.0,
        rate_hz: 100.0,
        ..SimOptions::default()
    };
    let sim = simulate(
        &VirtualHand::adult_male_right(),
        &opts,
        &Protocol::paper42(Side::Right),
    )
    .expect("the virtual hand simulates");
    let n = sim.markers.n_frames();
    let budget = Duration::from_millis(if quick { 50 } else { 2000 });
    let m = Measurer::new(&sim.truth, &sim.markers).expect("the true model fits its trial");
    let (t, reps) = median(
        || {
            black_box(m.measure(black_box(&sim.markers)));
        },
        budget,
    );
    let (t_all, _) = median(
        || {
            black_box(measure(black_box(&sim.truth), black_box(&sim.markers)).expect("measure"));
        },
        budget,
    );
    let fps = |t: Duration| n as f64 / t.as_secs_f64();
    println!(
        "angles, 16 joints, {n} frames: median {:.2} ms ({reps} reps), {:.0} frames/s",
        t.as_secs_f64() * 1e3,
        fps(t)
    );
    println!(
        "  with the model's label look-up each time: median {:.2} ms, {:.0} frames/s",
        t_all.as_secs_f64() * 1e3,
        fps(t_all)
    );
    // A chain model (`calibrate --method chain`) is measured by inverse
    // kinematics per frame, warm-started (issue 13 asks for 5000 or more).
    let chain_opts = CalibrationOptions {
        method: CalMethod::Chain,
        ..CalibrationOptions::default()
    };
    let chain = calibrate(&sim.markers, &Protocol::paper42(Side::Right), &chain_opts)
        .expect("the chain calibrates");
    let m = Measurer::new(&chain, &sim.markers).expect("the chain model fits its trial");
    let (t, reps) = median(
        || {
            black_box(m.measure(black_box(&sim.markers)));
        },
        budget,
    );
    println!(
        "angles through the calibrated chain (inverse kinematics), {n} frames: median {:.2} ms ({reps} reps), {:.0} frames/s",
        t.as_secs_f64() * 1e3,
        fps(t)
    );
}
