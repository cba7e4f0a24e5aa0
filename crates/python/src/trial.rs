//! `handkin.Trial`: a trial's markers, as read or built from an array.

use handkin_io::{FileFormat, MarkerData, Units};
use numpy::{PyArray1, PyArray3, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::PyDict;

use crate::arrays::{points_from_array, points_to_flat};
use crate::errors::{Class, error};

/// A trial's marker trajectories, in mm.
///
/// Read one with ``handkin.read(path)``, build one from memory with
/// ``Trial.from_array(points, labels, rate_hz)``, or simulate one with
/// ``handkin.simulate()``. A trial is immutable; ``points`` is a read-only
/// float64 array of shape (frames, markers, 3), NaN where a marker was not
/// seen.
#[pyclass(module = "handkin", frozen)]
pub struct Trial {
    pub(crate) data: MarkerData,
    points: PyOnceLock<Py<PyArray3<f64>>>,
}

impl Trial {
    /// A trial holding `data`.
    pub fn new(data: MarkerData) -> Self {
        Self {
            data,
            points: PyOnceLock::new(),
        }
    }
}

#[pymethods]
impl Trial {
    /// Builds a trial from a float64 array of shape (frames, markers, 3) in
    /// mm, NaN (in all three coordinates) where a marker is missing, with one
    /// label per marker and the frame rate in Hz.
    ///
    /// ``source`` names the trial in messages and warnings (None:
    /// ``"<array>"``), and
    /// ``first_frame`` is the number the first frame has in outputs that
    /// name frames (as a file's first frame number).
    ///
    /// Raises ``handkin.DtypeError`` for an array that is not float64,
    /// ``handkin.InputError`` for a wrong shape, infinite values, labels
    /// that do not match the markers or repeat, or a rate that is not a
    /// positive number.
    #[staticmethod]
    #[pyo3(signature = (points, labels, rate_hz, *, source = None, first_frame = 1))]
    fn from_array(
        py: Python<'_>,
        points: &Bound<'_, PyAny>,
        labels: Vec<String>,
        rate_hz: f64,
        source: Option<String>,
        first_frame: i64,
    ) -> PyResult<Self> {
        if !(rate_hz.is_finite() && rate_hz > 0.0) {
            return Err(error(
                py,
                Class::Input,
                format!("rate_hz must be a positive number of Hz, not {rate_hz}"),
            ));
        }
        if labels.is_empty() {
            return Err(error(
                py,
                Class::Input,
                "labels is empty: name every marker",
            ));
        }
        let labels: Vec<String> = labels.iter().map(|l| l.trim().to_string()).collect();
        for (k, l) in labels.iter().enumerate() {
            if l.is_empty() {
                return Err(error(py, Class::Input, format!("labels[{k}] is empty")));
            }
            if let Some(j) = labels[..k].iter().position(|o| o == l) {
                return Err(error(
                    py,
                    Class::Input,
                    format!(
                        "labels[{j}] and labels[{k}] are both {l:?}: each marker needs its own label"
                    ),
                ));
            }
        }
        let points = points_from_array(py, points, labels.len())?;
        Ok(Trial::new(MarkerData {
            source: source.unwrap_or_else(|| "<array>".to_string()),
            labels,
            rate_hz,
            first_frame,
            declared_units: Units::Millimetres,
            points,
            warnings: Vec::new(),
            format: FileFormat::Csv,
            software: None,
        }))
    }

    /// The markers' positions: a read-only float64 array of shape
    /// (frames, markers, 3), mm, NaN where a marker was not seen.
    #[getter]
    fn points<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<f64>>> {
        let array = self.points.get_or_try_init(py, || -> PyResult<_> {
            let data = &self.data;
            let flat = py.detach(|| points_to_flat(data));
            let array = PyArray1::from_vec(py, flat).reshape([
                self.data.n_frames(),
                self.data.n_markers(),
                3,
            ])?;
            let kwargs = PyDict::new(py);
            kwargs.set_item("write", false)?;
            array.call_method("setflags", (), Some(&kwargs))?;
            Ok(array.unbind())
        })?;
        Ok(array.bind(py).clone())
    }

    /// The marker labels, in the order of ``points``' second axis.
    #[getter]
    fn labels(&self) -> Vec<String> {
        self.data.labels.clone()
    }

    /// The frame rate, Hz.
    #[getter]
    fn rate_hz(&self) -> f64 {
        self.data.rate_hz
    }

    /// The length unit the file declared (``"mm"``, ``"cm"`` or ``"m"``);
    /// ``points`` are in mm whatever it says.
    #[getter]
    fn units(&self) -> &'static str {
        self.data.declared_units.symbol()
    }

    /// Where the trial came from (its path as given to ``read``), for messages.
    #[getter]
    fn source(&self) -> String {
        self.data.source.clone()
    }

    /// The file's own number of the first frame (frame index 0).
    #[getter]
    fn first_frame(&self) -> i64 {
        self.data.first_frame
    }

    /// The file's format: ``"TRC"``, ``"C3D"``, ``"Qualisys TSV"``, ``"CSV"``
    /// or ``"Motive CSV"`` (a trial built from an array says ``"CSV"``).
    #[getter]
    fn format(&self) -> &'static str {
        self.data.format.name()
    }

    /// The program that wrote the file, if the file says.
    #[getter]
    fn software(&self) -> Option<String> {
        self.data.software.clone()
    }

    /// What the reader found odd in the file, one sentence each.
    #[getter]
    fn warnings(&self) -> Vec<String> {
        self.data.warnings.clone()
    }

    /// The number of frames.
    #[getter]
    fn n_frames(&self) -> usize {
        self.data.n_frames()
    }

    /// The number of markers.
    #[getter]
    fn n_markers(&self) -> usize {
        self.data.n_markers()
    }

    /// Each frame's time from the first frame, s: a float64 array.
    #[getter]
    fn time<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let d = &self.data;
        PyArray1::from_vec(py, (0..d.n_frames()).map(|k| d.time_of(k)).collect())
    }

    fn __len__(&self) -> usize {
        self.data.n_frames()
    }

    fn __repr__(&self) -> String {
        format!(
            "<handkin.Trial {:?}: {} frames at {} Hz, {} markers>",
            self.data.source,
            self.data.n_frames(),
            self.data.rate_hz,
            self.data.n_markers()
        )
    }
}
