//! Median wall time of a calibration with its confidence regions and HTML
//! report (issue 7's "Speed"): one simulated 15 s, 100 Hz, 42-marker trial of
//! the virtual hand, calibrated with `esm` and the default bootstrap
//! ([`handkin::uncertainty::DEFAULT_REPLICATES`] replicates, run in parallel
//! on every core), then written as the report by [`handkin::report::html`].
//!
//! Run with `cargo bench -p handkin-bench --bench report`. No timing
//! framework: the trial is simulated once and calibrated once to warm up;
//! then each of [`REPS`] repetitions times the calibration and the report of
//! its result, and the medians of the two and of their sum are printed
//! against the target (≤ 2 s for both together). The report alone is
//! also timed over about a second of repetitions. `-- --reps N` changes the
//! number of calibrations.

use std::hint::black_box;
use std::time::{Duration, Instant};

use handkin::calibrate::{CalMethod, CalibrationOptions, calibrate_full};
use handkin::model::Side;
use handkin::protocol::Protocol;
use handkin::report::{ReportMeta, html};
use handkin::uncertainty::DEFAULT_REPLICATES;
use handkin::virtual_hand::{SimOptions, VirtualHand, simulate};

/// Calibrations timed: each takes about a second, and the median of a few is stable.
const REPS: usize = 7;

/// The target for the calibration and the report together, ms.
const TARGET_MS: f64 = 2000.0;

fn median(mut v: Vec<Duration>) -> Duration {
    v.sort();
    v[v.len() / 2]
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

fn main() {
    let reps = std::env::args()
        .skip_while(|a| a != "--reps")
        .nth(1)
        .and_then(|n| n.parse::<usize>().ok())
        .unwrap_or(REPS)
        .max(1);
    let protocol = Protocol::paper42(Side::Right);
    let sim = simulate(
        &VirtualHand::adult_male_right(),
        &SimOptions::default(),
        &protocol,
    )
    .expect("the default trial simulates");
    let opts = CalibrationOptions {
        method: CalMethod::Esm,
        bootstrap: DEFAULT_REPLICATES,
        ..CalibrationOptions::default()
    };
    let meta = ReportMeta {
        input: "virtual hand (simulated)".into(),
        protocol: format!("{} (built-in)", protocol.name),
        method: opts.method.name().into(),
        seed: opts.seed,
        bootstrap: opts.bootstrap,
        handkin_version: env!("CARGO_PKG_VERSION").into(),
        command_line: "cargo bench -p handkin-bench --bench report".into(),
    };
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!(
        "report: one trial, {} frames × {} markers (15 s at 100 Hz), method esm, \
         bootstrap {} replicates, {threads} threads",
        sim.markers.n_frames(),
        sim.markers.labels.len(),
        opts.bootstrap
    );
    let warm =
        calibrate_full(&sim.markers, &protocol, &opts).expect("the default trial calibrates");
    let page = html(&warm, &meta);
    println!(
        "report size {:.0} kB; {} of {} replicates succeeded",
        page.len() as f64 / 1024.0,
        warm.model.bootstrap.as_ref().map_or(0, |b| b.succeeded),
        opts.bootstrap
    );
    let (mut cal_t, mut html_t, mut total_t) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..reps {
        let t0 = Instant::now();
        let cal = calibrate_full(black_box(&sim.markers), &protocol, &opts)
            .expect("the default trial calibrates");
        let t1 = Instant::now();
        black_box(html(black_box(&cal), &meta));
        let t2 = Instant::now();
        cal_t.push(t1 - t0);
        html_t.push(t2 - t1);
        total_t.push(t2 - t0);
    }
    // The report alone, over about a second.
    let start = Instant::now();
    let mut alone = Vec::new();
    while start.elapsed() < Duration::from_secs(1) || alone.len() < 5 {
        let t = Instant::now();
        black_box(html(black_box(&warm), &meta));
        alone.push(t.elapsed());
    }
    let n_alone = alone.len();
    let total = ms(median(total_t));
    println!("{:<34} {:>10} {:>6}", "step", "median ms", "reps");
    println!(
        "{:<34} {:>10.1} {reps:>6}",
        "calibrate_full (esm + bootstrap)",
        ms(median(cal_t))
    );
    println!(
        "{:<34} {:>10.2} {reps:>6}",
        "report::html",
        ms(median(html_t))
    );
    println!(
        "{:<34} {:>10.2} {n_alone:>6}",
        "report::html alone",
        ms(median(alone))
    );
    println!(
        "{:<34} {total:>10.1} {reps:>6}   target {TARGET_MS:.0} ms, ×{:.2}",
        "total",
        total / TARGET_MS
    );
}
