//! Exact sums of a pass range (PPM pass schedule), their file form and their merge.
//!
//! Under the pass schedule every pass is an independent estimate, so a render can be split into
//! pass ranges on different machines. Each pixel's per-pass estimate (81 bins, in units of
//! norm / photons per pass) is added in fixed point — an `i128` with 2⁻⁵⁶ resolution — so sums
//! are associative: adding the parts' sums gives bit for bit the sums one machine would have
//! made for the whole range, whatever the split and the order.
//!
//! A partial file is an OpenEXR image: R, G, B (f32, the part's own image, for a look), the sums
//! as four u32 words per bin (`derma.sum.BB.W`, least significant word first), the specular
//! spectrum as f64 bit halves (`derma.spec.BB.hi/lo`) and text attributes with the scene hash,
//! pass ranges, photon counts, normalisation, the scene's settings (JSON), the pass log, and an
//! FNV-1a checksum of all of them and of every sum and specular word, so no byte that decides a
//! merge or a resume can change unnoticed.
use crate::error::Error as DErr;
type DResult<T> = crate::error::Result<T>;
use crate::film::Film;
use crate::spectrum::N_BINS;
use std::path::Path;

/// Fixed-point scale of the sums: 2⁵⁶.
pub const SCALE: f64 = 72_057_594_037_927_936.0;
/// Largest per-pass, per-pixel value accepted (2⁴⁰ image units; beyond is an error, counted).
/// With at most 2²⁴ passes the sums stay below 2¹²⁰, far from the i128 limit.
pub const MAX_UNIT: f64 = 1_099_511_627_776.0;

/// Exact per-pixel, per-bin sums over one or more pass ranges.
#[derive(Clone, Debug, PartialEq)]
pub struct PassSums {
    /// Width [pixels].
    pub width: u32,
    /// Height [pixels].
    pub height: u32,
    /// Pass ranges summed, 0-based, `[first, end)`: non-empty, sorted and disjoint.
    pub ranges: Vec<[u32; 2]>,
    /// Photons emitted in those passes.
    pub emitted: u64,
    /// Photons stored in those passes.
    pub stored: u64,
    /// Per-pass pixel estimates refused (non-finite or absurd).
    pub rejected: u64,
    /// Fixed-point sums, row-major pixels × bins.
    pub sums: Vec<[i128; N_BINS]>,
}

impl PassSums {
    /// Empty sums.
    pub fn new(width: u32, height: u32) -> PassSums {
        PassSums {
            width,
            height,
            ranges: Vec::new(),
            emitted: 0,
            stored: 0,
            rejected: 0,
            sums: vec![[0; N_BINS]; width as usize * height as usize],
        }
    }

    /// Adds one pass's estimate `v` of one pixel to `acc`; false (and nothing added) if it is
    /// not finite or out of range.
    #[inline]
    pub fn add(acc: &mut [i128; N_BINS], v: &[f64; N_BINS]) -> bool {
        if !v.iter().all(|x| x.is_finite() && x.abs() < MAX_UNIT) {
            return false;
        }
        for (a, x) in acc.iter_mut().zip(v) {
            *a = a.wrapping_add((x * SCALE).round() as i128);
        }
        true
    }

    /// Records that pass `i` (0-based, after every pass already summed) was added, with the
    /// photons it emitted and stored.
    pub fn record_pass(&mut self, i: u32, emitted: u64, stored: u64) {
        match self.ranges.last_mut() {
            Some(r) if r[1] == i => r[1] += 1,
            _ => self.ranges.push([i, i + 1]),
        }
        self.emitted += emitted;
        self.stored += stored;
    }

    /// Passes summed.
    pub fn passes(&self) -> u32 {
        self.ranges.iter().map(|r| r[1] - r[0]).sum()
    }

    /// The ranges as users write them (1-based, inclusive): "1..8,17..24".
    pub fn ranges_label(&self) -> String {
        self.ranges
            .iter()
            .map(|r| format!("{}..{}", r[0] + 1, r[1]))
            .collect::<Vec<_>>()
            .join(",")
    }

