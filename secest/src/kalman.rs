//! The yardstick: a centralized Kalman filter that sees every regular node's measurements,
//! over no network and with no adversary, and its Riccati prediction.
//!
//! Everything is in the modal coordinates the verdicts use (`z = V x`):
//! `z[k+1] = Lambda z[k] + V w[k]`, `y_i[k] = Cbar_i z[k] + v_i[k]` with `Cbar_i = C_i V^-1`.
//! The filter is in predictor form, like the nodes' local observers (a node's estimate of
//! round `k + 1` is made from the measurements of round `k`):
//! `zhat[k+1] = Lambda zhat[k] + K (y[k] - Cbar zhat[k])`, with the steady-state gain
//! `K = Lambda P Cbar^T (Cbar P Cbar^T + R)^-1` of the filter Riccati equation
//! `P = Lambda P Lambda^T + Q_z - Lambda P Cbar^T (Cbar P Cbar^T + R)^-1 Cbar P Lambda^T`,
//! `Q_z = V Q V^T`. `P` is the steady-state covariance of the prediction error
//! `zhat[k] - z[k]`: its diagonal is the smallest mean-square error per mode any estimator
//! of those measurements can reach, which is what a node's error is measured against.

use crate::model::Modal;
use crate::noise::Noise;
use nalgebra::{DMatrix, DVector};
use thiserror::Error;

const MAX_ITER: usize = 200_000;
const REL_TOL: f64 = 1e-13;

#[derive(Debug, Error, Clone, PartialEq)]
pub enum KalmanError {
    #[error("the filter Riccati iteration did not converge (is every unstable mode detectable from the measurements, and is the noise on them finite?)")]
    NoConvergence,
    #[error("the innovation covariance C P C^T + R is singular (a measurement with no noise and no uncertainty)")]
    Singular,
    #[error("the prediction-error covariance overflows: noise covariances up to {scale:e} leave errors too large for a 64-bit float")]
    Overflow { scale: f64 },
}

/// Noise covariances beyond this scale are solved for divided by their largest entry (the
/// gain does not change when `Q` and `R` are scaled together, `P` scales with them): the
/// iteration from `P = I` would overflow. Below it nothing is scaled, so a scenario's bits
/// do not depend on this.
const SCALE_ABOVE: f64 = 1e100;

/// A solution of the filter Riccati equation and its predictor gain.
#[derive(Clone, Debug, PartialEq)]
pub struct Riccati {
    /// The steady-state prediction-error covariance.
    pub p: DMatrix<f64>,
    /// `K = A P C^T (C P C^T + R)^-1`.
    pub gain: DMatrix<f64>,
}

