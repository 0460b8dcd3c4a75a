//! The estimator of a [`Detections`] case: identifiability on what is
//! present, a block-coordinate start, safeguarded Newton on the exact
//! model, the mirror rule, and the covariance; the Cramér–Rao bound.

use ctls_core::{CovarianceError, CtlsError, Curvature, SolverOptions, Termination, Weighting, Workspace};
use nalgebra::{Matrix3, SymmetricEigen, Vector3};

use super::model::{DetectionModel, DetectionUnknowns, Kind, median};
use super::pseudo_linear::{linear_start, robust_weights};
use super::robust::Loss;
use super::{Altitude, DetectionState, Detections, Dimension, Point3};
use crate::error::{RadarError, Result};
use crate::estimate::{EstimateReport, MIRROR_COST_THRESHOLD, Stage, StageReport};
use crate::geometry::wrap_angle;

/// Options of [`locate_detections`].
#[derive(Debug, Clone)]
#[non_exhaustive]
pub struct DetectionOptions {
    /// The Newton solver's options (the weighting is always maximum
    /// likelihood).
    pub solver: SolverOptions,
    /// Report a 2D target whose mirror image fits within
    /// [`MIRROR_COST_THRESHOLD`] in [`DetectionEstimate::ambiguities`]
    /// instead of failing with [`RadarError::Ambiguous`]. (In 3D the
    /// above-plane image is always reported, with a warning.)
    pub allow_ambiguous: bool,
    /// Rounds of the block-coordinate start (each target re-fitted alone,
    /// then every bias set to the median misfit). Default 4.
    pub start_rounds: usize,
    /// After the pseudo-linear LS start, Newton on the CTLS cost of the
    /// same equations (the paper's step 2, docs/radar.md §9). Default off:
    /// the ML solve from the LS start reaches the same minimum.
    pub ctls_step: bool,
    /// Solve the exact model by ML (default on). Off: the start (LS, or LS
    /// and CTLS) is the estimate, with the exact model's covariance there
    /// (the rules for mirror images and restarts need the ML solve, and are
    /// off with it).
    pub ml_refinement: bool,
    /// The loss on the whitened residuals (default the plain `e²`). A
    /// robust one is minimised by IRLS after the first ML solve; the
    /// restarts, which judge a basin by the χ² of the plain cost, are not
    /// tried under it (module docs of `robust`).
    pub loss: Loss,
}

impl Default for DetectionOptions {
    fn default() -> Self {
        Self {
            solver: SolverOptions::default(),
            allow_ambiguous: false,
            start_rounds: 4,
            ctls_step: false,
            ml_refinement: true,
            loss: Loss::Linear,
        }
    }
}

/// A target whose mirror image fits almost as well.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct MirrorChoice {
    /// The target.
    pub target: usize,
    /// The other image (case frame, m).
    pub alternative: Point3,
    /// The other image's cost less the reported one's: of the whole
    /// configuration when every target is mirrored with the biases
    /// re-fitted, else of the target's own measurements with the shared
    /// biases held at the estimate; under a robust loss, of `Σ ρ`. In 3D the
    /// reported image is the one above the sensors' plane even when the
    /// other fits marginally better; this is then clamped at 0 and the
    /// warning gives the signed value.
    pub cost_increase: f64,
}

/// The first-order covariance of a [`Detections`] estimate (or its
/// Cramér–Rao bound), by target and by bias. Positions in m, angle biases
/// in rad, range biases in m.
#[derive(Debug, Clone)]
pub struct DetectionCovariance {
    inner: ctls_core::Covariance,
    unknowns: DetectionUnknowns,
    widened: Vec<(usize, Matrix3<f64>)>,
    /// Per target, for a spent azimuth and elevation: `σ²` and the angle's
    /// gradient in the position, for `Var(bias) = σ² + ∇ᵀ Σ_p ∇` (the
    /// angle's noise is independent of the rows that fix the position).
    recovered: Vec<[Option<SpentAngle>; 2]>,
    /// Per target held on a surface of constant ellipsoid height: the
    /// surface's slopes `(ζ_x, ζ_y)` at the point, whose `z` varies with
    /// `(x, y)` by `J = [I; ∇ζᵀ]`.
    slopes: Vec<Option<[f64; 2]>>,
}

/// A spent angle's noise variance and its gradient in the position.
type SpentAngle = (f64, Vector3<f64>);

impl DetectionCovariance {
    /// The 3×3 covariance of target `p`'s position; the rows of a known
    /// coordinate (`z` in 2D or under an exact altitude in a local frame)
    /// are zero. On a surface of constant ellipsoid height (an exact
    /// altitude in a geodetic frame) it is `J C Jᵀ` with `J = [I; ∇ζᵀ]`:
    /// singular across the surface, not along `z`.
    pub fn position(&self, p: usize) -> Matrix3<f64> {
        let idx = self.unknowns.position_indices(p);
        let mut c = Matrix3::zeros();
        for (a, i) in idx.clone().enumerate() {
            for (b, j) in idx.clone().enumerate() {
                c[(a, b)] = self.inner.get(i, j);
            }
        }
        if let Some([zx, zy]) = self.slopes.get(p).copied().flatten() {
            for a in 0..2 {
                c[(2, a)] = zx * c[(0, a)] + zy * c[(1, a)];
                c[(a, 2)] = c[(2, a)];
            }
            c[(2, 2)] = zx * c[(2, 0)] + zy * c[(2, 1)];
        }
        self.widened
            .iter()
            .filter(|(q, _)| *q == p)
            .fold(c, |c, (_, extra)| c + extra)
    }

    /// `√trace` of target `p`'s position covariance (m).
    pub fn position_rms(&self, p: usize) -> f64 {
        self.position(p).trace().max(0.0).sqrt()
    }

    /// Standard deviation of the azimuth bias that applies to target `p`
    /// (0 when there is none).
    pub fn azimuth_bias_std(&self, p: usize) -> f64 {
        self.angle_bias_std(p, 0, self.unknowns.azimuth_bias(p))
    }

    /// Standard deviation of the elevation bias that applies to target `p`.
    pub fn elevation_bias_std(&self, p: usize) -> f64 {
        self.angle_bias_std(p, 1, self.unknowns.elevation_bias(p))
    }

    fn angle_bias_std(&self, p: usize, k: usize, unknown: Option<usize>) -> f64 {
        if let Some((var, g)) = self.recovered.get(p).and_then(|r| r[k]) {
            return (var + g.dot(&(self.position(p) * g))).max(0.0).sqrt();
        }
        unknown.map_or(0.0, |i| self.inner.std_dev(i))
    }

