//! C3D reader tests: the copies in testdata/, every C3D under shared/data
//! (skipped with a message when that folder is absent), and a differential
//! test against the `c3dio` crate.

use std::path::{Path, PathBuf};

use handkin_io::{ErrorKind, FileFormat, MarkerData, Units, parse_c3d, read_c3d, read_markers};
use nalgebra::Point3;

fn testdata(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../testdata")
        .join(rel)
}

/// The shared data folder, or `None` (after saying why) when it is absent.
fn shared(rel: &str) -> Option<PathBuf> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data")
        .join(rel);
    if path.exists() {
        Some(path)
    } else {
        eprintln!(
            "skipping: {} is absent (the shared data folder is not next to the repository)",
            path.display()
        );
        None
    }
}

fn read(path: &Path) -> MarkerData {
    read_c3d(path).unwrap_or_else(|e| panic!("{e}"))
}

fn assert_rectangular(data: &MarkerData) {
    assert_eq!(data.points.len(), data.labels.len());
    for t in &data.points {
        assert_eq!(t.len(), data.n_frames());
    }
}

fn assert_point(p: Option<Point3<f64>>, expected: [f64; 3], tol: f64) {
    let p = p.expect("sample should be present");
    for (got, want) in [p.x, p.y, p.z].into_iter().zip(expected) {
        assert!(
            (got - want).abs() <= tol,
            "got {p:?}, expected {expected:?} (±{tol})"
        );
    }
}

fn count_missing(data: &MarkerData) -> usize {
    data.points.iter().flatten().filter(|p| p.is_none()).count()
}

/// Asserts that every coordinate of `a` and `b` agrees within `rel` of its
/// size (plus 1e-9 mm), the missing samples being the same.
fn assert_close_relative(a: &MarkerData, b: &MarkerData, rel: f64) {
    assert_eq!(a.n_frames(), b.n_frames());
    for (ta, tb) in a.points.iter().zip(&b.points) {
        for (pa, pb) in ta.iter().zip(tb) {
            assert_eq!(pa.is_some(), pb.is_some());
            if let (Some(pa), Some(pb)) = (pa, pb) {
                for (x, y) in pa.iter().zip(pb.iter()) {
                    assert!((x - y).abs() <= rel * x.abs() + 1e-9, "{x} vs {y}");
                }
            }
        }
    }
}

/// The largest coordinate difference between two reads of the same data,
/// asserting that they have the same shape and the same missing samples.
fn max_difference(a: &MarkerData, b: &MarkerData) -> f64 {
    assert_eq!(a.labels, b.labels);
    assert_eq!(a.n_frames(), b.n_frames());
    assert_eq!(a.rate_hz, b.rate_hz);
    assert_eq!(a.first_frame, b.first_frame);
    let mut worst = 0.0_f64;
    for (m, (ta, tb)) in a.points.iter().zip(&b.points).enumerate() {
        for (f, (pa, pb)) in ta.iter().zip(tb).enumerate() {
            match (pa, pb) {
                (Some(pa), Some(pb)) => worst = worst.max((pa - pb).amax()),
                (None, None) => {}
                _ => panic!(
                    "{} vs {}: marker {m} frame {f}: {pa:?} vs {pb:?}",
                    a.source, b.source
                ),
            }
        }
    }
    worst
}

// ------------------------------------------------------------ Sample01

const SAMPLE01: [&str; 6] = [
    "Eb015pi.c3d",
    "Eb015pr.c3d",
    "Eb015vi.c3d",
    "Eb015vr.c3d",
    "Eb015si.c3d",
    "Eb015sr.c3d",
];

#[test]
fn sample01_every_encoding_gives_btk_values() {
    for name in SAMPLE01 {
        let d = read(&testdata(&format!("c3dorg/sample_01/{name}")));
        assert_rectangular(&d);
        assert_eq!(d.format, FileFormat::C3d);
        assert_eq!(d.n_markers(), 26, "{name}");
        assert_eq!(d.n_frames(), 450, "{name}");
        assert_eq!(d.rate_hz, 50.0, "{name}");
        assert_eq!(d.first_frame, 1, "{name}");
        assert_eq!(d.declared_units, Units::Millimetres);
        assert_eq!(d.labels[0], "RFT1");
        assert_eq!(d.labels[25], "pv4");
        // BTK: point 0 frame 8 x; point 17 frame 16; f0p0 measured.
        assert!(
            (d.trajectory(0)[8].unwrap().x - 250.4166).abs() < 1e-4,
            "{name}"
        );
        assert_point(d.trajectory(17)[16], [285.0, 222.4166, 564.4166], 1e-4);
        assert_point(d.trajectory(0)[0], [248.5833, 226.8333, 37.4167], 1e-4);
        assert!(d.warnings.is_empty(), "{name}: {:?}", d.warnings);
    }
}

