//! The zero-lag low-pass filter on the virtual hand (issue 14, item 1): the
//! per-frame angle errors against the simulated truth, without and with
//! `lowpass 6` Hz on both the calibration (`CalibrationOptions::lowpass_hz`,
//! as `calibrate --lowpass 6` does) and the measured trial.
//!
//! The issue's target: every hinge's angle (PIP, DIP, thumb MCP, thumb IP)
//! within 2° RMS of the truth, every 2-DoF angle (wrist, TM, MCP flexion and
//! abduction) within 2.5°. It is met by the filter itself (measured with the
//! true model, where only the markers' noise is left). With a calibrated
//! model what remains is mostly each joint's constant offset, its zero at
//! frame 0, estimated from the start of the calibration trial: on the
//! coupled motion, where every joint moves from the first frame, every angle
//! of the main pair meets it, and at most one angle of each of three more
//! pairs does not;
//! after a second at rest, every angle of four pairs meets it. The tests
//! assert what was measured and print the joints that
//! miss. The figures are in DESIGN.md.

use handkin::angles::{Angles, measure};
use handkin::calibrate::{CalibrationOptions, calibrate};
use handkin::filter::lowpass;
use handkin::model::{JointId, Side};
use handkin::protocol::Protocol;
use handkin::virtual_hand::{Dof, HandMotion, SimOptions, SimTrial, VirtualHand, simulate};
use handkin::zero::ZeroRule;

/// The issue's cut-off, Hz.
const CUTOFF_HZ: f64 = 6.0;
/// The issue's targets, degrees RMS.
const HINGE_TARGET_DEG: f64 = 2.0;
const TWO_DOF_TARGET_DEG: f64 = 2.5;

/// The paper's settings (1 mm noise drawn from U[−0.5, 0.5] mm, the 1 mm
/// dorsum artefact), the coupled motion, 15 s at 100 Hz: 1500 frames.
fn coupled(seed: u64) -> SimTrial {
    coupled_after_rest(seed, 0.0)
}

