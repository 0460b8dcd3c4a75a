//! The small dense kernels of the block-arrowhead factorisation, unrolled
//! for a block's size: Cholesky with reciprocal diagonal, substitutions,
//! one block's elimination, its parts of the inverse and of the 1-norm.

/// In-place Cholesky `A = LLᵀ` of a small column-major `n × n` matrix
/// (lower triangle read and written), with the *reciprocals* of `L`'s
/// diagonal stored on the diagonal: the substitutions then multiply
/// instead of dividing. Left-looking by columns, so that the inner loops
/// run down contiguous columns; callers pass a constant `n` for the small
/// block sizes, and inlining then unrolls the loops.
#[inline(always)]
pub(super) fn cholesky(a: &mut [f64], n: usize) -> bool {
    let a = &mut a[..n * n];
    for j in 0..n {
        let (left, right) = a.split_at_mut(j * n);
        let col = &mut right[j..n];
        for k in 0..j {
            let ck = &left[k * n + j..(k + 1) * n];
            let ljk = ck[0];
            for (x, y) in col.iter_mut().zip(ck) {
                *x -= ljk * y;
            }
        }
        let d = col[0];
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        let inv = 1.0 / d.sqrt();
        col[0] = inv;
        for x in &mut col[1..] {
            *x *= inv;
        }
    }
    true
}

/// `x ← L⁻¹ x` (`L` from [`cholesky`], reciprocal diagonal), by columns.
#[inline(always)]
pub(super) fn forward(l: &[f64], n: usize, x: &mut [f64]) {
    let (l, x) = (&l[..n * n], &mut x[..n]);
    for k in 0..n {
        let xk = x[k] * l[k + k * n];
        x[k] = xk;
        for (xi, li) in x[k + 1..].iter_mut().zip(&l[k * n + k + 1..(k + 1) * n]) {
            *xi -= li * xk;
        }
    }
}

/// `x ← L⁻ᵀ x` (`L` from [`cholesky`], reciprocal diagonal).
#[inline(always)]
pub(super) fn backward(l: &[f64], n: usize, x: &mut [f64]) {
    let (l, x) = (&l[..n * n], &mut x[..n]);
    for i in (0..n).rev() {
        let (head, tail) = x.split_at_mut(i + 1);
        head[i] = (head[i] - dot(tail, &l[i * n + i + 1..(i + 1) * n])) * l[i + i * n];
    }
}

/// `x −= c·y` over two equal-length rows.
#[inline(always)]
pub(super) fn axpy_neg(c: f64, y: &[f64], x: &mut [f64]) {
    for (xi, yi) in x.iter_mut().zip(y) {
        *xi -= c * yi;
    }
}

#[inline(always)]
pub(super) fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// `Y ← L⁻¹ Y` for an `n × s` row-major `Y` (rows are the block's
/// unknowns): forward substitution on whole rows.
#[inline(always)]
pub(super) fn forward_rows(l: &[f64], y: &mut [f64], n: usize, s: usize) {
    let (l, y) = (&l[..n * n], &mut y[..n * s]);
    for t in 0..n {
        let (done, rest) = y.split_at_mut(t * s);
        let row = &mut rest[..s];
        for u in 0..t {
            axpy_neg(l[t + u * n], &done[u * s..(u + 1) * s], row);
        }
        let inv = l[t + t * n];
        for v in row.iter_mut() {
            *v *= inv;
        }
    }
}

/// `Y ← L⁻ᵀ Y` for an `n × s` row-major `Y`.
#[inline(always)]
pub(super) fn backward_rows(l: &[f64], y: &mut [f64], n: usize, s: usize) {
    let (l, y) = (&l[..n * n], &mut y[..n * s]);
    for t in (0..n).rev() {
        let (head, done) = y.split_at_mut((t + 1) * s);
        let row = &mut head[t * s..];
        for u in t + 1..n {
            axpy_neg(l[u + t * n], &done[(u - t - 1) * s..(u - t) * s], row);
        }
        let inv = l[t + t * n];
        for v in row.iter_mut() {
            *v *= inv;
        }
    }
}

