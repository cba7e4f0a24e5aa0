//! `handkin calibrate` and `handkin protocol`.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Context;
use handkin::calibrate::{BallCenters, CalMethod, CalibrationOptions, HingeAxes, WristAbduction};
use handkin::commands::TrialError;
use handkin::gate::Targets;
use handkin::model::{ModelJson, Side};
use handkin::protocol::{DEFAULT_TOML, Protocol};
use handkin::report::ReportMeta;
use handkin::zero::ZeroChoice;
use handkin_fit::DEFAULT_SEED;

use crate::batch::{Column, Figure};

const BATCH_HELP: &str = "\
Batches: several trials (or --out-dir with one) are calibrated each on its
own, with the same options and seed, on --jobs threads; each model goes to
DIR/<file stem>.json (with --reports, each report to DIR/<file stem>.html),
the same bytes as `calibrate FILE --out` would write. One file's failure
stops no other. No per-file summary is printed: warnings go to stderr, each
prefixed with its file's name, and at the end a table on stdout gives each
file, in the input order: ok or FAILED, its outputs, the method, the number
of warnings, the largest RMS residual of a joint's fit (mm), and the error.
With --json the table is one JSON object instead. Exit code 0 if every file
succeeded, 1 if any failed, 2 if the batch was refused before any work (a
bad flag, an output path that cannot be written, two inputs with the same
file stem). See GUIDE.md, \"Batches\".";

/// Arguments of `handkin calibrate`.
#[derive(Debug, clap::Args)]
#[command(after_long_help = BATCH_HELP)]
pub struct CalibrateArgs {
    /// The calibration trials (C3D, TRC, TSV or CSV), in each of which every joint moves;
    /// more than one makes a batch (--out-dir).
    #[arg(required = true, value_name = "FILE")]
    pub files: Vec<PathBuf>,
    /// The marker protocol (TOML); default: the paper's 42 markers (`handkin protocol --print-default`).
    #[arg(long)]
    pub protocol: Option<PathBuf>,
    /// The estimator: esm, cfs or geometric (the hierarchical calibration,
    /// joint by joint), or chain (the whole hand as one kinematic chain).
    /// Default: esm, or chain when the protocol gives a segment fewer markers
    /// than a technical frame needs or leaves a digit or the forearm out.
    #[arg(long)]
    pub method: Option<CalMethod>,
    /// Override the protocol's side: right or left.
    #[arg(long)]
    pub side: Option<String>,
    /// Base seed of the evolution strategies and of the bootstrap.
    #[arg(long, default_value_t = DEFAULT_SEED)]
    pub seed: u64,
    /// Write the model here (JSON); one trial only.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// A batch: write each trial's model to DIR/<file stem>.json (DIR created if missing).
    #[arg(long, value_name = "DIR")]
    pub out_dir: Option<PathBuf>,
    /// With --out-dir: write each trial's HTML report to DIR/<file stem>.html too.
    #[arg(long, requires = "out_dir")]
    pub reports: bool,
    /// A batch: calibrate this many trials at once (default: the number of CPUs).
    #[arg(long, value_name = "N")]
    pub jobs: Option<usize>,
    /// Print the model JSON on stdout instead of a summary (a batch: its table as one JSON object).
    #[arg(long)]
    pub json: bool,
    /// Replicates of the block bootstrap behind the 95% confidence regions; 0 turns it off.
    #[arg(long, default_value_t = handkin::uncertainty::DEFAULT_REPLICATES)]
    pub bootstrap: usize,
    /// The range-of-motion gate's target for a centre, mm.
    #[arg(long, default_value_t = Targets::default().center_mm)]
    pub target_center_mm: f64,
    /// The range-of-motion gate's target for an axis, degrees.
    #[arg(long, default_value_t = Targets::default().axis_deg)]
    pub target_axis_deg: f64,
    /// Write a self-contained HTML report here: a 3D view, per-joint tables and residual plots
    /// (one trial only; a batch: --reports).
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Fit the angle between the thumb TM's two axes instead of holding it at 90 deg
    /// (the TM's axes are not orthogonal: Hollister et al. 1992).
    #[arg(long)]
    pub free_tm_angle: bool,
    /// The wrist's abduction axis: `fitted` (the two-axis fit's second axis) or
    /// `paper` (across the line from the wrist centre to the index MCP centre).
    #[arg(long, default_value = "fitted")]
    pub wrist_abduction: WristAbduction,
    /// The PIP and thumb MCP axes' directions: `rotations` (from the two
    /// segments' relative rotations) or `markers` (the method's free fit, as the paper).
    #[arg(long, default_value = "rotations")]
    pub hinge_axes: HingeAxes,
    /// The 2-DoF joints' centres: `poses` (the point fixed in both segments'
    /// frames, SCoRE) or `markers` (the method's sphere fit, as the paper).
    #[arg(long, default_value = "poses")]
    pub ball_centers: BallCenters,
    /// The angles' zero the model records: `functional` (0 where the bones
    /// are in line; the wrist, DIPs and thumb IP keep the reference frame),
    /// `frame:N` (frame N of this trial, 0-based) or `static:FILE` (the
    /// median pose of a static trial). See GUIDE.md, "The angles' zero".
    #[arg(long, value_name = "RULE", default_value = "functional", value_parser = parse_zero)]
    pub zero: ZeroChoice,
    #[command(flatten)]
    pub trial: crate::trial_args::TrialArgs,
}

