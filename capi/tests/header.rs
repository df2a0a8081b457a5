//! `include/unipose9d.h` is generated from `capi/src/lib.rs` and must match it byte for byte:
//! this test regenerates the header and fails on any difference (the diff names the first line).
//! After changing the ABI, regenerate with
//! `UNIPOSE9D_BLESS=1 cargo test -p unipose9d-capi --test header`.

use std::path::PathBuf;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A Rust FFI type as C.
fn c_type(t: &str) -> String {
    let t = t.trim();
    if let Some(rest) = t.strip_prefix("*const ") {
        let inner = c_type(rest);
        if rest.trim_start().starts_with('*') {
            format!("{inner}const *")
        } else {
            format!("const {inner} *")
        }
    } else if let Some(rest) = t.strip_prefix("*mut ") {
        let inner = c_type(rest);
        if rest.trim_start().starts_with('*') {
            format!("{inner}*")
        } else {
            format!("{inner} *")
        }
    } else {
        match t {
            "c_char" => "char",
            "u8" => "uint8_t",
            "u16" => "uint16_t",
            "u32" => "uint32_t",
            "u64" => "uint64_t",
            "i32" => "int32_t",
            "i64" => "int64_t",
            "f64" => "double",
            "usize" => "size_t",
            "unipose9d_estimator" | "unipose9d_pose" => t,
            other => panic!("no C type for Rust type {other:?}"),
        }
        .to_string()
    }
}

/// `type name` with C spacing (`char *p`, `double x`).
fn decl(ty: &str, name: &str) -> String {
    if ty.ends_with('*') {
        format!("{ty}{name}")
    } else {
        format!("{ty} {name}")
    }
}

fn comment(doc: &[String], indent: &str) -> String {
    doc.iter()
        .map(|l| {
            if l.is_empty() {
                format!("{indent}//\n")
            } else {
                format!("{indent}// {l}\n")
            }
        })
        .collect()
}

