//! Parser for derma's CSV data tables: `#` comment lines (source and units), one header line,
//! then one row per grid wavelength (`lambda_nm,col1,col2,...`).
use super::{lambda_nm, Spectrum, N_BINS};
use crate::error::{Error, Result};

/// A parsed table: column names (without `lambda_nm`) and one spectrum per column.
#[derive(Clone, Debug)]
pub struct Table {
    /// Column names, in file order, excluding the wavelength column.
    pub columns: Vec<String>,
    /// The values of each column on the 81-bin grid.
    pub data: Vec<Spectrum>,
}

impl Table {
    /// Parses `text` (named `name` in errors). Rows must cover exactly the 81-bin grid in order.
    pub fn parse(name: &str, text: &str) -> Result<Table> {
        let mut lines = text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim_start().starts_with('#') && !l.trim().is_empty());
        let (_, header) = lines
            .next()
            .ok_or_else(|| Error::data(name, "no header line"))?;
        let cols: Vec<String> = header.split(',').map(|s| s.trim().to_string()).collect();
        if cols.first().map(String::as_str) != Some("lambda_nm") || cols.len() < 2 {
            return Err(Error::data(
                name,
                format!("header must start with lambda_nm and name a column, got {header:?}"),
            ));
        }
        let ncol = cols.len() - 1;
        let mut data = vec![Spectrum::default(); ncol];
        let mut row = 0usize;
        for (lineno, line) in lines {
            if row >= N_BINS {
                return Err(Error::data(
                    name,
                    format!("line {}: more than {N_BINS} rows", lineno + 1),
                ));
            }
            let fields: Vec<&str> = line.split(',').map(str::trim).collect();
            if fields.len() != ncol + 1 {
                return Err(Error::data(
                    name,
                    format!(
                        "line {}: expected {} fields, found {}",
                        lineno + 1,
                        ncol + 1,
                        fields.len()
                    ),
                ));
            }
            let parse = |s: &str| -> Result<f64> {
                s.parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| {
                        Error::data(name, format!("line {}: bad number {s:?}", lineno + 1))
                    })
            };
            let lam = parse(fields[0])?;
            if (lam - lambda_nm(row)).abs() > 1e-9 {
                return Err(Error::data(
                    name,
                    format!(
                        "line {}: wavelength {lam} nm, expected {} nm",
                        lineno + 1,
                        lambda_nm(row)
                    ),
                ));
            }
            for c in 0..ncol {
                data[c][row] = parse(fields[c + 1])?;
            }
            row += 1;
        }
        if row != N_BINS {
            return Err(Error::data(
                name,
                format!("{row} rows, expected {N_BINS} (380..780 nm every 5 nm)"),
            ));
        }
        Ok(Table {
            columns: cols[1..].to_vec(),
            data,
        })
    }

    /// The column named `col`.
    pub fn column(&self, col: &str) -> Result<&Spectrum> {
        self.columns
            .iter()
            .position(|c| c == col)
            .map(|i| &self.data[i])
            .ok_or_else(|| Error::data(col, "no such column"))
    }
}

/// Parses an embedded table; the embedded data are checked by the test suite, so failure here
/// is a build defect.
pub(crate) fn embedded(name: &str, text: &str) -> Table {
    match Table::parse(name, text) {
        Ok(t) => t,
        Err(e) => panic!("embedded table is malformed (build defect): {e}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid_text(extra_row: bool, bad_lambda: bool) -> String {
        let mut s = String::from("# comment\nlambda_nm,a,b\n");
        for b in 0..N_BINS {
            let l = if bad_lambda && b == 3 {
                999.0
            } else {
                lambda_nm(b)
            };
            s += &format!("{l},{},{}\n", b, 2 * b);
        }
        if extra_row {
            s += "785,1,2\n";
        }
        s
    }

    #[test]
    fn parses_and_rejects() {
        let t = Table::parse("t", &grid_text(false, false)).unwrap();
        assert_eq!(t.columns, vec!["a", "b"]);
        assert_eq!(t.column("b").unwrap()[10], 20.0);
        assert!(Table::parse("t", &grid_text(true, false)).is_err());
        let e = Table::parse("t", &grid_text(false, true)).unwrap_err();
        assert!(e.to_string().contains("expected 395 nm"), "{e}");
        assert!(Table::parse("t", "lambda_nm,a\n380,x\n").is_err());
        assert!(Table::parse("t", "lambda_nm,a\n380,NaN\n").is_err());
        assert!(Table::parse("t", "").is_err());
    }
}
