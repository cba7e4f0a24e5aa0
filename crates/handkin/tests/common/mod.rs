//! What the accuracy tests share: the issue-12 limits per joint class.

use handkin::experiments::chain_compare::Class;

/// Centre (mm) and axis (deg) limits per class: the figures a plain
/// least-squares calibration reaches on an independent virtual hand
/// (issue 12, item 5), not what our code happens to give.
pub fn plain_fit_limits(c: Class) -> (f64, f64) {
    match c {
        Class::Wrist => (1.0, 2.0),
        Class::ThumbTm => (1.5, 3.0),
        Class::ThumbMcp => (1.5, 1.5),
        Class::ThumbIp => (4.0, 5.0),
        Class::FingerMcp => (2.0, 3.0),
        Class::Pip => (2.5, 1.5),
        Class::Dip => (3.0, 4.5),
    }
}
