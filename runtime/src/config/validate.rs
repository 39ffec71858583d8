//! Allowed ranges of the daemon configuration's values, and where a value sits in its file.
//!
//! Ranges are set so that every accepted configuration runs the way its field says: a
//! threshold that faults at once (`tilt_limit_rad = -1`, `miss_limit = 0`), turns a check off
//! (`max_state_age_ns` of centuries) or stalls the loop (`physics_dt_s = 1e-9`: a million
//! physics steps per IO period, so the loop would not see SIGTERM for minutes) is refused with
//! the range it must lie in. The bounds are wide — a real robot's tuning lies well inside —
//! and each says why it is where it is.

use super::{DaemonConfig, RunLength, StandUpTrigger};
use crate::supervisor::SupervisorConfig;
use toml::de::{DeTable, DeValue};

/// A value outside its allowed range.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct Invalid {
    /// The field's path in the file (`supervisor.tilt_limit_rad`, `can.motors[3].gear_ratio`).
    pub field: String,
    /// The value and the allowed range.
    pub message: String,
}

/// `value` must lie in `[lo, hi]` (`unit` printed after the range).
fn range(field: &str, value: f64, lo: f64, hi: f64, unit: &str) -> Result<(), Invalid> {
    if value.is_finite() && (lo..=hi).contains(&value) {
        Ok(())
    } else {
        Err(Invalid {
            field: field.to_string(),
            message: format!("{value} is outside the allowed range [{lo}, {hi}]{unit}"),
        })
    }
}

/// An integer `value` must lie in `[lo, hi]`.
fn count(field: &str, value: u64, lo: u64, hi: u64, unit: &str) -> Result<(), Invalid> {
    if (lo..=hi).contains(&value) {
        Ok(())
    } else {
        Err(Invalid {
            field: field.to_string(),
            message: format!("{value} is outside the allowed range [{lo}, {hi}]{unit}"),
        })
    }
}

/// One IO period: the shortest meaningful interval for a watchdog.
const IO_PERIOD_NS: u64 = crate::schedule::BASE_TICK_NS;

