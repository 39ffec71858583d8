//! The DDS side: a rustdds participant set up to meet Cyclone DDS, the two topics, their QoS
//! and the (de)serialiser adapters of the Unitree messages.
//!
//! # Interoperating with Cyclone DDS
//!
//! * Type names `unitree_go::msg::dds_::LowCmd_` / `LowState_`, topics keyless
//!   (`TopicKind::NoKey`). Cyclone matches on the type name when the peer sends no XTypes type
//!   information, as rustdds does not.
//! * Payloads: written as XCDR1 little-endian (encapsulation 0x0001), which every Cyclone DDS
//!   reads and the robot's Cyclone 0.10.2 writes for these `@final` types; read as XCDR1 or
//!   XCDR2, either byte order ([`crate::wire`]). The reader's DATA_REPRESENTATION accepts
//!   both, so a writer offering XCDR2 matches too.
//! * QoS: the command writer is reliable with KEEP_LAST 1 (it matches reliable and best-effort
//!   readers alike and never blocks: a newer command replaces an unacknowledged one); the state
//!   reader is best effort with KEEP_LAST 1 (it matches every writer; a late state is worth
//!   nothing at 500 Hz). Both volatile.
//! * Network: [`DdsConfig::interface`] restricts multicast and the advertised locators to one
//!   interface address (`with_only_networks`). The loopback interface has no multicast on Linux,
//!   so with 127.0.0.1 the participant sends no multicast at all: discovery goes unicast to the
//!   well-known ports on 127.0.0.1 (rustdds' same-host peers), which is how the tests run.

use crate::messages::{LowCmd, LowState, Message};
use crate::wire::{Encoding, WireError};
use rustdds::bytes::Bytes;
use rustdds::no_key::{Decode, DefaultDecoder, DeserializerAdapter, SerializerAdapter};
use rustdds::policy::{
    DataRepresentation, Durability, History, Reliability, XCDR_DATA_REPRESENTATION,
    XCDR2_DATA_REPRESENTATION,
};
use rustdds::{
    DomainParticipant, DomainParticipantBuilder, QosPolicies, QosPolicyBuilder,
    RepresentationIdentifier, TopicKind,
};
use std::marker::PhantomData;
use std::net::IpAddr;

/// The command topic.
pub const LOWCMD_TOPIC: &str = "rt/lowcmd";
/// The state topic.
pub const LOWSTATE_TOPIC: &str = "rt/lowstate";
/// Topics whose writers mean a motion service (sport mode) is running on the robot: the sport
/// service's state and anyone else commanding the motors.
pub const MOTION_SERVICE_TOPICS: [&str; 2] = ["rt/sportmodestate", LOWCMD_TOPIC];

/// Which DDS domain and network (default: domain 0, every interface).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DdsConfig {
    /// The DDS domain (the robot: 0; unitree_mujoco's default: 1).
    pub domain_id: u16,
    /// The address of the network interface to use (the robot's network: the host's
    /// 192.168.123.x address; tests: 127.0.0.1). `None`: every interface.
    pub interface: Option<IpAddr>,
}

/// A participant in `config`'s domain on `config`'s interface.
pub fn participant(config: &DdsConfig) -> Result<DomainParticipant, rustdds::dds::CreateError> {
    let mut builder = DomainParticipantBuilder::new(config.domain_id);
    if let Some(address) = config.interface {
        builder = builder.with_only_networks([address]);
    }
    builder.build()
}

/// QoS of the command writer (see the module docs).
pub fn writer_qos() -> QosPolicies {
    QosPolicyBuilder::new()
        .reliability(Reliability::Reliable {
            max_blocking_time: rustdds::Duration::ZERO,
        })
        .history(History::KeepLast { depth: 1 })
        .durability(Durability::Volatile)
        .build()
        .with_data_representation(DataRepresentation {
            value: vec![XCDR_DATA_REPRESENTATION],
        })
}

/// QoS of the state reader (see the module docs).
pub fn reader_qos() -> QosPolicies {
    QosPolicyBuilder::new()
        .reliability(Reliability::BestEffort)
        .history(History::KeepLast { depth: 1 })
        .durability(Durability::Volatile)
        .build()
        .with_data_representation(DataRepresentation {
            value: vec![XCDR_DATA_REPRESENTATION, XCDR2_DATA_REPRESENTATION],
        })
}