fn parse_zero(s: &str) -> Result<ZeroChoice, String> {
    s.parse()
}

/// Arguments of `handkin protocol`.
#[derive(Debug, clap::Args)]
pub struct ProtocolArgs {
    /// Print the default protocol (the paper's 42 markers), with comments.
    #[arg(long)]
    pub print_default: bool,
    /// Check a protocol file and list its segments, skipped joints, declared
    /// joint models, and what the hierarchical calibration cannot serve.
    #[arg(long)]
    pub check: Option<PathBuf>,
}

/// Writes `bytes` to `path` atomically: a temporary file beside it, then a rename.
/// A reader never sees a half-written file, and a failure leaves no temporary behind.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let name = path
        .file_name()
        .with_context(|| format!("{}: the output path has no file name", path.display()))?;
    let tmp = path.with_file_name(format!(
        ".{}.{}.tmp",
        name.to_string_lossy(),
        std::process::id()
    ));
    let result = std::fs::File::create(&tmp)
        .and_then(|mut f| f.write_all(bytes).and_then(|()| f.sync_all()))
        .and_then(|()| std::fs::rename(&tmp, path));
    if let Err(e) = result {
        // Best effort: a leftover temporary file is only clutter.
        let _ = std::fs::remove_file(&tmp);
        return Err(anyhow::anyhow!("cannot write {}: {e}", path.display()));
    }
    Ok(())
}

/// Reads the protocol named on the command line, or the default, with an optional side.
pub fn load_protocol(path: &Option<PathBuf>, side: &Option<String>) -> anyhow::Result<Protocol> {
    let mut p = match path {
        Some(p) => Protocol::read(p)?,
        None => Protocol::paper42(Side::Right),
    };
    if let Some(s) = side {
        p.side = match s.to_ascii_lowercase().as_str() {
            "right" => Side::Right,
            "left" => Side::Left,
            other => anyhow::bail!("unknown side {other:?} (expected right or left)"),
        };
    }
    Ok(p)
}

/// Runs `handkin calibrate`: one trial, or a batch (`batch.rs`).
pub fn run(a: &CalibrateArgs) -> anyhow::Result<()> {
    let protocol = load_protocol(&a.protocol, &a.side)?;
    let method = a
        .method
        .unwrap_or(if protocol.hierarchical_faults().is_empty() {
            CalMethod::Esm
        } else {
            CalMethod::Chain
        });
    // Every check before any work: the counts, the targets, the outputs.
    crate::bounds::count("--bootstrap", a.bootstrap, crate::bounds::MAX_BOOTSTRAP)?;
    crate::bounds::positive("--target-center-mm", a.target_center_mm)?;
    crate::bounds::positive("--target-axis-deg", a.target_axis_deg)?;
    let opts = CalibrationOptions {
        method,
        seed: a.seed,
        bootstrap: a.bootstrap,
        targets: Targets {
            center_mm: a.target_center_mm,
            axis_deg: a.target_axis_deg,
        },
        free_tm_angle: a.free_tm_angle,
        wrist_abduction: a.wrist_abduction,
        hinge_axes: a.hinge_axes,
        ball_centers: a.ball_centers,
        lowpass_hz: a.trial.lowpass,
        zero: a.zero.rule(),
    };
    if crate::batch::is_batch(&a.files, a.out_dir.as_deref()) {
        return run_batch(a, &protocol, &opts);
    }
    let file = &a.files[0];
    let mut inputs: Vec<&Path> = vec![file.as_path()];
    inputs.extend(a.protocol.as_deref());
    inputs.extend(static_file(a));
    let mut files: Vec<(&str, &Path)> = Vec::new();
    files.extend(a.out.as_deref().map(|p| ("--out", p)));
    files.extend(a.report.as_deref().map(|p| ("--report", p)));
    crate::bounds::outputs(&inputs, &files, &[])?;
    let done = calibrate_one(
        a,
        &protocol,
        &opts,
        file,
        a.out.as_deref(),
        a.report.as_deref(),
    )?;
    let model = &done.model;
    if a.json {
        println!("{}", done.text);
        return Ok(());
    }
    print_summary(model, &done.source);
    if let Some(out) = &a.out {
        println!("model written to {}", out.display());
    }
    if let Some(report) = &a.report {
        println!("report written to {}", report.display());
    }
    for w in &model.warnings {
        eprintln!("warning: {w}");
    }
    Ok(())
}

