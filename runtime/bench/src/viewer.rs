//! `dribble-rt run --view`: a window on a sim run, in real time, the camera following the
//! robot and the ball estimate drawn (the recording's renderer and marker).
//!
//! The daemon's loop never waits for the window. At each frame time (30 frames/s) it copies
//! the scene's coordinates into a slot reserved before the start, and only if the viewer
//! thread is not reading that slot at the moment (then the frame is skipped). The viewer
//! thread renders the slot offscreen with MuJoCo (EGL) and shows it in an X11 window
//! (minifb). Closing the window ends the run, as Ctrl-C does.

use crate::PeriodView;
use crate::recording::{FRAME_RATE_HZ, ball_estimate_world_m};
use dribble_hal_sim::SimConfig;
use dribble_hal_sim::render::SceneRenderer;
use minifb::{Window, WindowOptions};
use std::ops::ControlFlow;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, TryLockError, mpsc};
use std::thread::JoinHandle;
use std::time::Duration;

/// Window size, pixels.
pub const VIEW_SIZE: (usize, usize) = (640, 480);
/// The window's title.
pub const TITLE: &str = "dribble-rt";

/// Why the viewer could not open or failed.
#[derive(Debug, thiserror::Error)]
pub enum ViewError {
    /// No display to open a window on.
    #[error(
        "--view: no display (DISPLAY is not set); the viewer opens an X11 window. Without a \
         display, `--record FILE.gif` renders the run offscreen"
    )]
    NoDisplay,
    /// The window could not be opened or updated.
    #[error("--view: the window on {display}: {message}")]
    Window {
        /// `DISPLAY`.
        display: String,
        /// What failed.
        message: String,
    },
    /// The offscreen renderer failed.
    #[error("--view: {0}")]
    Render(#[from] dribble_hal::HalError),
    /// The viewer thread ended without a word.
    #[error("--view: the viewer thread stopped unexpectedly")]
    Thread,
}

/// The scene of one frame, handed from the loop to the viewer thread.
struct Slot {
    qpos: Vec<f64>,
    estimate_m: Option<[f64; 3]>,
    fresh: bool,
}

struct Shared {
    slot: Mutex<Slot>,
    /// The window was closed.
    closed: AtomicBool,
    /// The run is over.
    stop: AtomicBool,
}

/// An open viewer.
pub struct Viewer {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<Result<(), ViewError>>>,
    frames_due: u64,
}

impl Viewer {
    /// Open the window on `config`'s scene. Returns once the window shows (or failed to), so a
    /// machine without a display or OpenGL fails before the run starts.
    pub fn open(config: &SimConfig) -> Result<Self, ViewError> {
        let display = std::env::var("DISPLAY").unwrap_or_default();
        if display.is_empty() {
            return Err(ViewError::NoDisplay);
        }
        let (ready_tx, ready_rx) = mpsc::sync_channel(1);
        let config = config.clone();
        let shared = Arc::new(Shared {
            slot: Mutex::new(Slot {
                qpos: Vec::new(),
                estimate_m: None,
                fresh: false,
            }),
            closed: AtomicBool::new(false),
            stop: AtomicBool::new(false),
        });
        let theirs = Arc::clone(&shared);
        let thread = std::thread::Builder::new()
            .name("dribble-view".into())
            .spawn(move || show(&config, &display, &theirs, ready_tx))
            .map_err(|_| ViewError::Thread)?;
        let qpos_len = match ready_rx.recv() {
            Ok(Ok(len)) => len,
            Ok(Err(e)) => {
                let _ = thread.join();
                return Err(e);
            }
            Err(_) => {
                return Err(thread
                    .join()
                    .ok()
                    .and_then(Result::err)
                    .unwrap_or(ViewError::Thread));
            }
        };
        if let Ok(mut slot) = shared.slot.lock() {
            slot.qpos = vec![0.0; qpos_len];
        }
        Ok(Self {
            shared,
            thread: Some(thread),
            frames_due: 0,
        })
    }

