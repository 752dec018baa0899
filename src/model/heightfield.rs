//! Height fields: a regular grid of surface heights [mm], its triangulation, and the importers
//! for measured data (16-bit grayscale PNG, text matrix, `x y z` rows).
use crate::error::{Error, Result};
use crate::geometry::TriMesh;
use glam::Vec3;
use std::path::Path;

/// Heights `z[j·nx + i]` at `(x0 + i·dx, y0 + j·dx)`, all in mm.
#[derive(Clone, Debug, PartialEq)]
pub struct HeightField {
    /// Samples along x.
    pub nx: usize,
    /// Samples along y.
    pub ny: usize,
    /// Sample spacing [mm] (the same along x and y).
    pub dx: f64,
    /// x of the first sample [mm].
    pub x0: f64,
    /// y of the first sample [mm].
    pub y0: f64,
    /// Heights [mm], row-major in y.
    pub z: Vec<f32>,
    /// 1 / `dx` [1/mm], set with it by [`HeightField::new`] (`height` is on the hot paths).
    inv_dx: f64,
}

impl HeightField {
    /// A field of `nx × ny` heights `z` [mm] (row-major in y) at spacing `dx` [mm] from the
    /// corner (`x0`, `y0`) [mm].
    pub fn new(nx: usize, ny: usize, dx: f64, x0: f64, y0: f64, z: Vec<f32>) -> Self {
        HeightField {
            nx,
            ny,
            dx,
            x0,
            y0,
            z,
            inv_dx: 1.0 / dx,
        }
    }

    /// A flat field at height `z` covering `[x0, x0 + (nx−1)dx] × [y0, …]`.
    pub fn flat(nx: usize, ny: usize, dx: f64, x0: f64, y0: f64, z: f32) -> Self {
        HeightField::new(nx, ny, dx, x0, y0, vec![z; nx * ny])
    }

    /// A field centred on the origin with `n × n` samples spanning `size_mm`.
    pub fn centred(n: usize, size_mm: f64, f: impl Fn(f64, f64) -> f64) -> Self {
        let dx = size_mm / (n - 1) as f64;
        let x0 = -0.5 * size_mm;
        let mut z = Vec::with_capacity(n * n);
        for j in 0..n {
            for i in 0..n {
                z.push(f(x0 + i as f64 * dx, x0 + j as f64 * dx) as f32);
            }
        }
        HeightField::new(n, n, dx, x0, x0, z)
    }

    /// Checks sizes and values; `name` labels errors.
    pub fn validate(&self, name: &str) -> Result<()> {
        if self.nx < 2 || self.ny < 2 {
            return Err(Error::data(
                name,
                format!("height map is {}×{}, needs at least 2×2", self.nx, self.ny),
            ));
        }
        if self.z.len() != self.nx * self.ny {
            return Err(Error::data(name, "sample count does not match nx × ny"));
        }
        if !(self.dx.is_finite() && self.dx >= 1e-5 && self.dx <= 1.0) {
            return Err(Error::data(
                name,
                format!("pixel pitch {} mm is absurd (expected 1e-5..1 mm)", self.dx),
            ));
        }
        if let Some(k) = self.z.iter().position(|v| !v.is_finite()) {
            return Err(Error::data(
                name,
                format!(
                    "height at column {}, row {} is not finite",
                    k % self.nx + 1,
                    k / self.nx + 1
                ),
            ));
        }
        let (lo, hi) = self.range();
        if hi - lo > 5.0 {
            return Err(Error::data(
                name,
                format!(
                    "height range {:.3} mm is absurd for skin relief (> 5 mm); check the height scale",
                    hi - lo
                ),
            ));
        }
        Ok(())
    }

    /// Width along x [mm].
    pub fn width(&self) -> f64 {
        (self.nx - 1) as f64 * self.dx
    }
    /// Depth along y [mm].
    pub fn height_span(&self) -> f64 {
        (self.ny - 1) as f64 * self.dx
    }

