//! Marker data to and from numpy arrays, checked.
//!
//! A trial's points cross as one float64 array of shape (frames, markers, 3)
//! in mm, NaN for a missing sample: one allocation each way, no Python
//! object per sample.

use handkin_io::MarkerData;
use nalgebra::Point3;
use numpy::{
    PyArray1, PyArray2, PyArrayDescrMethods, PyArrayMethods, PyReadonlyArray3, PyUntypedArray,
    PyUntypedArrayMethods,
};
use pyo3::prelude::*;

use crate::errors::{Class, error};

/// `[marker][frame]` points as `(frames, markers, 3)` values, row-major.
pub fn points_to_flat(data: &MarkerData) -> Vec<f64> {
    let (nf, nm) = (data.n_frames(), data.n_markers());
    let mut flat = vec![f64::NAN; nf * nm * 3];
    for (m, track) in data.points.iter().enumerate() {
        for (f, p) in track.iter().enumerate() {
            if let Some(p) = p {
                let at = (f * nm + m) * 3;
                flat[at..at + 3].copy_from_slice(&[p.x, p.y, p.z]);
            }
        }
    }
    flat
}

/// Checks that `obj` is a float64 numpy array of shape (frames, markers, 3)
/// with at least one frame and `n_markers` markers, and reads it as
/// `[marker][frame]` points: a sample of three NaN is missing; a sample with
/// some but not all NaN, or with an infinite value, is refused.
pub fn points_from_array(
    py: Python<'_>,
    obj: &Bound<'_, PyAny>,
    n_markers: usize,
) -> PyResult<Vec<Vec<Option<Point3<f64>>>>> {
    let Ok(untyped) = obj.cast::<PyUntypedArray>() else {
        let kind = obj.get_type().name()?;
        return Err(error(
            py,
            Class::Dtype,
            format!(
                "points must be a numpy float64 array of shape (frames, markers, 3), not {kind}; \
                 use numpy.asarray(points, dtype=numpy.float64)"
            ),
        ));
    };
    let dtype = untyped.dtype();
    if !dtype.is_equiv_to(&numpy::dtype::<f64>(py)) {
        return Err(error(
            py,
            Class::Dtype,
            format!(
                "points must be a float64 array, not {}; convert it with points.astype(numpy.float64)",
                dtype.str()?
            ),
        ));
    }
    let shape = untyped.shape().to_vec();
    if shape.len() != 3 || shape[2] != 3 {
        return Err(error(
            py,
            Class::Input,
            format!(
                "points must have shape (frames, markers, 3), not {}",
                shape_text(&shape)
            ),
        ));
    }
    let (nf, nm) = (shape[0], shape[1]);
    if nf == 0 {
        return Err(error(
            py,
            Class::Input,
            "points has no frames (shape[0] is 0)",
        ));
    }
    if nm != n_markers {
        return Err(error(
            py,
            Class::Input,
            format!("points has {nm} markers (shape[1]) but {n_markers} labels were given"),
        ));
    }
    let array: PyReadonlyArray3<'_, f64> = untyped.cast::<numpy::PyArray3<f64>>()?.readonly();
    let view = array.as_array();
    let mut points = vec![Vec::with_capacity(nf); nm];
    for f in 0..nf {
        for (m, track) in points.iter_mut().enumerate() {
            let v = [view[[f, m, 0]], view[[f, m, 1]], view[[f, m, 2]]];
            let nans = v.iter().filter(|x| x.is_nan()).count();
            let sample = match nans {
                3 => None,
                0 if v.iter().all(|x| x.is_finite()) => Some(Point3::new(v[0], v[1], v[2])),
                0 => {
                    return Err(error(
                        py,
                        Class::Input,
                        format!(
                            "points[{f}, {m}] is {v:?}: values must be finite (NaN marks a missing sample)"
                        ),
                    ));
                }
                _ => {
                    return Err(error(
                        py,
                        Class::Input,
                        format!(
                            "points[{f}, {m}] is {v:?}: a missing sample is NaN in all three coordinates"
                        ),
                    ));
                }
            };
            track.push(sample);
        }
    }
    Ok(points)
}

fn shape_text(shape: &[usize]) -> String {
    match shape {
        [one] => format!("({one},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(usize::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// A 3-vector as a float64 array of shape (3,).
pub fn vec3<'py>(py: Python<'py>, v: [f64; 3]) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_vec(py, v.to_vec())
}

/// Rows of 3-vectors as a float64 array of shape (rows, 3).
pub fn rows3<'py>(py: Python<'py>, rows: &[[f64; 3]]) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let flat: Vec<f64> = rows.iter().flatten().copied().collect();
    PyArray1::from_vec(py, flat).reshape([rows.len(), 3])
}

/// A series with gaps as a float64 array, NaN where missing.
pub fn series<'py>(py: Python<'py>, values: &[Option<f64>]) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_vec(py, values.iter().map(|v| v.unwrap_or(f64::NAN)).collect())
}
