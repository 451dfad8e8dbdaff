//! `cmws._cmws`: the Python bindings of cmws (the package `cmws` re-exports them). Designs
//! and their sensors, pipelines reconstructing frames held in numpy arrays, and the readers
//! of cmws's FITS cubes and Parquet tables. Heavy calls release the GIL and run on rayon;
//! bad input raises `cmws.InputError` (a `ValueError`) with the CLI's message.

use cmws::design::Design as DesignConfig;
use cmws::io::pixels::{Pixels, U16Be};
use cmws::pipeline::in_memory::InMemory;
use cmws::pipeline::{Overrides, PipelineConfig};
use cmws::sensing::{Optics, ResponseMatrix, Sensor as SensorModel};
use ndarray::{Array2, ArrayView3, Axis};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray2, PyReadonlyArray3};
use polars::prelude::{DataType, Series};
use pyo3::create_exception;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

create_exception!(
    _cmws,
    InputError,
    PyValueError,
    "Bad input: a file, key or value cmws cannot take (the message names it, as the CLI's)."
);

fn input_error(e: impl std::fmt::Display) -> PyErr {
    InputError::new_err(e.to_string())
}

/// Runs `f` without the GIL, on a pool of `threads` (the global pool when `None`).
fn detached<R: Send>(
    py: Python<'_>,
    threads: Option<usize>,
    f: impl FnOnce() -> R + Send,
) -> PyResult<R> {
    py.detach(|| match threads {
        None => Ok(f()),
        Some(0) => Err(input_error("threads = 0: at least one thread")),
        Some(n) => rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))
            .map(|pool| pool.install(f)),
    })
}

/// A sensor design read from its TOML file.
#[pyclass(frozen, module = "cmws")]
struct Design {
    inner: DesignConfig,
}

#[pymethods]
impl Design {
    /// Reads the design file at `path`.
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        DesignConfig::from_file(&path)
            .map(|inner| Self { inner })
            .map_err(input_error)
    }

    #[getter]
    fn name(&self) -> String {
        self.inner.name.clone()
    }

    /// The sensed modes' labels (`"4"` for Noll 4, `"f1s"` for a Fourier sine), in order.
    #[getter]
    fn modes(&self) -> Vec<String> {
        self.inner.modes.iter().map(|m| m.label()).collect()
    }

    /// The design wavelength (nm).
    #[getter]
    fn wavelength_nm(&self) -> f64 {
        self.inner.wavelength_nm
    }

    /// Builds the sensor (the hologram, and the APP where the design has one) and
    /// calibrates its response, without the GIL.
    #[pyo3(signature = (threads = None))]
    fn build(&self, py: Python<'_>, threads: Option<usize>) -> PyResult<Sensor> {
        let design = self.inner.clone();
        let built = detached(py, threads, move || {
            SensorModel::build(&design).map(|s| {
                let response = s.calibrate();
                (s, response)
            })
        })?;
        let (sensor, response) = built.map_err(input_error)?;
        Ok(Sensor {
            inner: Arc::new(sensor),
            response,
        })
    }

    fn __repr__(&self) -> String {
        format!(
            "Design(name={:?}, modes={:?})",
            self.inner.name,
            self.modes()
        )
    }
}

/// A built sensor and its simulated response.
#[pyclass(frozen, module = "cmws")]
struct Sensor {
    inner: Arc<SensorModel>,
    response: ResponseMatrix,
}

