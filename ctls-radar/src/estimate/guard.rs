//! The goodness-of-fit guard: a cost far above the χ² of its degrees of
//! freedom is not a fit — the solve ended in another basin, or the model
//! does not hold (a transmitter elsewhere than stated, a noise level
//! understated) — and must not be reported as a clean estimate with a
//! tight covariance.
//!
//! With the ML weighting the minimum cost is about χ² with `N − L` degrees
//! of freedom when the model holds (docs/ctls-derivation.md). A cost above
//! the `1 − 10⁻⁶` quantile of that distribution happens once in a million
//! well-modelled cases: the estimator then searches further (other starts,
//! every target's mirror image) and, if the cost stays above, warns,
//! names the measurements that misfit most, and inflates the covariance
//! by `cost/dof` (the unit variance of weight of a least-squares fit whose
//! noise level is taken from its residuals).

use crate::robust::Loss;

/// The probability of a misfit warning on a case that fits its model: the
/// guard compares the cost with the χ² quantile at `1 − MISFIT_PROBABILITY`.
pub const MISFIT_PROBABILITY: f64 = 1e-6;

/// `ln Γ(a)` for `a > 0` (Lanczos, g = 7, n = 9: 15 digits).
fn ln_gamma(a: f64) -> f64 {
    const G: f64 = 7.0;
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if a < 0.5 {
        // Reflection.
        let pi = std::f64::consts::PI;
        return (pi / (pi * a).sin()).ln() - ln_gamma(1.0 - a);
    }
    let a = a - 1.0;
    let mut x = C[0];
    for (i, c) in C.iter().enumerate().skip(1) {
        x += c / (a + i as f64);
    }
    let t = a + G + 0.5;
    0.5 * (2.0 * std::f64::consts::PI).ln() + (a + 0.5) * t.ln() - t + x.ln()
}

/// The regularised upper incomplete gamma function `Q(a, x)`: a series
/// below `x = a + 1`, a continued fraction (modified Lentz) above.
fn upper_gamma(a: f64, x: f64) -> f64 {
    if !(x > 0.0) {
        return 1.0;
    }
    let front = (a * x.ln() - x - ln_gamma(a)).exp();
    if x < a + 1.0 {
        let (mut sum, mut term, mut n) = (1.0 / a, 1.0 / a, a);
        for _ in 0..1000 {
            n += 1.0;
            term *= x / n;
            sum += term;
            if term.abs() < sum.abs() * 1e-16 {
                break;
            }
        }
        return (1.0 - front * sum).max(0.0);
    }
    let tiny = 1e-300;
    let mut b = x + 1.0 - a;
    let mut c = 1.0 / tiny;
    let mut d = 1.0 / b;
    let mut h = d;
    for i in 1..1000 {
        let an = -(i as f64) * (i as f64 - a);
        b += 2.0;
        d = an * d + b;
        if d.abs() < tiny {
            d = tiny;
        }
        c = b + an / c;
        if c.abs() < tiny {
            c = tiny;
        }
        d = 1.0 / d;
        let delta = d * c;
        h *= delta;
        if (delta - 1.0).abs() < 1e-16 {
            break;
        }
    }
    front * h
}

