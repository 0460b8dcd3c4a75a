//! The consumer side of the row API: what the solver makes of each pushed
//! row.
//!
//! A row's terms (the cost `s r²`, the gradient `2sr a`, the curvature,
//! the information `s ∇r∇rᵀ`, with `s = 1/(w b²)`, `t = r/b`,
//! `a = ∇r − t∇b`; docs/ctls-derivation.md §4) are formed by one kernel
//! for rows of `N` parameters and summed either into one local block's
//! `D_b`, `C_b` and the shared `S` ([`BlockSums`], the block path) or into a
//! whole system by global index ([`LocalSums`], the row path). Both sum
//! every entry from zero in equation order, so the two paths give the
//! same bits.

use crate::error::Breakdown;
use crate::row::{ANY_PLACES, HessianEntry, Row};
use crate::solver::arrowhead::ArrowheadSystem;
use crate::solver::options::Curvature;
use crate::solver::system::{DenseSystem, NormalSystem};

/// What a block pass forms of each row.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum BlockTerms {
    /// The cost, gradient, `diag(GN)` and the curvature.
    Curvature(Curvature),
    /// The information matrix `Σ s ∇r∇rᵀ`.
    Information,
}

/// What a row-by-row pass forms of each row.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Terms {
    /// The cost only.
    Value,
    /// The cost and the optimal perturbation `−t` of each row.
    Perturbation,
    /// The cost, gradient, `diag(GN)` and the curvature.
    Curvature(Curvature),
    /// The information matrix `Σ s ∇r∇rᵀ`.
    Information,
}

/// `s = 1/(w b²)` and `t = r/b` of a row, checked: one division (its
/// latency sits on every row's critical path): `r/b = r·bw·s`.
#[inline(always)]
fn weights(equation: usize, r: f64, b: f64, w: f64) -> Result<(f64, f64), Breakdown> {
    if !(r.is_finite() && b.is_finite()) {
        return Err(Breakdown::NonFiniteEvaluation);
    }
    let bw = b * w;
    let sb = b * bw;
    if !(sb > f64::MIN_POSITIVE && sb.is_finite()) {
        return Err(Breakdown::SingularPerturbationCovariance {
            equation: Some(equation),
        });
    }
    let s = 1.0 / sb;
    Ok((s, r * bw * s))
}

/// The variance a row is summed with.
#[derive(Debug, Clone, Copy)]
pub(crate) enum RowVariance {
    /// Its own `b` and the stated `w`.
    Stated,
    /// A row whose `b` is frozen (no gradient): `b = −1` with the variance
    /// `b² w`.
    FrozenB,
    /// A frozen row: `b = −1` with this variance.
    Frozen(f64),
}

impl RowVariance {
    /// The `(b, w)` a row stated with `b` and `w` is summed with.
    #[inline(always)]
    fn of(self, b: f64, w: f64) -> (f64, f64) {
        match self {
            Self::Stated => (b, w),
            Self::FrozenB => (-1.0, b.powi(2) * w),
            Self::Frozen(v) => (-1.0, v),
        }
    }
}

/// The row kernel: adds the row's gradient and Gauss–Newton diagonal into
/// `g`, `gn_diag` (by global index) and returns its curvature, lower
/// triangle `h[k][j]` for `j ≥ k`, into `h` (`false` if a
/// second-derivative entry indexes beyond `N`):
///
/// ```text
/// ∇φ  = 2sr a,     GN = 2s aaᵀ,
/// ∇²φ = 2s[aaᵀ − t(∇b aᵀ + a ∇bᵀ)] + 2sr(∇²r − t∇²b) = w aᵀ − a vᵀ + …,
/// v = 2st∇b,  w = 2sa − v.
/// ```
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn curvature_terms<const N: usize>(
    row: &Row<N>,
    hess_r: &[HessianEntry],
    hess_b: &[HessianEntry],
    s: f64,
    t: f64,
    curvature: Curvature,
    g: &mut [f64],
    gn_diag: &mut [f64],
    h: &mut [[f64; N]; N],
) -> bool {
    let (r, gr, gb) = (row.residual, &row.grad_residual, &row.grad_perturbation);
    let (s2, s2r) = (2.0 * s, 2.0 * s * r);
    let mut a = [0.0; N];
    for k in 0..N {
        a[k] = gr[k] - t * gb[k];
        g[row.vars[k]] += s2r * a[k];
        gn_diag[row.vars[k]] += s2 * a[k] * a[k];
    }
    match curvature {
        Curvature::GaussNewton => {
            for k in 0..N {
                let ak = s2 * a[k];
                for j in k..N {
                    h[k][j] = ak * a[j];
                }
            }
        }
        Curvature::Newton => {
            let (mut v, mut w) = ([0.0; N], [0.0; N]);
            for k in 0..N {
                v[k] = s2 * t * gb[k];
                w[k] = s2 * a[k] - v[k];
            }
            for k in 0..N {
                for j in k..N {
                    h[k][j] = w[j] * a[k] - a[j] * v[k];
                }
            }
            // An entry beyond the row's size is the problem's error,
            // reported, not a panic.
            let mut valid = true;
            for &(j, k, v) in hess_r {
                match h.get_mut(j.min(k)).and_then(|hk| hk.get_mut(j.max(k))) {
                    Some(e) => *e += s2r * v,
                    None => valid = false,
                }
            }
            let s2rt = s2r * t;
            for &(j, k, v) in hess_b {
                match h.get_mut(j.min(k)).and_then(|hk| hk.get_mut(j.max(k))) {
                    Some(e) => *e -= s2rt * v,
                    None => valid = false,
                }
            }
            return valid;
        }
    }
    true
}

