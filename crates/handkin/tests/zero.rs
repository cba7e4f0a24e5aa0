//! The angles' zero (`handkin::zero`): a calibration trial that starts with
//! the fingers flexed still reads 0 where the bones are in line, and the
//! frame and static rules read 0 at the pose they name.

use handkin::angles::{Angles, measure};
use handkin::calibrate::{CalMethod, CalibrationOptions, calibrate};
use handkin::model::{Finger, JointId, ModelJson, Side};
use handkin::protocol::Protocol;
use handkin::virtual_hand::{Dof, HandMotion, SimOptions, SimTrial, VirtualHand, simulate};
use handkin::zero::{ZeroRule, at_static, functional};
use handkin_io::MarkerData;

fn coupled(seed: u64) -> SimTrial {
    let opts = SimOptions {
        rate_hz: 20.0,
        seed: 2000 + seed,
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

/// Frames `from..` of `data`.
fn from_frame(data: &MarkerData, from: usize) -> MarkerData {
    let mut d = data.clone();
    for p in &mut d.points {
        p.drain(..from);
    }
    d
}

fn calibrated(data: &MarkerData, method: CalMethod, zero: ZeroRule) -> ModelJson {
    let opts = CalibrationOptions {
        method,
        zero,
        ..CalibrationOptions::default()
    };
    calibrate(data, &Protocol::paper42(Side::Right), &opts).unwrap()
}

/// The mean of measured − expected over the frames with a value, degrees.
fn mean_error(angles: &Angles, joint: JointId, dof: Dof, expected: &[f64]) -> f64 {
    let m = angles.joint(joint).unwrap().dof(dof).unwrap();
    let d: Vec<f64> = m
        .iter()
        .zip(expected)
        .filter_map(|(m, e)| m.map(|m| m - e))
        .collect();
    assert!(!d.is_empty(), "{joint} {}: no value", dof.name());
    d.iter().sum::<f64>() / d.len() as f64
}

fn truth(sim: &SimTrial, joint: JointId, dof: Dof) -> &[f64] {
    let t = sim.true_angles.iter().find(|t| t.joint == joint).unwrap();
    match dof {
        Dof::Flexion => &t.flexion_deg,
        Dof::Abduction => t.abduction_deg.as_deref().unwrap(),
    }
}

/// The joints whose functional zero is bones in line, with their DoFs.
fn lined_up() -> Vec<(JointId, Dof)> {
    let mut v = vec![
        (JointId::ThumbTm, Dof::Flexion),
        (JointId::ThumbTm, Dof::Abduction),
        (JointId::ThumbMcp, Dof::Flexion),
    ];
    for f in Finger::ALL {
        v.extend([
            (JointId::Mcp(f), Dof::Flexion),
            (JointId::Mcp(f), Dof::Abduction),
            (JointId::Pip(f), Dof::Flexion),
        ]);
    }
    v
}

#[test]
fn a_trial_that_starts_flexed_reads_zero_where_the_bones_are_in_line() {
    let sim = coupled(1);
    // The virtual hand's truth is measured from its rest pose, fingers
    // straight: there the PIPs' bones are in line, so the truth's own
    // functional zero is near 0 at every PIP.
    let truth_zero = functional(&sim.truth);
    for f in Finger::ALL {
        let o = truth_zero.offset(JointId::Pip(f), Dof::Flexion);
        assert!(
            o.abs() < 2.0,
            "{f:?} PIP: the rest pose is {o}° from in line"
        );
    }
    // Calibrate from the frame where the index PIP is most flexed in the
    // first half: frame 0 of that trial is far from in line.
    let pip = truth(&sim, JointId::Pip(Finger::Index), Dof::Flexion);
    let k = (0..pip.len() / 2)
        .max_by(|&a, &b| pip[a].total_cmp(&pip[b]))
        .unwrap();
    assert!(pip[k] > 30.0, "the start is flexed only {}°", pip[k]);
    let late = from_frame(&sim.markers, k);
    let mut report = format!("calibration from frame {k} (index PIP {:.1}°)\n", pip[k]);
    for method in [CalMethod::Esm, CalMethod::Chain] {
        let functional = measure(
            &calibrated(&late, method, ZeroRule::Functional),
            &sim.markers,
        )
        .unwrap();
        let framed = measure(&calibrated(&late, method, ZeroRule::Frame(0)), &sim.markers).unwrap();
        for (j, dof) in lined_up() {
            let t = truth(&sim, j, dof);
            // The functional zero: the truth measured from the truth's own bones in line.
            let want: Vec<f64> = t.iter().map(|x| x - truth_zero.offset(j, dof)).collect();
            let e = mean_error(&functional, j, dof, &want);
            // From the trimmed trial's frame 0: the truth less its value there.
            let from_k: Vec<f64> = t.iter().map(|x| x - t[k]).collect();
            let e0 = mean_error(&framed, j, dof, &from_k);
            report += &format!(
                "{} {j} {}: functional {e:+.2}°, frame 0 {e0:+.2}° (start {:+.1}°)\n",
                method.name(),
                dof.name(),
                t[k]
            );
            // Bars: the calibrated bone lines are the centres' error (about
            // 1 mm over a 25-50 mm bone) off the truth's, the zero's error
            // less than 3° (5° at the thumb's TM, whose parent line is the
            // index metacarpal, 60 mm from it).
            let bar = if j == JointId::ThumbTm { 5.0 } else { 3.0 };
            assert!(e.abs() < bar, "{report}");
        }
        // From frame 0 the flexed start reads 0: the index PIP is off the
        // anatomical angle by its start.
        let j = JointId::Pip(Finger::Index);
        let t = truth(&sim, j, Dof::Flexion);
        let want: Vec<f64> = t
            .iter()
            .map(|x| x - truth_zero.offset(j, Dof::Flexion))
            .collect();
        let off = mean_error(&framed, j, Dof::Flexion, &want);
        assert!(off < -0.8 * pip[k], "{report}frame 0 zero: {off}°");
    }
    eprintln!("{report}");
}

#[test]
fn a_static_trial_and_a_frame_give_the_same_zero() {
    let sim = coupled(2);
    let k = 120;
    let by_frame = calibrated(&sim.markers, CalMethod::Esm, ZeroRule::Frame(k));
    // A static trial: the hand held at frame k (that frame's markers, with
    // their noise, 40 times).
    let mut still = sim.markers.clone();
    for p in &mut still.points {
        let at = p[k];
        *p = vec![at; 40];
    }
    let mut model = by_frame.clone();
    model.zero = None;
    let (zero, warnings) = at_static(&measure(&model, &still).unwrap(), "still.trc").unwrap();
    assert!(warnings.is_empty(), "{warnings:?}");
    let frame_zero = by_frame.zero.as_ref().unwrap();
    assert_eq!(frame_zero.rule, format!("frame:{k}"));
    for (id, z) in &zero.joints {
        let f = &frame_zero.joints[id];
        // One frame's noise against its neighbours' quadratic: 1 mm noise on
        // markers 10-20 mm apart moves an angle by a few degrees.
        assert!(
            (z.flexion_deg - f.flexion_deg).abs() < 4.0,
            "{id}: {z:?} vs {f:?}"
        );
        // Each rule reads 0 at its own pose: the frame rule at frame k.
    }
    let at_k = measure(&by_frame, &sim.markers).unwrap();
    for s in &at_k.joints {
        let v = s.flexion_deg[k].unwrap();
        assert!(v.abs() < 4.0, "{} reads {v}° at the zero's frame", s.joint);
    }
    // A static trial that moves is warned about.
    let mut moving = sim.markers.clone();
    for p in &mut moving.points {
        p.truncate(60);
    }
    let (_, warnings) = at_static(&measure(&model, &moving).unwrap(), "moving.trc").unwrap();
    assert!(
        warnings.iter().any(|w| w.contains("not still")),
        "{warnings:?}"
    );
}

#[test]
fn a_frame_past_the_end_is_refused_by_name() {
    let sim = coupled(3);
    let opts = CalibrationOptions {
        zero: ZeroRule::Frame(5000),
        ..CalibrationOptions::default()
    };
    let e = calibrate(&sim.markers, &Protocol::paper42(Side::Right), &opts).unwrap_err();
    assert!(e.to_string().contains("frame:5000"), "{e}");
}
