//! ROS 2 message types of the ABot-C0 graph, generated at build time from the `.msg` files in
//! `msgs/abot_msgs/msg` and `msgs/std/*/msg` (see `build.rs`). Nothing here repeats a layout by hand.
//!
//! Every type implements [`RosMessage`] for its names and its
//! `ros2msg` schema (MCAP), and [`Sample`] for deterministic test values. [`encode`] and [`decode`]
//! give the serialized payload exactly as it travels in a DDS sample or a rosbag2 MCAP record:
//! the 4-byte encapsulation header followed by little-endian plain CDR (XCDR1).
//!
//! With the feature `dds` (enabled by the node shells, `abot-runtime`) every type also implements
//! `ros2_client::Message`; without it this crate has no DDS dependency, so the pure node cores that
//! use it build without one. [`topics`] declares the graph's topics (`msgs/topics.yaml`), [`time`]
//! converts ROS stamps, [`shm`] declares the shared-memory channels (`msgs/shm.yaml`).

use serde::de::DeserializeOwned;

include!(concat!(env!("OUT_DIR"), "/generated.rs"));
include!(concat!(env!("OUT_DIR"), "/topics.rs"));
include!(concat!(env!("OUT_DIR"), "/shm.rs"));

/// A shared-memory channel of `msgs/shm.yaml` ([`shm`]): its iceoryx2 service is
/// `abot/domain<ROS_DOMAIN_ID>/<name>` ([`ShmChannel::service`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShmChannel {
    pub name: &'static str,
    /// The payload's element type name (the payload is a slice of them).
    pub element: &'static str,
    /// The user header's type name.
    pub header: &'static str,
    /// The writer's nominal rate.
    pub rate_hz: Option<f64>,
}

impl ShmChannel {
    /// The iceoryx2 service name of this channel on a DDS domain.
    pub fn service(&self, domain: u16) -> String {
        format!("abot/domain{domain}/{}", self.name)
    }
}

pub mod time;
pub mod topic;

/// What DDS needs of a message type: ros2-client's `Message` with the `dds` feature, serde without.
#[cfg(feature = "dds")]
pub trait Wire: ros2_client::Message {}
#[cfg(feature = "dds")]
impl<T: ros2_client::Message> Wire for T {}
/// What DDS needs of a message type: ros2-client's `Message` with the `dds` feature, serde without.
#[cfg(not(feature = "dds"))]
pub trait Wire: serde::Serialize + DeserializeOwned {}
#[cfg(not(feature = "dds"))]
impl<T: serde::Serialize + DeserializeOwned> Wire for T {}

/// Names and schema of a generated message type.
pub trait RosMessage: Wire + Clone + Default + PartialEq + std::fmt::Debug + Send + Sync + 'static {
    /// ROS package, e.g. `abot_msgs`.
    const PACKAGE: &'static str;
    /// Message name, e.g. `LowState`.
    const NAME: &'static str;
    /// The `.msg` file's text.
    const DEFINITION: &'static str;
    /// The `ros2msg` schema with every dependency appended, as rosbag2 stores it in MCAP.
    const SCHEMA: &'static str;

    /// `pkg/msg/Name`, the ROS 2 type name used by rosbag2 and `ros2 topic`.
    fn ros_type_name() -> String {
        format!("{}/msg/{}", Self::PACKAGE, Self::NAME)
    }

    /// `pkg::msg::dds_::Name_`, the DDS type name ROS 2 puts on the wire.
    fn dds_type_name() -> String {
        format!("{}::msg::dds_::{}_", Self::PACKAGE, Self::NAME)
    }

    /// The type name as ros2-client wants it.
    #[cfg(feature = "dds")]
    fn message_type_name() -> ros2_client::MessageTypeName {
        ros2_client::MessageTypeName::new(Self::PACKAGE, Self::NAME)
    }
}

/// Deterministic, non-default sample values for tests: every field differs from its default and
/// the values of one seed are exactly representable in JSON, f32 and f64.
pub trait Sample {
    fn sample(seed: u64) -> Self;
}

