//! The whole-chain calibration (`CalMethod::Chain`, issue 13) on marker sets
//! the hierarchical calibration cannot serve: two markers on each proximal
//! and middle phalanx and on the thumb's metacarpal, one on each nail (the
//! OptiTrack layout of the issue), and a hand without its thumb. The trials
//! are the coupled motion of the two-axis issue, every DoF moving at once.
//!
//! Sparse segments have no technical frame to place a model by, so these
//! tests compare the model's lab values at the reference frame with the
//! truth's: that adds the reference frame's own noise, which the limits of
//! the issue-12 table (what a plain least-squares fit reaches) absorb.

mod common;

use common::plain_fit_limits;
use handkin::angles::measure;
use handkin::calibrate::{CalMethod, CalibrationOptions, calibrate};
use handkin::experiments::chain_compare::Class;
use handkin::model::{Finger, JointId, ModelJson, Side};
use handkin::protocol::{DEFAULT_TOML, Protocol};
use handkin::virtual_hand::{HandMotion, SimOptions, SimTrial, VirtualHand, simulate};
use handkin::zero::ZeroRule;
use nalgebra::Vector3;

/// Two markers on every proximal and middle phalanx and on the thumb's
/// metacarpal and proximal phalanx; one on each distal phalanx: 32 markers.
fn sparse_toml() -> String {
    let mut toml = DEFAULT_TOML.to_string();
    for d in 1..=5 {
        for seg in ["PP", "MC", "MP"] {
            toml = toml.replace(&format!(", \"D{d}_{seg}3\""), "");
        }
    }
    toml
}

