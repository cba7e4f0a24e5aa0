//! `handkin center` and `handkin axis`: one joint from one file.

use std::path::PathBuf;

use anyhow::Context;
use handkin::calibrate::plausibility;
use handkin::commands::{axis_checks, axis_json, center_checks, center_json, no_region_warning};
use handkin::joint::{FrameInfo, JointAxis, JointCenter, fit_axis_in, fit_center_in};
use handkin_fit::{
    AxisMethod, AxisOptions, CenterMethod, CenterOptions, DEFAULT_SEED, EsOptions, MarkerRadius,
    Trajectories, express_in_segment, track_segment,
};
use handkin_io::MarkerData;

/// What `center` and `axis` share: the file, the markers, the frame, the seed, the output form.
#[derive(Debug, clap::Args)]
pub struct FitArgs {
    /// The marker file (C3D, TRC, TSV or CSV).
    pub file: PathBuf,
    /// The markers of the moving (distal) segment, comma-separated.
    #[arg(long, value_delimiter = ',', required = true)]
    pub markers: Vec<String>,
    /// Three or more markers of the proximal segment: the moving markers are
    /// expressed in its technical frame before the fit.
    #[arg(long, value_delimiter = ',')]
    pub frame_markers: Option<Vec<String>>,
    /// Seed of the evolution strategy (esm).
    #[arg(long, default_value_t = DEFAULT_SEED)]
    pub seed: u64,
    /// Print one JSON object on stdout instead of a summary.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub trial: crate::trial_args::TrialArgs,
}

/// Arguments of `handkin center`.
#[derive(Debug, clap::Args)]
pub struct CenterArgs {
    #[command(flatten)]
    common: FitArgs,
    /// The estimator: cfs, bcls, bcls-direct, esm or geometric.
    #[arg(long, default_value = "esm")]
    pub method: CenterMethod,
    /// Replicates of the block bootstrap behind a 95% confidence ellipsoid
    /// for the centre (in the frame it was fitted in); 0, the default, for none.
    #[arg(long, default_value_t = 0)]
    pub bootstrap: usize,
}

/// Arguments of `handkin axis`.
#[derive(Debug, clap::Args)]
pub struct AxisArgs {
    #[command(flatten)]
    common: FitArgs,
    /// The estimator: cfs, esm or geometric.
    #[arg(long, default_value = "esm")]
    pub method: AxisMethod,
}

fn read(a: &FitArgs) -> anyhow::Result<MarkerData> {
    // The moving markers are one segment, and the frame markers another.
    let mut groups = vec![a.markers.clone()];
    groups.extend(a.frame_markers.clone());
    let data = a.trial.prepare(handkin::trial::read(&a.file)?, &groups)?;
    Ok(data)
}

/// The moving markers as the fit saw them: in the technical frame of the
/// frame markers when given, else as in the file.
fn fitted_markers(data: &MarkerData, a: &FitArgs) -> anyhow::Result<Trajectories> {
    let t = handkin::trial::select(data, &a.markers)?;
    let Some(frame) = &a.frame_markers else {
        return Ok(t);
    };
    let seg = track_segment(&handkin::trial::select(data, frame)?)?;
    Ok(express_in_segment(&t, &seg)?)
}

fn print_warnings(w: &[String]) {
    for w in w {
        eprintln!("warning: {w}");
    }
}

fn frame_line(f: &Option<FrameInfo>, data: &MarkerData) -> String {
    match f {
        Some(f) => format!(
            "lab frame at frame {} (index {})",
            data.first_frame + f.reference_frame as i64,
            f.reference_frame
        ),
        None => "file's frame".to_string(),
    }
}

/// The frame cluster's rigidity, for the text summary.
fn rigid_line(f: &Option<FrameInfo>) {
    if let Some(f) = f {
        println!(
            "  frame {}: rigid_rms_mm {:.3} (RMS distance of its markers from their rigid shape; \
             warned above {} mm)",
            f.markers.join(","),
            f.rigid_rms_mm,
            plausibility::RIGID_RMS_WARN_MM
        );
    }
}

