//! The Go2 placeholder set (`skills/placeholders/`): untrained placeholder weights in the
//! interfaces of the paper's controller, written deterministically.
//!
//! - `high_level`: the paper's actor (shared MLP 512-256-128 ELU, softmax index head over the
//!   four skills, tanh command head of 5) at 10 Hz, with its context estimator phi as a chained
//!   model in the same package (the estimator's output `z` is appended to the actor's input:
//!   they are trained together, so they are versioned and hashed together).
//! - `dribble_1`, `dribble_2`: DribbleBot's layout (75 per step, 15 frames oldest first, zeros on
//!   reset, a 1125->6 adaptation module appended to the body's input), kp 20 / kd 0.5.
//! - `loco_fast`, `loco_rough`: walk-these-ways' layout (70 per step, 30 frames, a 2100->2
//!   adaptation module), kp 20 / kd 0.5 and kp 40 / kd 1.0.
//!
//! Hidden widths of the low-level placeholders are reduced (64-64-32 bodies) to keep the
//! committed files small; inputs, outputs and the high-level actor are full size. Output layers
//! are scaled down so every action stays within a few hundredths of a radian of the default
//! pose. Regenerate with `dribble-rt placeholders skills/placeholders`; the test `bundled_packages_are_reproducible` checks the committed bytes.

use crate::skill::{MANIFEST_FILE, sha256_hex};
use dribble_onnx::author::{Activation, BatchAxis, LinearStyle, OnnxGraph, WeightStorage};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Gain of the output layers: small, so placeholder actions stay near the default pose.
const OUTPUT_GAIN: f32 = 0.02;

/// Isaac Gym joint order (FL, FR, RL, RR), the order these policies use.
fn isaac_joints() -> Vec<String> {
    ["FL", "FR", "RL", "RR"]
        .iter()
        .flat_map(|leg| ["hip", "thigh", "calf"].map(|j| format!("{leg}_{j}_joint")))
        .collect()
}

/// legged_gym / walk-these-ways default pose by joint name.
fn default_pose(name: &str) -> f64 {
    let hip = if name.starts_with("FL") || name.starts_with("RL") {
        0.1
    } else {
        -0.1
    };
    if name.contains("hip") {
        hip
    } else if name.contains("thigh") {
        if name.starts_with('F') { 0.8 } else { 1.0 }
    } else {
        -1.5
    }
}

fn joints_section() -> String {
    let names = isaac_joints();
    let mut s = String::from(
        "[joints]\n# The policy's joint order (Isaac Gym: FL, FR, RL, RR), mapped to the robot's by name.\npolicy_order = [\n",
    );
    for n in &names {
        let _ = writeln!(s, "    \"{n}\",");
    }
    s.push_str("]\n\n[joints.default_position_rad]\n");
    for n in &names {
        let _ = writeln!(s, "{n} = {:?}", default_pose(n));
    }
    s
}

fn list(values: &[f64]) -> String {
    let items: Vec<String> = values.iter().map(|v| format!("{v:?}")).collect();
    format!("[{}]", items.join(", "))
}

/// A written model: its file name and hash.
struct Written {
    file: String,
    sha256: String,
}

fn write_model(dir: &Path, file: &str, graph: &OnnxGraph) -> std::io::Result<Written> {
    let path = dir.join(file);
    graph.write(&path, WeightStorage::Embedded)?;
    Ok(Written {
        file: file.to_string(),
        sha256: sha256_hex(&std::fs::read(&path)?),
    })
}

fn model_section(
    name: &str,
    w: &Written,
    tensor: &str,
    from: &[&str],
    outputs: &[(&str, usize)],
) -> String {
    let from: Vec<String> = from.iter().map(|f| format!("\"{f}\"")).collect();
    let outputs: Vec<String> = outputs
        .iter()
        .map(|(t, n)| format!("{{ tensor = \"{t}\", size = {n} }}"))
        .collect();
    format!(
        "[[model]]\nname = \"{name}\"\nfile = \"{}\"\nsha256 = \"{}\"\ninput = {{ tensor = \"{tensor}\", from = [{}] }}\noutputs = [{}]\n\n",
        w.file,
        w.sha256,
        from.join(", "),
        outputs.join(", ")
    )
}

