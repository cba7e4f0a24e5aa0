//! `handkin repeatability`: calibrate several trials of one subject and
//! measure how much each joint's centre and axes move between them
//! (Cerveri et al. 2005, "Real Movements", Fig. 9).
//!
//! The trials are calibrated in parallel. A trial that cannot be read or
//! calibrated is named with its error and left out; the others go on. The
//! first trial that calibrates is the reference whose technical frames are
//! the common frame (see [`handkin::repeatability`] for the alignment and the
//! measures). Repeatability is not accuracy: a bias shared by every trial
//! does not show.
//!
//! With `--simulate N` instead of files, the trials are N simulations of the
//! virtual hand that differ only in their noise's seed (the paper's Fig. 9
//! without a subject: a floor for real trials, not a prediction).
//!
//! With `FILE --windows K --markers … --frame-markers …` the command
//! measures one centre instead of the hand: the centre about which the
//! markers rotate in the frame of the frame markers, fitted in each of K
//! contiguous time windows of the one trial
//! ([`handkin::repeatability::windows`]). It is the stand-in for trials when
//! there is only one, and how the machinery is shown on real skin markers
//! (a hip, since no public 42-marker hand recording exists). `--json` prints
//! the same `trials` (the windows fitted) and `joints.<name>.center_sd_mm`
//! as for trials, with an empty `axis_sd_deg`, plus every window's fit;
//! `--out DIR` writes `repeatability.csv` with the same columns, the axis
//! cells empty, and no chart.
//!
//! With `--out DIR`, two files are written there (each atomically):
//! - `repeatability.csv`: every trial's estimate of every joint in the common
//!   frame;
//! - `repeatability.svg`: bar charts of each joint's centre spread (mm) and
//!   flexion-axis spread (degrees).

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::Context as _;
use handkin::calibrate::{CalMethod, CalibrationOptions};
use handkin::model::Side;
use handkin::repeatability::{
    Repeatability, WindowRepeatability, calibrate_trials, repeatability, simulated, windows,
};
use handkin::virtual_hand::{SimOptions, VirtualHand};
use handkin_fit::{CenterOptions, DEFAULT_SEED, EsOptions};
use handkin_io::MarkerData;
use rayon::prelude::*;
use serde_json::{Value, json};

use crate::calibrate_cmd::{load_protocol, write_atomic};

/// The header of `repeatability.csv`.
pub const CSV_HEADER: &str = "trial,file,joint,center_x,center_y,center_z,flexion_x,flexion_y,flexion_z,abduction_x,abduction_y,abduction_z";

/// Arguments of `handkin repeatability`.
#[derive(Debug, clap::Args)]
pub struct RepeatabilityArgs {
    /// The trials (TRC, C3D or TSV) of one subject, each one in which every joint moves
    /// (with --windows: one trial).
    #[arg(required_unless_present = "simulate", conflicts_with = "simulate", num_args = 1..)]
    pub files: Vec<PathBuf>,
    /// Instead of the whole hand over several trials: one centre over K contiguous
    /// time windows of one trial (needs --markers and --frame-markers).
    #[arg(long, value_name = "K", requires_all = ["markers", "frame_markers"], conflicts_with = "simulate")]
    pub windows: Option<usize>,
    /// With --windows: the markers of the moving segment, comma-separated.
    #[arg(long, value_delimiter = ',', requires = "windows")]
    pub markers: Option<Vec<String>>,
    /// With --windows: three or more markers of the proximal segment, whose
    /// technical frame the centre is fitted in.
    #[arg(long, value_delimiter = ',', requires = "windows")]
    pub frame_markers: Option<Vec<String>>,
    /// With --windows: the name of the joint in the output.
    #[arg(long, default_value = "joint", requires = "windows")]
    pub joint: String,
    /// Instead of files: N simulated trials of the virtual hand, differing only in
    /// the seed of their noise (Fig. 9 without a subject; a floor, not a prediction).
    #[arg(long, value_name = "N")]
    pub simulate: Option<usize>,
    /// With --simulate: the sampling rate of the simulated trials, Hz.
    #[arg(long, default_value_t = 100.0, requires = "simulate")]
    pub rate: f64,
    /// With --simulate: the seed of the first simulated trial's noise (trial k uses seed + k).
    #[arg(long, default_value_t = handkin::virtual_hand::DEFAULT_SEED, requires = "simulate")]
    pub sim_seed: u64,
    /// The marker protocol (TOML); default: the paper's 42 markers.
    #[arg(long, conflicts_with = "windows")]
    pub protocol: Option<PathBuf>,
    /// The estimator for every joint: esm, cfs or geometric.
    #[arg(long, default_value = "esm")]
    pub method: CalMethod,
    /// Base seed of the evolution strategies (the same for every trial).
    #[arg(long, default_value_t = DEFAULT_SEED)]
    pub seed: u64,
    /// Write repeatability.csv and repeatability.svg into this directory (created if missing).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print one JSON object on stdout instead of a table.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub trial: crate::trial_args::TrialArgs,
}

