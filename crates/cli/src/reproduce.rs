//! `handkin reproduce`: the paper's single-joint validation (Fig. 7, Fig. 8,
//! Table 1), its whole-hand validation (Table 2) and its reliability result
//! (Fig. 9) by Monte Carlo simulation, with the paper's numbers beside ours;
//! and, in the report, the repeatability machinery on a real trial. `reproduce
//! chain` compares the whole-chain fit with the hierarchical calibration per
//! joint class (issue 13; `reproduce/chain.rs`).
//!
//! The machinery is [`handkin::experiments`] (and its `table2` and `fig9`
//! modules); this module chooses the
//! studies, shows progress, prints the side-by-side tables and writes the
//! files (each written to a temporary file in the output directory, then
//! renamed, so that a reader never sees half a file).

use std::fmt::Write as _;
use std::io::{IsTerminal, Write as _};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context as _;
use handkin::calibrate::CalMethod;
use handkin::experiments::fig9::{Fig9Result, Fig9Settings};
use handkin::experiments::table2::{self, Table2Result, Table2Settings};
use handkin::experiments::{
    self, Condition, DEFAULT_SEED, DEFAULT_TRIALS, Experiment, Settings, Study, StudyResult,
};
use handkin::model::{Finger, JointId};
use handkin::sim::{ArtifactDirection, ArtifactShape, NoiseModel};

mod chain;
mod fig9;

/// Arguments of `handkin reproduce`.
#[derive(Debug, clap::Args)]
pub struct ReproduceArgs {
    /// Which experiment: fig7, fig8, table1, table2 (the whole-hand
    /// calibration), fig9 (repeatability over trials of one virtual subject),
    /// all (the five), or chain (the whole-chain fit against the
    /// hierarchical calibration per joint class, on the coupled motion; not
    /// part of all, whose report copies its section from the output
    /// directory).
    #[arg(value_parser = ["fig7", "fig8", "table1", "table2", "fig9", "all", "chain"])]
    pub which: String,
    /// Random trials per condition (for table2 and fig9: simulated whole-hand
    /// trials; for chain: trials of the adult male hand, conventions alternating).
    #[arg(long, default_value_t = DEFAULT_TRIALS)]
    pub trials: usize,
    /// Base seed; every trial's seed is derived from it, the experiment, the condition and the trial index.
    #[arg(long, default_value_t = DEFAULT_SEED)]
    pub seed: u64,
    /// Directory for the CSV and SVG files (created if missing).
    #[arg(long, default_value = "reproduce-out")]
    pub out: PathBuf,
    /// Noise model: half (uniform ±a/2), full (uniform ±a) or gauss (sd a).
    #[arg(long, default_value = "half")]
    pub noise_model: NoiseModel,
    /// Artefact direction of the axis experiment (Table 1): tangential, radial or axial.
    #[arg(long, default_value = "tangential")]
    pub artifact: ArtifactDirection,
    /// Factor applied to the distances of the markers from the joint.
    #[arg(long, default_value_t = 1.0)]
    pub marker_scale: f64,
    /// Sampling rate of table2's and fig9's simulated trials, Hz (the paper: 100; lower is faster).
    #[arg(long, default_value_t = 100.0)]
    pub rate: f64,
    /// For chain: trials of varied subjects (`VirtualHand::subject`) after the adult male hand's.
    #[arg(long, default_value_t = 3)]
    pub subjects: usize,
    /// For chain: the seed of its first trial (motion, noise seed 1000 + seed, hand);
    /// trial k has this + k, as the coupled-motion tests number theirs.
    #[arg(long, default_value_t = 0)]
    pub first_seed: u64,
    /// Worker threads (default: the available parallelism).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Also run the sensitivity studies (noise model, artefact direction,
    /// marker layout) and write a Markdown report of everything to this file.
    /// For chain: put its section into this file in place, keeping the rest.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// With `all --report`: the real trial whose hip centre the report's
    /// real-data section measures over time windows (biobuddy's right hip).
    #[arg(
        long,
        default_value = "testdata/biobuddy/derived/right_hip_frames1-499.trc"
    )]
    pub hip_trial: PathBuf,
}

/// Runs `handkin reproduce`.
pub fn run(args: &ReproduceArgs) -> anyhow::Result<()> {
    if args.trials == 0 {
        anyhow::bail!("--trials must be at least 1");
    }
    crate::bounds::count("--trials", args.trials, crate::bounds::MAX_TRIALS)?;
    crate::bounds::count("--subjects", args.subjects, crate::bounds::MAX_SMALL_COUNT)?;
    if let Some(t) = args.threads {
        crate::bounds::count("--threads", t, crate::bounds::MAX_SMALL_COUNT)?;
    }
    let report_file: Vec<(&str, &std::path::Path)> = args
        .report
        .as_deref()
        .map(|r| ("--report", r))
        .into_iter()
        .collect();
    crate::bounds::outputs(&[], &report_file, &[("--out", &args.out)])?;
    if !(args.marker_scale.is_finite() && args.marker_scale > 0.0) {
        anyhow::bail!(
            "--marker-scale must be a positive number, not {}",
            args.marker_scale
        );
    }
    if !(args.rate.is_finite() && args.rate > 0.0) {
        anyhow::bail!("--rate must be a positive number, not {}", args.rate);
    }
    let (experiments, with_table2, with_fig9): (Vec<Experiment>, bool, bool) =
        match args.which.as_str() {
            "all" => (Experiment::ALL.to_vec(), true, true),
            "table2" => (Vec::new(), true, false),
            "fig9" => (Vec::new(), false, true),
            "chain" => (Vec::new(), false, false),
            w => (vec![w.parse().map_err(anyhow::Error::msg)?], false, false),
        };
    if with_fig9 && args.trials < 2 {
        anyhow::bail!(
            "--trials {}: fig9 (also part of all) needs at least 2 trials, since repeatability \
             is a spread between trials",
            args.trials
        );
    }
    let settings = Settings {
        trials: args.trials,
        seed: args.seed,
        noise_model: args.noise_model,
        axis_artifact: args.artifact,
        marker_scale: args.marker_scale,
        artifact_shape: ArtifactShape::Ramp,
    };
    let threads = args
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    if threads == 0 {
        anyhow::bail!("--threads must be at least 1");
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .context("cannot start the worker threads")?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create the output directory {}", args.out.display()))?;
    if args.which == "chain" {
        return chain::run(args, &pool, threads);
    }

    let studies: Vec<Study> = experiments
        .iter()
        .map(|&e| Study::new(e, settings))
        .collect();
    let load = std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|l| l.split_whitespace().next().map(str::to_string));
    let cpu_before = cpu_seconds();
    let (results, elapsed) = if studies.is_empty() {
        (Vec::new(), Duration::ZERO)
    } else {
        run_with_progress(&pool, &studies, threads, "reproduce")?
    };
    let cpu = cpu_seconds().zip(cpu_before).map(|(a, b)| a - b);
    for r in &results {
        write_study(&args.out, r.experiment.name(), r)?;
        print!("{}", side_by_side(r));
        println!();
    }
    if !studies.is_empty() {
        println!(
            "{} trials ({} fits) in {:.1} s on {threads} thread{}; files in {}",
            experiments::total_units(&studies),
            fits(&studies),
            elapsed.as_secs_f64(),
            if threads == 1 { "" } else { "s" },
            args.out.display()
        );
    }
    let t2 = if with_table2 {
        let settings = Table2Settings {
            trials: args.trials,
            seed: args.seed,
            rate_hz: args.rate,
            noise_model: args.noise_model,
            ..Table2Settings::default()
        };
        let (r, t) = run_table2(&pool, &settings, threads, "table2")?;
        write_table2(&args.out, "table2", &r)?;
        print!("{}", table2_side_by_side(&r));
        print_calibrations_done(settings.units(), t, threads, &args.out);
        Some((r, t))
    } else {
        None
    };
    let f9 = if with_fig9 {
        let settings = Fig9Settings {
            trials: args.trials,
            seed: args.seed,
            rate_hz: args.rate,
            noise_model: args.noise_model,
            ..Fig9Settings::default()
        };
        let (r, t) = fig9::run(&pool, &settings, threads)?;
        fig9::write(&args.out, &r)?;
        print!("{}", fig9::side_by_side(&r));
        print_calibrations_done(settings.units(), t, threads, &args.out);
        Some((r, t))
    } else {
        None
    };

    if let Some(path) = &args.report {
        let variants = sensitivity_studies(&experiments, &settings);
        let vstudies: Vec<Study> = variants.iter().map(|v| v.study.clone()).collect();
        let (vresults, velapsed) = run_with_progress(&pool, &vstudies, threads, "sensitivity")?;
        let dir = args.out.join("sensitivity");
        std::fs::create_dir_all(&dir)
            .with_context(|| format!("cannot create {}", dir.display()))?;
        for (v, r) in variants.iter().zip(&vresults) {
            write_study(&dir, &format!("{}_{}", r.experiment.name(), v.tag), r)?;
        }
        let ctx = ReportContext {
            args,
            threads,
            elapsed,
            velapsed,
            n_trials: experiments::total_units(&studies),
            n_fits: fits(&studies),
            load,
            cpu,
        };
        // Table 2 without the dorsum artefact: what the artefact costs the wrist.
        let t2_noart = match &t2 {
            Some((r, _)) => {
                let settings = Table2Settings {
                    artifact_mm: 0.0,
                    ..r.settings.clone()
                };
                let (r0, _) = run_table2(&pool, &settings, threads, "table2 sensitivity")?;
                write_table2(&dir, "table2_artifact-0", &r0)?;
                Some(r0)
            }
            None => None,
        };
        // Table 2 again on the motion as a person makes it, with the
        // calibration's defaults: what our tests hold the calibration to.
        let t2_coupled = match &t2 {
            Some((r, _)) => {
                let settings = Table2Settings {
                    coupled: true,
                    ..r.settings.clone()
                };
                let (rc, _) = run_table2(&pool, &settings, threads, "table2 coupled")?;
                write_table2(&args.out, "table2_coupled", &rc)?;
                Some(rc)
            }
            None => None,
        };
        let t2ctx = t2.as_ref().map(|(r, t)| Table2Report {
            main: r,
            no_artifact: t2_noart.as_ref(),
            coupled: t2_coupled.as_ref(),
            elapsed: *t,
        });
        // The real trial, for `all` only: the report of a single experiment stays about it.
        let real = if args.which == "all" {
            let (section, csv) = fig9::real_data(&args.hip_trial, &args.out);
            if let Some(csv) = csv {
                write_atomic(&args.out.join("real_hip_windows.csv"), csv.as_bytes())?;
            }
            Some(section)
        } else {
            None
        };
        let coverage = (args.which == "all").then(|| coverage_section(&args.out));
        let chain = (args.which == "all").then(|| chain::report_section(&args.out));
        let extra = Extra {
            fig9: f9.as_ref().map(|(r, t)| (r, *t)),
            real: real.as_deref(),
            coverage: coverage.as_deref(),
            chain: chain.as_deref(),
        };
        let text = report(&ctx, &results, &variants, &vresults, t2ctx.as_ref(), &extra);
        write_atomic(path, text.as_bytes())?;
        println!(
            "sensitivity: {} trials in {:.1} s; report written to {}",
            experiments::total_units(&vstudies),
            velapsed.as_secs_f64(),
            path.display()
        );
    }
    Ok(())
}

/// The number of estimator fits in `studies`.
fn fits(studies: &[Study]) -> usize {
    studies
        .iter()
        .map(|s| s.units() * s.experiment.methods().len())
        .sum()
}

/// Runs `studies` on `pool` with a progress bar on stderr, and times them.
fn run_with_progress(
    pool: &rayon::ThreadPool,
    studies: &[Study],
    threads: usize,
    what: &str,
) -> anyhow::Result<(Vec<StudyResult>, Duration)> {
    let total = experiments::total_units(studies);
    with_progress(pool, total, threads, what, "trials", |tick| {
        experiments::run(studies, tick)
    })
}

/// Runs Table 2 on `pool` with a progress bar on stderr, and times it.
fn run_table2(
    pool: &rayon::ThreadPool,
    settings: &Table2Settings,
    threads: usize,
    what: &str,
) -> anyhow::Result<(Table2Result, Duration)> {
    with_progress(
        pool,
        settings.units(),
        threads,
        what,
        "calibrations",
        |tick| table2::run(settings, tick),
    )
}

/// Runs `work` on `pool`, drawing a bar of `total` units on stderr as it ticks.
fn with_progress<T: Send>(
    pool: &rayon::ThreadPool,
    total: usize,
    threads: usize,
    what: &str,
    unit: &str,
    work: impl FnOnce(&(dyn Fn() + Sync)) -> T + Send,
) -> anyhow::Result<(T, Duration)> {
    let done = AtomicUsize::new(0);
    let finished = AtomicBool::new(false);
    let tty = std::io::stderr().is_terminal();
    let start = Instant::now();
    let results = std::thread::scope(|scope| {
        if tty {
            scope.spawn(|| {
                while !finished.load(Ordering::Relaxed) {
                    draw_bar(
                        what,
                        unit,
                        done.load(Ordering::Relaxed),
                        total,
                        start.elapsed(),
                    );
                    std::thread::sleep(Duration::from_millis(100));
                }
            });
        } else {
            eprintln!("handkin {what}: {total} {unit} on {threads} threads");
        }
        let r = pool.install(|| {
            work(&|| {
                done.fetch_add(1, Ordering::Relaxed);
            })
        });
        finished.store(true, Ordering::Relaxed);
        r
    });
    let elapsed = start.elapsed();
    if tty {
        draw_bar(what, unit, total, total, elapsed);
        eprintln!();
    }
    Ok((results, elapsed))
}

fn draw_bar(what: &str, unit: &str, done: usize, total: usize, elapsed: Duration) {
    const WIDTH: usize = 30;
    let frac = if total == 0 {
        1.0
    } else {
        done as f64 / total as f64
    };
    let filled = ((frac * WIDTH as f64).round() as usize).min(WIDTH);
    let mut e = std::io::stderr().lock();
    let _ = write!(
        e,
        "\r{what} [{}{}] {done}/{total} {unit} {:>3.0}% {:.1} s ",
        "#".repeat(filled),
        ".".repeat(WIDTH - filled),
        100.0 * frac,
        elapsed.as_secs_f64()
    );
    let _ = e.flush();
}

/// Writes `bytes` to `path` by way of a temporary file in the same directory.
fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .with_context(|| format!("{} is not a file name", path.display()))?;
    let tmp = dir.join(format!(
        ".{}.tmp-{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    std::fs::write(&tmp, bytes).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| {
        let _ = std::fs::remove_file(&tmp);
        format!("cannot move {} to {}", tmp.display(), path.display())
    })
}