    /// The image: specular × norm plus sums × photons per pass / photons emitted.
    pub fn image(&self, specular: &Film, norm: f64, photons_per_pass: u64) -> Film {
        let mut film = specular.clone();
        film.scale(norm);
        if self.emitted > 0 {
            let k = photons_per_pass as f64 / self.emitted as f64 / SCALE;
            for (i, s) in self.sums.iter().enumerate() {
                film.add_spectral(i, &s.map(|q| q as f64 * k));
            }
        }
        film.rejected += self.rejected;
        film
    }

    /// Adds `o` (disjoint passes of the same render).
    fn absorb(&mut self, o: &PassSums) {
        for (a, b) in self.sums.iter_mut().zip(&o.sums) {
            for (x, y) in a.iter_mut().zip(b) {
                *x = x.wrapping_add(*y);
            }
        }
        // Adjacent ranges read as one.
        let mut all: Vec<[u32; 2]> = self.ranges.iter().chain(&o.ranges).copied().collect();
        all.sort();
        self.ranges.clear();
        for r in all {
            match self.ranges.last_mut() {
                Some(l) if l[1] == r[0] => l[1] = r[1],
                _ => self.ranges.push(r),
            }
        }
        self.emitted += o.emitted;
        self.stored += o.stored;
        self.rejected += o.rejected;
    }
}

/// A partial render: its sums and what is needed to turn them into the image.
#[derive(Clone, Debug)]
pub struct Partial {
    /// The sums.
    pub sums: PassSums,
    /// Specular film (unscaled, spectral), the same for every part of a render.
    pub specular: Film,
    /// Hash of the scene and settings (except the pass count).
    pub scene_hash: u64,
    /// Stored photons per pass.
    pub photons_per_pass: u64,
    /// White-reference normalisation.
    pub norm: f64,
    /// The scene's settings (JSON).
    pub settings: String,
    /// The pass log of the passes summed (what a resumed part's log continues).
    pub log: Vec<crate::integrator::ppm::PassLog>,
    /// Fingerprint of the reference the log's RMSE was measured against (0: none).
    pub reference: u64,
}

impl Partial {
    /// The image of the passes summed.
    pub fn image(&self) -> Film {
        self.sums
            .image(&self.specular, self.norm, self.photons_per_pass)
    }
}

/// The keys of the `derma.partial` attribute (one text attribute, `key=value` per line, so the
/// file's bytes do not depend on a hash map's order).
const KEYS: [&str; 10] = [
    "version",
    "scene_hash",
    "ranges",
    "counts",
    "photons_per_pass",
    "norm_bits",
    "rejected",
    "settings",
    "log",
    "reference",
];
/// The key of the checksum, the attribute's last line.
const CHECKSUM: &str = "checksum";
const VERSION: &str = "2";
const ATTR: &str = "derma.partial";

/// Writes a partial file (atomically).
pub fn write(path: &Path, p: &Partial) -> DResult<()> {
    use exr::prelude::{AnyChannel, Encoding, FlatSamples};
    let s = &p.sums;
    let spec = p
        .specular
        .spectral
        .as_ref()
        .ok_or_else(|| DErr::image(path, "partial renders need a spectral specular film"))?;
    let mut channels = crate::output::rgb_channels(&p.image());
    let mut digest = crate::integrator::checkpoint::Fnv1a::default();
    let mut u32s = |name: String, v: Vec<u32>| {
        hash_words(&mut digest, &v);
        AnyChannel::new(name.as_str(), FlatSamples::U32(v))
    };
    for b in 0..N_BINS {
        for w in 0..4 {
            let v = s.sums.iter().map(|q| (q[b] >> (32 * w)) as u32).collect();
            channels.push(u32s(format!("derma.sum.{b:02}.{w}"), v));
        }
        for (half, shift) in [("hi", 32), ("lo", 0)] {
            let v = spec
                .iter()
                .map(|x| (x[b].to_bits() >> shift) as u32)
                .collect();
            channels.push(u32s(format!("derma.spec.{b:02}.{half}"), v));
        }
    }
    let values = [
        VERSION.to_string(),
        format!("{:016x}", p.scene_hash),
        s.ranges
            .iter()
            .map(|r| format!("{}-{}", r[0], r[1]))
            .collect::<Vec<_>>()
            .join(","),
        format!("{} {}", s.emitted, s.stored),
        p.photons_per_pass.to_string(),
        format!("{:016x}", p.norm.to_bits()),
        s.rejected.to_string(),
        p.settings.replace('\n', " "),
        crate::integrator::ppm::PassLog::records(&p.log),
        format!("{:016x}", p.reference),
    ];
    let mut body: String = KEYS
        .iter()
        .zip(values)
        .map(|(k, v)| format!("{k}={v}\n"))
        .collect();
    digest.update(body.as_bytes());
    body += &format!("{CHECKSUM}={:016x}\n", digest.finish());
    crate::output::write_exr_channels(
        path,
        (s.width, s.height),
        channels,
        &[(ATTR, &body)],
        Encoding::SMALL_LOSSLESS,
    )
}

