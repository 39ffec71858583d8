//! The motion switcher's request and response: their bytes (XCDR1, as Cyclone DDS writes these
//! `@final` types), bad bytes named by field and offset, and a client releasing a service over
//! loopback DDS.

use dribble_hal_unitree::dds::{DdsConfig, Payload, participant};
use dribble_hal_unitree::motion_switcher::{
    API_CHECK_MODE, API_RELEASE_MODE, ApiRequest, ApiResponse, MotionSwitcherClient,
    MotionSwitcherService, SwitcherError,
};
use dribble_hal_unitree::wire::{Encoding, WireError};
use std::net::{IpAddr, Ipv4Addr};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

fn request() -> ApiRequest {
    ApiRequest {
        id: 0x0102_0304_0506_0708,
        api_id: API_RELEASE_MODE,
        lease_id: -2,
        priority: 7,
        noreply: true,
        parameter: "ab".to_string(),
        binary: vec![9],
    }
}

#[test]
fn a_request_is_laid_out_as_cdr_with_its_string_and_sequence() {
    let bytes = request().encode(Encoding::XCDR1_LE).unwrap();
    let mut expected = Vec::new();
    expected.extend_from_slice(&0x0102_0304_0506_0708i64.to_le_bytes()); // identity.id
    expected.extend_from_slice(&1003i64.to_le_bytes()); // identity.api_id
    expected.extend_from_slice(&(-2i64).to_le_bytes()); // lease.id
    expected.extend_from_slice(&7i32.to_le_bytes()); // policy.priority
    expected.extend_from_slice(&[1, 0, 0, 0]); // policy.noreply, padding
    expected.extend_from_slice(&3u32.to_le_bytes()); // parameter: length with the NUL
    expected.extend_from_slice(b"ab\0\0"); // … its bytes, NUL, padding
    expected.extend_from_slice(&1u32.to_le_bytes()); // binary: count
    expected.push(9);
    assert_eq!(bytes, expected);
    // The same bytes read back, in either representation (the 8-byte ids sit at multiples of 8).
    for id in [0x0001, 0x0007] {
        let encoding = Encoding::from_identifier("Request_", id).unwrap();
        assert_eq!(
            ApiRequest::decode_payload(&bytes, encoding).unwrap(),
            request()
        );
    }
    let big = Encoding::from_identifier("Request_", 0x0000).unwrap();
    let be = request().encode(big).unwrap();
    assert_eq!(&be[..8], &0x0102_0304_0506_0708i64.to_be_bytes());
    assert_eq!(ApiRequest::decode_payload(&be, big).unwrap(), request());
}

#[test]
fn bad_strings_and_short_data_are_named_by_field_and_offset() {
    let bytes = request().encode(Encoding::XCDR1_LE).unwrap();
    let mut no_nul = bytes.clone();
    no_nul[38] = b'c';
    let err = ApiRequest::decode_payload(&no_nul, Encoding::XCDR1_LE).unwrap_err();
    assert!(
        matches!(
            err,
            WireError::String {
                field: "parameter",
                offset: 36,
                ..
            }
        ),
        "{err}"
    );
    let mut not_utf8 = bytes.clone();
    not_utf8[36] = 0xFF;
    let err = ApiRequest::decode_payload(&not_utf8, Encoding::XCDR1_LE).unwrap_err();
    assert!(err.to_string().contains("not UTF-8"), "{err}");
    // A length beyond the data, and every truncation: errors, never a panic.
    let mut huge = bytes.clone();
    huge[32..36].copy_from_slice(&u32::MAX.to_le_bytes());
    let err = ApiRequest::decode_payload(&huge, Encoding::XCDR1_LE).unwrap_err();
    assert!(
        matches!(
            err,
            WireError::Truncated {
                field: "parameter",
                offset: 36,
                ..
            }
        ),
        "{err}"
    );
    for n in 0..bytes.len() {
        assert!(ApiRequest::decode_payload(&bytes[..n], Encoding::XCDR1_LE).is_err());
    }
    let mut response = ApiResponse {
        id: 1,
        api_id: API_CHECK_MODE,
        code: 0,
        data: r#"{"form":"0","name":"normal"}"#.to_string(),
        binary: Vec::new(),
    }
    .encode(Encoding::XCDR1_LE)
    .unwrap();
    // code at 16, the data's length at 20.
    assert_eq!(&response[20..24], &29u32.to_le_bytes());
    response.push(0);
    response.extend_from_slice(&[0; 8]);
    let err = ApiResponse::decode_payload(&response, Encoding::XCDR1_LE).unwrap_err();
    assert!(matches!(err, WireError::TrailingBytes { .. }), "{err}");
}

