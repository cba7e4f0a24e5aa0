//! The range-of-motion gate: for each joint, the error to expect from the
//! range of motion its fit saw and the noise its residuals show, and how
//! much more motion would bring it under a target.
//!
//! # The prediction
//! The paper's Fig. 7 and Table 1 show how a centre's and an axis's error
//! fall with the range of motion and rise with the noise. Here the same
//! machinery is run for the joint at hand: its own markers, placed where the
//! calibration found them relative to the joint, are moved through the
//! simulator's motion ([`crate::sim`]: flexion from rest to the range and
//! back as a raised cosine; for a centre, with the abduction range the data
//! show as a sine), over as many frames as the fit used, and the error is the
//! first-order least-squares precision limit of that trial,
//! σ·sqrt(trace((JᵀJ)⁻¹)), of [`center_limit_mm`] and [`axis_limit_deg`] (the
//! functions [`crate::experiments::precision_limit`] uses). VALIDATION.md's
//! Fig. 7 and Table 1 sections show that ESM and the geometric fit reach this
//! limit on noise alone; CFS can be several times worse.
//!
//! # The noise
//! σ per coordinate, estimated from the fit's residuals: a centre's
//! residual (distance from the sphere) is one component of the noise, so
//! σ̂ = RMS residual; an axis's (distance from the marker's circle) is two,
//! so σ̂ = RMS / √2. Soft-tissue artefact in the residuals raises σ̂, which
//! errs on the side of caution.
//!
//! # The advice
//! When the expected error is above the target ([`Targets`]), the range is
//! raised in steps of [`ROM_STEP_DEG`] up to [`MAX_ROM_DEG`], and the first
//! range that meets the target is reported: "40 deg more flexion would
//! bring it under 1 deg". When none does, the advice is to reduce noise or
//! place the markers farther from the joint.

use nalgebra::{Matrix3, Matrix4, Point3, Rotation3, Vector3, Vector4};
use serde::{Deserialize, Serialize};

/// The largest range the gate's advice considers, degrees: about a finger
/// joint's full active flexion.
pub const MAX_ROM_DEG: f64 = 120.0;

/// The step of the gate's search for the range that meets a target, degrees.
pub const ROM_STEP_DEG: f64 = 5.0;

/// The errors below which a joint passes the gate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Targets {
    /// Centre, mm.
    pub center_mm: f64,
    /// Axis direction, degrees.
    pub axis_deg: f64,
}

impl Default for Targets {
    /// 1 mm and 1°: a little below the errors the paper's Table 2 reports
    /// for CFS, and what a user comparing joint angles between sessions needs.
    fn default() -> Self {
        Self {
            center_mm: 1.0,
            axis_deg: 1.0,
        }
    }
}

/// One check of the gate, as the model file carries it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RomCheck {
    /// What is estimated: `center` or `flexion axis`.
    pub quantity: String,
    /// The flexion range the fit saw, degrees.
    pub rom_deg: f64,
    /// The abduction range the data show (centres of 2-DoF joints), degrees.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub abduction_rom_deg: Option<f64>,
    /// σ per coordinate estimated from the residuals, mm.
    pub noise_sd_mm: f64,
    /// Frames the fit used.
    pub frames: usize,
    /// The expected error: mm for a centre, degrees for an axis.
    pub expected_error: f64,
    /// `mm` or `deg`.
    pub unit: String,
    /// The target the expected error is compared with, in `unit`.
    pub target: f64,
    /// The flexion range that would bring the expected error under the
    /// target, degrees, when the target is missed and a range up to
    /// [`MAX_ROM_DEG`] would meet it.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub rom_needed_deg: Option<f64>,
    /// The advice, when the target is missed.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub warning: Option<String>,
}

/// A centre fit's geometry, for the gate: the markers relative to the
/// centre in a frame whose z is the flexion (largest) rotation direction
/// and whose y is the abduction (second) one.
#[derive(Debug, Clone, PartialEq)]
pub struct CenterLayout {
    /// Markers at the reference pose, relative to the centre, mm.
    pub markers: Vec<Vector3<f64>>,
    /// The abduction range the data show, degrees.
    pub abduction_rom_deg: f64,
    /// Frames the fit used.
    pub frames: usize,
    /// σ per coordinate, mm.
    pub noise_sd_mm: f64,
}

/// An axis fit's geometry, for the gate: the markers at the reference pose
/// in a frame whose z is the axis and whose origin lies on it.
#[derive(Debug, Clone, PartialEq)]
pub struct AxisLayout {
    /// Markers, mm: their distance from z and their angles about it both matter.
    pub markers: Vec<Vector3<f64>>,
    /// Frames the fit used.
    pub frames: usize,
    /// σ per coordinate, mm.
    pub noise_sd_mm: f64,
}