#[test]
fn sample01_encodings_read_identically() {
    let read01 = |n: &str| read(&testdata(&format!("c3dorg/sample_01/{n}")));
    let pi = read01("Eb015pi.c3d");
    let pr = read01("Eb015pr.c3d");
    // The same storage type gives bit-identical values on every processor.
    for n in ["Eb015vi.c3d", "Eb015si.c3d"] {
        assert_eq!(max_difference(&pi, &read01(n)), 0.0, "{n}");
    }
    for n in ["Eb015vr.c3d", "Eb015sr.c3d"] {
        assert_eq!(max_difference(&pr, &read01(n)), 0.0, "{n}");
    }
    // Integer and float storage agree to float precision (the float files
    // hold the scaled integers rounded to single precision).
    assert_close_relative(&pi, &pr, 1e-7);
    assert_eq!(count_missing(&pi), 226);
}

// ------------------------------------------------------------ Sample02

const SAMPLE02: [&str; 6] = [
    "pc_int.c3d",
    "pc_real.c3d",
    "dec_int.c3d",
    "dec_real.c3d",
    "sgi_int.c3d",
    "sgi_real.c3d",
];

#[test]
fn sample02_every_encoding_gives_btk_values() {
    for name in SAMPLE02 {
        let d = read(&testdata(&format!("c3dorg/sample_02/{name}")));
        assert_rectangular(&d);
        assert_eq!(d.n_markers(), 36, "{name}");
        assert_eq!(d.n_frames(), 89, "{name}");
        assert_eq!(d.rate_hz, 50.0, "{name}");
        assert_eq!(d.labels[3], "RSK1", "{name}");
        // BTK: y = 523.5606 in pc_int and sgi_int, 523.8418 elsewhere.
        let y = if name == "pc_int.c3d" || name == "sgi_int.c3d" {
            523.5606
        } else {
            523.8418
        };
        assert_point(d.trajectory(3)[16], [384.0944, y, 311.2683], 1e-4);
        // The SGI files store POINT:LABELS's next-entry offset in the wrong
        // byte order; the reader steps over it and says so.
        let sgi = name.starts_with("sgi");
        assert_eq!(
            d.warnings
                .iter()
                .any(|w| w.contains("next-entry offset (16129)")),
            sgi,
            "{name}: {:?}",
            d.warnings
        );
        assert_eq!(
            d.warnings.len(),
            usize::from(sgi),
            "{name}: {:?}",
            d.warnings
        );
    }
}

#[test]
fn sample02_encodings_agree_but_for_one_scale_unit() {
    let read02 = |n: &str| read(&testdata(&format!("c3dorg/sample_02/{n}")));
    let pc_int = read02("pc_int.c3d");
    let pc_real = read02("pc_real.c3d");
    // Processors agree exactly within each group of files written alike.
    assert_eq!(max_difference(&pc_int, &read02("sgi_int.c3d")), 0.0);
    assert_eq!(max_difference(&pc_real, &read02("sgi_real.c3d")), 0.0);
    assert_eq!(max_difference(&pc_real, &read02("dec_real.c3d")), 0.0);
    let dec_int = read02("dec_int.c3d");
    assert_close_relative(&pc_real, &dec_int, 1e-7);
    // pc_int (and sgi_int) differ from the other four by exactly one
    // POINT:SCALE unit (0.281182 mm) in 59 coordinates, and agree to the
    // bit elsewhere.
    let scale = 0.281_181_871_891_021_73;
    let mut one_unit = 0;
    for (ta, tb) in pc_int.points.iter().zip(&dec_int.points) {
        for (a, b) in ta.iter().zip(tb) {
            let (Some(a), Some(b)) = (a, b) else {
                assert_eq!(a.is_some(), b.is_some());
                continue;
            };
            for d in (a - b).iter() {
                if *d != 0.0 {
                    assert!((d.abs() - scale).abs() < 1e-4, "difference {d}");
                    one_unit += 1;
                }
            }
        }
    }
    assert_eq!(one_unit, 59);
}

