//! `handkin reproduce chain`: the whole-chain fit (`calibrate --method
//! chain`) against the hierarchical calibration on the virtual hand's coupled
//! motion, per joint class ([`handkin::experiments::chain_compare`]; issue
//! 13, item 3).
//!
//! It writes `chain_vs_hierarchical.md` (the report's section, as it goes
//! into VALIDATION.md) and `chain_vs_hierarchical.csv` (every joint of every
//! trial and method) into the output directory. The chain takes seconds per
//! calibration, so `reproduce all --report` does not rerun it: it copies the
//! section from that file, as it does the coverage tables. With `--report
//! FILE`, `reproduce chain` puts the section into FILE in place (replacing
//! the section if FILE has it, else before the sensitivity runs), leaving
//! the rest of FILE as it was.

use std::path::Path;
use std::time::Duration;

use anyhow::Context as _;
use handkin::experiments::chain_compare::{self, ChainCompareResult, ChainCompareSettings};

use super::{ReproduceArgs, cpu_model, with_progress, write_atomic};

/// The section's heading, as it stands in the report.
pub(super) const HEADING: &str = "## Whole-chain fit against the hierarchical calibration";

/// The file the section is written to, in the output directory.
pub(super) const SECTION_FILE: &str = "chain_vs_hierarchical.md";

/// The CSV written beside it.
pub(super) const CSV_FILE: &str = "chain_vs_hierarchical.csv";

/// The heading before which the section goes when a report has none yet.
const BEFORE: &str = "## Sensitivity to the choices";

/// The settings of `reproduce chain` from the command line.
pub(super) fn settings(args: &ReproduceArgs) -> ChainCompareSettings {
    ChainCompareSettings {
        trials: args.trials,
        subjects: args.subjects,
        first_seed: args.first_seed,
        rate_hz: args.rate,
        noise_model: args.noise_model,
        ..ChainCompareSettings::default()
    }
}

/// The command that remakes the section.
fn command(args: &ReproduceArgs) -> String {
    format!(
        "handkin reproduce chain --trials {} --subjects {} --first-seed {} --rate {} \
         --noise-model {} --out {}",
        args.trials,
        args.subjects,
        args.first_seed,
        args.rate,
        args.noise_model,
        args.out.display()
    )
}

/// Runs `reproduce chain`: the comparison, its files, the table on stdout
/// and, with `--report`, the section put into the report.
pub(super) fn run(
    args: &ReproduceArgs,
    pool: &rayon::ThreadPool,
    threads: usize,
) -> anyhow::Result<()> {
    let settings = settings(args);
    if settings.count() == 0 {
        anyhow::bail!("reproduce chain: --trials and --subjects are both 0");
    }
    let load = std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|l| l.split_whitespace().next().map(str::to_string));
    let (r, elapsed) = with_progress(
        pool,
        settings.units(),
        threads,
        "chain",
        "calibrations",
        |tick| chain_compare::run(&settings, tick),
    )?;
    let text = section(&r, &command(args), threads, load.as_deref(), elapsed);
    write_atomic(&args.out.join(SECTION_FILE), text.as_bytes())?;
    write_atomic(&args.out.join(CSV_FILE), r.csv().as_bytes())?;
    print!("{}", r.markdown());
    println!(
        "{} calibrations in {:.1} s on {threads} thread{}; files in {}",
        settings.units(),
        elapsed.as_secs_f64(),
        if threads == 1 { "" } else { "s" },
        args.out.display()
    );
    if let Some(path) = &args.report {
        let old = match std::fs::read_to_string(path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
            Err(e) => return Err(e).with_context(|| format!("cannot read {}", path.display())),
        };
        write_atomic(path, splice(&old, &text).as_bytes())?;
        println!("section written into {}", path.display());
    }
    Ok(())
}

