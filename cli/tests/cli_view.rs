//! `dribble-rt run --view` under Xvfb: a screenshot of the X server (`xwd`, both installed by
//! `make setup`) while the run goes shows the viewer's window with the robot in the middle of
//! it; the run keeps the wall clock's pace; without a display the flag is refused by name.

use dribble_bench::viewer::VIEW_SIZE;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The virtual screen, pixels (larger than the window, so the root around it shows).
const SCREEN: (usize, usize) = (800, 600);

/// An Xvfb server on a display number nobody uses, stopped on drop.
struct VirtualDisplay {
    server: Child,
    display: String,
}

impl VirtualDisplay {
    fn start() -> Self {
        for n in 140..200 {
            let (socket, lock) = (
                PathBuf::from(format!("/tmp/.X11-unix/X{n}")),
                PathBuf::from(format!("/tmp/.X{n}-lock")),
            );
            if socket.exists() || lock.exists() {
                continue;
            }
            let screen = format!("{}x{}x24", SCREEN.0, SCREEN.1);
            let server = Command::new("Xvfb")
                .args([
                    &format!(":{n}"),
                    "-screen",
                    "0",
                    &screen,
                    "-nolisten",
                    "tcp",
                ])
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .expect("Xvfb (Debian's xvfb, installed by `make setup`)");
            let mut display = Self {
                server,
                display: format!(":{n}"),
            };
            let start = Instant::now();
            while start.elapsed() < Duration::from_secs(10) {
                if socket.exists() {
                    return display;
                }
                if display.server.try_wait().unwrap().is_some() {
                    break;
                }
                std::thread::sleep(Duration::from_millis(50));
            }
            let _ = display.server.kill();
        }
        panic!("no Xvfb display could be started on :140–:199");
    }
}

impl Drop for VirtualDisplay {
    fn drop(&mut self) {
        let _ = self.server.kill();
        let _ = self.server.wait();
    }
}

/// A screenshot of the root window as RGB rows, read from `xwd`'s dump (big-endian header of
/// 25 words, then the colour map, then 32-bit pixels in the dump's byte order).
fn screenshot(display: &str) -> Vec<[u8; 3]> {
    let out = Command::new("xwd")
        .args(["-root", "-silent", "-display", display])
        .output()
        .expect("xwd (Debian's x11-apps, installed by `make setup`)");
    assert!(
        out.status.success(),
        "xwd: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let d = out.stdout;
    let word = |k: usize| u32::from_be_bytes(d[4 * k..4 * k + 4].try_into().unwrap()) as usize;
    let (header, width, height, byte_order) = (word(0), word(4), word(5), word(7));
    let (bits_per_pixel, bytes_per_line, colours) = (word(11), word(12), word(19));
    assert_eq!((width, height, bits_per_pixel), (SCREEN.0, SCREEN.1, 32));
    let pixels = &d[header + colours * 12..];
    let mut rgb = Vec::with_capacity(width * height);
    for y in 0..height {
        for x in 0..width {
            let at = y * bytes_per_line + 4 * x;
            let b: [u8; 4] = pixels[at..at + 4].try_into().unwrap();
            let v = if byte_order == 0 {
                u32::from_le_bytes(b)
            } else {
                u32::from_be_bytes(b)
            };
            rgb.push([(v >> 16) as u8, (v >> 8) as u8, v as u8]);
        }
    }
    rgb
}

/// Pixels in `[x0, x1) × [y0, y1)` of a screenshot whose channel sum satisfies `of`.
fn count(
    shot: &[[u8; 3]],
    (x0, y0, x1, y1): (usize, usize, usize, usize),
    of: impl Fn(u32) -> bool,
) -> usize {
    (y0..y1)
        .flat_map(|y| (x0..x1).map(move |x| (x, y)))
        .filter(|&(x, y)| of(shot[y * SCREEN.0 + x].iter().map(|&c| u32::from(c)).sum()))
        .count()
}

/// Write a screenshot as PNG (to look at).
fn save_png(path: &Path, shot: &[[u8; 3]]) {
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut encoder = png::Encoder::new(file, SCREEN.0 as u32, SCREEN.1 as u32);
    encoder.set_color(png::ColorType::Rgb);
    let bytes: Vec<u8> = shot.iter().flatten().copied().collect();
    encoder
        .write_header()
        .unwrap()
        .write_image_data(&bytes)
        .unwrap();
}

fn dribble_rt() -> Command {
    let mut command = Command::new(env!("CARGO_BIN_EXE_dribble-rt"));
    command.current_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join(".."));
    command
}

