//! The receiver, the illuminators, the measurements and the bias model.

use nalgebra::Vector2;

use crate::error::{Result, invalid};

/// A position in the plane, metres.
pub type Point = Vector2<f64>;

/// `√(x² + y²)`. `hypot` guards against overflow and underflow of the
/// squares at several times the cost; ranges in metres are nowhere near
/// either limit, and outside them `hypot` takes over.
#[inline]
pub(crate) fn norm2(x: f64, y: f64) -> f64 {
    let r2 = x * x + y * y;
    if r2 > 1e-290 && r2 < 1e290 {
        r2.sqrt()
    } else {
        x.hypot(y)
    }
}

/// Wraps an angle to `(−π, π]`.
pub fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    let w = a.rem_euclid(TAU);
    if w > PI { w - TAU } else { w }
}

/// The single receiver and the `M` illuminators of opportunity (known
/// positions, one frame).
#[derive(Debug, Clone, PartialEq)]
pub struct Geometry {
    /// The receiver (the observer).
    pub receiver: Point,
    /// The transmitters `q₁ … q_M`.
    pub transmitters: Vec<Point>,
}

impl Geometry {
    /// Number of transmitters `M`.
    pub fn transmitter_count(&self) -> usize {
        self.transmitters.len()
    }

    /// The bistatic range sum `‖r − q_m‖ + ‖r − receiver‖` of a point.
    pub fn bistatic_range(&self, target: &Point, m: usize) -> f64 {
        (target - self.transmitters[m]).norm() + (target - self.receiver).norm()
    }

    /// The azimuth of a point seen from the receiver, `atan2(Δy, Δx)`.
    pub fn azimuth(&self, target: &Point) -> f64 {
        let d = target - self.receiver;
        d.y.atan2(d.x)
    }

    /// The baseline `‖q_m − receiver‖`.
    pub fn baseline(&self, m: usize) -> f64 {
        (self.transmitters[m] - self.receiver).norm()
    }
}

/// One target's measurements: its azimuth and its `M` bistatic range sums,
/// biases and noise included.
#[derive(Debug, Clone, PartialEq)]
pub struct TargetObservation {
    /// Measured azimuth (rad, counter-clockwise from +x, any 2π branch).
    pub azimuth: f64,
    /// Measured range sums, one per transmitter (m).
    pub bistatic_range: Vec<f64>,
}

/// Standard deviations of the measurement noise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NoiseLevels {
    /// Azimuth noise σ_θ (rad).
    pub azimuth_std: f64,
    /// Range-sum noise σ_u = c·σ_τ (m).
    pub bistatic_range_std: f64,
}

/// Which azimuth biases are unknown.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub enum AzimuthBias {
    /// One bias per target, as in the seed paper. Each azimuth is then spent
    /// on its own bias: the azimuths cannot improve the positions.
    #[default]
    PerTarget,
    /// One bias for the receiver's antenna (a misaligned azimuth zero).
    Common,
    /// No azimuth bias.
    None,
}

/// Which range-sum biases are unknown.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub enum RangeBias {
    /// One bias per illuminator (clock offset, reference-path error), as in
    /// the seed paper.
    #[default]
    PerTransmitter,
    /// No range bias.
    None,
}

/// The unknown biases of a case.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct BiasModel {
    /// Azimuth biases.
    pub azimuth: AzimuthBias,
    /// Range-sum biases.
    pub range: RangeBias,
}

impl BiasModel {
    /// The seed paper's model: per-target azimuth biases, per-transmitter
    /// range biases.
    pub const PAPER: Self = Self {
        azimuth: AzimuthBias::PerTarget,
        range: RangeBias::PerTransmitter,
    };

    /// Number of azimuth biases for `p` targets.
    pub fn azimuth_bias_count(&self, p: usize) -> usize {
        match self.azimuth {
            AzimuthBias::PerTarget => p,
            AzimuthBias::Common => 1,
            AzimuthBias::None => 0,
        }
    }

    /// Number of range biases for `m` transmitters.
    pub fn range_bias_count(&self, m: usize) -> usize {
        match self.range {
            RangeBias::PerTransmitter => m,
            RangeBias::None => 0,
        }
    }
}

