/* unipose9d C ABI: category-agnostic 9D object pose from one RGB-D frame.
 * Generated from capi/src/lib.rs by capi/tests/header.rs; do not edit by hand.
 * Regenerate: UNIPOSE9D_BLESS=1 cargo test -p unipose9d-capi --test header
 * Library: libunipose9d_c (cargo build --release -p unipose9d-capi); docs/EMBEDDING.md. */
#ifndef UNIPOSE9D_H
#define UNIPOSE9D_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

// A null pointer was given where one is required.
#define UNIPOSE9D_ERR_NULL (-1)

// An input value is invalid (sizes, strides, intrinsics, config, weights).
#define UNIPOSE9D_ERR_INVALID (-2)

// A file could not be read.
#define UNIPOSE9D_ERR_IO (-3)

// An output buffer is too small; the size needed is in the message.
#define UNIPOSE9D_ERR_CAPACITY (-4)

// An internal error was caught at the boundary (a bug: please report it with the message).
#define UNIPOSE9D_ERR_PANIC (-5)

// One object's pose: `camera_from_object`, metres. Zero except `ok` when the object failed.
typedef struct unipose9d_pose {
    // 1 when the object got a pose, 0 when it failed (see `unipose9d_last_error()`).
    int32_t ok;
    // Rotation, row-major 3×3 (object → camera).
    double rotation[9];
    // Translation of the box centre (m).
    double translation[3];
    // Box size along the object's x, y, z (m).
    double size[3];
    // Inlier pairs of the best RANSAC set over the kept pairs.
    double inlier_ratio;
    // Calibrated probability that the pose is within 10° and 5 cm; NaN when the weights carry
    // no confidence model (`docs/EVAL.md` "Confidence").
    double confidence;
} unipose9d_pose;

// An opaque loaded model (weights plus settings); thread-safe: one estimator can be used from
// many threads at once.
typedef struct unipose9d_estimator unipose9d_estimator;

// Loads an estimator: `weights_path` is a safetensors file (`docs/WEIGHTS.md`);
// `config_json` is NULL for the paper's settings or an EstimatorConfig JSON object (fields left
// out keep their defaults; `"threads": n` sets the worker threads). Returns NULL on error.
//
// # Safety
// Each pointer is NULL or a NUL-terminated string.
unipose9d_estimator *unipose9d_estimator_new(
    const char *weights_path,
    const char *config_json);

// Frees an estimator from `unipose9d_estimator_new`; NULL is ignored.
//
// # Safety
// `estimator` is NULL or from `unipose9d_estimator_new`, not freed before.
void unipose9d_estimator_free(
    unipose9d_estimator *estimator);

// Estimates the pose of each of `n_masks` objects of one RGB-D frame.
// `rgb`: `height` rows of `width` × 3 bytes (R, G, B), `rgb_stride` bytes apart;
// `depth`: `height` rows of `width` uint16 units, `depth_stride` bytes apart, `depth_scale_mm`
// millimetres per unit (0 and 65535 = no reading); `fx, fy, cx, cy`: pinhole intrinsics (px);
// `masks`: `n_masks` pointers to `width` × `height` bytes each (nonzero = object, rows packed);
// `out`: `n_masks` poses, written in mask order. Returns the number of objects that got a pose
// (failed objects have `ok = 0`, their messages in `unipose9d_last_error()`), or a negative code.
//
// # Safety
// Each pointer is NULL or valid for the sizes above; `estimator` is from `unipose9d_estimator_new`.
int32_t unipose9d_estimate_rgbd(
    const unipose9d_estimator *estimator,
    uint32_t width,
    uint32_t height,
    const uint8_t *rgb,
    size_t rgb_stride,
    const uint16_t *depth,
    size_t depth_stride,
    double depth_scale_mm,
    double fx,
    double fy,
    double cx,
    double cy,
    const uint8_t *const *masks,
    size_t n_masks,
    uint64_t seed,
    unipose9d_pose *out);

// The last error message of this thread ("" if none); valid until the next call on this thread.
const char *unipose9d_last_error(void);

// The library version, e.g. "0.1.0" (static storage).
const char *unipose9d_version(void);

// Reads an 8-bit RGB image file (PNG or JPEG) into `out` (`width` × `height` × 3 bytes, rows
// packed). With `out` NULL and `capacity` 0 only the size is returned. Returns the number of
// bytes, or a negative code.
//
// # Safety
// `path` is NULL or a NUL-terminated string; `out` is NULL or holds `capacity` bytes; `width`, `height` are NULL or writable.
int64_t unipose9d_read_rgb(
    const char *path,
    uint8_t *out,
    size_t capacity,
    uint32_t *width,
    uint32_t *height);

// Reads a 16-bit depth PNG's raw units into `out` (`width` × `height` values, rows packed); see
// `unipose9d_read_rgb`. Returns the number of values, or a negative code.
//
// # Safety
// As `unipose9d_read_rgb`, with `capacity` in values.
int64_t unipose9d_read_depth(
    const char *path,
    uint16_t *out,
    size_t capacity,
    uint32_t *width,
    uint32_t *height);

// Reads a mask PNG into `out` as 0/1 bytes (`width` × `height`, nonzero pixel = object); see
// `unipose9d_read_rgb`. Returns the number of bytes, or a negative code.
//
// # Safety
// As `unipose9d_read_rgb`.
int64_t unipose9d_read_mask(
    const char *path,
    uint8_t *out,
    size_t capacity,
    uint32_t *width,
    uint32_t *height);

// Reads intrinsics JSON (fx/fy/cx/cy, a 3×3 K) into `out` as fx, fy, cx, cy. Returns 0, or a
// negative code.
//
// # Safety
// `path` is NULL or a NUL-terminated string; `out` is NULL or holds 4 doubles.
int32_t unipose9d_read_intrinsics(
    const char *path,
    double *out);

#ifdef __cplusplus
}
#endif

#endif /* UNIPOSE9D_H */
