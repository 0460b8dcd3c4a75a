//! Rows handed over a local block at a time.
//!
//! A [`SeparableProblem`](crate::SeparableProblem) states its rows one at a
//! time through a [`RowJet`](crate::RowJet); a problem that can also state
//! the rows of one local block together (loading the block's unknowns
//! once, each row's size a constant) implements
//! [`evaluate_block`](crate::SeparableProblem::evaluate_block) and pushes
//! each row into a [`BlockRows`]. The solver then forms each row's terms as
//! it arrives and accumulates them into the block's part of the normal
//! equations, with no per-row bookkeeping: the row-at-a-time path's jet,
//! slot lookups and dispatch on the row's size are gone.
//!
//! Both paths must state the same rows; [`check_block_rows`](crate::check_block_rows)
//! compares them. The terms are formed in the same order as the row path's,
//! so a problem whose two statements agree gets the same solution to the
//! bit.

use crate::error::Breakdown;
use crate::separable::Order;
use crate::solver::Curvature;

/// One row of a block, for rows touching exactly `N` parameters (global
/// indices, as in [`RowJet::set_vars`](crate::RowJet::set_vars): the
/// block's own parameters and shared ones, in any order).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BlockRow<const N: usize> {
    /// The parameters the row touches.
    pub vars: [usize; N],
    /// The residual `rᵢ(X)`.
    pub residual: f64,
    /// The perturbation coefficient `bᵢ(X) = ∂rᵢ/∂eᵢ`.
    pub perturbation: f64,
    /// `∂rᵢ/∂x_{vars[k]}` (zero below [`Order::Gradient`]).
    pub grad_residual: [f64; N],
    /// `∂bᵢ/∂x_{vars[k]}` (zero below [`Order::Gradient`]).
    pub grad_perturbation: [f64; N],
}

/// A second-derivative entry `(j, k, v)` of a block row, `j`, `k` indexing
/// its `vars` (either order; one entry sets both triangles; entries given
/// twice are summed).
pub type HessianEntry = (usize, usize, f64);

/// What a block pass assembles.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum BlockTerms {
    /// Gradient, `diag(GN)` and the curvature.
    Curvature(Curvature),
    /// The information matrix `Σ sᵢ ∇rᵢ∇rᵢᵀ`.
    Information,
}

/// Where one block's rows go while the solver assembles.
pub(crate) struct Assembly<'a> {
    pub terms: BlockTerms,
    /// `wᵢ` of the block's rows.
    pub w: &'a [f64],
    /// The block's first parameter and size, the first shared parameter
    /// and their number.
    pub start: usize,
    pub local: usize,
    pub shared_start: usize,
    pub shared: usize,
    pub g: &'a mut [f64],
    pub gn_diag: &'a mut [f64],
    /// `D_b` (`n_b²` column-major), `C_b` (`n_b × s` row-major), `S`
    /// (`s²` column-major), lower triangles.
    pub d: &'a mut [f64],
    pub c: &'a mut [f64],
    pub sh: &'a mut [f64],
    /// The cost so far, summed on row by row.
    pub f: f64,
    /// Check that no row names a parameter twice (on a first pass).
    pub validate: bool,
    /// Also the information matrix `Σ sᵢ ∇rᵢ∇rᵢᵀ` of the same rows, into
    /// its own `D_b`, `C_b`, `S` (the pass that the covariance would
    /// otherwise repeat at the same point).
    pub info: Option<InfoAcc<'a>>,
}

/// The information matrix's accumulators of a combined pass.
pub(crate) struct InfoAcc<'a> {
    pub d: &'a mut [f64],
    pub c: &'a mut [f64],
    pub sh: &'a mut [f64],
}

/// A row as the checker records it.
#[derive(Debug, Clone)]
pub(crate) struct RecordedRow {
    pub vars: Vec<usize>,
    pub residual: f64,
    pub perturbation: f64,
    pub grad_r: Vec<f64>,
    pub grad_b: Vec<f64>,
    pub hess_r: Vec<HessianEntry>,
    pub hess_b: Vec<HessianEntry>,
}

