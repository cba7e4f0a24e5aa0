//! Simulated single joints with known truth: the paper's "Rotation Center" and
//! "Rotation Axis" experiments (Cerveri et al. 2005, Experimental Validation).
//!
//! This module never calls the calibration code; it only makes markers from a
//! known joint, so that a bug in one cannot hide in the other.
//!
//! # Layout (our choice; the paper gives none)
//! Three markers on the phalanx, not collinear, 16–25 mm from the joint
//! centre, given in the phalanx frame (x along the bone, distal; y dorsal;
//! z the flexion axis at rest):
//! - `P1` at (18, 8, 3) mm, `P2` at (24, 6, −3) mm, `P3` at (13, 9, −2) mm.
//!   Their distances from the centre are 19.9, 24.9 and 15.9 mm; their
//!   distances from the flexion axis (z) 19.7, 24.7 and 15.8 mm; they spread
//!   over 7 mm along it. The same three markers serve the centre experiment
//!   (index proximal phalanx, centre = MCP) and the axis experiment (middle
//!   phalanx, axis = PIP flexion axis).
//! - [`JointTrial::marker_scale`] multiplies every coordinate of the layout
//!   (default 1), to show how much a result depends on the markers' distance
//!   from the joint.
//!
//! # Motion
//! 50 Hz for 5 s (250 frames). Flexion goes from rest to `rom_deg` and back
//! as a raised cosine, `θ(t) = rom/2 · (1 − cos 2πt/T)`, so that the range
//! swept is exactly `rom_deg`. For the centre experiment, abduction/adduction
//! of ±`abd_deg` (paper: ±10°) follows `φ(t) = abd · sin 2πt/T`. The joint
//! rotation is flexion about z after abduction about y (R = R_z(θ) R_y(φ)).
//!
//! # Noise ([`NoiseModel`])
//! Per coordinate, independent per sample, of amplitude `a`:
//! - [`NoiseModel::Half`] (default, as the issue specifies): uniform in
//!   [−a/2, a/2] (sd a/√12). It is also the reading under which our ESM error at
//!   RoM 90°, 1 mm matches the paper's 0.11 mm, so it is not independent of the
//!   paper; VALIDATION.md shows the results under the other two.
//! - [`NoiseModel::Full`]: uniform in [−a, a] (sd a/√3).
//! - [`NoiseModel::Gauss`]: normal with sd `a`.
//!
//! # Soft-tissue artefact
//! A displacement in phase with flexion, of amplitude `s` mm, whose time
//! course is [`JointTrial::artifact_shape`] ([`ArtifactShape`]):
//! [`ArtifactShape::Ramp`] (the default) `s · θ(t)/rom`, 0 at rest and `s` at
//! full flexion; [`ArtifactShape::Sinusoid`] `s · (2θ(t)/rom − 1)`, the
//! paper's ±s, from −`s` at rest to +`s` at full flexion. Its direction:
//! - [`ArtifactDirection::Radial`]: along centre → marker (the CoR experiment;
//!   for the axis experiment, along the perpendicular from the axis to the marker);
//! - [`ArtifactDirection::Tangential`]: perpendicular to the axis and to the
//!   radial direction, i.e. along the marker's path. This is our reading of
//!   the "perpendicular to the axis" for the axis experiment (radial is
//!   perpendicular to the axis too, and is offered separately), and the axis
//!   experiment's default;
//! - [`ArtifactDirection::Axial`]: along the flexion axis, out of the plane of
//!   rotation: the one direction that tilts the markers' planes, offered to
//!   show how much the axis results depend on the choice.

use std::fmt;
use std::str::FromStr;

use handkin_fit::{FitError, Trajectories};
use nalgebra::{Point3, Rotation3, Unit, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub use crate::virtual_hand::ArtifactShape;

/// How random measurement noise of amplitude `a` is drawn, per coordinate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum NoiseModel {
    /// Uniform in [−a/2, a/2].
    #[default]
    Half,
    /// Uniform in [−a, a].
    Full,
    /// Normal with standard deviation a.
    Gauss,
}

