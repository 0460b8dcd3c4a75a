//! Block-arrowhead normal equations, solved by eliminating the local blocks
//! (a Schur complement on the shared unknowns), as bundle adjusters do.
//!
//! ```text
//!     ┌ D₁          C₁ ┐
//! A = │    D₂       C₂ │      S̃ = S − Σ_b C_bᵀ D_b⁻¹ C_b
//!     │       ⋱     ⋮  │
//!     └ C₁ᵀ C₂ᵀ …   S  ┘
//! ```
//!
//! Memory and work are linear in the number of blocks: `O(Σ n_b² + n_b s)`
//! storage, `O(Σ n_b³ + n_b s² ) + O(s³)` per factorisation, for blocks of
//! size `n_b` and `s` shared unknowns. The per-block work is small dense
//! kernels unrolled for the block's size; the `Σ n_b s²` part is one
//! product over the blocks' `Y_b = L_b⁻¹ C̃_b` stacked (`S̃ = S − YᵀY`),
//! which is where the time goes when `s` is large.

use std::sync::Arc;

use faer::linalg::matmul::matmul;
use faer::linalg::matmul::triangular::{self, BlockStructure};
use faer::{Accum, Mat, MatMut, MatRef, Par};

use crate::covariance::{Covariance, CovarianceError, FactoredCovariance};
use crate::layout::ParameterLayout;
use crate::solver::system::{BlockParts, BlockPlace, NormalSystem};

const SHARED: u32 = u32::MAX;