/// The static trial of `--zero static:FILE`, an input no output may overwrite.
fn static_file(a: &CalibrateArgs) -> Option<&Path> {
    match &a.zero {
        ZeroChoice::Static(p) => Some(p.as_path()),
        ZeroChoice::Rule(_) => None,
    }
}

/// One trial calibrated, its model and report written.
struct Calibrated {
    /// The model.
    model: ModelJson,
    /// The model as written (without the final newline).
    text: String,
    /// The trial's source, as the reader names it.
    source: String,
}

/// Calibrates one trial with the command's options and writes its model to
/// `out` and its report to `report`: the work of a single-file run and of
/// each file of a batch alike.
fn calibrate_one(
    a: &CalibrateArgs,
    protocol: &Protocol,
    opts: &CalibrationOptions,
    file: &Path,
    out: Option<&Path>,
    report: Option<&Path>,
) -> anyhow::Result<Calibrated> {
    let data = a.trial.prepare_unfiltered(
        handkin::trial::read(file)?,
        &handkin::prepare::protocol_groups(protocol),
    )?;
    // The side the markers show (issue 14, item 6): an explicit side
    // (--side, or a protocol file's) that contradicts them is an error; the
    // built-in protocol's default side gives way to them.
    let side_said_by = if a.side.is_some() {
        Some("--side")
    } else if a.protocol.is_some() {
        Some("the protocol")
    } else {
        None
    };
    let mut cal = match handkin::commands::calibrate_trial(&data, protocol, opts, side_said_by) {
        Ok(cal) => cal,
        Err(TrialError::Refused(e)) => {
            return Err(
                anyhow::Error::new(e).context(format!("handkin calibrate {}", file.display()))
            );
        }
        Err(TrialError::Side(e)) => anyhow::bail!("handkin calibrate {}: {e}", file.display()),
    };
    if let ZeroChoice::Static(path) = &a.zero {
        handkin::zero::set_static(&mut cal.model, path).with_context(|| {
            format!(
                "handkin calibrate {} --zero static:{}",
                file.display(),
                path.display()
            )
        })?;
    }
    let text = serde_json::to_string_pretty(&cal.model)?;
    if let Some(out) = out {
        write_atomic(out, format!("{text}\n").as_bytes())?;
    }
    if let Some(report) = report {
        let meta = ReportMeta {
            input: file.display().to_string(),
            protocol: match &a.protocol {
                Some(p) => format!("{} ({})", protocol.name, p.display()),
                None => format!("{} (built-in)", protocol.name),
            },
            method: opts.method.name().to_string(),
            seed: a.seed,
            bootstrap: a.bootstrap,
            handkin_version: env!("CARGO_PKG_VERSION").to_string(),
            command_line: command_line(),
        };
        write_atomic(report, handkin::report::html(&cal, &meta).as_bytes())?;
    }
    Ok(Calibrated {
        model: cal.model,
        text,
        source: data.source,
    })
}

/// The largest RMS residual of a joint's fit, mm: the chain's RMS for a
/// chain model, else the largest `rms_mm` of the joints' fits.
fn worst_rms_mm(model: &ModelJson) -> Option<f64> {
    if let Some(chain) = &model.chain {
        return Some(chain.rms_mm);
    }
    model
        .joints
        .values()
        .filter_map(|j| j.quality.as_ref()?.as_array())
        .flatten()
        .filter_map(|q| q.get("rms_mm")?.as_f64())
        .reduce(f64::max)
}

