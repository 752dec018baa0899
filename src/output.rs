//! Writing films and pictures: 8-bit sRGB PNG (`image`) and linear float EXR (`exr`).
//! Every file is written to a temporary name beside the target and renamed into place, so an
//! interrupted run never leaves a truncated image that looks complete.
use crate::error::{Error as DermaError, Result};
use crate::film::Film;
use crate::spectrum::cie;
use std::io::Cursor;
use std::path::Path;

/// Most bytes of a text input: a scene, a manifest, a layer stack.
pub const MAX_TEXT_INPUT: u64 = 16 << 20;

/// Most bytes of a geometry input: an OBJ mesh or a height map.
pub const MAX_GEOMETRY_INPUT: u64 = 2 << 30;

/// Most bytes of an image or state input: an EXR, a mask, a checkpoint.
pub const MAX_IMAGE_INPUT: u64 = 16 << 30;

/// Checks that `path` is a regular file of at most `max_bytes` (a `what`), so a device, a pipe,
/// a directory or an oversized file is refused before anything is read.
pub fn check_input(path: &Path, max_bytes: u64, what: &str) -> Result<()> {
    let meta = std::fs::metadata(path).map_err(|e| DermaError::io(path, e))?;
    if !meta.is_file() {
        return Err(DermaError::Invalid(format!(
            "{}: not a regular file (a {what} is read from a file)",
            path.display()
        )));
    }
    if meta.len() > max_bytes {
        return Err(DermaError::Invalid(format!(
            "{}: {} bytes, more than a {what} may have ({max_bytes})",
            path.display(),
            meta.len()
        )));
    }
    Ok(())
}

/// Reads an input file (a `what`) of at most `max_bytes`, after [`check_input`]; reading stops
/// past the limit even if the file grows.
pub fn read_input(path: &Path, max_bytes: u64, what: &str) -> Result<Vec<u8>> {
    use std::io::Read;
    check_input(path, max_bytes, what)?;
    let mut buf = Vec::new();
    std::fs::File::open(path)
        .and_then(|f| f.take(max_bytes + 1).read_to_end(&mut buf))
        .map_err(|e| DermaError::io(path, e))?;
    if buf.len() as u64 > max_bytes {
        return Err(DermaError::Invalid(format!(
            "{}: more than a {what} may have ({max_bytes} bytes)",
            path.display()
        )));
    }
    Ok(buf)
}

/// [`read_input`] of UTF-8 text.
pub fn read_input_text(path: &Path, max_bytes: u64, what: &str) -> Result<String> {
    String::from_utf8(read_input(path, max_bytes, what)?)
        .map_err(|_| DermaError::Invalid(format!("{}: not UTF-8 text (a {what})", path.display())))
}

/// Writes `bytes` to `path` atomically (temporary file in the same directory, then rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    if !dir.exists() {
        std::fs::create_dir_all(dir).map_err(|e| DermaError::io(dir, e))?;
    }
    let name = path
        .file_name()
        .ok_or_else(|| DermaError::Invalid(format!("{}: not a file path", path.display())))?;
    let tmp = dir.join(format!(
        ".{}.tmp{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    std::fs::write(&tmp, bytes).map_err(|e| DermaError::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        DermaError::io(path, e)
    })
}

/// Encodes linear RGB (1 = white) to 8-bit sRGB with an exposure multiplier; values are clamped.
pub fn to_srgb8(rgb: &[[f64; 3]], exposure: f64) -> Vec<u8> {
    rgb.iter()
        .flat_map(|p| {
            p.map(|c| {
                let v = cie::srgb_encode((c * exposure).clamp(0.0, 1.0));
                (v * 255.0 + 0.5).floor().clamp(0.0, 255.0) as u8
            })
        })
        .collect()
}

/// Encodes 8-bit RGB pixels (row-major, top row first) as PNG bytes (`what` labels errors).
pub fn png_bytes(what: &Path, width: u32, height: u32, rgb8: Vec<u8>) -> Result<Vec<u8>> {
    let img = image::RgbImage::from_raw(width, height, rgb8)
        .ok_or_else(|| DermaError::image(what, "pixel buffer does not match the image size"))?;
    let mut buf = Cursor::new(Vec::new());
    img.write_to(&mut buf, image::ImageFormat::Png)
        .map_err(|e| DermaError::image(what, e.to_string()))?;
    Ok(buf.into_inner())
}

