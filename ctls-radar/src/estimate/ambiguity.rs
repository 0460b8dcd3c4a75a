//! The mirror ambiguity: a target whose mirror image across the sensors'
//! line fits its measurements almost as well as the estimate is not
//! determined by them at this noise level (docs/cli.md, "Near-ambiguity
//! is ambiguity"; derivation in docs/radar.md §8).
//!
//! With every transmitter on one line through the receiver the range sums
//! of a point and of its reflection are equal, and a free azimuth bias
//! absorbs the azimuth: the exact degeneracy [`crate::check_identifiable`]
//! rejects. A line straight to a few centimetres leaves the two images a
//! few hundredths of a unit of cost apart, and the estimator would pick
//! one by the noise. This module re-fits each target from its reflection
//! and measures how much worse that image fits.

use nalgebra::{Matrix2, Vector2};

use crate::geometry::{AzimuthBias, Geometry, Observations, Point, wrap_angle};
use crate::state::RadarState;

/// The 99.9 % point of χ² with one degree of freedom: a mirror image whose
/// cost exceeds the estimate's by less than this cannot be rejected.
pub const MIRROR_COST_THRESHOLD: f64 = 10.83;

/// The 99.9 % point of χ² with two degrees of freedom: an image closer to
/// the estimate than this, in the metric of the estimate's position
/// covariance, is the same answer (a target near the sensors' line, whose
/// reflection falls inside its own uncertainty), not an alternative.
const SAME_ANSWER: f64 = 13.82;

/// The line the mirror images are taken across: the total-least-squares
/// line through the receiver and the transmitters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MirrorAxis {
    /// A point of the line (the centroid of the sensors), input frame (m).
    pub point: Point,
    /// Its direction, counter-clockwise from +x (rad, in `(−π/2, π/2]`).
    pub bearing: f64,
}

impl MirrorAxis {
    /// The line of `geometry`'s sensors: through their centroid, along the
    /// principal axis of their scatter.
    pub fn of(geometry: &Geometry) -> Self {
        let n = (geometry.transmitters.len() + 1) as f64;
        let sensors = || std::iter::once(&geometry.receiver).chain(&geometry.transmitters);
        let point = sensors().fold(Point::zeros(), |a, q| a + q) / n;
        let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
        for q in sensors() {
            let d = q - point;
            sxx += d.x * d.x;
            sxy += d.x * d.y;
            syy += d.y * d.y;
        }
        let mut bearing = 0.5 * (2.0 * sxy).atan2(sxx - syy);
        if bearing <= -std::f64::consts::FRAC_PI_2 {
            bearing += std::f64::consts::PI;
        }
        Self { point, bearing }
    }

    /// The reflection of `x` across the line.
    pub fn reflect(&self, x: &Point) -> Point {
        let (s, c) = (2.0 * self.bearing).sin_cos();
        let d = x - self.point;
        self.point + Vector2::new(c * d.x + s * d.y, s * d.x - c * d.y)
    }
}

/// A target's other image: where its measurements fit almost as well.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct Ambiguity {
    /// The target.
    pub target: usize,
    /// The other image, input frame (m).
    pub position: Point,
    /// Its cost less the estimate's (≥ 0 once [`locate`](crate::locate)
    /// has put the better image first), in the exact-model cost
    /// `Σ (z − h)²/σ²` of this target's measurements with the shared biases
    /// held at the estimate and the target's own unknowns re-fitted.
    pub cost_increase: f64,
    /// The line across which it was reflected.
    pub axis: MirrorAxis,
}

impl Ambiguity {
    pub(crate) fn new(target: usize, position: Point, cost_increase: f64, axis: MirrorAxis) -> Self {
        Self {
            target,
            position,
            cost_increase,
            axis,
        }
    }
}

/// The cost increase of a reflection, re-fitted with the rest held (one
/// target) or not re-fitted with the biases fitted to it (all targets),
/// beyond which no refinement on every unknown is run from it. Empirical
/// (docs/radar.md §8): the reflections whose refinement found a second
/// image in 600 near-line draws were at most 58 up.
pub(crate) const REFLECTION_GATE: f64 = 1e3;

