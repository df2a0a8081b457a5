//! Fuzz-style robustness tests for every input parser , run in CI: the seed
//! inputs of `fuzz/seeds/<target>/` are mutated (bit flips, byte overwrites, truncation,
//! duplication, splices) from a fixed seed and fed to the parser, which must return `Ok` or `Err`
//! and never panic. The coverage-guided `cargo fuzz` targets in `fuzz/` do the same for longer.
#![cfg(feature = "tools")]

use std::path::Path;
use unipose9d::io;
use unipose9d::rng::{Rng, seeded};
use unipose9d::tools::dataset::detections::{
    decode_coco_rle_string, parse_detections, rle_to_mask,
};

fn seeds(target: &str) -> Vec<Vec<u8>> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fuzz/seeds")
        .join(target);
    let mut out: Vec<Vec<u8>> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| std::fs::read(e.unwrap().path()).unwrap())
        .collect();
    out.sort();
    assert!(!out.is_empty(), "no seeds in {dir:?}");
    out
}

fn below(rng: &mut impl Rng, n: usize) -> usize {
    (rng.next_u64() % n.max(1) as u64) as usize
}

fn mutate(rng: &mut impl Rng, seeds: &[Vec<u8>]) -> Vec<u8> {
    let mut b = seeds[below(rng, seeds.len())].clone();
    for _ in 0..1 + below(rng, 4) {
        let n = b.len();
        match below(rng, 7) {
            0 if n > 0 => {
                let i = below(rng, n);
                b[i] ^= 1 << below(rng, 8);
            }
            1 if n > 0 => {
                let i = below(rng, n);
                b[i] = [0, 1, 0x7f, 0x80, 0xff, b'9', b'-', b'"'][below(rng, 8)];
            }
            2 => b.truncate(below(rng, n + 1)),
            3 if n > 0 => {
                let (i, j) = (below(rng, n), below(rng, n));
                let (lo, hi) = (i.min(j), i.max(j));
                let chunk = b[lo..hi].to_vec();
                b.splice(lo..lo, chunk);
            }
            4 => {
                let other = &seeds[below(rng, seeds.len())];
                let cut = below(rng, n + 1);
                let from = below(rng, other.len() + 1);
                b.truncate(cut);
                b.extend_from_slice(&other[from..]);
            }
            5 => {
                let i = below(rng, n + 1);
                let junk: Vec<u8> = (0..below(rng, 16)).map(|_| rng.next_u32() as u8).collect();
                b.splice(i..i, junk);
            }
            _ if n >= 4 => {
                // Overwrite a 32-bit field (lengths, sizes) with an extreme value.
                let i = below(rng, n - 3);
                let v: u32 = [0, 1, u32::MAX, 0x7fff_ffff, 65535, 1 << 20][below(rng, 6)];
                b[i..i + 4].copy_from_slice(&v.to_be_bytes());
            }
            _ => {}
        }
    }
    b
}

fn run(target: &str, iters: usize, f: impl Fn(&[u8])) {
    let s = seeds(target);
    for b in &s {
        f(b);
    }
    let mut rng = seeded(0x5eed ^ target.len() as u64);
    for _ in 0..iters {
        f(&mutate(&mut rng, &s));
    }
    // Pure random bytes too.
    for _ in 0..iters / 10 {
        let n = below(&mut rng, 256);
        let b: Vec<u8> = (0..n).map(|_| rng.next_u32() as u8).collect();
        f(&b);
    }
}

#[test]
fn depth_png_never_panics() {
    run("depth_png", 6000, |b| {
        if let Ok(d) = io::decode_depth_png(b, 1.0) {
            assert_eq!(d.data.len(), d.width * d.height);
            assert!(d.data.iter().all(|z| z.is_finite() && *z >= 0.0));
        }
    });
}

#[test]
fn depth_npy_never_panics() {
    run("depth_npy", 20000, |b| {
        if let Ok(d) = io::npy::decode_depth_npy(b, 1.0) {
            assert_eq!(d.data.len(), d.width * d.height);
        }
    });
}

#[test]
fn mask_never_panics() {
    run("mask", 6000, |b| {
        if let Ok(m) = io::decode_mask(b) {
            assert_eq!(m.data.len(), m.width * m.height);
            let _ = m.bbox();
        }
        let _ = io::decode_mask_id(b, 1);
    });
}

#[test]
fn rgb_never_panics() {
    run("rgb", 4000, |b| {
        if let Ok(i) = io::decode_rgb(b) {
            assert_eq!(i.data.len(), i.width * i.height * 3);
        }
    });
}

#[test]
fn intrinsics_json_never_panics() {
    run("intrinsics_json", 20000, |b| {
        for id in [None, Some(0)] {
            if let Ok(k) = io::parse_intrinsics(b, id) {
                assert!(k.fx > 0.0 && k.fy > 0.0 && k.fx.is_finite() && k.fy.is_finite());
                assert!(k.cx.is_finite() && k.cy.is_finite());
            }
        }
        let _ = io::parse_scene_camera(b, "<fuzz>");
    });
}

#[test]
fn detections_never_panic() {
    run("detections", 20000, |b| {
        if let Ok(d) = parse_detections(b, Path::new("/nonexistent/dets.jsonl")) {
            for det in d {
                if !matches!(
                    det.mask,
                    unipose9d::tools::dataset::MaskSource::File(_)
                        | unipose9d::tools::dataset::MaskSource::InstanceId { .. }
                ) {
                    let _ = det.mask.load(64, 48);
                }
            }
        }
        if let Ok(s) = std::str::from_utf8(b)
            && let Ok(c) = decode_coco_rle_string(s)
        {
            let _ = rle_to_mask(8, 8, &c);
        }
    });
}
