//! The delay bound a run's real network actually gave one in-link, for Theorem 1 in deadline
//! timing.
//!
//! Theorem 1 (and Corollary 1) need one fact of the channel: at every round `k >= T`, the
//! freshest value a regular node holds from each regular in-neighbour is at most `T` rounds
//! old. The scenario's channel model promises some `T`; in deadline timing the network comes
//! before it (frames late by up to the late window, or lost), so what the run had is measured
//! here: per in-link, the age of the freshest value delivered to the node's memory (after
//! the network and the modelled channel), every round it closes, and at the end the smallest
//! `T` with every age from round `T` on at most `T`.

/// The most suffix maxima kept per link; past it the two oldest are merged, which can only
/// make [`AgeWindow::window`] larger (never a bound the run did not have).
const MOST: usize = 1024;

/// Per in-link: the freshest stamp delivered so far and the ages of the rounds closed, kept
/// as their suffix maxima (rounds increasing, ages strictly decreasing: what every later
/// round's age bound needs, in at most as many entries as there are distinct ages).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct AgeWindow {
    /// The freshest stamp delivered plus one (0: nothing yet).
    freshest1: u64,
    /// `(round, age)`: for every round closed, the largest age from that round on is the age
    /// of the first entry at or after it.
    maxima: Vec<(u64, u64)>,
}

impl AgeWindow {
    /// A value stamped `stamp` was delivered (the memory keeps the freshest of what it is
    /// given, as this does).
    pub fn delivered(&mut self, stamp: u64) {
        self.freshest1 = self.freshest1.max(stamp.saturating_add(1));
    }

    /// Round `k` closed, after its deliveries: its age is `k - freshest stamp`, or `k + 1`
    /// before anything came (so that a bound `T` must be past it: no value at all is older
    /// than any `T <= k`).
    pub fn closed(&mut self, k: u64) {
        let age = k.saturating_add(1).saturating_sub(self.freshest1);
        while self.maxima.last().is_some_and(|&(_, a)| a <= age) {
            self.maxima.pop();
        }
        self.maxima.push((k, age));
        if self.maxima.len() > MOST {
            // (k0, a0), (k1, a1) -> (k1, a0): every round up to k1 keeps a bound >= its own.
            let a0 = self.maxima[0].1;
            self.maxima.remove(0);
            self.maxima[0].1 = a0;
        }
    }

    /// The smallest `T` such that every round `k >= T` closed so far had an age of at most
    /// `T` (one past the last round closed when no smaller one does: no round is left to
    /// compare; 0 when no round closed).
    pub fn window(&self) -> u64 {
        let mut after = 0u64; // the first round the current entry's age is the maximum of
        for &(k, a) in &self.maxima {
            // For T in [after, k], the largest age from T on is a.
            let t = after.max(a);
            if t <= k {
                return t;
            }
            after = k.saturating_add(1);
        }
        after
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// SplitMix64: a seeded stream for the random runs.
    struct Mix(u64);
    impl Mix {
        fn next(&mut self) -> u64 {
            self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            z ^ (z >> 31)
        }
        /// Uniform in `0..n`.
        fn below(&mut self, n: u64) -> u64 {
            self.next() % n
        }
    }

    /// The definition, by brute force over the ages of every round.
    fn oracle(ages: &[u64]) -> u64 {
        (0..=ages.len() as u64)
            .find(|&t| ages.iter().skip(t as usize).all(|&a| a <= t))
            .unwrap_or(ages.len() as u64)
    }

    /// Deliveries per round (stamps up to the round) and the ages they give.
    fn replay(deliveries: &[Vec<u64>]) -> (AgeWindow, Vec<u64>) {
        let mut w = AgeWindow::default();
        let mut fresh1 = 0u64;
        let mut ages = Vec::new();
        for (k, ds) in deliveries.iter().enumerate() {
            for &s in ds {
                w.delivered(s);
                fresh1 = fresh1.max(s + 1);
            }
            w.closed(k as u64);
            ages.push(k as u64 + 1 - fresh1);
        }
        (w, ages)
    }

    #[test]
    fn the_window_is_the_smallest_bound_of_every_later_age() {
        // On time every round: age 0 from round 0.
        let (w, _) = replay(&[vec![0], vec![1], vec![2]]);
        assert_eq!(w.window(), 0);
        // Two rounds late throughout: nothing at rounds 0 and 1 (ages 1, 2), then age 2.
        let (w, ages) = replay(&[vec![], vec![], vec![0], vec![1], vec![2], vec![3]]);
        assert_eq!(ages, [1, 2, 2, 2, 2, 2]);
        assert_eq!(w.window(), 2);
        // One outage of 5 rounds late in the run: its largest age decides.
        let (w, ages) = replay(&[
            vec![0],
            vec![1],
            vec![2],
            vec![],
            vec![],
            vec![],
            vec![],
            vec![],
            vec![8],
            vec![9],
            vec![10],
            vec![11],
            vec![12],
            vec![13],
        ]);
        assert_eq!(ages[7], 5);
        assert_eq!(w.window(), 5);
        // An outage early in the run is forgotten once T is past it.
        let (w, _) = replay(&[vec![], vec![], vec![], vec![3], vec![4], vec![5]]);
        assert_eq!(w.window(), 3);
        // A link silent at the end: no bound short of the run's end.
        let (w, _) = replay(&[vec![0], vec![1], vec![], vec![], vec![]]);
        assert_eq!(w.window(), 3);
        assert_eq!(AgeWindow::default().window(), 0);
    }

    #[test]
    fn the_window_agrees_with_its_definition_on_random_runs() {
        let mut rng = Mix(7);
        for case in 0..2000 {
            let rounds = 1 + rng.below(80) as usize;
            let loss = rng.below(100);
            let most_late = rng.below(8);
            let mut ds: Vec<Vec<u64>> = vec![Vec::new(); rounds];
            for s in 0..rounds as u64 {
                if rng.below(100) < loss {
                    continue;
                }
                let at = s + rng.below(most_late + 1);
                if let Some(d) = ds.get_mut(at as usize) {
                    d.push(s);
                }
            }
            let (w, ages) = replay(&ds);
            assert_eq!(w.window(), oracle(&ages), "case {case}: {ages:?}");
            // Strictly decreasing ages: suffix maxima only.
            assert!(w
                .maxima
                .windows(2)
                .all(|p| p[0].1 > p[1].1 && p[0].0 < p[1].0));
        }
    }

    #[test]
    fn past_its_capacity_the_window_only_grows() {
        // Ages 1..=n, then n, n - 1, .., 1: each of the second run a suffix maximum.
        let n = MOST as u64 + 100;
        let mut w = AgeWindow::default();
        let mut ages = Vec::new();
        // Nothing for n rounds (ages 1..=n), then stamps 2 apart: ages fall by one a round.
        for k in 0..n {
            w.closed(k);
            ages.push(k + 1);
        }
        for k in n..2 * n {
            let s = 2 * (k - n);
            w.delivered(s);
            w.closed(k);
            ages.push(k - s);
        }
        assert!(w.maxima.len() <= MOST);
        assert!(
            w.window() >= oracle(&ages),
            "{} < {}",
            w.window(),
            oracle(&ages)
        );
    }
}