    /// Standard deviation of transmitter `m`'s range bias (`None` when it
    /// is not an unknown).
    pub fn range_bias_std(&self, m: usize) -> Option<f64> {
        self.unknowns.range_bias(m).map(|i| self.inner.std_dev(i))
    }

    /// The covariance in the solver's unknowns.
    pub fn core(&self) -> &ctls_core::Covariance {
        &self.inner
    }
}

/// The estimate of a [`Detections`] case.
#[derive(Debug, Clone)]
#[non_exhaustive]
pub struct DetectionEstimate {
    /// Positions and biases.
    pub state: DetectionState,
    /// The inverse Fisher information at the estimate; an ambiguous 2D
    /// target's position covariance includes the spread to its other image.
    pub covariance: std::result::Result<DetectionCovariance, CovarianceError>,
    /// How the solve ran.
    pub report: EstimateReport,
    /// Targets with a second image that fits almost as well.
    pub ambiguities: Vec<MirrorChoice>,
    /// What a user should know (an above-plane choice, a transmitter with
    /// no range sum), one sentence each.
    pub warnings: Vec<String>,
    /// `measurements − unknowns`: the χ² degrees of freedom of the cost.
    pub degrees_of_freedom: usize,
}

/// The number of present measurements and of unknowns of a case.
pub fn detection_counts(case: &Detections) -> (usize, usize) {
    let model = DetectionModel::new(case);
    (
        ctls_core::SeparableProblem::equations(&model),
        model.unknowns.len(),
    )
}

/// Checks, target by target, that the measurements present can fix the
/// position, then the totals. The error names the target and what it
/// lacks.
fn check_counts(model: &DetectionModel<'_>) -> Result<()> {
    let case = model.case();
    let u = &model.unknowns;
    for (p, t) in case.targets().iter().enumerate() {
        let rows = model.target_rows(p);
        let bearing = rows.iter().filter(|s| !u.own_angle_bias(p, s.kind)).count();
        let need = u.position_count(p);
        if bearing < need {
            let present = t.bistatic_range.iter().filter(|v| v.is_some()).count();
            let angle = |name: &str, have: bool, own: bool| match (have, own) {
                (false, _) => format!("no {name}"),
                (true, true) => format!("an {name} spent on its own bias"),
                (true, false) => format!("an {name}"),
            };
            let mut what = vec![
                format!("{present} of {} range sums", case.transmitter_count()),
                angle("azimuth", t.azimuth.is_some(), u.spent(p, Kind::Azimuth)),
            ];
            if case.dimension() == Dimension::Three {
                what.push(angle(
                    "elevation",
                    t.elevation.is_some(),
                    u.spent(p, Kind::Elevation),
                ));
                what.push(
                    match t.altitude {
                        None => "no altitude",
                        Some(Altitude::Exact(_)) => "an exact altitude",
                        Some(Altitude::Measured(_)) => "a measured altitude",
                    }
                    .to_string(),
                );
            }
            return Err(RadarError::DegenerateGeometry {
                reason: format!(
                    "targets[{p}]: {bearing} measurement(s) bear on its {need} position unknowns ({}); \
                     it needs at least {need}",
                    what.join(", ")
                ),
            });
        }
    }
    let (n, l) = (ctls_core::SeparableProblem::equations(model), u.len());
    if n < l {
        return Err(RadarError::TooFewMeasurements {
            measurements: n,
            unknowns: l,
            model: "the exact model on the measurements present",
        });
    }
    Ok(())
}

/// Candidate first positions of target `p` (relative): along its measured
/// direction, or a fan of directions where an angle is missing, each at
/// the median range where the ray meets the bistatic ellipsoids.
fn candidates(model: &DetectionModel<'_>, p: usize) -> Vec<Vector3<f64>> {
    use std::f64::consts::PI;
    let case = model.case();
    let t = &case.targets()[p];
    let rx = *case.receiver();
    let q: Vec<Vector3<f64>> = case.transmitters().iter().map(|q| q - rx).collect();
    let azimuths: Vec<f64> = match t.azimuth {
        Some(a) => vec![a.value],
        None => (0..8).map(|k| f64::from(k) * PI / 4.0).collect(),
    };
    let z_known = model.unknowns.z_fixed[p].or(match t.altitude {
        Some(Altitude::Exact(a)) if case.surface().is_some() => Some(model.altitude_as_z(a)),
        Some(Altitude::Measured(a)) if case.surface().is_some() => Some(model.altitude_as_z(a.value)),
        Some(Altitude::Measured(a)) => Some(a.value - rx.z),
        _ => None,
    });
    let elevations: Vec<Option<f64>> = match (case.dimension(), t.elevation) {
        (Dimension::Two, _) => vec![Some(0.0)],
        (_, Some(e)) => vec![Some(e.value)],
        // The height fixes the elevation once the range is known.
        (_, None) if z_known.is_some() => vec![None],
        // Echoes come from the sky.
        (_, None) => vec![Some(0.05), Some(0.3), Some(0.8)],
    };
    let floor = 10.0 + 0.1 * q.iter().map(|v| v.norm()).fold(0.0, f64::max);
    let mut out = Vec::new();
    let mut buf = Vec::new();
    for &az in &azimuths {
        for &el in &elevations {
            // A direction with an unknown elevation starts horizontal and is
            // lifted to the known height below.
            let e0 = el.unwrap_or(0.0);
            let e = Vector3::new(az.cos() * e0.cos(), az.sin() * e0.cos(), e0.sin());
            buf.clear();
            for (m, u) in t.bistatic_range.iter().enumerate() {
                if let Some(u) = u {
                    // ‖t e − q‖ + t = u  ⇔  t = (u² − ‖q‖²) / (2(u − qᵀe)).
                    let denom = 2.0 * (u.value - q[m].dot(&e));
                    let s = (u.value * u.value - q[m].norm_squared()) / denom;
                    if denom > 0.0 && s > 0.0 && s.is_finite() {
                        buf.push(s);
                    }
                }
            }
            let range = median(&mut buf).unwrap_or(floor).max(floor);
            let mut r = e * range;
            if el.is_none()
                && let Some(z) = z_known
            {
                let h = (range * range - z * z).max(floor * floor).sqrt();
                r = Vector3::new(az.cos() * h, az.sin() * h, z);
            }
            // On its surface where the exact altitude holds it there.
            if model.unknowns.on_surface(p) {
                r = model.unknowns.complete(p, r);
            }
            out.push(r);
        }
    }
    out
}

