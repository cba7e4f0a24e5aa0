//! A self-contained HTML report of one calibration: what was run, a 3D view
//! of the calibrated hand, a table of every joint, and each fit's residual
//! over time.
//!
//! [`html`] returns one HTML document that needs nothing else: its style
//! sheet and script are inlined, the data the script draws travel in an
//! inline `<script type="application/json">`, and the residual plots are
//! inline SVG written here. It loads no resource, from the network or from
//! disk, so it can be mailed, archived beside the model file, or opened
//! years later.
//!
//! # What it shows
//! - The input file, protocol, method, seed, bootstrap, handkin version and
//!   command line: enough to run the calibration again.
//! - The model's warnings, each once.
//! - The hand in the lab at the reference frame, drawn by a small canvas
//!   script of our own (orthographic, rotated by dragging, zoomed by the
//!   wheel): markers, joint centres, flexion and abduction axes as
//!   ±[`AXIS_HALF_LENGTH_MM`] segments, each digit's chain of centres, and
//!   the 95% centre ellipsoids as their three principal ellipses.
//! - One table row per joint, in [`JointId::all`] order: centre, axes,
//!   confidence regions, range of motion, residual RMS, the range-of-motion
//!   gate's expected error against its target, and the number of warnings
//!   that name the joint; then one section per joint with those warnings,
//!   the fits' details and a plot of the residual over time (seconds from
//!   the trial's first frame), broken where a frame has no residual and
//!   reduced to at most [`MAX_PLOT_POINTS`] points per series by keeping the
//!   largest value of each bin, so that a spike is never smoothed away.
//!
//! # Self-test
//! The page's script records every error it meets (`window.onerror`,
//! failed resource loads, `console.error`) and, after its first drawing,
//! writes a JSON status into the hidden `<pre id="selftest">`: the errors,
//! how many canvas pixels differ from the background, whether a synthetic
//! drag redrew the view, and how many joint rows and plots the page holds.
//! The browser test of the command line reads it from the DOM.

use std::fmt::Write as _;

use serde_json::{Value, json};

use crate::calibrate::{Calibration, ResidualSeries, joint_name};
use crate::model::{FrameJson, JointId, JointJson, ModelJson, SegmentId, Side};
use crate::uncertainty::{Cone, JointConfidence};

/// The page's style sheet, inlined.
const CSS: &str = include_str!("report/report.css");

/// The 3D view and the self-test, inlined.
const VIEW_JS: &str = include_str!("report/view.js");

/// The most points a residual plot draws for one series: longer series are
/// cut into this many bins, each drawn at its largest value.
pub const MAX_PLOT_POINTS: usize = 1000;

/// Half the length of the axis segments drawn through each joint centre, mm.
pub const AXIS_HALF_LENGTH_MM: f64 = 20.0;

/// What the model file does not say about how a calibration was run: the
/// header of the report, so that the result can be reproduced.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ReportMeta {
    /// The trial file, as it was named.
    pub input: String,
    /// The protocol: its name, and its file or `built-in`.
    pub protocol: String,
    /// The estimator asked for (`esm`, `cfs`, `geometric`).
    pub method: String,
    /// The base seed of the evolution strategies and the bootstrap.
    pub seed: u64,
    /// The bootstrap replicates asked for; 0 when it was off.
    pub bootstrap: usize,
    /// The handkin version that ran.
    pub handkin_version: String,
    /// The command line, quoted for a POSIX shell.
    pub command_line: String,
}

/// Writes the whole report of `cal` as one self-contained HTML document.
///
/// Every text from the model, the protocol or the command line (labels,
/// warnings, paths) is escaped, and the embedded JSON cannot close its
/// `<script>` element whatever its strings hold.
pub fn html(cal: &Calibration, meta: &ReportMeta) -> String {
    let model = &cal.model;
    let mut out = String::with_capacity(256 * 1024);
    let title = format!("handkin report: {}", meta.input);
    out.push_str("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n");
    out.push_str("<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n");
    let _ = writeln!(
        out,
        "<meta name=\"generator\" content=\"handkin {}\">",
        esc(&meta.handkin_version)
    );
    let _ = writeln!(out, "<title>{}</title>", esc(&title));
    let _ = writeln!(out, "<style>\n{CSS}</style>\n</head>\n<body>");
    // Before anything else can fail: the error log the self-test reports.
    out.push_str("<pre id=\"selftest\" hidden></pre>\n<script>\n");
    out.push_str(ERROR_HOOK);
    out.push_str("</script>\n");
    header(&mut out, cal, meta);
    warnings(&mut out, model);
    view(&mut out);
    table(&mut out, model);
    details(&mut out, cal);
    let _ = writeln!(
        out,
        "<footer>Written by handkin {}. Lengths in mm, angles in degrees; lab coordinates at \
         the reference frame. Confidence regions are 95% regions from a block bootstrap over \
         time (see the model file's <code>bootstrap</code>).</footer>",
        esc(&meta.handkin_version)
    );
    out.push_str("<script type=\"application/json\" id=\"handkin-data\">");
    out.push_str(&script_json(&view_data(cal, meta)));
    out.push_str("</script>\n<script>\n");
    out.push_str(VIEW_JS);
    out.push_str("</script>\n</body>\n</html>\n");
    out
}

