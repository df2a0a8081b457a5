//! Detections file parser (JSON lines / array, COCO RLE): never panics; decoded masks fit.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(dets) = unipose9d::tools::dataset::detections::parse_detections(
        data,
        std::path::Path::new("/nonexistent/dets.jsonl"),
    ) {
        for d in dets {
            if let unipose9d::tools::dataset::MaskSource::Rle { .. }
            | unipose9d::tools::dataset::MaskSource::Bbox(_) = d.mask
            {
                let _ = d.mask.load(64, 48);
            }
        }
    }
    if let Ok(s) = std::str::from_utf8(data) {
        if let Ok(c) = unipose9d::tools::dataset::detections::decode_coco_rle_string(s) {
            let _ = unipose9d::tools::dataset::detections::rle_to_mask(8, 8, &c);
        }
    }
});