/// Sets every bias of `x` to the median misfit of the rows it enters,
/// positions held.
fn update_biases(model: &DetectionModel<'_>, x: &mut [f64]) {
    let u = &model.unknowns;
    let n = u.len();
    let mut misfits: Vec<Vec<f64>> = vec![Vec::new(); n];
    let shared = u.layout().shared_start();
    for p in 0..u.targets() {
        let r = u.position(p, x);
        for s in model.target_rows(p) {
            if let Some(i) = model.bias_of(p, s.kind) {
                // The residual at zero bias is the misfit the bias explains.
                let res = model.terms(s, &r, 0.0).residual;
                misfits[i].push(res);
            }
        }
    }
    for (i, v) in misfits.iter_mut().enumerate() {
        if i < shared && v.len() == 1 {
            x[i] = v[0];
        } else if let Some(m) = median(v) {
            x[i] = m;
        }
    }
}

/// Re-fits every target alone, the biases of `x` held, from its current
/// position and from its ray candidates; keeps the best fit.
fn refit_targets(model: &DetectionModel<'_>, x: &mut [f64], from_candidates: bool, iterations: usize) {
    let u = &model.unknowns;
    for p in 0..u.targets() {
        let here = u.position(p, x);
        let mut best = model.fit_target(p, here, x, iterations);
        if from_candidates {
            for c in candidates(model, p) {
                let fit = model.fit_target(p, c, x, iterations);
                if fit.1 < best.1 {
                    best = fit;
                }
            }
        }
        if best.1.is_finite() {
            for (k, i) in u.position_indices(p).enumerate() {
                x[i] = best.0[k];
            }
        }
    }
}

/// The pseudo-linear LS start ([`linear_start`]) from each target's ray,
/// its angle biases then set to their misfits; `None` where that system is
/// too small or singular for the rows present.
fn pseudo_linear_start(
    model: &DetectionModel<'_>,
    ctls: bool,
    loss: Loss,
    ws: &mut Workspace,
) -> Option<(Vec<f64>, Option<ctls_core::Report>)> {
    let u = &model.unknowns;
    let rays: Vec<Vector3<f64>> = (0..u.targets())
        .map(|p| {
            let c = candidates(model, p);
            c[c.len() / 2]
        })
        .collect();
    let ls = linear_start(model, &rays, ctls, loss, ws)?;
    let mut x = vec![0.0; u.len()];
    for (p, r) in ls.positions.iter().enumerate() {
        for (k, i) in u.position_indices(p).enumerate() {
            x[i] = r[k];
        }
    }
    update_biases(model, &mut x);
    for (m, d) in ls.range_bias.iter().enumerate() {
        if let (Some(i), Some(d)) = (u.range_bias(m), d) {
            x[i] = *d;
        }
    }
    Some((x, ls.ctls))
}

/// The block-coordinate start: each target fitted alone from its ray
/// candidates, biases set to their median misfits, repeated `rounds`
/// times (the candidates tried again in each round, against the better
/// biases).
fn coordinate_start(model: &DetectionModel<'_>, rounds: usize) -> Vec<f64> {
    let u = &model.unknowns;
    let mut x = vec![0.0; u.len()];
    for p in 0..u.targets() {
        let best = candidates(model, p)
            .into_iter()
            .map(|c| model.fit_target(p, c, &x, 30))
            .min_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((r, _)) = best {
            for (k, i) in u.position_indices(p).enumerate() {
                x[i] = r[k];
            }
        }
    }
    update_biases(model, &mut x);
    for _ in 1..rounds.max(1) {
        refit_targets(model, &mut x, true, 20);
        update_biases(model, &mut x);
    }
    x
}

/// Whether a cost is beyond any plausible χ² draw with `dof` degrees of
/// freedom (ten standard deviations above the mean, and 25 more for small
/// `dof`): the solve ended in another basin.
fn implausible(cost: f64, dof: usize) -> bool {
    let nu = dof as f64;
    !(cost <= nu + 10.0 * (2.0 * nu).sqrt() + 25.0)
}

fn solve(
    model: &DetectionModel<'_>,
    x0: &[f64],
    options: &SolverOptions,
    ws: &mut Workspace,
) -> Result<ctls_core::Solution> {
    let stage = |source| RadarError::Stage {
        stage: "the ML solve",
        source,
    };
    let mut o = options.clone();
    o.weighting = Weighting::MaximumLikelihood;
    o.perturbation = false;
    let solver = ctls_core::CtlsSolver::new(o.clone()).map_err(stage)?;
    let first = solver.solve_separable_in(model, x0, ws).map_err(stage)?;
    if first.report.termination != Termination::MaxIterations || o.curvature == Curvature::GaussNewton {
        return Ok(first);
    }
    // A long curved valley (a barely determined direction, typically many
    // measurements missing) where the damped Newton steps stay short:
    // Gauss–Newton, whose curvature is never indefinite, walks it, and
    // Newton finishes from there.
    let mut gn = o.clone();
    gn.curvature = Curvature::GaussNewton;
    let walked = ctls_core::CtlsSolver::new(gn)
        .map_err(stage)?
        .solve_separable_in(model, &first.x, ws)
        .map_err(stage)?;
    let last = solver.solve_separable_in(model, &walked.x, ws).map_err(stage)?;
    let mut best = if last.cost <= first.cost { last } else { first };
    best.report.iterations += walked.report.iterations;
    Ok(best)
}

/// Adds an ML solve's report to the stages run.
fn record(stages: &mut Vec<StageReport>, report: &ctls_core::Report) {
    stages.push(StageReport {
        stage: Stage::MaximumLikelihood,
        pass: stages.len(),
        report: report.clone(),
    });
}