/// Reads a partial file, checking that it is complete and consistent.
pub fn read(path: &Path) -> DResult<Partial> {
    use exr::prelude::{AttributeValue, FlatSamples, Text};
    let bad = |m: &str| {
        DErr::data(
            path.display().to_string(),
            format!("not a derma partial: {m}"),
        )
    };
    let layer = crate::output::read_exr_layer(path)?;
    let body = match layer.attributes.other.get(&Text::new_or_panic(ATTR)) {
        Some(AttributeValue::Text(t)) => t.to_string(),
        _ => return Err(bad(&format!("attribute {ATTR} missing"))),
    };
    let fields: Vec<(&str, &str)> = body.lines().filter_map(|l| l.split_once('=')).collect();
    let attr = |k: &str| -> DResult<String> {
        fields
            .iter()
            .find(|(key, _)| *key == k)
            .map(|(_, v)| v.to_string())
            .ok_or_else(|| bad(&format!("field {k} missing")))
    };
    match attr("version")?.as_str() {
        VERSION => {}
        "1" => {
            return Err(bad(
                "it has an older layout (version 1, whose settings and pass ranges no checksum covers); render the part again",
            ))
        }
        _ => return Err(bad("unknown partial version")),
    }
    let hex = |k: &str| -> DResult<u64> {
        u64::from_str_radix(&attr(k)?, 16).map_err(|_| bad(&format!("field {k} malformed")))
    };
    let num = |t: &str, k: &str| -> DResult<u64> {
        t.parse::<u64>()
            .map_err(|_| bad(&format!("field {k} malformed")))
    };
    let scene_hash = hex("scene_hash")?;
    let mut ranges = Vec::new();
    for r in attr("ranges")?.split(',').filter(|r| !r.is_empty()) {
        let (a, b) = r
            .split_once('-')
            .ok_or_else(|| bad("field ranges malformed"))?;
        let (a, b) = (num(a, "ranges")? as u32, num(b, "ranges")? as u32);
        if b <= a || ranges.last().is_some_and(|l: &[u32; 2]| l[1] > a) {
            return Err(bad(
                "field ranges is not a sorted list of disjoint, non-empty ranges",
            ));
        }
        ranges.push([a, b]);
    }
    let counts: Vec<u64> = attr("counts")?
        .split(' ')
        .map(|t| num(t, "counts"))
        .collect::<DResult<_>>()?;
    if counts.len() != 2 {
        return Err(bad("field counts malformed"));
    }
    let photons_per_pass = num(&attr("photons_per_pass")?, "photons_per_pass")?;
    let norm = f64::from_bits(hex("norm_bits")?);
    if !(norm.is_finite() && norm > 0.0) {
        return Err(bad("normalisation is not a positive number"));
    }
    let settings = attr("settings")?;
    let rejected = num(&attr("rejected")?, "rejected")?;
    let (w, h) = (layer.size.0 as u32, layer.size.1 as u32);
    let n = w as usize * h as usize;
    let chan = |name: &str| -> DResult<&Vec<u32>> {
        let c = layer
            .channel_data
            .list
            .iter()
            .find(|c| c.name.to_string() == name)
            .ok_or_else(|| bad(&format!("channel {name} missing")))?;
        match &c.sample_data {
            FlatSamples::U32(v) if v.len() == n => Ok(v),
            _ => Err(bad(&format!("channel {name} is not {n} u32 samples"))),
        }
    };
    let mut sums = vec![[0i128; N_BINS]; n];
    let mut spec = vec![[0.0f64; N_BINS]; n];
    let mut digest = crate::integrator::checkpoint::Fnv1a::default();
    for b in 0..N_BINS {
        for w in 0..4 {
            let v = chan(&format!("derma.sum.{b:02}.{w}"))?;
            hash_words(&mut digest, v);
            for (s, &x) in sums.iter_mut().zip(v) {
                s[b] |= ((x as u128) << (32 * w)) as i128;
            }
        }
        let hi = chan(&format!("derma.spec.{b:02}.hi"))?;
        hash_words(&mut digest, hi);
        let lo = chan(&format!("derma.spec.{b:02}.lo"))?;
        hash_words(&mut digest, lo);
        for (i, s) in spec.iter_mut().enumerate() {
            s[b] = f64::from_bits(((hi[i] as u64) << 32) | lo[i] as u64);
            if !s[b].is_finite() {
                return Err(bad("specular spectrum holds a non-finite value"));
            }
        }
    }
    let signed = body
        .rsplit_once(&format!("{CHECKSUM}="))
        .map(|(signed, _)| signed)
        .ok_or_else(|| bad(&format!("field {CHECKSUM} missing")))?;
    digest.update(signed.as_bytes());
    if hex(CHECKSUM)? != digest.finish() {
        return Err(bad(
            "checksum mismatch (its settings, counts, pass ranges or sums were changed or are corrupt)",
        ));
    }
    let log = crate::integrator::ppm::PassLog::from_records(&attr("log")?)
        .ok_or_else(|| bad("field log malformed"))?;
    let reference = hex("reference")?;
    let mut specular = Film::new_spectral(w, h);
    for (i, s) in spec.iter().enumerate() {
        specular.add_spectral(i, s);
    }
    Ok(Partial {
        sums: PassSums {
            width: w,
            height: h,
            ranges,
            emitted: counts[0],
            stored: counts[1],
            rejected,
            sums,
        },
        specular,
        scene_hash,
        photons_per_pass,
        norm,
        settings,
        log,
        reference,
    })
}

