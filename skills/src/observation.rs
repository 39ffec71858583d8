//! The observation plan: a manifest's observation compiled, at load, into a flat list of
//! per-element copy-and-scale operations, a history ring buffer and a gait clock. Building an
//! observation runs that list over the signal table and touches only buffers allocated at load.

use crate::joints::JointMap;
use crate::manifest::{FrameOrder, Manifest, ResetFill};
use crate::signals::{FOOT_COUNT, SignalId, Signals};
use dribble_hal::JOINT_COUNT;

/// Where one observation element comes from.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Source {
    /// Element `index` of a runtime signal (SDK index for joint signals).
    Signal(SignalId, usize),
    /// Joint position at SDK index, minus the skill's default for that joint.
    JointRelative(usize, f32),
    /// High-level command element.
    Command(usize),
    /// Element `axis` (0 forward, 1 left) of the world-frame planar command in high-level
    /// dims `dims`, turned into the heading frame by −yaw.
    CommandHeading { dims: [usize; 2], axis: usize },
    /// Gait clock output for foot `index` (policy leg order).
    Clock(usize),
    /// The gait clock phase.
    GaitIndex,
    /// A manifest constant.
    Constant(f32),
}

/// One element: `clamp((source − offset) · scale, lo, hi)`.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Element {
    source: Source,
    offset: f32,
    scale: f32,
    lo: f32,
    hi: f32,
}

/// walk-these-ways' gait clock: a phase advancing at the gait frequency, and per-foot phases
/// `phase + offset` observed as `sin(2π · foot phase)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GaitClock {
    /// Phase advance per step (frequency / rate).
    pub step_phase: f64,
    /// Offsets per foot in the policy's leg order.
    pub foot_offsets: [f64; FOOT_COUNT],
    /// Current phase in [0, 1).
    pub phase: f64,
}

impl GaitClock {
    /// Advance one step.
    pub fn advance(&mut self) {
        self.phase = (self.phase + self.step_phase).rem_euclid(1.0);
    }

    /// sin(2π (phase + offset)) for `foot`.
    pub fn foot_signal(&self, foot: usize) -> f32 {
        let foot_phase = (self.phase + self.foot_offsets[foot]).rem_euclid(1.0);
        (2.0 * std::f64::consts::PI * foot_phase).sin() as f32
    }
}

/// A compiled observation.
#[derive(Clone, Debug)]
pub struct ObservationPlan {
    elements: Vec<Element>,
    history: usize,
    order: FrameOrder,
    fill: ResetFill,
    ring: Vec<f32>,
    newest: usize,
    fresh: bool,
    frame: Vec<f32>,
    linear: Vec<f32>,
    clock: Option<GaitClock>,
}

