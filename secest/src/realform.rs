//! The real modal form of `A`, complex eigenvalue pairs included: the first step towards
//! plants that oscillate (beyond Assumption 1, which needs real eigenvalues).
//!
//! `z = V x` block-diagonalises the plant: `V A V^-1 = diag(B_1, ..., B_m)`, where a real
//! eigenvalue `lambda` gives a 1x1 block `[lambda]` and a complex pair `a ± bi` (`b > 0`)
//! gives the 2x2 block
//!
//! ```text
//! B = [  a  b ]  = |lambda| [  cos t  sin t ]      (t = arg(a + bi))
//!     [ -b  a ]             [ -sin t  cos t ]
//! ```
//!
//! on the coordinates `(Re v, Im v)` of the eigenvector `v` of `a + bi`:
//! `A (Re v + i Im v) = (a + bi)(Re v + i Im v)` gives `A Re v = a Re v - b Im v` and
//! `A Im v = b Re v + a Im v`, that is `A [Re v, Im v] = [Re v, Im v] B`. Every such `B`
//! is a scaled rotation, so `B^tau` is the matrix of `(a + bi)^tau` in the same layout
//! ([`Block::power`]), and scaled rotations commute: any other complex multiple `c v` of the
//! eigenvector gives the same block, which is why only the normalisation below (not the
//! block) depends on a choice.
//!
//! The decomposition is deterministic, so every process that reads the same scenario computes
//! the same bits, and for a real spectrum it is bit for bit [`crate::model::modal_decomposition`]
//! (a test checks this):
//! - blocks are ordered by decreasing `|lambda|` (compared to 1e-9 of `max(1, ||A||_F)`),
//!   ties by decreasing real part, then decreasing imaginary part;
//! - a real eigenvector is unit-norm, signed so that its entry of largest magnitude (the first
//!   one, on a tie) is positive; a complex one is unit-norm and turned (multiplied by a unit
//!   complex number) so that its entry of largest modulus (the first, on a tie) is real and
//!   positive.
//!
//! A node detects a pair when its measurements see the block: `C_i [Re v, Im v] != 0`. A
//! block with `b != 0` has no real invariant line, so a node that sees one of its two
//! coordinates sees the block as a whole (the pair `(C_i, B)` is then observable).
//!
//! Not yet used by the simulator: [`crate::model::System::new`] still refuses complex
//! eigenvalues until the consensus step handles 2x2 blocks (issue 12).

use crate::model::{
    inverse_of_eigenvectors, is_unstable_or_marginal, real_eigenvector, smallest, ModelError,
    EIGEN_TOL,
};
use nalgebra::{Complex, DMatrix, DVector};

/// One diagonal block of the real modal form.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Block {
    /// A real eigenvalue: the 1x1 block `[lambda]` at coordinate `at`.
    Real { at: usize, lambda: f64 },
    /// The pair `re ± im i` (`im > 0`): the 2x2 block `[[re, im], [-im, re]]` on the
    /// coordinates `at` (from `Re v`) and `at + 1` (from `Im v`).
    Pair { at: usize, re: f64, im: f64 },
}

impl Block {
    /// The first coordinate of the block in `z`.
    pub fn at(&self) -> usize {
        match *self {
            Block::Real { at, .. } | Block::Pair { at, .. } => at,
        }
    }
    /// 1 or 2.
    pub fn size(&self) -> usize {
        match self {
            Block::Real { .. } => 1,
            Block::Pair { .. } => 2,
        }
    }
    /// `|lambda|`, the block's growth per round (its `rho` in Theorem 2).
    pub fn modulus(&self) -> f64 {
        match *self {
            Block::Real { lambda, .. } => lambda.abs(),
            Block::Pair { re, im, .. } => re.hypot(im),
        }
    }
    /// The eigenvalue (for a pair, the one with positive imaginary part).
    pub fn eigenvalue(&self) -> Complex<f64> {
        match *self {
            Block::Real { lambda, .. } => Complex::new(lambda, 0.0),
            Block::Pair { re, im, .. } => Complex::new(re, im),
        }
    }
    /// The block as a matrix (1x1 or 2x2).
    pub fn matrix(&self) -> DMatrix<f64> {
        match *self {
            Block::Real { lambda, .. } => DMatrix::from_element(1, 1, lambda),
            Block::Pair { re, im, .. } => DMatrix::from_row_slice(2, 2, &[re, im, -im, re]),
        }
    }
    /// `B^tau`, computed as `lambda^tau` by repeated complex multiplication (`tau`
    /// multiplications, so the same bits everywhere), in the block's layout.
    pub fn power(&self, tau: u32) -> DMatrix<f64> {
        let mut p = Complex::new(1.0, 0.0);
        let l = self.eigenvalue();
        for _ in 0..tau {
            p *= l;
        }
        match self {
            Block::Real { .. } => DMatrix::from_element(1, 1, p.re),
            Block::Pair { .. } => DMatrix::from_row_slice(2, 2, &[p.re, p.im, -p.im, p.re]),
        }
    }
}