/// The raised-cosine share of the range at frame `j` of `n` (one cycle).
fn phase(j: usize, n: usize) -> (f64, f64) {
    let p = std::f64::consts::TAU * j as f64 / n.max(1) as f64;
    (0.5 * (1.0 - p.cos()), p.sin())
}

impl CenterLayout {
    /// The noise-free trajectories of the simulated trial with flexion range `rom_deg`.
    pub fn clean(&self, rom_deg: f64) -> Vec<Vec<Point3<f64>>> {
        let n = self.frames.max(2);
        self.markers
            .iter()
            .map(|m| {
                (0..n)
                    .map(|j| {
                        let (share, s) = phase(j, n);
                        let r = Rotation3::from_axis_angle(
                            &Vector3::z_axis(),
                            rom_deg.to_radians() * share,
                        ) * Rotation3::from_axis_angle(
                            &Vector3::y_axis(),
                            0.5 * self.abduction_rom_deg.to_radians() * s,
                        );
                        Point3::from(r * m)
                    })
                    .collect()
            })
            .collect()
    }

    /// The expected centre error at flexion range `rom_deg`, mm.
    pub fn expected_mm(&self, rom_deg: f64) -> f64 {
        center_limit_mm(&self.clean(rom_deg), &Point3::origin(), self.noise_sd_mm)
    }
}

impl AxisLayout {
    /// The noise-free trajectories of the simulated trial with range `rom_deg` about z.
    pub fn clean(&self, rom_deg: f64) -> Vec<Vec<Point3<f64>>> {
        let n = self.frames.max(2);
        self.markers
            .iter()
            .map(|m| {
                (0..n)
                    .map(|j| {
                        let a = rom_deg.to_radians() * phase(j, n).0;
                        Point3::from(Rotation3::from_axis_angle(&Vector3::z_axis(), a) * m)
                    })
                    .collect()
            })
            .collect()
    }

    /// The expected axis error at range `rom_deg`, degrees.
    pub fn expected_deg(&self, rom_deg: f64) -> f64 {
        axis_limit_deg(&self.clean(rom_deg), self.noise_sd_mm)
    }

    /// The expected error of the axis's place (its point across the axis,
    /// where a hinge's centre lies) at range `rom_deg`, mm.
    pub fn expected_point_mm(&self, rom_deg: f64) -> f64 {
        axis_point_limit_mm(&self.clean(rom_deg), self.noise_sd_mm)
    }
}

/// The first-order precision limit of a centre, mm: σ·sqrt(trace((JᵀJ)⁻¹))
/// of the residuals ‖p_ij − c‖ − R̄_i(c) at `center` on noise-free
/// trajectories, with J = −(u_ij − ū_i)ᵀ (u the unit vector from c to p).
/// Infinite when the motion does not determine the centre.
pub fn center_limit_mm(clean: &[Vec<Point3<f64>>], center: &Point3<f64>, sigma: f64) -> f64 {
    let c = center.coords;
    let mut jtj = Matrix3::zeros();
    for m in clean {
        let us: Vec<Vector3<f64>> = m.iter().map(|p| (p.coords - c).normalize()).collect();
        let mean = us.iter().sum::<Vector3<f64>>() / us.len().max(1) as f64;
        for u in &us {
            let d = u - mean;
            jtj += d * d.transpose();
        }
    }
    match jtj.try_inverse() {
        Some(inv) if inv.trace() >= 0.0 => sigma * inv.trace().sqrt(),
        _ => f64::INFINITY,
    }
}

/// The first-order precision limit of an axis direction, degrees, for
/// noise-free trajectories rotating about z through the origin: the circle
/// fit's residuals (h − h̄ and ρ − ρ̄ per marker) in four parameters (two
/// tilts of the direction, two offsets of the point), J by central
/// differences, σ·sqrt of the trace of the direction block of (JᵀJ)⁻¹.
pub fn axis_limit_deg(clean: &[Vec<Point3<f64>>], sigma: f64) -> f64 {
    let jtj = circle_normal_matrix(clean);
    match jtj.try_inverse() {
        Some(inv) if inv[(0, 0)] + inv[(1, 1)] >= 0.0 => {
            (sigma * (inv[(0, 0)] + inv[(1, 1)]).sqrt()).to_degrees()
        }
        _ => f64::INFINITY,
    }
}

/// The first-order precision limit of an axis's place across it, mm: the
/// offset block of the same normal matrix as [`axis_limit_deg`].
pub fn axis_point_limit_mm(clean: &[Vec<Point3<f64>>], sigma: f64) -> f64 {
    let jtj = circle_normal_matrix(clean);
    match jtj.try_inverse() {
        Some(inv) if inv[(2, 2)] + inv[(3, 3)] >= 0.0 => sigma * (inv[(2, 2)] + inv[(3, 3)]).sqrt(),
        _ => f64::INFINITY,
    }
}