/// Writes `<name>.csv`, `<name>.svg`, `<name>_limits.csv` and, when some fit
/// failed, `<name>_failures.csv`.
fn write_study(dir: &Path, name: &str, r: &StudyResult) -> anyhow::Result<()> {
    write_atomic(&dir.join(format!("{name}.csv")), r.csv().as_bytes())?;
    write_atomic(&dir.join(format!("{name}.svg")), r.svg().as_bytes())?;
    write_atomic(
        &dir.join(format!("{name}_limits.csv")),
        r.limits_csv().as_bytes(),
    )?;
    let failures = dir.join(format!("{name}_failures.csv"));
    if r.failures() > 0 {
        let mut s = String::from("method,rom_deg,noise_mm,artifact_mm,failures,first_error\n");
        for c in &r.conditions {
            for m in c.methods.iter().filter(|m| m.failures > 0) {
                let msg = m
                    .first_failure
                    .as_ref()
                    .map(|(k, t)| format!("{k:?}: {t}"))
                    .unwrap_or_default()
                    .replace('"', "'");
                let _ = writeln!(
                    s,
                    "{},{},{},{},{},\"{msg}\"",
                    m.method,
                    c.condition.rom_deg,
                    c.condition.noise_mm,
                    c.condition.artifact_mm,
                    m.failures
                );
            }
        }
        write_atomic(&failures, s.as_bytes())?;
    } else if failures.exists() {
        std::fs::remove_file(&failures)
            .with_context(|| format!("cannot remove the stale {}", failures.display()))?;
    }
    Ok(())
}

/// The paper's value for `method` at `c`, if it gives one.
fn paper(exp: Experiment, method: &str, c: &Condition) -> Option<f64> {
    exp.paper_values()
        .into_iter()
        .find(|p| p.method.name() == method && p.condition == *c)
        .map(|p| p.value)
}

/// The methods the paper reports for `exp` (those with at least one value), in its order.
fn paper_methods(exp: Experiment) -> Vec<&'static str> {
    let vals = exp.paper_values();
    ["esm", "cfs"]
        .into_iter()
        .filter(|m| vals.iter().any(|p| p.method.name() == *m))
        .collect()
}

/// A Δ for a table: 3 significant digits or so, with the failures if any.
fn cell(v: f64, failures: usize) -> String {
    let mut s = if v.is_nan() {
        "—".to_string()
    } else if v.is_infinite() {
        "inf".to_string()
    } else if v >= 99.95 {
        format!("{v:.0}")
    } else if v >= 9.995 {
        format!("{v:.1}")
    } else if v >= 0.001 || v == 0.0 {
        format!("{v:.3}")
    } else {
        format!("{v:.1e}")
    };
    if failures > 0 {
        let _ = write!(s, " ({failures}f)");
    }
    s
}

fn settings_line(s: &Settings, exp: Experiment) -> String {
    let mut line = format!(
        "{} trials per condition, noise model {} (sd {:.3}·a), seed {}",
        s.trials,
        s.noise_model,
        s.noise_model.sd(1.0),
        s.seed
    );
    if exp == Experiment::Table1 {
        let _ = write!(line, ", artefact {}", s.axis_artifact);
    }
    if s.marker_scale != 1.0 {
        let _ = write!(line, ", marker scale {}", s.marker_scale);
    }
    if s.artifact_shape != ArtifactShape::Ramp {
        let _ = write!(line, ", artefact shape {}", shape_label(s.artifact_shape));
    }
    line
}

/// The printed table: our Δ per method, the precision limit, the paper's Δ.
fn side_by_side(r: &StudyResult) -> String {
    let exp = r.experiment;
    let methods = exp.methods();
    let pm = paper_methods(exp);
    let mut out = String::new();
    let _ = writeln!(out, "{} (Δ in {})", exp.title(), exp.unit());
    let _ = writeln!(out, "  {}", settings_line(&r.settings, exp));
    let mut head = format!("  {:>5} {:>5} {:>5} |", "noise", "art", "RoM");
    for m in &methods {
        let _ = write!(head, " {:>12}", m.name());
    }
    let _ = write!(head, " | {:>8} |", "limit");
    for m in &pm {
        let _ = write!(head, " {:>9}", format!("paper {m}"));
    }
    let _ = writeln!(out, "{head}");
    let _ = writeln!(out, "  {}", "-".repeat(head.len() - 2));
    for c in &r.conditions {
        let k = &c.condition;
        let mut line = format!(
            "  {:>5} {:>5} {:>5} |",
            k.noise_mm, k.artifact_mm, k.rom_deg
        );
        for m in &c.methods {
            let _ = write!(line, " {:>12}", cell(m.error, m.failures));
        }
        let _ = write!(line, " | {:>8} |", cell(c.limit, 0));
        for m in &pm {
            let v = paper(exp, m, k).map_or(String::new(), |v| format!("{v:.2}"));
            let _ = write!(line, " {v:>9}");
        }
        let _ = writeln!(out, "{line}");
    }
    let n_fail = r.failures();
    if n_fail > 0 {
        let _ = writeln!(
            out,
            "  (Nf): N of the {} trials failed and are left out of Δ; first errors:",
            r.settings.trials
        );
        for c in &r.conditions {
            for m in c.methods.iter().filter(|m| m.failures > 0) {
                if let Some((kind, msg)) = &m.first_failure {
                    let _ = writeln!(
                        out,
                        "    {} RoM {} noise {} art {}: {kind:?}: {msg}",
                        m.method,
                        c.condition.rom_deg,
                        c.condition.noise_mm,
                        c.condition.artifact_mm
                    );
                }
            }
        }
    } else {
        let _ = writeln!(out, "  no fit failed");
    }
    out
}

/// One sensitivity study: what it changes, and the study.
struct Variant {
    /// File-name tag, e.g. `noise-full`.
    tag: String,
    /// What it changes, in words.
    label: String,
    /// Which choice it varies: `noise model`, `axis artefact` or `marker layout`.
    choice: &'static str,
    study: Study,
}

/// The alternatives to the main run's choices, for every experiment run.
fn sensitivity_studies(experiments: &[Experiment], base: &Settings) -> Vec<Variant> {
    let mut out = Vec::new();
    for &e in experiments {
        for nm in [NoiseModel::Half, NoiseModel::Full, NoiseModel::Gauss] {
            if nm != base.noise_model {
                out.push(Variant {
                    tag: format!("noise-{nm}"),
                    label: format!("noise model {nm} (sd {:.3}·a)", nm.sd(1.0)),
                    choice: "noise model",
                    study: Study::new(
                        e,
                        Settings {
                            noise_model: nm,
                            ..*base
                        },
                    ),
                });
            }
        }
        if e == Experiment::Table1 {
            for d in [
                ArtifactDirection::Tangential,
                ArtifactDirection::Radial,
                ArtifactDirection::Axial,
            ] {
                if d != base.axis_artifact {
                    out.push(Variant {
                        tag: format!("artifact-{d}"),
                        label: format!("artefact {d}"),
                        choice: "axis artefact",
                        study: Study::new(
                            e,
                            Settings {
                                axis_artifact: d,
                                ..*base
                            },
                        ),
                    });
                }
            }
        }
        if matches!(e, Experiment::Fig8 | Experiment::Table1) {
            for shape in ArtifactShape::ALL {
                if shape != base.artifact_shape {
                    out.push(Variant {
                        tag: format!("shape-{shape}"),
                        label: format!("artefact {}", shape_label(shape)),
                        choice: "artefact shape",
                        study: Study::new(
                            e,
                            Settings {
                                artifact_shape: shape,
                                ..*base
                            },
                        ),
                    });
                }
            }
        }
        for scale in [0.6, 1.5] {
            out.push(Variant {
                tag: format!("scale-{scale}"),
                label: format!("markers × {scale}"),
                choice: "marker layout",
                study: Study::new(
                    e,
                    Settings {
                        marker_scale: base.marker_scale * scale,
                        ..*base
                    },
                ),
            });
        }
    }
    out
}

/// The artefact's time course in words.
fn shape_label(shape: ArtifactShape) -> &'static str {
    match shape {
        ArtifactShape::Ramp => "0 → s (ramp)",
        ArtifactShape::Sinusoid => "±s (sinusoid)",
    }
}

/// What the report needs to know about the run.
struct ReportContext<'a> {
    args: &'a ReproduceArgs,
    threads: usize,
    elapsed: Duration,
    velapsed: Duration,
    n_trials: usize,
    n_fits: usize,
    /// The 1-minute load average when the main run started (Linux only).
    load: Option<String>,
    /// CPU seconds (user + system, all threads) the main run used (Linux only).
    cpu: Option<f64>,
}

/// Whether a claim of the paper holds in our results.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Outcome {
    Yes,
    Partly,
    No,
}

/// A verdict and the count of checks it rests on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Verdict {
    outcome: Outcome,
    passed: usize,
    n: usize,
}

impl Verdict {
    fn word(self) -> &'static str {
        match self.outcome {
            Outcome::Yes => "reproduces",
            Outcome::Partly => "partly",
            Outcome::No => "does not reproduce",
        }
    }

    /// The word with its count for running text, e.g. “does not reproduce, 4 of 20”.
    fn prose(self) -> String {
        if self.n > 1 {
            format!("{}, {} of {}", self.word(), self.passed, self.n)
        } else {
            self.word().into()
        }
    }

    /// The word with its count, e.g. “does not reproduce (4 of 20)”.
    fn label(self) -> String {
        if self.n > 1 {
            format!("{} ({} of {})", self.word(), self.passed, self.n)
        } else {
            self.word().into()
        }
    }

    /// A claim made of separately quoted numbers, each its own statement: all,
    /// some or none of `n` agree.
    fn of(passed: usize, n: usize) -> Self {
        let outcome = if passed == n {
            Outcome::Yes
        } else if passed == 0 {
            Outcome::No
        } else {
            Outcome::Partly
        };
        Self { outcome, passed, n }
    }

    /// A claim about every condition (joint, cell): it reproduces only if it
    /// holds in all `n`; otherwise it does not, whatever the count.
    fn all(passed: usize, n: usize) -> Self {
        let outcome = if passed == n && n > 0 {
            Outcome::Yes
        } else {
            Outcome::No
        };
        Self { outcome, passed, n }
    }

    /// A claim about every condition that needs more than each condition's
    /// check: `holds` decides, `passed` of `n` is the count shown.
    fn all_if(holds: bool, passed: usize, n: usize) -> Self {
        Self {
            outcome: if holds { Outcome::Yes } else { Outcome::No },
            passed,
            n,
        }
    }
}

/// One claim of the paper, checked against one set of results.
struct Claim {
    id: &'static str,
    /// A few words for the summary table.
    short: &'static str,
    /// The paper's words (or a close paraphrase, marked as such).
    quote: &'static str,
    /// What the paper reports, in numbers.
    paper: String,
    /// What we found.
    ours: String,
    verdict: Verdict,
}

/// The factor within which a number counts as agreeing with the paper's.
const AGREE_FACTOR: f64 = 2.0;

fn agrees(ours: f64, paper: f64) -> bool {
    ours.is_finite() && ours > 0.0 && paper > 0.0 && {
        let r = ours / paper;
        (1.0 / AGREE_FACTOR..=AGREE_FACTOR).contains(&r)
    }
}

fn delta(r: &StudyResult, method: &str, rom: f64, noise: f64, art: f64) -> f64 {
    r.get(method, &Condition::new(rom, noise, art))
        .map_or(f64::NAN, |m| m.error)
}

fn has(r: &StudyResult, c: &Condition) -> bool {
    r.conditions.iter().any(|x| x.condition == *c)
}

/// A claim made of numbers the paper prints: it agrees where ours are within [`AGREE_FACTOR`].
fn value_claim(
    r: &StudyResult,
    id: &'static str,
    short: &'static str,
    quote: &'static str,
    items: &[(&str, Condition, f64)],
) -> Option<Claim> {
    if !items.iter().all(|(_, c, _)| has(r, c)) {
        return None;
    }
    let unit = r.experiment.unit();
    let mut paper_s = Vec::new();
    let mut ours_s = Vec::new();
    let mut ok = 0;
    for (m, c, v) in items {
        let d = delta(r, m, c.rom_deg, c.noise_mm, c.artifact_mm);
        let what = format!("{m} {}°/{}/{}", c.rom_deg, c.noise_mm, c.artifact_mm);
        paper_s.push(format!("{what}: {v:.2} {unit}"));
        ours_s.push(format!("{what}: {} (×{:.2})", cell(d, 0), d / v));
        ok += usize::from(agrees(d, *v));
    }
    Some(Claim {
        id,
        short,
        quote,
        paper: paper_s.join("; "),
        ours: ours_s.join("; "),
        verdict: Verdict::of(ok, items.len()),
    })
}

