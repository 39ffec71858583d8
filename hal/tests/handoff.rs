//! The wait-free hand-overs under concurrent use: the reader never sees a torn value, values
//! only move forward, and the queue delivers everything in order until it is full.

use dribble_hal::handoff::{latest, queue};

#[test]
fn latest_never_tears_and_never_goes_back() {
    let (mut w, mut r) = latest([0u64; 16]);
    let writer = std::thread::spawn(move || {
        for i in 1..=200_000u64 {
            w.publish([i; 16]);
        }
    });
    let (mut last, mut fresh_reads) = (0, 0);
    loop {
        let (v, fresh) = r.read();
        assert!(v.iter().all(|&x| x == v[0]), "torn value {v:?}");
        assert!(v[0] >= last, "went back from {last} to {}", v[0]);
        if fresh {
            fresh_reads += 1;
            assert!(v[0] > last || last == 0);
        }
        last = v[0];
        if last == 200_000 {
            break;
        }
    }
    writer.join().unwrap();
    assert!(fresh_reads > 0);
    assert_eq!(r.read(), ([200_000; 16], false));
}

#[test]
fn an_optional_slot_gives_each_published_value_once() {
    let (mut w, mut r) = latest::<Option<u32>>(None);
    assert_eq!(r.fresh(), None, "nothing published yet");
    w.publish(Some(7));
    assert_eq!(r.fresh(), Some(7));
    assert_eq!(r.fresh(), None, "already taken");
    w.publish(Some(8));
    w.publish(Some(9));
    assert_eq!(r.fresh(), Some(9), "the newest wins");
    w.publish(None);
    assert_eq!(r.fresh(), None, "a published None is no value");
}

#[test]
fn queue_delivers_in_order_and_counts_overflow() {
    let (mut p, mut c) = queue::<u64, 8>(0);
    for i in 0..7 {
        assert!(p.push(i));
    }
    assert!(!p.push(99));
    assert_eq!(c.dropped(), 1);
    assert_eq!(
        (0..7).map(|_| c.pop().unwrap()).collect::<Vec<_>>(),
        [0, 1, 2, 3, 4, 5, 6]
    );
    assert_eq!(c.pop(), None);

    let producer = std::thread::spawn(move || {
        let mut sent = 0u64;
        while sent < 100_000 {
            if p.push(sent) {
                sent += 1;
            }
        }
    });
    let mut expected = 0;
    while expected < 100_000 {
        if let Some(v) = c.pop() {
            assert_eq!(v, expected);
            expected += 1;
        }
    }
    producer.join().unwrap();
}
