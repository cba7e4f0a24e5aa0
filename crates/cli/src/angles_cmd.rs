//! `handkin angles`: every joint's angles in every frame of a trial, with a calibrated model.

use std::path::PathBuf;

use anyhow::Context;
use handkin::angles::{Angles, measure};
use handkin::model::{ModelJson, Side};
use handkin::virtual_hand::Dof;
use serde_json::{Map, Value, json};

use crate::calibrate_cmd::write_atomic;

const CONVENTIONS: &str = "\
Angles are in degrees, for every frame, from the model's reference pose
(frame 0 of the calibration trial), where every angle is 0. Any trial
recorded with the same markers can be measured.

Signs, the same on a left and a right hand:
  flexion    positive = flexion, negative = extension (every joint);
  abduction  positive = towards the radial (thumb) side: radial deviation at
             the wrist, radial motion of each finger at its MCP (abduction
             of the index, adduction of the ring and little fingers); at the
             thumb's TM, positive = palmar abduction.
ISB (Wu et al. 2005) puts ulnar deviation positive at the wrist: negate
wrist.abduction to compare. Order: abduction about the parent's axis, then
flexion about the child's (R = R_abd * R_flex); no axial rotation.

CSV columns: frame (0-based), time (s from the first frame), then
<joint>.flexion for every joint and <joint>.abduction for the 2-DoF joints
(wrist, thumb_tm, *_mcp of the fingers). An empty cell is a missing angle
(a segment with fewer than three markers, or a missing fingertip marker),
never zero. A model from `calibrate --method chain` is measured through its
chain by inverse kinematics, so one or two markers on a segment suffice;
there a joint is empty only where no marker on its segment or beyond is seen.
See GUIDE.md, \"Joint angles\".";

/// Arguments of `handkin angles`.
#[derive(Debug, clap::Args)]
#[command(after_long_help = CONVENTIONS, after_help = CONVENTIONS)]
pub struct AnglesArgs {
    /// The trial (TRC, C3D, CSV or TSV), recorded with the model's markers.
    pub file: PathBuf,
    /// The calibrated model (`handkin calibrate --out hand.json`).
    #[arg(long)]
    pub model: PathBuf,
    /// Write every frame's angles here (CSV).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print one JSON object (ranges, every angle, warnings) instead of a summary.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub trial: crate::trial_args::TrialArgs,
}

/// Runs `handkin angles`.
pub fn run(a: &AnglesArgs) -> anyhow::Result<()> {
    if let Some(out) = &a.out {
        crate::bounds::outputs(&[&a.file, &a.model], &[("--out", out)], &[])?;
    }
    let text = std::fs::read_to_string(&a.model)
        .with_context(|| format!("cannot read the model {}", a.model.display()))?;
    let model: ModelJson = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a handkin model file", a.model.display()))?;
    let data = a.trial.prepare(handkin::trial::read(&a.file)?)?;
    let angles = measure(&model, &data).with_context(|| {
        format!(
            "handkin angles {} --model {}",
            a.file.display(),
            a.model.display()
        )
    })?;
    if let Some(out) = &a.out {
        write_atomic(out, angles.to_csv().as_bytes())?;
    }
    if a.json {
        println!("{}", serde_json::to_string(&to_json(&angles, a))?);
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

fn to_json(angles: &Angles, a: &AnglesArgs) -> Value {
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
    let mut series = Map::new();
    for (name, values) in angles.columns() {
        series.insert(name, json!(values));
    }
    json!({
        "file": a.file.display().to_string(),
        "model": a.model.display().to_string(),
        "frames": angles.n_frames,
        "rate_hz": angles.rate_hz,
        "units": "degrees",
        "joints": joints,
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
        "joint angles of {} ({} frames at {} Hz), model {} ({} hand); degrees from the reference pose",
        angles.source,
        angles.n_frames,
        angles.rate_hz,
        model.method,
        match model.side {
            Side::Right => "right",
            Side::Left => "left",
        }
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
}
