//! Input loaders : every bad file gives a typed error that names it.

use image::{ImageBuffer, Luma, Rgb};
use std::path::{Path, PathBuf};
use unipose9d::Error;
use unipose9d::io::{
    self, Frame, Intrinsics, decode_depth_png, decode_mask, decode_mask_id, decode_rgb, load_depth,
    load_intrinsics, load_mask, load_mask_id, load_rgb, npy, parse_intrinsics,
};

fn write_png16(path: &Path, w: u32, h: u32, f: impl Fn(u32, u32) -> u16) {
    ImageBuffer::<Luma<u16>, _>::from_fn(w, h, |x, y| Luma([f(x, y)]))
        .save(path)
        .unwrap();
}
fn write_png8(path: &Path, w: u32, h: u32, f: impl Fn(u32, u32) -> u8) {
    ImageBuffer::<Luma<u8>, _>::from_fn(w, h, |x, y| Luma([f(x, y)]))
        .save(path)
        .unwrap();
}
fn write_rgb(path: &Path, w: u32, h: u32) {
    ImageBuffer::<Rgb<u8>, _>::from_fn(w, h, |x, y| Rgb([x as u8, y as u8, 7]))
        .save(path)
        .unwrap();
}
fn png_bytes(path: &Path) -> Vec<u8> {
    std::fs::read(path).unwrap()
}
/// The error names the file and says something about the problem.
fn names(e: &Error, path: &Path, what: &str) {
    let s = e.to_string();
    assert!(
        s.contains(&path.display().to_string()),
        "{s:?} should name {path:?}"
    );
    assert!(
        s.to_lowercase().contains(what),
        "{s:?} should mention {what:?}"
    );
}

struct Dir(tempfile::TempDir);
impl Dir {
    fn new() -> Self {
        Dir(tempfile::tempdir().unwrap())
    }
    fn p(&self, name: &str) -> PathBuf {
        self.0.path().join(name)
    }
}

#[test]
fn rgb_png_and_jpeg() {
    let d = Dir::new();
    write_rgb(&d.p("a.png"), 5, 4);
    let img = load_rgb(d.p("a.png")).unwrap();
    assert_eq!((img.width, img.height, img.data.len()), (5, 4, 60));
    assert_eq!(img.pixel(3, 2), [3, 2, 7]);
    assert_eq!(img.source, d.p("a.png").display().to_string());
    write_rgb(&d.p("a.jpg"), 16, 8);
    let j = load_rgb(d.p("a.jpg")).unwrap();
    assert_eq!((j.width, j.height), (16, 8));
    // Grey input is expanded to RGB.
    write_png8(&d.p("g.png"), 3, 3, |x, _| x as u8 * 10);
    assert_eq!(load_rgb(d.p("g.png")).unwrap().pixel(2, 0), [20, 20, 20]);
    // From a buffer.
    let b = decode_rgb(&png_bytes(&d.p("a.png"))).unwrap();
    assert_eq!(b.data, img.data);
    assert_eq!(b.source, io::BUFFER);
}

#[test]
fn missing_and_corrupt_files() {
    let d = Dir::new();
    let missing = d.p("nope.png");
    let e = load_rgb(&missing).unwrap_err();
    assert!(matches!(e, Error::Io { .. }), "{e:?}");
    names(&e, &missing, "no such file");
    assert!(matches!(load_depth(&missing, 1.0), Err(Error::Io { .. })));
    assert!(matches!(load_mask(&missing), Err(Error::Io { .. })));
    assert!(matches!(
        load_intrinsics(&missing, None),
        Err(Error::Io { .. })
    ));

    // Not an image at all.
    let junk = d.p("junk.png");
    std::fs::write(&junk, b"hello, not a png").unwrap();
    let e = load_rgb(&junk).unwrap_err();
    assert!(matches!(e, Error::BadFile { .. }), "{e:?}");
    names(&e, &junk, "png");
    // A truncated PNG.
    write_rgb(&d.p("ok.png"), 32, 32);
    let bytes = png_bytes(&d.p("ok.png"));
    let cut = d.p("cut.png");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    for e in [
        load_rgb(&cut).unwrap_err(),
        load_mask(&cut).unwrap_err(),
        load_depth(&cut, 1.0).unwrap_err(),
    ] {
        assert!(matches!(e, Error::BadFile { .. }), "{e:?}");
        names(&e, &cut, "corrupt");
    }
    // Buffers are named "<buffer>".
    let e = decode_rgb(b"xx").unwrap_err();
    assert!(e.to_string().contains("<buffer>"), "{e}");
}