/// Writes 8-bit RGB pixels (row-major, top row first) as PNG.
pub fn write_png_rgb8(path: &Path, width: u32, height: u32, rgb8: Vec<u8>) -> Result<()> {
    write_atomic(path, &png_bytes(path, width, height, rgb8)?)
}

/// The film as sRGB PNG bytes, as [`write_png`] writes them.
pub fn film_png_bytes(film: &Film, exposure: f64) -> Result<Vec<u8>> {
    let rgb8 = to_srgb8(&film.linear_srgb(), exposure);
    png_bytes(Path::new("image.png"), film.width, film.height, rgb8)
}

/// Writes the film as an sRGB PNG; `exposure` multiplies linear values before encoding.
pub fn write_png(path: &Path, film: &Film, exposure: f64) -> Result<()> {
    let rgb8 = to_srgb8(&film.linear_srgb(), exposure);
    write_png_rgb8(path, film.width, film.height, rgb8)
}

/// One EXR channel of samples.
pub type ExrChannel = exr::prelude::AnyChannel<exr::prelude::FlatSamples>;

/// An f32 channel.
pub fn f32_channel(name: &str, v: Vec<f32>) -> ExrChannel {
    exr::prelude::AnyChannel::new(name, exr::prelude::FlatSamples::F32(v))
}

/// The film's linear sRGB as channels R, G, B.
pub fn rgb_channels(film: &Film) -> Vec<ExrChannel> {
    let rgb = film.linear_srgb();
    ["R", "G", "B"]
        .iter()
        .enumerate()
        .map(|(c, n)| f32_channel(n, rgb.iter().map(|p| p[c] as f32).collect()))
        .collect()
}

/// Writes a one-layer EXR (atomically), byte for byte the same for the same pixels: blocks in
/// increasing order (the `exr` presets leave the order to the parallel compressor), and text
/// `attrs` at most one in the layer's and one in the image's attribute map (`exr` keeps each map
/// in a hash map, whose order would otherwise change from run to run).
pub fn write_exr_channels(
    path: &Path,
    size: (u32, u32),
    channels: Vec<ExrChannel>,
    attrs: &[(&str, &str)],
    encoding: exr::prelude::Encoding,
) -> Result<()> {
    write_atomic(path, &exr_bytes(path, size, channels, attrs, encoding)?)
}

/// The bytes [`write_exr_channels`] writes (`path` labels errors).
pub fn exr_bytes(
    path: &Path,
    (width, height): (u32, u32),
    channels: Vec<ExrChannel>,
    attrs: &[(&str, &str)],
    mut encoding: exr::prelude::Encoding,
) -> Result<Vec<u8>> {
    use exr::prelude::*;
    encoding.line_order = LineOrder::Increasing;
    if attrs.len() > 2 {
        return Err(DermaError::image(
            path,
            "at most two text attributes per file",
        ));
    }
    let size = (width as usize, height as usize);
    let text = |v: &str| {
        Text::new_or_none(v)
            .ok_or_else(|| DermaError::image(path, "an attribute is not representable in EXR text"))
    };
    let mut layer_attrs = LayerAttributes::named("derma");
    let mut image_attrs = ImageAttributes::new(IntegerBounds::new((0, 0), size));
    for (i, (k, v)) in attrs.iter().enumerate() {
        let map = if i == 0 {
            &mut layer_attrs.other
        } else {
            &mut image_attrs.other
        };
        map.insert(text(k)?, AttributeValue::Text(text(v)?));
    }
    let layer = Layer::new(
        size,
        layer_attrs,
        encoding,
        AnyChannels::sort(channels.into()),
    );
    let mut buf = Cursor::new(Vec::new());
    Image::new(image_attrs, layer)
        .write()
        .to_buffered(&mut buf)
        .map_err(|e| DermaError::image(path, e.to_string()))?;
    Ok(buf.into_inner())
}

