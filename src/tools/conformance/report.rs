//! Reports of a golden run: JSON (`unipose9d golden --json`) and JUnit XML (`--junit`, one
//! testcase per case × stage, in the Ant/Jenkins `junit.xsd` layout that GitHub, GitLab and
//! Jenkins read: `testsuites/testsuite/testcase/failure`). Layouts in `conformance/README.md`.

use std::fmt::Write as _;

use serde_json::{Value, json};

use super::{CaseReport, StageReport};

/// Version of the JSON report layout.
pub const JSON_SCHEMA_VERSION: u32 = 1;

/// Case and stage counts of a run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Summary {
    pub cases: usize,
    pub cases_passed: usize,
    /// Cases not run (refused weights, changed frame, load or engine error).
    pub cases_skipped: usize,
    pub stages: usize,
    pub stages_failed: usize,
}

impl Summary {
    pub fn of(reports: &[CaseReport]) -> Summary {
        let mut s = Summary {
            cases: reports.len(),
            ..Summary::default()
        };
        for r in reports {
            s.cases_passed += usize::from(r.passed());
            s.cases_skipped += usize::from(r.skipped.is_some());
            s.stages += r.stages.len();
            s.stages_failed += r.stages.iter().filter(|st| !st.passed()).count();
        }
        s
    }
    /// Every case ran and every selected stage passed.
    pub fn passed(&self) -> bool {
        self.cases_passed == self.cases
    }
}

fn finite(x: f64) -> Value {
    if x.is_finite() { json!(x) } else { Value::Null }
}

fn stage_json(s: &StageReport) -> Value {
    json!({
        "stage": s.stage,
        "passed": s.passed(),
        "max_abs": finite(s.max_abs),
        "max_ref": finite(s.max_ref),
        "max_rel": finite(s.max_rel),
        "limit": finite(s.limit),
        "margin": finite(s.margin()),
        "failures": s.failures,
        "tolerance": s.tolerance,
        "first_bad": s.first_bad,
        "error": s.error,
    })
}

/// The JSON report (`margin` is `null` when the error is 0; non-finite errors are `null`).
pub fn to_json(reports: &[CaseReport]) -> Value {
    let sum = Summary::of(reports);
    let cases: Vec<Value> = reports
        .iter()
        .map(|r| {
            json!({
                "name": r.name,
                "dir": r.dir.display().to_string(),
                "kind": r.kind,
                "precision": r.precision,
                "matmul": r.path.name(),
                "passed": r.passed(),
                "skipped": r.skipped,
                "first_bad_stage": r.first_bad_stage().map(|s| s.stage.clone()),
                "time_s": r.time_s,
                "stages": r.stages.iter().map(stage_json).collect::<Vec<_>>(),
            })
        })
        .collect();
    json!({
        "schema": "unipose9d.golden",
        "schema_version": JSON_SCHEMA_VERSION,
        "unipose9d_version": env!("CARGO_PKG_VERSION"),
        "passed": sum.passed(),
        "summary": {
            "cases": sum.cases,
            "cases_passed": sum.cases_passed,
            "cases_skipped": sum.cases_skipped,
            "stages": sum.stages,
            "stages_failed": sum.stages_failed,
        },
        "cases": cases,
    })
}

/// XML-escapes text for an attribute or element body; characters XML 1.0 cannot hold become
/// `?`.
pub fn xml_escape(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&apos;"),
            '\t' | '\n' | '\r' => o.push(c),
            c if (c as u32) < 0x20 || c == '\u{fffe}' || c == '\u{ffff}' => o.push('?'),
            c => o.push(c),
        }
    }
    o
}

