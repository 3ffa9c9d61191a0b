//! The plant and its sensors: validation, the modal decomposition and detectability.
//!
//! `x[k+1] = A x[k]`, `y_i[k] = C_i x[k]`. Under Assumption 1 (real, distinct eigenvalues)
//! `z = V x` diagonalises the plant: `V A V^-1 = diag(lambda_1..lambda_n)`. Beyond it,
//! distinct complex pairs are accepted as the 2x2 blocks of the real modal form
//! ([`crate::realform`]; for a real spectrum the same bits as the diagonalisation below).
//! The decomposition is deterministic, so every process that reads the same scenario
//! computes the same bits:
//! - eigenvalues are ordered by decreasing `|lambda|` (compared to 1e-9 of `max(1, ||A||_F)`),
//!   ties by decreasing `lambda`;
//! - `V^-1 = U` has unit-norm eigenvectors as columns, each signed so that its entry of
//!   largest magnitude (the first one, on a tie) is positive.

use nalgebra::{DMatrix, DVector, Schur};
use thiserror::Error;

/// Relative tolerance under which two eigenvalues count as repeated, or an imaginary part
/// as zero (times `max(1, ||A||_F)`).
pub const EIGEN_TOL: f64 = 1e-8;
/// Relative tolerance under which a column of `C_i V^-1` counts as zero (times
/// `||C_i||_F ||V^-1||_F`).
pub const DETECT_TOL: f64 = 1e-9;
/// Relative tolerance of the one rule that classifies eigenvalues everywhere (model, observer
/// design, `check`, theory): `lambda_j` is in `Lambda_U` (unstable or marginal) when
/// `|lambda_j| >= 1 - MARGINAL_TOL max(1, ||A||_F)`. A computed `0.9999999999999999` is
/// marginal, not stable: the rounding of the eigen-decomposition is far below this.
pub const MARGINAL_TOL: f64 = 1e-8;
/// Largest condition number of the eigenvector matrix that is accepted.
pub const MAX_EIGVEC_COND: f64 = 1e12;

/// Largest magnitude accepted for an entry of `A`, `C_i` or `x0`: products of two such
/// numbers stay finite.
pub const MAX_ENTRY: f64 = 1e150;

#[derive(Debug, Error, Clone, PartialEq)]
pub enum ModelError {
    #[error("`{field}` has the entry {value:e} at row {row}, column {col}: entries must be at most 1e150 in magnitude")]
    TooLarge {
        field: String,
        row: usize,
        col: usize,
        value: f64,
    },
    #[error("`A` is empty: the state needs at least one dimension")]
    Empty,
    #[error("`A` is {rows}x{cols}: it must be square")]
    NotSquare { rows: usize, cols: usize },
    #[error("`{field}` has a non-finite entry at row {row}, column {col}")]
    NonFinite {
        field: String,
        row: usize,
        col: usize,
    },
    #[error("`C` of node {node} has {cols} columns, expected {expected} (the state dimension)")]
    CDimension {
        node: usize,
        cols: usize,
        expected: usize,
    },
    #[error("`x0` has {len} entries, expected {expected} (the state dimension)")]
    X0Dimension { len: usize, expected: usize },
    #[error("`A` has the complex eigenvalues {re} ± {im}i (|lambda| = {abs}): `modal_decomposition` diagonalises real spectra only (Assumption 1); `realform::real_modal_form`, which `System::new` uses, takes complex pairs as 2x2 blocks", abs = re.hypot(*im))]
    ComplexEigenvalue { re: f64, im: f64 },
    #[error("`A` has the repeated eigenvalue {a} (and {b}): Assumption 1 needs distinct eigenvalues. With a repeated eigenvalue the modes are not defined one by one: its eigenspace (or Jordan block) can be split into modes in many ways, and which nodes detect \"a mode\" then depends on the split, so the sources, the MEDAGs and the paper's convergence argument have nothing to stand on. Instead: if the repeated modes are physically distinct (two identical, uncoupled subsystems), separate their eigenvalues by a small amount (say 1e-6 of the scale, beyond the tolerance, 1e-8 of the scale) so that each is a mode of its own; a true Jordan block (A - lambda I not diagonalisable) has no such fix within this algorithm")]
    RepeatedEigenvalue { a: f64, b: f64 },
    #[error("`A` has the complex eigenvalue {re} ± {im}i twice (|lambda| = {abs}): eigenvalues must be distinct, complex pairs included. With a repeated pair the 2x2 blocks are not defined one by one: the 4-dimensional invariant subspace (or its Jordan block) can be split into two rotations in many ways, which nodes detect \"a pair\" then depends on the split, and the sources, the MEDAGs and the paper's convergence argument have nothing to stand on. Instead: if the two oscillators are physically distinct, give them slightly different frequencies or growth rates (beyond 1e-8 of the scale) so that each is a pair of its own", abs = re.hypot(*im))]
    RepeatedPair { re: f64, im: f64 },
    #[error("the eigen-decomposition of `A` did not converge")]
    NoConvergence,
    #[error("the eigenvectors of `A` are nearly dependent (condition number {cond:.3e}): the modal coordinates would be meaningless")]
    IllConditioned { cond: f64 },
}

