//! Channel models: what each link does with each round's message.
//!
//! A decision is a pure function of `(seed, from, to, round)` ([`ChannelModel::decide`]),
//! so it does not depend on process scheduling. [`LinkChannel`] gives the same decisions
//! with a fast path for rounds asked in order.
//!
//! For the message sent on a link at round `k` the decision says whether it is dropped or
//! arrives `d` rounds later (`d = 0`: on time). The erasure-delay channel of Section VI-B is
//! defined from the receiver's side instead: with probability `e` the receiver gets, in
//! place of this round's message, the message of round `k - tau` (`tau` uniform in
//! `[1, T]`); that is a `replay`, and this round's message is then counted as dropped.

use crate::rng::{below, link_stream, KeyedHash, Purpose};
use std::fmt;

/// The time-varying graph of Assumption 2.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Schedule {
    /// Each link is up exactly once in every `T+1` consecutive rounds, at a phase drawn per
    /// link.
    Periodic { t: u64 },
    /// Each link is up with probability `up_probability` in each round, and in any case in
    /// one round (drawn) of every block of `floor((T+2)/2)` rounds, so that every window of
    /// `T+1` consecutive rounds holds an up round.
    Random { t: u64, up_probability: f64 },
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ChannelModel {
    Perfect,
    Schedule(Schedule),
    /// Bernoulli erasures, i.i.d. over links and rounds.
    Erasure {
        p: f64,
    },
    /// Every message arrives `tau` rounds late, `tau` uniform in `[0, T]`.
    Delay {
        t: u64,
    },
    /// Section VI-B, eq. (channel).
    ErasureDelay {
        e: f64,
        t: u64,
    },
}

/// The fate of the message sent on a link in a round.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fate {
    Dropped,
    /// Arrives this many rounds after it was sent.
    Arrives(u64),
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Decision {
    pub current: Fate,
    /// The receiver also gets (a copy of) the message sent this many rounds ago.
    pub replay: Option<u64>,
}

impl Decision {
    /// Whether the receiver gets this round's message in this round (what the receiver-side
    /// shim hands over as on time). Otherwise the link is *down* for the round: the message
    /// is dropped (erasure, schedule, the erased message of an erasure-delay round) or late
    /// (delay), and whatever else arrives is older.
    pub fn on_time(&self) -> bool {
        self.current == Fate::Arrives(0)
    }

    const ON_TIME: Decision = Decision {
        current: Fate::Arrives(0),
        replay: None,
    };
    const DROPPED: Decision = Decision {
        current: Fate::Dropped,
        replay: None,
    };
}

