//! First guesses and the plain LS start (the seed paper's steps 1 and
//! 2(1)).

use ctls_core::{
    LinearSolver, LinearWeights, Linearized, Report, SolverOptions, Termination, Weighting, Workspace,
};

use super::ctls::{CtlsEstimate, check_tan};
use super::options::InitialGuess;
use super::{Stage, StageReport};
use crate::case::{Case, State};
use crate::error::{RadarError, Result};
use crate::model::DoaForm;
use crate::model::frame::{Frame, PlanarState, PlanarUnknowns as Unknowns, Point2 as Point, TargetRange};
use crate::model::pseudo_linear::PseudoLinear;

fn median(v: &mut [f64]) -> Option<f64> {
    let n = v.len();
    if n == 0 {
        return None;
    }
    // Selection, not a sort: the upper middle, then the largest below it.
    let (below, &mut hi, _) = v.select_nth_unstable_by(n / 2, f64::total_cmp);
    Some(if n % 2 == 1 {
        hi
    } else {
        0.5 * (below.iter().copied().fold(f64::NEG_INFINITY, f64::max) + hi)
    })
}

/// The first guess of positions and biases of a regular case
/// ([`Case::is_regular`]).
///
/// # Errors
/// A case that is not regular.
pub fn initial_guess(case: &Case, kind: InitialGuess) -> Result<State> {
    let frame = Frame::of(case)?;
    Ok(planar_guess(&frame, kind).to_state(frame.transmitters()))
}

/// [`initial_guess`] in the pipeline's terms.
pub(crate) fn planar_guess(frame: &Frame, kind: InitialGuess) -> PlanarState {
    let (np, nm) = (frame.targets(), frame.transmitters());
    let mean_range = |p: usize| frame.u(p).iter().sum::<f64>() / (2 * nm) as f64;
    // A guess on the receiver makes the DOA rows (b ≈ −R) carry no noise:
    // keep it at least a tenth of the largest baseline (or 1 m) away.
    let floor = 0.1 * frame.d2.iter().copied().fold(0.0, f64::max).sqrt().max(10.0);
    let mut rel: Vec<Point> = Vec::with_capacity(np);
    // One buffer for every median.
    let mut buf: Vec<f64> = Vec::with_capacity(nm.max(np));
    for p in 0..np {
        let e = Point::new(frame.theta[p].cos(), frame.theta[p].sin());
        let t = match kind {
            InitialGuess::Paper => mean_range(p),
            InitialGuess::AzimuthRay => {
                // ‖t e − q‖ + t = u  ⇔  t = (u² − d²) / (2(u − qᵀe)).
                buf.clear();
                buf.extend((0..nm).filter_map(|m| {
                    let u = frame.u(p)[m];
                    let denom = 2.0 * (u - frame.q[m].dot(&e));
                    let t = (u * u - frame.d2[m]) / denom;
                    (denom > 0.0 && t > 0.0 && t.is_finite()).then_some(t)
                }));
                median(&mut buf).unwrap_or_else(|| mean_range(p))
            }
        };
        rel.push(e * if t.is_finite() { t.max(floor) } else { floor });
    }
    let range_bias = match kind {
        InitialGuess::AzimuthRay => (0..frame.range_bias_count())
            .map(|m| {
                buf.clear();
                buf.extend((0..np).map(|p| frame.u(p)[m] - (rel[p] - frame.q[m]).norm() - rel[p].norm()));
                median(&mut buf).unwrap_or(0.0)
            })
            .collect(),
        InitialGuess::Paper => vec![0.0; frame.range_bias_count()],
    };
    PlanarState {
        positions: rel.iter().map(|r| r + frame.receiver).collect(),
        azimuth_bias: vec![0.0; frame.azimuth_bias_count()],
        range_bias,
    }
}

/// Which equations of the pseudo-linear system a stage solves.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Rows {
    /// Every equation, every bias.
    All,
    /// Per-target azimuth biases and their rows left out (each azimuth is
    /// the only equation of its bias; see `Unknowns::doa_rows`).
    WithoutAzimuth,
}

