//! `unipose9d._unipose9d`: the Python binding of the engine (`docs/EMBEDDING.md`).
//!
//! NumPy arrays are read in place whenever their memory layout allows it (C order, or rows with a
//! stride and packed pixels); anything else (Fortran order, negative or odd strides, another
//! dtype) is copied once into a packed buffer. The engine runs with the GIL released.

use std::path::PathBuf;

use numpy::{
    IntoPyArray, PyArrayMethods, PyReadonlyArray2, PyReadonlyArray3, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyOSError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyTuple};

use unipose9d::{
    DepthView, Error, EstimatorConfig, FrameView, Intrinsics, MaskView, ObjectRecord, RgbView,
};

/// The shipped default weights (`weights/unipose9d.safetensors`), compiled into the module so that
/// `Estimator()` works wherever the wheel is installed.
static SHIPPED_WEIGHTS: &[u8] = include_bytes!("../../weights/unipose9d.safetensors");

fn py_err(e: Error) -> PyErr {
    match e {
        Error::Io { .. } => PyOSError::new_err(e.to_string()),
        e => PyValueError::new_err(e.to_string()),
    }
}

fn value_err(m: impl Into<String>) -> PyErr {
    PyValueError::new_err(m.into())
}

/// `json.loads(text)`.
fn json_to_py<'py>(py: Python<'py>, text: &str) -> PyResult<Bound<'py, PyAny>> {
    py.import("json")?.call_method1("loads", (text,))
}

/// A Python config (dict, or a JSON string) as an `EstimatorConfig` over `base`'s defaults.
fn config_from_py(
    py: Python<'_>,
    base: EstimatorConfig,
    cfg: &Bound<'_, PyAny>,
) -> PyResult<EstimatorConfig> {
    let text: String = if let Ok(s) = cfg.extract::<String>() {
        s
    } else if cfg.is_instance_of::<PyDict>() {
        py.import("json")?
            .call_method1("dumps", (cfg,))?
            .extract()?
    } else {
        return Err(value_err("config must be a dict or a JSON string"));
    };
    // Fields given override the preset's; the result is validated like a config file.
    let mut merged = serde_json::to_value(&base).map_err(|e| value_err(e.to_string()))?;
    let patch: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| value_err(format!("config is not JSON: {e}")))?;
    merge_json(&mut merged, patch);
    let c: EstimatorConfig =
        serde_json::from_value(merged).map_err(|e| value_err(format!("invalid config: {e}")))?;
    c.validate().map_err(py_err)?;
    Ok(c)
}