/// A trial that was left out.
struct Failure {
    file: String,
    error: String,
}

/// Runs `handkin repeatability`.
pub fn run(a: &RepeatabilityArgs) -> anyhow::Result<()> {
    if let Some(n) = a.simulate {
        crate::bounds::count("--simulate", n, crate::bounds::MAX_TRIALS)?;
    }
    if let Some(k) = a.windows {
        crate::bounds::count("--windows", k, crate::bounds::MAX_SMALL_COUNT)?;
    }
    if let Some(out) = &a.out {
        let inputs: Vec<&std::path::Path> = a.files.iter().map(|p| p.as_path()).collect();
        crate::bounds::outputs(&inputs, &[], &[("--out", out)])?;
    }
    if let Some(k) = a.windows {
        return run_windows(a, k);
    }
    let protocol = load_protocol(&a.protocol, &None)?;
    let opts = CalibrationOptions {
        method: a.method,
        seed: a.seed,
        lowpass_hz: a.trial.lowpass,
        ..CalibrationOptions::default()
    };
    if let Some(n) = a.simulate {
        if a.trial.any() {
            anyhow::bail!("--lowpass, --frames and --time apply to trial files, not to --simulate");
        }
        let sim = SimOptions {
            rate_hz: a.rate,
            seed: a.sim_seed,
            ..SimOptions::default()
        };
        // The protocol's side says which hand to simulate.
        let mut hand = VirtualHand::adult_male_right();
        if protocol.side == Side::Left {
            hand = hand.mirrored();
        }
        let rep = simulated(&hand, &protocol, &sim, &opts, n)?;
        return report(a, &rep, &[]);
    }
    // par_iter keeps the input order in what it collects. The reader's errors
    // name the file already; the calibration's are prefixed with it.
    let groups = handkin::prepare::protocol_groups(&protocol);
    let read: Vec<(String, anyhow::Result<MarkerData>)> = a
        .files
        .par_iter()
        .map(|f| {
            let d = handkin::trial::read(f).map_err(anyhow::Error::new);
            (
                f.display().to_string(),
                d.and_then(|d| a.trial.prepare_unfiltered(d, &groups)),
            )
        })
        .collect();
    let mut failures = Vec::new();
    let mut data = Vec::new();
    for (name, r) in read {
        match r {
            Ok(d) => data.push((name, d)),
            Err(e) => failures.push(Failure {
                file: name,
                error: e.to_string(),
            }),
        }
    }
    let trials: Vec<(String, &MarkerData)> = data.iter().map(|(n, d)| (n.clone(), d)).collect();
    let mut models = Vec::new();
    for (name, r) in calibrate_trials(&trials, &protocol, &opts) {
        match r {
            Ok(m) => models.push((name, m)),
            Err(e) => failures.push(Failure {
                file: name,
                error: e.to_string(),
            }),
        }
    }
    // In the order given, whichever step failed.
    failures.sort_by_key(|f| {
        a.files
            .iter()
            .position(|p| p.display().to_string() == f.file)
    });
    for f in &failures {
        eprintln!("warning: left out {}: {}", f.file, f.error);
    }
    if models.len() < 2 {
        anyhow::bail!(
            "only {} of {} trials calibrated; repeatability needs at least two",
            models.len(),
            a.files.len()
        );
    }
    let rep = repeatability(&models)?;
    report(a, &rep, &failures)
}

/// Writes the files, prints the table or the JSON, and the notes.
fn report(a: &RepeatabilityArgs, rep: &Repeatability, failures: &[Failure]) -> anyhow::Result<()> {
    if let Some(dir) = &a.out {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        write_atomic(&dir.join("repeatability.csv"), csv(rep).as_bytes())?;
        write_atomic(
            &dir.join("repeatability.svg"),
            svg(rep, a.method).as_bytes(),
        )?;
    }
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&to_json(rep, failures, a.method))?
        );
    } else {
        print_table(rep, failures, a.method);
        if let Some(dir) = &a.out {
            println!(
                "estimates and chart written to {}",
                dir.join("repeatability.{csv,svg}").display()
            );
        }
    }
    for n in &rep.notes {
        eprintln!("note: {n}");
    }
    Ok(())
}