/// The `1 − p` quantile of χ² with `dof` degrees of freedom: the `x` with
/// `P(χ²_dof > x) = p`, to a relative 1e-12 (bisection on the regularised
/// incomplete gamma function, bracketed from the Wilson–Hilferty
/// approximation). `0` for no degrees of freedom.
pub fn chi_square_quantile(dof: usize, p: f64) -> f64 {
    if dof == 0 || !(p > 0.0 && p < 1.0) {
        return 0.0;
    }
    let k = dof as f64;
    let tail = |x: f64| upper_gamma(0.5 * k, 0.5 * x);
    // Wilson–Hilferty from the normal quantile, then a bracket around it.
    let z = normal_upper_quantile(p);
    let h = 2.0 / (9.0 * k);
    let guess = (k * (1.0 - h + z * h.sqrt()).powi(3)).max(1e-3);
    let (mut lo, mut hi) = (0.5 * guess, 2.0 * guess);
    while tail(lo) < p {
        lo *= 0.5;
    }
    while tail(hi) > p {
        hi *= 2.0;
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if tail(mid) > p {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo <= 1e-12 * hi {
            break;
        }
    }
    0.5 * (lo + hi)
}

/// The upper-tail quantile of the standard normal (Acklam's rational
/// approximation, 1e-9 relative: a starting bracket only).
fn normal_upper_quantile(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    // The lower quantile of 1 − p is the upper quantile of p.
    let q = p.min(1.0 - p);
    let x = if q < 0.02425 {
        let t = (-2.0 * q.ln()).sqrt();
        (((((C[0] * t + C[1]) * t + C[2]) * t + C[3]) * t + C[4]) * t + C[5])
            / ((((D[0] * t + D[1]) * t + D[2]) * t + D[3]) * t + 1.0)
    } else {
        let t = q - 0.5;
        let r = t * t;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * t
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    };
    // `x` is the lower quantile of `q`, negative for small `q`.
    if p < 0.5 { -x } else { x }
}

/// The largest cost that is still a fit with `dof` degrees of freedom
/// (each thread remembers the quantiles it has computed: a batch has few
/// distinct degrees of freedom).
pub(crate) fn misfit_threshold(dof: usize) -> f64 {
    thread_local! {
        static KNOWN: std::cell::RefCell<Vec<(usize, f64)>> = const { std::cell::RefCell::new(Vec::new()) };
    }
    let dof = dof.max(1);
    KNOWN.with(|known| {
        if let Some(&(_, q)) = known.borrow().iter().find(|(d, _)| *d == dof) {
            return q;
        }
        let q = chi_square_quantile(dof, MISFIT_PROBABILITY);
        let mut known = known.borrow_mut();
        if known.len() >= 64 {
            known.clear();
        }
        known.push((dof, q));
        q
    })
}

/// Whether `cost` is beyond any plausible χ² draw with `dof` degrees of
/// freedom.
pub(crate) fn is_misfit(cost: f64, dof: usize) -> bool {
    !(cost <= misfit_threshold(dof))
}

/// What the cost is compared with, in the warning's words: the cost's χ²
/// quantile, or under a robust loss that of the rows it keeps.
pub(crate) fn reference_name(loss: Loss) -> &'static str {
    match loss {
        Loss::Linear => "the χ² quantile",
        Loss::Huber(_) | Loss::Cauchy(_) => {
            "the χ² quantile (under the robust loss: the squared cost of the rows within 5σ, on their count less \
             the unknowns)"
        }
    }
}

/// The warning for a misfit, naming the measurements that misfit most
/// (`whitened` is every row's whitened residual with its field name).
pub(crate) fn misfit_warning(
    cost: f64,
    dof: usize,
    loss: Loss,
    worst: &[(String, f64)],
    inflation: f64,
) -> String {
    let names: Vec<String> = worst
        .iter()
        .map(|(field, e)| format!("{field} misfit by {:.1}σ", e.abs()))
        .collect();
    format!(
        "the fit is poor: cost {cost:.4} on {dof} degrees of freedom is above {} {:.2} at probability \
         1 − 1e-6 (a measurement, a sensor position or a noise level is not what the case says); largest \
         misfits: {}; the covariance is inflated by cost/dof = {inflation:.3}",
        reference_name(loss),
        misfit_threshold(dof),
        names.join(", ")
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against published values: χ²₁(0.999) = 10.828, χ²₂(0.999) =
    /// 13.816, χ²₁₀(0.95) = 18.307, χ²₅₄(1 − 1e-6) from the same function
    /// checked by its own tail, and the mean of χ² with many degrees of
    /// freedom near the quantile's Wilson–Hilferty value.
    #[test]
    fn quantiles_match_tables() {
        let close = |a: f64, b: f64, tol: f64| (a - b).abs() <= tol * b;
        assert!(close(chi_square_quantile(1, 1e-3), 10.828, 1e-4));
        assert!(close(chi_square_quantile(2, 1e-3), 13.816, 1e-4));
        assert!(close(chi_square_quantile(3, 1e-3), 16.266, 1e-4));
        assert!(close(chi_square_quantile(10, 0.05), 18.307, 1e-4));
        assert!(close(chi_square_quantile(100, 0.01), 135.807, 1e-4));
        for dof in [1, 2, 5, 18, 54, 300, 5000] {
            let x = chi_square_quantile(dof, MISFIT_PROBABILITY);
            let tail = upper_gamma(0.5 * dof as f64, 0.5 * x);
            assert!(
                (tail / MISFIT_PROBABILITY - 1.0).abs() < 1e-8,
                "dof {dof}: {x} has tail {tail}"
            );
        }
    }

    #[test]
    fn the_gamma_function_is_right() {
        // Γ(5) = 24, Γ(1/2) = √π.
        assert!((ln_gamma(5.0) - 24f64.ln()).abs() < 1e-13);
        assert!((ln_gamma(0.5) - std::f64::consts::PI.sqrt().ln()).abs() < 1e-13);
        // Q(1, x) = e^{−x}.
        for x in [0.1, 1.0, 3.0, 30.0] {
            assert!((upper_gamma(1.0, x) / (-x).exp() - 1.0).abs() < 1e-12);
        }
    }
}
