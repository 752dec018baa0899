//! Finds the Embree 4 shared library and tells the linker where it is.
//!
//! `embree4-sys` emits `-l embree4` but no search path. We look, in order, at
//! `EMBREE_DIR` (a prefix containing `lib/`), `pkg-config embree4`, and the
//! project-local `.embree/` prefix made by `scripts/setup-embree`. The directory
//! found is added as a link search path and as an rpath, so `cargo run`,
//! `cargo test` and the installed binary find `libembree4` without
//! `LD_LIBRARY_PATH`.
use std::path::{Path, PathBuf};
use std::process::Command;

fn has_embree(dir: &Path) -> bool {
    dir.join("libembree4.so").exists()
}

fn from_env() -> Option<PathBuf> {
    let prefix = std::env::var_os("EMBREE_DIR")?;
    let prefix = PathBuf::from(prefix);
    for sub in ["lib", "lib64", "lib/x86_64-linux-gnu"] {
        let d = prefix.join(sub);
        if has_embree(&d) {
            return Some(d);
        }
    }
    println!(
        "cargo:warning=EMBREE_DIR={} has no lib/libembree4.so; trying pkg-config and .embree/",
        prefix.display()
    );
    None
}

fn from_pkg_config() -> Option<PathBuf> {
    let out = Command::new("pkg-config")
        .args(["--variable=libdir", "embree4"])
        .output()
        .ok()?;
    if !out.status.success() {
        return None;
    }
    let dir = PathBuf::from(String::from_utf8_lossy(&out.stdout).trim());
    has_embree(&dir).then_some(dir)
}

fn from_local() -> Option<PathBuf> {
    let root = PathBuf::from(std::env::var_os("CARGO_MANIFEST_DIR")?);
    let dir = root.join(".embree").join("lib");
    has_embree(&dir).then_some(dir)
}

fn main() {
    println!("cargo:rerun-if-env-changed=EMBREE_DIR");
    println!("cargo:rerun-if-changed=.embree/lib/libembree4.so");
    println!("cargo:rerun-if-changed=build.rs");
    let Some(dir) = from_env().or_else(from_pkg_config).or_else(from_local) else {
        eprintln!(
            "error: Embree 4 not found (looked at $EMBREE_DIR/lib, `pkg-config embree4`, .embree/lib).\n\
             Run `scripts/setup-embree` once, then build again."
        );
        std::process::exit(1);
    };
    println!("cargo:rustc-link-search=native={}", dir.display());
    println!("cargo:rustc-link-arg=-Wl,-rpath,{}", dir.display());
    println!("cargo:rustc-env=DERMA_EMBREE_LIBDIR={}", dir.display());
}
