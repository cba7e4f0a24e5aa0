//! The zero-lag low-pass filter on the virtual hand (issue 14, item 1): the
//! per-frame angle errors against the simulated truth, without and with
//! `lowpass 6` Hz applied to both the calibration trial and the measured one.
//!
//! The issue's target: every hinge's angle (PIP, DIP, thumb MCP, thumb IP)
//! within 2° RMS of the truth, every 2-DoF angle (wrist, TM, MCP flexion and
//! abduction) within 2.5°. It is met by the filter itself (measured with the
//! true model, where only the markers' noise is left) but not by the whole
//! pipeline: what remains after the filter is mostly each calibrated joint's
//! constant offset (its reference pose and axes), which a filter cannot
//! remove. The test asserts what was measured: the target with the true
//! model, and the improvement with the calibrated one; it prints the joints
//! that miss. The figures are in DESIGN.md.

use handkin::angles::{Angles, measure};
use handkin::calibrate::{CalibrationOptions, calibrate};
use handkin::filter::lowpass;
use handkin::model::{JointId, Side};
use handkin::protocol::Protocol;
use handkin::virtual_hand::{Dof, HandMotion, SimOptions, SimTrial, VirtualHand, simulate};

/// The issue's cut-off, Hz.
const CUTOFF_HZ: f64 = 6.0;
/// The issue's targets, degrees RMS.
const HINGE_TARGET_DEG: f64 = 2.0;
const TWO_DOF_TARGET_DEG: f64 = 2.5;

/// The paper's settings (1 mm noise drawn from U[−0.5, 0.5] mm, the 1 mm
/// dorsum artefact), the coupled motion, 15 s at 100 Hz: 1500 frames.
fn coupled(seed: u64) -> SimTrial {
    let opts = SimOptions {
        seed: 1000 + seed,
        motion: HandMotion::coupled(seed),
        ..SimOptions::default()
    };
    simulate(
        &VirtualHand::adult_male_right(),
        &opts,
        &Protocol::paper42(Side::Right),
    )
    .unwrap()
}

/// One angle's error against the truth, degrees.
#[derive(Debug, Clone, Copy)]
struct AngleError {
    joint: JointId,
    dof: Dof,
    rms: f64,
    /// The SD of the error about its mean: the per-frame scatter.
    sd: f64,
}

impl AngleError {
    fn target(&self) -> f64 {
        if self.joint.dof() == 2 {
            TWO_DOF_TARGET_DEG
        } else {
            HINGE_TARGET_DEG
        }
    }

    fn name(&self) -> String {
        format!("{}.{}", self.joint, self.dof.name())
    }
}