/// Installed first: collects script errors, failed resource loads and
/// `console.error` calls for the self-test, and shows them at once.
const ERROR_HOOK: &str = r#"window.hkErrors = [];
(function () {
  function note(msg) {
    window.hkErrors.push(String(msg));
    var s = document.getElementById('selftest');
    if (s) { s.textContent = JSON.stringify({ errors: window.hkErrors, done: false }); }
  }
  window.addEventListener('error', function (e) {
    var t = e.target;
    if (t && t !== window && (t.src || t.href)) { note('failed to load ' + (t.src || t.href)); }
    else { note((e.message || 'error') + (e.lineno ? ' (line ' + e.lineno + ')' : '')); }
  }, true);
  var ce = console.error;
  console.error = function () {
    note(Array.prototype.join.call(arguments, ' '));
    return ce.apply(console, arguments);
  };
})();
"#;

/// HTML-escapes text for an element's content or a double-quoted attribute.
fn esc(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            _ => out.push(c),
        }
    }
    out
}

/// JSON that is safe inside a `<script>` element: `<`, `>` and `&` (which
/// JSON allows only inside strings) become `\u` escapes, so no string can
/// close the element or open a comment.
fn script_json(v: &Value) -> String {
    // Serialising a `Value` cannot fail: its keys are strings.
    let text = serde_json::to_string(v).unwrap_or_else(|_| "null".into());
    let mut out = String::with_capacity(text.len() + 64);
    for c in text.chars() {
        match c {
            '<' => out.push_str("\\u003c"),
            '>' => out.push_str("\\u003e"),
            '&' => out.push_str("\\u0026"),
            '\u{2028}' => out.push_str("\\u2028"),
            '\u{2029}' => out.push_str("\\u2029"),
            _ => out.push(c),
        }
    }
    out
}

fn header(out: &mut String, cal: &Calibration, meta: &ReportMeta) {
    let model = &cal.model;
    let _ = writeln!(
        out,
        "<header>\n<h1>Hand model <span class=\"file\">{}</span></h1>",
        esc(&meta.input)
    );
    out.push_str("<dl class=\"meta\">\n");
    let side = match model.side {
        Side::Right => "right",
        Side::Left => "left",
    };
    let bootstrap = match &model.bootstrap {
        Some(b) => format!(
            "{} replicates asked, {} succeeded; blocks of {} frames; {:.0}% regions; \
             replicates refit with {}; seed {}; noise bias from {} of {} noise-injection \
             replicates (σ {:.3} mm)",
            b.replicates,
            b.succeeded,
            b.block_frames,
            b.level * 100.0,
            b.refit_method,
            b.seed,
            b.noise_succeeded,
            b.noise_replicates,
            b.noise_sd_mm
        ),
        None if meta.bootstrap > 0 => format!(
            "{} replicates asked, but the model carries no bootstrap: no confidence regions",
            meta.bootstrap
        ),
        None => "off (--bootstrap 0): no confidence regions".into(),
    };
    let reference = format!(
        "frame {} (0-based; file frame {}), {} frames at {} Hz",
        model.reference_frame,
        cal.first_frame + model.reference_frame as i64,
        cal.residuals.first().map_or(0, |r| r.values_mm.len()),
        fmt_num(cal.rate_hz)
    );
    let rows: [(&str, String, bool); 9] = [
        ("input", meta.input.clone(), true),
        ("protocol", meta.protocol.clone(), false),
        (
            "method",
            if meta.method == model.method || meta.method.is_empty() {
                model.method.clone()
            } else {
                format!("{} (the model says {})", meta.method, model.method)
            },
            false,
        ),
        ("seed", meta.seed.to_string(), false),
        ("bootstrap", bootstrap, false),
        ("hand", side.to_string(), false),
        ("reference pose", reference, false),
        ("handkin", meta.handkin_version.clone(), false),
        ("command", meta.command_line.clone(), true),
    ];
    for (name, value, code) in rows {
        if code {
            let _ = writeln!(out, "<dt>{name}</dt><dd><code>{}</code></dd>", esc(&value));
        } else {
            let _ = writeln!(out, "<dt>{name}</dt><dd>{}</dd>", esc(&value));
        }
    }
    out.push_str("</dl>\n</header>\n");
}

fn warnings(out: &mut String, model: &ModelJson) {
    let _ = writeln!(
        out,
        "<section id=\"warnings\">\n<h2>Warnings ({})</h2>",
        model.warnings.len()
    );
    if model.warnings.is_empty() {
        out.push_str("<p>None.</p>\n");
    } else {
        out.push_str("<ul class=\"warnings\">\n");
        for w in &model.warnings {
            let _ = writeln!(out, "<li>{}</li>", esc(w));
        }
        out.push_str("</ul>\n");
    }
    out.push_str("</section>\n");
}

fn view(out: &mut String) {
    out.push_str(
        "<section id=\"hand\">\n<h2>The hand at the reference frame</h2>\n\
         <div class=\"controls\"><span>drag to rotate · shift-drag to pan · wheel to zoom · \
         double-click to reset</span>\n\
         <label><input type=\"checkbox\" id=\"show-labels\" checked> joint names</label>\n\
         <label><input type=\"checkbox\" id=\"show-markers\" checked> markers</label>\n\
         <label>ellipsoids × <select id=\"ellipsoid-scale\">\
         <option value=\"1\" selected>1</option><option value=\"5\">5</option>\
         <option value=\"10\">10</option><option value=\"20\">20</option></select></label>\
         </div>\n\
         <canvas id=\"view\" width=\"960\" height=\"600\">The 3D view needs a browser with \
         JavaScript.</canvas>\n\
         <div id=\"view-info\" aria-live=\"polite\">&nbsp;</div>\n\
         <p class=\"legend\"><span class=\"sw marker\"></span> markers \
         <span class=\"sw center\"></span> joint centres \
         <span class=\"sw bone\"></span> chain of centres \
         <span class=\"sw flexion\"></span> flexion axes \
         <span class=\"sw abduction\"></span> abduction axes \
         <span class=\"sw ellipsoid\"></span> 95% centre ellipsoids</p>\n</section>\n",
    );
}

