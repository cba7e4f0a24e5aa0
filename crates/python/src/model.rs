//! `handkin.Model`: a calibrated hand model, the content of the CLI's model JSON.

use std::path::PathBuf;

use handkin::model::{JointId, JointJson, ModelJson};
use numpy::{PyArray1, PyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::arrays::{rows3, vec3};
use crate::errors::{Class, error};

/// A calibrated hand model: every joint's centre and axes, in the lab at
/// the reference frame and in the parent segment's technical frame, the
/// segments' marker templates, the quality of every fit, the confidence
/// regions and the warnings.
///
/// ``to_dict()`` gives the same content as the model JSON that
/// ``handkin calibrate --out`` writes, and ``save(path)`` writes the same
/// bytes; ``Model.load(path)`` reads such a file back.
#[pyclass(module = "handkin", frozen)]
pub struct Model {
    pub(crate) model: ModelJson,
    /// The model as the CLI writes it, without the final newline.
    text: String,
    /// The file it was loaded from, for messages.
    pub(crate) path: Option<String>,
}

impl Model {
    /// A model from the library's, serialised as the CLI does.
    pub fn new(py: Python<'_>, model: ModelJson, path: Option<String>) -> PyResult<Self> {
        let text = serde_json::to_string_pretty(&model)
            .map_err(|e| error(py, Class::Input, format!("cannot serialise the model: {e}")))?;
        Ok(Self { model, text, path })
    }

    /// How messages name the model: its file, or that it is in memory.
    pub fn name(&self) -> String {
        self.path
            .clone()
            .unwrap_or_else(|| "(a model in memory)".to_string())
    }

    fn joint(&self, py: Python<'_>, joint: &str) -> PyResult<&JointJson> {
        self.model.joints.get(joint).ok_or_else(|| {
            let known = if JointId::from_id(joint).is_some() {
                "this model has no such joint"
            } else {
                "no joint of the hand has that name"
            };
            error(
                py,
                Class::Input,
                format!(
                    "no joint {joint:?} in the model ({known}); its joints: {}",
                    self.joint_ids().join(", ")
                ),
            )
        })
    }

    fn joint_ids(&self) -> Vec<String> {
        JointId::all()
            .into_iter()
            .map(|j| j.id())
            .filter(|id| self.model.joints.contains_key(id))
            .collect()
    }
}

/// Parses a model as the CLI's `angles --model` does.
fn parse(py: Python<'_>, class: Class, text: &str, what: &str) -> PyResult<ModelJson> {
    serde_json::from_str(text)
        .map_err(|e| error(py, class, format!("{what}: not a handkin model file: {e}")))
}

fn check_dof(py: Python<'_>, dof: &str) -> PyResult<()> {
    if dof == "flexion" || dof == "abduction" {
        Ok(())
    } else {
        Err(error(
            py,
            Class::Input,
            format!("unknown axis {dof:?} (expected \"flexion\" or \"abduction\")"),
        ))
    }
}

#[pymethods]
impl Model {
    /// Reads a model file (``handkin calibrate --out hand.json``, or ``save``).
    ///
    /// Raises ``handkin.FileError`` if it cannot be read or is not a model.
    #[staticmethod]
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        let shown = path.display().to_string();
        let text = py.detach(|| std::fs::read_to_string(&path)).map_err(|e| {
            error(
                py,
                Class::File,
                format!("cannot read the model {shown}: {e}"),
            )
        })?;
        let model = parse(py, Class::File, &text, &shown)?;
        Model::new(py, model, Some(shown))
    }

    /// Builds a model from a dict of the model file's content (``to_dict()``).
    #[staticmethod]
    fn from_dict(py: Python<'_>, content: &Bound<'_, PyDict>) -> PyResult<Self> {
        let text: String = py
            .import("json")?
            .call_method1("dumps", (content,))?
            .extract()?;
        let model = parse(py, Class::Input, &text, "the dict")?;
        Model::new(py, model, None)
    }

    /// The model as a dict: the same content as the CLI's model JSON.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        py.import("json")?
            .call_method1("loads", (self.text.as_str(),))
    }

    /// The model JSON as the CLI writes it (without the final newline).
    fn to_json(&self) -> String {
        self.text.clone()
    }

    /// Writes the model file: the same bytes as ``handkin calibrate --out``.
    /// The file is written beside its place and renamed, so that a reader
    /// never sees half of it.
    ///
    /// Raises ``handkin.FileError`` if it cannot be written.
    fn save(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        let bytes = format!("{}\n", self.text);
        let result = py.detach(|| write_whole(&path, bytes.as_bytes()));
        result.map_err(|e| error(py, Class::File, e))
    }

    /// The joint's centre, mm: a float64 array of shape (3,), in the lab at
    /// the reference frame, or with ``in_parent=True`` in the parent
    /// segment's technical frame.
    #[pyo3(signature = (joint, *, in_parent = false))]
    fn center<'py>(
        &self,
        py: Python<'py>,
        joint: &str,
        in_parent: bool,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let j = self.joint(py, joint)?;
        Ok(vec3(
            py,
            if in_parent {
                j.center_in_parent
            } else {
                j.center
            },
        ))
    }

    /// The joint's ``"flexion"`` or ``"abduction"`` axis, a unit vector: a
    /// float64 array of shape (3,), in the lab at the reference frame, or
    /// with ``in_parent=True`` in the parent segment's technical frame.
    /// Positive rotation about the flexion axis flexes the joint; about the
    /// abduction axis (2-DoF joints only) it moves the segment radially.
    #[pyo3(signature = (joint, dof = "flexion", *, in_parent = false))]
    fn axis<'py>(
        &self,
        py: Python<'py>,
        joint: &str,
        dof: &str,
        in_parent: bool,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        check_dof(py, dof)?;
        let j = self.joint(py, joint)?;
        let axes = if in_parent {
            &j.axes_in_parent
        } else {
            &j.axes
        };
        let v = if dof == "flexion" {
            Some(axes.flexion)
        } else {
            axes.abduction
        };
        let v = v.ok_or_else(|| {
            error(
                py,
                Class::Input,
                format!("{joint} is a hinge: it has a flexion axis only"),
            )
        })?;
        Ok(vec3(py, v))
    }

    /// The 95% confidence ellipsoid of the joint's centre, or None when the
    /// calibration ran no bootstrap: a dict with ``semi_axes_mm`` (3,),
    /// largest first, ``directions`` (3, 3), one unit semi-axis per row,
    /// ``covariance_mm2`` (3, 3), ``noise_bias_mm`` (3,) and ``radius2``
    /// (the squared Mahalanobis radius), all in the lab.
    fn center_region<'py>(
        &self,
        py: Python<'py>,
        joint: &str,
    ) -> PyResult<Option<Bound<'py, PyDict>>> {
        let j = self.joint(py, joint)?;
        let Some(e) = j.confidence.as_ref().and_then(|c| c.center.as_ref()) else {
            return Ok(None);
        };
        let d = PyDict::new(py);
        d.set_item("semi_axes_mm", vec3(py, e.semi_axes_mm))?;
        d.set_item("directions", rows3(py, &e.directions)?)?;
        d.set_item("covariance_mm2", rows3(py, &e.covariance_mm2)?)?;
        d.set_item("noise_bias_mm", vec3(py, e.noise_bias_mm))?;
        d.set_item("radius2", e.radius2)?;
        Ok(Some(d))
    }

    /// The 95% confidence cone of the joint's ``"flexion"`` or
    /// ``"abduction"`` axis, or None when the calibration ran no bootstrap:
    /// a dict with ``half_angle_deg``, ``semi_axes_deg`` (2,), larger first,
    /// ``directions`` (2, 3), the unit directions of the semi-axes (normal
    /// to the axis, in the lab), and ``noise_bias_deg``.
    #[pyo3(signature = (joint, dof = "flexion"))]
    fn axis_region<'py>(
        &self,
        py: Python<'py>,
        joint: &str,
        dof: &str,
    ) -> PyResult<Option<Bound<'py, PyDict>>> {
        check_dof(py, dof)?;
        let j = self.joint(py, joint)?;
        let cone = j.confidence.as_ref().and_then(|c| {
            if dof == "flexion" {
                c.flexion.as_ref()
            } else {
                c.abduction.as_ref()
            }
        });
        let Some(c) = cone else {
            return Ok(None);
        };
        let d = PyDict::new(py);
        d.set_item("half_angle_deg", c.half_angle_deg)?;
        d.set_item(
            "semi_axes_deg",
            PyArray1::from_vec(py, c.semi_axes_deg.to_vec()),
        )?;
        let directions: Bound<'py, PyArray2<f64>> = rows3(py, &c.directions)?;
        d.set_item("directions", directions)?;
        d.set_item("noise_bias_deg", c.noise_bias_deg)?;
        Ok(Some(d))
    }

    /// The joints' ids (``"wrist"``, ``"thumb_tm"``, ``"index_mcp"``, ...),
    /// proximal to distal, thumb first.
    #[getter]
    fn joints(&self) -> Vec<String> {
        self.joint_ids()
    }

    /// ``"right"`` or ``"left"``.
    #[getter]
    fn side(&self) -> &'static str {
        handkin::commands::side_name(self.model.side)
    }

    /// The estimator (``"esm"``, ``"cfs"``, ``"geometric"``, ``"chain"``;
    /// ``"truth"`` for a simulation's truth).
    #[getter]
    fn method(&self) -> String {
        self.model.method.clone()
    }

    /// The protocol's name.
    #[getter]
    fn protocol(&self) -> String {
        self.model.protocol.clone()
    }

    /// The 0-based frame of the trial at which lab coordinates are given.
    #[getter]
    fn reference_frame(&self) -> usize {
        self.model.reference_frame
    }

    /// The calibration's warnings, each once.
    #[getter]
    fn warnings(&self) -> Vec<String> {
        self.model.warnings.clone()
    }

    /// The handkin version that made the model.
    #[getter]
    fn handkin_version(&self) -> String {
        self.model.handkin_version.clone()
    }

    /// The file the model was loaded from, or None.
    #[getter]
    fn path(&self) -> Option<String> {
        self.path.clone()
    }

    fn __repr__(&self) -> String {
        format!(
            "<handkin.Model: {} hand, method {}, protocol {}, {} joints>",
            handkin::commands::side_name(self.model.side),
            self.model.method,
            self.model.protocol,
            self.model.joints.len()
        )
    }
}

/// Writes `bytes` to a temporary file beside `path`, then renames it there.
fn write_whole(path: &std::path::Path, bytes: &[u8]) -> Result<(), String> {
    use std::io::Write as _;
    let shown = path.display();
    let Some(name) = path.file_name() else {
        return Err(format!("{shown}: the output path has no file name"));
    };
    let tmp = path.with_file_name(format!(
        ".{}.{}.tmp",
        name.to_string_lossy(),
        std::process::id()
    ));
    let written = std::fs::File::create(&tmp)
        .and_then(|mut f| f.write_all(bytes).and_then(|()| f.sync_all()))
        .and_then(|()| std::fs::rename(&tmp, path));
    written.map_err(|e| {
        // Only clutter if it stays.
        let _ = std::fs::remove_file(&tmp);
        format!("cannot write {shown}: {e}")
    })
}