/// The real modal form of `A`.
#[derive(Clone, Debug)]
pub struct RealModalForm {
    /// The blocks, ordered as the module doc says; their coordinates tile `0..n`.
    pub blocks: Vec<Block>,
    /// `V`: `z = V x`.
    pub v: DMatrix<f64>,
    /// `V^-1`: for a real block its eigenvector, for a pair `Re v` and `Im v`.
    pub v_inv: DMatrix<f64>,
    /// `unstable[b]`: block `b` has `|lambda| >= 1` by the one classification rule.
    pub unstable: Vec<bool>,
    /// `max(1, ||A||_F)`.
    pub scale: f64,
}

impl RealModalForm {
    /// `diag(B_1, ..., B_m)`.
    pub fn block_diagonal(&self) -> DMatrix<f64> {
        let n = self.v.nrows();
        let mut d = DMatrix::zeros(n, n);
        for b in &self.blocks {
            let m = b.matrix();
            let at = b.at();
            d.view_mut((at, at), (b.size(), b.size())).copy_from(&m);
        }
        d
    }
}

/// The deterministic real modal form of a real matrix with distinct eigenvalues (real or in
/// complex pairs). Repeated eigenvalues (hence Jordan blocks) are refused as in
/// [`crate::model::modal_decomposition`].
pub fn real_modal_form(a: &DMatrix<f64>) -> Result<RealModalForm, ModelError> {
    let n = a.nrows();
    let scale = a.norm().max(1.0);
    let eig = crate::model::eigenvalues(a)?;
    // One entry per block: real eigenvalues with im = 0, pairs by their member with im > 0.
    let mut values: Vec<Complex<f64>> = Vec::with_capacity(n);
    let mut conjugates = Vec::new();
    for e in eig.iter() {
        if !e.re.is_finite() || !e.im.is_finite() {
            return Err(ModelError::NoConvergence);
        }
        if e.im.abs() <= EIGEN_TOL * scale {
            values.push(Complex::new(e.re, 0.0));
        } else if e.im > 0.0 {
            values.push(*e);
        } else {
            conjugates.push(*e);
        }
    }
    let pairs = values.iter().filter(|v| v.im != 0.0).count();
    if pairs != conjugates.len() {
        return Err(ModelError::NoConvergence);
    }
    // Distinct: real ones by value as in `modal_decomposition`, then any two of all.
    let mut reals: Vec<f64> = values
        .iter()
        .filter(|v| v.im == 0.0)
        .map(|v| v.re)
        .collect();
    reals.sort_by(|x, y| x.total_cmp(y));
    for w in reals.windows(2) {
        if (w[1] - w[0]).abs() <= EIGEN_TOL * scale {
            return Err(ModelError::RepeatedEigenvalue { a: w[0], b: w[1] });
        }
    }
    for (i, x) in values.iter().enumerate() {
        for y in &values[i + 1..] {
            if (x.im != 0.0 || y.im != 0.0) && (x - y).norm() <= EIGEN_TOL * scale {
                return Err(ModelError::RepeatedPair {
                    re: x.re,
                    im: x.im.abs().max(y.im.abs()),
                });
            }
        }
    }
    let key = |l: &Complex<f64>| (l.norm() / scale * 1e9).round() as i64;
    values.sort_by(|x, y| {
        key(y)
            .cmp(&key(x))
            .then(y.re.total_cmp(&x.re))
            .then(y.im.total_cmp(&x.im))
    });

    let mut u = DMatrix::zeros(n, n);
    let mut blocks = Vec::with_capacity(values.len());
    let mut at = 0;
    for l in &values {
        if l.im == 0.0 {
            u.set_column(at, &real_eigenvector(a, l.re)?);
            blocks.push(Block::Real { at, lambda: l.re });
            at += 1;
        } else {
            let v = complex_eigenvector(a, *l)?;
            u.set_column(at, &v.map(|c| c.re));
            u.set_column(at + 1, &v.map(|c| c.im));
            blocks.push(Block::Pair {
                at,
                re: l.re,
                im: l.im,
            });
            at += 2;
        }
    }
    if at != n {
        return Err(ModelError::NoConvergence);
    }
    let v = inverse_of_eigenvectors(&u)?;
    let unstable = blocks
        .iter()
        .map(|b| is_unstable_or_marginal(b.modulus(), scale))
        .collect();
    Ok(RealModalForm {
        blocks,
        v,
        v_inv: u,
        unstable,
        scale,
    })
}