    /// (min, max) height.
    pub fn range(&self) -> (f32, f32) {
        self.z
            .iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| {
                (a.min(v), b.max(v))
            })
    }

    /// Mean height.
    pub fn mean(&self) -> f64 {
        self.z.iter().map(|&v| v as f64).sum::<f64>() / self.z.len() as f64
    }

    /// Mean height over one period of a field that tiles (its last row and column, which
    /// repeat the first, left out).
    pub fn cell_mean(&self) -> f64 {
        let (nx, ny) = (self.nx.max(2) - 1, self.ny.max(2) - 1);
        let mut sum = 0.0;
        for j in 0..ny {
            for i in 0..nx {
                sum += self.at(i, j) as f64;
            }
        }
        sum / (nx * ny) as f64
    }

    /// Sets the last column to the first and the last row to the first, so a field that is
    /// periodic up to rounding tiles exactly.
    pub fn make_seamless(&mut self) {
        let nx = self.nx;
        for j in 0..self.ny {
            self.z[j * nx + nx - 1] = self.z[j * nx];
        }
        let last = (self.ny - 1) * nx;
        for i in 0..nx {
            self.z[last + i] = self.z[i];
        }
    }

    /// The largest difference [mm] between opposite edges (last column against first, last row
    /// against first): 0 for a field that tiles.
    pub fn seam_mismatch(&self) -> f32 {
        let nx = self.nx;
        let mut m = 0.0f32;
        for j in 0..self.ny {
            m = m.max((self.z[j * nx + nx - 1] - self.z[j * nx]).abs());
        }
        let last = (self.ny - 1) * nx;
        for i in 0..nx {
            m = m.max((self.z[last + i] - self.z[i]).abs());
        }
        m
    }

    /// `k × k` copies of a field that tiles, side by side from the same corner.
    pub fn tiled(&self, k: usize) -> HeightField {
        if k <= 1 {
            return self.clone();
        }
        let (tx, ty) = (self.nx - 1, self.ny - 1);
        let (nx, ny) = (k * tx + 1, k * ty + 1);
        let mut z = Vec::with_capacity(nx * ny);
        for j in 0..ny {
            for i in 0..nx {
                z.push(self.at(i % tx, j % ty));
            }
        }
        HeightField::new(nx, ny, self.dx, self.x0 * k as f64, self.y0 * k as f64, z)
    }

    /// (x, y) moved by whole periods into the field's span (a field that tiles).
    #[inline]
    pub fn wrap_point(&self, x: f64, y: f64) -> (f64, f64) {
        let (w, h) = (self.width(), self.height_span());
        (
            self.x0 + (x - self.x0).rem_euclid(w),
            self.y0 + (y - self.y0).rem_euclid(h),
        )
    }

    #[inline]
    fn at(&self, i: usize, j: usize) -> f32 {
        self.z[j * self.nx + i]
    }

    /// 1 / `dx` [1/mm].
    #[inline]
    pub fn inv_dx(&self) -> f64 {
        self.inv_dx
    }

    /// The heights at cell (i, j)'s corners (i, j), (i + 1, j), (i, j + 1), (i + 1, j + 1), for
    /// [`on_cell`]. `i < nx − 1`, `j < ny − 1`.
    #[inline]
    pub fn cell(&self, i: usize, j: usize) -> [f32; 4] {
        let k = j * self.nx + i;
        [
            self.z[k],
            self.z[k + 1],
            self.z[k + self.nx],
            self.z[k + self.nx + 1],
        ]
    }

    /// Height at (x, y), interpolated on the same triangles as [`HeightField::to_mesh`]
    /// (so it is exactly the mesh's height). Outside the grid the edge is extended.
    pub fn height(&self, x: f64, y: f64) -> f32 {
        let fx = ((x - self.x0) * self.inv_dx).clamp(0.0, (self.nx - 1) as f64);
        let fy = ((y - self.y0) * self.inv_dx).clamp(0.0, (self.ny - 1) as f64);
        // fx, fy ≥ 0, so truncation is the floor (and no libm call on the band walk's hot path).
        let i = (fx as usize).min(self.nx - 2);
        let j = (fy as usize).min(self.ny - 2);
        let (u, v) = ((fx - i as f64) as f32, (fy - j as f64) as f32);
        on_cell(self.cell(i, j), u, v)
    }

    /// The steepest slope L (|∇h|, dimensionless) of the triangles [`height`](Self::height)
    /// interpolates on: the surface is L-Lipschitz, also beyond the grid, where `height` clamps.
    pub fn slope_max(&self) -> f64 {
        let at = |i: usize, j: usize| self.at(i, j) as f64;
        let mut l2max: f64 = 0.0;
        for j in 0..self.ny.saturating_sub(1) {
            for i in 0..self.nx.saturating_sub(1) {
                let (a, b, c, d) = (at(i, j), at(i + 1, j), at(i, j + 1), at(i + 1, j + 1));
                // Triangles (a, b, d) and (a, d, c) of `to_mesh`.
                let g1 = ((b - a) / self.dx).powi(2) + ((d - b) / self.dx).powi(2);
                let g2 = ((d - c) / self.dx).powi(2) + ((c - a) / self.dx).powi(2);
                l2max = l2max.max(g1).max(g2);
            }
        }
        l2max.sqrt()
    }

    /// Upward unit normal of the smooth surface at (x, y), from central differences of the
    /// grid interpolated bilinearly.
    pub fn normal(&self, x: f64, y: f64) -> Vec3 {
        let h = self.dx;
        let zx = (self.height(x + h, y) - self.height(x - h, y)) as f64 / (2.0 * h);
        let zy = (self.height(x, y + h) - self.height(x, y - h)) as f64 / (2.0 * h);
        Vec3::new(-zx as f32, -zy as f32, 1.0).normalize()
    }

    /// Triangulates the grid: two triangles per cell, split along the (i,j)–(i+1,j+1) diagonal,
    /// counter-clockwise seen from +z (normals point up, out of the skin).
    pub fn to_mesh(&self) -> TriMesh {
        let mut m = TriMesh::default();
        m.positions.reserve(self.nx * self.ny);
        for j in 0..self.ny {
            for i in 0..self.nx {
                m.positions.push(Vec3::new(
                    (self.x0 + i as f64 * self.dx) as f32,
                    (self.y0 + j as f64 * self.dx) as f32,
                    self.at(i, j),
                ));
            }
        }
        for j in 0..self.ny - 1 {
            for i in 0..self.nx - 1 {
                let a = (j * self.nx + i) as u32;
                let b = a + 1;
                let c = a + self.nx as u32;
                let d = c + 1;
                m.indices.push([a, b, d]);
                m.indices.push([a, d, c]);
            }
        }
        m
    }

    /// The same field resampled on an `n × n`-style grid of spacing `dx` over the same extent.
    pub fn resample(&self, dx: f64) -> HeightField {
        let nx = ((self.width() / dx).round() as usize).max(1) + 1;
        let ny = ((self.height_span() / dx).round() as usize).max(1) + 1;
        let dxx = self.width() / (nx - 1) as f64;
        let mut z = Vec::with_capacity(nx * ny);
        for j in 0..ny {
            for i in 0..nx {
                z.push(self.height(self.x0 + i as f64 * dxx, self.y0 + j as f64 * dxx));
            }
        }
        HeightField::new(nx, ny, dxx, self.x0, self.y0, z)
    }
}