/// A validated plant with its sensors.
#[derive(Clone, Debug)]
pub struct System {
    a: DMatrix<f64>,
    c: Vec<DMatrix<f64>>,
    x0: DVector<f64>,
    modal: Modal,
    /// Process and measurement noise, beyond the paper ([`crate::noise`]).
    noise: Option<crate::noise::Noise>,
}

/// The modal decomposition of `A`.
#[derive(Clone, Debug)]
pub struct Modal {
    /// `lambda_j`, ordered as the module doc says.
    pub lambdas: Vec<f64>,
    /// `V`: `z = V x`.
    pub v: DMatrix<f64>,
    /// `V^-1`, the eigenvectors as columns: `x = V^-1 z`.
    pub v_inv: DMatrix<f64>,
    /// `unstable[j]`: `lambda_j` is in `Lambda_U` by the rule of [`MARGINAL_TOL`].
    pub unstable: Vec<bool>,
    /// `max(1, ||A||_F)`, the scale of every eigenvalue tolerance.
    pub scale: f64,
    /// The blocks of the real modal form ([`crate::realform`]): one 1x1 block per real
    /// eigenvalue, one 2x2 block per complex pair; they tile the coordinates in order.
    pub blocks: Vec<crate::realform::Block>,
}

impl Modal {
    /// `M_O`: `diag(B_1, ..)` restricted to the coordinates `modes` (ascending, whole blocks;
    /// a coordinate whose block partner is not in `modes` keeps only its diagonal entry).
    /// For real modes this is `diag(lambda_j)`, bit for bit.
    pub fn dynamics(&self, modes: &[usize]) -> DMatrix<f64> {
        let d = modes.len();
        let mut m = DMatrix::zeros(d, d);
        for (r, &j) in modes.iter().enumerate() {
            for (c, &l) in modes.iter().enumerate() {
                m[(r, c)] = self.entry(j, l);
            }
        }
        m
    }

    /// The modal data of a real modal form, complex pairs included: `lambdas[j]` is then the
    /// block's diagonal entry (`re` for both coordinates of a pair) and `unstable[j]` its
    /// block's classification ([`System::new`] builds its modal data this way).
    pub fn from_real_form(f: crate::realform::RealModalForm) -> Self {
        let n = f.v.nrows();
        let (mut lambdas, mut unstable) = (vec![0.0; n], vec![false; n]);
        for (b, &u) in f.blocks.iter().zip(&f.unstable) {
            let diag = match *b {
                crate::realform::Block::Real { lambda, .. } => lambda,
                crate::realform::Block::Pair { re, .. } => re,
            };
            for j in b.at()..b.at() + b.size() {
                lambdas[j] = diag;
                unstable[j] = u;
            }
        }
        Modal {
            lambdas,
            v: f.v,
            v_inv: f.v_inv,
            unstable,
            scale: f.scale,
            blocks: f.blocks,
        }
    }

