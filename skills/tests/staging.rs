//! Hot-swap staging: valid new versions are staged and handed over without allocation; bad
//! candidates are refused with a message naming the file, field or tensor; the watcher picks
//! up write-then-rename and retries a half-written package once its files change again.

use dribble_hal::RobotKind;
use dribble_onnx::author::{Activation, BatchAxis, LinearStyle, OnnxGraph, WeightStorage};
use dribble_onnx::{CountingAllocator, counting_active, thread_allocations};
use dribble_skills::staging::{ModelHash, WATCH_PERIOD};
use dribble_skills::{
    Signals, Skill, SkillOutput, SlotContract, Stager, StagerConfig, SwapHandle, SwapRecord,
    SwapRequest, SwapState, sha256_hex,
};
use dribble_test_support::{Scratch, scratch};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

/// The fixed clock of these tests: every `staged_ns` reads 5 ms.
const STAGED_NS: u64 = 5_000_000;

fn placeholder_set(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("placeholders")
        .join(name)
}

/// A fresh, empty folder for one test case.
fn case_root(case: &str) -> Scratch {
    scratch(&format!("skills-staging-{case}"))
}

/// A copy of placeholder package `name` at `root/folder`.
fn copy_package(name: &str, root: &Path, folder: &str) -> PathBuf {
    let dir = root.join(folder);
    std::fs::create_dir_all(&dir).unwrap();
    for entry in std::fs::read_dir(placeholder_set(name)).unwrap() {
        let path = entry.unwrap().path();
        std::fs::copy(&path, dir.join(path.file_name().unwrap())).unwrap();
    }
    dir
}