/// The height at (u, v) ∈ [0, 1]² of a cell with corner heights `c` ([`HeightField::cell`]), on
/// the triangles (0, 1, 3) where u ≥ v and (0, 3, 2) elsewhere, as the mesh has them: in f32 for
/// [`HeightField::height`], in f64 where a walk solves for crossings.
#[inline]
pub fn on_cell<T>(c: [T; 4], u: T, v: T) -> T
where
    T: Copy
        + PartialOrd
        + std::ops::Add<Output = T>
        + std::ops::Sub<Output = T>
        + std::ops::Mul<Output = T>,
{
    if u >= v {
        c[0] + u * (c[1] - c[0]) + v * (c[3] - c[1])
    } else {
        c[0] + v * (c[2] - c[0]) + u * (c[3] - c[2])
    }
}

/// How a text height map is laid out.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TextFormat {
    /// `x y z` rows when every row has three numbers and (x, y) form a grid, else a matrix.
    Auto,
    /// One row of heights per line (rows along y).
    Matrix,
    /// One `x y z` sample per line on a uniform grid.
    Xyz,
}

/// Reads a 16-bit (or 8-bit) grayscale PNG: height = value × `height_scale_mm`, spacing
/// `pixel_pitch_mm`, centred on the origin. Image rows run along −y (top row is +y).
pub fn load_png(path: &Path, pixel_pitch_mm: f64, height_scale_mm: f64) -> Result<HeightField> {
    let name = path.display().to_string();
    check_scales(&name, pixel_pitch_mm, height_scale_mm)?;
    if !path.exists() {
        return Err(Error::data(&name, "file not found"));
    }
    let bytes = crate::output::read_input(path, crate::output::MAX_GEOMETRY_INPUT, "height map")?;
    decode_png(&name, &bytes, pixel_pitch_mm, height_scale_mm)
}