/// The first valid layer of an EXR file, with all its channels and attributes.
pub fn read_exr_layer(
    path: &Path,
) -> Result<exr::prelude::Layer<exr::prelude::AnyChannels<exr::prelude::FlatSamples>>> {
    use exr::prelude::*;
    if !path.exists() {
        return Err(DermaError::image(path, "file not found"));
    }
    check_input(path, MAX_IMAGE_INPUT, "EXR image")?;
    let img = read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .first_valid_layer()
        .all_attributes()
        .from_file(path)
        .map_err(|e| DermaError::image(path, format!("cannot read EXR: {e}")))?;
    Ok(img.layer_data)
}

/// Writes the film as a linear float EXR with channels R, G, B (linear sRGB) and, if `with_xyz`,
/// X, Y, Z.
pub fn write_exr(path: &Path, film: &Film, with_xyz: bool) -> Result<()> {
    write_atomic(path, &film_exr_bytes(path, film, with_xyz)?)
}

/// The bytes [`write_exr`] writes (`path` labels errors).
pub fn film_exr_bytes(path: &Path, film: &Film, with_xyz: bool) -> Result<Vec<u8>> {
    let mut channels = rgb_channels(film);
    if with_xyz {
        for (c, n) in ["X", "Y", "Z"].iter().enumerate() {
            channels.push(f32_channel(
                n,
                film.xyz.iter().map(|p| p[c] as f32).collect(),
            ));
        }
    }
    exr_bytes(
        path,
        (film.width, film.height),
        channels,
        &[],
        exr::prelude::Encoding::FAST_LOSSLESS,
    )
}

/// The channel name of bin `b` in the OpenEXR spectral layout (Fichet, Pacanowski & Wilkie
/// 2021, "An OpenEXR layout for spectral images", JCGT 10(3)): emissive Stokes component 0, the
/// wavelength with a decimal comma, e.g. `S0.380,000000nm`.
pub fn spectral_channel_name(b: usize) -> String {
    let nm = crate::spectrum::lambda_nm(b);
    format!("S0.{}nm", format!("{nm:.6}").replace('.', ","))
}

/// Writes the film's per-pixel spectra as a spectral EXR (one f32 channel per 5 nm bin, named
/// after the OpenEXR spectral layout, with `spectralLayoutVersion` and `emissiveUnits`), plus
/// R, G, B for viewers that do not read spectra. The values are spectral radiance relative to
/// the white reference (Y = Σ S·ȳ·5 nm, 1 for a white diffuser under the scene's light).
pub fn write_spectral_exr(path: &Path, film: &Film) -> Result<()> {
    write_atomic(path, &spectral_exr_bytes(path, film)?)
}

/// The bytes [`write_spectral_exr`] writes (`path` labels errors).
pub fn spectral_exr_bytes(path: &Path, film: &Film) -> Result<Vec<u8>> {
    let spec = film.spectral.as_ref().ok_or_else(|| {
        DermaError::image(
            path,
            "the film kept no spectra (internal: render without spectral)",
        )
    })?;
    let mut channels = rgb_channels(film);
    for b in 0..crate::spectrum::N_BINS {
        channels.push(f32_channel(
            &spectral_channel_name(b),
            spec.iter().map(|p| p[b] as f32).collect(),
        ));
    }
    exr_bytes(
        path,
        (film.width, film.height),
        channels,
        &[
            ("emissiveUnits", "W.m^-2.sr^-1"),
            ("spectralLayoutVersion", "1.0"),
        ],
        exr::prelude::Encoding::FAST_LOSSLESS,
    )
}

/// A float image read back from an EXR: named channels of `width × height` samples.
#[derive(Clone, Debug)]
pub struct ExrImage {
    /// Width [pixels].
    pub width: u32,
    /// Height [pixels].
    pub height: u32,
    /// (name, samples) in the file's channel order.
    pub channels: Vec<(String, Vec<f32>)>,
}

impl ExrImage {
    /// The samples of channel `name`.
    pub fn channel(&self, name: &str) -> Option<&[f32]> {
        self.channels
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_slice())
    }
}

impl ExrImage {
    /// The film's linear sRGB and XYZ as channels R, G, B, X, Y, Z: what [`write_exr`] writes,
    /// without the file, for [`crate::compare`].
    pub fn from_film(film: &Film) -> ExrImage {
        let rgb = film.linear_srgb();
        let mut channels: Vec<(String, Vec<f32>)> = ["R", "G", "B"]
            .iter()
            .enumerate()
            .map(|(c, n)| (n.to_string(), rgb.iter().map(|p| p[c] as f32).collect()))
            .collect();
        for (c, n) in ["X", "Y", "Z"].iter().enumerate() {
            channels.push((
                n.to_string(),
                film.xyz.iter().map(|p| p[c] as f32).collect(),
            ));
        }
        ExrImage {
            width: film.width,
            height: film.height,
            channels,
        }
    }
}

