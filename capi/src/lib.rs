//! The C ABI of unipose9d (`include/unipose9d.h`, generated from this file by
//! `tests/header.rs`; `docs/EMBEDDING.md` has a C quick start).
//!
//! Rules every function keeps:
//! - no panic crosses the boundary: each body runs under `catch_unwind`, a panic becomes
//!   [`UNIPOSE9D_ERR_PANIC`];
//! - a null pointer where one is required gives [`UNIPOSE9D_ERR_NULL`], never a crash;
//! - on failure the message is kept per thread and read with `unipose9d_last_error()`.
//!
//! Header generation reads this file: the `///` comments, `pub const` codes, the `#[repr(C)]`
//! struct and the `extern "C"` signatures, with the Rust types mapped one to one onto C types.
// The C names (`unipose9d_pose`, `unipose9d_estimator`) are the ABI's.
#![allow(non_camel_case_types)]

use std::cell::RefCell;
use std::ffi::{CStr, CString, c_char};
use std::panic::{AssertUnwindSafe, catch_unwind};

use unipose9d::{
    DepthView, Error, Estimator, EstimatorConfig, FrameView, Intrinsics, MaskView, RgbView,
};

/// A null pointer was given where one is required.
pub const UNIPOSE9D_ERR_NULL: i32 = -1;
/// An input value is invalid (sizes, strides, intrinsics, config, weights).
pub const UNIPOSE9D_ERR_INVALID: i32 = -2;
/// A file could not be read.
pub const UNIPOSE9D_ERR_IO: i32 = -3;
/// An output buffer is too small; the size needed is in the message.
pub const UNIPOSE9D_ERR_CAPACITY: i32 = -4;
/// An internal error was caught at the boundary (a bug: please report it with the message).
pub const UNIPOSE9D_ERR_PANIC: i32 = -5;

/// One object's pose: `camera_from_object`, metres. Zero except `ok` when the object failed.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct unipose9d_pose {
    /// 1 when the object got a pose, 0 when it failed (see `unipose9d_last_error()`).
    pub ok: i32,
    /// Rotation, row-major 3×3 (object → camera).
    pub rotation: [f64; 9],
    /// Translation of the box centre (m).
    pub translation: [f64; 3],
    /// Box size along the object's x, y, z (m).
    pub size: [f64; 3],
    /// Inlier pairs of the best RANSAC set over the kept pairs.
    pub inlier_ratio: f64,
    /// Calibrated probability that the pose is within 10° and 5 cm; NaN when the weights carry
    /// no confidence model (`docs/EVAL.md` "Confidence").
    pub confidence: f64,
}

/// An opaque loaded model (weights plus settings); thread-safe: one estimator can be used from
/// many threads at once.
pub struct unipose9d_estimator {
    inner: Estimator,
}

thread_local! {
    static LAST_ERROR: RefCell<CString> = RefCell::new(CString::default());
}

fn set_error(message: &str) {
    let c = CString::new(message.replace('\0', " ")).unwrap_or_default();
    LAST_ERROR.with(|e| *e.borrow_mut() = c);
}

/// An error with its code.
struct Fail(i32, String);

impl From<Error> for Fail {
    fn from(e: Error) -> Self {
        let code = match e {
            Error::Io { .. } => UNIPOSE9D_ERR_IO,
            _ => UNIPOSE9D_ERR_INVALID,
        };
        Fail(code, e.to_string())
    }
}

fn null(what: &str) -> Fail {
    Fail(UNIPOSE9D_ERR_NULL, format!("{what} is a null pointer"))
}

/// Runs `f` at the boundary: a `Fail` or a panic becomes the message plus `on_err(code)`.
fn guard<T>(on_err: impl Fn(i32) -> T, f: impl FnOnce() -> Result<T, Fail>) -> T {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(v)) => v,
        Ok(Err(Fail(code, m))) => {
            set_error(&m);
            on_err(code)
        }
        Err(p) => {
            let m = p
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| p.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            set_error(&format!("internal error: {m}"));
            on_err(UNIPOSE9D_ERR_PANIC)
        }
    }
}

/// # Safety
/// `p` is null or a NUL-terminated string.
unsafe fn str_arg<'a>(p: *const c_char, what: &str) -> Result<&'a str, Fail> {
    if p.is_null() {
        return Err(null(what));
    }
    // SAFETY: non-null and NUL-terminated by the caller's contract.
    unsafe { CStr::from_ptr(p) }
        .to_str()
        .map_err(|_| Fail(UNIPOSE9D_ERR_INVALID, format!("{what} is not UTF-8")))
}

