//! [`LinearCtls`] as a [`CtlsProblem`]: constant `H`, `Z` and structure
//! matrices, so `B(X) = Σⱼ xⱼ Fⱼ − F_{L+1}` is affine in `X`, the Jacobian
//! is `H` and the Lagrangian's Hessian vanishes.

use faer::reborrow::ReborrowMut;
use faer::{Mat, MatMut};

use crate::linear::LinearBlocks;
use crate::linear::LinearCtls;
use crate::noise::NoiseMatrix;
use crate::problem::{CtlsProblem, Dimensions};
use crate::rows::SeparableRows;

impl CtlsProblem for LinearCtls {
    fn dimensions(&self) -> Dimensions {
        Dimensions {
            equations: self.h.nrows(),
            parameters: self.h.ncols(),
            noise: self.q.dim(),
        }
    }

    fn residual(&self, x: &[f64], r: &mut [f64]) {
        // Column by column: each rᵢ sums hᵢⱼxⱼ in the order of j.
        r.fill(0.0);
        for (j, &xj) in x.iter().enumerate() {
            let col = self.h.col(j);
            for (i, ri) in r.iter_mut().enumerate() {
                *ri += col[i] * xj;
            }
        }
        for (ri, zi) in r.iter_mut().zip(&self.z) {
            *ri -= zi;
        }
    }

    fn jacobian(&self, _x: &[f64], mut jac: MatMut<'_, f64>) {
        jac.copy_from(&self.h);
    }

    fn perturbation_map(&self, x: &[f64], mut b: MatMut<'_, f64>) {
        let l = x.len();
        for (j, fj) in self.f.iter().enumerate() {
            let coef = if j < l { x[j] } else { -1.0 };
            for &(r, c, v) in fj.entries() {
                b[(r, c)] += coef * v;
            }
        }
    }

    fn separable_rows(&self) -> Option<&SeparableRows> {
        self.rows.as_ref()
    }

    fn coupled_blocks(&self) -> Option<&LinearBlocks> {
        self.blocks.as_deref()
    }

    fn perturbation_pattern(&self) -> Option<Vec<(usize, usize)>> {
        Some(
            self.f
                .iter()
                .flat_map(|fj| fj.entries().iter().map(|&(r, c, _)| (r, c)))
                .collect(),
        )
    }

    fn perturbation_values(&self, x: &[f64], values: &mut [f64]) {
        let l = x.len();
        let mut out = values.iter_mut();
        for (j, fj) in self.f.iter().enumerate() {
            let coef = if j < l { x[j] } else { -1.0 };
            for (&(_, _, v), slot) in fj.entries().iter().zip(&mut out) {
                *slot = coef * v;
            }
        }
    }

    fn perturbation_map_derivatives(
        &self,
        x: &[f64],
        e: &[f64],
        lambda: &[f64],
        mut be_x: MatMut<'_, f64>,
        mut btl_x: MatMut<'_, f64>,
    ) {
        for i in 0..x.len() {
            let mut col_n = be_x.rb_mut().col_mut(i);
            col_n.fill(0.0);
            for &(row, c, f) in self.f[i].entries() {
                col_n[row] += f * e[c];
            }
            let mut col_k = btl_x.rb_mut().col_mut(i);
            col_k.fill(0.0);
            for &(row, c, f) in self.f[i].entries() {
                col_k[c] += f * lambda[row];
            }
        }
    }

    fn lagrangian_hessian(&self, _x: &[f64], _lambda: &[f64], _e: &[f64], _hess: MatMut<'_, f64>) {
        // r is linear and B affine in X: no curvature.
    }

    fn noise_covariance(&self) -> NoiseMatrix {
        self.q.clone()
    }

    fn frobenius_gram(&self) -> Option<NoiseMatrix> {
        let k = self.q.dim();
        let mut g = Mat::<f64>::zeros(k, k);
        let mut diagonal = true;
        for fj in &self.f {
            // Group the entries of Fⱼ by row: (FⱼᵀFⱼ)_{ab} = Σ_r F(r,a) F(r,b).
            let mut by_row: Vec<Vec<(usize, f64)>> = vec![Vec::new(); fj.nrows()];
            for &(r, c, v) in fj.entries() {
                by_row[r].push((c, v));
            }
            for row in &by_row {
                for &(a, va) in row {
                    for &(b, vb) in row {
                        g[(a, b)] += va * vb;
                        diagonal &= a == b;
                    }
                }
            }
        }
        Some(if diagonal {
            NoiseMatrix::Diagonal((0..k).map(|i| g[(i, i)]).collect())
        } else {
            NoiseMatrix::Dense(g)
        })
    }
}
