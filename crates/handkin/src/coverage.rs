//! Are the confidence regions honest? The coverage of the bootstrap's 95%
//! regions ([`crate::uncertainty`]) over simulated trials of the virtual hand,
//! joint by joint.
//!
//! Trial `k` is the virtual hand simulated with the noise seed `sim.seed + k`,
//! calibrated with the bootstrap on; for every joint the check is whether the
//! simulator's true centre lies in the centre's ellipsoid and the true axes
//! in their cones. A region is honest when the truth falls inside it in
//! about 95% of trials; the issue asks for 90–99%. A region that covers far
//! less is too small for the error actually made, usually because the error
//! is a bias that the bootstrap cannot see (it resamples this trial's frames,
//! and a bias is the same in all of them).
//!
//! # Example
//! ```no_run
//! use handkin::calibrate::CalibrationOptions;
//! use handkin::coverage::coverage;
//! use handkin::protocol::Protocol;
//! use handkin::virtual_hand::{SimOptions, VirtualHand};
//!
//! let cal = CalibrationOptions { bootstrap: 50, ..CalibrationOptions::default() };
//! let hand = VirtualHand::adult_male_right();
//! let protocol = Protocol::paper42(handkin::model::Side::Right);
//! let c = coverage(&hand, &protocol, &SimOptions::default(), &cal, 100)?;
//! for j in &c.joints {
//!     println!("{}: centre {:.0}%", j.joint, 100.0 * j.center.rate());
//! }
//! # Ok::<(), handkin::Error>(())
//! ```

use nalgebra::{Point3, Unit, Vector3};
use rayon::prelude::*;

use crate::calibrate::{CalibrationOptions, calibrate};
use crate::error::{Error, ErrorKind};
use crate::model::{JointId, JointJson, ModelJson};
use crate::protocol::Protocol;
use crate::virtual_hand::{SimOptions, VirtualHand, simulate};

/// How often the truth fell inside one kind of region.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Count {
    /// Trials whose region held the truth.
    pub inside: usize,
    /// Trials that gave a region.
    pub trials: usize,
}

impl Count {
    /// The share of trials whose region held the truth (NaN with none).
    pub fn rate(&self) -> f64 {
        self.inside as f64 / self.trials as f64
    }

    fn add(&mut self, inside: Option<bool>) {
        if let Some(i) = inside {
            self.trials += 1;
            self.inside += usize::from(i);
        }
    }
}

/// The coverage of one joint's regions, with the errors they had to cover.
#[derive(Debug, Clone, PartialEq)]
pub struct JointCoverage {
    /// The joint's id.
    pub joint: String,
    /// The centre's ellipsoid.
    pub center: Count,
    /// The flexion axis's cone.
    pub flexion: Count,
    /// The abduction axis's cone (2-DoF joints).
    pub abduction: Count,
    /// RMS over the trials of the centre's error, mm.
    pub center_rms_error_mm: f64,
    /// RMS over the trials of the ellipsoid's largest semi-axis, mm.
    pub center_rms_semi_axis_mm: f64,
    /// RMS over the trials of the flexion axis's error, degrees.
    pub flexion_rms_error_deg: f64,
    /// RMS over the trials of the flexion cone's half-angle, degrees.
    pub flexion_rms_half_angle_deg: f64,
}

/// The coverage over all trials.
#[derive(Debug, Clone, PartialEq)]
pub struct Coverage {
    /// Trials run.
    pub trials: usize,
    /// One entry per joint, in [`JointId::all`] order.
    pub joints: Vec<JointCoverage>,
}

fn point(a: &[f64; 3]) -> Point3<f64> {
    Point3::new(a[0], a[1], a[2])
}

fn vector(a: &[f64; 3]) -> Vector3<f64> {
    Vector3::new(a[0], a[1], a[2])
}

fn angle_deg(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    vector(a)
        .normalize()
        .dot(&vector(b).normalize())
        .abs()
        .min(1.0)
        .acos()
        .to_degrees()
}

