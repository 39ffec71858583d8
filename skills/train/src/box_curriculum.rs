//! The box-adaptive curriculum (Margolis et al.'s, as walk-these-ways implements it, with the
//! paper's settings): the task space (the ball-velocity command and the terrain level) is a grid
//! of bins; episodes draw a bin in proportion to its weight and a task uniformly inside it; an
//! episode that succeeds raises the weights of the bins around its own by 0.2 (up to 1), so the
//! sampled region grows from the initial box outwards as the policy masters its edge. The paper
//! starts from commands in [−0.5, 0.5] m/s and terrain levels {0, 1}, and grows by ±0.1 m/s in
//! command and +1 in terrain level (never back down).

use rand::RngExt;
use rand_chacha::ChaCha8Rng;

/// One dimension of the task space.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Axis {
    /// Lowest value, inclusive.
    pub min: f64,
    /// Highest value, exclusive for continuous axes.
    pub max: f64,
    /// Number of bins.
    pub bins: usize,
    /// Discrete (a level: the bin's index is the value) or continuous (uniform in the bin).
    pub discrete: bool,
    /// How many bins a success opens below and above its own.
    pub grow: (usize, usize),
}

impl Axis {
    /// A continuous axis over `[min, max)` in bins of `width`, growing one bin either way.
    pub fn continuous(min: f64, max: f64, width: f64) -> Self {
        Self {
            min,
            max,
            bins: ((max - min) / width).round().max(1.0) as usize,
            discrete: false,
            grow: (1, 1),
        }
    }

    /// Levels `0..levels`, growing one level up.
    pub fn levels(levels: usize) -> Self {
        Self {
            min: 0.0,
            max: levels as f64,
            bins: levels.max(1),
            discrete: true,
            grow: (0, 1),
        }
    }

    fn width(&self) -> f64 {
        (self.max - self.min) / self.bins as f64
    }

    fn centre(&self, bin: usize) -> f64 {
        if self.discrete {
            bin as f64
        } else {
            self.min + (bin as f64 + 0.5) * self.width()
        }
    }
}

/// The grid of bins and their weights.
#[derive(Clone, Debug, PartialEq)]
pub struct BoxCurriculum {
    axes: Vec<Axis>,
    weights: Vec<f64>,
}

/// One drawn task: its bin and its value on every axis.
#[derive(Clone, Debug, PartialEq)]
pub struct Task {
    /// The bin (index into the grid).
    pub bin: usize,
    /// The value per axis (a level as a whole number on discrete axes).
    pub values: Vec<f64>,
}

impl BoxCurriculum {
    /// Weight 1 on the bins whose centres lie in `start` (one `[lo, hi]` per axis, inclusive),
    /// 0 elsewhere.
    pub fn new(axes: Vec<Axis>, start: &[[f64; 2]]) -> Self {
        let total = axes.iter().map(|a| a.bins).product();
        let mut curriculum = Self {
            axes,
            weights: vec![0.0; total],
        };
        for bin in 0..total {
            let inside = curriculum
                .coordinates(bin)
                .iter()
                .zip(&curriculum.axes)
                .zip(start)
                .all(|((&k, axis), [lo, hi])| (*lo..=*hi).contains(&axis.centre(k)));
            curriculum.weights[bin] = f64::from(u8::from(inside));
        }
        curriculum
    }

    /// The paper's curriculum: ball vx, vy in `[−max, max)` m/s in 0.1 m/s bins, terrain levels
    /// `0..levels`; starting from ±0.5 m/s on levels {0, 1}.
    pub fn paper(max_speed_m_s: f64, levels: usize) -> Self {
        let speed = Axis::continuous(-max_speed_m_s, max_speed_m_s, 0.1);
        Self::new(
            vec![speed, speed, Axis::levels(levels)],
            &[[-0.5, 0.5], [-0.5, 0.5], [0.0, 1.0]],
        )
    }

    fn coordinates(&self, mut bin: usize) -> Vec<usize> {
        let mut out = vec![0; self.axes.len()];
        for (k, axis) in self.axes.iter().enumerate().rev() {
            out[k] = bin % axis.bins;
            bin /= axis.bins;
        }
        out
    }

    fn index(&self, coordinates: &[usize]) -> usize {
        coordinates
            .iter()
            .zip(&self.axes)
            .fold(0, |at, (&k, axis)| at * axis.bins + k)
    }

    /// Weight 1 on every bin: tasks drawn uniformly from the whole grid (φ's data).
    pub fn open_all(&mut self) {
        self.weights.fill(1.0);
    }

    /// Bins with a weight above zero (the region the curriculum samples).
    pub fn open_bins(&self) -> usize {
        self.weights.iter().filter(|w| **w > 0.0).count()
    }