fn merge_json(base: &mut serde_json::Value, patch: serde_json::Value) {
    match (base, patch) {
        (serde_json::Value::Object(b), serde_json::Value::Object(p)) => {
            for (k, v) in p {
                match b.get_mut(&k) {
                    Some(slot) => merge_json(slot, v),
                    None => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (slot, v) => *slot = v,
    }
}

/// Byte strides of an array as `usize` when all are non-negative.
fn strides(a: &Bound<'_, numpy::PyUntypedArray>) -> Option<Vec<usize>> {
    a.strides()
        .iter()
        .map(|&s| usize::try_from(s).ok())
        .collect()
}

/// Memory of a strided array whose last axis (or last two, for RGB) is packed: a slice from the
/// first element over `rows` rows of `stride` elements, the last row `row` elements long.
///
/// # Safety
/// `ptr` must be the array's first element and the array must hold `rows` rows `stride` elements
/// apart, each with at least `row` valid elements (checked by the caller from shape and strides);
/// the memory between rows lies inside the array's buffer (NumPy views are windows into one
/// allocation) and is never read.
unsafe fn strided_slice<'a, T>(ptr: *const T, rows: usize, stride: usize, row: usize) -> &'a [T] {
    let len = if rows == 0 {
        0
    } else {
        (rows - 1) * stride + row
    };
    // SAFETY: see the function's contract.
    unsafe { std::slice::from_raw_parts(ptr, len) }
}

/// Either a borrowed strided buffer or an owned packed copy.
enum Buf<'a, T> {
    Borrowed(&'a [T], usize),
    Owned(Vec<T>, usize),
}

impl<T> Buf<'_, T> {
    fn slice(&self) -> (&[T], usize) {
        match self {
            Buf::Borrowed(s, st) => (s, *st),
            Buf::Owned(v, st) => (v, *st),
        }
    }
}

/// An H×W array as a buffer with a row stride in elements: in place when each row is packed.
fn plane<'a, T: numpy::Element + Copy>(a: &'a PyReadonlyArray2<'_, T>) -> Buf<'a, T> {
    let (h, w) = (a.shape()[0], a.shape()[1]);
    let size = std::mem::size_of::<T>();
    if let Some(st) = strides(a.as_untyped()) {
        let packed_row = st[1] == size || w <= 1;
        if packed_row && st[0] % size == 0 && st[0] / size >= w {
            // SAFETY: rows are `st[0] / size` elements apart and hold `w` packed elements.
            let s = unsafe { strided_slice(a.data(), h, st[0] / size, w) };
            return Buf::Borrowed(s, st[0] / size);
        }
    }
    Buf::Owned(a.as_array().iter().copied().collect(), w)
}

/// An H×W×3 array as RGB bytes with a row stride in bytes.
fn rgb_buf<'a>(a: &'a PyReadonlyArray3<'_, u8>) -> Buf<'a, u8> {
    let (h, w) = (a.shape()[0], a.shape()[1]);
    if let Some(st) = strides(a.as_untyped())
        && st[2] == 1
        && (st[1] == 3 || w <= 1)
        && st[0] >= 3 * w
    {
        // SAFETY: rows are `st[0]` bytes apart and hold `3w` packed bytes.
        let s = unsafe { strided_slice(a.data(), h, st[0], 3 * w) };
        return Buf::Borrowed(s, st[0]);
    }
    Buf::Owned(a.as_array().iter().copied().collect(), 3 * w)
}

/// `numpy.asarray(obj)` (no copy for an ndarray).
fn asarray<'py>(py: Python<'py>, obj: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    py.import("numpy")?.call_method1("asarray", (obj,))
}

fn dtype_name(a: &Bound<'_, PyAny>) -> String {
    a.getattr("dtype")
        .and_then(|d| d.str())
        .map(|s| s.to_string())
        .unwrap_or_else(|_| "?".into())
}

fn shape_of(a: &Bound<'_, PyAny>) -> PyResult<Vec<usize>> {
    a.getattr("shape")?.extract()
}

/// Intrinsics from a 3×3 K or `(fx, fy, cx, cy)`.
fn intrinsics_from_py(py: Python<'_>, obj: &Bound<'_, PyAny>) -> PyResult<Intrinsics> {
    let a = py
        .import("numpy")?
        .call_method1("asarray", (obj, "float64"))
        .map_err(|_| value_err("intrinsics must be a 3x3 K or (fx, fy, cx, cy) of numbers"))?;
    let flat: Vec<f64> = a.call_method0("ravel")?.call_method0("tolist")?.extract()?;
    let k = match (shape_of(&a)?.as_slice(), flat.as_slice()) {
        ([4], &[fx, fy, cx, cy]) => Intrinsics { fx, fy, cx, cy },
        ([3, 3], &[fx, s, cx, z0, fy, cy, z1, z2, one]) => {
            if s != 0.0 || z0 != 0.0 || z1 != 0.0 || z2 != 0.0 || one != 1.0 {
                return Err(value_err(format!(
                    "intrinsics K must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], got {flat:?}"
                )));
            }
            Intrinsics { fx, fy, cx, cy }
        }
        (s, _) => {
            return Err(value_err(format!(
                "intrinsics must be a 3x3 K or (fx, fy, cx, cy), got shape {s:?}"
            )));
        }
    };
    k.validate("<intrinsics>").map_err(py_err)?;
    Ok(k)
}

/// The depth argument, held for the call.
enum DepthArg<'py> {
    U16(PyReadonlyArray2<'py, u16>),
    F32(PyReadonlyArray2<'py, f32>),
}

/// One mask argument, held for the call.
enum MaskArg<'py> {
    Bool(PyReadonlyArray2<'py, bool>),
    U8(PyReadonlyArray2<'py, u8>),
}

/// The instance-id map argument, held for the call.
enum IdsArg<'py> {
    U8(PyReadonlyArray2<'py, u8>),
    U16(PyReadonlyArray2<'py, u16>),
    U32(PyReadonlyArray2<'py, u32>),
}

fn nonzero_ids<T: Copy + Ord + Default>(buf: &Buf<'_, T>, w: usize, h: usize) -> Vec<T> {
    let (s, st) = buf.slice();
    let mut ids: Vec<T> = (0..h)
        .flat_map(|v| s[v * st..v * st + w].iter().copied())
        .filter(|&x| x != T::default())
        .collect();
    ids.sort_unstable();
    ids.dedup();
    ids
}

/// The masks argument: a list of H×W bool/uint8 arrays, or one integer instance-id map.
fn masks_from_py<'py>(
    py: Python<'py>,
    obj: &Bound<'py, PyAny>,
) -> PyResult<(Vec<MaskArg<'py>>, Option<IdsArg<'py>>)> {
    let is_ndarray = obj.is_instance(&py.import("numpy")?.getattr("ndarray")?)?;
    if !is_ndarray {
        let items: Vec<Bound<'py, PyAny>> = if let Ok(l) = obj.cast::<PyList>() {
            l.iter().collect()
        } else if let Ok(t) = obj.cast::<PyTuple>() {
            t.iter().collect()
        } else {
            return Err(value_err(
                "masks must be a list of HxW bool/uint8 arrays or one HxW integer instance-id array",
            ));
        };
        let mut out = Vec::with_capacity(items.len());
        for (i, m) in items.iter().enumerate() {
            let a = asarray(py, m)?;
            if let Ok(b) = a.extract::<PyReadonlyArray2<'py, bool>>() {
                out.push(MaskArg::Bool(b));
            } else if let Ok(b) = a.extract::<PyReadonlyArray2<'py, u8>>() {
                out.push(MaskArg::U8(b));
            } else {
                return Err(value_err(format!(
                    "masks[{i}] must be an HxW bool or uint8 array, got dtype {} shape {:?}",
                    dtype_name(&a),
                    shape_of(&a).unwrap_or_default()
                )));
            }
        }
        return Ok((out, None));
    }
    if let Ok(a) = obj.extract::<PyReadonlyArray2<'py, u8>>() {
        return Ok((Vec::new(), Some(IdsArg::U8(a))));
    }
    if let Ok(a) = obj.extract::<PyReadonlyArray2<'py, u16>>() {
        return Ok((Vec::new(), Some(IdsArg::U16(a))));
    }
    if let Ok(a) = obj.extract::<PyReadonlyArray2<'py, u32>>() {
        return Ok((Vec::new(), Some(IdsArg::U32(a))));
    }
    // Other integer dtypes: ids must fit u32 (checked by NumPy's safe cast), copied once.
    let kind: String = obj.getattr("dtype")?.getattr("kind")?.extract()?;
    if (kind == "i" || kind == "u") && shape_of(obj)?.len() == 2 {
        let np = py.import("numpy")?;
        let (lo, hi): (i64, i64) = (
            obj.call_method0("min")?.extract()?,
            obj.call_method0("max")?.extract()?,
        );
        if lo < 0 || hi > i64::from(u32::MAX) {
            return Err(value_err(format!(
                "instance ids must be in [0, 2^32), found [{lo}, {hi}]"
            )));
        }
        let a = np.call_method1("ascontiguousarray", (obj, "uint32"))?;
        return Ok((Vec::new(), Some(IdsArg::U32(a.extract()?))));
    }
    Err(value_err(format!(
        "an instance-id map must be an HxW integer array, got dtype {} shape {:?}",
        dtype_name(obj),
        shape_of(obj).unwrap_or_default()
    )))
}

