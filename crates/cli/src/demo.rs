//! `handkin demo`: the built-in examples.
//!
//! By default, the main job on the virtual hand: one simulated 42-marker
//! trial (1 mm noise and the 1 mm dorsum artefact, as in the paper's
//! "Kinematic Chain" experiment) is calibrated with the default bootstrap,
//! each joint's errors are printed against the truth, and the trial, the
//! truth, the model, a short text report and the HTML report
//! ([`handkin::report`]) are written to `demo/`. With `--joint`, a single
//! simulated phalanx fitted with every centre and axis method. It needs no
//! file and no network.

use handkin::sim::{JointTrial, NoiseModel};
use handkin_fit::{
    AxisMethod, AxisOptions, CenterMethod, CenterOptions, DEFAULT_SEED, EsOptions, Trajectories,
    fit_axis, fit_center,
};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};

/// Arguments of `handkin demo`.
#[derive(Debug, clap::Args)]
pub struct DemoArgs {
    /// Run the single-joint example instead: one phalanx, every method.
    #[arg(long)]
    pub joint: bool,
    /// Where the whole-hand demo writes its files.
    #[arg(long, default_value = "demo")]
    pub out: std::path::PathBuf,
    /// The calibration method of the whole-hand demo: esm, cfs or geometric.
    #[arg(long, default_value = "esm")]
    pub method: handkin::calibrate::CalMethod,
    /// Flexion range of the simulated joint, degrees (--joint).
    #[arg(long, default_value_t = 30.0)]
    pub rom: f64,
    /// Random noise amplitude, mm (and, for the hand, the dorsum artefact's).
    #[arg(long, default_value_t = 1.0)]
    pub noise: f64,
    /// Noise model: half (uniform ±a/2), full (uniform ±a) or gauss (sd a).
    #[arg(long, default_value = "half")]
    pub noise_model: NoiseModel,
    /// Seed of the noise and of the evolution strategy.
    #[arg(long, default_value_t = DEFAULT_SEED)]
    pub seed: u64,
}

fn to_lab(t: &Trajectories, lab_from_joint: &Isometry3<f64>) -> anyhow::Result<Trajectories> {
    let samples = t
        .samples()
        .iter()
        .map(|m| m.iter().map(|p| p.map(|p| lab_from_joint * p)).collect())
        .collect();
    Ok(Trajectories::new(t.labels().to_vec(), samples)?)
}

