//! Target positions and biases, and their places in the parameter vectors.

use ctls_core::ParameterLayout;

use crate::geometry::{AzimuthBias, BiasModel, Point, RangeBias};

/// Positions and biases: an estimate, or the truth of a simulation.
#[derive(Debug, Clone, PartialEq)]
pub struct RadarState {
    /// Target positions, in the input frame (m).
    pub positions: Vec<Point>,
    /// Azimuth biases: one per target (`PerTarget`), one (`Common`) or none
    /// (rad).
    pub azimuth_bias: Vec<f64>,
    /// Range-sum biases, one per transmitter, or none (m).
    pub range_bias: Vec<f64>,
}

impl RadarState {
    /// The azimuth bias that applies to target `p`: the common one, target
    /// `p`'s own, or 0 when there is none (or the list has no entry `p`:
    /// [`check`](Self::check) rejects such a state).
    pub fn azimuth_bias_of(&self, p: usize) -> f64 {
        match self.azimuth_bias.len() {
            1 => self.azimuth_bias[0],
            _ => self.azimuth_bias.get(p).copied().unwrap_or(0.0),
        }
    }

    /// Checks that the state fits a case of `targets` targets and
    /// `transmitters` transmitters: one position per target, 0, 1 or
    /// `targets` azimuth biases, 0 or `transmitters` range biases, every
    /// number finite. The error names the field (`what` is how the caller
    /// calls the state, e.g. `start`).
    pub fn check(&self, what: &str, targets: usize, transmitters: usize) -> crate::Result<()> {
        let invalid = |field: &str, reason: String| {
            let name = if field.is_empty() {
                what.to_string()
            } else {
                format!("{what}.{field}")
            };
            crate::error::invalid(name, reason)
        };
        if self.positions.len() != targets {
            return Err(invalid(
                "positions",
                format!(
                    "expected {targets} positions (one per target), got {}",
                    self.positions.len()
                ),
            ));
        }
        let na = self.azimuth_bias.len();
        if !(na <= 1 || na == targets) {
            return Err(invalid(
                "azimuth_bias",
                format!("expected 0, 1 or {targets} values, got {na}"),
            ));
        }
        let nr = self.range_bias.len();
        if !(nr == 0 || nr == transmitters) {
            return Err(invalid(
                "range_bias",
                format!("expected 0 or {transmitters} values (one per transmitter), got {nr}"),
            ));
        }
        if !self.is_finite() {
            return Err(invalid("", "every position and bias must be finite".into()));
        }
        Ok(())
    }

    /// The range bias of transmitter `m` (0 when there is none).
    pub fn range_bias_of(&self, m: usize) -> f64 {
        self.range_bias.get(m).copied().unwrap_or(0.0)
    }

    /// Whether every number is finite.
    pub fn is_finite(&self) -> bool {
        self.positions.iter().all(|p| p.x.is_finite() && p.y.is_finite())
            && self.azimuth_bias.iter().all(|v| v.is_finite())
            && self.range_bias.iter().all(|v| v.is_finite())
    }

    /// The same state under another bias model: biases that the model does
    /// not have are dropped, new ones start at zero (a common bias starts at
    /// the mean of per-target ones).
    pub fn restricted_to(&self, model: BiasModel) -> Self {
        let p = self.positions.len();
        let azimuth_bias = match model.azimuth {
            AzimuthBias::PerTarget => (0..p).map(|i| self.azimuth_bias_of(i)).collect(),
            AzimuthBias::Common => {
                vec![(0..p).map(|i| self.azimuth_bias_of(i)).sum::<f64>() / p.max(1) as f64]
            }
            AzimuthBias::None => Vec::new(),
        };
        let range_bias = match model.range {
            RangeBias::PerTransmitter => self.range_bias.clone(),
            RangeBias::None => Vec::new(),
        };
        Self {
            positions: self.positions.clone(),
            azimuth_bias,
            range_bias,
        }
    }
}

/// Where each unknown lives in a model's parameter vector.
///
/// Layout: one local block per target — `[x, y]`, then `R` in the
/// pseudo-linear model with the auxiliary range, then `Δθ_p` under
/// per-target azimuth biases — followed by the shared unknowns: the common
/// azimuth bias, then the range biases `δ₁ … δ_M`. Positions are relative to
/// the receiver.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct Unknowns {
    pub targets: usize,
    pub transmitters: usize,
    pub model: BiasModel,
    /// Whether each block carries the auxiliary range `R_p`.
    pub auxiliary_range: bool,
    /// Whether the model keeps the azimuth rows. Off in the pipeline that
    /// precedes the ML refinement under per-target azimuth biases: each
    /// azimuth is then the only equation of its bias, so both leave the
    /// solve (`model.azimuth` is `None`) and the biases are recovered from
    /// the positions.
    pub doa_rows: bool,
}

/// What a target's range `R_p` is in a system of equations.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum TargetRange {
    /// An unknown of its own (the pseudo-linear system of the CTLS step).
    Auxiliary,
    /// `‖r_p‖`, a function of the position (the exact model, and the
    /// range-eliminated pseudo-linear system).
    Norm,
}

impl Unknowns {
    pub fn new(targets: usize, transmitters: usize, model: BiasModel, range: TargetRange) -> Self {
        Self {
            targets,
            transmitters,
            model,
            auxiliary_range: range == TargetRange::Auxiliary,
            doa_rows: true,
        }
    }

    /// The unknowns of `model` with its per-target azimuth biases, and
    /// their rows, left out (see `doa_rows`).
    pub fn without_azimuth_rows(
        targets: usize,
        transmitters: usize,
        model: BiasModel,
        range: TargetRange,
    ) -> Self {
        debug_assert_eq!(model.azimuth, AzimuthBias::PerTarget);
        Self {
            doa_rows: false,
            ..Self::new(
                targets,
                transmitters,
                BiasModel {
                    azimuth: AzimuthBias::None,
                    ..model
                },
                range,
            )
        }
    }

