//! The module's functions: `read`, `calibrate`, `angles`, `center`, `axis`
//! and `simulate`.
//!
//! Each checks its arguments, then does the command line's work on the
//! trial with the GIL released, through the same library functions
//! (`handkin::prepare::prepare`, `handkin::commands::calibrate_trial`,
//! `handkin::commands::measure_trial`, `handkin::joint`), and gives the
//! command line's messages for its errors and warnings.

use std::path::PathBuf;
use std::str::FromStr;

use handkin::calibrate::{BallCenters, CalMethod, CalibrationOptions, HingeAxes, WristAbduction};
use handkin::commands::TrialError;
use handkin::commands::{axis_checks, axis_json, center_checks, center_json, no_region_warning};
use handkin::gate::Targets;
use handkin::model::Side;
use handkin::prepare::{Preparation, prepare};
use handkin::protocol::Protocol;
use handkin::select::FrameRange;
use handkin_fit::{
    AxisMethod, AxisOptions, CenterMethod, CenterOptions, DEFAULT_SEED, EsOptions, Trajectories,
    express_in_segment, track_segment,
};
use handkin_io::MarkerData;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};
use serde_json::Value;

use crate::arrays::{series, vec3};
use crate::errors::{Class, error, from_lib, warn_all, with_context};
use crate::model::Model;
use crate::trial::Trial;

// The signatures below spell the library's defaults as literals, so that
// `help()` shows them; these keep the two equal.
const _: () = assert!(handkin::uncertainty::DEFAULT_REPLICATES == 50);
const _: () = assert!(DEFAULT_SEED == 1212239428);

/// A trial argument: a `Trial`, or the path of a marker file.
enum Input {
    Trial(MarkerData),
    Path(PathBuf),
}

impl Input {
    fn from_py(py: Python<'_>, obj: &Bound<'_, PyAny>) -> PyResult<Self> {
        if let Ok(t) = obj.cast::<Trial>() {
            return Ok(Self::Trial(t.get().data.clone()));
        }
        match obj.extract::<PathBuf>() {
            Ok(p) => Ok(Self::Path(p)),
            Err(_) => Err(error(
                py,
                Class::Input,
                format!(
                    "expected a handkin.Trial or the path of a marker file, not {}",
                    obj.get_type().name()?
                ),
            )),
        }
    }

    /// How the command line names the trial: the path as given, or the
    /// trial's source.
    fn name(&self) -> String {
        match self {
            Self::Trial(d) => d.source.clone(),
            Self::Path(p) => p.display().to_string(),
        }
    }

    /// The trial's data (read without the GIL).
    fn data(self, py: Python<'_>) -> PyResult<MarkerData> {
        match self {
            Self::Trial(d) => Ok(d),
            Self::Path(p) => py
                .detach(|| handkin::trial::read(&p))
                .map_err(|e| from_lib(py, &e)),
        }
    }
}

/// What is done to a trial as it is read: the command line's `--frames`,
/// `--time`, `--keep-faults`, `--fill-gaps` and `--lowpass`.
struct Prep {
    p: Preparation,
}

/// A `(start, stop)` pair, either end None.
type Span<T> = Option<(Option<T>, Option<T>)>;

impl Prep {
    fn new(
        py: Python<'_>,
        lowpass: Option<f64>,
        frames: Span<i64>,
        time: Span<f64>,
        fill_gaps: Option<i64>,
        keep_faults: bool,
    ) -> PyResult<Self> {
        let range = match (frames, time) {
            (Some(_), Some(_)) => {
                return Err(error(
                    py,
                    Class::Input,
                    "frames and time cannot be used together",
                ));
            }
            (Some((a, b)), None) => Some(FrameRange::Frames {
                start: a.map(|a| index(py, "frames", a)).transpose()?,
                end: b.map(|b| index(py, "frames", b)).transpose()?,
            }),
            (None, Some((a, b))) => Some(FrameRange::Time {
                start_s: a,
                end_s: b,
            }),
            (None, None) => None,
        };
        Ok(Self {
            p: Preparation {
                frames: range,
                drop_faults: !keep_faults,
                fill_gaps: fill_gaps.map(|n| index(py, "fill_gaps", n)).transpose()?,
                lowpass_hz: lowpass,
                units: None,
                scale: None,
                faults_in_groups_only: false,
            },
        })
    }