    /// Entry `(j, l)` of `diag(B_1, ..)`.
    fn entry(&self, j: usize, l: usize) -> f64 {
        use crate::realform::Block;
        for b in &self.blocks {
            let at = b.at();
            if (at..at + b.size()).contains(&j) {
                return match *b {
                    Block::Real { lambda, .. } if l == j => lambda,
                    Block::Real { .. } => 0.0,
                    Block::Pair { re, im, .. } => match (j - at, l.wrapping_sub(at)) {
                        (0, 0) | (1, 1) => re,
                        (0, 1) => im,
                        (1, 0) => -im,
                        _ => 0.0,
                    },
                };
            }
        }
        0.0
    }

    /// The block coordinate `j` belongs to.
    pub fn block_of(&self, j: usize) -> Option<&crate::realform::Block> {
        self.blocks
            .iter()
            .find(|b| (b.at()..b.at() + b.size()).contains(&j))
    }

    /// `|lambda|` of coordinate `j`'s block: the growth per round of the mode (for a pair,
    /// of the 2-vector's norm), what Theorem 1's rate and Theorem 2's `rho` are made of.
    /// `lambdas[j]` is only the block's diagonal entry (the real part, for a pair).
    pub fn modulus(&self, j: usize) -> f64 {
        self.block_of(j).map_or_else(
            || self.lambdas.get(j).map_or(0.0, |l| l.abs()),
            |b| b.modulus(),
        )
    }

    /// `lambda_j` as text: the number for a real mode, `re±imi` for a coordinate of a complex
    /// pair (tables and CSV cells: no spaces, no commas).
    pub fn describe(&self, j: usize) -> String {
        match self.block_of(j) {
            Some(&crate::realform::Block::Pair { re, im, .. }) => format!("{re}±{im}i"),
            _ => self
                .lambdas
                .get(j)
                .map_or_else(String::new, |l| l.to_string()),
        }
    }

    /// Whether any block is a complex pair.
    pub fn has_pairs(&self) -> bool {
        self.blocks
            .iter()
            .any(|b| matches!(b, crate::realform::Block::Pair { .. }))
    }

    /// `lambda_j` is in `Lambda_U` (`|lambda_j| >= 1`, marginal included, with the one
    /// tolerance of [`MARGINAL_TOL`]).
    pub fn in_lambda_u(&self, j: usize) -> bool {
        self.unstable.get(j).copied().unwrap_or(false)
    }
    /// `|lambda_j| = 1` within the tolerance of [`MARGINAL_TOL`] (on either side).
    pub fn is_marginal(&self, j: usize) -> bool {
        j < self.lambdas.len() && (self.modulus(j) - 1.0).abs() <= MARGINAL_TOL * self.scale
    }
}

/// The classification rule: `|lambda| >= 1 - MARGINAL_TOL max(1, ||A||_F)`.
pub fn is_unstable_or_marginal(lambda: f64, a_norm: f64) -> bool {
    lambda.abs() >= 1.0 - MARGINAL_TOL * a_norm.max(1.0)
}

fn check_finite(m: &DMatrix<f64>, field: &str) -> Result<(), ModelError> {
    for r in 0..m.nrows() {
        for c in 0..m.ncols() {
            let value = m[(r, c)];
            if !value.is_finite() {
                return Err(ModelError::NonFinite {
                    field: field.to_string(),
                    row: r,
                    col: c,
                });
            }
            if value.abs() > MAX_ENTRY {
                return Err(ModelError::TooLarge {
                    field: field.to_string(),
                    row: r,
                    col: c,
                    value,
                });
            }
        }
    }
    Ok(())
}

