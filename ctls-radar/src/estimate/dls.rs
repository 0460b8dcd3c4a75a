//! Re-imposing `R_p = ‖r_p‖` after the CTLS step: the seed paper's
//! dependent LS (§3.2, eqs. 17–22) and this project's alternative, CTLS on
//! the equations with `R_p` eliminated.

use ctls_core::{
    BlockProblem, ParameterLayout, RowWriter, SeparableProblem, SolverOptions, Weighting, Workspace,
};

use super::ctls::CtlsEstimate;
use super::planar::{PipelineEstimate, PlanarCovariance};
use super::{Estimate, EstimateReport, Stage, StageReport};
use crate::case::{AngleBias, Case, wrap_angle};
use crate::error::{RadarError, Result};
use crate::model::frame::{Frame, PlanarState, PlanarUnknowns as Unknowns, Point2 as Point};
use crate::model::pseudo_linear::PseudoLinear;

/// One row of the dependent LS in information form: `ρ = cᵀX'[vars] − d`,
/// weighted by the CTLS step's `sᵢ = 1/(wᵢbᵢ²)`; its noise has variance
/// `Qᵢbᵢ²` whatever the weighting.
#[derive(Debug, Clone, Copy)]
struct Row {
    vars: [usize; 3],
    coef: [f64; 3],
    n: usize,
    d: f64,
    variance: f64,
    weight: f64,
}

impl Row {
    #[inline(always)]
    fn residual(&self, x: &[f64]) -> f64 {
        (0..self.n).map(|k| self.coef[k] * x[self.vars[k]]).sum::<f64>() - self.d
    }

    /// States the row at its size.
    #[inline(always)]
    fn push(&self, x: &[f64], out: &mut RowWriter<'_>) {
        #[inline(always)]
        fn fixed<const N: usize>(r: &Row, x: &[f64], out: &mut RowWriter<'_>) {
            let row = ctls_core::Row::<N> {
                vars: std::array::from_fn(|k| r.vars[k]),
                residual: r.residual(x),
                perturbation: -1.0,
                grad_residual: std::array::from_fn(|k| r.coef[k]),
                grad_perturbation: [0.0; N],
            };
            out.push(&row, &[], &[]);
        }
        match self.n {
            1 => fixed::<1>(self, x, out),
            2 => fixed::<2>(self, x, out),
            _ => fixed::<3>(self, x, out),
        }
    }

    fn add(&mut self, var: usize, c: f64) {
        for k in 0..self.n {
            if self.vars[k] == var {
                self.coef[k] += c;
                return;
            }
        }
        self.vars[self.n] = var;
        self.coef[self.n] = c;
        self.n += 1;
    }
}

/// The dependent LS of eq. 18 as a linear separable problem.
///
/// Eq. 17 is `Z' = H'X' + B ΔX_CT` with `Z' = [x̂², ŷ², R̂², Δθ̂, δ̂]`,
/// `X' = [x², y², Δθ, δ]`, `B = diag(2x̂, 2ŷ, 2R̂, 1, …)`, and eq. 18 weights it
/// by `W⁻¹ = (B cov(X̂_CT) B)⁻¹ = B⁻¹ A B⁻¹`, `A = Σᵢ sᵢ∇rᵢ∇rᵢᵀ` the CTLS
/// information matrix. So the WLS cost is
/// `Σᵢ sᵢ (∇rᵢᵀ B⁻¹(H'X' − Z'))²`: one linear row per CTLS equation,
/// touching the same target's `x², y²` and the same biases. The structure
/// (and linear cost) of the CTLS step carries over; `W` is never formed.
#[derive(Debug)]
struct DependentRows {
    layout: ParameterLayout,
    rows: Vec<Row>,
    /// Rows per target: those of the CTLS step's model, in its order.
    rows_per_target: usize,
}

impl SeparableProblem for DependentRows {
    fn layout(&self) -> &ParameterLayout {
        &self.layout
    }

    fn equations(&self) -> usize {
        self.rows.len()
    }

    fn noise_variance(&self, row: usize) -> f64 {
        self.rows[row].variance
    }