// ------------------------------------------------------------ quirky files in testdata

#[test]
fn dance_parameters_outrun_their_block_count() {
    let d = read(&testdata("c3dorg/sample_13/Dance.c3d"));
    assert_rectangular(&d);
    assert_eq!(d.n_markers(), 40);
    assert_eq!(d.n_frames(), 499); // the header's 1..499, not POINT:FRAMES 500
    assert!((d.rate_hz - 65.0533).abs() < 1e-4);
    assert_eq!(d.labels[0], "Channel101");
    let w = d.warnings.join("\n");
    assert!(w.contains("declares 3 blocks"), "{w}");
    assert!(w.contains("POINT:DATA_START says block 0"), "{w}");
    assert!(w.contains("POINT:FRAMES says 500"), "{w}");
}

#[test]
fn simi_basketball_every_sample_invalid() {
    let d = read(&testdata("c3dorg/sample_16/basketball.c3d"));
    assert_eq!(d.n_markers(), 22);
    assert_eq!(d.n_frames(), 34);
    assert!((d.rate_hz - 25.0).abs() < 1e-5);
    assert_eq!(d.labels[0], "2000");
    assert_eq!(count_missing(&d), 22 * 34);
    let w = d.warnings.join("\n");
    assert!(w.contains("no POINT:UNITS"), "{w}");
    assert!(w.contains("every sample is flagged invalid"), "{w}");
}

#[test]
fn bad_parameter_section_is_a_documented_partial_read() {
    let path = testdata("c3dorg/sample_18/bad_parameter_section.c3d");
    let d = read(&path);
    assert_rectangular(&d);
    assert_eq!(d.n_markers(), 45);
    assert_eq!(d.n_frames(), 332);
    assert_eq!(d.rate_hz, 120.0);
    assert_eq!(d.labels[44], "P45");
    assert_eq!(d.warnings.len(), 1, "{:?}", d.warnings);
    assert!(
        d.warnings[0].contains("cut inside the entry at byte 5564"),
        "{:?}",
        d.warnings
    );
}

#[test]
fn macsample_header_scale_wins() {
    let d = read(&testdata("c3dorg/sample_06/MACsample.c3d"));
    assert_eq!(d.n_markers(), 33);
    assert_eq!(d.n_frames(), 180);
    assert_eq!(d.rate_hz, 60.0);
    assert_eq!(d.declared_units, Units::Millimetres); // "mm\0\0"
    // With the header's scale the shoulder-hip distance is a person's.
    let (sho, hip) = (d.trajectory(0)[16].unwrap(), d.trajectory(1)[16].unwrap());
    let dist = (sho - hip).norm();
    assert!((dist - 469.2).abs() < 0.5, "{dist}");
    assert!(sho.z > 1400.0 && sho.z < 1600.0, "{sho:?}");
    let w = d.warnings.join("\n");
    assert!(w.contains("POINT:SCALE (0.0215"), "{w}");
    assert!(w.contains("\"RTHI\" appears 3 times"), "{w}");
}

#[test]
fn kyowadengyo_header_point_count_wins() {
    let d = read(&testdata("c3dorg/sample_27/kyowadengyo.c3d"));
    assert_rectangular(&d);
    assert_eq!(d.n_markers(), 11);
    assert_eq!(d.first_frame, 33);
    assert_eq!(d.n_frames(), 152);
    assert_eq!(d.labels[10], "RMT5");
    assert!(
        d.warnings[0].contains("POINT:USED says 12"),
        "{:?}",
        d.warnings
    );
}

