//! Fragmentation and reassembly: round trips under reordering, duplication and loss
//! (proptest), interleaved senders, stale buffers, and the memory bound.

use dribble_hal_lcm::datagram::{
    Datagram, FragmentPolicy, MAX_DATAGRAM_LEN, parse_datagram, publish_datagrams,
};
use dribble_hal_lcm::{Reassembler, ReassemblyConfig};
use proptest::prelude::*;
use std::net::SocketAddr;

fn fragments(policy: usize, seq: u32, channel: &str, payload: &[u8]) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    let mut scratch = vec![0u8; MAX_DATAGRAM_LEN];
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

fn addr(port: u16) -> SocketAddr {
    SocketAddr::from(([127, 0, 0, 1], port))
}

/// Feed datagrams; collect (sender, seq, channel, payload) of every delivered message.
fn feed(
    r: &mut Reassembler,
    input: &[(SocketAddr, Vec<u8>)],
) -> Vec<(SocketAddr, u32, String, Vec<u8>)> {
    let mut out = Vec::new();
    for (from, d) in input {
        if let Ok(Some(m)) = r.push(*from, d) {
            out.push((m.sender, m.seq, m.channel.to_owned(), m.payload.to_vec()));
        }
    }
    out
}

#[test]
fn reference_sizes_split_as_the_reference_does() {
    // A 278 408-byte camera image on "camera1": fragment 0 carries 65 487 − 8 payload bytes.
    let payload: Vec<u8> = (0..278_408u32).map(|i| (i * 7) as u8).collect();
    let datagrams = fragments(MAX_DATAGRAM_LEN, 9, "camera1", &payload);
    assert_eq!(datagrams.len(), 5); // ceil((278 408 + 8) / 65 487)
    let sizes: Vec<usize> = datagrams.iter().map(Vec::len).collect();
    assert_eq!(sizes, [65_507, 65_507, 65_507, 65_507, 16_488]);
    let Datagram::Fragment(f1) = parse_datagram(&datagrams[1]).unwrap() else {
        panic!("not a fragment")
    };
    assert_eq!((f1.seq, f1.offset, f1.number, f1.count), (9, 65_479, 1, 5));
    assert_eq!(f1.payload_size, 278_408);
    // The largest short message: channel + NUL + payload = 65 499 bytes.
    assert_eq!(fragments(MAX_DATAGRAM_LEN, 0, "a", &[0; 65_497]).len(), 1);
    assert_eq!(fragments(MAX_DATAGRAM_LEN, 0, "a", &[0; 65_498]).len(), 2);

    let mut r = Reassembler::new(ReassemblyConfig {
        slots: 2,
        max_message_len: 300_000,
    });
    let input: Vec<_> = datagrams.into_iter().rev().map(|d| (addr(1), d)).collect();
    let got = feed(&mut r, &input);
    assert_eq!(got, vec![(addr(1), 9, "camera1".to_owned(), payload)]);
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 256,
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn reordered_duplicated_fragments_round_trip_and_loss_never_corrupts(
        payload in proptest::collection::vec(any::<u8>(), 0..3000),
        policy in 100usize..400,
        order in proptest::collection::vec(any::<u32>(), 64),
        duplicates in proptest::collection::vec(any::<u16>(), 0..6),
        lose in proptest::option::of(any::<u16>()),
    ) {
        let datagrams = fragments(policy, 77, "ball_detection", &payload);
        let n = datagrams.len();
        let mut stream: Vec<usize> = (0..n).collect();
        stream.extend(duplicates.iter().map(|d| usize::from(*d) % n));
        // Shuffle with the given keys.
        let mut keyed: Vec<(u32, usize)> = stream
            .iter()
            .enumerate()
            .map(|(i, &f)| (order[i % order.len()].rotate_left(i as u32), f))
            .collect();
        keyed.sort();
        let mut stream: Vec<usize> = keyed.into_iter().map(|(_, f)| f).collect();
        let lost = lose.map(|l| usize::from(l) % n);
        if let Some(l) = lost {
            stream.retain(|&f| f != l);
        }
        let input: Vec<_> = stream.iter().map(|&f| (addr(5), datagrams[f].clone())).collect();
        let mut r = Reassembler::new(ReassemblyConfig { slots: 3, max_message_len: 4096 });
        let got = feed(&mut r, &input);
        if lost.is_some() {
            prop_assert!(got.is_empty(), "delivered despite a lost fragment");
        } else {
            prop_assert_eq!(got, vec![(addr(5), 77, "ball_detection".to_owned(), payload)]);
        }
        prop_assert!(r.pending() <= 3);
    }

    #[test]
    fn interleaved_senders_and_messages_are_kept_apart(
        a in proptest::collection::vec(any::<u8>(), 200..1500),
        b in proptest::collection::vec(any::<u8>(), 200..1500),
        seed in any::<u64>(),
    ) {
        let fa = fragments(120, 1, "x", &a);
        // Same sequence number from another sender, and the next message of the first sender.
        let fb = fragments(120, 1, "y", &b);
        let fc = fragments(120, 2, "x", &b);
        let mut input: Vec<(u64, SocketAddr, Vec<u8>)> = Vec::new();
        let mut s = seed | 1;
        let mut next = || { s ^= s << 13; s ^= s >> 7; s ^= s << 17; s };
        for d in fa { input.push((next(), addr(1), d)); }
        for d in fb { input.push((next(), addr(2), d)); }
        for d in fc { input.push((next(), addr(1), d)); }
        input.sort_by_key(|(k, _, _)| *k);
        let input: Vec<_> = input.into_iter().map(|(_, f, d)| (f, d)).collect();
        let mut r = Reassembler::new(ReassemblyConfig { slots: 3, max_message_len: 2000 });
        let mut got = feed(&mut r, &input);
        got.sort();
        let mut expected = vec![
            (addr(1), 1, "x".to_owned(), a.clone()),
            (addr(1), 2, "x".to_owned(), b.clone()),
            (addr(2), 1, "y".to_owned(), b.clone()),
        ];
        expected.sort();
        prop_assert_eq!(got, expected);
    }
}