impl ChannelModel {
    pub fn name(&self) -> &'static str {
        match self {
            ChannelModel::Perfect => "perfect",
            ChannelModel::Schedule(Schedule::Periodic { .. }) => "schedule (periodic)",
            ChannelModel::Schedule(Schedule::Random { .. }) => "schedule (random)",
            ChannelModel::Erasure { .. } => "erasure",
            ChannelModel::Delay { .. } => "delay",
            ChannelModel::ErasureDelay { .. } => "erasure-delay",
        }
    }

    /// Checks the parameters; the message names the offending one.
    pub fn validate(&self) -> Result<(), String> {
        let prob = |name: &str, v: f64| {
            if (0.0..=1.0).contains(&v) {
                Ok(())
            } else {
                Err(format!("`{name}` must be a probability in [0, 1], got {v}"))
            }
        };
        match *self {
            ChannelModel::Perfect => Ok(()),
            ChannelModel::Schedule(Schedule::Periodic { .. }) => Ok(()),
            ChannelModel::Schedule(Schedule::Random { up_probability, .. }) => {
                prob("up_probability", up_probability)
            }
            ChannelModel::Erasure { p } => prob("p", p),
            ChannelModel::Delay { .. } => Ok(()),
            ChannelModel::ErasureDelay { e, t } => {
                prob("e", e)?;
                if t == 0 {
                    Err("`T` must be at least 1 for the erasure-delay channel".into())
                } else {
                    Ok(())
                }
            }
        }
    }

    /// The longest a message can be in flight or be replayed after it was sent: the
    /// history a driver must keep.
    pub fn max_delay(&self) -> u64 {
        match *self {
            ChannelModel::Delay { t } | ChannelModel::ErasureDelay { t, .. } => t,
            _ => 0,
        }
    }

    /// The channel's `T`, which the drivers' history grows with: a schedule's window, or the
    /// longest delay; 0 for the perfect and the erasure channel.
    pub fn history_rounds(&self) -> u64 {
        match *self {
            ChannelModel::Schedule(Schedule::Periodic { t })
            | ChannelModel::Schedule(Schedule::Random { t, .. }) => t,
            other => other.max_delay(),
        }
    }

    /// Whether the model keeps every link up at least once in every window of `T+1`
    /// rounds (Assumption 2), and with which `T`; `None` when it makes no such promise.
    pub fn window_guarantee(&self) -> Option<u64> {
        match *self {
            ChannelModel::Perfect => Some(0),
            ChannelModel::Schedule(Schedule::Periodic { t })
            | ChannelModel::Schedule(Schedule::Random { t, .. }) => Some(t),
            ChannelModel::Delay { t } => Some(t),
            ChannelModel::ErasureDelay { t, .. } => Some(t),
            ChannelModel::Erasure { p: 0.0 } => Some(0),
            ChannelModel::Erasure { .. } => None,
        }
    }

    /// The decision for the message sent on `from -> to` at `round`.
    pub fn decide(&self, seed: u64, from: usize, to: usize, round: u64) -> Decision {
        LinkChannel::new(*self, seed, from, to).decide(round)
    }

    /// The round at which the receiver first gets the message sent on `from -> to` at
    /// `round` ([`LinkChannel::first_arrival`]).
    pub fn first_arrival(&self, seed: u64, from: usize, to: usize, round: u64) -> Option<u64> {
        LinkChannel::new(*self, seed, from, to).first_arrival(round)
    }
}

impl fmt::Display for ChannelModel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            ChannelModel::Perfect => write!(f, "perfect"),
            ChannelModel::Schedule(Schedule::Periodic { t }) => {
                write!(f, "schedule periodic, T = {t}")
            }
            ChannelModel::Schedule(Schedule::Random { t, up_probability }) => {
                write!(
                    f,
                    "schedule random, T = {t}, up probability {up_probability}"
                )
            }
            ChannelModel::Erasure { p } => write!(f, "erasure, p = {p}"),
            ChannelModel::Delay { t } => write!(f, "delay, T = {t}"),
            ChannelModel::ErasureDelay { e, t } => write!(f, "erasure-delay, e = {e}, T = {t}"),
        }
    }
}

/// A link's decisions from the words of its streams, as pure functions: [`LinkChannel`]
/// takes its decisions with these, and so does the simulator's network-wide engine, which
/// keeps the streams of many links side by side.
pub(crate) mod words {
    use crate::rng::{below, unit, KeyedHash};

    /// Whether a coin of probability `p` falls (erased; the random schedule's up coin):
    /// `unit(word) < p`.
    #[inline(always)]
    pub(crate) fn erased(word: u64, p: f64) -> bool {
        unit(word) < p
    }

    /// The delay channel's lateness, `0..=t`.
    #[inline(always)]
    pub(crate) fn delay(word: u64, t: u64) -> u64 {
        below(word, t + 1)
    }

    /// The erasure-delay channel's replay age, `1..=t`.
    #[inline(always)]
    pub(crate) fn replay_age(word: u64, t: u64) -> u64 {
        1 + below(word, t)
    }

    /// The random schedule's block length, `ceil((t + 1) / 2)`: a link is up at least once
    /// in every block, so at least once in any `t + 1` consecutive rounds.
    #[inline(always)]
    pub(crate) fn block(t: u64) -> u64 {
        // `(t + 2) / 2`, which would overflow for the largest `t`.
        t / 2 + 1
    }

    /// The random schedule's guaranteed slot in block `index`, `0..block`.
    #[inline(always)]
    pub(crate) fn guaranteed_slot(blocks: &KeyedHash, index: u64, block: u64) -> u64 {
        below(blocks.at(index), block)
    }
}

