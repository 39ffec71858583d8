//! The Go2's motion-switcher service: the robot's own motion controller (sport mode, "normal",
//! "ai", …) owns the motors until it is released, and only then may `rt/lowcmd` drive them.
//!
//! unitree_sdk2's API services are request/response pairs over DDS: a client writes
//! `unitree_api::msg::dds_::Request_` on `rt/api/<service>/request` and reads
//! `unitree_api::msg::dds_::Response_` on `rt/api/<service>/response`; a response carries the
//! request's identity (id and API id) and a status code (0: done). The motion switcher's APIs:
//!
//! * `CheckMode` (1001): the response's `data` is JSON `{"form": …, "name": …}`; an empty
//!   `name` means no motion service is active;
//! * `SelectMode` (1002): parameter JSON `{"name": …}` starts that service;
//! * `ReleaseMode` (1003): stops the active service (the robot goes limp: lay it down first).
//!
//! [`MotionSwitcherClient`] is the daemon's side ([`crate::UnitreeHal::connect`] releases the
//! active service before it takes `rt/lowcmd`); [`MotionSwitcherService`] is the robot's side in
//! the [`crate::Emulator`]. Both types are `@final` (as every type unitree_sdk2 generates), so
//! XCDR1 and XCDR2 differ only in the alignment of the 8-byte ids ([`crate::wire`]).

use crate::dds::{Payload, UnitreeAdapter, topic};
use crate::hal::UnitreeError;
use crate::wire::{Cursor, Encoding, WireError};
use dribble_hal::clock::monotonic_ns;
use rustdds::bytes::Bytes;
use rustdds::policy::{
    DataRepresentation, Durability, History, Reliability, XCDR_DATA_REPRESENTATION,
    XCDR2_DATA_REPRESENTATION,
};
use rustdds::{DomainParticipant, QosPolicies, QosPolicyBuilder};
use std::time::{Duration, Instant};

/// Where requests to the motion switcher go.
pub const REQUEST_TOPIC: &str = "rt/api/motion_switcher/request";
/// Where its responses come from.
pub const RESPONSE_TOPIC: &str = "rt/api/motion_switcher/response";
/// `CheckMode`: which motion service is active.
pub const API_CHECK_MODE: i64 = 1001;
/// `SelectMode`: start a motion service.
pub const API_SELECT_MODE: i64 = 1002;
/// `ReleaseMode`: stop the active motion service.
pub const API_RELEASE_MODE: i64 = 1003;
/// The status code the emulated service answers an API it does not have with (any non-zero
/// code is a refusal).
pub const CODE_UNKNOWN_API: i32 = 3102;

/// `unitree_api::msg::dds_::Request_` (header {identity {id, api_id}, lease {id}, policy
/// {priority, noreply}}, parameter, binary).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ApiRequest {
    /// Request identity, echoed by the response.
    pub id: i64,
    /// Which API.
    pub api_id: i64,
    /// Lease (0: none).
    pub lease_id: i64,
    /// Priority (0: normal).
    pub priority: i32,
    /// The caller wants no response.
    pub noreply: bool,
    /// The API's parameter (JSON, or empty).
    pub parameter: String,
    /// Binary parameter.
    pub binary: Vec<u8>,
}

/// `unitree_api::msg::dds_::Response_` (header {identity {id, api_id}, status {code}}, data,
/// binary).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ApiResponse {
    /// The request's identity.
    pub id: i64,
    /// The request's API.
    pub api_id: i64,
    /// Status (0: done).
    pub code: i32,
    /// The API's answer (JSON, or empty).
    pub data: String,
    /// Binary answer.
    pub binary: Vec<u8>,
}

impl ApiRequest {
    fn walk(&mut self, c: &mut Cursor<'_>) -> Result<(), WireError> {
        c.i64("header.identity.id", &mut self.id)?;
        c.i64("header.identity.api_id", &mut self.api_id)?;
        c.i64("header.lease.id", &mut self.lease_id)?;
        c.i32("header.policy.priority", &mut self.priority)?;
        c.bool("header.policy.noreply", &mut self.noreply)?;
        c.string("parameter", &mut self.parameter)?;
        c.octets("binary", &mut self.binary)
    }
}

