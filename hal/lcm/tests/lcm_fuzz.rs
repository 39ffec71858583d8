//! Deterministic mutation fuzzing of everything that parses LCM bytes from the network or
//! disk: datagram parsing, fragment reassembly, message decoding and log reading.
//!
//! The normal test run does a quick pass (20 000 inputs per target). The full run, 1 000 000
//! inputs per target, is
//! `cargo test -p dribble-hal-lcm --release --test lcm_fuzz -- --ignored
//! --nocapture`
//! (`DRIBBLE_FUZZ_ITERATIONS=N` changes the count); it prints the counts and times.

use dribble_hal_lcm::datagram::{
    Datagram, FragmentPolicy, MAX_CHANNEL_LEN, parse_datagram, publish_datagrams,
};
use dribble_hal_lcm::{
    BallDetectionMessage, LcmMessage, LegControlData, LogReader, LogWriter, PdTauTargets,
    RcCommand, Reassembler, ReassemblyConfig, StateEstimator,
};
use dribble_test_support::fuzz::{Rng, Target, iterations, mutate, run_targets};
use std::net::SocketAddr;
use std::time::Duration;

fn encoded<M: LcmMessage>(m: &M) -> Vec<u8> {
    let mut buf = vec![0u8; M::ENCODED_LEN];
    m.encode(&mut buf).unwrap();
    buf
}

fn message_seeds() -> Vec<Vec<u8>> {
    vec![
        encoded(&PdTauTargets {
            q_des_rad: core::array::from_fn(|i| i as f64 * 0.1),
            kp_nm_rad: [20.0; 12],
            ..PdTauTargets::default()
        }),
        encoded(&LegControlData {
            q_rad: core::array::from_fn(|i| i as f32),
            ..LegControlData::default()
        }),
        encoded(&StateEstimator {
            quat_wxyz: [1.0, 0.0, 0.0, 0.0],
            ..StateEstimator::default()
        }),
        encoded(&RcCommand {
            mode: 3,
            left_stick: [0.5, -0.5],
            ..RcCommand::default()
        }),
        encoded(&BallDetectionMessage {
            capture_monotonic_ns: 1,
            sequence: 2,
            camera_id: 1,
            center_px: [1.0, 2.0],
            diameter_px: 3.0,
            confidence: 0.5,
        }),
    ]
}

fn datagrams(policy: usize, seq: u32, channel: &str, payload: &[u8]) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    let mut scratch = vec![0u8; 65_507];
    publish_datagrams(
        FragmentPolicy {
            max_datagram_len: policy,
        },
        seq,
        channel,
        payload,
        &mut scratch,
        |d| {
            out.push(d.to_vec());
            Ok::<(), std::io::Error>(())
        },
    )
    .unwrap();
    out
}

fn datagram_seeds() -> Vec<Vec<u8>> {
    let seeds = message_seeds();
    let mut out = datagrams(65_507, 5, "rc_command", &seeds[3]);
    out.extend(datagrams(100, 6, "pd_plustau_targets", &seeds[0]));
    out.extend(datagrams(60, 7, "ball_detection", &seeds[4]));
    out
}

/// Parse mutated datagrams; every accepted one satisfies the format's invariants.
fn fuzz_datagram_parse(n: u64) -> u64 {
    let seeds = datagram_seeds();
    let (mut rng, mut input, mut accepted) = (Rng::new(1), Vec::new(), 0);
    for _ in 0..n {
        mutate(&mut rng, &seeds, &mut input);
        match parse_datagram(&input) {
            Ok(Datagram::Short {
                channel, payload, ..
            }) => {
                assert!(!channel.is_empty() && channel.len() <= MAX_CHANNEL_LEN);
                assert_eq!(8 + channel.len() + 1 + payload.len(), input.len());
                accepted += 1;
            }
            Ok(Datagram::Fragment(f)) => {
                assert!(f.number < f.count);
                assert!(u64::from(f.offset) + f.data.len() as u64 <= u64::from(f.payload_size));
                assert_eq!(f.channel.is_some(), f.number == 0);
                accepted += 1;
            }
            Err(_) => {}
        }
    }
    accepted
}