impl ObservationPlan {
    /// Compile `manifest`'s observation for joints mapped by `joints` (needed when a term is
    /// per joint).
    pub fn compile(manifest: &Manifest, joints: Option<&JointMap>) -> Result<Self, String> {
        let obs = &manifest.observation;
        let global_clip = obs.clip.unwrap_or(f64::INFINITY);
        let default_policy: Option<[f32; JOINT_COUNT]> = manifest.joints.as_ref().map(|j| {
            core::array::from_fn(|i| {
                j.policy_order
                    .get(i)
                    .and_then(|n| j.default_position_rad.get(n))
                    .copied()
                    .unwrap_or(0.0) as f32
            })
        });
        let mut elements = Vec::new();
        for (t, term) in obs.term.iter().enumerate() {
            let id = SignalId::from_name(&term.signal).ok_or_else(|| {
                format!("observation.term[{t}]: unknown signal '{}'", term.signal)
            })?;
            let len = manifest.term_len(term)?;
            let clip = term.clip.unwrap_or(f64::INFINITY).min(global_clip) as f32;
            for k in 0..len {
                let index = term.elements.as_ref().map_or(k, |e| e[k]);
                let source = match id {
                    SignalId::Constant => {
                        Source::Constant(term.value.as_ref().map_or(0.0, |v| v[index]) as f32)
                    }
                    SignalId::CommandSlice => {
                        Source::Command(manifest.command.as_ref().map_or(0, |c| c.dims[index]))
                    }
                    SignalId::CommandSliceHeading => {
                        let dims = manifest
                            .command
                            .as_ref()
                            .and_then(|c| <[usize; 2]>::try_from(c.dims.as_slice()).ok())
                            .ok_or("command_slice_heading needs a [command] of two dims")?;
                        Source::CommandHeading { dims, axis: index }
                    }
                    SignalId::ClockPhases => Source::Clock(index),
                    SignalId::GaitTimingIndex => Source::GaitIndex,
                    SignalId::JointPosition => {
                        let map = joints.ok_or("joint_position needs [joints]")?;
                        let default = default_policy.map_or(0.0, |d| d[index]);
                        Source::JointRelative(map.policy_to_sdk[index], default)
                    }
                    other if other.info().per_joint => {
                        let map =
                            joints.ok_or_else(|| format!("{} needs [joints]", other.name()))?;
                        Source::Signal(other, map.policy_to_sdk[index])
                    }
                    other => Source::Signal(other, index),
                };
                elements.push(Element {
                    source,
                    offset: term.offset.as_ref().map_or(0.0, |s| s.at(k)) as f32,
                    scale: term.scale.as_ref().map_or(1.0, |s| s.at(k)) as f32,
                    lo: -clip,
                    hi: clip,
                });
            }
        }
        let frame_len = elements.len();
        let history = obs.history;
        let clock = manifest.clock.as_ref().map(|c| GaitClock {
            step_phase: c.frequency_hz / manifest.skill.rate_hz,
            foot_offsets: c.foot_phase_offsets,
            phase: 0.0,
        });
        Ok(Self {
            elements,
            history,
            order: obs.frame_order,
            fill: obs.reset_fill,
            ring: vec![0.0; frame_len * history],
            newest: history - 1,
            fresh: true,
            frame: vec![0.0; frame_len],
            linear: vec![0.0; frame_len * history],
            clock,
        })
    }

    /// Elements per frame.
    pub fn frame_len(&self) -> usize {
        self.frame.len()
    }

    /// Frames kept.
    pub fn history_len(&self) -> usize {
        self.history
    }

    /// Start over: the next [`ObservationPlan::step`] fills the history per the reset rule and
    /// the gait clock restarts at phase 0.
    pub fn reset(&mut self) {
        self.fresh = true;
        self.ring.fill(0.0);
        if let Some(clock) = &mut self.clock {
            clock.phase = 0.0;
        }
    }

    /// Whether `other` was compiled from the same observation (elements, history, frame order,
    /// reset rule and clock rate and offsets), so its history means the same to this plan.
    pub fn same_layout(&self, other: &ObservationPlan) -> bool {
        let clocks_match = match (&self.clock, &other.clock) {
            (None, None) => true,
            (Some(a), Some(b)) => a.step_phase == b.step_phase && a.foot_offsets == b.foot_offsets,
            _ => false,
        };
        self.elements == other.elements
            && self.history == other.history
            && self.order == other.order
            && self.fill == other.fill
            && clocks_match
    }