#[test]
fn other_small_files() {
    let d = read(&testdata("c3dorg/sample_26/Capture0004.c3d"));
    assert_eq!((d.n_markers(), d.n_frames(), d.first_frame), (18, 453, 389));
    assert_eq!(d.rate_hz, 240.0);
    assert_eq!(d.labels[0], "r_shoulder");
    // QTM (2005) fills gaps with (0, 0, 0) and a non-negative residual.
    assert_eq!(
        d.warnings,
        ["60 samples at exactly (0, 0, 0) were read as missing"]
    );
    assert_eq!(count_missing(&d), 60);

    let d = read(&testdata("c3dorg/sample_30/admarche2.c3d"));
    assert_eq!((d.n_markers(), d.n_frames(), d.first_frame), (17, 159, 65));
    assert_eq!(d.software.as_deref(), Some("Saga-3RT 1.4.1 (Biogesta)"));

    let d = read(&testdata("biobuddy/static.c3d"));
    assert_rectangular(&d);
    assert_eq!(
        (d.n_markers(), d.n_frames(), d.first_frame),
        (49, 138, 1164)
    );
    assert_eq!(d.rate_hz, 100.0);
    let expected = "HV OCC LTEMP RTEMP SEL C7 T10 SUP STR LA LLHE LMHE LUS LRS LHMH5 LHMH2 LFT3 \
                    RA RLHE RMHE RUS RRS RHMH5 RHMH2 RFT3 LPSIS RPSIS LASIS RASIS LGT LLFE LMFE \
                    LLM LSPH LCAL LMFH5 LMFH1 LTT2 RGT RLFE RMFE RLM RSPH RCAL RMFH5 RMFH1 RTT2 \
                    LATT RATT";
    assert_eq!(d.labels, expected.split_whitespace().collect::<Vec<_>>());
    assert_point(d.trajectory(0)[0], [627.7212, 503.8556, 1724.2487], 1e-4);
    // biobuddy's HV x values in metres.
    assert!((d.trajectory(0)[1].unwrap().x - 627.631_47).abs() < 1e-3);
    assert!((d.trajectory(0)[2].unwrap().x - 627.595_15).abs() < 1e-3);
    assert_eq!(count_missing(&d), 0);
    assert!(d.warnings.is_empty(), "{:?}", d.warnings);

    // The TRC copy of the same trial, in metres, agrees to 5 decimals.
    let trc = handkin_io::read_trc(&testdata("biobuddy/static.trc")).unwrap();
    let p = trc.trajectory(0)[0].unwrap();
    assert!((p - d.trajectory(0)[0].unwrap()).amax() < 0.01);
}

#[test]
fn read_markers_dispatches_c3d() {
    let d = read_markers(&testdata("c3dorg/sample_30/admarche2.c3d")).unwrap();
    assert_eq!(d.format, FileFormat::C3d);
    let e = read_markers(&testdata("does/not/exist.C3D")).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Io);
    assert!(e.to_string().contains("exist.C3D"), "{e}");
}

// ------------------------------------------------------------ files under shared/data

#[test]
fn vicon_checksum_and_values() {
    let Some(path) = shared("ezc3d-testFiles/Vicon.c3d") else {
        return;
    };
    let d = read(&path);
    assert_rectangular(&d);
    assert_eq!(d.n_markers(), 51);
    assert_eq!(d.n_frames(), 580);
    assert_eq!(d.rate_hz, 100.0);
    assert_eq!(d.first_frame, 1);
    assert_eq!(d.labels[0], "boite:gauche_ext");
    assert_eq!(d.labels[8], "Daphnee:ASISr");
    assert_eq!(d.software.as_deref(), Some("Vicon Nexus 2.4.0.91647h"));
    assert_eq!(d.trajectory(0)[0].unwrap().x, 44.162_788_391_113_28);
    // ezc3d: 99.682586669921875 and 42506014.918278672 (as f64 literals below).
    assert_eq!(d.trajectory(50)[579].unwrap().z, 99.682_586_669_921_88);
    let mut sum = 0.0;
    let mut valid = 0;
    for p in d.points.iter().flatten().flatten() {
        sum += p.x + p.y + p.z;
        valid += 1;
    }
    assert_eq!(valid, 29275);
    assert!((sum - 42_506_014.918_278_67).abs() < 1e-6, "{sum}");
    assert!(d.warnings.is_empty(), "{:?}", d.warnings);
}

#[test]
fn optotrak_truncated_is_a_partial_read() {
    let Some(path) = shared("ezc3d-testFiles/Optotrak.c3d") else {
        return;
    };
    let d = read(&path);
    assert_rectangular(&d);
    assert_eq!(d.n_markers(), 54);
    assert_eq!(d.n_frames(), 29);
    assert_eq!(d.rate_hz, 30.0);
    assert_eq!(d.labels[53], "Marker_54");
    assert_point(d.trajectory(0)[0], [326.3138, 328.6311, -366.1706], 1e-4);
    assert_eq!(count_missing(&d), 59);
    assert_eq!(d.warnings.len(), 1, "{:?}", d.warnings);
    assert!(d.warnings[0].contains("29 complete frames of the 1149"));
}