/// The fits a joint's quality lists, and its other notes.
struct Quality {
    fits: Vec<FitQuality>,
    notes: Vec<String>,
}

struct FitQuality {
    fit: String,
    method: Option<String>,
    rom_deg: Option<f64>,
    rms_mm: Option<f64>,
    frames_used: Option<u64>,
    frames_skipped: Option<u64>,
    warnings: Vec<String>,
}

fn quality(j: &JointJson) -> Quality {
    let mut q = Quality {
        fits: Vec::new(),
        notes: Vec::new(),
    };
    let items: Vec<&Value> = match &j.quality {
        Some(Value::Array(a)) => a.iter().collect(),
        Some(v @ Value::Object(_)) => vec![v],
        _ => Vec::new(),
    };
    for item in items {
        let Some(obj) = item.as_object() else {
            continue;
        };
        let f = |k: &str| obj.get(k).and_then(Value::as_f64);
        let u = |k: &str| obj.get(k).and_then(Value::as_u64);
        let s = |k: &str| obj.get(k).and_then(Value::as_str).map(str::to_string);
        if obj.contains_key("rom_deg") || obj.contains_key("rms_mm") {
            q.fits.push(FitQuality {
                fit: s("fit")
                    .or_else(|| s("kind"))
                    .unwrap_or_else(|| "fit".into()),
                method: s("method"),
                rom_deg: f("rom_deg"),
                rms_mm: f("rms_mm"),
                frames_used: u("frames_used"),
                frames_skipped: u("frames_skipped"),
                warnings: obj
                    .get("warnings")
                    .and_then(Value::as_array)
                    .map(|w| {
                        w.iter()
                            .filter_map(|x| x.as_str().map(String::from))
                            .collect()
                    })
                    .unwrap_or_default(),
            });
        } else {
            for (k, v) in obj {
                match v {
                    Value::String(text) => q.notes.push(format!("{}: {text}", k.replace('_', " "))),
                    Value::Number(n) => q.notes.push(format!(
                        "{}: {}",
                        k.replace('_', " "),
                        n.as_f64().map_or(n.to_string(), fmt_num)
                    )),
                    Value::Bool(b) => q.notes.push(format!("{}: {b}", k.replace('_', " "))),
                    _ => {}
                }
            }
        }
    }
    q
}

/// Whether a warning names the joint, by id (`index_pip`) or by name
/// (`index PIP`), as a whole word.
fn mentions(warning: &str, joint: JointId) -> bool {
    let word = |c: Option<char>| c.is_some_and(|c| c.is_alphanumeric() || c == '_');
    [joint.id(), joint_name(joint)].iter().any(|needle| {
        warning.match_indices(needle.as_str()).any(|(at, _)| {
            !word(warning[..at].chars().next_back())
                && !word(warning[at + needle.len()..].chars().next())
        })
    })
}

fn fmt_num(x: f64) -> String {
    if x.is_finite() {
        let s = format!("{x:.3}");
        let s = s.trim_end_matches('0').trim_end_matches('.');
        s.to_string()
    } else {
        "—".into()
    }
}

fn fmt_vec(v: &[f64; 3], decimals: usize) -> String {
    format!("({:.d$}, {:.d$}, {:.d$})", v[0], v[1], v[2], d = decimals)
}

fn fmt_cone(c: &Cone) -> String {
    format!(
        "{:.2}° ({:.2} × {:.2})",
        c.half_angle_deg, c.semi_axes_deg[0], c.semi_axes_deg[1]
    )
}

/// The confidence cells of a joint: centre, flexion, abduction.
fn confidence_cells(j: JointId, conf: Option<&JointConfidence>) -> [String; 3] {
    const NOT: &str = "not computed";
    let Some(c) = conf else {
        let abd = if j.dof() == 2 { NOT } else { "—" };
        return [NOT.into(), NOT.into(), abd.into()];
    };
    let center = c.center.as_ref().map_or(NOT.into(), |e| {
        format!(
            "{:.2} × {:.2} × {:.2}",
            e.semi_axes_mm[0], e.semi_axes_mm[1], e.semi_axes_mm[2]
        )
    });
    let flexion = c.flexion.as_ref().map_or(NOT.into(), fmt_cone);
    let abduction = match &c.abduction {
        Some(a) => fmt_cone(a),
        None if j.dof() == 2 => NOT.into(),
        None => "—".into(),
    };
    [center, flexion, abduction]
}

/// One value per fit: alone when there is one fit, else labelled by fit.
fn per_fit(
    fits: &[FitQuality],
    value: impl Fn(&FitQuality) -> Option<f64>,
    decimals: usize,
) -> String {
    let present: Vec<(&str, f64)> = fits
        .iter()
        .filter_map(|f| value(f).map(|v| (f.fit.as_str(), v)))
        .collect();
    match present.as_slice() {
        [] => "—".into(),
        [(_, v)] => format!("{v:.decimals$}"),
        many => many
            .iter()
            .map(|(fit, v)| format!("{v:.decimals$} <i>{}</i>", short_fit(fit)))
            .collect::<Vec<_>>()
            .join("<br>"),
    }
}

/// `flexion axis, flexion-only frames` → `flexion axis`.
fn short_fit(fit: &str) -> String {
    esc(fit.split(',').next().unwrap_or(fit).trim())
}

/// `°` for degrees, ` mm` for millimetres: what follows a number.
fn unit_sign(unit: &str) -> String {
    match unit {
        "deg" => "°".into(),
        other => format!(" {}", esc(other)),
    }
}

