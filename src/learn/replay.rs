//! Replay of histories: episodes are stored whole and minibatches are
//! windows cut from them, never across an episode boundary.
//!
//! Recurrent state: every sampled sequence starts from a zero LSTM state
//! and is recomputed over a burn-in prefix of up to `burn_in` steps before
//! the window (R2D2's burn-in). A window near its episode's start begins at
//! the episode's first step, where zero is the true state, and its burn-in is
//! shorter. We recompute rather than store states because a stored state was
//! made by old parameters and goes stale as they change; recomputing costs a
//! forward pass over the prefix (no backward) and is exact at episode starts.
//!
//! Memory is bounded by `capacity_steps`: when full, the oldest episodes are
//! dropped whole. One step costs (41 + 3 + 2) * 4 = 184 bytes (12 more
//! with a label), so the default 200 000 steps hold about 37 MB.

use std::collections::VecDeque;
use std::io::{Read, Write};

use candle_core::{Device, Tensor};
use rand::Rng;

use crate::env::Outcome;
use crate::observation::{Layout, OBS_DIM};
use crate::policy::net::ACT_DIM;

/// One finished episode: n actions, n + 1 observations.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    /// o_0 .. o_n.
    pub obs: Vec<[f32; OBS_DIM]>,
    /// a_0 .. a_{n-1}.
    pub actions: Vec<[f32; ACT_DIM]>,
    /// r_0 .. r_{n-1}.
    pub rewards: Vec<f32>,
    /// Whether the last step was terminal (success, collision): no
    /// bootstrapping past it. A time limit is a truncation: false.
    pub terminal: bool,
    /// A demonstration that reached the goal (`[demos]`): with
    /// demonstrations on, the behaviour-cloning anchor covers only these.
    pub expert: bool,
    /// A labeller's action for each step's state (`demos.label_by`, the
    /// actor's own flights): empty, or one per action. A labelled episode
    /// is anchored, towards its labels instead of its actions.
    pub labels: Vec<[f32; ACT_DIM]>,
}

impl Episode {
    /// An episode that starts at `o0`.
    pub fn start(o0: [f32; OBS_DIM]) -> Self {
        Episode {
            obs: vec![o0],
            actions: vec![],
            rewards: vec![],
            terminal: false,
            expert: false,
            labels: vec![],
        }
    }

    /// Records one step.
    pub fn push(
        &mut self,
        action: [f32; ACT_DIM],
        reward: f32,
        next_obs: [f32; OBS_DIM],
        outcome: Outcome,
    ) {
        self.actions.push(action);
        self.rewards.push(reward);
        self.obs.push(next_obs);
        self.terminal = outcome.is_terminal();
    }

    /// Steps.
    pub fn len(&self) -> usize {
        self.actions.len()
    }

    /// No steps yet.
    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }
}

/// A minibatch of `b` sequences of `s = burn_in + window` steps.
///
/// Position k of sequence i holds o_k with its previous action a_{k-1}
/// (zero at an episode's start), the action a_k, the reward r_k and whether
/// step k ended the episode in a terminal state. `obs`/`prev` have s + 1
/// positions (the target networks need o_{k+1}); `mask` is 1 where a
/// position's loss counts (in the window, inside the episode).
#[derive(Debug, Clone)]
pub struct Batch {
    /// `[b, s + 1, width]`: the first `width` floats of each observation
    /// (the run's layout, [`Replay::batch_width`]).
    pub obs: Tensor,
    /// `[b, s + 1, ACT_DIM]`: the action before each observation.
    pub prev: Tensor,
    /// `[b, s, ACT_DIM]`.
    pub actions: Tensor,
    /// `[b, s, ACT_DIM]`: what the anchor pulls each action towards: the
    /// label where the episode has them, else the action itself.
    pub targets: Tensor,
    /// `[b, s]`.
    pub rewards: Tensor,
    /// `[b, s]`: 1 where the step was terminal.
    pub terminal: Tensor,
    /// `[b, s]`: 1 where the loss counts.
    pub mask: Tensor,
    /// `[b, s]`: 1 where the behaviour-cloning anchor counts (`mask`, or
    /// only its expert episodes' positions when the replay anchors to
    /// experts alone).
    pub anchor: Tensor,
    /// Steps at the front of every sequence after which gradients may flow
    /// (the longest burn-in in the batch; shorter ones are masked).
    pub burn_in: usize,
}

