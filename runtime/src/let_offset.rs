//! The logical-execution-time output offset of the skill task, per skill: when the joint
//! targets a skill job computes become visible to the IO task.
//!
//! A skill job released at `t` reads the state the IO task read at `t − 2 ms` (one IO period
//! earlier, see [`crate::daemon`]) and its targets are applied from `t + offset`, so the policy
//! sees an action delay of `2 ms + offset`. The default offset is the skill period (20 ms, the
//! implicit deadline): 22 ms in all. A policy trained with another delay states it in its
//! manifest (`[skill] trained_action_delay_s`, e.g. DribbleBot's 30 ms, or 0 for the usual
//! Isaac Lab / MuJoCo Playground set-up) and the daemon picks the offset that matches it best:
//! the trained delay minus the state age, rounded down to whole IO periods, at least the skill
//! task's proven worst-case response time (rounded up to an IO period: the targets must exist
//! when they are shown) and at most the period. A schedule whose response time exceeds the
//! period cannot honour any offset and is refused by the analysis itself.

use crate::schedule::{BASE_TICK_NS, SKILL_PERIOD_NS};

/// Age of the state a skill job reads at its release, ns (one IO period).
pub const STATE_AGE_NS: u64 = BASE_TICK_NS;

/// The output offset for a skill trained with `trained_delay_s` (`None`: the skill period),
/// given the skill task's worst-case response time, ns.
pub fn output_offset_ns(trained_delay_s: Option<f64>, response_ns: u64) -> u64 {
    let earliest = response_ns.div_ceil(BASE_TICK_NS).max(1) * BASE_TICK_NS;
    let Some(delay_s) = trained_delay_s else {
        return SKILL_PERIOD_NS;
    };
    let wanted_ns = ((delay_s * 1e9).round() as u64).saturating_sub(STATE_AGE_NS);
    let whole_periods = wanted_ns / BASE_TICK_NS * BASE_TICK_NS;
    whole_periods.clamp(earliest.min(SKILL_PERIOD_NS), SKILL_PERIOD_NS)
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn the_offset_matches_the_trained_delay_within_the_schedule() {
        // No stated delay: the implicit deadline, as before.
        assert_eq!(output_offset_ns(None, 900_000), 20 * MS);
        // DribbleBot's 30 ms is more than the schedule gives: the period.
        assert_eq!(output_offset_ns(Some(0.030), 900_000), 20 * MS);
        // 10 ms: 8 ms after the 2 ms state age.
        assert_eq!(output_offset_ns(Some(0.010), 900_000), 8 * MS);
        // A policy trained without delay: the next IO period after the response time.
        assert_eq!(output_offset_ns(Some(0.0), 900_000), 2 * MS);
        assert_eq!(output_offset_ns(Some(0.0), 2_500_000), 4 * MS);
        // 7 ms rounds down to whole IO periods: 4 ms.
        assert_eq!(output_offset_ns(Some(0.007), 100_000), 4 * MS);
        // A response time beyond the period leaves the period (the analysis refuses it).
        assert_eq!(output_offset_ns(Some(0.0), 25 * MS), 20 * MS);
    }
}
