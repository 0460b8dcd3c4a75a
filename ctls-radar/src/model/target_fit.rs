//! A target fitted alone, every bias held: the fits that starts, restarts
//! and the mirror rule are made of, on the exact model's rows, and the
//! target's pseudo-linear equations that need no start.

use nalgebra::{Matrix3, Matrix4, Vector3, Vector4};

use super::exact::{Exact, TargetAt, median};
use super::unknowns::Kind;
use crate::robust::Loss;

/// How the noise of one of a target's linear equations scales.
#[derive(Debug, Clone, Copy)]
enum EquationNoise {
    /// A range sum, with `u − δ`: σ_u times `2(u − δ − R)`.
    Range(f64),
    /// An angle: σ times `R`.
    Angle,
    /// An altitude or a prior: σ itself.
    Fixed,
}

/// One of a target's pseudo-linear equations with the biases held:
/// `aᵀ(x, y, z, R) = rhs`, from a row of variance `variance`.
#[derive(Debug, Clone, Copy)]
struct TargetEquation {
    a: Vector4<f64>,
    rhs: f64,
    variance: f64,
    noise: EquationNoise,
}

impl TargetEquation {
    /// The equation's noise σ at the range `big_r`.
    fn std_at(&self, big_r: f64) -> f64 {
        let sd = self.variance.sqrt();
        match self.noise {
            EquationNoise::Range(v) => (2.0 * (v - big_r)).abs().max(1e-3 * big_r) * sd,
            EquationNoise::Angle => big_r * sd,
            EquationNoise::Fixed => sd,
        }
    }
}

/// The variance (m²) of the row `z = z₀` that states a known height
/// among a target's linear equations: a millimetre, tight against range
/// rows whose noise is metres at these ranges, loose enough to keep the
/// normal equations well conditioned.
const KNOWN_HEIGHT_VARIANCE: f64 = 1e-6;

