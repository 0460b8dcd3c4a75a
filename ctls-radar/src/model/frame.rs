//! The regular view of a case — the seed paper's kind, in the plane,
//! receiver-centred, every measurement present, one noise level per kind
//! — that the paper's pipeline (LS start, CTLS, dependent LS, posterior
//! iteration) works in, and the pipeline's working state and unknowns.

use ctls_core::ParameterLayout;
use nalgebra::Vector2;

use crate::case::{AngleBias, BiasModel, Case, Point, RangeBias, State, wrap_angle};
use crate::error::{Result, invalid};

/// A position in the plane, metres.
pub(crate) type Point2 = Vector2<f64>;

/// A regular case in the receiver-centred frame the pipeline's models
/// read.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Frame {
    pub receiver: Point2,
    /// Transmitters relative to the receiver.
    pub q: Vec<Point2>,
    /// `‖q_m‖²`.
    pub d2: Vec<f64>,
    /// Azimuths wrapped to `(−π, π]`.
    pub theta: Vec<f64>,
    /// The azimuths as measured (and corrected), any branch.
    azimuths: Vec<f64>,
    /// `u[p][m]`, by targets (read through [`Frame::u`]).
    ranges: Vec<f64>,
    pub var_theta: f64,
    pub var_u: f64,
    pub biases: BiasModel,
}

/// What the paper's pipeline needs of a case, in words.
pub(crate) const REGULAR: &str = "a 2D case with one receiver, every azimuth and range sum present, one noise \
                                  level per kind, no heights, references or per-track biases";

impl Frame {
    /// The regular view of `case`; an error naming what the pipeline
    /// needs when the case is not regular ([`Case::is_regular`]).
    pub fn of(case: &Case) -> Result<Self> {
        if !case.is_regular() {
            return Err(invalid(
                "estimator",
                format!(
                    "the paper's pipeline needs {REGULAR}; this case has {}: use --estimator default or ml",
                    irregularities(case).join(", ")
                ),
            ));
        }
        let rx = case.receiver();
        let receiver = Point2::new(rx.x, rx.y);
        let q: Vec<Point2> = case
            .transmitters()
            .iter()
            .map(|t| Point2::new(t.x, t.y) - receiver)
            .collect();
        let d2 = q.iter().map(|v| v.norm_squared()).collect();
        let nm = q.len();
        let mut azimuths = Vec::with_capacity(case.target_count());
        let mut ranges = Vec::with_capacity(case.target_count() * nm);
        let (mut std_theta, mut std_u) = (f64::NAN, f64::NAN);
        for t in case.targets() {
            let s = t.sighting();
            if let Some(a) = s.azimuth {
                azimuths.push(a.value);
                std_theta = a.std;
            }
            for u in s.bistatic_range.iter().flatten() {
                ranges.push(u.value);
                std_u = u.std;
            }
        }
        Ok(Self {
            receiver,
            q,
            d2,
            theta: azimuths.iter().map(|&a| wrap_angle(a)).collect(),
            azimuths,
            ranges,
            var_theta: std_theta * std_theta,
            var_u: std_u * std_u,
            biases: case.biases(),
        })
    }

    pub fn targets(&self) -> usize {
        self.theta.len()
    }

    pub fn transmitters(&self) -> usize {
        self.q.len()
    }

    /// Target `p`'s range sums `u[p][·]`.
    #[inline]
    pub fn u(&self, p: usize) -> &[f64] {
        let m = self.q.len();
        &self.ranges[p * m..(p + 1) * m]
    }

    /// The same view with corrected measurements: `u − δ_m`, `θ − Δθ_p`
    /// (the seed paper's eqs. 23–24). `azimuth_bias` has one entry per
    /// target, or one common entry, or none.
    pub fn corrected(&self, range_bias: &[f64], azimuth_bias: &[f64]) -> Self {
        let mut c = self.clone();
        let nm = self.transmitters();
        for (p, a) in c.azimuths.iter_mut().enumerate() {
            *a -= match azimuth_bias.len() {
                1 => azimuth_bias[0],
                _ => azimuth_bias.get(p).copied().unwrap_or(0.0),
            };
        }
        c.theta = c.azimuths.iter().map(|&a| wrap_angle(a)).collect();
        for chunk in c.ranges.chunks_mut(nm) {
            for (u, d) in chunk.iter_mut().zip(range_bias) {
                *u -= d;
            }
        }
        c
    }

    /// Number of azimuth biases.
    pub fn azimuth_bias_count(&self) -> usize {
        azimuth_bias_count(self.biases.azimuth, self.targets())
    }

