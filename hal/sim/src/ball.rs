//! The ball: a size-3 football as in DribbleBot (radius 0.0889 m, mass 0.318 kg), modelled as a
//! hollow shell, with rolling resistance and aerodynamic drag applied as forces at its centre.
//!
//! MuJoCo's point contacts give a rolling sphere no resistance at all, and its rolling friction
//! depends on the soft-contact parameters; an explicit force makes the deceleration exactly what
//! is configured. For a shell (I = 2/3 m R²) rolling without slipping, a horizontal force F at the
//! centre decelerates it by a = F / (m + I/R²) = 0.6 F / m, so rolling resistance
//! F = c_rr m g gives a = 0.6 c_rr g and a ball launched at v stops after v² / (1.2 c_rr g).

use serde::{Deserialize, Serialize};

/// Ball parameters.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BallParams {
    /// Radius, m.
    pub radius_m: f64,
    /// Mass, kg.
    pub mass_kg: f64,
    /// Rolling-resistance coefficient (force / weight), dimensionless. 0.05 is short grass or
    /// carpet-like.
    pub rolling_resistance: f64,
    /// Quadratic drag: F = drag_coefficient_kg_m · |v| · v (½ ρ C_d A = 0.0069 for air).
    pub drag_coefficient_kg_m: f64,
    /// Contact friction with ground and robot.
    pub friction: f64,
}

impl Default for BallParams {
    fn default() -> Self {
        Self {
            radius_m: 0.0889,
            #[allow(clippy::approx_constant, reason = "DribbleBot's ball mass, not 1/π")]
            mass_kg: 0.318,
            rolling_resistance: 0.05,
            drag_coefficient_kg_m: 0.5 * 1.2 * 0.47 * std::f64::consts::PI * 0.0889 * 0.0889,
            friction: 0.7,
        }
    }
}

/// Below this speed the resistance force fades linearly to zero, so a resting ball is not
/// pushed around by a force of constant magnitude and changing direction.
const REST_SPEED_M_S: f64 = 0.02;

impl BallParams {
    /// The resistance force (N, world frame) on a ball moving at `velocity_m_s`, when it
    /// touches the ground. Rolling resistance acts in the ground plane (velocity direction);
    /// drag always.
    pub fn resistance_force_n(&self, velocity_m_s: [f64; 3], on_ground: bool) -> [f64; 3] {
        let speed = velocity_m_s.iter().map(|v| v * v).sum::<f64>().sqrt();
        if speed == 0.0 {
            return [0.0; 3];
        }
        let rolling = if on_ground {
            self.rolling_resistance * self.mass_kg * 9.81 * (speed / REST_SPEED_M_S).min(1.0)
        } else {
            0.0
        };
        let drag = self.drag_coefficient_kg_m * speed * speed;
        let magnitude = rolling + drag;
        core::array::from_fn(|k| -magnitude * velocity_m_s[k] / speed)
    }

    /// Distance (m) a ball rolling at `speed_m_s` on level ground travels before it stops,
    /// from rolling resistance alone (drag neglected): v² / (1.2 c_rr g).
    pub fn rolling_stop_distance_m(&self, speed_m_s: f64) -> f64 {
        speed_m_s * speed_m_s / (1.2 * self.rolling_resistance * 9.81)
    }
}