fn to_json(rep: &Repeatability, failures: &[Failure], method: CalMethod) -> Value {
    let mut joints = serde_json::Map::new();
    for j in &rep.joints {
        let mut axis = serde_json::Map::new();
        axis.insert("flexion".into(), json!(j.flexion.sd_deg));
        if let Some(ab) = &j.abduction {
            axis.insert("abduction".into(), json!(ab.sd_deg));
        }
        joints.insert(
            j.joint.clone(),
            json!({
                "parent": j.parent,
                "n": j.n,
                "center_sd_mm": j.center_sd_mm,
                "center_principal_sd_mm": j.center_principal_sd_mm,
                "mean_center_in_parent": j.mean_center,
                "axis_sd_deg": axis,
            }),
        );
    }
    json!({
        "method": method.name(),
        "trials": rep.trials.len(),
        "files": rep.trials,
        "reference": rep.trials[0],
        "failures": failures
            .iter()
            .map(|f| json!({"file": f.file, "error": f.error}))
            .collect::<Vec<_>>(),
        "joints": joints,
        "notes": rep.notes,
    })
}

fn print_table(rep: &Repeatability, failures: &[Failure], method: CalMethod) {
    println!(
        "repeatability of {} trials (method {method}), in the technical frames of {}",
        rep.trials.len(),
        rep.trials[0]
    );
    for f in failures {
        println!("  left out {}: {}", f.file, f.error);
    }
    println!(
        "  {:<12} {:>3} {:>9} {:>26} {:>12} {:>14}",
        "joint", "n", "centre mm", "principal SDs mm", "flexion deg", "abduction deg"
    );
    for j in &rep.joints {
        let s = j.center_principal_sd_mm;
        println!(
            "  {:<12} {:>3} {:>9.3} {:>26} {:>12.3} {:>14}",
            j.joint,
            j.n,
            j.center_sd_mm,
            format!("{:.3} {:.3} {:.3}", s[0], s[1], s[2]),
            j.flexion.sd_deg,
            j.abduction
                .map(|a| format!("{:.3}", a.sd_deg))
                .unwrap_or_else(|| "-".into())
        );
    }
    println!(
        "  centre: RMS distance from the mean centre; axes: RMS angle from the mean axis.\n  \
         Spread between trials, not error: a bias common to every trial does not show."
    );
}