/// Every range of the daemon configuration (the first value outside its range).
pub fn daemon(c: &DaemonConfig) -> Result<(), Invalid> {
    // A run of up to 10 days (a field deployment); the stand-up request within an hour.
    if let Some(RunLength::Seconds(s)) = c.duration_s {
        range(
            "duration_s",
            s,
            0.002,
            864_000.0,
            " s (or \"until_stopped\")",
        )?;
    }
    if let Some(StandUpTrigger::AfterSeconds(s)) = c.passive_s {
        range("passive_s", s, 0.0, 3600.0, " s (or \"operator\")")?;
    }
    // 5 m/s and 5 rad/s are beyond what any Go1/Go2 policy is trained to follow.
    for (i, &v) in c.user_command.iter().enumerate() {
        range(&format!("user_command[{i}]"), f64::from(v), -5.0, 5.0, "")?;
    }
    if let Some(cpu) = c.cpu {
        count("cpu", cpu as u64, 0, 1023, "")?;
    }
    // Start-up measurement: enough calls to see a maximum, few enough to start in seconds.
    count(
        "measure_calls",
        c.measure_calls as u64,
        1,
        100_000,
        " calls",
    )?;
    // Up to 1000: a bench can make any task set unschedulable on purpose.
    range("wcet_margin", c.wcet_margin, 1.0, 1000.0, "")?;
    // At least one high-level period of IO records; at most ~35 min of them (memory).
    count(
        "telemetry_capacity",
        c.telemetry_capacity as u64,
        64,
        1 << 20,
        " records",
    )?;
    range("stop_damping_s", c.stop_damping_s, 0.0, 10.0, " s")?;
    supervisor(&c.supervisor)?;
    #[cfg(feature = "sim")]
    sim(&c.sim)?;
    #[cfg(not(feature = "sim"))]
    if let Some((field, value)) = c.simulated_robot_option() {
        return Err(Invalid {
            field: field.into(),
            message: needs_simulator(value),
        });
    }
    if let Some(timeout) = c.can.reply_timeout_ns {
        count(
            "can.reply_timeout_ns",
            timeout,
            IO_PERIOD_NS,
            1_000_000_000,
            " ns",
        )?;
    }
    // RTPS ports are 7400 + 250 × domain + offsets, which must stay below 65536.
    count(
        "unitree.domain_id",
        u64::from(c.unitree.domain_id),
        0,
        231,
        "",
    )?;
    // Discovery of another rt/lowcmd writer takes well under a second on a LAN.
    range(
        "unitree.discovery_wait_s",
        c.unitree.discovery_wait_s,
        0.0,
        30.0,
        " s",
    )?;
    // The robot answers in milliseconds; a second per call is generous, 0 would never wait.
    range(
        "unitree.motion_switcher_timeout_s",
        c.unitree.motion_switcher_timeout_s,
        0.01,
        30.0,
        " s",
    )?;
    if let Some(s) = c.bench.emulator_stops_at_s {
        range("bench.emulator_stops_at_s", s, 0.0, 864_000.0, " s")?;
    }
    if let Some(s) = c.bench.panic_at_s {
        range("bench.panic_at_s", s, 0.0, 864_000.0, " s")?;
    }
    if let Some(stall) = &c.bench.stall {
        range("bench.stall.at_s", stall.at_s, 0.0, 864_000.0, " s")?;
        range("bench.stall.duration_s", stall.duration_s, 0.0, 10.0, " s")?;
    }
    for (i, swap) in c.bench.swaps.iter().enumerate() {
        range(
            &format!("bench.swaps[{i}].at_s"),
            swap.at_s,
            0.0,
            864_000.0,
            " s",
        )?;
    }
    c.ball_estimator.validate().map_err(|e| Invalid {
        field: "ball_estimator".into(),
        message: e.to_string(),
    })
}

fn supervisor(s: &SupervisorConfig) -> Result<(), Invalid> {
    // A state at least one IO period old is normal; one older than a second is a dead link.
    count(
        "supervisor.max_state_age_ns",
        s.max_state_age_ns,
        IO_PERIOD_NS,
        1_000_000_000,
        " ns",
    )?;
    // Below 0.05 rad (3°) a standing robot's sway faults; beyond 90° it is on its back.
    range(
        "supervisor.tilt_limit_rad",
        s.tilt_limit_rad,
        0.05,
        std::f64::consts::FRAC_PI_2,
        " rad",
    )?;
    count(
        "supervisor.miss_limit",
        u64::from(s.miss_limit),
        1,
        1000,
        " misses",
    )?;
    range(
        "supervisor.position_margin_rad",
        s.position_margin_rad,
        0.0,
        0.5,
        " rad",
    )?;
    range(
        "supervisor.torque_fault_ratio",
        s.torque_fault_ratio,
        1.0,
        10.0,
        "",
    )?;
    count(
        "supervisor.stand_up_duration_ns",
        s.stand_up_duration_ns,
        100_000_000,
        60_000_000_000,
        " ns",
    )?;
    range(
        "supervisor.stand_up_gains.kp_nm_rad",
        s.stand_up_gains.kp_nm_rad,
        0.0,
        500.0,
        " N·m/rad",
    )?;
    range(
        "supervisor.stand_up_gains.kd_nm_s_rad",
        s.stand_up_gains.kd_nm_s_rad,
        0.0,
        50.0,
        " N·m·s/rad",
    )?;
    count(
        "supervisor.gain_ramp_ns",
        s.gain_ramp_ns,
        0,
        10_000_000_000,
        " ns",
    )
}

