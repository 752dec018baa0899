use super::stratum_sample;

/// Over the ray's uniform offset, a point at δ standing for w estimates ∫₀ʰ T·L dt exactly
/// in expectation whatever the bin's extinction (here ≠ the placing one), and with no
/// variance when the extinction is the placing one and L is constant.
#[test]
fn stratum_points_are_unbiased_and_follow_the_transmittance() {
    let h = 0.08;
    for (sigma_ref, sigma_bin) in [(0.0, 5.0), (8.0, 8.0), (8.0, 30.0), (30.0, 2.0), (1e4, 1e4)] {
        let l = |t: f64| 1.0 + 20.0 * t;
        let want = {
            let n = 200_000;
            (0..n)
                .map(|i| {
                    let t = (i as f64 + 0.5) * h / n as f64;
                    (-sigma_bin * t).exp() * l(t) * h / n as f64
                })
                .sum::<f64>()
        };
        let n = 200_000;
        let (mut sum, mut lo, mut hi) = (0.0, f64::INFINITY, 0.0f64);
        for i in 0..n {
            let u = (i as f64 + 0.5) / n as f64;
            let (delta, w) = stratum_sample(u, sigma_ref, h);
            assert!((0.0..=h).contains(&delta) && w.is_finite() && w > 0.0);
            let x = (-sigma_bin * delta).exp() * w;
            sum += x * l(delta) / n as f64;
            (lo, hi) = (lo.min(x), hi.max(x));
        }
        assert!(
            (sum - want).abs() < 1e-6 * want.max(1e-12) + 1e-12,
            "σ {sigma_ref}/{sigma_bin}: {sum} vs {want}"
        );
        if sigma_ref == sigma_bin {
            assert!(hi / lo - 1.0 < 1e-9, "T/pdf varies: {lo} – {hi}");
        }
    }
}