fn check_hw(what: &str, shape: &[usize], h: usize, w: usize) -> PyResult<()> {
    if shape != [h, w] {
        return Err(value_err(format!(
            "{what} has shape {shape:?} but the RGB image is {h}x{w} (HxW)"
        )));
    }
    Ok(())
}

/// Rotation rows, translation and size of a pose.
type PoseParts = ([[f64; 3]; 3], [f64; 3], [f64; 3]);

/// One object's pose (or its failure). Arrays are float64 and fresh copies on each access.
#[pyclass(frozen, module = "unipose9d")]
struct Estimate {
    #[pyo3(get)]
    ok: bool,
    #[pyo3(get)]
    error: Option<String>,
    /// Rotation rows, translation (m), size (m), object → camera.
    pose: Option<PoseParts>,
    matrix4: Option<[[f64; 4]; 4]>,
    quaternion: Option<[f64; 4]>,
    #[pyo3(get)]
    inlier_ratio: Option<f64>,
    #[pyo3(get)]
    weak: Option<bool>,
    /// Calibrated probability that the pose is within 10° and 5 cm (None when the object failed
    /// or the weights carry no confidence model).
    #[pyo3(get)]
    confidence: Option<f64>,
    /// The CLI's JSON object for this mask (`ObjectRecord`).
    record: String,
}