fn table(out: &mut String, model: &ModelJson) {
    out.push_str(
        "<section id=\"table\">\n<h2>Joints</h2>\n<p class=\"note\">In the lab at the \
         reference frame. <i>f</i>: flexion, <i>a</i>: abduction. Confidence regions are \
         95%: the centre's ellipsoid by its semi-axes, each axis's cone by its half-angle \
         (and both semi-axes). The expected error is the range-of-motion gate's, for the \
         range and noise this fit saw.</p>\n<div class=\"scroll\"><table id=\"joints\">\n\
         <thead><tr><th>joint</th><th>centre (mm)</th><th>axes</th>\
         <th>centre 95% (mm)</th><th>axis 95% cones</th><th>RoM (deg)</th>\
         <th>residual RMS (mm)</th><th>expected error / target</th><th>warnings</th></tr>\
         </thead>\n<tbody>\n",
    );
    for j in JointId::all() {
        let id = j.id();
        let name = joint_name(j);
        let Some(jj) = model.joints.get(&id) else {
            let _ = writeln!(
                out,
                "<tr class=\"joint missing\" data-joint=\"{id}\"><th scope=\"row\">{}</th>\
                 <td colspan=\"8\">not in the model</td></tr>",
                esc(&name)
            );
            continue;
        };
        let q = quality(jj);
        let [center_region, flexion_cone, abduction_cone] =
            confidence_cells(j, jj.confidence.as_ref());
        let mut axes = format!("<i>f</i> {}", fmt_vec(&jj.axes.flexion, 3));
        let mut cones = if j.dof() == 2 {
            format!("<i>f</i> {}", esc(&flexion_cone))
        } else {
            esc(&flexion_cone)
        };
        if let Some(a) = jj.axes.abduction {
            let _ = write!(axes, "<br><i>a</i> {}", fmt_vec(&a, 3));
        }
        if j.dof() == 2 {
            let _ = write!(cones, "<br><i>a</i> {}", esc(&abduction_cone));
        }
        let mut rom = per_fit(&q.fits, |f| f.rom_deg, 1);
        if q.fits.is_empty() && !jj.rom_check.is_empty() {
            rom = jj
                .rom_check
                .iter()
                .map(|c| format!("{:.1}", c.rom_deg))
                .collect::<Vec<_>>()
                .join("<br>");
        }
        let rms = per_fit(&q.fits, |f| f.rms_mm, 2);
        let gate = if jj.rom_check.is_empty() {
            "—".to_string()
        } else {
            jj.rom_check
                .iter()
                .map(|c| {
                    let pass = c.expected_error <= c.target;
                    format!(
                        "<span class=\"{}\">{} {:.2} / {}{}</span>",
                        if pass { "pass" } else { "miss" },
                        short_fit(&c.quantity),
                        c.expected_error,
                        fmt_num(c.target),
                        unit_sign(&c.unit)
                    )
                })
                .collect::<Vec<_>>()
                .join("<br>")
        };
        let n_warn = model.warnings.iter().filter(|w| mentions(w, j)).count();
        let _ = writeln!(
            out,
            "<tr class=\"joint\" data-joint=\"{id}\"><th scope=\"row\">\
             <a href=\"#j-{id}\">{}</a></th><td class=\"num\">{}</td><td class=\"num\">{axes}</td>\
             <td class=\"num\">{}</td><td class=\"num\">{cones}</td><td class=\"num\">{rom}</td>\
             <td class=\"num\">{rms}</td><td class=\"num\">{gate}</td>\
             <td class=\"num{}\"><a href=\"#j-{id}\">{n_warn}</a></td></tr>",
            esc(&name),
            fmt_vec(&jj.center, 1),
            esc(&center_region),
            if n_warn > 0 { " warn" } else { "" },
        );
    }
    out.push_str("</tbody>\n</table></div>\n</section>\n");
}

fn details(out: &mut String, cal: &Calibration) {
    let model = &cal.model;
    out.push_str("<section id=\"details\">\n<h2>Each joint</h2>\n");
    for j in JointId::all() {
        let id = j.id();
        let name = joint_name(j);
        let _ = writeln!(
            out,
            "<section class=\"joint\" id=\"j-{id}\">\n<h3>{} <code>{id}</code></h3>",
            esc(&name)
        );
        if let Some(jj) = model.joints.get(&id) {
            let q = quality(jj);
            let _ = writeln!(
                out,
                "<p class=\"where\">{} → {}; centre {} mm in the lab, {} mm in {}.</p>",
                esc(&jj.parent),
                esc(&jj.child),
                fmt_vec(&jj.center, 2),
                fmt_vec(&jj.center_in_parent, 2),
                esc(&jj.parent)
            );
            out.push_str("<ul class=\"fits\">\n");
            for f in &q.fits {
                let mut line = format!("<strong>{}</strong>", esc(&f.fit));
                if let Some(m) = &f.method {
                    let _ = write!(line, ", {}", esc(m));
                }
                if let Some(n) = f.frames_used {
                    let _ = write!(line, ", {n} frames");
                }
                if let Some(n) = f.frames_skipped.filter(|&n| n > 0) {
                    let _ = write!(line, " ({n} skipped)");
                }
                if let Some(r) = f.rom_deg {
                    let _ = write!(line, ", RoM {r:.1}°");
                }
                if let Some(r) = f.rms_mm {
                    let _ = write!(line, ", residual RMS {r:.2} mm");
                }
                let _ = writeln!(out, "<li>{line}</li>");
                // A fit's warning that the model repeats is listed below, once.
                for w in f
                    .warnings
                    .iter()
                    .filter(|w| !model.warnings.iter().any(|m| m.contains(*w)))
                {
                    let _ = writeln!(out, "<li class=\"warn\">{}</li>", esc(w));
                }
            }
            for n in &q.notes {
                let _ = writeln!(out, "<li>{}</li>", esc(n));
            }
            for c in &jj.rom_check {
                let pass = c.expected_error <= c.target;
                let mut line = format!("gate, {}: RoM {:.1}°", esc(&c.quantity), c.rom_deg);
                if let Some(a) = c.abduction_rom_deg {
                    let _ = write!(line, " (abduction {a:.1}°)");
                }
                let _ = write!(
                    line,
                    ", noise σ {:.2} mm over {} frames: expected error {:.2}{} against a target \
                     of {}{}",
                    c.noise_sd_mm,
                    c.frames,
                    c.expected_error,
                    unit_sign(&c.unit),
                    fmt_num(c.target),
                    unit_sign(&c.unit)
                );
                if let Some(r) = c.rom_needed_deg {
                    let _ = write!(line, "; {r:.0}° of flexion would meet it");
                }
                let _ = writeln!(
                    out,
                    "<li class=\"{}\">{line}</li>",
                    if pass { "pass" } else { "miss" }
                );
            }
            out.push_str("</ul>\n");
        } else {
            out.push_str("<p>Not in the model.</p>\n");
        }
        let mentioned: Vec<&String> = model.warnings.iter().filter(|w| mentions(w, j)).collect();
        if !mentioned.is_empty() {
            out.push_str("<ul class=\"warnings\">\n");
            for w in mentioned {
                let _ = writeln!(out, "<li>{}</li>", esc(w));
            }
            out.push_str("</ul>\n");
        }
        let series: Vec<&ResidualSeries> = cal.residuals.iter().filter(|r| r.joint == j).collect();
        plot(out, &name, &series, cal.rate_hz);
        out.push_str("</section>\n");
    }
    out.push_str("</section>\n");
}