/// A row's share of the information matrix, `s ∇r∇rᵀ` (lower triangle).
#[inline(always)]
fn information_terms<const N: usize>(s: f64, gr: &[f64; N]) -> [[f64; N]; N] {
    let mut h = [[0.0; N]; N];
    for k in 0..N {
        let ck = s * gr[k];
        for j in k..N {
            h[k][j] = ck * gr[j];
        }
    }
    h
}

#[inline(always)]
fn trace<const N: usize>(h: &[[f64; N]; N]) -> f64 {
    (0..N).map(|k| h[k][k]).sum()
}

// ---------------------------------------------------------------------------
// The block path.

/// Where a row's parameter goes: the block's `j`-th or the `i`-th shared.
#[derive(Debug, Clone, Copy)]
enum Place {
    Local(usize),
    Shared(usize),
}

/// One local block's sums: its rows' terms into `D_b`, `C_b` and `S`.
pub(crate) struct BlockSums<'a> {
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
    pub sums: Parts<'a>,
    /// The cost so far, summed on row by row.
    pub f: f64,
    /// Check that no row names a parameter twice (on a first pass).
    pub validate: bool,
    /// Also the information matrix of the same rows, into its own parts
    /// (the pass that the covariance would otherwise repeat at the same
    /// point).
    pub info: Option<Parts<'a>>,
}

/// `D_b`, `C_b` and `S` being summed.
pub(crate) struct Parts<'a> {
    pub d: &'a mut [f64],
    pub c: &'a mut [f64],
    pub sh: &'a mut [f64],
}

impl Parts<'_> {
    fn reborrow(&mut self) -> Parts<'_> {
        Parts {
            d: &mut *self.d,
            c: &mut *self.c,
            sh: &mut *self.sh,
        }
    }

    /// Adds a row's lower triangle `h` by the places of its unknowns.
    #[inline(always)]
    fn scatter<const N: usize>(&mut self, nl: usize, s_count: usize, place: &[Place; N], h: &[[f64; N]; N]) {
        // (Every entry lands in D_b, C_b or S, whose finiteness the solver
        // checks after each block.) The slices are taken out of `self`
        // first so that they stay in registers across the stores.
        let Parts { d, c, sh } = self;
        let (d, c, sh): (&mut [f64], &mut [f64], &mut [f64]) = (d, c, sh);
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
}

impl Parts<'_> {
    /// Adds a row's lower triangle `h`: by `place` (`L == ANY_PLACES`) or
    /// by its declared places `index` (`prefix`: at the block's first
    /// unknowns, in order).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn scatter_row<const N: usize, const L: usize>(
        &mut self,
        nl: usize,
        s_count: usize,
        place: &[Place; N],
        index: &[usize; N],
        prefix: bool,
        h: &[[f64; N]; N],
    ) {
        if L == ANY_PLACES {
            self.scatter(nl, s_count, place, h);
        } else if prefix {
            self.scatter_placed::<N, L, true>(nl, s_count, index, h);
        } else {
            self.scatter_placed::<N, L, false>(nl, s_count, index, h);
        }
    }

    /// Adds the lower triangle `h` of a row whose first `L` parameters are
    /// the block's (`index`: in the block) and the rest shared (`index`:
    /// among the shared), entry by entry in the order of [`Parts::scatter`]
    /// with every destination known without a test.
    #[inline(always)]
    fn scatter_placed<const N: usize, const L: usize, const PREFIX: bool>(
        &mut self,
        nl: usize,
        s_count: usize,
        index: &[usize; N],
        h: &[[f64; N]; N],
    ) {
        let Parts { d, c, sh } = self;
        let (d, c, sh): (&mut [f64], &mut [f64], &mut [f64]) = (d, c, sh);
        let l = L.min(N);
        for k in 0..l {
            // (`PREFIX`: the local parameters are the block's first ones,
            // in order, and D_b's entries sit at fixed offsets.)
            let ak = if PREFIX { k } else { index[k] };
            for j in k..l {
                let aj = if PREFIX { j } else { index[j] };
                d[aj.max(ak) + aj.min(ak) * nl] += h[k][j];
            }
            for j in l..N {
                c[ak * s_count + index[j]] += h[k][j];
            }
        }
        for k in l..N {
            for j in k..N {
                let (i, i2) = (index[j], index[k]);
                sh[i.max(i2) + i.min(i2) * s_count] += h[k][j];
            }
        }
    }
}