#[test]
fn depth_png_units_and_no_reading() {
    let d = Dir::new();
    let p = d.p("depth.png");
    write_png16(&p, 4, 2, |x, y| match (x, y) {
        (0, 0) => 0,
        (1, 0) => 65535,
        _ => 1000 + x as u16,
    });
    let m = load_depth(&p, 1.0).unwrap();
    assert_eq!((m.width, m.height), (4, 2));
    assert_eq!(m.at(0, 0), 0.0);
    assert_eq!(m.at(1, 0), 0.0);
    assert!((m.at(2, 0) - 1.002).abs() < 1e-6);
    // BOP depth scale 0.1 mm per unit.
    let s = load_depth(&p, 0.1).unwrap();
    assert!((s.at(3, 1) - 0.1003).abs() < 1e-6);
    assert_eq!(decode_depth_png(&png_bytes(&p), 1.0).unwrap().data, m.data);
    // Bad depth scale.
    for bad in [0.0, -1.0, f64::NAN] {
        let e = load_depth(&p, bad).unwrap_err();
        assert!(matches!(e, Error::InvalidInput { .. }), "{e:?}");
        names(&e, &p, "depth scale");
    }
    // 8-bit PNG is not a depth map.
    let p8 = d.p("depth8.png");
    write_png8(&p8, 4, 2, |_, _| 3);
    let e = load_depth(&p8, 1.0).unwrap_err();
    names(&e, &p8, "16-bit");
}

#[test]
fn depth_npy() {
    let d = Dir::new();
    let p = d.p("depth.npy");
    let vals = [0.5f32, 0.0, f32::NAN, 1.25, 2.0, -1.0];
    std::fs::write(&p, npy::encode_f32(&[2, 3], &vals)).unwrap();
    let m = load_depth(&p, 1.0).unwrap();
    assert_eq!((m.width, m.height), (3, 2));
    assert_eq!(m.data, vec![0.5, 0.0, 0.0, 1.25, 2.0, 0.0]);
    // '<u2' with a depth scale, version 2.0 header, Fortran order.
    let header = "{'descr': '<u2', 'fortran_order': True, 'shape': (2, 3), }\n";
    let mut b = b"\x93NUMPY\x02\x00".to_vec();
    b.extend_from_slice(&(header.len() as u32).to_le_bytes());
    b.extend_from_slice(header.as_bytes());
    // Column-major: (0,0) (1,0) (0,1) (1,1) (0,2) (1,2).
    for v in [100u16, 400, 200, 500, 300, 65535] {
        b.extend_from_slice(&v.to_le_bytes());
    }
    let u = npy::decode_depth_npy(&b, 10.0).unwrap();
    assert_eq!(u.data, vec![1.0, 2.0, 3.0, 4.0, 5.0, 0.0]);
    // Errors name the file.
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        ("magic.npy", b"NUMPY...".to_vec(), "magic"),
        (
            "dtype.npy",
            {
                let mut v = npy::encode_f32(&[2, 3], &vals);
                let i = v.windows(3).position(|w| w == b"<f4").unwrap();
                v[i..i + 3].copy_from_slice(b"<i8");
                v
            },
            "dtype",
        ),
        (
            "short.npy",
            {
                let v = npy::encode_f32(&[2, 3], &vals);
                v[..v.len() - 5].to_vec()
            },
            "truncated",
        ),
        (
            "shape.npy",
            {
                let mut v = npy::encode_f32(&[2, 3], &vals);
                let i = v.windows(6).position(|w| w == b"(2, 3)").unwrap();
                v[i..i + 6].copy_from_slice(b"(6,)  ");
                v
            },
            "shape",
        ),
    ];
    for (name, bytes, what) in cases {
        let p = d.p(name);
        std::fs::write(&p, bytes).unwrap();
        let e = load_depth(&p, 1.0).unwrap_err();
        assert!(matches!(e, Error::BadFile { .. }), "{e:?}");
        names(&e, &p, what);
    }
}