/// A CSV cell: quoted when it holds a comma, a quote or a line break.
fn cell(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

fn csv(rep: &Repeatability) -> String {
    let mut out = format!("{CSV_HEADER}\n");
    for e in &rep.estimates {
        let [cx, cy, cz] = e.center;
        let [fx, fy, fz] = e.flexion;
        let ab = e
            .abduction
            .map(|[x, y, z]| format!("{x},{y},{z}"))
            .unwrap_or_else(|| ",,".into());
        let _ = writeln!(
            out,
            "{},{},{},{cx},{cy},{cz},{fx},{fy},{fz},{ab}",
            e.trial,
            cell(&e.name),
            e.joint
        );
    }
    out
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// One panel of bars, one per joint, with its own scale.
fn panel(out: &mut String, y0: f64, title: &str, unit: &str, values: &[(String, f64)]) {
    const LEFT: f64 = 60.0;
    const BAR: f64 = 36.0;
    const HEIGHT: f64 = 200.0;
    let max = values.iter().map(|v| v.1).fold(0.0, f64::max);
    // A round top of the scale: 1, 2 or 5 times a power of ten.
    let top = if max > 0.0 && max.is_finite() {
        let p = 10f64.powf(max.log10().floor());
        [1.0, 2.0, 5.0, 10.0]
            .into_iter()
            .map(|m| m * p)
            .find(|t| *t >= max)
            .unwrap_or(10.0 * p)
    } else {
        1.0
    };
    let base = y0 + 30.0 + HEIGHT;
    let width = BAR * values.len() as f64;
    let _ = writeln!(
        out,
        r#"<text x="{LEFT}" y="{:.1}" font-size="14">{}</text>"#,
        y0 + 18.0,
        xml_escape(title)
    );
    for i in 0..=4 {
        let v = top * i as f64 / 4.0;
        let y = base - HEIGHT * i as f64 / 4.0;
        let _ = writeln!(
            out,
            r##"<line x1="{LEFT}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="#ddd"/><text x="{:.1}" y="{:.1}" font-size="10" text-anchor="end">{}</text>"##,
            LEFT + width,
            LEFT - 4.0,
            y + 3.0,
            fmt_tick(v)
        );
    }
    let _ = writeln!(
        out,
        r#"<text x="14" y="{:.1}" font-size="11" transform="rotate(-90 14 {:.1})" text-anchor="middle">{}</text>"#,
        base - HEIGHT / 2.0,
        base - HEIGHT / 2.0,
        xml_escape(unit)
    );
    for (i, (name, v)) in values.iter().enumerate() {
        let x = LEFT + BAR * i as f64 + 6.0;
        let h = if v.is_finite() {
            HEIGHT * (v / top).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let _ = writeln!(
            out,
            r##"<rect x="{x:.1}" y="{:.1}" width="{:.1}" height="{h:.1}" fill="#4477aa"><title>{}: {v:.4} {}</title></rect>"##,
            base - h,
            BAR - 12.0,
            xml_escape(name),
            xml_escape(unit)
        );
        let cx = x + (BAR - 12.0) / 2.0;
        let _ = writeln!(
            out,
            r#"<text x="{cx:.1}" y="{:.1}" font-size="10" text-anchor="end" transform="rotate(-60 {cx:.1} {:.1})">{}</text>"#,
            base + 12.0,
            base + 12.0,
            xml_escape(name)
        );
    }
    let _ = writeln!(
        out,
        r#"<line x1="{LEFT}" y1="{base:.1}" x2="{:.1}" y2="{base:.1}" stroke="black"/>"#,
        LEFT + width
    );
}

fn fmt_tick(v: f64) -> String {
    // The ticks are quarters of 1, 2 or 5 times a power of ten: four significant
    // digits show them exactly, and `{}` drops the trailing zeros.
    if v == 0.0 || !v.is_finite() {
        return "0".into();
    }
    let scale = 10f64.powi(3 - v.abs().log10().floor() as i32);
    format!("{}", (v * scale).round() / scale)
}

fn svg(rep: &Repeatability, method: CalMethod) -> String {
    let centres: Vec<(String, f64)> = rep
        .joints
        .iter()
        .map(|j| (j.joint.clone(), j.center_sd_mm))
        .collect();
    let flexion: Vec<(String, f64)> = rep
        .joints
        .iter()
        .map(|j| (j.joint.clone(), j.flexion.sd_deg))
        .collect();
    let width = 60.0 + 36.0 * centres.len().max(1) as f64 + 20.0;
    let height = 2.0 * 320.0;
    let mut out = format!(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width:.0}" height="{height:.0}" viewBox="0 0 {width:.0} {height:.0}" font-family="sans-serif">
<rect width="100%" height="100%" fill="white"/>
"#
    );
    panel(
        &mut out,
        0.0,
        &format!(
            "Centre spread over {} trials ({method}): RMS distance from the mean",
            rep.trials.len()
        ),
        "mm",
        &centres,
    );
    panel(
        &mut out,
        320.0,
        "Flexion axis spread: RMS angle from the mean axis",
        "degrees",
        &flexion,
    );
    out.push_str("</svg>\n");
    out
}

/// Runs `handkin repeatability FILE --windows K`: one centre over K windows of one trial.
fn run_windows(a: &RepeatabilityArgs, k: usize) -> anyhow::Result<()> {
    let [file] = a.files.as_slice() else {
        anyhow::bail!(
            "--windows takes exactly one trial, got {} files",
            a.files.len()
        );
    };
    let (Some(moving), Some(frame)) = (&a.markers, &a.frame_markers) else {
        anyhow::bail!("--windows needs --markers and --frame-markers");
    };
    let groups = [moving.clone(), frame.clone()];
    let data = a.trial.prepare(handkin::trial::read(file)?, &groups)?;
    let opts = CenterOptions {
        method: a.method.center(),
        es: EsOptions {
            seed: a.seed,
            ..EsOptions::default()
        },
    };
    let r = windows(&data, moving, frame, k, &opts)
        .with_context(|| format!("handkin repeatability {} --windows {k}", file.display()))?;
    if let Some(dir) = &a.out {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        write_atomic(
            &dir.join("repeatability.csv"),
            windows_csv(&r, &data, &a.joint).as_bytes(),
        )?;
    }
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&windows_json(&r, &data, a, frame))?
        );
    } else {
        print_windows(&r, &data, a, frame);
        if let Some(dir) = &a.out {
            println!(
                "estimates written to {}",
                dir.join("repeatability.csv").display()
            );
        }
    }
    for w in &data.warnings {
        eprintln!("warning: {}: {w}", data.source);
    }
    for f in &r.fits {
        for w in &f.warnings {
            eprintln!("warning: window {}: {w}", f.window);
        }
    }
    for f in &r.failures {
        eprintln!("warning: left out window {}: {}", f.window, f.error);
    }
    Ok(())
}