/// Decodes PNG bytes (`name` for the errors) as [`load_png`] does.
pub fn decode_png(
    name: &str,
    bytes: &[u8],
    pixel_pitch_mm: f64,
    height_scale_mm: f64,
) -> Result<HeightField> {
    check_scales(name, pixel_pitch_mm, height_scale_mm)?;
    let (w, h, counts, _) = decode_grey_png(name, bytes, "height map")?;
    let z = counts
        .iter()
        .map(|&c| (c * height_scale_mm) as f32)
        .collect();
    finish(name, w, h, pixel_pitch_mm, z)
}

/// Decodes a grey PNG (8- or 16-bit; `name` and `what` for the errors): width, height, the grey
/// counts with the rows turned so that row 0 is the image's bottom (−y; the image's top row is
/// +y), and the count of white (255 or 65535).
pub fn decode_grey_png(
    name: &str,
    bytes: &[u8],
    what: &str,
) -> Result<(usize, usize, Vec<f64>, f64)> {
    let img = image::load_from_memory_with_format(bytes, image::ImageFormat::Png)
        .map_err(|e| Error::data(name, format!("cannot read PNG: {e}")))?;
    let (grey, white): (Vec<f64>, f64) = match &img {
        image::DynamicImage::ImageLuma16(b) => {
            (b.pixels().map(|p| p.0[0] as f64).collect(), 65535.0)
        }
        image::DynamicImage::ImageLuma8(b) => (b.pixels().map(|p| p.0[0] as f64).collect(), 255.0),
        other => {
            return Err(Error::data(
                name,
                format!(
                    "expected a grey {what} (8- or 16-bit PNG), got {:?}",
                    other.color()
                ),
            ))
        }
    };
    let (w, h) = (img.width() as usize, img.height() as usize);
    let mut counts = vec![0.0; w * h];
    for r in 0..h {
        counts[(h - 1 - r) * w..(h - r) * w].copy_from_slice(&grey[r * w..(r + 1) * w]);
    }
    Ok((w, h, counts, white))
}

/// Writes a height field as a 16-bit grayscale PNG with `height_scale_mm` per count, the minimum
/// at 0. Returns the offset [mm] that was subtracted.
pub fn save_png(path: &Path, hf: &HeightField, height_scale_mm: f64) -> Result<f32> {
    let (lo, _) = hf.range();
    let mut img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::new(hf.nx as u32, hf.ny as u32);
    for j in 0..hf.ny {
        for i in 0..hf.nx {
            let v = ((hf.at(i, j) - lo) as f64 / height_scale_mm).round();
            let v = v.clamp(0.0, 65535.0) as u16;
            img.put_pixel(i as u32, (hf.ny - 1 - j) as u32, image::Luma([v]));
        }
    }
    let mut buf = std::io::Cursor::new(Vec::new());
    img.write_to(&mut buf, image::ImageFormat::Png)
        .map_err(|e| Error::image(path, e.to_string()))?;
    crate::output::write_atomic(path, buf.get_ref())?;
    Ok(lo)
}