    /// Prepares `data` (without the GIL); `groups` are the segments' markers.
    fn run(
        &self,
        py: Python<'_>,
        data: MarkerData,
        groups: &[Vec<String>],
    ) -> PyResult<handkin::prepare::Prepared> {
        py.detach(|| prepare(data, groups, &self.p))
            .map_err(|e| from_lib(py, &e))
    }
}

fn index(py: Python<'_>, what: &str, v: i64) -> PyResult<usize> {
    usize::try_from(v).map_err(|_| {
        error(
            py,
            Class::Input,
            format!("{what} takes counts of frames, 0 or more, not {v}"),
        )
    })
}

fn count(py: Python<'_>, what: &str, v: i64, max: usize) -> PyResult<usize> {
    let n = index(py, what, v)?;
    if n > max {
        return Err(error(
            py,
            Class::Input,
            format!("{what} {n} is above the cap of {max}"),
        ));
    }
    Ok(n)
}

fn positive(py: Python<'_>, what: &str, v: f64) -> PyResult<f64> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(error(
            py,
            Class::Input,
            format!("{what} {v} must be a positive number"),
        ))
    }
}

/// A seed: a Python int from 0 to 2**64 - 1 (None: `default`).
fn seed_arg(
    py: Python<'_>,
    what: &str,
    v: Option<&Bound<'_, PyAny>>,
    default: u64,
) -> PyResult<u64> {
    match v {
        None => Ok(default),
        Some(v) => v.extract::<u64>().map_err(|_| {
            error(
                py,
                Class::Input,
                format!("{what} must be an integer from 0 to 2**64 - 1, not {v}"),
            )
        }),
    }
}

fn parse<T: FromStr<Err = String>>(py: Python<'_>, text: &str) -> PyResult<T> {
    T::from_str(text).map_err(|e| error(py, Class::Input, e))
}

fn side(py: Python<'_>, text: &str) -> PyResult<Side> {
    match text.to_ascii_lowercase().as_str() {
        "right" => Ok(Side::Right),
        "left" => Ok(Side::Left),
        other => Err(error(
            py,
            Class::Input,
            format!("unknown side {other:?} (expected right or left)"),
        )),
    }
}

/// A protocol file, or the paper's 42 markers; `side` overrides its side.
fn load_protocol(
    py: Python<'_>,
    path: Option<&PathBuf>,
    side_text: Option<&str>,
) -> PyResult<Protocol> {
    let mut p = match path {
        Some(path) => py.detach(|| Protocol::read(path)).map_err(|e| {
            let class = if e.kind() == handkin::ErrorKind::Read {
                Class::File
            } else {
                Class::Protocol
            };
            error(py, class, e.to_string())
        })?,
        None => Protocol::paper42(Side::Right),
    };
    if let Some(s) = side_text {
        p.side = side(py, s)?;
    }
    Ok(p)
}

/// Reads a marker file: C3D, TRC, Qualisys TSV, OptiTrack Motive CSV or
/// plain CSV, chosen by its extension. Coordinates are converted to mm and
/// gaps become NaN. What the reader finds odd in the file is issued as a
/// ``handkin.HandkinWarning`` (and kept in ``Trial.warnings``).
///
/// Raises ``handkin.FileError`` with the reader's message (the file, and
/// where in it) when the file cannot be read.
#[pyfunction]
pub fn read(py: Python<'_>, path: PathBuf) -> PyResult<Trial> {
    let data = Input::Path(path).data(py)?;
    let warnings: Vec<String> = data
        .warnings
        .iter()
        .map(|w| format!("{}: {w}", data.source))
        .collect();
    warn_all(py, &warnings)?;
    Ok(Trial::new(data))
}