impl Exact<'_> {
    /// Target `p`'s robust cost `Σ ρ(res/σ)` at `r` with the biases of
    /// `x` (rows as in [`target_cost`](Self::target_cost)).
    pub fn target_robust_cost(&self, p: usize, r: &Vector3<f64>, x: &[f64], loss: Loss) -> f64 {
        self.target_rows(p)
            .iter()
            .filter(|s| !self.unknowns.own_angle_bias(p, s.kind))
            .map(|s| {
                let b = self.bias_of(p, s.kind).map_or(0.0, |i| x[i]);
                loss.rho(self.terms(s, r, b).residual / s.variance.sqrt())
            })
            .sum()
    }

    /// Target `p`'s position fitted alone under a robust loss, the biases
    /// of `x` held: IRLS rounds of [`fit_target`](Self::fit_target).
    /// Returns the position and its robust cost.
    pub fn fit_target_robust(
        &self,
        p: usize,
        start: Vector3<f64>,
        x: &[f64],
        loss: Loss,
    ) -> (Vector3<f64>, f64) {
        let mut r = start;
        let mut weights = vec![1.0; self.target_rows(p).len()];
        for _ in 0..6 {
            for (w, s) in weights.iter_mut().zip(self.target_rows(p)) {
                let b = self.bias_of(p, s.kind).map_or(0.0, |i| x[i]);
                *w = loss.weight(self.terms(s, &r, b).residual / s.variance.sqrt());
            }
            r = self.fit_target_weighted(p, r, x, 30, Some(&weights)).0;
        }
        (r, self.target_robust_cost(p, &r, x, loss))
    }

    /// Target `p`'s pseudo-linear equations with the biases of `x` held,
    /// which are then exactly linear in `(x, y, z, R)` (docs/radar.md §9):
    /// `2qᵀr − 2(u − δ)R = d² − (u − δ)²`, `z − R sin φ′ = 0`,
    /// `sin θ′ x − cos θ′ y = 0`, `z = a`, a prior's `r_k = k`; a height
    /// that is known (a 2D case, an exact altitude) is a row `z = z₀` of
    /// variance [`KNOWN_HEIGHT_VARIANCE`]. `None` for an exact reference.
    fn target_equations(&self, p: usize, x: &[f64]) -> Option<Vec<TargetEquation>> {
        let known_height = match self.unknowns.position_count(p) {
            3 => None,
            // On a surface, its height under the horizontal position of `x`.
            2 => Some(self.unknowns.position(p, x).z),
            _ => return None,
        };
        let mut out = Vec::new();
        if let Some(z) = known_height {
            out.push(TargetEquation {
                a: Vector4::new(0.0, 0.0, 1.0, 0.0),
                rhs: z,
                variance: KNOWN_HEIGHT_VARIANCE,
                noise: EquationNoise::Fixed,
            });
        }
        for s in self.target_rows(p) {
            if self.unknowns.own_angle_bias(p, s.kind) {
                continue;
            }
            let b = self.bias_of(p, s.kind).map_or(0.0, |i| x[i]);
            let (a, rhs, noise) = match s.kind {
                Kind::Range(m) => {
                    let (q, v) = (self.q[m], s.value - b);
                    (
                        Vector4::new(2.0 * q.x, 2.0 * q.y, 2.0 * q.z, -2.0 * v),
                        q.norm_squared() - v * v,
                        EquationNoise::Range(v),
                    )
                }
                Kind::Elevation => (
                    Vector4::new(0.0, 0.0, 1.0, -(s.value - b).sin()),
                    0.0,
                    EquationNoise::Angle,
                ),
                Kind::Azimuth => {
                    let (sn, cs) = (s.value - b).sin_cos();
                    (Vector4::new(sn, -cs, 0.0, 0.0), 0.0, EquationNoise::Angle)
                }
                Kind::Altitude => (
                    Vector4::new(0.0, 0.0, 1.0, 0.0),
                    self.altitude_as_z(s.value),
                    EquationNoise::Fixed,
                ),
                Kind::Prior(k) => {
                    let mut a = Vector4::zeros();
                    a[k] = 1.0;
                    (a, s.value, EquationNoise::Fixed)
                }
            };
            out.push(TargetEquation {
                a,
                rhs,
                variance: s.variance,
                noise,
            });
        }
        Some(out)
    }

    /// A robust start for target `p` alone, the biases of `x` held: IRLS
    /// under `loss` on its exactly linear equations
    /// ([`target_equations`](Self::target_equations); weights on their
    /// first-order whitened residuals) needs no start. `None` for an exact
    /// reference or with too few rows.
    pub fn linear_target_start(&self, p: usize, x: &[f64], loss: Loss) -> Option<Vector3<f64>> {
        let rows = self.target_equations(p, x)?;
        if rows.len() < 5 {
            return None;
        }
        let mut sol = Vector4::<f64>::zeros();
        let mut weights = vec![1.0; rows.len()];
        for round in 0..20 {
            // The first round unweighted; then each equation's σ at the
            // current range.
            let big_r = sol[3].abs().max(1.0);
            let (mut ata, mut atb) = (Matrix4::<f64>::zeros(), Vector4::<f64>::zeros());
            for (row, w) in rows.iter().zip(&weights) {
                let s = if round == 0 { 1.0 } else { row.std_at(big_r) };
                let wt = w / (s * s);
                ata += row.a * row.a.transpose() * wt;
                atb += row.a * (row.rhs * wt);
            }
            let next = ata.cholesky()?.solve(&atb);
            if !next.iter().all(|v| v.is_finite()) {
                return None;
            }
            sol = next;
            let big_r = sol[3].abs().max(1.0);
            let e: Vec<f64> = rows
                .iter()
                .map(|row| (row.a.dot(&sol) - row.rhs) / row.std_at(big_r))
                .collect();
            let mut abs: Vec<f64> = e.iter().map(|v| v.abs()).collect();
            let mad = (1.4826 * median(&mut abs).unwrap_or(0.0)).max(1.0);
            for (w, e) in weights.iter_mut().zip(&e) {
                *w = loss.weight(e / mad);
            }
        }
        Some(Vector3::new(sol[0], sol[1], sol[2]))
    }

    /// A start for target `p` alone, the biases of `x` held, that survives
    /// any number of bad range sums short of all but three: every minimal
    /// set of range sums (with the angle, altitude and prior rows) solves
    /// its exactly linear equations
    /// ([`target_equations`](Self::target_equations)); the position with
    /// the least robust cost over every row wins (RANSAC without the
    /// randomness: a target has at most a few hundred such sets). `None`
    /// for an exact reference or with too few rows.
    pub fn minimal_sets_start(&self, p: usize, x: &[f64], loss: Loss) -> Option<(Vector3<f64>, f64)> {
        let rows = self.target_equations(p, x)?;
        // Each equation weighted by its inverse variance: a range sum's
        // noise is 2(u − δ − R)σ_u ≈ (u − δ)σ_u, an angle's Rσ with R about
        // half the range sum.
        let scale = rows
            .iter()
            .filter_map(|r| match r.noise {
                EquationNoise::Range(v) => Some(0.5 * v),
                _ => None,
            })
            .fold(0.0, f64::max);
        let weight = |r: &TargetEquation| {
            let sd = r.variance.sqrt();
            match r.noise {
                EquationNoise::Range(v) => 1.0 / (v * sd).powi(2),
                EquationNoise::Angle => 1.0 / (scale * sd).powi(2),
                EquationNoise::Fixed => 1.0 / r.variance,
            }
        };
        let (ranges, others): (Vec<_>, Vec<_>) = rows
            .iter()
            .map(|r| (r.a, r.rhs, weight(r), matches!(r.noise, EquationNoise::Range(_))))
            .partition(|r| r.3);
        // Four range sums fix (x, y, z, R) alone, three with a known
        // height; fewer with the other rows where there are not more.
        let alone = if self.unknowns.position_count(p) == 2 {
            3
        } else {
            4
        };
        let k = if ranges.len() > alone {
            alone
        } else {
            alone.saturating_sub(others.len()).max(1)
        };
        if ranges.len() < k + 1 {
            return None;
        }
        let mut best: Option<(Vector3<f64>, f64)> = None;
        let mut pick: Vec<usize> = (0..k).collect();
        loop {
            let (mut ata, mut atb) = (Matrix4::<f64>::zeros(), Vector4::<f64>::zeros());
            for (a, rhs, w, _) in pick.iter().map(|&i| &ranges[i]).chain(&others) {
                ata += a * a.transpose() * *w;
                atb += a * (rhs * w);
            }
            if let Some(sol) = ata.cholesky().map(|c| c.solve(&atb)) {
                let r = Vector3::new(sol[0], sol[1], sol[2]);
                if r.iter().all(|v| v.is_finite()) {
                    let cost = self.target_robust_cost(p, &r, x, loss);
                    if cost.is_finite() && best.is_none_or(|b| cost < b.1) {
                        best = Some((r, cost));
                    }
                }
            }
            // The next k-subset in lexicographic order.
            let n = ranges.len();
            let Some(i) = (0..k).rev().find(|&i| pick[i] < n - k + i) else {
                break;
            };
            pick[i] += 1;
            for j in i + 1..k {
                pick[j] = pick[j - 1] + 1;
            }
        }
        best
    }

    /// Target `p`'s position fitted alone, the biases of `x` held, by a
    /// forward search over its rows: fit, set aside the worst row while
    /// one is beyond `gate` σ (keeping one more row than unknowns), fit
    /// again. Returns the position and its robust cost over every row.
    pub fn fit_target_search(
        &self,
        p: usize,
        start: Vector3<f64>,
        x: &[f64],
        gate: f64,
        loss: Loss,
    ) -> (Vector3<f64>, f64) {
        let rows = self.target_rows(p);
        let mut weights = vec![1.0; rows.len()];
        let mut active = rows
            .iter()
            .filter(|s| !self.unknowns.own_angle_bias(p, s.kind))
            .count();
        let mut r = start;
        loop {
            r = self.fit_target_weighted(p, r, x, 30, Some(&weights)).0;
            if active <= self.unknowns.position_count(p) + 1 {
                break;
            }
            let worst = rows
                .iter()
                .enumerate()
                .filter(|(j, s)| weights[*j] > 0.0 && !self.unknowns.own_angle_bias(p, s.kind))
                .map(|(j, s)| {
                    let b = self.bias_of(p, s.kind).map_or(0.0, |i| x[i]);
                    (j, (self.terms(s, &r, b).residual / s.variance.sqrt()).abs())
                })
                .max_by(|a, b| a.1.total_cmp(&b.1));
            match worst {
                Some((j, e)) if e > gate => {
                    weights[j] = 0.0;
                    active -= 1;
                }
                _ => break,
            }
        }
        (r, self.target_robust_cost(p, &r, x, loss))
    }

    /// Target `p`'s cost `Σ res²/σ²` at relative position `r` with the
    /// biases of `x`, over the rows that bear on its position (not those
    /// spent on its own angle biases).
    /// [`target_cost`](Self::target_cost), or `None` as soon as the sum
    /// passes `limit` (a candidate far up the cost is told in a row or
    /// two).
    pub fn target_cost_below(&self, p: usize, r: &Vector3<f64>, x: &[f64], limit: f64) -> Option<f64> {
        let big_r = r.norm();
        let mut sum = 0.0;
        for s in self.target_rows(p) {
            if self.unknowns.own_angle_bias(p, s.kind) {
                continue;
            }
            let b = self.bias_of(p, s.kind).map_or(0.0, |i| x[i]);
            let res = self.residual(s, r, big_r, b);
            sum += res * res / s.variance;
            if !(sum < limit) {
                return None;
            }
        }
        Some(sum)
    }

    pub fn target_cost(&self, p: usize, r: &Vector3<f64>, x: &[f64]) -> f64 {
        let big_r = r.norm();
        self.target_rows(p)
            .iter()
            .filter(|s| !self.unknowns.own_angle_bias(p, s.kind))
            .map(|s| {
                let b = self.bias_of(p, s.kind).map_or(0.0, |i| x[i]);
                let res = self.residual(s, r, big_r, b);
                res * res / s.variance
            })
            .sum()
    }

    /// Levenberg–Marquardt on target `p`'s position alone, every bias
    /// held at `x`: the rows spent on its own angle biases are left out.
    /// Returns the relative position and its cost.
    pub fn fit_target(
        &self,
        p: usize,
        start: Vector3<f64>,
        x: &[f64],
        iterations: usize,
    ) -> (Vector3<f64>, f64) {
        self.fit_target_weighted(p, start, x, iterations, None)
    }

    /// Target `p`'s cost with its rows weighted by `weights` (one per row
    /// of the target; `None`: 1).
    fn weighted_target_cost(&self, p: usize, r: &Vector3<f64>, x: &[f64], weights: Option<&[f64]>) -> f64 {
        self.target_rows(p)
            .iter()
            .enumerate()
            .filter(|(_, s)| !self.unknowns.own_angle_bias(p, s.kind))
            .map(|(j, s)| {
                let b = self.bias_of(p, s.kind).map_or(0.0, |i| x[i]);
                let res = self.terms(s, r, b).residual;
                weights.map_or(1.0, |w| w[j]) * res * res / s.variance
            })
            .sum()
    }

    /// [`fit_target`](Self::fit_target) with target `p`'s rows weighted.
    fn fit_target_weighted(
        &self,
        p: usize,
        start: Vector3<f64>,
        x: &[f64],
        iterations: usize,
        weights: Option<&[f64]>,
    ) -> (Vector3<f64>, f64) {
        let n = self.unknowns.position_count(p);
        if n == 0 {
            let r = self.unknowns.position(p, x);
            return (r, self.weighted_target_cost(p, &r, x, weights));
        }
        let (mut r, mut held) = self.unknowns.complete_at(p, start);
        let surface = self.unknowns.on_surface(p);
        let mut cost = self.weighted_target_cost(p, &r, x, weights);
        if !cost.is_finite() {
            return (r, f64::INFINITY);
        }
        let mut mu = 1e-3;
        for _ in 0..iterations {
            let (mut jtj, mut jtr) = (Matrix3::<f64>::zeros(), Vector3::<f64>::zeros());
            let at = match held {
                Some(sp) => TargetAt::at_surface(&r, sp),
                None => TargetAt::new(&r),
            };
            for (j, s) in self.target_rows(p).iter().enumerate() {
                if self.unknowns.own_angle_bias(p, s.kind) {
                    continue;
                }
                let b = self.bias_of(p, s.kind).map_or(0.0, |i| x[i]);
                let t = self.terms_at(s, &at, b);
                let g = Vector3::from(t.grad);
                let w = weights.map_or(1.0, |w| w[j]) / s.variance;
                jtj += g * g.transpose() * w;
                jtr += g * (t.residual * w);
            }
            if n == 2 {
                jtj[(2, 2)] = 1.0;
                jtj[(0, 2)] = 0.0;
                jtj[(2, 0)] = 0.0;
                jtj[(1, 2)] = 0.0;
                jtj[(2, 1)] = 0.0;
                jtr.z = 0.0;
            }
            let mut improved = false;
            while mu < 1e12 {
                let mut a = jtj;
                for k in 0..3 {
                    a[(k, k)] += mu * jtj[(k, k)].max(1e-300);
                }
                let Some(step) = a.cholesky().map(|c| c.solve(&(-jtr))) else {
                    mu *= 10.0;
                    continue;
                };
                let (trial, trial_held) = if surface {
                    self.unknowns.complete_at(p, r + step)
                } else {
                    (r + step, None)
                };
                let c = self.weighted_target_cost(p, &trial, x, weights);
                if c.is_finite() && c < cost {
                    let done = cost - c <= 1e-12 * (1.0 + cost) || step.norm() <= 1e-9 * (1.0 + r.norm());
                    (r, held) = (trial, trial_held);
                    cost = c;
                    mu = (mu * 0.3).max(1e-12);
                    improved = !done;
                    break;
                }
                mu *= 10.0;
            }
            if !improved {
                break;
            }
        }
        (r, cost)
    }
}
