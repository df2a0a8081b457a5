//! docs/CLI.md stays true to the binary: every option each subcommand's `--help` lists is in
//! that subcommand's options table in docs/CLI.md, and every option the table lists is in
//! `--help`; every environment variable the code reads is in the environment table. Then the
//! documented simple commands run as written (from the repository root).

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::process::Command;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_unipose9d"));
    c.current_dir(ROOT);
    c
}

fn help(args: &[&str]) -> String {
    let out = bin().args(args).arg("--help").output().unwrap();
    assert!(out.status.success(), "{args:?} --help failed");
    String::from_utf8(out.stdout).unwrap()
}

/// The subcommand names of `unipose9d --help`.
fn subcommands() -> Vec<String> {
    let h = help(&[]);
    let mut in_cmds = false;
    let mut v = Vec::new();
    for line in h.lines() {
        if line.starts_with("Commands:") {
            in_cmds = true;
            continue;
        }
        if in_cmds {
            if !line.starts_with("  ") {
                break;
            }
            let name = line.split_whitespace().next().unwrap_or("");
            if !name.is_empty() && name != "help" {
                v.push(name.to_string());
            }
        }
    }
    assert!(v.len() >= 5, "no subcommands parsed from --help:\n{h}");
    v
}

/// `--long` options of one `--help` text (without --help / --version).
fn help_options(h: &str) -> BTreeSet<String> {
    h.lines()
        .filter_map(|l| {
            // Option lines are indented by 2 ("  -o, --out") or 6 ("      --out"); descriptions
            // by more.
            let t = l.trim_start();
            if l.len() - t.len() > 6 {
                return None;
            }
            let t = t.strip_prefix("-").and_then(|t| {
                // "-o, --out <OUT>" or "--out <OUT>"
                t.strip_prefix('-')
                    .or_else(|| t.split_once(", --").map(|(_, r)| r))
            })?;
            let name: String = t
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '-')
                .collect();
            (!name.is_empty() && name != "help" && name != "version").then(|| format!("--{name}"))
        })
        .collect()
}

/// Per subcommand, the options of its table in docs/CLI.md: rows `| `--name …` | … |` under the
/// heading `## \`unipose9d NAME\``.
fn doc_options(md: &str) -> BTreeMap<String, BTreeSet<String>> {
    let mut m: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let mut cur: Option<String> = None;
    for line in md.lines() {
        if let Some(h) = line.strip_prefix("## `unipose9d ") {
            let name = h.split(['`', ' ']).next().unwrap_or("").to_string();
            m.entry(name.clone()).or_default();
            cur = Some(name);
            continue;
        }
        if line.starts_with("## ") {
            cur = None;
            continue;
        }
        if let (Some(c), Some(rest)) = (&cur, line.strip_prefix("| `--")) {
            let name: String = rest
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '-')
                .collect();
            m.get_mut(c).unwrap().insert(format!("--{name}"));
        }
    }
    m
}

#[test]
fn every_option_of_every_subcommand_is_documented_and_vice_versa() {
    let md = std::fs::read_to_string(Path::new(ROOT).join("docs/CLI.md")).unwrap();
    let docs = doc_options(&md);
    let mut problems = Vec::new();
    for sub in subcommands() {
        let have = help_options(&help(&[&sub]));
        let Some(documented) = docs.get(&sub) else {
            problems.push(format!(
                "docs/CLI.md has no section \"## `unipose9d {sub}`\" (options: {})",
                have.iter().cloned().collect::<Vec<_>>().join(" ")
            ));
            continue;
        };
        for o in have.difference(documented) {
            problems.push(format!(
                "docs/CLI.md is missing option {o} of `unipose9d {sub}`: add a row \"| `{o} …` | … |\" to the options table of \"## `unipose9d {sub}`\""
            ));
        }
        for o in documented.difference(&have) {
            problems.push(format!(
                "docs/CLI.md documents {o} for `unipose9d {sub}`, but `unipose9d {sub} --help` has no such option"
            ));
        }
    }
    assert!(problems.is_empty(), "\n{}\n", problems.join("\n"));
}