#[test]
fn phasespace_header_only() {
    let Some(path) = shared("c3dorg/sample_20/phasespace_sample.c3d") else {
        return;
    };
    let d = read(&path);
    assert_rectangular(&d);
    assert_eq!((d.n_markers(), d.n_frames()), (40, 701));
    assert_eq!(d.rate_hz, 30.0);
    assert_eq!(d.labels[0], "Marker1");
    assert_eq!(d.labels[39], "Marker40");
    assert_eq!(d.declared_units, Units::Millimetres);
    assert_eq!(d.warnings.len(), 1, "{:?}", d.warnings);
    assert!(d.warnings[0].contains("no parameters"));
}

#[test]
fn sample08_pointer_variants_equal_eb015pi() {
    let pi = read(&testdata("c3dorg/sample_01/Eb015pi.c3d"));
    for name in ["TESTAPI.c3d", "TESTBPI.c3d", "TESTCPI.c3d", "TESTDPI.c3d"] {
        let Some(path) = shared(&format!("c3dorg/sample_08/{name}")) else {
            return;
        };
        let d = read(&path);
        let mut pi = pi.clone();
        pi.source.clone_from(&d.source);
        assert_eq!(max_difference(&pi, &d), 0.0, "{name}");
        assert!(d.warnings.is_empty(), "{name}: {:?}", d.warnings);
    }
}

/// Expected shape of every other C3D under shared/data:
/// (path, markers, frames, rate, first frame, units, first label).
const SHARED: &[(&str, usize, usize, f64, i64, Units, &str)] = &[
    (
        "biobuddy/functional_trials/right_hip.c3d",
        73,
        1690,
        100.0,
        18,
        Units::Millimetres,
        "HV",
    ),
    (
        "biobuddy/functional_trials/right_knee.c3d",
        73,
        922,
        100.0,
        100,
        Units::Millimetres,
        "HV",
    ),
    (
        "c3dorg/sample_00/Codamotion/codamotion_gaitwands_19970212.c3d",
        24,
        512,
        200.0,
        1,
        Units::Millimetres,
        "L.Sac.Wand",
    ),
    (
        "c3dorg/sample_00/Motion Analysis Corporation/Walk1.c3d",
        49,
        151,
        60.0,
        1,
        Units::Millimetres,
        "THEA",
    ),
    (
        "c3dorg/sample_00/NexGen Ergonomics/test1.c3d",
        40,
        721,
        128.0,
        1,
        Units::Metres,
        "C7",
    ),
    (
        "c3dorg/sample_03/gait-pig-nz.c3d",
        85,
        301,
        120.0,
        300,
        Units::Millimetres,
        "RKNE",
    ),
    (
        "c3dorg/sample_07/16bitanalog.c3d",
        27,
        237,
        60.0,
        1,
        Units::Millimetres,
        "SACR",
    ),
    (
        "c3dorg/sample_22/BKINtechnologies.c3d",
        2,
        5065,
        1000.0,
        1,
        Units::Metres,
        "Right_Hand",
    ),
    (
        "c3dorg/sample_33/bigparlove.c3d",
        205,
        323,
        200.0,
        1,
        Units::Millimetres,
        "Sacr",
    ),
    (
        "c3dorg/sample_34/Basketball.c3d",
        64,
        774,
        120.0,
        1,
        Units::Millimetres,
        "pHipOrigin",
    ),
    (
        "c3dorg/sample_37/ART-Human_hands_real_no6dof.c3d",
        61,
        969,
        60.0,
        1,
        Units::Millimetres,
        "Human4:PELV",
    ),
];

#[test]
fn every_shared_c3d_reads_with_expected_shape() {
    for &(rel, markers, frames, rate, first, units, label) in SHARED {
        let Some(path) = shared(rel) else {
            return;
        };
        let d = read(&path);
        assert_rectangular(&d);
        assert_eq!(d.n_markers(), markers, "{rel}");
        assert_eq!(d.n_frames(), frames, "{rel}");
        assert_eq!(d.rate_hz, rate, "{rel}");
        assert_eq!(d.first_frame, first, "{rel}");
        assert_eq!(d.declared_units, units, "{rel}");
        assert_eq!(d.labels[0], label, "{rel}");
    }
}

