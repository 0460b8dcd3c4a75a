//! Factorisation and solves: the blocks eliminated, the Schur complement
//! factored, and the solves and norm estimates that use the factor.

use faer::linalg::matmul::matmul;
use faer::linalg::matmul::triangular::{self, BlockStructure};
use faer::{Accum, MatMut, MatRef, Par};

use super::ArrowheadSystem;
use super::kernels::{Block, backward, block_norm1_parts, cholesky, forward};

impl ArrowheadSystem {
    /// Factors `S A S + μ I` with `S = diag(scale)`; `false` if it is not
    /// positive definite.
    pub(super) fn factor_scaled(&mut self, scale: &[f64], mu: f64) -> bool {
        let s = self.st.s;
        let ss0 = self.st.shared_start;
        let sc_s = &scale[ss0..ss0 + s];
        for k in 0..s {
            // Lower triangle only: the factorisation reads no more.
            let (col, src) = (
                &mut self.fs[k * s..(k + 1) * s],
                &self.a[self.st.s0 + k * s..self.st.s0 + (k + 1) * s],
            );
            for i in k..s {
                col[i] = sc_s[i] * src[i] * sc_s[k];
            }
            col[k] += mu;
        }
        for b in 0..self.blocks() {
            let (o, n) = (self.st.start[b], self.st.size[b]);
            let (dof, cof) = (self.st.d_off[b], self.st.c_off[b]);
            let block = Block {
                l: &mut self.fd[dof..dof + n * n],
                d: &self.a[dof..dof + n * n],
                c: &self.a[self.st.c0 + cof..self.st.c0 + cof + n * s],
                y: &mut self.fy[cof..cof + n * s],
                sc_b: &scale[o..o + n],
                sc_s,
                mu,
            };
            let ok = with_size!(n, |m| block.eliminate(m));
            if !ok {
                return false;
            }
        }
        if s == 0 {
            return true;
        }
        // S̃ −= Σ_b Y_bᵀY_b = YᵀY for the stacked rows Y of every block (the
        // `Y_b` are stored back to back, row-major): one rank-K product,
        // K = Σ n_b, instead of a small update per block.
        let k = self.fy.len() / s;
        if k > 0 {
            let yt = MatRef::from_column_major_slice(&self.fy, s, k);
            triangular::matmul(
                MatMut::from_column_major_slice_mut(&mut self.fs, s, s),
                BlockStructure::TriangularLower,
                Accum::Add,
                yt,
                BlockStructure::Rectangular,
                yt.transpose(),
                BlockStructure::Rectangular,
                -1.0,
                Par::Seq,
            );
        }
        cholesky(&mut self.fs, s)
    }

    /// `rhs ← (S A S + μI)⁻¹ rhs` in scaled coordinates, with the current
    /// factor.
    pub(super) fn solve_scaled(&self, rhs: &mut [f64]) {
        let s = self.st.s;
        let ss = self.st.shared_start;
        let (head, rs) = rhs.split_at_mut(ss);
        let rs = &mut rs[..s];
        for b in 0..self.blocks() {
            let (o, n) = (self.st.start[b], self.st.size[b]);
            let l = &self.fd[self.st.d_off[b]..self.st.d_off[b] + n * n];
            with_size!(n, |m| forward(l, m, &mut head[o..o + m]));
        }
        if s == 0 {
            for b in 0..self.blocks() {
                let (o, n) = (self.st.start[b], self.st.size[b]);
                let l = &self.fd[self.st.d_off[b]..self.st.d_off[b] + n * n];
                with_size!(n, |m| backward(l, m, &mut head[o..o + m]));
            }
            return;
        }
        // The blocks' Y_b stacked are one K × s matrix whose rows follow the
        // local unknowns: r_s −= Yᵀz and z −= Y x_s are one product each.
        let yt = MatRef::from_column_major_slice(&self.fy, s, ss);
        matmul(
            MatMut::from_column_major_slice_mut(rs, s, 1),
            Accum::Add,
            yt,
            MatRef::from_column_major_slice(head, ss, 1),
            -1.0,
            Par::Seq,
        );
        forward(&self.fs, s, rs);
        backward(&self.fs, s, rs);
        matmul(
            MatMut::from_column_major_slice_mut(head, ss, 1),
            Accum::Add,
            yt.transpose(),
            MatRef::from_column_major_slice(rs, s, 1),
            -1.0,
            Par::Seq,
        );
        for b in 0..self.blocks() {
            let (o, n) = (self.st.start[b], self.st.size[b]);
            let l = &self.fd[self.st.d_off[b]..self.st.d_off[b] + n * n];
            with_size!(n, |m| backward(l, m, &mut head[o..o + m]));
        }
    }

    /// `max_j Σ_i |Ã_ij|` of the scaled matrix `Ã = S A S`.
    pub(super) fn scaled_norm1(&self, scale: &[f64]) -> f64 {
        let mut col = vec![0.0; self.st.owner.len()];
        let s = self.st.s;
        let ss = self.st.shared_start;
        let (col_b, col_s) = col.split_at_mut(ss);
        for b in 0..self.blocks() {
            let (o, n) = (self.st.start[b], self.st.size[b]);
            let d = &self.d()[self.st.d_off[b]..];
            let c = &self.c()[self.st.c_off[b]..];
            with_size!(n, |m| block_norm1_parts(
                d,
                c,
                &scale[o..o + m],
                &scale[ss..],
                &mut col_b[o..o + m],
                col_s,
                m
            ));
        }
        let sm = self.ss();
        for k in 0..s {
            for i in 0..s {
                let (lo, hi) = (i.min(k), i.max(k));
                col[ss + k] += (scale[ss + i] * sm[hi + lo * s] * scale[ss + k]).abs();
            }
        }
        col.iter().copied().fold(0.0, f64::max)
    }

    /// Hager–Higham estimate of `‖Ã⁻¹‖₁` from solves with the factor.
    pub(super) fn inverse_norm1_estimate(&self) -> f64 {
        let n = self.st.owner.len();
        if n == 0 {
            return 0.0;
        }
        let mut x = vec![1.0 / n as f64; n];
        let mut y = x.clone();
        let mut estimate = 0.0;
        // Two or three rounds are the norm (Higham 1988); five bound it.
        for _ in 0..5 {
            y.copy_from_slice(&x);
            self.solve_scaled(&mut y);
            estimate = y.iter().map(|v| v.abs()).sum::<f64>();
            let mut z: Vec<f64> = y.iter().map(|v| if *v >= 0.0 { 1.0 } else { -1.0 }).collect();
            self.solve_scaled(&mut z);
            let (j, zmax) =
                z.iter().enumerate().fold(
                    (0, 0.0f64),
                    |(bj, bv), (i, v)| if v.abs() > bv { (i, v.abs()) } else { (bj, bv) },
                );
            let ztx: f64 = z.iter().zip(&x).map(|(a, b)| a * b).sum();
            if zmax <= ztx {
                break;
            }
            x.fill(0.0);
            x[j] = 1.0;
        }
        // Higham's safeguard: an alternating vector catches what the
        // iteration misses.
        let mut b: Vec<f64> = (0..n)
            .map(|i| {
                let sign = if i % 2 == 0 { 1.0 } else { -1.0 };
                sign * (1.0 + i as f64 / (n.max(2) - 1) as f64)
            })
            .collect();
        self.solve_scaled(&mut b);
        let alt = 2.0 * b.iter().map(|v| v.abs()).sum::<f64>() / (3.0 * n as f64);
        estimate.max(alt)
    }
}