/// Every claim of the paper about this experiment that `r` can check.
fn claims(r: &StudyResult) -> Vec<Claim> {
    let mut out = Vec::new();
    let c = Condition::new;
    match r.experiment {
        Experiment::Fig7 => {
            // 7a: the error grows as the range shrinks, for CFS and ESM at every noise level.
            let mut curves = 0;
            let mut grows = 0;
            let mut reversals = 0;
            let mut pairs = 0;
            let mut ratios = Vec::new();
            for m in ["cfs", "esm"] {
                for a in experiments::LEVELS_MM {
                    let ds: Vec<f64> = experiments::ROMS_DEG
                        .iter()
                        .map(|&rom| delta(r, m, rom, a, 0.0))
                        .collect();
                    if ds.iter().any(|d| d.is_nan()) {
                        continue;
                    }
                    curves += 1;
                    grows += usize::from(ds[0] > ds[4]);
                    ratios.push(ds[0] / ds[4]);
                    for w in ds.windows(2) {
                        pairs += 1;
                        reversals += usize::from(w[1] > w[0]);
                    }
                }
            }
            if curves > 0 {
                let (lo, hi) = min_max(&ratios);
                out.push(Claim {
                    id: "7a",
 short: "the error grows as the RoM shrinks",
                    quote: "the Δ increased as angular motion amplitude decreased (Fig. 7)",
                    paper: "shown in Fig. 7 for CFS and ESM at every noise level".into(),
                    ours: format!(
                        "Δ(10°) > Δ(90°) on {grows} of {curves} CFS and ESM curves (ratio {lo:.1}–{hi:.1}); \
                         {reversals} of {pairs} steps between neighbouring RoMs go the other way"
                    ),
                    verdict: Verdict::all(grows, curves),
                });
            }
            out.extend(value_claim(
                r,
                "7b",
                "CFS: 1.27 mm at 90°, 30.50 mm at 10° (1 mm noise)",
                "CFS [RoM: 90°, rna: 1 mm, Δ: 1.27 mm; RoM: 10°, rna: 1 mm, Δ: 30.50 mm]",
                &[
                    ("cfs", c(90.0, 1.0, 0.0), 1.27),
                    ("cfs", c(10.0, 1.0, 0.0), 30.50),
                ],
            ));
            out.extend(value_claim(
                r,
                "7c",
                "ESM: 0.11 mm at 90°, 3.22 mm at 10° (1 mm noise)",
                "ESM showed a better behavior also for the smallest RoM (RoM: 90°, rna: 1 mm, Δ: 0.11 mm; RoM: 10°, rna: 1 mm, Δ: 3.22 mm)",
                &[("esm", c(90.0, 1.0, 0.0), 0.11), ("esm", c(10.0, 1.0, 0.0), 3.22)],
            ));
            // 7d: ESM better than CFS everywhere, also at wide ranges.
            let (better, n) = count_better(r, "esm", "cfs", |_| true);
            let (wide, nw) = count_better(r, "esm", "cfs", |k| k.rom_deg > 40.0);
            if n > 0 {
                out.push(Claim {
                    id: "7d",
 short: "ESM better than CFS, also at wide RoM",
                    quote: "The performance of CFS appeared to be satisfactory only for wide RoM, greater than 40°, but also in this case, ESM provided better accuracy",
                    paper: "ESM below CFS at every RoM and noise level".into(),
                    ours: format!(
                        "ESM below CFS in {better} of {n} conditions; at RoM 90° in {wide} of {nw}"
                    ),
                    verdict: Verdict::all(better, n),
                });
            }
            // 7e: the size of ESM's advantage, at the two RoMs the paper quotes
            // (1 mm noise), with ours at every RoM beside them.
            let quoted = [(10.0, 30.50 / 3.22), (90.0, 1.27 / 0.11)];
            let ratio_at =
                |rom: f64| delta(r, "cfs", rom, 1.0, 0.0) / delta(r, "esm", rom, 1.0, 0.0);
            if quoted.iter().all(|&(rom, _)| ratio_at(rom).is_finite()) {
                let ok = quoted
                    .iter()
                    .filter(|&&(rom, p)| agrees(ratio_at(rom), p))
                    .count();
                let every: Vec<String> = experiments::ROMS_DEG
                    .iter()
                    .map(|&rom| format!("{rom}° {}", fmt_ratio(ratio_at(rom))))
                    .collect();
                out.push(Claim {
                    id: "7e",
                    short: "ESM's advantage over CFS (CFS/ESM 9.5 at 10°, 11.5 at 90°)",
                    quote: "high accuracy was achieved by ESM with as little as 10° RoM (paraphrase: ESM's advantage over CFS, from the four numbers of 7b and 7c)",
                    paper: format!(
                        "CFS/ESM at 1 mm: 10° 30.50/3.22 = {:.1}; 90° 1.27/0.11 = {:.1}",
                        quoted[0].1, quoted[1].1
                    ),
                    ours: format!(
                        "CFS/ESM at 1 mm: 10° {} (×{:.2} the paper's); 90° {} (×{:.2}); at every RoM: {}",
                        fmt_ratio(ratio_at(10.0)),
                        ratio_at(10.0) / quoted[0].1,
                        fmt_ratio(ratio_at(90.0)),
                        ratio_at(90.0) / quoted[1].1,
                        every.join(", ")
                    ),
                    verdict: Verdict::of(ok, quoted.len()),
                });
            }
        }
        Experiment::Fig8 => {
            let (half, n) = count_ratio(r, "cfs", "esm", 2.0);
            if n > 0 {
                out.push(Claim {
                    id: "8a",
 short: "CFS less than half as accurate as ESM everywhere",
                    quote: "at any RoM, the accuracy of CFS was less than half that of ESM for all artifact amplitudes",
                    paper: "Δ_CFS ≥ 2 Δ_ESM in every condition".into(),
                    ours: format!(
                        "Δ_CFS ≥ 2 Δ_ESM in {half} of {n} conditions; CFS/ESM ranges {}",
                        ratio_range(r, "cfs", "esm")
                    ),
                    verdict: Verdict::all(half, n),
                });
            }
            out.extend(value_claim(
                r,
                "8b",
                "ESM at 10°: 1.10, 2.04, 4.09, 15.18 mm",
                "For 10° RoM, only the smallest artifact amplitudes (0.1 and 0.5 mm) provided adequate accuracy (Δ: 1.10 mm; Δ: 2.04 mm). Higher artifacts amplitudes significantly affected the estimation (Δ: 4.09 mm; Δ: 15.18 mm)",
                &[
                    ("esm", c(10.0, 0.5, 0.1), 1.10),
                    ("esm", c(10.0, 0.5, 0.5), 2.04),
                    ("esm", c(10.0, 0.5, 1.0), 4.09),
                    ("esm", c(10.0, 0.5, 2.0), 15.18),
                ],
            ));
            let mut grows = 0;
            let mut n = 0;
            for rom in experiments::ROMS_DEG {
                let (lo, hi) = (
                    delta(r, "cfs", rom, 0.5, 0.1),
                    delta(r, "cfs", rom, 0.5, 2.0),
                );
                if lo.is_finite() && hi.is_finite() {
                    n += 1;
                    grows += usize::from(hi > lo);
                }
            }
            if n > 0 {
                out.push(Claim {
                    id: "8c",
 short: "CFS affected by the artefact",
                    quote: "the accuracy of the estimation by CFS was really affected by such artifacts",
                    paper: "CFS error grows with the artefact at every RoM (Fig. 8)".into(),
                    ours: format!(
                        "CFS Δ at 2 mm above Δ at 0.1 mm at {grows} of {n} RoMs (×{} at 10°, ×{} at 90°)",
                        fmt_ratio(delta(r, "cfs", 10.0, 0.5, 2.0) / delta(r, "cfs", 10.0, 0.5, 0.1)),
                        fmt_ratio(delta(r, "cfs", 90.0, 0.5, 2.0) / delta(r, "cfs", 90.0, 0.5, 0.1))
                    ),
                    verdict: Verdict::all(grows, n),
                });
            }
        }
        Experiment::Table1 => {
            let mut worst = f64::NAN;
            let mut above = 0;
            let mut n = 0;
            for k in &r.conditions {
                if let Some(m) = k.methods.iter().find(|m| m.method.name() == "esm") {
                    n += 1;
                    worst = worst.max(m.error);
                    above += usize::from(m.error.is_nan() || m.error > 2.5);
                }
            }
            if n > 0 {
                out.push(Claim {
                    id: "T1a",
 short: "ESM better than 2.5° everywhere",
                    quote: "Results showed a good reliability of the ESM with accuracy better than 2.5° in the worst case [RoM: 10°, rna: 1 mm, sna: 2 mm]",
                    paper: "ESM ≤ 2.23° in every cell".into(),
                    ours: format!(
                        "ESM worst {worst:.2}°; above 2.5° in {above} of {n} conditions"
                    ),
                    verdict: Verdict::all(n - above, n),
                });
            }
            out.extend(value_claim(
                r,
                "T1b",
                "ESM: 1.98° at 20°, 0.84° at 30° (1 mm, 2 mm)",
                "For greater RoMs, ESM provided high accuracy (RoM: 20°, rna: 1 mm, sna: 2 mm, Δ = 1.98°; RoM: 30°, rna: 1 mm, sna: 2 mm, Δ = 0.84°)",
                &[("esm", c(20.0, 1.0, 2.0), 1.98), ("esm", c(30.0, 1.0, 2.0), 0.84)],
            ));
            out.extend(value_claim(
                r,
                "T1c",
                "CFS: 3.97° at 20°, 3.55° at 30° (1 mm, 2 mm)",
                "CFS provided poor results also with greater RoMs (RoM: 20°, rna: 1 mm, sna: 2 mm, Δ = 3.97°; RoM: 30°, rna: 1 mm, sna: 2 mm, Δ = 3.55°)",
                &[("cfs", c(20.0, 1.0, 2.0), 3.97), ("cfs", c(30.0, 1.0, 2.0), 3.55)],
            ));
            let (better, n) = count_better(r, "esm", "cfs", |_| true);
            let (twice, _) = count_ratio(r, "cfs", "esm", 2.0);
            if n > 0 {
                let paper_ratios: Vec<f64> = experiments::TABLE1_NOISE_MM
                    .iter()
                    .flat_map(|&a| experiments::LEVELS_MM.map(move |s| (a, s)))
                    .flat_map(|(a, s)| experiments::ROMS_DEG.map(move |rom| c(rom, a, s)))
                    .filter_map(|k| {
                        Some(paper(r.experiment, "cfs", &k)? / paper(r.experiment, "esm", &k)?)
                    })
                    .collect();
                out.push(Claim {
                    id: "T1d",
 short: "ESM better than CFS everywhere",
                    quote: "CFS was comparable to ESM only with the greatest RoM (90°), lower sna and lower rna; for all tested conditions, ESM outperformed CFS (Discussion)",
                    paper: format!(
                        "ESM below CFS in 40 of 40 cells; CFS/ESM median {:.1}",
                        median(&paper_ratios)
                    ),
                    ours: format!(
                        "ESM below CFS in {better} of {n} conditions, by a factor 2 or more in {twice}; CFS/ESM {}",
                        ratio_range(r, "cfs", "esm")
                    ),
                    verdict: Verdict::all_if(better == n && twice * 2 >= n, better, n),
                });
            }
            // T1e: errors grow with the artefact.
            let mut grows = 0;
            let mut n = 0;
            for m in ["esm", "cfs"] {
                for a in experiments::TABLE1_NOISE_MM {
                    for rom in experiments::ROMS_DEG {
                        let (lo, hi) = (delta(r, m, rom, a, 0.1), delta(r, m, rom, a, 2.0));
                        if lo.is_finite() && hi.is_finite() {
                            n += 1;
                            grows += usize::from(hi > lo);
                        }
                    }
                }
            }
            if n > 0 {
                out.push(Claim {
                    id: "T1e",
 short: "errors grow with the artefact",
                    quote: "(Table 1, not stated in words) the error of both methods grows with the artefact amplitude",
                    paper: "Δ at 2 mm above Δ at 0.1 mm in 20 of 20 (method, noise, RoM) cells, by ×3.6–12 (ESM) and ×2.7–7.2 (CFS)".into(),
                    ours: format!(
                        "Δ at 2 mm above Δ at 0.1 mm in {grows} of {n}; ESM ×{}, CFS ×{}",
                        growth_range(r, "esm"),
                        growth_range(r, "cfs")
                    ),
                    verdict: Verdict::all(grows, n),
                });
            }
            // T1f: the whole table, cell by cell.
            let vals = r.experiment.paper_values();
            let mut ok = 0;
            let mut n = 0;
            let mut ratios = Vec::new();
            for p in &vals {
                let d = delta(
                    r,
                    p.method.name(),
                    p.condition.rom_deg,
                    p.condition.noise_mm,
                    p.condition.artifact_mm,
                );
                if d.is_nan() && !has(r, &p.condition) {
                    continue;
                }
                n += 1;
                ok += usize::from(agrees(d, p.value));
                ratios.push(d / p.value);
            }
            if n > 0 {
                let (lo, hi) = min_max(&ratios);
                out.push(Claim {
                    id: "T1f",
 short: "Table 1 cell by cell",
                    quote: "(Table 1) every cell",
                    paper: "80 values (40 ESM, 40 CFS)".into(),
                    ours: format!(
                        "{ok} of {n} within a factor {AGREE_FACTOR}; ours/paper from {lo:.2} to {hi:.1} (median {:.2})",
                        median(&ratios)
                    ),
                    verdict: Verdict::all(ok, n),
                });
            }
        }
    }
    out
}

fn min_max(v: &[f64]) -> (f64, f64) {
    v.iter()
        .filter(|x| x.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &x| {
            (lo.min(x), hi.max(x))
        })
}

fn median(v: &[f64]) -> f64 {
    let mut w: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if w.is_empty() {
        return f64::NAN;
    }
    w.sort_by(f64::total_cmp);
    let n = w.len();
    if n % 2 == 1 {
        w[n / 2]
    } else {
        0.5 * (w[n / 2 - 1] + w[n / 2])
    }
}

fn fmt_ratio(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.1}")
    } else {
        "—".into()
    }
}

/// Conditions (among those `keep` accepts) where `a` has the lower Δ than `b`, and how many were compared.
fn count_better(
    r: &StudyResult,
    a: &str,
    b: &str,
    keep: impl Fn(&Condition) -> bool,
) -> (usize, usize) {
    let mut better = 0;
    let mut n = 0;
    for k in r.conditions.iter().filter(|k| keep(&k.condition)) {
        let (da, db) = (
            delta(
                r,
                a,
                k.condition.rom_deg,
                k.condition.noise_mm,
                k.condition.artifact_mm,
            ),
            delta(
                r,
                b,
                k.condition.rom_deg,
                k.condition.noise_mm,
                k.condition.artifact_mm,
            ),
        );
        if da.is_finite() && db.is_finite() {
            n += 1;
            better += usize::from(da < db);
        }
    }
    (better, n)
}

/// Conditions where Δ_a ≥ factor · Δ_b, and how many were compared.
fn count_ratio(r: &StudyResult, a: &str, b: &str, factor: f64) -> (usize, usize) {
    let mut yes = 0;
    let mut n = 0;
    for k in &r.conditions {
        let c = &k.condition;
        let (da, db) = (
            delta(r, a, c.rom_deg, c.noise_mm, c.artifact_mm),
            delta(r, b, c.rom_deg, c.noise_mm, c.artifact_mm),
        );
        if da.is_finite() && db.is_finite() {
            n += 1;
            yes += usize::from(da >= factor * db);
        }
    }
    (yes, n)
}

/// "lo–hi (median m)" of Δ_a/Δ_b over the conditions.
fn ratio_range(r: &StudyResult, a: &str, b: &str) -> String {
    let v: Vec<f64> = r
        .conditions
        .iter()
        .map(|k| {
            let c = &k.condition;
            delta(r, a, c.rom_deg, c.noise_mm, c.artifact_mm)
                / delta(r, b, c.rom_deg, c.noise_mm, c.artifact_mm)
        })
        .collect();
    let (lo, hi) = min_max(&v);
    format!("{lo:.2}–{hi:.2}, median {:.2}", median(&v))
}

/// "lo–hi" of Δ(s = 2 mm)/Δ(s = 0.1 mm) over Table 1's noise levels and RoMs.
fn growth_range(r: &StudyResult, m: &str) -> String {
    let mut v = Vec::new();
    for a in experiments::TABLE1_NOISE_MM {
        for rom in experiments::ROMS_DEG {
            v.push(delta(r, m, rom, a, 2.0) / delta(r, m, rom, a, 0.1));
        }
    }
    let (lo, hi) = min_max(&v);
    format!("{lo:.2}–{hi:.2}")
}

/// A Markdown table of one study: ours beside the paper's, with the limit.
fn markdown_table(r: &StudyResult) -> String {
    let exp = r.experiment;
    let methods = exp.methods();
    let pm = paper_methods(exp);
    let mut s = String::new();
    let _ = write!(s, "| noise (mm) | artefact (mm) | RoM (°) |");
    for m in &methods {
        let _ = write!(s, " {m} |");
    }
    let _ = write!(s, " limit |");
    for m in &pm {
        let _ = write!(s, " paper {m} |");
    }
    let _ = writeln!(s);
    let _ = writeln!(s, "|{}", "---:|".repeat(3 + methods.len() + 1 + pm.len()));
    for c in &r.conditions {
        let k = &c.condition;
        let _ = write!(s, "| {} | {} | {} |", k.noise_mm, k.artifact_mm, k.rom_deg);
        for m in &c.methods {
            let _ = write!(s, " {} |", cell(m.error, m.failures));
        }
        let _ = write!(s, " {} |", cell(c.limit, 0));
        for m in &pm {
            let v = paper(exp, m, k).map_or(String::new(), |v| format!("**{v:.2}**"));
            let _ = write!(s, " {v} |");
        }
        let _ = writeln!(s);
    }
    s
}