#[test]
fn masks_binary_and_instance_id() {
    let d = Dir::new();
    let p = d.p("mask.png");
    write_png8(&p, 4, 3, |x, y| if x == y { 255 } else { 0 });
    let m = load_mask(&p).unwrap();
    assert_eq!(m.count(), 3);
    assert!(m.get(1, 1) && !m.get(1, 0));
    assert_eq!(m.bbox(), Some([0, 2, 0, 2]));
    // Any nonzero value counts.
    write_png8(&p, 4, 3, |x, _| x as u8);
    assert_eq!(load_mask(&p).unwrap().count(), 9);
    assert_eq!(decode_mask(&png_bytes(&p)).unwrap().count(), 9);
    // Instance ids (NOCS style: 255 background), 8- and 16-bit.
    write_png8(&p, 4, 3, |x, _| [255, 1, 2, 2][x as usize]);
    let two = load_mask_id(&p, 2).unwrap();
    assert_eq!(two.count(), 6);
    assert!(two.source.ends_with("#2"));
    assert_eq!(decode_mask_id(&png_bytes(&p), 1).unwrap().count(), 3);
    assert_eq!(load_mask_id(&p, 7).unwrap().count(), 0);
    let p16 = d.p("ids16.png");
    write_png16(&p16, 4, 3, |x, y| (x + 4 * y) as u16 * 300);
    assert_eq!(load_mask_id(&p16, 1500).unwrap().count(), 1);
    // An RGB image is not an instance-id mask, but is a binary mask.
    let rgb = d.p("rgb.png");
    write_rgb(&rgb, 4, 3);
    let e = load_mask_id(&rgb, 1).unwrap_err();
    names(&e, &rgb, "single-channel");
    assert_eq!(load_mask(&rgb).unwrap().count(), 12);
}

#[test]
fn intrinsics_forms() {
    let want = Intrinsics::new(500.0, 501.0, 320.0, 240.0).unwrap();
    for json in [
        r#"{"fx": 500, "fy": 501, "cx": 320, "cy": 240, "width": 640}"#,
        r#"{"K": [500, 0, 320, 0, 501, 240, 0, 0, 1]}"#,
        r#"{"cam_K": [[500, 0, 320], [0, 501, 240], [0, 0, 1]]}"#,
        r#"[[500, 0, 320], [0, 501, 240], [0, 0, 1]]"#,
        r#"{"intrinsics": {"fx": 500, "fy": 501, "cx": 320, "cy": 240}}"#,
        r#"{"7": {"cam_K": [500, 0, 320, 0, 501, 240, 0, 0, 1], "depth_scale": 0.1}}"#,
    ] {
        assert_eq!(
            parse_intrinsics(json.as_bytes(), None).unwrap(),
            want,
            "{json}"
        );
    }
    // BOP scene_camera.json with several entries: the image id picks one.
    let d = Dir::new();
    let p = d.p("scene_camera.json");
    std::fs::write(
        &p,
        r#"{"0": {"cam_K": [500, 0, 320, 0, 501, 240, 0, 0, 1], "depth_scale": 0.1},
            "12": {"cam_K": [600, 0, 330, 0, 601, 250, 0, 0, 1], "depth_scale": 0.1}}"#,
    )
    .unwrap();
    assert_eq!(load_intrinsics(&p, Some(0)).unwrap(), want);
    assert_eq!(load_intrinsics(&p, Some(12)).unwrap().fx, 600.0);
    let cams = io::load_scene_camera(&p).unwrap();
    assert_eq!(cams.len(), 2);
    assert_eq!(cams[&12].depth_scale, 0.1);
    names(&load_intrinsics(&p, Some(3)).unwrap_err(), &p, "image id 3");
    names(&load_intrinsics(&p, None).unwrap_err(), &p, "image id");
    // Serde round trip.
    let s = serde_json::to_string(&want).unwrap();
    assert_eq!(serde_json::from_str::<Intrinsics>(&s).unwrap(), want);
}