/// One block's part of the inverse: `D̃_b⁻¹`, `W_b = L_b⁻ᵀ Y_b` (in place
/// of `Y_b`) and `V_b = W_b S̃⁻¹`, the last two `n × s` row-major.
#[inline(always)]
pub(super) fn block_inverse_parts(
    l: &[f64],
    sinv: &[f64],
    dinv: &mut [f64],
    w: &mut [f64],
    v: &mut [f64],
    n: usize,
    s: usize,
) {
    for j in 0..n {
        let col = &mut dinv[j * n..(j + 1) * n];
        col[j] = 1.0;
        forward(l, n, col);
        backward(l, n, col);
    }
    backward_rows(l, w, n, s);
    // S̃⁻¹ is stored whole (both triangles): row m of it is column m.
    for t in 0..n {
        let (wt, vt) = (&w[t * s..(t + 1) * s], &mut v[t * s..(t + 1) * s]);
        for (m, &c) in wt.iter().enumerate() {
            axpy_neg(-c, &sinv[m * s..(m + 1) * s], vt);
        }
    }
}

/// One block's contributions to the column sums of `|S A S|`: its own
/// columns (`D` lower triangle, `C`) and the shared columns (`Cᵀ`).
#[inline(always)]
pub(super) fn block_norm1_parts(
    d: &[f64],
    c: &[f64],
    sc_b: &[f64],
    sc_s: &[f64],
    col_b: &mut [f64],
    col_s: &mut [f64],
    n: usize,
) {
    let s = sc_s.len();
    for j in 0..n {
        for i in j..n {
            let v = (sc_b[i] * d[i + j * n] * sc_b[j]).abs();
            col_b[j] += v;
            if i != j {
                col_b[i] += v;
            }
        }
        let row = &c[j * s..(j + 1) * s];
        let mut acc = 0.0;
        for ((cs, ck), sk) in col_s.iter_mut().zip(row).zip(sc_s) {
            let v = (sc_b[j] * ck * sk).abs();
            acc += v;
            *cs += v;
        }
        col_b[j] += acc;
    }
}

/// One block's rows and columns of `y = A x`: `y_b = D x_b + C x_s`, and
/// `y_s += Cᵀ x_b` (`D` lower triangle, `C` row-major).
#[inline(always)]
pub(super) fn block_mul(
    d: &[f64],
    c: &[f64],
    xb: &[f64],
    xs: &[f64],
    yb: &mut [f64],
    ys: &mut [f64],
    n: usize,
) {
    let s = xs.len();
    let (d, xb, yb) = (&d[..n * n], &xb[..n], &mut yb[..n]);
    for j in 0..n {
        let mut acc = d[j + j * n] * xb[j];
        for i in j + 1..n {
            acc += d[i + j * n] * xb[i];
        }
        for i in 0..j {
            acc += d[j + i * n] * xb[i];
        }
        let row = &c[j * s..(j + 1) * s];
        yb[j] = acc + dot(row, xs);
        axpy_neg(-xb[j], row, ys);
    }
}

/// One local block's share of a factorisation: scale and factor `D̃_b`
/// and form `Y_b = L_b⁻¹ C̃_b` (the Schur complement then takes every
/// block's `Y_bᵀY_b` in one product).
pub(super) struct Block<'a> {
    pub(super) l: &'a mut [f64],
    pub(super) d: &'a [f64],
    pub(super) c: &'a [f64],
    pub(super) y: &'a mut [f64],
    pub(super) sc_b: &'a [f64],
    pub(super) sc_s: &'a [f64],
    pub(super) mu: f64,
}

impl Block<'_> {
    #[inline(always)]
    pub(super) fn eliminate(self, n: usize) -> bool {
        let s = self.sc_s.len();
        let (l, d, sc_b) = (&mut self.l[..n * n], &self.d[..n * n], &self.sc_b[..n]);
        for j in 0..n {
            for i in j..n {
                l[i + j * n] = sc_b[i] * d[i + j * n] * sc_b[j];
            }
            l[j + j * n] += self.mu;
        }
        if !cholesky(l, n) {
            return false;
        }
        let (c, y) = (&self.c[..n * s], &mut self.y[..n * s]);
        for t in 0..n {
            let st = sc_b[t];
            for ((yi, ci), sk) in y[t * s..(t + 1) * s]
                .iter_mut()
                .zip(&c[t * s..(t + 1) * s])
                .zip(self.sc_s)
            {
                *yi = st * ci * sk;
            }
        }
        forward_rows(l, y, n, s);
        true
    }
}