/// A validated case: geometry, measurements, noise and bias model.
#[derive(Debug, Clone, PartialEq)]
pub struct Observations {
    geometry: Geometry,
    targets: Vec<TargetObservation>,
    noise: NoiseLevels,
    bias_model: BiasModel,
    /// The receiver-centred view every model reads, built once.
    frame: Frame,
}

/// `v` if finite; the field's name is only formatted for the error.
fn finite<F: Into<String>>(field: impl FnOnce() -> F, v: f64) -> Result<f64> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(invalid(field(), format!("must be a finite number, got {v}")))
    }
}

impl Observations {
    /// Checks and stores a case. Errors name the offending field as the
    /// JSON contract does (`targets[1].bistatic_range`).
    pub fn new(
        geometry: Geometry,
        targets: Vec<TargetObservation>,
        noise: NoiseLevels,
        bias_model: BiasModel,
    ) -> Result<Self> {
        finite(|| "receiver[0]", geometry.receiver.x)?;
        finite(|| "receiver[1]", geometry.receiver.y)?;
        if geometry.transmitters.is_empty() {
            return Err(invalid("transmitters", "at least one transmitter is required"));
        }
        for (m, q) in geometry.transmitters.iter().enumerate() {
            finite(|| format!("transmitters[{m}][0]"), q.x)?;
            finite(|| format!("transmitters[{m}][1]"), q.y)?;
        }
        if targets.is_empty() {
            return Err(invalid("targets", "at least one target is required"));
        }
        let m = geometry.transmitters.len();
        for (p, t) in targets.iter().enumerate() {
            finite(|| format!("targets[{p}].azimuth"), t.azimuth)?;
            if t.bistatic_range.len() != m {
                return Err(invalid(
                    format!("targets[{p}].bistatic_range"),
                    format!(
                        "expected {m} values (one per transmitter), got {}",
                        t.bistatic_range.len()
                    ),
                ));
            }
            for (j, u) in t.bistatic_range.iter().enumerate() {
                finite(|| format!("targets[{p}].bistatic_range[{j}]"), *u)?;
            }
        }
        let positive = |field: &str, v: f64| -> Result<()> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(invalid(
                    field,
                    format!("must be a positive finite number, got {v}"),
                ))
            }
        };
        positive("noise.azimuth_std", noise.azimuth_std)?;
        positive("noise.bistatic_range_std", noise.bistatic_range_std)?;
        let frame = Frame::new(&geometry, &targets, noise);
        Ok(Self {
            geometry,
            targets,
            noise,
            bias_model,
            frame,
        })
    }

    /// A case from TDOAs: `u = c·t + ‖q_m − receiver‖`, `σ_u = c·σ_τ`.
    pub fn from_tdoa(
        geometry: Geometry,
        azimuths: &[f64],
        tdoa: &[Vec<f64>],
        azimuth_std: f64,
        tdoa_std: f64,
        speed_of_light: f64,
        bias_model: BiasModel,
    ) -> Result<Self> {
        let c = finite(|| "speed_of_light", speed_of_light)?;
        if c <= 0.0 {
            return Err(invalid("speed_of_light", "must be positive"));
        }
        if azimuths.len() != tdoa.len() {
            return Err(invalid("targets", "one azimuth and one TDOA list per target"));
        }
        let m = geometry.transmitters.len();
        let baselines: Vec<f64> = (0..m).map(|j| geometry.baseline(j)).collect();
        let targets = azimuths
            .iter()
            .zip(tdoa)
            .map(|(&azimuth, t)| TargetObservation {
                azimuth,
                bistatic_range: t.iter().zip(&baselines).map(|(t, d)| c * t + d).collect(),
            })
            .collect();
        Self::new(
            geometry,
            targets,
            NoiseLevels {
                azimuth_std,
                bistatic_range_std: c * tdoa_std,
            },
            bias_model,
        )
    }

    /// The geometry.
    pub fn geometry(&self) -> &Geometry {
        &self.geometry
    }

    /// The targets' measurements.
    pub fn targets(&self) -> &[TargetObservation] {
        &self.targets
    }

    /// The noise levels.
    pub fn noise(&self) -> NoiseLevels {
        self.noise
    }

    /// The bias model.
    pub fn bias_model(&self) -> BiasModel {
        self.bias_model
    }

    /// Number of targets `P`.
    pub fn target_count(&self) -> usize {
        self.targets.len()
    }

    /// Number of transmitters `M`.
    pub fn transmitter_count(&self) -> usize {
        self.geometry.transmitters.len()
    }

    /// The same measurements under another bias model.
    pub fn with_bias_model(&self, bias_model: BiasModel) -> Self {
        Self {
            bias_model,
            ..self.clone()
        }
    }

    /// The same case with corrected measurements: `u − δ_m`, `θ − Δθ_p`
    /// (the seed paper's eqs. 23–24). `azimuth_bias` has one entry per
    /// target, or one common entry, or none.
    pub fn corrected(&self, range_bias: &[f64], azimuth_bias: &[f64]) -> Result<Self> {
        let (np, nm) = (self.target_count(), self.transmitter_count());
        if !(azimuth_bias.len() <= 1 || azimuth_bias.len() == np) {
            return Err(invalid(
                "azimuth_bias",
                format!("expected 0, 1 or {np} values, got {}", azimuth_bias.len()),
            ));
        }
        if !(range_bias.is_empty() || range_bias.len() == nm) {
            return Err(invalid(
                "range_bias",
                format!(
                    "expected 0 or {nm} values (one per transmitter), got {}",
                    range_bias.len()
                ),
            ));
        }
        let mut c = self.clone();
        for (p, t) in c.targets.iter_mut().enumerate() {
            t.azimuth -= match azimuth_bias.len() {
                1 => azimuth_bias[0],
                _ => azimuth_bias.get(p).copied().unwrap_or(0.0),
            };
            for (u, d) in t.bistatic_range.iter_mut().zip(range_bias) {
                *u -= d;
            }
        }
        c.frame = Frame::new(&c.geometry, &c.targets, c.noise);
        Ok(c)
    }

    pub(crate) fn frame(&self) -> &Frame {
        &self.frame
    }
}

