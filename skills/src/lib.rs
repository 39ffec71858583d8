//! Skills as files: manifests, the registry, the signal table, the observation builder and the
//! decoders (ARCHITECTURE.md §6).
//!
//! A skill package is a folder holding `skill.toml` and its `.onnx` models. [`Skill::load`]
//! validates the manifest, verifies each model's SHA-256, loads the models with tract (checking
//! their input and output shapes against the observation the manifest describes), compiles the
//! observation into an allocation-free [`ObservationPlan`] and builds the decoder. The runtime
//! fills a [`Signals`] table and calls [`Skill::step`] at the skill's rate; it gets back a
//! [`JointAction`] (SDK order, `q = default + scale · action`, gains), a [`HighLevelDecision`]
//! (skill index, probabilities, command in physical units) or an estimate.
//!
//! [`staging`] swaps a skill while the robot runs (validated, warmed up, handed over at a
//! skill-period boundary, the old version dropped off the real-time threads).
//!
//! [`bundled`] writes the Go2 placeholder packages in `skills/placeholders/`.

pub mod bundled;
pub mod decode;
pub mod joints;
pub mod manifest;
pub mod observation;
pub mod registry;
pub mod signals;
pub mod skill;
pub mod staging;

pub use decode::{ActionDecoder, HighLevelDecision, HighLevelDecoder, JointAction, MAX_SKILLS};
pub use joints::JointMap;
pub use manifest::{Manifest, ManifestError, SkillKind};
pub use observation::{GaitClock, ObservationPlan};
pub use registry::{PackageReport, Registry, RegistryError};
pub use signals::{COMMAND_DIMS, SIGNALS, SignalId, SignalInfo, SignalSource, Signals};
pub use skill::{
    ModelSummary, Skill, SkillError, SkillOutput, StepError, model_sha256, sha256_hex,
};
pub use staging::{
    DirectoryWatcher, ModelHash, SlotContract, StagedSkill, Stager, StagerConfig, StagingError,
    SwapHandle, SwapHistory, SwapRecord, SwapRequest, SwapRequester, SwapState, WarmUp,
};
