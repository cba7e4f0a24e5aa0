//! What is done to a trial as it is read, before anything is fitted or
//! measured, in this order:
//!
//! 0. **rescale**, when the user says the file's units or scale are wrong
//!    (`--units`, `--scale`; [`rescale`]), off by default;
//! 1. **trim** to a part of the trial ([`crate::select`]);
//! 2. **drop faulty samples**: ghost samples and swapped labels
//!    ([`crate::faults`]), on by default;
//! 3. **fill gaps** up to a number of frames ([`crate::gapfill`]), off by default;
//! 4. **low-pass** ([`crate::filter`]), off by default.
//!
//! The faults go before the filter, which would otherwise smear a 100 mm
//! ghost sample over its neighbours, and before the gap filler, which then
//! fills what they leave; the filter comes last, so that it smooths filled
//! and recorded samples alike. The segments (which markers move as one) come
//! from the protocol for a calibration ([`protocol_groups`]) and from the
//! model for angles ([`model_groups`]).

use handkin_io::MarkerData;

use crate::error::Error;
use crate::model::ModelJson;
use crate::protocol::Protocol;
use crate::select::{FrameRange, trim};

/// The largest `--scale` factor, and the smallest is its inverse: more
/// than any units mistake (1000, metres read as millimetres).
pub const MAX_SCALE: f64 = 1000.0;

/// Rescales `data` in place: its coordinates read in `units` instead of the
/// units its file declares (`--units`: a file in cm that says mm is read
/// ×10), then multiplied by `scale` (`--scale`, for a scale no unit gives,
/// such as a capture volume calibrated with the wrong wand length). The
/// result is in millimetres, its declared units `units` where given, and
/// one warning says what was done, so that the model records it.
///
/// # Errors
/// [`crate::ErrorKind::Request`] for a scale that is not finite or lies
/// outside 1/[`MAX_SCALE`]..[`MAX_SCALE`].
pub fn rescale(
    data: &mut MarkerData,
    units: Option<handkin_io::Units>,
    scale: Option<f64>,
) -> Result<(), Error> {
    if let Some(f) = scale
        && !(f.is_finite() && (1.0 / MAX_SCALE..=MAX_SCALE).contains(&f))
    {
        return Err(Error::new(
            crate::ErrorKind::Request,
            format!(
                "{}: --scale {f}: the factor must be a number from {} to {MAX_SCALE}",
                data.source,
                1.0 / MAX_SCALE
            ),
        ));
    }
    let mut factor = 1.0;
    let mut said = Vec::new();
    if let Some(u) = units {
        factor *= u.to_mm_factor() / data.declared_units.to_mm_factor();
        said.push(format!(
            "its coordinates read in {} (--units), not the {} the file declares",
            u.symbol(),
            data.declared_units.symbol()
        ));
        data.declared_units = u;
    }
    if let Some(f) = scale {
        factor *= f;
        said.push(format!("multiplied by {f} (--scale)"));
    }
    if factor != 1.0 {
        for track in &mut data.points {
            for p in track.iter_mut().flatten() {
                p.coords *= factor;
            }
        }
    }
    data.warnings.push(format!(
        "rescaled: {}; every coordinate ×{factor}",
        said.join(", then ")
    ));
    Ok(())
}

/// What [`prepare`] does; the default only checks for faults.
#[derive(Debug, Clone, PartialEq)]
pub struct Preparation {
    /// Keep only these frames.
    pub frames: Option<FrameRange>,
    /// Drop ghost samples and swapped labels ([`crate::faults::drop_faults`]).
    pub drop_faults: bool,
    /// Fill gaps of at most this many frames ([`crate::gapfill::fill_gaps`]).
    pub fill_gaps: Option<usize>,
    /// Low-pass at this cut-off, Hz ([`crate::filter::lowpass`]).
    pub lowpass_hz: Option<f64>,
    /// Read the coordinates in these units, whatever the file declares
    /// ([`rescale`]).
    pub units: Option<handkin_io::Units>,
    /// Then multiply every coordinate by this factor ([`rescale`]).
    pub scale: Option<f64>,
    /// Check for faults only the markers in the groups (a calibration or a
    /// measurement, which use no other): the others keep their samples, and
    /// no warning names them.
    pub faults_in_groups_only: bool,
}