fn dds(domain_id: u16) -> DdsConfig {
    DdsConfig {
        domain_id,
        interface: Some(IpAddr::V4(Ipv4Addr::LOCALHOST)),
    }
}

#[test]
fn the_client_releases_the_service_and_then_finds_none_active() {
    let domain = 97;
    let robot = participant(&dds(domain)).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let stop_service = Arc::clone(&stop);
    let service = std::thread::spawn(move || {
        let mut service = MotionSwitcherService::new(&robot, Some("normal".to_string())).unwrap();
        while !stop_service.load(Ordering::Relaxed) {
            service.serve();
            std::thread::sleep(Duration::from_millis(2));
        }
        (service.active().map(str::to_string), service.requests())
    });
    let ours = participant(&dds(domain)).unwrap();
    let mut client = MotionSwitcherClient::new(&ours).unwrap();
    let timeout = Duration::from_secs(5);
    assert_eq!(client.check_mode(timeout).unwrap().name, "normal");
    let released = client
        .release_active(timeout, 3, Duration::from_millis(50))
        .unwrap();
    assert_eq!(released.as_deref(), Some("normal"));
    assert_eq!(client.check_mode(timeout).unwrap().name, "");
    // Nothing to release the second time.
    assert_eq!(
        client
            .release_active(timeout, 3, Duration::from_millis(50))
            .unwrap(),
        None
    );
    // An API the service does not have is a refusal with its code.
    let err = client.call(4242, "", timeout).unwrap_err();
    assert!(
        matches!(err, SwitcherError::Refused { api_id: 4242, code } if code != 0),
        "{err}"
    );
    stop.store(true, Ordering::Relaxed);
    let (active, requests) = service.join().unwrap();
    assert_eq!(active, None);
    // CheckMode, CheckMode, ReleaseMode, CheckMode, CheckMode, CheckMode, 4242 — resends of an
    // unanswered first request may add some.
    assert!(requests >= 7, "{requests}");
}

#[test]
fn no_switcher_on_the_network_is_a_timeout_not_a_hang() {
    let ours = participant(&dds(98)).unwrap();
    let mut client = MotionSwitcherClient::new(&ours).unwrap();
    let start = std::time::Instant::now();
    let err = client.check_mode(Duration::from_millis(300)).unwrap_err();
    assert!(
        matches!(err, SwitcherError::NoAnswer { api_id: 1001, .. }),
        "{err}"
    );
    assert!(start.elapsed() < Duration::from_secs(2));
}

proptest::proptest! {
    /// Any bytes: an error or a value, never a panic; any request or response round-trips.
    #[test]
    fn random_payloads_decode_or_fail_cleanly(bytes in proptest::collection::vec(proptest::num::u8::ANY, 0..96)) {
        for id in [0x0000, 0x0001, 0x0006, 0x0007] {
            let encoding = Encoding::from_identifier("Request_", id).unwrap();
            let _ = ApiRequest::decode_payload(&bytes, encoding);
            let _ = ApiResponse::decode_payload(&bytes, encoding);
        }
    }

    #[test]
    fn requests_and_responses_round_trip(
        id: i64, api_id: i64, code: i32, noreply: bool,
        text in "\\PC{0,40}", binary in proptest::collection::vec(proptest::num::u8::ANY, 0..40),
    ) {
        let request = ApiRequest { id, api_id, lease_id: id ^ 1, priority: code, noreply, parameter: text.clone(), binary: binary.clone() };
        let bytes = request.encode(Encoding::XCDR1_LE).unwrap();
        proptest::prop_assert_eq!(ApiRequest::decode_payload(&bytes, Encoding::XCDR1_LE).unwrap(), request);
        let response = ApiResponse { id, api_id, code, data: text, binary };
        let bytes = response.encode(Encoding::XCDR1_LE).unwrap();
        proptest::prop_assert_eq!(ApiResponse::decode_payload(&bytes, Encoding::XCDR1_LE).unwrap(), response);
    }
}
