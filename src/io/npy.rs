//! A minimal `.npy` reader (NumPy format versions 1–3) for depth maps: little-endian `<f4`, `<f8`
//! (metres) and `<u2` (depth units, converted with a BOP depth scale), shapes `(H, W)`,
//! `(H, W, 1)` or `(1, H, W)`, C or Fortran order. No dependency beyond std.

use super::{BUFFER, DepthMap};
use crate::{Error, Result};

/// Element type of an array.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dtype {
    F4,
    F8,
    U2,
}

impl Dtype {
    fn size(self) -> usize {
        match self {
            Dtype::F4 => 4,
            Dtype::F8 => 8,
            Dtype::U2 => 2,
        }
    }
}

/// A parsed `.npy` header.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NpyHeader {
    pub dtype: Dtype,
    pub fortran_order: bool,
    pub shape: Vec<usize>,
    /// Byte offset of the data.
    pub data_offset: usize,
}

/// Parses the header of a `.npy` file; `source` names the file in errors.
pub fn parse_header(bytes: &[u8], source: &str) -> Result<NpyHeader> {
    let bad = |m: String| Error::bad_file(source, m);
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(bad("not a .npy file (missing \\x93NUMPY magic)".into()));
    }
    let major = bytes[6];
    let (len, start) = match major {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10usize),
        2 | 3 => {
            if bytes.len() < 12 {
                return Err(bad("truncated .npy header".into()));
            }
            (
                u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
                12,
            )
        }
        v => return Err(bad(format!("unsupported .npy version {v}"))),
    };
    let end = start
        .checked_add(len)
        .filter(|&e| e <= bytes.len())
        .ok_or_else(|| bad("truncated .npy header".into()))?;
    let header = std::str::from_utf8(&bytes[start..end])
        .map_err(|_| bad(".npy header is not text".into()))?;
    let descr = dict_value(header, "descr").ok_or_else(|| bad("header has no 'descr'".into()))?;
    let descr = descr.trim().trim_matches(|c| c == '\'' || c == '"');
    let dtype = match descr {
        "<f4" => Dtype::F4,
        "<f8" => Dtype::F8,
        "<u2" => Dtype::U2,
        d => {
            return Err(bad(format!(
                "unsupported dtype {d:?} (expected '<f4', '<f8' or '<u2')"
            )));
        }
    };
    let fortran = dict_value(header, "fortran_order")
        .ok_or_else(|| bad("header has no 'fortran_order'".into()))?;
    let fortran_order = match fortran.trim() {
        "True" => true,
        "False" => false,
        f => return Err(bad(format!("bad fortran_order {f:?}"))),
    };
    let shape_txt =
        dict_value(header, "shape").ok_or_else(|| bad("header has no 'shape'".into()))?;
    let shape_txt = shape_txt.trim();
    let inner = shape_txt
        .strip_prefix('(')
        .and_then(|s| s.strip_suffix(')'))
        .ok_or_else(|| bad(format!("bad shape {shape_txt:?}")))?;
    let mut shape = Vec::new();
    for part in inner.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        shape.push(
            part.parse::<usize>()
                .map_err(|_| bad(format!("bad shape {shape_txt:?}")))?,
        );
    }
    Ok(NpyHeader {
        dtype,
        fortran_order,
        shape,
        data_offset: end,
    })
}

/// The text of the value for `key` in a Python dict literal (up to the next top-level comma).
fn dict_value<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let pos = header
        .find(&format!("'{key}'"))
        .or_else(|| header.find(&format!("\"{key}\"")))?;
    let rest = &header[pos + key.len() + 2..];
    let rest = rest.trim_start().strip_prefix(':')?;
    let mut depth = 0i32;
    for (i, c) in rest.char_indices() {
        match c {
            '(' | '[' => depth += 1,
            ')' | ']' => depth -= 1,
            ',' | '}' if depth <= 0 => return Some(&rest[..i]),
            _ => {}
        }
    }
    Some(rest)
}

pub(crate) fn decode_depth_npy_named(
    bytes: &[u8],
    depth_scale: f64,
    source: &str,
) -> Result<DepthMap> {
    let h = parse_header(bytes, source)?;
    let (rows, cols) = match h.shape.as_slice() {
        [r, c] | [r, c, 1] | [1, r, c] => (*r, *c),
        s => {
            return Err(Error::bad_file(
                source,
                format!("depth array has shape {s:?}; expected (H, W)"),
            ));
        }
    };
    if rows == 0 || cols == 0 {
        return Err(Error::bad_file(source, "depth array is empty"));
    }
    let n = rows
        .checked_mul(cols)
        .ok_or_else(|| Error::bad_file(source, "depth array is too large"))?;
    let need = n
        .checked_mul(h.dtype.size())
        .and_then(|b| b.checked_add(h.data_offset))
        .ok_or_else(|| Error::bad_file(source, "depth array is too large"))?;
    if bytes.len() < need {
        return Err(Error::bad_file(
            source,
            format!(
                "truncated data: {} bytes, shape {:?} needs {need}",
                bytes.len(),
                h.shape
            ),
        ));
    }
    let data = &bytes[h.data_offset..need];
    let vals: Vec<f32> = match h.dtype {
        Dtype::F4 => data
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .map(|v| if v.is_finite() && v > 0.0 { v } else { 0.0 })
            .collect(),
        Dtype::F8 => data
            .chunks_exact(8)
            .map(|b| f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]) as f32)
            .map(|v| if v.is_finite() && v > 0.0 { v } else { 0.0 })
            .collect(),
        Dtype::U2 => {
            super::image::check_depth_scale(depth_scale, source)?;
            super::image::units_to_metres(
                data.chunks_exact(2)
                    .map(|b| u16::from_le_bytes([b[0], b[1]])),
                depth_scale,
            )
        }
    };
    let vals = if h.fortran_order {
        // Element (r, c) is at c·rows + r.
        let mut t = vec![0.0f32; n];
        for r in 0..rows {
            for c in 0..cols {
                t[r * cols + c] = vals[c * rows + r];
            }
        }
        t
    } else {
        vals
    };
    Ok(DepthMap {
        width: cols,
        height: rows,
        data: vals,
        source: source.to_string(),
    })
}

/// Decodes a depth `.npy` from memory: `<f4`/`<f8` in metres (non-finite or ≤ 0 → 0, "no
/// reading"), `<u2` in depth units (`depth_scale` mm per unit; 0 and 65535 → no reading).
pub fn decode_depth_npy(bytes: &[u8], depth_scale: f64) -> Result<DepthMap> {
    decode_depth_npy_named(bytes, depth_scale, BUFFER)
}

/// Encodes a float32 array of the given C-order `shape` as a little-endian `.npy` (format 1.0),
/// the header padded so the data starts at a multiple of 64 bytes: e.g. a depth map in metres
/// (`[height, width]`) or a NOCS map (`[height, width, 3]`). `data.len()` must be the product of
/// `shape`.
pub fn encode_f32(shape: &[usize], data: &[f32]) -> Vec<u8> {
    debug_assert_eq!(shape.iter().product::<usize>(), data.len());
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape_s = if dims.len() == 1 {
        format!("({},)", dims[0])
    } else {
        format!("({})", dims.join(", "))
    };
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape_s}, }}");
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + data.len() * 4);
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for v in data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}