/// One link's decisions, with cached random streams.
#[derive(Clone, Debug)]
pub struct LinkChannel {
    model: ChannelModel,
    /// Only the models that draw anything have streams (16 bytes, in place).
    streams: Option<Streams>,
    phase: u64,
    /// The random schedule's last block asked for: its first round and its guaranteed slot
    /// (rounds come in order, so the next round is mostly in it: no division).
    block_slot: Option<(u64, u64)>,
}

#[derive(Clone, Copy, Debug)]
struct Streams {
    rounds: KeyedHash,
    blocks: KeyedHash,
}

impl LinkChannel {
    pub fn new(model: ChannelModel, seed: u64, from: usize, to: usize) -> Self {
        let stream = link_stream(from, to);
        let (streams, phase) = match model {
            ChannelModel::Perfect => (None, 0),
            ChannelModel::Schedule(Schedule::Periodic { t }) => {
                let phase = below(
                    KeyedHash::new(seed, Purpose::Schedule, stream).at(u64::MAX),
                    t + 1,
                );
                (None, phase)
            }
            _ => (
                Some(Streams {
                    rounds: KeyedHash::new(seed, Purpose::Channel, stream),
                    blocks: KeyedHash::new(seed, Purpose::Schedule, stream),
                }),
                0,
            ),
        };
        Self {
            model,
            streams,
            phase,
            block_slot: None,
        }
    }

    /// The link's per-round stream and its random schedule's stream of guaranteed slots
    /// (`None` for the models that draw nothing): a driver that takes the decisions of many
    /// links at once computes them from these with the functions of [`words`], as this type does.
    pub(crate) fn streams(&self) -> Option<(KeyedHash, KeyedHash)> {
        self.streams.map(|s| (s.rounds, s.blocks))
    }

    /// The `i`-th word of this link's per-round stream (`i = 2 round + which`).
    fn draw(&mut self, i: u64) -> u64 {
        match &mut self.streams {
            Some(s) => s.rounds.at(i),
            None => 0,
        }
    }

    #[inline]
    pub fn decide(&mut self, round: u64) -> Decision {
        match self.model {
            ChannelModel::Perfect => Decision::ON_TIME,
            ChannelModel::Schedule(Schedule::Periodic { t }) => {
                if (round + self.phase).is_multiple_of(t + 1) {
                    Decision::ON_TIME
                } else {
                    Decision::DROPPED
                }
            }
            ChannelModel::Schedule(Schedule::Random { t, up_probability }) => {
                if self.random_up(round, t, up_probability) {
                    Decision::ON_TIME
                } else {
                    Decision::DROPPED
                }
            }
            ChannelModel::Erasure { p } => {
                if words::erased(self.draw(round), p) {
                    Decision::DROPPED
                } else {
                    Decision::ON_TIME
                }
            }
            ChannelModel::Delay { t } => Decision {
                current: Fate::Arrives(words::delay(self.draw(round), t)),
                replay: None,
            },
            ChannelModel::ErasureDelay { e, t } => {
                let (erased, age) = self.erasure_delay(round, e, t);
                if erased {
                    Decision {
                        current: Fate::Dropped,
                        replay: Some(age),
                    }
                } else {
                    Decision::ON_TIME
                }
            }
        }
    }
}

impl LinkChannel {
    /// Whether the random schedule's link is up at `round`: the block's guaranteed slot, or
    /// the round's coin. Both are computed (no branch on the coin: it is unpredictable).
    #[inline(always)]
    pub(crate) fn random_up(&mut self, round: u64, t: u64, up_probability: f64) -> bool {
        let block = words::block(t);
        let (start, slot) = match self.block_slot {
            Some((start, s)) if round >= start && round - start < block => (start, s),
            _ => {
                let index = round / block;
                let s = self
                    .streams
                    .map_or(0, |s| words::guaranteed_slot(&s.blocks, index, block));
                let start = index * block;
                self.block_slot = Some((start, s));
                (start, s)
            }
        };
        (round - start == slot) | words::erased(self.draw(round), up_probability)
    }