/// Reads a plain-text height map (whitespace- or comma-separated; `#` comments). Heights and
/// coordinates are multiplied by `height_scale_mm`; a matrix needs `pixel_pitch_mm`, `x y z`
/// rows carry their own spacing (also scaled by `xy_scale_mm`).
pub fn load_text(
    path: &Path,
    format: TextFormat,
    pixel_pitch_mm: f64,
    xy_scale_mm: f64,
    height_scale_mm: f64,
) -> Result<HeightField> {
    let name = path.display().to_string();
    let text =
        crate::output::read_input_text(path, crate::output::MAX_GEOMETRY_INPUT, "height map")?;
    parse_text(
        &name,
        &text,
        format,
        pixel_pitch_mm,
        xy_scale_mm,
        height_scale_mm,
    )
}

/// The rows of numbers of a plain-text table (whitespace-, comma- or semicolon-separated, `#`
/// comments, blank lines skipped), each with its line number from 1; a bad or non-finite number
/// is an error naming its line (`name` names the file).
pub fn number_rows(name: &str, text: &str) -> Result<Vec<(usize, Vec<f64>)>> {
    let mut rows = Vec::new();
    for (ln, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let vals = line
            .split(|c: char| c.is_whitespace() || c == ',' || c == ';')
            .filter(|s| !s.is_empty())
            .map(|s| match s.parse::<f64>() {
                Ok(v) if v.is_finite() => Ok(v),
                Ok(v) => Err(Error::data(
                    name,
                    format!("line {}: value {v} is not finite", ln + 1),
                )),
                Err(_) => Err(Error::data(
                    name,
                    format!("line {}: bad number {s:?}", ln + 1),
                )),
            })
            .collect::<Result<Vec<f64>>>()?;
        rows.push((ln + 1, vals));
    }
    Ok(rows)
}

/// Parses a plain-text height map (`name` for the errors) as [`load_text`] does.
pub fn parse_text(
    name: &str,
    text: &str,
    format: TextFormat,
    pixel_pitch_mm: f64,
    xy_scale_mm: f64,
    height_scale_mm: f64,
) -> Result<HeightField> {
    let name = name.to_string();
    let rows: Vec<Vec<f64>> = number_rows(&name, text)?
        .into_iter()
        .map(|(_, r)| r)
        .collect();
    if rows.is_empty() {
        return Err(Error::data(&name, "no data"));
    }
    let is_xyz = match format {
        TextFormat::Xyz => true,
        TextFormat::Matrix => false,
        TextFormat::Auto => {
            rows.len() > 4 && rows.iter().all(|r| r.len() == 3) && looks_like_grid(&rows)
        }
    };
    if is_xyz {
        xyz_to_field(&name, &rows, xy_scale_mm, height_scale_mm)
    } else {
        check_scales(&name, pixel_pitch_mm, height_scale_mm)?;
        let w = rows[0].len();
        if let Some((k, r)) = rows.iter().enumerate().find(|(_, r)| r.len() != w) {
            return Err(Error::data(
                &name,
                format!("matrix row {} has {} values, row 1 has {w}", k + 1, r.len()),
            ));
        }
        let h = rows.len();
        let mut z = vec![0f32; w * h];
        for (r, row) in rows.iter().enumerate() {
            for (c, v) in row.iter().enumerate() {
                z[(h - 1 - r) * w + c] = (v * height_scale_mm) as f32;
            }
        }
        finish(&name, w, h, pixel_pitch_mm, z)
    }
}

fn looks_like_grid(rows: &[Vec<f64>]) -> bool {
    let mut xs: Vec<f64> = rows.iter().map(|r| r[0]).collect();
    xs.sort_by(f64::total_cmp);
    xs.dedup();
    xs.len() > 1 && xs.len() < rows.len() && rows.len() % xs.len() == 0
}

