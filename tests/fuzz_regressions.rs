//! The fuzz corpus and every reproducer the fuzzers found, replayed through the same harnesses
//! as `cargo fuzz` runs them (fuzz/harness/), in the normal test command:
//! fuzz/corpus/<target>/ (a small minimised corpus) and fuzz/regressions/<target>/ (inputs that
//! crashed, hung or aborted before their fix).

#[allow(dead_code)]
#[path = "../fuzz/harness/input.rs"]
mod input;

#[allow(dead_code)]
#[path = "../fuzz/harness/fmi_api.rs"]
mod fmi_api;

#[allow(dead_code)]
#[path = "../fuzz/harness/design_params.rs"]
mod design_params;

use std::path::PathBuf;

fn inputs(target: &str) -> Vec<(PathBuf, Vec<u8>)> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fuzz");
    let mut out = vec![];
    for dir in ["corpus", "regressions"] {
        let Ok(rd) = std::fs::read_dir(root.join(dir).join(target)) else { continue };
        for e in rd.flatten() {
            let p = e.path();
            if p.is_file() && !p.file_name().unwrap().to_string_lossy().starts_with('.') {
                out.push((p.clone(), std::fs::read(&p).unwrap()));
            }
        }
    }
    out.sort();
    out
}

fn replay(target: &str, run: impl Fn(&[u8])) {
    let all = inputs(target);
    assert!(!all.is_empty(), "no inputs for {target}");
    for (path, data) in &all {
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run(data)));
        assert!(r.is_ok(), "{target}: {} fails", path.display());
    }
    eprintln!("{target}: {} inputs replayed", all.len());
}

#[test]
fn fmi_api_corpus_and_reproducers() {
    replay("fmi_api", fmi_api::run);
}

#[test]
fn design_params_corpus_and_reproducers() {
    replay("design_params", |d| {
        let _ = design_params::run(d);
    });
}
