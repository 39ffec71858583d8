//! Observation build + inference per bundled skill, tract (as the runtime runs it) side by side
//! with the same models in ONNX Runtime, one thread each. Prints medians and ratios. The Go2
//! placeholders have reduced widths; DribbleBot's Go1 package (skills/go1/dribblebot) is the
//! real-size row.
//!
//! `cargo bench -p dribble-skills --features ort-bench --bench skill_inference`
//! ONNX Runtime is loaded at run time from `ORT_DYLIB_PATH` or from the `onnxruntime` wheel in
//! `.venv` (`.venv/bin/pip install onnxruntime==1.23.2`).

use dribble_onnx::LatencySummary;
use dribble_skills::{ObservationPlan, Signals, Skill};
use ort::session::Session;
use ort::value::TensorRef;
use std::path::{Path, PathBuf};
use std::time::Instant;

const CALLS: usize = 2000;
const WARM_UP: usize = 50;

fn onnxruntime_library() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH") {
        return Some(PathBuf::from(p));
    }
    let lib = Path::new(env!("CARGO_MANIFEST_DIR")).join("../.venv/lib");
    for python in std::fs::read_dir(lib).ok()?.flatten() {
        let capi = python.path().join("site-packages/onnxruntime/capi");
        for file in std::fs::read_dir(capi).into_iter().flatten().flatten() {
            let name = file.file_name().to_string_lossy().to_string();
            if name.starts_with("libonnxruntime.so") {
                return Some(file.path());
            }
        }
    }
    None
}

/// A neutral, non-zero state.
fn signals() -> Signals {
    let mut s = Signals::ZERO;
    s.joint_velocity_rad_s = core::array::from_fn(|i| (i as f32 * 0.3).sin());
    s.ball_position_m = [0.4, -0.1, 0.09];
    s.high_level_command = [0.8, 0.0, 0.5, 0.0, 0.1];
    s
}

/// The same skill in ONNX Runtime: the tract plan's observation, models chained per manifest.
struct OrtSkill {
    plan: ObservationPlan,
    sessions: Vec<Session>,
    inputs: Vec<(String, Vec<f32>)>,
    parts: Vec<Vec<String>>,
    outputs: Vec<Vec<(String, Vec<f32>)>>,
    names: Vec<String>,
}

impl OrtSkill {
    fn new(skill: &Skill, environment: &ort::environment::Environment) -> ort::Result<Self> {
        let mut sessions = Vec::new();
        for m in skill.model_summaries() {
            sessions.push(
                Session::builder(environment)?
                    .with_intra_threads(1)?
                    .commit_from_file(&m.path)?,
            );
        }
        let manifest = skill.manifest();
        Ok(Self {
            plan: skill.plan().clone(),
            sessions,
            inputs: skill
                .model_summaries()
                .iter()
                .map(|m| (m.input.name.clone(), vec![0.0; m.input.len()]))
                .collect(),
            parts: manifest
                .model
                .iter()
                .map(|m| m.input.from.clone())
                .collect(),
            outputs: skill
                .model_summaries()
                .iter()
                .map(|m| {
                    m.outputs
                        .iter()
                        .map(|o| (o.name.clone(), vec![0.0; o.len()]))
                        .collect()
                })
                .collect(),
            names: manifest.model.iter().map(|m| m.name.clone()).collect(),
        })
    }

