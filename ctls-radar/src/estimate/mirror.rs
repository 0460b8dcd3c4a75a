//! The near-ambiguity rule (docs/cli.md, "Near-ambiguity is ambiguity";
//! derivation in docs/radar.md §8), one rule in 2D and 3D: a target whose
//! mirror image across the sensors' line (2D) or best-fit plane (3D) fits
//! almost as well as the estimate is not determined by the measurements
//! at this noise level.
//!
//! The search looks at every target's reflection and at the other sign
//! candidates of its position about the receiver (those of the paper's
//! dependent LS), and at the whole configuration reflected with its
//! biases re-fitted. A candidate that a fit of the target alone (every
//! bias held) brings within [`SCREEN_GATE`] of the estimate is solved
//! again on every unknown from there, and the cost increase reported is
//! always that full re-fit's.

use ctls_core::Workspace;
use nalgebra::{Matrix3, Vector3};

use super::guard::chi_square_quantile;
use super::ml::{Fit, candidates, record, solve, update_biases};
use super::options::LocateOptions;
use super::report::{Ambiguity, MIRROR_COST_THRESHOLD};
use super::{StageReport, covariance_of};
use crate::case::{Case, Dimension, Point, wrap_angle};
use crate::error::{RadarError, Result};
use crate::model::exact::Exact;
use crate::model::sensors::{reflect, sensors_plane};

/// Whether `b` is another answer than `a` in the metric of the position
/// covariance `cov` (the 99.9 % point of χ² with as many degrees of
/// freedom as the target has position unknowns), or, without a
/// covariance, more than a millionth of the range apart.
fn distinct(a: &Vector3<f64>, b: &Vector3<f64>, cov: Option<Matrix3<f64>>, free: usize) -> bool {
    let d = b - a;
    if let Some(c) = cov {
        let reg = c + Matrix3::identity() * (1e-12 * c.trace().max(1e-300));
        if let Some(ch) = reg.cholesky() {
            return d.dot(&ch.solve(&d)) > chi_square_quantile(free.max(1), 1e-3);
        }
    }
    d.norm() > 1e-6 * (1.0 + a.norm())
}

/// A target with a second image that fits within the threshold.
pub(super) struct MirrorFinding {
    pub target: usize,
    /// A reflection through the sensors' plane or a sign candidate (else
    /// another position its own measurements do not rule out).
    pub mirror: bool,
    /// The other image, receiver-relative.
    pub alternative: Vector3<f64>,
    /// Its cost less the reported image's, both solved on every unknown
    /// (negative in 3D when the below-plane image fits better but the
    /// above one is reported).
    pub cost_increase: f64,
}

/// A target's bare candidate further than this above its cost is not
/// fitted (about 300σ per range sum: no fit from there comes back within
/// the threshold).
const BARE_REFLECTION_GATE: f64 = 1e6;

/// A candidate whose fit with every bias held lands further than this
/// above the estimate is not solved again on every unknown; nearer, the
/// full re-fit decides. Holding the biases raises an image's cost by what
/// the biases would absorb: on the near-line and ground-site cases of the
/// off-line test this was at most a few tens, far below the gate.
pub const SCREEN_GATE: f64 = 1e3;

/// An other image further from the receiver than this many times the
/// farthest transmitter is no image: the fit ran along a direction the
/// measurements do not bound.
const UNBOUNDED: f64 = 100.0;

/// A whole reflected configuration, its biases re-fitted in closed form,
/// further than this above the estimate is not solved again.
const REFLECTION_GATE: f64 = 1e3;