impl NoiseModel {
    /// The name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Half => "half",
            Self::Full => "full",
            Self::Gauss => "gauss",
        }
    }

    /// The standard deviation per coordinate for amplitude `a`.
    pub fn sd(self, a: f64) -> f64 {
        match self {
            Self::Half => a / 12f64.sqrt(),
            Self::Full => a / 3f64.sqrt(),
            Self::Gauss => a,
        }
    }
}

impl fmt::Display for NoiseModel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for NoiseModel {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        [Self::Half, Self::Full, Self::Gauss]
            .into_iter()
            .find(|m| m.name().eq_ignore_ascii_case(s))
            .ok_or_else(|| format!("unknown noise model {s:?} (expected half, full or gauss)"))
    }
}

/// The direction of the simulated soft-tissue artefact.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ArtifactDirection {
    /// Away from the centre (or axis), along the marker's radius.
    Radial,
    /// Along the marker's path: perpendicular to the axis and to the radius.
    Tangential,
    /// Along the flexion axis, out of the plane of rotation.
    Axial,
}

impl ArtifactDirection {
    /// The name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Radial => "radial",
            Self::Tangential => "tangential",
            Self::Axial => "axial",
        }
    }
}

impl fmt::Display for ArtifactDirection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for ArtifactDirection {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        [Self::Radial, Self::Tangential, Self::Axial]
            .into_iter()
            .find(|m| m.name().eq_ignore_ascii_case(s))
            .ok_or_else(|| {
                format!("unknown artefact direction {s:?} (expected radial, tangential or axial)")
            })
    }
}

/// The three phalanx markers of the single-joint experiments, mm, in the phalanx frame.
pub const PHALANX_MARKERS: [[f64; 3]; 3] = [[18.0, 8.0, 3.0], [24.0, 6.0, -3.0], [13.0, 9.0, -2.0]];

/// Labels of [`PHALANX_MARKERS`].
pub const PHALANX_LABELS: [&str; 3] = ["P1", "P2", "P3"];

/// One simulated single-joint trial.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointTrial {
    /// Flexion range, degrees (0 to peak).
    pub rom_deg: f64,
    /// Abduction amplitude, degrees (±); 0 for a hinge.
    pub abd_deg: f64,
    /// Random noise amplitude, mm.
    pub noise_mm: f64,
    /// How the noise is drawn.
    pub noise_model: NoiseModel,
    /// Soft-tissue artefact amplitude, mm.
    pub artifact_mm: f64,
    /// Its direction.
    pub artifact: ArtifactDirection,
    /// Its time course (default [`ArtifactShape::Ramp`]).
    pub artifact_shape: ArtifactShape,
    /// Sampling rate, Hz.
    pub rate_hz: f64,
    /// Duration, s.
    pub duration_s: f64,
    /// Seed of the noise.
    pub seed: u64,
    /// Factor applied to the marker layout [`PHALANX_MARKERS`] (1 = as listed).
    pub marker_scale: f64,
}

impl JointTrial {
    /// The paper's centre experiment: ±10° abduction, radial artefact, 50 Hz for 5 s.
    pub fn center(rom_deg: f64, noise_mm: f64, artifact_mm: f64, seed: u64) -> Self {
        Self {
            rom_deg,
            abd_deg: 10.0,
            noise_mm,
            noise_model: NoiseModel::Half,
            artifact_mm,
            artifact: ArtifactDirection::Radial,
            artifact_shape: ArtifactShape::Ramp,
            rate_hz: 50.0,
            duration_s: 5.0,
            seed,
            marker_scale: 1.0,
        }
    }

    /// The paper's axis experiment: pure flexion, tangential artefact, 50 Hz for 5 s.
    pub fn axis(rom_deg: f64, noise_mm: f64, artifact_mm: f64, seed: u64) -> Self {
        Self {
            abd_deg: 0.0,
            artifact: ArtifactDirection::Tangential,
            ..Self::center(rom_deg, noise_mm, artifact_mm, seed)
        }
    }

    /// The true centre: the origin of the proximal frame.
    pub fn true_center(&self) -> Point3<f64> {
        Point3::origin()
    }

    /// The true flexion axis direction (z).
    pub fn true_axis(&self) -> Unit<Vector3<f64>> {
        Vector3::z_axis()
    }

