//! `handkin coverage --vary` (issue 15), run as a script would run it.

use serde_json::Value;

mod common;
use common::{handkin, ok, refused, temp_dir};

/// One short varied trial, fast enough for a test.
const QUICK: [&str; 11] = [
    "coverage",
    "--vary",
    "--trials",
    "1",
    "--bootstrap",
    "10",
    "--method",
    "geometric",
    "--duration",
    "6",
    "--rate=50",
];

#[test]
fn varied_coverage_reports_by_class_and_writes_the_same_report() {
    let dir = temp_dir("coverage", "varied");
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("cov.md");
    let out_s = out.to_string_lossy().into_owned();
    let mut args = QUICK.to_vec();
    args.extend(["--seeds", "held-out", "--out", &out_s]);
    let text = ok(&handkin(&args));
    for want in [
        "held-out set (seeds 1000000)",
        "| finger MCP | centre |",
        "| wrist | abduction axis |",
        "### Targets",
        "| **all** | all regions |",
        "| little_dip |",
        "| 0 | 1000000 |",
    ] {
        assert!(text.contains(want), "{want}\n{text}");
    }
    assert_eq!(std::fs::read_to_string(&out).unwrap(), text);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn varied_coverage_prints_json() {
    let mut args = QUICK.to_vec();
    args.push("--json");
    let v: Value = serde_json::from_str(&ok(&handkin(&args))).unwrap();
    assert_eq!(v["settings"]["seed_set"], "tune");
    assert_eq!(v["settings"]["first_seed"], 0);
    assert_eq!(v["trials"].as_array().unwrap().len(), 1);
    assert_eq!(v["overall"]["regions"], 38);
    assert!(
        v["overall"]["missing"].as_u64().unwrap() < 19,
        "{}",
        v["overall"]
    );
    let classes = v["classes"].as_array().unwrap();
    assert!(
        classes
            .iter()
            .any(|c| c["class"] == "thumb TM" && c["quantity"] == "abduction axis")
    );
    assert_eq!(v["targets"].as_array().unwrap().len(), 1 + 7 + 2);
}

#[test]
fn varied_flags_that_contradict_are_refused() {
    // The noise and artefact are drawn per trial with --vary.
    let mut args = QUICK.to_vec();
    args.extend(["--noise", "2"]);
    refused(&handkin(&args));
    // The seed sets and JSON belong to --vary.
    refused(&handkin(&[
        "coverage", "--seeds", "held-out", "--trials", "1",
    ]));
    refused(&handkin(&["coverage", "--json", "--trials", "1"]));
    let mut args = QUICK.to_vec();
    args.extend(["--seeds", "train"]);
    refused(&handkin(&args));
    // Too few replicates for a region, and the caps.
    let e = refused(&handkin(&["coverage", "--vary", "--bootstrap", "9"]));
    assert!(e.contains("replicates"), "{e}");
    let e = refused(&handkin(&["coverage", "--vary", "--trials", "100001"]));
    assert!(e.contains("--trials"), "{e}");
    let e = refused(&handkin(&["coverage", "--vary", "--duration", "1e9"]));
    assert!(e.contains("--duration"), "{e}");
}