/// The circle-fit residuals of `markers` about the axis tilted by (θ₁, θ₂)
/// from z and shifted by (φ₁, φ₂) in x and y: per marker, h − h̄ and ρ − ρ̄.
fn circle_residuals(markers: &[Vec<Point3<f64>>], q: &Vector4<f64>) -> Vec<f64> {
    let a = Vector3::new(q[0], q[1], 1.0).normalize();
    let x0 = Vector3::new(q[2], q[3], 0.0);
    let mut out = Vec::new();
    for m in markers {
        let hs: Vec<f64> = m.iter().map(|p| a.dot(&(p.coords - x0))).collect();
        let rs: Vec<f64> = m
            .iter()
            .zip(&hs)
            .map(|(p, h)| ((p.coords - x0) - a * *h).norm())
            .collect();
        let n = m.len().max(1) as f64;
        let hbar = hs.iter().sum::<f64>() / n;
        let rbar = rs.iter().sum::<f64>() / n;
        out.extend(hs.iter().map(|h| h - hbar));
        out.extend(rs.iter().map(|r| r - rbar));
    }
    out
}

/// JᵀJ of [`circle_residuals`] at the true axis, J by central differences.
fn circle_normal_matrix(markers: &[Vec<Point3<f64>>]) -> Matrix4<f64> {
    const STEP: f64 = 1e-6;
    let cols: Vec<Vec<f64>> = (0..4)
        .map(|k| {
            let mut up = Vector4::zeros();
            up[k] = STEP;
            let plus = circle_residuals(markers, &up);
            let minus = circle_residuals(markers, &(-up));
            plus.iter()
                .zip(&minus)
                .map(|(p, m)| (p - m) / (2.0 * STEP))
                .collect()
        })
        .collect();
    Matrix4::from_fn(|r, c| cols[r].iter().zip(&cols[c]).map(|(a, b)| a * b).sum())
}

/// The smallest range from `rom_deg` up, in steps of [`ROM_STEP_DEG`] to
/// [`MAX_ROM_DEG`], at which `expected` is at or under `target`.
pub(crate) fn range_needed(
    expected: impl Fn(f64) -> f64,
    rom_deg: f64,
    target: f64,
) -> Option<f64> {
    let mut r = (rom_deg / ROM_STEP_DEG).floor() * ROM_STEP_DEG + ROM_STEP_DEG;
    while r <= MAX_ROM_DEG + 1e-9 {
        if expected(r) <= target {
            return Some(r);
        }
        r += ROM_STEP_DEG;
    }
    None
}

fn advice(
    joint: &str,
    quantity: &str,
    rom_deg: f64,
    expected: f64,
    unit: &str,
    target: f64,
    needed: Option<f64>,
) -> String {
    let head = format!(
        "{joint}: flexion range {rom_deg:.0} deg, expected {quantity} error {expected:.2} {unit} (target {target} {unit})"
    );
    match needed {
        Some(r) => format!(
            "{head}; {:.0} deg more flexion would bring it under {target} {unit}",
            r - rom_deg
        ),
        None => format!(
            "{head}; no flexion range up to {MAX_ROM_DEG:.0} deg would: reduce the noise, or place the markers \
             farther from the joint"
        ),
    }
}

/// The gate's check of a centre (see the module docs). `joint` names the
/// joint in the advice ("index MCP").
pub fn check_center(joint: &str, layout: &CenterLayout, rom_deg: f64, target_mm: f64) -> RomCheck {
    RomCheck {
        abduction_rom_deg: Some(layout.abduction_rom_deg),
        ..check(
            joint,
            "center",
            |r| layout.expected_mm(r),
            rom_deg,
            (target_mm, "mm"),
            (layout.noise_sd_mm, layout.frames),
        )
    }
}

/// The gate's check of an axis direction (see the module docs).
pub fn check_axis(joint: &str, layout: &AxisLayout, rom_deg: f64, target_deg: f64) -> RomCheck {
    check(
        joint,
        "flexion axis",
        |r| layout.expected_deg(r),
        rom_deg,
        (target_deg, "deg"),
        (layout.noise_sd_mm, layout.frames),
    )
}