    /// Number of range biases.
    pub fn range_bias_count(&self) -> usize {
        range_bias_count(self.biases.range, self.transmitters())
    }

    /// The case's position `r` (its frame) as a planar point.
    pub fn planar(r: &Point) -> Point2 {
        Point2::new(r.x, r.y)
    }
}

/// What a case has that the paper's pipeline cannot take.
fn irregularities(case: &Case) -> Vec<&'static str> {
    use crate::case::Dimension;
    let mut v = Vec::new();
    let ts = case.targets();
    if case.dimension() == Dimension::Three {
        v.push("3D positions");
    }
    if case.receivers().len() > 1 {
        v.push("several receivers");
    }
    if ts.iter().any(|t| t.sighting().azimuth.is_none()) {
        v.push("targets without azimuth");
    }
    if ts
        .iter()
        .any(|t| t.sighting().bistatic_range.iter().any(Option::is_none))
    {
        v.push("missing range sums");
    }
    if ts
        .iter()
        .any(|t| t.sighting().elevation.is_some() || t.altitude.is_some())
    {
        v.push("elevations or altitudes");
    }
    if ts.iter().any(|t| t.reference.is_some()) {
        v.push("references");
    }
    if case.biases().azimuth == AngleBias::PerTrack {
        v.push("per-track biases");
    }
    if case.surface().is_some() {
        v.push("a geodetic frame");
    }
    if v.is_empty() {
        v.push("per-measurement noise");
    }
    v
}

/// Number of azimuth biases of `p` targets (per target, one common, none).
pub(crate) fn azimuth_bias_count(model: AngleBias, p: usize) -> usize {
    match model {
        AngleBias::PerTarget | AngleBias::PerTrack => p,
        AngleBias::Common => 1,
        AngleBias::None => 0,
    }
}

/// Number of range biases of `m` transmitters.
pub(crate) fn range_bias_count(model: RangeBias, m: usize) -> usize {
    match model {
        RangeBias::PerTransmitter => m,
        RangeBias::None => 0,
    }
}

/// Positions and biases as the pipeline carries them from stage to
/// stage: receiver-frame positions in the plane, one azimuth bias per
/// target (or one common, or none), one range bias per transmitter (or
/// none).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct PlanarState {
    /// Target positions, in the case's frame (m).
    pub positions: Vec<Point2>,
    /// Azimuth biases: one per target, one (common) or none (rad).
    pub azimuth_bias: Vec<f64>,
    /// Range-sum biases, one per transmitter, or none (m).
    pub range_bias: Vec<f64>,
}

impl PlanarState {
    /// The azimuth bias that applies to target `p`.
    pub fn azimuth_bias_of(&self, p: usize) -> f64 {
        match self.azimuth_bias.len() {
            1 => self.azimuth_bias[0],
            _ => self.azimuth_bias.get(p).copied().unwrap_or(0.0),
        }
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
            AngleBias::PerTarget | AngleBias::PerTrack => (0..p).map(|i| self.azimuth_bias_of(i)).collect(),
            AngleBias::Common => {
                vec![(0..p).map(|i| self.azimuth_bias_of(i)).sum::<f64>() / p.max(1) as f64]
            }
            AngleBias::None => Vec::new(),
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

    /// The pipeline's view of a case's state.
    pub fn of(state: &State, biases: BiasModel) -> Self {
        let azimuth_bias = match biases.azimuth {
            AngleBias::PerTarget | AngleBias::PerTrack => state.azimuth_bias.clone(),
            AngleBias::Common => state.azimuth_bias.first().copied().into_iter().collect(),
            AngleBias::None => Vec::new(),
        };
        Self {
            positions: state.positions.iter().map(Frame::planar).collect(),
            azimuth_bias,
            range_bias: match biases.range {
                RangeBias::PerTransmitter => state.range_bias.iter().map(|b| b.unwrap_or(0.0)).collect(),
                RangeBias::None => Vec::new(),
            },
        }
    }

    /// The state in the case's terms: positions at `z = 0`, the azimuth
    /// bias that applies to each target, a range bias per transmitter (0
    /// under `none`).
    pub fn to_state(&self, transmitters: usize) -> State {
        let np = self.positions.len();
        State {
            positions: self.positions.iter().map(|r| Point::new(r.x, r.y, 0.0)).collect(),
            azimuth_bias: (0..np).map(|p| self.azimuth_bias_of(p)).collect(),
            elevation_bias: vec![0.0; np],
            range_bias: (0..transmitters).map(|m| Some(self.range_bias_of(m))).collect(),
        }
    }
}

/// Where each unknown of the pipeline's systems lives in the parameter
/// vector.
///
/// Layout: one local block per target — `[x, y]`, then `R` in the
/// pseudo-linear model with the auxiliary range, then `Δθ_p` under
/// per-target azimuth biases — followed by the shared unknowns: the common
/// azimuth bias, then the range biases `δ₁ … δ_M`. Positions are relative to
/// the receiver. Without the auxiliary range this is the layout of the
/// exact model ([`Unknowns`](super::unknowns::Unknowns)) of a regular case.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct PlanarUnknowns {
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
    /// `‖r_p‖`, a function of the position (the range-eliminated
    /// pseudo-linear system, and the dependent LS's layout).
    #[cfg(test)]
    Norm,
}