impl Sensor {
    /// The pupil phase of `coefficients` plus `phase`, each checked against the sensor.
    fn phase_of(
        &self,
        coefficients: Option<&[f64]>,
        phase: Option<Array2<f64>>,
    ) -> PyResult<Array2<f64>> {
        let n = self.inner.grid.n();
        let mut opd = match phase {
            Some(p) if p.dim() != (n, n) => {
                return Err(input_error(format!(
                    "phase: shape {:?}; the sensor's pupil grid is ({n}, {n})",
                    p.dim()
                )))
            }
            Some(p) => p,
            None => Array2::zeros((n, n)),
        };
        if let Some(c) = coefficients {
            let modes = self.inner.basis.len();
            if c.len() != modes {
                return Err(input_error(format!(
                    "coefficients: {} values for the sensor's {modes} modes",
                    c.len()
                )));
            }
            opd += &self.inner.basis.phase(c);
        }
        if let Some(bad) = opd.iter().find(|v| !v.is_finite()) {
            return Err(input_error(format!(
                "phase: a value of {bad}; the phase must be finite"
            )));
        }
        Ok(opd)
    }
}

#[pymethods]
impl Sensor {
    #[getter]
    fn name(&self) -> String {
        self.inner.design.name.clone()
    }

    #[getter]
    fn modes(&self) -> Vec<String> {
        self.inner.basis.ids().iter().map(|m| m.label()).collect()
    }

    /// `G[i, j] = dI_i / da_j`: the metric's response to each mode (per rad RMS).
    #[getter]
    fn response_matrix<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let g = &self.response.g;
        let cols = g.first().map_or(0, Vec::len);
        Array2::from_shape_fn((g.len(), cols), |(i, j)| g[i][j]).into_pyarray(py)
    }

    #[getter]
    fn condition_number(&self) -> f64 {
        self.response.condition_number
    }

    #[getter]
    fn singular_values<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.response.singular_values.clone().into_pyarray(py)
    }

    /// The unaberrated sensor's metric (`I_ref`, one value per mode).
    #[getter]
    fn reference_metric<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.response.reference_metric.clone().into_pyarray(py)
    }

    /// Every PSF copy's position `(x, y)` (lambda/D), in the order of `copy_labels`.
    #[getter]
    fn copy_positions<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let c = &self.inner.copies;
        Array2::from_shape_fn((c.len(), 2), |(i, k)| match k {
            0 => c[i].position_lod.0,
            _ => c[i].position_lod.1,
        })
        .into_pyarray(py)
    }

    /// Each copy's label: its mode and bias sign (`"Z4+"`).
    #[getter]
    fn copy_labels(&self) -> Vec<String> {
        self.inner
            .copies
            .iter()
            .map(|c| self.inner.copy_label(c))
            .collect()
    }

    /// The pupil grid's shape `(n, n)`: the shape of a `phase` given to [`Sensor::psf`].
    #[getter]
    fn pupil_shape(&self) -> (usize, usize) {
        (self.inner.grid.n(), self.inner.grid.n())
    }

    /// The pupil's aperture (transmission 0 to 1) on the pupil grid.
    #[getter]
    fn aperture<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        self.inner.aperture.clone().into_pyarray(py)
    }

    /// The grid of [`Sensor::psf`]'s images, as `design build`'s `psf.fits`: its sampling
    /// (pixels per lambda0/D) and the optical axis's pixel `(x, y)` (0-based).
    #[getter]
    fn psf_grid(&self) -> (f64, (usize, usize)) {
        let g = self.inner.picture_grid();
        (g.q, ((-g.x0) as usize, (-g.y0) as usize))
    }

    /// The pupil phase (radians at lambda0) of modal `coefficients` (rad RMS, one per mode).
    fn mode_phase<'py>(
        &self,
        py: Python<'py>,
        coefficients: Vec<f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        Ok(self.phase_of(Some(&coefficients), None)?.into_pyarray(py))
    }

    /// The sensor's image (units of the hologram-free PSF's peak, as `psf.fits`) of the
    /// wavefront `coefficients` (rad RMS, one per mode) plus `phase` (radians at lambda0 on
    /// the pupil grid, from HCIPy or aotools, say), on [`Sensor::psf_grid`]; `optics` is
    /// `"full"` (APP and hologram), `"coronagraph"` (the APP alone) or `"none"` (the bare
    /// aperture). Without the GIL.
    #[pyo3(signature = (coefficients=None, *, phase=None, optics="full", threads=None))]
    fn psf<'py>(
        &self,
        py: Python<'py>,
        coefficients: Option<Vec<f64>>,
        phase: Option<PyReadonlyArray2<'py, f64>>,
        optics: &str,
        threads: Option<usize>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let optics = match optics {
            "full" => Optics::Full,
            "coronagraph" => Optics::Coronagraph,
            "none" => Optics::None,
            other => {
                return Err(input_error(format!(
                    "optics = {other:?}: \"full\", \"coronagraph\" or \"none\""
                )))
            }
        };
        let phase = phase.map(|p| p.as_array().to_owned());
        let opd = self.phase_of(coefficients.as_deref(), phase)?;
        let sensor = Arc::clone(&self.inner);
        let image = detached(py, threads, move || {
            sensor.psf(Some(&opd), &sensor.picture_grid(), optics)
        })?;
        Ok(image.into_pyarray(py))
    }

    /// The APP's dark-hole mean raw contrast after its optimisation (`None` without an APP).
    #[getter]
    fn mean_contrast(&self) -> Option<f64> {
        self.inner.app().map(|a| a.final_state().mean_contrast)
    }

    fn __repr__(&self) -> String {
        format!(
            "Sensor(name={:?}, modes={:?}, condition_number={:.3})",
            self.inner.design.name,
            self.modes(),
            self.response.condition_number
        )
    }
}