    pub fn block_size(&self) -> usize {
        2 + usize::from(self.auxiliary_range) + usize::from(self.model.azimuth == AzimuthBias::PerTarget)
    }

    pub fn shared_start(&self) -> usize {
        self.targets * self.block_size()
    }

    pub fn shared(&self) -> usize {
        usize::from(self.model.azimuth == AzimuthBias::Common)
            + self.model.range_bias_count(self.transmitters)
    }

    pub fn len(&self) -> usize {
        self.shared_start() + self.shared()
    }

    pub fn layout(&self) -> ParameterLayout {
        ParameterLayout::uniform(self.targets, self.block_size(), self.shared())
    }

    pub fn x(&self, p: usize) -> usize {
        p * self.block_size()
    }

    pub fn y(&self, p: usize) -> usize {
        p * self.block_size() + 1
    }

    /// The auxiliary range `R_p` (pseudo-linear model only).
    pub fn range(&self, p: usize) -> usize {
        debug_assert!(self.auxiliary_range);
        p * self.block_size() + 2
    }

    pub fn azimuth_bias(&self, p: usize) -> Option<usize> {
        match self.model.azimuth {
            AzimuthBias::PerTarget => Some((p + 1) * self.block_size() - 1),
            AzimuthBias::Common => Some(self.shared_start()),
            AzimuthBias::None => None,
        }
    }

    pub fn range_bias(&self, m: usize) -> Option<usize> {
        match self.model.range {
            RangeBias::PerTransmitter => {
                Some(self.shared_start() + usize::from(self.model.azimuth == AzimuthBias::Common) + m)
            }
            RangeBias::None => None,
        }
    }

    /// The parameter vector of `state` (positions made receiver-relative;
    /// `R_p = ‖r_p‖` when the model has it).
    pub fn pack(&self, state: &RadarState, receiver: &Point) -> Vec<f64> {
        let mut x = vec![0.0; self.len()];
        for p in 0..self.targets {
            let r = state.positions[p] - receiver;
            x[self.x(p)] = r.x;
            x[self.y(p)] = r.y;
            if self.auxiliary_range {
                x[self.range(p)] = r.norm();
            }
            if let Some(i) = self.azimuth_bias(p) {
                x[i] = state.azimuth_bias_of(p);
            }
        }
        for m in 0..self.transmitters {
            if let Some(i) = self.range_bias(m) {
                x[i] = state.range_bias_of(m);
            }
        }
        x
    }

    /// The state of a parameter vector (positions back in the input frame).
    pub fn unpack(&self, x: &[f64], receiver: &Point) -> RadarState {
        let positions = (0..self.targets)
            .map(|p| Point::new(x[self.x(p)], x[self.y(p)]) + receiver)
            .collect();
        let azimuth_bias = match self.model.azimuth {
            AzimuthBias::PerTarget => (0..self.targets)
                .map(|p| x[self.azimuth_bias(p).unwrap_or(0)])
                .collect(),
            AzimuthBias::Common => vec![x[self.shared_start()]],
            AzimuthBias::None => Vec::new(),
        };
        let range_bias = (0..self.transmitters)
            .filter_map(|m| self.range_bias(m).map(|i| x[i]))
            .collect();
        RadarState {
            positions,
            azimuth_bias,
            range_bias,
        }
    }

    /// Indices of the position of target `p`.
    pub fn position_indices(&self, p: usize) -> [usize; 2] {
        [self.x(p), self.y(p)]
    }

    /// Indices of all biases, azimuth first.
    #[cfg(test)]
    pub fn bias_indices(&self) -> Vec<usize> {
        let mut v: Vec<usize> = match self.model.azimuth {
            AzimuthBias::PerTarget => (0..self.targets).filter_map(|p| self.azimuth_bias(p)).collect(),
            AzimuthBias::Common => vec![self.shared_start()],
            AzimuthBias::None => Vec::new(),
        };
        v.extend((0..self.transmitters).filter_map(|m| self.range_bias(m)));
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pack_and_unpack_are_inverse_for_every_bias_model() {
        let rx = Point::new(100.0, -50.0);
        for az in [AzimuthBias::PerTarget, AzimuthBias::Common, AzimuthBias::None] {
            for rg in [RangeBias::PerTransmitter, RangeBias::None] {
                let model = BiasModel {
                    azimuth: az,
                    range: rg,
                };
                for range in [TargetRange::Norm, TargetRange::Auxiliary] {
                    let u = Unknowns::new(3, 4, model, range);
                    let state = RadarState {
                        positions: vec![Point::new(1.0, 2.0), Point::new(-3.0, 4.0), Point::new(5.0, -6.0)],
                        azimuth_bias: vec![0.01, 0.02, 0.03],
                        range_bias: vec![10.0, 20.0, 30.0, 40.0],
                    }
                    .restricted_to(model);
                    let x = u.pack(&state, &rx);
                    assert_eq!(x.len(), u.layout().len());
                    assert_eq!(u.unpack(&x, &rx), state);
                    // Every index is distinct.
                    let mut all: Vec<usize> = (0..3).flat_map(|p| u.position_indices(p)).collect();
                    all.extend(u.bias_indices());
                    if range == TargetRange::Auxiliary {
                        all.extend((0..3).map(|p| u.range(p)));
                    }
                    all.sort_unstable();
                    all.dedup();
                    assert_eq!(all.len(), u.len());
                }
            }
        }
    }
}
