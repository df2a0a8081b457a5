//! Preprocessing (CONVENTIONS §2): crop geometry, torch-exact bilinear resize, back-projection, ROI
//! scale, sampling with and without replacement, determinism, and bad input.

use unipose9d::Error;
use unipose9d::io::{DepthMap, Frame, Intrinsics, Mask, RgbImage};
use unipose9d::preprocess::{
    PreprocessConfig, Roi, bilinear_weights, preprocess, preprocess_with_indices, resize_bilinear,
    roi_crop, roi_scale, sample_indices, valid_pixels,
};
use unipose9d::rng::seeded;

fn frame(w: usize, h: usize, depth: impl Fn(usize, usize) -> f32) -> Frame {
    let rgb: Vec<u8> = (0..w * h * 3).map(|i| (i * 7 % 256) as u8).collect();
    let d: Vec<f32> = (0..w * h).map(|i| depth(i % w, i / w)).collect();
    Frame::new(
        RgbImage::from_raw(w, h, rgb).unwrap(),
        DepthMap::from_raw(w, h, d).unwrap(),
        Intrinsics::new(100.0, 110.0, w as f64 / 2.0, h as f64 / 2.0).unwrap(),
    )
    .unwrap()
}

fn rect_mask(w: usize, h: usize, x: i64, y: i64, mw: i64, mh: i64) -> Mask {
    Mask::from_bbox(w, h, x, y, mw, mh)
}