/// A reduction pipeline read from its TOML file: its per-frame stages reconstruct frames
/// held in memory.
#[pyclass(frozen, module = "cmws")]
struct Pipeline {
    cfg: PipelineConfig,
    /// The stages, set up on the first frames given (rows, columns).
    ready: Mutex<Option<Arc<InMemory>>>,
}

/// `"label.key"` settings as the CLI's `--set label.key=value`.
fn overrides(set: Option<&Bound<'_, PyDict>>) -> PyResult<Overrides> {
    let mut o = Overrides::default();
    for (k, v) in set.into_iter().flat_map(|d| d.iter()) {
        let key: String = k.extract()?;
        let Some((label, key)) = key.split_once('.') else {
            return Err(input_error(format!(
                "set: key {key:?}: the form is \"stage.key\" (a stage's label or kind)"
            )));
        };
        let value = match v.extract::<String>() {
            Ok(s) => format!("{s:?}"),
            Err(_) => v.str()?.to_string().to_lowercase(),
        };
        o.set.push((label.to_string(), key.to_string(), value));
    }
    Ok(o)
}

/// The frames of `cube` at `k`, as the reader hands them to the stages.
fn pixels_u16(cube: &ArrayView3<'_, u16>, k: usize) -> Pixels {
    Pixels::U16(cube.index_axis(Axis(0), k).mapv(U16Be::stored))
}

#[pymethods]
impl Pipeline {
    /// Reads the pipeline file at `path`; `set` takes `{"stage.key": value}` as the CLI's
    /// `--set stage.key=value` does.
    #[staticmethod]
    #[pyo3(signature = (path, set = None))]
    fn load(path: PathBuf, set: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let cfg = PipelineConfig::from_file(&path, &overrides(set)?).map_err(input_error)?;
        Ok(Self {
            cfg,
            ready: Mutex::new(None),
        })
    }

    #[getter]
    fn name(&self) -> String {
        self.cfg.name.clone()
    }

