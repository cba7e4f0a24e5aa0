//! The options every command that reads a trial shares: `--units`,
//! `--scale` (the file's coordinates read in other units, or rescaled),
//! `--frames A:B` or
//! `--time S:E` (a part of the trial), `--keep-faults` (no fault check),
//! `--fill-gaps N` and `--lowpass HZ` (a zero-lag low-pass filter), applied
//! in that order by [`handkin::prepare`]. See [`handkin::select`],
//! [`handkin::faults`], [`handkin::gapfill`] and [`handkin::filter`].

use handkin::prepare::{Preparation, Prepared, prepare};
use handkin::select::FrameRange;
use handkin_io::{MarkerData, Units};

fn parse_frames(text: &str) -> Result<FrameRange, String> {
    FrameRange::parse_frames(text).map_err(|e| e.to_string())
}

fn parse_units(text: &str) -> Result<Units, String> {
    Units::from_name(text).ok_or_else(|| format!("{text:?}: expected mm, cm or m"))
}

fn parse_time(text: &str) -> Result<FrameRange, String> {
    FrameRange::parse_time(text).map_err(|e| e.to_string())
}

/// `--lowpass`, `--fill-gaps`, `--keep-faults`, `--frames`, `--time`: what
/// to do to a trial as it is read.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct TrialArgs {
    /// Low-pass filter every marker coordinate at this cut-off, Hz (zero lag), after the fault check and --fill-gaps.
    ///
    /// A 2nd-order Butterworth run forward and backward (4th order, no lag),
    /// its cut-off corrected for the two passes (Winter 2009, §3.4), so that
    /// the result is at −3 dB at HZ; HZ must be below half the frame rate.
    /// Each run of samples between gaps is filtered on its own and padded
    /// by reflection at its ends; gaps stay gaps, and runs shorter than 10
    /// samples are left as they are (a warning counts them).
    #[arg(long, value_name = "HZ")]
    pub lowpass: Option<f64>,
    /// Use only frames A to B (0-based indices, B exclusive; `A:` or `:B` leave an end open).
    ///
    /// The indices count the file's frames from 0, whatever number the file
    /// gives its first frame: `100:600` is 500 frames, the 101st to the
    /// 600th. Outputs that name frames keep the file's frame numbers.
    #[arg(long, value_name = "A:B", value_parser = parse_frames, conflicts_with = "time")]
    pub frames: Option<FrameRange>,
    /// Use only the frames from S to E seconds (E exclusive; `S:` or `:E` leave an end open).
    ///
    /// Seconds count from the trial's first frame: the frames whose time
    /// k / rate is at least S and below E. Not with --frames.
    #[arg(long, value_name = "S:E", value_parser = parse_time)]
    pub time: Option<FrameRange>,
    /// Fill gaps of at most N frames: from the segment's other markers where it is rigid, else by a cubic spline.
    ///
    /// A gap's marker is carried by the rigid motion of three or more other
    /// markers of its segment (as Vicon Nexus's rigid-body fill does), by
    /// two of them and the spline, or by a cubic spline through the samples
    /// on either side. Gaps at the start or end of the trial, and gaps longer
    /// than N, stay gaps. Every filled sample is counted in a warning that
    /// names the marker and the frames; `angles` adds a `filled` column.
    /// After the fault check, before --lowpass.
    #[arg(long, value_name = "N")]
    pub fill_gaps: Option<usize>,
    /// Keep every sample: do not drop ghost samples and swapped labels.
    ///
    /// By default a sample far off its segment's shape (its distances to the
    /// segment's other markers) or off its own path (a spike) is dropped
    /// before anything else, and two markers whose samples fit each other's
    /// places are reported as swapped; a warning names each marker and the
    /// frames. See GUIDE.md, "Faulty samples".
    #[arg(long)]
    pub keep_faults: bool,
    /// Read the file's coordinates in these units (mm, cm or m), whatever it
    /// declares: for a file whose units are wrong or missing, as the
    /// "units or scale" warning names it. First of all the steps.
    #[arg(long, value_name = "UNITS", value_parser = parse_units)]
    pub units: Option<Units>,
    /// Multiply every coordinate by F (after --units): for a scale no unit
    /// gives. F from 0.001 to 1000.
    #[arg(long, value_name = "F")]
    pub scale: Option<f64>,
}

impl TrialArgs {
    /// Whether any option that changes the samples beyond the default fault
    /// check is given.
    pub fn any(&self) -> bool {
        self.lowpass.is_some()
            || self.frames.is_some()
            || self.time.is_some()
            || self.fill_gaps.is_some()
            || self.keep_faults
            || self.units.is_some()
            || self.scale.is_some()
    }