/// The plane (3D) or line (2D) that best fits the receiver and the
/// transmitters, as a point and a unit normal (upward in 3D).
fn sensors_plane(case: &Detections) -> (Point3, Vector3<f64>) {
    let sensors = || std::iter::once(case.receiver()).chain(case.transmitters());
    let n = (case.transmitter_count() + 1) as f64;
    let c = sensors().fold(Point3::zeros(), |a, q| a + q) / n;
    let mut s = Matrix3::zeros();
    for q in sensors() {
        let d = q - c;
        s += d * d.transpose();
    }
    if case.dimension() == Dimension::Two {
        // The line's normal in the plane: the minor axis of the 2D scatter.
        s[(2, 2)] = f64::INFINITY;
        s[(0, 2)] = 0.0;
        s[(2, 0)] = 0.0;
        s[(1, 2)] = 0.0;
        s[(2, 1)] = 0.0;
        let bearing = 0.5 * (2.0 * s[(0, 1)]).atan2(s[(0, 0)] - s[(1, 1)]);
        return (c, Vector3::new(-bearing.sin(), bearing.cos(), 0.0));
    }
    let eig = SymmetricEigen::new(s);
    let k = eig.eigenvalues.imin();
    let mut normal: Vector3<f64> = eig.eigenvectors.column(k).into_owned();
    if normal.z < 0.0 {
        normal = -normal;
    }
    (c, normal)
}

/// Whether `b` is another answer than `a` in the metric of `cov` (the
/// 99.9 % point of χ² with 3 degrees of freedom), or, without a
/// covariance, more than a millionth of the range apart.
fn distinct(a: &Vector3<f64>, b: &Vector3<f64>, cov: Option<Matrix3<f64>>) -> bool {
    let d = b - a;
    if let Some(c) = cov {
        let reg = c + Matrix3::identity() * (1e-12 * c.trace().max(1e-300));
        if let Some(ch) = reg.cholesky() {
            return d.dot(&ch.solve(&d)) > 16.27;
        }
    }
    d.norm() > 1e-6 * (1.0 + a.norm())
}

/// The covariance from a solution, or the error a singular one means.
fn covariance_of(
    solution: &std::result::Result<ctls_core::Covariance, CovarianceError>,
    unknowns: &DetectionUnknowns,
    x: &[f64],
) -> std::result::Result<DetectionCovariance, CovarianceError> {
    solution.clone().map(|inner| DetectionCovariance {
        inner,
        unknowns: unknowns.clone(),
        widened: Vec::new(),
        recovered: Vec::new(),
        slopes: surface_slopes(unknowns, x),
    })
}

/// Per target on a surface of constant ellipsoid height, its slopes at `x`.
fn surface_slopes(u: &DetectionUnknowns, x: &[f64]) -> Vec<Option<[f64; 2]>> {
    (0..u.targets())
        .map(|p| u.surface_in(p, x).map(|s| s.grad))
        .collect()
}

/// The spent angle biases of `state` recovered from its positions —
/// `Δ = measured − model`, which zeroes their rows — and, per target, the
/// angle variances and gradients their variances need.
fn recover_spent_biases(
    model: &DetectionModel<'_>,
    state: &mut DetectionState,
) -> Vec<[Option<SpentAngle>; 2]> {
    let case = model.case();
    let u = &model.unknowns;
    let rx = *case.receiver();
    (0..u.targets())
        .map(|p| {
            let t = &case.targets()[p];
            let r = state.positions[p] - rx;
            let (x, y, z) = (r.x, r.y, r.z);
            let s2 = x * x + y * y;
            let (s, r2) = (s2.sqrt(), s2 + z * z);
            let mut out = [None, None];
            if let Some(a) = t.azimuth.filter(|_| u.spent(p, Kind::Azimuth)) {
                state.azimuth_bias[p] = wrap_angle(a.value - y.atan2(x));
                out[0] = Some((a.std * a.std, Vector3::new(-y / s2, x / s2, 0.0)));
            }
            if let Some(e) = t.elevation.filter(|_| u.spent(p, Kind::Elevation)) {
                state.elevation_bias[p] = wrap_angle(e.value - z.atan2(s));
                let g = Vector3::new(-z * x / (s * r2), -z * y / (s * r2), s / r2);
                out[1] = Some((e.std * e.std, g));
            }
            out
        })
        .collect()
}

/// A target with a second image that fits within the threshold.
struct MirrorFinding {
    target: usize,
    /// Its reflection through the sensors' plane (else another position
    /// its own measurements do not rule out).
    mirror: bool,
    /// The other image, receiver-relative.
    alternative: Vector3<f64>,
    /// Its cost less the reported image's (negative in 3D when the
    /// below-plane image fits better but the above one is reported).
    cost_increase: f64,
}

/// The reflection of the relative position `r` through the sensors'
/// plane (line in 2D), and the signed distance of `r` from it.
fn reflect(r: &Vector3<f64>, rx: &Point3, (centre, normal): (Point3, Vector3<f64>)) -> (Vector3<f64>, f64) {
    let side = (r + rx - centre).dot(&normal);
    (r - normal * (2.0 * side), side)
}

/// A target's bare reflection further than this above its cost is not
/// re-fitted (about 300σ per range sum: no fit from there comes back
/// within the threshold).
const BARE_REFLECTION_GATE: f64 = 1e6;

/// A whole reflected configuration, its biases re-fitted in closed form,
/// further than this above the estimate is not solved again (the gate of
/// the 2D rule, docs/radar.md §8: images that turned out within the
/// threshold started at most 58 up).
const REFLECTION_GATE: f64 = 1e3;

