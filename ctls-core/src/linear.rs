//! The classical CTLS problem: constant `H` and `Z`, explicit `F₁ … F_{L+1}`.

use faer::{Mat, MatMut, MatRef};

use crate::error::{CtlsError, Result, check_finite, check_len};
use crate::noise::NoiseMatrix;
use crate::problem::{CtlsProblem, Dimensions};

/// A sparse `N × K` structure matrix `Fⱼ`, stored as its non-zero entries.
#[derive(Debug, Clone, PartialEq)]
pub struct StructureMatrix {
    rows: usize,
    cols: usize,
    entries: Vec<(usize, usize, f64)>,
}

impl StructureMatrix {
    /// From `(row, column, value)` triplets of an `rows × cols` matrix.
    /// Repeated positions add up.
    pub fn from_triplets(rows: usize, cols: usize, entries: Vec<(usize, usize, f64)>) -> Result<Self> {
        for &(i, j, v) in &entries {
            if i >= rows {
                return Err(CtlsError::DimensionMismatch {
                    what: "structure matrix row index",
                    expected: rows,
                    got: i,
                });
            }
            if j >= cols {
                return Err(CtlsError::DimensionMismatch {
                    what: "structure matrix column index",
                    expected: cols,
                    got: j,
                });
            }
            if !v.is_finite() {
                return Err(CtlsError::NonFinite {
                    what: "structure matrix entry",
                });
            }
        }
        Ok(Self { rows, cols, entries })
    }

    /// From a dense matrix (zeros are dropped).
    pub fn from_dense(m: MatRef<'_, f64>) -> Result<Self> {
        let mut entries = Vec::new();
        for j in 0..m.ncols() {
            for i in 0..m.nrows() {
                if m[(i, j)] != 0.0 {
                    entries.push((i, j, m[(i, j)]));
                }
            }
        }
        Self::from_triplets(m.nrows(), m.ncols(), entries)
    }

    /// The zero matrix.
    pub fn zeros(rows: usize, cols: usize) -> Self {
        Self {
            rows,
            cols,
            entries: Vec::new(),
        }
    }

    /// Number of rows `N`.
    pub fn nrows(&self) -> usize {
        self.rows
    }

    /// Number of columns `K`.
    pub fn ncols(&self) -> usize {
        self.cols
    }

    /// The stored `(row, column, value)` entries.
    pub fn entries(&self) -> &[(usize, usize, f64)] {
        &self.entries
    }

    /// `out += alpha · F · v`.
    fn mul_add(&self, alpha: f64, v: &[f64], out: &mut [f64]) {
        for &(i, j, f) in &self.entries {
            out[i] += alpha * f * v[j];
        }
    }

    /// `out += alpha · Fᵀ · v`.
    fn tmul_add(&self, alpha: f64, v: &[f64], out: &mut [f64]) {
        for &(i, j, f) in &self.entries {
            out[j] += alpha * f * v[i];
        }
    }
}

/// The classical CTLS problem of Abatzoglou, Mendel & Harada (1991):
/// measured `H` (`N × L`) and `Z` (`N`) whose noise-free values are
/// `H + [F₁E … F_LE]` and `Z + F_{L+1}E`, with `E ~ N(0, Q)`.
///
/// ```
/// use ctls_core::{LinearCtls, NoiseMatrix, StructureMatrix, CtlsSolver, SolverOptions};
/// use faer::mat;
/// // One unknown, y ≈ a·x with noise on both x (in H) and y (in Z):
/// // E = [ex₁, ex₂, ex₃, ey₁, ey₂, ey₃].
/// let h = mat![[1.0], [2.0], [3.0]];
/// let z = vec![2.1, 3.9, 6.2];
/// let f1 = StructureMatrix::from_triplets(3, 6, vec![(0, 0, 1.0), (1, 1, 1.0), (2, 2, 1.0)]).unwrap();
/// let f2 = StructureMatrix::from_triplets(3, 6, vec![(0, 3, 1.0), (1, 4, 1.0), (2, 5, 1.0)]).unwrap();
/// let q = NoiseMatrix::scaled_identity(6, 0.01);
/// let problem = LinearCtls::new(h, z, vec![f1, f2], q).unwrap();
/// let solution = CtlsSolver::new(SolverOptions::default()).unwrap()
///     .solve(&problem, &[1.0]).unwrap();
/// assert!(solution.report.termination.converged());
/// assert!((solution.x[0] - 2.0).abs() < 0.1);
/// ```
#[derive(Debug, Clone)]
pub struct LinearCtls {
    h: Mat<f64>,
    z: Vec<f64>,
    f: Vec<StructureMatrix>,
    q: NoiseMatrix,
}

impl LinearCtls {
    /// Builds the problem from `H`, `Z`, the `L + 1` structure matrices
    /// `F₁ … F_L, F_{L+1}` (each `N × K`) and the noise covariance `Q`.
    pub fn new(h: Mat<f64>, z: Vec<f64>, f: Vec<StructureMatrix>, q: NoiseMatrix) -> Result<Self> {
        let (n, l) = (h.nrows(), h.ncols());
        check_len("Z", n, z.len())?;
        check_len("number of structure matrices (L + 1)", l + 1, f.len())?;
        if !h.is_all_finite() {
            return Err(CtlsError::NonFinite { what: "H" });
        }
        check_finite("Z", &z)?;
        let k = q.dim();
        for fj in &f {
            check_len("rows of a structure matrix", n, fj.nrows())?;
            check_len("columns of a structure matrix", k, fj.ncols())?;
        }
        q.validate("noise covariance Q", k)?;
        Ok(Self { h, z, f, q })
    }

    /// The measured `H`.
    pub fn h(&self) -> MatRef<'_, f64> {
        self.h.as_ref()
    }

    /// The measured `Z`.
    pub fn z(&self) -> &[f64] {
        &self.z
    }
}

impl CtlsProblem for LinearCtls {
    fn dimensions(&self) -> Dimensions {
        Dimensions {
            equations: self.h.nrows(),
            parameters: self.h.ncols(),
            noise: self.q.dim(),
        }
    }

    fn residual(&self, x: &[f64], r: &mut [f64]) {
        for (i, ri) in r.iter_mut().enumerate() {
            *ri = (0..x.len()).map(|j| self.h[(i, j)] * x[j]).sum::<f64>() - self.z[i];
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

    fn perturbation_map_derivatives(
        &self,
        x: &[f64],
        e: &[f64],
        lambda: &[f64],
        mut be_x: MatMut<'_, f64>,
        mut btl_x: MatMut<'_, f64>,
    ) {
        let (n, k) = (self.h.nrows(), self.q.dim());
        let mut col_n = vec![0.0; n];
        let mut col_k = vec![0.0; k];
        for i in 0..x.len() {
            col_n.fill(0.0);
            col_k.fill(0.0);
            self.f[i].mul_add(1.0, e, &mut col_n);
            self.f[i].tmul_add(1.0, lambda, &mut col_k);
            for (row, v) in col_n.iter().enumerate() {
                be_x[(row, i)] = *v;
            }
            for (row, v) in col_k.iter().enumerate() {
                btl_x[(row, i)] = *v;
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