/// Builds a [`Batch`] from (episode, first step, burn-in steps) picks.
fn assemble(
    eps: &[&Episode],
    picks: &[(usize, usize, usize)],
    burn_in: usize,
    window: usize,
    experts_only: bool,
    width: usize,
) -> candle_core::Result<Batch> {
    let b = picks.len();
    let s = burn_in + window;
    let mut obs = vec![0.0f32; b * (s + 1) * width];
    let mut prev = vec![0.0f32; b * (s + 1) * ACT_DIM];
    let mut act = vec![0.0f32; b * s * ACT_DIM];
    let mut target = vec![0.0f32; b * s * ACT_DIM];
    let mut rew = vec![0.0f32; b * s];
    let mut term = vec![0.0f32; b * s];
    let mut mask = vec![0.0f32; b * s];
    let mut anchor = vec![0.0f32; b * s];
    for (i, &(e, first, burn)) in picks.iter().enumerate() {
        let ep = eps[e];
        let labelled = !ep.labels.is_empty();
        let anchored = !experts_only || ep.expert || labelled;
        for k in 0..=s {
            let t = first + k;
            if t > ep.len() {
                break;
            }
            let o = (i * (s + 1) + k) * width;
            obs[o..o + width].copy_from_slice(&ep.obs[t][..width]);
            if t > 0 {
                let p = (i * (s + 1) + k) * ACT_DIM;
                prev[p..p + ACT_DIM].copy_from_slice(&ep.actions[t - 1]);
            }
            if k < s && t < ep.len() {
                let j = i * s + k;
                act[j * ACT_DIM..(j + 1) * ACT_DIM].copy_from_slice(&ep.actions[t]);
                let aim = if labelled {
                    &ep.labels[t]
                } else {
                    &ep.actions[t]
                };
                target[j * ACT_DIM..(j + 1) * ACT_DIM].copy_from_slice(aim);
                rew[j] = ep.rewards[t];
                term[j] = if ep.terminal && t + 1 == ep.len() {
                    1.0
                } else {
                    0.0
                };
                mask[j] = if k >= burn && k < burn + window {
                    1.0
                } else {
                    0.0
                };
                anchor[j] = if anchored { mask[j] } else { 0.0 };
            }
        }
    }
    let d = Device::Cpu;
    Ok(Batch {
        obs: Tensor::from_vec(obs, (b, s + 1, width), &d)?,
        prev: Tensor::from_vec(prev, (b, s + 1, ACT_DIM), &d)?,
        actions: Tensor::from_vec(act, (b, s, ACT_DIM), &d)?,
        targets: Tensor::from_vec(target, (b, s, ACT_DIM), &d)?,
        rewards: Tensor::from_vec(rew, (b, s), &d)?,
        terminal: Tensor::from_vec(term, (b, s), &d)?,
        mask: Tensor::from_vec(mask, (b, s), &d)?,
        anchor: Tensor::from_vec(anchor, (b, s), &d)?,
        burn_in,
    })
}

/// The replay memory.
#[derive(Debug, Clone, Default)]
pub struct Replay {
    episodes: VecDeque<Episode>,
    steps: usize,
    capacity_steps: usize,
    /// The anchor covers only expert episodes (demonstrations on).
    experts_only: bool,
    /// Floats of each observation that batches carry.
    width: usize,
}

impl Replay {
    /// An empty memory that holds at most `capacity_steps` steps.
    pub fn new(capacity_steps: usize) -> Self {
        Replay {
            episodes: VecDeque::new(),
            steps: 0,
            capacity_steps: capacity_steps.max(1),
            experts_only: false,
            width: Layout::default().width(),
        }
    }

    /// Makes batches carry the first `width` floats of each stored
    /// observation: the run's layout ([`Layout::width`]; the default
    /// layout's until told). Episodes always store the whole vector.
    pub fn batch_width(&mut self, width: usize) {
        self.width = width.clamp(1, OBS_DIM);
    }

