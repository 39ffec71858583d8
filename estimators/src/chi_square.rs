//! The chi-square distribution, for the measurement gate (3 degrees of freedom) and for the
//! consistency tests' NEES bands (many degrees of freedom).
//!
//! The CDF is the regularised lower incomplete gamma function `P(k/2, x/2)`, summed as its power
//! series with `ln Γ` of the half-integer `k/2 + 1` computed exactly; the quantile inverts it by
//! bisection. Both run once at configuration time, never per update.

/// `ln Γ(k/2 + 1)` for a whole number of degrees of freedom `k`.
fn ln_gamma_half_dof_plus_one(dof: u32) -> f64 {
    if dof.is_multiple_of(2) {
        (1..=dof / 2).map(|i| f64::from(i).ln()).sum()
    } else {
        // Γ(m + 3/2) = Γ(1/2) · Π_{i=0..m} (i + 1/2), with m = (k − 1)/2.
        0.5 * core::f64::consts::PI.ln()
            + (0..=(dof - 1) / 2)
                .map(|i| (f64::from(i) + 0.5).ln())
                .sum::<f64>()
    }
}

/// Probability that a chi-square variable with `dof` degrees of freedom is at most `x`.
/// Returns 0 for `x <= 0` or `dof == 0`.
pub fn chi_square_cdf(dof: u32, x: f64) -> f64 {
    if dof == 0 || x <= 0.0 || x.is_nan() {
        return 0.0;
    }
    if x.is_infinite() {
        return 1.0;
    }
    let a = 0.5 * f64::from(dof);
    let y = 0.5 * x;
    let mut term = 1.0;
    let mut sum = 1.0;
    let mut n = 1.0;
    while n < 100_000.0 {
        term *= y / (a + n);
        sum += term;
        if term < sum * 1e-17 {
            break;
        }
        n += 1.0;
    }
    let log_value = a * y.ln() - y - ln_gamma_half_dof_plus_one(dof) + sum.ln();
    log_value.exp().min(1.0)
}

/// The value a chi-square variable with `dof` degrees of freedom stays below with probability
/// `probability`. `None` unless `dof > 0` and `0 < probability < 1`.
pub fn chi_square_quantile(dof: u32, probability: f64) -> Option<f64> {
    if dof == 0 || !(probability > 0.0 && probability < 1.0) {
        return None;
    }
    let k = f64::from(dof);
    let mut hi = k + 10.0 * (2.0 * k).sqrt() + 20.0;
    while chi_square_cdf(dof, hi) < probability {
        hi *= 2.0;
    }
    let mut lo = 0.0;
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if chi_square_cdf(dof, mid) < probability {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Some(0.5 * (lo + hi))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_match_published_tables() {
        // Standard chi-square table values (e.g. NIST/SEMATECH e-Handbook, table 1.4.2.10).
        let cases = [
            (3, 0.95, 7.815),
            (3, 0.99, 11.345),
            (3, 0.995, 12.838),
            (6, 0.025, 1.237),
            (6, 0.975, 14.449),
            (1, 0.95, 3.841),
            (100, 0.975, 129.561),
            (100, 0.025, 74.222),
        ];
        for (dof, p, expect) in cases {
            let q = chi_square_quantile(dof, p).unwrap();
            assert!(
                (q - expect).abs() < 1e-3,
                "dof {dof} p {p}: {q} vs {expect}"
            );
        }
    }

    #[test]
    fn three_dof_cdf_matches_its_closed_form() {
        // F(x) = erf(sqrt(x/2)) - sqrt(2x/pi) exp(-x/2); at x = 3: 0.608375...
        assert!((chi_square_cdf(3, 3.0) - 0.608_374_823_7).abs() < 1e-9);
        assert_eq!(chi_square_cdf(3, 0.0), 0.0);
        assert_eq!(chi_square_quantile(3, 1.0), None);
        assert_eq!(chi_square_quantile(0, 0.5), None);
    }
}