#[cfg(feature = "sim")]
fn sim(s: &dribble_hal_sim::SimConfig) -> Result<(), Invalid> {
    // 0.1 ms … 2 ms, dividing the 2 ms IO period: PD runs at physics rate, and at 0.1 ms an IO
    // period is 20 physics steps (a Go2 steps ~30,000 times a second on one core).
    range("sim.physics_dt_s", s.physics_dt_s, 1e-4, 0.002, " s")?;
    let steps = IO_PERIOD_NS as f64 * 1e-9 / s.physics_dt_s;
    if (steps - steps.round()).abs() > 1e-6 {
        return Err(Invalid {
            field: "sim.physics_dt_s".into(),
            message: format!(
                "{} s does not divide the 2 ms IO period (PD runs at physics rate)",
                s.physics_dt_s
            ),
        });
    }
    range(
        "sim.start_offset_m[0]",
        s.start_offset_m[0],
        -100.0,
        100.0,
        " m",
    )?;
    range(
        "sim.start_offset_m[1]",
        s.start_offset_m[1],
        -100.0,
        100.0,
        " m",
    )?;
    range("sim.start_yaw_rad", s.start_yaw_rad, -7.0, 7.0, " rad")?;
    range(
        "sim.actuation.action_delay_s",
        s.actuation.action_delay_s,
        0.0,
        0.2,
        " s",
    )?;
    range("sim.ball.radius_m", s.ball.radius_m, 0.01, 0.5, " m")?;
    range("sim.ball.mass_kg", s.ball.mass_kg, 0.01, 10.0, " kg")?;
    range(
        "sim.ball.rolling_resistance",
        s.ball.rolling_resistance,
        0.0,
        1.0,
        "",
    )?;
    range(
        "sim.terrain_params.friction",
        s.terrain_params.friction,
        0.0,
        5.0,
        "",
    )?;
    range(
        "sim.terrain_params.tile_size_m",
        s.terrain_params.tile_size_m,
        1.0,
        100.0,
        " m",
    )?;
    range(
        "sim.detections.keep_probability",
        s.detections.keep_probability,
        0.0,
        1.0,
        "",
    )?;
    range(
        "sim.detections.latency_s",
        s.detections.latency_s,
        0.0,
        1.0,
        " s",
    )?;
    range(
        "sim.detections.frame_rate_hz",
        s.detections.frame_rate_hz,
        1.0,
        500.0,
        " Hz",
    )?;
    range(
        "sim.faults.state_delay_s",
        s.faults.state_delay_s,
        0.0,
        1.0,
        " s",
    )?;
    range(
        "sim.faults.command_loss_probability",
        s.faults.command_loss_probability,
        0.0,
        1.0,
        "",
    )
}

/// The byte offset of `field`'s value in the TOML `text` (a path as [`Invalid::field`] names
/// it), or `None` when the file does not set it (a default, or a command-line override).
pub fn locate(text: &str, field: &str) -> Option<usize> {
    let root = DeTable::parse(text).ok()?;
    let mut table: &DeTable = root.get_ref();
    let mut parts = field.split('.').peekable();
    while let Some(part) = parts.next() {
        let (key, index) = match part.split_once('[') {
            Some((key, rest)) => (key, rest.trim_end_matches(']').parse::<usize>().ok()),
            None => (part, None),
        };
        let mut value = table.get(key)?;
        if let Some(i) = index {
            value = value.get_ref().as_array()?.get(i)?;
        }
        if parts.peek().is_none() {
            return Some(value.span().start);
        }
        table = value.get_ref().as_table()?;
    }
    None
}

/// Why `value` cannot be used in a build without the simulator.
pub fn needs_simulator(value: &str) -> String {
    format!(
        "\"{value}\" needs the simulator; this dribble-rt is built without it (no `sim` feature)"
    )
}