    /// The weights of the paper's Frobenius weighting, carried into the
    /// dependent LS: with them the solver returns the paper's estimate
    /// (eq. 18) and, because the row noise is `Qᵢbᵢ²`, its honest sandwich
    /// covariance instead of eq. 19, which treats `G⁻¹` as a covariance.
    fn frobenius_gram(&self, row: usize) -> Option<f64> {
        Some(self.rows[row].weight)
    }

    fn is_linear(&self) -> bool {
        true
    }

    fn evaluate_row(&self, row: usize, x: &[f64], out: &mut RowWriter<'_>) {
        self.rows[row].push(x, out);
    }

    fn blocks(&self) -> Option<&dyn BlockProblem> {
        Some(self)
    }
}

impl BlockProblem for DependentRows {
    fn block_rows(&self, p: usize) -> std::ops::Range<usize> {
        p * self.rows_per_target..(p + 1) * self.rows_per_target
    }

    fn evaluate_block(&self, p: usize, x: &[f64], out: &mut RowWriter<'_>) {
        for r in &self.rows[self.block_rows(p)] {
            r.push(x, out);
        }
    }
}

/// `|v|` kept at least `floor`, with its sign: the DLS divides by the
/// coordinates, and a target on an axis makes eq. 22 singular.
fn away_from_zero(v: f64, floor: f64) -> f64 {
    if v.abs() >= floor {
        v
    } else {
        floor.copysign(if v == 0.0 { 1.0 } else { v })
    }
}

fn build_rows(frame: &Frame, ctls: &CtlsEstimate, exact: &Unknowns) -> Result<DependentRows> {
    let aux = &ctls.unknowns;
    let model = PseudoLinear::new(frame, aux.clone(), ctls.form, &ctls.x);
    let x = &ctls.x;
    let rows_per_target = model.rows_per_target();
    let mut rows = Vec::with_capacity(model.equations());
    let mut failed = None;
    let mut target: Option<TargetTerms> = None;
    // (Read straight from the model: the rows the CTLS step solved, at its
    // estimate, with no writer between.)
    model.for_each_gradient_row(x, |i, vars, r, b, grad_r| {
        if failed.is_none() {
            let p = i / rows_per_target;
            let target = match &mut target {
                Some(t) if t.p == p => t,
                slot => slot.insert(TargetTerms::new(aux, exact, x, p)),
            };
            match dependent_row(&model, ctls, exact, target, i, (vars, grad_r, r, b)) {
                Some(row) => rows.push(row),
                None => failed = Some(i),
            }
        }
    });
    if let Some(i) = failed {
        return Err(RadarError::Stage {
            stage: "the dependent LS",
            source: ctls_core::CtlsError::BadStart {
                reason: ctls_core::Breakdown::SingularPerturbationCovariance { equation: Some(i) },
            },
        });
    }
    Ok(DependentRows {
        layout: exact.layout(),
        rows,
        rows_per_target,
    })
}

/// What the dependent rows of target `p` share: where its unknowns are in
/// both models, and eq. 17's `B` at the CTLS estimate, `(x̂, ŷ, R̂)` kept
/// away from zero, with `2·` of each (computed once per target, not per
/// row).
struct TargetTerms {
    p: usize,
    /// The target's first auxiliary unknown.
    first: usize,
    /// `(x̂, ŷ, R̂)` and `2x̂, 2ŷ, 2R̂`.
    at: [f64; 3],
    twice: [f64; 3],
    /// Its `x`, `y` and azimuth bias in the exact unknowns.
    ex: usize,
    ey: usize,
    azimuth: usize,
}

impl TargetTerms {
    fn new(aux: &Unknowns, exact: &Unknowns, x: &[f64], p: usize) -> Self {
        let first = aux.x(p);
        let (xh, yh, rh) = (x[first], x[first + 1], x[aux.range(p)]);
        let floor = 1e-9 * rh.abs().max(1.0);
        let at = [xh, yh, rh].map(|v| away_from_zero(v, floor));
        Self {
            p,
            first,
            at,
            twice: at.map(|v| 2.0 * v),
            ex: exact.x(p),
            ey: exact.y(p),
            azimuth: exact.azimuth_bias(p).unwrap_or(0),
        }
    }
}

