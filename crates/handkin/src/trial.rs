//! A trial's markers, picked by label, as the estimators' input.

use handkin_fit::Trajectories;
use handkin_io::MarkerData;

use crate::error::{Error, ErrorKind};

/// Reads any supported marker file.
///
/// # Errors
/// [`ErrorKind::Read`] with the reader's located message (file, line, marker).
pub fn read(path: &std::path::Path) -> Result<MarkerData, Error> {
    handkin_io::read_markers(path).map_err(Error::read)
}

/// The trajectories of the markers named `labels`, in that order.
///
/// Labels match exactly after trimming, or ignoring a subject prefix such as
/// `Subject:` (see [`MarkerData::marker_index`]).
///
/// # Errors
/// [`ErrorKind::UnknownMarker`] listing every label not found, each with the
/// closest labels the file has; [`ErrorKind::Request`] when a label is named
/// twice or none is named.
pub fn select(data: &MarkerData, labels: &[String]) -> Result<Trajectories, Error> {
    if labels.is_empty() {
        return Err(Error::new(
            ErrorKind::Request,
            format!("{}: no markers named", data.source),
        ));
    }
    let mut idx = Vec::with_capacity(labels.len());
    let mut missing = Vec::new();
    for l in labels {
        match data.marker_index(l) {
            Some(i) => {
                if idx.contains(&i) {
                    return Err(Error::new(
                        ErrorKind::Request,
                        format!("{}: marker {l:?} is named twice", data.source),
                    ));
                }
                idx.push(i);
            }
            None => missing.push(format!(
                "{l:?} (closest: {})",
                closest(l, &data.labels).join(", ")
            )),
        }
    }
    if !missing.is_empty() {
        return Err(Error::new(
            ErrorKind::UnknownMarker,
            format!(
                "{}: no marker {} among its {} labels",
                data.source,
                missing.join("; "),
                data.labels.len()
            ),
        ));
    }
    let samples = idx.iter().map(|&i| data.trajectory(i).to_vec()).collect();
    let names = idx.iter().map(|&i| data.labels[i].clone()).collect();
    Trajectories::new(names, samples).map_err(|e| Error::fit(&data.source, e))
}

/// An [`ErrorKind::UnknownMarker`] error listing every label of `missing`, each
/// with the closest labels of the file: "`file`: 2 of the `whose` 42 markers are not in the file: …".
pub fn missing_labels(data: &MarkerData, missing: &[String], total: usize, whose: &str) -> Error {
    let detail: Vec<String> = missing
        .iter()
        .map(|l| format!("{l:?} (closest: {})", closest(l, &data.labels).join(", ")))
        .collect();
    Error::new(
        ErrorKind::UnknownMarker,
        format!(
            "{}: {} of {whose} {total} markers are not in the file: {}",
            data.source,
            missing.len(),
            detail.join("; ")
        ),
    )
}

/// Up to three labels nearest to `want`, ignoring case: first those that
/// contain it or that it contains (prefixed or suffixed names), then by edit distance.
pub fn closest(want: &str, labels: &[String]) -> Vec<String> {
    let w = want.to_lowercase();
    let score = |l: &str| {
        let l = l.to_lowercase();
        let nested = !l.is_empty() && (l.contains(&w) || w.contains(&l));
        (usize::from(!nested), edit_distance(&w, &l))
    };
    let mut scored: Vec<((usize, usize), &String)> = labels.iter().map(|l| (score(l), l)).collect();
    scored.sort_by_key(|s| s.0);
    scored
        .into_iter()
        .take(3)
        .map(|s| format!("{:?}", s.1))
        .collect()
}

fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut cur = vec![i + 1; b.len() + 1];
        for (j, cb) in b.iter().enumerate() {
            let sub = prev[j] + usize::from(ca != *cb);
            cur[j + 1] = sub.min(prev[j + 1] + 1).min(cur[j] + 1);
        }
        prev = cur;
    }
    prev[b.len()]
}

/// Finds a model's marker in a trial that may carry another subject prefix:
/// the label as the model has it ([`MarkerData::marker_index`]), else its
/// name without the model's prefix (`Subject1:RSP` finds `Subject2:RSP`
/// when exactly one label of the trial has that name). A model is a
/// subject's, and each trial's prefix is matched afresh.
pub fn model_marker_index(data: &MarkerData, label: &str) -> Option<usize> {
    data.marker_index(label).or_else(|| {
        let (_, name) = label.trim().rsplit_once(':')?;
        data.marker_index(name)
    })
}

/// Below this median distance (mm) between the markers of one segment, the
/// coordinates are too small for a hand: a hand's markers sit 5–150 mm
/// apart, so this is 5 times below the closest and 1000 times below a
/// typical spacing.
pub const HAND_SCALE_MIN_MM: f64 = 1.0;

/// Above this median distance (mm) between the markers of one segment, the
/// coordinates are too large for a hand (7 times beyond the widest spacing).
pub const HAND_SCALE_MAX_MM: f64 = 1000.0;

/// Refuses a trial whose markers are about 1000 times too close or too far
/// apart for a hand: the file's units are not what it declares. `segments`
/// lists each segment's labels; the median over every pair of markers on a
/// segment, each at the first frame where both are present, is compared
/// with [`HAND_SCALE_MIN_MM`] and [`HAND_SCALE_MAX_MM`].
///
/// # Errors
/// [`ErrorKind::Request`] naming the file, the median distance, the declared
/// units and the likely ones.
pub fn check_hand_scale(data: &MarkerData, segments: &[Vec<String>]) -> Result<(), Error> {
    let mut distances = Vec::new();
    for labels in segments {
        let idx: Vec<usize> = labels.iter().filter_map(|l| data.marker_index(l)).collect();
        for (k, &a) in idx.iter().enumerate() {
            for &b in &idx[k + 1..] {
                let (ta, tb) = (data.trajectory(a), data.trajectory(b));
                if let Some(d) = ta
                    .iter()
                    .zip(tb)
                    .find_map(|(p, q)| p.zip(*q).map(|(p, q)| (p - q).norm()))
                    .filter(|d| d.is_finite())
                {
                    distances.push(d);
                }
            }
        }
    }
    if distances.is_empty() {
        return Ok(());
    }
    distances.sort_by(f64::total_cmp);
    let median = distances[distances.len() / 2];
    let declared = data.declared_units.symbol();
    let (likely, ratio) = if median < HAND_SCALE_MIN_MM {
        (
            "metres (the values are about 1000 times too small for millimetres)",
            "close",
        )
    } else if median > HAND_SCALE_MAX_MM {
        (
            "millimetres declared as metres (about 1000 times too large)",
            "far",
        )
    } else {
        return Ok(());
    };
    Err(Error::new(
        ErrorKind::Request,
        format!(
            "{}: the markers of one segment are a median {median:.4} mm apart ({} pairs), too {ratio} for a \
             hand ({HAND_SCALE_MIN_MM}–{HAND_SCALE_MAX_MM} mm); the file declares {declared}, and is likely in \
             {likely}. Nothing was fitted",
            data.source,
            distances.len()
        ),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn edit_distance_counts_edits() {
        assert_eq!(edit_distance("kitten", "sitting"), 3);
        assert_eq!(edit_distance("", "abc"), 3);
        assert_eq!(edit_distance("rsp", "rsp"), 0);
    }

    #[test]
    fn closest_labels_come_first() {
        let labels: Vec<String> = ["RASIS", "LASIS", "RTHI1", "RTHI2"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        assert_eq!(closest("RTHI3", &labels)[0], "\"RTHI1\"");
    }
}