/// The file's own frame number of a 0-based index.
fn frame_number(data: &MarkerData, index: usize) -> i64 {
    data.first_frame + index as i64
}

fn windows_json(
    r: &WindowRepeatability,
    data: &MarkerData,
    a: &RepeatabilityArgs,
    frame: &[String],
) -> Value {
    let s = &r.spread;
    let mut joints = serde_json::Map::new();
    joints.insert(
        a.joint.clone(),
        json!({
            "parent": frame.join(","),
            "n": s.n,
            "center_sd_mm": s.sd_mm,
            "center_principal_sd_mm": s.principal_sd_mm,
            "mean_center_in_parent": s.mean,
            "axis_sd_deg": {},
        }),
    );
    json!({
        "file": r.source,
        "method": a.method.name(),
        "trials": s.n,
        "windows": r.windows,
        "frames": r.n_frames,
        "reference_window": r.reference,
        "window_fits": r.fits.iter().map(|w| json!({
            "window": w.window,
            "first_frame": w.first,
            "last_frame": w.last,
            "first_frame_number": frame_number(data, w.first),
            "last_frame_number": frame_number(data, w.last),
            "frames_used": w.frames_used,
            "rom_deg": w.rom_deg,
            "rms_mm": w.rms_mm,
            "center_in_parent": w.center,
            "warnings": w.warnings,
        })).collect::<Vec<_>>(),
        "failures": r.failures.iter().map(|f| json!({
            "window": f.window,
            "first_frame": f.first,
            "last_frame": f.last,
            "error": f.error,
        })).collect::<Vec<_>>(),
        "joints": joints,
    })
}

fn print_windows(
    r: &WindowRepeatability,
    data: &MarkerData,
    a: &RepeatabilityArgs,
    frame: &[String],
) {
    println!(
        "repeatability of {} over {} windows of {} (method {}), in the technical frame of {} \
         (that of window {})",
        a.joint,
        r.windows,
        r.source,
        a.method,
        frame.join(","),
        r.reference
    );
    println!(
        "  {:>6} {:>13} {:>5} {:>8} {:>7}  centre in the common frame, mm",
        "window", "frames", "used", "RoM deg", "RMS mm"
    );
    for w in &r.fits {
        println!(
            "  {:>6} {:>13} {:>5} {:>8.1} {:>7.3}  ({:.2}, {:.2}, {:.2})",
            w.window,
            format!(
                "{}–{}",
                frame_number(data, w.first),
                frame_number(data, w.last)
            ),
            w.frames_used,
            w.rom_deg,
            w.rms_mm,
            w.center[0],
            w.center[1],
            w.center[2]
        );
    }
    for f in &r.failures {
        println!("  left out window {}: {}", f.window, f.error);
    }
    let s = &r.spread;
    println!(
        "  centre spread over {} windows: {:.3} mm RMS distance from the mean; principal SDs {:.3} {:.3} {:.3} mm",
        s.n, s.sd_mm, s.principal_sd_mm[0], s.principal_sd_mm[1], s.principal_sd_mm[2]
    );
    println!(
        "  Spread between windows of one trial, not error: the windows share the marker placement and the session."
    );
}

fn windows_csv(r: &WindowRepeatability, data: &MarkerData, joint: &str) -> String {
    let mut out = format!("{CSV_HEADER}\n");
    for w in &r.fits {
        let [cx, cy, cz] = w.center;
        let _ = writeln!(
            out,
            "{},{},{},{cx},{cy},{cz},,,,,,",
            w.window,
            cell(&format!(
                "{} [frames {}–{}]",
                r.source,
                frame_number(data, w.first),
                frame_number(data, w.last)
            )),
            cell(joint)
        );
    }
    out
}