/// Calibrates the hand model from one trial in which every joint moves, as
/// ``handkin calibrate`` does, and gives the same model bit for bit.
///
/// ``trial`` is a ``handkin.Trial`` or the path of a marker file;
/// ``protocol`` the path of a marker protocol (TOML), None for the paper's
/// 42 markers. ``method`` is ``"esm"``, ``"cfs"``, ``"geometric"`` or
/// ``"chain"``; None is the command line's default: ``"esm"``, or
/// ``"chain"`` for a protocol the hierarchical calibration cannot serve.
/// ``lowpass`` is a zero-lag low-pass cut-off in Hz, ``bootstrap`` the
/// number of block-bootstrap replicates behind the 95% confidence regions
/// (0 for none), ``seed`` the base seed (None: the command line's,
/// ``handkin.DEFAULT_SEED``).
///
/// The keyword-only options are the command line's other flags:
/// ``side`` (``"right"`` or ``"left"``, overriding the protocol's),
/// ``frames=(start, stop)`` (0-based, stop exclusive, either end None) or
/// ``time=(start_s, stop_s)``, ``fill_gaps`` (the longest gap to fill, in
/// frames), ``keep_faults``, ``target_center_mm``, ``target_axis_deg``,
/// ``free_tm_angle``, ``wrist_abduction`` (``"fitted"`` or ``"paper"``),
/// ``hinge_axes`` (``"rotations"`` or ``"markers"``) and ``ball_centers``
/// (``"poses"`` or ``"markers"``), and ``zero``, the angles' zero the model
/// records: ``"functional"`` (0 where the bones are in line), ``"frame:N"``
/// or ``"static:FILE"``.
///
/// The calibration's warnings are issued as ``handkin.HandkinWarning`` and
/// kept in ``Model.warnings``. Raises ``handkin.FileError``,
/// ``handkin.ProtocolError``, ``handkin.FitError`` or
/// ``handkin.InputError``, with the command line's message. The GIL is
/// released while it works.
#[pyfunction]
#[pyo3(signature = (
    trial, protocol = None, method = None, lowpass = None, bootstrap = 50, seed = None, *,
    side = None, frames = None, time = None, fill_gaps = None, keep_faults = false,
    target_center_mm = None, target_axis_deg = None, free_tm_angle = false,
    wrist_abduction = "fitted", hinge_axes = "rotations", ball_centers = "poses",
    zero = "functional"
))]
#[allow(clippy::too_many_arguments)]
pub fn calibrate(
    py: Python<'_>,
    trial: &Bound<'_, PyAny>,
    protocol: Option<PathBuf>,
    method: Option<&str>,
    lowpass: Option<f64>,
    bootstrap: i64,
    seed: Option<&Bound<'_, PyAny>>,
    side: Option<&str>,
    frames: Span<i64>,
    time: Span<f64>,
    fill_gaps: Option<i64>,
    keep_faults: bool,
    target_center_mm: Option<f64>,
    target_axis_deg: Option<f64>,
    free_tm_angle: bool,
    wrist_abduction: &str,
    hinge_axes: &str,
    ball_centers: &str,
    zero: &str,
) -> PyResult<Model> {
    let input = Input::from_py(py, trial)?;
    let protocol_given = protocol.is_some();
    let protocol = load_protocol(py, protocol.as_ref(), side)?;
    let method = match method {
        Some(m) => parse::<CalMethod>(py, m)?,
        None if protocol.hierarchical_faults().is_empty() => CalMethod::Esm,
        None => CalMethod::Chain,
    };
    let defaults = Targets::default();
    let zero_choice = parse::<handkin::zero::ZeroChoice>(py, zero)?;
    let opts = CalibrationOptions {
        method,
        seed: seed_arg(py, "seed", seed, DEFAULT_SEED)?,
        bootstrap: count(
            py,
            "bootstrap",
            bootstrap,
            handkin::uncertainty::MAX_REPLICATES,
        )?,
        targets: Targets {
            center_mm: positive(
                py,
                "target_center_mm",
                target_center_mm.unwrap_or(defaults.center_mm),
            )?,
            axis_deg: positive(
                py,
                "target_axis_deg",
                target_axis_deg.unwrap_or(defaults.axis_deg),
            )?,
        },
        free_tm_angle,
        wrist_abduction: parse::<WristAbduction>(py, wrist_abduction)?,
        hinge_axes: parse::<HingeAxes>(py, hinge_axes)?,
        ball_centers: parse::<BallCenters>(py, ball_centers)?,
        // As `calibrate --lowpass`: the calibration filters the trial itself,
        // so that each joint's zero comes from the unfiltered samples.
        lowpass_hz: lowpass,
        zero: zero_choice.rule(),
    };
    // As the command line: only the protocol's markers are checked for faults.
    let mut prep = Prep::new(py, None, frames, time, fill_gaps, keep_faults)?;
    prep.p.faults_in_groups_only = true;
    let file = input.name();
    let data = input.data(py)?;
    let data = prep
        .run(py, data, &handkin::prepare::protocol_groups(&protocol))?
        .data;
    // Who set the side, as the command line words it.
    let said_by = if side.is_some() {
        Some("--side")
    } else if protocol_given {
        Some("the protocol")
    } else {
        None
    };
    let result = py.detach(|| handkin::commands::calibrate_trial(&data, &protocol, &opts, said_by));
    let mut cal = match result {
        Ok(cal) => cal,
        Err(TrialError::Refused(e)) => {
            let class = match e.kind() {
                handkin::ErrorKind::Request
                    if method != CalMethod::Chain
                        && protocol.check_hierarchical(&data.source).is_err() =>
                {
                    Class::Protocol
                }
                kind => Class::of(kind),
            };
            return Err(with_context(
                py,
                class,
                &format!("handkin calibrate {file}"),
                &e,
            ));
        }
        Err(TrialError::Side(e)) => {
            return Err(with_context(
                py,
                Class::Protocol,
                &format!("handkin calibrate {file}"),
                &e,
            ));
        }
    };
    if let handkin::zero::ZeroChoice::Static(path) = &zero_choice {
        handkin::zero::set_static(&mut cal.model, path).map_err(|e| {
            with_context(
                py,
                Class::of(e.kind()),
                &format!("handkin calibrate {file} --zero static:{}", path.display()),
                &e,
            )
        })?;
    }
    warn_all(py, &cal.model.warnings)?;
    Model::new(py, cal.model, None)
}

