use super::*;

fn small(site: Site) -> ModelConfig {
    ModelConfig {
        site,
        size_mm: 1.0,
        depth_mm: 1.0,
        mesh_resolution_mm: 0.02,
        voxel_mm: 0.02,
        ..Default::default()
    }
}

#[test]
fn interfaces_stay_in_order_and_layers_classify() {
    for site in [Site::Forearm, Site::Cheek] {
        let m = SkinModel::build(&small(site), Path::new(".")).unwrap();
        // 1 mm of depth reaches into the reticular dermis: 5 interfaces above the bottom.
        assert_eq!(m.modelled_layers(), 5);
        for k in 1..m.interfaces.len() {
            let (a, b) = (&m.interfaces[k - 1].field, &m.interfaces[k].field);
            assert!(a.z.iter().zip(&b.z).all(|(p, q)| p > q));
        }
        let s = m.interfaces[0].field.height(0.1, 0.2) as f64;
        assert_eq!(m.layer_at(0.1, 0.2, s + 0.01), None);
        assert_eq!(m.layer_at(0.1, 0.2, s - 0.005), Some(0));
        assert_eq!(m.layer_at(0.1, 0.2, m.bottom_z + 0.01), Some(4));
        assert_eq!(m.layer_at(0.1, 0.2, m.bottom_z - 0.01), None);
        assert_eq!(m.layer_at(5.0, 0.2, s - 0.005), None);
        // The junction is wavy: the epidermis's thickness varies by about twice the amplitude.
        let (s1, dej) = (&m.interfaces[1].field, &m.interfaces[2].field);
        let t: Vec<f32> = s1.z.iter().zip(&dej.z).map(|(a, b)| a - b).collect();
        let spread =
            t.iter().cloned().fold(f32::MIN, f32::max) - t.iter().cloned().fold(f32::MAX, f32::min);
        assert!(spread as f64 > m.junction.amplitude_mm, "{spread}");
    }
}

#[test]
fn crossing_interfaces_are_reported() {
    let mut c = small(Site::Forearm);
    c.junction = Some(JunctionSpec {
        amplitude_mm: 0.2,
        period_mm: 0.1,
        jitter: 0.2,
    });
    let e = SkinModel::build(&c, Path::new("."))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("living_epidermis vanishes") && e.contains("x ="),
        "{e}"
    );
}

#[test]
fn overrides_apply_and_unknown_layers_fail() {
    let mut c = small(Site::Forearm);
    c.layer.insert(
        "living_epidermis".into(),
        config::LayerOverride {
            melanin: Some(0.2),
            melanin_basal_share: Some(0.0),
            ..Default::default()
        },
    );
    let m = SkinModel::build(&c, Path::new(".")).unwrap();
    assert_eq!(m.layers[1].melanin, 0.2);
    // A share of 0 is a band without melanin, the rest of the layer holding it all.
    let band = m.basal_medium[1].expect("the band is kept at share 0");
    let (bulk, band) = (&m.media[2], &m.media[band as usize]);
    assert_eq!(bulk.name, "living_epidermis");
    assert!(band.optics.mu_a[0] < bulk.optics.mu_a[0]);
    c.layer.insert("epidermis".into(), Default::default());
    assert!(SkinModel::build(&c, Path::new("."))
        .unwrap_err()
        .to_string()
        .contains("unknown layer"));
}