/// `len` elements at `p` for `rows` rows `stride_bytes` apart, the last `row` elements long.
///
/// # Safety
/// `p` is null or points to that many readable elements.
unsafe fn rows_arg<'a, T>(
    p: *const T,
    rows: usize,
    stride_bytes: usize,
    row: usize,
    what: &str,
) -> Result<(&'a [T], usize), Fail> {
    if p.is_null() {
        return Err(null(what));
    }
    let size = std::mem::size_of::<T>();
    if !stride_bytes.is_multiple_of(size) || !(p as usize).is_multiple_of(std::mem::align_of::<T>())
    {
        return Err(Fail(
            UNIPOSE9D_ERR_INVALID,
            format!("{what}: stride {stride_bytes} bytes or the pointer is not aligned to {size}"),
        ));
    }
    let stride = stride_bytes / size;
    if rows == 0 || stride < row {
        return Err(Fail(
            UNIPOSE9D_ERR_INVALID,
            format!(
                "{what}: row stride {stride_bytes} bytes is less than a row ({row} values) or the image is empty"
            ),
        ));
    }
    let len = (rows - 1)
        .checked_mul(stride)
        .and_then(|n| n.checked_add(row))
        .filter(|n| {
            n.checked_mul(size)
                .is_some_and(|b| b <= isize::MAX as usize)
        })
        .ok_or_else(|| Fail(UNIPOSE9D_ERR_INVALID, format!("{what}: size overflows")))?;
    // SAFETY: non-null, aligned, and `len` elements readable by the caller's contract.
    Ok((unsafe { std::slice::from_raw_parts(p, len) }, stride))
}

/// Loads an estimator: `weights_path` is a safetensors file (`docs/WEIGHTS.md`);
/// `config_json` is NULL for the paper's settings or an EstimatorConfig JSON object (fields left
/// out keep their defaults; `"threads": n` sets the worker threads). Returns NULL on error.
///
/// # Safety
/// Each pointer is NULL or a NUL-terminated string.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn unipose9d_estimator_new(
    weights_path: *const c_char,
    config_json: *const c_char,
) -> *mut unipose9d_estimator {
    guard(
        |_| std::ptr::null_mut(),
        || {
            // SAFETY: the caller passes NUL-terminated strings or NULL.
            let path = unsafe { str_arg(weights_path, "weights_path") }?;
            let cfg = if config_json.is_null() {
                EstimatorConfig::default()
            } else {
                // SAFETY: as above.
                let text = unsafe { str_arg(config_json, "config_json") }?;
                EstimatorConfig::from_json_str(text)?
            };
            let inner = Estimator::load(path, cfg)?;
            Ok(Box::into_raw(Box::new(unipose9d_estimator { inner })))
        },
    )
}

/// Frees an estimator from `unipose9d_estimator_new`; NULL is ignored.
///
/// # Safety
/// `estimator` is NULL or from `unipose9d_estimator_new`, not freed before.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn unipose9d_estimator_free(estimator: *mut unipose9d_estimator) {
    guard(
        |_| (),
        || {
            if !estimator.is_null() {
                // SAFETY: `estimator` came from `Box::into_raw` in `unipose9d_estimator_new` and
                // is freed once, by the caller's contract.
                drop(unsafe { Box::from_raw(estimator) });
            }
            Ok(())
        },
    )
}

