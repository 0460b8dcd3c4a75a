//! The classical CTLS problem: constant `H` and `Z`, explicit `F₁ … F_{L+1}`.

use faer::linalg::solvers::SolveLstsq;
use faer::{Mat, MatRef};

use crate::error::{CtlsError, Result, check_finite, check_len};
use crate::layout::ParameterLayout;
use crate::noise::NoiseMatrix;
use crate::rows::SeparableRows;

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
        for (n, &(i, j, v)) in entries.iter().enumerate() {
            if i >= rows {
                return Err(CtlsError::InvalidStructure {
                    reason: format!("triplet {n} has row {i}, but the matrix has {rows} rows"),
                });
            }
            if j >= cols {
                return Err(CtlsError::InvalidStructure {
                    reason: format!("triplet {n} has column {j}, but the matrix has {cols} columns"),
                });
            }
            if !v.is_finite() {
                return Err(CtlsError::InvalidStructure {
                    reason: format!("triplet {n} at ({i}, {j}) has the non-finite value {v}"),
                });
            }
        }
        Ok(Self { rows, cols, entries })
    }

    /// The selection `F(i, columns[i]) = 1`: equation `i` takes noise
    /// component `columns[i]` (`columns.len()` rows, `cols` columns).
    ///
    /// ```
    /// use ctls_core::StructureMatrix;
    /// let f = StructureMatrix::selection(5, &[4, 0, 2]).unwrap();
    /// assert_eq!(f.entries(), &[(0, 4, 1.0), (1, 0, 1.0), (2, 2, 1.0)]);
    /// ```
    pub fn selection(cols: usize, columns: &[usize]) -> Result<Self> {
        Self::from_triplets(
            columns.len(),
            cols,
            columns.iter().enumerate().map(|(i, &c)| (i, c, 1.0)).collect(),
        )
    }

    /// The shift `F(i, offset + i) = 1` for `i < rows`: the `rows`
    /// consecutive noise components from `offset` on, one per equation.
    pub fn shift(rows: usize, cols: usize, offset: usize) -> Result<Self> {
        Self::selection(cols, &(offset..offset + rows).collect::<Vec<_>>())
    }

    /// The structure of a Toeplitz data matrix `T(i, j) = s(first + i − j)`
    /// (`rows × columns`) whose samples `s(t)` carry noise component `t`
    /// of `E` (`cols` components): one structure matrix per column of
    /// `T`, column `j` being the shift by `first − j`. `first ≥ columns −
    /// 1` keeps every sample index non-negative.
    ///
    /// An errors-in-variables ARX regressor `[y(t−1) … y(t−na)]` is
    /// `toeplitz(rows, na, cols, first)` with `first` the index of
    /// `y(t₀ − 1)`; a further signal's columns start at its own offset in
    /// `E`, and the columns of several such blocks side by side (a mosaic)
    /// are the concatenation of their lists.
    ///
    /// ```
    /// use ctls_core::StructureMatrix;
    /// // T = [s(2) s(1); s(3) s(2); s(4) s(3)] over E = [s(0) … s(4)].
    /// let f = StructureMatrix::toeplitz(3, 2, 5, 2).unwrap();
    /// assert_eq!(f[1].entries(), &[(0, 1, 1.0), (1, 2, 1.0), (2, 3, 1.0)]);
    /// ```
    pub fn toeplitz(rows: usize, columns: usize, cols: usize, first: usize) -> Result<Vec<Self>> {
        (0..columns)
            .map(|j| {
                let offset = first.checked_sub(j).ok_or_else(|| CtlsError::InvalidStructure {
                    reason: format!(
                        "Toeplitz column {j} would start at sample {first} − {j} < 0: `first` must be at least {}",
                        columns - 1
                    ),
                })?;
                Self::checked_shift(rows, cols, offset, "Toeplitz")
            })
            .collect()
    }

    /// The structure of a Hankel data matrix `H(i, j) = s(first + i + j)`
    /// (`rows × columns`) whose samples `s(t)` carry noise component `t`
    /// of `E` (`cols` components): one structure matrix per column, column
    /// `j` the shift by `first + j`. A block-Hankel matrix of several
    /// channels stacks such matrices ([`vstack`](Self::vstack)); a mosaic
    /// concatenates their column lists.
    ///
    /// ```
    /// use ctls_core::StructureMatrix;
    /// // H = [s(0) s(1); s(1) s(2); s(2) s(3)].
    /// let f = StructureMatrix::hankel(3, 2, 4, 0).unwrap();
    /// assert_eq!(f[1].entries(), &[(0, 1, 1.0), (1, 2, 1.0), (2, 3, 1.0)]);
    /// ```
    pub fn hankel(rows: usize, columns: usize, cols: usize, first: usize) -> Result<Vec<Self>> {
        (0..columns)
            .map(|j| Self::checked_shift(rows, cols, first + j, "Hankel"))
            .collect()
    }

    fn checked_shift(rows: usize, cols: usize, offset: usize, kind: &str) -> Result<Self> {
        if offset + rows > cols {
            return Err(CtlsError::InvalidStructure {
                reason: format!(
                    "{kind} column needs samples {offset}..{} but E has {cols} components",
                    offset + rows
                ),
            });
        }
        Self::shift(rows, cols, offset)
    }

    /// The rows of `parts` one under the other (all with the same number
    /// of columns): the structure of stacked data, e.g. the channels of a
    /// block-Hankel matrix or several experiments.
    pub fn vstack(parts: &[Self]) -> Result<Self> {
        let cols = parts.first().map_or(0, |p| p.cols);
        let mut entries = Vec::new();
        let mut rows = 0;
        for (n, p) in parts.iter().enumerate() {
            if p.cols != cols {
                return Err(CtlsError::InvalidStructure {
                    reason: format!("vstack part {n} has {} columns, part 0 has {cols}", p.cols),
                });
            }
            entries.extend(p.entries.iter().map(|&(i, j, v)| (rows + i, j, v)));
            rows += p.rows;
        }
        Ok(Self { rows, cols, entries })
    }

    /// `alpha · F`: e.g. `−F` for data measured as the truth plus noise
    /// (the noise-free data are the measured ones plus `F E`).
    pub fn scaled(mut self, alpha: f64) -> Self {
        for e in &mut self.entries {
            e.2 *= alpha;
        }
        self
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
    pub(crate) h: Mat<f64>,
    pub(crate) z: Vec<f64>,
    pub(crate) f: Vec<StructureMatrix>,
    pub(crate) q: NoiseMatrix,
    /// The separable statement, when every noise component enters one
    /// equation and `Q` is diagonal.
    pub(crate) rows: Option<SeparableRows>,
    /// The statement by blocks, when the noise couples small groups of
    /// equations, many unknowns are local to one group and `Q` is
    /// diagonal.
    pub(crate) blocks: Option<Box<LinearBlocks>>,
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
        for (j, fj) in f.iter().enumerate() {
            let name = if j < l {
                format!("F{}", j + 1)
            } else {
                format!("F{} (of Z)", j + 1)
            };
            if fj.nrows() != n {
                return Err(CtlsError::InvalidStructure {
                    reason: format!("structure matrix {name} has {} rows, H has {n}", fj.nrows()),
                });
            }
            if fj.ncols() != k {
                return Err(CtlsError::InvalidStructure {
                    reason: format!(
                        "structure matrix {name} has {} columns, Q is {k} × {k}",
                        fj.ncols()
                    ),
                });
            }
            if let Some(&(r, c, v)) = fj.entries().iter().find(|e| !e.2.is_finite()) {
                return Err(CtlsError::InvalidStructure {
                    reason: format!("structure matrix {name} has the non-finite value {v} at ({r}, {c})"),
                });
            }
        }
        q.validate("noise covariance Q", k)?;
        let (rows, blocks) = match &q {
            NoiseMatrix::Diagonal(d) => {
                let entries: Vec<&[(usize, usize, f64)]> = f.iter().map(|fj| fj.entries()).collect();
                let rows = SeparableRows::new(h.as_ref(), &z, &entries, d);
                let blocks = match rows {
                    None => LinearBlocks::of(h.as_ref(), &z, &f, d).map(Box::new),
                    Some(_) => None,
                };
                (rows, blocks)
            }
            NoiseMatrix::Dense(_) => (None, None),
        };
        Ok(Self {
            h,
            z,
            f,
            q,
            rows,
            blocks,
        })
    }

    /// The measured `H`.
    pub fn h(&self) -> MatRef<'_, f64> {
        self.h.as_ref()
    }

    /// The measured `Z`.
    pub fn z(&self) -> &[f64] {
        &self.z
    }

    /// The structure matrices `F₁ … F_{L+1}`.
    pub fn structure(&self) -> &[StructureMatrix] {
        &self.f
    }

    /// The ordinary least-squares solution `argmin ‖H X − Z‖` (by QR):
    /// the usual start and the baseline that ignores the noise in `H`.
    pub fn least_squares(&self) -> Result<Vec<f64>> {
        let (n, l) = (self.h.nrows(), self.h.ncols());
        let z = Mat::from_fn(n, 1, |i, _| self.z[i]);
        let x = self.h.qr().solve_lstsq(&z);
        let x: Vec<f64> = (0..l).map(|j| x[(j, 0)]).collect();
        check_finite("least-squares solution (H is rank deficient)", &x)?;
        Ok(x)
    }

    /// The unstructured total least-squares solution (Golub & Van Loan):
    /// from the right singular vector `v` of `[H Z]` for its smallest
    /// singular value, `X = −v₁..L / v_{L+1}`. It treats every entry of
    /// `[H Z]` as independently noisy with one variance, ignoring the
    /// structure and `Q`: the baseline CTLS improves on.
    pub fn total_least_squares(&self) -> Result<Vec<f64>> {
        let (n, l) = (self.h.nrows(), self.h.ncols());
        let c = Mat::from_fn(n, l + 1, |i, j| if j < l { self.h[(i, j)] } else { self.z[i] });
        let svd = c.thin_svd().map_err(|_| CtlsError::InvalidStructure {
            reason: "the SVD of [H Z] did not converge".into(),
        })?;
        let v = svd.V().col(l);
        if v[l] == 0.0 {
            return Err(CtlsError::InvalidStructure {
                reason: "no total least-squares solution: the smallest singular vector of [H Z] has no Z component".into(),
            });
        }
        let x: Vec<f64> = (0..l).map(|j| -v[j] / v[l]).collect();
        check_finite("total least-squares solution", &x)?;
        Ok(x)
    }
}

/// A [`LinearCtls`] restated by its groups: one [`LinearCtls`] per group
/// over the group's local unknowns followed by the shared ones (built and
/// used in `linear_blocks.rs`).
#[derive(Debug, Clone)]
pub struct LinearBlocks {
    pub(crate) layout: ParameterLayout,
    pub(crate) blocks: Vec<LinearCtls>,
    /// The original index of each unknown of the block statement.
    pub(crate) order: Vec<usize>,
    /// The block statement's index of each original unknown.
    pub(crate) position: Vec<usize>,
    /// The original index of each noise component of the block
    /// statement (the blocks' components, concatenated).
    pub(crate) noise: Vec<usize>,
    /// The original number of noise components.
    pub(crate) k: usize,
}