fn claims_table(cl: &[Claim]) -> String {
    let mut s =
        String::from("| # | the paper says | paper | ours | verdict |\n|---|---|---|---|---|\n");
    for c in cl {
        let _ = writeln!(
            s,
            "| {} | “{}” | {} | {} | **{}** |",
            c.id,
            c.quote,
            c.paper,
            c.ours,
            c.verdict.label()
        );
    }
    s
}

/// The choices of ours (the paper is silent on them) that a claim's figures
/// rest on: every simulated figure rests on a motion pattern, and these name it.
fn rests_on(id: &str) -> &'static str {
    match id {
        "7a" | "7d" => "motion S (our time course), markers",
        "7b" | "7e" => "motion S, markers, noise reading",
        "7c" => "motion S, noise reading",
        "8a" | "8b" | "8c" => "motion S, artefact shape (0→s)",
        "T1a" | "T1b" | "T1c" | "T1d" | "T1e" | "T1f" => {
            "motion S, markers, noise reading, artefact shape (0→s) and direction (tangential)"
        }
        "T2a" | "T2b" | "T2c" | "T2d" => "motion H (our phased sequence), markers",
        "F9a" | "F9b" | "F9c" | "F9d" | "F9e" | "F9f" => {
            "motion H varied per trial (amounts ours), markers"
        }
        _ => "—",
    }
}

fn failures_text(r: &StudyResult) -> String {
    let n = r.failures();
    if n == 0 {
        return format!(
            "No fit failed: every Δ is over all {} trials.\n",
            r.settings.trials
        );
    }
    let mut s = format!(
        "{n} fits failed (estimator error) and are left out of Δ; the `trials` column of the CSV counts the trials Δ is over:\n\n"
    );
    for c in &r.conditions {
        for m in c.methods.iter().filter(|m| m.failures > 0) {
            let first = m
                .first_failure
                .as_ref()
                .map(|(k, t)| format!("{k:?}: {t}"))
                .unwrap_or_default();
            let _ = writeln!(
                s,
                "- {} at RoM {}°, noise {} mm, artefact {} mm: {} of {} failed (first: {first})",
                m.method,
                c.condition.rom_deg,
                c.condition.noise_mm,
                c.condition.artifact_mm,
                m.failures,
                m.failures + m.successes
            );
        }
    }
    s
}

/// Median and range over the conditions of Δ(variant)/Δ(default), per method.
fn variant_ratios(base: &StudyResult, v: &StudyResult) -> String {
    let mut parts = Vec::new();
    for m in base.experiment.methods() {
        let ratios: Vec<f64> = base
            .conditions
            .iter()
            .map(|k| {
                let c = &k.condition;
                delta(v, m.name(), c.rom_deg, c.noise_mm, c.artifact_mm)
                    / delta(base, m.name(), c.rom_deg, c.noise_mm, c.artifact_mm)
            })
            .collect();
        let (lo, hi) = min_max(&ratios);
        parts.push(format!("{m} ×{:.2} ({lo:.2}–{hi:.2})", median(&ratios)));
    }
    parts.join(", ")
}

/// The conditions a sensitivity table shows for each experiment.
fn probe_conditions(exp: Experiment) -> Vec<Condition> {
    let c = Condition::new;
    match exp {
        Experiment::Fig7 => experiments::ROMS_DEG.map(|r| c(r, 1.0, 0.0)).to_vec(),
        Experiment::Fig8 => {
            let mut v: Vec<Condition> = experiments::LEVELS_MM
                .map(|s| c(10.0, experiments::FIG8_NOISE_MM, s))
                .to_vec();
            v.push(c(40.0, experiments::FIG8_NOISE_MM, 2.0));
            v.push(c(90.0, experiments::FIG8_NOISE_MM, 2.0));
            v
        }
        Experiment::Table1 => {
            let mut v: Vec<Condition> = experiments::ROMS_DEG.map(|r| c(r, 1.0, 2.0)).to_vec();
            v.push(c(10.0, 1.0, 0.1));
            v.push(c(90.0, 1.0, 0.1));
            v
        }
    }
}

/// A table of Δ (cfs, esm) and the limit at the probe conditions, for the
/// default and each variant of one choice.
fn sensitivity_table(
    base: &StudyResult,
    vs: &[(&Variant, &StudyResult)],
    base_label: &str,
) -> String {
    let exp = base.experiment;
    let mut cols: Vec<(&str, &StudyResult)> = vec![(base_label, base)];
    cols.extend(vs.iter().map(|(v, r)| (v.label.as_str(), *r)));
    let pm = paper_methods(exp);
    let mut s = String::from("| condition |");
    for (l, _) in &cols {
        let _ = write!(s, " cfs, {l} | esm, {l} | limit, {l} |");
    }
    for m in &pm {
        let _ = write!(s, " paper {m} |");
    }
    let _ = writeln!(s);
    let _ = writeln!(s, "|---|{}", "---:|".repeat(3 * cols.len() + pm.len()));
    for k in probe_conditions(exp) {
        if !has(base, &k) {
            continue;
        }
        let _ = write!(
            s,
            "| {}°, noise {}, art. {} |",
            k.rom_deg, k.noise_mm, k.artifact_mm
        );
        for (_, r) in &cols {
            let lim = r
                .conditions
                .iter()
                .find(|c| c.condition == k)
                .map_or(f64::NAN, |c| c.limit);
            let _ = write!(
                s,
                " {} | {} | {} |",
                cell(delta(r, "cfs", k.rom_deg, k.noise_mm, k.artifact_mm), 0),
                cell(delta(r, "esm", k.rom_deg, k.noise_mm, k.artifact_mm), 0),
                cell(lim, 0)
            );
        }
        for m in &pm {
            let v = paper(exp, m, &k).map_or(String::new(), |v| format!("{v:.2}"));
            let _ = write!(s, " {v} |");
        }
        let _ = writeln!(s);
    }
    s
}

/// Verdicts of every claim under the default and each variant.
fn verdict_matrix(base: &StudyResult, vs: &[(&Variant, &StudyResult)], base_label: &str) -> String {
    let mut s = format!("| claim | {base_label} |");
    for (v, _) in vs {
        let _ = write!(s, " {} |", v.label);
    }
    let _ = writeln!(s);
    let _ = writeln!(s, "|---|{}", "---|".repeat(1 + vs.len()));
    let bc = claims(base);
    let vcs: Vec<Vec<Claim>> = vs.iter().map(|(_, r)| claims(r)).collect();
    for (i, c) in bc.iter().enumerate() {
        let _ = write!(s, "| {} | {} |", c.id, c.verdict.label());
        for vc in &vcs {
            let w = vc
                .get(i)
                .map_or_else(|| "—".to_string(), |x| x.verdict.label());
            let _ = write!(s, " {w} |");
        }
        let _ = writeln!(s);
    }
    s
}

/// CPU time of this process so far (user + system, every thread), from
/// `/proc/self/stat` in clock ticks of 1/100 s (Linux's usual USER_HZ).
fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // The command name is in parentheses and may hold spaces: count fields after it.
    let rest = &stat[stat.rfind(')')? + 1..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let utime: f64 = fields.get(11)?.parse().ok()?;
    let stime: f64 = fields.get(12)?.parse().ok()?;
    Some((utime + stime) / 100.0)
}

fn cpu_model() -> Option<String> {
    let text = std::fs::read_to_string("/proc/cpuinfo").ok()?;
    text.lines()
        .find(|l| l.starts_with("model name"))
        .and_then(|l| l.split_once(':'))
        .map(|(_, v)| v.trim().to_string())
}