/// Measures every joint's angles in every frame of a trial with a
/// calibrated model, as ``handkin angles`` does.
///
/// ``trial`` is a ``handkin.Trial`` or a marker file's path, ``model`` a
/// ``handkin.Model`` or a model file's path. Returns a dict of float64
/// arrays, one value per frame, degrees from the model's reference pose:
/// ``"time"`` (s from the first frame), then ``"<joint>.flexion"`` for
/// every joint and ``"<joint>.abduction"`` for the 2-DoF joints (the CSV's
/// columns, in its order), NaN where an angle is missing; with
/// ``fill_gaps``, also ``"filled"``: the number of markers filled in each
/// frame. Signs and the order of a 2-DoF joint's rotations are those of
/// ``handkin angles --help``.
///
/// The options are the command line's: ``lowpass``, ``frames``, ``time``,
/// ``fill_gaps``, ``keep_faults`` (see ``calibrate``). Warnings are issued
/// as ``handkin.HandkinWarning``. Raises ``handkin.FileError``,
/// ``handkin.ProtocolError`` (the model's markers are not in the trial, or
/// the trial is of the other hand), ``handkin.FitError`` or
/// ``handkin.InputError``.
#[pyfunction]
#[pyo3(signature = (
    trial, model, *, lowpass = None, frames = None, time = None, fill_gaps = None,
    keep_faults = false
))]
#[allow(clippy::too_many_arguments)]
pub fn angles<'py>(
    py: Python<'py>,
    trial: &Bound<'py, PyAny>,
    model: &Bound<'py, PyAny>,
    lowpass: Option<f64>,
    frames: Span<i64>,
    time: Span<f64>,
    fill_gaps: Option<i64>,
    keep_faults: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let input = Input::from_py(py, trial)?;
    let loaded;
    let model: &Model = if let Ok(m) = model.cast::<Model>() {
        m.get()
    } else {
        let path: PathBuf = model.extract().map_err(|_| {
            error(
                py,
                Class::Input,
                "model must be a handkin.Model or the path of a model file",
            )
        })?;
        loaded = py
            .import("handkin")?
            .getattr("Model")?
            .call_method1("load", (path,))?
            .cast_into::<Model>()?;
        loaded.get()
    };
    // As the command line: only the model's markers are checked for faults.
    let mut prep = Prep::new(py, lowpass, frames, time, fill_gaps, keep_faults)?;
    prep.p.faults_in_groups_only = true;
    let file = input.name();
    let data = input.data(py)?;
    let prepared = prep.run(py, data, &handkin::prepare::model_groups(&model.model))?;
    let name = model.name();
    let result =
        py.detach(|| handkin::commands::measure_trial(&model.model, &prepared.data, &name));
    let angles = match result {
        Ok(a) => a,
        Err(TrialError::Refused(e)) => {
            return Err(with_context(
                py,
                Class::of(e.kind()),
                &format!("handkin angles {file} --model {name}"),
                &e,
            ));
        }
        Err(TrialError::Side(e)) => {
            return Err(with_context(
                py,
                Class::Protocol,
                &format!("handkin angles {file}"),
                &e,
            ));
        }
    };
    let out = PyDict::new(py);
    let n = angles.n_frames;
    let time: Vec<f64> = (0..n).map(|f| f as f64 / angles.rate_hz).collect();
    out.set_item("time", numpy::PyArray1::from_vec(py, time))?;
    for (name, values) in angles.columns() {
        out.set_item(name, series(py, values))?;
    }
    if prep.p.fill_gaps.is_some() {
        let filled: Vec<f64> = (0..n).map(|f| prepared.filled_in_frame(f) as f64).collect();
        out.set_item("filled", numpy::PyArray1::from_vec(py, filled))?;
    }
    warn_all(py, &angles.warnings)?;
    Ok(out)
}

