//! numpy arrays in and out: meshes, points and landmarks checked as the program checks the
//! files it reads (shape, finite coordinates, faces that name existing vertices), each problem a
//! `ValueError` that says what is wrong where.
use glam::DVec3;
use imface_geometry::TriMesh;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

/// A mesh as numpy arrays: `(V, 3)` float64 vertices, `(F, 3)` int64 faces.
pub type MeshArrays<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<i64>>);

/// Signed distances `(N,)` and, when asked for, their gradients `(N, 3)`.
pub type SdfArrays<'py> = (Bound<'py, PyArray1<f64>>, Option<Bound<'py, PyArray2<f64>>>);

/// `mesh` as numpy arrays.
pub fn mesh_to_numpy<'py>(py: Python<'py>, mesh: &TriMesh) -> MeshArrays<'py> {
    (
        to_numpy(py, &mesh.vertices),
        faces_to_numpy(py, &mesh.triangles),
    )
}

/// Distances and gradients (in f32, as the network gives them) as numpy arrays, each distance
/// divided by `scale` and each gradient turned by `turn` (into another frame).
pub fn sdf_to_numpy<'py>(
    py: Python<'py>,
    distances: &[f32],
    gradients: Option<&[[f32; 3]]>,
    scale: f64,
    turn: glam::DQuat,
) -> SdfArrays<'py> {
    let d: Vec<f64> = distances.iter().map(|&x| x as f64 / scale).collect();
    let g = gradients.map(|g| {
        let v: Vec<DVec3> = g
            .iter()
            .map(|g| turn * DVec3::new(g[0] as f64, g[1] as f64, g[2] as f64))
            .collect();
        to_numpy(py, &v)
    });
    (PyArray1::from_vec(py, d), g)
}

/// `(N, 3)` float64 rows as points; `what` names the array in errors.
pub fn points(a: &PyReadonlyArray2<'_, f64>, what: &str) -> PyResult<Vec<DVec3>> {
    let v = a.as_array();
    if v.ncols() != 3 {
        return Err(PyValueError::new_err(format!(
            "{what}: expected an (N, 3) array, got shape {:?}",
            v.shape()
        )));
    }
    let points: Vec<DVec3> = v
        .rows()
        .into_iter()
        .map(|r| DVec3::new(r[0], r[1], r[2]))
        .collect();
    if let Some(i) = points.iter().position(|p| !p.is_finite()) {
        return Err(PyValueError::new_err(format!(
            "{what}: row {i} is not finite ({:?})",
            points[i].to_array()
        )));
    }
    Ok(points)
}

/// A mesh from `(V, 3)` vertices and `(F, 3)` vertex indices; `what` names it in errors.
pub fn mesh(
    vertices: &PyReadonlyArray2<'_, f64>,
    faces: &PyReadonlyArray2<'_, i64>,
    what: &str,
) -> PyResult<TriMesh> {
    let v = points(vertices, &format!("{what} vertices"))?;
    if v.is_empty() {
        return Err(PyValueError::new_err(format!(
            "{what}: the mesh has no vertices"
        )));
    }
    let f = faces.as_array();
    if f.ncols() != 3 {
        return Err(PyValueError::new_err(format!(
            "{what} faces: expected an (F, 3) array of vertex indices (triangles), got shape {:?}",
            f.shape()
        )));
    }
    if f.nrows() == 0 {
        return Err(PyValueError::new_err(format!(
            "{what}: the mesh has no triangles"
        )));
    }
    let mut triangles = Vec::with_capacity(f.nrows());
    for (i, row) in f.rows().into_iter().enumerate() {
        let mut t = [0u32; 3];
        for k in 0..3 {
            let j = row[k];
            if j < 0 || j as usize >= v.len() {
                return Err(PyValueError::new_err(format!(
                    "{what} faces: face {i} names vertex {j}, but the mesh has {} vertices \
                     (indices from 0)",
                    v.len()
                )));
            }
            t[k] = j as u32;
        }
        triangles.push(t);
    }
    Ok(TriMesh::new(v, triangles))
}

/// `(5, 3)` or `(68, 3)` landmarks.
pub fn landmarks(a: &PyReadonlyArray2<'_, f64>) -> PyResult<Vec<DVec3>> {
    let l = points(a, "landmarks")?;
    if l.len() != 5 && l.len() != 68 {
        return Err(PyValueError::new_err(format!(
            "landmarks: expected 5 (the ImFace set) or 68 (the iBUG set) rows, got {}",
            l.len()
        )));
    }
    Ok(l)
}

/// Points as an `(N, 3)` float64 array.
pub fn to_numpy<'py>(py: Python<'py>, points: &[DVec3]) -> Bound<'py, PyArray2<f64>> {
    let flat: Vec<f64> = points.iter().flat_map(|p| p.to_array()).collect();
    Array2::from_shape_vec((points.len(), 3), flat)
        .expect("three columns")
        .into_pyarray(py)
}

/// Triangles as an `(F, 3)` int64 array.
pub fn faces_to_numpy<'py>(py: Python<'py>, triangles: &[[u32; 3]]) -> Bound<'py, PyArray2<i64>> {
    let flat: Vec<i64> = triangles.iter().flat_map(|t| t.map(|i| i as i64)).collect();
    Array2::from_shape_vec((triangles.len(), 3), flat)
        .expect("three columns")
        .into_pyarray(py)
}

/// Rows of `cols` floats as an `(N, cols)` float64 array.
pub fn rows_to_numpy<'py>(py: Python<'py>, data: &[f32], cols: usize) -> Bound<'py, PyArray2<f64>> {
    let flat: Vec<f64> = data.iter().map(|&x| x as f64).collect();
    Array2::from_shape_vec((data.len() / cols.max(1), cols), flat)
        .expect("whole rows")
        .into_pyarray(py)
}
