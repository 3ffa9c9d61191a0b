//! The receiver side of the lossy channel: one implementation for every driver.
//!
//! A node's [`ReceiverShim`] holds one [`LinkChannel`] per in-link and applies the channel
//! model to what each in-neighbour sent in a round: it drops, delays (holding the message
//! until its arrival round) or replays (erasure-delay) exactly as
//! [`ChannelModel::decide`](crate::channel::ChannelModel::decide) says for
//! `(seed, from, to, round)`, and counts what it did. The in-process simulator and the
//! `node` process both feed it, so the channel cannot differ between them.
//!
//! Memory is bounded: a link holds at most `T + 1` rounds of history and of messages in
//! flight.

use crate::channel::{ChannelModel, Fate, LinkChannel, LinkCounts};
use std::collections::VecDeque;

/// What a lossy link keeps besides its sender and counts.
struct Link<P> {
    channel: LinkChannel,
    /// The last `T + 1` messages sent on the link, for erasure-delay replays.
    history: VecDeque<(u64, P)>,
    /// Late messages: `(arrival round, send round, message)`.
    in_flight: Vec<(u64, u64, P)>,
}

/// The channel as seen by one receiver.
///
/// Per in-link state is kept in parallel arrays, so that a round of the perfect channel
/// touches only the senders and the counts (a large network's shims do not fit in cache).
pub struct ReceiverShim<P> {
    /// The in-neighbours, ascending.
    from: Vec<usize>,
    counts: Vec<LinkCounts>,
    /// Per in-link decisions and messages held; empty for the perfect channel.
    links: Vec<Link<P>>,
    max_delay: u64,
    keep_history: bool,
    scratch: Vec<(u64, P)>,
}

/// One reception: `(sender, send round, message)`.
pub type Delivery<P> = (usize, u64, P);

impl<P: Clone> ReceiverShim<P> {
    /// `in_neighbours` sorted ascending.
    pub fn new(model: ChannelModel, seed: u64, to: usize, in_neighbours: &[usize]) -> Self {
        let links = if model == ChannelModel::Perfect {
            Vec::new()
        } else {
            in_neighbours
                .iter()
                .map(|&from| Link {
                    channel: LinkChannel::new(model, seed, from, to),
                    history: VecDeque::new(),
                    in_flight: Vec::new(),
                })
                .collect()
        };
        Self {
            from: in_neighbours.to_vec(),
            counts: vec![LinkCounts::default(); in_neighbours.len()],
            links,
            max_delay: model.max_delay(),
            keep_history: matches!(model, ChannelModel::ErasureDelay { .. }),
            scratch: Vec::new(),
        }
    }

