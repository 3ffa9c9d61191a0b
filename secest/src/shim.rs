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

/// A message the link holds: sent at `round`, due at `arrives` (`NEVER`: not in flight; kept
/// only for an erasure-delay replay).
struct Held<P> {
    round: u64,
    arrives: u64,
    msg: P,
}

const NEVER: u64 = u64::MAX;

/// What a lossy link keeps besides its sender and counts.
struct Link<P> {
    channel: LinkChannel,
    /// The messages of the last `T + 1` rounds, at `round % (T + 1)`: late ones until they
    /// arrive, and (erasure-delay) every one for a replay. Empty when `T = 0`.
    held: Vec<Option<Held<P>>>,
    /// The delay channel with `T < 64`: `due[r % (T + 1)]` has bit `p` set when the message
    /// held at `p` arrives at round `r`, so a round finds its arrivals without testing every
    /// held message (a coin toss each, under random delays). Empty otherwise.
    due: Vec<u64>,
    counts: LinkCounts,
}

/// The channel as seen by one receiver.
///
/// Per in-link state is kept in parallel arrays, so that a round of the perfect channel
/// touches only the senders (and a counter per link that sent nothing: a large network's
/// shims do not fit in cache).
pub struct ReceiverShim<P> {
    /// The in-neighbours, ascending.
    from: Vec<usize>,
    /// The perfect channel: rounds in which each in-link sent nothing (its messages, all on
    /// time, are the rounds handed over less these). Empty otherwise.
    silent: Vec<u64>,
    /// Rounds handed over.
    rounds: u64,
    /// Per in-link decisions, counts and messages held; empty for the perfect channel.
    links: Vec<Link<P>>,
    keep_history: bool,
    /// Whether the model delivers messages late (else the held messages are only for
    /// replays).
    late_arrivals: bool,
    /// The last round handed over (late messages due after it are in flight).
    last: Option<u64>,
}

/// One reception: `(sender, send round, message)`.
pub type Delivery<P> = (usize, u64, P);

impl<P: Clone> ReceiverShim<P> {
    /// `in_neighbours` sorted ascending.
    pub fn new(model: ChannelModel, seed: u64, to: usize, in_neighbours: &[usize]) -> Self {
        let window = usize::try_from(model.max_delay())
            .unwrap_or(usize::MAX)
            .saturating_add(1);
        let (silent, links) = if model == ChannelModel::Perfect {
            (vec![0; in_neighbours.len()], Vec::new())
        } else {
            let links = in_neighbours
                .iter()
                .map(|&from| Link {
                    channel: LinkChannel::new(model, seed, from, to),
                    held: if window > 1 {
                        (0..window).map(|_| None).collect()
                    } else {
                        Vec::new()
                    },
                    due: if matches!(model, ChannelModel::Delay { .. })
                        && (2..=64).contains(&window)
                    {
                        vec![0; window]
                    } else {
                        Vec::new()
                    },
                    counts: LinkCounts::default(),
                })
                .collect();
            (Vec::new(), links)
        };
        Self {
            from: in_neighbours.to_vec(),
            silent,
            rounds: 0,
            links,
            keep_history: matches!(model, ChannelModel::ErasureDelay { .. }),
            late_arrivals: !matches!(
                model,
                ChannelModel::Perfect | ChannelModel::ErasureDelay { .. }
            ) && model.max_delay() > 0,
            last: None,
        }
    }

