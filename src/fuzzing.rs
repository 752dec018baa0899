//! Entry points of the fuzz targets (`fuzz/`, `cargo +nightly fuzz run TARGET`), kept in the
//! library so `tests/fuzz_corpus.rs` replays the corpus and every crash found on stable Rust.
//! Each must return (an error is fine) for any input: a panic is a bug.
use std::path::Path;

/// Scene and manifest parsing and validation.
pub fn scene(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(cfg) = crate::scene::SceneConfig::parse("fuzz.toml", text) {
        let _ = cfg.validate();
    }
    let _ = crate::batch::Manifest::parse("fuzz.toml", text, Path::new("."));
}

/// OBJ loading; whatever loads must be a valid mesh.
pub fn obj(data: &[u8]) {
    if let Ok(m) = crate::geometry::mesh::parse_obj(Path::new("fuzz.obj"), data) {
        assert!(m.validate(Path::new("fuzz.obj")).is_ok());
        assert!(m.triangle_count() > 0);
    }
}

/// Height maps: text (both layouts, and auto) and PNG; whatever loads must be finite.
pub fn heightmap(data: &[u8]) {
    use crate::model::heightfield::{decode_png, parse_text, TextFormat};
    if let Ok(text) = std::str::from_utf8(data) {
        for f in [TextFormat::Auto, TextFormat::Matrix, TextFormat::Xyz] {
            if let Ok(hf) = parse_text("fuzz.txt", text, f, 0.01, 0.001, 0.001) {
                assert!(hf.validate("fuzz.txt").is_ok());
            }
        }
    }
    if let Ok(hf) = decode_png("fuzz.png", data, 0.01, 0.0001) {
        assert!(hf.validate("fuzz.png").is_ok());
    }
}