#[test]
fn shared_file_details() {
    let Some(dir) = shared("c3dorg") else {
        return;
    };
    // 16bitanalog: every point (0, 0, 0) with the residual 65535.0.
    let d = read(&dir.join("sample_07/16bitanalog.c3d"));
    assert_eq!(count_missing(&d), 27 * 237);
    assert!(d.warnings[0].starts_with("6399 samples at exactly (0, 0, 0)"));
    // Xsens: no POINT:RATE, coordinates up to 15 m.
    let d = read(&dir.join("sample_34/Basketball.c3d"));
    assert!(
        d.warnings[0].contains("no usable POINT:RATE"),
        "{:?}",
        d.warnings
    );
    assert_eq!(
        d.software.as_deref(),
        Some("MVN Studio C3D Exporter 3.0 (Xsens Technologies B.V.)")
    );
    // bigparlove: DATA_START 188 read unsigned; zero points with zero residual.
    let d = read(&dir.join("sample_33/bigparlove.c3d"));
    assert_eq!(d.software.as_deref(), Some("Vicon Nexus 1.6.1.57351"));
    assert!(
        d.warnings
            .iter()
            .any(|w| w.starts_with("646 samples at exactly (0, 0, 0)")),
        "{:?}",
        d.warnings
    );
    // ART hand data: no invalid samples, subject prefixes.
    let d = read(&dir.join("sample_37/ART-Human_hands_real_no6dof.c3d"));
    assert_eq!(count_missing(&d), 0);
    assert!(d.marker_index("LIFT").is_some());
    // BKIN: 2-D data in metres, z = 0 but present.
    let d = read(&dir.join("sample_22/BKINtechnologies.c3d"));
    assert_eq!(d.labels, ["Right_Hand", "Left_Hand"]);
    assert_eq!(count_missing(&d), 0);
    assert_eq!(d.trajectory(0)[0].unwrap().z, 0.0);
    // NexGen: metres converted to millimetres.
    let d = read(&dir.join("sample_00/NexGen Ergonomics/test1.c3d"));
    let p = d.trajectory(1)[0].unwrap();
    assert!(p.y > 1000.0 && p.y < 2000.0, "{p:?}");
}

// ------------------------------------------------------------ differential test against c3dio

/// Every C3D under shared/data and testdata.
fn all_c3d_files() -> Vec<PathBuf> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        for entry in entries.flatten() {
            let path = entry.path();
            let corpus = path.ends_with("malformed") || path.ends_with("fuzz");
            if path.is_dir() && !corpus {
                walk(&path, out);
            } else if path
                .extension()
                .is_some_and(|e| e.eq_ignore_ascii_case("c3d"))
            {
                out.push(path);
            }
        }
    }
    let mut out = Vec::new();
    walk(&testdata(""), &mut out);
    if let Some(dir) = shared("") {
        walk(&dir, &mut out);
    }
    out.sort();
    out
}

/// Files where c3dio's notion of a valid sample differs from this reader's,
/// with the counts (ours missing but c3dio valid, ours present but c3dio
/// invalid). c3dio keeps only the low byte of the residual word, read as a
/// signed byte, so
///
/// * a word with the sign bit set and a low byte under 128 looks valid to it
///   (Codamotion writes the invalid flag as the float -32768.0, the word
///   0x8000, low byte 0);
/// * a valid word whose residual byte is 128 or more looks invalid to it
///   (Vicon PlugInGait's gait-pig-nz.c3d has words such as 0x07F4: camera
///   mask 7, residual 244 units);
/// * a float residual too large for 16 bits saturates to 32767, low byte
///   0xFF, so -1 (Biogesta writes 1.7e38 for its good samples).
const KNOWN_VALIDITY_DIFFERENCES: &[(&str, usize, usize)] = &[
    ("codamotion_gaitwands_19970212.c3d", 85, 0),
    ("gait-pig-nz.c3d", 0, 3913),
    ("admarche2.c3d", 0, 2649),
];

