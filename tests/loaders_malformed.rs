//! Every file of the malformed corpus (tests/data/malformed, written by its make_corpus.py)
//! must be refused with an error that names the file and says what is wrong.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use vkdvr::scene::loaders;
use vkdvr::Error;

fn corpus() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/malformed")
}

#[test]
fn every_malformed_file_gets_its_specific_error() {
    let dir = corpus();
    let manifest = std::fs::read_to_string(dir.join("cases.tsv")).expect("cases.tsv");
    let mut listed = BTreeSet::new();
    let mut checked = 0;
    let mut failures = Vec::new();
    for line in manifest.lines().filter(|l| !l.starts_with('#') && !l.trim().is_empty()) {
        let mut parts = line.split('\t');
        let name = parts.next().unwrap_or_default();
        let phrases: Vec<&str> = parts.collect();
        listed.insert(name.to_string());
        if phrases == ["(data)"] {
            continue;
        }
        let path = dir.join(name);
        assert!(path.exists(), "{name} is listed but missing: rerun make_corpus.py");
        checked += 1;
        match loaders::load(&path) {
            Ok(v) => failures.push(format!("{name}: loaded ({:?}) instead of failing", v.dims())),
            Err(Error::VolumeFile { path: p, problem }) => {
                if std::env::var_os("SHOW_ERRORS").is_some() {
                    eprintln!("{name}: {problem}");
                }
                if p != path {
                    failures.push(format!("{name}: the error names {} instead of the file", p.display()));
                }
                for phrase in &phrases {
                    if !problem.contains(phrase) {
                        failures.push(format!("{name}: `{problem}` does not mention `{phrase}`"));
                    }
                }
            }
            Err(other) => failures.push(format!("{name}: not a VolumeFile error: {other}")),
        }
    }
    assert!(checked >= 80, "only {checked} cases");
    // Every file in the folder is accounted for (no stale or unlisted cases).
    for entry in std::fs::read_dir(&dir).expect("corpus folder") {
        let name = entry.expect("entry").file_name().to_string_lossy().into_owned();
        if name != "cases.tsv" && name != "make_corpus.py" && !listed.contains(&name) {
            failures.push(format!("{name} is in the corpus folder but not in cases.tsv"));
        }
    }
    assert!(failures.is_empty(), "{} problem(s):\n{}", failures.len(), failures.join("\n"));
}

#[test]
fn describe_gives_the_same_errors() {
    let path = corpus().join("nrrd_truncated.nrrd");
    let e = loaders::describe(&path).unwrap_err().to_string();
    assert!(e.contains("nrrd_truncated.nrrd") && e.contains("truncated"), "{e}");
}