impl<'a> BlockSums<'a> {
    /// The same sums for the rows from `done` on.
    pub(crate) fn reborrow(&mut self, done: usize) -> BlockSums<'_> {
        BlockSums {
            terms: self.terms,
            w: &self.w[done.min(self.w.len())..],
            start: self.start,
            local: self.local,
            shared_start: self.shared_start,
            shared: self.shared,
            g: &mut *self.g,
            gn_diag: &mut *self.gn_diag,
            sums: self.sums.reborrow(),
            f: self.f,
            validate: self.validate,
            info: self.info.as_mut().map(Parts::reborrow),
        }
    }

    /// Row `k` of the block (equation `equation`), summed with `variance`;
    /// `L`: the row's first `L` parameters are the block's own and the rest
    /// shared (`ANY_PLACES`: not declared).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn add_row<const N: usize, const L: usize>(
        &mut self,
        equation: usize,
        k: usize,
        row: &Row<N>,
        hess_r: &[HessianEntry],
        hess_b: &[HessianEntry],
        variance: RowVariance,
    ) -> Result<(), Breakdown> {
        let (o, nl, ss, s_count) = (self.start, self.local, self.shared_start, self.shared);
        let mut place = [Place::Local(0); N];
        let mut index = [0usize; N];
        let mut prefix = true;
        if L == ANY_PLACES {
            for (p, &v) in place.iter_mut().zip(&row.vars) {
                *p = if v.wrapping_sub(o) < nl {
                    Place::Local(v - o)
                } else if v.wrapping_sub(ss) < s_count {
                    Place::Shared(v - ss)
                } else {
                    return Err(Breakdown::InvalidRow { equation });
                };
            }
        } else {
            // Declared places: one test for the whole row.
            let mut placed = L <= N;
            for (j, (i, &v)) in index.iter_mut().zip(&row.vars).enumerate() {
                let (base, count) = if j < L { (o, nl) } else { (ss, s_count) };
                *i = v.wrapping_sub(base);
                placed &= *i < count;
                prefix &= j >= L || *i == j;
            }
            if !placed {
                return Err(Breakdown::InvalidRow { equation });
            }
        }
        if self.validate && (1..N).any(|j| row.vars[..j].contains(&row.vars[j])) {
            return Err(Breakdown::InvalidRow { equation });
        }
        let (b, w) = variance.of(row.perturbation, self.w[k]);
        let (s, t) = weights(equation, row.residual, b, w)?;
        self.f += s * row.residual * row.residual;
        let mut h = [[0.0; N]; N];
        match self.terms {
            BlockTerms::Information => h = information_terms(s, &row.grad_residual),
            BlockTerms::Curvature(c) => {
                if !curvature_terms(row, hess_r, hess_b, s, t, c, self.g, self.gn_diag, &mut h) {
                    return Err(Breakdown::InvalidRow { equation });
                }
            }
        }
        if let Some(info) = self.info.as_mut() {
            let hi = information_terms(s, &row.grad_residual);
            info.scatter_row::<N, L>(nl, s_count, &place, &index, prefix, &hi);
        }
        self.sums
            .scatter_row::<N, L>(nl, s_count, &place, &index, prefix, &h);
        Ok(())
    }
}

// ---------------------------------------------------------------------------
// The row path.

/// A system that takes rows by global index.
pub(crate) enum LocalTarget<'a> {
    Dense(&'a mut DenseSystem),
    Arrowhead(&'a mut ArrowheadSystem),
}

impl LocalTarget<'_> {
    #[inline(always)]
    fn add<const N: usize>(&mut self, vars: &[usize; N], h: &[[f64; N]; N]) {
        match self {
            Self::Dense(s) => s.add_local_array(vars, h),
            Self::Arrowhead(s) => s.add_local_array(vars, h),
        }
    }

    fn reborrow(&mut self) -> LocalTarget<'_> {
        match self {
            Self::Dense(s) => LocalTarget::Dense(s),
            Self::Arrowhead(s) => LocalTarget::Arrowhead(s),
        }
    }
}

