//! `handkin angles`: every joint's angles in every frame of a trial, with a calibrated model.

use std::path::{Path, PathBuf};

use anyhow::Context;
use handkin::angles::Angles;
use handkin::commands::TrialError;
use handkin::model::{ModelJson, Side};
use handkin::virtual_hand::Dof;
use serde_json::{Map, Value, json};

use crate::batch::{Column, Figure};
use crate::calibrate_cmd::write_atomic;

const CONVENTIONS: &str = "\
Angles are in degrees, for every frame, from the zero the model records
(calibrate --zero): by default 0 where the bones are in line (each bone's
long axis through its two joint centres; the thumb's TM against the index
metacarpal), with the wrist, the DIPs and the thumb's IP, which have no
such line, from the reference pose (frame 0 of the calibration trial); or
0 at a frame of the calibration trial (frame:N), or at a static trial
(static:FILE). A model without a zero (an older file, a simulation's truth)
measures every joint from the reference pose. The summary says which; --json
gives it per joint (zero.joints). Any trial recorded with the same markers
can be measured.

Signs, the same on a left and a right hand:
  flexion    positive = flexion, negative = extension (every joint);
  abduction  positive = towards the radial (thumb) side: radial deviation at
             the wrist, radial motion of each finger at its MCP (abduction
             of the index, adduction of the ring and little fingers); at the
             thumb's TM, positive = palmar abduction.
ISB (Wu et al. 2005) puts ulnar deviation positive at the wrist: negate
wrist.abduction to compare. No axial rotation.

Order of a 2-DoF joint: the calibration finds which axis is fixed in the
parent and records it in the model (\"fixed_in_parent\" in the joint's
quality); the rotation is split in that order, the parent's axis first:
  R = R_abd * R_flex  where abduction is fixed in the parent,
  R = R_flex * R_abd  where flexion is.
A model that records none (an older model file, a simulation's truth) is
split abduction first. The CSV does not carry the
order; --json gives it per joint (joints.<joint>.fixed_in_parent, .order,
and .order_from: model or default), and the summary ends with each
joint's order.

Side: the trial's markers must be of the model's hand. Which hand they are
on is read from the joint centres the trial's motion places (as calibrate
reads it); a trial of the other hand is an error. A trial whose motion
cannot place them (too few markers, or too little motion) is measured with
a warning.

CSV columns: frame (0-based), time (s from the first frame), then
<joint>.flexion for every joint and <joint>.abduction for the 2-DoF joints
(wrist, thumb_tm, *_mcp of the fingers); with --fill-gaps, a last column
`filled`, the number of markers filled in the frame. An empty cell is a missing angle
(a segment with fewer than three markers, or a missing fingertip marker),
never zero. A model from `calibrate --method chain` is measured through its
chain by inverse kinematics, so one or two markers on a segment suffice;
there a joint is empty only where no marker on its segment or beyond is seen.
See GUIDE.md, \"Joint angles\".

Batches: several trials (or --out-dir with one) are measured each on its
own with the one model, on --jobs threads; each trial's angles go to
DIR/<file stem>.angles.csv, the same bytes as `angles FILE --out` would
write. One file's failure stops no other. No per-file summary is printed:
warnings go to stderr, each prefixed with its file's name, and at the end a
table on stdout gives each file, in the input order: ok or FAILED, its
output, its frames, the joints with an angle in some frame, the number of
warnings, and the error. With --json the table is one JSON object instead
(no per-file JSON of the angles: the CSVs hold them). Exit code 0 if every
file succeeded, 1 if any failed, 2 if the batch was refused before any
work. See GUIDE.md, \"Batches\".";

/// Arguments of `handkin angles`.
#[derive(Debug, clap::Args)]
#[command(after_long_help = CONVENTIONS, after_help = CONVENTIONS)]
pub struct AnglesArgs {
    /// The trials (TRC, C3D, CSV or TSV), recorded with the model's markers;
    /// more than one makes a batch (--out-dir).
    #[arg(required = true, value_name = "FILE")]
    pub files: Vec<PathBuf>,
    /// The calibrated model (`handkin calibrate --out hand.json`).
    #[arg(long)]
    pub model: PathBuf,
    /// Write every frame's angles here (CSV); one trial only.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// A batch: write each trial's angles to DIR/<file stem>.angles.csv (DIR created if missing).
    #[arg(long, value_name = "DIR")]
    pub out_dir: Option<PathBuf>,
    /// A batch: measure this many trials at once (default: the number of CPUs).
    #[arg(long, value_name = "N")]
    pub jobs: Option<usize>,
    /// Print one JSON object (ranges, every angle, warnings) instead of a summary
    /// (a batch: its table as one JSON object).
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub trial: crate::trial_args::TrialArgs,
}

/// Runs `handkin angles`: one trial, or a batch (`batch.rs`).
pub fn run(a: &AnglesArgs) -> anyhow::Result<()> {
    if crate::batch::is_batch(&a.files, a.out_dir.as_deref()) {
        return run_batch(a);
    }
    let file = &a.files[0];
    if let Some(out) = &a.out {
        crate::bounds::outputs(&[file, &a.model], &[("--out", out)], &[])?;
    }
    let model = read_model(&a.model)?;
    let angles = angles_one(a, &model, file, a.out.as_deref())?;
    if a.json {
        println!(
            "{}",
            serde_json::to_string(&to_json(&angles, file, &a.model, model.zero.as_ref()))?
        );
        return Ok(());
    }
    print_summary(&angles, &model);
    if let Some(out) = &a.out {
        println!("angles written to {}", out.display());
    }
    for w in &angles.warnings {
        eprintln!("warning: {w}");
    }
    Ok(())
}

fn side_name(side: Side) -> &'static str {
    match side {
        Side::Right => "right",
        Side::Left => "left",
    }
}

