//! MJCF for the simulated scene, generated from the robot specification so the model and the
//! safety limits come from one table of facts.
//!
//! Collision filtering: terrain (contype 1), robot (contype 2, collides with terrain and ball,
//! not with itself), ball (contype 4, collides with both). Self-collision is off: the
//! controllers never fold the legs into each other, and it costs a third of the step time.

use super::ball::BallParams;
use super::terrain::Terrain;
use dribble_hal::robot::{Inertial, RobotSpec};
use std::fmt::Write;

/// Name of the robot's floating base body in generated models and required in user models.
pub const BASE_BODY: &str = "base";
/// Geom group of terrain geoms, so ray casts can see the ground alone.
pub const TERRAIN_GROUP: usize = 1;
/// Name of the ball body.
pub const BALL_BODY: &str = "ball";

/// Mirror an inertial across the robot's sagittal plane (y → −y) and/or frontal plane
/// (x → −x). A reflection M maps R to M R M, i.e. flips the quaternion components whose axes
/// are not the reflected one: mirroring y negates x and z; mirroring x negates y and z.
fn mirrored(inertial: &Inertial, mirror_y: bool, mirror_x: bool) -> Inertial {
    let mut out = *inertial;
    if mirror_y {
        out.com_m[1] = -out.com_m[1];
        let q = out.principal_axes_wxyz;
        out.principal_axes_wxyz = [q[0], -q[1], q[2], -q[3]];
    }
    if mirror_x {
        out.com_m[0] = -out.com_m[0];
        let q = out.principal_axes_wxyz;
        out.principal_axes_wxyz = [q[0], q[1], -q[2], -q[3]];
    }
    out
}

fn write_inertial(out: &mut String, indent: &str, i: &Inertial) {
    let [x, y, z] = i.com_m;
    let [qw, qx, qy, qz] = i.principal_axes_wxyz;
    let [ix, iy, iz] = i.principal_inertia_kg_m2;
    let _ = writeln!(
        out,
        "{indent}<inertial pos=\"{x} {y} {z}\" quat=\"{qw} {qx} {qy} {qz}\" mass=\"{}\" diaginertia=\"{ix} {iy} {iz}\"/>",
        i.mass_kg
    );
}

/// The robot's `<body>` tree, legs in SDK order (so `qpos[7..19]` is SDK order too).
pub fn write_robot(out: &mut String, spec: &RobotSpec, base_pos_m: [f64; 3]) {
    let [bx, by, bz] = base_pos_m;
    let _ = writeln!(
        out,
        "    <body name=\"{BASE_BODY}\" pos=\"{bx} {by} {bz}\">"
    );
    out.push_str("      <freejoint name=\"floating_base\"/>\n");
    write_inertial(out, "      ", &spec.base);
    let [lx, ly, lz] = spec.base_box_m;
    let _ = writeln!(
        out,
        "      <geom name=\"base_box\" class=\"robot\" type=\"box\" size=\"{} {} {}\"/>",
        0.5 * lx,
        0.5 * ly,
        0.5 * lz
    );
    let head_x = 0.5 * lx + 0.105;
    let _ = writeln!(
        out,
        "      <geom name=\"head\" class=\"robot\" type=\"sphere\" size=\"0.047\" pos=\"{head_x} 0 -0.06\"/>"
    );
    let [ix, iy, iz] = spec.imu_position_m;
    let _ = writeln!(out, "      <site name=\"imu\" pos=\"{ix} {iy} {iz}\"/>");
    for (leg, origin) in spec.hip_origin_m.iter().enumerate() {
        let name = dribble_hal::robot::LEG_NAMES[leg];
        let right = origin[1] < 0.0;
        let rear = origin[0] < 0.0;
        let side = if right { -1.0 } else { 1.0 };
        let [hx, hy, hz] = *origin;
        let j = |part: &str| {
            spec.joint_names[leg * 3
                + match part {
                    "hip" => 0,
                    "thigh" => 1,
                    _ => 2,
                }]
        };
        let range = |k: usize| {
            (
                spec.position_min_rad[leg * 3 + k],
                spec.position_max_rad[leg * 3 + k],
            )
        };
        let _ = writeln!(
            out,
            "      <body name=\"{name}_hip\" pos=\"{hx} {hy} {hz}\">"
        );
        write_inertial(out, "        ", &mirrored(&spec.hip, right, rear));
        let (lo, hi) = range(0);
        let _ = writeln!(
            out,
            "        <joint name=\"{}\" class=\"leg\" axis=\"1 0 0\" range=\"{lo} {hi}\"/>",
            j("hip")
        );
        let _ = writeln!(
            out,
            "        <geom class=\"robot\" type=\"cylinder\" size=\"0.046 0.02\" pos=\"0 {} 0\" quat=\"0.707107 0.707107 0 0\"/>",
            side * 0.08
        );
        let _ = writeln!(
            out,
            "        <body name=\"{name}_thigh\" pos=\"0 {} 0\">",
            side * spec.thigh_offset_y_m
        );
        write_inertial(out, "          ", &mirrored(&spec.thigh, right, false));
        let (lo, hi) = range(1);
        let _ = writeln!(
            out,
            "          <joint name=\"{}\" class=\"leg\" axis=\"0 1 0\" range=\"{lo} {hi}\"/>",
            j("thigh")
        );
        let tl = spec.thigh_length_m;
        let _ = writeln!(
            out,
            "          <geom class=\"robot\" type=\"box\" size=\"0.017 0.01225 {}\" pos=\"0 0 {}\"/>",
            0.5 * tl,
            -0.5 * tl
        );
        let _ = writeln!(
            out,
            "          <body name=\"{name}_calf\" pos=\"0 0 {}\">",
            -tl
        );
        write_inertial(out, "            ", &mirrored(&spec.calf, right, false));
        let (lo, hi) = range(2);
        let _ = writeln!(
            out,
            "            <joint name=\"{}\" class=\"leg\" axis=\"0 1 0\" range=\"{lo} {hi}\"/>",
            j("calf")
        );
        let cl = spec.calf_length_m;
        let _ = writeln!(
            out,
            "            <geom class=\"robot\" type=\"capsule\" size=\"0.012\" fromto=\"0.008 0 -0.01 0.01 0 {}\"/>",
            -(cl - 0.06)
        );
        let _ = writeln!(
            out,
            "            <geom name=\"{name}_foot\" class=\"foot\" type=\"sphere\" size=\"{}\" pos=\"-0.002 0 {}\"/>",
            spec.foot_radius_m, -cl
        );
        out.push_str("          </body>\n        </body>\n      </body>\n");
    }
    out.push_str("    </body>\n");
}