    /// The erasure-delay channel's two draws of `round`: whether the message is erased, and
    /// the age of the message replayed in its place (`1..=t`; meaningful when erased). Both
    /// are computed (no branch on the coin).
    #[inline(always)]
    pub(crate) fn erasure_delay(&mut self, round: u64, e: f64, t: u64) -> (bool, u64) {
        let w0 = self.draw(2 * round);
        let w1 = self.draw(2 * round + 1);
        (words::erased(w0, e), words::replay_age(w1, t))
    }

    /// Whether the erasure channel (probability `p`) delivers `round`'s message: `decide`'s
    /// test, negated literally (the same answer for every `p`).
    #[inline(always)]
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    pub(crate) fn erasure_on_time(&mut self, round: u64, p: f64) -> bool {
        !words::erased(self.draw(round), p)
    }

    /// `decide(round).on_time()`, without building the decision for the erasure channel and
    /// the schedules (the same tests: erased when `unit(draw) < p`; up as in `decide`).
    /// Always inlined: it is the simulator's innermost call on these channels.
    #[inline(always)]
    // The negation of `decide`'s test, literally: the same answer for every `p`.
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    pub(crate) fn on_time(&mut self, round: u64) -> bool {
        match self.model {
            ChannelModel::Erasure { p } => self.erasure_on_time(round, p),
            ChannelModel::Schedule(Schedule::Random { t, up_probability }) => {
                self.random_up(round, t, up_probability)
            }
            ChannelModel::Schedule(Schedule::Periodic { t }) => {
                (round + self.phase).is_multiple_of(t + 1)
            }
            _ => self.decide(round).on_time(),
        }
    }

    /// The round at which the receiver first gets the message sent at `round`, as the
    /// receiver-side shim applies the model: `round` when it is on time, `round + d` when
    /// it is `d` rounds late (delay), for an erasure-delay round whose message is erased the
    /// first later round `r <= round + T` that replays the message of `r - round` rounds ago,
    /// and `None` when it never arrives (dropped; or never replayed). Replays come from the
    /// sender's history, so this assumes the sender sends on the link every round (a
    /// silent round leaves nothing to replay). A pure function of `(seed, from, to, round)`.
    pub fn first_arrival(&mut self, round: u64) -> Option<u64> {
        let d = self.decide(round);
        match d.current {
            Fate::Arrives(late) => round.checked_add(late),
            Fate::Dropped => match self.model {
                ChannelModel::ErasureDelay { t, .. } => (1..=t).find_map(|age| {
                    let r = round.checked_add(age)?;
                    (self.decide(r).replay == Some(age)).then_some(r)
                }),
                _ => None,
            },
        }
    }
}

/// What one link did over a run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct LinkCounts {
    /// Messages the sender put on the link.
    pub sent: u64,
    /// Messages received in the round they were sent.
    pub on_time: u64,
    /// Receptions of a message older than the current round (late or replayed).
    pub delayed: u64,
    /// Messages the channel erased.
    pub dropped: u64,
    /// Messages still in flight when the run ended.
    pub in_flight: u64,
}