/// The Markdown report (VALIDATION.md).
fn report(
    ctx: &ReportContext,
    results: &[StudyResult],
    variants: &[Variant],
    vresults: &[StudyResult],
    t2: Option<&Table2Report>,
    extra: &Extra,
) -> String {
    let a = ctx.args;
    let base = results
        .first()
        .map_or_else(Settings::default, |r| r.settings);
    let mut s = String::new();
    let command = format!(
        "reproduce {} --trials {} --seed {} --noise-model {} --artifact {} --marker-scale {} --out {} --report {}",
        a.which,
        a.trials,
        a.seed,
        a.noise_model,
        a.artifact,
        a.marker_scale,
        a.out.display(),
        a.report
            .as_ref()
            .map_or(String::new(), |p| p.display().to_string())
    );
    let kinds: Vec<&str> = [
        (!results.is_empty()).then_some("single-joint"),
        t2.is_some().then_some("whole-hand"),
        extra.fig9.is_some().then_some("repeatability"),
    ]
    .into_iter()
    .flatten()
    .collect();
    let kinds = match kinds.as_slice() {
        [] => String::new(),
        [one] => format!(" {one}"),
        [rest @ .., last] => format!(" {} and {last}", rest.join(", ")),
    };
    let _ = writeln!(s, "# Validation: the paper's{kinds} experiments\n");
    let _ = writeln!(
        s,
        "This file is generated; do not edit it by hand. It reproduces the simulated \
         single-joint validation of Cerveri, Lopomo, Pedotti and Ferrigno (2005), \
         *Ann. Biomed. Eng.* 33:402–412 (section “Experimental Validation”, Fig. 7, Fig. 8 \
         and Table 1), with the simulator `handkin::sim`, the Monte Carlo runner \
         `handkin::experiments` and the estimators of `handkin-fit`{}. Regenerate it with\n",
        match (t2.is_some(), extra.fig9.is_some()) {
            (true, true) => {
                ", the whole-hand calibration of Table 2 (“Kinematic Chain”) with the \
                 virtual hand `handkin::virtual_hand` and `handkin::calibrate`, and the \
                 repeatability of Fig. 9 (“Real Movements”) over varied trials of one virtual \
                 hand with `handkin::repeatability`, beside its accuracy"
            }
            (true, false) => {
                ", and the whole-hand calibration of Table 2 (“Kinematic Chain”) with the \
                 virtual hand `handkin::virtual_hand` and `handkin::calibrate`"
            }
            (false, true) => {
                ", and the repeatability of Fig. 9 (“Real Movements”) over varied trials of \
                 one virtual hand with `handkin::repeatability`, beside its accuracy"
            }
            (false, false) => "",
        }
    );
    let _ = writeln!(s, "```sh\ncargo run --release -- {command}\n```\n");
    let _ = writeln!(
        s,
        "(`--threads N` changes the speed, not the numbers.) The same command without \
         `--report` runs only the main experiments.\n"
    );
    if extra.real.is_some() {
        let _ = writeln!(
            s,
            "Its last section before the sensitivity runs applies the same repeatability \
             machinery to a real functional trial (one hip centre over time windows), \
             computed afresh from the file each time.\n"
        );
    }
    let _ = writeln!(s, "## Run\n");
    let _ = writeln!(
        s,
        "- Main run (`reproduce {} --trials {}`): {} trials, {} fits, **{:.1} s** wall time on {} threads{}{}. \
         The issue quotes about 4 minutes for an independent numpy implementation on this class of machine; the target was 10 s.",
        a.which,
        a.trials,
        ctx.n_trials,
        ctx.n_fits,
        ctx.elapsed.as_secs_f64(),
        ctx.threads,
        cpu_model().map_or(String::new(), |m| format!(" ({m})")),
        match (&ctx.load, ctx.cpu) {
            (Some(l), Some(c)) => format!(
                ", load average {l} when it started (other work shares the machine); \
                 {c:.1} s of CPU time, so about {:.1} s on {} idle cores",
                c / ctx.threads as f64,
                ctx.threads
            ),
            (Some(l), None) => format!(", load average {l} when it started"),
            _ => String::new(),
        }
    );
    if let Some(t) = t2 {
        let _ = writeln!(
            s,
            "- Table 2: {} whole-hand trials, {} calibrations, **{:.1} s** more; its seeds are \
             described in its section.",
            t.main.settings.trials,
            t.main.settings.units(),
            t.elapsed.as_secs_f64()
        );
    }
    if let Some((r, t)) = extra.fig9 {
        let _ = writeln!(
            s,
            "- Fig. 9: {} varied whole-hand trials of one virtual subject, {} calibrations, \
             **{:.1} s** more; its seeds are described in its section.",
            r.settings.trials,
            r.settings.units(),
            t.as_secs_f64()
        );
    }
    let _ = writeln!(
        s,
        "- Sensitivity runs: {} studies{}, {:.1} s more.",
        variants.len(),
        if t2.is_some_and(|t| t.no_artifact.is_some()) {
            " and Table 2 without the dorsum artefact"
        } else {
            ""
        },
        ctx.velapsed.as_secs_f64()
    );
    let _ = writeln!(
        s,
        "- Seeds: base seed **{}**. Trial k of a condition gets the noise seed \
         `m(m(m(m(base) ^ code) ^ key) ^ k)`, with `m` SplitMix64, `code` 7, 8 and 1 for Fig. 7, \
         Fig. 8 and Table 1, and `key` a SplitMix64 mix of the bit patterns of the \
         condition's RoM, noise and artefact amplitude; the evolution strategy of `esm` \
         gets `m(seed ^ 0x4553)`. Noise is drawn by ChaCha8 and the normal variates by a \
         Box–Muller written in the code, so the numbers are the same on every platform and \
         for every thread count. The sensitivity runs reuse the same seeds, so they differ \
         from the main run by the choice they vary, not by the draw.",
        base.seed
    );
    let _ = writeln!(
        s,
        "- Files: `{out}/<name>.csv` (exactly `method,rom_deg,noise_mm,artifact_mm,trials,error`; \
         `trials` is the number of trials Δ is over), `{out}/<name>.svg`, \
         `{out}/<name>_limits.csv` (the precision limit per condition), and the same for \
         every sensitivity run under `{out}/sensitivity/`.\n",
        out = a.out.display()
    );

    let _ = writeln!(
        s,
        "## What was simulated, and the choices the paper leaves open\n"
    );
    let _ = writeln!(
        s,
        "No simulation below was tuned to make a table match. Where the paper is silent we \
         chose once, and the section “Sensitivity” shows how much each choice it covers moves \
         the results. One choice was not made blind: the noise reading. Uniform in [−a/2, a/2] \
         was kept after comparing, knowing that it is the reading under which our ESM error at \
         RoM 90°, 1 mm matches the paper's 0.11 mm (see the notes on the noise below); the \
         other two readings are shown beside it.\n"
    );
    let _ = writeln!(
        s,
        "| choice | the paper | ours (default) | alternatives shown |\n|---|---|---|---|"
    );
    let _ = writeln!(
        s,
        "| marker layout | three markers on the index proximal phalanx (centre), on the middle phalanx (axis); positions not given | \
         P1 (18, 8, 3), P2 (24, 6, −3), P3 (13, 9, −2) mm in the phalanx frame (x along the bone, y dorsal, z the flexion axis); \
         15.9, 19.9 and 24.9 mm from the centre, 15.8–24.7 mm from the axis, 6 mm apart along it; the same three for both experiments | \
         every coordinate × 0.6 and × 1.5 |"
    );
    let _ = writeln!(
        s,
        "| motion | flexion of 10–90° from rest, ±10° abduction (centre), 50 Hz, 5 s; time course not given | \
         flexion θ(t) = RoM/2 · (1 − cos 2πt/T), abduction 10° · sin 2πt/T, T = 5 s, rotation R_z(θ) R_y(φ); \
         pure flexion for the axis; 250 frames (“motion S” in the summary) | none: every figure of Fig. 7, \
         Fig. 8 and Table 1 rests on this motion |"
    );
    let _ = writeln!(
        s,
        "| noise | “uniformly distributed random noise” of amplitude 0.1–2 mm (centre); “0.5–1 mm of standard deviation” (axis) | \
         independent per coordinate and frame, uniform in [−a/2, a/2] (sd a/√12 = 0.289 a), for all three experiments | \
         uniform in [−a, a] (sd 0.577 a); Gaussian with sd a |"
    );
    let _ = writeln!(
        s,
        "| artefact, centre | “sinusoidal function in phase with the flexion … in radial direction” | \
         s · θ(t)/RoM along centre → marker: 0 at rest, s at full flexion (our reading of the shape) | \
         s · (2θ(t)/RoM − 1), a sinusoid of ±s, the paper's words read literally (Fig. 8 and \
         Table 1, “Under the artefact ±s (sinusoid)”) |"
    );
    let _ = writeln!(
        s,
        "| artefact, axis | not said for Table 1; the Methods name artefacts “in radial direction … or perpendicular to the axis direction” | \
         tangential: along the marker's path, perpendicular to the axis and to the radius, same time course (0 → s) | radial (from the axis); axial (along it); the ±s sinusoid, as for the centre |"
    );
    let _ = writeln!(
        s,
        "| estimators | CFS (Gamage and Lasenby) and ESM, λ = 25, α = 0.25, stop “stable within a predefined threshold” | \
         cfs, esm (λ = 25, α = 0.25, stopping rules of `handkin_fit::es`), plus bcls (Halvorsen 2003, by his \
         iteration: CFS's matrix kept, the bias compensation on the right side at the current centre, from \
         the CFS start), bcls-direct (ours: the same compensated system solved directly for the centre at each \
         noise estimate, which can land on a false root) and geometric (Levenberg–Marquardt on the same cost \
         as esm) | — |"
    );
    let _ = writeln!(
        s,
        "| error | RMS over 25 trials of the distance to the true centre, or of the axis direction error | \
         the same; the axis error is the angle between the directions whatever their sign. Centres by \
         `handkin_fit::estimate_center` (the estimate without `fit_center`'s diagnostic refusals: a \
         refused fit is still an estimate, and leaving it out would flatter the estimator); axes by \
         `fit_axis`, whose refusals are counted as failures and left out of Δ | — |\n"
    );
    let _ = writeln!(
        s,
        "Two notes on the noise. First, the Table 1 text says “0.5–1 mm of standard deviation”, \
         while the centre experiments say “uniformly distributed random noise” of an amplitude; \
         the paper does not say whether Table 1 used another distribution. We keep one \
         convention, [−a/2, a/2], for all three experiments, as the issue specifies; under \
         the literal “standard deviation” reading Table 1's σ would be 3.5 times ours, and the \
         Gaussian variant below shows the effect. Second, the reading was chosen after \
         comparing: [−a/2, a/2] is the reading under which our ESM error at RoM 90°, 1 mm \
         matches the paper's 0.11 mm, so that match (7c at 90°) is not independent of the \
         paper, and neither is anything that rests on the “noise reading”; “amplitude a” can \
         as well mean [−a, a], which doubles σ (variant “full”).\n"
    );
    let _ = writeln!(
        s,
        "**Precision limit.** For each condition the tables give the first-order least-squares \
         limit σ·sqrt(trace((JᵀJ)⁻¹)) of the geometric cost at the truth, on the noise-free \
         trajectory (artefact included), with σ the noise's standard deviation per coordinate. \
         Centre: the residuals are ‖p_ij − c‖ − R̄_i with the radii projected out, J analytic. \
         Axis: the circle-fit residuals (the spread along the axis and of the distance from it, \
         per marker), J by central differences in two direction angles and two point offsets; \
         the limit is σ·sqrt of the trace of the 2×2 direction block, in degrees. It is the RMS \
         error that the noise alone causes in an estimator of that cost, to first order: how \
         close an estimator comes to what the data allow. Artefact bias is extra. Monte Carlo \
         RMS over 25 trials scatters by about ±15% about the true RMS, so an estimator can come \
         out a little below the limit.\n"
    );

    let _ = writeln!(s, "## Summary of the claims\n");
    let _ = writeln!(
        s,
        "A number counts as agreeing when ours is within a factor {AGREE_FACTOR} of the paper's: \
         the paper does not give the marker layout or the motion's time course, so only the \
         order of magnitude and the trends can be compared. Each verdict gives its count: \
         checks passed of checks made. A claim about every condition, joint or cell (“at any \
         RoM”, “at every joint”, a table cell by cell) reproduces only if it holds in every \
         one; otherwise it does not reproduce, and the count says how far it got. “Partly” is \
         kept for claims made of a few separately quoted numbers (7b, 7c, 7e, 8b, T1b, T1c, \
         T2c, F9d), where some agree and some do not.\n\n\
         The last column names what each claim's figures rest on beyond the paper's words. \
         Every simulated figure rests on a motion pattern: **motion S** is our single-joint \
         motion (flexion θ(t) = RoM/2 · (1 − cos 2πt/T), abduction 10° · sin 2πt/T for the \
         centre; the paper gives no time course), **motion H** the virtual hand's \
         phased sequence, one degree of freedom at a time (`HandMotion::standard`: its phases, \
         peaks and timing are ours; the paper says only “physiological-like ranges of motion \
         (70°–90°)”). The sensitivity runs vary the noise \
         reading, the axis artefact's direction and shape and the markers, not the motion, \
         so no figure here shows how much the motion moves the results.\n"
    );
    let mut all_claims: Vec<(&str, Claim)> = results
        .iter()
        .flat_map(|r| claims(r).into_iter().map(move |c| (r.experiment.name(), c)))
        .collect();
    if let Some(t) = t2 {
        all_claims.extend(
            table2_claims(t.main, t.no_artifact)
                .into_iter()
                .map(|c| ("table2", c)),
        );
    }
    if let Some((r, _)) = extra.fig9 {
        all_claims.extend(fig9::claims(r).into_iter().map(|c| ("fig9", c)));
    }
    let mut sum = String::from(
        "| # | experiment | claim | verdict | rests on (our choices) |\n|---|---|---|---|---|\n",
    );
    for (e, c) in &all_claims {
        let _ = writeln!(
            sum,
            "| {} | {e} | {} | **{}** | {} |",
            c.id,
            c.short,
            c.verdict.label(),
            rests_on(c.id)
        );
    }
    let _ = writeln!(s, "{sum}");
    let _ = write!(s, "{}", summary(results, variants, vresults));
    if let Some(t) = t2 {
        let _ = writeln!(s, "{}", table2_summary(t));
    }
    if let Some((r, _)) = extra.fig9 {
        let _ = writeln!(s, "{}", fig9::summary(r));
    }
    let _ = writeln!(s);

    for r in results {
        let exp = r.experiment;
        let _ = writeln!(s, "## {}\n", exp.title());
        let _ = writeln!(
            s,
            "Δ in {}; {}. **Bold**: the paper's numbers{}. \
             `limit`: the precision limit. `(Nf)`: N trials failed.\n",
            exp.unit(),
            settings_line(&r.settings, exp),
            match exp {
                Experiment::Table1 => " (Table 1, every cell)",
                _ => " (only those quoted in its text; the figure itself is a plot)",
            }
        );
        let _ = writeln!(
            s,
            "![{}]({}/{}.svg)\n",
            exp.title(),
            a.out.display(),
            exp.name()
        );
        let _ = writeln!(s, "{}", markdown_table(r));
        let _ = writeln!(s, "{}", failures_text(r));
        let _ = writeln!(s, "### Claims\n");
        let _ = writeln!(s, "{}", claims_table(&claims(r)));
        let _ = writeln!(s, "{}", limit_text(r));
        let _ = writeln!(s, "{}\n", reading(r));
        let shapes: Vec<(&Variant, &StudyResult)> = variants
            .iter()
            .zip(vresults)
            .filter(|(v, vr)| v.choice == "artefact shape" && vr.experiment == exp)
            .collect();
        for (v, vr) in &shapes {
            let _ = writeln!(s, "### Under the {}\n", v.label);
            let _ = writeln!(
                s,
                "The same run with the artefact s · (2θ(t)/RoM − 1), from −s at rest to +s at \
                 full flexion (the paper's “sinusoidal function in phase with the flexion” read \
                 as ±s), instead of s · θ(t)/RoM; same direction, seeds and everything else. Δ in \
                 {}; {}; files `{}/sensitivity/{}_{}.*`.\n",
                exp.unit(),
                settings_line(&vr.settings, exp),
                a.out.display(),
                exp.name(),
                v.tag
            );
            let _ = writeln!(s, "{}", markdown_table(vr));
            let _ = writeln!(s, "{}", failures_text(vr));
            let _ = writeln!(s, "Claims under the {}:\n", v.label);
            let _ = writeln!(s, "{}", claims_table(&claims(vr)));
            let _ = writeln!(s, "Verdicts side by side:\n");
            let _ = writeln!(
                s,
                "{}",
                verdict_matrix(r, &[(*v, *vr)], "artefact 0 → s (ramp, main run)")
            );
        }
    }

    if let Some(t) = t2 {
        let _ = write!(s, "{}", table2_section(t, &a.out));
    }
    if let Some((r, t)) = extra.fig9 {
        let _ = write!(s, "{}", fig9::section(r, t, &a.out));
    }
    if let Some(real) = extra.real {
        let _ = write!(s, "{real}");
    }
    if let Some(coverage) = extra.coverage {
        let _ = write!(s, "{coverage}");
    }
    if let Some(chain) = extra.chain {
        let _ = write!(s, "{chain}");
    }

    let _ = writeln!(s, "## Sensitivity to the choices\n");
    let _ = writeln!(
        s,
        "Each variant changes one choice of the main run and keeps the seeds. For each, the \
         median and range over all conditions of Δ(variant)/Δ(default) per method, a table at a \
         few conditions (the paper's where it quotes any), and the verdict of every claim under \
         the variant. Full results: `{}/sensitivity/`.\n",
        a.out.display()
    );
    let base_label = "default";
    for choice in [
        "noise model",
        "axis artefact",
        "artefact shape",
        "marker layout",
    ] {
        let _ = writeln!(s, "### {}\n", capitalise(choice));
        let _ = writeln!(s, "{}\n", choice_prose(choice));
        for r in results {
            let vs: Vec<(&Variant, &StudyResult)> = variants
                .iter()
                .zip(vresults)
                .filter(|(v, vr)| v.choice == choice && vr.experiment == r.experiment)
                .collect();
            if vs.is_empty() {
                continue;
            }
            let _ = writeln!(s, "#### {}\n", r.experiment.title());
            for (v, vr) in &vs {
                let _ = writeln!(
                    s,
                    "- {}: {}{}",
                    v.label,
                    variant_ratios(r, vr),
                    if vr.failures() > 0 {
                        format!("; {} fits failed", vr.failures())
                    } else {
                        String::new()
                    }
                );
            }
            let _ = writeln!(s);
            let _ = writeln!(s, "{}", sensitivity_table(r, &vs, base_label));
            let _ = writeln!(s, "{}", verdict_matrix(r, &vs, base_label));
        }
    }
    s
}

fn capitalise(s: &str) -> String {
    let mut c = s.chars();
    c.next()
        .map(|f| f.to_uppercase().collect::<String>() + c.as_str())
        .unwrap_or_default()
}

/// How the paper's numbers and ours compare with the precision limit.
fn limit_text(r: &StudyResult) -> String {
    let exp = r.experiment;
    let mut below = Vec::new();
    let mut n = 0;
    for p in exp.paper_values() {
        let Some(c) = r.conditions.iter().find(|c| c.condition == p.condition) else {
            continue;
        };
        if p.method.name() != "esm" {
            continue;
        }
        n += 1;
        if p.value < 0.5 * c.limit {
            below.push(p.value / c.limit);
        }
    }
    let mut ours = Vec::new();
    for c in &r.conditions {
        for m in &c.methods {
            if m.method.name() == "geometric" || m.method.name() == "esm" {
                ours.push(m.error / c.limit);
            }
        }
    }
    let (lo, hi) = min_max(&ours);
    let mut s = format!(
        "Against the limit: our esm and geometric Δ are {lo:.2}–{hi:.1} times the limit (median {:.2}). ",
        median(&ours)
    );
    if n > 0 {
        if below.is_empty() {
            let _ = write!(
                s,
                "None of the paper's {n} ESM numbers is below half the limit for our layout and noise."
            );
        } else {
            let (blo, _) = min_max(&below);
            let _ = write!(
                s,
                "{} of the paper's {n} ESM numbers are below half the limit for our layout and noise \
                 (down to {blo:.2} of it): below what a least-squares fit of data like ours reaches \
                 (to first order; for Gaussian noise the limit is the Cramér–Rao bound), so the \
                 paper's simulation must differ from ours in layout, noise or motion.",
                below.len()
            );
        }
    }
    s.push('\n');
    s
}

/// The largest |Δ_a/Δ_b − 1| over the conditions of `r`.
fn max_rel_diff(r: &StudyResult, a: &str, b: &str) -> f64 {
    r.conditions
        .iter()
        .map(|k| {
            let c = &k.condition;
            (delta(r, a, c.rom_deg, c.noise_mm, c.artifact_mm)
                / delta(r, b, c.rom_deg, c.noise_mm, c.artifact_mm)
                - 1.0)
                .abs()
        })
        .filter(|x| x.is_finite())
        .fold(0.0, f64::max)
}

/// Median of Δ_a/Δ_b over the conditions `keep` accepts.
fn median_ratio(r: &StudyResult, a: &str, b: &str, keep: impl Fn(&Condition) -> bool) -> f64 {
    let v: Vec<f64> = r
        .conditions
        .iter()
        .filter(|k| keep(&k.condition))
        .map(|k| {
            let c = &k.condition;
            delta(r, a, c.rom_deg, c.noise_mm, c.artifact_mm)
                / delta(r, b, c.rom_deg, c.noise_mm, c.artifact_mm)
        })
        .collect();
    median(&v)
}

fn limit_at(r: &StudyResult, c: &Condition) -> f64 {
    r.conditions
        .iter()
        .find(|k| k.condition == *c)
        .map_or(f64::NAN, |k| k.limit)
}

/// The verdict of claim `id` in `r`, as a word.
fn verdict_of(r: &StudyResult, id: &str) -> String {
    claims(r)
        .iter()
        .find(|c| c.id == id)
        .map_or_else(|| "not checked".to_string(), |c| c.verdict.prose())
}