/// The cost increase of a target's bare reflection (no re-fit) beyond
/// which it is not re-fitted: a misfit of about 300σ per range sum, which
/// no second minimum near the reflection leaves.
const BARE_REFLECTION_GATE: f64 = 1e6;

/// Every target of `state` reflected across `axis`, with the biases that
/// fit those positions best given the positions (the range biases as mean
/// residuals per transmitter, the azimuth biases as the (mean) turn of
/// the azimuth): the start from which the mirrored configuration is
/// refined, and by its cost an upper bound on that configuration's.
pub(crate) fn mirrored_state(obs: &Observations, state: &RadarState, axis: &MirrorAxis) -> RadarState {
    let g = obs.geometry();
    let positions: Vec<Point> = state.positions.iter().map(|r| axis.reflect(r)).collect();
    let targets = obs.targets();
    let range_bias = if state.range_bias.is_empty() {
        Vec::new()
    } else {
        (0..obs.transmitter_count())
            .map(|m| {
                let sum: f64 = targets
                    .iter()
                    .zip(&positions)
                    .map(|(t, r)| t.bistatic_range[m] - g.bistatic_range(r, m))
                    .sum();
                sum / targets.len() as f64
            })
            .collect()
    };
    let turn = |p: usize| wrap_angle(targets[p].azimuth - g.azimuth(&positions[p]));
    let azimuth_bias = match obs.bias_model().azimuth {
        AzimuthBias::PerTarget => (0..targets.len()).map(turn).collect(),
        AzimuthBias::Common => {
            // The mean of the turns about the first, so that wrapping does
            // not split them.
            let first = turn(0);
            let mean = (0..targets.len())
                .map(|p| wrap_angle(turn(p) - first))
                .sum::<f64>()
                / targets.len() as f64;
            vec![wrap_angle(first + mean)]
        }
        AzimuthBias::None => Vec::new(),
    };
    RadarState {
        positions,
        azimuth_bias,
        range_bias,
    }
}

/// The exact-model cost `Σ (z − h)²/σ²` of `state`, evaluated directly
/// (for the gate, where building the model would cost more than the test).
pub(crate) fn direct_cost(obs: &Observations, state: &RadarState) -> f64 {
    let frame = obs.frame();
    let (inv_u, inv_theta) = (1.0 / frame.var_u, 1.0 / frame.var_theta);
    let mut cost = 0.0;
    for (p, r) in state.positions.iter().enumerate() {
        let s = r - frame.receiver;
        let rs = s.norm();
        for (m, (q, u)) in frame.q.iter().zip(frame.u(p)).enumerate() {
            let e = u - state.range_bias_of(m) - (s - q).norm() - rs;
            cost += e * e * inv_u;
        }
        let e = wrap_angle(frame.theta[p] - state.azimuth_bias_of(p) - s.y.atan2(s.x));
        cost += e * e * inv_theta;
    }
    cost
}

/// Whether the image `there` of target `p` is a different answer from
/// `here`: outside [`SAME_ANSWER`] in the metric of the position
/// covariance `covariance`, or of `information()` when there is none.
pub(crate) fn distinct(
    here: Point,
    there: Point,
    covariance: Option<Matrix2<f64>>,
    information: impl FnOnce() -> Matrix2<f64>,
) -> bool {
    let d = there - here;
    let metric = covariance
        .and_then(|c| c.try_inverse())
        .filter(|w| w.iter().all(|v| v.is_finite()))
        .unwrap_or_else(information);
    (d.transpose() * metric * d)[(0, 0)] > SAME_ANSWER
}