    /// Draw a task: a bin in proportion to its weight, then a value in it per axis.
    pub fn sample(&self, rng: &mut ChaCha8Rng) -> Task {
        let total: f64 = self.weights.iter().sum();
        let mut pick = rng.random_range(0.0..total.max(f64::MIN_POSITIVE));
        let bin = self
            .weights
            .iter()
            .position(|&w| {
                pick -= w;
                pick < 0.0
            })
            .unwrap_or_else(|| self.weights.iter().rposition(|&w| w > 0.0).unwrap_or(0));
        let values = self
            .coordinates(bin)
            .iter()
            .zip(&self.axes)
            .map(|(&k, axis)| {
                if axis.discrete {
                    k as f64
                } else {
                    let lo = axis.min + k as f64 * axis.width();
                    rng.random_range(lo..lo + axis.width())
                }
            })
            .collect();
        Task { bin, values }
    }

    /// An episode in `bin` ended; on a success, raise the weights of the bins around it by 0.2
    /// (up to 1).
    pub fn update(&mut self, bin: usize, success: bool) {
        if !success {
            return;
        }
        let centre = self.coordinates(bin);
        let ranges: Vec<std::ops::RangeInclusive<usize>> = centre
            .iter()
            .zip(&self.axes)
            .map(|(&k, axis)| k.saturating_sub(axis.grow.0)..=(k + axis.grow.1).min(axis.bins - 1))
            .collect();
        let mut at: Vec<usize> = ranges.iter().map(|r| *r.start()).collect();
        loop {
            let i = self.index(&at);
            self.weights[i] = (self.weights[i] + 0.2).min(1.0);
            // Next coordinate in the neighbourhood, the last axis fastest.
            let mut k = at.len();
            loop {
                if k == 0 {
                    return;
                }
                k -= 1;
                if at[k] < *ranges[k].end() {
                    at[k] += 1;
                    break;
                }
                at[k] = *ranges[k].start();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn the_paper_curriculum_starts_in_its_box() {
        let c = BoxCurriculum::paper(1.5, 5);
        // Bin centres −0.45 … 0.45 in 0.1 steps: 10 × 10 bins on 2 levels.
        assert_eq!(c.open_bins(), 10 * 10 * 2);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..2000 {
            let t = c.sample(&mut rng);
            assert!(
                t.values[0].abs() <= 0.5 && t.values[1].abs() <= 0.5,
                "{t:?}"
            );
            assert!(t.values[2] == 0.0 || t.values[2] == 1.0, "{t:?}");
        }
    }

    #[test]
    fn a_success_on_the_edge_opens_the_bins_beyond_it_and_one_level_up() {
        let mut c = BoxCurriculum::paper(1.5, 5);
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        // Find a task on the box's +vx edge (bin centre 0.45) at level 1.
        let edge = loop {
            let t = c.sample(&mut rng);
            if t.values[0] > 0.4 && t.values[2] == 1.0 {
                break t;
            }
        };
        c.update(edge.bin, false);
        assert_eq!(c.open_bins(), 200, "a failure changes nothing");
        c.update(edge.bin, true);
        // Its neighbourhood is 3 (vx) × 3 (vy) × 2 (levels 1, 2) = 18 bins; open before were
        // those at vx 0.35 and 0.45, level 1, with vy inside the box (3 of the 3 vy bins, or 2
        // when the edge task's vy is on the box's edge too).
        let vy_inside = if edge.values[1].abs() > 0.4 { 2 } else { 3 };
        assert_eq!(c.open_bins() - 200, 18 - 2 * vy_inside, "{edge:?}");
        // Weight 0.2 on the new bins: they are drawn, rarely.
        let beyond = (0..20_000)
            .filter(|_| {
                let t = c.sample(&mut rng);
                t.values[0] > 0.5 || t.values[2] == 2.0
            })
            .count();
        assert!(beyond > 0 && beyond < 1000, "{beyond} of 20000");
        // Five successes there make them full members.
        for _ in 0..5 {
            c.update(edge.bin, true);
        }
        assert!(
            c.weights.iter().all(|&w| w == 0.0 || w == 1.0),
            "{:?}",
            c.weights
        );
    }

    #[test]
    fn levels_never_open_downwards_and_the_grid_ends_at_its_edges() {
        let axes = vec![Axis::levels(3)];
        let mut c = BoxCurriculum::new(axes, &[[2.0, 2.0]]);
        assert_eq!(c.open_bins(), 1);
        c.update(2, true);
        assert_eq!(c.open_bins(), 1, "level 2 is the top; nothing below opens");
        let mut c = BoxCurriculum::new(vec![Axis::levels(3)], &[[0.0, 0.0]]);
        c.update(0, true);
        assert_eq!(c.weights, vec![1.0, 0.2, 0.0]);
    }

    #[test]
    fn the_same_seed_draws_the_same_tasks() {
        let c = BoxCurriculum::paper(1.5, 5);
        let draw = |seed| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            (0..50).map(|_| c.sample(&mut rng)).collect::<Vec<_>>()
        };
        assert_eq!(draw(9), draw(9));
        assert_ne!(draw(9), draw(10));
    }
}