#[test]
fn intrinsics_bad_values_name_the_file() {
    let d = Dir::new();
    let cases = [
        (
            "neg.json",
            r#"{"fx": -500, "fy": 500, "cx": 1, "cy": 1}"#,
            "positive",
        ),
        (
            "zero.json",
            r#"{"K": [500, 0, 1, 0, 0, 1, 0, 0, 1]}"#,
            "positive",
        ),
        (
            "str.json",
            r#"{"fx": "500", "fy": 500, "cx": 1, "cy": 1}"#,
            "number",
        ),
        ("nofy.json", r#"{"fx": 500, "cx": 1, "cy": 1}"#, "fy"),
        (
            "k8.json",
            r#"{"K": [500, 0, 1, 0, 500, 1, 0, 0]}"#,
            "9 numbers",
        ),
        (
            "row.json",
            r#"{"K": [500, 0, 1, 0, 500, 1, 0, 1, 1]}"#,
            "[0, 0, 1]",
        ),
        (
            "skew.json",
            r#"{"K": [500, 3, 1, 0, 500, 1, 0, 0, 1]}"#,
            "skew",
        ),
        ("broken.json", r#"{"fx": 500,"#, "invalid json"),
        ("other.json", r#"{"focal": 500}"#, "expected"),
        (
            "huge.json",
            r#"{"fx": 1e999, "fy": 500, "cx": 1, "cy": 1}"#,
            "",
        ),
        (
            "bopneg.json",
            r#"{"1": {"cam_K": [0, 0, 1, 0, 5, 1, 0, 0, 1]}}"#,
            "positive",
        ),
        (
            "bopscale.json",
            r#"{"1": {"cam_K": [5, 0, 1, 0, 5, 1, 0, 0, 1], "depth_scale": -1}}"#,
            "depth_scale",
        ),
    ];
    for (name, json, what) in cases {
        let p = d.p(name);
        std::fs::write(&p, json).unwrap();
        let e = load_intrinsics(&p, None).unwrap_err();
        assert!(
            matches!(e, Error::BadFile { .. } | Error::InvalidInput { .. }),
            "{name}: {e:?}"
        );
        names(&e, &p, what);
    }
    assert!(Intrinsics::new(f64::NAN, 1.0, 0.0, 0.0).is_err());
    assert!(Intrinsics::new(1.0, 1.0, f64::INFINITY, 0.0).is_err());
}

#[test]
fn frame_from_files_and_size_mismatch() {
    let d = Dir::new();
    write_rgb(&d.p("rgb.png"), 8, 6);
    write_png16(&d.p("depth.png"), 8, 6, |_, _| 800);
    write_png16(&d.p("small.png"), 4, 6, |_, _| 800);
    std::fs::write(d.p("k.json"), r#"{"fx": 50, "fy": 50, "cx": 4, "cy": 3}"#).unwrap();
    let f = Frame::load(d.p("rgb.png"), d.p("depth.png"), 1.0, d.p("k.json"), None).unwrap();
    assert_eq!((f.width(), f.height()), (8, 6));
    assert!((f.depth.at(1, 1) - 0.8).abs() < 1e-6);
    assert!(!f.depth_predicted);
    assert!(f.clone().with_depth_predicted(true).depth_predicted);
    let e = Frame::load(d.p("rgb.png"), d.p("small.png"), 1.0, d.p("k.json"), None).unwrap_err();
    assert!(matches!(e, Error::ShapeMismatch { .. }), "{e:?}");
    names(&e, &d.p("small.png"), "8x6");
    names(&e, &d.p("rgb.png"), "4x6");
    // Mask size mismatch names the mask.
    write_png8(&d.p("m.png"), 7, 6, |_, _| 255);
    let m = load_mask(d.p("m.png")).unwrap();
    let e = f.check_mask(&m).unwrap_err();
    names(&e, &d.p("m.png"), "7x6");
    // Buffers of the wrong length.
    assert!(matches!(
        io::RgbImage::from_raw(2, 2, vec![0; 5]),
        Err(Error::ShapeMismatch { .. })
    ));
    assert!(matches!(
        io::DepthMap::from_raw(2, 2, vec![0.0; 3]),
        Err(Error::ShapeMismatch { .. })
    ));
}