    /// The in-neighbours, in the order `round` asks about them.
    pub fn senders(&self) -> impl Iterator<Item = usize> + '_ {
        self.from.iter().copied()
    }

    /// Round `k`: `sent(i)` is what the `i`-th in-neighbour sent this round (`None`: nothing).
    /// Appends to `out` what arrives at `k`, ordered by (sender, send round). Rounds are
    /// handed over in order, one after the other.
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
        self.last = Some(k);
        self.rounds += 1;
        if self.links.is_empty() {
            // The perfect channel: every message arrives on time; nothing to decide, hold or
            // replay, and nothing to count but silence.
            for (idx, (&from, silent)) in self.from.iter().zip(&mut self.silent).enumerate() {
                match sent(idx) {
                    Some(m) => deliver(from, k, m),
                    None => *silent += 1,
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
        let (keep_history, late_arrivals) = (self.keep_history, self.late_arrivals);
        // Every link holds the same window: `k % w` once per round, not per held message.
        let w = self.links.first().map_or(0, |l| l.held.len()) as u64;
        let here = if w > 1 { k % w } else { 0 };
        for (idx, (link, &from)) in self.links.iter_mut().zip(&self.from).enumerate() {
            let msg = sent(idx);
            let d = link.channel.decide(k);
            let counts = &mut link.counts;
            // A replay alone (erasure-delay, which delivers nothing late): one look-up.
            if !late_arrivals {
                if let Some(age) = d.replay.filter(|&a| a >= 1 && a < w && a <= k) {
                    let at = (if here >= age {
                        here - age
                    } else {
                        here + w - age
                    }) as usize;
                    if let Some(h) = link.held[at].as_ref().filter(|h| h.round == k - age) {
                        counts.delayed += 1;
                        deliver(from, k - age, h.msg.clone());
                    }
                }
            } else if !link.due.is_empty() {
                // The delay channel: this round's arrivals from the bit mask, oldest first.
                // Bit `p` is the message held at `p`; rotated so that bit 0 is the oldest
                // (sent `w - 1` rounds ago, at `here + 1`).
                let mask = std::mem::take(&mut link.due[here as usize]);
                let up = here + 1;
                let low = if w == 64 { u64::MAX } else { (1u64 << w) - 1 };
                let mut rot = (mask.checked_shr(up as u32).unwrap_or(0)
                    | mask.checked_shl((w - up) as u32).unwrap_or(0))
                    & low;
                while rot != 0 {
                    let r = u64::from(rot.trailing_zeros());
                    rot &= rot - 1;
                    let age = w - 1 - r;
                    let Some(s) = k.checked_sub(age) else {
                        continue;
                    };
                    let at = ((r + up) % w) as usize;
                    let due_now = link.held[at]
                        .as_ref()
                        .is_some_and(|h| h.round == s && h.arrives == k);
                    if due_now {
                        if let Some(h) = link.held[at].take() {
                            counts.delayed += 1;
                            deliver(from, s, h.msg);
                        }
                    }
                }
            } else {
                // Late arrivals due now (and a replay, were there a model with both), oldest
                // first: ordered by send round, all before this round's message.
                for age in (1..w).rev() {
                    let Some(s) = k.checked_sub(age) else {
                        continue;
                    };
                    // `s % w`, as `age < w`.
                    let at = (if here >= age {
                        here - age
                    } else {
                        here + w - age
                    }) as usize;
                    let Some(held) = link.held[at].as_ref().filter(|h| h.round == s) else {
                        continue;
                    };
                    let replay = d.replay == Some(age);
                    if held.arrives == k {
                        counts.delayed += 1;
                        let m = if keep_history || replay {
                            held.msg.clone()
                        } else {
                            match link.held[at].take() {
                                Some(h) => h.msg,
                                None => continue,
                            }
                        };
                        deliver(from, s, m);
                        if !replay {
                            continue;
                        }
                    }
                    if replay {
                        if let Some(h) = &link.held[at] {
                            counts.delayed += 1;
                            deliver(from, s, h.msg.clone());
                        }
                    }
                }
            }
            let at = here as usize;
            match msg {
                Some(m) => {
                    counts.sent += 1;
                    let keep = |arrives: u64, msg: P| {
                        Some(Held {
                            round: k,
                            arrives,
                            msg,
                        })
                    };
                    match d.current {
                        Fate::Dropped => {
                            counts.dropped += 1;
                            if keep_history {
                                link.held[at] = keep(NEVER, m);
                            }
                        }
                        Fate::Arrives(0) => {
                            counts.on_time += 1;
                            if keep_history {
                                link.held[at] = keep(NEVER, m.clone());
                            }
                            deliver(from, k, m);
                        }
                        Fate::Arrives(late) => match link.held.get_mut(at) {
                            Some(slot) => {
                                *slot = keep(k.saturating_add(late), m);
                                if late < w {
                                    // The arrival's slot, `(k + late) % w`.
                                    let a = here + late;
                                    let a = if a >= w { a - w } else { a };
                                    if let Some(d) = link.due.get_mut(a as usize) {
                                        *d |= 1 << here;
                                    }
                                }
                            }
                            // A model whose delays exceed its `max_delay`: none does.
                            None => counts.dropped += 1,
                        },
                    }
                }
                // A silent round leaves nothing to replay.
                None => {
                    if let Some(slot) = link.held.get_mut(at) {
                        *slot = None;
                    }
                }
            }
        }
    }

    /// Per in-link counts so far, `(from, counts)`, with the messages still in flight.
    pub fn counts(&self) -> Vec<(usize, LinkCounts)> {
        let last = self.last;
        self.from
            .iter()
            .enumerate()
            .map(|(i, &from)| {
                let c = match self.links.get(i) {
                    Some(l) => {
                        let mut c = l.counts;
                        c.in_flight = l
                            .held
                            .iter()
                            .flatten()
                            .filter(|h| h.arrives != NEVER && last.is_none_or(|r| h.arrives > r))
                            .count() as u64;
                        c
                    }
                    None => {
                        let silent = self.silent.get(i).copied().unwrap_or(0);
                        let sent = self.rounds.saturating_sub(silent);
                        LinkCounts {
                            sent,
                            on_time: sent,
                            ..LinkCounts::default()
                        }
                    }
                };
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

    /// Both ways of finding a round's late arrivals (the bit mask for `T < 64`, the scan of
    /// the window above) deliver every message at the round `decide` says, in send order.
    #[test]
    fn delay_holds_messages_until_their_round_and_keeps_order() {
        for t in [1, 3, 62, 63, 64, 100] {
            let model = ChannelModel::Delay { t };
            let mut shim = ReceiverShim::new(model, 4, 1, &[0]);
            let rounds = 3 * t + 40;
            let mut got = Vec::new();
            for k in 0..rounds {
                let mut out = Vec::new();
                shim.round(k, |_| Some(k), &mut out);
                for w in out.windows(2) {
                    assert!(w[0].1 < w[1].1, "T = {t}: ordered by send round");
                }
                for (_, s, m) in out {
                    assert_eq!(s, m);
                    let dec = model.decide(4, 0, 1, s);
                    assert_eq!(
                        dec.current,
                        Fate::Arrives(k - s),
                        "T = {t}: arrives as decide() says"
                    );
                    got.push(s);
                }
            }
            // Every message sent early enough has arrived, exactly once.
            got.sort_unstable();
            let due: Vec<u64> = (0..rounds)
                .filter(|&s| match model.decide(4, 0, 1, s).current {
                    Fate::Arrives(d) => s + d < rounds,
                    Fate::Dropped => false,
                })
                .collect();
            assert_eq!(got, due, "T = {t}");
            let c = shim.counts()[0].1;
            assert_eq!(c.sent, rounds);
            assert_eq!(c.delivered() + c.in_flight, rounds, "T = {t}");
            assert!(c.in_flight <= t);
        }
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
