//! Sweeps on a batch engine: `dribble-rt eval --shard i/n` runs every n-th trial (trial k of
//! the run's list, terrains in order then trial indices, when k mod n = i), so n array jobs of
//! Slurm or any scheduler share one evaluation; `dribble-rt eval merge DIR...` merges their
//! `results.json` files into the results of the unsharded run, byte for byte (a trial's seed
//! depends only on the evaluation seed, its terrain and its index, never on the shard).

use super::report::RESULTS_FILE;
use super::{EvalError, EvalResults, Protocol, TrialRecord, assemble};
use dribble_hal_sim::terrain::TerrainKind;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Shard `index` of `count`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// This shard, 0-based.
    pub index: usize,
    /// How many shards share the evaluation.
    pub count: usize,
}

impl Shard {
    /// Parse `i/n` (0 ≤ i < n).
    pub fn parse(text: &str) -> Result<Self, String> {
        let (i, n) = text
            .split_once('/')
            .ok_or_else(|| format!("--shard '{text}': expected i/n, e.g. 0/4"))?;
        let number = |v: &str| {
            v.trim()
                .parse::<usize>()
                .map_err(|e| format!("--shard '{text}': '{v}': {e}"))
        };
        let (index, count) = (number(i)?, number(n)?);
        if count == 0 || index >= count {
            return Err(format!("--shard '{text}': needs 0 ≤ i < n"));
        }
        Ok(Self { index, count })
    }

    /// Whether trial `k` of the run's list belongs to this shard.
    pub fn holds(self, k: usize) -> bool {
        k % self.count == self.index
    }
}

fn error(path: &Path, message: impl std::fmt::Display) -> EvalError {
    EvalError::Output {
        path: path.display().to_string(),
        message: message.to_string(),
    }
}

fn read(dir: &Path) -> Result<(PathBuf, EvalResults), EvalError> {
    let path = dir.join(RESULTS_FILE);
    let text = std::fs::read_to_string(&path).map_err(|e| error(&path, e))?;
    let results = serde_json::from_str(&text).map_err(|e| error(&path, e))?;
    Ok((path, results))
}

/// The position of a terrain in the results' order, for sorting trials.
fn terrain_rank(order: &[String], terrain: &str) -> usize {
    order
        .iter()
        .position(|t| t == terrain)
        .unwrap_or(usize::MAX)
}

/// Merge the shards in `dirs` (each an `eval --shard` output directory): every shard of one
/// evaluation exactly once, the same protocol apart from the shard. The merged results are
/// those of the unsharded run.
pub fn merge(dirs: &[PathBuf]) -> Result<EvalResults, EvalError> {
    let mut shards = Vec::with_capacity(dirs.len());
    for dir in dirs {
        shards.push(read(dir)?);
    }
    let Some((first_path, first)) = shards.first() else {
        return Err(EvalError::Config {
            field: "merge",
            message: "no shard directories given".into(),
        });
    };
    let count = first.protocol.shard.map_or(1, |s| s.count);
    let unsharded = |p: &Protocol| Protocol {
        shard: None,
        ..p.clone()
    };
    let protocol = unsharded(&first.protocol);
    let order: Vec<String> = first.terrains.iter().map(|t| t.terrain.clone()).collect();
    let mut seen = vec![false; count];
    for (path, r) in &shards {
        let Some(shard) = r.protocol.shard else {
            return Err(error(path, "not a shard (no protocol.shard)"));
        };
        if shard.count != count {
            return Err(error(
                path,
                format!(
                    "shard {}/{} of a {count}-shard run",
                    shard.index, shard.count
                ),
            ));
        }
        if unsharded(&r.protocol) != protocol
            || r.terrains.iter().map(|t| &t.terrain).ne(order.iter())
        {
            return Err(error(
                path,
                format!("another evaluation's shard than {}", first_path.display()),
            ));
        }
        if std::mem::replace(&mut seen[shard.index], true) {
            return Err(error(path, format!("shard {} given twice", shard.index)));
        }
    }
    if let Some(missing) = seen.iter().position(|s| !s) {
        return Err(EvalError::Config {
            field: "merge",
            message: format!("shard {missing}/{count} is missing"),
        });
    }
    let with_trials = shards.iter().find(|(_, r)| !r.skills.is_empty());
    let skills = with_trials.map_or_else(Vec::new, |(_, r)| r.skills.clone());
    let placeholder_skills = first.placeholder_skills.clone();
    let course = shards.iter().find_map(|(_, r)| r.course.clone());
    let mut trials: Vec<TrialRecord> = shards.into_iter().flat_map(|(_, r)| r.trials).collect();
    trials.sort_by_key(|t| (terrain_rank(&order, &t.terrain), t.trial));
    debug_assert!(order.iter().all(|t| TerrainKind::from_name(t).is_some()));
    Ok(assemble(
        protocol,
        &order,
        skills,
        placeholder_skills,
        trials,
        course,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_parse_and_partition_the_trials() {
        assert_eq!(Shard::parse("1/4"), Ok(Shard { index: 1, count: 4 }));
        assert!(Shard::parse("4/4").is_err());
        assert!(Shard::parse("0/0").is_err());
        assert!(Shard::parse("x").unwrap_err().contains("expected i/n"));
        let shards: Vec<Shard> = (0..3).map(|index| Shard { index, count: 3 }).collect();
        for k in 0..20 {
            assert_eq!(shards.iter().filter(|s| s.holds(k)).count(), 1);
        }
    }
}