/// `handkin calibrate A B C --out-dir DIR`: each trial calibrated on its own
/// on a pool of threads, its model in `DIR/<stem>.json`.
fn run_batch(
    a: &CalibrateArgs,
    protocol: &Protocol,
    opts: &CalibrationOptions,
) -> anyhow::Result<()> {
    let n = a.files.len();
    let instead = "each model goes to DIR/<file stem>.json";
    crate::batch::refuse_single("--out", a.out.is_some(), n, instead)?;
    crate::batch::refuse_single(
        "--report",
        a.report.is_some(),
        n,
        "--reports writes each report to DIR/<file stem>.html",
    )?;
    let dir = crate::batch::out_dir(a.out_dir.as_deref(), n, instead)?;
    let jobs = crate::batch::jobs(a.jobs, n)?;
    let models = crate::batch::outputs_in(dir, &a.files, ".json")?;
    let reports = if a.reports {
        crate::batch::outputs_in(dir, &a.files, ".html")?
    } else {
        Vec::new()
    };
    let mut inputs: Vec<&Path> = a.files.iter().map(PathBuf::as_path).collect();
    inputs.extend(a.protocol.as_deref());
    inputs.extend(static_file(a));
    let all: Vec<PathBuf> = models.iter().chain(&reports).cloned().collect();
    crate::batch::check_and_create(&inputs, dir, &all)?;
    let results = crate::batch::run_pool(&a.files, jobs, |k, file| {
        let done = calibrate_one(
            a,
            protocol,
            opts,
            file,
            Some(&models[k]),
            reports.get(k).map(PathBuf::as_path),
        )?;
        let m = &done.model;
        let rms = worst_rms_mm(m);
        Ok(crate::batch::Done {
            figures: vec![
                Figure::new(m.method.clone(), m.method.clone()),
                Figure::new(m.warnings.len().to_string(), m.warnings.clone()),
                Figure::new(rms.map_or_else(|| "-".into(), |r| format!("{r:.2}")), rms),
            ],
            warnings: done.model.warnings,
        })
    });
    let outputs: Vec<Vec<PathBuf>> = (0..n)
        .map(|k| {
            std::iter::once(models[k].clone())
                .chain(reports.get(k).cloned())
                .collect()
        })
        .collect();
    let columns = [
        Column {
            header: "method",
            key: "method",
        },
        Column {
            header: "warnings",
            key: "warnings",
        },
        Column {
            header: "worst rms mm",
            key: "worst_rms_mm",
        },
    ];
    crate::batch::finish(&a.files, &outputs, &columns, &results, a.json)
}

/// This process's command line, the program by its file name and each
/// argument quoted for a POSIX shell where it needs it, so that it can be
/// pasted back.
pub fn command_line() -> String {
    std::env::args_os()
        .enumerate()
        .map(|(k, a)| {
            let a = match Path::new(&a).file_name() {
                Some(name) if k == 0 => name.to_string_lossy().into_owned(),
                _ => a.to_string_lossy().into_owned(),
            };
            shell_quote(&a)
        })
        .collect::<Vec<_>>()
        .join(" ")
}

fn shell_quote(arg: &str) -> String {
    let plain = |c: char| c.is_ascii_alphanumeric() || "-_./=:,+@%".contains(c);
    if !arg.is_empty() && arg.chars().all(plain) {
        arg.to_string()
    } else {
        format!("'{}'", arg.replace('\'', "'\\''"))
    }
}

