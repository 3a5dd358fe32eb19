//! How far back a recurrent actor remembers while it flies.
//!
//! Training replays windows of `burn_in + window` steps that start from a
//! zero LSTM state, so an actor only ever learns from states built from a
//! few dozen steps; a state carried through a 300-step mission is one it
//! never saw (docs/learning.md, "Memory horizon"). With a horizon of M
//! steps, [`Memory`] keeps two states of every sequence, cleared M/2
//! steps apart, and acts on the older one: every action then rests on the
//! last M/2 to M steps of history (all of it, early in a mission), as the
//! windows in training did. Without a horizon it carries one state for the
//! whole episode, as before.

use candle_core::{Device, Tensor};

use super::net::{Actor, ActorOut, LstmState};

/// The recurrent state of `n` sequences flown side by side (one per
/// training worker, or one for a [`Policy`](super::Policy)).
#[derive(Debug, Clone)]
pub struct Memory {
    horizon: Option<usize>,
    state: Option<LstmState>,
    /// Steps flown in each sequence's episode.
    ages: Vec<usize>,
}

/// The smallest horizon: two states cleared a step apart.
pub const MIN_HORIZON: usize = 2;

/// A horizon needs a recurrent network and at least [`MIN_HORIZON`]
/// steps; the message says which is wrong (the caller names the field).
pub fn check_horizon(steps: Option<usize>, recurrent: bool) -> Result<(), String> {
    match steps {
        Some(m) if !recurrent => Err(format!(
            "{m} steps given, but the network has no recurrent state to bound"
        )),
        Some(m) if m < MIN_HORIZON => {
            Err(format!("{m} steps: a horizon needs at least {MIN_HORIZON}"))
        }
        _ => Ok(()),
    }
}

impl Memory {
    /// Carries the state for the whole episode (`None`) or for at most
    /// `horizon` steps (at least [`MIN_HORIZON`]).
    pub fn new(horizon: Option<usize>) -> Self {
        debug_assert!(horizon.is_none_or(|m| m >= MIN_HORIZON));
        Memory {
            horizon,
            state: None,
            ages: Vec::new(),
        }
    }

    /// The horizon in steps, if any.
    pub fn horizon(&self) -> Option<usize> {
        self.horizon
    }

    /// Forgets every sequence.
    pub fn clear(&mut self) {
        self.state = None;
        self.ages.clear();
    }

    /// One actor step for the `n` rows of `x` (`[n, input_dim]`); row `i`
    /// starts an episode when `fresh[i]`. The output's rows are the
    /// sequences' (its `state` is None: the state stays here).
    pub fn step(
        &mut self,
        actor: &Actor,
        x: &Tensor,
        fresh: &[bool],
    ) -> candle_core::Result<ActorOut> {
        let n = fresh.len();
        if self.ages.len() != n {
            self.clear();
            self.ages = vec![0; n];
        }
        for (age, &f) in self.ages.iter_mut().zip(fresh) {
            if f {
                *age = 0;
            }
        }
        let out = match self.horizon {
            None => self.step_whole(actor, x)?,
            Some(m) => self.step_twin(actor, x, m)?,
        };
        for age in &mut self.ages {
            *age += 1;
        }
        Ok(out)
    }

    /// One state per sequence, zeroed where an episode starts.
    fn step_whole(&mut self, actor: &Actor, x: &Tensor) -> candle_core::Result<ActorOut> {
        let keep: Vec<f32> = self.ages.iter().map(|&a| kept(a)).collect();
        let state = self.state.take().map(|s| cleared(s, keep)).transpose()?;
        let mut out = actor.step(x, state)?;
        self.state = out.state.take().as_ref().map(LstmState::detach);
        Ok(out)
    }

    /// Two states per sequence (rows `i` and `n + i`), cleared at ages
    /// 0, M, 2M, .. and M/2, 3M/2, ..; the action is the older one's.
    fn step_twin(&mut self, actor: &Actor, x: &Tensor, m: usize) -> candle_core::Result<ActorOut> {
        let n = self.ages.len();
        let half = m / 2;
        let since_a = |age: usize| age % m;
        let since_b = |age: usize| if age < half { age } else { (age - half) % m };
        let keep: Vec<f32> = (self.ages.iter().map(|&a| kept(since_a(a))))
            .chain(self.ages.iter().map(|&a| kept(since_b(a))))
            .collect();
        let state = self.state.take().map(|s| cleared(s, keep)).transpose()?;
        let mut out = actor.step(&Tensor::cat(&[x, x], 0)?, state)?;
        self.state = out.state.take().as_ref().map(LstmState::detach);
        let rows: Vec<u32> = (0..n)
            .map(|i| {
                let a = self.ages[i];
                (if since_a(a) >= since_b(a) { i } else { n + i }) as u32
            })
            .collect();
        let rows = Tensor::from_vec(rows, n, &Device::Cpu)?;
        Ok(ActorOut {
            mu: out.mu.index_select(&rows, 0)?,
            log_std: out.log_std.index_select(&rows, 0)?,
            state: None,
        })
    }
}

/// The multiplier of a state `since` steps after its last clearing: 0
/// where it starts now.
fn kept(since: usize) -> f32 {
    if since == 0 {
        0.0
    } else {
        1.0
    }
}

