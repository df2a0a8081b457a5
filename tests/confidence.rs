//! The calibrated confidence end to end (`docs/EVAL.md` "Confidence"): `batch` records carry the
//! signals, `calibrate` fits on them and writes weights whose tensors are the input's, `estimate`
//! with those weights gives each object the model's probability of its signals (in [0, 1]) and
//! without them `null`, `eval --protocol accuracy` adds the reliability table, the ECE and the
//! diagram; broken confidence metadata is refused at load with an error naming the key.
#![cfg(feature = "tools")]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;
use unipose9d::geometry::ConfidenceSignals;
use unipose9d::geometry::confidence::{ConfidenceModel, META_CONFIDENCE};
use unipose9d::model::loader::{header_from_bytes, read_header, with_metadata};
use unipose9d::tools::synth::{SynthConfig, generate};
use unipose9d::{Error, Estimator, EstimatorConfig};

const BIN: &str = env!("CARGO_BIN_EXE_unipose9d");

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn shipped() -> PathBuf {
    root().join("weights/unipose9d.safetensors")
}

/// A copy of the shipped weights without their confidence model (the header's metadata entry
/// removed; tensors and offsets untouched), written into `dir`.
fn uncalibrated(dir: &Path) -> PathBuf {
    let bytes = std::fs::read(shipped()).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let mut header: serde_json::Map<String, Value> =
        serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    header
        .get_mut("__metadata__")
        .and_then(Value::as_object_mut)
        .unwrap()
        .remove(META_CONFIDENCE);
    let json = serde_json::to_vec(&header).unwrap();
    let mut out = (json.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(&json);
    out.extend_from_slice(&bytes[8 + n..]);
    let p = dir.join("uncalibrated.safetensors");
    std::fs::write(&p, out).unwrap();
    p
}

fn run(args: &[&str]) -> Output {
    let o = Command::new(BIN)
        .args(args)
        .env_remove("UNIPOSE9D_WEIGHTS")
        .current_dir(root())
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{args:?}: {:?}\nstdout: {}\nstderr: {}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn batch(data: &Path, out: &Path, weights: Option<&Path>) {
    let mut args = vec![
        "batch",
        "--format",
        "bop",
        "--preset",
        "fast",
        "--pairs",
        "256",
        "--quiet",
        "--allow-failures",
        "--dataset",
        s(data),
        "--out",
        s(out),
    ];
    if let Some(w) = weights {
        args.extend(["--weights", s(w)]);
    }
    run(&args);
}

fn lines(path: &Path) -> Vec<Value> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn calibrate_then_estimate_and_eval_carry_the_confidence() {
    let t = tempfile::tempdir().unwrap();
    let data = t.path().join("calib");
    let cfg = SynthConfig {
        views_per_scene: 2,
        ..SynthConfig::default()
    };
    generate(&data, 2, 8000, &cfg).unwrap();
    let uncal = uncalibrated(t.path());
    let res = t.path().join("calib.jsonl");
    batch(&data, &res, Some(&uncal));
    let recs = lines(&res);
    assert!(recs.len() >= 4, "{} records", recs.len());
    for r in recs.iter().filter(|r| r.get("error").is_none()) {
        // Signals always, confidence only with a calibrated model.
        let sig: ConfidenceSignals = serde_json::from_value(r["signals"].clone()).unwrap();
        assert!((0.0..=1.0).contains(&sig.inlier_ratio) && sig.valid_points > 0);
        assert!(r.get("confidence").is_none());
    }

    let cal = t.path().join("cal.safetensors");
    let out = run(&[
        "calibrate",
        "--results",
        s(&res),
        "--dataset",
        s(&data),
        "--weights",
        s(&uncal),
        "--out",
        s(&cal),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("ECE on the calibration data"), "{stdout}");
    assert!(stdout.contains("ln_inlier_ratio"), "{stdout}");

    // The tensors are the input's, byte for byte; the metadata gained the model.
    let (a, b) = (std::fs::read(&uncal).unwrap(), std::fs::read(&cal).unwrap());
    let (sa, sb) = (
        safetensors::SafeTensors::deserialize(&a).unwrap(),
        safetensors::SafeTensors::deserialize(&b).unwrap(),
    );
    assert_eq!(sa.len(), sb.len());
    for (name, ta) in sa.tensors() {
        assert_eq!(ta.data(), sb.tensor(&name).unwrap().data(), "{name}");
    }
    let h = read_header(&cal).unwrap();
    let orig = read_header(&uncal).unwrap();
    assert!(!orig.metadata.contains_key(META_CONFIDENCE));
    for (k, v) in &orig.metadata {
        assert_eq!(h.metadata.get(k), Some(v), "{k}");
    }
    let model = ConfidenceModel::from_metadata(&h.metadata, &cal)
        .unwrap()
        .unwrap();
    assert!(model.fit.n >= 4);

    // estimate: the model's probability of each object's signals, in [0, 1] …
    let pose = t.path().join("pose.json");
    let frame = root().join("samples/synth/000000");
    run(&[
        "estimate",
        "--frame",
        s(&frame),
        "--weights",
        s(&cal),
        "--preset",
        "fast",
        "--out",
        s(&pose),
    ]);
    let v: Value = serde_json::from_str(&std::fs::read_to_string(&pose).unwrap()).unwrap();
    let mut n = 0;
    for o in v["objects"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|o| o["ok"] == true)
    {
        let c = o["estimate"]["confidence"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&c), "{c}");
        let sig: ConfidenceSignals =
            serde_json::from_value(o["estimate"]["signals"].clone()).unwrap();
        assert!((model.predict(&sig) - c).abs() < 1e-12);
        n += 1;
    }
    assert!(n >= 2);
    // … and null with weights that carry no confidence model.
    run(&[
        "estimate",
        "--frame",
        s(&frame),
        "--weights",
        s(&uncal),
        "--preset",
        "fast",
        "--out",
        s(&pose),
    ]);
    let v: Value = serde_json::from_str(&std::fs::read_to_string(&pose).unwrap()).unwrap();
    for o in v["objects"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|o| o["ok"] == true)
    {
        assert!(o["estimate"]["confidence"].is_null(), "{}", o["estimate"]);
    }

    // batch with the calibrated weights writes the confidence; eval reports its calibration.
    let res2 = t.path().join("cal.jsonl");
    batch(&data, &res2, Some(&cal));
    let with: Vec<f64> = lines(&res2)
        .iter()
        .filter_map(|r| r["confidence"].as_f64())
        .collect();
    assert!(!with.is_empty() && with.iter().all(|c| (0.0..=1.0).contains(c)));
    let rep = t.path().join("report");
    run(&[
        "eval",
        "--results",
        s(&res2),
        "--dataset",
        s(&data),
        "--protocol",
        "accuracy",
        "--out",
        s(&rep),
    ]);
    let r: Value =
        serde_json::from_str(&std::fs::read_to_string(rep.join("report.json")).unwrap()).unwrap();
    let c = &r["confidence"];
    assert_eq!(c["bins"].as_array().unwrap().len(), 10, "{r}");
    assert_eq!(c["n"].as_u64().unwrap() as usize, with.len());
    let ece = c["ece"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&ece));
    let binned: u64 = c["bins"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| b["n"].as_u64().unwrap())
        .sum();
    assert_eq!(binned as usize, with.len());
    let md = std::fs::read_to_string(rep.join("report.md")).unwrap();
    assert!(md.contains("expected calibration error"), "{md}");
    let png = image::open(rep.join("reliability.png")).unwrap();
    assert!(png.width() > 100 && png.height() > 100);
}

#[test]
fn broken_confidence_metadata_is_refused_at_load() {
    let t = tempfile::tempdir().unwrap();
    let uncal = uncalibrated(t.path());
    let bytes = std::fs::read(&uncal).unwrap();
    let cfg = || EstimatorConfig {
        threads: Some(1),
        ..EstimatorConfig::fast()
    };
    // Without the key: loads, no model; the shipped weights carry one.
    assert!(
        Estimator::load(&uncal, cfg())
            .unwrap()
            .confidence_model()
            .is_none()
    );
    assert!(
        Estimator::load(shipped(), cfg())
            .unwrap()
            .confidence_model()
            .is_some()
    );
    let good = ConfidenceModel {
        version: 1,
        target: "t".into(),
        features: unipose9d::geometry::confidence::FEATURE_NAMES
            .iter()
            .map(|s| s.to_string())
            .collect(),
        mean: vec![0.0; 8],
        scale: vec![1.0; 8],
        coef: vec![0.1; 8],
        intercept: 0.0,
        l2: 1.0,
        fit: Default::default(),
    };
    let write = |name: &str, json: String| {
        let p = t.path().join(name);
        let b = with_metadata(&bytes, &p, &[(META_CONFIDENCE, json)]).unwrap();
        assert!(header_from_bytes(&b, &p).is_ok());
        std::fs::write(&p, b).unwrap();
        p
    };
    let p = write("good.safetensors", good.to_json().unwrap());
    assert_eq!(
        Estimator::load(&p, cfg()).unwrap().confidence_model(),
        Some(&good)
    );
    let mut wrong = good.clone();
    wrong.features.swap(0, 1);
    for (name, json, needle) in [
        (
            "broken.safetensors",
            "{not json".to_string(),
            "is not a confidence model",
        ),
        ("features.safetensors", wrong.to_json().unwrap(), "features"),
        (
            "short.safetensors",
            good.to_json()
                .unwrap()
                .replace("\"coef\":[0.1,", "\"coef\":["),
            "coef has 7 values",
        ),
    ] {
        let p = write(name, json);
        match Estimator::load(&p, cfg()) {
            Err(Error::BadWeights { path, message }) => {
                assert_eq!(path, p);
                assert!(message.contains(META_CONFIDENCE), "{message}");
                assert!(message.contains(needle), "{message}");
            }
            other => panic!("{name}: expected BadWeights, got {other:?}"),
        }
    }
}