/// Markers given as a list of labels, or as one comma-separated string.
fn labels(py: Python<'_>, what: &str, obj: &Bound<'_, PyAny>) -> PyResult<Vec<String>> {
    let list: Vec<String> = if let Ok(s) = obj.extract::<String>() {
        s.split(',').map(str::to_string).collect()
    } else {
        obj.extract().map_err(|_| {
            error(
                py,
                Class::Input,
                format!("{what} must be a list of marker labels, or one comma-separated string"),
            )
        })?
    };
    Ok(list)
}

fn fit_err(py: Python<'_>, e: handkin_fit::FitError) -> PyErr {
    error(py, Class::Fit, e.to_string())
}

/// The moving markers as the fit saw them (as `fit_cmd::fitted_markers`).
fn fitted_markers(
    py: Python<'_>,
    data: &MarkerData,
    markers: &[String],
    frame: Option<&[String]>,
) -> PyResult<Trajectories> {
    let t = handkin::trial::select(data, markers).map_err(|e| from_lib(py, &e))?;
    let Some(frame) = frame else {
        return Ok(t);
    };
    let frame = handkin::trial::select(data, frame).map_err(|e| from_lib(py, &e))?;
    let seg = track_segment(&frame).map_err(|e| fit_err(py, e))?;
    express_in_segment(&t, &seg).map_err(|e| fit_err(py, e))
}

