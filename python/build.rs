//! Gives the extension module an rpath to the Embree 4 that derma links (found as derma's own
//! build script finds it: `EMBREE_DIR`, `pkg-config embree4`, the repository's `.embree/`), so a
//! plain `maturin build` can locate the library and copy it into the wheel; maturin then
//! adds `$ORIGIN/../derma.libs` after it (the build path left in front is inert elsewhere).
//! `scripts/build-wheel` sets `DERMA_NO_BUILD_RPATH=1` and puts the directory on
//! `LD_LIBRARY_PATH` instead, so its wheels carry only `$ORIGIN/../derma.libs`.
use std::path::{Path, PathBuf};
use std::process::Command;

fn has_embree(dir: &Path) -> bool {
    dir.join("libembree4.so").exists()
}

fn embree_dir() -> Option<PathBuf> {
    if let Some(prefix) = std::env::var_os("EMBREE_DIR") {
        let d = PathBuf::from(prefix).join("lib");
        if has_embree(&d) {
            return Some(d);
        }
    }
    if let Ok(out) = Command::new("pkg-config")
        .args(["--variable=libdir", "embree4"])
        .output()
    {
        let d = PathBuf::from(String::from_utf8_lossy(&out.stdout).trim());
        if out.status.success() && has_embree(&d) {
            return Some(d);
        }
    }
    let root = PathBuf::from(std::env::var_os("CARGO_MANIFEST_DIR")?);
    let d = root.join("..").join(".embree").join("lib");
    has_embree(&d).then_some(d)
}

fn main() {
    println!("cargo:rerun-if-env-changed=EMBREE_DIR");
    println!("cargo:rerun-if-env-changed=DERMA_NO_BUILD_RPATH");
    if std::env::var_os("DERMA_NO_BUILD_RPATH").is_some() {
        return;
    }
    println!("cargo:rerun-if-changed=build.rs");
    if let Some(d) = embree_dir() {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{}", d.display());
    }
}