fn trial(noise: f64, seed: u64) -> SimTrial {
    let opts = SimOptions {
        noise_mm: noise,
        artifact_mm: noise,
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

fn chain() -> CalibrationOptions {
    CalibrationOptions {
        method: CalMethod::Chain,
        ..CalibrationOptions::default()
    }
}

fn angle_deg(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    let (a, b) = (Vector3::from(*a).normalize(), Vector3::from(*b).normalize());
    a.dot(&b).clamp(-1.0, 1.0).acos().to_degrees()
}

/// Each joint's centre error (mm; for a hinge, off its true axis, since
/// where along the axis its centre lies is a convention) and worst axis
/// error (deg), lab values at the reference frame against the truth's.
fn lab_errors(model: &ModelJson, truth: &ModelJson) -> Vec<(JointId, f64, f64)> {
    let mut out = Vec::new();
    for (id, j) in &model.joints {
        let t = &truth.joints[id];
        let joint = JointId::from_id(id).unwrap();
        let d = Vector3::from(j.center) - Vector3::from(t.center);
        let f = Vector3::from(t.axes.flexion).normalize();
        let centre = if joint.dof() == 1 {
            (d - f * f.dot(&d)).norm()
        } else {
            d.norm()
        };
        let mut axis = angle_deg(&j.axes.flexion, &t.axes.flexion);
        if let (Some(a), Some(b)) = (j.axes.abduction, t.axes.abduction) {
            axis = axis.max(angle_deg(&a, &b));
        }
        out.push((joint, centre, axis));
    }
    out
}

#[test]
fn the_sparse_protocol_is_refused_by_the_hierarchical_calibration_and_served_by_the_chain() {
    let sim = trial(0.0, 0);
    let sparse = Protocol::from_toml(&sparse_toml(), "sparse.toml").unwrap();
    assert_eq!(sparse.all_labels().len(), 32);
    let e = calibrate(&sim.markers, &sparse, &CalibrationOptions::default()).unwrap_err();
    assert!(e.to_string().contains("--method chain"), "{e}");
    // Noise-free: exact for every joint (the 0.05 mm and 0.2 deg).
    let model = calibrate(&sim.markers, &sparse, &chain()).unwrap();
    assert_eq!(model.method, "chain");
    let info = model.chain.as_ref().unwrap();
    assert_eq!(info.start, "functional");
    assert!(info.rms_mm < 1e-3, "rms {}", info.rms_mm);
    let errors = lab_errors(&model, &sim.truth);
    assert_eq!(errors.len(), 16);
    for (j, c, a) in errors {
        assert!(c < 0.05 && a < 0.2, "{j}: {c} mm, {a} deg");
    }
}

#[test]
fn at_the_papers_settings_a_sparse_hand_stays_within_a_plain_fits_limits() {
    // 32 markers (two per proximal and middle phalanx, one per nail), on the
    // adult hand and on three varied subjects.
    let sparse = Protocol::from_toml(&sparse_toml(), "sparse.toml").unwrap();
    let mut sims: Vec<(String, SimTrial)> = (0..2)
        .map(|seed| (format!("adult, seed {seed}"), trial(1.0, seed)))
        .collect();
    for subject in 1..=3 {
        let opts = SimOptions {
            noise_mm: 1.0,
            artifact_mm: 1.0,
            seed: 1300 + subject,
            motion: HandMotion::coupled(subject),
            ..SimOptions::default()
        };
        let sim = simulate(
            &VirtualHand::subject(subject),
            &opts,
            &Protocol::paper42(Side::Right),
        )
        .unwrap();
        sims.push((format!("subject {subject}"), sim));
    }
    for (what, sim) in &sims {
        let model = calibrate(&sim.markers, &sparse, &chain()).unwrap();
        for (j, c, a) in lab_errors(&model, &sim.truth) {
            let (c_max, mut a_max) = plain_fit_limits(Class::of(j));
            if j == JointId::ThumbTm {
                // The calibration holds the TM's two axes at 90 degrees (the
                // default; --free-tm-angle frees it); the varied subjects'
                // true axes are 72-77 degrees apart (Hollister et al. 1992),
                // so no fit that holds them square can come nearer than that
                // misfit allows. The 42-marker calibrations, chain and esm,
                // were 8-16 degrees off on these three subjects.
                let t = &sim.truth.joints["thumb_tm"].axes;
                let gap = 90.0 - angle_deg(&t.flexion, &t.abduction.unwrap());
                a_max += gap.abs();
            }
            assert!(
                c <= c_max && a <= a_max,
                "{what} {j}: {c:.2} mm, {a:.2} deg (limits {c_max} mm, {a_max:.1} deg)"
            );
        }
    }
}

#[test]
fn a_hand_without_its_thumb_calibrates_and_names_the_joints_it_skips() {
    let sim = trial(0.0, 1);
    let mut toml = sparse_toml();
    for seg in ["thumb_mc", "thumb_pp", "thumb_dp"] {
        let start = toml.find(&format!("\n{seg} = ")).unwrap();
        let end = toml[start + 1..].find('\n').unwrap() + start + 1;
        toml.replace_range(start..end, "");
    }
    let p = Protocol::from_toml(&toml, "no-thumb.toml").unwrap();
    let model = calibrate(&sim.markers, &p, &chain()).unwrap();
    assert_eq!(model.joints.len(), 13);
    assert!(!model.joints.contains_key("thumb_tm"));
    assert!(
        model.warnings.iter().any(|w| w.contains("thumb_tm")),
        "{:?}",
        model.warnings
    );
    for (j, c, a) in lab_errors(&model, &sim.truth) {
        assert!(c < 0.05 && a < 0.2, "{j}: {c} mm, {a} deg");
    }
}

#[test]
fn a_ghost_sample_does_not_pull_the_chain() {
    // One sample of one marker 100 mm away (issue 14's ghost): Huber's loss
    // keeps it from moving the model, and the fit says it down-weighted it.
    let sim = trial(1.0, 3);
    let sparse = Protocol::from_toml(&sparse_toml(), "sparse.toml").unwrap();
    let clean = calibrate(&sim.markers, &sparse, &chain()).unwrap();
    let mut ghost = sim.markers.clone();
    let k = ghost.marker_index("D2_MP1").unwrap();
    let p = ghost.points[k][700].unwrap();
    ghost.points[k][700] = Some(p + Vector3::new(100.0, 0.0, 0.0));
    let pulled = calibrate(&ghost, &sparse, &chain()).unwrap();
    for id in ["index_mcp", "index_pip", "index_dip"] {
        let d = Vector3::from(pulled.joints[id].center) - Vector3::from(clean.joints[id].center);
        assert!(d.norm() < 0.1, "{id} moved {:.3} mm", d.norm());
    }
    assert!(pulled.chain.as_ref().unwrap().outliers >= 1);
    assert!(pulled.warnings.iter().any(|w| w.contains("down-weighted")));
}

#[test]
fn a_sparse_chain_models_segments_are_placed_in_every_frame() {
    // `segment_poses` (behind export-markers) places a two-marker phalanx by
    // inverse kinematics of the chain, where templates would need three.
    let sim = trial(0.0, 2);
    let sparse = Protocol::from_toml(&sparse_toml(), "sparse.toml").unwrap();
    let model = calibrate(&sim.markers, &sparse, &chain()).unwrap();
    let poses = handkin::pose::segment_poses(&model, &sim.markers).unwrap();
    let seg = handkin::model::SegmentId::Mp(handkin::model::Finger::Index);
    let track = &poses.lab_from_segment[&seg];
    assert_eq!(track.len(), sim.markers.n_frames());
    assert!(track.iter().all(Option::is_some));
    // Noise-free, each placed middle phalanx carries its model markers onto
    // the observed ones in every frame.
    let template = &model.segments["index_mp"].markers;
    for (label, at) in template {
        let k = sim.markers.marker_index(label).unwrap();
        for (f, pose) in track.iter().enumerate() {
            let placed = pose.unwrap() * nalgebra::Point3::from(*at);
            let d = (placed - sim.markers.points[k][f].unwrap()).norm();
            assert!(d < 1e-3, "{label} frame {f}: {d} mm");
        }
    }
}

/// ART's human-hand C3D (c3d.org sample 37): 61 points, four per digit
/// (ART's model joint positions, not skin markers), no forearm triad. It
/// lives outside the repository; `None` without it.
fn art_recording() -> Option<handkin_io::MarkerData> {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/c3dorg/sample_37/ART-Human_hands_real_no6dof.c3d");
    if !path.exists() {
        eprintln!("skipped: {} is absent", path.display());
        return None;
    }
    Some(handkin::trial::read(&path).unwrap())
}

/// A shipped protocol, by file name.
fn shipped(name: &str) -> Protocol {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../protocols")
        .join(name);
    Protocol::read(&path).unwrap()
}

/// ART's point at frame 0, by label (without the prefix).
fn art_point(data: &handkin_io::MarkerData, label: &str) -> Vector3<f64> {
    let k = data.marker_index(&format!("Human4:{label}")).unwrap();
    data.points[k][0].unwrap().coords
}

/// The distance from a point to a joint's flexion axis line, mm.
fn off_axis(model: &ModelJson, joint: &str, p: &Vector3<f64>) -> f64 {
    let j = &model.joints[joint];
    let (c, u) = (
        Vector3::from(j.center),
        Vector3::from(j.axes.flexion).normalize(),
    );
    let d = p - c;
    (d - u * u.dot(&d)).norm()
}

#[test]
fn both_art_hands_calibrate_with_their_thumbs_and_every_joint_is_placed_or_named() {
    let Some(data) = art_recording() else {
        return;
    };
    for (file, side, code) in [
        ("art-human-left.toml", Side::Left, "L"),
        ("art-human-right.toml", Side::Right, "R"),
    ] {
        let p = shipped(file);
        // The protocol the hierarchical calibration cannot serve goes through
        // the chain, and one joint the motion cannot place stops nothing.
        let model = calibrate(&data, &p, &chain()).unwrap();
        assert_eq!(model.side, side);
        // Every joint but the wrist (no forearm) is calibrated, each saying
        // what placed it; the wrist is named as left out.
        assert_eq!(model.joints.len(), 15, "{file}");
        assert!(
            model.warnings.iter().any(|w| w.contains("wrist")),
            "{file}: {:?}",
            model.warnings
        );
        // Every finger phalanx between its joint centres is 12-70 mm long.
        for f in ["index", "middle", "ring", "little"] {
            for (a, b) in [("mcp", "pip"), ("pip", "dip")] {
                let (ca, cb) = (
                    Vector3::from(model.joints[&format!("{f}_{a}")].center),
                    Vector3::from(model.joints[&format!("{f}_{b}")].center),
                );
                let l = (ca - cb).norm();
                assert!((12.0..=70.0).contains(&l), "{file} {f} {a}-{b}: {l} mm");
            }
        }
        // A digit's MCP flexion axis within 30 degrees of its PIP axis, or
        // the model says it is not; every joint says what placed it.
        placed_or_named(&model, file);
        // Flexion is flexion: measured from the bones in line, every finger's
        // PIP flexes (past 30 degrees in this trial) and never
        // hyperextends by more than 30 degrees, which no PIP can; a reversed
        // axis reads the mirror image (ART's left little PIP read -95..8
        // degrees when the axes' signs came from its joint points' offsets).
        let angles = measure(&model, &data).unwrap();
        for f in Finger::ALL {
            let s = angles.joint(JointId::Pip(f)).unwrap();
            let v: Vec<f64> = s.flexion_deg.iter().flatten().copied().collect();
            let (lo, hi) = v
                .iter()
                .fold((f64::MAX, f64::MIN), |(lo, hi), &x| (lo.min(x), hi.max(x)));
            assert!(
                lo > -30.0 && hi > 30.0,
                "{file} {f:?} PIP: {lo:.1} to {hi:.1} deg"
            );
        }
        if side == Side::Left {
            // ART's PIP and DIP points sit at its joints: the left hand's
            // centres lie within 6 mm of them (the right index's do not
            // yet; see DESIGN.md, "How does the chain start where a joint's
            // motion cannot place it").
            for (f, k) in [
                ("index", "IF"),
                ("middle", "MF"),
                ("ring", "RF"),
                ("little", "P"),
            ] {
                let (pip, dip) = if k == "P" {
                    ("PMI".to_string(), "POU".to_string())
                } else {
                    (format!("{k}M"), format!("{k}O"))
                };
                for (joint, label) in [("pip", pip), ("dip", dip)] {
                    let e = off_axis(
                        &model,
                        &format!("{f}_{joint}"),
                        &art_point(&data, &format!("{code}{label}")),
                    );
                    assert!(e < 6.0, "{file} {f}_{joint}: {e} mm from ART's {label}");
                }
            }
        }
    }
}

#[test]
fn a_hand_in_the_wrong_units_is_named_as_a_units_or_scale_problem() {
    let sim = trial(0.5, 3);
    for (factor, warned) in [(1.0, false), (1.5, false), (2.4, true), (10.0, true)] {
        let mut data = sim.markers.clone();
        for track in &mut data.points {
            for p in track.iter_mut().flatten() {
                p.coords *= factor;
            }
        }
        // Both methods check the hand's size.
        for opts in [CalibrationOptions::default(), chain()] {
            let opts = CalibrationOptions {
                bootstrap: 0,
                ..opts
            };
            let model = calibrate(&data, &Protocol::paper42(Side::Right), &opts).unwrap();
            let named = model
                .warnings
                .iter()
                .any(|w| w.starts_with("units or scale"));
            // Half as large again is no units factor: a hand too large, named so.
            let sized = model.warnings.iter().any(|w| w.starts_with("hand size"));
            assert_eq!(sized, factor == 1.5, "x{factor}: {:?}", model.warnings);
            assert_eq!(
                named, warned,
                "x{factor} {:?}: {:?}",
                opts.method, model.warnings
            );
        }
    }
}

/// What every real-hand calibration must show, right or wrong: every joint
/// says what placed it; every MCP flexion axis within 30 degrees of its PIP
/// axis, or warned about; every finger phalanx 12-70 mm, or named by the
/// scale check.
fn placed_or_named(model: &ModelJson, what: &str) {
    for (id, j) in &model.joints {
        let d = j.determined.as_deref();
        assert!(
            matches!(d, Some("data") | Some("prior")),
            "{what} {id}: {d:?}"
        );
    }
    for f in ["index", "middle", "ring", "little"] {
        // A finger the protocol leaves out has no joints to check.
        if !model.joints.contains_key(&format!("{f}_mcp")) {
            continue;
        }
        let (u, v) = (
            Vector3::from(model.joints[&format!("{f}_mcp")].axes.flexion),
            Vector3::from(model.joints[&format!("{f}_pip")].axes.flexion),
        );
        let deg = angle_deg(&u.into(), &v.into());
        let deg = deg.min(180.0 - deg);
        let warned = model
            .warnings
            .iter()
            .any(|w| w.starts_with(&format!("{f}_mcp flexion axis")));
        assert!(
            deg <= 30.0 || warned,
            "{what} {f}: MCP {deg} deg from PIP, unwarned"
        );
        assert!(deg > 30.0 || !warned, "{what} {f}: warned at {deg} deg");
        for (a, b, seg) in [("mcp", "pip", "pp"), ("pip", "dip", "mp")] {
            let (ca, cb) = (
                Vector3::from(model.joints[&format!("{f}_{a}")].center),
                Vector3::from(model.joints[&format!("{f}_{b}")].center),
            );
            let l = (ca - cb).norm();
            let named = model
                .warnings
                .iter()
                .any(|w| w.starts_with(&format!("{f}_{seg}: ")));
            assert!(
                (12.0..=70.0).contains(&l) || named,
                "{what} {f}_{seg}: {l} mm, unnamed"
            );
        }
    }
}

#[test]
fn the_glove_recording_calibrates_with_its_unmarked_phalanges_posed_through_the_chain() {
    // hand_embodiment's glove (Qualisys TSV): three dorsum markers, and per
    // digit one "middle" and one tip marker; the phalanges between carry
    // none. The 200-frame excerpt is in testdata; the whole recording is in
    // the shared data, where present.
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let p = shipped("glove-hand-embodiment.toml");
    let mut files = vec![root.join("testdata/hand_embodiment/recording_frames3001-3200.tsv")];
    let full = root.join("../shared/data/hand_embodiment/recording.tsv");
    if full.exists() {
        files.push(full);
    } else {
        eprintln!("skipped the whole recording: {} is absent", full.display());
    }
    for file in files {
        let data = handkin::trial::read(&file).unwrap();
        let model = calibrate(&data, &p, &chain()).unwrap();
        let what = file.display().to_string();
        // Every joint but the wrist (no forearm markers).
        assert_eq!(model.joints.len(), 15, "{what}");
        placed_or_named(&model, &what);
        // Where the markers barely move against a joint's parent, the joint
        // is the proportions' and one warning says so.
        assert!(
            model
                .warnings
                .iter()
                .any(|w| w.contains("determined: \"prior\"")),
            "{what}: {:?}",
            model.warnings
        );
        // The model file reads back as written (a segment with no markers
        // once gave its joint's functional frame NaNs, written as nulls that
        // no reader accepts), and measures the trial it came from.
        assert!(
            model.non_finite().is_empty(),
            "{what}: {:?}",
            model.non_finite()
        );
        let text = serde_json::to_string(&model).unwrap();
        let back: ModelJson = serde_json::from_str(&text).unwrap();
        let angles = measure(&back, &data).unwrap();
        assert!(
            angles.joint(JointId::Pip(Finger::Index)).is_some(),
            "{what}: no index PIP measured"
        );
    }
}

#[test]
fn biobuddys_arm_calibrates_its_wrist_and_names_the_finger_joints_one_marker_cannot_place() {
    // biobuddy's hip and knee trials (Qualisys, MIT licence; in the shared
    // data only, 2-4 MB each): a forearm cluster and the styloids, two
    // metacarpal-head markers and one fingertip. Their arm moves little.
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/biobuddy/functional_trials");
    if !dir.exists() {
        eprintln!("skipped: {} is absent", dir.display());
        return;
    }
    let p = shipped("biobuddy-right-arm.toml");
    for (file, wrist_by_data) in [("right_hip.c3d", true), ("right_knee.c3d", false)] {
        let data = handkin::trial::read(&dir.join(file)).unwrap();
        let model = calibrate(&data, &p, &chain()).unwrap();
        let ids: Vec<&str> = model.joints.keys().map(String::as_str).collect();
        assert_eq!(
            ids,
            ["middle_dip", "middle_mcp", "middle_pip", "wrist"],
            "{file}"
        );
        placed_or_named(&model, file);
        // One fingertip marker against the MCP's, PIP's and DIP's four
        // degrees of freedom: the MCP is the proportions', and one warning
        // says why.
        assert_eq!(
            model.joints["middle_mcp"].determined.as_deref(),
            Some("prior"),
            "{file}"
        );
        assert!(
            model
                .warnings
                .iter()
                .any(|w| w.contains("1 marker beyond it for the 4 degrees")),
            "{file}: {:?}",
            model.warnings
        );
        // The middle finger's flexion axes point one way.
        let f = |j: &str| Vector3::from(model.joints[j].axes.flexion);
        assert!(f("middle_pip").dot(&f("middle_dip")) > 0.0, "{file}");
        // The wrist: where its motion places it, within 30 mm of the
        // styloids' midpoint (ISB's wrist centre, Wu et al. 2005; the markers
        // sit on the skin, 70 mm apart). The knee trial's wrist moves 4
        // degrees: the proportions place it, and the model says so.
        let wrist = &model.joints["wrist"];
        if wrist_by_data {
            assert_eq!(wrist.determined.as_deref(), Some("data"), "{file}");
            let mid = |a: &str, b: &str| {
                let at = |l: &str| {
                    data.points[data.marker_index(l).unwrap()][0]
                        .unwrap()
                        .coords
                };
                (at(a) + at(b)) / 2.0
            };
            let e = (Vector3::from(wrist.center) - mid("RUS", "RRS")).norm();
            assert!(
                e < 30.0,
                "{file}: the wrist is {e:.1} mm from the styloids' midpoint"
            );
        } else {
            assert_eq!(wrist.determined.as_deref(), Some("prior"), "{file}");
        }
    }
}

#[test]
fn a_forearm_with_two_markers_hangs_from_the_dorsum_and_gives_the_wrist() {
    // The forearm's two styloid markers only (RSP, USP): too few for the
    // chain's root, so the dorsum is the root and the forearm hangs from it
    // by the wrist. One marker (WRS) places the wrist's centre but not its
    // axes, and the model says so.
    let sim = trial(1.0, 4);
    let with = |forearm: &str| {
        let toml = DEFAULT_TOML.replace(
            "forearm = [\"RSP\", \"USP\", \"WRS\"]",
            &format!("forearm = {forearm}"),
        );
        assert_ne!(
            toml, DEFAULT_TOML,
            "the default protocol's forearm line moved"
        );
        Protocol::from_toml(&toml, "forearm.toml").unwrap()
    };
    let opts = CalibrationOptions {
        zero: ZeroRule::Frame(0),
        ..chain()
    };
    let two = calibrate(&sim.markers, &with("[\"RSP\", \"USP\"]"), &opts).unwrap();
    let wrist = &two.joints["wrist"];
    assert_eq!(wrist.determined.as_deref(), Some("data"));
    assert_eq!(
        (wrist.parent.as_str(), wrist.child.as_str()),
        ("forearm", "dorsum")
    );
    let (c_max, a_max) = plain_fit_limits(Class::Wrist);
    for (j, c, a) in lab_errors(&two, &sim.truth) {
        let (c_lim, a_lim) = plain_fit_limits(Class::of(j));
        assert!(c <= c_lim && a <= a_lim, "{j}: {c:.2} mm, {a:.2} deg");
        if j == JointId::Wrist {
            assert!(c <= c_max && a <= a_max, "wrist: {c:.2} mm, {a:.2} deg");
        }
    }
    // The wrist's angles, measured through the chain, are the hand's against
    // the forearm: their signs and order as the truth's (abduction fixed in
    // the forearm), within 2 degrees RMS.
    let angles = measure(&two, &sim.markers).unwrap();
    let s = angles.joint(JointId::Wrist).unwrap();
    let t = sim
        .true_angles
        .iter()
        .find(|t| t.joint == JointId::Wrist)
        .unwrap();
    for (got, want, dof) in [
        (&s.flexion_deg, &t.flexion_deg, "flexion"),
        (
            s.abduction_deg.as_ref().unwrap(),
            t.abduction_deg.as_ref().unwrap(),
            "abduction",
        ),
    ] {
        let d: Vec<f64> = got
            .iter()
            .zip(want)
            .filter_map(|(g, w)| g.map(|g| g - w))
            .collect();
        assert_eq!(d.len(), want.len(), "{dof}: frames without an angle");
        let rms = (d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64).sqrt();
        assert!(rms < 2.0, "wrist {dof}: {rms:.2} deg RMS");
    }
    let one = calibrate(&sim.markers, &with("[\"WRS\"]"), &opts).unwrap();
    assert_eq!(one.joints["wrist"].determined.as_deref(), Some("prior"));
    assert!(
        one.warnings
            .iter()
            .any(|w| w.contains("wrist (") && w.contains("places its centre but not its axes")),
        "{:?}",
        one.warnings
    );
}

#[test]
fn the_chain_writes_the_same_bits_on_1_2_and_8_threads() {
    // Every sum over frames runs in fixed chunks added in order, so the
    // model file does not depend on how rayon shares out the work.
    let sim = trial(1.0, 6);
    let sparse = Protocol::from_toml(&sparse_toml(), "sparse.toml").unwrap();
    for protocol in [Protocol::paper42(Side::Right), sparse] {
        let files: Vec<String> = [1, 2, 8]
            .iter()
            .map(|&n| {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(n)
                    .build()
                    .unwrap();
                let model = pool.install(|| calibrate(&sim.markers, &protocol, &chain()).unwrap());
                serde_json::to_string_pretty(&model).unwrap()
            })
            .collect();
        assert!(
            files[0] == files[1] && files[1] == files[2],
            "{}: the model differs between 1, 2 and 8 threads",
            protocol.name
        );
    }
}
