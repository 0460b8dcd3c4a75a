//! A linear problem whose noise components each enter one equation,
//! stated as a separable problem.

use faer::MatRef;

use crate::layout::ParameterLayout;
use crate::row::{HessianEntry, Order, Row};
use crate::separable::SeparableProblem;
use crate::writer::RowWriter;

/// The largest `L` the row statement takes (the solver's rows are
/// fixed-size).
const MAX_PARAMETERS: usize = 6;

/// The rows of a classical CTLS problem (constant `H`, `Z`, `Fⱼ`) whose
/// noise components each enter exactly one equation, with a diagonal `Q`:
/// `Σ` is diagonal, `Σᵢᵢ = Σ_k Q_kk b_ik(X)²` with `b_ik = Σⱼ xⱼ Fⱼ(i, k) −
/// F_{L+1}(i, k)`, and the cost separates by equation. Each row folds its
/// noise components into one coefficient `βᵢ = √Σᵢᵢ` exactly (as
/// [`RowWriter::push_terms`] does), so the separable path solves it in
/// `O(N)`.
///
/// [`CtlsSolver::solve`](crate::CtlsSolver::solve) takes this statement
/// by itself for a [`LinearCtls`](crate::LinearCtls) of this shape
/// ([`Storage::Separable`](crate::Storage::Separable)) and expands the
/// perturbation back to the `K` components
/// ([`perturbation`](Self::perturbation)).
#[derive(Debug, Clone)]
pub struct SeparableRows {
    layout: ParameterLayout,
    /// `H`, row-major.
    h: Vec<f64>,
    z: Vec<f64>,
    k: usize,
    /// Row `i`'s components are `start[i]..start[i + 1]` of `column` and
    /// `coefficients` (`L + 1` values each: `F₁(i, k) … F_{L+1}(i, k)`).
    start: Vec<usize>,
    column: Vec<usize>,
    coefficients: Vec<f64>,
    /// `Q_kk` of each component.
    variance: Vec<f64>,
}

impl SeparableRows {
    /// The statement of `H`, `Z`, the structure matrices (as `(row,
    /// column, value)` entries of each `Fⱼ`) and the diagonal of `Q`, if
    /// every noise component enters exactly one equation, every equation
    /// carries noise and `L ≤ 6`; `None` otherwise.
    pub fn new(h: MatRef<'_, f64>, z: &[f64], f: &[&[(usize, usize, f64)]], q: &[f64]) -> Option<Self> {
        let (n, l, k) = (h.nrows(), h.ncols(), q.len());
        if l == 0 || l > MAX_PARAMETERS || f.len() != l + 1 || z.len() != n {
            return None;
        }
        let mut owner = vec![usize::MAX; k];
        for fj in f {
            for &(i, c, _) in *fj {
                if i >= n || c >= k || (owner[c] != usize::MAX && owner[c] != i) {
                    return None;
                }
                owner[c] = i;
            }
        }
        // Components by equation, in column order (a component no `Fⱼ`
        // touches has a zero column in `B` and is left out).
        let mut start = vec![0usize; n + 1];
        for &i in owner.iter().filter(|&&i| i != usize::MAX) {
            start[i + 1] += 1;
        }
        for i in 0..n {
            start[i + 1] += start[i];
        }
        if (0..n).any(|i| start[i] == start[i + 1]) {
            return None;
        }
        let mut next = start.clone();
        let mut slot = vec![0; k];
        let mut column = vec![0; start[n]];
        for (c, &i) in owner.iter().enumerate().filter(|(_, i)| **i != usize::MAX) {
            slot[c] = next[i];
            column[next[i]] = c;
            next[i] += 1;
        }
        let mut coefficients = vec![0.0; start[n] * (l + 1)];
        for (j, fj) in f.iter().enumerate() {
            for &(_, c, v) in *fj {
                coefficients[slot[c] * (l + 1) + j] += v;
            }
        }
        Some(Self {
            layout: ParameterLayout::dense(l),
            h: (0..n).flat_map(|i| (0..l).map(move |j| h[(i, j)])).collect(),
            z: z.to_vec(),
            k,
            start,
            variance: column.iter().map(|&c| q[c]).collect(),
            column,
            coefficients,
        })
    }

