//! Byte-exact checks against the project's own test vectors, derived from the reference LCM
//! implementation (lcm 1.5.3: lcm-gen encodings and UDP datagrams), and lcm-gen's fingerprints
//! of a set of example types (nested and self-referencing ones included). The vectors are
//! inline hex strings in this file; the tests read no data file.

use dribble_hal_lcm::datagram::{FragmentPolicy, publish_datagrams};
use dribble_hal_lcm::{
    BallDetectionMessage, Dim, LcmError, LcmMessage, LegControlData, LogReader, LogWriter, Member,
    MemberType, PdTauTargets, RcCommand, StateEstimator, StructDef, base_hash, fingerprint,
};

fn hex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

const PD_TAU_HEX: &str = "db10251de252398200000000000000003fb999999999999a3fc999999999999a3fd33333333333343fd999999999999a3fe00000000000003fe33333333333343fe66666666666673fe999999999999a3feccccccccccccd3ff00000000000003ff199999999999a000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000bfe0000000000000bfe0000000000000bfe0000000000000bfe0000000000000bfe0000000000000bfe0000000000000bfe0000000000000bfe0000000000000bfe0000000000000bfe0000000000000bfe0000000000000bfe00000000000004034000000000000403400000000000040340000000000004034000000000000403400000000000040340000000000004034000000000000403400000000000040340000000000004034000000000000403400000000000040340000000000003fe00000000000003fe00000000000003fe00000000000003fe00000000000003fe00000000000003fe00000000000003fe00000000000003fe00000000000003fe00000000000003fe00000000000003fe00000000000003fe000000000000000060a24181e4000ffffffffffffffff00000000000000073ff000000000000000000000000000003ff00000000000000000000000000000";
const LEG_HEX: &str = "5352516a697f890f000000003f80000040000000404000004080000040a0000040c0000040e00000410000004110000041200000413000003e8000003e8000003e8000003e8000003e8000003e8000003e8000003e8000003e8000003e8000003e8000003e800000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000000bf800000bf800000bf800000bf800000bf800000bf800000bf800000bf800000bf800000bf800000bf800000bf80000000000000075bcd1500000000000000010000000000000002";
const STATE_HEX: &str = "d50f90505dffcb6d00000000000000000000000000000000000000000000000000000000000000000000000000000000000000003f0000000000000000000000000000000000000000000000000000003f800000000000000000000000000000437a000000000000437a0000000000000000000000000000411cf5c3000000000000000000000000000000000000002a00000000000000000000000000000000";
const RC_HEX: &str =
    "8ee4d605d87cfbc500033f000000bf000000000000003f8000000000000000000000000100000000000000000001";
const UDP_SHORT_HEX: &str = "4c4330320000000572635f636f6d6d616e64008ee4d605d87cfbc500033f000000bf000000000000003f8000000000000000000000000100000000000000000001";

pub fn pd_tau_vector() -> PdTauTargets {
    PdTauTargets {
        q_des_rad: core::array::from_fn(|i| 0.1 * i as f64),
        qd_des_rad_s: [0.0; 12],
        tau_ff_nm: [-0.5; 12],
        kp_nm_rad: [20.0; 12],
        kd_nm_s_rad: [0.5; 12],
        timestamp_us: 1_700_000_000_000_000,
        id: -1,
        robot_id: 7,
        se_contact_state: [1.0, 0.0, 1.0, 0.0],
    }
}

fn rc_vector() -> RcCommand {
    RcCommand {
        mode: 3,
        left_stick: [0.5, -0.5],
        right_stick: [0.0, 1.0],
        left_upper_switch: 1,
        right_lower_right_switch: 1,
        ..RcCommand::default()
    }
}

fn check<M: LcmMessage + PartialEq + core::fmt::Debug>(m: &M, expected_hex: &str) {
    let expected = hex(expected_hex);
    assert_eq!(M::ENCODED_LEN, expected.len(), "{}", M::TYPE_NAME);
    let mut buf = vec![0u8; M::ENCODED_LEN];
    assert_eq!(m.encode(&mut buf).unwrap(), expected.len());
    assert_eq!(buf, expected, "{} encoding", M::TYPE_NAME);
    assert_eq!(
        &M::decode(&expected).unwrap(),
        m,
        "{} decoding",
        M::TYPE_NAME
    );
}

#[test]
fn pd_tau_targets_bytes_match_lcm_gen() {
    check(&pd_tau_vector(), PD_TAU_HEX);
}

#[test]
fn leg_control_data_bytes_match_lcm_gen() {
    let m = LegControlData {
        q_rad: core::array::from_fn(|i| i as f32),
        qd_rad_s: [0.25; 12],
        tau_est_nm: [-1.0; 12],
        timestamp_us: 123_456_789,
        id: 1,
        robot_id: 2,
        ..LegControlData::default()
    };
    check(&m, LEG_HEX);
}