/// The mirror rule (module docs of `crate::estimate::ambiguity` and
/// docs/radar.md §8): every target reflected at once with the biases
/// re-solved (the images of a whole configuration, which the biases can
/// follow), then each remaining target alone with the biases held. In 2D
/// the better-fitting configuration is kept; in 3D the one with more
/// targets above the sensors' plane.
///
/// Under a robust loss `model` is the IRLS's last weighted model, on which
/// the other images are searched for, and `plain` the unweighted one: a
/// cost increase is then one of `Σ ρ`, the cost the estimate minimises,
/// with each single target's other image fitted under that loss too.
fn settle_mirrors(
    model: &DetectionModel<'_>,
    plain: &DetectionModel<'_>,
    solution: &mut ctls_core::Solution,
    stages: &mut Vec<StageReport>,
    plane: (Point3, Vector3<f64>),
    options: &DetectionOptions,
    ws: &mut Workspace,
) -> Result<Vec<MirrorFinding>> {
    let u = &model.unknowns;
    let case = model.case();
    let rx = *case.receiver();
    let three = case.dimension() == Dimension::Three;
    let threshold = MIRROR_COST_THRESHOLD;
    let above = |x: &[f64], p: usize| reflect(&u.position(p, x), &rx, plane).1 >= 0.0;
    let loss = options.loss;
    let total = |x: &[f64]| {
        (0..u.targets())
            .map(|p| model.target_cost(p, &u.position(p, x), x))
            .sum::<f64>()
    };
    let target_cost = |p: usize, r: &Vector3<f64>, x: &[f64]| {
        if loss.is_linear() {
            model.target_cost(p, r, x)
        } else {
            plain.target_robust_cost(p, r, x, loss)
        }
    };
    // A configuration's cost under the loss (the plain loss: the solver's).
    let loss_total = |x: &[f64]| {
        (0..u.targets())
            .map(|p| target_cost(p, &u.position(p, x), x))
            .sum::<f64>()
    };
    let fit_target = |p: usize, start: Vector3<f64>, x: &[f64]| {
        if loss.is_linear() {
            model.fit_target(p, start, x, 50)
        } else {
            plain.fit_target_robust(p, start, x, loss)
        }
    };
    let position_cov = |sol: &ctls_core::Solution, p: usize| {
        covariance_of(&sol.covariance, u, &sol.x).ok().map(|c| {
            let mut c = c.position(p);
            // A known coordinate has zero variance: compare in the free ones.
            for k in 0..3 {
                if c[(k, k)] == 0.0 {
                    c[(k, k)] = 1e-18;
                }
            }
            c
        })
    };
    let mut findings = Vec::new();
    // The whole configuration mirrored, the biases re-fitted to it.
    let mut xm = solution.x.clone();
    for p in 0..u.targets() {
        let (r, _) = reflect(&u.position(p, &solution.x), &rx, plane);
        for (k, i) in u.position_indices(p).enumerate() {
            xm[i] = r[k];
        }
    }
    update_biases(model, &mut xm);
    if total(&xm) - total(&solution.x) < REFLECTION_GATE {
        let other = solve(model, &xm, &options.solver, ws)?;
        let moved: Vec<usize> = (0..u.targets())
            .filter(|&p| {
                distinct(
                    &u.position(p, &solution.x),
                    &u.position(p, &other.x),
                    position_cov(solution, p),
                )
            })
            .collect();
        let d = if loss.is_linear() {
            other.cost - solution.cost
        } else {
            loss_total(&other.x) - loss_total(&solution.x)
        };
        if !moved.is_empty() && d < threshold && other.report.termination.converged() {
            record(stages, &other.report);
            let count_above = |x: &[f64]| moved.iter().filter(|&&p| above(x, p)).count();
            let keep_other = if three {
                let (a, b) = (count_above(&other.x), count_above(&solution.x));
                a > b || (a == b && d < 0.0)
            } else {
                d < 0.0
            };
            // `alt` is the configuration not reported.
            let alt = if keep_other {
                std::mem::replace(solution, other)
            } else {
                other
            };
            let dc = if keep_other { -d } else { d };
            for &p in &moved {
                findings.push(MirrorFinding {
                    target: p,
                    mirror: true,
                    alternative: u.position(p, &alt.x),
                    cost_increase: dc,
                });
            }
        }
    }
    // Each target alone, the biases held.
    let mut x = solution.x.clone();
    let mut swapped = false;
    let mut single = Vec::new();
    for p in 0..u.targets() {
        if findings.iter().any(|f| f.target == p) {
            continue;
        }
        let r = u.position(p, &x);
        let (reflected, side) = reflect(&r, &rx, plane);
        let here = target_cost(p, &r, &x);
        if !(target_cost(p, &reflected, &x) - here < BARE_REFLECTION_GATE) {
            continue;
        }
        let (other, cost) = fit_target(p, reflected, &x);
        let dc = cost - here;
        if !(dc < threshold && distinct(&r, &other, position_cov(solution, p))) {
            continue;
        }
        let swap = if three { side < 0.0 } else { dc < 0.0 };
        if swap {
            for (k, i) in u.position_indices(p).enumerate() {
                x[i] = other[k];
            }
            swapped = true;
            single.push((p, r, -dc));
        } else {
            single.push((p, other, dc));
        }
    }
    // A target whose measurements barely outnumber its position unknowns
    // can sit in a long valley of the cost (half its range sums missing,
    // its azimuth spent on its own bias): its measured ray, re-fitted with
    // the biases held, may land far from the estimate and fit as well.
    let mut others = Vec::new();
    for p in 0..u.targets() {
        let bearing = model
            .target_rows(p)
            .iter()
            .filter(|s| !u.own_angle_bias(p, s.kind))
            .count();
        if bearing > u.position_count(p) + 2
            || findings.iter().any(|f| f.target == p)
            || single.iter().any(|f| f.0 == p)
        {
            continue;
        }
        let r = u.position(p, &x);
        let here = target_cost(p, &r, &x);
        let best = candidates(model, p)
            .into_iter()
            .map(|c| fit_target(p, c, &x))
            .filter(|(o, c)| c - here < threshold && distinct(&r, o, position_cov(solution, p)))
            .min_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((other, cost)) = best {
            let dc = cost - here;
            if dc < 0.0 {
                for (k, i) in u.position_indices(p).enumerate() {
                    x[i] = other[k];
                }
                swapped = true;
                others.push((p, r, -dc));
            } else {
                others.push((p, other, dc));
            }
        }
    }
    if swapped {
        *solution = solve(model, &x, &options.solver, ws)?;
        record(stages, &solution.report);
    }
    findings.extend(
        others
            .into_iter()
            .map(|(target, alternative, cost_increase)| MirrorFinding {
                target,
                mirror: false,
                alternative,
                cost_increase,
            }),
    );
    findings.extend(
        single
            .into_iter()
            .map(|(target, alternative, cost_increase)| MirrorFinding {
                target,
                mirror: true,
                alternative,
                cost_increase,
            }),
    );
    findings.sort_by_key(|f| f.target);
    Ok(findings)
}

