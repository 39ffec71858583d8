//! Equidistant ("f-theta") fisheye camera geometry, shared by the simulated cameras and the ball
//! estimator so both use exactly one projection.
//!
//! Frames: the camera's optical frame has z along the optical axis, x to the image right and y to
//! the image bottom. The mount places that frame in the robot's base frame (x forward, y left,
//! z up). A point at angle `theta` from the optical axis lands at radius `r = f·theta` from the
//! principal point, in the direction of its azimuth.
//!
//! The apparent diameter of a ball is defined as `f·alpha`, where `alpha = 2·asin(R/d)` is the
//! ball's angular diameter: the equidistant model maps angle to pixels at `f` pixels per radian
//! along the radius, so this is the diameter a detector measures along the radial direction.
//! The estimator inverts exactly this: `d = R / sin(alpha/2)`.

use crate::types::{BallDetection, CameraId};
use serde::{Deserialize, Serialize};

/// A rotation as a row-major 3×3 matrix.
pub type Matrix3 = [[f64; 3]; 3];

/// Multiply a 3×3 matrix by a vector.
pub fn mat_vec(m: &Matrix3, v: [f64; 3]) -> [f64; 3] {
    core::array::from_fn(|r| m[r][0] * v[0] + m[r][1] * v[1] + m[r][2] * v[2])
}

/// Multiply the transpose of a 3×3 matrix by a vector.
pub fn mat_t_vec(m: &Matrix3, v: [f64; 3]) -> [f64; 3] {
    core::array::from_fn(|c| m[0][c] * v[0] + m[1][c] * v[1] + m[2][c] * v[2])
}

/// Intrinsics of an equidistant fisheye camera.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FisheyeIntrinsics {
    /// Focal length, pixels per radian of incidence angle.
    pub focal_px: f64,
    /// Principal point (u, v), pixels.
    pub principal_point_px: [f64; 2],
    /// Image width, pixels.
    pub width_px: u32,
    /// Image height, pixels.
    pub height_px: u32,
    /// Full field of view of the lens, rad (240° for the downward head fisheye).
    pub field_of_view_rad: f64,
}

/// Where a camera sits on the robot.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraMount {
    /// Optical centre in the base frame, m.
    pub position_m: [f64; 3],
    /// Downward tilt of the optical axis from the base's forward axis, rad (0 looks forward,
    /// π/2 straight down).
    pub pitch_down_rad: f64,
}

impl CameraMount {
    /// Rotation taking optical-frame vectors to base-frame vectors.
    pub fn rotation_base_from_camera(&self) -> Matrix3 {
        // Looking forward: optical z = base x, optical x = base −y, optical y = base −z. Tilting
        // down by p turns the optical axis towards base −z.
        let (s, c) = self.pitch_down_rad.sin_cos();
        let z_axis = [c, 0.0, -s];
        let x_axis = [0.0, -1.0, 0.0];
        let y_axis = [-s, 0.0, -c];
        // Columns are the optical axes expressed in the base frame.
        [
            [x_axis[0], y_axis[0], z_axis[0]],
            [x_axis[1], y_axis[1], z_axis[1]],
            [x_axis[2], y_axis[2], z_axis[2]],
        ]
    }
}

/// One camera: which, where, and how it projects.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraModel {
    /// Which camera.
    pub id: CameraId,
    /// Lens and sensor.
    pub intrinsics: FisheyeIntrinsics,
    /// Pose on the robot.
    pub mount: CameraMount,
}

/// Where a point lands on the image.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Projection {
    /// Pixel (u, v).
    pub pixel: [f64; 2],
    /// Angle from the optical axis, rad.
    pub incidence_rad: f64,
}

impl CameraModel {
    /// The head cameras of a Go2-class robot with the defaults documented in the README: a front
    /// camera (848×480, f = 420 px, 140° lens, tilted 0.3 rad down) and a downward 240° fisheye
    /// (1280×1024, f = 270 px, tilted 1.4 rad down).
    pub fn head_cameras() -> [CameraModel; 2] {
        [
            CameraModel {
                id: CameraId::Front,
                intrinsics: FisheyeIntrinsics {
                    focal_px: 420.0,
                    principal_point_px: [424.0, 240.0],
                    width_px: 848,
                    height_px: 480,
                    field_of_view_rad: 140f64.to_radians(),
                },
                mount: CameraMount {
                    position_m: [0.32, 0.0, 0.04],
                    pitch_down_rad: 0.3,
                },
            },
            CameraModel {
                id: CameraId::Bottom,
                intrinsics: FisheyeIntrinsics {
                    focal_px: 270.0,
                    principal_point_px: [640.0, 512.0],
                    width_px: 1280,
                    height_px: 1024,
                    field_of_view_rad: 240f64.to_radians(),
                },
                mount: CameraMount {
                    position_m: [0.30, 0.0, -0.06],
                    pitch_down_rad: 1.4,
                },
            },
        ]
    }

    /// Project a point given in the optical frame. `None` outside the lens's field of view or
    /// the sensor.
    pub fn project_camera_point(&self, p: [f64; 3]) -> Option<Projection> {
        let rho = (p[0] * p[0] + p[1] * p[1]).sqrt();
        let theta = rho.atan2(p[2]);
        if !theta.is_finite() || theta > 0.5 * self.intrinsics.field_of_view_rad {
            return None;
        }
        let r = self.intrinsics.focal_px * theta;
        let (dir_u, dir_v) = if rho > 0.0 {
            (p[0] / rho, p[1] / rho)
        } else {
            (0.0, 0.0)
        };
        let [cu, cv] = self.intrinsics.principal_point_px;
        let pixel = [cu + r * dir_u, cv + r * dir_v];
        let inside = pixel[0] >= 0.0
            && pixel[1] >= 0.0
            && pixel[0] < f64::from(self.intrinsics.width_px)
            && pixel[1] < f64::from(self.intrinsics.height_px);
        inside.then_some(Projection {
            pixel,
            incidence_rad: theta,
        })
    }

