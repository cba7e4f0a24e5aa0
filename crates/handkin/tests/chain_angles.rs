//! Joint angles through the calibrated chain (`calibrate --method chain`),
//! by inverse kinematics per frame, against the virtual hand's true angles
//! and against the hierarchical measurement of the same trial.

use handkin::ErrorKind;
use handkin::angles::{Angles, Measurer, measure};
use handkin::calibrate::{CalMethod, CalibrationOptions, calibrate};
use handkin::model::{Finger, JointId, ModelJson, SegmentId, Side};
use handkin::protocol::Protocol;
use handkin::virtual_hand::{Dof, HandMotion, SimOptions, SimTrial, VirtualHand, simulate};
use handkin::zero::ZeroRule;

fn protocol() -> Protocol {
    Protocol::paper42(Side::Right)
}

/// The coupled motion (every DoF moving through the whole trial) at the
/// paper's settings (1 mm uniform noise, the 1 mm dorsum artefact), 15 s at
/// 20 Hz: 300 frames.
fn coupled(seed: u64) -> SimTrial {
    let opts = SimOptions {
        rate_hz: 20.0,
        seed: 1000 + seed,
        motion: HandMotion::coupled(seed),
        ..SimOptions::default()
    };
    simulate(&VirtualHand::adult_male_right(), &opts, &protocol()).unwrap()
}

fn calibrated(sim: &SimTrial, method: CalMethod) -> ModelJson {
    let opts = CalibrationOptions {
        method,
        // From frame 0, the simulator's zero (its rest pose), so that the
        // angles compare with its truth; tests/zero.rs checks the functional zero.
        zero: ZeroRule::Frame(0),
        ..CalibrationOptions::default()
    };
    calibrate(&sim.markers, &protocol(), &opts).unwrap()
}

/// (joint, DoF, RMS error over the frames with a value, SD of the error
/// about its mean), degrees.
fn errors(angles: &Angles, sim: &SimTrial) -> Vec<(JointId, Dof, f64, f64)> {
    let mut out = Vec::new();
    for t in &sim.true_angles {
        let m = angles.joint(t.joint).unwrap();
        assert_eq!(m.abduction_deg.is_some(), t.abduction_deg.is_some());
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
            assert!(!d.is_empty(), "{} {}: no value", t.joint, dof.name());
            let n = d.len() as f64;
            let mean = d.iter().sum::<f64>() / n;
            let rms = (d.iter().map(|x| x * x).sum::<f64>() / n).sqrt();
            let sd = (d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt();
            out.push((t.joint, dof, rms, sd));
        }
    }
    out
}

/// Joint classes, as the calibration's tables group them.
fn class(j: JointId) -> &'static str {
    match j {
        JointId::Wrist => "wrist",
        JointId::ThumbTm => "thumb TM",
        JointId::ThumbMcp => "thumb MCP",
        JointId::ThumbIp => "thumb IP",
        JointId::Mcp(_) => "finger MCP",
        JointId::Pip(_) => "PIP",
        JointId::Dip(_) => "DIP",
    }
}

/// Blanks every sample of `label` in `frames`.
fn blank(sim: &mut SimTrial, label: &str, frames: std::ops::Range<usize>) {
    let i = sim.markers.marker_index(label).unwrap();
    for f in frames {
        sim.markers.points[i][f] = None;
    }
}