fn edit_manifest(dir: &Path, from: &str, to: &str) {
    let path = dir.join("skill.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.contains(from), "fixture lacks {from:?}");
    std::fs::write(&path, text.replacen(from, to, 1)).unwrap();
}

fn sha_of(path: &Path) -> String {
    sha256_hex(&std::fs::read(path).unwrap())
}

/// A DribbleBot-style body (`obs` of `input` → 64-64-32 ELU → 12 `actions`) from `seed`;
/// `hidden_gain` scales the first hidden layer and `output_gain` the output layer.
fn body_graph(seed: u64, input: usize, hidden_gain: f32, output_gain: f32) -> OnnxGraph {
    let mut g = OnnxGraph::new("body", seed, BatchAxis::Dynamic);
    let x = g.input("obs", input);
    let h = g.linear(&x, 64, LinearStyle::Gemm, hidden_gain);
    let h = g.activate(&h, Activation::Elu);
    let h = g.mlp(&h, &[64, 32], Activation::Elu, LinearStyle::Gemm);
    let y = g.linear(&h, 12, LinearStyle::Gemm, output_gain);
    g.output("actions", &y);
    g
}

/// Replace `dir/file` by `graph` and pin its new hash in the manifest; returns the new hash.
fn replace_model(dir: &Path, file: &str, graph: &OnnxGraph) -> String {
    replace_model_bytes(dir, file, &graph.to_bytes())
}

/// Replace `dir/file` by `bytes` and pin their hash in the manifest; returns the new hash.
fn replace_model_bytes(dir: &Path, file: &str, bytes: &[u8]) -> String {
    let path = dir.join(file);
    let old = sha_of(&path);
    std::fs::write(&path, bytes).unwrap();
    let new = sha_of(&path);
    assert_ne!(old, new, "{file}: the new weights hash the same");
    edit_manifest(dir, &old, &new);
    new
}

/// A stager for the running skills loaded from `dirs`, on the Go2, with the fixed clock.
fn stager_for(dirs: &[&Path]) -> (Vec<Skill>, Stager, SwapHandle) {
    let running: Vec<Skill> = dirs.iter().map(|d| Skill::load(d).unwrap()).collect();
    let mut config = StagerConfig::new(
        RobotKind::Go2,
        running.iter().map(SlotContract::of).collect(),
    );
    config.now_ns = Arc::new(|| STAGED_NS);
    let (stager, handle) = Stager::spawn(config).unwrap();
    (running, stager, handle)
}

fn request(stager: &Stager, slot: &str, dir: &Path, requested_ns: u64) -> u64 {
    stager
        .request(SwapRequest {
            slot: slot.into(),
            package_dir: dir.to_path_buf(),
            requested_ns,
        })
        .unwrap()
}

/// The record of `ticket` once the stager has decided on it.
fn decided(stager: &Stager, ticket: u64) -> SwapRecord {
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let r = stager.history().get(ticket).unwrap();
        if r.state != SwapState::Requested {
            return r;
        }
        assert!(Instant::now() < deadline, "ticket {ticket} never decided");
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn rejection(stager: &Stager, ticket: u64) -> String {
    let r = decided(stager, ticket);
    assert_eq!(r.state, SwapState::Rejected, "{r:?}");
    r.rejection.unwrap()
}

/// Poll `take_ready` until a staged skill arrives, asserting no call allocates.
fn take(handle: &mut SwapHandle) -> dribble_skills::StagedSkill {
    take_counting(handle).0
}

/// [`take`], also returning how many `take_ready` calls it made.
fn take_counting(handle: &mut SwapHandle) -> (dribble_skills::StagedSkill, usize) {
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut calls = 0;
    loop {
        calls += 1;
        let before = thread_allocations();
        let staged = handle.take_ready();
        assert_eq!(thread_allocations() - before, 0, "take_ready allocated");
        if let Some(s) = staged {
            return (s, calls);
        }
        assert!(Instant::now() < deadline, "nothing staged");
        std::thread::sleep(Duration::from_millis(2));
    }
}

fn hash(model: &str, sha256: &str) -> ModelHash {
    ModelHash {
        model: model.into(),
        sha256: sha256.into(),
    }
}

#[test]
fn new_dribble_version_is_staged_activated_and_recorded_without_rt_allocation() {
    assert!(counting_active());
    let root = case_root("valid");
    let running_dir = copy_package("dribble_1", &root, "running");
    let candidate = copy_package("dribble_1", &root, "dribble_1");
    let old_body = sha_of(&candidate.join("body.onnx"));
    let adaptation = sha_of(&candidate.join("adaptation.onnx"));
    let new_body = replace_model(&candidate, "body.onnx", &body_graph(42, 1131, 1.0, 0.02));
    let (mut running, stager, mut handle) = stager_for(&[&running_dir]);

    // Keep the running version's history moving, as the daemon does.
    let mut signals = Signals::ZERO;
    signals.joint_position_rad = RobotKind::Go2.spec().default_position_rad.map(|v| v as f32);
    for k in 0..7 {
        signals.ball_position_m = [0.3 + 0.01 * k as f32, 0.0, 0.09];
        running[0].step(&signals).unwrap();
    }
    let started = Instant::now();
    let ticket = request(&stager, "dribble_1", &candidate, 1_000);
    let (mut staged, calls) = take_counting(&mut handle);
    println!(
        "dribble_1 staged {} ms after the request (load, validation, warm-up: median step {} ns, worst {} ns); {calls} take_ready calls, 0 allocations",
        started.elapsed().as_millis(),
        stager
            .history()
            .get(ticket)
            .unwrap()
            .warmup_median_step_ns
            .unwrap(),
        stager
            .history()
            .get(ticket)
            .unwrap()
            .warmup_max_step_ns
            .unwrap()
    );
    assert_eq!((staged.slot, staged.ticket), (0, ticket));
    assert_eq!(staged.skill.name(), "dribble_1");
    let shas: Vec<&str> = staged
        .skill
        .model_summaries()
        .iter()
        .map(|m| m.sha256.as_str())
        .collect();
    assert_eq!(shas, [adaptation.as_str(), new_body.as_str()]);
    let r = stager.history().get(ticket).unwrap();
    assert_eq!(r.state, SwapState::Staged);
    assert_eq!((r.requested_ns, r.staged_ns), (1_000, Some(STAGED_NS)));
    assert_eq!(r.rejection, None);

    // Activation at a boundary: the same layout, so the new version continues the history.
    assert!(staged.skill.adopt_history(&running[0]));
    assert_eq!(
        staged.skill.plan().history(),
        running[0].plan().history(),
        "adopted history"
    );
    let old = std::mem::replace(&mut running[0], staged.skill);
    let before = thread_allocations();
    handle.retire(old, 20_000_000);
    assert_eq!(thread_allocations() - before, 0, "retire allocated");
    let deadline = Instant::now() + Duration::from_secs(10);
    while stager.history().get(ticket).unwrap().state != SwapState::Active {
        assert!(Instant::now() < deadline, "activation never recorded");
        std::thread::sleep(Duration::from_millis(2));
    }
    let r = stager.history().get(ticket).unwrap();
    assert_eq!(r.activated_ns, Some(20_000_000));
    assert_eq!(
        r.old_sha256,
        [hash("adaptation", &adaptation), hash("body", &old_body)]
    );
    assert_eq!(
        r.new_sha256,
        [hash("adaptation", &adaptation), hash("body", &new_body)]
    );
    let json = stager.history().to_json();
    assert_eq!(json["total"], 1);
    let swap = &json["swaps"][0];
    assert_eq!(swap["slot"], "dribble_1");
    assert_eq!(swap["state"], "active");
    assert_eq!(swap["old_sha256"][1]["sha256"], old_body.as_str());
    assert_eq!(swap["new_sha256"][1]["sha256"], new_body.as_str());
    assert_eq!(swap["requested_ns"], 1_000);
    assert_eq!(swap["staged_ns"], STAGED_NS);
    assert_eq!(swap["activated_ns"], 20_000_000);
    assert!(swap["rejection"].is_null());
    // The new version steps in its slot.
    assert!(matches!(
        running[0].step(&signals).unwrap(),
        SkillOutput::Action(_)
    ));
    assert_eq!(handle.dropped_on_rt(), 0);
}

#[test]
fn bad_candidates_are_rejected_with_the_file_field_or_tensor_named() {
    let root = case_root("bad");
    let running_dir = copy_package("dribble_1", &root, "running");
    let (_running, stager, mut handle) = stager_for(&[&running_dir]);

    // A corrupt .onnx (the manifest pins its hash, so only parsing can catch it).
    let corrupt = copy_package("dribble_1", &root, "corrupt");
    let body = corrupt.join("body.onnx");
    let old = sha_of(&body);
    std::fs::write(&body, b"\x08\x07garbage, not a protobuf model").unwrap();
    edit_manifest(&corrupt, &old, &sha_of(&body));
    let text = rejection(&stager, request(&stager, "dribble_1", &corrupt, 0));
    assert!(
        text.contains(&format!("{}: not a valid ONNX model", body.display())),
        "{text}"
    );
    assert!(text.contains("skill 'dribble_1', model 'body'"), "{text}");

    // Observation size: without the yaw term a frame is 74, though the models agree with it.
    let size = copy_package("dribble_1", &root, "size");
    edit_manifest(&size, "[[observation.term]]\nsignal = \"yaw\"\n\n", "");
    let mut a = OnnxGraph::new("adaptation_module", 9, BatchAxis::Dynamic);
    let x = a.input("obs_history", 74 * 15);
    let h = a.mlp(&x, &[32], Activation::Elu, LinearStyle::Gemm);
    let z = a.linear(&h, 6, LinearStyle::Gemm, 1.0);
    a.output("latent", &z);
    replace_model(&size, "adaptation.onnx", &a);
    replace_model(&size, "body.onnx", &body_graph(10, 74 * 15 + 6, 1.0, 0.02));
    let text = rejection(&stager, request(&stager, "dribble_1", &size, 0));
    assert_eq!(
        text,
        format!(
            "{}: observation: 74 per frame × 15 frames, but the running 'dribble_1' builds 75 × 15 (a layout change needs a restart)",
            size.join("skill.toml").display()
        )
    );

    // NaN on warm-up: a diverged training run left a NaN in the output layer's bias[3].
    let nan = copy_package("dribble_1", &root, "nan");
    let graph = body_graph(11, 1131, 1.0, 0.02);
    let bias: Vec<u8> = graph.layers().last().unwrap().bias[3]
        .to_le_bytes()
        .to_vec();
    let mut bytes = graph.to_bytes();
    let at = bytes.windows(4).position(|w| w == bias.as_slice()).unwrap();
    bytes[at..at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    replace_model_bytes(&nan, "body.onnx", &bytes);
    let text = rejection(&stager, request(&stager, "dribble_1", &nan, 0));
    assert!(
        text.starts_with(&format!(
            "{}: output 'actions' element ",
            nan.join("body.onnx").display()
        )) && text.ends_with("element 3 is NaN at warm-up step 0"),
        "{text}"
    );

    // Trained for another robot.
    let go1 = copy_package("dribble_1", &root, "go1");
    edit_manifest(&go1, "robot = \"go2\"", "robot = \"go1\"");
    let text = rejection(&stager, request(&stager, "dribble_1", &go1, 0));
    assert_eq!(
        text,
        format!(
            "{}: skill.robot: trained for go1, the robot is go2",
            go1.join("skill.toml").display()
        )
    );

    // A partially written file: the copy stopped 4096 bytes short of the pinned file.
    let partial = copy_package("dribble_1", &root, "partial");
    let body = partial.join("body.onnx");
    let bytes = std::fs::read(&body).unwrap();
    std::fs::write(&body, &bytes[..bytes.len() - 4096]).unwrap();
    let text = rejection(&stager, request(&stager, "dribble_1", &partial, 0));
    assert_eq!(
        text,
        format!(
            "{}: sha256 is {}, the manifest says {}",
            body.display(),
            sha256_hex(&bytes[..bytes.len() - 4096]),
            sha256_hex(&bytes)
        )
    );

    // Another slot's package, and a slot that does not exist.
    let other = copy_package("dribble_2", &root, "other");
    let text = rejection(&stager, request(&stager, "dribble_1", &other, 0));
    assert!(text.ends_with("skill.toml: skill.name: 'dribble_2', but the slot is 'dribble_1' (a package replaces the running skill of its own name)"), "{text}");
    let text = rejection(&stager, request(&stager, "dribble_9", &other, 0));
    assert_eq!(
        text,
        "no running skill in slot 'dribble_9' (slots: dribble_1); a new slot needs a restart"
    );

    // Nothing was handed over, and every rejection is in the history.
    assert!(handle.take_ready().is_none());
    let records = stager.history().records();
    assert_eq!(records.len(), 7);
    assert!(records.iter().all(|r| r.state == SwapState::Rejected));
    assert_eq!(stager.history().to_json()["swaps"][3]["state"], "rejected");
}

#[test]
fn watcher_stages_write_then_rename_and_retries_a_half_written_package() {
    let root = case_root("watch");
    let dir = copy_package("dribble_1", &root, "dribble_1");
    let (_running, stager, mut handle) = stager_for(&[&dir]);
    let watcher = stager.watch(&root, Duration::from_millis(50)).unwrap();
    assert_eq!(WATCH_PERIOD, Duration::from_millis(200));
    std::thread::sleep(Duration::from_millis(150));
    assert_eq!(stager.history().total(), 0, "the baseline is not a change");

    // Write-then-rename: the new model, then the manifest pinning it.
    let old = sha_of(&dir.join("body.onnx"));
    let tmp = dir.join("body.onnx.tmp");
    body_graph(77, 1131, 1.0, 0.02)
        .write(&tmp, WeightStorage::Embedded)
        .unwrap();
    let new = sha_of(&tmp);
    let manifest = std::fs::read_to_string(dir.join("skill.toml")).unwrap();
    std::fs::write(dir.join(".skill.toml.tmp"), manifest.replace(&old, &new)).unwrap();
    std::fs::rename(&tmp, dir.join("body.onnx")).unwrap();
    std::fs::rename(dir.join(".skill.toml.tmp"), dir.join("skill.toml")).unwrap();
    let staged = take(&mut handle);
    assert_eq!(staged.skill.model_summaries()[1].sha256, new);
    // A poll between the two renames sees the new model under the old manifest: refused as
    // a hash mismatch and retried when the manifest changed.
    for r in stager.history().records() {
        match r.state {
            SwapState::Staged => assert_eq!(r.new_sha256[1].sha256, new),
            SwapState::Rejected => {
                assert!(r.rejection.unwrap().contains("sha256 is"), "rejected")
            }
            other => panic!("unexpected {other:?}"),
        }
    }
    let seen = stager.history().total();

    // Half-written: the next version's manifest is in place, its model is still being copied.
    let full = body_graph(78, 1131, 1.0, 0.02);
    let full_bytes = full.to_bytes();
    let next = sha256_hex(&full_bytes);
    let half = &full_bytes[..full_bytes.len() / 2];
    let manifest = std::fs::read_to_string(dir.join("skill.toml")).unwrap();
    std::fs::write(dir.join(".skill.toml.tmp"), manifest.replace(&new, &next)).unwrap();
    std::fs::rename(dir.join(".skill.toml.tmp"), dir.join("skill.toml")).unwrap();
    std::fs::write(dir.join("body.onnx"), half).unwrap();
    let expected = format!(
        "{}: sha256 is {}, the manifest says {next}",
        dir.join("body.onnx").display(),
        sha256_hex(half)
    );
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let records = stager.history().records();
        let later = &records[seen as usize..];
        // A poll between the two writes refuses the old model under the new manifest.
        assert!(
            later.iter().all(|r| r.state != SwapState::Staged),
            "{later:?}"
        );
        if later
            .iter()
            .any(|r| r.rejection.as_deref() == Some(expected.as_str()))
        {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "half-written package not seen: {later:?}"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(handle.take_ready().is_none());
    // The copy completes: the changed file is retried and staged; rescan() skips the wait.
    std::fs::write(dir.join("body.onnx"), &full_bytes).unwrap();
    watcher.rescan();
    let staged = take(&mut handle);
    assert_eq!(staged.skill.model_summaries()[1].sha256, next);
}

#[test]
fn high_level_and_context_estimator_swaps_are_staged() {
    let root = case_root("high");
    let running_dir = copy_package("high_level", &root, "running");
    let (_running, stager, mut handle) = stager_for(&[&running_dir]);
    let estimator = sha_of(&running_dir.join("estimator.onnx"));
    let actor = sha_of(&running_dir.join("actor.onnx"));

    // A retrained actor (same layout, same skill list).
    let new_actor = copy_package("high_level", &root, "actor");
    let mut a = OnnxGraph::new("high_level_actor", 500, BatchAxis::Dynamic);
    let x = a.input("obs", 45 + 8);
    let h = a.mlp(&x, &[512, 256, 128], Activation::Elu, LinearStyle::Gemm);
    let logits = a.linear(&h, 4, LinearStyle::Gemm, 1.0);
    let probs = a.softmax(&logits);
    let command = a.linear(&h, 5, LinearStyle::Gemm, 1.0);
    let command = a.tanh(&command);
    a.output("skill_probs", &probs);
    a.output("command", &command);
    let actor_sha = replace_model(&new_actor, "actor.onnx", &a);
    let ticket = request(&stager, "high_level", &new_actor, 7);
    let staged = take(&mut handle);
    assert_eq!(staged.ticket, ticket);
    let r = stager.history().get(ticket).unwrap();
    assert_eq!(
        r.old_sha256,
        [hash("estimator", &estimator), hash("actor", &actor)]
    );
    assert_eq!(
        r.new_sha256,
        [hash("estimator", &estimator), hash("actor", &actor_sha)]
    );

    // The context estimator phi alone: it is chained inside the high-level package, so its
    // swap is a high_level swap whose only changed hash is the estimator's.
    let new_phi = copy_package("high_level", &root, "phi");
    let mut e = OnnxGraph::new("context_estimator", 600, BatchAxis::Dynamic);
    let x = e.input("obs_history", 45 * 5);
    let h = e.mlp(&x, &[64, 32], Activation::Elu, LinearStyle::Gemm);
    let z = e.linear(&h, 8, LinearStyle::Gemm, 1.0);
    e.output("z", &z);
    let phi_sha = replace_model(&new_phi, "estimator.onnx", &e);
    let ticket = request(&stager, "high_level", &new_phi, 8);
    let staged = take(&mut handle);
    assert_eq!(staged.ticket, ticket);
    let r = stager.history().get(ticket).unwrap();
    // Staged after the actor swap: the slot's hashes are the retrained actor's by now.
    assert_eq!(
        r.old_sha256,
        [hash("estimator", &estimator), hash("actor", &actor_sha)]
    );
    assert_eq!(
        r.new_sha256,
        [hash("estimator", &phi_sha), hash("actor", &actor)]
    );

    // A different skill list is refused.
    let renamed = copy_package("high_level", &root, "skills");
    edit_manifest(&renamed, "\"loco_rough\"]", "\"loco_stairs\"]");
    let text = rejection(&stager, request(&stager, "high_level", &renamed, 9));
    assert!(text.ends_with("skill.toml: high_level.skills: [\"dribble_1\", \"dribble_2\", \"loco_fast\", \"loco_stairs\"], but the running actor chooses among [\"dribble_1\", \"dribble_2\", \"loco_fast\", \"loco_rough\"] (the daemon orders its skills by this list)"), "{text}");
}

/// A stand-alone `kind = "estimator"` package: ball position and gravity, 3 frames, one
/// model `net` (18 → 16 → 4).
fn write_estimator(dir: &Path, seed: u64, estimate: usize) -> String {
    std::fs::create_dir_all(dir).unwrap();
    let mut g = OnnxGraph::new("ball_context", seed, BatchAxis::Dynamic);
    let x = g.input("obs_history", 18);
    let h = g.mlp(&x, &[16], Activation::Elu, LinearStyle::Gemm);
    let y = g.linear(&h, estimate, LinearStyle::Gemm, 1.0);
    g.output("estimate", &y);
    let path = dir.join("net.onnx");
    g.write(&path, WeightStorage::Embedded).unwrap();
    let sha = sha_of(&path);
    std::fs::write(
        dir.join("skill.toml"),
        format!(
            "schema = 1\n\n[skill]\nname = \"ball_context\"\nkind = \"estimator\"\nversion = \"1.0.{seed}\"\nrobot = \"go2\"\nrate_hz = 50.0\n\n[[model]]\nname = \"net\"\nfile = \"net.onnx\"\nsha256 = \"{sha}\"\ninput = {{ tensor = \"obs_history\", from = [\"history\"] }}\noutputs = [{{ tensor = \"estimate\", size = {estimate} }}]\n\n[observation]\nhistory = 3\nframe_order = \"newest_first\"\nreset_fill = \"repeat\"\n\n[[observation.term]]\nsignal = \"ball_position\"\n\n[[observation.term]]\nsignal = \"projected_gravity\"\n\n[estimator]\noutput = \"net.estimate\"\n"
        ),
    )
    .unwrap();
    sha
}

#[test]
fn estimator_package_swap_is_staged_and_its_output_size_is_kept() {
    let root = case_root("estimator");
    write_estimator(&root.join("running"), 1, 4);
    let (_running, stager, mut handle) = stager_for(&[&root.join("running")]);
    let sha = write_estimator(&root.join("ball_context"), 2, 4);
    let ticket = request(&stager, "ball_context", &root.join("ball_context"), 3);
    let staged = take(&mut handle);
    assert_eq!(staged.ticket, ticket);
    assert_eq!(staged.skill.model_summaries()[0].sha256, sha);
    write_estimator(&root.join("wider"), 3, 6);
    let text = rejection(
        &stager,
        request(&stager, "ball_context", &root.join("wider"), 4),
    );
    assert!(
        text.ends_with("skill.toml: estimator.output: 6 elements, but the slot's consumers read 4"),
        "{text}"
    );
}

#[test]
fn split_handles_route_each_slot_and_budget_and_unchanged_candidates_are_refused() {
    let root = case_root("split");
    let dribble = copy_package("dribble_1", &root, "dribble_1");
    let high = copy_package("high_level", &root, "high_level");
    let running = [Skill::load(&dribble).unwrap(), Skill::load(&high).unwrap()];
    let mut config = StagerConfig::new(
        RobotKind::Go2,
        vec![
            SlotContract::of(&running[0]).with_step_budget_ns(1),
            SlotContract::of(&running[1]).on_handle(1),
        ],
    );
    config.now_ns = Arc::new(|| STAGED_NS);
    assert!(matches!(
        Stager::spawn_split(config.clone(), 1),
        Err(dribble_skills::staging::StagingError::Handle {
            handle: 1,
            handles: 1,
            ..
        })
    ));
    let (stager, mut handles) = Stager::spawn_split(config, 2).unwrap();

    // The running files themselves: nothing to swap.
    let text = rejection(&stager, request(&stager, "high_level", &high, 0));
    assert_eq!(
        text,
        format!(
            "{}: unchanged: the same manifest and model hashes as the running 'high_level'",
            high.display()
        )
    );
    // A new high-level version reaches handle 1 only.
    let candidate = copy_package("high_level", &root, "candidate");
    edit_manifest(&candidate, "seed = 0", "seed = 3");
    let ticket = request(&stager, "high_level", &candidate, 0);
    let staged = take(&mut handles[1]);
    assert_eq!((staged.slot, staged.ticket), (1, ticket));
    assert!(handles[0].take_ready().is_none());
    // The daemon may decline it: recorded, and dropped on the reaper thread.
    let before = thread_allocations();
    handles[1].discard(staged, "operator cancelled");
    assert_eq!(thread_allocations() - before, 0, "discard allocated");
    let deadline = Instant::now() + Duration::from_secs(10);
    while stager.history().get(ticket).unwrap().state != SwapState::Discarded {
        assert!(Instant::now() < deadline, "discard never recorded");
        std::thread::sleep(Duration::from_millis(2));
    }
    let r = stager.history().get(ticket).unwrap();
    assert_eq!(r.rejection.as_deref(), Some("operator cancelled"));
    assert_ne!(r.old_manifest_sha256, r.new_manifest_sha256, "seed edited");
    assert_eq!(r.old_sha256, r.new_sha256, "same models");
    // The slot is back to the running version: requesting it again is "unchanged".
    assert_eq!(
        stager.contracts()[1].manifest_sha256,
        running[1].manifest_sha256()
    );
    // A 1 ns step budget cannot be met.
    let slow = copy_package("dribble_1", &root, "slow");
    replace_model(&slow, "body.onnx", &body_graph(90, 1131, 1.0, 0.02));
    let r = decided(&stager, request(&stager, "dribble_1", &slow, 0));
    let text = r.rejection.unwrap();
    assert!(
        text.starts_with(&format!("{}: warm-up: median step ", slow.display()))
            && text.ends_with(" ns exceeds the slot's budget of 1 ns (the schedule's response-time analysis assumed it)"),
        "{text}"
    );
    println!(
        "dribble_1 warm-up ({} steps): median step {} ns, worst {} ns",
        dribble_skills::staging::WARMUP_STEPS,
        r.warmup_median_step_ns.unwrap(),
        r.warmup_max_step_ns.unwrap()
    );
}