/// A series reduced to at most `max_points` (frame, value) points: bins of
/// consecutive frames, each at its largest present value, `None` where a bin
/// has none.
fn downsample(values: &[Option<f64>], max_points: usize) -> Vec<(f64, Option<f64>)> {
    let n = values.len();
    if n <= max_points || max_points == 0 {
        return values
            .iter()
            .enumerate()
            .map(|(i, v)| (i as f64, *v))
            .collect();
    }
    (0..max_points)
        .map(|k| {
            let (lo, hi) = (k * n / max_points, (k + 1) * n / max_points);
            let top = values[lo..hi]
                .iter()
                .flatten()
                .copied()
                .filter(|v| v.is_finite())
                .fold(None, |m: Option<f64>, v| Some(m.map_or(v, |m| m.max(v))));
            ((lo + hi - 1) as f64 / 2.0, top)
        })
        .collect()
}

/// A round tick step giving about `target` intervals over `range`.
fn tick_step(range: f64, target: f64) -> f64 {
    if !(range > 0.0 && range.is_finite()) {
        return 1.0;
    }
    let raw = range / target;
    let mag = 10f64.powf(raw.log10().floor());
    let norm = raw / mag;
    let nice = if norm <= 1.0 {
        1.0
    } else if norm <= 2.0 {
        2.0
    } else if norm <= 5.0 {
        5.0
    } else {
        10.0
    };
    nice * mag
}

fn tick_label(v: f64, step: f64) -> String {
    let decimals = if step >= 1.0 {
        0
    } else {
        (-step.log10()).ceil() as usize
    };
    format!("{v:.decimals$}")
}

const PLOT_COLORS: [&str; 4] = ["#1f6fb4", "#d0562a", "#2a9d5b", "#8a4fbf"];