/// `YYYY-MM-DDTHH:MM:SS` (UTC) of a Unix time, the form `junit.xsd` asks for.
pub fn iso8601_utc(unix_s: u64) -> String {
    let days = (unix_s / 86_400) as i64;
    let rem = unix_s % 86_400;
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// The JUnit XML report: one `<testsuite>` per case (named after it), one `<testcase>` per
/// selected stage (`classname` `golden.<case>`), a `<failure>` for a stage out of tolerance
/// (its message names the first bad element and the margin), and for a case that did not run a
/// single testcase `(case)` with an `<error>` saying why.
pub fn to_junit(reports: &[CaseReport], timestamp_unix_s: u64, hostname: &str) -> String {
    let sum = Summary::of(reports);
    let total_time: f64 = reports.iter().map(|r| r.time_s).sum();
    let suite_tests = |r: &CaseReport| r.stages.len() + usize::from(r.skipped.is_some());
    let tests: usize = reports.iter().map(suite_tests).sum();
    let mut x = String::new();
    x.push_str("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    let _ = writeln!(
        x,
        "<testsuites name=\"unipose9d golden\" tests=\"{tests}\" failures=\"{}\" errors=\"{}\" time=\"{total_time:.3}\">",
        sum.stages_failed, sum.cases_skipped
    );
    let ts = iso8601_utc(timestamp_unix_s);
    let host = xml_escape(hostname);
    for (id, r) in reports.iter().enumerate() {
        let failures = r.stages.iter().filter(|s| !s.passed()).count();
        let errors = usize::from(r.skipped.is_some());
        let name = xml_escape(&r.name);
        let _ = writeln!(
            x,
            "  <testsuite name=\"{name}\" package=\"golden\" id=\"{id}\" tests=\"{}\" failures=\"{failures}\" errors=\"{errors}\" skipped=\"0\" time=\"{:.3}\" timestamp=\"{ts}\" hostname=\"{host}\">",
            suite_tests(r),
            r.time_s
        );
        let _ = writeln!(
            x,
            "    <properties>\n      <property name=\"kind\" value=\"{}\"/>\n      <property name=\"dir\" value=\"{}\"/>\n    </properties>",
            xml_escape(&r.kind),
            xml_escape(&r.dir.display().to_string())
        );
        let class = format!("golden.{name}");
        if let Some(why) = &r.skipped {
            let _ = writeln!(
                x,
                "    <testcase name=\"(case)\" classname=\"{class}\" time=\"{:.3}\">\n      <error message=\"{}\" type=\"not run\">{}</error>\n    </testcase>",
                r.time_s,
                xml_escape(why),
                xml_escape(why)
            );
        }
        for s in &r.stages {
            let _ = write!(
                x,
                "    <testcase name=\"{}\" classname=\"{class}\" time=\"0\"",
                xml_escape(&s.stage)
            );
            if s.passed() {
                x.push_str("/>\n");
                continue;
            }
            let first = s.to_string();
            let message = first.lines().next().unwrap_or_default();
            let kind = if s.error.is_some() {
                "structure"
            } else {
                "tolerance"
            };
            let _ = writeln!(
                x,
                ">\n      <failure message=\"{}\" type=\"{kind}\">{}</failure>\n    </testcase>",
                xml_escape(message),
                xml_escape(&first)
            );
        }
        let passed = r.stages.iter().filter(|s| s.passed()).count();
        let _ = writeln!(
            x,
            "    <system-out>{}</system-out>\n    <system-err></system-err>\n  </testsuite>",
            xml_escape(&format!(
                "{passed} of {} stages within tolerance",
                r.stages.len()
            ))
        );
    }
    x.push_str("</testsuites>\n");
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timestamps() {
        assert_eq!(iso8601_utc(0), "1970-01-01T00:00:00");
        assert_eq!(iso8601_utc(951_782_400), "2000-02-29T00:00:00");
        assert_eq!(iso8601_utc(1_798_761_599), "2026-12-31T23:59:59");
    }

    #[test]
    fn escaping() {
        assert_eq!(
            xml_escape("a<b & \"c\" 'd'>\u{1}"),
            "a&lt;b &amp; &quot;c&quot; &apos;d&apos;&gt;?"
        );
    }
}