/// Solves again from other starts while the cost is implausible (another
/// basin): every target re-fitted from its ray candidates against the
/// solve's biases; then the target that fits worst, reflected through the
/// sensors' plane with the biases free to follow (a target that crossed
/// the plane drags the biases with it, so that alone it no longer fits
/// better on the right side). The best solve is kept; at most four more.
fn restart(
    model: &DetectionModel<'_>,
    mut best: ctls_core::Solution,
    stages: &mut Vec<StageReport>,
    options: &DetectionOptions,
    ws: &mut Workspace,
) -> Result<ctls_core::Solution> {
    let u = &model.unknowns;
    let dof = ctls_core::SeparableProblem::equations(model) - u.len();
    let plane = sensors_plane(model.case());
    let rx = *model.case().receiver();
    let mut tried = Vec::new();
    for attempt in 0..4 {
        if !implausible(best.cost, dof) {
            break;
        }
        let mut x = best.x.clone();
        if attempt == 0 {
            refit_targets(model, &mut x, true, 30);
            update_biases(model, &mut x);
            refit_targets(model, &mut x, false, 30);
        } else {
            // The worst-fitting target not yet tried, per row.
            let worst = (0..u.targets())
                .filter(|p| !tried.contains(p))
                .map(|p| {
                    let rows = model.target_rows(p).len().max(1) as f64;
                    (model.target_cost(p, &u.position(p, &x), &x) / rows, p)
                })
                .max_by(|a, b| a.0.total_cmp(&b.0));
            let Some((_, p)) = worst else { break };
            tried.push(p);
            let (r, _) = reflect(&u.position(p, &x), &rx, plane);
            for (k, i) in u.position_indices(p).enumerate() {
                x[i] = r[k];
            }
        }
        let trial = solve(model, &x, &options.solver, ws)?;
        record(stages, &trial.report);
        if trial.cost < best.cost {
            best = trial;
        }
    }
    Ok(best)
}

/// A row whose whitened residual exceeds this is set aside before IRLS
/// under a robust loss (in 100 Gaussian rows a residual beyond 5σ turns up
/// once in 17 000 cases).
const OUTLIER_GATE: f64 = 5.0;
/// The weight of a row set aside: its variance grows by 10¹², so that it
/// no longer pulls, while the problem keeps its shape.
const SET_ASIDE: f64 = 1e-12;

/// IRLS rounds at most; each is a warm-started Newton solve.
const IRLS_ROUNDS: usize = 30;

/// Minimises the robust cost `Σ ρ(e)` from `x0` by iteratively
/// reweighted least squares (module docs of `robust`): returns the last
/// solve and the weighted model it solved.
fn irls<'a>(
    model: &DetectionModel<'a>,
    x0: &[f64],
    options: &DetectionOptions,
    stages: &mut Vec<StageReport>,
    ws: &mut Workspace,
) -> Result<(ctls_core::Solution, DetectionModel<'a>)> {
    let loss = options.loss;
    // Between reweightings one Newton step, with no covariance: the
    // weights and the step converge together; the last weights get a full
    // solve.
    let mut step = options.solver.clone();
    step.weighting = Weighting::MaximumLikelihood;
    step.perturbation = false;
    step.covariance = false;
    step.max_iterations = 1;
    let stepper = ctls_core::CtlsSolver::new(step).map_err(|source| RadarError::Stage {
        stage: "the ML solve",
        source,
    })?;
    let mut weights = robust_weights(model, x0, loss);
    let mut x = x0.to_vec();
    let mut iterations = 0;
    let mut weighted = model.clone();
    for _ in 0..IRLS_ROUNDS {
        weighted.reweigh(model, &weights);
        if let Ok(s) = stepper.solve_separable_in(&weighted, &x, ws)
            && s.x.iter().all(|v| v.is_finite())
        {
            iterations += s.report.iterations;
            x = s.x;
        }
        let next = robust_weights(model, &x, loss);
        let change = next
            .iter()
            .zip(&weights)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        weights = next;
        // A weight that moves by less than 1 % moves the estimate by less
        // than a hundredth of that row's share of it.
        if change < 1e-2 {
            break;
        }
    }
    weighted.reweigh(model, &weights);
    let mut solution = solve(&weighted, &x, &options.solver, ws)?;
    solution.report.iterations += iterations;
    record(stages, &solution.report);
    Ok((solution, weighted))
}