enum Sink<'a> {
    Assemble(Assembly<'a>),
    Record(&'a mut Vec<RecordedRow>),
}

/// The rows of one local block, pushed in order by
/// [`SeparableProblem::evaluate_block`](crate::SeparableProblem::evaluate_block).
pub struct BlockRows<'a> {
    order: Order,
    first_row: usize,
    rows: usize,
    next: usize,
    error: Option<Breakdown>,
    sink: Sink<'a>,
    /// `(x, x0)`: rows are evaluated at `x0` and taken linearised at `x`
    /// (see [`frozen`](Self::frozen)).
    freeze: Option<(&'a [f64], &'a [f64])>,
}

impl std::fmt::Debug for BlockRows<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BlockRows")
            .field("order", &self.order)
            .field("first_row", &self.first_row)
            .field("rows", &self.rows)
            .field("next", &self.next)
            .finish()
    }
}

/// Where a row's parameter goes: the block's `j`-th or the `i`-th shared.
#[derive(Debug, Clone, Copy)]
enum Place {
    Local(usize),
    Shared(usize),
}

impl<'a> BlockRows<'a> {
    pub(crate) fn assemble(order: Order, first_row: usize, assembly: Assembly<'a>) -> Self {
        Self {
            order,
            first_row,
            rows: assembly.w.len(),
            next: 0,
            error: None,
            sink: Sink::Assemble(assembly),
            freeze: None,
        }
    }

    pub(crate) fn record(order: Order, first_row: usize, rows: usize, out: &'a mut Vec<RecordedRow>) -> Self {
        Self {
            order,
            first_row,
            rows,
            next: 0,
            error: None,
            sink: Sink::Record(out),
            freeze: None,
        }
    }