/// Feed a mix of intact and mutated fragments from three senders into one reassembler; it
/// never panics, stays within its slots, and delivers only messages within the size limit.
fn fuzz_reassembly(n: u64) -> u64 {
    let seeds = datagram_seeds();
    let config = ReassemblyConfig {
        slots: 4,
        max_message_len: 4096,
    };
    let mut r = Reassembler::new(config);
    let (mut rng, mut input, mut delivered) = (Rng::new(2), Vec::new(), 0);
    for _ in 0..n {
        if rng.below(2) == 0 {
            input.clear();
            input.extend_from_slice(&seeds[rng.below(seeds.len())]);
        } else {
            mutate(&mut rng, &seeds, &mut input);
        }
        let sender = SocketAddr::from(([127, 0, 0, 1], 1 + rng.below(3) as u16));
        if let Ok(Some(m)) = r.push(sender, &input) {
            assert!(m.payload.len() <= config.max_message_len);
            assert!(!m.channel.is_empty());
            delivered += 1;
        }
        assert!(r.pending() <= config.slots);
    }
    delivered
}

fn decode_all(input: &[u8]) -> Option<Vec<u8>> {
    macro_rules! each {
        ($($t:ty),*) => {$(
            if let Ok(m) = <$t>::decode(input) {
                return Some(encoded(&m));
            }
        )*};
    }
    each!(
        PdTauTargets,
        LegControlData,
        StateEstimator,
        RcCommand,
        BallDetectionMessage
    );
    None
}

/// Decode mutated messages with every decoder; anything accepted re-encodes to the same bytes.
fn fuzz_message_decode(n: u64) -> u64 {
    let seeds = message_seeds();
    let (mut rng, mut input, mut accepted) = (Rng::new(3), Vec::new(), 0);
    for _ in 0..n {
        mutate(&mut rng, &seeds, &mut input);
        if let Some(again) = decode_all(&input) {
            assert_eq!(again, input);
            accepted += 1;
        }
    }
    accepted
}

/// Read mutated logs to the end; the reader never panics and every event it yields is within
/// the format's limits.
fn fuzz_log_read(n: u64) -> u64 {
    let seeds = message_seeds();
    let mut w = LogWriter::new(Vec::new());
    for (i, s) in seeds.iter().enumerate() {
        w.write_event(1_000 * i as u64, "channel", s).unwrap();
    }
    let log = [w.into_inner().unwrap()];
    let (mut rng, mut input, mut events) = (Rng::new(4), Vec::new(), 0);
    for _ in 0..n {
        mutate(&mut rng, &log, &mut input);
        let mut r = LogReader::with_max_data_len(&input[..], 4096);
        while let Ok(Some(e)) = r.next_event() {
            assert!(!e.channel.is_empty() && e.channel.len() < 1000);
            assert!(e.data.len() <= 4096);
            events += 1;
        }
    }
    events
}

const TARGETS: [Target; 4] = [
    ("datagram parse", fuzz_datagram_parse),
    ("fragment reassembly", fuzz_reassembly),
    ("message decode", fuzz_message_decode),
    ("log read", fuzz_log_read),
];

fn run(n: u64) -> Vec<(&'static str, u64, Duration)> {
    run_targets(&TARGETS, n)
}

#[test]
fn fuzz_quick_pass() {
    for (name, hits, _) in run(20_000) {
        // Each target must exercise its accepting path too, not only rejections.
        assert!(hits > 100, "{name}: only {hits} accepted inputs");
    }
}

#[test]
#[ignore = "long: run with --ignored (see the file docs)"]
fn fuzz_full_run() {
    let n = iterations(1_000_000);
    for (name, hits, elapsed) in run(n) {
        println!("lcm fuzz {name}: {n} inputs, {hits} accepted/delivered, {elapsed:.2?}");
    }
}
