//! Comparing two renders: error metrics per channel and in luminance, and a false-colour
//! difference image. The second image is the reference.
use crate::error::{Error, Result};
use crate::output::ExrImage;
use serde::Serialize;
use std::path::Path;

/// Error metrics of one channel.
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct ChannelError {
    /// Root-mean-square difference.
    pub rmse: f64,
    /// ‖a − b‖₂ / ‖b‖₂.
    pub relative_l2: f64,
    /// Mean of |a − b| / |b| over pixels where |b| exceeds 1e-3 of its maximum.
    pub mean_relative: f64,
    /// Largest |a − b|.
    pub max_abs: f64,
    /// Mean of a.
    pub mean_a: f64,
    /// Mean of b.
    pub mean_b: f64,
}

/// Metrics of a comparison.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Comparison {
    /// Image size.
    pub width: u32,
    /// Image size.
    pub height: u32,
    /// Pixels compared (all, or those of the mask).
    pub pixels: u64,
    /// Per channel R, G, B (linear sRGB) and luminance Y.
    pub channels: Vec<(String, ChannelError)>,
}

impl Comparison {
    /// The metrics of channel `name`.
    pub fn channel(&self, name: &str) -> Option<&ChannelError> {
        self.channels.iter().find(|c| c.0 == name).map(|c| &c.1)
    }
}

/// A reference image's linear sRGB channels, to measure a render against after every pass.
pub struct RgbReference {
    rgb: [Vec<f32>; 3],
}

impl RgbReference {
    /// Reads the R, G, B channels of the linear EXR at `path`, which must be `width` × `height`.
    pub fn load(path: &Path, width: u32, height: u32) -> Result<RgbReference> {
        let img = crate::output::read_exr(path)?;
        if (img.width, img.height) != (width, height) {
            return Err(Error::image(
                path,
                format!(
                    "reference is {}×{}, the render is {width}×{height}",
                    img.width, img.height
                ),
            ));
        }
        let ch = |n: &str| {
            img.channel(n)
                .map(|v| v.to_vec())
                .ok_or_else(|| Error::image(path, format!("no {n} channel")))
        };
        Ok(RgbReference {
            rgb: [ch("R")?, ch("G")?, ch("B")?],
        })
    }

    /// A film's own linear sRGB as the reference (the viewer's pinned image).
    pub fn from_film(film: &crate::film::Film) -> RgbReference {
        let rgb = film.linear_srgb();
        RgbReference {
            rgb: [0, 1, 2].map(|c| rgb.iter().map(|p| p[c] as f32).collect()),
        }
    }

    /// A 64-bit fingerprint of its pixels (never 0), so a resumed render can tell whether its
    /// log was measured against the same reference.
    pub fn fingerprint(&self) -> u64 {
        let mut h = crate::integrator::checkpoint::Fnv1a::default();
        for c in &self.rgb {
            for v in c {
                h.update(&v.to_bits().to_le_bytes());
            }
        }
        h.finish().max(1)
    }

    /// RMSE over the pixels' linear sRGB R, G and B (not luminance) of `film` against it.
    pub fn rmse_rgb(&self, film: &crate::film::Film) -> f64 {
        let rgb = film.linear_srgb();
        let mut s2 = 0.0;
        for (i, px) in rgb.iter().enumerate() {
            for c in 0..3 {
                s2 += (px[c] - self.rgb[c][i] as f64).powi(2);
            }
        }
        (s2 / (3 * rgb.len()) as f64).sqrt()
    }
}

/// Relative noise of an image: RMS difference between each pixel's Y and its 5×5 neighbourhood
/// mean, over the pixels that see skin, divided by their mean Y.
pub fn local_noise(y: &[f32], w: usize, h: usize) -> f64 {
    let (mut s2, mut s, mut n) = (0.0, 0.0, 0.0);
    for j in 2..h.saturating_sub(2) {
        for i in 2..w.saturating_sub(2) {
            let v = y[j * w + i] as f64;
            let mut m = 0.0;
            let mut all = true;
            for dj in 0..5 {
                for di in 0..5 {
                    let q = y[(j + dj - 2) * w + i + di - 2] as f64;
                    all &= q > 0.0;
                    m += q;
                }
            }
            if !all {
                continue;
            }
            m /= 25.0;
            s2 += (v - m) * (v - m);
            s += v;
            n += 1.0;
        }
    }
    if n == 0.0 || s == 0.0 {
        return f64::NAN;
    }
    (s2 / n).sqrt() / (s / n)
}