/// Runs `handkin center`.
pub fn center(args: &CenterArgs) -> anyhow::Result<()> {
    let a = &args.common;
    crate::bounds::count("--bootstrap", args.bootstrap, crate::bounds::MAX_BOOTSTRAP)?;
    let data = read(a)?;
    let opts = CenterOptions {
        method: args.method,
        es: EsOptions {
            seed: a.seed,
            ..EsOptions::default()
        },
    };
    let mut r: JointCenter = fit_center_in(&data, &a.markers, a.frame_markers.as_deref(), &opts)
        .with_context(|| format!("handkin center {}", a.file.display()))?;
    let robust =
        plausibility::centre_rom_deg(&fitted_markers(&data, a)?, &r.fit.center, data.rate_hz);
    let (raw_rom, mut warnings) = center_checks(&data, &mut r, robust);
    let region = if args.bootstrap > 0 {
        let region = handkin::joint::center_region(
            &data,
            &a.markers,
            a.frame_markers.as_deref(),
            &opts,
            &r.fit,
            args.bootstrap,
            a.seed,
        )?;
        if region.is_none() {
            warnings.push(no_region_warning(args.bootstrap));
        }
        region
    } else {
        None
    };
    if a.json {
        let v = center_json(&data, &r, region.as_ref(), raw_rom, a.seed, &warnings);
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    let c = r.center_lab;
    println!(
        "centre of rotation of {} ({}), by {}",
        a.markers.join(","),
        data.source,
        r.fit.method
    );
    println!(
        "  centre: ({:.3}, {:.3}, {:.3}) mm in the {}",
        c.x,
        c.y,
        c.z,
        frame_line(&r.frame, &data)
    );
    if let (Some(p), Some(f)) = (&r.center_in_segment, &r.frame) {
        println!(
            "          ({:.3}, {:.3}, {:.3}) mm in the technical frame of {}",
            p.x,
            p.y,
            p.z,
            f.markers.join(",")
        );
    }
    summary_tail(
        &r.fit.markers,
        r.fit.rms_mm,
        (r.fit.rom_deg, raw_rom),
        r.fit.conditioning,
        r.fit.frames_used,
        r.fit.frames_skipped,
    );
    rigid_line(&r.frame);
    if let Some(sd) = r.fit.noise_sd_mm {
        println!("  noise estimate (bcls): {sd:.3} mm per coordinate");
    }
    if let Some(g) = &region {
        let s = g.ellipsoid.semi_axes_mm;
        println!(
            "  95% region: ellipsoid with semi-axes {:.2}, {:.2}, {:.2} mm in the {} ({} of {} \
             bootstrap replicates in blocks of {} frames)",
            s[0],
            s[1],
            s[2],
            if r.frame.is_some() {
                "technical frame"
            } else {
                "file's frame"
            },
            g.succeeded,
            g.replicates,
            g.block_frames
        );
    }
    if let Some(e) = &r.fit.es {
        println!(
            "  evolution strategy: {} after {} generations, {} evaluations (seed {})",
            e.stop, e.generations, e.evaluations, a.seed
        );
    }
    print_warnings(&warnings);
    Ok(())
}

/// The summary's common lines; `rom` is the range of motion (the fitted
/// rotation's, smoothed) and the estimator's own from the raw samples.
fn summary_tail(
    m: &[MarkerRadius],
    rms: f64,
    rom: (f64, f64),
    cond: f64,
    used: usize,
    skipped: usize,
) {
    println!(
        "  residual RMS {rms:.3} mm; range of motion {:.1} deg ({:.1} deg from the raw samples); \
         conditioning {cond:.2e}",
        rom.0, rom.1
    );
    println!("  frames used {used}, skipped {skipped}");
    for r in m {
        println!(
            "  {:<12} radius {:8.3} ± {:.3} mm over {} samples",
            r.label, r.mean_radius_mm, r.radius_sd_mm, r.samples
        );
    }
}

/// Runs `handkin axis`.
pub fn axis(args: &AxisArgs) -> anyhow::Result<()> {
    let a = &args.common;
    let data = read(a)?;
    let opts = AxisOptions {
        method: args.method,
        es: EsOptions {
            seed: a.seed,
            ..EsOptions::default()
        },
        ..AxisOptions::default()
    };
    let mut r: JointAxis = fit_axis_in(&data, &a.markers, a.frame_markers.as_deref(), &opts)
        .with_context(|| format!("handkin axis {}", a.file.display()))?;
    let robust = plausibility::hinge_rom_deg(
        &fitted_markers(&data, a)?,
        &r.fit.point,
        &r.fit.direction,
        data.rate_hz,
    );
    let (raw_rom, warnings) = axis_checks(&data, &mut r, robust);
    if a.json {
        let v = axis_json(&data, &r, raw_rom, a.seed, &warnings);
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    let (p, d) = (r.point_lab, r.direction_lab);
    println!(
        "axis of rotation of {} ({}), by {}",
        a.markers.join(","),
        data.source,
        r.fit.method
    );
    println!(
        "  point:     ({:.3}, {:.3}, {:.3}) mm in the {}",
        p.x,
        p.y,
        p.z,
        frame_line(&r.frame, &data)
    );
    println!("  direction: ({:.5}, {:.5}, {:.5})", d.x, d.y, d.z);
    if let (Some(p), Some(d), Some(f)) = (&r.point_in_segment, &r.direction_in_segment, &r.frame) {
        println!(
            "  in the technical frame of {}: point ({:.3}, {:.3}, {:.3}) mm, direction ({:.5}, {:.5}, {:.5})",
            f.markers.join(","),
            p.x,
            p.y,
            p.z,
            d.x,
            d.y,
            d.z
        );
    }
    summary_tail(
        &r.fit.markers,
        r.fit.rms_mm,
        (r.fit.rom_deg, raw_rom),
        r.fit.conditioning,
        r.fit.frames_used,
        r.fit.frames_skipped,
    );
    rigid_line(&r.frame);
    println!(
        "  planarity (out-of-plane spread ratio) {:.2e}",
        r.fit.planarity
    );
    for (e, what) in [
        (&r.fit.es_point, "point"),
        (&r.fit.es_direction, "direction"),
    ] {
        if let Some(e) = e {
            println!(
                "  evolution strategy ({what}): {} after {} generations, {} evaluations",
                e.stop, e.generations, e.evaluations
            );
        }
    }
    print_warnings(&warnings);
    Ok(())
}
