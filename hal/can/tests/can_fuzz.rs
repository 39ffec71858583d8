//! Deterministic mutation fuzzing of the MIT-mode frame decoders.
//!
//! Quick pass in the normal test run (20 000 inputs); the full run of 1 000 000 inputs is
//! `cargo test -p dribble-hal-can --release --test can_fuzz -- --ignored
//! --nocapture`
//! (`DRIBBLE_FUZZ_ITERATIONS=N` changes the count).

use dribble_hal_can::mit::{pack_command, pack_reply, unpack_command, unpack_reply};
use dribble_hal_can::{MitRanges, MitReply, ReplyExtra, SpecialFrame};
use dribble_test_support::fuzz::{Rng, iterations, mutate};
use std::time::Instant;

const R: MitRanges = MitRanges::MINI_CHEETAH;

/// Replies of any length decode iff 6..=8 bytes and re-pack within one code; any 8 bytes taken
/// as a command re-pack to a frame that is not special and decodes within one code per field.
fn fuzz_mit(n: u64) -> u64 {
    let reply = MitReply {
        motor_id: 3,
        position_rad: 1.0,
        velocity_rad_s: -2.0,
        torque_nm: 0.5,
        extra: ReplyExtra::BusVoltage(24.0),
    };
    let (seed, len) = pack_reply(&reply, &R);
    let seeds = [
        seed[..len].to_vec(),
        seed[..6].to_vec(),
        SpecialFrame::EnterMotorMode.bytes().to_vec(),
        [0xFF; 8].to_vec(),
    ];
    let (mut rng, mut input, mut accepted) = (Rng::new(5), Vec::new(), 0);
    for _ in 0..n {
        mutate(&mut rng, &seeds, &mut input);
        match unpack_reply(&input, &R) {
            Ok(r) => {
                assert!((6..=8).contains(&input.len()));
                // Truncation in f32 (as the firmware does it) may lose one code on the way
                // back, never more; the id and the trailing bytes survive exactly.
                let (again, len) = pack_reply(&r, &R);
                assert_eq!(len, input.len());
                let back = unpack_reply(&again[..len], &R).unwrap();
                assert_eq!((back.motor_id, back.extra), (r.motor_id, r.extra));
                for (a, b, res) in [
                    (
                        r.position_rad,
                        back.position_rad,
                        R.position_rad.resolution(16),
                    ),
                    (
                        r.velocity_rad_s,
                        back.velocity_rad_s,
                        R.velocity_rad_s.resolution(12),
                    ),
                    (r.torque_nm, back.torque_nm, R.torque_nm.resolution(12)),
                ] {
                    assert!(
                        (a - b).abs() <= res * 1.001,
                        "reply {input:02x?}: {a} vs {b}"
                    );
                }
                accepted += 1;
            }
            Err(_) => assert!(!(6..=8).contains(&input.len())),
        }
        let mut raw = [0u8; 8];
        let k = input.len().min(8);
        raw[..k].copy_from_slice(&input[..k]);
        let command = unpack_command(&raw, &R);
        let packed = pack_command(&command, &R).unwrap();
        assert!(SpecialFrame::from_bytes(&packed).is_none());
        let again = unpack_command(&packed, &R);
        for (a, b, res) in [
            (
                command.position_rad,
                again.position_rad,
                R.position_rad.resolution(16),
            ),
            (
                command.velocity_rad_s,
                again.velocity_rad_s,
                R.velocity_rad_s.resolution(12),
            ),
            (
                command.kp_nm_rad,
                again.kp_nm_rad,
                R.kp_nm_rad.resolution(12),
            ),
            (
                command.kd_nm_s_rad,
                again.kd_nm_s_rad,
                R.kd_nm_s_rad.resolution(12),
            ),
            (
                command.torque_ff_nm,
                again.torque_ff_nm,
                R.torque_nm.resolution(12),
            ),
        ] {
            assert!((a - b).abs() <= res * 1.001, "{raw:02x?}: {a} vs {b}");
        }
    }
    accepted
}

#[test]
fn fuzz_quick_pass() {
    assert!(fuzz_mit(20_000) > 1_000);
}

#[test]
#[ignore = "long: run with --ignored (see the file docs)"]
fn fuzz_full_run() {
    let n = iterations(1_000_000);
    let t = Instant::now();
    let accepted = fuzz_mit(n);
    println!(
        "can fuzz MIT frames: {n} inputs, {accepted} replies accepted, {:.2?}",
        t.elapsed()
    );
}
