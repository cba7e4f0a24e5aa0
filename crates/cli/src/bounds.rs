//! Caps on counts and durations, and checks on output paths, made before
//! any work (issue 14, item 11).
//!
//! A count far beyond any use (`--bootstrap 1000000000`) used to abort while
//! allocating, or overflow; an output path that could not be written was
//! found only after minutes of work; and `--out x --report x` wrote the
//! report over the model. Each cap here is far above what a study needs and
//! far below what the machine can allocate, and each error names the flag,
//! the value and the cap.

use std::path::{Path, PathBuf};

/// The most bootstrap replicates (`calibrate`, `coverage`, `center`): the
/// library's cap, [`handkin::uncertainty::MAX_REPLICATES`].
pub const MAX_BOOTSTRAP: usize = handkin::uncertainty::MAX_REPLICATES;

/// The most simulated trials of one run (`reproduce --trials`,
/// `coverage --trials`, `repeatability --simulate`).
pub const MAX_TRIALS: usize = 100_000;

/// The most subjects, windows or threads a run may ask for.
pub const MAX_SMALL_COUNT: usize = 10_000;

/// The most frames a simulated trial may have (`--duration × --rate`): an
/// hour at 250 Hz is 900 000.
pub const MAX_FRAMES: f64 = 1.0e6;

/// Refuses a count above its cap.
pub fn count(flag: &str, value: usize, max: usize) -> anyhow::Result<()> {
    if value > max {
        anyhow::bail!("{flag} {value} is above the cap of {max}");
    }
    Ok(())
}

/// Refuses a value that is not a positive, finite number.
pub fn positive(flag: &str, value: f64) -> anyhow::Result<()> {
    if !(value.is_finite() && value > 0.0) {
        anyhow::bail!("{flag} {value} must be a positive number");
    }
    Ok(())
}

/// Refuses a simulated trial of more frames than [`MAX_FRAMES`].
pub fn frames(duration_s: f64, rate_hz: f64) -> anyhow::Result<()> {
    positive("--duration", duration_s)?;
    positive("--rate", rate_hz)?;
    let n = duration_s * rate_hz;
    if n > MAX_FRAMES {
        anyhow::bail!(
            "--duration {duration_s} s at --rate {rate_hz} Hz is {n:.0} frames, above the cap of {MAX_FRAMES:.0}"
        );
    }
    Ok(())
}

/// Where a path would be written, made absolute without needing it to exist:
/// its parent's canonical path and its file name.
fn resolved(path: &Path) -> Option<PathBuf> {
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = path.file_name()?;
    Some(parent.canonicalize().ok()?.join(name))
}

/// Checks every output before any work is done: a file output may not be a
/// directory, its directory must exist, and it may not be an input; a
/// directory output may not be a file, and must be creatable (its nearest
/// existing ancestor a directory); no two outputs may be the same path.
/// `files` and `dirs` pair each path with the flag that named it.
pub fn outputs(
    inputs: &[&Path],
    files: &[(&str, &Path)],
    dirs: &[(&str, &Path)],
) -> anyhow::Result<()> {
    let inputs: Vec<PathBuf> = inputs
        .iter()
        .filter_map(|p| p.canonicalize().ok())
        .collect();
    let mut seen: Vec<(&str, PathBuf)> = Vec::new();
    for (flag, path) in files {
        if path.is_dir() {
            anyhow::bail!("{flag} {} is a directory; give a file name", path.display());
        }
        let Some(at) = resolved(path) else {
            let dir = path.parent().unwrap_or(Path::new("."));
            anyhow::bail!(
                "{flag} {}: the directory {} does not exist",
                path.display(),
                dir.display()
            );
        };
        if inputs.contains(&at) {
            anyhow::bail!(
                "{flag} {} is an input file; handkin never writes its input",
                path.display()
            );
        }
        if let Some((other, _)) = seen.iter().find(|(_, p)| *p == at) {
            anyhow::bail!(
                "{other} and {flag} are the same file, {}; give each its own",
                path.display()
            );
        }
        seen.push((flag, at));
    }
    for (flag, path) in dirs {
        if path.exists() && !path.is_dir() {
            anyhow::bail!("{flag} {} exists and is not a directory", path.display());
        }
        let mut ancestor = path.to_path_buf();
        while !ancestor.exists() {
            match ancestor.parent() {
                Some(p) if !p.as_os_str().is_empty() => ancestor = p.to_path_buf(),
                _ => {
                    ancestor = PathBuf::from(".");
                    break;
                }
            }
        }
        if !ancestor.is_dir() {
            anyhow::bail!(
                "{flag} {}: {} is not a directory, so it cannot be created",
                path.display(),
                ancestor.display()
            );
        }
        if let Some(at) = resolved(path)
            && let Some((other, _)) = seen.iter().find(|(_, p)| *p == at)
        {
            anyhow::bail!(
                "{other} and {flag} are the same path, {}; give each its own",
                path.display()
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_and_durations_beyond_their_caps_are_refused_with_the_flag_named() {
        assert!(count("--bootstrap", 50, MAX_BOOTSTRAP).is_ok());
        let e = count("--bootstrap", 1_000_000_000, MAX_BOOTSTRAP).unwrap_err();
        assert!(e.to_string().contains("--bootstrap 1000000000"), "{e}");
        assert!(count("--bootstrap", usize::MAX, MAX_BOOTSTRAP).is_err());
        assert!(frames(15.0, 100.0).is_ok());
        assert!(frames(1e9, 100.0).is_err());
        assert!(frames(f64::NAN, 100.0).is_err());
        assert!(frames(15.0, 0.0).is_err());
    }

    #[test]
    fn outputs_are_checked_before_any_work() {
        let dir = std::env::temp_dir().join(format!("handkin-bounds-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let input = dir.join("trial.trc");
        std::fs::write(&input, "x").unwrap();
        let model = dir.join("hand.json");
        let report = dir.join("hand.html");
        assert!(outputs(&[&input], &[("--out", &model), ("--report", &report)], &[]).is_ok());
        let same = outputs(&[&input], &[("--out", &model), ("--report", &model)], &[]);
        assert!(same.unwrap_err().to_string().contains("--out and --report"));
        let over = outputs(&[&input], &[("--out", &input)], &[]);
        assert!(over.unwrap_err().to_string().contains("input"));
        let nowhere = dir.join("no/such/dir/hand.json");
        let e = outputs(&[&input], &[("--out", &nowhere)], &[]).unwrap_err();
        assert!(e.to_string().contains("does not exist"), "{e}");
        assert!(outputs(&[], &[("--out", &dir)], &[]).is_err());
        assert!(outputs(&[], &[], &[("--out", &dir.join("new/sub"))]).is_ok());
        assert!(outputs(&[], &[], &[("--out", &input)]).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
