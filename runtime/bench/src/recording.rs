//! `dribble-rt run --record FILE`: a video of a sim run at [`FRAME_RATE_HZ`], rendered
//! offscreen after the run (the loop only copies the scene's coordinates at each frame time
//! into memory reserved before the start), with the camera following the robot and the ball
//! estimate drawn as a translucent blue sphere where the skills believed the ball to be.
//!
//! `.gif` is encoded here (no external tool); `.mp4` is piped to `ffmpeg` when it is on PATH.

use crate::PeriodView;
use dribble_hal_sim::SimConfig;
use dribble_hal_sim::render::SceneRenderer;
use dribble_hal_sim::rotate;
use std::io::Write;
use std::path::Path;
use std::process::{Command, Stdio};

/// Frames per second of a recording.
pub const FRAME_RATE_HZ: u64 = 30;
/// Frame size, pixels.
pub const FRAME_SIZE: (u32, u32) = (320, 240);

/// Why a recording failed.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The renderer failed.
    #[error(transparent)]
    Render(#[from] dribble_hal::HalError),
    /// The output could not be written.
    #[error("{path}: {message}")]
    Output {
        /// The file.
        path: String,
        /// What failed.
        message: String,
    },
}

/// What a sim run's frames need, gathered while it runs, and the renderer for them.
pub struct Recording {
    renderer: SceneRenderer,
    qpos_len: usize,
    qpos: Vec<f64>,
    estimates_m: Vec<Option<[f64; 3]>>,
}

impl Recording {
    /// The renderer of `config`'s scene (so a machine without OpenGL fails before the run) and
    /// room for `duration_s` of frames, reserved now.
    pub fn new(config: &SimConfig, duration_s: f64) -> Result<Self, RecordError> {
        let renderer = SceneRenderer::new(config, FRAME_SIZE.0, FRAME_SIZE.1)?;
        let qpos_len = renderer.qpos_len();
        // The stop sequence (damping, then a passive period) runs past the duration.
        let frames = ((duration_s + 2.0) * FRAME_RATE_HZ as f64).ceil() as usize;
        Ok(Self {
            renderer,
            qpos_len,
            qpos: Vec::with_capacity(frames * qpos_len),
            estimates_m: Vec::with_capacity(frames),
        })
    }

    /// Frames taken.
    pub fn frames(&self) -> usize {
        self.estimates_m.len()
    }

    /// Time of frame `k`, ns: the scene at the end of the frame's 1/30 s, so `d` seconds of
    /// run give `⌊30 d⌋` frames.
    fn frame_ns(k: usize) -> u64 {
        (k as u64 + 1) * 1_000_000_000 / FRAME_RATE_HZ
    }

    /// After each IO period: take the frames that are due (no allocation within the reserve).
    pub fn observe(&mut self, view: &PeriodView<'_>) {
        while view.now_ns >= Self::frame_ns(self.frames()) {
            let qpos = view.robot.qpos();
            if qpos.len() != self.qpos_len {
                return;
            }
            self.qpos.extend_from_slice(qpos);
            self.estimates_m.push(ball_estimate_world_m(view));
        }
    }

    /// Render every frame into `path` (`.gif` or `.mp4`); returns the number of frames.
    pub fn write(mut self, path: &Path) -> Result<usize, RecordError> {
        let out = |message: String| RecordError::Output {
            path: path.display().to_string(),
            message,
        };
        let mut sink = match path.extension().and_then(|e| e.to_str()) {
            Some("gif") => Sink::gif(path).map_err(out)?,
            Some("mp4") => Sink::ffmpeg(path).map_err(out)?,
            _ => return Err(out("the recording is written as .gif or .mp4".into())),
        };
        for (k, estimate) in self.estimates_m.iter().enumerate() {
            let qpos = &self.qpos[k * self.qpos_len..(k + 1) * self.qpos_len];
            let rgb = self.renderer.frame(qpos, *estimate)?;
            sink.push(k, &rgb).map_err(out)?;
        }
        sink.finish().map_err(out)?;
        Ok(self.frames())
    }
}

/// Where the skills believe the ball to be, in the world frame (the marker sphere), when they
/// see it.
pub fn ball_estimate_world_m(view: &PeriodView<'_>) -> Option<[f64; 3]> {
    let e = view.ball_estimate;
    let base = view.robot.base_state();
    e.ball_seen.then(|| {
        let d = rotate(base.quaternion_wxyz, e.position_base_m);
        core::array::from_fn(|k| base.position_m[k] + d[k])
    })
}

/// Where frames go.
enum Sink {
    Gif(gif::Encoder<std::io::BufWriter<std::fs::File>>),
    Ffmpeg(std::process::Child),
}

impl Sink {
    fn gif(path: &Path) -> Result<Self, String> {
        let file = std::fs::File::create(path).map_err(|e| e.to_string())?;
        let (w, h) = FRAME_SIZE;
        let mut encoder = gif::Encoder::new(std::io::BufWriter::new(file), w as u16, h as u16, &[])
            .map_err(|e| e.to_string())?;
        encoder
            .set_repeat(gif::Repeat::Infinite)
            .map_err(|e| e.to_string())?;
        Ok(Self::Gif(encoder))
    }

    fn ffmpeg(path: &Path) -> Result<Self, String> {
        let (w, h) = FRAME_SIZE;
        Command::new("ffmpeg")
            .args(["-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24"])
            .args(["-s", &format!("{w}x{h}"), "-r", &FRAME_RATE_HZ.to_string(), "-i", "-"])
            .args(["-pix_fmt", "yuv420p"])
            .arg(path)
            .stdin(Stdio::piped())
            .spawn()
            .map(Self::Ffmpeg)
            .map_err(|e| {
                format!("writing .mp4 needs ffmpeg on PATH ({e}; Debian: apt-get install ffmpeg); .gif needs nothing")
            })
    }

    fn push(&mut self, k: usize, rgb: &[u8]) -> Result<(), String> {
        match self {
            Self::Gif(encoder) => {
                let (w, h) = FRAME_SIZE;
                let mut frame = gif::Frame::from_rgb_speed(w as u16, h as u16, rgb, 30);
                // GIF delays are in 1/100 s: 3 or 4 so that frame k starts at k/30 s.
                let at = |k: usize| (k as u64 * 100 + FRAME_RATE_HZ / 2) / FRAME_RATE_HZ;
                frame.delay = (at(k + 1) - at(k)) as u16;
                encoder.write_frame(&frame).map_err(|e| e.to_string())
            }
            Self::Ffmpeg(child) => child
                .stdin
                .as_mut()
                .ok_or("ffmpeg has no input")?
                .write_all(rgb)
                .map_err(|e| format!("ffmpeg: {e}")),
        }
    }

    fn finish(self) -> Result<(), String> {
        match self {
            Self::Gif(encoder) => encoder
                .into_inner()
                .and_then(|mut w| w.flush())
                .map_err(|e| e.to_string()),
            Self::Ffmpeg(mut child) => {
                drop(child.stdin.take());
                let status = child.wait().map_err(|e| e.to_string())?;
                status
                    .success()
                    .then_some(())
                    .ok_or_else(|| format!("ffmpeg failed ({status})"))
            }
        }
    }
}