/// The bullet-point summary at the top of the report, with the numbers behind it.
fn summary(results: &[StudyResult], variants: &[Variant], vresults: &[StudyResult]) -> String {
    let c = Condition::new;
    let mut s = String::from("In short (details in each section):\n\n");
    let variant = |e: Experiment, tag: &str| {
        variants
            .iter()
            .zip(vresults)
            .find(|(v, r)| r.experiment == e && v.tag == tag)
            .map(|(_, r)| r)
    };
    for r in results {
        let v = |id: &str| verdict_of(r, id);
        match r.experiment {
            Experiment::Fig7 => {
                let (better, n) = count_better(r, "esm", "cfs", |_| true);
                let e10 = delta(r, "esm", 10.0, 1.0, 0.0);
                let e90 = delta(r, "esm", 90.0, 1.0, 0.0);
                let c10 = delta(r, "cfs", 10.0, 1.0, 0.0);
                let c90 = delta(r, "cfs", 90.0, 1.0, 0.0);
                let l10 = limit_at(r, &c(10.0, 1.0, 0.0));
                let l90 = limit_at(r, &c(90.0, 1.0, 0.0));
                let _ = writeln!(
                    s,
                    "- **Centre, random noise (Fig. 7).** The error grows as the range shrinks (7a: {}); \
                     ESM is below CFS in {better} of {n} conditions (7d: {}), by {:.1} times at 10°, 1 mm \
                     (paper 9.5) and {:.1} times at 90° (paper 11.5; 7e: {}). The four numbers the paper quotes, ours/paper: CFS 90° ×{:.2}, \
                     CFS 10° ×{:.2} (7b: {}); ESM 90° ×{:.2}, ESM 10° ×{:.2} (7c: {}). The paper's ESM \
                     error grows {:.0}-fold from 90° to 10°; ours {:.1}-fold, and the precision limit \
                     {:.1}-fold. That ratio of limits does not depend on the noise amplitude, the noise \
                     model or the markers' distance from the centre, only on the angles the markers \
                     sweep; so an estimator that stays near the limit, as ESM does in our runs, cannot \
                     show the paper's growth on our motion. Either the paper's motion or marker \
                     directions (its time course, its abduction pattern, where the markers sit: none is \
                     given) sweep much less favourable angles at 10° than ours, or its ESM stops short \
                     of the least-squares point on short arcs; we cannot tell which.",
                    v("7a"),
                    v("7d"),
                    c10 / e10,
                    c90 / e90,
                    v("7e"),
                    c90 / 1.27,
                    c10 / 30.50,
                    v("7b"),
                    e90 / 0.11,
                    e10 / 3.22,
                    v("7c"),
                    3.22 / 0.11,
                    e10 / e90,
                    l10 / l90
                );
            }
            Experiment::Fig8 => {
                let (half, n) = count_ratio(r, "cfs", "esm", 2.0);
                let big = median_ratio(r, "cfs", "esm", |k| k.artifact_mm >= 0.5);
                let ratios: Vec<String> = experiments::LEVELS_MM
                    .iter()
                    .zip([1.10, 2.04, 4.09, 15.18])
                    .map(|(&a, p)| format!("×{:.2}", delta(r, "esm", 10.0, 0.5, a) / p))
                    .collect();
                let _ = write!(
                    s,
                    "- **Centre, radial artefact (Fig. 8).** ESM at 10°, ours/paper at artefacts of 0.1, \
                     0.5, 1 and 2 mm: {} (8b: {}). CFS suffers from the artefact (8c: {}). That CFS is \
                     less than half as accurate as ESM at every RoM and artefact (8a: {}) holds in \
                     {half} of {n} conditions; from an artefact of 0.5 mm up, CFS/ESM has a median of \
                     {big:.2}. An artefact that grows with flexion biases every estimator of a sphere \
                     alike: ESM's advantage is against noise, not against artefact. All of Fig. 8 (and \
                     Table 1) rests on our shape of the artefact, s · θ(t)/RoM, from 0 at rest to s at \
                     full flexion; the paper's “sinusoidal function in phase with the flexion” reads \
                     as well as a sinusoid of ±s, s · (2θ(t)/RoM − 1).",
                    ratios.join(", "),
                    v("8b"),
                    v("8c"),
                    v("8a"),
                );
                if let Some(sr) = variant(Experiment::Fig8, "shape-sinusoid") {
                    let w = |id: &str| verdict_of(sr, id);
                    let sratios: Vec<String> = experiments::LEVELS_MM
                        .iter()
                        .zip([1.10, 2.04, 4.09, 15.18])
                        .map(|(&a, p)| format!("×{:.2}", delta(sr, "esm", 10.0, 0.5, a) / p))
                        .collect();
                    let _ = write!(
                        s,
                        " Run under ±s (section Fig. 8, “Under the artefact ±s (sinusoid)”): ESM at \
                         10°, ours/paper at 0.1, 0.5, 1 and 2 mm: {} (8b: {}); 8c: {}; 8a: {}. ±s is our ramp at 2s plus a constant offset of −s along \
                         each marker's radius, which only changes its sphere radius, fitted freely \
                         by every estimator here; measured, ESM at 10° under ±0.5 and ±1 mm gives \
                         {} and {} mm, our ramp at 1 and 2 mm {} and {} mm.",
                        sratios.join(", "),
                        w("8b"),
                        w("8c"),
                        w("8a"),
                        cell(delta(sr, "esm", 10.0, 0.5, 0.5), 0),
                        cell(delta(sr, "esm", 10.0, 0.5, 1.0), 0),
                        cell(delta(r, "esm", 10.0, 0.5, 1.0), 0),
                        cell(delta(r, "esm", 10.0, 0.5, 2.0), 0),
                    );
                }
                let _ = writeln!(s);
            }
            Experiment::Table1 => {
                let (better, n) = count_better(r, "esm", "cfs", |_| true);
                let mut below = 0;
                let mut np = 0;
                let mut lowest = f64::INFINITY;
                for p in r.experiment.paper_values() {
                    if p.method.name() != "esm" || !has(r, &p.condition) {
                        continue;
                    }
                    np += 1;
                    let q = p.value / limit_at(r, &p.condition);
                    lowest = lowest.min(q);
                    below += usize::from(q < 0.5);
                }
                let mut line = format!(
                    "- **Axis direction (Table 1).** ESM better than CFS everywhere (T1d: {}): our CFS/ESM \
                     is {} and ESM is lower in {better} of {n} conditions, where the paper's ESM is 4.3 \
                     times better than its CFS (median). Errors growing with the artefact (T1e: {}): with \
                     our tangential artefact, Δ(2 mm)/Δ(0.1 mm) is ×{} for ESM, where the paper's grow \
                     3.6–12-fold. ESM below 2.5° everywhere: T1a {}; the quoted numbers: T1b {}, T1c {}; \
                     cell by cell: T1f {}. {below} of the paper's {np} ESM values are below half the \
                     precision limit of our simulation (down to {lowest:.2} of it); since without \
                     artefact the limit scales as σ/(marker distance), reaching them would take, to \
                     first order, noise or marker distances {:.0} times more favourable than ours.",
                    v("T1d"),
                    ratio_range(r, "cfs", "esm"),
                    v("T1e"),
                    growth_range(r, "esm"),
                    v("T1a"),
                    v("T1b"),
                    v("T1c"),
                    v("T1f"),
                    1.0 / lowest
                );
                if let Some(sr) = variant(Experiment::Table1, "shape-sinusoid") {
                    let w = |id: &str| verdict_of(sr, id);
                    let (sbetter, sn) = count_better(sr, "esm", "cfs", |_| true);
                    let _ = write!(
                        line,
                        " Under a ±s sinusoid instead of our 0 → s (section Table 1, “Under the \
                         artefact ±s (sinusoid)”): T1a {}, T1b {}, T1c {}, T1d {} (CFS/ESM {}, ESM \
                         lower in {sbetter} of {sn}), T1e {} (Δ(2 mm)/Δ(0.1 mm) ×{} for ESM), T1f {}. \
                         For comparison with our ramp at twice the amplitude, ESM at 10°, 1 mm noise \
                         gives {} and {}° under ±0.5 and ±1 mm, our ramp at 1 and 2 mm {} and {}°.",
                        w("T1a"),
                        w("T1b"),
                        w("T1c"),
                        w("T1d"),
                        ratio_range(sr, "cfs", "esm"),
                        w("T1e"),
                        growth_range(sr, "esm"),
                        w("T1f"),
                        cell(delta(sr, "esm", 10.0, 1.0, 0.5), 0),
                        cell(delta(sr, "esm", 10.0, 1.0, 1.0), 0),
                        cell(delta(r, "esm", 10.0, 1.0, 1.0), 0),
                        cell(delta(r, "esm", 10.0, 1.0, 2.0), 0),
                    );
                }
                if let Some(ax) = variant(Experiment::Table1, "artifact-axial") {
                    let _ = write!(
                        line,
                        " An axial artefact, the only direction that tilts the markers' planes, makes \
                         the errors grow with it, but far past the paper's (ESM {:.1}° at 10°, 1 mm, \
                         2 mm; paper 2.23°) and still with ESM ≈ CFS (CFS/ESM {}).",
                        delta(ax, "esm", 10.0, 1.0, 2.0),
                        ratio_range(ax, "cfs", "esm")
                    );
                }
                let _ = writeln!(s, "{line}");
            }
        }
    }
    let centre: Vec<&StudyResult> = results
        .iter()
        .filter(|r| r.experiment.target() == experiments::Target::Center)
        .collect();
    if !centre.is_empty() {
        let diff = centre
            .iter()
            .map(|r| max_rel_diff(r, "esm", "geometric"))
            .fold(0.0, f64::max);
        let _ = writeln!(
            s,
            "- **Our addition: the geometric estimator.** Levenberg–Marquardt on the cost that ESM \
             minimises gives ESM's centre errors to within {:.2}% in every centre condition, and both \
             stay near the precision limit under noise alone: what makes ESM better than CFS for a \
             centre is its cost function, not the evolution strategy.",
            100.0 * diff
        );
    }
    s
}

/// What the numbers of one experiment say, beyond the claims.
fn reading(r: &StudyResult) -> String {
    let c = Condition::new;
    match r.experiment {
        Experiment::Fig7 => format!(
            "Reading. CFS minimises an algebraic cost whose noise bias grows as the arcs shorten \
             (and, at 2 mm, reaches {:.1} mm at 10°); ESM and geometric stay near the precision \
             limit down to 10°, and agree to within {:.2}%: the evolution strategy finds the \
             least-squares point of its cost. BCLS by Halvorsen's iteration gives {:.2} mm at 10° \
             and {:.2} mm at 20° with 2 mm of noise (esm {:.2} and {:.2}); our direct solve of the \
             same compensated system (bcls-direct) gives {:.2} and {:.2} mm there: on noisy short \
             arcs it can land on a false root of the compensated equations, while the iteration, \
             moving from the CFS start, stays near ESM in these conditions (it is not immune: see \
             bcls under the Gaussian noise model in “Sensitivity”). Issue 15 quotes 1.59 and 1.12 mm for an independent run of the \
             iteration on the same data; the difference from ours is not explained here.",
            delta(r, "cfs", 10.0, 2.0, 0.0),
            100.0 * max_rel_diff(r, "esm", "geometric"),
            delta(r, "bcls", 10.0, 2.0, 0.0),
            delta(r, "bcls", 20.0, 2.0, 0.0),
            delta(r, "esm", 10.0, 2.0, 0.0),
            delta(r, "esm", 20.0, 2.0, 0.0),
            delta(r, "bcls-direct", 10.0, 2.0, 0.0),
            delta(r, "bcls-direct", 20.0, 2.0, 0.0)
        ),
        Experiment::Fig8 => format!(
            "Reading. A radial artefact in phase with flexion moves the markers off their spheres \
             by the same amount in every trial: the error it causes is a bias, shared by every \
             estimator (bcls, esm and geometric agree to within {:.1}% from 0.5 mm up) and far above \
             the limit, which is that of the noise alone. Only at the smallest artefact (0.1 mm), \
             where the noise still dominates, does ESM keep its Fig. 7 advantage over CFS \
             (CFS/ESM {:.1} at 10°, {:.1} at 90°).",
            100.0
                * [("bcls", "esm"), ("geometric", "esm")]
                    .iter()
                    .map(|(a, b)| {
                        r.conditions
                            .iter()
                            .filter(|k| k.condition.artifact_mm >= 0.5)
                            .map(|k| {
                                let q = &k.condition;
                                (delta(r, a, q.rom_deg, q.noise_mm, q.artifact_mm)
                                    / delta(r, b, q.rom_deg, q.noise_mm, q.artifact_mm)
                                    - 1.0)
                                    .abs()
                            })
                            .fold(0.0, f64::max)
                    })
                    .fold(0.0, f64::max),
            delta(r, "cfs", 10.0, 0.5, 0.1) / delta(r, "esm", 10.0, 0.5, 0.1),
            delta(r, "cfs", 90.0, 0.5, 0.1) / delta(r, "esm", 90.0, 0.5, 0.1)
        ),
        Experiment::Table1 => format!(
            "Reading. Two things separate our Table 1 from the paper's. (1) With our reading of \
             Eq. 6 (see `handkin_fit::axis`), the ESM direction is the least-spread direction of \
             the markers' scatter weighted by their distance from the axis, which is CFS's \
             direction up to those weights; the two come out close, and the geometric circle fit \
             is better only at the shortest ranges (at 10°, 1 mm, 0.1 mm: cfs {:.2}°, esm {:.2}°, \
             geometric {:.2}°, limit {:.2}°). (2) A displacement perpendicular to a hinge axis \
             keeps each marker in its plane, so it cannot tilt the planes' common normal, which is \
             what CFS and ESM estimate: a tangential artefact only lengthens the arc (which at \
             10° even lowers the error), and a radial one changes the radius. Only an axial \
             artefact tilts the planes (see “Sensitivity”).",
            delta(r, "cfs", 10.0, 1.0, 0.1),
            delta(r, "esm", 10.0, 1.0, 0.1),
            delta(r, "geometric", 10.0, 1.0, 0.1),
            limit_at(r, &c(10.0, 1.0, 0.1))
        ),
    }
}

