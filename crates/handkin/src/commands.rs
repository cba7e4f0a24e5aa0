//! One trial's work of `calibrate` and `angles` beyond the fits themselves,
//! shared by every front end: the `handkin` command line and the Python
//! module (`crates/python`) both call these, so that the same trial gives
//! them the same model and the same angles, bit for bit.
//!
//! What is here is the part of each command that decides something from the
//! trial's markers (which hand they are on), and the checks and JSON of a
//! single-joint fit (`center`, `axis`). Reading, preparing
//! ([`crate::prepare`]) and writing stay with each front end.

use handkin_fit::{EsReport, MarkerRadius};
use handkin_io::MarkerData;
use serde_json::{Value, json};

use crate::angles::{Angles, Measurer, TrialSide};
use crate::calibrate::{Calibration, CalibrationOptions, calibrate_full, side_from_geometry};
use crate::error::{Error, ErrorKind};
use crate::joint::{CenterRegion, FrameInfo, JointAxis, JointCenter};
use crate::model::{ModelJson, Side};
use crate::protocol::Protocol;

/// Why [`calibrate_trial`] or [`measure_trial`] failed.
///
/// The two cases are worded differently by the command line: a refusal is
/// printed as the command and its file, "caused by" the library's message;
/// a side that contradicts the markers is one sentence after the command and
/// its file. The Python module joins either to the command and its file with
/// `": "`, as the command line's batches print them.
#[derive(Debug)]
pub enum TrialError {
    /// The library refused the trial (a missing marker, a fit that failed,
    /// a protocol the method cannot serve, ...).
    Refused(Error),
    /// The markers are a hand of the other side than the one asked for.
    Side(Error),
}

impl TrialError {
    /// The library's error, whichever the case.
    pub fn error(&self) -> &Error {
        match self {
            Self::Refused(e) | Self::Side(e) => e,
        }
    }
}

impl std::fmt::Display for TrialError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.error().fmt(f)
    }
}

impl std::error::Error for TrialError {}

/// `right` or `left`.
pub fn side_name(side: Side) -> &'static str {
    match side {
        Side::Right => "right",
        Side::Left => "left",
    }
}

/// Calibrates one prepared trial as `handkin calibrate` does: with
/// [`calibrate_full`], then, where the markers show the other hand than the
/// protocol's side ([`side_from_geometry`], issue 14, item 6), either an
/// error or a second calibration of that side.
///
/// `side_said_by` names who set the side explicitly (the command line: `"--side"`
/// or `"the protocol"` for a protocol file): a contradiction is then a
/// [`TrialError::Side`]. With `None` (the built-in protocol's default side),
/// the side the markers show is used instead, and a warning says so.
///
/// # Errors
/// [`TrialError::Refused`] as [`calibrate_full`]; [`TrialError::Side`] as above.
pub fn calibrate_trial(
    data: &MarkerData,
    protocol: &Protocol,
    opts: &CalibrationOptions,
    side_said_by: Option<&str>,
) -> Result<Calibration, TrialError> {
    let mut cal = calibrate_full(data, protocol, opts).map_err(TrialError::Refused)?;
    if let Some(seen) = side_from_geometry(&cal.model)
        && seen != protocol.side
    {
        if let Some(who) = side_said_by {
            return Err(TrialError::Side(Error::new(
                ErrorKind::Request,
                format!(
                    "the markers are a {} hand's, but {who} says {}; give --side {} \
                     (or side = \"{}\" in the protocol) if the markers are right",
                    side_name(seen),
                    side_name(protocol.side),
                    side_name(seen),
                    side_name(seen)
                ),
            )));
        }
        let mut flipped = protocol.clone();
        flipped.side = seen;
        cal = calibrate_full(data, &flipped, opts).map_err(TrialError::Refused)?;
        cal.model.warnings.push(format!(
            "{}: side {} read from the markers (the built-in protocol's default is right)",
            data.source,
            side_name(seen)
        ));
    }
    Ok(cal)
}