#[doc(hidden)]
pub mod sample {
    pub fn int(seed: u64, index: usize) -> u64 {
        (seed.wrapping_mul(31).wrapping_add(index as u64 * 7 + 1)) % 100
    }

    /// Multiples of 1/8 in [-8, 8): exact in every float type and in decimal text.
    pub fn float(seed: u64, index: usize) -> f64 {
        (((seed.wrapping_mul(37).wrapping_add(index as u64 * 11 + 3)) % 128) as f64) / 8.0 - 8.0
    }
}

/// Serde glue for fixed-size arrays of any length (`float64[36]` covariance, `MotorState[12]`):
/// CDR writes them as their elements in order, with no length prefix, which is a serde tuple.
#[doc(hidden)]
pub mod fixed_array {
    use serde::de::{Deserialize, Deserializer, Error, SeqAccess, Visitor};
    use serde::ser::{Serialize, SerializeTuple, Serializer};
    use std::marker::PhantomData;

    pub fn serialize<S: Serializer, T: Serialize, const N: usize>(
        array: &[T; N],
        serializer: S,
    ) -> Result<S::Ok, S::Error> {
        let mut tuple = serializer.serialize_tuple(N)?;
        for element in array {
            tuple.serialize_element(element)?;
        }
        tuple.end()
    }

    struct ArrayVisitor<T, const N: usize>(PhantomData<T>);

    impl<'de, T: Deserialize<'de>, const N: usize> Visitor<'de> for ArrayVisitor<T, N> {
        type Value = [T; N];

        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            write!(f, "an array of exactly {N} elements")
        }

        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<[T; N], A::Error> {
            let mut elements = Vec::with_capacity(N);
            for i in 0..N {
                match seq.next_element()? {
                    Some(element) => elements.push(element),
                    None => return Err(A::Error::invalid_length(i, &self)),
                }
            }
            // Self-describing formats (JSON) can carry extra elements: a wrong length is an error.
            if seq.next_element::<serde::de::IgnoredAny>()?.is_some() {
                return Err(A::Error::invalid_length(N + 1, &self));
            }
            elements.try_into().map_err(|_| A::Error::custom("array length mismatch"))
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>, T: Deserialize<'de>, const N: usize>(
        deserializer: D,
    ) -> Result<[T; N], D::Error> {
        deserializer.deserialize_tuple(N, ArrayVisitor::<T, N>(PhantomData))
    }
}

/// Why a payload could not be encoded or decoded.
#[derive(Debug, thiserror::Error)]
pub enum CodecError {
    #[error("{type_name}: payload of {len} bytes is shorter than the 4-byte encapsulation header")]
    NoHeader { type_name: String, len: usize },
    #[error("{type_name}: unsupported encapsulation {id:#06x} (expected CDR_LE 0x0001 or CDR_BE 0x0000)")]
    Encapsulation { type_name: String, id: u16 },
    #[error("{type_name}: malformed CDR: {reason}")]
    Malformed { type_name: String, reason: String },
    #[error("{type_name}: {extra} unexpected bytes after the message (body ends at offset {end})")]
    Trailing { type_name: String, extra: usize, end: usize },
    #[error("{type_name}: {reason}")]
    Json { type_name: String, reason: String },
}

/// Encapsulation identifier of little-endian plain CDR, the one ROS 2 uses.
pub const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Serializes `message` as a full DDS payload: encapsulation header + little-endian CDR body.
pub fn encode<M: RosMessage>(message: &M) -> Result<Vec<u8>, CodecError> {
    let body = cdr_encoding::to_vec::<M, byteorder_le::LittleEndian>(message)
        .map_err(|e| CodecError::Malformed { type_name: M::ros_type_name(), reason: e.to_string() })?;
    let mut out = Vec::with_capacity(body.len() + 4);
    out.extend_from_slice(&CDR_LE);
    out.extend_from_slice(&body);
    Ok(out)
}