/// Solves the filter Riccati equation of `(a, c, q, r)` by iterating its difference
/// equation from `P = I` until it stops moving (relative change below `1e-13`; at most
/// 200,000 steps). The local observers' design ([`crate::observer`]) is this with `Q = I`,
/// `R = I` by default.
pub fn filter_riccati(
    a: &DMatrix<f64>,
    c: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<Riccati, KalmanError> {
    let scale = q.iter().chain(r.iter()).fold(0.0f64, |m, v| m.max(v.abs()));
    if scale.is_finite() && scale > SCALE_ABOVE {
        let sol = riccati_iteration(a, c, &(q / scale), &(r / scale))?;
        let p = sol.p * scale;
        if p.iter().any(|v| !v.is_finite()) {
            return Err(KalmanError::Overflow { scale });
        }
        return Ok(Riccati { p, gain: sol.gain });
    }
    riccati_iteration(a, c, q, r)
}

fn riccati_iteration(
    a: &DMatrix<f64>,
    c: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<Riccati, KalmanError> {
    let n = a.nrows();
    let gain_of = |p: &DMatrix<f64>| -> Result<DMatrix<f64>, KalmanError> {
        if c.nrows() == 0 {
            return Ok(DMatrix::zeros(n, 0));
        }
        let s = c * p * c.transpose() + r;
        let s_inv = s.try_inverse().ok_or(KalmanError::Singular)?;
        Ok(a * p * c.transpose() * s_inv)
    };
    let mut p = DMatrix::<f64>::identity(n, n);
    for _ in 0..MAX_ITER {
        let k = gain_of(&p)?;
        let next = a * &p * a.transpose() - &k * c * &p * a.transpose() + q;
        let next = (&next + next.transpose()) * 0.5;
        let delta = (&next - &p).norm();
        let scale = next.norm();
        p = next;
        if !scale.is_finite() {
            return Err(KalmanError::NoConvergence);
        }
        if delta <= REL_TOL * scale.max(f64::MIN_POSITIVE) {
            let gain = gain_of(&p)?;
            return Ok(Riccati { p, gain });
        }
    }
    Err(KalmanError::NoConvergence)
}

/// The centralized filter over the measurements of a set of nodes.
#[derive(Clone, Debug)]
pub struct Centralized {
    /// The nodes whose measurements it stacks, in order.
    pub nodes: Vec<usize>,
    lambdas: Vec<f64>,
    /// `(j, partner, coefficient)`: the off-diagonal entries of the complex pairs' blocks.
    cross: Vec<(usize, usize, f64)>,
    /// The stacked `Cbar`.
    cbar: DMatrix<f64>,
    pub riccati: Riccati,
    /// `zhat[k]`, the estimate of the current round's modal state.
    pub zhat: DVector<f64>,
    y: DVector<f64>,
}

impl Centralized {
    /// The filter over `nodes`' measurements (`c[i]` is node `i`'s `C_i`), starting from
    /// `zhat[0] = 0` like the nodes.
    pub fn new(
        modal: &Modal,
        c: &[DMatrix<f64>],
        noise: &Noise,
        nodes: Vec<usize>,
    ) -> Result<Self, KalmanError> {
        let n = modal.lambdas.len();
        let rows: usize = nodes.iter().map(|&i| c[i].nrows()).sum();
        let mut cbar = DMatrix::zeros(rows, n);
        let mut r = DMatrix::zeros(rows, rows);
        let mut at = 0;
        for &i in &nodes {
            let ci = &c[i] * &modal.v_inv;
            let ri = c[i].nrows();
            cbar.view_mut((at, 0), (ri, n)).copy_from(&ci);
            r.view_mut((at, at), (ri, ri))
                .copy_from(&noise.measurement[i].sigma);
            at += ri;
        }
        // `diag(B_1, ..)`: `diag(lambda)` for a real spectrum (the same bits).
        let a = modal.dynamics(&(0..n).collect::<Vec<_>>());
        let cross = modal
            .blocks
            .iter()
            .filter_map(|b| match *b {
                crate::realform::Block::Pair { at, im, .. } => {
                    Some([(at, at + 1, im), (at + 1, at, -im)])
                }
                crate::realform::Block::Real { .. } => None,
            })
            .flatten()
            .collect();
        let qz = noise.modal_process(&modal.v);
        let riccati = filter_riccati(&a, &cbar, &qz, &r)?;
        Ok(Self {
            nodes,
            lambdas: modal.lambdas.clone(),
            cross,
            cbar,
            riccati,
            zhat: DVector::zeros(n),
            y: DVector::zeros(rows),
        })
    }

    /// The predicted steady-state mean-square error of each mode: `P_jj`.
    pub fn predicted_mse(&self) -> Vec<f64> {
        (0..self.lambdas.len())
            .map(|j| self.riccati.p[(j, j)])
            .collect()
    }

    /// One round: `y[i]` is every node's measurement of the round (only `nodes`' are
    /// read); afterwards `zhat` estimates the next round's state.
    pub fn step(&mut self, y: &[&[f64]]) {
        let mut at = 0;
        for &i in &self.nodes {
            for &v in y[i] {
                self.y[at] = v;
                at += 1;
            }
        }
        let innovation = &self.y - &self.cbar * &self.zhat;
        let correction = &self.riccati.gain * innovation;
        let before = (!self.cross.is_empty()).then(|| self.zhat.clone());
        for j in 0..self.zhat.len() {
            self.zhat[j] = self.lambdas[j] * self.zhat[j] + correction[j];
        }
        if let Some(before) = before {
            for &(j, partner, coefficient) in &self.cross {
                self.zhat[j] += coefficient * before[partner];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::System;
    use crate::noise::Covariance;

    #[test]
    fn the_scalar_riccati_equation_has_its_closed_form() {
        // a = 1.2, c = 1, q = 0.5, r = 2: p = a^2 p r / (p + r) + q, a quadratic in p.
        let (a, q, r) = (1.2f64, 0.5f64, 2.0f64);
        let m = |v: f64| DMatrix::from_element(1, 1, v);
        let sol = filter_riccati(&m(a), &m(1.0), &m(q), &m(r)).unwrap();
        // p^2 + (r - a^2 r - q) p - q r = 0.
        let b = r - a * a * r - q;
        let p = (-b + (b * b + 4.0 * q * r).sqrt()) / 2.0;
        assert!(
            (sol.p[(0, 0)] - p).abs() < 1e-10 * p,
            "{} vs {p}",
            sol.p[(0, 0)]
        );
        assert!((sol.gain[(0, 0)] - a * p / (p + r)).abs() < 1e-10);
    }

    #[test]
    fn an_undetectable_unstable_mode_is_refused() {
        let a = DMatrix::from_row_slice(2, 2, &[1.1, 0.0, 0.0, 0.5]);
        let c = DMatrix::from_row_slice(1, 2, &[0.0, 1.0]);
        let q = DMatrix::identity(2, 2);
        let r = DMatrix::identity(1, 1);
        assert_eq!(
            filter_riccati(&a, &c, &q, &r),
            Err(KalmanError::NoConvergence)
        );
    }

    /// Noise covariances near the top of the float range: the same gain as at scale 1 (it
    /// depends only on the ratio of `Q` to `R`), the covariance scaled with them, or an
    /// error that says it overflows (not "did not converge").
    #[test]
    fn huge_noise_covariances_give_the_gain_of_their_ratio() {
        let a = DMatrix::from_row_slice(2, 2, &[1.1, 0.0, 0.0, 0.5]);
        let c = DMatrix::from_row_slice(1, 2, &[1.0, 1.0]);
        let q = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, 2.0]);
        let r = DMatrix::from_element(1, 1, 3.0);
        let unit = filter_riccati(&a, &c, &q, &r).unwrap();
        for s in [1e120, 1e200, 1e300] {
            let big = filter_riccati(&a, &c, &(&q * s), &(&r * s)).unwrap();
            assert!(
                (&big.gain - &unit.gain).amax() <= 1e-12 * unit.gain.amax(),
                "{s}"
            );
            assert!(
                (&big.p / s - &unit.p).amax() <= 1e-12 * unit.p.amax(),
                "{s}"
            );
        }
        // Huge Q against a unit R: the measurement is trusted, P is about Q.
        let big = filter_riccati(&a, &c, &(&q * 1e300), &r).unwrap();
        assert!(big.gain.iter().all(|g| g.is_finite()));
        // A slow stable mode nobody sees: P = Q / (1 - a^2), 500 Q, beyond the floats.
        let slow = DMatrix::from_element(1, 1, 0.999);
        let blind = DMatrix::zeros(1, 1);
        let one = DMatrix::from_element(1, 1, 1.0);
        assert_eq!(
            filter_riccati(&slow, &blind, &(&one * 1e307), &one),
            Err(KalmanError::Overflow { scale: 1e307 })
        );
    }

    /// The filter's measured mean-square error per mode, over seeds and late rounds, matches
    /// its Riccati prediction; a prediction made with a process noise 30 % too large lies
    /// outside the interval (the test can tell).
    #[test]
    fn the_centralized_filter_reaches_its_riccati_prediction() {
        reaches_its_riccati_prediction(DMatrix::from_row_slice(2, 2, &[1.05, 0.2, 0.0, 0.7]));
    }

    /// The same for an oscillating plant: the pair `|lambda| = 1.05` at 30 degrees, whose
    /// modal dynamics is a 2x2 block (the filter's cross terms).
    #[test]
    fn the_centralized_filter_of_a_complex_pair_reaches_its_riccati_prediction() {
        let (c, s) = (1.05 * 0.5, 1.05 * 3f64.sqrt() / 2.0);
        reaches_its_riccati_prediction(DMatrix::from_row_slice(2, 2, &[c, -s, s, c]));
    }

    fn reaches_its_riccati_prediction(a: DMatrix<f64>) {
        let c = vec![
            DMatrix::from_row_slice(1, 2, &[1.0, 0.0]),
            DMatrix::from_row_slice(1, 2, &[0.3, 1.0]),
            DMatrix::zeros(0, 2),
        ];
        let sys = System::new(a.clone(), c.clone(), DVector::from_vec(vec![1.0, -1.0])).unwrap();
        let modal = sys.modal().clone();
        let q = DMatrix::from_row_slice(2, 2, &[0.04, 0.01, 0.01, 0.02]);
        let noise = Noise::new(
            Covariance::new("q", q.clone()).unwrap(),
            vec![
                Covariance::scalar("r0", 1, 0.1).unwrap(),
                Covariance::scalar("r1", 1, 0.3).unwrap(),
                Covariance::scalar("r2", 0, 0.0).unwrap(),
            ],
            2,
            &[1, 1, 0],
        )
        .unwrap();
        let predicted = Centralized::new(&modal, &c, &noise, vec![0, 1])
            .unwrap()
            .predicted_mse();
        let (seeds, from, to) = (300u64, 100u64, 200u64);
        let mut per_seed = vec![Vec::new(); 2];
        for seed in 0..seeds {
            let mut f = Centralized::new(&modal, &c, &noise, vec![0, 1]).unwrap();
            let mut x = sys.x0().clone();
            let mut acc = [0.0; 2];
            for k in 0..to {
                let z = &modal.v * &x;
                if k >= from {
                    for j in 0..2 {
                        acc[j] += (f.zhat[j] - z[j]).powi(2);
                    }
                }
                let ys: Vec<DVector<f64>> = (0..3)
                    .map(|i| &c[i] * &x + noise.measurement_at(seed, i, k))
                    .collect();
                let views: Vec<&[f64]> = ys.iter().map(|v| v.as_slice()).collect();
                f.step(&views);
                x = &a * &x + noise.process_at(seed, k);
            }
            for j in 0..2 {
                per_seed[j].push(acc[j] / (to - from) as f64);
            }
        }
        let q_wrong = Noise::new(
            Covariance::new("q", q * 1.3).unwrap(),
            noise.measurement.clone(),
            2,
            &[1, 1, 0],
        )
        .unwrap();
        let wrong = Centralized::new(&modal, &c, &q_wrong, vec![0, 1])
            .unwrap()
            .predicted_mse();
        for j in 0..2 {
            let v = &per_seed[j];
            let mean = v.iter().sum::<f64>() / v.len() as f64;
            let var = v.iter().map(|s| (s - mean).powi(2)).sum::<f64>() / (v.len() - 1) as f64;
            let half = 4.0 * (var / v.len() as f64).sqrt();
            assert!(
                (mean - predicted[j]).abs() < half,
                "mode {j}: measured {mean} +- {half}, predicted {}",
                predicted[j]
            );
            assert!(
                (mean - wrong[j]).abs() > half,
                "mode {j}: the interval {mean} +- {half} cannot tell the wrong prediction {}",
                wrong[j]
            );
        }
    }
}
