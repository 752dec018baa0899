//! The forward model tabulated for per-pixel fits. At bin b the path cache's reflectance depends
//! on the parameters only through two numbers, x = M·(μa,mel − μa,base)_b and
//! y = f·(blood(S) − μa,base)_b (see [`super::paths`]), and is smooth in both: a decaying sum of
//! exponentials. So each bin is tabulated once on a grid over the (x, y) the composition allows,
//! with the value and its exact derivatives ∂x, ∂y, ∂x∂y at the nodes, and evaluated by bicubic
//! Hermite interpolation: 16 products per bin instead of a sum over the bin's cells, with an
//! interpolation error measured against the cache (tests/fit.rs).
use super::absorption::{Absorption, Params};
use super::paths::{PathCache, Reflectance};
use super::solve::Forward;
use crate::spectrum::N_BINS;
use rayon::prelude::*;

/// Nodes along each of x and y.
pub const NODES: usize = 49;

/// One bin's grid: node positions and, per node, (F, ∂F/∂x, ∂F/∂y, ∂²F/∂x∂y) of the diffuse
/// reflectance, and its second moment for the standard error.
#[derive(Clone, Debug)]
struct BinTable {
    x: Vec<f64>,
    y: Vec<f64>,
    f: Vec<[f64; 4]>,
    /// Σ w₀²·e^{−2z} / n per node (the standard error is interpolated bilinearly).
    m2: Vec<f64>,
    specular: f64,
}

/// The tabulated forward model of one stack.
#[derive(Clone, Debug)]
pub struct Table {
    bins: Vec<BinTable>,
    photons: f64,
    /// Whether [`Forward::reflectance`] includes the first-surface (specular) share.
    pub with_specular: bool,
}

/// Node positions on `[lo, hi]`, denser at `lo` where the exponentials curve most.
fn nodes(lo: f64, hi: f64) -> Vec<f64> {
    let span = (hi - lo).max(1e-12);
    (0..NODES)
        .map(|i| {
            let u = i as f64 / (NODES - 1) as f64;
            lo + span * u * u
        })
        .collect()
}

/// The interval of `v` in `nodes` (nodes as made by [`nodes`]) and its local coordinate.
#[inline]
fn locate(nodes: &[f64], v: f64) -> (usize, f64) {
    let (lo, hi) = (nodes[0], nodes[NODES - 1]);
    let u = ((v - lo) / (hi - lo).max(1e-12)).clamp(0.0, 1.0).sqrt() * (NODES - 1) as f64;
    let mut i = (u as usize).min(NODES - 2);
    // The square root can land one interval off at a node; settle it on the node positions.
    while i > 0 && v < nodes[i] {
        i -= 1;
    }
    while i < NODES - 2 && v > nodes[i + 1] {
        i += 1;
    }
    let h = nodes[i + 1] - nodes[i];
    (i, ((v - nodes[i]) / h).clamp(0.0, 1.0))
}

/// Cubic Hermite basis on [0, 1] for an interval of length h: the weights of (f₀, f₁, h·f₀′,
/// h·f₁′ folded in) and of their derivatives with respect to the variable (not s).
#[inline]
fn hermite(s: f64, h: f64) -> ([f64; 4], [f64; 4]) {
    let (s2, s3) = (s * s, s * s * s);
    (
        [
            2.0 * s3 - 3.0 * s2 + 1.0,
            -2.0 * s3 + 3.0 * s2,
            h * (s3 - 2.0 * s2 + s),
            h * (s3 - s2),
        ],
        [
            (6.0 * s2 - 6.0 * s) / h,
            (-6.0 * s2 + 6.0 * s) / h,
            3.0 * s2 - 4.0 * s + 1.0,
            3.0 * s2 - 2.0 * s,
        ],
    )
}

/// The cache's bin `b` at (x, y): Σ over cells of the photons' mean exponential (F/n) with its
/// exact derivatives, and the second moment.
fn exact(cache: &PathCache, b: usize, x: f64, y: f64) -> ([f64; 4], f64) {
    let c = &cache.bins[b];
    let (mut f, mut fx, mut fy, mut fxy, mut m2) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for k in 0..c.w.len() {
        let (lm, lb) = (c.l_mel[k] as f64, c.l_blood[k] as f64);
        let [vm, cmb, vb] = c.cov[k].map(f64::from);
        let e = (-(x * lm + y * lb)).exp();
        let q = 1.0 + 0.5 * (x * x * vm + 2.0 * x * y * cmb + y * y * vb);
        let (qx, qy) = (x * vm + y * cmb, x * cmb + y * vb);
        let we = c.w[k] * e;
        f += we * q;
        fx += we * (qx - lm * q);
        fy += we * (qy - lb * q);
        fxy += we * (lm * lb * q - lm * qy - lb * qx + cmb);
        m2 += c.w2[k] * e * e;
    }
    let n = cache.photons as f64;
    ([f / n, fx / n, fy / n, fxy / n], m2 / n)
}