/// Deserializes a full DDS payload. Rejects a missing or unknown header, a truncated or otherwise
/// malformed body and more trailing bytes than the alignment padding a writer may add.
pub fn decode<M: RosMessage>(payload: &[u8]) -> Result<M, CodecError> {
    decode_as::<M>(payload, &M::ros_type_name())
}

fn decode_as<M: DeserializeOwned>(payload: &[u8], type_name: &str) -> Result<M, CodecError> {
    if payload.len() < 4 {
        return Err(CodecError::NoHeader { type_name: type_name.into(), len: payload.len() });
    }
    let id = u16::from_be_bytes([payload[0], payload[1]]);
    let body = &payload[4..];
    let malformed =
        |e: cdr_encoding::Error| CodecError::Malformed { type_name: type_name.into(), reason: e.to_string() };
    let (message, used) = match id {
        0x0001 => cdr_encoding::from_bytes::<M, byteorder_le::LittleEndian>(body).map_err(malformed)?,
        0x0000 => cdr_encoding::from_bytes::<M, byteorder_le::BigEndian>(body).map_err(malformed)?,
        _ => return Err(CodecError::Encapsulation { type_name: type_name.into(), id }),
    };
    // Writers may pad the body to a multiple of 4 (the header's options say how much).
    let extra = body.len() - used;
    if extra > 3 {
        return Err(CodecError::Trailing { type_name: type_name.into(), extra, end: used + 4 });
    }
    Ok(message)
}

// cdr-encoding takes byteorder's marker types.
use byteorder as byteorder_le;

/// Run-time handle on one message type: names, schema, and JSON <-> CDR conversion (for tools and
/// cross-language tests that walk every type).
pub struct TypeInfo {
    pub ros_type_name: fn() -> String,
    pub dds_type_name: fn() -> String,
    pub schema: &'static str,
    pub sample_json: fn(u64) -> serde_json::Value,
    pub json_to_cdr: fn(&serde_json::Value) -> Result<Vec<u8>, CodecError>,
    pub cdr_to_json: fn(&[u8]) -> Result<serde_json::Value, CodecError>,
}

impl TypeInfo {
    pub const fn of<M: RosMessage + Sample>() -> TypeInfo {
        TypeInfo {
            ros_type_name: M::ros_type_name,
            dds_type_name: M::dds_type_name,
            schema: M::SCHEMA,
            sample_json: |seed| serde_json::to_value(M::sample(seed)).expect("samples are finite"),
            json_to_cdr: |value| {
                let message: M = serde_json::from_value(value.clone())
                    .map_err(|e| CodecError::Json { type_name: M::ros_type_name(), reason: e.to_string() })?;
                encode(&message)
            },
            cdr_to_json: |payload| {
                let message: M = decode(payload)?;
                serde_json::to_value(message)
                    .map_err(|e| CodecError::Json { type_name: M::ros_type_name(), reason: e.to_string() })
            },
        }
    }
}

/// Something to do with a message type known only by name at run time (subscribe to it, decode
/// it): [`visit_type`] calls `visit` with the static type.
pub trait TypeVisitor {
    type Output;
    fn visit<M: RosMessage + Sample>(self) -> Self::Output;
}

/// `pkg/msg/Name` of a DDS type name `pkg::msg::dds_::Name_`.
pub fn ros_name_of_dds(dds_type_name: &str) -> Option<String> {
    let (package, rest) = dds_type_name.split_once("::msg::dds_::")?;
    Some(format!("{package}/msg/{}", rest.strip_suffix('_')?))
}

/// Looks a type up by `pkg/msg/Name` or `pkg/Name`.
pub fn type_info(name: &str) -> Option<&'static TypeInfo> {
    let full = match name.split('/').collect::<Vec<_>>().as_slice() {
        [pkg, msg_name] => format!("{pkg}/msg/{msg_name}"),
        _ => name.to_string(),
    };
    ALL_TYPES.iter().find(|t| (t.ros_type_name)() == full)
}