#[test]
fn state_estimator_bytes_match_lcm_gen() {
    let m = StateEstimator {
        quat_wxyz: [1.0, 0.0, 0.0, 0.0],
        rpy_rad: [0.0, 0.0, 0.5],
        a_body_m_s2: [0.0, 0.0, 9.81],
        contact_estimate: [250.0, 0.0, 250.0, 0.0],
        timestamp_us: 42,
        ..StateEstimator::default()
    };
    check(&m, STATE_HEX);
}

#[test]
fn rc_command_bytes_match_lcm_gen() {
    check(&rc_vector(), RC_HEX);
}

#[test]
fn wire_fingerprints_and_base_hashes_match_lcm_gen() {
    assert_eq!(PdTauTargets::FINGERPRINT, 0xdb10_251d_e252_3982);
    assert_eq!(LegControlData::FINGERPRINT, 0x5352_516a_697f_890f);
    assert_eq!(StateEstimator::FINGERPRINT, 0xd50f_9050_5dff_cb6d);
    assert_eq!(RcCommand::FINGERPRINT, 0x8ee4_d605_d87c_fbc5);
    assert_eq!(base_hash(&PdTauTargets::DEFINITION), 0x6d88_128e_f129_1cc1);
    assert_eq!(
        base_hash(&LegControlData::DEFINITION),
        0xa9a9_28b5_34bf_c487
    );
    assert_eq!(
        base_hash(&StateEstimator::DEFINITION),
        0xea87_c828_2eff_e5b6
    );
    assert_eq!(base_hash(&RcCommand::DEFINITION), 0xc772_6b02_ec3e_7de2);
    assert_eq!(BallDetectionMessage::ENCODED_LEN, 57);
}

const fn primitive(name: &'static str, ty: &'static str, dims: &'static [Dim]) -> Member {
    Member {
        name,
        ty: MemberType::Primitive(ty),
        dims,
    }
}

static CAMERA: StructDef = StructDef {
    name: "camera_message_lcmt",
    members: &[primitive("data", "byte", &[Dim::Fixed(278_400)])],
};
static CAMERA_RECT: StructDef = StructDef {
    name: "camera_message_rect_wide",
    members: &[primitive("data", "byte", &[Dim::Fixed(34_800)])],
};
static TEMPERATURE: StructDef = StructDef {
    name: "temperature_t",
    members: &[
        primitive("utime", "int64_t", &[]),
        primitive("degCelsius", "double", &[]),
    ],
};
static VEC3: StructDef = StructDef {
    name: "vec3_t",
    members: &[
        primitive("x", "double", &[]),
        primitive("y", "double", &[]),
        primitive("z", "double", &[]),
    ],
};
static POSE: StructDef = StructDef {
    name: "pose_t",
    members: &[
        primitive("utime", "int64_t", &[]),
        Member {
            name: "pos",
            ty: MemberType::Struct(&VEC3),
            dims: &[],
        },
        primitive("quat", "float", &[Dim::Fixed(4)]),
    ],
};
static PATH: StructDef = StructDef {
    name: "path_t",
    members: &[
        primitive("n", "int32_t", &[]),
        Member {
            name: "poses",
            ty: MemberType::Struct(&POSE),
            dims: &[Dim::Variable("n")],
        },
        primitive("name", "string", &[]),
        primitive("ok", "boolean", &[]),
    ],
};

#[test]
fn fingerprints_of_the_protocol_examples_including_nested_types() {
    let cases: [(&StructDef, u64, u64); 6] = [
        (&CAMERA, 0x1610_a8a9_f4d1_74b7, 0x2c21_5153_e9a2_e96e),
        (&CAMERA_RECT, 0xc3e9_f058_530b_2a8b, 0x87d3_e0b0_a616_5517),
        (&TEMPERATURE, 0x503f_d1eb_265f_5375, 0xa07f_a3d6_4cbe_a6ea),
        (&VEC3, 0x573f_2fdd_2f76_508f, 0xae7e_5fba_5eec_a11e),
        (&POSE, 0x4d93_1fe7_0974_c1a4, 0xf822_ff42_d0c2_c585),
        (&PATH, 0xbc04_1209_39ff_a2ed, 0x684e_2298_1584_d0e5),
    ];
    for (def, base, wire) in cases {
        assert_eq!(base_hash(def), base, "{} base", def.name);
        assert_eq!(fingerprint(def), wire, "{} fingerprint", def.name);
    }
}

/// A self-referencing type: the recursion stops at the repeat, contributing 0.
static NODE: StructDef = StructDef {
    name: "node_t",
    members: &[
        primitive("n", "int32_t", &[]),
        Member {
            name: "children",
            ty: MemberType::Struct(&NODE),
            dims: &[Dim::Variable("n")],
        },
    ],
};

#[test]
fn recursive_types_terminate_with_zero_for_the_repeat() {
    assert_eq!(fingerprint(&NODE), base_hash(&NODE).rotate_left(1));
}

