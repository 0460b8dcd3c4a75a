//! First guesses and the plain LS start (the seed paper's steps 1 and
//! 2(1)).

use ctls_core::{LinearSolver, LinearWeights, Linearized, SolverOptions, Weighting};

use super::ctls::CtlsEstimate;
use super::{Stage, StageReport};
use crate::error::{RadarError, Result};
use crate::geometry::{Observations, Point};
use crate::model::DoaForm;
use crate::model::pseudo_linear::PseudoLinear;
use crate::state::{RadarState, Unknowns};

/// How the first guess of positions and biases is formed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub enum InitialGuess {
    /// The paper's step 1: every bias zero and each target on its measured
    /// bearing at `R̂_p = (1/2M) Σ_m u_mp`.
    Paper,
    /// Each target on its measured bearing at the median, over
    /// transmitters, of the range at which the bearing meets the bistatic
    /// ellipse `‖r − q_m‖ + ‖r‖ = u_mp`; each range bias then the median
    /// misfit over targets. It needs no pseudo-linear solve, so it stays
    /// usable when that system is badly conditioned (transmitters nearly in
    /// a line with the receiver). The default: from it the CTLS step
    /// needs 4–7 Newton iterations whatever the number of targets, against
    /// 7–57 from the paper's guess (measured on random scenarios of 8 to
    /// 5000 targets).
    #[default]
    AzimuthRay,
}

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

/// The first guess of positions and biases (input frame).
pub fn initial_guess(obs: &Observations, kind: InitialGuess) -> RadarState {
    let frame = obs.frame();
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
    let model = obs.bias_model();
    let range_bias = match kind {
        InitialGuess::AzimuthRay => (0..model.range_bias_count(nm))
            .map(|m| {
                buf.clear();
                buf.extend((0..np).map(|p| frame.u(p)[m] - (rel[p] - frame.q[m]).norm() - rel[p].norm()));
                median(&mut buf).unwrap_or(0.0)
            })
            .collect(),
        InitialGuess::Paper => vec![0.0; model.range_bias_count(nm)],
    };
    RadarState {
        positions: rel.iter().map(|r| r + frame.receiver).collect(),
        azimuth_bias: vec![0.0; model.azimuth_bias_count(np)],
        range_bias,
    }
}

/// The plain LS start: the pseudo-linear equations with their coefficients
/// evaluated at `guess` (`R_p = ‖r_p‖` there), solved by least squares —
/// one Gauss–Newton step from `guess`. The paper's step 2(1) solves it
/// unweighted (`LinearWeights::Unit`), which mixes rows in m² with rows in
/// m; the default here weights each row by its CTLS weight at `guess`.
pub fn ls_start(
    obs: &Observations,
    form: DoaForm,
    weighting: Weighting,
    weights: LinearWeights,
    guess: &RadarState,
) -> Result<CtlsEstimate> {
    ls_start_with(obs, form, weighting, weights, guess, LinearSolver::Auto, true)
}

pub(crate) fn ls_start_with(
    obs: &Observations,
    form: DoaForm,
    weighting: Weighting,
    weights: LinearWeights,
    guess: &RadarState,
    linear_solver: LinearSolver,
    // Off: per-target azimuth biases and their rows left out (see
    // `Unknowns::doa_rows`).
    doa_rows: bool,
) -> Result<CtlsEstimate> {
    let (np, nm) = (obs.target_count(), obs.transmitter_count());
    let unknowns = if doa_rows {
        Unknowns::new(np, nm, obs.bias_model(), true)
    } else {
        Unknowns::without_azimuth_rows(np, nm, obs.bias_model(), true)
    };
    let x0 = unknowns.pack(&guess.restricted_to(unknowns.model), &obs.geometry().receiver);
    weighted_ls_step(
        obs,
        form,
        weighting,
        weights,
        linear_solver,
        &CtlsEstimate::new(
            obs,
            unknowns,
            form,
            weighting,
            x0,
            Vec::new(),
            Err(ctls_core::CovarianceError::NotRequested),
        ),
    )
}

/// One weighted LS solve of the pseudo-linear equations linearised at
/// `at` (its auxiliary ranges included), with weights frozen there.
pub(crate) fn weighted_ls_step(
    obs: &Observations,
    form: DoaForm,
    weighting: Weighting,
    weights: LinearWeights,
    linear_solver: LinearSolver,
    at: &CtlsEstimate,
) -> Result<CtlsEstimate> {
    check_tan(obs, form)?;
    let frame = obs.frame();
    let unknowns = at.unknowns.clone();
    let x0 = &at.x;
    let model = PseudoLinear::new(frame, unknowns.clone(), form, x0);
    let stage = |source| RadarError::Stage {
        stage: "the LS start",
        source,
    };
    let linear = Linearized::new(&model, x0, weights).map_err(stage)?;
    let solver = ctls_core::CtlsSolver::new(SolverOptions {
        covariance: false,
        linear_solver,
        perturbation: false,
        ..Default::default()
    })?;
    let solution = solver.solve_separable(&linear, x0).map_err(stage)?;
    let mut stages = at.stages.clone();
    stages.push(StageReport {
        stage: Stage::LsStart,
        pass: 0,
        report: solution.report,
    });
    Ok(CtlsEstimate::new(
        obs,
        unknowns,
        form,
        weighting,
        solution.x,
        stages,
        Err(ctls_core::CovarianceError::NotRequested),
    ))
}

/// The tan form cannot represent a target due north or south.
pub(crate) fn check_tan(obs: &Observations, form: DoaForm) -> Result<()> {
    if form == DoaForm::Tan {
        let frame = obs.frame();
        for (p, th) in frame.theta.iter().enumerate() {
            if th.cos().abs() < 1e-6 {
                return Err(RadarError::TanSingularity {
                    target: p,
                    azimuth: *th,
                });
            }
        }
    }
    Ok(())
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