/// The coupled motion after `rest_s` seconds at rest (the trial that much longer).
fn coupled_after_rest(seed: u64, rest_s: f64) -> SimTrial {
    let mut motion = HandMotion::coupled(seed);
    for e in &mut motion.excursions {
        e.start_s += rest_s;
        e.end_s += rest_s;
    }
    motion.nominal_duration_s += rest_s;
    let opts = SimOptions {
        seed: 1000 + seed,
        duration_s: SimOptions::default().duration_s + rest_s,
        motion,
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

/// One calibration/measurement pair: the angle errors without a filter,
/// with `lowpass 6` on both (the calibration filtering inside), with the
/// calibration trial filtered before `calibrate` (its zero then from the
/// filtered samples), and with the true model; and a printed report.
struct Pair {
    raw: Vec<AngleError>,
    lp: Vec<AngleError>,
    pre: Vec<AngleError>,
    truth_raw: Vec<AngleError>,
    truth_lp: Vec<AngleError>,
    report: String,
}

/// Calibrates on the coupled motion `seed` after `rest_s` at rest and
/// measures the coupled motion `seed + 1` (other noise, other motion).
fn pair(seed: u64, rest_s: f64) -> Pair {
    let protocol = Protocol::paper42(Side::Right);
    // From frame 0, the simulator's zero (its rest pose), so that the angles
    // compare with its truth; tests/zero.rs checks the functional zero.
    let opts = CalibrationOptions {
        zero: ZeroRule::Frame(0),
        ..CalibrationOptions::default()
    };
    let cal = coupled_after_rest(seed, rest_s);
    let sim = coupled(seed + 1);
    let cal_lp = lowpass(&cal.markers, CUTOFF_HZ).unwrap();
    let sim_lp = lowpass(&sim.markers, CUTOFF_HZ).unwrap();
    assert!(cal_lp.warnings.is_empty() && sim_lp.warnings.is_empty());

    let model_raw = calibrate(&cal.markers, &protocol, &opts).unwrap();
    let opts_lp = CalibrationOptions {
        lowpass_hz: Some(CUTOFF_HZ),
        ..opts
    };
    let model_lp = calibrate(&cal.markers, &protocol, &opts_lp).unwrap();
    let model_pre = calibrate(&cal_lp, &protocol, &opts).unwrap();
    let raw = errors(&measure(&model_raw, &sim.markers).unwrap(), &sim);
    let lp = errors(&measure(&model_lp, &sim_lp).unwrap(), &sim);
    let pre = errors(&measure(&model_pre, &sim_lp).unwrap(), &sim);
    let truth_raw = errors(&measure(&sim.truth, &sim.markers).unwrap(), &sim);
    let truth_lp = errors(&measure(&sim.truth, &sim_lp).unwrap(), &sim);

    let mut report = format!(
        "calibration: coupled motion {seed} after {rest_s} s at rest; measured: coupled motion {}\n\
         angle RMS error vs truth (deg; SD about the mean in brackets), 100 Hz\n\
         joint.dof              calibrated: raw  lowpass 6 Hz | true model: raw  lowpass 6 Hz\n",
        seed + 1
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
         calibrated raw [{}], lowpass [{}]; true model raw [{}], lowpass [{}]\n\
         filtered before calibrate (zero from the filtered samples): mean RMS {:.2}, missing [{}]\n",
        mean_rms(&raw),
        mean_rms(&lp),
        mean_rms(&truth_raw),
        mean_rms(&truth_lp),
        misses(&raw).join(", "),
        misses(&lp).join(", "),
        misses(&truth_raw).join(", "),
        misses(&truth_lp).join(", "),
        mean_rms(&pre),
        misses(&pre).join(", "),
    ));
    eprintln!("{report}");
    Pair {
        raw,
        lp,
        pre,
        truth_raw,
        truth_lp,
        report,
    }
}

#[test]
fn lowpass_6_hz_against_the_issues_angle_targets() {
    let p = pair(1, 0.0);
    let report = &p.report;
    // The filter meets the target on its own: with the true model, every
    // angle is within it after the filter, and the one-marker DIPs and IP
    // (3.0–3.5° here) are not before it.
    assert!(misses(&p.truth_lp).is_empty(), "{report}");
    assert!(!misses(&p.truth_raw).is_empty(), "{report}");
    // With the calibrated model, the per-frame scatter falls for every
    // angle, the mean RMS error by more than half (measured: 1.69° to
    // 0.75°), and every angle meets the target (measured: 5 of 22 miss
    // without the filter, none with it; the worst, ring DIP, 1.68°).
    for (r, l) in p.raw.iter().zip(&p.lp) {
        assert!(
            l.sd < r.sd,
            "{}: SD {} -> {}\n{report}",
            r.name(),
            r.sd,
            l.sd
        );
    }
    assert!(mean_rms(&p.lp) < 0.5 * mean_rms(&p.raw), "{report}");
    assert!(!misses(&p.raw).is_empty(), "{report}");
    assert!(misses(&p.lp).is_empty(), "{report}");
}

/// Three more pairs on the coupled motion, which moves every joint from the
/// first frame (calibration seeds 3, 5 and 7, measured on 4, 6 and 8):
/// measured, the thumb IP misses on seeds 3 and 7 (3.08° and 2.03°), nothing
/// on seed 5; the mean RMS is 0.98°, 0.81° and 0.88°. The test asserts that,
/// with a margin: at most one angle misses, by less than twice its target,
/// and the mean stays below 1.1°.
#[test]
fn lowpass_6_hz_on_more_coupled_motions() {
    for seed in [3, 5, 7] {
        let p = pair(seed, 0.0);
        let report = &p.report;
        let missing: Vec<&AngleError> = p.lp.iter().filter(|e| e.rms > e.target()).collect();
        assert!(missing.len() <= 1, "{report}");
        assert!(missing.iter().all(|e| e.rms < 2.0 * e.target()), "{report}");
        assert!(mean_rms(&p.lp) < 1.1, "{report}");
    }
}

/// A calibration trial that starts at rest, as a lab's does: its zero is
/// estimated over the still start, where the quadratic from rest of
/// `start_value` has a quarter of the full quadratic's variance. Measured on
/// four pairs (calibration seeds 1, 3, 5, 7 after 1 s at rest, measured on
/// seeds 2, 4, 6, 8): every angle meets the target on all four, and the mean
/// RMS is 0.65°, 0.66°, 0.68° and 0.69°.
#[test]
fn lowpass_6_hz_after_a_still_start() {
    for seed in [1, 3, 5, 7] {
        let p = pair(seed, 1.0);
        let report = &p.report;
        assert!(misses(&p.lp).is_empty(), "{report}");
        assert!(mean_rms(&p.lp) < 0.8, "{report}");
        // The calibration filtering inside keeps its zero from the
        // unfiltered samples, and beats filtering first (measured: 0.65°,
        // 0.66°, 0.68°, 0.69° against 1.62°, 1.69°, 1.58°, 1.36°).
        assert!(mean_rms(&p.lp) < 0.6 * mean_rms(&p.pre), "{report}");
    }
}