/// Adaptation module + body, walk-these-ways style: latent = A(history); action = B(history, latent).
fn write_low_level_models(
    dir: &Path,
    seed: u64,
    history_len: usize,
    latent: usize,
) -> std::io::Result<String> {
    let mut a = OnnxGraph::new("adaptation_module", seed, BatchAxis::Dynamic);
    let x = a.input("obs_history", history_len);
    let h = a.mlp(&x, &[32], Activation::Elu, LinearStyle::Gemm);
    let z = a.linear(&h, latent, LinearStyle::Gemm, 1.0);
    a.output("latent", &z);
    let wa = write_model(dir, "adaptation.onnx", &a)?;

    let mut b = OnnxGraph::new("body", seed + 1, BatchAxis::Dynamic);
    let x = b.input("obs", history_len + latent);
    let h = b.mlp(&x, &[64, 64, 32], Activation::Elu, LinearStyle::Gemm);
    let y = b.linear(&h, 12, LinearStyle::Gemm, OUTPUT_GAIN);
    b.output("actions", &y);
    let wb = write_model(dir, "body.onnx", &b)?;
    Ok(format!(
        "{}{}",
        model_section(
            "adaptation",
            &wa,
            "obs_history",
            &["history"],
            &[("latent", latent)]
        ),
        model_section(
            "body",
            &wb,
            "obs",
            &["history", "adaptation.latent"],
            &[("actions", 12)]
        ),
    ))
}

/// walk-these-ways' 15 commands after the velocity slice: the gait parameters as constants.
/// (body height, frequency, phase, offset, bound, duration, footswing height, pitch, roll,
/// stance width, stance length, aux reward), with their `commands_scale`.
const GAIT_COMMANDS: [f64; 12] = [
    0.0, 3.0, 0.5, 0.0, 0.0, 0.5, 0.09, 0.0, 0.0, 0.25, 0.45, 0.0,
];
const GAIT_SCALES: [f64; 12] = [2.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.15, 0.3, 0.3, 1.0, 1.0, 1.0];

/// DribbleBot's gait commands (same order and scales): its trot, with stance width and length
/// 0, inside its training ranges ([0, 0.1]; walk-these-ways' 0.25 and 0.45 are outside them).
const DRIBBLEBOT_GAIT_COMMANDS: [f64; 12] =
    [0.0, 3.0, 0.5, 0.0, 0.0, 0.5, 0.09, 0.0, 0.0, 0.0, 0.0, 0.0];

/// Trotting foot offsets (FL, FR, RL, RR) for phase 0.5, offset 0, bound 0.
const TROT_OFFSETS: [f64; 4] = [0.5, 0.0, 0.0, 0.5];

fn proprio_terms(s: &mut String) {
    s.push_str("[[observation.term]]\nsignal = \"joint_position\"\n\n");
    s.push_str("[[observation.term]]\nsignal = \"joint_velocity\"\nscale = 0.05\n\n");
    s.push_str("[[observation.term]]\nsignal = \"last_action\"\n\n");
    s.push_str("[[observation.term]]\nsignal = \"previous_action\"\n\n");
}

struct LowLevel {
    name: &'static str,
    /// Added to every weight seed: version 0 is the bundled package, others are alternative
    /// versions with the same layout (swap drills).
    version: u64,
    kind: &'static str,
    description: &'static str,
    seed: u64,
    kp: f64,
    kd: f64,
}

