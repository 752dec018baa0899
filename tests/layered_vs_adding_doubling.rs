//! The seven-layer forearm stack (basal band as its own layer), made laterally uniform, in
//! `derma slab`'s transport against adding–doubling for the layered case: iadpython 0.5.3 adds
//! each layer's reflection/transmission matrices (tests/fixtures/iad_layered_forearm.json, made
//! by tools/layered_ad.py; the command is in the fixture). Adding–doubling adds layers on one
//! angular quadrature, so the oracle gives every layer the same index (1.4) and the stack sits in
//! air on both sides; the layers keep their own μa, μs, g and thickness at each wavelength.
//! Tolerance: 4 standard errors + the oracle's |q16 − q24| + 5e-4, as for the single slab.
use derma::lab::slab::{self, SlabLayer, SlabSetup};
use derma::transport::GeometryMode;
use serde_json::Value;

fn check(mode: GeometryMode, bins: Option<&[u64]>, photons: u64) {
    let fx: Value =
        serde_json::from_str(include_str!("fixtures/iad_layered_forearm.json")).unwrap();
    let n = fx["n"].as_f64().unwrap();
    let cases = fx["cases"].as_array().unwrap();
    assert!(cases.len() >= 8);
    let mut worst: f64 = 0.0;
    for c in cases {
        let bin = c["bin"].as_u64().unwrap();
        if bins.is_some_and(|b| !b.contains(&bin)) {
            continue;
        }
        let layers: Vec<SlabLayer> = c["layers"]
            .as_array()
            .unwrap()
            .iter()
            .map(|l| SlabLayer {
                mua: l["mua"].as_f64().unwrap(),
                mus: l["mus"].as_f64().unwrap(),
                g: l["g"].as_f64().unwrap(),
                n,
                thickness: l["thickness_mm"].as_f64().unwrap(),
            })
            .collect();
        assert_eq!(layers.len(), 8, "seven layers and the basal band");
        let setup = SlabSetup {
            layers: SlabSetup::from_layers(&layers).unwrap(),
            n_above: 1.0,
            n_below: 1.0,
            geometry: mode,
            voxel_mm: 0.01,
            radial: (0, 0.0),
            angular: 0,
        };
        let (skin, notes) = setup.skin().unwrap();
        assert!(notes.is_empty(), "{notes:?}");
        let t = slab::run(&skin, &setup, photons, 500 + bin, 0);
        assert_eq!(t.capped + t.lost, 0);
        let absorbed: u64 = t.absorbed.iter().sum();
        assert_eq!(
            t.specular + t.diffuse_r + t.unscattered_t + t.diffuse_t + absorbed,
            t.photons
        );
        let f = |k: &str| c[k].as_f64().unwrap();
        let (ur1, ut1) = (
            0.5 * (f("ur1_q16") + f("ur1_q24")),
            0.5 * (f("ut1_q16") + f("ut1_q24")),
        );
        let spread = (f("ur1_q16") - f("ur1_q24"))
            .abs()
            .max((f("ut1_q16") - f("ut1_q24")).abs());
        let (r, sr) = t.fraction(t.specular + t.diffuse_r);
        let (tt, st) = t.fraction(t.unscattered_t + t.diffuse_t);
        let (tol_r, tol_t) = (4.0 * sr + spread + 5e-4, 4.0 * st + spread + 5e-4);
        worst = worst
            .max((r - ur1).abs() / tol_r)
            .max((tt - ut1).abs() / tol_t);
        assert!(
            (r - ur1).abs() <= tol_r && (tt - ut1).abs() <= tol_t,
            "{mode:?} {} nm: R {r:.5}±{sr:.5} vs {ur1:.5}, T {tt:.5}±{st:.5} vs {ut1:.5}",
            c["lambda_nm"]
        );
    }
    eprintln!("{mode:?}: worst deviation {worst:.2} of the tolerance");
}

#[test]
fn forearm_stack_mesh_mode_matches_layered_adding_doubling() {
    check(GeometryMode::Mesh, None, 100_000);
}

#[test]
fn forearm_stack_voxel_mode_matches_layered_adding_doubling() {
    check(GeometryMode::Voxel, Some(&[14, 54, 76]), 100_000);
}
