//! Where the rows go: the [`RowWriter`] a problem pushes its rows into,
//! and the records of rows as stated.

use crate::error::Breakdown;
use crate::row::{ANY_PLACES, HessianEntry, NoiseTerm, Order, Row};
use crate::solver::assembly::{BlockSums, LocalSums, RowVariance};

/// Where a problem pushes its rows, in equation order.
///
/// The solver hands one to [`SeparableProblem::evaluate_row`](crate::SeparableProblem::evaluate_row)
/// (which pushes exactly one row) or to
/// [`BlockProblem::evaluate_block`](crate::BlockProblem::evaluate_block)
/// (which pushes the block's rows). A row that names a parameter outside
/// the layout or of another local block, a second-derivative entry beyond
/// `N`, or a wrong number of rows makes the solver report
/// [`Breakdown::InvalidRow`] for that equation; nothing panics.
pub struct RowWriter<'a> {
    order: Order,
    first_row: usize,
    rows: usize,
    next: usize,
    error: Option<Breakdown>,
    sink: Sink<'a>,
    /// `(x, x0, b)`: rows are evaluated at `x0` and taken linearised at `x`
    /// (see [`frozen`](Self::frozen)).
    freeze: Option<(&'a [f64], &'a [f64], Frozen<'a>)>,
}

/// What a frozen row's `b` becomes, and the variance it is summed with.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Frozen<'a> {
    /// `b = −1`, the stated variance.
    MinusOne,
    /// `b(x₀)`, summed as `b = −1` with the variance `b(x₀)² w`.
    KeepB,
    /// `b(x₀)`, summed as `b = −1` with the variance `b(x₀)²/gᵢ`, `gᵢ`
    /// indexed by equation.
    Gram(&'a [f64]),
}

/// What becomes of the rows.
pub(crate) enum Sink<'a> {
    /// Summed into one local block's part of the normal equations.
    Block(BlockSums<'a>),
    /// Summed into a system row by row, by global index.
    Local(LocalSums<'a>),
    /// Handed as stated to a visitor, with its equation.
    Visit(&'a mut dyn FnMut(usize, &RecordedRow<'_>)),
}

impl std::fmt::Debug for RowWriter<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RowWriter")
            .field("order", &self.order)
            .field("first_row", &self.first_row)
            .field("rows", &self.rows)
            .field("next", &self.next)
            .finish()
    }
}

impl<'a> RowWriter<'a> {
    /// A writer for equations `first_row..first_row + rows`.
    pub(crate) fn new(order: Order, first_row: usize, rows: usize, sink: Sink<'a>) -> Self {
        Self {
            order,
            first_row,
            rows,
            next: 0,
            error: None,
            sink,
            freeze: None,
        }
    }

    /// What the solver asks for: derivatives beyond it may be left zero
    /// (and second derivatives out).
    #[inline(always)]
    pub fn order(&self) -> Order {
        self.order
    }

    /// The rows pushed so far.
    #[inline(always)]
    pub(crate) fn pushed(&self) -> usize {
        self.next
    }