/// Runs `handkin demo`.
pub fn run(a: &DemoArgs) -> anyhow::Result<()> {
    if a.joint {
        single_joint(a)
    } else {
        whole_hand(a)
    }
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn signed_angle_deg(a: [f64; 3], b: [f64; 3]) -> f64 {
    (a[0] * b[0] + a[1] * b[1] + a[2] * b[2])
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees()
}

fn whole_hand(a: &DemoArgs) -> anyhow::Result<()> {
    use handkin::calibrate::{CalibrationOptions, calibrate_full};
    use handkin::model::{JointId, Side};
    use handkin::protocol::Protocol;
    use handkin::virtual_hand::{SimOptions, VirtualHand, simulate};
    use std::fmt::Write as _;

    let protocol = Protocol::paper42(Side::Right);
    let sim_opts = SimOptions {
        noise_mm: a.noise,
        artifact_mm: a.noise,
        noise_model: a.noise_model,
        seed: a.seed,
        // Motion as a person makes it: every joint moving through the whole
        // trial, the wrist's deviation with its flexion.
        motion: handkin::virtual_hand::HandMotion::coupled(a.seed),
        ..SimOptions::default()
    };
    let sim = simulate(&VirtualHand::adult_male_right(), &sim_opts, &protocol)?;
    let start = std::time::Instant::now();
    let opts = CalibrationOptions {
        method: a.method,
        seed: a.seed,
        bootstrap: handkin::uncertainty::DEFAULT_REPLICATES,
        ..CalibrationOptions::default()
    };
    let cal = calibrate_full(&sim.markers, &protocol, &opts)?;
    let model = &cal.model;
    let took = start.elapsed();
    std::fs::create_dir_all(&a.out)
        .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", a.out.display()))?;
    let trial_path = a.out.join("trial.trc");
    handkin_io::write_trc(&sim.markers, &trial_path)?;
    crate::calibrate_cmd::write_atomic(
        &a.out.join("truth.json"),
        serde_json::to_string_pretty(&sim.truth)?.as_bytes(),
    )?;
    crate::calibrate_cmd::write_atomic(
        &a.out.join("model.json"),
        serde_json::to_string_pretty(&model)?.as_bytes(),
    )?;
    let mut report = String::new();
    let _ = writeln!(
        report,
        "handkin demo: the virtual hand (adult male, right, coupled motion), {} frames at {} Hz, 42 markers,",
        sim.markers.n_frames(),
        sim.markers.rate_hz
    );
    let _ = writeln!(
        report,
        "noise {} mm ({}), dorsum artefact {} mm, seed {}; calibrated with {} and a \
         {}-replicate bootstrap in {:.0} ms",
        a.noise,
        a.noise_model,
        a.noise,
        a.seed,
        a.method,
        opts.bootstrap,
        took.as_secs_f64() * 1e3
    );
    let _ = writeln!(report);
    let _ = writeln!(
        report,
        "  {:<12} {:>12} {:>16} {:>18}",
        "joint", "CoR error mm", "flexion axis deg", "abduction axis deg"
    );
    let (mut worst_c, mut worst_a) = (0.0f64, 0.0f64);
    for j in JointId::all() {
        let (m, t) = (&model.joints[&j.id()], &sim.truth.joints[&j.id()]);
        let dc = dist(m.center, t.center);
        let da = signed_angle_deg(m.axes.flexion, t.axes.flexion);
        let ab = match (m.axes.abduction, t.axes.abduction) {
            (Some(x), Some(y)) => format!(
                "{:.2}",
                signed_angle_deg(x, y).min(180.0 - signed_angle_deg(x, y))
            ),
            _ => "-".into(),
        };
        worst_c = worst_c.max(dc);
        worst_a = worst_a.max(da);
        let _ = writeln!(
            report,
            "  {:<12} {:>12.3} {:>16.3} {:>18}",
            j.id(),
            dc,
            da,
            ab
        );
    }
    let _ = writeln!(report);
    let _ = writeln!(
        report,
        "worst: {worst_c:.2} mm, {worst_a:.2} deg. {} warnings:",
        model.warnings.len()
    );
    for w in &model.warnings {
        let _ = writeln!(report, "  - {w}");
    }
    let _ = writeln!(
        report,
        "\nfiles in {}: trial.trc (the markers), truth.json (the true model), model.json (the calibration), \
         report.txt (this), report.html (the calibration's report: open it in a browser)",
        a.out.display()
    );
    crate::calibrate_cmd::write_atomic(&a.out.join("report.txt"), report.as_bytes())?;
    let meta = handkin::report::ReportMeta {
        input: trial_path.display().to_string(),
        protocol: format!("{} (built-in)", protocol.name),
        method: a.method.name().to_string(),
        seed: a.seed,
        bootstrap: opts.bootstrap,
        handkin_version: env!("CARGO_PKG_VERSION").to_string(),
        command_line: crate::calibrate_cmd::command_line(),
    };
    let html_path = a.out.join("report.html");
    crate::calibrate_cmd::write_atomic(&html_path, handkin::report::html(&cal, &meta).as_bytes())?;
    print!("{report}");
    println!("report written to {}", html_path.display());
    Ok(())
}

fn single_joint(a: &DemoArgs) -> anyhow::Result<()> {
    // Where the joint sits in the lab: any rigid placement would do.
    let lab_from_joint = Isometry3::from_parts(
        Translation3::new(250.0, 120.0, 900.0),
        UnitQuaternion::from_euler_angles(0.4, -0.3, 1.2),
    );
    let es = EsOptions {
        seed: a.seed,
        ..EsOptions::default()
    };
    println!(
        "handkin demo: a simulated index proximal phalanx, 3 markers 16-25 mm from the joint,"
    );
    println!(
        "50 Hz for 5 s, flexion 0-{:.0} deg with +/-10 deg abduction, noise {} mm ({}, sd {:.3} mm), seed {}",
        a.rom,
        a.noise,
        a.noise_model,
        a.noise_model.sd(a.noise),
        a.seed
    );
    let trial = JointTrial {
        noise_model: a.noise_model,
        ..JointTrial::center(a.rom, a.noise, 0.0, a.seed)
    };
    let data = to_lab(&trial.markers()?, &lab_from_joint)?;
    let truth = lab_from_joint * trial.true_center();
    println!();
    println!(
        "centre of rotation; truth ({:.3}, {:.3}, {:.3}) mm",
        truth.x, truth.y, truth.z
    );
    println!(
        "  {:<10} {:>30} {:>10} {:>9} {:>9}",
        "method", "estimate (mm)", "error mm", "rms mm", "rom deg"
    );
    for m in CenterMethod::ALL {
        let fit = fit_center(&data, &CenterOptions { method: m, es })?;
        println!(
            "  {:<10} {:>30} {:>10.3} {:>9.3} {:>9.1}",
            m.name(),
            fmt_point(&fit.center),
            (fit.center - truth).norm(),
            fit.rms_mm,
            fit.rom_deg
        );
        for w in &fit.warnings {
            println!("  {:<10} warning: {w}", "");
        }
    }
    let trial = JointTrial {
        noise_model: a.noise_model,
        ..JointTrial::axis(a.rom, a.noise, 0.0, a.seed.wrapping_add(1))
    };
    let data = to_lab(&trial.markers()?, &lab_from_joint)?;
    let axis = lab_from_joint.rotation * trial.true_axis();
    let point = lab_from_joint * trial.true_center();
    println!();
    println!(
        "hinge axis (pure flexion, the middle phalanx); truth through ({:.3}, {:.3}, {:.3}) mm along ({:.4}, {:.4}, {:.4})",
        point.x, point.y, point.z, axis.x, axis.y, axis.z
    );
    println!(
        "  {:<10} {:>28} {:>10} {:>12} {:>9}",
        "method", "direction", "angle deg", "offset mm", "rom deg"
    );
    for m in AxisMethod::ALL {
        let fit = fit_axis(
            &data,
            &AxisOptions {
                method: m,
                es,
                ..AxisOptions::default()
            },
        )?;
        let angle = fit.direction.dot(&axis).abs().min(1.0).acos().to_degrees();
        let w = point - fit.point;
        let offset = (w - fit.direction.as_ref() * fit.direction.dot(&w)).norm();
        println!(
            "  {:<10} {:>28} {:>10.3} {:>12.3} {:>9.1}",
            m.name(),
            format!(
                "({:.4}, {:.4}, {:.4})",
                fit.direction.x, fit.direction.y, fit.direction.z
            ),
            angle,
            offset,
            fit.rom_deg
        );
        for w in &fit.warnings {
            println!("  {:<10} warning: {w}", "");
        }
    }
    println!();
    println!(
        "offset = distance of the true centre from the estimated axis. Try --rom 10 --noise 2."
    );
    Ok(())
}

fn fmt_point(p: &Point3<f64>) -> String {
    format!("({:.3}, {:.3}, {:.3})", p.x, p.y, p.z)
}
