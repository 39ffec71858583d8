//! MIT-mode frames against the project's reference frames (inline in this file, ranges
//! P ±12.5, V ±65, KP 0..500, KD 0..5, T ±18) and the codec's edge cases.

use dribble_hal_can::mit::{
    float_to_uint, pack_command, pack_reply, uint_to_float, unpack_command, unpack_reply,
};
use dribble_hal_can::{CanError, MitCommand, MitRanges, MitReply, ReplyExtra, SpecialFrame};
use proptest::prelude::*;

const R: MitRanges = MitRanges::MINI_CHEETAH;

fn cmd(p: f64, v: f64, kp: f64, kd: f64, t: f64) -> MitCommand {
    MitCommand {
        position_rad: p,
        velocity_rad_s: v,
        kp_nm_rad: kp,
        kd_nm_s_rad: kd,
        torque_ff_nm: t,
    }
}

fn hex(data: &[u8]) -> String {
    data.iter().map(|b| format!("{b:02x}")).collect()
}

#[test]
fn command_frames_match_the_reference_vectors() {
    let packed = |c: MitCommand| hex(&pack_command(&c, &R).unwrap());
    assert_eq!(packed(cmd(0.0, 0.0, 0.0, 0.0, 0.0)), "7fff7ff0000007ff");
    assert_eq!(packed(cmd(1.0, 0.0, 20.0, 0.5, 0.0)), "8a3c7ff0a31997ff");
    assert_eq!(
        packed(cmd(-12.5, -65.0, 0.0, 0.0, -18.0)),
        "0000000000000000"
    );
    assert_eq!(
        packed(cmd(12.5, 65.0, 500.0, 5.0, 18.0)),
        "ffffffffffffffff"
    );
    // Out-of-range values clamp to the ends.
    assert_eq!(
        packed(cmd(-99.0, -1e9, -5.0, -1.0, -100.0)),
        "0000000000000000"
    );
    assert_eq!(packed(cmd(99.0, 1e9, 1e4, 50.0, 100.0)), "ffffffffffffffff");
}

#[test]
fn conversion_truncates_like_the_firmware() {
    // (1 + 12.5) · 65535 / 25 = 35388.9 → 35388 (rounding would give 35389).
    assert_eq!(float_to_uint(1.0, R.position_rad, 16), 35_388);
    // 0.5 · 4095 / 5 = 409.5 → 409.
    assert_eq!(float_to_uint(0.5, R.kd_nm_s_rad, 12), 409);
    assert_eq!(float_to_uint(0.0, R.torque_nm, 12), 0x7FF);
    assert_eq!(uint_to_float(0, R.position_rad, 16), -12.5);
    assert_eq!(uint_to_float(0xFFFF, R.position_rad, 16), 12.5);
    // f32 arithmetic, as in math_ops.c.
    assert_eq!(
        uint_to_float(0x7FF, R.torque_nm, 12),
        f64::from(2047.0_f32 * 36.0 / 4095.0 - 18.0)
    );
}

#[test]
fn special_frames_have_their_bytes() {
    assert_eq!(
        hex(&SpecialFrame::EnterMotorMode.bytes()),
        "fffffffffffffffc"
    );
    assert_eq!(
        hex(&SpecialFrame::ExitMotorMode.bytes()),
        "fffffffffffffffd"
    );
    assert_eq!(hex(&SpecialFrame::SetZero.bytes()), "fffffffffffffffe");
    assert_eq!(
        SpecialFrame::from_bytes(&[0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFD]),
        Some(SpecialFrame::ExitMotorMode)
    );
    assert_eq!(SpecialFrame::from_bytes(&[0xFF; 8]), None);
}

#[test]
fn a_command_is_never_bit_identical_to_a_special_frame() {
    for (code, special) in [
        (0xFFC_u16, SpecialFrame::EnterMotorMode),
        (0xFFD, SpecialFrame::ExitMotorMode),
        (0xFFE, SpecialFrame::SetZero),
    ] {
        // The middle of torque code `code`.
        let t = -18.0 + (f64::from(code) + 0.5) * 36.0 / 4095.0;
        assert_eq!(float_to_uint(t, R.torque_nm, 12), code);
        let data = pack_command(&cmd(12.5, 65.0, 500.0, 5.0, t), &R).unwrap();
        assert_ne!(data, special.bytes());
        assert_eq!(SpecialFrame::from_bytes(&data), None);
        // Only the kp code moved, by one LSB: 0xFFF → 0xFFE.
        let mut expected = special.bytes();
        expected[4] = 0xFE;
        assert_eq!(data, expected);
        let decoded = unpack_command(&data, &R);
        assert_eq!(decoded.kp_nm_rad, uint_to_float(0xFFE, R.kp_nm_rad, 12));
        assert_eq!(decoded.torque_ff_nm, uint_to_float(code, R.torque_nm, 12));
    }
}