    /// One step; returns the inference-only time, ns.
    fn step(&mut self, signals: &Signals) -> ort::Result<u64> {
        self.plan.step(signals);
        let mut inference_ns = 0;
        for i in 0..self.sessions.len() {
            let mut at = 0;
            for part in &self.parts[i] {
                let src: &[f32] = match part.as_str() {
                    "history" => self.plan.history(),
                    "frame" => self.plan.frame(),
                    other => {
                        let (model, tensor) = other.split_once('.').unwrap_or((other, ""));
                        let m = self.names.iter().position(|n| n == model).unwrap_or(0);
                        let o = self.outputs[m]
                            .iter()
                            .position(|(n, _)| n == tensor)
                            .unwrap_or(0);
                        &self.outputs[m][o].1
                    }
                };
                self.inputs[i].1[at..at + src.len()].copy_from_slice(src);
                at += src.len();
            }
            let started = Instant::now();
            let (name, data) = &self.inputs[i];
            let tensor = TensorRef::from_array_view(([1usize, data.len()], data.as_slice()))?;
            let result = self.sessions[i].run(ort::inputs![name.as_str() => tensor])?;
            for (out_name, buffer) in &mut self.outputs[i] {
                let (_, values) = result[out_name.as_str()].try_extract_tensor::<f32>()?;
                buffer.copy_from_slice(values);
            }
            inference_ns += started.elapsed().as_nanos() as u64;
        }
        Ok(inference_ns)
    }

    fn measure(
        &mut self,
        signals: &Signals,
        calls: usize,
    ) -> ort::Result<(LatencySummary, LatencySummary)> {
        let mut step_ns = Vec::with_capacity(calls);
        let mut inference_ns = Vec::with_capacity(calls);
        for _ in 0..calls {
            let started = Instant::now();
            inference_ns.push(self.step(signals)?);
            step_ns.push(started.elapsed().as_nanos() as u64);
        }
        Ok((
            LatencySummary::from_samples(&mut step_ns),
            LatencySummary::from_samples(&mut inference_ns),
        ))
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let library = onnxruntime_library()
        .ok_or("libonnxruntime.so not found: set ORT_DYLIB_PATH or pip install onnxruntime==1.23.2 into .venv")?;
    let environment = ort::init_from(&library)?.build()?;
    let packages = Path::new(env!("CARGO_MANIFEST_DIR")).join("placeholders");
    let signals = signals();
    println!("observation build + inference per step, medians over {CALLS} calls, one thread");
    println!("onnxruntime: {}", library.display());
    println!(
        "{:<12} {:>7} {:>14} {:>13} {:>7} {:>14} {:>13} {:>7}",
        "skill",
        "inputs",
        "tract step us",
        "ort step us",
        "ratio",
        "tract infer us",
        "ort infer us",
        "ratio"
    );
    // The bundled Go2 placeholders (reduced widths), then DribbleBot's real-size Go1 policy
    // (adaptation MLP 256-128, body 512-256-128).
    let dribblebot = Path::new(env!("CARGO_MANIFEST_DIR")).join("go1/dribblebot");
    let dirs = [
        "high_level",
        "dribble_1",
        "dribble_2",
        "loco_fast",
        "loco_rough",
    ]
    .map(|name| packages.join(name));
    for dir in dirs.iter().chain(std::iter::once(&dribblebot)) {
        let mut skill = Skill::load(dir)?;
        let name = skill.name().to_string();
        let mut ort_skill = OrtSkill::new(&skill, &environment)?;
        skill.measure(&signals, WARM_UP)?;
        ort_skill.measure(&signals, WARM_UP)?;
        let (tract_step, tract_inference) = skill.measure(&signals, CALLS)?;
        let (ort_step, ort_inference) = ort_skill.measure(&signals, CALLS)?;
        let inputs: Vec<String> = skill
            .model_summaries()
            .iter()
            .map(|m| m.input.len().to_string())
            .collect();
        let us = |s: LatencySummary| s.p50_ns as f64 / 1000.0;
        println!(
            "{:<12} {:>7} {:>14.1} {:>13.1} {:>7.2} {:>14.1} {:>13.1} {:>7.2}",
            name,
            inputs.join("+"),
            us(tract_step),
            us(ort_step),
            us(tract_step) / us(ort_step),
            us(tract_inference),
            us(ort_inference),
            us(tract_inference) / us(ort_inference),
        );
    }
    println!("ratio = tract / onnxruntime (below 1: tract faster)");
    Ok(())
}