    /// For each element of this plan's observation (all frames, in order), the element of
    /// `other`'s that reads the same quantity, and the factor that carries a weight on it over
    /// (`other`'s scale over this plan's). `None` where `other` has no such element; constants
    /// never correspond. A warm start copies a trained policy's input weights through this when
    /// a new skill observes more (a dribbling skill started from a locomotion skill). Fails
    /// unless both plans keep the same number of frames in the same order.
    pub fn correspondence(
        &self,
        other: &ObservationPlan,
    ) -> Result<Vec<Option<(usize, f32)>>, String> {
        if self.history != other.history || self.order != other.order {
            return Err(format!(
                "history {} frames ({:?}) against {} ({:?}): the frames do not line up",
                self.history, self.order, other.history, other.order
            ));
        }
        let same_quantity = |a: &Source, b: &Source| match (a, b) {
            (Source::Constant(_), _) | (_, Source::Constant(_)) => false,
            (Source::JointRelative(i, _), Source::JointRelative(j, _)) => i == j,
            _ => a == b,
        };
        let frame: Vec<Option<(usize, f32)>> = self
            .elements
            .iter()
            .map(|mine| {
                let j = other
                    .elements
                    .iter()
                    .position(|theirs| same_quantity(&mine.source, &theirs.source))?;
                let ratio = if mine.scale == 0.0 {
                    0.0
                } else {
                    other.elements[j].scale / mine.scale
                };
                Some((j, ratio))
            })
            .collect();
        let (n, m) = (self.elements.len(), other.elements.len());
        Ok((0..self.history)
            .flat_map(|k| frame.iter().map(move |c| c.map(|(j, r)| (k * m + j, r))))
            .take(n * self.history)
            .collect())
    }

    /// Copy `other`'s history, newest frame and clock phase when it has the same layout
    /// ([`ObservationPlan::same_layout`]); returns whether it did. Allocation-free (the
    /// buffers have equal sizes).
    pub fn adopt(&mut self, other: &ObservationPlan) -> bool {
        if !self.same_layout(other) {
            return false;
        }
        self.ring.copy_from_slice(&other.ring);
        self.frame.copy_from_slice(&other.frame);
        self.linear.copy_from_slice(&other.linear);
        self.newest = other.newest;
        self.fresh = other.fresh;
        if let (Some(mine), Some(theirs)) = (&mut self.clock, &other.clock) {
            mine.phase = theirs.phase;
        }
        true
    }

    /// The gait clock, if the manifest has one.
    pub fn clock(&self) -> Option<&GaitClock> {
        self.clock.as_ref()
    }

    /// Advance the clock, build the newest frame from `signals`, push it into the history and
    /// lay the history out in the declared order. Allocation-free.
    pub fn step(&mut self, signals: &Signals) {
        if let Some(clock) = &mut self.clock {
            clock.advance();
        }
        for (out, e) in self.frame.iter_mut().zip(&self.elements) {
            let x = match e.source {
                Source::Signal(id, i) => signals.values(id)[i],
                Source::JointRelative(i, default) => signals.joint_position_rad[i] - default,
                Source::Command(i) => signals.high_level_command[i],
                Source::CommandHeading { dims, axis } => {
                    let c = dims.map(|d| signals.high_level_command[d]);
                    let (sin, cos) = signals.yaw_rad[0].sin_cos();
                    match axis {
                        0 => cos * c[0] + sin * c[1],
                        _ => -sin * c[0] + cos * c[1],
                    }
                }
                Source::Clock(foot) => self.clock.as_ref().map_or(0.0, |c| c.foot_signal(foot)),
                Source::GaitIndex => self.clock.as_ref().map_or(0.0, |c| c.phase as f32),
                Source::Constant(v) => v,
            };
            *out = ((x - e.offset) * e.scale).clamp(e.lo, e.hi);
        }
        let n = self.frame.len();
        self.newest = (self.newest + 1) % self.history;
        self.ring[self.newest * n..(self.newest + 1) * n].copy_from_slice(&self.frame);
        if self.fresh && self.fill == ResetFill::Repeat {
            for slot in self.ring.chunks_exact_mut(n) {
                slot.copy_from_slice(&self.frame);
            }
        }
        self.fresh = false;
        for k in 0..self.history {
            // k-th frame of the output, counted from the oldest or the newest.
            let age = match self.order {
                FrameOrder::OldestFirst => self.history - 1 - k,
                FrameOrder::NewestFirst => k,
            };
            let slot = (self.newest + self.history - age) % self.history;
            self.linear[k * n..(k + 1) * n].copy_from_slice(&self.ring[slot * n..(slot + 1) * n]);
        }
    }

    /// The newest frame.
    pub fn frame(&self) -> &[f32] {
        &self.frame
    }

    /// Every frame, in the declared order.
    pub fn history(&self) -> &[f32] {
        &self.linear
    }
}