/// The targets of `state` whose mirror image fits within
/// [`MIRROR_COST_THRESHOLD`], each with the cost increase of that image
/// (negative when the mirror image fits better than the estimate).
///
/// For each target the image and the estimate are re-fitted on that
/// target's own equations — its range sums, and its azimuth unless the
/// azimuth bias is its own (per-target, or common with a single target),
/// which absorbs the azimuth at either image — with the range biases and a
/// shared azimuth bias held at the estimate. Holding them can only raise
/// the image's cost, so a flagged target is ambiguous whatever the shared
/// biases do; with very few targets the shared biases might let an image
/// fit that this test misses (docs/radar.md §8).
///
/// `position_covariance(p)` gives the estimate's 2×2 position covariance
/// when it has one: an image within χ²₂(99.9 %) = 13.82 of the estimate in its
/// metric is not an alternative.
pub fn mirror_images(
    obs: &Observations,
    state: &RadarState,
    position_covariance: impl Fn(usize) -> Option<Matrix2<f64>>,
) -> Vec<Ambiguity> {
    reflections(obs, state, position_covariance, MIRROR_COST_THRESHOLD)
}

/// [`mirror_images`] with the images whose cost increase, the rest held,
/// is below `limit`.
pub(crate) fn reflections(
    obs: &Observations,
    state: &RadarState,
    position_covariance: impl Fn(usize) -> Option<Matrix2<f64>>,
    limit: f64,
) -> Vec<Ambiguity> {
    let axis = MirrorAxis::of(obs.geometry());
    let frame = obs.frame();
    let range_bias = range_biases(obs, state);
    let mut found = Vec::new();
    for (p, r) in state.positions.iter().enumerate() {
        let fit = TargetFit::new(obs, state, &range_bias, p);
        let rx = frame.receiver;
        let (start_here, start_there) = (r - rx, axis.reflect(r) - rx);
        // Far up the cost, the reflection is not near a second minimum.
        let near = |s: Point| fit.cost(s);
        match (near(start_here), near(start_there)) {
            (Some(a), Some(b)) if b - a < BARE_REFLECTION_GATE => {}
            _ => continue,
        }
        let Some((here, cost_here)) = fit.refit(start_here) else {
            continue;
        };
        let Some((there, cost_there)) = fit.refit(start_there) else {
            continue;
        };
        let increase = cost_there - cost_here;
        if !(increase < limit) {
            continue;
        }
        if !distinct(here, there, position_covariance(p), || fit.information(here)) {
            continue;
        }
        found.push(Ambiguity::new(p, there + rx, increase, axis));
    }
    found
}

/// The exact-model equations of one target, everything but its position
/// held (receiver-relative coordinates).
struct TargetFit<'a> {
    q: &'a [Point],
    u: &'a [f64],
    range_bias: &'a [f64],
    /// The bias-corrected azimuth, when the azimuth row counts.
    azimuth: Option<f64>,
    inv_std_u: f64,
    inv_std_theta: f64,
}

/// Whether each target's azimuth bias is its own (per-target, or common
/// with a single target): it then absorbs the azimuth at either image.
pub(crate) fn own_azimuth_bias(obs: &Observations) -> bool {
    match obs.bias_model().azimuth {
        AzimuthBias::PerTarget => true,
        AzimuthBias::Common => obs.target_count() == 1,
        AzimuthBias::None => false,
    }
}

/// The `M` range biases of `state`, zeros where none are modelled.
fn range_biases(obs: &Observations, state: &RadarState) -> Vec<f64> {
    (0..obs.transmitter_count())
        .map(|m| state.range_bias_of(m))
        .collect()
}

/// The 2×2 information of target `p`'s position with every other unknown
/// of `state` held (zero at a sensor).
pub(crate) fn target_information(obs: &Observations, state: &RadarState, p: usize) -> Matrix2<f64> {
    let range_bias = range_biases(obs, state);
    let fit = TargetFit::new(obs, state, &range_bias, p);
    fit.information(state.positions[p] - obs.frame().receiver)
}