/// Row `i` of the dependent LS from the CTLS step's row at its estimate,
/// given as its parameters, `∇r`, `r` and `b` (`None` if its weight is not
/// finite and positive).
#[inline(always)]
fn dependent_row(
    model: &PseudoLinear<'_>,
    ctls: &CtlsEstimate,
    exact: &Unknowns,
    target: &TargetTerms,
    i: usize,
    (vars, grad_r, r, b): (&[usize], &[f64], f64, f64),
) -> Option<Row> {
    let (aux, x) = (&ctls.unknowns, &ctls.x);
    let w = match ctls.weighting {
        Weighting::MaximumLikelihood => model.noise_variance(i),
        Weighting::Frobenius => 1.0 / model.frobenius_gram(i).unwrap_or(1.0),
    };
    let variance = model.noise_variance(i) * b * b;
    let weight = 1.0 / (w * b * b);
    if !(variance.is_finite() && variance > 0.0 && weight.is_finite() && weight > 0.0 && r.is_finite()) {
        return None;
    }
    let mut row = Row {
        vars: [0; 3],
        coef: [0.0; 3],
        n: 0,
        d: 0.0,
        variance,
        weight,
    };
    let (at, twice) = (&target.at, &target.twice);
    for (&v, &g) in vars.iter().zip(grad_r) {
        if v < aux.shared_start() {
            match v.wrapping_sub(target.first) {
                0 => {
                    row.add(target.ex, g / twice[0]);
                    row.d += g * at[0] / 2.0;
                }
                1 => {
                    row.add(target.ey, g / twice[1]);
                    row.d += g * at[1] / 2.0;
                }
                2 => {
                    row.add(target.ex, g / twice[2]);
                    row.add(target.ey, g / twice[2]);
                    row.d += g * at[2] / 2.0;
                }
                _ => {
                    row.add(target.azimuth, g);
                    row.d += g * x[v];
                }
            }
        } else {
            row.add(exact.shared_start() + (v - aux.shared_start()), g);
            row.d += g * x[v];
        }
    }
    Some(row)
}

/// The whitened exact-model misfit of one target at `pos` (receiver
/// relative) with the given biases: the criterion of eq. 20, in units of
/// the noise (the printed eq. 20 adds radians to metres unweighted, and
/// prints `arctan(x/y)` for the azimuth `atan2(y, x)`).
///
/// `phi` is `atan2(pos.y, pos.x)`, which the caller has for the four sign
/// candidates from one evaluation.
fn misfit(frame: &Frame, p: usize, pos: Point, phi: f64, azimuth_bias: f64, range_bias: &[f64]) -> f64 {
    let da = wrap_angle(frame.theta[p] - azimuth_bias - phi);
    let mut f = da * da / frame.var_theta;
    let r = pos.norm();
    for m in 0..frame.transmitters() {
        let h = (pos - frame.q[m]).norm() + r + range_bias.get(m).copied().unwrap_or(0.0);
        f += (frame.u(p)[m] - h).powi(2) / frame.var_u;
    }
    f
}

/// The dependent LS (eqs. 17–19) followed by the four-way sign choice
/// (eqs. 20–21) and the covariance of eq. 22.
///
/// A squared coordinate that comes out negative in noise is clamped to 0.
/// Near an axis the map `x = ±√x'` is singular and the covariance of
/// eq. 22 (its `1/(2x)`) explodes; [`eliminate_range`] has no such
/// singularity.
pub fn dependent_ls(case: &Case, ctls: &CtlsEstimate) -> Result<Estimate> {
    let frame = Frame::of(case)?;
    let stage = DependentLs {
        covariance: true,
        linear_solver: ctls_core::LinearSolver::Auto,
    };
    Ok(stage.run(&frame, ctls, &mut Workspace::new())?.finish(case, true))
}

/// The dependent LS as a stage of a plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct DependentLs {
    /// Whether the covariance of eq. 22 is wanted.
    pub covariance: bool,
    pub linear_solver: ctls_core::LinearSolver,
}