fn matrix<'py, const N: usize>(py: Python<'py>, m: &[[f64; N]; N]) -> PyResult<Bound<'py, PyAny>> {
    let flat: Vec<f64> = m.iter().flatten().copied().collect();
    Ok(flat.into_pyarray(py).reshape([N, N])?.into_any())
}

#[pymethods]
impl Estimate {
    /// 3×3 rotation (object → camera), or None when the object failed.
    #[getter]
    fn rotation<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        self.pose.as_ref().map(|p| matrix(py, &p.0)).transpose()
    }
    /// Translation (m), shape (3,).
    #[getter]
    fn translation<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyAny>> {
        self.pose.map(|p| p.1.to_vec().into_pyarray(py).into_any())
    }
    /// Box size (m), shape (3,).
    #[getter]
    fn size<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyAny>> {
        self.pose.map(|p| p.2.to_vec().into_pyarray(py).into_any())
    }
    /// 4×4 homogeneous `camera_from_object` (rotation and translation; size not applied).
    #[getter]
    fn matrix4<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        self.matrix4.as_ref().map(|m| matrix(py, m)).transpose()
    }
    /// Rotation as a unit quaternion (w, x, y, z), shape (4,).
    #[getter]
    fn quaternion_wxyz<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyAny>> {
        self.quaternion
            .map(|q| q.to_vec().into_pyarray(py).into_any())
    }
    /// The CLI's JSON object for this mask (`unipose9d estimate`, `docs/CLI.md`).
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        json_to_py(py, &self.record)
    }
    fn __repr__(&self) -> String {
        match (&self.pose, &self.error) {
            (Some((_, t, s)), _) => format!(
                "Estimate(ok=True, translation=[{:.4}, {:.4}, {:.4}], size=[{:.4}, {:.4}, {:.4}], inlier_ratio={:.3})",
                t[0],
                t[1],
                t[2],
                s[0],
                s[1],
                s[2],
                self.inlier_ratio.unwrap_or(f64::NAN)
            ),
            (None, e) => format!("Estimate(ok=False, error={e:?})"),
        }
    }
}

/// A loaded model. Thread-safe: one estimator can serve many Python threads (the GIL is released
/// while it works, and it runs on its own thread pool).
#[pyclass(frozen, module = "unipose9d")]
struct Estimator {
    inner: unipose9d::Estimator,
    weights: String,
}

