//! `handkin calibrate --report`: the HTML report, opened in a real headless
//! Chromium when one is installed (Debian's `chromium`), and skipped with a
//! printed reason when not.
//!
//! The page's own script writes a JSON status into `<pre id="selftest">`
//! after its first drawing (errors met, canvas pixels drawn, whether a
//! synthetic drag redrew the view, rows and plots on the page); the test
//! reads it from `--dump-dom`. A screenshot is kept as an artifact under the
//! target directory (`target/artifacts/report.png`), never in git.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

/// Long enough for a cold start of Chromium on a loaded CI machine; a hang is killed after it.
const CHROMIUM_TIMEOUT: Duration = Duration::from_secs(60);

fn handkin(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_handkin"))
        .args(args)
        .output()
        .expect("the handkin binary runs")
}

/// A fresh, empty directory under the system's temporary directory.
fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("handkin-report-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("create a temporary directory");
    d
}

/// `handkin simulate` into `dir` (15 s at 100 Hz, the trial); the trial's path.
fn simulate_into(dir: &Path) -> PathBuf {
    let sim = handkin(&[
        "simulate",
        "--out",
        dir.to_str().expect("a UTF-8 temp path"),
    ]);
    assert!(
        sim.status.success(),
        "{}",
        String::from_utf8_lossy(&sim.stderr)
    );
    dir.join("trial.trc")
}

/// `/usr/bin/chromium`, else `chromium` on the PATH.
fn find_chromium() -> Option<PathBuf> {
    let system = PathBuf::from("/usr/bin/chromium");
    if system.is_file() {
        return Some(system);
    }
    std::env::split_paths(&std::env::var_os("PATH")?)
        .map(|d| d.join("chromium"))
        .find(|p| p.is_file())
}

/// Kills a child started in its own process group, with the whole group
/// (Chromium's renderer and GPU processes with it).
fn kill_group(child: &mut Child) {
    #[cfg(unix)]
    {
        let _ = Command::new("kill")
            .args(["-KILL", &format!("-{}", child.id())])
            .status();
    }
    let _ = child.kill();
    let _ = child.wait();
}

/// Runs headless Chromium on `page` with `extra` arguments; its stdout and
/// stderr. Panics after [`CHROMIUM_TIMEOUT`], having killed it.
fn chromium(bin: &Path, profile: &Path, page: &Path, extra: &[String]) -> (String, String) {
    let mut cmd = Command::new(bin);
    cmd.args([
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--disable-extensions",
        "--hide-scrollbars",
        "--enable-logging=stderr",
        "--log-level=0",
        "--timeout=20000",
        "--virtual-time-budget=5000",
        "--window-size=1280,2000",
    ])
    .arg(format!("--user-data-dir={}", profile.display()))
    .args(extra)
    .arg(format!("file://{}", page.display()))
    .stdin(Stdio::null())
    .stdout(Stdio::piped())
    .stderr(Stdio::piped());
    #[cfg(unix)]
    {
        use std::os::unix::process::CommandExt;
        cmd.process_group(0);
    }
    let mut child = cmd.spawn().expect("chromium starts");
    // Read both pipes while waiting: a DOM dump fills a pipe's buffer.
    let drain = |mut r: Box<dyn Read + Send>| {
        std::thread::spawn(move || {
            let mut s = String::new();
            let _ = r.read_to_string(&mut s);
            s
        })
    };
    let out = drain(Box::new(child.stdout.take().expect("piped stdout")));
    let err = drain(Box::new(child.stderr.take().expect("piped stderr")));
    let start = Instant::now();
    let status = loop {
        match child.try_wait().expect("wait for chromium") {
            Some(status) => break status,
            None if start.elapsed() > CHROMIUM_TIMEOUT => {
                kill_group(&mut child);
                panic!("chromium did not finish within {CHROMIUM_TIMEOUT:?}; killed");
            }
            None => std::thread::sleep(Duration::from_millis(50)),
        }
    };
    let (out, err) = (
        out.join().unwrap_or_default(),
        err.join().unwrap_or_default(),
    );
    assert!(status.success(), "chromium failed ({status}):\n{err}");
    (out, err)
}

