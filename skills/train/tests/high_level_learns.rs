//! The high level's update learns: on a one-step choice (four skills, the first two reading
//! command dims 0–1, the last two dims 2–4), DSF-PO and PPO both move from the start's mean
//! reward to the best skill with its best command, and the same seed repeats exactly.

mod common;

use dribble_train::high_level_ppo::{HighLevelTrainer, Update};
use dribble_train::rollout::{EpisodeStats, Rollout, StepBatch};
use dribble_train::trainer::Learner;

/// Skill 2 with command dim 2 at 0.5 pays 1; skill 0 with dim 0 at −0.5 pays 0.5 (a local
/// optimum); anything else pays little. Every step is a whole episode.
struct SkillChoice {
    worlds: usize,
}

impl Rollout for SkillChoice {
    fn worlds(&self) -> usize {
        self.worlds
    }
    fn actor_obs_len(&self) -> usize {
        1
    }
    fn critic_obs_len(&self) -> usize {
        1
    }
    fn action_len(&self) -> usize {
        6
    }
    fn observe(&self, actor: &mut [f32], critic: &mut [f32]) {
        actor.fill(1.0);
        critic.fill(1.0);
    }
    fn step(&mut self, actions: &[f32], out: &mut StepBatch) {
        for (i, a) in actions.chunks(6).enumerate() {
            let kernel = |c: f32, at: f32| (-(c - at).powi(2) / 0.05).exp();
            out.rewards[i] = match a[0] as usize {
                2 => kernel(a[3], 0.5),
                0 => 0.5 * kernel(a[1], -0.5),
                _ => 0.05,
            };
            out.dones[i] = true;
            out.timeouts[i] = false;
        }
    }
    fn take_episode_stats(&mut self) -> EpisodeStats {
        EpisodeStats::default()
    }
}

const GROUPS: [&[usize]; 4] = [&[0, 1], &[0, 1], &[2, 3, 4], &[2, 3, 4]];

fn train(update: Update, seed: u64) -> (f64, f64, Vec<f32>) {
    let mut config = common::point_mass(seed);
    config.run.steps_per_iteration = 8;
    config.network.actor_hidden = vec![32, 32];
    config.network.critic_hidden = vec![32, 32];
    config.network.init_std = 0.5;
    config.ppo.mini_batches = 4;
    let env = SkillChoice { worlds: 64 };
    let mut t = HighLevelTrainer::new(env, &GROUPS, &config, update).unwrap();
    let first = t.iterate().unwrap().mean_step_reward;
    let mut last = first;
    for _ in 0..60 {
        last = t.iterate().unwrap().mean_step_reward;
    }
    let (probs, mean) = t.act(&[1.0]).unwrap();
    (first, last, [probs, mean].concat())
}

#[test]
fn dsf_po_and_ppo_both_learn_the_best_skill_and_its_command() {
    for update in [
        Update::DsfPo {
            detach_weights: true,
        },
        Update::Ppo,
    ] {
        let (first, last, policy) = train(update, 1);
        println!("{update:?}: mean reward {first:.3} -> {last:.3}; policy {policy:?}");
        assert!(first < 0.45, "{update:?} starts at {first}");
        // The rest is the command's exploration noise (σ shrinks, the kernel is 0.22 wide):
        // seed 1 ends at 0.64 with DSF-PO and 0.48 with PPO, whose ratio also carries the
        // unread dims' noise.
        assert!(last > first + 0.3, "{update:?} ends at {last}");
        // The skill head prefers skill 2, whose command mean sits near 0.5 on dim 2.
        assert!(policy[2] > 0.8, "{update:?}: {policy:?}");
        assert!((policy[4 + 2] - 0.5).abs() < 0.15, "{update:?}: {policy:?}");
    }
}

#[test]
fn the_same_seed_repeats_the_run() {
    let update = Update::DsfPo {
        detach_weights: true,
    };
    assert_eq!(train(update, 3), train(update, 3));
}