/// The measurements in the receiver-centred frame used by the models.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Frame {
    pub receiver: Point,
    /// Transmitters relative to the receiver.
    pub q: Vec<Point>,
    /// `‖q_m‖²`.
    pub d2: Vec<f64>,
    /// Azimuths wrapped to `(−π, π]`.
    pub theta: Vec<f64>,
    /// `u[p][m]`, by targets (read through [`Frame::u`]).
    ranges: Vec<f64>,
    pub var_theta: f64,
    pub var_u: f64,
}

impl Frame {
    fn new(geometry: &Geometry, targets: &[TargetObservation], noise: NoiseLevels) -> Self {
        let rx = geometry.receiver;
        let q: Vec<Point> = geometry.transmitters.iter().map(|t| t - rx).collect();
        let d2 = q.iter().map(|v| v.norm_squared()).collect();
        Self {
            receiver: rx,
            q,
            d2,
            theta: targets.iter().map(|t| wrap_angle(t.azimuth)).collect(),
            ranges: targets
                .iter()
                .flat_map(|t| t.bistatic_range.iter().copied())
                .collect(),
            var_theta: noise.azimuth_std * noise.azimuth_std,
            var_u: noise.bistatic_range_std * noise.bistatic_range_std,
        }
    }

    pub fn targets(&self) -> usize {
        self.theta.len()
    }

    /// Target `p`'s range sums `u[p][·]`.
    #[inline]
    pub fn u(&self, p: usize) -> &[f64] {
        let m = self.q.len();
        &self.ranges[p * m..(p + 1) * m]
    }

    pub fn transmitters(&self) -> usize {
        self.q.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_angle_lands_in_half_open_interval() {
        use std::f64::consts::PI;
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(0.5 - 4.0 * PI) - 0.5).abs() < 1e-12);
        // The sign is kept: −0.25 stays −0.25 (to the rounding of ±2π).
        assert!((wrap_angle(-0.25) + 0.25).abs() < 1e-15);
        assert!((wrap_angle(0.25) - 0.25).abs() < 1e-15);
        // Everywhere: in (−π, π] and a whole number of turns from the input.
        for k in -2000..=2000 {
            let a = k as f64 * 0.0137 * PI;
            let w = wrap_angle(a);
            assert!(w > -PI && w <= PI, "{a} → {w}");
            let turns = (a - w) / (2.0 * PI);
            assert!((turns - turns.round()).abs() < 1e-12, "{a} → {w}");
        }
    }
}