fn read_model(path: &Path) -> anyhow::Result<ModelJson> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read the model {}", path.display()))?;
    serde_json::from_str(&text)
        .with_context(|| format!("{}: not a handkin model file", path.display()))
}

/// Measures one trial with `model` and writes its CSV to `out`: the work of
/// a single-file run and of each file of a batch alike.
fn angles_one(
    a: &AnglesArgs,
    model: &ModelJson,
    file: &Path,
    out: Option<&Path>,
) -> anyhow::Result<Angles> {
    let prepared = a.trial.prepare_used(
        handkin::trial::read(file)?,
        &handkin::prepare::model_groups(model),
    )?;
    let data = &prepared.data;
    let angles = match handkin::commands::measure_trial(model, data, &a.model.display().to_string())
    {
        Ok(angles) => angles,
        Err(TrialError::Refused(e)) => {
            return Err(anyhow::Error::new(e).context(format!(
                "handkin angles {} --model {}",
                file.display(),
                a.model.display()
            )));
        }
        Err(TrialError::Side(e)) => anyhow::bail!("handkin angles {}: {e}", file.display()),
    };
    if let Some(out) = out {
        let mut csv = angles.to_csv();
        if a.trial.fill_gaps.is_some() {
            csv = with_filled_column(&csv, &prepared);
        }
        write_atomic(out, csv.as_bytes())?;
    }
    Ok(angles)
}

/// The angles CSV with a last column, `filled`: how many of the trial's
/// markers were filled by `--fill-gaps` in each frame (0 where none was).
fn with_filled_column(csv: &str, prepared: &handkin::prepare::Prepared) -> String {
    let mut out = String::with_capacity(csv.len() + csv.len() / 8);
    for (k, line) in csv.lines().enumerate() {
        out.push_str(line);
        if k == 0 {
            out.push_str(",filled");
        } else {
            out.push_str(&format!(",{}", prepared.filled_in_frame(k - 1)));
        }
        out.push('\n');
    }
    out
}

/// `handkin angles A B C --model M --out-dir DIR`: each trial measured on
/// its own on a pool of threads, its angles in `DIR/<stem>.angles.csv`.
fn run_batch(a: &AnglesArgs) -> anyhow::Result<()> {
    let n = a.files.len();
    let instead = "each trial's angles go to DIR/<file stem>.angles.csv";
    crate::batch::refuse_single("--out", a.out.is_some(), n, instead)?;
    let dir = crate::batch::out_dir(a.out_dir.as_deref(), n, instead)?;
    let jobs = crate::batch::jobs(a.jobs, n)?;
    let outs = crate::batch::outputs_in(dir, &a.files, ".angles.csv")?;
    let mut inputs: Vec<&Path> = a.files.iter().map(PathBuf::as_path).collect();
    inputs.push(&a.model);
    crate::batch::check_and_create(&inputs, dir, &outs)?;
    let model = read_model(&a.model)?;
    let results = crate::batch::run_pool(&a.files, jobs, |k, file| {
        let angles = angles_one(a, &model, file, Some(&outs[k]))?;
        // The joints with an angle in some frame, in the CSV's order.
        let ranges = angles.ranges();
        let joints: Vec<String> = handkin::model::JointId::all()
            .into_iter()
            .filter(|j| ranges.iter().any(|r| r.joint == *j && r.frames > 0))
            .map(|j| j.id())
            .collect();
        Ok(crate::batch::Done {
            figures: vec![
                Figure::new(angles.n_frames.to_string(), angles.n_frames),
                Figure::new(joints.len().to_string(), joints),
                Figure::new(angles.warnings.len().to_string(), angles.warnings.clone()),
            ],
            warnings: angles.warnings,
        })
    });
    let outputs: Vec<Vec<PathBuf>> = outs.iter().map(|p| vec![p.clone()]).collect();
    let columns = [
        Column {
            header: "frames",
            key: "frames",
        },
        Column {
            header: "joints",
            key: "joints",
        },
        Column {
            header: "warnings",
            key: "warnings",
        },
    ];
    crate::batch::finish(&a.files, &outputs, &columns, &results, a.json)
}