    /// The unit ray (optical frame) through a pixel. Inverse of [`Self::project_camera_point`].
    pub fn unproject(&self, pixel: [f64; 2]) -> [f64; 3] {
        let [cu, cv] = self.intrinsics.principal_point_px;
        let du = pixel[0] - cu;
        let dv = pixel[1] - cv;
        let r = (du * du + dv * dv).sqrt();
        let theta = r / self.intrinsics.focal_px;
        if r == 0.0 {
            return [0.0, 0.0, 1.0];
        }
        let s = theta.sin();
        [s * du / r, s * dv / r, theta.cos()]
    }

    /// A base-frame point expressed in the optical frame.
    pub fn base_to_camera(&self, p_base: [f64; 3]) -> [f64; 3] {
        let r = self.mount.rotation_base_from_camera();
        let t = self.mount.position_m;
        mat_t_vec(&r, [p_base[0] - t[0], p_base[1] - t[1], p_base[2] - t[2]])
    }

    /// An optical-frame vector expressed in the base frame (rotation only).
    pub fn camera_direction_to_base(&self, v_camera: [f64; 3]) -> [f64; 3] {
        mat_vec(&self.mount.rotation_base_from_camera(), v_camera)
    }

    /// Apparent diameter (pixels) of a ball of radius `radius_m` whose centre is `distance_m`
    /// from the optical centre: `f · 2 asin(R/d)`.
    pub fn apparent_diameter_px(&self, radius_m: f64, distance_m: f64) -> f64 {
        let ratio = (radius_m / distance_m).clamp(0.0, 1.0);
        self.intrinsics.focal_px * 2.0 * ratio.asin()
    }

    /// Distance (m) to a ball of radius `radius_m` whose image is `diameter_px` across: the
    /// inverse of [`Self::apparent_diameter_px`], `d = R / sin(alpha/2)`.
    pub fn distance_from_diameter_m(&self, radius_m: f64, diameter_px: f64) -> f64 {
        let half_angle = 0.5 * diameter_px / self.intrinsics.focal_px;
        radius_m / half_angle.sin()
    }
}

/// The detection a perfect detector would report for a ball at `ball_in_base_m`, or `None`
/// outside the field of view: the simulated cameras add their noise to it, and the daemon times
/// the ball estimator on it at start-up (no simulator needed).
pub fn ideal_detection(
    camera: &CameraModel,
    capture_stamp_ns: u64,
    ball_in_base_m: [f64; 3],
    ball_radius_m: f64,
) -> Option<BallDetection> {
    let p = camera.base_to_camera(ball_in_base_m);
    let distance = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
    if distance <= ball_radius_m {
        return None;
    }
    let projection = camera.project_camera_point(p)?;
    Some(BallDetection {
        capture_stamp_ns,
        camera: camera.id,
        center_px: projection.pixel,
        diameter_px: camera.apparent_diameter_px(ball_radius_m, distance),
        confidence: 1.0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotation_is_orthonormal_and_forward_camera_looks_forward() {
        let cams = CameraModel::head_cameras();
        for cam in cams {
            let r = cam.mount.rotation_base_from_camera();
            for i in 0..3 {
                for j in 0..3 {
                    let dot: f64 = (0..3).map(|k| r[k][i] * r[k][j]).sum();
                    let expect = if i == j { 1.0 } else { 0.0 };
                    assert!((dot - expect).abs() < 1e-12);
                }
            }
        }
        let mut forward = cams[0];
        forward.mount.pitch_down_rad = 0.0;
        assert_eq!(
            forward.camera_direction_to_base([0.0, 0.0, 1.0]),
            [1.0, 0.0, 0.0]
        );
        // Image right is the robot's right (−y); image down is the robot's down (−z).
        assert_eq!(
            forward.camera_direction_to_base([1.0, 0.0, 0.0]),
            [0.0, -1.0, 0.0]
        );
        assert_eq!(
            forward.camera_direction_to_base([0.0, 1.0, 0.0]),
            [0.0, 0.0, -1.0]
        );
    }

    #[test]
    fn project_unproject_round_trip() {
        for cam in CameraModel::head_cameras() {
            for i in 0..50 {
                let theta = 0.02 * f64::from(i) * 0.5 * cam.intrinsics.field_of_view_rad;
                let phi = 0.37 * f64::from(i);
                let ray = [
                    theta.sin() * phi.cos(),
                    theta.sin() * phi.sin(),
                    theta.cos(),
                ];
                if let Some(p) =
                    cam.project_camera_point([2.0 * ray[0], 2.0 * ray[1], 2.0 * ray[2]])
                {
                    let back = cam.unproject(p.pixel);
                    for k in 0..3 {
                        assert!((back[k] - ray[k]).abs() < 1e-9, "{back:?} vs {ray:?}");
                    }
                }
            }
        }
    }

    #[test]
    fn diameter_range_model_inverts_exactly() {
        let cam = CameraModel::head_cameras()[1];
        for d in [0.2, 0.5, 1.0, 2.0, 3.0] {
            let px = cam.apparent_diameter_px(0.0889, d);
            assert!((cam.distance_from_diameter_m(0.0889, px) - d).abs() < 1e-12);
        }
    }
}