/// Estimates the pose of each of `n_masks` objects of one RGB-D frame.
/// `rgb`: `height` rows of `width` × 3 bytes (R, G, B), `rgb_stride` bytes apart;
/// `depth`: `height` rows of `width` uint16 units, `depth_stride` bytes apart, `depth_scale_mm`
/// millimetres per unit (0 and 65535 = no reading); `fx, fy, cx, cy`: pinhole intrinsics (px);
/// `masks`: `n_masks` pointers to `width` × `height` bytes each (nonzero = object, rows packed);
/// `out`: `n_masks` poses, written in mask order. Returns the number of objects that got a pose
/// (failed objects have `ok = 0`, their messages in `unipose9d_last_error()`), or a negative code.
///
/// # Safety
/// Each pointer is NULL or valid for the sizes above; `estimator` is from `unipose9d_estimator_new`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn unipose9d_estimate_rgbd(
    estimator: *const unipose9d_estimator,
    width: u32,
    height: u32,
    rgb: *const u8,
    rgb_stride: usize,
    depth: *const u16,
    depth_stride: usize,
    depth_scale_mm: f64,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    masks: *const *const u8,
    n_masks: usize,
    seed: u64,
    out: *mut unipose9d_pose,
) -> i32 {
    guard(
        |code| code,
        || {
            if estimator.is_null() {
                return Err(null("estimator"));
            }
            if masks.is_null() {
                return Err(null("masks"));
            }
            if out.is_null() {
                return Err(null("out"));
            }
            if n_masks == 0 {
                return Err(Fail(UNIPOSE9D_ERR_INVALID, "n_masks is 0".into()));
            }
            // SAFETY: non-null and from `unipose9d_estimator_new`, by the caller's contract.
            let est = unsafe { &(*estimator).inner };
            let (w, h) = (width as usize, height as usize);
            // SAFETY: the caller's buffers hold `height` rows at the given strides.
            let (rgb_s, _) = unsafe { rows_arg(rgb, h, rgb_stride, 3 * w, "rgb") }?;
            // SAFETY: as above.
            let (depth_s, depth_st) = unsafe { rows_arg(depth, h, depth_stride, w, "depth") }?;
            let frame = FrameView::new(
                RgbView::new(rgb_s, w, h, rgb_stride)?,
                DepthView::units(depth_s, w, h, depth_st, depth_scale_mm)?,
                Intrinsics { fx, fy, cx, cy },
            )?;
            // SAFETY: `masks` holds `n_masks` pointers by the caller's contract.
            let ptrs = unsafe { std::slice::from_raw_parts(masks, n_masks) };
            let mut views = Vec::with_capacity(n_masks);
            for (i, &p) in ptrs.iter().enumerate() {
                // SAFETY: each mask holds `height` packed rows of `width` bytes.
                let (s, _) = unsafe { rows_arg(p, h, w, w, &format!("masks[{i}]")) }?;
                views.push(MaskView::from_bytes(s, w, h, w)?.with_source(format!("masks[{i}]")));
            }
            let results = est.estimate_view_with_seed(&frame, &views, seed);
            // SAFETY: `out` holds `n_masks` poses by the caller's contract.
            let out = unsafe { std::slice::from_raw_parts_mut(out, n_masks) };
            let mut done = 0;
            let mut failures = Vec::new();
            for (i, (r, o)) in results.into_iter().zip(out.iter_mut()).enumerate() {
                *o = unipose9d_pose::default();
                match r {
                    Ok(e) => {
                        let p = e.camera_from_object;
                        let r = p.rotation_rows();
                        for (k, v) in r.iter().flatten().enumerate() {
                            o.rotation[k] = *v;
                        }
                        o.translation = p.translation.to_array();
                        o.size = p.size.to_array();
                        o.inlier_ratio = e.inlier_ratio;
                        o.confidence = e.confidence.unwrap_or(f64::NAN);
                        o.ok = 1;
                        done += 1;
                    }
                    Err(e) => failures.push(format!("object {i}: {e}")),
                }
            }
            if !failures.is_empty() {
                set_error(&failures.join("\n"));
            }
            Ok(done)
        },
    )
}

/// The last error message of this thread ("" if none); valid until the next call on this thread.
#[unsafe(no_mangle)]
pub extern "C" fn unipose9d_last_error() -> *const c_char {
    LAST_ERROR.with(|e| e.borrow().as_ptr())
}

/// The library version, e.g. "0.1.0" (static storage).
#[unsafe(no_mangle)]
pub extern "C" fn unipose9d_version() -> *const c_char {
    concat!(env!("CARGO_PKG_VERSION"), "\0").as_ptr().cast()
}