/// The check of one quantity whose expected error at range r is `expected(r)`.
fn check(
    joint: &str,
    quantity: &str,
    expected: impl Fn(f64) -> f64,
    rom_deg: f64,
    (target, unit): (f64, &str),
    (noise_sd_mm, frames): (f64, usize),
) -> RomCheck {
    let now = expected(rom_deg);
    let (needed, warning) = if now > target {
        let needed = range_needed(&expected, rom_deg, target);
        let word = if quantity == "center" {
            "centre"
        } else {
            "axis"
        };
        let w = advice(joint, word, rom_deg, now, unit, target, needed);
        (needed, Some(w))
    } else {
        (None, None)
    };
    RomCheck {
        quantity: quantity.into(),
        rom_deg,
        abduction_rom_deg: None,
        noise_sd_mm,
        frames,
        expected_error: now,
        unit: unit.into(),
        target,
        rom_needed_deg: needed,
        warning,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiments::{Condition, Experiment, Settings, precision_limit};
    use crate::sim::PHALANX_MARKERS;

    fn sim_axis_layout() -> AxisLayout {
        // The simulator's phalanx markers about the z axis.
        AxisLayout {
            markers: PHALANX_MARKERS.iter().map(|m| Vector3::from(*m)).collect(),
            frames: 250,
            noise_sd_mm: crate::sim::NoiseModel::Half.sd(1.0),
        }
    }

    #[test]
    fn the_axis_prediction_is_the_table1_limit_for_the_simulator_layout() {
        let layout = sim_axis_layout();
        let settings = Settings::default();
        for rom in [10.0, 40.0, 90.0] {
            let want = precision_limit(
                Experiment::Table1,
                &Condition::new(rom, 1.0, 0.0),
                &settings,
            );
            let got = layout.expected_deg(rom);
            // Same markers, motion and frames: equal to round-off of the
            // finite differences.
            assert!((got - want).abs() < 1e-3 * want, "{rom}: {got} vs {want}");
        }
    }

    #[test]
    fn the_centre_prediction_is_the_fig7_limit_for_the_simulator_layout() {
        let layout = CenterLayout {
            markers: PHALANX_MARKERS.iter().map(|m| Vector3::from(*m)).collect(),
            abduction_rom_deg: 20.0,
            frames: 250,
            noise_sd_mm: crate::sim::NoiseModel::Half.sd(1.0),
        };
        let settings = Settings::default();
        for rom in [10.0, 40.0, 90.0] {
            let want = precision_limit(Experiment::Fig7, &Condition::new(rom, 1.0, 0.0), &settings);
            let got = layout.expected_mm(rom);
            assert!((got - want).abs() < 1e-6 * want, "{rom}: {got} vs {want}");
        }
    }

    #[test]
    fn a_short_range_is_warned_with_the_range_that_would_do() {
        let layout = sim_axis_layout();
        let check = check_axis("index PIP", &layout, 20.0, 1.0);
        assert!(check.expected_error > 1.0, "{check:?}");
        let needed = check
            .rom_needed_deg
            .expect("a range up to 120 deg meets 1 deg");
        assert!(needed > 20.0 && needed <= MAX_ROM_DEG);
        assert!(layout.expected_deg(needed) <= 1.0);
        assert!(layout.expected_deg(needed - ROM_STEP_DEG) > 1.0);
        let w = check.warning.unwrap();
        assert!(
            w.starts_with("index PIP: flexion range 20 deg, expected axis error"),
            "{w}"
        );
        assert!(
            w.contains("deg more flexion would bring it under 1 deg"),
            "{w}"
        );
        // A wide range passes and says nothing.
        let ok = check_axis("index PIP", &layout, 90.0, 2.0);
        assert!(
            ok.warning.is_none() && ok.rom_needed_deg.is_none(),
            "{ok:?}"
        );
    }

    #[test]
    fn a_hinge_place_is_known_from_a_wide_arc_and_not_from_a_still_one() {
        // One nail marker 15 mm from a DIP axis, 0.3 mm noise, 600 frames.
        let layout = AxisLayout {
            markers: vec![Vector3::new(15.0, 0.0, 2.0)],
            frames: 600,
            noise_sd_mm: 0.3,
        };
        let wide = layout.expected_point_mm(60.0);
        let narrow = layout.expected_point_mm(3.0);
        // A 60-degree arc places the axis to a few tenths of a millimetre; a
        // 3-degree arc, hardly at all (the error grows about as 1/range²).
        assert!(wide < 0.5, "{wide}");
        assert!(narrow > 20.0 * wide, "{narrow} vs {wide}");
        assert!(narrow > 2.0, "{narrow}");
    }

    #[test]
    fn an_unreachable_target_says_what_else_to_do() {
        let layout = AxisLayout {
            noise_sd_mm: 5.0,
            ..sim_axis_layout()
        };
        let check = check_axis("index DIP", &layout, 30.0, 0.1);
        assert!(check.rom_needed_deg.is_none());
        assert!(check.warning.unwrap().contains("farther from the joint"));
    }
}