#[test]
fn differential_against_c3dio() {
    let mut compared = 0;
    let mut rejected = Vec::new();
    for path in all_c3d_files() {
        let ours = read(&path);
        let theirs = std::panic::catch_unwind(|| {
            c3dio::C3d::load_path(path.clone()).map_err(|e| format!("{e:?}"))
        });
        let theirs = match theirs {
            Ok(Ok(c)) => c,
            Ok(Err(e)) => {
                rejected.push(format!("{}: {e}", path.display()));
                continue;
            }
            Err(_) => {
                rejected.push(format!("{}: c3dio panicked", path.display()));
                continue;
            }
        };
        let grid = &theirs.points.points;
        if grid.cols() == 0 {
            // Without POINT:USED (PhaseSpace's header-only file) c3dio reads
            // no points at all.
            rejected.push(format!("{}: c3dio read no points", path.display()));
            continue;
        }
        assert_eq!(grid.cols(), ours.n_markers(), "{}", path.display());
        // c3dio takes POINT:FRAMES over the header; compare the frames both have.
        let frames = grid.rows().min(ours.n_frames());
        let factor = ours.declared_units.to_mm_factor();
        let mut only_theirs = 0;
        let mut only_ours = 0;
        for m in 0..ours.n_markers() {
            for f in 0..frames {
                let theirs = grid[(f, m)];
                let [x, y, z] = theirs.point.map(f64::from);
                let valid = theirs.residual >= 0.0
                    && !(x == 0.0 && y == 0.0 && z == 0.0)
                    && x.is_finite()
                    && y.is_finite()
                    && z.is_finite();
                match ours.trajectory(m)[f] {
                    Some(p) => {
                        for (a, b) in [p.x, p.y, p.z].into_iter().zip([x, y, z]) {
                            let b = b * factor;
                            assert!(
                                (a - b).abs() <= 1e-6 + 1e-6 * b.abs(),
                                "{}: marker {m} frame {f}: {a} vs c3dio {b}",
                                path.display()
                            );
                        }
                        if !valid {
                            only_ours += 1;
                        }
                    }
                    None => {
                        if valid {
                            only_theirs += 1;
                        }
                    }
                }
            }
        }
        let name = path.file_name().unwrap_or_default().to_string_lossy();
        let allowed = KNOWN_VALIDITY_DIFFERENCES
            .iter()
            .find(|(n, _, _)| *n == name)
            .map_or((0, 0), |&(_, a, b)| (a, b));
        assert_eq!(
            (only_theirs, only_ours),
            allowed,
            "{}: samples valid for one reader and not the other",
            path.display()
        );
        compared += 1;
    }
    eprintln!(
        "compared {compared} files with c3dio; it rejected {}:\n  {}",
        rejected.len(),
        rejected.join("\n  ")
    );
    // testdata/ alone gives 15 files c3dio reads; the shared data folder, when
    // it is next to the repository, at least 5 more.
    let needed = if shared_present() { 20 } else { 15 };
    assert!(
        compared >= needed,
        "compared only {compared} files (at least {needed} expected)"
    );
}

/// Whether the shared data folder is next to the repository (no message).
fn shared_present() -> bool {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data")
        .exists()
}

// ------------------------------------------------------------ synthetic files