/// The CLI's JSON as a dict, its 3-vectors (`keys`) as float64 arrays.
fn to_dict<'py>(py: Python<'py>, v: &Value, keys: &[&str]) -> PyResult<Bound<'py, PyDict>> {
    let text = serde_json::to_string(v).map_err(|e| {
        error(
            py,
            Class::Input,
            format!("cannot serialise the result: {e}"),
        )
    })?;
    let d = py
        .import("json")?
        .call_method1("loads", (text,))?
        .cast_into::<PyDict>()?;
    for k in keys {
        if let Some(Value::Array(a)) = v.get(*k) {
            let xs: Vec<f64> = a.iter().filter_map(Value::as_f64).collect();
            if let Ok(x) = <[f64; 3]>::try_from(xs) {
                d.set_item(*k, vec3(py, x))?;
            }
        }
    }
    Ok(d)
}

/// Reads and prepares a single-joint trial: the moving markers are one
/// segment, the frame markers another.
fn single_joint_data(
    py: Python<'_>,
    input: Input,
    prep: &Prep,
    markers: &[String],
    frame: Option<&[String]>,
) -> PyResult<MarkerData> {
    let mut groups = vec![markers.to_vec()];
    groups.extend(frame.map(<[String]>::to_vec));
    let data = input.data(py)?;
    Ok(prep.run(py, data, &groups)?.data)
}

/// Fits the centre of rotation of markers on one segment, as ``handkin
/// center --json`` does; returns its JSON as a dict, with ``center`` and
/// ``center_in_frame`` as float64 arrays (mm).
///
/// ``markers`` are the moving segment's labels (a list, or one
/// comma-separated string); ``frame_markers`` three or more markers of the
/// proximal segment, in whose technical frame the moving markers are fitted
/// (``center`` is then in the lab at the first frame the segment is
/// defined). ``method`` is ``"cfs"``, ``"bcls"``, ``"bcls-direct"``,
/// ``"esm"`` or ``"geometric"``; ``bootstrap`` replicates give a 95%
/// ellipsoid (0: none). ``lowpass``, ``frames``, ``time``, ``fill_gaps``
/// and ``keep_faults`` are as in ``calibrate``. Warnings are issued as
/// ``handkin.HandkinWarning`` and kept in ``"warnings"``.
#[pyfunction]
#[pyo3(signature = (
    trial, markers, frame_markers = None, method = "esm", seed = None, bootstrap = 0, *,
    lowpass = None, frames = None, time = None, fill_gaps = None, keep_faults = false
))]
#[allow(clippy::too_many_arguments)]
pub fn center<'py>(
    py: Python<'py>,
    trial: &Bound<'py, PyAny>,
    markers: &Bound<'py, PyAny>,
    frame_markers: Option<&Bound<'py, PyAny>>,
    method: &str,
    seed: Option<&Bound<'py, PyAny>>,
    bootstrap: i64,
    lowpass: Option<f64>,
    frames: Span<i64>,
    time: Span<f64>,
    fill_gaps: Option<i64>,
    keep_faults: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let input = Input::from_py(py, trial)?;
    let markers = labels(py, "markers", markers)?;
    let frame = frame_markers
        .map(|f| labels(py, "frame_markers", f))
        .transpose()?;
    let method = parse::<CenterMethod>(py, method)?;
    let seed = seed_arg(py, "seed", seed, DEFAULT_SEED)?;
    let bootstrap = count(
        py,
        "bootstrap",
        bootstrap,
        handkin::uncertainty::MAX_REPLICATES,
    )?;
    let prep = Prep::new(py, lowpass, frames, time, fill_gaps, keep_faults)?;
    let file = input.name();
    let data = single_joint_data(py, input, &prep, &markers, frame.as_deref())?;
    let opts = CenterOptions {
        method,
        es: EsOptions {
            seed,
            ..EsOptions::default()
        },
    };
    let frame = frame.as_deref();
    let mut r = py
        .detach(|| handkin::joint::fit_center_in(&data, &markers, frame, &opts))
        .map_err(|e| {
            with_context(
                py,
                Class::of(e.kind()),
                &format!("handkin center {file}"),
                &e,
            )
        })?;
    let fitted = fitted_markers(py, &data, &markers, frame)?;
    let robust = py.detach(|| {
        handkin::calibrate::plausibility::centre_rom_deg(&fitted, &r.fit.center, data.rate_hz)
    });
    let (raw_rom, mut warnings) = center_checks(&data, &mut r, robust);
    let region = if bootstrap > 0 {
        let fit = &r.fit;
        let region = py
            .detach(|| {
                handkin::joint::center_region(&data, &markers, frame, &opts, fit, bootstrap, seed)
            })
            .map_err(|e| from_lib(py, &e))?;
        if region.is_none() {
            warnings.push(no_region_warning(bootstrap));
        }
        region
    } else {
        None
    };
    let v = center_json(&data, &r, region.as_ref(), raw_rom, seed, &warnings);
    warn_all(py, &warnings)?;
    to_dict(py, &v, &["center", "center_in_frame"])
}

