//! Each segment's pose in every frame of a trial, from a calibrated model.
//!
//! A model file keeps, for every segment with three or more markers, the
//! markers' template in the segment's technical frame (TCS)
//! (`segments.<id>.markers`). In any trial recorded with the same markers,
//! fitting that template to the markers of a frame
//! ([`handkin_fit::fit_rigid`], Söderkvist and Wedin's least-squares rigid
//! fit) gives the segment's `lab_from_segment` in that frame. The calibration
//! trial and any other trial are treated alike: the same template, so the
//! same technical frame.
//!
//! A frame with fewer than three of a segment's markers present leaves the
//! segment undefined there (`None`); the segment is reported once, with the
//! number of such frames. Segments with fewer than three markers (the distal
//! phalanges) get no pose: [`crate::angles`] reads their single marker in
//! the parent's frame instead.

use std::collections::BTreeMap;

use handkin_fit::fit_rigid;
use handkin_io::MarkerData;
use nalgebra::{Isometry3, Point3};

use crate::error::{Error, ErrorKind};
use crate::model::{ModelJson, SegmentId};
use crate::trial;

/// One marker of a segment's template, found in the trial.
#[derive(Debug, Clone, PartialEq)]
pub struct TemplateMarker {
    /// The protocol label (the key in `segments.<id>.markers`).
    pub label: String,
    /// Its index in the trial's [`MarkerData`].
    pub index: usize,
    /// Its position in the model: in the segment's technical frame, or, for a
    /// single-marker segment, in the parent's technical frame at the
    /// reference pose; mm.
    pub position: Point3<f64>,
}

/// The templates of every segment of a model, resolved against one trial's labels.
#[derive(Debug, Clone, PartialEq)]
pub struct Templates {
    /// Segment → its markers, in label order. A marker the trial lacks has
    /// an index beyond the file, so that it reads as missing in every frame.
    pub segments: BTreeMap<SegmentId, Vec<TemplateMarker>>,
    /// The model's markers the trial lacks.
    pub absent: Vec<String>,
}

/// Every segment's pose in every frame of one trial.
#[derive(Debug, Clone, PartialEq)]
pub struct SegmentPoses {
    /// The number of frames of the trial.
    pub n_frames: usize,
    /// Segment (three or more markers) → `lab_from_segment` per frame;
    /// `None` where fewer than three of its markers are present.
    pub lab_from_segment: BTreeMap<SegmentId, Vec<Option<Isometry3<f64>>>>,
    /// Warnings, each once: a segment undefined in some frames, with the count.
    pub warnings: Vec<String>,
}

/// Finds every marker of the model's templates in the trial.
///
/// Labels are matched with [`crate::trial::model_marker_index`], so a
/// subject prefix (`Subject:RSP`) on either side is ignored, and a trial
/// with another subject's prefix than the model's is matched afresh.
///
/// A marker the trial lacks reads as missing in every frame, so that only
/// the joints that need it are empty (issue 14, item 7), and a warning
/// names it; if the trial lacks more than half of the model's markers, it
/// is not a trial of this model's markers, and that is an error.
///
/// # Errors
/// [`ErrorKind::UnknownMarker`] when the file lacks more than half of the
/// model's markers, listing them, each with the closest labels present;
/// [`ErrorKind::Request`] for a segment id the model does not know.
pub fn resolve(model: &ModelJson, data: &MarkerData) -> Result<Templates, Error> {
    let mut segments = BTreeMap::new();
    let mut missing = Vec::new();
    let mut total = 0usize;
    for (id, seg) in &model.segments {
        let sid = SegmentId::from_id(id).ok_or_else(|| {
            Error::new(
                ErrorKind::Request,
                format!("the model names an unknown segment {id:?}"),
            )
        })?;
        let mut markers = Vec::with_capacity(seg.markers.len());
        for (label, p) in &seg.markers {
            total += 1;
            match crate::trial::model_marker_index(data, label) {
                Some(index) => markers.push(TemplateMarker {
                    label: label.clone(),
                    index,
                    position: Point3::new(p[0], p[1], p[2]),
                }),
                None => {
                    missing.push(label.clone());
                    markers.push(TemplateMarker {
                        label: label.clone(),
                        index: usize::MAX,
                        position: Point3::new(p[0], p[1], p[2]),
                    });
                }
            }
        }
        segments.insert(sid, markers);
    }
    if 2 * missing.len() > total {
        return Err(trial::missing_labels(data, &missing, total, "the model's"));
    }
    Ok(Templates {
        segments,
        absent: missing,
    })
}

/// Fits every segment's template (three or more markers) to every frame of
/// `data`; for a chain model, every segment's pose by inverse kinematics of
/// the chain ([`crate::chain_angles::ChainMeasurer::segment_poses`]).
///
/// # Errors
/// As [`resolve`].
pub fn segment_poses(model: &ModelJson, data: &MarkerData) -> Result<SegmentPoses, Error> {
    // A chain model's segments need not carry three markers: their poses
    // come from inverse kinematics of the whole chain.
    if let Some(chain) = crate::chain_angles::ChainMeasurer::new(model, data)? {
        return Ok(chain.segment_poses(data));
    }
    let templates = resolve(model, data)?;
    Ok(poses_of(&templates, data))
}

/// Fits the resolved templates to every frame of `data` (see [`segment_poses`]).
pub fn poses_of(templates: &Templates, data: &MarkerData) -> SegmentPoses {
    let n = data.n_frames();
    let mut lab_from_segment = BTreeMap::new();
    let mut warnings = Vec::new();
    if !templates.absent.is_empty() {
        warnings.push(format!(
            "{}: {} of the model's markers are not in the file ({}); the joints that need them are empty",
            data.source,
            templates.absent.len(),
            templates.absent.join(", ")
        ));
    }
    for (seg, markers) in &templates.segments {
        if markers.len() < 3 {
            continue;
        }
        let template: Vec<Point3<f64>> = markers.iter().map(|m| m.position).collect();
        let trajectories: Vec<&[Option<Point3<f64>>]> = markers
            .iter()
            .map(|m| data.points.get(m.index).map_or(&[][..], Vec::as_slice))
            .collect();
        let mut row = vec![None; markers.len()];
        let mut poses = Vec::with_capacity(n);
        for j in 0..n {
            for (r, t) in row.iter_mut().zip(&trajectories) {
                *r = t.get(j).copied().flatten();
            }
            poses.push(fit_rigid(&template, &row));
        }
        let undefined = poses.iter().filter(|p| p.is_none()).count();
        if undefined > 0 {
            let labels: Vec<&str> = markers.iter().map(|m| m.label.as_str()).collect();
            warnings.push(format!(
                "segment {seg}: undefined in {undefined} of {n} frames (fewer than three of {} present, \
                 or collinear); the angles of its joints are empty there",
                labels.join(",")
            ));
        }
        lab_from_segment.insert(*seg, poses);
    }
    SegmentPoses {
        n_frames: n,
        lab_from_segment,
        warnings,
    }
}