impl System {
    /// Validates `A`, one `C_i` per node (`r_i x n`, `r_i` may be 0) and `x0`.
    pub fn new(
        a: DMatrix<f64>,
        c: Vec<DMatrix<f64>>,
        x0: DVector<f64>,
    ) -> Result<Self, ModelError> {
        if a.nrows() == 0 && a.ncols() == 0 {
            return Err(ModelError::Empty);
        }
        if a.nrows() != a.ncols() {
            return Err(ModelError::NotSquare {
                rows: a.nrows(),
                cols: a.ncols(),
            });
        }
        let n = a.nrows();
        check_finite(&a, "A")?;
        for (i, ci) in c.iter().enumerate() {
            if ci.nrows() > 0 && ci.ncols() != n {
                return Err(ModelError::CDimension {
                    node: i,
                    cols: ci.ncols(),
                    expected: n,
                });
            }
            check_finite(ci, &format!("C[{i}]"))?;
        }
        if x0.len() != n {
            return Err(ModelError::X0Dimension {
                len: x0.len(),
                expected: n,
            });
        }
        check_finite(&DMatrix::from_column_slice(n, 1, x0.as_slice()), "x0")?;
        // Normalise zero-row sensors to r_i x n.
        let c = c
            .into_iter()
            .map(|ci| {
                if ci.nrows() == 0 {
                    DMatrix::zeros(0, n)
                } else {
                    ci
                }
            })
            .collect();
        // The real modal form: for a real spectrum bit for bit the paper's diagonalisation
        // (`modal_decomposition`), complex pairs as 2x2 blocks beyond Assumption 1.
        let modal = Modal::from_real_form(crate::realform::real_modal_form(&a)?);
        Ok(Self {
            a,
            c,
            x0,
            modal,
            noise: None,
        })
    }

    /// The same plant with process noise of covariance `process` (`n x n`) and, at every
    /// node, measurement noise of covariance `measurement[i]` (`r_i x r_i`).
    pub fn with_noise(
        mut self,
        process: crate::noise::Covariance,
        measurement: Vec<crate::noise::Covariance>,
    ) -> Result<Self, crate::noise::NoiseError> {
        let rows: Vec<usize> = self.c.iter().map(|c| c.nrows()).collect();
        let noise = crate::noise::Noise::new(process, measurement, self.dim(), &rows)?;
        self.noise = Some(noise);
        Ok(self)
    }

    /// The noise, if the plant has any.
    pub fn noise(&self) -> Option<&crate::noise::Noise> {
        self.noise.as_ref()
    }

    pub fn dim(&self) -> usize {
        self.a.nrows()
    }
    pub fn nodes(&self) -> usize {
        self.c.len()
    }
    pub fn a(&self) -> &DMatrix<f64> {
        &self.a
    }
    pub fn c(&self, node: usize) -> &DMatrix<f64> {
        &self.c[node]
    }
    pub fn x0(&self) -> &DVector<f64> {
        &self.x0
    }
    pub fn modal(&self) -> &Modal {
        &self.modal
    }
    pub fn lambdas(&self) -> &[f64] {
        &self.modal.lambdas
    }

    /// Spectral radius `rho` of `A`.
    pub fn spectral_radius(&self) -> f64 {
        self.modal
            .blocks
            .iter()
            .fold(0.0_f64, |m, b| m.max(b.modulus()))
    }

    /// `Cbar_i = C_i V^-1`.
    pub fn cbar(&self, node: usize) -> DMatrix<f64> {
        &self.c[node] * &self.modal.v_inv
    }

    /// Replaces the sensors (used to give every node a row count, or to rebuild with
    /// another node count); revalidates. The noise is not carried over (its measurement
    /// covariances are per sensor): give it again with [`System::with_noise`].
    pub fn with_sensors(&self, c: Vec<DMatrix<f64>>) -> Result<Self, ModelError> {
        Self::new(self.a.clone(), c, self.x0.clone())
    }