impl Default for Preparation {
    fn default() -> Self {
        Preparation {
            frames: None,
            drop_faults: true,
            fill_gaps: None,
            lowpass_hz: None,
            units: None,
            scale: None,
            faults_in_groups_only: false,
        }
    }
}

/// A prepared trial and what was done to it.
#[derive(Debug, Clone, PartialEq)]
pub struct Prepared {
    /// The trial, its warnings followed by each step's.
    pub data: MarkerData,
    /// Samples dropped as faulty.
    pub dropped: usize,
    /// `[marker][frame]`: true where a sample was filled; empty when no gap
    /// was filled.
    pub filled: Vec<Vec<bool>>,
}

impl Prepared {
    /// How many samples were filled.
    pub fn filled_count(&self) -> usize {
        self.filled.iter().flatten().filter(|&&f| f).count()
    }

    /// How many markers were filled in frame `k` (0 when none was).
    pub fn filled_in_frame(&self, k: usize) -> usize {
        self.filled
            .iter()
            .filter(|m| m.get(k).copied().unwrap_or(false))
            .count()
    }
}

/// Each segment's markers, as labels, from a protocol.
pub fn protocol_groups(protocol: &Protocol) -> Vec<Vec<String>> {
    protocol
        .segments()
        .into_iter()
        .map(|s| protocol.labels(s))
        .collect()
}

/// Each segment's markers, as labels, from a calibrated model.
pub fn model_groups(model: &ModelJson) -> Vec<Vec<String>> {
    model
        .segments
        .values()
        .map(|s| s.markers.keys().cloned().collect())
        .collect()
}

/// The groups as marker indices of `data` (a trial's subject prefix is
/// matched afresh, [`crate::trial::model_marker_index`]); labels the trial
/// lacks are left out, and a marker named twice is kept in its first group.
pub fn resolve_groups(data: &MarkerData, groups: &[Vec<String>]) -> Vec<Vec<usize>> {
    let mut seen = vec![false; data.labels.len()];
    groups
        .iter()
        .map(|g| {
            g.iter()
                .filter_map(|l| crate::trial::model_marker_index(data, l))
                .filter(|&i| !std::mem::replace(&mut seen[i], true))
                .collect()
        })
        .collect()
}

/// Trims, drops faults, fills gaps and low-passes `data` as `p` says, with
/// `groups` the segments' markers (labels; see [`protocol_groups`] and
/// [`model_groups`]). With nothing to do, `data` comes back untouched.
///
/// # Errors
/// A frame range outside the trial, a cut-off at or above half the frame
/// rate, or a gap length above the filler's cap.
pub fn prepare(
    data: MarkerData,
    groups: &[Vec<String>],
    p: &Preparation,
) -> Result<Prepared, Error> {
    let mut data = data;
    if p.units.is_some() || p.scale.is_some() {
        rescale(&mut data, p.units, p.scale)?;
    }
    if let Some(range) = p.frames {
        data = trim(&data, range)?;
    }
    let indices = resolve_groups(&data, groups);
    let mut dropped = 0;
    if p.drop_faults {
        let f = crate::faults::drop_faults_of(&data, &indices, p.faults_in_groups_only)?;
        dropped = f.count();
        data = f.data;
    }
    let mut filled = Vec::new();
    if let Some(max) = p.fill_gaps {
        let f = crate::gapfill::fill_gaps(&data, &indices, max)?;
        filled = f.filled;
        data = f.data;
    }
    if let Some(hz) = p.lowpass_hz {
        data = crate::filter::lowpass(&data, hz)?;
    }
    Ok(Prepared {
        data,
        dropped,
        filled,
    })
}
