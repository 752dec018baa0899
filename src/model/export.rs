//! A site's skin model on disk: its interface meshes (OBJ, checked by reading them back into one
//! Embree scene) and a summary (layer table, mesh sizes, voxel grid, memory), as `derma model`
//! writes them.
use super::{ModelConfig, Site, SkinModel};
use crate::error::{Error, Result};
use crate::geometry::{mesh, Device, SceneBuilder};
use crate::medium::SkinMedium;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// What to build and where to write it.
#[derive(Clone, Debug)]
pub struct ExportOptions {
    /// Body-site preset.
    pub site: Site,
    /// Output directory.
    pub out: PathBuf,
    /// Seed of the synthetic relief and junction.
    pub seed: u64,
    /// Side of the patch [mm].
    pub size_mm: f64,
    /// Mesh grid spacing [mm].
    pub resolution_mm: f64,
    /// Voxel edge [mm].
    pub voxel_mm: f64,
    /// Modelled depth [mm].
    pub depth_mm: f64,
}

/// File name of interface `k` of a site.
pub fn interface_file(site: &str, k: usize, model: &SkinModel) -> String {
    match k {
        0 => format!("{site}_surface.obj"),
        2 => format!("{site}_junction.obj"),
        _ => format!("{site}_{}_top.obj", model.layers[k].name),
    }
}

/// Builds the model, writes its meshes and `SITE_summary.md` into `a.out`; returns the summary.
pub fn export(a: &ExportOptions) -> Result<String> {
    let cfg = ModelConfig {
        site: a.site,
        seed: a.seed,
        size_mm: a.size_mm,
        mesh_resolution_mm: a.resolution_mm,
        voxel_mm: a.voxel_mm,
        depth_mm: a.depth_mm,
        ..Default::default()
    };
    let t = std::time::Instant::now();
    let model = SkinModel::build(&cfg, Path::new("."))?;
    let build_s = t.elapsed().as_secs_f64();
    let t = std::time::Instant::now();
    let medium = SkinMedium::build(&model, cfg.voxel_mm, false);
    let table = crate::medium::MediaTable::from_model(&model);
    let vox_s = t.elapsed().as_secs_f64();
    std::fs::create_dir_all(&a.out).map_err(|e| Error::io(&a.out, e))?;

    // Load every interface into one Embree scene: they must be valid and build.
    let device = Device::new()?;
    let mut sb = SceneBuilder::new(&device)?;
    let site = a.site.name();
    let mut s = String::new();
    let _ = writeln!(s, "# derma model: {site}\n");
    let _ = writeln!(
        s,
        "seed {}, patch {} mm, mesh spacing {} mm, depth {} mm (bottom at z = {:.4} mm)\n",
        a.seed, a.size_mm, a.resolution_mm, a.depth_mm, model.bottom_z
    );
    let _ = writeln!(s, "## Layers\n");
    let _ = writeln!(
        s,
        "| # | layer | thickness mm | melanin | blood | S | water | fat | n | modelled |\n|---|---|---|---|---|---|---|---|---|---|"
    );
    for (i, l) in model.layers.iter().enumerate() {
        let _ = writeln!(
            s,
            "| {i} | {} | {} | {} | {:.4} | {} | {} | {} | {} | {} |",
            l.name,
            l.thickness_mm,
            l.melanin,
            l.blood,
            l.saturation,
            l.water,
            l.fat,
            l.n,
            if i < model.modelled_layers() {
                "yes"
            } else {
                "below bottom"
            }
        );
    }
    let _ = writeln!(s, "\n## Interfaces\n\n| # | interface | file | vertices | triangles | z range mm |\n|---|---|---|---|---|---|");
    let mut mesh_bytes = 0usize;
    for (k, itf) in model.interfaces.iter().enumerate() {
        let name = interface_file(site, k, &model);
        let path = a.out.join(&name);
        let mut m = itf.mesh.clone();
        m.normals = None;
        mesh::write_obj(
            &path,
            &m,
            &[
                &format!("derma model --site {site} --seed {} --size-mm {} --resolution-mm {} --depth-mm {}", a.seed, a.size_mm, a.resolution_mm, a.depth_mm),
                &format!("interface {k}: {} (units mm, +z out of the skin, normals from faces)", itf.name),
            ],
        )?;
        let back = mesh::load_obj(&path)?;
        sb.add_mesh(&back)?;
        mesh_bytes += std::fs::metadata(&path)
            .map_err(|e| Error::io(&path, e))?
            .len() as usize;
        let (lo, hi) = itf.field.range();
        let _ = writeln!(
            s,
            "| {k} | {} | {name} | {} | {} | {lo:.4} .. {hi:.4} |",
            itf.name,
            back.positions.len(),
            back.triangle_count()
        );
    }
    let accel = sb.commit()?;
    drop(accel);
    let g = &medium.grid;
    let _ = writeln!(s, "\n## Voxel media\n");
    let _ = writeln!(
        s,
        "grid {} × {} × {} voxels of {} mm ({:.3e} voxels), {} media\n",
        g.n[0],
        g.n[1],
        g.n[2],
        g.size.x,
        g.data.len() as f64,
        table.len()
    );
    let _ = writeln!(
        s,
        "memory: voxel ids {:.1} MB (1 byte per voxel) + surface normals {:.1} MB + spectral tables {:.1} kB",
        g.bytes() as f64 / 1e6,
        (medium.bytes() - g.bytes()) as f64 / 1e6,
        table.bytes() as f64 / 1e3
    );
    let _ = writeln!(
        s,
        "\nmeshes on disk: {:.2} MB; model build {:.2} s, voxelisation {:.2} s",
        mesh_bytes as f64 / 1e6,
        build_s,
        vox_s
    );
    crate::output::write_atomic(&a.out.join(format!("{site}_summary.md")), s.as_bytes())?;
    Ok(s)
}
