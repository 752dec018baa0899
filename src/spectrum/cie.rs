//! CIE 1931 2° colour matching, the D65 illuminant, and the XYZ → sRGB (IEC 61966-2-1) pipeline.
//!
//! Tables: `data/cie1931_2deg_cmf.csv` and `data/cie_d65.csv` (sources in their headers),
//! embedded at build time.
use super::table::embedded;
use super::{Spectrum, LAMBDA_STEP_NM, N_BINS};
use std::sync::OnceLock;

struct Tables {
    xbar: Spectrum,
    ybar: Spectrum,
    zbar: Spectrum,
    d65: Spectrum,
}

fn tables() -> &'static Tables {
    static T: OnceLock<Tables> = OnceLock::new();
    T.get_or_init(|| {
        let cmf = embedded(
            "data/cie1931_2deg_cmf.csv",
            include_str!("../../data/cie1931_2deg_cmf.csv"),
        );
        let d65 = embedded("data/cie_d65.csv", include_str!("../../data/cie_d65.csv"));
        Tables {
            xbar: cmf.data[0],
            ybar: cmf.data[1],
            zbar: cmf.data[2],
            d65: d65.data[0],
        }
    })
}

/// CIE 1931 x̄(λ) (dimensionless).
pub fn xbar() -> &'static Spectrum {
    &tables().xbar
}
/// CIE 1931 ȳ(λ) (dimensionless).
pub fn ybar() -> &'static Spectrum {
    &tables().ybar
}
/// CIE 1931 z̄(λ) (dimensionless).
pub fn zbar() -> &'static Spectrum {
    &tables().zbar
}
/// CIE D65 relative spectral power (100 at 560 nm).
pub fn d65() -> &'static Spectrum {
    &tables().d65
}

/// The colour-matching triple of bin `b`, times Δλ [nm]: what one bin contributes to XYZ per unit
/// of spectral quantity.
#[inline]
pub fn cmf_weight(b: usize) -> [f64; 3] {
    let t = tables();
    [
        t.xbar[b] * LAMBDA_STEP_NM,
        t.ybar[b] * LAMBDA_STEP_NM,
        t.zbar[b] * LAMBDA_STEP_NM,
    ]
}

/// XYZ = Σ S(λ) {x̄, ȳ, z̄}(λ) Δλ, with no normalisation (units of S times nm).
pub fn spectrum_to_xyz(s: &Spectrum) -> [f64; 3] {
    let mut xyz = [0.0; 3];
    for b in 0..N_BINS {
        let w = cmf_weight(b);
        for c in 0..3 {
            xyz[c] += s[b] * w[c];
        }
    }
    xyz
}

/// XYZ of a reflectance spectrum under `illuminant`, normalised so that a perfect white has Y = 1
/// (CIE 15: k = 1 / Σ E ȳ Δλ; the CIE's Y = 100 scale divided by 100).
pub fn reflectance_to_xyz(r: &Spectrum, illuminant: &Spectrum) -> [f64; 3] {
    let k = 1.0 / spectrum_to_xyz(illuminant)[1];
    let xyz = spectrum_to_xyz(&(*r * *illuminant));
    xyz.map(|v| v * k)
}

/// Chromaticity (x, y) of an XYZ triple.
pub fn chromaticity(xyz: [f64; 3]) -> (f64, f64) {
    let s = xyz[0] + xyz[1] + xyz[2];
    (xyz[0] / s, xyz[1] / s)
}

/// CIE 1976 L*a*b* of `xyz` against the reference white `white` (CIE 15:2004, §8.2.1).
pub fn xyz_to_lab(xyz: [f64; 3], white: [f64; 3]) -> [f64; 3] {
    let f = |t: f64| {
        let d: f64 = 6.0 / 29.0;
        if t > d * d * d {
            t.cbrt()
        } else {
            t / (3.0 * d * d) + 4.0 / 29.0
        }
    };
    let [fx, fy, fz] = [0, 1, 2].map(|c| f(xyz[c] / white[c]));
    [116.0 * fy - 16.0, 500.0 * (fx - fy), 200.0 * (fy - fz)]
}

/// ΔE*ab (CIE 1976) between two XYZ colours under the same reference white.
pub fn delta_e_ab(a: [f64; 3], b: [f64; 3], white: [f64; 3]) -> f64 {
    let (la, lb) = (xyz_to_lab(a, white), xyz_to_lab(b, white));
    (0..3).map(|c| (la[c] - lb[c]).powi(2)).sum::<f64>().sqrt()
}

/// XYZ of a perfect white under D65 on the 81-bin grid (Y = 1): the reference white of images,
/// which are scaled so that a white Lambertian reflector has Y = 1.
pub fn d65_white() -> [f64; 3] {
    reflectance_to_xyz(&Spectrum::constant(1.0), d65())
}

