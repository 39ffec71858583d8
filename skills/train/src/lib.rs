//! dribble-train: the project's own training pipeline, on CPUs.
//!
//! # What a run does
//!
//! `dribble-train --config FILE --out DIR` ([`run::train`]) reads a [`config::TrainConfig`]
//! (TOML: run size and seed, the package's manifest template, the environment, every reward
//! term and weight, PPO, the network), builds the worlds, and loops: collect a rollout, update
//! with PPO, print a progress line, every `checkpoint_every` iterations write
//! `checkpoint.safetensors` + `checkpoint.json`, `curves.csv`, `curves.png` and the exported
//! package `package/<skill>/`. `--resume` continues from DIR's checkpoint.
//!
//! - [`env::RobotEnv`]: many MuJoCo worlds — each the bench's `SimRobot` (ideal PD at
//!   physics rate, 2 ms physics step, its sensor-noise model, its terrains, pushes through its
//!   fault plan) — stepped in parallel on std scoped threads. The actor's observation is built
//!   by [`dribble_skills::ObservationPlan`] compiled **from the manifest of the package being
//!   trained**, from the same `Signals` the runtime fills; actions are decoded by the same
//!   [`dribble_skills::ActionDecoder`]. The critic sees the actor's newest frame and privileged
//!   sim state. Resets build a fresh world per episode (new terrain, friction, mass, gains,
//!   delay, push schedule); episodes end on timeouts (bootstrapped), on a fall (base below
//!   `termination_height_m`, tilt beyond `termination_tilt_rad`) or at the terrain's edge.
//!   Domain randomisation: ground friction, added base mass, motor strength, kp/kd factors,
//!   action delay (whole physics steps), pushes, sensor noise, and legged_gym's randomised
//!   start (joint angles scaled from the default pose, a moving base). Terrain curriculum over levels as
//!   legged_gym ([`curriculum`]: promote by distance from the start, demote on a fall or on a
//!   walked path below half the commanded path).
//! - [`dribbling`]: the dribbling task in the same worlds (`[env] kind = "dribbling"`): the
//!   bench's ball placed near the robot, ball-velocity commands in the world frame, DribbleBot's
//!   ball observation (received with probability 0.7, ±5 cm, else held) and its ball rewards.
//! - [`high_level`]: the high level's worlds (`[env] kind = "high_level"`): the four frozen
//!   skills run through the runtime's `Skill` (tract) at 50 Hz, one chosen with a 5-d command
//!   every 5 periods; [`high_level_reward`] is the paper's nine-term reward and
//!   [`box_curriculum`] its box-adaptive curriculum over the target ball velocity and terrain
//!   level. [`high_level_ppo`] trains it: the paper's two-headed actor (softmax over the skills,
//!   tanh command with a learned σ) updated by DSF-PO ([`dsfpo`]) or the PPO baseline through
//!   the same update loop as the skills, and `dribble-train` runs it like a skill (curves,
//!   checkpoints, `--resume`, the package with `actor.onnx` giving `skill_probs` and
//!   `command`). [`trainer::Learner`] is what the loop drives.
//! - [`context`]: the context estimator φ, trained supervised on simulator ground truth in the
//!   high level's worlds (a `[context]` section); its `estimator` package is frozen into the
//!   high level's run (`[env.high_level] context_dir`), which appends its estimate z to the
//!   actor's input and copies `phi.onnx` into the high level's package.
//! - [`reward`]: legged_gym / walk-these-ways terms (exponential tracking kernels; penalties on
//!   vertical velocity, roll/pitch rates, orientation, torques, joint accelerations, action
//!   rate, joint limits, standing still; feet air time), per-term episode sums logged.
//! - [`ppo`]: rsl_rl's PPO (clipped surrogate, clipped value loss, GAE, entropy bonus,
//!   KL-adaptive learning rate, minibatch epochs, gradient-norm clipping; Gaussian policy with
//!   a learned log-std; asymmetric critic); [`model`] the ELU MLPs and Adam.
//! - [`export`]: the actor as ONNX (fixed `[1, n]` shapes, `Gemm` + `Elu`), the manifest filled
//!   in (sha256, `placeholder = false`, version), `provenance.toml`, `train.toml`.
//!
//! # Autodiff library: candle
//!
//! The PPO update runs on candle 0.9 (CPU, no default features): reverse-mode autodiff over
//! plain tensors, ELU built in, safetensors for checkpoints. `benches/ppo_update.rs` runs one
//! update of the same network in candle (this crate's [`ppo::Ppo::update`]) and the same
//! network, loss and Adam in burn 0.19 (ndarray + autodiff) side by side, behind the
//! `burn-bench` feature so the default build never compiles burn
//! (`cargo bench -p dribble-train --features burn-bench --bench ppo_update`).
//!
//! Measured on this 2-core machine (loco_fast's network: actor 147-128-64-12, critic
//! 72-128-64-1; 6,144 samples, 5 epochs × 4 minibatches; median of 5 alternating rounds, with a
//! release build running beside it): **candle 1.176 s, burn 0.792 s, burn/candle 0.67**. Burn's
//! update is 1.5× faster on this network. The crate stays on candle for now. Everything is
//! written and tested against it: the finite-difference tests, the determinism tests,
//! safetensors checkpoints, and the export whose tract parity is checked to 3.7e-9. The update
//! is about 40 % of a loco_fast iteration (1.4 of 3.6 s), so moving to burn would cut an
//! iteration by about an eighth. That is the next speed-up to take. Compile cost: candle-core
//! 0.10 pulls `tokenizers` (with the C
//! libraries Oniguruma and esaxx, about 30 crates) into every build
//! unconditionally; 0.9 does not, so the crate pins 0.9 (same results in every test here).
//!
//! # Scaling out
//!
//! Rollouts sit behind [`rollout::Rollout`]. The PPO loop needs from a batch of worlds only
//! observations, rewards and episode ends. Two batches ship: the in-process worlds on threads
//! ([`env::RobotEnv`]) and the same worlds split over child processes of this binary
//! ([`worker::ProcessRollout`], `[run] processes = N`): the same seed gives the same run
//! either way (tests/determinism.rs). On a cluster, use an existing engine behind the same
//! seam: Ray actors (one actor per worker process, `ray.get` on their `step` futures) or Slurm
//! array jobs for independent seeds and configurations (`--array`, one `dribble-train --config`
//! per task, each writing its own `--out`).
//!
//! # Determinism
//!
//! The network's initial weights, the action noise and the minibatch order come from the run
//! seed; each world's streams from the seed and the world's index. The same seed and thread
//! count give the same run (tested). A resumed run restarts the worlds and reseeds from the
//! checkpoint's iteration: reproducible itself, not bit-identical to an uninterrupted run.

mod body;
pub mod box_curriculum;
pub mod config;
pub mod context;
pub mod curriculum;
pub mod curves;
pub mod dribbling;
pub mod dsfpo;
pub mod env;
pub mod export;
pub mod high_level;
pub mod high_level_ppo;
pub mod high_level_reward;
pub mod model;
pub mod point_mass;
pub mod ppo;
pub mod reward;
pub mod rollout;
pub mod run;
pub mod trainer;
pub mod worker;