/// The state with the rows where `keep` is 0 zeroed.
fn cleared(s: LstmState, keep: Vec<f32>) -> candle_core::Result<LstmState> {
    if keep.iter().all(|&k| k == 1.0) {
        return Ok(s);
    }
    let rows = keep.len();
    let k = Tensor::from_vec(keep, (rows, 1), s.h.device())?;
    Ok(LstmState {
        h: s.h.broadcast_mul(&k)?,
        c: s.c.broadcast_mul(&k)?,
    })
}

#[cfg(test)]
mod tests {
    use candle_core::{DType, Device, Tensor};
    use candle_nn::{VarBuilder, VarMap};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::policy::net::NetConfig;

    /// A small recurrent actor with every weight drawn from seed 3 (large
    /// enough that the LSTM remembers for dozens of steps).
    fn actor() -> Actor {
        let map = VarMap::new();
        let net = NetConfig::preset("small", true).unwrap();
        let actor = Actor::new(
            VarBuilder::from_varmap(&map, DType::F32, &Device::Cpu),
            &net,
        )
        .unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut vars: Vec<_> = map.data().lock().unwrap().clone().into_iter().collect();
        vars.sort_by(|a, b| a.0.cmp(&b.0));
        for (_, v) in vars {
            let n = v.elem_count();
            let w: Vec<f32> = (0..n).map(|_| rng.random_range(-0.4..0.4)).collect();
            v.set(&Tensor::from_vec(w, v.dims(), &Device::Cpu).unwrap())
                .unwrap();
        }
        actor
    }

    /// `steps` random inputs, `[steps, input_dim]`.
    fn inputs(actor: &Actor, steps: usize, seed: u64) -> Vec<Tensor> {
        let d = actor.config().input_dim();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..steps)
            .map(|_| {
                let v: Vec<f32> = (0..d).map(|_| rng.random_range(-1.0..1.0)).collect();
                Tensor::from_vec(v, (1, d), &Device::Cpu).unwrap()
            })
            .collect()
    }

    /// The mean action after running the actor from a zero state over `xs`.
    fn from_zero(actor: &Actor, xs: &[Tensor]) -> Vec<f32> {
        let x = Tensor::cat(xs, 0).unwrap().unsqueeze(0).unwrap();
        let out = actor.seq(&x, None, 0).unwrap();
        let last = out.mu.narrow(1, xs.len() - 1, 1).unwrap().tanh().unwrap();
        last.flatten_all().unwrap().to_vec1().unwrap()
    }

    fn mean(out: &ActorOut) -> Vec<f32> {
        out.mean_action()
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap()
    }

    fn gap(a: &[f32], b: &[f32]) -> f32 {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max)
    }

    #[test]
    fn without_a_horizon_the_state_spans_the_episode() {
        let actor = actor();
        let xs = inputs(&actor, 40, 1);
        let mut memory = Memory::new(None);
        for t in 0..xs.len() {
            let out = memory.step(&actor, &xs[t], &[false]).unwrap();
            assert!(
                gap(&mean(&out), &from_zero(&actor, &xs[..=t])) < 1e-5,
                "step {t}"
            );
        }
    }

    #[test]
    fn with_a_horizon_every_action_rests_on_the_last_half_to_whole_horizon() {
        let actor = actor();
        let m = 12;
        let xs = inputs(&actor, 50, 2);
        let mut memory = Memory::new(Some(m));
        for t in 0..xs.len() {
            let got = mean(&memory.step(&actor, &xs[t], &[false]).unwrap());
            // The history length that explains the action (exactly one does).
            let fits: Vec<usize> = (1..=t + 1)
                .filter(|&len| gap(&got, &from_zero(&actor, &xs[t + 1 - len..=t])) < 1e-5)
                .collect();
            let expect = if t < m {
                t + 1
            } else {
                (t % (m / 2)) + m / 2 + 1
            };
            assert_eq!(fits, vec![expect], "step {t}");
            assert!(t < m || (m / 2 + 1..=m).contains(&expect));
        }
    }

    #[test]
    fn each_sequence_of_a_batch_keeps_its_own_episode() {
        let actor = actor();
        let m = 8;
        let (a, b) = (inputs(&actor, 30, 4), inputs(&actor, 30, 5));
        for horizon in [None, Some(m)] {
            let mut batch = Memory::new(horizon);
            let (mut alone_a, mut alone_b) = (Memory::new(horizon), Memory::new(horizon));
            for t in 0..30 {
                // Row 1 starts a new episode at step 11.
                let fresh = [false, t == 11];
                let x = Tensor::cat(&[&a[t], &b[t]], 0).unwrap();
                let got = mean(&batch.step(&actor, &x, &fresh).unwrap());
                if t == 11 {
                    alone_b.clear();
                }
                let want_a = mean(&alone_a.step(&actor, &a[t], &[false]).unwrap());
                let want_b = mean(&alone_b.step(&actor, &b[t], &[false]).unwrap());
                assert!(gap(&got[..3], &want_a) < 1e-5, "{horizon:?} row 0 step {t}");
                assert!(gap(&got[3..], &want_b) < 1e-5, "{horizon:?} row 1 step {t}");
            }
        }
    }
}
