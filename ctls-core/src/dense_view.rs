//! A separable problem seen through the general dense trait.

use faer::MatMut;

use crate::noise::NoiseMatrix;
use crate::problem::{CtlsProblem, Dimensions};
use crate::row::Order;
use crate::separable::{SeparableProblem, record_row};
use crate::writer::{RecordedRow, RowRecords};

/// Presents a [`SeparableProblem`] as a general [`CtlsProblem`] with a
/// diagonal perturbation map, so that it can be solved by the dense
/// general path — a reference implementation (the two paths derive the
/// Hessian independently) and the baseline the structured path is
/// measured against.
#[derive(Debug, Clone, Copy)]
pub struct DenseView<'a, P: ?Sized>(pub &'a P);

impl<P: SeparableProblem + ?Sized> DenseView<'_, P> {
    /// `f` on every row; a row that cannot be stated is seen as a row of
    /// NaN values, which the dense solver reports as a breakdown.
    fn for_each_row(&self, x: &[f64], order: Order, mut f: impl FnMut(usize, &RecordedRow<'_>)) {
        let mut records = RowRecords::default();
        for i in 0..self.0.equations() {
            records.clear();
            if record_row(self.0, i, x, order, &mut records).is_ok() {
                f(i, &records.get(0));
            } else {
                let nan = RecordedRow {
                    vars: &[],
                    residual: f64::NAN,
                    perturbation: f64::NAN,
                    grad_r: &[],
                    grad_b: &[],
                    hess_r: &[],
                    hess_b: &[],
                };
                f(i, &nan);
            }
        }
    }
}

impl<P: SeparableProblem + ?Sized> CtlsProblem for DenseView<'_, P> {
    fn dimensions(&self) -> Dimensions {
        let n = self.0.equations();
        Dimensions {
            equations: n,
            parameters: self.0.layout().len(),
            noise: n,
        }
    }

    fn residual(&self, x: &[f64], r: &mut [f64]) {
        self.for_each_row(x, Order::Value, |i, jet| r[i] = jet.residual);
    }

    fn jacobian(&self, x: &[f64], mut jac: MatMut<'_, f64>) {
        self.for_each_row(x, Order::Gradient, |i, jet| {
            let p = jet;
            for (k, &v) in p.vars.iter().enumerate() {
                jac[(i, v)] += p.grad_r[k];
            }
        });
    }

    fn perturbation_map(&self, x: &[f64], mut b: MatMut<'_, f64>) {
        self.for_each_row(x, Order::Value, |i, jet| b[(i, i)] = jet.perturbation);
    }

    fn perturbation_map_derivatives(
        &self,
        x: &[f64],
        e: &[f64],
        lambda: &[f64],
        mut be_x: MatMut<'_, f64>,
        mut btl_x: MatMut<'_, f64>,
    ) {
        self.for_each_row(x, Order::Gradient, |i, jet| {
            let p = jet;
            for (k, &v) in p.vars.iter().enumerate() {
                be_x[(i, v)] += p.grad_b[k] * e[i];
                btl_x[(i, v)] += p.grad_b[k] * lambda[i];
            }
        });
    }

    fn lagrangian_hessian(&self, x: &[f64], lambda: &[f64], e: &[f64], mut hess: MatMut<'_, f64>) {
        self.for_each_row(x, Order::Hessian, |i, jet| {
            let p = jet;
            let terms = p
                .hess_r
                .iter()
                .map(|&t| (t, 1.0))
                .chain(p.hess_b.iter().map(|&t| (t, e[i])));
            for ((j, k, v), w) in terms {
                let (vj, vk) = (p.vars[j], p.vars[k]);
                hess[(vj, vk)] += lambda[i] * w * v;
                if vj != vk {
                    hess[(vk, vj)] += lambda[i] * w * v;
                }
            }
        });
    }

    fn noise_covariance(&self) -> NoiseMatrix {
        NoiseMatrix::Diagonal(
            (0..self.0.equations())
                .map(|i| self.0.noise_variance(i))
                .collect(),
        )
    }

    fn frobenius_gram(&self) -> Option<NoiseMatrix> {
        (0..self.0.equations())
            .map(|i| self.0.frobenius_gram(i))
            .collect::<Option<Vec<_>>>()
            .map(NoiseMatrix::Diagonal)
    }
}