    /// Runs `f` on a view of the rows still to come whose pushed rows,
    /// evaluated at `x0`, are taken linearised at `x`: `r + ∇rᵀ(x − x0)`,
    /// `b = −1`, no second derivatives (what `RowJet::freeze_at` does for
    /// one row, term for term). The view asks for [`Order::Gradient`].
    pub(crate) fn frozen<R>(&mut self, x: &[f64], x0: &[f64], f: impl FnOnce(&mut BlockRows<'_>) -> R) -> R {
        let (first_row, rows) = (self.first_row + self.next, self.remaining());
        let done = self.next.min(self.rows);
        let sink = match &mut self.sink {
            Sink::Assemble(a) => Sink::Assemble(Assembly {
                terms: a.terms,
                w: &a.w[done..],
                start: a.start,
                local: a.local,
                shared_start: a.shared_start,
                shared: a.shared,
                g: &mut *a.g,
                gn_diag: &mut *a.gn_diag,
                d: &mut *a.d,
                c: &mut *a.c,
                sh: &mut *a.sh,
                f: a.f,
                validate: a.validate,
                info: a.info.as_mut().map(|i| InfoAcc {
                    d: &mut *i.d,
                    c: &mut *i.c,
                    sh: &mut *i.sh,
                }),
            }),
            Sink::Record(out) => Sink::Record(out),
        };
        let mut view = BlockRows {
            order: Order::Gradient,
            first_row,
            rows,
            next: 0,
            error: None,
            sink,
            freeze: Some((x, x0)),
        };
        let out = f(&mut view);
        let (next, error, f_after) = match view.sink {
            Sink::Assemble(a) => (view.next, view.error, Some(a.f)),
            Sink::Record(_) => (view.next, view.error, None),
        };
        if let (Sink::Assemble(a), Some(fv)) = (&mut self.sink, f_after) {
            a.f = fv;
        }
        self.next += next;
        if self.error.is_none() {
            self.error = error;
        }
        out
    }

    /// What the solver asks for: derivatives beyond it may be left zero
    /// (and second derivatives out).
    #[inline(always)]
    pub fn order(&self) -> Order {
        self.order
    }

    /// The block's rows still to push.
    #[inline(always)]
    pub fn remaining(&self) -> usize {
        self.rows.saturating_sub(self.next)
    }

    /// The outcome of the pass: the cost summed on, or an error if a row
    /// was invalid or did not evaluate, or if the problem pushed more or
    /// fewer rows than [`block_rows`](crate::SeparableProblem::block_rows)
    /// declared.
    // Inlined: by value, the whole view would be copied into the call.
    #[inline(always)]
    pub(crate) fn finish(self) -> Result<f64, Breakdown> {
        match self.error {
            Some(e) => Err(e),
            None if self.next != self.rows => Err(Breakdown::InvalidRow {
                equation: self.first_row + self.next.min(self.rows),
            }),
            None => Ok(match self.sink {
                Sink::Assemble(a) => a.f,
                Sink::Record(_) => 0.0,
            }),
        }
    }

    /// Pushes the block's next row, with its second derivatives
    /// (`hess_residual`, `hess_perturbation`: entries of `∇²rᵢ`, `∇²bᵢ`;
    /// empty below [`Order::Hessian`]).
    ///
    /// A row that touches a parameter outside the block and the shared
    /// ones, or one beyond the block's declared rows, makes the solver
    /// report [`Breakdown::InvalidRow`].
    ///
    /// # Panics
    /// If a second-derivative entry indexes beyond `N`: a programming error
    /// in the problem.
    #[inline(always)]
    pub fn push<const N: usize>(
        &mut self,
        row: &BlockRow<N>,
        hess_residual: &[HessianEntry],
        hess_perturbation: &[HessianEntry],
    ) {
        if let Some((x, x0)) = self.freeze {
            // `freeze_at`'s sum, term for term.
            let shift = row
                .vars
                .iter()
                .zip(&row.grad_residual)
                .map(|(&v, g)| g * (x[v] - x0[v]))
                .sum::<f64>();
            let frozen = BlockRow {
                vars: row.vars,
                residual: row.residual + shift,
                perturbation: -1.0,
                grad_residual: row.grad_residual,
                grad_perturbation: [0.0; N],
            };
            self.take(&frozen, &[], &[]);
        } else {
            self.take(row, hess_residual, hess_perturbation);
        }
    }

    /// [`push`](Self::push) after any freezing.
    #[inline(always)]
    fn take<const N: usize>(
        &mut self,
        row: &BlockRow<N>,
        hess_residual: &[HessianEntry],
        hess_perturbation: &[HessianEntry],
    ) {
        let k = self.next;
        self.next += 1;
        if self.error.is_some() {
            return;
        }
        if k >= self.rows {
            self.error = Some(Breakdown::InvalidRow {
                equation: self.first_row + k,
            });
            return;
        }
        let asm = match &mut self.sink {
            Sink::Assemble(a) => a,
            Sink::Record(out) => {
                out.push(RecordedRow {
                    vars: row.vars.to_vec(),
                    residual: row.residual,
                    perturbation: row.perturbation,
                    grad_r: row.grad_residual.to_vec(),
                    grad_b: row.grad_perturbation.to_vec(),
                    hess_r: hess_residual.to_vec(),
                    hess_b: hess_perturbation.to_vec(),
                });
                return;
            }
        };
        if let Err(e) = assemble_row(asm, self.first_row + k, k, row, hess_residual, hess_perturbation) {
            self.error = Some(e);
        }
    }
}

/// One row's terms, as [`row_terms`](crate::solver::objective) forms them
/// (the same products in the same order), accumulated into the block's
/// `D_b`, `C_b`, the shared `S`, the gradient and `diag(GN)`.
#[inline(always)]
fn assemble_row<const N: usize>(
    asm: &mut Assembly<'_>,
    equation: usize,
    k: usize,
    row: &BlockRow<N>,
    hess_r: &[HessianEntry],
    hess_b: &[HessianEntry],
) -> Result<(), Breakdown> {
    let (o, nl, ss, s_count) = (asm.start, asm.local, asm.shared_start, asm.shared);
    let mut place = [Place::Local(0); N];
    for (p, &v) in place.iter_mut().zip(&row.vars) {
        *p = if v.wrapping_sub(o) < nl {
            Place::Local(v - o)
        } else if v.wrapping_sub(ss) < s_count {
            Place::Shared(v - ss)
        } else {
            return Err(Breakdown::InvalidRow { equation });
        };
    }
    if asm.validate && (1..N).any(|j| row.vars[..j].contains(&row.vars[j])) {
        return Err(Breakdown::InvalidRow { equation });
    }
    let (r, b) = (row.residual, row.perturbation);
    if !(r.is_finite() && b.is_finite()) {
        return Err(Breakdown::NonFiniteEvaluation);
    }
    let bw = b * asm.w[k];
    let sb = b * bw;
    if !(sb > f64::MIN_POSITIVE && sb.is_finite()) {
        return Err(Breakdown::SingularPerturbationCovariance {
            equation: Some(equation),
        });
    }
    let s = 1.0 / sb;
    let t = r * bw * s;
    asm.f += s * r * r;
    let (gr, gb) = (&row.grad_residual, &row.grad_perturbation);
    // Lower triangle, `h[k][j]` for `j ≥ k`.
    let mut h = [[0.0; N]; N];
    match asm.terms {
        BlockTerms::Information => h = information_terms(s, gr),
        BlockTerms::Curvature(curvature) => {
            let (s2, s2r) = (2.0 * s, 2.0 * s * r);
            let mut a = [0.0; N];
            for kk in 0..N {
                a[kk] = gr[kk] - t * gb[kk];
                asm.g[row.vars[kk]] += s2r * a[kk];
                asm.gn_diag[row.vars[kk]] += s2 * a[kk] * a[kk];
            }
            match curvature {
                Curvature::GaussNewton => {
                    for kk in 0..N {
                        let ak = s2 * a[kk];
                        for j in kk..N {
                            h[kk][j] = ak * a[j];
                        }
                    }
                }
                Curvature::Newton => {
                    let (mut v, mut w) = ([0.0; N], [0.0; N]);
                    for kk in 0..N {
                        v[kk] = s2 * t * gb[kk];
                        w[kk] = s2 * a[kk] - v[kk];
                    }
                    for kk in 0..N {
                        for j in kk..N {
                            h[kk][j] = w[j] * a[kk] - a[j] * v[kk];
                        }
                    }
                    for &(j, kk, v) in hess_r {
                        h[j.min(kk)][j.max(kk)] += s2r * v;
                    }
                    let s2rt = s2r * t;
                    for &(j, kk, v) in hess_b {
                        h[j.min(kk)][j.max(kk)] -= s2rt * v;
                    }
                }
            }
        }
    }
    if let Some(info) = asm.info.as_mut() {
        let hi = information_terms(s, gr);
        scatter(info.d, info.c, info.sh, asm.local, asm.shared, &place, &hi);
    }
    scatter(asm.d, asm.c, asm.sh, asm.local, asm.shared, &place, &h);
    Ok(())
}

/// A row's share of the information matrix, `s ∇r∇rᵀ` (lower triangle,
/// `outer_lower`'s products).
#[inline(always)]
fn information_terms<const N: usize>(s: f64, gr: &[f64; N]) -> [[f64; N]; N] {
    let mut h = [[0.0; N]; N];
    for kk in 0..N {
        let ck = s * gr[kk];
        for j in kk..N {
            h[kk][j] = ck * gr[j];
        }
    }
    h
}

/// Adds a row's lower triangle `h` to `D_b`, `C_b` and `S` by the places of
/// its unknowns.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn scatter<const N: usize>(
    d: &mut [f64],
    c: &mut [f64],
    sh: &mut [f64],
    nl: usize,
    s_count: usize,
    place: &[Place; N],
    h: &[[f64; N]; N],
) {
    // (Every entry lands in D_b, C_b or S, whose finiteness the solver
    // checks after each block.)
    for (kk, hk) in h.iter().enumerate() {
        for j in kk..N {
            let v = hk[j];
            match (place[j], place[kk]) {
                (Place::Local(a), Place::Local(b)) => d[a.max(b) + a.min(b) * nl] += v,
                (Place::Shared(i), Place::Local(a)) | (Place::Local(a), Place::Shared(i)) => {
                    c[a * s_count + i] += v
                }
                (Place::Shared(i), Place::Shared(i2)) => sh[i.max(i2) + i.min(i2) * s_count] += v,
            }
        }
    }
}
