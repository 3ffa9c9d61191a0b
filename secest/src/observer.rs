//! Local Luenberger observers (Lemma 1).
//!
//! Node `i` estimates its detected modes `O_i` alone:
//! `zO[k+1] = M_O zO[k] + L_i (y_i[k] - Cbar_iO zO[k])`. The gain is the steady-state
//! Kalman (filter Riccati) gain for `Q = I`, `R = I` by default (any `Q`, `R` with
//! [`Observer::design_weighted`]), found by [`crate::kalman::filter_riccati`]; for a detectable pair it makes
//! `M_O - L_i Cbar_iO` Schur stable, and the spectral radius reached is reported.

use nalgebra::DMatrix;
use thiserror::Error;

#[derive(Debug, Error, Clone, PartialEq)]
pub enum ObserverError {
    #[error("node {node}'s observer gain: {why}")]
    NoConvergence {
        node: usize,
        why: crate::kalman::KalmanError,
    },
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
    /// `M_O`: `diag(lambdas)` for real modes (the block-diagonal of the detected blocks once
    /// complex pairs are accepted: [`crate::model::Modal::dynamics`]).
    pub dynamics: DMatrix<f64>,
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
    /// and measurement matrix `cbar` (`r_i x |modes|`): the steady-state gain for `Q = I`,
    /// `R = I`.
    pub fn design(
        node: usize,
        modes: Vec<usize>,
        lambdas: Vec<f64>,
        cbar: DMatrix<f64>,
    ) -> Result<Self, ObserverError> {
        let (d, r) = (modes.len(), cbar.nrows());
        Self::design_weighted(
            node,
            modes,
            lambdas,
            cbar,
            &DMatrix::identity(d, d),
            &DMatrix::identity(r, r),
        )
    }

    /// [`Observer::design`] with the steady-state Kalman gain for process noise covariance
    /// `q` (`|modes| x |modes|`, in modal coordinates) and measurement noise covariance `r`
    /// (`r_i x r_i`).
    pub fn design_weighted(
        node: usize,
        modes: Vec<usize>,
        lambdas: Vec<f64>,
        cbar: DMatrix<f64>,
        q: &DMatrix<f64>,
        r: &DMatrix<f64>,
    ) -> Result<Self, ObserverError> {
        let m = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(lambdas.clone()));
        Self::design_dynamics(node, modes, lambdas, m, cbar, q, r)
    }

    /// [`Observer::design_weighted`] for the detected modes' dynamics `m` (`M_O`, square of
    /// `|modes|`; block-diagonal with complex pairs); `lambdas` are the diagonal entries.
    pub fn design_dynamics(
        node: usize,
        modes: Vec<usize>,
        lambdas: Vec<f64>,
        m: DMatrix<f64>,
        cbar: DMatrix<f64>,
        q: &DMatrix<f64>,
        r: &DMatrix<f64>,
    ) -> Result<Self, ObserverError> {
        let d = modes.len();
        let rows = cbar.nrows();
        let gain = if rows == 0 || d == 0 {
            DMatrix::zeros(d, rows)
        } else {
            crate::kalman::filter_riccati(&m, &cbar, q, r)
                .map_err(|why| ObserverError::NoConvergence { node, why })?
                .gain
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
            dynamics: m,
        })
    }

    /// `M_O - L_i Cbar_iO`.
    pub fn closed_loop(&self) -> DMatrix<f64> {
        &self.dynamics - &self.gain * &self.cbar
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
