//! DSF-PO's policy loss for the high level (the paper's §IV): the action is a skill index `k`
//! (softmax over the skills) and a command `c` (a diagonal Gaussian over its dims), and each
//! skill reads only its group of command dims (the dribbling skills dims 0–1, the locomotion
//! skills dims 2–4). The importance ratio is the chosen skill's ratio times each command group's
//! Gaussian ratio weighted, in the exponent, by that group's skill probability:
//!
//! ```text
//! log r = log π(k|s) − log π_old(k|s) + Σ_d w_d(s) · (log N(c_d | μ_d, σ_d) − log N_old(c_d))
//! w_d(s) = Σ_j π(j|s) · [d ∈ group(j)]
//! ```
//!
//! and the loss is PPO's clipped surrogate on that ratio. With one skill reading every dim it is
//! PPO's ratio exactly (`w_d = 1`, the skill ratio 1); a dim outside the groups of the skills
//! the policy chooses gets weight 0, so no gradient from that sample's ratio.
//!
//! Choices the paper leaves open, made here: the weights `w` are the current policy's skill
//! probabilities, detached by default (`detach_weights`: the skill head learns from the skill
//! ratio alone, not from how much it scales the command's ratio); σ is state-independent and
//! learned (as in the low-level PPO); the clip ε is PPO's.

use crate::model::Result;
use candle_core::{D, Tensor};

/// One minibatch of high-level transitions.
#[derive(Clone, Debug)]
pub struct HighLevelBatch {
    /// The chosen skill per sample, `[B]` (u32).
    pub skill: Tensor,
    /// The command per sample, `[B, dims]`.
    pub command: Tensor,
    /// log π_old(k|s) of the chosen skill, `[B]`.
    pub old_skill_log_prob: Tensor,
    /// log N_old(c_d) per command dim, `[B, dims]`.
    pub old_command_log_prob: Tensor,
    /// Advantages, `[B]`.
    pub advantages: Tensor,
}

/// Which command dims each skill reads: `[skills, dims]`, 1 where skill `j` reads dim `d`.
pub fn group_mask(groups: &[&[usize]], dims: usize, like: &Tensor) -> Result<Tensor> {
    let mut m = vec![0.0f64; groups.len() * dims];
    for (j, group) in groups.iter().enumerate() {
        for &d in *group {
            m[j * dims + d] = 1.0;
        }
    }
    Tensor::from_vec(m, (groups.len(), dims), like.device())?.to_dtype(like.dtype())
}

/// log N(c_d | μ_d, σ_d) per dim, `[B, dims]`.
pub fn per_dim_log_prob(command: &Tensor, mean: &Tensor, log_std: &Tensor) -> Result<Tensor> {
    let z = command.sub(mean)?.broadcast_div(&log_std.exp()?)?;
    z.sqr()?
        .affine(-0.5, -0.5 * (2.0 * std::f64::consts::PI).ln())?
        .broadcast_sub(log_std)
}

/// DSF-PO's log importance ratio per sample, `[B]`, from the current policy's skill `logits`
/// `[B, skills]`, command `mean` `[B, dims]` and `log_std` `[dims]`.
pub fn log_ratio(
    logits: &Tensor,
    mean: &Tensor,
    log_std: &Tensor,
    batch: &HighLevelBatch,
    mask: &Tensor,
    detach_weights: bool,
) -> Result<Tensor> {
    let log_p = skill_log_probs(logits)?;
    let chosen = log_p.gather(&batch.skill.unsqueeze(1)?, 1)?.squeeze(1)?;
    let skill_term = chosen.sub(&batch.old_skill_log_prob)?;
    let p = log_p.exp()?;
    let p = if detach_weights { p.detach() } else { p };
    let weights = p.matmul(mask)?;
    let delta =
        per_dim_log_prob(&batch.command, mean, log_std)?.sub(&batch.old_command_log_prob)?;
    skill_term.add(&weights.mul(&delta)?.sum(D::Minus1)?)
}

/// PPO's clipped surrogate loss on `log_ratio`: mean over the batch of
/// max(−r·A, −clip(r, 1 ± ε)·A).
pub fn clipped_surrogate(log_ratio: &Tensor, advantages: &Tensor, clip: f64) -> Result<Tensor> {
    let ratio = log_ratio.exp()?;
    let plain = ratio.mul(advantages)?.neg()?;
    let clipped = ratio
        .clamp(1.0 - clip, 1.0 + clip)?
        .mul(advantages)?
        .neg()?;
    plain.maximum(&clipped)?.mean_all()
}

/// log π(j|s) of every skill: log softmax over the last dim (max-shifted, so large logits
/// stay finite).
pub fn skill_log_probs(logits: &Tensor) -> Result<Tensor> {
    let max = logits.max_keepdim(D::Minus1)?.detach();
    let shifted = logits.broadcast_sub(&max)?;
    let log_sum = shifted.exp()?.sum_keepdim(D::Minus1)?.log()?;
    shifted.broadcast_sub(&log_sum)
}
