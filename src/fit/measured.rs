//! A measured reflectance spectrum read from CSV and resampled onto the model's bins.
use crate::error::{Error, Result};
use crate::spectrum::{lambda_nm, N_BINS};

/// Widest spacing between consecutive measured wavelengths [nm]; wider is a gap.
pub const MAX_GAP_NM: f64 = 20.0;

/// Largest reflectance (as a fraction) accepted: an integrating-sphere reflectance factor may
/// exceed 1 a little, never by half.
pub const MAX_REFLECTANCE: f64 = 1.5;

/// A measured spectrum on the model's bins.
#[derive(Clone, Debug, PartialEq)]
pub struct Measured {
    /// Where it came from (file and column).
    pub source: String,
    /// The model bins covered by the measurement.
    pub bins: Vec<usize>,
    /// Reflectance (fraction) at each bin.
    pub r: Vec<f64>,
    /// Its standard deviation at each bin, when the file gives one.
    pub sd: Option<Vec<f64>>,
    /// What reading it noticed (units, dropped wavelengths), one line each.
    pub notes: Vec<String>,
}

fn bad(source: &str, what: String) -> Error {
    Error::Invalid(format!("{source}: {what}"))
}

/// Which columns hold the reflectance and its standard deviation.
#[derive(Clone, Debug, Default)]
pub struct Columns {
    /// Reflectance column by header name (default: the second column).
    pub value: Option<String>,
    /// Standard-deviation column by header name (default: the third column when there is no
    /// `value` and the file has three; none otherwise).
    pub sd: Option<String>,
}

impl Measured {
    /// Parses CSV text: `#` lines are comments, an optional header row names the columns, the
    /// first column is the wavelength [nm]. Reflectance in percent is detected (largest value
    /// above [`MAX_REFLECTANCE`]) and said in `notes`.
    pub fn parse(source: &str, text: &str, cols: &Columns) -> Result<Measured> {
        let mut header: Option<Vec<String>> = None;
        let mut rows: Vec<(usize, Vec<f64>)> = Vec::new();
        for (i, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let fields: Vec<&str> = line.split(',').map(str::trim).collect();
            let nums: Option<Vec<f64>> = fields.iter().map(|f| f.parse::<f64>().ok()).collect();
            match nums {
                Some(v) => rows.push((i + 1, v)),
                None if header.is_none() && rows.is_empty() => {
                    header = Some(fields.iter().map(|s| s.to_string()).collect());
                }
                None => {
                    return Err(bad(
                        source,
                        format!("line {}: not a row of numbers: {line:.60}", i + 1),
                    ))
                }
            }
        }
        if rows.is_empty() {
            return Err(bad(source, "no data rows".into()));
        }
        let width = rows[0].1.len();
        let find = |name: &str| -> Result<usize> {
            let h = header.as_ref().ok_or_else(|| {
                bad(
                    source,
                    format!("column {name:?} asked for, but the file has no header"),
                )
            })?;
            h.iter().position(|c| c == name).ok_or_else(|| {
                bad(
                    source,
                    format!("no column {name:?} (columns: {})", h.join(", ")),
                )
            })
        };
        let vcol = match &cols.value {
            Some(n) => find(n)?,
            None => 1,
        };
        let scol = match (&cols.sd, &cols.value) {
            (Some(n), _) => Some(find(n)?),
            (None, None) if width == 3 => Some(2),
            _ => None,
        };
        if vcol == 0 || vcol >= width || scol.is_some_and(|c| c == 0 || c >= width) {
            return Err(bad(
                source,
                format!("needs a wavelength column and a reflectance column ({width} columns)"),
            ));
        }
        let name = |c: usize| {
            header
                .as_ref()
                .and_then(|h| h.get(c).cloned())
                .unwrap_or_else(|| format!("column {}", c + 1))
        };
        let mut lam = Vec::new();
        let mut val = Vec::new();
        let mut sd = Vec::new();
        for (line, v) in &rows {
            if v.len() != width {
                return Err(bad(
                    source,
                    format!("line {line}: {} fields, the first row has {width}", v.len()),
                ));
            }
            for (c, x) in v.iter().enumerate() {
                if !x.is_finite() {
                    return Err(bad(source, format!("line {line}: {} is {x}", name(c))));
                }
            }
            lam.push(v[0]);
            val.push(v[vcol]);
            if let Some(c) = scol {
                sd.push(v[c]);
            }
        }
        for k in 1..lam.len() {
            if lam[k] <= lam[k - 1] {
                return Err(bad(
                    source,
                    format!(
                        "wavelengths must increase: {} nm follows {} nm",
                        lam[k],
                        lam[k - 1]
                    ),
                ));
            }
        }
        let mut notes = Vec::new();
        let max = val.iter().fold(f64::NEG_INFINITY, |a, &b| a.max(b));
        let scale = if max > MAX_REFLECTANCE {
            notes.push(format!(
                "{}: reflectance read as percent (largest value {max})",
                name(vcol)
            ));
            0.01
        } else {
            1.0
        };
        for (k, v) in val.iter_mut().enumerate() {
            *v *= scale;
            if !(0.0..=MAX_REFLECTANCE).contains(v) {
                return Err(bad(
                    source,
                    format!(
                        "reflectance {} at {} nm is outside [0, {MAX_REFLECTANCE}]{}",
                        *v / scale,
                        lam[k],
                        if scale < 1.0 { " percent/100" } else { "" }
                    ),
                ));
            }
        }
        for (k, s) in sd.iter_mut().enumerate() {
            *s *= scale;
            if *s < 0.0 {
                return Err(bad(
                    source,
                    format!("standard deviation {s} at {} nm is negative", lam[k]),
                ));
            }
        }
        let (lo, hi) = (lambda_nm(0), lambda_nm(N_BINS - 1));
        let dropped = lam
            .iter()
            .filter(|&&l| l < lo - 1e-9 || l > hi + 1e-9)
            .count();
        if dropped > 0 {
            notes.push(format!(
                "{dropped} wavelengths outside {lo}–{hi} nm are not used"
            ));
        }
        // Resample by linear interpolation at every model bin the data span.
        let mut bins = Vec::new();
        let mut r = Vec::new();
        let mut s_out = Vec::new();
        for b in 0..N_BINS {
            let l = lambda_nm(b);
            let Some(k) = lam.iter().position(|&x| x >= l - 1e-9) else {
                continue;
            };
            let (k0, k1) = if (lam[k] - l).abs() <= 1e-9 || k == 0 {
                (k, k)
            } else {
                (k - 1, k)
            };
            if k0 == k1 && (lam[k0] - l).abs() > 1e-9 {
                continue;
            }
            if lam[k1] - lam[k0] > MAX_GAP_NM {
                return Err(bad(
                    source,
                    format!(
                        "a gap from {} to {} nm (wider than {MAX_GAP_NM} nm)",
                        lam[k0], lam[k1]
                    ),
                ));
            }
            let t = if k1 == k0 {
                0.0
            } else {
                (l - lam[k0]) / (lam[k1] - lam[k0])
            };
            bins.push(b);
            r.push(val[k0] + t * (val[k1] - val[k0]));
            if scol.is_some() {
                s_out.push(sd[k0] + t * (sd[k1] - sd[k0]));
            }
        }
        if bins.is_empty() {
            return Err(bad(
                source,
                format!("no measured wavelength inside {lo}–{hi} nm"),
            ));
        }
        Ok(Measured {
            source: format!("{source} ({})", name(vcol)),
            bins,
            r,
            sd: scol.map(|_| s_out),
            notes,
        })
    }