/// A type carried over DDS by [`UnitreeAdapter`]: its DDS type name and its payload in a given
/// encoding. The fixed-size motor messages ([`Message`]) encode on the stack; the API service's
/// requests and responses ([`crate::motion_switcher`]) carry strings.
pub trait Payload: Sized + 'static {
    /// The DDS type name.
    const TYPE_NAME: &'static str;
    /// Read a payload.
    fn decode_payload(bytes: &[u8], encoding: Encoding) -> Result<Self, WireError>;
    /// The payload as XCDR1 little-endian.
    fn encode_payload(&self) -> Result<Bytes, WireError>;
}

impl<M: Message + 'static> Payload for M {
    const TYPE_NAME: &'static str = M::TYPE_NAME;

    fn decode_payload(bytes: &[u8], encoding: Encoding) -> Result<Self, WireError> {
        M::decode(bytes, encoding)
    }

    fn encode_payload(&self) -> Result<Bytes, WireError> {
        let mut buf = [0u8; LowState::C_LEN_MAX];
        let n = self.encode(&mut buf, Encoding::XCDR1_LE)?;
        Ok(Bytes::copy_from_slice(&buf[..n]))
    }
}

/// Create the keyless topic `name` of type `M`.
pub fn topic<M: Payload>(
    participant: &DomainParticipant,
    name: &str,
) -> Result<rustdds::Topic, rustdds::dds::CreateError> {
    participant.create_topic(
        name.to_string(),
        M::TYPE_NAME.to_string(),
        &QosPolicies::qos_none(),
        TopicKind::NoKey,
    )
}

/// The rustdds adapter of a Unitree type: XCDR1 LE out, XCDR1/XCDR2 in.
pub struct UnitreeAdapter<M>(PhantomData<M>);

/// The decoder object of [`UnitreeAdapter`].
pub struct UnitreeDecoder<M>(PhantomData<M>);

// By hand: a derive would ask `M: Clone`, and the API messages are not `Copy`.
impl<M> Clone for UnitreeDecoder<M> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<M> Copy for UnitreeDecoder<M> {}

const SUPPORTED: [RepresentationIdentifier; 4] = [
    RepresentationIdentifier::CDR_LE,
    RepresentationIdentifier::CDR_BE,
    RepresentationIdentifier::XCDR2_LE,
    RepresentationIdentifier::XCDR2_BE,
];

impl<M: Payload> DeserializerAdapter<M> for UnitreeAdapter<M> {
    type Error = WireError;
    type Decoded = M;

    fn supported_encodings() -> &'static [RepresentationIdentifier] {
        &SUPPORTED
    }

    fn transform_decoded(decoded: M) -> M {
        decoded
    }
}

impl<M: Payload> DefaultDecoder<M> for UnitreeAdapter<M> {
    type Decoder = UnitreeDecoder<M>;
    const DECODER: Self::Decoder = UnitreeDecoder(PhantomData);
}

impl<'de, M: Payload> Decode<'de, M> for UnitreeDecoder<M> {
    type Error = WireError;

    fn decode_bytes(
        self,
        input_bytes: &'de [u8],
        encoding: RepresentationIdentifier,
    ) -> Result<M, WireError> {
        let id = u16::from_be_bytes(encoding.to_bytes());
        M::decode_payload(input_bytes, Encoding::from_identifier(M::TYPE_NAME, id)?)
    }
}

impl<M: Payload> SerializerAdapter<M> for UnitreeAdapter<M> {
    type Error = WireError;

    fn output_encoding() -> RepresentationIdentifier {
        RepresentationIdentifier::CDR_LE
    }

    fn to_bytes(value: &M) -> Result<Bytes, WireError> {
        value.encode_payload()
    }
}

/// The command writer's type.
pub type LowCmdWriter = rustdds::no_key::DataWriter<LowCmd, UnitreeAdapter<LowCmd>>;
/// The state reader's type.
pub type LowStateReader = rustdds::no_key::DataReader<LowState, UnitreeAdapter<LowState>>;
/// The emulator's command reader.
pub type LowCmdReader = rustdds::no_key::DataReader<LowCmd, UnitreeAdapter<LowCmd>>;
/// The emulator's state writer.
pub type LowStateWriter = rustdds::no_key::DataWriter<LowState, UnitreeAdapter<LowState>>;