#[test]
fn chain_angles_track_the_truth_and_match_the_hierarchical_measurement() {
    let mut report = String::new();
    let mut rows = Vec::new();
    for seed in [1, 2] {
        let sim = coupled(seed);
        let chain = calibrated(&sim, CalMethod::Chain);
        assert!(chain.chain.is_some());
        let hier = calibrated(&sim, CalMethod::Geometric);
        let by_chain = measure(&chain, &sim.markers).unwrap();
        assert!(by_chain.warnings.is_empty(), "{:?}", by_chain.warnings);
        let by_hier = measure(&hier, &sim.markers).unwrap();
        for (c, h) in errors(&by_chain, &sim)
            .into_iter()
            .zip(errors(&by_hier, &sim))
        {
            report.push_str(&format!(
                "seed {seed} {}.{}: RMS chain {:.2} hierarchical {:.2}; SD chain {:.2} hierarchical {:.2}\n",
                c.0,
                c.1.name(),
                c.2,
                h.2,
                c.3,
                h.3
            ));
            rows.push((seed, c.0, c.1, c.2, h.2, c.3, h.3));
        }
    }
    let classes = [
        "wrist",
        "thumb TM",
        "thumb MCP",
        "thumb IP",
        "finger MCP",
        "PIP",
        "DIP",
    ];
    for seed in [1, 2] {
        for cl in classes {
            let v: Vec<_> = rows
                .iter()
                .filter(|r| r.0 == seed && class(r.1) == cl)
                .collect();
            let c = v.iter().map(|r| r.3).sum::<f64>() / v.len() as f64;
            let h = v.iter().map(|r| r.4).sum::<f64>() / v.len() as f64;
            report.push_str(&format!(
                "seed {seed} class {cl}: mean RMS chain {c:.2} hierarchical {h:.2}\n"
            ));
        }
    }
    eprintln!(
        "angle errors against the truth (deg), coupled motion, 300 frames at 20 Hz:\n{report}"
    );
    for &(seed, j, dof, c, h, sc, sh) in &rows {
        let what = format!(
            "seed {seed} {j} {}: RMS chain {c:.2} hierarchical {h:.2}, SD chain {sc:.2} hierarchical {sh:.2}",
            dof.name()
        );
        // The per-frame noise alone (σ = 0.29 mm per coordinate, U[−0.5,
        // 0.5] mm) moves a phalanx tracked by three markers 25 mm apart by
        // about 0.3–1° and a one-marker distal phalanx, 15–20 mm from its
        // axis, by 1–1.5°; the rest is the calibration's axes, centres and
        // zero. Bounds: 2° for the joints between tracked segments, 3° for
        // the PIPs and the thumb's MCP (a hinge's axis error of 1–2° over
        // 100° of flexion), 7° for the one-marker DIPs and thumb IP (axis
        // and centre errors of 3–5° over ~80° of flexion; the bound of
        // tests/angles.rs for the hierarchical measurement).
        let bound = match j {
            JointId::Dip(_) | JointId::ThumbIp => 7.0,
            JointId::Pip(_) | JointId::ThumbMcp => 3.0,
            _ => 2.0,
        };
        assert!(c <= bound, "{what} > {bound}\n{report}");
        // The measurement's own scatter (the SD about the mean error) is no
        // larger than the hierarchical one's: every marker of the digit
        // steadies each angle.
        assert!(sc <= sh + 0.25, "{what}\n{report}");
        // The RMS carries each calibration's bias too, its zero above all:
        // the hierarchical calibration estimates each joint's zero from the
        // start of the trial (DESIGN.md, "How is each joint's zero
        // found?"), the chain takes frame 0's fit. Measured: the chain's
        // seed-2 index DIP 4.30° against 3.22°, with a smaller scatter
        // (2.54° against 3.22°). Within 1.5° of the hierarchical one's.
        let margin = 1.5;
        assert!(c <= h + margin, "{what}\n{report}");
    }
    // Per class, the chain's mean RMS is within a degree of the
    // hierarchical one's: the hierarchical zero is estimated from the start
    // of the trial, the chain's is its frame-0 fit (DESIGN.md, "Why are
    // chain models measured by inverse kinematics?"). Measured: the largest
    // excess is the seed-2 thumb IP's, 3.64° against 2.87°, a single joint.
    for seed in [1, 2] {
        for cl in classes {
            let v: Vec<_> = rows
                .iter()
                .filter(|r| r.0 == seed && class(r.1) == cl)
                .collect();
            let c = v.iter().map(|r| r.3).sum::<f64>() / v.len() as f64;
            let h = v.iter().map(|r| r.4).sum::<f64>() / v.len() as f64;
            assert!(
                c <= h + 1.0,
                "seed {seed} class {cl}: chain {c:.2} vs {h:.2}\n{report}"
            );
        }
    }
}

#[test]
fn a_lost_middle_and_distal_phalanx_empties_only_that_fingers_pip_and_dip() {
    let mut sim = coupled(3);
    let model = calibrated(&sim, CalMethod::Chain);
    let p = protocol();
    let gap = 100..201;
    let lost: Vec<String> = p
        .labels(SegmentId::Mp(Finger::Middle))
        .into_iter()
        .chain(p.labels(SegmentId::Dp(Finger::Middle)))
        .collect();
    for label in &lost {
        blank(&mut sim, label, gap.clone());
    }
    let angles = measure(&model, &sim.markers).unwrap();
    let n = sim.markers.n_frames();
    for s in &angles.joints {
        let emptied = matches!(
            s.joint,
            JointId::Pip(Finger::Middle) | JointId::Dip(Finger::Middle)
        );
        for f in 0..n {
            let want_empty = emptied && gap.contains(&f);
            assert_eq!(
                s.flexion_deg[f].is_none(),
                want_empty,
                "{} frame {f}",
                s.joint
            );
            if let Some(a) = &s.abduction_deg {
                assert!(a[f].is_some(), "{} abduction frame {f}", s.joint);
            }
        }
    }
    // Each emptied joint is reported once, with its count.
    for (seg, joint) in [("middle_mp", "middle_pip"), ("middle_dp", "middle_dip")] {
        let w: Vec<&String> = angles
            .warnings
            .iter()
            .filter(|w| w.contains(seg) && w.contains(joint))
            .collect();
        assert_eq!(w.len(), 1, "{:?}", angles.warnings);
        assert!(w[0].contains("101 of 300"), "{}", w[0]);
    }
    assert_eq!(angles.warnings.len(), 2, "{:?}", angles.warnings);
    // After the gap the finger is found again: its angles still track the truth.
    let truth = |j: JointId| {
        &sim.true_angles
            .iter()
            .find(|t| t.joint == j)
            .unwrap()
            .flexion_deg
    };
    let pip = angles.joint(JointId::Pip(Finger::Middle)).unwrap();
    let after: Vec<f64> = (201..n)
        .map(|f| (pip.flexion_deg[f].unwrap() - truth(JointId::Pip(Finger::Middle))[f]).abs())
        .collect();
    let worst = after.iter().copied().fold(0.0, f64::max);
    assert!(worst < 6.0, "middle PIP after the gap: {worst:.2} deg");
}

