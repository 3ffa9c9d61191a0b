//! Process and measurement noise (beyond the paper, which assumes a noise-free plant):
//! `x[k+1] = A x[k] + w[k]`, `y_i[k] = C_i x[k] + v_i[k]`, with `w[k] ~ N(0, Q)` and
//! `v_i[k] ~ N(0, R_i)` independent over rounds, nodes and each other.
//!
//! Every draw is a pure function of `(seed, what, round)`: a standard normal is the
//! Box-Muller transform of two words of the keyed hash ([`crate::rng::KeyedHash`], purpose
//! [`Purpose::Noise`]) at positions `2k` and `2k + 1` of one stream per component (a state
//! coordinate of `w`, or a measurement row of one node's `v_i`), and a vector is a square
//! root of its covariance times independent standard normals. So the plant process and the
//! simulator draw the same bits, in any order. Box-Muller uses `ln`, `sqrt` and `cos` of the
//! platform's libm: the same bits on one machine (and across machines with the same libm),
//! which is the reproducibility the rest of the project has.

use crate::rng::{unit, KeyedHash, Purpose};
use nalgebra::{DMatrix, DVector};
use thiserror::Error;

#[derive(Debug, Error, Clone, PartialEq)]
pub enum NoiseError {
    #[error("{what}: a covariance must be square, got {rows}x{cols}")]
    NotSquare {
        what: String,
        rows: usize,
        cols: usize,
    },
    #[error("{what}: expected a {expected}x{expected} covariance, got {got}x{got}")]
    WrongSize {
        what: String,
        expected: usize,
        got: usize,
    },
    #[error("{what}: a covariance must be symmetric (entry ({i}, {j}) is {a}, ({j}, {i}) is {b})")]
    NotSymmetric {
        what: String,
        i: usize,
        j: usize,
        a: f64,
        b: f64,
    },
    #[error("{what}: a covariance must be positive semidefinite (it has eigenvalue {lambda})")]
    NotPsd { what: String, lambda: f64 },
    #[error("{what}: every entry must be finite")]
    NotFinite { what: String },
    #[error("{what}: the entry {value:e} is too large: entries must be at most 1e150 in magnitude, as those of A, C and x0")]
    TooLarge { what: String, value: f64 },
    #[error("measurement noise given for {got} nodes, the system has {expected}")]
    Nodes { expected: usize, got: usize },
}

/// A validated covariance and its square root `S` (`S S^T = Sigma`, from the symmetric
/// eigendecomposition, so a singular covariance is allowed: noise on some coordinates only).
#[derive(Clone, Debug, PartialEq)]
pub struct Covariance {
    pub sigma: DMatrix<f64>,
    pub sqrt: DMatrix<f64>,
}

impl Covariance {
    pub fn new(what: &str, sigma: DMatrix<f64>) -> Result<Self, NoiseError> {
        let what = what.to_string();
        if sigma.nrows() != sigma.ncols() {
            return Err(NoiseError::NotSquare {
                what,
                rows: sigma.nrows(),
                cols: sigma.ncols(),
            });
        }
        if sigma.iter().any(|v| !v.is_finite()) {
            return Err(NoiseError::NotFinite { what });
        }
        // (As A, C and x0: a variance of 1e300 ran, its MSE ratio printed in 150 digits.)
        if let Some(&v) = sigma.iter().find(|v| v.abs() > crate::model::MAX_ENTRY) {
            return Err(NoiseError::TooLarge { what, value: v });
        }
        let n = sigma.nrows();
        let scale = sigma.norm().max(f64::MIN_POSITIVE);
        for i in 0..n {
            for j in 0..i {
                let (a, b) = (sigma[(i, j)], sigma[(j, i)]);
                if (a - b).abs() > 1e-12 * scale {
                    return Err(NoiseError::NotSymmetric { what, i, j, a, b });
                }
            }
        }
        if n == 0 {
            return Ok(Self {
                sqrt: sigma.clone(),
                sigma,
            });
        }
        let sym = (&sigma + sigma.transpose()) * 0.5;
        let eig = sym.clone().symmetric_eigen();
        let mut sqrt = eig.eigenvectors.clone();
        for (c, &l) in eig.eigenvalues.iter().enumerate() {
            if l < -1e-12 * scale {
                return Err(NoiseError::NotPsd { what, lambda: l });
            }
            let s = l.max(0.0).sqrt();
            sqrt.column_mut(c).scale_mut(s);
        }
        Ok(Self { sigma: sym, sqrt })
    }