/// The header for the ABI declared in `src`.
fn generate(src: &str) -> String {
    let mut out = String::from(
        "/* unipose9d C ABI: category-agnostic 9D object pose from one RGB-D frame.\n \
         * Generated from capi/src/lib.rs by capi/tests/header.rs; do not edit by hand.\n \
         * Regenerate: UNIPOSE9D_BLESS=1 cargo test -p unipose9d-capi --test header\n \
         * Library: libunipose9d_c (cargo build --release -p unipose9d-capi); docs/EMBEDDING.md. */\n\
         #ifndef UNIPOSE9D_H\n#define UNIPOSE9D_H\n\n#include <stddef.h>\n#include <stdint.h>\n\n\
         #ifdef __cplusplus\nextern \"C\" {\n#endif\n\n",
    );
    let lines: Vec<&str> = src.lines().collect();
    let mut doc: Vec<String> = Vec::new();
    let mut i = 0;
    while i < lines.len() {
        let l = lines[i].trim();
        if let Some(d) = l.strip_prefix("///") {
            doc.push(d.strip_prefix(' ').unwrap_or(d).to_string());
            i += 1;
            continue;
        }
        if l.starts_with("#[") {
            i += 1;
            continue;
        }
        if let Some(rest) = l.strip_prefix("pub const ") {
            // pub const NAME: i32 = -1;
            let (name, rest) = rest.split_once(':').expect("const name");
            let value = rest.split_once('=').expect("const value").1;
            let value = value.trim().trim_end_matches(';');
            out += &comment(&doc, "");
            out += &format!("#define {name} ({value})\n");
        } else if let Some(name) = l
            .strip_prefix("pub struct ")
            .and_then(|r| r.strip_suffix(" {"))
        {
            let mut fields = String::new();
            i += 1;
            let mut fdoc = Vec::new();
            let mut opaque = true;
            while lines[i].trim() != "}" {
                let f = lines[i].trim();
                if let Some(d) = f.strip_prefix("///") {
                    fdoc.push(d.trim_start().to_string());
                } else if let Some(f) = f.strip_prefix("pub ") {
                    opaque = false;
                    let (fname, fty) = f.trim_end_matches(',').split_once(':').expect("field");
                    let fty = fty.trim();
                    fields += &comment(&fdoc, "    ");
                    fdoc.clear();
                    if let Some(arr) = fty.strip_prefix('[').and_then(|a| a.strip_suffix(']')) {
                        let (ety, n) = arr.split_once(';').expect("array");
                        fields += &format!("    {}[{}];\n", decl(&c_type(ety), fname), n.trim());
                    } else {
                        fields += &format!("    {};\n", decl(&c_type(fty), fname));
                    }
                }
                i += 1;
            }
            out += &comment(&doc, "");
            if opaque {
                out += &format!("typedef struct {name} {name};\n");
            } else {
                out += &format!("typedef struct {name} {{\n{fields}}} {name};\n");
            }
        } else if l.starts_with("pub unsafe extern \"C\" fn ")
            || l.starts_with("pub extern \"C\" fn ")
        {
            let mut sig = String::new();
            while !lines[i].trim_end().ends_with('{') {
                sig += lines[i].trim();
                sig.push(' ');
                i += 1;
            }
            sig += lines[i].trim().trim_end_matches('{');
            let sig = sig.split_once("fn ").expect("fn").1;
            let (name, rest) = sig.split_once('(').expect("(");
            let (args, ret) = rest.rsplit_once(')').expect(")");
            let ret = ret.trim().strip_prefix("->").map_or("void".into(), c_type);
            let args: Vec<String> = args
                .split(',')
                .map(str::trim)
                .filter(|a| !a.is_empty())
                .map(|a| {
                    let (n, t) = a.split_once(':').expect("arg");
                    decl(&c_type(t), n.trim())
                })
                .collect();
            out += &comment(&doc, "");
            let head = decl(&ret, name.trim());
            if args.is_empty() {
                out += &format!("{head}(void);\n");
            } else {
                out += &format!("{head}(\n    {});\n", args.join(",\n    "));
            }
        } else {
            doc.clear();
            i += 1;
            continue;
        }
        out.push('\n');
        doc.clear();
        i += 1;
    }
    out += "#ifdef __cplusplus\n}\n#endif\n\n#endif /* UNIPOSE9D_H */\n";
    out
}

#[test]
fn header_matches_the_abi() {
    let src = std::fs::read_to_string(root().join("capi/src/lib.rs")).unwrap();
    let want = generate(&src);
    let path = root().join("include/unipose9d.h");
    if std::env::var_os("UNIPOSE9D_BLESS").is_some() {
        std::fs::write(&path, &want).unwrap();
    }
    let have = std::fs::read_to_string(&path).unwrap_or_default();
    if have != want {
        let line = have
            .lines()
            .zip(want.lines())
            .position(|(a, b)| a != b)
            .unwrap_or(have.lines().count().min(want.lines().count()));
        panic!(
            "include/unipose9d.h is out of date with capi/src/lib.rs (first difference at line {}):\n\
             have: {:?}\nwant: {:?}\nregenerate: UNIPOSE9D_BLESS=1 cargo test -p unipose9d-capi --test header",
            line + 1,
            have.lines().nth(line).unwrap_or(""),
            want.lines().nth(line).unwrap_or("")
        );
    }
}

#[test]
fn every_exported_function_is_declared() {
    let src = std::fs::read_to_string(root().join("capi/src/lib.rs")).unwrap();
    let header = generate(&src);
    let exported = src.matches("#[unsafe(no_mangle)]").count();
    let declared = header
        .lines()
        .filter(|l| l.contains(" unipose9d_") || l.contains("*unipose9d_"))
        .filter(|l| l.ends_with('(') || l.ends_with("(void);"))
        .count();
    assert_eq!(declared, exported, "{header}");
    assert!(exported >= 8);
}
