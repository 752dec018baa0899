//! Weighted least squares of a measured spectrum against the forward model: Levenberg–Marquardt
//! with the analytic Jacobian inside the composition's bounds, from a few starts; standard
//! errors and correlations from the Jacobian at the optimum.
use super::absorption::{Absorption, Params, BASAL_SHARE, N_PARAMS, SCATTERING};
use super::measured::Measured;
use super::paths::{PathCache, Reflectance};
use crate::error::{Error, Result};

/// A forward model: a bin's reflectance at some parameters, with its error and gradient.
pub trait Forward: Sync {
    /// Bin `b` at parameters `p`.
    fn reflectance(&self, a: &Absorption, b: usize, p: &Params) -> Reflectance;

    /// Bins `bins` at parameters `p`: what the solver asks for at each step (a model whose
    /// outputs share work, as colours share one spectrum, computes it once).
    fn reflectances(&self, a: &Absorption, bins: &[usize], p: &Params) -> Vec<Reflectance> {
        bins.iter().map(|&b| self.reflectance(a, b, p)).collect()
    }
}

impl Forward for PathCache {
    fn reflectance(&self, a: &Absorption, b: usize, p: &Params) -> Reflectance {
        PathCache::reflectance(self, a, b, p)
    }
}

/// Most iterations from one start.
pub const MAX_ITERATIONS: usize = 200;

/// The result of a fit.
#[derive(Clone, Debug)]
pub struct Fit {
    /// The best parameters.
    pub params: Params,
    /// Their standard errors (None where the data do not determine the parameter or it was
    /// held).
    pub se: [Option<f64>; N_PARAMS],
    /// Their correlations.
    pub corr: [[f64; N_PARAMS]; N_PARAMS],
    /// Which parameters ended on a bound.
    pub at_bound: [bool; N_PARAMS],
    /// Which parameters were fitted (the others held at their start).
    pub free: [bool; N_PARAMS],
    /// The model at the measured bins.
    pub model: Vec<f64>,
    /// The model's own Monte Carlo standard error there.
    pub model_se: Vec<f64>,
    /// Measured − model.
    pub residual: Vec<f64>,
    /// Root mean square of the residual (reflectance).
    pub rms: f64,
    /// χ² (with the measured standard deviations and the model's, or with unit weights).
    pub chi2: f64,
    /// Degrees of freedom (bins − parameters).
    pub dof: usize,
    /// Whether the best start converged.
    pub converged: bool,
    /// Iterations of the best start.
    pub iterations: usize,
    /// Forward evaluations over all starts.
    pub evaluations: usize,
}

impl Fit {
    /// χ² per degree of freedom.
    pub fn chi2_dof(&self) -> f64 {
        self.chi2 / self.dof.max(1) as f64
    }
}

/// Residuals (weighted), their Jacobian, and the model at `p`.
struct Eval {
    r: Vec<f64>,
    j: Vec<[f64; N_PARAMS]>,
    model: Vec<f64>,
    model_se: Vec<f64>,
    cost: f64,
}

fn evaluate<F: Forward>(cache: &F, a: &Absorption, m: &Measured, p: &Params) -> Eval {
    let n = m.bins.len();
    let mut e = Eval {
        r: Vec::with_capacity(n),
        j: Vec::with_capacity(n),
        model: Vec::with_capacity(n),
        model_se: Vec::with_capacity(n),
        cost: 0.0,
    };
    for (k, f) in cache.reflectances(a, &m.bins, p).into_iter().enumerate() {
        let sigma = match &m.sd {
            Some(sd) => (sd[k] * sd[k] + f.se * f.se).sqrt().max(1e-6),
            None => 1.0,
        };
        let r = (m.r[k] - f.r) / sigma;
        e.cost += r * r;
        e.r.push(r);
        e.j.push(f.grad.map(|g| -g / sigma));
        e.model.push(f.r);
        e.model_se.push(f.se);
    }
    e
}

