//! One statement of a row for both of the core's evaluation paths: the
//! row-at-a-time [`RowJet`] and a row pushed into a block's [`BlockRows`]
//! (through [`BlockSink`]).

use ctls_core::{BlockRow, BlockRows, HessianEntry, Order, RowJet};

/// Where a model row writes its values and derivatives, indexed by the
/// position of each parameter in the list given to [`vars`](Self::vars).
pub(crate) trait RowSink {
    fn order(&self) -> Order;
    /// Declares the row's parameters (global indices).
    fn vars(&mut self, vars: &[usize]);
    fn value(&mut self, residual: f64, perturbation: f64);
    fn grad(&mut self, k: usize, residual: f64, perturbation: f64);
    fn hess_residual(&mut self, j: usize, k: usize, v: f64);
    fn hess_perturbation(&mut self, j: usize, k: usize, v: f64);
}

impl RowSink for RowJet {
    #[inline(always)]
    fn order(&self) -> Order {
        RowJet::order(self)
    }

    #[inline(always)]
    fn vars(&mut self, vars: &[usize]) {
        self.set_vars(vars);
    }

    #[inline(always)]
    fn value(&mut self, residual: f64, perturbation: f64) {
        self.residual = residual;
        self.perturbation = perturbation;
    }

    #[inline(always)]
    fn grad(&mut self, k: usize, residual: f64, perturbation: f64) {
        self.grad_residual()[k] = residual;
        self.grad_perturbation()[k] = perturbation;
    }

    #[inline(always)]
    fn hess_residual(&mut self, j: usize, k: usize, v: f64) {
        self.add_hess_residual(j, k, v);
    }

    #[inline(always)]
    fn hess_perturbation(&mut self, j: usize, k: usize, v: f64) {
        self.add_hess_perturbation(j, k, v);
    }
}

/// A row of a block, collected from the row statement and pushed, at its
/// size, when dropped by [`BlockSink::push`].
pub(crate) struct BlockSink {
    order: Order,
    n: usize,
    vars: [usize; 4],
    residual: f64,
    perturbation: f64,
    grad_r: [f64; 4],
    grad_b: [f64; 4],
    hess_r: [HessianEntry; 6],
    hess_b: [HessianEntry; 6],
    nr: usize,
    nb: usize,
}

impl BlockSink {
    #[inline(always)]
    pub fn new(order: Order) -> Self {
        Self {
            order,
            n: 0,
            vars: [0; 4],
            residual: 0.0,
            perturbation: 0.0,
            grad_r: [0.0; 4],
            grad_b: [0.0; 4],
            hess_r: [(0, 0, 0.0); 6],
            hess_b: [(0, 0, 0.0); 6],
            nr: 0,
            nb: 0,
        }
    }

    /// Pushes the collected row into `rows`.
    #[inline(always)]
    pub fn push(&self, rows: &mut BlockRows<'_>) {
        let (hr, hb) = (&self.hess_r[..self.nr], &self.hess_b[..self.nb]);
        match self.n {
            2 => rows.push(&self.row::<2>(), hr, hb),
            3 => rows.push(&self.row::<3>(), hr, hb),
            _ => rows.push(&self.row::<4>(), hr, hb),
        }
    }

    #[inline(always)]
    fn row<const N: usize>(&self) -> BlockRow<N> {
        BlockRow {
            vars: std::array::from_fn(|k| self.vars[k]),
            residual: self.residual,
            perturbation: self.perturbation,
            grad_residual: std::array::from_fn(|k| self.grad_r[k]),
            grad_perturbation: std::array::from_fn(|k| self.grad_b[k]),
        }
    }
}

impl RowSink for BlockSink {
    #[inline(always)]
    fn order(&self) -> Order {
        self.order
    }

    #[inline(always)]
    fn vars(&mut self, vars: &[usize]) {
        self.n = vars.len();
        self.vars[..vars.len()].copy_from_slice(vars);
    }

    #[inline(always)]
    fn value(&mut self, residual: f64, perturbation: f64) {
        self.residual = residual;
        self.perturbation = perturbation;
    }

    #[inline(always)]
    fn grad(&mut self, k: usize, residual: f64, perturbation: f64) {
        self.grad_r[k] = residual;
        self.grad_b[k] = perturbation;
    }

    #[inline(always)]
    fn hess_residual(&mut self, j: usize, k: usize, v: f64) {
        self.hess_r[self.nr] = (j, k, v);
        self.nr += 1;
    }

    #[inline(always)]
    fn hess_perturbation(&mut self, j: usize, k: usize, v: f64) {
        self.hess_b[self.nb] = (j, k, v);
        self.nb += 1;
    }
}