/// In-place Cholesky `A = LLᵀ` of a small column-major `n × n` matrix
/// (lower triangle read and written), with the *reciprocals* of `L`'s
/// diagonal stored on the diagonal: the substitutions then multiply
/// instead of dividing. Left-looking by columns, so that the inner loops
/// run down contiguous columns; callers pass a constant `n` for the small
/// block sizes, and inlining then unrolls the loops.
#[inline(always)]
fn cholesky(a: &mut [f64], n: usize) -> bool {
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
fn forward(l: &[f64], n: usize, x: &mut [f64]) {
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
fn backward(l: &[f64], n: usize, x: &mut [f64]) {
    let (l, x) = (&l[..n * n], &mut x[..n]);
    for i in (0..n).rev() {
        let (head, tail) = x.split_at_mut(i + 1);
        head[i] = (head[i] - dot(tail, &l[i * n + i + 1..(i + 1) * n])) * l[i + i * n];
    }
}

/// `x −= c·y` over two equal-length rows.
#[inline(always)]
fn axpy_neg(c: f64, y: &[f64], x: &mut [f64]) {
    for (xi, yi) in x.iter_mut().zip(y) {
        *xi -= c * yi;
    }
}

#[inline(always)]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// `Y ← L⁻¹ Y` for an `n × s` row-major `Y` (rows are the block's
/// unknowns): forward substitution on whole rows.
#[inline(always)]
fn forward_rows(l: &[f64], y: &mut [f64], n: usize, s: usize) {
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
fn backward_rows(l: &[f64], y: &mut [f64], n: usize, s: usize) {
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
fn block_inverse_parts(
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
fn block_norm1_parts(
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
fn block_mul(d: &[f64], c: &[f64], xb: &[f64], xs: &[f64], yb: &mut [f64], ys: &mut [f64], n: usize) {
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
struct Block<'a> {
    l: &'a mut [f64],
    d: &'a [f64],
    c: &'a [f64],
    y: &'a mut [f64],
    sc_b: &'a [f64],
    sc_s: &'a [f64],
    mu: f64,
}

impl Block<'_> {
    #[inline(always)]
    fn eliminate(self, n: usize) -> bool {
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

/// Where everything lives in an [`ArrowheadSystem`]: fixed by the layout
/// and shared by every system of one solve.
#[derive(Debug)]
pub(crate) struct Structure {
    /// Block of each unknown (`SHARED` for shared ones) and its index in
    /// the block (or among the shared unknowns).
    owner: Vec<u32>,
    local: Vec<u32>,
    /// First unknown and size of each block.
    start: Vec<usize>,
    size: Vec<usize>,
    shared_start: usize,
    s: usize,
    /// Offsets of each block's `D` (`n²`, lower triangle used) and `C`
    /// (`n × s`, row-major: the couplings of one local unknown are
    /// contiguous) storage within their regions.
    d_off: Vec<usize>,
    c_off: Vec<usize>,
    /// Start of the `C` and `S` regions in the matrix storage, and its
    /// length.
    c0: usize,
    s0: usize,
    len: usize,
    /// The layout it was built for (the key of the per-thread reuse).
    layout: ParameterLayout,
}

impl Structure {
    fn new(layout: &ParameterLayout) -> Self {
        let n = layout.len();
        let s = layout.shared();
        let mut owner = vec![SHARED; n];
        let mut local = vec![0u32; n];
        let blocks = layout.blocks();
        let (mut start, mut size) = (Vec::with_capacity(blocks), Vec::with_capacity(blocks));
        let (mut d_off, mut c_off) = (Vec::with_capacity(blocks), Vec::with_capacity(blocks));
        let (mut dn, mut cn) = (0, 0);
        for b in 0..blocks {
            let r = layout.block(b);
            for (k, i) in r.clone().enumerate() {
                owner[i] = b as u32;
                local[i] = k as u32;
            }
            start.push(r.start);
            size.push(r.len());
            d_off.push(dn);
            c_off.push(cn);
            dn += r.len() * r.len();
            cn += r.len() * s;
        }
        let shared_start = layout.shared_start();
        for k in 0..s {
            local[shared_start + k] = k as u32;
        }
        Self {
            owner,
            local,
            start,
            size,
            shared_start,
            s,
            d_off,
            c_off,
            c0: dn,
            s0: dn + cn,
            len: dn + cn + s * s,
            layout: layout.clone(),
        }
    }
}

/// What one solve leaves for the next on the same thread: the structures
/// of the last few layouts and the storage of dropped systems. The radar
/// estimator runs five solves per case on two layouts; building every
/// structure and allocating (and zeroing) every system afresh cost ≈ 3 % of
/// a paper case, and at large P the fresh pages cost kernel time. Stored
/// matrices are never read before they are cleared or written, so reused
/// storage needs no zeroing.
#[derive(Default)]
struct Pool {
    structures: Vec<Arc<Structure>>,
    storage: Vec<Storage>,
}

/// The four arrays of an [`ArrowheadSystem`].
struct Storage {
    a: Vec<f64>,
    fd: Vec<f64>,
    fy: Vec<f64>,
    fs: Vec<f64>,
}

impl Storage {
    fn bytes(&self) -> usize {
        8 * (self.a.len() + self.fd.len() + self.fy.len() + self.fs.len())
    }
}

const POOL_STRUCTURES: usize = 4;
const POOL_SYSTEMS: usize = 8;
/// Only small systems' storage is kept (for large ones the allocation is
/// noise against the solve, and keeping it would raise the peak memory of
/// the next stage, whose layout differs).
const POOL_SYSTEM_BYTES: usize = 1 << 20;

thread_local! {
    static POOL: std::cell::RefCell<Pool> = std::cell::RefCell::new(Pool::default());
}

/// The structure of `layout`, reused when this thread built it recently.
fn structure_for(layout: &ParameterLayout) -> Arc<Structure> {
    let cached = POOL
        .try_with(|p| {
            let p = p.try_borrow().ok()?;
            p.structures.iter().find(|st| st.layout == *layout).cloned()
        })
        .ok()
        .flatten();
    cached.unwrap_or_else(|| {
        let st = Arc::new(Structure::new(layout));
        let _ = POOL.try_with(|p| {
            if let Ok(mut p) = p.try_borrow_mut() {
                if p.structures.len() == POOL_STRUCTURES {
                    p.structures.remove(0);
                }
                p.structures.push(Arc::clone(&st));
            }
        });
        st
    })
}

/// Storage for a system of structure `st`: reused if a dropped system of
/// the same sizes left some, fresh (zeroed) otherwise.
fn storage_for(st: &Structure) -> Storage {
    let (dn, cn, s) = (st.c0, st.s0 - st.c0, st.s);
    let fits =
        |g: &Storage| g.a.len() == st.len && g.fd.len() == dn && g.fy.len() == cn && g.fs.len() == s * s;
    let reused = POOL
        .try_with(|p| {
            let mut p = p.try_borrow_mut().ok()?;
            let i = p.storage.iter().position(fits)?;
            Some(p.storage.swap_remove(i))
        })
        .ok()
        .flatten();
    reused.unwrap_or_else(|| Storage {
        a: vec![0.0; st.len],
        fd: vec![0.0; dn],
        fy: vec![0.0; cn],
        fs: vec![0.0; s * s],
    })
}

impl Drop for ArrowheadSystem {
    fn drop(&mut self) {
        let storage = Storage {
            a: std::mem::take(&mut self.a),
            fd: std::mem::take(&mut self.fd),
            fy: std::mem::take(&mut self.fy),
            fs: std::mem::take(&mut self.fs),
        };
        let _ = POOL.try_with(|p| {
            if let Ok(mut p) = p.try_borrow_mut()
                && p.storage.len() < POOL_SYSTEMS
                && storage.bytes() <= POOL_SYSTEM_BYTES
            {
                p.storage.push(storage);
            }
        });
    }
}

/// A block-arrowhead symmetric system over a [`ParameterLayout`].
#[derive(Debug, Clone)]
pub(crate) struct ArrowheadSystem {
    st: Arc<Structure>,
    /// The matrix: every `D_b`, then every `C_b`, then `S` (lower
    /// triangle), in one vector so that assembly scatters into one slice.
    a: Vec<f64>,
    /// The factor: `L_b` per block, `Y_b = L_b⁻¹ C̃_b` (row-major, back
    /// to back: together the `K × s` matrix `Y`, `K = Σ n_b`), and the
    /// Cholesky factor of the Schur complement.
    fd: Vec<f64>,
    fy: Vec<f64>,
    fs: Vec<f64>,
}

impl ArrowheadSystem {
    fn with_structure(st: Arc<Structure>) -> Self {
        let Storage { a, fd, fy, fs } = storage_for(&st);
        Self { st, a, fd, fy, fs }
    }

    pub(crate) fn new(layout: &ParameterLayout) -> Self {
        Self::with_structure(structure_for(layout))
    }

    fn blocks(&self) -> usize {
        self.st.size.len()
    }

    fn d(&self) -> &[f64] {
        &self.a[..self.st.c0]
    }

    fn c(&self) -> &[f64] {
        &self.a[self.st.c0..self.st.s0]
    }

    fn ss(&self) -> &[f64] {
        &self.a[self.st.s0..]
    }

    /// `y ← A x` (original `A`).
    fn mul(&self, x: &[f64], y: &mut [f64]) {
        let s = self.st.s;
        let (x_l, xs) = x.split_at(self.st.shared_start);
        let (y_l, y_s) = y.split_at_mut(self.st.shared_start);
        let (xs, y_s) = (&xs[..s], &mut y_s[..s]);
        y_s.fill(0.0);
        for b in 0..self.blocks() {
            let (o, n) = (self.st.start[b], self.st.size[b]);
            let d = &self.d()[self.st.d_off[b]..self.st.d_off[b] + n * n];
            let c = &self.c()[self.st.c_off[b]..self.st.c_off[b] + n * s];
            let (xb, yb) = (&x_l[o..o + n], &mut y_l[o..o + n]);
            with_size!(n, |m| block_mul(d, c, xb, xs, yb, y_s, m));
        }
        let ss = &self.a[self.st.s0..];
        for k in 0..s {
            y_s[k] += ss[k + k * s] * xs[k];
            for i in k + 1..s {
                let v = ss[i + k * s];
                y_s[i] += v * xs[k];
                y_s[k] += v * xs[i];
            }
        }
    }

    /// `rhs ← (S A S + μI)⁻¹ rhs` in scaled coordinates, with the current
    /// factor.
    fn solve_scaled(&mut self, rhs: &mut [f64]) {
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
    fn scaled_norm1(&self, scale: &[f64]) -> f64 {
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
    fn inverse_norm1_estimate(&mut self) -> f64 {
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

impl ArrowheadSystem {
    /// Where parameter `v` goes: `(shared, index in its block or among the
    /// shared)`, and its block.
    #[inline(always)]
    fn slot_of(&self, v: usize) -> (bool, usize, u32) {
        let o = self.st.owner[v];
        (o == SHARED, self.st.local[v] as usize, o)
    }

    #[inline(always)]
    fn add_pair(
        &mut self,
        dbase: usize,
        cbase: usize,
        nb: usize,
        (js, lj): (bool, usize),
        (ks, lk): (bool, usize),
        v: f64,
    ) {
        let s = self.st.s;
        let (lo, hi) = (lj.min(lk), lj.max(lk));
        match (js, ks) {
            (false, false) => self.a[dbase + hi + lo * nb] += v,
            (false, true) => self.a[self.st.c0 + cbase + lj * s + lk] += v,
            (true, false) => self.a[self.st.c0 + cbase + lk * s + lj] += v,
            (true, true) => self.a[self.st.s0 + hi + lo * s] += v,
        }
    }

    fn bases(&self, block: u32) -> (usize, usize, usize) {
        if block == SHARED {
            (0, 0, 0)
        } else {
            let b = block as usize;
            (self.st.d_off[b], self.st.c_off[b], self.st.size[b])
        }
    }

    /// `add_local` for rows of `N` parameters (unrolled), `h[k][j]` holding
    /// entry `(j, k)`.
    #[inline(always)]
    fn add_local_n<const N: usize>(&mut self, vars: &[usize; N], h: &[[f64; N]; N]) {
        let mut slot = [(false, 0usize); N];
        let mut block = SHARED;
        for k in 0..N {
            let (sh, l, o) = self.slot_of(vars[k]);
            slot[k] = (sh, l);
            if !sh {
                block = o;
            }
        }
        let (dbase, cbase, nb) = self.bases(block);
        // Rows listing their local unknowns first, each group in increasing
        // order (as problems usually do), map entry (j, k) to storage
        // without comparing: unrolled for each count of local unknowns.
        let mut nl = 0;
        let mut canonical = true;
        for k in 0..N {
            if !slot[k].0 {
                canonical &= nl == k && (k == 0 || slot[k].1 > slot[k - 1].1);
                nl += 1;
            } else if k > nl {
                canonical &= slot[k].1 > slot[k - 1].1;
            }
        }
        let code = slot.map(|(_, l)| l);
        let bases = (dbase, cbase, nb);
        match (canonical, nl) {
            (true, 0) => self.add_canonical::<N, 0>(&code, bases, h),
            (true, 1) => self.add_canonical::<N, 1>(&code, bases, h),
            (true, 2) => self.add_canonical::<N, 2>(&code, bases, h),
            (true, 3) => self.add_canonical::<N, 3>(&code, bases, h),
            (true, 4) => self.add_canonical::<N, 4>(&code, bases, h),
            (true, 5) => self.add_canonical::<N, 5>(&code, bases, h),
            (true, 6) => self.add_canonical::<N, 6>(&code, bases, h),
            _ => {
                for k in 0..N {
                    for j in k..N {
                        self.add_pair(dbase, cbase, nb, slot[j], slot[k], h[k][j]);
                    }
                }
            }
        }
    }

    /// `add_local_n` for a row whose first `NL` unknowns are local, in
    /// increasing order, and the rest shared, in increasing order: `code`
    /// holds their indices in the block or among the shared unknowns.
    #[inline(always)]
    fn add_canonical<const N: usize, const NL: usize>(
        &mut self,
        code: &[usize; N],
        (dbase, cbase, nb): (usize, usize, usize),
        h: &[[f64; N]; N],
    ) {
        let (c0, s0, s) = (self.st.c0, self.st.s0, self.st.s);
        let nl = NL.min(N);
        let a = &mut self.a;
        for k in 0..nl {
            for j in k..nl {
                a[dbase + code[j] + code[k] * nb] += h[k][j];
            }
            for j in nl..N {
                a[c0 + cbase + code[k] * s + code[j]] += h[k][j];
            }
        }
        for k in nl..N {
            for j in k..N {
                a[s0 + code[j] + code[k] * s] += h[k][j];
            }
        }
    }

    fn add_local_any(&mut self, vars: &[usize], h: &[f64]) {
        let n = vars.len();
        let mut slot = Vec::with_capacity(n);
        let mut block = SHARED;
        for &v in vars {
            let (sh, l, o) = self.slot_of(v);
            slot.push((sh, l));
            if !sh {
                block = o;
            }
        }
        let (dbase, cbase, nb) = self.bases(block);
        for k in 0..n {
            for j in k..n {
                self.add_pair(dbase, cbase, nb, slot[j], slot[k], h[j + k * n]);
            }
        }
    }
}

impl NormalSystem for ArrowheadSystem {
    fn for_layout(layout: &ParameterLayout) -> Self {
        Self::new(layout)
    }

    fn like(&self) -> Self {
        Self::with_structure(Arc::clone(&self.st))
    }

    fn dim(&self) -> usize {
        self.st.owner.len()
    }

    fn clear(&mut self) {
        self.a.fill(0.0);
    }

    fn add_local(&mut self, vars: &[usize], h: &[f64]) {
        self.add_local_any(vars, h)
    }

    #[inline(always)]
    fn add_local_array<const N: usize>(&mut self, vars: &[usize; N], h: &[[f64; N]; N]) {
        self.add_local_n::<N>(vars, h);
    }

    #[inline]
    fn add_block(&mut self, place: BlockPlace, d: &[f64], c: &[f64]) {
        let (b, n) = (place.block, place.size);
        let (dof, cof, s) = (self.st.d_off[b], self.st.c_off[b], self.st.s);
        for (a, v) in self.a[dof..dof + n * n].iter_mut().zip(&d[..n * n]) {
            *a += v;
        }
        let c0 = self.st.c0 + cof;
        for (a, v) in self.a[c0..c0 + n * s].iter_mut().zip(&c[..n * s]) {
            *a += v;
        }
    }

    #[inline(always)]
    fn block_parts(&mut self, b: usize) -> Option<BlockParts<'_>> {
        let st = &*self.st;
        let (n, s) = (st.size[b], st.s);
        let (dof, cof) = (st.d_off[b], st.c_off[b]);
        let (dc, sh) = self.a.split_at_mut(st.s0);
        let (d, c) = dc.split_at_mut(st.c0);
        Some(BlockParts {
            d: &mut d[dof..dof + n * n],
            c: &mut c[cof..cof + n * s],
            sh,
        })
    }

    fn add_shared(&mut self, h: &[f64]) {
        let s0 = self.st.s0;
        for (a, v) in self.a[s0..].iter_mut().zip(h) {
            *a += v;
        }
    }

    fn add_dense(&mut self, h: &Mat<f64>) {
        let n = self.dim();
        let vars: Vec<usize> = (0..n).collect();
        let flat: Vec<f64> = (0..n * n).map(|jk| h[(jk % n, jk / n)]).collect();
        self.add_local(&vars, &flat);
    }

    fn factor(&mut self, scale: &[f64], mu: f64) -> bool {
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

    fn solve_in_place(&mut self, scale: &[f64], rhs: &mut [f64]) {
        for (r, s) in rhs.iter_mut().zip(scale) {
            *r *= s;
        }
        self.solve_scaled(rhs);
        for (r, s) in rhs.iter_mut().zip(scale) {
            *r *= s;
        }
    }

    fn product(&self, x: &[f64], y: &mut [f64]) {
        self.mul(x, y);
    }

    fn into_covariance(mut self, middle: Option<Self>) -> Result<Covariance, CovarianceError> {
        let n = self.dim();
        let mut scale = vec![0.0; n];
        for (i, sc) in scale.iter_mut().enumerate() {
            let v = match (self.st.owner[i], self.st.local[i] as usize) {
                (SHARED, k) => self.ss()[k + k * self.st.s],
                (b, k) => {
                    let nb = self.st.size[b as usize];
                    self.d()[self.st.d_off[b as usize] + k + k * nb]
                }
            };
            if !(v.is_finite() && v > 0.0) {
                return Err(CovarianceError::Singular);
            }
            *sc = 1.0 / v.sqrt();
        }
        if !self.factor(&scale, 0.0) {
            return Err(CovarianceError::Singular);
        }
        let norm = self.scaled_norm1(&scale);
        let inv_norm = self.inverse_norm1_estimate();
        let reciprocal_condition = if norm > 0.0 && inv_norm > 0.0 {
            1.0 / (norm * inv_norm)
        } else {
            0.0
        };
        if !(reciprocal_condition > 64.0 * f64::EPSILON * n as f64) {
            return Err(CovarianceError::Singular);
        }
        Ok(Covariance::from_factored(
            Box::new(ArrowheadCovariance::new(self, scale, middle)),
            reciprocal_condition,
        ))
    }
}

/// The inverse of a factored arrowhead matrix, by blocks:
/// `Σ_bb = D̃_b⁻¹ + W_b S̃⁻¹ W_bᵀ`, `Σ_bc = W_b S̃⁻¹ W_cᵀ`, `Σ_bs = −W_b S̃⁻¹`,
/// `Σ_ss = S̃⁻¹`, with `W_b = D̃_b⁻¹ C̃_b = L_b⁻ᵀ Y_b` (in scaled
/// coordinates). With a sandwich middle `M`, entries are computed from
/// columns of `A⁻¹` instead.
#[derive(Debug, Clone)]
pub(crate) struct ArrowheadCovariance {
    sys: ArrowheadSystem,
    scale: Vec<f64>,
    /// `D̃_b⁻¹` per block (`n_b²`), `W_b` and `V_b = W_b S̃⁻¹` (`n_b × s`).
    dinv: Vec<f64>,
    w: Vec<f64>,
    v: Vec<f64>,
    sinv: Vec<f64>,
    middle: Option<ArrowheadSystem>,
}

impl ArrowheadCovariance {
    fn new(sys: ArrowheadSystem, scale: Vec<f64>, middle: Option<ArrowheadSystem>) -> Self {
        let s = sys.st.s;
        let mut dinv = vec![0.0; sys.st.c0];
        let mut w = sys.fy.clone();
        let mut sinv = vec![0.0; s * s];
        for k in 0..s {
            let col = &mut sinv[k * s..(k + 1) * s];
            col[k] = 1.0;
            forward(&sys.fs, s, col);
            backward(&sys.fs, s, col);
        }
        let mut v = vec![0.0; w.len()];
        for b in 0..sys.blocks() {
            let (n, dof, cof) = (sys.st.size[b], sys.st.d_off[b], sys.st.c_off[b]);
            let l = &sys.fd[dof..dof + n * n];
            let (dinv_b, w_b, v_b) = (
                &mut dinv[dof..dof + n * n],
                &mut w[cof..cof + n * s],
                &mut v[cof..cof + n * s],
            );
            with_size!(n, |m| block_inverse_parts(l, &sinv, dinv_b, w_b, v_b, m, s));
        }
        Self {
            sys,
            scale,
            dinv,
            w,
            v,
            sinv,
            middle,
        }
    }

    pub(crate) fn dim(&self) -> usize {
        self.scale.len()
    }

    /// `(A⁻¹)_ij` in scaled coordinates.
    fn inverse_scaled(&self, i: usize, j: usize) -> f64 {
        let sys = &self.sys;
        let s = sys.st.s;
        match (
            (sys.st.owner[i], sys.st.local[i] as usize),
            (sys.st.owner[j], sys.st.local[j] as usize),
        ) {
            ((SHARED, a), (SHARED, b)) => self.sinv[a + b * s],
            ((SHARED, a), (bj, lj)) | ((bj, lj), (SHARED, a)) => {
                -self.v[sys.st.c_off[bj as usize] + lj * s + a]
            }
            ((bi, li), (bj, lj)) => {
                let (ci, cj) = (sys.st.c_off[bi as usize], sys.st.c_off[bj as usize]);
                let mut v = dot(
                    &self.v[ci + li * s..ci + (li + 1) * s],
                    &self.w[cj + lj * s..cj + (lj + 1) * s],
                );
                if bi == bj {
                    v += self.dinv[sys.st.d_off[bi as usize] + li + lj * sys.st.size[bi as usize]];
                }
                v
            }
        }
    }

    /// Column `j` of `A⁻¹` (original coordinates).
    fn inverse_column(&self, j: usize) -> Vec<f64> {
        let n = self.dim();
        let mut col: Vec<f64> = (0..n).map(|i| self.inverse_scaled(i, j)).collect();
        for (i, c) in col.iter_mut().enumerate() {
            *c *= self.scale[i] * self.scale[j];
        }
        col
    }

    pub(crate) fn get(&self, i: usize, j: usize) -> f64 {
        match &self.middle {
            None => self.scale[i] * self.inverse_scaled(i, j) * self.scale[j],
            Some(m) => {
                // (A⁻¹ M A⁻¹)_ij = colᵢᵀ M colⱼ.
                let (ci, cj) = (self.inverse_column(i), self.inverse_column(j));
                let mut mc = vec![0.0; cj.len()];
                m.mul(&cj, &mut mc);
                ci.iter().zip(&mc).map(|(a, b)| a * b).sum()
            }
        }
    }
}

impl FactoredCovariance for ArrowheadCovariance {
    fn dim(&self) -> usize {
        ArrowheadCovariance::dim(self)
    }

    fn get(&self, i: usize, j: usize) -> f64 {
        ArrowheadCovariance::get(self, i, j)
    }
}