    /// Detectability, sources and `Omega_U`.
    pub fn analyse(&self) -> Analysis {
        let n = self.dim();
        let nodes = self.nodes();
        let vinv_norm = self.modal.v_inv.norm();
        let mut detects = vec![vec![false; n]; nodes];
        for (i, row) in detects.iter_mut().enumerate() {
            let cbar = self.cbar(i);
            let tol = DETECT_TOL * self.c[i].norm() * vinv_norm;
            // Per block: a node sees a complex pair's block as a whole or not at all (a
            // scaled rotation has no real invariant line), so both of its coordinates share
            // the column pair's norm. For a real block this is column `j`'s norm, as before.
            for b in &self.modal.blocks {
                let (at, size) = (b.at(), b.size());
                let seen = cbar.nrows() > 0 && cbar.columns(at, size).norm() > tol;
                for (j, d) in row.iter_mut().enumerate().skip(at).take(size) {
                    let stable = !self.modal.in_lambda_u(j);
                    *d = stable || seen;
                }
            }
        }
        let mut sources = vec![Vec::new(); n];
        for (j, s) in sources.iter_mut().enumerate() {
            if self.modal.in_lambda_u(j) {
                *s = (0..nodes).filter(|&i| detects[i][j]).collect();
            }
        }
        let omega_u = (0..n)
            .filter(|&j| self.modal.in_lambda_u(j) && sources[j].len() < nodes)
            .collect();
        Analysis {
            detects,
            sources,
            omega_u,
        }
    }
}

/// What each node can see.
#[derive(Clone, Debug, PartialEq)]
pub struct Analysis {
    /// `detects[i][j]`: node `i` detects mode `j` (`j` in `O_i`).
    pub detects: Vec<Vec<bool>>,
    /// `S_j` for each unstable or marginal mode (empty for stable ones).
    pub sources: Vec<Vec<usize>>,
    /// `Omega_U`: modes with `|lambda| >= 1` that some node does not detect.
    pub omega_u: Vec<usize>,
}

impl Analysis {
    /// `O_i`.
    pub fn detected(&self, node: usize) -> Vec<usize> {
        (0..self.detects[node].len())
            .filter(|&j| self.detects[node][j])
            .collect()
    }
    /// `UO_i`.
    pub fn undetected(&self, node: usize) -> Vec<usize> {
        (0..self.detects[node].len())
            .filter(|&j| !self.detects[node][j])
            .collect()
    }
}

/// The eigenvalues of a real square matrix, from its real Schur form. nalgebra's Schur
/// gives up on the zero matrix, whose eigenvalues are all 0 (a repeated eigenvalue to
/// report as one, not "did not converge").
pub(crate) fn eigenvalues(a: &DMatrix<f64>) -> Result<Vec<nalgebra::Complex<f64>>, ModelError> {
    if a.iter().all(|x| *x == 0.0) {
        return Ok(vec![nalgebra::Complex::new(0.0, 0.0); a.nrows()]);
    }
    let schur =
        Schur::try_new(a.clone(), f64::EPSILON, 100_000).ok_or(ModelError::NoConvergence)?;
    Ok(schur.complex_eigenvalues().iter().copied().collect())
}

/// The deterministic eigen-decomposition of a real matrix with real, distinct eigenvalues.
pub fn modal_decomposition(a: &DMatrix<f64>) -> Result<Modal, ModelError> {
    let n = a.nrows();
    let scale = a.norm().max(1.0);
    let eig = eigenvalues(a)?;
    let mut lambdas = Vec::with_capacity(n);
    for e in eig.iter() {
        if e.im.abs() > EIGEN_TOL * scale || !e.re.is_finite() {
            return Err(ModelError::ComplexEigenvalue {
                re: e.re,
                im: e.im.abs(),
            });
        }
        lambdas.push(e.re);
    }
    let mut by_value = lambdas.clone();
    by_value.sort_by(|x, y| x.total_cmp(y));
    for w in by_value.windows(2) {
        if (w[1] - w[0]).abs() <= EIGEN_TOL * scale {
            return Err(ModelError::RepeatedEigenvalue { a: w[0], b: w[1] });
        }
    }
    // |lambda| quantised to 1e-9 of the scale, so that a pair like (0.25, -0.25) computed
    // with rounding noise still orders by value.
    let key = |l: f64| (l.abs() / scale * 1e9).round() as i64;
    lambdas.sort_by(|x, y| key(*y).cmp(&key(*x)).then(y.total_cmp(x)));

    let mut u = DMatrix::zeros(n, n);
    for (j, &l) in lambdas.iter().enumerate() {
        u.set_column(j, &real_eigenvector(a, l)?);
    }
    let v = inverse_of_eigenvectors(&u)?;
    let unstable = lambdas
        .iter()
        .map(|&l| is_unstable_or_marginal(l, scale))
        .collect();
    let blocks = lambdas
        .iter()
        .enumerate()
        .map(|(at, &lambda)| crate::realform::Block::Real { at, lambda })
        .collect();
    Ok(Modal {
        blocks,
        lambdas,
        v,
        v_inv: u,
        unstable,
        scale,
    })
}