/// Luminance of an image: its Y channel, or Rec. 709 luminance of R, G, B.
pub fn luminance(img: &ExrImage) -> Option<Vec<f32>> {
    if let Some(y) = img.channel("Y") {
        return Some(y.to_vec());
    }
    let (r, g, b) = (img.channel("R")?, img.channel("G")?, img.channel("B")?);
    Some(
        (0..r.len())
            .map(|i| 0.2126 * r[i] + 0.7152 * g[i] + 0.0722 * b[i])
            .collect(),
    )
}

fn channel_error(a: &[f32], b: &[f32], mask: &dyn Fn(usize) -> bool) -> ChannelError {
    let bmax = (0..b.len())
        .filter(|&i| mask(i))
        .fold(0.0f64, |m, i| m.max((b[i] as f64).abs()));
    let (mut n, mut se, mut sb2, mut rel, mut nrel, mut mx, mut sa, mut sb) =
        (0u64, 0.0, 0.0, 0.0, 0u64, 0.0f64, 0.0, 0.0);
    for i in (0..a.len()).filter(|&i| mask(i)) {
        let (x, y) = (a[i] as f64, b[i] as f64);
        let d = x - y;
        n += 1;
        se += d * d;
        sb2 += y * y;
        sa += x;
        sb += y;
        mx = mx.max(d.abs());
        if y.abs() > 1e-3 * bmax && bmax > 0.0 {
            rel += d.abs() / y.abs();
            nrel += 1;
        }
    }
    let nf = n.max(1) as f64;
    ChannelError {
        rmse: (se / nf).sqrt(),
        relative_l2: if sb2 > 0.0 { (se / sb2).sqrt() } else { 0.0 },
        mean_relative: rel / nrel.max(1) as f64,
        max_abs: mx,
        mean_a: sa / nf,
        mean_b: sb / nf,
    }
}

/// Compares `a` with the reference `b` over the pixels where `mask` (if any) is true.
pub fn compare(a: &ExrImage, b: &ExrImage, mask: Option<&[bool]>) -> Result<Comparison> {
    if (a.width, a.height) != (b.width, b.height) {
        return Err(Error::Invalid(format!(
            "sizes differ: {}×{} against {}×{}",
            a.width, a.height, b.width, b.height
        )));
    }
    let npx = (a.width as usize) * (a.height as usize);
    if let Some(m) = mask {
        if m.len() != npx {
            return Err(Error::Invalid(format!(
                "the mask has {} pixels, the images {npx}",
                m.len()
            )));
        }
    }
    let inside = |i: usize| mask.map_or(true, |m| m[i]);
    let mut channels = Vec::new();
    for name in ["R", "G", "B"] {
        let (ca, cb) = match (a.channel(name), b.channel(name)) {
            (Some(x), Some(y)) => (x, y),
            (x, _) => {
                return Err(Error::Invalid(format!(
                    "channel {name} is missing from the {} image",
                    if x.is_none() { "first" } else { "reference" }
                )))
            }
        };
        channels.push((name.to_string(), channel_error(ca, cb, &inside)));
    }
    let (ya, yb) = (
        luminance(a).unwrap_or_default(),
        luminance(b).unwrap_or_default(),
    );
    channels.push(("Y".to_string(), channel_error(&ya, &yb, &inside)));
    Ok(Comparison {
        width: a.width,
        height: a.height,
        pixels: (0..npx).filter(|&i| inside(i)).count() as u64,
        channels,
    })
}

/// A false-colour image of |Y_a − Y_b| (black → blue → green → yellow → white), full scale at
/// `scale` (the largest difference when `None`); pixels outside the mask are grey.
pub fn heatmap(
    a: &ExrImage,
    b: &ExrImage,
    mask: Option<&[bool]>,
    scale: Option<f64>,
    path: &Path,
) -> Result<f64> {
    let (rgb, full) = heatmap_rgb8(a, b, mask, scale)?;
    crate::output::write_png_rgb8(path, a.width, a.height, rgb)?;
    Ok(full)
}