    /// Runs `f` on a view of the rows still to come whose pushed rows,
    /// evaluated at `x0`, are taken linearised at `x`: `r + ∇rᵀ(x − x0)`,
    /// `b` frozen as `how` says, no gradient of `b` and no second
    /// derivatives. The view asks for [`Order::Gradient`] (the shift needs
    /// the gradient).
    pub(crate) fn frozen<R>(
        &mut self,
        x: &[f64],
        x0: &[f64],
        how: Frozen<'_>,
        f: impl FnOnce(&mut RowWriter<'_>) -> R,
    ) -> R {
        let (first_row, rows) = (self.first_row + self.next, self.rows.saturating_sub(self.next));
        let done = self.next.min(self.rows);
        let sink = match &mut self.sink {
            Sink::Block(a) => Sink::Block(a.reborrow(done)),
            Sink::Local(a) => Sink::Local(a.reborrow(done)),
            Sink::Visit(f) => Sink::Visit(&mut **f),
        };
        let mut view = RowWriter {
            order: Order::Gradient,
            first_row,
            rows,
            next: 0,
            error: None,
            sink,
            freeze: Some((x, x0, how)),
        };
        let out = f(&mut view);
        let (next, error) = (view.next, view.error);
        let sums = match &view.sink {
            Sink::Block(v) => Some((v.f, 0.0)),
            Sink::Local(v) => Some((v.f, v.check)),
            Sink::Visit(_) => None,
        };
        match (&mut self.sink, sums) {
            (Sink::Block(a), Some((f, _))) => a.f = f,
            (Sink::Local(a), Some((f, check))) => {
                a.f = f;
                a.check = check;
            }
            _ => {}
        }
        self.next += next;
        if self.error.is_none() {
            self.error = error;
        }
        out
    }

    /// The first error a pushed row met.
    pub(crate) fn error(&self) -> Option<Breakdown> {
        self.error
    }

    /// The sink with what it summed, or the first error, or
    /// [`Breakdown::InvalidRow`] if another number of rows than declared
    /// was pushed.
    #[inline(always)]
    pub(crate) fn into_sink(self) -> Result<Sink<'a>, Breakdown> {
        match self.error {
            Some(e) => Err(e),
            None if self.next != self.rows => Err(Breakdown::InvalidRow {
                equation: self.first_row + self.next.min(self.rows),
            }),
            None => Ok(self.sink),
        }
    }

    /// Whether every row was valid and as many as declared were pushed.
    pub(crate) fn finish(self) -> Result<(), Breakdown> {
        self.into_sink().map(drop)
    }

    /// Pushes the next row, with the entries of `∇²rᵢ` (`hess_residual`)
    /// and `∇²bᵢ` (`hess_perturbation`); both may be empty below
    /// [`Order::Hessian`].
    #[inline(always)]
    pub fn push<const N: usize>(
        &mut self,
        row: &Row<N>,
        hess_residual: &[HessianEntry],
        hess_perturbation: &[HessianEntry],
    ) {
        self.push_placed::<N, ANY_PLACES>(row, hess_residual, hess_perturbation);
    }

    /// [`push`](Self::push) for a row of a block statement whose first `L`
    /// parameters are the block's own and the rest shared ones, in that
    /// order: the solver then sums it into the block's normal equations
    /// with one test for the whole row instead of one per parameter, and
    /// at fixed offsets when the local parameters are the block's first
    /// ones in order. A row that is not so placed is reported as
    /// [`Breakdown::InvalidRow`].
    #[inline(always)]
    pub fn push_local_first<const N: usize, const L: usize>(
        &mut self,
        row: &Row<N>,
        hess_residual: &[HessianEntry],
        hess_perturbation: &[HessianEntry],
    ) {
        self.push_placed::<N, L>(row, hess_residual, hess_perturbation);
    }

    /// [`push`](Self::push) with the places of the row's parameters
    /// declared (`L` local first) or not (`ANY_PLACES`).
    #[inline(always)]
    fn push_placed<const N: usize, const L: usize>(
        &mut self,
        row: &Row<N>,
        hess_residual: &[HessianEntry],
        hess_perturbation: &[HessianEntry],
    ) {
        if let Some((x, x0, how)) = self.freeze {
            if row.vars.iter().any(|&v| v >= x.len().min(x0.len())) {
                self.next += 1;
                self.error.get_or_insert(Breakdown::InvalidRow {
                    equation: self.first_row + self.next - 1,
                });
                return;
            }
            let shift = row
                .vars
                .iter()
                .zip(&row.grad_residual)
                .map(|(&v, g)| g * (x[v] - x0[v]))
                .sum::<f64>();
            let frozen = Row {
                vars: row.vars,
                residual: row.residual + shift,
                perturbation: match how {
                    Frozen::MinusOne => -1.0,
                    Frozen::KeepB | Frozen::Gram(_) => row.perturbation,
                },
                grad_residual: row.grad_residual,
                grad_perturbation: [0.0; N],
            };
            let variance = match how {
                Frozen::MinusOne => RowVariance::Stated,
                Frozen::KeepB => RowVariance::FrozenB,
                Frozen::Gram(g) => {
                    let equation = self.first_row + self.next;
                    RowVariance::Frozen(g.get(equation).map_or(f64::NAN, |g| row.perturbation.powi(2) / g))
                }
            };
            self.take::<N, L>(&frozen, &[], &[], variance);
        } else {
            self.take::<N, L>(row, hess_residual, hess_perturbation, RowVariance::Stated);
        }
    }