#[pymethods]
impl Estimator {
    #[new]
    #[pyo3(signature = (weights=None, preset="paper", config=None, threads=None))]
    fn new(
        py: Python<'_>,
        weights: Option<PathBuf>,
        preset: &str,
        config: Option<&Bound<'_, PyAny>>,
        threads: Option<usize>,
    ) -> PyResult<Self> {
        let mut cfg = EstimatorConfig::preset(preset).map_err(py_err)?;
        if let Some(c) = config {
            cfg = config_from_py(py, cfg, c)?;
        }
        if let Some(t) = threads {
            cfg.threads = Some(t);
        }
        let (inner, name) = py
            .detach(|| match &weights {
                Some(p) => unipose9d::Estimator::load(p, cfg).map(|e| (e, p.display().to_string())),
                None => unipose9d::Estimator::from_static_bytes(
                    SHIPPED_WEIGHTS,
                    "<shipped weights/unipose9d.safetensors>",
                    cfg,
                )
                .map(|e| (e, "<shipped>".to_string())),
            })
            .map_err(py_err)?;
        Ok(Self {
            inner,
            weights: name,
        })
    }

    /// The estimator settings (the CLI's `config` object), as a dict.
    #[getter]
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let s = serde_json::to_string(self.inner.config()).map_err(|e| value_err(e.to_string()))?;
        json_to_py(py, &s)
    }

    /// The network configuration read from the weights, as a dict.
    #[getter]
    fn model_config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let s = serde_json::to_string(self.inner.model_config())
            .map_err(|e| value_err(e.to_string()))?;
        json_to_py(py, &s)
    }

    /// What the network runs on, resolved against this CPU, as a dict (the CLI's JSON
    /// `kernels`): `precision` asked for, `matmul` (`f32`, `avx512-bf16`, `amx` or
    /// `bf16-emulated`; `f32` for the bf16 tier's fallback), `isa` of the f32 kernels, `ops`.
    #[getter]
    fn kernels<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let s = serde_json::to_string(&self.inner.kernels().report())
            .map_err(|e| value_err(e.to_string()))?;
        json_to_py(py, &s)
    }

    /// Worker threads of this estimator's pool.
    #[getter]
    fn threads(&self) -> usize {
        self.inner.threads()
    }

    /// Where the weights came from (a path, or `<shipped>`).
    #[getter]
    fn weights(&self) -> &str {
        &self.weights
    }

    /// One `Estimate` per mask, in order (module `unipose9d` docs).
    #[pyo3(signature = (rgb, depth, intrinsics, masks, depth_scale=1.0, seed=None))]
    #[allow(clippy::too_many_arguments)] // the Python signature
    fn estimate<'py>(
        &self,
        py: Python<'py>,
        rgb: &Bound<'py, PyAny>,
        depth: &Bound<'py, PyAny>,
        intrinsics: &Bound<'py, PyAny>,
        masks: &Bound<'py, PyAny>,
        depth_scale: f64,
        seed: Option<u64>,
    ) -> PyResult<Vec<Estimate>> {
        let k = intrinsics_from_py(py, intrinsics)?;
        // RGB
        let rgb_a = asarray(py, rgb)?;
        let rgb_arr: PyReadonlyArray3<'py, u8> = rgb_a.extract().map_err(|_| {
            value_err(format!(
                "rgb must be an HxWx3 uint8 array, got dtype {} shape {:?}",
                dtype_name(&rgb_a),
                shape_of(&rgb_a).unwrap_or_default()
            ))
        })?;
        let (h, w, c) = (rgb_arr.shape()[0], rgb_arr.shape()[1], rgb_arr.shape()[2]);
        if c != 3 {
            return Err(value_err(format!("rgb must be HxWx3, got {h}x{w}x{c}")));
        }
        let rgb_b = rgb_buf(&rgb_arr);
        // Depth
        let depth_a = asarray(py, depth)?;
        let depth_arg = if let Ok(d) = depth_a.extract::<PyReadonlyArray2<'py, u16>>() {
            DepthArg::U16(d)
        } else if let Ok(d) = depth_a.extract::<PyReadonlyArray2<'py, f32>>() {
            if depth_scale != 1.0 {
                return Err(value_err(
                    "depth_scale applies to uint16 depth only; float32 depth is in metres",
                ));
            }
            DepthArg::F32(d)
        } else {
            return Err(value_err(format!(
                "depth must be an HxW uint16 (x depth_scale mm) or float32 (m) array, got dtype {} shape {:?}",
                dtype_name(&depth_a),
                shape_of(&depth_a).unwrap_or_default()
            )));
        };
        // Masks
        let (mask_args, ids_arg) = masks_from_py(py, masks)?;

        // Buffers (borrowed in place where the layout allows).
        let depth_u16 = match &depth_arg {
            DepthArg::U16(d) => Some((plane(d), d.shape().to_vec())),
            DepthArg::F32(_) => None,
        };
        let depth_f32 = match &depth_arg {
            DepthArg::F32(d) => Some((plane(d), d.shape().to_vec())),
            DepthArg::U16(_) => None,
        };
        enum MBuf<'a> {
            Bool(Buf<'a, bool>),
            U8(Buf<'a, u8>),
        }
        let mut mask_bufs = Vec::with_capacity(mask_args.len());
        for (i, m) in mask_args.iter().enumerate() {
            let (b, shape) = match m {
                MaskArg::Bool(a) => (MBuf::Bool(plane(a)), a.shape().to_vec()),
                MaskArg::U8(a) => (MBuf::U8(plane(a)), a.shape().to_vec()),
            };
            check_hw(&format!("masks[{i}]"), &shape, h, w)?;
            mask_bufs.push(b);
        }
        enum IBuf<'a> {
            U8(Buf<'a, u8>),
            U16(Buf<'a, u16>),
            U32(Buf<'a, u32>),
        }
        let ids_buf = match &ids_arg {
            None => None,
            Some(a) => {
                let (b, shape) = match a {
                    IdsArg::U8(a) => (IBuf::U8(plane(a)), a.shape().to_vec()),
                    IdsArg::U16(a) => (IBuf::U16(plane(a)), a.shape().to_vec()),
                    IdsArg::U32(a) => (IBuf::U32(plane(a)), a.shape().to_vec()),
                };
                check_hw("the instance-id map", &shape, h, w)?;
                Some(b)
            }
        };

        // Views (checked by the engine; errors become ValueError).
        let (rs, rst) = rgb_b.slice();
        let rgb_v = RgbView::new(rs, w, h, rst).map_err(py_err)?;
        let depth_v = match (&depth_u16, &depth_f32) {
            (Some((b, shape)), _) => {
                check_hw("depth", shape, h, w)?;
                let (s, st) = b.slice();
                DepthView::units(s, w, h, st, depth_scale).map_err(py_err)?
            }
            (None, Some((b, shape))) => {
                check_hw("depth", shape, h, w)?;
                let (s, st) = b.slice();
                DepthView::metres(s, w, h, st).map_err(py_err)?
            }
            (None, None) => unreachable!("depth is u16 or f32"),
        };
        let frame = FrameView::new(rgb_v, depth_v, k).map_err(py_err)?;
        let mut views = Vec::new();
        for b in &mask_bufs {
            views.push(
                match b {
                    MBuf::Bool(b) => {
                        let (s, st) = b.slice();
                        MaskView::from_bools(s, w, h, st)
                    }
                    MBuf::U8(b) => {
                        let (s, st) = b.slice();
                        MaskView::from_bytes(s, w, h, st)
                    }
                }
                .map_err(py_err)?,
            );
        }
        match &ids_buf {
            None => {}
            Some(IBuf::U8(b)) => {
                let (s, st) = b.slice();
                for id in nonzero_ids(b, w, h) {
                    views.push(MaskView::from_ids(s, w, h, st, id).map_err(py_err)?);
                }
            }
            Some(IBuf::U16(b)) => {
                let (s, st) = b.slice();
                for id in nonzero_ids(b, w, h) {
                    views.push(MaskView::from_ids(s, w, h, st, id).map_err(py_err)?);
                }
            }
            Some(IBuf::U32(b)) => {
                let (s, st) = b.slice();
                for id in nonzero_ids(b, w, h) {
                    views.push(MaskView::from_ids(s, w, h, st, id).map_err(py_err)?);
                }
            }
        }
        if views.is_empty() {
            return Err(value_err(
                "no objects: masks is empty (or the id map has no nonzero id)",
            ));
        }
        let seed = seed.unwrap_or(self.inner.config().seed);
        let inner = &self.inner;
        let results = py.detach(|| inner.estimate_view_with_seed(&frame, &views, seed));
        results
            .into_iter()
            .zip(&views)
            .enumerate()
            .map(|(index, (r, m))| {
                let record = ObjectRecord::new(index, m.source(), &r);
                let json = serde_json::to_string(&record).map_err(|e| value_err(e.to_string()))?;
                Ok(match r {
                    Ok(e) => {
                        let p = &e.camera_from_object;
                        Estimate {
                            ok: true,
                            error: None,
                            pose: Some((
                                p.rotation_rows(),
                                p.translation.to_array(),
                                p.size.to_array(),
                            )),
                            matrix4: Some(p.matrix4_rows()),
                            quaternion: Some(p.quaternion_wxyz()),
                            inlier_ratio: Some(e.inlier_ratio),
                            weak: Some(e.weak),
                            confidence: e.confidence,
                            record: json,
                        }
                    }
                    Err(e) => Estimate {
                        ok: false,
                        error: Some(e.to_string()),
                        pose: None,
                        matrix4: None,
                        quaternion: None,
                        inlier_ratio: None,
                        weak: None,
                        confidence: None,
                        record: json,
                    },
                })
            })
            .collect()
    }

    fn __repr__(&self) -> String {
        format!(
            "Estimator(weights={:?}, threads={})",
            self.weights,
            self.inner.threads()
        )
    }
}

/// `read_rgb(path)`: an 8-bit RGB image file (PNG/JPEG) as an HxWx3 uint8 array.
#[pyfunction]
fn read_rgb<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyAny>> {
    let img = py
        .detach(|| unipose9d::io::load_rgb(&path))
        .map_err(py_err)?;
    let (h, w) = (img.height, img.width);
    Ok(img.data.into_pyarray(py).reshape([h, w, 3])?.into_any())
}

/// `read_depth(path)`: a 16-bit depth PNG as its raw HxW uint16 units (no scaling).
#[pyfunction]
fn read_depth<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyAny>> {
    let (w, h, v) = py
        .detach(|| unipose9d::io::load_depth_units(&path))
        .map_err(py_err)?;
    Ok(v.into_pyarray(py).reshape([h, w])?.into_any())
}

/// `read_mask(path)`: a mask PNG (any nonzero pixel is in the mask) as an HxW bool array.
#[pyfunction]
fn read_mask<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyAny>> {
    let m = py
        .detach(|| unipose9d::io::load_mask(&path))
        .map_err(py_err)?;
    let (h, w) = (m.height, m.width);
    Ok(m.data.into_pyarray(py).reshape([h, w])?.into_any())
}

/// `read_intrinsics(path, image_id=None)`: `(fx, fy, cx, cy)` from an intrinsics JSON (fx/fy/cx/cy,
/// a 3×3 K, or a BOP scene_camera.json entry).
#[pyfunction]
#[pyo3(signature = (path, image_id=None))]
fn read_intrinsics(path: PathBuf, image_id: Option<u64>) -> PyResult<(f64, f64, f64, f64)> {
    let k = unipose9d::io::load_intrinsics(&path, image_id).map_err(py_err)?;
    Ok((k.fx, k.fy, k.cx, k.cy))
}

#[pymodule]
fn _unipose9d(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Estimator>()?;
    m.add_class::<Estimate>()?;
    m.add_function(wrap_pyfunction!(read_rgb, m)?)?;
    m.add_function(wrap_pyfunction!(read_depth, m)?)?;
    m.add_function(wrap_pyfunction!(read_mask, m)?)?;
    m.add_function(wrap_pyfunction!(read_intrinsics, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