/// Estimates the positions and biases of a [`Detections`] case by
/// maximum likelihood on the exact model (module docs).
///
/// # Errors
/// [`RadarError::DegenerateGeometry`] naming the target when the
/// measurements present cannot fix its position, or when the Fisher
/// information at the estimate is singular;
/// [`RadarError::TooFewMeasurements`]; [`RadarError::Ambiguous`] for a 2D
/// target whose mirror image fits within [`MIRROR_COST_THRESHOLD`]
/// (unless `allow_ambiguous`); [`RadarError::Stage`] if the solver cannot
/// start.
pub fn locate_detections(case: &Detections, options: &DetectionOptions) -> Result<DetectionEstimate> {
    options.loss.check()?;
    let plain = DetectionModel::new(case);
    check_counts(&plain)?;
    let mut weighted = None;
    let model = &plain;
    let mut ws = Workspace::new();
    let u = &model.unknowns;
    let (n, l) = (ctls_core::SeparableProblem::equations(model), u.len());
    let mut stages = Vec::new();
    let run = |x0: &[f64], stages: &mut Vec<StageReport>, ws: &mut Workspace| {
        let solution = solve(model, x0, &options.solver, ws)?;
        record(stages, &solution.report);
        Ok::<_, RadarError>(solution)
    };
    let started = pseudo_linear_start(model, options.ctls_step, options.loss, &mut ws);
    if let Some((_, Some(r))) = &started {
        stages.push(StageReport {
            stage: Stage::Ctls,
            pass: 0,
            report: r.clone(),
        });
    }
    let linear = started.map(|s| s.0);
    if !options.ml_refinement {
        let x0 = linear.unwrap_or_else(|| coordinate_start(model, options.start_rounds));
        return start_as_estimate(model, &x0, stages, options);
    }
    let mut solution;
    if options.loss.is_linear() {
        solution = match &linear {
            Some(x0) => run(x0, &mut stages, &mut ws)?,
            None => run(
                &coordinate_start(model, options.start_rounds),
                &mut stages,
                &mut ws,
            )?,
        };
        // The pseudo-linear system cannot see what only the angles decide
        // (the side of a sensors' line or plane): where its start ends
        // singular or in another basin, the block-coordinate start, which
        // follows each measured ray, is tried too.
        let poor = |s: &ctls_core::Solution| s.covariance.is_err() || implausible(s.cost, n - l);
        if linear.is_some() && poor(&solution) {
            let other = run(
                &coordinate_start(model, options.start_rounds),
                &mut stages,
                &mut ws,
            )?;
            if !poor(&other) && (poor(&solution) || other.cost < solution.cost) {
                solution = other;
            }
        }
        if implausible(solution.cost, n - l) {
            solution = restart(&plain, solution, &mut stages, options, &mut ws)?;
        }
    } else {
        // IRLS from the (reweighted) start. Outliers of thousands of σ can
        // drag that start into another basin, where IRLS stays; so while a
        // row's whitened residual exceeds OUTLIER_GATE, the worst row is
        // set aside and the rest solved again, from where it was and afresh
        // (a forward search: at a dragged solve the outlier's own residual
        // is still the largest); the basin rules of the plain loss then
        // apply to the rows kept, and IRLS runs on every row from there.
        let x0 = match &linear {
            Some(x0) => x0.clone(),
            None => coordinate_start(model, options.start_rounds),
        };
        let (mut s, mut m) = irls(&plain, &x0, options, &mut stages, &mut ws)?;
        if plain.whitened(&s.x).iter().any(|v| !(v.abs() <= OUTLIER_GATE)) {
            let mut solution = s;
            let mut keep = vec![1.0; n];
            let mut pruned = plain.clone();
            let mut kept = n;
            while kept > l {
                let e = plain.whitened(&solution.x);
                let worst = (0..n)
                    .filter(|&i| keep[i] > SET_ASIDE)
                    .max_by(|&a, &b| e[a].abs().total_cmp(&e[b].abs()));
                let Some(i) = worst.filter(|&i| e[i].abs() > OUTLIER_GATE) else {
                    break;
                };
                keep[i] = SET_ASIDE;
                kept -= 1;
                pruned.reweigh(&plain, &keep);
                solution = solve(&pruned, &solution.x, &options.solver, &mut ws)?;
                record(&mut stages, &solution.report);
                if let Some((x0, _)) = pseudo_linear_start(&pruned, false, Loss::Linear, &mut ws) {
                    let fresh = solve(&pruned, &x0, &options.solver, &mut ws)?;
                    record(&mut stages, &fresh.report);
                    if fresh.cost < solution.cost {
                        solution = fresh;
                    }
                }
            }
            if implausible(solution.cost, kept - l) {
                solution = restart(&pruned, solution, &mut stages, options, &mut ws)?;
            }
            (s, m) = irls(&plain, &solution.x, options, &mut stages, &mut ws)?;
        }
        // A target the search left with too few good rows may fit what is
        // left far from where it is: with the biases now held from the
        // others, each target with a row beyond the gate is fitted again
        // under the robust cost from its measured rays and its reflection,
        // and IRLS runs once more if one fits better.
        let plane = sensors_plane(case);
        let rx = *case.receiver();
        let mut x = s.x.clone();
        let mut moved = false;
        let e = plain.whitened(&x);
        for p in 0..u.targets() {
            let rows = plain.row_start(p)..plain.row_start(p) + plain.target_rows(p).len();
            let suspect = e[rows].iter().any(|v| !(v.abs() <= OUTLIER_GATE));
            if !suspect || u.position_count(p) == 0 || case.targets()[p].reference.is_some() {
                continue;
            }
            let r = u.position(p, &x);
            let here = plain.target_robust_cost(p, &r, &x, options.loss);
            let mut starts = candidates(model, p);
            starts.push(reflect(&r, &rx, plane).0);
            // Huber on the linear equations: a convex problem, one minimum.
            starts.extend(plain.linear_target_start(p, &x, Loss::Huber(1.5)));
            starts.extend(plain.minimal_sets_start(p, &x, options.loss).map(|(r, _)| r));
            let best = starts
                .into_iter()
                .flat_map(|c| {
                    [
                        plain.fit_target_robust(p, c, &x, options.loss),
                        plain.fit_target_search(p, c, &x, OUTLIER_GATE, options.loss),
                    ]
                })
                .min_by(|a, b| a.1.total_cmp(&b.1));
            if let Some((other, cost)) = best
                && cost < here - 1e-6 * (1.0 + here)
            {
                for (k, i) in u.position_indices(p).enumerate() {
                    x[i] = other[k];
                }
                moved = true;
            }
        }
        if moved {
            (s, m) = irls(&plain, &x, options, &mut stages, &mut ws)?;
        }
        solution = s;
        weighted = Some(m);
    }
    let model = weighted.as_ref().unwrap_or(&plain);
    let plane = sensors_plane(case);
    let rx = *case.receiver();
    let mut warnings = Vec::new();
    let findings = settle_mirrors(model, &plain, &mut solution, &mut stages, plane, options, &mut ws)?;
    let mut ambiguities = Vec::new();
    // Targets whose covariance spans their other position.
    let mut widen = Vec::new();
    let threshold = MIRROR_COST_THRESHOLD;
    for f in findings {
        let p = f.target;
        let alt = f.alternative + rx;
        if !f.mirror {
            let at = if case.dimension() == Dimension::Three {
                format!("({:.1}, {:.1}, {:.1})", alt.x, alt.y, alt.z)
            } else {
                format!("({:.1}, {:.1})", alt.x, alt.y)
            };
            let what = format!(
                "targets[{p}]: another position, at {at}, fits its measurements within a cost increase of {:.3} \
                 (< {threshold}): too few of them fix it",
                f.cost_increase.max(0.0)
            );
            if !options.allow_ambiguous {
                return Err(RadarError::DegenerateGeometry { reason: what });
            }
            warnings.push(what);
            ambiguities.push(MirrorChoice {
                target: p,
                alternative: alt,
                cost_increase: f.cost_increase.max(0.0),
            });
            widen.push(p);
            continue;
        }
        if case.dimension() == Dimension::Three {
            let above = (u.position(p, &solution.x) + rx - plane.0).dot(&plane.1) >= 0.0;
            let (this, that) = if above {
                ("above", "below")
            } else {
                ("below", "above")
            };
            let signed = if f.cost_increase < 0.0 {
                format!(" (it fits better, by {:.3})", -f.cost_increase)
            } else {
                String::new()
            };
            warnings.push(format!(
                "targets[{p}]: its image {that} the sensors' plane at ({:.1}, {:.1}, {:.1}) fits within a \
                 cost increase of {:.3} (< {threshold}){signed}; the image {this} the plane is reported",
                alt.x,
                alt.y,
                alt.z,
                f.cost_increase.max(0.0),
            ));
            if options.allow_ambiguous {
                ambiguities.push(MirrorChoice {
                    target: p,
                    alternative: alt,
                    cost_increase: f.cost_increase.max(0.0),
                });
            }
        } else if options.allow_ambiguous {
            ambiguities.push(MirrorChoice {
                target: p,
                alternative: alt,
                cost_increase: f.cost_increase.max(0.0),
            });
            widen.push(p);
        } else {
            let bearing = plane.1.y.atan2(plane.1.x) - std::f64::consts::FRAC_PI_2;
            return Err(RadarError::Ambiguous {
                target: p,
                x: alt.x,
                y: alt.y,
                cost_increase: f.cost_increase.max(0.0),
                axis_x: plane.0.x,
                axis_y: plane.0.y,
                axis_bearing: wrap_angle(bearing),
            });
        }
    }
    for m in 0..case.transmitter_count() {
        if !case.transmitter_seen(m) {
            warnings.push(format!(
                "transmitters[{m}] has no range sum in the case: its range bias is not estimated"
            ));
        }
    }
    let mut state = u.unpack(&solution.x, &rx);
    let recovered = recover_spent_biases(model, &mut state);
    let mut covariance = covariance_of(&solution.covariance, u, &solution.x);
    if let Ok(c) = &mut covariance {
        c.recovered = recovered;
        for a in ambiguities.iter().filter(|a| widen.contains(&a.target)) {
            // The second moment w·d dᵀ of the other image, weighted by its
            // likelihood ratio.
            let d = a.alternative - (u.position(a.target, &solution.x) + rx);
            let w = 1.0 / (1.0 + (0.5 * a.cost_increase).exp());
            c.widened.push((a.target, d * d.transpose() * w));
        }
    }
    if let Err(CovarianceError::Singular) = covariance {
        return Err(RadarError::DegenerateGeometry {
            reason: "the Fisher information at the estimate is singular: the measurements present do not \
                     determine every position and bias"
                .into(),
        });
    }
    // Converged means the reported solve met its stopping rule; the
    // attempts it was chosen over are in `stages`.
    let mut report = EstimateReport::from_stages(stages, true, 1, solution.cost);
    report.converged = solution.report.termination.converged();
    Ok(DetectionEstimate {
        state,
        covariance,
        report,
        ambiguities,
        warnings,
        degrees_of_freedom: n - l,
    })
}