    /// Pushes the next row when it carries several noise terms (see
    /// [`NoiseTerm`]): `row.perturbation` and `row.grad_perturbation` are
    /// ignored and replaced by the folded `β = √(Σ_t ω_t b_t²)` and its
    /// gradient `Σ_t ω_t b_t ∇b_t / β`; `hess_terms[t]` are the entries of
    /// `∇²b_t` (empty below [`Order::Hessian`]), from which `∇²β` follows.
    #[inline]
    pub fn push_terms<const N: usize, const T: usize>(
        &mut self,
        row: &Row<N>,
        hess_residual: &[HessianEntry],
        terms: &[NoiseTerm<N>; T],
        hess_terms: [&[HessianEntry]; T],
    ) {
        let mut folded = *row;
        let beta = terms
            .iter()
            .map(|t| t.variance * t.coefficient * t.coefficient)
            .sum::<f64>()
            .sqrt();
        folded.perturbation = beta;
        folded.grad_perturbation = [0.0; N];
        if !(beta > 0.0) || self.order == Order::Value {
            self.push(&folded, &[], &[]);
            return;
        }
        for t in terms {
            for (g, dt) in folded.grad_perturbation.iter_mut().zip(&t.gradient) {
                *g += t.variance * t.coefficient * dt / beta;
            }
        }
        if self.order < Order::Hessian {
            self.push(&folded, &[], &[]);
            return;
        }
        // ∇²β = (Σ_t ω_t (∇b_t ∇b_tᵀ + b_t ∇²b_t) − ∇β ∇βᵀ) / β, lower
        // triangle (entries above it stay zero).
        let mut hess = [[(0usize, 0usize, 0.0f64); N]; N];
        let gb = folded.grad_perturbation;
        for k in 0..N {
            for j in k..N {
                let outer: f64 = terms
                    .iter()
                    .map(|t| t.variance * t.gradient[j] * t.gradient[k])
                    .sum();
                hess[k][j] = (j, k, (outer - gb[j] * gb[k]) / beta);
            }
        }
        for (t, entries) in terms.iter().zip(hess_terms) {
            for &(j, k, v) in entries {
                if j >= N || k >= N {
                    self.next += 1;
                    self.error.get_or_insert(Breakdown::InvalidRow {
                        equation: self.first_row + self.next - 1,
                    });
                    return;
                }
                let (j, k) = (j.max(k), j.min(k));
                hess[k][j].2 += t.variance * t.coefficient * v / beta;
            }
        }
        self.push(&folded, hess_residual, hess.as_flattened());
    }

    /// [`push`](Self::push) after any freezing, the row summed with
    /// `variance` (a frozen row's weight formed as the linearisation always
    /// formed it).
    #[inline(always)]
    fn take<const N: usize, const L: usize>(
        &mut self,
        row: &Row<N>,
        hess_r: &[HessianEntry],
        hess_b: &[HessianEntry],
        variance: RowVariance,
    ) {
        let k = self.next;
        self.next += 1;
        if self.error.is_some() {
            return;
        }
        let equation = self.first_row + k;
        if k >= self.rows {
            self.error = Some(Breakdown::InvalidRow { equation });
            return;
        }
        // The block path is the hot one: a problem's block statement should
        // compile to it alone, the other sinks out of line.
        let outcome = match &mut self.sink {
            Sink::Block(a) => a.add_row::<N, L>(equation, k, row, hess_r, hess_b, variance),
            Sink::Local(a) => a.add_row_out_of_line(equation, k, row, hess_r, hess_b, variance),
            Sink::Visit(f) => visit(&mut **f, equation, row, hess_r, hess_b),
        };
        if let Err(e) = outcome {
            self.error = Some(e);
        }
    }
}

