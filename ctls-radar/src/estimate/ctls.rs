//! The CTLS step: Newton on the pseudo-linear equations (the seed paper's
//! §3.1, eq. 14).

use ctls_core::{CovarianceError, SolverOptions, Weighting, Workspace};

use super::{Stage, StageReport};
use crate::covariance::RadarCovariance;
use crate::error::{RadarError, Result};
use crate::geometry::Observations;
use crate::model::DoaForm;
use crate::model::pseudo_linear::PseudoLinear;
use crate::state::{RadarState, TargetRange, Unknowns};

/// The result of the LS start or of the CTLS step: positions, biases and
/// the auxiliary ranges `R_p`, which the pseudo-linear system treats as
/// free.
#[derive(Debug, Clone)]
pub struct CtlsEstimate {
    /// Positions (input frame) and biases.
    pub state: RadarState,
    /// The auxiliary ranges `R̂_p` (not forced to equal `‖r̂_p‖`).
    pub auxiliary_range: Vec<f64>,
    /// The solver runs that produced it.
    pub stages: Vec<StageReport>,
    /// The covariance of positions and biases (eq. 16 generalised).
    pub covariance: Result<RadarCovariance, CovarianceError>,
    pub(crate) x: Vec<f64>,
    pub(crate) unknowns: Unknowns,
    pub(crate) form: DoaForm,
    pub(crate) weighting: Weighting,
}

impl CtlsEstimate {
    pub(crate) fn new(
        obs: &Observations,
        unknowns: Unknowns,
        form: DoaForm,
        weighting: Weighting,
        x: Vec<f64>,
        stages: Vec<StageReport>,
        covariance: Result<RadarCovariance, CovarianceError>,
    ) -> Self {
        let receiver = obs.geometry().receiver;
        Self {
            state: unknowns.unpack(&x, &receiver),
            auxiliary_range: (0..unknowns.targets).map(|p| x[unknowns.range(p)]).collect(),
            stages,
            covariance,
            x,
            unknowns,
            form,
            weighting,
        }
    }

    /// A start for [`ctls_step`] from positions and biases (`R_p = ‖r_p‖`);
    /// an error if `state` does not fit `obs` ([`RadarState::check`]).
    pub fn from_state(
        obs: &Observations,
        state: &RadarState,
        form: DoaForm,
        weighting: Weighting,
    ) -> Result<Self> {
        state.check("state", obs.target_count(), obs.transmitter_count())?;
        let unknowns = Unknowns::new(
            obs.target_count(),
            obs.transmitter_count(),
            obs.bias_model(),
            TargetRange::Auxiliary,
        );
        let x = unknowns.pack(&state.restricted_to(obs.bias_model()), &obs.geometry().receiver);
        Ok(Self::new(
            obs,
            unknowns,
            form,
            weighting,
            x,
            Vec::new(),
            Err(CovarianceError::NotRequested),
        ))
    }

    /// The estimate as it stands, without re-imposing `R_p = ‖r_p‖`:
    /// positions and biases, the CTLS step's covariance, its stages, and
    /// the exact-model cost of the state (what the dependent LS is compared
    /// against).
    pub fn to_estimate(&self, obs: &Observations) -> super::Estimate {
        let cost = super::exact_cost(obs, &self.state);
        super::Estimate {
            state: self.state.clone(),
            covariance: self.covariance.clone(),
            report: super::EstimateReport::from_stages(self.stages.clone(), true, 1, cost),
            ambiguities: Vec::new(),
        }
    }

    /// The DOA form of the equations it was solved with.
    pub fn doa_form(&self) -> DoaForm {
        self.form
    }
}

/// CTLS by safeguarded Newton on the pseudo-linear equations, from `start`
/// (usually [`ls_start`](super::ls_start)'s result), with the DOA form and
/// weighting of `start`. The Frobenius Gram matrix, where it depends on the
/// unknowns (tan form), is evaluated at `start`.
pub fn ctls_step(obs: &Observations, start: &CtlsEstimate, options: &SolverOptions) -> Result<CtlsEstimate> {
    CtlsStep { solver: options }.run(obs, start, &mut Workspace::new())
}

/// The CTLS step as a stage of a plan.
#[derive(Debug, Clone, Copy)]
pub(crate) struct CtlsStep<'a> {
    pub solver: &'a SolverOptions,
}

impl CtlsStep<'_> {
    pub(crate) fn run(
        &self,
        obs: &Observations,
        start: &CtlsEstimate,
        ws: &mut Workspace,
    ) -> Result<CtlsEstimate> {
        check_tan(obs, start.form)?;
        let frame = obs.frame();
        let unknowns = start.unknowns.clone();
        let model = PseudoLinear::new(frame, unknowns.clone(), start.form, &start.x);
        let mut options = self.solver.clone();
        options.weighting = start.weighting;
        // The estimated noise is not part of a radar estimate.
        options.perturbation = false;
        let solver = ctls_core::CtlsSolver::new(options).map_err(|source| RadarError::Stage {
            stage: "the CTLS step",
            source,
        })?;
        let solution = solver
            .solve_separable_in(&model, &start.x, ws)
            .map_err(|source| RadarError::Stage {
                stage: "the CTLS step",
                source,
            })?;
        let exact_layout = Unknowns {
            auxiliary_range: false,
            ..unknowns.clone()
        };
        let covariance = solution.covariance.map(|c| {
            // Report positions and biases only: re-index the covariance of the
            // pseudo-linear unknowns into the exact layout.
            let keep = keep_without_range(&unknowns);
            RadarCovariance::new(subset(&c, &keep), exact_layout, None)
        });
        let mut stages = start.stages.clone();
        stages.push(StageReport {
            stage: Stage::Ctls,
            pass: 0,
            report: solution.report,
        });
        Ok(CtlsEstimate::new(
            obs,
            unknowns,
            start.form,
            start.weighting,
            solution.x,
            stages,
            covariance,
        ))
    }
}

/// The indices of the pseudo-linear unknowns other than the `R_p`, in the
/// order of the exact layout.
fn keep_without_range(u: &Unknowns) -> Vec<usize> {
    let mut keep = Vec::with_capacity(u.len() - u.targets);
    for p in 0..u.targets {
        keep.push(u.x(p));
        keep.push(u.y(p));
        if let (crate::geometry::AzimuthBias::PerTarget, Some(i)) = (u.model.azimuth, u.azimuth_bias(p)) {
            keep.push(i);
        }
    }
    keep.extend(u.shared_start()..u.len());
    keep
}

fn subset(c: &ctls_core::Covariance, keep: &[usize]) -> ctls_core::Covariance {
    c.restrict(keep)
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