/// Fits the hinge axis of rotation of markers on one segment, as ``handkin
/// axis --json`` does; returns its JSON as a dict, with ``point``,
/// ``direction``, ``point_in_frame`` and ``direction_in_frame`` as float64
/// arrays.
///
/// The arguments are those of ``center``; ``method`` is ``"cfs"``,
/// ``"esm"`` or ``"geometric"``.
#[pyfunction]
#[pyo3(signature = (
    trial, markers, frame_markers = None, method = "esm", seed = None, *,
    lowpass = None, frames = None, time = None, fill_gaps = None, keep_faults = false
))]
#[allow(clippy::too_many_arguments)]
pub fn axis<'py>(
    py: Python<'py>,
    trial: &Bound<'py, PyAny>,
    markers: &Bound<'py, PyAny>,
    frame_markers: Option<&Bound<'py, PyAny>>,
    method: &str,
    seed: Option<&Bound<'py, PyAny>>,
    lowpass: Option<f64>,
    frames: Span<i64>,
    time: Span<f64>,
    fill_gaps: Option<i64>,
    keep_faults: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let input = Input::from_py(py, trial)?;
    let markers = labels(py, "markers", markers)?;
    let frame = frame_markers
        .map(|f| labels(py, "frame_markers", f))
        .transpose()?;
    let method = parse::<AxisMethod>(py, method)?;
    let seed = seed_arg(py, "seed", seed, DEFAULT_SEED)?;
    let prep = Prep::new(py, lowpass, frames, time, fill_gaps, keep_faults)?;
    let file = input.name();
    let data = single_joint_data(py, input, &prep, &markers, frame.as_deref())?;
    let opts = AxisOptions {
        method,
        es: EsOptions {
            seed,
            ..EsOptions::default()
        },
        ..AxisOptions::default()
    };
    let frame = frame.as_deref();
    let mut r = py
        .detach(|| handkin::joint::fit_axis_in(&data, &markers, frame, &opts))
        .map_err(|e| with_context(py, Class::of(e.kind()), &format!("handkin axis {file}"), &e))?;
    let fitted = fitted_markers(py, &data, &markers, frame)?;
    let robust = py.detach(|| {
        handkin::calibrate::plausibility::hinge_rom_deg(
            &fitted,
            &r.fit.point,
            &r.fit.direction,
            data.rate_hz,
        )
    });
    let (raw_rom, warnings) = axis_checks(&data, &mut r, robust);
    let v = axis_json(&data, &r, raw_rom, seed, &warnings);
    warn_all(py, &warnings)?;
    to_dict(
        py,
        &v,
        &["point", "direction", "point_in_frame", "direction_in_frame"],
    )
}

