//! Offscreen pictures of the simulated scene (feature `render`): MuJoCo's own renderer on an
//! EGL pbuffer (Mesa's software device on a machine without a GPU, so it works headless), a
//! camera tracking the robot's base from behind and above, and an optional marker sphere (the
//! ball estimate). The scene is loaded again from the same MJCF as the run's simulator, and
//! each frame sets its joint coordinates from a recorded `qpos`.

use super::{SimConfig, generated_scene, mjcf};
use dribble_hal::HalError;
use mujoco_rs::prelude::{MjData, MjModel, MjtGeom, MjtObjBase, MjvCamera};
use mujoco_rs::renderer::MjRenderer;
use std::sync::Arc;

/// Camera distance from the base, m.
pub const CAMERA_DISTANCE_M: f64 = 2.2;
/// Camera azimuth, degrees (MuJoCo's convention; 135 looks from behind-left).
pub const CAMERA_AZIMUTH_DEG: f64 = 135.0;
/// Camera elevation, degrees (negative: from above).
pub const CAMERA_ELEVATION_DEG: f64 = -20.0;
/// Diameter of the marker sphere, m.
pub const MARKER_DIAMETER_M: f64 = 0.22;

fn render_error(what: &str, e: impl std::fmt::Display) -> HalError {
    HalError::Simulator(format!("offscreen rendering: {what}: {e}"))
}

/// Renders frames of one scene.
pub struct SceneRenderer {
    data: MjData<Arc<MjModel>>,
    renderer: MjRenderer,
    width: u32,
    height: u32,
}

impl SceneRenderer {
    /// The scene of `config` (generated, or its `mjcf` file) at `width` × `height` pixels.
    pub fn new(config: &SimConfig, width: u32, height: u32) -> Result<Self, HalError> {
        let model = match &config.mjcf {
            None => MjModel::from_xml_string(&generated_scene(config)),
            Some(path) => MjModel::from_xml(path),
        }
        .map_err(|e| render_error("scene", format!("{e:?}")))?;
        let base = model
            .name_to_id(MjtObjBase::mjOBJ_BODY, mjcf::BASE_BODY)
            .ok_or_else(|| render_error("scene", "no body named base"))?;
        let mut camera = MjvCamera::new_tracking(base);
        camera.distance = CAMERA_DISTANCE_M;
        camera.azimuth = CAMERA_AZIMUTH_DEG;
        camera.elevation = CAMERA_ELEVATION_DEG;
        let renderer = MjRenderer::builder()
            .width(width)
            .height(height)
            .num_visual_user_geom(1)
            .camera(camera)
            .build(&model)
            .map_err(|e| {
                render_error(
                    "no OpenGL context (EGL with Mesa: Debian's libegl1 and libgl1-mesa-dri)",
                    e,
                )
            })?;
        Ok(Self {
            data: MjData::new(Arc::new(model)),
            renderer,
            width,
            height,
        })
    }

    /// Frame size, pixels.
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// Generalised coordinates of the scene (the length of a frame's `qpos`).
    pub fn qpos_len(&self) -> usize {
        self.data.qpos().len()
    }

    /// Picture the scene at `qpos` (the simulator's generalised coordinates), with a marker at
    /// `marker_m` (world) when given: RGB, rows from the top.
    pub fn frame(&mut self, qpos: &[f64], marker_m: Option<[f64; 3]>) -> Result<Vec<u8>, HalError> {
        let coordinates = self.data.qpos_mut();
        if coordinates.len() != qpos.len() {
            return Err(render_error(
                "frame",
                format!(
                    "{} coordinates given, the scene has {}",
                    qpos.len(),
                    coordinates.len()
                ),
            ));
        }
        coordinates.copy_from_slice(qpos);
        self.data.forward();
        self.renderer
            .sync_data(&mut self.data)
            .map_err(|e| render_error("scene update", e))?;
        let user = self.renderer.user_scene_mut();
        user.clear_geom();
        if let Some(p) = marker_m {
            // SAFETY: a sphere needs no object id; the user scene has room for one geom.
            unsafe {
                user.create_geom(
                    MjtGeom::mjGEOM_SPHERE,
                    Some([MARKER_DIAMETER_M / 2.0, 0.0, 0.0]),
                    Some(p),
                    None,
                    Some([0.1, 0.4, 1.0, 0.45]),
                );
            }
        }
        self.renderer
            .render()
            .map_err(|e| render_error("render", e))?;
        // The renderer has already turned OpenGL's bottom-up rows round.
        self.renderer
            .rgb_flat()
            .map(<[u8]>::to_vec)
            .ok_or_else(|| render_error("render", "no RGB buffer"))
    }
}