/// A person's summary of a model: each joint's centre and the range its fit saw.
pub fn print_summary(model: &ModelJson, source: &str) {
    println!(
        "hand model from {source} ({} hand, method {}, protocol {}), lab frame at frame {}",
        match model.side {
            Side::Right => "right",
            Side::Left => "left",
        },
        model.method,
        model.protocol,
        model.reference_frame
    );
    println!(
        "  {:<12} {:>28} {:>26} {:>8} {:>14} {:>10}",
        "joint", "centre (mm)", "flexion axis", "rom deg", "95% centre mm", "95% axis"
    );
    for j in handkin::model::JointId::all() {
        let Some(jj) = model.joints.get(&j.id()) else {
            continue;
        };
        let rom = jj
            .quality
            .as_ref()
            .and_then(|q| q.as_array())
            .and_then(|q| {
                q.iter()
                    .find_map(|f| f.get("rom_deg").and_then(|r| r.as_f64()))
            });
        let c = jj.center;
        let f = jj.axes.flexion;
        let conf = jj.confidence.as_ref();
        let ellipsoid = conf
            .and_then(|c| c.center.as_ref())
            .map(|e| format!("±{:.2}", e.semi_axes_mm[0]))
            .unwrap_or_else(|| "-".into());
        let cone = conf
            .and_then(|c| c.flexion.as_ref())
            .map(|c| format!("±{:.1}°", c.half_angle_deg))
            .unwrap_or_else(|| "-".into());
        println!(
            "  {:<12} {:>28} {:>26} {:>8} {:>14} {:>10}",
            j.id(),
            format!("({:.2}, {:.2}, {:.2})", c[0], c[1], c[2]),
            format!("({:.3}, {:.3}, {:.3})", f[0], f[1], f[2]),
            rom.map(|r| format!("{r:.1}")).unwrap_or_else(|| "-".into()),
            ellipsoid,
            cone
        );
    }
    if let Some(z) = &model.zero {
        let kept = z
            .kept_at_reference()
            .map(|k| format!("; from the reference frame: {k}"))
            .unwrap_or_default();
        println!("  angles' zero: {}{kept}", z.rule);
    }
    if let Some(b) = &model.bootstrap {
        println!(
            "  95% regions: largest semi-axis of the centre's ellipsoid, half-angle of the flexion cone; \
             {} of {} bootstrap replicates in blocks of {} frames, noise bias from {} more (σ {:.2} mm)",
            b.succeeded, b.replicates, b.block_frames, b.noise_succeeded, b.noise_sd_mm
        );
    }
    let rigid = rigid_rms_by_segment(model);
    if !rigid.is_empty() {
        let list: Vec<String> = rigid
            .iter()
            .map(|(seg, rms)| {
                let flag = if *rms > handkin::calibrate::plausibility::RIGID_RMS_WARN_MM {
                    " (not rigid)"
                } else {
                    ""
                };
                format!("{seg} {rms:.2}{flag}")
            })
            .collect();
        println!(
            "  rigid_rms_mm (RMS distance of each tracked segment's markers from its rigid shape; warned above {} mm): {}",
            handkin::calibrate::plausibility::RIGID_RMS_WARN_MM,
            list.join(", ")
        );
    }
}

/// Each tracked segment's `rigid_rms_mm`, proximal to distal, from the
/// joints' quality records (`kind: rigidity`); empty for a model without them.
fn rigid_rms_by_segment(model: &ModelJson) -> Vec<(String, f64)> {
    let mut found = std::collections::BTreeMap::new();
    for q in model
        .joints
        .values()
        .filter_map(|j| j.quality.as_ref()?.as_array())
        .flatten()
        .filter(|q| q.get("kind").and_then(|k| k.as_str()) == Some("rigidity"))
    {
        for role in ["parent", "child"] {
            if let (Some(seg), Some(rms)) = (
                q.get(role).and_then(|s| s.as_str()),
                q.get(format!("{role}_rigid_rms_mm"))
                    .and_then(|r| r.as_f64()),
            ) {
                found.insert(seg.to_string(), rms);
            }
        }
    }
    handkin::model::SegmentId::all()
        .into_iter()
        .filter_map(|s| found.get(&s.id()).map(|r| (s.id(), *r)))
        .collect()
}

/// Runs `handkin protocol`.
pub fn protocol(a: &ProtocolArgs) -> anyhow::Result<()> {
    if a.print_default {
        print!("{DEFAULT_TOML}");
        return Ok(());
    }
    if let Some(p) = &a.check {
        let p = Protocol::read(p)?;
        println!(
            "protocol {} ({} markers), {:?} hand",
            p.name,
            p.all_labels().len(),
            p.side
        );
        for s in p.segments() {
            println!("  {:<10} {}", s.id(), p.labels(s).join(", "));
        }
        for (j, reason) in p.skipped_joints() {
            println!("  skipped    {j}: {reason}");
        }
        for j in p.joints() {
            if let Some(m) = p.declared_model(j) {
                println!("  model      {j}: {m}");
            }
        }
        let faults = p.hierarchical_faults();
        if !faults.is_empty() {
            println!(
                "the hierarchical calibration cannot serve it (the whole-chain method, --method chain, can):"
            );
            for f in faults {
                println!("  {f}");
            }
        }
        return Ok(());
    }
    anyhow::bail!("say --print-default or --check FILE")
}