    /// After each IO period: hand over the scene when a frame is due; `Break` once the window
    /// was closed.
    pub fn observe(&mut self, view: &PeriodView<'_>) -> ControlFlow<()> {
        if self.shared.closed.load(Ordering::Relaxed) {
            return ControlFlow::Break(());
        }
        let frame_ns = (self.frames_due + 1) * 1_000_000_000 / FRAME_RATE_HZ;
        if view.now_ns < frame_ns {
            return ControlFlow::Continue(());
        }
        self.frames_due = view.now_ns * FRAME_RATE_HZ / 1_000_000_000;
        match self.shared.slot.try_lock() {
            Ok(mut slot) => {
                let qpos = view.robot.qpos();
                if slot.qpos.len() == qpos.len() {
                    slot.qpos.copy_from_slice(qpos);
                    slot.estimate_m = ball_estimate_world_m(view);
                    slot.fresh = true;
                }
            }
            Err(TryLockError::WouldBlock | TryLockError::Poisoned(_)) => {}
        }
        ControlFlow::Continue(())
    }

    /// Close the window; the viewer thread's error, if it had one.
    pub fn close(mut self) -> Result<(), ViewError> {
        self.shared.stop.store(true, Ordering::Relaxed);
        match self.thread.take().map(JoinHandle::join) {
            Some(Ok(result)) => result,
            Some(Err(_)) => Err(ViewError::Thread),
            None => Ok(()),
        }
    }
}

impl Drop for Viewer {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// The viewer thread: open the renderer and the window (reporting the scene's `qpos` length,
/// or the error, on `ready`), then show every fresh frame until the run ends or the window is
/// closed.
fn show(
    config: &SimConfig,
    display: &str,
    shared: &Shared,
    ready: mpsc::SyncSender<Result<usize, ViewError>>,
) -> Result<(), ViewError> {
    let window_error = |e: minifb::Error| ViewError::Window {
        display: display.to_string(),
        message: e.to_string(),
    };
    let (w, h) = VIEW_SIZE;
    let opened = SceneRenderer::new(config, w as u32, h as u32)
        .map_err(ViewError::from)
        .and_then(|renderer| {
            let mut window =
                Window::new(TITLE, w, h, WindowOptions::default()).map_err(window_error)?;
            window.set_position(0, 0);
            window.set_target_fps(FRAME_RATE_HZ as usize * 2);
            Ok((renderer, window))
        });
    let (mut renderer, mut window) = match opened {
        Ok(opened) => {
            let _ = ready.send(Ok(opened.0.qpos_len()));
            opened
        }
        Err(e) => {
            let _ = ready.send(Err(e));
            return Ok(());
        }
    };
    let mut pixels = vec![0u32; w * h];
    let mut qpos = vec![0.0; renderer.qpos_len()];
    while !shared.stop.load(Ordering::Relaxed) {
        if !window.is_open() {
            shared.closed.store(true, Ordering::Relaxed);
            return Ok(());
        }
        let estimate_m = match shared.slot.lock() {
            Ok(mut slot) if slot.fresh => {
                slot.fresh = false;
                qpos.copy_from_slice(&slot.qpos);
                Some(slot.estimate_m)
            }
            _ => None,
        };
        match estimate_m {
            Some(estimate_m) => {
                let rgb = renderer.frame(&qpos, estimate_m)?;
                for (p, c) in pixels.iter_mut().zip(rgb.chunks_exact(3)) {
                    *p = u32::from(c[0]) << 16 | u32::from(c[1]) << 8 | u32::from(c[2]);
                }
                window
                    .update_with_buffer(&pixels, w, h)
                    .map_err(window_error)?;
            }
            None => {
                window.update();
                std::thread::sleep(Duration::from_millis(5));
            }
        }
    }
    Ok(())
}