#[test]
fn defaults_follow_spec() {
    let c = PreprocessConfig::default();
    assert_eq!(
        (c.num_points, c.max_depth, c.min_points, c.image_size),
        (1024, 10.0, 32, 224)
    );
    assert_eq!(c.mean, [0.485, 0.456, 0.406]);
    assert_eq!(c.std, [0.229, 0.224, 0.225]);
    let back: PreprocessConfig = serde_json::from_str(r#"{"num_points": 64}"#).unwrap();
    assert_eq!(back.num_points, 64);
    assert_eq!(back.image_size, 224);
}

#[test]
fn roi_square_geometry() {
    // w = 5, h = 2 → side 5, y0 = ymin − ⌊3/2⌋ = ymin − 1.
    assert_eq!(
        Roi::from_bbox([10, 14, 20, 21]),
        Roi {
            x0: 10,
            y0: 19,
            side: 5
        }
    );
    // w = 2, h = 7 → side 7, x0 = xmin − ⌊5/2⌋ = xmin − 2 (may leave the image).
    assert_eq!(
        Roi::from_bbox([0, 1, 3, 9]),
        Roi {
            x0: -2,
            y0: 3,
            side: 7
        }
    );
    // Single pixel.
    assert_eq!(
        Roi::from_bbox([4, 4, 6, 6]),
        Roi {
            x0: 4,
            y0: 6,
            side: 1
        }
    );
    let m = rect_mask(40, 30, 3, 5, 10, 4); // x 3..=12, y 5..=8
    assert_eq!(m.bbox(), Some([3, 12, 5, 8]));
    assert_eq!(
        Roi::from_mask(&m).unwrap(),
        Roi {
            x0: 3,
            y0: 2,
            side: 10
        }
    );
}

#[test]
fn bilinear_hand_computed() {
    // Upscale 2 → 4: scale 0.5, src = 0.5(dst + 0.5) − 0.5 = −0.25 (→ 0), 0.25, 0.75, 1.25.
    let up = resize_bilinear(&[0.0, 100.0], 1, 1, 2, 1, 4).unwrap();
    assert_eq!(up, vec![0.0, 25.0, 75.0, 100.0]);
    // Downscale 4 → 2: scale 2, src = 0.5, 2.5 → averages of neighbours.
    let down = resize_bilinear(&[0.0, 10.0, 20.0, 40.0], 1, 1, 4, 1, 2).unwrap();
    assert_eq!(down, vec![5.0, 30.0]);
    // Identity.
    let same = resize_bilinear(&[1.0, 2.0, 3.0, 4.0], 1, 2, 2, 2, 2).unwrap();
    assert_eq!(same, vec![1.0, 2.0, 3.0, 4.0]);
    // 2-D: 2×2 → 3×3, scale 2/3: src = (2/3)(dst + 0.5) − 0.5 = −1/6 (→ 0), 0.5, 7/6 (→ i0 = 1, i1 = 1).
    let w = bilinear_weights(2, 3);
    assert_eq!((w[0].0, w[0].1, w[0].3), (0, 1, 0.0));
    assert_eq!((w[1].0, w[1].1), (0, 1));
    assert!((w[1].3 - 0.5).abs() < 1e-7);
    assert_eq!((w[2].0, w[2].1), (1, 1));
    let r = resize_bilinear(&[0.0, 8.0, 16.0, 24.0], 1, 2, 2, 3, 3).unwrap();
    let want = [0.0, 4.0, 8.0, 8.0, 12.0, 16.0, 16.0, 20.0, 24.0];
    for (a, b) in r.iter().zip(want) {
        assert!((a - b).abs() < 1e-5, "{r:?}");
    }
}

#[derive(serde::Deserialize)]
struct TorchResize {
    c: usize,
    h: usize,
    w: usize,
    oh: usize,
    ow: usize,
    input: Vec<f32>,
    output: Vec<f32>,
}
#[derive(serde::Deserialize)]
struct TorchCropCase {
    size: usize,
    x0: i64,
    y0: i64,
    side: usize,
    crop: Vec<f32>,
}
#[derive(serde::Deserialize)]
struct TorchCrop {
    width: usize,
    height: usize,
    rgb: Vec<u8>,
    mask: Vec<u8>,
    cases: Vec<TorchCropCase>,
}
#[derive(serde::Deserialize)]
struct TorchData {
    resize: Vec<TorchResize>,
    crop: TorchCrop,
}

fn torch_data() -> TorchData {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/preprocess_torch.json"
    );
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

#[test]
fn bilinear_matches_torch_values() {
    // Values from torch F.interpolate(bilinear, align_corners=False, antialias=False),
    // tests/data/gen_preprocess_torch.py.
    for case in torch_data().resize {
        let got = resize_bilinear(&case.input, case.c, case.h, case.w, case.oh, case.ow).unwrap();
        assert_eq!(got.len(), case.output.len());
        for (a, b) in got.iter().zip(&case.output) {
            assert!(
                (a - b).abs() <= 1e-4,
                "{}x{} -> {}x{}: {a} vs {b}",
                case.h,
                case.w,
                case.oh,
                case.ow
            );
        }
    }
}

#[test]
fn crop_matches_torch_reference() {
    // The reference's crop_image (square ROI leaving the image on the left, holes in the mask).
    let d = torch_data().crop;
    let rgb = RgbImage::from_raw(d.width, d.height, d.rgb).unwrap();
    let mask = Mask::from_raw(d.width, d.height, d.mask.iter().map(|&m| m != 0).collect()).unwrap();
    for case in d.cases {
        let cfg = PreprocessConfig {
            image_size: case.size,
            ..Default::default()
        };
        let (crop, roi) = roi_crop(&rgb, &mask, &cfg).unwrap();
        assert_eq!((roi.x0, roi.y0, roi.side), (case.x0, case.y0, case.side));
        assert_eq!(crop.len(), 3 * case.size * case.size);
        let max_err = crop
            .iter()
            .zip(&case.crop)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(max_err <= 1e-5, "size {}: max error {max_err}", case.size);
    }
}

#[test]
fn crop_zeroes_outside_mask_and_image() {
    // A 1-pixel-wide tall mask at the left edge: the square extends left of the image.
    let f = frame(20, 10, |_, _| 1.0);
    let mut m = Mask::from_bbox(20, 10, 0, 0, 1, 10);
    m.data[5 * 20] = false; // a hole
    let cfg = PreprocessConfig {
        image_size: 10, // side = 10 → identity resize
        min_points: 1,
        ..Default::default()
    };
    let (crop, roi) = roi_crop(&f.rgb, &m, &cfg).unwrap();
    assert_eq!(
        roi,
        Roi {
            x0: -4,
            y0: 0,
            side: 10
        }
    );
    let zero = |c: usize| (0.0 - cfg.mean[c]) / cfg.std[c];
    for c in 0..3 {
        for y in 0..10 {
            for x in 0..10 {
                let got = crop[(c * 10 + y) * 10 + x];
                let want = if x == 4 && y != 5 {
                    let raw = f.rgb.pixel(0, y)[c] as f32;
                    (raw / 255.0 - cfg.mean[c]) / cfg.std[c]
                } else {
                    zero(c)
                };
                assert!((got - want).abs() < 1e-6, "c{c} y{y} x{x}: {got} vs {want}");
            }
        }
    }
}

#[test]
fn back_projection_uv_and_roi_scale() {
    // depth = 0.5 + 0.01 u; only the mask rectangle u 10..14, v 4..9.
    let f = frame(32, 24, |u, _| 0.5 + 0.01 * u as f32);
    let m = rect_mask(32, 24, 10, 4, 5, 6);
    let cfg = PreprocessConfig {
        num_points: 30,
        min_points: 30,
        ..Default::default()
    };
    let all: Vec<usize> = (0..30).collect();
    let p = preprocess_with_indices(&f, &m, &cfg, &all).unwrap();
    assert_eq!(p.num_valid, 30);
    assert_eq!((p.x0, p.y0, p.side), (10, 4, 6));
    for (i, (pt, uv)) in p.points.iter().zip(&p.uv).enumerate() {
        // Row-major order over the valid points.
        let (u, v) = (10 + i % 5, 4 + i / 5);
        assert_eq!(*uv, [u as f32, v as f32]);
        let z = 0.5 + 0.01 * u as f32;
        let x = (u as f64 - 16.0) * z as f64 / 100.0;
        let y = (v as f64 - 12.0) * z as f64 / 110.0;
        assert!((pt[0] as f64 - x).abs() < 1e-7);
        assert!((pt[1] as f64 - y).abs() < 1e-7);
        assert_eq!(pt[2], z);
    }
    // r = max distance to the centroid, checked against a direct computation.
    let n = p.points.len() as f64;
    let c: Vec<f64> = (0..3)
        .map(|k| p.points.iter().map(|q| q[k] as f64).sum::<f64>() / n)
        .collect();
    let want = p
        .points
        .iter()
        .map(|q| {
            (0..3)
                .map(|k| (q[k] as f64 - c[k]).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .fold(0.0, f64::max);
    assert!((p.roi_scale as f64 - want).abs() < 1e-7);
    assert_eq!(roi_scale(&[[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]]), 1.0);
}

#[test]
fn max_depth_and_holes_exclude_points() {
    // u < 4 has depth 20 m (> max_depth), u == 5 has no reading.
    let f = frame(16, 16, |u, _| match u {
        0..=3 => 20.0,
        5 => 0.0,
        _ => 1.0,
    });
    let m = rect_mask(16, 16, 0, 0, 16, 16);
    let cfg = PreprocessConfig::default();
    let v = valid_pixels(&f, &m, &cfg).unwrap();
    assert_eq!(v.len(), 16 * 11);
    assert!(v.iter().all(|&[u, _]| u >= 4 && u != 5));
    // max_depth is inclusive.
    let f = frame(8, 8, |_, _| 10.0);
    assert_eq!(
        valid_pixels(&f, &rect_mask(8, 8, 0, 0, 8, 8), &cfg)
            .unwrap()
            .len(),
        64
    );
}

#[test]
fn sampling_without_and_with_replacement() {
    let mut rng = seeded(3);
    let s = sample_indices(&mut rng, 5000, 1024);
    assert_eq!(s.len(), 1024);
    let mut d = s.clone();
    d.sort_unstable();
    d.dedup();
    assert_eq!(d.len(), 1024, "without replacement: all distinct");
    assert!(s.iter().all(|&i| i < 5000));
    // Exactly enough: a permutation.
    let mut p = sample_indices(&mut rng, 1024, 1024);
    p.sort_unstable();
    assert_eq!(p, (0..1024).collect::<Vec<_>>());
    // Too few: with replacement, N draws, all in range, repeats.
    let w = sample_indices(&mut rng, 100, 1024);
    assert_eq!(w.len(), 1024);
    assert!(w.iter().all(|&i| i < 100));
    let mut d = w.clone();
    d.sort_unstable();
    d.dedup();
    assert!(d.len() <= 100);
    // Roughly uniform: each of 100 values drawn ~10 times out of 1024 → none absent is very likely
    // but we only assert a loose bound on the spread.
    let mut counts = [0usize; 100];
    for &i in &w {
        counts[i] += 1;
    }
    assert!(counts.iter().all(|&c| c < 40));
}

#[test]
fn preprocess_deterministic_for_seed() {
    let f = frame(64, 48, |u, v| 0.6 + 0.002 * (u + v) as f32);
    let m = rect_mask(64, 48, 8, 6, 40, 30);
    let cfg = PreprocessConfig {
        image_size: 32,
        ..Default::default()
    };
    let a = preprocess(&f, &m, &cfg, &mut seeded(42)).unwrap();
    let b = preprocess(&f, &m, &cfg, &mut seeded(42)).unwrap();
    let c = preprocess(&f, &m, &cfg, &mut seeded(43)).unwrap();
    assert_eq!(a, b);
    assert_ne!(a.point_indices, c.point_indices);
    assert_eq!(a.points.len(), 1024);
    assert_eq!(a.crop.len(), 3 * 32 * 32);
    // Replaying the drawn indices gives the same output.
    let r = preprocess_with_indices(&f, &m, &cfg, &a.point_indices).unwrap();
    assert_eq!(r, a);
    // With 1200 valid points and N = 1024: no repeats.
    let mut d = a.point_indices.clone();
    d.sort_unstable();
    d.dedup();
    assert_eq!(d.len(), 1024);
    // Small object (100 valid points): with replacement.
    let small = rect_mask(64, 48, 0, 0, 10, 10);
    let s = preprocess(&f, &small, &cfg, &mut seeded(1)).unwrap();
    assert_eq!((s.num_valid, s.points.len()), (100, 1024));
}

#[test]
fn bad_input_errors() {
    let f = frame(16, 16, |u, _| if u < 2 { 1.0 } else { 0.0 });
    let cfg = PreprocessConfig::default();
    // Too few valid points: 2 columns × 15 rows = 30 < 32.
    let m = rect_mask(16, 16, 0, 0, 16, 15);
    match preprocess(&f, &m, &cfg, &mut seeded(0)) {
        Err(Error::TooFew { found, needed, .. }) => assert_eq!((found, needed), (30, 32)),
        other => panic!("{other:?}"),
    }
    // Empty mask names the mask.
    let empty = Mask::from_raw(16, 16, vec![false; 256])
        .unwrap()
        .with_source("masks/obj.png");
    let e = preprocess(&f, &empty, &cfg, &mut seeded(0)).unwrap_err();
    assert!(matches!(e, Error::InvalidInput { .. }), "{e:?}");
    assert!(e.to_string().contains("masks/obj.png") && e.to_string().contains("empty"));
    // Mask of the wrong size.
    let wrong = rect_mask(8, 16, 0, 0, 4, 4).with_source("small.png");
    let e = preprocess(&f, &wrong, &cfg, &mut seeded(0)).unwrap_err();
    assert!(matches!(e, Error::ShapeMismatch { .. }), "{e:?}");
    assert!(e.to_string().contains("small.png"));
    // Replay index out of range.
    let m = rect_mask(16, 16, 0, 0, 2, 16);
    let e = preprocess_with_indices(&f, &m, &cfg, &[0, 32]).unwrap_err();
    assert!(e.to_string().contains("out of range"), "{e}");
    // Bad config.
    let bad = PreprocessConfig {
        num_points: 0,
        ..Default::default()
    };
    assert!(matches!(
        preprocess(&f, &m, &bad, &mut seeded(0)),
        Err(Error::Config { .. })
    ));
}

/// The PyTorch reference's `preprocess` golden case (conformance/cases/preprocess), through the
/// shared runner `unipose9d::tools::conformance`: every stage within its tolerance, the pixel lists and
/// the masked square exact, the crop to ≤ 1e-5 absolute.
#[cfg(feature = "tools")]
#[test]
fn golden_preprocess_case() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("conformance/cases/preprocess");
    let rep = unipose9d::tools::conformance::run_case(&dir).unwrap();
    for s in &rep.stages {
        eprintln!("{s}");
    }
    assert!(rep.passed());
    let err = |n: &str| {
        rep.stages
            .iter()
            .find(|s| s.stage == n)
            .unwrap_or_else(|| panic!("no stage {n}"))
            .max_abs
    };
    assert_eq!(err("preprocess.valid_count"), 0.0);
    assert_eq!(err("preprocess.uv"), 0.0);
    assert_eq!(err("preprocess.roi"), 0.0);
    assert!(err("preprocess.crop") <= 1e-5);
    assert!(err("preprocess.points") <= 1e-7);
}