    /// Reads a CSV file (size-limited, as every input).
    pub fn read(path: &std::path::Path, cols: &Columns) -> Result<Measured> {
        let text = crate::output::read_input_text(
            path,
            crate::output::MAX_TEXT_INPUT,
            "reflectance spectrum",
        )?;
        Measured::parse(&path.display().to_string(), &text, cols)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Measured> {
        Measured::parse("t.csv", text, &Columns::default())
    }

    #[test]
    fn resamples_and_detects_percent() {
        let m = parse("nm,R\n380,40\n390,50\n400,60\n").unwrap();
        assert_eq!(m.bins, vec![0, 1, 2, 3, 4]);
        let want = [0.40, 0.45, 0.50, 0.55, 0.60];
        for (a, b) in m.r.iter().zip(want) {
            assert!((a - b).abs() < 1e-12);
        }
        assert!(m.notes[0].contains("percent"));
        assert!(m.sd.is_none());
        let m = parse("# c\n370,0.3,0.01\n385,0.3,0.02\n").unwrap();
        assert_eq!(m.bins, vec![0, 1]);
        assert!((m.sd.as_ref().unwrap()[0] - 0.01 * 10.0 / 15.0 - 0.01).abs() < 1e-12);
    }

    #[test]
    fn refuses_bad_spectra() {
        for (text, want) in [
            ("", "no data rows"),
            ("nm,R\n", "no data rows"),
            ("400,0.3\n400,0.4\n", "must increase"),
            ("400,0.3\n390,0.4\n", "must increase"),
            ("400,NaN\n405,0.4\n", "is NaN"),
            ("400,0.3\n405,-0.1\n", "outside"),
            ("400,0.3\n405,170\n", "outside"),
            ("400,0.3\n450,0.4\n", "gap"),
            ("800,0.3\n900,0.4\n", "no measured wavelength"),
            ("400,0.3\n405,x\n", "not a row of numbers"),
            ("400,0.3,0.1\n405,0.4\n", "fields"),
        ] {
            let e = parse(text).unwrap_err().to_string();
            assert!(e.contains(want), "{text:?}: {e}");
        }
        let e = Measured::parse(
            "t.csv",
            "nm,a\n400,0.3\n",
            &Columns {
                value: Some("b".into()),
                sd: None,
            },
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("no column \"b\""), "{e}");
    }
}