/// The Cramér–Rao bound at `truth` on the measurement pattern and noise
/// levels of `case`: the inverse Fisher information of the exact model
/// over every position and bias unknown.
pub fn detections_crlb(case: &Detections, truth: &DetectionState) -> Result<DetectionCovariance> {
    let noise_free = case.noise_free(truth)?;
    let model = DetectionModel::new(&noise_free);
    let x = model.unknowns.pack(truth, noise_free.receiver());
    let stage = |source| RadarError::Stage {
        stage: "the Cramér–Rao bound",
        source,
    };
    let solver = ctls_core::CtlsSolver::new(SolverOptions::default()).map_err(stage)?;
    match solver.covariance_separable(&model, &x) {
        Ok(inner) => {
            let mut state = truth.clone();
            let recovered = recover_spent_biases(&model, &mut state);
            Ok(DetectionCovariance {
                inner,
                unknowns: model.unknowns.clone(),
                widened: Vec::new(),
                recovered,
                slopes: surface_slopes(&model.unknowns, &x),
            })
        }
        Err(CtlsError::Covariance(CovarianceError::Singular)) => Err(RadarError::DegenerateGeometry {
            reason: "the Fisher information is singular: the measurements do not determine every unknown"
                .into(),
        }),
        Err(CtlsError::Covariance(_)) => Err(RadarError::DegenerateGeometry {
            reason:
                "the Fisher information cannot be evaluated (a target on the receiver or on a transmitter)"
                    .into(),
        }),
        Err(e) => Err(stage(e)),
    }
}

/// The start itself as the estimate: its exact-model cost and covariance.
fn start_as_estimate(
    model: &DetectionModel<'_>,
    x: &[f64],
    stages: Vec<StageReport>,
    options: &DetectionOptions,
) -> Result<DetectionEstimate> {
    let stage = |source| RadarError::Stage {
        stage: "the start's covariance",
        source,
    };
    let u = &model.unknowns;
    let rx = *model.case().receiver();
    let solver = ctls_core::CtlsSolver::new(options.solver.clone()).map_err(stage)?;
    let cost = solver.cost_separable(model, x).map_err(stage)?;
    let inner = solver.covariance_separable(model, x).map_err(|e| match e {
        CtlsError::Covariance(c) => c,
        _ => CovarianceError::Singular,
    });
    let mut state = u.unpack(x, &rx);
    let recovered = recover_spent_biases(model, &mut state);
    let covariance = covariance_of(&inner, u, x).map(|mut c| {
        c.recovered = recovered;
        c
    });
    let mut report = EstimateReport::from_stages(stages, true, 1, cost);
    report.converged = report.stages.iter().all(|s| s.report.termination.converged());
    Ok(DetectionEstimate {
        state,
        covariance,
        report,
        ambiguities: Vec::new(),
        warnings: Vec::new(),
        degrees_of_freedom: ctls_core::SeparableProblem::equations(model) - u.len(),
    })
}

/// Newton on the exact model from `start`, nothing else (no start of its
/// own, no restarts, no mirror rule): the minimum of the basin `start` is
/// in, with its covariance. What [`locate_detections`] returns is judged
/// against it (is it the minimum the truth's basin holds?).
pub fn refine_detections(
    case: &Detections,
    start: &DetectionState,
    options: &SolverOptions,
) -> Result<DetectionEstimate> {
    start.check(case)?;
    let model = DetectionModel::new(case);
    check_counts(&model)?;
    let u = &model.unknowns;
    let rx = *case.receiver();
    let solution = solve(&model, &u.pack(start, &rx), options, &mut Workspace::new())?;
    let mut state = u.unpack(&solution.x, &rx);
    let recovered = recover_spent_biases(&model, &mut state);
    let covariance = covariance_of(&solution.covariance, u, &solution.x).map(|mut c| {
        c.recovered = recovered;
        c
    });
    let stages = vec![StageReport {
        stage: Stage::MaximumLikelihood,
        pass: 0,
        report: solution.report.clone(),
    }];
    let mut report = EstimateReport::from_stages(stages, true, 1, solution.cost);
    report.converged = solution.report.termination.converged();
    Ok(DetectionEstimate {
        state,
        covariance,
        report,
        ambiguities: Vec::new(),
        warnings: Vec::new(),
        degrees_of_freedom: ctls_core::SeparableProblem::equations(&model) - u.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_of_even_and_odd() {
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&mut [4.0, 1.0, 2.0, 3.0]), Some(2.5));
        assert_eq!(median(&mut []), None);
    }
}