/// An inline SVG of one joint's residual series over time.
fn plot(out: &mut String, name: &str, series: &[&ResidualSeries], rate_hz: f64) {
    const W: f64 = 960.0;
    const L: f64 = 52.0;
    const R: f64 = 14.0;
    const B: f64 = 36.0;
    /// The height of the data area, px.
    const DATA_H: f64 = 140.0;
    /// One legend line per series above the data.
    const LEGEND_LINE: f64 = 15.0;
    if series.is_empty() {
        out.push_str("<p class=\"noplot\">No residual series for this joint.</p>\n");
        return;
    }
    let top = 8.0 + LEGEND_LINE * series.len() as f64;
    let height = top + DATA_H + B;
    let rate = if rate_hz > 0.0 && rate_hz.is_finite() {
        rate_hz
    } else {
        1.0
    };
    let n = series.iter().map(|s| s.values_mm.len()).max().unwrap_or(0);
    let t_max = (n.saturating_sub(1) as f64 / rate).max(1.0 / rate);
    let y_data = series
        .iter()
        .flat_map(|s| s.values_mm.iter().flatten())
        .copied()
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::max);
    let y_step = tick_step(if y_data > 0.0 { y_data } else { 1.0 }, 4.0);
    let y_max = ((if y_data > 0.0 { y_data } else { 1.0 }) / y_step).ceil() * y_step;
    let x_step = tick_step(t_max, 8.0);
    let px = |t: f64| L + (W - L - R) * t / t_max;
    let py = |v: f64| height - B - (height - top - B) * v / y_max;
    let _ = writeln!(
        out,
        "<svg class=\"plot\" viewBox=\"0 0 {W} {height}\" width=\"{W}\" height=\"{height}\" role=\"img\" \
         aria-label=\"{} residual over time\">",
        esc(name)
    );
    // Grid and ticks.
    out.push_str("<g class=\"grid\">");
    let mut v = 0.0;
    while v <= y_max + y_step * 1e-9 {
        let y = py(v);
        let _ = write!(
            out,
            "<line x1=\"{L}\" x2=\"{:.1}\" y1=\"{y:.1}\" y2=\"{y:.1}\"/>\
             <text class=\"ytick\" x=\"{:.1}\" y=\"{:.1}\">{}</text>",
            W - R,
            L - 6.0,
            y + 4.0,
            tick_label(v, y_step)
        );
        v += y_step;
    }
    let mut t = 0.0;
    while t <= t_max + x_step * 1e-9 {
        let x = px(t);
        let _ = write!(
            out,
            "<line x1=\"{x:.1}\" x2=\"{x:.1}\" y1=\"{top}\" y2=\"{:.1}\"/>\
             <text class=\"xtick\" x=\"{x:.1}\" y=\"{:.1}\">{}</text>",
            height - B,
            height - B + 15.0,
            tick_label(t, x_step)
        );
        t += x_step;
    }
    out.push_str("</g>\n");
    let _ = writeln!(
        out,
        "<text class=\"xlabel\" x=\"{:.1}\" y=\"{:.1}\">time (s)</text>\
         <text class=\"ylabel\" transform=\"translate(14 {:.1}) rotate(-90)\">residual (mm)</text>",
        L + (W - L - R) / 2.0,
        height - 4.0,
        top + (height - top - B) / 2.0
    );
    for (k, s) in series.iter().enumerate() {
        let color = PLOT_COLORS[k % PLOT_COLORS.len()];
        let mut d = String::new();
        let mut run = 0usize;
        for (frame, value) in downsample(&s.values_mm, MAX_PLOT_POINTS) {
            match value.filter(|v| v.is_finite()) {
                Some(v) => {
                    let (x, y) = (px(frame / rate), py(v));
                    if run == 0 {
                        let _ = write!(d, "M{x:.1} {y:.1}");
                    } else {
                        let _ = write!(d, "L{x:.1} {y:.1}");
                    }
                    run += 1;
                }
                None => {
                    if run == 1 {
                        d.push_str("l0 0");
                    }
                    run = 0;
                }
            }
        }
        if run == 1 {
            d.push_str("l0 0");
        }
        let present: Vec<f64> = s.values_mm.iter().flatten().copied().collect();
        let rms = if present.is_empty() {
            "no residuals".to_string()
        } else {
            let ms = present.iter().map(|v| v * v).sum::<f64>() / present.len() as f64;
            format!(
                "RMS {:.2} mm over {} of {} frames",
                ms.sqrt(),
                present.len(),
                s.values_mm.len()
            )
        };
        let label = format!("{} ({}): {rms}", s.fit, s.markers.join(", "));
        if !d.is_empty() {
            let _ = writeln!(
                out,
                "<path class=\"series\" stroke=\"{color}\" d=\"{d}\"><title>{}</title></path>",
                esc(&label)
            );
        }
        let _ = writeln!(
            out,
            "<text class=\"legend\" x=\"{L}\" y=\"{:.1}\" fill=\"{color}\">{}</text>",
            4.0 + LEGEND_LINE * (k + 1) as f64,
            esc(&label)
        );
    }
    out.push_str("</svg>\n");
}

/// The technical frame a segment's markers are given in: its own, or (for
/// a one-marker segment, which has none) its parent's.
fn marker_frame<'a>(model: &'a ModelJson, seg: &str) -> Option<&'a FrameJson> {
    if let Some(f) = model
        .segments
        .get(seg)
        .and_then(|s| s.lab_from_segment.as_ref())
    {
        return Some(f);
    }
    let id = SegmentId::from_id(seg)?;
    let joint = JointId::with_child(id)?;
    model
        .segments
        .get(&joint.parent().id())
        .and_then(|s| s.lab_from_segment.as_ref())
}

fn to_lab(f: &FrameJson, p: &[f64; 3]) -> [f64; 3] {
    std::array::from_fn(|k| f.origin[k] + f.x[k] * p[0] + f.y[k] * p[1] + f.z[k] * p[2])
}

/// Every marker of the model in the lab at the reference frame:
/// (segment id, label, position), segments in the model's order.
fn lab_markers(model: &ModelJson) -> Vec<(String, String, [f64; 3])> {
    let mut out = Vec::new();
    for (seg, s) in &model.segments {
        let Some(frame) = marker_frame(model, seg) else {
            continue;
        };
        for (label, p) in &s.markers {
            out.push((seg.clone(), label.clone(), to_lab(frame, p)));
        }
    }
    out
}

fn round3(p: [f64; 3]) -> Value {
    let r = |x: f64| {
        if x.is_finite() {
            json!((x * 1000.0).round() / 1000.0)
        } else {
            Value::Null
        }
    };
    json!([r(p[0]), r(p[1]), r(p[2])])
}

/// The chains of centres the view draws: for each digit, the wrist, its
/// joints proximal to distal, and the centroid of its tip's markers.
fn chains(model: &ModelJson, markers: &[(String, String, [f64; 3])]) -> Vec<Value> {
    use crate::model::Finger;
    let mut digits: Vec<(String, Vec<JointId>, SegmentId)> = vec![(
        "thumb".into(),
        vec![
            JointId::Wrist,
            JointId::ThumbTm,
            JointId::ThumbMcp,
            JointId::ThumbIp,
        ],
        SegmentId::ThumbDp,
    )];
    for f in Finger::ALL {
        digits.push((
            f.name().into(),
            vec![
                JointId::Wrist,
                JointId::Mcp(f),
                JointId::Pip(f),
                JointId::Dip(f),
            ],
            SegmentId::Dp(f),
        ));
    }
    digits
        .into_iter()
        .map(|(digit, joints, tip)| {
            let mut points: Vec<Value> = joints
                .iter()
                .filter_map(|j| model.joints.get(&j.id()))
                .map(|j| round3(j.center))
                .collect();
            let tip_id = tip.id();
            let tip_markers: Vec<[f64; 3]> = markers
                .iter()
                .filter(|(s, _, _)| *s == tip_id)
                .map(|(_, _, p)| *p)
                .collect();
            if !tip_markers.is_empty() {
                let n = tip_markers.len() as f64;
                let c: [f64; 3] =
                    std::array::from_fn(|k| tip_markers.iter().map(|p| p[k]).sum::<f64>() / n);
                points.push(round3(c));
            }
            json!({ "digit": digit, "points": points })
        })
        .collect()
}