impl ApiResponse {
    fn walk(&mut self, c: &mut Cursor<'_>) -> Result<(), WireError> {
        c.i64("header.identity.id", &mut self.id)?;
        c.i64("header.identity.api_id", &mut self.api_id)?;
        c.i32("header.status.code", &mut self.code)?;
        c.string("data", &mut self.data)?;
        c.octets("binary", &mut self.binary)
    }
}

/// Encode with `walk` into a buffer sized for the fixed part and the variable bytes.
fn encode_with(
    type_name: &'static str,
    variable_len: usize,
    encoding: Encoding,
    walk: impl FnOnce(&mut Cursor<'_>) -> Result<(), WireError>,
) -> Result<Vec<u8>, WireError> {
    let mut buf = vec![0u8; 64 + variable_len];
    let mut c = Cursor::writer(type_name, &mut buf, encoding);
    walk(&mut c)?;
    let n = c.finish(4)?;
    buf.truncate(n);
    Ok(buf)
}

fn decode_with<T: Default>(
    type_name: &'static str,
    bytes: &[u8],
    encoding: Encoding,
    walk: impl FnOnce(&mut T, &mut Cursor<'_>) -> Result<(), WireError>,
) -> Result<T, WireError> {
    let mut value = T::default();
    let mut c = Cursor::reader(type_name, bytes, encoding);
    walk(&mut value, &mut c)?;
    c.finish(4)?;
    Ok(value)
}

impl ApiRequest {
    /// The payload in `encoding`.
    pub fn encode(&self, encoding: Encoding) -> Result<Vec<u8>, WireError> {
        let mut copy = self.clone();
        let len = self.parameter.len() + self.binary.len();
        encode_with(Self::TYPE_NAME, len, encoding, |c| copy.walk(c))
    }
}

impl ApiResponse {
    /// The payload in `encoding`.
    pub fn encode(&self, encoding: Encoding) -> Result<Vec<u8>, WireError> {
        let mut copy = self.clone();
        let len = self.data.len() + self.binary.len();
        encode_with(Self::TYPE_NAME, len, encoding, |c| copy.walk(c))
    }
}

impl Payload for ApiRequest {
    const TYPE_NAME: &'static str = "unitree_api::msg::dds_::Request_";

    fn decode_payload(bytes: &[u8], encoding: Encoding) -> Result<Self, WireError> {
        decode_with(Self::TYPE_NAME, bytes, encoding, Self::walk)
    }

    fn encode_payload(&self) -> Result<Bytes, WireError> {
        self.encode(Encoding::XCDR1_LE).map(Bytes::from)
    }
}

impl Payload for ApiResponse {
    const TYPE_NAME: &'static str = "unitree_api::msg::dds_::Response_";

    fn decode_payload(bytes: &[u8], encoding: Encoding) -> Result<Self, WireError> {
        decode_with(Self::TYPE_NAME, bytes, encoding, Self::walk)
    }

    fn encode_payload(&self) -> Result<Bytes, WireError> {
        self.encode(Encoding::XCDR1_LE).map(Bytes::from)
    }
}

type RequestWriter = rustdds::no_key::DataWriter<ApiRequest, UnitreeAdapter<ApiRequest>>;
type RequestReader = rustdds::no_key::DataReader<ApiRequest, UnitreeAdapter<ApiRequest>>;
type ResponseWriter = rustdds::no_key::DataWriter<ApiResponse, UnitreeAdapter<ApiResponse>>;
type ResponseReader = rustdds::no_key::DataReader<ApiResponse, UnitreeAdapter<ApiResponse>>;

/// Requests and responses: reliable writers of XCDR1 (a request is not lost to one dropped
/// datagram), best-effort readers of either representation (they match any writer), a short
/// history, volatile.
fn api_qos(writer: bool) -> QosPolicies {
    let (reliability, representations) = if writer {
        let reliable = Reliability::Reliable {
            max_blocking_time: rustdds::Duration::ZERO,
        };
        (reliable, vec![XCDR_DATA_REPRESENTATION])
    } else {
        let both = vec![XCDR_DATA_REPRESENTATION, XCDR2_DATA_REPRESENTATION];
        (Reliability::BestEffort, both)
    };
    QosPolicyBuilder::new()
        .reliability(reliability)
        .history(History::KeepLast { depth: 10 })
        .durability(Durability::Volatile)
        .build()
        .with_data_representation(DataRepresentation {
            value: representations,
        })
}

/// A writer of `M` on topic `name` with the API QoS.
fn api_writer<M: Payload>(
    participant: &DomainParticipant,
    name: &'static str,
) -> Result<rustdds::no_key::DataWriter<M, UnitreeAdapter<M>>, UnitreeError> {
    let t = topic::<M>(participant, name).map_err(dds_error(name))?;
    participant
        .create_publisher(&api_qos(true))
        .and_then(|p| p.create_datawriter_no_key(&t, None))
        .map_err(dds_error(name))
}

/// A reader of `M` on topic `name` with the API QoS.
fn api_reader<M: Payload>(
    participant: &DomainParticipant,
    name: &'static str,
) -> Result<rustdds::no_key::DataReader<M, UnitreeAdapter<M>>, UnitreeError> {
    let t = topic::<M>(participant, name).map_err(dds_error(name))?;
    participant
        .create_subscriber(&api_qos(false))
        .and_then(|s| s.create_datareader_no_key(&t, None))
        .map_err(dds_error(name))
}

fn dds_error(what: &'static str) -> impl Fn(rustdds::dds::CreateError) -> UnitreeError {
    move |e| UnitreeError::Dds(format!("motion switcher {what}: {e}"))
}

/// What the motion switcher reports as active.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ServiceMode {
    /// The robot's form (as the service reports it).
    pub form: String,
    /// The active service ("normal", "ai", …); empty when released.
    pub name: String,
}

/// Why a motion-switcher call failed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SwitcherError {
    /// No response within the timeout (no motion switcher on this network, or not yet
    /// discovered).
    #[error("motion switcher: no answer to API {api_id} within {timeout_s} s")]
    NoAnswer {
        /// The API called.
        api_id: i64,
        /// How long the client waited, s.
        timeout_s: f64,
    },
    /// The service answered with a non-zero status.
    #[error("motion switcher: API {api_id} refused with status {code}")]
    Refused {
        /// The API called.
        api_id: i64,
        /// The status code.
        code: i32,
    },
    /// `CheckMode`'s data is not the JSON it should be.
    #[error("motion switcher: CheckMode answered {data:?}, not JSON with \"name\"")]
    BadData {
        /// What it answered.
        data: String,
    },
    /// The service is still active after releasing it.
    #[error(
        "motion service \"{name}\" still active after {attempts} ReleaseMode calls; release it \
         from the app or the remote and try again"
    )]
    StillActive {
        /// The active service.
        name: String,
        /// ReleaseMode calls made.
        attempts: usize,
    },
}