/// The unit eigenvector of the real eigenvalue `l`: the right singular vector of `A - l I`
/// for its smallest singular value, signed so that its entry of largest magnitude (the
/// first one, on a tie) is positive.
pub(crate) fn real_eigenvector(a: &DMatrix<f64>, l: f64) -> Result<DVector<f64>, ModelError> {
    let n = a.nrows();
    let shifted = a - DMatrix::identity(n, n) * l;
    let svd = shifted.svd(false, true);
    let vt = svd.v_t.ok_or(ModelError::NoConvergence)?;
    let best = smallest(svd.singular_values.as_slice());
    let mut vec: DVector<f64> = vt.row(best).transpose();
    let norm = vec.norm();
    if norm == 0.0 || !norm.is_finite() {
        return Err(ModelError::NoConvergence);
    }
    vec /= norm;
    let mut arg = 0;
    for r in 1..n {
        if vec[r].abs() > vec[arg].abs() {
            arg = r;
        }
    }
    if vec[arg] < 0.0 {
        vec = -vec;
    }
    Ok(vec)
}

/// The index of the smallest singular value (the first, on a tie): whose right singular
/// vector spans the null space of `A - lambda I`.
pub(crate) fn smallest(singular_values: &[f64]) -> usize {
    let mut best = 0;
    for (s, v) in singular_values.iter().enumerate().skip(1) {
        if *v < singular_values[best] {
            best = s;
        }
    }
    best
}