/// The text of `<pre id="selftest" ...>` in a DOM dump, unescaped.
fn selftest(dom: &str) -> Option<Value> {
    let at = dom.find("<pre id=\"selftest\"")?;
    let start = at + dom[at..].find('>')? + 1;
    let len = dom[start..].find("</pre>")?;
    let text = dom[start..start + len]
        .replace("&quot;", "\"")
        .replace("&lt;", "<")
        .replace("&gt;", ">")
        .replace("&amp;", "&");
    serde_json::from_str(&text).ok()
}

#[test]
fn the_report_loads_draws_and_lists_every_joint_in_chromium() {
    let dir = temp_dir("chromium");
    let trial = simulate_into(&dir);
    let report = dir.join("r.html");
    let (trial_s, report_s) = (trial.to_str().unwrap(), report.to_str().unwrap());

    // The report never overwrites its input.
    let o = handkin(&[
        "calibrate",
        trial_s,
        "--report",
        trial_s,
        "--bootstrap",
        "0",
    ]);
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("is an input file"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );

    let o = handkin(&[
        "calibrate",
        trial_s,
        "--report",
        report_s,
        "--bootstrap",
        "12",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("report written to"), "{stdout}");
    let page = std::fs::read_to_string(&report).expect("the report is written");
    assert!(page.starts_with("<!DOCTYPE html>"));
    assert!(
        page.contains("--bootstrap 12"),
        "the command line is in the header"
    );
    assert!(!page.contains("http://") && !page.contains("https://"));

    let Some(bin) = find_chromium() else {
        println!("skipped: chromium not found (apt-get install chromium)");
        return;
    };

    let (dom, log) = chromium(
        &bin,
        &dir.join("profile-dom"),
        &report,
        &["--dump-dom".to_string()],
    );
    let status = selftest(&dom).unwrap_or_else(|| {
        panic!(
            "no self-test status in the DOM; chromium said:\n{log}\nDOM starts:\n{}",
            &dom[..dom.len().min(2000)]
        )
    });
    println!("selftest: {status}");
    assert_eq!(status["errors"], Value::Array(vec![]), "{status}");
    assert_eq!(status["done"], true, "{status}");
    // (b) The 3D canvas draws, and a drag redraws it turned.
    assert_eq!(status["canvas_drawn"], true, "{status}");
    assert!(status["nonblank_pixels"].as_u64() > Some(2000), "{status}");
    assert!(status["drag_redraws"].as_u64() >= Some(1), "{status}");
    assert_eq!(status["drag_changed_view"], true, "{status}");
    assert_eq!(status["markers"], 42, "{status}");
    assert_eq!(status["joints_drawn"], 16, "{status}");
    // (c) The tables show all 16 joints, each with its residual plot.
    assert_eq!(status["joint_rows"], 16, "{status}");
    assert_eq!(status["joint_sections"], 16, "{status}");
    assert_eq!(status["plots"], 16, "{status}");
    // (a) No uncaught error or console error reached Chromium's log either.
    let console: Vec<&str> = log.lines().filter(|l| l.contains(":CONSOLE")).collect();
    for line in &console {
        println!("console: {line}");
    }
    assert!(
        !console
            .iter()
            .any(|l| l.contains("Uncaught") || l.to_ascii_lowercase().contains("error")),
        "console errors:\n{}",
        console.join("\n")
    );

    // The screenshot, kept as an artifact beside the build, not in git.
    let artifacts = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .parent()
        .expect("the target directory")
        .join("artifacts");
    std::fs::create_dir_all(&artifacts).expect("create target/artifacts");
    let png = artifacts.join("report.png");
    let _ = std::fs::remove_file(&png);
    chromium(
        &bin,
        &dir.join("profile-shot"),
        &report,
        &[format!("--screenshot={}", png.display())],
    );
    let bytes = std::fs::read(&png).expect("the screenshot is written");
    assert!(bytes.starts_with(b"\x89PNG\r\n\x1a\n"), "not a PNG");
    assert!(
        bytes.len() > 20_000,
        "a {} byte screenshot is blank",
        bytes.len()
    );
    println!("screenshot: {}", png.display());
    let _ = std::fs::remove_dir_all(&dir);
}