/// Measures one prepared trial's joint angles with `model` as `handkin
/// angles` does: the model's markers resolved ([`Measurer::new`]), the side
/// the markers show checked against the model's ([`Measurer::trial_side`]),
/// then every frame measured. `model_name` names the model in messages (the
/// command line: its path).
///
/// # Errors
/// [`TrialError::Refused`] as [`Measurer::new`]; [`TrialError::Side`] when
/// the markers are of the other hand than the model's. A trial whose side
/// cannot be read is measured, with a warning.
pub fn measure_trial(
    model: &ModelJson,
    data: &MarkerData,
    model_name: &str,
) -> Result<Angles, TrialError> {
    let measurer = Measurer::new(model, data).map_err(TrialError::Refused)?;
    // A model of the other hand would read flexion as extension, and
    // abductions unrelated to the true ones.
    let side_warning = match measurer.trial_side(model, data) {
        TrialSide::Read(seen) if seen != model.side => {
            return Err(TrialError::Side(Error::new(
                ErrorKind::Request,
                format!(
                    "the markers are a {seen} hand's (read from the joint centres the \
                     trial's motion places beneath the dorsum's markers), but the model {model_name} is a \
                     {side} hand's; measure this trial with a model calibrated on a trial of the {seen} hand \
                     (handkin calibrate TRIAL --side {seen} --out MODEL)",
                    seen = side_name(seen),
                    side = side_name(model.side),
                ),
            )));
        }
        TrialSide::Read(_) => None,
        TrialSide::Unread(why) => Some(format!(
            "{}: which hand the markers are on cannot be read from this trial, so it is not checked \
             against the model's side ({}): {why}; make sure the trial is of the {} hand",
            data.source,
            side_name(model.side),
            side_name(model.side)
        )),
    };
    let mut angles = measurer.measure(data);
    if let Some(w) = side_warning {
        angles.warnings.push(w);
    }
    Ok(angles)
}

// The checks and JSON pieces of a single-joint fit (`handkin center`,
// `handkin axis`, and the Python module's `center` and `axis`).

/// The plausibility checks of a single-joint fit
/// ([`crate::calibrate::plausibility`]): the range of motion the fitted
/// rotation shows over time, smoothed (`robust`), in place of the
/// estimator's sample-by-sample `rom_deg` (its warning of a short range
/// restated on it; `errors` names the error the range would give), and
/// warnings for markers beyond a hand's scale from the estimate (`what`) and
/// for a frame cluster that is not rigid. Gives the estimator's own range.
pub fn plausibility_checks(
    rom_deg: &mut f64,
    warnings: &mut Vec<String>,
    robust: Option<f64>,
    errors: &str,
    radii: &[MarkerRadius],
    what: &str,
    frame: &Option<FrameInfo>,
) -> f64 {
    use crate::calibrate::plausibility;
    let raw = *rom_deg;
    if let Some(rom) = robust {
        *rom_deg = rom;
        plausibility::restate_rom_warning(warnings, rom, raw, errors);
    }
    warnings.extend(plausibility::radius_warning(radii, what));
    if let Some(f) = frame {
        warnings.extend(plausibility::rigid_warning(
            &format!("the frame of {}", f.markers.join(",")),
            f.rigid_rms_mm,
            &format!("; the fitted {what} is expressed in it"),
        ));
    }
    raw
}

/// [`plausibility_checks`] of a centre fit, given the range of motion its
/// rotation shows, smoothed (`robust`, from
/// [`crate::calibrate::plausibility::centre_rom_deg`]): the estimator's own
/// range, and the trial's and the fit's warnings ([`trial_warnings`]).
pub fn center_checks(
    data: &MarkerData,
    r: &mut JointCenter,
    robust: Option<f64>,
) -> (f64, Vec<String>) {
    let raw = plausibility_checks(
        &mut r.fit.rom_deg,
        &mut r.fit.warnings,
        robust,
        "centre errors of several mm",
        &r.fit.markers,
        "centre",
        &r.frame,
    );
    (raw, trial_warnings(data, &r.fit.warnings))
}

/// [`center_checks`] for an axis fit (`robust` from
/// [`crate::calibrate::plausibility::hinge_rom_deg`]).
pub fn axis_checks(
    data: &MarkerData,
    r: &mut JointAxis,
    robust: Option<f64>,
) -> (f64, Vec<String>) {
    let raw = plausibility_checks(
        &mut r.fit.rom_deg,
        &mut r.fit.warnings,
        robust,
        "axis errors of several degrees",
        &r.fit.markers,
        "axis",
        &r.frame,
    );
    (raw, trial_warnings(data, &r.fit.warnings))
}

/// An evolution strategy's report as JSON (`null` without one).
pub fn es_json(r: &Option<EsReport>) -> Value {
    match r {
        Some(r) => json!({
            "stop": r.stop.to_string(),
            "generations": r.generations,
            "evaluations": r.evaluations,
            "cost": r.cost,
        }),
        None => Value::Null,
    }
}

/// Each marker's radius about the estimate, as JSON.
pub fn radii_json(m: &[MarkerRadius]) -> Value {
    Value::Array(
        m.iter()
            .map(|r| {
                json!({
                    "label": r.label,
                    "samples": r.samples,
                    "mean_radius_mm": r.mean_radius_mm,
                    "radius_sd_mm": r.radius_sd_mm,
                })
            })
            .collect(),
    )
}