impl<'a> TargetFit<'a> {
    /// Target `p`'s equations in `obs` at the biases of `state`: its
    /// azimuth row only when the azimuth bias is not its own (per-target,
    /// or common with a single target), which would absorb the azimuth at
    /// either image.
    fn new(obs: &'a Observations, state: &RadarState, range_bias: &'a [f64], p: usize) -> Self {
        let frame = obs.frame();
        Self {
            q: &frame.q,
            u: frame.u(p),
            range_bias,
            azimuth: (!own_azimuth_bias(obs)).then(|| frame.theta[p] - state.azimuth_bias_of(p)),
            inv_std_u: 1.0 / frame.var_u.sqrt(),
            inv_std_theta: 1.0 / frame.var_theta.sqrt(),
        }
    }

    /// Whitened residuals and their gradients at `s`, summed into the
    /// cost, `JᵀJ` and `Jᵀr`; `None` at a sensor (a range's gradient is
    /// undefined there).
    fn normal_equations(&self, s: Point) -> Option<(f64, Matrix2<f64>, Vector2<f64>)> {
        let rs = s.norm();
        if !(rs > 0.0) {
            return None;
        }
        let (mut cost, mut jtj, mut jtr) = (0.0, Matrix2::zeros(), Vector2::zeros());
        let mut add = |r: f64, g: Vector2<f64>| {
            cost += r * r;
            jtj += g * g.transpose();
            jtr += g * r;
        };
        for ((q, u), b) in self.q.iter().zip(self.u).zip(self.range_bias) {
            let e = s - q;
            let re = e.norm();
            if !(re > 0.0) {
                return None;
            }
            let r = (u - b - re - rs) * self.inv_std_u;
            add(r, -(e / re + s / rs) * self.inv_std_u);
        }
        if let Some(theta) = self.azimuth {
            let r = wrap_angle(theta - s.y.atan2(s.x)) * self.inv_std_theta;
            add(r, -Vector2::new(-s.y, s.x) / (rs * rs) * self.inv_std_theta);
        }
        Some((cost, jtj, jtr))
    }

    /// The cost at `s` alone; `None` at a sensor.
    fn cost(&self, s: Point) -> Option<f64> {
        let rs = s.norm();
        let mut cost = 0.0;
        for ((q, u), b) in self.q.iter().zip(self.u).zip(self.range_bias) {
            let re = (s - q).norm();
            if !(re > 0.0 && rs > 0.0) {
                return None;
            }
            let r = (u - b - re - rs) * self.inv_std_u;
            cost += r * r;
        }
        if let Some(theta) = self.azimuth {
            let r = wrap_angle(theta - s.y.atan2(s.x)) * self.inv_std_theta;
            cost += r * r;
        }
        Some(cost)
    }

    /// `JᵀJ` at `s`: the information of the position with the rest held.
    fn information(&self, s: Point) -> Matrix2<f64> {
        self.normal_equations(s)
            .map_or_else(Matrix2::zeros, |(_, jtj, _)| jtj)
    }

    /// Levenberg–Marquardt from `s0` on this target's cost: the local
    /// minimum and its cost, or `None` when no finite cost is reached.
    fn refit(&self, s0: Point) -> Option<(Point, f64)> {
        let mut s = s0;
        let (mut cost, mut jtj, mut jtr) = self.normal_equations(s)?;
        let mut lambda = 1e-3 * jtj.trace().max(f64::MIN_POSITIVE);
        for _ in 0..200 {
            let mut a = jtj;
            a[(0, 0)] += lambda;
            a[(1, 1)] += lambda;
            let Some(step) = a.cholesky().map(|c| c.solve(&(-jtr))) else {
                lambda *= 10.0;
                continue;
            };
            let trial = s + step;
            match self.normal_equations(trial) {
                Some((c, j, g)) if c < cost => {
                    let small = step.norm() <= 1e-12 * (s.norm() + 1.0) || cost - c <= 1e-14 * cost;
                    (s, cost, jtj, jtr) = (trial, c, j, g);
                    lambda = (lambda * 0.1).max(f64::MIN_POSITIVE);
                    if small {
                        break;
                    }
                }
                _ => {
                    lambda *= 10.0;
                    if !lambda.is_finite() || step.norm() <= 1e-14 * (s.norm() + 1.0) {
                        break;
                    }
                }
            }
        }
        cost.is_finite().then_some((s, cost))
    }
}