/// Reads the first layer of an EXR file.
pub fn read_exr(path: &Path) -> Result<ExrImage> {
    let layer = read_exr_layer(path)?;
    let size = layer.size;
    let channels = layer
        .channel_data
        .list
        .iter()
        .map(|c| {
            let v: Vec<f32> = c.sample_data.values_as_f32().collect();
            (c.name.to_string(), v)
        })
        .collect();
    Ok(ExrImage {
        width: size.0 as u32,
        height: size.1 as u32,
        channels,
    })
}

/// Writes `film` as an sRGB PNG, a linear EXR (RGB + XYZ) and a spectral EXR, each where a path
/// is given; returns the paths written.
pub fn write_images(
    film: &Film,
    exposure: f64,
    png: Option<&Path>,
    exr: Option<&Path>,
    spectral: Option<&Path>,
) -> Result<Vec<String>> {
    let mut wrote = Vec::new();
    if let Some(p) = png {
        write_png(p, film, exposure)?;
        wrote.push(p.display().to_string());
    }
    if let Some(p) = exr {
        write_exr(p, film, true)?;
        wrote.push(p.display().to_string());
    }
    if let Some(p) = spectral {
        write_spectral_exr(p, film)?;
        wrote.push(p.display().to_string());
    }
    Ok(wrote)
}

/// Peak resident memory of this process [bytes] (Linux VmHWM), if known.
pub fn peak_rss() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exr_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let mut f = Film::new(7, 5);
        for i in 0..f.xyz.len() {
            let x = i as f64 * 0.137;
            f.add(i, [x, 0.5 * x + 0.01, 1.0 / (1.0 + x)]);
        }
        let p = dir.path().join("a.exr");
        write_exr(&p, &f, true).unwrap();
        let img = read_exr(&p).unwrap();
        assert_eq!((img.width, img.height), (7, 5));
        let rgb = f.linear_srgb();
        for (c, name) in ["X", "Y", "Z"].iter().enumerate() {
            let ch = img.channel(name).unwrap();
            for i in 0..f.xyz.len() {
                assert_eq!(ch[i], f.xyz[i][c] as f32);
            }
        }
        let r = img.channel("R").unwrap();
        assert_eq!(r[17], rgb[17][0] as f32);
        assert!(read_exr(&dir.path().join("missing.exr")).is_err());
        std::fs::write(dir.path().join("bad.exr"), b"not an exr").unwrap();
        assert!(read_exr(&dir.path().join("bad.exr")).is_err());
    }

    #[test]
    fn exr_bytes_depend_only_on_the_pixels() {
        // Many blocks, compressed in parallel: the file must not depend on which finishes first.
        let dir = tempfile::tempdir().unwrap();
        let mut f = Film::new(640, 480);
        for i in 0..f.xyz.len() {
            let x = (i as f64 * 0.7311).sin().abs();
            f.add(i, [x, 0.9 * x, 0.5 + x]);
        }
        let first = dir.path().join("first.exr");
        write_exr(&first, &f, true).unwrap();
        let want = std::fs::read(&first).unwrap();
        for k in 0..8 {
            let p = dir.path().join(format!("again{k}.exr"));
            write_exr(&p, &f, true).unwrap();
            assert!(std::fs::read(&p).unwrap() == want, "write {k} differs");
        }
    }

    #[test]
    fn png_writes_and_clamps() {
        let dir = tempfile::tempdir().unwrap();
        let mut f = Film::new(3, 2);
        f.add(0, cie::linear_srgb_to_xyz([1.0, 1.0, 1.0]));
        f.add(1, [5.0, 5.0, 5.0]);
        let p = dir.path().join("a.png");
        write_png(&p, &f, 1.0).unwrap();
        let img = image::open(&p).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (3, 2));
        assert_eq!(img.get_pixel(0, 0).0, [255, 255, 255]);
        assert_eq!(img.get_pixel(2, 0).0, [0, 0, 0]);
    }
}
