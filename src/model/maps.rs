//! Laterally varying chromophores: `[model.maps]` scales the melanin (of every layer that has
//! some, the basal band included) and the blood (of every layer that has some) column by column,
//! from a grey PNG or a text matrix stretched over the patch. Both geometry modes read the same
//! map: voxels take the medium of their column's cell, mesh mode walks the cells' edges exactly
//! (`transport::pieces`).
//!
//! Media are a byte per voxel, so a map's scales are put on at most [`MAX_LEVELS`] levels (fewer
//! when the affected media would not fit in 255 ids): a map with that many distinct values or
//! fewer (a text matrix of a few values, a two-tone PNG) is used exactly, a smooth one is rounded
//! to the nearest of levels spaced evenly between its minimum and maximum, and the largest
//! rounding is reported ([`LateralMap::rounding`]).
use super::Medium;
use crate::error::{Error, Result};
use crate::optics::LayerSpec;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// At most this many levels per map.
pub const MAX_LEVELS: usize = 64;
/// Largest scale a map may give.
pub const MAX_SCALE: f64 = 100.0;
/// Largest side of a map [pixels].
pub const MAX_SIDE: usize = 4096;

/// One map's file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MapSource {
    /// A grey PNG (8- or 16-bit) or a text matrix (whitespace- or comma-separated, `#`
    /// comments), relative to the scene file. The image's top row is the patch's +y edge, its
    /// left column the −x edge; pixels are stretched over the whole patch.
    pub path: PathBuf,
    /// The scale a PNG's white stands for (grey levels scale linearly from 0); a text matrix
    /// holds the scales themselves and takes no `white`.
    #[serde(default)]
    pub white: Option<f64>,
}

/// The `[model.maps]` table: which chromophores vary laterally.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MapsConfig {
    /// Scales every layer's melanin volume fraction (and so its basal band's).
    pub melanin: Option<MapSource>,
    /// Scales every layer's blood volume fraction.
    pub blood: Option<MapSource>,
}

impl MapsConfig {
    /// Whether any map is given.
    pub fn any(&self) -> bool {
        self.melanin.is_some() || self.blood.is_some()
    }
}

/// A map's scales on its pixel grid: `w × h`, row 0 at −y.
#[derive(Clone, Debug, PartialEq)]
pub struct ScaleGrid {
    /// Columns (along x).
    pub w: usize,
    /// Rows (along y).
    pub h: usize,
    /// Scales, row-major from −y.
    pub v: Vec<f64>,
}

impl ScaleGrid {
    /// The grid on `w × h` cells over the same area, each cell taking the value at its centre.
    fn resampled(self, w: usize, h: usize) -> ScaleGrid {
        if (w, h) == (self.w, self.h) {
            return self;
        }
        let at = |k: usize, n: usize, m: usize| ((k as f64 + 0.5) * m as f64 / n as f64) as usize;
        let mut v = Vec::with_capacity(w * h);
        for j in 0..h {
            for i in 0..w {
                v.push(self.v[at(j, h, self.h) * self.w + at(i, w, self.w)]);
            }
        }
        ScaleGrid { w, h, v }
    }
}

/// Reads one map (`what` names it in errors: `model.maps.melanin`).
pub fn load(what: &str, src: &MapSource, base: &Path) -> Result<ScaleGrid> {
    let path = base.join(&src.path);
    let name = format!("{what} ({})", path.display());
    let is_png = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("png"));
    if !path.exists() {
        return Err(Error::data(&name, "file not found"));
    }
    let grid = if is_png {
        let white = src.white.ok_or_else(|| {
            Error::data(
                &name,
                "a PNG map needs `white`, the scale its white pixels stand for",
            )
        })?;
        if !(white.is_finite() && white > 0.0 && white <= MAX_SCALE) {
            return Err(Error::data(
                &name,
                format!("white = {white} must be > 0 and ≤ {MAX_SCALE}"),
            ));
        }
        let bytes = crate::output::read_input(&path, crate::output::MAX_GEOMETRY_INPUT, "map")?;
        decode_png(&name, &bytes, white)?
    } else {
        if src.white.is_some() {
            return Err(Error::data(
                &name,
                "`white` applies to PNG maps only; a text matrix holds the scales",
            ));
        }
        let text = crate::output::read_input_text(&path, crate::output::MAX_GEOMETRY_INPUT, "map")?;
        parse_text(&name, &text)?
    };
    check(&name, &grid)?;
    Ok(grid)
}