/// [`heatmap`]'s pixels (8-bit RGB, row-major) and full scale, without the file.
pub fn heatmap_rgb8(
    a: &ExrImage,
    b: &ExrImage,
    mask: Option<&[bool]>,
    scale: Option<f64>,
) -> Result<(Vec<u8>, f64)> {
    let (ya, yb) = (
        luminance(a).ok_or_else(|| Error::Invalid("first image has no luminance".into()))?,
        luminance(b).ok_or_else(|| Error::Invalid("reference has no luminance".into()))?,
    );
    let d: Vec<f64> = ya
        .iter()
        .zip(&yb)
        .map(|(x, y)| (*x as f64 - *y as f64).abs())
        .collect();
    let inside = |i: usize| mask.map_or(true, |m| m[i]);
    let full = scale
        .unwrap_or_else(|| {
            (0..d.len())
                .filter(|&i| inside(i))
                .fold(0.0, |m, i| m.max(d[i]))
        })
        .max(1e-30);
    const STOPS: [[f64; 3]; 5] = [
        [0.0, 0.0, 0.0],
        [0.1, 0.2, 0.9],
        [0.1, 0.8, 0.3],
        [1.0, 0.9, 0.1],
        [1.0, 1.0, 1.0],
    ];
    let mut rgb = Vec::with_capacity(d.len() * 3);
    for (i, v) in d.iter().enumerate() {
        let c = if !inside(i) {
            [0.5, 0.5, 0.5]
        } else {
            let t = (v / full).clamp(0.0, 1.0) * 4.0;
            let k = (t.floor() as usize).min(3);
            let f = t - k as f64;
            std::array::from_fn(|ch| STOPS[k][ch] * (1.0 - f) + STOPS[k + 1][ch] * f)
        };
        rgb.extend(c.iter().map(|x| (x * 255.0).round() as u8));
    }
    Ok((rgb, full))
}

/// Reads a mask PNG: a pixel is inside when it is not black.
pub fn read_mask(path: &Path, width: u32, height: u32) -> Result<Vec<bool>> {
    crate::output::check_input(path, crate::output::MAX_IMAGE_INPUT, "mask")?;
    let img = image::open(path)
        .map_err(|e| Error::Invalid(format!("{}: cannot read mask: {e}", path.display())))?
        .to_luma8();
    if img.dimensions() != (width, height) {
        return Err(Error::Invalid(format!(
            "{}: mask is {}×{}, the images {width}×{height}",
            path.display(),
            img.width(),
            img.height()
        )));
    }
    Ok(img.pixels().map(|p| p.0[0] > 0).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn img(w: u32, h: u32, f: impl Fn(usize) -> f32) -> ExrImage {
        let n = (w * h) as usize;
        let v: Vec<f32> = (0..n).map(f).collect();
        ExrImage {
            width: w,
            height: h,
            channels: ["R", "G", "B"]
                .iter()
                .map(|c| (c.to_string(), v.clone()))
                .collect(),
        }
    }

    #[test]
    fn metrics_by_hand() {
        let a = img(2, 2, |i| [1.0, 2.0, 3.0, 4.0][i]);
        let b = img(2, 2, |_| 2.0);
        let c = compare(&a, &b, None).unwrap();
        let r = c.channel("R").unwrap();
        // Differences −1, 0, 1, 2: RMSE √(6/4), ‖d‖/‖b‖ = √6/4, mean rel (1+0+1+2)/4/2.
        assert!((r.rmse - 1.5f64.sqrt()).abs() < 1e-12);
        assert!((r.relative_l2 - 6f64.sqrt() / 4.0).abs() < 1e-12);
        assert!((r.mean_relative - 0.5).abs() < 1e-12);
        assert_eq!(r.max_abs, 2.0);
        let y = c.channel("Y").unwrap();
        assert!((y.rmse - 1.5f64.sqrt()).abs() < 1e-5);
        let m = [true, true, false, false];
        let c = compare(&a, &b, Some(&m)).unwrap();
        assert_eq!(c.pixels, 2);
        assert!((c.channel("G").unwrap().rmse - 0.5f64.sqrt()).abs() < 1e-12);
        assert!(compare(&a, &img(1, 4, |_| 0.0), None).is_err());
        let mut no_b = b.clone();
        no_b.channels.pop();
        assert!(compare(&a, &no_b, None).is_err());
        assert!(compare(&a, &b, Some(&[true])).is_err());
    }

    #[test]
    fn noise_measure() {
        let flat = vec![0.5f32; 100];
        assert_eq!(local_noise(&flat, 10, 10), 0.0);
        let checker: Vec<f32> = (0..100)
            .map(|k| if (k % 10 + k / 10) % 2 == 0 { 0.4 } else { 0.6 })
            .collect();
        let n = local_noise(&checker, 10, 10);
        assert!((n - 0.2).abs() < 0.02, "{n}");
        assert!(local_noise(&[0.0; 100], 10, 10).is_nan());
    }
}