/// The model's zero as `--json` gives it: its rule and each joint's offsets.
fn zero_json(zero: Option<&handkin::zero::ZeroJson>) -> Value {
    match zero {
        Some(z) => serde_json::to_value(z).unwrap_or(Value::Null),
        None => json!({"rule": "reference pose (the model records no zero)", "joints": {}}),
    }
}

/// The model's zero in words, for the summary.
fn zero_words(model: &ModelJson) -> String {
    match &model.zero {
        Some(z) => match z.kept_at_reference() {
            Some(k) => format!("zero {}; from the reference pose: {k}", z.rule),
            None => format!("zero {}", z.rule),
        },
        None => "from the reference pose (the model records no zero)".into(),
    }
}

fn to_json(
    angles: &Angles,
    file: &Path,
    model: &Path,
    zero: Option<&handkin::zero::ZeroJson>,
) -> Value {
    let mut joints = Map::new();
    for r in angles.ranges() {
        let entry = joints
            .entry(r.joint.id())
            .or_insert_with(|| Value::Object(Map::new()));
        if let Value::Object(m) = entry {
            m.insert(
                r.dof.name().to_string(),
                json!({"min": r.min_deg, "max": r.max_deg, "rom": r.rom_deg(), "frames": r.frames}),
            );
        }
    }
    // Each 2-DoF joint's order: which axis is fixed in the parent.
    for s in &angles.joints {
        let Some(order) = s.order else { continue };
        let entry = joints
            .entry(s.joint.id())
            .or_insert_with(|| Value::Object(Map::new()));
        if let Value::Object(m) = entry {
            m.insert("fixed_in_parent".into(), json!(order.parent_axis.name()));
            m.insert("order".into(), json!(order.formula()));
            m.insert(
                "order_from".into(),
                json!(if order.recorded { "model" } else { "default" }),
            );
        }
    }
    let mut series = Map::new();
    for (name, values) in angles.columns() {
        series.insert(name, json!(values));
    }
    json!({
        "file": file.display().to_string(),
        "model": model.display().to_string(),
        "frames": angles.n_frames,
        "rate_hz": angles.rate_hz,
        "units": "degrees",
        "joints": joints,
        "zero": zero_json(zero),
        "angles": series,
        "warnings": angles.warnings,
    })
}

fn cell(v: Option<f64>) -> String {
    v.map_or_else(|| "-".into(), |v| format!("{v:.1}"))
}

/// A person's summary: each joint's range of motion, flexion then abduction.
fn print_summary(angles: &Angles, model: &ModelJson) {
    println!(
        "joint angles of {} ({} frames at {} Hz), model {} ({} hand); degrees, {}",
        angles.source,
        angles.n_frames,
        angles.rate_hz,
        model.method,
        side_name(model.side),
        zero_words(model)
    );
    println!(
        "  {:<12} {:<10} {:>8} {:>8} {:>8} {:>8}",
        "joint", "angle", "min", "max", "range", "frames"
    );
    let ranges = angles.ranges();
    for j in handkin::model::JointId::all() {
        for dof in [Dof::Flexion, Dof::Abduction] {
            let Some(r) = ranges.iter().find(|r| r.joint == j && r.dof == dof) else {
                continue;
            };
            println!(
                "  {:<12} {:<10} {:>8} {:>8} {:>8} {:>8}",
                j.id(),
                dof.name(),
                cell(r.min_deg),
                cell(r.max_deg),
                cell(r.rom_deg()),
                r.frames
            );
        }
    }
    // The order each 2-DoF joint was split in, the parent's axis first.
    let mut parts = Vec::new();
    for parent_axis in [Dof::Flexion, Dof::Abduction] {
        let of: Vec<&handkin::angles::JointSeries> = angles
            .joints
            .iter()
            .filter(|s| s.order.is_some_and(|o| o.parent_axis == parent_axis))
            .collect();
        let Some(first) = of.first().and_then(|s| s.order) else {
            continue;
        };
        let ids: Vec<String> = of.iter().map(|s| s.joint.id()).collect();
        let default = if of.iter().any(|s| s.order.is_some_and(|o| !o.recorded)) {
            " (the model records no order: the default)"
        } else {
            ""
        };
        parts.push(format!(
            "{} at {}{default}",
            first.formula(),
            ids.join(", ")
        ));
    }
    if !parts.is_empty() {
        println!(
            "  2-DoF joints, the axis fixed in the parent first: {}",
            parts.join("; ")
        );
    }
}