    /// Makes the behaviour-cloning anchor cover only expert episodes
    /// (true) or every episode (false, the default).
    pub fn anchor_experts_only(&mut self, on: bool) {
        self.experts_only = on;
    }

    /// Stores a finished episode, dropping the oldest ones beyond capacity.
    pub fn push(&mut self, ep: Episode) {
        if ep.is_empty() {
            return;
        }
        self.steps += ep.len();
        self.episodes.push_back(ep);
        while self.steps > self.capacity_steps && self.episodes.len() > 1 {
            let old = self.episodes.pop_front().expect("non-empty");
            self.steps -= old.len();
        }
    }

    /// Steps stored.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// Episodes stored.
    pub fn len(&self) -> usize {
        self.episodes.len()
    }

    /// Nothing stored.
    pub fn is_empty(&self) -> bool {
        self.episodes.is_empty()
    }

    /// The stored episodes, oldest first.
    pub fn episodes(&self) -> impl Iterator<Item = &Episode> {
        self.episodes.iter()
    }

    /// A uniformly drawn step (episode index, step index).
    fn draw_step(&self, rng: &mut impl Rng) -> (usize, usize) {
        let mut k = rng.random_range(0..self.steps);
        for (e, ep) in self.episodes.iter().enumerate() {
            if k < ep.len() {
                return (e, k);
            }
            k -= ep.len();
        }
        unreachable!("k < steps")
    }

    /// `n` windows of `window` steps, each starting at a uniformly drawn
    /// step, with up to `burn_in` steps of the same episode before it.
    pub fn sample_windows(
        &self,
        n: usize,
        window: usize,
        burn_in: usize,
        rng: &mut impl Rng,
    ) -> candle_core::Result<Batch> {
        assert!(!self.is_empty(), "sampling an empty replay");
        let eps: Vec<&Episode> = self.episodes.iter().collect();
        // Draw all steps first, then map them to episodes in one pass.
        let picks: Vec<(usize, usize, usize)> = (0..n)
            .map(|_| {
                let (e, t) = self.draw_step(rng);
                let burn = t.min(burn_in);
                (e, t - burn, burn)
            })
            .collect();
        // The batch shares one sequence length: the longest burn-in plus the
        // window; shorter burn-ins (windows near an episode start) are masked.
        let longest = picks.iter().map(|p| p.2).max().unwrap_or(0);
        assemble(&eps, &picks, longest, window, self.experts_only, self.width)
    }

    /// `n` whole episodes drawn uniformly (RSVG(0)): sequences as long as
    /// the longest drawn, shorter ones masked at the end.
    pub fn sample_episodes(&self, n: usize, rng: &mut impl Rng) -> candle_core::Result<Batch> {
        assert!(!self.is_empty(), "sampling an empty replay");
        let eps: Vec<&Episode> = self.episodes.iter().collect();
        let picks: Vec<(usize, usize, usize)> = (0..n)
            .map(|_| (rng.random_range(0..eps.len()), 0, 0))
            .collect();
        let longest = picks.iter().map(|p| eps[p.0].len()).max().unwrap_or(1);
        assemble(&eps, &picks, 0, longest, self.experts_only, self.width)
    }

    /// Writes the memory (little-endian binary).
    pub fn write_to(&self, w: &mut impl Write) -> std::io::Result<()> {
        let u = |w: &mut dyn Write, v: u64| w.write_all(&v.to_le_bytes());
        u(w, self.capacity_steps as u64)?;
        u(w, self.episodes.len() as u64)?;
        let mut buf = Vec::new();
        for ep in &self.episodes {
            buf.clear();
            buf.extend_from_slice(&(ep.len() as u64).to_le_bytes());
            let labelled = !ep.labels.is_empty();
            buf.push(ep.terminal as u8 | (ep.expert as u8) << 1 | (labelled as u8) << 2);
            for o in &ep.obs {
                o.iter()
                    .for_each(|v| buf.extend_from_slice(&v.to_le_bytes()));
            }
            for a in &ep.actions {
                a.iter()
                    .for_each(|v| buf.extend_from_slice(&v.to_le_bytes()));
            }
            ep.rewards
                .iter()
                .for_each(|v| buf.extend_from_slice(&v.to_le_bytes()));
            for l in &ep.labels {
                l.iter()
                    .for_each(|v| buf.extend_from_slice(&v.to_le_bytes()));
            }
            w.write_all(&buf)?;
        }
        Ok(())
    }