fn choice_prose(choice: &str) -> &'static str {
    match choice {
        "noise model" => {
            "The three readings of “noise of amplitude a” differ in σ: 0.289 a (half, the \
             default), 0.577 a (full) and a (Gaussian). Errors near the precision limit scale \
             with σ; CFS's bias grows faster than σ. Where the artefact dominates (Fig. 8 from \
             0.5 mm), the noise model hardly matters. With the larger σ some axis fits are refused \
             (`fit_axis` checks that the spread about the circles is not as large as the motion); \
             those trials are left out of Δ, which makes Δ of that method optimistic there. \
             Centre estimates are not refused (see the error row of the table of choices)."
        }
        "artefact shape" => {
            "Fig. 8 and Table 1 under the paper's other reading of “sinusoidal function in phase \
             with the flexion”: s · (2θ(t)/RoM − 1), from −s at rest to +s at full flexion, \
             instead of our s · θ(t)/RoM; same directions, seeds and everything else. Its full \
             tables and claims are in the sections of Fig. 8 and Table 1."
        }
        "axis artefact" => {
            "Only Table 1 depends on it. Tangential is our default; radial moves the markers away \
             from the axis within their planes; axial moves them along the axis, the one \
             direction that tilts their planes. Radial and tangential artefacts keep every marker \
             in its plane, so without noise CFS and ESM still find the true direction exactly \
             (the geometric circle fit, which also fits each marker's radius, tilts by a few \
             hundredths to a few tenths of a degree to absorb the changing radius); with noise \
             they change the path the noise acts on, which matters mostly at the shortest \
             ranges, where the errors leave the first-order regime of the limit. The axial \
             artefact biases the direction at every range."
        }
        _ => {
            "All marker coordinates scaled by 0.6 (9.5–15 mm from the joint, as on a short \
             middle phalanx) and by 1.5 (24–38 mm). For the centre, the precision limit does not \
             depend on the markers' distance (the residuals' Jacobian is made of unit vectors), \
             and neither do ESM's errors or the radial artefact's bias; only CFS changes. For the \
             axis direction, errors scale about as 1/scale."
        }
    }
}

/// Fig. 9, the real-data, coverage and whole-chain sections, for the report.
struct Extra<'a> {
    fig9: Option<(&'a Fig9Result, Duration)>,
    real: Option<&'a str>,
    coverage: Option<&'a str>,
    /// The whole-chain comparison's section, copied from `reproduce chain`'s file.
    chain: Option<&'a str>,
}

/// The line that ends a whole-hand run (Table 2, Fig. 9).
fn print_calibrations_done(units: usize, t: Duration, threads: usize, out: &std::path::Path) {
    println!(
        "{units} calibrations in {:.1} s on {threads} thread{}; files in {}",
        t.as_secs_f64(),
        if threads == 1 { "" } else { "s" },
        out.display()
    );
}

/// The files `handkin coverage --out` writes into the output directory, in
/// the order the report shows them, with the command that makes each.
const COVERAGE_FILES: [(&str, &str); 3] = [
    (
        "coverage-varied-held-out.md",
        "handkin coverage --vary --seeds held-out --trials 100 --out validation/coverage-varied-held-out.md",
    ),
    (
        "coverage-noise-only.md",
        "handkin coverage --trials 100 --artifact 0 --out validation/coverage-noise-only.md",
    ),
    (
        "coverage.md",
        "handkin coverage --trials 100 --out validation/coverage.md",
    ),
];

/// From a coverage table: the overall rate, and every joint's region held in
/// fewer than 90% of trials ("index_mcp centre 86%"). A varied report
/// (`--vary`) is read from its per-joint table only.
fn coverage_reading(text: &str) -> (Option<String>, Vec<String>) {
    let mut overall = None;
    let mut below = Vec::new();
    let per_joint = match text.find("### Per joint\n") {
        Some(i) => {
            let rest = &text[i + 1..];
            rest.find("\n### ").map_or(rest, |j| &rest[..j])
        }
        None => text,
    };
    for line in per_joint.lines().filter(|l| l.starts_with("| ")) {
        let cells: Vec<&str> = line.trim_matches('|').split('|').map(str::trim).collect();
        let rate = |c: &str| c.split('%').next().and_then(|v| v.parse::<u32>().ok());
        if cells[0].contains("all regions") {
            overall = cells
                .get(1)
                .and_then(|c| c.split(' ').next())
                .map(str::to_string);
            continue;
        }
        for (name, cell) in ["centre", "flexion", "abduction"]
            .iter()
            .zip(cells.iter().skip(1))
        {
            if let Some(r) = rate(cell).filter(|r| *r < 90) {
                below.push(format!("{} {name} {r}%", cells[0]));
            }
        }
    }
    (overall, below)
}

/// The report's section on the confidence regions: the coverage tables that
/// `handkin coverage` wrote into `dir` (100 trials take minutes, so they are
/// not rerun here), or a note saying how to make them.
fn coverage_section(dir: &std::path::Path) -> String {
    let mut s = String::from(
        "## Confidence regions: do they hold the truth?\n\n\
         `handkin calibrate` gives every centre a 95% ellipsoid and every axis a 95% cone, from a \
         bootstrap of the whole calibration (DESIGN.md, \"How are the confidence regions made?\"). \
         `handkin coverage` counts how often the virtual hand's truth falls inside them. A region \
         is honest when it holds the truth in about 95% of trials; the target is 90–99%. The \
         tables below are copied from the files `handkin coverage` wrote; they are not rerun \
         by this command.\n\n",
    );
    for (file, command) in COVERAGE_FILES {
        match std::fs::read_to_string(dir.join(file)) {
            Ok(text) => {
                let (overall, below) = coverage_reading(&text);
                let _ = writeln!(
                    s,
                    "**`{file}`**: {} of all regions hold the truth; below 90%: {}.\n",
                    overall.as_deref().unwrap_or("(no overall row)"),
                    if below.is_empty() {
                        "none".to_string()
                    } else {
                        below.join(", ")
                    }
                );
                let _ = writeln!(
                    s,
                    "### `{file}`\n\nMade by `{command}`.\n\n{}\n",
                    text.trim_end()
                );
            }
            Err(_) => {
                let _ = writeln!(s, "### `{file}`\n\nNot present: run `{command}`.\n");
            }
        }
    }
    s
}

/// Table 2's results for the report.
struct Table2Report<'a> {
    /// The run with the paper's settings.
    main: &'a Table2Result,
    /// The same trials without the dorsum artefact.
    no_artifact: Option<&'a Table2Result>,
    /// Trials of the coupled motion, calibrated with the defaults.
    coupled: Option<&'a Table2Result>,
    elapsed: Duration,
}

/// Writes `<name>.csv`, `<name>.svg` and, when some calibration failed, `<name>_failures.csv`.
fn write_table2(dir: &Path, name: &str, r: &Table2Result) -> anyhow::Result<()> {
    write_atomic(&dir.join(format!("{name}.csv")), r.csv().as_bytes())?;
    write_atomic(&dir.join(format!("{name}.svg")), r.svg().as_bytes())?;
    let failures = dir.join(format!("{name}_failures.csv"));
    if r.failures() > 0 {
        let mut s = String::from("method,failures,first_error\n");
        for m in r.methods.iter().filter(|m| m.failures > 0) {
            let msg = m
                .first_failure
                .clone()
                .unwrap_or_default()
                .replace('"', "'");
            let _ = writeln!(s, "{},{},\"{msg}\"", m.method, m.failures);
        }
        write_atomic(&failures, s.as_bytes())?;
    } else if failures.exists() {
        std::fs::remove_file(&failures)
            .with_context(|| format!("cannot remove the stale {}", failures.display()))?;
    }
    Ok(())
}

fn table2_settings_line(s: &Table2Settings) -> String {
    format!(
        "{} trials of {} s at {} Hz, noise {} mm ({}, sd {:.3}·a), dorsum artefact {} mm, seed {}",
        s.trials,
        s.duration_s,
        s.rate_hz,
        s.noise_mm,
        s.noise_model,
        s.noise_model.sd(1.0),
        s.artifact_mm,
        s.seed
    )
}

/// The paper's value as text, or empty.
fn paper_cell(m: CalMethod, j: JointId, center: bool) -> String {
    table2::paper_value(m, j, center).map_or(String::new(), |v| format!("{v:.2}"))
}

/// The printed table of Table 2: per joint, ours per method and the paper's.
fn table2_side_by_side(r: &Table2Result) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "Table 2: whole-hand calibration, RMS error per joint (centre mm, flexion axis deg)"
    );
    let _ = writeln!(out, "  {}", table2_settings_line(&r.settings));
    let mut head = format!("  {:<11}|", "joint");
    for center in [true, false] {
        for m in &r.methods {
            let _ = write!(
                head,
                " {:>9}",
                format!(
                    "{}{}",
                    if center { "c " } else { "ax " },
                    m.method.name().get(..3).unwrap_or("")
                )
            );
        }
        let _ = write!(head, " {:>6} {:>6} |", "p.esm", "p.cfs");
    }
    let _ = writeln!(out, "{head}");
    let _ = writeln!(out, "  {}", "-".repeat(head.len() - 2));
    for j in JointId::all() {
        let mut line = format!("  {:<11}|", j.id());
        for center in [true, false] {
            for m in &r.methods {
                let _ = write!(line, " {:>9}", cell(r.error(m.method, j, center), 0));
            }
            let _ = write!(
                line,
                " {:>6} {:>6} |",
                paper_cell(CalMethod::Esm, j, center),
                paper_cell(CalMethod::Cfs, j, center)
            );
        }
        let _ = writeln!(out, "{line}");
    }
    for m in &r.methods {
        let fb: Vec<String> = m
            .joints
            .iter()
            .filter(|j| j.fallbacks > 0)
            .map(|j| format!("{} {}", j.joint, j.fallbacks))
            .collect();
        let _ = writeln!(
            out,
            "  {}: {} calibrations, {} failed{}; fallbacks to geometric: {}",
            m.method,
            m.successes + m.failures,
            m.failures,
            m.first_failure
                .as_ref()
                .map_or(String::new(), |f| format!(" (first: {f})")),
            if fb.is_empty() {
                "none".to_string()
            } else {
                fb.join(", ")
            }
        );
    }
    out
}

/// The joints of the paper's Table 2, in its order.
fn paper_joints() -> Vec<JointId> {
    JointId::all()
        .into_iter()
        .filter(|j| table2::paper_row(*j).is_some())
        .collect()
}

/// The proximal-to-distal chains: thumb TM–MCP–IP and each finger's MCP–PIP–DIP.
fn chains() -> Vec<(&'static str, [JointId; 3])> {
    let mut v = vec![(
        "thumb",
        [JointId::ThumbTm, JointId::ThumbMcp, JointId::ThumbIp],
    )];
    for f in Finger::ALL {
        v.push((
            f.name(),
            [JointId::Mcp(f), JointId::Pip(f), JointId::Dip(f)],
        ));
    }
    v
}

/// The claims of the paper's Table 2 that our results can check.
fn table2_claims(r: &Table2Result, no_art: Option<&Table2Result>) -> Vec<Claim> {
    let mut out = Vec::new();
    let (esm, cfs) = (CalMethod::Esm, CalMethod::Cfs);
    if r.method(esm).is_none() || r.method(cfs).is_none() {
        return out;
    }
    // T2a: ESM better than CFS at every joint, for both quantities.
    let mut better = [0usize; 2];
    let mut n = [0usize; 2];
    let mut worse: Vec<String> = Vec::new();
    for j in JointId::all() {
        for (k, center) in [true, false].into_iter().enumerate() {
            let (e, c) = (r.error(esm, j, center), r.error(cfs, j, center));
            if e.is_finite() && c.is_finite() {
                n[k] += 1;
                if e < c {
                    better[k] += 1;
                } else {
                    worse.push(format!("{j} {}", if center { "centre" } else { "axis" }));
                }
            }
        }
    }
    out.push(Claim {
        id: "T2a",
        short: "ESM better than CFS at every joint",
        quote: "(Table 2) ESM's error is below CFS's at every joint, for the centre and for the flexion axis",
        paper: "ESM below CFS in 10 of 10 joints for the centre and 10 of 10 for the axis".into(),
        ours: format!(
            "ESM below CFS in {} of {} joints for the centre and {} of {} for the axis{}",
            better[0],
            n[0],
            better[1],
            n[1],
            if worse.is_empty() {
                String::new()
            } else {
                format!("; not at {}", worse.join(", "))
            }
        ),
        verdict: Verdict::all(better[0] + better[1], n[0] + n[1]),
    });
    // T2b: no relevant propagation from proximal to distal joints.
    let mut ok = 0;
    let mut checks = 0;
    let mut parts = Vec::new();
    let mut paper_parts = Vec::new();
    for (name, [p, _, d]) in chains() {
        for center in [true, false] {
            let ours = r.error(esm, d, center) / r.error(esm, p, center);
            let what = if center { "centre" } else { "axis" };
            let pv = table2::paper_value(esm, d, center)
                .zip(table2::paper_value(esm, p, center))
                .map(|(a, b)| a / b);
            match pv {
                Some(pr) => {
                    checks += 1;
                    ok += usize::from(ours.is_finite() && ours <= AGREE_FACTOR * pr.max(1.0));
                    paper_parts.push(format!("{name} {what} ×{pr:.1}"));
                    parts.push(format!("{name} {what} ×{}", fmt_ratio(ours)));
                }
                None => parts.push(format!("({name} {what} ×{})", fmt_ratio(ours))),
            }
        }
    }
    out.push(Claim {
        id: "T2b",
        short: "no relevant error propagation from proximal to distal joints",
        quote: "no relevant error propagation from proximal to distal joints was obtained",
        paper: format!(
            "ESM error of the distal-most over the proximal-most joint of each chain: {}",
            paper_parts.join(", ")
        ),
        ours: format!(
            "the same ratios: {}; a chain passes if its ratio is at most {AGREE_FACTOR} × max(1, the paper's); ring and little in parentheses (no paper row)",
            parts.join(", ")
        ),
        verdict: Verdict::all(ok, checks),
    });
    // T2c: the dorsum artefact lowers the wrist's accuracy, making it the least accurate proximal centre.
    let wrist = r.error(esm, JointId::Wrist, true);
    let proximal: Vec<JointId> = std::iter::once(JointId::ThumbTm)
        .chain(Finger::ALL.map(JointId::Mcp))
        .collect();
    let worst_prox = proximal
        .iter()
        .map(|j| r.error(esm, *j, true))
        .fold(f64::NAN, f64::max);
    let above = proximal
        .iter()
        .filter(|j| wrist > r.error(esm, **j, true))
        .count();
    // The artefact's own effect: the same trials without it.
    let (noart_text, noart_ok) = match no_art {
        Some(z) => {
            let w0 = z.error(esm, JointId::Wrist, true);
            let a0 = z.error(esm, JointId::Wrist, false);
            let a1 = r.error(esm, JointId::Wrist, false);
            (
                format!(
                    "; without the dorsum artefact the ESM wrist centre error is {} mm (the artefact multiplies it by {}) and the wrist axis error {}° (×{} with the artefact)",
                    cell(w0, 0),
                    fmt_ratio(wrist / w0),
                    cell(a0, 0),
                    fmt_ratio(a1 / a0)
                ),
                Some(w0 < wrist),
            )
        }
        None => (String::new(), None),
    };
    out.push(Claim {
        id: "T2c",
        short: "the dorsum artefact lowers the wrist's accuracy",
        quote: "motion artifacts caused a decrease of accuracy in the estimation of the wrist kinematics (Table 2)",
        paper: "ESM wrist centre 0.90 mm against 0.07–0.17 mm at the thumb TM and the index and middle MCPs; checked here as (1) the artefact raises the wrist centre error and (2) the wrist centre is the least accurate of the proximal centres".into(),
        ours: format!(
            "ESM wrist centre {} mm, above {above} of {} proximal finger centres (largest {} mm){noart_text}",
            cell(wrist, 0),
            proximal.len(),
            cell(worst_prox, 0)
        ),
        verdict: {
            let checks = [Some(above == proximal.len()), noart_ok];
            let n = checks.iter().flatten().count();
            let passed = checks.iter().flatten().filter(|b| **b).count();
            Verdict::of(passed, n)
        },
    });
    // T2d: cell by cell.
    let mut ok = 0;
    let mut n = 0;
    let mut ratios = Vec::new();
    for j in paper_joints() {
        for m in [esm, cfs] {
            for center in [true, false] {
                if let Some(p) = table2::paper_value(m, j, center) {
                    let v = r.error(m, j, center);
                    n += 1;
                    ok += usize::from(agrees(v, p));
                    ratios.push(v / p);
                }
            }
        }
    }
    let (lo, hi) = min_max(&ratios);
    out.push(Claim {
        id: "T2d",
        short: "Table 2 cell by cell",
        quote: "(Table 2) every cell",
        paper: format!("{n} values (ESM and CFS, centre and axis, 10 joints)"),
        ours: format!(
            "{ok} of {n} within a factor {AGREE_FACTOR}; ours/paper from {lo:.2} to {hi:.1} (median {:.2})",
            median(&ratios)
        ),
        verdict: Verdict::all(ok, n),
    });
    out
}