/// The proximal segment's technical frame of a fit, as JSON (`null` for a
/// fit in the lab), its reference frame also as the file's frame number.
pub fn frame_json(f: &Option<FrameInfo>, data: &MarkerData) -> Value {
    match f {
        Some(f) => json!({
            "markers": f.markers,
            "reference_frame": f.reference_frame,
            "reference_frame_number": data.first_frame + f.reference_frame as i64,
            "rigid_rms_mm": f.rigid_rms_mm,
            "undefined_frames": f.undefined_frames,
        }),
        None => Value::Null,
    }
}

/// A point as a JSON array `[x, y, z]`.
pub fn point_json(p: &nalgebra::Point3<f64>) -> Value {
    json!([p.x, p.y, p.z])
}

/// The trial's warnings, each prefixed with its source, then the fit's.
pub fn trial_warnings(data: &MarkerData, fit: &[String]) -> Vec<String> {
    data.warnings
        .iter()
        .map(|w| format!("{}: {w}", data.source))
        .chain(fit.iter().cloned())
        .collect()
}

/// The warning of a bootstrap that gave no region: fewer than
/// [`crate::uncertainty::MIN_REPLICATES`] of `replicates` succeeded.
pub fn no_region_warning(replicates: usize) -> String {
    format!(
        "bootstrap: fewer than {} of {replicates} replicates succeeded: no confidence region",
        crate::uncertainty::MIN_REPLICATES
    )
}

/// `handkin center --json`: one centre fit, its region, the estimator's own
/// range of motion (`raw_rom_deg`, from [`plausibility_checks`]), the seed
/// and every warning.
pub fn center_json(
    data: &MarkerData,
    r: &JointCenter,
    region: Option<&CenterRegion>,
    raw_rom_deg: f64,
    seed: u64,
    warnings: &[String],
) -> Value {
    json!({
        "file": data.source,
        "units": data.declared_units.to_string(),
        "method": r.fit.method.name(),
        "center": point_json(&r.center_lab),
        "confidence": region.map(|g| json!({
            "frame": if r.frame.is_some() { "technical frame" } else { "file" },
            "ellipsoid": g.ellipsoid,
            "replicates": g.replicates,
            "succeeded": g.succeeded,
            "block_frames": g.block_frames,
            "noise_sd_mm": g.noise_sd_mm,
        })),
        "center_in_frame": r.center_in_segment.as_ref().map(point_json),
        "frame": frame_json(&r.frame, data),
        "rms_mm": r.fit.rms_mm,
        "rom_deg": r.fit.rom_deg,
        "rom_unsmoothed_deg": raw_rom_deg,
        "frames_used": r.fit.frames_used,
        "frames_skipped": r.fit.frames_skipped,
        "conditioning": r.fit.conditioning,
        "markers": radii_json(&r.fit.markers),
        "noise_sd_mm": r.fit.noise_sd_mm,
        "iterations": r.fit.iterations,
        "es": es_json(&r.fit.es),
        "seed": seed,
        "warnings": warnings,
    })
}

/// `handkin axis --json`: one axis fit, as [`center_json`] is for a centre.
pub fn axis_json(
    data: &MarkerData,
    r: &JointAxis,
    raw_rom_deg: f64,
    seed: u64,
    warnings: &[String],
) -> Value {
    let dir = |d: &nalgebra::Unit<nalgebra::Vector3<f64>>| json!([d.x, d.y, d.z]);
    json!({
        "file": data.source,
        "units": data.declared_units.to_string(),
        "method": r.fit.method.name(),
        "point": point_json(&r.point_lab),
        "direction": dir(&r.direction_lab),
        "point_in_frame": r.point_in_segment.as_ref().map(point_json),
        "direction_in_frame": r.direction_in_segment.as_ref().map(dir),
        "frame": frame_json(&r.frame, data),
        "rms_mm": r.fit.rms_mm,
        "rom_deg": r.fit.rom_deg,
        "rom_unsmoothed_deg": raw_rom_deg,
        "frames_used": r.fit.frames_used,
        "frames_skipped": r.fit.frames_skipped,
        "conditioning": r.fit.conditioning,
        "planarity": r.fit.planarity,
        "markers": radii_json(&r.fit.markers),
        "iterations": r.fit.iterations,
        "es_point": es_json(&r.fit.es_point),
        "es_direction": es_json(&r.fit.es_direction),
        "seed": seed,
        "warnings": warnings,
    })
}