fn decode_png(name: &str, bytes: &[u8], white: f64) -> Result<ScaleGrid> {
    let (w, h, counts, full) = super::heightfield::decode_grey_png(name, bytes, "map")?;
    let v = counts.iter().map(|c| c / full * white).collect();
    Ok(ScaleGrid { w, h, v })
}

/// Parses a text matrix of scales (`name` for the errors).
pub fn parse_text(name: &str, text: &str) -> Result<ScaleGrid> {
    let mut rows: Vec<Vec<f64>> = Vec::new();
    for (ln, row) in super::heightfield::number_rows(name, text)? {
        if let Some(w) = rows.first().map(Vec::len) {
            if row.len() != w {
                return Err(Error::data(
                    name,
                    format!("line {ln}: {} values, the first row has {w}", row.len()),
                ));
            }
        }
        rows.push(row);
    }
    if rows.is_empty() {
        return Err(Error::data(name, "no data"));
    }
    let (w, h) = (rows[0].len(), rows.len());
    let mut v = vec![0.0; w * h];
    for (r, row) in rows.iter().enumerate() {
        v[(h - 1 - r) * w..(h - r) * w].copy_from_slice(row);
    }
    Ok(ScaleGrid { w, h, v })
}

fn check(name: &str, g: &ScaleGrid) -> Result<()> {
    if g.w == 0 || g.h == 0 || g.w > MAX_SIDE || g.h > MAX_SIDE {
        return Err(Error::data(
            name,
            format!(
                "{} × {} pixels: a map has 1 to {MAX_SIDE} pixels a side",
                g.w, g.h
            ),
        ));
    }
    if let Some(s) =
        g.v.iter()
            .find(|s| !(s.is_finite() && (0.0..=MAX_SCALE).contains(*s)))
    {
        return Err(Error::data(
            name,
            format!("scale {s} is outside [0, {MAX_SCALE}]"),
        ));
    }
    Ok(())
}

/// A map's values on `q` levels or fewer: the levels and each pixel's level.
fn levels(v: &[f64], q: usize) -> (Vec<f64>, Vec<u16>) {
    let mut distinct: Vec<f64> = v.to_vec();
    distinct.sort_by(f64::total_cmp);
    distinct.dedup();
    if distinct.len() <= q {
        let idx = v
            .iter()
            .map(|x| distinct.partition_point(|d| d < x) as u16)
            .collect();
        return (distinct, idx);
    }
    let (lo, hi) = (distinct[0], distinct[distinct.len() - 1]);
    let step = (hi - lo) / q as f64;
    let lv = (0..q).map(|k| lo + (k as f64 + 0.5) * step).collect();
    let idx = v
        .iter()
        .map(|x| (((x - lo) / step) as usize).min(q - 1) as u16)
        .collect();
    (lv, idx)
}

/// The built maps: a grid of cells over the patch, each cell's class (its melanin and blood
/// scales), and for every medium of the model the medium it becomes in each class.
#[derive(Clone, Debug)]
pub struct LateralMap {
    /// Cells along x and y.
    pub nx: usize,
    /// Cells along y.
    pub ny: usize,
    /// The patch's corner (x0, y0) [mm].
    pub origin: [f64; 2],
    /// Cell size along x and y [mm].
    pub cell_mm: [f64; 2],
    inv_cell: [f64; 2],
    class: Vec<u16>,
    /// Per class, its (melanin, blood) scales.
    pub classes: Vec<[f64; 2]>,
    remap: Vec<u8>,
    varies: Vec<bool>,
    /// The largest difference between a pixel's scale and its level's (melanin, blood).
    pub rounding: [f64; 2],
    /// The number of levels of each map (melanin, blood; 1 without that map).
    pub levels: [usize; 2],
}

