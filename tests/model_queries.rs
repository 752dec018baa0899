//! The model's geometric queries agree across representations: the layer from the meshes
//! (Embree, counting crossings of a vertical ray), from the voxel grid, and from the height
//! fields, at random points away from the interfaces; the meshes load into Embree in order.
use derma::geometry::layered::LayeredGeometry;
use derma::geometry::Device;
use derma::medium::SkinMedium;
use derma::model::{ModelConfig, Site, SkinModel};
use glam::{DVec3, Vec3};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use std::path::Path;

fn check(site: Site, size: f64, depth: f64, voxel: f64) {
    let cfg = ModelConfig {
        site,
        size_mm: size,
        depth_mm: depth,
        mesh_resolution_mm: 0.02,
        voxel_mm: voxel,
        ..Default::default()
    };
    let model = SkinModel::build(&cfg, Path::new(".")).unwrap();
    let medium = SkinMedium::build(&model, voxel, false);
    let table = derma::medium::MediaTable::from_model(&model);
    let meshes: Vec<_> = model.interfaces.iter().map(|i| &i.mesh).collect();
    let geo = LayeredGeometry::new(&Device::new().unwrap(), &meshes, &model.bottom_mesh()).unwrap();
    let mut rng = Pcg64Mcg::seed_from_u64(3);
    let mut per_layer = vec![0; model.modelled_layers() + 1];
    // Half a voxel diagonal (the farthest a point lies from its voxel's centre), with room for
    // sloped interfaces.
    let margin = 1.5 * 0.5 * voxel * 3f64.sqrt();
    let h = 0.45 * size;
    let mut checked = 0;
    while checked < 3000 {
        let (x, y) = (rng.random_range(-h..h), rng.random_range(-h..h));
        let z = if rng.random_bool(0.5) {
            rng.random_range(-0.2..0.05)
        } else {
            rng.random_range(model.bottom_z..0.05)
        };
        let near = model
            .interfaces
            .iter()
            .any(|i| (i.field.height(x, y) as f64 - z).abs() < margin)
            || z < model.bottom_z + margin;
        if near {
            continue;
        }
        let hf = model.layer_at(x, y, z);
        let mesh = geo.layer_at(Vec3::new(x as f32, y as f32, z as f32));
        let vox = medium.layer_at(&table, DVec3::new(x, y, z));
        assert_eq!(
            hf, mesh,
            "{site:?} at ({x}, {y}, {z}): height field vs mesh"
        );
        assert_eq!(
            hf, vox,
            "{site:?} at ({x}, {y}, {z}): height field vs voxels"
        );
        per_layer[hf.map_or(model.modelled_layers(), |l| l)] += 1;
        checked += 1;
    }
    // Air and every modelled layer thick enough to hold points away from its interfaces.
    for (l, &c) in per_layer.iter().enumerate() {
        let thick = model.layers.get(l).map_or(1.0, |s| s.thickness_mm);
        if thick > 4.0 * margin + 2.0 * model.junction.amplitude_mm * (l == 1) as u8 as f64 {
            assert!(c > 0, "{site:?}: layer {l} never sampled: {per_layer:?}");
        }
    }
}

#[test]
fn layers_agree_near_the_surface() {
    check(Site::Forearm, 0.6, 0.5, 0.0025);
    check(Site::Cheek, 0.6, 0.5, 0.0025);
}

#[test]
fn layers_agree_through_the_depth() {
    check(Site::Forearm, 1.0, 2.4, 0.01);
    check(Site::Cheek, 1.0, 2.4, 0.01);
}

#[test]
fn measured_and_obj_surfaces_build_models() {
    use derma::model::heightfield::{save_png, HeightField};
    use derma::model::SurfaceSource;
    let dir = tempfile::tempdir().unwrap();
    // A measured-looking map: 1.2 mm at 10 µm pitch, furrows 30 µm deep, 0.1 µm per grey level.
    let hf = HeightField::centred(121, 1.2, |x, y| {
        -0.03 * (-(((x * 7.0).sin() * (y * 5.0).cos()) * 3.0).powi(2)).exp()
    });
    save_png(&dir.path().join("h.png"), &hf, 1e-4).unwrap();
    derma::geometry::mesh::write_obj(&dir.path().join("s.obj"), &hf.to_mesh(), &[]).unwrap();
    for surface in [
        SurfaceSource::Heightmap {
            path: "h.png".into(),
            pixel_pitch_mm: 0.01,
            height_scale_mm: 1e-4,
        },
        SurfaceSource::Obj {
            path: "s.obj".into(),
        },
    ] {
        let cfg = ModelConfig {
            site: Site::Forearm,
            depth_mm: 0.5,
            mesh_resolution_mm: 0.01,
            voxel_mm: 0.01,
            surface: surface.clone(),
            ..Default::default()
        };
        let m = SkinModel::build(&cfg, dir.path()).unwrap();
        let f = &m.interfaces[0].field;
        assert!(
            (f.width() - 1.2).abs() < 1e-6,
            "{surface:?}: width {}",
            f.width()
        );
        let (lo, hi) = f.range();
        assert!(
            ((hi - lo) as f64 - 0.03).abs() < 0.002,
            "{surface:?}: relief {}",
            hi - lo
        );
        // 0.5 mm below the deepest furrow reaches into the reticular dermis.
        assert_eq!(m.modelled_layers(), 5);
    }
    // Missing and broken inputs are clear errors naming the file.
    let mut cfg = ModelConfig {
        surface: SurfaceSource::Obj {
            path: "missing.obj".into(),
        },
        ..Default::default()
    };
    let e = SkinModel::build(&cfg, dir.path()).unwrap_err().to_string();
    assert!(e.contains("missing.obj") && e.contains("not found"), "{e}");
    std::fs::write(dir.path().join("bad.png"), b"not a png").unwrap();
    cfg.surface = SurfaceSource::Heightmap {
        path: "bad.png".into(),
        pixel_pitch_mm: 0.01,
        height_scale_mm: 1e-4,
    };
    let e = SkinModel::build(&cfg, dir.path()).unwrap_err().to_string();
    assert!(e.contains("bad.png"), "{e}");
}