impl PlanarUnknowns {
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
        Self {
            doa_rows: false,
            ..Self::new(
                targets,
                transmitters,
                BiasModel {
                    azimuth: AngleBias::None,
                    ..model
                },
                range,
            )
        }
    }

    fn own_azimuth(&self) -> bool {
        matches!(self.model.azimuth, AngleBias::PerTarget | AngleBias::PerTrack)
    }

    pub fn block_size(&self) -> usize {
        2 + usize::from(self.auxiliary_range) + usize::from(self.own_azimuth())
    }

    pub fn shared_start(&self) -> usize {
        self.targets * self.block_size()
    }

    pub fn shared(&self) -> usize {
        usize::from(self.model.azimuth == AngleBias::Common)
            + range_bias_count(self.model.range, self.transmitters)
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
            AngleBias::PerTarget | AngleBias::PerTrack => Some((p + 1) * self.block_size() - 1),
            AngleBias::Common => Some(self.shared_start()),
            AngleBias::None => None,
        }
    }

    pub fn range_bias(&self, m: usize) -> Option<usize> {
        match self.model.range {
            RangeBias::PerTransmitter => {
                Some(self.shared_start() + usize::from(self.model.azimuth == AngleBias::Common) + m)
            }
            RangeBias::None => None,
        }
    }

    /// The parameter vector of `state` (positions made receiver-relative;
    /// `R_p = ‖r_p‖` when the model has it).
    pub fn pack(&self, state: &PlanarState, receiver: &Point2) -> Vec<f64> {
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

    /// The state of a parameter vector (positions back in the case's
    /// frame).
    pub fn unpack(&self, x: &[f64], receiver: &Point2) -> PlanarState {
        let positions = (0..self.targets)
            .map(|p| Point2::new(x[self.x(p)], x[self.y(p)]) + receiver)
            .collect();
        let azimuth_bias = match self.model.azimuth {
            AngleBias::PerTarget | AngleBias::PerTrack => (0..self.targets)
                .map(|p| x[self.azimuth_bias(p).unwrap_or(0)])
                .collect(),
            AngleBias::Common => vec![x[self.shared_start()]],
            AngleBias::None => Vec::new(),
        };
        let range_bias = (0..self.transmitters)
            .filter_map(|m| self.range_bias(m).map(|i| x[i]))
            .collect();
        PlanarState {
            positions,
            azimuth_bias,
            range_bias,
        }
    }

    /// Indices of all biases, azimuth first.
    #[cfg(test)]
    pub fn bias_indices(&self) -> Vec<usize> {
        let mut v: Vec<usize> = match self.model.azimuth {
            AngleBias::PerTarget | AngleBias::PerTrack => {
                (0..self.targets).filter_map(|p| self.azimuth_bias(p)).collect()
            }
            AngleBias::Common => vec![self.shared_start()],
            AngleBias::None => Vec::new(),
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
        let rx = Point2::new(100.0, -50.0);
        for az in [AngleBias::PerTarget, AngleBias::Common, AngleBias::None] {
            for rg in [RangeBias::PerTransmitter, RangeBias::None] {
                let model = BiasModel::new(az, rg);
                for range in [TargetRange::Norm, TargetRange::Auxiliary] {
                    let u = PlanarUnknowns::new(3, 4, model, range);
                    let state = PlanarState {
                        positions: vec![
                            Point2::new(1.0, 2.0),
                            Point2::new(-3.0, 4.0),
                            Point2::new(5.0, -6.0),
                        ],
                        azimuth_bias: vec![0.01, 0.02, 0.03],
                        range_bias: vec![10.0, 20.0, 30.0, 40.0],
                    }
                    .restricted_to(model);
                    let x = u.pack(&state, &rx);
                    assert_eq!(x.len(), u.layout().len());
                    assert_eq!(u.unpack(&x, &rx), state);
                    // Every index is distinct.
                    let mut all: Vec<usize> = (0..3).flat_map(|p| [u.x(p), u.y(p)]).collect();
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