/// Adds 32-bit words to a checksum, least significant byte first.
fn hash_words(h: &mut crate::integrator::checkpoint::Fnv1a, words: &[u32]) {
    for w in words {
        h.update(&w.to_le_bytes());
    }
}

/// Merges the parts of one render (same scene, settings and image size; disjoint passes).
/// The names are for the errors.
pub fn merge(parts: Vec<(String, Partial)>) -> DResult<Partial> {
    let mut it = parts.into_iter();
    let (first_name, mut acc) = it
        .next()
        .ok_or_else(|| DErr::Invalid("merge: no partial files given".into()))?;
    for (name, p) in it {
        let clash =
            |what: &str| DErr::Invalid(format!("{name}: cannot merge with {first_name}: {what}"));
        if (p.sums.width, p.sums.height) != (acc.sums.width, acc.sums.height) {
            return Err(clash(&format!(
                "image size {}×{} differs from {}×{}",
                p.sums.width, p.sums.height, acc.sums.width, acc.sums.height
            )));
        }
        if p.scene_hash != acc.scene_hash
            || p.photons_per_pass != acc.photons_per_pass
            || p.norm.to_bits() != acc.norm.to_bits()
        {
            return Err(clash(
                "it was rendered from another scene or other settings",
            ));
        }
        if p.specular != acc.specular {
            return Err(clash("its eye pass differs (other seed or build)"));
        }
        for r in &p.sums.ranges {
            if let Some(o) = acc.sums.ranges.iter().find(|q| r[0] < q[1] && q[0] < r[1]) {
                return Err(clash(&format!(
                    "passes {}..{} overlap passes {}..{} already merged",
                    r[0] + 1,
                    r[1],
                    o[0] + 1,
                    o[1]
                )));
            }
        }
        acc.sums.absorb(&p.sums);
        acc.log.extend(p.log);
    }
    acc.log.sort_by_key(|r| r.pass);
    Ok(acc)
}