    /// Reconstructs `frames`, a cube `(n, rows, columns)` or one frame `(rows, columns)` of
    /// uint16, float32 or float64 (read in place, any strides), through the pipeline's
    /// per-frame stages: `(n, modes)` coefficients (rad RMS), NaN where a stage flagged the
    /// frame; with `flags=True` also each frame's flag (`None` where used). The stages are
    /// set up on the first frame given (the pipeline gives the geometry), once.
    #[pyo3(signature = (frames, threads = None, flags = false))]
    fn reconstruct<'py>(
        &self,
        py: Python<'py>,
        frames: &Bound<'py, PyAny>,
        threads: Option<usize>,
        flags: bool,
    ) -> PyResult<Py<PyAny>> {
        let cube = as_cube(frames)?;
        let readings = match &cube {
            Cube::U16(a) => self.run(py, threads, &a.as_array(), pixels_u16)?,
            Cube::F32(a) => self.run(py, threads, &a.as_array(), |c, k| {
                Pixels::F32(c.index_axis(Axis(0), k).to_owned())
            })?,
            Cube::F64(a) => self.run(py, threads, &a.as_array(), |c, k| {
                Pixels::F64(c.index_axis(Axis(0), k).to_owned())
            })?,
        };
        let modes = self.ready_stages()?.prepared().setup.sensor.basis.len();
        let mut coeffs = Array2::from_elem((readings.len(), modes), f64::NAN);
        let mut why: Vec<Option<String>> = Vec::with_capacity(readings.len());
        for (mut row, r) in coeffs.rows_mut().into_iter().zip(readings) {
            match r {
                Ok(c) => {
                    row.iter_mut().zip(c).for_each(|(o, v)| *o = v);
                    why.push(None);
                }
                Err(e) => why.push(Some(e)),
            }
        }
        let coeffs = coeffs.into_pyarray(py).into_any().unbind();
        if flags {
            Ok((coeffs, why).into_pyobject(py)?.into_any().unbind())
        } else {
            Ok(coeffs)
        }
    }

    fn __repr__(&self) -> String {
        format!("Pipeline(name={:?})", self.cfg.name)
    }
}

impl Pipeline {
    fn ready_stages(&self) -> PyResult<Arc<InMemory>> {
        self.ready
            .lock()
            .map_err(|_| PyRuntimeError::new_err("a reconstruction panicked"))?
            .clone()
            .ok_or_else(|| PyRuntimeError::new_err("no frames reconstructed yet"))
    }

    /// The readings of every plane of `cube`, the stages set up first where they are not.
    fn run<T: Sync + numpy::Element>(
        &self,
        py: Python<'_>,
        threads: Option<usize>,
        cube: &ArrayView3<'_, T>,
        frame: impl Fn(&ArrayView3<'_, T>, usize) -> Pixels + Sync + Send,
    ) -> PyResult<Vec<Result<Vec<f64>, String>>> {
        let (n, ny, nx) = cube.dim();
        if n == 0 {
            return Err(input_error("frames: an empty cube (no frames)"));
        }
        let source = "frames";
        let mut ready = self
            .ready
            .lock()
            .map_err(|_| PyRuntimeError::new_err("a reconstruction panicked"))?;
        let stages = match ready.as_ref() {
            Some(s) if s.dims() == (ny, nx) => s.clone(),
            Some(s) => {
                return Err(input_error(format!(
                    "frames of {ny} x {nx} px: this pipeline was set up on frames of {} x {} px",
                    s.dims().0,
                    s.dims().1
                )))
            }
            None => {
                let cfg = &self.cfg;
                let first = frame(cube, 0);
                let built = detached(py, threads, || InMemory::new(cfg, first, source))?;
                let s = Arc::new(built.map_err(input_error)?);
                *ready = Some(s.clone());
                s
            }
        };
        drop(ready);
        detached(py, threads, || {
            stages.reconstruct(n, |k| frame(cube, k), source)
        })
    }
}

/// The frames given, by element type.
enum Cube<'py> {
    U16(PyReadonlyArray3<'py, u16>),
    F32(PyReadonlyArray3<'py, f32>),
    F64(PyReadonlyArray3<'py, f64>),
}

/// `frames` as a cube: a 2-D frame becomes a cube of one.
fn as_cube<'py>(frames: &Bound<'py, PyAny>) -> PyResult<Cube<'py>> {
    let ndim: usize = frames
        .getattr("ndim")
        .and_then(|d| d.extract())
        .map_err(|_| input_error("frames: not a numpy array"))?;
    let cube = match ndim {
        // a view with a leading axis of one (numpy's `frames[None]`)
        2 => frames.get_item(frames.py().None())?,
        3 => frames.clone(),
        d => {
            return Err(input_error(format!(
                "frames: {d} dimensions; a frame (rows, columns) or a cube (frames, rows, columns)"
            )))
        }
    };
    if let Ok(a) = cube.extract::<PyReadonlyArray3<'py, u16>>() {
        return Ok(Cube::U16(a));
    }
    if let Ok(a) = cube.extract::<PyReadonlyArray3<'py, f32>>() {
        return Ok(Cube::F32(a));
    }
    if let Ok(a) = cube.extract::<PyReadonlyArray3<'py, f64>>() {
        return Ok(Cube::F64(a));
    }
    let dtype = cube.getattr("dtype")?.str()?.to_string();
    Err(input_error(format!(
        "frames: dtype {dtype}; uint16, float32 or float64"
    )))
}