fn xyz_to_field(name: &str, rows: &[Vec<f64>], xy_scale: f64, z_scale: f64) -> Result<HeightField> {
    if let Some(k) = rows.iter().position(|r| r.len() != 3) {
        return Err(Error::data(
            name,
            format!("data row {} does not have 3 values (x y z)", k + 1),
        ));
    }
    let uniq = |col: usize| {
        let mut v: Vec<f64> = rows.iter().map(|r| r[col]).collect();
        v.sort_by(f64::total_cmp);
        v.dedup_by(|a, b| (*a - *b).abs() <= 1e-9 * (1.0 + b.abs()));
        v
    };
    let (xs, ys) = (uniq(0), uniq(1));
    let (nx, ny) = (xs.len(), ys.len());
    if nx < 2 || ny < 2 || nx * ny != rows.len() {
        return Err(Error::data(
            name,
            format!(
                "x y z rows are not a full grid: {} distinct x, {} distinct y, {} rows",
                nx,
                ny,
                rows.len()
            ),
        ));
    }
    let step = |v: &[f64], axis: &str| -> Result<f64> {
        let d = (v[v.len() - 1] - v[0]) / (v.len() - 1) as f64;
        for w in v.windows(2) {
            if ((w[1] - w[0]) - d).abs() > 1e-3 * d.abs() {
                return Err(Error::data(
                    name,
                    format!(
                        "non-uniform {axis} grid: step {} where {} expected",
                        w[1] - w[0],
                        d
                    ),
                ));
            }
        }
        Ok(d)
    };
    let (sx, sy) = (step(&xs, "x")?, step(&ys, "y")?);
    if (sx - sy).abs() > 1e-3 * sx {
        return Err(Error::data(
            name,
            format!("x step {sx} differs from y step {sy}"),
        ));
    }
    check_scales(name, sx * xy_scale, z_scale)?;
    let mut z = vec![f32::NAN; nx * ny];
    for r in rows {
        let i = ((r[0] - xs[0]) / sx).round() as usize;
        let j = ((r[1] - ys[0]) / sy).round() as usize;
        let k = j * nx + i;
        if !z[k].is_nan() {
            return Err(Error::data(
                name,
                format!("duplicate sample at x = {}, y = {}", r[0], r[1]),
            ));
        }
        z[k] = (r[2] * z_scale) as f32;
    }
    let mut hf = finish(name, nx, ny, sx * xy_scale, z)?;
    // Keep the file's own coordinates.
    hf.x0 = xs[0] * xy_scale;
    hf.y0 = ys[0] * xy_scale;
    Ok(hf)
}

fn check_scales(name: &str, pitch: f64, zscale: f64) -> Result<()> {
    if !(pitch.is_finite() && (1e-5..=1.0).contains(&pitch)) {
        return Err(Error::data(
            name,
            format!("pixel_pitch_mm = {pitch} is absurd (expected 1e-5..1 mm)"),
        ));
    }
    if !(zscale.is_finite() && zscale > 0.0 && zscale <= 1.0) {
        return Err(Error::data(
            name,
            format!("height_scale_mm = {zscale} is absurd (expected > 0 and ≤ 1 mm per unit)"),
        ));
    }
    Ok(())
}

fn finish(name: &str, w: usize, h: usize, pitch: f64, z: Vec<f32>) -> Result<HeightField> {
    if w < 2 || h < 2 {
        return Err(Error::data(
            name,
            format!("a height map needs at least 2 × 2 samples, this one has {w} × {h}"),
        ));
    }
    let hf = HeightField::new(
        w,
        h,
        pitch,
        -0.5 * (w - 1) as f64 * pitch,
        -0.5 * (h - 1) as f64 * pitch,
        z,
    );
    hf.validate(name)?;
    Ok(hf)
}

/// How far a ray with unit direction `d` can go before it may close a vertical gap `gap` [mm]
/// (≥ 0) to a surface of steepest slope `slope` lying below the ray (`below`) or above it: the
/// gap shrinks at most by (the vertical speed towards the surface + slope × horizontal speed)
/// per unit length, so nothing is met before gap / that rate (∞ when the ray moves away from
/// the surface faster than any slope can follow). Never shorter than the isotropic bound
/// gap/√(1 + L²) (Cauchy–Schwarz), and exact for a flat surface.
#[inline]
pub fn closing_distance(gap: f64, slope: f64, d: glam::DVec3, below: bool) -> f64 {
    let towards = if below { -d.z } else { d.z };
    let rate = if slope == 0.0 {
        towards
    } else {
        towards + slope * (d.x * d.x + d.y * d.y).sqrt()
    };
    if rate > 0.0 {
        gap / rate
    } else {
        f64::INFINITY
    }
}

#[cfg(test)]
mod tests;