/// The offset of a section this build cannot take, or of the robot named in the wrong place,
/// with a message (see the module docs of [`crate::config`]).
pub fn sections_of_this_build(text: &str) -> Option<(usize, String)> {
    if let Some(at) = locate(text, "sim.robot") {
        return Some((
            at,
            "sim.robot: the robot is named once, at the top of the file (`robot = \"go2\"`)".into(),
        ));
    }
    if cfg!(feature = "sim") {
        return None;
    }
    let onboard = |section: &str, what: &str| {
        locate(text, section).map(|at| {
            (
                at,
                format!(
                    "{section}: this dribble-rt is built without the simulator (no `sim` \
                     feature); an onboard configuration has no [{section}] section ({what})"
                ),
            )
        })
    };
    onboard("sim", "the simulated world")
        .or_else(|| onboard("bench", "the bench's fault injection"))
}

/// The offset of the first `nan` or `inf` literal in `text`, with a message: no field of the
/// configuration has a use for one.
pub fn non_finite_literal(text: &str) -> Option<(usize, String)> {
    let root = DeTable::parse(text).ok()?;
    fn scan(value: &toml::Spanned<DeValue>) -> Option<usize> {
        match value.get_ref() {
            DeValue::Float(f) => {
                let s = f.as_str();
                (s.contains("nan") || s.contains("inf")).then_some(value.span().start)
            }
            DeValue::Array(items) => items.iter().find_map(scan),
            DeValue::Table(table) => table.values().find_map(scan),
            _ => None,
        }
    }
    root.get_ref().values().find_map(scan).map(|at| {
        (
            at,
            "NaN and infinities are not allowed in a configuration".into(),
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn error(text: &str) -> String {
        DaemonConfig::parse(Path::new("cfg.toml"), text)
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn values_that_make_no_sense_are_refused_at_their_line_with_the_range() {
        let e = error("hal = \"sim\"\n[supervisor]\ntilt_limit_rad = -1.0\n");
        assert!(e.starts_with("cfg.toml:3:18: supervisor.tilt_limit_rad: -1 is outside the allowed range [0.05, 1.5707963267948966] rad"), "{e}");
        let e = error("[supervisor]\nmiss_limit = 0\n");
        assert!(
            e.starts_with(
                "cfg.toml:2:14: supervisor.miss_limit: 0 is outside the allowed range [1, 1000]"
            ),
            "{e}"
        );
        let e = error("[sim]\nphysics_dt_s = 1e-9\n");
        assert!(
            e.starts_with("cfg.toml:2:16: sim.physics_dt_s: 0.000000001 is outside"),
            "{e}"
        );
        let e = error("[supervisor]\nmax_state_age_ns = 18446744073709551615\n");
        assert!(e.starts_with("cfg.toml:2:20: supervisor.max_state_age_ns: 18446744073709551615 is outside the allowed range [2000000, 1000000000] ns"), "{e}");
        let e = error("[sim]\nphysics_dt_s = 0.0015\n");
        assert!(e.contains("does not divide the 2 ms IO period"), "{e}");
        let e = error("duration_s = -1\n");
        assert!(
            e.starts_with("cfg.toml:1:14: duration_s: -1 is outside"),
            "{e}"
        );
        let e = error("[supervisor]\ntorque_fault_ratio = nan\n");
        assert!(e.starts_with("cfg.toml:2:22: NaN and infinities"), "{e}");
        let e = error("duration_s = \"forever\"\n");
        assert!(
            e.contains("expected a number of seconds or \"until_stopped\""),
            "{e}"
        );
    }

    #[test]
    fn every_shipped_configuration_is_within_range() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("config");
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            DaemonConfig::load(&path).unwrap_or_else(|e| panic!("{e}"));
        }
        DaemonConfig::default().validate().unwrap();
    }

    #[test]
    fn a_field_is_located_through_tables_and_arrays_of_tables() {
        let text = "hal = \"can\"\n[can]\n[[can.motors]]\nbus = 0\n[[can.motors]]\nbus = 1\n";
        assert_eq!(locate(text, "hal"), Some(6));
        let at = locate(text, "can.motors[1].bus").unwrap();
        assert_eq!(&text[at..at + 1], "1");
        assert_eq!(locate(text, "supervisor.miss_limit"), None);
    }
}