/// String literals that name environment variables, in every `.rs` file under `src/`.
fn env_vars_in(dir: &Path, out: &mut BTreeSet<String>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            env_vars_in(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            let text = std::fs::read_to_string(&p).unwrap();
            for part in text.split('"').skip(1).step_by(2) {
                let is_var = part.len() > 3
                    && part
                        .chars()
                        .all(|c| c.is_ascii_uppercase() || c.is_ascii_digit() || c == '_')
                    && ["UNIPOSE9D_", "SLURM_", "RAYON_", "JOB_COMPLETION_"]
                        .iter()
                        .any(|p| part.starts_with(p));
                if is_var {
                    out.insert(part.to_string());
                }
            }
        }
    }
}

#[test]
fn every_environment_variable_is_documented() {
    let md = std::fs::read_to_string(Path::new(ROOT).join("docs/CLI.md")).unwrap();
    let table: BTreeSet<String> = md
        .split("## Environment variables")
        .nth(1)
        .expect("docs/CLI.md has no \"## Environment variables\" section")
        .lines()
        .take_while(|l| !l.starts_with("## "))
        .filter_map(|l| l.strip_prefix("| `"))
        .filter_map(|l| l.split('`').next())
        .map(str::to_string)
        .collect();
    let mut used = BTreeSet::new();
    env_vars_in(&Path::new(ROOT).join("src"), &mut used);
    // Variables named in --help ([env: NAME=…]).
    for sub in subcommands() {
        for part in help(&[&sub]).split("[env: ").skip(1) {
            used.insert(part.split('=').next().unwrap().to_string());
        }
    }
    let missing: Vec<_> = used.difference(&table).collect();
    assert!(
        missing.is_empty(),
        "environment variables missing from the \"## Environment variables\" table of docs/CLI.md: {missing:?}"
    );
}

/// The README's and docs' simple commands, run as written from the repository root (writing
/// into a temporary folder instead of the working tree).
#[test]
#[cfg(feature = "embedded-weights")]
fn documented_simple_commands_run() {
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    let run = |args: &[&str]| {
        let out = bin().args(args).output().unwrap();
        assert!(
            out.status.success(),
            "unipose9d {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8(out.stdout).unwrap()
    };
    let info = run(&["info"]);
    assert!(
        info.contains("precision bf16 --bf16 emulated: matrix products on bf16-emulated"),
        "{info}"
    );
    // README: the geometry core on the shipped pairs.
    run(&["solve", "--input", "samples/pairs.json"]);
    // README / docs/CLI.md: estimate from separate files (the embedded default weights).
    run(&[
        "estimate",
        "--rgb",
        "samples/synth/rgb.png",
        "--depth",
        "samples/synth/depth.png",
        "--mask",
        "samples/synth/mask_0.png",
        "--intrinsics",
        "samples/synth/intrinsics.json",
        "--preset",
        "fast",
        "--out",
        &d("pose.json"),
        "--overlay",
        &d("overlay.png"),
    ]);
    // docs/SYNTH.md style: a tiny synthetic dataset, batch over it, merge, eval.
    run(&[
        "synth",
        "--out",
        &d("data"),
        "--scenes",
        "1",
        "--views",
        "1",
        "--preset",
        "small",
        "--seed",
        "3",
    ]);
    run(&[
        "batch",
        "--dataset",
        &d("data"),
        "--format",
        "bop",
        "--out",
        &d("r.jsonl"),
        "--preset",
        "fast",
        "--quiet",
    ]);
    run(&["merge", &d("m.jsonl"), &d("r.jsonl")]);
    run(&[
        "eval",
        "--results",
        &d("m.jsonl"),
        "--dataset",
        &d("data"),
        "--protocol",
        "accuracy",
        "--no-plots",
        "--out",
        &d("report"),
    ]);
    assert!(dir.path().join("report/report.json").is_file());
}