    /// Reads what [`Replay::write_to`] wrote, `size` bytes in all (the
    /// file's length), its observations `stored_width` floats wide (what
    /// the checkpoint's counters record: 38 before layout 2; the missing
    /// floats read as 0). Every count is checked against the bytes left
    /// before anything is allocated, so a corrupt file is an error, never a
    /// huge allocation.
    pub fn read_from(r: &mut impl Read, size: u64, stored_width: usize) -> std::io::Result<Self> {
        if stored_width == 0 || stored_width > OBS_DIM {
            return Err(corrupt(format!(
                "observations {stored_width} floats wide (this build stores {OBS_DIM})"
            )));
        }
        let mut left = size;
        let capacity = read_u64(r, &mut left)? as usize;
        let n = read_u64(r, &mut left)?;
        if capacity == 0 {
            return Err(corrupt("a capacity of 0 steps".into()));
        }
        if n > left / episode_bytes(1, stored_width) {
            return Err(corrupt(format!("{n} episodes in {left} bytes")));
        }
        let mut replay = Replay::new(capacity);
        for i in 0..n {
            let ep = read_episode(r, &mut left, stored_width)?;
            // Only a lone episode can outgrow the capacity (push drops the
            // older ones, then this one when the next arrives).
            if ep.len() > capacity && n > 1 {
                return Err(corrupt(format!(
                    "episode {i} has {} steps, more than the capacity of {capacity}",
                    ep.len()
                )));
            }
            replay.push(ep);
        }
        if left > 0 {
            return Err(corrupt(format!("{left} bytes after the last episode")));
        }
        Ok(replay)
    }
}

/// Bytes one stored episode of `len` steps takes, its observations
/// `width` floats wide.
fn episode_bytes(len: u64, width: usize) -> u64 {
    let per_step = 4 * (width + ACT_DIM + 1) as u64;
    len.saturating_mul(per_step)
        .saturating_add(9 + 4 * width as u64)
}

fn corrupt(why: String) -> std::io::Error {
    std::io::Error::new(std::io::ErrorKind::InvalidData, why)
}

/// Reads exactly `buf.len()` bytes of the `left` that remain.
fn read_bytes(r: &mut impl Read, left: &mut u64, buf: &mut [u8]) -> std::io::Result<()> {
    if (buf.len() as u64) > *left {
        return Err(corrupt(format!(
            "truncated: {} bytes needed, {left} left",
            buf.len()
        )));
    }
    r.read_exact(buf)?;
    *left -= buf.len() as u64;
    Ok(())
}

fn read_u64(r: &mut impl Read, left: &mut u64) -> std::io::Result<u64> {
    let mut b = [0u8; 8];
    read_bytes(r, left, &mut b)?;
    Ok(u64::from_le_bytes(b))
}

fn read_f32s(r: &mut impl Read, left: &mut u64, out: &mut [f32]) -> std::io::Result<()> {
    let mut b = vec![0u8; 4 * out.len()];
    read_bytes(r, left, &mut b)?;
    for (o, c) in out.iter_mut().zip(b.chunks_exact(4)) {
        *o = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
    }
    Ok(())
}