fn errors(angles: &Angles, sim: &SimTrial) -> Vec<AngleError> {
    let mut out = Vec::new();
    for t in &sim.true_angles {
        let m = angles.joint(t.joint).unwrap();
        let mut pairs = vec![(Dof::Flexion, &m.flexion_deg, &t.flexion_deg)];
        if let (Some(ma), Some(ta)) = (&m.abduction_deg, &t.abduction_deg) {
            pairs.push((Dof::Abduction, ma, ta));
        }
        for (dof, ms, ts) in pairs {
            let d: Vec<f64> = ms
                .iter()
                .zip(ts)
                .filter_map(|(m, t)| m.map(|m| m - t))
                .collect();
            // Every frame of the virtual hand has every marker.
            assert_eq!(d.len(), ts.len(), "{} {}", t.joint, dof.name());
            let n = d.len() as f64;
            let mean = d.iter().sum::<f64>() / n;
            let rms = (d.iter().map(|x| x * x).sum::<f64>() / n).sqrt();
            let sd = (d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt();
            out.push(AngleError {
                joint: t.joint,
                dof,
                rms,
                sd,
            });
        }
    }
    out
}

fn misses(e: &[AngleError]) -> Vec<String> {
    e.iter()
        .filter(|e| e.rms > e.target())
        .map(|e| format!("{} {:.2}", e.name(), e.rms))
        .collect()
}

fn mean_rms(e: &[AngleError]) -> f64 {
    e.iter().map(|e| e.rms).sum::<f64>() / e.len() as f64
}

#[test]
fn lowpass_6_hz_against_the_issues_angle_targets() {
    let protocol = Protocol::paper42(Side::Right);
    let opts = CalibrationOptions::default();
    // Calibrate on one trial, measure another (other noise, other motion).
    let cal = coupled(1);
    let sim = coupled(2);
    let cal_lp = lowpass(&cal.markers, CUTOFF_HZ).unwrap();
    let sim_lp = lowpass(&sim.markers, CUTOFF_HZ).unwrap();
    assert!(cal_lp.warnings.is_empty() && sim_lp.warnings.is_empty());

    let model_raw = calibrate(&cal.markers, &protocol, &opts).unwrap();
    let model_lp = calibrate(&cal_lp, &protocol, &opts).unwrap();
    let raw = errors(&measure(&model_raw, &sim.markers).unwrap(), &sim);
    let lp = errors(&measure(&model_lp, &sim_lp).unwrap(), &sim);
    let truth_raw = errors(&measure(&sim.truth, &sim.markers).unwrap(), &sim);
    let truth_lp = errors(&measure(&sim.truth, &sim_lp).unwrap(), &sim);

    let mut report = String::from(
        "angle RMS error vs truth (deg; SD about the mean in brackets), 1500 frames at 100 Hz\n\
         joint.dof              calibrated: raw  lowpass 6 Hz | true model: raw  lowpass 6 Hz\n",
    );
    for (((r, l), tr), tl) in raw.iter().zip(&lp).zip(&truth_raw).zip(&truth_lp) {
        report.push_str(&format!(
            "{:<22} {:5.2} ({:4.2}) {:5.2} ({:4.2}) | {:5.2} {:5.2}\n",
            r.name(),
            r.rms,
            r.sd,
            l.rms,
            l.sd,
            tr.rms,
            tl.rms
        ));
    }
    report.push_str(&format!(
        "mean RMS: calibrated {:.2} -> {:.2}; true model {:.2} -> {:.2}\n\
         missing the target (hinge {HINGE_TARGET_DEG}, 2-DoF {TWO_DOF_TARGET_DEG}): \
         calibrated raw [{}], lowpass [{}]; true model raw [{}], lowpass [{}]\n",
        mean_rms(&raw),
        mean_rms(&lp),
        mean_rms(&truth_raw),
        mean_rms(&truth_lp),
        misses(&raw).join(", "),
        misses(&lp).join(", "),
        misses(&truth_raw).join(", "),
        misses(&truth_lp).join(", "),
    ));
    eprintln!("{report}");

    // The filter meets the target on its own: with the true model, every
    // angle is within it after the filter, and the one-marker DIPs and IP
    // (3.0–3.5° here) are not before it.
    assert!(misses(&truth_lp).is_empty(), "{report}");
    assert!(!misses(&truth_raw).is_empty(), "{report}");
    // With the calibrated model, the per-frame scatter falls for every
    // angle (measured: by a factor of 1.15, index MCP abduction, to 2.9),
    // the mean RMS error by a third (measured: 1.94° to 1.26°), and more
    // angles meet the target (measured: 15 of 22 without the filter, 19 with
    // it; ring PIP, ring DIP and little DIP miss, by their offsets).
    for (r, l) in raw.iter().zip(&lp) {
        assert!(
            l.sd < r.sd,
            "{}: SD {} -> {}\n{report}",
            r.name(),
            r.sd,
            l.sd
        );
    }
    assert!(mean_rms(&lp) < 0.8 * mean_rms(&raw), "{report}");
    assert!(misses(&lp).len() < misses(&raw).len(), "{report}");
}