/// Simulates a whole-hand trial of the virtual hand, as ``handkin
/// simulate`` does: the paper's 42 markers with ``noise`` mm of random
/// noise on every coordinate and an ``artifact`` mm displacement of the
/// dorsum's markers. Returns ``(trial, truth)``: a ``handkin.Trial`` and
/// the true model as a ``handkin.Model`` (method ``"truth"``).
///
/// ``seed`` seeds the noise (and the coupled motion): the same seed gives
/// the same trial (None: the command line's, 2005). ``noise_model`` is ``"half"`` (uniform ±a/2), ``"full"``
/// (uniform ±a) or ``"gauss"`` (sd a); ``motion`` is ``"phased"`` (the
/// paper's phases, one degree of freedom at a time) or ``"coupled"``
/// (every degree of freedom moving through the whole trial, as ``handkin
/// demo`` uses); ``subject`` draws a varied hand from that seed instead of
/// the adult male hand; ``side`` is ``"right"`` or ``"left"``;
/// ``duration`` is in s and ``rate`` in Hz.
#[pyfunction]
#[pyo3(signature = (
    seed = None, noise = 1.0, artifact = 1.0, *, noise_model = "half", motion = "phased",
    subject = None, side = "right", duration = 15.0, rate = 100.0
))]
#[allow(clippy::too_many_arguments)]
pub fn simulate<'py>(
    py: Python<'py>,
    seed: Option<&Bound<'py, PyAny>>,
    noise: f64,
    artifact: f64,
    noise_model: &str,
    motion: &str,
    subject: Option<&Bound<'py, PyAny>>,
    side: &str,
    duration: f64,
    rate: f64,
) -> PyResult<Bound<'py, PyTuple>> {
    use handkin::virtual_hand::{HandMotion, SimOptions, VirtualHand};
    const _: () = assert!(handkin::virtual_hand::NOMINAL_DURATION_S == 15.0);
    let seed = seed_arg(py, "seed", seed, handkin::virtual_hand::DEFAULT_SEED)?;
    let subject = subject
        .map(|s| seed_arg(py, "subject", Some(s), 0))
        .transpose()?;
    let bad = |m: String| Err(error(py, Class::Input, m));
    if !(noise.is_finite() && noise >= 0.0) {
        return bad(format!(
            "noise must be a finite number of mm, 0 or more, not {noise}"
        ));
    }
    if !artifact.is_finite() {
        return bad(format!(
            "artifact must be a finite number of mm, not {artifact}"
        ));
    }
    positive(py, "duration", duration)?;
    positive(py, "rate", rate)?;
    let frames = duration * rate;
    if frames > 1.0e6 {
        return bad(format!(
            "duration {duration} s at rate {rate} Hz is {frames:.0} frames, above the cap of 1000000"
        ));
    }
    let motion = match motion.to_ascii_lowercase().as_str() {
        "phased" => HandMotion::standard(),
        "coupled" => HandMotion::coupled(seed),
        _ => {
            return bad(format!(
                "unknown motion {motion:?} (expected phased or coupled)"
            ));
        }
    };
    let side = self::side(py, side)?;
    let noise_model = parse::<handkin::sim::NoiseModel>(py, noise_model)?;
    let result = py.detach(|| {
        let mut hand = match subject {
            Some(s) => VirtualHand::subject(s),
            None => VirtualHand::adult_male_right(),
        };
        if side == Side::Left {
            hand = hand.mirrored();
        }
        let opts = SimOptions {
            duration_s: duration,
            rate_hz: rate,
            noise_mm: noise,
            noise_model,
            artifact_mm: artifact,
            seed,
            motion,
        };
        handkin::virtual_hand::simulate(&hand, &opts, &Protocol::paper42(side))
    });
    let sim = result.map_err(|e| from_lib(py, &e))?;
    let trial = Bound::new(py, Trial::new(sim.markers))?;
    let truth = Bound::new(py, Model::new(py, sim.truth, None)?)?;
    PyTuple::new(py, [trial.into_any(), truth.into_any()])
}