/// Hands a row to a visitor (its second-derivative entries checked: the
/// sums check theirs as they index with them).
#[inline(never)]
fn visit<const N: usize>(
    f: &mut dyn FnMut(usize, &RecordedRow<'_>),
    equation: usize,
    row: &Row<N>,
    hess_r: &[HessianEntry],
    hess_b: &[HessianEntry],
) -> Result<(), Breakdown> {
    let outside = |e: &HessianEntry| e.0 >= N || e.1 >= N;
    if hess_r.iter().any(outside) || hess_b.iter().any(outside) {
        return Err(Breakdown::InvalidRow { equation });
    }
    f(
        equation,
        &RecordedRow {
            vars: &row.vars,
            residual: row.residual,
            perturbation: row.perturbation,
            grad_r: &row.grad_residual,
            grad_b: &row.grad_perturbation,
            hess_r,
            hess_b,
        },
    );
    Ok(())
}

/// Rows recorded as a problem states them (flat storage, reusable).
///
/// What the solver sees of a problem: for checks, for a stage that reads
/// another problem's rows, for tests.
#[derive(Debug, Clone, Default)]
pub struct RowRecords {
    heads: Vec<Head>,
    vars: Vec<usize>,
    grad_r: Vec<f64>,
    grad_b: Vec<f64>,
    hess_r: Vec<HessianEntry>,
    hess_b: Vec<HessianEntry>,
}

#[derive(Debug, Clone, Copy)]
struct Head {
    vars: usize,
    n: usize,
    residual: f64,
    perturbation: f64,
    hess_r: (usize, usize),
    hess_b: (usize, usize),
}

/// One recorded row: a [`Row`] and its second-derivative entries.
#[derive(Debug, Clone, Copy)]
pub struct RecordedRow<'a> {
    /// The parameters the row touches.
    pub vars: &'a [usize],
    /// The residual `rᵢ`.
    pub residual: f64,
    /// The perturbation coefficient `bᵢ`.
    pub perturbation: f64,
    /// `∂rᵢ/∂x_{vars[k]}`.
    pub grad_r: &'a [f64],
    /// `∂bᵢ/∂x_{vars[k]}`.
    pub grad_b: &'a [f64],
    /// Entries of `∇²rᵢ`.
    pub hess_r: &'a [HessianEntry],
    /// Entries of `∇²bᵢ`.
    pub hess_b: &'a [HessianEntry],
}

impl RowRecords {
    /// Forgets every row, keeping the storage.
    pub fn clear(&mut self) {
        self.heads.clear();
        self.vars.clear();
        self.grad_r.clear();
        self.grad_b.clear();
        self.hess_r.clear();
        self.hess_b.clear();
    }

    /// The number of rows recorded.
    pub fn len(&self) -> usize {
        self.heads.len()
    }

    /// Whether no row is recorded.
    pub fn is_empty(&self) -> bool {
        self.heads.is_empty()
    }

    /// Appends a row.
    pub fn push(&mut self, t: &RecordedRow<'_>) {
        self.heads.push(Head {
            vars: self.vars.len(),
            n: t.vars.len(),
            residual: t.residual,
            perturbation: t.perturbation,
            hess_r: (self.hess_r.len(), t.hess_r.len()),
            hess_b: (self.hess_b.len(), t.hess_b.len()),
        });
        self.vars.extend_from_slice(t.vars);
        self.grad_r.extend_from_slice(t.grad_r);
        self.grad_b.extend_from_slice(t.grad_b);
        self.hess_r.extend_from_slice(t.hess_r);
        self.hess_b.extend_from_slice(t.hess_b);
    }

    /// Row `i` of those recorded.
    ///
    /// # Panics
    /// If `i` is not below [`len`](Self::len).
    pub fn get(&self, i: usize) -> RecordedRow<'_> {
        let h = self.heads[i];
        let v = h.vars..h.vars + h.n;
        RecordedRow {
            vars: &self.vars[v.clone()],
            residual: h.residual,
            perturbation: h.perturbation,
            grad_r: &self.grad_r[v.clone()],
            grad_b: &self.grad_b[v],
            hess_r: &self.hess_r[h.hess_r.0..h.hess_r.0 + h.hess_r.1],
            hess_b: &self.hess_b[h.hess_b.0..h.hess_b.0 + h.hess_b.1],
        }
    }
}