#[test]
fn memory_is_bounded_and_stale_partials_are_evicted() {
    let config = ReassemblyConfig {
        slots: 4,
        max_message_len: 10_000,
    };
    let mut r = Reassembler::new(config);
    let memory = r.memory_bytes();
    // 4 slots × (10 000 data + 8 KiB fragment bitmap + 256 KiB fragment offsets + bookkeeping).
    assert!(memory >= 4 * (10_000 + 8_192 + 262_140), "{memory}");
    assert!(memory < 4 * (10_000 + 8_192 + 262_140 + 1_024), "{memory}");
    // 100 senders each start a message and lose its tail: at most 4 partials are kept.
    for sender in 0..100u16 {
        let d = fragments(200, u32::from(sender), "c", &[sender as u8; 1000]);
        for f in &d[..d.len() - 1] {
            assert_eq!(r.push(addr(sender), f).unwrap(), None);
        }
    }
    assert_eq!(r.pending(), 4);
    assert_eq!(r.stats().evicted, 96);
    assert_eq!(r.memory_bytes(), memory);
    // Oversized messages are refused without touching the slots.
    let big = fragments(1000, 1, "c", &[1; 20_000]);
    assert_eq!(r.push(addr(1000), &big[0]).unwrap(), None);
    assert_eq!(r.stats().oversize, 1);
    // A stale buffer under the same key (payload size changed) is replaced, then completes.
    let old = fragments(200, 5, "c", &[1; 900]);
    let new = fragments(200, 5, "c", &[2; 700]);
    r.push(addr(2000), &old[0]).unwrap();
    let mut got = None;
    for f in &new {
        if let Some(m) = r.push(addr(2000), f).unwrap() {
            got = Some(m.payload.to_vec());
        }
    }
    assert_eq!(got, Some(vec![2; 700]));
    assert_eq!(r.stats().inconsistent, 1);
}

#[test]
fn malformed_datagrams_are_errors_with_offsets() {
    let mut r = Reassembler::new(ReassemblyConfig::default());
    let cases: [(&[u8], &str); 5] = [
        (
            b"LC02",
            "LCM datagram, byte 4: shorter than the 8-byte header",
        ),
        (b"XXXX\0\0\0\0c\0", "LCM datagram, byte 0: unknown magic"),
        (
            b"LC02\0\0\0\0abc",
            "LCM datagram, byte 8: channel name not NUL-terminated within 63 bytes",
        ),
        (
            b"LC02\0\0\0\0\0abc",
            "LCM datagram, byte 8: empty channel name",
        ),
        (
            b"LC03\0\0\0\x01\0\0\0\x02\0\0\0\0\0\0\0\x01c\0abc",
            "LCM datagram, byte 12: fragment extends past the payload size",
        ),
    ];
    for (bytes, message) in cases {
        assert_eq!(r.push(addr(1), bytes).unwrap_err().to_string(), message);
    }
    assert_eq!(r.stats().malformed, 5);
}