impl LateralMap {
    /// Builds the maps of `cfg` over the patch `extent` ([x0, x1, y0, y1] mm) and appends the
    /// media they need to `media` (whose entries 1.. are the layers' bulks and bands; `basal`
    /// marks the band ids). `None` without maps.
    pub fn build(
        cfg: &MapsConfig,
        base: &Path,
        layers: &[LayerSpec],
        basal: &[Option<u8>],
        media: &mut Vec<Medium>,
        extent: [f64; 4],
    ) -> Result<Option<LateralMap>> {
        if !cfg.any() {
            return Ok(None);
        }
        let mel = cfg
            .melanin
            .as_ref()
            .map(|s| load("model.maps.melanin", s, base))
            .transpose()?;
        let blood = cfg
            .blood
            .as_ref()
            .map(|s| load("model.maps.blood", s, base))
            .transpose()?;
        // One grid for both: the larger width and height, each map sampled at its cells' centres.
        let (w, h) = [&mel, &blood]
            .into_iter()
            .flatten()
            .fold((0, 0), |(w, h), g| (w.max(g.w), h.max(g.h)));
        let (mel, blood) = (
            mel.map(|g| g.resampled(w, h)),
            blood.map(|g| g.resampled(w, h)),
        );
        let base_media = media.len();
        let base_layer: Vec<usize> = media.iter().map(|m| m.layer).collect();
        let affected = |m: usize| -> [bool; 2] {
            let l = &layers[base_layer[m]];
            [
                mel.is_some() && l.melanin > 0.0,
                blood.is_some() && l.blood > 0.0,
            ]
        };
        let flat = |g: &Option<ScaleGrid>, q: usize| match g {
            Some(g) => levels(&g.v, q),
            None => (vec![1.0], vec![0; w * h]),
        };
        // The most levels whose media fit in a byte.
        let mut q = MAX_LEVELS;
        let (mel_lv, blood_lv) = loop {
            let (a, b) = (flat(&mel, q), flat(&blood, q));
            let extra: usize = (1..base_media)
                .map(|m| match affected(m) {
                    [true, true] => a.0.len() * b.0.len(),
                    [true, false] => a.0.len(),
                    [false, true] => b.0.len(),
                    [false, false] => 0,
                })
                .sum();
            if base_media + extra <= 255 || q <= 2 {
                if base_media + extra > 255 {
                    return Err(Error::Invalid(format!(
                        "model.maps: the maps need {} media, more than 255",
                        base_media + extra
                    )));
                }
                break (a, b);
            }
            q = q * 3 / 4;
        };
        let rounding = |g: &Option<ScaleGrid>, lv: &(Vec<f64>, Vec<u16>)| {
            g.as_ref().map_or(0.0, |g| {
                g.v.iter()
                    .zip(&lv.1)
                    .map(|(v, &k)| (v - lv.0[k as usize]).abs())
                    .fold(0.0, f64::max)
            })
        };
        let rounding = [rounding(&mel, &mel_lv), rounding(&blood, &blood_lv)];
        // Classes: the (melanin level, blood level) pairs that occur.
        let mut class_of: BTreeMap<(u16, u16), u16> = BTreeMap::new();
        let mut class = Vec::with_capacity(w * h);
        for c in 0..w * h {
            let key = (mel_lv.1[c], blood_lv.1[c]);
            let n = class_of.len() as u16;
            class.push(*class_of.entry(key).or_insert(n));
        }
        let mut classes = vec![[1.0; 2]; class_of.len()];
        for (&(a, b), &k) in &class_of {
            classes[k as usize] = [mel_lv.0[a as usize], blood_lv.0[b as usize]];
        }
        let classes_n = classes.len();
        let mut remap = vec![0u8; base_media * classes_n];
        let mut made: BTreeMap<(usize, u64, u64), u8> = BTreeMap::new();
        let mut varies = vec![false; layers.len()];
        for m in 0..base_media {
            for (k, &[sm, sb]) in classes.iter().enumerate() {
                let [am, ab] = if m == 0 { [false; 2] } else { affected(m) };
                let (sm, sb) = (if am { sm } else { 1.0 }, if ab { sb } else { 1.0 });
                remap[m * classes_n + k] = if sm == 1.0 && sb == 1.0 {
                    m as u8
                } else {
                    let key = (m, sm.to_bits(), sb.to_bits());
                    if let Some(&id) = made.get(&key) {
                        id
                    } else {
                        let layer = media[m].layer;
                        let mut spec = layers[layer].clone();
                        spec.melanin *= sm;
                        spec.blood *= sb;
                        spec.validate().map_err(|e| {
                            Error::Invalid(format!(
                                "model.maps: melanin × {sm}, blood × {sb} makes an invalid layer: {e}"
                            ))
                        })?;
                        let is_band = basal[layer] == Some(m as u8);
                        let optics = if is_band {
                            spec.basal_optics()
                        } else {
                            spec.optics()
                        };
                        let id = media.len() as u8;
                        media.push(Medium {
                            name: format!("{} (melanin × {sm:.4}, blood × {sb:.4})", media[m].name),
                            layer,
                            optics,
                        });
                        made.insert(key, id);
                        varies[layer] = true;
                        id
                    }
                };
            }
        }
        let [x0, x1, y0, y1] = extent;
        let cell_mm = [(x1 - x0) / w as f64, (y1 - y0) / h as f64];
        Ok(Some(LateralMap {
            nx: w,
            ny: h,
            origin: [x0, y0],
            cell_mm,
            inv_cell: [1.0 / cell_mm[0], 1.0 / cell_mm[1]],
            class,
            classes,
            remap,
            varies,
            rounding,
            levels: [mel_lv.0.len(), blood_lv.0.len()],
        }))
    }