    /// Number of frames.
    pub fn n_frames(&self) -> usize {
        (self.rate_hz * self.duration_s).round().max(0.0) as usize
    }

    /// The noise-free marker positions, `[marker][frame]`, in the proximal frame.
    pub fn clean(&self) -> Vec<Vec<Point3<f64>>> {
        let n = self.n_frames();
        let period = self.duration_s;
        let mut out: Vec<Vec<Point3<f64>>> = (0..PHALANX_MARKERS.len())
            .map(|_| Vec::with_capacity(n))
            .collect();
        for j in 0..n {
            let t = j as f64 / self.rate_hz;
            let phase = std::f64::consts::TAU * t / period;
            let share = 0.5 * (1.0 - phase.cos());
            let flex = self.rom_deg.to_radians() * share;
            let abd = self.abd_deg.to_radians() * phase.sin();
            let r = Rotation3::from_axis_angle(&Vector3::z_axis(), flex)
                * Rotation3::from_axis_angle(&Vector3::y_axis(), abd);
            for (o, l) in out.iter_mut().zip(PHALANX_MARKERS) {
                let p = r * (Vector3::from(l) * self.marker_scale);
                let radial = match self.artifact {
                    ArtifactDirection::Radial if self.abd_deg != 0.0 => p.normalize(),
                    _ => Vector3::new(p.x, p.y, 0.0).normalize(),
                };
                let dir = match self.artifact {
                    ArtifactDirection::Radial => radial,
                    ArtifactDirection::Tangential => Vector3::z().cross(&radial),
                    ArtifactDirection::Axial => Vector3::z(),
                };
                let shift = self.artifact_mm * self.artifact_shape.factor(share);
                o.push(Point3::from(p + dir * shift));
            }
        }
        out
    }