/// Rows summed into whole systems (and the cost, gradient, perturbation)
/// one at a time.
pub(crate) struct LocalSums<'a> {
    pub terms: Terms,
    /// `wᵢ` of the rows.
    pub w: &'a [f64],
    pub g: &'a mut [f64],
    pub gn_diag: &'a mut [f64],
    /// The curvature or information matrix.
    pub target: Option<LocalTarget<'a>>,
    /// The sandwich middle `JᵀΣ_W⁻¹ B Q Bᵀ Σ_W⁻¹ J` and `Qᵢᵢ` of the rows.
    pub middle: Option<(LocalTarget<'a>, &'a [f64])>,
    /// The local block of each parameter (`u32::MAX` if shared), to check
    /// each row's parameters (on a first pass).
    pub owner: Option<&'a [u32]>,
    /// `E*` of the rows.
    pub perturbation: Option<&'a mut Vec<f64>>,
    /// The cost so far.
    pub f: f64,
    /// The sum of the curvatures' traces, for the finiteness check.
    pub check: f64,
}

impl<'a> LocalSums<'a> {
    /// The same sums for the rows from `done` on.
    pub(crate) fn reborrow(&mut self, done: usize) -> LocalSums<'_> {
        LocalSums {
            terms: self.terms,
            w: &self.w[done.min(self.w.len())..],
            g: &mut *self.g,
            gn_diag: &mut *self.gn_diag,
            target: self.target.as_mut().map(LocalTarget::reborrow),
            middle: self
                .middle
                .as_mut()
                .map(|(m, q)| (m.reborrow(), &q[done.min(q.len())..])),
            owner: self.owner,
            perturbation: self.perturbation.as_deref_mut(),
            f: self.f,
            check: self.check,
        }
    }

    /// Row `k` (equation `equation`), not inlined into the problem's
    /// statement (the block path is the hot one).
    #[inline(never)]
    pub(crate) fn add_row_out_of_line<const N: usize>(
        &mut self,
        equation: usize,
        k: usize,
        row: &Row<N>,
        hess_r: &[HessianEntry],
        hess_b: &[HessianEntry],
        variance: RowVariance,
    ) -> Result<(), Breakdown> {
        if let Some(owner) = self.owner {
            check_row(owner, &row.vars, equation)?;
        }
        let r = row.residual;
        let (b, w) = variance.of(row.perturbation, self.w[k]);
        let (s, t) = weights(equation, r, b, w)?;
        self.f += s * r * r;
        match self.terms {
            Terms::Value => {}
            Terms::Perturbation => {
                if let Some(e) = self.perturbation.as_mut() {
                    e.push(-t);
                }
            }
            Terms::Curvature(c) => {
                let mut h = [[0.0; N]; N];
                if !curvature_terms(row, hess_r, hess_b, s, t, c, self.g, self.gn_diag, &mut h) {
                    return Err(Breakdown::InvalidRow { equation });
                }
                self.check += trace(&h);
                if let Some(sys) = self.target.as_mut() {
                    sys.add(&row.vars, &h);
                }
            }
            Terms::Information => {
                let h = information_terms(s, &row.grad_residual);
                self.check += trace(&h);
                if let Some(sys) = self.target.as_mut() {
                    sys.add(&row.vars, &h);
                }
                if let Some((m, q)) = self.middle.as_mut() {
                    // Σ_W⁻¹ (b q b) Σ_W⁻¹ = q b² s².
                    let c = q[k] * b * b * s * s;
                    let gr = &row.grad_residual;
                    let mut hm = [[0.0; N]; N];
                    for kk in 0..N {
                        for j in kk..N {
                            hm[kk][j] = c * gr[j] * gr[kk];
                        }
                    }
                    m.add(&row.vars, &hm);
                }
            }
        }
        Ok(())
    }
}

/// A row's parameters exist and touch one local block at most.
#[inline(always)]
fn check_row(owner: &[u32], vars: &[usize], equation: usize) -> Result<(), Breakdown> {
    let mut block = u32::MAX;
    for &v in vars {
        match owner.get(v) {
            None => return Err(Breakdown::InvalidRow { equation }),
            Some(&u32::MAX) => {}
            Some(&b) if block == u32::MAX || block == b => block = b,
            Some(_) => return Err(Breakdown::InvalidRow { equation }),
        }
    }
    Ok(())
}

/// A system that can take rows by global index.
pub(crate) trait RowTarget: NormalSystem {
    fn row_target(&mut self) -> LocalTarget<'_>;
}

impl RowTarget for DenseSystem {
    fn row_target(&mut self) -> LocalTarget<'_> {
        LocalTarget::Dense(self)
    }
}

impl RowTarget for ArrowheadSystem {
    fn row_target(&mut self) -> LocalTarget<'_> {
        LocalTarget::Arrowhead(self)
    }
}