    /// The cell holding (x, y), clamped to the grid.
    #[inline]
    pub fn cell_of(&self, x: f64, y: f64) -> [usize; 2] {
        let i = ((x - self.origin[0]) * self.inv_cell[0]).floor();
        let j = ((y - self.origin[1]) * self.inv_cell[1]).floor();
        [
            (i.max(0.0) as usize).min(self.nx - 1),
            (j.max(0.0) as usize).min(self.ny - 1),
        ]
    }

    /// What medium `base` becomes in cell (i, j).
    #[inline]
    pub fn medium_in_cell(&self, base: u8, [i, j]: [usize; 2]) -> u8 {
        let k = self.class[j * self.nx + i] as usize;
        self.remap[base as usize * self.classes.len() + k]
    }

    /// What medium `base` becomes at (x, y).
    #[inline]
    pub fn medium(&self, base: u8, x: f64, y: f64) -> u8 {
        self.medium_in_cell(base, self.cell_of(x, y))
    }

    /// Whether any medium of `layer` varies over the map.
    #[inline]
    pub fn varies(&self, layer: usize) -> bool {
        self.varies.get(layer).copied().unwrap_or(false)
    }

    /// What the levels round, as a sentence per rounded map (empty when every map is exact).
    pub fn rounding_notes(&self) -> Vec<String> {
        ["melanin", "blood"]
            .iter()
            .enumerate()
            .filter(|&(k, _)| self.rounding[k] > 0.0)
            .map(|(k, name)| {
                format!(
                    "model.maps.{name} is put on {} levels: scales up to {:.3} off (the map has more distinct values than media fit in a byte)",
                    self.levels[k], self.rounding[k]
                )
            })
            .collect()
    }

    /// The (melanin, blood) scales in the cell holding (x, y).
    pub fn scales_at(&self, x: f64, y: f64) -> [f64; 2] {
        let [i, j] = self.cell_of(x, y);
        self.classes[self.class[j * self.nx + i] as usize]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_rows_run_from_plus_y() {
        let g = parse_text("t", "1 2 3\n4, 5, 6 # c\n").unwrap();
        assert_eq!((g.w, g.h), (3, 2));
        assert_eq!(g.v, [4.0, 5.0, 6.0, 1.0, 2.0, 3.0]);
        assert!(parse_text("t", "1 2\n3\n")
            .unwrap_err()
            .to_string()
            .contains("line 2"));
        assert!(parse_text("t", "# nothing\n").is_err());
        assert!(check("t", &parse_text("t", "1 -1").unwrap()).is_err());
        assert!(parse_text("t", "1 NaN")
            .unwrap_err()
            .to_string()
            .contains("not finite"));
    }

    #[test]
    fn few_values_are_kept_exactly_and_many_are_rounded_to_even_levels() {
        let (lv, idx) = levels(&[2.0, 0.5, 2.0, 1.0], 4);
        assert_eq!(lv, [0.5, 1.0, 2.0]);
        assert_eq!(idx, [2, 0, 2, 1]);
        let v: Vec<f64> = (0..1000).map(|k| k as f64 / 999.0).collect();
        let (lv, idx) = levels(&v, 10);
        assert_eq!(lv.len(), 10);
        let worst = v
            .iter()
            .zip(&idx)
            .map(|(x, &k)| (x - lv[k as usize]).abs())
            .fold(0.0, f64::max);
        assert!(worst <= 0.05 + 1e-12, "{worst}");
    }

    #[test]
    fn maps_of_different_sizes_meet_on_the_finer_grid() {
        let g = parse_text("t", "1 2\n").unwrap().resampled(4, 3);
        assert_eq!(g.v, [1.0, 1.0, 2.0, 2.0].repeat(3));
        let g = parse_text("t", "1\n2\n").unwrap().resampled(1, 4);
        assert_eq!(g.v, [2.0, 2.0, 1.0, 1.0]);
    }

    #[test]
    fn png_grey_scales_linearly_to_white() {
        let mut img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::new(2, 1);
        img.put_pixel(0, 0, image::Luma([0]));
        img.put_pixel(1, 0, image::Luma([65535]));
        let mut buf = std::io::Cursor::new(Vec::new());
        img.write_to(&mut buf, image::ImageFormat::Png).unwrap();
        let g = decode_png("p", buf.get_ref(), 3.0).unwrap();
        assert_eq!(g.v, [0.0, 3.0]);
    }
}