fn write_dribble(root: &Path, p: &LowLevel) -> std::io::Result<PathBuf> {
    let dir = root.join(p.name);
    std::fs::create_dir_all(&dir)?;
    let models = write_low_level_models(&dir, p.seed + 100 * p.version, 75 * 15, 6)?;
    let mut s = header(p.name, p.kind, p.description, 50.0, p.version);
    s.push_str(&models);
    s.push_str(&joints_section());
    s.push_str("\n[observation]\n# DribbleBot: 75 per step, 15 frames oldest first, zeros on reset.\nhistory = 15\nframe_order = \"oldest_first\"\nreset_fill = \"zeros\"\nclip = 100.0\n\n");
    s.push_str("# The ball in the body frame with z forced to 0, as DribbleBot observes it.\n[[observation.term]]\nsignal = \"ball_position\"\nscale = [1.0, 1.0, 0.0]\n\n");
    s.push_str("[[observation.term]]\nsignal = \"projected_gravity\"\n\n");
    s.push_str("# The 15 commands: ball vx, vy from the high-level command, then yaw rate and DribbleBot's gait.\n[[observation.term]]\nsignal = \"command_slice\"\nscale = 2.0\n\n");
    let mut values = vec![0.0];
    values.extend_from_slice(&DRIBBLEBOT_GAIT_COMMANDS);
    let mut scales = vec![0.25];
    scales.extend_from_slice(&GAIT_SCALES);
    let _ = write!(
        s,
        "[[observation.term]]\nsignal = \"constant\"\nvalue = {}\nscale = {}\n\n",
        list(&values),
        list(&scales)
    );
    proprio_terms(&mut s);
    s.push_str("[[observation.term]]\nsignal = \"clock_phases\"\n\n[[observation.term]]\nsignal = \"yaw\"\n\n[[observation.term]]\nsignal = \"gait_timing_index\"\n\n");
    let _ = write!(
        s,
        "[clock]\nfrequency_hz = {:?}\n# FL, FR, RL, RR (trot).\nfoot_phase_offsets = {}\n\n",
        GAIT_COMMANDS[1],
        list(&TROT_OFFSETS)
    );
    s.push_str("[command]\n# Ball velocity vx, vy.\ndims = [0, 1]\n\n");
    let _ = write!(
        s,
        "[action]\noutput = \"body.actions\"\nscale = 0.25\nhip_scale = 0.125\nclip = 10.0\nkp = {:?}\nkd = {:?}\n",
        p.kp, p.kd
    );
    std::fs::write(dir.join(MANIFEST_FILE), s)?;
    Ok(dir)
}

fn write_locomotion(root: &Path, p: &LowLevel) -> std::io::Result<PathBuf> {
    let dir = root.join(p.name);
    std::fs::create_dir_all(&dir)?;
    let models = write_low_level_models(&dir, p.seed + 100 * p.version, 70 * 30, 2)?;
    let mut s = header(p.name, p.kind, p.description, 50.0, p.version);
    s.push_str(&models);
    s.push_str(&joints_section());
    s.push_str("\n[observation]\n# walk-these-ways: 70 per step, 30 frames oldest first, zeros on reset.\nhistory = 30\nframe_order = \"oldest_first\"\nreset_fill = \"zeros\"\nclip = 100.0\n\n");
    s.push_str("[[observation.term]]\nsignal = \"projected_gravity\"\n\n");
    s.push_str("# The 15 commands: body vx, vy, yaw rate from the high-level command, then the gait.\n[[observation.term]]\nsignal = \"command_slice\"\nscale = [2.0, 2.0, 0.25]\n\n");
    let _ = write!(
        s,
        "[[observation.term]]\nsignal = \"constant\"\nvalue = {}\nscale = {}\n\n",
        list(&GAIT_COMMANDS),
        list(&GAIT_SCALES)
    );
    proprio_terms(&mut s);
    s.push_str("[[observation.term]]\nsignal = \"clock_phases\"\n\n");
    let _ = write!(
        s,
        "[clock]\nfrequency_hz = {:?}\n# FL, FR, RL, RR (trot).\nfoot_phase_offsets = {}\n\n",
        GAIT_COMMANDS[1],
        list(&TROT_OFFSETS)
    );
    s.push_str("[command]\n# Body vx, vy, yaw rate.\ndims = [2, 3, 4]\n\n");
    let _ = write!(
        s,
        "[action]\noutput = \"body.actions\"\nscale = 0.25\nhip_scale = 0.125\nclip = 100.0\nkp = {:?}\nkd = {:?}\n",
        p.kp, p.kd
    );
    std::fs::write(dir.join(MANIFEST_FILE), s)?;
    Ok(dir)
}