    /// The in-neighbours, in the order `round` asks about them.
    pub fn senders(&self) -> impl Iterator<Item = usize> + '_ {
        self.from.iter().copied()
    }

    /// Round `k`: `sent(i)` is what the `i`-th in-neighbour sent this round (`None`: nothing).
    /// Appends to `out` what arrives at `k`, ordered by (sender, send round).
    pub fn round(
        &mut self,
        k: u64,
        sent: impl FnMut(usize) -> Option<P>,
        out: &mut Vec<Delivery<P>>,
    ) {
        self.round_each(k, sent, |from, s, m| out.push((from, s, m)));
    }

    /// [`ReceiverShim::round`], handing each reception `(sender, send round, message)` to
    /// `deliver` in the same order instead of collecting them.
    #[inline]
    pub fn round_each(
        &mut self,
        k: u64,
        mut sent: impl FnMut(usize) -> Option<P>,
        mut deliver: impl FnMut(usize, u64, P),
    ) {
        if self.links.is_empty() {
            // The perfect channel: every message arrives on time; nothing to decide, hold or
            // replay.
            for (idx, (&from, counts)) in self.from.iter().zip(&mut self.counts).enumerate() {
                if let Some(m) = sent(idx) {
                    counts.sent += 1;
                    counts.on_time += 1;
                    deliver(from, k, m);
                }
            }
        } else {
            self.round_lossy(k, &mut sent, &mut deliver);
        }
    }

    /// [`ReceiverShim::round_each`] for every channel but the perfect one.
    fn round_lossy(
        &mut self,
        k: u64,
        sent: &mut impl FnMut(usize) -> Option<P>,
        deliver: &mut impl FnMut(usize, u64, P),
    ) {
        let links = self.links.iter_mut().zip(&mut self.counts).zip(&self.from);
        for (idx, ((link, counts), &from)) in links.enumerate() {
            let msg = sent(idx);
            let d = link.channel.decide(k);
            // A replay (erasure-delay): the message of `age` rounds ago, from the history.
            let replay = d.replay.filter(|&age| age <= k).and_then(|age| {
                let s = k - age;
                link.history
                    .iter()
                    .find(|(r, _)| *r == s)
                    .map(|(_, m)| (s, m.clone()))
            });
            // Late arrivals due now. `in_flight` is in send order (one push per round, removals
            // keep the order), so they come out ordered by send round, all before this round's.
            if !link.in_flight.is_empty() {
                if replay.is_none() {
                    for (_, s, m) in link.in_flight.extract_if(.., |e| e.0 == k) {
                        counts.delayed += 1;
                        deliver(from, s, m);
                    }
                } else {
                    // Both (no channel model does this today): merge them by send round.
                    self.scratch.clear();
                    self.scratch.extend(
                        link.in_flight
                            .extract_if(.., |e| e.0 == k)
                            .map(|(_, s, m)| (s, m)),
                    );
                    self.scratch.extend(replay);
                    self.scratch.sort_by_key(|(s, _)| *s);
                    for (s, m) in self.scratch.drain(..) {
                        counts.delayed += 1;
                        deliver(from, s, m);
                    }
                }
            } else if let Some((s, m)) = replay {
                counts.delayed += 1;
                deliver(from, s, m);
            }
            if let Some(m) = msg {
                counts.sent += 1;
                if self.keep_history {
                    link.history.push_back((k, m.clone()));
                    while link.history.len() as u64 > self.max_delay + 1 {
                        link.history.pop_front();
                    }
                }
                match d.current {
                    Fate::Dropped => counts.dropped += 1,
                    Fate::Arrives(0) => {
                        counts.on_time += 1;
                        deliver(from, k, m);
                    }
                    Fate::Arrives(late) => link.in_flight.push((k + late, k, m)),
                }
            } else if self.keep_history {
                // Keep the history aligned to rounds: a silent round leaves nothing to replay.
                while link
                    .history
                    .front()
                    .is_some_and(|(r, _)| r + self.max_delay < k)
                {
                    link.history.pop_front();
                }
            }
        }
    }

    /// Per in-link counts so far, `(from, counts)`, with the messages still in flight.
    pub fn counts(&self) -> Vec<(usize, LinkCounts)> {
        self.from
            .iter()
            .zip(&self.counts)
            .enumerate()
            .map(|(i, (&from, c))| {
                let mut c = *c;
                c.in_flight = self.links.get(i).map_or(0, |l| l.in_flight.len() as u64);
                (from, c)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn perfect_delivers_everything_on_time() {
        let mut shim = ReceiverShim::new(ChannelModel::Perfect, 1, 9, &[2, 5]);
        let mut out = Vec::new();
        shim.round(0, |i| Some(i * 10), &mut out);
        assert_eq!(out, vec![(2, 0, 0), (5, 0, 10)]);
        let c = shim.counts();
        assert_eq!(c[0].1.on_time, 1);
    }

    #[test]
    fn delay_holds_messages_until_their_round_and_keeps_order() {
        let model = ChannelModel::Delay { t: 3 };
        let mut shim = ReceiverShim::new(model, 4, 1, &[0]);
        let mut got = Vec::new();
        for k in 0..40 {
            let mut out = Vec::new();
            shim.round(k, |_| Some(k), &mut out);
            for w in out.windows(2) {
                assert!(w[0].1 < w[1].1, "ordered by send round");
            }
            for (_, s, m) in out {
                assert_eq!(s, m);
                let dec = model.decide(4, 0, 1, s);
                assert_eq!(
                    dec.current,
                    Fate::Arrives(k - s),
                    "arrives as decide() says"
                );
                got.push(s);
            }
        }
        let c = shim.counts()[0].1;
        assert_eq!(c.sent, 40);
        assert_eq!(c.delivered() + c.in_flight, 40);
        assert!(c.in_flight <= 3);
    }

    /// What an adversary computes from the model (`Decision::on_time`, `first_arrival`) is
    /// what the shim does, for every channel model.
    #[test]
    fn on_time_and_first_arrival_match_the_shim() {
        use crate::channel::Schedule;
        let rounds = 400u64;
        for model in [
            ChannelModel::Perfect,
            ChannelModel::Schedule(Schedule::Periodic { t: 3 }),
            ChannelModel::Schedule(Schedule::Random {
                t: 3,
                up_probability: 0.4,
            }),
            ChannelModel::Erasure { p: 0.3 },
            ChannelModel::Delay { t: 3 },
            ChannelModel::ErasureDelay { e: 0.5, t: 3 },
        ] {
            let (seed, from, to) = (6, 2, 7);
            let mut shim = ReceiverShim::new(model, seed, to, &[from]);
            let mut first: Vec<Option<u64>> = vec![None; rounds as usize];
            let (mut downs, mut late) = (0, 0);
            for k in 0..rounds {
                let mut out = Vec::new();
                shim.round(k, |_| Some(k), &mut out);
                let on_time = out.iter().any(|&(_, s, _)| s == k);
                assert_eq!(
                    model.decide(seed, from, to, k).on_time(),
                    on_time,
                    "{model} round {k}"
                );
                downs += u64::from(!on_time);
                for (_, s, _) in out {
                    let f = &mut first[s as usize];
                    if f.is_none() {
                        *f = Some(k);
                        late += u64::from(k > s);
                    }
                }
            }
            let t = model.max_delay();
            for s in 0..rounds - t {
                assert_eq!(
                    model.first_arrival(seed, from, to, s),
                    first[s as usize],
                    "{model}: message of round {s}"
                );
            }
            if model != ChannelModel::Perfect {
                assert!(downs > 0, "{model} has down rounds");
            }
            if t > 0 {
                assert!(late > 0, "{model} delivers some messages late");
            }
        }
    }

    #[test]
    fn erasure_delay_replays_an_old_message() {
        let model = ChannelModel::ErasureDelay { e: 0.5, t: 2 };
        let mut shim = ReceiverShim::new(model, 8, 1, &[0]);
        for k in 0..60 {
            let mut out = Vec::new();
            shim.round(k, |_| Some(k), &mut out);
            let d = model.decide(8, 0, 1, k);
            match d.current {
                Fate::Arrives(0) => assert_eq!(out, vec![(0, k, k)]),
                _ => {
                    let age = d.replay.unwrap();
                    if age <= k {
                        assert_eq!(out, vec![(0, k - age, k - age)]);
                    } else {
                        assert!(out.is_empty());
                    }
                }
            }
        }
    }
}