/// The report's section: what was measured, on what, and the tables.
fn section(
    r: &ChainCompareResult,
    command: &str,
    threads: usize,
    load: Option<&str>,
    elapsed: Duration,
) -> String {
    format!(
        "{HEADING}\n\n\
         Issue 13, item 3: the whole hand as one kinematic chain fitted to every marker of every \
         frame at once (`calibrate --method chain`, `CalMethod::Chain`, started from the \
         geometric hierarchical calibration) beside the hierarchical calibration's default \
         (`CalMethod::Esm` with `CalibrationOptions::default()`, no bootstrap), on the same \
         trials, both with their defaults; nothing was tuned for this table. Trials: {}. Each \
         model is placed by its own templates on the true frame-0 markers \
         (`handkin::accuracy::placed_errors`, as `crates/handkin/tests/coupled.rs` scores it); \
         per joint the centre error (mm) and the worst axis error, the larger of the flexion and \
         abduction axes' angles from the truth (degrees); per class the median and the largest \
         value over every trial and every joint of the class. Made by `{command}` on {} with {} \
         thread{}{}, in {:.1} s; it is not rerun by `reproduce all`, which copies this section \
         from `{SECTION_FILE}`. Every joint of every trial: `{CSV_FILE}` (columns `{}`).\n\n{}",
        r.settings_line(),
        cpu_model().unwrap_or_else(|| "an unknown CPU".into()),
        threads,
        if threads == 1 { "" } else { "s" },
        load.map_or(String::new(), |l| format!(
            " (load average {l} when it started; other work shares the machine)"
        )),
        elapsed.as_secs_f64(),
        chain_compare::CSV_HEADER,
        r.markdown()
    )
}

/// `report` with `section` in place of its own section of that heading, or,
/// if it has none, before the sensitivity runs (else at the end).
pub(super) fn splice(report: &str, section: &str) -> String {
    let section = format!("{}\n\n", section.trim_end());
    let at_line = |h: &str| {
        report.match_indices(h).map(|(i, _)| i).find(|&i| {
            (i == 0 || report[..i].ends_with('\n')) && report[i + h.len()..].starts_with('\n')
        })
    };
    if let Some(start) = at_line(HEADING) {
        let rest = &report[start + HEADING.len()..];
        let end = rest
            .find("\n## ")
            .map_or(report.len(), |k| start + HEADING.len() + k + 1);
        return format!("{}{section}{}", &report[..start], &report[end..]);
    }
    if let Some(at) = at_line(BEFORE) {
        return format!("{}{section}{}", &report[..at], &report[at..]);
    }
    if report.is_empty() || report.ends_with("\n\n") {
        format!("{report}{section}")
    } else if report.ends_with('\n') {
        format!("{report}\n{section}")
    } else {
        format!("{report}\n\n{section}")
    }
}

/// The section for `reproduce all --report`: copied from the file
/// `reproduce chain` wrote into `dir`, or a note saying how to make it.
pub(super) fn report_section(dir: &Path) -> String {
    match std::fs::read_to_string(dir.join(SECTION_FILE)) {
        Ok(text) => format!("{}\n\n", text.trim_end()),
        Err(_) => format!(
            "{HEADING}\n\nNot present: run `handkin reproduce chain --trials 10 --out {}`.\n\n",
            dir.display()
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_section_replaces_its_own_and_keeps_the_rest() {
        let old = format!("# T\n\n## A\n\na\n\n{HEADING}\n\nold\n\n## B\n\nb\n");
        let new = splice(&old, &format!("{HEADING}\n\nnew\n"));
        assert_eq!(
            new,
            format!("# T\n\n## A\n\na\n\n{HEADING}\n\nnew\n\n## B\n\nb\n")
        );
        // Again: nothing else moves.
        assert_eq!(splice(&new, &format!("{HEADING}\n\nnew\n")), new);
    }

    #[test]
    fn a_new_section_goes_before_the_sensitivity_runs_or_at_the_end() {
        let old = format!("# T\n\n## A\n\na\n\n{BEFORE}\n\ns\n");
        assert_eq!(
            splice(&old, &format!("{HEADING}\n\nx")),
            format!("# T\n\n## A\n\na\n\n{HEADING}\n\nx\n\n{BEFORE}\n\ns\n")
        );
        assert_eq!(
            splice("# T\n\na\n", &format!("{HEADING}\n\nx")),
            format!("# T\n\na\n\n{HEADING}\n\nx\n\n")
        );
        // The section last in the file: replaced to the end.
        let last = format!("# T\n\n{HEADING}\n\nold\n");
        assert_eq!(
            splice(&last, &format!("{HEADING}\n\nnew")),
            format!("# T\n\n{HEADING}\n\nnew\n\n")
        );
    }
}