fn header(name: &str, kind: &str, description: &str, rate_hz: f64, version: u64) -> String {
    format!(
        "# Generated by `dribble-rt placeholders skills/placeholders`.\n# PLACEHOLDER: untrained weights; see skills/README.md to drop in trained models.\nschema = 1\n\n[skill]\nname = \"{name}\"\nkind = \"{kind}\"\nversion = \"0.0.{version}-placeholder\"\nrobot = \"go2\"\nrate_hz = {rate_hz:?}\ndescription = \"{description}\"\nplaceholder = true\n\n"
    )
}

/// Frame of the high-level actor, the paper's actor inputs: gravity 3, joint positions 12, joint
/// velocities 12, previous low-level action 12, yaw 1, ball position 3, user command (target ball
/// vx, vy) 2.
pub const HIGH_LEVEL_FRAME: usize = 45;
/// History frames the context estimator sees.
pub const HIGH_LEVEL_HISTORY: usize = 5;
/// Size of the context estimate z_t.
pub const CONTEXT_DIMS: usize = 8;

fn write_high_level(root: &Path, version: u64) -> std::io::Result<PathBuf> {
    let dir = root.join("high_level");
    std::fs::create_dir_all(&dir)?;
    let mut e = OnnxGraph::new("context_estimator", 100 + 100 * version, BatchAxis::Dynamic);
    let x = e.input("obs_history", HIGH_LEVEL_FRAME * HIGH_LEVEL_HISTORY);
    let h = e.mlp(&x, &[64, 32], Activation::Elu, LinearStyle::Gemm);
    let z = e.linear(&h, CONTEXT_DIMS, LinearStyle::Gemm, 1.0);
    e.output("z", &z);
    let we = write_model(&dir, "estimator.onnx", &e)?;

    let mut a = OnnxGraph::new("high_level_actor", 101 + 100 * version, BatchAxis::Dynamic);
    let x = a.input("obs", HIGH_LEVEL_FRAME + CONTEXT_DIMS);
    let h = a.mlp(&x, &[512, 256, 128], Activation::Elu, LinearStyle::Gemm);
    let logits = a.linear(&h, 4, LinearStyle::Gemm, 1.0);
    let probs = a.softmax(&logits);
    let command = a.linear(&h, 5, LinearStyle::Gemm, 1.0);
    let command = a.tanh(&command);
    a.output("skill_probs", &probs);
    a.output("command", &command);
    let wa = write_model(&dir, "actor.onnx", &a)?;

    let mut s = header(
        "high_level",
        "high_level",
        "The paper's high-level actor (MLP 512-256-128 ELU; softmax index head over 4 skills; tanh command head of 5) with its context estimator phi chained in.",
        10.0,
        version,
    );
    s.push_str("# The context estimator phi reads the observation history; its estimate z_t is appended to\n# the actor's input (the newest frame).\n");
    s.push_str(&model_section(
        "estimator",
        &we,
        "obs_history",
        &["history"],
        &[("z", CONTEXT_DIMS)],
    ));
    s.push_str(&model_section(
        "actor",
        &wa,
        "obs",
        &["frame", "estimator.z"],
        &[("skill_probs", 4), ("command", 5)],
    ));
    s.push_str(&joints_section());
    let _ = write!(
        s,
        "\n[observation]\nhistory = {HIGH_LEVEL_HISTORY}\nframe_order = \"oldest_first\"\nreset_fill = \"repeat\"\nclip = 100.0\n\n"
    );
    s.push_str("[[observation.term]]\nsignal = \"projected_gravity\"\n\n");
    s.push_str("[[observation.term]]\nsignal = \"joint_position\"\n\n");
    s.push_str("[[observation.term]]\nsignal = \"joint_velocity\"\nscale = 0.05\n\n");
    s.push_str(
        "# The previous low-level action.\n[[observation.term]]\nsignal = \"last_action\"\n\n",
    );
    s.push_str("[[observation.term]]\nsignal = \"yaw\"\n\n");
    s.push_str("[[observation.term]]\nsignal = \"ball_position\"\n\n");
    s.push_str("# Target ball velocity vx, vy (global frame).\n[[observation.term]]\nsignal = \"user_command\"\nelements = [0, 1]\n\n");
    s.push_str("[high_level]\ndistribution = \"actor.skill_probs\"\ndistribution_kind = \"probabilities\"\ncommand = \"actor.command\"\n# tanh output to m/s (ball vx, vy; body vx, vy) and rad/s (yaw rate).\ncommand_scale = [1.5, 1.0, 1.5, 0.6, 1.0]\nskills = [\"dribble_1\", \"dribble_2\", \"loco_fast\", \"loco_rough\"]\nselection = \"argmax\"\nseed = 0\n");
    std::fs::write(dir.join(MANIFEST_FILE), s)?;
    Ok(dir)
}

