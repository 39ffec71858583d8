//! `dribble-rt run --record`: a headless offscreen recording whose frame count, read back by a
//! GIF decoder, is the duration × 30, and whose frames show the robot in front of the ground.

use dribble_bench::recording::{FRAME_RATE_HZ, FRAME_SIZE};
use dribble_test_support::scratch;
use std::path::Path;
use std::process::Command;

/// Decoded RGBA frames and their delays (1/100 s).
fn decode_gif(path: &Path) -> Vec<(Vec<u8>, u16)> {
    let mut options = gif::DecodeOptions::new();
    options.set_color_output(gif::ColorOutput::RGBA);
    let mut decoder = options
        .read_info(std::fs::File::open(path).unwrap())
        .unwrap();
    let mut frames = Vec::new();
    while let Some(frame) = decoder.read_next_frame().unwrap() {
        assert_eq!(
            (u32::from(frame.width), u32::from(frame.height)),
            FRAME_SIZE
        );
        frames.push((frame.buffer.to_vec(), frame.delay));
    }
    frames
}

/// Write an RGBA frame as PNG (to look at).
fn save_png(path: &Path, rgba: &[u8]) {
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut encoder = png::Encoder::new(file, FRAME_SIZE.0, FRAME_SIZE.1);
    encoder.set_color(png::ColorType::Rgba);
    encoder
        .write_header()
        .unwrap()
        .write_image_data(rgba)
        .unwrap();
}

/// The number between `before` and `after` in `text`.
fn seconds_run(text: &str, before: &str, after: &str) -> f64 {
    let start = text
        .find(before)
        .unwrap_or_else(|| panic!("{before} in {text}"))
        + before.len();
    let end = start + text[start..].find(after).unwrap();
    text[start..end].parse().unwrap()
}

/// Frames of a run of `run_s` (its last IO period starts 2 ms before the end): one per 1/30 s.
fn frames_for(run_s: f64) -> usize {
    ((run_s - 0.002) * FRAME_RATE_HZ as f64 + 1e-6).floor() as usize
}

#[test]
fn run_record_writes_thirty_frames_a_second_showing_the_robot() {
    let dir = scratch("record");
    let gif_path = dir.join("run.gif");
    let out = Command::new(env!("CARGO_BIN_EXE_dribble-rt"))
        .current_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join(".."))
        .args([
            "run",
            "--terrain",
            "flat",
            "--duration",
            "1",
            "--seed",
            "2",
            "--force",
        ])
        .arg("--record")
        .arg(&gif_path)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    // The run: 1 s, then the stop sequence (damping, a passive period).
    let run_s = seconds_run(&stderr, "frames/s, ", " s run)");
    assert!(run_s > 1.0, "{stderr}");
    let frames = decode_gif(&gif_path);
    assert_eq!(
        frames.len(),
        frames_for(run_s),
        "{run_s} s at 30 frames/s: {stderr}"
    );
    let total_cs: u32 = frames.iter().map(|f| u32::from(f.1)).sum();
    // Delays in 1/100 s, 3 or 4, so that frame k ends at (k + 1)/30 s, rounded.
    let n = frames.len() as u32;
    assert_eq!(total_cs, (n * 100 + 15) / 30, "the delays add up");
    let (w, h) = FRAME_SIZE;
    let last = &frames.last().unwrap().0;
    save_png(&dir.join("last_frame.png"), last);
    // The camera tracks the base: the robot (dark grey, 0.2 0.2 0.25, lit) stands in the middle
    // of the frame. Beyond the ground (sky, the end of a tile) MuJoCo clears to black, which is
    // not the robot; the lit ground is lighter than it.
    let count = |x0: u32, y0: u32, x1: u32, y1: u32, of: &dyn Fn(u32) -> bool| {
        (y0..y1)
            .flat_map(|y| (x0..x1).map(move |x| (x, y)))
            .filter(|&(x, y)| {
                let at = ((y * w + x) * 4) as usize;
                of(last[at..at + 3].iter().map(|&c| u32::from(c)).sum::<u32>())
            })
            .count()
    };
    let robot = |sum: u32| (10..3 * 70).contains(&sum);
    let centre = count(w * 3 / 8, h * 3 / 8, w * 5 / 8, h * 5 / 8, &robot);
    let centre_area = (w / 4 * h / 4) as usize;
    assert!(
        centre * 10 > centre_area,
        "robot pixels in the centre: {centre} of {centre_area}"
    );
    let lit = count(0, 0, w, h, &|sum| sum >= 3 * 70);
    assert!(
        lit * 4 > (w * h) as usize,
        "lit ground in the frame: {lit} pixels"
    );
}

#[test]
fn eval_record_trials_writes_a_clip_of_the_trial_to_its_decision() {
    let scratch = scratch("record-eval");
    let dir = scratch.join("eval");
    let out = Command::new(env!("CARGO_BIN_EXE_dribble-rt"))
        .current_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join(".."))
        .args([
            "eval",
            "--terrain",
            "flat",
            "--trials",
            "1",
            "--course-trials",
            "0",
            "--jobs",
            "1",
            "--time-limit",
            "0.5",
        ])
        .args(["--seed", "5", "--record-trials", "1", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let results: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("results.json")).unwrap()).unwrap();
    let trial = &results["trials"][0];
    let gif_path = dir.join(format!("trial_flat_{}.gif", trial["trial"]));
    assert!(
        stdout.contains(&format!("recorded {} (", gif_path.display())),
        "{stdout}"
    );
    // Passive 0.5 s and the 2 s stand-up, the trial's running time, half a second more.
    let covered_s = 0.5 + 2.0 + trial["time_s"].as_f64().unwrap() + 0.5;
    let run_s = seconds_run(&stdout, "frames, ", " s run)");
    assert!(run_s >= covered_s, "{run_s} s run, {covered_s} s to cover");
    assert_eq!(decode_gif(&gif_path).len(), frames_for(run_s), "{stdout}");
}