/// One episode, its length checked against the bytes left.
fn read_episode(r: &mut impl Read, left: &mut u64, width: usize) -> std::io::Result<Episode> {
    let len = read_u64(r, left)?;
    if len == 0 || episode_bytes(len, width).saturating_sub(8) > *left {
        return Err(corrupt(format!(
            "an episode of {len} steps with {left} bytes left"
        )));
    }
    let len = len as usize;
    let mut t = [0u8; 1];
    read_bytes(r, left, &mut t)?;
    if t[0] > 7 {
        return Err(corrupt(format!("episode flags {}", t[0])));
    }
    let labelled = t[0] & 4 == 4;
    let mut ep = Episode {
        obs: vec![[0.0; OBS_DIM]; len + 1],
        actions: vec![[0.0; ACT_DIM]; len],
        rewards: vec![0.0; len],
        terminal: t[0] & 1 == 1,
        expert: t[0] & 2 == 2,
        labels: vec![],
    };
    for o in ep.obs.iter_mut() {
        read_f32s(r, left, &mut o[..width])?;
    }
    for a in ep.actions.iter_mut() {
        read_f32s(r, left, a)?;
    }
    read_f32s(r, left, &mut ep.rewards)?;
    if labelled {
        let need = (4 * ACT_DIM * len) as u64;
        if need > *left {
            return Err(corrupt(format!(
                "labels of {len} steps with {left} bytes left"
            )));
        }
        ep.labels = vec![[0.0; ACT_DIM]; len];
        for l in ep.labels.iter_mut() {
            read_f32s(r, left, l)?;
        }
    }
    Ok(ep)
}

