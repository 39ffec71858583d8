//! A small deterministic mutation fuzzer: xorshift64* randomness and the classic byte-level
//! mutations (bit flips, byte sets, interesting values, insertions, deletions, truncation,
//! duplication of a slice, splicing with another seed).

/// Deterministic random source.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(seed | 1)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }

    pub fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            (self.next_u64() % n as u64) as usize
        }
    }
}

const INTERESTING: [u8; 10] = [0x00, 0x01, 0x7F, 0x80, 0xFF, 0xFE, 0x3F, 0x40, 0xED, 0x4C];

/// Mutate a copy of a random seed (possibly splicing in part of another) into `out`.
pub fn mutate(rng: &mut Rng, seeds: &[Vec<u8>], out: &mut Vec<u8>) {
    let seed = &seeds[rng.below(seeds.len())];
    let other = &seeds[rng.below(seeds.len())];
    out.clear();
    out.extend_from_slice(seed);
    let rounds = 1 + rng.below(4);
    for _ in 0..rounds {
        match rng.below(8) {
            0 if !out.is_empty() => {
                let i = rng.below(out.len());
                out[i] ^= 1 << rng.below(8);
            }
            1 if !out.is_empty() => {
                let i = rng.below(out.len());
                out[i] = rng.next_u64() as u8;
            }
            2 if !out.is_empty() => {
                let i = rng.below(out.len());
                out[i] = INTERESTING[rng.below(INTERESTING.len())];
            }
            3 => {
                let i = rng.below(out.len() + 1);
                out.insert(i, rng.next_u64() as u8);
            }
            4 if !out.is_empty() => {
                let i = rng.below(out.len());
                let n = 1 + rng.below((out.len() - i).min(16));
                out.drain(i..i + n);
            }
            5 => {
                let n = rng.below(out.len() + 1);
                out.truncate(n);
            }
            6 if !out.is_empty() => {
                let i = rng.below(out.len());
                let n = 1 + rng.below((out.len() - i).min(32));
                let copy: Vec<u8> = out[i..i + n].to_vec();
                let at = rng.below(out.len() + 1);
                out.splice(at..at, copy);
            }
            _ if !other.is_empty() => {
                let i = rng.below(other.len());
                let n = 1 + rng.below(other.len() - i);
                let at = rng.below(out.len() + 1);
                out.truncate(at);
                out.extend_from_slice(&other[i..i + n]);
            }
            _ => {}
        }
    }
}

/// How many inputs each fuzz target runs: `DRIBBLE_FUZZ_ITERATIONS`, else `default`.
pub fn iterations(default: u64) -> u64 {
    std::env::var("DRIBBLE_FUZZ_ITERATIONS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// A named fuzz target: run `n` inputs, return how many the parser accepted.
pub type Target = (&'static str, fn(u64) -> u64);

/// Run every target on `n` inputs: its name, accepted count and wall time.
pub fn run_targets(targets: &[Target], n: u64) -> Vec<(&'static str, u64, std::time::Duration)> {
    targets
        .iter()
        .map(|(name, f)| {
            let t = std::time::Instant::now();
            let hits = f(n);
            (*name, hits, t.elapsed())
        })
        .collect()
}