/// Reads every frame of the FITS cube at `path`: `(n, rows, columns)`, uint16 where the file
/// holds unsigned 16-bit pixels, float64 otherwise.
#[pyfunction]
fn read_cube(py: Python<'_>, path: PathBuf) -> PyResult<Py<PyAny>> {
    let frames = py
        .detach(|| {
            let mut cube = cmws::io::frames::FitsCube::open(&path)?;
            let n = cube.planes;
            cube.read(0, n).map(|f| (f, cube.ny, cube.nx))
        })
        .map_err(input_error)?;
    let (frames, ny, nx) = frames;
    let all_u16 = frames.iter().all(|f| matches!(f, Pixels::U16(_)));
    let n = frames.len();
    if all_u16 {
        let mut out = ndarray::Array3::<u16>::zeros((n, ny, nx));
        for (mut o, f) in out.outer_iter_mut().zip(&frames) {
            if let Pixels::U16(p) = f {
                o.zip_mut_with(p, |o, v| *o = v.value());
            }
        }
        Ok(out.into_pyarray(py).into_any().unbind())
    } else {
        let mut out = ndarray::Array3::<f64>::zeros((n, ny, nx));
        for (mut o, f) in out.outer_iter_mut().zip(&frames) {
            o.assign(&f.to_f64());
        }
        Ok(out.into_pyarray(py).into_any().unbind())
    }
}

/// Reads the Parquet table at `path` (a product's `frames.parquet`, say): a dict of its
/// columns, numbers as float64 arrays (nulls NaN), text as lists of str.
#[pyfunction]
fn read_table<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let df = py
        .detach(|| cmws::io::table::read_parquet(&path))
        .map_err(input_error)?;
    let out = PyDict::new(py);
    for col in df.columns() {
        let s: &Series = col.as_materialized_series();
        let name = s.name().to_string();
        if s.dtype().is_primitive_numeric() || s.dtype() == &DataType::Boolean {
            let f = s
                .cast(&DataType::Float64)
                .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
            let values: Vec<f64> = f
                .f64()
                .map_err(|e| PyRuntimeError::new_err(e.to_string()))?
                .iter()
                .map(|v| v.unwrap_or(f64::NAN))
                .collect();
            out.set_item(name, PyArray1::from_vec(py, values))?;
        } else {
            let text: Vec<Option<String>> = s
                .cast(&DataType::String)
                .map_err(|e| PyRuntimeError::new_err(e.to_string()))?
                .str()
                .map_err(|e| PyRuntimeError::new_err(e.to_string()))?
                .iter()
                .map(|v| v.map(str::to_string))
                .collect();
            out.set_item(name, text)?;
        }
    }
    Ok(out)
}

#[pymodule]
fn _cmws(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("InputError", m.py().get_type::<InputError>())?;
    m.add("__version__", cmws::VERSION)?;
    m.add_class::<Design>()?;
    m.add_class::<Sensor>()?;
    m.add_class::<Pipeline>()?;
    m.add_function(wrap_pyfunction!(read_cube, m)?)?;
    m.add_function(wrap_pyfunction!(read_table, m)?)?;
    Ok(())
}