    /// `sigma * I`.
    pub fn scalar(what: &str, dim: usize, sigma: f64) -> Result<Self, NoiseError> {
        Self::new(what, DMatrix::identity(dim, dim) * sigma)
    }

    pub fn dim(&self) -> usize {
        self.sigma.nrows()
    }

    pub fn is_zero(&self) -> bool {
        self.sigma.iter().all(|&v| v == 0.0)
    }
}

/// A standard normal, a pure function of `(seed, stream, index)`.
pub fn standard_normal(seed: u64, stream: u64, index: u64) -> f64 {
    let h = KeyedHash::new(seed, Purpose::Noise, stream);
    // 1 - unit is in (0, 1]: ln never sees 0.
    let u1 = 1.0 - unit(h.at(index.wrapping_mul(2)));
    let u2 = unit(h.at(index.wrapping_mul(2).wrapping_add(1)));
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// The stream of component `c` of the process noise.
fn process_stream(c: usize) -> u64 {
    c as u64
}

/// The stream of row `r` of node `i`'s measurement noise.
fn measurement_stream(node: usize, r: usize) -> u64 {
    (1 << 63) | ((node as u64) << 24) | (r as u64 & 0xff_ffff)
}

/// The noise of a scenario.
#[derive(Clone, Debug, PartialEq)]
pub struct Noise {
    /// `Q`, the covariance of `w[k]` (`n x n`).
    pub process: Covariance,
    /// `R_i`, the covariance of `v_i[k]` (`r_i x r_i`), per node.
    pub measurement: Vec<Covariance>,
}

impl Noise {
    /// Checks the sizes against a system with state dimension `n` and `rows[i]`
    /// measurements at node `i`.
    pub fn new(
        process: Covariance,
        measurement: Vec<Covariance>,
        n: usize,
        rows: &[usize],
    ) -> Result<Self, NoiseError> {
        if process.dim() != n {
            return Err(NoiseError::WrongSize {
                what: "process noise".into(),
                expected: n,
                got: process.dim(),
            });
        }
        if measurement.len() != rows.len() {
            return Err(NoiseError::Nodes {
                expected: rows.len(),
                got: measurement.len(),
            });
        }
        for (i, (m, &r)) in measurement.iter().zip(rows).enumerate() {
            if m.dim() != r {
                return Err(NoiseError::WrongSize {
                    what: format!("measurement noise of node {i}"),
                    expected: r,
                    got: m.dim(),
                });
            }
        }
        Ok(Self {
            process,
            measurement,
        })
    }

    /// The process noise in modal coordinates, `Q_z = V Q V^T` (`z = V x`): what the local
    /// observers, the centralized filter and the theory of noisy runs all use.
    pub fn modal_process(&self, v: &DMatrix<f64>) -> DMatrix<f64> {
        v * &self.process.sigma * v.transpose()
    }
    /// `w[k]`.
    pub fn process_at(&self, seed: u64, k: u64) -> DVector<f64> {
        let xi = DVector::from_iterator(
            self.process.dim(),
            (0..self.process.dim()).map(|c| standard_normal(seed, process_stream(c), k)),
        );
        &self.process.sqrt * xi
    }

    /// `v_i[k]`.
    pub fn measurement_at(&self, seed: u64, node: usize, k: u64) -> DVector<f64> {
        let cov = &self.measurement[node];
        let xi = DVector::from_iterator(
            cov.dim(),
            (0..cov.dim()).map(|r| standard_normal(seed, measurement_stream(node, r), k)),
        );
        &cov.sqrt * xi
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn standard_normals_have_the_moments_of_one() {
        // 200,000 draws: the mean's standard error is 0.0022, the variance's 0.0032, the
        // fourth moment's (3) 0.017; the bounds are about 5 standard errors.
        let n = 200_000u64;
        let (mut s1, mut s2, mut s4, mut tail) = (0.0, 0.0, 0.0, 0u64);
        for k in 0..n {
            let z = standard_normal(9, 3, k);
            s1 += z;
            s2 += z * z;
            s4 += z.powi(4);
            tail += u64::from(z.abs() > 1.959_964);
        }
        let nf = n as f64;
        assert!((s1 / nf).abs() < 0.011, "mean {}", s1 / nf);
        assert!((s2 / nf - 1.0).abs() < 0.016, "variance {}", s2 / nf);
        assert!((s4 / nf - 3.0).abs() < 0.09, "fourth moment {}", s4 / nf);
        // P(|z| > 1.96) = 0.05: standard error 0.00049.
        assert!(
            (tail as f64 / nf - 0.05).abs() < 0.0025,
            "tail {}",
            tail as f64 / nf
        );
    }

    #[test]
    fn streams_are_uncorrelated_and_draws_pure() {
        let n = 100_000u64;
        let mut c = 0.0;
        for k in 0..n {
            c +=
                standard_normal(1, process_stream(0), k) * standard_normal(1, process_stream(1), k);
        }
        assert!((c / n as f64).abs() < 0.016, "correlation {}", c / n as f64);
        assert_eq!(standard_normal(1, 5, 77), standard_normal(1, 5, 77));
        assert_ne!(standard_normal(1, 5, 77), standard_normal(2, 5, 77));
        assert_ne!(
            standard_normal(1, measurement_stream(0, 0), 3),
            standard_normal(1, process_stream(0), 3)
        );
    }

    #[test]
    fn a_vector_has_its_covariance() {
        let sigma = DMatrix::from_row_slice(2, 2, &[2.0, 0.6, 0.6, 0.5]);
        let cov = Covariance::new("q", sigma.clone()).unwrap();
        assert!((&cov.sqrt * cov.sqrt.transpose() - &sigma).norm() < 1e-12);
        let noise = Noise::new(cov, vec![], 2, &[]).unwrap();
        let n = 100_000;
        let mut acc = DMatrix::<f64>::zeros(2, 2);
        for k in 0..n {
            let w = noise.process_at(4, k);
            acc += &w * w.transpose();
        }
        let est = acc / n as f64;
        // Standard errors: sqrt((s_ii s_jj + s_ij^2) / n) <= 0.009.
        assert!((&est - &sigma).abs().max() < 0.045, "{est}");
    }

    #[test]
    fn singular_covariances_are_allowed_and_bad_ones_named() {
        let c = Covariance::new("q", DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 1.0, 1.0])).unwrap();
        assert!((&c.sqrt * c.sqrt.transpose() - &c.sigma).norm() < 1e-12);
        let e = Covariance::new("q", DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]));
        assert!(matches!(e, Err(NoiseError::NotPsd { .. })), "{e:?}");
        let e = Covariance::new("q", DMatrix::from_row_slice(2, 2, &[1.0, 0.5, 0.0, 1.0]));
        assert!(matches!(e, Err(NoiseError::NotSymmetric { .. })), "{e:?}");
        let e = Covariance::new("q", DMatrix::from_row_slice(1, 2, &[1.0, 0.5]));
        assert!(matches!(e, Err(NoiseError::NotSquare { .. })), "{e:?}");
        let e = Covariance::new("q", DMatrix::from_element(1, 1, f64::NAN));
        assert!(matches!(e, Err(NoiseError::NotFinite { .. })), "{e:?}");
        let e = Covariance::new("q", DMatrix::identity(2, 2) * 1e300);
        assert!(matches!(e, Err(NoiseError::TooLarge { .. })), "{e:?}");
        assert!(Covariance::new("q", DMatrix::identity(2, 2) * 1e150).is_ok());
        let q = Covariance::scalar("q", 2, 1.0).unwrap();
        let r = Covariance::scalar("r", 1, 1.0).unwrap();
        assert!(matches!(
            Noise::new(q.clone(), vec![r.clone()], 2, &[2]),
            Err(NoiseError::WrongSize { .. })
        ));
        assert!(matches!(
            Noise::new(q, vec![r], 2, &[1, 1]),
            Err(NoiseError::Nodes { .. })
        ));
    }
}