impl DependentLs {
    /// The estimate from the CTLS step's `ctls`; its report's cost is left
    /// for the plan to evaluate once, at the end (0 here).
    pub(crate) fn run(
        &self,
        frame: &Frame,
        ctls: &CtlsEstimate,
        ws: &mut Workspace,
    ) -> Result<PipelineEstimate> {
        let (covariance, linear_solver) = (self.covariance, self.linear_solver);
        let aux = &ctls.unknowns;
        let exact = Unknowns {
            auxiliary_range: false,
            ..aux.clone()
        };
        let problem = build_rows(frame, ctls, &exact)?;
        // X'₀ = the CTLS estimate, squared where eq. 17 squares it.
        let mut x0 = vec![0.0; exact.len()];
        for p in 0..aux.targets {
            x0[exact.x(p)] = ctls.x[aux.x(p)].powi(2);
            x0[exact.y(p)] = ctls.x[aux.y(p)].powi(2);
            if let (Some(i), Some(j)) = (exact.azimuth_bias(p), aux.azimuth_bias(p))
                && aux.model.azimuth == AngleBias::PerTarget
            {
                x0[i] = ctls.x[j];
            }
        }
        for k in 0..exact.shared() {
            x0[exact.shared_start() + k] = ctls.x[aux.shared_start() + k];
        }
        let solver = ctls_core::CtlsSolver::new({
            let mut o = SolverOptions::default();
            o.weighting = ctls.weighting;
            o.covariance = covariance;
            o.linear_solver = linear_solver;
            o.perturbation = false;
            o
        })
        .map_err(|source| RadarError::Stage {
            stage: "the dependent LS",
            source,
        })?;
        let solution = solver
            .solve_separable_in(&problem, &x0, ws)
            .map_err(|source| RadarError::Stage {
                stage: "the dependent LS",
                source,
            })?;
        let xs = &solution.x;
        let mut state = exact.unpack(xs, &frame.receiver);
        // Without the azimuth rows the sign choice judges the candidates by the
        // bearing of the CTLS estimate (its azimuth residual zeroed), and each
        // bias is recovered from the position chosen.
        let recover = !aux.doa_rows;
        if recover {
            state.azimuth_bias = vec![0.0; aux.targets];
        }
        let mut scale = vec![1.0; exact.len()];
        for p in 0..aux.targets {
            let (ax, ay) = (xs[exact.x(p)].max(0.0).sqrt(), xs[exact.y(p)].max(0.0).sqrt());
            let azb = if recover {
                wrap_angle(frame.theta[p] - ctls.x[aux.y(p)].atan2(ctls.x[aux.x(p)]))
            } else {
                state.azimuth_bias_of(p)
            };
            // atan2 of the four sign choices, from the first quadrant's.
            let phi = ay.atan2(ax);
            let pi = std::f64::consts::PI;
            let best = [
                (ax, ay, phi),
                (-ax, ay, pi - phi),
                (ax, -ay, -phi),
                (-ax, -ay, phi - pi),
            ]
            .into_iter()
            .map(|(cx, cy, phi)| {
                let c = Point::new(cx, cy);
                (misfit(frame, p, c, phi, azb, &state.range_bias), c)
            })
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, c)| c)
            .unwrap_or_default();
            state.positions[p] = best + frame.receiver;
            if recover {
                state.azimuth_bias[p] = wrap_angle(frame.theta[p] - best.y.atan2(best.x));
            }
            let floor = 1e-9 * best.norm().max(1.0);
            scale[exact.x(p)] = 1.0 / (2.0 * away_from_zero(best.x, floor));
            scale[exact.y(p)] = 1.0 / (2.0 * away_from_zero(best.y, floor));
        }
        let covariance = solution.covariance.map(|c| PlanarCovariance {
            inner: c,
            scale: Some(scale),
            doa_rows: exact.doa_rows,
        });
        let mut stages = ctls.stages.clone();
        stages.push(StageReport {
            stage: Stage::DependentLs,
            pass: 0,
            report: solution.report,
        });
        Ok(PipelineEstimate {
            state,
            covariance,
            report: EstimateReport::from_stages(stages, true, 1, 0.0),
        })
    }
}

/// CTLS on the pseudo-linear equations with `R_p = ‖r_p‖` substituted,
/// by Newton from the CTLS estimate: the dependency imposed exactly, with
/// the same weighting and DOA form as `ctls`, and no singularity on the
/// axes.
///
/// # Errors
/// A case that is not regular, a solve that breaks down.
pub fn eliminate_range(case: &Case, ctls: &CtlsEstimate, options: &SolverOptions) -> Result<Estimate> {
    let frame = Frame::of(case)?;
    Ok(EliminateRange { solver: options }
        .run(&frame, ctls, &mut Workspace::new())?
        .finish(case, true))
}