/// The unit eigenvector of a complex eigenvalue, turned so that its entry of largest
/// modulus is real and positive.
fn complex_eigenvector(
    a: &DMatrix<f64>,
    l: Complex<f64>,
) -> Result<DVector<Complex<f64>>, ModelError> {
    let n = a.nrows();
    let shifted: DMatrix<Complex<f64>> =
        a.map(|x| Complex::new(x, 0.0)) - DMatrix::<Complex<f64>>::identity(n, n) * l;
    let svd = shifted.svd(false, true);
    let vt = svd.v_t.ok_or(ModelError::NoConvergence)?;
    let best = smallest(svd.singular_values.as_slice());
    // A = U S V^H: the null vector is the conjugate of V^H's row.
    let mut vec: DVector<Complex<f64>> = vt.row(best).transpose().map(|c| c.conj());
    let norm = vec.iter().map(|c| c.norm_sqr()).sum::<f64>().sqrt();
    if norm == 0.0 || !norm.is_finite() {
        return Err(ModelError::NoConvergence);
    }
    let mut arg = 0;
    for r in 1..n {
        if vec[r].norm() > vec[arg].norm() {
            arg = r;
        }
    }
    let pivot = vec[arg];
    let turn = pivot.conj() / (pivot.norm() * norm);
    vec.iter_mut().for_each(|c| *c *= turn);
    vec[arg] = Complex::new(vec[arg].re, 0.0);
    Ok(vec)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::modal_decomposition;

    /// A zero `A` (or any multiple of the identity) is one eigenvalue n times: said so, not
    /// "the eigen-decomposition did not converge".
    #[test]
    fn a_multiple_of_the_identity_is_a_repeated_eigenvalue() {
        for a in [
            DMatrix::zeros(3, 3),
            DMatrix::identity(2, 2) * 0.5,
            DMatrix::zeros(1, 1),
        ] {
            let got = real_modal_form(&a);
            let modal = modal_decomposition(&a);
            if a.nrows() == 1 {
                assert!(got.is_ok() && modal.is_ok(), "{got:?}");
                continue;
            }
            let l = a[(0, 0)];
            for r in [got.err(), modal.err()] {
                assert!(
                    matches!(r, Some(ModelError::RepeatedEigenvalue { a, b }) if a == l && b == l),
                    "{r:?}"
                );
            }
        }
    }

    #[test]
    fn a_real_spectrum_gives_the_modal_decomposition_bit_for_bit() {
        for a in [
            DMatrix::from_row_slice(3, 3, &[1.5, 0.2, 0.0, 0.1, 0.7, 0.3, 0.0, 0.4, -1.1]),
            DMatrix::from_row_slice(2, 2, &[0.25, 0.0, 0.0, -0.25]),
            DMatrix::from_row_slice(1, 1, &[1.0]),
        ] {
            let m = modal_decomposition(&a).unwrap();
            let r = real_modal_form(&a).unwrap();
            let lambdas: Vec<f64> = r
                .blocks
                .iter()
                .map(|b| match *b {
                    Block::Real { lambda, .. } => lambda,
                    Block::Pair { .. } => panic!("{b:?}"),
                })
                .collect();
            assert_eq!(lambdas, m.lambdas);
            assert_eq!(r.v_inv, m.v_inv);
            assert_eq!(r.v, m.v);
            assert_eq!(r.unstable, m.unstable);
        }
    }

    #[test]
    fn a_rotation_becomes_one_block() {
        // 1.05 at 30 degrees beside a real mode.
        let (c, s) = (30f64.to_radians().cos(), 30f64.to_radians().sin());
        let r = 1.05;
        let a = DMatrix::from_row_slice(
            3,
            3,
            &[r * c, -r * s, 0.0, r * s, r * c, 0.0, 0.0, 0.0, 0.9],
        );
        let f = real_modal_form(&a).unwrap();
        assert_eq!(f.blocks.len(), 2);
        match f.blocks[0] {
            Block::Pair { at, re, im } => {
                assert_eq!(at, 0);
                assert!((re - r * c).abs() < 1e-12 && (im - r * s).abs() < 1e-12);
            }
            b => panic!("{b:?}"),
        }
        assert!(matches!(f.blocks[1], Block::Real { at: 2, .. }));
        assert_eq!(f.unstable, vec![true, false]);
        let back = &f.v_inv * f.block_diagonal() * &f.v;
        assert!((back - &a).norm() < 1e-12);
    }

    #[test]
    fn repeated_pairs_are_refused() {
        let rot = [0.0, -1.0, 1.0, 0.0];
        let mut a = DMatrix::zeros(4, 4);
        a.view_mut((0, 0), (2, 2))
            .copy_from(&DMatrix::from_row_slice(2, 2, &rot));
        a.view_mut((2, 2), (2, 2))
            .copy_from(&DMatrix::from_row_slice(2, 2, &rot));
        assert!(matches!(
            real_modal_form(&a),
            Err(ModelError::RepeatedPair { .. })
        ));
    }
}