/// Whether each region of `est` holds `truth`: (centre, flexion, abduction).
fn inside(est: &JointJson, truth: &JointJson) -> (Option<bool>, Option<bool>, Option<bool>) {
    let Some(conf) = &est.confidence else {
        return (None, None, None);
    };
    let center = conf
        .center
        .as_ref()
        .map(|e| e.contains(&point(&est.center), &point(&truth.center)));
    let flexion = conf.flexion.as_ref().map(|c| {
        c.contains(
            &Unit::new_normalize(vector(&est.axes.flexion)),
            &vector(&truth.axes.flexion),
        )
    });
    let abduction = match (&conf.abduction, est.axes.abduction, truth.axes.abduction) {
        (Some(c), Some(a), Some(t)) => {
            Some(c.contains(&Unit::new_normalize(vector(&a)), &vector(&t)))
        }
        _ => None,
    };
    (center, flexion, abduction)
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

/// Runs `trials` simulated trials (see the module docs) and counts, joint by
/// joint, how often each 95% region held the truth.
///
/// # Errors
/// [`ErrorKind::Request`] when `cal.bootstrap` is 0 or `trials` is 0; a
/// simulation or calibration that fails is an error naming its seed, since
/// simulated data that cannot be calibrated is a bug to see.
pub fn coverage(
    hand: &VirtualHand,
    protocol: &Protocol,
    sim: &SimOptions,
    cal: &CalibrationOptions,
    trials: usize,
) -> Result<Coverage, Error> {
    if cal.bootstrap == 0 || trials == 0 {
        return Err(Error::new(
            ErrorKind::Request,
            format!(
                "coverage needs a bootstrap and trials (got {} replicates, {trials} trials)",
                cal.bootstrap
            ),
        ));
    }
    let results: Vec<(ModelJson, ModelJson)> = (0..trials as u64)
        .into_par_iter()
        .map(|k| {
            let seed = sim.seed.wrapping_add(k);
            let opts = SimOptions {
                seed,
                ..sim.clone()
            };
            let trial = simulate(hand, &opts, protocol)?;
            let model = calibrate(&trial.markers, protocol, cal)
                .map_err(|e| Error::new(e.kind(), format!("sim-seed-{seed}: {e}")))?;
            Ok((model, trial.truth))
        })
        .collect::<Result<_, Error>>()?;
    let mut joints = Vec::new();
    for j in JointId::all() {
        let id = j.id();
        let mut jc = JointCoverage {
            joint: id.clone(),
            center: Count::default(),
            flexion: Count::default(),
            abduction: Count::default(),
            center_rms_error_mm: 0.0,
            center_rms_semi_axis_mm: 0.0,
            flexion_rms_error_deg: 0.0,
            flexion_rms_half_angle_deg: 0.0,
        };
        let (mut ce, mut cs, mut fe, mut fs) = (vec![], vec![], vec![], vec![]);
        for (model, truth) in &results {
            let (Some(est), Some(tr)) = (model.joints.get(&id), truth.joints.get(&id)) else {
                continue;
            };
            let (c, f, a) = inside(est, tr);
            jc.center.add(c);
            jc.flexion.add(f);
            jc.abduction.add(a);
            ce.push((point(&est.center) - point(&tr.center)).norm());
            fe.push(angle_deg(&est.axes.flexion, &tr.axes.flexion));
            if let Some(conf) = &est.confidence {
                if let Some(e) = &conf.center {
                    cs.push(e.semi_axes_mm[0]);
                }
                if let Some(c) = &conf.flexion {
                    fs.push(c.half_angle_deg);
                }
            }
        }
        jc.center_rms_error_mm = rms(&ce);
        jc.center_rms_semi_axis_mm = rms(&cs);
        jc.flexion_rms_error_deg = rms(&fe);
        jc.flexion_rms_half_angle_deg = rms(&fs);
        joints.push(jc);
    }
    Ok(Coverage { trials, joints })
}

impl Coverage {
    /// All regions of all joints together: (inside, regions).
    pub fn overall(&self) -> Count {
        let mut c = Count::default();
        for j in &self.joints {
            for k in [j.center, j.flexion, j.abduction] {
                c.inside += k.inside;
                c.trials += k.trials;
            }
        }
        c
    }

    /// A Markdown table of the coverage, joint by joint.
    pub fn markdown(&self) -> String {
        use std::fmt::Write as _;
        let pct = |c: &Count| {
            if c.trials == 0 {
                "—".to_string()
            } else {
                format!("{:.0}% ({}/{})", 100.0 * c.rate(), c.inside, c.trials)
            }
        };
        let mut s = String::from(
            "| joint | centre in ellipsoid | flexion in cone | abduction in cone | centre RMS error (mm) | RMS largest semi-axis (mm) | flexion RMS error (°) | RMS cone half-angle (°) |\n|---|---|---|---|---|---|---|---|\n",
        );
        for j in &self.joints {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {:.2} | {:.2} | {:.2} | {:.2} |",
                j.joint,
                pct(&j.center),
                pct(&j.flexion),
                pct(&j.abduction),
                j.center_rms_error_mm,
                j.center_rms_semi_axis_mm,
                j.flexion_rms_error_deg,
                j.flexion_rms_half_angle_deg
            );
        }
        let o = self.overall();
        let _ = writeln!(s, "| **all regions** | {} | | | | | | |", pct(&o));
        s
    }
}