/// A test fixture: random episodes of the given lengths (seed 1), each
/// ending in a collision, with rewards drawn by `reward`; every second one
/// is marked expert (it matters only to an experts-only anchor).
#[cfg(test)]
pub(crate) fn random_replay(
    lens: &[usize],
    reward: fn(&mut rand_chacha::ChaCha8Rng) -> f32,
) -> Replay {
    use rand::SeedableRng;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mut r = Replay::new(10_000);
    for (i, &len) in lens.iter().enumerate() {
        let mut ep = Episode::start([0.5; OBS_DIM]);
        ep.expert = i % 2 == 1;
        for t in 0..len {
            let o = std::array::from_fn(|_| rng.random::<f32>());
            let end = if t + 1 == len {
                Outcome::Collision
            } else {
                Outcome::Running
            };
            let a = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
            ep.push(a, reward(&mut rng), o, end);
        }
        r.push(ep);
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn episode(len: usize, tag: f32, outcome: Outcome) -> Episode {
        let mut e = Episode::start([tag; OBS_DIM]);
        for t in 0..len {
            let last = t + 1 == len;
            e.push(
                [tag, t as f32, 0.0],
                t as f32,
                [tag + (t + 1) as f32 * 1e-3; OBS_DIM],
                if last { outcome } else { Outcome::Running },
            );
        }
        e
    }

    #[test]
    fn windows_never_cross_episodes_and_respect_masks() {
        let mut r = Replay::new(10_000);
        r.push(episode(5, 1.0, Outcome::Collision));
        r.push(episode(40, 2.0, Outcome::Trapped));
        r.push(episode(3, 3.0, Outcome::Success));
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        for _ in 0..50 {
            let b = r.sample_windows(8, 6, 4, &mut rng).unwrap();
            let act: Vec<Vec<Vec<f32>>> = b.actions.to_vec3().unwrap();
            let mask: Vec<Vec<f32>> = b.mask.to_vec2().unwrap();
            let term: Vec<Vec<f32>> = b.terminal.to_vec2().unwrap();
            for i in 0..8 {
                // Every real position carries the same episode tag.
                let tags: Vec<f32> = act[i]
                    .iter()
                    .filter(|a| a[0] != 0.0)
                    .map(|a| a[0])
                    .collect();
                assert!(
                    tags.windows(2).all(|w| w[0] == w[1]),
                    "mixed episodes: {tags:?}"
                );
                let tag = tags[0];
                let valid = mask[i].iter().filter(|m| **m > 0.0).count();
                assert!((1..=6).contains(&valid));
                for t in &term[i] {
                    if *t > 0.0 {
                        // Terminal flag only on the last step of a terminal episode.
                        assert!(tag == 1.0 || tag == 3.0, "trapped episode marked terminal");
                    }
                }
            }
        }
        assert_eq!(r.steps(), 48);
    }

    #[test]
    fn memory_is_bounded_by_whole_episodes() {
        let mut r = Replay::new(50);
        for i in 0..10 {
            r.push(episode(20, i as f32 + 1.0, Outcome::Trapped));
        }
        assert!(r.steps() <= 50);
        assert_eq!(r.len(), 2);
        let mut bytes = Vec::new();
        r.write_to(&mut bytes).unwrap();
        let back = Replay::read_from(&mut bytes.as_slice(), bytes.len() as u64, OBS_DIM).unwrap();
        assert_eq!(back.episodes, r.episodes);
    }

    #[test]
    fn the_anchor_covers_experts_alone_when_asked_and_the_flag_is_kept() {
        let mut r = Replay::new(10_000);
        r.push(episode(30, 1.0, Outcome::Collision));
        let mut expert = episode(30, 2.0, Outcome::Success);
        expert.expert = true;
        r.push(expert);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for experts_only in [false, true] {
            r.anchor_experts_only(experts_only);
            let b = r.sample_windows(16, 6, 4, &mut rng).unwrap();
            let act: Vec<Vec<Vec<f32>>> = b.actions.to_vec3().unwrap();
            let mask: Vec<Vec<f32>> = b.mask.to_vec2().unwrap();
            let anchor: Vec<Vec<f32>> = b.anchor.to_vec2().unwrap();
            let mut tags = std::collections::HashSet::new();
            for i in 0..16 {
                let tag = act[i][0][0];
                tags.insert(tag as i32);
                let want: Vec<f32> = if experts_only && tag != 2.0 {
                    vec![0.0; mask[i].len()]
                } else {
                    mask[i].clone()
                };
                assert_eq!(anchor[i], want, "window {i} of episode {tag}");
            }
            assert_eq!(tags.len(), 2, "both episodes drawn");
        }
        let mut bytes = Vec::new();
        r.write_to(&mut bytes).unwrap();
        let back = Replay::read_from(&mut bytes.as_slice(), bytes.len() as u64, OBS_DIM).unwrap();
        assert_eq!(back.episodes, r.episodes);
        assert!(back.episodes[1].expert && !back.episodes[0].expert);
        // A flag byte beyond terminal, expert and labelled is corrupt.
        let at = 16 + 8;
        assert_eq!(bytes[at], 1, "the first episode's flags: terminal");
        bytes[at] = 8;
        let e = Replay::read_from(&mut bytes.as_slice(), bytes.len() as u64, OBS_DIM).unwrap_err();
        assert!(e.to_string().contains("episode flags 8"), "{e}");
        // The labelled flag without the labels' bytes is truncated.
        bytes[at] = 5;
        let e = Replay::read_from(&mut bytes.as_slice(), bytes.len() as u64, OBS_DIM).unwrap_err();
        assert!(e.to_string().contains("bytes"), "{e}");
    }

    /// A labelled episode (`demos.label_by`) is anchored even when the
    /// anchor covers experts alone, towards its labels; an unlabelled one
    /// towards its own actions; the labels survive a checkpoint.
    #[test]
    fn labelled_episodes_are_anchored_to_their_labels_and_kept() {
        let mut r = Replay::new(10_000);
        r.push(episode(30, 1.0, Outcome::Collision));
        let mut labelled = episode(30, 2.0, Outcome::Trapped);
        labelled.labels = (0..30).map(|t| [-0.5, t as f32 + 0.25, 0.75]).collect();
        r.push(labelled);
        let mut expert = episode(30, 3.0, Outcome::Success);
        expert.expert = true;
        r.push(expert);
        r.anchor_experts_only(true);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let b = r.sample_windows(24, 6, 4, &mut rng).unwrap();
        let act: Vec<Vec<Vec<f32>>> = b.actions.to_vec3().unwrap();
        let target: Vec<Vec<Vec<f32>>> = b.targets.to_vec3().unwrap();
        let mask: Vec<Vec<f32>> = b.mask.to_vec2().unwrap();
        let anchor: Vec<Vec<f32>> = b.anchor.to_vec2().unwrap();
        let mut tags = std::collections::HashSet::new();
        for i in 0..24 {
            let tag = act[i][0][0];
            tags.insert(tag as i32);
            let want = if tag == 1.0 {
                vec![0.0; mask[i].len()]
            } else {
                mask[i].clone()
            };
            assert_eq!(anchor[i], want, "window {i} of episode {tag}");
            for (a, t) in act[i].iter().zip(&target[i]) {
                if a[0] == 0.0 {
                    continue; // a position outside the episode
                }
                if tag == 2.0 {
                    assert_eq!(
                        t,
                        &vec![-0.5, a[1] + 0.25, 0.75],
                        "the label of step {}",
                        a[1]
                    );
                } else {
                    assert_eq!(t, a, "an unlabelled episode aims at its own action");
                }
            }
        }
        assert_eq!(tags.len(), 3, "every episode drawn");
        let mut bytes = Vec::new();
        r.write_to(&mut bytes).unwrap();
        let back = Replay::read_from(&mut bytes.as_slice(), bytes.len() as u64, OBS_DIM).unwrap();
        assert_eq!(back.episodes, r.episodes);
        assert_eq!(back.episodes[1].labels.len(), 30);
    }

    /// A replay written before layout 2 (38-float observations) reads with
    /// the velocity at 0, and batches carry the run's layout's prefix.
    #[test]
    fn older_narrower_replays_read_and_batches_take_the_layout_prefix() {
        let old = 38;
        let mut bytes = Vec::new();
        for v in [100u64, 1, 1] {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        bytes.push(1);
        let floats = (0..2 * old).map(|i| i as f32).chain([0.1, 0.2, 0.3, -1.0]);
        floats.for_each(|f| bytes.extend_from_slice(&f.to_le_bytes()));
        let mut r = Replay::read_from(&mut &bytes[..], bytes.len() as u64, old).unwrap();
        let ep = &r.episodes[0];
        assert_eq!(
            ep.obs[1][..old],
            std::array::from_fn::<f32, 38, _>(|i| (old + i) as f32)
        );
        assert!(ep.obs.iter().all(|o| o[old..].iter().all(|&v| v == 0.0)));
        assert_eq!((ep.actions[0], ep.rewards[0]), ([0.1, 0.2, 0.3], -1.0));
        let e = Replay::read_from(&mut &bytes[..], bytes.len() as u64, old + 1).unwrap_err();
        assert!(e.to_string().contains("bytes"), "{e}");
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        assert_eq!(
            r.sample_windows(2, 1, 0, &mut rng).unwrap().obs.dims(),
            [2, 2, old]
        );
        r.batch_width(OBS_DIM);
        assert_eq!(
            r.sample_windows(2, 1, 0, &mut rng).unwrap().obs.dims(),
            [2, 2, OBS_DIM]
        );
    }

    /// The bytes of a replay holding two short episodes.
    fn two_episodes() -> Vec<u8> {
        let mut r = Replay::new(100);
        r.push(episode(3, 1.0, Outcome::Collision));
        r.push(episode(2, 2.0, Outcome::Trapped));
        let mut bytes = Vec::new();
        r.write_to(&mut bytes).unwrap();
        bytes
    }

    fn read(bytes: &[u8]) -> std::io::Result<Replay> {
        Replay::read_from(&mut &bytes[..], bytes.len() as u64, OBS_DIM)
    }

    #[test]
    fn a_corrupt_episode_length_is_a_clear_error_not_an_allocation() {
        let mut bytes = two_episodes();
        // The first episode claims 9 M steps (under the old 10 M bound, and
        // 9 M * 184 bytes = 1.7 GB to allocate) in a file of a few hundred bytes.
        bytes[16..24].copy_from_slice(&9_000_000u64.to_le_bytes());
        let e = read(&bytes).unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::InvalidData);
        assert!(e.to_string().contains("9000000 steps"), "{e}");
    }

    #[test]
    fn truncated_padded_or_overfull_replays_are_rejected() {
        let bytes = two_episodes();
        assert_eq!(read(&bytes).unwrap().steps(), 5);
        assert!(read(&bytes[..bytes.len() - 3]).is_err(), "truncated");
        let mut padded = bytes.clone();
        padded.push(0);
        assert!(read(&padded).is_err(), "trailing bytes");
        let mut many = bytes.clone();
        many[8..16].copy_from_slice(&u64::MAX.to_le_bytes());
        assert!(read(&many).is_err(), "episode count");
        let mut small = bytes;
        small[0..8].copy_from_slice(&2u64.to_le_bytes());
        let e = read(&small).unwrap_err();
        assert!(e.to_string().contains("capacity of 2"), "{e}");
    }
}
