//! Local Luenberger observers (Lemma 1).
//!
//! Node `i` estimates its detected modes `O_i` alone:
//! `zO[k+1] = M_O zO[k] + L_i (y_i[k] - Cbar_iO zO[k])`. The gain is the steady-state
//! Kalman (filter Riccati) gain for `Q = I`, `R = I`, found by iterating the Riccati
//! difference equation from `P = I` until it stops moving; for a detectable pair it makes
//! `M_O - L_i Cbar_iO` Schur stable, and the spectral radius reached is reported.

use nalgebra::DMatrix;
use thiserror::Error;

const MAX_ITER: usize = 200_000;
const REL_TOL: f64 = 1e-13;

#[derive(Debug, Error, Clone, PartialEq)]
pub enum ObserverError {
    #[error("the Riccati iteration for node {node} did not converge (is a detected mode really observable?)")]
    NoConvergence { node: usize },
    #[error("the observer of node {node} reaches spectral radius {rho}, not below 1 - 1e-8")]
    NotStable { node: usize, rho: f64 },
}

/// One node's observer.
#[derive(Clone, Debug, PartialEq)]
pub struct Observer {
    /// `O_i`, ascending mode indices.
    pub modes: Vec<usize>,
    /// `lambda_j` for `j` in `O_i`.
    pub lambdas: Vec<f64>,
    /// `Cbar_iO`: `r_i x |O_i|`.
    pub cbar: DMatrix<f64>,
    /// `L_i`: `|O_i| x r_i`.
    pub gain: DMatrix<f64>,
    /// Spectral radius of `M_O - L_i Cbar_iO`.
    pub spectral_radius: f64,
}

/// Spectral radius of a square matrix (0 for an empty one).
pub fn spectral_radius(m: &DMatrix<f64>) -> f64 {
    if m.nrows() == 0 {
        return 0.0;
    }
    m.complex_eigenvalues()
        .iter()
        .fold(0.0_f64, |acc, e| acc.max(e.norm()))
}

impl Observer {
    /// Designs the observer of `node` for the detected `modes` with eigenvalues `lambdas`
    /// and measurement matrix `cbar` (`r_i x |modes|`).
    pub fn design(
        node: usize,
        modes: Vec<usize>,
        lambdas: Vec<f64>,
        cbar: DMatrix<f64>,
    ) -> Result<Self, ObserverError> {
        let d = modes.len();
        let r = cbar.nrows();
        let m = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(lambdas.clone()));
        let gain = if r == 0 || d == 0 {
            DMatrix::zeros(d, r)
        } else {
            let q = DMatrix::<f64>::identity(d, d);
            let rr = DMatrix::<f64>::identity(r, r);
            let mut p = DMatrix::<f64>::identity(d, d);
            let mut converged = false;
            for _ in 0..MAX_ITER {
                let s = &cbar * &p * cbar.transpose() + &rr;
                let s_inv = s
                    .try_inverse()
                    .ok_or(ObserverError::NoConvergence { node })?;
                let k = &m * &p * cbar.transpose() * &s_inv;
                let next = &m * &p * m.transpose() - &k * &cbar * &p * m.transpose() + &q;
                let next = (&next + next.transpose()) * 0.5;
                let delta = (&next - &p).norm();
                let scale = next.norm();
                p = next;
                if !scale.is_finite() {
                    return Err(ObserverError::NoConvergence { node });
                }
                if delta <= REL_TOL * scale {
                    converged = true;
                    break;
                }
            }
            if !converged {
                return Err(ObserverError::NoConvergence { node });
            }
            let s = &cbar * &p * cbar.transpose() + &rr;
            let s_inv = s
                .try_inverse()
                .ok_or(ObserverError::NoConvergence { node })?;
            &m * &p * cbar.transpose() * s_inv
        };
        let closed = &m - &gain * &cbar;
        let rho = spectral_radius(&closed);
        // The same margin as the classification of eigenvalues: a closed loop whose radius
        // is 1 to within rounding does not converge.
        if rho.is_nan() || rho >= 1.0 - crate::model::MARGINAL_TOL {
            return Err(ObserverError::NotStable { node, rho });
        }
        Ok(Self {
            modes,
            lambdas,
            cbar,
            gain,
            spectral_radius: rho,
        })
    }

    /// `M_O - L_i Cbar_iO`.
    pub fn closed_loop(&self) -> DMatrix<f64> {
        let m = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(self.lambdas.clone()));
        m - &self.gain * &self.cbar
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unstable_scalar_mode_is_stabilised() {
        let o = Observer::design(0, vec![0], vec![2.0], DMatrix::from_element(1, 1, 1.0)).unwrap();
        assert!(o.spectral_radius < 1.0);
        assert!((o.spectral_radius - spectral_radius(&o.closed_loop())).abs() < 1e-12);
    }

    #[test]
    fn no_measurement_leaves_the_stable_modes_open_loop() {
        let o = Observer::design(3, vec![1, 2], vec![0.5, -0.9], DMatrix::zeros(0, 2)).unwrap();
        assert_eq!(o.gain.shape(), (2, 0));
        assert!((o.spectral_radius - 0.9).abs() < 1e-12);
    }
}
