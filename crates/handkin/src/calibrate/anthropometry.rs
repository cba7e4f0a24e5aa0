//! A hand of standard proportions: what the whole-chain calibration starts
//! from where a joint's own motion cannot place it, what its priors hold a
//! still joint to, and what the plausibility checks measure a model against.
//!
//! # The proportions
//! Segment lengths (joint centre to joint centre; the distal phalanx to the
//! tip) as fractions of hand length (wrist crease to the tip of the middle
//! finger), as tabulated from Buchholz, Armstrong and Goldstein (1992),
//! "Anthropometric data for describing the kinematics of the human hand",
//! *Ergonomics* 35(3):261–273 (their Table 2, as secondary sources quote
//! it; we could not consult the original):
//!
//! | digit  | metacarpal | proximal | middle | distal |
//! |--------|-----------:|---------:|-------:|-------:|
//! | thumb  | 0.251 | 0.196 | —     | 0.158 |
//! | index  | 0.374 | 0.265 | 0.143 | 0.097 |
//! | middle | 0.373 | 0.277 | 0.170 | 0.108 |
//! | ring   | 0.336 | 0.259 | 0.165 | 0.107 |
//! | little | 0.295 | 0.206 | 0.117 | 0.093 |
//!
//! The virtual hand ([`crate::virtual_hand`]) takes its lengths from another
//! secondary source; the two tables differ by up to 0.021 of hand length
//! (8%) in the proximal phalanges. The priors' width, [`PRIOR_SD_FRACTION`]
//! of a segment's length, covers that and the spread between people.

use crate::model::{Finger, SegmentId};

/// An adult hand's length, mm (wrist crease to the tip of the middle
/// finger): between the usual adult female and male means.
pub const REFERENCE_HAND_LENGTH_MM: f64 = 185.0;

/// The hand lengths a plausible adult or child hand lies between, mm. A
/// hand outside them by a large factor is a units or scale problem.
pub const PLAUSIBLE_HAND_LENGTH_MM: (f64, f64) = (110.0, 240.0);

/// The prior's standard deviation on a segment's length, as a fraction of
/// the length: the spread of phalanx-to-hand ratios between adults (about
/// 5-8%) plus the error of the hand's size as the trial shows it.
pub const PRIOR_SD_FRACTION: f64 = 0.15;

/// The segment's length as a fraction of hand length, for the digits'
/// segments (`None` for the forearm and the dorsum; see [`metacarpal`]).
pub fn length_ratio(seg: SegmentId) -> Option<f64> {
    let finger = |f: Finger, k: usize| {
        let row = match f {
            Finger::Index => [0.374, 0.265, 0.143, 0.097],
            Finger::Middle => [0.373, 0.277, 0.170, 0.108],
            Finger::Ring => [0.336, 0.259, 0.165, 0.107],
            Finger::Little => [0.295, 0.206, 0.117, 0.093],
        };
        row[k]
    };
    Some(match seg {
        SegmentId::ThumbMc => 0.251,
        SegmentId::ThumbPp => 0.196,
        SegmentId::ThumbDp => 0.158,
        SegmentId::Pp(f) => finger(f, 1),
        SegmentId::Mp(f) => finger(f, 2),
        SegmentId::Dp(f) => finger(f, 3),
        SegmentId::Forearm | SegmentId::Dorsum => return None,
    })
}

/// A finger's metacarpal as a fraction of hand length.
pub fn metacarpal(f: Finger) -> f64 {
    match f {
        Finger::Index => 0.374,
        Finger::Middle => 0.373,
        Finger::Ring => 0.336,
        Finger::Little => 0.295,
    }
}

/// The expected length of a digit's segment for a hand of length `hand_mm`.
pub fn expected_length_mm(seg: SegmentId, hand_mm: f64) -> Option<f64> {
    length_ratio(seg).map(|r| r * hand_mm)
}

/// The hand length that measured segment lengths imply: the median of
/// each length over its ratio. `None` without any.
pub fn hand_length_from(lengths: &[(SegmentId, f64)]) -> Option<f64> {
    let mut implied: Vec<f64> = lengths
        .iter()
        .filter_map(|(s, l)| Some(l / length_ratio(*s)?))
        .filter(|h| h.is_finite() && *h > 0.0)
        .collect();
    if implied.is_empty() {
        return None;
    }
    implied.sort_by(f64::total_cmp);
    let n = implied.len();
    Some(if n % 2 == 1 {
        implied[n / 2]
    } else {
        0.5 * (implied[n / 2 - 1] + implied[n / 2])
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ratios_add_up_to_a_hand() {
        // The middle finger's metacarpal and phalanges are most of the hand's
        // length (the carpus makes up the rest, about a tenth).
        let f = Finger::Middle;
        let digit: f64 = metacarpal(f)
            + [SegmentId::Pp(f), SegmentId::Mp(f), SegmentId::Dp(f)]
                .iter()
                .map(|s| length_ratio(*s).unwrap())
                .sum::<f64>();
        assert!((0.85..0.97).contains(&digit), "{digit}");
        assert!(length_ratio(SegmentId::Dorsum).is_none());
    }

    #[test]
    fn hand_length_is_the_median_of_what_each_segment_implies() {
        let h = 180.0;
        let mut lengths: Vec<(SegmentId, f64)> = Finger::ALL
            .iter()
            .map(|f| {
                (
                    SegmentId::Mp(*f),
                    expected_length_mm(SegmentId::Mp(*f), h).unwrap(),
                )
            })
            .collect();
        // One length ten times too long does not move the median.
        lengths.push((SegmentId::ThumbPp, 10.0 * 0.196 * h));
        let got = hand_length_from(&lengths).unwrap();
        assert!((got - h).abs() < 1e-9, "{got}");
        assert!(hand_length_from(&[(SegmentId::Dorsum, 50.0)]).is_none());
    }
}
