//! The committed default meshes are exactly what `derma model` makes with the default seed.
use std::process::Command;

#[test]
fn committed_meshes_are_reproducible() {
    let dir = tempfile::tempdir().unwrap();
    let root = env!("CARGO_MANIFEST_DIR");
    for site in ["forearm", "cheek"] {
        let st = Command::new(env!("CARGO_BIN_EXE_derma"))
            .args(["model", "--site", site, "--out"])
            .arg(dir.path())
            .output()
            .unwrap();
        assert!(
            st.status.success(),
            "{}",
            String::from_utf8_lossy(&st.stderr)
        );
        for f in ["surface", "junction"] {
            let name = format!("{site}_{f}.obj");
            let made = std::fs::read(dir.path().join(&name)).unwrap();
            let committed = std::fs::read(format!("{root}/meshes/{name}")).unwrap();
            assert!(
                made == committed,
                "meshes/{name} differs from `derma model` output"
            );
            assert!(committed.len() <= 2 << 20, "meshes/{name} is over 2 MB");
        }
    }
}
