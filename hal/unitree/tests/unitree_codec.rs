//! The Go2 message codecs against the reference bytes and CRCs (`tests/data/lowcmd_vectors.json`,
//! vectors A and B), round trips in every layout, and a mutation fuzz of the decoders: no input
//! panics, and every error names the type.

use dribble_hal::{JOINT_COUNT, LowCommand};
use dribble_hal_unitree::convert::{command_to_lowcmd, lowcmd_to_command};
use dribble_hal_unitree::crc::crc32_words;
use dribble_hal_unitree::messages::{LowCmd, LowState, Message, MotorCmd};
use dribble_hal_unitree::wire::{Encoding, Layout};
use proptest::prelude::*;

fn vectors() -> serde_json::Value {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/lowcmd_vectors.json"
    );
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn unhex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

fn crc_of(v: &serde_json::Value) -> u32 {
    u32::from_str_radix(v["crc"].as_str().unwrap().trim_start_matches("0x"), 16).unwrap()
}

fn c_bytes(m: &impl Message) -> Vec<u8> {
    let mut buf = vec![0u8; 1180];
    let n = m.encode(&mut buf, Encoding::C).unwrap();
    buf.truncate(n);
    buf
}

#[test]
fn vector_a_init_lowcmd_bytes_and_crc() {
    let v = &vectors()["A_init_lowcmd"];
    let expected = unhex(v["bytes_hex_without_crc"].as_str().unwrap());
    let mut cmd = LowCmd::INIT;
    cmd.crc = cmd.compute_crc();
    let bytes = c_bytes(&cmd);
    assert_eq!(bytes.len(), 812);
    assert_eq!(&bytes[..808], &expected[..]);
    assert_eq!(cmd.crc, crc_of(v));
    assert_eq!(cmd.crc, 0x06E5_77CD);
    assert_eq!(&bytes[808..], &0x06E5_77CDu32.to_le_bytes());
    assert_eq!(crc32_words(&expected), crc_of(v));
}

#[test]
fn vector_b_default_pose_through_the_hal_conversion() {
    let v = &vectors()["B_default_pose"];
    let q = [
        -0.1, 0.8, -1.5, 0.1, 0.8, -1.5, -0.1, 1.0, -1.5, 0.1, 1.0, -1.5,
    ];
    let cmd = command_to_lowcmd(&LowCommand::hold(q, 20.0, 0.5));
    assert_eq!(cmd.crc, crc_of(v));
    assert_eq!(cmd.crc, 0x2A45_5992);
    // The same bytes as A except the first twelve motors.
    let mut a = LowCmd::INIT;
    for (j, m) in a.motor_cmd.iter_mut().take(JOINT_COUNT).enumerate() {
        *m = MotorCmd {
            q: q[j] as f32,
            dq: 0.0,
            kp: 20.0,
            kd: 0.5,
            ..*m
        };
    }
    a.crc = a.compute_crc();
    assert_eq!(c_bytes(&a), c_bytes(&cmd));
    let back = lowcmd_to_command(&cmd);
    for (j, &qj) in q.iter().enumerate() {
        assert_eq!(back.position_rad[j], f64::from(qj as f32));
        assert_eq!((back.kp_nm_rad[j], back.kd_nm_s_rad[j]), (20.0, 0.5));
    }
}

#[test]
fn a_flipped_bit_changes_the_crc() {
    let cmd = command_to_lowcmd(&LowCommand::hold([0.3; 12], 20.0, 0.5));
    let mut bad = cmd;
    bad.motor_cmd[7].kd = 0.6;
    assert!(cmd.crc_ok());
    assert!(!bad.crc_ok());
}

fn encodings() -> [Encoding; 5] {
    [
        Encoding::C,
        Encoding::XCDR1_LE,
        Encoding {
            layout: Layout::Xcdr1,
            big_endian: true,
        },
        Encoding {
            layout: Layout::Xcdr2,
            big_endian: false,
        },
        Encoding {
            layout: Layout::Xcdr2,
            big_endian: true,
        },
    ]
}

fn arbitrary_state(seed: u64) -> LowState {
    let mut x = seed | 1;
    let mut next = move || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        x
    };
    let mut s = <LowState as Message>::ZERO;
    s.head = [0xFE, 0xEF];
    s.tick = next() as u32;
    s.bandwidth = next() as u16;
    for m in &mut s.motor_state {
        m.mode = next() as u8;
        m.q = (next() % 1000) as f32 * 1e-3;
        m.tau_est = -((next() % 1000) as f32);
        m.temperature = next() as u8;
        m.lost = next() as u32;
    }
    s.imu_state.quaternion = [1.0, 0.0, 0.0, 0.0];
    s.imu_state.temperature = next() as u8;
    s.bms_state.current = next() as i32;
    s.bms_state.cell_vol[3] = next() as u16;
    s.foot_force = [next() as i16, -5, 7, next() as i16];
    s.wireless_remote[39] = next() as u8;
    s.bit_flag = next() as u8;
    s.power_v = 25.5;
    s.fan_frequency[2] = next() as u16;
    s.crc = s.compute_crc();
    s
}

#[test]
fn every_layout_round_trips_both_messages() {
    let cmd = command_to_lowcmd(&LowCommand::hold([0.25; 12], 40.0, 1.0));
    for seed in 1..20 {
        let state = arbitrary_state(seed);
        for e in encodings() {
            let mut buf = [0u8; 1300];
            let n = state.encode(&mut buf, e).unwrap();
            assert_eq!(LowState::decode(&buf[..n], e), Ok(state), "{e:?}");
            let n = cmd.encode(&mut buf, e).unwrap();
            assert_eq!(LowCmd::decode(&buf[..n], e), Ok(cmd), "{e:?}");
        }
    }
}

#[test]
fn wire_lengths() {
    let mut buf = [0u8; 1300];
    let state = arbitrary_state(3);
    assert_eq!(state.encode(&mut buf, Encoding::C), Ok(1180));
    let cdr = state.encode(&mut buf, Encoding::XCDR1_LE).unwrap();
    let cdr2 = state
        .encode(
            &mut buf,
            Encoding {
                layout: Layout::Xcdr2,
                big_endian: false,
            },
        )
        .unwrap();
    eprintln!("LowState_: C 1180 bytes, XCDR1 {cdr}, XCDR2 {cdr2}");
    assert!(cdr < 1180 && cdr2 == cdr + 4 + 4, "{cdr} {cdr2}");
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, .. ProptestConfig::default() })]

    /// Truncations, bit flips and random bytes: an error naming the type, or a value; never a
    /// panic.
    #[test]
    fn decoders_survive_mutations(
        seed in 1u64..u64::MAX,
        cut in 0usize..1300,
        flips in proptest::collection::vec((0usize..1300, any::<u8>()), 0..8),
        which in 0usize..5,
    ) {
        let e = encodings()[which];
        let mut buf = [0u8; 1300];
        let n = arbitrary_state(seed).encode(&mut buf, e).unwrap();
        for (at, bits) in flips {
            buf[at % n] ^= bits;
        }
        let input = &buf[..cut.min(1300)];
        match LowState::decode(input, e) {
            Ok(s) => { let _ = s.crc_ok(); }
            Err(err) => prop_assert!(err.to_string().contains("LowState_"), "{err}"),
        }
        match LowCmd::decode(input, e) {
            Ok(c) => { let _ = lowcmd_to_command(&c); }
            Err(err) => prop_assert!(err.to_string().contains("LowCmd_"), "{err}"),
        }
    }
}
