//! Replays the fuzz corpora (`fuzz/corpus/TARGET/`) and every input a fuzzer once crashed on
//! (`fuzz/regressions/TARGET/`) through the fuzz targets' entry points, on stable Rust: none may
//! panic. The fuzzers themselves run with `cargo +nightly fuzz run TARGET` (see fuzz/README.md).
use std::path::Path;

fn replay(target: &str, f: fn(&[u8])) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz");
    let mut n = 0;
    for dir in ["corpus", "regressions"] {
        let d = root.join(dir).join(target);
        let Ok(entries) = std::fs::read_dir(&d) else {
            continue;
        };
        let mut files: Vec<_> = entries.flatten().map(|e| e.path()).collect();
        files.sort();
        for p in files {
            let data = std::fs::read(&p).unwrap();
            if std::panic::catch_unwind(|| f(&data)).is_err() {
                panic!("{target}: {} makes the target panic", p.display());
            }
            n += 1;
        }
    }
    assert!(n >= 3, "{target}: only {n} corpus inputs found");
}

#[test]
fn scene_corpus() {
    replay("scene", derma::fuzzing::scene);
}

#[test]
fn obj_corpus() {
    replay("obj", derma::fuzzing::obj);
}

#[test]
fn heightmap_corpus() {
    replay("heightmap", derma::fuzzing::heightmap);
}
