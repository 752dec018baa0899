//! Writing films and pictures: 8-bit sRGB PNG (`image`) and linear float EXR (`exr`).
//! Every file is written to a temporary name beside the target and renamed into place, so an
//! interrupted run never leaves a truncated image that looks complete.
use crate::error::{Error as DermaError, Result};
use crate::film::Film;
use crate::spectrum::cie;
use std::io::Cursor;
use std::path::Path;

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

/// Writes 8-bit RGB pixels (row-major, top row first) as PNG.
pub fn write_png_rgb8(path: &Path, width: u32, height: u32, rgb8: Vec<u8>) -> Result<()> {
    let img = image::RgbImage::from_raw(width, height, rgb8)
        .ok_or_else(|| DermaError::image(path, "pixel buffer does not match the image size"))?;
    let mut buf = Cursor::new(Vec::new());
    img.write_to(&mut buf, image::ImageFormat::Png)
        .map_err(|e| DermaError::image(path, e.to_string()))?;
    write_atomic(path, buf.get_ref())
}

/// Writes the film as an sRGB PNG; `exposure` multiplies linear values before encoding.
pub fn write_png(path: &Path, film: &Film, exposure: f64) -> Result<()> {
    let rgb8 = to_srgb8(&film.linear_srgb(), exposure);
    write_png_rgb8(path, film.width, film.height, rgb8)
}

/// Writes the film as a linear float EXR with channels R, G, B (linear sRGB) and, if `with_xyz`,
/// X, Y, Z.
pub fn write_exr(path: &Path, film: &Film, with_xyz: bool) -> Result<()> {
    use exr::prelude::*;
    let rgb = film.linear_srgb();
    let chan = |name: &str, v: Vec<f32>| AnyChannel::new(name, FlatSamples::F32(v));
    let mut channels: Vec<AnyChannel<FlatSamples>> = (0..3)
        .map(|c| {
            chan(
                ["R", "G", "B"][c],
                rgb.iter().map(|p| p[c] as f32).collect(),
            )
        })
        .collect();
    if with_xyz {
        for c in 0..3 {
            channels.push(chan(
                ["X", "Y", "Z"][c],
                film.xyz.iter().map(|p| p[c] as f32).collect(),
            ));
        }
    }
    let layer = Layer::new(
        (film.width as usize, film.height as usize),
        LayerAttributes::named("derma"),
        Encoding::FAST_LOSSLESS,
        AnyChannels::sort(channels.into()),
    );
    let mut buf = Cursor::new(Vec::new());
    Image::from_layer(layer)
        .write()
        .to_buffered(&mut buf)
        .map_err(|e| DermaError::image(path, e.to_string()))?;
    write_atomic(path, buf.get_ref())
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
    use exr::prelude::*;
    let spec = film.spectral.as_ref().ok_or_else(|| {
        DermaError::image(
            path,
            "the film kept no spectra (internal: render without spectral)",
        )
    })?;
    let rgb = film.linear_srgb();
    let mut channels: Vec<AnyChannel<FlatSamples>> = (0..3)
        .map(|c| {
            AnyChannel::new(
                ["R", "G", "B"][c],
                FlatSamples::F32(rgb.iter().map(|p| p[c] as f32).collect()),
            )
        })
        .collect();
    for b in 0..crate::spectrum::N_BINS {
        channels.push(AnyChannel::new(
            spectral_channel_name(b).as_str(),
            FlatSamples::F32(spec.iter().map(|p| p[b] as f32).collect()),
        ));
    }
    // One custom attribute per attribute map: `exr` keeps them in hash maps, whose order would
    // otherwise change the file's bytes from run to run.
    let text = |v: &str| AttributeValue::Text(Text::new_or_panic(v));
    let mut attrs = LayerAttributes::named("derma");
    attrs
        .other
        .insert(Text::new_or_panic("emissiveUnits"), text("W.m^-2.sr^-1"));
    let mut image_attrs = ImageAttributes::new(IntegerBounds::new(
        (0, 0),
        (film.width as usize, film.height as usize),
    ));
    image_attrs
        .other
        .insert(Text::new_or_panic("spectralLayoutVersion"), text("1.0"));
    let layer = Layer::new(
        (film.width as usize, film.height as usize),
        attrs,
        Encoding::FAST_LOSSLESS,
        AnyChannels::sort(channels.into()),
    );
    let mut buf = Cursor::new(Vec::new());
    Image::new(image_attrs, layer)
        .write()
        .to_buffered(&mut buf)
        .map_err(|e| DermaError::image(path, e.to_string()))?;
    write_atomic(path, buf.get_ref())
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

/// Reads the first layer of an EXR file.
pub fn read_exr(path: &Path) -> Result<ExrImage> {
    use exr::prelude::*;
    if !path.exists() {
        return Err(DermaError::image(path, "file not found"));
    }
    let img = read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .first_valid_layer()
        .all_attributes()
        .from_file(path)
        .map_err(|e| DermaError::image(path, format!("cannot read EXR: {e}")))?;
    let layer = &img.layer_data;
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