#[test]
fn the_viewer_window_shows_the_robot_in_real_time() {
    let x = VirtualDisplay::start();
    let dir = dribble_test_support::scratch("view");
    let duration_s = 6.0;
    let started = Instant::now();
    let mut run = dribble_rt()
        .args([
            "run",
            "--view",
            "--terrain",
            "flat",
            "--seed",
            "3",
            "--force",
        ])
        .args(["--duration", &duration_s.to_string(), "--telemetry"])
        .arg(dir.join("telemetry.log"))
        .env("DISPLAY", &x.display)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (w, h) = VIEW_SIZE;
    let window = (0, 0, w, h);
    let mut shot = screenshot(&x.display);
    // The window opens at the top left once the skills are loaded; wait for its first frames.
    while count(&shot, window, |sum| sum > 0) * 2 < w * h {
        assert!(
            started.elapsed() < Duration::from_secs(60),
            "no window after 60 s"
        );
        assert!(
            run.try_wait().unwrap().is_none(),
            "the run ended before its window showed"
        );
        std::thread::sleep(Duration::from_millis(500));
        shot = screenshot(&x.display);
    }
    std::thread::sleep(Duration::from_secs(1));
    shot = screenshot(&x.display);
    save_png(&dir.join("screenshot.png"), &shot);
    let out = run.wait_with_output().unwrap();
    let wall_s = started.elapsed().as_secs_f64();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    // Paced by the wall clock, not as fast as the simulator goes (~10x on this machine).
    assert!(
        wall_s >= duration_s,
        "{duration_s} s run in {wall_s:.2} s of wall time"
    );
    // The root around the window stays black; the window is the MuJoCo scene.
    let outside = count(&shot, (w, 0, SCREEN.0, SCREEN.1), |sum| sum > 0)
        + count(&shot, (0, h, w, SCREEN.1), |sum| sum > 0);
    assert_eq!(outside, 0, "pixels drawn outside the {w}×{h} window");
    // The camera tracks the base: the robot (dark grey, 0.2 0.2 0.25, lit) is in the middle of
    // the window, in front of the lit ground (lighter) and the cleared background (black), as
    // in the recording's test. The left edge at mid-height shows ground only (not
    // the top, where shadow acne stripes the far ground).
    let robot = |sum: u32| (10..3 * 70).contains(&sum);
    let centre = count(&shot, (w * 3 / 8, h * 3 / 8, w * 5 / 8, h * 5 / 8), robot);
    let centre_area = w / 4 * h / 4;
    assert!(
        centre * 10 > centre_area,
        "robot pixels in the centre: {centre} of {centre_area}"
    );
    let edge = count(&shot, (0, h / 2, w / 8, h * 5 / 8), robot);
    assert!(
        edge * 50 < w / 8 * h / 8,
        "robot-coloured pixels at the left edge: {edge}"
    );
    let lit = count(&shot, window, |sum| sum >= 3 * 70);
    eprintln!(
        "screenshot {}: robot-coloured pixels {centre} of {centre_area} in the centre, {edge} at \
         the edge; lit ground {lit} of {}; {duration_s} s run in {wall_s:.2} s",
        dir.join("screenshot.png").display(),
        w * h
    );
    assert!(lit * 4 > w * h, "lit ground in the window: {lit} pixels");
}

#[test]
fn view_without_a_display_is_refused_by_name_before_the_run() {
    let out = dribble_rt()
        .args([
            "run",
            "--view",
            "--terrain",
            "flat",
            "--duration",
            "1",
            "--force",
        ])
        .env_remove("DISPLAY")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(
        stderr.contains("--view: no display (DISPLAY is not set)"),
        "{stderr}"
    );
    assert!(
        stderr.contains("--record"),
        "the offscreen alternative is named: {stderr}"
    );
    assert!(!stderr.contains("travelled"), "no run: {stderr}");
}