/// The spectrum of a white Lambertian reflector under D65 in the film's units (Y = 1): a
/// pixel's spectrum divided by it is its radiance factor π·L/E, comparable with a reflectance.
pub fn lambertian_white() -> [f64; N_BINS] {
    let d = d65();
    let y: f64 = (0..N_BINS).map(|b| d.0[b] * cmf_weight(b)[1]).sum();
    std::array::from_fn(|b| d.0[b] / y)
}

/// XYZ → linear sRGB (D65 white), IEC 61966-2-1.
pub const XYZ_TO_SRGB: [[f64; 3]; 3] = [
    [3.2406, -1.5372, -0.4986],
    [-0.9689, 1.8758, 0.0415],
    [0.0557, -0.2040, 1.0570],
];

/// Linear sRGB from XYZ (Y = 1 is diffuse white).
pub fn xyz_to_linear_srgb(xyz: [f64; 3]) -> [f64; 3] {
    let m = &XYZ_TO_SRGB;
    std::array::from_fn(|r| m[r][0] * xyz[0] + m[r][1] * xyz[1] + m[r][2] * xyz[2])
}

/// XYZ from linear sRGB: the exact inverse of [`XYZ_TO_SRGB`].
pub fn linear_srgb_to_xyz(rgb: [f64; 3]) -> [f64; 3] {
    let m = glam::DMat3::from_cols_array_2d(&XYZ_TO_SRGB).transpose();
    let v = m.inverse() * glam::DVec3::from_array(rgb);
    v.to_array()
}

/// sRGB transfer curve (encode), for c in [0, 1].
pub fn srgb_encode(c: f64) -> f64 {
    if c <= 0.0031308 {
        12.92 * c
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    }
}

/// Inverse of [`srgb_encode`].
pub fn srgb_decode(v: f64) -> f64 {
    if v <= 0.04045 {
        v / 12.92
    } else {
        ((v + 0.055) / 1.055).powf(2.4)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spectrum::{bin_of, lambda_nm};

    /// sRGB red under the standard D65 white: L*a*b* (53.24, 80.09, 67.20), the published
    /// value (e.g. Lindbloom's calculator); white itself is (100, 0, 0).
    #[test]
    fn lab_of_srgb_red() {
        let w = [0.95047, 1.0, 1.08883];
        let lab = xyz_to_lab([0.4124, 0.2126, 0.0193], w);
        for (g, e) in lab.iter().zip([53.24, 80.09, 67.20]) {
            assert!((g - e).abs() < 0.05, "{lab:?}");
        }
        let white = xyz_to_lab(w, w);
        assert!((white[0] - 100.0).abs() < 1e-9 && white[1].abs() < 1e-9 && white[2].abs() < 1e-9);
        assert!((delta_e_ab([0.4124, 0.2126, 0.0193], w, w) - 114.53).abs() < 0.1);
        let d = d65_white();
        assert!(
            (d[1] - 1.0).abs() < 1e-12
                && (d[0] - 0.9505).abs() < 2e-3
                && (d[2] - 1.089).abs() < 3e-3,
            "{d:?}"
        );
    }

    #[test]
    fn d65_white_point() {
        let (x, y) = chromaticity(spectrum_to_xyz(d65()));
        assert!(
            (x - 0.3127).abs() < 1e-3 && (y - 0.3290).abs() < 1e-3,
            "{x} {y}"
        );
    }

    #[test]
    fn ybar_peaks_at_555() {
        assert_eq!(lambda_nm(ybar().argmax()), 555.0);
        assert!((ybar()[bin_of(555.0).unwrap()] - 1.0).abs() < 1e-6);
        assert_eq!(d65()[bin_of(560.0).unwrap()], 100.0);
    }

    #[test]
    fn white_round_trips() {
        let xyz = linear_srgb_to_xyz([1.0, 1.0, 1.0]);
        let rgb = xyz_to_linear_srgb(xyz);
        for c in rgb {
            assert!((c - 1.0).abs() < 1e-12);
        }
        // A perfect white reflector under D65 is sRGB white (to the 4-digit matrix's precision).
        let w = xyz_to_linear_srgb(reflectance_to_xyz(&Spectrum::constant(1.0), d65()));
        for c in w {
            assert!((c - 1.0).abs() < 2e-3, "{w:?}");
        }
        for v in [0.0, 0.002, 0.2, 0.5, 1.0] {
            assert!((srgb_decode(srgb_encode(v)) - v).abs() < 1e-12);
        }
        assert!((srgb_encode(0.5) - 0.735357).abs() < 1e-5);
    }
}