#[test]
fn non_finite_commands_are_rejected_by_field() {
    let err = pack_command(&cmd(0.0, f64::NAN, 0.0, 0.0, 0.0), &R).unwrap_err();
    assert!(matches!(
        err,
        CanError::NonFinite {
            field: "velocity_rad_s"
        }
    ));
    assert_eq!(
        err.to_string(),
        "MIT command field velocity_rad_s is not finite"
    );
    assert!(pack_command(&cmd(0.0, 0.0, 0.0, 0.0, f64::INFINITY), &R).is_err());
}

#[test]
fn replies_decode_for_dlc_6_7_and_8() {
    // id 3, position code 0x8A3C, velocity code 0x800, torque code 0x7FF.
    let base = [0x03, 0x8A, 0x3C, 0x80, 0x07, 0xFF];
    let p = uint_to_float(0x8A3C, R.position_rad, 16);
    let v = uint_to_float(0x800, R.velocity_rad_s, 12);
    let t = uint_to_float(0x7FF, R.torque_nm, 12);
    let r6 = unpack_reply(&base, &R).unwrap();
    assert_eq!(
        r6,
        MitReply {
            motor_id: 3,
            position_rad: p,
            velocity_rad_s: v,
            torque_nm: t,
            extra: ReplyExtra::None
        }
    );
    assert!((r6.position_rad - 1.0).abs() < R.position_rad.resolution(16));
    let mut seven = base.to_vec();
    seven.push(0xCC);
    let r7 = unpack_reply(&seven, &R).unwrap();
    assert_eq!(
        r7.extra,
        ReplyExtra::BusVoltage(204.0 * 40.0 / 255.0_f32 as f64)
    );
    assert_eq!(r7.position_rad, p);
    let mut eight = seven.clone();
    eight.push(0x05);
    let r8 = unpack_reply(&eight, &R).unwrap();
    assert_eq!(
        r8.extra,
        ReplyExtra::TemperatureAndError {
            temperature_raw: 0xCC,
            error_code: 5
        }
    );
    for len in [0, 5, 9] {
        let bytes = vec![0u8; len];
        assert!(matches!(
            unpack_reply(&bytes, &R),
            Err(CanError::ReplyLength { len: l }) if l == len
        ));
    }
    // pack_reply is the inverse for all three variants.
    for (reply, bytes) in [(r6, &base[..]), (r7, &seven[..]), (r8, &eight[..])] {
        let (data, len) = pack_reply(&reply, &R);
        assert_eq!(&data[..len], bytes);
    }
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 512,
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn command_round_trip_is_within_one_code(
        p in -12.5f64..12.5, v in -65.0f64..65.0, kp in 0.0f64..500.0,
        kd in 0.0f64..5.0, t in -18.0f64..18.0,
    ) {
        let c = cmd(p, v, kp, kd, t);
        let data = pack_command(&c, &R).unwrap();
        prop_assert!(SpecialFrame::from_bytes(&data).is_none());
        let d = unpack_command(&data, &R);
        // Truncation: the decoded value is at most one code below, never above (+ f32 slack).
        let slack = 1e-4;
        for (x, y, res) in [
            (c.position_rad, d.position_rad, R.position_rad.resolution(16)),
            (c.velocity_rad_s, d.velocity_rad_s, R.velocity_rad_s.resolution(12)),
            (c.kp_nm_rad, d.kp_nm_rad, R.kp_nm_rad.resolution(12)),
            (c.kd_nm_s_rad, d.kd_nm_s_rad, R.kd_nm_s_rad.resolution(12)),
            (c.torque_ff_nm, d.torque_ff_nm, R.torque_nm.resolution(12)),
        ] {
            prop_assert!(y <= x + slack && x - y <= res + slack, "{x} -> {y} (res {res})");
        }
    }

    #[test]
    fn any_raw_command_repacks_to_a_non_special_frame(data in any::<[u8; 8]>()) {
        let c = unpack_command(&data, &R);
        let again = pack_command(&c, &R).unwrap();
        prop_assert!(SpecialFrame::from_bytes(&again).is_none());
    }
}