    /// What [`handkin::prepare::prepare`] is to do.
    pub fn preparation(&self) -> anyhow::Result<Preparation> {
        // clap refuses both together; this keeps a hand-built value honest.
        if self.frames.is_some() && self.time.is_some() {
            anyhow::bail!("--frames and --time cannot be used together");
        }
        if let Some(n) = self.fill_gaps {
            crate::bounds::count("--fill-gaps", n, crate::bounds::MAX_FRAMES as usize)?;
        }
        Ok(Preparation {
            frames: self.frames.or(self.time),
            drop_faults: !self.keep_faults,
            fill_gaps: self.fill_gaps,
            lowpass_hz: self.lowpass,
            units: self.units,
            scale: self.scale,
            faults_in_groups_only: false,
        })
    }

    /// Trims `data` to `--frames` or `--time`, drops its faulty samples
    /// (unless `--keep-faults`), fills its gaps (`--fill-gaps`) and filters
    /// it (`--lowpass`); `groups` are the segments' markers (labels), for
    /// the fault check and the gap filler. Each step's warnings travel in the
    /// returned data's warnings.
    pub fn prepare_full(
        &self,
        data: MarkerData,
        groups: &[Vec<String>],
    ) -> anyhow::Result<Prepared> {
        Ok(prepare(data, groups, &self.preparation()?)?)
    }

    /// [`TrialArgs::prepare_full`] for a command that uses only the
    /// segments' markers (`angles`): no other marker is checked for faults,
    /// so no warning names a marker the protocol leaves out.
    pub fn prepare_used(
        &self,
        data: MarkerData,
        groups: &[Vec<String>],
    ) -> anyhow::Result<Prepared> {
        let p = Preparation {
            faults_in_groups_only: true,
            ..self.preparation()?
        };
        Ok(prepare(data, groups, &p)?)
    }

    /// [`TrialArgs::prepare_full`], the data alone.
    pub fn prepare(&self, data: MarkerData, groups: &[Vec<String>]) -> anyhow::Result<MarkerData> {
        Ok(self.prepare_full(data, groups)?.data)
    }

    /// [`TrialArgs::prepare`] without the low-pass, and with only the
    /// segments' markers checked for faults, for a calibration: it
    /// filters the trial itself (`CalibrationOptions::lowpass_hz`, given
    /// `--lowpass`), so that the joints' zero at frame 0 comes from the
    /// unfiltered samples (DESIGN.md, "How is each joint's zero found?").
    pub fn prepare_unfiltered(
        &self,
        data: MarkerData,
        groups: &[Vec<String>],
    ) -> anyhow::Result<MarkerData> {
        let p = Preparation {
            lowpass_hz: None,
            faults_in_groups_only: true,
            ..self.preparation()?
        };
        Ok(prepare(data, groups, &p)?.data)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use handkin_io::{FileFormat, Units};
    use nalgebra::Point3;

    fn data() -> MarkerData {
        MarkerData {
            source: "t.trc".into(),
            labels: vec!["A".into()],
            rate_hz: 100.0,
            first_frame: 1,
            declared_units: Units::Millimetres,
            points: vec![
                (0..200)
                    .map(|k| Some(Point3::new(f64::from(k % 7), 0.0, 0.0)))
                    .collect(),
            ],
            warnings: vec![],
            format: FileFormat::Trc,
            software: None,
        }
    }

    #[test]
    fn nothing_given_changes_nothing() {
        let d = data();
        assert!(!TrialArgs::default().any());
        assert_eq!(TrialArgs::default().prepare(d.clone(), &[]).unwrap(), d);
    }

    #[test]
    fn trims_then_filters() {
        let a = TrialArgs {
            lowpass: Some(6.0),
            frames: Some(FrameRange::parse_frames("50:150").unwrap()),
            time: None,
            ..TrialArgs::default()
        };
        let out = a.prepare(data(), &[]).unwrap();
        let expected = handkin::filter::lowpass(
            &handkin::select::trim(&data(), FrameRange::parse_frames("50:150").unwrap()).unwrap(),
            6.0,
        )
        .unwrap();
        assert_eq!(out, expected);
        assert_eq!(out.first_frame, 51);
        let both = TrialArgs {
            time: Some(FrameRange::parse_time("0:1").unwrap()),
            ..a.clone()
        };
        assert!(both.prepare(data(), &[]).is_err());
        let bad = TrialArgs {
            lowpass: Some(f64::NAN),
            ..TrialArgs::default()
        };
        let e = format!("{:#}", bad.prepare(data(), &[]).unwrap_err());
        assert!(e.starts_with("t.trc: low-pass cut-off NaN Hz"), "{e}");
    }
}