/// Solves the N×N system `a·x = b` by Gaussian elimination with partial pivoting.
fn solve_n<const N: usize>(mut a: [[f64; N]; N], mut b: [f64; N]) -> Option<[f64; N]> {
    for c in 0..N {
        let piv = (c..N).max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))?;
        if a[piv][c].abs() < 1e-300 {
            return None;
        }
        a.swap(c, piv);
        b.swap(c, piv);
        for r in c + 1..N {
            let f = a[r][c] / a[c][c];
            for k in c..N {
                a[r][k] -= f * a[c][k];
            }
            b[r] -= f * b[c];
        }
    }
    let mut x = [0.0; N];
    for c in (0..N).rev() {
        let s: f64 = (c + 1..N).map(|k| a[c][k] * x[k]).sum();
        x[c] = (b[c] - s) / a[c][c];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

type Matrix = [[f64; N_PARAMS]; N_PARAMS];

fn normal_equations(e: &Eval) -> (Matrix, [f64; N_PARAMS]) {
    let mut a = [[0.0; N_PARAMS]; N_PARAMS];
    let mut g = [0.0; N_PARAMS];
    for (r, j) in e.r.iter().zip(&e.j) {
        for i in 0..N_PARAMS {
            g[i] += j[i] * r;
            for k in 0..N_PARAMS {
                a[i][k] += j[i] * j[k];
            }
        }
    }
    (a, g)
}

/// One Levenberg–Marquardt descent from `start`: (best point, its evaluation, converged,
/// iterations, evaluations).
fn descend<F: Forward>(
    cache: &F,
    a: &Absorption,
    m: &Measured,
    start: Params,
    free: [bool; N_PARAMS],
) -> (Params, Eval, bool, usize, usize) {
    let mut x = start.to_array();
    let mut e = evaluate(cache, a, m, &start);
    let mut evals = 1;
    let mut lambda = 1e-3;
    for it in 0..MAX_ITERATIONS {
        // The box at this point (the melanin's limit depends on the basal share).
        let (lo, hi) = a.bounds_at(&Params::from_array(x));
        let (jtj, g) = normal_equations(&e);
        // A gradient that vanishes (or points out of the box) at every free coordinate is a
        // stationary point of the bounded problem.
        let scale: [f64; N_PARAMS] = std::array::from_fn(|i| jtj[i][i].sqrt().max(1e-300));
        let projected = (0..N_PARAMS)
            .map(|i| {
                let gi = g[i];
                let blocked =
                    !free[i] || (x[i] <= lo[i] && gi > 0.0) || (x[i] >= hi[i] && gi < 0.0);
                if blocked {
                    0.0
                } else {
                    gi / scale[i]
                }
            })
            .fold(0.0f64, |s, v| s.max(v.abs()));
        if projected <= 1e-9 * e.cost.sqrt().max(1e-12) {
            return (Params::from_array(x), e, true, it, evals);
        }
        // Coordinates on a bound whose descent direction points out of the box are held
        // there for this step (an active set), so the step is a descent for the free ones.
        let active: [bool; N_PARAMS] = std::array::from_fn(|i| {
            !free[i] || (x[i] <= lo[i] && g[i] > 0.0) || (x[i] >= hi[i] && g[i] < 0.0)
        });
        let mut improved = false;
        for _ in 0..30 {
            let mut aa = jtj;
            let mut rhs = g;
            for i in 0..N_PARAMS {
                aa[i][i] += lambda * jtj[i][i].max(1e-30) + 1e-300;
                if active[i] {
                    for k in 0..N_PARAMS {
                        aa[i][k] = 0.0;
                        aa[k][i] = 0.0;
                    }
                    aa[i][i] = 1.0;
                    rhs[i] = 0.0;
                }
            }
            let Some(d) = solve_n(aa, rhs) else {
                lambda *= 10.0;
                continue;
            };
            // The step decreases Σr² for r = y − f: δ = (JᵀJ + λD)⁻¹ Jᵀ r with J = −∂f/∂θ
            // stored as ∂r/∂θ, so θ moves by −δ.
            let y = a.clamp(std::array::from_fn(|i| x[i] - d[i]));
            let ey = evaluate(cache, a, m, &Params::from_array(y));
            evals += 1;
            if ey.cost < e.cost {
                let small =
                    (0..N_PARAMS).all(|i| (y[i] - x[i]).abs() <= 1e-10 * (hi[i] + x[i].abs()));
                let rel = (e.cost - ey.cost) / e.cost.max(1e-300);
                x = y;
                e = ey;
                lambda = (lambda / 3.0).max(1e-12);
                improved = true;
                if small || rel < 1e-10 {
                    return (Params::from_array(x), e, true, it + 1, evals);
                }
                break;
            }
            lambda *= 4.0;
            if lambda > 1e16 {
                break;
            }
        }
        if !improved {
            // No step lowers the cost: a minimum to the solver's precision.
            return (Params::from_array(x), e, true, it + 1, evals);
        }
    }
    (Params::from_array(x), e, false, MAX_ITERATIONS, evals)
}

/// Refuses a spectrum with too few bins for `free` parameters (two degrees of freedom left).
pub fn check_fittable(m: &Measured, free: usize) -> Result<()> {
    let n = m.bins.len();
    let min = free + 2;
    if n < min {
        return Err(Error::Invalid(format!(
            "{}: {n} model bins measured; fitting {free} parameters needs at least {min}",
            m.source,
        )));
    }
    Ok(())
}

/// The starts of a single-spectrum fit (melanin, blood, saturation; each capped at half the
/// composition's limit).
pub const STARTS: [[f64; 3]; 4] = [
    [0.02, 0.006, 0.7],
    [0.10, 0.006, 0.7],
    [0.02, 0.03, 0.5],
    [0.005, 0.002, 0.9],
];

/// [`STARTS`] at each dermal scattering scale of `scattering` and basal share of `shares`.
fn starts(a: &Absorption, scattering: &[f64], shares: &[f64]) -> Vec<Params> {
    let mut out = Vec::new();
    for &k in scattering {
        for &share in shares {
            let (_, hi) = a.bounds_at(&Params {
                basal_share: share,
                ..a.params(0.0, 0.0, 0.0)
            });
            out.extend(STARTS.map(|[m, b, s]| Params {
                scattering: k,
                basal_share: share,
                ..a.params(m.min(0.5 * hi[0]), b.min(0.5 * hi[1]), s.min(0.5 * hi[2]))
            }));
        }
    }
    out
}

/// Fits the chromophores of `m` with the model `a` (its photons in `cache`, at the model's own
/// scattering) from [`STARTS`].
pub fn fit(cache: &PathCache, a: &Absorption, m: &Measured) -> Result<Fit> {
    fit_from(
        cache,
        a,
        m,
        &starts(a, &[1.0], &[a.basal_share.unwrap_or(0.0)]),
    )
}

/// Fits the chromophores of `m` and whatever else the grid `nodes` spans (the dermal
/// scattering scale, the basal share) from [`STARTS`] at scales 0.7, 1 and 1.4 and shares
/// 0.2 and 0.6 where those are free.
pub fn fit_nodes(nodes: &super::nodes::Nodes, a: &Absorption, m: &Measured) -> Result<Fit> {
    let free = nodes.free();
    check_fittable(m, free.iter().filter(|&&f| f).count())?;
    let own = [a.basal_share.unwrap_or(0.0)];
    let scales: &[f64] = if free[SCATTERING] {
        &[0.7, 1.0, 1.4]
    } else {
        &[1.0]
    };
    let shares: &[f64] = if free[BASAL_SHARE] { &[0.2, 0.6] } else { &own };
    fit_masked(nodes, a, m, &starts(a, scales, shares), free)
}

/// Fits the chromophores of `m` with the forward model `model` of `a` (the scattering held at
/// each start's), descending from each of `starts` and keeping the best.
pub fn fit_from<F: Forward>(
    model: &F,
    a: &Absorption,
    m: &Measured,
    starts: &[Params],
) -> Result<Fit> {
    check_fittable(m, super::absorption::CHROMOPHORES)?;
    fit_masked(model, a, m, starts, [true, true, true, false, false])
}

/// [`fit_from`] with only the parameters marked in `free` fitted (the others stay at their
/// start, with no standard error); `m` needs more values than free parameters.
pub fn fit_masked<F: Forward>(
    model: &F,
    a: &Absorption,
    m: &Measured,
    starts: &[Params],
    free: [bool; N_PARAMS],
) -> Result<Fit> {
    let n = m.bins.len();
    let n_free = free.iter().filter(|&&f| f).count();
    if n <= n_free {
        return Err(Error::Invalid(format!(
            "{}: {n} values for {n_free} free parameters",
            m.source
        )));
    }
    let mut best: Option<(Params, Eval, bool, usize)> = None;
    let mut evaluations = 0;
    for &s in starts {
        let s = Params::from_array(a.clamp(s.to_array()));
        let (p, e, conv, it, ev) = descend(model, a, m, s, free);
        evaluations += ev;
        if best.as_ref().map_or(true, |b| e.cost < b.1.cost) {
            best = Some((p, e, conv, it));
        }
    }
    let (params, e, converged, iterations) =
        best.ok_or_else(|| Error::Invalid("no start".into()))?;
    let dof = n - n_free;
    let weighted = m.sd.is_some();
    // Covariance (JᵀJ)⁻¹ over the free parameters, scaled by χ²/dof when the data give no
    // uncertainty (unit weights).
    let (mut jtj, _) = normal_equations(&e);
    for i in (0..N_PARAMS).filter(|&i| !free[i]) {
        for k in 0..N_PARAMS {
            jtj[i][k] = 0.0;
            jtj[k][i] = 0.0;
        }
        jtj[i][i] = 1.0;
    }
    let s2 = if weighted { 1.0 } else { e.cost / dof as f64 };
    let x = params.to_array();
    let (lo, hi) = a.bounds_at(&params);
    let at_bound: [bool; N_PARAMS] =
        std::array::from_fn(|i| free[i] && (x[i] <= lo[i] || x[i] >= hi[i]));
    let mut cov = [[f64::NAN; N_PARAMS]; N_PARAMS];
    for c in 0..N_PARAMS {
        let mut unit = [0.0; N_PARAMS];
        unit[c] = 1.0;
        if let Some(col) = solve_n(jtj, unit) {
            for r in 0..N_PARAMS {
                cov[r][c] = col[r] * s2;
            }
        }
    }
    let se: [Option<f64>; N_PARAMS] = std::array::from_fn(|i| {
        let v = cov[i][i];
        (free[i] && v.is_finite() && v > 0.0).then(|| v.sqrt())
    });
    let corr: Matrix = std::array::from_fn(|i| {
        std::array::from_fn(|k| match (se[i], se[k]) {
            (Some(a), Some(b)) => cov[i][k] / (a * b),
            _ => f64::NAN,
        })
    });
    let residual: Vec<f64> = m.r.iter().zip(&e.model).map(|(y, f)| y - f).collect();
    let rms = (residual.iter().map(|r| r * r).sum::<f64>() / n as f64).sqrt();
    Ok(Fit {
        params,
        se,
        corr,
        at_bound,
        free,
        model: e.model,
        model_se: e.model_se,
        residual,
        rms,
        chi2: e.cost,
        dof,
        converged,
        iterations,
        evaluations,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_a_small_system() {
        let a = [[4.0, 1.0, 0.5], [1.0, 3.0, 0.2], [0.5, 0.2, 2.0]];
        let x = solve_n(a, [1.0, 2.0, 3.0]).unwrap();
        for (i, row) in a.iter().enumerate() {
            let b: f64 = row.iter().zip(&x).map(|(a, x)| a * x).sum();
            assert!((b - [1.0, 2.0, 3.0][i]).abs() < 1e-12);
        }
        assert!(solve_n(
            [[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 0.0, 1.0]],
            [1.0; 3]
        )
        .is_none());
    }
}