/// The Markdown table of Table 2: ours per method beside the paper's.
fn table2_markdown(r: &Table2Result) -> String {
    let mut s = String::new();
    for (center, title) in [(true, "centre (mm)"), (false, "flexion axis (deg)")] {
        let _ = write!(s, "| joint |");
        for m in &r.methods {
            let _ = write!(s, " {} {title} |", m.method);
        }
        let _ = writeln!(
            s,
            " paper esm | paper cfs | fallbacks (esm/cfs/geometric) |"
        );
        let _ = writeln!(s, "|---|{}", "---:|".repeat(r.methods.len() + 3));
        for j in JointId::all() {
            let _ = write!(s, "| {j} |");
            for m in &r.methods {
                let _ = write!(s, " {} |", cell(r.error(m.method, j, center), m.failures));
            }
            let p = |m| {
                table2::paper_value(m, j, center).map_or(String::new(), |v| format!("**{v:.2}**"))
            };
            let fb: Vec<String> = r
                .methods
                .iter()
                .map(|m| m.joint(j).map_or(0, |x| x.fallbacks).to_string())
                .collect();
            let _ = writeln!(
                s,
                " {} | {} | {} |",
                p(CalMethod::Esm),
                p(CalMethod::Cfs),
                fb.join("/")
            );
        }
        let _ = writeln!(s);
    }
    s
}

/// The Table 2 section of the report.
fn table2_section(t: &Table2Report, out_dir: &Path) -> String {
    let r = t.main;
    let mut s = String::from("## Table 2: whole-hand calibration, joint by joint\n\n");
    let _ = writeln!(
        s,
        "The paper's “Kinematic Chain” validation: the virtual hand (`handkin::virtual_hand`, \
         the adult male right hand, the paper's 42 markers) moves every joint (the paper: \
         15 s at 100 Hz); every marker coordinate gets random noise (the paper: 1 mm; half \
         model, uniform in [−a/2, a/2], as in the single-joint experiments) and the four \
         dorsum markers a displacement in phase with the motion (the paper: 1 mm); `handkin::calibrate` then calibrates all 16 \
         joints with each method. {}; {} calibrations in **{:.1} s**. Files: `{out}/table2.csv` \
         (exactly `method,joint,quantity,trials,error,failures`, quantity `center_mm` or \
         `flexion_deg`), `{out}/table2.svg`, and the run without artefact in \
         `{out}/sensitivity/table2_artifact-0.*`.\n",
        table2_settings_line(&r.settings),
        r.settings.units(),
        t.elapsed.as_secs_f64(),
        out = out_dir.display()
    );
    let _ = writeln!(
        s,
        "**Error measure.** The paper reports “the RMS error of the distribution of the 25 \
         standard deviations with respect to the corresponding nominal values”, which can be \
         read several ways (an RMS of per-trial errors, or of per-trial standard deviations \
         about the truth, or a spread rather than an error). We read it as for Fig. 7 and \
         Table 1: per joint, the RMS over the trials of the distance between the calibrated \
         and the true centre (mm) and of the angle between the calibrated and the true \
         flexion axis whatever the sign (degrees), both at the reference frame. A \
         calibration that returns an error counts as a failure of its method (shown as \
         `(Nf)`) and is left out of that method's RMS. `fallbacks` counts the trials in \
         which that joint's fit was refused by the method and redone by the geometric fit \
         (the calibration warns when it does).\n"
    );
    let _ = writeln!(s, "![Table 2]({}/table2.svg)\n", out_dir.display());
    let _ = writeln!(s, "{}", table2_markdown(r));
    let nf = r.failures();
    if nf == 0 {
        let _ = writeln!(
            s,
            "No calibration failed: every RMS is over all {} trials.\n",
            r.settings.trials
        );
    } else {
        s.push_str(&table2_failure_lines(r));
    }
    let _ = writeln!(s, "### Claims\n");
    let _ = writeln!(s, "{}", claims_table(&table2_claims(r, t.no_artifact)));
    let _ = writeln!(s, "{}\n", table2_reading(t));
    if let Some(c) = t.coupled {
        let _ = writeln!(s, "### The same on motion as a person makes it\n");
        let _ = writeln!(
            s,
            "The paper's motion moves one degree of freedom at a time and rests for most of the \
             trial. Here every joint of the same hand moves through the whole trial in overlapping \
             motions, the wrist's deviation coupled to its flexion (`HandMotion::coupled`, seeded \
             per trial), with the same noise and artefact, and each trial is calibrated with the \
             calibration's defaults (two-axis fits of the 2-DoF joints from the segments' rotations, \
             SCoRE centres, hinge directions from rotations, the planar-digit prior for one-marker \
             hinges; DESIGN.md); the method then only matters where a marker fit remains. {}. \
             Errors as above, in the lab at the reference frame (the tests in \
             `crates/handkin/tests/coupled.rs` score the same calibration placed on the true \
             frame-0 markers, and hold it to per-class limits). File: `{out}/table2_coupled.csv`.\n",
            table2_settings_line(&c.settings),
            out = out_dir.display()
        );
        let _ = writeln!(s, "{}", table2_markdown(c));
        if c.failures() > 0 {
            s.push_str(&table2_failure_lines(c));
        }
    }
    s
}

/// One line per method with failed calibrations, and a blank line.
fn table2_failure_lines(r: &Table2Result) -> String {
    let mut s = String::new();
    for m in r.methods.iter().filter(|m| m.failures > 0) {
        let _ = writeln!(
            s,
            "- {}: {} of {} calibrations failed (first: {})",
            m.method,
            m.failures,
            m.failures + m.successes,
            m.first_failure.clone().unwrap_or_default()
        );
    }
    let _ = writeln!(s);
    s
}

/// What the numbers of Table 2 say, beyond the claims.
fn table2_reading(t: &Table2Report) -> String {
    let r = t.main;
    let (esm, cfs, geo) = (CalMethod::Esm, CalMethod::Cfs, CalMethod::Geometric);
    let mut s = String::from("Reading. ");
    let fmt_joints = |m: CalMethod, js: &[JointId], center: bool| -> String {
        js.iter()
            .map(|j| format!("{j} {}", cell(r.error(m, *j, center), 0)))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let singles: Vec<JointId> = std::iter::once(JointId::ThumbIp)
        .chain(Finger::ALL.map(JointId::Dip))
        .collect();
    let pips: Vec<JointId> = Finger::ALL.map(JointId::Pip).to_vec();
    let _ = write!(
        s,
        "(1) This table runs the paper's estimators (`--ball-centers markers --hinge-axes \
         markers`): every centre a sphere fit and every hinge axis with three markers a free fit \
         of them, with each method. The distal phalanges carry a single marker, whose arc barely \
         fixes a plane at 1 mm of noise (the closed form's least-spread direction can be the \
         wrong one, and ESM's Eq. 6 reduces for a single marker to the same eigenvector), so the \
         DIP and thumb IP axes are held parallel to the proximal hinge (the planar digit of the \
         paper's Fig. 6) and only their points are fitted, unless the arc fixes its plane. \
         Flexion-axis errors at those joints (deg): esm {}; cfs {}; geometric {}; against the \
         PIP axes (three markers): esm {}. ",
        fmt_joints(esm, &singles, false),
        fmt_joints(cfs, &singles, false),
        fmt_joints(geo, &singles, false),
        fmt_joints(esm, &pips, false)
    );
    let fb: usize = r
        .methods
        .iter()
        .flat_map(|m| &m.joints)
        .map(|j| j.fallbacks)
        .sum();
    let _ = write!(
        s,
        "The thumb's MCP moves 40° in 0.8 s of the paper's 15 s, so its free fit is poorly \
         fixed, and the thumb's IP axis (held parallel to it) and both thumb centres (feet of \
         perpendiculars onto those axes) inherit its error: esm {}; geometric {}. The \
         calibration's default takes that direction from the two segments' relative rotations \
         instead (DESIGN.md); the coupled-motion table below uses it. ",
        fmt_joints(esm, &[JointId::ThumbTm, JointId::ThumbMcp], false),
        fmt_joints(geo, &[JointId::ThumbTm, JointId::ThumbMcp], false)
    );
    let _ = write!(
        s,
        "When the method refuses one joint's data the calibration redoes that joint with \
         the geometric fit and warns; that happened {fb} times over all methods, trials and \
         joints (see the `fallbacks` column). A one-marker hinge fitted freely is kept only \
         within {}° of the proximal hinge. The paper reports about 1° at these joints, with \
         markers whose layout it does not give; we did not tune the simulation to match. ",
        handkin::calibrate::AXES_AGREE_DEG
    );
    let _ = write!(
        s,
        "(2) Centres: the geometric fit (our addition; Levenberg–Marquardt on ESM's cost) \
         gives {} mm, ESM {} mm: as in Fig. 7, ESM's advantage over CFS, where it has one, \
         comes from its cost function. ",
        fmt_joints(geo, &[JointId::Wrist, JointId::Mcp(Finger::Index)], true),
        fmt_joints(esm, &[JointId::Wrist, JointId::Mcp(Finger::Index)], true)
    );
    let w = |m| r.error(m, JointId::Wrist, true);
    if let Some(z) = t.no_artifact {
        let _ = write!(
            s,
            "(3) The dorsum artefact: without it (same trials and noise) the wrist centre \
             error is esm {} / cfs {} mm, against {} / {} mm with it, and the wrist axis \
             {} / {}° against {} / {}°; the index MCP centre (fitted in the dorsum's frame) \
             esm {} mm against {} mm.",
            cell(z.error(esm, JointId::Wrist, true), 0),
            cell(z.error(cfs, JointId::Wrist, true), 0),
            cell(w(esm), 0),
            cell(w(cfs), 0),
            cell(z.error(esm, JointId::Wrist, false), 0),
            cell(z.error(cfs, JointId::Wrist, false), 0),
            cell(r.error(esm, JointId::Wrist, false), 0),
            cell(r.error(cfs, JointId::Wrist, false), 0),
            cell(z.error(esm, JointId::Mcp(Finger::Index), true), 0),
            cell(r.error(esm, JointId::Mcp(Finger::Index), true), 0)
        );
        let (m0, m1) = (
            z.error(esm, JointId::Mcp(Finger::Index), true),
            r.error(esm, JointId::Mcp(Finger::Index), true),
        );
        if m0 > AGREE_FACTOR * 0.17 && m1 > AGREE_FACTOR * 0.17 && m1 > w(esm) {
            let _ = write!(
                s,
                " Our finger MCP centres are less accurate than the paper's (index {} mm \
                 against its 0.17 mm) with and without the dorsum artefact, and less accurate \
                 than our wrist's: the ordering the paper reports, wrist worst, does not come \
                 out of our simulation.",
                cell(m1, 0)
            );
        }
    }
    s
}

/// The summary bullet of Table 2.
fn table2_summary(t: &Table2Report) -> String {
    let r = t.main;
    let (esm, cfs) = (CalMethod::Esm, CalMethod::Cfs);
    let v = |id: &str| {
        table2_claims(r, t.no_artifact)
            .iter()
            .find(|c| c.id == id)
            .map_or_else(|| "not checked".to_string(), |c| c.verdict.prose())
    };
    let multi: Vec<JointId> = [JointId::Wrist]
        .into_iter()
        .chain(Finger::ALL.map(JointId::Mcp))
        .chain(Finger::ALL.map(JointId::Pip))
        .collect();
    let worst = |m: CalMethod, js: &[JointId], center: bool| {
        js.iter()
            .map(|j| r.error(m, *j, center))
            .fold(f64::NAN, f64::max)
    };
    let singles: Vec<JointId> = std::iter::once(JointId::ThumbIp)
        .chain(Finger::ALL.map(JointId::Dip))
        .collect();
    format!(
        "- **Whole hand (Table 2).** At the wrist and the fingers' MCP and PIP joints (distal segments \
         with three or more markers) ESM's centre errors are at most {} mm and its axis errors at most \
         {}°, against the paper's 0.07–0.90 mm and 0.28–1.12° (the paper's estimators, on \
         our phased motion H, which the paper does not give). The thumb, whose MCP axis comes from a short arc and \
         carries the IP axis with it, and the one-marker DIPs, give the largest axis errors: \
         ESM up to {}° (CFS {}°). ESM better than CFS at every joint (T2a): \
         {}; no error propagation from proximal to distal (T2b): {}; the dorsum artefact \
         lowers the wrist's accuracy (T2c): {}; cell by cell (T2d): {}. {} calibrations \
         failed.",
        cell(worst(esm, &multi, true), 0),
        cell(worst(esm, &multi, false), 0),
        cell(worst(esm, &singles, false), 0),
        cell(worst(cfs, &singles, false), 0),
        v("T2a"),
        v("T2b"),
        v("T2c"),
        v("T2d"),
        r.failures()
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_coverage_reading_names_the_overall_rate_and_every_region_below_90() {
        let text = "Coverage …\n\n| joint | centre in ellipsoid | flexion in cone | abduction in cone | x |\n\
                    |---|---|---|---|---|\n\
                    | wrist | 98% (98/100) | 89% (89/100) | 95% (95/100) | 0.5 |\n\
                    | index_pip | 77% (77/100) | 96% (96/100) | — | 1.2 |\n\
                    | **all regions** | 93% (280/300) | | | |\n";
        let (overall, below) = coverage_reading(text);
        assert_eq!(overall.as_deref(), Some("93%"));
        assert_eq!(below, ["wrist flexion 89%", "index_pip centre 77%"]);
    }

    #[test]
    fn a_missing_coverage_file_is_said_with_the_command_that_makes_it() {
        let dir =
            std::env::temp_dir().join(format!("handkin-coverage-none-{}", std::process::id()));
        let s = coverage_section(&dir);
        for (file, command) in COVERAGE_FILES {
            assert!(
                s.contains(&format!("### `{file}`\n\nNot present: run `{command}`.")),
                "{s}"
            );
        }
    }
}