#[test]
fn decoders_name_the_type_and_offset() {
    let good = hex(RC_HEX);
    let err = RcCommand::decode(&good[..45]).unwrap_err();
    assert!(matches!(
        err,
        LcmError::Truncated {
            type_name: "rc_command_lcmt",
            offset: 45,
            expected_len: 46
        }
    ));
    assert_eq!(
        err.to_string(),
        "rc_command_lcmt: message ends at byte 45, expected 46 bytes"
    );
    let mut long = good.clone();
    long.push(0);
    assert!(matches!(
        RcCommand::decode(&long).unwrap_err(),
        LcmError::TrailingBytes {
            offset: 46,
            actual_len: 47,
            ..
        }
    ));
    let err = LegControlData::decode(&hex(LEG_HEX)[..])
        .map(|_| ())
        .and_then(|_| StateEstimator::decode(&hex(LEG_HEX)[..160]).map(|_| ()));
    assert!(matches!(
        err.unwrap_err(),
        LcmError::Fingerprint {
            type_name: "state_estimator_lcmt",
            offset: 0,
            expected: 0xd50f_9050_5dff_cb6d,
            found: 0x5352_516a_697f_890f
        }
    ));
    let mut buf = [0u8; 10];
    assert!(matches!(
        rc_vector().encode(&mut buf).unwrap_err(),
        LcmError::BufferTooSmall {
            needed: 46,
            available: 10,
            ..
        }
    ));
}

#[test]
fn short_datagram_matches_the_vector() {
    let payload = hex(RC_HEX);
    let mut scratch = vec![0u8; 65_507];
    let mut sent = Vec::new();
    let n = publish_datagrams(
        FragmentPolicy::default(),
        5,
        "rc_command",
        &payload,
        &mut scratch,
        |d| {
            sent.push(d.to_vec());
            Ok::<(), std::io::Error>(())
        },
    )
    .unwrap();
    assert_eq!(n, 1);
    assert_eq!(sent, vec![hex(UDP_SHORT_HEX)]);
    assert_eq!(sent[0].len(), 65);
}

const LOG_HEX_PREFIX: &str =
    "eda1da01000000000000000000000000000f42400000000a0000002e72635f636f6d6d616e64";
const LOG_HEX_SECOND_HEADER: &str =
    "eda1da01000000000000000100000000000f4a10000000120000022070645f706c75737461755f74617267657473";

fn log_vector() -> Vec<u8> {
    let mut v = hex(LOG_HEX_PREFIX);
    v.extend(hex(RC_HEX));
    v.extend(hex(LOG_HEX_SECOND_HEADER));
    v.extend(hex(PD_TAU_HEX));
    v
}

#[test]
fn log_writer_reproduces_the_reference_log_and_the_reader_reads_it() {
    let expected = log_vector();
    assert_eq!(expected.len(), 674);
    let mut w = LogWriter::new(Vec::new());
    assert_eq!(
        w.write_event(1_000_000, "rc_command", &hex(RC_HEX))
            .unwrap(),
        0
    );
    assert_eq!(
        w.write_event(1_002_000, "pd_plustau_targets", &hex(PD_TAU_HEX))
            .unwrap(),
        1
    );
    let written = w.into_inner().unwrap();
    assert_eq!(written, expected);

    let mut r = LogReader::new(&expected[..]);
    let e = r.next_event().unwrap().unwrap();
    assert_eq!(
        (e.event_number, e.timestamp_us, e.channel),
        (0, 1_000_000, "rc_command")
    );
    assert_eq!(RcCommand::decode(e.data).unwrap(), rc_vector());
    let e = r.next_event().unwrap().unwrap();
    assert_eq!(
        (e.event_number, e.timestamp_us, e.channel),
        (1, 1_002_000, "pd_plustau_targets")
    );
    assert_eq!(PdTauTargets::decode(e.data).unwrap(), pd_tau_vector());
    assert!(r.next_event().unwrap().is_none());
    assert_eq!(r.stats().skipped_bytes, 0);
}

#[test]
fn log_reader_resyncs_after_garbage_and_rejects_bad_lengths() {
    let good = log_vector();
    let mut damaged = vec![0x55, 0xed, 0xa1];
    // A false sync word with a channel length of 0 (rejected).
    damaged.extend(hex(
        "eda1da01000000000000000000000000000f424000000000ffffffff",
    ));
    damaged.extend(&good);
    // A false sync word with an oversized channel (1000 bytes, rejected).
    damaged.extend(hex(
        "eda1da01000000000000000000000000000f4240000003e800000000",
    ));
    let mut r = LogReader::new(&damaged[..]);
    let mut channels = Vec::new();
    while let Some(e) = r.next_event().unwrap() {
        channels.push(e.channel.to_owned());
    }
    assert_eq!(channels, ["rc_command", "pd_plustau_targets"]);
    assert_eq!(r.stats().rejected_headers, 2);
    // 3 leading garbage bytes, the 28-byte rejected header less its first byte counted as a
    // rejection, and the 27 trailing bytes after the last rejected sync word.
    assert_eq!(r.stats().skipped_bytes, 3 + 27 + 27);

    let truncated = &good[..good.len() - 1];
    let mut r = LogReader::new(truncated);
    assert!(r.next_event().unwrap().is_some());
    let err = r.next_event().unwrap_err();
    assert_eq!(
        err.to_string(),
        "LCM log, byte 84: log ends inside an event"
    );
}