impl Table {
    /// Tabulates `cache` over every (x, y) the composition limits of `a` allow (bins in
    /// parallel, each node exact, so the table does not depend on the thread count).
    pub fn new(cache: &PathCache, a: &Absorption, with_specular: bool) -> Table {
        let bins = (0..N_BINS)
            .into_par_iter()
            .map(|b| {
                let xm = a.melanin_max * a.melanin[b];
                let (o, d) = (a.oxy[b], a.deoxy[b]);
                let x = nodes(xm.min(0.0), xm.max(0.0));
                let y = nodes(
                    a.blood_max * o.min(d).min(0.0),
                    a.blood_max * o.max(d).max(0.0),
                );
                let mut f = Vec::with_capacity(NODES * NODES);
                let mut m2 = Vec::with_capacity(NODES * NODES);
                for &yj in &y {
                    for &xi in &x {
                        let (v, s) = exact(cache, b, xi, yj);
                        f.push(v);
                        m2.push(s);
                    }
                }
                BinTable {
                    x,
                    y,
                    f,
                    m2,
                    specular: cache.bins[b].specular,
                }
            })
            .collect();
        Table {
            bins,
            photons: cache.photons as f64,
            with_specular,
        }
    }

    /// Bin `b` at (x, y): diffuse reflectance, ∂/∂x, ∂/∂y, and its standard error.
    #[inline]
    fn at(&self, b: usize, x: f64, y: f64) -> (f64, f64, f64, f64) {
        let t = &self.bins[b];
        let (i, s) = locate(&t.x, x);
        let (j, u) = locate(&t.y, y);
        let (hx, hy) = (t.x[i + 1] - t.x[i], t.y[j + 1] - t.y[j]);
        let (bx, dbx) = hermite(s, hx);
        let (by, dby) = hermite(u, hy);
        let node = |di: usize, dj: usize| &t.f[(j + dj) * NODES + i + di];
        let (mut f, mut fx, mut fy) = (0.0, 0.0, 0.0);
        for (dj, kj) in [(0, 0), (1, 1)] {
            for (di, ki) in [(0, 0), (1, 1)] {
                let v = node(di, dj);
                // Weights of F, ∂x F, ∂y F, ∂x∂y F at this corner.
                let (wx, wdx) = (bx[ki], bx[2 + ki]);
                let (wy, wdy) = (by[kj], by[2 + kj]);
                let (gx, gdx) = (dbx[ki], dbx[2 + ki]);
                let (gy, gdy) = (dby[kj], dby[2 + kj]);
                f += wx * wy * v[0] + wdx * wy * v[1] + wx * wdy * v[2] + wdx * wdy * v[3];
                fx += gx * wy * v[0] + gdx * wy * v[1] + gx * wdy * v[2] + gdx * wdy * v[3];
                fy += wx * gy * v[0] + wdx * gy * v[1] + wx * gdy * v[2] + wdx * gdy * v[3];
            }
        }
        let m = |di: usize, dj: usize| t.m2[(j + dj) * NODES + i + di];
        let m2 = (1.0 - u) * ((1.0 - s) * m(0, 0) + s * m(1, 0))
            + u * ((1.0 - s) * m(0, 1) + s * m(1, 1));
        let se = ((m2 - f * f).max(0.0) / self.photons).sqrt();
        (f, fx, fy, se)
    }
}

impl Forward for Table {
    fn reflectance(&self, a: &Absorption, b: usize, p: &Params) -> Reflectance {
        let x = p.melanin * a.melanin[b];
        let ex = a.blood_excess(b, p.saturation);
        let (f, fx, fy, se) = self.at(b, x, p.blood * ex);
        let spec = if self.with_specular {
            self.bins[b].specular
        } else {
            0.0
        };
        Reflectance {
            r: spec + f,
            se,
            grad: [
                a.melanin[b] * fx,
                ex * fy,
                p.blood * (a.oxy[b] - a.deoxy[b]) * fy,
                0.0,
                0.0,
            ],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hermite_reproduces_cubics_and_their_slopes() {
        // f(x) = x³ − 2x on [0.5, 2]: a cubic Hermite interpolant is exact.
        let (x0, x1) = (0.5, 2.0);
        let f = |x: f64| x * x * x - 2.0 * x;
        let df = |x: f64| 3.0 * x * x - 2.0;
        let h = x1 - x0;
        for s in [0.0, 0.25, 0.6, 1.0] {
            let (w, dw) = hermite(s, h);
            let v = w[0] * f(x0) + w[1] * f(x1) + w[2] * df(x0) + w[3] * df(x1);
            let d = dw[0] * f(x0) + dw[1] * f(x1) + dw[2] * df(x0) + dw[3] * df(x1);
            let x = x0 + s * h;
            assert!((v - f(x)).abs() < 1e-12, "{v} vs {}", f(x));
            assert!((d - df(x)).abs() < 1e-12, "{d} vs {}", df(x));
        }
    }

    #[test]
    fn nodes_are_located() {
        let n = nodes(-0.3, 2.0);
        for &v in &[-0.3, -0.29, 0.0, 0.5, n[7], n[7] + 1e-9, 1.999, 2.0] {
            let (i, s) = locate(&n, v);
            assert!(
                n[i] <= v + 1e-12 && v <= n[i + 1] + 1e-12,
                "{v} not in [{}, {}]",
                n[i],
                n[i + 1]
            );
            assert!((n[i] + s * (n[i + 1] - n[i]) - v).abs() < 1e-12);
        }
    }
}