/// Copies `data` into `out` (capacity `capacity` values) and returns its length, or the capacity
/// error; `out` may be NULL with capacity 0 to ask for the size.
///
/// # Safety
/// `out` is null or holds `capacity` writable values; `w`, `h` are null or writable.
unsafe fn deliver<T: Copy>(
    data: &[T],
    (width, height): (usize, usize),
    out: *mut T,
    capacity: usize,
    w: *mut u32,
    h: *mut u32,
) -> Result<i64, Fail> {
    if w.is_null() || h.is_null() {
        return Err(null("width/height"));
    }
    // SAFETY: non-null by the check above, writable by the caller's contract.
    unsafe {
        *w = width as u32;
        *h = height as u32;
    }
    if out.is_null() && capacity == 0 {
        return Ok(data.len() as i64);
    }
    if out.is_null() {
        return Err(null("out"));
    }
    if capacity < data.len() {
        return Err(Fail(
            UNIPOSE9D_ERR_CAPACITY,
            format!("out holds {capacity} values, {} needed", data.len()),
        ));
    }
    // SAFETY: `out` holds `capacity ≥ data.len()` values.
    unsafe { std::ptr::copy_nonoverlapping(data.as_ptr(), out, data.len()) };
    Ok(data.len() as i64)
}

/// Reads an 8-bit RGB image file (PNG or JPEG) into `out` (`width` × `height` × 3 bytes, rows
/// packed). With `out` NULL and `capacity` 0 only the size is returned. Returns the number of
/// bytes, or a negative code.
///
/// # Safety
/// `path` is NULL or a NUL-terminated string; `out` is NULL or holds `capacity` bytes; `width`, `height` are NULL or writable.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn unipose9d_read_rgb(
    path: *const c_char,
    out: *mut u8,
    capacity: usize,
    width: *mut u32,
    height: *mut u32,
) -> i64 {
    guard(i64::from, || {
        // SAFETY: NUL-terminated or NULL.
        let path = unsafe { str_arg(path, "path") }?;
        let img = unipose9d::io::load_rgb(path)?;
        // SAFETY: the caller's buffers per the doc comment.
        unsafe {
            deliver(
                &img.data,
                (img.width, img.height),
                out,
                capacity,
                width,
                height,
            )
        }
    })
}

/// Reads a 16-bit depth PNG's raw units into `out` (`width` × `height` values, rows packed); see
/// `unipose9d_read_rgb`. Returns the number of values, or a negative code.
///
/// # Safety
/// As `unipose9d_read_rgb`, with `capacity` in values.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn unipose9d_read_depth(
    path: *const c_char,
    out: *mut u16,
    capacity: usize,
    width: *mut u32,
    height: *mut u32,
) -> i64 {
    guard(i64::from, || {
        // SAFETY: NUL-terminated or NULL.
        let path = unsafe { str_arg(path, "path") }?;
        let (w, h, v) = unipose9d::io::load_depth_units(path)?;
        // SAFETY: the caller's buffers per the doc comment.
        unsafe { deliver(&v, (w, h), out, capacity, width, height) }
    })
}

/// Reads a mask PNG into `out` as 0/1 bytes (`width` × `height`, nonzero pixel = object); see
/// `unipose9d_read_rgb`. Returns the number of bytes, or a negative code.
///
/// # Safety
/// As `unipose9d_read_rgb`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn unipose9d_read_mask(
    path: *const c_char,
    out: *mut u8,
    capacity: usize,
    width: *mut u32,
    height: *mut u32,
) -> i64 {
    guard(i64::from, || {
        // SAFETY: NUL-terminated or NULL.
        let path = unsafe { str_arg(path, "path") }?;
        let m = unipose9d::io::load_mask(path)?;
        let bytes: Vec<u8> = m.data.iter().map(|&b| u8::from(b)).collect();
        // SAFETY: the caller's buffers per the doc comment.
        unsafe { deliver(&bytes, (m.width, m.height), out, capacity, width, height) }
    })
}

/// Reads intrinsics JSON (fx/fy/cx/cy, a 3×3 K) into `out` as fx, fy, cx, cy. Returns 0, or a
/// negative code.
///
/// # Safety
/// `path` is NULL or a NUL-terminated string; `out` is NULL or holds 4 doubles.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn unipose9d_read_intrinsics(path: *const c_char, out: *mut f64) -> i32 {
    guard(
        |code| code,
        || {
            // SAFETY: NUL-terminated or NULL.
            let path = unsafe { str_arg(path, "path") }?;
            if out.is_null() {
                return Err(null("out"));
            }
            let k = unipose9d::io::load_intrinsics(path, None)?;
            // SAFETY: `out` holds 4 doubles by the caller's contract.
            unsafe { std::ptr::copy_nonoverlapping([k.fx, k.fy, k.cx, k.cy].as_ptr(), out, 4) };
            Ok(0)
        },
    )
}