/// `V = U^-1` for the eigenvector matrix `U`, refused when `U`'s condition number is above
/// [`MAX_EIGVEC_COND`].
pub(crate) fn inverse_of_eigenvectors(u: &DMatrix<f64>) -> Result<DMatrix<f64>, ModelError> {
    let sv = u.clone().svd(false, false).singular_values;
    let (mut smax, mut smin) = (0.0_f64, f64::INFINITY);
    for s in sv.iter() {
        smax = smax.max(*s);
        smin = smin.min(*s);
    }
    let cond = if smin > 0.0 {
        smax / smin
    } else {
        f64::INFINITY
    };
    if cond.is_nan() || cond > MAX_EIGVEC_COND {
        return Err(ModelError::IllConditioned { cond });
    }
    u.clone()
        .try_inverse()
        .ok_or(ModelError::IllConditioned { cond })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sys(a: DMatrix<f64>, c: Vec<DMatrix<f64>>) -> Result<System, ModelError> {
        let n = a.nrows();
        System::new(a, c, DVector::from_element(n, 1.0))
    }

    #[test]
    fn diagonalises_a_general_matrix() {
        let a = DMatrix::from_row_slice(3, 3, &[1.5, 0.2, 0.0, 0.1, 0.7, 0.3, 0.0, 0.4, -1.1]);
        let s = sys(a.clone(), vec![]).unwrap();
        let m = s.modal();
        let d = &m.v * &a * &m.v_inv;
        for r in 0..3 {
            for c in 0..3 {
                let want = if r == c { m.lambdas[r] } else { 0.0 };
                assert!((d[(r, c)] - want).abs() < 1e-10, "{d}");
            }
        }
        for w in m.lambdas.windows(2) {
            assert!(w[0].abs() >= w[1].abs());
        }
    }

    #[test]
    fn rejects_what_assumption_1_excludes() {
        let rot = DMatrix::from_row_slice(2, 2, &[0.0, -1.0, 1.0, 0.0]);
        assert!(matches!(
            modal_decomposition(&rot),
            Err(ModelError::ComplexEigenvalue { .. })
        ));
        // A repeated pair (two identical rotations) is refused by the real modal form.
        let mut twice = DMatrix::zeros(4, 4);
        twice.view_mut((0, 0), (2, 2)).copy_from(&rot);
        twice.view_mut((2, 2), (2, 2)).copy_from(&rot);
        assert!(matches!(
            sys(twice, vec![]),
            Err(ModelError::RepeatedPair { .. })
        ));
        let jordan = DMatrix::from_row_slice(2, 2, &[2.0, 1.0, 0.0, 2.0]);
        assert!(matches!(
            sys(jordan, vec![]),
            Err(ModelError::RepeatedEigenvalue { .. })
        ));
        let rect = DMatrix::zeros(2, 3);
        assert!(matches!(
            sys(rect, vec![]),
            Err(ModelError::NotSquare { .. })
        ));
        let nan = DMatrix::from_row_slice(1, 1, &[f64::NAN]);
        assert!(matches!(
            sys(nan, vec![]),
            Err(ModelError::NonFinite { .. })
        ));
        let a = DMatrix::from_row_slice(2, 2, &[2.0, 0.0, 0.0, 0.5]);
        let bad_c = vec![DMatrix::from_row_slice(1, 3, &[1.0, 0.0, 0.0])];
        assert!(matches!(
            sys(a.clone(), bad_c),
            Err(ModelError::CDimension { node: 0, .. })
        ));
        let bad_x0 = System::new(a, vec![], DVector::from_element(3, 0.0));
        assert!(matches!(bad_x0, Err(ModelError::X0Dimension { .. })));
    }

    #[test]
    fn detectability_sources_and_omega_u() {
        let a = DMatrix::from_row_slice(3, 3, &[2.0, 0.0, 0.0, 0.0, -1.5, 0.0, 0.0, 0.0, 0.5]);
        let c = vec![
            DMatrix::from_row_slice(1, 3, &[1.0, 0.0, 0.0]),
            DMatrix::from_row_slice(1, 3, &[1.0, 1.0, 0.0]),
            DMatrix::zeros(0, 3),
            DMatrix::from_row_slice(1, 3, &[0.0, 0.0, 1.0]),
        ];
        let s = sys(a, c).unwrap();
        assert_eq!(s.lambdas(), &[2.0, -1.5, 0.5]);
        let an = s.analyse();
        assert_eq!(an.sources[0], vec![0, 1]);
        assert_eq!(an.sources[1], vec![1]);
        assert!(an.sources[2].is_empty());
        assert_eq!(an.omega_u, vec![0, 1]);
        assert_eq!(an.detected(2), vec![2]);
        assert_eq!(an.undetected(2), vec![0, 1]);
        assert_eq!(an.undetected(1), Vec::<usize>::new());
    }

    #[test]
    fn the_dynamics_of_a_pair_is_its_block_and_of_real_modes_the_diagonal() {
        let (c, s) = (0.5_f64, 3f64.sqrt() / 2.0);
        let a = DMatrix::from_row_slice(
            3,
            3,
            &[
                1.05 * c,
                -1.05 * s,
                0.0,
                1.05 * s,
                1.05 * c,
                0.0,
                0.0,
                0.0,
                0.9,
            ],
        );
        let m = Modal::from_real_form(crate::realform::real_modal_form(&a).unwrap());
        let d = m.dynamics(&[0, 1, 2]);
        let back = &m.v_inv * &d * &m.v;
        assert!((back - &a).norm() < 1e-12);
        assert_eq!(m.unstable, vec![true, true, false]);
        assert_eq!(m.dynamics(&[2]), DMatrix::from_element(1, 1, 0.9));
        let real =
            modal_decomposition(&DMatrix::from_row_slice(2, 2, &[1.5, 0.2, 0.1, 0.7])).unwrap();
        let diag = DMatrix::from_diagonal(&DVector::from_vec(real.lambdas.clone()));
        assert_eq!(real.dynamics(&[0, 1]), diag);
    }
}