/// Write the five Go2 packages under `root`; returns their folders.
pub fn write_go2_packages(root: &Path) -> std::io::Result<Vec<PathBuf>> {
    write_go2_package_versions(root, 0, None)
}

/// The bundled Go2 packages, by name (the choices of `dribble-rt placeholders --only`).
pub const GO2_PACKAGE_NAMES: [&str; 5] = [
    "dribble_1",
    "dribble_2",
    "loco_fast",
    "loco_rough",
    "high_level",
];

/// Write version `version` of the Go2 packages under `root` (all five, or only the one named
/// `only`): version 0 is the bundled set; any other version has the same manifests and layouts
/// with weights drawn from other seeds, so it is a valid hot-swap candidate for the bundled
/// package of the same name (`dribble-rt` swap drills and `make demo`'s live swap).
pub fn write_go2_package_versions(
    root: &Path,
    version: u64,
    only: Option<&str>,
) -> std::io::Result<Vec<PathBuf>> {
    std::fs::create_dir_all(root)?;
    let wanted = |name: &str| only.is_none_or(|o| o == name);
    let low = [
        LowLevel {
            name: "dribble_1",
            kind: "dribble",
            description: "Dribbling, small kicks (DribbleBot layout).",
            version,
            seed: 1,
            kp: 20.0,
            kd: 0.5,
        },
        LowLevel {
            name: "dribble_2",
            kind: "dribble",
            description: "Dribbling, large kicks (DribbleBot layout).",
            version,
            seed: 3,
            kp: 20.0,
            kd: 0.5,
        },
        LowLevel {
            name: "loco_fast",
            kind: "locomotion",
            description: "Fast flat-ground locomotion (walk-these-ways layout).",
            version,
            seed: 5,
            kp: 20.0,
            kd: 0.5,
        },
        LowLevel {
            name: "loco_rough",
            kind: "locomotion",
            description: "Rough-terrain locomotion (walk-these-ways layout).",
            version,
            seed: 7,
            kp: 40.0,
            kd: 1.0,
        },
    ];
    let mut dirs = Vec::new();
    if wanted("high_level") {
        dirs.push(write_high_level(root, version)?);
    }
    for p in low.iter().filter(|p| wanted(p.name)) {
        dirs.push(if p.kind == "dribble" {
            write_dribble(root, p)?
        } else {
            write_locomotion(root, p)?
        });
    }
    Ok(dirs)
}