/// What the page's script draws, and the model itself.
fn view_data(cal: &Calibration, meta: &ReportMeta) -> Value {
    let model = &cal.model;
    let markers = lab_markers(model);
    let joints: Vec<Value> = JointId::all()
        .into_iter()
        .filter_map(|j| model.joints.get(&j.id()).map(|jj| (j, jj)))
        .map(|(j, jj)| {
            let ellipsoid = jj
                .confidence
                .as_ref()
                .and_then(|c| c.center.as_ref())
                .map(|e| {
                    // Each principal semi-axis as a vector, mm.
                    let axes: Vec<Value> = (0..3)
                        .map(|k| round3(e.directions[k].map(|d| d * e.semi_axes_mm[k])))
                        .collect();
                    Value::Array(axes)
                });
            json!({
                "id": j.id(),
                "name": joint_name(j),
                "center": round3(jj.center),
                "flexion": round3(jj.axes.flexion),
                "abduction": jj.axes.abduction.map(round3),
                "ellipsoid": ellipsoid,
            })
        })
        .collect();
    let markers_json: Vec<Value> = markers
        .iter()
        .map(|(seg, label, p)| json!({ "segment": seg, "label": label, "p": round3(*p) }))
        .collect();
    json!({
        "input": meta.input,
        "handkin_version": meta.handkin_version,
        "side": match model.side { Side::Right => "right", Side::Left => "left" },
        "axis_half_length_mm": AXIS_HALF_LENGTH_MM,
        "markers": markers_json,
        "joints": joints,
        "chains": chains(model, &markers),
        "expected": { "joints": JointId::all().len() },
        "model": model,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calibrate::{CalibrationOptions, calibrate_full};
    use crate::protocol::Protocol;
    use crate::virtual_hand::{SimOptions, VirtualHand, simulate};

    const EVIL: &str = "</script><b>";

    /// A real calibration of a short virtual-hand trial, with a small
    /// bootstrap, plus a marker label and a warning that try to break out
    /// of their elements, and one residual series made long and gappy.
    fn fixture() -> Calibration {
        static CAL: std::sync::OnceLock<Calibration> = std::sync::OnceLock::new();
        CAL.get_or_init(|| {
            let protocol = Protocol::paper42(Side::Right);
            let sim_opts = SimOptions {
                duration_s: 4.0,
                ..SimOptions::default()
            };
            let sim = simulate(&VirtualHand::adult_male_right(), &sim_opts, &protocol)
                .expect("the virtual hand simulates");
            let opts = CalibrationOptions {
                bootstrap: crate::uncertainty::MIN_REPLICATES,
                ..CalibrationOptions::default()
            };
            let mut cal = calibrate_full(&sim.markers, &protocol, &opts)
                .expect("the virtual hand calibrates");
            cal.model
                .segments
                .get_mut("index_mp")
                .expect("the model has the middle phalanx")
                .markers
                .insert(EVIL.to_string(), [1.0, 2.0, 3.0]);
            cal.model
                .warnings
                .push(format!("index PIP: marker {EVIL} & friends < 3"));
            let long = &mut cal.residuals[0].values_mm;
            let n = long.len();
            long.extend((0..5 * n).map(|i| (i % 700 >= 50).then_some(0.5)));
            cal
        })
        .clone()
    }

    fn meta() -> ReportMeta {
        ReportMeta {
            input: "data/<trial> & co.trc".into(),
            protocol: "paper42 (built-in)".into(),
            method: "esm".into(),
            seed: 7,
            bootstrap: 50,
            handkin_version: env!("CARGO_PKG_VERSION").into(),
            command_line: "handkin calibrate 'data/<trial> & co.trc' --report r.html".into(),
        }
    }

    /// The text of the embedded JSON element.
    fn embedded_json(page: &str) -> &str {
        let open = "<script type=\"application/json\" id=\"handkin-data\">";
        let start = page.find(open).expect("the data element") + open.len();
        let len = page[start..].find("</script>").expect("its end");
        &page[start..start + len]
    }

    #[test]
    fn the_page_names_every_joint_and_loads_nothing() {
        let page = html(&fixture(), &meta());
        for j in JointId::all() {
            assert!(
                page.contains(&format!("data-joint=\"{}\"", j.id())),
                "{j} row"
            );
            assert!(
                page.contains(&format!("id=\"j-{}\"", j.id())),
                "{j} section"
            );
        }
        assert_eq!(page.matches("<tr class=\"joint\"").count(), 16);
        assert_eq!(page.matches("<svg class=\"plot\"").count(), 16);
        assert!(!page.contains("http://") && !page.contains("https://"));
        // Every link is to the page itself, and nothing has a source.
        for (at, _) in page.match_indices("href=\"") {
            assert!(page[at + 6..].starts_with('#'), "{}", &page[at..at + 40]);
        }
        assert!(!page.contains(" src="));
        assert!(!page.contains("@import") && !page.contains("url("));
        // Our own script and style cannot end their elements early.
        assert!(!VIEW_JS.contains("</script") && !CSS.contains("</style"));
    }

    #[test]
    fn text_is_escaped_and_the_data_parse_back() {
        let page = html(&fixture(), &meta());
        // The only `</script>` are the three elements' own ends.
        assert_eq!(page.matches("</script>").count(), 3);
        assert!(!page.contains("<b>"));
        assert!(page.contains("&lt;/script&gt;&lt;b&gt;"));
        assert!(page.contains("data/&lt;trial&gt; &amp; co.trc"));
        let data: Value = serde_json::from_str(embedded_json(&page)).expect("the data parse");
        assert_eq!(data["joints"].as_array().map(Vec::len), Some(16));
        assert!(
            data["markers"]
                .as_array()
                .expect("markers")
                .iter()
                .any(|m| m["label"] == EVIL)
        );
        assert_eq!(data["input"], "data/<trial> & co.trc");
        let model: ModelJson =
            serde_json::from_value(data["model"].clone()).expect("the model parses back");
        let cal = fixture();
        assert_eq!(model.warnings, cal.model.warnings);
        assert_eq!(model.joints.len(), 16);
        // Numbers come back to within serde_json's parsing (an ulp).
        let (back, orig) = (
            &model.joints["index_pip"].rom_check,
            &cal.model.joints["index_pip"].rom_check,
        );
        assert_eq!(back.len(), orig.len());
        for (b, o) in back.iter().zip(orig) {
            assert_eq!(b.quantity, o.quantity);
            assert!((b.expected_error - o.expected_error).abs() <= 1e-12 * o.expected_error.abs());
        }
        // The paper's 42 markers, and the extra one.
        assert_eq!(data["markers"].as_array().map(Vec::len), Some(43));
        assert_eq!(data["chains"].as_array().map(Vec::len), Some(5));
        for c in data["chains"].as_array().expect("chains") {
            assert_eq!(c["points"].as_array().map(Vec::len), Some(5), "{c}");
        }
    }

    #[test]
    fn without_a_bootstrap_the_regions_say_not_computed() {
        let mut cal = fixture();
        cal.model.bootstrap = None;
        for j in cal.model.joints.values_mut() {
            j.confidence = None;
        }
        let page = html(
            &cal,
            &ReportMeta {
                bootstrap: 0,
                ..meta()
            },
        );
        assert!(page.contains("off (--bootstrap 0)"));
        // Each joint's centre and flexion cone, and the 2-DoF joints' abduction cones.
        assert_eq!(page.matches("not computed").count(), 16 * 2 + 6);
        let data: Value = serde_json::from_str(embedded_json(&page)).expect("the data parse");
        assert!(
            data["joints"]
                .as_array()
                .expect("joints")
                .iter()
                .all(|j| j["ellipsoid"].is_null())
        );
    }

    #[test]
    fn one_marker_segments_are_placed_through_their_parents_frame() {
        let model = fixture().model;
        assert!(model.segments["index_dp"].lab_from_segment.is_none());
        let markers = lab_markers(&model);
        let parent = model.segments["index_mp"]
            .lab_from_segment
            .as_ref()
            .expect("the middle phalanx has a frame");
        let (label, local) = model.segments["index_dp"]
            .markers
            .iter()
            .next()
            .expect("the tip has a marker");
        let placed = markers
            .iter()
            .find(|(s, l, _)| s == "index_dp" && l == label)
            .expect("the tip marker is drawn");
        assert_eq!(placed.2, to_lab(parent, local));
        // Every marker of the model is drawn.
        let total: usize = model.segments.values().map(|s| s.markers.len()).sum();
        assert_eq!(markers.len(), total);
    }

    #[test]
    fn warnings_go_to_the_joints_they_name() {
        use crate::model::Finger::{Index, Middle};
        assert!(mentions(
            "index PIP: flexion range 6 deg",
            JointId::Pip(Index)
        ));
        assert!(mentions("index_dip axis: 68 deg", JointId::Dip(Index)));
        assert!(!mentions("index_dip axis: 68 deg", JointId::Pip(Index)));
        assert!(!mentions("index_dip axis: 68 deg", JointId::Dip(Middle)));
        assert!(!mentions("thumb_mcp axis: 3 deg", JointId::ThumbTm));
        assert!(!mentions("a thumb_mcpx label", JointId::ThumbMcp));
        assert!(mentions("from the thumb MCP's axis", JointId::ThumbMcp));
        assert!(mentions("the wrist flexion axis", JointId::Wrist));
    }

    #[test]
    fn long_series_are_reduced_by_their_bins_maxima_and_keep_gaps() {
        let mut values: Vec<Option<f64>> = (0..5000).map(|i| Some((i % 10) as f64)).collect();
        values[2500] = Some(99.0);
        for v in &mut values[4000..4100] {
            *v = None;
        }
        let d = downsample(&values, MAX_PLOT_POINTS);
        assert_eq!(d.len(), MAX_PLOT_POINTS);
        assert!(
            d.iter().any(|(_, v)| *v == Some(99.0)),
            "the spike survives"
        );
        assert_eq!(d.iter().filter(|(_, v)| v.is_none()).count(), 20);
        assert!(d.windows(2).all(|w| w[0].0 < w[1].0));
        let short = downsample(&values[..10], MAX_PLOT_POINTS);
        assert_eq!(short.len(), 10);
    }

    #[test]
    fn the_page_is_quick_to_write() {
        let cal = fixture();
        let start = std::time::Instant::now();
        let page = html(&cal, &meta());
        let took = start.elapsed();
        // Generous for an unoptimised build on a busy machine; the benchmark measures it properly.
        assert!(took.as_secs_f64() < 0.5, "{took:?}");
        // 16 joints × ≤ 1000 points each: the page stays small.
        assert!(page.len() < 2_000_000, "{} bytes", page.len());
    }
}