impl Rows {
    /// The unknowns of the pseudo-linear system (auxiliary ranges free).
    pub(crate) fn unknowns(self, frame: &Frame) -> Unknowns {
        let (np, nm) = (frame.targets(), frame.transmitters());
        match self {
            Self::All => Unknowns::new(np, nm, frame.biases, TargetRange::Auxiliary),
            Self::WithoutAzimuth => {
                Unknowns::without_azimuth_rows(np, nm, frame.biases, TargetRange::Auxiliary)
            }
        }
    }
}

/// The plain LS start as a stage: the pseudo-linear equations with their
/// coefficients evaluated at a guess, solved once by weighted LS.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct LsStart {
    pub form: DoaForm,
    pub weighting: Weighting,
    pub weights: LinearWeights,
    pub linear_solver: LinearSolver,
    pub rows: Rows,
}

impl LsStart {
    /// The start from `guess` (`R_p = ‖r_p‖` there).
    pub(crate) fn run(&self, frame: &Frame, guess: &PlanarState, ws: &mut Workspace) -> Result<CtlsEstimate> {
        let unknowns = self.rows.unknowns(frame);
        let x0 = unknowns.pack(&guess.restricted_to(unknowns.model), &frame.receiver);
        let at = CtlsEstimate::new(frame, unknowns, self.form, self.weighting, x0, Vec::new());
        weighted_ls_step(frame, self.weights, self.linear_solver, &at, ws)
    }
}

/// The plain LS start of a regular case: the pseudo-linear equations with
/// their coefficients evaluated at `guess` (`R_p = ‖r_p‖` there), solved
/// by least squares — one Gauss–Newton step from `guess`. The paper's
/// step 2(1) solves it unweighted (`LinearWeights::Unit`), which mixes rows
/// in m² with rows in m; the default here weights each row by its CTLS
/// weight at `guess`.
///
/// # Errors
/// A case that is not regular, a guess that does not fit it, a solve
/// that breaks down.
pub fn ls_start(
    case: &Case,
    form: DoaForm,
    weighting: Weighting,
    weights: LinearWeights,
    guess: &State,
) -> Result<CtlsEstimate> {
    guess.check(case)?;
    let frame = Frame::of(case)?;
    LsStart {
        form,
        weighting,
        weights,
        linear_solver: LinearSolver::Auto,
        rows: Rows::All,
    }
    .run(
        &frame,
        &PlanarState::of(guess, case.biases()),
        &mut Workspace::new(),
    )
}

/// One weighted LS solve of the pseudo-linear equations linearised at
/// `at` (its auxiliary ranges included), with weights frozen there.
pub(crate) fn weighted_ls_step(
    frame: &Frame,
    weights: LinearWeights,
    linear_solver: LinearSolver,
    at: &CtlsEstimate,
    ws: &mut Workspace,
) -> Result<CtlsEstimate> {
    let (form, weighting) = (at.form, at.weighting);
    check_tan(frame, form)?;
    let unknowns = at.unknowns.clone();
    let x0 = &at.x;
    let model = PseudoLinear::new(frame, unknowns.clone(), form, x0);
    let stage = |source| RadarError::Stage {
        stage: "the LS start",
        source,
    };
    let linear = Linearized::new(&model, x0, weights).map_err(stage)?;
    let solver = ctls_core::CtlsSolver::new({
        let mut o = SolverOptions::default();
        o.covariance = false;
        o.linear_solver = linear_solver;
        o.perturbation = false;
        o
    })
    .map_err(stage)?;
    let solution = solver.solve_separable_in(&linear, x0, ws).map_err(stage)?;
    let mut stages = at.stages.clone();
    stages.push(StageReport {
        stage: Stage::LsStart,
        pass: 0,
        report: solution.report,
    });
    Ok(CtlsEstimate::new(
        frame, unknowns, form, weighting, solution.x, stages,
    ))
}