    /// The trial with noise, ready to fit.
    ///
    /// # Errors
    /// Only if the settings give non-finite coordinates (for example a NaN amplitude).
    pub fn markers(&self) -> Result<Trajectories, FitError> {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let mut normal_spare: Option<f64> = None;
        let mut draw = |rng: &mut ChaCha8Rng| -> f64 {
            match self.noise_model {
                NoiseModel::Half => self.noise_mm * (rng.random::<f64>() - 0.5),
                NoiseModel::Full => self.noise_mm * (2.0 * rng.random::<f64>() - 1.0),
                NoiseModel::Gauss => {
                    if let Some(s) = normal_spare.take() {
                        return self.noise_mm * s;
                    }
                    let u1: f64 = 1.0 - rng.random::<f64>();
                    let u2: f64 = rng.random::<f64>();
                    let r = (-2.0 * u1.ln()).sqrt();
                    let a = std::f64::consts::TAU * u2;
                    normal_spare = Some(r * a.sin());
                    self.noise_mm * r * a.cos()
                }
            }
        };
        let samples = self
            .clean()
            .into_iter()
            .map(|m| {
                m.into_iter()
                    .map(|p| {
                        let dx = draw(&mut rng);
                        let dy = draw(&mut rng);
                        let dz = draw(&mut rng);
                        Some(Point3::new(p.x + dx, p.y + dy, p.z + dz))
                    })
                    .collect()
            })
            .collect();
        Trajectories::new(
            PHALANX_LABELS.iter().map(|s| s.to_string()).collect(),
            samples,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clean_markers_keep_their_distance_from_the_centre() {
        let t = JointTrial::center(90.0, 0.0, 0.0, 1);
        for (m, l) in t.clean().iter().zip(PHALANX_MARKERS) {
            let r = Vector3::from(l).norm();
            assert!(m.iter().all(|p| (p.coords.norm() - r).abs() < 1e-12));
        }
        assert_eq!(t.n_frames(), 250);
    }

    #[test]
    fn hinge_markers_stay_in_their_planes_and_artefact_is_in_phase() {
        let t = JointTrial::axis(40.0, 0.0, 2.0, 1);
        let clean = t.clean();
        for (m, l) in clean.iter().zip(PHALANX_MARKERS) {
            assert!(m.iter().all(|p| (p.z - l[2]).abs() < 1e-12));
        }
        // At rest (frame 0) no artefact; at full flexion (mid-trial) the full amplitude.
        let rest = Vector3::from(PHALANX_MARKERS[0]);
        assert!((clean[0][0].coords - rest).norm() < 1e-12);
        let peak = Rotation3::from_axis_angle(&Vector3::z_axis(), 40f64.to_radians()) * rest;
        assert!(((clean[0][125].coords - peak).norm() - 2.0).abs() < 1e-9);
    }

    #[test]
    fn sinusoid_artefact_runs_from_minus_s_to_plus_s_and_ramp_is_unchanged() {
        let ramp = JointTrial::axis(40.0, 0.0, 2.0, 1);
        assert_eq!(ramp.artifact_shape, ArtifactShape::Ramp);
        let sine = JointTrial {
            artifact_shape: ArtifactShape::Sinusoid,
            ..ramp
        };
        let (rc, sc) = (ramp.clean(), sine.clean());
        for (m, l) in PHALANX_MARKERS.iter().enumerate() {
            let rest = Vector3::from(*l);
            let peak = Rotation3::from_axis_angle(&Vector3::z_axis(), 40f64.to_radians()) * rest;
            // The tangential direction at rest and at full flexion.
            let t_rest = Vector3::z().cross(&Vector3::new(rest.x, rest.y, 0.0).normalize());
            let t_peak = Vector3::z().cross(&Vector3::new(peak.x, peak.y, 0.0).normalize());
            // Ramp: 0 at rest, +s at full flexion.
            assert!((rc[m][0].coords - rest).norm() < 1e-12);
            assert!((rc[m][125].coords - peak - 2.0 * t_peak).norm() < 1e-9);
            // Sinusoid: −s at rest, +s at full flexion.
            let d0 = (sc[m][0].coords - rest).dot(&t_rest);
            assert!(d0 < 0.0 && (d0 + 2.0).abs() < 1e-12, "{d0}");
            assert!((sc[m][0].coords - rest + 2.0 * t_rest).norm() < 1e-12);
            assert!((sc[m][125].coords - peak - 2.0 * t_peak).norm() < 1e-9);
        }
        // Ramp's displacement is exactly the one before the shape existed: s · θ/rom.
        let radial = JointTrial::center(30.0, 0.0, 1.5, 1);
        let flat = JointTrial {
            artifact_mm: 0.0,
            ..radial
        };
        for (a, b) in radial.clean().iter().zip(flat.clean()) {
            for (j, (p, q)) in a.iter().zip(b).enumerate() {
                let t = j as f64 / 50.0;
                let phase = std::f64::consts::TAU * t / 5.0;
                let share = 0.5 * (1.0 - phase.cos());
                assert_eq!(p.coords, q.coords + q.coords.normalize() * (1.5 * share));
            }
        }
    }

    #[test]
    fn marker_scale_scales_the_layout() {
        let t = JointTrial {
            marker_scale: 1.5,
            ..JointTrial::center(30.0, 0.0, 0.0, 1)
        };
        for (m, l) in t.clean().iter().zip(PHALANX_MARKERS) {
            let r = 1.5 * Vector3::from(l).norm();
            assert!(m.iter().all(|p| (p.coords.norm() - r).abs() < 1e-12));
        }
    }

    #[test]
    fn noise_models_have_their_spread() {
        for (model, sd) in [
            (NoiseModel::Half, 0.2887),
            (NoiseModel::Full, 0.5774),
            (NoiseModel::Gauss, 1.0),
        ] {
            let trial = JointTrial {
                noise_model: model,
                duration_s: 100.0,
                ..JointTrial::center(40.0, 1.0, 0.0, 3)
            };
            let clean = trial.clean();
            let noisy = trial.markers().unwrap();
            let d: Vec<f64> = (0..clean.len())
                .flat_map(|i| {
                    let n = noisy.marker(i);
                    clean[i]
                        .iter()
                        .zip(n)
                        .map(|(c, p)| p.unwrap().x - c.x)
                        .collect::<Vec<_>>()
                })
                .collect();
            let var = d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64;
            // 15000 samples: the sd is within 3% of its value.
            assert!(
                (var.sqrt() - sd).abs() < 0.03 * sd,
                "{model}: {}",
                var.sqrt()
            );
            assert!((model.sd(1.0) - sd).abs() < 1e-4);
        }
    }
}