/// The mirror rule: the whole configuration reflected with the biases
/// re-fitted (the images of a whole configuration, which the biases can
/// follow), then each other target's reflection and sign candidates, and
/// for a target its measurements barely fix, its measured rays. Every
/// candidate within the screen is solved on every unknown; a better
/// solve replaces the estimate (in 3D, the one with more targets above
/// the sensors' plane is kept), and one within [`MIRROR_COST_THRESHOLD`]
/// is a finding.
///
/// `refine` off (the paper's pipeline alone): the findings are made the
/// same way but the estimate is kept.
///
/// Under a robust loss `model` is the IRLS's last weighted model, on which
/// the other images are solved, and `plain` the unweighted one: a cost
/// increase is then one of `Σ ρ`, the cost the estimate minimises.
#[allow(clippy::too_many_arguments)]
pub(super) fn settle_mirrors(
    model: &Exact<'_>,
    plain: &Exact<'_>,
    solution: &mut Fit,
    stages: &mut Vec<StageReport>,
    options: &LocateOptions,
    refine: bool,
    ws: &mut Workspace,
) -> Result<Vec<MirrorFinding>> {
    let u = &model.unknowns;
    let case = model.case();
    let plane = sensors_plane(case);
    let rx = *case.receiver();
    let three = case.dimension() == Dimension::Three;
    let threshold = MIRROR_COST_THRESHOLD;
    let above = |x: &[f64], p: usize| reflect(&u.position(p, x), &rx, plane).1 >= 0.0;
    let loss = options.loss;
    let solver = &options.pipeline.solver;
    let target_cost = |p: usize, r: &Vector3<f64>, x: &[f64]| {
        if loss.is_linear() {
            model.target_cost(p, r, x)
        } else {
            plain.target_robust_cost(p, r, x, loss)
        }
    };
    // A configuration's cost under the loss (the plain loss: the solver's).
    let loss_total = |s: &Fit| {
        if loss.is_linear() {
            s.cost
        } else {
            (0..u.targets())
                .map(|p| plain.target_robust_cost(p, &u.position(p, &s.x), &s.x, loss))
                .sum::<f64>()
        }
    };
    let fit_target = |p: usize, start: Vector3<f64>, x: &[f64]| {
        if loss.is_linear() {
            model.fit_target(p, start, x, 50)
        } else {
            plain.fit_target_robust(p, start, x, loss)
        }
    };
    let position_cov = |sol: &Fit, p: usize| {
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
    let free = |p: usize| u.position_count(p);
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
    // A candidate whose solve cannot start (a target on a sensor) is no
    // alternative.
    // Each target's cost at the estimate, kept for the targets' own test
    // below while the estimate stands; the reflected sum stops as soon as
    // it passes the gate.
    let mut heres: Vec<f64> = (0..u.targets())
        .map(|p| model.target_cost(p, &u.position(p, &solution.x), &solution.x))
        .collect();
    let limit = heres.iter().sum::<f64>() + REFLECTION_GATE;
    let mut reflected = 0.0;
    let within = (0..u.targets()).all(|p| {
        model
            .target_cost_below(p, &u.position(p, &xm), &xm, limit - reflected)
            .inspect(|c| reflected += c)
            .is_some()
    });
    let whole = if within && reflected < limit {
        solve(model, &xm, solver, ws).ok()
    } else {
        None
    };
    if let Some(other) = whole {
        let moved: Vec<usize> = (0..u.targets())
            .filter(|&p| {
                distinct(
                    &u.position(p, &solution.x),
                    &u.position(p, &other.x),
                    position_cov(solution, p),
                    free(p),
                )
            })
            .collect();
        let d = loss_total(&other) - loss_total(solution);
        if !moved.is_empty() && d < threshold && other.report.termination.converged() {
            record(stages, &other.report);
            let count_above = |x: &[f64]| moved.iter().filter(|&&p| above(x, p)).count();
            let keep_other = refine && {
                if three {
                    let (a, b) = (count_above(&other.x), count_above(&solution.x));
                    a > b || (a == b && d < 0.0)
                } else {
                    d < 0.0
                }
            };
            // `alt` is the configuration not reported.
            let alt = if keep_other {
                heres.clear();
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
    // Each other target's candidates: its reflection and the sign
    // candidates about the receiver; for a target its measurements barely
    // fix (its measurements outnumber its position unknowns by at most
    // two), also its measured rays, which may land far along a valley.
    for p in 0..u.targets() {
        if free(p) == 0 || findings.iter().any(|f| f.target == p) {
            continue;
        }
        let r = u.position(p, &solution.x);
        // The cost kept above, while the estimate is the one it was
        // taken at (and the loss is the one it was taken under).
        let here = match heres.get(p) {
            Some(&h) if loss.is_linear() => h,
            _ => target_cost(p, &r, &solution.x),
        };
        let (reflected, _) = reflect(&r, &rx, plane);
        let mut starts = vec![(reflected, true)];
        let flips: &[[f64; 3]] = if three {
            &[
                [-1.0, 1.0, 1.0],
                [1.0, -1.0, 1.0],
                [-1.0, -1.0, 1.0],
                [1.0, 1.0, -1.0],
                [-1.0, 1.0, -1.0],
                [1.0, -1.0, -1.0],
                [-1.0, -1.0, -1.0],
            ]
        } else {
            &[[-1.0, 1.0, 1.0], [1.0, -1.0, 1.0], [-1.0, -1.0, 1.0]]
        };
        starts.extend(flips.iter().map(|f| {
            (
                u.complete(p, Vector3::new(f[0] * r.x, f[1] * r.y, f[2] * r.z)),
                true,
            )
        }));
        let bearing = model
            .target_rows(p)
            .iter()
            .filter(|s| !u.own_angle_bias(p, s.kind))
            .count();
        if bearing <= u.position_count(p) + 2 {
            starts.extend(candidates(model, p).into_iter().map(|c| (c, false)));
        }
        // The best candidate of each kind by the held fit, within the screen.
        let mut best: [Option<(Vector3<f64>, f64)>; 2] = [None, None];
        let bare_limit = here + BARE_REFLECTION_GATE;
        for (start, mirror) in starts {
            // A measured ray is a guess of the range along it, which may
            // miss by kilometres where the valley it starts in is deep:
            // it is always fitted; an image or sign flip of the estimate
            // is screened first.
            let near = !mirror
                || if loss.is_linear() {
                    model
                        .target_cost_below(p, &start, &solution.x, bare_limit)
                        .is_some()
                } else {
                    target_cost(p, &start, &solution.x) < bare_limit
                };
            if !near {
                continue;
            }
            let (other, cost) = fit_target(p, start, &solution.x);
            let slot = &mut best[usize::from(!mirror)];
            if cost - here < SCREEN_GATE
                && distinct(&r, &other, position_cov(solution, p), free(p))
                && slot.is_none_or(|b| cost < b.1)
            {
                *slot = Some((other, cost));
            }
        }
        for (k, held) in best.into_iter().enumerate() {
            let Some((other, held_cost)) = held else { continue };
            // The full re-fit from the target at its other image.
            let mut x = solution.x.clone();
            for (j, i) in u.position_indices(p).enumerate() {
                x[i] = other[j];
            }
            let refit = solve(model, &x, solver, ws).ok().filter(|alt| {
                alt.report.termination.converged()
                    && distinct(&r, &u.position(p, &alt.x), position_cov(solution, p), free(p))
            });
            let Some(alt) = refit else {
                // The re-fit slid back to the estimate: the image is no
                // minimum of the full cost with the target free, but its
                // own held fit (the rest at the estimate), an upper bound
                // of the full held re-fit below, screens it in.
                if held_cost - here < threshold {
                    findings.push(MirrorFinding {
                        target: p,
                        mirror: k == 0,
                        alternative: other,
                        cost_increase: held_cost - here,
                    });
                    break;
                }
                continue;
            };
            let there = u.position(p, &alt.x);
            let d = loss_total(&alt) - loss_total(solution);
            if !(d < threshold) {
                continue;
            }
            record(stages, &alt.report);
            let swap = refine
                && if three {
                    above(&alt.x, p) && !above(&solution.x, p)
                } else {
                    d < 0.0
                };
            let (alternative, cost_increase) = if swap {
                let r = u.position(p, &solution.x);
                heres.clear();
                *solution = alt;
                (r, -d)
            } else {
                (there, d)
            };
            findings.push(MirrorFinding {
                target: p,
                mirror: k == 0,
                alternative,
                cost_increase,
            });
            break;
        }
    }
    // Each finding's increase is what its image costs with every other
    // unknown re-fitted and the target held there; a whole-configuration
    // image moved several targets at once, which is not this target's
    // own. An image that costs more than the threshold so held is none.
    if loss.is_linear() {
        let base = solution.cost;
        let x = solution.x.clone();
        findings.retain_mut(
            |f| match held_refit(model, f.target, f.alternative, &x, solver, ws) {
                Some(c) => {
                    f.cost_increase = c - base;
                    f.cost_increase < threshold
                }
                None => true,
            },
        );
    }
    findings.sort_by_key(|f| f.target);
    Ok(findings)
}

/// The cost of every unknown re-fitted with target `p` held at `at`
/// (relative to the receiver; `x` the estimate, the start of the other unknowns); `None` when that
/// solve fails.
fn held_refit(
    model: &Exact<'_>,
    p: usize,
    at: Vector3<f64>,
    x: &[f64],
    solver: &ctls_core::SolverOptions,
    ws: &mut Workspace,
) -> Option<f64> {
    let case = model.case();
    let rx = *case.receiver();
    let mut state = model.unknowns.unpack(x, &rx);
    let mut at = at + rx;
    if case.dimension() == Dimension::Two {
        at.z = 0.0;
    }
    state.positions[p] = at;
    let held_case = case.with_target_held(p, at);
    let held = Exact::new(&held_case);
    let start = held.unknowns.pack(&state, &rx);
    solve(&held, &start, solver, ws)
        .ok()
        .filter(|fit| fit.report.termination.converged())
        .map(|fit| fit.cost)
}

/// What the findings mean for the answer: in 2D an error (unless
/// `allow_ambiguous`, when each is recorded and its target's covariance
/// spans both images), in 3D a warning for a reflection and the
/// above-plane image reported. Returns the ambiguities, the warnings and
/// the targets whose covariance is to be widened.
pub(super) fn findings_to_outcome(
    case: &Case,
    findings: Vec<MirrorFinding>,
    at: impl Fn(usize) -> Point,
    allow_ambiguous: bool,
) -> Result<(Vec<Ambiguity>, Vec<String>, Vec<usize>)> {
    let plane = sensors_plane(case);
    let rx = *case.receiver();
    let threshold = MIRROR_COST_THRESHOLD;
    let (mut ambiguities, mut warnings, mut widen) = (Vec::new(), Vec::new(), Vec::new());
    for f in findings {
        let p = f.target;
        let alt = f.alternative + rx;
        let increase = f.cost_increase.max(0.0);
        let ambiguity = Ambiguity {
            target: p,
            alternative: alt,
            cost_increase: increase,
        };
        if !f.mirror {
            let place = if case.dimension() == Dimension::Three {
                format!("({:.1}, {:.1}, {:.1})", alt.x, alt.y, alt.z)
            } else {
                format!("({:.1}, {:.1})", alt.x, alt.y)
            };
            let what = format!(
                "targets[{p}]: another position, at {place}, fits its measurements within a cost increase of \
                 {increase:.3} (< {threshold}): too few of them fix it"
            );
            if !allow_ambiguous {
                return Err(RadarError::DegenerateGeometry { reason: what });
            }
            warnings.push(what);
            ambiguities.push(ambiguity);
            widen.push(p);
            continue;
        }
        if case.dimension() == Dimension::Three {
            let above = (at(p) - plane.0).dot(&plane.1) >= 0.0;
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
                 cost increase of {increase:.3} (< {threshold}){signed}; the image {this} the plane is reported",
                alt.x, alt.y, alt.z,
            ));
            if allow_ambiguous {
                ambiguities.push(ambiguity);
            }
        } else if allow_ambiguous {
            ambiguities.push(ambiguity);
            widen.push(p);
        } else {
            // A re-fit that ran out far beyond every sensor found no image:
            // the measurements do not bound the target.
            let scene = case
                .transmitters()
                .iter()
                .map(|q| (q - rx).norm())
                .fold(1.0, f64::max);
            if (alt - rx).norm() > UNBOUNDED * scene {
                return Err(RadarError::Unbounded {
                    target: p,
                    distance: (alt - rx).norm(),
                    cost_increase: increase,
                });
            }
            let bearing = plane.1.y.atan2(plane.1.x) - std::f64::consts::FRAC_PI_2;
            return Err(RadarError::Ambiguous {
                target: p,
                x: alt.x,
                y: alt.y,
                cost_increase: increase,
                axis_x: plane.0.x,
                axis_y: plane.0.y,
                axis_bearing: wrap_angle(bearing),
            });
        }
    }
    Ok((ambiguities, warnings, widen))
}