/// Iterated weighted LS from `start`, with the Newton solves' budget
/// (`solver.max_iterations`) and the same kind of stopping rule, in the
/// solver's scaled units (`dⱼ = √GNⱼⱼ`, so that 1 is about one standard
/// deviation): the largest step below `gradient_tolerance · (1 + √f)`, what
/// the Newton solver's gradient rule leaves of its last step, or the step
/// below `step_tolerance · (‖d∘x‖ + step_tolerance)`, the Newton solver's
/// step rule (which alone is reachable when the noise is so small that
/// rounding in `x` is many standard deviations).
pub(crate) fn iterated_ls(
    frame: &Frame,
    start: CtlsEstimate,
    weights: LinearWeights,
    solver: &SolverOptions,
    ws: &mut Workspace,
) -> Result<CtlsEstimate> {
    // The same budget as the Newton solves it stands in for.
    let max_iterations = solver.max_iterations.max(1);
    let initial_cost = pseudo_linear_cost(frame, &start);
    let mut current = start;
    let mut termination = Termination::MaxIterations;
    let mut iterations = 0;
    for _ in 0..max_iterations {
        iterations += 1;
        let d = scaling(frame, &current, weights)?;
        let mut next = weighted_ls_step(frame, weights, solver.linear_solver, &current, ws)?;
        let scaled_steps = || {
            next.x
                .iter()
                .zip(&current.x)
                .zip(&d)
                .map(|((a, b), d)| d * (a - b))
        };
        let step = scaled_steps().fold(0.0, |m, s| s.abs().max(m));
        let step_norm = scaled_steps().map(|s| s * s).sum::<f64>().sqrt();
        let x_norm = next
            .x
            .iter()
            .zip(&d)
            .map(|(x, d)| (d * x).powi(2))
            .sum::<f64>()
            .sqrt();
        let f = pseudo_linear_cost(frame, &next);
        next.stages.truncate(current.stages.len());
        current = next;
        if step <= solver.gradient_tolerance * (1.0 + f.sqrt())
            || step_norm <= solver.step_tolerance * (x_norm + solver.step_tolerance)
        {
            termination = Termination::StepTolerance;
            break;
        }
    }
    current.stages.push(StageReport {
        stage: Stage::Baseline,
        pass: 0,
        report: Report::of_iteration(
            termination,
            iterations,
            initial_cost,
            pseudo_linear_cost(frame, &current),
        ),
    });
    Ok(current)
}

/// The Newton solver's scaling of the unknowns for the weighted LS at `at`:
/// `dⱼ = √(2 Σᵢ (∂rᵢ/∂xⱼ)² / vᵢ)`, `vᵢ` the rows' frozen variances.
fn scaling(frame: &Frame, at: &CtlsEstimate, weights: LinearWeights) -> Result<Vec<f64>> {
    let stage = |source| RadarError::Stage {
        stage: "the iterated LS",
        source,
    };
    let model = PseudoLinear::new(frame, at.unknowns.clone(), at.form, &at.x);
    let linear = Linearized::new(&model, &at.x, weights).map_err(stage)?;
    let mut d2 = vec![0.0; at.x.len()];
    ctls_core::for_each_row(&linear, &at.x, ctls_core::Order::Gradient, |i, row| {
        let v = linear.frozen_variance(i, row.perturbation);
        for (&j, g) in row.vars.iter().zip(row.grad_r) {
            d2[j] += 2.0 * g * g / v;
        }
    })
    .map_err(stage)?;
    Ok(d2.into_iter().map(f64::sqrt).collect())
}

/// The CTLS cost of the pseudo-linear equations at `est` (`∞` if it cannot
/// be evaluated).
fn pseudo_linear_cost(frame: &Frame, est: &CtlsEstimate) -> f64 {
    let model = crate::model::pseudo_linear::PseudoLinear::new(frame, est.unknowns.clone(), est.form, &est.x);
    ctls_core::CtlsSolver::new({
        let mut o = SolverOptions::default();
        o.weighting = est.weighting;
        o
    })
    .and_then(|s| s.cost_separable(&model, &est.x))
    .unwrap_or(f64::INFINITY)
}

#[cfg(test)]
mod tests {
    use super::median;

    #[test]
    fn median_by_selection_matches_the_sorted_middle() {
        assert_eq!(median(&mut []), None);
        assert_eq!(median(&mut [3.0]), Some(3.0));
        assert_eq!(median(&mut [4.0, -1.0]), Some(1.5));
        assert_eq!(median(&mut [5.0, 1.0, 4.0, 2.0, 3.0]), Some(3.0));
        assert_eq!(median(&mut [7.0, 2.0, 2.0, 9.0, 2.0, 8.0]), Some(4.5));
        assert_eq!(median(&mut [1.0, 1.0, 1.0, 1.0]), Some(1.0));
    }
}