    /// `βᵢ` and the components' `b_ik` at `x`, for the perturbation.
    fn coefficients_at<'a>(&'a self, i: usize, x: &'a [f64]) -> impl Iterator<Item = (usize, f64, f64)> + 'a {
        let l = self.layout.len();
        (self.start[i]..self.start[i + 1]).map(move |t| {
            let c = &self.coefficients[t * (l + 1)..(t + 1) * (l + 1)];
            let b = (0..l).map(|j| x[j] * c[j]).sum::<f64>() - c[l];
            (self.column[t], b, self.variance[t])
        })
    }

    /// The optimal perturbation `E*` (`K` components) from the separable
    /// solution's per-equation perturbation `e` at `x`: component `k` of
    /// equation `i` takes `Q_kk b_ik eᵢ / βᵢ`.
    pub fn perturbation(&self, x: &[f64], e: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; self.k];
        for (i, &ei) in e.iter().enumerate().take(self.z.len()) {
            let beta = self
                .coefficients_at(i, x)
                .map(|(_, b, w)| w * b * b)
                .sum::<f64>()
                .sqrt();
            if beta > 0.0 {
                for (c, b, w) in self.coefficients_at(i, x) {
                    out[c] = w * b * ei / beta;
                }
            }
        }
        out
    }

    fn row<const N: usize>(&self, i: usize, x: &[f64], out: &mut RowWriter<'_>) {
        let mut row = Row::new(std::array::from_fn(|j| j));
        let h = &self.h[i * N..(i + 1) * N];
        row.residual = (0..N).map(|j| h[j] * x[j]).sum::<f64>() - self.z[i];
        row.grad_residual.copy_from_slice(h);
        // β² = Σ_t ω_t b_t², b_t affine in x with gradient F(·, t).
        let (mut beta2, mut grad) = (0.0, [0.0; N]);
        for t in self.start[i]..self.start[i + 1] {
            let c = &self.coefficients[t * (N + 1)..(t + 1) * (N + 1)];
            let b = (0..N).map(|j| x[j] * c[j]).sum::<f64>() - c[N];
            let w = self.variance[t];
            beta2 += w * b * b;
            for j in 0..N {
                grad[j] += w * b * c[j];
            }
        }
        let beta = beta2.sqrt();
        row.perturbation = beta;
        if !(beta > 0.0) || out.order() == Order::Value {
            out.push(&row, &[], &[]);
            return;
        }
        for g in &mut grad {
            *g /= beta;
        }
        row.grad_perturbation = grad;
        if out.order() < Order::Hessian {
            out.push(&row, &[], &[]);
            return;
        }
        // ∇²β = (Σ_t ω_t ∇b_t ∇b_tᵀ − ∇β ∇βᵀ) / β.
        let mut hess = [[(0usize, 0usize, 0.0f64); N]; N];
        for k in 0..N {
            for j in k..N {
                let outer: f64 = (self.start[i]..self.start[i + 1])
                    .map(|t| {
                        let c = &self.coefficients[t * (N + 1)..(t + 1) * (N + 1)];
                        self.variance[t] * c[j] * c[k]
                    })
                    .sum();
                hess[k][j] = (j, k, (outer - grad[j] * grad[k]) / beta);
            }
        }
        let entries: &[HessianEntry] = hess.as_flattened();
        out.push(&row, &[], entries);
    }
}

impl SeparableProblem for SeparableRows {
    fn layout(&self) -> &ParameterLayout {
        &self.layout
    }

    fn equations(&self) -> usize {
        self.z.len()
    }

    /// The components' variances are folded into `βᵢ`.
    fn noise_variance(&self, _row: usize) -> f64 {
        1.0
    }

    fn evaluate_row(&self, i: usize, x: &[f64], out: &mut RowWriter<'_>) {
        match self.layout.len() {
            1 => self.row::<1>(i, x, out),
            2 => self.row::<2>(i, x, out),
            3 => self.row::<3>(i, x, out),
            4 => self.row::<4>(i, x, out),
            5 => self.row::<5>(i, x, out),
            _ => self.row::<6>(i, x, out),
        }
    }
}