/// The `<default>` classes every generated scene uses.
pub fn write_defaults(out: &mut String, spec: &RobotSpec, terrain_friction: f64) {
    let _ = write!(
        out,
        r#"  <default>
    <default class="terrain">
      <geom group="{TERRAIN_GROUP}" contype="1" conaffinity="0" condim="3" friction="{terrain_friction} 0.005 0.0001" rgba="0.45 0.5 0.45 1"/>
    </default>
    <default class="robot">
      <geom contype="2" conaffinity="1" condim="3" friction="0.6 0.005 0.0001" rgba="0.2 0.2 0.25 1"/>
    </default>
    <default class="foot">
      <geom contype="2" conaffinity="1" condim="3" friction="0.8 0.005 0.0001" priority="1" rgba="0.1 0.1 0.1 1"/>
    </default>
    <default class="leg">
      <joint armature="{}" damping="{}" frictionloss="{}" limited="true"/>
    </default>
    <default class="ball">
      <geom contype="4" conaffinity="3" condim="3" priority="2" rgba="0.9 0.4 0.1 1"/>
    </default>
  </default>
"#,
        spec.armature_kg_m2, spec.joint_damping_nm_s_rad, spec.joint_friction_nm
    );
}

/// The ball body: a hollow shell (I = 2/3 m R²), a free joint, starting at `pos_m`.
pub fn write_ball(out: &mut String, ball: &BallParams, pos_m: [f64; 3]) {
    let [x, y, z] = pos_m;
    let inertia = 2.0 / 3.0 * ball.mass_kg * ball.radius_m * ball.radius_m;
    let _ = write!(
        out,
        r#"    <body name="{BALL_BODY}" pos="{x} {y} {z}">
      <freejoint name="ball_free"/>
      <inertial pos="0 0 0" mass="{}" diaginertia="{inertia} {inertia} {inertia}"/>
      <geom name="ball" class="ball" type="sphere" size="{}" friction="{} 0.005 0.0001"/>
    </body>
"#,
        ball.mass_kg, ball.radius_m, ball.friction
    );
}

/// A complete scene: options, defaults, terrain, ball, and the robot.
pub fn scene(
    spec: &RobotSpec,
    terrain: &Terrain,
    ball: &BallParams,
    physics_dt_s: f64,
    base_pos_m: [f64; 3],
    ball_pos_m: [f64; 3],
) -> String {
    let mut out = String::with_capacity(64 * 1024);
    let _ = writeln!(
        out,
        "<mujoco model=\"dribble_{}_{}\">",
        spec.kind.name(),
        terrain.kind.name()
    );
    // Joint ranges are in radians (MJCF's default unit is degrees).
    out.push_str("  <compiler angle=\"radian\" autolimits=\"true\"/>\n");
    // Newton converges in a few iterations on these small contact sets: capping it at 10 (line
    // search 6) changes nothing measurable in the trajectories and saves a quarter of the step.
    let _ = writeln!(
        out,
        "  <option timestep=\"{physics_dt_s}\" integrator=\"implicitfast\" gravity=\"0 0 -9.81\" iterations=\"10\" ls_iterations=\"6\"/>"
    );
    out.push_str("  <size memory=\"20M\"/>\n");
    write_defaults(&mut out, spec, terrain.params.friction);
    out.push_str("  <asset>\n");
    terrain.write_assets(&mut out);
    out.push_str("  </asset>\n  <worldbody>\n");
    out.push_str("    <light pos=\"0 0 5\" dir=\"0 0 -1\" directional=\"true\"/>\n");
    terrain.write_geoms(&mut out);
    write_ball(&mut out, ball, ball_pos_m);
    write_robot(&mut out, spec, base_pos_m);
    out.push_str("  </worldbody>\n</mujoco>\n");
    out
}
