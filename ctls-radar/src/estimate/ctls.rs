//! The CTLS step: Newton on the pseudo-linear equations (the seed paper's
//! §3.1, eq. 14).

use ctls_core::{CovarianceError, SolverOptions, Weighting, Workspace};

use super::{Covariance, Estimate, EstimateReport, Stage, StageReport, exact_cost};
use crate::case::{AngleBias, Case, State};
use crate::error::{RadarError, Result};
use crate::model::DoaForm;
use crate::model::frame::{Frame, PlanarState, PlanarUnknowns as Unknowns, TargetRange};
use crate::model::pseudo_linear::PseudoLinear;
use crate::model::unknowns::Unknowns as CaseUnknowns;

/// The result of the LS start or of the CTLS step on a regular case:
/// positions, biases and the auxiliary ranges `R_p`, which the
/// pseudo-linear system treats as free.
#[derive(Debug, Clone)]
pub struct CtlsEstimate {
    /// The auxiliary ranges `R̂_p` (not forced to equal `‖r̂_p‖`).
    pub auxiliary_range: Vec<f64>,
    /// The solver runs that produced it.
    pub stages: Vec<StageReport>,
    /// The covariance of positions and biases (eq. 16 generalised), when
    /// it was asked for ([`ctls_step`] with `covariance` on).
    pub covariance: Result<Covariance, CovarianceError>,
    pub(crate) planar: PlanarState,
    pub(crate) transmitters: usize,
    pub(crate) x: Vec<f64>,
    pub(crate) unknowns: Unknowns,
    pub(crate) form: DoaForm,
    pub(crate) weighting: Weighting,
}

impl CtlsEstimate {
    pub(crate) fn new(
        frame: &Frame,
        unknowns: Unknowns,
        form: DoaForm,
        weighting: Weighting,
        x: Vec<f64>,
        stages: Vec<StageReport>,
    ) -> Self {
        Self {
            planar: unknowns.unpack(&x, &frame.receiver),
            auxiliary_range: (0..unknowns.targets).map(|p| x[unknowns.range(p)]).collect(),
            stages,
            covariance: Err(CovarianceError::NotRequested),
            transmitters: frame.transmitters(),
            x,
            unknowns,
            form,
            weighting,
        }
    }

    /// Positions and biases.
    pub fn state(&self) -> State {
        self.planar.to_state(self.transmitters)
    }

    /// A start for [`ctls_step`] from positions and biases (`R_p = ‖r_p‖`).
    ///
    /// # Errors
    /// A case that is not regular, a state that does not fit it.
    pub fn from_state(case: &Case, state: &State, form: DoaForm, weighting: Weighting) -> Result<Self> {
        state.check(case)?;
        let frame = Frame::of(case)?;
        let unknowns = Unknowns::new(
            frame.targets(),
            frame.transmitters(),
            frame.biases,
            TargetRange::Auxiliary,
        );
        let planar = PlanarState::of(state, frame.biases);
        let x = unknowns.pack(&planar.restricted_to(frame.biases), &frame.receiver);
        Ok(Self::new(&frame, unknowns, form, weighting, x, Vec::new()))
    }

    /// The estimate as it stands, without re-imposing `R_p = ‖r_p‖`:
    /// positions and biases, the CTLS step's covariance, its stages, and
    /// the exact-model cost of the state (what the dependent LS is compared
    /// against).
    pub fn to_estimate(&self, case: &Case) -> Estimate {
        let state = self.state();
        let cost = exact_cost(case, &state);
        Estimate {
            state,
            covariance: self.covariance.clone(),
            report: EstimateReport::from_stages(self.stages.clone(), true, 1, cost),
            ambiguities: Vec::new(),
            warnings: Vec::new(),
            degrees_of_freedom: crate::identifiability::measurement_counts(case).degrees_of_freedom(),
        }
    }

    /// The DOA form of the equations it was solved with.
    pub fn doa_form(&self) -> DoaForm {
        self.form
    }
}

/// CTLS by safeguarded Newton on the pseudo-linear equations of a regular
/// case, from `start` (usually [`ls_start`](super::ls_start)'s result),
/// with the DOA form and weighting of `start`. The Frobenius Gram matrix,
/// where it depends on the unknowns (tan form), is evaluated at `start`.
///
/// # Errors
/// A case that is not regular, a solve that breaks down.
pub fn ctls_step(case: &Case, start: &CtlsEstimate, options: &SolverOptions) -> Result<CtlsEstimate> {
    let frame = Frame::of(case)?;
    let (mut est, covariance) = CtlsStep { solver: options }.solve(&frame, start, &mut Workspace::new())?;
    est.covariance = covariance.map(|c| {
        // Report positions and biases only: the covariance of the
        // pseudo-linear unknowns re-indexed into the exact layout.
        let keep = keep_without_range(&est.unknowns);
        Covariance::new(c.restrict(&keep), CaseUnknowns::new(case, true))
    });
    Ok(est)
}

/// The CTLS step as a stage of a plan.
#[derive(Debug, Clone, Copy)]
pub(crate) struct CtlsStep<'a> {
    pub solver: &'a SolverOptions,
}

impl CtlsStep<'_> {
    /// The step's estimate (without a covariance: the pipeline never uses
    /// it).
    pub(crate) fn run(
        &self,
        frame: &Frame,
        start: &CtlsEstimate,
        ws: &mut Workspace,
    ) -> Result<CtlsEstimate> {
        let mut solver = self.solver.clone();
        solver.covariance = false;
        Ok(CtlsStep { solver: &solver }.solve(frame, start, ws)?.0)
    }

    fn solve(
        &self,
        frame: &Frame,
        start: &CtlsEstimate,
        ws: &mut Workspace,
    ) -> Result<(CtlsEstimate, Result<ctls_core::Covariance, CovarianceError>)> {
        check_tan(frame, start.form)?;
        let unknowns = start.unknowns.clone();
        let model = PseudoLinear::new(frame, unknowns.clone(), start.form, &start.x);
        let mut options = self.solver.clone();
        options.weighting = start.weighting;
        // The estimated noise is not part of a radar estimate.
        options.perturbation = false;
        let stage = |source| RadarError::Stage {
            stage: "the CTLS step",
            source,
        };
        let solver = ctls_core::CtlsSolver::new(options).map_err(stage)?;
        let solution = solver.solve_separable_in(&model, &start.x, ws).map_err(stage)?;
        let mut stages = start.stages.clone();
        stages.push(StageReport {
            stage: Stage::Ctls,
            pass: 0,
            report: solution.report,
        });
        let est = CtlsEstimate::new(frame, unknowns, start.form, start.weighting, solution.x, stages);
        Ok((est, solution.covariance))
    }
}

/// The indices of the pseudo-linear unknowns other than the `R_p`, in the
/// order of the exact layout.
fn keep_without_range(u: &Unknowns) -> Vec<usize> {
    let mut keep = Vec::with_capacity(u.len() - u.targets);
    for p in 0..u.targets {
        keep.push(u.x(p));
        keep.push(u.y(p));
        if let (AngleBias::PerTarget, Some(i)) = (u.model.azimuth, u.azimuth_bias(p)) {
            keep.push(i);
        }
    }
    keep.extend(u.shared_start()..u.len());
    keep
}

/// The tan form cannot represent a target due north or south.
pub(crate) fn check_tan(frame: &Frame, form: DoaForm) -> Result<()> {
    if form == DoaForm::Tan {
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