impl LinkCounts {
    /// All receptions.
    pub fn delivered(&self) -> u64 {
        self.on_time + self.delayed
    }
    /// Adds `o`, saturating: counts can come from other processes (a node's `Stats`), and
    /// two huge ones must not wrap.
    pub fn add(&mut self, o: &LinkCounts) {
        self.sent = self.sent.saturating_add(o.sent);
        self.on_time = self.on_time.saturating_add(o.on_time);
        self.delayed = self.delayed.saturating_add(o.delayed);
        self.dropped = self.dropped.saturating_add(o.dropped);
        self.in_flight = self.in_flight.saturating_add(o.in_flight);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_random_schedules_block_holds_for_every_t() {
        for t in [0, 1, 2, 3, 10, u64::MAX - 2, u64::MAX - 1, u64::MAX] {
            let block = words::block(t);
            // `ceil((t + 1) / 2)`, in u128 where it cannot overflow.
            assert_eq!(u128::from(block), (u128::from(t) + 2) / 2, "t = {t}");
        }
        // The largest `T`s decide (a block of 2^63 rounds) instead of dividing by zero.
        let model = ChannelModel::Schedule(Schedule::Random {
            t: u64::MAX - 1,
            up_probability: 0.5,
        });
        let mut c = LinkChannel::new(model, 1, 0, 1);
        for k in 0..10 {
            let _ = c.decide(k);
        }
    }

    #[test]
    fn link_counts_add_saturating() {
        let big = LinkCounts {
            sent: u64::MAX,
            on_time: u64::MAX,
            delayed: u64::MAX,
            dropped: u64::MAX,
            in_flight: u64::MAX,
        };
        let mut t = big;
        t.add(&big);
        assert_eq!(t, big);
    }

    #[test]
    fn decisions_are_pure_functions_of_seed_link_round() {
        for model in [
            ChannelModel::Erasure { p: 0.4 },
            ChannelModel::Delay { t: 3 },
            ChannelModel::ErasureDelay { e: 0.5, t: 4 },
            ChannelModel::Schedule(Schedule::Random {
                t: 5,
                up_probability: 0.2,
            }),
            ChannelModel::Schedule(Schedule::Periodic { t: 3 }),
        ] {
            let mut link = LinkChannel::new(model, 11, 2, 5);
            let seq: Vec<Decision> = (0..200).map(|k| link.decide(k)).collect();
            for k in [0u64, 7, 64, 133, 199] {
                assert_eq!(
                    model.decide(11, 2, 5, k),
                    seq[k as usize],
                    "{model} round {k}"
                );
            }
            let other: Vec<Decision> = (0..200).map(|k| model.decide(12, 2, 5, k)).collect();
            if !matches!(model, ChannelModel::Schedule(Schedule::Periodic { .. })) {
                assert_ne!(seq, other, "{model}: another seed, other decisions");
            }
        }
    }

    fn up(d: Decision) -> bool {
        d.current == Fate::Arrives(0)
    }

    #[test]
    fn schedules_keep_assumption_2() {
        for t in 0..8u64 {
            for model in [
                ChannelModel::Schedule(Schedule::Periodic { t }),
                ChannelModel::Schedule(Schedule::Random {
                    t,
                    up_probability: 0.0,
                }),
                ChannelModel::Schedule(Schedule::Random {
                    t,
                    up_probability: 0.3,
                }),
            ] {
                for link in 0..20 {
                    let mut ch = LinkChannel::new(model, 3, link, link + 1);
                    let ups: Vec<bool> = (0..300).map(|k| up(ch.decide(k))).collect();
                    for k in t as usize..300 {
                        assert!(
                            ups[k - t as usize..=k].iter().any(|&u| u),
                            "{model} link {link} window ending {k}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn periodic_is_up_exactly_once_per_period() {
        let mut ch = LinkChannel::new(ChannelModel::Schedule(Schedule::Periodic { t: 4 }), 1, 0, 1);
        let ups: Vec<bool> = (0..50).map(|k| up(ch.decide(k))).collect();
        for w in ups.chunks(5) {
            assert_eq!(w.iter().filter(|&&u| u).count(), 1);
        }
    }

    #[test]
    fn erasure_rate_and_delay_bounds() {
        let mut ch = LinkChannel::new(ChannelModel::Erasure { p: 0.3 }, 5, 0, 1);
        let drops = (0..20_000).filter(|&k| !up(ch.decide(k))).count() as f64 / 20_000.0;
        assert!((drops - 0.3).abs() < 0.02, "{drops}");
        let mut d = LinkChannel::new(ChannelModel::Delay { t: 3 }, 5, 0, 1);
        let mut seen = [false; 4];
        for k in 0..1000 {
            match d.decide(k).current {
                Fate::Arrives(x) => seen[x as usize] = true,
                Fate::Dropped => panic!("delay channel never drops"),
            }
        }
        assert!(seen.iter().all(|&s| s));
        let mut ed = LinkChannel::new(ChannelModel::ErasureDelay { e: 0.5, t: 2 }, 5, 0, 1);
        for k in 0..1000 {
            let dec = ed.decide(k);
            match dec.current {
                Fate::Dropped => assert!(matches!(dec.replay, Some(1..=2))),
                Fate::Arrives(0) => assert_eq!(dec.replay, None),
                other => panic!("unexpected {other:?}"),
            }
        }
    }
}