#[test]
fn a_sparse_marker_set_is_measured_with_the_calibrated_chain() {
    // Calibrated on all 42 markers; measured on a trial that keeps only the
    // forearm's 3, the dorsum's 4 and one marker of every other segment
    // (22 markers): the other labels are in the file but never seen.
    let full = coupled(4);
    let model = calibrated(&full, CalMethod::Chain);
    let mut sparse = full.clone();
    let p = protocol();
    let n = sparse.markers.n_frames();
    for seg in SegmentId::all() {
        if matches!(seg, SegmentId::Forearm | SegmentId::Dorsum) {
            continue;
        }
        // Kept: the marker farthest from the segment's proximal joint (the
        // origin of its chain coordinates), the one a sparse layout puts on
        // the shaft or the tip, with the longest lever arm.
        let markers = &model.segments[&seg.id()].markers;
        let norm = |l: &String| nalgebra::Vector3::from(markers[l]).norm();
        let labels = p.labels(seg);
        let keep = labels
            .iter()
            .max_by(|a, b| norm(a).total_cmp(&norm(b)))
            .unwrap()
            .clone();
        for label in labels.iter().filter(|l| **l != keep) {
            blank(&mut sparse, label, 0..n);
        }
    }
    // The hierarchical measurement cannot: the phalanges have no technical frame.
    let by_frames = measure(&calibrated(&full, CalMethod::Geometric), &sparse.markers).unwrap();
    assert!(
        by_frames
            .joint(JointId::Pip(Finger::Index))
            .unwrap()
            .flexion_deg
            .iter()
            .all(Option::is_none)
    );
    let dense = errors(&measure(&model, &full.markers).unwrap(), &full);
    let angles = measure(&model, &sparse.markers).unwrap();
    assert!(angles.warnings.is_empty(), "{:?}", angles.warnings);
    let sparse_errors = errors(&angles, &sparse);
    let mut report = String::new();
    for ((j, dof, e, sd), (_, _, d, _)) in sparse_errors.iter().zip(&dense) {
        report.push_str(&format!(
            "{j}.{}: 22 markers RMS {e:.2} deg (SD {sd:.2}), 42 markers {d:.2}\n",
            dof.name()
        ));
    }
    eprintln!("RMS angle errors, sparse measurement with the 42-marker chain:\n{report}");
    for ((j, dof, e, _), (_, _, d, _)) in sparse_errors.iter().zip(&dense) {
        // One marker per phalanx, the one with the longest lever arm: each
        // hinge angle rests on fewer samples, but the digit's markers together
        // still fix every angle. The bounds of the 42-marker test above, and
        // within a degree of the same trial measured with all 42 markers
        // (measured: at most +0.3°).
        let bound = match j {
            JointId::Dip(_) | JointId::ThumbIp => 7.0,
            JointId::Pip(_) | JointId::ThumbMcp => 3.0,
            _ => 2.0,
        };
        assert!(*e <= bound, "{j} {}: {e:.2} deg\n{report}", dof.name());
        assert!(*e <= d + 1.0, "{j} {}: {e:.2} deg\n{report}", dof.name());
    }
}

#[test]
fn missing_labels_are_all_named_and_a_lost_root_empties_the_frame() {
    let mut sim = coupled(5);
    let model = calibrated(&sim, CalMethod::Chain);
    // Every forearm marker lost in frames 50–59: the forearm may turn about
    // the wrist, so the frame is empty; the next frame starts again.
    for label in protocol().labels(SegmentId::Forearm) {
        blank(&mut sim, &label, 50..60);
    }
    let m = Measurer::new(&model, &sim.markers).unwrap();
    let angles = m.measure(&sim.markers);
    for s in &angles.joints {
        for f in 0..sim.markers.n_frames() {
            assert_eq!(
                s.flexion_deg[f].is_none(),
                (50..60).contains(&f),
                "{} {f}",
                s.joint
            );
        }
    }
    assert_eq!(angles.warnings.len(), 1, "{:?}", angles.warnings);
    assert!(angles.warnings[0].contains("forearm") && angles.warnings[0].contains("10 of"));
    // Two labels renamed: both named in one error.
    let mut renamed = sim.markers.clone();
    for label in ["D2_MP2", "D4_DP"] {
        let i = renamed.marker_index(label).unwrap();
        renamed.labels[i] = format!("X_{label}");
    }
    let e = measure(&model, &renamed).err().unwrap();
    assert_eq!(e.kind(), ErrorKind::UnknownMarker);
    assert!(
        e.to_string().contains("D2_MP2") && e.to_string().contains("D4_DP"),
        "{e}"
    );
}
