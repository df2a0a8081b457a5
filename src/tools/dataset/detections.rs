//! Detection files: masks from a detector instead of the ground truth (`docs/DATASETS.md`).
//!
//! A file is either JSON lines (one object per line) or one JSON array of objects (BOP results
//! style). Each object:
//! `{"scene_id": 1, "im_id": 3, "obj_id": 5, "score": 0.9, "mask": "masks/000003_0.png",
//! "mask_id": 2, "segmentation": {"size": [h, w], "counts": …}, "bbox": [x, y, w, h]}` —
//! `scene_id` and `im_id` are required (`image_id` is accepted for `im_id`); the mask is, in order
//! of preference, `mask` (a PNG path relative to the detections file; with `mask_id` an
//! instance-id image), `segmentation` (COCO RLE, compressed string or uncompressed counts, as
//! the BOP challenge's default detections use), or `bbox` (a filled box).

use super::MaskSource;
use crate::io::{self, Mask};
use crate::{Error, Result};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::Path;

/// One detection.
#[derive(Debug, Clone, PartialEq)]
pub struct Detection {
    pub scene_id: u64,
    pub im_id: u64,
    pub obj_id: Option<u64>,
    pub score: Option<f64>,
    pub mask: MaskSource,
}

/// Decodes COCO's compressed RLE string (pycocotools `rleFrString`) into run lengths.
pub fn decode_coco_rle_string(s: &str) -> std::result::Result<Vec<u32>, String> {
    let b = s.as_bytes();
    let mut counts: Vec<i64> = Vec::new();
    let mut p = 0;
    while p < b.len() {
        let (mut x, mut k) = (0i64, 0u32);
        loop {
            let c = *b.get(p).ok_or("truncated RLE string")? as i64 - 48;
            if !(0..64).contains(&c) {
                return Err(format!("bad RLE character {:?}", b[p] as char));
            }
            if k >= 12 {
                return Err("RLE count too long".into());
            }
            x |= (c & 0x1f) << (5 * k);
            let more = c & 0x20 != 0;
            p += 1;
            k += 1;
            if !more {
                if c & 0x10 != 0 {
                    x |= -1i64 << (5 * k);
                }
                break;
            }
        }
        if counts.len() > 2 {
            x += counts[counts.len() - 2];
        }
        counts.push(x);
    }
    counts
        .into_iter()
        .map(|c| u32::try_from(c).map_err(|_| format!("negative or huge RLE count {c}")))
        .collect()
}

/// A mask from COCO RLE run lengths (column-major, alternating background/foreground, starting
/// with background). The runs must cover exactly `width × height` pixels.
pub fn rle_to_mask(width: usize, height: usize, counts: &[u32]) -> Result<Mask> {
    const MAX_PIXELS: usize = 1 << 28;
    let n = width
        .checked_mul(height)
        .filter(|&n| n <= MAX_PIXELS)
        .ok_or_else(|| Error::invalid("RLE mask", format!("size {width}x{height} is too large")))?;
    let total: u64 = counts.iter().map(|&c| c as u64).sum();
    if total != n as u64 {
        return Err(Error::invalid(
            "RLE mask",
            format!("runs cover {total} pixels, {width}x{height} has {n}"),
        ));
    }
    let mut data = vec![false; n];
    let mut pos = 0usize;
    for (k, &c) in counts.iter().enumerate() {
        let c = c as usize;
        if k % 2 == 1 {
            for i in pos..pos + c {
                // Column-major index i = u·height + v.
                data[(i % height) * width + i / height] = true;
            }
        }
        pos += c;
    }
    Ok(Mask::from_raw(width, height, data)?.with_source("<rle>"))
}

fn detection(v: &Value, dir: &Path) -> std::result::Result<Detection, String> {
    let obj = v.as_object().ok_or("a detection must be an object")?;
    let int = |k: &str| obj.get(k).and_then(Value::as_u64);
    let scene_id = int("scene_id").ok_or("scene_id is missing or not an integer")?;
    let im_id = int("im_id")
        .or_else(|| int("image_id"))
        .ok_or("im_id is missing or not an integer")?;
    let mask = if let Some(m) = obj.get("mask") {
        let rel = m.as_str().ok_or("mask must be a path string")?;
        let path = dir.join(rel);
        match obj.get("mask_id") {
            None | Some(Value::Null) => MaskSource::File(path),
            Some(id) => MaskSource::InstanceId {
                path,
                id: id
                    .as_u64()
                    .and_then(|i| u16::try_from(i).ok())
                    .ok_or("mask_id must be an integer 0..65535")?,
            },
        }
    } else if let Some(seg) = obj.get("segmentation") {
        let size = seg
            .get("size")
            .and_then(Value::as_array)
            .filter(|a| a.len() == 2)
            .and_then(|a| Some((a[0].as_u64()? as usize, a[1].as_u64()? as usize)))
            .ok_or("segmentation.size must be [height, width]")?;
        let counts = match seg.get("counts") {
            Some(Value::String(s)) => decode_coco_rle_string(s)?,
            Some(Value::Array(a)) => a
                .iter()
                .map(|c| c.as_u64().and_then(|c| u32::try_from(c).ok()))
                .collect::<Option<Vec<u32>>>()
                .ok_or("segmentation.counts must be non-negative integers")?,
            _ => return Err("segmentation.counts is missing".into()),
        };
        MaskSource::Rle {
            height: size.0,
            width: size.1,
            counts,
        }
    } else if obj.get("bbox").is_some() {
        MaskSource::Bbox(super::numbers::<4>(obj.get("bbox"), "bbox")?)
    } else {
        return Err("no mask, segmentation or bbox".into());
    };
    Ok(Detection {
        scene_id,
        im_id,
        obj_id: int("obj_id").or_else(|| int("category_id")),
        score: obj.get("score").and_then(Value::as_f64),
        mask,
    })
}

/// Parses a detections file's bytes; `path` names it in errors and anchors relative mask paths.
pub fn parse_detections(bytes: &[u8], path: &Path) -> Result<Vec<Detection>> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let text = std::str::from_utf8(bytes).map_err(|_| Error::bad_file(path, "not UTF-8 text"))?;
    let trimmed = text.trim_start();
    if trimmed.starts_with('[') {
        let v: Value = serde_json::from_str(trimmed)
            .map_err(|e| Error::bad_file(path, format!("invalid JSON: {e}")))?;
        let list = v.as_array().map(Vec::as_slice).unwrap_or_default();
        return list
            .iter()
            .enumerate()
            .map(|(k, d)| {
                detection(d, dir).map_err(|m| Error::bad_file(path, format!("detection {k}: {m}")))
            })
            .collect();
    }
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let v: Value = serde_json::from_str(line)
            .map_err(|e| Error::bad_file(path, format!("line {}: invalid JSON: {e}", n + 1)))?;
        out.push(
            detection(&v, dir)
                .map_err(|m| Error::bad_file(path, format!("line {}: {m}", n + 1)))?,
        );
    }
    Ok(out)
}

/// Reads a detections file (JSON lines or a JSON array).
pub fn load_detections(path: impl AsRef<Path>) -> Result<Vec<Detection>> {
    let path = path.as_ref();
    parse_detections(&io::read_file(path)?, path)
}

/// Groups detections by `(scene_id, im_id)`, keeping file order within a frame.
pub fn by_frame(dets: Vec<Detection>) -> BTreeMap<(u64, u64), Vec<Detection>> {
    let mut m: BTreeMap<(u64, u64), Vec<Detection>> = BTreeMap::new();
    for d in dets {
        m.entry((d.scene_id, d.im_id)).or_default().push(d);
    }
    m
}