/// A C3D file with `points` points of float data in `frames` frames, Intel,
/// with POINT:LABELS split over LABELS and LABELS2.
fn synthetic(points: u16, frames: u16) -> Vec<u8> {
    let mut params: Vec<u8> = vec![1, 0x50, 0, 0x54];
    let group = |params: &mut Vec<u8>, id: i8, name: &str| {
        params.push(name.len() as u8);
        params.push(id as u8);
        params.extend(name.as_bytes());
        params.extend(3i16.to_le_bytes());
        params.push(0);
    };
    let labels = |params: &mut Vec<u8>, name: &str, range: std::ops::Range<u16>| {
        params.push(name.len() as u8);
        params.push(1);
        params.extend(name.as_bytes());
        let count = range.len();
        // From the offset field: itself, type, dimension count, two
        // dimensions, the data, the description length.
        let size = 2 + 1 + 1 + 2 + 4 * count + 1;
        params.extend((size as i16).to_le_bytes());
        params.extend([0xff, 2, 4, count as u8]);
        for i in range {
            params.extend(format!("{:<4}", format!("P{i}")).as_bytes());
        }
        params.push(0);
    };
    group(&mut params, -1, "POINT");
    // POINT:RATE (float 60) and POINT:UNITS ("mm").
    params.extend([4, 1]);
    params.extend(b"RATE");
    params.extend(9i16.to_le_bytes());
    params.extend([4, 0]);
    params.extend(60.0f32.to_le_bytes());
    params.push(0);
    params.extend([5, 1]);
    params.extend(b"UNITS");
    params.extend(8i16.to_le_bytes());
    params.extend([0xff, 1, 2]);
    params.extend(b"mm");
    params.push(0);
    labels(&mut params, "LABELS", 0..points.min(255));
    if points > 255 {
        labels(&mut params, "LABELS2", 255..points);
    }
    params.extend([0, 0]);
    let blocks = params.len().div_ceil(512);
    params[2] = blocks as u8;
    params.resize(blocks * 512, 0);

    let mut file = vec![0u8; 512];
    file[0] = 2;
    file[1] = 0x50;
    file[2..4].copy_from_slice(&points.to_le_bytes());
    file[6..8].copy_from_slice(&1u16.to_le_bytes());
    file[8..10].copy_from_slice(&frames.to_le_bytes());
    file[12..16].copy_from_slice(&(-1.0f32).to_le_bytes());
    file[16..18].copy_from_slice(&((2 + blocks) as u16).to_le_bytes());
    file[20..24].copy_from_slice(&60.0f32.to_le_bytes());
    file.extend(params);
    for f in 0..frames {
        for p in 0..points {
            let v = [
                f32::from(p),
                f32::from(f),
                1.0,
                if p % 7 == 0 { -1.0 } else { 0.5 },
            ];
            for x in v {
                file.extend(x.to_le_bytes());
            }
        }
    }
    file
}

#[test]
fn labels2_for_more_than_255_points() {
    let file = synthetic(300, 3);
    let d = parse_c3d(&file, "big.c3d").unwrap();
    assert_eq!(d.n_markers(), 300);
    assert_eq!(d.labels[0], "P0");
    assert_eq!(d.labels[254], "P254");
    assert_eq!(d.labels[255], "P255");
    assert_eq!(d.labels[299], "P299");
    assert_eq!(d.trajectory(299)[2], Some(Point3::new(299.0, 2.0, 1.0)));
    assert_eq!(d.trajectory(7)[0], None);
    assert!(d.warnings.is_empty(), "{:?}", d.warnings);
    // Without LABELS2 the rest get generated names and a warning.
    let file = synthetic(255, 1);
    let mut file2 = file.clone();
    file2[2..4].copy_from_slice(&256u16.to_le_bytes());
    file2.extend([0; 16]);
    let d = parse_c3d(&file2, "short.c3d").unwrap();
    assert_eq!(d.labels[255], "Marker256");
    assert!(
        d.warnings[0].contains("no label in POINT:LABELS"),
        "{:?}",
        d.warnings
    );
}

#[test]
fn cut_anywhere_never_panics() {
    let file = synthetic(20, 10);
    for len in 0..file.len() {
        match parse_c3d(&file[..len], "cut.c3d") {
            Ok(d) => {
                assert!(d.n_frames() >= 1 && d.n_frames() < 10, "{len}");
                assert!(d.warnings.iter().any(|w| w.contains("cut short")), "{len}");
            }
            Err(e) => assert!(
                matches!(e.kind(), ErrorKind::Truncated | ErrorKind::MalformedHeader),
                "{len}: {e}"
            ),
        }
    }
}

#[test]
fn error_messages() {
    let e = parse_c3d(&[], "empty.c3d").unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Truncated);
    assert_eq!(
        e.to_string(),
        "empty.c3d: file is empty (inside the 512-byte C3D header)"
    );
    let e = parse_c3d(b"PathFileType\t4", "x.c3d").unwrap_err();
    assert_eq!(e.kind(), ErrorKind::MalformedHeader);
    assert_eq!(
        e.to_string(),
        "x.c3d: byte 1: not a C3D file: header byte 1 is 0x61, expected the key 0x50"
    );
    let mut file = synthetic(2, 2);
    file[512 + 3] = 0x41;
    let e = parse_c3d(&file, "p.c3d").unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Malformed);
    assert_eq!(
        e.to_string(),
        "p.c3d: byte 515 (parameter section): unknown processor type 0x41 (expected 0x54 Intel, \
         0x55 DEC or 0x56 MIPS)"
    );
    let mut file = synthetic(2, 2);
    file[0] = 200;
    let e = parse_c3d(&file, "q.c3d").unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Truncated);
    assert!(e.to_string().contains("block 200"), "{e}");
}