/// The range-eliminated CTLS as a stage of a plan.
#[derive(Debug, Clone, Copy)]
pub(crate) struct EliminateRange<'a> {
    pub solver: &'a SolverOptions,
}

impl EliminateRange<'_> {
    pub(crate) fn run(
        &self,
        frame: &Frame,
        ctls: &CtlsEstimate,
        ws: &mut Workspace,
    ) -> Result<PipelineEstimate> {
        let exact = Unknowns {
            auxiliary_range: false,
            ..ctls.unknowns.clone()
        };
        let x0 = exact.pack(&ctls.planar, &frame.receiver);
        let model = PseudoLinear::new(frame, exact.clone(), ctls.form, &x0);
        let solver = ctls_core::CtlsSolver::new({
            let mut o = self.solver.clone();
            o.weighting = ctls.weighting;
            o.perturbation = false;
            o
        })
        .map_err(|source| RadarError::Stage {
            stage: "the range-eliminated CTLS",
            source,
        })?;
        let solution = solver
            .solve_separable_in(&model, &x0, ws)
            .map_err(|source| RadarError::Stage {
                stage: "the range-eliminated CTLS",
                source,
            })?;
        let state: PlanarState = exact.unpack(&solution.x, &frame.receiver);
        let doa_rows = exact.doa_rows;
        let covariance = solution.covariance.map(|inner| PlanarCovariance {
            inner,
            scale: None,
            doa_rows,
        });
        let mut stages = ctls.stages.clone();
        stages.push(StageReport {
            stage: Stage::EliminateRange,
            pass: 0,
            report: solution.report,
        });
        Ok(PipelineEstimate {
            state,
            covariance,
            report: EstimateReport::from_stages(stages, true, 1, 0.0),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::case::{BiasModel, RangeBias};
    use crate::estimate::InitialGuess;
    use crate::estimate::start::{LsStart, Rows, planar_guess};
    use crate::model::DoaForm;
    use crate::model::frame::TargetRange;
    use crate::simulate::{RandomScenario, Scenario};

    /// The dependent LS states its rows a target at a time exactly as one
    /// at a time, for every bias model and with the azimuth rows left out.
    #[test]
    fn dependent_rows_by_block_match_single_rows() {
        for azimuth in [AngleBias::PerTarget, AngleBias::Common, AngleBias::None] {
            for range in [RangeBias::PerTransmitter, RangeBias::None] {
                for doa_rows in [true, false] {
                    if !doa_rows && azimuth != AngleBias::PerTarget {
                        continue;
                    }
                    let model = BiasModel::new(azimuth, range);
                    let scenario = RandomScenario {
                        transmitters: 5,
                        targets: 4,
                        biases: model,
                        ..Default::default()
                    };
                    let case = Scenario::random(&scenario, 9)
                        .and_then(|s| s.observe(9))
                        .expect("valid");
                    let frame = Frame::of(&case).expect("regular");
                    let guess = planar_guess(&frame, InitialGuess::AzimuthRay);
                    let rows = if doa_rows { Rows::All } else { Rows::WithoutAzimuth };
                    let start = LsStart {
                        form: DoaForm::Robust,
                        weighting: Weighting::MaximumLikelihood,
                        weights: ctls_core::LinearWeights::Ctls(Weighting::MaximumLikelihood),
                        linear_solver: ctls_core::LinearSolver::Auto,
                        rows,
                    }
                    .run(&frame, &guess, &mut Workspace::new())
                    .expect("solvable");
                    let exact = if doa_rows {
                        Unknowns::new(4, 5, model, TargetRange::Norm)
                    } else {
                        Unknowns::without_azimuth_rows(4, 5, model, TargetRange::Norm)
                    };
                    let rows = build_rows(&frame, &start, &exact).expect("finite");
                    let x = vec![0.5; exact.len()];
                    let check = ctls_core::check_block_rows(&rows, &x).expect("valid statement");
                    assert!(
                        check.worst_equation.is_none(),
                        "{model:?}, azimuth rows {doa_rows}: {check:?}"
                    );
                }
            }
        }
    }
}