/// How often an unanswered request is written again (it may have gone out before the service
/// was discovered).
const RESEND: Duration = Duration::from_millis(200);

/// The client side of the motion switcher.
pub struct MotionSwitcherClient {
    writer: RequestWriter,
    reader: ResponseReader,
    next_id: i64,
}

impl MotionSwitcherClient {
    /// A client in `participant`'s domain.
    pub fn new(participant: &DomainParticipant) -> Result<Self, UnitreeError> {
        Ok(Self {
            writer: api_writer(participant, REQUEST_TOPIC)?,
            reader: api_reader(participant, RESPONSE_TOPIC)?,
            // Unique across runs, as the SDK's time-based ids are.
            next_id: monotonic_ns() as i64,
        })
    }

    /// Call `api_id` with `parameter`; the response with this request's identity, written
    /// again every 200 ms until it comes or `timeout` passes.
    pub fn call(
        &mut self,
        api_id: i64,
        parameter: &str,
        timeout: Duration,
    ) -> Result<ApiResponse, SwitcherError> {
        self.next_id += 1;
        let request = ApiRequest {
            id: self.next_id,
            api_id,
            parameter: parameter.to_string(),
            ..ApiRequest::default()
        };
        let start = Instant::now();
        let mut next_send = start;
        loop {
            if Instant::now() >= next_send {
                // A full queue or no reader yet: the next resend tries again.
                let _ = self.writer.write(request.clone(), None);
                next_send += RESEND;
            }
            while let Ok(Some(sample)) = self.reader.take_next_sample() {
                let response = sample.into_value();
                if (response.id, response.api_id) == (request.id, api_id) {
                    return match response.code {
                        0 => Ok(response),
                        code => Err(SwitcherError::Refused { api_id, code }),
                    };
                }
            }
            if start.elapsed() >= timeout {
                return Err(SwitcherError::NoAnswer {
                    api_id,
                    timeout_s: timeout.as_secs_f64(),
                });
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// `CheckMode`: the active motion service.
    pub fn check_mode(&mut self, timeout: Duration) -> Result<ServiceMode, SwitcherError> {
        let response = self.call(API_CHECK_MODE, "", timeout)?;
        let bad = || SwitcherError::BadData {
            data: response.data.clone(),
        };
        let json: serde_json::Value = serde_json::from_str(&response.data).map_err(|_| bad())?;
        let text = |v: &serde_json::Value| match v {
            serde_json::Value::String(s) => Some(s.clone()),
            serde_json::Value::Number(n) => Some(n.to_string()),
            _ => None,
        };
        Ok(ServiceMode {
            form: json.get("form").and_then(text).unwrap_or_default(),
            name: json.get("name").and_then(text).ok_or_else(bad)?,
        })
    }

    /// `ReleaseMode`: stop the active motion service.
    pub fn release_mode(&mut self, timeout: Duration) -> Result<(), SwitcherError> {
        self.call(API_RELEASE_MODE, "", timeout).map(|_| ())
    }

    /// Release whatever motion service is active, as unitree_sdk2's low-level examples do:
    /// `ReleaseMode` and `CheckMode` again, up to `attempts` times, `settle` apart. Returns the
    /// service that was released (`None`: none was active).
    pub fn release_active(
        &mut self,
        timeout: Duration,
        attempts: usize,
        settle: Duration,
    ) -> Result<Option<String>, SwitcherError> {
        let first = self.check_mode(timeout)?;
        if first.name.is_empty() {
            return Ok(None);
        }
        for _ in 0..attempts {
            self.release_mode(timeout)?;
            std::thread::sleep(settle);
            if self.check_mode(timeout)?.name.is_empty() {
                return Ok(Some(first.name));
            }
        }
        Err(SwitcherError::StillActive {
            name: first.name,
            attempts,
        })
    }
}

/// The robot's side of the motion switcher, for the emulator: answers `CheckMode`,
/// `SelectMode` and `ReleaseMode` for one active service (or none).
pub struct MotionSwitcherService {
    reader: RequestReader,
    writer: ResponseWriter,
    active: Option<String>,
    requests: u64,
}

impl MotionSwitcherService {
    /// A service in `participant`'s domain with `active` running.
    pub fn new(
        participant: &DomainParticipant,
        active: Option<String>,
    ) -> Result<Self, UnitreeError> {
        Ok(Self {
            reader: api_reader(participant, REQUEST_TOPIC)?,
            writer: api_writer(participant, RESPONSE_TOPIC)?,
            active,
            requests: 0,
        })
    }

    /// The active motion service.
    pub fn active(&self) -> Option<&str> {
        self.active.as_deref()
    }

    /// Requests answered so far.
    pub fn requests(&self) -> u64 {
        self.requests
    }

    /// The response to `request`, updating the active service.
    pub fn answer(&mut self, request: &ApiRequest) -> ApiResponse {
        let mut response = ApiResponse {
            id: request.id,
            api_id: request.api_id,
            ..ApiResponse::default()
        };
        match request.api_id {
            API_CHECK_MODE => {
                let name = self.active.clone().unwrap_or_default();
                response.data = serde_json::json!({"form": "0", "name": name}).to_string();
            }
            API_RELEASE_MODE => self.active = None,
            API_SELECT_MODE => {
                let name = serde_json::from_str::<serde_json::Value>(&request.parameter)
                    .ok()
                    .and_then(|v| v.get("name")?.as_str().map(str::to_string));
                match name {
                    Some(name) => self.active = Some(name),
                    None => response.code = CODE_UNKNOWN_API,
                }
            }
            _ => response.code = CODE_UNKNOWN_API,
        }
        response
    }

    /// Answer every pending request.
    pub fn serve(&mut self) {
        for _ in 0..64 {
            let Ok(Some(sample)) = self.reader.take_next_sample() else {
                return;
            };
            let request = sample.into_value();
            self.requests += 1;
            let response = self.answer(&request);
            if !request.noreply {
                let _ = self.writer.write(response, None);
            }
        }
    }
}
